//! Virtual coupling as the device sees it: the wrench sent is the coupling's
//! spring-damper force (saturated), it balances the tissue once the tool is still,
//! the gains keep Colgate's bound for any declared device, and bad settings are
//! named by their key.

mod common;
use common::*;
use nalgebra::Vector3;
use palpate::haptic::coupling::{CouplingSpec, DeviceLimits, Gains};
use palpate::msgs::{Header, Point, Pose, PoseStamped, Quaternion, Time};
use palpate::session::{Event, Session};

fn pose_at(z: f64, t: f64) -> PoseStamped {
    PoseStamped {
        header: Header {
            stamp: Time::from_secs(t),
            frame_id: "device".into(),
        },
        pose: Pose {
            position: Point {
                x: 0.02,
                y: 0.02,
                z,
            },
            orientation: Quaternion::default(),
        },
    }
}

/// box_rig's probe (radius 8 mm over a block whose top is at z = 20 mm) pressed 3 mm
/// in over 0.3 s, then held: the wrench is the coupling's spring-damper force at
/// every tick, saturated only within the device's limits, and once the tool is still
/// it balances the tissue's force on the tool.
#[test]
fn the_wrench_is_the_coupling_force_and_balances_the_tissue() {
    let sc = palpate::scene::load(scene("box_rig")).unwrap();
    let mut s = Session::new(sc);
    assert_eq!(s.coupled(), vec![true]);
    let dt = s.sc.sim.params.dt;
    let mut prev = Vector3::zeros();
    let mut unsaturated = 0;
    let mut held = Vec::new();
    for i in 0..900 {
        let t = i as f64 * dt;
        let z = 0.028 - 0.003 * (t / 0.3).min(1.0);
        assert!(s.apply(&Event::Pose(0, pose_at(z, 100.0 + t))));
        s.step();
        let c = s.coupling(0).unwrap();
        let g = c.gains;
        let (v, _) = c.tool_velocity();
        let (vd, _) = c.device_velocity();
        let offset = c.tool_pose().translation.vector - c.device_pose().translation.vector;
        let spring_damper = g.stiffness * offset + g.damping * (v - vd);
        let w = s.wrench(0);
        let f = Vector3::new(w.wrench.force.x, w.wrench.force.y, w.wrench.force.z);
        // Stamped with the pose it answers.
        assert_eq!(w.header.stamp, Time::from_secs(100.0 + t));
        let within = spring_damper.norm() <= g.max_force
            && (spring_damper - prev).norm() <= g.max_force_rate * dt;
        if within {
            assert_eq!(f, spring_damper, "tick {i}");
            unsaturated += 1;
        } else {
            assert!(f.norm() <= g.max_force * (1.0 + 1e-12), "tick {i}");
            assert!(
                (f - prev).norm() <= g.max_force_rate * dt * (1.0 + 1e-9),
                "tick {i}"
            );
            assert!(c.output.saturated);
        }
        prev = f;
        if i >= 600 {
            held.push((f.z, s.sc.sim.contact.tools[0].output.force[2]));
        }
    }
    assert!(unsaturated > 800, "{unsaturated}");
    // Held still for 0.3 s after 0.3 s to settle: the tool is at rest, the coupling
    // holds it against the tissue, so the device feels the tissue's push (upward):
    // its mean within 3 %, and smoother than the tissue's raw force (the
    // position-based contact's force varies from tick to tick; the tool's mass and
    // the coupling filter it).
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let sd = |v: &[f64]| {
        let m = mean(v);
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt()
    };
    let (felt, tissue): (Vec<f64>, Vec<f64>) = held.iter().cloned().unzip();
    let (fm, tm) = (mean(&felt), mean(&tissue));
    assert!(tm > 0.05, "{tm}");
    assert!((fm - tm).abs() < 0.03 * tm, "felt {fm}, tissue {tm}");
    assert!(
        sd(&felt) < 0.2 * sd(&tissue),
        "{} {}",
        sd(&felt),
        sd(&tissue)
    );
    let w = s.wrench(0).wrench.force;
    // The simulated tool stopped short of the device by force / K.
    let c = s.coupling(0).unwrap();
    let gap = c.output.offset[2];
    assert!((gap - w.z / c.gains.stiffness).abs() < 1e-3 * gap, "{gap}");
    // Direct rendering, the same press: the tool goes where the device is and the
    // wrench is the tissue's own.
    let sc = palpate::scene::load_with(
        scene("box_rig"),
        &["tools[0].coupling.enabled=false".to_string()],
    )
    .unwrap();
    let mut d = Session::new(sc);
    assert_eq!(d.coupled(), vec![false]);
    let mut direct = Vec::new();
    for i in 0..900 {
        let t = i as f64 * dt;
        let z = 0.028 - 0.003 * (t / 0.3).min(1.0);
        d.apply(&Event::Pose(0, pose_at(z, t)));
        d.step();
        let wd = d.wrench(0).wrench.force;
        assert_eq!(wd.z, d.sc.sim.contact.tools[0].output.filtered_force[2]);
        if i >= 600 {
            direct.push(wd.z);
        }
    }
    // Coupled, the tool sits the offset above the device, so it presses less deep.
    assert!(fm < mean(&direct), "{fm} {}", mean(&direct));
}

