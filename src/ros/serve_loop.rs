//! The fixed-rate loop of `palpate serve`, in phases.
//!
//! Each tick, on the loop's own OS thread ([`run_loop`]):
//! 1. **pace** ([`Pacer::wait`]): sleep to 200 us before the deadline, then spin;
//! 2. **take inputs** ([`Loop::take_poses`], [`Loop::take_requests`]): the latest
//!    valid pose of each streamed tool, a retraction when a tool's poses stopped,
//!    the services' reset and pause, the parameter sets; each becomes a
//!    [`crate::session::Event`], applied and recorded with this tick;
//! 3. **step** ([`Loop::step`]): the session's step, timed;
//! 4. **haptic model** ([`Loop::leave_models`]): each tool's local contact model
//!    for the haptic thread (with `--haptic-rate`);
//! 5. **publish and record** ([`Loop::publish`]): the wrenches every tick, the mesh,
//!    contacts and viewer topics at the mesh rate, to the publisher thread's queue,
//!    the recorder and the live view, none of which the loop ever waits on;
//! 6. **report** ([`Loop::report`], once a second): the diagnostics message and
//!    the status line;
//! 7. **keep the schedule** ([`Pacer::keep`]): count a deadline miss, set the next
//!    deadline.
//!
//! Nothing here talks DDS: the loop reads its inputs from mutex slots and channels
//! that the node's DDS tasks fill ([`super::node`]), and hands its outputs to a
//! bounded queue that the publisher thread empties.

use super::node::{set_realtime_priority, Command, LoopStats, MeshOut, Models, Out, Slots};
use super::stats::{Histogram, Spread};
use crate::haptic::local::LOCAL_K_MAX;
use crate::live::{Channel, Frame, LiveMsg, LiveView};
use crate::msgs::{DiagnosticArray, DiagnosticStatus, Header, KeyValue, Time};
use crate::record::{wall_ns, Payload, Recorder, Topic};
use crate::session::{Event, Session};
use nalgebra::Vector3;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::TrySendError;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// What the loop talks to: pose slots, the publisher queue, service commands and the
/// recorder.
pub(super) struct LoopIo {
    pub slots: Slots,
    pub tx: std::sync::mpsc::SyncSender<Out>,
    pub commands: std::sync::mpsc::Receiver<Command>,
    /// Parameter sets from the parameter services.
    pub params: std::sync::mpsc::Receiver<super::params::SetRequest>,
    pub recorder: Option<Recorder>,
    /// With --haptic-rate: where the loop leaves each tool's local model.
    pub models: Option<Models>,
    /// Tools whose wrenches the haptic thread sends (the loop only records them).
    pub haptic_tools: Vec<bool>,
    /// With `--foxglove`: the live view's queue.
    pub live: Option<LiveView>,
}

/// Runs the loop until `stop` is set or `duration` (s) has passed; the mesh
/// outputs every `mesh_every` ticks, the report every `rate` ticks.
pub(super) fn run_loop(
    s: Session,
    io: LoopIo,
    duration: Option<f64>,
    stop: Arc<AtomicBool>,
    mesh_every: u64,
    rate: f64,
) -> LoopStats {
    let mut pacer = Pacer::new(Duration::from_secs_f64(s.sc.sim.params.dt));
    let mut l = Loop::new(s, io, mesh_every);
    let per_second = (rate.round() as u64).max(1);
    loop {
        if stop.load(Ordering::Relaxed)
            || duration.is_some_and(|d| pacer.start.elapsed().as_secs_f64() >= d)
        {
            break;
        }
        let tick_at = pacer.wait();
        l.take_poses(tick_at);
        l.take_requests();
        let done = l.step(tick_at);
        l.leave_models(done);
        l.publish();
        if l.st.ticks.is_multiple_of(per_second) {
            l.report(tick_at, per_second);
        }
        pacer.keep(done, &mut l.st);
    }
    l.finish(&pacer)
}

/// The loop's clock: its schedule of deadlines and the spread of its periods.
struct Pacer {
    period: Duration,
    start: Instant,
    /// The next tick's deadline.
    next: Instant,
    last_tick: Instant,
    /// The tick periods (the first, from start-up, left out).
    periods: Spread,
    first_period: bool,
}

