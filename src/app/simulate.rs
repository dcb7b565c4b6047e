//! `palpate simulate`: run a scene headless for a number of steps and report.

use crate::bench::table::Table;
use crate::mesh::Vec3;
use crate::record::{Recorder, RecordingInfo};
use crate::replay::export::Frames;
use crate::scene::Scenario;
use crate::session::Session;
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// Options of a headless run.
#[derive(Debug, Clone, Default)]
pub struct SimulateOptions {
    /// Steps to run.
    pub steps: u64,
    /// Write a `.vtu` frame every this many steps (0: never).
    pub vtu_every: u64,
    /// Folder for the frames.
    pub out_dir: Option<PathBuf>,
    /// Tool force CSV.
    pub csv: Option<PathBuf>,
    /// Show a progress bar (on a terminal).
    pub progress: bool,
    /// Record the run to this MCAP file.
    pub record: Option<PathBuf>,
    /// The scene file (resolves the files a recording attaches).
    pub scene_path: Option<PathBuf>,
    /// Leave the viewer topics (surface marker, tool markers, `/tf`) out of the recording.
    pub no_viewer_topics: bool,
}

/// Step time statistics (microseconds).
#[derive(Debug, Clone, Serialize)]
pub struct TimeStats {
    /// Median.
    pub median: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
    /// Mean.
    pub mean: f64,
}

/// One tool in the report.
#[derive(Debug, Clone, Serialize)]
pub struct ToolReport {
    /// Name.
    pub name: String,
    /// Force of the tissue on the tool at the last step (N).
    pub force: [f64; 3],
    /// Torque about the tool frame's origin (N m).
    pub torque: [f64; 3],
    /// Low-passed force (N).
    pub filtered_force: [f64; 3],
    /// Largest force magnitude over the run (N).
    pub max_force: f64,
    /// Contact points at the last step.
    pub contact_points: usize,
    /// Depth into the undeformed surface at the last step (m).
    pub depth: f64,
    /// Steps with a node deeper than the deep-penetration threshold.
    pub deep_penetration_steps: u64,
    /// Steps in which `max_push` limited a correction.
    pub limited_steps: u64,
}

/// The JSON report of a run.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Scene name.
    pub scene: String,
    /// Nodes.
    pub nodes: usize,
    /// Tetrahedra.
    pub tets: usize,
    /// Springs.
    pub springs: usize,
    /// Surface triangles.
    pub surface_triangles: usize,
    /// Fixed nodes.
    pub fixed_nodes: usize,
    /// Steps run.
    pub steps: u64,
    /// Step (s).
    pub dt: f64,
    /// Substeps per step.
    pub substeps: u32,
    /// The stages each substep runs, in order: the plan the scene's settings make
    /// (`crate::sim::plan`); a term or constraint that is off is not in it.
    pub plan: Vec<&'static str>,
    /// Simulated time (s).
    pub simulated_time: f64,
    /// Wall time of `step()` alone.
    pub step_time_us: TimeStats,
    /// Largest spring strain over the run (after each step's projection).
    pub max_strain: f64,
    /// Largest bend angle over the run (degrees).
    pub max_bend_deg: f64,
    /// Strain at the last step.
    pub final_max_strain: f64,
    /// Total volume relative to rest at the last step, minus 1.
    pub volume_change: f64,
    /// Inverted tetrahedra at the last step.
    pub inverted_tets: usize,
    /// Kinetic energy at the last step (J).
    pub kinetic_energy: f64,
    /// Total energy at the last step (J).
    pub total_energy: f64,
    /// Every coordinate finite at the end.
    pub finite: bool,
    /// Constraints violated before projection (first sweep of each substep, summed).
    pub violated_before_projection: u64,
    /// Of those, the strain and bend limits alone (the length and bending
    /// constraints; the rest are contacts): how often the limits held the shape.
    pub limits_violated: u64,
    /// Substeps whose sweeps hit the iteration limit with constraints still violated.
    pub unconverged_substeps: u64,
    /// Steps skipped asleep.
    pub sleeping_steps: u64,
    /// Node updates that came out non-finite and were contained (0 in a sound run).
    pub quarantined_nodes: u64,
    /// Total force the fixed nodes exert on the tissue at the last step (N).
    pub support_reaction: [f64; 3],
    /// Total mass (kg).
    pub total_mass: f64,
    /// `|support_reaction - sum of tool forces + total_mass g|` (N): zero at rest.
    pub balance_residual: f64,
    /// The residual relative to the largest of its terms.
    pub balance_relative: f64,
    /// Tools.
    pub tools: Vec<ToolReport>,
    /// FNV-1a hash of the final state.
    pub state_hash: String,
    /// The recording, with `--record`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<crate::record::RecordingStats>,
}

