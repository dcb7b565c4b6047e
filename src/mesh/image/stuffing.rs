//! Isosurface stuffing (Labelle and Shewchuk 2007, "Isosurface Stuffing: Fast
//! Tetrahedral Meshes with Good Dihedral Angles"): a tetrahedral mesh of `{phi > 0}`
//! for any continuous `phi`, free of the voxel grid, with bounded dihedral angles.
//!
//! 1. **Lattice.** The body-centred cubic (BCC) lattice of spacing `h`: the corners of
//!    a cubic grid and the centres of its cells. Each pair of cells sharing a face
//!    gives four tetrahedra (the two centres and one edge of the shared face each),
//!    so every BCC tetrahedron has two *long* edges of length `h` (centre to centre,
//!    corner to corner, both along an axis) and four *short* edges of `h sqrt(3)/2`.
//!    All its dihedral angles are 60 or 90 degrees.
//! 2. **Signs and cut points.** `phi` at each lattice vertex gives a sign (`+` inside,
//!    `-` outside, `0` on the surface); an edge whose ends have opposite signs holds a
//!    cut point, the root of `phi` along it (Illinois regula falsi on `phi` itself,
//!    not a linear guess).
//! 3. **Warping.** A vertex whose cut point on some edge lies closer than
//!    `alpha_long = 0.24511` (long edges) or `alpha_short = 0.41433` (short edges) of
//!    that edge's length is moved onto the nearest such cut point and becomes `0`; the
//!    cut points of its other edges disappear. This removes the slivers a cut point
//!    next to a vertex would make.
//! 4. **Stencils.** Each BCC tetrahedron with a `+` vertex becomes the tetrahedra of its
//!    part inside: the whole tetrahedron (no `-`), one tetrahedron (one `+`), a
//!    pyramid of two (`++0-`), or a prism of three (`++--` and `+++-`). A
//!    quadrilateral face shared by two lattice tetrahedra is split the same way from
//!    both sides: one whose `+` edge is short takes the diagonal from the cut point on
//!    the face's long edge; one whose `+` edge is long follows the paper's *parity
//!    rule* on lattice coordinates (exact integers, so warping cannot change it); the
//!    free quadrilateral on the surface takes the diagonal that leaves the prism
//!    splittable and the better worst element.
//!
//! With these parameters the paper proves every dihedral angle lies between 10.7 and
//! 164.8 degrees for a smooth enough surface (sampled finely enough by `h`); the
//! tests measure the angles of what is built. Where two parts of the body touch along
//! one edge or at one vertex only (a feature thinner than `h`), the tetrahedra on the
//! smaller side are removed so the surface is a 2-manifold, and reported.

use crate::mesh::{tet_volume, Vec3};
use serde::Serialize;
use std::collections::HashMap;

/// Warp threshold on long (axis-aligned) lattice edges, as a fraction of the edge.
pub const ALPHA_LONG: f64 = 0.24511;
/// Warp threshold on short (diagonal) lattice edges.
pub const ALPHA_SHORT: f64 = 0.41433;
/// Aspect ratio above which the improvement pass after stuffing moves a tetrahedron's nodes.
pub const TARGET_ASPECT: f64 = 3.0;
/// The most lattice vertices one call may make (64 Mi: 0.5 GiB of values and as much
/// of signs and ids). The tetrahedra made are bounded separately by
/// [`crate::mesh::MAX_TETS`], checked as they are made.
pub const MAX_LATTICE: usize = 1 << 26;

/// What stuffing did.
#[derive(Debug, Clone, Default, Serialize)]
pub struct StuffingReport {
    /// Lattice spacing `h` (m): the long edge of a BCC tetrahedron.
    pub spacing: f64,
    /// Lattice vertices evaluated.
    pub lattice_vertices: usize,
    /// Lattice edges crossing the surface whose cut point was computed (some are
    /// dropped again when a vertex warps).
    pub cut_edges: usize,
    /// Lattice vertices moved onto the surface.
    pub warped: usize,
    /// Lattice tetrahedra with all four vertices on the surface, left out (slivers).
    pub flat_dropped: usize,
    /// Tetrahedra removed where parts touched along an edge only.
    pub nonmanifold_removed: usize,
    /// Volume (m^3) of those tetrahedra.
    pub nonmanifold_removed_volume: f64,
    /// Nodes (interior, or surface nodes along the level set) moved to improve
    /// tetrahedra above the target aspect ratio.
    pub improved_nodes: usize,
    /// Largest aspect ratio before that.
    pub worst_aspect_before: f64,
    /// Largest aspect ratio after it.
    pub worst_aspect_after: f64,
}

/// Lattice geometry: corners `lo + h (i, j, k)` for `i <= nc`, centres at the cell
/// midpoints for `i < nc`.
struct Lattice {
    lo: Vec3,
    h: f64,
    nc: [usize; 3],
    corners: usize,
}

