//! `palpate replay`: a recording verified bit for bit, a rosbag2 log driving a
//! scene, or the recorded poses republished over ROS 2 ([`palpate::replay`]).

use std::path::PathBuf;

/// The arguments of `palpate replay`.
#[derive(clap::Args)]
pub struct ReplayArgs {
    /// The MCAP file.
    pub file: PathBuf,
    /// Compare every recorded output with the replayed one; exit 1 at the first
    /// divergence, naming tick, topic and field.
    #[arg(long)]
    pub verify: bool,
    /// Change a scene key before replaying (`solver.substeps=2`; repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Scene to drive with a log that has none (a rosbag2 recording).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Tie a PoseStamped topic of the log to a tool (`/phantom/pose=probe`; repeatable).
    #[arg(long, value_name = "TOPIC=TOOL")]
    pub map: Vec<String>,
    /// Loop rate for a log without Palpate metadata (Hz).
    #[arg(long)]
    pub rate: Option<f64>,
    /// Write the replay of a rosbag2 log as a Palpate recording.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Leave the viewer topics (surface marker coloured by displacement, tool
    /// markers with contact points and force arrows, /tf) out of the recording.
    #[arg(long)]
    pub no_viewer_topics: bool,
    /// Publish the recorded poses (and /clock) over ROS 2 instead, at their pace.
    #[arg(long)]
    pub publish: bool,
    /// With --publish: speed factor.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// With --publish: namespace of the tools' pose topics.
    #[arg(long, default_value = "/palpate")]
    pub namespace: String,
    /// With --publish: leave out /clock.
    #[arg(long)]
    pub no_clock: bool,
    /// With --publish: seconds to wait for subscribers before the first message.
    #[arg(long, default_value_t = 1.0)]
    pub wait: f64,
    /// With --publish: open DDS to the LAN (default: loopback only).
    #[arg(long)]
    pub lan: bool,
    /// With --publish: secure DDS (authentication, access control, encryption) with the SROS2
    /// enclave in DIR (identity_ca.cert.pem, cert.pem, key.pem,
    /// permissions_ca.cert.pem, governance.p7s, permissions.p7s). Without it,
    /// ROS_SECURITY_ENABLE=true, ROS_SECURITY_KEYSTORE and
    /// ROS_SECURITY_ENCLAVE_OVERRIDE choose one as rcl does.
    #[arg(long, value_name = "DIR")]
    pub security_enclave: Option<PathBuf>,
    /// Write the JSON report here (it is also printed).
    #[arg(long)]
    pub report: Option<PathBuf>,
}

/// Runs `palpate replay`.
pub fn run(a: ReplayArgs) -> anyhow::Result<()> {
    let ReplayArgs {
        file,
        verify,
        set,
        scene,
        map,
        rate,
        record,
        no_viewer_topics,
        publish,
        speed,
        namespace,
        no_clock,
        wait,
        lan,
        security_enclave,
        report,
    } = a;
    let map = map
        .iter()
        .map(|m| {
            m.split_once('=')
                .map(|(t, k)| (t.to_string(), k.to_string()))
                .ok_or_else(|| anyhow::anyhow!("--map {m}: expected /topic=tool"))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    if security_enclave.is_some() && !publish {
        anyhow::bail!(
            "--security-enclave secures the DDS of --publish; a replay without it uses no DDS"
        );
    }
    let text = if publish {
        let base = palpate::ros::node::ServeOptions::from_env(
            file.clone(),
            1000.0,
            namespace.clone(),
            lan,
            security_enclave.as_deref(),
        )?;
        let opt = palpate::replay::publish::PublishOptions {
            speed,
            namespace,
            domain_id: base.domain_id,
            localhost_only: base.localhost_only,
            enclave: base.enclave,
            clock: !no_clock,
            map,
            wait,
        };
        let r = palpate::replay::publish::publish(&file, &opt)?;
        serde_json::to_string_pretty(&r)?
    } else {
        let opt = palpate::replay::ReplayOptions {
            verify,
            overrides: set,
            scene,
            map,
            rate,
            record,
            no_viewer_topics,
        };
        let r = palpate::replay::replay(&file, &opt)?;
        if let Some(b) = &r.other_build {
            eprintln!("palpate: warning: {b}; outputs may differ in their last bits");
        }
        let text = serde_json::to_string_pretty(&r)?;
        if let Some(d) = &r.divergence {
            super::write_report(report.as_deref(), &text)?;
            outln!("{text}");
            anyhow::bail!("replay diverges from the recording at {d}");
        }
        if verify {
            eprintln!(
                "palpate: replay matches the recording bit for bit: {} ticks, {} outputs compared",
                r.ticks, r.compared
            );
        }
        text
    };
    super::write_report(report.as_deref(), &text)?;
    outln!("{text}");
    Ok(())
}
