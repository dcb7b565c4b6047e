//! `palpate bench latency`: the pose-to-wrench round trip through DDS, with the
//! server's stages (`latency.csv`).
//!
//! In one process, on the loopback interface only and a domain of its own (the
//! environment's `ROS_DOMAIN_ID` plus 100, at most 232), six runs of `seconds`:
//! 1. **echo** and **echo_4k**: a bare DDS echo (a node that answers each
//!    `PoseStamped` with a `WrenchStamped` of the same stamp as soon as it takes
//!    it), for scale, with poses at 1 and at 4 kHz;
//! 2. **loop**: `palpate serve` on box_rig at 1 kHz, poses at 1 kHz;
//! 3. **loop_step_on_pose**: the same with `--step-on-pose` (the tick starts when
//!    the pose arrives);
//! 4. **haptic_1k**: the same as 2 with `--haptic-rate 1000` (each pose answered
//!    by the haptic thread from the loop's last local model), poses at 1 kHz;
//! 5. **haptic**: the same with `--haptic-rate 4000`, poses at 4 kHz.
//!
//! A client node streams the poses (each with its own stamp, above the block then
//! 2 mm in) and times each wrench that comes back with a stamp it sent. It sleeps
//! between poses and takes the wrenches in a task woken by each, as a rig's node
//! would (its own wake-up is in every round trip, as a rig's is). It used to spin a
//! core waiting for them, which on a 2-core machine takes one of the two CPUs from
//! the server and the DDS threads it measures. For the
//! server runs the stages inside it come from its [`LoopStats`]: pose arrival to
//! the tick that takes it, the step, the hand-off to the publisher thread and the
//! DDS publish call (loop), or arrival to the haptic thread's publish (haptic).
//! All six share the machine with whatever else runs on it: the numbers are
//! this machine's at that time, the echo the yardstick. `latency_tail.svg` (and
//! `.png`) draws each run's tail: the share of answers slower than a round trip.

use super::plot::{loglog, Series};
use super::table::Table;
use crate::msgs::{Header, Point, Pose, PoseStamped, Quaternion, Time, WrenchStamped};
use crate::ros::node::{open_node, serve, spin, LoopStats, ServeOptions};
use ros2_client::qos::{Durability, History, QosProfile};
use ros2_client::{MessageTypeName, Name};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// One row of `latency.csv`.
#[derive(Debug, Clone, Default)]
pub struct LatencyRow {
    /// echo, loop or haptic.
    pub run: &'static str,
    /// Poses sent.
    pub sent: usize,
    /// Wrenches received with a stamp sent.
    pub answered: usize,
    /// Round trip median (ms).
    pub rtt_median_ms: f64,
    /// Round trip p99 (ms).
    pub rtt_p99_ms: f64,
    /// The server's statistics (none for the echo).
    pub server: Option<LoopStats>,
    /// Every round trip timed (ms), sorted.
    pub rtt_ms: Vec<f64>,
}

fn qos() -> QosProfile {
    QosProfile::subscription_default()
        .reliability_best_effort()
        .history(History::KeepLast { depth: 1000 })
        .durability(Durability::Volatile)
}

/// The stamp of the client's `k`-th pose: 3000 s plus `k` microseconds.
fn stamp_of(k: u64) -> Time {
    Time {
        sec: 3000 + (k / 1_000_000) as i32,
        nanosec: (k % 1_000_000) as u32 * 1000,
    }
}

