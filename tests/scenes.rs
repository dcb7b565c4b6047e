//! Scene files: the bundled ones load and run; bad ones fail with the key and line.

mod common;
use common::*;
use palpate::scene::{self, SceneError};
use std::path::Path;

fn err(text: &str) -> String {
    match scene::from_str(text, "test.yaml", Path::new(".")) {
        Ok(_) => panic!("scene should have failed:\n{text}"),
        Err(e) => e.to_string(),
    }
}

const GOOD: &str = "name: t
mesh:
  box: { min: [0, 0, 0], max: [0.01, 0.01, 0.01], cells: [2, 2, 2] }
mass: { density: 1000 }
material:
  spring: { law: linear, k: 10 }
solver: { dt: 0.001 }
";

#[test]
fn bundled_scenes_load_and_step_deterministically() {
    let dir = root().join("launch_configs/scenes");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
        .map(|p| p.file_stem().unwrap().to_string_lossy().to_string())
        .collect();
    names.sort();
    assert!(names.len() >= 8, "{names:?}");
    for name in names.iter().map(String::as_str) {
        let mut hashes = vec![];
        for _ in 0..2 {
            let mut sc = scene::load(scene(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
            for _ in 0..30 {
                sc.drive_tools();
                sc.sim.step();
            }
            assert!(sc.sim.state.is_finite(), "{name}");
            hashes.push(sc.sim.state.hash());
        }
        assert_eq!(hashes[0], hashes[1], "{name} is not deterministic");
    }
}

#[test]
fn good_scene_builds() {
    let sc = scene::from_str(GOOD, "t", Path::new(".")).unwrap();
    assert_eq!(sc.sim.model.node_count(), 27);
}

#[test]
fn unknown_key_is_named_with_its_line() {
    let e = err(&GOOD.replace("solver: { dt: 0.001 }", "solver: { dt: 0.001, dtt: 2 }"));
    assert!(
        e.contains("unknown field `dtt`") && e.contains("line 7"),
        "{e}"
    );
}

#[test]
fn nan_negative_and_zero_values_are_rejected_with_key_and_line() {
    let e = err(&GOOD.replace("dt: 0.001", "dt: .nan"));
    assert!(e.contains("solver.dt") && e.contains("test.yaml:7"), "{e}");
    let e = err(&GOOD.replace("k: 10", "k: -10"));
    assert!(
        e.contains("material.spring.k") && e.contains("test.yaml:6"),
        "{e}"
    );
    let e = err(&GOOD.replace("density: 1000", "density: 0"));
    assert!(e.contains("mass.density"), "{e}");
    let e = err(&GOOD.replace("max: [0.01, 0.01, 0.01]", "max: [0.01, .inf, 0.01]"));
    assert!(e.contains("mesh.box.max"), "{e}");
}

#[test]
fn malformed_yaml_and_missing_files_are_errors() {
    let e = err("name: [unclosed\n");
    assert!(e.contains("line"), "{e}");
    let e = err(&GOOD.replace(
        "box: { min: [0, 0, 0], max: [0.01, 0.01, 0.01], cells: [2, 2, 2] }",
        "file: { path: nowhere.msh }",
    ));
    assert!(e.contains("nowhere.msh"), "{e}");
    assert!(matches!(
        scene::load("/nonexistent/scene.yaml"),
        Err(SceneError::Io { .. })
    ));
}

#[test]
fn units_convert_to_si() {
    let mm = "name: t
units: { length: mm, mass: g, time: ms }
mesh:
  box: { min: [0, 0, 0], max: [10, 10, 10], cells: [2, 2, 2] }
mass: { per_node: 2 }
material:
  spring: { law: linear, k: 3 }
solver: { dt: 0.5 }
gravity: [0, 0, -9.81e-3]
";
    let sc = scene::from_str(mm, "t", Path::new(".")).unwrap();
    let p = &sc.sim.params;
    assert!((p.dt - 5e-4).abs() < 1e-18);
    // k: 3 g/ms^2 = 3e-3 kg / 1e-6 s^2 = 3e3 N/m.
    assert!((p.spring.small_strain_stiffness() - 3e3).abs() < 1e-9);
    assert!((sc.sim.model.mass[0] - 2e-3).abs() < 1e-18);
    // 9.81e-3 mm/ms^2 = 9.81 m/s^2.
    assert!((p.gravity.z + 9.81).abs() < 1e-12);
    assert!((sc.sim.model.mesh.bounds().1.x - 0.01).abs() < 1e-15);
    let e = err(&mm.replace("length: mm", "length: furlong"));
    assert!(e.contains("furlong"), "{e}");
}

#[test]
fn the_common_scene_is_the_one_the_peers_ran() {
    let sc = scene::load(scene("common_block")).unwrap();
    let m = &sc.sim.model;
    assert_eq!(m.node_count(), 2541);
    assert_eq!(m.tets.nodes.len(), 12_000);
    assert_eq!(m.springs.ends.len(), 15_540);
    assert_eq!(m.fixed.iter().filter(|f| **f).count(), 231);
    assert!((m.total_mass - 1000.0 * 0.1 * 0.05 * 0.05).abs() < 1e-9);
    assert_eq!(sc.sim.params.dt, 1e-3);
}
