//! The bending constraint (MODEL.md 3.2): the angle between a spring and its rest
//! direction (in the world frame, or rotated by the body's best-fit rotation) is
//! at most `delta0`, the seed's bend limit.

use super::limits::{visit, NearSet};
use super::{SweepStats, SLACK};
use crate::mesh::Vec3;
use crate::model::Springs;
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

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
        None,
    )
}

/// [`bending_sweep`] over the springs of `range`, on positions from node `offset`
/// on, visiting only those a [`NearSet`] says may need it (see [`length_block`]).
///
/// [`length_block`]: super::length_block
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
    near: Option<&NearSet>,
) -> SweepStats {
    let mut st = SweepStats::default();
    let cos0 = delta0.cos();
    let (c0, s0) = (delta0.cos(), delta0.sin());
    let (ends, rest_dir) = (&springs.ends, &springs.rest_dir);
    visit(range, near, offset, x, |s, x| {
        let ([i, j], r0) = (ends[s], &rest_dir[s]);
        let (gi, gj) = (i as usize, j as usize);
        let (wi, wj) = (w[gi], w[gj]);
        let (i, j) = (gi - offset, gj - offset);
        let ws = wi + wj;
        if ws == 0.0 {
            return None;
        }
        let d = x[i] - x[j];
        let len2 = d.norm_squared();
        if len2 <= 0.0 {
            return None;
        }
        // The rest direction is unit and a rotation keeps it unit.
        let r = match rotation {
            Some(m) => m * r0,
            None => *r0,
        };
        // cos(angle) = d.r / |d| >= k, compared squared (no square root, no division)
        // for the springs within bounds; exactly once one may be violated.
        let dr = d.dot(&r);
        if within(dr, len2, cos0 - SLACK) {
            return None;
        }
        let len = len2.sqrt();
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
        Some((i, j))
    });
    st
}

/// The bend test of a spring with `dr = d . r` (its vector on its unit rest
/// direction) and `len2 = |d|^2` against `k = cos(delta0) - SLACK`: within the limit
/// when `dr >= k |d|`, decided squared (no square root) for most springs. The sweep
/// and the quick check ([`super::Limits`]) both decide by it.
#[inline(always)]
pub fn within(dr: f64, len2: f64, k: f64) -> bool {
    (k > 0.0 && dr >= 0.0 && dr * dr >= k * k * len2) || dr >= k * len2.sqrt()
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

/// The bending constraint of a plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BendLimit {
    /// The bend limit `delta0` (radians).
    pub delta0: f64,
    /// How the angle is measured.
    pub mode: BendingMode,
}

impl BendLimit {
    /// Once per substep: the body's best-fit rotation for `corotated` (the identity
    /// for `world`).
    pub fn prepare(&self, cx: &mut super::Sweep) {
        *cx.rotation = match self.mode {
            BendingMode::Corotated => best_fit_rotation(&cx.model.mass, &cx.model.mesh.nodes, cx.x),
            BendingMode::World => Matrix3::identity(),
        };
    }

    /// One sweep over every spring, in the blocks of [`Springs::blocks`]; returns the
    /// springs found violated.
    pub fn project(&self, cx: &mut super::Sweep) -> u32 {
        let delta0 = self.delta0;
        let m = cx.model;
        let (sp, w, mass) = (&m.springs, &m.inv_mass, &m.mass);
        let rot = (self.mode == BendingMode::Corotated).then_some(&*cx.rotation);
        let near = cx.near;
        crate::sim::helper::sweep_in_blocks(cx.pool, sp, cx.x, cx.support, |range, offset, x, s| {
            bending_block(delta0, rot, sp, range, offset, w, mass, x, s, near)
        })
    }
}