/// The pose whose stamp [`stamp_of`] made (none for a stamp it cannot make).
fn pose_of(t: Time) -> Option<u64> {
    let sec = u64::try_from(t.sec.checked_sub(3000)?).ok()?;
    (t.nanosec.is_multiple_of(1000) && t.nanosec < 1_000_000_000)
        .then(|| sec * 1_000_000 + (t.nanosec / 1000) as u64)
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Streams poses at `rate` for `seconds` on `ns`'s `tool/probe/pose` and times the
/// wrenches on `tool/probe/wrench`.
fn client(domain: u16, ns: &str, rate: f64, seconds: f64) -> anyhow::Result<(usize, Vec<f64>)> {
    let (_ctx, mut node) = open_node(domain, true, None, "/palpate_bench", "latency_client")?;
    let tns = format!("{ns}/tool/probe");
    let name = |b: &str| Name::new(&tns, b).map_err(|e| anyhow::anyhow!("{e:?}"));
    let pt = node
        .create_topic(
            &name("pose")?,
            MessageTypeName::new("geometry_msgs", "PoseStamped"),
            &qos(),
        )
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let wt = node
        .create_topic(
            &name("wrench")?,
            MessageTypeName::new("geometry_msgs", "WrenchStamped"),
            &qos(),
        )
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let publisher = node
        .create_publisher::<PoseStamped>(&pt, Some(qos()))
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let sub = node
        .create_subscription::<WrenchStamped>(&wt, Some(qos()))
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let rt = spin(&mut node)?;
    let pose = |k: u64, z: f64| PoseStamped {
        header: Header {
            stamp: stamp_of(k),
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
    };
    // Discovery: poses above the block until a wrench comes back (10 s at most).
    let t0 = Instant::now();
    let mut k = 0u64;
    let mut found = false;
    while t0.elapsed() < Duration::from_secs(10) && !found {
        let _ = publisher.publish(pose(k, 0.028));
        k += 1;
        std::thread::sleep(Duration::from_millis(2));
        while let Ok(Some(_)) = sub.take() {
            found = true;
        }
    }
    if !found {
        anyhow::bail!(
            "no wrench came back on {tns}/wrench within 10 s (discovery on loopback failed)"
        );
    }
    std::thread::sleep(Duration::from_millis(200));
    while let Ok(Some(_)) = sub.take() {}
    // The measured poses: pose i carries stamp `k0 + i`; its send time (ns since
    // `start`, 0 until sent) is `sent[i]`. The receiver is a task on the client's
    // runtime woken by each wrench, as a rig's subscriber would be; the sender
    // sleeps between poses. Neither spins: on a small machine a spinning client
    // takes a core from the server it measures.
    let n = (seconds * rate) as u64;
    let k0 = k;
    let sent: Arc<Vec<AtomicU64>> = Arc::new((0..n).map(|_| AtomicU64::new(0)).collect());
    let start = Instant::now();
    let (rtt_tx, rtt_rx) = std::sync::mpsc::channel::<f64>();
    let receiver = {
        let sent = sent.clone();
        rt.spawn(async move {
            use futures::StreamExt;
            let mut stream = std::pin::pin!(sub.async_stream());
            while let Some(r) = stream.next().await {
                let now = start.elapsed().as_nanos() as u64;
                let Ok((w, _)) = r else { continue };
                let Some(i) = pose_of(w.header.stamp)
                    .and_then(|k| k.checked_sub(k0))
                    .filter(|&i| i < n)
                else {
                    continue;
                };
                // Taken once: a duplicate answer is not timed again.
                let at = sent[i as usize].swap(u64::MAX, Ordering::Relaxed);
                if at != 0 && at != u64::MAX {
                    let _ = rtt_tx.send(now.saturating_sub(at) as f64 * 1e-6);
                }
            }
        })
    };
    let period = Duration::from_secs_f64(1.0 / rate);
    for i in 0..n {
        let next = start + period * i as u32;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
        let t = i as f64 / rate;
        let z = 0.028 - 0.002 * (t / 1.0).min(1.0);
        let m = pose(k, z);
        sent[i as usize].store(start.elapsed().as_nanos().max(1) as u64, Ordering::Relaxed);
        let _ = publisher.publish(m);
        k += 1;
    }
    std::thread::sleep(Duration::from_millis(300));
    receiver.abort();
    let rtt: Vec<f64> = rtt_rx.try_iter().collect();
    drop(node);
    rt.shutdown_timeout(Duration::from_millis(200));
    Ok((n as usize, rtt))
}

/// The bare echo on `ns` until `stop`.
fn echo(domain: u16, ns: &str, stop: Arc<AtomicBool>) -> anyhow::Result<()> {
    let (_ctx, mut node) = open_node(domain, true, None, ns, "echo")?;
    let tns = format!("{ns}/tool/probe");
    let name = |b: &str| Name::new(&tns, b).map_err(|e| anyhow::anyhow!("{e:?}"));
    let pt = node
        .create_topic(
            &name("pose")?,
            MessageTypeName::new("geometry_msgs", "PoseStamped"),
            &qos(),
        )
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let wt = node
        .create_topic(
            &name("wrench")?,
            MessageTypeName::new("geometry_msgs", "WrenchStamped"),
            &qos(),
        )
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let sub = node
        .create_subscription::<PoseStamped>(&pt, Some(qos()))
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let publisher = node
        .create_publisher::<WrenchStamped>(&wt, Some(qos()))
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let rt = spin(&mut node)?;
    // Each pose answered as soon as the task is woken by it (no polling).
    rt.spawn(async move {
        use futures::StreamExt;
        let mut stream = std::pin::pin!(sub.async_stream());
        while let Some(r) = stream.next().await {
            if let Ok((p, _)) = r {
                let _ = publisher.publish(WrenchStamped {
                    header: p.header,
                    ..Default::default()
                });
            }
        }
    });
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(5));
    }
    drop(node);
    rt.shutdown_timeout(Duration::from_millis(200));
    Ok(())
}

