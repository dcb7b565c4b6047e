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
use crate::sim::lanes::{array, dot3, simd, source, Lanes, NodeForce, NodeRow, LANES};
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
    /// scattered in the order of `tets` (summed in `f64`). `blocks[k]` holds
    /// `Dm^-1`, `V0 mu'` and `V0 lambda'` of `tets[LANES k ..]` (each tet its own
    /// material); the step hands the tets in [`crate::sim::lanes::block_order`]
    /// ([`super::FemTets::lane_tets`]).
    /// `nodes` are the nodes' displacements (and velocities) in `f32`
    /// ([`NodeRow::fill`]); each block's corners are loaded a row at a time and
    /// transposed into lanes in registers (AVX2), one block ahead, into the other of
    /// two staging buffers. The forces are summed per node in `acc` (at least one
    /// [`NodeForce`] per node; what it held is overwritten), tet by tet from zero,
    /// and those sums added to `f`.
    ///
    /// `F = I + dU Dm^-1`, with `dU = [u1 - u0, u2 - u0, u3 - u0]` the differences
    /// of the displacements: at rest `F` is `I` exactly, so a body at rest stores no
    /// stress in `f32` either, and the rounding of `F` is that of `f32` near 1
    /// (6e-8, an absolute strain error: 1e-5 of the stress at the 1 % strain a soft
    /// organ sags under its weight) plus that of the displacements, 6e-8 of their
    /// size about their mean over the edge length (for a node 5 mm from its mean
    /// displacement on a 5 mm mesh, 6e-8 again). The momentum stays exact (`f0` is
    /// minus the sum of the others, the same `f64` values), and the result is the
    /// same bit for bit on every instruction set: the transposition moves values,
    /// the differences are the same `f32` subtractions on every path (module docs of
    /// the lanes).
    pub fn force_blocks(
        tets: &[[u32; 4]],
        blocks: &[TetBlock],
        nodes: &[NodeRow],
        acc: &mut [NodeForce],
        f: &mut [Vec3],
    ) {
        let wide = multiversion::target::target_cfg_f!(target_feature = "avx2");
        run::<false>(tets, blocks, &[], nodes, acc, f, wide)
    }
}

simd! {
    /// [`force_blocks`] with the seed's linear spring damping (MODEL.md 2.2) in the
    /// same pass, for the springs that are the tets' edges: each tet adds, for each
    /// of its six edges `(a, b)` ([`super::TET_EDGES`]), `g = w e (u . e) / |e|^2`
    /// to corner `a` and `-g` to corner `b`, with `e = x_b - x_a` (the rest edges
    /// `Dm` of [`EdgeBlock::dm`] plus `dU`), `u = v_b - v_a` and
    /// `w = edges[k]` the edge's share of its spring's coefficient
    /// ([`super::FemTets::set_edge_damping`]). The shares of the tets around a spring
    /// add up to [`crate::sim::forces::damping::linear_range`]'s force on it, so the
    /// sum is the same damping, rounded in `f32` as the elastic forces are; it needs
    /// no gather or scatter of its own (the velocities come in the same node rows,
    /// the damping is added to the corners' forces before they are scattered). Each
    /// `g` comes with its `-g`, so the momentum stays exact.
    pub fn force_blocks_damped(
        tets: &[[u32; 4]],
        blocks: &[TetBlock],
        edges: &[EdgeBlock],
        nodes: &[NodeRow],
        acc: &mut [NodeForce],
        f: &mut [Vec3],
    ) {
        let wide = multiversion::target::target_cfg_f!(target_feature = "avx2");
        run::<true>(tets, blocks, edges, nodes, acc, f, wide)
    }
}

