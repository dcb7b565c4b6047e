//! A VTK XML unstructured grid (`.vtu`: inline ASCII, base64, raw appended or
//! zlib-compressed data), as `palpate mesh info` reads it.
mod common;
mod targets;

fn main() {
    afl::fuzz!(|data: &[u8]| targets::vtu(data));
}
