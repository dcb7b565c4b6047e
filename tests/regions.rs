//! Regions of one mesh with materials of their own (`material.regions`, issue 13
//! item 4): the physics of a two-material column against its analytic solution, the
//! bundled inclusion scene's probe force, and the errors a wrong key gets.

mod common;
use palpate::mesh::generate::{box_grid, CellSplit};
use palpate::mesh::{io, Vec3};
use palpate::scene;
use std::path::Path;

/// A 10 x 10 x 40 mm column, 2 x 2 x 8 cells of six tets, its lower half region 1
/// and its upper half region 2, written to `dir/column.msh`.
fn column(dir: &Path) {
    let m = box_grid(
        Vec3::zeros(),
        Vec3::new(0.01, 0.01, 0.04),
        [2, 2, 8],
        CellSplit::Six,
    )
    .unwrap();
    let tags = m
        .tets
        .iter()
        .map(|t| {
            let z: f64 = t.iter().map(|&v| m.nodes[v as usize].z).sum::<f64>() / 4.0;
            if z < 0.02 {
                1
            } else {
                2
            }
        })
        .collect();
    let m = m.with_regions(tags, "column").unwrap();
    io::write(&m, dir.join("column.msh"), None).unwrap();
}

fn column_scene(regions: &str) -> String {
    format!(
        "name: column
mesh: {{ file: {{ path: column.msh }} }}
mass: {{ density: 1000 }}
fixed:
  - plane: {{ point: [0, 0, 0], normal: [0, 0, 1], tolerance: 1.0e-9 }}
material:
  model: corotated
  young_modulus: 5000
  poisson_ratio: 0.0
  damping: {{ b0: 0.002, b1: 0 }}
  drag: 20
{regions}
solver: {{ dt: 0.001, substeps: 4 }}
gravity: [0, 0, -0.981]
tools: []
"
    )
}

/// The top's settled sag, mean over the top nodes (m, positive down).
fn sag(text: &str, dir: &Path) -> (f64, f64) {
    let mut sc = scene::from_str(text, "column.yaml", dir).unwrap();
    for _ in 0..2500 {
        sc.sim.step();
    }
    let m = &sc.sim.model;
    let top: Vec<usize> = (0..m.mesh.nodes.len())
        .filter(|&i| m.mesh.nodes[i].z > 0.04 - 1e-9)
        .collect();
    let s = top
        .iter()
        .map(|&i| m.mesh.nodes[i].z - sc.sim.state.x[i].z)
        .sum::<f64>()
        / top.len() as f64;
    (s, m.total_mass)
}

/// A column of two materials in series under its own weight, nu = 0 (so the 3D
/// solution is the 1D one): the lower half E1 = 5 kPa, rho1 = 1000 kg/m^3, the upper
/// E2 = 20 kPa, rho2 = 500 kg/m^3, height H = 40 mm, interface at L = 20 mm, gravity
/// g = 0.981 m/s^2 (strain below 0.5 %). The stress at height z is the weight above
/// it, `sigma(z) = g int_z^H rho`, and the top sags by `int_0^H sigma / E`:
/// `u = g (rho2 (H - L) L + rho1 L^2 / 2) / E1 + g rho2 (H - L)^2 / (2 E2)`
/// = 0.0834 mm, against 0.157 mm for the column all of material 1. The FEM top sag
/// must be within 3 % of it, and the total mass the regions' sum.
#[test]
fn a_two_material_column_sags_as_the_analytic_solution() {
    let dir = tempfile::tempdir().unwrap();
    column(dir.path());
    let (g, h, l) = (0.981, 0.04, 0.02);
    let (e1, e2, r1, r2) = (5000.0, 20000.0, 1000.0, 500.0);
    let exact =
        g * (r2 * (h - l) * l + r1 * l * l / 2.0) / e1 + g * r2 * (h - l) * (h - l) / (2.0 * e2);
    let (two, mass) = sag(
        &column_scene("  regions:\n    2: { young_modulus: 20000, density: 500 }"),
        dir.path(),
    );
    let uniform_exact = g * r1 * h * h / (2.0 * e1);
    let (one, mass1) = sag(&column_scene(""), dir.path());
    eprintln!(
        "two materials: sag {:.4} mm (analytic {:.4}); one: {:.4} mm (analytic {:.4})",
        two * 1e3,
        exact * 1e3,
        one * 1e3,
        uniform_exact * 1e3
    );
    assert!((two / exact - 1.0).abs() < 0.03, "{two} vs {exact}");
    // The bench's linear FEM reference takes the regions too (same mesh, same sag).
    let mut sc = scene::from_str(
        &column_scene("  regions:\n    2: { young_modulus: 20000, density: 500 }"),
        "column.yaml",
        dir.path(),
    )
    .unwrap();
    sc.sim.step();
    let m = &sc.sim.model;
    let sol = palpate::bench::fem::StaticFem::gravity_sag(m, e1, 0.0, Vec3::new(0.0, 0.0, -g));
    let top: Vec<usize> = (0..m.mesh.nodes.len())
        .filter(|&i| m.mesh.nodes[i].z > h - 1e-9)
        .collect();
    let fem = -top.iter().map(|&i| sol.u[i].z).sum::<f64>() / top.len() as f64;
    assert!(
        (fem / exact - 1.0).abs() < 0.03,
        "FEM reference {fem} vs {exact}"
    );
    assert!(
        (one / uniform_exact - 1.0).abs() < 0.03,
        "{one} vs {uniform_exact}"
    );
    let v = 0.01 * 0.01 * 0.02;
    assert!((mass - (r1 + r2) * v).abs() < 1e-9 * mass, "{mass}");
    assert!((mass1 - 2.0 * r1 * v).abs() < 1e-9 * mass1, "{mass1}");
}

