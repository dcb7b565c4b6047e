//! A label's boundary at sub-voxel accuracy: a smoothed indicator function.
//!
//! The label's voxels give the indicator `chi` (1 on a kept voxel, 0 elsewhere),
//! sampled at voxel centres. A separable Gaussian of `sigma` voxels along each image
//! axis smooths it into `phi_s = G_sigma * chi`, as CGAL's `Mesh_3` does with label
//! weights, and trilinear interpolation between voxel centres makes it a continuous
//! function of world position. The boundary is the isosurface `phi_s = iso`:
//!
//! - on a flat boundary, `phi_s = 1/2` lies exactly on the voxel faces, so `iso = 1/2`
//!   reproduces a flat label with no bias, and the staircase of a slanted one is
//!   averaged out over about `sigma` voxels;
//! - on a curved boundary the smoothing moves the `1/2` level inwards on convex parts
//!   (by about `sigma^2` times the mean curvature), and a part thinner than about
//!   `2 sigma` falls below `1/2` altogether. The mesher therefore chooses `iso` so that
//!   the mesh keeps the label's volume (one global level, no local repair that adds
//!   material) unless the user fixes it.
//!
//! # Consistent with the label
//!
//! Smoothing erases what is thinner than about `2 sigma`: a strand one voxel across
//! keeps about 0.15 at its centre, a sheet 0.38, and both fall below the level
//! wherever the target edge is (on the frog's tissue map at 1.5 mm, label 10, a face
//! of the label 16 voxels from the mesh). So by default ([`LevelSet::new`] with the
//! exempt flags) every voxel centre where the smoothed value is on the other side of
//! 1/2 from the label takes the label's own value, 1 inside or 0 outside, and the rest
//! keep the smoothed one: the field then agrees with the label at every voxel centre,
//! its 1/2 level runs between each centre of the label and each of the background,
//! and a strand one voxel across keeps its width (a crossing about 0.6 of a voxel
//! from its centre). Smooth parts of the boundary, where the two agree, are not
//! touched. The voxels of parts and gaps thinner than the target edge
//! ([`super::morphology`]) are exempt: the lattice cannot follow them, and forcing
//! them only makes slivers that the manifold repair then takes out.
//!
//! [`LevelSet::value`] returns `phi_s - iso`, positive inside. The grid is cropped to
//! the label's bounding box with a margin of the kernel's radius plus one voxel, so
//! `phi_s` is 0 everywhere outside it and the function is defined on all of space.

use super::LabelImage;
use crate::mesh::Vec3;
use nalgebra::Matrix3;

/// The smoothed indicator of a voxel mask, a continuous function of world position.
#[derive(Debug, Clone)]
pub struct LevelSet {
    /// Samples along i, j, k of the cropped grid.
    n: [usize; 3],
    /// Image voxel index of the cropped grid's sample (0, 0, 0).
    start: [i64; 3],
    /// Smoothed indicator at the voxel centres, index `i + n0 (j + n1 k)`.
    v: Vec<f32>,
    /// World position to fractional image index: `inv (p - origin)`.
    inv: Matrix3<f64>,
    origin: Vec3,
    /// The level taken as the boundary.
    pub iso: f64,
    /// The image voxel volume (m^3).
    voxel_volume: f64,
}

impl LevelSet {
    /// Smooths `mask` (one flag per voxel of `img`, index as `img.labels`) with a
    /// Gaussian of `sigma` voxels per image axis (0 on an axis leaves it unsmoothed,
    /// the trilinear interpolant alone). `iso` starts at 1/2.
    ///
    /// With `consistent`, the field then agrees with the label at every voxel centre
    /// but those the flags exempt (module docs, "Consistent with the label").
    pub fn new(
        img: &LabelImage,
        mask: &[bool],
        sigma: [f64; 3],
        consistent: Option<&[bool]>,
    ) -> LevelSet {
        let [nx, ny, _] = img.dims;
        let (lo, hi) = super::mask_bounds(mask, img.dims).unwrap_or(([0; 3], [0; 3]));
        let radius = sigma.map(|s| {
            if s > 0.0 {
                (3.0 * s).ceil() as usize
            } else {
                0
            }
        });
        let pad = radius.map(|r| r as i64 + 1);
        let start = [0, 1, 2].map(|c| lo[c] as i64 - pad[c]);
        let n = [0, 1, 2].map(|c| (hi[c] - lo[c] + 1) + 2 * pad[c] as usize);
        let mut v = vec![0f32; n[0] * n[1] * n[2]];
        for k in lo[2]..=hi[2] {
            for j in lo[1]..=hi[1] {
                for i in lo[0]..=hi[0] {
                    if mask[i + nx * (j + ny * k)] {
                        let g = [i, j, k].map(|x| x as i64);
                        let gi = [0, 1, 2].map(|c| (g[c] - start[c]) as usize);
                        v[gi[0] + n[0] * (gi[1] + n[1] * gi[2])] = 1.0;
                    }
                }
            }
        }
        for axis in 0..3 {
            if sigma[axis] > 0.0 {
                blur_axis(&mut v, n, axis, sigma[axis], radius[axis]);
            }
        }
        // Where the smoothed field puts a sample on the other side of 1/2 from the
        // label, the label's own 1 or 0 (samples beyond the image are background).
        if let Some(exempt) = consistent {
            let [mx, my, mz] = img.dims;
            for gk in 0..n[2] {
                for gj in 0..n[1] {
                    for gi in 0..n[0] {
                        let x = &mut v[gi + n[0] * (gj + n[1] * gk)];
                        let g = [
                            gi as i64 + start[0],
                            gj as i64 + start[1],
                            gk as i64 + start[2],
                        ];
                        let at = (0..3)
                            .all(|a| g[a] >= 0 && g[a] < [mx, my, mz][a] as i64)
                            .then(|| g[0] as usize + mx * (g[1] as usize + my * g[2] as usize));
                        if at.is_some_and(|i| exempt[i]) {
                            continue;
                        }
                        match (at.is_some_and(|i| mask[i]), *x > 0.5) {
                            (true, false) => *x = 1.0,
                            (false, true) => *x = 0.0,
                            _ => {}
                        }
                    }
                }
            }
        }
        let inv = img.linear.try_inverse().unwrap_or_else(Matrix3::identity);
        LevelSet {
            n,
            start,
            v,
            inv,
            origin: img.origin,
            iso: 0.5,
            voxel_volume: img.voxel_volume(),
        }
    }

