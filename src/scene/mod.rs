//! Scene files (YAML, in `launch_configs/scenes/`): the mesh, material, constraints,
//! solver settings, loads and tools of one simulation, turned into a ready
//! [`Scenario`].
//!
//! ## Units
//! Numbers are SI (m, kg, s, N) unless the scene declares its own base units:
//!
//! ```yaml
//! units: { length: mm, mass: g, time: s }
//! ```
//!
//! Every value is then read in that system and converted to SI by its dimension
//! `M^a L^b T^c` (a force is then in g mm / s^2 = 1e-6 N, a stiffness in g/s^2 =
//! 1e-3 N/m, and so on). The dimension of each key is listed in the README's scene
//! reference. Lengths accept `m`, `cm`, `mm`, `um`; masses `kg`, `g`, `mg`; times `s`,
//! `ms`, `us`.
//!
//! ## Errors
//! Unknown keys, wrong types and malformed YAML are reported by the parser with their
//! line and column. Values that parse but are wrong (NaN, infinite, zero or negative
//! where a positive number is needed) are reported with their key path and, where it
//! can be found, the line.

use crate::contact::pose::{Keyframe, Trajectory};
use crate::contact::{ContactParams, ContactWorld, ShapeSpec, Tool};
use crate::haptic::coupling::{CouplingSpec, Gains};
use crate::mesh::generate::{blob, box_grid, CellSplit};
use crate::mesh::{io, MeshError, TetMesh, Vec3};
use crate::model::{FixedSelector, MassSpec, Model};
use crate::sim::constraints::BendingMode;
use crate::sim::fem::{FemMaterial, FemModel};
use crate::sim::forces::{Damping, SpringLaw, VolumeForm};
use crate::sim::{Integrator, Load, Params, Simulation, VolumeSpring};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Errors loading a scene.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// Scene path.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// Malformed YAML, an unknown key or a wrong type.
    #[error("{path}: {msg}")]
    Parse {
        /// Scene path.
        path: String,
        /// The parser's message, with line and column.
        msg: String,
    },
    /// A value is out of its range.
    #[error("{path}{line}: {key}: {msg}", line = line.map(|l| format!(":{l}")).unwrap_or_default())]
    Invalid {
        /// Scene path.
        path: String,
        /// Line of the key, when found.
        line: Option<usize>,
        /// Key path, e.g. `material.spring.k1`.
        key: String,
        /// What is wrong.
        msg: String,
    },
    /// The mesh could not be loaded or generated.
    #[error("{path}: mesh: {source}")]
    Mesh {
        /// Scene path.
        path: String,
        /// Cause.
        source: MeshError,
    },
}

/// Base units of a scene file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnitsSpec {
    /// Length unit.
    #[serde(default = "m")]
    pub length: String,
    /// Mass unit.
    #[serde(default = "kg")]
    pub mass: String,
    /// Time unit.
    #[serde(default = "s")]
    pub time: String,
}
fn m() -> String {
    "m".into()
}
fn kg() -> String {
    "kg".into()
}
fn s() -> String {
    "s".into()
}

/// Conversion factors to SI of the base units.
#[derive(Debug, Clone, Copy)]
pub struct Units {
    /// Metres per length unit.
    pub l: f64,
    /// Kilograms per mass unit.
    pub m: f64,
    /// Seconds per time unit.
    pub t: f64,
}

impl Units {
    /// SI.
    pub const SI: Units = Units {
        l: 1.0,
        m: 1.0,
        t: 1.0,
    };
    /// Factor to SI of a quantity of dimension `M^a L^b T^c`.
    pub fn factor(&self, a: i32, b: i32, c: i32) -> f64 {
        self.m.powi(a) * self.l.powi(b) * self.t.powi(c)
    }
    fn from_spec(s: &UnitsSpec) -> Result<Units, String> {
        let l = match s.length.as_str() {
            "m" => 1.0,
            "cm" => 1e-2,
            "mm" => 1e-3,
            "um" => 1e-6,
            o => return Err(format!("length unit '{o}' (expected m, cm, mm or um)")),
        };
        let m = match s.mass.as_str() {
            "kg" => 1.0,
            "g" => 1e-3,
            "mg" => 1e-6,
            o => return Err(format!("mass unit '{o}' (expected kg, g or mg)")),
        };
        let t = match s.time.as_str() {
            "s" => 1.0,
            "ms" => 1e-3,
            "us" => 1e-6,
            o => return Err(format!("time unit '{o}' (expected s, ms or us)")),
        };
        Ok(Units { l, m, t })
    }
}

/// Where the mesh comes from.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum MeshSpec {
    /// A file (relative to the scene), scaled to metres by `scale` (default: the
    /// scene's length unit).
    File {
        /// Path.
        path: PathBuf,
        /// Factor to the scene's length unit.
        #[serde(default = "one")]
        scale: f64,
        /// Offset added after scaling (scene units).
        #[serde(default)]
        offset: [f64; 3],
    },
    /// A box grid.
    Box {
        /// Minimum corner.
        min: [f64; 3],
        /// Maximum corner.
        max: [f64; 3],
        /// Cells along each axis.
        cells: [usize; 3],
        /// Tetrahedra per cell.
        #[serde(default = "six")]
        split: CellSplit,
    },
    /// The organ-like blob of [`blob`].
    Blob {
        /// Cells per axis of the underlying grid.
        cells: usize,
        /// Semi-axes.
        radii: [f64; 3],
        /// Bend.
        #[serde(default)]
        bend: f64,
        /// Centre.
        #[serde(default)]
        center: [f64; 3],
    },
}
fn one() -> f64 {
    1.0
}
fn six() -> CellSplit {
    CellSplit::Six
}

/// Node masses.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum MassKey {
    /// Density (mass/length^3).
    Density(f64),
    /// Mass of every node.
    PerNode(f64),
}

/// Spring law keys (scene units).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "law", rename_all = "snake_case", deny_unknown_fields)]
pub enum SpringKey {
    /// Hooke (`k`: force/length). With `young_modulus`, `k` defaults to 1 and
    /// multiplies the calibrated stiffness.
    Linear {
        /// Stiffness.
        #[serde(default)]
        k: Option<f64>,
    },
    /// Cubic then C1 linear.
    CubicLinear {
        /// force/length.
        #[serde(default)]
        k1: Option<f64>,
        /// force/length^3.
        k2: f64,
        /// length.
        dl_c: f64,
    },
    /// As printed in the seed.
    SeedLiteral {
        /// force/length.
        k1: f64,
        /// force/length^3.
        k2: f64,
        /// length.
        dl_c: f64,
        /// force/length.
        a: f64,
        /// force.
        b: f64,
    },
}