impl Lattice {
    fn corner_id(&self, i: usize, j: usize, k: usize) -> u32 {
        (i + (self.nc[0] + 1) * (j + (self.nc[1] + 1) * k)) as u32
    }
    fn centre_id(&self, i: usize, j: usize, k: usize) -> u32 {
        (self.corners + i + self.nc[0] * (j + self.nc[1] * k)) as u32
    }
    /// Doubled integer coordinates (corners even, centres odd) and whether a corner.
    fn coords(&self, id: u32) -> ([i64; 3], bool) {
        let id = id as usize;
        if id < self.corners {
            let (a, b) = (self.nc[0] + 1, self.nc[1] + 1);
            let c = [id % a, (id / a) % b, id / (a * b)];
            (c.map(|x| 2 * x as i64), true)
        } else {
            let id = id - self.corners;
            let (a, b) = (self.nc[0], self.nc[1]);
            let c = [id % a, (id / a) % b, id / (a * b)];
            (c.map(|x| 2 * x as i64 + 1), false)
        }
    }
    fn position(&self, id: u32) -> Vec3 {
        let (c, _) = self.coords(id);
        self.lo + Vec3::new(c[0] as f64, c[1] as f64, c[2] as f64) * (self.h / 2.0)
    }
    /// The lattice neighbours of `id` (6 along the axes, 8 diagonal) and whether each
    /// edge is long.
    fn neighbours(&self, id: u32, out: &mut Vec<(u32, bool)>) {
        out.clear();
        let (c, corner) = self.coords(id);
        let g = if corner {
            c.map(|x| x / 2)
        } else {
            c.map(|x| (x - 1) / 2)
        };
        let lim = if corner {
            self.nc.map(|n| n as i64 + 1)
        } else {
            self.nc.map(|n| n as i64)
        };
        for axis in 0..3 {
            for d in [-1i64, 1] {
                let mut q = g;
                q[axis] += d;
                if q[axis] < 0 || q[axis] >= lim[axis] {
                    continue;
                }
                let q = q.map(|x| x as usize);
                out.push((
                    if corner {
                        self.corner_id(q[0], q[1], q[2])
                    } else {
                        self.centre_id(q[0], q[1], q[2])
                    },
                    true,
                ));
            }
        }
        for b in 0..8usize {
            let d = [b & 1, (b >> 1) & 1, (b >> 2) & 1].map(|x| x as i64);
            if corner {
                // Centres of the eight cells around the corner.
                let q = [0, 1, 2].map(|a| g[a] - d[a]);
                if (0..3).any(|a| q[a] < 0 || q[a] >= self.nc[a] as i64) {
                    continue;
                }
                out.push((
                    self.centre_id(q[0] as usize, q[1] as usize, q[2] as usize),
                    false,
                ));
            } else {
                let q = [0, 1, 2].map(|a| (g[a] + d[a]) as usize);
                out.push((self.corner_id(q[0], q[1], q[2]), false));
            }
        }
    }
}

fn edge_key(a: u32, b: u32) -> u64 {
    let (a, b) = if a < b { (a, b) } else { (b, a) };
    (a as u64) << 32 | b as u64
}

/// The root of `phi` on the segment from `a` (phi > 0) to `b` (phi < 0).
pub(super) fn root(
    phi: &(impl Fn(&Vec3) -> f64 + ?Sized),
    a: Vec3,
    fa: f64,
    b: Vec3,
    fb: f64,
) -> Vec3 {
    // Illinois regula falsi on t in [0, 1].
    let (mut t0, mut f0, mut t1, mut f1) = (0.0f64, fa, 1.0f64, fb);
    let mut side = 0i32;
    for _ in 0..60 {
        let t = (t0 * f1 - t1 * f0) / (f1 - f0);
        let f = phi(&(a + (b - a) * t));
        if f == 0.0 || (t1 - t0).abs() < 1e-9 {
            return a + (b - a) * t;
        }
        if (f > 0.0) == (f0 > 0.0) {
            t0 = t;
            f0 = f;
            if side == -1 {
                f1 /= 2.0;
            }
            side = -1;
        } else {
            t1 = t;
            f1 = f;
            if side == 1 {
                f0 /= 2.0;
            }
            side = 1;
        }
    }
    a + (b - a) * (t0 * f1 - t1 * f0) / (f1 - f0)
}

/// The mesh stuffing makes.
#[derive(Debug, Clone)]
pub struct Stuffed {
    /// Node positions (m).
    pub nodes: Vec<Vec3>,
    /// Positively oriented tetrahedra.
    pub tets: Vec<[u32; 4]>,
    /// What was done.
    pub report: StuffingReport,
}

