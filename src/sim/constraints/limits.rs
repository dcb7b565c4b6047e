//! The quick check of the seed's limits: one read-only pass over the springs that
//! tells whether the length and bending sweeps of this round would find anything to
//! correct. With a FEM material at small strain they almost never do, and one pass
//! that reads each spring's ends once costs less than two sweeps that each read
//! them; when the check finds a spring that may be violated, the sweeps run as
//! always. The check calls the sweeps' own tests ([`super::length::outside`],
//! [`super::bending::within`]), so the
//! positions after the round are the same bit for bit with or without it.
//!
//! ## The near set
//! Most springs are far from both limits most of the time, and a node moves little
//! in a substep. [`NearSet`] keeps, from one full pass at positions `x_ref`, the
//! springs close to a limit (the near ones) and, for every node, a room `rho_i`: as
//! long as each node is within its room of `x_ref`, every other (far) spring is
//! proven within its limits. The check then tests the near springs only, and a
//! sweep visits only them. A node found outside its room (before a check or a
//! sweep, or after a correction moved it) is repaired on the spot: its far springs
//! become near, and it has no room left to leave. A spring a sweep skipped was
//! proven held at its turn, so a full sweep would have left it as it was: the
//! result is the same bit for bit. The set is made again from a full pass when a
//! quarter of the springs have become near, after [`NEAR_LIFE`] substeps, or when
//! the corotated mode's rotation has moved past its budget.
//!
//! The bound: when the ends of a spring move by `a` and `b`, its length moves by at
//! most `a + b`, and the bend test's `g = d . r - k L` (`k` the cosine of the bend
//! limit less the slack, `r` the unit rest direction) by at most `(a + b)(1 + k)`,
//! plus `(L + a + b) |R - R_ref|_F` in the corotated mode (`r = R r0`). Each far
//! spring has a margin `mu`: with `a + b <= 2 mu` it stays within [`KEEP`] of its
//! distance to each limit (`up - L`, `L - down`, `g`; the rest is left to
//! round-off), for rotations within `psi` of the pass's. A node's room is the least
//! `mu` of its far springs, so `a + b <= rho_i + rho_j <= 2 mu`. A spring is near
//! when it is not within its limits or `mu` is under [`NEAR_MARGIN`] of the shortest
//! rest length.

use super::bending::within;
use super::length::outside;
use super::{BendLimit, BendingMode, LengthLimit, SLACK};
use crate::mesh::Vec3;
use crate::model::Springs;
use nalgebra::Matrix3;
use std::ops::Range;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering::Relaxed};

/// The limits of a plan, as the check reads them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// The strain limit, when on.
    pub length: Option<LengthLimit>,
    /// The bend limit, when on.
    pub bending: Option<BendLimit>,
}

impl Limits {
    /// Whether neither [`super::length_block`] nor [`super::bending_block`] would
    /// correct any spring of `range` at positions `x` (`rotation`: the body's
    /// best-fit rotation, for the `corotated` bending mode). Exact on that side: true
    /// only if both sweeps would find every spring within its limits.
    pub fn hold(
        &self,
        springs: &Springs,
        range: std::ops::Range<usize>,
        w: &[f64],
        x: &[Vec3],
        rotation: &Matrix3<f64>,
    ) -> bool {
        let t = Tests::of(self);
        for (s, &[i, j]) in springs
            .ends
            .iter()
            .enumerate()
            .take(range.end)
            .skip(range.start)
        {
            let (i, j) = (i as usize, j as usize);
            let d = x[i] - x[j];
            let len2 = d.norm_squared();
            // Both sweeps skip a spring whose ends are both fixed or coincide (the
            // length sweep after its test, the bending sweep before).
            if w[i] + w[j] == 0.0 || len2 <= 0.0 {
                continue;
            }
            if !t.within(springs, s, &d, len2, rotation) {
                return false;
            }
        }
        true
    }
}

/// A spring whose margin is under this fraction of the shortest rest length is
/// near (it would give its nodes too little room to be worth proving).
pub const NEAR_MARGIN: f64 = 0.002;

/// The share of a far spring's distance to its limits that its nodes' rooms may
/// use; the rest (a thousandth, against round-off of about 1e-16 of a length) is
/// kept.
pub const KEEP: f64 = 0.999;

