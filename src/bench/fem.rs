//! A small static FEM solver on the same tetrahedral mesh, the physics reference
//! of the accuracy harness: linear elasticity, or a material's own energy.
//!
//! Linear (constant-strain) tetrahedra, isotropic material `(E, nu)`, small strain.
//! Element stiffness `K_e = V B^T D B` (`B` the 6 x 12 strain-displacement matrix from
//! the shape-function gradients, `D` Hooke's matrix in Voigt form). The system
//! `K u = f` with `f` the lumped body force (`rho V g / 4` per node) and point loads,
//! and `u = 0` at fixed nodes, is solved matrix-free by Jacobi-preconditioned
//! conjugate gradients ([`crate::sim::cg`], the implicit step's solver; the product
//! `K u` is summed element by element).
//! Validated against Euler-Bernoulli for a slender cantilever (`tests/fem.rs`).
//!
//! ## With a rigid tool ([`StaticFem::solve_contact`])
//! Frictionless contact against a rigid body, the standard contact of FE codes:
//! no point of the body's surface may be inside the tool. The constraints are
//! `g >= 0`, `g` the depth of the tool at a point, with gradient `J = (w_k n^T)_k`
//! (the point's barycentric weights on its corners, the tool's outward normal),
//! at two kinds of point ([`crate::contact::ContactWorld::tri_gaps`]):
//! - every surface node (weight 1 on itself);
//! - each surface triangle's point deepest in the tool, where it is deeper than
//!   the triangle's corners: the tool between the nodes, as a ball over a face.
//!   A flat tool on a flat face is deepest at a corner or equally deep all over,
//!   so there the nodes alone carry it, one constraint a node.
//!
//! Solved by the augmented Lagrangian method: with a multiplier `lambda >= 0` per
//! point (a node, or a tool and triangle) and the penalty `kappa` (100 mean node
//! stiffnesses), minimise
//! `Pi(u) = W(u) - f . u + sum max(0, lambda + kappa g(u))^2 / (2 kappa)` by
//! Newton's method (each step [`crate::sim::cg::solve_constrained`] with the points
//! as [`crate::sim::cg::Pushed`] springs and, as the elastic part, the element
//! stiffness or, for an energy, the warped stiffness below) and a backtracking
//! line search on `Pi`; then set `lambda = max(0, lambda + kappa g)` and repeat,
//! until no point is inside and every pushing one touches, to 1e-7 of the deepest
//! penetration seen, with the body in equilibrium. The tool's force is minus the
//! sum of `lambda n`. Each Newton loop is taken to a tenth of the distance the
//! multipliers still leave (inexact), the last to a step of 1e-9 of the largest
//! displacement. Each step's CG stops at a relative residual of 0.1 (inexact
//! Newton), and at the caller's tolerance once such a step fails or is that short:
//! the stiff contact springs dominate a step's residual, so a loose step's length
//! says little of the soft modes' balance. The force left unbalanced is reported
//! ([`ContactSolution::residual`]). A solve with every CG to 1e-10 once stopped on
//! the plate press with 3e-4 N unbalanced, 0.5 % of its force (0.0573 N, converged
//! 0.0576 N), and took five times as long on the ball's.
//!
//! An active-set method came before it: nodes inside held on the tool's surface,
//! triangles between them pushed, one let go when its force turned to a pull. It
//! had no merit function, and it cycled: on the common block's 5 mm ball press it
//! alternated between two triangle sets (0.351 and 0.366 N) with 0.3 mm of
//! penetration left after its 60 rounds, and reported 0.351 N, where the converged
//! answer is 0.381 N; at 1 mm it stopped 0.9 % low (0.0502 against 0.0507 N).
//!
//! ## A nonlinear energy ([`StaticFem::nonlinear`])
//! The same rounds with `W` a material's energy of [`crate::sim::fem`] (its force
//! `f_int(X + u)`) and, as each Newton step's matrix, the warped stiffness at the
//! current rotations: quasi-Newton on that energy (for corotated the exact tangent
//! but for the rotations' derivative). Stable Neo-Hookean stiffens in compression;
//! with the small-strain `mu` and `lambda` its steps overshot, so its tangent takes
//! the energy's own `mu'` and `lambda'` (larger). The press reference of a deep
//! press follows the tool's path in steps, each from the last one's solution
//! ([`crate::bench::model_error::press_reference_nonlinear`]).

