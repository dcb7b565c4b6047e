//! A NIfTI-1 label map, as `palpate mesh from-image` reads it: the first byte picks
//! the name (even: `.nii`, odd: `.nii.gz`, which the reader decompresses), the rest
//! is the file.
mod common;

fn main() {
    afl::fuzz!(|data: &[u8]| {
        let Some((&pick, body)) = data.split_first() else {
            return;
        };
        let name = if pick % 2 == 0 {
            "fuzz.nii"
        } else {
            "fuzz.nii.gz"
        };
        let _ = palpate::mesh::image::read(common::file(name, body), None);
    });
}
