//! The node: `palpate serve`.
//!
//! Threads:
//! 1. **The loop** (its own OS thread): a fixed-rate timer (sleep to 200 us before
//!    the deadline, then spin, or with a haptic thread sleep to it; tokio's timers
//!    have about 1 ms granularity and must not drive it). Each tick drains every
//!    tool's pose subscription to its latest valid pose (non-blocking), steps the
//!    simulation, and hands each tool's wrench to the publisher thread through a
//!    bounded queue that never blocks the loop (a full queue drops the message and
//!    counts it). Its phases (pace, inputs,
//!    step, haptic model, publish and record, report, schedule) are in
//!    [`super::serve_loop`], which talks no DDS.
//! 2. **The publisher**: publishes what the loop hands it.
//! 3. **tokio** runs the ROS 2 node's spinner (discovery, graph events) and waits for
//!    Ctrl-C.
//!
//! Topics, relative to the namespace (default `/palpate`):
//! - in `tool/<name>/pose` (`geometry_msgs/msg/PoseStamped`): best-effort, keep
//!   last 100, volatile (matches reliable and best-effort publishers; the loop takes
//!   the latest at each tick, a recording keeps every one);
//! - out `tool/<name>/wrench` (`geometry_msgs/msg/WrenchStamped`) every tick:
//!   reliable, keep last 1, volatile; the header's stamp is that of the latest pose
//!   consumed at that tick, its frame the tool's name; for a coupled tool (the
//!   default for a streamed one) the virtual coupling's force on the device
//!   ([`crate::haptic::coupling`]), otherwise the tissue's force on the tool;
//! - out `mesh/state` (`palpate_msgs/msg/DeformedMesh`), `mesh/marker`
//!   (`visualization_msgs/msg/Marker`, a TRIANGLE_LIST of the surface for RViz) and
//!   `contacts` (`palpate_msgs/msg/ContactState`) at the mesh rate (default 60 Hz):
//!   reliable, keep last 1, volatile; with them, for viewers, `tools/markers`
//!   (`visualization_msgs/msg/MarkerArray`: tool shapes, contact points, force
//!   arrows) and `/tf` (`tf2_msgs/msg/TFMessage`, each active tool's frame in
//!   `world`, and a coupled tool's device as `<tool>_device`), as
//!   [`crate::session`] builds them; and when a tool is coupled, `coupling`
//!   (`palpate_msgs/msg/CouplingState`: per coupled tool the device's and the
//!   simulated tool's poses, their offset, the force before and after the limits,
//!   the gains and passivity margins), same QoS and rate;
//! - out `mesh/topology` (`palpate_msgs/msg/MeshTopology`) once: reliable, keep last 1,
//!   transient-local, so a late joiner gets it;
//! - out `diagnostics` (`diagnostic_msgs/msg/DiagnosticArray`) at 1 Hz: achieved
//!   rate, step time median and max, deadline misses, max strain, energy, dropped
//!   inputs and outputs, the median wait of a pose from its arrival to the tick
//!   that takes it, and per coupled tool its device-to-tool offset and angle,
//!   passivity margin and saturated ticks. Reliable, keep last 1, volatile.
//!
//! With `--haptic-rate` a fourth thread, **the haptic thread**, answers every pose
//! of a streamed tool as it arrives (and refreshes its models at least at that
//! rate) from the local model the loop leaves after each step ([`crate::haptic::local`]), stamped with the pose; the loop then records
//! its per-tick wrenches but does not publish them, and the haptic thread records
//! each answer with what it computed it from (`tool/<name>/haptic`), which `replay
//! --verify` computes again. As root (or with CAP_SYS_NICE) it runs at real-time
//! priority above the loop's, so a pose is answered while a step runs. The stages
//! of the path from pose to wrench (arrival to tick, step, hand-off, DDS publish; or arrival to the
//! haptic thread's publish) are in [`LoopStats`] (`--stats`).
//!
//! With `--foxglove [ADDR]` the loop also feeds the live view ([`crate::live`]): a
//! Foxglove WebSocket server with the same viewer channels, wrenches and diagnostics.
//! The loop builds only what a WebSocket client is subscribed to and offers it
//! through a bounded queue it never waits on (drops counted as `foxglove_dropped`);
//! the SDK's own drops from a slow client's queue are not counted by the SDK, and
//! are reported as the number of its "outbox full" reports (`foxglove_outbox_full`,
//! see [`crate::live`] for what that does and does not say).
//!
//! ROS 2 parameters ([`super::params`]): the six `rcl_interfaces` services of the
//! node, mapped as the other services are; a set reaches the loop through a channel
//! it drains each tick, is checked against the session and applied as a loop event
//! ([`crate::session::params`]). `/parameter_events` carries one startup event with
//! every parameter (`new_parameters`, written once a first subscriber has matched or
//! after [`super::params::STARTUP_WAIT`]) and then each accepted change.
//!
//! Services (std_srvs, request/reply mapped as `--service-mapping` says, default
//! `cyclone`, as rmw_cyclonedds does; `enhanced` for Fast DDS): `reset`
//! (`std_srvs/srv/Trigger`: back to the rest state, tools keep their poses) and
//! `pause` (`std_srvs/srv/SetBool`: true holds the simulation, false resumes; while
//! paused the loop keeps its rate and keeps publishing the held state). Each answers
//! once the loop has acted on it.
//!
//! Frame: every header's `frame_id` is the scene's frame (`world`), except the wrench's
//! (the tool's name, the frame whose origin the torque is taken about).
//!
//! A pose with NaN or infinite numbers, or a quaternion further than 1 % from unit,
//! is dropped and counted; it never reaches the physics. A sample the reader cannot
//! decode (malformed or truncated CDR) is dropped and counted as undecodable; one
//! whose `frame_id` is longer than [`MAX_FRAME_ID_BYTES`] as oversized, unrecorded;
//! DDS drops a sample over 1 MiB before allocating it (`dds_oversized_samples`,
//! `vendor/README.md`). A service or parameter request that cannot be read is
//! dropped unanswered and counted ([`count_unreadable_request`]). A streamed tool whose poses
//! stop for longer than its `pose_timeout` (default 0.5 s) is retracted (no contact,
//! zero force) until poses come back.
//!
//! Network exposure: DDS is restricted to the loopback interface unless
//! `ROS_AUTOMATIC_DISCOVERY_RANGE` is `SUBNET` (or `ROS_LOCALHOST_ONLY=0`, or the
//! `--lan` flag); `ROS_DOMAIN_ID` sets the domain.

