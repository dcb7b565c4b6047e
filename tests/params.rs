//! The session's parameters (`serve`'s ROS 2 parameters, [`palpate::session::params`]):
//! what they are on a bundled scene, what is refused and why, and that a set between
//! ticks is the scene key changed at that tick, bit for bit. The services are tested
//! from a Cyclone DDS client by `tests/interop/params.py`.

use palpate::scene;
use palpate::session::params::{self, Kind, ParamError};
use palpate::session::{Event, Session};

const SCENE: &str = "launch_configs/scenes/box_demo.yaml";

fn session(overrides: &[&str]) -> Session {
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    Session::new(scene::load_with(SCENE, &o).unwrap())
}

fn positions(s: &Session) -> Vec<u64> {
    s.sc.sim
        .state
        .x
        .iter()
        .flat_map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
        .collect()
}

#[test]
fn box_demo_parameters_and_their_values() {
    let s = session(&[]);
    let l = params::list(&s);
    let names: Vec<&str> = l.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "constraints.iterations",
            "constraints.length.tau0",
            "material.damping.b0",
            "material.damping.b1",
            "material.drag",
            "material.poisson_ratio",
            "material.young_modulus",
            "solver.substeps",
            "tools.probe.contact.compliance",
            "tools.probe.contact.margin",
        ]
    );
    let e = l
        .iter()
        .find(|p| p.name == "material.young_modulus")
        .unwrap();
    assert_eq!(
        (e.value, e.kind, e.read_only),
        (5000.0, Kind::Double, false)
    );
    let it = l
        .iter()
        .find(|p| p.name == "constraints.iterations")
        .unwrap();
    assert_eq!((it.value, it.kind), (4.0, Kind::Integer));
    // The springs material has no Young's modulus.
    let springs = session(&["material.model=springs"]);
    assert!(params::list(&springs)
        .iter()
        .all(|p| !p.name.starts_with("material.young")));
}

#[test]
fn bad_values_are_refused_with_the_reason() {
    let mut s = session(&[]);
    let before = params::list(&s);
    let e = params::set(&mut s, "material.poisson_ratio", 0.5).unwrap_err();
    assert!(matches!(e, ParamError::Range { .. }));
    assert_eq!(
        e.to_string(),
        "parameter 'material.poisson_ratio' = 0.5: must be a number in [0, 0.49]"
    );
    let e = params::set(&mut s, "solver.substeps", 2.5).unwrap_err();
    assert!(e.to_string().contains("a whole number in [1, 64]"), "{e}");
    let e = params::set(&mut s, "material.young_modulus", f64::NAN).unwrap_err();
    assert!(matches!(e, ParamError::Range { .. }), "{e}");
    let e = params::set(&mut s, "rate", 500.0).unwrap_err();
    assert_eq!(e, ParamError::Unknown("rate".into()));
    // Nothing changed, and the event of a refused value changes nothing either.
    assert!(!s.apply(&Event::Param("constraints.iterations".into(), 0.0)));
    assert_eq!(params::list(&s), before);
}

#[test]
fn a_set_between_ticks_replays_bit_for_bit_and_takes_effect_from_its_tick() {
    // Live: 300 ticks at E = 5000 Pa, then E = 7000 Pa and 6 iterations for 300.
    let mut live = session(&[]);
    for _ in 0..300 {
        live.step();
    }
    assert!(live.apply(&Event::Param("material.young_modulus".into(), 7000.0)));
    assert!(live.apply(&Event::Param("constraints.iterations".into(), 6.0)));
    let e = &params::list(&live)
        .into_iter()
        .find(|p| p.name == "material.young_modulus")
        .unwrap();
    assert_eq!(e.value, 7000.0);
    for _ in 0..300 {
        live.step();
    }
    // The same session again, from the recorded events: bit for bit.
    let mut again = session(&[]);
    for _ in 0..300 {
        again.step();
    }
    let m = Event::Param("material.young_modulus".into(), 7000.0).to_msg(301, &again.names);
    let ev = Event::from_msg(&m, &again.names).unwrap();
    assert!(again.apply(&ev));
    assert!(again.apply(&Event::Param("constraints.iterations".into(), 6.0)));
    for _ in 0..300 {
        again.step();
    }
    assert_eq!(positions(&live), positions(&again));
    // A scene that starts with the new values differs (the set took effect at tick 300,
    // not before), and one that never changes them differs too.
    let mut from_start = session(&["material.young_modulus=7000", "constraints.iterations=6"]);
    let mut unchanged = session(&[]);
    for _ in 0..600 {
        from_start.step();
        unchanged.step();
    }
    assert_ne!(positions(&live), positions(&from_start));
    assert_ne!(positions(&live), positions(&unchanged));
}

