//! Corotated linear elasticity (Mueller and Gross 2004).
//!
//! `F = R S` (polar decomposition, `R` a rotation), `eps = S - I`,
//! `Psi = mu |eps|^2 + lambda/2 tr(eps)^2`, `P = R (2 mu eps + lambda tr(eps) I)`.
//! At small strain this is linear elasticity, and a rigid rotation costs nothing.
//! `R` comes from the warm-started polar decomposition of [`super::polar`].

use super::polar::{extract_rotation, POLAR_ITERATIONS};
use super::Coefficients;
use nalgebra::Matrix3;

/// `P(F)`, the rotation `R` of `F`, and (when `IMPLICIT`) `Psi(F)`; `q` is the
/// tet's warm start, updated.
#[inline(always)]
pub fn stress<const IMPLICIT: bool>(
    c: &Coefficients,
    f: &Matrix3<f64>,
    q: &mut [f64; 4],
) -> (Matrix3<f64>, Matrix3<f64>, f64) {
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

/// The energy density of `F`, its rotation found from the warm start `q` in at most
/// `polar` rounds (`q` itself is left as it was).
pub fn density(c: &Coefficients, f: &Matrix3<f64>, mut q: [f64; 4], polar: u32) -> f64 {
    let r = extract_rotation(f, &mut q, polar);
    let s = r.transpose() * f;
    let eps = (s + s.transpose()) * 0.5 - Matrix3::identity();
    c.mu * eps.norm_squared() + 0.5 * c.lambda * eps.trace().powi(2)
}
