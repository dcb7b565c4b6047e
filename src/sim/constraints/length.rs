//! The length constraint (MODEL.md 3.1): the strain limit `|L - L0| / L0 <= tau0`
//! on every spring, the seed's guard against over-stretch and collapse.

use super::limits::{visit, NearSet};
use super::{SweepStats, SLACK};
use crate::mesh::Vec3;
use crate::model::Springs;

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
    length_block(
        tau0,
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

/// [`length_sweep`] over the springs of `range`, whose nodes all lie in `x`, which
/// holds the nodes from `offset` on (node `k` is `x[k - offset]`). The step sweeps
/// the two halves of [`Springs::blocks`] side by side on two slices of the
/// positions, then the springs between them. With a [`NearSet`] it visits only the
/// springs that may need it ([`super::limits::visit`]): the same result.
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
    near: Option<&NearSet>,
) -> SweepStats {
    let mut st = SweepStats::default();
    let hi = 1.0 + tau0;
    let lo = 1.0 - tau0;
    let (ends, rest) = (&springs.ends, &springs.rest_length);
    visit(range, near, offset, x, |s, x| {
        let ([i, j], l0) = (ends[s], rest[s]);
        let (gi, gj) = (i as usize, j as usize);
        let (i, j) = (gi - offset, gj - offset);
        let d = x[i] - x[j];
        // Squared lengths against squared bounds: no square root for the springs
        // within bounds (most of them, most of the time).
        let len2 = d.norm_squared();
        let target = match outside(len2, l0, hi, lo) {
            Some(true) => l0 * hi,
            Some(false) => l0 * lo,
            None => return None,
        };
        let len = len2.sqrt();
        let (wi, wj) = (w[gi], w[gj]);
        let (mi, mj) = (mass[gi], mass[gj]);
        let ws = wi + wj;
        if ws == 0.0 || len <= 0.0 {
            return None;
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
        Some((i, j))
    });
    st
}

/// The length test of a spring of squared length `len2` and rest length `l0`
/// against `L0 hi` and `L0 lo` (`hi = 1 + tau0`, `lo = 1 - tau0`), with the
/// [`SLACK`]: `Some(true)` too long, `Some(false)` too short, `None` within. The
/// sweep and the quick check ([`super::Limits`]) both decide by it.
#[inline(always)]
pub fn outside(len2: f64, l0: f64, hi: f64, lo: f64) -> Option<bool> {
    let (up, down) = (l0 * hi * (1.0 + SLACK), l0 * lo * (1.0 - SLACK));
    if len2 > up * up {
        Some(true)
    } else if down > 0.0 && len2 < down * down {
        Some(false)
    } else {
        None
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

/// The length constraint of a plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LengthLimit {
    /// The strain limit `tau0`.
    pub tau0: f64,
}

impl LengthLimit {
    /// One sweep over every spring, in the blocks of [`Springs::blocks`]; returns the
    /// springs found violated.
    pub fn project(&self, cx: &mut super::Sweep) -> u32 {
        let tau0 = self.tau0;
        let m = cx.model;
        let (sp, w, mass) = (&m.springs, &m.inv_mass, &m.mass);
        let near = cx.near;
        crate::sim::helper::sweep_in_blocks(cx.pool, sp, cx.x, cx.support, |range, offset, x, s| {
            length_block(tau0, sp, range, offset, w, mass, x, s, near)
        })
    }
}
