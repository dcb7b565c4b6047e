//! The binary as a user runs it.

mod common;
use common::*;

#[test]
fn seed_example_runs_1000_steps_within_the_strain_limit() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    let out = palpate(&[
        "simulate",
        "--scene",
        "launch_configs/scenes/seed_example.yaml",
        "--steps",
        "1000",
        "--report",
        report.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["finite"], true);
    assert_eq!(r["steps"], 1000);
    // The documented tolerance: tau0 + 1e-6 when every substep's sweeps converged.
    assert_eq!(r["unconverged_substeps"], 0);
    let s = r["max_strain"].as_f64().unwrap();
    assert!(s <= 0.2 + 1e-6 && s > 0.19, "max_strain {s}");
    assert!(r["max_bend_deg"].as_f64().unwrap() <= 30.0 + 1e-4);
    for key in [
        "nodes",
        "tets",
        "springs",
        "surface_triangles",
        "dt",
        "step_time_us",
        "volume_change",
        "kinetic_energy",
        "violated_before_projection",
    ] {
        assert!(!r[key].is_null(), "report lacks {key}");
    }
    assert!(r["step_time_us"]["median"].as_f64().unwrap() > 0.0);
    assert!(
        r["step_time_us"]["p99"].as_f64().unwrap() >= r["step_time_us"]["median"].as_f64().unwrap()
    );
}

#[test]
fn mesh_info_works_on_every_bundled_mesh() {
    let dir = root().join("launch_configs/meshes");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        let ext = p.extension().and_then(|e| e.to_str()).unwrap_or("");
        if !["msh", "vtu", "vtk", "node"].contains(&ext) {
            continue;
        }
        let out = palpate(&["mesh", "info", p.to_str().unwrap(), "--json"]);
        assert!(
            out.status.success(),
            "{}: {}",
            p.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        let s: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(s["inverted"], 0);
        assert_eq!(s["euler_characteristic"], 2);
        n += 1;
    }
    assert!(n >= 3, "expected bundled meshes in {}", dir.display());
}

