//! Several labels in one mesh: the stuffed mesh of their union, cut along the
//! interfaces between them, each tetrahedron tagged with its label.
//!
//! Each label `k` has its own smoothed indicator `s_k` (the [`super::levelset`] of
//! that label alone, with the same Gaussian as the union's; the union's indicator is
//! their sum, since smoothing is linear). A point belongs to the label whose `s_k` is
//! largest, so the interface between labels `a` and `b` is `s_a = s_b`; on a flat
//! interface between two labels it lies on the voxel faces, as the union's boundary
//! does.
//!
//! ## The cut
//! The union is meshed by isosurface stuffing first ([`super::stuffing`]), with its
//! quality bounds. Then, on that mesh:
//!
//! 1. **Labels at the nodes**: each node takes its largest `s_k`.
//! 2. **Snapping** (the warp of stuffing and of lattice cleaving, Bronson, Levine and
//!    Whitaker 2012): an edge whose ends carry labels `a` and `b` is cut where
//!    `s_a - s_b = 0` (Illinois regula falsi, from the lower-numbered end). A node
//!    whose nearest cut lies within [`SNAP_ALPHA`] of the edge's length from it moves
//!    onto that cut and becomes an interface node, unless a tetrahedron around it
//!    would then exceed the aspect ratio [`SNAP_MAX_ASPECT`] (or invert). A node on
//!    the outer surface snaps only along an edge of the outer surface, so the surface
//!    stays on its chords.
//! 3. **Cutting**: every edge still joining two different labels gets a node at its
//!    cut, and each tetrahedron is split along the cut points into pieces of one
//!    label: a tetrahedron and a pyramid or a prism, or two prisms. Quadrilaterals are
//!    split by the diagonal through their lowest-numbered node and prisms by the rule
//!    of Dompierre, Labbe, Vallet and Camarero (1999) built on it, which never meets
//!    a cyclic prism; so the two tetrahedra on either side of a face split it the
//!    same way and the mesh stays conforming. A tetrahedron with three or more labels
//!    (where three organs meet) is split as a cone from its centroid over its faces,
//!    each face triangulated by the same rules.
//! 4. **Improvement**: the compass search of stuffing ([`super::stuffing`]) on the
//!    tetrahedra above [`super::stuffing::TARGET_ASPECT`], with interface nodes kept
//!    on their interface and outer-surface nodes on the union's level set; nodes on
//!    both stay where they are.
//!
//! 5. **Manifold regions**: where a region touches itself at a vertex only, the
//!    tetrahedra of its smaller fans there take their neighbours' region.
//!
//! The cut has no proven angle bound (lattice cleaving's proof needs the lattice);
//! the report gives the worst aspect ratio and the mesher reports the dihedral
//! histogram, which the real-data tests bound.

use super::stuffing::{
    cycles, improve, node_tets, project, root, surface_nodes, Place, TARGET_ASPECT,
};
use crate::mesh::{tet_faces, tet_volume, Vec3};
use serde::Serialize;
use std::collections::HashMap;

/// A node snaps to a cut within this fraction of the edge's length from it.
pub const SNAP_ALPHA: f64 = 0.3;
/// A snap that would leave a tetrahedron around the node above this aspect ratio is
/// refused.
pub const SNAP_MAX_ASPECT: f64 = 4.0;

/// What the region cut did.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RegionCutReport {
    /// The labels, in region order (the region tag of each is the label value).
    pub labels: Vec<u32>,
    /// Nodes moved onto an interface.
    pub snapped: usize,
    /// Snaps refused because a tetrahedron would have become too poor.
    pub snaps_refused: usize,
    /// Edges cut by a new node.
    pub cut_edges: usize,
    /// Tetrahedra split along an interface between two labels.
    pub cut_tets: usize,
    /// Tetrahedra with three or more labels, split from their centroid.
    pub junction_tets: usize,
    /// Nodes moved by the improvement pass.
    pub improved_nodes: usize,
    /// Largest aspect ratio after the cut, before the improvement pass.
    pub worst_aspect_before: f64,
    /// Largest aspect ratio after the improvement pass.
    pub worst_aspect_after: f64,
    /// The logarithms of the weights of the labels' indicators that keep each
    /// region's volume (set by the mesher; 0 when the cut is run alone).
    pub bias: Vec<f64>,
    /// Cuts the mesher ran to choose them.
    pub passes: usize,
    /// Tetrahedra given the region of their neighbours where a region touched itself
    /// at a vertex only.
    pub retagged: usize,
}

