//! `palpate bench haptic`: a simulated hand on a simulated device presses, slides
//! and releases box_rig's ball on the block, through direct rendering and through
//! the virtual coupling ([`crate::haptic::coupling`]), with 0 to 5 ms of delay,
//! three grips on the default device and the normal grip on two devices with less
//! physical damping (`haptic.csv`, `haptic_map.svg`/`.png`, `haptic_force.svg`/`.png`).
//!
//! ## The hand and the device
//! The device's handle and the hand holding it are one mass `m` (0.2 kg) with the
//! device's physical damping `b` (0.5 N s/m: Colgate's `K_max T / 2` of the device
//! the scene declares, 1 N/mm at 1 ms), pulled toward the hand's intended path
//! `x_h(t)` by the grip, a spring-damper `K_g`, `B_g`:
//!
//! ```text
//! m dv/dt = K_g (x_h - x) + B_g (v_h - v) - b v + F
//! ```
//!
//! integrated with 20 substeps per sample (semi-implicit Euler). `F` is the force
//! the device's motor applies: the simulator's answer to a pose, held from the time
//! it arrives (`delay` after the pose was sampled) until the next one arrives, and
//! cut to the device's 3.3 N. The device samples its position every `T` = 1 ms (the
//! simulator's tick), through an encoder of 0.055 mm resolution.
//!
//! The path `x_h`: 0.2 s above the block, down 5 mm (3 mm into it) in 0.4 s, 10 mm
//! across in 0.6 s, held 0.2 s, up in 0.4 s, 0.2 s above.
//!
//! ## What is reported per run
//! - **Energy injected** (passivity): the device's work on the hand, its motor's
//!   force and its own damping, `W(t) = int (F - b v) . v dt`. A passive device and
//!   virtual environment can only give back what they were given, so `W(t) <= 0` at
//!   every `t`; the largest `W(t)` is the energy the rendering made up (a passivity
//!   observer after Hannaford and Ryu 2002). The sampled and held force alone
//!   (zero-order hold) gains about `K T / 2 int |v|^2 dt` on a spring `K`, and a
//!   delay `d` about `K d int |v|^2 dt` more; the damping `b` takes
//!   `b int |v|^2 dt`: Colgate's bound in energy terms.
//! - **Force error**: the RMS over the run of the difference between the force sent
//!   and the force of a converged simulation (the same scene with 8 substeps and
//!   twice the constraint iterations, direct rendering) along the device's true
//!   path, over the latter's largest force.
//! - **Oscillation**: the RMS of the force's spectrum above 30 Hz (a discrete
//!   Fourier transform of `F_z` over the run; Parseval), and as a share of the mean
//!   force in contact.
//! - **Maximum force**.
//!
//! A run is *stable* when it injects at most 10 uJ (the encoder's quantisation alone
//! makes a few uJ) and its oscillation above 30 Hz is below 10 % of its mean contact
//! force; otherwise it is marked by what failed.

use super::plot::{heatmap, lines, Series};
use super::table::Table;
use crate::msgs::{Header, Point, Pose, PoseStamped, Quaternion, Time};
use crate::scene;
use crate::session::{Event, Session};
use nalgebra::Vector3;
use plotters::style::RGBColor;
use std::collections::VecDeque;
use std::path::Path;

type Vec3 = Vector3<f64>;

/// How the device is sent its force.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The pose moves the tool; the device feels the tissue's force.
    Direct,
    /// The virtual coupling.
    Coupled,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Direct => "direct",
            Mode::Coupled => "coupling",
        }
    }
}

/// The hand's grip on the device.
#[derive(Debug, Clone, Copy)]
pub struct Grip {
    /// Name.
    pub name: &'static str,
    /// Stiffness `K_g` (N/m).
    pub stiffness: f64,
    /// Damping `B_g` (N s/m).
    pub damping: f64,
}

/// The grips of the map: a loose, a normal and a firm hold.
pub const GRIPS: [Grip; 3] = [
    Grip {
        name: "loose",
        stiffness: 150.0,
        damping: 0.5,
    },
    Grip {
        name: "normal",
        stiffness: 500.0,
        damping: 3.0,
    },
    Grip {
        name: "firm",
        stiffness: 2000.0,
        damping: 10.0,
    },
];

/// The less damped devices of the map (N s/m): by Colgate's bound with a delay
/// `d`, `b > K (T / 2 + d)`, they render stably only softer contacts.
pub const DAMPINGS: [f64; 2] = [0.1, 0.02];

/// The simulated device (see the module docs).
#[derive(Debug, Clone, Copy)]
pub struct Device {
    /// Hand and handle mass (kg).
    pub mass: f64,
    /// Physical damping (N s/m).
    pub damping: f64,
    /// Encoder resolution (m).
    pub quantum: f64,
    /// Largest force (N).
    pub max_force: f64,
    /// Substeps of the device's dynamics per sample.
    pub substeps: u32,
}

