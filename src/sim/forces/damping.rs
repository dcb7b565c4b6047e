//! The damping term (MODEL.md 2.2): the seed's velocity-dependent damping along
//! every spring (mesh edge). With the `springs` material it runs inside the spring
//! pass ([`super::springs`]); with a FEM material, whose springs carry no elasticity,
//! it is a pass of its own, except under stable Neo-Hookean with symplectic Euler and
//! `b1 = 0`, where each tet adds its share of its six edges' damping inside the
//! elastic lane kernel ([`crate::sim::fem::neo_hookean::force_blocks_damped`]: the
//! same force, without a gather and scatter of its own).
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

/// The damping coefficient `c` capped at `cap / h` (`inv_h = 1 / h`, `cap` the
/// spring's [`crate::model::Springs::damping_cap`]), which keeps the explicit damping
/// of every node stable. A `min` without NaN handling (one instruction, not four):
/// a NaN coefficient gives a NaN force either way.
#[inline(always)]
pub fn capped(c: f64, cap: f64, inv_h: f64) -> f64 {
    let m = cap * inv_h;
    if m < c {
        m
    } else {
        c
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
        if self.damping.b1 == 0.0 {
            linear_range(self.damping.b0, h, s, range, x, v, f)
        } else {
            spring_range::<_, true>(ZeroLaw, self.damping, h, s, range, x, v, f)
        }
    }
}

/// The damping of the springs of `range` when it is linear in the speed (`b1 = 0`,
/// as in the bundled scenes): `c s n = c ((v_i - v_j) . d) d / |d|^2` with `d = x_i -
/// x_j`, the same force as [`spring_range`]'s `c s n` with `n = d / |d|` and `s =
/// (v_i - v_j) . n` (to round-off), without its square root: one division a spring.
/// `c = min(b0, cap / h)`, the same cap.
pub fn linear_range(
    b0: f64,
    h: f64,
    springs: &crate::model::Springs,
    range: std::ops::Range<usize>,
    x: &[Vec3],
    v: &[Vec3],
    f: &mut [Vec3],
) {
    let inv_h = 1.0 / h;
    for (&[i, j], &cap) in springs.ends[range.clone()]
        .iter()
        .zip(&springs.damping_cap[range])
    {
        let (i, j) = (i as usize, j as usize);
        let d = x[i] - x[j];
        let len2 = d.norm_squared();
        if len2 <= 0.0 {
            continue;
        }
        let c = capped(b0, cap, inv_h);
        let fv = d * (c * (v[i] - v[j]).dot(&d) / len2);
        f[i] -= fv;
        f[j] += fv;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Springs;

    /// The linear pass gives the general pass's forces at `b1 = 0`, capped or not.
    #[test]
    fn the_linear_pass_is_the_general_one_at_b1_zero() {
        let x = [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(0.011, 0.002, -0.001),
            Vec3::new(-0.003, 0.009, 0.004),
        ];
        let v = [
            Vec3::new(0.1, -0.2, 0.05),
            Vec3::new(-0.3, 0.1, 0.2),
            Vec3::new(0.0, 0.4, -0.1),
        ];
        let springs = Springs {
            ends: vec![[0, 1], [1, 2], [2, 0]],
            damping_cap: vec![f64::INFINITY, 1e-7, 0.5],
            rest_length: vec![0.01; 3],
            stiffness_scale: vec![1.0; 3],
            ..Default::default()
        };
        let (b0, h) = (0.002, 5e-4);
        let mut a = vec![Vec3::zeros(); 3];
        let mut b = vec![Vec3::zeros(); 3];
        linear_range(b0, h, &springs, 0..3, &x, &v, &mut a);
        let damping = Damping { b0, b1: 0.0 };
        spring_range::<_, true>(ZeroLaw, damping, h, &springs, 0..3, &x, &v, &mut b);
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).norm() <= 1e-14 * q.norm().max(1e-30), "{p} {q}");
            assert!(q.norm() > 0.0);
        }
        // The cap bit on the second spring (1e-7 / h = 2e-4 < b0).
        let mut one = vec![Vec3::zeros(); 3];
        linear_range(b0, h, &springs, 1..2, &x, &v, &mut one);
        let d = x[1] - x[2];
        let s = (v[1] - v[2]).dot(&d) / d.norm();
        assert!((one[1].norm() - 2e-4 * s.abs()).abs() < 1e-15);
    }
}