/// How spring stiffness is derived from Young's modulus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Calibration {
    /// Lloyd, Szekely and Harders 2007: per tet, each edge gets
    /// `k += (2 sqrt 2 / 25) E l_eq`, `l_eq = (6 sqrt 2 V)^(1/3)`.
    Lloyd,
    /// van Gelder 1998: per tet, each edge gets `k += E V / L^2`.
    VanGelder,
}

/// Which material model carries the elasticity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MaterialModel {
    /// The seed's nonlinear springs and volume springs (default).
    #[default]
    Springs,
    /// Corotated linear FEM per tetrahedron (needs `young_modulus`, `poisson_ratio`).
    Corotated,
    /// Stable Neo-Hookean FEM per tetrahedron (needs `young_modulus`, `poisson_ratio`).
    NeoHookean,
}

/// Material keys.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialKey {
    /// The material model (default `springs`). With `corotated` or `neo_hookean` the
    /// elasticity comes from `young_modulus` and `poisson_ratio` per tetrahedron;
    /// `spring`, `volume` and `calibration` are then not used, while `damping` (on
    /// the mesh edges), `drag` and every constraint still apply.
    #[serde(default)]
    pub model: MaterialModel,
    /// Spring law (required for the `springs` model).
    #[serde(default)]
    pub spring: Option<SpringKey>,
    /// Damping `b0` (force time/length), `b1` (force time^2/length^2).
    #[serde(default)]
    pub damping: Option<Damping>,
    /// Volume spring: form and `k3`.
    #[serde(default)]
    pub volume: Option<VolumeKey>,
    /// Young's modulus (force/length^2): springs calibrated from it.
    #[serde(default)]
    pub young_modulus: Option<f64>,
    /// Poisson's ratio (with `young_modulus`): the volume springs supply the bulk
    /// stiffness the springs lack (springs alone behave as nu = 0.25).
    #[serde(default)]
    pub poisson_ratio: Option<f64>,
    /// Calibration method (default `lloyd`).
    #[serde(default)]
    pub calibration: Option<Calibration>,
    /// Mass-proportional drag (1/time), off by default; not in the seed's model.
    #[serde(default)]
    pub drag: Option<f64>,
    /// The materials of the mesh's regions, by region tag (the label a tetrahedron
    /// was meshed from: a Gmsh physical group, a VTU `region` value): each its own
    /// Young's modulus and, optionally, Poisson's ratio and density. Regions not
    /// listed take the material above; the model is the material's, shared by every
    /// region.
    #[serde(default)]
    pub regions: std::collections::BTreeMap<u32, RegionMaterialKey>,
}

/// One region's material (scene units).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegionMaterialKey {
    /// Young's modulus (force/length^2).
    pub young_modulus: f64,
    /// Density (mass/length^3), with `mass: {density: ..}`; default the scene's.
    #[serde(default)]
    pub density: Option<f64>,
    /// Poisson's ratio, in (-1, 0.5); default the material's (which must then be
    /// given).
    #[serde(default)]
    pub poisson_ratio: Option<f64>,
}

/// Volume spring keys.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VolumeKey {
    /// Form (default `gradient`).
    #[serde(default = "gradient")]
    pub form: VolumeForm,
    /// Coefficient (force/length^5 for gradient, force/length^3 for seed_centroid).
    /// With `poisson_ratio` it defaults to 1 and multiplies the calibrated value.
    #[serde(default)]
    pub k3: Option<f64>,
}
fn gradient() -> VolumeForm {
    VolumeForm::Gradient
}

/// Constraint keys.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConstraintsKey {
    /// Length constraint.
    #[serde(default)]
    pub length: Option<LengthKey>,
    /// Bending constraint.
    #[serde(default)]
    pub bending: Option<BendingKey>,
    /// Sweeps per substep (default 1, the seed's single pass).
    #[serde(default = "one_u32")]
    pub iterations: u32,
}
fn one_u32() -> u32 {
    1
}

impl Default for ConstraintsKey {
    fn default() -> Self {
        ConstraintsKey {
            length: None,
            bending: None,
            iterations: 1,
        }
    }
}

/// Length constraint keys.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LengthKey {
    /// Strain limit (the seed: 0.2).
    pub tau0: f64,
}

/// Bending constraint keys.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BendingKey {
    /// Angle limit in degrees (the seed: 30).
    pub delta0_deg: f64,
    /// `world` (seed) or `corotated`.
    #[serde(default = "world")]
    pub mode: BendingMode,
}
fn world() -> BendingMode {
    BendingMode::World
}

/// Solver keys.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolverKey {
    /// Step (time).
    pub dt: f64,
    /// Substeps per step.
    #[serde(default = "one_u32")]
    pub substeps: u32,
    /// Integrator.
    #[serde(default = "euler")]
    pub integrator: Integrator,
    /// Threads of the force pass (1 or 2; the result is the same on either).
    #[serde(default = "one_usize")]
    pub threads: usize,
    /// Backward Euler: quasi-Newton iterations per step (default 1).
    #[serde(default)]
    pub newton_iterations: Option<u32>,
    /// Backward Euler: most conjugate-gradient rounds per Newton iteration (default 100).
    #[serde(default)]
    pub cg_iterations: Option<u32>,
    /// Backward Euler: relative residual where conjugate gradients stop (default 1e-3).
    #[serde(default)]
    pub cg_tolerance: Option<f64>,
}
fn one_usize() -> usize {
    1
}
fn euler() -> Integrator {
    Integrator::SymplecticEuler
}

/// A node selection for loads (the same forms as fixed nodes).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadKey {
    /// Nodes.
    pub nodes: FixedSelector,
    /// Force per node (force), unless `total` is set.
    #[serde(default)]
    pub force: Option<[f64; 3]>,
    /// Total force (force) shared equally by the selected nodes.
    #[serde(default)]
    pub total: Option<[f64; 3]>,
    /// Ramp time (time).
    #[serde(default)]
    pub ramp: f64,
    /// End time (time); forever when omitted.
    #[serde(default)]
    pub until: Option<f64>,
}

/// Sleep keys.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SleepKey {
    /// Speed threshold (length/time).
    pub speed: f64,
    /// Quiet steps before sleeping.
    pub steps: u32,
}

/// A tool in a scene.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolKey {
    /// Name.
    pub name: String,
    /// Shape (lengths in scene units).
    pub shape: ShapeSpec,
    /// Contact parameters (compliance length/force, margin and max_push length).
    #[serde(default)]
    pub contact: ContactParams,
    /// Scripted trajectory (times and positions in scene units). Without one the tool
    /// waits at its first keyframe or the origin for poses from outside.
    #[serde(default)]
    pub trajectory: Vec<Keyframe>,
    /// Seconds without a new pose after which a streamed tool is retracted.
    #[serde(default)]
    pub pose_timeout: Option<f64>,
    /// Virtual coupling to the device (mass, inertia and the device's limits in
    /// scene units); on by default for a streamed tool ([`crate::haptic::coupling`]).
    #[serde(default)]
    pub coupling: Option<CouplingSpec>,
}