use crate::mesh::{tet_volume, TetMesh, Vec3};
use nalgebra::{Matrix3, SMatrix, SVector};
use std::collections::HashMap;

type M12 = SMatrix<f64, 12, 12>;
type V12 = SVector<f64, 12>;

/// A static elastic problem on a mesh: linear, or a finite-element energy of
/// [`crate::sim::fem`] ([`StaticFem::nonlinear`]).
pub struct StaticFem {
    ke: Vec<M12>,
    tets: Vec<[u32; 4]>,
    fixed: Vec<bool>,
    /// Jacobi weights: `1 / K_ii` per degree of freedom, 0 at fixed nodes.
    jacobi: Vec<Vec3>,
    /// The energy, when not linear elasticity.
    nonlinear: Option<Nonlinear>,
}

/// A finite-element energy with its per-tet precomputation (the simulation's own,
/// [`crate::sim::fem::FemTets`]: the same discretisation).
struct Nonlinear {
    material: crate::sim::fem::FemMaterial,
    /// The model's tetrahedra, in the order of `fem` (`StaticFem::tets` stays in
    /// the mesh's order, that of the linear element matrices).
    tets: Vec<[u32; 4]>,
    fem: crate::sim::fem::FemTets,
    /// The Lame parameters of the rounds' warped stiffness, per material class of
    /// `fem`: the small-strain ones for corotated; stable Neo-Hookean's own `mu'` and
    /// `lambda'`, larger, since it stiffens in compression and with the small-strain
    /// tangent the rounds overshot and oscillated, while with these they approach
    /// from one side.
    tangent_lame: Vec<(f64, f64)>,
}

/// The state of a nonlinear solve: the tets' rotations at the current positions
/// (warm starts of the polar decomposition, and the warped stiffness's frame).
struct Tangent {
    rot: Vec<[f64; 4]>,
    r: Vec<Matrix3<f64>>,
}

/// The result of a solve.
#[derive(Debug, Clone)]
pub struct FemSolution {
    /// Nodal displacements (m).
    pub u: Vec<Vec3>,
    /// CG iterations used.
    pub iterations: usize,
    /// Final relative residual.
    pub residual: f64,
}

impl StaticFem {
    /// Assembles the element matrices.
    pub fn new(mesh: &TetMesh, e: f64, nu: f64, fixed: &[bool]) -> StaticFem {
        StaticFem::scaled(mesh, e, nu, fixed, None)
    }

