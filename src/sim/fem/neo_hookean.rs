//! Stable Neo-Hookean (Smith, de Goes and Kim 2018).
//!
//! `Psi = mu'/2 (I_C - 3) + lambda'/2 (J - alpha)^2 - mu'/2 ln(I_C + 1)`, with
//! `I_C = |F|^2`, `J = det F`, `alpha = 1 + 3 mu' / (4 lambda')` (no stress at rest),
//! `P = mu' (1 - 1/(I_C + 1)) F + lambda' (J - alpha) dJ/dF`,
//! `dJ/dF = [f2 x f3, f3 x f1, f1 x f2]` (`f_i` the columns of `F`). It is defined
//! and smooth for every `F`, inverted ones included (no `ln J`). Its linearisation at
//! rest is linear elasticity with `mu = 3 mu'/4` and `lambda = lambda' - 5 mu'/8`, so
//! the scene's Lame parameters map to `mu' = 4 mu / 3`, `lambda' = lambda + 5 mu / 6`
//! (the paper's section 3.4); the rest energy `Psi(I)` is subtracted so that a body
//! at rest stores none.
//!
//! The lane kernel takes `lambda' (J - alpha) = lambda' (J - 1) - 3 mu' / 4`, so that
//! each tet needs only its two weighted coefficients `V0 mu'` and `V0 lambda'`
//! ([`TetBlock`]; regions of their own Young's modulus and Poisson's ratio differ in
//! both), and the stress at rest is zero in `f32` too (`3/4` and `1 - 1/4` are
//! exact).

use super::polar::{extract_rotation, POLAR_ITERATIONS};
use super::{Coefficients, EdgeBlock, TetBlock};
use crate::mesh::Vec3;
use crate::sim::lanes::{array, dot3, simd, source, Lanes, LANES};
use nalgebra::Matrix3;

#[inline(always)]
fn cofactor(f: &Matrix3<f64>) -> Matrix3<f64> {
    let (f1, f2, f3) = (f.column(0), f.column(1), f.column(2));
    Matrix3::from_columns(&[f2.cross(&f3), f3.cross(&f1), f1.cross(&f2)])
}

/// `P(F)`, and when `IMPLICIT` the rotation of `F` (for the warped stiffness; `q`
/// its warm start, updated) and `Psi(F)`; else the identity and 0.
#[inline(always)]
pub fn stress<const IMPLICIT: bool>(
    c: &Coefficients,
    f: &Matrix3<f64>,
    q: &mut [f64; 4],
) -> (Matrix3<f64>, Matrix3<f64>, f64) {
    let ic = f.norm_squared();
    let j = f.determinant();
    let p = f * (c.mu * (1.0 - 1.0 / (ic + 1.0))) + cofactor(f) * (c.lambda * (j - c.alpha));
    if IMPLICIT {
        let r = extract_rotation(f, q, POLAR_ITERATIONS);
        (p, r, density(c, ic, j))
    } else {
        (p, Matrix3::identity(), 0.0)
    }
}

/// The energy density from `I_C = |F|^2` and `J = det F`, measured from rest.
#[inline(always)]
pub fn density(c: &Coefficients, ic: f64, j: f64) -> f64 {
    0.5 * c.mu * (ic - 3.0) + 0.5 * c.lambda * (j - c.alpha).powi(2)
        - 0.5 * c.mu * (ic + 1.0).ln()
        - c.rest_energy
}

simd! {
    /// The explicit step's stable Neo-Hookean forces of the tetrahedra `tets` into
    /// `f`: `[f1 f2 f3] = -V0 P(F) Dm^-T`, `f0 = -(f1 + f2 + f3)`, in blocks of
    /// [`LANES`] tets computed lane by lane in `f32` ([`crate::sim::lanes`]),
    /// scattered in tet order (added to `f` in `f64`). `blocks[k]` holds `Dm^-1`,
    /// `V0 mu'` and `V0 lambda'` of `tets[LANES k ..]` (each tet its own material). Each block's edge vectors `x_a - x_0` are taken in
    /// `f64`, rounded to `f32`, and gathered one block ahead, into the other of two
    /// staging buffers, so that the vector loads of a block never wait on the scalar
    /// stores that gathered it.
    ///
    /// What `f32` costs: the edge vectors and `Dm^-1` carry a relative rounding of
    /// 6e-8, so `F` is off by about 1e-7 in each entry, an absolute strain error:
    /// 1e-5 of the stress at the strain of 1 % a soft organ sags under its weight,
    /// 0.1 % of it at a strain of 1e-4. The momentum stays exact as before (`f0` is
    /// minus the sum of the others, the same `f64` values), and the result is the
    /// same bit for bit on every instruction set (module docs of the lanes).
    pub fn force_blocks(
        tets: &[[u32; 4]],
        blocks: &[TetBlock],
        x: &[Vec3],
        f: &mut [Vec3],
    ) {
        run::<false>(tets, blocks, &[], x, &[], f)
    }
}