/// Stuffs `{phi > 0}` inside the box `[lo, hi]` (where `phi` must be negative on and
/// beyond the box's faces) with a BCC lattice of spacing `h`.
pub fn stuff(phi: impl Fn(&Vec3) -> f64, lo: Vec3, hi: Vec3, h: f64) -> Result<Stuffed, String> {
    if !(h.is_finite() && h > 0.0) {
        return Err(format!("lattice spacing {h} m is not a positive length"));
    }
    // The lattice is anchored at the world origin (corners at multiples of h), with
    // one empty cell of margin all round.
    let lo = (lo / h).map(|x| (x.floor() - 1.0) * h);
    let ext = hi + Vec3::repeat(h) - lo;
    let ncf = ext.map(|e| (e / h).ceil().max(1.0));
    let verts = (ncf.x + 1.0) * (ncf.y + 1.0) * (ncf.z + 1.0) + ncf.x * ncf.y * ncf.z;
    if !verts.is_finite() || verts > MAX_LATTICE as f64 {
        return Err(format!(
            "a lattice of spacing {:.3} mm over {:.1} x {:.1} x {:.1} mm needs {verts:.3e} vertices, more than the limit of {MAX_LATTICE}: choose a larger target edge",
            h * 1e3,
            ext.x * 1e3,
            ext.y * 1e3,
            ext.z * 1e3
        ));
    }
    let nc = [ncf.x as usize, ncf.y as usize, ncf.z as usize];
    let corners = (nc[0] + 1) * (nc[1] + 1) * (nc[2] + 1);
    let lat = Lattice { lo, h, nc, corners };
    let total = corners + nc[0] * nc[1] * nc[2];
    // 2. Values and signs.
    let value: Vec<f64> = (0..total as u32).map(|v| phi(&lat.position(v))).collect();
    if let Some(v) = value.iter().position(|f| !f.is_finite()) {
        let p = lat.position(v as u32);
        return Err(format!(
            "the level set is {} at ({:.6}, {:.6}, {:.6}) m",
            value[v], p.x, p.y, p.z
        ));
    }
    let mut sign: Vec<i8> = value
        .iter()
        .map(|&f| {
            if f > 0.0 {
                1
            } else if f < 0.0 {
                -1
            } else {
                0
            }
        })
        .collect();
    let mut cuts: HashMap<u64, Vec3> = HashMap::new();
    let mut cut_edges = 0usize;
    // 3. Warping, vertex by vertex (a warped vertex's value is 0 for those after it).
    let mut warped: HashMap<u32, Vec3> = HashMap::new();
    let mut nb = Vec::with_capacity(14);
    for v in 0..total as u32 {
        let sv = sign[v as usize];
        if sv == 0 {
            continue;
        }
        lat.neighbours(v, &mut nb);
        let pv = lat.position(v);
        let mut best: Option<(f64, Vec3)> = None;
        for &(u, long) in &nb {
            if sign[u as usize] != -sv {
                continue;
            }
            let key = edge_key(v, u);
            let pu = lat.position(u);
            let c = *cuts.entry(key).or_insert_with(|| {
                cut_edges += 1;
                if sv > 0 {
                    root(&phi, pv, value[v as usize], pu, value[u as usize])
                } else {
                    root(&phi, pu, value[u as usize], pv, value[v as usize])
                }
            });
            let alpha = (c - pv).norm() / (pu - pv).norm();
            let limit = if long { ALPHA_LONG } else { ALPHA_SHORT };
            if alpha < limit && best.is_none_or(|(a, _)| alpha < a) {
                best = Some((alpha, c));
            }
        }
        if let Some((_, c)) = best {
            warped.insert(v, c);
            sign[v as usize] = 0;
            for &(u, _) in &nb {
                cuts.remove(&edge_key(v, u));
            }
        }
    }
    // 4. Stencils over every BCC tetrahedron.
    let mut b = Builder {
        lat: &lat,
        sign: &sign,
        warped: &warped,
        cuts: &cuts,
        node_of: HashMap::new(),
        cut_of: HashMap::new(),
        nodes: Vec::new(),
        tets: Vec::new(),
        flat: 0,
    };
    for k in 0..nc[2] {
        for j in 0..nc[1] {
            for i in 0..nc[0] {
                let c0 = lat.centre_id(i, j, k);
                let g = [i, j, k];
                for axis in 0..3 {
                    if g[axis] + 1 >= nc[axis] {
                        continue;
                    }
                    let mut n = g;
                    n[axis] += 1;
                    let c1 = lat.centre_id(n[0], n[1], n[2]);
                    // The shared face's corners, in cyclic order.
                    let (u, w) = ((axis + 1) % 3, (axis + 2) % 3);
                    let ring: [u32; 4] = [(0, 0), (1, 0), (1, 1), (0, 1)].map(|(du, dw)| {
                        let mut q = n;
                        q[u] += du;
                        q[w] += dw;
                        lat.corner_id(q[0], q[1], q[2])
                    });
                    for m in 0..4 {
                        b.tet([c0, c1, ring[m], ring[(m + 1) % 4]])?;
                    }
                    if b.tets.len() > crate::mesh::MAX_TETS {
                        return Err(format!(
                            "stuffing at a spacing of {:.3} mm makes more than {} tetrahedra: choose a larger target edge",
                            h * 1e3,
                            crate::mesh::MAX_TETS
                        ));
                    }
                }
            }
        }
    }
    let Builder {
        mut nodes,
        mut tets,
        flat,
        ..
    } = b;
    let (removed, removed_volume) = make_manifold(&mut nodes, &mut tets);
    let (improved, worst_before, worst_after) =
        improve(&mut nodes, &tets, h, TARGET_ASPECT, &|_, surface, c| {
            if surface {
                project(&phi, c, h).map_or(Place::Reject, Place::Bound)
            } else {
                Place::Free(c)
            }
        });
    Ok(Stuffed {
        nodes,
        tets,
        report: StuffingReport {
            spacing: h,
            lattice_vertices: total,
            cut_edges,
            warped: warped.len(),
            flat_dropped: flat,
            nonmanifold_removed: removed,
            nonmanifold_removed_volume: removed_volume,
            improved_nodes: improved,
            worst_aspect_before: worst_before,
            worst_aspect_after: worst_after,
        },
    })
}

struct Builder<'a> {
    lat: &'a Lattice,
    sign: &'a [i8],
    warped: &'a HashMap<u32, Vec3>,
    cuts: &'a HashMap<u64, Vec3>,
    node_of: HashMap<u32, u32>,
    cut_of: HashMap<u64, u32>,
    nodes: Vec<Vec3>,
    tets: Vec<[u32; 4]>,
    flat: usize,
}