    /// [`StaticFem::new`] with the materials of a model's regions: each
    /// tetrahedron's Young's modulus multiplied by its
    /// [`crate::model::Tets::stiffness`] and its own Poisson's ratio where it has
    /// one ([`crate::model::Tets::poisson_ratio`]).
    pub fn scaled(
        mesh: &TetMesh,
        e: f64,
        nu: f64,
        fixed: &[bool],
        regions: Option<&crate::model::Tets>,
    ) -> StaticFem {
        let elasticity = |nu: f64| {
            let lambda = e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu));
            let mu = e / (2.0 * (1.0 + nu));
            let mut d = SMatrix::<f64, 6, 6>::zeros();
            for i in 0..3 {
                for j in 0..3 {
                    d[(i, j)] = lambda;
                }
                d[(i, i)] = lambda + 2.0 * mu;
                d[(i + 3, i + 3)] = mu;
            }
            d
        };
        let d0 = elasticity(nu);
        let n = mesh.nodes.len();
        let mut diag = vec![Vec3::zeros(); n];
        let mut ke = Vec::with_capacity(mesh.tets.len());
        for (ti, t) in mesh.tets.iter().enumerate() {
            let p = t.map(|v| mesh.nodes[v as usize]);
            let scale = regions.and_then(|r| r.stiffness.get(ti)).copied();
            let vol = tet_volume(&p[0], &p[1], &p[2], &p[3]) * scale.unwrap_or(1.0);
            let own = regions.and_then(|r| r.poisson_ratio.get(ti).copied().flatten());
            let d = own.map_or(d0, elasticity);
            // Shape-function gradients: rows of the inverse of [p1-p0, p2-p0, p3-p0]^T.
            let m = Matrix3::from_columns(&[p[1] - p[0], p[2] - p[0], p[3] - p[0]]);
            let inv = m.try_inverse().unwrap_or_else(Matrix3::zeros);
            let g = crate::sim::fem::gradients(&inv);
            let mut b = SMatrix::<f64, 6, 12>::zeros();
            for (a, ga) in g.iter().enumerate() {
                let (gx, gy, gz) = (ga.x, ga.y, ga.z);
                let c = 3 * a;
                b[(0, c)] = gx;
                b[(1, c + 1)] = gy;
                b[(2, c + 2)] = gz;
                b[(3, c)] = gy;
                b[(3, c + 1)] = gx;
                b[(4, c + 1)] = gz;
                b[(4, c + 2)] = gy;
                b[(5, c)] = gz;
                b[(5, c + 2)] = gx;
            }
            let k = b.transpose() * d * b * vol;
            for a in 0..4 {
                for c in 0..3 {
                    diag[t[a] as usize][c] += k[(3 * a + c, 3 * a + c)];
                }
            }
            ke.push(k);
        }
        let jacobi = diag
            .iter()
            .zip(fixed)
            .map(|(d, &f)| {
                if f {
                    Vec3::zeros()
                } else {
                    d.map(|v| if v > 0.0 { 1.0 / v } else { 0.0 })
                }
            })
            .collect();
        StaticFem {
            ke,
            tets: mesh.tets.clone(),
            fixed: fixed.to_vec(),
            jacobi,
            nonlinear: None,
        }
    }

    /// The static problem of `material`'s own energy (corotated or stable
    /// Neo-Hookean) on the model's mesh, for [`StaticFem::solve_contact`]: each
    /// round's residual is `f + f_int(X + u)` with the energy's forces, and its
    /// system matrix the warped stiffness at the current rotations
    /// ([`crate::sim::fem::stiffness_product`]; the Jacobi weights of the linear
    /// problem). That is a quasi-Newton method on the energy; with enough rounds it
    /// converges to the energy's equilibrium with the contact, the converged
    /// nonlinear statics of the material.
    pub fn nonlinear(
        model: &crate::model::Model,
        material: crate::sim::fem::FemMaterial,
    ) -> StaticFem {
        let mut s = StaticFem::scaled(
            &model.mesh,
            material.young_modulus,
            material.poisson_ratio,
            &model.fixed,
            Some(&model.tets),
        );
        let fem = crate::sim::fem::FemTets::prepare(model, &material);
        s.nonlinear = Some(Nonlinear {
            material,
            tets: model.tets.nodes.clone(),
            tangent_lame: fem
                .materials
                .iter()
                .map(|m| match material.model {
                    crate::sim::fem::FemModel::NeoHookean => (m.c.mu, m.c.lambda),
                    crate::sim::fem::FemModel::Corotated => m.lame,
                })
                .collect(),
            fem,
        });
        s
    }

    /// `b = f + f_int(x)` (linear: `f - K u`) with the fixed nodes' rows zeroed,
    /// and the elastic energy at `x`; for an energy also the rotations at `x` into
    /// `tan`.
    fn residual(
        &self,
        f: &[Vec3],
        x: &[Vec3],
        u: &[Vec3],
        tan: &mut Tangent,
        b: &mut [Vec3],
    ) -> f64 {
        let energy = match &self.nonlinear {
            None => {
                self.apply(u, b);
                let e = 0.5 * b.iter().zip(u).map(|(a, c)| a.dot(c)).sum::<f64>();
                for (bi, fi) in b.iter_mut().zip(f) {
                    *bi = fi - *bi;
                }
                e
            }
            Some(nl) => {
                b.copy_from_slice(f);
                crate::sim::fem::force_range::<true>(
                    nl.material.model,
                    nl.fem.materials_of(0..nl.tets.len()),
                    &nl.tets,
                    (&nl.fem.dm_inv, &nl.fem.volume),
                    &mut tan.rot,
                    &mut tan.r,
                    x,
                    b,
                )
            }
        };
        for (bi, &fx) in b.iter_mut().zip(&self.fixed) {
            if fx {
                *bi = Vec3::zeros();
            }
        }
        energy
    }

    /// `out = A p`, the system matrix of a round: `K` (linear), or the warped
    /// stiffness at the rotations of `tan`; the fixed nodes' rows zeroed.
    fn tangent_apply(&self, tan: &Tangent, p: &[Vec3], out: &mut [Vec3]) {
        let Some(nl) = &self.nonlinear else {
            return self.apply(p, out);
        };
        out.iter_mut().for_each(|v| *v = Vec3::zeros());
        crate::sim::fem::stiffness_product(
            |k| nl.tangent_lame[k as usize],
            &nl.fem.class,
            &nl.tets,
            (&nl.fem.dm_inv, &nl.fem.volume, &tan.r),
            p,
            out,
        );
        for (o, f) in out.iter_mut().zip(&self.fixed) {
            if *f {
                *o = Vec3::zeros();
            }
        }
    }

    /// `out = K u` with the fixed nodes' rows zeroed.
    pub fn apply(&self, u: &[Vec3], out: &mut [Vec3]) {
        out.iter_mut().for_each(|v| *v = Vec3::zeros());
        for (k, t) in self.ke.iter().zip(&self.tets) {
            let mut ue = V12::zeros();
            for a in 0..4 {
                ue.fixed_rows_mut::<3>(3 * a).copy_from(&u[t[a] as usize]);
            }
            let fe = k * ue;
            for a in 0..4 {
                out[t[a] as usize] += fe.fixed_rows::<3>(3 * a);
            }
        }
        for (o, f) in out.iter_mut().zip(&self.fixed) {
            if *f {
                *o = Vec3::zeros();
            }
        }
    }

    /// Solves `K u = f` (per-node forces, N) to relative residual `tol`, by
    /// [`crate::sim::cg`].
    pub fn solve(&self, f: &[Vec3], tol: f64, max_iter: usize) -> FemSolution {
        let b: Vec<Vec3> = f
            .iter()
            .zip(&self.fixed)
            .map(|(v, &fx)| if fx { Vec3::zeros() } else { *v })
            .collect();
        let mut u = vec![Vec3::zeros(); b.len()];
        let out = crate::sim::cg::solve(
            |p, ap| self.apply(p, ap),
            &self.jacobi,
            &b,
            &mut u,
            tol,
            max_iter.min(u32::MAX as usize) as u32,
            &mut Default::default(),
        );
        FemSolution {
            u,
            iterations: out.iterations as usize,
            residual: out.residual,
        }
    }
}