/// The settled positions of a scene (2,500 steps of 1 ms) and its model.
fn settle(text: &str, dir: &Path) -> (Vec<Vec3>, palpate::model::Model) {
    let mut sc = scene::from_str(text, "column.yaml", dir).unwrap();
    for _ in 0..2500 {
        sc.sim.step();
    }
    (sc.sim.state.x.clone(), sc.sim.model.clone())
}

/// The width strain of the column at height `z` (m) under the displacement `u`:
/// the mean x displacement of the nodes on its face x = 10 mm at that height minus
/// that of its face x = 0, over the width.
fn width_strain(m: &palpate::model::Model, u: &[Vec3], z: f64) -> f64 {
    let face = |x: f64| {
        let v: Vec<f64> = (0..u.len())
            .filter(|&i| {
                let p = m.mesh.nodes[i];
                (p.z - z).abs() < 1e-9 && (p.x - x).abs() < 1e-9
            })
            .map(|i| u[i].x)
            .collect();
        assert!(!v.is_empty());
        v.iter().sum::<f64>() / v.len() as f64
    };
    (face(0.01) - face(0.0)) / 0.01
}

/// The column with its upper half (region 2) of Poisson's ratio 0.45 of its own and
/// the lower of the material's 0, one Young's modulus (5 kPa) and density: under its
/// own weight a slice at height z carries the uniaxial stress
/// `sigma = rho g (H - z)`, so at z = 30 mm the upper half widens by
/// `nu sigma / E = 8.8e-4` and at z = 10 mm the lower half not at all. The bench's
/// linear FEM reference on the same mesh shows that (to 3 %; it is 0.6 % off, the
/// interface and the clamp being a width away), and nothing without the region's
/// ratio; the FEM materials settled under gravity (corotated tet by tet, stable
/// Neo-Hookean in the lane kernel, and in backward Euler) give the reference's
/// widening and sag to 1 % (they are within 0.1 %).
#[test]
fn a_region_of_its_own_poisson_ratio_widens_as_its_ratio_says() {
    let dir = tempfile::tempdir().unwrap();
    column(dir.path());
    let (g, h, rho, e, nu2) = (0.981, 0.04, 1000.0, 5000.0, 0.45);
    let own = "  regions:\n    2: { young_modulus: 5000, poisson_ratio: 0.45 }";
    let exact = nu2 * rho * g * (h - 0.03) / e;
    let sc = scene::from_str(&column_scene(own), "column.yaml", dir.path()).unwrap();
    let m = &sc.sim.model;
    let reference = |m: &palpate::model::Model| {
        palpate::bench::fem::StaticFem::gravity_sag(m, e, 0.0, Vec3::new(0.0, 0.0, -g)).u
    };
    let uref = reference(m);
    let (upper, lower) = (width_strain(m, &uref, 0.03), width_strain(m, &uref, 0.01));
    let shared = scene::from_str(&column_scene(""), "column.yaml", dir.path()).unwrap();
    let u0 = reference(&shared.sim.model);
    let upper0 = width_strain(&shared.sim.model, &u0, 0.03);
    let top: Vec<usize> = (0..m.mesh.nodes.len())
        .filter(|&i| m.mesh.nodes[i].z > h - 1e-9)
        .collect();
    let sag = |u: &[Vec3]| -top.iter().map(|&i| u[i].z).sum::<f64>() / top.len() as f64;
    eprintln!(
        "reference: upper half widens {upper:.3e} (nu sigma / E = {exact:.3e}), lower {lower:.3e}; without the region's ratio {upper0:.3e}; sag {:.4} mm",
        sag(&uref) * 1e3
    );
    assert!((upper / exact - 1.0).abs() < 0.03, "{upper} vs {exact}");
    assert!(lower.abs() < 0.03 * exact, "{lower}");
    assert!(upper0.abs() < 0.03 * exact, "{upper0}");
    for (model, solver) in [
        ("corotated", "substeps: 4"),
        ("neo_hookean", "substeps: 4"),
        ("neo_hookean", "substeps: 1, integrator: backward_euler"),
    ] {
        let text = column_scene(own)
            .replace("model: corotated", &format!("model: {model}"))
            .replace("substeps: 4", solver);
        let model = format!("{model}, {solver}");
        let (x, m) = settle(&text, dir.path());
        let u: Vec<Vec3> = x.iter().zip(&m.mesh.nodes).map(|(x, p)| x - p).collect();
        let (w, s) = (width_strain(&m, &u, 0.03), sag(&u));
        eprintln!(
            "{model}: upper half widens {w:.3e} (reference {upper:.3e}), sag {:.4} mm (reference {:.4})",
            s * 1e3,
            sag(&uref) * 1e3
        );
        assert!((w / upper - 1.0).abs() < 0.01, "{model}: {w} vs {upper}");
        assert!((s / sag(&uref) - 1.0).abs() < 0.01, "{model}: sag {s}");
    }
}

