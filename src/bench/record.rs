//! `palpate bench record`: what recording costs, per simulated second at 1 kHz.
//!
//! Each scene runs headless (`simulate`) for the same ticks with and without
//! `--record`, alternating, several times. Reported per simulated second: the
//! file's size, the writer thread's CPU time (serialising, zstd, writing), and the
//! extra wall time of the run loop (building and queueing the messages; the medians
//! of the two configurations subtracted). Mesh state and contacts go at 60 Hz,
//! wrench and clock every tick.

use super::table::Table;
use crate::app::simulate::{self, SimulateOptions};
use std::path::Path;
use std::time::Instant;

/// One scene's result.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Row {
    /// Scene.
    pub scene: String,
    /// Tetrahedra.
    pub tets: usize,
    /// Ticks per run.
    pub ticks: u64,
    /// Median wall time per simulated second without recording (ms).
    pub wall_ms_off: f64,
    /// Median wall time per simulated second with recording (ms).
    pub wall_ms_on: f64,
    /// Extra loop time per simulated second (ms): `wall_ms_on - wall_ms_off`.
    pub loop_overhead_ms: f64,
    /// Median writer-thread CPU per simulated second (ms).
    pub writer_cpu_ms: f64,
    /// File size per simulated second (MB).
    pub mb_per_s: f64,
    /// Messages per simulated second.
    pub messages_per_s: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs `scenes` (paths relative to `root`) for `ticks` each, `reps` times.
pub fn run(
    root: &Path,
    out: &Path,
    scenes: &[&str],
    ticks: u64,
    reps: usize,
    bar: &indicatif::ProgressBar,
) -> anyhow::Result<Vec<Row>> {
    let mut rows = Vec::new();
    let file = out.join("record.mcap");
    for name in scenes {
        let path = root.join(name);
        let base = crate::scene::load(&path)?;
        let dt = base.sim.params.dt;
        let (mut off, mut on, mut cpu, mut bytes, mut msgs) =
            (Vec::new(), Vec::new(), Vec::new(), 0u64, 0u64);
        for _ in 0..reps {
            for record in [false, true] {
                let mut sc = base.clone();
                let opt = SimulateOptions {
                    steps: ticks,
                    record: record.then(|| file.clone()),
                    scene_path: Some(path.clone()),
                    ..Default::default()
                };
                let t0 = Instant::now();
                let r = simulate::run(&mut sc, &opt)?;
                let wall = t0.elapsed().as_secs_f64();
                let per_s = 1e3 / (ticks as f64 * dt);
                if let Some(rec) = r.recording {
                    on.push(wall * per_s);
                    cpu.push(rec.writer_cpu_s * per_s);
                    bytes = rec.bytes;
                    msgs = rec.messages;
                } else {
                    off.push(wall * per_s);
                }
                bar.inc(1);
            }
        }
        let sim_s = ticks as f64 * dt;
        let (a, b) = (median(off), median(on));
        rows.push(Row {
            scene: base.name.clone(),
            tets: base.sim.model.tets.nodes.len(),
            ticks,
            wall_ms_off: a,
            wall_ms_on: b,
            loop_overhead_ms: b - a,
            writer_cpu_ms: median(cpu),
            mb_per_s: bytes as f64 / 1e6 / sim_s,
            messages_per_s: msgs as f64 / sim_s,
        });
    }
    let _ = std::fs::remove_file(&file);
    let mut w = Table::create(
        &out.join("record.csv"),
        "scene,tets,ticks,wall_ms_off,wall_ms_on,loop_overhead_ms,writer_cpu_ms,mb_per_s,messages_per_s",
    )?;
    for r in &rows {
        w.row([
            r.scene.to_string(),
            r.tets.to_string(),
            r.ticks.to_string(),
            format!("{:.2}", r.wall_ms_off),
            format!("{:.2}", r.wall_ms_on),
            format!("{:.2}", r.loop_overhead_ms),
            format!("{:.2}", r.writer_cpu_ms),
            format!("{:.4}", r.mb_per_s),
            format!("{:.0}", r.messages_per_s),
        ])?;
    }
    w.finish()?;
    Ok(rows)
}