/// A mesh cut into regions.
#[derive(Debug, Clone)]
pub struct RegionMesh {
    /// Node positions (m).
    pub nodes: Vec<Vec3>,
    /// Positively oriented tetrahedra.
    pub tets: Vec<[u32; 4]>,
    /// The region (index into the labels) of each tetrahedron.
    pub region: Vec<usize>,
    /// What was done.
    pub report: RegionCutReport,
}

/// A node's label, or that it lies on an interface.
const INTERFACE: usize = usize::MAX;

/// Cuts the mesh `(nodes, tets)` of the labels' union into regions. `s(p, out)` writes
/// each label's smoothed indicator at `p` into `out` (one value per label); `phi` is
/// the union's level set (positive inside); `h` the lattice spacing.
pub fn cut_regions(
    mut nodes: Vec<Vec3>,
    tets: Vec<[u32; 4]>,
    labels: &[u32],
    s: &(dyn Fn(&Vec3, &mut [f64]) + Sync),
    phi: &dyn Fn(&Vec3) -> f64,
    h: f64,
) -> RegionMesh {
    let m = labels.len();
    let mut report = RegionCutReport {
        labels: labels.to_vec(),
        ..Default::default()
    };
    let mut buf = vec![0.0; m];
    let top = |p: &Vec3, buf: &mut Vec<f64>| -> usize {
        s(p, buf);
        argmax(buf)
    };
    // 1. Labels at the nodes.
    let mut lab: Vec<usize> = nodes.iter().map(|p| top(p, &mut buf)).collect();
    if m < 2 || lab.iter().all(|&l| l == lab[0]) {
        // One label at every node: every tetrahedron is that label's.
        let region = vec![lab[0]; tets.len()];
        return RegionMesh {
            nodes,
            tets,
            region,
            report,
        };
    }
    let n = nodes.len();
    let (start, around) = node_tets(n, &tets);
    let surface = surface_nodes(n, &tets);
    let surface_edges = surface_edges(&tets);
    let mut nbrs: Vec<Vec<u32>> = vec![Vec::new(); n];
    for t in &tets {
        for a in 0..4 {
            for b in 0..4 {
                if a != b {
                    nbrs[t[a] as usize].push(t[b]);
                }
            }
        }
    }
    for v in &mut nbrs {
        v.sort_unstable();
        v.dedup();
    }
    // The cut of the edge (i, j) between the labels of its ends, from the lower end.
    let cut = |nodes: &[Vec3], lab: &[usize], i: u32, j: u32, buf: &mut Vec<f64>| -> Vec3 {
        let (i, j) = (i.min(j), i.max(j));
        let (a, b) = (lab[i as usize], lab[j as usize]);
        let g = |p: &Vec3| {
            let mut v = vec![0.0; m];
            s(p, &mut v);
            v[a] - v[b]
        };
        let (pi, pj) = (nodes[i as usize], nodes[j as usize]);
        s(&pi, buf);
        let gi = (buf[a] - buf[b]).max(1e-300);
        s(&pj, buf);
        let gj = (buf[a] - buf[b]).min(-1e-300);
        let c = root(&g, pi, gi, pj, gj);
        // Never at an end: a piece of zero volume would be degenerate.
        let t = ((c - pi).norm() / (pj - pi).norm()).clamp(1e-3, 1.0 - 1e-3);
        pi + (pj - pi) * t
    };
    let worst_around = |nodes: &[Vec3], v: usize| -> f64 {
        let mut w = 1.0f64;
        for &t in &around[start[v]..start[v + 1]] {
            let q = tets[t as usize].map(|u| nodes[u as usize]);
            if tet_volume(&q[0], &q[1], &q[2], &q[3]) <= 0.0 {
                return f64::INFINITY;
            }
            w = w.max(crate::mesh::quality::aspect_ratio(&q));
        }
        w
    };
    // 2. Snapping, node by node (a snapped node is on the interface for those after).
    for v in 0..n {
        if lab[v] == INTERFACE {
            continue;
        }
        let pv = nodes[v];
        let mut cands: Vec<(f64, Vec3)> = Vec::new();
        for &u in &nbrs[v] {
            let lu = lab[u as usize];
            let along_surface = surface_edges.contains(&[(v as u32).min(u), (v as u32).max(u)]);
            if lu == INTERFACE || lu == lab[v] || (surface[v] && !along_surface) {
                continue;
            }
            let c = cut(&nodes, &lab, v as u32, u, &mut buf);
            let alpha = (c - pv).norm() / (nodes[u as usize] - pv).norm();
            if alpha < SNAP_ALPHA {
                cands.push((alpha, c));
            }
        }
        cands.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut done = false;
        for (_, c) in &cands {
            nodes[v] = *c;
            if worst_around(&nodes, v) <= SNAP_MAX_ASPECT {
                lab[v] = INTERFACE;
                report.snapped += 1;
                done = true;
                break;
            }
        }
        if !done {
            nodes[v] = pv;
            report.snaps_refused += !cands.is_empty() as usize;
        }
    }
    // 3. Cutting.
    let mut cuts: HashMap<[u32; 2], u32> = HashMap::new();
    let mut out_tets: Vec<[u32; 4]> = Vec::with_capacity(tets.len() * 11 / 10);
    let mut region: Vec<usize> = Vec::with_capacity(tets.len() * 11 / 10);
    let mut node_lab = lab.clone();
    // The node at the cut of edge (a, b), made on first use.
    let cut_node = |nodes: &mut Vec<Vec3>,
                    node_lab: &mut Vec<usize>,
                    cuts: &mut HashMap<[u32; 2], u32>,
                    buf: &mut Vec<f64>,
                    a: u32,
                    b: u32|
     -> u32 {
        let key = [a.min(b), a.max(b)];
        if let Some(&id) = cuts.get(&key) {
            return id;
        }
        let p = cut(nodes, &lab, a, b, buf);
        let id = nodes.len() as u32;
        nodes.push(p);
        node_lab.push(INTERFACE);
        cuts.insert(key, id);
        id
    };
    for t in &tets {
        let labs = t.map(|v| lab[v as usize]);
        let mut distinct: Vec<usize> = labs.iter().copied().filter(|&l| l != INTERFACE).collect();
        distinct.sort_unstable();
        distinct.dedup();
        if distinct.len() <= 1 {
            out_tets.push(*t);
            region.push(match distinct.first() {
                Some(&l) => l,
                None => top(&centroid(&nodes, t), &mut buf),
            });
            continue;
        }
        let mut pieces: Vec<([u32; 4], usize)> = Vec::new();
        if distinct.len() == 2 {
            let mut c =
                |a: u32, b: u32| cut_node(&mut nodes, &mut node_lab, &mut cuts, &mut buf, a, b);
            report.cut_tets += 1;
            let (a, b) = (distinct[0], distinct[1]);
            let side =
                |l: usize| -> Vec<u32> { (0..4).filter(|&k| labs[k] == l).map(|k| t[k]).collect() };
            let (mut va, mut vb, z) = (side(a), side(b), side(INTERFACE));
            let (mut la, mut lb) = (a, b);
            if va.len() > vb.len() {
                std::mem::swap(&mut va, &mut vb);
                std::mem::swap(&mut la, &mut lb);
            }
            match (va.len(), vb.len()) {
                (1, 1) => {
                    let x = c(va[0], vb[0]);
                    pieces.push(([va[0], x, z[0], z[1]], la));
                    pieces.push(([x, vb[0], z[0], z[1]], lb));
                }
                (1, 2) => {
                    let (c1, c2) = (c(va[0], vb[0]), c(va[0], vb[1]));
                    pieces.push(([va[0], c1, c2, z[0]], la));
                    for p in pyramid(z[0], [c1, vb[0], vb[1], c2]) {
                        pieces.push((p, lb));
                    }
                }
                (1, 3) => {
                    let cs = [c(va[0], vb[0]), c(va[0], vb[1]), c(va[0], vb[2])];
                    pieces.push(([va[0], cs[0], cs[1], cs[2]], la));
                    for p in prism(cs, [vb[0], vb[1], vb[2]]) {
                        pieces.push((p, lb));
                    }
                }
                (2, 2) => {
                    let (c11, c12) = (c(va[0], vb[0]), c(va[0], vb[1]));
                    let (c21, c22) = (c(va[1], vb[0]), c(va[1], vb[1]));
                    for p in prism([va[0], c11, c12], [va[1], c21, c22]) {
                        pieces.push((p, la));
                    }
                    for p in prism([vb[0], c11, c21], [vb[1], c12, c22]) {
                        pieces.push((p, lb));
                    }
                }
                other => unreachable!("a tetrahedron with sides {other:?}"),
            }
        } else {
            report.junction_tets += 1;
            let centre = centroid(&nodes, t);
            let mid = nodes.len() as u32;
            nodes.push(centre);
            node_lab.push(INTERFACE);
            let mut tris = Vec::new();
            {
                let mut c =
                    |a: u32, b: u32| cut_node(&mut nodes, &mut node_lab, &mut cuts, &mut buf, a, b);
                for f in tet_faces(*t) {
                    tris.extend(face_pieces(f, &labs_of(t, &labs), &mut c));
                }
            }
            {
                for (tri, l) in tris {
                    let l = match l {
                        Some(l) => l,
                        None => {
                            let q = (nodes[tri[0] as usize]
                                + nodes[tri[1] as usize]
                                + nodes[tri[2] as usize])
                                / 3.0;
                            top(&q, &mut buf)
                        }
                    };
                    pieces.push(([tri[0], tri[1], tri[2], mid], l));
                }
            }
        }
        for (mut p, l) in pieces {
            let q = p.map(|v| nodes[v as usize]);
            if tet_volume(&q[0], &q[1], &q[2], &q[3]) < 0.0 {
                p.swap(2, 3);
            }
            out_tets.push(p);
            region.push(l);
        }
    }
    report.cut_edges = cuts.len();
    // 4. Improvement: interface nodes stay on their interface, surface nodes on the
    // union's level set, nodes on both where they are.
    let n2 = nodes.len();
    let mut pair: Vec<Option<(usize, usize)>> = vec![None; n2];
    {
        let (st, ar) = node_tets(n2, &out_tets);
        for v in 0..n2 {
            if node_lab[v] != INTERFACE {
                continue;
            }
            let mut rs: Vec<usize> = ar[st[v]..st[v + 1]]
                .iter()
                .map(|&t| region[t as usize])
                .collect();
            rs.sort_unstable();
            rs.dedup();
            if rs.len() == 2 {
                pair[v] = Some((rs[0], rs[1]));
            }
        }
    }
    let on_iface: Vec<bool> = (0..n2).map(|v| node_lab[v] == INTERFACE).collect();
    let (improved, before, after) = improve(
        &mut nodes,
        &out_tets,
        h,
        TARGET_ASPECT,
        &|v, on_surface, c| match (on_surface, on_iface[v], pair[v]) {
            (false, false, _) => Place::Free(c),
            (true, false, _) => project(phi, c, h).map_or(Place::Reject, Place::Bound),
            (false, true, Some((a, b))) => {
                let g = |p: &Vec3| {
                    let mut w = vec![0.0; m];
                    s(p, &mut w);
                    w[a] - w[b]
                };
                project(&g, c, h).map_or(Place::Reject, Place::Bound)
            }
            _ => Place::Reject,
        },
    );
    report.improved_nodes = improved;
    report.worst_aspect_before = before;
    report.worst_aspect_after = after;
    report.retagged = unpinch(&out_tets, &mut region);
    RegionMesh {
        nodes,
        tets: out_tets,
        region,
        report,
    }
}

