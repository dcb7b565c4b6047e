//! Mesh statistics for `palpate mesh info`: counts, volume, edge lengths and element
//! quality.
//!
//! - Dihedral angles: for each of a tetrahedron's six edges, the angle between the
//!   two faces that meet there (`pi - angle between their outward normals`). A
//!   regular tetrahedron has 70.53 degrees everywhere; slivers approach 0.
//! - Aspect ratio: `l_max / (2 sqrt(6) r_in)` with `r_in = 3V / (sum of face
//!   areas)`, 1 for a regular tetrahedron and growing without bound for bad ones.

use super::{tet_volume, TetMesh};
use serde::Serialize;

/// Summary statistics of a mesh.
#[derive(Debug, Clone, Serialize)]
pub struct MeshStats {
    /// Nodes.
    pub nodes: usize,
    /// Tetrahedra.
    pub tets: usize,
    /// Unique edges (springs).
    pub edges: usize,
    /// Surface triangles.
    pub surface_triangles: usize,
    /// Surface nodes.
    pub surface_nodes: usize,
    /// Total volume (m^3).
    pub volume: f64,
    /// Volume enclosed by the surface (m^3).
    pub surface_volume: f64,
    /// Euler characteristic of the surface.
    pub euler_characteristic: i64,
    /// Bounding box minimum.
    pub bounds_min: [f64; 3],
    /// Bounding box maximum.
    pub bounds_max: [f64; 3],
    /// Shortest edge (m).
    pub edge_min: f64,
    /// Mean edge (m).
    pub edge_mean: f64,
    /// Longest edge (m).
    pub edge_max: f64,
    /// Smallest dihedral angle (degrees).
    pub min_dihedral_deg: f64,
    /// Largest dihedral angle (degrees).
    pub max_dihedral_deg: f64,
    /// Largest aspect ratio (1 = regular).
    pub max_aspect_ratio: f64,
    /// Mean aspect ratio.
    pub mean_aspect_ratio: f64,
    /// Tetrahedra with non-positive volume (0 for any mesh that passed validation).
    pub inverted: usize,
    /// Whether the reader flipped every tetrahedron's orientation.
    pub flipped_on_read: bool,
    /// Surface vertices where the surface is pinched (the triangles around the vertex
    /// form more than one cone: parts or a gap meeting at a point); 0 for a closed
    /// 2-manifold surface.
    pub pinched_vertices: usize,
    /// Per region tag, when the mesh has regions ([`TetMesh::regions`]); empty
    /// otherwise.
    pub regions: Vec<RegionStats>,
}

/// The statistics of one region of a mesh.
#[derive(Debug, Clone, Serialize)]
pub struct RegionStats {
    /// Region tag.
    pub tag: u32,
    /// Tetrahedra of the region.
    pub tets: usize,
    /// Its volume (m^3).
    pub volume: f64,
    /// Its surface triangles (its outer boundary and its interfaces).
    pub surface_triangles: usize,
    /// Interface triangles it shares with other regions.
    pub interface_triangles: usize,
    /// Whether its surface is a closed 2-manifold (its tets form a valid mesh of
    /// their own); `Some(reason)` when not.
    pub not_manifold: Option<String>,
    /// Smallest dihedral angle of its tets (degrees).
    pub min_dihedral_deg: f64,
    /// Largest aspect ratio of its tets.
    pub max_aspect_ratio: f64,
}

/// The surface vertices whose link in the surface (the edges opposite them in their
/// triangles) is more than one cycle.
pub fn pinched_vertices(m: &TetMesh) -> usize {
    let mut link: std::collections::HashMap<u32, Vec<[u32; 2]>> = std::collections::HashMap::new();
    for f in &m.surface {
        for k in 0..3 {
            link.entry(f[k])
                .or_default()
                .push([f[(k + 1) % 3], f[(k + 2) % 3]]);
        }
    }
    link.values()
        .filter(|edges| {
            // A cycle through every link vertex: walk from one edge's end.
            let mut next: std::collections::HashMap<u32, u32> = std::collections::HashMap::new();
            for &[a, b] in edges.iter() {
                next.insert(a, b);
            }
            let start = edges[0][0];
            let (mut v, mut steps) = (start, 0usize);
            while let Some(&w) = next.get(&v) {
                v = w;
                steps += 1;
                if v == start || steps > edges.len() {
                    break;
                }
            }
            steps != edges.len()
        })
        .count()
}

