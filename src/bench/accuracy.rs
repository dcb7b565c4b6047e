//! `palpate bench accuracy`: run time against error for each solver setting.
//!
//! For each standard scene and each setting (substeps per 1 ms step, constraint
//! iterations) the scene runs to its quasi-static end state and reports the wall time
//! per simulated second and its errors:
//! - numerical: against the same model integrated with a much smaller substep and
//!   more iterations (RMS node displacement relative to the largest displacement, and
//!   the tool force);
//! - model: against independent references of the material: Euler-Bernoulli tip
//!   deflection and the static FEM solution ([`super::fem`]) for the cantilever, the
//!   Hertz force for the ball indentation.

use super::fem::StaticFem;
use super::plot::{loglog, Series};
use super::table::Table;
use crate::mesh::Vec3;
use crate::scene::{self, Scenario};
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// One row of `accuracy.csv`.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Scene.
    pub scene: String,
    /// Setting label.
    pub setting: String,
    /// Step (s).
    pub dt: f64,
    /// Substeps per step.
    pub substeps: u32,
    /// Constraint iterations.
    pub iterations: u32,
    /// Finite and bounded to the end.
    pub stable: bool,
    /// Wall seconds per simulated second.
    pub wall_per_sim_s: f64,
    /// Median step time (ms).
    pub step_ms: f64,
    /// RMS node displacement error against the fine reference, relative to the
    /// reference's largest displacement.
    pub disp_err: f64,
    /// Tool-force error against the fine reference (relative), if the scene has a tool.
    pub force_err: f64,
    /// The scene's model quantity (tip deflection in m, or tool force in N).
    pub quantity: f64,
    /// The analytic reference of that quantity (Euler-Bernoulli or Hertz).
    pub analytic: f64,
    /// The FEM reference of that quantity (cantilever only; NaN otherwise).
    pub fem: f64,
}

/// What a run to its end state gave.
pub struct Outcome {
    /// Final positions.
    pub x: Vec<Vec3>,
    /// Normal (z) force of the first tool (N; NaN without a tool).
    pub force: f64,
    /// Its whole force (N; NaN without a tool).
    pub force_vec: Vec3,
    /// Its depth in the tissue (m; NaN without a tool).
    pub depth: f64,
    /// Finite, no quarantined node, no inverted tet.
    pub stable: bool,
    /// Wall seconds of the run.
    pub wall: f64,
    /// Simulated seconds.
    pub sim: f64,
    /// Median step (ms).
    pub step_ms: f64,
    /// The first tool's normal force over the run's last 50 steps: its standard
    /// deviation relative to its mean (tick-to-tick chatter a hand would feel;
    /// NaN without a tool).
    pub force_spread: f64,
}

/// Steps at the end of a run over which [`Outcome::force_spread`] is taken.
const SPREAD_STEPS: usize = 50;

/// Runs a scene for `sim_time` simulated seconds, driving its tools, timing each step.
pub fn run(sc: &mut Scenario, sim_time: f64) -> Outcome {
    let steps = (sim_time / sc.sim.params.dt).round() as usize;
    let mut times = Vec::with_capacity(steps);
    let mut forces = Vec::with_capacity(steps);
    let t0 = Instant::now();
    let mut stable = true;
    for _ in 0..steps {
        sc.drive_tools();
        let t = Instant::now();
        let info = sc.sim.step();
        times.push(t.elapsed().as_secs_f64());
        if let Some(t) = sc.sim.contact.tools.first() {
            forces.push(t.output.force[2]);
        }
        if info.quarantined > 0 || !sc.sim.state.is_finite() {
            stable = false;
            break;
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    times.sort_by(f64::total_cmp);
    let (force_vec, depth) = sc
        .sim
        .contact
        .tools
        .first()
        .map(|t| (Vec3::from(t.output.force), t.output.depth))
        .unwrap_or((Vec3::repeat(f64::NAN), f64::NAN));
    let m = sc.sim.measure();
    if m.inverted_tets > 0 {
        stable = false;
    }
    Outcome {
        x: sc.sim.state.x.clone(),
        force: force_vec.z,
        force_vec,
        depth,
        stable,
        wall,
        sim: sc.sim.state.time,
        step_ms: times.get(times.len() / 2).copied().unwrap_or(0.0) * 1e3,
        force_spread: spread(&forces[forces.len().saturating_sub(SPREAD_STEPS)..]),
    }
}

/// The standard deviation of `v` relative to the magnitude of its mean (NaN when
/// empty).
pub fn spread(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|f| (f - mean).powi(2)).sum::<f64>() / n;
    var.sqrt() / mean.abs()
}

fn rms_err(x: &[Vec3], xr: &[Vec3], x0: &[Vec3]) -> f64 {
    let max_disp = xr
        .iter()
        .zip(x0)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max)
        .max(1e-300);
    let ms = x
        .iter()
        .zip(xr)
        .map(|(a, b)| (a - b).norm_squared())
        .sum::<f64>()
        / x.len() as f64;
    ms.sqrt() / max_disp
}