/// The relative CG residual of a Newton step (the forcing term of an inexact
/// Newton method) until a step fails (no descent, or the line search finds no
/// lower energy); then the caller's tolerance. A step's direction need not be
/// exact: the stops below, on the step's length and on the penetration, decide
/// how accurate the solution is. On the common block's 5 mm ball press (six-tet)
/// the linear reference took 75 s with every step's CG to 1e-10 (125 steps of
/// about 500 CG iterations each), 14 s at 1e-2 and 7.4 s at 0.1 (157 steps); the
/// Neo-Hookean statics 99 s and 15 s; the same forces to 1e-7.
const NEWTON_FORCING: f64 = 0.1;
/// Newton rounds of one multiplier update end when a step moves no node by more
/// than this fraction of the largest displacement.
const NEWTON_STEP: f64 = 1e-9;
/// The multiplier updates end when no point is inside and every pushing one
/// touches, to this fraction of the deepest penetration seen.
const PENETRATION: f64 = 1e-7;
/// The penalty, in mean stiffnesses of a node.
const KAPPA: f64 = 100.0;
/// At most this many multiplier updates.
const OUTER_ROUNDS: usize = 40;

/// The contact multipliers `lambda` (N), per tool and point (a node thrice, or a
/// triangle's corners).
type Multipliers = HashMap<(u32, [u32; 3]), f64>;

/// The state of a solve with contact at one displacement (module docs).
struct Evaluation {
    x: Vec<Vec3>,
    /// The contact points within reach and their signed depth.
    contacts: Vec<crate::contact::TriContact>,
    /// Each contact's push `max(0, lambda + kappa depth)` (N).
    push: Vec<f64>,
    /// `f + f_int`, fixed rows zeroed.
    internal: Vec<Vec3>,
    /// `internal` plus the pushes, fixed rows zeroed: minus the augmented
    /// energy's gradient.
    total: Vec<Vec3>,
    /// The augmented energy (J).
    merit: f64,
}

impl Evaluation {
    /// How far the multipliers still are from the solution: the deepest point
    /// inside the tool, or the farthest pushing point off its surface (m).
    fn off(&self) -> f64 {
        self.contacts
            .iter()
            .zip(&self.push)
            .map(|(c, p)| if *p > 0.0 { c.depth.abs() } else { c.depth })
            .fold(0.0, f64::max)
    }

    /// `|total|`, the augmented energy's gradient.
    fn force_norm(&self) -> f64 {
        self.total
            .iter()
            .map(|v| v.norm_squared())
            .sum::<f64>()
            .sqrt()
    }

