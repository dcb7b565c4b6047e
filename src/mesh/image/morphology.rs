//! Parts of a label thinner than a length: the voxels a morphological opening by a
//! ball removes.
//!
//! The opening of the mask `M` by a ball of radius `r` is the union of all balls of
//! radius `r` inside `M`: erode (keep the voxels whose centre is farther than `r` from
//! every background centre), then dilate the result by `r`. What the opening removes
//! is thinner than `2 r` everywhere: spikes, sheets and strands a lattice of edge
//! `2 r` cannot resolve. It would also shave the corners of every staircase (no ball
//! reaches into a voxel corner), so the dilation here reaches one voxel further: a
//! voxel is thin when it lies more than `r` plus one voxel from every eroded centre. Both steps use the exact Euclidean distance transform of
//! Felzenszwalb and Huttenlocher (2012), separable along the axes with the voxel
//! spacing of each, so anisotropic voxels are measured in millimetres, not in voxels.
//! The work is done on the mask's bounding box with a margin of two voxels, whatever
//! `r`: the background beyond it counts as open space.
//!
//! A ball smaller than a voxel (`r` below every voxel edge) is not seen by distances
//! between voxel centres: every centre of the mask is at least a voxel from the
//! background, so the erosion keeps everything, and a strand one voxel across would
//! never be thin at a target edge of 1.5 voxels. There the ball's place is a voxel
//! corner: a ball of diameter `2 r` fits in a block of 2 voxels along each axis whose
//! edge is shorter than `2 r` (1 along the others), and the opening is the union of
//! the blocks inside the mask; a voxel is thin when no such block lies within one
//! voxel of it (the 26 neighbours: the staircase's corners stay, as above). Where
//! `2 r` is at most every voxel edge, nothing is thin: every part is a voxel across.

/// Squared distances (in the units of `spacing`) from every sample to the nearest
/// sample with `feature` set; `f64::INFINITY` where there is none.
pub fn distance_squared(feature: &[bool], n: [usize; 3], spacing: [f64; 3]) -> Vec<f64> {
    let mut d: Vec<f64> = feature
        .iter()
        .map(|&f| if f { 0.0 } else { f64::INFINITY })
        .collect();
    let stride = [1, n[0], n[0] * n[1]];
    let mut line = Vec::new();
    let mut out = Vec::new();
    let mut scratch = Scratch::default();
    for axis in 0..3 {
        let (a, b) = match axis {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        };
        for y in 0..n[b] {
            for x in 0..n[a] {
                let base = x * stride[a] + y * stride[b];
                line.clear();
                line.extend((0..n[axis]).map(|i| d[base + i * stride[axis]]));
                lower_envelope(&line, spacing[axis], &mut out, &mut scratch);
                for (i, v) in out.iter().enumerate() {
                    d[base + i * stride[axis]] = *v;
                }
            }
        }
    }
    d
}

#[derive(Default)]
struct Scratch {
    v: Vec<usize>,
    z: Vec<f64>,
}

/// One-dimensional transform: `out[q] = min_p (s (q - p))^2 + f[p]`, by the lower
/// envelope of the parabolas rooted at the finite samples.
fn lower_envelope(f: &[f64], s: f64, out: &mut Vec<f64>, w: &mut Scratch) {
    let n = f.len();
    out.clear();
    out.resize(n, f64::INFINITY);
    w.v.clear();
    w.z.clear();
    let x = |p: usize| p as f64 * s;
    for q in 0..n {
        if !f[q].is_finite() {
            continue;
        }
        loop {
            let Some(&p) = w.v.last() else {
                w.v.push(q);
                w.z.push(f64::NEG_INFINITY);
                break;
            };
            // Where the parabolas of p and q meet.
            let sx = ((f[q] + x(q) * x(q)) - (f[p] + x(p) * x(p))) / (2.0 * (x(q) - x(p)));
            if sx <= *w.z.last().unwrap_or(&f64::NEG_INFINITY) {
                w.v.pop();
                w.z.pop();
            } else {
                w.v.push(q);
                w.z.push(sx);
                break;
            }
        }
    }
    if w.v.is_empty() {
        return;
    }
    let mut k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        while k + 1 < w.v.len() && w.z[k + 1] < x(q) {
            k += 1;
        }
        let p = w.v[k];
        *o = (x(q) - x(p)).powi(2) + f[p];
    }
}

/// Thin parts of a mask and of its background.
#[derive(Debug, Clone)]
pub struct Thin {
    /// Voxels of the mask an opening by the ball removes (strands, sheets, spikes).
    pub parts: Vec<bool>,
    /// Voxels of the background the same opening of the background removes (gaps,
    /// cracks and cavities thinner than the ball): what a lattice of that size closes.
    pub gaps: Vec<bool>,
}

