//! A VTK legacy file (`.vtk`, ASCII or binary), as `palpate mesh info` reads it.
mod common;

fn main() {
    afl::fuzz!(|data: &[u8]| {
        let _ = palpate::mesh::io::read(common::file("fuzz.vtk", data));
    });
}
