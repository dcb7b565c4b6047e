//! Recording and replay as a user runs them: `simulate --record`, `replay --verify`
//! (passing, and failing with one parameter changed), a rosbag2-style log of
//! `PoseStamped` driving a scene through `--map`, a truncated file recovered, and
//! bad files refused with a clear message. (Over DDS, with independent Python readers
//! and a SIGKILL, the same is tested by `tests/interop/recording.py` in `.ci/run`.)

mod common;
use common::*;
use palpate::msgs::schema::{definition, from_cdr, to_cdr};
use palpate::msgs::{Header, Point, Pose, PoseStamped, Quaternion, Time};
use palpate::record::read::read_file;
use std::collections::BTreeMap;
use std::path::Path;

fn ok(out: &std::process::Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_simulate_recording_replays_bit_for_bit_and_a_changed_parameter_is_located() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("demo.mcap");
    let r = ok(&palpate(&[
        "simulate",
        "--scene",
        "launch_configs/scenes/box_demo.yaml",
        "--steps",
        "600",
        "--record",
        rec.to_str().unwrap(),
    ]));
    // The probe is in contact by then.
    assert!(r["tools"][0]["max_force"].as_f64().unwrap() > 0.01);
    assert_eq!(r["recording"]["outputs_decimated"], 0);
    let v = ok(&palpate(&["replay", rec.to_str().unwrap(), "--verify"]));
    assert_eq!(v["ticks"], 600);
    assert!(v["divergence"].is_null());
    // Every wrench and clock tick, and the mesh states at 60 Hz, were compared.
    assert!(v["compared"].as_u64().unwrap() >= 2 * 600 + 2 * 35, "{v}");
    // One parameter changed: the replay fails and says where.
    let out = palpate(&[
        "replay",
        rec.to_str().unwrap(),
        "--verify",
        "--set",
        "material.damping.b0=0.0021",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("diverges") && err.contains("tick ") && err.contains("field "),
        "{err}"
    );
    let d: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(d["divergence"]["tick"].as_u64().unwrap() >= 1);
    // A key that does not exist is named.
    let out = palpate(&[
        "replay",
        rec.to_str().unwrap(),
        "--verify",
        "--set",
        "material.dampnig.b0=1",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("'dampnig'"));
}

/// A log as `ros2 bag record` writes it, written here with the mcap crate directly:
/// `/phantom/pose` at 500 Hz pressing down 3 mm into box_rig's block, then silence.
fn write_rosbag(path: &Path, seconds: f64) -> usize {
    let f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new().profile("ros2").create(f).unwrap();
    let sid = w
        .add_schema(
            "geometry_msgs/msg/PoseStamped",
            "ros2msg",
            definition("geometry_msgs/msg/PoseStamped")
                .unwrap()
                .as_bytes(),
        )
        .unwrap();
    let cid = w
        .add_channel(sid, "/phantom/pose", "cdr", &BTreeMap::new())
        .unwrap();
    let t0: u64 = 1_700_000_000_000_000_000;
    let n = (seconds * 500.0) as usize;
    for i in 0..n {
        let t = i as f64 / 500.0;
        let depth = 0.003 * (t / (0.6 * seconds)).min(1.0);
        let msg = PoseStamped {
            header: Header {
                stamp: Time::from_secs(1000.0 + t),
                frame_id: "phantom".into(),
            },
            pose: Pose {
                position: Point {
                    x: 0.02,
                    y: 0.02,
                    z: 0.028 - depth,
                },
                orientation: Quaternion::default(),
            },
        };
        let lt = t0 + (t * 1e9) as u64;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: cid,
                sequence: i as u32,
                log_time: lt,
                publish_time: lt,
            },
            &to_cdr(&msg),
        )
        .unwrap();
    }
    w.finish().unwrap();
    n
}

