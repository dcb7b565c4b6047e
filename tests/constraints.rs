//! Position constraints: property tests on random deformations, and the bending
//! modes against a rigid rotation.

mod common;
use common::*;
use nalgebra::{Matrix3, Rotation3};
use palpate::mesh::Vec3;
use palpate::model::{MassSpec, Model};
use palpate::sim::constraints::{
    bending_sweep, best_fit_rotation, length_sweep, max_bend, max_strain, BendLimit, BendingMode,
    LengthLimit, Limits,
};
use palpate::sim::forces::SpringLaw;
use palpate::sim::Params;
use proptest::prelude::*;

fn project(
    model: &Model,
    x: &mut [Vec3],
    tau0: Option<f64>,
    delta0: Option<f64>,
    iters: usize,
) -> bool {
    let mut sup = Vec3::zeros();
    for _ in 0..iters {
        let mut v = 0;
        if let Some(t) = tau0 {
            v +=
                length_sweep(t, &model.springs, &model.inv_mass, &model.mass, x, &mut sup).violated;
        }
        if let Some(d) = delta0 {
            v += bending_sweep(
                d,
                None,
                &model.springs,
                &model.inv_mass,
                &model.mass,
                x,
                &mut sup,
            )
            .violated;
        }
        if v == 0 {
            return true;
        }
    }
    false
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn after_projection_no_spring_exceeds_tau0(seed in 1u64..u64::MAX, amp in 0.05f64..0.6, fixed in any::<bool>()) {
        let mesh = small_box();
        let sel = if fixed { vec![palpate::model::FixedSelector::Ids(vec![0, 1, 2])] } else { vec![] };
        let model = Model::new(mesh, MassSpec::Density(1000.0), &sel).unwrap();
        let h = 0.005; // cell size
        let mut rng = Rng(seed);
        let mut x: Vec<Vec3> = model.mesh.nodes.iter().zip(&model.fixed).map(|(p, f)| if *f { *p } else { p + rng.vec() * (amp * h) }).collect();
        let converged = project(&model, &mut x, Some(0.2), None, 2000);
        prop_assert!(converged);
        let s = max_strain(&model.springs, &x);
        prop_assert!(s <= 0.2 + 1e-6, "max strain {}", s);
        for (p, (p0, f)) in x.iter().zip(model.mesh.nodes.iter().zip(&model.fixed)) {
            if *f { prop_assert_eq!(p, p0); }
        }
    }

    #[test]
    fn after_projection_no_spring_exceeds_delta0(seed in 1u64..u64::MAX, amp in 0.05f64..0.5) {
        let model = Model::new(small_box(), MassSpec::Density(1000.0), &[]).unwrap();
        let mut rng = Rng(seed);
        let mut x: Vec<Vec3> = model.mesh.nodes.iter().map(|p| p + rng.vec() * (amp * 0.005)).collect();
        let d0 = 30f64.to_radians();
        let converged = project(&model, &mut x, Some(0.2), Some(d0), 5000);
        prop_assert!(converged);
        let b = max_bend(&Matrix3::identity(), &model.springs, &x);
        prop_assert!(b <= d0 + 1e-6, "max bend {} deg", b.to_degrees());
        prop_assert!(max_strain(&model.springs, &x) <= 0.2 + 1e-6);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// The step skips the limit sweeps when the quick check says they hold: it must
    /// say so exactly when both sweeps would correct nothing (and they then move
    /// nothing), for every mix of limits and both bending modes.
    #[test]
    fn the_quick_check_of_the_limits_agrees_with_their_sweeps(
        seed in 1u64..u64::MAX,
        amp in 0.0f64..1.0,
        which in 0u8..3,
        corotated in any::<bool>(),
    ) {
        let sel = vec![palpate::model::FixedSelector::Ids(vec![0, 1, 2])];
        let model = Model::new(small_box(), MassSpec::Density(1000.0), &sel).unwrap();
        let mut rng = Rng(seed);
        // Small perturbations mostly pass, larger ones fail somewhere; a rigid
        // rotation on top tells the bending modes apart.
        let rot = Rotation3::from_euler_angles(0.2, -0.3, 0.25).into_inner();
        let x: Vec<Vec3> = model
            .mesh
            .nodes
            .iter()
            .map(|p| rot * p + rng.vec() * (amp * amp * 0.005))
            .collect();
        let (tau0, d0) = (0.2, 30f64.to_radians());
        let mode = if corotated { BendingMode::Corotated } else { BendingMode::World };
        let limits = Limits {
            length: (which != 1).then_some(LengthLimit { tau0 }),
            bending: (which != 0).then_some(BendLimit { delta0: d0, mode }),
        };
        let r = if corotated {
            best_fit_rotation(&model.mass, &model.mesh.nodes, &x)
        } else {
            Matrix3::identity()
        };
        let ns = model.springs.ends.len();
        let hold = limits.hold(&model.springs, 0..ns, &model.inv_mass, &x, &r);
        let (mut y, mut sup) = (x.clone(), Vec3::zeros());
        let (m, sp) = (&model, &model.springs);
        let mut violated = 0;
        if let Some(l) = limits.length {
            violated += length_sweep(l.tau0, sp, &m.inv_mass, &m.mass, &mut y, &mut sup).violated;
        }
        if let Some(b) = limits.bending {
            let rot = corotated.then_some(&r);
            violated += bending_sweep(b.delta0, rot, sp, &m.inv_mass, &m.mass, &mut y, &mut sup).violated;
        }
        prop_assert_eq!(hold, violated == 0, "hold {} with {} violated", hold, violated);
        // Both outcomes occur: no perturbation holds, a perturbation of a cell fails.
        if amp < 0.05 {
            prop_assert!(hold);
        } else if amp > 0.9 {
            prop_assert!(!hold);
        }
        if hold {
            prop_assert_eq!(&x, &y);
        }
    }
}

fn rotated_sim(mode: BendingMode) -> (palpate::sim::Simulation, Vec<Vec3>) {
    let mut p = Params::new(1e-3, SpringLaw::Linear { k: 10.0 });
    p.bending = Some((30f64.to_radians(), mode));
    p.iterations = 20;
    let mut s = sim(small_blob(), &[], p);
    let rot = Rotation3::from_euler_angles(0.4, 1.0, -0.7);
    let c: Vec3 = s.state.x.iter().sum::<Vec3>() / s.state.x.len() as f64;
    for x in s.state.x.iter_mut() {
        *x = c + rot * (*x - c);
    }
    let start = s.state.x.clone();
    (s, start)
}

#[test]
fn corotated_bending_leaves_a_rigidly_rotated_body_untouched() {
    let (mut s, start) = rotated_sim(BendingMode::Corotated);
    let r = best_fit_rotation(&s.model.mass, &s.model.mesh.nodes, &s.state.x);
    assert!(max_bend(&r, &s.model.springs, &s.state.x) < 1e-6);
    let info = s.step();
    assert_eq!(info.violated_before, 0);
    let moved = s
        .state
        .x
        .iter()
        .zip(&start)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    assert!(moved < 1e-12, "moved {moved:e}");
}

#[test]
fn world_bending_resists_a_rigid_rotation() {
    // The seed's limitation, documented in BendingMode::World.
    let (mut s, start) = rotated_sim(BendingMode::World);
    let info = s.step();
    assert!(info.violated_before > 0);
    let moved = s
        .state
        .x
        .iter()
        .zip(&start)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    assert!(
        moved > 1e-4,
        "world bending should pull the rotated body back, moved {moved:e}"
    );
}
