//! Per-tetrahedron finite-element materials: corotated linear elasticity and stable
//! Neo-Hookean, on linear (constant-strain) tetrahedra.
//!
//! ## Kinematics
//! For a tetrahedron with corners `x0..x3` and rest corners `X0..X3`,
//! `Ds = [x1 - x0, x2 - x0, x3 - x0]`, `Dm = [X1 - X0, X2 - X0, X3 - X0]`, and the
//! deformation gradient is `F = Ds Dm^-1`, constant over the element. `Dm^-1` and the
//! rest volume `V0` are precomputed once ([`FemTets::prepare`]). With `P = dPsi/dF`
//! the first Piola-Kirchhoff stress of the energy density `Psi`, the element energy is
//! `V0 Psi(F)` and its forces are minus its gradient:
//! `[f1 f2 f3] = -V0 P Dm^-T`, `f0 = -(f1 + f2 + f3)`. The four forces sum to zero
//! (linear momentum) and, `Psi` being rotation invariant, their moments too (angular
//! momentum).
//!
//! ## The energies, one file each
//! - [`corotated`]: corotated linear elasticity (Mueller and Gross 2004), with the
//!   rotation of each tet from the warm-started polar decomposition of [`polar`].
//! - [`neo_hookean`]: stable Neo-Hookean (Smith, de Goes and Kim 2018).
//!
//! A new energy is a file here with its `stress` and `density`, a variant of
//! [`FemModel`], and its arm in [`stress`] and [`energy_density`].
//!
//! ## Lame parameters
//! From Young's modulus `E` and Poisson's ratio `nu`: `mu = E / (2 (1 + nu))`,
//! `lambda = E nu / ((1 + nu)(1 - 2 nu))`.
//!
//! ## The warped stiffness
//! [`stiffness_product`] multiplies a displacement by the corotated stiffness with
//! the rotations frozen, `K = sum_e R_e K0_e R_e^T` (the stiffness warping of Mueller
//! and Gross): `dF = dDs Dm^-1`, `G = R^T dF`, `ds = 2 mu sym(G) + lambda tr(G) I`,
//! `[y1 y2 y3] = V0 R ds Dm^-T`, `y0 = -(y1 + y2 + y3)`. It is symmetric positive
//! semi-definite for every state, the system matrix of the implicit integrator
//! ([`super::implicit`]) for both materials (with the linearised Lame parameters).

pub mod corotated;
pub mod neo_hookean;
pub mod polar;

pub use polar::{extract_rotation, POLAR_ITERATIONS, POLAR_TOLERANCE};

use crate::mesh::Vec3;
use crate::model::Model;
use crate::sim::lanes::{Lanes, LANES};
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// Which finite-element energy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FemModel {
    /// Corotated linear elasticity (Mueller and Gross 2004).
    Corotated,
    /// Stable Neo-Hookean (Smith, de Goes and Kim 2018).
    NeoHookean,
}

/// A finite-element material: the energy and its elastic constants (SI).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FemMaterial {
    /// Energy.
    pub model: FemModel,
    /// Young's modulus (Pa).
    pub young_modulus: f64,
    /// Poisson's ratio (in [0, 0.5)).
    pub poisson_ratio: f64,
}

impl FemMaterial {
    /// The Lame parameters `(mu, lambda)` of `E` and `nu` (Pa), those of linear
    /// elasticity that both energies reduce to at small strain.
    pub fn lame(&self) -> (f64, f64) {
        let (e, nu) = (self.young_modulus, self.poisson_ratio);
        (
            e / (2.0 * (1.0 + nu)),
            e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)),
        )
    }

    /// The coefficients the kernels use.
    pub fn coefficients(&self) -> Coefficients {
        let (mu, lambda) = self.lame();
        match self.model {
            FemModel::Corotated => Coefficients {
                mu,
                lambda,
                alpha: 0.0,
                rest_energy: 0.0,
            },
            FemModel::NeoHookean => {
                let (mu, lambda) = (4.0 / 3.0 * mu, lambda + 5.0 / 6.0 * mu);
                let alpha = 1.0 + 0.75 * mu / lambda;
                Coefficients {
                    mu,
                    lambda,
                    alpha,
                    rest_energy: 0.5 * lambda * (1.0 - alpha) * (1.0 - alpha)
                        - 0.5 * mu * 4f64.ln(),
                }
            }
        }
    }
}

/// The material of a class of tetrahedra ([`FemTets::materials`]): the energy's
/// coefficients and the linear Lame parameters `(mu, lambda)` (Pa), at the scene
/// material's Young's modulus and the class's Poisson's ratio. A tet's own Young's
/// modulus (its region's) enters as the weight [`FemTets::volume`]: the energy is
/// linear in `E` at a fixed Poisson's ratio.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TetMaterial {
    /// The coefficients the kernels use.
    pub c: Coefficients,
    /// `(mu, lambda)` of linear elasticity (the implicit solve's linearisation).
    pub lame: (f64, f64),
}

impl TetMaterial {
    /// The class of `material`.
    pub fn of(material: &FemMaterial) -> TetMaterial {
        TetMaterial {
            c: material.coefficients(),
            lame: material.lame(),
        }
    }
}

/// The constants of one energy as its kernel uses them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coefficients {
    /// `mu` (corotated) or `mu'` (stable Neo-Hookean), Pa.
    pub mu: f64,
    /// `lambda` or `lambda'`, Pa.
    pub lambda: f64,
    /// `alpha` of stable Neo-Hookean (0 for corotated).
    pub alpha: f64,
    /// `Psi(I)` of stable Neo-Hookean, subtracted from its energy (0 for corotated).
    pub rest_energy: f64,
}

