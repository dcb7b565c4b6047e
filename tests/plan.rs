//! The step as a plan of passes: the plan holds exactly the terms and constraints
//! the parameters switch on, and the stage timings land in those stages only.

use palpate::scene;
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
    // Neo-Hookean: the springs only damp, the FEM term carries the elasticity.
    let mut sc = load("box_indent", &["material.model=neo_hookean"]);
    assert_eq!(
        sc.sim.plan().stages(),
        vec![
            External,
            Damping,
            Fem,
            Integrate,
            ContactBroad,
            Length,
            Contact,
            Velocity
        ]
    );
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
    assert_eq!(
        sc.sim.plan().stages(),
        vec![External, Damping, Fem, Integrate]
    );
    // A change of parameters between steps rebuilds the plan.
    sc.sim.params.damping = None;
    assert_eq!(sc.sim.plan().stages(), vec![External, Fem, Integrate]);
}

#[test]
fn each_stage_is_timed_and_only_the_planned_ones() {
    for (set, planned, absent) in [
        (
            vec!["material.model=neo_hookean"],
            vec![
                Stage::External,
                Stage::Damping,
                Stage::Fem,
                Stage::Length,
                Stage::Contact,
            ],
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
