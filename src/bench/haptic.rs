//! `palpate bench haptic`: a simulated hand on a simulated device presses, slides
//! and releases a ball probe on a bundled scene ([`STAGES`]: box_rig's block, and
//! organ_probe's organ meshed from a label map), through direct rendering and
//! through the virtual coupling ([`crate::haptic::coupling`]), with 0 to 5 ms of
//! delay, for a device sampled at 1 kHz (answered by the loop, a force per step)
//! and at 4 kHz (answered by the haptic thread's local model between steps,
//! [`crate::haptic::local`]); on the block three grips on the default device and the
//! normal grip on two devices with less physical damping, on the organ the normal
//! grip on the three devices (`haptic.csv`, `haptic_map.svg`/`.png` and
//! `haptic_map_organ.svg`/`.png`, `haptic_force.svg`/`.png`).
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
//! cut to the device's 3.3 N. The device samples its position every `T` (1 ms, the
//! simulator's tick, or 0.25 ms), through an encoder of 0.055 mm resolution, and
//! declares `T` to the coupling (whose gains follow from it).
//!
//! **At 1 kHz** each sample is a pose the loop takes at its tick: the session steps
//! with it and the answer is the step's force (`serve` without `--haptic-rate`).
//! **At 4 kHz** (`serve --haptic-rate 4000`) each sample is answered at once from
//! the local model the last step left (its age `tau` since that step), as the
//! haptic thread does; every fourth sample is also the pose the next step takes,
//! after it has been answered from the model before (the thread answers a pose as
//! it arrives, before the loop's tick that takes it).
//!
//! The path `x_h`: 0.2 s 2 mm above the point where the ball touches the surface,
//! down 5 mm (3 mm into it) in 0.4 s, across (10 mm along x on the block, 8 mm
//! along y on the organ's ridge) in 0.6 s, held 0.2 s, up in 0.4 s, 0.2 s above.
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
use crate::haptic::local::{Answerer, LOCAL_K_MAX};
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
    /// The stage's scene.
    pub scene: &'static str,
    /// The device's sample rate (Hz).
    pub rate_hz: f64,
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

/// A bundled scene of the map and where on it the hand presses.
#[derive(Debug, Clone, Copy)]
pub struct Stage {
    /// Name (the scene's).
    pub name: &'static str,
    /// The scene file, from the checkout's root.
    pub scene: &'static str,
    /// Where the ball's centre touches the undeformed surface (m).
    pub touch: [f64; 3],
    /// Where the hand slides from there (m).
    pub slide: [f64; 3],
    /// The converged reference's substeps and constraint iterations (twice the
    /// scene's, or more).
    pub reference: (u32, u32),
    /// Every grip on the default device (else the normal grip only), besides the
    /// normal grip on the less damped [`DAMPINGS`].
    pub every_grip: bool,
    /// The delays of the map (ms).
    pub delays_ms: &'static [u32],
    /// The delays of `--quick` (ms).
    pub quick_delays_ms: &'static [u32],
    /// The map's file stem.
    pub map: &'static str,
    /// Whether `haptic_force` plots this stage's force (normal grip, no delay).
    pub force_plot: bool,
}

/// The block of box_rig (4 mm cells, 5 kPa) and the organ of organ_probe (label 6
/// of the frog, 8,244 tetrahedra, 5.2 kPa, friction), each pressed 3 mm; on the
/// organ along the ridge of its top (where the ball touches at 56.4 to 56.8 mm
/// over the 8 mm, from the mesh's nodes).
pub const STAGES: [Stage; 2] = [
    Stage {
        name: "box_rig",
        scene: "launch_configs/scenes/box_rig.yaml",
        touch: [0.015, 0.02, 0.028],
        slide: [0.010, 0.0, 0.0],
        reference: (8, 8),
        every_grip: true,
        delays_ms: &[0, 1, 2, 3, 4, 5],
        quick_delays_ms: &[0, 2],
        map: "haptic_map",
        force_plot: true,
    },
    Stage {
        name: "organ_probe",
        scene: "launch_configs/scenes/organ_probe.yaml",
        touch: [-0.008, -0.004, 0.0565],
        slide: [0.0, 0.008, 0.0],
        reference: (16, 16),
        every_grip: false,
        delays_ms: &[0, 2, 5],
        quick_delays_ms: &[0],
        map: "haptic_map_organ",
        force_plot: false,
    },
];

