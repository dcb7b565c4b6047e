//! The settings of a running session that can change between ticks: the node's ROS 2
//! parameters (`palpate serve`), each a scene key in SI units.
//!
//! A change is an [`crate::session::Event::Param`]: the loop checks it
//! ([`check_all`]), applies it between two ticks and records it, so a replay applies
//! the same value at the same tick and reproduces the session bit for bit. The step
//! picks the change up by itself: the plan of a substep is rebuilt when the
//! parameters differ from those it was built from ([`crate::sim::Simulation`]).
//!
//! Only the keys the scene has are parameters (a springs material has no Young's
//! modulus; damping that is off stays off). The loop and mesh rates are read-only
//! parameters of the node (they need a restart), listed by the node itself.
//!
//! - **The spring law** (`material.spring.*`, the `springs` material only): the
//!   numeric constants of the law in use ([`crate::sim::forces::SpringLaw`]), each
//!   kept where the law stays defined: `k`, `k1`, `dl_c` positive, `k2`, `a`, `b`
//!   non-negative, no upper bound (the law's scale is the mesh's and the scene's
//!   units'). Springs calibrated from Young's modulus have their stiffness from it
//!   (the law's `k1` is 1, a factor of each spring's calibrated stiffness), so their
//!   constants are the cubic's shape `k2_over_k1` (1/m^2, the scene's `k2 / k1`) and
//!   `dl_c`; a calibrated linear law has none.
//! - **A coupled tool's gains** (`tools.<name>.coupling.*`,
//!   [`crate::haptic::coupling`]): `stiffness` `K` up to the device's `K_max`,
//!   `damping` `B`, `damping_ratio` `zeta` (the tool's damping against the world is
//!   chosen again from it), and the same in rotation (`angular_stiffness` up to
//!   `K_max,r`, `angular_damping`). A set that breaks Colgate's bound `b > K T / 2
//!   + B` (or its rotational twin) for the device's `b` and `T` is refused with the
//!   numbers of the bound ([`ParamError::Bound`]); the descriptor says the bound in
//!   its `additional_constraints`.
//!
//! A bound that ties two parameters is checked on the whole set before any of it
//! becomes an event ([`check_all`]): in a plain set each value against the ones
//! before it, in an atomic set the values together (so raising `K` and lowering `B`
//! at once is taken when the end state is passive). [`set`] applies one value
//! within its own range only, so that the events of an atomic set replay one after
//! the other as they ran.

use super::Session;
use crate::haptic::coupling::Tuning;
use crate::sim::forces::SpringLaw;

/// The type of a parameter's value, as ROS 2 names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// `double`.
    Double,
    /// `integer` (the value is a whole number, stored as `f64`, exact to 2^53).
    Integer,
}

/// A parameter with its descriptor and current value.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// Name (`material.young_modulus`, `tools.probe.contact.margin`).
    pub name: String,
    /// What it is, with its unit.
    pub description: &'static str,
    /// Its type.
    pub kind: Kind,
    /// Smallest value accepted.
    pub min: f64,
    /// Largest value accepted.
    pub max: f64,
    /// Whether a change needs a restart (refused while running).
    pub read_only: bool,
    /// Whether `min` itself is refused (a constant that must be positive).
    pub exclusive_min: bool,
    /// What the range cannot say (the descriptor's `additional_constraints`):
    /// a bound tied to other parameters, or "> 0"; empty when none.
    pub constraints: String,
    /// The current value.
    pub value: f64,
}

/// Why a change was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// No such parameter in this session.
    #[error("no parameter '{0}' in this session (list_parameters names them)")]
    Unknown(String),
    /// Read-only.
    #[error("parameter '{0}' is read-only: changing it needs a restart")]
    ReadOnly(String),
    /// Outside its range, or not a whole number for an integer.
    #[error("parameter '{name}' = {value}: must be {what} in {from}{min}, {max}]")]
    Range {
        /// Name.
        name: String,
        /// Value asked for.
        value: f64,
        /// "a number" or "a whole number".
        what: &'static str,
        /// "[" when `min` is accepted, "(" when not.
        from: &'static str,
        /// Smallest accepted (or the bound above it).
        min: f64,
        /// Largest accepted.
        max: f64,
    },
    /// Within its range, but breaking a bound it shares with other parameters (a
    /// coupling's passivity).
    #[error("parameter '{name}' = {value}: {reason}")]
    Bound {
        /// Name.
        name: String,
        /// Value asked for.
        value: f64,
        /// The bound and its numbers.
        reason: String,
    },
}

