//! Position constraints (MODEL.md section 3), projected Gauss-Seidel style in place
//! on the predicted positions. Only violated constraints move nodes; a correction
//! is shared by inverse mass (`i` moves `w_i / (w_i + w_j)` of it, `j` the rest), so
//! a spring between two free nodes conserves linear and angular momentum, and a
//! spring with both ends fixed is skipped.
//!
//! When one end is fixed, the whole correction lands on the free end; the support
//! provides that push. Each such correction is added to `support`, as mass times
//! displacement (kg m), which the step turns into the support reaction force by
//! dividing by `dt^2`.

use crate::mesh::Vec3;
use crate::model::Springs;
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// Relative slack below which a constraint counts as satisfied, so that a node
/// corrected exactly to the limit is not corrected again because of round-off.
pub const SLACK: f64 = 1e-9;

/// How the bending angle is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BendingMode {
    /// Against the rest vector in the world frame (the seed). It also resists a rigid
    /// rotation of the whole body: rotating a free organ by more than `delta0` is
    /// pulled back. Use only for bodies anchored against rotation.
    World,
    /// Against the rest vector rotated by the body's best-fit rotation (polar
    /// decomposition of `sum m (x - c)(x' - c')^T`), so a rigid rotation is free.
    Corotated,
}

/// What one sweep did.
#[derive(Debug, Clone, Copy, Default)]
pub struct SweepStats {
    /// Constraints found violated.
    pub violated: u32,
}

/// One sweep of the length constraint `|L - L0| / L0 <= tau0` over every spring.
///
/// A stretched spring is projected to `L0 (1 + tau0)`, a compressed one to
/// `L0 (1 - tau0)`, along its current direction.
pub fn length_sweep(
    tau0: f64,
    springs: &Springs,
    w: &[f64],
    mass: &[f64],
    x: &mut [Vec3],
    support: &mut Vec3,
) -> SweepStats {
    length_block(tau0, springs, 0..springs.ends.len(), 0, w, mass, x, support)
}

/// [`length_sweep`] over the springs of `range`, whose nodes all lie in `x`, which
/// holds the nodes from `offset` on (node `k` is `x[k - offset]`). The step sweeps
/// the two halves of [`Springs::blocks`] side by side on two slices of the
/// positions, then the springs between them.
#[allow(clippy::too_many_arguments)]
pub fn length_block(
    tau0: f64,
    springs: &Springs,
    range: std::ops::Range<usize>,
    offset: usize,
    w: &[f64],
    mass: &[f64],
    x: &mut [Vec3],
    support: &mut Vec3,
) -> SweepStats {
    let mut st = SweepStats::default();
    let hi = 1.0 + tau0;
    let lo = 1.0 - tau0;
    for (&[i, j], &l0) in springs.ends[range.clone()]
        .iter()
        .zip(&springs.rest_length[range])
    {
        let (gi, gj) = (i as usize, j as usize);
        let (i, j) = (gi - offset, gj - offset);
        let d = x[i] - x[j];
        // Squared lengths against squared bounds: no square root for the springs
        // within bounds (most of them, most of the time).
        let len2 = d.norm_squared();
        let (up, down) = (l0 * hi * (1.0 + SLACK), l0 * lo * (1.0 - SLACK));
        let target = if len2 > up * up {
            l0 * hi
        } else if down > 0.0 && len2 < down * down {
            l0 * lo
        } else {
            continue;
        };
        let len = len2.sqrt();
        let (wi, wj) = (w[gi], w[gj]);
        let (mi, mj) = (mass[gi], mass[gj]);
        let ws = wi + wj;
        if ws == 0.0 || len <= 0.0 {
            continue;
        }
        st.violated += 1;
        // Move so that the new length is `target`: total correction (len - target) along n.
        let corr = d * ((len - target) / (len * ws));
        let di = -corr * wi;
        let dj = corr * wj;
        x[i] += di;
        x[j] += dj;
        if wi == 0.0 {
            *support += dj * mj;
        } else if wj == 0.0 {
            *support += di * mi;
        }
    }
    st
}

/// One sweep of the bending constraint: the angle between the spring's current
/// vector and its rest vector (rotated by `rotation`, or as it is for `None`, the
/// `world` mode) must not exceed `delta0` (radians). A
/// violating spring is rotated about its mass-weighted centre, in the plane of the
/// two vectors, to exactly `delta0`, keeping its length.
pub fn bending_sweep(
    delta0: f64,
    rotation: Option<&Matrix3<f64>>,
    springs: &Springs,
    w: &[f64],
    mass: &[f64],
    x: &mut [Vec3],
    support: &mut Vec3,
) -> SweepStats {
    bending_block(
        delta0,
        rotation,
        springs,
        0..springs.ends.len(),
        0,
        w,
        mass,
        x,
        support,
    )
}

