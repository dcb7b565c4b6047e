//! `palpate bench soak`: the server under a realistic load for minutes or hours, its
//! memory and its deadline misses sampled all along, the recording verified at the
//! end (`soak.csv`, `soak_minutes.csv`, `soak.json`, plots).
//!
//! It starts `palpate serve` (this executable) on `box_8_probes` with recording on
//! (without the viewer topics: the eight probes' shapes at 60 Hz would be most of
//! the recording, 27 MB/s before compression),
//! loopback only, in a domain of its own (the environment's `ROS_DOMAIN_ID` plus 100,
//! at most 232), then the peers, `tests/interop/soak_rig.py`: independent Cyclone DDS
//! clients (the Python binding, the DDS under rclpy) that stream eight probes at
//! 1 kHz each from eight participants, call `pause` and `reset` every few seconds,
//! bring a subscriber of `mesh/state` and `coupling` and take it away every 10 s,
//! and once a second write the server's RSS (`/proc/PID/status`) and its last
//! diagnostics. When they are done the server is stopped as a user would (SIGINT),
//! its statistics read, and the recording checked twice: every input the recorder
//! queued is in the file (inputs lost: their difference), and `replay --verify`
//! reruns the session and compares every output bit for bit.
//!
//! Memory is in MB of 2^20 bytes throughout. It is judged after start-up (the first minute, or a quarter of a shorter
//! run: discovery and the recording's first chunks grow it; a soak asks whether it
//! keeps growing after that), as [`judge_samples`] says. Misses
//! are counted per minute, those the server attributes to a stall of the machine
//! (its stall detector, `deadline_misses_stalled`) apart. Nothing is asserted here;
//! `tests/interop/soak.py` runs a 2-minute soak in CI and judges it.

use super::plot::{lines, Series};
use super::table::Table;
use crate::record::{topic_name, Topic};
use anyhow::Context;
use serde::Serialize;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The scene the soak serves.
pub const SCENE: &str = "launch_configs/scenes/box_8_probes.yaml";
/// The peers' script.
pub const RIG: &str = "tests/interop/soak_rig.py";
/// Its streamed tools.
pub const TOOLS: usize = 8;

/// One second of the soak, as the peers sampled it.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Sample {
    /// Seconds since the peers started streaming.
    pub t_s: f64,
    /// The server's resident memory (MB).
    pub rss_mb: f64,
    /// Its peak resident memory so far (MB).
    pub hwm_mb: f64,
    /// Of the resident memory, the anonymous pages (`RssAnon`: heap, stacks; what
    /// a leak grows) (MB; NaN where not sampled).
    pub anon_mb: f64,
    /// And the file-backed pages (`RssFile`: the executable's and libraries' code
    /// as it is paged in, which the kernel may drop and read again) (MB).
    pub file_mb: f64,
    /// Its heap in use, as the allocator counted it at its last trim (MB; NaN
    /// where the server cannot tell, or before the first).
    pub heap_mb: f64,
    /// Deadline misses so far (diagnostics).
    pub misses: u64,
    /// Of them, after a stall of the machine.
    pub misses_stalled: u64,
    /// Stalls so far.
    pub stalls: u64,
    /// The loop's rate over its last second (Hz).
    pub rate_hz: f64,
    /// Median step of its last second (us).
    pub step_us_median: f64,
    /// Outputs the publisher thread dropped so far.
    pub dropped_outputs: u64,
    /// Invalid poses dropped so far.
    pub dropped_inputs: u64,
    /// Undecodable pose samples so far.
    pub undecodable_inputs: u64,
    /// Poses the peers sent so far.
    pub poses_sent: u64,
    /// Wrenches the peers received so far.
    pub wrenches_received: u64,
    /// Whether the coming-and-going subscriber was there.
    pub subscriber_active: bool,
}

/// One minute of the soak.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Minute {
    /// Minute (1 is the first).
    pub minute: usize,
    /// Deadline misses in it.
    pub misses: u64,
    /// Of them, after a stall.
    pub misses_stalled: u64,
    /// RSS at its end (MB).
    pub rss_mb: f64,
}

