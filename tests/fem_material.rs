//! The FEM materials against physics: forces are minus the energy gradient, a rigid
//! motion costs nothing, the patch test on an unstructured Gmsh mesh, and the common
//! block's sag against linear FEM on the same mesh, on both splits.
#![allow(clippy::needless_range_loop)]

mod common;

use palpate::bench::fem::{FieldError, StaticFem};
use palpate::mesh::generate::{box_grid, CellSplit};
use palpate::mesh::{io, Vec3};
use palpate::model::{FixedSelector, MassSpec, Model};
use palpate::scene;
use palpate::sim::fem::{FemMaterial, FemModel};
use palpate::sim::forces::SpringLaw;
use palpate::sim::{Integrator, Params, Simulation};
use proptest::prelude::*;

const MODELS: [FemModel; 2] = [FemModel::Corotated, FemModel::NeoHookean];

fn material(model: FemModel) -> FemMaterial {
    FemMaterial {
        model,
        young_modulus: 5e3,
        poisson_ratio: 0.45,
    }
}

/// A small free block of 2 x 2 x 2 cells (five-tet split), with FEM `model`.
fn block_sim(model: FemModel, fixed: &[FixedSelector]) -> Simulation {
    let mesh = box_grid(
        Vec3::zeros(),
        Vec3::new(0.02, 0.02, 0.02),
        [2, 2, 2],
        CellSplit::Five,
    )
    .unwrap();
    let m = Model::new(mesh, MassSpec::Density(1000.0), fixed).unwrap();
    let mut p = Params::new(1e-3, SpringLaw::Linear { k: 0.0 });
    p.fem = Some(material(model));
    no_tools(m, p)
}

fn no_tools(m: Model, p: Params) -> Simulation {
    let c = palpate::contact::ContactWorld::new(
        vec![],
        &m.mesh.surface,
        &m.mesh.surface_nodes,
        &m.mesh.nodes,
        0.01,
    );
    Simulation::new(m, p, c)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// Each FEM material's force is minus the finite-difference gradient of its
    /// energy, in stretched, sheared, rotated and (for stable Neo-Hookean) inverted
    /// states; the forces sum to zero and so do their moments.
    #[test]
    fn force_is_minus_energy_gradient(
        seed in prop::collection::vec(-1.0f64..1.0, 27 * 3),
        angle in 0.0f64..3.0,
        scale in 0.05f64..0.3,
        invert in any::<bool>(),
    ) {
        for model in MODELS {
            let mut sim = block_sim(model, &[]);
            let rot = nalgebra::Rotation3::from_scaled_axis(Vec3::new(0.3, -0.5, 0.8).normalize() * angle);
            let x0 = sim.model.mesh.nodes.clone();
            for (i, p) in sim.state.x.iter_mut().enumerate() {
                let j = Vec3::new(seed[3 * i], seed[3 * i + 1], seed[3 * i + 2]) * (scale * 0.01);
                let mut q = x0[i] + j;
                if invert && model == FemModel::NeoHookean && i == 13 {
                    // Push the centre node through its neighbours: inverted tets.
                    q.z += 0.012;
                }
                *p = rot * q;
            }
            // Converge the warm-started rotations at this state first.
            for _ in 0..3 {
                sim.compute_forces();
            }
            let f = sim.forces().to_vec();
            let e = |s: &Simulation| s.energy().fem;
            let h = 1e-7;
            let fmax = f.iter().map(|v| v.amax()).fold(0.0, f64::max);
            for i in 0..f.len() {
                for c in 0..3 {
                    let mut sp = sim.clone();
                    sp.state.x[i][c] += h;
                    let mut sm = sim.clone();
                    sm.state.x[i][c] -= h;
                    let g = (e(&sp) - e(&sm)) / (2.0 * h);
                    prop_assert!((f[i][c] + g).abs() <= 1e-5 * fmax + 1e-9,
                        "{model:?} node {i} axis {c}: force {} vs -dE/dx {}", f[i][c], -g);
                }
            }
            let sum: Vec3 = f.iter().sum();
            let torque: Vec3 = sim.state.x.iter().zip(&f).map(|(x, f)| x.cross(f)).sum();
            prop_assert!(sum.norm() <= 1e-10 * fmax, "{model:?}: net force {sum}");
            // Up to the polar decomposition's tolerance (1e-7) for corotated; for
            // Neo-Hookean, up to the f32 lane kernel's rounding of each force (its
            // epsilon of the largest) at each node's lever arm (a CI run's random state
            // had 2.2e-9 N m, over the corotated bound).
            let bound = match model {
                FemModel::Corotated => 1e-7 * fmax * 0.03,
                FemModel::NeoHookean => {
                    f32::EPSILON as f64 * fmax * sim.state.x.iter().map(|x| x.norm()).sum::<f64>()
                }
            };
            prop_assert!(torque.norm() <= bound, "{model:?}: net torque {torque}, bound {bound:e}");
        }
    }
}