/// [`bending_sweep`] over the springs of `range`, on positions from node `offset`
/// on (see [`length_block`]).
#[allow(clippy::too_many_arguments)]
pub fn bending_block(
    delta0: f64,
    rotation: Option<&Matrix3<f64>>,
    springs: &Springs,
    range: std::ops::Range<usize>,
    offset: usize,
    w: &[f64],
    mass: &[f64],
    x: &mut [Vec3],
    support: &mut Vec3,
) -> SweepStats {
    let mut st = SweepStats::default();
    let cos0 = delta0.cos();
    let (c0, s0) = (delta0.cos(), delta0.sin());
    for (&[i, j], r0) in springs.ends[range.clone()]
        .iter()
        .zip(&springs.rest_dir[range])
    {
        let (gi, gj) = (i as usize, j as usize);
        let (wi, wj) = (w[gi], w[gj]);
        let (i, j) = (gi - offset, gj - offset);
        let ws = wi + wj;
        if ws == 0.0 {
            continue;
        }
        let d = x[i] - x[j];
        let len2 = d.norm_squared();
        if len2 <= 0.0 {
            continue;
        }
        // The rest direction is unit and a rotation keeps it unit.
        let r = match rotation {
            Some(m) => m * r0,
            None => *r0,
        };
        // cos(angle) = d.r / |d| >= k, compared squared (no square root, no division)
        // for the springs within bounds; exactly once one may be violated.
        let dr = d.dot(&r);
        let k = cos0 - SLACK;
        if k > 0.0 && dr >= 0.0 && dr * dr >= k * k * len2 {
            continue;
        }
        let len = len2.sqrt();
        if dr >= k * len {
            continue;
        }
        let dn = d / len;
        let cosd = dr / len;
        st.violated += 1;
        // Unit vector in the plane of (r, dn), perpendicular to r, towards dn.
        let perp = dn - r * cosd;
        let pl = perp.norm();
        let u = if pl > 1e-12 {
            perp / pl
        } else {
            // Anti-parallel: any direction perpendicular to r.
            let a = if r.x.abs() < 0.9 {
                Vec3::x()
            } else {
                Vec3::y()
            };
            r.cross(&a).normalize()
        };
        let nd = (r * c0 + u * s0) * len;
        let c = (x[i] * (wj / ws)) + (x[j] * (wi / ws));
        let ni = c + nd * (wi / ws);
        let nj = c - nd * (wj / ws);
        let (di, dj) = (ni - x[i], nj - x[j]);
        x[i] = ni;
        x[j] = nj;
        if wi == 0.0 {
            *support += dj * mass[gj];
        } else if wj == 0.0 {
            *support += di * mass[gi];
        }
    }
    st
}

/// The best-fit rotation `R` taking rest offsets to current offsets, from the polar
/// decomposition of `A = sum m (x - c)(x' - c')^T` (`R = U V^T`, with the sign of the
/// last singular vector flipped if needed so that `det R = 1`).
pub fn best_fit_rotation(mass: &[f64], rest: &[Vec3], x: &[Vec3]) -> Matrix3<f64> {
    let mt: f64 = mass.iter().sum();
    let c: Vec3 = x.iter().zip(mass).map(|(p, m)| p * *m).sum::<Vec3>() / mt;
    let c0: Vec3 = rest.iter().zip(mass).map(|(p, m)| p * *m).sum::<Vec3>() / mt;
    let mut a = Matrix3::zeros();
    for ((p, p0), m) in x.iter().zip(rest).zip(mass) {
        a += (p - c) * (p0 - c0).transpose() * *m;
    }
    let svd = a.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Matrix3::identity();
    };
    let mut r = u * vt;
    if r.determinant() < 0.0 {
        let mut u2 = u;
        // Flip the column of the smallest singular value.
        let k = (0..3)
            .min_by(|&a, &b| svd.singular_values[a].total_cmp(&svd.singular_values[b]))
            .unwrap_or(2);
        for row in 0..3 {
            u2[(row, k)] = -u2[(row, k)];
        }
        r = u2 * vt;
    }
    if r.iter().all(|v| v.is_finite()) {
        r
    } else {
        Matrix3::identity()
    }
}

/// Largest strain `|L - L0| / L0` over all springs.
pub fn max_strain(springs: &Springs, x: &[Vec3]) -> f64 {
    springs
        .ends
        .iter()
        .zip(&springs.rest_length)
        .map(|(&[i, j], &l0)| ((x[i as usize] - x[j as usize]).norm() - l0).abs() / l0)
        .fold(0.0, f64::max)
}

