//! `palpate bench speed`: step time against model size, per stage, and the cost of
//! each feature switched off one at a time.
//!
//! Models: box grids of 5 mm cells with the Kuhn split, from 480 to 96,000 tets (the
//! 20 x 10 x 10 and 40 x 20 x 20 blocks are the performance issue's common scenes):
//! E = 5 kPa, nu = 0.45, rho = 1000 kg/m^3, base fixed, gravity, every seed term on
//! (cubic-linear springs, damping, volume springs, length and bending constraints),
//! 1 ms steps of 4 substeps, 4 constraint iterations, a ball pressed 5 mm deep into
//! the top. One thread, and two for the main variants (the force pass on both cores;
//! same results bit for bit).

use super::plot::{loglog, Series};
use super::table::Table;
use crate::scene::{self, Scenario};
use crate::sim::{Stage, StageTimes};
use std::path::Path;
use std::time::Instant;

/// The variants also measured with the force pass on two threads.
pub const TWO_THREAD_VARIANTS: [&str; 2] = ["all on", "no tool"];

/// The variants measured for each size.
pub const VARIANTS: [&str; 8] = [
    "all on",
    "no tool",
    "tool far",
    "damping off",
    "volume off",
    "length off",
    "bending off",
    "constraints off",
];

fn block(cells: [usize; 3], variant: &str) -> anyhow::Result<Scenario> {
    let size = cells.map(|c| c as f64 * 0.005);
    let damping = if variant == "damping off" {
        ""
    } else {
        "  damping: { b0: 0.002, b1: 0 }\n"
    };
    let volume = if variant == "volume off" {
        ""
    } else {
        "  poisson_ratio: 0.45\n"
    };
    let length = if variant == "length off" || variant == "constraints off" {
        ""
    } else {
        "  length: { tau0: 0.2 }\n"
    };
    let bending = if variant == "bending off" || variant == "constraints off" {
        ""
    } else {
        "  bending: { delta0_deg: 30, mode: world }\n"
    };
    let z = if variant == "tool far" {
        size[2] + 1.0
    } else {
        size[2] + 0.008 - 0.005
    };
    let tool = if variant == "no tool" {
        String::new()
    } else {
        format!("tools:\n  - name: probe\n    shape: {{ ball: {{ radius: 0.008 }} }}\n    trajectory:\n      - {{ t: 0, position: [{}, {}, {z}] }}\n", size[0] / 2.0, size[1] / 2.0)
    };
    let text = format!(
        "name: speed
mesh:
  box: {{ min: [0, 0, 0], max: [{}, {}, {}], cells: [{}, {}, {}] }}
mass: {{ density: 1000 }}
fixed:
  - plane: {{ point: [0, 0, 0], normal: [0, 0, 1], tolerance: 1.0e-9 }}
material:
  young_modulus: 5000
{volume}  spring: {{ law: cubic_linear, k1: 1, k2: 2.0e5, dl_c: 1.0e-3 }}
{damping}  drag: 20
constraints:
{length}{bending}  iterations: 4
solver: {{ dt: 0.001, substeps: 4 }}
gravity: [0, 0, -9.81]
{tool}",
        size[0], size[1], size[2], cells[0], cells[1], cells[2]
    );
    Ok(scene::from_str(&text, "speed", Path::new("."))?)
}

/// One measurement.
#[derive(Debug, Clone)]
pub struct Row {
    /// Tetrahedra.
    pub tets: usize,
    /// Variant.
    pub variant: &'static str,
    /// Threads of the force pass.
    pub threads: usize,
    /// Median step time (ms) = ms per simulated ms.
    pub step_ms: f64,
    /// Tetrahedron-steps per second.
    pub tet_steps_per_s: f64,
    /// Mean per-stage times per step (ms).
    pub stages: StageTimes,
}