    /// `phi_s(p) - iso` at world position `p` (m): positive inside.
    pub fn value(&self, p: &Vec3) -> f64 {
        self.smoothed(p) - self.iso
    }

    /// The smoothed indicator `phi_s(p)` in [0, 1].
    pub fn smoothed(&self, p: &Vec3) -> f64 {
        let q = self.inv * (p - self.origin);
        let g = [0, 1, 2].map(|c| q[c] - self.start[c] as f64);
        let f = g.map(f64::floor);
        let t = [0, 1, 2].map(|c| g[c] - f[c]);
        let b = f.map(|x| x as i64);
        let mut s = 0.0;
        for corner in 0..8usize {
            let d = [corner & 1, (corner >> 1) & 1, (corner >> 2) & 1];
            let idx = [0, 1, 2].map(|c| b[c] + d[c] as i64);
            if (0..3).any(|c| idx[c] < 0 || idx[c] >= self.n[c] as i64) {
                continue;
            }
            let w: f64 = (0..3)
                .map(|c| if d[c] == 1 { t[c] } else { 1.0 - t[c] })
                .product();
            let id = idx[0] as usize + self.n[0] * (idx[1] as usize + self.n[1] * idx[2] as usize);
            s += w * self.v[id] as f64;
        }
        s
    }

    /// The level whose superlevel set, counted on the voxel centres, holds `voxels`
    /// voxels: the volume-keeping `iso` of the sampled field (the mesher refines it on
    /// the mesh's own volume).
    pub fn iso_for_count(&self, voxels: usize) -> f64 {
        let mut vals: Vec<f32> = self.v.iter().copied().filter(|&x| x > 1e-4).collect();
        if voxels == 0 || vals.is_empty() {
            return 0.5;
        }
        let k = voxels.min(vals.len()) - 1;
        // The k-th largest value: the count above anything just below it is k + 1.
        let (_, kth, _) = vals.select_nth_unstable_by(k, |a, b| b.total_cmp(a));
        *kth as f64
    }

    /// Volume (m^3) of `phi_s > level`, counted on the voxel centres.
    pub fn sampled_volume(&self, level: f64) -> f64 {
        self.v.iter().filter(|&&x| x as f64 > level).count() as f64 * self.voxel_volume
    }

    /// The world-space bounding box of the cropped grid's samples.
    pub fn bounds(&self, img: &LabelImage) -> (Vec3, Vec3) {
        let mut lo = Vec3::repeat(f64::INFINITY);
        let mut hi = Vec3::repeat(f64::NEG_INFINITY);
        for corner in 0..8usize {
            let idx = [0, 1, 2].map(|c| {
                let e = (corner >> c) & 1;
                (self.start[c] + e as i64 * (self.n[c] as i64 - 1)) as f64
            });
            let p = img.world(idx[0], idx[1], idx[2]);
            lo = lo.inf(&p);
            hi = hi.sup(&p);
        }
        (lo, hi)
    }
}

