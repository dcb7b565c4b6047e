//! A VTK XML ImageData label map (`.vti`), as `palpate mesh from-image` reads it.
mod common;

fn main() {
    afl::fuzz!(|data: &[u8]| {
        let _ = palpate::mesh::image::read(common::file("fuzz.vti", data), None);
    });
}
