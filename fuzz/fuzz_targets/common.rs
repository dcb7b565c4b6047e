//! Scratch files for readers that take a path (every reader but Gmsh's and MCAP's):
//! the input is written to a directory of this fuzzing session's own (in /dev/shm
//! where there is one, so nothing touches the disk) and read back by the reader the
//! CLI uses. The directory is `$PALPATE_FUZZ_SCRATCH` (fuzz/run makes one per
//! target and removes it afterwards); without it, one named after the parent process,
//! AFL++'s fork server, so the children it forks share one directory and one session
//! never sees another's files.
#![allow(dead_code)] // each target uses some of these
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// This session's scratch directory.
pub fn dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        if let Some(d) = std::env::var_os("PALPATE_FUZZ_SCRATCH") {
            return PathBuf::from(d);
        }
        let shm = Path::new("/dev/shm");
        let base = if shm.is_dir() {
            shm.to_path_buf()
        } else {
            std::env::temp_dir()
        };
        let d = base.join(format!(
            "palpate-fuzz-{}",
            std::os::unix::process::parent_id()
        ));
        std::fs::create_dir_all(&d).expect("scratch directory");
        d
    })
}

/// Writes `bytes` to `name` in the scratch directory and returns its path.
pub fn file(name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir().join(name);
    std::fs::write(&p, bytes).expect("scratch file");
    p
}

/// Removes `name` from the scratch directory (a file an earlier input left).
pub fn remove(name: &str) {
    let _ = std::fs::remove_file(dir().join(name));
}

/// `data` split at its first NUL byte (the second part empty when there is none).
pub fn split_nul(data: &[u8]) -> (&[u8], Option<&[u8]>) {
    match data.iter().position(|&b| b == 0) {
        Some(i) => (&data[..i], Some(&data[i + 1..])),
        None => (data, None),
    }
}
