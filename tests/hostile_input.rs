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

/// `palpate mesh from-image IMAGE --label 1 --out DIR/o.msh`.
fn from_image_label_1(image: &Path, dir: &Path) -> std::process::Output {
    palpate(&[
        "mesh",
        "from-image",
        image.to_str().unwrap(),
        "--label",
        "1",
        "--out",
        dir.join("o.msh").to_str().unwrap(),
    ])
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

// ---- 2. Generated grids -----------------------------------------------------------

fn scene_text(replace: &[(&str, &str)]) -> String {
    let mut t = std::fs::read_to_string(scene("box_demo")).unwrap();
    for (a, b) in replace {
        assert!(t.contains(a), "{a}");
        t = t.replace(a, b);
    }
    t
}

fn scene_error(text: &str) -> String {
    match palpate::scene::from_str(text, "hostile.yaml", &root().join("launch_configs/scenes")) {
        Ok(_) => panic!("the scene should be refused"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn box_of_100000_cubed_cells_aborted_mesh_generate_grid() {
    let text = scene_text(&[("cells: [10, 10, 5]", "cells: [100000, 100000, 100000]")]);
    let line = 1 + text
        .lines()
        .position(|l| l.contains("cells: [100000"))
        .unwrap();
    let e = scene_error(&text);
    assert!(
        e.contains(&format!("hostile.yaml:{line}: mesh.box.cells"))
            && e.contains("1000030000300001")
            && e.contains("the limit of 5000000"),
        "{e}"
    );
}

// ---- 3. VTU and VTI through vtkio --------------------------------------------------

/// Appended (base64) data, `AAAA` (nothing), which `arrays` refer into.
fn appended(kind: &str, open: &str, arrays: &str) -> String {
    format!(
        r#"<?xml version="1.0"?>
<VTKFile type="{kind}" version="0.1" byte_order="LittleEndian" header_type="UInt32">
<{kind}{open}>{arrays}</{kind}>
<AppendedData encoding="base64">
_AAAA
</AppendedData>
</VTKFile>
"#
    )
}

#[test]
fn vtu_and_vti_with_an_offset_past_the_data_panicked_in_vtkio() {
    let dir = tempfile::tempdir().unwrap();
    let vtu = appended(
        "UnstructuredGrid",
        "",
        r#"<Piece NumberOfPoints="4" NumberOfCells="1"><Points>
<DataArray type="Float64" NumberOfComponents="3" format="appended" offset="0"/></Points><Cells>
<DataArray type="Int64" Name="connectivity" format="appended" offset="100"/>
<DataArray type="Int64" Name="offsets" format="appended" offset="136"/>
<DataArray type="UInt8" Name="types" format="appended" offset="99999"/></Cells></Piece>"#,
    );
    let f = dir.path().join("offset.vtu");
    write(&f, vtu.as_bytes());
    let e = io::read(&f).unwrap_err().to_string();
    assert!(e.contains("offset.vtu") && e.contains("malformed"), "{e}");
    // Without the point count's companion, the first array runs past the data.
    let f = dir.path().join("count.vtu");
    write(&f, vtu.replace(" NumberOfComponents=\"3\"", "").as_bytes());
    let e = io::read(&f).unwrap_err().to_string();
    assert!(e.contains("count.vtu"), "{e}");
    let vti = appended(
        "ImageData",
        r#" WholeExtent="0 1 0 1 0 1" Origin="0 0 0" Spacing="1 1 1""#,
        r#"<Piece Extent="0 1 0 1 0 1"><PointData Scalars="labels">
<DataArray type="UInt8" Name="labels" format="appended" offset="99999"/></PointData></Piece>"#,
    );
    let f = dir.path().join("offset.vti");
    write(&f, vti.as_bytes());
    let out = from_image_label_1(&f, dir.path());
    fails_with(&out, &["offset.vti", "malformed"]);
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

// ---- 5. MCAP record lengths --------------------------------------------------------

fn record(op: u8, body: &[u8]) -> Vec<u8> {
    let mut r = vec![op];
    r.extend_from_slice(&(body.len() as u64).to_le_bytes());
    r.extend_from_slice(body);
    r
}

fn string(s: &str) -> Vec<u8> {
    let mut b = (s.len() as u32).to_le_bytes().to_vec();
    b.extend_from_slice(s.as_bytes());
    b
}

/// An MCAP file: magic, a header, one uncompressed chunk holding `inner` that
/// declares `uncompressed_size`, no footer.
fn mcap_with_chunk(inner: &[u8], uncompressed_size: u64) -> Vec<u8> {
    let mut f = mcap::MAGIC.to_vec();
    f.extend(record(0x01, &[string("ros2"), string("hostile")].concat()));
    let mut chunk = Vec::new();
    chunk.extend_from_slice(&0u64.to_le_bytes());
    chunk.extend_from_slice(&0u64.to_le_bytes());
    chunk.extend_from_slice(&uncompressed_size.to_le_bytes());
    chunk.extend_from_slice(&0u32.to_le_bytes());
    chunk.extend(string(""));
    chunk.extend_from_slice(&(inner.len() as u64).to_le_bytes());
    chunk.extend_from_slice(inner);
    f.extend(record(0x06, &chunk));
    f
}

#[test]
fn mcap_record_length_inside_a_chunk_was_trusted_by_info_recover_and_replay() {
    // A message record inside the chunk declares 2^62 bytes (the fuzzer's 115-byte
    // file took 3 GB, or aborted).
    let mut inner = vec![0x05];
    inner.extend_from_slice(&(1u64 << 62).to_le_bytes());
    inner.extend_from_slice(&[0; 22]);
    let bytes = mcap_with_chunk(&inner, inner.len() as u64);
    let c = read_bytes(&bytes).unwrap();
    let why = c.stopped.expect("damage is reported");
    assert!(
        why.contains("chunk at byte") && why.contains("4611686018427387904"),
        "{why}"
    );
    assert_eq!(c.profile, "ros2", "what is before the damage is kept");
    // A chunk claiming a huge uncompressed size is not decompressed.
    let c = read_bytes(&mcap_with_chunk(&inner, u64::MAX)).unwrap();
    assert!(c.stopped.unwrap().contains("uncompressed_size"));
    // A string length inside a channel record.
    let mut ch = vec![0x04];
    let body = [
        &1u16.to_le_bytes()[..],
        &0u16.to_le_bytes(),
        &u32::MAX.to_le_bytes(),
    ]
    .concat();
    ch.extend_from_slice(&(body.len() as u64).to_le_bytes());
    ch.extend_from_slice(&body);
    let c = read_bytes(&mcap_with_chunk(&ch, ch.len() as u64)).unwrap();
    assert!(c.stopped.unwrap().contains("topic"));
    // The three commands report it and exit normally.
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("hostile.mcap");
    write(&f, &bytes);
    let p = f.to_str().unwrap();
    let info = palpate(&["mcap", "info", p]);
    assert!(
        info.status.success(),
        "{}",
        String::from_utf8_lossy(&info.stderr)
    );
    let fixed = dir.path().join("fixed.mcap");
    let rec = palpate(&["mcap", "recover", p, fixed.to_str().unwrap()]);
    assert!(
        rec.status.success(),
        "{}",
        String::from_utf8_lossy(&rec.stderr)
    );
    assert!(read_file(&fixed).unwrap().complete);
    fails_with(&palpate(&["replay", p, "--verify"]), &["hostile.mcap"]);
}

// ---- 6. Replay length from sequence numbers ----------------------------------------

#[test]
fn replay_ran_4_billion_ticks_from_one_altered_sequence_number() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("demo.mcap");
    let out = palpate(&[
        "simulate",
        "--scene",
        "launch_configs/scenes/box_demo.yaml",
        "--steps",
        "20",
        "--record",
        rec.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut c = read_file(&rec).unwrap();
    let clock = c.channel_id("/clock").unwrap();
    let m = c.messages.iter_mut().find(|m| m.channel == clock).unwrap();
    m.sequence = u32::MAX;
    let bad = dir.path().join("altered.mcap");
    palpate::record::recover::write_contents(&c, &bad).unwrap();
    for extra in [&["--verify"][..], &[]] {
        let mut args = vec!["replay", bad.to_str().unwrap()];
        args.extend_from_slice(extra);
        fails_with(
            &palpate(&args),
            &[
                "altered.mcap",
                "/clock",
                "tick 4294967295",
                "at most 20 ticks",
            ],
        );
    }
}

// ---- 7. Non-finite positions and parry ---------------------------------------------

#[test]
fn non_finite_positions_from_a_diverging_step_panicked_parry_on_a_mesh_tool() {
    // box_demo with a cube mesh for the probe, springs a million times stiffer and a
    // step 50 times longer: the step diverges under the tool within a few ticks.
    let dir = tempfile::tempdir().unwrap();
    let cube = dir.path().join("cube.obj");
    let mut obj = String::new();
    for b in 0..8 {
        let c = |bit: usize| if b & bit != 0 { 0.01 } else { -0.01 };
        obj += &format!("v {} {} {}\n", c(1), c(2), c(4));
    }
    for f in [
        [1, 3, 2],
        [2, 3, 4],
        [5, 6, 7],
        [6, 8, 7],
        [1, 2, 5],
        [2, 6, 5],
        [3, 7, 4],
        [4, 7, 8],
        [1, 5, 3],
        [3, 5, 7],
        [2, 4, 6],
        [4, 8, 6],
    ] {
        obj += &format!("f {} {} {}\n", f[0], f[1], f[2]);
    }
    write(&cube, obj.as_bytes());
    let text = scene_text(&[
        (
            "shape: { ball: { radius: 0.008 } }",
            &format!("shape: {{ mesh: {{ path: {} }} }}", cube.display()),
        ),
        (
            "solver: { dt: 0.001, substeps: 2 }",
            "solver: { dt: 0.05, substeps: 1 }",
        ),
        ("k2: 2.0e5", "k2: 2.0e12"),
        ("drag: 20", "drag: 0"),
        ("0.0285", "0.028"),
    ]);
    let f = dir.path().join("diverging.yaml");
    write(&f, text.as_bytes());
    let out = palpate(&["simulate", "--scene", f.to_str().unwrap(), "--steps", "200"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert!(out.status.success(), "{err}");
    // The quarantine contained it and says so.
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(r["quarantined_nodes"].as_u64().unwrap_or(1) > 0, "{r}");
}

// ---- 8. Counts from the scene ------------------------------------------------------

#[test]
fn solver_substeps_of_4294967295_hung_the_step() {
    let e = scene_error(&scene_text(&[("substeps: 2", "substeps: 4294967295")]));
    assert!(
        e.contains("solver.substeps: must be 1 to 1000, got 4294967295"),
        "{e}"
    );
    let e = scene_error(&scene_text(&[("iterations: 4", "iterations: 4294967295")]));
    assert!(
        e.contains("constraints.iterations: must be 1 to 1000, got 4294967295"),
        "{e}"
    );
    // And through --set, as serve and replay take it.
    let e = palpate::scene::load_with(scene("box_demo"), &["solver.substeps=100000".into()])
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("solver.substeps: must be 1 to 1000, got 100000"),
        "{e}"
    );
}

// ---- 9. YAML depth -----------------------------------------------------------------

#[test]
fn yaml_nested_100000_deep_took_seconds_to_parse() {
    for text in [
        format!("name: {}1{}", "[".repeat(100_000), "]".repeat(100_000)),
        format!("name: x\nmesh: {}", "{a: ".repeat(100_000)),
        format!("name:\n{}x", "- ".repeat(100_000)),
        (0..1000)
            .map(|i| format!("{}k{i}:\n", " ".repeat(i)))
            .collect(),
    ] {
        let e = scene_error(&text);
        assert!(
            e.contains("hostile.yaml") && e.contains("scene::MAX_YAML_DEPTH"),
            "{e}"
        );
    }
    // The bundled scenes pass the check.
    for s in ["box_demo", "seed_example", "organ_probe", "cantilever"] {
        palpate::scene::load(scene(s)).unwrap();
    }
    let e = palpate::scene::load_with(
        scene("box_demo"),
        &[format!("solver.dt={}", "[".repeat(1000))],
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("MAX_YAML_DEPTH"), "{e}");
}

// ---- 10. A closed pipe -------------------------------------------------------------

#[test]
fn writing_to_a_closed_pipe_panicked_every_command() {
    use std::process::{Command, Stdio};
    let mut child = Command::new(env!("CARGO_BIN_EXE_palpate"))
        .args(["mesh", "info", "launch_configs/meshes/seed_blob.msh"])
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // the reader (`| head -c0`) is gone
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        assert!(
            out.status.success() || out.status.signal() == Some(libc::SIGPIPE),
            "{:?}: {err}",
            out.status
        );
    }
}

// ---- 11. Loop statistics -----------------------------------------------------------

#[test]
fn loop_statistics_grew_by_16_bytes_a_tick() {
    use palpate::ros::stats::{Histogram, Spread};
    let mut h = Histogram::new();
    let mut jitter = Spread::default();
    let bytes = h.memory_bytes();
    // An hour at 1 kHz and more: the memory stays what it was at start-up.
    let mut seed = 1u64;
    for i in 0..4_000_000u64 {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let ns = 50_000 + (seed >> 40) % 200_000 + if i % 1000 == 0 { 40_000_000 } else { 0 };
        h.record(ns);
        jitter.add(ns as f64 * 1e-9);
    }
    assert_eq!(h.memory_bytes(), bytes);
    assert!(bytes < 100_000, "{bytes}");
    assert_eq!(h.len(), 4_000_000);
    // The reported figures are those of the sorted values, within 0.4 %.
    let mut all = Vec::with_capacity(4_000_000);
    let mut seed = 1u64;
    for i in 0..4_000_000u64 {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        all.push(50_000 + (seed >> 40) % 200_000 + if i % 1000 == 0 { 40_000_000 } else { 0 });
    }
    all.sort_unstable();
    for q in [0.5, 0.99] {
        let want = all[((all.len() - 1) as f64 * q) as usize] as f64;
        let got = h.quantile(q) as f64;
        assert!(
            (got - want).abs() <= want / 256.0 + 1.0,
            "q {q}: {got} vs {want}"
        );
    }
    assert_eq!(h.quantile(1.0), *all.last().unwrap());
    assert_eq!(h.max(), *all.last().unwrap());
    let mean = all.iter().map(|&v| v as f64 * 1e-9).sum::<f64>() / all.len() as f64;
    assert!(
        (jitter.mean() - mean).abs() < 1e-12,
        "{} {mean}",
        jitter.mean()
    );
}

// ---- 12. Coverage-guided fuzzing (fuzz/run, AFL++): the other readers --------------

#[test]
fn cdr_samples_decode_as_the_node_reads_them_and_bad_ones_name_the_reader() {
    use palpate::msgs::schema::to_cdr;
    use palpate::msgs::{PoseStamped, SetBoolRequest, TriggerRequest};
    use palpate::ros::wire::{decode_pose, decode_request, ServiceMapping};
    let mut pose = PoseStamped::default();
    pose.header.frame_id = "world".into();
    pose.pose.position.x = 0.25;
    assert_eq!(decode_pose(&to_cdr(&pose)).unwrap(), pose);
    let req = to_cdr(&SetBoolRequest { data: true });
    let r: SetBoolRequest =
        decode_request("pause request", &req, ServiceMapping::Enhanced).unwrap();
    assert!(r.data);
    // Cyclone: rmw_cyclonedds's 16-byte header after the encapsulation header.
    let mut c = req[..4].to_vec();
    c.extend_from_slice(&[7; 8]);
    c.extend_from_slice(&[0, 0, 0, 0, 1, 0, 0, 0]);
    c.extend_from_slice(&req[4..]);
    let r: SetBoolRequest = decode_request("pause request", &c, ServiceMapping::Cyclone).unwrap();
    assert!(r.data);
    let e = decode_request::<TriggerRequest>("reset request", &c[..2], ServiceMapping::Cyclone)
        .unwrap_err()
        .to_string();
    assert!(e.contains("reset request: 2 bytes"), "{e}");
    let e = decode_request::<TriggerRequest>("reset request", &c[..12], ServiceMapping::Cyclone)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("reset request: the cyclone header does not decode"),
        "{e}"
    );
    let mut bad = to_cdr(&pose);
    bad[1] = 0x12;
    let e = decode_pose(&bad).unwrap_err().to_string();
    assert!(
        e.contains("pose: representation identifier [00, 12]"),
        "{e}"
    );
    let cut = to_cdr(&pose);
    let e = decode_pose(&cut[..cut.len() - 3]).unwrap_err().to_string();
    assert!(e.contains("pose: the message does not decode"), "{e}");
}

#[test]
fn a_tool_mesh_with_a_subnormal_coordinate_panicked_parry_building_its_tree() {
    // Found by tests/fuzz_smoke.rs (tool_mesh): 1e-320 m, below f64's normal range,
    // gave parry's binned tree build a subnormal extent, and it indexed a bin with
    // usize::MAX. Such a coordinate is a zero; a tiny normal one stays as it is.
    let dir = tempfile::tempdir().unwrap();
    for (x, want) in [("1e-320", 0.0), ("1e-40", 0.0), ("1e-17", 1e-17)] {
        let p = dir.path().join("tet.obj");
        let obj =
            format!("v 0 0 0\nv {x} 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n");
        write(&p, obj.as_bytes());
        let spec = palpate::contact::tool::ShapeSpec::Mesh {
            path: p,
            scale: 1.0,
        };
        let (shape, _) = spec.build(dir.path()).unwrap();
        let aabb = shape.compute_local_aabb();
        assert_eq!(aabb.mins.x, 0.0, "{x}");
        assert_eq!(aabb.maxs.y, 1.0, "{x}");
        let m = shape.as_trimesh().unwrap();
        let xs: Vec<f64> = m
            .vertices()
            .iter()
            .map(|v| v.x)
            .filter(|&c| c != 0.0)
            .collect();
        assert_eq!(xs, if want == 0.0 { vec![] } else { vec![want] }, "{x}");
    }
}

#[test]
fn tetgen_node_index_past_u32_wrapped_onto_a_real_node() {
    let dir = tempfile::tempdir().unwrap();
    let node = dir.path().join("t.node");
    write(&node, b"4 3 0 0\n0 0 0 0\n1 1 0 0\n2 0 1 0\n3 0 0 1\n");
    // 4294967297 = 2^32 + 1 was read as node 1.
    write(&dir.path().join("t.ele"), b"1 4 0\n0 0 4294967297 2 3\n");
    let e = io::read(&node).unwrap_err().to_string();
    assert!(
        e.contains("t.ele:2") && e.contains("node index 4294967297 is out of range (4 points)"),
        "{e}"
    );
}

/// A VTK XML file with zlib compression: `piece`, with `inline` for its INLINE, and
/// `appended` as the appended data.
fn compressed(kind: &str, open: &str, piece: &str, inline: &str, appended: &str) -> String {
    format!(
        r#"<?xml version="1.0"?>
<VTKFile type="{kind}" version="1.0" byte_order="LittleEndian" header_type="UInt64" compressor="vtkZLibDataCompressor">
<{kind}{open}>{}</{kind}>
<AppendedData encoding="base64">
_{appended}
</AppendedData>
</VTKFile>
"#,
        piece.replace("INLINE", inline)
    )
}

#[test]
fn vtu_and_vti_compression_header_declaring_a_terabyte_aborted_vtkio() {
    let dir = tempfile::tempdir().unwrap();
    // nb 1, nu 2^40, np 2^40, one compressed block of 8 bytes: vtkio allocated
    // nu * (nb - 1) + np = 2^40 bytes ("memory allocation of 1099511627776 bytes
    // failed", the process aborted). A second header declared 2^50 blocks.
    let tera = "AQAAAAAAAAAAAAAAAAEAAAAAAAAAAQAACAAAAAAAAAA=";
    let blocks = "AAAAAAAABAAQAAAAAAAAABAAAAAAAAAACAAAAAAAAAA=";
    let vti = |array: &str| {
        compressed(
            "ImageData",
            r#" WholeExtent="0 1 0 1 0 1" Origin="0 0 0" Spacing="1 1 1""#,
            r#"<Piece Extent="0 1 0 1 0 1"><PointData Scalars="labels">
<DataArray type="UInt8" Name="labels" format="binary">INLINE</DataArray></PointData></Piece>"#,
            array,
            "",
        )
    };
    let f = dir.path().join("tera.vti");
    write(&f, vti(tera).as_bytes());
    let out = from_image_label_1(&f, dir.path());
    fails_with(
        &out,
        &[
            "tera.vti",
            "data array 'labels'",
            "1099511627776 bytes uncompressed",
        ],
    );
    let f = dir.path().join("blocks.vti");
    write(&f, vti(blocks).as_bytes());
    let e = palpate::mesh::image::read(&f, None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("blocks.vti") && e.contains("declares 1125899906842624 blocks"),
        "{e}"
    );
    let vtu = compressed(
        "UnstructuredGrid",
        "",
        r#"<Piece NumberOfPoints="4" NumberOfCells="1"><Points>
<DataArray type="Float64" Name="Points" NumberOfComponents="3" format="appended" offset="0"/></Points><Cells>
<DataArray type="Int64" Name="connectivity" format="appended" offset="0"/>
<DataArray type="Int64" Name="offsets" format="appended" offset="0"/>
<DataArray type="UInt8" Name="types" format="appended" offset="0"/></Cells></Piece>"#,
        "",
        tera,
    );
    let f = dir.path().join("tera.vtu");
    write(&f, vtu.as_bytes());
    let e = io::read(&f).unwrap_err().to_string();
    assert!(
        e.contains("tera.vtu") && e.contains("data array 'Points'") && e.contains("1099511627776"),
        "{e}"
    );
    // An appended array without an offset is at offset 0 to vtkio (the fuzzer's
    // variant: 2 GB resident and 4 s, or the abort).
    let vti = compressed(
        "ImageData",
        r#" WholeExtent="0 1 0 1 0 1" Origin="0 0 0" Spacing="1 1 1""#,
        r#"<Piece Extent="0 1 0 1 0 1"><PointData Scalars="labels">
<DataArray type="UInt8" Name="labels" format="appended"/></PointData></Piece>"#,
        "",
        tera,
    );
    let f = dir.path().join("no_offset.vti");
    write(&f, vti.as_bytes());
    let e = palpate::mesh::image::read(&f, None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no_offset.vti") && e.contains("1099511627776 bytes uncompressed"),
        "{e}"
    );
}

#[test]
fn nrrd_detached_data_file_naming_dev_zero_was_read_until_memory_ran_out() {
    // Found on reading, not by the fuzzer (which does not guess device names): a
    // detached header's `data file` was read whole, whatever it named.
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("zero.nhdr");
    write(
        &f,
        b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: /dev/zero\n\n",
    );
    let e = palpate::mesh::image::read(&f, None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("zero.nhdr")
            && e.contains("data file '/dev/zero'")
            && e.contains("not a regular file"),
        "{e}"
    );
}