/// Makes every region's surface a 2-manifold: where a region touches itself at a
/// vertex only (its tetrahedra around the vertex fall into several face-connected
/// fans, or form one fan while its surface is pinched there), the tetrahedra of the
/// smaller fans (or of the one fan) take the region of most of their face
/// neighbours outside it. Returns the tetrahedra retagged. (Edges cannot be touched
/// only: a tetrahedron's region is one of its nodes' labels or the cut's.)
fn unpinch(tets: &[[u32; 4]], region: &mut [usize]) -> usize {
    let mut retagged = 0;
    // Face to its (one or two) tetrahedra.
    let mut faces: HashMap<[u32; 3], [u32; 2]> = HashMap::with_capacity(tets.len() * 2);
    for (ti, t) in tets.iter().enumerate() {
        for f in tet_faces(*t) {
            let mut k = f;
            k.sort_unstable();
            faces
                .entry(k)
                .and_modify(|e| e[1] = ti as u32)
                .or_insert([ti as u32, u32::MAX]);
        }
    }
    let neighbours = |t: usize| -> Vec<usize> {
        tet_faces(tets[t])
            .iter()
            .filter_map(|f| {
                let mut k = *f;
                k.sort_unstable();
                let e = faces[&k];
                let o = if e[0] as usize == t { e[1] } else { e[0] };
                (o != u32::MAX).then_some(o as usize)
            })
            .collect()
    };
    let (start, list) = node_tets(
        tets.iter()
            .flatten()
            .map(|&v| v as usize + 1)
            .max()
            .unwrap_or(0),
        tets,
    );
    for _round in 0..8 {
        let mut changed = false;
        for v in 0..start.len() - 1 {
            let ring: Vec<usize> = list[start[v]..start[v + 1]]
                .iter()
                .map(|&t| t as usize)
                .collect();
            let mut rs: Vec<usize> = ring.iter().map(|&t| region[t]).collect();
            rs.sort_unstable();
            rs.dedup();
            if rs.len() < 2 {
                continue;
            }
            for r in rs {
                let mine: Vec<usize> = ring.iter().copied().filter(|&t| region[t] == r).collect();
                // Fans: face-connected through tets of r around v.
                let mut fan = vec![usize::MAX; mine.len()];
                let mut sizes = Vec::new();
                for s0 in 0..mine.len() {
                    if fan[s0] != usize::MAX {
                        continue;
                    }
                    let id = sizes.len();
                    sizes.push(0usize);
                    fan[s0] = id;
                    let mut stack = vec![s0];
                    while let Some(x) = stack.pop() {
                        sizes[id] += 1;
                        for nb in neighbours(mine[x]) {
                            if let Some(y) = mine.iter().position(|&t| t == nb) {
                                if fan[y] == usize::MAX {
                                    fan[y] = id;
                                    stack.push(y);
                                }
                            }
                        }
                    }
                }
                // The region's surface around v: faces through v of r's tets whose
                // other side is not r; its link must be one cycle.
                let mut link: Vec<[u32; 2]> = Vec::new();
                for &t in &mine {
                    for f in tet_faces(tets[t]) {
                        if !f.contains(&(v as u32)) {
                            continue;
                        }
                        let mut k = f;
                        k.sort_unstable();
                        let e = faces[&k];
                        let o = if e[0] as usize == t { e[1] } else { e[0] };
                        if o == u32::MAX || region[o as usize] != r {
                            let rest: Vec<u32> =
                                f.iter().copied().filter(|&u| u != v as u32).collect();
                            link.push([rest[0], rest[1]]);
                        }
                    }
                }
                let pinched = sizes.len() > 1 || (!link.is_empty() && cycles(&link) > 1);
                if !pinched {
                    continue;
                }
                let largest = (0..sizes.len()).max_by_key(|&f| sizes[f]).unwrap_or(0);
                let drop: Vec<usize> = (0..mine.len())
                    .filter(|&k| sizes.len() == 1 || fan[k] != largest)
                    .map(|k| mine[k])
                    .collect();
                for t in drop {
                    let mut count: HashMap<usize, usize> = HashMap::new();
                    for nb in neighbours(t) {
                        if region[nb] != r {
                            *count.entry(region[nb]).or_insert(0) += 1;
                        }
                    }
                    if let Some((&to, _)) = count
                        .iter()
                        .max_by_key(|(&k, &c)| (c, std::cmp::Reverse(k)))
                    {
                        region[t] = to;
                        retagged += 1;
                        changed = true;
                    }
                }
            }
        }
        if !changed {
            break;
        }
    }
    retagged
}

