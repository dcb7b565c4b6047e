//! Backward (implicit) Euler for the finite-element materials: a whole step of
//! `h` in one solve, stable at any `h` for the elastic forces.
//!
//! ## The equations
//! Backward Euler asks for the end positions `x` with
//! `M (x - x_n - h v_n) / h^2 = f_ext + f_int(x)`, i.e. the root of
//! `g(x) = M/h^2 (x - x^) - f_int(x)`, `x^ = x_n + h v_n + h^2 M^-1 f_ext`, with
//! `f_ext` (gravity, loads, drag and the seed's spring damping) taken at the start of
//! the step. It is solved by `newton_iterations` quasi-Newton steps
//! `A d = -g(x)`, `x += d`, starting from `x = x^`, with
//! `A = M/h^2 + sum_e R_e K0_e R_e^T`: the corotated stiffness with the rotations of
//! the current `x` frozen and the small-strain Lame parameters (the stiffness
//! warping of Mueller and Gross 2004; [`super::fem::stiffness_product`]). `A` is
//! symmetric positive definite in every state, so conjugate gradients always
//! apply; it is the exact Jacobian of corotated elasticity up to the derivative of
//! the rotations, and of stable Neo-Hookean at small strain. One iteration is the
//! linearly implicit step of Mueller and Gross; more converge towards the exact
//! backward Euler step. Then `v = (x - x_n) / h`.
//!
//! `A d = -g` is solved matrix-free by conjugate gradients ([`super::cg`]) with a Jacobi
//! preconditioner (the per-node trace of `A`'s diagonal block, the same for every
//! rotation, so precomputed), to a relative residual of `cg_tolerance` or
//! `cg_iterations` rounds. Each update is checked against the incremental potential
//! `Phi(x) = sum m/(2 h^2) |x - x^|^2 + Psi(x)` (backward Euler's step is its
//! minimum): taken whole when it does not raise `Phi`, else halved up to
//! [`LINE_SEARCH_HALVINGS`] times (far from the solution, at large strain or large
//! `h`, where the warped stiffness models the material poorly). Fixed nodes are held (their rows and columns removed).
//! Every sum runs in a fixed order and the products in the two fixed halves of
//! the tetrahedra, so the result is the same bit for bit on one or two threads.
//!
//! ## Contact inside the solve
//! A tool's contact is part of each Newton iteration, not a correction after it
//! (a projection after the solve would move the contact nodes alone, and the force
//! it reports, `m dx / h^2`, would miss the body's elastic response: 40 % off on a
//! press, measured). Before the iterations the contact broad phase runs on `x^`;
//! in each iteration every candidate node inside a tool (and every node its tool
//! pushed in the last round, wherever it is now) is held: it moves by its depth
//! along the tool's outward normal, onto the surface, and freely in the tangent
//! plane (frictionless), by [`super::cg::solve_constrained`]. The line search then
//! runs from the point with the held nodes on the surface, along the free part of
//! the update. The held nodes' normal forces `lambda` (the residual the
//! constraints absorb) are the tool's force; a node its tool would have to pull
//! (`lambda < 0`) is let go in the next round. A point of a surface triangle inside
//! a tool (a tool between nodes) is pushed by a stiff normal spring with the force
//! of the last round as its preload (an augmented Lagrangian,
//! [`super::cg::Pushed`]). Friction is not in the solve: it acts, with the position
//! constraints, on the solved positions afterwards, as on the explicit prediction,
//! and adds its `m dx / h^2`.
//!
//! A triangle point its tool pushed in the last round stays in the set wherever it
//! is now, like a held node ([`crate::contact::ContactWorld::tri_contacts`]), until
//! the tool would have to pull it. And the contact is inelastic: after the substep
//! (and the position constraints' velocity update) a node its tool pushes at the end
//! of the solve, alone or as a corner of a pushed triangle, loses the part of its
//! velocity that moves it away from the tool along the normal
//! ([`Simulation::implicit_contact_velocities`]). Without these a point pushed
//! exactly onto the surface dropped out of the next round and the body sprang back
//! into the tool: on the image mesh the ball's force alternated step by step between
//! 0.0006 and 0.0126 N (the static reference, converged: 0.0033 N; now a steady
//! 0.0031 N), and on the block the straight press had a lateral force of 8.5 % of
//! the normal one (now 1 %; 0.350 N against the 0.351 N of the reference's old
//! active-set solve, which stopped short: converged, linear FEM gives 0.381 N and the
//! Neo-Hookean statics 0.401 N).

