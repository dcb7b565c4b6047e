//! Momentum and energy: what the force terms and constraints must conserve.

mod common;
use common::*;
use palpate::mesh::Vec3;
use palpate::sim::forces::{Damping, SpringLaw, VolumeForm};
use palpate::sim::{Params, VolumeSpring};

fn perturbed(params: Params, seed: u64) -> palpate::sim::Simulation {
    let mut s = sim(small_blob(), &[], params);
    let mut rng = Rng(seed);
    for (x, v) in s.state.x.iter_mut().zip(s.state.v.iter_mut()) {
        *x += rng.vec() * 8e-4;
        *v = rng.vec() * 0.05;
    }
    s
}

fn momentum_drift(constrained: bool) -> (f64, f64) {
    let mut p = Params::new(
        2e-4,
        SpringLaw::CubicLinear {
            k1: 50.0,
            k2: 1e6,
            dl_c: 1e-3,
        },
    );
    p.damping = Some(Damping { b0: 0.01, b1: 0.5 });
    p.volume = Some(VolumeSpring {
        form: VolumeForm::Gradient,
        k3: 1e9,
    });
    if constrained {
        p.tau0 = Some(0.2);
        p.bending = Some((
            30f64.to_radians(),
            palpate::sim::constraints::BendingMode::Corotated,
        ));
        p.iterations = 5;
    }
    let mut s = perturbed(p, 7);
    let (p0, l0) = (s.momentum(), s.angular_momentum());
    let scale_p = s
        .state
        .v
        .iter()
        .zip(&s.model.mass)
        .map(|(v, m)| v.norm() * m)
        .sum::<f64>();
    let scale_l = s
        .state
        .x
        .iter()
        .zip(&s.state.v)
        .zip(&s.model.mass)
        .map(|((x, v), m)| x.norm() * v.norm() * m)
        .sum::<f64>();
    for _ in 0..500 {
        s.step();
    }
    assert!(s.state.is_finite());
    (
        (s.momentum() - p0).norm() / scale_p,
        (s.angular_momentum() - l0).norm() / scale_l,
    )
}

#[test]
fn momentum_is_conserved_by_every_force_term() {
    // Springs (cubic_linear), damping (capped) and gradient volume springs.
    let (dp, dl) = momentum_drift(false);
    assert!(dp < 1e-10, "linear momentum drift {dp:e}");
    assert!(dl < 1e-10, "angular momentum drift {dl:e}");
}

#[test]
fn constraints_conserve_linear_momentum() {
    // Mass-weighted corrections along the spring conserve linear momentum exactly.
    // Angular momentum is conserved only to O(h): corrections are central in the
    // predicted positions, while the velocity update differences against the previous
    // ones (a known property of position-based projection).
    let (dp, dl) = momentum_drift(true);
    assert!(dp < 1e-10, "linear momentum drift {dp:e}");
    assert!(dl < 0.05, "angular momentum drift {dl:e}");
}

#[test]
fn seed_centroid_volume_form_does_not_conserve_momentum() {
    // Documented departure: the seed's centroid form injects momentum.
    let mut p = Params::new(2e-4, SpringLaw::Linear { k: 50.0 });
    p.volume = Some(VolumeSpring {
        form: VolumeForm::SeedCentroid,
        k3: 1e5,
    });
    let mut s = perturbed(p, 3);
    let p0 = s.momentum();
    let scale_p = s
        .state
        .v
        .iter()
        .zip(&s.model.mass)
        .map(|(v, m)| v.norm() * m)
        .sum::<f64>();
    for _ in 0..200 {
        s.step();
    }
    let dp = (s.momentum() - p0).norm() / scale_p;
    assert!(dp > 1e-6, "expected a momentum change, got {dp:e}");
}

fn energy_drift(dt: f64, t_end: f64) -> f64 {
    let mut p = Params::new(dt, SpringLaw::Linear { k: 50.0 });
    p.volume = Some(VolumeSpring {
        form: VolumeForm::Gradient,
        k3: 1e9,
    });
    let mut s = sim(small_blob(), &[], p);
    let mut rng = Rng(11);
    for x in s.state.x.iter_mut() {
        *x += rng.vec() * 5e-4;
    }
    let e0 = s.energy().total();
    let mut worst = 0.0f64;
    let steps = (t_end / dt).round() as usize;
    for _ in 0..steps {
        s.step();
        worst = worst.max((s.energy().total() - e0).abs() / e0);
    }
    worst
}

#[test]
fn undamped_energy_drift_is_bounded_and_shrinks_with_dt() {
    let coarse = energy_drift(2e-4, 0.05);
    let fine = energy_drift(1e-4, 0.05);
    assert!(coarse < 0.2, "energy error {coarse}");
    assert!(
        fine < 0.7 * coarse,
        "energy error does not shrink with dt: {coarse} -> {fine}"
    );
}

#[test]
fn a_body_at_rest_stays_at_rest_and_sleeps() {
    let mut p = Params::new(1e-3, SpringLaw::Linear { k: 50.0 });
    p.sleep = Some((1e-6, 10));
    let mut s = sim(small_box(), &[], p);
    for _ in 0..20 {
        s.step();
    }
    assert!(s.is_asleep());
    let h = s.state.hash();
    let info = s.step();
    assert!(info.slept);
    assert_eq!(s.state.x, s.model.mesh.nodes);
    // A load wakes it.
    s.params.loads.push(palpate::sim::Load {
        nodes: vec![0],
        force: Vec3::new(0., 0., 1e-3),
        ramp: 0.5,
        until: f64::INFINITY,
    });
    let info = s.step();
    assert!(!info.slept);
    assert_ne!(s.state.hash(), h);
}
