//! `palpate replay FILE --publish [--speed X]`: the recorded poses (and `/clock`)
//! published again over ROS 2 at their recorded pace, so a live `palpate serve` (or any
//! node) consumes them as it would the rig's. A rosbag2 log's PoseStamped topics are
//! published on the tools' topics given by `--map /topic=tool`.

use crate::msgs::schema::from_cdr;
use crate::msgs::{Clock, PoseStamped};
use crate::record::read::{scan_file, Item, Stream};
use crate::record::{self, Topic, METADATA_NAME};
use crate::ros::node::{open_node, spin};
use ros2_client::{
    qos::{Durability, History, QosProfile},
    MessageTypeName, Name, Publisher,
};
use std::path::Path;
use std::time::{Duration, Instant};

/// Options of a republication.
#[derive(Debug, Clone)]
pub struct PublishOptions {
    /// Speed factor (2: twice as fast).
    pub speed: f64,
    /// Namespace of the tools' pose topics.
    pub namespace: String,
    /// DDS domain.
    pub domain_id: u16,
    /// Loopback only.
    pub localhost_only: bool,
    /// DDS Security from this enclave ([`crate::ros::security`]).
    pub enclave: Option<crate::ros::security::Enclave>,
    /// Publish `/clock` too.
    pub clock: bool,
    /// Topic to tool, for a log without Palpate metadata.
    pub map: Vec<(String, String)>,
    /// Seconds to wait before the first message, for subscribers to match.
    pub wait: f64,
}

/// What was published.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Published {
    /// Poses.
    pub poses: u64,
    /// Clock messages.
    pub clock: u64,
    /// Wall time (s).
    pub seconds: f64,
    /// Topics published, with the recorded topic each came from.
    pub topics: Vec<(String, String)>,
}

enum Pub {
    Pose(Publisher<PoseStamped>),
    Clock(Publisher<Clock>),
}

/// Publishes the poses of `path` in log-time order at their pace.
pub fn publish(path: &Path, opt: &PublishOptions) -> anyhow::Result<Published> {
    if !(opt.speed.is_finite() && opt.speed > 0.0) {
        anyhow::bail!("--speed {}: must be a positive number", opt.speed);
    }
    // The channels first (one pass, no messages kept), then the routed poses and
    // clock, the only messages kept.
    let (c, _) = scan_file(path)?;
    let pstr = path.display().to_string();
    let ns = if opt.namespace.starts_with('/') {
        opt.namespace.clone()
    } else {
        format!("/{}", opt.namespace)
    };
    // (recorded channel, topic to publish on)
    let mut routes: Vec<(u16, String, bool)> = Vec::new();
    if let Some(meta) = c.metadata(METADATA_NAME) {
        let (rec_ns, names) = record::recorded_topics(meta);
        for k in 0..names.len() {
            let from = record::topic_name(&rec_ns, &names, Topic::Pose(k));
            if let Some(id) = c.channel_id(&from) {
                routes.push((id, record::topic_name(&ns, &names, Topic::Pose(k)), false));
            }
        }
    }
    for (topic, tool) in &opt.map {
        let id = c
            .channel_id(topic)
            .ok_or_else(|| anyhow::anyhow!("{pstr}: --map {topic}={tool}: no such topic"))?;
        let ty = c.type_of(id).replacen("/msg/", "/", 1);
        if ty != "geometry_msgs/PoseStamped" {
            anyhow::bail!(
                "{pstr}: --map {topic}={tool}: '{topic}' is {ty}, not geometry_msgs/PoseStamped"
            );
        }
        routes.retain(|r| r.0 != id);
        routes.push((
            id,
            format!("{}/tool/{tool}/pose", ns.trim_end_matches('/')),
            false,
        ));
    }
    if opt.clock {
        if let Some(id) = c.channel_id("/clock") {
            routes.push((id, "/clock".into(), true));
        }
    }
    if !routes.iter().any(|r| !r.2) {
        anyhow::bail!("{pstr}: no pose topic to publish (a rosbag2 log needs --map /topic=tool)");
    }
    let mut msgs: Vec<record::read::MessageRec> = Vec::new();
    for it in Stream::open(path)? {
        if let Item::Message(m) = it {
            if routes.iter().any(|r| r.0 == m.channel) {
                msgs.push(m);
            }
        }
    }
    let (context, mut node) = open_node(
        opt.domain_id,
        opt.localhost_only,
        opt.enclave.as_ref(),
        &ns,
        "palpate_replay",
    )?;
    // Best effort, as a haptic device publishes; a deep history so that a burst
    // (a faster --speed, a stalled machine) is sent whole rather than overwritten.
    let pose_qos = QosProfile::publisher_default()
        .reliability_best_effort()
        .history(History::KeepLast { depth: 100 })
        .durability(Durability::Volatile);
    let mut pubs: Vec<(u16, Pub)> = Vec::new();
    let mut out = Published::default();
    for (id, topic, is_clock) in &routes {
        let (nsp, base) = topic.rsplit_once('/').unwrap_or(("/", topic.as_str()));
        let nsp = if nsp.is_empty() { "/" } else { nsp };
        let name = Name::new(nsp, base).map_err(|e| anyhow::anyhow!("topic {topic}: {e:?}"))?;
        let p = if *is_clock {
            let t = node
                .create_topic(
                    &name,
                    MessageTypeName::new("rosgraph_msgs", "Clock"),
                    &pose_qos,
                )
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            Pub::Clock(
                node.create_publisher(&t, Some(pose_qos.clone()))
                    .map_err(|e| anyhow::anyhow!("{e:?}"))?,
            )
        } else {
            let t = node
                .create_topic(
                    &name,
                    MessageTypeName::new("geometry_msgs", "PoseStamped"),
                    &pose_qos,
                )
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            Pub::Pose(
                node.create_publisher(&t, Some(pose_qos.clone()))
                    .map_err(|e| anyhow::anyhow!("{e:?}"))?,
            )
        };
        out.topics
            .push((topic.clone(), c.channels[id].topic.clone()));
        pubs.push((*id, p));
    }
    let rt = spin(&mut node)?;
    std::thread::sleep(Duration::from_secs_f64(opt.wait.max(0.0)));
    msgs.sort_by_key(|m| m.log_time);
    let t0 = msgs.first().map(|m| m.log_time).unwrap_or(0);
    let start = Instant::now();
    for m in msgs {
        let due = Duration::from_secs_f64((m.log_time - t0) as f64 * 1e-9 / opt.speed);
        let now = start.elapsed();
        if due > now {
            std::thread::sleep(due - now);
        }
        let Some((_, p)) = pubs.iter().find(|(id, _)| *id == m.channel) else {
            continue;
        };
        match p {
            Pub::Pose(p) => {
                let msg: PoseStamped = from_cdr(&m.data)
                    .map_err(|e| anyhow::anyhow!("{pstr}: pose at log time {}: {e}", m.log_time))?;
                let _ = p.publish(msg);
                out.poses += 1;
            }
            Pub::Clock(p) => {
                let msg: Clock = from_cdr(&m.data).map_err(|e| {
                    anyhow::anyhow!("{pstr}: clock at log time {}: {e}", m.log_time)
                })?;
                let _ = p.publish(msg);
                out.clock += 1;
            }
        }
    }
    out.seconds = start.elapsed().as_secs_f64();
    // Let the last messages leave before the participant goes.
    std::thread::sleep(Duration::from_millis(200));
    drop(pubs);
    drop(node);
    rt.shutdown_timeout(Duration::from_millis(200));
    drop(context);
    Ok(out)
}
