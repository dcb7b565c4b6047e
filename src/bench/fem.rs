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
//! Frictionless node-to-surface contact, the standard contact of FE codes against
//! a rigid body: a node may not be inside the tool, and a node on its surface feels
//! only a normal push. Solved by an active set with the tool's exact geometry:
//! each round takes `x = X + u`, holds every surface node inside the tool or pushed
//! by it in the last round, moving it along the tool's outward normal onto the
//! surface and leaving it free in the tangent plane
//! ([`crate::sim::cg::solve_constrained`], on the residual `f - K u`), and lets go
//! of a node the tool would have to pull. It stops when no node is inside
//! (deeper than 1e-9 of the tool's push) and no held node pulls, or when the
//! force holds still to 1e-6 with the penetration below 1e-3 of the push (an
//! active set cycling among nodes that carry next to no force); the tool's force is
//! minus the sum of the held nodes' normal forces. A triangle the tool penetrates
//! between nodes (none of its corners held) is pushed at its deepest point by a
//! stiff spring whose force carries over from round to round (augmented Lagrangian,
//! [`crate::sim::cg::Pushed`]), until its penetration is gone too; a triangle
//! point the tool pushed in the last round stays in the set wherever it is now, as
//! a held node does, until the tool would have to pull it (else a point pushed
//! exactly onto the surface dropped out, the body sprang back, and on the ball
//! 1.5 mm deep the set stopped on a wrong answer 11 % over the converged one, and
//! at 2 mm never settled). This is Palpate's contact ([`crate::contact`]: nodes,
//! then triangles) solved exactly.
//!
//! ## A nonlinear energy ([`StaticFem::nonlinear`])
//! The same rounds with the residual `f + f_int(X + u)` of a material of
//! [`crate::sim::fem`] and, as each round's system matrix, the warped stiffness at
//! the current rotations: quasi-Newton on that energy, run until a round moves no
//! node by more than 1e-8 of the largest displacement. For the corotated energy
//! (whose exact tangent the warped stiffness is, but for the rotations' derivative)
//! the ball's press on the common block converges in 18 to 400 rounds from 0.5 to
//! 3 mm. Stable Neo-Hookean stiffens in compression; with the small-strain `mu`
//! and `lambda` its rounds overshot and oscillated without settling, so its
//! tangent takes the energy's own `mu'` and `lambda'` (larger): 52 rounds at
//! 1.5 mm. At 5 mm its triangle set still cycles (400 rounds, 0.25 mm of
//! penetration left): check `penetration` and `rounds`.