fn labs_of(t: &[u32; 4], labs: &[usize; 4]) -> HashMap<u32, usize> {
    (0..4).map(|k| (t[k], labs[k])).collect()
}

/// The triangles of face `f` (outward, as given), split along its cut edges into
/// pieces of one label each (`None`: the middle of a face with three labels, to be
/// labelled by where it lies). The same rules as the two-label splits, so that a
/// junction tetrahedron and its neighbour split their shared face alike.
fn face_pieces(
    f: [u32; 3],
    lab: &HashMap<u32, usize>,
    c: &mut impl FnMut(u32, u32) -> u32,
) -> Vec<([u32; 3], Option<usize>)> {
    let l = f.map(|v| lab[&v]);
    let cut = |x: usize, y: usize| l[x] != INTERFACE && l[y] != INTERFACE && l[x] != l[y];
    let cuts = [cut(0, 1), cut(1, 2), cut(2, 0)];
    let known = |k: usize| (l[k] != INTERFACE).then_some(l[k]);
    match cuts.iter().filter(|&&x| x).count() {
        0 => {
            let lab = (0..3).find_map(known);
            vec![(f, lab)]
        }
        1 => {
            // One cut edge (x, y), the third corner z on the interface.
            let e = cuts.iter().position(|&x| x).unwrap_or(0);
            let (x, y, z) = (e, (e + 1) % 3, (e + 2) % 3);
            let m = c(f[x], f[y]);
            vec![([f[x], m, f[z]], known(x)), ([m, f[y], f[z]], known(y))]
        }
        2 => {
            // The corner between the two cut edges is alone; the other two share a label.
            let lone = (0..3).find(|&k| cuts[k] && cuts[(k + 2) % 3]).unwrap_or(0);
            let (x, y, z) = (lone, (lone + 1) % 3, (lone + 2) % 3);
            let (mxy, mzx) = (c(f[x], f[y]), c(f[z], f[x]));
            let mut out = vec![([f[x], mxy, mzx], known(x))];
            for tri in quad([mxy, f[y], f[z], mzx]) {
                out.push((tri, known(y)));
            }
            out
        }
        _ => {
            let (m01, m12, m20) = (c(f[0], f[1]), c(f[1], f[2]), c(f[2], f[0]));
            vec![
                ([f[0], m01, m20], known(0)),
                ([f[1], m12, m01], known(1)),
                ([f[2], m20, m12], known(2)),
                ([m01, m12, m20], None),
            ]
        }
    }
}

