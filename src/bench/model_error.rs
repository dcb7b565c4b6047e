//! Model error: each material and integrator against physics references, beside its
//! numerical error and its step time (`palpate bench accuracy`, `model_error.csv`).
//!
//! Cases (no tool, gravity, the common block's material E = 5 kPa, nu = 0.45,
//! rho = 1000 kg/m^3, base fixed, run 0.6 s to rest with the scene's drag):
//! - `block_six`: the common block, Kuhn six-tet split (`common_block.yaml`);
//! - `block_five`: the same block, five-tet split;
//! - `block_gmsh`: the same block meshed unstructured by Gmsh
//!   (`launch_configs/meshes/block_gmsh.msh`, 9,464 tets);
//! - `block_press`: the common block with the ball (radius 8 mm) pressed 5 mm into
//!   its top, gravity off: the tool force against Hertz's
//!   `F = 4/3 E/(1 - nu^2) sqrt(R) d^1.5` and the lateral force of a straight press.
//!
//! References, each on the very same mesh:
//! - `linear FEM`: small-strain linear elasticity, solved statically
//!   ([`super::fem::StaticFem`]), what any FEM engine reaches at that resolution;
//! - `neo_hookean statics`: the rest state of stable Neo-Hookean, backward Euler
//!   in steps of 10 ms with 4 quasi-Newton iterations and CG to 1e-9, run to rest
//!   (drag on), i.e. the
//!   minimum of that energy under gravity: converged nonlinear statics (for
//!   `block_press`, symplectic Euler at 16 substeps and 10 iterations, since contact
//!   acts after the implicit solve, not inside it);
//! - numerical error: against the same material run to rest by its converged
//!   setting (FEM: the same as above with its own energy; springs: 16 substeps and
//!   10 constraint iterations).
//!
//! Errors are RMS of the whole displacement field relative to the reference field's
//! RMS ([`super::fem::FieldError`]); drift is the top centre's sideways displacement
//! beyond the reference's, relative to its sag.

use super::accuracy::{csv_writer, run};
use super::fem::{FieldError, StaticFem};
use super::plot::{loglog, Series};
use crate::mesh::Vec3;
use crate::scene::{self, Scenario};
use std::path::Path;

/// One row of `model_error.csv`.
#[derive(Debug, Clone)]
pub struct ModelRow {
    /// Case.
    pub case: String,
    /// Material model.
    pub material: String,
    /// Integrator and setting.
    pub setting: String,
    /// Finite, no inverted tet, no quarantined node.
    pub stable: bool,
    /// Median step time (ms per simulated ms) on one thread.
    pub step_ms: f64,
    /// Numerical error (RMS field, relative) against the material's converged run.
    pub num_err: f64,
    /// Model error (RMS field, relative) against linear FEM.
    pub err_linear: f64,
    /// Model error (RMS field, relative) against converged Neo-Hookean statics.
    pub err_neo_hookean: f64,
    /// Top-centre drift beyond linear FEM's, relative to its sag.
    pub drift: f64,
    /// Sag error at the top centre against linear FEM.
    pub sag_err: f64,
    /// `block_press`: normal tool force (N); NaN otherwise.
    pub force: f64,
    /// `block_press`: Hertz's force at the same depth (N).
    pub hertz: f64,
    /// `block_press`: lateral over normal tool force.
    pub lateral: f64,
}

