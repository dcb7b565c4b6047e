//! A VTK XML ImageData label map (`.vti`), as `palpate mesh from-image` reads it.
mod common;
mod targets;

fn main() {
    afl::fuzz!(|data: &[u8]| targets::vti(data));
}