use super::security::Enclave;
use super::serve_loop::{run_loop, Bell, LoopIo, MeshBacklog};
use super::stats::Histogram;
use crate::contact::pose::validate_pose;
use crate::haptic::local::{Answerer, LocalModel};
use crate::live::LiveView;
use crate::msgs::{
    ContactState, CouplingState, DeformedMesh, DiagnosticArray, Marker, MarkerArray, MeshTopology,
    PoseStamped, TfMessage, WrenchStamped,
};
use crate::record::{wall_ns, Payload, Recorder, RecordingInfo, RecordingStats, Topic};
use crate::scene;
use crate::session::Session;
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::{
    qos::{Durability, History, QosProfile, WhenFull},
    Context, MessageTypeName, Name, NodeName, NodeOptions, Publisher, Subscription,
};
use serde::Serialize;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::sync_channel;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Options of `palpate serve`.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// Scene file.
    pub scene: PathBuf,
    /// Loop rate (Hz).
    pub rate: f64,
    /// Namespace of the node and its topics.
    pub namespace: String,
    /// DDS domain.
    pub domain_id: u16,
    /// Restrict DDS to the loopback interface.
    pub localhost_only: bool,
    /// Secure the participant with DDS Security from this enclave
    /// ([`super::security`]; `--security-enclave` or the ROS 2 variables).
    pub enclave: Option<Enclave>,
    /// Stop after this many seconds (None: until Ctrl-C).
    pub duration: Option<f64>,
    /// Rate of mesh/state, mesh/marker and contacts (Hz).
    pub mesh_rate: f64,
    /// How service requests and replies are mapped onto DDS.
    pub service_mapping: ros2_client::ServiceMapping,
    /// Record the session to this MCAP file.
    pub record: Option<PathBuf>,
    /// Scene overrides (`key.path=value`).
    pub overrides: Vec<String>,
    /// Leave the viewer topics (surface marker, tool markers, `/tf`) out of the recording.
    pub no_viewer_topics: bool,
    /// Rate of the haptic thread (Hz, 1000 to 4000): when set, each streamed tool's
    /// poses are answered by that thread from the local model of the last step
    /// ([`crate::haptic::local`]) instead of once per tick by the loop.
    pub haptic_rate: Option<f64>,
    /// Start each tick's step when a streamed pose arrives within its period,
    /// rather than at the deadline ([`super::serve_loop`], "pace").
    pub step_on_pose: bool,
    /// Serve the viewer channels to Foxglove over WebSocket on this address
    /// ([`crate::live`]).
    pub foxglove: Option<std::net::SocketAddr>,
}

impl ServeOptions {
    /// Domain, network exposure and DDS Security from the standard ROS 2
    /// environment variables; `enclave` (`--security-enclave`) before the latter.
    pub fn from_env(
        scene: PathBuf,
        rate: f64,
        namespace: String,
        lan: bool,
        enclave: Option<&std::path::Path>,
    ) -> anyhow::Result<ServeOptions> {
        let (enclave, warning) =
            super::security::resolve_from_env(enclave).map_err(anyhow::Error::msg)?;
        if let Some(w) = warning {
            status!("palpate: {w}");
        }
        let domain_id = match std::env::var("ROS_DOMAIN_ID") {
            Ok(s) if !s.trim().is_empty() => s.trim().parse::<u16>().map_err(|_| {
                anyhow::anyhow!("ROS_DOMAIN_ID='{s}' is not a domain number (0 to 232)")
            })?,
            _ => 0,
        };
        if domain_id > 232 {
            anyhow::bail!("ROS_DOMAIN_ID={domain_id} is out of range (0 to 232)");
        }
        let range = std::env::var("ROS_AUTOMATIC_DISCOVERY_RANGE")
            .unwrap_or_default()
            .to_ascii_uppercase();
        let localhost_env = std::env::var("ROS_LOCALHOST_ONLY").ok();
        let open = lan || range == "SUBNET" || localhost_env.as_deref() == Some("0");
        Ok(ServeOptions {
            scene,
            rate,
            namespace,
            domain_id,
            localhost_only: !open,
            enclave,
            duration: None,
            mesh_rate: 60.0,
            service_mapping: ros2_client::ServiceMapping::Cyclone,
            record: None,
            overrides: Vec::new(),
            no_viewer_topics: false,
            haptic_rate: None,
            step_on_pose: false,
            foxglove: None,
        })
    }
}

