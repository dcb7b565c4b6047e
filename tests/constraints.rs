//! Position constraints: property tests on random deformations, and the bending
//! modes against a rigid rotation.

mod common;
use common::*;
use nalgebra::{Matrix3, Rotation3};
use palpate::mesh::Vec3;
use palpate::model::{MassSpec, Model};
use palpate::sim::constraints::{
    bending_block, bending_sweep, best_fit_rotation, length_block, length_sweep, max_bend,
    max_strain, BendLimit, BendingMode, LengthLimit, Limits, NearSet,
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

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// The step's near set ([`NearSet`]): the check reads only the near springs and
    /// the limit sweeps visit only them, repairing the set where a node has left
    /// its room. The check must answer as the full check, and a sweep with it must
    /// leave the positions, the support and the count exactly as a full sweep, also
    /// when a correction takes a node out of its room halfway (its springs are then
    /// visited from there on). Starts with a few springs at or past a limit, moves
    /// from nothing to several rooms, every mix of limits, both bending modes.
    #[test]
    fn the_near_set_answers_and_sweeps_as_the_full_passes(
        seed in 1u64..u64::MAX,
        hot in 0.0f64..1.6,
        size in 0.0f64..3.0,
        which in 0u8..3,
        corotated in any::<bool>(),
    ) {
        let sel = vec![palpate::model::FixedSelector::Ids(vec![0, 1, 2])];
        let model = Model::new(small_box(), MassSpec::Density(1000.0), &sel).unwrap();
        let mut rng = Rng(seed);
        // A slightly noisy body (rotated for the corotated mode, whose limit a rigid
        // rotation does not bend) with one node pushed by up to 1.6 mm (5 mm cells):
        // its springs reach the limits, the rest stay well within.
        let rot = if corotated {
            Rotation3::from_euler_angles(0.2, -0.3, 0.25).into_inner()
        } else {
            Matrix3::identity()
        };
        let n = model.mesh.nodes.len();
        let pushed = 3 + (seed % (n as u64 - 3)) as usize;
        let x: Vec<Vec3> = model
            .mesh
            .nodes
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let push = if k == pushed { Vec3::new(0.6, -0.5, 0.62) * (hot * 1e-3) } else { Vec3::zeros() };
                rot * p + rng.vec() * 2e-5 + push
            })
            .collect();
        let mode = if corotated { BendingMode::Corotated } else { BendingMode::World };
        let limits = Limits {
            length: (which != 1).then_some(LengthLimit { tau0: 0.2 }),
            bending: (which != 0).then_some(BendLimit { delta0: 30f64.to_radians(), mode }),
        };
        let rotation = |x: &[Vec3]| if corotated {
            best_fit_rotation(&model.mass, &model.mesh.nodes, x)
        } else {
            Matrix3::identity()
        };
        let (sp, w, ns) = (&model.springs, &model.inv_mass, model.springs.ends.len());
        let r = rotation(&x);
        let mut slot = None;
        let all = NearSet::classify(&mut slot, limits, sp, w, &x, &r);
        prop_assert_eq!(all, limits.hold(sp, 0..ns, w, &x, &r));
        let set = slot.unwrap();
        prop_assert!(set.near_count() < ns / 2, "{} of {} springs near", set.near_count(), ns);
        prop_assert!(set.usable(&limits, &r));
        prop_assert_eq!(limits.hold_near(&set, sp, w, &x, &r), all);
        // Other limits: not usable.
        let other = Limits { length: Some(LengthLimit { tau0: 0.25 }), ..limits };
        prop_assert!(!set.usable(&other, &r));
        // Moves of up to 3 rooms of a typical far spring (a quarter of 5 % of the
        // shortest spring); the check from the near springs after repairs answers
        // as the full check, and repairs only add near springs.
        let room = 0.25 * 0.05 * 0.005;
        let y: Vec<Vec3> = x.iter().map(|p| p + rng.vec() * (size * room / 3f64.sqrt())).collect();
        let ry = rotation(&y);
        let before = set.near_count();
        let fresh = set.clone();
        if set.usable(&limits, &ry) {
            prop_assert_eq!(limits.hold_near(&set, sp, w, &y, &ry), limits.hold(sp, 0..ns, w, &y, &ry));
            prop_assert!(set.near_count() >= before);
        } else {
            prop_assert!(corotated && size > 0.5, "not usable {} rooms away", size);
            return Ok(());
        }
        // A sweep of each limit with and without the set, in the step's blocks.
        let sweep = |near: Option<&NearSet>| {
            let (mut z, mut sup) = (y.clone(), Vec3::zeros());
            let (a, b, split) = (sp.blocks[0], sp.blocks[1], sp.split_node);
            let mut violated = 0;
            for _ in 0..3 {
                for part in 0..2 {
                    for (k, range, off) in [(0, 0..a, 0), (1, a..b, split), (2, b..ns, 0)] {
                        let zz = match k {
                            0 => &mut z[..split],
                            1 => &mut z[split..],
                            _ => &mut z[..],
                        };
                        let m = &model.mass;
                        violated += match (part, limits.length, limits.bending) {
                            (0, Some(l), _) => length_block(l.tau0, sp, range, off, w, m, zz, &mut sup, near).violated,
                            (1, _, Some(bl)) => {
                                let rr = corotated.then_some(&ry);
                                bending_block(bl.delta0, rr, sp, range, off, w, m, zz, &mut sup, near).violated
                            }
                            _ => 0,
                        };
                    }
                }
            }
            (z, sup, violated)
        };
        let (full, with) = (sweep(None), sweep(Some(&fresh)));
        prop_assert_eq!(&full.0, &with.0);
        prop_assert_eq!(full.1, with.1);
        prop_assert_eq!(full.2, with.2);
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

