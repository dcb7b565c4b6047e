//! Stable Neo-Hookean (Smith, de Goes and Kim 2018).
//!
//! `Psi = mu'/2 (I_C - 3) + lambda'/2 (J - alpha)^2 - mu'/2 ln(I_C + 1)`, with
//! `I_C = |F|^2`, `J = det F`, `alpha = 1 + 3 mu' / (4 lambda')` (no stress at rest),
//! `P = mu' (1 - 1/(I_C + 1)) F + lambda' (J - alpha) dJ/dF`,
//! `dJ/dF = [f2 x f3, f3 x f1, f1 x f2]` (`f_i` the columns of `F`). It is defined
//! and smooth for every `F`, inverted ones included (no `ln J`). Its linearisation at
//! rest is linear elasticity with `mu = 3 mu'/4` and `lambda = lambda' - 5 mu'/8`, so
//! the scene's Lame parameters map to `mu' = 4 mu / 3`, `lambda' = lambda + 5 mu / 6`
//! (the paper's section 3.4); the rest energy `Psi(I)` is subtracted so that a body
//! at rest stores none.

use super::polar::{extract_rotation, POLAR_ITERATIONS};
use super::Coefficients;
use nalgebra::Matrix3;

#[inline(always)]
fn cofactor(f: &Matrix3<f64>) -> Matrix3<f64> {
    let (f1, f2, f3) = (f.column(0), f.column(1), f.column(2));
    Matrix3::from_columns(&[f2.cross(&f3), f3.cross(&f1), f1.cross(&f2)])
}

/// `P(F)`, and when `IMPLICIT` the rotation of `F` (for the warped stiffness; `q`
/// its warm start, updated) and `Psi(F)`; else the identity and 0.
#[inline(always)]
pub fn stress<const IMPLICIT: bool>(
    c: &Coefficients,
    f: &Matrix3<f64>,
    q: &mut [f64; 4],
) -> (Matrix3<f64>, Matrix3<f64>, f64) {
    let ic = f.norm_squared();
    let j = f.determinant();
    let p = f * (c.mu * (1.0 - 1.0 / (ic + 1.0))) + cofactor(f) * (c.lambda * (j - c.alpha));
    if IMPLICIT {
        let r = extract_rotation(f, q, POLAR_ITERATIONS);
        (p, r, density(c, ic, j))
    } else {
        (p, Matrix3::identity(), 0.0)
    }
}

/// The energy density from `I_C = |F|^2` and `J = det F`, measured from rest.
#[inline(always)]
pub fn density(c: &Coefficients, ic: f64, j: f64) -> f64 {
    0.5 * c.mu * (ic - 3.0) + 0.5 * c.lambda * (j - c.alpha).powi(2)
        - 0.5 * c.mu * (ic + 1.0).ln()
        - c.rest_energy
}