/// What the soak measured (`soak.json`).
#[derive(Debug, Clone, Default, Serialize)]
pub struct SoakReport {
    /// Minutes asked for.
    pub minutes: f64,
    /// Streamed tools.
    pub tools: usize,
    /// RSS at the first sample (MB).
    pub rss_mb_first: f64,
    /// Start-up's length, and the length of the two windows compared (s):
    /// `min(60, run / 4)`.
    pub baseline_s: f64,
    /// Median RSS without the visiting subscriber in the window after start-up (MB).
    pub rss_mb_baseline: f64,
    /// The same in the last window of the run (MB).
    pub rss_mb_end: f64,
    /// `rss_mb_end` against `rss_mb_baseline` (%).
    pub rss_growth_pct: f64,
    /// Largest RSS after start-up (MB).
    pub rss_mb_peak_after: f64,
    /// `rss_mb_peak_after` against `rss_mb_baseline` (%).
    pub rss_peak_growth_pct: f64,
    /// RSS at the last sample (MB).
    pub rss_mb_last: f64,
    /// As `rss_mb_baseline`, of the anonymous resident pages alone (MB).
    pub anon_mb_baseline: f64,
    /// As `rss_mb_end`, of the anonymous resident pages alone (MB).
    pub anon_mb_end: f64,
    /// `anon_mb_end` against `anon_mb_baseline` (%).
    pub anon_growth_pct: f64,
    /// As `rss_mb_baseline` and `rss_mb_end`, of the file-backed pages (MB).
    pub file_mb_baseline: f64,
    /// The same at the end (MB).
    pub file_mb_end: f64,
    /// The least heap in use in the window after start-up (MB): the floor under
    /// the buffers that fill and drain, what a leak would raise.
    pub heap_mb_baseline: f64,
    /// The same in the last window.
    pub heap_mb_end: f64,
    /// `heap_mb_end` against `heap_mb_baseline` (%).
    pub heap_growth_pct: f64,
    /// Loop ticks.
    pub ticks: u64,
    /// Loop rate over the whole run (Hz).
    pub achieved_rate: f64,
    /// Deadline misses.
    pub deadline_misses: u64,
    /// Of them, after a stall.
    pub deadline_misses_stalled: u64,
    /// Stalls of the machine the loop saw.
    pub stalls: u64,
    /// Per minute.
    pub per_minute: Vec<Minute>,
    /// Poses the peers sent.
    pub poses_sent: u64,
    /// Poses in the recording.
    pub poses_recorded: u64,
    /// Poses sent that never reached the server (best-effort DDS on a loaded
    /// loopback): sent minus recorded.
    pub poses_not_delivered: i64,
    /// Inputs (poses, events, haptic answers) the recorder queued.
    pub inputs_queued: u64,
    /// Inputs in the file.
    pub inputs_recorded: u64,
    /// Queued minus recorded.
    pub inputs_lost: i64,
    /// Wrenches the peers received.
    pub wrenches_received: u64,
    /// Outputs the publisher thread dropped.
    pub outputs_dropped: u64,
    /// Invalid poses.
    pub poses_invalid: u64,
    /// Undecodable pose samples.
    pub poses_undecodable: u64,
    /// Output messages the recorder decimated.
    pub recording_decimated: u64,
    /// Size of the recording (bytes).
    pub recording_bytes: u64,
    /// The most output bytes that waited for the recording's writer at once.
    pub recording_backlog_peak_bytes: u64,
    /// The recording's error, if it stopped.
    pub recording_error: Option<String>,
    /// Service calls made (pause, unpause, reset).
    pub service_calls: u64,
    /// Of them answered with success.
    pub service_answered: u64,
    /// Visits of the coming-and-going subscriber.
    pub subscriber_visits: usize,
    /// The fewest `mesh/state` messages a visit got.
    pub subscriber_min_mesh_state: u64,
    /// Ticks the replay ran.
    pub replay_ticks: u64,
    /// Outputs it compared.
    pub replay_compared: usize,
    /// Where it diverged, if it did.
    pub replay_divergence: Option<String>,
    /// The bench process's peak resident memory after the replay (MB): the replay
    /// reads the recording as it goes, so this stays far below the recording.
    pub replay_hwm_mb: f64,
    /// Wall time of the replay (s).
    pub replay_s: f64,
}

