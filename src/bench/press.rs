//! The ball's press into the common block, mesh against model (`palpate bench
//! press`: `press.csv`, `press.svg`/`.png`).
//!
//! The ball (radius 8 mm) at depths of 0.5 to 5 mm into the top centre of the
//! common block (E = 5 kPa, nu = 0.45, base fixed, gravity off), on the block's
//! mesh of 5 mm cells and, with `--refine 2` or `3`, on refined copies (2.5 mm, and
//! 1.67 mm for the reference alone, at 5 mm deep; the static reference takes minutes
//! a depth there), each row one mesh and depth:
//! - `linear FEM + contact`: the static reference on that mesh
//!   ([`super::fem::StaticFem::solve_contact`], frictionless);
//! - `Neo-Hookean + contact`: the converged nonlinear statics of the material
//!   Palpate runs, with the same contact, on the 5 mm mesh
//!   ([`super::model_error::press_reference_nonlinear`]; not in `--quick`): the
//!   reference at depth, where the contact nodes take strains of 10 to 40 % and
//!   linear FEM is no longer the physics;
//! - `Hertz`: `4/3 E/(1 - nu^2) sqrt(R) d^1.5`, a half-space at small depth;
//! - `Palpate`: the recommended 1 kHz material (stable Neo-Hookean, symplectic
//!   Euler, the scene's damping and limits), the ball ramped to its depth over
//!   0.3 s and held 0.1 s; 2 substeps on the 5 mm mesh and 4 on the 2.5 mm one
//!   (the explicit step's limit halves with the cell); its force is the last
//!   step's, beside its spread over the last 50 ms (standard deviation over mean:
//!   the tick-to-tick chatter a hand would feel).
//!
//! The mesh's share of the error is the reference on the 5 mm mesh against the
//! reference on the finest; the model's share is Palpate against the reference on
//! the same mesh.
//!
//! A reference that does not converge (`press_reference`'s stop: a penetration
//! of 1e-4 of the largest displacement, an unbalanced force of 1e-4 of the tool's) is said on stderr,
//! with its mesh and depth, and left out of its row (NaN) and the plot; the study
//! goes on, so an hour of references is not lost to one of them.

use super::accuracy::run;
use super::model_error::{press_reference, press_reference_nonlinear};
use super::plot::{loglog, Series};
use super::table::Table;
use crate::scene::{self, Scenario};
use std::path::Path;

/// One row of `press.csv`.
#[derive(Debug, Clone)]
pub struct PressRow {
    /// Cell size of the mesh (m).
    pub cell: f64,
    /// Tetrahedra.
    pub tets: usize,
    /// Depth of the ball into the undeformed top (m).
    pub depth: f64,
    /// Static linear FEM with the same contact (N).
    pub reference: f64,
    /// The material's converged nonlinear statics with the same contact (N; NaN
    /// where not run).
    pub nonlinear: f64,
    /// Hertz's force (N).
    pub hertz: f64,
    /// Palpate's normal force (N; NaN where not run).
    pub palpate: f64,
    /// Palpate's lateral over normal force.
    pub lateral: f64,
    /// Palpate's normal force over the last 50 ms of the hold: standard deviation
    /// over mean ([`super::accuracy::Outcome::force_spread`]).
    pub spread: f64,
    /// Palpate's median step (ms per simulated ms).
    pub step_ms: f64,
}

/// The common block refined `k` times (1: 20 x 10 x 10 cells), the ball ramped to
/// `depth` over `ramp` seconds.
fn load(root: &Path, k: u32, depth: f64, substeps: u32, ramp: f64) -> anyhow::Result<Scenario> {
    let o = vec![
        "gravity=[0, 0, 0]".to_string(),
        format!("mesh.box.cells=[{}, {}, {}]", 20 * k, 10 * k, 10 * k),
        format!("solver.substeps={substeps}"),
        format!(
            "tools=[{{name: ball, shape: {{ball: {{radius: 0.008}}}}, trajectory: [{{t: 0, position: [0.05, 0.025, 0.058]}}, {{t: {ramp}, position: [0.05, 0.025, {}]}}]}}]",
            0.058 - depth
        ),
    ];
    Ok(scene::load_with(
        root.join("launch_configs/scenes/common_block.yaml"),
        &o,
    )?)
}

