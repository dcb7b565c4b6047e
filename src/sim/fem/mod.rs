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
    /// regions of different Young's modulus (and the one Poisson's ratio) the energy
    /// of a tet is `s V0 Psi(F; mu, lambda)`, the energy at `s mu, s lambda`.
    pub volume: Vec<f64>,
    /// The stiffness multiplier of each tet (1 without regions).
    pub stiffness: Vec<f64>,
    /// Per node, `sum over its tets of tr(K0_aa) / 3` per unit of `(mu, mu + lambda)`:
    /// `(sum V0 |g_a|^2, sum V0 |g_a|^2 / 3)`, the Jacobi preconditioner's share of
    /// the stiffness (a trace, so the same for every rotation).
    pub diag_unit: Vec<(f64, f64)>,
    /// Warm start of the polar decomposition: a unit quaternion `[w, x, y, z]` per tet.
    pub rotation: Vec<[f64; 4]>,
    /// The rotation matrix of each tet at the last evaluation that stored them (used
    /// by [`stiffness_product`]).
    pub r: Vec<Matrix3<f64>>,
    /// `Dm^-1` and `V0` again, lane by lane in blocks of [`LANES`] tets, as the
    /// explicit step's lane kernel loads them: the blocks of the step's first half
    /// of the tets (`0..nt / 2`), then those of the second, each half from its
    /// first tet (so each may end in a partial block).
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
}

/// The edges of a tet as pairs of its corners, the order of [`EdgeBlock`].
pub const TET_EDGES: [[usize; 2]; 6] = [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]];

/// The damping coefficients (N s/m) of the six edges ([`TET_EDGES`]) of [`LANES`]
/// tets, lane by lane, in `f32`; idle lanes of a partial block are zero.
#[derive(Debug, Clone, Copy)]
pub struct EdgeBlock {
    /// One coefficient per edge.
    pub w: [Lanes; 6],
}

/// `Dm^-1` (row-major, `b[3 r + c]`) and `V0` of [`LANES`] tets, lane by lane, in
/// `f32` (rounded from [`FemTets::dm_inv`] and [`FemTets::volume`]); idle lanes of
/// a last, partial block repeat its first tet.
#[derive(Debug, Clone, Copy)]
pub struct TetBlock {
    /// `Dm^-1`.
    pub b: [Lanes; 9],
    /// `V0`.
    pub v0: Lanes,
}

impl TetBlock {
    /// The block of the (1 to [`LANES`]) tets with these `Dm^-1` and `V0`.
    #[inline(always)]
    pub fn new(dm: &[Matrix3<f64>], vol: &[f64]) -> TetBlock {
        let mut o = TetBlock {
            b: [Lanes::ZERO; 9],
            v0: Lanes::ZERO,
        };
        for l in 0..LANES {
            let k = crate::sim::lanes::source(l, dm.len());
            for r in 0..3 {
                for c in 0..3 {
                    o.b[3 * r + c].0[l] = dm[k][(r, c)] as f32;
                }
            }
            o.v0.0[l] = vol[k] as f32;
        }
        o
    }
}