/// With the seed's springs a region's own Poisson's ratio sets its tets' volume
/// springs: each adds the bulk modulus the springs lack,
/// `K_extra = E / (3 (1 - 2 nu)) - 2 E / 3`, as `k3 = K_extra / V0` (none at
/// nu = 1/4 or below).
#[test]
fn springs_take_a_region_ratio_in_their_volume_springs() {
    let dir = tempfile::tempdir().unwrap();
    column(dir.path());
    let text = column_scene("  regions:\n    2: { young_modulus: 5000, poisson_ratio: 0.45 }")
        .replace(
            "model: corotated",
            "model: springs\n  spring: { law: linear }",
        )
        .replace("poisson_ratio: 0.0", "poisson_ratio: 0.3");
    let sc = scene::from_str(&text, "column.yaml", dir.path()).unwrap();
    let t = &sc.sim.model.tets;
    let e = 5000.0;
    let k_extra = |nu: f64| e / (3.0 * (1.0 - 2.0 * nu)) - 2.0 * e / 3.0;
    let regions = &sc.sim.model.mesh.regions;
    for (k, &r) in regions.iter().enumerate() {
        let nu = if r == 2 { 0.45 } else { 0.3 };
        let want = k_extra(nu) / t.rest_volume[k];
        assert!((t.k3_scale[k] / want - 1.0).abs() < 1e-12, "tet {k}");
    }
    assert!(regions.contains(&1) && regions.contains(&2));
}

