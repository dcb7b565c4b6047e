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
//! The position constraints and contact of the step act on the solved positions
//! afterwards, as they act on the explicit prediction.

use super::Simulation;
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
}

impl Simulation {
    /// Stages 1 and 2 of a substep with backward Euler: solves for the positions at
    /// the end of the substep of `h` and sets the velocities. Returns the fixed
    /// nodes' share of the support reaction and adds the CG rounds to `cg_rounds`.
    #[allow(clippy::needless_range_loop)]
    pub(super) fn implicit_substep(&mut self, h: f64, cg_rounds: &mut u32) -> Vec3 {
        let n = self.state.x.len();
        // External forces and damping at the start of the step.
        let support_ext = self.compute_forces_with(false);
        let ip = self.params.implicit;
        let (mu, lambda) = self
            .params
            .fem
            .as_ref()
            .expect("implicit_substep runs for FEM materials")
            .lame();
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
                    let (a, b) = fem.diag_unit[i];
                    Vec3::repeat(1.0 / (self.model.mass[i] / (h * h) + mu * a + (mu + lambda) * b))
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
            if ws.b.iter().all(|v| *v == Vec3::zeros()) {
                break;
            }
            let out = super::cg::solve(
                |p, ap| self.system_product(p, ap, (mu, lambda), inv_h2),
                &ws.jacobi,
                &ws.b,
                &mut ws.d,
                ip.cg_tolerance,
                ip.cg_iterations,
                &mut ws.cg,
            );
            *cg_rounds += out.iterations;
            if !out.residual.is_finite() {
                break;
            }
            // Backtracking on the incremental potential
            // Phi(x) = sum m/(2 h^2) |x - x^|^2 + Psi(x), whose minimum is the step:
            // the full update unless it raises Phi (far from the solution, where the
            // warped stiffness is a poor model of the material's), then halves.
            let phi0 = psi0 + self.kinetic_term(&self.state.x, &ws.xhat, inv_h2);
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
        let c = mat.coefficients();
        let tets = &self.model.tets.nodes;
        let nt = tets.len();
        let half = |r: std::ops::Range<usize>| {
            super::fem::energy_range(
                mat.model,
                &c,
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
    fn system_product(&mut self, p: &[Vec3], ap: &mut [Vec3], lame: (f64, f64), inv_h2: f64) {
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
                lame,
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