/// A rigid rotation (120 degrees, from the identity warm start) and translation of the
/// rest shape gives no force and no energy.
#[test]
fn rigid_motion_gives_no_force() {
    for model in MODELS {
        let mut sim = block_sim(model, &[]);
        let iso = nalgebra::Isometry3::new(
            Vec3::new(0.3, -0.1, 0.2),
            Vec3::new(1.0, 1.0, 1.0).normalize() * 2.1,
        );
        let x0 = sim.model.mesh.nodes.clone();
        for (p, q) in sim.state.x.iter_mut().zip(&x0) {
            *p = iso.rotation * q + iso.translation.vector;
        }
        sim.compute_forces();
        let fmax = sim.forces().iter().map(|v| v.norm()).fold(0.0, f64::max);
        // Against the force of a 1 % stretch of the same block.
        let mut ref_sim = block_sim(model, &[]);
        for p in ref_sim.state.x.iter_mut() {
            p.x *= 1.01;
        }
        ref_sim.compute_forces();
        let fref = ref_sim
            .forces()
            .iter()
            .map(|v| v.norm())
            .fold(0.0, f64::max);
        // The explicit Neo-Hookean forces come from the f32 lane kernel: F is
        // rounded to about 1e-7 an entry, against the stretch's 1e-2 (the kernel's
        // docs); the corotated ones are f64.
        let tol = if model == FemModel::NeoHookean {
            2e-5
        } else {
            1e-9
        };
        assert!(
            fmax < tol * fref,
            "{model:?}: rigid motion force {fmax:e} (1 % stretch {fref:e})"
        );
        assert!(
            sim.energy().fem.abs() < 1e-12 * ref_sim.energy().fem,
            "{model:?}: energy {}",
            sim.energy().fem
        );
    }
}