    fn new(n: usize) -> Evaluation {
        Evaluation {
            x: vec![Vec3::zeros(); n],
            contacts: Vec::new(),
            push: Vec::new(),
            internal: vec![Vec3::zeros(); n],
            total: vec![Vec3::zeros(); n],
            merit: 0.0,
        }
    }
}

/// The result of a solve with contact.
#[derive(Debug, Clone)]
pub struct ContactSolution {
    /// Nodal displacements (m).
    pub u: Vec<Vec3>,
    /// Force of the body on the tools, summed (N).
    pub force: Vec3,
    /// Contact points pushing at the end.
    pub held: usize,
    /// Newton steps, over every multiplier update.
    pub rounds: usize,
    /// Deepest remaining penetration (m).
    ///
    /// A solve that ran out of steps leaves it above zero: check it.
    pub penetration: f64,
    /// The force left unbalanced at the end, `|f + f_int + contact|` over the
    /// free nodes (N): check it against `force`.
    pub residual: f64,
}

impl StaticFem {
    /// Solves `K u = f` with the tools of `world` at their poses (module docs):
    /// `x0` the rest positions, `inv_mass` zero at the fixed nodes; each Newton
    /// step's CG to the relative residual [`NEWTON_FORCING`], to `tol` once such a
    /// step fails; at most `max_rounds` steps.
    pub fn solve_contact(
        &self,
        f: &[Vec3],
        x0: &[Vec3],
        world: &mut crate::contact::ContactWorld,
        inv_mass: &[f64],
        tol: f64,
        max_rounds: usize,
    ) -> ContactSolution {
        let u = vec![Vec3::zeros(); x0.len()];
        self.solve_contact_from(u, f, x0, world, inv_mass, tol, max_rounds)
    }