impl Pacer {
    fn new(period: Duration) -> Pacer {
        let start = Instant::now();
        Pacer {
            period,
            start,
            next: start + period,
            last_tick: start,
            periods: Spread::default(),
            first_period: true,
        }
    }

    /// Waits for the deadline (sleeps to 200 us before it, then spins) and
    /// returns the tick's start.
    fn wait(&mut self) -> Instant {
        let now = Instant::now();
        if self.next > now + Duration::from_micros(200) {
            std::thread::sleep(self.next - now - Duration::from_micros(200));
        }
        while Instant::now() < self.next {
            std::hint::spin_loop();
        }
        let tick_at = Instant::now();
        if !std::mem::take(&mut self.first_period) {
            self.periods.add((tick_at - self.last_tick).as_secs_f64());
        }
        self.last_tick = tick_at;
        tick_at
    }

    /// After a tick whose work ended at `done`: counts a deadline miss, and keeps
    /// the schedule (a late tick is caught up by the next ones, so the rate holds;
    /// only when more than 10 periods behind, resynchronises rather than bursts).
    fn keep(&mut self, done: Instant, st: &mut LoopStats) {
        if done > self.next + self.period {
            st.deadline_misses += 1;
        }
        self.next += self.period;
        if done > self.next + 10 * self.period {
            self.next = done + self.period;
        }
    }
}

/// The loop's state between ticks: the session, what it talks to, and its
/// statistics (fixed-size, allocated once).
struct Loop {
    s: Session,
    io: LoopIo,
    st: LoopStats,
    mesh_every: u64,
    /// Per tool: the pose timeout (s), and when its last pose was taken.
    timeouts: Vec<f64>,
    last_pose_at: Vec<Option<Instant>>,
    /// The session's step times.
    step_times: Histogram,
    /// Stage: from a pose's arrival (the input task) to the tick that takes it.
    wait_times: Histogram,
    /// This second's waits and steps (for the report).
    second_waits: Histogram,
    second_steps: Histogram,
    second_start: Instant,
    /// Deadline misses at the last report.
    last_misses: u64,
    rec_error_reported: bool,
}

impl Loop {
    fn new(s: Session, io: LoopIo, mesh_every: u64) -> Loop {
        let n = s.names.len();
        let timeouts =
            s.sc.pose_timeouts
                .iter()
                .map(|t| t.unwrap_or(0.5))
                .collect();
        Loop {
            s,
            io,
            st: LoopStats {
                realtime: set_realtime_priority(),
                ..Default::default()
            },
            mesh_every,
            timeouts,
            last_pose_at: vec![None; n],
            step_times: Histogram::new(),
            wait_times: Histogram::new(),
            second_waits: Histogram::new(),
            second_steps: Histogram::new(),
            second_start: Instant::now(),
            last_misses: 0,
            rec_error_reported: false,
        }
    }

    /// Applies an event and records it (inputs are never dropped).
    fn decide(&mut self, e: Event) {
        decide(&mut self.s, &self.io.recorder, e);
    }

    /// Inputs: the latest valid pose of each streamed tool (never waits), or its
    /// retraction when its poses stopped for longer than its timeout.
    fn take_poses(&mut self, tick_at: Instant) {
        for k in 0..self.io.slots.len() {
            let Some(slot) = &self.io.slots[k] else {
                continue;
            };
            let (mut latest, mut received_at) = (None, None);
            if let Ok(mut sl) = slot.try_lock() {
                latest = sl.latest.take();
                received_at = sl.received_at.take();
                self.st.poses_invalid += sl.invalid;
                sl.invalid = 0;
            }
            if let Some(msg) = latest {
                self.st.poses_received += 1;
                if let Some(at) = received_at {
                    let ns = tick_at.saturating_duration_since(at).as_nanos() as u64;
                    self.wait_times.record(ns);
                    self.second_waits.record(ns);
                }
                self.decide(Event::Pose(k, msg));
                self.last_pose_at[k] = Some(tick_at);
            } else if let Some(t) = self.last_pose_at[k] {
                let timeout = self.timeouts[k];
                if self.s.sc.sim.contact.tools[k].active && (tick_at - t).as_secs_f64() > timeout {
                    self.decide(Event::Retract(k));
                    self.st.retractions += 1;
                    tracing::warn!(tool = %self.s.names[k], "no pose for {timeout} s: tool retracted");
                }
            }
        }
    }