/// The patch test on an unstructured (Gmsh Delaunay) mesh: the surface nodes held at
/// a uniform deformation `x = F X`, the interior at rest; the body must settle into
/// exactly that uniform deformation. Linear FEM (the reference solver) and the
/// corotated material at small strain, and both FEM materials at 10 % strain (any
/// uniform `F` is an equilibrium of a per-tet material).
#[test]
fn patch_test_on_an_unstructured_mesh() {
    let mesh = io::read(common::root().join("launch_configs/meshes/block_gmsh.msh")).unwrap();
    let boundary: Vec<u32> = mesh.surface_nodes.clone();
    let interior: Vec<usize> = (0..mesh.nodes.len())
        .filter(|i| boundary.binary_search(&(*i as u32)).is_err())
        .collect();
    assert!(interior.len() > 300, "the mesh has an interior");
    let grad = |s: f64| {
        nalgebra::Matrix3::new(
            s,
            0.3 * s,
            -0.2 * s,
            0.1 * s,
            -0.5 * s,
            0.4 * s,
            0.2 * s,
            0.0,
            0.7 * s,
        )
    };
    // Linear FEM: K w = -K u_affine at the interior, w = 0 on the boundary.
    let fixed: Vec<bool> = (0..mesh.nodes.len())
        .map(|i| boundary.binary_search(&(i as u32)).is_ok())
        .collect();
    let fem = StaticFem::new(&mesh, 5e3, 0.45, &fixed);
    let g = grad(1e-3);
    let ua: Vec<Vec3> = mesh.nodes.iter().map(|p| g * p).collect();
    let mut ku = vec![Vec3::zeros(); ua.len()];
    fem.apply(&ua, &mut ku);
    let f: Vec<Vec3> = ku.iter().map(|v| -v).collect();
    let w = fem.solve(&f, 1e-12, 50_000);
    let umax = ua.iter().fold(0.0f64, |a, b| a.max(b.amax()));
    let wmax = w.u.iter().map(|v| v.norm()).fold(0.0, f64::max);
    assert!(
        wmax < 1e-8 * umax,
        "linear FEM departs from the uniform strain by {:e} of it",
        wmax / umax
    );

    for (model, strain) in [
        (FemModel::Corotated, 1e-3),
        (FemModel::Corotated, 0.1),
        (FemModel::NeoHookean, 0.1),
    ] {
        let m = Model::new(
            mesh.clone(),
            MassSpec::Density(1000.0),
            &[FixedSelector::Ids(boundary.clone())],
        )
        .unwrap();
        let mut p = Params::new(1e-2, SpringLaw::Linear { k: 0.0 });
        p.fem = Some(material(model));
        p.integrator = Integrator::BackwardEuler;
        p.implicit.newton_iterations = 4;
        p.implicit.cg_iterations = 2000;
        p.implicit.cg_tolerance = 1e-12;
        p.drag = Some(50.0);
        let mut sim = no_tools(m, p);
        let g = grad(strain);
        let target: Vec<Vec3> = sim.model.mesh.nodes.iter().map(|p| p + g * p).collect();
        for &b in &boundary {
            sim.state.x[b as usize] = target[b as usize];
        }
        for _ in 0..40 {
            sim.step();
        }
        let umax = sim
            .model
            .mesh
            .nodes
            .iter()
            .zip(&target)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        let err = interior
            .iter()
            .map(|&i| (sim.state.x[i] - target[i]).norm())
            .fold(0.0, f64::max);
        assert!(
            err < 1e-6 * umax,
            "{model:?} at strain {strain}: interior off the uniform deformation by {:e} of it",
            err / umax
        );
    }
}

/// The common block (Kuhn six-tet and five-tet splits) settling under its own weight
/// with no tool, against linear FEM on the very same mesh: RMS of the displacement
/// field within 5 %; at a quarter of gravity (about 1 % strain, where linear FEM is
/// the physics) the sideways drift of the top centre beyond the FEM's within 2 % of
/// the sag (at full gravity, about 4 % strain, the FEM materials' geometric
/// nonlinearity alone moves it by 1 to 2 %). The seed's springs are far off on the
/// Kuhn split (their shear coupling).
#[test]
fn common_block_sag_matches_linear_fem_on_both_splits() {
    for (split, g_scale) in [("six", 1.0), ("five", 1.0), ("six", 0.25), ("five", 0.25)] {
        for (label, sets) in [
            (
                "corotated, symplectic Euler",
                vec!["material.model=corotated"],
            ),
            (
                "neo_hookean, symplectic Euler",
                vec!["material.model=neo_hookean"],
            ),
            (
                "corotated, backward Euler",
                vec![
                    "material.model=corotated",
                    "solver.integrator=backward_euler",
                    "solver.substeps=1",
                ],
            ),
            ("springs", vec!["material.model=springs"]),
        ] {
            let mut o: Vec<String> = vec![
                format!("mesh.box.split={split}"),
                "tools=[]".into(),
                format!("gravity=[0, 0, {}]", -9.81 * g_scale),
            ];
            o.extend(sets.iter().map(|s| s.to_string()));
            let mut sc = scene::load_with(common::scene("common_block"), &o).unwrap();
            for _ in 0..600 {
                sc.sim.step();
            }
            let m = &sc.sim.model;
            let sol = StaticFem::gravity_sag(m, 5e3, 0.45, sc.sim.params.gravity);
            let e = FieldError::of(
                &sc.sim.state.x,
                &m.mesh.nodes,
                &sol.u,
                Vec3::new(0.05, 0.025, 0.05),
            );
            eprintln!("{split}, g x {g_scale}, {label}: RMS error {:.2} %, drift {:.2} % of the sag, sag {:+.2} %", 100.0 * e.rms, 100.0 * e.drift, 100.0 * e.sag);
            if label == "springs" {
                if split == "six" {
                    assert!(e.rms > 0.3, "the springs' Kuhn shear is gone? {e:?}");
                }
                continue;
            }
            assert!(e.rms <= 0.05, "{split}, {label}: {e:?}");
            if g_scale < 1.0 {
                // Small strain (about 1 %): linear FEM's regime.
                assert!(e.drift <= 0.02, "{split}, {label}: {e:?}");
            }
        }
    }
}