use super::cg::{Held, Pushed};
use super::Simulation;
use crate::contact::{NodeContact, TriContact};
use crate::mesh::Vec3;
use serde::{Deserialize, Serialize};

/// Most halvings of the update in the line search of one Newton iteration.
pub const LINE_SEARCH_HALVINGS: u32 = 8;

/// Settings of the implicit solve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImplicitParams {
    /// Quasi-Newton iterations per step (1: the linearly implicit step).
    pub newton_iterations: u32,
    /// Most conjugate-gradient iterations per Newton iteration.
    pub cg_iterations: u32,
    /// Relative residual at which conjugate gradients stop.
    pub cg_tolerance: f64,
}

impl Default for ImplicitParams {
    fn default() -> Self {
        ImplicitParams {
            newton_iterations: 1,
            cg_iterations: 100,
            cg_tolerance: 1e-3,
        }
    }
}

/// Scratch buffers of the implicit solve (kept between steps, so that a step
/// allocates nothing).
#[derive(Debug, Clone, Default)]
pub(super) struct Workspace {
    xhat: Vec<Vec3>,
    fint: Vec<Vec3>,
    /// Right-hand side `-g` of a Newton iteration.
    b: Vec<Vec3>,
    /// Its solution, the update.
    d: Vec<Vec3>,
    /// The line search's trial positions.
    trial: Vec<Vec3>,
    /// Jacobi weights: `1 / (m/h^2 + diagonal of K)` per node (0 for fixed nodes).
    jacobi: Vec<Vec3>,
    cg: super::cg::Scratch,
    held_cg: super::cg::HeldScratch,
    /// Node contacts of the current round, and of the last (kept where pushed).
    contacts: Vec<NodeContact>,
    kept: Vec<NodeContact>,
    held: Vec<Held>,
    lambda: Vec<f64>,
    tris: Vec<TriContact>,
    /// The triangle points of the last round that their tool pushed.
    kept_tris: Vec<TriContact>,
    pushed: Vec<Pushed>,
    pushed_last: Vec<Pushed>,
    lambda_pushed: Vec<f64>,
}