/// The whole scene file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// Name.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Base units (SI when omitted).
    #[serde(default)]
    pub units: Option<UnitsSpec>,
    /// Mesh source.
    pub mesh: MeshSpec,
    /// Masses.
    pub mass: MassKey,
    /// Fixed nodes.
    #[serde(default)]
    pub fixed: Vec<FixedSelector>,
    /// Material.
    pub material: MaterialKey,
    /// Constraints.
    #[serde(default)]
    pub constraints: ConstraintsKey,
    /// Solver.
    pub solver: SolverKey,
    /// Gravity (length/time^2).
    #[serde(default)]
    pub gravity: [f64; 3],
    /// Loads.
    #[serde(default)]
    pub loads: Vec<LoadKey>,
    /// Sleep.
    #[serde(default)]
    pub sleep: Option<SleepKey>,
    /// Tools.
    #[serde(default)]
    pub tools: Vec<ToolKey>,
}

/// A loaded scene: the simulation plus what drives it headless.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// Scene name.
    pub name: String,
    /// The simulation.
    pub sim: Simulation,
    /// Per tool, its scripted trajectory (SI), if any.
    pub trajectories: Vec<Option<Trajectory>>,
    /// Per tool, its pose timeout (s), if any.
    pub pose_timeouts: Vec<Option<f64>>,
    /// Per tool, its virtual coupling (SI), if it has one: every streamed tool
    /// unless its scene says `coupling: { enabled: false }`.
    pub couplings: Vec<Option<CouplingSpec>>,
    /// The parsed file (scene units).
    pub file: SceneFile,
    /// The scene's source text.
    pub source: String,
}

impl Scenario {
    /// Sets each scripted tool to its pose at the end of the next step.
    pub fn drive_tools(&mut self) {
        let t = self.sim.state.time + self.sim.params.dt;
        for (tool, tr) in self.sim.contact.tools.iter_mut().zip(&self.trajectories) {
            if let Some(tr) = tr {
                tool.set_pose(tr.at(t));
            }
        }
    }
}

/// Finds the line of a key path in YAML text (best effort: each key searched
/// after the previous one).
fn locate(text: &str, key: &str) -> Option<usize> {
    let mut from = 0usize;
    let mut line = None;
    for part in key.split('.') {
        let name = part.split('[').next().unwrap_or(part);
        let pat = format!("{name}:");
        let (k, _) = text.lines().enumerate().skip(from).find(|(_, l)| {
            let t = l
                .trim_start()
                .trim_start_matches("- ")
                .trim_start_matches('{')
                .trim_start();
            t.starts_with(&pat)
                || l.contains(&format!(" {pat}"))
                || l.contains(&format!("{{{pat}"))
                || l.contains(&format!(", {pat}"))
        })?;
        from = k;
        line = Some(k + 1);
    }
    line
}

/// The most substeps per step a scene may ask for (`solver.substeps`): each costs a
/// whole force and constraint pass, so 1000 is already far slower than real time.
pub const MAX_SUBSTEPS: u32 = 1000;

/// The most constraint sweeps per substep a scene may ask for
/// (`constraints.iterations`).
pub const MAX_ITERATIONS: u32 = 1000;

/// The largest scene file read (the bundled ones are a few KB).
pub const MAX_SCENE_BYTES: u64 = 4 << 20;

/// The deepest nesting of YAML collections a scene may have (the bundled ones nest 4
/// deep). Checked by [`check_yaml_shape`] before the YAML parser sees the text: a
/// document nested 100,000 deep takes the parser more than 10 s.
pub const MAX_YAML_DEPTH: usize = 64;

/// Checks YAML text for its size and, line by line, for how deep its collections
/// nest (block indentation levels, `- ` items opened on one line, `[` and `{`
/// outside quotes), so that a hostile document is refused before it is parsed.
/// The estimate counts a level for each of these, so it is never below the parser's.
pub fn check_yaml_shape(text: &str, name: &str) -> Result<(), SceneError> {
    let err = |msg: String| SceneError::Parse {
        path: name.into(),
        msg,
    };
    if text.len() as u64 > MAX_SCENE_BYTES {
        return Err(err(format!(
            "{} bytes of YAML, more than the limit of {MAX_SCENE_BYTES} (scene::MAX_SCENE_BYTES)",
            text.len()
        )));
    }
    let mut indents: Vec<usize> = Vec::new();
    let mut flow = 0usize;
    for (i, line) in text.lines().enumerate() {
        let body = line.trim_start_matches(' ');
        if body.is_empty() || body.starts_with('#') {
            continue;
        }
        let indent = line.len() - body.len();
        if flow == 0 {
            while indents.last().is_some_and(|&t| t > indent) {
                indents.pop();
            }
            if indents.last().is_none_or(|&t| t < indent) {
                indents.push(indent);
            }
        }
        // Sequence entries opened on this line ("- - - x").
        let mut rest = body;
        let mut dashes = 0;
        while let Some(r) = rest.strip_prefix("- ").or_else(|| rest.strip_prefix("? ")) {
            dashes += 1;
            rest = r.trim_start_matches(' ');
        }
        if rest == "-" {
            dashes += 1;
        }
        let mut deepest = flow;
        let mut quote: Option<char> = None;
        let mut prev = ' ';
        for ch in rest.chars() {
            match quote {
                Some(q) if ch == q => quote = None,
                Some(_) => {}
                None => match ch {
                    '"' | '\'' => quote = Some(ch),
                    '#' if prev == ' ' => break,
                    '[' | '{' => {
                        flow += 1;
                        deepest = deepest.max(flow);
                    }
                    ']' | '}' => flow = flow.saturating_sub(1),
                    _ => {}
                },
            }
            prev = ch;
        }
        let depth = indents.len() + dashes + deepest;
        if depth > MAX_YAML_DEPTH {
            return Err(err(format!(
                "line {}: the YAML nests {depth} levels deep here, more than the limit of {MAX_YAML_DEPTH} (scene::MAX_YAML_DEPTH)",
                i + 1
            )));
        }
    }
    Ok(())
}

struct Ctx<'a> {
    path: &'a str,
    text: &'a str,
}