impl Default for Device {
    fn default() -> Self {
        Device {
            mass: 0.2,
            damping: 0.5,
            quantum: 5.5e-5,
            max_force: 3.3,
            substeps: 20,
        }
    }
}

/// One row of `haptic.csv`.
#[derive(Debug, Clone)]
pub struct HapticRow {
    /// Rendering.
    pub mode: &'static str,
    /// Grip.
    pub grip: &'static str,
    /// The device's physical damping `b` (N s/m).
    pub device_damping: f64,
    /// Delay from the pose's sample to its force (s).
    pub delay: f64,
    /// Largest `W(t)`: energy made up by the rendering (J).
    pub injected: f64,
    /// `W` at the end (J; negative: dissipated).
    pub final_work: f64,
    /// RMS force error against the converged simulation over its largest force
    /// (NaN where not run).
    pub force_error: f64,
    /// RMS of the force above 30 Hz (N).
    pub hf_rms: f64,
    /// Mean force magnitude while in contact (N).
    pub mean_contact_force: f64,
    /// Largest force sent (N).
    pub max_force: f64,
    /// Stable by the module's criterion.
    pub stable: bool,
}

/// The hand's intended position at `t` (s), and its velocity.
fn path(t: f64) -> (Vec3, Vec3) {
    let (x0, z0, z1, dx) = (0.015, 0.030, 0.025, 0.010);
    let ramp = |t: f64, a: f64, d: f64| ((t - a) / d).clamp(0.0, 1.0);
    let x = x0 + dx * ramp(t, 0.6, 0.6);
    let z = z0 + (z1 - z0) * ramp(t, 0.2, 0.4) - (z1 - z0) * ramp(t, 1.4, 0.4);
    let vx = if (0.6..1.2).contains(&t) {
        dx / 0.6
    } else {
        0.0
    };
    let vz = if (0.2..0.6).contains(&t) {
        (z1 - z0) / 0.4
    } else if (1.4..1.8).contains(&t) {
        -(z1 - z0) / 0.4
    } else {
        0.0
    };
    (Vec3::new(x, 0.02, z), Vec3::new(vx, 0.0, vz))
}

/// Length of the press-slide-release (s).
pub const SECONDS: f64 = 2.0;

fn pose_msg(x: &Vec3, t: f64) -> PoseStamped {
    PoseStamped {
        header: Header {
            stamp: Time::from_secs(t),
            frame_id: "device".into(),
        },
        pose: Pose {
            position: Point {
                x: x.x,
                y: x.y,
                z: x.z,
            },
            orientation: Quaternion::default(),
        },
    }
}

/// What one run leaves: per sample, the device's true position and the force sent.
struct Trace {
    x: Vec<Vec3>,
    f: Vec<Vec3>,
    injected: f64,
    final_work: f64,
}

fn session(root: &Path, mode: Mode, extra: &[String]) -> anyhow::Result<Session> {
    let mut o = vec![format!(
        "tools[0].coupling.enabled={}",
        mode == Mode::Coupled
    )];
    o.extend_from_slice(extra);
    let sc = scene::load_with(root.join("launch_configs/scenes/box_rig.yaml"), &o)?;
    Ok(Session::new(sc))
}

/// One press-slide-release through `s` with the hand `grip` on `dev`, forces
/// arriving `delay` after their pose's sample.
fn run(mut s: Session, dev: &Device, grip: Grip, delay: f64) -> Trace {
    let dt = s.sc.sim.params.dt;
    let n = (SECONDS / dt).round() as usize;
    let h = dt / dev.substeps as f64;
    let (mut x, _) = path(0.0);
    let mut v = Vec3::zeros();
    let mut queue: VecDeque<(f64, Vec3)> = VecDeque::new();
    let mut applied = Vec3::zeros();
    let (mut work, mut injected) = (0.0f64, 0.0f64);
    let mut tr = Trace {
        x: Vec::with_capacity(n),
        f: Vec::with_capacity(n),
        injected: 0.0,
        final_work: 0.0,
    };
    let q = dev.quantum;
    for i in 0..n {
        let t = i as f64 * dt;
        let measured = x.map(|c| (c / q).round() * q);
        s.apply(&Event::Pose(0, pose_msg(&measured, t)));
        s.step();
        let w = s.wrench(0).wrench.force;
        let f = Vec3::new(w.x, w.y, w.z);
        tr.x.push(x);
        tr.f.push(f);
        queue.push_back((t + delay, f));
        for k in 0..dev.substeps {
            let tau = t + k as f64 * h;
            while queue.front().is_some_and(|(at, _)| *at <= tau + 1e-12) {
                applied = queue.pop_front().map(|(_, f)| f).unwrap_or(applied);
            }
            let fa = if applied.norm() > dev.max_force {
                applied * (dev.max_force / applied.norm())
            } else {
                applied
            };
            let (xh, vh) = path(tau);
            let acc = (grip.stiffness * (xh - x) + grip.damping * (vh - v) - dev.damping * v + fa)
                / dev.mass;
            v += acc * h;
            x += v * h;
            // What the device does to the hand: its motor's force and its own
            // damping (Colgate's `b`, the dissipation the bound counts on).
            work += (fa - dev.damping * v).dot(&v) * h;
            injected = injected.max(work);
        }
    }
    tr.injected = injected;
    tr.final_work = work;
    tr
}

