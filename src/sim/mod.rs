//! The step: forces, integration, position constraints and contact response, with
//! no I/O and no async. Everything here is deterministic: the same model, parameters
//! and inputs give the same state bit for bit.
//!
//! ## The stages of one step, in order
//! A step advances `dt`, split into `substeps` substeps of `h = dt / substeps`. Each
//! substep runs:
//!
//! 1. **Forces** ([`forces`]): `F = m g + loads` (external; `- drag m v` when the
//!    scene asks for drag), then the spring pass
//!    (law and damping chosen once, monomorphised), then the volume pass (gradient or
//!    seed centroid form). With a FEM material ([`fem`]: corotated or stable
//!    Neo-Hookean) the springs only damp, there is no volume pass, and the per-tet
//!    FEM pass gives the elastic force. Passes that the scene switches off are not
//!    run.
//! 2. **Integration**, symplectic (semi-implicit) Euler as the seed:
//!    `v += h F / m`, `x += h v`, for free nodes only (MODEL.md 2.4). With
//!    `backward_euler` (FEM materials), stages 1 and 2 are one implicit solve
//!    ([`implicit`]): the elastic forces at the end of the substep, the external
//!    forces and damping at its start.
//! 3. **Contact broad phase** ([`crate::contact`]): tool poses interpolated to the
//!    substep, candidates collected from the predicted positions.
//! 4. **Position constraints** ([`constraints`]), up to `iterations` sweeps, each
//!    sweep length, then bending, then contact; a sweep that finds nothing violated
//!    ends the loop early (MODEL.md 3.1 to 3.3).
//! 5. **Velocity update**, when any constraint is on: `v = (x - x_before) / h`, the
//!    seed's "correct the position and velocity of the node".
//! 6. **Reactions**: tool forces and the support reaction from the corrections.
//!
//! A node whose update came out NaN or infinite (a diverging setting, an extreme
//! input) is contained, not propagated: it goes back to where the substep started,
//! at rest, and the step reports it in [`StepInfo::quarantined`]; the state stays
//! finite and the server keeps running.
//!
//! After the substeps the step may put the body to **sleep** (every node slower than
//! the threshold for a number of steps, no load changing); a sleeping body skips its
//! steps until a tool comes near, a load changes or [`Simulation::wake`] is called.
//!
//! ## Support reaction
//! The force the fixed nodes exert on the tissue: minus the internal and external
//! force on each fixed node, plus the constraint corrections that a fixed end
//! refused (`m dx / h^2` on its free partner). At rest,
//! `support_reaction + (tool forces on the tissue) + M g = 0`.

pub mod cg;
pub mod constraints;
pub mod fem;
pub mod forces;
pub mod helper;
pub mod implicit;

use crate::contact::ContactWorld;
use crate::mesh::Vec3;
use crate::model::{Model, State};
use constraints::BendingMode;
use fem::{FemMaterial, FemTets};
use forces::{CubicLinearLaw, Damping, LinearLaw, SeedLiteralLaw, SpringLaw, VolumeForm, ZeroLaw};
use implicit::ImplicitParams;
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// A constant force on a set of nodes, optionally ramped in and limited in time.
#[derive(Debug, Clone, PartialEq)]
pub struct Load {
    /// Nodes it acts on.
    pub nodes: Vec<u32>,
    /// Force on each node (N).
    pub force: Vec3,
    /// Time (s) over which it ramps linearly from 0 to full.
    pub ramp: f64,
    /// Time (s) after which it stops (infinity: never).
    pub until: f64,
}

/// The volume (virtual body) spring.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VolumeSpring {
    /// Which form.
    pub form: VolumeForm,
    /// Coefficient (N/m^5 for `gradient`, N/m^3 for `seed_centroid`).
    pub k3: f64,
}

/// The time integrator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Integrator {
    /// `v += h F/m; x += h v` (the seed's).
    SymplecticEuler,
    /// Backward Euler by quasi-Newton and conjugate gradients ([`implicit`]); FEM
    /// materials only.
    BackwardEuler,
}

