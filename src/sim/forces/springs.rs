//! The spring term (MODEL.md 2.1), the elasticity of the `springs` material: nonlinear
//! springs along the mesh edges. The seed's damping ([`super::damping`]) runs in the
//! same pass over the springs when both are on (one gather of the ends' positions
//! and velocities, not two). The pass is monomorphised over its law, so the choice
//! is made once per pass, never per spring.
//!
//! ## Spring laws (MODEL.md 2.1)
//! With `dl = L - L0` and `n = (x_i - x_j) / L`, the force magnitude `f(dl)` acts as
//! `F_i -= f n`, `F_j += f n` (a stretched spring pulls its ends together).
//! - `linear`: `f = k dl` (Hooke, the conventional mass-spring baseline).
//! - `cubic_linear` (default): `f = k1 dl + k2 dl^3` for `|dl| < dl_c`; beyond,
//!   `f = sign(dl) (f(dl_c) + (k1 + 3 k2 dl_c^2)(|dl| - dl_c))`, the tangent line at
//!   `dl_c`, so value and slope are continuous (C1).
//! - `seed_literal`: the seed's printed constants read as `f = sign(dl)(A |dl| + B)`
//!   beyond `dl_c`. With the seed's numbers (k1 = 4, k2 = 2, dl_c = 1.5, A = 3.5,
//!   B = 4) the force drops from 12.75 to 9.25 at `dl_c`: a jump of -3.5, kept only to
//!   reproduce the seed. The constants are in the scene's units, converted to SI.

use super::damping::Damping;
use super::Inputs;
use crate::mesh::Vec3;
use crate::model::Springs;
use serde::{Deserialize, Serialize};

/// The nonlinear spring law (SI: N/m, N/m^3, m, N).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "law", rename_all = "snake_case", deny_unknown_fields)]
pub enum SpringLaw {
    /// Hooke's law `f = k dl`.
    Linear {
        /// Stiffness (N/m).
        k: f64,
    },
    /// Cubic below `dl_c`, its C1 tangent line beyond (the default reading of the seed).
    CubicLinear {
        /// Linear coefficient (N/m).
        k1: f64,
        /// Cubic coefficient (N/m^3).
        k2: f64,
        /// Switch displacement (m).
        dl_c: f64,
    },
    /// The seed's constants as printed: `A |dl| + B` beyond `dl_c` (discontinuous).
    SeedLiteral {
        /// Linear coefficient (N/m).
        k1: f64,
        /// Cubic coefficient (N/m^3).
        k2: f64,
        /// Switch displacement (m).
        dl_c: f64,
        /// Slope of the linear branch (N/m).
        a: f64,
        /// Offset of the linear branch (N).
        b: f64,
    },
}

/// A spring law evaluated per spring: force magnitude and stored energy of `dl`.
pub trait Law: Copy {
    /// Force magnitude `f(dl)` (positive when stretched).
    fn force(&self, dl: f64) -> f64;
    /// Stored energy `integral_0^dl f` (J).
    fn energy(&self, dl: f64) -> f64;
}

/// `f = k dl`.
#[derive(Debug, Clone, Copy)]
pub struct LinearLaw {
    /// Stiffness (N/m).
    pub k: f64,
}
impl Law for LinearLaw {
    #[inline(always)]
    fn force(&self, dl: f64) -> f64 {
        self.k * dl
    }
    #[inline(always)]
    fn energy(&self, dl: f64) -> f64 {
        0.5 * self.k * dl * dl
    }
}

/// Cubic then C1-linear.
#[derive(Debug, Clone, Copy)]
pub struct CubicLinearLaw {
    /// Linear coefficient.
    pub k1: f64,
    /// Cubic coefficient.
    pub k2: f64,
    /// Switch displacement.
    pub dl_c: f64,
}
impl Law for CubicLinearLaw {
    #[inline(always)]
    fn force(&self, dl: f64) -> f64 {
        let a = dl.abs();
        if a < self.dl_c {
            dl * (self.k1 + self.k2 * dl * dl)
        } else {
            let fc = self.dl_c * (self.k1 + self.k2 * self.dl_c * self.dl_c);
            let slope = self.k1 + 3.0 * self.k2 * self.dl_c * self.dl_c;
            (fc + slope * (a - self.dl_c)).copysign(dl)
        }
    }
    fn energy(&self, dl: f64) -> f64 {
        let a = dl.abs();
        let cubic = |x: f64| 0.5 * self.k1 * x * x + 0.25 * self.k2 * x.powi(4);
        if a < self.dl_c {
            cubic(a)
        } else {
            let fc = self.dl_c * (self.k1 + self.k2 * self.dl_c * self.dl_c);
            let slope = self.k1 + 3.0 * self.k2 * self.dl_c * self.dl_c;
            let u = a - self.dl_c;
            cubic(self.dl_c) + fc * u + 0.5 * slope * u * u
        }
    }
}

