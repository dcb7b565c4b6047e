//! A NRRD label map, as `palpate mesh from-image` reads it. The first byte picks the
//! layout: even, the rest is an attached `.nrrd` file; odd, the rest is a detached
//! header (`.nhdr`), a NUL byte, then the file `fuzz.raw` beside it, which a header's
//! `data file: fuzz.raw` names (the seeds do; the fuzzer may name others).
mod common;
mod targets;

fn main() {
    afl::fuzz!(|data: &[u8]| targets::nrrd(data));
}
