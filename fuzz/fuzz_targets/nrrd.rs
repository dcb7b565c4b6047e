//! A NRRD label map, as `palpate mesh from-image` reads it. The first byte picks the
//! layout: even, the rest is an attached `.nrrd` file; odd, the rest is a detached
//! header (`.nhdr`), a NUL byte, then the file `fuzz.raw` beside it, which a header's
//! `data file: fuzz.raw` names (the seeds do; the fuzzer may name others).
mod common;

fn main() {
    afl::fuzz!(|data: &[u8]| {
        let Some((&pick, body)) = data.split_first() else {
            return;
        };
        let p = if pick % 2 == 0 {
            common::remove("fuzz.raw");
            common::file("fuzz.nrrd", body)
        } else {
            let (header, raw) = common::split_nul(body);
            common::file("fuzz.raw", raw.unwrap_or(&[]));
            common::file("fuzz.nhdr", header)
        };
        let _ = palpate::mesh::image::read(p, None);
    });
}