simd! {
    /// [`force_blocks`] with the seed's linear spring damping (MODEL.md 2.2) in the
    /// same pass, for the springs that are the tets' edges: each tet adds, for each
    /// of its six edges `(a, b)` ([`super::TET_EDGES`]), `g = w e (u . e) / |e|^2`
    /// to corner `a` and `-g` to corner `b`, with `e = x_b - x_a`, `u = v_b - v_a`
    /// and `w = edges[k]` the edge's share of its spring's coefficient
    /// ([`super::FemTets::set_edge_damping`]). The shares of the tets around a spring
    /// add up to [`crate::sim::forces::damping::linear_range`]'s force on it, so the
    /// sum is the same damping, rounded in `f32` as the elastic forces are; it needs
    /// no gather or scatter of its own (the velocities are gathered beside the
    /// positions, the damping is added to the corners' forces before they are
    /// scattered). Each `g` comes with its `-g`, so the momentum stays exact.
    pub fn force_blocks_damped(
        tets: &[[u32; 4]],
        blocks: &[TetBlock],
        edges: &[EdgeBlock],
        x: &[Vec3],
        v: &[Vec3],
        f: &mut [Vec3],
    ) {
        run::<true>(tets, blocks, edges, x, v, f)
    }
}

/// The loop of [`force_blocks`] and [`force_blocks_damped`] (`DAMP`): each block's
/// differences gathered one block ahead, then its forces.
#[inline(always)]
fn run<const DAMP: bool>(
    tets: &[[u32; 4]],
    blocks: &[TetBlock],
    edges: &[EdgeBlock],
    x: &[Vec3],
    v: &[Vec3],
    f: &mut [Vec3],
) {
    let nt = tets.len();
    if nt == 0 {
        return;
    }
    let mut stage = [[Lanes::ZERO; 9]; 2];
    let mut vstage = [[Lanes::ZERO; 9]; 2];
    let first = &tets[..LANES.min(nt)];
    gather(&mut stage[0], first, x);
    if DAMP {
        gather(&mut vstage[0], first, v);
    }
    let (mut k0, mut i) = (0, 0);
    while k0 < nt {
        let k1 = (k0 + LANES).min(nt);
        if k1 < nt {
            let next = &tets[k1..(k1 + LANES).min(nt)];
            gather(&mut stage[1 - i], next, x);
            if DAMP {
                gather(&mut vstage[1 - i], next, v);
            }
        }
        let damp = DAMP.then(|| (&vstage[i], &edges[k0 / LANES]));
        forces(&stage[i], damp, &blocks[k0 / LANES], &tets[k0..k1], f);
        k0 = k1;
        i = 1 - i;
    }
}

/// The damping of edge `(A, B)` of a block's tets (`A < B`, corners; [`force_blocks_damped`]),
/// added into the corner forces `hm` (`hm[3 r + k - 1]` row `r` of corner `k`;
/// corner 0's share is in `f0 = -(f1 + f2 + f3)`). `ds` and `dv` hold the corners'
/// positions and velocities relative to corner 0 in the same layout.
#[inline(always)]
fn damp_edge<const A: usize, const B: usize>(
    ds: &[Lanes; 9],
    dv: &[Lanes; 9],
    w: Lanes,
    hm: &mut [Lanes; 9],
) {
    let rel = |m: &[Lanes; 9], r: usize| {
        if A == 0 {
            m[3 * r + B - 1]
        } else {
            m[3 * r + B - 1] - m[3 * r + A - 1]
        }
    };
    let e: [Lanes; 3] = array(|r| rel(ds, r));
    let u: [Lanes; 3] = array(|r| rel(dv, r));
    let len2 = dot3(e[0], e[0], e[1], e[1], e[2], e[2]);
    let s = dot3(u[0], e[0], u[1], e[1], u[2], e[2]) * w;
    let k = s.zip(len2, |s, l| if l > 0.0 { s / l } else { 0.0 });
    for r in 0..3 {
        let g = e[r] * k;
        if A > 0 {
            hm[3 * r + A - 1] += g;
        }
        hm[3 * r + B - 1] = hm[3 * r + B - 1] - g;
    }
}