/// The per-region statistics of a mesh with regions.
pub fn region_stats(m: &TetMesh) -> Vec<RegionStats> {
    if !m.has_regions() {
        return Vec::new();
    }
    let iface = m.interfaces();
    m.region_counts()
        .into_iter()
        .map(|(tag, tets)| {
            let (mut vol, mut dmin, mut amax) = (0.0, 180.0f64, 0.0f64);
            for (t, _) in m.tets.iter().zip(&m.regions).filter(|(_, &r)| r == tag) {
                let p = t.map(|v| m.nodes[v as usize]);
                vol += tet_volume(&p[0], &p[1], &p[2], &p[3]);
                dmin = dmin.min(dihedral_angles(&p).into_iter().fold(180.0, f64::min));
                amax = amax.max(aspect_ratio(&p));
            }
            let sub = m.region_mesh(tag);
            RegionStats {
                tag,
                tets,
                volume: vol,
                surface_triangles: sub.as_ref().map_or(0, |s| s.surface.len()),
                interface_triangles: iface.iter().filter(|(_, r)| r.contains(&tag)).count(),
                not_manifold: match sub {
                    Err(e) => Some(e.to_string()),
                    Ok(r) => match pinched_vertices(&r) {
                        0 => None,
                        k => Some(format!("its surface is pinched at {k} vertices")),
                    },
                },
                min_dihedral_deg: dmin,
                max_aspect_ratio: amax,
            }
        })
        .collect()
}

/// Computes [`MeshStats`].
pub fn stats(m: &TetMesh) -> MeshStats {
    let (mut emin, mut emax, mut esum) = (f64::INFINITY, 0.0f64, 0.0);
    for [a, b] in &m.edges {
        let l = (m.nodes[*a as usize] - m.nodes[*b as usize]).norm();
        emin = emin.min(l);
        emax = emax.max(l);
        esum += l;
    }
    let (mut dmin, mut dmax, mut amax, mut asum, mut inverted) = (180.0f64, 0.0f64, 0.0f64, 0.0, 0);
    for t in &m.tets {
        let p = t.map(|v| m.nodes[v as usize]);
        let vol = tet_volume(&p[0], &p[1], &p[2], &p[3]);
        if vol <= 0.0 {
            inverted += 1;
        }
        for ang in dihedral_angles(&p) {
            dmin = dmin.min(ang);
            dmax = dmax.max(ang);
        }
        let ar = aspect_ratio(&p);
        amax = amax.max(ar);
        asum += ar;
    }
    let (lo, hi) = m.bounds();
    MeshStats {
        nodes: m.nodes.len(),
        tets: m.tets.len(),
        edges: m.edges.len(),
        surface_triangles: m.surface.len(),
        surface_nodes: m.surface_nodes.len(),
        volume: m.volume(),
        surface_volume: m.surface_volume(),
        euler_characteristic: m.surface_euler_characteristic(),
        bounds_min: [lo.x, lo.y, lo.z],
        bounds_max: [hi.x, hi.y, hi.z],
        edge_min: emin,
        edge_mean: esum / m.edges.len().max(1) as f64,
        edge_max: emax,
        min_dihedral_deg: dmin,
        max_dihedral_deg: dmax,
        max_aspect_ratio: amax,
        mean_aspect_ratio: asum / m.tets.len().max(1) as f64,
        inverted,
        flipped_on_read: m.flipped_on_read,
        pinched_vertices: pinched_vertices(m),
        regions: region_stats(m),
    }
}