/// What the FEM terms precompute per tetrahedron, and the rotations they carry from
/// one evaluation to the next (struct-of-arrays, in the model's tetrahedron order).
#[derive(Debug, Clone, Default)]
pub struct FemTets {
    /// `Dm^-1` of each tetrahedron.
    pub dm_inv: Vec<Matrix3<f64>>,
    /// Rest volume `V0` (m^3) times the tet's stiffness multiplier
    /// ([`crate::model::Tets::stiffness`]): the weight of its energy density. With
    /// regions of different Young's modulus the energy of a tet is
    /// `s V0 Psi(F; mu, lambda)`, the energy at `s mu, s lambda`.
    pub volume: Vec<f64>,
    /// The stiffness multiplier of each tet (1 without regions).
    pub stiffness: Vec<f64>,
    /// The distinct materials of the tets at the last [`FemTets::set_material`]:
    /// the scene's material first, then one per Poisson's ratio that regions have
    /// of their own ([`crate::model::Tets::poisson_ratio`]).
    pub materials: Vec<TetMaterial>,
    /// Which of [`FemTets::materials`] each tet has.
    pub class: Vec<u32>,
    /// The material [`FemTets::materials`] was made from (model, `E` and `nu` as
    /// bits).
    pub material_key: Option<(FemModel, u64, u64)>,
    /// Per node, `sum over its tets of tr(K0_aa) / 3`:
    /// `sum s V0 |g_a|^2 (mu + (mu + lambda) / 3)` with each tet's linear Lame
    /// parameters, the Jacobi preconditioner's share of the stiffness (a trace, so
    /// the same for every rotation).
    pub diag: Vec<f64>,
    /// Warm start of the polar decomposition: a unit quaternion `[w, x, y, z]` per tet.
    pub rotation: Vec<[f64; 4]>,
    /// The rotation matrix of each tet at the last evaluation that stored them (used
    /// by [`stiffness_product`]).
    pub r: Vec<Matrix3<f64>>,
    /// The order in which the lane kernel takes the tets: `lane_order[p]` is the
    /// tet at place `p`. Each half of the step (`0..nt / 2`, `nt / 2..nt`) keeps its
    /// own tets, in [`crate::sim::lanes::block_order`] (blocks of tets that share
    /// no node).
    pub lane_order: Vec<u32>,
    /// The tets' corners in that order (`lane_tets[p]` the corners of tet
    /// `lane_order[p]`), as the lane kernel reads them.
    pub lane_tets: Vec<[u32; 4]>,
    /// `Dm^-1` and the weighted coefficients `s V0 mu'` and `s V0 lambda'` again,
    /// lane by lane in blocks of [`LANES`] tets of [`FemTets::lane_order`], as the
    /// explicit step's stable Neo-Hookean lane kernel loads them (made by
    /// [`FemTets::set_material`]): the blocks of the step's first half of the tets,
    /// then those of the second, each half from its first place (so each may end in
    /// a partial block).
    pub blocks: Vec<TetBlock>,
    /// How many of [`FemTets::blocks`] belong to the first half.
    pub blocks_a: usize,
    /// The spring of each edge of each tet, in [`TET_EDGES`] order, when the springs
    /// are exactly the tets' edges (as [`Model::new`] makes them); `None` otherwise.
    /// With it the seed's damping can run inside the lane kernel
    /// ([`FemTets::set_edge_damping`]).
    pub edge_spring: Option<Vec<[u32; 6]>>,
    /// How many tets share each spring (0 for one no tet has).
    pub tets_per_spring: Vec<u32>,
    /// The damping coefficient of each tet edge, lane by lane in the blocks of
    /// [`FemTets::blocks`]: the coefficient of its spring divided by the number of
    /// tets that share it, so that the tets' shares add up to the spring's force
    /// ([`neo_hookean::force_blocks_damped`]). Empty until
    /// [`FemTets::set_edge_damping`].
    pub edge_damping: Vec<EdgeBlock>,
    /// `(b0, h)` of [`FemTets::edge_damping`], as bits.
    pub edge_damping_key: Option<(u64, u64)>,
    /// The nodes' displacements and velocities in `f32` for the lane kernels,
    /// refilled before each evaluation ([`crate::sim::lanes::NodeRow::fill`]).
    pub nodes: Vec<crate::sim::lanes::NodeRow>,
    /// The lane kernel's per-node sums of each half of the step (sized with
    /// [`FemTets::nodes`]).
    pub acc: [Vec<crate::sim::lanes::NodeForce>; 2],
}

/// The edges of a tet as pairs of its corners, the order of [`EdgeBlock`].
pub const TET_EDGES: [[usize; 2]; 6] = [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]];

/// The damping coefficients (N s/m) of the six edges ([`TET_EDGES`]) of [`LANES`]
/// tets, lane by lane, in `f32`; idle lanes of a partial block are zero.
#[derive(Debug, Clone, Copy)]
pub struct EdgeBlock {
    /// One coefficient per edge.
    pub w: [Lanes; 6],
    /// The tets' rest edge vectors `Dm[3 r + col] = (X_{col+1} - X_0)[r]`, which
    /// the kernel adds the displacement differences to for the current edges.
    pub dm: [Lanes; 9],
}

/// `Dm^-1` (row-major, `b[3 r + c]`) of [`LANES`] tets and their stable
/// Neo-Hookean coefficients weighted by their volume, `V0 mu'` and `V0 lambda'`
/// (with [`FemTets::volume`]'s `V0`, the region's multiple in it), lane by lane, in
/// `f32` (rounded from the `f64` values); idle lanes of a last, partial block
/// repeat its first tet.
#[derive(Debug, Clone, Copy)]
pub struct TetBlock {
    /// `Dm^-1`.
    pub b: [Lanes; 9],
    /// `V0 mu'`.
    pub mu: Lanes,
    /// `V0 lambda'`.
    pub lambda: Lanes,
}

