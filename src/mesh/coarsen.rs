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
//!
//! ## The surface too, under a distance guard
//! With a [`SurfaceGuard`] the surface is coarsened as well (local refinement from
//! the other side: a mesh made at half the target edge keeps its fine elements only
//! where coarser ones would stray from the boundary they stand for). A surface edge
//! `(a, b)` may collapse, `b` onto `a` (a surface node never moves onto an interior
//! one, and an interior edge between two surface nodes never collapses), when
//!
//! - the link conditions hold: the nodes joined to both `a` and `b` are those of the
//!   tetrahedra around the edge, a face `(a, u, w)` beside a face `(b, u, w)` only
//!   where the tetrahedron `(a, b, u, w)` is, and on the surface the common
//!   neighbours are exactly the two far corners of the two surface triangles on the
//!   edge (else the collapse would pinch the surface, close a tunnel or give a face
//!   three tetrahedra); no node is left without a tetrahedron and no surface triangle
//!   is made twice;
//! - every changed tetrahedron stays positive, within the aspect-ratio bound and with
//!   its dihedral angles within [`MIN_DIHEDRAL`] to [`MAX_DIHEDRAL`] degrees (checked
//!   for interior collapses too in this mode), and no surface triangle turns by more
//!   than [`MAX_TURN`] degrees;
//! - the new triangles' centroids and edge midpoints lie within the guard's tolerance
//!   of the boundary (the guard's distance function), and every guarded point (the
//!   label's boundary face centres) stays within its tolerance of the surface.
//!
//! The last check is kept cheap by ownership: each guarded point belongs to one
//! surface node whose fan (its surface triangles) lies within the point's tolerance
//! of it. A collapse moves `b`'s points to `a`; the points of `a` and of the nodes
//! around it are checked against their new fans, and a point that `a`'s fan no longer
//! covers goes to a neighbour whose fan does. So after any sequence of collapses every
//! guarded point is within its tolerance of the surface: the label-to-mesh distance
//! is bounded by construction, not measured afterwards. Each point's tolerance is the
//! guard's, or its distance at the start where that is larger.
//!
//! In this mode a free node may also move onto a locked one (the nodes of the
//! interfaces between regions, which the caller locks): the free node's tetrahedra
//! are all of one region, so no other region's tetrahedra or nodes change, and every
//! interface (a boundary of the regions left alone) stays exactly as it was. The
//! volume is given back per region when the guard says so
//! ([`SurfaceGuard::region_volumes`]): each region's free surface nodes move by its
//! own `(V_r - V) / A_r`.

use super::quality::{aspect_ratio, dihedral_angles};
use super::{boundary_faces, incident, tet_edges, tet_volume, Vec3};
use serde::Serialize;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// An edge is collapsed when shorter than this fraction of the target edge.
pub const COLLAPSE_BELOW: f64 = 0.8;
/// No collapse leaves a tetrahedron above this aspect ratio.
pub const MAX_ASPECT: f64 = 3.5;

/// In guarded mode no collapse leaves a dihedral angle below this (degrees): above
/// Labelle and Shewchuk's 10.7 for the stuffed mesh, so the relaxation after each
/// round (which bounds the aspect ratio, not the angles) has room.
pub const MIN_DIHEDRAL: f64 = 12.0;
/// Nor above this (degrees).
pub const MAX_DIHEDRAL: f64 = 160.0;
/// Nor turns a surface triangle by more than this (degrees).
pub const MAX_TURN: f64 = 60.0;

/// What the surface of a guarded coarsening must stay near (see the module docs).
pub struct SurfaceGuard<'a> {
    /// Points the surface must stay near (the centres of the label's boundary faces).
    pub points: &'a [Vec3],
    /// How far (m) each point may end up from the surface: this, or its distance at
    /// the start where that is larger.
    pub tolerance: f64,
    /// Distance (m) from a point to the boundary the surface stands for; the new
    /// triangles' centroids and edge midpoints are held within `tolerance` of it.
    pub distance: &'a dyn Fn(&Vec3) -> f64,
    /// The volume (m^3) to give the mesh back at the end ([`restore_volume`]), moves
    /// that would take a point beyond its tolerance refused. `None`: as it comes.
    pub volume: Option<f64>,
    /// With regions: each region's volume (m^3) to give back instead, by moving the
    /// surface nodes of that region alone (those not locked have tetrahedra of one
    /// region only). Empty: the whole mesh's `volume`.
    pub region_volumes: &'a [(u32, f64)],
}

/// Which surface node each guarded point belongs to, and its tolerance.
struct Owners<'a> {
    guard: &'a SurfaceGuard<'a>,
    owner: Vec<u32>,
    tol: Vec<f64>,
}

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
    /// Guarded mode: surface collapses made.
    pub surface_collapses: usize,
    /// Guarded mode: collapses refused because the surface would have strayed.
    pub refused_distance: usize,
    /// Guarded mode: the largest distance (m) of a guarded point from the surface at
    /// the start and at the end (its fan's distance, an upper bound).
    pub guarded_max_before: f64,
    /// At the end.
    pub guarded_max_after: f64,
    /// Guarded mode: surface moves refused while the volume was restored.
    pub restore_refused: usize,
}

impl CoarsenReport {
    fn count(&mut self, why: Refused) {
        match why {
            Refused::Quality => self.refused_quality += 1,
            Refused::Topology => self.refused_topology += 1,
            Refused::Distance => self.refused_distance += 1,
        }
    }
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
    coarsen_guarded(nodes, tets, regions, locked, h, h_max, grading, None)
}

