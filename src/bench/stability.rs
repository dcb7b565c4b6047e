//! `palpate bench stability`: where each material and integrator stays bounded,
//! with and without the position constraints: a grid over material x integrator,
//! Poisson ratio, time step, stiffness and scenario.
//!
//! Model: a 30 x 30 x 15 mm block (6 x 6 x 3 cells of 5 mm, 648 tets) fixed at its
//! base, E = 5 kPa times the stiffness factor, nu = 0.45 or 0.49, rho = 1000 kg/m^3,
//! the seed's damping form (b0 = 0.002 N s/m), gravity, one substep per step.
//! Materials and integrators ([`SETUPS`]): the seed's springs, stable Neo-Hookean and
//! corotated FEM with symplectic Euler, and both FEM materials with backward Euler.
//! Scenarios: `drop` (every free node starts at 0.5 m/s down onto the fixed base),
//! `teleport` (a ball of radius 8 mm appears at the block's centre), `impulses`
//! (random velocity kicks of 0.2 m/s every 50 steps), `crushed` (starts squashed to
//! 30 % of its height), `press` (the ball pressed 5 mm into the top centre over the
//! first half of the run). A run blows up when any node goes non-finite (and is
//! quarantined) or the energy (kinetic plus elastic) grows past 10 times its largest
//! value over the first 10 steps.
//!
//! The constraints' share: a run with the constraints on is `limited` when the strain
//! or bend limit found edges to clamp in more than a tenth of its steps; a limited
//! run whose twin without constraints blew up is stable only because the limits
//! clamp it, and counts as such (`held_by_limits` in the CSV), not as stable physics.

use super::plot::heatmap;
use super::table::Table;
use crate::mesh::Vec3;
use crate::scene::{self, Scenario};
use plotters::style::RGBColor;
use std::path::Path;

/// The materials and integrators of the map: (name, material, extra scene keys).
pub const SETUPS: [(&str, &str, &str); 5] = [
    ("springs, symplectic Euler", "springs", ""),
    ("neo_hookean, symplectic Euler", "neo_hookean", ""),
    ("corotated, symplectic Euler", "corotated", ""),
    (
        "neo_hookean, backward Euler",
        "neo_hookean",
        "solver: { dt: 0.001, substeps: 1, integrator: backward_euler }",
    ),
    (
        "corotated, backward Euler",
        "corotated",
        "solver: { dt: 0.001, substeps: 1, integrator: backward_euler }",
    ),
];

/// One run's result.
#[derive(Debug, Clone)]
pub struct Cell {
    /// Material and integrator (a name of [`SETUPS`]).
    pub setup: &'static str,
    /// Poisson ratio.
    pub nu: f64,
    /// Scenario.
    pub scenario: &'static str,
    /// Constraints on.
    pub constraints: bool,
    /// Step (s).
    pub dt: f64,
    /// Stiffness factor.
    pub stiffness: f64,
    /// Whether it blew up.
    pub blew_up: bool,
    /// Whether the strain or bend limits clamped edges in more than a tenth of the
    /// steps.
    pub limited: bool,
    /// Largest strain seen.
    pub max_strain: f64,
    /// Final energy (J).
    pub energy: f64,
}

fn block(
    (material, solver): (&str, &str),
    nu: f64,
    stiffness: f64,
    constraints: bool,
) -> anyhow::Result<Scenario> {
    let cons = if constraints {
        "constraints:\n  length: { tau0: 0.2 }\n  bending: { delta0_deg: 30, mode: world }\n  iterations: 10\n"
    } else {
        ""
    };
    let text = format!(
        "name: stability
mesh:
  box: {{ min: [0, 0, 0], max: [0.03, 0.03, 0.015], cells: [6, 6, 3] }}
mass: {{ density: 1000 }}
fixed:
  - plane: {{ point: [0, 0, 0], normal: [0, 0, 1], tolerance: 1.0e-9 }}
material:
  model: {material}
  young_modulus: {}
  poisson_ratio: {nu}
  spring: {{ law: cubic_linear, k1: 1, k2: 2.0e5, dl_c: 1.0e-3 }}
  damping: {{ b0: 0.002, b1: 0 }}
{cons}{solver}
gravity: [0, 0, -9.81]
tools:
  - name: probe
    shape: {{ ball: {{ radius: 0.008 }} }}
",
        5000.0 * stiffness,
        solver = if solver.is_empty() {
            "solver: { dt: 0.001, substeps: 1 }"
        } else {
            solver
        },
    );
    Ok(scene::from_str(&text, "stability", Path::new("."))?)
}

fn elastic_plus_kinetic(sc: &Scenario) -> f64 {
    let e = sc.sim.energy();
    e.kinetic + e.spring + e.fem + e.volume
}

