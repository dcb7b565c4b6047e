//! Tetrahedral meshes: the only place in Palpate that reads or writes mesh files.
//!
//! A [`TetMesh`] owns the geometry and topology that every layer above it uses:
//! node positions, positively oriented tetrahedra, the unique edges of those
//! tetrahedra (which become the springs), the boundary triangles with outward
//! normals (the surface that contact and the published mesh use) and the surface
//! nodes. It is built only through [`TetMesh::new`], which validates its input, so a
//! `TetMesh` that exists is always simulation-ready:
//!
//! - every coordinate is finite, every index is in range and every node is used;
//! - no tetrahedron is degenerate (|V| below `1e-12` of its longest edge cubed) or
//!   inverted (negative signed volume). A file whose tetrahedra are *all* negative
//!   uses the opposite orientation convention and is flipped on read (recorded in
//!   [`TetMesh::flipped_on_read`]); a mix of signs is an error naming the first bad
//!   tetrahedron;
//! - the boundary is a closed 2-manifold: every interior face has exactly two
//!   tetrahedra, every surface edge exactly two surface triangles.
//!
//! Orientation: a tetrahedron `[a, b, c, d]` is positive when
//! `(b - a) x (c - a) . (d - a) > 0` (the VTK and Gmsh convention). Its outward faces,
//! counter-clockwise seen from outside, are `[a, c, b]`, `[a, b, d]`, `[a, d, c]` and
//! `[b, c, d]`.
//!
//! Submodules: [`generate`] (box grids and an organ-like blob), [`io`] (Gmsh, TetGen,
//! VTK readers and writers), [`quality`] (the statistics of `palpate mesh info`).

pub mod coarsen;
pub mod generate;
pub mod image;
pub mod io;
pub mod quality;

use nalgebra::Vector3;
use std::collections::HashMap;

/// A 3-vector of `f64` (positions, velocities and forces are all SI, metres etc.).
pub type Vec3 = Vector3<f64>;

/// The most nodes a mesh may have. A file or a generator that asks for more is
/// refused before anything is allocated: far above what runs in real time (the
/// bundled scenes have 500 to 20,000 nodes), far below what exhausts a workstation's
/// memory (the model of a mesh this size takes a few GB).
pub const MAX_NODES: usize = 5_000_000;

/// The most tetrahedra a mesh may have (a Kuhn grid of [`MAX_NODES`] nodes has about
/// six times as many).
pub const MAX_TETS: usize = 30_000_000;

