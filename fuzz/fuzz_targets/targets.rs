//! The fuzz targets' bodies, one function per target: what each does with its
//! input. The AFL++ binaries (`fuzz_targets/TARGET.rs`, `fuzz/run`) call them, and
//! so does the main crate's `tests/fuzz_smoke.rs`, which runs each over its seeds
//! and a bounded number of their mutations in every `cargo test` (and so in CI).
//! Both include this file and `common.rs` as modules of their own crate.
#![allow(dead_code)] // each binary uses one of these

use crate::common;

/// A target: what it does with one input.
pub type Target = fn(&[u8]);

/// Every target by name, in the order `fuzz/run` runs them.
pub const ALL: [(&str, Target); 11] = [
    ("scene_yaml", scene_yaml),
    ("gmsh", gmsh),
    ("tetgen", tetgen),
    ("vtk", vtk),
    ("vtu", vtu),
    ("tool_mesh", tool_mesh),
    ("nifti", nifti),
    ("nrrd", nrrd),
    ("vti", vti),
    ("mcap", mcap),
    ("cdr", cdr),
];

/// A scene file, and `--set` overrides: the input is the YAML text, then, after a
/// NUL byte, one `key.path=value` override per line. Parsed and built as
/// `simulate --scene` builds it (relative paths from launch_configs/scenes).
pub fn scene_yaml(data: &[u8]) {
    let (text, sets) = common::split_nul(data);
    let (Ok(text), Ok(sets)) = (
        std::str::from_utf8(text),
        std::str::from_utf8(sets.unwrap_or(&[])),
    ) else {
        return;
    };
    let overrides: Vec<String> = sets.lines().map(str::to_string).collect();
    if let Ok((file, _)) = palpate::scene::parse_as_run(text, "fuzz.yaml", &overrides) {
        let _ = palpate::scene::build(file, text, "fuzz.yaml", &scenes());
    }
}

/// The bundled scenes' folder, from the fuzz crate or from the main one.
fn scenes() -> std::path::PathBuf {
    let here = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let main = here.join("launch_configs/scenes");
    if main.is_dir() {
        main
    } else {
        here.join("../launch_configs/scenes")
    }
}

/// A Gmsh 4.1 file, ASCII or binary, as `palpate mesh info` reads it.
pub fn gmsh(data: &[u8]) {
    let _ = palpate::mesh::io::gmsh::parse(data, std::path::Path::new("fuzz.msh"));
}

/// A TetGen pair as `palpate mesh info x.node` reads it: the input is the `.node`
/// text, a NUL byte, then the `.ele` text.
pub fn tetgen(data: &[u8]) {
    let (node, ele) = common::split_nul(data);
    let p = common::file("fuzz.node", node);
    common::file("fuzz.ele", ele.unwrap_or(&[]));
    let _ = palpate::mesh::io::read(&p);
}

/// A VTK legacy file (`.vtk`, ASCII or binary), as `palpate mesh info` reads it.
pub fn vtk(data: &[u8]) {
    let _ = palpate::mesh::io::read(common::file("fuzz.vtk", data));
}

/// A VTK XML unstructured grid (`.vtu`: inline ASCII, base64, raw appended or
/// zlib-compressed data), as `palpate mesh info` reads it.
pub fn vtu(data: &[u8]) {
    let _ = palpate::mesh::io::read(common::file("fuzz.vtu", data));
}

/// A tool's surface mesh, as a scene's `shape: {mesh: {path: ...}}` builds it (read,
/// then handed to parry as a triangle mesh): the first byte picks the format (even:
/// STL, ASCII or binary; odd: Wavefront OBJ), the rest is the file.
pub fn tool_mesh(data: &[u8]) {
    let Some((&pick, body)) = data.split_first() else {
        return;
    };
    let name = if pick % 2 == 0 {
        "fuzz.stl"
    } else {
        "fuzz.obj"
    };
    let spec = palpate::contact::tool::ShapeSpec::Mesh {
        path: common::file(name, body),
        scale: 1.0,
    };
    let _ = spec.build(common::dir());
}

/// A NIfTI-1 label map, as `palpate mesh from-image` reads it: the first byte picks
/// the name (even: `.nii`, odd: `.nii.gz`, which the reader decompresses), the rest
/// is the file.
pub fn nifti(data: &[u8]) {
    let Some((&pick, body)) = data.split_first() else {
        return;
    };
    let name = if pick % 2 == 0 {
        "fuzz.nii"
    } else {
        "fuzz.nii.gz"
    };
    let _ = palpate::mesh::image::read(common::file(name, body), None);
}

/// A NRRD label map, as `palpate mesh from-image` reads it. The first byte picks the
/// layout: even, the rest is an attached `.nrrd` file; odd, the rest is a detached
/// header (`.nhdr`), a NUL byte, then the file `fuzz.raw` beside it, which a header's
/// `data file: fuzz.raw` names (the seeds do; the fuzzer may name others).
pub fn nrrd(data: &[u8]) {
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
}

/// A VTK XML ImageData label map (`.vti`), as `palpate mesh from-image` reads it.
pub fn vti(data: &[u8]) {
    let _ = palpate::mesh::image::read(common::file("fuzz.vti", data), None);
}

/// A recording, as `mcap info`, `mcap recover` and `replay` read it.
pub fn mcap(data: &[u8]) {
    let _ = palpate::record::read::read_bytes(data);
}

/// A sample as the node's DDS readers get it (the serialized payload of a DATA
/// submessage: encapsulation header, then the body), decoded as they decode it
/// (`palpate::ros::wire`). The first byte picks the reader, modulo 7: 0 a tool's
/// pose (then validated and encoded for the recording, as the input task does);
/// 1-3 the `reset` request (`std_srvs/Trigger`) and 4-6 the `pause` request
/// (`std_srvs/SetBool`), under the enhanced, cyclone and basic service mappings.
pub fn cdr(data: &[u8]) {
    use palpate::msgs::{SetBoolRequest, TriggerRequest};
    use palpate::ros::wire::{decode_pose, decode_request, ServiceMapping};
    let Some((&pick, sample)) = data.split_first() else {
        return;
    };
    let mapping = [
        ServiceMapping::Enhanced,
        ServiceMapping::Cyclone,
        ServiceMapping::Basic,
    ];
    match pick % 7 {
        0 => {
            if let Ok(msg) = decode_pose(sample) {
                let (p, q) = (msg.pose.position, msg.pose.orientation);
                let _ =
                    palpate::contact::pose::validate_pose([p.x, p.y, p.z], [q.x, q.y, q.z, q.w]);
                let _ = palpate::msgs::schema::to_cdr(&msg);
            }
        }
        k @ 1..=3 => {
            let _ =
                decode_request::<TriggerRequest>("reset request", sample, mapping[k as usize - 1]);
        }
        k => {
            let _ =
                decode_request::<SetBoolRequest>("pause request", sample, mapping[k as usize - 4]);
        }
    }
}