/// A setting: label, `--set` overrides.
type Setting = (&'static str, &'static str, Vec<&'static str>);

fn settings(quick: bool) -> Vec<Setting> {
    let be = |tol: &'static str| vec!["solver.integrator=backward_euler", "solver.substeps=1", tol];
    let mut v: Vec<Setting> = vec![
        (
            "springs",
            "symplectic Euler 4 sub, 4 it",
            vec!["solver.substeps=4", "constraints.iterations=4"],
        ),
        (
            "springs",
            "symplectic Euler 2 sub, 2 it",
            vec!["solver.substeps=2", "constraints.iterations=2"],
        ),
        (
            "neo_hookean",
            "symplectic Euler 4 sub, 4 it",
            vec!["solver.substeps=4", "constraints.iterations=4"],
        ),
        (
            "neo_hookean",
            "symplectic Euler 2 sub, 2 it",
            vec!["solver.substeps=2", "constraints.iterations=2"],
        ),
        (
            "corotated",
            "symplectic Euler 4 sub, 4 it",
            vec!["solver.substeps=4", "constraints.iterations=4"],
        ),
        (
            "corotated",
            "symplectic Euler 2 sub, 2 it",
            vec!["solver.substeps=2", "constraints.iterations=2"],
        ),
        (
            "corotated",
            "backward Euler 1 step, CG 1e-3",
            be("solver.cg_tolerance=1e-3"),
        ),
        (
            "corotated",
            "backward Euler 1 step, CG 1e-2",
            be("solver.cg_tolerance=1e-2"),
        ),
        (
            "neo_hookean",
            "backward Euler 1 step, CG 1e-3",
            be("solver.cg_tolerance=1e-3"),
        ),
    ];
    if quick {
        v.retain(|s| s.1.contains("4 sub") || s.1.contains("1e-2"));
    }
    v
}

fn load(root: &Path, case: &str, material: &str, set: &[&str]) -> anyhow::Result<Scenario> {
    let mut o: Vec<String> = vec![format!("material.model={material}")];
    match case {
        "block_six" => o.push("tools=[]".into()),
        "block_five" => o.extend(["tools=[]".into(), "mesh.box.split=five".into()]),
        "block_gmsh" => o.extend([
            "tools=[]".into(),
            "mesh={file: {path: ../meshes/block_gmsh.msh}}".into(),
        ]),
        "block_press" => o.push("gravity=[0, 0, 0]".into()),
        _ => anyhow::bail!("unknown case {case}"),
    }
    o.extend(set.iter().map(|s| s.to_string()));
    Ok(scene::load_with(
        root.join("launch_configs/scenes/common_block.yaml"),
        &o,
    )?)
}

const CONVERGED: [&str; 6] = [
    "solver.integrator=backward_euler",
    "solver.substeps=1",
    "solver.dt=0.01",
    "solver.newton_iterations=4",
    "solver.cg_tolerance=1e-9",
    "solver.cg_iterations=3000",
];

const EXPLICIT_CONVERGED: [&str; 2] = ["solver.substeps=16", "constraints.iterations=10"];

/// Runs every case and setting, writes `model_error.csv` and the Pareto plot
/// `model_error_pareto.svg`/`.png` (step time against model error against linear
/// FEM, one series per material and integrator), and returns the rows.
pub fn run_all(
    root: &Path,
    out: &Path,
    quick: bool,
    progress: &indicatif::ProgressBar,
) -> anyhow::Result<Vec<ModelRow>> {
    let steps = if quick { 0.04 } else { 0.6 };
    let cases: &[&str] = if quick {
        &["block_six"]
    } else {
        &["block_six", "block_five", "block_gmsh", "block_press"]
    };
    let probe = Vec3::new(0.05, 0.025, 0.05);
    let mut rows = Vec::new();
    for &case in cases {
        progress.set_message(format!("{case}: references"));
        let base = load(root, case, "corotated", &[])?;
        let x0 = base.sim.model.mesh.nodes.clone();
        let m = &base.sim.model;
        let linear = StaticFem::gravity_sag(m, 5e3, 0.45, base.sim.params.gravity).u;
        let mut converged = std::collections::HashMap::new();
        // Contact acts after the implicit solve, not in it: the press's converged
        // runs are explicit.
        let conv: &[&str] = if case == "block_press" {
            &EXPLICIT_CONVERGED
        } else {
            &CONVERGED
        };
        for mat in ["neo_hookean", "corotated"] {
            let mut sc = load(root, case, mat, conv)?;
            converged.insert(mat, run(&mut sc, steps).x);
        }
        let mut sc = load(root, case, "springs", &EXPLICIT_CONVERGED)?;
        converged.insert("springs", run(&mut sc, steps).x);
        let disp = |x: &[Vec3]| -> Vec<Vec3> { x.iter().zip(&x0).map(|(a, b)| a - b).collect() };
        let nh = disp(&converged["neo_hookean"]);
        for (material, label, set) in settings(quick) {
            progress.set_message(format!("{case}: {material}, {label}"));
            let mut sc = load(root, case, material, &set)?;
            let r = run(&mut sc, steps);
            let own = disp(&converged[material]);
            let fe = |u_ref: &[Vec3]| FieldError::of(&r.x, &x0, u_ref, probe);
            let lin = fe(&linear);
            let press = case == "block_press";
            let (e, nu, radius) = (5e3f64, 0.45f64, 0.008f64);
            rows.push(ModelRow {
                case: case.into(),
                material: material.into(),
                setting: label.into(),
                stable: r.stable,
                step_ms: r.step_ms,
                num_err: fe(&own).rms,
                err_linear: if press { f64::NAN } else { lin.rms },
                err_neo_hookean: fe(&nh).rms,
                drift: if press { f64::NAN } else { lin.drift },
                sag_err: if press { f64::NAN } else { lin.sag },
                force: if press { r.force } else { f64::NAN },
                hertz: if press {
                    4.0 / 3.0 * e / (1.0 - nu * nu) * radius.sqrt() * r.depth.max(0.0).powf(1.5)
                } else {
                    f64::NAN
                },
                lateral: if press {
                    (r.force_vec.x.powi(2) + r.force_vec.y.powi(2)).sqrt() / r.force.abs()
                } else {
                    f64::NAN
                },
            });
            progress.inc(1);
        }
    }
    std::fs::create_dir_all(out)?;
    let mut w = csv_writer(
        &out.join("model_error.csv"),
        "case,material,setting,stable,step_ms,num_err,err_vs_linear_fem,err_vs_neo_hookean_statics,drift_vs_linear_fem,sag_err_vs_linear_fem,tool_force_n,hertz_n,lateral_over_normal",
    )?;
    for r in &rows {
        use std::io::Write;
        writeln!(
            w,
            "{},{},{},{},{:.4},{:.4e},{:.4e},{:.4e},{:.4e},{:.4e},{:.5},{:.5},{:.4e}",
            r.case,
            r.material,
            r.setting,
            r.stable,
            r.step_ms,
            r.num_err,
            r.err_linear,
            r.err_neo_hookean,
            r.drift,
            r.sag_err,
            r.force,
            r.hertz,
            r.lateral
        )?;
    }
    drop(w);
    let mut series: Vec<Series> = Vec::new();
    for r in rows.iter().filter(|r| r.stable && r.err_linear.is_finite()) {
        let integ = if r.setting.starts_with("backward") {
            "backward Euler"
        } else {
            "symplectic Euler"
        };
        let name = format!("{}, {integ}", r.material);
        match series.iter_mut().find(|s| s.name == name) {
            Some(s) => s.points.push((r.step_ms, r.err_linear.max(1e-6))),
            None => series.push(Series {
                name,
                points: vec![(r.step_ms, r.err_linear.max(1e-6))],
            }),
        }
    }
    loglog(
        &out.join("model_error_pareto"),
        "Step time against model error (linear FEM, same mesh; each point a case and setting)",
        "ms per simulated ms (one thread)",
        "RMS displacement error against linear FEM (relative)",
        &series,
    )?;
    Ok(rows)
}

/// The number of rows [`run_all`] makes (for a progress bar).
pub fn count(quick: bool) -> usize {
    settings(quick).len() * if quick { 1 } else { 4 }
}
