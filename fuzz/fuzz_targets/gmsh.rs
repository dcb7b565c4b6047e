//! A Gmsh 4.1 file, ASCII or binary, as `palpate mesh info` reads it.
mod common;
mod targets;

fn main() {
    afl::fuzz!(|data: &[u8]| targets::gmsh(data));
}