/// Everything the step needs besides the model.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// Step (s).
    pub dt: f64,
    /// Substeps per step.
    pub substeps: u32,
    /// Integrator.
    pub integrator: Integrator,
    /// Spring law (the elastic force of the `springs` material; unused when `fem`
    /// is set, where the springs carry only damping and constraints).
    pub spring: SpringLaw,
    /// A finite-element material in place of the springs' elasticity; none for the
    /// seed's `springs` material.
    pub fem: Option<FemMaterial>,
    /// Settings of the backward Euler solve.
    pub implicit: ImplicitParams,
    /// Spring damping; none when off.
    pub damping: Option<Damping>,
    /// Volume spring; none when off.
    pub volume: Option<VolumeSpring>,
    /// Gravity (m/s^2).
    pub gravity: Vec3,
    /// Mass-proportional drag `F = -drag m v` (1/s); none when off. Not part of the
    /// seed's model: an option for quasi-static settling (the spring damping only damps
    /// relative motion, so a body's slowest modes ring for a long time without it).
    pub drag: Option<f64>,
    /// User loads.
    pub loads: Vec<Load>,
    /// Length constraint threshold `tau0`; none when off.
    pub tau0: Option<f64>,
    /// Bending constraint threshold `delta0` (radians) and mode; none when off.
    pub bending: Option<(f64, BendingMode)>,
    /// Constraint sweeps per substep (at most; the loop stops when nothing is violated).
    pub iterations: u32,
    /// Sleep: speed threshold (m/s) and the number of quiet steps before sleeping.
    pub sleep: Option<(f64, u32)>,
}

impl Params {
    /// Parameters with a step `dt`, one substep, the given spring law and every
    /// optional term (damping, volume, gravity, loads, constraints, sleep) off.
    pub fn new(dt: f64, spring: SpringLaw) -> Params {
        Params {
            dt,
            substeps: 1,
            integrator: Integrator::SymplecticEuler,
            spring,
            fem: None,
            implicit: ImplicitParams::default(),
            damping: None,
            volume: None,
            gravity: Vec3::zeros(),
            drag: None,
            loads: vec![],
            tau0: None,
            bending: None,
            iterations: 1,
            sleep: None,
        }
    }

    /// Whether any position constraint (or contact) may move nodes.
    fn constrained(&self, has_tools: bool) -> bool {
        self.tau0.is_some() || self.bending.is_some() || has_tools
    }
}

/// What a step measured.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct StepInfo {
    /// Constraints found violated in the first sweep of each substep (summed).
    pub violated_before: u32,
    /// Of those, the strain and bend limits (length and bending constraints) alone:
    /// how often the limits, not the material, held the shape.
    pub limits_before: u32,
    /// Sweeps run (summed over substeps).
    pub sweeps: u32,
    /// Substeps whose sweeps ended with constraints still violated.
    pub unconverged: u32,
    /// Whether the step was skipped because the body sleeps.
    pub slept: bool,
    /// Node updates that produced a NaN or infinite position or velocity and were
    /// contained: the node was put back where the substep started, at rest.
    pub quarantined: u32,
    /// Conjugate-gradient rounds of the implicit solve (summed; 0 when explicit).
    pub cg_iterations: u32,
}

/// Wall time spent in each stage (seconds), accumulated while
/// [`Simulation::profile`] is `Some`; the bench harness reads it.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct StageTimes {
    /// Force passes (external, springs, damping, volume, FEM), or with backward
    /// Euler the whole implicit solve.
    pub forces: f64,
    /// Symplectic Euler update.
    pub integrate: f64,
    /// Contact broad phase (BVH refit and query).
    pub contact_broad: f64,
    /// Length constraint sweeps.
    pub length: f64,
    /// Bending constraint sweeps (and the best-fit rotation).
    pub bending: f64,
    /// Contact projection sweeps.
    pub contact: f64,
    /// Velocity update and containment.
    pub velocity: f64,
}