/// Kills the child on drop, unless it was waited for.
struct Reaped(Option<Child>);

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Some(c) = &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Waits for `c` up to `limit`; None when it is still running.
fn wait_for(c: &mut Child, limit: Duration) -> anyhow::Result<Option<std::process::ExitStatus>> {
    let t0 = Instant::now();
    loop {
        if let Some(s) = c.try_wait()? {
            return Ok(Some(s));
        }
        if t0.elapsed() >= limit {
            return Ok(None);
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

fn tail(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

fn diag_u64(d: &serde_json::Value, k: &str) -> u64 {
    d.get(k)
        .and_then(|v| v.as_str())
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or(0)
}

fn diag_f64(d: &serde_json::Value, k: &str) -> f64 {
    d.get(k)
        .and_then(|v| v.as_str())
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or(f64::NAN)
}

/// Reads the peers' samples (one JSON object a line).
pub fn read_samples(path: &Path) -> anyhow::Result<Vec<Sample>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v: serde_json::Value = serde_json::from_str(line)
            .with_context(|| format!("{}:{}: not a JSON sample", path.display(), i + 1))?;
        let d = &v["diagnostics"];
        let kb = |k: &str| v[k].as_f64().map_or(f64::NAN, |x| x / 1024.0);
        out.push(Sample {
            t_s: v["t_s"].as_f64().unwrap_or(f64::NAN),
            rss_mb: kb("rss_kb"),
            hwm_mb: kb("hwm_kb"),
            anon_mb: kb("anon_kb"),
            file_mb: kb("file_kb"),
            heap_mb: diag_f64(d, "heap_in_use_mib"),
            misses: diag_u64(d, "deadline_misses"),
            misses_stalled: diag_u64(d, "deadline_misses_stalled"),
            stalls: diag_u64(d, "stalls"),
            rate_hz: diag_f64(d, "achieved_rate_hz"),
            step_us_median: diag_f64(d, "step_time_median_us"),
            dropped_outputs: diag_u64(d, "dropped_outputs"),
            dropped_inputs: diag_u64(d, "dropped_inputs"),
            undecodable_inputs: diag_u64(d, "undecodable_inputs"),
            poses_sent: v["poses_sent"].as_u64().unwrap_or(0),
            wrenches_received: v["wrenches_received"].as_u64().unwrap_or(0),
            subscriber_active: v["subscriber_active"].as_u64() == Some(1),
        });
    }
    Ok(out)
}

/// The median of `v` (NaN when empty).
fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The memory and per-minute figures of a run's samples (fills the RSS and
/// `per_minute` fields of `r`).
///
/// Memory is compared like with like: the subscriber that comes and goes costs the
/// server a megabyte or two while it is there (its proxies, the reliable history
/// of mesh/state), so the growth is taken between the medians of the samples
/// without it, in a window after start-up (from `min(60 s, run / 4)`, as long)
/// and in the last window of the run. The largest RSS after start-up is reported
/// beside it. The resident size also climbs towards a plateau as the allocator's
/// arenas fragment (memory freed by one thread that another allocated); the heap
/// the server holds (`heap_in_use_mib` in its diagnostics, every 10 s) is judged
/// apart, by its least value in the same two windows.
pub fn judge_samples(samples: &[Sample], seconds: f64, r: &mut SoakReport) {
    let rss: Vec<&Sample> = samples.iter().filter(|s| s.rss_mb.is_finite()).collect();
    r.baseline_s = 60f64.min(seconds / 4.0);
    let w = r.baseline_s;
    let quiet_of = |a: f64, b: f64, f: &dyn Fn(&Sample) -> f64| -> Vec<f64> {
        rss.iter()
            .filter(|s| s.t_s >= a && s.t_s < b && !s.subscriber_active && f(s).is_finite())
            .map(|s| f(s))
            .collect()
    };
    let quiet = |a: f64, b: f64| quiet_of(a, b, &|s| s.rss_mb);
    if let (Some(first), Some(last)) = (rss.first(), rss.last()) {
        r.rss_mb_first = first.rss_mb;
        r.rss_mb_last = last.rss_mb;
        r.rss_mb_baseline = median(quiet(w, 2.0 * w));
        r.rss_mb_end = median(quiet(last.t_s - w, f64::INFINITY));
        r.rss_growth_pct = 100.0 * (r.rss_mb_end / r.rss_mb_baseline - 1.0);
        r.rss_mb_peak_after = rss
            .iter()
            .filter(|s| s.t_s >= w)
            .map(|s| s.rss_mb)
            .fold(f64::NAN, f64::max);
        r.rss_peak_growth_pct = 100.0 * (r.rss_mb_peak_after / r.rss_mb_baseline - 1.0);
        let end = last.t_s - w;
        r.anon_mb_baseline = median(quiet_of(w, 2.0 * w, &|s| s.anon_mb));
        r.anon_mb_end = median(quiet_of(end, f64::INFINITY, &|s| s.anon_mb));
        r.anon_growth_pct = 100.0 * (r.anon_mb_end / r.anon_mb_baseline - 1.0);
        r.file_mb_baseline = median(quiet_of(w, 2.0 * w, &|s| s.file_mb));
        r.file_mb_end = median(quiet_of(end, f64::INFINITY, &|s| s.file_mb));
        let floor = |a: f64, b: f64| {
            samples
                .iter()
                .filter(|s| s.t_s >= a && s.t_s < b && s.heap_mb.is_finite())
                .map(|s| s.heap_mb)
                .fold(f64::NAN, f64::min)
        };
        r.heap_mb_baseline = floor(w, 2.0 * w);
        r.heap_mb_end = floor(last.t_s - w, f64::INFINITY);
        r.heap_growth_pct = 100.0 * (r.heap_mb_end / r.heap_mb_baseline - 1.0);
    }
    let minutes = (seconds / 60.0).ceil() as usize;
    let (mut prev_m, mut prev_s) = (0, 0);
    for m in 1..=minutes {
        let end = samples
            .iter()
            .rev()
            .find(|s| s.t_s <= 60.0 * m as f64 + 0.5);
        let Some(end) = end else { continue };
        r.per_minute.push(Minute {
            minute: m,
            misses: end.misses.saturating_sub(prev_m),
            misses_stalled: end.misses_stalled.saturating_sub(prev_s),
            rss_mb: end.rss_mb,
        });
        (prev_m, prev_s) = (end.misses, end.misses_stalled);
    }
}

/// This process's peak resident memory, `VmHWM` of `/proc/self/status` (MB).
fn own_hwm_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|t| {
            let l = t.lines().find(|l| l.starts_with("VmHWM:"))?;
            l.split_whitespace().nth(1)?.parse::<f64>().ok()
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

/// Runs a soak of `minutes` from the checkout at `root`, writing into `out`.
/// `python` runs the peers (it needs the `cyclonedds` package).
pub fn run(root: &Path, out: &Path, minutes: f64, python: &str) -> anyhow::Result<SoakReport> {
    if !(minutes.is_finite() && minutes > 0.0 && minutes <= 24.0 * 60.0) {
        anyhow::bail!("--minutes {minutes}: expected more than 0 and at most 1440");
    }
    let rig = root.join(RIG);
    if !rig.exists() {
        anyhow::bail!(
            "bench soak runs its DDS peers from {RIG} in a checkout of Palpate; there is none under {}",
            root.display()
        );
    }
    let probe = Command::new(python)
        .args(["-c", "import cyclonedds"])
        .output()
        .with_context(|| format!("running {python} (set PALPATE_PYTHON to another interpreter)"))?;
    if !probe.status.success() {
        anyhow::bail!(
            "bench soak's peers need the cyclonedds package for {python}: `{python} -m pip install cyclonedds` ({})",
            String::from_utf8_lossy(&probe.stderr).trim()
        );
    }
    let exe = std::env::current_exe().context("finding the palpate executable")?;
    let seconds = minutes * 60.0;
    let dom = super::domain();
    let mcap = out.join("soak.mcap");
    let stats = out.join("soak_stats.json");
    let samples_path = out.join("soak_samples.jsonl");
    let rig_summary = out.join("soak_rig.json");
    let server_log = out.join("soak_server.log");
    let rig_log = out.join("soak_rig.log");
    for p in [&mcap, &stats, &samples_path, &rig_summary] {
        let _ = std::fs::remove_file(p);
    }
    let log =
        |p: &Path| std::fs::File::create(p).with_context(|| format!("creating {}", p.display()));
    // The server outlives the peers (they first wait up to 30 s for discovery); it
    // is stopped by SIGINT once they are done, its duration only a backstop.
    let mut server = Reaped(Some(
        Command::new(&exe)
            .arg("serve")
            .arg("--scene")
            .arg(root.join(SCENE))
            .arg("--record")
            .arg(&mcap)
            .arg("--stats")
            .arg(&stats)
            .arg("--no-viewer-topics")
            .args(["--duration", &format!("{}", seconds + 300.0)])
            .env("ROS_DOMAIN_ID", dom.to_string())
            .env_remove("ROS_AUTOMATIC_DISCOVERY_RANGE")
            .env_remove("ROS_LOCALHOST_ONLY")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log(&server_log)?)
            .spawn()
            .with_context(|| format!("starting {} serve", exe.display()))?,
    ));
    let pid = server.0.as_ref().map_or(0, |c| c.id());
    let mut peers = Reaped(Some(
        Command::new(python)
            .arg(&rig)
            .args(["--domain", &dom.to_string()])
            .args(["--tools", &TOOLS.to_string()])
            .args(["--seconds", &format!("{seconds}")])
            .args(["--pid", &pid.to_string()])
            .arg("--samples")
            .arg(&samples_path)
            .arg("--summary")
            .arg(&rig_summary)
            .stdin(Stdio::null())
            .stdout(log(&rig_log)?)
            .stderr(log(&rig_log.with_extension("err"))?)
            .spawn()
            .with_context(|| format!("starting {python} {}", rig.display()))?,
    ));
    // Wait for the peers, watching the server.
    let t0 = Instant::now();
    let limit = Duration::from_secs_f64(seconds + 120.0);
    let rig_status = loop {
        if let Some(s) = peers
            .0
            .as_mut()
            .map(|c| c.try_wait())
            .transpose()?
            .flatten()
        {
            peers.0 = None;
            break s;
        }
        if let Some(s) = server
            .0
            .as_mut()
            .map(|c| c.try_wait())
            .transpose()?
            .flatten()
        {
            server.0 = None;
            anyhow::bail!(
                "the server stopped during the soak ({s}); its log ({}) ends:\n{}",
                server_log.display(),
                tail(&server_log, 20)
            );
        }
        if t0.elapsed() > limit {
            anyhow::bail!("the peers ran past {} s; stopped", limit.as_secs());
        }
        std::thread::sleep(Duration::from_millis(500));
    };
    if !rig_status.success() {
        anyhow::bail!(
            "the soak's peers failed ({rig_status}): {}",
            tail(&rig_log.with_extension("err"), 20)
        );
    }
    // Stop the server as Ctrl-C would: it finishes the recording and its statistics.
    if let Some(c) = &server.0 {
        // SAFETY: kill(2) on our own child's pid, which it still is (not waited for).
        unsafe {
            libc::kill(c.id() as libc::pid_t, libc::SIGINT);
        }
    }
    let st = match server.0.as_mut() {
        Some(c) => wait_for(c, Duration::from_secs(120))?,
        None => None,
    };
    match st {
        Some(s) if s.success() => server.0 = None,
        Some(s) => {
            server.0 = None;
            anyhow::bail!(
                "the server exited with {s} when stopped; its log ends:\n{}",
                tail(&server_log, 20)
            );
        }
        None => anyhow::bail!("the server did not stop within 120 s of SIGINT"),
    }
    let stats_v: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&stats).with_context(|| format!("reading {}", stats.display()))?,
    )
    .with_context(|| format!("{}: not JSON", stats.display()))?;
    let rig_v: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&rig_summary)
            .with_context(|| format!("reading {}", rig_summary.display()))?,
    )
    .with_context(|| format!("{}: not JSON", rig_summary.display()))?;
    let samples = read_samples(&samples_path)?;
    let mut r = SoakReport {
        minutes,
        tools: TOOLS,
        ..Default::default()
    };
    judge_samples(&samples, seconds, &mut r);
    let u = |v: &serde_json::Value, k: &str| v[k].as_u64().unwrap_or(0);
    r.ticks = u(&stats_v, "ticks");
    r.achieved_rate = stats_v["achieved_rate"].as_f64().unwrap_or(f64::NAN);
    r.deadline_misses = u(&stats_v, "deadline_misses");
    r.deadline_misses_stalled = u(&stats_v, "deadline_misses_stalled");
    r.stalls = u(&stats_v, "stalls");
    r.outputs_dropped = u(&stats_v, "outputs_dropped");
    r.poses_invalid = u(&stats_v, "poses_invalid");
    r.poses_undecodable = u(&stats_v, "poses_undecodable");
    let rec = &stats_v["recording"];
    r.inputs_queued = u(rec, "inputs");
    r.recording_decimated = u(rec, "outputs_decimated");
    r.recording_bytes = u(rec, "bytes");
    r.recording_backlog_peak_bytes = u(rec, "backlog_peak_bytes");
    r.recording_error = rec["error"].as_str().map(str::to_string);
    let sum = |v: &serde_json::Value| -> u64 {
        v.as_object()
            .map(|m| m.values().filter_map(|x| x.as_u64()).sum())
            .unwrap_or(0)
    };
    r.poses_sent = sum(&rig_v["poses_sent"]);
    r.wrenches_received = sum(&rig_v["wrenches_received"]);
    r.service_calls = sum(&rig_v["service_calls"]);
    r.service_answered = u(&rig_v, "service_answered");
    let visits = rig_v["subscriber_visits"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    r.subscriber_visits = visits.len();
    r.subscriber_min_mesh_state = visits.iter().map(|v| u(v, "mesh_state")).min().unwrap_or(0);
    // Inputs: every one the recorder queued must be in the file (counted in one
    // pass, nothing kept).
    {
        let (c, counts) = crate::record::read::scan_file(&mcap)?;
        let names: Vec<String> = (0..TOOLS).map(|k| format!("probe{k}")).collect();
        let ns = "/palpate";
        let pose_topics: Vec<String> = (0..TOOLS)
            .map(|k| topic_name(ns, &names, Topic::Pose(k)))
            .collect();
        let mut inputs: Vec<String> = pose_topics.clone();
        inputs.push(topic_name(ns, &names, Topic::Events));
        inputs.extend((0..TOOLS).map(|k| topic_name(ns, &names, Topic::Haptic(k))));
        let on = |topics: &[String]| -> u64 {
            topics
                .iter()
                .filter_map(|t| c.channel_id(t))
                .map(|id| counts.on(id))
                .sum()
        };
        r.poses_recorded = on(&pose_topics);
        r.inputs_recorded = on(&inputs);
    }
    r.poses_not_delivered = r.poses_sent as i64 - r.poses_recorded as i64;
    r.inputs_lost = r.inputs_queued as i64 - r.inputs_recorded as i64;
    // Replay: the whole session again, every output compared, the file read as the
    // replay goes (replay/feed.rs).
    let t = Instant::now();
    let rep = crate::replay::replay(
        &mcap,
        &crate::replay::ReplayOptions {
            verify: true,
            ..Default::default()
        },
    )?;
    r.replay_s = t.elapsed().as_secs_f64();
    r.replay_ticks = rep.ticks;
    r.replay_compared = rep.compared;
    r.replay_divergence = rep.divergence.map(|d| d.to_string());
    r.replay_hwm_mb = own_hwm_mb();
    write(out, &samples, &r)?;
    Ok(r)
}