/// The converged simulation's force along `path` (direct rendering, 8 substeps,
/// twice the iterations).
fn reference(root: &Path, path: &[Vec3]) -> anyhow::Result<Vec<Vec3>> {
    let o = [
        "solver.substeps=8".to_string(),
        "constraints.iterations=8".to_string(),
    ];
    let mut s = session(root, Mode::Direct, &o)?;
    let dt = s.sc.sim.params.dt;
    let mut out = Vec::with_capacity(path.len());
    for (i, x) in path.iter().enumerate() {
        s.apply(&Event::Pose(0, pose_msg(x, i as f64 * dt)));
        s.step();
        let w = s.wrench(0).wrench.force;
        out.push(Vec3::new(w.x, w.y, w.z));
    }
    Ok(out)
}

/// RMS of the part of `y` (sampled every `dt`) above `cut` Hz: a plain DFT, mean
/// removed, by Parseval `rms^2 = 2 sum_{cut < f_k < f_s/2} |Y_k|^2 / N^2`.
pub fn rms_above(y: &[f64], dt: f64, cut: f64) -> f64 {
    let n = y.len();
    if n < 4 {
        return 0.0;
    }
    let mean = y.iter().sum::<f64>() / n as f64;
    let k0 = (cut * n as f64 * dt).ceil() as usize;
    let mut p = 0.0;
    for k in k0.max(1)..n.div_ceil(2) {
        let w = -2.0 * std::f64::consts::PI * k as f64 / n as f64;
        let (mut re, mut im) = (0.0, 0.0);
        for (j, v) in y.iter().enumerate() {
            let a = w * j as f64;
            re += (v - mean) * a.cos();
            im += (v - mean) * a.sin();
        }
        p += re * re + im * im;
    }
    (2.0 * p).sqrt() / n as f64
}