impl TetBlock {
    /// The block of the (1 to [`LANES`]) tets with these `Dm^-1`, `V0` and
    /// coefficients (`c[k]` those of tet `k`).
    #[inline(always)]
    pub fn new(dm: &[Matrix3<f64>], vol: &[f64], c: impl Fn(usize) -> Coefficients) -> TetBlock {
        let mut o = TetBlock {
            b: [Lanes::ZERO; 9],
            mu: Lanes::ZERO,
            lambda: Lanes::ZERO,
        };
        for l in 0..LANES {
            let k = crate::sim::lanes::source(l, dm.len());
            put_lane(&mut o.b, l, &dm[k]);
            let ck = c(k);
            o.mu.0[l] = (vol[k] * ck.mu) as f32;
            o.lambda.0[l] = (vol[k] * ck.lambda) as f32;
        }
        o
    }
}

impl FemTets {
    /// Precomputes `Dm^-1` and `V0` from the model's rest positions, then the
    /// per-tet materials of `material` ([`FemTets::set_material`]). A degenerate
    /// tetrahedron (zero rest volume) gets a zero `Dm^-1` and exerts no force.
    pub fn prepare(model: &Model, material: &FemMaterial) -> FemTets {
        let x = &model.mesh.nodes;
        let nt = model.tets.nodes.len();
        let mut out = FemTets {
            dm_inv: Vec::with_capacity(nt),
            volume: model
                .tets
                .rest_volume
                .iter()
                .zip(&model.tets.stiffness)
                .map(|(v, s)| v * s)
                .collect(),
            stiffness: model.tets.stiffness.clone(),
            materials: Vec::new(),
            class: Vec::new(),
            material_key: None,
            diag: Vec::new(),
            rotation: vec![[1.0, 0.0, 0.0, 0.0]; nt],
            r: vec![Matrix3::identity(); nt],
            lane_order: Vec::new(),
            lane_tets: Vec::new(),
            blocks: Vec::new(),
            blocks_a: 0,
            edge_spring: None,
            tets_per_spring: Vec::new(),
            edge_damping: Vec::new(),
            edge_damping_key: None,
            nodes: Vec::new(),
            acc: [Vec::new(), Vec::new()],
        };
        (out.edge_spring, out.tets_per_spring) = tet_edge_springs(model);
        let tets = &model.tets.nodes;
        (out.lane_order, _) = half_blocks(nt, |r| {
            let first = r.start as u32;
            let order = crate::sim::lanes::block_order(&tets[r]);
            order.into_iter().map(|t| t + first).collect()
        });
        out.lane_tets = out.lane_order.iter().map(|&t| tets[t as usize]).collect();
        for t in &model.tets.nodes {
            let dm = edge_matrix(t, x);
            out.dm_inv
                .push(dm.try_inverse().unwrap_or_else(Matrix3::zeros));
        }
        out.set_material(model, material);
        out
    }

    /// Sets the per-tet materials of `material` ([`FemTets::materials`],
    /// [`FemTets::class`]; a tet whose region has a Poisson's ratio of its own,
    /// [`crate::model::Tets::poisson_ratio`], gets that ratio at the material's
    /// `E`), the lane blocks the lane kernel loads ([`FemTets::blocks`]) and the
    /// preconditioner's weights ([`FemTets::diag`]). Nothing to do when `material`
    /// is the one they were made from.
    pub fn set_material(&mut self, model: &Model, material: &FemMaterial) {
        let key = (
            material.model,
            material.young_modulus.to_bits(),
            material.poisson_ratio.to_bits(),
        );
        if self.material_key == Some(key) {
            return;
        }
        let nt = self.dm_inv.len();
        self.materials = vec![TetMaterial::of(material)];
        let mut ratios: Vec<u64> = vec![material.poisson_ratio.to_bits()];
        self.class = (0..nt)
            .map(
                |t| match model.tets.poisson_ratio.get(t).copied().flatten() {
                    None => 0,
                    Some(nu) => {
                        let k = ratios.iter().position(|&b| b == nu.to_bits());
                        k.unwrap_or_else(|| {
                            ratios.push(nu.to_bits());
                            self.materials.push(TetMaterial::of(&FemMaterial {
                                poisson_ratio: nu,
                                ..*material
                            }));
                            ratios.len() - 1
                        }) as u32
                    }
                },
            )
            .collect();
        self.diag = vec![0.0; model.mesh.nodes.len()];
        for ((t, inv), (&v0, &k)) in model
            .tets
            .nodes
            .iter()
            .zip(&self.dm_inv)
            .zip(self.volume.iter().zip(&self.class))
        {
            let (mu, lambda) = self.materials[k as usize].lame;
            let w = v0.abs() * (mu + (mu + lambda) / 3.0);
            for (a, ga) in gradients(inv).iter().enumerate() {
                self.diag[t[a] as usize] += w * ga.norm_squared();
            }
        }
        let (mats, class) = (&self.materials, &self.class);
        (self.blocks, self.blocks_a) = half_blocks(nt, |r| {
            self.lane_order[r]
                .chunks(LANES)
                .map(|ix| {
                    let d: Vec<Matrix3<f64>> =
                        ix.iter().map(|&t| self.dm_inv[t as usize]).collect();
                    let v: Vec<f64> = ix.iter().map(|&t| self.volume[t as usize]).collect();
                    TetBlock::new(&d, &v, |j| mats[class[ix[j] as usize] as usize].c)
                })
                .collect()
        });
        self.material_key = Some(key);
    }

    /// The materials of the tets of `range`: the class table and their classes.
    pub fn materials_of(&self, range: std::ops::Range<usize>) -> (&[TetMaterial], &[u32]) {
        (&self.materials, &self.class[range])
    }

