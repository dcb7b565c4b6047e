//! Recording a session to MCAP, as `ros2 bag record` would (profile `ros2`, schemas in
//! `ros2msg` text, messages in CDR, QoS in channel metadata), plus what a replay needs:
//! the loop's events with their ticks, the scene and its files as attachments, and the
//! build, rate and parameters as metadata.
//!
//! The loop never waits on the disk: [`Recorder`] hands typed messages to a writer
//! thread over a channel; the thread serialises, compresses (zstd, one thread) and
//! writes. Inputs (poses received, loop events) are always queued; outputs (wrenches,
//! mesh states, contacts, clock, diagnostics) are dropped, and counted, when more than
//! [`Recorder::OUTPUT_BACKLOG_BYTES`] of them wait. Every [`FLUSH_INTERVAL`] the
//! writer closes its chunk and flushes, so a killed process leaves a file that is
//! complete up to then (`palpate mcap recover` indexes it again). A write error (a
//! full disk) stops the recording, not the session: it is reported by
//! [`Recorder::error`] and the file keeps everything flushed before it.
//!
//! Topics and types (namespace `/palpate`):
//!
//! | topic | type | when |
//! |---|---|---|
//! | `/palpate/tool/<name>/pose` | `geometry_msgs/msg/PoseStamped` | every pose received (log time: receipt, publish time: its stamp) |
//! | `/palpate/loop/events` | `palpate_msgs/msg/LoopEvent` | the loop took a pose, retracted a tool, reset, paused, set a parameter |
//! | `/palpate/tool/<name>/wrench` | `geometry_msgs/msg/WrenchStamped` | every tick |
//! | `/palpate/tool/<name>/haptic` | `palpate_msgs/msg/HapticAnswer` | with `serve --haptic-rate`: every answer of the haptic thread (the wrench it sent and what it computed it from), never dropped |
//! | `/clock` | `rosgraph_msgs/msg/Clock` | every tick |
//! | `/palpate/mesh/state` | `palpate_msgs/msg/DeformedMesh` | at the mesh rate |
//! | `/palpate/contacts` | `palpate_msgs/msg/ContactState` | at the mesh rate |
//! | `/palpate/coupling` | `palpate_msgs/msg/CouplingState` | at the mesh rate, when a tool is coupled |
//! | `/palpate/mesh/topology` | `palpate_msgs/msg/MeshTopology` | once |
//! | `/palpate/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | once a second (serve) |
//! | `/palpate/mesh/marker` | `visualization_msgs/msg/Marker` | at the mesh rate, unless left out |
//! | `/palpate/tools/markers` | `visualization_msgs/msg/MarkerArray` | at the mesh rate, unless left out |
//! | `/tf` | `tf2_msgs/msg/TFMessage` | at the mesh rate, unless left out |
//!
//! The last three are for viewers (Foxglove's 3D panel, RViz: the coloured surface,
//! the tools, their contact points and force arrows, the tools' frames; see
//! [`crate::session`]). They derive from the state, so `RecordingInfo::viewer` false
//! (`--no-viewer-topics`) leaves them out and a replay needs nothing from them;
//! `replay --verify` compares them when they are there.
//!
//! Output messages carry their tick in the MCAP `sequence` field (modulo 2^32).

pub mod info;
pub mod read;
pub mod recover;

use crate::msgs::schema::{definition, to_cdr};
use crate::msgs::{
    Clock, ContactState, CouplingState, DeformedMesh, DiagnosticArray, HapticAnswer, LoopEvent,
    Marker, MarkerArray, MeshTopology, PoseStamped, TfMessage, WrenchStamped,
};
use crate::session::Session;
use mcap::records::MessageHeader;
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How often the writer closes its chunk and flushes: what a killed process loses.
pub const FLUSH_INTERVAL: Duration = Duration::from_millis(100);

