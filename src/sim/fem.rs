//! Per-tetrahedron finite-element materials: corotated linear elasticity and stable
//! Neo-Hookean, on linear (constant-strain) tetrahedra.
//!
//! ## Kinematics
//! For a tetrahedron with corners `x0..x3` and rest corners `X0..X3`,
//! `Ds = [x1 - x0, x2 - x0, x3 - x0]`, `Dm = [X1 - X0, X2 - X0, X3 - X0]`, and the
//! deformation gradient is `F = Ds Dm^-1`, constant over the element. `Dm^-1` and the
//! rest volume `V0` are precomputed once ([`FemTets::prepare`]). With `P = dPsi/dF`
//! the first Piola-Kirchhoff stress of the energy density `Psi`, the element energy is
//! `V0 Psi(F)` and its forces are minus its gradient:
//! `[f1 f2 f3] = -V0 P Dm^-T`, `f0 = -(f1 + f2 + f3)`. The four forces sum to zero
//! (linear momentum) and, `Psi` being rotation invariant, their moments too (angular
//! momentum).
//!
//! ## Corotated linear elasticity (Mueller and Gross 2004)
//! `F = R S` (polar decomposition, `R` a rotation), `eps = S - I`,
//! `Psi = mu |eps|^2 + lambda/2 tr(eps)^2`, `P = R (2 mu eps + lambda tr(eps) I)`.
//! At small strain this is linear elasticity, and a rigid rotation costs nothing.
//! `R` is found iteratively, warm started from the tetrahedron's rotation of the last
//! evaluation (kept as a unit quaternion `q`), as in Mueller, Bender, Chentanez and
//! Macklin (2016, "A robust method to extract the rotational part of
//! deformations"), but with Newton's update: with `Y = R^T F`, the body-frame
//! rotation `omega` solves `(tr(Y) I - sym(Y)) omega = axial(Y - Y^T)`, which makes
//! `(I - [omega]x) Y` symmetric to first order, so the iteration converges
//! quadratically (Mueller's step, `omega = axial(Y - Y^T) / |tr Y|`, is 2/3 of it at
//! rest and converges linearly by a factor 3; it is kept where the Newton matrix is
//! not positive, near inversion). It stops when `|omega|` is below
//! [`POLAR_TOLERANCE`], after a Newton update below its square root, or after
//! [`POLAR_ITERATIONS`] rounds, and always returns a proper rotation, inverted
//! elements included. The rotations are state of the step (they depend on its
//! history only through the warm start), reset with the simulation.
//!
//! ## Stable Neo-Hookean (Smith, de Goes and Kim 2018)
//! `Psi = mu'/2 (I_C - 3) + lambda'/2 (J - alpha)^2 - mu'/2 ln(I_C + 1)`, with
//! `I_C = |F|^2`, `J = det F`, `alpha = 1 + 3 mu' / (4 lambda')` (no stress at rest),
//! `P = mu' (1 - 1/(I_C + 1)) F + lambda' (J - alpha) dJ/dF`,
//! `dJ/dF = [f2 x f3, f3 x f1, f1 x f2]` (`f_i` the columns of `F`). It is defined
//! and smooth for every `F`, inverted ones included (no `ln J`). Its linearisation at
//! rest is linear elasticity with `mu = 3 mu'/4` and `lambda = lambda' - 5 mu'/8`, so
//! the scene's Lame parameters map to `mu' = 4 mu / 3`, `lambda' = lambda + 5 mu / 6`
//! (the paper's section 3.4); the rest energy `Psi(I)` is subtracted so that a body
//! at rest stores none.
//!
//! ## Lame parameters
//! From Young's modulus `E` and Poisson's ratio `nu`: `mu = E / (2 (1 + nu))`,
//! `lambda = E nu / ((1 + nu)(1 - 2 nu))`.
//!
//! ## The warped stiffness
//! [`stiffness_product`] multiplies a displacement by the corotated stiffness with
//! the rotations frozen, `K = sum_e R_e K0_e R_e^T` (the stiffness warping of Mueller
//! and Gross): `dF = dDs Dm^-1`, `G = R^T dF`, `ds = 2 mu sym(G) + lambda tr(G) I`,
//! `[y1 y2 y3] = V0 R ds Dm^-T`, `y0 = -(y1 + y2 + y3)`. It is symmetric positive
//! semi-definite for every state, the system matrix of the implicit integrator
//! ([`super::implicit`]) for both materials (with the linearised Lame parameters).