fn param(
    name: impl Into<String>,
    description: &'static str,
    kind: Kind,
    (min, max): (f64, f64),
    value: f64,
) -> Param {
    Param {
        name: name.into(),
        description,
        kind,
        min,
        max,
        read_only: false,
        exclusive_min: false,
        constraints: String::new(),
        value,
    }
}

/// A constant that must be positive, without an upper bound.
fn positive(name: &str, description: &'static str, value: f64) -> Param {
    Param {
        exclusive_min: true,
        constraints: "> 0 (the spring law needs it)".into(),
        ..param(name, description, Kind::Double, (0.0, f64::INFINITY), value)
    }
}

/// A constant that must be non-negative, without an upper bound.
fn non_negative(name: &str, description: &'static str, value: f64) -> Param {
    param(name, description, Kind::Double, (0.0, f64::INFINITY), value)
}

/// The keys of a coupled tool's parameters, in [`Tuning`]'s order.
const COUPLING_KEYS: [&str; 5] = [
    "stiffness",
    "damping",
    "damping_ratio",
    "angular_stiffness",
    "angular_damping",
];

fn coupling_name(tool: &str, key: &str) -> String {
    format!("tools.{tool}.coupling.{key}")
}

/// The parameters of `s`, sorted by name, with their current values.
pub fn list(s: &Session) -> Vec<Param> {
    use Kind::{Double, Integer};
    let p = &s.sc.sim.params;
    let mut out = Vec::new();
    if let Some(f) = &p.fem {
        out.push(param(
            "material.young_modulus",
            "Young's modulus of the FEM material (Pa)",
            Double,
            (10.0, 1.0e7),
            f.young_modulus,
        ));
        out.push(param(
            "material.poisson_ratio",
            "Poisson's ratio of the FEM material",
            Double,
            (0.0, 0.49),
            f.poisson_ratio,
        ));
    }
    if p.fem.is_none() {
        // Calibrated springs take their stiffness from Young's modulus.
        let calibrated = s.sc.file.material.young_modulus.is_some();
        match p.spring {
            SpringLaw::Linear { k } if !calibrated => out.push(positive(
                "material.spring.k",
                "stiffness of the linear spring law (N/m)",
                k,
            )),
            SpringLaw::Linear { .. } => {}
            SpringLaw::CubicLinear { k1, k2, dl_c } => {
                if calibrated {
                    out.push(non_negative(
                        "material.spring.k2_over_k1",
                        "cubic coefficient per unit of each spring's calibrated stiffness (1/m^2)",
                        k2,
                    ));
                } else {
                    out.push(positive(
                        "material.spring.k1",
                        "linear coefficient of the cubic_linear spring law (N/m)",
                        k1,
                    ));
                    out.push(non_negative(
                        "material.spring.k2",
                        "cubic coefficient of the cubic_linear spring law (N/m^3)",
                        k2,
                    ));
                }
                out.push(positive(
                    "material.spring.dl_c",
                    "switch extension of the cubic_linear law, beyond which it is its tangent line (m)",
                    dl_c,
                ));
            }
            SpringLaw::SeedLiteral { k1, k2, dl_c, a, b } => {
                out.push(positive(
                    "material.spring.k1",
                    "linear coefficient of the seed_literal spring law (N/m)",
                    k1,
                ));
                out.push(non_negative(
                    "material.spring.k2",
                    "cubic coefficient of the seed_literal spring law (N/m^3)",
                    k2,
                ));
                out.push(positive(
                    "material.spring.dl_c",
                    "switch extension of the seed_literal law, beyond which it is a |dl| + b (m)",
                    dl_c,
                ));
                out.push(non_negative(
                    "material.spring.a",
                    "slope of the seed_literal law beyond dl_c (N/m)",
                    a,
                ));
                out.push(non_negative(
                    "material.spring.b",
                    "offset of the seed_literal law beyond dl_c (N)",
                    b,
                ));
            }
        }
    }
    if let Some(d) = &p.damping {
        out.push(param(
            "material.damping.b0",
            "spring damping, constant part (N s/m)",
            Double,
            (0.0, 1.0),
            d.b0,
        ));
        out.push(param(
            "material.damping.b1",
            "spring damping, speed-proportional part (N s^2/m^2)",
            Double,
            (0.0, 100.0),
            d.b1,
        ));
    }
    if let Some(d) = p.drag {
        out.push(param(
            "material.drag",
            "mass-proportional drag (1/s)",
            Double,
            (0.0, 1000.0),
            d,
        ));
    }
    if let Some(t) = p.tau0 {
        out.push(param(
            "constraints.length.tau0",
            "length constraint threshold (relative strain)",
            Double,
            (0.001, 1.0),
            t,
        ));
    }
    if let Some((d0, _)) = p.bending {
        out.push(param(
            "constraints.bending.delta0_deg",
            "bending constraint limit (degrees between a spring and its rest direction)",
            Double,
            (0.1, 180.0),
            d0.to_degrees(),
        ));
    }
    out.push(param(
        "constraints.iterations",
        "constraint sweeps per substep (at most)",
        Integer,
        (1.0, 100.0),
        p.iterations as f64,
    ));
    out.push(param(
        "solver.substeps",
        "substeps per tick",
        Integer,
        (1.0, 64.0),
        p.substeps as f64,
    ));
    for (t, c) in s.sc.sim.contact.tools.iter().zip(&s.couplings) {
        if let Some(c) = c {
            let g = &c.gains;
            let (tt, b, br) = (g.sample_period, g.device_damping, g.angular_device_damping);
            let bound = format!(
                "passive only while stiffness * T / 2 + damping < b = {b} N s/m, the device's damping at its period T = {tt} s (Colgate): a value that breaks it is refused"
            );
            let bound_r = format!(
                "passive only while angular_stiffness * T / 2 + angular_damping < b_r = {br} N m s/rad, the device's rotational damping at its period T = {tt} s (Colgate): a value that breaks it is refused"
            );
            let tuned = |key: &str, description, max: f64, value, constraints: &str| Param {
                constraints: constraints.to_string(),
                ..param(
                    coupling_name(&t.name, key),
                    description,
                    Double,
                    (0.0, max),
                    value,
                )
            };
            let tu = g.tuning();
            out.push(tuned(
                "stiffness",
                "virtual coupling stiffness K between the device and the simulated tool (N/m), up to the device's max_stiffness",
                g.max_stiffness,
                tu.stiffness,
                &bound,
            ));
            out.push(tuned(
                "damping",
                "virtual coupling damping B the device feels (N s/m)",
                b,
                tu.damping,
                &bound,
            ));
            out.push(tuned(
                "damping_ratio",
                "damping ratio zeta of the simulated tool: its damping against the world is max(0, 2 zeta sqrt(K m) - B)",
                f64::INFINITY,
                tu.damping_ratio,
                "",
            ));
            out.push(tuned(
                "angular_stiffness",
                "rotational coupling stiffness K_r (N m/rad), up to the device's max_angular_stiffness",
                g.max_angular_stiffness,
                tu.angular_stiffness,
                &bound_r,
            ));
            out.push(tuned(
                "angular_damping",
                "rotational coupling damping B_r the device feels (N m s/rad)",
                br,
                tu.angular_damping,
                &bound_r,
            ));
        }
        out.push(param(
            format!("tools.{}.contact.compliance", t.name),
            "contact compliance (m/N; 0 is rigid)",
            Double,
            (0.0, 1.0),
            t.params.compliance,
        ));
        if let Some(fr) = &t.params.friction {
            out.push(param(
                format!("tools.{}.contact.friction.static", t.name),
                "static Coulomb coefficient of the tool's contact",
                Double,
                (0.0, 10.0),
                fr.static_coefficient,
            ));
            out.push(param(
                format!("tools.{}.contact.friction.kinetic", t.name),
                "kinetic Coulomb coefficient of the tool's contact",
                Double,
                (0.0, 10.0),
                fr.kinetic_coefficient,
            ));
        }
        out.push(param(
            format!("tools.{}.contact.margin", t.name),
            "distance the broad phase looks beyond the tool (m)",
            Double,
            (0.0, 0.05),
            t.params.margin,
        ));
    }
    out.sort_by(|a, b| a.name.cmp(&b.name));
    out
}