/// Runs `a` here and `b` on the helper thread when there is one, else one after the
/// other; they must touch disjoint data, so the results are the same either way.
fn both<RA, RB: Send>(
    pool: &Option<std::sync::Arc<helper::Helper>>,
    a: impl FnOnce() -> RA,
    b: impl FnOnce() -> RB + Send,
) -> (RA, RB) {
    match pool {
        Some(p) => {
            let (mut ra, mut rb) = (None, None);
            p.join(|| ra = Some(a()), || rb = Some(b()));
            (
                ra.expect("join ran the first half"),
                rb.expect("join ran the second half"),
            )
        }
        None => {
            let ra = a();
            (ra, b())
        }
    }
}

/// One constraint sweep in the blocks of [`Springs::blocks`]: the two node-disjoint
/// blocks side by side on their halves of `x` (or one after the other: the same
/// result), then the springs between them on all of it. `sweep(range, offset, x,
/// support)` sweeps the springs of `range` on positions starting at node `offset`.
/// Adds the supports in a fixed order; returns the constraints found violated.
fn sweep_in_blocks(
    pool: &Option<std::sync::Arc<helper::Helper>>,
    springs: &crate::model::Springs,
    x: &mut [Vec3],
    support: &mut Vec3,
    sweep: impl Fn(std::ops::Range<usize>, usize, &mut [Vec3], &mut Vec3) -> constraints::SweepStats
        + Sync,
) -> u32 {
    let [a, b] = springs.blocks;
    let split = springs.split_node.min(x.len());
    let (xa, xb) = x.split_at_mut(split);
    let block = |range, offset, x: &mut [Vec3]| {
        let mut s = Vec3::zeros();
        let v = sweep(range, offset, x, &mut s);
        (v.violated, s)
    };
    let ((va, sa), (vb, sb)) = both(pool, || block(0..a, 0, xa), || block(a..b, split, xb));
    let (vi, si) = block(b..springs.ends.len(), 0, x);
    *support += sa + sb + si;
    va + vb + vi
}

/// A model, its parameters, its state and its tools: the unit the step advances.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// The model.
    pub model: Model,
    /// The parameters.
    pub params: Params,
    /// The state.
    pub state: State,
    /// Tools and surface acceleration.
    pub contact: ContactWorld,
    force: Vec<Vec3>,
    /// The FEM material's per-tet data and rotations, prepared when it is first used.
    fem: Option<FemTets>,
    /// Scratch of the implicit solve.
    implicit: implicit::Workspace,
    /// The second half's force accumulator (see [`Simulation::compute_forces`]).
    force_b: Vec<Vec3>,
    /// The helper thread when the force pass runs on two cores.
    pool: Option<std::sync::Arc<helper::Helper>>,
    x_before: Vec<Vec3>,
    rotation: Matrix3<f64>,
    support: Vec3,
    support_step: Vec3,
    quiet_steps: u32,
    asleep: bool,
    /// The support reaction of the last step (N).
    pub support_reaction: Vec3,
    /// Per-stage wall times, accumulated when `Some` (off by default: then the step
    /// reads no clock).
    pub profile: Option<StageTimes>,
}

impl Simulation {
    /// Runs the force pass on `n` threads (1 or 2; the result is the same bit for bit).
    pub fn set_threads(&mut self, n: usize) -> Result<(), String> {
        self.pool = match n {
            1 => None,
            2 => Some(std::sync::Arc::new(
                helper::Helper::new().map_err(|e| format!("the helper thread: {e}"))?,
            )),
            _ => return Err(format!("threads: {n} (1 or 2)")),
        };
        Ok(())
    }

    /// Threads of the force pass.
    pub fn threads(&self) -> usize {
        if self.pool.is_some() {
            2
        } else {
            1
        }
    }

    /// A simulation starting at rest in the rest configuration.
    pub fn new(model: Model, params: Params, contact: ContactWorld) -> Simulation {
        let n = model.node_count();
        let state = model.rest_state();
        Simulation {
            model,
            params,
            state,
            contact,
            force: vec![Vec3::zeros(); n],
            fem: None,
            implicit: implicit::Workspace::default(),
            force_b: vec![Vec3::zeros(); n],
            pool: None,
            x_before: vec![Vec3::zeros(); n],
            rotation: Matrix3::identity(),
            support: Vec3::zeros(),
            support_step: Vec3::zeros(),
            quiet_steps: 0,
            asleep: false,
            support_reaction: Vec3::zeros(),
            profile: None,
        }
    }