/// Times `steps` steps of `sc` (tools driven): the median step (ms) and the mean
/// time of each stage per step (ms).
fn measure(sc: &mut Scenario, steps: usize) -> (f64, StageTimes) {
    sc.sim.profile = Some(StageTimes::default());
    let mut times = Vec::with_capacity(steps);
    for _ in 0..steps {
        sc.drive_tools();
        let t = Instant::now();
        sc.sim.step();
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let p = sc.sim.profile.take().unwrap_or_default();
    (times[times.len() / 2] * 1e3, p.scaled(1e3 / steps as f64))
}

/// The stage columns of the CSV files: `external_ms,...,velocity_ms`, one per
/// [`Stage`] in the order of a substep.
fn stage_columns() -> String {
    Stage::ALL.map(|s| format!("{}_ms", s.name())).join(",")
}

/// The stage times as CSV fields, with `digits` decimals (all of them for `None`).
fn stage_fields(s: &StageTimes, digits: Option<usize>) -> Vec<String> {
    s.iter()
        .map(|(_, v)| match digits {
            Some(d) => format!("{v:.d$}"),
            None => v.to_string(),
        })
        .collect()
}

/// Runs the sizes, writes `speed.csv` and `speed.svg/png`.
pub fn run_sizes(
    out: &Path,
    sizes: &[[usize; 3]],
    steps: usize,
    progress: &indicatif::ProgressBar,
) -> anyhow::Result<Vec<Row>> {
    let mut rows = Vec::new();
    for &cells in sizes {
        let runs = VARIANTS
            .iter()
            .map(|v| (*v, 1))
            .chain(TWO_THREAD_VARIANTS.iter().map(|v| (*v, 2)));
        for (variant, threads) in runs {
            progress.set_message(format!("{cells:?} {variant} x{threads}"));
            let mut sc = block(cells, variant)?;
            sc.sim
                .set_threads(threads)
                .map_err(|e| anyhow::anyhow!(e))?;
            // Settle into contact first, then measure.
            for _ in 0..steps.min(20) {
                sc.drive_tools();
                sc.sim.step();
            }
            let (step_ms, stages) = measure(&mut sc, steps);
            let tets = sc.sim.model.tets.nodes.len();
            rows.push(Row {
                tets,
                variant,
                threads,
                step_ms,
                tet_steps_per_s: tets as f64 / (step_ms * 1e-3),
                stages,
            });
            progress.inc(1);
        }
    }
    let mut w = Table::create(
        &out.join("speed.csv"),
        &format!(
            "tets,variant,threads,step_ms,ms_per_simulated_ms,tet_steps_per_s,{}",
            stage_columns()
        ),
    )?;
    for r in &rows {
        let head = [
            r.tets.to_string(),
            r.variant.to_string(),
            r.threads.to_string(),
            r.step_ms.to_string(),
            r.step_ms.to_string(),
            r.tet_steps_per_s.to_string(),
        ];
        w.row(head.into_iter().chain(stage_fields(&r.stages, None)))?;
    }
    w.finish()?;
    let series: Vec<Series> = VARIANTS
        .iter()
        .map(|v| Series {
            name: v.to_string(),
            points: rows
                .iter()
                .filter(|r| r.variant == *v && r.threads == 1)
                .map(|r| (r.tets as f64, r.step_ms))
                .collect(),
        })
        .collect();
    loglog(
        &out.join("speed"),
        "Step time (1 ms simulated, 4 substeps) against model size, one thread",
        "tetrahedra",
        "ms per simulated ms",
        &series,
    )?;
    Ok(rows)
}

/// Default sizes: 480 to 96,000 tets.
pub fn full_sizes() -> Vec<[usize; 3]> {
    vec![
        [4, 4, 5],
        [10, 5, 5],
        [20, 10, 10],
        [24, 12, 12],
        [40, 20, 20],
    ]
}

/// The material, integrator and solver settings of the common scene that
/// [`run_settings`] measures: `(material, integrator, substeps, iterations)`
/// (backward Euler with CG to 1e-2).
pub const SETTINGS: &[(&str, &str, u32, u32)] = &[
    ("springs", "symplectic_euler", 4, 4),
    ("springs", "symplectic_euler", 2, 2),
    ("springs", "symplectic_euler", 2, 1),
    ("neo_hookean", "symplectic_euler", 4, 4),
    ("neo_hookean", "symplectic_euler", 2, 2),
    ("corotated", "symplectic_euler", 4, 4),
    ("corotated", "backward_euler", 1, 4),
    ("neo_hookean", "backward_euler", 1, 4),
];

/// One measurement of the common scene at a solver setting.
#[derive(Debug, Clone)]
pub struct SettingRow {
    /// Tetrahedra.
    pub tets: usize,
    /// Material model (`springs`, `corotated`, `neo_hookean`).
    pub material: &'static str,
    /// Integrator (`symplectic_euler`, `backward_euler`).
    pub integrator: &'static str,
    /// Whether the ball presses 5 mm (else no tool).
    pub ball: bool,
    /// Substeps per 1 ms step.
    pub substeps: u32,
    /// Constraint iterations.
    pub iterations: u32,
    /// Threads.
    pub threads: usize,
    /// Median ms per simulated ms.
    pub step_ms: f64,
    /// Mean per-stage times per step (ms).
    pub stages: StageTimes,
}

/// The common scene (`launch_configs/scenes/common_block.yaml`, 12,000 tets) and its
/// larger version (40 x 20 x 20 cells of 5 mm, 96,000 tets) at the materials,
/// integrators and solver settings that matter for 1 kHz ([`SETTINGS`]; the larger
/// one for the springs and neo_hookean at 2 substeps only), with the ball pressing 5 mm and without it, on one and two
/// threads; writes `speed_settings.csv`. The error of each setting is measured by
/// `palpate bench accuracy` (scene `common_block`).
pub fn run_settings(
    root: &Path,
    out: &Path,
    large: bool,
    steps: usize,
    progress: &indicatif::ProgressBar,
) -> anyhow::Result<Vec<SettingRow>> {
    let path = root.join("launch_configs/scenes/common_block.yaml");
    let mut rows = Vec::new();
    let sizes: &[bool] = if large { &[false, true] } else { &[false] };
    for &big in sizes {
        for &(material, integrator, substeps, iterations) in SETTINGS {
            if big && !(material == "springs" || (material == "neo_hookean" && substeps == 2)) {
                // The 96,000-tet block: the springs and the recommended FEM setting.
                continue;
            }
            for ball in [true, false] {
                for threads in [1usize, 2] {
                    let mut set = vec![
                        format!("material.model={material}"),
                        format!("solver.integrator={integrator}"),
                        format!("solver.substeps={substeps}"),
                        format!("constraints.iterations={iterations}"),
                        format!("solver.threads={threads}"),
                    ];
                    if integrator == "backward_euler" {
                        set.push("solver.cg_tolerance=1e-2".into());
                    }
                    if big {
                        set.push("mesh.box.max=[0.2, 0.1, 0.1]".into());
                        set.push("mesh.box.cells=[40, 20, 20]".into());
                        set.push("tools[0].trajectory=[{t: 0.0, position: [0.1, 0.05, 0.108]}, {t: 0.5, position: [0.1, 0.05, 0.103]}]".into());
                    }
                    let mut sc = scene::load_with(&path, &set)?;
                    if !ball {
                        sc.sim.contact.tools.clear();
                        sc.trajectories.clear();
                        sc.pose_timeouts.clear();
                    }
                    // The press (0.5 s), then measure while the ball holds.
                    let warm = if steps < 20 {
                        20
                    } else if big {
                        520
                    } else {
                        600
                    };
                    for _ in 0..warm {
                        sc.drive_tools();
                        sc.sim.step();
                    }
                    let n = if big { (steps / 3).max(3) } else { steps };
                    let (step_ms, stages) = measure(&mut sc, n);
                    rows.push(SettingRow {
                        tets: sc.sim.model.tets.nodes.len(),
                        material,
                        integrator,
                        ball,
                        substeps,
                        iterations,
                        threads,
                        step_ms,
                        stages,
                    });
                    progress.inc(1);
                }
            }
        }
    }
    let mut w = Table::create(
        &out.join("speed_settings.csv"),
        &format!(
            "tets,material,integrator,ball_5mm,substeps,iterations,threads,ms_per_simulated_ms,{}",
            stage_columns()
        ),
    )?;
    for r in &rows {
        let head = [
            r.tets.to_string(),
            r.material.to_string(),
            r.integrator.to_string(),
            r.ball.to_string(),
            r.substeps.to_string(),
            r.iterations.to_string(),
            r.threads.to_string(),
            format!("{:.4}", r.step_ms),
        ];
        w.row(head.into_iter().chain(stage_fields(&r.stages, Some(4))))?;
    }
    Ok(rows)
}