/// The hand's intended position at `t` (s) on `stage`, and its velocity.
fn path(stage: &Stage, t: f64) -> (Vec3, Vec3) {
    let (touch, slide) = (Vec3::from(stage.touch), Vec3::from(stage.slide));
    let (z0, z1) = (0.002, -0.003);
    let ramp = |t: f64, a: f64, d: f64| ((t - a) / d).clamp(0.0, 1.0);
    let z = z0 + (z1 - z0) * ramp(t, 0.2, 0.4) - (z1 - z0) * ramp(t, 1.4, 0.4);
    let x = touch + slide * ramp(t, 0.6, 0.6) + Vec3::z() * z;
    let vs = if (0.6..1.2).contains(&t) {
        slide / 0.6
    } else {
        Vec3::zeros()
    };
    let vz = if (0.2..0.6).contains(&t) {
        (z1 - z0) / 0.4
    } else if (1.4..1.8).contains(&t) {
        -(z1 - z0) / 0.4
    } else {
        0.0
    };
    (x, vs + Vec3::z() * vz)
}

/// Device sample rates of the map, as multiples of the loop's 1 kHz: 1 (the loop
/// answers) and 4 (the haptic thread answers).
pub const RATES: [u32; 2] = [1, 4];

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

/// `stage`'s scene for the bench: its tool streamed (a scripted trajectory
/// removed), coupled or not, the coupling told the device's damping `b` and sample
/// period; with `reference`, the converged settings.
fn session(
    root: &Path,
    stage: &Stage,
    mode: Mode,
    b: f64,
    period: f64,
    reference: bool,
) -> anyhow::Result<Session> {
    use serde_yaml_ng::Value;
    let path = root.join(stage.scene);
    let text = std::fs::read_to_string(&path)
        .map_err(|e| anyhow::anyhow!("reading {}: {e}", path.display()))?;
    let mut v: Value = serde_yaml_ng::from_str(&text)?;
    let tool = v
        .get_mut("tools")
        .and_then(|t| t.get_mut(0))
        .ok_or_else(|| anyhow::anyhow!("{}: no tools[0]", path.display()))?;
    if let Some(m) = tool.as_mapping_mut() {
        m.remove("trajectory");
    }
    let put = |v: &mut Value, keys: &[&str], x: Value| {
        set(v, keys, x).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    };
    let device = |k: &'static str| ["coupling", "device", k];
    put(
        tool,
        &["coupling", "enabled"],
        Value::Bool(mode == Mode::Coupled),
    )?;
    put(tool, &["coupling", "mass"], 0.02.into())?;
    put(tool, &device("max_stiffness"), 1000.0.into())?;
    put(tool, &device("max_force"), 3.3.into())?;
    put(tool, &device("damping"), b.into())?;
    put(tool, &device("sample_period"), period.into())?;
    if reference {
        put(&mut v, &["solver", "substeps"], stage.reference.0.into())?;
        put(
            &mut v,
            &["constraints", "iterations"],
            stage.reference.1.into(),
        )?;
    }
    let text = serde_yaml_ng::to_string(&v)?;
    let base = path.parent().unwrap_or(Path::new("."));
    let sc = scene::from_str(&text, &path.display().to_string(), base)?;
    Ok(Session::new(sc))
}

/// Sets `keys` under `v` to `x`, making the mappings on the way that are missing;
/// an error names the key that holds something else than a mapping.
fn set(v: &mut serde_yaml_ng::Value, keys: &[&str], x: serde_yaml_ng::Value) -> anyhow::Result<()> {
    use serde_yaml_ng::{Mapping, Value};
    let (last, up) = keys.split_last().ok_or_else(|| anyhow::anyhow!("no key"))?;
    let mut at = v;
    let name = |ks: &[&str]| match ks {
        [] => "the top level".to_string(),
        _ => ks.join("."),
    };
    for (i, k) in up.iter().enumerate() {
        let m = at
            .as_mapping_mut()
            .ok_or_else(|| anyhow::anyhow!("{}: not a mapping", name(&keys[..i])))?;
        at = m
            .entry(Value::from(*k))
            .or_insert_with(|| Value::Mapping(Mapping::new()));
    }
    at.as_mapping_mut()
        .ok_or_else(|| anyhow::anyhow!("{}: not a mapping", name(up)))?
        .insert(Value::from(*last), x);
    Ok(())
}