impl Ctx<'_> {
    fn err(&self, key: &str, msg: impl Into<String>) -> SceneError {
        SceneError::Invalid {
            path: self.path.into(),
            line: locate(self.text, key),
            key: key.into(),
            msg: msg.into(),
        }
    }
    fn pos(&self, key: &str, v: f64) -> Result<f64, SceneError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(key, format!("must be a positive finite number, got {v}")))
        }
    }
    /// An iteration count from 1 to `max`.
    fn count(&self, key: &str, n: u32, max: u32) -> Result<u32, SceneError> {
        if n == 0 || n > max {
            return Err(self.err(key, format!("must be 1 to {max}, got {n}")));
        }
        Ok(n)
    }

    fn nonneg(&self, key: &str, v: f64) -> Result<f64, SceneError> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(self.err(
                key,
                format!("must be a non-negative finite number, got {v}"),
            ))
        }
    }
    fn finite3(&self, key: &str, v: [f64; 3]) -> Result<[f64; 3], SceneError> {
        if v.iter().all(|c| c.is_finite()) {
            Ok(v)
        } else {
            Err(self.err(key, format!("must be finite, got {v:?}")))
        }
    }
}

/// Reads and builds a scene file.
pub fn load(path: impl AsRef<Path>) -> Result<Scenario, SceneError> {
    load_with(path, &[])
}

/// Reads a scene file, sets each `key.path=value` of `overrides` (see [`parse`]) and
/// builds it.
pub fn load_with(path: impl AsRef<Path>, overrides: &[String]) -> Result<Scenario, SceneError> {
    let path = path.as_ref();
    let io = |e| SceneError::Io {
        path: path.display().to_string(),
        source: e,
    };
    let size = std::fs::metadata(path).map_err(io)?.len();
    if size > MAX_SCENE_BYTES {
        return Err(SceneError::Parse {
            path: path.display().to_string(),
            msg: format!(
                "{size} bytes, more than the limit of {MAX_SCENE_BYTES} for a scene (scene::MAX_SCENE_BYTES)"
            ),
        });
    }
    let text = std::fs::read_to_string(path).map_err(io)?;
    let base = path.parent().unwrap_or(Path::new("."));
    let name = path.display().to_string();
    let (file, as_run) = parse_as_run(&text, &name, overrides)?;
    let mut sc = build(file, &text, &name, base)?;
    if let Some(t) = as_run {
        // The scene as run: a recording attaches this text.
        sc.source = t;
    }
    Ok(sc)
}

/// Builds a scene from YAML text; `name` is quoted in errors and `base` resolves
/// relative file paths.
pub fn from_str(text: &str, name: &str, base: &Path) -> Result<Scenario, SceneError> {
    build(parse(text, name, &[])?, text, name, base)
}

/// Parses YAML scene text, first setting each `key.path=value` of `overrides` (YAML
/// values; `tools[0].contact.compliance=1e-6` indexes a list; a missing last key is
/// added).
pub fn parse(text: &str, name: &str, overrides: &[String]) -> Result<SceneFile, SceneError> {
    Ok(parse_as_run(text, name, overrides)?.0)
}

/// As [`parse`], also returning, when there are overrides, the scene text as run
/// (the document with them set).
pub fn parse_as_run(
    text: &str,
    name: &str,
    overrides: &[String],
) -> Result<(SceneFile, Option<String>), SceneError> {
    let perr = |msg: String| SceneError::Parse {
        path: name.into(),
        msg,
    };
    check_yaml_shape(text, name)?;
    // Enums are written as single-key maps (`blob: {...}`), not YAML tags. Straight
    // from the text, errors keep their line and column.
    if overrides.is_empty() {
        let de = serde_yaml_ng::Deserializer::from_str(text);
        let file = serde_yaml_ng::with::singleton_map_recursive::deserialize(de)
            .map_err(|e| perr(e.to_string()))?;
        return Ok((file, None));
    }
    let mut doc: serde_yaml_ng::Value =
        serde_yaml_ng::from_str(text).map_err(|e| perr(e.to_string()))?;
    for o in overrides {
        set_key(&mut doc, o).map_err(|msg| SceneError::Invalid {
            path: name.into(),
            line: None,
            key: o.split('=').next().unwrap_or(o).into(),
            msg: format!("override '{o}': {msg}"),
        })?;
    }
    let as_run = serde_yaml_ng::to_string(&doc).ok();
    let file = serde_yaml_ng::with::singleton_map_recursive::deserialize(doc)
        .map_err(|e| perr(e.to_string()))?;
    Ok((file, as_run))
}

/// Sets `key.path=value` in a YAML document.
fn set_key(doc: &mut serde_yaml_ng::Value, assignment: &str) -> Result<(), String> {
    use serde_yaml_ng::Value;
    let (key, value) = assignment
        .split_once('=')
        .ok_or("expected key.path=value")?;
    check_yaml_shape(value, "value").map_err(|e| e.to_string())?;
    let value: Value = serde_yaml_ng::from_str(value).map_err(|e| format!("value: {e}"))?;
    let parts: Vec<&str> = key.trim().split('.').collect();
    let mut cur = doc;
    for (i, part) in parts.iter().enumerate() {
        let (name, index) = match part.split_once('[') {
            Some((n, rest)) => {
                let idx = rest
                    .strip_suffix(']')
                    .and_then(|r| r.parse::<usize>().ok())
                    .ok_or_else(|| format!("'{part}': expected name[index]"))?;
                (n, Some(idx))
            }
            None => (*part, None),
        };
        let last = i + 1 == parts.len() && index.is_none();
        let map = cur
            .as_mapping_mut()
            .ok_or_else(|| format!("'{name}' is inside something that is not a mapping"))?;
        // A key written as a number (a region's label, `regions: { 2: .. }`) is a
        // number in YAML, not a string: `regions.2` finds it, and makes one.
        let string = Value::String(name.to_string());
        let k = match name.parse::<u64>() {
            Ok(n) if !map.contains_key(&string) => Value::Number(n.into()),
            _ => string,
        };
        if last {
            map.insert(k, value);
            return Ok(());
        }
        cur = map
            .get_mut(&k)
            .ok_or_else(|| format!("the scene has no key '{name}'"))?;
        if let Some(idx) = index {
            let seq = cur
                .as_sequence_mut()
                .ok_or_else(|| format!("'{name}' is not a list"))?;
            let len = seq.len();
            let item = seq
                .get_mut(idx)
                .ok_or_else(|| format!("'{name}' has {len} items, no [{idx}]"))?;
            if i + 1 == parts.len() {
                *item = value;
                return Ok(());
            }
            cur = item;
        }
    }
    Err("empty key".into())
}

/// Every file a scene refers to (the mesh, tool meshes), as written in it.
pub fn referenced_files(file: &SceneFile) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let MeshSpec::File { path, .. } = &file.mesh {
        out.push(path.clone());
    }
    for t in &file.tools {
        if let ShapeSpec::Mesh { path, .. } = &t.shape {
            out.push(path.clone());
        }
    }
    out
}

/// Replaces every file reference of a scene by `f(reference)`.
pub fn map_files(file: &mut SceneFile, f: impl Fn(&Path) -> PathBuf) {
    if let MeshSpec::File { path, .. } = &mut file.mesh {
        *path = f(path);
    }
    for t in &mut file.tools {
        if let ShapeSpec::Mesh { path, .. } = &mut t.shape {
            *path = f(path);
        }
    }
}