use crate::mesh::{tet_volume, TetMesh, Vec3};
use nalgebra::{Matrix3, SMatrix, SVector};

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
    /// The Lame parameters of the rounds' warped stiffness: the small-strain ones
    /// for corotated; stable Neo-Hookean's own `mu'` and `lambda'`, larger, since it
    /// stiffens in compression and with the small-strain tangent the rounds
    /// overshot and oscillated, while with these they approach from one side.
    tangent_lame: (f64, f64),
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

    /// [`StaticFem::new`] with each tetrahedron's Young's modulus multiplied by
    /// `stiffness[t]` (a model's regions, [`crate::model::Tets::stiffness`]).
    pub fn scaled(
        mesh: &TetMesh,
        e: f64,
        nu: f64,
        fixed: &[bool],
        stiffness: Option<&[f64]>,
    ) -> StaticFem {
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
        let n = mesh.nodes.len();
        let mut diag = vec![Vec3::zeros(); n];
        let mut ke = Vec::with_capacity(mesh.tets.len());
        for (ti, t) in mesh.tets.iter().enumerate() {
            let p = t.map(|v| mesh.nodes[v as usize]);
            let vol = tet_volume(&p[0], &p[1], &p[2], &p[3]) * stiffness.map_or(1.0, |s| s[ti]);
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
            Some(&model.tets.stiffness),
        );
        let c = material.coefficients();
        s.nonlinear = Some(Nonlinear {
            material,
            tets: model.tets.nodes.clone(),
            fem: crate::sim::fem::FemTets::prepare(model),
            tangent_lame: match material.model {
                crate::sim::fem::FemModel::NeoHookean => (c.mu, c.lambda),
                crate::sim::fem::FemModel::Corotated => material.lame(),
            },
        });
        s
    }

    /// `b = f + f_int(x)` (linear: `f - K u`) with the fixed nodes' rows zeroed;
    /// for an energy also the rotations at `x` into `tan`.
    fn residual(&self, f: &[Vec3], x: &[Vec3], u: &[Vec3], tan: &mut Tangent, b: &mut [Vec3]) {
        match &self.nonlinear {
            None => {
                self.apply(u, b);
                for (bi, fi) in b.iter_mut().zip(f) {
                    *bi = fi - *bi;
                }
            }
            Some(nl) => {
                b.copy_from_slice(f);
                crate::sim::fem::force_range::<true>(
                    nl.material.model,
                    &nl.material.coefficients(),
                    &nl.tets,
                    (&nl.fem.dm_inv, &nl.fem.volume),
                    &mut tan.rot,
                    &mut tan.r,
                    x,
                    b,
                );
            }
        }
        for (bi, &fx) in b.iter_mut().zip(&self.fixed) {
            if fx {
                *bi = Vec3::zeros();
            }
        }
    }

    /// `out = A p`, the system matrix of a round: `K` (linear), or the warped
    /// stiffness at the rotations of `tan`; the fixed nodes' rows zeroed.
    fn tangent_apply(&self, tan: &Tangent, p: &[Vec3], out: &mut [Vec3]) {
        let Some(nl) = &self.nonlinear else {
            return self.apply(p, out);
        };
        out.iter_mut().for_each(|v| *v = Vec3::zeros());
        crate::sim::fem::stiffness_product(
            nl.tangent_lame,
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

/// The result of a solve with contact.
#[derive(Debug, Clone)]
pub struct ContactSolution {
    /// Nodal displacements (m).
    pub u: Vec<Vec3>,
    /// Force of the body on the tools, summed (N).
    pub force: Vec3,
    /// Nodes held and triangle points pushed at the end.
    pub held: usize,
    /// Active-set rounds.
    pub rounds: usize,
    /// Deepest remaining penetration (m).
    pub penetration: f64,
}

impl StaticFem {
    /// Solves `K u = f` with the tools of `world` at their poses (module docs):
    /// `x0` the rest positions, `inv_mass` zero at the fixed nodes; CG to `tol` per
    /// round, at most `max_rounds` rounds.
    pub fn solve_contact(
        &self,
        f: &[Vec3],
        x0: &[Vec3],
        world: &mut crate::contact::ContactWorld,
        inv_mass: &[f64],
        tol: f64,
        max_rounds: usize,
    ) -> ContactSolution {
        use crate::sim::cg::{self, Held};
        let n = x0.len();
        let mut u = vec![Vec3::zeros(); n];
        let mut x = x0.to_vec();
        let mut d = vec![Vec3::zeros(); n];
        let mut b = vec![Vec3::zeros(); n];
        let nt = self.nonlinear.as_ref().map_or(0, |nl| nl.tets.len());
        let mut tan = Tangent {
            rot: vec![[1.0, 0.0, 0.0, 0.0]; nt],
            r: vec![Matrix3::identity(); nt],
        };
        // The last round's largest correction, against the largest displacement (an
        // energy's rounds are quasi-Newton steps: done when they no longer move it).
        let mut step = f64::INFINITY;
        let (mut kept, mut contacts, mut solved) = (Vec::new(), Vec::new(), Vec::new());
        let (mut tris, mut tris_solved, mut kept_tris) = (Vec::new(), Vec::new(), Vec::new());
        let (mut lambda, mut lambda_tri) = (Vec::new(), Vec::<f64>::new());
        // The triangle points' springs: ten times the mean stiffness of a node.
        let free: Vec<f64> = self
            .jacobi
            .iter()
            .filter(|w| w.x > 0.0)
            .map(|w| 1.0 / w.x)
            .collect();
        let kappa = 10.0 * free.iter().sum::<f64>() / free.len().max(1) as f64;
        // Each triangle's force from the last round (the augmented Lagrangian).
        let mut preload: std::collections::HashMap<[u32; 3], f64> = Default::default();
        let (mut s, mut hs) = (cg::Scratch::default(), cg::HeldScratch::default());
        let mut rounds = 0;
        let mut penetration = f64::INFINITY;
        let mut scale = 0.0f64;
        let (mut force, mut last_force) = (Vec3::zeros(), Vec3::zeros());
        for round in 0..max_rounds {
            rounds = round + 1;
            for ((xi, x0i), ui) in x.iter_mut().zip(x0).zip(&u) {
                *xi = x0i + ui;
            }
            world.prepare(&x, inv_mass, 0, 1);
            world.node_contacts(&x, &kept, &mut contacts);
            world.tri_contacts(&x, &contacts, &kept_tris, &mut tris);
            penetration = contacts
                .iter()
                .map(|c| c.depth)
                .chain(tris.iter().map(|t| t.depth))
                .fold(0.0, f64::max);
            let pulling = lambda.iter().any(|l: &f64| *l < 0.0);
            scale = scale.max(penetration);
            let settled = self.nonlinear.is_none() || step <= 1e-8;
            if round > 0 && !pulling && settled && penetration <= 1e-9 * scale.max(1e-12) {
                break;
            }
            // An active set that cycles among nodes carrying next to no force: stop
            // once the force holds still to 1e-6 and the penetration is 1e-3 of the
            // largest seen.
            if round > 2
                && settled
                && (force - last_force).norm() <= 1e-6 * force.norm()
                && penetration <= 1e-3 * scale
            {
                break;
            }
            self.residual(f, &x, &u, &mut tan, &mut b);
            let held: Vec<Held> = contacts
                .iter()
                .map(|c| Held {
                    node: c.node,
                    normal: c.normal,
                    depth: c.depth,
                })
                .collect();
            let pushed: Vec<cg::Pushed> = tris
                .iter()
                .map(|t| cg::Pushed {
                    nodes: t.nodes,
                    weights: t.weights,
                    normal: t.normal,
                    depth: t.depth,
                    stiffness: kappa,
                    preload: preload.get(&t.nodes).copied().unwrap_or(0.0),
                })
                .collect();
            cg::solve_constrained(
                |p, ap| self.tangent_apply(&tan, p, ap),
                &self.jacobi,
                &b,
                (&held, &pushed),
                &mut d,
                (&mut lambda, &mut lambda_tri),
                tol,
                50_000,
                &mut s,
                &mut hs,
            );
            for (ui, di) in u.iter_mut().zip(&d) {
                *ui += di;
            }
            let umax = u.iter().map(|v| v.norm()).fold(0.0, f64::max);
            step = d.iter().map(|v| v.norm()).fold(0.0, f64::max) / umax.max(1e-300);
            kept = contacts
                .iter()
                .zip(&lambda)
                .filter(|(_, l)| **l > 0.0)
                .map(|(c, _)| *c)
                .collect();
            let pushed = tris.iter().zip(&lambda_tri).filter(|(_, l)| **l > 0.0);
            kept_tris = pushed.clone().map(|(t, _)| *t).collect();
            preload = pushed.map(|(t, l)| (t.nodes, *l)).collect();
            std::mem::swap(&mut solved, &mut contacts);
            std::mem::swap(&mut tris_solved, &mut tris);
            last_force = force;
            force = solved
                .iter()
                .zip(&lambda)
                .map(|(c, l)| -c.normal * *l)
                .chain(
                    tris_solved
                        .iter()
                        .zip(&lambda_tri)
                        .map(|(t, l)| -t.normal * *l),
                )
                .sum();
        }
        // `force`: that of the last solve, each held node pushed by lambda along n.
        ContactSolution {
            u,
            force,
            held: solved.len() + tris_solved.len(),
            rounds,
            penetration,
        }
    }

    /// The static displacement of a model's mesh under its own weight: lumped gravity
    /// `m_i g` on every node, the model's fixed nodes held (to relative residual
    /// 1e-10).
    pub fn gravity_sag(model: &crate::model::Model, e: f64, nu: f64, g: Vec3) -> FemSolution {
        let f: Vec<Vec3> = model.mass.iter().map(|m| g * *m).collect();
        StaticFem::scaled(
            &model.mesh,
            e,
            nu,
            &model.fixed,
            Some(&model.tets.stiffness),
        )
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
