//! A recording, as `mcap info`, `mcap recover` and `replay` read it.
mod common;
mod targets;

fn main() {
    afl::fuzz!(|data: &[u8]| targets::mcap(data));
}
