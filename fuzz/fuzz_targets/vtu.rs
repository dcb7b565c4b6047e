//! A VTK XML unstructured grid (`.vtu`: inline ASCII, base64, raw appended or
//! zlib-compressed data), as `palpate mesh info` reads it.
mod common;

fn main() {
    afl::fuzz!(|data: &[u8]| {
        let _ = palpate::mesh::io::read(common::file("fuzz.vtu", data));
    });
}