/// The uncompressed bytes after which the writer closes a chunk (the mcap crate's
/// default is 1 MiB). Each chunk leaves an index entry (its offsets, times and one
/// offset per channel in it, about 1.1 KB in memory with 21 channels) for the summary
/// written at the end: the mcap crate keeps them in memory, which grew a recording by
/// about 40 MB an hour with eight streamed tools (about 27 MB/s before compression, 10
/// chunks a second), so Palpate's patch of it (vendor/README.md) writes them to an
/// unnamed file beside the recording as they come and copies them into the summary
/// at the end. At 4 MiB the flush interval sets the pace, 10 chunks a second.
pub const CHUNK_BYTES: u64 = 4 << 20;

/// Name of the metadata record written at the start.
pub const METADATA_NAME: &str = "palpate";
/// Name of the metadata record written when the recording finishes cleanly.
pub const SUMMARY_METADATA_NAME: &str = "palpate.recording";
/// Attachment name prefix of the scene file.
pub const SCENE_PREFIX: &str = "scene/";
/// Attachment name prefix of the files the scene refers to.
pub const FILE_PREFIX: &str = "files/";

/// The build that records: version and git revision.
pub fn build_id() -> (String, String) {
    (
        env!("CARGO_PKG_VERSION").to_string(),
        option_env!("PALPATE_GIT_REVISION")
            .unwrap_or("unknown")
            .to_string(),
    )
}

/// Error of starting a recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created or written.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("{path}: MCAP: {source}")]
    Mcap {
        /// File.
        path: String,
        /// Cause.
        source: mcap::McapError,
    },
    /// A file of the scene could not be read for its attachment.
    #[error("{path}: attaching the scene's file: {source}")]
    Attach {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// A type has no schema.
    #[error(transparent)]
    Schema(#[from] crate::msgs::schema::UnknownType),
}

/// What a recording says about the session beyond the scene.
#[derive(Debug, Clone)]
pub struct RecordingInfo {
    /// The command that records: `serve`, `simulate` or `replay`.
    pub command: String,
    /// Namespace of the topics (`/palpate`).
    pub namespace: String,
    /// Mesh state and contacts every this many ticks.
    pub mesh_every: u64,
    /// The scene file as loaded (its path resolves the files it refers to).
    pub scene_path: PathBuf,
    /// Whether log times are the wall clock (serve) or simulated (simulate, replay).
    pub wall_clock: bool,
    /// Further metadata (e.g. where a replayed log came from).
    pub extra: BTreeMap<String, String>,
    /// Whether to record the viewer topics (surface marker, tool markers, `/tf`).
    pub viewer: bool,
    /// Whether a haptic thread answers the streamed tools' poses (its answers are
    /// recorded on `tool/<name>/haptic`).
    pub haptic: bool,
}

/// A recorded channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// Poses received for tool `k`.
    Pose(usize),
    /// Wrench of tool `k`.
    Wrench(usize),
    /// The haptic thread's answers for tool `k`.
    Haptic(usize),
    /// Simulated time.
    Clock,
    /// Node positions.
    MeshState,
    /// Connectivity.
    Topology,
    /// Contact summary.
    Contacts,
    /// The virtual couplings' state.
    Coupling,
    /// Loop diagnostics.
    Diagnostics,
    /// Loop events.
    Events,
    /// The surface marker (viewers).
    Marker,
    /// Tool shapes, contact points, force arrows (viewers).
    ToolMarkers,
    /// The tools' frames (`/tf`).
    Tf,
}

/// A message to record.
#[derive(Debug, Clone)]
pub enum Payload {
    /// A pose received.
    Pose(PoseStamped),
    /// A wrench.
    Wrench(WrenchStamped),
    /// A haptic answer.
    Haptic(HapticAnswer),
    /// The clock.
    Clock(Clock),
    /// Node positions.
    Mesh(DeformedMesh),
    /// Topology.
    Topology(MeshTopology),
    /// Contacts.
    Contacts(ContactState),
    /// Couplings.
    Coupling(CouplingState),
    /// Diagnostics.
    Diagnostics(DiagnosticArray),
    /// A loop event.
    Event(LoopEvent),
    /// The surface marker.
    Marker(Box<Marker>),
    /// Tool markers.
    ToolMarkers(MarkerArray),
    /// Tool frames.
    Tf(TfMessage),
}

