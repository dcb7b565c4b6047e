//! The settings of a running session that can change between ticks: the node's ROS 2
//! parameters (`palpate serve`), each a scene key in SI units.
//!
//! A change is an [`crate::session::Event::Param`]: the loop checks it
//! ([`check`]), applies it between two ticks and records it, so a replay applies the
//! same value at the same tick and reproduces the session bit for bit. The step
//! picks the change up by itself: the plan of a substep is rebuilt when the
//! parameters differ from those it was built from ([`crate::sim::Simulation`]).
//!
//! Only the keys the scene has are parameters (a springs material has no Young's
//! modulus; damping that is off stays off). The loop and mesh rates are read-only
//! parameters of the node (they need a restart), listed by the node itself.

use super::Session;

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
    #[error("parameter '{name}' = {value}: must be {what} in [{min}, {max}]")]
    Range {
        /// Name.
        name: String,
        /// Value asked for.
        value: f64,
        /// "a number" or "a whole number".
        what: &'static str,
        /// Smallest accepted.
        min: f64,
        /// Largest accepted.
        max: f64,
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
        value,
    }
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
    for t in &s.sc.sim.contact.tools {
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

/// Whether `name` may be set to `value` in `s`: the reason when not.
pub fn check(s: &Session, name: &str, value: f64) -> Result<(), ParamError> {
    let p = list(s)
        .into_iter()
        .find(|p| p.name == name)
        .ok_or_else(|| ParamError::Unknown(name.to_string()))?;
    if p.read_only {
        return Err(ParamError::ReadOnly(p.name));
    }
    let whole = p.kind == Kind::Double || value.fract() == 0.0;
    if !(value.is_finite() && whole && (p.min..=p.max).contains(&value)) {
        return Err(ParamError::Range {
            name: p.name,
            value,
            what: match p.kind {
                Kind::Double => "a number",
                Kind::Integer => "a whole number",
            },
            min: p.min,
            max: p.max,
        });
    }
    Ok(())
}

/// Sets `name` to `value` in `s` after [`check`]ing it.
pub fn set(s: &mut Session, name: &str, value: f64) -> Result<(), ParamError> {
    check(s, name, value)?;
    let p = &mut s.sc.sim.params;
    match name {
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
