//! The step: forces, integration, position constraints and contact response, with
//! no I/O and no async. Everything here is deterministic: the same model, parameters
//! and inputs give the same state bit for bit.
//!
//! ## The step
//! A step advances `dt` in `substeps` substeps. What a substep runs is its
//! [`plan::Plan`]: the force terms and constraints the parameters switch on, in a
//! fixed order, built once from the parameters (and again only when they change);
//! [`plan`] lists the stages. Each force term is a file in [`forces`], each
//! constraint a file in [`constraints`], each FEM energy a file in [`fem`]; the
//! integrators are [`integrate`] (symplectic Euler) and [`implicit`] (backward Euler).
//! With [`Simulation::profile`] on, the step times each stage ([`StageTimes`]).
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
pub mod integrate;
pub mod lanes;
pub mod plan;

pub use forces::{Load, VolumeSpring};
pub use plan::{Plan, Stage, StageTimes};

use crate::contact::ContactWorld;
use crate::mesh::Vec3;
use crate::model::{Model, State};
use constraints::{BendingMode, Constraint, Sweep};
use fem::{FemMaterial, FemTets};
use forces::{Damping, FemTerm, Inputs, SpringLaw, Term, TetState};
use helper::both;
use implicit::ImplicitParams;
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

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

/// Runs `f`, adding its wall time to `stage` when `profile` is on (else reads no
/// clock).
fn timed<R>(profile: &mut Option<StageTimes>, stage: Stage, f: impl FnOnce() -> R) -> R {
    match profile {
        None => f(),
        Some(p) => {
            let t = std::time::Instant::now();
            let r = f();
            p.add(stage, t.elapsed().as_secs_f64());
            r
        }
    }
}