impl Payload {
    fn cdr(&self) -> Vec<u8> {
        match self {
            Payload::Pose(m) => to_cdr(m),
            Payload::Wrench(m) => to_cdr(m),
            Payload::Haptic(m) => to_cdr(m),
            Payload::Clock(m) => to_cdr(m),
            Payload::Mesh(m) => to_cdr(m),
            Payload::Topology(m) => to_cdr(m),
            Payload::Contacts(m) => to_cdr(m),
            Payload::Coupling(m) => to_cdr(m),
            Payload::Diagnostics(m) => to_cdr(m),
            Payload::Event(m) => to_cdr(m),
            Payload::Marker(m) => to_cdr(m),
            Payload::ToolMarkers(m) => to_cdr(m),
            Payload::Tf(m) => to_cdr(m),
        }
    }
    /// Rough size in memory, for the backlog limit.
    fn size(&self) -> usize {
        match self {
            Payload::Mesh(m) => 64 + 4 * m.positions.len(),
            Payload::Topology(m) => {
                64 + 4 * (m.surface_triangles.len() + m.tetrahedra.len() + m.rest_positions.len())
            }
            Payload::Contacts(m) => 64 + 96 * m.tools.len(),
            Payload::Coupling(m) => 64 + 320 * m.tools.len(),
            Payload::Diagnostics(m) => 64 + 512 * m.status.len(),
            Payload::Marker(m) => 256 + 24 * m.points.len() + 16 * m.colors.len(),
            Payload::ToolMarkers(m) => m.markers.iter().map(|m| 256 + 24 * m.points.len()).sum(),
            Payload::Tf(m) => 64 + 96 * m.transforms.len(),
            _ => 128,
        }
    }
}

struct Item {
    topic: Topic,
    log_time: u64,
    publish_time: u64,
    sequence: u32,
    payload: Payload,
    output: bool,
}

enum Msg {
    Item(Box<Item>),
    Finish(BTreeMap<String, String>),
}

/// What a finished recording holds.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RecordingStats {
    /// File.
    pub path: String,
    /// Messages written.
    pub messages: u64,
    /// Input messages (poses, events) queued.
    pub inputs: u64,
    /// Output messages dropped because the writer fell behind.
    pub outputs_decimated: u64,
    /// The most bytes of outputs that waited for the writer at once (bounded by
    /// [`Recorder::OUTPUT_BACKLOG_BYTES`]).
    pub backlog_peak_bytes: u64,
    /// Size of the file (bytes).
    pub bytes: u64,
    /// The messages' bytes before compression (what reading it back holds).
    pub payload_bytes: u64,
    /// CPU time of the writer thread (s): serialising, compressing, writing.
    pub writer_cpu_s: f64,
    /// The first write error, if the recording stopped early.
    pub error: Option<String>,
}

struct Inner {
    tx: Mutex<Option<Sender<Msg>>>,
    backlog: AtomicUsize,
    backlog_peak: AtomicUsize,
    limit: AtomicUsize,
    decimated: AtomicU64,
    inputs: AtomicU64,
    error: Arc<Mutex<Option<String>>>,
    viewer: bool,
}

/// The handle the loop and the input tasks record through (cheap to clone).
#[derive(Clone)]
pub struct Recorder {
    inner: Arc<Inner>,
    thread: Arc<Mutex<Option<std::thread::JoinHandle<RecordingStats>>>>,
}

/// Nanoseconds since the Unix epoch, now.
pub fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// rosbag2's YAML form of an offered QoS profile (numeric enums as rclcpp writes them:
/// history 1 keep-last, reliability 1 reliable / 2 best effort, durability 1 transient
/// local / 2 volatile; liveliness 1 automatic; durations "infinite").
fn qos_yaml(reliable: bool, transient_local: bool, depth: u32) -> String {
    let inf = "\n    sec: 2147483647\n    nsec: 4294967295";
    format!(
        "- history: 1\n  depth: {depth}\n  reliability: {}\n  durability: {}\n  deadline:{inf}\n  lifespan:{inf}\n  liveliness: 1\n  liveliness_lease_duration:{inf}\n  avoid_ros_namespace_conventions: false",
        if reliable { 1 } else { 2 },
        if transient_local { 1 } else { 2 },
    )
}