/// The loop of [`force_blocks`] and [`force_blocks_damped`] (`DAMP`): each block's
/// differences gathered one block ahead, then its forces into `acc`; `wide` where
/// the caller is compiled for AVX2 (the transposing gather and scatter). Then
/// `f += acc`, node by node.
#[inline(always)]
fn run<const DAMP: bool>(
    tets: &[[u32; 4]],
    blocks: &[TetBlock],
    edges: &[EdgeBlock],
    nodes: &[NodeRow],
    acc: &mut [NodeForce],
    f: &mut [Vec3],
    wide: bool,
) {
    let nt = tets.len();
    if nt == 0 {
        return;
    }
    // Every node index in range, once for the call, so that the gathers and the
    // scatter need no check of their own (`gather`, `forces`).
    let n = nodes.len().min(f.len()).min(acc.len());
    assert!(
        in_range(tets, n),
        "a tet's node is past the {n} nodes of the state"
    );
    let (acc, f) = (&mut acc[..n], &mut f[..n]);
    acc.fill(NodeForce::default());
    let mut stage = [[Lanes::ZERO; 9]; 2];
    let mut vstage = [[Lanes::ZERO; 9]; 2];
    let first = &tets[..LANES.min(nt)];
    gather::<DAMP>(&mut stage[0], &mut vstage[0], first, nodes, wide);
    let (mut k0, mut i) = (0, 0);
    while k0 < nt {
        let k1 = (k0 + LANES).min(nt);
        if k1 < nt {
            let next = &tets[k1..(k1 + LANES).min(nt)];
            let (s, vs) = (&mut stage[1 - i], &mut vstage[1 - i]);
            gather::<DAMP>(s, vs, next, nodes, wide);
        }
        let damp = DAMP.then(|| (&vstage[i], &edges[k0 / LANES]));
        forces(
            &stage[i],
            damp,
            &blocks[k0 / LANES],
            &tets[k0..k1],
            acc,
            wide,
        );
        k0 = k1;
        i = 1 - i;
    }
    for (fi, a) in f.iter_mut().zip(acc.iter()) {
        *fi += Vec3::new(a.0[0], a.0[1], a.0[2]);
    }
}

