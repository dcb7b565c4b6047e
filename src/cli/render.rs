//! `palpate render`: one recorded frame drawn as a PNG ([`palpate::app::render`]).

use std::path::PathBuf;

/// The arguments of `palpate render`.
#[derive(clap::Args)]
pub struct RenderArgs {
    /// The MCAP file (a Palpate recording with its viewer topics).
    pub file: PathBuf,
    /// The PNG file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// The recorded tick to draw (default: the last one with a mesh state).
    #[arg(long)]
    pub tick: Option<u64>,
    /// Picture size, WIDTHxHEIGHT pixels.
    #[arg(long, default_value = "1200x800")]
    pub size: String,
    /// Camera azimuth about the vertical z axis (degrees from +x).
    #[arg(long, default_value_t = -60.0, allow_hyphen_values = true)]
    pub azimuth: f64,
    /// Camera elevation (degrees).
    #[arg(long, default_value_t = 30.0, allow_hyphen_values = true)]
    pub elevation: f64,
}

/// Runs `palpate render`.
pub fn run(a: RenderArgs) -> anyhow::Result<()> {
    let RenderArgs {
        file,
        out,
        tick,
        size,
        azimuth,
        elevation,
    } = a;
    let (w, h) = size
        .split_once('x')
        .and_then(|(w, h)| Some((w.parse::<u32>().ok()?, h.parse::<u32>().ok()?)))
        .ok_or_else(|| anyhow::anyhow!("--size {size}: expected WIDTHxHEIGHT, e.g. 1200x800"))?;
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
    Ok(())
}