use crate::mesh::Vec3;
use crate::model::Model;
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// Most rounds of the warm-started polar decomposition per evaluation.
pub const POLAR_ITERATIONS: u32 = 12;
/// The polar decomposition stops when its rotation update `|omega|` is below this
/// (radians), or after a Newton update below its square root: stresses are then off
/// by about this fraction of themselves.
pub const POLAR_TOLERANCE: f64 = 1e-7;

/// Which finite-element energy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FemModel {
    /// Corotated linear elasticity (Mueller and Gross 2004).
    Corotated,
    /// Stable Neo-Hookean (Smith, de Goes and Kim 2018).
    NeoHookean,
}

/// A finite-element material: the energy and its elastic constants (SI).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FemMaterial {
    /// Energy.
    pub model: FemModel,
    /// Young's modulus (Pa).
    pub young_modulus: f64,
    /// Poisson's ratio (in [0, 0.5)).
    pub poisson_ratio: f64,
}

impl FemMaterial {
    /// The Lame parameters `(mu, lambda)` of `E` and `nu` (Pa), those of linear
    /// elasticity that both energies reduce to at small strain.
    pub fn lame(&self) -> (f64, f64) {
        let (e, nu) = (self.young_modulus, self.poisson_ratio);
        (
            e / (2.0 * (1.0 + nu)),
            e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)),
        )
    }

    /// The coefficients the kernels use.
    pub fn coefficients(&self) -> Coefficients {
        let (mu, lambda) = self.lame();
        match self.model {
            FemModel::Corotated => Coefficients {
                mu,
                lambda,
                alpha: 0.0,
                rest_energy: 0.0,
            },
            FemModel::NeoHookean => {
                let (mu, lambda) = (4.0 / 3.0 * mu, lambda + 5.0 / 6.0 * mu);
                let alpha = 1.0 + 0.75 * mu / lambda;
                Coefficients {
                    mu,
                    lambda,
                    alpha,
                    rest_energy: 0.5 * lambda * (1.0 - alpha) * (1.0 - alpha)
                        - 0.5 * mu * 4f64.ln(),
                }
            }
        }
    }
}

/// The constants of one energy as its kernel uses them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coefficients {
    /// `mu` (corotated) or `mu'` (stable Neo-Hookean), Pa.
    pub mu: f64,
    /// `lambda` or `lambda'`, Pa.
    pub lambda: f64,
    /// `alpha` of stable Neo-Hookean (0 for corotated).
    pub alpha: f64,
    /// `Psi(I)` of stable Neo-Hookean, subtracted from its energy (0 for corotated).
    pub rest_energy: f64,
}

/// What the FEM terms precompute per tetrahedron, and the rotations they carry from
/// one evaluation to the next (struct-of-arrays, in the model's tetrahedron order).
#[derive(Debug, Clone, Default)]
pub struct FemTets {
    /// `Dm^-1` of each tetrahedron.
    pub dm_inv: Vec<Matrix3<f64>>,
    /// Rest volume `V0` (m^3).
    pub volume: Vec<f64>,
    /// Per node, `sum over its tets of tr(K0_aa) / 3` per unit of `(mu, mu + lambda)`:
    /// `(sum V0 |g_a|^2, sum V0 |g_a|^2 / 3)`, the Jacobi preconditioner's share of
    /// the stiffness (a trace, so the same for every rotation).
    pub diag_unit: Vec<(f64, f64)>,
    /// Warm start of the polar decomposition: a unit quaternion `[w, x, y, z]` per tet.
    pub rotation: Vec<[f64; 4]>,
    /// The rotation matrix of each tet at the last evaluation that stored them (used
    /// by [`stiffness_product`]).
    pub r: Vec<Matrix3<f64>>,
}

