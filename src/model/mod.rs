//! The simulation model: a [`TetMesh`] plus everything the step needs that does not
//! change while it runs (rest lengths and vectors, rest volumes, masses, fixed
//! nodes), and the [`State`] that does (positions and velocities).
//!
//! Layout: struct-of-arrays. Each per-node quantity (position, velocity, mass,
//! inverse mass) is its own contiguous array, and so is each per-spring and
//! per-tetrahedron quantity, so the hot loops stream through exactly the data they
//! use. Springs are the mesh's sorted unique edges and nodes keep the mesh's
//! numbering (grid order for generated meshes), so the gathers of one spring pass
//! walk memory nearly in order.

use crate::mesh::{tet_volume, TetMesh, Vec3};
use serde::{Deserialize, Serialize};

/// Index of a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct NodeId(pub u32);
/// Index of a spring (a mesh edge).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct SpringId(pub u32);
/// Index of a tetrahedron.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct TetId(pub u32);

/// How node masses are set.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum MassSpec {
    /// Lumped from density (kg/m^3): `m_i = sum over tets containing i of rho V0 / 4`.
    Density(f64),
    /// The same mass (kg) on every node (the seed uses 1 g).
    PerNode(f64),
}

/// Which nodes are fixed (inverse mass 0: they never move).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum FixedSelector {
    /// Explicit 0-based node ids.
    Ids(Vec<u32>),
    /// Nodes inside an axis-aligned box (bounds inclusive).
    Box {
        /// Minimum corner (m).
        min: [f64; 3],
        /// Maximum corner (m).
        max: [f64; 3],
    },
    /// Nodes within `tolerance` of a plane, or behind it (`n . (x - point) <= tolerance`).
    Plane {
        /// A point on the plane (m).
        point: [f64; 3],
        /// The plane's normal, pointing into the free side.
        normal: [f64; 3],
        /// Distance (m) in front of the plane still counted as on it.
        #[serde(default)]
        tolerance: f64,
    },
}

impl FixedSelector {
    /// Marks the selected nodes in `fixed`. Fails with a message when an id is out of
    /// range or a plane's normal is zero.
    pub fn apply(&self, nodes: &[Vec3], fixed: &mut [bool]) -> Result<usize, String> {
        let mut count = 0;
        match self {
            FixedSelector::Ids(ids) => {
                for &i in ids {
                    let slot = fixed.get_mut(i as usize).ok_or_else(|| {
                        format!(
                            "fixed node id {i} is out of range (the mesh has {} nodes)",
                            nodes.len()
                        )
                    })?;
                    *slot = true;
                    count += 1;
                }
            }
            FixedSelector::Box { min, max } => {
                for (p, f) in nodes.iter().zip(fixed.iter_mut()) {
                    if (0..3).all(|a| p[a] >= min[a] && p[a] <= max[a]) {
                        *f = true;
                        count += 1;
                    }
                }
            }
            FixedSelector::Plane {
                point,
                normal,
                tolerance,
            } => {
                let n = Vec3::from(*normal);
                if n.norm().is_nan() || n.norm() <= 0.0 {
                    return Err("fixed plane has a zero normal".into());
                }
                let n = n.normalize();
                let o = Vec3::from(*point);
                for (p, f) in nodes.iter().zip(fixed.iter_mut()) {
                    if n.dot(&(p - o)) <= *tolerance {
                        *f = true;
                        count += 1;
                    }
                }
            }
        }
        Ok(count)
    }
}

