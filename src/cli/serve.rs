//! `palpate serve`: the ROS 2 node ([`palpate::ros::node`]) from its command line,
//! its loop statistics printed at exit.

use std::path::PathBuf;

/// The arguments of `palpate serve`.
#[derive(clap::Args)]
pub struct ServeArgs {
    /// Scene file (YAML). Tools with a trajectory are scripted; the others take
    /// their poses from `<namespace>/tool/<name>/pose`.
    #[arg(long)]
    pub scene: PathBuf,
    /// Loop rate (Hz); one step of the scene per tick.
    #[arg(long, default_value_t = 1000.0)]
    pub rate: f64,
    /// Namespace of the node and its topics.
    #[arg(long, default_value = "/palpate")]
    pub namespace: String,
    /// Open DDS to the LAN (default: loopback only; also ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET).
    #[arg(long)]
    pub lan: bool,
    /// Secure DDS (authentication, access control, encryption) with the SROS2
    /// enclave in DIR (identity_ca.cert.pem, cert.pem, key.pem,
    /// permissions_ca.cert.pem, governance.p7s, permissions.p7s). Without it,
    /// ROS_SECURITY_ENABLE=true, ROS_SECURITY_KEYSTORE and
    /// ROS_SECURITY_ENCLAVE_OVERRIDE choose one as rcl does.
    #[arg(long, value_name = "DIR")]
    pub security_enclave: Option<PathBuf>,
    /// Stop after this many seconds.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Write the loop statistics (JSON) here at exit.
    #[arg(long)]
    pub stats: Option<PathBuf>,
    /// Rate of mesh/state, mesh/marker and contacts (Hz).
    #[arg(long, default_value_t = 60.0)]
    pub mesh_rate: f64,
    /// Answer each streamed tool's poses from a haptic thread, each as it arrives,
    /// from the local model of the last step (refreshed at least at this rate,
    /// 1000 to 4000 Hz), instead of once a tick. As root (or with CAP_SYS_NICE) the
    /// thread has real-time priority above the loop's, and the loop sleeps to its
    /// deadlines instead of spinning before them.
    #[arg(long)]
    pub haptic_rate: Option<f64>,
    /// Start a tick's step as soon as a streamed pose arrives in its period
    /// (its window opens at the last deadline), instead of at the deadline: the
    /// pose waits microseconds, not half a period on average; still one step a
    /// period.
    #[arg(long)]
    pub step_on_pose: bool,
    /// Service request/reply mapping: cyclone (rmw_cyclonedds), enhanced (Fast DDS) or basic.
    #[arg(long, default_value = "cyclone")]
    pub service_mapping: String,
    /// Record the session to this MCAP file (poses in, loop events, wrenches,
    /// mesh, contacts, diagnostics, /clock, the viewer topics; the scene attached).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Leave the viewer topics (surface marker coloured by displacement, tool
    /// markers with contact points and force arrows, /tf) out of the recording.
    #[arg(long)]
    pub no_viewer_topics: bool,
    /// Change a scene key before serving (`solver.threads=2`; repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Serve the viewer channels (surface marker, tool markers, /tf, wrenches,
    /// contacts, mesh state and topology, diagnostics) to Foxglove over WebSocket
    /// (Foxglove's protocol, ROS 2 types in CDR), so Foxglove shows the session
    /// live without a ROS install: open ws://ADDR in Foxglove's "Open
    /// connection". ADDR is HOST:PORT or a port; without it 127.0.0.1:8765
    /// (loopback only; 0.0.0.0:8765 opens it to the network).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = palpate::live::DEFAULT_ADDR)]
    pub foxglove: Option<String>,
}

/// Runs `palpate serve`.
pub fn run(a: ServeArgs) -> anyhow::Result<()> {
    let ServeArgs {
        scene,
        rate,
        namespace,
        lan,
        security_enclave,
        duration,
        stats,
        mesh_rate,
        haptic_rate,
        step_on_pose,
        service_mapping,
        record,
        no_viewer_topics,
        set,
        foxglove,
    } = a;
    let mut opt = palpate::ros::node::ServeOptions::from_env(
        scene,
        rate,
        namespace,
        lan,
        security_enclave.as_deref(),
    )?;
    opt.foxglove = foxglove
        .as_deref()
        .map(palpate::live::parse_addr)
        .transpose()?;
    opt.duration = duration;
    opt.record = record;
    opt.no_viewer_topics = no_viewer_topics;
    opt.overrides = set;
    opt.mesh_rate = mesh_rate;
    opt.haptic_rate = haptic_rate;
    opt.step_on_pose = step_on_pose;
    opt.service_mapping = match service_mapping.as_str() {
        "cyclone" => ros2_client::ServiceMapping::Cyclone,
        "enhanced" => ros2_client::ServiceMapping::Enhanced,
        "basic" => ros2_client::ServiceMapping::Basic,
        m => anyhow::bail!("--service-mapping {m}: expected cyclone, enhanced or basic"),
    };
    let st = palpate::ros::node::serve(&opt)?;
    let text = serde_json::to_string_pretty(&st)?;
    super::write_report(stats.as_deref(), &text)?;
    outln!("{text}");
    Ok(())
}