/// The six runs (see the module docs), `seconds` each.
pub fn run_all(root: &Path, out: &Path, seconds: f64) -> anyhow::Result<Vec<LatencyRow>> {
    let domain = super::domain();
    let mut rows = Vec::new();
    // 1. The bare echo, at the loop's rate and at the haptic thread's.
    for (run, rate) in [("echo", 1000.0), ("echo_4k", 4000.0)] {
        let stop = Arc::new(AtomicBool::new(false));
        let s2 = stop.clone();
        let h = std::thread::spawn(move || echo(domain, "/bench_echo", s2));
        let r = client(domain, "/bench_echo", rate, seconds);
        stop.store(true, Ordering::SeqCst);
        let _ = h.join();
        let (sent, mut rtt) = r?;
        rtt.sort_by(f64::total_cmp);
        rows.push(LatencyRow {
            run,
            sent,
            answered: rtt.len(),
            rtt_median_ms: quantile(&rtt, 0.5),
            rtt_p99_ms: quantile(&rtt, 0.99),
            server: None,
            rtt_ms: rtt,
        });
    }
    // 2 and 3. The server, per tick and with the haptic thread.
    for (run, haptic, rate, step_on_pose) in [
        ("loop", None, 1000.0, false),
        ("loop_step_on_pose", None, 1000.0, true),
        ("haptic_1k", Some(1000.0), 1000.0, false),
        ("haptic", Some(4000.0), 4000.0, false),
    ] {
        let opt = ServeOptions {
            scene: root.join("launch_configs/scenes/box_rig.yaml"),
            rate: 1000.0,
            namespace: "/bench_palpate".into(),
            domain_id: domain,
            localhost_only: true,
            enclave: None,
            duration: Some(seconds + 4.0),
            mesh_rate: 60.0,
            service_mapping: ros2_client::ServiceMapping::Cyclone,
            record: None,
            overrides: Vec::new(),
            haptic_rate: haptic,
            step_on_pose,
            no_viewer_topics: false,
            foxglove: None,
        };
        let h = std::thread::spawn(move || serve(&opt));
        let r = client(domain, "/bench_palpate", rate, seconds);
        let stats = h
            .join()
            .map_err(|_| anyhow::anyhow!("the server thread panicked"))??;
        let (sent, mut rtt) = r?;
        rtt.sort_by(f64::total_cmp);
        rows.push(LatencyRow {
            run,
            sent,
            answered: rtt.len(),
            rtt_median_ms: quantile(&rtt, 0.5),
            rtt_p99_ms: quantile(&rtt, 0.99),
            server: Some(stats),
            rtt_ms: rtt,
        });
    }
    let mut w = Table::create(
        &out.join("latency.csv"),
        "run,poses_sent,answered,rtt_median_ms,rtt_p99_ms,wait_us_median,wait_us_p99,step_us_median,step_us_p99,handoff_us_median,handoff_us_p99,publish_us_median,publish_us_p99,haptic_us_median,haptic_us_p99,loop_rate_hz,deadline_misses",
    )?;
    for r in &rows {
        let s = r.server.clone().unwrap_or_default();
        w.row([
            r.run.to_string(),
            r.sent.to_string(),
            r.answered.to_string(),
            format!("{:.3}", r.rtt_median_ms),
            format!("{:.3}", r.rtt_p99_ms),
            format!("{:.1}", s.stage_wait_us_median),
            format!("{:.1}", s.stage_wait_us_p99),
            format!("{:.1}", s.step_us_median),
            format!("{:.1}", s.step_us_p99),
            format!("{:.1}", s.stage_handoff_us_median),
            format!("{:.1}", s.stage_handoff_us_p99),
            format!("{:.1}", s.stage_publish_us_median),
            format!("{:.1}", s.stage_publish_us_p99),
            format!("{:.1}", s.stage_haptic_us_median),
            format!("{:.1}", s.stage_haptic_us_p99),
            format!("{:.1}", s.achieved_rate),
            s.deadline_misses.to_string(),
        ])?;
    }
    w.finish()?;
    let series: Vec<Series> = rows
        .iter()
        .map(|r| Series {
            name: r.run.to_string(),
            points: tail_points(&r.rtt_ms),
        })
        .collect();
    loglog(
        &out.join("latency_tail"),
        "pose to wrench over loopback DDS, box_rig: the tail",
        "round trip (ms)",
        "share of answers slower",
        &series,
    )?;
    Ok(rows)
}

