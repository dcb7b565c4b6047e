//! The volume term (MODEL.md 2.3): the seed's virtual body springs on the
//! tetrahedra, in either form.
//!
//! ## Virtual body springs (MODEL.md 2.3)
//! Per tetrahedron `V = (b - a) x (c - a) . (d - a) / 6`, `dV = V - V0`.
//! - `gradient` (default): energy `E = k3/2 dV^2`, `F_a = -k3 dV dV/dx_a` with
//!   `dV/dx_b = (c - a) x (d - a) / 6`, `dV/dx_c = (d - a) x (b - a) / 6`,
//!   `dV/dx_d = (b - a) x (c - a) / 6`, `dV/dx_a = -(sum of the other three)`. The
//!   energy is rotation and translation invariant, so linear and angular momentum are
//!   conserved. `k3` is in N/m^5.
//! - `seed_centroid`: `F_a = -k3 dV (x_a - c) / |x_a - c|` with `c` the centroid:
//!   magnitude `k3 |dV|` on each node, outward when compressed (the seed's
//!   `1 x 5 mm^3 = 5`). Its four forces do not sum to zero unless the node directions
//!   balance, so it injects momentum; `k3` is in N/m^3.

use super::Inputs;
use crate::mesh::Vec3;
use crate::model::Tets;
use serde::{Deserialize, Serialize};

/// Which form of the virtual body spring.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VolumeForm {
    /// Gradient of `k3/2 dV^2` (conserves momentum; default).
    Gradient,
    /// The seed's `k3 |dV|` along centroid-to-node (does not conserve momentum).
    SeedCentroid,
}

/// The volume (virtual body) spring.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VolumeSpring {
    /// Which form.
    pub form: VolumeForm,
    /// Coefficient (N/m^5 for `gradient`, N/m^3 for `seed_centroid`).
    pub k3: f64,
}

/// Gradient of the signed volume with respect to each corner.
#[inline(always)]
pub fn volume_gradient(p: &[Vec3; 4]) -> (f64, [Vec3; 4]) {
    // Multiplying by 1/6 rather than dividing by 6: nine divisions fewer per tet.
    const SIXTH: f64 = 1.0 / 6.0;
    let (e1, e2, e3) = (p[1] - p[0], p[2] - p[0], p[3] - p[0]);
    let g1 = e2.cross(&e3) * SIXTH;
    let g2 = e3.cross(&e1) * SIXTH;
    let g3 = e1.cross(&e2) * SIXTH;
    let vol = e1.dot(&g1);
    (vol, [-(g1 + g2 + g3), g1, g2, g3])
}

/// Accumulates the gradient-form volume forces `-k3 dV dV/dx` into `f`.
#[inline]
pub fn volume_gradient_pass(k3: f64, tets: &Tets, x: &[Vec3], f: &mut [Vec3]) {
    volume_gradient_range(k3, tets, 0..tets.nodes.len(), x, f)
}

/// [`volume_gradient_pass`] over the tetrahedra of `range` only.
#[inline]
pub fn volume_gradient_range(
    k3: f64,
    tets: &Tets,
    range: std::ops::Range<usize>,
    x: &[Vec3],
    f: &mut [Vec3],
) {
    let r = range;
    for ((t, &v0), &ks) in tets.nodes[r.clone()]
        .iter()
        .zip(&tets.rest_volume[r.clone()])
        .zip(&tets.k3_scale[r])
    {
        let p = [
            x[t[0] as usize],
            x[t[1] as usize],
            x[t[2] as usize],
            x[t[3] as usize],
        ];
        let (vol, g) = volume_gradient(&p);
        let s = -k3 * ks * (vol - v0);
        for k in 0..4 {
            f[t[k] as usize] += g[k] * s;
        }
    }
}