/// What the loop measured.
#[derive(Debug, Clone, Default, Serialize)]
pub struct LoopStats {
    /// Ticks run.
    pub ticks: u64,
    /// Wall time of the run (s).
    pub seconds: f64,
    /// Ticks per second achieved.
    pub achieved_rate: f64,
    /// Ticks whose step ended after the next deadline.
    pub deadline_misses: u64,
    /// Of the deadline misses, those within 10 ticks after a stall
    /// ([`super::serve_loop`], "Stalls").
    pub deadline_misses_stalled: u64,
    /// Ticks whose thread was off its CPU (preempted, or the VM stopped) for half a
    /// period or more.
    pub stalls: u64,
    /// The longest such time off the CPU in one tick (us).
    pub stall_max_us: f64,
    /// The machine's steal time over the run, all CPUs (ms; `/proc/stat`).
    pub steal_ms: f64,
    /// With `--step-on-pose`: ticks started by a pose's arrival (the others
    /// started at their deadline).
    pub ticks_on_pose: u64,
    /// Median step time (us; from a fixed-size histogram, [`super::stats`], within
    /// 0.4 %).
    pub step_us_median: f64,
    /// 99th percentile step time (us, as the median).
    pub step_us_p99: f64,
    /// Largest step time (us).
    pub step_us_max: f64,
    /// Standard deviation of the tick period (us).
    pub period_jitter_us: f64,
    /// 99th percentile of a period's distance from the nominal period (us).
    pub period_jitter_us_p99: f64,
    /// Poses received and used.
    pub poses_received: u64,
    /// Poses dropped as invalid (NaN, infinite, non-unit quaternion).
    pub poses_invalid: u64,
    /// Pose samples the DDS reader could not decode (malformed or truncated CDR, a
    /// wrong encapsulation header), dropped.
    pub poses_undecodable: u64,
    /// Pose samples dropped as oversized: a `frame_id` longer than
    /// [`MAX_FRAME_ID_BYTES`] (neither recorded nor used).
    pub poses_oversized: u64,
    /// Samples the DDS layer dropped, before allocating them, for announcing more
    /// than 1 MiB in fragments (`vendor/README.md`; every reader of the process).
    pub dds_oversized_samples: u64,
    /// Service and parameter requests the loop acted on (each then answered;
    /// whether the client takes its reply is DDS's business and costs the loop
    /// nothing).
    pub service_requests: u64,
    /// Service and parameter requests that could not be read (malformed or
    /// truncated CDR, a request header the service mapping does not hold):
    /// dropped unanswered ([`count_unreadable_request`]).
    pub service_requests_undecodable: u64,
    /// Times a tool was retracted for lack of poses.
    pub retractions: u64,
    /// Output messages dropped because the publisher fell behind.
    pub outputs_dropped: u64,
    /// Log and status lines dropped because stderr stopped draining (a pipe nobody
    /// reads; [`crate::console`]): the server went on without waiting for it.
    pub stderr_lines_dropped: u64,
    /// With `--foxglove`: messages dropped because the live view's queue was full.
    pub foxglove_dropped: u64,
    /// With `--foxglove`: messages handed to the Foxglove SDK (logged on a channel
    /// with subscribers).
    pub foxglove_logged: u64,
    /// With `--foxglove`: the SDK's reports of a client's full queue (it then
    /// drops that client's oldest messages; at most one report per 30 s, so not a
    /// count of messages: [`crate::live`]); `None` when not watched.
    pub foxglove_outbox_full: Option<u64>,
    /// Whether the loop thread got real-time (SCHED_FIFO) priority.
    pub realtime: bool,
    /// The recording, with `--record`.
    pub recording: Option<RecordingStats>,
    /// With `--haptic-rate`: the haptic thread's ticks, per second achieved.
    pub haptic_rate_achieved: f64,
    /// With `--haptic-rate`: poses the haptic thread answered with a wrench.
    pub haptic_answers: u64,
    /// The DDS Security enclave's folder, or `off`.
    pub dds_security: String,
    /// Stage latency, pose arrival (the input task has it) to the tick that takes
    /// it: median (us).
    pub stage_wait_us_median: f64,
    /// The same, 99th percentile (us).
    pub stage_wait_us_p99: f64,
    /// Stage latency, the loop's hand-off of a wrench to the publisher thread's
    /// picking it up: median (us).
    pub stage_handoff_us_median: f64,
    /// The same, 99th percentile (us).
    pub stage_handoff_us_p99: f64,
    /// Stage latency, the DDS publish call of a wrench: median (us).
    pub stage_publish_us_median: f64,
    /// The same, 99th percentile (us).
    pub stage_publish_us_p99: f64,
    /// With `--haptic-rate`: pose arrival to its wrench's publish call: median (us).
    pub stage_haptic_us_median: f64,
    /// The same, 99th percentile (us).
    pub stage_haptic_us_p99: f64,
}

/// Real-time priority of the loop thread (SCHED_FIFO).
pub const LOOP_PRIORITY: i32 = 50;
/// Real-time priority of the haptic thread: above the loop's, so that a pose is
/// answered while a step runs (an answer takes tens of microseconds).
pub const HAPTIC_PRIORITY: i32 = 60;

/// Asks for SCHED_FIFO priority `priority` for the calling thread (the loop's
/// [`LOOP_PRIORITY`], the haptic thread's [`HAPTIC_PRIORITY`]), so that the other
/// threads of the machine cannot preempt it; needs root or CAP_SYS_NICE (in a
/// container: `--cap-add SYS_NICE`). Returns whether it was granted; without it the
/// thread runs at normal priority and may be late on a busy machine.
pub(super) fn set_realtime_priority(thread: &str, priority: i32) -> bool {
    #[cfg(target_os = "linux")]
    {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: pthread_self() is the calling thread; param is a valid sched_param.
        let rc =
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
        if rc == 0 {
            return true;
        }
        tracing::warn!("no real-time priority for the {thread} thread (error {rc}): run as root or with CAP_SYS_NICE for steadier timing");
    }
    false
}

/// The latest valid pose of a streamed tool, filled by its input task and taken by
/// the loop with `try_lock` (the loop never waits on DDS).
#[derive(Default)]
pub(super) struct Slot {
    pub latest: Option<PoseStamped>,
    /// When the input task stored `latest` (the DDS receive stage ends).
    pub received_at: Option<Instant>,
    pub invalid: u64,
    /// Samples the reader could not decode (malformed or truncated CDR, a wrong
    /// encapsulation header) since the loop last looked.
    pub undecodable: u64,
    /// Samples dropped as oversized since the loop last looked.
    pub oversized: u64,
}