/// Whether every node index of `tets` is below `n`.
#[inline(always)]
fn in_range(tets: &[[u32; 4]], n: usize) -> bool {
    // A max over the flat indices, which the compiler vectorises.
    let max = tets.as_flattened().iter().fold(0, |m: u32, &i| m.max(i));
    tets.is_empty() || (max as usize) < n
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

/// The displacement differences `du[3 r + col] = (u_{col+1} - u_0)[r]` of a block's
/// tets, lane by lane, and when `DAMP` those of the velocities into `dv` (idle lanes
/// repeat the first tet). A whole block with `wide` (AVX2): a row per corner,
/// transposed in registers; otherwise value by value, the same `f32` differences.
#[inline(always)]
fn gather<const DAMP: bool>(
    du: &mut [Lanes; 9],
    dv: &mut [Lanes; 9],
    tets: &[[u32; 4]],
    nodes: &[NodeRow],
    wide: bool,
) {
    #[cfg(target_arch = "x86_64")]
    if wide {
        if let Ok(full) = <&[[u32; 4]; LANES]>::try_from(tets) {
            // SAFETY: `wide` only in a caller compiled for AVX2, which runs only on
            // a CPU with it; `run` checked every index against `nodes.len()`.
            unsafe { avx2::gather::<DAMP>(du, dv, full, nodes) };
            return;
        }
    }
    let _ = wide;
    for l in 0..LANES {
        let t = &tets[source(l, tets.len())];
        // SAFETY: `run` checked every index of the tets against `nodes.len()`.
        let at = |k: usize| unsafe { &nodes.get_unchecked(t[k] as usize).0 };
        let a = at(0);
        for col in 0..3 {
            let b = at(col + 1);
            for r in 0..3 {
                du[3 * r + col].0[l] = b[r] - a[r];
                if DAMP {
                    dv[3 * r + col].0[l] = b[4 + r] - a[4 + r];
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{Lanes, NodeForce, NodeRow, LANES};
    use std::arch::x86_64::*;

    /// [`super::gather`] of a whole block: each tet's corner rows `b - a` (one
    /// subtraction gives the three displacement and the three velocity
    /// differences), then per corner the 8 x 8 transpose of the block's rows.
    ///
    /// Not compiled for AVX2 itself (a `target_feature` function cannot be inlined
    /// always): inlined into the kernel's AVX2 clone, whose features its intrinsics
    /// take.
    ///
    /// # Safety
    /// The CPU has AVX2; every index of `tets` is below `nodes.len()`.
    #[inline(always)]
    pub unsafe fn gather<const DAMP: bool>(
        du: &mut [Lanes; 9],
        dv: &mut [Lanes; 9],
        tets: &[[u32; 4]; LANES],
        nodes: &[NodeRow],
    ) {
        let p = nodes.as_ptr();
        let mut rows = [[_mm256_setzero_ps(); LANES]; 3];
        for (l, t) in tets.iter().enumerate() {
            // SAFETY: in bounds (the caller's contract); a `NodeRow` is 32-byte
            // aligned.
            let load = |k: usize| unsafe { _mm256_load_ps(p.add(t[k] as usize).cast::<f32>()) };
            let a = load(0);
            for (c, row) in rows.iter_mut().enumerate() {
                row[l] = _mm256_sub_ps(load(c + 1), a);
            }
        }
        for (c, row) in rows.iter().enumerate() {
            let cols = transpose(row);
            for r in 0..3 {
                // SAFETY: `Lanes` is 32-byte aligned.
                unsafe {
                    _mm256_store_ps(du[3 * r + c].0.as_mut_ptr(), cols[r]);
                    if DAMP {
                        _mm256_store_ps(dv[3 * r + c].0.as_mut_ptr(), cols[4 + r]);
                    }
                }
            }
        }
    }

    /// The scatter of [`super::forces`] for a whole block: the corner forces `hm`
    /// (`hm[3 r + k - 1]` row `r` of corner `k`) transposed into a row per tet,
    /// widened to `f64` a corner at a time, `f0 = -((f1 + f2) + f3)`, and added into
    /// the nodes' sums `acc` (one load, add and store a corner), tet by tet: the
    /// same operations, in the same order, as the value-by-value scatter.
    ///
    /// # Safety
    /// The CPU has AVX2; every index of `tets` is below `acc.len()`.
    #[inline(always)]
    pub unsafe fn scatter(hm: &[Lanes; 9], tets: &[[u32; 4]; LANES], acc: &mut [NodeForce]) {
        let h = |e: usize| unsafe { _mm256_load_ps(hm[e].0.as_ptr()) };
        let z = _mm256_setzero_ps();
        let a = transpose(&[h(0), h(3), h(6), z, h(1), h(4), h(7), z]);
        let b = transpose(&[h(2), h(5), h(8), z, z, z, z, z]);
        let p = acc.as_mut_ptr().cast::<f64>();
        // `acc[k] += s` (or `-=`) for a node `k`, `s = [x, y, z, 0]`.
        let add = |k: u32, s: __m256d, sub: bool| {
            // SAFETY: in bounds (the caller's contract); a `NodeForce` is 32-byte
            // aligned.
            unsafe {
                let q = p.add(4 * k as usize);
                let old = _mm256_load_pd(q);
                let new = if sub {
                    _mm256_sub_pd(old, s)
                } else {
                    _mm256_add_pd(old, s)
                };
                _mm256_store_pd(q, new);
            }
        };
        for (l, t) in tets.iter().enumerate() {
            let f1 = _mm256_cvtps_pd(_mm256_castps256_ps128(a[l]));
            let f2 = _mm256_cvtps_pd(_mm256_extractf128_ps::<1>(a[l]));
            let f3 = _mm256_cvtps_pd(_mm256_castps256_ps128(b[l]));
            let f0 = _mm256_add_pd(_mm256_add_pd(f1, f2), f3);
            add(t[0], f0, true);
            add(t[1], f1, false);
            add(t[2], f2, false);
            add(t[3], f3, false);
        }
    }

    /// The transpose of 8 rows of 8 `f32`: `out[e]` lane `l` is `rows[l]` lane `e`.
    ///
    /// # Safety
    /// The CPU has AVX.
    #[inline(always)]
    unsafe fn transpose(r: &[__m256; 8]) -> [__m256; 8] {
        let t0 = _mm256_unpacklo_ps(r[0], r[1]);
        let t1 = _mm256_unpackhi_ps(r[0], r[1]);
        let t2 = _mm256_unpacklo_ps(r[2], r[3]);
        let t3 = _mm256_unpackhi_ps(r[2], r[3]);
        let t4 = _mm256_unpacklo_ps(r[4], r[5]);
        let t5 = _mm256_unpackhi_ps(r[4], r[5]);
        let t6 = _mm256_unpacklo_ps(r[6], r[7]);
        let t7 = _mm256_unpackhi_ps(r[6], r[7]);
        let s0 = _mm256_shuffle_ps::<0x44>(t0, t2);
        let s1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
        let s2 = _mm256_shuffle_ps::<0x44>(t1, t3);
        let s3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
        let s4 = _mm256_shuffle_ps::<0x44>(t4, t6);
        let s5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
        let s6 = _mm256_shuffle_ps::<0x44>(t5, t7);
        let s7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
        [
            _mm256_permute2f128_ps::<0x20>(s0, s4),
            _mm256_permute2f128_ps::<0x20>(s1, s5),
            _mm256_permute2f128_ps::<0x20>(s2, s6),
            _mm256_permute2f128_ps::<0x20>(s3, s7),
            _mm256_permute2f128_ps::<0x31>(s0, s4),
            _mm256_permute2f128_ps::<0x31>(s1, s5),
            _mm256_permute2f128_ps::<0x31>(s2, s6),
            _mm256_permute2f128_ps::<0x31>(s3, s7),
        ]
    }
}

/// The forces of a block's `tets.len()` tets, added into the nodes' sums `acc`;
/// `du` the displacement differences ([`gather`]); `damp`, the velocity
/// differences (as `du`) and the edges' damping coefficients, when the damping
/// runs here.
#[inline(always)]
fn forces(
    du: &[Lanes; 9],
    damp: Option<(&[Lanes; 9], &EdgeBlock)>,
    blk: &TetBlock,
    tets: &[[u32; 4]],
    acc: &mut [NodeForce],
    wide: bool,
) {
    let b = &blk.b;
    // F = I + dU Dm^-1 (dU = [u1 - u0, u2 - u0, u3 - u0], du[3 r + col]).
    let fm: [Lanes; 9] = array(|e| {
        let (r, cc) = (e / 3, e % 3);
        let g = dot3(
            du[3 * r],
            b[cc],
            du[3 * r + 1],
            b[3 + cc],
            du[3 * r + 2],
            b[6 + cc],
        );
        if r == cc {
            g + Lanes::splat(1.0)
        } else {
            g
        }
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
        // The current edge vectors Ds = Dm + dU.
        let ds: [Lanes; 9] = array(|e| edges.dm[e] + du[e]);
        let ds = &ds;
        // The six edges of [`super::TET_EDGES`], each its own code (constant corners).
        let w = &edges.w;
        damp_edge::<0, 1>(ds, dv, w[0], &mut hm);
        damp_edge::<0, 2>(ds, dv, w[1], &mut hm);
        damp_edge::<0, 3>(ds, dv, w[2], &mut hm);
        damp_edge::<1, 2>(ds, dv, w[3], &mut hm);
        damp_edge::<1, 3>(ds, dv, w[4], &mut hm);
        damp_edge::<2, 3>(ds, dv, w[5], &mut hm);
    }
    #[cfg(target_arch = "x86_64")]
    if wide {
        if let Ok(full) = <&[[u32; 4]; LANES]>::try_from(tets) {
            // SAFETY: as in `gather`; `run` checked every index against `acc.len()`.
            unsafe { avx2::scatter(&hm, full, acc) };
            return;
        }
    }
    let _ = wide;
    for (l, t) in tets.iter().enumerate() {
        let col = |cc: usize| {
            [
                f64::from(hm[cc].0[l]),
                f64::from(hm[3 + cc].0[l]),
                f64::from(hm[6 + cc].0[l]),
            ]
        };
        let (f1, f2, f3) = (col(0), col(1), col(2));
        for (k, s) in [(0, None), (1, Some(f1)), (2, Some(f2)), (3, Some(f3))] {
            // SAFETY: `run` checked every index of `tets` against `acc.len()`.
            let a = unsafe { &mut acc.get_unchecked_mut(t[k] as usize).0 };
            for r in 0..3 {
                match s {
                    None => a[r] -= (f1[r] + f2[r]) + f3[r],
                    Some(s) => a[r] += s[r],
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generate::{box_grid, CellSplit};
    use crate::sim::fem::{edge_matrix, put_lane, FemMaterial, FemModel};

    /// The kernel gives the same forces, bit for bit, whichever way its corners are
    /// gathered (a row per corner transposed in AVX2 registers, or value by value)
    /// and whichever clone runs it (the AVX2 clone with fused multiply-add
    /// instructions against this test's baseline code with the C library's `fmaf`),
    /// whole blocks and a partial one, with the damping and without.
    #[test]
    fn every_path_of_the_lane_kernel_gives_the_same_bits() {
        let grid = box_grid(
            Vec3::zeros(),
            Vec3::new(0.015, 0.01, 0.01),
            [3, 2, 2],
            CellSplit::Six,
        )
        .unwrap();
        let c = FemMaterial {
            model: FemModel::NeoHookean,
            young_modulus: 5e3,
            poisson_ratio: 0.45,
        }
        .coefficients();
        let x: Vec<Vec3> = grid
            .nodes
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let k = i as f64;
                let wobble = Vec3::new(k.sin(), (0.7 * k).cos(), (1.3 * k).sin());
                p * 1.02 + wobble * 1e-3 * (1.0 + (k * 0.37).sin()) + Vec3::new(0.0, 0.0, 0.01)
            })
            .collect();
        let v: Vec<Vec3> = (0..x.len())
            .map(|i| Vec3::new((i as f64).cos(), 0.3, -0.2) * 1e-2)
            .collect();
        let mut rows = Vec::new();
        NodeRow::fill(&mut rows, &grid.nodes, &x, &v);
        // 36 tets: four whole blocks and one of four.
        let tets = &grid.tets[..36];
        let (mut blocks, mut edges) = (Vec::new(), Vec::new());
        for chunk in tets.chunks(LANES) {
            let mut dm = Vec::new();
            let mut e = EdgeBlock {
                w: [Lanes::ZERO; 6],
                dm: [Lanes::ZERO; 9],
            };
            for (l, t) in chunk.iter().enumerate() {
                let d = edge_matrix(t, &grid.nodes);
                dm.push(d.try_inverse().unwrap());
                for k in 0..6 {
                    e.w[k].0[l] = 0.01 * (1 + k + l) as f32;
                }
                put_lane(&mut e.dm, l, &d);
            }
            let vol: Vec<f64> = (0..dm.len())
                .map(|l| 1e-7 * (1 + (l * 37) % 11) as f64)
                .collect();
            blocks.push(TetBlock::new(&dm, &vol, |_| c));
            edges.push(e);
        }
        let bits = |f: &[Vec3]| {
            f.iter()
                .flat_map(|p| p.map(f64::to_bits).data.0[0])
                .collect::<Vec<_>>()
        };
        let n = x.len();
        let mut acc = vec![NodeForce::default(); n];
        for damp in [false, true] {
            let mut got = Vec::new();
            for wide in [false, true] {
                #[cfg(target_arch = "x86_64")]
                if wide && !std::arch::is_x86_feature_detected!("avx2") {
                    continue;
                }
                #[cfg(not(target_arch = "x86_64"))]
                if wide {
                    continue;
                }
                let mut f = vec![Vec3::zeros(); n];
                if damp {
                    run::<true>(tets, &blocks, &edges, &rows, &mut acc, &mut f, wide);
                } else {
                    run::<false>(tets, &blocks, &[], &rows, &mut acc, &mut f, wide);
                }
                got.push(bits(&f));
            }
            let mut f = vec![Vec3::zeros(); n];
            if damp {
                force_blocks_damped(tets, &blocks, &edges, &rows, &mut acc, &mut f);
            } else {
                force_blocks(tets, &blocks, &rows, &mut acc, &mut f);
            }
            got.push(bits(&f));
            assert!(f.iter().any(|p| p.norm() > 0.0));
            for g in &got[1..] {
                assert_eq!(g, &got[0], "damping {damp}");
            }
        }
    }
}
