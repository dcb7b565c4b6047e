//! Element kernels in blocks of [`LANES`] elements, computed lane by lane.
//!
//! The explicit step's hottest pass, the stable Neo-Hookean forces, gathers each
//! block's nodes into arrays of `LANES` values per quantity, does the arithmetic on
//! those arrays with plain loops over the lanes (which the compiler turns into
//! vector instructions), and scatters the forces back element by element into
//! per-node sums in `f64` ([`NodeForce`], one AVX register a node: one load, one
//! addition and one store a corner), which it adds to the caller's forces at the
//! end. The nodes it gathers are [`NodeRow`]s, a node's displacement and velocity
//! in `f32` filled once per evaluation: one load a corner, and on AVX2 a block's
//! rows are transposed into lanes in registers. It takes the elements in the order
//! of [`block_order`], blocks whose elements share no node, so that no corner's
//! addition waits on the one before it in its block. The lanes are `f32`: eight of them
//! fill one AVX2 register (half an AVX-512 one), so an AVX2 instruction does the
//! work of eight elements, where in `f64` it did four and the kernel spilled its
//! registers to the stack (the f64 kernel, for the record: 1,003 instructions a
//! block of 8 on AVX2, 311 of them stack accesses; in `f32`, 609 and 130). What the
//! rounding costs is in
//! [`crate::sim::fem::neo_hookean::force_blocks`].
//!
//! [`simd`] compiles such a kernel for AVX-512, AVX2 and the baseline, and picks the
//! best the CPU has at run time (the `multiversion` crate), so the binary stays
//! portable. The result is the same on every path, bit for bit: Rust never fuses a
//! multiply and an add unless asked; the kernels ask where it pays
//! ([`Lanes::mul_add`]: the sums of products of [`dot3`] and the stress), and a fused
//! multiply-add is one correctly rounded operation on every path (one instruction
//! in the clones compiled for FMA, the C library's `fmaf` in the baseline, which is
//! slower there but gives the same value); every lane does the same IEEE operations
//! in the same order as any other lane and as the baseline; a block with
//! fewer than `LANES` elements (the tail of a range) fills its idle lanes with a
//! copy of its first element and scatters only the real ones. A recording made on an
//! AVX-512 machine replays bit for bit on one without.

use crate::mesh::Vec3;

/// Elements per block: one AVX2 register of `f32`.
pub const LANES: usize = 8;

/// One `f32` per lane, aligned as one AVX2 register; the arithmetic operators work
/// lane by lane. Each operator is one loop over the lanes, so that after
/// inlining every operation is eight scalar operations side by side, which the
/// compiler fuses into one vector instruction of the width the kernel is compiled
/// for. (`wide` picks its width from the crate's compile-time target features, so
/// inside a kernel compiled for AVX-512 at run time it would stay SSE2;
/// `std::simd` needs a nightly compiler.)
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(32))]
pub struct Lanes(pub [f32; LANES]);

impl Lanes {
    /// Every lane zero.
    pub const ZERO: Lanes = Lanes([0.0; LANES]);

    /// The same value in every lane.
    #[inline(always)]
    pub fn splat(v: f32) -> Lanes {
        Lanes([v; LANES])
    }

    /// `f` of each lane.
    #[inline(always)]
    pub fn map(self, f: impl Fn(f32) -> f32) -> Lanes {
        let mut o = self;
        for v in &mut o.0 {
            *v = f(*v);
        }
        o
    }

    /// `self * b + c` in each lane with one rounding (a fused multiply-add: one
    /// instruction where the kernel is compiled for FMA, `fmaf` of the C library
    /// otherwise, the same result either way).
    #[inline(always)]
    pub fn mul_add(self, b: Lanes, c: Lanes) -> Lanes {
        let mut o = self;
        for ((v, w), z) in o.0.iter_mut().zip(b.0).zip(c.0) {
            *v = v.mul_add(w, z);
        }
        o
    }

    /// `f` of each pair of lanes.
    #[inline(always)]
    pub fn zip(self, b: Lanes, f: impl Fn(f32, f32) -> f32) -> Lanes {
        let mut o = self;
        for (v, w) in o.0.iter_mut().zip(b.0) {
            *v = f(*v, w);
        }
        o
    }
}

