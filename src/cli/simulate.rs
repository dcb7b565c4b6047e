//! `palpate simulate`: a scene run headless (no DDS), its report printed and
//! written; frames for ParaView, the force series and a recording on request.

use palpate::app::simulate::{self, SimulateOptions};
use std::io::IsTerminal;
use std::path::PathBuf;

/// The arguments of `palpate simulate`.
#[derive(clap::Args)]
pub struct SimulateArgs {
    /// Scene file (YAML).
    #[arg(long)]
    pub scene: PathBuf,
    /// Steps to run.
    #[arg(long, default_value_t = 1000)]
    pub steps: u64,
    /// Write the JSON report here (it is also printed).
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Write the tool force time series (t, fx, fy, fz, tx, ty, tz, depth, tool).
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write a .vtu frame every K steps (displacement, velocity, stress for the
    /// FEM materials), listed in DIR/session.pvd for ParaView.
    #[arg(long, value_name = "K", default_value_t = 0)]
    pub vtu_every: u64,
    /// Folder for the .vtu frames.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Record the run to this MCAP file (replay it with `palpate replay FILE --verify`).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Leave the viewer topics (surface marker coloured by displacement, tool
    /// markers with contact points and force arrows, /tf) out of the recording.
    #[arg(long)]
    pub no_viewer_topics: bool,
    /// Change a scene key before running (`solver.threads=2`; repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// Runs `palpate simulate`.
pub fn run(a: SimulateArgs) -> anyhow::Result<()> {
    let SimulateArgs {
        scene,
        steps,
        report,
        csv,
        vtu_every,
        out,
        record,
        no_viewer_topics,
        set,
    } = a;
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
    super::write_report(report.as_deref(), &text)?;
    outln!("{text}");
    if !r.finite {
        anyhow::bail!("the simulation produced a non-finite state");
    }
    Ok(())
}
