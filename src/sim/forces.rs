//! Internal forces (MODEL.md section 2): nonlinear springs with damping, and the
//! virtual body (volume) springs. Each pass accumulates into a force array; each is
//! monomorphised over its law so that the choice is made once per pass, never per
//! spring.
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
//!
//! ## Damping (MODEL.md 2.2)
//! Along-spring relative speed `s = (v_i - v_j) . n`, coefficient `c = b0 + b1 |s|`,
//! force `F_i -= c s n`, `F_j += c s n`. It vanishes at rest and conserves momentum.
//! The seed's figure "(0.5 + 4 x 0.1) x 1 = 0.9" is read as the coefficient `c` at
//! `|s| = 4` (0.9); the force is then `c s = 3.6` along `n`. The trailing "x 1" has no
//! stated meaning and is not used.
//!
//! ## Virtual body springs (MODEL.md 2.3)
//! Per tetrahedron `V = (b - a) x (c - a) . (d - a) / 6`, `dV = V - V0`.
//! - `gradient` (default): energy `E = k3/2 dV^2`, `F_a = -k3 dV dV/dx_a` with
//!   `dV/dx_b = (c - a) x (d - a) / 6`, `dV/dx_c = (d - a) x (b - a) / 6`,
//!   `dV/dx_d = (b - a) x (c - a) / 6`, `dV/dx_a = -(sum of the other three)`. The
//!   energy is rotation and translation invariant, so linear and angular momentum are
//!   conserved. `k3` is in N/m^5.
//! - `seed_centroid`: `F_a = -k3 dV (x_a - c) / |x_a - c|` with `c` the centroid:
//!   magnitude `k3 |dV|` on each node, outward when compressed (the seed's
//!   `1 x 5 mm^3 = 5`). Its four forces do not sum to zero unless the node directions
//!   balance, so it injects momentum; `k3` is in N/m^3.

use crate::mesh::Vec3;
use crate::model::{Springs, Tets};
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

/// Which form of the virtual body spring.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VolumeForm {
    /// Gradient of `k3/2 dV^2` (conserves momentum; default).
    Gradient,
    /// The seed's `k3 |dV|` along centroid-to-node (does not conserve momentum).
    SeedCentroid,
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
            let c = (damping.b0 + damping.b1 * s.abs()).min(cap * inv_h);
            fm += c * s;
        }
        let fv = n * fm;
        f[i] -= fv;
        f[j] += fv;
    }
}

/// Gradient of the signed volume with respect to each corner.
#[inline(always)]
pub fn volume_gradient(p: &[Vec3; 4]) -> (f64, [Vec3; 4]) {
    // Multiplying by 1/6 rather than dividing by 6: nine divisions fewer per tet.
    const SIXTH: f64 = 1.0 / 6.0;
    let (e1, e2, e3) = (p[1] - p[0], p[2] - p[0], p[3] - p[0]);
    let g1 = e2.cross(&e3) * SIXTH;
    let g2 = e3.cross(&e1) * SIXTH;
    let g3 = e1.cross(&e2) * SIXTH;
    let vol = e1.dot(&g1);
    (vol, [-(g1 + g2 + g3), g1, g2, g3])
}

/// Accumulates the gradient-form volume forces `-k3 dV dV/dx` into `f`.
#[inline]
pub fn volume_gradient_pass(k3: f64, tets: &Tets, x: &[Vec3], f: &mut [Vec3]) {
    volume_gradient_range(k3, tets, 0..tets.nodes.len(), x, f)
}

/// [`volume_gradient_pass`] over the tetrahedra of `range` only.
#[inline]
pub fn volume_gradient_range(
    k3: f64,
    tets: &Tets,
    range: std::ops::Range<usize>,
    x: &[Vec3],
    f: &mut [Vec3],
) {
    let r = range;
    for ((t, &v0), &ks) in tets.nodes[r.clone()]
        .iter()
        .zip(&tets.rest_volume[r.clone()])
        .zip(&tets.k3_scale[r])
    {
        let p = [
            x[t[0] as usize],
            x[t[1] as usize],
            x[t[2] as usize],
            x[t[3] as usize],
        ];
        let (vol, g) = volume_gradient(&p);
        let s = -k3 * ks * (vol - v0);
        for k in 0..4 {
            f[t[k] as usize] += g[k] * s;
        }
    }
}

/// Accumulates the seed's centroid-form volume forces into `f`.
#[inline]
pub fn volume_centroid_pass(k3: f64, tets: &Tets, x: &[Vec3], f: &mut [Vec3]) {
    for ((t, &v0), &ks) in tets.nodes.iter().zip(&tets.rest_volume).zip(&tets.k3_scale) {
        let p = [
            x[t[0] as usize],
            x[t[1] as usize],
            x[t[2] as usize],
            x[t[3] as usize],
        ];
        let vol = crate::mesh::tet_volume(&p[0], &p[1], &p[2], &p[3]);
        let c = (p[0] + p[1] + p[2] + p[3]) / 4.0;
        let s = -k3 * ks * (vol - v0);
        for k in 0..4 {
            let r = p[k] - c;
            let l = r.norm();
            if l > 0.0 {
                f[t[k] as usize] += r * (s / l);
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

    #[test]
    fn gradient_volume_force_is_minus_energy_gradient() {
        let p = [
            Vec3::new(0.1, -0.2, 0.05),
            Vec3::new(1.2, 0.1, -0.1),
            Vec3::new(0.2, 0.9, 0.2),
            Vec3::new(-0.1, 0.3, 1.1),
        ];
        let tets = Tets {
            nodes: vec![[0, 1, 2, 3]],
            rest_volume: vec![0.1],
            k3_scale: vec![1.0],
        };
        let k3 = 2.5;
        let mut f = vec![Vec3::zeros(); 4];
        volume_gradient_pass(k3, &tets, &p, &mut f);
        let energy = |q: &[Vec3]| {
            let v = crate::mesh::tet_volume(&q[0], &q[1], &q[2], &q[3]);
            0.5 * k3 * (v - 0.1) * (v - 0.1)
        };
        let h = 1e-6;
        for a in 0..4 {
            for c in 0..3 {
                let mut qp = p.to_vec();
                let mut qm = p.to_vec();
                qp[a][c] += h;
                qm[a][c] -= h;
                let g = (energy(&qp) - energy(&qm)) / (2.0 * h);
                assert!(
                    (f[a][c] + g).abs() < 1e-8,
                    "node {a} axis {c}: {} vs {}",
                    f[a][c],
                    -g
                );
            }
        }
        let sum: Vec3 = f.iter().sum();
        assert!(sum.norm() < 1e-14);
    }

    #[test]
    fn seed_centroid_volume_force_magnitude() {
        // The seed: k3 = 1, volume change -5 (compressed) gives 5 on each node, outward.
        let p = [
            Vec3::new(0., 0., 0.),
            Vec3::new(1., 0., 0.),
            Vec3::new(0., 1., 0.),
            Vec3::new(0., 0., 1.),
        ];
        let v = 1.0 / 6.0;
        let tets = Tets {
            nodes: vec![[0, 1, 2, 3]],
            rest_volume: vec![v + 5.0],
            k3_scale: vec![1.0],
        };
        let mut f = vec![Vec3::zeros(); 4];
        volume_centroid_pass(1.0, &tets, &p, &mut f);
        let c = Vec3::repeat(0.25);
        for a in 0..4 {
            assert!((f[a].norm() - 5.0).abs() < 1e-12);
            assert!(f[a].dot(&(p[a] - c)) > 0.0, "outward when compressed");
        }
    }
}
