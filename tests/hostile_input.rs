//! Hostile input (issue 15, "never down, never lost"): each test is one failure found
//! by hand or by a black-box mutation fuzzer, named after what it broke. Every one of
//! them aborted, panicked or hung before its fix; now each input gets an error that
//! names the file, the field and the value, and the process carries on.
//!
//! (One file rather than one per bug: each test file is a binary linked against the
//! whole crate, minutes apiece on a 2-core machine.)

mod common;
use common::*;
use palpate::mesh::io;
use palpate::record::read::{read_bytes, read_file};
use std::io::Write;
use std::path::Path;

fn write(path: &Path, bytes: &[u8]) {
    std::fs::write(path, bytes).unwrap();
}

fn fails_with(out: &std::process::Output, needles: &[&str]) -> String {
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(
        out.status.code(),
        Some(1),
        "exit status {:?}: {err}",
        out.status
    );
    assert!(!err.contains("panicked"), "{err}");
    for n in needles {
        assert!(err.contains(n), "'{n}' not in: {err}");
    }
    err
}

// ---- 1. Gmsh counts ---------------------------------------------------------------

const GMSH_HEAD: &str = "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n";

#[test]
fn gmsh_nodes_header_of_99_999_999_999_nodes_aborted_mesh_info() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("huge.msh");
    write(
        &f,
        format!("{GMSH_HEAD}$Nodes\n1 99999999999 1 99999999999\n3 1 0 1\n1\n0 0 0\n$EndNodes\n")
            .as_bytes(),
    );
    let out = palpate(&["mesh", "info", f.to_str().unwrap()]);
    fails_with(
        &out,
        &[
            "huge.msh:5",
            "$Nodes declares a node count of 99999999999",
            "mesh::MAX_NODES",
        ],
    );
}

#[test]
fn gmsh_node_block_count_aborted_the_reader() {
    let dir = tempfile::tempdir().unwrap();
    // The header is modest; the block's own count is not.
    let f = dir.path().join("block.msh");
    write(
        &f,
        format!("{GMSH_HEAD}$Nodes\n1 1 1 1\n3 1 0 4000000\n1\n0 0 0\n$EndNodes\n").as_bytes(),
    );
    let e = io::read(&f).unwrap_err().to_string();
    assert!(
        e.contains("node block declares a node count of 4000000")
            && e.contains("bytes before the file ends"),
        "{e}"
    );
    // A block count beyond any limit aborted on allocating for its tags.
    write(
        &f,
        format!("{GMSH_HEAD}$Nodes\n1 1 1 1\n3 1 0 4000000000000\n1\n0 0 0\n$EndNodes\n")
            .as_bytes(),
    );
    let e = io::read(&f).unwrap_err().to_string();
    assert!(
        e.contains("block.msh:6") && e.contains("mesh::MAX_NODES"),
        "{e}"
    );
    // Binary: the total and a block's count against the bytes that follow.
    let mut b = b"$MeshFormat\n4.1 1 8\n".to_vec();
    b.extend_from_slice(&1i32.to_le_bytes());
    b.extend_from_slice(b"\n$EndMeshFormat\n$Nodes\n");
    for v in [1u64, 3_000_000, 1, 3_000_000] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b.extend_from_slice(b"\n$EndNodes\n");
    let f = dir.path().join("binary.msh");
    write(&f, &b);
    let e = io::read(&f).unwrap_err().to_string();
    assert!(e.contains("$Nodes declares a node count of 3000000"), "{e}");
    // Elements: an entity block count far beyond the file.
    let f = dir.path().join("elements.msh");
    write(
        &f,
        format!("{GMSH_HEAD}$Elements\n18446744073709551615 1 1 1\n$EndElements\n").as_bytes(),
    );
    let e = io::read(&f).unwrap_err().to_string();
    assert!(e.contains("elements.msh"), "{e}");
}

// ---- 4. NRRD sizes -----------------------------------------------------------------

#[test]
fn nrrd_sizes_header_reserved_memory_beyond_the_data() {
    let dir = tempfile::tempdir().unwrap();
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    gz.write_all(&[1u8; 27]).unwrap();
    let data = gz.finish().unwrap();
    for (name, sizes, enc) in [
        ("gz.nrrd", "100000 100000 10", "gzip"),
        ("huge.nrrd", "4294967296 4294967296 4294967296", "gzip"),
        ("raw.nrrd", "3000 3000 3000", "raw"),
    ] {
        let mut b =
            format!("NRRD0004\ntype: uchar\ndimension: 3\nsizes: {sizes}\nencoding: {enc}\n\n")
                .into_bytes();
        b.extend_from_slice(&data);
        let f = dir.path().join(name);
        write(&f, &b);
        let e = palpate::mesh::image::read(&f, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains(name) && e.contains("sizes"), "{e}");
    }
}