/// Runs `sc` and returns the report.
pub fn run(sc: &mut Scenario, opt: &SimulateOptions) -> anyhow::Result<Report> {
    let mut times = Vec::with_capacity(opt.steps as usize);
    let (mut max_strain, mut max_bend) = (0.0f64, 0.0f64);
    let (mut violated, mut unconverged, mut slept, mut quarantined) = (0u64, 0u64, 0u64, 0u64);
    let mut limits = 0u64;
    let mut csv = match &opt.csv {
        Some(p) => Some(Table::create(p, "t,fx,fy,fz,tx,ty,tz,depth,tool")?),
        None => None,
    };
    let mut frames = if opt.vtu_every > 0 {
        let dir = opt.out_dir.clone().unwrap_or_else(|| PathBuf::from("out"));
        Some(Frames::new(&dir, &sc.sim)?)
    } else {
        None
    };
    let bar = if opt.progress && opt.steps >= 2000 {
        let b = indicatif::ProgressBar::new(opt.steps);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} {bar:40} {pos}/{len} steps {per_sec} eta {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        Some(b)
    } else {
        None
    };
    // The run is a headless session (no streamed tools, no events); a recording
    // holds the node's outputs, stamped with simulated time from the wall clock at
    // the start.
    let mut s = Session::headless(sc.clone());
    let mesh_every = ((1.0 / (60.0 * sc.sim.params.dt)).round() as u64).max(1);
    let recorder = match &opt.record {
        Some(path) => {
            let info = RecordingInfo {
                command: "simulate".into(),
                namespace: "/palpate".into(),
                mesh_every,
                scene_path: opt.scene_path.clone().unwrap_or_default(),
                wall_clock: false,
                extra: Default::default(),
                viewer: !opt.no_viewer_topics,
                haptic: false,
            };
            let r =
                Recorder::start(path, &s, &info).map_err(|e| anyhow::anyhow!("--record: {e}"))?;
            Some(r)
        }
        None => None,
    };
    let base = crate::record::wall_ns();
    for k in 0..opt.steps {
        let t0 = Instant::now();
        let info = s.step().unwrap_or_default();
        times.push(t0.elapsed().as_secs_f64() * 1e6);
        if let Some(rec) = &recorder {
            rec.tick_outputs(
                &s,
                base + (s.sc.sim.state.time * 1e9).round() as u64,
                mesh_every,
            );
        }
        let sc = &s.sc;
        violated += info.violated_before as u64;
        limits += info.limits_before as u64;
        unconverged += info.unconverged as u64;
        slept += info.slept as u64;
        quarantined += info.quarantined as u64;
        let m = &sc.sim.model;
        max_strain = max_strain.max(crate::sim::constraints::max_strain(
            &m.springs,
            &sc.sim.state.x,
        ));
        if sc.sim.params.bending.is_some() || k + 1 == opt.steps {
            max_bend = max_bend.max(
                crate::sim::constraints::max_bend(sc.sim.rotation(), &m.springs, &sc.sim.state.x)
                    .to_degrees(),
            );
        }
        if let Some(w) = csv.as_mut() {
            for t in &sc.sim.contact.tools {
                let (f, tq) = (t.output.force, t.output.torque);
                w.row([
                    sc.sim.state.time.to_string(),
                    f[0].to_string(),
                    f[1].to_string(),
                    f[2].to_string(),
                    tq[0].to_string(),
                    tq[1].to_string(),
                    tq[2].to_string(),
                    t.output.depth.to_string(),
                    t.name.to_string(),
                ])?;
            }
        }
        if let Some(f) = frames.as_mut() {
            if (k + 1) % opt.vtu_every == 0 {
                f.write(&sc.sim, k + 1)?;
            }
        }
        if let Some(b) = &bar {
            b.inc(1);
        }
        if !sc.sim.state.is_finite() {
            break;
        }
    }
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    if let Some(f) = frames {
        f.finish()?;
    }
    *sc = s.sc;
    let recording = recorder.map(|r| {
        let mut extra = std::collections::BTreeMap::new();
        extra.insert("ticks".into(), s.tick.to_string());
        r.finish(extra)
    });
    if let Some(w) = csv {
        w.finish()?;
    }
    let meas = sc.sim.measure();
    let energy = sc.sim.energy();
    let plan = sc
        .sim
        .plan()
        .stages()
        .into_iter()
        .map(|s| s.name())
        .collect();
    let m = &sc.sim.model;
    let mut sorted = times.clone();
    sorted.sort_by(f64::total_cmp);
    let pct = |q: f64| {
        if sorted.is_empty() {
            0.0
        } else {
            sorted[((sorted.len() - 1) as f64 * q).round() as usize]
        }
    };
    let tool_force: Vec3 = sc.sim.contact.total_tool_force();
    let weight = sc.sim.params.gravity * m.total_mass;
    let residual = (sc.sim.support_reaction - tool_force + weight).norm();
    let scale = sc
        .sim
        .support_reaction
        .norm()
        .max(tool_force.norm())
        .max(weight.norm());
    Ok(Report {
        scene: sc.name.clone(),
        nodes: m.node_count(),
        tets: m.tets.nodes.len(),
        springs: m.springs.ends.len(),
        surface_triangles: m.mesh.surface.len(),
        fixed_nodes: m.fixed.iter().filter(|f| **f).count(),
        steps: sc.sim.state.steps,
        dt: sc.sim.params.dt,
        substeps: sc.sim.params.substeps,
        plan,
        simulated_time: sc.sim.state.time,
        step_time_us: TimeStats {
            median: pct(0.5),
            p99: pct(0.99),
            max: pct(1.0),
            mean: times.iter().sum::<f64>() / times.len().max(1) as f64,
        },
        max_strain,
        max_bend_deg: max_bend,
        final_max_strain: meas.max_strain,
        volume_change: meas.volume_change,
        inverted_tets: meas.inverted_tets,
        kinetic_energy: energy.kinetic,
        total_energy: energy.total(),
        finite: meas.finite,
        violated_before_projection: violated,
        limits_violated: limits,
        unconverged_substeps: unconverged,
        sleeping_steps: slept,
        quarantined_nodes: quarantined,
        support_reaction: sc.sim.support_reaction.into(),
        total_mass: m.total_mass,
        balance_residual: residual,
        balance_relative: if scale > 0.0 { residual / scale } else { 0.0 },
        tools: sc
            .sim
            .contact
            .tools
            .iter()
            .map(|t| ToolReport {
                name: t.name.clone(),
                force: t.output.force,
                torque: t.output.torque,
                filtered_force: t.output.filtered_force,
                max_force: t.counters.max_force,
                contact_points: t.output.contact_points,
                depth: t.output.depth,
                deep_penetration_steps: t.counters.deep_penetration_steps,
                limited_steps: t.counters.limited_steps,
            })
            .collect(),
        state_hash: format!("{:016x}", sc.sim.state.hash()),
        recording,
    })
}