    /// [`StaticFem::solve_contact`] starting from the displacement `u` (a warm
    /// start: the solution at a shallower pose of the tools, for a load path).
    #[allow(clippy::too_many_arguments)]
    pub fn solve_contact_from(
        &self,
        mut u: Vec<Vec3>,
        f: &[Vec3],
        x0: &[Vec3],
        world: &mut crate::contact::ContactWorld,
        inv_mass: &[f64],
        tol: f64,
        max_rounds: usize,
    ) -> ContactSolution {
        use crate::sim::cg;
        let n = x0.len();
        assert_eq!(u.len(), n, "one displacement per node");
        let nt = self.nonlinear.as_ref().map_or(0, |nl| nl.tets.len());
        let mut tan = Tangent {
            rot: vec![[1.0, 0.0, 0.0, 0.0]; nt],
            r: vec![Matrix3::identity(); nt],
        };
        // The penalty: KAPPA mean stiffnesses of a node.
        let free: Vec<f64> = self
            .jacobi
            .iter()
            .filter(|w| w.x > 0.0)
            .map(|w| 1.0 / w.x)
            .collect();
        let kappa = KAPPA * free.iter().sum::<f64>() / free.len().max(1) as f64;
        // The multipliers, per tool and point.
        let mut lambda = Multipliers::new();
        let mut ev = Evaluation::new(n);
        let mut trial = Evaluation::new(n);
        let mut trial_tan = Tangent {
            rot: tan.rot.clone(),
            r: tan.r.clone(),
        };
        let (mut d, mut ut) = (vec![Vec3::zeros(); n], vec![Vec3::zeros(); n]);
        let (mut held_l, mut pushed_l) = (Vec::new(), Vec::new());
        let (mut s, mut hs) = (cg::Scratch::default(), cg::HeldScratch::default());
        let mut rounds = 0;
        let mut scale = 0.0f64;
        let mut penetration = f64::INFINITY;
        'outer: for _ in 0..OUTER_ROUNDS {
            // The farthest a triangle with a multiplier may be and still push.
            let gap = lambda.values().fold(0.0f64, |g, l| g.max(l / kappa));
            self.evaluate(
                &u,
                f,
                x0,
                world,
                inv_mass,
                (&lambda, kappa, gap),
                &mut tan,
                &mut ev,
            );
            scale = ev.contacts.iter().map(|c| c.depth).fold(scale, f64::max);
            // Newton on the augmented energy, a line search on it; each step's CG
            // to NEWTON_FORCING, and to `tol` once a loose step fails.
            let mut forcing = NEWTON_FORCING.max(tol);
            // Whether this update's Newton loop ended at equilibrium (a step of
            // NEWTON_STEP, or no better step found at `tol`), not at the
            // multipliers' distance.
            let mut equilibrium = false;
            loop {
                if rounds >= max_rounds {
                    break 'outer;
                }
                rounds += 1;
                let pushed: Vec<cg::Pushed> = ev
                    .contacts
                    .iter()
                    .zip(&ev.push)
                    .filter(|(_, p)| **p > 0.0)
                    .map(|(c, _)| cg::Pushed {
                        nodes: c.nodes,
                        weights: c.weights,
                        normal: c.normal,
                        depth: c.depth,
                        stiffness: kappa,
                        preload: lambda.get(&(c.tool, c.nodes)).copied().unwrap_or(0.0),
                    })
                    .collect();
                cg::solve_constrained(
                    |p, ap| self.tangent_apply(&tan, p, ap),
                    &self.jacobi,
                    &ev.internal,
                    (&[], &pushed),
                    &mut d,
                    (&mut held_l, &mut pushed_l),
                    forcing,
                    50_000,
                    &mut s,
                    &mut hs,
                );
                // The slope of the augmented energy along d: minus its force's work.
                let slope = -ev
                    .total
                    .iter()
                    .zip(&d)
                    .map(|(r, di)| r.dot(di))
                    .sum::<f64>();
                // Not a descent direction (or NaN): no step to take.
                if slope.is_nan() || slope >= 0.0 {
                    if forcing > tol {
                        forcing = tol;
                        continue;
                    }
                    equilibrium = true;
                    break;
                }
                let mut alpha = 1.0;
                let mut accepted = false;
                trial_tan.rot.clone_from(&tan.rot);
                trial_tan.r.clone_from(&tan.r);
                for _ in 0..40 {
                    for ((t, ui), di) in ut.iter_mut().zip(&u).zip(&d) {
                        *t = ui + di * alpha;
                    }
                    self.evaluate(
                        &ut,
                        f,
                        x0,
                        world,
                        inv_mass,
                        (&lambda, kappa, gap),
                        &mut trial_tan,
                        &mut trial,
                    );
                    // Near the solution the energy's decrease is below its
                    // round-off: a full step that lowers the force is taken too.
                    let flat = (trial.merit - ev.merit).abs() <= 1e-12 * ev.merit.abs();
                    let lower = alpha == 1.0 && flat && trial.force_norm() < ev.force_norm();
                    if trial.merit <= ev.merit + 1e-4 * alpha * slope || lower {
                        accepted = true;
                        break;
                    }
                    alpha *= 0.5;
                }
                if !accepted {
                    if forcing > tol {
                        forcing = tol;
                        continue;
                    }
                    equilibrium = true;
                    break;
                }
                std::mem::swap(&mut u, &mut ut);
                std::mem::swap(&mut ev, &mut trial);
                std::mem::swap(&mut tan, &mut trial_tan);
                let umax = u.iter().map(|v| v.norm()).fold(0.0, f64::max);
                let moved = alpha * d.iter().map(|v| v.norm()).fold(0.0, f64::max);
                // Inexact: to a tenth of the distance the multipliers leave.
                if moved <= NEWTON_STEP * umax {
                    // A loose step's length says little of the soft modes'
                    // balance (the stiff contact springs dominate its residual):
                    // equilibrium is a short step at `tol`.
                    if forcing > tol {
                        forcing = tol;
                        continue;
                    }
                    equilibrium = true;
                    break;
                }
                if moved <= 0.1 * ev.off() {
                    break;
                }
            }
            // The multipliers take the springs' forces (Uzawa).
            lambda.clear();
            for (c, &p) in ev.contacts.iter().zip(&ev.push) {
                if p > 0.0 {
                    *lambda.entry((c.tool, c.nodes)).or_insert(0.0) = p;
                }
            }
            // Done when no point is inside and every pushing one touches (its
            // multiplier would not change), and the last Newton loop ended at
            // equilibrium (a loose loop that ended with the points in place has
            // not balanced the body's interior).
            penetration = ev.contacts.iter().map(|c| c.depth).fold(0.0, f64::max);
            let off = ev.off();
            scale = scale.max(off);
            if equilibrium && off <= PENETRATION * scale.max(1e-12) {
                break;
            }
        }
        let force: Vec3 = ev
            .contacts
            .iter()
            .zip(&ev.push)
            .map(|(c, p)| -c.normal * *p)
            .sum();
        ContactSolution {
            u,
            force,
            held: ev.push.iter().filter(|p| **p > 0.0).count(),
            rounds,
            penetration,
            residual: ev.force_norm(),
        }
    }

    /// The augmented energy at `u` and its force (module docs) into `ev`; the
    /// rotations of `tan` updated.
    #[allow(clippy::too_many_arguments)]
    fn evaluate(
        &self,
        u: &[Vec3],
        f: &[Vec3],
        x0: &[Vec3],
        world: &mut crate::contact::ContactWorld,
        inv_mass: &[f64],
        (lambda, kappa, gap): (&Multipliers, f64, f64),
        tan: &mut Tangent,
        ev: &mut Evaluation,
    ) {
        for ((xi, x0i), ui) in ev.x.iter_mut().zip(x0).zip(u) {
            *xi = x0i + ui;
        }
        world.prepare(&ev.x, &ev.x, inv_mass, 0, 1);
        world.tri_gaps(&ev.x, gap, &mut ev.contacts);
        let elastic = self.residual(f, &ev.x, u, tan, &mut ev.internal);
        let work: f64 = f.iter().zip(u).map(|(a, b)| a.dot(b)).sum();
        ev.push.clear();
        ev.total.copy_from_slice(&ev.internal);
        let mut contact = 0.0;
        for c in &ev.contacts {
            let l = lambda.get(&(c.tool, c.nodes)).copied().unwrap_or(0.0);
            let p = (l + kappa * c.depth).max(0.0);
            contact += p * p / (2.0 * kappa);
            ev.push.push(p);
            for k in 0..3 {
                let i = c.nodes[k] as usize;
                if !self.fixed[i] {
                    ev.total[i] += c.normal * (p * c.weights[k]);
                }
            }
        }
        ev.merit = elastic - work + contact;
    }

    /// The static displacement of a model's mesh under its own weight: lumped gravity
    /// `m_i g` on every node, the model's fixed nodes held (to relative residual
    /// 1e-10).
    pub fn gravity_sag(model: &crate::model::Model, e: f64, nu: f64, g: Vec3) -> FemSolution {
        let f: Vec<Vec3> = model.mass.iter().map(|m| g * *m).collect();
        StaticFem::scaled(&model.mesh, e, nu, &model.fixed, Some(&model.tets))
            .solve(&f, 1e-10, 50_000)
    }
}