    /// Sets [`FemTets::edge_damping`] for the linear damping `b0` (N s/m) at the
    /// substep `h`: each spring's coefficient `c = min(b0, cap / h)`, the same as
    /// [`crate::sim::forces::damping::linear_range`]'s, shared out equally among the
    /// tets that have it as an edge. Nothing to do when `(b0, h)` is unchanged;
    /// `false` when the springs are not the tets' edges (no [`FemTets::edge_spring`]).
    pub fn set_edge_damping(&mut self, model: &Model, b0: f64, h: f64) -> bool {
        let Some(edges) = &self.edge_spring else {
            return false;
        };
        let key = (b0.to_bits(), h.to_bits());
        if self.edge_damping_key == Some(key) {
            return true;
        }
        let inv_h = 1.0 / h;
        let coefficient = |s: u32| {
            let s = s as usize;
            let c = crate::sim::forces::damping::capped(b0, model.springs.damping_cap[s], inv_h);
            c / f64::from(self.tets_per_spring[s])
        };
        let rest = &model.mesh.nodes;
        let (blocks, first) = half_blocks(edges.len(), |r| {
            self.lane_order[r]
                .chunks(LANES)
                .map(|ix| {
                    let mut o = EdgeBlock {
                        w: [Lanes::ZERO; 6],
                        dm: [Lanes::ZERO; 9],
                    };
                    for (l, &tet) in ix.iter().enumerate() {
                        let (e, t) = (&edges[tet as usize], &model.tets.nodes[tet as usize]);
                        for (k, &s) in e.iter().enumerate() {
                            o.w[k].0[l] = coefficient(s) as f32;
                        }
                        put_lane(&mut o.dm, l, &edge_matrix(t, rest));
                    }
                    o
                })
                .collect()
        });
        debug_assert_eq!(first, self.blocks_a);
        self.edge_damping = blocks;
        self.edge_damping_key = Some(key);
        true
    }

    /// Forgets the rotations (back to the identity, as at rest).
    pub fn reset(&mut self) {
        self.rotation
            .iter_mut()
            .for_each(|q| *q = [1.0, 0.0, 0.0, 0.0]);
        self.r.iter_mut().for_each(|r| *r = Matrix3::identity());
    }
}

/// The lane blocks of the two halves of `nt` tets (`0..nt / 2`, then `nt / 2..nt`,
/// each from its first tet, as the step splits them), `block` making those of one
/// half; and how many belong to the first. [`FemTets::lane_order`] (a place per
/// tet), [`FemTets::blocks`] and [`FemTets::edge_damping`] are laid out by it, so
/// their halves and blocks line up.
fn half_blocks<T>(nt: usize, block: impl Fn(std::ops::Range<usize>) -> Vec<T>) -> (Vec<T>, usize) {
    let (mut a, b) = (block(0..nt / 2), block(nt / 2..nt));
    let first = a.len();
    a.extend(b);
    (a, first)
}

/// The spring of each tet edge ([`TET_EDGES`] order) and the number of tets at each
/// spring, or `None` for the former when some tet edge is not a spring or some
/// spring is no tet's edge.
fn tet_edge_springs(model: &Model) -> (Option<Vec<[u32; 6]>>, Vec<u32>) {
    let ends = &model.springs.ends;
    let mut count = vec![0u32; ends.len()];
    let Ok(n) = u32::try_from(ends.len()) else {
        return (None, count);
    };
    let key = |a: u32, b: u32| (a.min(b), a.max(b));
    let index: std::collections::HashMap<(u32, u32), u32> = ends
        .iter()
        .zip(0..n)
        .map(|(&[i, j], s)| (key(i, j), s))
        .collect();
    let mut out = Vec::with_capacity(model.tets.nodes.len());
    for t in &model.tets.nodes {
        let mut e = [0u32; 6];
        for (k, &[a, b]) in TET_EDGES.iter().enumerate() {
            let Some(&s) = index.get(&key(t[a], t[b])) else {
                return (None, count);
            };
            e[k] = s;
            count[s as usize] += 1;
        }
        out.push(e);
    }
    if index.len() != ends.len() || count.contains(&0) {
        return (None, count);
    }
    (Some(out), count)
}

/// The shape-function gradients of the four corners (constant over the element):
/// rows of `Dm^-1` for corners 1 to 3, minus their sum for corner 0.
#[inline(always)]
pub fn gradients(dm_inv: &Matrix3<f64>) -> [Vec3; 4] {
    let g1 = dm_inv.row(0).transpose();
    let g2 = dm_inv.row(1).transpose();
    let g3 = dm_inv.row(2).transpose();
    [-(g1 + g2 + g3), g1, g2, g3]
}

#[inline(always)]
fn deformation(t: &[u32; 4], x: &[Vec3], dm_inv: &Matrix3<f64>) -> Matrix3<f64> {
    edge_matrix(t, x) * dm_inv
}

/// The edge vectors of tet `t` at positions `x` as columns, `[x1 - x0, x2 - x0,
/// x3 - x0]` (`Ds`; `Dm` at the rest positions).
#[inline]
pub fn edge_matrix(t: &[u32; 4], x: &[Vec3]) -> Matrix3<f64> {
    let p0 = x[t[0] as usize];
    Matrix3::from_columns(&[
        x[t[1] as usize] - p0,
        x[t[2] as usize] - p0,
        x[t[3] as usize] - p0,
    ])
}

/// Writes `a` into lane `l` of the row-major lanes `m` (`m[3 r + c]`), in `f32`.
#[inline(always)]
pub fn put_lane(m: &mut [Lanes; 9], l: usize, a: &Matrix3<f64>) {
    for r in 0..3 {
        for c in 0..3 {
            m[3 * r + c].0[l] = a[(r, c)] as f32;
        }
    }
}