/// Service and parameter requests this process's servers could not read.
static REQUESTS_UNDECODABLE: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Counts a request that a service task could not read (the sample is consumed, no
/// reply goes out: there is no request id to answer) and logs the first one of the
/// process with the service's name and the reader's error; the task goes on to the
/// next request.
pub(super) fn count_unreadable_request(service: &str, e: &dyn std::fmt::Debug) {
    use std::sync::atomic::Ordering::Relaxed;
    if REQUESTS_UNDECODABLE.fetch_add(1, Relaxed) == 0 {
        tracing::warn!(service, "a service request could not be read, dropped unanswered (counted as undecodable_requests): {e:?}");
    }
}

/// The next request `server` can read: each one it cannot read is counted
/// ([`count_unreadable_request`], under the name `service`) and skipped.
pub(super) async fn next_request<Req, Resp>(
    server: &ros2_client::Server<Req, Resp>,
    service: &str,
) -> (ros2_client::RmwRequestId, Req)
where
    Req: ros2_client::Message + 'static,
    Resp: ros2_client::Message + 'static,
{
    loop {
        match server.async_receive_request().await {
            Ok(r) => return r,
            Err(e) => count_unreadable_request(service, &e),
        }
    }
}

/// Service and parameter requests this process could not read, so far.
pub(super) fn unreadable_requests() -> u64 {
    REQUESTS_UNDECODABLE.load(std::sync::atomic::Ordering::Relaxed)
}

/// The heap in use as the allocators counted it at the last [`trim_heap`] (bytes;
/// 0 where they cannot tell).
static HEAP_IN_USE: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
/// Remote DDS participants lost by timeout whose endpoints discovery keeps, at the
/// last sample (every 10 s while serving).
static LOST_PEERS_KEPT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// The DDS participants lost by timeout whose readers and writers discovery still
/// keeps (for a minute, vendor/README.md fix 13), at the last sample.
pub(super) fn lost_peers_kept() -> u64 {
    LOST_PEERS_KEPT.load(Ordering::Relaxed)
}

/// jemalloc's active and resident bytes at the last [`trim_heap`] (0: not jemalloc).
static HEAP_ACTIVE: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
static HEAP_RESIDENT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Hands the allocators' free pages back to the system and notes the bytes in use;
/// nothing elsewhere. Two allocators serve the process: jemalloc, the `palpate`
/// binary's global allocator (Rust's allocations), and the C library's malloc
/// (zstd's and OpenSSL's). jemalloc purges the unused dirty pages of all its arenas
/// (`arena.<all>.purge`; between trims its own decay does the same within 10 s) and
/// counts `stats.allocated`; glibc's `malloc_trim` (since 2.8 it also releases free
/// pages inside each arena) and `mallinfo2` do the same for the C side. In a
/// process whose global allocator is not jemalloc (the library's tests) jemalloc
/// counts nothing and the report is glibc's. The bytes in use are what the process
/// holds, the figure a leak would move ([`heap_in_use`]); the resident size is what
/// fragmentation moves.
pub fn trim_heap() {
    let mut in_use = 0u64;
    // SAFETY: `mallctl` with no old and no new value runs the void control
    // `arena.<MALLCTL_ARENAS_ALL>.purge`; the name is NUL-terminated.
    unsafe {
        tikv_jemalloc_sys::mallctl(
            c"arena.4096.purge".as_ptr(),
            std::ptr::null_mut(),
            std::ptr::null_mut(),
            std::ptr::null_mut(),
            0,
        );
    }
    if tikv_jemalloc_ctl::epoch::advance().is_ok() {
        use tikv_jemalloc_ctl::stats;
        in_use += stats::allocated::read().unwrap_or(0) as u64;
        HEAP_ACTIVE.store(stats::active::read().unwrap_or(0) as u64, Ordering::Relaxed);
        HEAP_RESIDENT.store(
            stats::resident::read().unwrap_or(0) as u64,
            Ordering::Relaxed,
        );
    }
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: both only walk the allocator's own lists.
    unsafe {
        libc::malloc_trim(0);
        let m = libc::mallinfo2();
        in_use += (m.uordblks + m.hblkhd) as u64;
    }
    HEAP_IN_USE.store(in_use, Ordering::Relaxed);
}

/// The heap in use at the last [`trim_heap`] (every 10 s while serving; bytes,
/// allocations and large mapped blocks), when the allocator can tell.
pub fn heap_in_use() -> Option<u64> {
    match HEAP_IN_USE.load(Ordering::Relaxed) {
        0 => None,
        n => Some(n),
    }
}

/// jemalloc's own view at the last [`trim_heap`] (bytes), where it is the global
/// allocator: `active`, the pages of its slabs and large allocations in use (their
/// excess over its share of [`heap_in_use`] is memory lost to fragmentation inside
/// slabs), and `resident`, every page it has resident (with its metadata and dirty
/// pages not yet purged).
pub fn jemalloc_pages() -> Option<(u64, u64)> {
    match (
        HEAP_ACTIVE.load(Ordering::Relaxed),
        HEAP_RESIDENT.load(Ordering::Relaxed),
    ) {
        (0, _) | (_, 0) => None,
        (a, r) => Some((a, r)),
    }
}

/// The longest `frame_id` a pose may carry (bytes). A frame name is a few words;
/// a pose with a longer one is dropped and counted before it is recorded, so that
/// a peer cannot make the recording (which keeps every input) grow by megabytes a
/// sample. DDS itself drops samples above 1 MiB (`vendor/README.md`).
pub const MAX_FRAME_ID_BYTES: usize = 1024;

/// What the loop leaves the haptic thread after each step: per tool, its local
/// model, when it was made and the tick of its step.
pub(super) type Models = Arc<std::sync::Mutex<Vec<(LocalModel, Instant, u64)>>>;

/// The haptic thread: answers every pose as it arrives (each tool's own queue,
/// filled by its input task, which rings `bell`) with the force of that tool's
/// local model at the pose, stamped with the pose's stamp, and publishes it at
/// once; at least at `rate` Hz it looks for a newer model. It sleeps on the bell
/// between poses rather than spinning a core, and a pose waits for no tick. The
/// model is the last one the loop left; its age is the `tau` of
/// [`LocalModel::force`]. With a recording, each answer is recorded with what it
/// was computed from ([`crate::msgs::HapticAnswer`], never dropped), which `replay
/// --verify` computes again. Returns (ticks per second, poses answered, the
/// histogram of arrival to publish).
#[allow(clippy::too_many_arguments)]
fn haptic_thread(
    rate: f64,
    names: Vec<String>,
    poses: Vec<Option<std::sync::mpsc::Receiver<(PoseStamped, Instant)>>>,
    pubs: Vec<Option<Publisher<WrenchStamped>>>,
    models: Models,
    recorder: Option<Recorder>,
    bell: Arc<Bell>,
    stop: Arc<AtomicBool>,
) -> (f64, u64, Histogram) {
    set_realtime_priority("haptic", HAPTIC_PRIORITY);
    let period = Duration::from_secs_f64(1.0 / rate);
    let mut answer_times = Histogram::new();
    let n = names.len();
    let mut local = vec![(LocalModel::default(), Instant::now(), 0); n];
    let mut answerers = vec![Answerer::default(); n];
    let start = Instant::now();
    let mut next = start + period;
    let (mut ticks, mut answers, mut seen) = (0u64, 0u64, 0u64);
    while !stop.load(Ordering::Relaxed) {
        // A pose, or the tick: whichever comes first.
        seen = bell.wait_past(seen, next).0;
        let now = Instant::now();
        if now >= next {
            ticks += 1;
            next += period;
            if now > next + 10 * period {
                next = now + period;
            }
        }
        if let Ok(m) = models.try_lock() {
            local.copy_from_slice(&m);
        }
        for k in 0..n {
            let (Some(rx), Some(publisher)) = (&poses[k], &pubs[k]) else {
                continue;
            };
            while let Ok((msg, arrived)) = rx.try_recv() {
                let (model, made, tick) = &local[k];
                let tau = made.elapsed().as_secs_f64();
                let a = answerers[k].answer(model, *tick, tau, &msg, &names[k]);
                let w = a.wrench_stamped();
                if let Some(r) = &recorder {
                    let t = wall_ns();
                    r.input(Topic::Haptic(k), t, t, Payload::Haptic(a));
                }
                answer_times.record(arrived.elapsed().as_nanos() as u64);
                let _ = publisher.publish(w);
                answers += 1;
            }
        }
    }
    (
        ticks as f64 / start.elapsed().as_secs_f64().max(1e-9),
        answers,
        answer_times,
    )
}

pub(super) type Slots = Vec<Option<Arc<std::sync::Mutex<Slot>>>>;

/// A command from a service to the loop, with where to send the answer.
pub(super) enum Command {
    Reset(tokio::sync::oneshot::Sender<String>),
    Pause(bool, tokio::sync::oneshot::Sender<String>),
}

/// Hands a service's command to the loop and waits (at most 2 s) for its answer.
async fn ask_loop(
    tx: &std::sync::mpsc::Sender<Command>,
    command: impl FnOnce(tokio::sync::oneshot::Sender<String>) -> Command,
) -> crate::msgs::TriggerResponse {
    let (ack, done) = tokio::sync::oneshot::channel();
    let message = if tx.send(command(ack)).is_ok() {
        tokio::time::timeout(Duration::from_secs(2), done)
            .await
            .ok()
            .and_then(Result::ok)
    } else {
        None
    };
    crate::msgs::TriggerResponse {
        success: message.is_some(),
        message: message.unwrap_or_else(|| "the loop did not answer".into()),
    }
}

/// The outputs (wrenches, mesh states, diagnostics) that may wait for the
/// publisher thread; beyond it the loop drops them (wrenches and mesh states
/// counted in `outputs_dropped`, a second's diagnostics not counted). Mesh states
/// have their own, smaller bound (`MeshBacklog`).
pub(super) const OUT_QUEUE: usize = 1024;

pub(super) enum Out {
    /// A tool's wrench and when the loop handed it over.
    Wrench(usize, WrenchStamped, Instant),
    Mesh(Box<MeshOut>),
    Diagnostics(DiagnosticArray),
}

/// What the loop hands the publisher at the mesh rate.
pub(super) struct MeshOut {
    pub state: DeformedMesh,
    pub marker: Marker,
    pub contacts: ContactState,
    pub tools: MarkerArray,
    pub tf: TfMessage,
    /// When a tool is coupled.
    pub coupling: Option<CouplingState>,
}

struct Outputs {
    wrench: Vec<Option<Publisher<WrenchStamped>>>,
    state: Publisher<DeformedMesh>,
    marker: Publisher<Marker>,
    contacts: Publisher<ContactState>,
    diagnostics: Publisher<DiagnosticArray>,
    tool_markers: Publisher<MarkerArray>,
    tf: Publisher<TfMessage>,
    /// When a tool is coupled.
    coupling: Option<Publisher<CouplingState>>,
}

/// A ROS 2 node `name` in namespace `ns` on its own DDS participant, restricted to the
/// loopback interface when `localhost_only`, secured by DDS Security when an
/// `enclave` is given ([`super::security`]). Keep the context until the node and
/// everything made from it are gone: it owns the participant.
pub fn open_node(
    domain_id: u16,
    localhost_only: bool,
    enclave: Option<&Enclave>,
    ns: &str,
    name: &str,
) -> anyhow::Result<(Context, ros2_client::Node)> {
    let mut dp = DomainParticipantBuilder::new(domain_id);
    if localhost_only {
        dp = dp.with_only_networks([std::net::IpAddr::from([127, 0, 0, 1])]);
    }
    if let Some(e) = enclave {
        dp = dp.builtin_security(e.config_files());
    }
    let participant = dp.build().map_err(|e| match enclave {
        Some(en) => anyhow::anyhow!(
            "DDS participant with DDS Security from the enclave {}: {e:?}",
            en.dir.display()
        ),
        None => anyhow::anyhow!("DDS participant: {e:?}"),
    })?;
    let context = Context::from_domain_participant(participant)
        .map_err(|e| anyhow::anyhow!("ROS 2 context: {e:?}"))?;
    let node = context
        .new_node(
            NodeName::new(ns, name).map_err(|e| anyhow::anyhow!("node name in '{ns}': {e:?}"))?,
            // ros2-client's own parameter services are mapped as Fast DDS maps them
            // whatever the node's mapping; `serve` has its own (super::params).
            NodeOptions::new().start_parameter_services(false),
        )
        .map_err(|e| anyhow::anyhow!("node: {e:?}"))?;
    Ok((context, node))
}

/// A one-worker tokio runtime that spins `node` (discovery, graph events); the
/// node's tasks run on it too.
pub fn spin(node: &mut ros2_client::Node) -> anyhow::Result<tokio::runtime::Runtime> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let spinner = node
        .spinner()
        .map_err(|e| anyhow::anyhow!("spinner: {e:?}"))?;
    rt.spawn(spinner.spin());
    Ok(rt)
}

