//! A TetGen pair as `palpate mesh info x.node` reads it: the input is the `.node`
//! text, a NUL byte, then the `.ele` text.
mod common;
mod targets;

fn main() {
    afl::fuzz!(|data: &[u8]| targets::tetgen(data));
}
