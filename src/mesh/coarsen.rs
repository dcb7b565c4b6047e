//! Grading a tetrahedral mesh: its interior coarsened by edge collapses under a size
//! field that grows away from the boundary, the boundary left as it is.
//!
//! ## The size field
//! Each node's distance `d` to the nearest locked node (the surface, the interfaces
//! between regions, and whatever the caller locks) is measured along the mesh's
//! edges (Dijkstra). The target edge there is `s = min(h_max, h + grading d)`: the
//! boundary's edge `h` next to the boundary, growing by `grading` per unit of
//! distance, up to `h_max`.
//!
//! ## Collapses
//! Edges between two free nodes that are shorter than [`COLLAPSE_BELOW`] times the
//! target at their midpoint are collapsed, shortest (relative to the target) first:
//! one end moves onto the other, the tetrahedra around the edge are removed and the
//! others around the moved node take the kept one. A collapse is made only if
//!
//! - every tetrahedron it changes stays positively oriented with an aspect ratio of
//!   at most [`MAX_ASPECT`], and
//! - no changed tetrahedron duplicates one already around the kept node (the link
//!   condition: where it fails, a face would get three tetrahedra).
//!
//! With both ends interior and every changed tetrahedron positive, the kept node sees
//! every face of the union of the two stars from inside, so the changed tetrahedra
//! tile that union exactly: the mesh stays valid and its volume does not change.
//! Nodes on the boundary never move, so the surface, the interfaces and every
//! region's volume are kept exactly. A tetrahedron keeps its region (an interior
//! node's tetrahedra are all of one region). The free nodes are then moved by the
//! compass search of [`crate::mesh::image::stuffing`] to improve the worst elements.

use super::quality::aspect_ratio;
use super::{tet_edges, tet_volume, Vec3};
use serde::Serialize;
use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashSet};

/// An edge is collapsed when shorter than this fraction of the target edge.
pub const COLLAPSE_BELOW: f64 = 0.8;
/// No collapse leaves a tetrahedron above this aspect ratio.
pub const MAX_ASPECT: f64 = 3.5;

/// What grading did.
#[derive(Debug, Clone, Default, Serialize)]
pub struct CoarsenReport {
    /// The boundary's edge `h` (m).
    pub h: f64,
    /// The interior's largest target edge (m).
    pub h_max: f64,
    /// Growth of the target edge per unit of distance from the boundary.
    pub grading: f64,
    /// Tetrahedra before and after.
    pub tets_before: usize,
    /// After.
    pub tets_after: usize,
    /// Collapses made.
    pub collapses: usize,
    /// Collapses refused for the quality bound (both directions).
    pub refused_quality: usize,
    /// Collapses refused for the link condition (both directions).
    pub refused_topology: usize,
}

#[derive(PartialEq)]
struct Candidate(f64, u32, u32);
impl Eq for Candidate {}
impl PartialOrd for Candidate {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Candidate {
    // Smallest ratio first (BinaryHeap is a max-heap).
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.total_cmp(&self.0)
            .then(o.1.cmp(&self.1))
            .then(o.2.cmp(&self.2))
    }
}

/// Rounds of collapses, each followed by the relaxation that frees more of them.
pub const ROUNDS: usize = 4;

/// Coarsens the interior of `(nodes, tets, regions)` in place (see the module docs);
/// `locked[v]` nodes never move (the surface's should be among them). Nodes left
/// unused are removed and the rest renumbered in order. Up to [`ROUNDS`] rounds of
/// collapses, the free nodes relaxed after each.
pub fn coarsen(
    nodes: &mut Vec<Vec3>,
    tets: &mut Vec<[u32; 4]>,
    regions: &mut Vec<u32>,
    locked: &[bool],
    h: f64,
    h_max: f64,
    grading: f64,
) -> CoarsenReport {
    let mut report = CoarsenReport {
        h,
        h_max,
        grading,
        tets_before: tets.len(),
        ..Default::default()
    };
    let mut locked = locked.to_vec();
    for _ in 0..ROUNDS {
        let before = report.collapses;
        locked = round(nodes, tets, regions, &locked, &mut report);
        if report.collapses == before {
            break;
        }
    }
    report.tets_after = tets.len();
    report
}

