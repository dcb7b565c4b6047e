//! `palpate bench stability`: where the explicit step stays bounded, with and
//! without the position constraints: a grid over time step, stiffness and scenario.
//!
//! Model: a 30 x 30 x 15 mm block (6 x 6 x 3 cells of 5 mm, 648 tets) fixed at its
//! base, E = 5 kPa times the stiffness factor, nu = 0.45, rho = 1000 kg/m^3, the
//! seed's damping form (b0 = 0.002 N s/m), gravity, one substep per step.
//! Scenarios: `drop` (every free node starts at 0.5 m/s down onto the fixed base),
//! `teleport` (a ball of radius 8 mm appears at the block's centre), `impulses`
//! (random velocity kicks of 0.2 m/s every 50 steps), `crushed` (starts squashed to
//! 30 % of its height). A run blows up when any node goes non-finite (and is
//! quarantined) or the energy (kinetic plus elastic) grows past 10 times its largest
//! value over the first 10 steps.

use super::accuracy::csv_writer;
use super::plot::heatmap;
use crate::mesh::Vec3;
use crate::scene::{self, Scenario};
use plotters::style::RGBColor;
use std::path::Path;

/// One run's result.
#[derive(Debug, Clone)]
pub struct Cell {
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
    /// Largest strain seen.
    pub max_strain: f64,
    /// Final energy (J).
    pub energy: f64,
}

fn block(stiffness: f64, constraints: bool) -> anyhow::Result<Scenario> {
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
  young_modulus: {}
  poisson_ratio: 0.45
  spring: {{ law: cubic_linear, k1: 1, k2: 2.0e5, dl_c: 1.0e-3 }}
  damping: {{ b0: 0.002, b1: 0 }}
{cons}solver: {{ dt: 0.001, substeps: 1 }}
gravity: [0, 0, -9.81]
tools:
  - name: probe
    shape: {{ ball: {{ radius: 0.008 }} }}
",
        5000.0 * stiffness
    );
    Ok(scene::from_str(&text, "stability", Path::new("."))?)
}

fn elastic_plus_kinetic(sc: &Scenario) -> f64 {
    let e = sc.sim.energy();
    e.kinetic + e.spring + e.volume
}

/// Runs one grid cell.
pub fn run_cell(
    scenario: &'static str,
    constraints: bool,
    dt: f64,
    stiffness: f64,
    steps: usize,
) -> anyhow::Result<Cell> {
    let mut sc = block(stiffness, constraints)?;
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
        _ => {}
    }
    let mut base = 1e-30f64;
    let mut blew_up = false;
    let mut max_strain = 0.0f64;
    for k in 0..steps {
        if scenario == "impulses" && k % 50 == 0 {
            for (v, w) in sc.sim.state.v.iter_mut().zip(&sc.sim.model.inv_mass) {
                if *w > 0.0 {
                    *v += Vec3::new(rand(), rand(), rand()) * 0.2;
                }
            }
        }
        let info = sc.sim.step();
        let e = elastic_plus_kinetic(&sc);
        if k < 10 {
            base = base.max(e);
        }
        max_strain = max_strain.max(crate::sim::constraints::max_strain(
            &sc.sim.model.springs,
            &sc.sim.state.x,
        ));
        if info.quarantined > 0 || !e.is_finite() || (k >= 10 && e > 10.0 * base) {
            blew_up = true;
            break;
        }
    }
    Ok(Cell {
        scenario,
        constraints,
        dt,
        stiffness,
        blew_up,
        max_strain,
        energy: elastic_plus_kinetic(&sc),
    })
}

/// The grid of one run of the harness.
pub struct Grid {
    /// Time steps (s).
    pub dts: Vec<f64>,
    /// Stiffness factors.
    pub stiffness: Vec<f64>,
    /// Scenarios.
    pub scenarios: Vec<&'static str>,
    /// Steps per run.
    pub steps: usize,
}

impl Grid {
    /// The default grid.
    pub fn full() -> Grid {
        Grid {
            dts: vec![1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 2e-2],
            stiffness: vec![1.0, 10.0, 100.0, 1000.0],
            scenarios: vec!["drop", "teleport", "impulses", "crushed"],
            steps: 300,
        }
    }
    /// One small point of each scenario.
    pub fn quick() -> Grid {
        Grid {
            dts: vec![1e-3],
            stiffness: vec![1.0],
            scenarios: vec!["drop", "teleport", "impulses", "crushed"],
            steps: 20,
        }
    }
    /// Number of runs.
    pub fn len(&self) -> usize {
        self.dts.len() * self.stiffness.len() * self.scenarios.len() * 2
    }
    /// Whether the grid is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Runs the grid, writes `stability.csv` and one heat map per constraint setting.
pub fn run_grid(
    out: &Path,
    g: &Grid,
    progress: &indicatif::ProgressBar,
) -> anyhow::Result<Vec<Cell>> {
    let mut cells = Vec::new();
    for constraints in [false, true] {
        for &k in &g.stiffness {
            for &dt in &g.dts {
                for &s in &g.scenarios {
                    progress.set_message(format!(
                        "{s}, dt {dt:e}, stiffness x{k}, constraints {}",
                        if constraints { "on" } else { "off" }
                    ));
                    cells.push(run_cell(s, constraints, dt, k, g.steps)?);
                    progress.inc(1);
                }
            }
        }
    }
    let mut w = csv_writer(
        &out.join("stability.csv"),
        "integrator,constraints,scenario,dt,stiffness,blew_up,max_strain,energy",
    )?;
    for c in &cells {
        use std::io::Write;
        writeln!(
            w,
            "symplectic_euler,{},{},{},{},{},{},{}",
            c.constraints, c.scenario, c.dt, c.stiffness, c.blew_up, c.max_strain, c.energy
        )?;
    }
    drop(w);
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
    for constraints in [false, true] {
        let rows: Vec<Vec<usize>> = g
            .stiffness
            .iter()
            .map(|&k| {
                g.dts
                    .iter()
                    .map(|&dt| {
                        cells
                            .iter()
                            .filter(|c| {
                                c.constraints == constraints
                                    && c.stiffness == k
                                    && c.dt == dt
                                    && !c.blew_up
                            })
                            .count()
                    })
                    .collect()
            })
            .collect();
        let legend: Vec<(&str, RGBColor)> = legend_names
            .iter()
            .enumerate()
            .map(|(s, name)| (name.as_str(), colors(s)))
            .collect();
        let tag = if constraints { "on" } else { "off" };
        heatmap(
            &out.join(format!("stability_constraints_{tag}")),
            &format!("Symplectic Euler, position constraints {tag}: scenarios that stay bounded"),
            "time step (s)",
            "stiffness factor (x 5 kPa)",
            &g.dts.iter().map(|d| format!("{d:e}")).collect::<Vec<_>>(),
            &g.stiffness
                .iter()
                .map(|k| format!("x{k}"))
                .collect::<Vec<_>>(),
            &rows,
            &legend,
        )?;
    }
    Ok(cells)
}