    /// Inputs: the services' commands, each answered once applied, and the
    /// parameter sets, checked against the session as a whole
    /// ([`crate::session::params::check_all`]) and applied as events (all or none
    /// of an atomic set).
    fn take_requests(&mut self) {
        while let Ok(c) = self.io.commands.try_recv() {
            let ticks = self.st.ticks;
            match c {
                Command::Reset(ack) => {
                    self.decide(Event::Reset);
                    let _ = ack.send(format!("reset to rest at tick {ticks}"));
                }
                Command::Pause(p, ack) => {
                    self.decide(Event::Pause(p));
                    let _ = ack.send(if p {
                        format!("paused at tick {ticks}")
                    } else {
                        format!("resumed at tick {ticks}")
                    });
                }
            }
        }
        while let Ok((sets, atomic, ack)) = self.io.params.try_recv() {
            // Checked together: a bound two parameters share (a coupling's
            // passivity) holds for the set as a whole, in its order.
            let mut verdicts: Vec<Result<(), String>> =
                crate::session::params::check_all(&self.s, &sets, atomic)
                    .into_iter()
                    .map(|r| r.map_err(|e| e.to_string()))
                    .collect();
            if atomic && verdicts.iter().any(Result::is_err) {
                for v in &mut verdicts {
                    if v.is_ok() {
                        *v =
                            Err("not set: another parameter of this atomic set was refused".into());
                    }
                }
            }
            for ((name, value), v) in sets.into_iter().zip(&verdicts) {
                if v.is_ok() {
                    self.decide(Event::Param(name, value));
                }
            }
            let _ = ack.send(verdicts);
        }
    }

    /// The step; returns when it ended.
    fn step(&mut self, tick_at: Instant) -> Instant {
        self.s.step();
        let done = Instant::now();
        let step_ns = (done - tick_at).as_nanos().min(u64::MAX as u128) as u64;
        self.step_times.record(step_ns);
        self.second_steps.record(step_ns);
        self.st.ticks += 1;
        done
    }

    /// The haptic thread's models, refreshed each step (never waits: if the
    /// thread holds the lock, it keeps the last ones one more tick).
    fn leave_models(&mut self, done: Instant) {
        if let Some(m) = &self.io.models {
            if let Ok(mut m) = m.try_lock() {
                for (k, slot) in m.iter_mut().enumerate() {
                    *slot = (self.s.local_model(k, LOCAL_K_MAX), done, self.s.tick);
                }
            }
        }
    }

    /// Outputs: each tool's wrench and the clock every tick, the mesh, contacts
    /// and viewer topics every `mesh_every` ticks; to the live view (only what its
    /// clients subscribed to), the recorder and the publisher thread's queue (a
    /// full queue drops the message and counts it).
    fn publish(&mut self) {
        let (s, io, st) = (&self.s, &self.io, &mut self.st);
        let (rec, live) = (&io.recorder, &io.live);
        let tick = s.tick;
        let wall = if rec.is_some() || live.is_some() {
            wall_ns()
        } else {
            0
        };
        for (k, &by_haptic) in io.haptic_tools.iter().enumerate() {
            let msg = s.wrench(k);
            if let Some(lv) = live.as_ref().filter(|lv| lv.wants(Channel::Wrench(k))) {
                lv.offer(wall, LiveMsg::Wrench(k, msg.clone()));
            }
            if let Some(r) = rec {
                r.output(
                    Topic::Wrench(k),
                    wall,
                    wall,
                    tick,
                    Payload::Wrench(msg.clone()),
                );
            }
            if by_haptic {
                continue;
            }
            if let Err(TrySendError::Full(_)) = io.tx.try_send(Out::Wrench(k, msg, Instant::now()))
            {
                st.outputs_dropped += 1;
            }
        }
        if let Some(r) = rec {
            r.output(Topic::Clock, wall, wall, tick, Payload::Clock(s.clock()));
        }
        if !tick.is_multiple_of(self.mesh_every) {
            return;
        }
        let (state, contacts) = (s.mesh_state(), s.contacts());
        let (marker, tools, tf) = (s.marker(), s.tool_markers(), s.tf());
        let coupling = s.any_coupled().then(|| s.coupling_state());
        // The live view gets copies of what its subscribers asked for.
        if let Some(lv) = live.as_ref().filter(|lv| lv.wants_frame()) {
            let f = Frame {
                state: lv.wants(Channel::MeshState).then(|| state.clone()),
                marker: lv.wants(Channel::Marker).then(|| marker.clone()),
                contacts: lv.wants(Channel::Contacts).then(|| contacts.clone()),
                tools: lv.wants(Channel::ToolMarkers).then(|| tools.clone()),
                tf: lv.wants(Channel::Tf).then(|| tf.clone()),
                coupling: coupling
                    .as_ref()
                    .filter(|_| lv.wants(Channel::Coupling))
                    .cloned(),
            };
            lv.offer(wall, LiveMsg::Frame(Box::new(f)));
        }
        if let Some(r) = rec {
            r.output(
                Topic::MeshState,
                wall,
                wall,
                tick,
                Payload::Mesh(state.clone()),
            );
            r.output(
                Topic::Contacts,
                wall,
                wall,
                tick,
                Payload::Contacts(contacts.clone()),
            );
            if let Some(c) = &coupling {
                r.output(
                    Topic::Coupling,
                    wall,
                    wall,
                    tick,
                    Payload::Coupling(c.clone()),
                );
            }
            r.viewer_outputs(s, wall, tick);
        }
        let b = Box::new(MeshOut {
            state,
            marker,
            contacts,
            tools,
            tf,
            coupling,
        });
        if let Err(TrySendError::Full(_)) = io.tx.try_send(Out::Mesh(b)) {
            st.outputs_dropped += 1;
        }
    }

