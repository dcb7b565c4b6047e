//! Virtual coupling: the simulated tool is a rigid body pulled toward the device's
//! pose by a 6-DOF spring-damper; the tissue pushes on the simulated tool, and the
//! device is sent the coupling's force, never the tissue's directly (Colgate,
//! Stanley and Brown 1995; Adams and Hannaford 1999; iMSTK's `PbdObjectController`).
//!
//! ## Gains from the device's declared limits
//! A device declares the stiffness it renders stably `K_max` at its sample period
//! `T`, its largest force `F_max`, and optionally its physical damping `b`. By
//! Colgate and Schenkel (1997) a sampled virtual spring `K` with a sampled virtual
//! damper `B` on a device of damping `b` is passive while
//!
//! ```text
//! b > K T / 2 + B
//! ```
//!
//! A device's declared `K_max` is that bound's limit, so without a declared `b` the
//! damping taken is `b = K_max T / 2`. The coupling takes half of the stiffness the
//! bound allows and half of the damping left over:
//!
//! ```text
//! K = min(K_max, b / T),   B = (b - K T / 2) / 2,
//! margin = b - K T / 2 - B = (b - K T / 2) / 2 > 0   (N s/m, reported)
//! ```
//!
//! (with the defaults, `K = K_max / 2`, `B = K_max T / 8`). The same holds for the
//! rotation with `K_max,r` (N m/rad). The coupling's force acts on the tool and,
//! opposite, on the device: action and reaction, so the coupling stores or
//! dissipates energy but never makes it. `B` alone would leave the tool ringing on
//! the spring (`zeta = B / (2 sqrt(K m))` is about 0.02), so the simulated tool is
//! also damped against the world by `B_w = max(0, 2 zeta sqrt(K m) - B)` (`zeta` the
//! `damping_ratio`): pure dissipation on the simulated side, felt in free space as
//! a drag `B_w v` ([`Gains::world_damping`]). A damping of the tool toward the
//! *device's* velocity that the device does not feel would push the tool into the
//! tissue for nothing and give the energy back on release: `palpate bench haptic`
//! measured it injecting energy, which is why it is not used.
//!
//! ## Tuned while running
//! The node's ROS 2 parameters (`tools.<name>.coupling.*`,
//! [`crate::session::params`]) change `K`, `B`, `zeta`, `K_r` and `B_r` between
//! ticks ([`Tuning`], [`Gains::retuned`]): the world damping is chosen again from
//! them, the device's `b`, `T`, limits and the tool's mass stay. A tuning is taken
//! only within `K <= K_max`, `K_r <= K_max,r` and Colgate's bound, strict
//! ([`Gains::check_tuning`]): `K T / 2 + B < b`, `K_r T / 2 + B_r < b_r`.
//!
//! ## The simulated tool, once per tick of length `h` (before the tissue's step)
//! Backward Euler in the coupling, the tissue's force `F_c` of the last step
//! explicit (the usual one-step lag of a coupled tool):
//!
//! ```text
//! m (v' - v) = h [K (x_d - x - h v') + B (v_d - v') - B_w v' + F_c]
//! v' = (m v + h (K (x_d - x) + B v_d + F_c)) / (m + h (B + B_w) + h^2 K),  x' = x + h v'
//! ```
//!
//! and the same in rotation with a scalar inertia `I`, the orientation error the
//! rotation vector `theta = log(q_d q^-1)`: `w' = (I w + h (K_r theta + B_r w_d +
//! tau_c)) / (I + h (B_r + B_w,r) + h^2 K_r)`, `q' = exp(h w') q`. Unconditionally stable
//! in the coupling for any gains. The device's velocity `v_d` is the backward
//! difference of its last two poses over the ticks between them.
//!
//! ## What the device is sent (after the step)
//! `F = K (x - x_d) + B (v - v_d)`, `tau = -K_r theta + B_r (w - w_d)`: the force of
//! the coupling on the device, toward the simulated tool. It is saturated to `F_max`
//! in magnitude and to `F_max,rate` per second in change (and the torque likewise
//! with `tau_max`; a 3-DOF device declares `max_torque: 0`). The device-to-tool
//! offset `x - x_d` and angle `|theta|` are reported with it.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

type Vec3 = Vector3<f64>;