/// Per-spring data (one entry per mesh edge), struct-of-arrays.
#[derive(Debug, Clone, Default)]
pub struct Springs {
    /// End nodes `[i, j]`.
    pub ends: Vec<[u32; 2]>,
    /// Rest length `L0` (m).
    pub rest_length: Vec<f64>,
    /// Rest vector `x'_i - x'_j` (m).
    pub rest_vector: Vec<Vec3>,
    /// Unit rest direction `(x'_i - x'_j) / L0`, for the bending constraint.
    pub rest_dir: Vec<Vec3>,
    /// Stiffness multiplier of this spring (1 for a uniform material; set by
    /// calibration from Young's modulus otherwise).
    pub stiffness_scale: Vec<f64>,
    /// `1 / (w_i deg_i + w_j deg_j)` (kg), with `deg` the number of springs at a node:
    /// divided by the substep it caps the damping coefficient so that the explicit
    /// damping of every node stays stable (see [`crate::sim::forces`]).
    pub damping_cap: Vec<f64>,
    /// `[a, b]`: springs `0..a` join nodes below [`Springs::split_node`], `a..b`
    /// nodes from it on, `b..` one of each (see [`Springs::split_blocks`]). The
    /// default `[0, 0]` puts every spring in the last block.
    pub blocks: [usize; 2],
    /// The node index that splits the two halves.
    pub split_node: usize,
}

impl Springs {
    /// Orders the springs in three blocks: both ends below `nodes / 2`, both ends from
    /// it on, and the springs between the halves, each block in mesh order. The
    /// constraint sweeps then run the first two blocks side by side (they share no
    /// node; on one thread one after the other, with the same result) and the third
    /// after them. For meshes numbered along an axis (the generated ones, and most
    /// meshers' output) the third block is one layer of springs.
    pub fn split_blocks(&mut self, nodes: usize) {
        let h = (nodes / 2) as u32;
        let block = |&[i, j]: &[u32; 2]| match (i < h, j < h) {
            (true, true) => 0u8,
            (false, false) => 1,
            _ => 2,
        };
        let mut order: Vec<usize> = (0..self.ends.len()).collect();
        order.sort_by_key(|&k| block(&self.ends[k]));
        fn permute<T: Clone>(v: &mut Vec<T>, order: &[usize]) {
            if v.len() == order.len() {
                *v = order.iter().map(|&k| v[k].clone()).collect();
            }
        }
        permute(&mut self.ends, &order);
        permute(&mut self.rest_length, &order);
        permute(&mut self.rest_vector, &order);
        permute(&mut self.rest_dir, &order);
        permute(&mut self.stiffness_scale, &order);
        permute(&mut self.damping_cap, &order);
        let a = self.ends.iter().take_while(|e| block(e) == 0).count();
        let b = a + self.ends[a..].iter().take_while(|e| block(e) == 1).count();
        self.blocks = [a, b];
        self.split_node = h as usize;
    }
}

/// Per-tetrahedron data, struct-of-arrays.
#[derive(Debug, Clone, Default)]
pub struct Tets {
    /// Node indices, positively oriented.
    pub nodes: Vec<[u32; 4]>,
    /// Rest volume `V0` (m^3).
    pub rest_volume: Vec<f64>,
    /// Volume-spring multiplier of this tetrahedron (1 for a uniform `k3`; set from
    /// the bulk modulus by calibration otherwise).
    pub k3_scale: Vec<f64>,
    /// Young's modulus of this tetrahedron as a multiple of the material's (1 unless
    /// its region has a material of its own, `material.regions` of a scene). The FEM
    /// energies and the springs' calibration are scaled by it.
    pub stiffness: Vec<f64>,
    /// Poisson's ratio of this tetrahedron when its region has one of its own
    /// (`material.regions.N.poisson_ratio` of a scene); `None`: the material's.
    pub poisson_ratio: Vec<Option<f64>>,
}

/// The time-invariant part of a simulation.
#[derive(Debug, Clone)]
pub struct Model {
    /// The mesh (its `nodes` are the rest positions `x'`).
    pub mesh: TetMesh,
    /// Node masses (kg), fixed nodes included.
    pub mass: Vec<f64>,
    /// Inverse masses; 0 for fixed nodes.
    pub inv_mass: Vec<f64>,
    /// Whether each node is fixed.
    pub fixed: Vec<bool>,
    /// Springs (the mesh's edges).
    pub springs: Springs,
    /// Tetrahedra (each one also a virtual body spring).
    pub tets: Tets,
    /// Sum of all node masses (kg).
    pub total_mass: f64,
}

/// Errors building a model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The mass specification is not a positive finite number.
    #[error("mass: {0} must be a positive finite number")]
    BadMass(f64),
    /// A fixed-node selector is invalid.
    #[error("fixed nodes: {0}")]
    BadFixed(String),
}

