//! The step as a plan of passes: the plan holds exactly the terms and constraints
//! the parameters switch on, and the stage timings land in those stages only.

use palpate::mesh::Vec3;
use palpate::scene;
use palpate::sim::forces::Term;
use palpate::sim::{Stage, StageTimes};
use std::path::Path;

fn load(name: &str, set: &[&str]) -> scene::Scenario {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
    scene::load_with(
        root.join(format!("launch_configs/scenes/{name}.yaml")),
        &set,
    )
    .unwrap()
}

#[test]
fn the_plan_lists_what_the_scene_switches_on() {
    use Stage::*;
    // The bundled indentation scene: springs with damping, volume springs (from its
    // calibration), the length limit, a tool.
    let mut sc = load("box_indent", &[]);
    assert_eq!(
        sc.sim.plan().stages(),
        vec![
            External,
            Springs,
            Volume,
            Integrate,
            ContactBroad,
            Length,
            Contact,
            Velocity
        ]
    );
    // Neo-Hookean: the FEM term carries the elasticity and, its damping being
    // linear (b1 = 0) and its springs the tets' edges, the seed's damping too, in
    // the same lane kernel.
    let mut sc = load("box_indent", &["material.model=neo_hookean"]);
    assert_eq!(
        sc.sim.plan().stages(),
        vec![
            External,
            Fem,
            Integrate,
            ContactBroad,
            Length,
            Contact,
            Velocity
        ]
    );
    assert_eq!(fem_term(&mut sc).damping, Some(0.002));
    // Damping that grows with the speed (b1 > 0), or the corotated material: the
    // springs only damp, in a pass of their own.
    for set in [
        &["material.model=neo_hookean", "material.damping.b1=0.01"][..],
        &["material.model=corotated"][..],
    ] {
        let mut sc = load("box_indent", set);
        assert_eq!(
            sc.sim.plan().stages()[..3],
            [External, Damping, Fem],
            "{set:?}"
        );
        assert_eq!(fem_term(&mut sc).damping, None, "{set:?}");
    }
    // Backward Euler: the FEM term is inside the solve.
    let mut sc = load(
        "box_indent",
        &[
            "material.model=corotated",
            "solver.integrator=backward_euler",
        ],
    );
    assert_eq!(
        sc.sim.plan().stages(),
        vec![
            External,
            Damping,
            Implicit,
            ContactBroad,
            Length,
            Contact,
            Velocity
        ]
    );
    // No tool and no limit: no constraint stage and no velocity update.
    let mut sc = load("box_indent", &["material.model=neo_hookean"]);
    sc.sim.contact.tools.clear();
    sc.sim.params.tau0 = None;
    assert_eq!(sc.sim.plan().stages(), vec![External, Fem, Integrate]);
    // A change of parameters between steps rebuilds the plan.
    sc.sim.params.damping = None;
    assert_eq!(sc.sim.plan().stages(), vec![External, Fem, Integrate]);
    assert_eq!(fem_term(&mut sc).damping, None);
    sc.sim.params.integrator = palpate::sim::Integrator::BackwardEuler;
    sc.sim.params.damping = Some(palpate::sim::forces::Damping { b0: 0.002, b1: 0.0 });
    assert_eq!(sc.sim.plan().stages(), vec![External, Damping, Implicit]);
}

/// The seed's damping inside the Neo-Hookean lane kernel is the same force as the
/// damping pass beside the elastic one: the step's force evaluation with the fused
/// plan against the elastic forces (no damping) plus the damping pass alone, on the
/// indentation scene after 30 steps of the press (moving nodes), to f32's
/// round-off of the forces.
#[test]
fn the_fused_damping_is_the_damping_pass() {
    let mut sc = load("box_indent", &["material.model=neo_hookean"]);
    for _ in 0..30 {
        sc.drive_tools();
        sc.sim.step();
    }
    assert!(fem_term(&mut sc).damping.is_some());
    sc.sim.compute_forces();
    let fused = sc.sim.forces().to_vec();
    let damping = sc.sim.params.damping.take().unwrap();
    sc.sim.compute_forces();
    let elastic = sc.sim.forces().to_vec();
    let m = &sc.sim.model;
    let mut damp = vec![Vec3::zeros(); fused.len()];
    let h = sc.sim.params.dt / f64::from(sc.sim.params.substeps);
    let ns = m.springs.ends.len();
    let inputs = palpate::sim::forces::Inputs {
        model: m,
        x: &sc.sim.state.x,
        v: &sc.sim.state.v,
        h,
    };
    palpate::sim::forces::DampingTerm { damping }.apply(&inputs, 0..ns, &mut damp);
    let big = |f: &[Vec3]| f.iter().map(|v| v.norm()).fold(0.0, f64::max);
    let (scale, dscale) = (big(&elastic), big(&damp));
    assert!(
        dscale > 1e-4 * scale,
        "the damping is visible: {dscale} against {scale}"
    );
    for (k, ((a, e), d)) in fused.iter().zip(&elastic).zip(&damp).enumerate() {
        let want = e + d;
        assert!((a - want).norm() <= 1e-5 * scale, "node {k}: {a} vs {want}");
    }
}

/// The plan's FEM term (there must be one).
fn fem_term(sc: &mut scene::Scenario) -> palpate::sim::forces::FemTerm {
    sc.sim
        .plan()
        .terms
        .iter()
        .find_map(|t| match t {
            Term::Fem(f) => Some(*f),
            _ => None,
        })
        .unwrap()
}

#[test]
fn each_stage_is_timed_and_only_the_planned_ones() {
    for (set, planned, absent) in [
        (
            vec!["material.model=neo_hookean"],
            vec![Stage::External, Stage::Fem, Stage::Length, Stage::Contact],
            vec![Stage::Springs, Stage::Damping, Stage::Implicit],
        ),
        (
            vec!["material.model=corotated"],
            vec![Stage::External, Stage::Damping, Stage::Fem],
            vec![Stage::Springs, Stage::Implicit],
        ),
        (
            vec!["material.model=springs"],
            vec![
                Stage::External,
                Stage::Springs,
                Stage::Integrate,
                Stage::Length,
            ],
            vec![Stage::Fem, Stage::Damping, Stage::Implicit],
        ),
        (
            vec![
                "material.model=corotated",
                "solver.integrator=backward_euler",
            ],
            vec![Stage::External, Stage::Implicit, Stage::Velocity],
            vec![Stage::Fem, Stage::Integrate, Stage::Springs],
        ),
    ] {
        let mut sc = load("box_indent", &set);
        sc.sim.profile = Some(StageTimes::default());
        for _ in 0..5 {
            sc.drive_tools();
            sc.sim.step();
        }
        let p = sc.sim.profile.unwrap();
        for s in planned {
            assert!(p.get(s) > 0.0, "{set:?}: no time in {}", s.name());
        }
        for s in absent {
            assert_eq!(p.get(s), 0.0, "{set:?}: time in {}", s.name());
        }
    }
}
