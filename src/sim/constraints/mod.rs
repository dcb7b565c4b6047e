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
//!
//! Each constraint is one file with its sweep: [`length`] (the strain limit),
//! [`bending`] (the bend limit), and the tool contact, whose projection lives with
//! the tools in [`crate::contact`] ([`crate::contact::ContactWorld::project`]). The
//! step runs them as the constraint stages of its plan ([`super::plan`]): each has a
//! `prepare` once per substep (the contact broad phase, the best-fit rotation of
//! `corotated` bending) and a projection per sweep.

pub mod bending;
pub mod contact;
pub mod length;
pub mod limits;

pub use bending::{
    bending_block, bending_sweep, best_fit_rotation, max_bend, BendLimit, BendingMode,
};
pub use contact::ToolContact;
pub use length::{length_block, length_sweep, max_strain, LengthLimit};
pub use limits::{Limits, NearSet};

use super::plan::Stage;
use crate::contact::ContactWorld;
use crate::mesh::Vec3;
use crate::model::Model;
use nalgebra::Matrix3;

/// Relative slack below which a constraint counts as satisfied, so that a node
/// corrected exactly to the limit is not corrected again because of round-off.
pub const SLACK: f64 = 1e-9;

/// What the constraints read and move in a substep.
pub struct Sweep<'a> {
    /// The helper thread, when the sweeps run on two cores.
    pub pool: &'a Option<std::sync::Arc<super::helper::Helper>>,
    /// The model.
    pub model: &'a Model,
    /// The positions being projected.
    pub x: &'a mut [Vec3],
    /// The positions at the start of the substep.
    pub x_before: &'a [Vec3],
    /// The fixed ends' refused corrections (kg m).
    pub support: &'a mut Vec3,
    /// The tools.
    pub contact: &'a mut ContactWorld,
    /// The body's best-fit rotation (set by the bending constraint's `prepare`).
    pub rotation: &'a mut Matrix3<f64>,
    /// The substep (s).
    pub h: f64,
    /// Which substep of the step, and how many there are.
    pub substep: u32,
    /// Substeps per step.
    pub substeps: u32,
    /// The springs near the limits, when a near set covers this substep (the limit
    /// sweeps then visit only those, with the same result).
    pub near: Option<&'a limits::NearSet>,
}

/// A position constraint of a plan, swept in the order of the plan's list.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Constraint {
    /// The strain limit.
    Length(LengthLimit),
    /// The bend limit.
    Bending(BendLimit),
    /// The tools.
    Contact(ToolContact),
}

impl Constraint {
    /// The stage its sweeps are timed under.
    pub fn stage(&self) -> Stage {
        match self {
            Constraint::Length(_) => Stage::Length,
            Constraint::Bending(_) => Stage::Bending,
            Constraint::Contact(_) => Stage::Contact,
        }
    }

    /// The stage its `prepare` is timed under.
    pub fn prepare_stage(&self) -> Stage {
        match self {
            Constraint::Contact(_) => Stage::ContactBroad,
            c => c.stage(),
        }
    }

    /// Whether it is one of the seed's limits (length, bending) that guard the
    /// material against blow-ups, not contact.
    pub fn is_limit(&self) -> bool {
        !matches!(self, Constraint::Contact(_))
    }

    /// Once per substep, before the sweeps.
    pub fn prepare(&self, cx: &mut Sweep) {
        match self {
            Constraint::Length(_) => {}
            Constraint::Bending(c) => c.prepare(cx),
            Constraint::Contact(c) => c.prepare(cx),
        }
    }

    /// One sweep; returns the constraints found violated.
    pub fn project(&self, cx: &mut Sweep) -> u32 {
        match self {
            Constraint::Length(c) => c.project(cx),
            Constraint::Bending(c) => c.project(cx),
            Constraint::Contact(c) => c.project(cx),
        }
    }
}

/// What one sweep did.
#[derive(Debug, Clone, Copy, Default)]
pub struct SweepStats {
    /// Constraints found violated.
    pub violated: u32,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Vec3;
    use crate::model::Springs;
    use nalgebra::Matrix3;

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