/// How far a displacement field is from a reference field on the same mesh.
#[derive(Debug, Clone, Copy)]
pub struct FieldError {
    /// RMS over the nodes of `|u - u_ref|`, relative to the RMS of `|u_ref|`.
    pub rms: f64,
    /// Displacement of the probe node (m): the node nearest the probe point.
    pub probe: Vec3,
    /// The reference's displacement of that node (m).
    pub probe_ref: Vec3,
    /// `|lateral (x, y) difference at the probe| / |reference z at the probe|`: the
    /// sideways drift beyond the reference's, relative to its sag.
    pub drift: f64,
    /// `u_z / u_ref_z - 1` at the probe (sag error).
    pub sag: f64,
}

impl FieldError {
    /// Compares the displacement `x - x0` with `u_ref`, probing at the node nearest
    /// `probe`.
    pub fn of(x: &[Vec3], x0: &[Vec3], u_ref: &[Vec3], probe: Vec3) -> FieldError {
        let n = x.len().max(1) as f64;
        let mut e2 = 0.0;
        let mut r2 = 0.0;
        for ((p, q), r) in x.iter().zip(x0).zip(u_ref) {
            e2 += (p - q - r).norm_squared();
            r2 += r.norm_squared();
        }
        let k = (0..x0.len())
            .min_by(|&a, &b| (x0[a] - probe).norm().total_cmp(&(x0[b] - probe).norm()))
            .unwrap_or(0);
        let u = x
            .get(k)
            .zip(x0.get(k))
            .map(|(p, q)| p - q)
            .unwrap_or_default();
        let ur = u_ref.get(k).copied().unwrap_or_default();
        let d = u - ur;
        FieldError {
            rms: (e2 / n).sqrt() / (r2 / n).sqrt().max(1e-300),
            probe: u,
            probe_ref: ur,
            drift: (d.x * d.x + d.y * d.y).sqrt() / ur.z.abs().max(1e-300),
            sag: u.z / ur.z - 1.0,
        }
    }
}