/// A solver setting: (substeps per step, constraint iterations).
pub type Setting = (u32, u32);

/// One scene of a plan: (scene name, simulated seconds, settings, reference setting).
pub type ScenePlan = (&'static str, f64, Vec<Setting>, Setting);

/// The scenes and settings of one run of the harness.
pub struct Plan {
    /// The scenes.
    pub scenes: Vec<ScenePlan>,
}

impl Plan {
    /// The default plan (a few minutes here).
    pub fn full() -> Plan {
        Plan {
            scenes: vec![
                (
                    "cantilever",
                    0.6,
                    vec![(5, 1), (10, 1), (20, 1), (20, 10), (40, 1), (80, 1)],
                    (160, 20),
                ),
                (
                    "box_indent",
                    1.6,
                    vec![
                        (1, 1),
                        (2, 1),
                        (2, 4),
                        (4, 1),
                        (4, 4),
                        (4, 10),
                        (8, 1),
                        (8, 10),
                    ],
                    (32, 20),
                ),
                (
                    "seed_probe",
                    20.0,
                    vec![(1, 1), (1, 10), (1, 50), (2, 10), (4, 10), (8, 10)],
                    (32, 50),
                ),
                (
                    "box20k_indent",
                    1.0,
                    vec![(2, 1), (4, 1), (4, 4), (8, 1)],
                    (32, 10),
                ),
                (
                    "common_block",
                    0.6,
                    vec![(1, 1), (1, 4), (2, 1), (2, 2), (2, 4), (4, 1), (4, 4)],
                    (32, 10),
                ),
            ],
        }
    }
    /// One small point of each scene (a smoke test of the harness for CI).
    pub fn quick() -> Plan {
        Plan {
            scenes: vec![
                ("cantilever", 0.05, vec![(20, 1)], (40, 2)),
                ("box_indent", 0.05, vec![(4, 1)], (8, 2)),
                ("seed_probe", 1.0, vec![(1, 10)], (2, 10)),
            ],
        }
    }
}

/// Loads a harness scene: a bundled scene (`box20k_indent` among them), or
/// `seed_probe` (the seed example with its load removed and a ball of radius 8 mm
/// pressed 2 mm into its top over 5 s).
pub fn load_scene(root: &Path, name: &str) -> anyhow::Result<Scenario> {
    let dir = root.join("launch_configs/scenes");
    if name == "seed_probe" {
        let text = std::fs::read_to_string(dir.join("seed_example.yaml"))?;
        let cut = text.find("loads:").unwrap_or(text.len());
        let text = format!("{}tools:\n  - name: probe\n    shape: {{ ball: {{ radius: 8 }} }}\n    trajectory:\n      - {{ t: 0, position: [0, 0, 28.5] }}\n      - {{ t: 5, position: [0, 0, 26] }}\n", &text[..cut]);
        return Ok(scene::from_str(&text, "seed_probe", &dir)?);
    }
    Ok(scene::load(dir.join(format!("{name}.yaml")))?)
}

fn with(mut sc: Scenario, substeps: u32, iterations: u32) -> Scenario {
    sc.sim.params.substeps = substeps;
    sc.sim.params.iterations = iterations;
    sc
}

/// Tip deflection of the cantilever: mean z displacement of the nodes at the free end.
fn tip(x: &[Vec3], x0: &[Vec3]) -> f64 {
    let lmax = x0.iter().map(|p| p.x).fold(f64::MIN, f64::max);
    let ids: Vec<usize> = (0..x0.len())
        .filter(|&i| (x0[i].x - lmax).abs() < 1e-9)
        .collect();
    ids.iter().map(|&i| x[i].z - x0[i].z).sum::<f64>() / ids.len() as f64
}

/// Analytic and FEM references of a scene's model quantity.
fn references(sc: &Scenario, depth: f64) -> (f64, f64) {
    let f = &sc.file;
    let e = f.material.young_modulus.unwrap_or(f64::NAN);
    let nu = f.material.poisson_ratio.unwrap_or(0.25);
    match sc.name.as_str() {
        "cantilever" => {
            let eb =
                super::model_error::euler_bernoulli_tip(&sc.sim.model, e, sc.sim.params.gravity);
            let fem = StaticFem::new(&sc.sim.model.mesh, e, nu, &sc.sim.model.fixed);
            let forces: Vec<Vec3> = sc
                .sim
                .model
                .mass
                .iter()
                .map(|m| sc.sim.params.gravity * *m)
                .collect();
            let sol = fem.solve(&forces, 1e-10, 20_000);
            let xf: Vec<Vec3> = sc
                .sim
                .model
                .mesh
                .nodes
                .iter()
                .zip(&sol.u)
                .map(|(p, u)| p + u)
                .collect();
            (eb, tip(&xf, &sc.sim.model.mesh.nodes))
        }
        "box_indent" | "box20k_indent" | "common_block" => {
            let r = match &f.tools[0].shape {
                crate::contact::ShapeSpec::Ball { radius } => *radius,
                _ => f64::NAN,
            };
            let e_star = e / (1.0 - nu * nu);
            (4.0 / 3.0 * e_star * r.sqrt() * depth.powf(1.5), f64::NAN)
        }
        _ => (f64::NAN, f64::NAN),
    }
}

/// Runs the plan, writes `accuracy.csv`, `calibration.csv` and the Pareto plot, and
/// returns the rows.
pub fn run_plan(
    root: &Path,
    out: &Path,
    plan: &Plan,
    progress: &indicatif::ProgressBar,
) -> anyhow::Result<Vec<Row>> {
    let mut rows = Vec::new();
    for (name, sim_time, settings, reference) in &plan.scenes {
        progress.set_message(format!("{name}: reference"));
        let mut ref_sc = with(load_scene(root, name)?, reference.0, reference.1);
        let r = run(&mut ref_sc, *sim_time);
        let x0 = ref_sc.sim.model.mesh.nodes.clone();
        let depth = ref_sc
            .sim
            .contact
            .tools
            .first()
            .map(|t| t.output.depth)
            .unwrap_or(0.0);
        let (analytic, fem) = references(&ref_sc, depth);
        let quantity = |o: &Outcome| {
            if *name == "cantilever" {
                tip(&o.x, &x0)
            } else {
                o.force
            }
        };
        let dt = ref_sc.sim.params.dt;
        rows.push(Row {
            scene: name.to_string(),
            setting: format!("reference {}x{}", reference.0, reference.1),
            dt,
            substeps: reference.0,
            iterations: reference.1,
            stable: r.stable,
            wall_per_sim_s: r.wall / r.sim,
            step_ms: r.step_ms,
            disp_err: 0.0,
            force_err: 0.0,
            quantity: quantity(&r),
            analytic,
            fem,
        });
        progress.inc(1);
        for &(sub, it) in settings {
            progress.set_message(format!("{name}: {sub} substeps, {it} iterations"));
            let mut sc = with(load_scene(root, name)?, sub, it);
            let o = run(&mut sc, *sim_time);
            let force_err = if r.force.is_finite() && r.force.abs() > 0.0 {
                (o.force - r.force).abs() / r.force.abs()
            } else {
                f64::NAN
            };
            rows.push(Row {
                scene: name.to_string(),
                setting: format!("{sub} substeps, {it} iter"),
                dt,
                substeps: sub,
                iterations: it,
                stable: o.stable,
                wall_per_sim_s: o.wall / o.sim.max(1e-12),
                step_ms: o.step_ms,
                disp_err: if o.stable {
                    rms_err(&o.x, &r.x, &x0)
                } else {
                    f64::INFINITY
                },
                force_err: if o.stable { force_err } else { f64::INFINITY },
                quantity: if o.stable { quantity(&o) } else { f64::NAN },
                analytic,
                fem,
            });
            progress.inc(1);
        }
    }
    std::fs::create_dir_all(out)?;
    let mut w = Table::create(&out.join("accuracy.csv"), "scene,setting,dt,substeps,iterations,stable,wall_per_sim_s,step_ms,disp_err,force_err,quantity,analytic,fem")?;
    for r in &rows {
        w.row([
            r.scene.to_string(),
            r.setting.to_string(),
            r.dt.to_string(),
            r.substeps.to_string(),
            r.iterations.to_string(),
            r.stable.to_string(),
            r.wall_per_sim_s.to_string(),
            r.step_ms.to_string(),
            r.disp_err.to_string(),
            r.force_err.to_string(),
            r.quantity.to_string(),
            r.analytic.to_string(),
            r.fem.to_string(),
        ])?;
    }
    w.finish()?;
    let series: Vec<Series> = plan
        .scenes
        .iter()
        .map(|(name, ..)| Series {
            name: name.to_string(),
            points: rows
                .iter()
                .filter(|r| r.scene == *name && r.stable && !r.setting.starts_with("reference"))
                .map(|r| (r.wall_per_sim_s, r.disp_err.max(1e-12)))
                .collect(),
        })
        .collect();
    loglog(
        &out.join("pareto"),
        "Run time against error (each point a solver setting)",
        "wall seconds per simulated second",
        "RMS displacement error (relative)",
        &series,
    )?;
    Ok(rows)
}

/// Calibrated springs against FEM and Euler-Bernoulli on the cantilever: tip
/// deflection for each calibration method. Writes `calibration.csv`.
pub fn calibration(
    root: &Path,
    out: &Path,
    sim_time: f64,
) -> anyhow::Result<Vec<(String, f64, f64, f64)>> {
    let mut res = Vec::new();
    for label in ["lloyd", "van_gelder"] {
        let dir = root.join("launch_configs/scenes");
        let text = std::fs::read_to_string(dir.join("cantilever.yaml"))?.replace(
            "  poisson_ratio: 0.45\n",
            &format!("  poisson_ratio: 0.45\n  calibration: {label}\n"),
        );
        let mut sc = scene::from_str(&text, "cantilever", &dir)?;
        let o = run(&mut sc, sim_time);
        let x0 = sc.sim.model.mesh.nodes.clone();
        let (eb, fem) = references(&sc, 0.0);
        res.push((label.to_string(), tip(&o.x, &x0), fem, eb));
    }
    let mut w = Table::create(
        &out.join("calibration.csv"),
        "calibration,msm_tip_m,fem_tip_m,euler_bernoulli_tip_m,err_vs_fem,err_vs_eb",
    )?;
    for (l, m, f, e) in &res {
        w.row([
            l.clone(),
            m.to_string(),
            f.to_string(),
            e.to_string(),
            (m / f - 1.0).to_string(),
            (m / e - 1.0).to_string(),
        ])?;
    }
    w.finish()?;
    Ok(res)
}