impl Builder<'_> {
    fn pos(&self, v: u32) -> Vec3 {
        self.warped
            .get(&v)
            .copied()
            .unwrap_or_else(|| self.lat.position(v))
    }
    fn node(&mut self, v: u32) -> u32 {
        if let Some(&n) = self.node_of.get(&v) {
            return n;
        }
        let n = self.nodes.len() as u32;
        let p = self.pos(v);
        self.nodes.push(p);
        self.node_of.insert(v, n);
        n
    }
    fn cut(&mut self, a: u32, b: u32) -> Result<u32, String> {
        let key = edge_key(a, b);
        if let Some(&n) = self.cut_of.get(&key) {
            return Ok(n);
        }
        let p = *self.cuts.get(&key).ok_or_else(|| {
            format!("isosurface stuffing: no cut point on lattice edge {a}-{b} (internal error)")
        })?;
        let n = self.nodes.len() as u32;
        self.nodes.push(p);
        self.cut_of.insert(key, n);
        Ok(n)
    }

    /// For the quadrilateral that face `(p, q, n)` (`p`, `q` inside, `n` outside) leaves
    /// inside, whether its diagonal is `p - cut(q, n)` (else `q - cut(p, n)`). Slots
    /// index `l`; slots 0, 1 are the centres and 2, 3 the corners, so a long edge joins
    /// slots differing in the lowest bit only.
    fn diag_first(&self, l: &[u32; 4], p: usize, q: usize, n: usize) -> bool {
        let long = |a: usize, b: usize| a ^ b == 1;
        if long(p, q) {
            // Parity rule: the diagonal from lattice vertex P to the cut point C on the
            // opposite short edge is taken when the number of axes with P > C is odd
            // exactly when the inside edge joins corners.
            let (cp, _) = self.lat.coords(l[p]);
            let (cq, _) = self.lat.coords(l[q]);
            let (cn, _) = self.lat.coords(l[n]);
            let odd = (0..3).filter(|&a| 2 * cp[a] > cq[a] + cn[a]).count() % 2 == 1;
            odd == (p >= 2)
        } else {
            // The diagonal ends at the cut point on the face's long edge.
            !long(p, n)
        }
    }

    fn emit(&mut self, t: [u32; 4]) {
        let p = t.map(|v| self.nodes[v as usize]);
        let mut t = t;
        if tet_volume(&p[0], &p[1], &p[2], &p[3]) < 0.0 {
            t.swap(2, 3);
        }
        self.tets.push(t);
    }

    /// Emits the tetrahedra of a pyramid ([`pyramid`]).
    fn pyramid(&mut self, z: u32, q: [u32; 4], first: bool) {
        for t in pyramid(z, q, first) {
            self.emit(t);
        }
    }

    /// Emits the tetrahedra of a prism ([`prism`]).
    fn prism(&mut self, a: [u32; 3], b: [u32; 3], rising: [bool; 3]) {
        for t in prism(a, b, rising) {
            self.emit(t);
        }
    }

    /// The worst shape quality of a prism split (for choosing a free diagonal).
    fn prism_quality(&self, a: [u32; 3], b: [u32; 3], rising: [bool; 3]) -> f64 {
        prism(a, b, rising)
            .iter()
            .map(|t| crate::mesh::quality::shape_quality(&t.map(|v| self.nodes[v as usize])).abs())
            .fold(f64::INFINITY, f64::min)
    }

    /// One BCC tetrahedron `l` (centres in slots 0, 1; corners in 2, 3).
    fn tet(&mut self, l: [u32; 4]) -> Result<(), String> {
        let s = l.map(|v| self.sign[v as usize]);
        let ins: Vec<usize> = (0..4).filter(|&i| s[i] > 0).collect();
        let zer: Vec<usize> = (0..4).filter(|&i| s[i] == 0).collect();
        let outs: Vec<usize> = (0..4).filter(|&i| s[i] < 0).collect();
        if ins.is_empty() {
            // Nothing inside. A tetrahedron with all four vertices on the surface is
            // left out too: four points on a smooth surface at mutual distances of
            // about h are nearly coplanar (a sliver), and the body loses only that
            // sliver.
            self.flat += (zer.len() == 4) as usize;
            return Ok(());
        }
        if outs.is_empty() {
            let t = l.map(|v| self.node(v));
            self.emit(t);
            return Ok(());
        }
        match (ins.len(), zer.len(), outs.len()) {
            (1, _, _) => {
                let p = ins[0];
                let mut t = [0u32; 4];
                for i in 0..4 {
                    t[i] = if s[i] < 0 {
                        self.cut(l[i], l[p])?
                    } else {
                        self.node(l[i])
                    };
                }
                self.emit(t);
            }
            (2, 1, 1) => {
                let (p, q, z, n) = (ins[0], ins[1], zer[0], outs[0]);
                let first = self.diag_first(&l, p, q, n);
                let quad = [
                    self.node(l[p]),
                    self.node(l[q]),
                    self.cut(l[q], l[n])?,
                    self.cut(l[p], l[n])?,
                ];
                let z = self.node(l[z]);
                self.pyramid(z, quad, first);
            }
            (2, 0, 2) => {
                let (p, q, m, n) = (ins[0], ins[1], outs[0], outs[1]);
                let r0 = self.diag_first(&l, p, q, m);
                let r2 = !self.diag_first(&l, p, q, n);
                let a = [
                    self.node(l[p]),
                    self.cut(l[p], l[m])?,
                    self.cut(l[p], l[n])?,
                ];
                let b = [
                    self.node(l[q]),
                    self.cut(l[q], l[m])?,
                    self.cut(l[q], l[n])?,
                ];
                // The cut quadrilateral (middle) is free: keep the split possible, and
                // of two possible take the better worst element.
                let r1 = if r0 == r2 {
                    !r0
                } else {
                    let qa = self.prism_quality(a, b, [r0, true, r2]);
                    let qb = self.prism_quality(a, b, [r0, false, r2]);
                    qa >= qb
                };
                self.prism(a, b, [r0, r1, r2]);
            }
            (3, 0, 1) => {
                let (x, y, w, n) = (ins[0], ins[1], ins[2], outs[0]);
                let r = [
                    self.diag_first(&l, x, y, n),
                    self.diag_first(&l, y, w, n),
                    self.diag_first(&l, w, x, n),
                ];
                if r[0] == r[1] && r[1] == r[2] {
                    return Err(format!(
                        "isosurface stuffing: lattice tetrahedron {l:?} has a prism with cyclic diagonals (internal error)"
                    ));
                }
                let a = [self.node(l[x]), self.node(l[y]), self.node(l[w])];
                let b = [
                    self.cut(l[x], l[n])?,
                    self.cut(l[y], l[n])?,
                    self.cut(l[w], l[n])?,
                ];
                self.prism(a, b, r);
            }
            other => {
                return Err(format!(
                    "isosurface stuffing: unexpected sign pattern {other:?} (internal error)"
                ))
            }
        }
        Ok(())
    }
}

/// The two tetrahedra of the pyramid with apex `z` over the cyclic quadrilateral `q`,
/// split by the diagonal `q0 - q2` if `first`, else `q1 - q3`.
fn pyramid(z: u32, q: [u32; 4], first: bool) -> [[u32; 4]; 2] {
    if first {
        [[z, q[0], q[1], q[2]], [z, q[0], q[2], q[3]]]
    } else {
        [[z, q[0], q[1], q[3]], [z, q[1], q[2], q[3]]]
    }
}

/// The three tetrahedra of the triangular prism `a` (bottom) to `b` (top), `a[i]`
/// under `b[i]`. `rising[i]` says whether the quadrilateral `(a_i, a_i+1, b_i+1, b_i)`
/// is split by `a_i - b_i+1` (else `a_i+1 - b_i`); not all three may be equal (the
/// callers never ask for that: a cyclic prism has no split without a new point).
fn prism(a: [u32; 3], b: [u32; 3], rising: [bool; 3]) -> [[u32; 4]; 3] {
    for i in 0..3 {
        let (prev, next) = ((i + 2) % 3, (i + 1) % 3);
        // The opposite quadrilateral (a_next, a_prev, b_prev, b_next); rising[next] is
        // its diagonal a_next - b_prev.
        let base = [a[next], a[prev], b[prev], b[next]];
        if rising[i] && !rising[prev] {
            // a_i carries two diagonals: it takes the top triangle, then the pyramid
            // over the opposite quadrilateral.
            let [p, q] = pyramid(a[i], base, rising[next]);
            return [[a[i], b[0], b[1], b[2]], p, q];
        }
        if !rising[i] && rising[prev] {
            // b_i carries a_next - b_i and a_prev - b_i.
            let [p, q] = pyramid(b[i], base, rising[next]);
            return [[b[i], a[0], a[1], a[2]], p, q];
        }
    }
    unreachable!("prism with cyclic diagonals {rising:?}");
}

