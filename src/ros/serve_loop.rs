//! The fixed-rate loop of `palpate serve`, in phases.
//!
//! Each tick, on the loop's own OS thread ([`run_loop`]):
//! 1. **pace** ([`Pacer::wait`]): sleep to [`SPIN`] (200 us) before the deadline,
//!    then spin, since a sleep on a virtual machine overshoots by up to 0.2 ms even
//!    at real-time priority (p99 0.16 ms on the 2-core VM). With `--haptic-rate` the
//!    loop sleeps to the deadline and does not spin: the haptic thread answers the
//!    device, so the tick's start need not be exact to a few microseconds (the
//!    simulated time advances by `dt` a tick regardless), and a real-time thread
//!    spinning on one of few cores delays the DDS threads that carry the poses and
//!    wrenches (on the 2-core VM the 4 kHz haptic round trip's p99 0.53 to 0.66 ms
//!    with the spin, 0.34 to 0.45 ms without, `palpate bench latency`). With
//!    `--step-on-pose`, the tick's window opens at the last deadline and the
//!    tick starts as soon as a streamed pose arrives in it (the input tasks ring a
//!    [`Bell`]), or at the deadline if none does: one step a period still, but a pose
//!    that arrives mid-period waits microseconds for its step instead of the rest of
//!    the period (half of it on average). A rig streaming at the loop's rate may
//!    send each pose just after the tick of its period started (on the pose
//!    before): that pose would wait for the next window every time. So when a tick
//!    starts on the one pose of its period and that pose had waited for the window
//!    to open, the schedule moves earlier by that wait (from the pose's arrival to
//!    the window's opening: not the thread's own wake-up), at most a twentieth of a
//!    period a tick, until the windows open before the poses arrive; a rig faster
//!    than the loop (several poses a period) never moves it, so the loop's rate
//!    stays its own, and a rig at the loop's rate sets the phase;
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
//! **Stalls.** A virtual machine stops its guest for tens of milliseconds now and
//! then, and a busy machine preempts the loop's thread; either misses deadlines
//! that no change to Palpate would save. Each tick compares the wall time of its
//! work (inputs to publish) with the CPU time the thread spent on it
//! (`CLOCK_THREAD_CPUTIME_ID`), plus how late the thread woke for its deadline:
//! a tick whose thread was off its CPU for half a period or more is a stall
//! (counted, the longest kept), and a deadline missed within 10 ticks after a
//! stall (the catch-up of the schedule that the stall put behind) is counted as
//! the stall's, `deadline_misses_stalled`, apart from those of the loop's own work.
//! The machine's steal time over the run (`/proc/stat`, what the hypervisor took
//! from this VM's CPUs) is reported beside them.
//!
//! Nothing here talks DDS: the loop reads its inputs from mutex slots and channels
//! that the node's DDS tasks fill ([`super::node`]), and hands its outputs to a
//! bounded queue that the publisher thread empties.

use super::node::{
    set_realtime_priority, Command, LoopStats, MeshOut, Models, Out, Slots, LOOP_PRIORITY,
};
use super::stats::{Histogram, Spread};
use crate::haptic::local::LOCAL_K_MAX;
use crate::live::{Channel, Frame, LiveMsg, LiveView};
use crate::msgs::{DiagnosticArray, DiagnosticStatus, Header, KeyValue, Time};
use crate::record::{wall_ns, Payload, Recorder, Topic};
use crate::session::{Event, Session};
use nalgebra::Vector3;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::TrySendError;
use std::sync::{Arc, Condvar, Mutex};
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
    /// With `--step-on-pose`: rung by the input tasks at each valid pose.
    pub bell: Option<Arc<Bell>>,
    /// The DDS Security enclave's folder, or `off` (for the diagnostics).
    pub dds_security: String,
    /// The mesh states handed to the publisher and not yet published.
    pub mesh_backlog: MeshBacklog,
}