#[test]
fn loop_events_recorded_before_parameters_still_decode() {
    use palpate::msgs::schema::to_cdr;
    use palpate::msgs::{LoopEvent, PoseStamped};
    /// `palpate_msgs/msg/LoopEvent` before `PARAMETER` (no `parameter`, `value`).
    #[derive(serde::Serialize)]
    struct Before {
        tick: u64,
        kind: u8,
        tool: String,
        pose: PoseStamped,
    }
    let mut pose = PoseStamped::default();
    pose.pose.position.z = 0.025;
    let old = to_cdr(&Before {
        tick: 17,
        kind: LoopEvent::POSE,
        tool: "probe".into(),
        pose: pose.clone(),
    });
    let e = LoopEvent::from_cdr(&old).unwrap();
    assert_eq!(
        (e.tick, e.kind, e.tool.as_str()),
        (17, LoopEvent::POSE, "probe")
    );
    assert_eq!((e.pose, e.parameter.as_str(), e.value), (pose, "", 0.0));
    // And the current layout round-trips.
    let now = Event::Param("solver.substeps".into(), 3.0).to_msg(9, &["probe".into()]);
    assert_eq!(LoopEvent::from_cdr(&to_cdr(&now)).unwrap(), now);
}

/// The bend limit is a parameter where the scene has one (the common block's 30
/// degrees), in degrees as the scene key `constraints.bending.delta0_deg`; a set
/// changes the limit the step uses, and a value out of range is refused.
#[test]
fn the_bend_limit_is_a_parameter_in_degrees() {
    let o = vec!["tools=[]".to_string()];
    let mut s =
        Session::new(scene::load_with("launch_configs/scenes/common_block.yaml", &o).unwrap());
    let l = params::list(&s);
    let b = l
        .iter()
        .find(|p| p.name == "constraints.bending.delta0_deg")
        .expect("listed");
    assert!((b.value - 30.0).abs() < 1e-12, "{}", b.value);
    params::set(&mut s, "constraints.bending.delta0_deg", 12.5).unwrap();
    let (d0, _) = s.sc.sim.params.bending.unwrap();
    assert_eq!(d0, 12.5f64.to_radians());
    assert!(matches!(
        params::set(&mut s, "constraints.bending.delta0_deg", 0.0),
        Err(ParamError::Range { .. })
    ));
    // box_demo has no bend limit, so no such parameter.
    assert!(params::list(&session(&[]))
        .iter()
        .all(|p| !p.name.contains("bending")));
}

/// A tool with friction has its two coefficients as parameters, and a set reaches
/// the contact the step uses.
#[test]
fn a_tools_friction_coefficients_are_parameters() {
    let mut s = session(&["tools[0].contact.friction={static: 0.4, kinetic: 0.3}"]);
    let names: Vec<String> = params::list(&s).into_iter().map(|p| p.name).collect();
    assert!(
        names.contains(&"tools.probe.contact.friction.static".to_string()),
        "{names:?}"
    );
    params::set(&mut s, "tools.probe.contact.friction.kinetic", 0.25).unwrap();
    let fr = s.sc.sim.contact.tools[0].params.friction.unwrap();
    assert_eq!((fr.static_coefficient, fr.kinetic_coefficient), (0.4, 0.25));
    assert!(params::set(&mut s, "tools.probe.contact.friction.static", -1.0).is_err());
    // Without friction in the scene, no such parameter.
    assert!(params::list(&session(&[]))
        .iter()
        .all(|p| !p.name.contains("friction")));
}