impl FemTets {
    /// Precomputes `Dm^-1`, `V0` and the preconditioner's per-node weights from the
    /// model's rest positions. A degenerate tetrahedron (zero rest volume) gets a zero
    /// `Dm^-1` and exerts no force.
    pub fn prepare(model: &Model) -> FemTets {
        let x = &model.mesh.nodes;
        let nt = model.tets.nodes.len();
        let mut out = FemTets {
            dm_inv: Vec::with_capacity(nt),
            volume: model.tets.rest_volume.clone(),
            diag_unit: vec![(0.0, 0.0); x.len()],
            rotation: vec![[1.0, 0.0, 0.0, 0.0]; nt],
            r: vec![Matrix3::identity(); nt],
        };
        for (t, &v0) in model.tets.nodes.iter().zip(&model.tets.rest_volume) {
            let p = t.map(|k| x[k as usize]);
            let dm = Matrix3::from_columns(&[p[1] - p[0], p[2] - p[0], p[3] - p[0]]);
            let inv = dm.try_inverse().unwrap_or_else(Matrix3::zeros);
            let g = gradients(&inv);
            for (a, ga) in g.iter().enumerate() {
                let d = &mut out.diag_unit[t[a] as usize];
                let s = v0.abs() * ga.norm_squared();
                d.0 += s;
                d.1 += s / 3.0;
            }
            out.dm_inv.push(inv);
        }
        out
    }

    /// Forgets the rotations (back to the identity, as at rest).
    pub fn reset(&mut self) {
        self.rotation
            .iter_mut()
            .for_each(|q| *q = [1.0, 0.0, 0.0, 0.0]);
        self.r.iter_mut().for_each(|r| *r = Matrix3::identity());
    }
}

/// The shape-function gradients of the four corners (constant over the element):
/// rows of `Dm^-1` for corners 1 to 3, minus their sum for corner 0.
#[inline(always)]
pub fn gradients(dm_inv: &Matrix3<f64>) -> [Vec3; 4] {
    let g1 = dm_inv.row(0).transpose();
    let g2 = dm_inv.row(1).transpose();
    let g3 = dm_inv.row(2).transpose();
    [-(g1 + g2 + g3), g1, g2, g3]
}

#[inline(always)]
fn quat_matrix(q: &[f64; 4]) -> Matrix3<f64> {
    let [w, x, y, z] = *q;
    let (xx, yy, zz) = (x * x, y * y, z * z);
    let (xy, xz, yz, wx, wy, wz) = (x * y, x * z, y * z, w * x, w * y, w * z);
    Matrix3::new(
        1.0 - 2.0 * (yy + zz),
        2.0 * (xy - wz),
        2.0 * (xz + wy),
        2.0 * (xy + wz),
        1.0 - 2.0 * (xx + zz),
        2.0 * (yz - wx),
        2.0 * (xz - wy),
        2.0 * (yz + wx),
        1.0 - 2.0 * (xx + yy),
    )
}

