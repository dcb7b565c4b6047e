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