/// Cubic then `A |dl| + B`, as printed in the seed.
#[derive(Debug, Clone, Copy)]
pub struct SeedLiteralLaw {
    /// Linear coefficient.
    pub k1: f64,
    /// Cubic coefficient.
    pub k2: f64,
    /// Switch displacement.
    pub dl_c: f64,
    /// Slope of the linear branch.
    pub a: f64,
    /// Offset of the linear branch.
    pub b: f64,
}
impl Law for SeedLiteralLaw {
    #[inline(always)]
    fn force(&self, dl: f64) -> f64 {
        let a = dl.abs();
        if a < self.dl_c {
            dl * (self.k1 + self.k2 * dl * dl)
        } else {
            (self.a * a + self.b).copysign(dl)
        }
    }
    fn energy(&self, dl: f64) -> f64 {
        let x = dl.abs();
        let cubic = |x: f64| 0.5 * self.k1 * x * x + 0.25 * self.k2 * x.powi(4);
        if x < self.dl_c {
            cubic(x)
        } else {
            let lin = |x: f64| 0.5 * self.a * x * x + self.b * x;
            cubic(self.dl_c) + lin(x) - lin(self.dl_c)
        }
    }
}

impl SpringLaw {
    /// Force magnitude `f(dl)` of this law.
    pub fn force(&self, dl: f64) -> f64 {
        match *self {
            SpringLaw::Linear { k } => LinearLaw { k }.force(dl),
            SpringLaw::CubicLinear { k1, k2, dl_c } => CubicLinearLaw { k1, k2, dl_c }.force(dl),
            SpringLaw::SeedLiteral { k1, k2, dl_c, a, b } => {
                SeedLiteralLaw { k1, k2, dl_c, a, b }.force(dl)
            }
        }
    }
    /// Stored energy of this law at `dl`.
    pub fn energy(&self, dl: f64) -> f64 {
        match *self {
            SpringLaw::Linear { k } => LinearLaw { k }.energy(dl),
            SpringLaw::CubicLinear { k1, k2, dl_c } => CubicLinearLaw { k1, k2, dl_c }.energy(dl),
            SpringLaw::SeedLiteral { k1, k2, dl_c, a, b } => {
                SeedLiteralLaw { k1, k2, dl_c, a, b }.energy(dl)
            }
        }
    }
    /// The small-strain stiffness `f'(0)` (N/m).
    pub fn small_strain_stiffness(&self) -> f64 {
        match *self {
            SpringLaw::Linear { k } => k,
            SpringLaw::CubicLinear { k1, .. } | SpringLaw::SeedLiteral { k1, .. } => k1,
        }
    }
}

/// Accumulates spring (and, when `DAMP`, damping) forces into `f`.
///
/// The loop is written for the compiler: no bounds checks on the spring arrays
/// (zipped iterators), one gather of two positions (and two velocities) and one
/// scatter of two forces per spring.
///
/// With `DAMP`, the damping coefficient is capped at `springs.damping_cap / h` (see
/// the module docs); `h` is the substep.
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn spring_pass<L: Law, const DAMP: bool>(
    law: L,
    damping: Damping,
    h: f64,
    springs: &Springs,
    x: &[Vec3],
    v: &[Vec3],
    f: &mut [Vec3],
) {
    spring_range::<L, DAMP>(law, damping, h, springs, 0..springs.ends.len(), x, v, f)
}

/// [`spring_pass`] over the springs of `range` only (the step splits the springs in
/// two fixed halves, each accumulated into its own buffer, on one or two threads).
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn spring_range<L: Law, const DAMP: bool>(
    law: L,
    damping: Damping,
    h: f64,
    springs: &Springs,
    range: std::ops::Range<usize>,
    x: &[Vec3],
    v: &[Vec3],
    f: &mut [Vec3],
) {
    let inv_h = 1.0 / h;
    let r = range;
    for (((&[i, j], &l0), &ks), &cap) in springs.ends[r.clone()]
        .iter()
        .zip(&springs.rest_length[r.clone()])
        .zip(&springs.stiffness_scale[r.clone()])
        .zip(&springs.damping_cap[r])
    {
        let (i, j) = (i as usize, j as usize);
        let d = x[i] - x[j];
        let len = d.norm();
        if len <= 0.0 {
            continue;
        }
        // One division per spring (not three): the pass is bound by arithmetic
        // latency on models that fit in L2.
        let n = d * (1.0 / len);
        let mut fm = ks * law.force(len - l0);
        if DAMP {
            let s = (v[i] - v[j]).dot(&n);
            let c = super::damping::capped(damping.b0 + damping.b1 * s.abs(), cap, inv_h);
            fm += c * s;
        }
        let fv = n * fm;
        f[i] -= fv;
        f[j] += fv;
    }
}

