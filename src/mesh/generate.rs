//! Mesh generators: a box grid of cubes split into tetrahedra, and a smooth,
//! organ-like blob (a cube grid mapped onto a ball and shaped into a bent ellipsoid).
//!
//! Nodes are numbered x fastest, then y, then z, so neighbours in space are close in
//! memory; edges come out sorted, which keeps the spring loop's gathers local.

use super::{check_nodes, check_tets, tet_volume, MeshError, TetMesh, Vec3};

/// How each cube of a grid is split into tetrahedra.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CellSplit {
    /// Five tetrahedra per cube (a central one and four corners), with the pattern
    /// mirrored on alternate cells so that faces conform.
    Five,
    /// Six tetrahedra per cube around the main diagonal (Kuhn / Freudenthal split).
    Six,
}

/// Tetrahedra of one cube whose corners are numbered by bits `x + 2y + 4z`.
pub(crate) fn cube_tets(split: CellSplit, odd: bool) -> Vec<[usize; 4]> {
    match split {
        CellSplit::Six => {
            // Paths 0 -> e_a -> e_a + e_b -> 7 for every permutation (a, b, c).
            let axes = [1usize, 2, 4];
            let perms = [
                [0, 1, 2],
                [0, 2, 1],
                [1, 0, 2],
                [1, 2, 0],
                [2, 0, 1],
                [2, 1, 0],
            ];
            perms
                .iter()
                .map(|p| [0, axes[p[0]], axes[p[0]] + axes[p[1]], 7])
                .collect()
        }
        CellSplit::Five => {
            if !odd {
                vec![
                    [1, 2, 4, 7],
                    [0, 1, 2, 4],
                    [3, 1, 2, 7],
                    [5, 1, 4, 7],
                    [6, 2, 4, 7],
                ]
            } else {
                vec![
                    [0, 3, 5, 6],
                    [1, 0, 3, 5],
                    [2, 0, 3, 6],
                    [4, 0, 5, 6],
                    [7, 3, 5, 6],
                ]
            }
        }
    }
}

/// Checks a grid of `n` cells against [`super::MAX_NODES`] and [`super::MAX_TETS`]
/// before anything is allocated; `source_name` names the call in the error.
fn check_grid(n: [usize; 3], split: CellSplit, source_name: &str) -> Result<(), MeshError> {
    let per_cell = match split {
        CellSplit::Five => 5,
        CellSplit::Six => 6,
    };
    let product = |extra: u64| {
        n.iter()
            .try_fold(1u64, |acc, &c| acc.checked_mul(c as u64 + extra))
            .unwrap_or(u64::MAX)
    };
    check_nodes(source_name, "the grid has a node count of", product(1))?;
    check_tets(
        source_name,
        "the grid has a tetrahedron count of",
        product(0).saturating_mul(per_cell),
    )
}

/// Node positions and tetrahedra of a grid of `n = [nx, ny, nz]` cells spanning
/// `[lo, hi]`, orientation fixed so every tetrahedron is positive.
fn grid(lo: Vec3, hi: Vec3, n: [usize; 3], split: CellSplit) -> (Vec<Vec3>, Vec<[u32; 4]>) {
    let [nx, ny, nz] = n;
    let id = |i: usize, j: usize, k: usize| (i + (nx + 1) * (j + (ny + 1) * k)) as u32;
    let mut nodes = Vec::with_capacity((nx + 1) * (ny + 1) * (nz + 1));
    for k in 0..=nz {
        for j in 0..=ny {
            for i in 0..=nx {
                let f = Vec3::new(
                    i as f64 / nx as f64,
                    j as f64 / ny as f64,
                    k as f64 / nz as f64,
                );
                nodes.push(lo + (hi - lo).component_mul(&f));
            }
        }
    }
    let mut tets = Vec::with_capacity(nx * ny * nz * 6);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let corner = |b: usize| id(i + (b & 1), j + ((b >> 1) & 1), k + ((b >> 2) & 1));
                for t in cube_tets(split, (i + j + k) % 2 == 1) {
                    let mut tet = t.map(corner);
                    let p = tet.map(|v| nodes[v as usize]);
                    if tet_volume(&p[0], &p[1], &p[2], &p[3]) < 0.0 {
                        tet.swap(2, 3);
                    }
                    tets.push(tet);
                }
            }
        }
    }
    (nodes, tets)
}