/// For devices from 100 N/m to 10 kN/m at 250 us to 2 ms, with and without a
/// declared damping, the chosen gains keep b > K T / 2 + B, never exceed the
/// declared stiffness, and damp the simulated tool against the world, never less.
#[test]
fn the_chosen_gains_keep_colgates_bound() {
    for &k_max in &[100.0, 1000.0, 3000.0, 10000.0] {
        for &t in &[2.5e-4, 5e-4, 1e-3, 2e-3] {
            for &damping in &[None, Some(0.1), Some(5.0)] {
                for &mass in &[0.01, 0.05, 0.5] {
                    let spec = CouplingSpec {
                        mass,
                        device: DeviceLimits {
                            max_stiffness: k_max,
                            sample_period: Some(t),
                            damping,
                            max_torque: 0.1,
                            ..Default::default()
                        },
                        ..Default::default()
                    };
                    let g = Gains::choose(&spec, 0.008, 1e-3).unwrap();
                    let b = damping.unwrap_or(0.5 * k_max * t);
                    assert_eq!(g.device_damping, b);
                    assert!(b > 0.5 * g.stiffness * t + g.damping, "{g:?}");
                    assert!(g.passivity_margin() > 0.0 && g.angular_passivity_margin() > 0.0);
                    assert!(g.stiffness <= k_max && g.stiffness > 0.0);
                    assert!(g.damping > 0.0 && g.world_damping >= 0.0);
                    assert!(g.angular_world_damping >= 0.0);
                }
            }
        }
    }
}

#[test]
fn bad_coupling_settings_are_named() {
    let err = |set: &str| {
        palpate::scene::load_with(scene("box_rig"), &[set.to_string()])
            .unwrap_err()
            .to_string()
    };
    let e = err("tools[0].coupling.device.max_stiffness=-5");
    assert!(
        e.contains("tools[0].coupling.device.max_stiffness") && e.contains("-5"),
        "{e}"
    );
    assert!(!e.contains("no key"), "{e}");
    let e = err("tools[0].coupling.mass=0");
    assert!(
        e.contains("tools[0].coupling.mass") && e.contains("positive"),
        "{e}"
    );
    let e = err("tools[0].coupling.device.sample_period=-0.001");
    assert!(e.contains("tools[0].coupling.device.sample_period"), "{e}");
    // A scripted tool has no device.
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(scene("box_demo")).unwrap();
    let text = text.replacen(
        "    contact: { compliance: 0, margin: 0.001 }\n",
        "    contact: { compliance: 0, margin: 0.001 }\n    coupling: { enabled: true }\n",
        1,
    );
    assert!(text.contains("coupling"));
    let path = dir.path().join("scripted.yaml");
    std::fs::write(&path, text).unwrap();
    let e = palpate::scene::load(&path).unwrap_err().to_string();
    assert!(
        e.contains("tools[0].coupling.enabled") && e.contains("trajectory"),
        "{e}"
    );
}

/// The haptic thread's model: right after a step, at the device's pose, it gives
/// the coupling's own spring-damper force; between steps it follows the device
/// (stiffer by K per metre), and a direct-rendering tool's model pushes harder
/// deeper and never pulls.
#[test]
fn the_local_model_matches_the_step_and_follows_the_device_between_steps() {
    let sc = palpate::scene::load(scene("box_rig")).unwrap();
    let mut s = Session::new(sc);
    let dt = s.sc.sim.params.dt;
    for i in 0..500 {
        let t = i as f64 * dt;
        let z = 0.028 - 0.003 * (t / 0.3).min(1.0);
        s.apply(&Event::Pose(0, pose_at(z, t)));
        s.step();
    }
    let m = s.local_model(0, 1000.0);
    assert!(m.active && m.coupled);
    let c = s.coupling(0).unwrap();
    let xd = c.device_pose().translation.vector;
    let vd = c.device_velocity().0;
    let f = m.force(&xd, &vd, 0.0);
    let raw = Vector3::from(c.output.raw_force);
    assert!((f - raw).norm() < 1e-12 * raw.norm().max(1.0), "{f} {raw}");
    // A quarter of a step later, the device 0.1 mm deeper: 0.1 mm times K more.
    let deeper = xd - Vector3::new(0.0, 0.0, 1e-4);
    let f2 = m.force(&deeper, &vd, 0.25 * dt);
    let (v, _) = c.tool_velocity();
    let expect = raw + c.gains.stiffness * (Vector3::new(0.0, 0.0, 1e-4) + v * 0.25 * dt);
    assert!((f2 - expect).norm() < 1e-9, "{f2} {expect}");
    // Direct rendering: the tissue's force, stiffer deeper, zero when pulled out.
    let sc = palpate::scene::load_with(
        scene("box_rig"),
        &["tools[0].coupling.enabled=false".to_string()],
    )
    .unwrap();
    let mut d = Session::new(sc);
    for i in 0..500 {
        let t = i as f64 * dt;
        let z = 0.028 - 0.003 * (t / 0.3).min(1.0);
        d.apply(&Event::Pose(0, pose_at(z, t)));
        d.step();
    }
    let m = d.local_model(0, 1000.0);
    assert!(m.active && !m.coupled && m.stiffness > 0.0 && m.stiffness <= 1000.0);
    let x0 = m.origin;
    let at = m.force(&x0, &Vector3::zeros(), 0.0);
    assert_eq!(
        at,
        Vector3::from(d.sc.sim.contact.tools[0].output.filtered_force)
    );
    let push = m.force(&(x0 - Vector3::new(0.0, 0.0, 1e-4)), &Vector3::zeros(), 0.0);
    assert!(push.z > at.z);
    let out = m.force(&(x0 + Vector3::new(0.0, 0.0, 0.01)), &Vector3::zeros(), 0.0);
    assert_eq!(out, Vector3::zeros());
}

#[test]
fn a_haptic_rate_out_of_range_is_refused_by_name() {
    let out = palpate(&[
        "serve",
        "--scene",
        "launch_configs/scenes/box_rig.yaml",
        "--haptic-rate",
        "9000",
        "--duration",
        "0.1",
    ]);
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("--haptic-rate 9000") && e.contains("1000 and 4000"),
        "{e}"
    );
}
