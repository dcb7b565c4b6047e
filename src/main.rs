//! `palpate`: the command-line front end. See `palpate --help` and the README.

use anyhow::Context;
use clap::{Parser, Subcommand};
use palpate::app::simulate::{self, SimulateOptions};
use std::io::IsTerminal;
use std::path::PathBuf;

/// Writes to stdout. A reader that goes away (`palpate mesh info F | head -1`) ends
/// the command quietly with exit status 0: it asked for no more, which is not an error.
/// Rust ignores SIGPIPE, so the write returns `BrokenPipe` instead of killing the
/// process; `println!` would panic on it (exit 101). The log and the server's status
/// lines go to stderr through `palpate::console`, which never fails and never blocks,
/// so `serve` keeps running when its reader goes away or stops reading.
fn write_stdout(args: std::fmt::Arguments) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    if let Err(e) = out.write_fmt(args).and_then(|()| out.flush()) {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(0);
        }
        eprintln!("error: writing to stdout: {e}");
        std::process::exit(1);
    }
}

/// `print!` through [`write_stdout`].
macro_rules! out {
    ($($t:tt)*) => { $crate::write_stdout(format_args!($($t)*)) };
}

/// `println!` through [`write_stdout`].
macro_rules! outln {
    ($($t:tt)*) => { $crate::write_stdout(format_args!("{}\n", format_args!($($t)*))) };
}

/// The commands with most to say: `bench` and `mesh`, one file each.
mod cli;