/// A bound on the mesh states waiting for the publisher, beside the channel's
/// bound on outputs (`node::OUT_QUEUE`). A mesh state carries the whole deformed
/// geometry (its message, the marker's triangles, the contacts): the largest output
/// by far, and superseded by the next. When DDS publishes slower than the mesh
/// rate (a reliable subscriber that does not keep up, the process stopped and
/// continued), the loop drops a state beyond this many waiting (counted in
/// `outputs_dropped`) instead of queuing up to the channel's bound of them, which
/// for a 20,000-vertex organ would be about a gigabyte.
#[derive(Debug, Clone)]
pub(super) struct MeshBacklog {
    waiting: Arc<AtomicUsize>,
    max: usize,
}

impl MeshBacklog {
    /// Mesh states that may wait: a few, so that a publisher a frame late
    /// loses none.
    pub const MAX: usize = 4;

    pub fn new(max: usize) -> MeshBacklog {
        MeshBacklog {
            waiting: Arc::new(AtomicUsize::new(0)),
            max,
        }
    }

    /// The loop, before handing a state over: false when `max` already wait.
    fn reserve(&self) -> bool {
        self.waiting
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                (n < self.max).then_some(n + 1)
            })
            .is_ok()
    }

    /// One state fewer waits: the publisher has published it, or the loop's
    /// hand-off failed.
    pub fn release(&self) {
        let _ = self
            .waiting
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| n.checked_sub(1));
    }
}

/// Rung by the input tasks at each valid pose they hand the loop, so that the loop
/// can start a tick on it (`--step-on-pose`), or the haptic thread answer it at
/// once (`--haptic-rate`).
#[derive(Debug, Default)]
pub(super) struct Bell {
    /// How many times it has rung, and when last.
    rings: Mutex<(u64, Option<Instant>)>,
    cv: Condvar,
}

impl Bell {
    /// A pose has arrived.
    pub fn ring(&self) {
        if let Ok(mut n) = self.rings.lock() {
            *n = (n.0 + 1, Some(Instant::now()));
        }
        self.cv.notify_one();
    }

    /// Waits until the bell has rung more than `seen` times in all, or until
    /// `until`; returns how many times it has rung, and when it last rang.
    pub fn wait_past(&self, seen: u64, until: Instant) -> (u64, Option<Instant>) {
        let Ok(mut n) = self.rings.lock() else {
            return (seen, None);
        };
        while n.0 <= seen {
            let now = Instant::now();
            if now >= until {
                break;
            }
            match self.cv.wait_timeout(n, until - now) {
                Ok((g, _)) => n = g,
                Err(_) => return (seen, None),
            }
        }
        *n
    }
}

/// How long before its deadline the loop stops sleeping and spins (without a
/// haptic thread; module docs, "pace").
pub(super) const SPIN: Duration = Duration::from_micros(200);

/// A deadline miss this many ticks or fewer after a stall is the stall's.
const STALL_REACH: u32 = 10;

/// With `--step-on-pose`, a tick started by the one pose of its period that had
/// waited longer than this for the window to open moves the schedule earlier.
const PHASE_MARGIN: Duration = Duration::from_micros(50);
/// By at most this fraction of a period per tick.
const PHASE_STEP: u32 = 20;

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
    // With a haptic thread (it reads the models the loop leaves) no spin.
    let spin = if io.models.is_some() {
        Duration::ZERO
    } else {
        SPIN
    };
    let mut pacer = Pacer::new(
        Duration::from_secs_f64(s.sc.sim.params.dt),
        io.bell.clone(),
        spin,
    );
    let steal0 = steal_ticks();
    let mut l = Loop::new(s, io, mesh_every);
    let per_second = (rate.round() as u64).max(1);
    loop {
        if stop.load(Ordering::Relaxed)
            || duration.is_some_and(|d| pacer.start.elapsed().as_secs_f64() >= d)
        {
            break;
        }
        let (tick_at, on_pose, woke_late) = pacer.wait();
        let cpu_at = thread_cpu();
        l.st.ticks_on_pose += on_pose as u64;
        l.take_poses(tick_at);
        l.take_requests();
        let done = l.step(tick_at);
        l.leave_models(done);
        l.publish();
        if l.st.ticks.is_multiple_of(per_second) {
            l.report(tick_at, per_second);
        }
        // Off the CPU during the tick: its wall time beyond the thread's CPU time.
        let off = Instant::now()
            .saturating_duration_since(tick_at)
            .saturating_sub(thread_cpu().saturating_sub(cpu_at))
            + woke_late;
        pacer.keep(done, off, &mut l.st);
    }
    let mut st = l.finish(&pacer);
    if let (Some(a), Some(b)) = (steal0, steal_ticks()) {
        st.steal_ms = b.saturating_sub(a) as f64 * 1e3 / clock_ticks_per_second();
    }
    st
}