/// SHA-256 of the scene text and each attached file, hex.
fn scene_hash(text: &str, files: &[(String, Vec<u8>)]) -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(text.as_bytes());
    for (name, data) in files {
        h.update(name.as_bytes());
        h.update(data);
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// The namespace and the tool names a recording's `palpate` metadata holds (the
/// names as `topic_name` takes them): `/palpate` and none where a key is missing.
pub fn recorded_topics(meta: &BTreeMap<String, String>) -> (String, Vec<String>) {
    let ns = meta
        .get("namespace")
        .cloned()
        .unwrap_or_else(|| "/palpate".into());
    let names = meta
        .get("tools")
        .map(|t| {
            t.split(',')
                .filter(|s| !s.is_empty())
                .map(String::from)
                .collect()
        })
        .unwrap_or_default();
    (ns, names)
}

/// The full topic name of `t` in namespace `ns`.
pub fn topic_name(ns: &str, names: &[String], t: Topic) -> String {
    let ns = ns.trim_end_matches('/');
    match t {
        Topic::Pose(k) => format!("{ns}/tool/{}/pose", names[k]),
        Topic::Wrench(k) => format!("{ns}/tool/{}/wrench", names[k]),
        Topic::Haptic(k) => format!("{ns}/tool/{}/haptic", names[k]),
        Topic::Clock => "/clock".into(),
        Topic::MeshState => format!("{ns}/mesh/state"),
        Topic::Topology => format!("{ns}/mesh/topology"),
        Topic::Contacts => format!("{ns}/contacts"),
        Topic::Coupling => format!("{ns}/coupling"),
        Topic::Diagnostics => format!("{ns}/diagnostics"),
        Topic::Events => format!("{ns}/loop/events"),
        Topic::Marker => format!("{ns}/mesh/marker"),
        Topic::ToolMarkers => format!("{ns}/tools/markers"),
        Topic::Tf => "/tf".into(),
    }
}

/// The ROS 2 type (`pkg/msg/Type`) of a recorded channel, as its schema names it.
pub fn topic_type(t: Topic) -> &'static str {
    match t {
        Topic::Pose(_) => "geometry_msgs/msg/PoseStamped",
        Topic::Wrench(_) => "geometry_msgs/msg/WrenchStamped",
        Topic::Haptic(_) => "palpate_msgs/msg/HapticAnswer",
        Topic::Clock => "rosgraph_msgs/msg/Clock",
        Topic::MeshState => "palpate_msgs/msg/DeformedMesh",
        Topic::Topology => "palpate_msgs/msg/MeshTopology",
        Topic::Contacts => "palpate_msgs/msg/ContactState",
        Topic::Coupling => "palpate_msgs/msg/CouplingState",
        Topic::Diagnostics => "diagnostic_msgs/msg/DiagnosticArray",
        Topic::Events => "palpate_msgs/msg/LoopEvent",
        Topic::Marker => "visualization_msgs/msg/Marker",
        Topic::ToolMarkers => "visualization_msgs/msg/MarkerArray",
        Topic::Tf => "tf2_msgs/msg/TFMessage",
    }
}