/// Whether `name` may be set to `value` in `s`: the reason when not (its range,
/// and the bounds it shares with the other parameters at their current values).
pub fn check(s: &Session, name: &str, value: f64) -> Result<(), ParamError> {
    check_all(s, &[(name.to_string(), value)], false)
        .pop()
        .unwrap_or(Ok(()))
}

/// The verdict on each of `sets` in `s`. Each is checked against its range; a bound
/// it shares with other parameters (a coupling's passivity) is checked with the
/// values before it in `sets` that were accepted (`atomic` false: each as applied
/// in turn), or with all of `sets` at once (`atomic`: the state the whole set
/// leads to, checked only when every value is within its range; the caller then
/// refuses the whole set if any is refused).
pub fn check_all(s: &Session, sets: &[(String, f64)], atomic: bool) -> Vec<Result<(), ParamError>> {
    let mut table = list(s);
    let assign = |t: &mut Vec<Param>, name: &str, v: f64| {
        if let Some(p) = t.iter_mut().find(|p| p.name == name) {
            p.value = v;
        }
    };
    if atomic {
        let mut out: Vec<_> = sets
            .iter()
            .map(|(name, v)| {
                let r = check_range(&table, name, *v);
                if r.is_ok() {
                    assign(&mut table, name, *v);
                }
                r
            })
            .collect();
        if out.iter().all(Result::is_ok) {
            for ((name, v), r) in sets.iter().zip(&mut out) {
                *r = check_bound(s, &table, name, *v);
            }
        }
        out
    } else {
        sets.iter()
            .map(|(name, v)| {
                check_range(&table, name, *v)?;
                let mut next = table.clone();
                assign(&mut next, name, *v);
                check_bound(s, &next, name, *v)?;
                table = next;
                Ok(())
            })
            .collect()
    }
}