/// What a haptic device declares (scene key `tools[k].coupling.device`), in scene
/// units there, SI here. The defaults are a desktop 3-DOF device of the Geomagic
/// Touch's class (1 N/mm, 3.3 N, 1 kHz, no torque).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeviceLimits {
    /// Largest stiffness the device renders stably at its sample period (N/m).
    #[serde(default = "default_max_stiffness")]
    pub max_stiffness: f64,
    /// Largest force (N).
    #[serde(default = "default_max_force")]
    pub max_force: f64,
    /// Sample period of the device's servo loop (s); the loop's period when omitted.
    #[serde(default)]
    pub sample_period: Option<f64>,
    /// Physical damping of the device (N s/m); `max_stiffness * T / 2` when omitted
    /// (what the declared stiffness implies by Colgate's bound).
    #[serde(default)]
    pub damping: Option<f64>,
    /// Largest change of force per second (N/s); `max_force / (5 T)` when omitted.
    #[serde(default)]
    pub max_force_rate: Option<f64>,
    /// Largest rotational stiffness (N m/rad); `max_stiffness r^2` when omitted, `r`
    /// the tool's bounding radius.
    #[serde(default)]
    pub max_angular_stiffness: Option<f64>,
    /// Largest torque (N m); 0 (a 3-DOF device) when omitted.
    #[serde(default)]
    pub max_torque: f64,
}

fn default_max_stiffness() -> f64 {
    1000.0
}
fn default_max_force() -> f64 {
    3.3
}

impl Default for DeviceLimits {
    fn default() -> Self {
        DeviceLimits {
            max_stiffness: default_max_stiffness(),
            max_force: default_max_force(),
            sample_period: None,
            damping: None,
            max_force_rate: None,
            max_angular_stiffness: None,
            max_torque: 0.0,
        }
    }
}

/// The coupling of a tool (scene key `tools[k].coupling`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CouplingSpec {
    /// Whether the tool is coupled; default: yes for a streamed tool (no
    /// trajectory). A scripted tool cannot be (it has no device).
    #[serde(default)]
    pub enabled: Option<bool>,
    /// Mass of the simulated tool (kg).
    #[serde(default = "default_mass")]
    pub mass: f64,
    /// Its moment of inertia (kg m^2); `0.4 m r^2` (a ball of the tool's bounding
    /// radius `r`) when omitted.
    #[serde(default)]
    pub inertia: Option<f64>,
    /// Damping ratio of the simulated tool toward the device (`zeta`).
    #[serde(default = "default_damping_ratio")]
    pub damping_ratio: f64,
    /// The device's limits.
    #[serde(default)]
    pub device: DeviceLimits,
}

fn default_mass() -> f64 {
    0.02
}
fn default_damping_ratio() -> f64 {
    0.3
}

impl Default for CouplingSpec {
    fn default() -> Self {
        CouplingSpec {
            enabled: None,
            mass: default_mass(),
            inertia: None,
            damping_ratio: default_damping_ratio(),
            device: DeviceLimits::default(),
        }
    }
}

/// Why a coupling's settings were refused (the scene names the key).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key}: {msg}")]
pub struct GainError {
    /// The key, relative to `coupling`.
    pub key: &'static str,
    /// What is wrong.
    pub msg: String,
}

/// The gains of one coupling, chosen once from its spec and the loop's period.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Gains {
    /// Sample period of the device `T` (s).
    pub sample_period: f64,
    /// Device damping `b` the bound is taken against (N s/m).
    pub device_damping: f64,
    /// Coupling stiffness `K` (N/m).
    pub stiffness: f64,
    /// Coupling damping the device feels `B` (N s/m).
    pub damping: f64,
    /// Damping of the simulated tool against the world `B_w` (N s/m).
    pub world_damping: f64,
    /// Rotational device damping `b_r` (N m s/rad).
    pub angular_device_damping: f64,
    /// Rotational stiffness `K_r` (N m/rad).
    pub angular_stiffness: f64,
    /// Rotational damping the device feels `B_r` (N m s/rad).
    pub angular_damping: f64,
    /// Rotational damping of the simulated tool against the world (N m s/rad).
    pub angular_world_damping: f64,
    /// Mass of the simulated tool (kg).
    pub mass: f64,
    /// Its inertia (kg m^2).
    pub inertia: f64,
    /// Force limit (N).
    pub max_force: f64,
    /// Force-rate limit (N/s).
    pub max_force_rate: f64,
    /// Torque limit (N m).
    pub max_torque: f64,
    /// The device's stiffness limit `K_max` (N/m): the stiffness may be tuned up to it.
    pub max_stiffness: f64,
    /// The device's rotational stiffness limit `K_max,r` (N m/rad).
    pub max_angular_stiffness: f64,
    /// Damping ratio `zeta` the world damping is chosen for.
    pub damping_ratio: f64,
}

