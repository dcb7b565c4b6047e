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
//!   its top, gravity off: the tool force against the static FEM reference with the
//!   same (node) contact and against Hertz's `F = 4/3 E/(1 - nu^2) sqrt(R) d^1.5`
//!   (a half-space, depth << radius: not this case, shown for scale; `palpate bench
//!   press` separates mesh from model), and the lateral force of a straight press;
//! - `block_compress`: large strain: a rigid plate wider than the block lowered
//!   10 mm onto its top (20 % compression, frictionless), gravity off, the length
//!   limit lifted to 50 % strain; against converged Neo-Hookean statics (linear
//!   FEM does not apply);
//! - `organ_sag` and `organ_press`: the mesh `palpate mesh from-image` made of a
//!   real label (label 6 of the frog tissue map, `organ_probe.yaml`: 8,244 tets,
//!   a smoothed voxel boundary, E = 5.2 kPa, bottom 8 mm fixed), under a fortieth of
//!   gravity (a 0.055 mm sag: small strain, linear FEM's regime; the FEM materials'
//!   difference from linear FEM grows in proportion to the load, 4x at a tenth of
//!   gravity, and at full gravity this tall, narrow-based shape folds over), and
//!   with the scene's ball
//!   (radius 6 mm) pressed 2 mm into its top, frictionless, gravity off. The scene's
//!   own setting (8 substeps, for its shortest edges of 0.95 mm) is among the
//!   settings. The press runs 1.2 s: it creeps after its 0.4 s ramp, and at 0.6 s
//!   every explicit setting, its converged run included, was still 5 % over the
//!   Neo-Hookean statics with contact (which then read as 0.09 % of numerical
//!   error);
//! - `cantilever`: a slender beam (100 x 10 x 10 mm, 20 x 2 x 2 cells of 5 mm, Kuhn
//!   split; E = 500 kPa, nu = 0.45, `cantilever.yaml`) fixed at one end, under a
//!   tenth of gravity (tip deflection 3 % of its length: small strain), run 1 s;
//!   besides linear FEM on the same mesh, Euler-Bernoulli's tip deflection
//!   `q L^4 / (8 E I)` (computed from the mesh's mass and bounds; slenderness 10,
//!   where Timoshenko's shear term adds 1.2 %) and linear FEM on a copy refined four
//!   times (80 x 8 x 8 cells), so that the mesh's error (linear tets lock in
//!   bending) is seen apart from the model's. Its explicit settings take 20
//!   substeps (the stiffer material).
//!
//! References, each on the very same mesh:
//! - `linear FEM`: small-strain linear elasticity, solved statically
//!   ([`super::fem::StaticFem`]), what any FEM engine reaches at that resolution;
//!   for `block_press` with the ball at its final pose as a frictionless rigid
//!   contact ([`super::fem::StaticFem::solve_contact`]);
//! - `neo_hookean statics`: the rest state of stable Neo-Hookean, backward Euler
//!   in steps of 10 ms with 4 quasi-Newton iterations and CG to 1e-9, run to rest
//!   (drag on), i.e. the
//!   minimum of that energy under gravity: converged nonlinear statics (contact in
//!   the solve, [`crate::sim::implicit`]; for the presses, `block_press` and
//!   `organ_press`, the static solve with the same contact,
//!   [`press_reference_nonlinear`]);
//! - numerical error: against the same material run to rest by its converged
//!   setting (FEM: the same as above with its own energy; springs: 16 substeps and
//!   10 constraint iterations).
//!
//! Errors are RMS of the whole displacement field relative to the reference field's
//! RMS ([`super::fem::FieldError`]); drift is the top centre's sideways displacement
//! beyond the reference's, relative to its sag.

use super::accuracy::run;
use super::fem::{FieldError, StaticFem};
use super::plot::{loglog, Series};
use super::table::Table;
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
    /// The probe node's z displacement (m): the top centre, or the cantilever's tip.
    pub probe_dz: f64,
    /// `cantilever`: Euler-Bernoulli's tip deflection (m); NaN otherwise.
    pub analytic_dz: f64,
    /// `cantilever`: linear FEM's tip deflection on the mesh refined four times (m).
    pub refined_dz: f64,
    /// The press cases: normal tool force (N); NaN otherwise.
    pub force: f64,
    /// `block_press`: Hertz's force at the same depth (N); NaN otherwise.
    pub hertz: f64,
    /// The press cases: the static linear FEM reference's force with the same contact (N).
    pub ref_force: f64,
    /// `block_press`: the Neo-Hookean statics' force with the same contact (N); NaN
    /// otherwise.
    pub nh_force: f64,
    /// The press cases: lateral over normal tool force.
    pub lateral: f64,
    /// The press cases: the static reference's lateral over normal force (0 on a
    /// symmetric block; the organ's top is sloped under the ball).
    pub ref_lateral: f64,
}