/// Runs one grid cell.
pub fn run_cell(
    (setup, nu): (&'static str, f64),
    scenario: &'static str,
    constraints: bool,
    dt: f64,
    stiffness: f64,
    steps: usize,
) -> anyhow::Result<Cell> {
    let (_, material, solver) = SETUPS
        .iter()
        .find(|s| s.0 == setup)
        .ok_or_else(|| anyhow::anyhow!("unknown setup {setup:?}"))?;
    let mut sc = block((material, solver), nu, stiffness, constraints)?;
    sc.sim.params.dt = dt;
    let far = nalgebra::Isometry3::translation(0.0, 0.0, 10.0);
    sc.sim.contact.tools[0].teleport(far);
    let mut rng = 0x9e3779b97f4a7c15u64;
    let mut rand = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    };
    match scenario {
        "drop" => {
            for (v, w) in sc.sim.state.v.iter_mut().zip(&sc.sim.model.inv_mass) {
                if *w > 0.0 {
                    *v = Vec3::new(0.0, 0.0, -0.5);
                }
            }
        }
        "teleport" => {
            sc.sim.contact.tools[0].teleport(nalgebra::Isometry3::translation(0.015, 0.015, 0.0075))
        }
        "crushed" => {
            for x in sc.sim.state.x.iter_mut() {
                x.z *= 0.3;
            }
        }
        "press" => {
            sc.sim.contact.tools[0].teleport(nalgebra::Isometry3::translation(0.015, 0.015, 0.023))
        }
        _ => {}
    }
    let mut base = 1e-30f64;
    let mut blew_up = false;
    let mut max_strain = 0.0f64;
    let mut limited_steps = 0usize;
    for k in 0..steps {
        if scenario == "press" {
            // From touching the top (z = 15 mm) to 5 mm deep over the first half.
            let d = 0.005 * (k as f64 / (steps as f64 / 2.0)).min(1.0);
            let z = 0.015 + 0.008 - d;
            sc.sim.contact.tools[0].set_pose(nalgebra::Isometry3::translation(0.015, 0.015, z));
        }
        if scenario == "impulses" && k % 50 == 0 {
            for (v, w) in sc.sim.state.v.iter_mut().zip(&sc.sim.model.inv_mass) {
                if *w > 0.0 {
                    *v += Vec3::new(rand(), rand(), rand()) * 0.2;
                }
            }
        }
        let info = sc.sim.step();
        limited_steps += (info.limits_before > 0) as usize;
        let e = elastic_plus_kinetic(&sc);
        if k < 10 {
            base = base.max(e);
        }
        // A press does work on the block, so its energy grows: there a run blows
        // up when the motion's energy outgrows the stored one tenfold instead.
        let runaway = if scenario == "press" {
            let en = sc.sim.energy();
            k >= 10 && en.kinetic > 10.0 * (en.spring + en.fem + en.volume).max(base)
        } else {
            k >= 10 && e > 10.0 * base
        };
        max_strain = max_strain.max(crate::sim::constraints::max_strain(
            &sc.sim.model.springs,
            &sc.sim.state.x,
        ));
        if info.quarantined > 0 || !e.is_finite() || runaway {
            blew_up = true;
            break;
        }
    }
    Ok(Cell {
        setup,
        nu,
        scenario,
        constraints,
        dt,
        stiffness,
        blew_up,
        limited: limited_steps * 10 > steps,
        max_strain,
        energy: elastic_plus_kinetic(&sc),
    })
}

/// The grid of one run of the harness.
pub struct Grid {
    /// Materials and integrators (names of [`SETUPS`]).
    pub setups: Vec<&'static str>,
    /// Poisson ratios.
    pub nus: Vec<f64>,
    /// Time steps (s).
    pub dts: Vec<f64>,
    /// Stiffness factors.
    pub stiffness: Vec<f64>,
    /// Scenarios.
    pub scenarios: Vec<&'static str>,
    /// Steps per run.
    pub steps: usize,
}

const SCENARIOS: [&str; 5] = ["drop", "teleport", "impulses", "crushed", "press"];