    /// Back to rest at time 0 (tools keep their poses).
    pub fn reset(&mut self) {
        self.state = self.model.rest_state();
        if let Some(f) = self.fem.as_mut() {
            f.reset();
        }
        self.wake();
    }

    /// Wakes a sleeping body.
    pub fn wake(&mut self) {
        self.asleep = false;
        self.quiet_steps = 0;
    }

    /// Whether the body sleeps.
    pub fn is_asleep(&self) -> bool {
        self.asleep
    }

    /// The best-fit rotation used by `corotated` bending in the last substep.
    pub fn rotation(&self) -> &Matrix3<f64> {
        &self.rotation
    }

    fn loads_changing(&self, t: f64) -> bool {
        self.params
            .loads
            .iter()
            .any(|l| t < l.ramp || (l.until.is_finite() && t < l.until + self.params.dt))
    }

    /// Advances one step of `dt`.
    pub fn step(&mut self) -> StepInfo {
        let mut info = StepInfo::default();
        if self.asleep {
            if self.contact.any_tool_near(&self.state.x) || self.loads_changing(self.state.time) {
                self.wake();
            } else {
                self.state.time += self.params.dt;
                self.state.steps += 1;
                info.slept = true;
                self.contact.begin_step();
                self.contact.finish_step(
                    self.params.substeps,
                    self.params.dt,
                    &self.model.mesh.nodes,
                );
                return info;
            }
        }
        let n_sub = self.params.substeps.max(1);
        let h = self.params.dt / n_sub as f64;
        self.contact.begin_step();
        self.support_step = Vec3::zeros();
        for s in 0..n_sub {
            self.substep(h, s, n_sub, &mut info);
            self.state.time += h;
        }
        self.state.steps += 1;
        self.contact
            .finish_step(n_sub, self.params.dt, &self.model.mesh.nodes);
        self.support_reaction = self.support_step / n_sub as f64;
        if let Some((vmax, after)) = self.params.sleep {
            let quiet = self.state.v.iter().all(|v| v.norm_squared() < vmax * vmax);
            if quiet
                && !self.loads_changing(self.state.time)
                && !self.contact.any_tool_near(&self.state.x)
            {
                self.quiet_steps += 1;
                if self.quiet_steps >= after {
                    self.asleep = true;
                    self.state.v.iter_mut().for_each(|v| *v = Vec3::zeros());
                }
            } else {
                self.quiet_steps = 0;
            }
        }
        info
    }

    /// Computes `F` (external plus internal) at the current state into the force
    /// buffer, and returns the fixed nodes' share of the support reaction.
    pub fn compute_forces(&mut self) -> Vec3 {
        self.compute_forces_with(true)
    }

    /// Prepares the FEM material's per-tet data if the parameters name one and it is
    /// not prepared yet.
    fn ensure_fem(&mut self) {
        if self.params.fem.is_some() && self.fem.is_none() {
            self.fem = Some(FemTets::prepare(&self.model));
        }
    }