fn scale_sel(sel: &FixedSelector, l: f64) -> FixedSelector {
    let s3 = |v: &[f64; 3]| v.map(|c| c * l);
    match sel {
        FixedSelector::Ids(ids) => FixedSelector::Ids(ids.clone()),
        FixedSelector::Box { min, max } => FixedSelector::Box {
            min: s3(min),
            max: s3(max),
        },
        FixedSelector::Plane {
            point,
            normal,
            tolerance,
        } => FixedSelector::Plane {
            point: s3(point),
            normal: *normal,
            tolerance: tolerance * l,
        },
    }
}

fn check_sel(c: &Ctx, key: &str, sel: &FixedSelector) -> Result<(), SceneError> {
    match sel {
        FixedSelector::Ids(_) => Ok(()),
        FixedSelector::Box { min, max } => {
            c.finite3(&format!("{key}.box.min"), *min)?;
            c.finite3(&format!("{key}.box.max"), *max)?;
            Ok(())
        }
        FixedSelector::Plane {
            point,
            normal,
            tolerance,
        } => {
            c.finite3(&format!("{key}.plane.point"), *point)?;
            c.finite3(&format!("{key}.plane.normal"), *normal)?;
            c.nonneg(&format!("{key}.plane.tolerance"), *tolerance)?;
            Ok(())
        }
    }
}

