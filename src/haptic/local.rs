//! The local linear model a haptic thread answers poses from between two steps of
//! the simulation (the "intermediate representation" of Adachi et al. 1995 and
//! Mark et al. 1996; SOFA's `LCPForceFeedback` re-solves the last step's constraint
//! problem the same way). Refreshed after every step ([`crate::session::Session::local_model`]),
//! evaluated for each pose that arrives before the next.
//!
//! - **A coupled tool**: the simulated tool moves only in the steps, so between
//!   them the coupling is exactly a spring-damper to a point moving with the tool's
//!   last velocity: `F(x_d, v_d, tau) = K (x + v tau - x_d) + B (v - v_d)`, `tau` the
//!   time since the step, saturated to the device's force.
//! - **Direct rendering**: the tissue's force `F0` at the pose `x0` of the step,
//!   plus its stiffness along the contact normal `n = F0 / |F0|`:
//!   `F(x_d) = F0 - k n (n . (x_d - x0))`, never pulling (`n . F >= 0`). `k` is the
//!   secant stiffness of a Hertz-like contact, `F ~ d^1.5` so `dF/dd = 1.5 F / d`,
//!   `d` the tool's depth into the undeformed surface, capped at `k_max`.
//!
//! [`Answerer`] turns one pose into the answer the haptic thread sends and records
//! ([`HapticAnswer`]: the wrench with the model's tick, its age, the device's
//! position and velocity), so that a replay can compute every answer again from the
//! recording and compare it bit for bit.

use crate::msgs::{HapticAnswer, Header, Point, PoseStamped, Wrench};
use nalgebra::Vector3;

type Vec3 = Vector3<f64>;

/// The local model of one tool (see the module docs).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LocalModel {
    /// Whether the tool renders a force at all (active, and with a device pose when
    /// coupled).
    pub active: bool,
    /// A coupled tool's model (else direct).
    pub coupled: bool,
    /// Coupled: the simulated tool's position; direct: the tool's pose at the step.
    pub origin: Vec3,
    /// Coupled: the simulated tool's velocity.
    pub velocity: Vec3,
    /// Direct: the force at `origin` (N).
    pub force: Vec3,
    /// Direct: the contact normal (unit, or zero out of contact).
    pub normal: Vec3,
    /// Coupled: `K`; direct: `k` (N/m).
    pub stiffness: f64,
    /// Coupled: `B` (N s/m).
    pub damping: f64,
    /// Largest force (N; infinite for none).
    pub max_force: f64,
}

impl LocalModel {
    /// The force on the device at position `x` with velocity `v`, `tau` seconds
    /// after the step that made the model.
    pub fn force(&self, x: &Vec3, v: &Vec3, tau: f64) -> Vec3 {
        if !self.active {
            return Vec3::zeros();
        }
        let f = if self.coupled {
            self.stiffness * (self.origin + self.velocity * tau - x)
                + self.damping * (self.velocity - v)
        } else {
            let f =
                self.force - self.normal * (self.stiffness * self.normal.dot(&(x - self.origin)));
            if self.normal.dot(&f) < 0.0 {
                Vec3::zeros()
            } else {
                f
            }
        };
        let n = f.norm();
        if n > self.max_force && n > 0.0 {
            f * (self.max_force / n)
        } else {
            f
        }
    }
}

/// Stiffness cap of direct rendering's local model (N/m): a desktop device's.
pub const LOCAL_K_MAX: f64 = 1000.0;

/// Poses further apart than this (s, by their stamps) give the device no velocity.
pub const VELOCITY_GAP: f64 = 0.1;

/// The device's velocity is the difference over at least this long (s): one step
/// of a 0.055 mm encoder over one 4 kHz sample is 0.22 m/s of velocity, which the
/// coupling's damping would send to the hand as force steps (0.04 N at the 0.19
/// N s/m of a 4 kHz device with b = 0.5); over 1 ms it is a quarter of that, the
/// same as at 1 kHz, for half a millisecond of lag.
pub const VELOCITY_WINDOW: f64 = 1e-3;

/// Answered poses kept for the velocity's window (enough for 1 ms at 15 kHz).
const HISTORY: usize = 16;

/// One tool's answers, in the order of its poses: keeps the last answered positions
/// and stamps for the device's velocity (a fixed ring: no allocation per pose).
#[derive(Debug, Clone, Default)]
pub struct Answerer {
    ring: [(Vec3, f64); HISTORY],
    /// Poses in the ring (at most [`HISTORY`]); the newest is at `(next - 1) % HISTORY`.
    len: usize,
    next: usize,
}