/// [`coarsen`], and with `guard` the surface too (see the module docs): its target
/// edge is `h`, the interior's grows from it.
#[allow(clippy::too_many_arguments)]
pub fn coarsen_guarded(
    nodes: &mut Vec<Vec3>,
    tets: &mut Vec<[u32; 4]>,
    regions: &mut Vec<u32>,
    locked: &[bool],
    h: f64,
    h_max: f64,
    grading: f64,
    guard: Option<&SurfaceGuard>,
) -> CoarsenReport {
    let mut report = CoarsenReport {
        h,
        h_max,
        grading,
        tets_before: tets.len(),
        ..Default::default()
    };
    let mut owners = guard.and_then(|g| Owners::new(g, nodes, tets));
    let mut locked = locked.to_vec();
    match &owners {
        Some(o) => report.guarded_max_before = o.worst(nodes, &boundary_faces(tets)),
        // Nothing to guard against: the surface stays as it is.
        None if guard.is_some() => {
            for v in boundary_faces(tets).iter().flatten() {
                locked[*v as usize] = true;
            }
        }
        None => {}
    }
    for _ in 0..ROUNDS {
        let before = report.collapses;
        locked = round(nodes, tets, regions, &locked, owners.as_mut(), &mut report);
        if report.collapses == before {
            break;
        }
    }
    if let Some(o) = &owners {
        if let Some(v) = o.guard.volume {
            let targets = if o.guard.region_volumes.is_empty() {
                Targets::Whole(v)
            } else {
                Targets::Regions(regions, o.guard.region_volumes)
            };
            report.restore_refused = restore_volume(nodes, tets, &locked, targets, 6, Some(o));
        }
        report.guarded_max_after = o.worst(nodes, &boundary_faces(tets));
    }
    report.tets_after = tets.len();
    report
}

/// Distance from `p` to the triangle `(a, b, c)` (parry's point query; as solid,
/// so a point on the triangle's plane inside it is at 0).
pub fn point_triangle_distance(p: &Vec3, a: &Vec3, b: &Vec3, c: &Vec3) -> f64 {
    use nalgebra::Point3;
    use parry3d_f64::query::PointQuery;
    parry3d_f64::shape::Triangle::new(Point3::from(*a), Point3::from(*b), Point3::from(*c))
        .distance_to_local_point(&Point3::from(*p), true)
}

fn fan_distance(p: &Vec3, fan: &[[Vec3; 3]]) -> f64 {
    fan.iter()
        .map(|t| point_triangle_distance(p, &t[0], &t[1], &t[2]))
        .fold(f64::INFINITY, f64::min)
}

/// A surface triangle whose corners moved from `was` to `now`: refused for quality
/// if it is flat or turned by more than [`MAX_TURN`], for distance if its centroid or
/// an edge midpoint lies beyond the guard's tolerance of the boundary.
fn moved_triangle(
    was: [Vec3; 3],
    now: [Vec3; 3],
    guard: Option<&SurfaceGuard>,
) -> Result<(), Refused> {
    let n0 = (was[1] - was[0]).cross(&(was[2] - was[0]));
    let n1 = (now[1] - now[0]).cross(&(now[2] - now[0]));
    let (l0, l1) = (n0.norm(), n1.norm());
    if l1 <= 0.0 || n0.dot(&n1) < MAX_TURN.to_radians().cos() * l0 * l1 {
        return Err(Refused::Quality);
    }
    let Some(g) = guard else {
        return Ok(());
    };
    let samples = [
        (now[0] + now[1] + now[2]) / 3.0,
        (now[0] + now[1]) / 2.0,
        (now[1] + now[2]) / 2.0,
        (now[2] + now[0]) / 2.0,
    ];
    if samples.iter().any(|q| (g.distance)(q) > g.tolerance) {
        return Err(Refused::Distance);
    }
    Ok(())
}

impl<'a> Owners<'a> {
    /// Each point goes to the surface node whose fan is nearest it (the nearest
    /// corner of its nearest triangle; every triangle is in its corners' fans).
    /// `None` where there is no surface to own points (no tetrahedra).
    fn new(guard: &'a SurfaceGuard<'a>, nodes: &[Vec3], tets: &[[u32; 4]]) -> Option<Owners<'a>> {
        use nalgebra::Point3;
        use parry3d_f64::query::PointQueryWithLocation;
        use parry3d_f64::shape::TriMesh;
        let tris = boundary_faces(tets);
        let pts: Vec<Point3<f64>> = nodes.iter().map(|p| Point3::from(*p)).collect();
        let n = guard.points.len();
        let (mut owner, mut tol) = (vec![0u32; n], vec![guard.tolerance; n]);
        let tm = TriMesh::new(pts, tris.clone()).ok()?;
        for (i, p) in guard.points.iter().enumerate() {
            let (proj, (tri, _)) =
                tm.project_local_point_and_get_location(&Point3::from(*p), false);
            let t = tris[tri as usize];
            let q = proj.point.coords;
            let v = *t
                .iter()
                .min_by(|&&u, &&w| {
                    (nodes[u as usize] - q)
                        .norm()
                        .total_cmp(&(nodes[w as usize] - q).norm())
                })
                .unwrap_or(&t[0]);
            owner[i] = v;
            tol[i] = tol[i].max((p - q).norm() * (1.0 + 1e-9));
        }
        Some(Owners { guard, owner, tol })
    }

    /// For each of `n` nodes, the points it owns.
    fn by_node(&self, n: usize) -> Vec<Vec<u32>> {
        let mut out = vec![Vec::new(); n];
        for (p, &v) in self.owner.iter().enumerate() {
            out[v as usize].push(p as u32);
        }
        out
    }

    /// The largest distance of a point from its owner's fan.
    fn worst(&self, nodes: &[Vec3], tris: &[[u32; 3]]) -> f64 {
        let fans = incident(nodes.len(), tris);
        self.guard
            .points
            .iter()
            .zip(&self.owner)
            .map(|(p, &v)| {
                let fan: Vec<[Vec3; 3]> = fans[v as usize]
                    .iter()
                    .map(|&t| tris[t as usize].map(|u| nodes[u as usize]))
                    .collect();
                fan_distance(p, &fan)
            })
            .fold(0.0, f64::max)
    }
}