/// One round: collapses, compaction, relaxation; returns the locked flags of the
/// renumbered nodes.
fn round(
    nodes: &mut Vec<Vec3>,
    tets: &mut Vec<[u32; 4]>,
    regions: &mut Vec<u32>,
    locked: &[bool],
    report: &mut CoarsenReport,
) -> Vec<bool> {
    let (h, h_max, grading) = (report.h, report.h_max, report.grading);
    let n = nodes.len();
    let mut star: Vec<Vec<u32>> = vec![Vec::new(); n];
    for (ti, t) in tets.iter().enumerate() {
        for &v in t {
            star[v as usize].push(ti as u32);
        }
    }
    // Distance to the locked nodes along the edges.
    let mut nbrs: Vec<Vec<u32>> = vec![Vec::new(); n];
    for t in tets.iter() {
        for [a, b] in tet_edges(*t) {
            nbrs[a as usize].push(b);
            nbrs[b as usize].push(a);
        }
    }
    for v in &mut nbrs {
        v.sort_unstable();
        v.dedup();
    }
    let mut dist = vec![f64::INFINITY; n];
    let mut heap = BinaryHeap::new();
    for v in 0..n {
        if locked[v] {
            dist[v] = 0.0;
            heap.push(Candidate(0.0, v as u32, 0));
        }
    }
    while let Some(Candidate(d, v, _)) = heap.pop() {
        if d > dist[v as usize] {
            continue;
        }
        for &u in &nbrs[v as usize] {
            let nd = d + (nodes[u as usize] - nodes[v as usize]).norm();
            if nd < dist[u as usize] {
                dist[u as usize] = nd;
                heap.push(Candidate(nd, u, 0));
            }
        }
    }
    let size: Vec<f64> = dist.iter().map(|&d| (h + grading * d).min(h_max)).collect();
    let mut alive_tet = vec![true; tets.len()];
    let mut alive = vec![true; n];
    let ratio = |nodes: &[Vec3], a: u32, b: u32| {
        (nodes[a as usize] - nodes[b as usize]).norm()
            / (0.5 * (size[a as usize] + size[b as usize]))
    };
    let mut queue = BinaryHeap::new();
    for a in 0..n as u32 {
        for &b in &nbrs[a as usize] {
            if a < b && !locked[a as usize] && !locked[b as usize] {
                let r = ratio(nodes, a, b);
                if r < COLLAPSE_BELOW {
                    queue.push(Candidate(r, a, b));
                }
            }
        }
    }
    drop(nbrs);
    // The tetrahedra around `from` rewritten onto `to`, if the collapse is allowed:
    // Ok(new tets), Err(true) for quality, Err(false) for topology.
    let attempt = |nodes: &[Vec3],
                   star: &[Vec<u32>],
                   tets: &[[u32; 4]],
                   from: u32,
                   to: u32|
     -> Result<Vec<(u32, [u32; 4])>, bool> {
        let around_to: HashSet<[u32; 4]> = star[to as usize]
            .iter()
            .map(|&t| {
                let mut k = tets[t as usize];
                k.sort_unstable();
                k
            })
            .collect();
        let mut out = Vec::new();
        for &t in &star[from as usize] {
            let old = tets[t as usize];
            if old.contains(&to) {
                continue;
            }
            let new = old.map(|v| if v == from { to } else { v });
            let p = new.map(|v| nodes[v as usize]);
            if tet_volume(&p[0], &p[1], &p[2], &p[3]) <= 0.0 || aspect_ratio(&p) > MAX_ASPECT {
                return Err(true);
            }
            let mut k = new;
            k.sort_unstable();
            if around_to.contains(&k) {
                return Err(false);
            }
            out.push((t, new));
        }
        Ok(out)
    };
    while let Some(Candidate(r, a, b)) = queue.pop() {
        if !alive[a as usize] || !alive[b as usize] {
            continue;
        }
        // Still an edge, and still this short?
        if !star[a as usize]
            .iter()
            .any(|&t| tets[t as usize].contains(&b))
            || (ratio(nodes, a, b) - r).abs() > 1e-12
        {
            continue;
        }
        let worst = |v: &[(u32, [u32; 4])]| {
            v.iter()
                .map(|(_, t)| aspect_ratio(&t.map(|u| nodes[u as usize])))
                .fold(1.0f64, f64::max)
        };
        let ab = attempt(nodes, &star, tets, a, b);
        let ba = attempt(nodes, &star, tets, b, a);
        let (from, to, changes) = match (ab, ba) {
            (Ok(x), Ok(y)) => {
                if worst(&x) <= worst(&y) {
                    (a, b, x)
                } else {
                    (b, a, y)
                }
            }
            (Ok(x), Err(_)) => (a, b, x),
            (Err(_), Ok(y)) => (b, a, y),
            (Err(q1), Err(q2)) => {
                for q in [q1, q2] {
                    if q {
                        report.refused_quality += 1;
                    } else {
                        report.refused_topology += 1;
                    }
                }
                continue;
            }
        };
        // Apply: the tets around the edge go; the rest around `from` take `to`.
        let gone: Vec<u32> = star[from as usize]
            .iter()
            .copied()
            .filter(|&t| tets[t as usize].contains(&to))
            .collect();
        for &t in &gone {
            alive_tet[t as usize] = false;
            for &v in &tets[t as usize] {
                if v != from {
                    star[v as usize].retain(|&x| x != t);
                }
            }
        }
        for (t, new) in &changes {
            tets[*t as usize] = *new;
            star[to as usize].push(*t);
        }
        star[from as usize].clear();
        alive[from as usize] = false;
        report.collapses += 1;
        // New candidates around `to`.
        let mut around: Vec<u32> = star[to as usize]
            .iter()
            .flat_map(|&t| tets[t as usize])
            .filter(|&v| v != to)
            .collect();
        around.sort_unstable();
        around.dedup();
        for u in around {
            if !locked[u as usize] && !locked[to as usize] {
                let r = ratio(nodes, to, u);
                if r < COLLAPSE_BELOW {
                    queue.push(Candidate(r, to.min(u), to.max(u)));
                }
            }
        }
    }
    // Compact.
    let mut map = vec![u32::MAX; n];
    let mut new_nodes = Vec::new();
    let (mut new_tets, mut new_regions) = (Vec::new(), Vec::new());
    let mut new_locked = Vec::new();
    for (ti, t) in tets.iter().enumerate() {
        if !alive_tet[ti] {
            continue;
        }
        new_tets.push(t.map(|v| {
            if map[v as usize] == u32::MAX {
                map[v as usize] = new_nodes.len() as u32;
                new_nodes.push(nodes[v as usize]);
                new_locked.push(locked[v as usize]);
            }
            map[v as usize]
        }));
        new_regions.push(regions[ti]);
    }
    // Relax the free nodes.
    let h_relax = h;
    crate::mesh::image::stuffing::improve(
        &mut new_nodes,
        &new_tets,
        h_relax,
        crate::mesh::image::stuffing::TARGET_ASPECT,
        &|v, on_surface, c| {
            use crate::mesh::image::stuffing::Place;
            if on_surface || new_locked[v] {
                Place::Reject
            } else {
                Place::Free(c)
            }
        },
    );
    *nodes = new_nodes;
    *tets = new_tets;
    *regions = new_regions;
    new_locked
}