/// The common block run with and without the near set of the limits: the same
/// state bit for bit after every step, and the same tool force. Press and hold,
/// a fast slide (0.3 m/s), tight limits that the press violates, the corotated
/// bending mode, on one and two threads.
#[test]
fn the_near_set_changes_no_bit_of_a_run() {
    let slide = "tools[0].trajectory=[{t: 0.0, position: [0.02, 0.025, 0.052]}, {t: 0.2, position: [0.08, 0.025, 0.052]}]";
    let cases: [(&str, Vec<&str>, usize); 4] = [
        ("press and hold", vec![], 700),
        ("fast slide", vec![slide], 250),
        (
            "tight limits",
            vec![
                "constraints.length.tau0=0.08",
                "constraints.bending.delta0_deg=12",
            ],
            400,
        ),
        (
            "corotated bending, springs, two threads",
            vec![
                "constraints.bending.mode=corotated",
                "material.model=springs",
                "solver.threads=2",
            ],
            400,
        ),
    ];
    for (label, set, steps) in cases {
        let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
        let mut runs = Vec::new();
        for on in [true, false] {
            let mut sc = palpate::scene::load_with(scene("common_block"), &set).unwrap();
            sc.sim.use_near_set(on);
            let (mut hashes, mut corrected) = (Vec::new(), 0);
            for _ in 0..steps {
                sc.drive_tools();
                let info = sc.sim.step();
                corrected += info.limits_before;
                hashes.push(sc.sim.state.hash());
            }
            let f = palpate::mesh::Vec3::from(sc.sim.contact.tools[0].output.force);
            runs.push((hashes, corrected, f));
        }
        let (a, b) = (&runs[0], &runs[1]);
        let first = a.0.iter().zip(&b.0).position(|(x, y)| x != y);
        assert_eq!(first, None, "{label}: the runs part at step {first:?}");
        assert_eq!(a.1, b.1, "{label}");
        assert_eq!(a.2, b.2, "{label}");
        assert!(a.2.norm() > 0.01, "{label}: the tool pressed ({:?})", a.2);
        if label == "tight limits" {
            assert!(a.1 > 0, "{label}: the limits corrected nothing");
        }
        eprintln!(
            "{label}: {} limit corrections, force {:.4} N",
            a.1,
            a.2.norm()
        );
    }
}