/// The metadata of a session, as written in the `palpate` record.
pub fn session_metadata(s: &Session, info: &RecordingInfo, hash: &str) -> BTreeMap<String, String> {
    let p = &s.sc.sim.params;
    let (version, rev) = build_id();
    let mut m = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        m.insert(k.to_string(), v);
    };
    put("palpate_version", version);
    put("git_revision", rev);
    put(
        "target",
        format!("{}-{}", std::env::consts::ARCH, std::env::consts::OS),
    );
    put("command", info.command.clone());
    put("scene_name", s.sc.name.clone());
    put("scene_hash", hash.to_string());
    put("namespace", info.namespace.clone());
    put("rate_hz", format!("{}", 1.0 / p.dt));
    // The exact step, so that a replay steps with the same bits.
    put("dt_bits", format!("{:016x}", p.dt.to_bits()));
    put("dt_s", format!("{}", p.dt));
    put("substeps", p.substeps.to_string());
    put("integrator", format!("{:?}", p.integrator));
    put("mesh_every", info.mesh_every.to_string());
    put("viewer_topics", info.viewer.to_string());
    put("haptic", info.haptic.to_string());
    put("tools", s.names.join(","));
    put(
        "streamed",
        s.streamed
            .iter()
            .map(|b| if *b { "1" } else { "0" })
            .collect::<Vec<_>>()
            .join(","),
    );
    // Which streamed tools are coupled (a recording without the key predates
    // coupling: its tools are replayed uncoupled).
    put(
        "coupled",
        s.coupled()
            .iter()
            .map(|b| if *b { "1" } else { "0" })
            .collect::<Vec<_>>()
            .join(","),
    );
    put(
        "log_time",
        if info.wall_clock { "wall" } else { "simulated" }.into(),
    );
    put("parameters", format!("{p:?}"));
    for (k, v) in &info.extra {
        put(k, v.clone());
    }
    m
}

type Writer = mcap::Writer<BufWriter<std::fs::File>>;

/// An unnamed file in the folder of `path`, for an MCAP writer's chunk indexes
/// (`Writer::spill_chunk_indexes`, vendor/README.md): the recorder's and `mcap
/// recover`'s. It goes when the writer is dropped.
pub(crate) fn spill_file_beside(path: &Path) -> std::io::Result<std::fs::File> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    tempfile::tempfile_in(dir)
}

impl Recorder {
    /// Outputs waiting beyond this many bytes are dropped (and counted).
    pub const OUTPUT_BACKLOG_BYTES: usize = 64 << 20;