/// Builds a parsed scene; `text` (its source) locates keys in errors, `base`
/// resolves relative file paths.
pub fn build(file: SceneFile, text: &str, name: &str, base: &Path) -> Result<Scenario, SceneError> {
    let c = Ctx { path: name, text };
    let u = match &file.units {
        Some(s) => Units::from_spec(s).map_err(|e| c.err("units", e))?,
        None => Units::SI,
    };
    let l = u.l;
    let mesh_err = |e: MeshError| SceneError::Mesh {
        path: name.into(),
        source: e,
    };
    // Mesh.
    let mesh: TetMesh = match &file.mesh {
        MeshSpec::File {
            path,
            scale,
            offset,
        } => {
            let scale = c.pos("mesh.file.scale", *scale)?;
            let off = Vec3::from(c.finite3("mesh.file.offset", *offset)?) * l;
            let full = if path.is_absolute() {
                path.clone()
            } else {
                base.join(path)
            };
            let m = io::read(&full).map_err(mesh_err)?;
            m.mapped(|p| p * (scale * l) + off, &full.display().to_string())
                .map_err(mesh_err)?
        }
        MeshSpec::Box {
            min,
            max,
            cells,
            split,
        } => {
            let (lo, hi) = (
                Vec3::from(c.finite3("mesh.box.min", *min)?) * l,
                Vec3::from(c.finite3("mesh.box.max", *max)?) * l,
            );
            if (0..3).any(|a| hi[a] <= lo[a]) {
                return Err(c.err("mesh.box.max", "must exceed mesh.box.min on every axis"));
            }
            if cells.contains(&0) {
                return Err(c.err("mesh.box.cells", "every count must be at least 1"));
            }
            box_grid(lo, hi, *cells, *split).map_err(|e| match e {
                MeshError::TooLarge { .. } => c.err("mesh.box.cells", e.to_string()),
                e => mesh_err(e),
            })?
        }
        MeshSpec::Blob {
            cells,
            radii,
            bend,
            center,
        } => {
            if *cells == 0 {
                return Err(c.err("mesh.blob.cells", "must be at least 1"));
            }
            let r = c.finite3("mesh.blob.radii", *radii)?;
            for (k, v) in r.iter().enumerate() {
                c.pos(&format!("mesh.blob.radii[{k}]"), *v)?;
            }
            if !bend.is_finite() {
                return Err(c.err("mesh.blob.bend", "must be finite"));
            }
            let ctr = Vec3::from(c.finite3("mesh.blob.center", *center)?) * l;
            let m = blob(*cells, Vec3::from(r) * l, *bend).map_err(|e| match e {
                MeshError::TooLarge { .. } => c.err("mesh.blob.cells", e.to_string()),
                e => mesh_err(e),
            })?;
            m.mapped(|p| p + ctr, "blob").map_err(mesh_err)?
        }
    };
    // Mass.
    let mass = match file.mass {
        MassKey::Density(rho) => {
            MassSpec::Density(c.pos("mass.density", rho)? * u.factor(1, -3, 0))
        }
        MassKey::PerNode(m) => MassSpec::PerNode(c.pos("mass.per_node", m)? * u.factor(1, 0, 0)),
    };
    let mut fixed = Vec::new();
    for (k, sel) in file.fixed.iter().enumerate() {
        check_sel(&c, &format!("fixed[{k}]"), sel)?;
        fixed.push(scale_sel(sel, l));
    }
    let mut model = Model::new(mesh, mass, &fixed).map_err(|e| c.err("fixed", e.to_string()))?;
    // Material.
    let mat = &file.material;
    regions_si(&c, mat, mass, &u, &mut model)?;
    let f_l = u.factor(1, 0, -2); // force/length
    let calibrated = mat.young_modulus.is_some();
    let fem_model = match mat.model {
        MaterialModel::Springs => None,
        MaterialModel::Corotated => Some(FemModel::Corotated),
        MaterialModel::NeoHookean => Some(FemModel::NeoHookean),
    };
    // Young's modulus in SI, for the FEM materials or the springs' calibration.
    let young = match mat.young_modulus {
        Some(e) => Some(c.pos("material.young_modulus", e)? * u.factor(1, -1, -2)),
        None => None,
    };
    let fem = match fem_model {
        None => None,
        Some(model) => {
            let required = |key: &str| c.err(key, "is required by the FEM material models");
            let e = young.ok_or_else(|| required("material.young_modulus"))?;
            let nu = mat
                .poisson_ratio
                .ok_or_else(|| required("material.poisson_ratio"))?;
            if !(nu > -1.0 && nu < 0.5) {
                return Err(c.err(
                    "material.poisson_ratio",
                    format!("must be in (-1, 0.5), got {nu}"),
                ));
            }
            Some(FemMaterial {
                model,
                young_modulus: e,
                poisson_ratio: nu,
            })
        }
    };
    let spring = match (&mat.spring, &fem) {
        // Unused: a FEM material's springs carry only damping and constraints.
        (_, Some(_)) => SpringLaw::Linear { k: 0.0 },
        (None, None) => return Err(c.err(
            "material.spring",
            "is required by the springs model (or set material.model to corotated or neo_hookean)",
        )),
        (Some(key), None) => match key {
            SpringKey::Linear { k } => {
                let k = match (k, calibrated) {
                    (Some(k), _) => {
                        c.pos("material.spring.k", *k)? * if calibrated { 1.0 } else { f_l }
                    }
                    (None, true) => 1.0,
                    (None, false) => {
                        return Err(c.err(
                            "material.spring",
                            "k is required unless young_modulus is given",
                        ))
                    }
                };
                SpringLaw::Linear { k }
            }
            SpringKey::CubicLinear { k1, k2, dl_c } => {
                let k2 = c.nonneg("material.spring.k2", *k2)? * u.factor(1, -2, -2);
                let dl_c = c.pos("material.spring.dl_c", *dl_c)? * l;
                match (k1, calibrated) {
                (Some(k1), false) => SpringLaw::CubicLinear { k1: c.pos("material.spring.k1", *k1)? * f_l, k2, dl_c },
                // Calibrated: k1 = 1 multiplies the per-spring stiffness; k2 keeps its
                // ratio to the small-strain stiffness, per unit k1 of the file.
                (Some(k1), true) => {
                    let k1s = c.pos("material.spring.k1", *k1)? * f_l;
                    SpringLaw::CubicLinear { k1: 1.0, k2: k2 / k1s, dl_c }
                }
                (None, true) => return Err(c.err("material.spring", "with young_modulus, cubic_linear still needs k1 (with k2) to set the cubic's shape k2/k1")),
                (None, false) => return Err(c.err("material.spring", "k1 is required")),
            }
            }
            SpringKey::SeedLiteral { k1, k2, dl_c, a, b } => {
                if calibrated {
                    return Err(c.err(
                        "material.young_modulus",
                        "cannot be combined with the seed_literal law",
                    ));
                }
                SpringLaw::SeedLiteral {
                    k1: c.pos("material.spring.k1", *k1)? * f_l,
                    k2: c.nonneg("material.spring.k2", *k2)? * u.factor(1, -2, -2),
                    dl_c: c.pos("material.spring.dl_c", *dl_c)? * l,
                    a: c.nonneg("material.spring.a", *a)? * f_l,
                    b: c.nonneg("material.spring.b", *b)? * u.factor(1, 1, -2),
                }
            }
        },
    };
    let damping = match &mat.damping {
        Some(d) => Some(Damping {
            b0: c.nonneg("material.damping.b0", d.b0)? * u.factor(1, 0, -1),
            b1: c.nonneg("material.damping.b1", d.b1)? * u.factor(1, -1, 0),
        }),
        None => None,
    };
    let mut volume = None;
    if let (Some(e), None) = (young, &fem) {
        calibrate_springs(&mut model, e, mat.calibration.unwrap_or(Calibration::Lloyd));
        if let Some(nu) = mat.poisson_ratio {
            if !(nu.is_finite() && (-1.0..0.5).contains(&nu)) {
                return Err(c.err(
                    "material.poisson_ratio",
                    format!("must be in [-1, 0.5), got {nu}"),
                ));
            }
            // Springs alone act as a material with nu = 1/4 (K = 2E/3); the volume
            // springs add the rest of the bulk modulus K = E / (3 (1 - 2 nu)), per tet
            // as energy K_extra / 2 dV^2 / V0, i.e. k3 = K_extra / V0 (each tet with
            // its region's nu).
            let k_extra = |nu: f64| (e / (3.0 * (1.0 - 2.0 * nu)) - 2.0 * e / 3.0).max(0.0);
            let tets = &mut model.tets;
            let own = |t: usize| tets.poisson_ratio.get(t).copied().flatten();
            // (Each tet's stiffness multiple and rest volume are positive, so a
            // tet's k3 is positive exactly where its K_extra is.)
            let k: Vec<f64> = (0..tets.nodes.len())
                .map(|t| k_extra(own(t).unwrap_or(nu)) * tets.stiffness[t] / tets.rest_volume[t])
                .collect();
            if k.iter().any(|&k| k > 0.0) {
                tets.k3_scale = k;
                let mult = match &mat.volume {
                    Some(v) => c.pos("material.volume.k3", v.k3.unwrap_or(1.0))?,
                    None => 1.0,
                };
                volume = Some(VolumeSpring {
                    form: VolumeForm::Gradient,
                    k3: mult,
                });
            }
        }
    }
    if volume.is_none() && fem.is_none() {
        if let Some(v) = &mat.volume {
            let k3 = v.k3.ok_or_else(|| {
                c.err(
                    "material.volume",
                    "k3 is required unless poisson_ratio is given",
                )
            })?;
            let dim = match v.form {
                VolumeForm::Gradient => u.factor(1, -4, -2),
                VolumeForm::SeedCentroid => u.factor(1, -2, -2),
            };
            volume = Some(VolumeSpring {
                form: v.form,
                k3: c.pos("material.volume.k3", k3)? * dim,
            });
        }
    }
    // Solver and constraints.
    let s = &file.solver;
    let mut params = Params::new(c.pos("solver.dt", s.dt)? * u.t, spring);
    params.substeps = c.count("solver.substeps", s.substeps, MAX_SUBSTEPS)?;
    params.integrator = s.integrator;
    if s.integrator == Integrator::BackwardEuler && fem.is_none() {
        return Err(c.err(
            "solver.integrator",
            "backward_euler needs a FEM material (material.model: corotated or neo_hookean)",
        ));
    }
    params.fem = fem;
    if let Some(n) = s.newton_iterations {
        params.implicit.newton_iterations = c.count("solver.newton_iterations", n, 100)?;
    }
    if let Some(n) = s.cg_iterations {
        params.implicit.cg_iterations = c.count("solver.cg_iterations", n, 100_000)?;
    }
    if let Some(t) = s.cg_tolerance {
        let t = c.pos("solver.cg_tolerance", t)?;
        if t >= 1.0 {
            return Err(c.err("solver.cg_tolerance", format!("must be below 1, got {t}")));
        }
        params.implicit.cg_tolerance = t;
    }
    params.damping = damping;
    if let Some(d) = mat.drag {
        params.drag = Some(c.nonneg("material.drag", d)? / u.t);
    }
    params.volume = volume;
    params.gravity = Vec3::from(c.finite3("gravity", file.gravity)?) * u.factor(0, 1, -2);
    let cons = &file.constraints;
    params.iterations = c.count("constraints.iterations", cons.iterations, MAX_ITERATIONS)?;
    if let Some(lk) = &cons.length {
        let t = c.pos("constraints.length.tau0", lk.tau0)?;
        if t >= 1.0 {
            return Err(c.err(
                "constraints.length.tau0",
                format!("must be below 1 (a strain limit), got {t}"),
            ));
        }
        params.tau0 = Some(t);
    }
    if let Some(b) = &cons.bending {
        let d = c.pos("constraints.bending.delta0_deg", b.delta0_deg)?;
        if d >= 180.0 {
            return Err(c.err(
                "constraints.bending.delta0_deg",
                format!("must be below 180, got {d}"),
            ));
        }
        params.bending = Some((d.to_radians(), b.mode));
    }
    for (k, lk) in file.loads.iter().enumerate() {
        let key = format!("loads[{k}]");
        check_sel(&c, &format!("{key}.nodes"), &lk.nodes)?;
        let mut sel = vec![false; model.node_count()];
        scale_sel(&lk.nodes, l)
            .apply(&model.mesh.nodes, &mut sel)
            .map_err(|e| c.err(&format!("{key}.nodes"), e))?;
        let nodes: Vec<u32> = (0..sel.len() as u32).filter(|&i| sel[i as usize]).collect();
        if nodes.is_empty() {
            return Err(c.err(&format!("{key}.nodes"), "selects no node"));
        }
        let fu = u.factor(1, 1, -2);
        let force = match (lk.force, lk.total) {
            (Some(f), None) => Vec3::from(c.finite3(&format!("{key}.force"), f)?) * fu,
            (None, Some(t)) => {
                Vec3::from(c.finite3(&format!("{key}.total"), t)?) * (fu / nodes.len() as f64)
            }
            _ => return Err(c.err(&key, "give exactly one of force (per node) or total")),
        };
        let ramp = c.nonneg(&format!("{key}.ramp"), lk.ramp)? * u.t;
        let until = match lk.until {
            Some(t) => c.pos(&format!("{key}.until"), t)? * u.t,
            None => f64::INFINITY,
        };
        params.loads.push(Load {
            nodes,
            force,
            ramp,
            until,
        });
    }
    if let Some(sl) = &file.sleep {
        params.sleep = Some((
            c.pos("sleep.speed", sl.speed)? * u.factor(0, 1, -1),
            sl.steps.max(1),
        ));
    }
    // Tools.
    let mean_edge = model.springs.rest_length.iter().sum::<f64>()
        / model.springs.rest_length.len().max(1) as f64;
    let mut tools = Vec::new();
    let mut trajectories = Vec::new();
    let mut timeouts = Vec::new();
    let mut couplings = Vec::new();
    for (k, tk) in file.tools.iter().enumerate() {
        let key = format!("tools[{k}]");
        if tk.name.is_empty()
            || !tk
                .name
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || ch == '_')
        {
            return Err(c.err(
                &format!("{key}.name"),
                format!(
                    "'{}' must be non-empty letters, digits and '_' (it becomes a ROS topic name)",
                    tk.name
                ),
            ));
        }
        if file.tools[..k].iter().any(|o| o.name == tk.name) {
            return Err(c.err(
                &format!("{key}.name"),
                format!("tool name '{}' is used twice", tk.name),
            ));
        }
        let shape_si = scale_shape(&tk.shape, l);
        let (shape, is_mesh) = shape_si
            .build(base)
            .map_err(|e| c.err(&format!("{key}.shape"), e))?;
        let mut cp = tk.contact.clone();
        cp.compliance =
            c.nonneg(&format!("{key}.contact.compliance"), cp.compliance)? * u.factor(-1, 0, 2);
        cp.margin = c.nonneg(&format!("{key}.contact.margin"), cp.margin)? * l;
        if let Some(mp) = cp.max_push {
            cp.max_push = Some(c.pos(&format!("{key}.contact.max_push"), mp)? * l);
        }
        if let Some(fh) = cp.filter_hz {
            cp.filter_hz = Some(c.pos(&format!("{key}.contact.filter_hz"), fh)? / u.t);
        }
        if let Some(fr) = &cp.friction {
            c.nonneg(
                &format!("{key}.contact.friction.static"),
                fr.static_coefficient,
            )?;
            c.nonneg(
                &format!("{key}.contact.friction.kinetic"),
                fr.kinetic_coefficient,
            )?;
        }
        let keys: Vec<Keyframe> = tk
            .trajectory
            .iter()
            .map(|kf| Keyframe {
                t: kf.t * u.t,
                position: kf.position.map(|p| p * l),
                orientation: kf.orientation,
            })
            .collect();
        let tr = if keys.is_empty() {
            None
        } else {
            Some(Trajectory::new(&keys).map_err(|e| c.err(&format!("{key}.trajectory"), e))?)
        };
        let pose = tr
            .as_ref()
            .map(|t| t.at(0.0))
            .unwrap_or_else(|| nalgebra::Isometry3::translation(0.0, 0.0, 1e6));
        let coupling = coupling_si(&c, &key, tk, &u, &shape, tr.is_some(), file.solver.dt * u.t)?;
        couplings.push(coupling);
        let mut tool = Tool::new(tk.name.clone(), shape, is_mesh, cp, pose);
        tool.teleport(pose);
        tools.push(tool);
        trajectories.push(tr);
        timeouts.push(match tk.pose_timeout {
            Some(t) => Some(c.pos(&format!("{key}.pose_timeout"), t)? * u.t),
            None => None,
        });
    }
    let contact = ContactWorld::new(
        tools,
        &model.mesh.surface,
        &model.mesh.surface_nodes,
        &model.mesh.nodes,
        mean_edge,
    );
    let mut sim = Simulation::new(model, params, contact);
    sim.set_threads(file.solver.threads)
        .map_err(|e| c.err("solver.threads", e))?;
    Ok(Scenario {
        name: file.name.clone(),
        sim,
        trajectories,
        pose_timeouts: timeouts,
        couplings,
        file,
        source: text.to_string(),
    })
}