/// A box from `lo` to `hi` with `cells` cubes along each axis.
pub fn box_grid(
    lo: Vec3,
    hi: Vec3,
    cells: [usize; 3],
    split: CellSplit,
) -> Result<TetMesh, MeshError> {
    if cells.contains(&0) || (0..3).any(|a| hi[a].is_nan() || lo[a].is_nan() || hi[a] <= lo[a]) {
        return Err(MeshError::Empty {
            source_name: format!("box_grid({lo:?}, {hi:?}, {cells:?})"),
        });
    }
    check_grid(cells, split, &format!("box_grid(cells {cells:?})"))?;
    let (nodes, tets) = grid(lo, hi, cells, split);
    TetMesh::new(nodes, tets, "box_grid")
}

/// How far each node moves from the cube towards the ball in [`blob`] (1 would be the
/// ball itself).
pub const BLOB_ROUNDING: f64 = 0.8;

/// An organ-like blob centred at the origin: a grid of `cells^3` cubes on
/// `[-1, 1]^3`, each node moved along its ray from the centre [`BLOB_ROUNDING`] of the
/// way from the cube onto the unit ball (`q = p (0.2 + 0.8 |p|_inf / |p|_2)`), then
/// scaled to the semi-axes `radii` and bent: `z += bend * x^2 / radii.x`.
///
/// Mapping the cube all the way onto the ball flattens the tetrahedra of the eight
/// corner cells (minimum dihedral angle 1.5 degrees at 7 cells, aspect ratio 48, and
/// such slivers invert under load); at 0.8 the minimum dihedral angle is 16 degrees
/// and the largest aspect ratio 4.2 for unit radii (9.6 degrees and 6.3 at the seed
/// scene's 40 x 30 x 20 mm with bend 0.2), at the price of a slight rounding crease along the
/// cube's edges.
///
/// `cells = 7` gives 512 nodes and 2,058 tetrahedra, the size of the seed's model
/// (515 nodes, 2,032 tetrahedra).
pub fn blob(cells: usize, radii: Vec3, bend: f64) -> Result<TetMesh, MeshError> {
    if cells == 0 || radii.iter().any(|r| r.is_nan() || *r <= 0.0) || !bend.is_finite() {
        return Err(MeshError::Empty {
            source_name: format!("blob({cells}, {radii:?}, {bend})"),
        });
    }
    check_grid([cells; 3], CellSplit::Six, &format!("blob(cells {cells})"))?;
    let (nodes, tets) = grid(
        Vec3::repeat(-1.0),
        Vec3::repeat(1.0),
        [cells; 3],
        CellSplit::Six,
    );
    let nodes = nodes
        .into_iter()
        .map(|p| {
            let l2 = p.norm();
            let s = if l2 > 0.0 {
                1.0 - BLOB_ROUNDING + BLOB_ROUNDING * p.amax() / l2
            } else {
                1.0
            };
            let mut q = (p * s).component_mul(&radii);
            q.z += bend * q.x * q.x / radii.x;
            q
        })
        .collect();
    TetMesh::new(nodes, tets, "blob")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn common_scene_counts() {
        // The common scene of the performance issue: 20 x 10 x 10 cells, Kuhn split.
        let m = box_grid(
            Vec3::zeros(),
            Vec3::new(0.1, 0.05, 0.05),
            [20, 10, 10],
            CellSplit::Six,
        )
        .unwrap();
        assert_eq!(m.nodes.len(), 2541);
        assert_eq!(m.tets.len(), 12000);
        assert_eq!(m.edges.len(), 15540);
        assert!((m.volume() - 0.1 * 0.05 * 0.05).abs() < 1e-15);
    }

    #[test]
    fn five_split_conforms() {
        let m = box_grid(
            Vec3::zeros(),
            Vec3::new(3., 2., 2.),
            [3, 2, 2],
            CellSplit::Five,
        )
        .unwrap();
        assert_eq!(m.tets.len(), 60);
        assert!((m.volume() - 12.0).abs() < 1e-12);
        assert_eq!(m.surface_euler_characteristic(), 2);
        // A conforming surface has exactly two triangles per boundary square.
        assert_eq!(m.surface.len(), 2 * 2 * (3 * 2 + 3 * 2 + 2 * 2));
    }

    #[test]
    fn blob_is_seed_sized_and_valid() {
        let m = blob(7, Vec3::new(0.04, 0.03, 0.02), 0.2).unwrap();
        assert_eq!(m.nodes.len(), 512);
        assert_eq!(m.tets.len(), 2058);
        assert_eq!(m.surface_euler_characteristic(), 2);
        assert!((m.surface_volume() - m.volume()).abs() < 1e-12 * m.volume().abs().max(1.0));
        let q = crate::mesh::quality::stats(&m);
        assert!(
            q.min_dihedral_deg > 8.0 && q.max_aspect_ratio < 7.0,
            "{q:?}"
        );
    }
}