    /// The implicit solve's evaluation of the FEM material alone at the current
    /// positions: its elastic forces into `out` (zeroed first), in the two fixed halves
    /// of the tetrahedra, keeping each tet's rotation for [`fem::stiffness_product`];
    /// returns the elastic energy.
    fn implicit_fem_forces(&mut self, out: &mut [Vec3]) -> f64 {
        let Some(mat) = self.params.fem else {
            return 0.0;
        };
        let c = mat.coefficients();
        let fem = self.fem.as_mut().expect("prepared");
        let tets = &self.model.tets.nodes;
        let nt = tets.len();
        let x = &self.state.x;
        let (ra, rb) = fem.rotation.split_at_mut(nt / 2);
        let (ma, mb) = fem.r.split_at_mut(nt / 2);
        let (dm, vol) = (&fem.dm_inv, &fem.volume);
        let fb = &mut self.force_b;
        out.iter_mut().for_each(|v| *v = Vec3::zeros());
        fb.iter_mut().for_each(|v| *v = Vec3::zeros());
        let half = |f: &mut [Vec3],
                    r: std::ops::Range<usize>,
                    q: &mut [[f64; 4]],
                    m: &mut [Matrix3<f64>]| {
            let (t, d) = (&tets[r.clone()], (&dm[r.clone()], &vol[r]));
            fem::force_range::<true>(mat.model, &c, t, d, q, m, x, f)
        };
        let (ea, eb) = both(
            &self.pool,
            || half(out, 0..nt / 2, ra, ma),
            || half(fb, nt / 2..nt, rb, mb),
        );
        for (a, b) in out.iter_mut().zip(fb.iter()) {
            *a += b;
        }
        ea + eb
    }

    /// [`Simulation::compute_forces`], with the elastic FEM forces left out when
    /// `elastic` is false (the implicit solve treats them itself).
    fn compute_forces_with(&mut self, elastic: bool) -> Vec3 {
        self.ensure_fem();
        let p = &self.params;
        // The FEM pass of the explicit step: the material and its per-tet data, split
        // at the halves' boundary (empty when there is none or `elastic` is off).
        let fem_pass = p
            .fem
            .filter(|_| elastic)
            .map(|mat| (mat.model, mat.coefficients()));
        let nt = self.model.tets.nodes.len();
        let (dm, vol, (qa, qb), (ra, rb)): (&[Matrix3<f64>], &[f64], _, _) =
            match (&fem_pass, self.fem.as_mut()) {
                (Some(_), Some(ft)) => (
                    &ft.dm_inv,
                    &ft.volume,
                    ft.rotation.split_at_mut(nt / 2),
                    ft.r.split_at_mut(nt / 2),
                ),
                _ => (
                    &[],
                    &[],
                    (&mut [][..], &mut [][..]),
                    (&mut [][..], &mut [][..]),
                ),
            };
        let h = p.dt / p.substeps.max(1) as f64;
        let m = &self.model;
        let (x, v) = (&self.state.x, &self.state.v);
        let f = &mut self.force;
        let g = p.gravity;
        match p.drag {
            None => {
                for (fi, mi) in f.iter_mut().zip(&m.mass) {
                    *fi = g * *mi;
                }
            }
            Some(c) => {
                for ((fi, mi), vi) in f.iter_mut().zip(&m.mass).zip(v) {
                    *fi = (g - vi * c) * *mi;
                }
            }
        }
        let t = self.state.time;
        for l in &p.loads {
            if t >= l.until {
                continue;
            }
            let s = if l.ramp > 0.0 {
                (t / l.ramp).min(1.0)
            } else {
                1.0
            };
            for &i in &l.nodes {
                f[i as usize] += l.force * s;
            }
        }
        // Springs, (gradient) volume springs and the FEM material in two fixed halves:
        // the first half accumulates into `f`, the second into `force_b`, then
        // `f += force_b`. The
        // halves run one after the other on one thread or side by side on two; the
        // sums are the same either way, so the result does not depend on the thread
        // count (a recording replays bit for bit on any).
        let ns = m.springs.ends.len();
        let fb = &mut self.force_b;
        let half = |f: &mut [Vec3],
                    springs: std::ops::Range<usize>,
                    tets: std::ops::Range<usize>,
                    q: &mut [[f64; 4]],
                    r: &mut [Matrix3<f64>]| {
            let d = p.damping.unwrap_or(Damping { b0: 0.0, b1: 0.0 });
            macro_rules! springs {
                ($law:expr) => {
                    if p.damping.is_some() {
                        forces::spring_range::<_, true>($law, d, h, &m.springs, springs, x, v, f)
                    } else {
                        forces::spring_range::<_, false>($law, d, h, &m.springs, springs, x, v, f)
                    }
                };
            }
            if p.fem.is_some() {
                // The FEM material carries the elasticity; the springs only damp.
                if p.damping.is_some() {
                    forces::spring_range::<_, true>(ZeroLaw, d, h, &m.springs, springs, x, v, f);
                }
            } else {
                match p.spring {
                    SpringLaw::Linear { k } => springs!(LinearLaw { k }),
                    SpringLaw::CubicLinear { k1, k2, dl_c } => {
                        springs!(CubicLinearLaw { k1, k2, dl_c })
                    }
                    SpringLaw::SeedLiteral { k1, k2, dl_c, a, b } => {
                        springs!(SeedLiteralLaw { k1, k2, dl_c, a, b })
                    }
                }
            }
            if let Some(VolumeSpring {
                form: VolumeForm::Gradient,
                k3,
            }) = p.volume
            {
                forces::volume_gradient_range(k3, &m.tets, tets.clone(), x, f);
            }
            if let Some((model, c)) = &fem_pass {
                let d = (&dm[tets.clone()], &vol[tets.clone()]);
                fem::force_range::<false>(*model, c, &m.tets.nodes[tets], d, q, r, x, f);
            }
        };
        for b in fb.iter_mut() {
            *b = Vec3::zeros();
        }
        both(
            &self.pool,
            || half(f, 0..ns / 2, 0..nt / 2, qa, ra),
            || half(fb, ns / 2..ns, nt / 2..nt, qb, rb),
        );
        for (a, b) in f.iter_mut().zip(fb.iter()) {
            *a += b;
        }
        if let Some(VolumeSpring {
            form: VolumeForm::SeedCentroid,
            k3,
        }) = p.volume
        {
            forces::volume_centroid_pass(k3, &m.tets, x, f);
        }
        let mut support = Vec3::zeros();
        for (fi, &fixed) in f.iter().zip(&m.fixed) {
            if fixed {
                support -= fi;
            }
        }
        support
    }