/// The surface's state within a round, in guarded mode.
struct Surf {
    on: Vec<bool>,
    tris: Vec<[u32; 3]>,
    alive: Vec<bool>,
    star: Vec<Vec<u32>>,
    /// The guarded points each surface node owns.
    owned: Vec<Vec<u32>>,
}

impl Surf {
    fn new(n: usize, tets: &[[u32; 4]], owners: &Owners) -> Surf {
        let tris = boundary_faces(tets);
        let star = incident(n, &tris);
        Surf {
            on: star.iter().map(|s| !s.is_empty()).collect(),
            alive: vec![true; tris.len()],
            tris,
            star,
            owned: owners.by_node(n),
        }
    }

    /// The fan of `v` once `from` has moved onto `to` (the triangles on the edge gone).
    fn fan_after(&self, nodes: &[Vec3], v: u32, from: u32, to: u32) -> Vec<[Vec3; 3]> {
        let mut list: Vec<u32> = self.star[v as usize].clone();
        if v == to {
            list.extend(&self.star[from as usize]);
        }
        list.sort_unstable();
        list.dedup();
        list.iter()
            .map(|&t| self.tris[t as usize])
            .filter(|t| !(t.contains(&from) && t.contains(&to)))
            .map(|t| t.map(|u| nodes[if u == from { to } else { u } as usize]))
            .collect()
    }

    /// The surface nodes joined to `v` by a surface edge.
    fn ring(&self, v: u32) -> Vec<u32> {
        let mut r: Vec<u32> = self.star[v as usize]
            .iter()
            .flat_map(|&t| self.tris[t as usize])
            .filter(|&u| u != v)
            .collect();
        r.sort_unstable();
        r.dedup();
        r
    }
}

/// Why a collapse was refused.
#[derive(Clone, Copy)]
enum Refused {
    /// A tetrahedron's shape, or a triangle's turn.
    Quality,
    /// A link condition.
    Topology,
    /// The surface would stray from the boundary, or leave a guarded point.
    Distance,
}

/// What a guarded surface collapse changes besides the tetrahedra: points that move
/// to another owner.
type Reassigned = Vec<(u32, u32)>;