/// A wrong `material.regions` is an error that names the key and says why.
#[test]
fn bad_region_materials_are_named() {
    let dir = tempfile::tempdir().unwrap();
    column(dir.path());
    let err = |regions: &str| {
        scene::from_str(&column_scene(regions), "column.yaml", dir.path())
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    let e = err("  regions:\n    5: { young_modulus: 20000 }");
    assert!(
        e.contains("material.regions.5") && e.contains("its regions: 1, 2"),
        "{e}"
    );
    let e = err("  regions:\n    2: { young_modulus: -3 }");
    assert!(e.contains("material.regions.2.young_modulus"), "{e}");
    let e = err("  regions:\n    2: { young_modulus: 20000, poisson_ratio: 0.5 }");
    assert!(
        e.contains("material.regions.2.poisson_ratio") && e.contains("(-1, 0.5)"),
        "{e}"
    );
    // A region's ratio needs the material's, that of the regions not listed.
    let text = column_scene("  regions:\n    2: { young_modulus: 20000, poisson_ratio: 0.3 }")
        .replace("  poisson_ratio: 0.0\n", "");
    let e = scene::from_str(&text, "column.yaml", dir.path())
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(
        e.contains("material.regions.2.poisson_ratio") && e.contains("material.poisson_ratio"),
        "{e}"
    );
    let e = err("  regions:\n    2: { young_modulus: 20000, stiffness: 3 }");
    assert!(e.contains("stiffness"), "{e}");
    // A mesh without regions has none to name.
    let text = column_scene("  regions:\n    1: { young_modulus: 20000 }").replace(
        "mesh: { file: { path: column.msh } }",
        "mesh: { box: { min: [0, 0, 0], max: [0.01, 0.01, 0.04], cells: [2, 2, 8] } }",
    );
    let e = scene::from_str(&text, "column.yaml", dir.path())
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(e.contains("untagged"), "{e}");
}

/// The bundled `liver_inclusion` scene: a ball probe pressed 3 mm into a soft slab
/// sweeps along x over a ball-shaped inclusion ten times stiffer, 4 mm under the
/// surface at x = 10 mm. Against the same sweep with the inclusion as soft as the rest
/// (no `material.regions`), the probe's normal force over the inclusion is at least
/// 1.5 times as large (it is about twice), and away from it (x below -10 mm) within
/// 10 % of it: the force shows the inclusion, where it is.
#[test]
fn the_probe_force_shows_the_inclusion() {
    let sweep = |overrides: &[String]| -> Vec<(f64, f64)> {
        let mut sc = scene::load_with(common::scene("liver_inclusion"), overrides).unwrap();
        let mut out = Vec::new();
        // Until the probe is at x = +22 mm (t = 2.65 s).
        for _ in 0..2650 {
            sc.drive_tools();
            sc.sim.step();
            let t = &sc.sim.contact.tools[0];
            out.push((t.pose().translation.vector.x, t.output.force[2]));
        }
        out
    };
    let with = sweep(&[]);
    let without = sweep(&["material.regions={}".to_string()]);
    let window = |f: &[(f64, f64)], lo: f64, hi: f64| -> f64 {
        let v: Vec<f64> = f[300..]
            .iter()
            .filter(|(x, _)| (lo..hi).contains(x))
            .map(|p| p.1)
            .collect();
        assert!(!v.is_empty());
        v.iter().sum::<f64>() / v.len() as f64
    };
    let (over, over0) = (window(&with, 0.006, 0.014), window(&without, 0.006, 0.014));
    let (away, away0) = (
        window(&with, -0.024, -0.010),
        window(&without, -0.024, -0.010),
    );
    eprintln!(
        "probe force over the inclusion {over:.4} N (uniform {over0:.4} N), away {away:.4} N (uniform {away0:.4} N)"
    );
    assert!(over0 > 0.05 && away0 > 0.05, "the probe is not pressing");
    assert!(over > 1.5 * over0, "{over} vs {over0}");
    assert!((away / away0 - 1.0).abs() < 0.1, "{away} vs {away0}");
    // Where the force peaks: above the inclusion (x within 6 mm of 10 mm).
    let peak = with[300..]
        .iter()
        .fold((0.0, 0.0f64), |a, p| if p.1 > a.1 { *p } else { a });
    assert!((peak.0 - 0.010).abs() < 0.006, "peak at x = {} m", peak.0);
}

/// `--set` reaches a region's keys: a region is keyed by its label, a number in
/// YAML, and `material.regions.2.poisson_ratio` finds it (it was "the scene has no
/// key '2'"), keeping the region's other keys; one the scene does not list yet is
/// made the same way.
#[test]
fn set_reaches_a_region_by_its_label() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let liver = root.join("launch_configs/scenes/liver_inclusion.yaml");
    // (label, Young's modulus multiple, own ratio) of every tet, once each.
    let regions = |sets: &[&str]| {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let m = scene::load_with(&liver, &sets).unwrap().sim.model;
        let mut r: Vec<(u32, f64, Option<f64>)> = (0..m.tets.nodes.len())
            .map(|k| {
                (
                    m.mesh.regions[k],
                    m.tets.stiffness[k],
                    m.tets.poisson_ratio[k],
                )
            })
            .collect();
        r.sort_by(|a, b| a.partial_cmp(b).unwrap());
        r.dedup();
        r
    };
    assert_eq!(regions(&[]), [(1, 1.0, None), (2, 10.0, None)]);
    assert_eq!(
        regions(&["material.regions.2.poisson_ratio=0.3"]),
        [(1, 1.0, None), (2, 10.0, Some(0.3))]
    );
    assert_eq!(
        regions(&["material.regions.1={ young_modulus: 5000, poisson_ratio: 0.49 }"]),
        [(1, 1.0, Some(0.49)), (2, 10.0, None)]
    );
}