/// Substeps a near set lives before it is made again (its repairs only ever add
/// near springs; a new pass takes back those that are far again).
pub const NEAR_LIFE: u32 = 256;

/// The corotated mode's rotation budget `psi` (Frobenius norm of `R - R_ref`).
pub const ROTATION_BUDGET: f64 = 2e-3;

/// The springs near the limits, and each node's room (module docs). Its atomics let
/// the two node-disjoint halves of a sweep repair it side by side: a repair of a
/// node touches only that node's room and springs, which no other half visits.
#[derive(Debug)]
pub struct NearSet {
    /// The limits it was made for.
    limits: Limits,
    /// Positions of the pass that made it.
    x_ref: Vec<Vec3>,
    /// The rotation of that pass (corotated bending).
    rotation: Matrix3<f64>,
    /// Each node's room squared, as `f64` bits (infinite: no far spring left).
    room2: Vec<AtomicU64>,
    /// One bit per spring: near.
    near: Vec<AtomicU64>,
    /// How many springs are near.
    near_count: AtomicUsize,
    /// Node to springs: `springs_of[first[i]..first[i + 1]]` are node `i`'s.
    first: Vec<u32>,
    springs_of: Vec<u32>,
    /// The shortest rest length (m), for the near margin.
    shortest: f64,
    /// Substeps since it was made.
    pub age: u32,
    /// Set aside (it proves nothing until made again).
    retired: bool,
}

impl Clone for NearSet {
    fn clone(&self) -> NearSet {
        let copy = |v: &[AtomicU64]| v.iter().map(|a| AtomicU64::new(a.load(Relaxed))).collect();
        NearSet {
            limits: self.limits,
            x_ref: self.x_ref.clone(),
            rotation: self.rotation,
            room2: copy(&self.room2),
            near: copy(&self.near),
            near_count: AtomicUsize::new(self.near_count.load(Relaxed)),
            first: self.first.clone(),
            springs_of: self.springs_of.clone(),
            shortest: self.shortest,
            age: self.age,
            retired: self.retired,
        }
    }
}

/// The limits' tests and constants, as the set reads them.
#[derive(Debug, Clone, Copy)]
struct Tests {
    hi: f64,
    lo: f64,
    /// The bend limit's `k`, and whether it is corotated.
    bend: Option<(f64, bool)>,
}

impl Tests {
    fn of(l: &Limits) -> Tests {
        let (hi, lo) = match l.length {
            Some(x) => (1.0 + x.tau0, 1.0 - x.tau0),
            None => (f64::INFINITY, 0.0),
        };
        Tests {
            hi,
            lo,
            bend: l
                .bending
                .map(|b| (b.delta0.cos() - SLACK, b.mode == BendingMode::Corotated)),
        }
    }

    /// Whether spring `s` with offset `d` (`len2 = |d|^2 > 0`) is within both
    /// limits: the sweeps' own tests.
    #[inline(always)]
    fn within(&self, sp: &Springs, s: usize, d: &Vec3, len2: f64, rot: &Matrix3<f64>) -> bool {
        if outside(len2, sp.rest_length[s], self.hi, self.lo).is_some() {
            return false;
        }
        match self.bend {
            Some((k, corot)) => {
                let r0 = sp.rest_dir[s];
                let r = if corot { rot * r0 } else { r0 };
                within(d.dot(&r), len2, k)
            }
            None => true,
        }
    }
}