/// Runs the node until Ctrl-C or `duration`; returns the loop's statistics.
pub fn serve(opt: &ServeOptions) -> anyhow::Result<LoopStats> {
    if !(opt.rate.is_finite() && opt.rate > 0.0 && opt.rate <= 20_000.0) {
        anyhow::bail!("--rate {}: must be between 0 and 20000 Hz", opt.rate);
    }
    if let Some(h) = opt.haptic_rate {
        if !(h.is_finite() && (1000.0..=4000.0).contains(&h)) {
            anyhow::bail!("--haptic-rate {h}: must be between 1000 and 4000 Hz");
        }
    }
    let haptic = opt.haptic_rate.is_some();
    let mut sc = scene::load_with(&opt.scene, &opt.overrides)?;
    // One step per tick: the scene's dt becomes the period (substeps stay).
    sc.sim.params.dt = 1.0 / opt.rate;
    let ns = if opt.namespace.starts_with('/') {
        opt.namespace.clone()
    } else {
        format!("/{}", opt.namespace)
    };
    let (context, mut node) = open_node(
        opt.domain_id,
        opt.localhost_only,
        opt.enclave.as_ref(),
        &ns,
        "palpate",
    )?;
    // Best effort matches every publisher; the reader keeps up to 100 samples so that
    // the input task sees (and a recording keeps) every pose, while the loop takes
    // only the latest.
    let pose_qos = QosProfile::subscription_default()
        .reliability_best_effort()
        .history(History::KeepLast { depth: 100 })
        .durability(Durability::Volatile);
    let wrench_qos = QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Fail)
        .history(History::KeepLast { depth: 1 })
        .durability(Durability::Volatile);
    let mut subs: Vec<Option<Subscription<PoseStamped>>> = Vec::new();
    // Wrench publishers: the publisher thread's, or with --haptic-rate the haptic
    // thread's for each streamed tool.
    let mut pubs: Vec<Option<Publisher<WrenchStamped>>> = Vec::new();
    let mut haptic_pubs: Vec<Option<Publisher<WrenchStamped>>> = Vec::new();
    for (k, tool) in sc.sim.contact.tools.iter().enumerate() {
        let tns = format!("{}/tool/{}", ns.trim_end_matches('/'), tool.name);
        let name = |base: &str| {
            Name::new(&tns, base).map_err(|e| anyhow::anyhow!("topic {tns}/{base}: {e:?}"))
        };
        let sub = if sc.trajectories[k].is_none() {
            let topic = node
                .create_topic(
                    &name("pose")?,
                    MessageTypeName::new("geometry_msgs", "PoseStamped"),
                    &pose_qos,
                )
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            Some(
                node.create_subscription::<PoseStamped>(&topic, Some(pose_qos.clone()))
                    .map_err(|e| anyhow::anyhow!("{e:?}"))?,
            )
        } else {
            None
        };
        subs.push(sub);
        let topic = node
            .create_topic(
                &name("wrench")?,
                MessageTypeName::new("geometry_msgs", "WrenchStamped"),
                &wrench_qos,
            )
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        // At the haptic rate, a wrench per pose: a history deep enough that none is
        // replaced before DDS has sent it.
        let qos = if haptic && sc.trajectories[k].is_none() {
            wrench_qos.clone().history(History::KeepLast { depth: 64 })
        } else {
            wrench_qos.clone()
        };
        let publisher = node
            .create_publisher::<WrenchStamped>(&topic, Some(qos))
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        if haptic && sc.trajectories[k].is_none() {
            pubs.push(None);
            haptic_pubs.push(Some(publisher));
        } else {
            pubs.push(Some(publisher));
            haptic_pubs.push(None);
        }
    }
    let topic = |ns_: &str,
                 base: &str,
                 pkg: &str,
                 ty: &str,
                 qos: &QosProfile|
     -> anyhow::Result<ros2_client::dds::rustdds::Topic> {
        let name =
            Name::new(ns_, base).map_err(|e| anyhow::anyhow!("topic {ns_}/{base}: {e:?}"))?;
        node.create_topic(&name, MessageTypeName::new(pkg, ty), qos)
            .map_err(|e| anyhow::anyhow!("{e:?}"))
    };
    let latched = QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Fail)
        .history(History::KeepLast { depth: 1 })
        .durability(Durability::TransientLocal);
    let sc_name = sc.name.clone();
    let session = Session::new(sc);
    let mesh_ns = format!("{}/mesh", ns.trim_end_matches('/'));
    let base_ns = ns.trim_end_matches('/').to_string();
    let t_state = topic(
        &mesh_ns,
        "state",
        "palpate_msgs",
        "DeformedMesh",
        &wrench_qos,
    )?;
    let t_marker = topic(
        &mesh_ns,
        "marker",
        "visualization_msgs",
        "Marker",
        &wrench_qos,
    )?;
    let t_topology = topic(
        &mesh_ns,
        "topology",
        "palpate_msgs",
        "MeshTopology",
        &latched,
    )?;
    let t_contacts = topic(
        &base_ns,
        "contacts",
        "palpate_msgs",
        "ContactState",
        &wrench_qos,
    )?;
    let t_tool_markers = topic(
        &format!("{base_ns}/tools"),
        "markers",
        "visualization_msgs",
        "MarkerArray",
        &wrench_qos,
    )?;
    let t_tf = topic("/", "tf", "tf2_msgs", "TFMessage", &wrench_qos)?;
    let t_coupling = match session.any_coupled() {
        true => Some(topic(
            &base_ns,
            "coupling",
            "palpate_msgs",
            "CouplingState",
            &wrench_qos,
        )?),
        false => None,
    };
    let t_diag = topic(
        &base_ns,
        "diagnostics",
        "diagnostic_msgs",
        "DiagnosticArray",
        &wrench_qos,
    )?;
    let outputs = Outputs {
        wrench: pubs,
        state: node
            .create_publisher(&t_state, Some(wrench_qos.clone()))
            .map_err(|e| anyhow::anyhow!("{e:?}"))?,
        marker: node
            .create_publisher(&t_marker, Some(wrench_qos.clone()))
            .map_err(|e| anyhow::anyhow!("{e:?}"))?,
        contacts: node
            .create_publisher(&t_contacts, Some(wrench_qos.clone()))
            .map_err(|e| anyhow::anyhow!("{e:?}"))?,
        diagnostics: node
            .create_publisher(&t_diag, Some(wrench_qos.clone()))
            .map_err(|e| anyhow::anyhow!("{e:?}"))?,
        tool_markers: node
            .create_publisher(&t_tool_markers, Some(wrench_qos.clone()))
            .map_err(|e| anyhow::anyhow!("{e:?}"))?,
        tf: node
            .create_publisher(&t_tf, Some(wrench_qos.clone()))
            .map_err(|e| anyhow::anyhow!("{e:?}"))?,
        coupling: match &t_coupling {
            Some(t) => Some(
                node.create_publisher(t, Some(wrench_qos.clone()))
                    .map_err(|e| anyhow::anyhow!("{e:?}"))?,
            ),
            None => None,
        },
    };
    let topology_pub: Publisher<MeshTopology> = node
        .create_publisher(&t_topology, Some(latched))
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let topology = session.topology();
    let live = match opt.foxglove {
        Some(addr) => {
            let lv = LiveView::start(addr, &ns, &session.names, topology.clone())?;
            status!(
                "palpate: Foxglove WebSocket on ws://{}{}",
                lv.addr(),
                if lv.addr().ip().is_loopback() {
                    ""
                } else {
                    " (open to the network)"
                }
            );
            Some(lv)
        }
        None => None,
    };
    topology_pub
        .publish(topology)
        .map_err(|e| anyhow::anyhow!("publishing mesh/topology: {e:?}"))?;
    let mesh_every = ((opt.rate / opt.mesh_rate.max(1e-3)).round() as u64).max(1);
    let recorder = match &opt.record {
        Some(path) => {
            let info = RecordingInfo {
                command: "serve".into(),
                namespace: ns.clone(),
                mesh_every,
                scene_path: opt.scene.clone(),
                wall_clock: true,
                extra: Default::default(),
                viewer: !opt.no_viewer_topics,
                haptic: opt.haptic_rate.is_some(),
            };
            let r = Recorder::start(path, &session, &info)
                .map_err(|e| anyhow::anyhow!("--record: {e}"))?;
            status!("palpate: recording to {}", path.display());
            Some(r)
        }
        None => None,
    };
    let svc_qos = QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Fail)
        .history(History::KeepLast { depth: 10 })
        .durability(Durability::Volatile);
    let svc_name = |base: &str| {
        Name::new(&base_ns, base).map_err(|e| anyhow::anyhow!("service {base_ns}/{base}: {e:?}"))
    };
    let reset_server = node
        .create_server::<crate::msgs::TriggerRequest, crate::msgs::TriggerResponse>(
            opt.service_mapping,
            &svc_name("reset")?,
            &ros2_client::ServiceTypeName::new("std_srvs", "Trigger"),
            svc_qos.clone(),
            svc_qos.clone(),
        )
        .map_err(|e| anyhow::anyhow!("reset service: {e:?}"))?;
    let pause_server = node
        .create_server::<crate::msgs::SetBoolRequest, crate::msgs::SetBoolResponse>(
            opt.service_mapping,
            &svc_name("pause")?,
            &ros2_client::ServiceTypeName::new("std_srvs", "SetBool"),
            svc_qos.clone(),
            svc_qos,
        )
        .map_err(|e| anyhow::anyhow!("pause service: {e:?}"))?;
    let (cmd_tx, cmd_rx) = std::sync::mpsc::channel::<Command>();
    let rt = spin(&mut node)?;
    // ROS 2 parameters: the session's, and the node's read-only rates.
    let (param_tx, param_rx) = std::sync::mpsc::channel::<super::params::SetRequest>();
    let params_startup = {
        let mut table = crate::session::params::list(&session);
        table.extend(super::params::node_params(opt.rate, opt.mesh_rate));
        table.sort_by(|a, b| a.name.cmp(&b.name));
        super::params::serve(
            &mut node,
            &rt,
            opt.service_mapping,
            &format!("{base_ns}/palpate"),
            Arc::new(std::sync::Mutex::new(table)),
            param_tx,
        )?
    };
    // Services: each request goes to the loop, which answers once it has acted.
    {
        let tx = cmd_tx.clone();
        rt.spawn(async move {
            loop {
                let (id, _req) = next_request(&reset_server, "reset").await;
                let resp = ask_loop(&tx, Command::Reset).await;
                let _ = reset_server.async_send_response(id, resp).await;
            }
        });
        let tx = cmd_tx;
        rt.spawn(async move {
            loop {
                let (id, req) = next_request(&pause_server, "pause").await;
                let resp = ask_loop(&tx, |ack| Command::Pause(req.data, ack)).await;
                let _ = pause_server.async_send_response(id, resp).await;
            }
        });
    }
    // One input task per streamed tool: validates each pose and keeps the latest.
    // Each pose received is recorded as it came (valid or not), before the check.
    let mut slots: Slots = Vec::new();
    let mut haptic_rx = Vec::new();
    let bell = opt.step_on_pose.then(|| Arc::new(Bell::default()));
    let haptic_bell = haptic.then(|| Arc::new(Bell::default()));
    for (k, sub) in subs.into_iter().enumerate() {
        let Some(sub) = sub else {
            slots.push(None);
            haptic_rx.push(None);
            continue;
        };
        // With --haptic-rate, every valid pose also goes to the haptic thread.
        let htx = if haptic {
            let (htx, hrx) = sync_channel::<(PoseStamped, Instant)>(256);
            haptic_rx.push(Some(hrx));
            Some(htx)
        } else {
            haptic_rx.push(None);
            None
        };
        let slot = Arc::new(std::sync::Mutex::new(Slot::default()));
        slots.push(Some(slot.clone()));
        let recorder = recorder.clone();
        let bell = bell.clone();
        let hbell = haptic_bell.clone();
        let tool_name = session.names[k].clone();
        rt.spawn(async move {
            use futures::StreamExt;
            let (mut warned, mut warned_big) = (false, false);
            let tool_name = tool_name;
            let mut stream = std::pin::pin!(sub.async_stream());
            while let Some(r) = stream.next().await {
                let msg = match r {
                    Ok((msg, _info)) => msg,
                    Err(e) => {
                        // Counted for the loop; logged at most once a tool.
                        if let Ok(mut s) = slot.lock() {
                            if s.undecodable == 0 && !warned {
                                tracing::warn!(tool = %tool_name, "a pose sample could not be decoded (counted as undecodable_inputs): {e:?}");
                                warned = true;
                            }
                            s.undecodable += 1;
                        }
                        continue;
                    }
                };
                if msg.header.frame_id.len() > MAX_FRAME_ID_BYTES {
                    if let Ok(mut s) = slot.lock() {
                        if s.oversized == 0 && !warned_big {
                            tracing::warn!(tool = %tool_name, "a pose with a frame_id of {} bytes (more than {MAX_FRAME_ID_BYTES}) was dropped (counted as oversized_inputs)", msg.header.frame_id.len());
                            warned_big = true;
                        }
                        s.oversized += 1;
                    }
                    continue;
                }
                if let Some(rec) = &recorder {
                    let st = msg.header.stamp;
                    let publish = st.sec.max(0) as u64 * 1_000_000_000 + st.nanosec as u64;
                    rec.input(
                        Topic::Pose(k),
                        wall_ns(),
                        publish,
                        Payload::Pose(msg.clone()),
                    );
                }
                let (p, q) = (msg.pose.position, msg.pose.orientation);
                let v = validate_pose([p.x, p.y, p.z], [q.x, q.y, q.z, q.w]);
                if let (Ok(_), Some(htx)) = (&v, &htx) {
                    let _ = htx.try_send((msg.clone(), Instant::now()));
                    if let Some(b) = &hbell {
                        b.ring();
                    }
                }
                let valid = v.is_ok();
                if let Ok(mut s) = slot.lock() {
                    match v {
                        Ok(_) => {
                            s.latest = Some(msg);
                            s.received_at = Some(Instant::now());
                        }
                        Err(_) => s.invalid += 1,
                    }
                }
                if let (true, Some(b)) = (valid, &bell) {
                    b.ring();
                }
            }
        });
    }
    // Freed heap back to the system every 10 s, off the loop's thread: the bounded
    // queues (the recording's output backlog, the publisher's) fill and drain,
    // and the allocator would otherwise keep each peak for the rest of the session,
    // so that the process's memory would track its worst moment, not its needs.
    // With it, how many lost DDS peers discovery still keeps (bounded by
    // RustDDS's retention, vendor/README.md fix 13), read here and not by the loop,
    // which must not wait on discovery's lock.
    let participant = context.domain_participant();
    rt.spawn(async move {
        let mut every = tokio::time::interval(std::time::Duration::from_secs(10));
        loop {
            every.tick().await;
            let _ = tokio::task::spawn_blocking(trim_heap).await;
            let p = participant.clone();
            if let Ok(n) = tokio::task::spawn_blocking(move || p.lost_participants_kept()).await {
                LOST_PEERS_KEPT.store(n as u64, Ordering::Relaxed);
            }
        }
    });
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        rt.spawn(async move {
            if tokio::signal::ctrl_c().await.is_ok() {
                stop.store(true, Ordering::SeqCst);
            }
        });
    }
    // Publisher thread.
    let (tx, rx) = sync_channel::<Out>(OUT_QUEUE);
    let mesh_backlog = MeshBacklog::new(MeshBacklog::MAX);
    let published = mesh_backlog.clone();
    let publisher = std::thread::Builder::new()
        .name("palpate-publish".into())
        .spawn(move || {
            // Stages: the hand-off (loop to this thread) and DDS's publish call.
            let (mut handoff, mut send) = (Histogram::new(), Histogram::new());
            for m in rx {
                match m {
                    Out::Wrench(k, w, queued) => {
                        if let Some(p) = &outputs.wrench[k] {
                            let t0 = Instant::now();
                            handoff.record(t0.saturating_duration_since(queued).as_nanos() as u64);
                            let _ = p.publish(w);
                            send.record(t0.elapsed().as_nanos() as u64);
                        }
                    }
                    Out::Mesh(b) => {
                        let m = *b;
                        let _ = outputs.state.publish(m.state);
                        let _ = outputs.marker.publish(m.marker);
                        let _ = outputs.contacts.publish(m.contacts);
                        let _ = outputs.tool_markers.publish(m.tools);
                        let _ = outputs.tf.publish(m.tf);
                        if let (Some(p), Some(c)) = (&outputs.coupling, m.coupling) {
                            let _ = p.publish(c);
                        }
                        published.release();
                    }
                    Out::Diagnostics(d) => {
                        let _ = outputs.diagnostics.publish(d);
                    }
                }
            }
            drop(topology_pub);
            (handoff, send)
        })?;
    let names = session.names.clone();
    tracing::info!(namespace = %ns, domain = opt.domain_id, localhost_only = opt.localhost_only, rate = opt.rate, tools = ?names, "palpate serving");
    let dds_security = match &opt.enclave {
        Some(e) => e.dir.display().to_string(),
        None => "off".to_string(),
    };
    let dds_security_label = dds_security.clone();
    status!(
        "palpate: serving {} on {ns} (domain {}, {}, {}), {} Hz; tools: {}",
        sc_name,
        opt.domain_id,
        if opt.localhost_only {
            "localhost only"
        } else {
            "LAN"
        },
        match &opt.enclave {
            Some(e) => format!("DDS Security from the enclave {}", e.dir.display()),
            None => "no DDS Security".to_string(),
        },
        opt.rate,
        names.join(", ")
    );
    let duration = opt.duration;
    let stop2 = stop.clone();
    let rate = opt.rate;
    let loop_rec = recorder.clone();
    let models: Option<Models> = haptic.then(|| {
        Arc::new(std::sync::Mutex::new(vec![
            (
                LocalModel::default(),
                Instant::now(),
                0
            );
            names.len()
        ]))
    });
    let haptic_tools: Vec<bool> = haptic_pubs.iter().map(Option::is_some).collect();
    let hstop = Arc::new(AtomicBool::new(false));
    let haptic_join = match (opt.haptic_rate, &models) {
        (Some(hz), Some(m)) => {
            let (m, hstop, names) = (m.clone(), hstop.clone(), names.clone());
            let rec = recorder.clone();
            let hb = haptic_bell.clone().unwrap_or_default();
            Some(
                std::thread::Builder::new()
                    .name("palpate-haptic".into())
                    .spawn(move || {
                        haptic_thread(hz, names, haptic_rx, haptic_pubs, m, rec, hb, hstop)
                    })?,
            )
        }
        _ => None,
    };
    let looper = std::thread::Builder::new()
        .name("palpate-loop".into())
        .spawn(move || {
            let io = LoopIo {
                slots,
                tx,
                commands: cmd_rx,
                params: param_rx,
                recorder: loop_rec,
                models,
                haptic_tools,
                live,
                bell,
                dds_security,
                mesh_backlog,
            };
            run_loop(session, io, duration, stop2, mesh_every, rate)
        })?;
    // The parameters' startup event, once a subscriber of /parameter_events has
    // matched (or after a bounded wait), while the loop runs.
    params_startup.announce(&node, &rt, || looper.is_finished());
    let mut stats = looper
        .join()
        .map_err(|_| anyhow::anyhow!("the loop thread panicked"))?;
    stats.dds_security = dds_security_label;
    hstop.store(true, Ordering::SeqCst);
    if let Some(h) = haptic_join {
        let (rate, answers, times) = h
            .join()
            .map_err(|_| anyhow::anyhow!("the haptic thread panicked"))?;
        stats.haptic_rate_achieved = rate;
        stats.haptic_answers = answers;
        stats.stage_haptic_us_median = times.quantile(0.5) as f64 * 1e-3;
        stats.stage_haptic_us_p99 = times.quantile(0.99) as f64 * 1e-3;
    }
    if let Some(rec) = recorder {
        let mut extra = std::collections::BTreeMap::new();
        extra.insert("ticks".into(), stats.ticks.to_string());
        extra.insert("deadline_misses".into(), stats.deadline_misses.to_string());
        extra.insert(
            "achieved_rate_hz".into(),
            format!("{:.1}", stats.achieved_rate),
        );
        let r = rec.finish(extra);
        match &r.error {
            Some(e) => status!("palpate: the recording stopped early: {e}"),
            None => status!(
                "palpate: recorded {} messages to {} ({:.2} MB, writer CPU {:.3} s)",
                r.messages,
                r.path,
                r.bytes as f64 / 1e6,
                r.writer_cpu_s
            ),
        }
        stats.recording = Some(r);
    }
    if let Ok((handoff, send)) = publisher.join() {
        let us = |ns: u64| ns as f64 * 1e-3;
        stats.stage_handoff_us_median = us(handoff.quantile(0.5));
        stats.stage_handoff_us_p99 = us(handoff.quantile(0.99));
        stats.stage_publish_us_median = us(send.quantile(0.5));
        stats.stage_publish_us_p99 = us(send.quantile(0.99));
    }
    stop.store(true, Ordering::SeqCst);
    // The node goes before the runtime that spins it, so it can tell its spinner.
    drop(node);
    rt.shutdown_timeout(Duration::from_millis(200));
    drop(context);
    Ok(stats)
}
