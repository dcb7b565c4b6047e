//! The quick check of the seed's limits: one read-only pass over the springs that
//! tells whether the length and bending sweeps of this round would find anything to
//! correct. With a FEM material at small strain they almost never do, and one pass
//! that reads each spring's ends once costs less than two sweeps that each read
//! them; when the check finds a spring that may be violated, the sweeps run as
//! always. The check calls the sweeps' own tests ([`super::length::outside`],
//! [`super::bending::within`]), so the
//! positions after the round are the same bit for bit with or without it.

use super::bending::within;
use super::length::outside;
use super::{BendLimit, BendingMode, LengthLimit, SLACK};
use crate::mesh::Vec3;
use crate::model::Springs;
use nalgebra::Matrix3;

/// The limits of a plan, as the check reads them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// The strain limit, when on.
    pub length: Option<LengthLimit>,
    /// The bend limit, when on.
    pub bending: Option<BendLimit>,
}

impl Limits {
    /// Whether neither [`super::length_block`] nor [`super::bending_block`] would
    /// correct any spring of `range` at positions `x` (`rotation`: the body's
    /// best-fit rotation, for the `corotated` bending mode). Exact on that side: true
    /// only if both sweeps would find every spring within its limits.
    pub fn hold(
        &self,
        springs: &Springs,
        range: std::ops::Range<usize>,
        w: &[f64],
        x: &[Vec3],
        rotation: &Matrix3<f64>,
    ) -> bool {
        let (hi, lo) = match self.length {
            Some(l) => (1.0 + l.tau0, 1.0 - l.tau0),
            None => (f64::INFINITY, 0.0),
        };
        // The bending sweep's threshold and, in the corotated mode, its rotation.
        let bend = self.bending.map(|b| {
            (
                b.delta0.cos() - SLACK,
                (b.mode == BendingMode::Corotated).then_some(rotation),
            )
        });
        for ((&[i, j], &l0), r0) in springs.ends[range.clone()]
            .iter()
            .zip(&springs.rest_length[range.clone()])
            .zip(&springs.rest_dir[range])
        {
            let (i, j) = (i as usize, j as usize);
            let d = x[i] - x[j];
            let len2 = d.norm_squared();
            // Both sweeps skip a spring whose ends are both fixed or coincide (the
            // length sweep after its test, the bending sweep before).
            if w[i] + w[j] == 0.0 || len2 <= 0.0 {
                continue;
            }
            // The length sweep's test.
            if outside(len2, l0, hi, lo).is_some() {
                return false;
            }
            // The bending sweep's test.
            if let Some((k, rot)) = bend {
                let r = match rot {
                    Some(m) => m * r0,
                    None => *r0,
                };
                if !within(d.dot(&r), len2, k) {
                    return false;
                }
            }
        }
        true
    }
}