/// The two triangles of the cyclic quadrilateral `q`, split by the diagonal through
/// its lowest-numbered node.
fn quad(q: [u32; 4]) -> [[u32; 3]; 2] {
    let k = (0..4).min_by_key(|&k| q[k]).unwrap_or(0);
    if k % 2 == 0 {
        [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]
    } else {
        [[q[1], q[2], q[3]], [q[1], q[3], q[0]]]
    }
}

/// The two tetrahedra of the pyramid with apex `z` over the cyclic quadrilateral `q`
/// (orientation is fixed by the caller).
fn pyramid(z: u32, q: [u32; 4]) -> [[u32; 4]; 2] {
    quad(q).map(|t| [t[0], t[1], t[2], z])
}

/// The three tetrahedra of the prism with triangles `a` and `b`, `a[i]` joined to
/// `b[i]`, by Dompierre et al.'s rule: every quadrilateral is split by the diagonal
/// through its lowest-numbered node (orientation is fixed by the caller).
fn prism(a: [u32; 3], b: [u32; 3]) -> [[u32; 4]; 3] {
    // Rotate and flip so the lowest-numbered node is p[0].
    let all = [a[0], a[1], a[2], b[0], b[1], b[2]];
    let k = (0..6).min_by_key(|&k| all[k]).unwrap_or(0);
    let (lo, hi) = if k < 3 { (a, b) } else { (b, a) };
    let r = k % 3;
    let p = [
        lo[r],
        lo[(r + 1) % 3],
        lo[(r + 2) % 3],
        hi[r],
        hi[(r + 1) % 3],
        hi[(r + 2) % 3],
    ];
    // The quadrilateral away from p0 is (p1, p2, p5, p4).
    if p[1].min(p[5]) < p[2].min(p[4]) {
        [
            [p[0], p[1], p[2], p[5]],
            [p[0], p[1], p[5], p[4]],
            [p[0], p[4], p[5], p[3]],
        ]
    } else {
        [
            [p[0], p[1], p[2], p[4]],
            [p[0], p[4], p[2], p[5]],
            [p[0], p[4], p[5], p[3]],
        ]
    }
}