impl Simulation {
    /// Stages 1 and 2 of substep `s` of `n_sub` with backward Euler, contact
    /// included: solves for the positions at the end of the substep of `h` and sets
    /// the velocities. Returns the fixed nodes' share of the support reaction and
    /// adds the CG rounds to `cg_rounds`.
    #[allow(clippy::needless_range_loop)]
    pub(super) fn implicit_substep(
        &mut self,
        h: f64,
        s: u32,
        n_sub: u32,
        cg_rounds: &mut u32,
    ) -> Vec3 {
        let n = self.state.x.len();
        // External forces and damping at the start of the step.
        let support_ext = self.compute_forces_with(false);
        let ip = self.params.implicit;
        let mut ws = std::mem::take(&mut self.implicit);
        for b in [
            &mut ws.xhat,
            &mut ws.fint,
            &mut ws.b,
            &mut ws.d,
            &mut ws.trial,
        ] {
            b.resize(n, Vec3::zeros());
        }
        ws.jacobi.resize(n, Vec3::zeros());
        {
            let fem = self.fem.as_ref().expect("prepared by compute_forces_with");
            for i in 0..n {
                ws.jacobi[i] = if self.model.inv_mass[i] > 0.0 {
                    Vec3::repeat(1.0 / (self.model.mass[i] / (h * h) + fem.diag[i]))
                } else {
                    Vec3::zeros()
                };
            }
        }
        let inv_h2 = 1.0 / (h * h);
        {
            let (x, v) = (&mut self.state.x, &self.state.v);
            for i in 0..n {
                self.x_before[i] = x[i];
                let w = self.model.inv_mass[i];
                ws.xhat[i] = if w > 0.0 {
                    x[i] + v[i] * h + self.force[i] * (h * h * w)
                } else {
                    x[i]
                };
                x[i] = ws.xhat[i];
            }
        }
        let tools = !self.contact.tools.is_empty();
        // Triangle points are pushed by springs a hundred times a node's stiffness
        // in the system (its mass over h^2 and its elastic stiffness).
        let kappa = {
            let (sum, count) = ws
                .jacobi
                .iter()
                .filter(|w| w.x > 0.0)
                .fold((0.0, 0usize), |(s, c), w| (s + 1.0 / w.x, c + 1));
            100.0 * sum / count.max(1) as f64
        };
        if tools {
            self.contact
                .prepare(&ws.xhat, &ws.xhat, &self.model.inv_mass, s, n_sub);
        }
        // The contacts kept from the last substep: those their tool pushed.
        let mut solved_contacts = false;
        for _ in 0..ip.newton_iterations.max(1) {
            // g = M/h^2 (x - x^) - f_int(x); the right-hand side is -g.
            let psi0 = self.implicit_fem_forces(&mut ws.fint);
            let x = &self.state.x;
            for i in 0..n {
                ws.b[i] = if self.model.inv_mass[i] > 0.0 {
                    ws.fint[i] - (x[i] - ws.xhat[i]) * (self.model.mass[i] * inv_h2)
                } else {
                    Vec3::zeros()
                };
            }
            // The nodes held this round: inside a tool, or pushed by it last round.
            ws.held.clear();
            if tools {
                let kept: Vec<NodeContact> = std::mem::take(&mut ws.kept);
                self.contact.node_contacts(x, &kept, &mut ws.contacts);
                ws.kept = kept;
                ws.held.extend(ws.contacts.iter().map(|c| Held {
                    node: c.node,
                    normal: c.normal,
                    depth: c.depth,
                }));
                let kept_tris = std::mem::take(&mut ws.kept_tris);
                self.contact
                    .tri_contacts(x, &ws.contacts, &kept_tris, &mut ws.tris);
                ws.kept_tris = kept_tris;
                // Each point keeps the force it had in the last round (augmented
                // Lagrangian): a second Newton iteration drives it to the surface.
                std::mem::swap(&mut ws.pushed, &mut ws.pushed_last);
                let (last, lp) = (&ws.pushed_last, &ws.lambda_pushed);
                ws.pushed.clear();
                ws.pushed.extend(ws.tris.iter().map(|t| {
                    let preload = last
                        .iter()
                        .zip(lp)
                        .find(|(p, _)| p.nodes == t.nodes)
                        .map_or(0.0, |(_, l)| l.max(0.0));
                    Pushed {
                        nodes: t.nodes,
                        weights: t.weights,
                        normal: t.normal,
                        depth: t.depth,
                        stiffness: kappa,
                        preload,
                    }
                }));
            }
            if ws.held.is_empty()
                && ws.pushed.is_empty()
                && ws.b.iter().all(|v| *v == Vec3::zeros())
            {
                break;
            }
            let out = if ws.held.is_empty() && ws.pushed.is_empty() {
                super::cg::solve(
                    |p, ap| self.system_product(p, ap, inv_h2),
                    &ws.jacobi,
                    &ws.b,
                    &mut ws.d,
                    ip.cg_tolerance,
                    ip.cg_iterations,
                    &mut ws.cg,
                )
            } else {
                let mut lam = std::mem::take(&mut ws.lambda);
                let mut lam_p = std::mem::take(&mut ws.lambda_pushed);
                let out = super::cg::solve_constrained(
                    |p, ap| self.system_product(p, ap, inv_h2),
                    &ws.jacobi,
                    &ws.b,
                    (&ws.held, &ws.pushed),
                    &mut ws.d,
                    (&mut lam, &mut lam_p),
                    ip.cg_tolerance,
                    ip.cg_iterations,
                    &mut ws.cg,
                    &mut ws.held_cg,
                );
                ws.lambda = lam;
                ws.lambda_pushed = lam_p;
                out
            };
            *cg_rounds += out.iterations;
            if !out.residual.is_finite() {
                break;
            }
            // The held nodes go onto the tool's surface; the line search runs from
            // there along the free part of the update.
            let mut phi0 = psi0 + self.kinetic_term(&self.state.x, &ws.xhat, inv_h2);
            if !ws.held.is_empty() || !ws.pushed.is_empty() {
                for hd in &ws.held {
                    let i = hd.node as usize;
                    let dc = hd.normal * hd.depth;
                    self.state.x[i] += dc;
                    ws.d[i] -= dc;
                }
                phi0 = self.incremental_potential(&self.state.x, &ws.xhat, inv_h2);
                solved_contacts = true;
                // Next round keeps the nodes and triangle points their tool pushed.
                ws.kept.clear();
                ws.kept.extend(
                    ws.contacts
                        .iter()
                        .zip(&ws.lambda)
                        .filter(|(_, l)| **l > 0.0)
                        .map(|(c, _)| *c),
                );
                ws.kept_tris.clear();
                ws.kept_tris.extend(
                    ws.tris
                        .iter()
                        .zip(&ws.lambda_pushed)
                        .filter(|(_, l)| **l > 0.0)
                        .map(|(c, _)| *c),
                );
            } else {
                ws.kept.clear();
                ws.kept_tris.clear();
                ws.lambda.clear();
                ws.lambda_pushed.clear();
            }
            // Backtracking on the incremental potential
            // Phi(x) = sum m/(2 h^2) |x - x^|^2 + Psi(x), whose minimum is the step:
            // the full update unless it raises Phi (far from the solution, where the
            // warped stiffness is a poor model of the material's), then halves.
            let mut alpha = 1.0;
            let mut accepted = false;
            for _ in 0..LINE_SEARCH_HALVINGS {
                for i in 0..n {
                    ws.trial[i] = self.state.x[i] + ws.d[i] * alpha;
                }
                let phi = self.incremental_potential(&ws.trial, &ws.xhat, inv_h2);
                if phi <= phi0 || !phi0.is_finite() {
                    accepted = phi.is_finite();
                    break;
                }
                alpha *= 0.5;
            }
            if !accepted {
                break;
            }
            std::mem::swap(&mut self.state.x, &mut ws.trial);
        }
        if solved_contacts {
            self.contact
                .add_held_forces(&ws.contacts, &ws.lambda, &self.state.x);
            self.contact
                .add_pushed_forces(&ws.tris, &ws.lambda_pushed, &self.state.x);
        }
        let mut support = support_ext;
        for (i, &fixed) in self.model.fixed.iter().enumerate() {
            if fixed {
                support -= ws.fint[i];
            }
        }
        let (x, v) = (&self.state.x, &mut self.state.v);
        for i in 0..n {
            if self.model.inv_mass[i] > 0.0 {
                v[i] = (x[i] - self.x_before[i]) / h;
            }
        }
        self.implicit = ws;
        support
    }