/// The gains a user tunes on a running coupling (the node's ROS 2 parameters
/// `tools.<name>.coupling.*`): the world damping follows from them
/// ([`Gains::retuned`]), the rest stays the device's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tuning {
    /// Coupling stiffness `K` (N/m).
    pub stiffness: f64,
    /// Coupling damping `B` (N s/m).
    pub damping: f64,
    /// Damping ratio `zeta` of the simulated tool.
    pub damping_ratio: f64,
    /// Rotational stiffness `K_r` (N m/rad).
    pub angular_stiffness: f64,
    /// Rotational damping `B_r` (N m s/rad).
    pub angular_damping: f64,
}

impl Gains {
    /// The gains for `spec`, a tool of bounding radius `radius` (m) and a loop of
    /// period `dt` (s). Each bad number is named by its key.
    pub fn choose(spec: &CouplingSpec, radius: f64, dt: f64) -> Result<Gains, GainError> {
        let pos = |key: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(GainError {
                    key,
                    msg: format!("must be a positive finite number, got {v}"),
                })
            }
        };
        let d = &spec.device;
        let mass = pos("mass", spec.mass)?;
        let r = pos("tool bounding radius", radius)?;
        let inertia = pos("inertia", spec.inertia.unwrap_or(0.4 * mass * r * r))?;
        let zeta = spec.damping_ratio;
        if !(zeta.is_finite() && zeta >= 0.0) {
            return Err(GainError {
                key: "damping_ratio",
                msg: format!("must be a non-negative finite number, got {zeta}"),
            });
        }
        let t = pos("device.sample_period", d.sample_period.unwrap_or(dt))?;
        let k_max = pos("device.max_stiffness", d.max_stiffness)?;
        let f_max = pos("device.max_force", d.max_force)?;
        let b = pos("device.damping", d.damping.unwrap_or(0.5 * k_max * t))?;
        let rate = pos(
            "device.max_force_rate",
            d.max_force_rate.unwrap_or(f_max / (5.0 * t)),
        )?;
        let kr_max = pos(
            "device.max_angular_stiffness",
            d.max_angular_stiffness.unwrap_or(k_max * r * r),
        )?;
        if !(d.max_torque.is_finite() && d.max_torque >= 0.0) {
            return Err(GainError {
                key: "device.max_torque",
                msg: format!("must be a non-negative finite number, got {}", d.max_torque),
            });
        }
        // The rotational damping the declared rotational stiffness implies, scaled
        // by the declared translational one where `b` is given.
        let br = b * kr_max / k_max;
        let (k, bb) = split(k_max, b, t);
        let (kr, bbr) = split(kr_max, br, t);
        Ok(Gains {
            sample_period: t,
            device_damping: b,
            stiffness: k,
            damping: bb,
            world_damping: (2.0 * zeta * (k * mass).sqrt() - bb).max(0.0),
            angular_device_damping: br,
            angular_stiffness: kr,
            angular_damping: bbr,
            angular_world_damping: (2.0 * zeta * (kr * inertia).sqrt() - bbr).max(0.0),
            mass,
            inertia,
            max_force: f_max,
            max_force_rate: rate,
            max_torque: d.max_torque,
            max_stiffness: k_max,
            max_angular_stiffness: kr_max,
            damping_ratio: zeta,
        })
    }

    /// The gains a user tunes, as they are.
    pub fn tuning(&self) -> Tuning {
        Tuning {
            stiffness: self.stiffness,
            damping: self.damping,
            damping_ratio: self.damping_ratio,
            angular_stiffness: self.angular_stiffness,
            angular_damping: self.angular_damping,
        }
    }

    /// Whether `t` keeps the device's limits: each gain finite and non-negative, the
    /// stiffnesses within `K_max` and `K_max,r`, and Colgate's bound
    /// `b > K T / 2 + B` (and `b_r > K_r T / 2 + B_r`) strict. The error names the
    /// key and the numbers of the bound.
    pub fn check_tuning(&self, t: &Tuning) -> Result<(), GainError> {
        let nonneg = |key: &'static str, v: f64, max: f64| {
            if v.is_finite() && (0.0..=max).contains(&v) {
                Ok(())
            } else {
                Err(GainError {
                    key,
                    msg: format!("must be a finite number in [0, {max}], got {v}"),
                })
            }
        };
        nonneg("stiffness", t.stiffness, self.max_stiffness)?;
        nonneg("damping", t.damping, f64::INFINITY)?;
        nonneg("damping_ratio", t.damping_ratio, f64::INFINITY)?;
        nonneg(
            "angular_stiffness",
            t.angular_stiffness,
            self.max_angular_stiffness,
        )?;
        nonneg("angular_damping", t.angular_damping, f64::INFINITY)?;
        let tt = self.sample_period;
        let (b, used) = (self.device_damping, 0.5 * t.stiffness * tt + t.damping);
        if used >= b {
            return Err(GainError {
                key: "stiffness, damping",
                msg: format!(
                    "not passive: stiffness * T / 2 + damping = {:.6} N s/m must stay below the device's damping b = {b:.6} N s/m (Colgate; stiffness {} N/m, damping {} N s/m, T = {tt} s)",
                    used, t.stiffness, t.damping
                ),
            });
        }
        let (br, used_r) = (
            self.angular_device_damping,
            0.5 * t.angular_stiffness * tt + t.angular_damping,
        );
        if used_r >= br {
            return Err(GainError {
                key: "angular_stiffness, angular_damping",
                msg: format!(
                    "not passive: angular_stiffness * T / 2 + angular_damping = {used_r:.6e} N m s/rad must stay below the device's rotational damping b_r = {br:.6e} N m s/rad (Colgate; angular_stiffness {} N m/rad, angular_damping {} N m s/rad, T = {tt} s)",
                    t.angular_stiffness, t.angular_damping
                ),
            });
        }
        Ok(())
    }

    /// These gains with `t` in place of the tuned ones and the world damping chosen
    /// again for them (`B_w = max(0, 2 zeta sqrt(K m) - B)`, the same in rotation).
    /// Applies `t` as given: [`Gains::check_tuning`] says whether it keeps the
    /// device's limits.
    pub fn retuned(&self, t: &Tuning) -> Gains {
        let zeta = t.damping_ratio;
        Gains {
            stiffness: t.stiffness,
            damping: t.damping,
            damping_ratio: zeta,
            angular_stiffness: t.angular_stiffness,
            angular_damping: t.angular_damping,
            world_damping: (2.0 * zeta * (t.stiffness * self.mass).sqrt() - t.damping).max(0.0),
            angular_world_damping: (2.0 * zeta * (t.angular_stiffness * self.inertia).sqrt()
                - t.angular_damping)
                .max(0.0),
            ..*self
        }
    }

    /// The world damping `B_w` (N s/m): with the defaults (`K` = 500 N/m, 20 g,
    /// `zeta` 0.3) 1.77 N s/m, a drag of 0.03 N at 17 mm/s in free space.
    pub fn world_damping(&self) -> f64 {
        self.world_damping
    }

    /// Colgate's margin `b - K T / 2 - B` (N s/m): positive when passive.
    pub fn passivity_margin(&self) -> f64 {
        self.device_damping - 0.5 * self.stiffness * self.sample_period - self.damping
    }

    /// The same in rotation (N m s/rad).
    pub fn angular_passivity_margin(&self) -> f64 {
        self.angular_device_damping
            - 0.5 * self.angular_stiffness * self.sample_period
            - self.angular_damping
    }
}