/// A setting: label, `--set` overrides.
type Setting = (&'static str, &'static str, Vec<&'static str>);

fn settings(quick: bool, case: &str) -> Vec<Setting> {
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
    if case.starts_with("organ") {
        // The image mesh's shortest edges (0.95 mm) need its scene's 8 substeps.
        for material in ["springs", "neo_hookean", "corotated"] {
            v.push((
                material,
                "symplectic Euler 8 sub, 8 it",
                vec!["solver.substeps=8", "constraints.iterations=8"],
            ));
        }
    }
    if case == "cantilever" {
        // A hundred times the block's stiffness: explicit steps need 20 substeps.
        v.retain(|s| s.1.starts_with("backward"));
        for material in ["springs", "neo_hookean", "corotated"] {
            v.push((
                material,
                "symplectic Euler 20 sub, 2 it",
                vec!["solver.substeps=20", "constraints.iterations=2"],
            ));
        }
    }
    if quick {
        v.retain(|s| s.1.contains("4 sub") || s.1.contains("20 sub") || s.1.contains("1e-2"));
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
        "block_compress" => o.extend([
            "gravity=[0, 0, 0]".into(),
            // The bundled 20 % length limit clamps at 20 % compression (10.3 N on
            // the plate against 7.2 N with it at 50 %): a guard, not the material.
            "constraints.length.tau0=0.5".into(),
            "tools=[{name: plate, shape: {cuboid: {half_extents: [0.08, 0.06, 0.01]}}, contact: {compliance: 0, margin: 0.001}, trajectory: [{t: 0, position: [0.05, 0.025, 0.0605]}, {t: 0.4, position: [0.05, 0.025, 0.05]}]}]".into(),
        ]),
        "organ_sag" => o.extend(["tools=[]".into(), "gravity=[0, 0, -0.24525]".into()]),
        "organ_press" => o.extend([
            "gravity=[0, 0, 0]".into(),
            // The scene's ball first touches the top with its centre at z = 54.9 mm:
            // 2 mm deep, held, frictionless (as the static reference).
            "tools[0].contact={compliance: 0, margin: 0.001}".into(),
            "tools[0].trajectory=[{t: 0.0, position: [0.0, 0.0, 0.062]}, {t: 0.4, position: [0.0, 0.0, 0.0529]}]".into(),
        ]),
        "cantilever" => o.extend([
            "mesh.box.max=[0.1, 0.01, 0.01]".into(),
            "mesh.box.cells=[20, 2, 2]".into(),
            "gravity=[0, 0, -0.981]".into(),
        ]),
        _ => anyhow::bail!("unknown case {case}"),
    }
    o.extend(set.iter().map(|s| s.to_string()));
    let scene = if case.starts_with("organ") {
        "organ_probe"
    } else if case == "cantilever" {
        "cantilever"
    } else {
        "common_block"
    };
    Ok(scene::load_with(
        root.join(format!("launch_configs/scenes/{scene}.yaml")),
        &o,
    )?)
}

/// The probe point of a case on its rest mesh: the free end's centre for the
/// cantilever, else the centre of the top face of the bounding box (the block's
/// (0.05, 0.025, 0.05)); [`FieldError`] probes the node nearest it.
fn probe_point(case: &str, mesh: &crate::mesh::TetMesh) -> Vec3 {
    let (lo, hi) = mesh.bounds();
    let c = (lo + hi) * 0.5;
    if case == "cantilever" {
        Vec3::new(hi.x, c.y, c.z)
    } else {
        Vec3::new(c.x, c.y, hi.z)
    }
}

/// Euler-Bernoulli's tip deflection of a cantilever along x under its weight in
/// `g` (z): `q L^4 / (8 E I)`, `q` the weight per length, `I = b h^3 / 12`.
pub(crate) fn euler_bernoulli_tip(m: &crate::model::Model, e: f64, g: Vec3) -> f64 {
    let (lo, hi) = m.mesh.bounds();
    let d = hi - lo;
    let q = m.total_mass / d.x * g.z;
    let i = d.y * d.z.powi(3) / 12.0;
    q * d.x.powi(4) / (8.0 * e * i)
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
    only: &[String],
    progress: &indicatif::ProgressBar,
) -> anyhow::Result<Vec<ModelRow>> {
    let cases = cases(quick, only)?;
    let mut rows = Vec::new();
    for case in cases {
        let steps = match (quick, case) {
            (true, _) => 0.04,
            // The beam's slowest mode (3.6 Hz) settles in about a second.
            (false, "cantilever") => 1.0,
            // The image mesh's press creeps after the ramp (0.4 s): at 0.6 s its
            // force was still 5 % over the Neo-Hookean statics with contact, at
            // 0.9 s 0.2 %, at 1.2 s 0.05 % (`palpate simulate`, 8 substeps).
            (false, "organ_press") => 1.2,
            _ => 0.6,
        };
        progress.set_message(format!("{case}: references"));
        let base = load(root, case, "corotated", &[])?;
        let x0 = base.sim.model.mesh.nodes.clone();
        let probe = probe_point(case, &base.sim.model.mesh);
        let m = &base.sim.model;
        let (e, nu) = base
            .sim
            .params
            .fem
            .map(|f| (f.young_modulus, f.poisson_ratio))
            .ok_or_else(|| anyhow::anyhow!("{case}: no FEM material"))?;
        let press = case.ends_with("_press");
        let (mut ref_force, mut ref_lateral) = (f64::NAN, f64::NAN);
        let linear = if press {
            let r = press_reference(&base, steps)?;
            ref_force = r.force.z;
            ref_lateral = r.force.xy().norm() / r.force.z.abs();
            r.u
        } else {
            StaticFem::gravity_sag(m, e, nu, base.sim.params.gravity).u
        };
        let (mut analytic_dz, mut refined_dz) = (f64::NAN, f64::NAN);
        if case == "cantilever" {
            let g = base.sim.params.gravity;
            analytic_dz = euler_bernoulli_tip(m, e, g);
            let fine = load(root, case, "corotated", &["mesh.box.cells=[80, 8, 8]"])?;
            let fm = &fine.sim.model;
            let u = StaticFem::gravity_sag(fm, e, nu, g).u;
            let k = (0..fm.mesh.nodes.len())
                .min_by(|&a, &b| {
                    (fm.mesh.nodes[a] - probe)
                        .norm()
                        .total_cmp(&(fm.mesh.nodes[b] - probe).norm())
                })
                .unwrap_or(0);
            refined_dz = u.get(k).map_or(f64::NAN, |u| u.z);
        }
        let large = case == "block_compress";
        let mut converged = std::collections::HashMap::new();
        // The implicit solve holds nodes but not triangles against a tool: the
        // ball's converged runs are explicit.
        let conv: &[&str] = if press {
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
        // The ball's presses: the Neo-Hookean statics with the same contact, solved.
        let mut nh_force = f64::NAN;
        let nh = if press {
            progress.set_message(format!("{case}: Neo-Hookean statics"));
            let r = press_reference_nonlinear(&load(root, case, "neo_hookean", &[])?, steps)
                .map_err(|e| anyhow::anyhow!("{case}: {e}"))?;
            nh_force = r.force.z;
            r.u
        } else {
            disp(&converged["neo_hookean"])
        };
        for (material, label, set) in settings(quick, case) {
            progress.set_message(format!("{case}: {material}, {label}"));
            let mut sc = load(root, case, material, &set)?;
            let r = run(&mut sc, steps);
            let own = disp(&converged[material]);
            let fe = |u_ref: &[Vec3]| FieldError::of(&r.x, &x0, u_ref, probe);
            let lin = fe(&linear);
            let field = press || !large;
            let radius = 0.008f64;
            rows.push(ModelRow {
                case: case.into(),
                material: material.into(),
                setting: label.into(),
                stable: r.stable,
                step_ms: r.step_ms,
                num_err: fe(&own).rms,
                err_linear: if field { lin.rms } else { f64::NAN },
                err_neo_hookean: fe(&nh).rms,
                drift: if press || large { f64::NAN } else { lin.drift },
                sag_err: if press || large { f64::NAN } else { lin.sag },
                probe_dz: lin.probe.z,
                analytic_dz,
                refined_dz,
                ref_force: if press { ref_force } else { f64::NAN },
                nh_force,
                force: if press { r.force } else { f64::NAN },
                // Hertz only where the body is nearly a half-space under the ball.
                hertz: if case == "block_press" {
                    4.0 / 3.0 * e / (1.0 - nu * nu) * radius.sqrt() * r.depth.max(0.0).powf(1.5)
                } else {
                    f64::NAN
                },
                ref_lateral,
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
    let mut w = Table::create(
        &out.join("model_error.csv"),
        "case,material,setting,stable,step_ms,num_err,err_vs_linear_fem,err_vs_neo_hookean_statics,drift_vs_linear_fem,sag_err_vs_linear_fem,probe_dz_m,euler_bernoulli_dz_m,refined_linear_fem_dz_m,tool_force_n,linear_fem_contact_force_n,hertz_n,lateral_over_normal,linear_fem_contact_lateral_over_normal,neo_hookean_statics_contact_force_n",
    )?;
    for r in &rows {
        w.row([
            r.case.to_string(),
            r.material.to_string(),
            r.setting.to_string(),
            r.stable.to_string(),
            format!("{:.4}", r.step_ms),
            format!("{:.4e}", r.num_err),
            format!("{:.4e}", r.err_linear),
            format!("{:.4e}", r.err_neo_hookean),
            format!("{:.4e}", r.drift),
            format!("{:.4e}", r.sag_err),
            format!("{:.5e}", r.probe_dz),
            format!("{:.5e}", r.analytic_dz),
            format!("{:.5e}", r.refined_dz),
            format!("{:.5}", r.force),
            format!("{:.5}", r.ref_force),
            format!("{:.5}", r.hertz),
            format!("{:.4e}", r.lateral),
            format!("{:.4e}", r.ref_lateral),
            format!("{:.5}", r.nh_force),
        ])?;
    }
    w.finish()?;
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

/// Every case, in the order they run.
pub const CASES: [&str; 8] = [
    "block_six",
    "block_five",
    "block_gmsh",
    "block_press",
    "block_compress",
    "organ_sag",
    "organ_press",
    "cantilever",
];

/// The cases to run: those of `only` (all when empty; `block_six` alone when
/// `quick`), an unknown name an error that lists the known ones.
fn cases(quick: bool, only: &[String]) -> anyhow::Result<Vec<&'static str>> {
    if let Some(bad) = only.iter().find(|c| !CASES.contains(&c.as_str())) {
        anyhow::bail!("unknown case {bad:?}: the cases are {}", CASES.join(", "));
    }
    Ok(if !only.is_empty() {
        CASES
            .iter()
            .copied()
            .filter(|c| only.iter().any(|o| o == c))
            .collect()
    } else if quick {
        vec!["block_six"]
    } else {
        CASES.to_vec()
    })
}

/// The static linear FEM reference of a press: the scene's tools at their poses at
/// `t_end`, frictionless, on the same mesh, no body force; at most 400 Newton
/// steps, an error unless converged (a penetration of 1e-4 of the largest
/// displacement, [`penetration_stop`], and an unbalanced force of 1e-4 of the
/// tool's).
pub fn press_reference(base: &Scenario, t_end: f64) -> anyhow::Result<super::fem::ContactSolution> {
    press_reference_of(base, t_end, false)
}

/// [`press_reference`] with the scene's own FEM energy in place of linear
/// elasticity ([`StaticFem::nonlinear`]): the converged nonlinear statics of the
/// press, at most 400 Newton steps at each of the load path's poses; the same
/// error unless converged.
pub fn press_reference_nonlinear(
    base: &Scenario,
    t_end: f64,
) -> anyhow::Result<super::fem::ContactSolution> {
    press_reference_of(base, t_end, true)
}

fn press_reference_of(
    base: &Scenario,
    t_end: f64,
    nonlinear: bool,
) -> anyhow::Result<super::fem::ContactSolution> {
    let m = &base.sim.model;
    let Some(mat) = base.sim.params.fem else {
        anyhow::bail!(
            "the press reference needs the scene's E and nu: load it with an FEM material"
        );
    };
    let mut world = base.sim.contact.clone();
    // The tools' poses at time `t` (none for a tool without a trajectory).
    let poses_at = |t: f64| -> Vec<_> {
        base.trajectories
            .iter()
            .map(|tr| tr.as_ref().map(|tr| tr.at(t)))
            .collect()
    };
    let teleport = |world: &mut crate::contact::ContactWorld, poses: &[Option<_>]| {
        for (tool, pose) in world.tools.iter_mut().zip(poses) {
            if let Some(pose) = pose {
                tool.teleport(*pose);
            }
        }
    };
    let f = vec![Vec3::zeros(); m.mesh.nodes.len()];
    if !nonlinear {
        teleport(&mut world, &poses_at(t_end));
        let fem = StaticFem::new(&m.mesh, mat.young_modulus, mat.poisson_ratio, &m.fixed);
        let s = fem.solve_contact(&f, &m.mesh.nodes, &mut world, &m.inv_mass, 1e-10, 400);
        return converged("linear", s);
    }
    // A load path: the tools' poses at PATH_STEPS times up to `t_end` (a pose
    // repeated is skipped), each solve starting from the last one's displacement.
    // It came in when the reference's contact was an active set, which at 5 mm,
    // jumping from rest, cycled without settling; the augmented Lagrangian solve
    // was measured with it only.
    let fem = StaticFem::nonlinear(m, mat);
    let mut u = vec![Vec3::zeros(); m.mesh.nodes.len()];
    let (mut rounds, mut penetration, mut force, mut residual) = (0, 0.0, Vec3::zeros(), 0.0);
    let (mut held, mut at) = (0, None);
    for k in 1..=PATH_STEPS {
        let poses = poses_at(t_end * k as f64 / PATH_STEPS as f64);
        if at.as_ref() == Some(&poses) {
            continue;
        }
        teleport(&mut world, &poses);
        at = Some(poses);
        let s = fem.solve_contact_from(u, &f, &m.mesh.nodes, &mut world, &m.inv_mass, 1e-10, 400);
        (u, rounds) = (s.u, rounds + s.rounds);
        (penetration, force, held, residual) = (s.penetration, s.force, s.held, s.residual);
    }
    let s = super::fem::ContactSolution {
        u,
        force,
        held,
        rounds,
        penetration,
        residual,
    };
    converged("nonlinear", s)
}

/// `s`, or an error when it did not converge: a penetration left over
/// [`penetration_stop`], or an unbalanced force over 1e-4 of the tool's.
fn converged(
    what: &str,
    s: super::fem::ContactSolution,
) -> anyhow::Result<super::fem::ContactSolution> {
    let stop = penetration_stop(&s.u);
    if s.penetration > stop || s.residual > 1e-4 * s.force.norm() {
        anyhow::bail!(
            "the {what} press reference did not converge: {:.3e} m of penetration (stop {stop:.3e} m) and {:.3e} N of unbalanced force (of {:.3e} N on the tool) left after {} Newton steps",
            s.penetration,
            s.residual,
            s.force.norm(),
            s.rounds
        );
    }
    Ok(s)
}

/// The penetration a converged press reference may leave: 1e-4 of its largest
/// displacement, and at least 1e-9 m. The tool's force stiffens about as `dF/dd
/// ~ F/d` with the depth `d`, so a penetration `p` is a relative force error of
/// about `p / d`: the same 1e-4 as the unbalanced-force stop, at any depth and
/// mesh (a fixed 1e-9 m stopped a 2.5 mm mesh's press with 3e-8 m, a
/// force error of about 1e-5, left after 400 Newton steps).
pub fn penetration_stop(u: &[Vec3]) -> f64 {
    let umax = u.iter().map(|v| v.norm()).fold(0.0, f64::max);
    (1e-4 * umax).max(1e-9)
}

/// The poses of the nonlinear press reference's load path.
const PATH_STEPS: usize = 8;

/// The number of rows [`run_all`] makes (for a progress bar).
pub fn count(quick: bool, only: &[String]) -> usize {
    cases(quick, only)
        .map(|cs| cs.iter().map(|c| settings(quick, c).len()).sum())
        .unwrap_or(0)
}
