//! A short run of every fuzz target in every `cargo test`, and so in CI: each
//! target's body (`fuzz/fuzz_targets/targets.rs`, the very functions the AFL++
//! binaries of `fuzz/run` call) runs over its seed corpus (`fuzz/seeds/TARGET`
//! plus the project's real files, as `fuzz/run` takes them) and then over a
//! bounded number of mutations of those seeds: bit flips, boundary bytes and
//! integers, huge, negative and non-finite numbers written as text, deleted,
//! repeated and spliced pieces, truncations. The mutations are drawn from a fixed
//! seed, so a run is repeatable; it is not coverage-guided (that is `fuzz/run`,
//! AFL++, which needs `cargo-afl` and minutes per target). A panic, or an input
//! that takes more than a second, fails the test; the input is saved under the
//! test's temporary folder and its path printed. An abort (such as an allocation
//! too large) ends the test binary, which fails the run as well.
//!
//! `PALPATE_FUZZ_SMOKE_EXECS` sets the mutations per target (default 4000).

#[path = "../fuzz/fuzz_targets/common.rs"]
mod common;
#[path = "../fuzz/fuzz_targets/targets.rs"]
mod targets;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// An input slower than this is a hang (AFL++'s `-t 1000` in `fuzz/run`).
const HANG: Duration = Duration::from_secs(1);

/// The seeds of target `t`: as `fuzz/run` collects them.
fn seeds(root: &Path, t: &str) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let files = |dir: PathBuf, ext: &str| -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
            .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
            .unwrap_or_default();
        v.retain(|p| ext.is_empty() || p.extension().is_some_and(|e| e == ext));
        v.sort();
        v
    };
    for p in files(root.join("fuzz/seeds").join(t), "") {
        out.push(std::fs::read(p).unwrap());
    }
    let meshes = root.join("launch_configs/meshes");
    match t {
        "scene_yaml" => {
            for p in files(root.join("launch_configs/scenes"), "yaml") {
                out.push(std::fs::read(p).unwrap());
            }
        }
        "gmsh" => {
            for p in files(meshes, "msh") {
                if std::fs::metadata(&p).unwrap().len() < 100_000 {
                    out.push(std::fs::read(p).unwrap());
                }
            }
        }
        "tetgen" => {
            for p in files(meshes, "node") {
                let mut d = std::fs::read(&p).unwrap();
                d.push(0);
                d.extend(std::fs::read(p.with_extension("ele")).unwrap());
                out.push(d);
            }
        }
        _ => {}
    }
    out
}

/// xorshift64*: a small fixed-seed generator (no dependency for a test).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    /// In `0..n` (`n > 0`).
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// Numbers a reader must not trust, as text.
const TOKENS: [&[u8]; 12] = [
    b"99999999999",
    b"-1",
    b"0",
    b"nan",
    b"inf",
    b"-inf",
    b"1e308",
    b"4294967295",
    b"18446744073709551615",
    b"-2147483648",
    b"1e-320",
    b"100000",
];

/// The same as binary integers (little-endian, 4 and 8 bytes).
const INTEGERS: [u64; 8] = [
    0,
    1,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
    0x7fff_ffff_ffff_ffff,
    u64::MAX,
    1 << 40,
];

/// One to four stacked changes of `input`; `pool` gives splice partners.
fn mutate(rng: &mut Rng, input: &[u8], pool: &[Vec<u8>]) -> Vec<u8> {
    let mut d = input.to_vec();
    for _ in 0..1 + rng.below(4) {
        let n = d.len();
        let at = if n == 0 { 0 } else { rng.below(n) };
        match rng.below(9) {
            0 if n > 0 => d[at] ^= 1 << rng.below(8),
            1 if n > 0 => {
                d[at] = [0, 0xff, 0x7f, 0x80, b'0', b'9', b'\n', b'-', b'.', 1][rng.below(10)]
            }
            2 if n > 0 => {
                let len = (1 + rng.below(16)).min(n - at);
                d.drain(at..at + len);
            }
            3 if n > 0 => {
                let len = (1 + rng.below(64)).min(n - at);
                let piece = d[at..at + len].to_vec();
                let to = rng.below(n + 1);
                d.splice(to..to, piece);
            }
            4 => {
                // A number in place of a run of digits, or anywhere.
                let tok = TOKENS[rng.below(TOKENS.len())];
                let mut end = at;
                while end < n && (d[end].is_ascii_digit() || d[end] == b'.') {
                    end += 1;
                }
                d.splice(at..end, tok.iter().copied());
            }
            5 if n >= 8 => {
                let v = INTEGERS[rng.below(INTEGERS.len())];
                let w = if rng.below(2) == 0 { 4 } else { 8 };
                let at = rng.below(n - w + 1);
                d[at..at + w].copy_from_slice(&v.to_le_bytes()[..w]);
            }
            6 if !pool.is_empty() => {
                let other = &pool[rng.below(pool.len())];
                let from = if other.is_empty() {
                    0
                } else {
                    rng.below(other.len())
                };
                d.truncate(at);
                d.extend_from_slice(&other[from..]);
            }
            7 => d.truncate(at),
            _ => {
                let b = rng.next() as u8;
                d.insert(at, b);
            }
        }
    }
    d.truncate(1 << 20);
    d
}

#[test]
fn every_fuzz_target_survives_its_seeds_and_their_mutations() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scratch = tempfile::tempdir().unwrap();
    // Read by `common::dir` on its first use, below; this test is alone in its
    // binary, so no other thread reads the environment meanwhile.
    std::env::set_var("PALPATE_FUZZ_SCRATCH", scratch.path());
    let execs: usize = std::env::var("PALPATE_FUZZ_SMOKE_EXECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(4000);
    let saved = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz-smoke");
    std::fs::create_dir_all(&saved).unwrap();
    let mut found = Vec::new();
    for (k, (name, target)) in targets::ALL.iter().enumerate() {
        let pool = seeds(root, name);
        assert!(!pool.is_empty(), "{name}: no seeds");
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15 ^ (k as u64 + 1));
        let t0 = Instant::now();
        let mut slowest = Duration::ZERO;
        for i in 0..pool.len() + execs {
            let input = match pool.get(i) {
                Some(seed) => seed.clone(),
                None => {
                    let seed = rng.below(pool.len());
                    mutate(&mut rng, &pool[seed], &pool)
                }
            };
            let t = Instant::now();
            let run = std::panic::catch_unwind(|| target(&input));
            let took = t.elapsed();
            slowest = slowest.max(took);
            let what = match run {
                Err(_) => "panicked",
                Ok(()) if took > HANG => "hung",
                Ok(()) => continue,
            };
            let p = saved.join(format!("{name}-{i}.bin"));
            std::fs::write(&p, &input).unwrap();
            found.push(format!(
                "{name}: input {i} {what} ({took:.2?}), saved as {}",
                p.display()
            ));
        }
        eprintln!(
            "{name}: {} seeds and {execs} mutations in {:.1?}, slowest {slowest:.1?}",
            pool.len(),
            t0.elapsed()
        );
    }
    assert!(found.is_empty(), "{}", found.join("\n"));
}
