//! `palpate`: the command-line front end. See `palpate --help` and the README.

use clap::{Parser, Subcommand};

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

/// The commands, one file each.
mod cli;

/// jemalloc serves every allocation of the binary. Under glibc's malloc a server
/// that runs for hours (RustDDS's event loop sending large, fragmented mesh states
/// to a reliable reader that comes and goes) grew its resident size by about 13 %
/// an hour with its heap in use flat: freed memory fragments the per-thread arenas
/// and `malloc_trim` cannot hand it back. jemalloc's size classes and its
/// time-decayed purging keep the resident size with the heap (README, "Soak").
/// The library does not choose the allocator, so its tests can count theirs.
#[global_allocator]
static ALLOCATOR: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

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
    Simulate(cli::simulate::SimulateArgs),
    /// Run the ROS 2 node: tool poses in, wrenches out, at a fixed rate.
    Serve(cli::serve::ServeArgs),
    /// Replay a recording: verify it bit for bit, republish its poses over ROS 2, or
    /// drive a scene with the PoseStamped topics of a rosbag2 log.
    Replay(cli::replay::ReplayArgs),
    /// Draw one recorded frame as a PNG picture: the surface coloured by
    /// displacement, the tools, where they touch, the force arrows (from the
    /// recording's viewer topics).
    Render(cli::render::RenderArgs),
    /// MCAP tools.
    Mcap {
        #[command(subcommand)]
        cmd: cli::mcap::McapCmd,
    },
    /// The bench harness: accuracy against run time, model error, the press against FEM, stability map, speed sweep, cost of recording, haptic rendering, latency over DDS, the soak.
    Bench(cli::bench::BenchArgs),
    /// Mesh tools.
    Mesh {
        #[command(subcommand)]
        cmd: cli::mesh::MeshCmd,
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
        Cmd::Simulate(a) => cli::simulate::run(a)?,
        Cmd::Serve(a) => cli::serve::run(a)?,
        Cmd::Replay(a) => cli::replay::run(a)?,
        Cmd::Render(a) => cli::render::run(a)?,
        Cmd::Mcap { cmd } => cli::mcap::run(cmd)?,
        Cmd::Bench(a) => cli::bench::run(a)?,
        Cmd::Mesh { cmd } => cli::mesh::run(cmd)?,
    }
    Ok(())
}