#[derive(Parser)]
#[command(
    name = "palpate",
    version,
    about = "Real-time soft-tissue simulation: per-tetrahedron FEM (stable Neo-Hookean, corotated) or the seed's nonlinear mass-spring, position constraints, tool contact and haptic forces"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a scene headless and report.
    Simulate {
        /// Scene file (YAML).
        #[arg(long)]
        scene: PathBuf,
        /// Steps to run.
        #[arg(long, default_value_t = 1000)]
        steps: u64,
        /// Write the JSON report here (it is also printed).
        #[arg(long)]
        report: Option<PathBuf>,
        /// Write the tool force time series (t, fx, fy, fz, tx, ty, tz, depth, tool).
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Write a .vtu frame every K steps (displacement, velocity, stress for the
        /// FEM materials), listed in DIR/session.pvd for ParaView.
        #[arg(long, value_name = "K", default_value_t = 0)]
        vtu_every: u64,
        /// Folder for the .vtu frames.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Record the run to this MCAP file (replay it with `palpate replay FILE --verify`).
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<PathBuf>,
        /// Leave the viewer topics (surface marker coloured by displacement, tool
        /// markers with contact points and force arrows, /tf) out of the recording.
        #[arg(long)]
        no_viewer_topics: bool,
        /// Change a scene key before running (`solver.threads=2`; repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
    /// Run the ROS 2 node: tool poses in, wrenches out, at a fixed rate.
    Serve {
        /// Scene file (YAML). Tools with a trajectory are scripted; the others take
        /// their poses from `<namespace>/tool/<name>/pose`.
        #[arg(long)]
        scene: PathBuf,
        /// Loop rate (Hz); one step of the scene per tick.
        #[arg(long, default_value_t = 1000.0)]
        rate: f64,
        /// Namespace of the node and its topics.
        #[arg(long, default_value = "/palpate")]
        namespace: String,
        /// Open DDS to the LAN (default: loopback only; also ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET).
        #[arg(long)]
        lan: bool,
        /// Secure DDS (authentication, access control, encryption) with the SROS2
        /// enclave in DIR (identity_ca.cert.pem, cert.pem, key.pem,
        /// permissions_ca.cert.pem, governance.p7s, permissions.p7s). Without it,
        /// ROS_SECURITY_ENABLE=true, ROS_SECURITY_KEYSTORE and
        /// ROS_SECURITY_ENCLAVE_OVERRIDE choose one as rcl does.
        #[arg(long, value_name = "DIR")]
        security_enclave: Option<PathBuf>,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
        /// Write the loop statistics (JSON) here at exit.
        #[arg(long)]
        stats: Option<PathBuf>,
        /// Rate of mesh/state, mesh/marker and contacts (Hz).
        #[arg(long, default_value_t = 60.0)]
        mesh_rate: f64,
        /// Answer each streamed tool's poses from a haptic thread, each as it arrives,
        /// from the local model of the last step (refreshed at least at this rate,
        /// 1000 to 4000 Hz), instead of once a tick.
        #[arg(long)]
        haptic_rate: Option<f64>,
        /// Start a tick's step as soon as a streamed pose arrives in its period
        /// (its window opens at the last deadline), instead of at the deadline: the
        /// pose waits microseconds, not half a period on average; still one step a
        /// period.
        #[arg(long)]
        step_on_pose: bool,
        /// Service request/reply mapping: cyclone (rmw_cyclonedds), enhanced (Fast DDS) or basic.
        #[arg(long, default_value = "cyclone")]
        service_mapping: String,
        /// Record the session to this MCAP file (poses in, loop events, wrenches,
        /// mesh, contacts, diagnostics, /clock, the viewer topics; the scene attached).
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<PathBuf>,
        /// Leave the viewer topics (surface marker coloured by displacement, tool
        /// markers with contact points and force arrows, /tf) out of the recording.
        #[arg(long)]
        no_viewer_topics: bool,
        /// Change a scene key before serving (`solver.threads=2`; repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Serve the viewer channels (surface marker, tool markers, /tf, wrenches,
        /// contacts, mesh state and topology, diagnostics) to Foxglove over WebSocket
        /// (Foxglove's protocol, ROS 2 types in CDR), so Foxglove shows the session
        /// live without a ROS install: open ws://ADDR in Foxglove's "Open
        /// connection". ADDR is HOST:PORT or a port; without it 127.0.0.1:8765
        /// (loopback only; 0.0.0.0:8765 opens it to the network).
        #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = palpate::live::DEFAULT_ADDR)]
        foxglove: Option<String>,
    },
    /// Replay a recording: verify it bit for bit, republish its poses over ROS 2, or
    /// drive a scene with the PoseStamped topics of a rosbag2 log.
    Replay {
        /// The MCAP file.
        file: PathBuf,
        /// Compare every recorded output with the replayed one; exit 1 at the first
        /// divergence, naming tick, topic and field.
        #[arg(long)]
        verify: bool,
        /// Change a scene key before replaying (`solver.substeps=2`; repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Scene to drive with a log that has none (a rosbag2 recording).
        #[arg(long)]
        scene: Option<PathBuf>,
        /// Tie a PoseStamped topic of the log to a tool (`/phantom/pose=probe`; repeatable).
        #[arg(long, value_name = "TOPIC=TOOL")]
        map: Vec<String>,
        /// Loop rate for a log without Palpate metadata (Hz).
        #[arg(long)]
        rate: Option<f64>,
        /// Write the replay of a rosbag2 log as a Palpate recording.
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<PathBuf>,
        /// Leave the viewer topics (surface marker coloured by displacement, tool
        /// markers with contact points and force arrows, /tf) out of the recording.
        #[arg(long)]
        no_viewer_topics: bool,
        /// Publish the recorded poses (and /clock) over ROS 2 instead, at their pace.
        #[arg(long)]
        publish: bool,
        /// With --publish: speed factor.
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// With --publish: namespace of the tools' pose topics.
        #[arg(long, default_value = "/palpate")]
        namespace: String,
        /// With --publish: leave out /clock.
        #[arg(long)]
        no_clock: bool,
        /// With --publish: seconds to wait for subscribers before the first message.
        #[arg(long, default_value_t = 1.0)]
        wait: f64,
        /// With --publish: open DDS to the LAN (default: loopback only).
        #[arg(long)]
        lan: bool,
        /// With --publish: secure DDS (authentication, access control, encryption) with the SROS2
        /// enclave in DIR (identity_ca.cert.pem, cert.pem, key.pem,
        /// permissions_ca.cert.pem, governance.p7s, permissions.p7s). Without it,
        /// ROS_SECURITY_ENABLE=true, ROS_SECURITY_KEYSTORE and
        /// ROS_SECURITY_ENCLAVE_OVERRIDE choose one as rcl does.
        #[arg(long, value_name = "DIR")]
        security_enclave: Option<PathBuf>,
        /// Write the JSON report here (it is also printed).
        #[arg(long)]
        report: Option<PathBuf>,
    },
    /// Draw one recorded frame as a PNG picture: the surface coloured by
    /// displacement, the tools, where they touch, the force arrows (from the
    /// recording's viewer topics).
    Render {
        /// The MCAP file (a Palpate recording with its viewer topics).
        file: PathBuf,
        /// The PNG file to write.
        #[arg(long)]
        out: PathBuf,
        /// The recorded tick to draw (default: the last one with a mesh state).
        #[arg(long)]
        tick: Option<u64>,
        /// Picture size, WIDTHxHEIGHT pixels.
        #[arg(long, default_value = "1200x800")]
        size: String,
        /// Camera azimuth about the vertical z axis (degrees from +x).
        #[arg(long, default_value_t = -60.0, allow_hyphen_values = true)]
        azimuth: f64,
        /// Camera elevation (degrees).
        #[arg(long, default_value_t = 30.0, allow_hyphen_values = true)]
        elevation: f64,
    },
    /// MCAP tools.
    Mcap {
        #[command(subcommand)]
        cmd: McapCmd,
    },
    /// The bench harness: accuracy against run time, model error, the press against FEM, stability map, speed sweep, cost of recording, haptic rendering, latency over DDS, the soak.
    Bench {
        /// soak (the server on box_8_probes for --minutes, eight probes streamed at 1 kHz by independent Cyclone DDS peers from Python's cyclonedds package, services called, a subscriber coming and going, recording on: memory and misses per minute, then the recording verified by replay), haptic (direct rendering against virtual coupling: a simulated hand and device, delays 0 to 5 ms), latency (pose to wrench over DDS on loopback: a bare echo, the loop, the loop stepping on each pose, the haptic thread, with the server's stages), accuracy (with the model error), model (the model error alone: every material and integrator against linear FEM and converged Neo-Hookean), press (the ball's force against depth on refined meshes: mesh against model), stability, speed or record
        kind: String,
        /// Output folder for CSV and plots.
        #[arg(long, default_value = "bench-out")]
        out: PathBuf,
        /// One small point of each (checks the harness; seconds).
        #[arg(long)]
        quick: bool,
        /// `model` and `accuracy`: run only this case of the model error (block_six,
        /// block_five, block_gmsh, block_press, block_compress, organ_sag, organ_press,
        /// cantilever;
        /// repeatable).
        #[arg(long = "case")]
        cases: Vec<String>,
        /// `press`: also the meshes up to this many times finer than the bundled one
        /// (1 to 3; each finer reference takes minutes a depth).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=3))]
        refine: u32,
        /// `soak`: how long the server runs under its peers (minutes; with --quick
        /// half a minute).
        #[arg(long, default_value_t = 60.0)]
        minutes: f64,
    },
    /// Mesh tools.
    Mesh {
        #[command(subcommand)]
        cmd: cli::mesh::MeshCmd,
    },
}

#[derive(Subcommand)]
enum McapCmd {
    /// Channels, counts, duration, attachments and metadata of a file.
    Info {
        /// The MCAP file.
        file: PathBuf,
    },
    /// Export a recording for ParaView and pandas: a VTU series with its .pvd
    /// (displacement, velocity, and stress for the FEM materials; rebuilt by a
    /// verified replay) and CSV files (wrenches, contacts, loop events).
    Export {
        /// The MCAP file (a Palpate recording).
        file: PathBuf,
        /// Folder for the VTU frames and session.pvd.
        #[arg(long, value_name = "DIR")]
        vtu: Option<PathBuf>,
        /// Folder for wrenches.csv, contacts.csv and events.csv.
        #[arg(long, value_name = "DIR")]
        csv: Option<PathBuf>,
    },
    /// Rebuild a readable, indexed file from one cut short (a killed recorder, a full disk).
    Recover {
        /// The damaged file.
        input: PathBuf,
        /// Where to write the recovered one.
        output: PathBuf,
    },
}

fn main() {
    // RUST_LOG overrides; by default Palpate's warnings and other crates' errors, without RustDDS's complaints about
    // leaving multicast groups on interfaces that never had them (loopback).
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        tracing_subscriber::EnvFilter::new("error,palpate=warn,rustdds::network::udp_listener=off")
    });
    // Beside the log, each with its own filter: the count of the Foxglove SDK's
    // reports of a client's full queue (palpate::live, `foxglove_outbox_full`).
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    use tracing_subscriber::Layer;
    // The log and the server's status lines go to stderr from a thread of their own
    // (palpate::console): a stderr that nobody reads never blocks the loop or DDS.
    let (console, log_writer) = palpate::console::init();
    tracing_subscriber::registry()
        .with(
            tracing_subscriber::fmt::layer()
                .with_writer(log_writer)
                .with_filter(filter),
        )
        .with(palpate::live::SdkDropReports::layer())
        .init();
    let cli = Cli::parse();
    let result = run(cli);
    // What is queued goes out first (waiting at most about a second), then the error.
    drop(console);
    if let Err(e) = result {
        eprintln!("error: {}", palpate::console::error_chain(e.as_ref()));
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.cmd {
        Cmd::Simulate {
            scene,
            steps,
            report,
            csv,
            vtu_every,
            out,
            record,
            no_viewer_topics,
            set,
        } => {
            let mut sc = palpate::scene::load_with(&scene, &set)?;
            let opt = SimulateOptions {
                steps,
                vtu_every,
                out_dir: out,
                csv,
                progress: std::io::stderr().is_terminal(),
                record,
                scene_path: Some(scene.clone()),
                no_viewer_topics,
            };
            let r = simulate::run(&mut sc, &opt)?;
            let text = serde_json::to_string_pretty(&r)?;
            if let Some(p) = report {
                std::fs::write(&p, &text).with_context(|| format!("writing {}", p.display()))?;
            }
            outln!("{text}");
            if !r.finite {
                anyhow::bail!("the simulation produced a non-finite state");
            }
        }
        Cmd::Serve {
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
        } => {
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
            if let Some(p) = stats {
                std::fs::write(&p, &text).with_context(|| format!("writing {}", p.display()))?;
            }
            outln!("{text}");
        }
        Cmd::Replay {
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
        } => {
            let map = map
                .iter()
                .map(|m| {
                    m.split_once('=')
                        .map(|(t, k)| (t.to_string(), k.to_string()))
                        .ok_or_else(|| anyhow::anyhow!("--map {m}: expected /topic=tool"))
                })
                .collect::<anyhow::Result<Vec<_>>>()?;
            if security_enclave.is_some() && !publish {
                anyhow::bail!("--security-enclave secures the DDS of --publish; a replay without it uses no DDS");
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
                    if let Some(p) = &report {
                        std::fs::write(p, &text)
                            .with_context(|| format!("writing {}", p.display()))?;
                    }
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
            if let Some(p) = report {
                std::fs::write(&p, &text).with_context(|| format!("writing {}", p.display()))?;
            }
            outln!("{text}");
        }
        Cmd::Render {
            file,
            out,
            tick,
            size,
            azimuth,
            elevation,
        } => {
            let (w, h) = size
                .split_once('x')
                .and_then(|(w, h)| Some((w.parse::<u32>().ok()?, h.parse::<u32>().ok()?)))
                .ok_or_else(|| {
                    anyhow::anyhow!("--size {size}: expected WIDTHxHEIGHT, e.g. 1200x800")
                })?;
            let opt = palpate::app::render::RenderOptions {
                tick,
                width: w,
                height: h,
                azimuth_deg: azimuth,
                elevation_deg: elevation,
            };
            let r = palpate::app::render::render(&file, &out, &opt)?;
            eprintln!("palpate: wrote {}", out.display());
            outln!("{}", serde_json::to_string_pretty(&r)?);
        }
        Cmd::Mcap { cmd } => match cmd {
            McapCmd::Info { file } => out!("{}", palpate::record::info::info(&file)?),
            McapCmd::Export { file, vtu, csv } => {
                let r = palpate::replay::export::export(
                    &file,
                    &palpate::replay::export::ExportOptions { vtu, csv },
                )?;
                outln!("{}", serde_json::to_string_pretty(&r)?);
            }
            McapCmd::Recover { input, output } => {
                let r = palpate::record::recover::recover(&input, &output)?;
                eprintln!(
                    "palpate: {} -> {}: {} messages, {} channels, {} attachments kept{}",
                    input.display(),
                    output.display(),
                    r.messages,
                    r.channels,
                    r.attachments,
                    match &r.stopped {
                        Some(e) => format!(" (the input stops being readable there: {e})"),
                        None if r.was_complete => " (the input was complete)".into(),
                        None => " (the input had no footer)".into(),
                    }
                );
                outln!("{}", serde_json::to_string_pretty(&r)?);
            }
        },
        Cmd::Bench {
            kind,
            out,
            quick,
            cases,
            refine,
            minutes,
        } => cli::bench::run(&kind, &out, quick, &cases, refine, minutes)?,
        Cmd::Mesh { cmd } => cli::mesh::run(cmd)?,
    }
    Ok(())
}