    /// Inelastic contact after a backward Euler substep of `h` (and after the
    /// velocity update of the position constraints): each node its tool pushed at
    /// the end of the solve moves with the tool along the normal, so the push that
    /// took it onto the surface is not carried into the next step as a velocity away
    /// from it.
    pub(super) fn implicit_contact_velocities(&mut self, h: f64) {
        let ws = &self.implicit;
        let (x, v) = (&self.state.x, &mut self.state.v);
        let held = ws
            .contacts
            .iter()
            .zip(&ws.lambda)
            .filter(|(_, l)| **l > 0.0)
            .map(|(c, _)| (c.tool, c.node, c.normal));
        let pushed = ws
            .tris
            .iter()
            .zip(&ws.lambda_pushed)
            .filter(|(_, l)| **l > 0.0)
            .flat_map(|(t, _)| t.nodes.map(|k| (t.tool, k, t.normal)));
        for (tool, node, normal) in held.chain(pushed) {
            let i = node as usize;
            if self.model.inv_mass[i] > 0.0 {
                let vt = self.contact.tool_velocity_at(tool, &x[i], h);
                let vn = normal.dot(&(v[i] - vt));
                if vn > 0.0 {
                    v[i] -= normal * vn;
                }
            }
        }
    }

    /// `sum m/(2 h^2) |x - x^|^2` over the free nodes.
    fn kinetic_term(&self, x: &[Vec3], xhat: &[Vec3], inv_h2: f64) -> f64 {
        let mut phi = 0.0;
        for i in 0..x.len() {
            if self.model.inv_mass[i] > 0.0 {
                phi += 0.5 * self.model.mass[i] * inv_h2 * (x[i] - xhat[i]).norm_squared();
            }
        }
        phi
    }