/// Everything that can be wrong with a mesh, each naming the element and the source.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// File path.
        path: String,
        /// Underlying error.
        source: std::io::Error,
    },
    /// The file's text or bytes do not follow its format.
    #[error("{path}:{line}: {msg}")]
    Parse {
        /// File path.
        path: String,
        /// 1-based line number (or byte offset for binary data, as said in `msg`).
        line: usize,
        /// What was wrong.
        msg: String,
    },
    /// The file's format or extension is not one Palpate reads or writes.
    #[error("{path}: unsupported mesh format: {what}")]
    Unsupported {
        /// File path.
        path: String,
        /// What is unsupported.
        what: String,
    },
    /// A count (read from a file, or asked of a generator) is beyond what the file
    /// holds or beyond a stated limit; nothing was allocated for it.
    #[error("{source_name}: {what} {count}, more than {limit}")]
    TooLarge {
        /// Where the count came from (file and line, or the generator's call).
        source_name: String,
        /// What was counted, e.g. "$Nodes declares nodes".
        what: String,
        /// The count asked for.
        count: u64,
        /// The bound it broke, with what sets it (e.g. "the limit of 5000000 (mesh::MAX_NODES)").
        limit: String,
    },
    /// The mesh has no tetrahedra.
    #[error("{source_name}: the mesh has no tetrahedra")]
    Empty {
        /// Where the mesh came from.
        source_name: String,
    },
    /// A coordinate is NaN or infinite.
    #[error("{source_name}: node {node} has a non-finite coordinate {coords:?}")]
    NonFinite {
        /// Where the mesh came from.
        source_name: String,
        /// 0-based node index.
        node: usize,
        /// The coordinates read.
        coords: [f64; 3],
    },
    /// A tetrahedron refers to a node that does not exist.
    #[error(
        "{source_name}: tetrahedron {tet} refers to node {index}, but there are only {nodes} nodes"
    )]
    IndexOutOfRange {
        /// Where the mesh came from.
        source_name: String,
        /// 0-based tetrahedron index.
        tet: usize,
        /// The bad node index.
        index: usize,
        /// Number of nodes.
        nodes: usize,
    },
    /// A tetrahedron repeats a node or has (almost) zero volume.
    #[error("{source_name}: tetrahedron {tet} {nodes:?} is degenerate (volume {volume:e})")]
    Degenerate {
        /// Where the mesh came from.
        source_name: String,
        /// 0-based tetrahedron index.
        tet: usize,
        /// Its node indices.
        nodes: [u32; 4],
        /// Its signed volume.
        volume: f64,
    },
    /// A tetrahedron has negative volume while others are positive.
    #[error("{source_name}: tetrahedron {tet} {nodes:?} is inverted (signed volume {volume:e}); swap two of its nodes")]
    Inverted {
        /// Where the mesh came from.
        source_name: String,
        /// 0-based tetrahedron index.
        tet: usize,
        /// Its node indices.
        nodes: [u32; 4],
        /// Its signed volume.
        volume: f64,
    },
    /// A node belongs to no tetrahedron.
    #[error("{source_name}: node {node} belongs to no tetrahedron")]
    UnusedNode {
        /// Where the mesh came from.
        source_name: String,
        /// 0-based node index.
        node: usize,
    },
    /// A triangle is shared by more than two tetrahedra.
    #[error("{source_name}: face {face:?} is shared by {count} tetrahedra (at most 2 allowed)")]
    NonManifoldFace {
        /// Where the mesh came from.
        source_name: String,
        /// The face's node indices.
        face: [u32; 3],
        /// How many tetrahedra share it.
        count: usize,
    },
    /// A surface edge is not shared by exactly two surface triangles.
    #[error("{source_name}: surface edge ({a}, {b}) belongs to {count} surface triangles (a closed manifold surface needs 2)")]
    NonManifoldEdge {
        /// Where the mesh came from.
        source_name: String,
        /// First node.
        a: u32,
        /// Second node.
        b: u32,
        /// How many surface triangles use it.
        count: usize,
    },
}

/// `Err(TooLarge)` when a node count from `source_name` is above [`MAX_NODES`].
pub fn check_nodes(source_name: &str, what: &str, count: u64) -> Result<(), MeshError> {
    check_limit(source_name, what, count, MAX_NODES, "mesh::MAX_NODES")
}

/// `Err(TooLarge)` when a tetrahedron count from `source_name` is above [`MAX_TETS`].
pub fn check_tets(source_name: &str, what: &str, count: u64) -> Result<(), MeshError> {
    check_limit(source_name, what, count, MAX_TETS, "mesh::MAX_TETS")
}

fn check_limit(
    source_name: &str,
    what: &str,
    count: u64,
    limit: usize,
    name: &str,
) -> Result<(), MeshError> {
    if count > limit as u64 {
        return Err(MeshError::TooLarge {
            source_name: source_name.to_string(),
            what: what.to_string(),
            count,
            limit: format!("the limit of {limit} ({name})"),
        });
    }
    Ok(())
}

/// A validated tetrahedral mesh with its derived topology.
#[derive(Debug, Clone, PartialEq)]
pub struct TetMesh {
    /// Node positions (m).
    pub nodes: Vec<Vec3>,
    /// Tetrahedra, positively oriented.
    pub tets: Vec<[u32; 4]>,
    /// Unique edges `[i, j]` with `i < j`, sorted; these are the springs.
    pub edges: Vec<[u32; 2]>,
    /// Boundary triangles, counter-clockwise seen from outside.
    pub surface: Vec<[u32; 3]>,
    /// Nodes that are corners of a surface triangle, ascending.
    pub surface_nodes: Vec<u32>,
    /// True when the source used the opposite orientation convention and every
    /// tetrahedron was flipped on read.
    pub flipped_on_read: bool,
    /// The region tag of each tetrahedron, in [`TetMesh::tets`] order: the organ or
    /// tissue it belongs to (a label value of the image it was meshed from, a Gmsh
    /// physical group, a VTU `region` cell value). `0` means untagged; a mesh read
    /// from a file without tags, or generated, is all `0`. Set with
    /// [`TetMesh::with_regions`].
    pub regions: Vec<u32>,
}