    /// Once a second (`per_second` ticks): the diagnostics message of this
    /// second, to the recorder, the live view and the publisher, and the status
    /// line on stderr.
    fn report(&mut self, tick_at: Instant, per_second: u64) {
        // This second's steps (the ticks since the last report).
        let med = self.second_steps.quantile(0.5) as f64 * 1e-3;
        let max = self.second_steps.max() as f64 * 1e-3;
        self.second_steps.clear();
        let achieved = per_second as f64 / (tick_at - self.second_start).as_secs_f64().max(1e-9);
        self.second_start = tick_at;
        let wait_med = self.second_waits.quantile(0.5) as f64 * 1e-3;
        self.second_waits.clear();
        let (s, st) = (&self.s, &self.st);
        let (rec, live) = (&self.io.recorder, &self.io.live);
        let rec_error = rec.as_ref().and_then(|r| r.error());
        let level = if rec_error.is_some() {
            2
        } else if st.deadline_misses > self.last_misses {
            1
        } else {
            0
        };
        let strain =
            crate::sim::constraints::max_strain(&s.sc.sim.model.springs, &s.sc.sim.state.x);
        let energy = s.sc.sim.energy();
        let kv = |k: &str, v: String| KeyValue {
            key: k.into(),
            value: v,
        };
        let mut values = vec![
            kv("achieved_rate_hz", format!("{achieved:.1}")),
            kv("step_time_median_us", format!("{med:.1}")),
            kv("step_time_max_us", format!("{max:.1}")),
            kv("pose_wait_median_us", format!("{wait_med:.1}")),
            kv("deadline_misses", st.deadline_misses.to_string()),
            kv("max_strain", format!("{strain:.5}")),
            kv("kinetic_energy_j", format!("{:.6e}", energy.kinetic)),
            kv("total_energy_j", format!("{:.6e}", energy.total())),
            kv("dropped_inputs", st.poses_invalid.to_string()),
            kv("dropped_outputs", st.outputs_dropped.to_string()),
            kv("retractions", st.retractions.to_string()),
        ];
        // Each coupled tool: how far the simulated tool is from the device,
        // Colgate's margin of its gains, and the ticks its output was saturated.
        for k in 0..s.names.len() {
            if let Some(c) = s.coupling(k) {
                let o = c.output.offset;
                let name = &s.names[k];
                values.push(kv(
                    &format!("{name}_coupling_offset_mm"),
                    format!("{:.3} {:.3} {:.3}", o[0] * 1e3, o[1] * 1e3, o[2] * 1e3),
                ));
                values.push(kv(
                    &format!("{name}_coupling_angle_deg"),
                    format!("{:.3}", c.output.angle.to_degrees()),
                ));
                values.push(kv(
                    &format!("{name}_passivity_margin_ns_per_m"),
                    format!("{:.4}", c.gains.passivity_margin()),
                ));
                values.push(kv(
                    &format!("{name}_saturated_ticks"),
                    c.saturated_ticks.to_string(),
                ));
            }
        }
        if let Some(lv) = live {
            values.push(kv("foxglove_dropped", lv.dropped().to_string()));
            values.push(kv("foxglove_logged", lv.logged().to_string()));
            values.push(kv(
                "foxglove_outbox_full",
                lv.outbox_full()
                    .map_or("not watched".into(), |n| n.to_string()),
            ));
        }
        if let Some(r) = rec {
            values.push(kv("recording_decimated", r.decimated().to_string()));
            values.push(kv("recording_error", rec_error.clone().unwrap_or_default()));
        }
        let status = DiagnosticStatus {
            level,
            name: "palpate: loop".into(),
            message: match (&rec_error, level) {
                (Some(e), _) => format!("recording stopped: {e}"),
                (None, 0) => "ok".into(),
                _ => format!(
                    "{} deadline misses in the last second",
                    st.deadline_misses - self.last_misses
                ),
            },
            hardware_id: s.sc.name.clone(),
            values,
        };
        if let (Some(e), false) = (&rec_error, self.rec_error_reported) {
            status!("palpate: recording stopped ({e}); still simulating");
            self.rec_error_reported = true;
        }
        self.last_misses = st.deadline_misses;
        status!(
            "palpate: t {:.1} s, {achieved:.0} Hz, step {med:.0} us (max {max:.0}), misses {}, {}",
            s.sc.sim.state.time,
            st.deadline_misses,
            tool_forces(s)
        );
        let diag = DiagnosticArray {
            header: Header {
                stamp: Time::from_secs(s.sc.sim.state.time),
                frame_id: "world".into(),
            },
            status: vec![status],
        };
        if let Some(r) = rec {
            let wall = wall_ns();
            r.output(
                Topic::Diagnostics,
                wall,
                wall,
                s.tick,
                Payload::Diagnostics(diag.clone()),
            );
        }
        if let Some(lv) = live.as_ref().filter(|lv| lv.wants(Channel::Diagnostics)) {
            lv.offer(wall_ns(), LiveMsg::Diagnostics(diag.clone()));
        }
        let _ = self.io.tx.try_send(Out::Diagnostics(diag));
    }