/// The edges of the boundary triangles, as `[low, high]`.
fn surface_edges(tets: &[[u32; 4]]) -> std::collections::HashSet<[u32; 2]> {
    let mut out = std::collections::HashSet::new();
    for f in crate::mesh::boundary_faces(tets) {
        for (a, b) in [(f[0], f[1]), (f[1], f[2]), (f[0], f[2])] {
            out.insert([a.min(b), a.max(b)]);
        }
    }
    out
}

fn argmax(v: &[f64]) -> usize {
    let mut best = 0;
    for k in 1..v.len() {
        if v[k] > v[best] {
            best = k;
        }
    }
    best
}

fn centroid(nodes: &[Vec3], t: &[u32; 4]) -> Vec3 {
    t.iter().map(|&v| nodes[v as usize]).sum::<Vec3>() / 4.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::TetMesh;

    /// Two half-spaces `x < 0.3` (label 0) and `x > 0.3` (label 1), smooth, over a
    /// stuffed ball: the cut must be conforming, tag every piece by its side, and
    /// put the interface on the plane.
    #[test]
    fn a_ball_cut_by_a_plane_is_conforming_and_flat() {
        let phi = |p: &Vec3| 1.0 - p.norm();
        let st = super::super::stuffing::stuff(phi, Vec3::repeat(-1.2), Vec3::repeat(1.2), 0.25)
            .unwrap();
        let s = |p: &Vec3, out: &mut [f64]| {
            let w = 1.0 / (1.0 + (-(p.x - 0.3) * 20.0).exp());
            out[0] = 1.0 - w;
            out[1] = w;
        };
        let r = cut_regions(st.nodes, st.tets, &[3, 4], &s, &phi, 0.25);
        assert!(
            r.report.cut_tets > 0 && r.report.snapped > 0,
            "{:?}",
            r.report
        );
        let regions: Vec<u32> = r.region.iter().map(|&k| [3, 4][k]).collect();
        let m = TetMesh::new(r.nodes, r.tets, "cut")
            .unwrap()
            .with_regions(regions, "cut")
            .unwrap();
        // Conforming: a valid mesh (every interior face has exactly two tets), and
        // each region a valid mesh of its own.
        for tag in [3, 4] {
            m.region_mesh(tag).unwrap();
        }
        let iface = m.interfaces();
        assert!(!iface.is_empty());
        for (f, _) in &iface {
            for &v in f {
                assert!(
                    (m.nodes[v as usize].x - 0.3).abs() < 1e-6,
                    "{:?}",
                    m.nodes[v as usize]
                );
            }
        }
        // Each tet lies on its side of the plane.
        for (t, &r) in m.tets.iter().zip(&m.regions) {
            let c = t.iter().map(|&v| m.nodes[v as usize]).sum::<Vec3>() / 4.0;
            assert_eq!(r, if c.x > 0.3 { 4 } else { 3 }, "{c:?}");
        }
    }

    #[test]
    fn prisms_follow_the_lowest_node_rule() {
        // Each quadrilateral's diagonal passes through its lowest-numbered node.
        for a in [[0, 1, 2], [5, 3, 4], [2, 4, 0]] {
            let b = [0, 1, 2].map(|k| 6 + a[k]);
            let ts = prism(a, b);
            let edges: Vec<[u32; 2]> = ts
                .iter()
                .flat_map(|t| crate::mesh::tet_edges(*t))
                .map(|[x, y]| [x.min(y), x.max(y)])
                .collect();
            for i in 0..3 {
                let j = (i + 1) % 3;
                let q = [a[i], a[j], b[j], b[i]];
                let k = (0..4).min_by_key(|&k| q[k]).unwrap();
                let d = [q[k], q[(k + 2) % 4]];
                assert!(
                    edges.contains(&[d[0].min(d[1]), d[0].max(d[1])]),
                    "{a:?} quad {q:?}"
                );
            }
        }
    }
}
