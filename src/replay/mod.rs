//! `palpate replay FILE.mcap`: a recorded session run again through the same code.
//!
//! A Palpate recording carries its scene (and the files it uses) as attachments, the
//! exact step and rate as metadata, and the loop's events with their ticks. Replay
//! rebuilds the scene, applies each event at its tick and steps, tick by tick, as
//! the live loop did ([`crate::session`]). With `--verify`, every recorded output
//! (wrenches, clock, mesh states, contacts, and the viewer topics where recorded)
//! is compared byte for byte with the
//! replayed one; the first divergence is named by tick, topic and field. Same build,
//! same machine: bit-identical. Diagnostics (wall-clock statistics) are not compared.
//!
//! A log recorded elsewhere (`ros2 bag record` of a haptic device: `PoseStamped`
//! topics, no Palpate metadata) drives a bundled scene instead: `--scene` names it,
//! `--map /topic=tool` ties topics to tools, and the poses become events the way the
//! loop would have taken them (the latest pose received in each period, retraction
//! after the tool's pose timeout without poses). `--record` writes the run as a
//! Palpate recording, which then replays and verifies like any other.
//!
//! [`export`] turns a recording into files for ParaView and pandas; its frames come
//! from a verified replay ([`replay_with`] hands it the session after each tick).

pub mod export;
mod feed;
pub mod publish;

use feed::Feed;

use crate::haptic::local::{answer_at, Answerer, LocalModel, LOCAL_K_MAX};
use crate::msgs::schema::{from_cdr, to_cdr};
use crate::msgs::{
    Clock, ContactState, CouplingState, DeformedMesh, HapticAnswer, Marker, MarkerArray,
    PoseStamped, TfMessage, WrenchStamped,
};
use crate::record::read::{scan_file, Contents, Counts, Item, Stream};
use crate::record::{
    self, wall_ns, Payload, Recorder, RecordingInfo, Topic, FILE_PREFIX, METADATA_NAME,
    SCENE_PREFIX,
};
use crate::scene::{self, Scenario};
use crate::session::{Event, Session};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Options of a replay.
#[derive(Debug, Clone, Default)]
pub struct ReplayOptions {
    /// Compare the outputs with the recorded ones.
    pub verify: bool,
    /// Scene overrides (`key.path=value`), applied to the recorded scene.
    pub overrides: Vec<String>,
    /// Scene for a log without one (a rosbag2 file).
    pub scene: Option<PathBuf>,
    /// Topic to tool, for a log without Palpate metadata.
    pub map: Vec<(String, String)>,
    /// Loop rate for a log without Palpate metadata (Hz).
    pub rate: Option<f64>,
    /// Write the replay as a recording here.
    pub record: Option<PathBuf>,
    /// With `record`: leave the viewer topics (surface marker, tool markers, `/tf`) out.
    pub no_viewer_topics: bool,
}

/// Where a replay first differs from its recording.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Divergence {
    /// Tick.
    pub tick: u64,
    /// Topic.
    pub topic: String,
    /// Field path, e.g. `wrench.force.z` or `positions[301]`.
    pub field: String,
    /// Recorded value.
    pub recorded: String,
    /// Replayed value.
    pub replayed: String,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "tick {}, topic {}, field {}: recorded {}, replayed {}",
            self.tick, self.topic, self.field, self.recorded, self.replayed
        )
    }
}

/// What a replay did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ReplayReport {
    /// Scene.
    pub scene: String,
    /// Ticks run.
    pub ticks: u64,
    /// Events applied.
    pub events: usize,
    /// Recorded outputs compared (with `--verify`).
    pub compared: usize,
    /// Outputs compared per topic.
    pub compared_by_topic: BTreeMap<String, usize>,
    /// The first divergence, if any.
    pub divergence: Option<Divergence>,
    /// The recording's build, when it differs from this one (bits may then differ).
    pub other_build: Option<String>,
    /// Largest tool force magnitude over the replay (N).
    pub max_force: f64,
    /// The replay's own recording.
    pub recording: Option<record::RecordingStats>,
}