    /// The run's statistics, the live view closed.
    fn finish(self, pacer: &Pacer) -> LoopStats {
        let mut st = self.st;
        st.seconds = pacer.start.elapsed().as_secs_f64();
        if let Some(lv) = self.io.live {
            st.foxglove_dropped = lv.dropped();
            st.foxglove_logged = lv.logged();
            // Counted once the server has stopped, its clients' last moments too.
            st.foxglove_outbox_full = lv.finish();
        }
        st.achieved_rate = st.ticks as f64 / st.seconds.max(1e-9);
        let us = |ns: u64| ns as f64 * 1e-3;
        st.step_us_median = us(self.step_times.quantile(0.5));
        st.step_us_p99 = us(self.step_times.quantile(0.99));
        st.step_us_max = us(self.step_times.max());
        st.stage_wait_us_median = us(self.wait_times.quantile(0.5));
        st.stage_wait_us_p99 = us(self.wait_times.quantile(0.99));
        if pacer.periods.len() > 1 {
            st.period_jitter_us = pacer.periods.std_dev() * 1e6;
        }
        st
    }
}

/// Applies an event and records it (inputs are never dropped).
pub(super) fn decide(s: &mut Session, rec: &Option<Recorder>, e: Event) {
    s.apply(&e);
    if let Some(r) = rec {
        let now = wall_ns();
        r.input(
            Topic::Events,
            now,
            now,
            Payload::Event(e.to_msg(s.tick + 1, &s.names)),
        );
    }
}

/// The status line's part on the tools: each one's normal force (the coupling's
/// for a coupled tool, with its offset), and its contacts.
fn tool_forces(s: &Session) -> String {
    let forces: Vec<String> =
        s.sc.sim
            .contact
            .tools
            .iter()
            .enumerate()
            .map(|(k, t)| match s.coupling(k) {
                Some(c) => format!(
                    "{} fz {:+.4} N coupled, offset {:.2} mm ({} contacts)",
                    t.name,
                    s.wrench(k).wrench.force.z,
                    Vector3::from(c.output.offset).norm() * 1e3,
                    t.output.contact_points
                ),
                None => format!(
                    "{} fz {:+.4} N ({} contacts)",
                    t.name,
                    if t.active {
                        t.output.filtered_force[2]
                    } else {
                        0.0
                    },
                    t.output.contact_points
                ),
            })
            .collect();
    forces.join(", ")
}