/// The runs: both renderings, every grip, delays 0 to 5 ms (`quick`: the normal
/// grip at 0 and 2 ms); the force error for the normal grip.
pub fn run_all(
    root: &Path,
    out: &Path,
    quick: bool,
    progress: &indicatif::ProgressBar,
) -> anyhow::Result<Vec<HapticRow>> {
    let dev = Device::default();
    let delays: Vec<f64> = if quick {
        vec![0.0, 0.002]
    } else {
        (0..=5).map(|d| d as f64 * 1e-3).collect()
    };
    // Each grip on the default device (b = 0.5 N s/m), and the normal grip on
    // devices with less physical damping (the coupling is told each device's `b`).
    let cases: Vec<(Grip, f64)> = if quick {
        vec![(GRIPS[1], 0.5)]
    } else {
        let mut c: Vec<(Grip, f64)> = GRIPS.iter().map(|g| (*g, 0.5)).collect();
        c.extend(DAMPINGS.iter().map(|b| (GRIPS[1], *b)));
        c
    };
    let mut rows = Vec::new();
    let mut traces: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for mode in [Mode::Direct, Mode::Coupled] {
        for (grip, b) in &cases {
            for &delay in &delays {
                let e = [format!("tools[0].coupling.device.damping={b}")];
                let s = session(root, mode, &e)?;
                let dev = Device { damping: *b, ..dev };
                let dt = s.sc.sim.params.dt;
                let tr = run(s, &dev, *grip, delay);
                let fz: Vec<f64> = tr.f.iter().map(|f| f.z).collect();
                let hf = rms_above(&fz, dt, 30.0);
                let contact: Vec<f64> =
                    tr.f.iter()
                        .map(|f| f.norm())
                        .filter(|f| *f > 1e-3)
                        .collect();
                let mean_c = if contact.is_empty() {
                    0.0
                } else {
                    contact.iter().sum::<f64>() / contact.len() as f64
                };
                let max_force = tr.f.iter().map(|f| f.norm()).fold(0.0, f64::max);
                let force_error = if grip.name == "normal" {
                    let r = reference(root, &tr.x)?;
                    let peak = r.iter().map(|f| f.norm()).fold(0.0, f64::max).max(1e-9);
                    let ms =
                        tr.f.iter()
                            .zip(&r)
                            .map(|(a, b)| (a - b).norm_squared())
                            .sum::<f64>()
                            / r.len() as f64;
                    if delay == 0.0 && *b == 0.5 {
                        traces.push((
                            format!("{} (0 ms)", mode.name()),
                            fz.iter()
                                .enumerate()
                                .map(|(i, f)| (i as f64 * dt, *f))
                                .collect(),
                        ));
                        if mode == Mode::Direct {
                            traces.push((
                                "converged simulation".into(),
                                r.iter()
                                    .enumerate()
                                    .map(|(i, f)| (i as f64 * dt, f.z))
                                    .collect(),
                            ));
                        }
                    }
                    ms.sqrt() / peak
                } else {
                    f64::NAN
                };
                let stable = tr.injected <= 1e-5 && hf < 0.1 * mean_c && max_force.is_finite();
                rows.push(HapticRow {
                    mode: mode.name(),
                    grip: grip.name,
                    device_damping: *b,
                    delay,
                    injected: tr.injected,
                    final_work: tr.final_work,
                    force_error,
                    hf_rms: hf,
                    mean_contact_force: mean_c,
                    max_force,
                    stable,
                });
                progress.inc(1);
            }
        }
    }
    let mut w = Table::create(
        &out.join("haptic.csv"),
        "mode,grip,device_damping_Ns_per_m,delay_ms,injected_uJ,final_work_mJ,force_error,hf_rms_N,mean_contact_force_N,max_force_N,stable",
    )?;
    for r in &rows {
        w.row([
            r.mode.to_string(),
            r.grip.to_string(),
            r.device_damping.to_string(),
            (r.delay * 1e3).to_string(),
            format!("{:.3}", r.injected * 1e6),
            format!("{:.4}", r.final_work * 1e3),
            format!("{:.4}", r.force_error),
            format!("{:.5}", r.hf_rms),
            format!("{:.4}", r.mean_contact_force),
            format!("{:.4}", r.max_force),
            r.stable.to_string(),
        ])?;
    }
    w.finish()?;
    // The map: a row per rendering and grip, a column per delay.
    let col_labels: Vec<String> = delays
        .iter()
        .map(|d| format!("{:.0} ms", d * 1e3))
        .collect();
    // Rows were run in that order: rendering, grip, then delay.
    let mut row_labels = Vec::new();
    for mode in [Mode::Direct, Mode::Coupled] {
        for (grip, b) in &cases {
            row_labels.push(format!(
                "{}, {} grip, b = {b} N s/m",
                mode.name(),
                grip.name
            ));
        }
    }
    let cells: Vec<Vec<usize>> = rows
        .chunks(delays.len())
        .map(|chunk| {
            chunk
                .iter()
                .map(
                    |r| match (r.injected > 1e-5, r.hf_rms >= 0.1 * r.mean_contact_force) {
                        (false, false) => 0,
                        (false, true) => 1,
                        (true, false) => 2,
                        (true, true) => 3,
                    },
                )
                .collect()
        })
        .collect();
    heatmap(
        &out.join("haptic_map"),
        "press-slide-release on box_rig: where the rendering is stable",
        "delay from pose to force",
        "rendering, grip",
        &col_labels,
        &row_labels,
        &cells,
        &[
            ("stable", RGBColor(44, 160, 44)),
            ("oscillates (>30 Hz)", RGBColor(255, 187, 120)),
            ("injects energy", RGBColor(214, 39, 40)),
            ("both", RGBColor(120, 20, 20)),
        ],
    )?;
    let series: Vec<Series> = traces
        .into_iter()
        .map(|(name, points)| Series { name, points })
        .collect();
    lines(
        &out.join("haptic_force"),
        "force sent to the device (normal grip, no delay)",
        "time (s)",
        "F_z (N)",
        &series,
    )?;
    Ok(rows)
}

/// Runs of [`run_all`].
pub fn count(quick: bool) -> usize {
    if quick {
        4
    } else {
        2 * (GRIPS.len() + DAMPINGS.len()) * 6
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rms_above_finds_a_tone_and_ignores_a_slow_one() {
        let dt = 1e-3;
        let y: Vec<f64> = (0..1000)
            .map(|i| {
                let t = i as f64 * dt;
                (2.0 * std::f64::consts::PI * 5.0 * t).sin()
                    + 0.1 * (2.0 * std::f64::consts::PI * 100.0 * t).sin()
            })
            .collect();
        let r = rms_above(&y, dt, 30.0);
        assert!((r - 0.1 / 2f64.sqrt()).abs() < 1e-6, "{r}");
    }
}