/// Checks the surface side of collapsing `from` onto `to` (both on the surface):
/// link conditions, turning, the new triangles' distance and the guarded points'.
/// Ok(the points that change owner), or why not.
fn surface_attempt(
    nodes: &[Vec3],
    star: &[Vec<u32>],
    tets: &[[u32; 4]],
    surf: &Surf,
    owners: &Owners,
    from: u32,
    to: u32,
) -> Result<Reassigned, Refused> {
    // The edge is on the surface, with two triangles on it.
    let on_edge: Vec<u32> = surf.star[from as usize]
        .iter()
        .copied()
        .filter(|&t| surf.tris[t as usize].contains(&to))
        .collect();
    if on_edge.len() != 2 {
        return Err(Refused::Topology);
    }
    let mut apex: Vec<u32> = on_edge
        .iter()
        .flat_map(|&t| surf.tris[t as usize])
        .filter(|&u| u != from && u != to)
        .collect();
    apex.sort_unstable();
    // Surface link: the common surface neighbours are the two far corners.
    let (rf, rt) = (surf.ring(from), surf.ring(to));
    let common_s: Vec<u32> = rf
        .iter()
        .copied()
        .filter(|u| rt.binary_search(u).is_ok())
        .collect();
    if common_s != apex {
        return Err(Refused::Topology);
    }
    // Volume link: the common neighbours are those of the tetrahedra on the edge.
    let nbrs = |v: u32| -> Vec<u32> {
        let mut r: Vec<u32> = star[v as usize]
            .iter()
            .flat_map(|&t| tets[t as usize])
            .filter(|&u| u != v)
            .collect();
        r.sort_unstable();
        r.dedup();
        r
    };
    let (nf, nt) = (nbrs(from), nbrs(to));
    // The tetrahedra on the edge, by their two other corners.
    let on_edge_pairs: Vec<[u32; 2]> = star[from as usize]
        .iter()
        .filter(|&&t| tets[t as usize].contains(&to))
        .map(|&t| {
            let mut e = [0; 2];
            let rest = tets[t as usize]
                .into_iter()
                .filter(|&u| u != from && u != to);
            for (k, u) in rest.enumerate() {
                e[k] = u;
            }
            e.sort_unstable();
            e
        })
        .collect();
    let mut on_edge_nodes: Vec<u32> = on_edge_pairs
        .iter()
        .flatten()
        .copied()
        .chain([from, to])
        .collect();
    on_edge_nodes.sort_unstable();
    on_edge_nodes.dedup();
    if nf
        .iter()
        .any(|u| *u != to && nt.binary_search(u).is_ok() && on_edge_nodes.binary_search(u).is_err())
    {
        return Err(Refused::Topology);
    }
    // And the edges: a triangle (from, u, w) and a triangle (to, u, w) only where the
    // tetrahedron (from, to, u, w) is (else the collapse would give the face (to, u,
    // w) a third tetrahedron).
    let link_edges = |v: u32, other: u32| -> Vec<[u32; 2]> {
        let mut r: Vec<[u32; 2]> = star[v as usize]
            .iter()
            .filter(|&&t| !tets[t as usize].contains(&other))
            .flat_map(|&t| {
                let k = tets[t as usize];
                let rest: Vec<u32> = k.iter().copied().filter(|&u| u != v).collect();
                [[rest[0], rest[1]], [rest[0], rest[2]], [rest[1], rest[2]]].map(|mut e| {
                    e.sort_unstable();
                    e
                })
            })
            .collect();
        r.sort_unstable();
        r.dedup();
        r
    };
    let (lf, lt) = (link_edges(from, to), link_edges(to, from));
    if lf
        .iter()
        .any(|e| lt.binary_search(e).is_ok() && !on_edge_pairs.contains(e))
    {
        return Err(Refused::Topology);
    }
    // No surface triangle made twice (two triangles folded onto each other).
    let around_to: Vec<[u32; 3]> = surf.star[to as usize]
        .iter()
        .map(|&t| {
            let mut k = surf.tris[t as usize];
            k.sort_unstable();
            k
        })
        .collect();
    for &t in &surf.star[from as usize] {
        let mut k = surf.tris[t as usize].map(|u| if u == from { to } else { u });
        k.sort_unstable();
        if k[0] != k[1] && k[1] != k[2] && around_to.contains(&k) {
            return Err(Refused::Topology);
        }
    }
    // Turning and distance of the new triangles.
    for &t in &surf.star[from as usize] {
        let old = surf.tris[t as usize];
        if !old.contains(&to) {
            moved_triangle(
                old.map(|u| nodes[u as usize]),
                old.map(|u| nodes[if u == from { to } else { u } as usize]),
                Some(owners.guard),
            )?;
        }
    }
    // The guarded points: those of `to` and `from` against the new fan of `to`, or a
    // neighbour's; those of the nodes around `from` against their new fans.
    let mut moved = Vec::new();
    let ring_to: Vec<u32> = {
        let mut r: Vec<u32> = rf
            .iter()
            .chain(&rt)
            .copied()
            .filter(|&u| u != from && u != to)
            .collect();
        r.sort_unstable();
        r.dedup();
        r
    };
    let fan_to = surf.fan_after(nodes, to, from, to);
    let mut ring_fans: Vec<Option<Vec<[Vec3; 3]>>> = vec![None; ring_to.len()];
    for &p in surf.owned[to as usize]
        .iter()
        .chain(&surf.owned[from as usize])
    {
        let q = &owners.guard.points[p as usize];
        let tol_p = owners.tol[p as usize];
        if fan_distance(q, &fan_to) <= tol_p {
            if surf.owned[from as usize].contains(&p) {
                moved.push((p, to));
            }
            continue;
        }
        let mut found = false;
        for (k, &c) in ring_to.iter().enumerate() {
            let fan = ring_fans[k].get_or_insert_with(|| surf.fan_after(nodes, c, from, to));
            if fan_distance(q, fan) <= tol_p {
                moved.push((p, c));
                found = true;
                break;
            }
        }
        if !found {
            return Err(Refused::Distance);
        }
    }
    for (k, &c) in ring_to.iter().enumerate() {
        if !rf.contains(&c) {
            continue;
        }
        let fan = ring_fans[k].get_or_insert_with(|| surf.fan_after(nodes, c, from, to));
        for &p in &surf.owned[c as usize] {
            if fan_distance(&owners.guard.points[p as usize], fan) > owners.tol[p as usize] {
                return Err(Refused::Distance);
            }
        }
    }
    Ok(moved)
}