/// Largest angle (radians) between a spring's current vector and its rest vector
/// rotated by `rotation`.
pub fn max_bend(rotation: &Matrix3<f64>, springs: &Springs, x: &[Vec3]) -> f64 {
    springs
        .ends
        .iter()
        .zip(&springs.rest_vector)
        .map(|(&[i, j], r0)| {
            let d = x[i as usize] - x[j as usize];
            let r = rotation * r0;
            (d.dot(&r) / (d.norm() * r.norm())).clamp(-1.0, 1.0)
        })
        // The largest angle is the arc cosine of the smallest cosine (one acos, not
        // one per spring; NaN cosines are skipped by f64::min as before by max).
        .fold(1.0, f64::min)
        .acos()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_spring(rest: [Vec3; 2]) -> Springs {
        Springs {
            ends: vec![[0, 1]],
            rest_length: vec![(rest[0] - rest[1]).norm()],
            rest_vector: vec![rest[0] - rest[1]],
            rest_dir: vec![(rest[0] - rest[1]).normalize()],
            stiffness_scale: vec![1.0],
            damping_cap: vec![f64::INFINITY],
            ..Default::default()
        }
    }

    #[test]
    fn seed_length_correction() {
        // MODEL.md 3.1: L0 = 2, L = 2.42 (21 %), equal masses: each end moves 0.01 toward
        // the other, giving L = 2.40.
        let s = one_spring([Vec3::new(2., 0., 0.), Vec3::zeros()]);
        let mut x = vec![Vec3::new(2.42, 0., 0.), Vec3::zeros()];
        let mut sup = Vec3::zeros();
        let st = length_sweep(0.2, &s, &[1.0, 1.0], &[1.0, 1.0], &mut x, &mut sup);
        assert_eq!(st.violated, 1);
        assert!((x[0].x - 2.41).abs() < 1e-12, "{}", x[0].x);
        assert!((x[1].x - 0.01).abs() < 1e-12, "{}", x[1].x);
        assert!(((x[0] - x[1]).norm() - 2.40).abs() < 1e-12);
        assert_eq!(sup, Vec3::zeros());
    }

    #[test]
    fn length_respects_fixed_end_and_records_support() {
        let s = one_spring([Vec3::new(1., 0., 0.), Vec3::zeros()]);
        let mut x = vec![Vec3::new(2.0, 0., 0.), Vec3::zeros()];
        let mut sup = Vec3::zeros();
        length_sweep(0.2, &s, &[1.0, 0.0], &[2.0, 2.0], &mut x, &mut sup);
        assert_eq!(x[1], Vec3::zeros());
        assert!((x[0].x - 1.2).abs() < 1e-12);
        assert!((sup.x - 2.0 * -0.8).abs() < 1e-12);
    }

    #[test]
    fn seed_bending_of_a_collinear_spring_is_zero() {
        // The seed's example: p1 moves along the rest direction, so the bend is 0.
        let s = one_spring([Vec3::new(2., 0., 0.), Vec3::zeros()]);
        let x = vec![Vec3::new(3.0, 0., 0.), Vec3::zeros()];
        assert_eq!(max_bend(&Matrix3::identity(), &s, &x), 0.0);
    }

    #[test]
    fn bending_projects_to_delta0_and_keeps_length() {
        let s = one_spring([Vec3::new(1., 0., 0.), Vec3::zeros()]);
        let mut x = vec![Vec3::new(0., 1.5, 0.), Vec3::new(0.1, 0., 0.)];
        let mut sup = Vec3::zeros();
        let len0 = (x[0] - x[1]).norm();
        let d0 = 30f64.to_radians();
        bending_sweep(d0, None, &s, &[1.0, 1.0], &[1.0, 1.0], &mut x, &mut sup);
        let b = max_bend(&Matrix3::identity(), &s, &x);
        assert!((b - d0).abs() < 1e-9, "{}", b.to_degrees());
        assert!(((x[0] - x[1]).norm() - len0).abs() < 1e-12);
    }

    #[test]
    fn best_fit_rotation_recovers_a_rotation() {
        let rest: Vec<Vec3> = (0..10)
            .map(|i| Vec3::new((i as f64).sin(), (i as f64 * 1.3).cos(), i as f64 * 0.1))
            .collect();
        let rot = nalgebra::Rotation3::from_euler_angles(0.3, -1.2, 2.0);
        let x: Vec<Vec3> = rest
            .iter()
            .map(|p| rot * p + Vec3::new(1., 2., 3.))
            .collect();
        let r = best_fit_rotation(&[1.0; 10], &rest, &x);
        assert!((r - rot.matrix()).norm() < 1e-10);
    }
}