/// The first Piola-Kirchhoff stress `P(F)` of the energy, and, when `IMPLICIT` (what
/// the implicit solve needs besides), the rotation of `F` (the corotated material
/// always computes it) and the energy density `Psi(F)`; else the identity (stable
/// Neo-Hookean) and 0.
#[inline(always)]
pub fn stress<const IMPLICIT: bool>(
    model: FemModel,
    c: &Coefficients,
    f: &Matrix3<f64>,
    q: &mut [f64; 4],
) -> (Matrix3<f64>, Matrix3<f64>, f64) {
    match model {
        FemModel::Corotated => corotated::stress::<IMPLICIT>(c, f, q),
        FemModel::NeoHookean => neo_hookean::stress::<IMPLICIT>(c, f, q),
    }
}

/// The energy density `Psi(F)` (J/m^3), measured from rest.
pub fn energy_density(model: FemModel, c: &Coefficients, f: &Matrix3<f64>) -> f64 {
    match model {
        FemModel::Corotated => corotated::density(c, f, [1.0, 0.0, 0.0, 0.0], 100),
        FemModel::NeoHookean => neo_hookean::density(c, f.norm_squared(), f.determinant()),
    }
}

/// Accumulates the elastic forces of a range of tetrahedra into `f`, tet by tet (the
/// explicit step's stable Neo-Hookean forces go through the lane kernel
/// [`neo_hookean::force_blocks`] instead); `rot` and `r`
/// are those tets' slices of [`FemTets::rotation`] (updated) and [`FemTets::r`].
/// When `IMPLICIT` it also stores each tet's rotation in `r` (for
/// [`stiffness_product`]) and returns their energy; else it leaves `r` alone and
/// returns 0 (the explicit step needs neither). `mats` are the material classes
/// and those tets' classes ([`FemTets::materials_of`]).
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn force_range<const IMPLICIT: bool>(
    model: FemModel,
    mats: (&[TetMaterial], &[u32]),
    tets: &[[u32; 4]],
    fem: (&[Matrix3<f64>], &[f64]),
    rot: &mut [[f64; 4]],
    r_out: &mut [Matrix3<f64>],
    x: &[Vec3],
    f: &mut [Vec3],
) -> f64 {
    let (dm_inv, vol) = fem;
    let (table, class) = mats;
    let mut energy = 0.0;
    for (k, ((t, bm), &v0)) in tets.iter().zip(dm_inv).zip(vol).enumerate() {
        let fm = deformation(t, x, bm);
        let c = &table[class[k] as usize].c;
        let (p, r, psi) = stress::<IMPLICIT>(model, c, &fm, &mut rot[k]);
        if IMPLICIT {
            energy += v0 * psi;
            r_out[k] = r;
        }
        // [f1 f2 f3] = -V0 P Dm^-T
        let h = p * bm.transpose() * (-v0);
        let (f1, f2, f3) = (h.column(0), h.column(1), h.column(2));
        f[t[0] as usize] -= f1 + f2 + f3;
        f[t[1] as usize] += f1;
        f[t[2] as usize] += f2;
        f[t[3] as usize] += f3;
    }
    energy
}

/// Accumulates `y += K p` over the tetrahedra `tets`: the warped linear stiffness
/// (module docs) with the rotations `r` and each tet's Lame parameters
/// `lame(class[k])` (`(mu, lambda)` of its material class).
#[inline]
pub fn stiffness_product(
    lame: impl Fn(u32) -> (f64, f64),
    class: &[u32],
    tets: &[[u32; 4]],
    fem: (&[Matrix3<f64>], &[f64], &[Matrix3<f64>]),
    p: &[Vec3],
    y: &mut [Vec3],
) {
    let (dm_inv, vol, rs) = fem;
    for ((((t, bm), &v0), r), &k) in tets.iter().zip(dm_inv).zip(vol).zip(rs).zip(class) {
        let (mu, lambda) = lame(k);
        let df = deformation(t, p, bm);
        let g = r.transpose() * df;
        let tr = g.trace();
        let mut ds = (g + g.transpose()) * mu;
        for k in 0..3 {
            ds[(k, k)] += lambda * tr;
        }
        let h = r * ds * bm.transpose() * v0;
        let (y1, y2, y3) = (h.column(0), h.column(1), h.column(2));
        y[t[0] as usize] -= y1 + y2 + y3;
        y[t[1] as usize] += y1;
        y[t[2] as usize] += y2;
        y[t[3] as usize] += y3;
    }
}

/// The elastic energy of the tetrahedra of a range at positions `x` (J), with the
/// rotations warm started from `rot` but not updated, and at most `polar` rounds of
/// the polar decomposition (the implicit solve's line search tries positions near
/// the last evaluated ones, that it may reject).
pub fn energy_range(
    model: FemModel,
    mats: (&[TetMaterial], &[u32]),
    tets: &[[u32; 4]],
    fem: (&[Matrix3<f64>], &[f64]),
    rot: &[[f64; 4]],
    polar: u32,
    x: &[Vec3],
) -> f64 {
    let (dm_inv, vol) = fem;
    let (table, class) = mats;
    let mut e = 0.0;
    for ((((t, bm), &v0), q), &k) in tets.iter().zip(dm_inv).zip(vol).zip(rot).zip(class) {
        let c = &table[k as usize].c;
        let f = deformation(t, x, bm);
        e += v0
            * match model {
                FemModel::Corotated => corotated::density(c, &f, *q, polar),
                FemModel::NeoHookean => energy_density(model, c, &f),
            };
    }
    e
}