/// `K = min(K_max, b / T)`, `B = (b - K T / 2) / 2`.
fn split(k_max: f64, b: f64, t: f64) -> (f64, f64) {
    let k = k_max.min(b / t);
    (k, 0.5 * (b - 0.5 * k * t))
}

/// What a coupling sends to the device after a tick.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct CouplingOutput {
    /// Force on the device, saturated (N, world axes).
    pub force: [f64; 3],
    /// Torque on the device about its origin, saturated (N m).
    pub torque: [f64; 3],
    /// The spring-damper's force before saturation (N).
    pub raw_force: [f64; 3],
    /// The spring-damper's torque before saturation (N m).
    pub raw_torque: [f64; 3],
    /// Simulated tool minus device position (m).
    pub offset: [f64; 3],
    /// Angle between the simulated tool and the device (rad).
    pub angle: f64,
    /// Whether a force or rate limit cut the output this tick.
    pub saturated: bool,
}

/// One tool's coupling: the simulated tool's rigid-body state and the device's.
#[derive(Debug, Clone)]
pub struct Coupling {
    /// The gains.
    pub gains: Gains,
    /// The last output.
    pub output: CouplingOutput,
    /// Ticks whose output was saturated.
    pub saturated_ticks: u64,
    device: Isometry3<f64>,
    device_vel: Vec3,
    device_omega: Vec3,
    ticks_since_pose: u32,
    has_device: bool,
    pose: Isometry3<f64>,
    vel: Vec3,
    omega: Vec3,
}