/// The rotation of `F` (its polar factor), by the warm-started iteration of the
/// module docs: updates `q` and returns `R(q)`.
#[inline]
pub fn extract_rotation(f: &Matrix3<f64>, q: &mut [f64; 4], max_iter: u32) -> Matrix3<f64> {
    let mut r = quat_matrix(q);
    if (r.transpose() * f).trace() < 0.0 {
        // The warm start is more than about 120 degrees off (a cold start far from
        // the identity): restart from the Gram-Schmidt rotation of F.
        if let Some(g) = gram_schmidt(f) {
            let u = nalgebra::UnitQuaternion::from_rotation_matrix(
                &nalgebra::Rotation3::from_matrix_unchecked(g),
            );
            *q = [u.w, u.i, u.j, u.k];
            r = quat_matrix(q);
        }
    }
    for _ in 0..max_iter {
        // Y = R^T F; the rotation update omega (body frame) zeroes the skew part of
        // (I - [omega]x) Y to first order: (tr(Y) I - sym(Y)) omega = axial(Y - Y^T).
        let y = r.transpose() * f;
        let b = Vec3::new(
            y[(2, 1)] - y[(1, 2)],
            y[(0, 2)] - y[(2, 0)],
            y[(1, 0)] - y[(0, 1)],
        );
        let tr = y.trace();
        let m = Matrix3::identity() * tr - (y + y.transpose()) * 0.5;
        let det = m.determinant();
        let omega = if det > 1e-6 && m[(0, 0)] > 0.0 && m[(1, 1)] > 0.0 && m[(2, 2)] > 0.0 {
            // Newton's step (quadratic convergence).
            let adj = Matrix3::from_columns(&[
                m.column(1).cross(&m.column(2)),
                m.column(2).cross(&m.column(0)),
                m.column(0).cross(&m.column(1)),
            ])
            .transpose();
            adj * b * (1.0 / det)
        } else {
            // Near inversion: the always-descending step of Mueller et al. 2016.
            b * (1.0 / (tr.abs() + 1e-9))
        };
        let mut w2 = omega.norm_squared();
        if w2 < POLAR_TOLERANCE * POLAR_TOLERANCE || !w2.is_finite() {
            break;
        }
        // At most 1 radian a round (a trust region for the far-from-solution steps,
        // and the range where the quaternion update below is accurate).
        let omega = if w2 > 1.0 {
            let o = omega / w2.sqrt();
            w2 = 1.0;
            o
        } else {
            omega
        };
        // q <- q exp(omega / 2), the exponential to second order and the product
        // renormalised: a rotation by nearly |omega| about omega.
        let h = omega * 0.5;
        let s = 1.0 - 0.5 * h.norm_squared();
        let [w, x, yq, z] = *q;
        let n = [
            w * s - x * h.x - yq * h.y - z * h.z,
            w * h.x + x * s + yq * h.z - z * h.y,
            w * h.y - x * h.z + yq * s + z * h.x,
            w * h.z + x * h.y - yq * h.x + z * s,
        ];
        let inv = 1.0 / (n[0] * n[0] + n[1] * n[1] + n[2] * n[2] + n[3] * n[3]).sqrt();
        *q = n.map(|c| c * inv);
        r = quat_matrix(q);
        if w2 < POLAR_TOLERANCE {
            // Newton from within sqrt(tolerance): the next update would be below it.
            break;
        }
    }
    r
}

/// The rotation of the Gram-Schmidt orthonormalisation of `F`'s columns, when `F`
/// is not degenerate and keeps orientation.
fn gram_schmidt(f: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    if f.determinant() <= 0.0 {
        return None;
    }
    let a = f.column(0).try_normalize(1e-12)?;
    let b = (f.column(1) - a * a.dot(&f.column(1))).try_normalize(1e-12)?;
    Some(Matrix3::from_columns(&[a, b, a.cross(&b)]))
}

#[inline(always)]
fn deformation(t: &[u32; 4], x: &[Vec3], dm_inv: &Matrix3<f64>) -> Matrix3<f64> {
    let p0 = x[t[0] as usize];
    let ds = Matrix3::from_columns(&[
        x[t[1] as usize] - p0,
        x[t[2] as usize] - p0,
        x[t[3] as usize] - p0,
    ]);
    ds * dm_inv
}

#[inline(always)]
fn cofactor(f: &Matrix3<f64>) -> Matrix3<f64> {
    let (f1, f2, f3) = (f.column(0), f.column(1), f.column(2));
    Matrix3::from_columns(&[f2.cross(&f3), f3.cross(&f1), f1.cross(&f2)])
}

