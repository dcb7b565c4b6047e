//! Tool poses: validation of incoming poses and scripted keyframe trajectories.
//!
//! Every pose that reaches the physics passes [`validate_pose`]: a NaN or infinite
//! number is rejected; a quaternion whose norm is within [`QUAT_NORM_TOLERANCE`] of 1
//! is normalised; one further from unit is rejected (it is a corrupt message, not a
//! rounding error).

use crate::mesh::Vec3;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

/// How far `|q|` may be from 1 and still be normalised rather than rejected.
pub const QUAT_NORM_TOLERANCE: f64 = 0.01;

/// Why a pose was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    /// A component is NaN or infinite.
    #[error("pose has a non-finite {field}: {value}")]
    NonFinite {
        /// Which field.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// The quaternion is too far from unit length.
    #[error("orientation quaternion has norm {norm} (must be within {QUAT_NORM_TOLERANCE} of 1)")]
    NotUnit {
        /// Its norm.
        norm: f64,
    },
}

/// Checks a position and an `[x, y, z, w]` quaternion (ROS order) and returns the
/// pose, normalising a nearly-unit quaternion.
pub fn validate_pose(p: [f64; 3], q_xyzw: [f64; 4]) -> Result<Isometry3<f64>, PoseError> {
    for (name, v) in [
        ("position.x", p[0]),
        ("position.y", p[1]),
        ("position.z", p[2]),
    ] {
        if !v.is_finite() {
            return Err(PoseError::NonFinite {
                field: name,
                value: v,
            });
        }
    }
    for (name, v) in [
        ("orientation.x", q_xyzw[0]),
        ("orientation.y", q_xyzw[1]),
        ("orientation.z", q_xyzw[2]),
        ("orientation.w", q_xyzw[3]),
    ] {
        if !v.is_finite() {
            return Err(PoseError::NonFinite {
                field: name,
                value: v,
            });
        }
    }
    let q = Quaternion::new(q_xyzw[3], q_xyzw[0], q_xyzw[1], q_xyzw[2]);
    let norm = q.norm();
    if (norm - 1.0).abs() > QUAT_NORM_TOLERANCE {
        return Err(PoseError::NotUnit { norm });
    }
    Ok(Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_quaternion(q),
    ))
}

/// One keyframe of a scripted trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keyframe {
    /// Time (s).
    pub t: f64,
    /// Position of the tool frame (m).
    pub position: [f64; 3],
    /// Orientation quaternion `[x, y, z, w]` (ROS order); identity when omitted.
    #[serde(default = "identity_xyzw")]
    pub orientation: [f64; 4],
}

fn identity_xyzw() -> [f64; 4] {
    [0.0, 0.0, 0.0, 1.0]
}

/// A validated keyframe trajectory: linear in position, slerp in rotation, held
/// constant before the first and after the last keyframe.
#[derive(Debug, Clone)]
pub struct Trajectory {
    times: Vec<f64>,
    poses: Vec<Isometry3<f64>>,
}

impl Trajectory {
    /// Validates keyframes: at least one, times finite and strictly increasing, every
    /// pose valid. The error names the keyframe.
    pub fn new(keys: &[Keyframe]) -> Result<Trajectory, String> {
        if keys.is_empty() {
            return Err("a trajectory needs at least one keyframe".into());
        }
        let mut times = Vec::with_capacity(keys.len());
        let mut poses = Vec::with_capacity(keys.len());
        for (k, key) in keys.iter().enumerate() {
            if !key.t.is_finite() {
                return Err(format!("keyframe {k}: time {} is not finite", key.t));
            }
            if let Some(&prev) = times.last() {
                if key.t <= prev {
                    return Err(format!(
                        "keyframe {k}: time {} is not after the previous keyframe's {prev}",
                        key.t
                    ));
                }
            }
            times.push(key.t);
            poses.push(
                validate_pose(key.position, key.orientation)
                    .map_err(|e| format!("keyframe {k}: {e}"))?,
            );
        }
        Ok(Trajectory { times, poses })
    }

    /// The pose at time `t`.
    pub fn at(&self, t: f64) -> Isometry3<f64> {
        let n = self.times.len();
        if t <= self.times[0] {
            return self.poses[0];
        }
        if t >= self.times[n - 1] {
            return self.poses[n - 1];
        }
        let k = self.times.partition_point(|&tk| tk <= t) - 1;
        let s = (t - self.times[k]) / (self.times[k + 1] - self.times[k]);
        self.poses[k].lerp_slerp(&self.poses[k + 1], s)
    }

    /// The last keyframe's time.
    pub fn end_time(&self) -> f64 {
        *self.times.last().unwrap_or(&0.0)
    }
}

/// Position part of a pose as a [`Vec3`].
pub fn origin(p: &Isometry3<f64>) -> Vec3 {
    p.translation.vector
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_poses_are_rejected_and_near_unit_normalised() {
        assert!(matches!(
            validate_pose([f64::NAN, 0., 0.], [0., 0., 0., 1.]),
            Err(PoseError::NonFinite {
                field: "position.x",
                ..
            })
        ));
        assert!(matches!(
            validate_pose([0., 0., 0.], [0., 0., f64::INFINITY, 1.]),
            Err(PoseError::NonFinite { .. })
        ));
        assert!(matches!(
            validate_pose([0., 0., 0.], [0., 0., 0., 2.]),
            Err(PoseError::NotUnit { .. })
        ));
        assert!(matches!(
            validate_pose([0., 0., 0.], [0., 0., 0., 0.]),
            Err(PoseError::NotUnit { .. })
        ));
        let p = validate_pose([1., 2., 3.], [0., 0., 0., 1.005]).unwrap();
        assert!((p.rotation.quaternion().norm() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn trajectory_interpolates() {
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let tr = Trajectory::new(&[
            Keyframe {
                t: 0.0,
                position: [0., 0., 0.],
                orientation: [0., 0., 0., 1.],
            },
            Keyframe {
                t: 2.0,
                position: [2., 0., 0.],
                orientation: [0., 0., s, s],
            },
        ])
        .unwrap();
        let m = tr.at(1.0);
        assert!((m.translation.vector - Vec3::new(1., 0., 0.)).norm() < 1e-12);
        assert!((m.rotation.angle() - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
        assert_eq!(tr.at(-1.0), tr.at(0.0));
        assert_eq!(tr.at(5.0), tr.at(2.0));
        assert!(Trajectory::new(&[]).is_err());
        let e = Trajectory::new(&[
            Keyframe {
                t: 1.0,
                position: [0.; 3],
                orientation: [0., 0., 0., 1.],
            },
            Keyframe {
                t: 0.5,
                position: [0.; 3],
                orientation: [0., 0., 0., 1.],
            },
        ])
        .unwrap_err();
        assert!(e.contains("keyframe 1"), "{e}");
    }
}