/// CPU time the calling thread has used (zero where the clock is missing).
fn thread_cpu() -> Duration {
    #[cfg(target_os = "linux")]
    {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: ts is a valid timespec to write; the clock id is a constant.
        if unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) } == 0 {
            return Duration::new(
                ts.tv_sec.max(0) as u64,
                ts.tv_nsec.clamp(0, 999_999_999) as u32,
            );
        }
    }
    Duration::ZERO
}

/// The machine's steal time so far (clock ticks, all CPUs: the eighth number of
/// `/proc/stat`'s `cpu` line), where the kernel reports it.
fn steal_ticks() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/stat").ok()?;
    let line = text.lines().find(|l| l.starts_with("cpu "))?;
    line.split_whitespace().nth(8)?.parse().ok()
}

/// `/proc/stat`'s clock ticks per second.
fn clock_ticks_per_second() -> f64 {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: sysconf has no preconditions.
        let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
        if hz > 0 {
            return hz as f64;
        }
    }
    100.0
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
    /// Each period's distance from the nominal one (ns).
    jitter: Histogram,
    first_period: bool,
    /// With `--step-on-pose`: the bell, and how often it had rung at the last tick
    /// it started.
    bell: Option<Arc<Bell>>,
    seen: u64,
    /// Ticks since the thread was last off its CPU for half a period or more.
    since_stall: u32,
    /// How long before the deadline the sleep ends and the spin starts.
    spin: Duration,
}

impl Pacer {
    fn new(period: Duration, bell: Option<Arc<Bell>>, spin: Duration) -> Pacer {
        let start = Instant::now();
        Pacer {
            period,
            start,
            next: start + period,
            last_tick: start,
            periods: Spread::default(),
            jitter: Histogram::new(),
            first_period: true,
            bell,
            seen: 0,
            since_stall: u32::MAX,
            spin,
        }
    }