    /// Creates `path`, writes the header, schemas, channels, the scene and its files
    /// as attachments, the metadata and the topology, and starts the writer thread.
    pub fn start(
        path: &Path,
        session: &Session,
        info: &RecordingInfo,
    ) -> Result<Recorder, RecordError> {
        let pstr = path.display().to_string();
        let file = std::fs::File::create(path).map_err(|e| RecordError::Io {
            path: pstr.clone(),
            source: e,
        })?;
        let mcap_err = |e| RecordError::Mcap {
            path: pstr.clone(),
            source: e,
        };
        let (version, _) = build_id();
        let mut w: Writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(format!("palpate {version}"))
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .chunk_size(Some(CHUNK_BYTES))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(mcap_err)?;
        // The chunk indexes go to an unnamed file beside the recording until the
        // summary is written, so the writer's memory does not grow with the session.
        let spill = spill_file_beside(path).map_err(|e| RecordError::Io {
            path: format!("{} (the chunk-index file beside it)", pstr),
            source: e,
        })?;
        w.spill_chunk_indexes(spill);
        let names = &session.names;
        let ns = &info.namespace;
        let mut topics = Vec::new();
        for k in 0..names.len() {
            if session.streamed[k] {
                topics.push(Topic::Pose(k));
            }
        }
        topics.push(Topic::Events);
        for k in 0..names.len() {
            topics.push(Topic::Wrench(k));
        }
        for k in 0..names.len() {
            if info.haptic && session.streamed[k] {
                topics.push(Topic::Haptic(k));
            }
        }
        topics.extend([
            Topic::Clock,
            Topic::MeshState,
            Topic::Contacts,
            Topic::Topology,
        ]);
        if session.any_coupled() {
            topics.push(Topic::Coupling);
        }
        if info.command == "serve" {
            topics.push(Topic::Diagnostics);
        }
        if info.viewer {
            topics.extend([Topic::Marker, Topic::ToolMarkers, Topic::Tf]);
        }
        let mut schema_ids: BTreeMap<&str, u16> = BTreeMap::new();
        let mut channels: Vec<(Topic, u16)> = Vec::new();
        for &t in &topics {
            let ty = topic_type(t);
            let sid = match schema_ids.get(ty) {
                Some(&id) => id,
                None => {
                    let id = w
                        .add_schema(ty, "ros2msg", definition(ty)?.as_bytes())
                        .map_err(mcap_err)?;
                    schema_ids.insert(ty, id);
                    id
                }
            };
            let qos = match t {
                Topic::Pose(_) => qos_yaml(false, false, 1),
                Topic::Topology => qos_yaml(true, true, 1),
                Topic::Events => qos_yaml(true, false, 1000),
                Topic::Haptic(_) => qos_yaml(true, false, 1000),
                Topic::Tf => qos_yaml(true, false, 100),
                _ => qos_yaml(true, false, 1),
            };
            let meta = BTreeMap::from([("offered_qos_profiles".to_string(), qos)]);
            let id = w
                .add_channel(sid, &topic_name(ns, names, t), "cdr", &meta)
                .map_err(mcap_err)?;
            channels.push((t, id));
        }
        // The scene and the files it refers to.
        let text = &session.sc.source;
        let base = info.scene_path.parent().unwrap_or(Path::new("."));
        let mut files = Vec::new();
        for f in crate::scene::referenced_files(&session.sc.file) {
            let full = if f.is_absolute() {
                f.clone()
            } else {
                base.join(&f)
            };
            let data = std::fs::read(&full).map_err(|e| RecordError::Attach {
                path: full.display().to_string(),
                source: e,
            })?;
            files.push((f.display().to_string(), data));
        }
        let hash = scene_hash(text, &files);
        let now = wall_ns();
        let scene_name = info
            .scene_path
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_else(|| "scene.yaml".into());
        w.attach(&mcap::Attachment {
            log_time: now,
            create_time: now,
            name: format!("{SCENE_PREFIX}{scene_name}"),
            media_type: "application/yaml".into(),
            data: std::borrow::Cow::Borrowed(text.as_bytes()),
        })
        .map_err(mcap_err)?;
        for (name, data) in &files {
            w.attach(&mcap::Attachment {
                log_time: now,
                create_time: now,
                name: format!("{FILE_PREFIX}{name}"),
                media_type: "application/octet-stream".into(),
                data: std::borrow::Cow::Borrowed(data),
            })
            .map_err(mcap_err)?;
        }
        w.write_metadata(&mcap::records::Metadata {
            name: METADATA_NAME.into(),
            metadata: session_metadata(session, info, &hash),
        })
        .map_err(mcap_err)?;
        let (tx, rx) = channel::<Msg>();
        let error = Arc::new(Mutex::new(None));
        let inner = Arc::new(Inner {
            tx: Mutex::new(Some(tx)),
            backlog: AtomicUsize::new(0),
            backlog_peak: AtomicUsize::new(0),
            limit: AtomicUsize::new(Self::OUTPUT_BACKLOG_BYTES),
            decimated: AtomicU64::new(0),
            inputs: AtomicU64::new(0),
            error: error.clone(),
            viewer: info.viewer,
        });
        let rec = Recorder {
            inner: inner.clone(),
            thread: Arc::new(Mutex::new(None)),
        };
        rec.output(
            Topic::Topology,
            now,
            now,
            0,
            Payload::Topology(session.topology()),
        );
        let path2 = path.to_path_buf();
        let handle = std::thread::Builder::new()
            .name("palpate-record".into())
            .spawn(move || writer_thread(w, rx, channels, inner, path2))
            .map_err(|e| RecordError::Io {
                path: pstr.clone(),
                source: e,
            })?;
        *rec.thread.lock().unwrap_or_else(|e| e.into_inner()) = Some(handle);
        Ok(rec)
    }

    fn send(&self, m: Msg) -> bool {
        let tx = self.inner.tx.lock().unwrap_or_else(|e| e.into_inner());
        match tx.as_ref() {
            Some(tx) => tx.send(m).is_ok(),
            None => false,
        }
    }