impl NearSet {
    /// One full pass at `x`: makes the near set of `limits` in `slot` (reusing its
    /// storage) and returns whether every spring holds there (what
    /// [`Limits::hold`] returns).
    pub fn classify(
        slot: &mut Option<NearSet>,
        limits: Limits,
        springs: &Springs,
        w: &[f64],
        x: &[Vec3],
        rotation: &Matrix3<f64>,
    ) -> bool {
        let (n, ns) = (x.len(), springs.ends.len());
        let mut set = match slot.take() {
            Some(s) if s.first.len() == n + 1 && s.springs_of.len() == 2 * ns => s,
            _ => NearSet::empty(springs, n),
        };
        set.limits = limits;
        set.rotation = *rotation;
        set.age = 0;
        set.retired = false;
        set.x_ref.clear();
        set.x_ref.extend_from_slice(x);
        let inf = f64::INFINITY.to_bits();
        set.room2.iter().for_each(|r| r.store(inf, Relaxed));
        set.near.iter().for_each(|b| b.store(0, Relaxed));
        let floor = NEAR_MARGIN * set.shortest;
        let t = Tests::of(&limits);
        let (mut all, mut count) = (true, 0);
        for (s, (&[i, j], &l0)) in springs.ends.iter().zip(&springs.rest_length).enumerate() {
            let (i, j) = (i as usize, j as usize);
            if w[i] + w[j] == 0.0 {
                continue;
            }
            let d = x[i] - x[j];
            let len2 = d.norm_squared();
            let mut mu = f64::INFINITY;
            if len2 <= 0.0 {
                // Skipped by the sweeps here, but no margin to speak of.
                mu = 0.0;
            } else if !t.within(springs, s, &d, len2, rotation) {
                all = false;
                mu = 0.0;
            } else {
                let len = len2.sqrt();
                if limits.length.is_some() {
                    let (up, down) = (l0 * t.hi * (1.0 + SLACK), l0 * t.lo * (1.0 - SLACK));
                    // The distance to each bound, shared by the two ends, less
                    // a thousandth for round-off.
                    mu = mu.min(KEEP * 0.5 * (up - len));
                    if down > 0.0 {
                        mu = mu.min(KEEP * 0.5 * (len - down));
                    }
                }
                if let Some((k, corot)) = t.bend {
                    let r0 = springs.rest_dir[s];
                    let r = if corot { rotation * r0 } else { r0 };
                    let g = d.dot(&r) - k * len;
                    // (1 + k) 2 mu + (L + 2 mu) psi <= KEEP g.
                    let psi = if corot { ROTATION_BUDGET } else { 0.0 };
                    mu = mu.min((KEEP * g - len * psi) / (2.0 * (1.0 + k) + 2.0 * psi));
                }
            }
            // A NaN margin (a non-finite position) is near too.
            if mu.is_nan() || mu < floor {
                set.near[s / 64].fetch_or(1 << (s % 64), Relaxed);
                count += 1;
            } else {
                let m2 = (mu * mu).to_bits();
                // Nonnegative doubles order as their bits.
                set.room2[i].fetch_min(m2, Relaxed);
                set.room2[j].fetch_min(m2, Relaxed);
            }
        }
        set.near_count.store(count, Relaxed);
        *slot = Some(set);
        all
    }

    fn empty(springs: &Springs, n: usize) -> NearSet {
        let ns = springs.ends.len();
        let mut first = vec![0u32; n + 1];
        for &[i, j] in &springs.ends {
            first[i as usize + 1] += 1;
            first[j as usize + 1] += 1;
        }
        for k in 0..n {
            first[k + 1] += first[k];
        }
        let mut fill = first.clone();
        let mut springs_of = vec![0u32; 2 * ns];
        for (s, &[i, j]) in springs.ends.iter().enumerate() {
            for e in [i as usize, j as usize] {
                springs_of[fill[e] as usize] = s as u32;
                fill[e] += 1;
            }
        }
        NearSet {
            limits: Limits {
                length: None,
                bending: None,
            },
            x_ref: Vec::with_capacity(n),
            rotation: Matrix3::identity(),
            room2: (0..n).map(|_| AtomicU64::new(0)).collect(),
            near: (0..ns.div_ceil(64)).map(|_| AtomicU64::new(0)).collect(),
            near_count: AtomicUsize::new(0),
            first,
            springs_of,
            shortest: springs
                .rest_length
                .iter()
                .fold(f64::INFINITY, |a, &b| a.min(b)),
            age: 0,
            retired: false,
        }
    }

    /// Sets it aside: it proves nothing until [`NearSet::classify`] makes it again
    /// (keeping its storage).
    pub fn retire(&mut self) {
        self.retired = true;
    }

    /// Whether it is set aside.
    pub fn retired(&self) -> bool {
        self.retired
    }

    /// Whether the set can prove anything for `limits` at `rotation` (the limits it
    /// was made for, the rotation within its budget).
    pub fn usable(&self, limits: &Limits, rotation: &Matrix3<f64>) -> bool {
        !self.retired
            && *limits == self.limits
            && match self.limits.bending {
                Some(b) if b.mode == BendingMode::Corotated => {
                    (rotation - self.rotation).norm() <= ROTATION_BUDGET
                }
                _ => true,
            }
    }