impl Coupling {
    /// A coupling with `gains`, its tool not yet placed.
    pub fn new(gains: Gains) -> Coupling {
        Coupling {
            gains,
            output: CouplingOutput::default(),
            saturated_ticks: 0,
            device: Isometry3::identity(),
            device_vel: Vec3::zeros(),
            device_omega: Vec3::zeros(),
            ticks_since_pose: 0,
            has_device: false,
            pose: Isometry3::identity(),
            vel: Vec3::zeros(),
            omega: Vec3::zeros(),
        }
    }

    /// The simulated tool's pose.
    pub fn tool_pose(&self) -> &Isometry3<f64> {
        &self.pose
    }

    /// The device's last pose.
    pub fn device_pose(&self) -> &Isometry3<f64> {
        &self.device
    }

    /// The simulated tool's linear and angular velocity.
    pub fn tool_velocity(&self) -> (Vec3, Vec3) {
        (self.vel, self.omega)
    }

    /// The device's estimated linear and angular velocity.
    pub fn device_velocity(&self) -> (Vec3, Vec3) {
        (self.device_vel, self.device_omega)
    }

    /// A new device pose (validated). The first after [`Coupling::release`] puts the
    /// simulated tool there at rest; later ones update the device's velocity, the
    /// backward difference over the `dt`-long ticks since the previous pose.
    pub fn set_device(&mut self, pose: Isometry3<f64>, dt: f64) {
        if !self.has_device {
            self.pose = pose;
            self.vel = Vec3::zeros();
            self.omega = Vec3::zeros();
            self.device_vel = Vec3::zeros();
            self.device_omega = Vec3::zeros();
            self.output = CouplingOutput::default();
            self.has_device = true;
        } else {
            let span = self.ticks_since_pose.max(1) as f64 * dt;
            self.device_vel = (pose.translation.vector - self.device.translation.vector) / span;
            self.device_omega =
                (pose.rotation * self.device.rotation.inverse()).scaled_axis() / span;
        }
        self.device = pose;
        self.ticks_since_pose = 0;
    }

    /// The device went away (the tool is retracted): the next pose starts afresh.
    pub fn release(&mut self) {
        self.has_device = false;
        self.output = CouplingOutput::default();
    }

    /// Whether a device pose is held.
    pub fn has_device(&self) -> bool {
        self.has_device
    }

    /// Moves the simulated tool over a tick of `h` under the coupling and the
    /// tissue's force `fc` and torque `tc` on it (about its origin) from the last
    /// step; returns its new pose, for the tissue's step.
    pub fn advance(&mut self, h: f64, fc: Vec3, tc: Vec3) -> Isometry3<f64> {
        let g = &self.gains;
        let x = self.pose.translation.vector;
        let xd = self.device.translation.vector;
        self.vel = (self.vel * g.mass
            + (g.stiffness * (xd - x) + g.damping * self.device_vel + fc) * h)
            / (g.mass + h * (g.damping + g.world_damping) + h * h * g.stiffness);
        let theta = (self.device.rotation * self.pose.rotation.inverse()).scaled_axis();
        self.omega = (self.omega * g.inertia
            + (g.angular_stiffness * theta + g.angular_damping * self.device_omega + tc) * h)
            / (g.inertia
                + h * (g.angular_damping + g.angular_world_damping)
                + h * h * g.angular_stiffness);
        let rot = UnitQuaternion::from_scaled_axis(self.omega * h) * self.pose.rotation;
        self.pose = Isometry3::from_parts(Translation3::from(x + self.vel * h), rot);
        self.ticks_since_pose = self.ticks_since_pose.saturating_add(1);
        self.pose
    }