    /// Records an input (a pose received, a loop event): never dropped.
    pub fn input(&self, topic: Topic, log_time: u64, publish_time: u64, payload: Payload) {
        let seq = self.inner.inputs.fetch_add(1, Ordering::Relaxed) as u32;
        self.send(Msg::Item(Box::new(Item {
            topic,
            log_time,
            publish_time,
            sequence: seq,
            payload,
            output: false,
        })));
    }

    /// Records an output of tick `tick`; returns false when it was dropped because
    /// the writer is behind.
    pub fn output(
        &self,
        topic: Topic,
        log_time: u64,
        publish_time: u64,
        tick: u64,
        payload: Payload,
    ) -> bool {
        let size = payload.size();
        let limit = self.inner.limit.load(Ordering::Relaxed);
        if self.inner.backlog.load(Ordering::Relaxed) + size > limit {
            self.inner.decimated.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        let now = self.inner.backlog.fetch_add(size, Ordering::Relaxed) + size;
        self.inner.backlog_peak.fetch_max(now, Ordering::Relaxed);
        self.send(Msg::Item(Box::new(Item {
            topic,
            log_time,
            publish_time,
            sequence: tick as u32,
            payload,
            output: true,
        })))
    }

    /// Sets the backlog beyond which outputs are dropped (default
    /// [`Recorder::OUTPUT_BACKLOG_BYTES`]).
    pub fn set_backlog_limit(&self, bytes: usize) {
        self.inner.limit.store(bytes, Ordering::Relaxed);
    }

    /// Records the outputs of `s`'s last tick, stamped `log_time`: every tool's
    /// wrench and the clock, and every `mesh_every` ticks the mesh state, the
    /// contacts, the couplings (when a tool is coupled) and the viewer topics. For headless runs and replays; the node builds each message once for
    /// its publisher and its recording, so it records them itself.
    pub fn tick_outputs(&self, s: &Session, log_time: u64, mesh_every: u64) {
        let (lt, tick) = (log_time, s.tick);
        for k in 0..s.names.len() {
            self.output(Topic::Wrench(k), lt, lt, tick, Payload::Wrench(s.wrench(k)));
        }
        self.output(Topic::Clock, lt, lt, tick, Payload::Clock(s.clock()));
        if tick % mesh_every == 0 {
            self.output(
                Topic::MeshState,
                lt,
                lt,
                tick,
                Payload::Mesh(s.mesh_state()),
            );
            self.output(
                Topic::Contacts,
                lt,
                lt,
                tick,
                Payload::Contacts(s.contacts()),
            );
            if s.any_coupled() {
                self.output(
                    Topic::Coupling,
                    lt,
                    lt,
                    tick,
                    Payload::Coupling(s.coupling_state()),
                );
            }
            self.viewer_outputs(s, lt, tick);
        }
    }

    /// Records the viewer topics of `s`'s last tick (surface marker, tool markers,
    /// `/tf`) when the recording has them; the caller calls it at the mesh rate.
    pub fn viewer_outputs(&self, s: &Session, log_time: u64, tick: u64) {
        if !self.inner.viewer {
            return;
        }
        let lt = log_time;
        self.output(
            Topic::Marker,
            lt,
            lt,
            tick,
            Payload::Marker(Box::new(s.marker())),
        );
        self.output(
            Topic::ToolMarkers,
            lt,
            lt,
            tick,
            Payload::ToolMarkers(s.tool_markers()),
        );
        self.output(Topic::Tf, lt, lt, tick, Payload::Tf(s.tf()));
    }

    /// Outputs dropped so far.
    pub fn decimated(&self) -> u64 {
        self.inner.decimated.load(Ordering::Relaxed)
    }

    /// The error that stopped the recording, if any.
    pub fn error(&self) -> Option<String> {
        self.inner
            .error
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// Writes the closing metadata (`extra` added to it) and the summary, and waits
    /// for the writer. Later calls return default statistics.
    pub fn finish(&self, extra: BTreeMap<String, String>) -> RecordingStats {
        self.send(Msg::Finish(extra));
        // Dropping the sender ends the thread's loop even if Finish was lost.
        self.inner
            .tx
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take();
        let handle = self.thread.lock().unwrap_or_else(|e| e.into_inner()).take();
        match handle {
            Some(h) => h.join().unwrap_or_else(|_| RecordingStats {
                error: Some("the recording thread panicked".into()),
                ..Default::default()
            }),
            None => RecordingStats::default(),
        }
    }
}

/// CPU time of the calling thread (s).
fn thread_cpu_s() -> f64 {
    #[cfg(target_os = "linux")]
    {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: ts is a valid timespec to write into.
        if unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) } == 0 {
            return ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9;
        }
    }
    0.0
}