    /// `Phi(x) = sum m/(2 h^2) |x - x^|^2 + Psi(x)` over the free nodes and all tets,
    /// the rotations of a trial point by one Newton round of the polar decomposition
    /// from those of the last force evaluation (quadratic convergence: enough near
    /// it; a poor trial far from it only makes the search halve once more).
    fn incremental_potential(&self, x: &[Vec3], xhat: &[Vec3], inv_h2: f64) -> f64 {
        let phi = self.kinetic_term(x, xhat, inv_h2);
        let (Some(mat), Some(fem)) = (self.params.fem.as_ref(), self.fem.as_ref()) else {
            return phi;
        };
        let tets = &self.model.tets.nodes;
        let nt = tets.len();
        let half = |r: std::ops::Range<usize>| {
            super::fem::energy_range(
                mat.model,
                fem.materials_of(r.clone()),
                &tets[r.clone()],
                (&fem.dm_inv[r.clone()], &fem.volume[r.clone()]),
                &fem.rotation[r],
                1,
                x,
            )
        };
        let (a, b) = super::both(&self.pool, || half(0..nt / 2), || half(nt / 2..nt));
        phi + a + b
    }

    /// `ap = (M/h^2 + K) p` on the free nodes, 0 on the fixed ones; `K` over the two
    /// fixed halves of the tetrahedra (side by side on two threads).
    fn system_product(&mut self, p: &[Vec3], ap: &mut [Vec3], inv_h2: f64) {
        let fem = self.fem.as_ref().expect("prepared");
        let tets = &self.model.tets.nodes;
        let nt = tets.len();
        let fb = &mut self.force_b;
        for y in ap.iter_mut() {
            *y = Vec3::zeros();
        }
        for y in fb.iter_mut() {
            *y = Vec3::zeros();
        }
        let half = |y: &mut [Vec3], r: std::ops::Range<usize>| {
            super::fem::stiffness_product(
                |k| fem.materials[k as usize].lame,
                &fem.class[r.clone()],
                &tets[r.clone()],
                (&fem.dm_inv[r.clone()], &fem.volume[r.clone()], &fem.r[r]),
                p,
                y,
            )
        };
        super::both(&self.pool, || half(ap, 0..nt / 2), || half(fb, nt / 2..nt));
        for i in 0..ap.len() {
            ap[i] = if self.model.inv_mass[i] > 0.0 {
                ap[i] + fb[i] + p[i] * (self.model.mass[i] * inv_h2)
            } else {
                Vec3::zeros()
            };
        }
    }
}
