//! The rotation of a deformation gradient (its polar factor `R` in `F = R S`), as
//! the corotated material and the implicit solve's warped stiffness need it.
//!
//! It is found iteratively, warm started from the tetrahedron's rotation of the last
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

use crate::mesh::Vec3;
use nalgebra::Matrix3;

/// Most rounds of the warm-started polar decomposition per evaluation.
pub const POLAR_ITERATIONS: u32 = 12;
/// The polar decomposition stops when its rotation update `|omega|` is below this
/// (radians), or after a Newton update below its square root: stresses are then off
/// by about this fraction of themselves.
pub const POLAR_TOLERANCE: f64 = 1e-7;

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