    /// Whether it is worth keeping: young enough, and at most a quarter of the
    /// springs near.
    pub fn fresh(&self) -> bool {
        self.age < NEAR_LIFE && 4 * self.near_count.load(Relaxed) <= self.springs_of.len() / 2
    }

    /// How many springs are near.
    pub fn near_count(&self) -> usize {
        self.near_count.load(Relaxed)
    }

    /// Whether spring `s` is near.
    pub fn is_near(&self, s: usize) -> bool {
        self.near[s / 64].load(Relaxed) >> (s % 64) & 1 == 1
    }

    /// Node `k` (global index) at `p`: if it is outside its room, its far springs
    /// become near and it has no room left.
    #[inline(always)]
    fn repair(&self, k: usize, p: &Vec3) {
        let room2 = f64::from_bits(self.room2[k].load(Relaxed));
        // A NaN position is outside every room.
        if (p - self.x_ref[k]).norm_squared() <= room2 {
            return;
        }
        self.room2[k].store(f64::INFINITY.to_bits(), Relaxed);
        let mut added = 0;
        for &s in &self.springs_of[self.first[k] as usize..self.first[k + 1] as usize] {
            let (wd, bit) = (s as usize / 64, 1u64 << (s % 64));
            if self.near[wd].fetch_or(bit, Relaxed) & bit == 0 {
                added += 1;
            }
        }
        self.near_count.fetch_add(added, Relaxed);
    }

    /// Repairs the nodes `offset..offset + x.len()` at `x`.
    pub fn repair_all(&self, offset: usize, x: &[Vec3]) {
        for (k, p) in x.iter().enumerate() {
            self.repair(offset + k, p);
        }
    }

    /// The near springs of `range`, in order, read word by word as the iteration
    /// goes (so that springs made near ahead of it by a repair are visited).
    #[inline(always)]
    fn for_each_near(&self, range: Range<usize>, mut f: impl FnMut(usize)) {
        if range.is_empty() {
            return;
        }
        let mut s = range.start;
        while s < range.end {
            let wd = s / 64;
            let bits = self.near[wd].load(Relaxed) >> (s % 64);
            if bits == 0 {
                s = (wd + 1) * 64;
                continue;
            }
            s += bits.trailing_zeros() as usize;
            if s >= range.end {
                break;
            }
            f(s);
            s += 1;
        }
    }
}

impl Limits {
    /// Whether the limits hold at `x`, from the near springs of `set` alone (after
    /// repairing the nodes outside their rooms): the same answer as
    /// [`Limits::hold`]. The set must be [`NearSet::usable`] here.
    pub fn hold_near(
        &self,
        set: &NearSet,
        springs: &Springs,
        w: &[f64],
        x: &[Vec3],
        rotation: &Matrix3<f64>,
    ) -> bool {
        set.repair_all(0, x);
        let t = Tests::of(self);
        let mut held = true;
        set.for_each_near(0..springs.ends.len(), |s| {
            if !held {
                return;
            }
            let [i, j] = springs.ends[s];
            let (i, j) = (i as usize, j as usize);
            let d = x[i] - x[j];
            let len2 = d.norm_squared();
            if w[i] + w[j] == 0.0 || len2 <= 0.0 {
                return;
            }
            held = t.within(springs, s, &d, len2, rotation);
        });
        held
    }
}

/// Runs `one(s, x)` (test spring `s` and correct it; the nodes it moved, as
/// indices into `x`, when it did) over the springs of `range` a sweep must visit:
/// all of them without a near set; else, after repairing the block's nodes (`x`,
/// node `offset` on), the near ones, repairing the nodes each correction moves
/// (module docs).
#[inline(always)]
pub fn visit(
    range: Range<usize>,
    near: Option<&NearSet>,
    offset: usize,
    x: &mut [Vec3],
    mut one: impl FnMut(usize, &mut [Vec3]) -> Option<(usize, usize)>,
) {
    let Some(set) = near else {
        for s in range {
            one(s, x);
        }
        return;
    };
    set.repair_all(offset, x);
    set.for_each_near(range, |s| {
        if let Some((i, j)) = one(s, x) {
            set.repair(offset + i, &x[i]);
            set.repair(offset + j, &x[j]);
        }
    });
}