/// The first Piola-Kirchhoff stress `P(F)` of the energy, and, when `IMPLICIT` (what
/// the implicit solve needs besides), the rotation of `F` (the corotated material
/// always computes it) and the energy density `Psi(F)`; else the identity (stable
/// Neo-Hookean) and 0.
#[inline(always)]
pub fn stress<const IMPLICIT: bool>(
    model: FemModel,
    c: &Coefficients,
    f: &Matrix3<f64>,
    q: &mut [f64; 4],
) -> (Matrix3<f64>, Matrix3<f64>, f64) {
    match model {
        FemModel::Corotated => {
            let r = extract_rotation(f, q, POLAR_ITERATIONS);
            let s = r.transpose() * f;
            let eps = (s + s.transpose()) * 0.5 - Matrix3::identity();
            let tr = eps.trace();
            let mut sig = eps * (2.0 * c.mu);
            for k in 0..3 {
                sig[(k, k)] += c.lambda * tr;
            }
            let psi = if IMPLICIT {
                c.mu * eps.norm_squared() + 0.5 * c.lambda * tr * tr
            } else {
                0.0
            };
            (r * sig, r, psi)
        }
        FemModel::NeoHookean => {
            let ic = f.norm_squared();
            let j = f.determinant();
            let p =
                f * (c.mu * (1.0 - 1.0 / (ic + 1.0))) + cofactor(f) * (c.lambda * (j - c.alpha));
            if IMPLICIT {
                let r = extract_rotation(f, q, POLAR_ITERATIONS);
                (p, r, neo_hookean_density(c, ic, j))
            } else {
                (p, Matrix3::identity(), 0.0)
            }
        }
    }
}

#[inline(always)]
fn neo_hookean_density(c: &Coefficients, ic: f64, j: f64) -> f64 {
    0.5 * c.mu * (ic - 3.0) + 0.5 * c.lambda * (j - c.alpha).powi(2)
        - 0.5 * c.mu * (ic + 1.0).ln()
        - c.rest_energy
}

/// The corotated energy density of `F`, its rotation found from the warm start `q`
/// in at most `polar` rounds (`q` itself is left as it was).
fn corotated_density(c: &Coefficients, f: &Matrix3<f64>, mut q: [f64; 4], polar: u32) -> f64 {
    let r = extract_rotation(f, &mut q, polar);
    let s = r.transpose() * f;
    let eps = (s + s.transpose()) * 0.5 - Matrix3::identity();
    c.mu * eps.norm_squared() + 0.5 * c.lambda * eps.trace().powi(2)
}

/// The energy density `Psi(F)` (J/m^3), measured from rest.
pub fn energy_density(model: FemModel, c: &Coefficients, f: &Matrix3<f64>) -> f64 {
    match model {
        FemModel::Corotated => corotated_density(c, f, [1.0, 0.0, 0.0, 0.0], 100),
        FemModel::NeoHookean => neo_hookean_density(c, f.norm_squared(), f.determinant()),
    }
}

/// Accumulates the elastic forces of a range of tetrahedra into `f`; `rot` and `r`
/// are those tets' slices of [`FemTets::rotation`] (updated) and [`FemTets::r`].
/// When `IMPLICIT` it also stores each tet's rotation in `r` (for
/// [`stiffness_product`]) and returns their energy; else it leaves `r` alone and
/// returns 0 (the explicit step needs neither).
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn force_range<const IMPLICIT: bool>(
    model: FemModel,
    c: &Coefficients,
    tets: &[[u32; 4]],
    fem: (&[Matrix3<f64>], &[f64]),
    rot: &mut [[f64; 4]],
    r_out: &mut [Matrix3<f64>],
    x: &[Vec3],
    f: &mut [Vec3],
) -> f64 {
    let (dm_inv, vol) = fem;
    let mut energy = 0.0;
    for (k, ((t, bm), &v0)) in tets.iter().zip(dm_inv).zip(vol).enumerate() {
        let fm = deformation(t, x, bm);
        let (p, r, psi) = stress::<IMPLICIT>(model, c, &fm, &mut rot[k]);
        if IMPLICIT {
            energy += v0 * psi;
            r_out[k] = r;
        }
        // [f1 f2 f3] = -V0 P Dm^-T
        let h = p * bm.transpose() * (-v0);
        let (f1, f2, f3) = (h.column(0), h.column(1), h.column(2));
        f[t[0] as usize] -= f1 + f2 + f3;
        f[t[1] as usize] += f1;
        f[t[2] as usize] += f2;
        f[t[3] as usize] += f3;
    }
    energy
}