/// The elastic energy of the whole body at positions `x` (J), with the materials
/// of `fem` (made from `material` by [`FemTets::set_material`]).
pub fn total_energy(material: &FemMaterial, fem: &FemTets, tets: &[[u32; 4]], x: &[Vec3]) -> f64 {
    tets.iter()
        .zip(&fem.dm_inv)
        .zip(&fem.volume)
        .zip(&fem.class)
        .map(|(((t, bm), v0), &k)| {
            let c = &fem.materials[k as usize].c;
            v0 * energy_density(material.model, c, &deformation(t, x, bm))
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::lanes::{NodeForce, NodeRow};

    /// The bundled scenes' material.
    const NH: FemMaterial = FemMaterial {
        model: FemModel::NeoHookean,
        young_modulus: 5e3,
        poisson_ratio: 0.45,
    };

    #[test]
    fn polar_decomposition_recovers_a_rotation() {
        let r0 = nalgebra::Rotation3::from_scaled_axis(Vec3::new(0.4, -1.1, 2.0)).into_inner();
        let s = Matrix3::new(1.1, 0.05, 0.0, 0.05, 0.9, 0.02, 0.0, 0.02, 1.05);
        let mut q = [1.0, 0.0, 0.0, 0.0];
        let r = extract_rotation(&(r0 * s), &mut q, 200);
        assert!((r - r0).norm() < 1e-8, "{r} vs {r0}");
    }

    #[test]
    fn neo_hookean_is_stress_free_at_rest() {
        let m = FemMaterial {
            model: FemModel::NeoHookean,
            young_modulus: 5e3,
            poisson_ratio: 0.45,
        };
        let c = m.coefficients();
        let mut q = [1.0, 0.0, 0.0, 0.0];
        let (p, _, _) = stress::<false>(FemModel::NeoHookean, &c, &Matrix3::identity(), &mut q);
        assert!(p.norm() < 1e-9 * c.lambda, "{p}");
        assert!(energy_density(FemModel::NeoHookean, &c, &Matrix3::identity()).abs() < 1e-9);
    }

    /// The forces of [`neo_hookean::force_blocks`] (`f32` lanes) and of the per-tet
    /// formula (`f64`) on `tets` at `x`, tet `k` of material `c(k)`, and the largest
    /// of the latter.
    fn lane_and_per_tet_forces(
        c: impl Fn(usize) -> Coefficients,
        rest: &[Vec3],
        tets: &[[u32; 4]],
        x: &[Vec3],
    ) -> (Vec<Vec3>, Vec<Vec3>, f64) {
        let mut dm = Vec::new();
        let mut vol = Vec::new();
        for t in tets {
            let d = edge_matrix(t, rest);
            dm.push(d.try_inverse().unwrap());
            vol.push(d.determinant().abs() / 6.0);
        }
        let blocks: Vec<TetBlock> = dm
            .chunks(LANES)
            .zip(vol.chunks(LANES))
            .enumerate()
            .map(|(i, (d, v))| TetBlock::new(d, v, |j| c(LANES * i + j)))
            .collect();
        let mut want = vec![Vec3::zeros(); x.len()];
        for (k, ((t, b), &v0)) in tets.iter().zip(&dm).zip(&vol).enumerate() {
            let f = deformation(t, x, b);
            let ck = c(k);
            let (p, _, _) =
                stress::<false>(FemModel::NeoHookean, &ck, &f, &mut [1.0, 0.0, 0.0, 0.0]);
            let h = p * b.transpose() * (-v0);
            for a in 0..3 {
                want[t[a + 1] as usize] += h.column(a);
                want[t[0] as usize] -= h.column(a);
            }
        }
        let mut got = vec![Vec3::zeros(); x.len()];
        let mut acc = vec![NodeForce::default(); x.len()];
        let mut rows = Vec::new();
        NodeRow::fill(&mut rows, rest, x, &vec![Vec3::zeros(); x.len()]);
        neo_hookean::force_blocks(tets, &blocks, &rows, &mut acc, &mut got);
        let scale = want.iter().map(|v| v.norm()).fold(0.0, f64::max);
        assert!(scale > 0.0);
        (got, want, scale)
    }

    /// The lane kernels read and write the nodes without a check per access; one
    /// check per call refuses a tet whose node is past the node rows, the forces or
    /// the per-node sums (a panic, not an access out of bounds).
    #[test]
    fn the_lane_kernels_refuse_a_node_past_the_state() {
        let rest = [
            Vec3::zeros(),
            Vec3::x(),
            Vec3::y(),
            Vec3::z(),
            Vec3::new(1.0, 1.0, 1.0),
        ];
        let tets = [[0, 1, 2, 3], [1, 2, 3, 4]];
        let c = NH.coefficients();
        let dm: Vec<Matrix3<f64>> = tets
            .iter()
            .map(|t| edge_matrix(t, &rest).try_inverse().unwrap())
            .collect();
        let blocks = [TetBlock::new(&dm, &[1.0, 1.0], |_| c)];
        let edges = [EdgeBlock {
            w: [Lanes::ZERO; 6],
            dm: [Lanes::ZERO; 9],
        }];
        let run_with = |nodes: &[NodeRow], f: &mut [Vec3], damp: bool, sums: usize| {
            let nodes = nodes.to_vec();
            let mut f = f.to_vec();
            let mut acc = vec![NodeForce::default(); sums];
            std::panic::catch_unwind(move || {
                if damp {
                    neo_hookean::force_blocks_damped(
                        &tets, &blocks, &edges, &nodes, &mut acc, &mut f,
                    )
                } else {
                    neo_hookean::force_blocks(&tets, &blocks, &nodes, &mut acc, &mut f)
                }
            })
            .is_err()
        };
        let run = |nodes: &[NodeRow], f: &mut [Vec3], damp: bool| run_with(nodes, f, damp, 5);
        let mut rows = Vec::new();
        NodeRow::fill(&mut rows, &rest, &rest, &rest);
        let mut f5 = vec![Vec3::zeros(); 5];
        let mut f4 = vec![Vec3::zeros(); 4];
        assert!(!run(&rows, &mut f5, true), "every node in range runs");
        assert!(run(&rows[..4], &mut f5, false), "nodes short");
        assert!(run(&rows, &mut f4, false), "forces short");
        assert!(run(&rows[..4], &mut f5, true), "nodes short, damped");
        assert!(run_with(&rows, &mut f5, true, 4), "sums short");
    }

    /// The lane kernel of the explicit step (blocks of 8 and a partial last block,
    /// in `f32`) gives the forces of the per-tet formula (`f64`) to `f32`'s
    /// round-off, and forces that sum to zero to `f64`'s: 13 irregular tets strongly
    /// deformed (within 1e-5 of the largest force), and the Kuhn tets of a 3 x 2 x 2
    /// grid of 5 mm cells at a uniform strain of 1e-3 moved 0.3 m away (within 2e-4:
    /// `F` is rounded to about 1e-7 in each entry, an absolute strain error); the
    /// irregular tets again with three materials among them, each tet its own
    /// (regions of their own Young's modulus and Poisson's ratio).
    #[test]
    fn neo_hookean_lane_kernel_matches_the_per_tet_forces() {
        let m = NH;
        let c = m.coefficients();
        let mixed = [
            c,
            FemMaterial {
                poisson_ratio: 0.3,
                ..m
            }
            .coefficients(),
            FemMaterial {
                young_modulus: 5e4,
                poisson_ratio: 0.0,
                ..m
            }
            .coefficients(),
        ];
        let rest: Vec<Vec3> = (0..20)
            .map(|i| {
                let t = i as f64;
                Vec3::new((t * 0.7).sin(), (t * 1.3).cos(), t * 0.05)
            })
            .collect();
        let tets: Vec<[u32; 4]> = (0..13u32)
            .map(|k| [k, k + 1 + k % 3, k + 5, k + 7 - k % 2])
            .collect();
        let strong: Vec<Vec3> = rest
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let k = i as f64;
                p * 1.1 + Vec3::new(0.2 * k.cos(), 0.1, -0.3 * (k * 0.3).sin())
            })
            .collect();
        let grid = crate::mesh::generate::box_grid(
            Vec3::zeros(),
            Vec3::new(0.015, 0.01, 0.01),
            [3, 2, 2],
            crate::mesh::generate::CellSplit::Six,
        )
        .unwrap();
        let strain = Matrix3::new(1e-3, 2e-4, 0.0, 0.0, -4e-4, 3e-4, 1e-4, 0.0, 6e-4);
        let small: Vec<Vec3> = grid
            .nodes
            .iter()
            .map(|p| p + strain * p + Vec3::new(0.3, -0.2, 0.1))
            .collect();
        let one = |_: usize| c;
        let three = |k: usize| mixed[(k * 7) % 3];
        // Rest nodes, tets, positions, tolerance, each tet's material.
        type Case<'a> = (
            &'a [Vec3],
            &'a [[u32; 4]],
            &'a [Vec3],
            f64,
            &'a dyn Fn(usize) -> Coefficients,
        );
        let cases: [Case; 3] = [
            (&rest, &tets, &strong, 1e-5, &one),
            (&grid.nodes, &grid.tets, &small, 2e-4, &one),
            (&rest, &tets, &strong, 1e-5, &three),
        ];
        for (rest, tets, x, tol, c) in cases {
            let (got, want, scale) = lane_and_per_tet_forces(c, rest, tets, x);
            for (g, w) in got.iter().zip(&want) {
                assert!(
                    (g - w).norm() <= tol * scale,
                    "{g} vs {w} (scale {scale:e})"
                );
            }
            let sum: Vec3 = got.iter().sum();
            assert!(sum.norm() <= 1e-12 * scale, "sum of the forces {sum}");
        }
    }

    /// A deformed, moving 3 x 2 x 2 Kuhn block as a model (springs from its edges,
    /// masses from a density, so that some damping caps bind at a large `b0`).
    fn moving_block() -> (Model, Vec<Vec3>, Vec<Vec3>) {
        let mesh = crate::mesh::generate::box_grid(
            Vec3::zeros(),
            Vec3::new(0.015, 0.01, 0.01),
            [3, 2, 2],
            crate::mesh::generate::CellSplit::Six,
        )
        .unwrap();
        let model = Model::new(mesh, crate::model::MassSpec::Density(1000.0), &[]).unwrap();
        let strain = Matrix3::new(2e-2, 4e-3, 0.0, 0.0, -8e-3, 6e-3, 2e-3, 0.0, 1.2e-2);
        let x = model.mesh.nodes.iter().map(|p| p + strain * p).collect();
        let v = model
            .mesh
            .nodes
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let k = i as f64;
                Vec3::new((k * 0.9).sin(), (k * 0.4).cos(), 0.3 * k.sin()) * 0.05 + p * 2.0
            })
            .collect();
        (model, x, v)
    }

    /// Tets whose region has a Poisson's ratio of its own get a material class of
    /// that ratio at the material's `E`, the others the material's; a new material
    /// moves the latter and keeps the former; the lane blocks carry each tet's
    /// weighted coefficients and the preconditioner's weights each tet's Lame
    /// parameters.
    #[test]
    fn regions_of_their_own_poisson_ratio_get_their_own_material_class() {
        let (mut model, _, _) = moving_block();
        let nt = model.tets.nodes.len();
        for t in (0..nt).filter(|t| t % 3 == 0) {
            model.tets.poisson_ratio[t] = Some(0.3);
        }
        let mut ft = FemTets::prepare(&model, &NH);
        assert_eq!(ft.materials.len(), 2);
        let own = FemMaterial {
            poisson_ratio: 0.3,
            ..NH
        };
        assert_eq!(ft.materials[0], TetMaterial::of(&NH));
        assert_eq!(ft.materials[1], TetMaterial::of(&own));
        for t in 0..nt {
            assert_eq!(ft.class[t], u32::from(t % 3 == 0), "tet {t}");
        }
        for (p, &t) in ft.lane_order.iter().enumerate() {
            let t = t as usize;
            // Each half keeps its own tets; its blocks start again at its first place.
            assert_eq!(t < nt / 2, p < nt / 2, "place {p}, tet {t}");
            assert_eq!(ft.lane_tets[p], model.tets.nodes[t]);
            let (b, l) = if p < nt / 2 {
                (p / LANES, p % LANES)
            } else {
                (ft.blocks_a + (p - nt / 2) / LANES, (p - nt / 2) % LANES)
            };
            let c = ft.materials[ft.class[t] as usize].c;
            let want = (ft.volume[t] * c.mu) as f32;
            assert_eq!(ft.blocks[b].mu.0[l], want, "tet {t}");
            assert_eq!(ft.blocks[b].lambda.0[l], (ft.volume[t] * c.lambda) as f32);
        }
        let diag = ft.diag.clone();
        assert!(diag.iter().all(|&d| d > 0.0));
        let softer = FemMaterial {
            poisson_ratio: 0.2,
            ..NH
        };
        ft.set_material(&model, &softer);
        assert_eq!(ft.materials[0], TetMaterial::of(&softer));
        assert_eq!(ft.materials[1], TetMaterial::of(&own));
        assert!(ft.diag.iter().zip(&diag).all(|(a, b)| a <= b));
        assert!(ft.diag.iter().zip(&diag).any(|(a, b)| a < b));
        // A region given the material's own ratio shares its class.
        model.tets.poisson_ratio[1] = Some(0.45);
        let ft = FemTets::prepare(&model, &NH);
        assert_eq!((ft.materials.len(), ft.class[1]), (2, 0));
    }

    /// Every spring of a generated block is an edge of some tet and every tet edge a
    /// spring; a model that lost a spring gets no edge map (the damping then stays a
    /// pass of its own).
    #[test]
    fn the_tet_edges_map_onto_the_springs() {
        let (mut model, _, _) = moving_block();
        let ft = FemTets::prepare(&model, &NH);
        let edges = ft
            .edge_spring
            .as_ref()
            .expect("the springs are the tet edges");
        for (t, e) in model.tets.nodes.iter().zip(edges) {
            for (&[a, b], &s) in TET_EDGES.iter().zip(e) {
                let [i, j] = model.springs.ends[s as usize];
                assert!([i, j] == [t[a], t[b]] || [j, i] == [t[a], t[b]]);
            }
        }
        let shared: u32 = ft.tets_per_spring.iter().sum();
        assert_eq!(shared as usize, 6 * model.tets.nodes.len());
        assert!(ft.tets_per_spring.iter().all(|&n| n >= 1));
        model.springs.ends.pop();
        assert!(FemTets::prepare(&model, &NH).edge_spring.is_none());
    }

    /// The lane kernel with the damping inside it gives the elastic lane kernel's
    /// forces plus the linear damping pass's (f64, per spring), caps included, to
    /// `f32`'s round-off; the damping alone sums to zero to `f64`'s.
    #[test]
    fn the_damped_lane_kernel_adds_the_spring_damping() {
        let (model, x, v) = moving_block();
        let material = FemMaterial {
            model: FemModel::NeoHookean,
            young_modulus: 5e3,
            poisson_ratio: 0.45,
        };
        // A b0 at which the caps bind on some springs, not on others.
        let h = 5e-4;
        let caps = &model.springs.damping_cap;
        let (lo, hi) = caps.iter().fold((f64::MAX, 0.0f64), |(a, b), &k| {
            (a.min(k / h), b.max(k / h))
        });
        let b0 = (lo * hi).sqrt();
        assert!(caps.iter().any(|&k| k / h < b0) && caps.iter().any(|&k| k / h > b0));
        let mut ft = FemTets::prepare(&model, &material);
        assert!(ft.set_edge_damping(&model, b0, h));
        let tets = &ft.lane_tets;
        let nt = tets.len();
        let (ta, tb) = tets.split_at(nt / 2);
        let (ba, bb) = ft.blocks.split_at(ft.blocks_a);
        let (ea, eb) = ft.edge_damping.split_at(ft.blocks_a);
        let n = x.len();
        let mut got = vec![Vec3::zeros(); n];
        let mut acc = vec![NodeForce::default(); n];
        let mut rows = Vec::new();
        NodeRow::fill(&mut rows, &model.mesh.nodes, &x, &v);
        neo_hookean::force_blocks_damped(ta, ba, ea, &rows, &mut acc, &mut got);
        neo_hookean::force_blocks_damped(tb, bb, eb, &rows, &mut acc, &mut got);
        let mut elastic = vec![Vec3::zeros(); n];
        neo_hookean::force_blocks(ta, ba, &rows, &mut acc, &mut elastic);
        neo_hookean::force_blocks(tb, bb, &rows, &mut acc, &mut elastic);
        let mut damping = vec![Vec3::zeros(); n];
        let ns = model.springs.ends.len();
        crate::sim::forces::damping::linear_range(
            b0,
            h,
            &model.springs,
            0..ns,
            &x,
            &v,
            &mut damping,
        );
        let scale = damping.iter().map(|d| d.norm()).fold(0.0, f64::max);
        let elastic_scale = elastic.iter().map(|d| d.norm()).fold(0.0, f64::max);
        assert!(scale > 1e-3 * elastic_scale, "the damping is visible");
        for ((g, e), d) in got.iter().zip(&elastic).zip(&damping) {
            let want = e + d;
            assert!(
                (g - want).norm() <= 2e-6 * (scale + elastic_scale),
                "{g} vs {want}"
            );
        }
        let sum: Vec3 = got.iter().sum();
        assert!(
            sum.norm() <= 1e-12 * (scale + elastic_scale),
            "sum of the forces {sum}"
        );
        // The same (b0, h) again is a no-op; a new h makes new shares.
        let before = ft.edge_damping[0].w;
        assert!(ft.set_edge_damping(&model, b0, h));
        assert_eq!(ft.edge_damping[0].w, before);
        assert!(ft.set_edge_damping(&model, b0, 2.0 * h));
        assert_ne!(ft.edge_damping_key, Some((b0.to_bits(), h.to_bits())));
    }
}