/// Shape quality `6 sqrt(2) V / l_rms^3` of the tetrahedron `p` (signed volume `V`,
/// root-mean-square edge `l_rms`): 1 for a regular tetrahedron, 0.66 for a Kuhn
/// tetrahedron, 0 when flat, negative when inverted.
pub fn shape_quality(p: &[crate::mesh::Vec3; 4]) -> f64 {
    let v = tet_volume(&p[0], &p[1], &p[2], &p[3]);
    let mut l2 = 0.0;
    for a in 0..4 {
        for b in a + 1..4 {
            l2 += (p[a] - p[b]).norm_squared();
        }
    }
    let l_rms = (l2 / 6.0).sqrt();
    6.0 * 2f64.sqrt() * v / (l_rms * l_rms * l_rms)
}

/// Aspect ratio `l_max / (2 sqrt(6) r_in)` of the tetrahedron `p`, with the inradius
/// `r_in = 3 |V| / (sum of face areas)`: 1 for a regular tetrahedron, infinite when flat.
pub fn aspect_ratio(p: &[crate::mesh::Vec3; 4]) -> f64 {
    let vol = tet_volume(&p[0], &p[1], &p[2], &p[3]).abs();
    let mut area = 0.0;
    for f in [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]] {
        area += (p[f[1]] - p[f[0]]).cross(&(p[f[2]] - p[f[0]])).norm() / 2.0;
    }
    let mut lmax = 0.0f64;
    for i in 0..4 {
        for j in i + 1..4 {
            lmax = lmax.max((p[i] - p[j]).norm());
        }
    }
    lmax / (2.0 * 6f64.sqrt() * 3.0 * vol / area)
}

/// The six dihedral angles (degrees) of the tetrahedron `p`.
pub fn dihedral_angles(p: &[crate::mesh::Vec3; 4]) -> [f64; 6] {
    let faces = [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]];
    let mut normals = [nalgebra::Vector3::zeros(); 4];
    for (k, f) in faces.iter().enumerate() {
        normals[k] = (p[f[1]] - p[f[0]]).cross(&(p[f[2]] - p[f[0]])).normalize();
    }
    let mut out = [0.0; 6];
    let mut e = 0;
    for i in 0..4 {
        for j in i + 1..4 {
            out[e] = (-normals[i].dot(&normals[j]))
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees();
            e += 1;
        }
    }
    out
}

/// Tetrahedra per smallest dihedral angle, in bins of 10 degrees (`[0, 10)`, ...,
/// `[60, 70]`; a regular tetrahedron's 70.53 falls in the last).
pub fn min_dihedral_histogram(m: &TetMesh) -> Vec<usize> {
    let mut h = vec![0usize; 7];
    for t in &m.tets {
        let a = dihedral_angles(&t.map(|v| m.nodes[v as usize]));
        let min = a.iter().fold(180.0f64, |x, &y| x.min(y));
        h[((min / 10.0) as usize).min(6)] += 1;
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Vec3;

    #[test]
    fn regular_tet_quality() {
        let s = 1.0 / 2f64.sqrt();
        let nodes = vec![
            Vec3::new(1., 0., -s),
            Vec3::new(-1., 0., -s),
            Vec3::new(0., 1., s),
            Vec3::new(0., -1., s),
        ];
        let mut t = [0, 1, 2, 3];
        let p = t.map(|v| nodes[v as usize]);
        if tet_volume(&p[0], &p[1], &p[2], &p[3]) < 0.0 {
            t.swap(2, 3);
        }
        let m = TetMesh::new(nodes, vec![t], "regular").unwrap();
        let st = stats(&m);
        assert!(
            (st.min_dihedral_deg - 70.528779).abs() < 1e-4,
            "{}",
            st.min_dihedral_deg
        );
        assert!(
            (st.max_aspect_ratio - 1.0).abs() < 1e-9,
            "{}",
            st.max_aspect_ratio
        );
    }
}