/// `value` against `name`'s own range in `table`.
fn check_range(table: &[Param], name: &str, value: f64) -> Result<(), ParamError> {
    let p = table
        .iter()
        .find(|p| p.name == name)
        .ok_or_else(|| ParamError::Unknown(name.to_string()))?;
    if p.read_only {
        return Err(ParamError::ReadOnly(p.name.clone()));
    }
    let whole = p.kind == Kind::Double || value.fract() == 0.0;
    let above_min = if p.exclusive_min {
        value > p.min
    } else {
        value >= p.min
    };
    if !(value.is_finite() && whole && above_min && value <= p.max) {
        return Err(ParamError::Range {
            name: p.name.clone(),
            value,
            what: match p.kind {
                Kind::Double => "a number",
                Kind::Integer => "a whole number",
            },
            from: if p.exclusive_min { "(" } else { "[" },
            min: p.min,
            max: p.max,
        });
    }
    Ok(())
}

/// The bounds `name` shares with other parameters, at the values of `table`: a
/// coupled tool's gains against its device ([`crate::haptic::coupling::Gains::check_tuning`]).
fn check_bound(s: &Session, table: &[Param], name: &str, value: f64) -> Result<(), ParamError> {
    let Some((k, _)) = coupling_key(s, name) else {
        return Ok(());
    };
    let Some(c) = &s.couplings[k] else {
        return Ok(());
    };
    let tool = &s.names[k];
    let get = |key: &str| {
        let n = coupling_name(tool, key);
        table.iter().find(|p| p.name == n).map_or(0.0, |p| p.value)
    };
    let t = Tuning {
        stiffness: get(COUPLING_KEYS[0]),
        damping: get(COUPLING_KEYS[1]),
        damping_ratio: get(COUPLING_KEYS[2]),
        angular_stiffness: get(COUPLING_KEYS[3]),
        angular_damping: get(COUPLING_KEYS[4]),
    };
    c.gains.check_tuning(&t).map_err(|e| ParamError::Bound {
        name: name.to_string(),
        value,
        reason: e.msg,
    })
}