#[test]
fn convert_and_vtu_frames() {
    let dir = tempfile::tempdir().unwrap();
    let out_msh = dir.path().join("seed.msh");
    let o = palpate(&[
        "mesh",
        "convert",
        "launch_configs/meshes/seed_blob.vtu",
        out_msh.to_str().unwrap(),
        "--binary",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::read(&out_msh)
        .unwrap()
        .starts_with(b"$MeshFormat\n4.1 1 8"));
    let frames = dir.path().join("frames");
    let o = palpate(&[
        "simulate",
        "--scene",
        "launch_configs/scenes/cantilever.yaml",
        "--steps",
        "20",
        "--vtu-every",
        "10",
        "--out",
        frames.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let f = frames.join("frame_000020.vtu");
    let text = std::fs::read_to_string(&f).unwrap();
    assert!(text.contains("displacement") && text.contains("UnstructuredGrid"));
    palpate::mesh::io::read(&f).unwrap();
}

#[test]
fn a_bad_scene_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.yaml");
    std::fs::write(&p, "name: x\nmesh: { box: { min: [0,0,0], max: [1,1,1], cells: [1,1,1] } }\nmass: { density: -1 }\nmaterial: { spring: { law: linear, k: 1 } }\nsolver: { dt: 0.1 }\n").unwrap();
    let o = palpate(&["simulate", "--scene", p.to_str().unwrap(), "--steps", "1"]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("mass.density") && e.contains("bad.yaml:3"),
        "{e}"
    );
    assert!(!e.contains("panicked"), "{e}");
}

#[test]
fn box_indent_reports_the_opposing_force_and_the_balance() {
    let dir = tempfile::tempdir().unwrap();
    let (report, csv) = (dir.path().join("r.json"), dir.path().join("f.csv"));
    let out = palpate(&[
        "simulate",
        "--scene",
        "launch_configs/scenes/box_indent.yaml",
        "--steps",
        "3000",
        "--report",
        report.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let tool = &r["tools"][0];
    assert_eq!(tool["name"], "probe");
    // The ball presses down; the tissue's force on it points up.
    assert!(tool["force"][2].as_f64().unwrap() > 0.05, "{tool}");
    assert!(tool["max_force"].as_f64().unwrap() >= tool["force"][2].as_f64().unwrap());
    assert!(tool["contact_points"].as_u64().unwrap() > 0);
    assert!(!tool["torque"].is_null());
    assert!(r["total_mass"].as_f64().unwrap() > 0.0);
    assert!(r["support_reaction"][2].as_f64().unwrap() > 0.0);
    assert!(
        r["balance_relative"].as_f64().unwrap() <= 0.01,
        "{}",
        r["balance_relative"]
    );
    let (header, rows) = strict_csv(&csv);
    assert_eq!(header.join(","), "t,fx,fy,fz,tx,ty,tz,depth,tool");
    assert_eq!(rows.len(), 3000);
    let last_fz: f64 = rows.last().unwrap()[3].parse().unwrap();
    assert!(last_fz > 0.05);
}

#[test]
fn organ_probe_runs_stably_with_contact() {
    let out = palpate(&[
        "simulate",
        "--scene",
        "launch_configs/scenes/organ_probe.yaml",
        "--steps",
        "2500",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["finite"], true);
    assert_eq!(r["quarantined_nodes"], 0);
    assert_eq!(r["inverted_tets"], 0);
    assert_eq!(r["unconverged_substeps"], 0);
    assert!(
        r["kinetic_energy"].as_f64().unwrap() < 1e-9,
        "{}",
        r["kinetic_energy"]
    );
    let f = r["tools"][0]["max_force"].as_f64().unwrap();
    assert!(
        f > 0.005,
        "the probe should have pressed the organ: max force {f}"
    );
    assert!(r["max_strain"].as_f64().unwrap() < 0.3);
}

#[test]
fn mesh_from_image_cli() {
    let dir = tempfile::tempdir().unwrap();
    let n = 12usize;
    let mut data = vec![0u8; n * n * n];
    for k in 2..9 {
        for j in 3..10 {
            for i in 2..10 {
                data[i + n * (j + n * k)] = 5;
            }
        }
    }
    let mut bytes = format!("NRRD0004\ntype: uint8\ndimension: 3\nsizes: {n} {n} {n}\nencoding: raw\nspacings: 2 2 2\n\n").into_bytes();
    bytes.extend_from_slice(&data);
    let img = dir.path().join("box.nrrd");
    std::fs::write(&img, bytes).unwrap();
    let mesh = dir.path().join("box.vtu");
    let o = palpate(&[
        "mesh",
        "from-image",
        img.to_str().unwrap(),
        "--label",
        "5",
        "--json",
        "--out",
        mesh.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["meshing"]["label_voxels"], 8 * 7 * 7);
    assert!(r["meshing"]["volume_error"].as_f64().unwrap().abs() < 0.05);
    assert_eq!(r["quality"]["inverted"], 0);
    palpate::mesh::io::read(&mesh).unwrap();
    let o = palpate(&[
        "mesh",
        "from-image",
        img.to_str().unwrap(),
        "--label",
        "4",
        "--out",
        mesh.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("label 4 is absent") && e.contains("5 (392 voxels)"),
        "{e}"
    );
    // --surface-tolerance: a number of voxels or `off`; anything else is refused.
    for (tol, ok) in [
        ("off", true),
        ("2.5", true),
        ("0", false),
        ("nan", false),
        ("far", false),
    ] {
        let o = palpate(&[
            "mesh",
            "from-image",
            img.to_str().unwrap(),
            "--label",
            "5",
            &format!("--surface-tolerance={tol}"),
            "--json",
            "--out",
            mesh.to_str().unwrap(),
        ]);
        assert_eq!(
            o.status.success(),
            ok,
            "{tol}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        if ok {
            let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
            // A box on the lattice's planes needs no refinement at either tolerance.
            assert!(r["meshing"].get("refinement").is_none(), "{tol}");
        } else {
            let e = String::from_utf8_lossy(&o.stderr);
            assert!(e.contains("--surface-tolerance") && e.contains(tol), "{e}");
        }
    }
}

#[test]
fn quick_benches_write_their_csv_and_plots() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path();
    for (kind, files, header) in [
        (
            "accuracy",
            vec![
                "accuracy.csv",
                "calibration.csv",
                "pareto.svg",
                "pareto.png",
            ],
            "scene,setting,dt,substeps,iterations,stable,wall_per_sim_s",
        ),
        (
            "stability",
            vec![
                "stability.csv",
                "stability_neo_hookean_symplectic_Euler_constraints_on.svg",
                "stability_neo_hookean_symplectic_Euler_constraints_on.png",
                "stability_springs_symplectic_Euler_constraints_off.png",
                "stability_corotated_backward_Euler_constraints_off.png",
            ],
            "setup,nu,constraints,scenario,dt,stiffness,blew_up,limited,held_by_limits",
        ),
        (
            "press",
            vec!["press.csv", "press.svg", "press.png"],
            "cell_m,tets,depth_m,linear_fem_contact_n,neo_hookean_contact_n,hertz_n,palpate_n",
        ),
        (
            "speed",
            vec!["speed.csv", "speed.svg", "speed.png"],
            "tets,variant,threads,step_ms",
        ),
        (
            "record",
            vec!["record.csv"],
            "scene,tets,ticks,wall_ms_off,wall_ms_on",
        ),
    ] {
        let o = palpate(&["bench", kind, "--quick", "--out", out.to_str().unwrap()]);
        assert!(
            o.status.success(),
            "{kind}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        if kind == "accuracy" {
            // The quick run says what it measures instead of reading as a failure.
            let text = String::from_utf8_lossy(&o.stdout);
            assert!(text.contains("quick mode:"), "{text}");
            assert!(
                !text.contains("NaN") && !text.contains("came within"),
                "{text}"
            );
        }
        for f in &files {
            let p = out.join(f);
            assert!(
                p.metadata().map(|m| m.len() > 100).unwrap_or(false),
                "{kind} did not write {f}"
            );
        }
        let csv = std::fs::read_to_string(out.join(files[0])).unwrap();
        assert!(
            csv.starts_with(header),
            "{kind}: {}",
            &csv[..80.min(csv.len())]
        );
        assert!(csv.lines().count() > 1);
        if let Some(png) = files.iter().find(|f| f.ends_with(".png")) {
            let png = std::fs::read(out.join(png)).unwrap();
            assert_eq!(&png[1..4], b"PNG");
        }
    }
    // Every CSV the harness wrote (speed_settings.csv, model_error.csv and the others
    // too) parses with a strict reader, with a row per setting.
    let mut n = 0;
    for e in std::fs::read_dir(out).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "csv") {
            let (_, rows) = strict_csv(&p);
            assert!(!rows.is_empty(), "{} has no rows", p.display());
            n += 1;
        }
    }
    assert!(n >= 8, "only {n} CSV files in {}", out.display());
}

/// The CSV files of the bench results in docs/bench parse with a strict reader, and
/// the setting names with a comma in them come out whole.
#[test]
fn committed_bench_csv_files_parse_strictly() {
    let dir = root().join("docs/bench");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "csv") {
            let (header, rows) = strict_csv(&p);
            if let Some(i) = header.iter().position(|h| h == "setting") {
                assert!(
                    rows.iter().any(|r| r[i].contains(", ")),
                    "{}: no setting with a comma came out whole",
                    p.display()
                );
            }
            n += 1;
        }
    }
    assert!(n >= 8, "only {n} CSV files in {}", dir.display());
}