/// Signed volume of the tetrahedron `(a, b, c, d)`: `(b - a) x (c - a) . (d - a) / 6`.
#[inline]
pub fn tet_volume(a: &Vec3, b: &Vec3, c: &Vec3, d: &Vec3) -> f64 {
    (b - a).cross(&(c - a)).dot(&(d - a)) / 6.0
}

/// The four outward faces of a positively oriented tetrahedron.
#[inline]
pub fn tet_faces(t: [u32; 4]) -> [[u32; 3]; 4] {
    let [a, b, c, d] = t;
    [[a, c, b], [a, b, d], [a, d, c], [b, c, d]]
}

/// The boundary faces of `tets` (those of one tetrahedron only), each oriented as
/// [`tet_faces`] gives it, in sorted order. [`TetMesh::new`] finds them too, with
/// its check that no face has more than two tetrahedra.
pub(crate) fn boundary_faces(tets: &[[u32; 4]]) -> Vec<[u32; 3]> {
    // Every face by its sorted corners, sorted: a face met once is on the boundary.
    let mut faces: Vec<([u32; 3], [u32; 3])> = Vec::with_capacity(tets.len() * 4);
    for t in tets {
        for f in tet_faces(*t) {
            let mut k = f;
            k.sort_unstable();
            faces.push((k, f));
        }
    }
    faces.sort_unstable_by_key(|x| x.0);
    let mut out = Vec::new();
    let mut i = 0;
    while i < faces.len() {
        let mut j = i + 1;
        while j < faces.len() && faces[j].0 == faces[i].0 {
            j += 1;
        }
        if j == i + 1 {
            out.push(faces[i].1);
        }
        i = j;
    }
    out.sort_unstable();
    out
}

/// For each of `n` nodes, the indices of the `items` (tetrahedra, triangles) it is a
/// corner of, in order.
pub(crate) fn incident<const K: usize>(n: usize, items: &[[u32; K]]) -> Vec<Vec<u32>> {
    let mut out = vec![Vec::new(); n];
    for (i, item) in items.iter().enumerate() {
        for &v in item {
            out[v as usize].push(i as u32);
        }
    }
    out
}

/// The six edges of a tetrahedron, in a fixed order.
#[inline]
pub fn tet_edges(t: [u32; 4]) -> [[u32; 2]; 6] {
    let [a, b, c, d] = t;
    [[a, b], [a, c], [a, d], [b, c], [b, d], [c, d]]
}