/// Accumulates the seed's centroid-form volume forces into `f`.
#[inline]
pub fn volume_centroid_pass(k3: f64, tets: &Tets, x: &[Vec3], f: &mut [Vec3]) {
    for ((t, &v0), &ks) in tets.nodes.iter().zip(&tets.rest_volume).zip(&tets.k3_scale) {
        let p = [
            x[t[0] as usize],
            x[t[1] as usize],
            x[t[2] as usize],
            x[t[3] as usize],
        ];
        let vol = crate::mesh::tet_volume(&p[0], &p[1], &p[2], &p[3]);
        let c = (p[0] + p[1] + p[2] + p[3]) / 4.0;
        let s = -k3 * ks * (vol - v0);
        for k in 0..4 {
            let r = p[k] - c;
            let l = r.norm();
            if l > 0.0 {
                f[t[k] as usize] += r * (s / l);
            }
        }
    }
}

/// The gradient-form volume term of a plan (the centroid form is not a sum over
/// independent tets in halves: it runs once over all of them, after the halves).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VolumeTerm {
    /// Coefficient (N/m^5).
    pub k3: f64,
}

impl VolumeTerm {
    /// Adds the volume forces of the tetrahedra of `range` into `f`.
    #[inline]
    pub fn apply(&self, inp: &Inputs, range: std::ops::Range<usize>, f: &mut [Vec3]) {
        volume_gradient_range(self.k3, &inp.model.tets, range, inp.x, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradient_volume_force_is_minus_energy_gradient() {
        let p = [
            Vec3::new(0.1, -0.2, 0.05),
            Vec3::new(1.2, 0.1, -0.1),
            Vec3::new(0.2, 0.9, 0.2),
            Vec3::new(-0.1, 0.3, 1.1),
        ];
        let tets = Tets {
            nodes: vec![[0, 1, 2, 3]],
            rest_volume: vec![0.1],
            k3_scale: vec![1.0],
            stiffness: vec![1.0],
            poisson_ratio: vec![None],
        };
        let k3 = 2.5;
        let mut f = vec![Vec3::zeros(); 4];
        volume_gradient_pass(k3, &tets, &p, &mut f);
        let energy = |q: &[Vec3]| {
            let v = crate::mesh::tet_volume(&q[0], &q[1], &q[2], &q[3]);
            0.5 * k3 * (v - 0.1) * (v - 0.1)
        };
        let h = 1e-6;
        for a in 0..4 {
            for c in 0..3 {
                let mut qp = p.to_vec();
                let mut qm = p.to_vec();
                qp[a][c] += h;
                qm[a][c] -= h;
                let g = (energy(&qp) - energy(&qm)) / (2.0 * h);
                assert!(
                    (f[a][c] + g).abs() < 1e-8,
                    "node {a} axis {c}: {} vs {}",
                    f[a][c],
                    -g
                );
            }
        }
        let sum: Vec3 = f.iter().sum();
        assert!(sum.norm() < 1e-14);
    }

    #[test]
    fn seed_centroid_volume_force_magnitude() {
        // The seed: k3 = 1, volume change -5 (compressed) gives 5 on each node, outward.
        let p = [
            Vec3::new(0., 0., 0.),
            Vec3::new(1., 0., 0.),
            Vec3::new(0., 1., 0.),
            Vec3::new(0., 0., 1.),
        ];
        let v = 1.0 / 6.0;
        let tets = Tets {
            nodes: vec![[0, 1, 2, 3]],
            rest_volume: vec![v + 5.0],
            k3_scale: vec![1.0],
            stiffness: vec![1.0],
            poisson_ratio: vec![None],
        };
        let mut f = vec![Vec3::zeros(); 4];
        volume_centroid_pass(1.0, &tets, &p, &mut f);
        let c = Vec3::repeat(0.25);
        for a in 0..4 {
            assert!((f[a].norm() - 5.0).abs() < 1e-12);
            assert!(f[a].dot(&(p[a] - c)) > 0.0, "outward when compressed");
        }
    }
}