fn scale_shape(s: &ShapeSpec, l: f64) -> ShapeSpec {
    match s {
        ShapeSpec::Ball { radius } => ShapeSpec::Ball { radius: radius * l },
        ShapeSpec::Capsule {
            half_height,
            radius,
        } => ShapeSpec::Capsule {
            half_height: half_height * l,
            radius: radius * l,
        },
        ShapeSpec::Cylinder {
            half_height,
            radius,
        } => ShapeSpec::Cylinder {
            half_height: half_height * l,
            radius: radius * l,
        },
        ShapeSpec::Cone {
            half_height,
            radius,
        } => ShapeSpec::Cone {
            half_height: half_height * l,
            radius: radius * l,
        },
        ShapeSpec::Cuboid { half_extents } => ShapeSpec::Cuboid {
            half_extents: half_extents.map(|h| h * l),
        },
        ShapeSpec::ConvexHull { points } => ShapeSpec::ConvexHull {
            points: points.iter().map(|p| p.map(|c| c * l)).collect(),
        },
        ShapeSpec::Mesh { path, scale } => ShapeSpec::Mesh {
            path: path.clone(),
            scale: scale * l,
        },
    }
}

/// Sets each spring's stiffness scale from Young's modulus `e` (Pa).
pub fn calibrate_springs(model: &mut Model, e: f64, method: Calibration) {
    let mut index = std::collections::HashMap::with_capacity(model.springs.ends.len());
    for (k, &[i, j]) in model.springs.ends.iter().enumerate() {
        index.insert((i, j), k);
    }
    let mut k = vec![0.0; model.springs.ends.len()];
    for ((t, &v0), &st) in model
        .tets
        .nodes
        .iter()
        .zip(&model.tets.rest_volume)
        .zip(&model.tets.stiffness)
    {
        let e = e * st;
        let l_eq = (6.0 * 2f64.sqrt() * v0).cbrt();
        for [a, b] in crate::mesh::tet_edges(*t) {
            let key = if a < b { (a, b) } else { (b, a) };
            let s = index[&key];
            k[s] += match method {
                Calibration::Lloyd => 2.0 * 2f64.sqrt() / 25.0 * e * l_eq,
                Calibration::VanGelder => {
                    e * v0 / (model.springs.rest_length[s] * model.springs.rest_length[s])
                }
            };
        }
    }
    model.springs.stiffness_scale = k;
}