    /// The force buffer of the last force evaluation (N per node).
    pub fn forces(&self) -> &[Vec3] {
        &self.force
    }

    fn substep(&mut self, h: f64, s: u32, n_sub: u32, info: &mut StepInfo) {
        let clock = self.profile.is_some();
        let tick = || clock.then(std::time::Instant::now);
        let t0 = tick();
        let implicit =
            self.params.integrator == Integrator::BackwardEuler && self.params.fem.is_some();
        let support_forces = if implicit {
            self.implicit_substep(h, s, n_sub, &mut info.cg_iterations)
        } else {
            self.compute_forces()
        };
        let t1 = tick();
        // 2. Symplectic Euler (backward Euler has integrated already).
        if !implicit {
            let (x, v) = (&mut self.state.x, &mut self.state.v);
            for i in 0..x.len() {
                self.x_before[i] = x[i];
                let w = self.model.inv_mass[i];
                if w > 0.0 {
                    v[i] += self.force[i] * (h * w);
                    x[i] += v[i] * h;
                }
            }
        }
        let t2 = tick();
        if let (Some(p), Some(a), Some(b), Some(c)) = (self.profile.as_mut(), t0, t1, t2) {
            p.forces += (b - a).as_secs_f64();
            p.integrate += (c - b).as_secs_f64();
        }
        let has_tools = !self.contact.tools.is_empty();
        if !self.params.constrained(has_tools) {
            info.quarantined += self.quarantine();
            self.support_step += support_forces;
            return;
        }
        // 3. Contact broad phase.
        let t = tick();
        if has_tools {
            self.contact
                .prepare(&self.state.x, &self.model.inv_mass, s, n_sub);
        }
        if let (Some(p), Some(t)) = (self.profile.as_mut(), t) {
            p.contact_broad += t.elapsed().as_secs_f64();
        }
        // 4. Constraint sweeps.
        let t = tick();
        if let Some((_, BendingMode::Corotated)) = self.params.bending {
            self.rotation = constraints::best_fit_rotation(
                &self.model.mass,
                &self.model.mesh.nodes,
                &self.state.x,
            );
        } else {
            self.rotation = Matrix3::identity();
        }
        if let (Some(p), Some(t)) = (self.profile.as_mut(), t) {
            p.bending += t.elapsed().as_secs_f64();
        }
        self.support = Vec3::zeros();
        let corotated = matches!(self.params.bending, Some((_, BendingMode::Corotated)));
        let iters = self.params.iterations.max(1);
        let mut converged = false;
        for it in 0..iters {
            let mut violated = 0;
            let m = &self.model;
            let t = tick();
            let (sp, w, mass) = (&m.springs, &m.inv_mass, &m.mass);
            if let Some(tau0) = self.params.tau0 {
                violated += sweep_in_blocks(
                    &self.pool,
                    sp,
                    &mut self.state.x,
                    &mut self.support,
                    |range, offset, x, s| {
                        constraints::length_block(tau0, sp, range, offset, w, mass, x, s)
                    },
                );
            }
            let t_len = tick();
            if let Some((delta0, _)) = self.params.bending {
                let rot = corotated.then_some(&self.rotation);
                violated += sweep_in_blocks(
                    &self.pool,
                    sp,
                    &mut self.state.x,
                    &mut self.support,
                    |range, offset, x, s| {
                        constraints::bending_block(delta0, rot, sp, range, offset, w, mass, x, s)
                    },
                );
            }
            let t_bend = tick();
            if it == 0 {
                info.limits_before += violated;
            }
            if has_tools {
                violated += self.contact.project(
                    &mut self.state.x,
                    &self.x_before,
                    &m.inv_mass,
                    &m.mass,
                    h,
                );
            }
            if let (Some(p), Some(a), Some(b), Some(c)) = (self.profile.as_mut(), t, t_len, t_bend)
            {
                p.length += (b - a).as_secs_f64();
                p.bending += (c - b).as_secs_f64();
                p.contact += c.elapsed().as_secs_f64();
            }
            info.sweeps += 1;
            if it == 0 {
                info.violated_before += violated;
            }
            if violated == 0 {
                converged = true;
                break;
            }
        }
        if !converged {
            info.unconverged += 1;
        }
        // 5. Velocity update.
        let t = tick();
        let (x, v) = (&self.state.x, &mut self.state.v);
        for i in 0..x.len() {
            if self.model.inv_mass[i] > 0.0 {
                v[i] = (x[i] - self.x_before[i]) / h;
            }
        }
        info.quarantined += self.quarantine();
        if let (Some(p), Some(t)) = (self.profile.as_mut(), t) {
            p.velocity += t.elapsed().as_secs_f64();
        }
        // 6. Reactions.
        if has_tools {
            self.contact.finish_substep(h);
        }
        self.support_step += support_forces + self.support / (h * h);
    }

