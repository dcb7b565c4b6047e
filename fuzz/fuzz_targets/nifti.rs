//! A NIfTI-1 label map, as `palpate mesh from-image` reads it: the first byte picks
//! the name (even: `.nii`, odd: `.nii.gz`, which the reader decompresses), the rest
//! is the file.
mod common;
mod targets;

fn main() {
    afl::fuzz!(|data: &[u8]| targets::nifti(data));
}