fn param(s: &Session, name: &str) -> Option<params::Param> {
    params::list(s).into_iter().find(|p| p.name == name)
}

fn names(s: &Session, prefix: &str) -> Vec<String> {
    params::list(s)
        .into_iter()
        .map(|p| p.name)
        .filter(|n| n.starts_with(prefix))
        .collect()
}

/// The springs material's law constants are parameters in SI, only those of the law
/// in use, each kept where the law is defined; a set reaches the law the step uses.
#[test]
fn the_spring_laws_constants_are_parameters() {
    use palpate::sim::forces::SpringLaw;
    // The seed's cubic_linear law in g-mm-s, converted: k1 4e-3 N/m, k2 2e3 N/m^3,
    // dl_c 1.5e-3 m.
    let o = vec!["tools=[]".to_string()];
    let mut seed =
        Session::new(scene::load_with("launch_configs/scenes/seed_example.yaml", &o).unwrap());
    assert_eq!(
        names(&seed, "material.spring"),
        [
            "material.spring.dl_c",
            "material.spring.k1",
            "material.spring.k2"
        ]
    );
    let SpringLaw::CubicLinear { k1, k2, dl_c } = seed.sc.sim.params.spring else {
        panic!("{:?}", seed.sc.sim.params.spring)
    };
    assert_eq!(param(&seed, "material.spring.k1").unwrap().value, k1);
    assert_eq!(param(&seed, "material.spring.k2").unwrap().value, k2);
    assert_eq!(param(&seed, "material.spring.dl_c").unwrap().value, dl_c);
    assert!(
        (k1 - 4e-3).abs() < 1e-15 && (k2 - 2e3).abs() < 1e-9,
        "{k1} {k2}"
    );
    let k1p = param(&seed, "material.spring.k1").unwrap();
    assert!(k1p.exclusive_min && k1p.min == 0.0 && k1p.max == f64::INFINITY);
    params::set(&mut seed, "material.spring.k1", 5e-3).unwrap();
    params::set(&mut seed, "material.spring.dl_c", 1e-3).unwrap();
    params::set(&mut seed, "material.spring.k2", 0.0).unwrap();
    assert_eq!(
        seed.sc.sim.params.spring,
        SpringLaw::CubicLinear {
            k1: 5e-3,
            k2: 0.0,
            dl_c: 1e-3
        }
    );
    // Where the law is not defined: refused, with the reason; nothing changed.
    let before = seed.sc.sim.params.spring;
    let e = params::set(&mut seed, "material.spring.k1", 0.0).unwrap_err();
    assert_eq!(
        e.to_string(),
        "parameter 'material.spring.k1' = 0: must be a number in (0, inf]"
    );
    assert!(params::set(&mut seed, "material.spring.dl_c", -1e-3).is_err());
    assert!(params::set(&mut seed, "material.spring.k2", -1.0).is_err());
    assert!(params::set(&mut seed, "material.spring.k2", f64::INFINITY).is_err());
    assert!(!seed.apply(&Event::Param("material.spring.dl_c".into(), f64::NAN)));
    assert_eq!(seed.sc.sim.params.spring, before);
    // The seed's printed law has its two more constants; a linear law has its k.
    let lit = vec![
        "tools=[]".to_string(),
        "material.spring={law: seed_literal, k1: 4, k2: 2, dl_c: 1.5, a: 3.5, b: 4}".to_string(),
    ];
    let mut s =
        Session::new(scene::load_with("launch_configs/scenes/seed_example.yaml", &lit).unwrap());
    assert_eq!(names(&s, "material.spring").len(), 5);
    params::set(&mut s, "material.spring.b", 0.0).unwrap();
    assert!(matches!(
        s.sc.sim.params.spring,
        SpringLaw::SeedLiteral { b, .. } if b == 0.0
    ));
    let lin = vec![
        "tools=[]".to_string(),
        "material.spring={law: linear, k: 4}".to_string(),
    ];
    let s =
        Session::new(scene::load_with("launch_configs/scenes/seed_example.yaml", &lin).unwrap());
    assert_eq!(names(&s, "material.spring"), ["material.spring.k"]);
    // Springs calibrated from Young's modulus: k1 is Young's modulus's, the cubic's
    // shape k2 / k1 and dl_c are the law's constants.
    let cal = session(&["material.model=springs"]);
    assert_eq!(
        names(&cal, "material.spring"),
        ["material.spring.dl_c", "material.spring.k2_over_k1"]
    );
    assert_eq!(
        param(&cal, "material.spring.k2_over_k1").unwrap().value,
        2.0e5
    );
    // A FEM material's springs carry no law.
    assert!(names(&session(&[]), "material.spring").is_empty());
}