impl Grid {
    /// The default grid.
    pub fn full() -> Grid {
        Grid {
            setups: SETUPS.iter().map(|s| s.0).collect(),
            nus: vec![0.45, 0.49],
            dts: vec![1e-4, 3e-4, 1e-3, 3e-3, 1e-2],
            stiffness: vec![1.0, 10.0, 100.0],
            scenarios: SCENARIOS.to_vec(),
            steps: 300,
        }
    }
    /// One small point of each scenario and setup.
    pub fn quick() -> Grid {
        Grid {
            setups: SETUPS.iter().map(|s| s.0).collect(),
            nus: vec![0.45],
            dts: vec![1e-3],
            stiffness: vec![1.0],
            scenarios: SCENARIOS.to_vec(),
            steps: 20,
        }
    }
    /// Number of runs.
    pub fn len(&self) -> usize {
        self.setups.len()
            * self.nus.len()
            * self.dts.len()
            * self.stiffness.len()
            * self.scenarios.len()
            * 2
    }
    /// Whether the grid is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Whether `c` (constraints on) is stable only because the limits clamp it: limited,
/// and its twin without constraints blew up.
pub fn held_by_limits(c: &Cell, cells: &[Cell]) -> bool {
    c.constraints
        && !c.blew_up
        && c.limited
        && cells.iter().any(|o| {
            !o.constraints
                && o.setup == c.setup
                && o.nu == c.nu
                && o.scenario == c.scenario
                && o.dt == c.dt
                && o.stiffness == c.stiffness
                && o.blew_up
        })
}

/// Of the runs of `cells` at one grid point (setup, nu, constraints, stiffness,
/// dt): how many stayed bounded, and how many of those only the limits held.
pub fn stable_at(
    cells: &[Cell],
    (setup, nu, constraints, k, dt): (&str, f64, bool, f64, f64),
) -> (usize, usize) {
    let at = cells.iter().filter(|c| {
        c.setup == setup
            && c.nu == nu
            && c.constraints == constraints
            && c.stiffness == k
            && c.dt == dt
            && !c.blew_up
    });
    let held = at.clone().filter(|c| held_by_limits(c, cells)).count();
    (at.count(), held)
}

/// Runs the grid, writes `stability.csv` and one heat map per setup and constraint
/// setting (rows: Poisson ratio and stiffness; columns: time step; colour: the
/// scenarios that stay bounded as physics, not held by the limits).
pub fn run_grid(
    out: &Path,
    g: &Grid,
    progress: &indicatif::ProgressBar,
) -> anyhow::Result<Vec<Cell>> {
    let mut cells = Vec::new();
    for &setup in &g.setups {
        for &nu in &g.nus {
            for constraints in [false, true] {
                for &k in &g.stiffness {
                    for &dt in &g.dts {
                        for &s in &g.scenarios {
                            progress.set_message(format!(
                                "{setup}, nu {nu}, {s}, dt {dt:e}, stiffness x{k}, constraints {}",
                                if constraints { "on" } else { "off" }
                            ));
                            cells.push(run_cell((setup, nu), s, constraints, dt, k, g.steps)?);
                            progress.inc(1);
                        }
                    }
                }
            }
        }
    }
    let mut w = Table::create(
        &out.join("stability.csv"),
        "setup,nu,constraints,scenario,dt,stiffness,blew_up,limited,held_by_limits,max_strain,energy",
    )?;
    for c in &cells {
        w.row([
            c.setup.to_string(),
            c.nu.to_string(),
            c.constraints.to_string(),
            c.scenario.to_string(),
            c.dt.to_string(),
            c.stiffness.to_string(),
            c.blew_up.to_string(),
            c.limited.to_string(),
            held_by_limits(c, &cells).to_string(),
            c.max_strain.to_string(),
            c.energy.to_string(),
        ])?;
    }
    w.finish()?;
    let n = g.scenarios.len();
    let legend_names: Vec<String> = (0..=n)
        .map(|s| format!("{s} of {n} scenarios stable"))
        .collect();
    let colors = |s: usize| -> RGBColor {
        let f = s as f64 / n.max(1) as f64;
        RGBColor(
            (220.0 * (1.0 - f) + 30.0 * f) as u8,
            (50.0 * (1.0 - f) + 170.0 * f) as u8,
            (50.0 * (1.0 - f) + 60.0 * f) as u8,
        )
    };
    for &setup in &g.setups {
        for constraints in [false, true] {
            let mut rows = Vec::new();
            let mut labels = Vec::new();
            for &nu in &g.nus {
                for &k in &g.stiffness {
                    labels.push(format!("nu {nu}, x{k}"));
                    rows.push(
                        g.dts
                            .iter()
                            .map(|&dt| {
                                let (stable, held) =
                                    stable_at(&cells, (setup, nu, constraints, k, dt));
                                stable - held
                            })
                            .collect(),
                    );
                }
            }
            let legend: Vec<(&str, RGBColor)> = legend_names
                .iter()
                .enumerate()
                .map(|(s, name)| (name.as_str(), colors(s)))
                .collect();
            let tag = if constraints { "on" } else { "off" };
            let stem: String = setup
                .chars()
                .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
                .collect::<String>()
                .replace("__", "_");
            heatmap(
                &out.join(format!("stability_{stem}_constraints_{tag}")),
                &format!(
                    "{setup}, limits {tag}: scenarios bounded as physics (not held by the limits)"
                ),
                "time step (s)",
                "Poisson ratio, stiffness factor (x 5 kPa)",
                &g.dts.iter().map(|d| format!("{d:e}")).collect::<Vec<_>>(),
                &labels,
                &rows,
                &legend,
            )?;
        }
    }
    Ok(cells)
}
