//! A TetGen pair as `palpate mesh info x.node` reads it: the input is the `.node`
//! text, a NUL byte, then the `.ele` text.
mod common;

fn main() {
    afl::fuzz!(|data: &[u8]| {
        let (node, ele) = common::split_nul(data);
        let p = common::file("fuzz.node", node);
        common::file("fuzz.ele", ele.unwrap_or(&[]));
        let _ = palpate::mesh::io::read(&p);
    });
}