/// The tail of sorted round trips as `(x, share of answers above x)`, at most about
/// 200 points spaced evenly in the logarithm of the share (from 1 down to 1/n).
fn tail_points(sorted: &[f64]) -> Vec<(f64, f64)> {
    let n = sorted.len();
    if n == 0 {
        return Vec::new();
    }
    let mut pts: Vec<(f64, f64)> = Vec::new();
    let mut last = usize::MAX;
    for j in 0..=200 {
        // Share above from 1 to 1/n, evenly in its logarithm.
        let share = (n as f64).powf(-(j as f64) / 200.0);
        let i = ((1.0 - share) * n as f64).floor() as usize;
        let i = i.min(n - 1);
        if i != last {
            pts.push((sorted[i], (n - i) as f64 / n as f64));
            last = i;
        }
    }
    pts
}

#[cfg(test)]
mod tests {
    use super::{pose_of, stamp_of, tail_points};

    #[test]
    fn a_poses_stamp_gives_back_its_number() {
        for k in [0, 1, 999_999, 1_000_000, 123_456_789] {
            assert_eq!(pose_of(stamp_of(k)), Some(k));
        }
        let t = |sec, nanosec| crate::msgs::Time { sec, nanosec };
        assert_eq!(pose_of(t(2999, 0)), None);
        assert_eq!(pose_of(t(3000, 1)), None);
    }

    #[test]
    fn the_tail_runs_from_every_answer_to_the_slowest() {
        let rtt: Vec<f64> = (1..=10_000).map(|i| i as f64 * 1e-3).collect();
        let pts = tail_points(&rtt);
        assert!(pts.len() > 100 && pts.len() <= 201, "{} points", pts.len());
        assert_eq!(pts[0], (rtt[0], 1.0));
        assert_eq!(*pts.last().unwrap(), (rtt[9_999], 1e-4));
        for w in pts.windows(2) {
            assert!(w[1].0 > w[0].0 && w[1].1 < w[0].1, "{w:?}");
        }
        // The p99: one answer in a hundred slower than 9.9 ms (index 9,900).
        let p99 = pts.iter().find(|p| p.1 <= 0.01).unwrap();
        assert!((p99.0 - 9.901).abs() < 0.05, "{p99:?}");
        assert!(tail_points(&[]).is_empty());
        assert_eq!(tail_points(&[2.0]), vec![(2.0, 1.0)]);
    }
}