    /// Waits for the deadline (sleeps to `spin` before it, then spins) and
    /// returns the tick's start. With a bell: from the last deadline on, a pose
    /// that has arrived since the last tick started (or arrives before `spin` to
    /// the deadline) starts the tick at once; the second value says so. The third
    /// is how late the thread woke for a tick started at its deadline.
    fn wait(&mut self) -> (Instant, bool, Duration) {
        let mut on_pose = false;
        if let Some(bell) = &self.bell {
            let open = self.next.checked_sub(self.period).unwrap_or(self.next);
            let now = Instant::now();
            if open > now {
                std::thread::sleep(open - now);
            }
            let until = self.next.checked_sub(self.spin).unwrap_or(self.next);
            let (rung, at) = bell.wait_past(self.seen, until);
            if rung > self.seen {
                // One pose a period (a rig at the loop's rate or slower) that had
                // to wait for the window: the rig's phase is earlier than the
                // schedule's, which moves towards it (module docs, "pace"). The
                // wait is the pose's for the window to open, not this thread's
                // own lateness in waking (which a loaded machine adds to every
                // tick, and which would walk the schedule ahead of the rig).
                let waited = at.map(|a| open.saturating_duration_since(a));
                if let Some(w) = waited.filter(|&w| rung == self.seen + 1 && w > PHASE_MARGIN) {
                    self.next -= w.min(self.period / PHASE_STEP);
                }
                self.seen = rung;
                on_pose = true;
            }
        }
        if !on_pose {
            let now = Instant::now();
            if self.next > now + self.spin {
                std::thread::sleep(self.next - now - self.spin);
            }
            while Instant::now() < self.next {
                std::hint::spin_loop();
            }
        }
        let tick_at = Instant::now();
        let woke_late = if on_pose {
            Duration::ZERO
        } else {
            tick_at.saturating_duration_since(self.next)
        };
        if !std::mem::take(&mut self.first_period) {
            let t = tick_at - self.last_tick;
            self.periods.add(t.as_secs_f64());
            self.jitter
                .record(t.abs_diff(self.period).as_nanos().min(u64::MAX as u128) as u64);
        }
        self.last_tick = tick_at;
        (tick_at, on_pose, woke_late)
    }

