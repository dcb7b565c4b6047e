//! `palpate`: the command-line front end. See `palpate --help` and the README.

use anyhow::Context;
use clap::{Parser, Subcommand};
use palpate::app::simulate::{self, SimulateOptions};
use palpate::mesh::{io, quality};
use std::io::IsTerminal;
use std::path::PathBuf;

/// Writes to stdout. A reader that goes away (`palpate mesh info F | head -1`) ends
/// the command quietly with exit status 0: it asked for no more, which is not an error.
/// Rust ignores SIGPIPE, so the write returns `BrokenPipe` instead of killing the
/// process; `println!` would panic on it (exit 101). The server's status lines go to
/// stderr and never fail (see `ros::node`), so `serve` keeps running when its
/// reader goes away.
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
    ($($t:tt)*) => { write_stdout(format_args!($($t)*)) };
}

/// `println!` through [`write_stdout`].
macro_rules! outln {
    ($($t:tt)*) => { write_stdout(format_args!("{}\n", format_args!($($t)*))) };
}

#[derive(Parser)]
#[command(
    name = "palpate",
    version,
    about = "Real-time soft-tissue simulation: nonlinear mass-spring with position constraints, tool contact and haptic forces"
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
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
        /// Write the loop statistics (JSON) here at exit.
        #[arg(long)]
        stats: Option<PathBuf>,
        /// Rate of mesh/state, mesh/marker and contacts (Hz).
        #[arg(long, default_value_t = 60.0)]
        mesh_rate: f64,
        /// Answer each streamed tool's poses from a haptic thread at this rate (1000
        /// to 4000 Hz), from the local model of the last step, instead of once a tick.
        #[arg(long)]
        haptic_rate: Option<f64>,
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
    /// The bench harness: accuracy against run time, model error, the press against FEM, stability map, speed sweep, cost of recording.
    Bench {
        /// haptic (direct rendering against virtual coupling: a simulated hand and device, delays 0 to 5 ms), latency (pose to wrench over DDS on loopback: a bare echo, the loop, the haptic thread, with the server's stages), accuracy (with the model error), model (the model error alone: every material and integrator against linear FEM and converged Neo-Hookean), press (the ball's force against depth on refined meshes: mesh against model), stability, speed or record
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
    },
    /// Mesh tools.
    Mesh {
        #[command(subcommand)]
        cmd: MeshCmd,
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

/// `mesh from-image --mesher`.
#[derive(Clone, Copy, clap::ValueEnum)]
enum Mesher {
    /// Isosurface stuffing of the smoothed label (BCC lattice, bounded angles).
    Stuffing,
    /// Kuhn split of the resampled voxels, Taubin-smoothed.
    Voxels,
}

/// `mesh from-image --thin-parts`.
#[derive(Clone, Copy, clap::ValueEnum)]
enum ThinPartsArg {
    /// Mesh them as well as the target edge allows.
    Keep,
    /// Remove them before meshing and keep the volume of the rest.
    Remove,
}

#[derive(Subcommand)]
enum MeshCmd {
    /// Counts, volume, edge lengths and quality of a mesh file.
    Info {
        /// .msh, .node/.ele, .vtk or .vtu
        file: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Generate a box grid or an organ-like blob and write it (SI metres).
    Generate {
        /// `box` or `blob`.
        kind: String,
        /// Box: size x y z (m); blob: semi-axes (m).
        #[arg(long, value_delimiter = ',', num_args = 1.., default_values_t = [0.04, 0.03, 0.02])]
        size: Vec<f64>,
        /// Box: cells along x y z; blob: cells per axis (first value).
        #[arg(long, value_delimiter = ',', num_args = 1.., default_values_t = [7])]
        cells: Vec<usize>,
        /// Blob bend.
        #[arg(long, default_value_t = 0.2)]
        bend: f64,
        /// Tetrahedra per box cell (5 or 6).
        #[arg(long, default_value_t = 6)]
        split: u8,
        /// Output file.
        #[arg(long)]
        out: PathBuf,
    },
    /// Turn one label of a segmented image (.nii, .nii.gz, .vti, .nrrd, .nhdr), or
    /// several adjacent ones, into a tetrahedral mesh, and print each stage's volume
    /// and the mesh's quality.
    ///
    /// The default mesher, `stuffing`, smooths the label's indicator (Gaussian,
    /// `--sigma` voxels), takes the level that keeps the label's volume and fills it
    /// with a body-centred cubic lattice of the target edge, cut and warped to the
    /// boundary (isosurface stuffing: dihedral angles within 10.7 to 164.8 degrees).
    /// `voxels` splits the (resampled) voxels into Kuhn tetrahedra and smooths them.
    ///
    /// Several labels (`--label 3,4`) are meshed as one: their union is stuffed, then
    /// cut along the interfaces between them, so adjacent organs share conforming
    /// faces. Every tetrahedron is tagged with its label (Gmsh physical group, VTU
    /// `region` cell data), the tag a scene's `material.regions` refers to.
    FromImage {
        /// The label map.
        image: PathBuf,
        /// The label to mesh, or several, comma-separated (e.g. 3,4).
        #[arg(long, value_delimiter = ',', required = true)]
        label: Vec<i64>,
        /// Target edge length in millimetres (default: the smallest voxel edge). For
        /// stuffing, the lattice spacing (long edges; short edges are 0.87 of it),
        /// free of the voxel grid; for voxels, the resampling block.
        #[arg(long, value_name = "MM")]
        target_edge: Option<f64>,
        /// Grade the mesh: keep the target edge at the surface and the interfaces, and
        /// coarsen the interior by edge collapses up to this edge (millimetres; the
        /// target grows by half the distance from the boundary). Fewer tetrahedra for
        /// the same surface, or a fine target edge that keeps thin parts without
        /// paying for it inside.
        #[arg(long, value_name = "MM")]
        max_edge: Option<f64>,
        /// Keep only the largest connected component (the volume left out is reported).
        #[arg(long)]
        largest_component: bool,
        /// Leave out the connected components smaller than this (cubic millimetres;
        /// the volume left out is reported).
        #[arg(long, value_name = "MM3")]
        min_component: Option<f64>,
        /// Fill the holes: cavities of background the image's border does not reach
        /// (6-connected), e.g. vessels left out of an organ's label (one label only).
        #[arg(long)]
        fill_holes: bool,
        /// The mesher.
        #[arg(long, value_enum, default_value_t = Mesher::Stuffing)]
        mesher: Mesher,
        /// Stuffing: Gaussian smoothing of the label in voxels along each image axis (0: none).
        #[arg(long, value_name = "VOXELS", default_value_t = 1.0)]
        sigma: f64,
        /// Stuffing: the level of the smoothed label (0 to 1) taken as the boundary
        /// (default: the one that keeps the label's volume).
        #[arg(long, value_name = "LEVEL")]
        iso: Option<f64>,
        /// Parts of the label thinner than the target edge (found by an opening with a
        /// ball of half the edge; their volume is always reported).
        #[arg(long, value_enum, default_value_t = ThinPartsArg::Keep)]
        thin_parts: ThinPartsArg,
        /// Voxels: Taubin smoothing iterations of the boundary.
        #[arg(long, default_value_t = 8)]
        smooth: u32,
        /// Length unit of the image when the file does not say (mm, m, um).
        #[arg(long)]
        units: Option<String>,
        /// Output mesh (.msh, .vtu, .vtk, .node).
        #[arg(long)]
        out: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Convert between formats (by extension).
    Convert {
        /// Input mesh.
        input: PathBuf,
        /// Output mesh.
        output: PathBuf,
        /// Write Gmsh .msh as binary.
        #[arg(long)]
        binary: bool,
    },
}

fn main() {
    // RUST_LOG overrides; by default Palpate's warnings and other crates' errors, without RustDDS's complaints about
    // leaving multicast groups on interfaces that never had them (loopback).
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        tracing_subscriber::EnvFilter::new("error,palpate=warn,rustdds::network::udp_listener=off")
    });
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("error: {e:#}");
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
            duration,
            stats,
            mesh_rate,
            haptic_rate,
            service_mapping,
            record,
            no_viewer_topics,
            set,
            foxglove,
        } => {
            let mut opt = palpate::ros::node::ServeOptions::from_env(scene, rate, namespace, lan)?;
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
            let text = if publish {
                let base = palpate::ros::node::ServeOptions::from_env(
                    file.clone(),
                    1000.0,
                    namespace.clone(),
                    lan,
                )?;
                let opt = palpate::replay::publish::PublishOptions {
                    speed,
                    namespace,
                    domain_id: base.domain_id,
                    localhost_only: base.localhost_only,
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
        } => {
            use palpate::bench::{accuracy, speed, stability};
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
            let root = if root.join("launch_configs").exists() {
                root.to_path_buf()
            } else {
                std::env::current_dir()?
            };
            let bar = |n: u64| {
                let b = indicatif::ProgressBar::new(n);
                b.set_style(
                    indicatif::ProgressStyle::with_template(
                        "{bar:30} {pos}/{len} {elapsed_precise} {msg}",
                    )
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
                );
                if !std::io::stderr().is_terminal() {
                    b.set_draw_target(indicatif::ProgressDrawTarget::hidden());
                }
                b
            };
            match kind.as_str() {
                "accuracy" => {
                    let plan = if quick {
                        accuracy::Plan::quick()
                    } else {
                        accuracy::Plan::full()
                    };
                    let n: usize = plan.scenes.iter().map(|s| s.2.len() + 1).sum();
                    let b = bar(n as u64);
                    let rows = accuracy::run_plan(&root, &out, &plan, &b)?;
                    b.finish_and_clear();
                    outln!(
                        "{:<11} {:<24} {:>7} {:>12} {:>10} {:>10} {:>12} {:>12} {:>12}",
                        "scene",
                        "setting",
                        "stable",
                        "wall/sim s",
                        "step ms",
                        "disp err",
                        "force err",
                        "quantity",
                        "analytic"
                    );
                    // A value with nothing behind it (no force yet, no analytic
                    // solution for the scene: NaN) shows as "-".
                    let err = |v: f64| {
                        if v.is_nan() {
                            "-".to_string()
                        } else {
                            format!("{v:.2e}")
                        }
                    };
                    let num = |v: f64| {
                        if v.is_nan() {
                            "-".to_string()
                        } else {
                            format!("{v:.4e}")
                        }
                    };
                    for r in &rows {
                        outln!("{:<11} {:<24} {:>7} {:>12.4} {:>10.4} {:>10} {:>12} {:>12} {:>12}", r.scene, r.setting, r.stable, r.wall_per_sim_s, r.step_ms, err(r.disp_err), err(r.force_err), num(r.quantity), num(r.analytic));
                    }
                    if quick {
                        let runs: Vec<String> = plan
                            .scenes
                            .iter()
                            .map(|s| format!("{} {} s", s.0, s.1))
                            .collect();
                        outln!("quick mode: a short run of each scene ({}) at one setting beside a short reference. It checks that the harness runs and writes its files; it measures no accuracy (an error shows \"-\" where there is nothing to compare yet, such as a tool that has not reached the tissue). Leave out --quick for the measurements.", runs.join(", "));
                    }
                    for scene in ["box_indent", "box20k_indent", "seed_probe"] {
                        if quick {
                            break;
                        }
                        let best = rows
                            .iter()
                            .filter(|r| {
                                r.scene == scene
                                    && r.stable
                                    && !r.setting.starts_with("reference")
                                    && r.force_err <= 0.05
                            })
                            .min_by(|a, b| a.step_ms.total_cmp(&b.step_ms));
                        match best {
                            Some(r) => outln!("fastest setting within 5 % tool-force error on {scene}: {} ({:.3} ms per step, force error {:.2} %)", r.setting, r.step_ms, 100.0 * r.force_err),
                            None => outln!("no setting of {scene} came within 5 % tool-force error"),
                        }
                    }
                    let cal = accuracy::calibration(&root, &out, if quick { 0.05 } else { 0.6 })?;
                    for (l, m, f, e) in cal {
                        outln!("cantilever tip deflection, {l} springs: {m:.4e} m; FEM {f:.4e} m ({:+.1} %); Euler-Bernoulli {e:.4e} m ({:+.1} %)", 100.0 * (m / f - 1.0), 100.0 * (m / e - 1.0));
                    }
                    model_error_table(
                        &root,
                        &out,
                        quick,
                        &cases,
                        bar(palpate::bench::model_error::count(quick, &cases) as u64),
                    )?;
                }
                "model" => {
                    model_error_table(
                        &root,
                        &out,
                        quick,
                        &cases,
                        bar(palpate::bench::model_error::count(quick, &cases) as u64),
                    )?;
                }
                "stability" => {
                    let g = if quick {
                        stability::Grid::quick()
                    } else {
                        stability::Grid::full()
                    };
                    let b = bar(g.len() as u64);
                    let cells = stability::run_grid(&out, &g, &b)?;
                    b.finish_and_clear();
                    outln!("stable runs per time step {:?} (of {} scenarios; in brackets those held only by the limits)", g.dts, g.scenarios.len());
                    for &setup in &g.setups {
                        for &nu in &g.nus {
                            for constraints in [false, true] {
                                for &k in &g.stiffness {
                                    let stable: Vec<String> = g
                                        .dts
                                        .iter()
                                        .map(|&dt| {
                                            let (n, held) = stability::stable_at(
                                                &cells,
                                                (setup, nu, constraints, k, dt),
                                            );
                                            format!("{n}({held})")
                                        })
                                        .collect();
                                    outln!(
                                        "{setup:<30} nu {nu:<4} limits {:<3} stiffness x{k:<5}: {}",
                                        if constraints { "on" } else { "off" },
                                        stable.join(" ")
                                    );
                                }
                            }
                        }
                    }
                }
                "speed" => {
                    let sizes = if quick {
                        vec![[4, 4, 5]]
                    } else {
                        speed::full_sizes()
                    };
                    let steps = if quick { 5 } else { 60 };
                    // The common scene at the settings that matter, 1 and 2 threads.
                    let n_set = speed::SETTINGS.len() * 4;
                    let b = bar(if quick { n_set } else { n_set + 16 } as u64);
                    let settings =
                        speed::run_settings(&root, &out, !quick, if quick { 5 } else { 200 }, &b)?;
                    b.finish_and_clear();
                    outln!(
                        "{:>7} {:<11} {:<16} {:<6} {:>4} {:>4} {:>3} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8}",
                        "tets",
                        "material",
                        "integrator",
                        "ball",
                        "sub",
                        "iter",
                        "thr",
                        "ms/sim ms",
                        "forces",
                        "length",
                        "bending",
                        "contact",
                        "other"
                    );
                    for r in &settings {
                        use palpate::sim::Stage;
                        let s = r.stages;
                        let (forces, length, bending, contact) = (
                            s.forces(),
                            s.get(Stage::Length),
                            s.get(Stage::Bending),
                            s.get(Stage::Contact),
                        );
                        let other = r.step_ms - forces - length - bending - contact;
                        outln!(
                            "{:>7} {:<11} {:<16} {:<6} {:>4} {:>4} {:>3} {:>9.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3}",
                            r.tets, r.material, r.integrator, if r.ball { "5 mm" } else { "none" }, r.substeps, r.iterations, r.threads, r.step_ms, forces, length, bending, contact, other
                        );
                    }
                    let b = bar((sizes.len()
                        * (speed::VARIANTS.len() + speed::TWO_THREAD_VARIANTS.len()))
                        as u64);
                    let rows = speed::run_sizes(&out, &sizes, steps, &b)?;
                    b.finish_and_clear();
                    // The stages that took time in some row, as columns (ms per step).
                    let stages: Vec<_> = palpate::sim::Stage::ALL
                        .into_iter()
                        .filter(|&st| rows.iter().any(|r| r.stages.get(st) > 0.0))
                        .collect();
                    out!(
                        "{:>7} {:<16} {:>3} {:>9} {:>14}",
                        "tets", "variant", "thr", "ms/step", "tet-steps/s"
                    );
                    for st in &stages {
                        out!(" {:>13}", st.name());
                    }
                    outln!("");
                    for r in &rows {
                        out!(
                            "{:>7} {:<16} {:>3} {:>9.3} {:>14.3e}",
                            r.tets, r.variant, r.threads, r.step_ms, r.tet_steps_per_s
                        );
                        for &st in &stages {
                            out!(" {:>13.3}", r.stages.get(st));
                        }
                        outln!("");
                    }
                }
                "press" => {
                    use palpate::bench::press;
                    let b = bar(press::count(quick, refine) as u64);
                    let rows = press::run_all(&root, &out, quick, refine, &b)?;
                    b.finish_and_clear();
                    outln!("\nthe ball's press (press.csv): static linear FEM with the same contact on each mesh, the Neo-Hookean statics with it (bundled mesh, not --quick), Hertz, and Palpate's recommended setting (its last step's force, lateral over normal, and spread: standard deviation over mean in the last 50 ms)");
                    outln!(
                        "{:>8} {:>7} {:>8} {:>10} {:>10} {:>9} {:>10} {:>9} {:>9} {:>8}",
                        "cell mm", "tets", "depth mm", "FEM+c N", "NH+c N", "Hertz N", "Palpate N", "lateral", "spread", "step ms"
                    );
                    for r in &rows {
                        outln!(
                            "{:>8.2} {:>7} {:>8.1} {:>10.4} {:>10.4} {:>9.4} {:>10.4} {:>8.2}% {:>8.2}% {:>8.3}",
                            r.cell * 1e3,
                            r.tets,
                            r.depth * 1e3,
                            r.reference,
                            r.nonlinear,
                            r.hertz,
                            r.palpate,
                            100.0 * r.lateral,
                            100.0 * r.spread,
                            r.step_ms
                        );
                    }
                }
                "record" => {
                    use palpate::bench::record;
                    let scenes = [
                        "launch_configs/scenes/box_demo.yaml",
                        "launch_configs/scenes/box_indent.yaml",
                    ];
                    let (ticks, reps) = if quick { (50, 1) } else { (2000, 3) };
                    let b = bar((scenes.len() * reps * 2) as u64);
                    let rows = record::run(&root, &out, &scenes, ticks, reps, &b)?;
                    b.finish_and_clear();
                    outln!(
                        "{:<11} {:>6} {:>14} {:>14} {:>16} {:>16} {:>9} {:>9}",
                        "scene",
                        "tets",
                        "wall off ms/s",
                        "wall on ms/s",
                        "loop extra ms/s",
                        "writer CPU ms/s",
                        "MB/s",
                        "msgs/s"
                    );
                    for r in &rows {
                        outln!(
                            "{:<11} {:>6} {:>14.1} {:>14.1} {:>16.1} {:>16.1} {:>9.3} {:>9.0}",
                            r.scene,
                            r.tets,
                            r.wall_ms_off,
                            r.wall_ms_on,
                            r.loop_overhead_ms,
                            r.writer_cpu_ms,
                            r.mb_per_s,
                            r.messages_per_s
                        );
                    }
                }
                "latency" => {
                    use palpate::bench::latency;
                    let rows = latency::run_all(&root, &out, if quick { 2.0 } else { 10.0 })?;
                    println!("pose to wrench over DDS on loopback, box_rig (latency.csv; stages inside the server in us)");
                    println!(
                        "{:<7} {:>6} {:>8} {:>9} {:>8} {:>13} {:>13} {:>13} {:>13} {:>13}",
                        "run", "sent", "answered", "median ms", "p99 ms", "wait med/p99", "step med/p99", "handoff", "publish", "haptic"
                    );
                    for r in &rows {
                        let s = r.server.clone().unwrap_or_default();
                        let pair = |a: f64, b: f64| format!("{a:.0}/{b:.0}");
                        println!(
                            "{:<7} {:>6} {:>8} {:>9.3} {:>8.3} {:>13} {:>13} {:>13} {:>13} {:>13}",
                            r.run,
                            r.sent,
                            r.answered,
                            r.rtt_median_ms,
                            r.rtt_p99_ms,
                            pair(s.stage_wait_us_median, s.stage_wait_us_p99),
                            pair(s.step_us_median, s.step_us_p99),
                            pair(s.stage_handoff_us_median, s.stage_handoff_us_p99),
                            pair(s.stage_publish_us_median, s.stage_publish_us_p99),
                            pair(s.stage_haptic_us_median, s.stage_haptic_us_p99)
                        );
                    }
                }
                "haptic" => {
                    use palpate::bench::haptic;
                    let b = bar(haptic::count(quick) as u64);
                    let rows = haptic::run_all(&root, &out, quick, &b)?;
                    b.finish_and_clear();
                    println!("press-slide-release on box_rig, simulated hand and device (haptic.csv)");
                    println!(
                        "{:<9} {:<7} {:>6} {:>6} {:>12} {:>12} {:>10} {:>9} {:>10} {:>9} {:>7}",
                        "render", "grip", "b Ns/m", "delay", "injected uJ", "final W mJ", "F error", "HF N", "mean F N", "max F N", "stable"
                    );
                    for r in &rows {
                        println!(
                            "{:<9} {:<7} {:>6.2} {:>4.0}ms {:>12.3} {:>12.4} {:>10.4} {:>9.5} {:>10.4} {:>9.4} {:>7}",
                            r.mode,
                            r.grip,
                            r.device_damping,
                            r.delay * 1e3,
                            r.injected * 1e6,
                            r.final_work * 1e3,
                            r.force_error,
                            r.hf_rms,
                            r.mean_contact_force,
                            r.max_force,
                            r.stable
                        );
                    }
                }
                k => anyhow::bail!(
                    "unknown bench '{k}' (expected accuracy, model, press, stability, speed, record, haptic or latency)"
                ),
            }
            eprintln!("wrote CSV and plots to {}", out.display());
        }
        Cmd::Mesh {
            cmd: MeshCmd::Info { file, json },
        } => {
            let m = io::read(&file)?;
            let s = quality::stats(&m);
            if json {
                outln!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                outln!("{}", file.display());
                outln!(
                    "  nodes {}  tetrahedra {}  edges {}  surface triangles {}  surface nodes {}",
                    s.nodes,
                    s.tets,
                    s.edges,
                    s.surface_triangles,
                    s.surface_nodes
                );
                outln!(
                    "  volume {:.6e} m^3 (from surface {:.6e}); surface Euler characteristic {}",
                    s.volume,
                    s.surface_volume,
                    s.euler_characteristic
                );
                outln!(
                    "  bounds [{:.4e}, {:.4e}, {:.4e}] .. [{:.4e}, {:.4e}, {:.4e}]",
                    s.bounds_min[0],
                    s.bounds_min[1],
                    s.bounds_min[2],
                    s.bounds_max[0],
                    s.bounds_max[1],
                    s.bounds_max[2]
                );
                outln!(
                    "  edge length min {:.4e}  mean {:.4e}  max {:.4e} m",
                    s.edge_min,
                    s.edge_mean,
                    s.edge_max
                );
                outln!("  dihedral angle min {:.2} max {:.2} deg; aspect ratio max {:.3} mean {:.3}; inverted {}", s.min_dihedral_deg, s.max_dihedral_deg, s.max_aspect_ratio, s.mean_aspect_ratio, s.inverted);
                if s.flipped_on_read {
                    outln!("  note: every tetrahedron had negative orientation in the file and was flipped on read");
                }
                if s.pinched_vertices > 0 {
                    outln!(
                        "  warning: the surface is pinched at {} vertices (not a 2-manifold there)",
                        s.pinched_vertices
                    );
                }
                for r in &s.regions {
                    outln!(
                        "  region {}: {} tets, volume {:.6e} m^3, {} surface triangles ({} on interfaces), dihedral min {:.2} deg, aspect max {:.3}{}",
                        r.tag,
                        r.tets,
                        r.volume,
                        r.surface_triangles,
                        r.interface_triangles,
                        r.min_dihedral_deg,
                        r.max_aspect_ratio,
                        match &r.not_manifold {
                            None => String::new(),
                            Some(e) => format!("; NOT a closed manifold: {e}"),
                        }
                    );
                }
            }
        }
        Cmd::Mesh {
            cmd:
                MeshCmd::Generate {
                    kind,
                    size,
                    cells,
                    bend,
                    split,
                    out,
                },
        } => {
            use palpate::mesh::generate::{blob, box_grid, CellSplit};
            use palpate::mesh::Vec3;
            if size.len() != 3 {
                anyhow::bail!("--size takes 3 values x,y,z");
            }
            let sz = Vec3::new(size[0], size[1], size[2]);
            let m = match kind.as_str() {
                "box" => {
                    let c = match cells.as_slice() {
                        [n] => [*n; 3],
                        [a, b, c] => [*a, *b, *c],
                        _ => anyhow::bail!("--cells takes 1 or 3 values"),
                    };
                    let split = match split {
                        5 => CellSplit::Five,
                        6 => CellSplit::Six,
                        s => anyhow::bail!("--split {s}: expected 5 or 6"),
                    };
                    box_grid(Vec3::zeros(), sz, c, split)?
                }
                "blob" => blob(cells[0], sz, bend)?,
                k => anyhow::bail!("unknown generator '{k}' (expected box or blob)"),
            };
            io::write(&m, &out, None)?;
            eprintln!(
                "wrote {} ({} nodes, {} tetrahedra)",
                out.display(),
                m.nodes.len(),
                m.tets.len()
            );
        }
        Cmd::Mesh {
            cmd:
                MeshCmd::FromImage {
                    image,
                    label,
                    target_edge,
                    largest_component,
                    max_edge,
                    min_component,
                    fill_holes,
                    mesher: method,
                    sigma,
                    iso,
                    thin_parts,
                    smooth,
                    units,
                    out,
                    json,
                },
        } => {
            use palpate::mesh::image::{self, mesher};
            let units_m = match units.as_deref() {
                Some(u) => Some(
                    image::unit_factor(u)
                        .ok_or_else(|| anyhow::anyhow!("--units {u}: expected mm, m, cm or um"))?,
                ),
                None => None,
            };
            let t0 = std::time::Instant::now();
            let img = image::read(&image, units_m)?;
            let t_read = t0.elapsed().as_secs_f64();
            let opt = mesher::MeshOptions {
                labels: label.clone(),
                target_edge: target_edge.map(|mm| mm * 1e-3),
                largest_component,
                min_component_volume: min_component.map(|mm3| mm3 * 1e-9),
                max_edge: max_edge.map(|mm| mm * 1e-3),
                fill_holes,
                smooth_iterations: smooth,
                method: match method {
                    Mesher::Stuffing => mesher::Method::Stuffing,
                    Mesher::Voxels => mesher::Method::Voxels,
                },
                sigma,
                iso,
                thin_parts: match thin_parts {
                    ThinPartsArg::Keep => mesher::ThinParts::Keep,
                    ThinPartsArg::Remove => mesher::ThinParts::Remove,
                },
            };
            let (m, rep) = mesher::mesh_label(&img, &opt)?;
            let t_mesh = t0.elapsed().as_secs_f64() - t_read;
            io::write(&m, &out, None)?;
            let q = quality::stats(&m);
            if json {
                outln!(
                    "{}",
                    serde_json::to_string_pretty(
                        &serde_json::json!({ "image": image, "dims": img.dims, "meshing": rep, "quality": q, "read_s": t_read, "mesh_s": t_mesh, "out": out })
                    )?
                );
            } else {
                let names: Vec<String> = label.iter().map(|l| l.to_string()).collect();
                outln!(
                    "{}: {} x {} x {} voxels, label{} {}: {} voxels, {:.4e} m^3 in {} component(s)",
                    image.display(),
                    img.dims[0],
                    img.dims[1],
                    img.dims[2],
                    if label.len() > 1 { "s" } else { "" },
                    names.join(","),
                    rep.label_voxels,
                    rep.label_volume,
                    rep.components
                );
                for st in &rep.stages {
                    outln!(
                        "  {:<70} {:.4e} m^3 ({:+.2} %), {:.2} s",
                        st.name,
                        st.volume,
                        100.0 * st.volume_error,
                        st.seconds
                    );
                }
                outln!(
                    "  parts thinner than the target edge: {:.4e} m^3 ({:.2} % of the label), {}",
                    rep.thin_volume,
                    100.0 * rep.thin_volume / rep.label_volume,
                    if rep.thin_removed {
                        "removed"
                    } else {
                        "kept (--thin-parts remove removes them)"
                    }
                );
                outln!("  gaps and cavities thinner than the target edge (the lattice closes them): {:.4e} m^3 ({:.2} % of the label)", rep.thin_gap_volume, 100.0 * rep.thin_gap_volume / rep.label_volume);
                if rep.dropped_component_volume > 0.0 {
                    outln!(
                        "  left out with the smaller components: {:.4e} m^3 ({} of {} components kept)",
                        rep.dropped_component_volume,
                        rep.components_kept,
                        rep.components
                    );
                }
                if let Some(g) = &rep.grading {
                    outln!("  graded: boundary edge {:.3} mm, interior up to {:.3} mm: {} collapses ({} refused for quality, {} for the link condition), {} -> {} tetrahedra", g.h * 1e3, g.h_max * 1e3, g.collapses, g.refused_quality, g.refused_topology, g.tets_before, g.tets_after);
                }
                if rep.holes_filled > 0 {
                    outln!(
                        "  holes filled: {} ({:.4e} m^3)",
                        rep.holes_filled,
                        rep.holes_filled_volume
                    );
                }
                if let Some(v) = &rep.voxels {
                    outln!("  resampled by {}, {} voxels meshed ({} added by the manifold repair), {} smoothing moves rejected", v.resample_factor, v.meshed_voxels, v.repaired_voxels, v.rejected_moves);
                }
                if let Some(st) = &rep.stuffing {
                    let l = &st.lattice;
                    outln!("  lattice: {} vertices, {} cut edges, {} vertices warped to the surface, {} flat tetrahedra left out, {} removed where parts touched along an edge ({:.3e} m^3)", l.lattice_vertices, l.cut_edges, l.warped, l.flat_dropped, l.nonmanifold_removed, l.nonmanifold_removed_volume);
                }
                if let Some(c) = &rep.region_cut {
                    outln!("  interfaces: {} nodes snapped ({} snaps refused), {} edges cut, {} tetrahedra cut, {} junctions of three or more labels; {} nodes moved by the improvement, worst aspect {:.2} -> {:.2}", c.snapped, c.snaps_refused, c.cut_edges, c.cut_tets, c.junction_tets, c.improved_nodes, c.worst_aspect_before, c.worst_aspect_after);
                }
                if let Some(d) = &rep.interface_distance {
                    outln!("  interfaces to the voxel faces between the labels (voxels): label to mesh mean {:.2} max {:.2}, mesh to label mean {:.2} max {:.2}", d.label_to_mesh_mean, d.label_to_mesh_max, d.mesh_to_label_mean, d.mesh_to_label_max);
                }
                for r in &rep.regions {
                    outln!("  region {}: {} tetrahedra, {:.4e} m^3 ({:+.2} % of its voxels kept, {:.4e} m^3)", r.label, r.tets, r.mesh_volume, 100.0 * r.volume_error, r.label_volume);
                }
                for r in &q.regions {
                    if let Some(e) = &r.not_manifold {
                        outln!("  warning: region {} is not a closed manifold: {e}", r.tag);
                    }
                }
                let d = &rep.surface_distance;
                outln!("  surface to the label's voxel boundary (voxels): label to mesh mean {:.2} max {:.2} ({:.2} with the thin parts and gaps), mesh to label mean {:.2} max {:.2}", d.label_to_mesh_mean, d.label_to_mesh_max, d.label_to_mesh_max_with_thin, d.mesh_to_label_mean, d.mesh_to_label_max);
                outln!(
                    "  tetrahedra by smallest dihedral angle (10-degree bins from 0): {:?}",
                    rep.min_dihedral_histogram
                );
                outln!("  mesh: {} nodes, {} tetrahedra, {} surface triangles; volume {:.4e} m^3 ({:+.2} % of the volume meshed, {:+.2} % of the label)", q.nodes, q.tets, q.surface_triangles, rep.mesh_volume, 100.0 * rep.volume_error, 100.0 * rep.volume_error_vs_label);
                outln!("  quality: min dihedral {:.2} deg, max aspect ratio {:.2}, inverted {}, surface Euler characteristic {}", q.min_dihedral_deg, q.max_aspect_ratio, q.inverted, q.euler_characteristic);
                outln!(
                    "  read {t_read:.2} s, meshed {t_mesh:.2} s; wrote {}",
                    out.display()
                );
            }
        }
        Cmd::Mesh {
            cmd:
                MeshCmd::Convert {
                    input,
                    output,
                    binary,
                },
        } => {
            let m = io::read(&input)?;
            let fmt = io::MeshFormat::from_path(&output)?;
            let fmt = if binary && fmt == io::MeshFormat::Msh {
                io::MeshFormat::MshBinary
            } else {
                fmt
            };
            io::write(&m, &output, Some(fmt))?;
            eprintln!(
                "wrote {} ({} nodes, {} tetrahedra)",
                output.display(),
                m.nodes.len(),
                m.tets.len()
            );
        }
    }
    Ok(())
}

/// Runs the model-error part of the accuracy harness and prints its table.
fn model_error_table(
    root: &std::path::Path,
    out: &std::path::Path,
    quick: bool,
    cases: &[String],
    b: indicatif::ProgressBar,
) -> anyhow::Result<()> {
    use palpate::bench::model_error;
    let rows = model_error::run_all(root, out, quick, cases, &b)?;
    b.finish_and_clear();
    outln!("\nmodel error (model_error.csv): RMS of the displacement field against linear FEM (with the same contact for the presses: FEM+c) and converged Neo-Hookean statics on the same mesh (for the block's press solved with the same contact: NH+c), beside the numerical error; for the cantilever its tip against Euler-Bernoulli and against linear FEM on a 4x refined mesh (the mesh's own error)");
    outln!(
        "{:<14} {:<11} {:<32} {:>6} {:>8} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>9} {:>9} {:>9}",
        "case",
        "material",
        "setting",
        "stable",
        "step ms",
        "num err",
        "vs FEM",
        "vs NH",
        "drift",
        "sag err",
        "force N",
        "FEM+c N",
        "NH+c N",
        "Hertz N",
        "lateral",
        "FEM+c lat",
        "tip vs EB",
        "vs fine"
    );
    // A value that does not apply to a case (NaN) shows as "-".
    let cell = |v: f64, text: &dyn Fn(f64) -> String| {
        if v.is_finite() {
            text(v)
        } else {
            "-".to_string()
        }
    };
    let pc = |v: f64| cell(v, &|v| format!("{:.2} %", 100.0 * v));
    let n = |v: f64| cell(v, &|v| format!("{v:.4}"));
    for r in &rows {
        outln!(
            "{:<14} {:<11} {:<32} {:>6} {:>8.3} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>9} {:>9} {:>9}",
            r.case,
            r.material,
            r.setting,
            r.stable,
            r.step_ms,
            pc(r.num_err),
            pc(r.err_linear),
            pc(r.err_neo_hookean),
            pc(r.drift),
            pc(r.sag_err),
            n(r.force),
            n(r.ref_force),
            n(r.nh_force),
            n(r.hertz),
            pc(r.lateral),
            pc(r.ref_lateral),
            pc(r.probe_dz / r.analytic_dz - 1.0),
            pc(r.probe_dz / r.refined_dz - 1.0)
        );
    }
    Ok(())
}