/// Error of a replay.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// Reading the file.
    #[error(transparent)]
    Read(#[from] record::read::ReadError),
    /// Something the replay needs is missing or wrong.
    #[error("{path}: {msg}")]
    Invalid {
        /// File.
        path: String,
        /// What.
        msg: String,
    },
    /// The scene did not build.
    #[error(transparent)]
    Scene(#[from] scene::SceneError),
    /// The replay's own recording.
    #[error(transparent)]
    Record(#[from] record::RecordError),
    /// What [`replay_with`]'s visitor reported.
    #[error("{0}")]
    Visit(String),
}

/// The first leaf where two JSON values differ: (path, a, b).
fn first_difference(
    a: &serde_json::Value,
    b: &serde_json::Value,
    path: &str,
) -> Option<(String, String, String)> {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (k, va) in x {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                match y.get(k) {
                    Some(vb) => {
                        if let Some(d) = first_difference(va, vb, &p) {
                            return Some(d);
                        }
                    }
                    None => return Some((p, va.to_string(), "missing".into())),
                }
            }
            None
        }
        (Value::Array(x), Value::Array(y)) => {
            for (i, (va, vb)) in x.iter().zip(y).enumerate() {
                if let Some(d) = first_difference(va, vb, &format!("{path}[{i}]")) {
                    return Some(d);
                }
            }
            if x.len() != y.len() {
                return Some((
                    format!("{path}.len()"),
                    x.len().to_string(),
                    y.len().to_string(),
                ));
            }
            None
        }
        _ => (a != b).then(|| (path.to_string(), a.to_string(), b.to_string())),
    }
}

fn diff_as<T: serde::de::DeserializeOwned + serde::Serialize>(
    rec: &[u8],
    rep: &[u8],
) -> (String, String, String) {
    match (from_cdr::<T>(rec), from_cdr::<T>(rep)) {
        (Ok(a), Ok(b)) => {
            let (a, b) = (
                serde_json::to_value(&a).unwrap_or_default(),
                serde_json::to_value(&b).unwrap_or_default(),
            );
            first_difference(&a, &b, "").unwrap_or_else(|| {
                (
                    "(bytes; equal as numbers: a NaN or signed zero)".into(),
                    format!("{} bytes", rec.len()),
                    format!("{} bytes", rep.len()),
                )
            })
        }
        (Err(e), _) => (
            "(the recorded message)".into(),
            format!("undecodable: {e}"),
            String::new(),
        ),
        (_, Err(e)) => (
            "(the replayed message)".into(),
            String::new(),
            format!("undecodable: {e}"),
        ),
    }
}