/// A set of the spring law between ticks replays bit for bit and takes effect from
/// its tick.
#[test]
fn a_spring_law_set_replays_bit_for_bit() {
    let o = ["material.model=springs"];
    let run = |sets: &[(&str, f64)]| {
        let mut s = session(&o);
        for _ in 0..200 {
            s.step();
        }
        for (name, v) in sets {
            let m = Event::Param(name.to_string(), *v).to_msg(201, &s.names);
            assert!(s.apply(&Event::from_msg(&m, &s.names).unwrap()));
        }
        for _ in 0..200 {
            s.step();
        }
        positions(&s)
    };
    let sets = [
        ("material.spring.k2_over_k1", 2.0e6),
        ("material.spring.dl_c", 5e-4),
    ];
    let live = run(&sets);
    assert_eq!(live, run(&sets));
    assert_ne!(live, run(&[]));
}

/// box_rig's probe, streamed and coupled: pressed 3 mm in over 0.3 s.
fn pose_at(z: f64, t: f64) -> palpate::msgs::PoseStamped {
    let mut p = palpate::msgs::PoseStamped::default();
    p.header.stamp = palpate::msgs::Time::from_secs(t);
    p.pose.position.x = 0.02;
    p.pose.position.y = 0.02;
    p.pose.position.z = z;
    p.pose.orientation.w = 1.0;
    p
}

fn rig() -> Session {
    Session::new(scene::load("launch_configs/scenes/box_rig.yaml").unwrap())
}

