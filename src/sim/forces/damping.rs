//! The damping term (MODEL.md 2.2): the seed's velocity-dependent damping along
//! every spring (mesh edge). With the `springs` material it runs inside the spring
//! pass ([`super::springs`]); with a FEM material, whose springs carry no elasticity,
//! it is a pass of its own.
//!
//! ## Damping (MODEL.md 2.2)
//! Along-spring relative speed `s = (v_i - v_j) . n`, coefficient `c = b0 + b1 |s|`,
//! force `F_i -= c s n`, `F_j += c s n`. It vanishes at rest and conserves momentum.
//! The seed's figure "(0.5 + 4 x 0.1) x 1 = 0.9" is read as the coefficient `c` at
//! `|s| = 4` (0.9); the force is then `c s = 3.6` along `n`. The trailing "x 1" has no
//! stated meaning and is not used.

use super::springs::{spring_range, Law};
use super::Inputs;
use crate::mesh::Vec3;
use serde::{Deserialize, Serialize};

/// Velocity-dependent spring damping `c = b0 + b1 |s|`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Damping {
    /// Constant part (N s/m).
    pub b0: f64,
    /// Speed-proportional part (N s^2/m^2).
    pub b1: f64,
}

impl Damping {
    /// Damping force magnitude `c s` for along-spring relative speed `s`.
    #[inline(always)]
    pub fn force(&self, s: f64) -> f64 {
        (self.b0 + self.b1 * s.abs()) * s
    }
}

/// No elastic force: the spring pass of a FEM material, which only damps.
#[derive(Debug, Clone, Copy)]
pub struct ZeroLaw;
impl Law for ZeroLaw {
    #[inline(always)]
    fn force(&self, _dl: f64) -> f64 {
        0.0
    }
    #[inline(always)]
    fn energy(&self, _dl: f64) -> f64 {
        0.0
    }
}

/// The damping term of a plan when it runs alone (a FEM material's springs only
/// damp).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DampingTerm {
    /// The damping law.
    pub damping: Damping,
}

impl DampingTerm {
    /// Adds the damping forces of the springs of `range` into `f`.
    #[inline]
    pub fn apply(&self, inp: &Inputs, range: std::ops::Range<usize>, f: &mut [Vec3]) {
        let (s, x, v, h) = (&inp.model.springs, inp.x, inp.v, inp.h);
        spring_range::<_, true>(ZeroLaw, self.damping, h, s, range, x, v, f)
    }
}