#[cfg(test)]
mod tests {
    //! The loop driven without DDS: its inputs are the slots and channels that the
    //! node's tasks fill, its outputs the queue that the publisher thread empties.
    use super::*;
    use crate::msgs::{Point, Pose, PoseStamped, Quaternion};
    use crate::ros::node::Slot;
    use std::sync::mpsc::{channel, sync_channel};
    use std::sync::Mutex;

    /// On `box_rig` (one streamed, coupled probe): a pose left in the probe's slot
    /// comes back as its wrench with the pose's stamp, a reset from the services
    /// is applied and answered at the first tick, the mesh goes out every
    /// `mesh_every` ticks and the diagnostics every `rate` ticks, and when no pose
    /// follows for the scene's `pose_timeout` (0.5 s) the probe is retracted, once.
    #[test]
    fn the_phases_take_a_pose_and_a_reset_and_put_out_wrenches_meshes_and_diagnostics() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let sc = crate::scene::load(root.join("launch_configs/scenes/box_rig.yaml"))
            .expect("box_rig loads");
        let s = Session::new(sc);
        assert_eq!(s.names.len(), 1, "box_rig has one tool");
        let slot = Arc::new(Mutex::new(Slot::default()));
        let stamp = Time {
            sec: 42,
            nanosec: 7,
        };
        {
            let mut sl = slot.lock().expect("the slot");
            sl.latest = Some(PoseStamped {
                header: Header {
                    stamp,
                    frame_id: "world".into(),
                },
                pose: Pose {
                    position: Point {
                        x: 0.0,
                        y: 0.0,
                        z: 0.5,
                    },
                    orientation: Quaternion {
                        x: 0.0,
                        y: 0.0,
                        z: 0.0,
                        w: 1.0,
                    },
                },
            });
            sl.received_at = Some(Instant::now());
            sl.invalid = 2;
        }
        let (tx, rx) = sync_channel(100_000);
        let (ctx, commands) = channel();
        let (_ptx, params) = channel();
        let (ack, answer) = tokio::sync::oneshot::channel();
        ctx.send(Command::Reset(ack)).expect("the command queue");
        let io = LoopIo {
            slots: vec![Some(slot)],
            tx,
            commands,
            params,
            recorder: None,
            models: None,
            haptic_tools: vec![false],
            live: None,
        };
        let (mesh_every, rate) = (10, 100.0);
        let st = run_loop(
            s,
            io,
            Some(0.8),
            Arc::new(AtomicBool::new(false)),
            mesh_every,
            rate,
        );
        assert!(st.ticks >= 600, "ran for 0.8 s: {} ticks", st.ticks);
        assert_eq!(st.poses_received, 1);
        assert_eq!(
            st.poses_invalid, 2,
            "the input task's count of invalid poses"
        );
        assert_eq!(
            st.retractions, 1,
            "retracted once after 0.5 s without a pose"
        );
        assert_eq!(
            answer.blocking_recv().expect("the reset is answered"),
            "reset to rest at tick 0"
        );
        let (mut wrenches, mut meshes, mut diagnostics) = (0u64, 0u64, 0u64);
        for out in rx.try_iter() {
            match out {
                Out::Wrench(k, w, _) => {
                    assert_eq!(k, 0);
                    assert_eq!(w.header.stamp, stamp, "the wrench answers the pose");
                    wrenches += 1;
                }
                Out::Mesh(_) => meshes += 1,
                Out::Diagnostics(d) => {
                    assert_eq!(d.status[0].hardware_id, "box_rig");
                    diagnostics += 1;
                }
            }
        }
        assert_eq!(wrenches, st.ticks, "a wrench every tick");
        assert_eq!(meshes, st.ticks / mesh_every, "the mesh every 10 ticks");
        assert_eq!(
            diagnostics,
            st.ticks / 100,
            "the diagnostics every 100 ticks"
        );
        assert_eq!(st.outputs_dropped, 0);
    }
}