fn writer_thread(
    mut w: Writer,
    rx: Receiver<Msg>,
    channels: Vec<(Topic, u16)>,
    inner: Arc<Inner>,
    path: PathBuf,
) -> RecordingStats {
    let cpu0 = thread_cpu_s();
    let mut st = RecordingStats {
        path: path.display().to_string(),
        ..Default::default()
    };
    let mut failed: Option<String> = None;
    let mut last_flush = Instant::now();
    let mut dirty = false;
    let fail = |e: String, failed: &mut Option<String>| {
        tracing::error!(
            "recording {}: {e}; the session goes on unrecorded",
            path.display()
        );
        *inner.error.lock().unwrap_or_else(|e| e.into_inner()) = Some(e.clone());
        *failed = Some(e);
    };
    let mut closing: Option<BTreeMap<String, String>> = None;
    loop {
        match rx.recv_timeout(Duration::from_millis(20)) {
            Ok(Msg::Item(it)) => {
                if it.output {
                    inner
                        .backlog
                        .fetch_sub(it.payload.size(), Ordering::Relaxed);
                }
                if failed.is_some() {
                    continue;
                }
                let Some(&(_, id)) = channels.iter().find(|(t, _)| *t == it.topic) else {
                    continue;
                };
                let data = it.payload.cdr();
                let header = MessageHeader {
                    channel_id: id,
                    sequence: it.sequence,
                    log_time: it.log_time,
                    publish_time: it.publish_time,
                };
                match w.write_to_known_channel(&header, &data) {
                    Ok(()) => {
                        st.messages += 1;
                        st.payload_bytes += data.len() as u64;
                        dirty = true;
                    }
                    Err(e) => fail(crate::console::error_chain(&e), &mut failed),
                }
            }
            Ok(Msg::Finish(extra)) => {
                closing = Some(extra);
                break;
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        if dirty && failed.is_none() && last_flush.elapsed() >= FLUSH_INTERVAL {
            if let Err(e) = w.flush() {
                fail(crate::console::error_chain(&e), &mut failed);
            }
            last_flush = Instant::now();
            dirty = false;
        }
    }
    st.inputs = inner.inputs.load(Ordering::Relaxed);
    st.outputs_decimated = inner.decimated.load(Ordering::Relaxed);
    st.backlog_peak_bytes = inner.backlog_peak.load(Ordering::Relaxed) as u64;
    if failed.is_none() {
        let mut meta = closing.unwrap_or_default();
        meta.insert("messages".into(), st.messages.to_string());
        meta.insert("inputs".into(), st.inputs.to_string());
        meta.insert("outputs_decimated".into(), st.outputs_decimated.to_string());
        let r = w
            .write_metadata(&mcap::records::Metadata {
                name: SUMMARY_METADATA_NAME.into(),
                metadata: meta,
            })
            .and_then(|_| w.finish().map(|_| ()));
        if let Err(e) = r {
            fail(crate::console::error_chain(&e), &mut failed);
        }
    }
    // Into the file; a failed writer is dropped as it is (the MCAP writer's drop does
    // not write again after a failure).
    drop(w);
    st.error = failed;
    st.bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    st.writer_cpu_s = thread_cpu_s() - cpu0;
    st
}