/// A wrong material setting is named, with the key.
#[test]
fn bad_material_settings_are_named() {
    let err = |sets: &[&str]| {
        let o: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        scene::load_with(common::scene("common_block"), &o)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    let e = err(&["material.model=corotated", "material.poisson_ratio=0.5"]);
    assert!(e.contains("material.poisson_ratio"), "{e}");
    let e = err(&["solver.integrator=backward_euler", "material.model=springs"]);
    assert!(e.contains("solver.integrator") && e.contains("FEM"), "{e}");
    let e = err(&["material.model=plastic"]);
    assert!(e.contains("plastic") || e.contains("model"), "{e}");
    let e = err(&[
        "material.model=neo_hookean",
        "solver.integrator=backward_euler",
        "solver.cg_tolerance=0",
    ]);
    assert!(e.contains("solver.cg_tolerance"), "{e}");
}

/// The mesh `mesh from-image` made of a real label (`organ_probe.yaml`: label 6 of
/// the frog tissue map, 8,244 tets, smoothed voxel boundary), under a small load
/// (a tenth and a fortieth of gravity: the whole organ would fold over under its
/// weight at full gravity), at the scene's own setting (8 substeps): both FEM
/// materials reproduce linear FEM's field on the same mesh within 5 %, and at the
/// smaller load (small strain, linear FEM's regime) the top's sideways drift beyond
/// it within 2 % of the sag. The seed's springs are far off.
#[test]
fn image_mesh_sag_matches_linear_fem() {
    for g_scale in [0.1, 0.025] {
        for model in ["neo_hookean", "corotated", "springs"] {
            let o = vec![
                "tools=[]".to_string(),
                format!("gravity=[0, 0, {}]", -9.81 * g_scale),
                format!("material.model={model}"),
            ];
            let mut sc = scene::load_with(common::scene("organ_probe"), &o).unwrap();
            for _ in 0..600 {
                sc.sim.step();
            }
            let m = &sc.sim.model;
            let sol = StaticFem::gravity_sag(m, 5.2e3, 0.45, sc.sim.params.gravity);
            let (lo, hi) = m.mesh.bounds();
            let top = Vec3::new(0.5 * (lo.x + hi.x), 0.5 * (lo.y + hi.y), hi.z);
            let e = FieldError::of(&sc.sim.state.x, &m.mesh.nodes, &sol.u, top);
            eprintln!(
                "g x {g_scale}, {model}: RMS error {:.2} %, drift {:.2} % of the sag, sag {:+.2} % (FEM sag {:.3} mm)",
                100.0 * e.rms,
                100.0 * e.drift,
                100.0 * e.sag,
                -1e3 * e.probe_ref.z
            );
            if model == "springs" {
                assert!(
                    e.rms > 0.2,
                    "the springs match FEM on the image mesh? {e:?}"
                );
                continue;
            }
            assert!(e.rms <= 0.05, "g x {g_scale}, {model}: {e:?}");
            if g_scale < 0.05 {
                assert!(e.drift <= 0.02, "g x {g_scale}, {model}: {e:?}");
            }
        }
    }
}