/// Replays a rosbag of `seconds` of phantom poses on `box_rig` with `--record`
/// into `dir/name` and the `extra` arguments; returns the replay's report, the
/// recording's path and the number of poses in the bag.
fn replay_rosbag(
    dir: &Path,
    seconds: f64,
    name: &str,
    extra: &[&str],
) -> (serde_json::Value, std::path::PathBuf, usize) {
    let bag = dir.join("phantom.mcap");
    let n = write_rosbag(&bag, seconds);
    let out = dir.join(name);
    let mut args = vec![
        "replay",
        bag.to_str().unwrap(),
        "--scene",
        "launch_configs/scenes/box_rig.yaml",
        "--map",
        "/phantom/pose=probe",
        "--record",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let r = ok(&palpate(&args));
    (r, out, n)
}

#[test]
fn a_rosbag_of_poses_drives_a_scene_and_its_recording_verifies_and_recovers() {
    let dir = tempfile::tempdir().unwrap();
    let (r, out, n) = replay_rosbag(dir.path(), 0.8, "run.mcap", &[]);
    assert!(r["max_force"].as_f64().unwrap() > 0.02, "{r}");
    let c = read_file(&out).unwrap();
    assert!(c.complete);
    // Every pose of the log is in the recording as received, and the loop events
    // took one per tick at most.
    let pose_id = c.channel_id("/palpate/tool/probe/pose").unwrap();
    assert_eq!(
        c.messages.iter().filter(|m| m.channel == pose_id).count(),
        n
    );
    let ev_id = c.channel_id("/palpate/loop/events").unwrap();
    let events: Vec<palpate::msgs::LoopEvent> = c
        .messages
        .iter()
        .filter(|m| m.channel == ev_id)
        .map(|m| from_cdr(&m.data).unwrap())
        .collect();
    assert_eq!(events.iter().filter(|e| e.kind == 0).count(), n);
    // The replay stops with the last pose (no silence recorded after it).
    assert_eq!(events.iter().filter(|e| e.kind == 1).count(), 0);
    // The new recording is a Palpate recording: it verifies.
    let v = ok(&palpate(&["replay", out.to_str().unwrap(), "--verify"]));
    assert!(v["divergence"].is_null() && v["events"].as_u64().unwrap() as usize == n);
    // Cut it short as a killed writer would: the readable part is recovered, indexed,
    // and still verifies.
    let bytes = std::fs::read(&out).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let info = palpate(&["mcap", "info", cut.to_str().unwrap()]);
    assert!(info.status.success());
    let text = String::from_utf8_lossy(&info.stdout);
    assert!(
        text.contains("cut short") || text.contains("damaged"),
        "{text}"
    );
    let fixed = dir.path().join("fixed.mcap");
    let rec = ok(&palpate(&[
        "mcap",
        "recover",
        cut.to_str().unwrap(),
        fixed.to_str().unwrap(),
    ]));
    let kept = rec["messages"].as_u64().unwrap() as usize;
    let f = read_file(&fixed).unwrap();
    assert!(f.complete && f.stopped.is_none());
    assert!(
        kept > c.messages.len() / 3 && kept < c.messages.len(),
        "{kept}"
    );
    assert_eq!(f.attachments.len(), c.attachments.len());
    // What is kept is what was written, in order.
    for (a, b) in f.messages.iter().zip(&c.messages) {
        assert_eq!((a.log_time, &a.data), (b.log_time, &b.data));
    }
    let v = ok(&palpate(&["replay", fixed.to_str().unwrap(), "--verify"]));
    assert!(v["divergence"].is_null() && v["compared"].as_u64().unwrap() > 100);
}

#[test]
fn wrong_inputs_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("phantom.mcap");
    write_rosbag(&bag, 0.1);
    let run = |extra: &[&str]| {
        let mut a = vec!["replay", bag.to_str().unwrap()];
        a.extend_from_slice(extra);
        let o = palpate(&a);
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    let e = run(&[]);
    assert!(
        e.contains("not a Palpate recording") && e.contains("--map"),
        "{e}"
    );
    let e = run(&[
        "--scene",
        "launch_configs/scenes/box_rig.yaml",
        "--map",
        "/phantom/pose=scalpel",
    ]);
    assert!(
        e.contains("no tool 'scalpel'") && e.contains("probe"),
        "{e}"
    );
    let e = run(&[
        "--scene",
        "launch_configs/scenes/box_rig.yaml",
        "--map",
        "/haptic/pose=probe",
    ]);
    assert!(
        e.contains("'/haptic/pose'") && e.contains("/phantom/pose"),
        "{e}"
    );
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"definitely not an mcap file").unwrap();
    let o = palpate(&["mcap", "info", junk.to_str().unwrap()]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("junk.mcap") && e.contains("not an MCAP file"),
        "{e}"
    );
    let o = palpate(&["replay", "/nonexistent/x.mcap", "--verify"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/x.mcap"));
}

#[test]
fn a_writer_that_falls_behind_drops_outputs_never_inputs_and_counts_them() {
    use palpate::record::{Payload, Recorder, RecordingInfo, Topic};
    use palpate::session::{Event, Session};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("behind.mcap");
    let sc = palpate::scene::load(scene("box_rig")).unwrap();
    let mut s = Session::new(sc);
    let info = RecordingInfo {
        command: "serve".into(),
        namespace: "/palpate".into(),
        mesh_every: 1,
        scene_path: scene("box_rig"),
        wall_clock: true,
        extra: Default::default(),
        viewer: true,
        haptic: false,
    };
    let rec = Recorder::start(&path, &s, &info).unwrap();
    // A backlog of one mesh state at most: the loop outruns the writer.
    rec.set_backlog_limit(20_000);
    let mut sent = 0;
    for tick in 1..=300u64 {
        let pose = PoseStamped {
            header: Header {
                stamp: Time::from_secs(tick as f64 * 1e-3),
                frame_id: String::new(),
            },
            pose: Pose {
                position: Point {
                    x: 0.02,
                    y: 0.02,
                    z: 0.03,
                },
                orientation: Quaternion::default(),
            },
        };
        rec.input(Topic::Pose(0), tick, tick, Payload::Pose(pose.clone()));
        let e = Event::Pose(0, pose);
        s.apply(&e);
        rec.input(
            Topic::Events,
            tick,
            tick,
            Payload::Event(e.to_msg(tick, &s.names)),
        );
        s.step();
        for _ in 0..4 {
            rec.output(
                Topic::MeshState,
                tick,
                tick,
                tick,
                Payload::Mesh(s.mesh_state()),
            );
            sent += 1;
        }
    }
    let st = rec.finish(BTreeMap::new());
    assert!(st.error.is_none(), "{:?}", st.error);
    assert!(st.outputs_decimated > 0, "nothing was dropped");
    let c = read_file(&path).unwrap();
    let count = |t: &str| {
        let id = c.channel_id(t).unwrap();
        c.messages.iter().filter(|m| m.channel == id).count()
    };
    assert_eq!(count("/palpate/tool/probe/pose"), 300);
    assert_eq!(count("/palpate/loop/events"), 300);
    assert_eq!(
        count("/palpate/mesh/state") as u64 + st.outputs_decimated,
        sent
    );
    let meta = c.metadata("palpate.recording").unwrap();
    assert_eq!(meta["outputs_decimated"], st.outputs_decimated.to_string());
}

#[test]
fn a_rosbag_replay_with_a_changed_key_records_the_scene_as_run() {
    let dir = tempfile::tempdir().unwrap();
    let (_, out, _) = replay_rosbag(dir.path(), 0.3, "run.mcap", &["--set", "solver.substeps=3"]);
    let c = read_file(&out).unwrap();
    let scene = String::from_utf8(c.attachments[0].data.clone()).unwrap();
    assert!(scene.contains("substeps: 3"), "{scene}");
    let v = ok(&palpate(&["replay", out.to_str().unwrap(), "--verify"]));
    assert!(v["divergence"].is_null());
}

/// A FEM material with backward Euler (its rotations carried from step to step)
/// records and replays bit for bit too.
#[test]
fn a_fem_recording_replays_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("fem.mcap");
    let r = ok(&palpate(&[
        "simulate",
        "--scene",
        "launch_configs/scenes/box_demo.yaml",
        "--steps",
        "400",
        "--set",
        "material.model=corotated",
        "--set",
        "solver.integrator=backward_euler",
        "--set",
        "solver.substeps=1",
        "--record",
        rec.to_str().unwrap(),
    ]));
    assert!(r["tools"][0]["max_force"].as_f64().unwrap() > 0.01);
    let v = ok(&palpate(&["replay", rec.to_str().unwrap(), "--verify"]));
    assert_eq!(v["ticks"], 400);
    assert!(v["divergence"].is_null(), "{v}");
}

#[test]
fn a_recording_with_a_coupled_tool_verifies_and_a_changed_coupling_is_located() {
    let dir = tempfile::tempdir().unwrap();
    let (_, out, _) = replay_rosbag(dir.path(), 0.6, "coupled.mcap", &[]);
    let c = read_file(&out).unwrap();
    let meta = c.metadata("palpate").unwrap();
    assert_eq!(meta.get("coupled").map(String::as_str), Some("1"));
    // The recorded wrenches are the coupling's: non-zero once pressed.
    let wid = c.channel_id("/palpate/tool/probe/wrench").unwrap();
    let fz: Vec<f64> = c
        .messages
        .iter()
        .filter(|m| m.channel == wid)
        .map(|m| {
            from_cdr::<palpate::msgs::WrenchStamped>(&m.data)
                .unwrap()
                .wrench
                .force
                .z
        })
        .collect();
    assert!(
        fz.iter().cloned().fold(0.0, f64::max) > 0.02,
        "{:?}",
        &fz[fz.len() - 3..]
    );
    // The coupling's state at the mesh rate: the device where the poses put it, the
    // simulated tool offset from it, the force sent equal to the tick's wrench, the
    // gains passive; and `/tf` has the device's frame beside the tool's.
    let cid = c
        .channel_id("/palpate/coupling")
        .expect("a coupling channel");
    let wrench_at: BTreeMap<u32, palpate::msgs::WrenchStamped> = c
        .messages
        .iter()
        .filter(|m| m.channel == wid)
        .map(|m| (m.sequence, from_cdr(&m.data).unwrap()))
        .collect();
    let tf_id = c.channel_id("/tf").unwrap();
    let tf_at: BTreeMap<u32, palpate::msgs::TfMessage> = c
        .messages
        .iter()
        .filter(|m| m.channel == tf_id)
        .map(|m| (m.sequence, from_cdr(&m.data).unwrap()))
        .collect();
    let (mut states, mut held, mut max_offset) = (0, 0, 0.0f64);
    for m in c.messages.iter().filter(|m| m.channel == cid) {
        let cs: palpate::msgs::CouplingState = from_cdr(&m.data).unwrap();
        assert_eq!(cs.tick as u32, m.sequence);
        assert_eq!(cs.tools.len(), 1);
        let t = &cs.tools[0];
        assert_eq!(t.name, "probe");
        assert!(t.passivity_margin > 0.0 && t.stiffness > 0.0, "{t:?}");
        let w = &wrench_at[&m.sequence].wrench.force;
        assert_eq!((t.force.x, t.force.y, t.force.z), (w.x, w.y, w.z));
        let frames: Vec<&str> = tf_at[&m.sequence]
            .transforms
            .iter()
            .map(|f| f.child_frame_id.as_str())
            .collect();
        if t.has_device {
            held += 1;
            let (d, p) = (&t.device_pose.position, &t.tool_pose.position);
            let off = [p.x - d.x, p.y - d.y, p.z - d.z];
            assert!(
                (off[0] - t.offset.x).abs()
                    + (off[1] - t.offset.y).abs()
                    + (off[2] - t.offset.z).abs()
                    < 1e-12,
                "{t:?}"
            );
            max_offset = max_offset.max(off.iter().map(|v| v * v).sum::<f64>().sqrt());
            assert_eq!(frames, ["probe", "probe_device"]);
            let dev = &tf_at[&m.sequence].transforms[1].transform.translation;
            assert_eq!((dev.x, dev.y, dev.z), (d.x, d.y, d.z));
        }
        states += 1;
    }
    let mid = c.channel_id("/palpate/mesh/state").unwrap();
    assert_eq!(
        states,
        c.messages.iter().filter(|m| m.channel == mid).count()
    );
    assert!(held > states / 2, "{held} of {states}");
    // Pressed, the tissue holds the simulated tool back from the device.
    assert!(max_offset > 1e-5, "{max_offset}");
    let v = ok(&palpate(&["replay", out.to_str().unwrap(), "--verify"]));
    assert!(
        v["divergence"].is_null() && v["compared"].as_u64().unwrap() > 600,
        "{v}"
    );
    assert!(
        v["compared_by_topic"]["/palpate/coupling"]
            .as_u64()
            .unwrap()
            >= states as u64,
        "{v}"
    );
    // The simulated tool one gram heavier: the wrench diverges, and is named.
    let o = palpate(&[
        "replay",
        out.to_str().unwrap(),
        "--verify",
        "--set",
        "tools[0].coupling.mass=0.021",
    ]);
    assert!(!o.status.success());
    let d: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(
        d["divergence"]["topic"]
            .as_str()
            .unwrap()
            .contains("wrench"),
        "{d}"
    );
}

/// A recording that ends between a tick's loop event (recorded when the loop takes
/// it) and that tick's clock and wrenches (written after its step), as a killed
/// writer or `mcap recover` can leave it (written here by `mcap recover`'s own
/// writer), is not damaged: it replays and verifies.
/// (`replay` once refused it: "a loop event has tick 445, but the file holds the
/// outputs of at most 444 ticks".)
#[test]
fn a_recording_ending_between_a_loop_event_and_its_ticks_outputs_verifies() {
    let dir = tempfile::tempdir().unwrap();
    let (_, out, _) = replay_rosbag(dir.path(), 0.4, "run.mcap", &[]);
    let c = read_file(&out).unwrap();
    let ev_id = c.channel_id("/palpate/loop/events").unwrap();
    let last = c
        .messages
        .iter()
        .filter(|m| m.channel == ev_id)
        .map(|m| from_cdr::<palpate::msgs::LoopEvent>(&m.data).unwrap().tick)
        .max()
        .unwrap();
    // Every message of the last event's tick and after, except loop events, gone.
    let cut = dir.path().join("cut.mcap");
    let mut kept = c.clone();
    kept.messages
        .retain(|m| m.channel == ev_id || (m.sequence as u64) < last);
    palpate::record::recover::write_contents(&kept, &cut).unwrap();
    let f = read_file(&cut).unwrap();
    let clock = f.channel_id("/clock").unwrap();
    let ticks = f.messages.iter().filter(|m| m.channel == clock).count() as u64;
    assert!(
        ticks < last && ticks > 100,
        "{ticks} clock ticks, last event at {last}"
    );
    let v = ok(&palpate(&["replay", cut.to_str().unwrap(), "--verify"]));
    assert!(
        v["divergence"].is_null() && v["compared"].as_u64().unwrap() > 100,
        "{v}"
    );
}

/// The haptic thread's answers (`serve --haptic-rate`) are recorded with what each
/// was computed from, and `replay --verify` computes every one again from the model
/// of its tick: a recording made as the node makes it verifies, answer by answer;
/// one answer's force changed by 0.1 % is found and named.
#[test]
fn a_haptic_recording_verifies_each_answer_and_a_changed_answer_is_located() {
    use palpate::haptic::local::{Answerer, LOCAL_K_MAX};
    use palpate::record::{Payload, Recorder, RecordingInfo, Topic};
    use palpate::session::{Event, Session};
    let dir = tempfile::tempdir().unwrap();
    let pose_at = |t: f64| {
        // Down 3 mm into box_rig's block over 0.3 s, then held.
        let z = 0.028 - 0.003 * (t / 0.3).min(1.0);
        PoseStamped {
            header: Header {
                stamp: Time::from_secs(t),
                frame_id: "world".into(),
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
    };
    let record = |name: &str, tamper: Option<usize>| {
        let path = dir.path().join(name);
        let mut s = Session::new(palpate::scene::load(scene("box_rig")).unwrap());
        let info = RecordingInfo {
            command: "serve".into(),
            namespace: "/palpate".into(),
            mesh_every: 20,
            scene_path: scene("box_rig"),
            wall_clock: true,
            extra: Default::default(),
            viewer: false,
            haptic: true,
        };
        let rec = Recorder::start(&path, &s, &info).unwrap();
        let (mut answerer, mut n, mut fmax) = (Answerer::default(), 0, 0.0f64);
        // Before the first step the thread answers from no model: no force.
        for q in 0..2 {
            let a = answerer.answer(
                &palpate::haptic::local::LocalModel::default(),
                0,
                1e-4,
                &pose_at(q as f64 * 2.5e-4),
                "probe",
            );
            assert_eq!(a.wrench.force.z, 0.0);
            rec.input(Topic::Haptic(0), 0, 0, Payload::Haptic(a));
            n += 1;
        }
        for tick in 1..=500u64 {
            let t = tick as f64 * 1e-3;
            let p = pose_at(t);
            rec.input(Topic::Pose(0), tick, tick, Payload::Pose(p.clone()));
            let e = Event::Pose(0, p);
            s.apply(&e);
            rec.input(
                Topic::Events,
                tick,
                tick,
                Payload::Event(e.to_msg(tick, &s.names)),
            );
            s.step();
            rec.tick_outputs(&s, tick, info.mesh_every);
            let model = (s.local_model(0, LOCAL_K_MAX), s.tick);
            // Between this step and the next the haptic thread answers four poses,
            // a quarter of a tick apart, from this step's model.
            for q in 0..4 {
                let tau = 1e-5 + q as f64 * 2.5e-4;
                let mut a = answerer.answer(&model.0, model.1, tau, &pose_at(t + tau), "probe");
                if tamper == Some(n) {
                    a.wrench.force.z *= 1.001;
                }
                fmax = fmax.max(a.wrench.force.z);
                rec.input(Topic::Haptic(0), tick, tick, Payload::Haptic(a));
                n += 1;
            }
        }
        let st = rec.finish(BTreeMap::new());
        assert!(st.error.is_none(), "{:?}", st.error);
        (path, n, fmax)
    };
    let (path, n, fmax) = record("haptic.mcap", None);
    // The answers render the tissue: the coupling pulls the device up.
    assert!(fmax > 0.05, "{fmax}");
    let v = ok(&palpate(&["replay", path.to_str().unwrap(), "--verify"]));
    assert!(v["divergence"].is_null(), "{v}");
    assert_eq!(
        v["compared_by_topic"]["/palpate/tool/probe/haptic"], n as u64,
        "{v}"
    );
    let (path, _, _) = record("changed.mcap", Some(1502));
    let o = palpate(&["replay", path.to_str().unwrap(), "--verify"]);
    assert!(!o.status.success());
    let d: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        d["divergence"]["topic"], "/palpate/tool/probe/haptic",
        "{d}"
    );
    assert_eq!(d["divergence"]["field"], "wrench.force.z", "{d}");
    // Answer 1502, the first of tick 376 (two at tick 0, then four a tick).
    assert_eq!(d["divergence"]["tick"], 376, "{d}");
}

/// The replay reads a recording in file order (`replay/feed.rs`): a file whose ticks
/// go back on a topic is named as damaged, not replayed in some other order; and
/// `mcap recover` refuses to write over the file it reads.
#[test]
fn a_recording_out_of_order_is_named_and_recover_will_not_overwrite_its_input() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("demo.mcap");
    ok(&palpate(&[
        "simulate",
        "--scene",
        "launch_configs/scenes/box_demo.yaml",
        "--steps",
        "300",
        "--record",
        rec.to_str().unwrap(),
    ]));
    // The clock of ticks 100 and 101 swapped in the file.
    let mut c = read_file(&rec).unwrap();
    let clock = c.channel_id("/clock").unwrap();
    let at = |c: &palpate::record::read::Contents, tick: u32| {
        c.messages
            .iter()
            .position(|m| m.channel == clock && m.sequence == tick)
            .unwrap()
    };
    let (i, j) = (at(&c, 100), at(&c, 101));
    let (a, b) = (c.messages[i].clone(), c.messages[j].clone());
    c.messages[i] = b;
    c.messages[j] = a;
    let swapped = dir.path().join("swapped.mcap");
    palpate::record::recover::write_contents(&c, &swapped).unwrap();
    let out = palpate(&["replay", swapped.to_str().unwrap(), "--verify"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/clock")
            && err.contains("tick 100 after one of tick 101")
            && err.contains("out of order"),
        "{err}"
    );
    // Recovering into the input itself is refused, and the input is left whole.
    let before = std::fs::read(&rec).unwrap();
    let out = palpate(&[
        "mcap",
        "recover",
        rec.to_str().unwrap(),
        rec.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("is the input"), "{err}");
    assert_eq!(std::fs::read(&rec).unwrap(), before);
    ok(&palpate(&["replay", rec.to_str().unwrap(), "--verify"]));
}