/// Substeps under which a near set that has to be replaced counts as short-lived
/// (see `Simulation::near_wait`).
const NEAR_SHORT: u32 = 8;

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
    /// What a substep runs, built from `params` (and whether there are tools).
    plan: Plan,
    /// The parameters and tool presence the plan was built from.
    plan_key: Option<(Params, bool)>,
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
    /// The springs near the limits, with the proof that the others hold while each
    /// node stays within its room ([`constraints::NearSet`]): the check and the
    /// limit sweeps then read only the near springs. Made for this model; a model
    /// changed in place after the first step (as with the FEM term's per-tet data)
    /// is not seen.
    near: Option<constraints::NearSet>,
    /// Whether the near set is used (on; off only to check that it changes nothing).
    near_on: bool,
    /// Substeps left before the near set may be made again, and the current
    /// back-off: a set replaced within [`NEAR_SHORT`] substeps of being made (a body
    /// in fast motion: a falling block, a fast tool) is not made again for 1, 2, 4,
    /// ... 64 substeps, so that fast motion pays for no more full passes than it
    /// saves; meanwhile the check and the sweeps read every spring.
    near_wait: (u32, u32),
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
        let plan = Plan::new(&params, !contact.tools.is_empty(), false);
        Simulation {
            model,
            params,
            state,
            plan,
            plan_key: None,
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
            near: None,
            near_on: true,
            near_wait: (0, 0),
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
        self.near = None;
        self.near_wait = (0, 0);
        self.wake();
    }

    /// Uses the near set of the limits or not ([`constraints::NearSet`]): off, the
    /// check and the limit sweeps read every spring, with the same result bit for
    /// bit (tested); only slower. For tests and measurements.
    pub fn use_near_set(&mut self, on: bool) {
        self.near_on = on;
        self.near = None;
        self.near_wait = (0, 0);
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
        forces::external::loads_changing(&self.params.loads, t, self.params.dt)
    }

    /// The plan of the current parameters (rebuilt if they changed since the last
    /// step).
    pub fn plan(&mut self) -> &Plan {
        self.refresh_plan();
        &self.plan
    }

    /// Rebuilds the plan when the parameters or the presence of tools changed, and
    /// prepares the per-tet data of a FEM term that is not prepared yet (its
    /// materials again when the material changed).
    fn refresh_plan(&mut self) {
        let has_tools = !self.contact.tools.is_empty();
        if let (Some(mat), None) = (&self.params.fem, &self.fem) {
            // Whether the damping can go into the FEM term depends on its data.
            self.fem = Some(FemTerm::prepare(&self.model, mat));
            self.plan_key = None;
        }
        let current = self
            .plan_key
            .as_ref()
            .is_some_and(|(p, t)| *t == has_tools && *p == self.params);
        if !current {
            let edges_are_springs = self.fem.as_ref().is_some_and(|f| f.edge_spring.is_some());
            self.plan = Plan::new(&self.params, has_tools, edges_are_springs);
            self.plan_key = Some((self.params.clone(), has_tools));
            if !self
                .plan
                .constraints
                .iter()
                .any(|c| matches!(c, Constraint::Bending(_)))
            {
                self.rotation = Matrix3::identity();
            }
            let fused = self.plan.terms.iter().find_map(|t| match t {
                Term::Fem(ft) => ft.damping,
                _ => None,
            });
            if let (Some(mat), Some(fem)) = (&self.params.fem, self.fem.as_mut()) {
                fem.set_material(&self.model, mat);
            }
            if let (Some(b0), Some(fem)) = (fused, self.fem.as_mut()) {
                let h = self.params.dt / self.params.substeps.max(1) as f64;
                fem.set_edge_damping(&self.model, b0, h);
            }
        }
    }

    /// Advances one step of `dt`.
    pub fn step(&mut self) -> StepInfo {
        self.refresh_plan();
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

    /// The implicit solve's evaluation of the FEM material alone at the current
    /// positions: its elastic forces into `out` (zeroed first), in the two fixed halves
    /// of the tetrahedra, keeping each tet's rotation for [`fem::stiffness_product`];
    /// returns the elastic energy.
    fn implicit_fem_forces(&mut self, out: &mut [Vec3]) -> f64 {
        let Some(mat) = self.params.fem else {
            return 0.0;
        };
        let fem = self.fem.as_mut().expect("prepared");
        let tets = &self.model.tets.nodes;
        let nt = tets.len();
        let x = &self.state.x;
        let (ra, rb) = fem.rotation.split_at_mut(nt / 2);
        let (ma, mb) = fem.r.split_at_mut(nt / 2);
        let (dm, vol) = (&fem.dm_inv, &fem.volume);
        let (table, class) = (&fem.materials, &fem.class);
        let fb = &mut self.force_b;
        out.iter_mut().for_each(|v| *v = Vec3::zeros());
        fb.iter_mut().for_each(|v| *v = Vec3::zeros());
        let half = |f: &mut [Vec3],
                    r: std::ops::Range<usize>,
                    q: &mut [[f64; 4]],
                    m: &mut [Matrix3<f64>]| {
            let mats = (&table[..], &class[r.clone()]);
            let (t, d) = (&tets[r.clone()], (&dm[r.clone()], &vol[r]));
            fem::force_range::<true>(mat.model, mats, t, d, q, m, x, f)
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
    /// `elastic` is false (the implicit solve treats them itself): stage 1 of the
    /// plan ([`plan`]), each term timed when profiling.
    fn compute_forces_with(&mut self, elastic: bool) -> Vec3 {
        self.refresh_plan();
        let Simulation {
            plan,
            params,
            model: m,
            state,
            force: f,
            force_b: fb,
            fem,
            pool,
            profile,
            ..
        } = self;
        let h = params.dt / params.substeps.max(1) as f64;
        let (x, v) = (&state.x, &state.v);
        timed(profile, Stage::External, || {
            plan.external
                .apply(&params.loads, state.time, &m.mass, v, f);
            fb.iter_mut().for_each(|b| *b = Vec3::zeros());
        });
        // The internal terms in two fixed halves of the springs and tetrahedra: the
        // first half accumulates into `f`, the second into `force_b`, then
        // `f += force_b`. The halves run one after the other on one thread or side by
        // side on two; the sums are the same either way, so the result does not
        // depend on the thread count (a recording replays bit for bit on any).
        let (ns, nt) = (m.springs.ends.len(), m.tets.nodes.len());
        let ts = nt / 2;
        let lanes = elastic
            && plan
                .terms
                .iter()
                .any(|t| matches!(t, Term::Fem(ft) if ft.uses_node_rows()));
        let (mut sa, mut sb) = match fem.as_mut() {
            Some(ft) => {
                if lanes {
                    // The lane kernel's node rows, once for both halves.
                    timed(profile, Stage::Fem, || {
                        crate::sim::lanes::NodeRow::fill(&mut ft.nodes, &m.mesh.nodes, x, v)
                    });
                    let n = ft.nodes.len();
                    ft.acc
                        .iter_mut()
                        .for_each(|a| a.resize(n, Default::default()));
                }
                let (qa, qb) = ft.rotation.split_at_mut(ts);
                let (ra, rb) = ft.r.split_at_mut(ts);
                let (da, db) = ft.dm_inv.split_at(ts);
                let (va, vb) = ft.volume.split_at(ts);
                let (ba, bb) = ft.blocks.split_at(ft.blocks_a);
                let (ea, eb) = ft
                    .edge_damping
                    .split_at(ft.blocks_a.min(ft.edge_damping.len()));
                let (ka, kb) = ft.class.split_at(ts);
                let (la, lb) = ft.lane_tets.split_at(ts);
                let [aa, ab] = &mut ft.acc;
                (
                    TetState {
                        dm_inv: da,
                        volume: va,
                        rotation: qa,
                        r: ra,
                        lane_tets: la,
                        blocks: ba,
                        edges: ea,
                        materials: &ft.materials,
                        class: ka,
                        nodes: &ft.nodes,
                        acc: aa,
                    },
                    TetState {
                        dm_inv: db,
                        volume: vb,
                        rotation: qb,
                        r: rb,
                        lane_tets: lb,
                        blocks: bb,
                        edges: eb,
                        materials: &ft.materials,
                        class: kb,
                        nodes: &ft.nodes,
                        acc: ab,
                    },
                )
            }
            None => (TetState::empty(), TetState::empty()),
        };
        let inp = Inputs { model: m, x, v, h };
        let clock = profile.is_some();
        let terms = &plan.terms;
        let half = |f: &mut [Vec3],
                    springs: std::ops::Range<usize>,
                    tets: std::ops::Range<usize>,
                    st: &mut TetState| {
            let mut times = StageTimes::default();
            for t in terms {
                if let (false, Term::Fem(ft)) = (elastic, t) {
                    // The implicit solve's elastic forces are its own; damping fused
                    // into the FEM term (never so under backward Euler) still applies.
                    if let Some(b0) = ft.damping {
                        let d = forces::Damping { b0, b1: 0.0 };
                        forces::DampingTerm { damping: d }.apply(&inp, springs.clone(), f);
                    }
                    continue;
                }
                let t0 = clock.then(std::time::Instant::now);
                t.apply(&inp, springs.clone(), tets.clone(), st, f);
                if let Some(t0) = t0 {
                    times.add(t.stage(), t0.elapsed().as_secs_f64());
                }
            }
            times
        };
        let (ta, tb) = both(
            pool,
            || half(f, 0..ns / 2, 0..ts, &mut sa),
            || half(fb, ns / 2..ns, ts..nt, &mut sb),
        );
        if let Some(p) = profile.as_mut() {
            for (s, t) in ta.iter().chain(tb.iter()) {
                p.add(s, t);
            }
        }
        timed(profile, Stage::External, || {
            for (a, b) in f.iter_mut().zip(fb.iter()) {
                *a += b;
            }
        });
        if let Some(k3) = plan.centroid_volume {
            timed(profile, Stage::Volume, || {
                forces::volume_centroid_pass(k3, &m.tets, x, f)
            });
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

    /// One substep of `h`, the `s`-th of `n_sub`: the plan's stages in order
    /// ([`plan`]).
    fn substep(&mut self, h: f64, s: u32, n_sub: u32, info: &mut StepInfo) {
        // 1 and 2. Forces and integration.
        let support_forces = if self.plan.implicit {
            let t = self.profile.is_some().then(std::time::Instant::now);
            let inner = self.profile.map_or(0.0, |p| p.total());
            let support = self.implicit_substep(h, s, n_sub, &mut info.cg_iterations);
            if let (Some(p), Some(t)) = (self.profile.as_mut(), t) {
                // The solve less the force terms it evaluated (timed under theirs).
                let terms = p.total() - inner;
                p.add(Stage::Implicit, t.elapsed().as_secs_f64() - terms);
            }
            support
        } else {
            let support = self.compute_forces();
            let Simulation {
                model: m,
                state,
                force,
                x_before,
                profile,
                ..
            } = self;
            timed(profile, Stage::Integrate, || {
                integrate::symplectic_euler(
                    h,
                    &m.inv_mass,
                    force,
                    &mut state.x,
                    &mut state.v,
                    x_before,
                )
            });
            support
        };
        let Simulation {
            plan,
            model,
            state,
            contact,
            pool,
            x_before,
            rotation,
            support,
            support_step,
            profile,
            near,
            near_on,
            near_wait,
            ..
        } = self;
        if plan.constraints.is_empty() {
            info.quarantined += integrate::quarantine(&mut state.x, &mut state.v, x_before);
            *support_step += support_forces;
            if plan.implicit {
                self.implicit_contact_velocities(h);
            }
            return;
        }
        // 3. Preparation, once per substep.
        *support = Vec3::zeros();
        let mut cx = Sweep {
            pool,
            model,
            x: &mut state.x,
            x_before,
            support,
            contact,
            rotation,
            h,
            substep: s,
            substeps: n_sub,
            near: None,
        };
        for c in &plan.constraints {
            timed(profile, c.prepare_stage(), || c.prepare(&mut cx));
        }
        // 4. Sweeps. The limits come first in the plan, so when the check finds them
        // held at the start of a round, their sweeps would move nothing and are
        // skipped (timed under the length stage). The near set makes the check and
        // the sweeps read only the springs near a limit; the first round makes it
        // again from a full pass when it has aged or grown.
        let limits = plan.limits();
        let mut first = false;
        if let Some(l) = limits {
            first = timed(profile, Stage::Length, || {
                let (sp, w, x, rot) = (&model.springs, &model.inv_mass, &*cx.x, &*cx.rotation);
                let (wait, backoff) = near_wait;
                let full = |l: &constraints::Limits| l.hold(sp, 0..sp.ends.len(), w, x, rot);
                match near.as_mut() {
                    _ if !*near_on => full(&l),
                    Some(n) if n.fresh() && n.usable(&l, rot) => {
                        n.age += 1;
                        l.hold_near(n, sp, w, x, rot)
                    }
                    Some(n) if *wait > 0 || (!n.retired() && n.age < NEAR_SHORT) => {
                        if *wait == 0 {
                            *backoff = (*backoff * 2).clamp(1, 64);
                            *wait = *backoff;
                        }
                        *wait -= 1;
                        n.retire();
                        full(&l)
                    }
                    Some(n) => {
                        if !n.retired() {
                            *backoff = 0;
                        }
                        constraints::NearSet::classify(near, l, sp, w, x, rot)
                    }
                    None => constraints::NearSet::classify(near, l, sp, w, x, rot),
                }
            });
        }
        cx.near = match (limits, near.as_ref()) {
            (Some(l), Some(n)) if n.usable(&l, cx.rotation) => Some(n),
            _ => None,
        };
        let mut converged = false;
        for it in 0..plan.iterations {
            let quick = match (limits, cx.near) {
                _ if it == 0 => first,
                (Some(l), Some(n)) => timed(profile, Stage::Length, || {
                    let (sp, w, x, rot) = (&model.springs, &model.inv_mass, &*cx.x, &*cx.rotation);
                    l.hold_near(n, sp, w, x, rot)
                }),
                _ => false,
            };
            let (mut violated, mut limit_violated) = (0, 0);
            for c in &plan.constraints {
                if quick && c.is_limit() {
                    continue;
                }
                let n = timed(profile, c.stage(), || c.project(&mut cx));
                if c.is_limit() {
                    limit_violated += n;
                }
                violated += n;
            }
            if it == 0 {
                info.limits_before += limit_violated;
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
        // 5. Velocity update and containment.
        timed(profile, Stage::Velocity, || {
            let (w, x, v) = (&model.inv_mass, &mut state.x, &mut state.v);
            info.quarantined += integrate::velocity_update(h, w, x, x_before, v);
        });
        // 6. Reactions.
        if plan
            .constraints
            .iter()
            .any(|c| matches!(c, Constraint::Contact(_)))
        {
            contact.finish_substep(h);
        }
        *support_step += support_forces + *support / (h * h);
        if plan.implicit {
            self.implicit_contact_velocities(h);
        }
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
            (Some(mat), None) => {
                fem::total_energy(mat, &FemTets::prepare(m, mat), &m.tets.nodes, x)
            }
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