/// The spring term of a plan: the law, and the damping when it runs in the same
/// pass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpringTerm {
    /// The law.
    pub law: SpringLaw,
    /// The damping, fused into the pass; none when off.
    pub damping: Option<Damping>,
}

impl SpringTerm {
    /// Adds the forces of the springs of `range` into `f` (the law chosen once here,
    /// the loop monomorphised over it).
    #[inline]
    pub fn apply(&self, inp: &Inputs, range: std::ops::Range<usize>, f: &mut [Vec3]) {
        let (s, x, v, h) = (&inp.model.springs, inp.x, inp.v, inp.h);
        let d = self.damping.unwrap_or(Damping { b0: 0.0, b1: 0.0 });
        macro_rules! springs {
            ($law:expr) => {
                if self.damping.is_some() {
                    spring_range::<_, true>($law, d, h, s, range, x, v, f)
                } else {
                    spring_range::<_, false>($law, d, h, s, range, x, v, f)
                }
            };
        }
        match self.law {
            SpringLaw::Linear { k } => springs!(LinearLaw { k }),
            SpringLaw::CubicLinear { k1, k2, dl_c } => springs!(CubicLinearLaw { k1, k2, dl_c }),
            SpringLaw::SeedLiteral { k1, k2, dl_c, a, b } => {
                springs!(SeedLiteralLaw { k1, k2, dl_c, a, b })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The seed's constants in its own units (mm, and the seed's force unit).
    const SEED: CubicLinearLaw = CubicLinearLaw {
        k1: 4.0,
        k2: 2.0,
        dl_c: 1.5,
    };

    #[test]
    fn seed_spring_force_at_one_is_six() {
        assert_eq!(SEED.force(1.0), 6.0);
        assert_eq!(SEED.force(-1.0), -6.0);
    }

    #[test]
    fn cubic_linear_is_c1_at_dl_c() {
        let e = 1e-7;
        let c = SEED.dl_c;
        let below = SEED.force(c - e);
        let above = SEED.force(c + e);
        assert!(
            (below - above).abs() < 1e-5,
            "value jumps: {below} vs {above}"
        );
        let slope_below = (SEED.force(c - e) - SEED.force(c - 2.0 * e)) / e;
        let slope_above = (SEED.force(c + 2.0 * e) - SEED.force(c + e)) / e;
        assert!(
            (slope_below - slope_above).abs() < 1e-3,
            "slope jumps: {slope_below} vs {slope_above}"
        );
        assert!((SEED.force(c) - 12.75).abs() < 1e-12);
        // Energy is the integral of the force (checked by finite differences across dl_c).
        for dl in [0.3, 1.49, 1.51, 2.7, -2.0] {
            let fd = (SEED.energy(dl + 1e-6) - SEED.energy(dl - 1e-6)) / 2e-6;
            assert!(
                (fd - SEED.force(dl)).abs() < 1e-5,
                "dl {dl}: {fd} vs {}",
                SEED.force(dl)
            );
        }
    }

    #[test]
    fn seed_literal_jumps_by_the_documented_amount() {
        let l = SeedLiteralLaw {
            k1: 4.0,
            k2: 2.0,
            dl_c: 1.5,
            a: 3.5,
            b: 4.0,
        };
        let below = l.force(1.5 - 1e-12);
        let above = l.force(1.5);
        assert!((below - 12.75).abs() < 1e-9);
        assert!((above - 9.25).abs() < 1e-12);
        assert!(((above - below) + 3.5).abs() < 1e-9);
        assert_eq!(l.force(-2.0), -11.0);
    }

    #[test]
    fn seed_damping_coefficient() {
        let d = Damping { b0: 0.5, b1: 0.1 };
        // c = 0.5 + 0.1 * 4 = 0.9 at |s| = 4; force c s.
        assert!((d.force(4.0) - 0.9 * 4.0).abs() < 1e-12);
        assert_eq!(d.force(0.0), 0.0);
        assert!((d.force(-4.0) + 3.6).abs() < 1e-12);
    }
}