/// Node masses lumped from the density `rho(t)` of each tetrahedron `t`.
fn lumped(n: usize, tets: &[[u32; 4]], v0: &[f64], rho: impl Fn(usize) -> f64) -> Vec<f64> {
    let mut m = vec![0.0; n];
    for (k, (t, v)) in tets.iter().zip(v0).enumerate() {
        for &i in t {
            m[i as usize] += rho(k) * v / 4.0;
        }
    }
    m
}

fn inv_mass_of(m: &[f64], fixed: &[bool], i: u32) -> f64 {
    if fixed[i as usize] {
        0.0
    } else {
        1.0 / m[i as usize]
    }
}

impl Model {
    /// Builds a model from a mesh, a mass specification and fixed-node selectors.
    pub fn new(
        mesh: TetMesh,
        mass: MassSpec,
        fixed_by: &[FixedSelector],
    ) -> Result<Model, ModelError> {
        let n = mesh.nodes.len();
        let mut tets = Tets {
            nodes: mesh.tets.clone(),
            rest_volume: Vec::with_capacity(mesh.tets.len()),
            k3_scale: vec![1.0; mesh.tets.len()],
            stiffness: vec![1.0; mesh.tets.len()],
            poisson_ratio: vec![None; mesh.tets.len()],
        };
        for t in &mesh.tets {
            let p = t.map(|v| mesh.nodes[v as usize]);
            tets.rest_volume
                .push(tet_volume(&p[0], &p[1], &p[2], &p[3]));
        }
        let masses = match mass {
            MassSpec::Density(rho) | MassSpec::PerNode(rho) if !(rho.is_finite() && rho > 0.0) => {
                return Err(ModelError::BadMass(rho))
            }
            MassSpec::Density(rho) => lumped(n, &tets.nodes, &tets.rest_volume, |_| rho),
            MassSpec::PerNode(m) => vec![m; n],
        };
        let mut fixed = vec![false; n];
        for sel in fixed_by {
            sel.apply(&mesh.nodes, &mut fixed)
                .map_err(ModelError::BadFixed)?;
        }
        let mut springs = Springs::default();
        for &[i, j] in &mesh.edges {
            let d = mesh.nodes[i as usize] - mesh.nodes[j as usize];
            springs.ends.push([i, j]);
            springs.rest_length.push(d.norm());
            springs.rest_vector.push(d);
            springs.rest_dir.push(d / d.norm());
            springs.stiffness_scale.push(1.0);
        }
        springs.split_blocks(n);
        let mut model = Model {
            mesh,
            mass: Vec::new(),
            inv_mass: Vec::new(),
            fixed,
            springs,
            tets,
            total_mass: 0.0,
        };
        model.set_masses(masses);
        Ok(model)
    }

    /// Lumps the node masses from a density per tetrahedron (kg/m^3; a region's
    /// own density), as [`MassSpec::Density`] does from one:
    /// `m_i = sum over tets containing i of rho_t V0 / 4`. `Err` names the first
    /// density that is not a positive finite number.
    pub fn set_tet_densities(&mut self, rho: &[f64]) -> Result<(), ModelError> {
        if let Some(&r) = rho.iter().find(|r| !(r.is_finite() && **r > 0.0)) {
            return Err(ModelError::BadMass(r));
        }
        let m = lumped(
            self.mass.len(),
            &self.tets.nodes,
            &self.tets.rest_volume,
            |t| rho[t],
        );
        self.set_masses(m);
        Ok(())
    }