/// Accumulates `y += K p` over the tetrahedra of `range`: the warped linear stiffness
/// (module docs) with Lame parameters `(mu, lambda)` and the rotations `r`.
#[inline]
pub fn stiffness_product(
    (mu, lambda): (f64, f64),
    tets: &[[u32; 4]],
    fem: (&[Matrix3<f64>], &[f64], &[Matrix3<f64>]),
    p: &[Vec3],
    y: &mut [Vec3],
) {
    let (dm_inv, vol, rs) = fem;
    for (((t, bm), &v0), r) in tets.iter().zip(dm_inv).zip(vol).zip(rs) {
        let df = deformation(t, p, bm);
        let g = r.transpose() * df;
        let tr = g.trace();
        let mut ds = (g + g.transpose()) * mu;
        for k in 0..3 {
            ds[(k, k)] += lambda * tr;
        }
        let h = r * ds * bm.transpose() * v0;
        let (y1, y2, y3) = (h.column(0), h.column(1), h.column(2));
        y[t[0] as usize] -= y1 + y2 + y3;
        y[t[1] as usize] += y1;
        y[t[2] as usize] += y2;
        y[t[3] as usize] += y3;
    }
}

/// The elastic energy of the tetrahedra of a range at positions `x` (J), with the
/// rotations warm started from `rot` but not updated, and at most `polar` rounds of
/// the polar decomposition (the implicit solve's line search tries positions near
/// the last evaluated ones, that it may reject).
pub fn energy_range(
    model: FemModel,
    c: &Coefficients,
    tets: &[[u32; 4]],
    fem: (&[Matrix3<f64>], &[f64]),
    rot: &[[f64; 4]],
    polar: u32,
    x: &[Vec3],
) -> f64 {
    let (dm_inv, vol) = fem;
    let mut e = 0.0;
    for (((t, bm), &v0), q) in tets.iter().zip(dm_inv).zip(vol).zip(rot) {
        let f = deformation(t, x, bm);
        e += v0
            * match model {
                FemModel::Corotated => corotated_density(c, &f, *q, polar),
                FemModel::NeoHookean => energy_density(model, c, &f),
            };
    }
    e
}

/// The elastic energy of the whole body at positions `x` (J).
pub fn total_energy(material: &FemMaterial, fem: &FemTets, tets: &[[u32; 4]], x: &[Vec3]) -> f64 {
    let c = material.coefficients();
    tets.iter()
        .zip(&fem.dm_inv)
        .zip(&fem.volume)
        .map(|((t, bm), v0)| v0 * energy_density(material.model, &c, &deformation(t, x, bm)))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polar_decomposition_recovers_a_rotation() {
        let r0 = nalgebra::Rotation3::from_scaled_axis(Vec3::new(0.4, -1.1, 2.0)).into_inner();
        let s = Matrix3::new(1.1, 0.05, 0.0, 0.05, 0.9, 0.02, 0.0, 0.02, 1.05);
        let mut q = [1.0, 0.0, 0.0, 0.0];
        let r = extract_rotation(&(r0 * s), &mut q, 200);
        assert!((r - r0).norm() < 1e-8, "{r} vs {r0}");
    }

    #[test]
    fn neo_hookean_is_stress_free_at_rest() {
        let m = FemMaterial {
            model: FemModel::NeoHookean,
            young_modulus: 5e3,
            poisson_ratio: 0.45,
        };
        let c = m.coefficients();
        let mut q = [1.0, 0.0, 0.0, 0.0];
        let (p, _, _) = stress::<false>(FemModel::NeoHookean, &c, &Matrix3::identity(), &mut q);
        assert!(p.norm() < 1e-9 * c.lambda, "{p}");
        assert!(energy_density(FemModel::NeoHookean, &c, &Matrix3::identity()).abs() < 1e-9);
    }
}