/// Applies `material.regions` to the model: each listed region's Young's modulus as
/// a multiple of the material's ([`crate::model::Tets::stiffness`]), its own
/// Poisson's ratio ([`crate::model::Tets::poisson_ratio`]) and its density (the node
/// masses lumped again), every key checked against the mesh's regions.
fn regions_si(
    c: &Ctx,
    mat: &MaterialKey,
    mass: MassSpec,
    u: &Units,
    model: &mut Model,
) -> Result<(), SceneError> {
    if mat.regions.is_empty() {
        return Ok(());
    }
    let present: Vec<u32> = model.mesh.region_counts().iter().map(|r| r.0).collect();
    let listed = || {
        let v: Vec<String> = present.iter().map(|t| t.to_string()).collect();
        v.join(", ")
    };
    let Some(e0) = mat.young_modulus else {
        return Err(c.err(
            "material.regions",
            "needs material.young_modulus (the material of the regions not listed, and the one a runtime change scales)",
        ));
    };
    let e0 = c.pos("material.young_modulus", e0)?;
    let mut stiffness = std::collections::HashMap::new();
    let mut poisson = std::collections::HashMap::new();
    let mut density = std::collections::HashMap::new();
    for (tag, r) in &mat.regions {
        let key = format!("material.regions.{tag}");
        if *tag == 0 || !present.contains(tag) {
            return Err(c.err(
                &key,
                format!(
                    "the mesh has no region {tag} (its regions: {})",
                    if model.mesh.has_regions() {
                        listed()
                    } else {
                        "none, every tetrahedron is untagged".into()
                    }
                ),
            ));
        }
        stiffness.insert(
            *tag,
            c.pos(&format!("{key}.young_modulus"), r.young_modulus)? / e0,
        );
        if let Some(nu) = r.poisson_ratio {
            let key = format!("{key}.poisson_ratio");
            if !(nu > -1.0 && nu < 0.5) {
                return Err(c.err(&key, format!("must be in (-1, 0.5), got {nu}")));
            }
            if mat.poisson_ratio.is_none() {
                return Err(c.err(
                    &key,
                    "needs material.poisson_ratio (that of the regions not listed)",
                ));
            }
            poisson.insert(*tag, nu);
        }
        if let Some(rho) = r.density {
            let MassSpec::Density(_) = mass else {
                return Err(c.err(
                    &format!("{key}.density"),
                    "needs mass: {density: ..} (the masses are per node otherwise)",
                ));
            };
            density.insert(
                *tag,
                c.pos(&format!("{key}.density"), rho)? * u.factor(1, -3, 0),
            );
        }
    }
    for (s, r) in model.tets.stiffness.iter_mut().zip(&model.mesh.regions) {
        *s = stiffness.get(r).copied().unwrap_or(1.0);
    }
    for (nu, r) in model.tets.poisson_ratio.iter_mut().zip(&model.mesh.regions) {
        *nu = poisson.get(r).copied();
    }
    if let (false, MassSpec::Density(rho)) = (density.is_empty(), mass) {
        let rho: Vec<f64> = model
            .mesh
            .regions
            .iter()
            .map(|r| density.get(r).copied().unwrap_or(rho))
            .collect();
        model
            .set_tet_densities(&rho)
            .map_err(|e| c.err("material.regions", e.to_string()))?;
    }
    Ok(())
}

/// Tool `key`'s coupling in SI, checked: the default for a streamed tool (none
/// given), none for a scripted one, an error for `enabled: true` on a scripted tool
/// or a bad number (named by its key). `dt` is the scene's step, the default
/// sample period (the live loop's period replaces it when the session starts).
fn coupling_si(
    c: &Ctx,
    key: &str,
    tk: &ToolKey,
    u: &Units,
    shape: &parry3d_f64::shape::SharedShape,
    scripted: bool,
    dt: f64,
) -> Result<Option<CouplingSpec>, SceneError> {
    let spec = tk.coupling.clone().unwrap_or_default();
    let ck = format!("{key}.coupling");
    match (spec.enabled, scripted) {
        (Some(false), _) | (None, true) => return Ok(None),
        (Some(true), true) => return Err(c.err(
            &format!("{ck}.enabled"),
            "a tool with a trajectory has no device to couple to (coupling is for streamed tools)",
        )),
        _ => {}
    }
    let f = |v: f64, a, b, t| v * u.factor(a, b, t);
    let d = &spec.device;
    let si = CouplingSpec {
        enabled: spec.enabled,
        mass: f(spec.mass, 1, 0, 0),
        inertia: spec.inertia.map(|i| f(i, 1, 2, 0)),
        damping_ratio: spec.damping_ratio,
        device: crate::haptic::coupling::DeviceLimits {
            max_stiffness: f(d.max_stiffness, 1, 0, -2),
            max_force: f(d.max_force, 1, 1, -2),
            sample_period: d.sample_period.map(|t| t * u.t),
            damping: d.damping.map(|b| f(b, 1, 0, -1)),
            max_force_rate: d.max_force_rate.map(|r| f(r, 1, 1, -3)),
            max_angular_stiffness: d.max_angular_stiffness.map(|k| f(k, 1, 2, -2)),
            max_torque: f(d.max_torque, 1, 2, -2),
        },
    };
    Gains::choose(&si, tool_radius(shape), dt)
        .map_err(|e| c.err(&format!("{ck}.{}", e.key), e.msg))?;
    Ok(Some(si))
}

/// The radius of a tool's bounding sphere about its frame's origin (m): the length
/// the coupling's default inertia and rotational stiffness are taken at.
pub fn tool_radius(shape: &parry3d_f64::shape::SharedShape) -> f64 {
    let s = shape.compute_local_bounding_sphere();
    s.center().coords.norm() + s.radius()
}