    /// Sets the node masses and what follows from them: inverse masses, the total,
    /// and each spring's damping cap.
    fn set_masses(&mut self, masses: Vec<f64>) {
        let n = masses.len();
        let fixed = &self.fixed;
        self.inv_mass = masses
            .iter()
            .zip(fixed)
            .map(|(m, &f)| if f { 0.0 } else { 1.0 / m })
            .collect();
        let springs = &mut self.springs;
        let mut degree = vec![0u32; n];
        for &[i, j] in &springs.ends {
            degree[i as usize] += 1;
            degree[j as usize] += 1;
        }
        springs.damping_cap = springs
            .ends
            .iter()
            .map(|&[i, j]| {
                let d = inv_mass_of(&masses, fixed, i) * degree[i as usize] as f64
                    + inv_mass_of(&masses, fixed, j) * degree[j as usize] as f64;
                if d > 0.0 {
                    1.0 / d
                } else {
                    f64::INFINITY
                }
            })
            .collect();
        self.total_mass = masses.iter().sum();
        self.mass = masses;
    }

    /// Number of nodes.
    pub fn node_count(&self) -> usize {
        self.mass.len()
    }

    /// A state at rest in the rest configuration.
    pub fn rest_state(&self) -> State {
        State {
            x: self.mesh.nodes.clone(),
            v: vec![Vec3::zeros(); self.node_count()],
            time: 0.0,
            steps: 0,
        }
    }
}

/// The time-varying part: positions and velocities, each its own array.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    /// Positions (m).
    pub x: Vec<Vec3>,
    /// Velocities (m/s).
    pub v: Vec<Vec3>,
    /// Simulated time (s).
    pub time: f64,
    /// Steps taken.
    pub steps: u64,
}

impl State {
    /// A 64-bit FNV-1a hash of every position and velocity bit pattern, for
    /// determinism tests and replay checks.
    pub fn hash(&self) -> u64 {
        let mut h: u64 = 0xcbf29ce484222325;
        for p in self.x.iter().chain(self.v.iter()) {
            for k in 0..3 {
                for b in p[k].to_bits().to_le_bytes() {
                    h ^= b as u64;
                    h = h.wrapping_mul(0x100000001b3);
                }
            }
        }
        h
    }

    /// Whether every coordinate of every position and velocity is finite.
    pub fn is_finite(&self) -> bool {
        self.x
            .iter()
            .chain(self.v.iter())
            .all(|p| p.iter().all(|c| c.is_finite()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generate::{box_grid, CellSplit};

    #[test]
    fn lumped_mass_sums_to_density_times_volume() {
        let mesh = box_grid(
            Vec3::zeros(),
            Vec3::new(0.02, 0.01, 0.01),
            [4, 2, 2],
            CellSplit::Six,
        )
        .unwrap();
        let m = Model::new(mesh, MassSpec::Density(1000.0), &[]).unwrap();
        assert!((m.total_mass - 1000.0 * 0.02 * 0.01 * 0.01).abs() < 1e-15);
    }

    #[test]
    fn fixed_plane_selects_bottom_layer() {
        let mesh = box_grid(
            Vec3::zeros(),
            Vec3::new(0.1, 0.05, 0.05),
            [20, 10, 10],
            CellSplit::Six,
        )
        .unwrap();
        let sel = FixedSelector::Plane {
            point: [0., 0., 0.],
            normal: [0., 0., 1.],
            tolerance: 1e-9,
        };
        let m = Model::new(mesh, MassSpec::Density(1000.0), &[sel]).unwrap();
        assert_eq!(m.fixed.iter().filter(|f| **f).count(), 231);
        assert!(m
            .inv_mass
            .iter()
            .zip(&m.fixed)
            .all(|(w, f)| (*w == 0.0) == *f));
    }

    #[test]
    fn bad_mass_and_ids_are_errors() {
        let mesh = box_grid(
            Vec3::zeros(),
            Vec3::new(1., 1., 1.),
            [1, 1, 1],
            CellSplit::Six,
        )
        .unwrap();
        assert!(matches!(
            Model::new(mesh.clone(), MassSpec::PerNode(0.0), &[]),
            Err(ModelError::BadMass(_))
        ));
        assert!(matches!(
            Model::new(mesh.clone(), MassSpec::Density(f64::NAN), &[]),
            Err(ModelError::BadMass(_))
        ));
        let e = Model::new(
            mesh,
            MassSpec::PerNode(1.0),
            &[FixedSelector::Ids(vec![99])],
        )
        .unwrap_err();
        assert!(e.to_string().contains("99"), "{e}");
    }
}