/// Runs the press study and writes its CSV and plot.
pub fn run_all(
    root: &Path,
    out: &Path,
    quick: bool,
    refine: u32,
    progress: &indicatif::ProgressBar,
) -> anyhow::Result<Vec<PressRow>> {
    let depths: &[f64] = if quick {
        &[0.002]
    } else {
        &[0.0005, 0.001, 0.002, 0.003, 0.004, 0.005]
    };
    // (refinement, substeps, run Palpate): the bundled mesh, then up to `refine`
    // times finer (the static reference on a refined mesh takes minutes a depth).
    let all: [(u32, u32, bool); 3] = [(1, 2, true), (2, 4, true), (3, 6, false)];
    let meshes: Vec<(u32, u32, bool)> = all
        .into_iter()
        .filter(|m| m.0 <= if quick { 1 } else { refine.max(1) })
        .collect();
    // The finest reference at the deepest press alone (324,000 tets).
    let depths_at = |k: u32| -> Vec<f64> {
        if k >= 3 && !quick {
            vec![0.005]
        } else {
            depths.to_vec()
        }
    };
    let (e, nu, radius) = (5e3f64, 0.45f64, 0.008f64);
    let t_end = if quick { 0.05 } else { 0.4 };
    let mut rows = Vec::new();
    for &(k, substeps, sim) in &meshes {
        for depth in depths_at(k) {
            progress.set_message(format!(
                "{} mm cells, {} mm deep",
                5.0 / k as f64,
                depth * 1e3
            ));
            let mut sc = load(root, k, depth, substeps, 0.75 * t_end)?;
            // A reference that does not converge is reported and left out (NaN),
            // not the end of the study: the rows already solved are written.
            let where_ = |what: &str, e: &dyn std::fmt::Display| {
                progress.suspend(|| {
                    eprintln!(
                        "{} mm cells, {} mm deep: {what} left out: {e}",
                        5.0 / k as f64,
                        depth * 1e3
                    )
                });
                f64::NAN
            };
            let reference = press_reference(&sc, t_end)
                .map(|r| r.force.z)
                .unwrap_or_else(|e| where_("the linear reference", &e));
            // The nonlinear statics take a minute or two a depth: the bundled mesh.
            let nonlinear = if k == 1 && !quick {
                press_reference_nonlinear(&sc, t_end)
                    .map(|r| r.force.z)
                    .unwrap_or_else(|e| where_("the Neo-Hookean statics", &e))
            } else {
                f64::NAN
            };
            let (palpate, lateral, spread, step_ms) = if sim {
                let o = run(&mut sc, t_end);
                let f = o.force_vec;
                (
                    if o.stable { o.force } else { f64::NAN },
                    (f.x * f.x + f.y * f.y).sqrt() / f.z.abs(),
                    o.force_spread,
                    o.step_ms,
                )
            } else {
                (f64::NAN, f64::NAN, f64::NAN, f64::NAN)
            };
            rows.push(PressRow {
                cell: 0.005 / k as f64,
                tets: sc.sim.model.tets.nodes.len(),
                depth,
                reference,
                nonlinear,
                hertz: 4.0 / 3.0 * e / (1.0 - nu * nu) * radius.sqrt() * depth.powf(1.5),
                palpate,
                lateral,
                spread,
                step_ms,
            });
            progress.inc(1);
        }
    }
    std::fs::create_dir_all(out)?;
    let mut w = Table::create(
        &out.join("press.csv"),
        "cell_m,tets,depth_m,linear_fem_contact_n,neo_hookean_contact_n,hertz_n,palpate_n,palpate_lateral_over_normal,palpate_force_spread,step_ms",
    )?;
    for r in &rows {
        w.row([
            r.cell.to_string(),
            r.tets.to_string(),
            r.depth.to_string(),
            format!("{:.6}", r.reference),
            format!("{:.6}", r.nonlinear),
            format!("{:.6}", r.hertz),
            format!("{:.6}", r.palpate),
            format!("{:.4e}", r.lateral),
            format!("{:.4e}", r.spread),
            format!("{:.4}", r.step_ms),
        ])?;
    }
    w.finish()?;
    let mut series = vec![Series {
        name: "Hertz (half-space)".into(),
        points: rows
            .iter()
            .filter(|r| r.cell == rows[0].cell)
            .map(|r| (r.depth * 1e3, r.hertz))
            .collect(),
    }];
    for &(k, _, sim) in &meshes {
        let cell = 0.005 / k as f64;
        let on = |r: &&PressRow| r.cell == cell;
        series.push(Series {
            name: format!("linear FEM + contact, {:.2} mm cells", cell * 1e3),
            points: rows
                .iter()
                .filter(on)
                .filter(|r| r.reference.is_finite())
                .map(|r| (r.depth * 1e3, r.reference))
                .collect(),
        });
        let nonlinear: Vec<(f64, f64)> = rows
            .iter()
            .filter(on)
            .filter(|r| r.nonlinear.is_finite())
            .map(|r| (r.depth * 1e3, r.nonlinear))
            .collect();
        if !nonlinear.is_empty() {
            series.push(Series {
                name: format!("Neo-Hookean statics + contact, {:.2} mm cells", cell * 1e3),
                points: nonlinear,
            });
        }
        if sim {
            series.push(Series {
                name: format!("Palpate neo_hookean, {:.2} mm cells", cell * 1e3),
                points: rows
                    .iter()
                    .filter(on)
                    .filter(|r| r.palpate.is_finite())
                    .map(|r| (r.depth * 1e3, r.palpate))
                    .collect(),
            });
        }
    }
    loglog(
        &out.join("press"),
        "Ball (R 8 mm) into the common block: force against depth",
        "depth (mm)",
        "normal force (N)",
        &series,
    )?;
    Ok(rows)
}

/// The number of rows [`run_all`] makes (for a progress bar).
pub fn count(quick: bool, refine: u32) -> usize {
    match (quick, refine) {
        (true, _) => 1,
        (false, 0 | 1) => 6,
        (false, 2) => 12,
        _ => 13,
    }
}