    /// After a tick whose work ended at `done`, its thread `off` its CPU for that
    /// long: counts a stall and a deadline miss (the stall's when within 10 ticks
    /// of one, module docs), and keeps the schedule (a late tick is caught up by
    /// the next ones, so the rate holds; only when more than 10 periods behind,
    /// resynchronises rather than bursts).
    fn keep(&mut self, done: Instant, off: Duration, st: &mut LoopStats) {
        if off >= self.period / 2 {
            st.stalls += 1;
            st.stall_max_us = st.stall_max_us.max(off.as_secs_f64() * 1e6);
            self.since_stall = 0;
        } else {
            self.since_stall = self.since_stall.saturating_add(1);
        }
        if done > self.next + self.period {
            st.deadline_misses += 1;
            if self.since_stall <= STALL_REACH {
                st.deadline_misses_stalled += 1;
            }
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
                realtime: set_realtime_priority("loop", LOOP_PRIORITY),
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
                self.st.poses_undecodable += sl.undecodable;
                sl.undecodable = 0;
                self.st.poses_oversized += sl.oversized;
                sl.oversized = 0;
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
            self.st.service_requests += 1;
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
            self.st.service_requests += 1;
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
        if !io.mesh_backlog.reserve() {
            st.outputs_dropped += 1;
        } else if let Err(e) = io.tx.try_send(Out::Mesh(b)) {
            io.mesh_backlog.release();
            if let TrySendError::Full(_) = e {
                st.outputs_dropped += 1;
            }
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
            kv(
                "deadline_misses_stalled",
                st.deadline_misses_stalled.to_string(),
            ),
            kv("stalls", st.stalls.to_string()),
            kv("max_strain", format!("{strain:.5}")),
            kv("kinetic_energy_j", format!("{:.6e}", energy.kinetic)),
            kv("total_energy_j", format!("{:.6e}", energy.total())),
            kv("dropped_inputs", st.poses_invalid.to_string()),
            kv("undecodable_inputs", st.poses_undecodable.to_string()),
            kv("oversized_inputs", st.poses_oversized.to_string()),
            kv(
                "dds_oversized_samples",
                ros2_client::dds::rustdds::oversized_samples_dropped().to_string(),
            ),
            kv("dropped_outputs", st.outputs_dropped.to_string()),
            kv(
                "stderr_lines_dropped",
                crate::console::dropped_lines().to_string(),
            ),
            kv("retractions", st.retractions.to_string()),
            kv("service_requests", st.service_requests.to_string()),
            kv(
                "undecodable_requests",
                super::node::unreadable_requests().to_string(),
            ),
            kv("dds_security", self.io.dds_security.clone()),
            kv(
                "dds_lost_peers_kept",
                super::node::lost_peers_kept().to_string(),
            ),
        ];
        if let Some(b) = super::node::heap_in_use() {
            values.push(kv(
                "heap_in_use_mib",
                format!("{:.3}", b as f64 / 1048576.0),
            ));
        }
        if let Some((active, resident)) = super::node::jemalloc_pages() {
            values.push(kv(
                "heap_active_mib",
                format!("{:.3}", active as f64 / 1048576.0),
            ));
            values.push(kv(
                "heap_resident_mib",
                format!("{:.3}", resident as f64 / 1048576.0),
            ));
        }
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
        st.dds_oversized_samples = ros2_client::dds::rustdds::oversized_samples_dropped();
        st.stderr_lines_dropped = crate::console::dropped_lines() as u64;
        st.service_requests_undecodable = super::node::unreadable_requests();
        let us = |ns: u64| ns as f64 * 1e-3;
        st.step_us_median = us(self.step_times.quantile(0.5));
        st.step_us_p99 = us(self.step_times.quantile(0.99));
        st.step_us_max = us(self.step_times.max());
        st.stage_wait_us_median = us(self.wait_times.quantile(0.5));
        st.stage_wait_us_p99 = us(self.wait_times.quantile(0.99));
        if pacer.periods.len() > 1 {
            st.period_jitter_us = pacer.periods.std_dev() * 1e6;
            st.period_jitter_us_p99 = us(pacer.jitter.quantile(0.99));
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

    /// `box_rig`'s session (one tool) and the loop's inputs and outputs as the node
    /// wires them, without DDS: the tool's `slot`, the command and parameter
    /// senders, and the receiver of what the loop hands the publisher.
    #[allow(clippy::type_complexity)]
    fn box_rig_loop(
        slot: Arc<Mutex<Slot>>,
        mesh_backlog: MeshBacklog,
    ) -> (
        Session,
        LoopIo,
        std::sync::mpsc::Sender<Command>,
        std::sync::mpsc::Sender<super::super::params::SetRequest>,
        std::sync::mpsc::Receiver<Out>,
    ) {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let sc = crate::scene::load(root.join("launch_configs/scenes/box_rig.yaml"))
            .expect("box_rig loads");
        let s = Session::new(sc);
        assert_eq!(s.names.len(), 1, "box_rig has one tool");
        let (tx, rx) = sync_channel(100_000);
        let (ctx, commands) = channel();
        let (ptx, params) = channel();
        let io = LoopIo {
            slots: vec![Some(slot)],
            tx,
            commands,
            params,
            recorder: None,
            models: None,
            haptic_tools: vec![false],
            live: None,
            bell: None,
            dds_security: "off".into(),
            mesh_backlog,
        };
        (s, io, ctx, ptx, rx)
    }

    /// On `box_rig` (one streamed, coupled probe): a pose left in the probe's slot
    /// comes back as its wrench with the pose's stamp, a reset from the services
    /// is applied and answered at the first tick, the mesh goes out every
    /// `mesh_every` ticks and the diagnostics every `rate` ticks, and when no pose
    /// follows for the scene's `pose_timeout` (0.5 s) the probe is retracted, once.
    #[test]
    fn the_phases_take_a_pose_and_a_reset_and_put_out_wrenches_meshes_and_diagnostics() {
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
        let (s, io, ctx, _ptx, rx) = box_rig_loop(slot, MeshBacklog::new(usize::MAX));
        let (ack, answer) = tokio::sync::oneshot::channel();
        ctx.send(Command::Reset(ack)).expect("the command queue");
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

    /// A publisher that takes nothing (DDS stalled): the loop leaves
    /// `MeshBacklog`'s few mesh states waiting and drops the later ones, counted,
    /// while the small outputs go on filling the channel; a state published
    /// makes room for the next one.
    #[test]
    fn mesh_states_wait_for_a_stalled_publisher_up_to_their_bound() {
        let backlog = MeshBacklog::new(2);
        let slot = Arc::new(Mutex::new(Slot::default()));
        let (s, io, _ctx, _ptx, rx) = box_rig_loop(slot, backlog.clone());
        let (mesh_every, rate) = (10, 100.0);
        let st = run_loop(
            s,
            io,
            Some(0.5),
            Arc::new(AtomicBool::new(false)),
            mesh_every,
            rate,
        );
        let meshes = rx.try_iter().filter(|o| matches!(o, Out::Mesh(_))).count() as u64;
        assert!(st.ticks >= 300, "ran for 0.5 s: {} ticks", st.ticks);
        assert_eq!(meshes, 2, "two states waited, the bound");
        assert_eq!(
            st.outputs_dropped,
            st.ticks / mesh_every - 2,
            "every later state dropped, and counted; no wrench dropped"
        );
        assert!(!backlog.reserve(), "both places still taken");
        backlog.release();
        assert!(backlog.reserve(), "a state published makes room for one");
    }

    /// With a bell (`--step-on-pose`): a pose rung before the tick's window opens
    /// starts the tick when it opens (at the last deadline), long before its own
    /// deadline; with no ring the tick waits for its deadline; a ring during the
    /// window starts it then; and it is one tick a period whatever the rings.
    /// (Orders of events, not timings: the period is 200 ms, the margins 100 ms.)
    #[test]
    fn a_pose_starts_the_tick_in_its_window_and_never_more_than_one_a_period() {
        let period = Duration::from_millis(200);
        let bell = Arc::new(Bell::default());
        let mut p = Pacer::new(period, Some(bell.clone()), SPIN);
        // Tick 1: its window opens at start (the last deadline is the start).
        bell.ring();
        let (t1, on1, _) = p.wait();
        assert!(on1 && t1 < p.start + period / 2, "{:?}", t1 - p.start);
        p.keep(t1, Duration::ZERO, &mut LoopStats::default());
        // Tick 2: two rings at once (a burst) start one tick, at its window's
        // opening (tick 1's deadline), not before.
        bell.ring();
        bell.ring();
        let (t2, on2, _) = p.wait();
        assert!(on2 && t2 >= p.start + period && t2 < p.start + period * 3 / 2);
        p.keep(t2, Duration::ZERO, &mut LoopStats::default());
        // Tick 3: nothing rings: it waits for its deadline.
        let (t3, on3, _) = p.wait();
        assert!(!on3 && t3 >= p.start + period * 3);
        p.keep(t3, Duration::ZERO, &mut LoopStats::default());
        // Tick 4: a ring 50 ms into its window starts it then.
        let b = bell.clone();
        let ringer = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(50));
            b.ring();
        });
        let (t4, on4, _) = p.wait();
        ringer.join().unwrap();
        assert!(on4 && t4 >= p.start + period * 3 && t4 < p.start + period * 7 / 2);
        // Without a bell the pacer is the plain one.
        let mut q = Pacer::new(period / 4, None, SPIN);
        let (t, on, _) = q.wait();
        assert!(!on && t >= q.start + period / 4);
        // Without the spin (with a haptic thread) no tick starts before its deadline.
        let mut r = Pacer::new(period / 40, None, Duration::ZERO);
        for k in 1..=20u32 {
            let (t, on, _) = r.wait();
            assert!(!on && t >= r.start + period / 40 * k, "tick {k}");
            r.keep(t, Duration::ZERO, &mut LoopStats::default());
        }
    }

    /// A rig at the loop's rate whose poses arrive just after each tick started
    /// (the worst phase: each would wait most of a period for the next window):
    /// the schedule moves towards the rig until the ticks start on the poses'
    /// arrival, a twentieth of a period a tick. A faster rig (several poses a
    /// period) never moves it. (Orders of events on a 40 ms period, not timings.)
    #[test]
    fn the_schedule_locks_to_a_rig_at_its_rate_but_not_to_a_faster_one() {
        let period = Duration::from_millis(40);
        let bell = Arc::new(Bell::default());
        let mut p = Pacer::new(period, Some(bell.clone()), SPIN);
        let start = p.start;
        // A pose already waiting starts the first tick at once; then one pose a
        // period, 30 % into each period of the schedule as it started, each just
        // after its period's tick has started on the one before.
        bell.ring();
        let (b, stop) = (bell.clone(), Arc::new(AtomicBool::new(false)));
        let s2 = stop.clone();
        let rig = std::thread::spawn(move || {
            let mut k = 0u32;
            while !s2.load(Ordering::Relaxed) {
                // Sleep to 2 ms before the pose's time, then spin to it: a rig whose
                // wake-up varied by more than the margin would send some poses
                // earlier than those the schedule locked to (a loaded CI machine's
                // sleeps vary by a few hundred microseconds), and the check below is
                // of the schedule, not of the rig's timer.
                let at = start + period * k + period * 3 / 10;
                if let Some(d) =
                    at.checked_duration_since(Instant::now() + Duration::from_millis(2))
                {
                    std::thread::sleep(d);
                }
                while Instant::now() < at {
                    std::hint::spin_loop();
                }
                b.ring();
                k += 1;
            }
        });
        // Per tick: how long the last pose waited for it, whether the pose started
        // it, and whether that pose arrived with the tick's window already open
        // (or at most the margin the schedule leaves before it).
        let mut ticks = Vec::new();
        for _ in 0..40 {
            let open = p.next - period;
            let (t, on, _) = p.wait();
            let (_, at) = bell.wait_past(0, Instant::now());
            let at = at.unwrap_or(t);
            ticks.push((
                t.saturating_duration_since(at),
                on,
                at + PHASE_MARGIN >= open,
            ));
            p.keep(t, Duration::ZERO, &mut LoopStats::default());
        }
        stop.store(true, Ordering::Relaxed);
        rig.join().unwrap();
        // At first a pose waits 70 % of a period for the window; the last ticks
        // are each started by a pose that found its window open (an order of
        // events, whatever this machine's load adds to the thread's wake-up).
        assert!(ticks[3].0 > period / 2, "{ticks:?}");
        assert!(!ticks[3].2, "{ticks:?}");
        assert!(
            ticks[30..]
                .iter()
                .all(|&(_, on, in_window)| on && in_window),
            "{ticks:?}"
        );
        // Four poses a period: the schedule keeps its own phase.
        let mut q = Pacer::new(period, Some(bell.clone()), SPIN);
        let deadline0 = q.next;
        for k in 0..10u32 {
            for _ in 0..4 {
                bell.ring();
            }
            let (t, on, _) = q.wait();
            assert!(on);
            q.keep(t, Duration::ZERO, &mut LoopStats::default());
            assert_eq!(q.next, deadline0 + period * (k + 1));
            std::thread::sleep(period / 2);
        }
    }

    /// A tick off its CPU for half a period or more is a stall; the misses of the
    /// 10 ticks after it are the stall's, later ones the loop's own.
    #[test]
    fn misses_after_a_stall_are_the_stalls_and_later_ones_the_loops() {
        let period = Duration::from_millis(1);
        let mut p = Pacer::new(period, None, SPIN);
        let mut st = LoopStats::default();
        // A miss with no stall before it: the loop's own.
        let late = |p: &Pacer| p.next + period * 2;
        p.keep(late(&p), Duration::ZERO, &mut st);
        // A stall of 3 periods, and a miss in each of the 12 ticks from it.
        p.keep(late(&p), period * 3, &mut st);
        for _ in 0..11 {
            p.keep(late(&p), period / 4, &mut st);
        }
        assert_eq!((st.stalls, st.deadline_misses), (1, 13));
        // The stall's tick and the 10 after it.
        assert_eq!(st.deadline_misses_stalled, 11);
        assert_eq!(st.stall_max_us, 3000.0);
    }
}