    /// The force and torque for the device after a tick of `h`: the spring-damper's,
    /// saturated in magnitude and rate. Returns the output it stores.
    pub fn render(&mut self, h: f64) -> CouplingOutput {
        let g = self.gains;
        let offset = self.pose.translation.vector - self.device.translation.vector;
        let theta = (self.device.rotation * self.pose.rotation.inverse()).scaled_axis();
        let f = g.stiffness * offset + g.damping * (self.vel - self.device_vel);
        let tq =
            -g.angular_stiffness * theta + g.angular_damping * (self.omega - self.device_omega);
        let rate_t = g.max_force_rate * g.max_torque / g.max_force;
        let (fs, cut_f) = saturate(
            f,
            Vec3::from(self.output.force),
            g.max_force,
            g.max_force_rate * h,
        );
        let (ts, cut_t) = saturate(tq, Vec3::from(self.output.torque), g.max_torque, rate_t * h);
        let saturated = cut_f || (cut_t && g.max_torque > 0.0);
        self.saturated_ticks += saturated as u64;
        self.output = CouplingOutput {
            force: fs.into(),
            torque: ts.into(),
            raw_force: f.into(),
            raw_torque: tq.into(),
            offset: offset.into(),
            angle: theta.norm(),
            saturated,
        };
        self.output
    }
}

/// `v` limited to `max` in magnitude, then to `step` from `prev`; and whether
/// either limit cut it.
fn saturate(v: Vec3, prev: Vec3, max: f64, step: f64) -> (Vec3, bool) {
    let mut out = v;
    let mut cut = false;
    let n = out.norm();
    if n > max {
        out *= if n > 0.0 { max / n } else { 0.0 };
        cut = true;
    }
    let d = out - prev;
    let dn = d.norm();
    if dn > step {
        out = prev + d * (step / dn);
        cut = true;
    }
    (out, cut)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn saturation_limits_magnitude_then_rate() {
        let (v, cut) = saturate(Vec3::new(10.0, 0.0, 0.0), Vec3::zeros(), 3.0, 1.0);
        assert!(cut);
        assert!((v - Vec3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
        let (v, cut) = saturate(Vec3::new(0.5, 0.0, 0.0), Vec3::new(0.4, 0.0, 0.0), 3.0, 1.0);
        assert!(!cut && v == Vec3::new(0.5, 0.0, 0.0));
        let (v, cut) = saturate(Vec3::zeros(), Vec3::zeros(), 0.0, 0.0);
        assert!(!cut && v == Vec3::zeros());
    }

    #[test]
    fn the_chosen_gains_are_their_own_tuning_and_keep_the_bound() {
        let g = Gains::choose(&CouplingSpec::default(), 0.008, 1e-3).unwrap();
        // Retuned to what they are: the same gains, bit for bit.
        assert_eq!(g.retuned(&g.tuning()), g);
        g.check_tuning(&g.tuning()).unwrap();
        // Defaults: b = K_max T / 2 = 0.5 N s/m, K = 500 N/m, B = 0.125 N s/m. The
        // device's K_max with that B breaks Colgate's bound: refused, with numbers.
        let t = Tuning {
            stiffness: 1000.0,
            ..g.tuning()
        };
        let e = g.check_tuning(&t).unwrap_err();
        assert_eq!(e.key, "stiffness, damping");
        assert!(
            e.msg.contains("not passive") && e.msg.contains("b = 0.500000"),
            "{e}"
        );
        // Without the damping it is passive (0.5 K_max T = b exactly is not: strict).
        let t0 = Tuning { damping: 0.0, ..t };
        assert!(g.check_tuning(&t0).is_err());
        let t1 = Tuning {
            stiffness: 900.0,
            damping: 0.0,
            ..t
        };
        g.check_tuning(&t1).unwrap();
        // Above K_max: refused whatever the damping.
        let e = g
            .check_tuning(&Tuning {
                stiffness: 1000.5,
                damping: 0.0,
                ..t
            })
            .unwrap_err();
        assert_eq!(e.key, "stiffness");
        // The world damping follows: 2 zeta sqrt(K m) - B.
        let r = g.retuned(&t1);
        assert_eq!(r.world_damping, 2.0 * 0.3 * (900.0f64 * 0.02).sqrt());
        assert!(r.passivity_margin() > 0.0);
    }
}