/// One press-slide-release on `stage` through `s` with the hand `grip` on `dev`,
/// sampled `rate` times a step (module docs), forces arriving `delay` after their
/// pose's sample.
fn run(mut s: Session, stage: &Stage, dev: &Device, grip: Grip, delay: f64, rate: u32) -> Trace {
    let dt = s.sc.sim.params.dt;
    let period = dt / rate as f64;
    let n = (SECONDS / dt).round() as usize * rate as usize;
    let substeps = (dev.substeps / rate).max(1);
    let h = period / substeps as f64;
    let (mut x, _) = path(stage, 0.0);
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
    // The haptic thread's state (rate > 1): the last step's model and its time.
    let mut answerer = Answerer::default();
    let (mut model, mut made) = (s.local_model(0, LOCAL_K_MAX), 0.0);
    let q = dev.quantum;
    for i in 0..n {
        let t = i as f64 * period;
        let measured = x.map(|c| (c / q).round() * q);
        let msg = pose_msg(&measured, t);
        let f = if rate == 1 {
            s.apply(&Event::Pose(0, msg));
            s.step();
            let w = s.wrench(0).wrench.force;
            Vec3::new(w.x, w.y, w.z)
        } else {
            let a = answerer.answer(&model, s.tick, t - made, &msg, "probe");
            if i % rate as usize == 0 {
                s.apply(&Event::Pose(0, msg));
                s.step();
                (model, made) = (s.local_model(0, LOCAL_K_MAX), t);
            }
            let w = a.wrench.force;
            Vec3::new(w.x, w.y, w.z)
        };
        tr.x.push(x);
        tr.f.push(f);
        queue.push_back((t + delay, f));
        for k in 0..substeps {
            let tau = t + k as f64 * h;
            while queue.front().is_some_and(|(at, _)| *at <= tau + 1e-12) {
                applied = queue.pop_front().map(|(_, f)| f).unwrap_or(applied);
            }
            let fa = if applied.norm() > dev.max_force {
                applied * (dev.max_force / applied.norm())
            } else {
                applied
            };
            let (xh, vh) = path(stage, tau);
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

/// The converged simulation's force along `path` (sampled every step; direct
/// rendering, the stage's reference substeps and iterations).
fn reference(root: &Path, stage: &Stage, path: &[Vec3]) -> anyhow::Result<Vec<Vec3>> {
    let mut s = session(root, stage, Mode::Direct, 0.5, 1e-3, true)?;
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
        // The twiddle e^{i w j} by a rotation a sample, set exactly every 256.
        let (sr, si) = (w.cos(), w.sin());
        let (mut re, mut im) = (0.0, 0.0);
        let (mut zr, mut zi) = (1.0f64, 0.0f64);
        for (j, v) in y.iter().enumerate() {
            if j % 256 == 0 {
                let a = w * j as f64;
                (zr, zi) = (a.cos(), a.sin());
            }
            re += (v - mean) * zr;
            im += (v - mean) * zi;
            (zr, zi) = (zr * sr - zi * si, zr * si + zi * sr);
        }
        p += re * re + im * im;
    }
    (2.0 * p).sqrt() / n as f64
}

/// What runs on `stage`: (grip, device damping) cases and delays (s); `quick`: the
/// normal grip on the default device at the stage's quick delays.
fn plan(stage: &Stage, quick: bool) -> (Vec<(Grip, f64)>, Vec<f64>) {
    let grips: &[Grip] = if stage.every_grip {
        &GRIPS
    } else {
        &GRIPS[1..2]
    };
    let cases: Vec<(Grip, f64)> = if quick {
        vec![(GRIPS[1], 0.5)]
    } else {
        let mut c: Vec<(Grip, f64)> = grips.iter().map(|g| (*g, 0.5)).collect();
        c.extend(DAMPINGS.iter().map(|b| (GRIPS[1], *b)));
        c
    };
    let delays_ms = if quick {
        stage.quick_delays_ms
    } else {
        stage.delays_ms
    };
    let delays = delays_ms.iter().map(|&d| d as f64 * 1e-3).collect();
    (cases, delays)
}

/// The runs: on each stage, both renderings at both device rates, the stage's
/// cases and delays ([`plan`]; `quick`: the normal grip on the default device at
/// 0 and 2 ms on the block, 0 ms on the organ); the force error for the normal grip.
pub fn run_all(
    root: &Path,
    out: &Path,
    quick: bool,
    progress: &indicatif::ProgressBar,
) -> anyhow::Result<Vec<HapticRow>> {
    let dev = Device::default();
    let mut rows = Vec::new();
    let mut traces: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for stage in &STAGES {
        let (cases, delays) = plan(stage, quick);
        let first = rows.len();
        let mut row_labels = Vec::new();
        for rate in RATES {
            for mode in [Mode::Direct, Mode::Coupled] {
                for (grip, b) in &cases {
                    row_labels.push(format!(
                        "{} kHz, {}, {} grip, b = {b} N s/m",
                        rate,
                        mode.name(),
                        grip.name
                    ));
                    for &delay in &delays {
                        let period = 1e-3 / rate as f64;
                        let s = session(root, stage, mode, *b, period, false)?;
                        let dev = Device { damping: *b, ..dev };
                        let tr = run(s, stage, &dev, *grip, delay, rate);
                        let fz: Vec<f64> = tr.f.iter().map(|f| f.z).collect();
                        let hf = rms_above(&fz, period, 30.0);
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
                            // Against the converged simulation at the steps' samples.
                            let every = rate as usize;
                            let xs: Vec<Vec3> = tr.x.iter().step_by(every).copied().collect();
                            let fs: Vec<Vec3> = tr.f.iter().step_by(every).copied().collect();
                            let r = reference(root, stage, &xs)?;
                            let peak = r.iter().map(|f| f.norm()).fold(0.0, f64::max).max(1e-9);
                            let ms = fs
                                .iter()
                                .zip(&r)
                                .map(|(a, b)| (a - b).norm_squared())
                                .sum::<f64>()
                                / r.len() as f64;
                            if stage.force_plot && delay == 0.0 && *b == 0.5 {
                                traces.push((
                                    format!("{}, {rate} kHz (0 ms)", mode.name()),
                                    fz.iter()
                                        .enumerate()
                                        .map(|(i, f)| (i as f64 * period, *f))
                                        .collect(),
                                ));
                                if mode == Mode::Direct && rate == 1 {
                                    traces.push((
                                        "converged simulation".into(),
                                        r.iter()
                                            .enumerate()
                                            .map(|(i, f)| (i as f64 * 1e-3, f.z))
                                            .collect(),
                                    ));
                                }
                            }
                            ms.sqrt() / peak
                        } else {
                            f64::NAN
                        };
                        let stable =
                            tr.injected <= 1e-5 && hf < 0.1 * mean_c && max_force.is_finite();
                        rows.push(HapticRow {
                            scene: stage.name,
                            rate_hz: 1000.0 * rate as f64,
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
        }
        // The stage's map: a row per rate, rendering and case, a column per delay
        // (the rows were run in that order).
        let col_labels: Vec<String> = delays
            .iter()
            .map(|d| format!("{:.0} ms", d * 1e3))
            .collect();
        let cells: Vec<Vec<usize>> = rows[first..]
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
            &out.join(stage.map),
            &format!(
                "press-slide-release on {}: where the rendering is stable",
                stage.name
            ),
            "delay from pose to force",
            "device rate, rendering, grip",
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
    }
    let mut w = Table::create(
        &out.join("haptic.csv"),
        "scene,rate_hz,mode,grip,device_damping_Ns_per_m,delay_ms,injected_uJ,final_work_mJ,force_error,hf_rms_N,mean_contact_force_N,max_force_N,stable",
    )?;
    for r in &rows {
        w.row([
            r.scene.to_string(),
            format!("{:.0}", r.rate_hz),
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
    let series: Vec<Series> = traces
        .into_iter()
        .map(|(name, points)| Series { name, points })
        .collect();
    lines(
        &out.join("haptic_force"),
        "force sent to the device on box_rig (normal grip, no delay)",
        "time (s)",
        "F_z (N)",
        &series,
    )?;
    Ok(rows)
}

/// Runs of [`run_all`].
pub fn count(quick: bool) -> usize {
    STAGES
        .iter()
        .map(|st| {
            let (c, d) = plan(st, quick);
            RATES.len() * 2 * c.len() * d.len()
        })
        .sum()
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

    /// On a device with little damping (b = 0.02 N s/m) and 5 ms of delay, sampled
    /// at 4 kHz and answered from the haptic thread's local model: direct rendering
    /// gives the hand energy (Colgate's bound broken), the coupling, whose gains
    /// follow from the device's b and period, gives it none.
    #[test]
    fn at_4_khz_the_coupling_is_passive_where_direct_rendering_is_not() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let stage = &STAGES[0];
        let dev = Device {
            damping: 0.02,
            ..Device::default()
        };
        let mut injected = Vec::new();
        for mode in [Mode::Direct, Mode::Coupled] {
            let s = session(root, stage, mode, dev.damping, 2.5e-4, false).unwrap();
            let tr = run(s, stage, &dev, GRIPS[1], 0.005, 4);
            assert_eq!(tr.f.len(), 8000);
            let pressed = tr.f.iter().map(|f| f.z).fold(0.0, f64::max);
            assert!(pressed > 0.05, "{mode:?}: the press is felt ({pressed} N)");
            injected.push(tr.injected);
        }
        assert!(injected[0] > 2e-5, "direct: {} J", injected[0]);
        assert!(injected[1] <= 0.0, "coupled: {} J", injected[1]);
    }
}