impl Answerer {
    /// The device's velocity at position `x` and stamp time `t` (s): the backward
    /// difference to the newest answered pose at least [`VELOCITY_WINDOW`] older
    /// (or, if none is, the oldest kept), over the poses of the last
    /// [`VELOCITY_GAP`]; zero for the first pose, for a stamp not after the
    /// previous one (which also starts the history afresh), or after a gap.
    /// Remembers `(x, t)`.
    pub fn velocity(&mut self, x: Vec3, t: f64) -> Vec3 {
        let newest = |k: usize| self.ring[(self.next + HISTORY - 1 - k) % HISTORY];
        let fresh = self.len > 0 && {
            let (_, t0) = newest(0);
            t > t0 && t - t0 < VELOCITY_GAP
        };
        let mut v = Vec3::zeros();
        if fresh {
            let mut base = newest(0);
            for k in 0..self.len {
                let (xk, tk) = newest(k);
                if t - tk >= VELOCITY_GAP {
                    break;
                }
                base = (xk, tk);
                // (A nanosecond short counts: stamps 1 ms apart in floating point.)
                if t - tk >= VELOCITY_WINDOW - 1e-9 {
                    break;
                }
            }
            v = (x - base.0) / (t - base.1);
        } else {
            self.len = 0;
        }
        self.ring[self.next] = (x, t);
        self.next = (self.next + 1) % HISTORY;
        self.len = (self.len + 1).min(HISTORY);
        v
    }

    /// The answer of `model` (left by the step of `tick`, `tau` seconds old) to the
    /// pose `msg` of tool `name`: the force at the pose's position and the device's
    /// velocity, stamped with the pose.
    pub fn answer(
        &mut self,
        model: &LocalModel,
        tick: u64,
        tau: f64,
        msg: &PoseStamped,
        name: &str,
    ) -> HapticAnswer {
        let p = msg.pose.position;
        let x = Vec3::new(p.x, p.y, p.z);
        let st = msg.header.stamp;
        let v = self.velocity(x, st.sec as f64 + st.nanosec as f64 * 1e-9);
        answer_at(model, tick, tau, msg.header.stamp, name, x, v)
    }
}

/// The answer of `model` (of `tick`, `tau` seconds old) for a device at `x` moving
/// at `v`, stamped `stamp`.
pub fn answer_at(
    model: &LocalModel,
    tick: u64,
    tau: f64,
    stamp: crate::msgs::Time,
    name: &str,
    x: Vec3,
    v: Vec3,
) -> HapticAnswer {
    let f = model.force(&x, &v, tau);
    HapticAnswer {
        header: Header {
            stamp,
            frame_id: name.to_string(),
        },
        tick,
        tau,
        position: Point {
            x: x.x,
            y: x.y,
            z: x.z,
        },
        velocity: [v.x, v.y, v.z].into(),
        wrench: Wrench {
            force: [f.x, f.y, f.z].into(),
            torque: [0.0; 3].into(),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn direct_model_stiffens_with_depth_and_never_pulls() {
        let m = LocalModel {
            active: true,
            coupled: false,
            origin: Vec3::new(0.0, 0.0, 0.025),
            force: Vec3::new(0.0, 0.0, 0.2),
            normal: Vec3::z(),
            stiffness: 100.0,
            max_force: 3.3,
            ..Default::default()
        };
        let deeper = m.force(&Vec3::new(0.0, 0.0, 0.024), &Vec3::zeros(), 0.0);
        assert!((deeper.z - 0.3).abs() < 1e-12);
        let out = m.force(&Vec3::new(0.0, 0.0, 0.03), &Vec3::zeros(), 0.0);
        assert_eq!(out, Vec3::zeros());
    }

    /// At 4 kHz the velocity is the difference over 1 ms (four samples), at 1 kHz
    /// over one sample; an encoder step is then a quarter of the velocity noise it
    /// would be over one 4 kHz sample. A gap or a stamp going back starts afresh.
    #[test]
    fn the_velocity_is_a_difference_over_a_millisecond() {
        let mut a = Answerer::default();
        let at = |k: u32| k as f64 * 2.5e-4;
        // Moving at 0.1 m/s along x, sampled at 4 kHz.
        let x = |k: u32| Vec3::new(0.1 * at(k), 0.0, 0.0);
        assert_eq!(a.velocity(x(0), at(0)), Vec3::zeros());
        for k in 1..40 {
            let v = a.velocity(x(k), at(k));
            assert!((v.x - 0.1).abs() < 1e-9, "{k}: {v}");
        }
        // One encoder step of 0.055 mm at sample 40: over 1 ms, 0.055 m/s, not 0.22.
        let step = Vec3::new(5.5e-5, 0.0, 0.0);
        let v = a.velocity(x(40) + step, at(40));
        assert!((v.x - 0.1 - 0.055).abs() < 1e-9, "{v}");
        // At 1 kHz, the previous sample is already 1 ms back.
        let mut b = Answerer::default();
        b.velocity(Vec3::zeros(), 0.0);
        b.velocity(Vec3::new(1e-4, 0.0, 0.0), 1e-3);
        let v = b.velocity(Vec3::new(3e-4, 0.0, 0.0), 2e-3);
        assert!((v.x - 0.2).abs() < 1e-9, "{v}");
        // A stamp that goes back, and a gap of VELOCITY_GAP: no velocity.
        assert_eq!(b.velocity(Vec3::zeros(), 1e-3), Vec3::zeros());
        assert_eq!(b.velocity(Vec3::x(), 1e-3 + VELOCITY_GAP), Vec3::zeros());
        // And after the gap the new history only.
        let v = b.velocity(Vec3::x() * 1.001, 2e-3 + VELOCITY_GAP);
        assert!((v.x - 1.0).abs() < 1e-6, "{v}");
    }
}