/// A coupled tool's gains are parameters within the device's limits; a value that
/// breaks Colgate's bound is refused with the bound's numbers, a pair checked as a
/// set: in order for a plain set, the end state for an atomic one.
#[test]
fn a_coupled_tools_gains_are_parameters_within_the_passivity_bound() {
    let s = rig();
    assert_eq!(
        names(&s, "tools.probe.coupling"),
        [
            "tools.probe.coupling.angular_damping",
            "tools.probe.coupling.angular_stiffness",
            "tools.probe.coupling.damping",
            "tools.probe.coupling.damping_ratio",
            "tools.probe.coupling.stiffness",
        ]
    );
    let g = s.coupling(0).unwrap().gains;
    // The device: K_max 1000 N/m at T = 1 ms, b = K_max T / 2 = 0.5 N s/m; the
    // coupling took K = 500 N/m, B = 0.125 N s/m.
    let k = param(&s, "tools.probe.coupling.stiffness").unwrap();
    assert_eq!((k.value, k.min, k.max), (g.stiffness, 0.0, 1000.0));
    assert_eq!(g.stiffness, 500.0);
    assert!(k.constraints.contains("b = 0.5 N s/m"), "{}", k.constraints);
    let b = param(&s, "tools.probe.coupling.damping").unwrap();
    assert_eq!((b.value, b.max), (0.125, 0.5));
    assert_eq!(
        param(&s, "tools.probe.coupling.damping_ratio")
            .unwrap()
            .value,
        0.3
    );
    // K_max itself with B = 0.125: 0.5 + 0.125 >= 0.5, not passive.
    let e = params::check(&s, "tools.probe.coupling.stiffness", 1000.0).unwrap_err();
    assert!(matches!(e, ParamError::Bound { .. }), "{e}");
    assert!(
        e.to_string()
            .starts_with("parameter 'tools.probe.coupling.stiffness' = 1000: not passive")
            && e.to_string().contains("b = 0.500000 N s/m"),
        "{e}"
    );
    // Above K_max: out of range.
    assert!(matches!(
        params::check(&s, "tools.probe.coupling.stiffness", 1000.1),
        Err(ParamError::Range { .. })
    ));
    let set = |v: &[(&str, f64)]| -> Vec<(String, f64)> {
        v.iter()
            .map(|(n, x)| (format!("tools.probe.coupling.{n}"), *x))
            .collect()
    };
    // 900 N/m needs B < 0.05: in order, 900 first is refused (B still 0.125) and
    // B = 0 then taken; B first, both taken; atomically, both in either order.
    let up_first = set(&[("stiffness", 900.0), ("damping", 0.0)]);
    let r = params::check_all(&s, &up_first, false);
    assert!(
        matches!(r[0], Err(ParamError::Bound { .. })) && r[1].is_ok(),
        "{r:?}"
    );
    let down_first = set(&[("damping", 0.0), ("stiffness", 900.0)]);
    assert!(params::check_all(&s, &down_first, false)
        .iter()
        .all(Result::is_ok));
    assert!(params::check_all(&s, &up_first, true)
        .iter()
        .all(Result::is_ok));
    let too_stiff = set(&[("stiffness", 1000.0), ("damping", 0.0)]);
    assert!(params::check_all(&s, &too_stiff, true)
        .iter()
        .all(|r| matches!(r, Err(ParamError::Bound { .. }))));
    // The rotation has its own bound.
    let kr = param(&s, "tools.probe.coupling.angular_stiffness").unwrap();
    assert!(params::check(&s, "tools.probe.coupling.angular_stiffness", kr.max).is_err());
    // A scripted tool has no coupling, so no such parameters.
    assert!(names(&session(&[]), "tools.probe.coupling").is_empty());
}

/// Retuning the coupling between ticks changes what the device is sent from that
/// tick on, and the recorded events replay it bit for bit.
#[test]
fn a_coupling_set_changes_the_wrench_and_replays_bit_for_bit() {
    let gains = [
        ("tools.probe.coupling.damping", 0.0),
        ("tools.probe.coupling.stiffness", 900.0),
        ("tools.probe.coupling.damping_ratio", 0.6),
    ];
    let run = |sets: &[(&str, f64)]| {
        let mut s = rig();
        let dt = s.sc.sim.params.dt;
        let mut wrenches = Vec::new();
        for i in 0..500u32 {
            let t = i as f64 * dt;
            if i == 250 {
                let all: Vec<(String, f64)> =
                    sets.iter().map(|(n, v)| (n.to_string(), *v)).collect();
                assert!(params::check_all(&s, &all, false).iter().all(Result::is_ok));
                for (n, v) in &all {
                    let m = Event::Param(n.clone(), *v).to_msg(s.tick + 1, &s.names);
                    assert!(s.apply(&Event::from_msg(&m, &s.names).unwrap()));
                }
            }
            let z = 0.028 - 0.003 * (t / 0.3).min(1.0);
            assert!(s.apply(&Event::Pose(0, pose_at(z, 100.0 + t))));
            s.step();
            let w = s.wrench(0).wrench.force;
            wrenches.push([w.x.to_bits(), w.y.to_bits(), w.z.to_bits()]);
        }
        (wrenches, positions(&s), s.coupling(0).unwrap().gains)
    };
    let (live, x, g) = run(&gains);
    assert_eq!((g.stiffness, g.damping, g.damping_ratio), (900.0, 0.0, 0.6));
    assert!(g.passivity_margin() > 0.0);
    assert_eq!(g.world_damping, 2.0 * 0.6 * (900.0f64 * g.mass).sqrt());
    let (again, x2, _) = run(&gains);
    assert_eq!((&live, &x), (&again, &x2));
    let (unchanged, _, _) = run(&[]);
    assert_eq!(live[..250], unchanged[..250]);
    assert_ne!(live[250..], unchanged[250..]);
}
