//! `palpate mcap export` and `simulate --vtu-every` (issue 16): the VTU series read
//! back with Palpate's own reader, the CSV files with a strict one. The Python side
//! (meshio, an independent reader) is `tests/interop/export.py`.

mod common;
use common::*;

#[test]
fn export_writes_a_paraview_series_and_csv_tables_of_a_recording() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("demo.mcap");
    let o = palpate(&[
        "simulate",
        "--scene",
        "launch_configs/scenes/box_demo.yaml",
        "--steps",
        "120",
        "--record",
        rec.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (vtu, csv) = (dir.path().join("vtu"), dir.path().join("csv"));
    let o = palpate(&[
        "mcap",
        "export",
        rec.to_str().unwrap(),
        "--vtu",
        vtu.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // 120 ticks at a mesh state every 17: ticks 17, 34, .. 119.
    assert_eq!(r["frames"], 7, "{r}");
    assert_eq!(r["stress"], true);
    let pvd = std::fs::read_to_string(vtu.join("session.pvd")).unwrap();
    assert_eq!(pvd.matches("<DataSet ").count(), 7, "{pvd}");
    assert!(pvd.contains("file=\"frame_000119.vtu\""), "{pvd}");
    // Palpate's own reader reads the last frame: the deformed mesh of box_demo.
    let last = vtu.join("frame_000119.vtu");
    let m = palpate::mesh::io::read(&last).unwrap();
    let rest = palpate::scene::load(scene("box_demo")).unwrap();
    assert_eq!(m.tets, rest.sim.model.mesh.tets);
    assert_eq!(m.nodes.len(), rest.sim.model.mesh.nodes.len());
    let moved = m
        .nodes
        .iter()
        .zip(&rest.sim.model.mesh.nodes)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    assert!(moved > 1e-6 && moved < 0.01, "largest displacement {moved}");
    let text = std::fs::read_to_string(&last).unwrap();
    for field in ["displacement", "velocity", "stress", "von_mises"] {
        assert!(
            text.contains(&format!("Name=\"{field}\"")),
            "{field} missing"
        );
    }
    let (h, rows) = strict_csv(&csv.join("wrenches.csv"));
    assert_eq!(h[..4], ["tick", "log_time_ns", "stamp_s", "tool"]);
    assert_eq!(rows.len(), 120);
    assert_eq!(rows[119][0], "120");
    let (_, rows) = strict_csv(&csv.join("contacts.csv"));
    assert_eq!(rows.len(), 7);
    let (h, rows) = strict_csv(&csv.join("events.csv"));
    assert_eq!(h.len(), 14);
    assert!(rows.is_empty());
}

#[test]
fn export_refuses_what_it_cannot_do_with_a_reason() {
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"no mcap here").unwrap();
    for (args, says) in [
        (
            vec!["mcap", "export", junk.to_str().unwrap()],
            "nothing to export",
        ),
        (
            vec!["mcap", "export", junk.to_str().unwrap(), "--csv", "x"],
            "not an MCAP file",
        ),
    ] {
        let o = palpate(&args);
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{e}");
        assert!(e.contains(says) && e.contains("junk.mcap"), "{e}");
        assert!(!e.contains("panicked"), "{e}");
    }
}

#[test]
fn simulate_writes_the_stress_and_a_pvd_beside_its_frames() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("frames");
    let o = palpate(&[
        "simulate",
        "--scene",
        "launch_configs/scenes/box_demo.yaml",
        "--steps",
        "20",
        "--vtu-every",
        "10",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let pvd = std::fs::read_to_string(out.join("session.pvd")).unwrap();
    assert!(pvd.contains("frame_000010.vtu") && pvd.contains("frame_000020.vtu"));
    let text = std::fs::read_to_string(out.join("frame_000020.vtu")).unwrap();
    assert!(text.contains("Name=\"stress\"") && text.contains("Name=\"von_mises\""));
    palpate::mesh::io::read(out.join("frame_000020.vtu")).unwrap();
}
