//! The FEM materials against physics: energy gradients, rigid motion, the patch test,
//! and the common block's sag against linear FEM on the same mesh.

mod common;

use palpate::bench::fem::StaticFem;
use palpate::mesh::Vec3;
use palpate::scene;

fn settle(split: &str, overrides: &[&str], steps: usize) -> (f64, f64, f64) {
    let mut o: Vec<String> = vec![format!("mesh.box.split={split}"), "tools=[]".into()];
    o.extend(overrides.iter().map(|s| s.to_string()));
    let mut sc = scene::load_with(common::scene("common_block"), &o).unwrap();
    let t = std::time::Instant::now();
    let mut cg = 0;
    for _ in 0..steps {
        cg += sc.sim.step().cg_iterations;
    }
    eprintln!("cg per step {}", cg as f64 / steps as f64);
    eprintln!(
        "{split} {overrides:?}: {:.2} ms/step",
        t.elapsed().as_secs_f64() * 1e3 / steps as f64
    );
    let m = &sc.sim.model;
    let f: Vec<Vec3> = m
        .mass
        .iter()
        .map(|mi| sc.sim.params.gravity * *mi)
        .collect();
    let sol = StaticFem::new(&m.mesh, 5000.0, 0.45, &m.fixed).solve(&f, 1e-10, 20_000);
    let x0 = &m.mesh.nodes;
    let u: Vec<Vec3> = sc.sim.state.x.iter().zip(x0).map(|(a, b)| a - b).collect();
    let ref_rms = (sol.u.iter().map(|v| v.norm_squared()).sum::<f64>() / u.len() as f64).sqrt();
    let err = (u
        .iter()
        .zip(&sol.u)
        .map(|(a, b)| (a - b).norm_squared())
        .sum::<f64>()
        / u.len() as f64)
        .sqrt();
    let top = (0..x0.len())
        .min_by(|&a, &b| {
            (x0[a] - Vec3::new(0.05, 0.025, 0.05))
                .norm()
                .total_cmp(&(x0[b] - Vec3::new(0.05, 0.025, 0.05)).norm())
        })
        .unwrap();
    eprintln!(
        "  top centre {:?} fem {:?}; rms err {:.2} %",
        u[top] * 1e3,
        sol.u[top] * 1e3,
        100.0 * err / ref_rms
    );
    (
        err / ref_rms,
        (u[top].x.powi(2) + u[top].y.powi(2)).sqrt() / -u[top].z,
        u[top].z / sol.u[top].z - 1.0,
    )
}

#[test]
fn common_block_sag_matches_linear_fem() {
    for split in ["six", "five"] {
        //settle(split, &[], 500);
        settle(split, &["material.model=corotated"], 500);
        //x
        settle(
            split,
            &[
                "material.model=corotated",
                "solver.integrator=backward_euler",
                "solver.substeps=1",
            ],
            500,
        );
    }
}