    /// Contains non-finite state: every node whose position or velocity is NaN or
    /// infinite goes back to its position at the start of the substep, at rest.
    /// Returns how many nodes it touched (0 in a healthy run).
    fn quarantine(&mut self) -> u32 {
        let mut n = 0;
        let (x, v) = (&mut self.state.x, &mut self.state.v);
        for i in 0..x.len() {
            let ok = x[i].x.is_finite()
                && x[i].y.is_finite()
                && x[i].z.is_finite()
                && v[i].x.is_finite()
                && v[i].y.is_finite()
                && v[i].z.is_finite();
            if !ok {
                x[i] = self.x_before[i];
                v[i] = Vec3::zeros();
                n += 1;
            }
        }
        n
    }

    /// Energies of the current state (J).
    pub fn energy(&self) -> Energy {
        let m = &self.model;
        let (x, v) = (&self.state.x, &self.state.v);
        let kinetic = v
            .iter()
            .zip(&m.mass)
            .map(|(v, m)| 0.5 * m * v.norm_squared())
            .sum();
        let fem = match (&self.params.fem, &self.fem) {
            (Some(mat), Some(ft)) => fem::total_energy(mat, ft, &m.tets.nodes, x),
            (Some(mat), None) => fem::total_energy(mat, &FemTets::prepare(m), &m.tets.nodes, x),
            (None, _) => 0.0,
        };
        let spring = if self.params.fem.is_some() {
            0.0
        } else {
            m.springs
                .ends
                .iter()
                .zip(&m.springs.rest_length)
                .zip(&m.springs.stiffness_scale)
                .map(|((&[i, j], &l0), &ks)| {
                    ks * self
                        .params
                        .spring
                        .energy((x[i as usize] - x[j as usize]).norm() - l0)
                })
                .sum()
        };
        let volume = match self.params.volume {
            Some(vs) => m
                .tets
                .nodes
                .iter()
                .zip(&m.tets.rest_volume)
                .zip(&m.tets.k3_scale)
                .map(|((t, v0), ks)| {
                    let p = t.map(|k| x[k as usize]);
                    let dv = crate::mesh::tet_volume(&p[0], &p[1], &p[2], &p[3]) - v0;
                    0.5 * vs.k3 * ks * dv * dv
                })
                .sum(),
            None => 0.0,
        };
        let gravity = -x
            .iter()
            .zip(&m.mass)
            .map(|(p, mi)| mi * self.params.gravity.dot(p))
            .sum::<f64>();
        Energy {
            kinetic,
            spring,
            volume,
            fem,
            gravity,
        }
    }