/// The edge vectors `ds[3 r + col] = (x_{col+1} - x_0)[r]` of a block's tets, lane by
/// lane, differences in `f64` rounded to `f32` (idle lanes repeat the first tet).
#[inline(always)]
fn gather(ds: &mut [Lanes; 9], tets: &[[u32; 4]], x: &[Vec3]) {
    for l in 0..LANES {
        let t = tets[source(l, tets.len())];
        let x0 = x[t[0] as usize];
        for col in 0..3 {
            let d = x[t[col + 1] as usize] - x0;
            for r in 0..3 {
                ds[3 * r + col].0[l] = d[r] as f32;
            }
        }
    }
}

/// The forces of a block's `tets.len()` tets, added into `f`; `damp`, the velocity
/// differences (as `ds`) and the edges' damping coefficients, when the damping runs
/// here.
#[inline(always)]
fn forces(
    ds: &[Lanes; 9],
    damp: Option<(&[Lanes; 9], &EdgeBlock)>,
    blk: &TetBlock,
    tets: &[[u32; 4]],
    f: &mut [Vec3],
) {
    let b = &blk.b;
    // F = Ds Dm^-1 (Ds = [x1 - x0, x2 - x0, x3 - x0], ds[3 r + col]).
    let fm: [Lanes; 9] = array(|e| {
        let (r, cc) = (e / 3, e % 3);
        dot3(
            ds[3 * r],
            b[cc],
            ds[3 * r + 1],
            b[3 + cc],
            ds[3 * r + 2],
            b[6 + cc],
        )
    });
    // dJ/dF = [f2 x f3, f3 x f1, f1 x f2] (f_i the columns of F).
    let mut cof = [Lanes::ZERO; 9];
    for (j, (u, w)) in [(1, 2), (2, 0), (0, 1)].into_iter().enumerate() {
        let (a0, a1, a2) = (fm[u], fm[3 + u], fm[6 + u]);
        let (b0, b1, b2) = (fm[w], fm[3 + w], fm[6 + w]);
        cof[j] = a1 * b2 - a2 * b1;
        cof[3 + j] = a2 * b0 - a0 * b2;
        cof[6 + j] = a0 * b1 - a1 * b0;
    }
    // I_C = |F|^2, J = f1 . (f2 x f3), and -V0 P = a F + b dJ/dF with
    // a = -V0 mu' (1 - 1/(I_C + 1)), b = -V0 lambda' (J - alpha)
    //   = V0 lambda' (1 - J) + 3/4 V0 mu'.
    let mut ic = fm[0] * fm[0];
    for e in &fm[1..] {
        ic += *e * *e;
    }
    let j = dot3(fm[0], cof[0], fm[3], cof[3], fm[6], cof[6]);
    let one = Lanes::splat(1.0);
    let sa = -(blk.mu * (one - one / (ic + one)));
    let sb = (one - j).mul_add(blk.lambda, Lanes::splat(0.75) * blk.mu);
    let pm: [Lanes; 9] = array(|e| cof[e].mul_add(sb, fm[e] * sa));
    // H = -V0 P Dm^-T: its columns are the forces on corners 1 to 3.
    let mut hm: [Lanes; 9] = array(|e| {
        let (r, cc) = (e / 3, e % 3);
        dot3(
            pm[3 * r],
            b[3 * cc],
            pm[3 * r + 1],
            b[3 * cc + 1],
            pm[3 * r + 2],
            b[3 * cc + 2],
        )
    });
    if let Some((dv, edges)) = damp {
        // The six edges of [`super::TET_EDGES`], each its own code (constant corners).
        let w = &edges.w;
        damp_edge::<0, 1>(ds, dv, w[0], &mut hm);
        damp_edge::<0, 2>(ds, dv, w[1], &mut hm);
        damp_edge::<0, 3>(ds, dv, w[2], &mut hm);
        damp_edge::<1, 2>(ds, dv, w[3], &mut hm);
        damp_edge::<1, 3>(ds, dv, w[4], &mut hm);
        damp_edge::<2, 3>(ds, dv, w[5], &mut hm);
    }
    for (l, t) in tets.iter().enumerate() {
        let col = |cc: usize| {
            Vec3::new(
                f64::from(hm[cc].0[l]),
                f64::from(hm[3 + cc].0[l]),
                f64::from(hm[6 + cc].0[l]),
            )
        };
        let (f1, f2, f3) = (col(0), col(1), col(2));
        f[t[0] as usize] -= f1 + f2 + f3;
        f[t[1] as usize] += f1;
        f[t[2] as usize] += f2;
        f[t[3] as usize] += f3;
    }
}