/// The thin parts and thin gaps of `mask` (image `dims`, x fastest) for a ball of
/// `radius` (same units as `spacing`). Background beyond the mask's bounding box
/// (plus the margin) is never thin.
pub fn thin_parts(mask: &[bool], dims: [usize; 3], spacing: [f64; 3], radius: f64) -> Thin {
    let mut thin = vec![false; mask.len()];
    let mut gaps = vec![false; mask.len()];
    let Some((lo, hi)) = super::mask_bounds(mask, dims) else {
        return Thin { parts: thin, gaps };
    };
    if radius.is_nan() || radius <= 0.0 {
        return Thin { parts: thin, gaps };
    }
    // Cropped grid with a margin of two voxels, image index = crop index + start. The
    // background beyond the crop is open space: its border layer seeds the
    // background's core.
    let margin = [2i64; 3];
    let start = [0, 1, 2].map(|c| lo[c] as i64 - margin[c]);
    let n = [0, 1, 2].map(|c| (hi[c] - lo[c] + 1) + 2 * margin[c] as usize);
    let at = |c: [usize; 3]| c[0] + n[0] * (c[1] + n[1] * c[2]);
    let mut m = vec![false; n[0] * n[1] * n[2]];
    for k in lo[2]..=hi[2] {
        for j in lo[1]..=hi[1] {
            for i in lo[0]..=hi[0] {
                if mask[i + dims[0] * (j + dims[1] * k)] {
                    let c = [i, j, k].map(|x| x as i64);
                    m[at([0, 1, 2].map(|a| (c[a] - start[a]) as usize))] = true;
                }
            }
        }
    }
    let r2 = radius * radius * (1.0 + 1e-9);
    // The dilation reaches one voxel further than the erosion, so that the corners of
    // a thick part's staircase (which no ball of radius r inside the voxels reaches)
    // stay: only what lies beyond a voxel of every ball inside the mask is thin.
    let s_max = spacing.iter().copied().fold(0.0f64, f64::max);
    let grow2 = (radius + s_max).powi(2) * (1.0 + 1e-9);
    let background: Vec<bool> = m.iter().map(|&x| !x).collect();
    // Opening of one side: voxels of `side` farther than r + one voxel from every
    // centre of `side` that is farther than r from the other side.
    let border = |c: usize| {
        let (i, j, k) = (c % n[0], (c / n[0]) % n[1], c / (n[0] * n[1]));
        i == 0 || j == 0 || k == 0 || i + 1 == n[0] || j + 1 == n[1] || k + 1 == n[2]
    };
    let open = |side: &[bool], other: &[bool], seed_border: bool| -> Vec<bool> {
        let to_other = distance_squared(other, n, spacing);
        let core: Vec<bool> = to_other
            .iter()
            .zip(side)
            .enumerate()
            .map(|(c, (&d, &x))| x && (d > r2 || (seed_border && border(c))))
            .collect();
        drop(to_other);
        let to_core = distance_squared(&core, n, spacing);
        to_core
            .iter()
            .zip(side)
            .map(|(&d, &x)| x && d > grow2)
            .collect()
    };
    // A ball smaller than every voxel: blocks of voxels in its place (module docs).
    let blocks = spacing.iter().all(|&s| radius < s);
    let b = spacing.map(|s| if 2.0 * radius > s { 2 } else { 1 });
    let open_blocks = |side: &[bool]| -> Vec<bool> {
        if b == [1, 1, 1] {
            return vec![false; side.len()];
        }
        let mut kept = vec![false; side.len()];
        for k in 0..=n[2] - b[2] {
            for j in 0..=n[1] - b[1] {
                for i in 0..=n[0] - b[0] {
                    let cells = (0..b[2]).flat_map(|dk| {
                        (0..b[1])
                            .flat_map(move |dj| (0..b[0]).map(move |di| [i + di, j + dj, k + dk]))
                    });
                    if cells.clone().all(|c| side[at(c)]) {
                        for c in cells {
                            kept[at(c)] = true;
                        }
                    }
                }
            }
        }
        let mut near = kept.clone();
        for k in 0..n[2] {
            for j in 0..n[1] {
                for i in 0..n[0] {
                    if !kept[at([i, j, k])] {
                        continue;
                    }
                    for dk in k.saturating_sub(1)..=(k + 1).min(n[2] - 1) {
                        for dj in j.saturating_sub(1)..=(j + 1).min(n[1] - 1) {
                            for di in i.saturating_sub(1)..=(i + 1).min(n[0] - 1) {
                                near[at([di, dj, dk])] = true;
                            }
                        }
                    }
                }
            }
        }
        side.iter().zip(&near).map(|(&x, &k)| x && !k).collect()
    };
    let (thin_fg, thin_bg) = if blocks {
        (open_blocks(&m), open_blocks(&background))
    } else {
        (open(&m, &background, false), open(&background, &m, true))
    };
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                let img = [i, j, k].map(|x| x as i64);
                let g = [0, 1, 2].map(|a| img[a] + start[a]);
                if (0..3).any(|a| g[a] < 0 || g[a] >= dims[a] as i64) {
                    continue;
                }
                let id = g[0] as usize + dims[0] * (g[1] as usize + dims[1] * g[2] as usize);
                let cid = at([i, j, k]);
                thin[id] = thin_fg[cid];
                gaps[id] = thin_bg[cid];
            }
        }
    }
    Thin { parts: thin, gaps }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distances_are_exact_on_anisotropic_spacing() {
        let n = [7, 5, 4];
        let mut f = vec![false; 140];
        f[3 + 7 * (2 + 5)] = true;
        let d = distance_squared(&f, n, [1.0, 2.0, 3.0]);
        for k in 0..4 {
            for j in 0..5 {
                for i in 0..7 {
                    let e = (i as f64 - 3.0).powi(2)
                        + (2.0 * (j as f64 - 2.0)).powi(2)
                        + (3.0 * (k as f64 - 1.0)).powi(2);
                    assert!((d[i + 7 * (j + 5 * k)] - e).abs() < 1e-9);
                }
            }
        }
        assert!(distance_squared(&[false; 8], [2, 2, 2], [1.0; 3])
            .iter()
            .all(|v| v.is_infinite()));
    }

    #[test]
    fn a_thin_spike_on_a_block_is_found() {
        // A 10^3 block with a 1 x 1 x 6 spike on top, 1 mm voxels, radius 1.5 mm.
        let dims = [20, 20, 24];
        let mut mask = vec![false; 20 * 20 * 24];
        let id = |i: usize, j: usize, k: usize| i + 20 * (j + 20 * k);
        for k in 2..12 {
            for j in 5..15 {
                for i in 5..15 {
                    mask[id(i, j, k)] = true;
                }
            }
        }
        for k in 12..18 {
            mask[id(9, 9, k)] = true;
        }
        let thin = thin_parts(&mask, dims, [1.0; 3], 1.5).parts;
        // The spike goes but for its root (within a voxel of the balls inside the
        // block); the block stays whole, its edges and corners too.
        for k in 14..18 {
            assert!(thin[id(9, 9, k)], "{k}");
        }
        let removed = thin.iter().filter(|&&t| t).count();
        assert!((4..=6).contains(&removed), "{removed}");
    }

    /// A ball smaller than a voxel (radius 0.75 of 1 mm voxels, a target edge of 1.5
    /// mm): a strand one voxel across is thin but for its root, a strand two voxels
    /// across is not, nor the block; a crack one voxel wide is a thin gap. With a
    /// radius of half a voxel nothing is thin.
    #[test]
    fn a_ball_smaller_than_a_voxel_finds_one_voxel_strands() {
        let dims = [24, 20, 20];
        let id = |i: usize, j: usize, k: usize| i + 24 * (j + 20 * k);
        let mut mask = vec![false; 24 * 20 * 20];
        for k in 2..12 {
            for j in 5..15 {
                for i in 3..13 {
                    mask[id(i, j, k)] = true;
                }
            }
        }
        // A crack one voxel wide, cut in from the side.
        for k in 2..12 {
            for i in 3..8 {
                mask[id(i, 9, k)] = false;
            }
        }
        for k in 12..18 {
            mask[id(5, 12, k)] = true;
            for (i, j) in [(10, 6), (11, 6), (10, 7), (11, 7)] {
                mask[id(i, j, k)] = true;
            }
        }
        let t = thin_parts(&mask, dims, [1.0; 3], 0.75);
        for k in 13..18 {
            assert!(t.parts[id(5, 12, k)], "{k}");
            assert!(!t.parts[id(10, 6, k)], "{k}");
        }
        assert_eq!(t.parts.iter().filter(|&&p| p).count(), 5);
        assert!(t.gaps[id(5, 9, 6)]);
        assert!(!t.gaps[id(1, 1, 1)] && !t.gaps[id(20, 10, 10)]);
        let half = thin_parts(&mask, dims, [1.0; 3], 0.5);
        assert!(!half.parts.iter().any(|&p| p) && !half.gaps.iter().any(|&g| g));
    }

    #[test]
    fn a_cavity_and_a_crack_are_thin_gaps() {
        // A 12^3 block with a one-voxel cavity inside and a one-voxel crack cut in from
        // one face between two 6-voxel halves; 1 mm voxels, radius 1.5 mm.
        let dims = [20, 20, 20];
        let id = |i: usize, j: usize, k: usize| i + 20 * (j + 20 * k);
        let mut mask = vec![false; 8000];
        for k in 4..16 {
            for j in 4..16 {
                for i in 4..16 {
                    mask[id(i, j, k)] = true;
                }
            }
        }
        mask[id(8, 8, 8)] = false;
        for k in 4..16 {
            for j in 4..10 {
                mask[id(10, j, k)] = false;
            }
        }
        let t = thin_parts(&mask, dims, [1.0; 3], 1.5);
        assert!(t.gaps[id(8, 8, 8)]);
        assert!(t.gaps[id(10, 9, 10)]);
        // Not the open background around the block.
        assert!(!t.gaps[id(1, 1, 1)] && !t.gaps[id(17, 10, 10)]);
        assert!(!t.gaps[id(10, 2, 10)]);
        assert!(!t.parts.iter().any(|&p| p));
    }
}