/// The tool index and key of a coupling parameter `tools.<name>.coupling.<key>`.
fn coupling_key<'a>(s: &Session, name: &'a str) -> Option<(usize, &'a str)> {
    let rest = name.strip_prefix("tools.")?;
    s.names.iter().enumerate().find_map(|(k, tool)| {
        let key = rest
            .strip_prefix(tool.as_str())?
            .strip_prefix(".coupling.")?;
        COUPLING_KEYS.contains(&key).then_some((k, key))
    })
}

/// Sets `name` to `value` in `s` after checking it against its own range (not the
/// bounds it shares with other parameters: [`check_all`] is the loop's check of a
/// whole set, before its events are made; see the module docs).
pub fn set(s: &mut Session, name: &str, value: f64) -> Result<(), ParamError> {
    check_range(&list(s), name, value)?;
    if let Some((k, key)) = coupling_key(s, name) {
        if let Some(c) = &mut s.couplings[k] {
            let mut t = c.gains.tuning();
            match key {
                "stiffness" => t.stiffness = value,
                "damping" => t.damping = value,
                "damping_ratio" => t.damping_ratio = value,
                "angular_stiffness" => t.angular_stiffness = value,
                _ => t.angular_damping = value,
            }
            c.gains = c.gains.retuned(&t);
        }
        s.sc.sim.wake();
        return Ok(());
    }
    let p = &mut s.sc.sim.params;
    match name {
        "material.spring.k" => {
            if let SpringLaw::Linear { k } = &mut p.spring {
                *k = value;
            }
        }
        "material.spring.k1" => match &mut p.spring {
            SpringLaw::CubicLinear { k1, .. } | SpringLaw::SeedLiteral { k1, .. } => *k1 = value,
            SpringLaw::Linear { .. } => {}
        },
        "material.spring.k2" | "material.spring.k2_over_k1" => match &mut p.spring {
            SpringLaw::CubicLinear { k2, .. } | SpringLaw::SeedLiteral { k2, .. } => *k2 = value,
            SpringLaw::Linear { .. } => {}
        },
        "material.spring.dl_c" => match &mut p.spring {
            SpringLaw::CubicLinear { dl_c, .. } | SpringLaw::SeedLiteral { dl_c, .. } => {
                *dl_c = value
            }
            SpringLaw::Linear { .. } => {}
        },
        "material.spring.a" => {
            if let SpringLaw::SeedLiteral { a, .. } = &mut p.spring {
                *a = value;
            }
        }
        "material.spring.b" => {
            if let SpringLaw::SeedLiteral { b, .. } = &mut p.spring {
                *b = value;
            }
        }
        "material.young_modulus" => {
            if let Some(f) = &mut p.fem {
                f.young_modulus = value;
            }
        }
        "material.poisson_ratio" => {
            if let Some(f) = &mut p.fem {
                f.poisson_ratio = value;
            }
        }
        "material.damping.b0" => {
            if let Some(d) = &mut p.damping {
                d.b0 = value;
            }
        }
        "material.damping.b1" => {
            if let Some(d) = &mut p.damping {
                d.b1 = value;
            }
        }
        "material.drag" => p.drag = Some(value),
        "constraints.length.tau0" => p.tau0 = Some(value),
        "constraints.bending.delta0_deg" => {
            if let Some(b) = &mut p.bending {
                b.0 = value.to_radians();
            }
        }
        "constraints.iterations" => p.iterations = value as u32,
        "solver.substeps" => p.substeps = value as u32,
        _ => {
            let rest = name.strip_prefix("tools.").unwrap_or("");
            for t in &mut s.sc.sim.contact.tools {
                if let Some(key) = rest
                    .strip_prefix(t.name.as_str())
                    .and_then(|r| r.strip_prefix(".contact."))
                {
                    match (key, &mut t.params.friction) {
                        ("compliance", _) => t.params.compliance = value,
                        ("margin", _) => t.params.margin = value,
                        ("friction.static", Some(fr)) => fr.static_coefficient = value,
                        ("friction.kinetic", Some(fr)) => fr.kinetic_coefficient = value,
                        _ => {}
                    }
                }
            }
        }
    }
    s.sc.sim.wake();
    Ok(())
}