/// Node to tetrahedra, as CSR `(start, list)`: the tets of node `v` are
/// `list[start[v]..start[v + 1]]`.
pub(crate) fn node_tets(n: usize, tets: &[[u32; 4]]) -> (Vec<usize>, Vec<u32>) {
    let mut start = vec![0usize; n + 1];
    for t in tets {
        for &v in t {
            start[v as usize + 1] += 1;
        }
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut list = vec![0u32; start[n]];
    for (ti, t) in tets.iter().enumerate() {
        for &v in t {
            list[fill[v as usize]] = ti as u32;
            fill[v as usize] += 1;
        }
    }
    (start, list)
}

/// Which nodes lie on the boundary of the tetrahedra.
pub(crate) fn surface_nodes(n: usize, tets: &[[u32; 4]]) -> Vec<bool> {
    let mut out = vec![false; n];
    for v in crate::mesh::boundary_faces(tets).into_iter().flatten() {
        out[v as usize] = true;
    }
    out
}

/// Where [`improve`] may put a node's candidate position.
pub(crate) enum Place {
    /// Here, anywhere within half the spacing of where the node started.
    Free(Vec3),
    /// Here, on a boundary (projected onto it), within a quarter of the spacing.
    Bound(Vec3),
    /// Nowhere: the candidate is dropped.
    Reject,
}

/// Moves the nodes of tetrahedra whose aspect ratio exceeds `target`, one at a time,
/// by a compass search (steps of h/4 down to h/32 along the axes and towards the
/// centroid of the node's neighbours), keeping a move only when the worst aspect
/// ratio of the tetrahedra around the node drops and none inverts. Each candidate
/// goes through `place(node, on_surface, candidate)` first: stuffing projects a
/// surface node's candidate back onto `phi = 0` (Newton steps along the gradient), so
/// the boundary stays on the level set; the region cut also keeps interface nodes
/// on their interface. Returns the nodes moved and the worst aspect ratio before and
/// after.
pub(crate) fn improve(
    nodes: &mut [Vec3],
    tets: &[[u32; 4]],
    h: f64,
    target: f64,
    place: &dyn Fn(usize, bool, Vec3) -> Place,
) -> (usize, f64, f64) {
    use crate::mesh::quality::aspect_ratio;
    let n = nodes.len();
    let surface = surface_nodes(n, tets);
    let (start, around) = node_tets(n, tets);
    let aspect = |nodes: &[Vec3], t: usize| aspect_ratio(&tets[t].map(|v| nodes[v as usize]));
    let worst = |nodes: &[Vec3]| {
        (0..tets.len())
            .map(|t| aspect(nodes, t))
            .fold(1.0f64, f64::max)
    };
    let before = worst(nodes);
    let mut moved = vec![false; n];
    for _round in 0..4 {
        let mut work: Vec<u32> = Vec::new();
        for (ti, t) in tets.iter().enumerate() {
            if aspect(nodes, ti) > target {
                work.extend(t.iter().copied());
            }
        }
        work.sort_unstable();
        work.dedup();
        if work.is_empty() {
            break;
        }
        let mut any = false;
        for v in work {
            let vi = v as usize;
            let ring = &around[start[vi]..start[vi + 1]];
            // The local objective at position p: the worst aspect ratio around v, or
            // infinity if a tetrahedron would invert.
            let score = |nodes: &mut [Vec3], p: Vec3| {
                let keep = nodes[vi];
                nodes[vi] = p;
                let mut w = 1.0f64;
                for &t in ring {
                    let q = tets[t as usize].map(|u| nodes[u as usize]);
                    if tet_volume(&q[0], &q[1], &q[2], &q[3]) <= 0.0 {
                        w = f64::INFINITY;
                        break;
                    }
                    w = w.max(aspect_ratio(&q));
                }
                nodes[vi] = keep;
                w
            };
            let mut cur = score(nodes, nodes[vi]);
            // No node goes further than a quarter of the spacing (on a boundary) or
            // half of it (interior) from where stuffing put it.
            let origin = nodes[vi];
            let mut centroid = Vec3::zeros();
            let mut count = 0.0;
            for &t in ring {
                for &u in &tets[t as usize] {
                    if u != v {
                        centroid += nodes[u as usize];
                        count += 1.0;
                    }
                }
            }
            centroid /= count;
            let mut step = h / 4.0;
            let mut evals = 0;
            while step >= h / 32.0 && evals < 200 {
                let p = nodes[vi];
                let towards = (centroid - p).try_normalize(1e-30).unwrap_or(Vec3::x());
                let dirs = [
                    Vec3::x(),
                    -Vec3::x(),
                    Vec3::y(),
                    -Vec3::y(),
                    Vec3::z(),
                    -Vec3::z(),
                    towards,
                ];
                let mut best = (cur, p);
                for d in dirs {
                    let (c, reach) = match place(vi, surface[vi], p + d * step) {
                        Place::Free(c) => (c, 0.5 * h),
                        Place::Bound(c) => (c, 0.25 * h),
                        Place::Reject => continue,
                    };
                    if (c - origin).norm() > reach {
                        continue;
                    }
                    let s = score(nodes, c);
                    evals += 1;
                    if s < best.0 {
                        best = (s, c);
                    }
                }
                if best.0 < cur {
                    cur = best.0;
                    nodes[vi] = best.1;
                    moved[vi] = true;
                    any = true;
                } else {
                    step /= 2.0;
                }
            }
        }
        if !any {
            break;
        }
    }
    let after = worst(nodes);
    (moved.iter().filter(|&&m| m).count(), before, after)
}

/// `p` moved onto `phi = 0` by Newton steps along the central-difference gradient;
/// `None` if that does not converge to 1e-6 h within a fifth of `h`.
pub(super) fn project(phi: &(impl Fn(&Vec3) -> f64 + ?Sized), p: Vec3, h: f64) -> Option<Vec3> {
    let e = 1e-3 * h;
    let mut q = p;
    for _ in 0..8 {
        let f = phi(&q);
        let g = Vec3::new(
            phi(&(q + Vec3::x() * e)) - phi(&(q - Vec3::x() * e)),
            phi(&(q + Vec3::y() * e)) - phi(&(q - Vec3::y() * e)),
            phi(&(q + Vec3::z() * e)) - phi(&(q - Vec3::z() * e)),
        ) / (2.0 * e);
        let g2 = g.norm_squared();
        if g2 < 1e-30 {
            return None;
        }
        let d = g * (f / g2);
        q -= d;
        if d.norm() < 1e-6 * h {
            return ((q - p).norm() < 0.2 * h).then_some(q);
        }
    }
    None
}

/// Groups the tetrahedra `ring` (all those around one edge or vertex) into fans joined
/// through shared faces, and marks in `drop` those of every fan but the largest.
fn mark_small_fans(tets: &[[u32; 4]], ring: &[usize], drop: &mut [bool]) {
    let mut fan = vec![usize::MAX; ring.len()];
    let mut sizes = Vec::new();
    for s in 0..ring.len() {
        if fan[s] != usize::MAX {
            continue;
        }
        let id = sizes.len();
        sizes.push(0usize);
        fan[s] = id;
        let mut stack = vec![s];
        while let Some(x) = stack.pop() {
            sizes[id] += 1;
            let tx = tets[ring[x]];
            for y in 0..ring.len() {
                if fan[y] == usize::MAX
                    && tx.iter().filter(|u| tets[ring[y]].contains(u)).count() == 3
                {
                    fan[y] = id;
                    stack.push(y);
                }
            }
        }
    }
    if sizes.len() > 1 {
        let keep = (0..sizes.len()).max_by_key(|&i| sizes[i]).unwrap_or(0);
        for (x, &f) in fan.iter().enumerate() {
            if f != keep {
                drop[ring[x]] = true;
            }
        }
    }
}

/// Connected components of the graph of `edges` (the cycles of a vertex's link).
pub(crate) fn cycles(edges: &[[u32; 2]]) -> usize {
    let mut parent: HashMap<u32, u32> = HashMap::new();
    fn find(p: &mut HashMap<u32, u32>, x: u32) -> u32 {
        let mut r = x;
        while let Some(&q) = p.get(&r) {
            if q == r {
                break;
            }
            r = q;
        }
        p.insert(x, r);
        r
    }
    for &[a, b] in edges {
        parent.entry(a).or_insert(a);
        parent.entry(b).or_insert(b);
        let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
        if ra != rb {
            parent.insert(ra, rb);
        }
    }
    let keys: Vec<u32> = parent.keys().copied().collect();
    let mut roots: Vec<u32> = keys.into_iter().map(|k| find(&mut parent, k)).collect();
    roots.sort_unstable();
    roots.dedup();
    roots.len()
}

/// Removes, around every surface edge shared by more than two surface triangles, the
/// tetrahedra of all but the largest face-connected fan, until the surface is a
/// 2-manifold; drops the nodes left unused. Returns the count and volume removed.
///
/// Each round checks only where the last one changed the mesh: an edge's count of
/// surface triangles, a vertex's fans and its link in the surface change only when a
/// tetrahedron holding them goes, so after the first round only the edges and vertices
/// of the tetrahedra removed are looked at again (the same removals as checking the
/// whole mesh every round, at a cost of the changes rather than of the mesh).
fn make_manifold(nodes: &mut Vec<Vec3>, tets: &mut Vec<[u32; 4]>) -> (usize, f64) {
    let (mut removed, mut volume) = (0usize, 0.0f64);
    let key3 = |mut f: [u32; 3]| {
        f.sort_unstable();
        f
    };
    let key2 = |a: u32, b: u32| [a.min(b), a.max(b)];
    let mut faces: HashMap<[u32; 3], u32> = HashMap::with_capacity(tets.len() * 2);
    for t in tets.iter() {
        for f in crate::mesh::tet_faces(*t) {
            *faces.entry(key3(f)).or_insert(0) += 1;
        }
    }
    // Surface triangles per edge.
    let mut edge_count: HashMap<[u32; 2], u32> = HashMap::new();
    for (f, &c) in &faces {
        if c == 1 {
            for (a, b) in [(f[0], f[1]), (f[1], f[2]), (f[0], f[2])] {
                *edge_count.entry(key2(a, b)).or_insert(0) += 1;
            }
        }
    }
    let (start, list) = node_tets(nodes.len(), tets);
    let mut alive = vec![true; tets.len()];
    let around = |v: u32, alive: &[bool]| -> Vec<usize> {
        list[start[v as usize]..start[v as usize + 1]]
            .iter()
            .map(|&t| t as usize)
            .filter(|&t| alive[t])
            .collect()
    };
    // Where to look next: `None` is everywhere. The edges to check for more than two
    // surface triangles, and the vertices to check for pinches (kept until checked).
    let mut edges_to_check: Option<Vec<[u32; 2]>> = None;
    let mut verts_to_check: Option<Vec<u32>> = None;
    // The marks of a round, and the tetrahedra it looked at (whose marks it clears).
    let mut drop = vec![false; tets.len()];
    let mut looked: Vec<usize> = Vec::new();
    for _round in 0..1024 {
        let mut bad: Vec<[u32; 2]> = match &edges_to_check {
            None => edge_count
                .iter()
                .filter(|(_, &c)| c > 2)
                .map(|(e, _)| *e)
                .collect(),
            Some(es) => es
                .iter()
                .copied()
                .filter(|e| edge_count.get(e).is_some_and(|&c| c > 2))
                .collect(),
        };
        bad.sort_unstable();
        bad.dedup();
        looked.clear();
        let pinch_round = bad.is_empty();
        if !pinch_round {
            for e in &bad {
                let ring: Vec<usize> = around(e[0], &alive)
                    .into_iter()
                    .filter(|&t| tets[t].contains(&e[1]))
                    .collect();
                mark_small_fans(tets, &ring, &mut drop);
                looked.extend_from_slice(&ring);
            }
        } else {
            // Edges are manifold; now vertices where parts touch at a point only: the
            // tetrahedra around such a vertex fall into several face-connected fans,
            // or form one fan with the surface pinched at the vertex (its link in the
            // surface two cycles or more: a gap narrowing to the point), when they
            // all go, which opens the gap there.
            let mut verts: Vec<u32> = match verts_to_check.take() {
                None => faces
                    .iter()
                    .filter(|(_, &c)| c == 1)
                    .flat_map(|(f, _)| f.iter().copied())
                    .collect(),
                Some(vs) => vs,
            };
            verts.sort_unstable();
            verts.dedup();
            for v in verts {
                let ring = around(v, &alive);
                let link: Vec<[u32; 2]> = ring
                    .iter()
                    .flat_map(|&t| crate::mesh::tet_faces(tets[t]))
                    .filter(|f| f.contains(&v) && faces.get(&key3(*f)) == Some(&1))
                    .map(|f| {
                        let mut o = f.into_iter().filter(|&u| u != v);
                        [o.next().unwrap_or(v), o.next().unwrap_or(v)]
                    })
                    .collect();
                if link.is_empty() {
                    continue;
                }
                looked.extend_from_slice(&ring);
                let before = ring.iter().filter(|&&t| drop[t]).count();
                mark_small_fans(tets, &ring, &mut drop);
                let fans_marked = ring.iter().filter(|&&t| drop[t]).count() > before;
                if !fans_marked && cycles(&link) > 1 {
                    for &t in &ring {
                        drop[t] = true;
                    }
                }
            }
        }
        looked.sort_unstable();
        looked.dedup();
        let marked: Vec<usize> = looked.iter().copied().filter(|&t| drop[t]).collect();
        for &t in &looked {
            drop[t] = false;
        }
        if marked.is_empty() {
            if pinch_round {
                break;
            }
            // (Not reached: more than two surface triangles at an edge are two fans
            // or more.) Go on to the vertices.
            edges_to_check = Some(Vec::new());
            continue;
        }
        // Take the marked tetrahedra out, keeping the surface counts.
        let mut next_edges = Vec::new();
        let mut next_verts = Vec::new();
        for &ti in &marked {
            alive[ti] = false;
            removed += 1;
            let t = tets[ti];
            let p = t.map(|v| nodes[v as usize]);
            volume += tet_volume(&p[0], &p[1], &p[2], &p[3]).abs();
            for f in crate::mesh::tet_faces(t) {
                let k = key3(f);
                let c = faces.get_mut(&k).map_or(0, |c| {
                    *c = c.saturating_sub(1);
                    *c
                });
                if c == 0 {
                    faces.remove(&k);
                }
                // 1 -> 0: no longer a surface triangle; 2 -> 1: a new one.
                for (a, b) in [(k[0], k[1]), (k[1], k[2]), (k[0], k[2])] {
                    let e = edge_count.entry(key2(a, b)).or_insert(0);
                    match c {
                        0 => *e = e.saturating_sub(1),
                        1 => *e += 1,
                        _ => {}
                    }
                }
            }
            for e in crate::mesh::tet_edges(t) {
                next_edges.push(key2(e[0], e[1]));
            }
            next_verts.extend_from_slice(&t);
        }
        edges_to_check = Some(next_edges);
        // A round on the vertices took the list; a round on the edges adds to it,
        // unless every vertex is still to be looked at.
        verts_to_check = match verts_to_check.take() {
            Some(mut vs) => {
                vs.extend(next_verts);
                Some(vs)
            }
            None if pinch_round => Some(next_verts),
            None => None,
        };
    }
    let mut k = 0;
    tets.retain(|_| {
        k += 1;
        alive[k - 1]
    });
    // Renumber the nodes still used.
    let mut map = vec![u32::MAX; nodes.len()];
    let mut out = Vec::with_capacity(nodes.len());
    for t in tets.iter_mut() {
        for v in t.iter_mut() {
            if map[*v as usize] == u32::MAX {
                map[*v as usize] = out.len() as u32;
                out.push(nodes[*v as usize]);
            }
            *v = map[*v as usize];
        }
    }
    *nodes = out;
    (removed, volume)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generate::{cube_tets, CellSplit};
    use crate::mesh::{quality, TetMesh};

    /// Unit cubes at the given integer corners, each split into the six Kuhn
    /// tetrahedra of its main diagonal, sharing the nodes where they touch.
    fn cubes(at: &[[i64; 3]]) -> (Vec<Vec3>, Vec<[u32; 4]>) {
        let mut ids: HashMap<[i64; 3], u32> = HashMap::new();
        let mut nodes = Vec::new();
        let mut tets = Vec::new();
        let mut node = |p: [i64; 3], nodes: &mut Vec<Vec3>| {
            *ids.entry(p).or_insert_with(|| {
                nodes.push(Vec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
                nodes.len() as u32 - 1
            })
        };
        for c in at {
            for t in cube_tets(CellSplit::Six, false) {
                let mut t = t.map(|b| {
                    node(
                        [
                            c[0] + (b & 1) as i64,
                            c[1] + ((b >> 1) & 1) as i64,
                            c[2] + (b >> 2) as i64,
                        ],
                        &mut nodes,
                    )
                });
                let q = t.map(|v| nodes[v as usize]);
                if tet_volume(&q[0], &q[1], &q[2], &q[3]) < 0.0 {
                    t.swap(2, 3);
                }
                tets.push(t);
            }
        }
        (nodes, tets)
    }

    /// Parts that touch along an edge only, or at a vertex only: the tetrahedra of the
    /// smaller fans there go until the surface is a 2-manifold (a mesh `TetMesh::new`
    /// takes, no vertex pinched), the larger part (a bar of two cubes against one cube)
    /// kept whole; a single body is left as it is.
    #[test]
    fn parts_touching_at_an_edge_or_a_vertex_are_parted() {
        for (what, at) in [
            ("edge", vec![[0, 0, 0], [1, 1, 0]]),
            ("vertex", vec![[0, 0, 0], [1, 1, 1]]),
            ("vertex, bar", vec![[0, 0, 0], [1, 1, 1], [2, 1, 1]]),
            ("one body", vec![[0, 0, 0], [1, 0, 0], [1, 1, 0]]),
        ] {
            let (mut nodes, mut tets) = cubes(&at);
            let n = tets.len();
            let before = TetMesh::new(nodes.clone(), tets.clone(), what)
                .map(|m| quality::stats(&m).pinched_vertices);
            let (r, v) = make_manifold(&mut nodes, &mut tets);
            let bar = tets
                .iter()
                .filter(|t| {
                    t.iter()
                        .all(|&u| nodes[u as usize].iter().all(|&x| x >= 1.0))
                })
                .count();
            let m = TetMesh::new(nodes, tets, what).unwrap();
            let after = quality::stats(&m).pinched_vertices;
            eprintln!("{what}: {r} of {n} removed, pinched before {before:?}, after {after}");
            assert_eq!(after, 0, "{what}");
            assert_eq!(m.tets.len(), n - r, "{what}");
            assert!((v - r as f64 / 6.0).abs() < 1e-12, "{what}: {v}");
            match what {
                "edge" => assert!(before.is_err() && r > 0),
                "vertex" => assert!(before.is_ok_and(|p| p > 0) && r > 0),
                "vertex, bar" => assert!(r > 0 && r <= 6 && bar == 12, "{r} {bar}"),
                _ => assert_eq!((r, before.ok()), (0, Some(0))),
            }
        }
    }

    fn ball(c: Vec3, r: f64) -> impl Fn(&Vec3) -> f64 {
        move |p: &Vec3| r - (p - c).norm()
    }

    #[test]
    fn a_ball_is_stuffed_with_good_angles_and_its_volume() {
        let r = 10e-3;
        let h = 2e-3;
        // Offsets that place the sphere differently against the lattice.
        for (i, c) in [
            Vec3::zeros(),
            Vec3::new(0.2e-3, 0.0, 0.0),
            Vec3::new(0.37e-3, 0.11e-3, 0.93e-3),
            Vec3::new(0.5e-3, 0.5e-3, 0.5e-3),
            Vec3::new(1.21e-3, 0.77e-3, 0.05e-3),
        ]
        .into_iter()
        .enumerate()
        {
            let Stuffed {
                nodes,
                tets,
                report: rep,
            } = stuff(ball(c, r), Vec3::repeat(-r - h), Vec3::repeat(r + h), h).unwrap();
            let m = TetMesh::new(nodes, tets, "ball").unwrap();
            let q = quality::stats(&m);
            let v = m.volume() / (4.0 / 3.0 * std::f64::consts::PI * r.powi(3)) - 1.0;
            eprintln!(
                "offset {i}: {} tets, volume {:+.3} %, dihedral {:.2}..{:.2} deg, warped {}, removed {}",
                q.tets,
                100.0 * v,
                q.min_dihedral_deg,
                q.max_dihedral_deg,
                rep.warped,
                rep.nonmanifold_removed
            );
            assert_eq!(rep.nonmanifold_removed, 0);
            assert_eq!(q.euler_characteristic, 2);
            // Labelle and Shewchuk's bounds for these alphas.
            assert!(q.min_dihedral_deg >= 10.7, "{}", q.min_dihedral_deg);
            assert!(q.max_dihedral_deg <= 164.8, "{}", q.max_dihedral_deg);
            // A polyhedron inscribed in the sphere at h = r/5.
            assert!(v < 0.0 && v > -0.03, "{v}");
            // Every node on the surface lies on the sphere.
            for &s in &m.surface_nodes {
                let d = (m.nodes[s as usize] - c).norm() - r;
                assert!(d.abs() < 1e-9, "surface node {s} off the sphere by {d}");
            }
        }
    }

    #[test]
    fn a_huge_lattice_is_refused() {
        let e = stuff(|_| -1.0, Vec3::zeros(), Vec3::repeat(1.0), 1e-4).unwrap_err();
        assert!(e.contains("more than the limit"), "{e}");
    }

    #[test]
    fn random_balls_and_tori_keep_the_angle_bounds() {
        // A fixed pseudo-random sequence: the same shapes every run.
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut dmin, mut dmax) = (90.0f64, 0.0f64);
        for i in 0..24 {
            let c = Vec3::new(rnd(), rnd(), rnd()) * 1e-3;
            let Stuffed {
                nodes: n,
                tets: t,
                report: rep,
            } = if i % 3 == 2 {
                let phi = move |p: &Vec3| {
                    let q = p - c;
                    let a = (q.x * q.x + q.y * q.y).sqrt() - 8e-3;
                    3e-3 - (a * a + q.z * q.z).sqrt()
                };
                stuff(phi, Vec3::repeat(-13e-3), Vec3::repeat(13e-3), 1e-3).unwrap()
            } else {
                let r = 4e-3 + 8e-3 * rnd();
                stuff(ball(c, r), Vec3::repeat(-13e-3), Vec3::repeat(13e-3), 1e-3).unwrap()
            };
            let m = TetMesh::new(n, t, "shape").unwrap();
            let q = quality::stats(&m);
            assert_eq!(q.euler_characteristic, if i % 3 == 2 { 0 } else { 2 });
            assert_eq!(rep.nonmanifold_removed, 0);
            dmin = dmin.min(q.min_dihedral_deg);
            dmax = dmax.max(q.max_dihedral_deg);
        }
        eprintln!("dihedral angles {dmin:.2} .. {dmax:.2} deg");
        assert!(dmin >= 10.7 && dmax <= 164.8, "{dmin} .. {dmax}");
    }

    #[test]
    fn balls_that_nearly_touch_still_give_a_manifold() {
        // Two balls whose gap sweeps through a lattice spacing: where they meet along
        // a lattice edge only, the smaller side's tetrahedra there are removed.
        let (r, h) = (4e-3, 1e-3);
        let mut removed = 0;
        for g in 0..40 {
            let gap = -0.5e-3 + g as f64 * 0.05e-3;
            let c1 = Vec3::new(0.13e-3, 0.29e-3, 0.41e-3);
            let c2 = c1 + Vec3::new(2.0 * r + gap, 0.31e-3 * (g % 3) as f64, 0.0);
            let phi = move |p: &Vec3| (r - (p - c1).norm()).max(r - (p - c2).norm());
            let s = stuff(phi, Vec3::repeat(-6e-3), Vec3::new(16e-3, 6e-3, 6e-3), h).unwrap();
            removed += s.report.nonmanifold_removed;
            TetMesh::new(s.nodes, s.tets, "two balls").unwrap_or_else(|e| panic!("gap {gap}: {e}"));
        }
        eprintln!("removed {removed} tetrahedra over the sweep");
        assert!(
            removed > 0,
            "the sweep never made parts touch along an edge"
        );
    }
}