/// Convolves `v` along `axis` with a normalised Gaussian of `sigma` samples,
/// truncated at `radius`; samples beyond the grid count as 0.
fn blur_axis(v: &mut [f32], n: [usize; 3], axis: usize, sigma: f64, radius: usize) {
    let w: Vec<f64> = (0..=radius)
        .map(|d| (-(d as f64).powi(2) / (2.0 * sigma * sigma)).exp())
        .collect();
    let norm = w[0] + 2.0 * w[1..].iter().sum::<f64>();
    let w: Vec<f32> = w.iter().map(|x| (x / norm) as f32).collect();
    let stride = [1, n[0], n[0] * n[1]][axis];
    let len = n[axis];
    let others: Vec<usize> = {
        let (a, b) = match axis {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        };
        let s = [1, n[0], n[0] * n[1]];
        let mut o = Vec::with_capacity(n[a] * n[b]);
        for y in 0..n[b] {
            for x in 0..n[a] {
                o.push(x * s[a] + y * s[b]);
            }
        }
        o
    };
    let mut line = vec![0f32; len];
    for base in others {
        for (i, l) in line.iter_mut().enumerate() {
            *l = v[base + i * stride];
        }
        for i in 0..len {
            let mut s = w[0] * line[i];
            for d in 1..=radius {
                if i >= d {
                    s += w[d] * line[i - d];
                }
                if i + d < len {
                    s += w[d] * line[i + d];
                }
            }
            v[base + i * stride] = s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn slab() -> (LabelImage, Vec<bool>) {
        // Label on i < 10 of a 20^3 image with 1 mm voxels.
        let n = 20;
        let mut labels = vec![0i64; n * n * n];
        for k in 0..n {
            for j in 0..n {
                for i in 0..10 {
                    labels[i + n * (j + n * k)] = 1;
                }
            }
        }
        let mask = labels.iter().map(|&l| l == 1).collect();
        (
            LabelImage {
                dims: [n; 3],
                labels,
                linear: Matrix3::identity() * 1e-3,
                origin: Vec3::zeros(),
                source: "slab".into(),
            },
            mask,
        )
    }

    /// A strand one voxel across: the smoothed field loses it (0.15 at its centre),
    /// the consistent one keeps it at about its width, and leaves it out where its
    /// voxels are exempt; the flat slab's boundary is the same in both.
    #[test]
    fn a_one_voxel_strand_is_kept_by_the_consistent_field_only() {
        let n = 20;
        let mut labels = vec![0i64; n * n * n];
        for i in 3..17 {
            labels[i + n * (10 + n * 10)] = 1;
        }
        let img = LabelImage {
            dims: [n; 3],
            labels,
            linear: Matrix3::identity() * 1e-3,
            origin: Vec3::zeros(),
            source: "strand".into(),
        };
        let mask: Vec<bool> = img.labels.iter().map(|&l| l == 1).collect();
        let none = vec![false; mask.len()];
        let smooth = LevelSet::new(&img, &mask, [1.0; 3], None);
        let consistent = LevelSet::new(&img, &mask, [1.0; 3], Some(&none));
        let exempt = LevelSet::new(&img, &mask, [1.0; 3], Some(&mask));
        let at = |ls: &LevelSet, y: f64| ls.value(&Vec3::new(10e-3, y * 1e-3, 10e-3));
        assert!(at(&smooth, 10.0) < -0.3, "{}", at(&smooth, 10.0));
        assert!(at(&exempt, 10.0) < -0.3);
        assert!(at(&consistent, 10.0) > 0.4);
        // Across the strand the level is crossed between 0.5 and 0.65 voxels out.
        let c = &consistent;
        assert!(
            at(c, 10.5) > 0.0 && at(c, 10.65) < 0.0,
            "{} {}",
            at(c, 10.5),
            at(c, 10.65)
        );
        assert!(at(c, 9.5) > 0.0 && at(c, 9.35) < 0.0);
        // The slab's smooth boundary is untouched.
        let (img, mask) = slab();
        let none = vec![false; mask.len()];
        let a = LevelSet::new(&img, &mask, [1.0; 3], None);
        let b = LevelSet::new(&img, &mask, [1.0; 3], Some(&none));
        for x in [8.0, 9.0, 9.5, 10.0, 11.0] {
            let p = Vec3::new(x * 1e-3, 10e-3, 10e-3);
            assert_eq!(a.value(&p), b.value(&p), "{x}");
        }
    }

    #[test]
    fn a_flat_boundary_lies_on_the_voxel_faces() {
        let (img, mask) = slab();
        let ls = LevelSet::new(&img, &mask, [1.0; 3], None);
        // The last label voxel's centre is at i = 9, its face at 9.5 (world 9.5 mm).
        let at = |x: f64| ls.value(&Vec3::new(x * 1e-3, 10e-3, 10e-3));
        assert!(at(9.5).abs() < 1e-6, "{}", at(9.5));
        assert!(at(9.0) > 0.1 && at(10.0) < -0.1);
        // Far outside the cropped grid the function is -iso.
        assert_eq!(ls.value(&Vec3::new(1.0, 1.0, 1.0)), -0.5);
        // The sampled volume at 1/2 is the label's but for the rounded edges and
        // corners where the slab meets the image's border.
        let v = ls.sampled_volume(0.5) / (10.0 * 400.0 * 1e-9) - 1.0;
        assert!(v < 0.0 && v > -0.1, "{v}");
        let iso = ls.iso_for_count(4000);
        assert!(iso > 0.3 && iso < 0.5, "{iso}");
        assert!((ls.sampled_volume(iso - 1e-6) / (4000.0 * 1e-9) - 1.0).abs() < 0.01);
    }
}