impl FemTets {
    /// Precomputes `Dm^-1`, `V0` and the preconditioner's per-node weights from the
    /// model's rest positions. A degenerate tetrahedron (zero rest volume) gets a zero
    /// `Dm^-1` and exerts no force.
    pub fn prepare(model: &Model) -> FemTets {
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
            diag_unit: vec![(0.0, 0.0); x.len()],
            rotation: vec![[1.0, 0.0, 0.0, 0.0]; nt],
            r: vec![Matrix3::identity(); nt],
            blocks: Vec::new(),
            blocks_a: 0,
            edge_spring: None,
            tets_per_spring: Vec::new(),
            edge_damping: Vec::new(),
            edge_damping_key: None,
        };
        (out.edge_spring, out.tets_per_spring) = tet_edge_springs(model);
        for (t, &v0) in model.tets.nodes.iter().zip(&out.volume) {
            let p = t.map(|k| x[k as usize]);
            let dm = Matrix3::from_columns(&[p[1] - p[0], p[2] - p[0], p[3] - p[0]]);
            let inv = dm.try_inverse().unwrap_or_else(Matrix3::zeros);
            let g = gradients(&inv);
            for (a, ga) in g.iter().enumerate() {
                let d = &mut out.diag_unit[t[a] as usize];
                let s = v0.abs() * ga.norm_squared();
                d.0 += s;
                d.1 += s / 3.0;
            }
            out.dm_inv.push(inv);
        }
        (out.blocks, out.blocks_a) = half_blocks(nt, |r| {
            let (d, v) = (&out.dm_inv[r.clone()], &out.volume[r]);
            d.chunks(LANES)
                .zip(v.chunks(LANES))
                .map(|(d, v)| TetBlock::new(d, v))
                .collect()
        });
        out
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
        let (blocks, first) = half_blocks(edges.len(), |r| {
            edges[r]
                .chunks(LANES)
                .map(|chunk| {
                    let mut o = EdgeBlock {
                        w: [Lanes::ZERO; 6],
                    };
                    for (l, e) in chunk.iter().enumerate() {
                        for (k, &s) in e.iter().enumerate() {
                            o.w[k].0[l] = coefficient(s) as f32;
                        }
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
/// half; and how many belong to the first. [`FemTets::blocks`] and
/// [`FemTets::edge_damping`] are laid out by it, so their blocks line up.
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
    let p0 = x[t[0] as usize];
    let ds = Matrix3::from_columns(&[
        x[t[1] as usize] - p0,
        x[t[2] as usize] - p0,
        x[t[3] as usize] - p0,
    ]);
    ds * dm_inv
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
/// returns 0 (the explicit step needs neither).
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn force_range<const IMPLICIT: bool>(
    model: FemModel,
    c: &Coefficients,
    tets: &[[u32; 4]],
    fem: (&[Matrix3<f64>], &[f64]),
    rot: &mut [[f64; 4]],
    r_out: &mut [Matrix3<f64>],
    x: &[Vec3],
    f: &mut [Vec3],
) -> f64 {
    let (dm_inv, vol) = fem;
    let mut energy = 0.0;
    for (k, ((t, bm), &v0)) in tets.iter().zip(dm_inv).zip(vol).enumerate() {
        let fm = deformation(t, x, bm);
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

/// Accumulates `y += K p` over the tetrahedra of `range`: the warped linear stiffness
/// (module docs) with Lame parameters `(mu, lambda)` and the rotations `r`.
#[inline]
pub fn stiffness_product(
    (mu, lambda): (f64, f64),
    tets: &[[u32; 4]],
    fem: (&[Matrix3<f64>], &[f64], &[Matrix3<f64>]),
    p: &[Vec3],
    y: &mut [Vec3],
) {
    let (dm_inv, vol, rs) = fem;
    for (((t, bm), &v0), r) in tets.iter().zip(dm_inv).zip(vol).zip(rs) {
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
    c: &Coefficients,
    tets: &[[u32; 4]],
    fem: (&[Matrix3<f64>], &[f64]),
    rot: &[[f64; 4]],
    polar: u32,
    x: &[Vec3],
) -> f64 {
    let (dm_inv, vol) = fem;
    let mut e = 0.0;
    for (((t, bm), &v0), q) in tets.iter().zip(dm_inv).zip(vol).zip(rot) {
        let f = deformation(t, x, bm);
        e += v0
            * match model {
                FemModel::Corotated => corotated::density(c, &f, *q, polar),
                FemModel::NeoHookean => energy_density(model, c, &f),
            };
    }
    e
}

/// The elastic energy of the whole body at positions `x` (J).
pub fn total_energy(material: &FemMaterial, fem: &FemTets, tets: &[[u32; 4]], x: &[Vec3]) -> f64 {
    let c = material.coefficients();
    tets.iter()
        .zip(&fem.dm_inv)
        .zip(&fem.volume)
        .map(|((t, bm), v0)| v0 * energy_density(material.model, &c, &deformation(t, x, bm)))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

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
    /// formula (`f64`) on `tets` at `x`, and the largest of the latter.
    fn lane_and_per_tet_forces(
        c: &Coefficients,
        rest: &[Vec3],
        tets: &[[u32; 4]],
        x: &[Vec3],
    ) -> (Vec<Vec3>, Vec<Vec3>, f64) {
        let mut dm = Vec::new();
        let mut vol = Vec::new();
        for t in tets {
            let p = t.map(|k| rest[k as usize]);
            let d = Matrix3::from_columns(&[p[1] - p[0], p[2] - p[0], p[3] - p[0]]);
            dm.push(d.try_inverse().unwrap());
            vol.push(d.determinant().abs() / 6.0);
        }
        let blocks: Vec<TetBlock> = dm
            .chunks(LANES)
            .zip(vol.chunks(LANES))
            .map(|(d, v)| TetBlock::new(d, v))
            .collect();
        let mut want = vec![Vec3::zeros(); x.len()];
        for ((t, b), &v0) in tets.iter().zip(&dm).zip(&vol) {
            let f = deformation(t, x, b);
            let (p, _, _) = stress::<false>(FemModel::NeoHookean, c, &f, &mut [1.0, 0.0, 0.0, 0.0]);
            let h = p * b.transpose() * (-v0);
            for a in 0..3 {
                want[t[a + 1] as usize] += h.column(a);
                want[t[0] as usize] -= h.column(a);
            }
        }
        let mut got = vec![Vec3::zeros(); x.len()];
        neo_hookean::force_blocks(c, tets, &blocks, x, &mut got);
        let scale = want.iter().map(|v| v.norm()).fold(0.0, f64::max);
        assert!(scale > 0.0);
        (got, want, scale)
    }

    /// The lane kernel of the explicit step (blocks of 8 and a partial last block,
    /// in `f32`) gives the forces of the per-tet formula (`f64`) to `f32`'s
    /// round-off, and forces that sum to zero to `f64`'s: 13 irregular tets strongly
    /// deformed (within 1e-5 of the largest force), and the Kuhn tets of a 3 x 2 x 2
    /// grid of 5 mm cells at a uniform strain of 1e-3 moved 0.3 m away (within 2e-4:
    /// `F` is rounded to about 1e-7 in each entry, an absolute strain error).
    #[test]
    fn neo_hookean_lane_kernel_matches_the_per_tet_forces() {
        let m = FemMaterial {
            model: FemModel::NeoHookean,
            young_modulus: 5e3,
            poisson_ratio: 0.45,
        };
        let c = m.coefficients();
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
        for (rest, tets, x, tol) in [
            (&rest, &tets, strong, 1e-5),
            (&grid.nodes, &grid.tets, small, 2e-4),
        ] {
            let (got, want, scale) = lane_and_per_tet_forces(&c, rest, tets, &x);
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

    /// Every spring of a generated block is an edge of some tet and every tet edge a
    /// spring; a model that lost a spring gets no edge map (the damping then stays a
    /// pass of its own).
    #[test]
    fn the_tet_edges_map_onto_the_springs() {
        let (mut model, _, _) = moving_block();
        let ft = FemTets::prepare(&model);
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
        assert!(FemTets::prepare(&model).edge_spring.is_none());
    }

    /// The lane kernel with the damping inside it gives the elastic lane kernel's
    /// forces plus the linear damping pass's (f64, per spring), caps included, to
    /// `f32`'s round-off; the damping alone sums to zero to `f64`'s.
    #[test]
    fn the_damped_lane_kernel_adds_the_spring_damping() {
        let (model, x, v) = moving_block();
        let c = FemMaterial {
            model: FemModel::NeoHookean,
            young_modulus: 5e3,
            poisson_ratio: 0.45,
        }
        .coefficients();
        // A b0 at which the caps bind on some springs, not on others.
        let h = 5e-4;
        let caps = &model.springs.damping_cap;
        let (lo, hi) = caps.iter().fold((f64::MAX, 0.0f64), |(a, b), &k| {
            (a.min(k / h), b.max(k / h))
        });
        let b0 = (lo * hi).sqrt();
        assert!(caps.iter().any(|&k| k / h < b0) && caps.iter().any(|&k| k / h > b0));
        let mut ft = FemTets::prepare(&model);
        assert!(ft.set_edge_damping(&model, b0, h));
        let tets = &model.tets.nodes;
        let nt = tets.len();
        let (ta, tb) = tets.split_at(nt / 2);
        let (ba, bb) = ft.blocks.split_at(ft.blocks_a);
        let (ea, eb) = ft.edge_damping.split_at(ft.blocks_a);
        let n = x.len();
        let mut got = vec![Vec3::zeros(); n];
        neo_hookean::force_blocks_damped(&c, ta, ba, ea, &x, &v, &mut got);
        neo_hookean::force_blocks_damped(&c, tb, bb, eb, &x, &v, &mut got);
        let mut elastic = vec![Vec3::zeros(); n];
        neo_hookean::force_blocks(&c, ta, ba, &x, &mut elastic);
        neo_hookean::force_blocks(&c, tb, bb, &x, &mut elastic);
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