/// The recorded session's scene, rebuilt from the attachments (with overrides).
pub fn rebuild_scene(
    c: &Contents,
    path: &str,
    overrides: &[String],
) -> Result<Scenario, ReplayError> {
    let invalid = |msg: String| ReplayError::Invalid {
        path: path.into(),
        msg,
    };
    let att = c
        .attachments
        .iter()
        .find(|a| a.name.starts_with(SCENE_PREFIX))
        .ok_or_else(|| invalid("no scene attachment (not a Palpate recording: pass --scene and --map to drive a scene with its poses)".into()))?;
    let text = String::from_utf8(att.data.clone())
        .map_err(|_| invalid(format!("attachment {} is not UTF-8 text", att.name)))?;
    let name = format!("{path}#{}", att.name);
    let mut file = scene::parse(&text, &name, overrides)?;
    // The files the scene uses go to a private folder; the scene is pointed at them.
    let dir = std::env::temp_dir().join(format!(
        "palpate-replay-{}-{}",
        std::process::id(),
        wall_ns()
    ));
    let mut missing = Vec::new();
    let mut written = Vec::new();
    for (k, f) in scene::referenced_files(&file).iter().enumerate() {
        let key = format!("{FILE_PREFIX}{}", f.display());
        match c.attachments.iter().find(|a| a.name == key) {
            Some(a) => {
                std::fs::create_dir_all(&dir)
                    .map_err(|e| invalid(format!("{}: {e}", dir.display())))?;
                let base = f
                    .file_name()
                    .map(|n| n.to_string_lossy().to_string())
                    .unwrap_or_default();
                let out = dir.join(format!("{k}_{base}"));
                std::fs::write(&out, &a.data)
                    .map_err(|e| invalid(format!("{}: {e}", out.display())))?;
                written.push((f.clone(), out));
            }
            None => missing.push(key),
        }
    }
    if !missing.is_empty() {
        return Err(invalid(format!(
            "the scene needs attachments it lacks: {}",
            missing.join(", ")
        )));
    }
    scene::map_files(&mut file, |p| {
        written
            .iter()
            .find(|(f, _)| f == p)
            .map(|(_, out)| out.clone())
            .unwrap_or_else(|| p.to_path_buf())
    });
    let built = scene::build(file, &text, &name, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    Ok(built?)
}

/// The recorded step (bit-exact) and mesh period.
fn recorded_timing(meta: &BTreeMap<String, String>, path: &str) -> Result<(f64, u64), ReplayError> {
    let invalid = |msg: String| ReplayError::Invalid {
        path: path.into(),
        msg,
    };
    let dt = meta
        .get("dt_bits")
        .and_then(|s| u64::from_str_radix(s, 16).ok())
        .map(f64::from_bits)
        .filter(|d| d.is_finite() && *d > 0.0)
        .ok_or_else(|| invalid("metadata 'palpate' has no valid dt_bits".into()))?;
    let every = meta
        .get("mesh_every")
        .and_then(|s| s.parse::<u64>().ok())
        .filter(|e| *e > 0)
        .ok_or_else(|| invalid("metadata 'palpate' has no valid mesh_every".into()))?;
    Ok((dt, every))
}

/// The longest span of log times a foreign log's poses may cover (24 h): the replay
/// steps through every tick of it.
pub const MAX_FOREIGN_SPAN_NS: u64 = 24 * 3_600_000_000_000;

/// The most ticks a Palpate recording can vouch for: every tick writes a `/clock`
/// message and each tool's wrench, so the ticks are at most the messages on the
/// fullest of those topics (a file cut short may keep a tick's wrench and lose its
/// clock), plus the outputs the recorder dropped (counted in its closing metadata,
/// taken at most ten times the messages kept). A tick read from the file (a
/// message's sequence, a loop event's tick) beyond this is damage, not a longer
/// session: it would otherwise decide how long the replay runs (one altered sequence
/// number, 4 billion ticks).
fn ticks_in_file(c: &Contents, n: &Counts, per_tick_topics: &[&str]) -> u64 {
    let most = per_tick_topics
        .iter()
        .filter_map(|t| c.channel_id(t))
        .map(|id| n.on(id))
        .max()
        .unwrap_or(n.messages);
    let dropped = c
        .metadata(record::SUMMARY_METADATA_NAME)
        .and_then(|m| m.get("outputs_decimated"))
        .and_then(|v| v.parse::<u64>().ok())
        .unwrap_or(0)
        .min(10 * n.messages);
    most + dropped
}

/// `Err` naming the message when `tick` is beyond what the file holds.
pub(crate) fn check_tick(tick: u64, most: u64, what: &str, path: &str) -> Result<u64, ReplayError> {
    if tick > most {
        return Err(ReplayError::Invalid {
            path: path.into(),
            msg: format!(
                "{what} has tick {tick}, but the file holds the outputs of at most {most} ticks (its clock and wrench messages and the outputs it dropped): the recording is damaged"
            ),
        });
    }
    Ok(tick)
}

/// Events by tick, in the order applied.
type Events = BTreeMap<u64, Vec<Event>>;
/// Poses of a foreign log: (tool, log time, pose).
type Received = Vec<(usize, u64, PoseStamped)>;
/// Finds the first differing field of two CDR messages: (field, recorded, replayed).
type Differ = fn(&[u8], &[u8]) -> (String, String, String);

/// The haptic thread's recorded answers (`tool/<name>/haptic`, from `serve
/// --haptic-rate`), checked as the replay reaches the tick of the model each was
/// computed from: the same model, the recorded age and position, and the velocity
/// from the tool's previous answer must give the recorded answer, byte for byte.
/// The answers come from the feed's queues ([`Feed::haptic`]); per tool, its topic
/// and the velocity's memory.
struct HapticAnswers {
    tools: Vec<(String, Answerer)>,
}

impl HapticAnswers {
    /// Checks every answer made from the model of `tick` (after that tick's step;
    /// tick 0: before any, the thread's empty model); the first that differs.
    fn check(
        &mut self,
        session: &Session,
        tick: u64,
        feed: &mut Feed,
        report: &mut ReplayReport,
    ) -> Result<Option<Divergence>, ReplayError> {
        for (k, (topic, answerer)) in self.tools.iter_mut().enumerate() {
            let model = if tick == 0 {
                LocalModel::default()
            } else {
                session.local_model(k, LOCAL_K_MAX)
            };
            while let Some((a, _)) = feed.haptic[k].front() {
                if a.tick > tick {
                    break;
                }
                let (a, bytes) = feed.haptic[k].pop_front().expect("front exists");
                if a.tick < tick {
                    // Its model's tick passed before the answer was read (the queue
                    // is in tick order): it came after the look-ahead.
                    return Err(feed.late(&format!("the answer on {topic}"), a.tick, tick));
                }
                let p = a.position;
                let x = nalgebra::Vector3::new(p.x, p.y, p.z);
                let st = a.header.stamp;
                let v = answerer.velocity(x, st.sec as f64 + st.nanosec as f64 * 1e-9);
                let name = &session.names[k];
                let replayed = to_cdr(&answer_at(&model, a.tick, a.tau, st, name, x, v));
                report.compared += 1;
                *report.compared_by_topic.entry(topic.clone()).or_default() += 1;
                if replayed != bytes {
                    let (field, recorded, replayed) = diff_as::<HapticAnswer>(&bytes, &replayed);
                    return Ok(Some(Divergence {
                        tick,
                        topic: topic.clone(),
                        field,
                        recorded,
                        replayed,
                    }));
                }
            }
        }
        Ok(None)
    }
}

/// Poses of a foreign log turned into the loop's events.
fn events_from_poses(
    file: &Path,
    c: &Contents,
    session: &Session,
    map: &[(String, String)],
    path: &str,
) -> Result<(Events, Received, u64), ReplayError> {
    let invalid = |msg: String| ReplayError::Invalid {
        path: path.into(),
        msg,
    };
    let pose_topics: Vec<&str> = c
        .channels
        .iter()
        .filter(|(id, _)| c.type_of(**id).replacen("/msg/", "/", 1) == "geometry_msgs/PoseStamped")
        .map(|(_, ch)| ch.topic.as_str())
        .collect();
    let mut pairs: Vec<(u16, usize)> = Vec::new();
    for (topic, tool) in map {
        let k = session
            .names
            .iter()
            .position(|n| n == tool)
            .ok_or_else(|| {
                invalid(format!(
                    "--map {topic}={tool}: the scene has no tool '{tool}' (it has: {})",
                    session.names.join(", ")
                ))
            })?;
        if !session.streamed[k] {
            return Err(invalid(format!(
                "--map {topic}={tool}: '{tool}' follows a scripted trajectory in this scene"
            )));
        }
        let id = c
            .channel_id(topic)
            .filter(|id| pose_topics.contains(&c.channels[id].topic.as_str()))
            .ok_or_else(|| invalid(format!("--map {topic}={tool}: no geometry_msgs/PoseStamped topic '{topic}' (the file has: {})", pose_topics.join(", "))))?;
        pairs.push((id, k));
    }
    if pairs.is_empty() {
        return Err(invalid(format!(
            "no topic is mapped to a tool: pass --map /topic=tool (PoseStamped topics: {}; streamed tools: {})",
            pose_topics.join(", "),
            session
                .names
                .iter()
                .zip(&session.streamed)
                .filter(|(_, s)| **s)
                .map(|(n, _)| n.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    // The mapped topics' poses, read through the file (the rest is not kept).
    let mut poses: Vec<(usize, u64, PoseStamped)> = Vec::new();
    for it in Stream::open(file)? {
        let Item::Message(m) = it else {
            continue;
        };
        let Some(&(_, k)) = pairs.iter().find(|(id, _)| *id == m.channel) else {
            continue;
        };
        let p: PoseStamped = from_cdr(&m.data)
            .map_err(|e| invalid(format!("pose at log time {}: {e}", m.log_time)))?;
        poses.push((k, m.log_time, p));
    }
    poses.sort_by_key(|(_, t, _)| *t);
    let t0 = poses.first().map(|p| p.1).unwrap_or(0);
    let t1 = poses.last().map(|p| p.1).unwrap_or(0);
    if t1 - t0 > MAX_FOREIGN_SPAN_NS {
        return Err(invalid(format!(
            "the mapped poses span {:.0} s (log times {t0} to {t1} ns), more than the {} h a replay runs (replay::MAX_FOREIGN_SPAN_NS): a log time is damaged",
            (t1 - t0) as f64 * 1e-9,
            MAX_FOREIGN_SPAN_NS / 3_600_000_000_000
        )));
    }
    let period_ns = session.sc.sim.params.dt * 1e9;
    let tick_of = |t: u64| ((t - t0) as f64 / period_ns).floor() as u64 + 1;
    // Per tick, the latest pose of each tool (earlier ones were overwritten in the
    // loop's slot before it looked).
    let mut latest: BTreeMap<(u64, usize), PoseStamped> = BTreeMap::new();
    for (k, t, p) in &poses {
        latest.insert((tick_of(*t), *k), p.clone());
    }
    let mut events: BTreeMap<u64, Vec<Event>> = BTreeMap::new();
    let timeouts: Vec<u64> = session
        .sc
        .pose_timeouts
        .iter()
        .map(|t| (t.unwrap_or(0.5) / session.sc.sim.params.dt).round() as u64)
        .collect();
    let last = latest.keys().map(|(t, _)| *t).max().unwrap_or(0);
    let n = session.names.len();
    let mut last_pose: Vec<Option<u64>> = vec![None; n];
    let mut active = vec![false; n];
    for tick in 1..=last {
        for k in 0..n {
            if let Some(p) = latest.remove(&(tick, k)) {
                events.entry(tick).or_default().push(Event::Pose(k, p));
                last_pose[k] = Some(tick);
                active[k] = true;
            } else if let Some(t) = last_pose[k] {
                if active[k] && tick - t > timeouts[k] {
                    events.entry(tick).or_default().push(Event::Retract(k));
                    active[k] = false;
                }
            }
        }
    }
    Ok((events, poses, t0))
}

/// Runs a replay.
pub fn replay(path: &Path, opt: &ReplayOptions) -> Result<ReplayReport, ReplayError> {
    replay_with(path, opt, |_| Ok(()))
}

/// Runs a replay and hands the session to `visit` after every tick (after that
/// tick's outputs were compared, when verifying; not after a divergence). An error
/// of `visit` stops the replay and is returned as [`ReplayError::Visit`].
pub fn replay_with(
    path: &Path,
    opt: &ReplayOptions,
    mut visit: impl FnMut(&Session) -> Result<(), String>,
) -> Result<ReplayReport, ReplayError> {
    let pstr = path.display().to_string();
    let invalid = |msg: String| ReplayError::Invalid {
        path: pstr.clone(),
        msg,
    };
    // A first pass reads everything but the messages (the scene, the metadata, the
    // channels) and counts them; the messages are read as the replay goes (feed.rs).
    let (c, counts) = scan_file(path)?;
    if let Some(e) = &c.stopped {
        tracing::warn!(
            "{pstr}: damaged after {} messages ({e}); replaying what is before",
            counts.messages
        );
    }
    let meta = c.metadata(METADATA_NAME).cloned();
    let mut report = ReplayReport::default();
    // The session, its events, and what it recorded.
    let (mut session, mut events, mesh_every, ns, foreign_poses, t0, scene_path) = match (
        &meta, &opt.scene,
    ) {
        (Some(meta), None) => {
            let mut sc = rebuild_scene(&c, &pstr, &opt.overrides)?;
            let (dt, every) = recorded_timing(meta, &pstr)?;
            sc.sim.params.dt = dt;
            let streamed: Vec<bool> = meta
                .get("streamed")
                .map(|s| {
                    s.split(',')
                        .filter(|v| !v.is_empty())
                        .map(|v| v == "1")
                        .collect()
                })
                .unwrap_or_default();
            if streamed.len() != sc.sim.contact.tools.len() {
                return Err(invalid(format!(
                    "metadata 'streamed' has {} entries for {} tools",
                    streamed.len(),
                    sc.sim.contact.tools.len()
                )));
            }
            let mut session = Session::with_streamed(sc, streamed);
            // Coupled tools as recorded; none in a recording made before coupling.
            let coupled: Vec<bool> = meta
                .get("coupled")
                .map(|s| {
                    s.split(',')
                        .filter(|v| !v.is_empty())
                        .map(|v| v == "1")
                        .collect()
                })
                .unwrap_or_else(|| vec![false; session.names.len()]);
            if coupled.len() != session.names.len() {
                return Err(invalid(format!(
                    "metadata 'coupled' has {} entries for {} tools",
                    coupled.len(),
                    session.names.len()
                )));
            }
            for (k, (&rec, now)) in coupled.iter().zip(session.coupled()).enumerate() {
                if rec && !now {
                    return Err(invalid(format!(
                        "tool '{}' was coupled when recorded, but the rebuilt scene does not couple it",
                        session.names[k]
                    )));
                }
                if !rec {
                    session.uncouple(k);
                }
            }
            let ns = meta
                .get("namespace")
                .cloned()
                .unwrap_or_else(|| "/palpate".into());
            let recorded_tools = meta.get("tools").cloned().unwrap_or_default();
            if recorded_tools != session.names.join(",") {
                return Err(invalid(format!(
                    "the rebuilt scene's tools ({}) are not the recorded ones ({recorded_tools})",
                    session.names.join(",")
                )));
            }
            let (version, rev) = record::build_id();
            let theirs = (
                meta.get("palpate_version").cloned().unwrap_or_default(),
                meta.get("git_revision").cloned().unwrap_or_default(),
            );
            if theirs != (version.clone(), rev.clone()) {
                report.other_build = Some(format!(
                    "recorded by palpate {} ({}), this is {version} ({rev})",
                    theirs.0, theirs.1
                ));
            }
            let t0 = counts.log_times.map_or(0, |t| t.0);
            (
                session,
                Events::new(),
                every,
                ns,
                Vec::new(),
                t0,
                PathBuf::from(meta.get("scene_name").cloned().unwrap_or_default()),
            )
        }
        (_, Some(scene_path)) => {
            if opt.verify && meta.is_some() {
                return Err(invalid(
                    "--verify replays a recording with its own scene; leave out --scene".into(),
                ));
            }
            if opt.verify {
                return Err(invalid(
                    "--verify needs a Palpate recording (this file has no 'palpate' metadata)"
                        .into(),
                ));
            }
            let mut sc = scene::load_with(scene_path, &opt.overrides)?;
            let rate = opt.rate.unwrap_or(1000.0);
            if !(rate.is_finite() && rate > 0.0 && rate <= 20_000.0) {
                return Err(invalid(format!(
                    "--rate {rate}: must be between 0 and 20000 Hz"
                )));
            }
            sc.sim.params.dt = 1.0 / rate;
            let session = Session::new(sc);
            let (events, poses, t0) = events_from_poses(path, &c, &session, &opt.map, &pstr)?;
            let every = ((rate / 60.0).round() as u64).max(1);
            (
                session,
                events,
                every,
                "/palpate".to_string(),
                poses,
                t0,
                scene_path.clone(),
            )
        }
        (None, None) => {
            return Err(invalid("no 'palpate' metadata: not a Palpate recording. To drive a scene with its PoseStamped topics, pass --scene FILE and --map /topic=tool".into()));
        }
    };
    report.scene = session.sc.name.clone();
    let names = session.names.clone();
    // Recorded outputs by (channel, tick).
    let out_topics: Vec<(Topic, String)> = (0..names.len())
        .map(Topic::Wrench)
        .chain([
            Topic::Clock,
            Topic::MeshState,
            Topic::Contacts,
            Topic::Coupling,
            Topic::Marker,
            Topic::ToolMarkers,
            Topic::Tf,
        ])
        .map(|t| (t, record::topic_name(&ns, &names, t)))
        .collect();
    let mut last_tick = events.keys().next_back().copied().unwrap_or(0);
    let clock_topic = record::topic_name(&ns, &names, Topic::Clock);
    // A Palpate recording's events and outputs come from the file as the replay
    // goes; a foreign log's events were made above.
    let mut feed = None;
    let mut haptic = HapticAnswers { tools: Vec::new() };
    if meta.is_some() && opt.scene.is_none() {
        let per_tick: Vec<&str> = out_topics
            .iter()
            .filter(|(t, _)| matches!(t, Topic::Wrench(_) | Topic::Clock))
            .map(|(_, name)| name.as_str())
            .collect();
        let most = ticks_in_file(&c, &counts, &per_tick);
        let haptic_topics: Vec<String> = (0..names.len())
            .map(|k| record::topic_name(&ns, &names, Topic::Haptic(k)))
            .collect();
        let channels = c
            .channels
            .iter()
            .map(|(id, ch)| (*id, ch.topic.clone()))
            .collect();
        let outs: Vec<String> = out_topics.iter().map(|(_, t)| t.clone()).collect();
        let mut f = Feed::open(
            path,
            &channels,
            &record::topic_name(&ns, &names, Topic::Events),
            &clock_topic,
            &outs,
            &haptic_topics,
            &names,
            opt.verify,
            most,
            session.sc.sim.params.dt,
            c.stopped.clone(),
        )?;
        f.fill(0)?;
        last_tick = f.last_tick;
        if opt.verify {
            haptic.tools = haptic_topics
                .into_iter()
                .map(|t| (t, Answerer::default()))
                .collect();
        }
        feed = Some(f);
    }
    // The replay's own recording.
    let recorder = match &opt.record {
        Some(p) => {
            let mut extra = BTreeMap::new();
            extra.insert("replayed_from".to_string(), pstr.clone());
            for (t, tool) in &opt.map {
                extra.insert(format!("map {t}"), tool.clone());
            }
            let info = RecordingInfo {
                command: "replay".into(),
                namespace: ns.clone(),
                mesh_every,
                scene_path: match &opt.scene {
                    Some(s) => s.clone(),
                    None => scene_path.clone(),
                },
                wall_clock: false,
                extra,
                viewer: !opt.no_viewer_topics,
                haptic: false,
            };
            if opt.scene.is_none() {
                return Err(invalid("--record on a Palpate recording: the file is already one (replay it with --verify)".into()));
            }
            Some(Recorder::start(p, &session, &info)?)
        }
        None => None,
    };
    if let Some(rec) = &recorder {
        for (k, t, p) in &foreign_poses {
            let stamp = p.header.stamp;
            let pub_ns = (stamp.sec.max(0) as u64) * 1_000_000_000 + stamp.nanosec as u64;
            rec.input(Topic::Pose(*k), *t, pub_ns, Payload::Pose(p.clone()));
        }
    }
    let log_time = |s: &Session| t0 + (s.sc.sim.state.time * 1e9).round() as u64;
    let mut divergence: Option<Divergence> = None;
    if let (true, Some(f)) = (opt.verify, feed.as_mut()) {
        divergence = haptic.check(&session, 0, f, &mut report)?;
    }
    let mut tick = 0;
    loop {
        tick += 1;
        if divergence.is_some() {
            break;
        }
        // This tick's events: from the feed, read up to the look-ahead; or a
        // foreign log's.
        let evs = match feed.as_mut() {
            Some(f) => {
                f.fill(tick)?;
                last_tick = f.last_tick;
                f.events_of(tick)?
            }
            None => events.remove(&tick).unwrap_or_default(),
        };
        if tick > last_tick {
            break;
        }
        {
            for e in &evs {
                session.apply(e);
                report.events += 1;
                if let Some(rec) = &recorder {
                    let lt = log_time(&session);
                    rec.input(
                        Topic::Events,
                        lt,
                        lt,
                        Payload::Event(e.to_msg(tick, &names)),
                    );
                }
            }
        }
        session.step();
        for t in &session.sc.sim.contact.tools {
            let f = t.output.force;
            report.max_force = report
                .max_force
                .max((f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt());
        }
        if let Some(rec) = &recorder {
            rec.tick_outputs(&session, log_time(&session), mesh_every);
        }
        if let (true, true, Some(f)) = (opt.verify, divergence.is_none(), feed.as_mut()) {
            'topics: for (i, (t, topic)) in out_topics.iter().enumerate() {
                for rec in f.outputs_of(i, tick, topic)? {
                    let (replayed, diff): (Vec<u8>, Differ) = match t {
                        Topic::Wrench(k) => (to_cdr(&session.wrench(*k)), diff_as::<WrenchStamped>),
                        Topic::Clock => (to_cdr(&session.clock()), diff_as::<Clock>),
                        Topic::MeshState => {
                            (to_cdr(&session.mesh_state()), diff_as::<DeformedMesh>)
                        }
                        Topic::Contacts => (to_cdr(&session.contacts()), diff_as::<ContactState>),
                        Topic::Coupling => {
                            (to_cdr(&session.coupling_state()), diff_as::<CouplingState>)
                        }
                        Topic::Marker => (to_cdr(&session.marker()), diff_as::<Marker>),
                        Topic::ToolMarkers => {
                            (to_cdr(&session.tool_markers()), diff_as::<MarkerArray>)
                        }
                        Topic::Tf => (to_cdr(&session.tf()), diff_as::<TfMessage>),
                        _ => continue,
                    };
                    report.compared += 1;
                    *report.compared_by_topic.entry(topic.clone()).or_default() += 1;
                    if replayed != rec {
                        let (mut field, a, b) = diff(&rec, &replayed);
                        if let Some(i) = field
                            .strip_prefix("positions[")
                            .and_then(|r| r.strip_suffix(']'))
                            .and_then(|r| r.parse::<usize>().ok())
                        {
                            field = format!("{field} (node {}, {})", i / 3, ["x", "y", "z"][i % 3]);
                        }
                        divergence = Some(Divergence {
                            tick,
                            topic: topic.clone(),
                            field,
                            recorded: a,
                            replayed: b,
                        });
                        break 'topics;
                    }
                }
            }
            if divergence.is_none() {
                divergence = haptic.check(&session, tick, f, &mut report)?;
            }
            if divergence.is_some() {
                report.ticks = tick;
                break;
            }
        }
        visit(&session).map_err(ReplayError::Visit)?;
        report.ticks = tick;
    }
    report.divergence = divergence;
    if let Some(rec) = recorder {
        let mut extra = BTreeMap::new();
        extra.insert("ticks".into(), report.ticks.to_string());
        report.recording = Some(rec.finish(extra));
    }
    Ok(report)
}