/// One round: collapses, compaction, relaxation; returns the locked flags of the
/// renumbered nodes.
fn round(
    nodes: &mut Vec<Vec3>,
    tets: &mut Vec<[u32; 4]>,
    regions: &mut Vec<u32>,
    locked: &[bool],
    mut owners: Option<&mut Owners>,
    report: &mut CoarsenReport,
) -> Vec<bool> {
    let (h, h_max, grading) = (report.h, report.h_max, report.grading);
    let n = nodes.len();
    let mut star = incident(n, tets);
    let mut surf = owners.as_deref().map(|o| Surf::new(n, tets, o));
    // Distance to the locked nodes (and in guarded mode the surface) along the edges.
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
    let seed = |v: usize| locked[v] || surf.as_ref().is_some_and(|s| s.on[v]);
    let mut dist = vec![f64::INFINITY; n];
    let mut heap = BinaryHeap::new();
    for (v, d) in dist.iter_mut().enumerate() {
        if seed(v) {
            *d = 0.0;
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
    let guarded = surf.is_some();
    // An edge may collapse when one end may move: in guarded mode a free node may
    // move onto a locked one (an interface's: the free node's tetrahedra are all of
    // one region, so every other region, and so every interface, stays as it is);
    // grading keeps the layer next to the boundary as it is.
    let candidate = |a: u32, b: u32| {
        if guarded {
            !locked[a as usize] || !locked[b as usize]
        } else {
            !locked[a as usize] && !locked[b as usize]
        }
    };
    let mut queue = BinaryHeap::new();
    for a in 0..n as u32 {
        for &b in &nbrs[a as usize] {
            if a < b && candidate(a, b) {
                let r = ratio(nodes, a, b);
                if r < COLLAPSE_BELOW {
                    queue.push(Candidate(r, a, b));
                }
            }
        }
    }
    drop(nbrs);
    // The tetrahedra around `from` rewritten onto `to`, if the collapse is allowed:
    // Ok(new tets), or why not.
    let attempt = |nodes: &[Vec3],
                   star: &[Vec<u32>],
                   tets: &[[u32; 4]],
                   from: u32,
                   to: u32|
     -> Result<Vec<(u32, [u32; 4])>, Refused> {
        // A star holds a few dozen tetrahedra: a list is quicker than a hash set.
        let around_to: Vec<[u32; 4]> = star[to as usize]
            .iter()
            .map(|&t| {
                let mut k = tets[t as usize];
                k.sort_unstable();
                k
            })
            .collect();
        // No node may be left without a tetrahedron (one whose every tetrahedron is
        // on the edge: a corner the collapse would cut off).
        for &t in &star[from as usize] {
            let old = tets[t as usize];
            if old.contains(&to)
                && old.iter().any(|&u| {
                    u != from
                        && u != to
                        && star[u as usize].iter().all(|&s| {
                            let k = tets[s as usize];
                            k.contains(&from) && k.contains(&to)
                        })
                })
            {
                return Err(Refused::Topology);
            }
        }
        let mut out = Vec::new();
        for &t in &star[from as usize] {
            let old = tets[t as usize];
            if old.contains(&to) {
                continue;
            }
            let new = old.map(|v| if v == from { to } else { v });
            let p = new.map(|v| nodes[v as usize]);
            if tet_volume(&p[0], &p[1], &p[2], &p[3]) <= 0.0 || aspect_ratio(&p) > MAX_ASPECT {
                return Err(Refused::Quality);
            }
            if guarded
                && dihedral_angles(&p)
                    .iter()
                    .any(|&a| !(MIN_DIHEDRAL..=MAX_DIHEDRAL).contains(&a))
            {
                return Err(Refused::Quality);
            }
            let mut k = new;
            k.sort_unstable();
            if around_to.contains(&k) {
                return Err(Refused::Topology);
            }
            out.push((t, new));
        }
        // No face through `to` may end with three tetrahedra: the new ones' faces
        // through `to`, counted with those of the tetrahedra around `to` that stay
        // (the edge link condition: a face (to, u, v) outside the star of `from`
        // where the cone from `to` makes one too).
        let mut faces: Vec<([u32; 3], u8)> = Vec::new();
        let mut add = |t: [u32; 4]| {
            for skip in 0..4 {
                if t[skip] == to {
                    continue;
                }
                let mut f = [0u32; 3];
                let mut j = 0;
                for (i, &v) in t.iter().enumerate() {
                    if i != skip {
                        f[j] = v;
                        j += 1;
                    }
                }
                f.sort_unstable();
                match faces.iter_mut().find(|(g, _)| *g == f) {
                    Some((_, c)) => *c += 1,
                    None => faces.push((f, 1)),
                }
            }
        };
        for &t in &star[to as usize] {
            let k = tets[t as usize];
            if !k.contains(&from) {
                add(k);
            }
        }
        for (_, new) in &out {
            add(*new);
        }
        if faces.iter().any(|(_, c)| *c > 2) {
            return Err(Refused::Topology);
        }
        Ok(out)
    };
    // With the surface: a surface node never moves onto an interior one, and a
    // surface collapse passes the surface's own checks.
    type Change = (Vec<(u32, [u32; 4])>, Option<Reassigned>);
    let full_attempt = |nodes: &[Vec3],
                        star: &[Vec<u32>],
                        tets: &[[u32; 4]],
                        surf: &Option<Surf>,
                        owners: &Option<&mut Owners>,
                        from: u32,
                        to: u32|
     -> Result<Change, Refused> {
        let (Some(s), Some(o)) = (surf, owners) else {
            return attempt(nodes, star, tets, from, to).map(|c| (c, None));
        };
        if !s.on[from as usize] {
            return attempt(nodes, star, tets, from, to).map(|c| (c, None));
        }
        if !s.on[to as usize] {
            return Err(Refused::Topology);
        }
        // The tetrahedra first: the cheaper checks refuse most.
        let changes = attempt(nodes, star, tets, from, to)?;
        let moved = surface_attempt(nodes, star, tets, s, o, from, to)?;
        Ok((changes, Some(moved)))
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
        let worst = |v: &Change| {
            v.0.iter()
                .map(|(_, t)| aspect_ratio(&t.map(|u| nodes[u as usize])))
                .fold(1.0f64, f64::max)
        };
        let ab =
            (!locked[a as usize]).then(|| full_attempt(nodes, &star, tets, &surf, &owners, a, b));
        let ba =
            (!locked[b as usize]).then(|| full_attempt(nodes, &star, tets, &surf, &owners, b, a));
        let (ab, ba) = match (ab, ba) {
            (Some(x), Some(y)) => (x, y),
            (Some(x), None) => match x {
                Ok(x) => (Ok(x), Err(Refused::Topology)),
                Err(q) => {
                    report.count(q);
                    continue;
                }
            },
            (None, Some(y)) => match y {
                Ok(y) => (Err(Refused::Topology), Ok(y)),
                Err(q) => {
                    report.count(q);
                    continue;
                }
            },
            (None, None) => continue,
        };
        let (from, to, (changes, moved)) = match (ab, ba) {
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
                report.count(q1);
                report.count(q2);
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
        if let (Some(s), Some(moved), Some(o)) = (surf.as_mut(), moved, owners.as_deref_mut()) {
            report.surface_collapses += 1;
            let fs = std::mem::take(&mut s.star[from as usize]);
            for t in fs {
                let tri = s.tris[t as usize];
                if tri.contains(&to) {
                    s.alive[t as usize] = false;
                    for v in tri {
                        if v != from {
                            s.star[v as usize].retain(|&x| x != t);
                        }
                    }
                } else {
                    s.tris[t as usize] = tri.map(|u| if u == from { to } else { u });
                    s.star[to as usize].push(t);
                }
            }
            s.on[from as usize] = false;
            let pts = std::mem::take(&mut s.owned[from as usize]);
            s.owned[to as usize].extend(pts);
            for (p, v) in moved {
                if v != to {
                    s.owned[to as usize].retain(|&x| x != p);
                    s.owned[v as usize].push(p);
                }
                o.owner[p as usize] = v;
            }
            for &p in &s.owned[to as usize] {
                o.owner[p as usize] = to;
            }
        }
        // New candidates around `to`.
        let mut around: Vec<u32> = star[to as usize]
            .iter()
            .flat_map(|&t| tets[t as usize])
            .filter(|&v| v != to)
            .collect();
        around.sort_unstable();
        around.dedup();
        for u in around {
            if candidate(to, u) {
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
    if let Some(o) = owners {
        for v in &mut o.owner {
            *v = map[*v as usize];
        }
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

/// The volume [`restore_volume`] gives back.
enum Targets<'a> {
    /// The whole mesh's.
    Whole(f64),
    /// Each region's (the tetrahedra's tags, and `(tag, volume)`).
    Regions(&'a [u32], &'a [(u32, f64)]),
}

/// Moves the surface nodes along their area-weighted normals until the mesh has the
/// `target` volume (at most `rounds` rounds, each by `(target - V) / A`), a node's move
/// kept only if every tetrahedron around it stays positive, within [`MAX_ASPECT`] and
/// with its dihedral angles within [`MIN_DIHEDRAL`] to [`MAX_DIHEDRAL`]. A guarded
/// coarsening cuts the corners of the convex parts (the kept node is one of the
/// edge's ends, on the boundary): this puts back what it took, spread over the
/// surface. A move is refused too if it turns a triangle by more than [`MAX_TURN`];
/// with `owners`, if it takes a point owned by the node or by a neighbour beyond its
/// tolerance or a triangle's centroid or edge midpoint beyond the tolerance of the
/// boundary (the whole guard of a collapse). `locked` nodes (the interfaces between
/// regions where they meet the surface) stay. Returns the moves refused.
fn restore_volume(
    nodes: &mut [Vec3],
    tets: &[[u32; 4]],
    locked: &[bool],
    targets: Targets,
    rounds: usize,
    owners: Option<&Owners>,
) -> usize {
    let volume = |nodes: &[Vec3]| -> f64 {
        tets.iter()
            .map(|t| {
                let p = t.map(|v| nodes[v as usize]);
                tet_volume(&p[0], &p[1], &p[2], &p[3])
            })
            .sum()
    };
    let tris = boundary_faces(tets);
    let star = incident(nodes.len(), tets);
    // Each surface node's triangles and the points it owns.
    let fan = incident(nodes.len(), &tris);
    let on: Vec<u32> = (0..nodes.len() as u32)
        .filter(|&v| !fan[v as usize].is_empty() && !locked[v as usize])
        .collect();
    let owned = owners.map_or_else(|| vec![Vec::new(); nodes.len()], |o| o.by_node(nodes.len()));
    let covered = |nodes: &[Vec3], v: usize| -> bool {
        let Some(o) = owners else {
            return true;
        };
        let mut around: Vec<u32> = fan[v].iter().flat_map(|&t| tris[t as usize]).collect();
        around.sort_unstable();
        around.dedup();
        around.iter().all(|&u| {
            let f: Vec<[Vec3; 3]> = fan[u as usize]
                .iter()
                .map(|&t| tris[t as usize].map(|w| nodes[w as usize]))
                .collect();
            owned[u as usize]
                .iter()
                .all(|&p| fan_distance(&o.guard.points[p as usize], &f) <= o.tol[p as usize])
        })
    };
    // The triangles around a moved node: none turned by more than MAX_TURN from where
    // it was, and (guarded) their centroids and edge midpoints near the boundary.
    let triangles_ok = |nodes: &[Vec3], v: usize, was: Vec3| -> bool {
        fan[v].iter().all(|&t| {
            let tri = tris[t as usize];
            let before = tri.map(|u| {
                if u as usize == v {
                    was
                } else {
                    nodes[u as usize]
                }
            });
            moved_triangle(
                before,
                tri.map(|u| nodes[u as usize]),
                owners.map(|o| o.guard),
            )
            .is_ok()
        })
    };
    let ok = |nodes: &[Vec3], v: usize, was: Vec3| {
        triangles_ok(nodes, v, was)
            && covered(nodes, v)
            && star[v].iter().all(|&t| {
                let p = tets[t as usize].map(|u| nodes[u as usize]);
                tet_volume(&p[0], &p[1], &p[2], &p[3]) > 0.0
                    && aspect_ratio(&p) <= MAX_ASPECT
                    && dihedral_angles(&p)
                        .iter()
                        .all(|a| (MIN_DIHEDRAL..=MAX_DIHEDRAL).contains(a))
            })
    };
    let mut refused = 0;
    if let Targets::Regions(regions, volumes) = targets {
        // Each region by itself: a free surface node moves with its region's
        // `(V_r target - V_r) / A_r`, `A_r` the sum of its nodes' normal lengths (their
        // share of the area).
        let region_of: Vec<Option<usize>> = (0..nodes.len())
            .map(|v| {
                star[v].first().and_then(|&t| {
                    let tag = regions[t as usize];
                    volumes.iter().position(|r| r.0 == tag)
                })
            })
            .collect();
        for _ in 0..rounds {
            let mut vol = vec![0.0; volumes.len()];
            for (t, &tag) in tets.iter().zip(regions) {
                if let Some(k) = volumes.iter().position(|r| r.0 == tag) {
                    let p = t.map(|v| nodes[v as usize]);
                    vol[k] += tet_volume(&p[0], &p[1], &p[2], &p[3]);
                }
            }
            if vol
                .iter()
                .zip(volumes)
                .all(|(v, r)| (r.1 - v).abs() <= 1e-4 * r.1.abs())
            {
                break;
            }
            let mut normal = vec![Vec3::zeros(); nodes.len()];
            for f in &tris {
                let [a, b, c] = f.map(|v| nodes[v as usize]);
                let cr = (b - a).cross(&(c - a));
                for &v in f {
                    normal[v as usize] += cr / 6.0;
                }
            }
            let mut area = vec![0.0; volumes.len()];
            for &v in &on {
                if let Some(k) = region_of[v as usize] {
                    area[k] += normal[v as usize].norm();
                }
            }
            for &v in &on {
                let vi = v as usize;
                let Some(k) = region_of[vi] else { continue };
                let l = normal[vi].norm();
                if l <= 0.0 || area[k] <= 0.0 {
                    continue;
                }
                let old = nodes[vi];
                nodes[vi] = old + normal[vi] / l * ((volumes[k].1 - vol[k]) / area[k]);
                if !ok(nodes, vi, old) {
                    nodes[vi] = old;
                    refused += 1;
                }
            }
        }
        return refused;
    }
    let Targets::Whole(target) = targets else {
        return refused;
    };
    for _ in 0..rounds {
        let dv = target - volume(nodes);
        if dv.abs() <= 1e-4 * target.abs() {
            break;
        }
        let mut normal = vec![Vec3::zeros(); nodes.len()];
        let mut area = 0.0;
        for f in &tris {
            let [a, b, c] = f.map(|v| nodes[v as usize]);
            let cr = (b - a).cross(&(c - a));
            area += cr.norm() / 2.0;
            for &v in f {
                normal[v as usize] += cr / 6.0;
            }
        }
        if area <= 0.0 {
            break;
        }
        let delta = dv / area;
        for &v in &on {
            let vi = v as usize;
            let l = normal[vi].norm();
            if l <= 0.0 {
                continue;
            }
            let old = nodes[vi];
            nodes[vi] = old + normal[vi] / l * delta;
            if !ok(nodes, vi, old) {
                nodes[vi] = old;
                refused += 1;
            }
        }
    }
    refused
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_point_triangle_distance_is_the_least_over_the_triangle() {
        let (a, b, c) = (
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(0.5, 1.5, 0.0),
        );
        // Brute force over a fine barycentric grid, for points in every region.
        let n = 400;
        for p in [
            Vec3::new(0.7, 0.4, 0.3),
            Vec3::new(-1.0, -1.0, 0.2),
            Vec3::new(3.0, -0.5, -0.1),
            Vec3::new(0.5, 3.0, 0.0),
            Vec3::new(1.0, -2.0, 0.5),
            Vec3::new(1.6, 1.2, -0.4),
            Vec3::new(-0.8, 1.0, 0.0),
        ] {
            let mut best = f64::INFINITY;
            for i in 0..=n {
                for j in 0..=n - i {
                    let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
                    let q = a + (b - a) * u + (c - a) * v;
                    best = best.min((p - q).norm());
                }
            }
            let d = point_triangle_distance(&p, &a, &b, &c);
            assert!(
                d <= best + 1e-12 && d >= best - 1e-2,
                "{p:?}: {d} against {best}"
            );
        }
    }

    /// No tetrahedra, so no surface to own the points: nothing happens, no panic.
    #[test]
    fn a_guard_over_no_surface_changes_nothing() {
        let points = [Vec3::zeros()];
        let distance = |p: &Vec3| p.norm();
        let guard = SurfaceGuard {
            region_volumes: &[],
            points: &points,
            tolerance: 0.1,
            distance: &distance,
            volume: Some(1.0),
        };
        let (mut nodes, mut tets, mut tags) = (vec![Vec3::zeros()], Vec::new(), Vec::new());
        let rep = coarsen_guarded(
            &mut nodes,
            &mut tets,
            &mut tags,
            &[false],
            1.0,
            1.0,
            0.5,
            Some(&guard),
        );
        assert_eq!((rep.collapses, rep.tets_after), (0, 0));
    }

    /// A ball stuffed at a fine spacing, coarsened under a guard of points on the true
    /// sphere: every point ends within the tolerance of its owner's fan (so of the
    /// surface), the mesh stays valid with its quality bounds, and it is coarser.
    /// `n` points on the sphere of radius `r` about the origin, a golden spiral.
    fn sphere_points(r: f64, n: usize) -> Vec<Vec3> {
        (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let a = i as f64 * std::f64::consts::PI * (3.0 - 5f64.sqrt());
                let w = (1.0 - z * z).sqrt();
                Vec3::new(w * a.cos(), w * a.sin(), z) * r
            })
            .collect()
    }

    /// Two regions (the ball's tetrahedra split by the sign of their centroid's x,
    /// a staircase interface): with the interface's nodes locked, the guarded
    /// coarsening leaves every interface triangle where it was, moves free nodes onto
    /// locked ones, keeps each tetrahedron's region, and gives each region its own
    /// volume back.
    #[test]
    fn a_guarded_coarsening_keeps_the_interfaces_and_each_region_volume() {
        use crate::mesh::image::stuffing::stuff;
        let r = 10.0;
        let h = 2.0;
        let s = stuff(
            |p: &Vec3| r - p.norm(),
            Vec3::repeat(-12.0),
            Vec3::repeat(12.0),
            h / 2.0,
        )
        .unwrap();
        let (mut nodes, mut tets) = (s.nodes, s.tets);
        let mut tags: Vec<u32> = tets
            .iter()
            .map(|t| {
                let c: Vec3 = t.iter().map(|&v| nodes[v as usize]).sum::<Vec3>() / 4.0;
                if c.x < 0.0 {
                    1
                } else {
                    2
                }
            })
            .collect();
        let interface = |nodes: &[Vec3], tets: &[[u32; 4]], tags: &[u32]| {
            let mut faces: std::collections::HashMap<[u32; 3], Vec<u32>> = Default::default();
            for (t, &g) in tets.iter().zip(tags) {
                for f in [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]] {
                    let mut k = f.map(|i| t[i]);
                    k.sort_unstable();
                    faces.entry(k).or_default().push(g);
                }
            }
            let mut out: Vec<[[u64; 3]; 3]> = faces
                .into_iter()
                .filter(|(_, g)| g.len() == 2 && g[0] != g[1])
                .map(|(f, _)| {
                    let mut p = f.map(|v| nodes[v as usize].map(|x| x.to_bits()).into());
                    p.sort_unstable();
                    p
                })
                .collect();
            out.sort_unstable();
            out
        };
        let before = interface(&nodes, &tets, &tags);
        assert!(before.len() > 100);
        let mut first = vec![u32::MAX; nodes.len()];
        let mut locked = vec![false; nodes.len()];
        for (t, &g) in tets.iter().zip(&tags) {
            for &v in t {
                if first[v as usize] == u32::MAX {
                    first[v as usize] = g;
                } else if first[v as usize] != g {
                    locked[v as usize] = true;
                }
            }
        }
        let volume_of = |nodes: &[Vec3], tets: &[[u32; 4]], tags: &[u32], g: u32| -> f64 {
            tets.iter()
                .zip(tags)
                .filter(|(_, &t)| t == g)
                .map(|(t, _)| {
                    let p = t.map(|v| nodes[v as usize]);
                    tet_volume(&p[0], &p[1], &p[2], &p[3])
                })
                .sum()
        };
        let half = 2.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        let targets = [(1, half), (2, half)];
        let (v1, v2) = (
            volume_of(&nodes, &tets, &tags, 1),
            volume_of(&nodes, &tets, &tags, 2),
        );
        let points = sphere_points(r, 2000);
        let distance = |p: &Vec3| (p.norm() - r).abs();
        let guard = SurfaceGuard {
            region_volumes: &targets,
            points: &points,
            tolerance: 0.15,
            distance: &distance,
            volume: Some(2.0 * half),
        };
        let n_before = tets.len();
        let rep = coarsen_guarded(
            &mut nodes,
            &mut tets,
            &mut tags,
            &locked,
            h,
            h,
            0.5,
            Some(&guard),
        );
        assert!(tets.len() < n_before / 2, "{rep:?}");
        let after = interface(&nodes, &tets, &tags);
        let kept = after
            .iter()
            .filter(|t| before.binary_search(t).is_ok())
            .count();
        assert!(
            after == before,
            "the interface changed: {} triangles, {} of them as before, against {}",
            after.len(),
            kept,
            before.len()
        );
        for (g, v0) in [(1, v1), (2, v2)] {
            let v = volume_of(&nodes, &tets, &tags, g);
            assert!(
                (v / half - 1.0).abs() < 1e-3,
                "region {g}: {v} (was {v0}, aim {half})"
            );
        }
        let m = crate::mesh::TetMesh::new(nodes, tets, "two halves")
            .unwrap()
            .with_regions(tags, "two halves")
            .unwrap();
        let q = crate::mesh::quality::stats(&m);
        assert_eq!(q.inverted, 0);
        assert_eq!(q.pinched_vertices, 0);
        assert!(q.regions.iter().all(|r| r.not_manifold.is_none()), "{q:?}");
    }

    #[test]
    fn a_guarded_coarsening_keeps_every_point_within_its_tolerance() {
        use crate::mesh::image::stuffing::stuff;
        let r = 10.0;
        let phi = |p: &Vec3| r - p.norm();
        let h = 2.0;
        let s = stuff(phi, Vec3::repeat(-12.0), Vec3::repeat(12.0), h / 2.0).unwrap();
        let (mut nodes, mut tets) = (s.nodes, s.tets);
        let before = tets.len();
        let points = sphere_points(r, 2000);
        let distance = |p: &Vec3| (p.norm() - r).abs();
        let tol = 0.15;
        let guard = SurfaceGuard {
            region_volumes: &[],
            points: &points,
            tolerance: tol,
            distance: &distance,
            volume: Some(4.0 / 3.0 * std::f64::consts::PI * r.powi(3)),
        };
        let mut tags = vec![0; tets.len()];
        let locked = vec![false; nodes.len()];
        let rep = coarsen_guarded(
            &mut nodes,
            &mut tets,
            &mut tags,
            &locked,
            h,
            h,
            0.5,
            Some(&guard),
        );
        assert!(
            rep.surface_collapses > 0 && tets.len() < before / 2,
            "{rep:?}"
        );
        let bound = tol.max(rep.guarded_max_before) * (1.0 + 1e-9);
        assert!(rep.guarded_max_after <= bound, "{rep:?}");
        // Measured against the whole surface, not the fans.
        let tris = boundary_faces(&tets);
        for p in &points {
            let d = tris
                .iter()
                .map(|t| {
                    point_triangle_distance(
                        p,
                        &nodes[t[0] as usize],
                        &nodes[t[1] as usize],
                        &nodes[t[2] as usize],
                    )
                })
                .fold(f64::INFINITY, f64::min);
            assert!(d <= bound, "{p:?} {d}");
        }
        let m = crate::mesh::TetMesh::new(nodes, tets, "coarsened ball").unwrap();
        let q = crate::mesh::quality::stats(&m);
        assert_eq!(q.inverted, 0);
        assert_eq!(q.euler_characteristic, 2);
        assert_eq!(q.pinched_vertices, 0);
        assert!(
            q.min_dihedral_deg >= MIN_DIHEDRAL - 1e-9 && q.max_aspect_ratio <= MAX_ASPECT + 1e-9,
            "{q:?}"
        );
        let v = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        assert!((m.volume() / v - 1.0).abs() < 1e-3, "{}", m.volume() / v);
    }
}