impl TetMesh {
    /// Validates `nodes` and `tets` and derives edges and surface.
    ///
    /// `source_name` (a file path, or a generator's name) is quoted in every error.
    pub fn new(
        nodes: Vec<Vec3>,
        mut tets: Vec<[u32; 4]>,
        source_name: &str,
    ) -> Result<TetMesh, MeshError> {
        let src = || source_name.to_string();
        if tets.is_empty() {
            return Err(MeshError::Empty { source_name: src() });
        }
        check_nodes(source_name, "node count", nodes.len() as u64)?;
        check_tets(source_name, "tetrahedron count", tets.len() as u64)?;
        for (i, p) in nodes.iter().enumerate() {
            if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
                return Err(MeshError::NonFinite {
                    source_name: src(),
                    node: i,
                    coords: [p.x, p.y, p.z],
                });
            }
        }
        let n = nodes.len();
        let mut used = vec![false; n];
        for (ti, t) in tets.iter().enumerate() {
            for &v in t {
                if v as usize >= n {
                    return Err(MeshError::IndexOutOfRange {
                        source_name: src(),
                        tet: ti,
                        index: v as usize,
                        nodes: n,
                    });
                }
                used[v as usize] = true;
            }
        }
        if let Some(node) = used.iter().position(|u| !u) {
            return Err(MeshError::UnusedNode {
                source_name: src(),
                node,
            });
        }
        // Orientation and degeneracy.
        let mut negative = 0usize;
        let mut volumes = Vec::with_capacity(tets.len());
        for (ti, t) in tets.iter().enumerate() {
            let p = t.map(|v| nodes[v as usize]);
            let v = tet_volume(&p[0], &p[1], &p[2], &p[3]);
            let mut lmax = 0.0f64;
            for [a, b] in tet_edges([0, 1, 2, 3]) {
                lmax = lmax.max((p[a as usize] - p[b as usize]).norm());
            }
            let repeated = (0..4).any(|i| (i + 1..4).any(|j| t[i] == t[j]));
            if repeated || v.abs() <= 1e-12 * lmax.powi(3) || !v.is_finite() {
                return Err(MeshError::Degenerate {
                    source_name: src(),
                    tet: ti,
                    nodes: *t,
                    volume: v,
                });
            }
            if v < 0.0 {
                negative += 1;
            }
            volumes.push(v);
        }
        let flipped = negative == tets.len();
        if flipped {
            for t in tets.iter_mut() {
                t.swap(2, 3);
            }
        } else if negative > 0 {
            let ti = volumes.iter().position(|&v| v < 0.0).unwrap_or(0);
            return Err(MeshError::Inverted {
                source_name: src(),
                tet: ti,
                nodes: tets[ti],
                volume: volumes[ti],
            });
        }
        // Edges.
        let mut edges: Vec<[u32; 2]> = Vec::with_capacity(tets.len() * 7 / 5 + 8);
        for t in &tets {
            for [a, b] in tet_edges(*t) {
                edges.push(if a < b { [a, b] } else { [b, a] });
            }
        }
        edges.sort_unstable();
        edges.dedup();
        // Faces: count each sorted triple; a count of one is a surface face.
        let mut faces: HashMap<[u32; 3], (u32, [u32; 3])> = HashMap::with_capacity(tets.len() * 2);
        for t in &tets {
            for f in tet_faces(*t) {
                let mut key = f;
                key.sort_unstable();
                let e = faces.entry(key).or_insert((0, f));
                e.0 += 1;
            }
        }
        let mut surface = Vec::new();
        for (key, (count, f)) in &faces {
            if *count > 2 {
                return Err(MeshError::NonManifoldFace {
                    source_name: src(),
                    face: *key,
                    count: *count as usize,
                });
            }
            if *count == 1 {
                surface.push(*f);
            }
        }
        surface.sort_unstable_by_key(|f| {
            let mut k = *f;
            k.sort_unstable();
            k
        });
        let mut edge_count: HashMap<[u32; 2], usize> = HashMap::with_capacity(surface.len() * 2);
        for f in &surface {
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                *edge_count
                    .entry(if a < b { [a, b] } else { [b, a] })
                    .or_insert(0) += 1;
            }
        }
        let mut bad: Vec<_> = edge_count.iter().filter(|(_, &c)| c != 2).collect();
        bad.sort();
        if let Some((e, &c)) = bad.first() {
            return Err(MeshError::NonManifoldEdge {
                source_name: src(),
                a: e[0],
                b: e[1],
                count: c,
            });
        }
        let mut surface_nodes: Vec<u32> = surface.iter().flatten().copied().collect();
        surface_nodes.sort_unstable();
        surface_nodes.dedup();
        Ok(TetMesh {
            nodes,
            regions: vec![0; tets.len()],
            tets,
            edges,
            surface,
            surface_nodes,
            flipped_on_read: flipped,
        })
    }

    /// The same mesh with these region tags, one per tetrahedron.
    pub fn with_regions(
        mut self,
        regions: Vec<u32>,
        source_name: &str,
    ) -> Result<TetMesh, MeshError> {
        if regions.len() != self.tets.len() {
            return Err(MeshError::Parse {
                path: source_name.to_string(),
                line: 0,
                msg: format!(
                    "{} region tags for {} tetrahedra",
                    regions.len(),
                    self.tets.len()
                ),
            });
        }
        if let Some(i) = regions.iter().position(|&r| r > i32::MAX as u32) {
            return Err(MeshError::Parse {
                path: source_name.to_string(),
                line: 0,
                msg: format!(
                    "tetrahedron {i} has region tag {}, above 2^31-1 (the largest Gmsh and VTK tag)",
                    regions[i]
                ),
            });
        }
        self.regions = regions;
        Ok(self)
    }

    /// The distinct region tags, ascending, each with its tetrahedron count.
    pub fn region_counts(&self) -> Vec<(u32, usize)> {
        let mut m = std::collections::BTreeMap::new();
        for &r in &self.regions {
            *m.entry(r).or_insert(0usize) += 1;
        }
        m.into_iter().collect()
    }

    /// True when some tetrahedron has a region tag other than `0`.
    pub fn has_regions(&self) -> bool {
        self.regions.iter().any(|&r| r != 0)
    }

    /// The interface triangles between regions: each face shared by two tetrahedra of
    /// different tags, as `(face, [tag of the tet it faces out of, tag of the other])`,
    /// oriented outward from the first tet.
    pub fn interfaces(&self) -> Vec<([u32; 3], [u32; 2])> {
        let mut faces: HashMap<[u32; 3], ([u32; 3], u32)> = HashMap::new();
        let mut out = Vec::new();
        for (t, &r) in self.tets.iter().zip(&self.regions) {
            for f in tet_faces(*t) {
                let mut key = f;
                key.sort_unstable();
                match faces.remove(&key) {
                    Some((g, q)) if q != r => out.push((g, [q, r])),
                    Some(_) => {}
                    None => {
                        faces.insert(key, (f, r));
                    }
                }
            }
        }
        out.sort_unstable();
        out
    }

    /// The tetrahedra of one region as a mesh of their own (nodes renumbered in
    /// order of first use), or `Err` if they do not make a valid mesh (e.g. their
    /// surface is not a closed manifold).
    pub fn region_mesh(&self, tag: u32) -> Result<TetMesh, MeshError> {
        let mut map = vec![u32::MAX; self.nodes.len()];
        let mut nodes = Vec::new();
        let mut tets = Vec::new();
        for (t, _) in self
            .tets
            .iter()
            .zip(&self.regions)
            .filter(|(_, &r)| r == tag)
        {
            tets.push(t.map(|v| {
                if map[v as usize] == u32::MAX {
                    map[v as usize] = nodes.len() as u32;
                    nodes.push(self.nodes[v as usize]);
                }
                map[v as usize]
            }));
        }
        let n = tets.len();
        TetMesh::new(nodes, tets, &format!("region {tag}"))?.with_regions(vec![tag; n], "region")
    }

    /// Sum of the tetrahedra's volumes (m^3).
    pub fn volume(&self) -> f64 {
        self.tets
            .iter()
            .map(|t| {
                let p = t.map(|v| self.nodes[v as usize]);
                tet_volume(&p[0], &p[1], &p[2], &p[3])
            })
            .sum()
    }

    /// Volume enclosed by the surface (divergence theorem); equals [`TetMesh::volume`]
    /// for a closed, outward surface.
    pub fn surface_volume(&self) -> f64 {
        self.surface
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|v| self.nodes[v as usize]);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    /// Euler characteristic `V - E + F` of the surface (2 for a sphere-like surface).
    pub fn surface_euler_characteristic(&self) -> i64 {
        let mut e: Vec<[u32; 2]> = Vec::with_capacity(self.surface.len() * 3);
        for f in &self.surface {
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                e.push(if a < b { [a, b] } else { [b, a] });
            }
        }
        e.sort_unstable();
        e.dedup();
        self.surface_nodes.len() as i64 - e.len() as i64 + self.surface.len() as i64
    }

    /// Axis-aligned bounds `(min, max)` of the nodes.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        let mut lo = Vec3::repeat(f64::INFINITY);
        let mut hi = Vec3::repeat(f64::NEG_INFINITY);
        for p in &self.nodes {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        (lo, hi)
    }

    /// A copy with every node moved: `nodes[i] = f(nodes[i])` (for scaling and placing
    /// a mesh). Fails if the map inverts or degenerates a tetrahedron.
    pub fn mapped(
        &self,
        f: impl Fn(&Vec3) -> Vec3,
        source_name: &str,
    ) -> Result<TetMesh, MeshError> {
        let m = TetMesh::new(
            self.nodes.iter().map(f).collect(),
            self.tets.clone(),
            source_name,
        )?;
        Ok(TetMesh {
            regions: self.regions.clone(),
            ..m
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn single() -> (Vec<Vec3>, Vec<[u32; 4]>) {
        (
            vec![
                Vec3::new(0., 0., 0.),
                Vec3::new(1., 0., 0.),
                Vec3::new(0., 1., 0.),
                Vec3::new(0., 0., 1.),
            ],
            vec![[0, 1, 2, 3]],
        )
    }

    #[test]
    fn single_tet_surface_is_outward() {
        let (n, t) = single();
        let m = TetMesh::new(n, t, "t").unwrap();
        assert_eq!(m.edges.len(), 6);
        assert_eq!(m.surface.len(), 4);
        assert!((m.volume() - 1.0 / 6.0).abs() < 1e-15);
        assert!((m.surface_volume() - m.volume()).abs() < 1e-15);
        assert_eq!(m.surface_euler_characteristic(), 2);
    }

    #[test]
    fn all_negative_is_flipped_mixed_is_error() {
        let (n, _) = single();
        let m = TetMesh::new(n.clone(), vec![[0, 2, 1, 3]], "t").unwrap();
        assert!(m.flipped_on_read);
        assert!(m.volume() > 0.0);
        let mut n2 = n.clone();
        n2.push(Vec3::new(1., 1., 1.));
        let e = TetMesh::new(n2, vec![[0, 1, 2, 3], [1, 3, 2, 4]], "mix").unwrap_err();
        assert!(matches!(e, MeshError::Inverted { tet: 1, .. }), "{e}");
    }

    #[test]
    fn errors_name_the_element() {
        let (n, _) = single();
        let e = TetMesh::new(n.clone(), vec![[0, 1, 2, 7]], "f.msh").unwrap_err();
        assert_eq!(
            e.to_string(),
            "f.msh: tetrahedron 0 refers to node 7, but there are only 4 nodes"
        );
        let e = TetMesh::new(n.clone(), vec![[0, 1, 2, 3], [0, 1, 2, 2]], "f").unwrap_err();
        assert!(matches!(e, MeshError::Degenerate { tet: 1, .. }), "{e}");
        let mut flat = n.clone();
        flat[3].z = 0.0;
        let e = TetMesh::new(flat, vec![[0, 1, 2, 3]], "f").unwrap_err();
        assert!(matches!(e, MeshError::Degenerate { tet: 0, .. }), "{e}");
        let mut n2 = n.clone();
        n2.push(Vec3::new(5., 5., 5.));
        let e = TetMesh::new(n2, vec![[0, 1, 2, 3]], "f").unwrap_err();
        assert!(matches!(e, MeshError::UnusedNode { node: 4, .. }));
        let mut n3 = n.clone();
        n3[2].y = f64::NAN;
        let e = TetMesh::new(n3, vec![[0, 1, 2, 3]], "f").unwrap_err();
        assert!(matches!(e, MeshError::NonFinite { node: 2, .. }));
        let e = TetMesh::new(n, vec![], "f").unwrap_err();
        assert!(matches!(e, MeshError::Empty { .. }));
    }

    #[test]
    fn two_tets_touching_at_an_edge_are_non_manifold() {
        // Two tetrahedra sharing only the edge (0, 1): the surface edge has four triangles.
        let n = vec![
            Vec3::new(0., 0., 0.),
            Vec3::new(1., 0., 0.),
            Vec3::new(0., 1., 0.),
            Vec3::new(0., 0., 1.),
            Vec3::new(0., -1., 0.),
            Vec3::new(0., 0., -1.),
        ];
        let e = TetMesh::new(n, vec![[0, 1, 2, 3], [0, 1, 4, 5]], "bowtie").unwrap_err();
        assert!(
            matches!(e, MeshError::NonManifoldEdge { count: 4, .. }),
            "{e}"
        );
    }
}