macro_rules! lane_op {
    ($tr:ident, $f:ident, $op:tt) => {
        impl std::ops::$tr for Lanes {
            type Output = Lanes;
            #[inline(always)]
            fn $f(self, b: Lanes) -> Lanes {
                self.zip(b, |x, y| x $op y)
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl std::ops::Neg for Lanes {
    type Output = Lanes;
    #[inline(always)]
    fn neg(self) -> Lanes {
        self.map(|x| -x)
    }
}

impl std::ops::AddAssign for Lanes {
    #[inline(always)]
    fn add_assign(&mut self, b: Lanes) {
        *self = *self + b;
    }
}

/// One node's displacement and velocity in `f32`, `[u_x, u_y, u_z, 0, v_x, v_y, v_z,
/// 0]`: one AVX2 register, so that a kernel loads a node in one instruction and
/// transposes a block's rows into lanes in registers ([`NodeRow::fill`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C, align(32))]
pub struct NodeRow(pub [f32; 8]);

impl NodeRow {
    /// The rows of positions `x` and velocities `v` (`f64`) against the rest
    /// positions `rest`: `u = x - rest - c`, rounded to `f32`, with `c` the mean
    /// displacement, so that a body moved away whole keeps its displacements small
    /// (their rounding is relative to their size; `c` cancels in every difference
    /// a kernel takes). `rows` is resized to the node count.
    pub fn fill(rows: &mut Vec<NodeRow>, rest: &[Vec3], x: &[Vec3], v: &[Vec3]) {
        let n = rest.len().min(x.len()).min(v.len());
        let mut c = Vec3::zeros();
        for (p, q) in x[..n].iter().zip(&rest[..n]) {
            c += p - q;
        }
        if n > 0 {
            c /= n as f64;
        }
        rows.resize(n, NodeRow::default());
        for (((r, p), q), w) in rows.iter_mut().zip(&x[..n]).zip(&rest[..n]).zip(&v[..n]) {
            let u = p - q - c;
            r.0 = [
                u.x as f32, u.y as f32, u.z as f32, 0.0, w.x as f32, w.y as f32, w.z as f32, 0.0,
            ];
        }
    }
}

/// One node's force in `f64`, `[f_x, f_y, f_z, 0]`: one AVX register, so that a
/// lane kernel adds a corner's force into its node with one load, one addition
/// and one store (into a [`crate::mesh::Vec3`], 24 bytes, it took two of each and
/// a shuffle). The kernels sum their forces in a buffer of these and add it to the
/// caller's forces at the end, node by node.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C, align(32))]
pub struct NodeForce(pub [f64; 4]);

/// How far ahead of the first tet not yet placed [`block_order`] looks for tets to
/// fill a block with (in tets: about twenty cells of a Kuhn-split grid, of which
/// every other one in a row has tets free of the nodes of the first).
pub const ORDER_WINDOW: usize = 128;

/// The order in which a lane kernel takes the tets `tets`: a permutation of
/// `0..tets.len()` that cuts it into blocks of [`LANES`] whose tets share no node
/// where that can be had, each block filled greedily from the first tet not yet
/// placed and the [`ORDER_WINDOW`] tets after it, so the order stays that of the
/// mesh (its locality with it) up to a shuffle within that window. A block that
/// finds too few tets free of its nodes takes the next ones regardless.
///
/// Why: the kernel adds each tet's four corner forces into the nodes' forces tet
/// by tet, a load, an add and a store per corner. Two tets of one block that
/// share a node make the second addition wait for the first one's store (on a
/// Kuhn-split grid a cell's six tets all share its diagonal, a chain of six per
/// cell); tets of a block that share none leave only chains from block to block,
/// hundreds of instructions apart. The sums then come in another order, so the
/// forces change in their last bits, not in their value: the order is fixed by the
/// mesh, the same on every run and every machine.
pub fn block_order(tets: &[[u32; 4]]) -> Vec<u32> {
    let nt = tets.len();
    let nodes = tets
        .as_flattened()
        .iter()
        .max()
        .map_or(0, |&m| m as usize + 1);
    // `mark[v]` is the number of the block (from 1) that last took node `v`.
    let mut mark = vec![0u32; nodes];
    let mut taken = vec![false; nt];
    let mut order = Vec::with_capacity(nt);
    let (mut start, mut block) = (0, 0u32);
    while order.len() < nt {
        while taken[start] {
            start += 1;
        }
        block += 1;
        let first = order.len();
        let end = (start + ORDER_WINDOW).min(nt);
        for k in start..end {
            if order.len() - first == LANES {
                break;
            }
            if !taken[k] && tets[k].iter().all(|&v| mark[v as usize] != block) {
                taken[k] = true;
                order.push(k as u32);
                tets[k].iter().for_each(|&v| mark[v as usize] = block);
            }
        }
        let mut k = start;
        while order.len() - first < LANES && k < nt {
            if !taken[k] {
                taken[k] = true;
                order.push(k as u32);
            }
            k += 1;
        }
    }
    order
}

/// Compiles the function it wraps for AVX-512, AVX2 with FMA, and the baseline, and
/// dispatches to the best the CPU supports, once per call (module docs).
macro_rules! simd {
    ($($item:tt)*) => {
        #[multiversion::multiversion(targets(
            "x86_64+avx512f+avx512vl+avx512dq+avx2+avx+fma",
            "x86_64+avx2+avx+fma",
        ))]
        $($item)*
    };
}
pub(crate) use simd;

/// The element of lane `l` of a block of `n` real elements: itself, or the first
/// element for an idle lane.
#[inline(always)]
pub fn source(l: usize, n: usize) -> usize {
    if l < n {
        l
    } else {
        0
    }
}

/// `[f(0), .., f(N - 1)]`, inlined (where `std::array::from_fn` may not be, and
/// would then run without the kernel's vector instructions).
#[inline(always)]
pub fn array<const N: usize>(f: impl Fn(usize) -> Lanes) -> [Lanes; N] {
    let mut o = [Lanes::ZERO; N];
    for (e, v) in o.iter_mut().enumerate() {
        *v = f(e);
    }
    o
}

/// `a * b + c * d + e * g` lane by lane, as `e g + (c d + (a b))` with two fused
/// multiply-adds (one rounding each).
#[inline(always)]
pub fn dot3(a: Lanes, b: Lanes, c: Lanes, d: Lanes, e: Lanes, g: Lanes) -> Lanes {
    e.mul_add(g, c.mul_add(d, a * b))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The order is a permutation; on a Kuhn-split grid (whose cells' six tets all
    /// share a node) no block but the last few has two tets with a node in common,
    /// where the mesh's own order has such pairs in every block; and no tet moves
    /// far.
    #[test]
    fn block_order_makes_blocks_of_tets_that_share_no_node() {
        use crate::mesh::generate::{box_grid, CellSplit};
        let grid = box_grid(
            Vec3::zeros(),
            Vec3::new(0.1, 0.05, 0.05),
            [20, 10, 10],
            CellSplit::Six,
        )
        .unwrap();
        let tets = &grid.tets;
        let order = block_order(tets);
        let mut seen = vec![false; tets.len()];
        for &t in &order {
            assert!(!seen[t as usize], "tet {t} twice");
            seen[t as usize] = true;
        }
        assert!(seen.iter().all(|&s| s));
        let shared = |block: &[u32]| {
            let mut v: Vec<u32> = block.iter().flat_map(|&t| tets[t as usize]).collect();
            v.sort_unstable();
            v.windows(2).filter(|w| w[0] == w[1]).count()
        };
        let mesh_order: Vec<u32> = (0..tets.len() as u32).collect();
        assert!(mesh_order.chunks(LANES).all(|b| shared(b) > 0));
        // Only the last window's blocks, short of choice, may have a shared node.
        let clean = (tets.len() - ORDER_WINDOW) / LANES;
        for (k, b) in order.chunks(LANES).enumerate().take(clean) {
            assert_eq!(shared(b), 0, "block {k}: {b:?}");
        }
        let moved = order
            .iter()
            .enumerate()
            .map(|(k, &t)| k.abs_diff(t as usize))
            .max()
            .unwrap();
        assert!(moved <= ORDER_WINDOW, "a tet moved {moved} places");
    }

    #[test]
    fn idle_lanes_copy_the_first_element() {
        assert_eq!(
            (0..LANES).map(|l| source(l, 3)).collect::<Vec<_>>(),
            [0, 1, 2, 0, 0, 0, 0, 0]
        );
        assert_eq!(source(LANES - 1, LANES), LANES - 1);
    }
}