    /// Measurements of the current state.
    pub fn measure(&self) -> Measure {
        let m = &self.model;
        let x = &self.state.x;
        let (mut vol, mut inverted) = (0.0, 0usize);
        for t in &m.tets.nodes {
            let p = t.map(|k| x[k as usize]);
            let v = crate::mesh::tet_volume(&p[0], &p[1], &p[2], &p[3]);
            vol += v;
            inverted += (v <= 0.0) as usize;
        }
        let rest: f64 = m.tets.rest_volume.iter().sum();
        let rot = match self.params.bending {
            Some((_, BendingMode::Corotated)) => {
                constraints::best_fit_rotation(&m.mass, &m.mesh.nodes, x)
            }
            _ => Matrix3::identity(),
        };
        Measure {
            max_strain: constraints::max_strain(&m.springs, x),
            max_bend_deg: constraints::max_bend(&rot, &m.springs, x).to_degrees(),
            volume_change: vol / rest - 1.0,
            inverted_tets: inverted,
            finite: self.state.is_finite(),
        }
    }

    /// Total linear momentum (kg m/s).
    pub fn momentum(&self) -> Vec3 {
        self.state
            .v
            .iter()
            .zip(&self.model.mass)
            .map(|(v, m)| v * *m)
            .sum()
    }

    /// Total angular momentum about the origin (kg m^2/s).
    pub fn angular_momentum(&self) -> Vec3 {
        self.state
            .x
            .iter()
            .zip(&self.state.v)
            .zip(&self.model.mass)
            .map(|((x, v), m)| x.cross(&(v * *m)))
            .sum()
    }
}

/// Energies (J).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Energy {
    /// Kinetic.
    pub kinetic: f64,
    /// Spring potential (0 for a FEM material, whose springs only damp).
    pub spring: f64,
    /// Elastic energy of the FEM material (0 for `springs`).
    pub fem: f64,
    /// Volume potential `k3/2 dV^2` (nominal for the `seed_centroid` form, which has
    /// no potential).
    pub volume: f64,
    /// Gravity potential `-m g . x`.
    pub gravity: f64,
}

impl Energy {
    /// Sum of all parts.
    pub fn total(&self) -> f64 {
        self.kinetic + self.spring + self.volume + self.fem + self.gravity
    }
}

/// Shape measurements of a state.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Measure {
    /// Largest `|L - L0| / L0`.
    pub max_strain: f64,
    /// Largest bend angle (degrees), measured as the bending constraint does.
    pub max_bend_deg: f64,
    /// Total volume relative to rest, minus 1.
    pub volume_change: f64,
    /// Tetrahedra with non-positive volume.
    pub inverted_tets: usize,
    /// Every coordinate finite.
    pub finite: bool,
}