/// Writes `soak.csv`, `soak_minutes.csv`, `soak.json` and the plots.
pub fn write(out: &Path, samples: &[Sample], r: &SoakReport) -> anyhow::Result<()> {
    let mut t = Table::create(
        &out.join("soak.csv"),
        "t_s,rss_mb,hwm_mb,anon_mb,file_mb,heap_mb,deadline_misses,deadline_misses_stalled,stalls,rate_hz,step_us_median,dropped_outputs,dropped_inputs,undecodable_inputs,poses_sent,wrenches_received,subscriber_active",
    )?;
    for s in samples {
        t.row([
            format!("{:.3}", s.t_s),
            format!("{:.3}", s.rss_mb),
            format!("{:.3}", s.hwm_mb),
            format!("{:.3}", s.anon_mb),
            format!("{:.3}", s.file_mb),
            format!("{:.3}", s.heap_mb),
            s.misses.to_string(),
            s.misses_stalled.to_string(),
            s.stalls.to_string(),
            format!("{:.1}", s.rate_hz),
            format!("{:.1}", s.step_us_median),
            s.dropped_outputs.to_string(),
            s.dropped_inputs.to_string(),
            s.undecodable_inputs.to_string(),
            s.poses_sent.to_string(),
            s.wrenches_received.to_string(),
            u8::from(s.subscriber_active).to_string(),
        ])?;
    }
    t.finish()?;
    let mut t = Table::create(
        &out.join("soak_minutes.csv"),
        "minute,deadline_misses,deadline_misses_stalled,deadline_misses_own,rss_mb",
    )?;
    for m in &r.per_minute {
        t.row([
            m.minute.to_string(),
            m.misses.to_string(),
            m.misses_stalled.to_string(),
            m.misses.saturating_sub(m.misses_stalled).to_string(),
            format!("{:.3}", m.rss_mb),
        ])?;
    }
    t.finish()?;
    std::fs::write(out.join("soak.json"), serde_json::to_string_pretty(r)?)?;
    let pts = |f: &dyn Fn(&Sample) -> f64| -> Vec<(f64, f64)> {
        samples.iter().map(|s| (s.t_s / 60.0, f(s))).collect()
    };
    lines(
        &out.join("soak_rss"),
        "soak: the server's resident memory, 8 probes at 1 kHz, recording",
        "minutes",
        "MB",
        &[
            Series {
                name: "RSS".into(),
                points: pts(&|s| s.rss_mb),
            },
            Series {
                name: "peak RSS".into(),
                points: pts(&|s| s.hwm_mb),
            },
            Series {
                name: "anonymous (RssAnon)".into(),
                points: pts(&|s| s.anon_mb),
            },
            Series {
                name: "file-backed (RssFile)".into(),
                points: pts(&|s| s.file_mb),
            },
            Series {
                name: "heap in use".into(),
                points: pts(&|s| s.heap_mb),
            },
        ],
    )?;
    let minute = |f: &dyn Fn(&Minute) -> u64| -> Vec<(f64, f64)> {
        r.per_minute
            .iter()
            .map(|m| (m.minute as f64, f(m) as f64))
            .collect()
    };
    lines(
        &out.join("soak_misses"),
        "soak: deadline misses per minute (of 60,000 ticks)",
        "minute",
        "misses",
        &[
            Series {
                name: "all".into(),
                points: minute(&|m| m.misses),
            },
            Series {
                name: "own (not after a stall)".into(),
                points: minute(&|m| m.misses.saturating_sub(m.misses_stalled)),
            },
        ],
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn samples(seconds: usize, rss: impl Fn(f64, bool) -> f64) -> Vec<Sample> {
        (1..=seconds)
            .map(|t| {
                let t = t as f64;
                // The subscriber is there 4 s of every 10.
                let active = (t as usize % 10) >= 6;
                Sample {
                    t_s: t,
                    rss_mb: rss(t, active),
                    heap_mb: rss(t, false) - 20.0,
                    misses: (t / 10.0) as u64,
                    misses_stalled: (t / 20.0) as u64,
                    subscriber_active: active,
                    ..Default::default()
                }
            })
            .collect()
    }

    #[test]
    fn a_visiting_subscriber_is_not_growth_but_a_steady_climb_is() {
        // Flat apart from 2 MB while the subscriber is there.
        let flat = samples(600, |_, a| 40.0 + if a { 2.0 } else { 0.0 });
        let mut r = SoakReport::default();
        judge_samples(&flat, 600.0, &mut r);
        assert_eq!(r.baseline_s, 60.0);
        assert!(r.rss_growth_pct.abs() < 1e-9, "{}", r.rss_growth_pct);
        assert!(
            (r.rss_peak_growth_pct - 5.0).abs() < 1e-9,
            "{}",
            r.rss_peak_growth_pct
        );
        assert!(r.heap_growth_pct.abs() < 1e-9 && r.heap_mb_baseline == 20.0);
        // 1 MB a minute: from about 41.5 MB (60 to 120 s) to 49.5 MB (last minute).
        let climb = samples(600, |t, _| 40.0 + t / 60.0);
        let mut r = SoakReport::default();
        judge_samples(&climb, 600.0, &mut r);
        assert!(
            (r.rss_mb_end - r.rss_mb_baseline - 8.0).abs() < 0.2,
            "{} -> {}",
            r.rss_mb_baseline,
            r.rss_mb_end
        );
        assert!(r.rss_growth_pct > 15.0, "{}", r.rss_growth_pct);
        // The heap's floor: its least value, at the window's start (21 MB at 60 s,
        // 29 MB at 540 s).
        assert!(
            (r.heap_mb_baseline - 21.0).abs() < 1e-9,
            "{}",
            r.heap_mb_baseline
        );
        assert!((r.heap_mb_end - 29.0).abs() < 1e-9, "{}", r.heap_mb_end);
    }

    #[test]
    fn misses_are_counted_per_minute_from_the_running_totals() {
        let s = samples(180, |_, _| 40.0);
        let mut r = SoakReport::default();
        judge_samples(&s, 180.0, &mut r);
        let per: Vec<(u64, u64)> = r
            .per_minute
            .iter()
            .map(|m| (m.misses, m.misses_stalled))
            .collect();
        // Totals at 60, 120, 180 s: misses 6, 12, 18; after a stall 3, 6, 9.
        assert_eq!(per, vec![(6, 3), (6, 3), (6, 3)]);
        // A short run: start-up is a quarter of it.
        let mut r = SoakReport::default();
        judge_samples(&s[..120], 120.0, &mut r);
        assert_eq!(r.baseline_s, 30.0);
    }

    #[test]
    fn the_peers_samples_are_read_with_their_diagnostics() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.jsonl");
        std::fs::write(&p, "{\"t_s\": 1.5, \"rss_kb\": 40960, \"hwm_kb\": 51200, \"poses_sent\": 8000, \"wrenches_received\": 7990, \"subscriber_active\": 1, \"diagnostics\": {\"deadline_misses\": \"7\", \"deadline_misses_stalled\": \"5\", \"achieved_rate_hz\": \"999.9\"}}\n\n").unwrap();
        let s = read_samples(&p).unwrap();
        assert_eq!(s.len(), 1);
        assert_eq!((s[0].rss_mb, s[0].hwm_mb), (40.0, 50.0));
        assert_eq!((s[0].misses, s[0].misses_stalled), (7, 5));
        assert!(s[0].subscriber_active && s[0].rate_hz == 999.9 && s[0].poses_sent == 8000);
        std::fs::write(&p, "{\"t_s\": 1.5\n").unwrap();
        let e = read_samples(&p).unwrap_err().to_string();
        assert!(e.contains("s.jsonl:1"), "{e}");
    }
}
