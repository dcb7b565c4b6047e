//! A bounding-volume hierarchy over the surface triangles, refit every step from
//! the current positions and rebuilt now and then (when refitting has loosened it).
//!
//! Binary tree, built top-down by splitting at the median centroid along the
//! longest axis, leaves of up to [`LEAF_SIZE`] triangles. Nodes are stored parent
//! before child, so a refit is one reverse pass over the node array; a leaf keeps
//! the distinct corners of its triangles, so the refit reads each once (on a
//! triangulated grid a leaf's four triangles have about six corners, not twelve),
//! and the refit sums the boxes' areas as it goes (the rebuild heuristic's
//! measure).

use crate::mesh::Vec3;

/// Triangles per leaf.
pub const LEAF_SIZE: usize = 4;

/// An axis-aligned box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Minimum corner.
    pub min: Vec3,
    /// Maximum corner.
    pub max: Vec3,
}

impl Aabb {
    /// The empty box (grows to anything it is merged with).
    pub fn empty() -> Aabb {
        Aabb {
            min: Vec3::repeat(f64::INFINITY),
            max: Vec3::repeat(f64::NEG_INFINITY),
        }
    }
    /// Grows to contain `p` (a NaN coordinate leaves its axis as it was, as
    /// `f64::min` would).
    #[inline]
    pub fn grow(&mut self, p: &Vec3) {
        for a in 0..3 {
            // One `minsd` and one `maxsd` an axis (they keep the box's value when
            // `p[a]` is NaN); `f64::min` adds a NaN test to each.
            self.min[a] = if p[a] < self.min[a] {
                p[a]
            } else {
                self.min[a]
            };
            self.max[a] = if p[a] > self.max[a] {
                p[a]
            } else {
                self.max[a]
            };
        }
    }
    /// Grows to contain `o`.
    #[inline]
    pub fn merge(&mut self, o: &Aabb) {
        self.min = self.min.inf(&o.min);
        self.max = self.max.sup(&o.max);
    }
    /// Whether the two boxes overlap (touching counts).
    #[inline]
    pub fn intersects(&self, o: &Aabb) -> bool {
        (0..3).all(|a| self.min[a] <= o.max[a] && o.min[a] <= self.max[a])
    }
    /// Whether `p` is in the box (boundary included; never for a NaN coordinate).
    #[inline]
    pub fn contains(&self, p: &Vec3) -> bool {
        (0..3).all(|a| self.min[a] <= p[a] && p[a] <= self.max[a])
    }
    /// The box grown by `m` on every side.
    pub fn loosened(&self, m: f64) -> Aabb {
        Aabb {
            min: self.min - Vec3::repeat(m),
            max: self.max + Vec3::repeat(m),
        }
    }
    /// Surface area (for the rebuild heuristic).
    pub fn area(&self) -> f64 {
        let d = self.max - self.min;
        if d.iter().any(|c| *c < 0.0) {
            return 0.0;
        }
        2.0 * (d.x * d.y + d.y * d.z + d.z * d.x)
    }
}

#[derive(Debug, Clone, Copy)]
struct Node {
    aabb: Aabb,
    /// Leaf: range `[start, start + count)` into `order`; inner: `count == 0` and
    /// children at `start` and `start + 1`... stored as `left = start`, `right = right`.
    start: u32,
    count: u32,
    right: u32,
    /// Leaf: its triangles' distinct corners, `corners[first..first + corners]`.
    first: u32,
    corners: u32,
}

/// The surface BVH.
#[derive(Debug, Clone)]
pub struct Bvh {
    nodes: Vec<Node>,
    order: Vec<u32>,
    /// The leaves' corners (nodes of the mesh), leaf after leaf.
    corners: Vec<u32>,
    built_area: f64,
    /// The boxes' total area now (at the last build or refit).
    area: f64,
    stack: Vec<u32>,
}

fn tri_aabb(t: &[u32; 3], x: &[Vec3]) -> Aabb {
    let mut b = Aabb::empty();
    for &v in t {
        b.grow(&x[v as usize]);
    }
    b
}

impl Bvh {
    /// Builds the tree over `tris` at positions `x`.
    pub fn build(tris: &[[u32; 3]], x: &[Vec3]) -> Bvh {
        let mut bvh = Bvh {
            nodes: Vec::with_capacity(2 * tris.len() / LEAF_SIZE + 2),
            order: (0..tris.len() as u32).collect(),
            corners: Vec::with_capacity(3 * tris.len()),
            built_area: 0.0,
            area: 0.0,
            stack: Vec::with_capacity(64),
        };
        let centroids: Vec<Vec3> = tris
            .iter()
            .map(|t| (x[t[0] as usize] + x[t[1] as usize] + x[t[2] as usize]) / 3.0)
            .collect();
        if !tris.is_empty() {
            bvh.build_node(tris, x, &centroids, 0, tris.len());
        }
        bvh.area = bvh.nodes.iter().map(|n| n.aabb.area()).sum();
        bvh.built_area = bvh.area;
        bvh
    }

    fn build_node(
        &mut self,
        tris: &[[u32; 3]],
        x: &[Vec3],
        cen: &[Vec3],
        start: usize,
        end: usize,
    ) -> u32 {
        let id = self.nodes.len() as u32;
        let mut aabb = Aabb::empty();
        let mut cb = Aabb::empty();
        for &t in &self.order[start..end] {
            aabb.merge(&tri_aabb(&tris[t as usize], x));
            cb.grow(&cen[t as usize]);
        }
        self.nodes.push(Node {
            aabb,
            start: start as u32,
            count: (end - start) as u32,
            right: 0,
            first: 0,
            corners: 0,
        });
        if end - start <= LEAF_SIZE {
            let order = &self.order[start..end];
            let mut leaf: Vec<u32> = order.iter().flat_map(|&t| tris[t as usize]).collect();
            leaf.sort_unstable();
            leaf.dedup();
            let n = &mut self.nodes[id as usize];
            (n.first, n.corners) = (self.corners.len() as u32, leaf.len() as u32);
            self.corners.extend(leaf);
            return id;
        }
        let ext = cb.max - cb.min;
        let axis = if ext.x >= ext.y && ext.x >= ext.z {
            0
        } else if ext.y >= ext.z {
            1
        } else {
            2
        };
        let mid = (start + end) / 2;
        self.order[start..end].select_nth_unstable_by(mid - start, |&a, &b| {
            cen[a as usize][axis].total_cmp(&cen[b as usize][axis])
        });
        self.nodes[id as usize].count = 0;
        let left = self.build_node(tris, x, cen, start, mid);
        debug_assert_eq!(left, id + 1);
        let right = self.build_node(tris, x, cen, mid, end);
        self.nodes[id as usize].right = right;
        id
    }

    /// Recomputes every box from the current positions `x` (O(triangles)), the
    /// leaves' from their corners; the triangles are those the tree was built on.
    pub fn refit(&mut self, x: &[Vec3]) {
        let mut area = 0.0;
        for k in (0..self.nodes.len()).rev() {
            let n = self.nodes[k];
            let aabb = if n.count > 0 {
                let mut b = Aabb::empty();
                for &v in &self.corners[n.first as usize..(n.first + n.corners) as usize] {
                    b.grow(&x[v as usize]);
                }
                b
            } else {
                let mut b = self.nodes[k + 1].aabb;
                b.merge(&self.nodes[n.right as usize].aabb);
                b
            };
            area += aabb.area();
            self.nodes[k].aabb = aabb;
        }
        self.area = area;
    }

    /// Whether refitting has grown the boxes' total area past `factor` times its
    /// value at build time (the tree has gone loose and should be rebuilt).
    pub fn is_loose(&self, factor: f64) -> bool {
        self.area > factor * self.built_area
    }

    /// The root box (empty for an empty tree).
    pub fn root(&self) -> Aabb {
        self.nodes.first().map_or(Aabb::empty(), |n| n.aabb)
    }

    /// Calls `f` with every triangle index whose box (at positions `x`) overlaps `q`.
    pub fn query(&mut self, q: &Aabb, tris: &[[u32; 3]], x: &[Vec3], mut f: impl FnMut(u32)) {
        if self.nodes.is_empty() {
            return;
        }
        self.stack.clear();
        self.stack.push(0);
        while let Some(k) = self.stack.pop() {
            let n = self.nodes[k as usize];
            if !n.aabb.intersects(q) {
                continue;
            }
            if n.count > 0 {
                for &t in &self.order[n.start as usize..(n.start + n.count) as usize] {
                    if tri_aabb(&tris[t as usize], x).intersects(q) {
                        f(t);
                    }
                }
            } else {
                self.stack.push(n.right);
                self.stack.push(k + 1);
            }
        }
    }

    /// Checks the tree's invariants: every triangle in exactly one leaf, and every
    /// box containing its children (or its triangles). Used by tests.
    pub fn validate(&self, tris: &[[u32; 3]], x: &[Vec3]) -> Result<(), String> {
        let mut seen = vec![0u32; tris.len()];
        for (k, n) in self.nodes.iter().enumerate() {
            let contains =
                |b: &Aabb| (0..3).all(|a| n.aabb.min[a] <= b.min[a] && b.max[a] <= n.aabb.max[a]);
            if n.count > 0 {
                for &t in &self.order[n.start as usize..(n.start + n.count) as usize] {
                    seen[t as usize] += 1;
                    if !contains(&tri_aabb(&tris[t as usize], x)) {
                        return Err(format!("leaf {k} does not contain triangle {t}"));
                    }
                }
            } else if !contains(&self.nodes[k + 1].aabb)
                || !contains(&self.nodes[n.right as usize].aabb)
            {
                return Err(format!("node {k} does not contain its children"));
            }
        }
        match seen.iter().position(|&c| c != 1) {
            Some(t) => Err(format!("triangle {t} is in {} leaves", seen[t])),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generate::{blob, box_grid, CellSplit};

    #[test]
    fn query_finds_exactly_the_overlapping_triangles() {
        let m = box_grid(
            Vec3::zeros(),
            Vec3::new(1., 1., 0.5),
            [8, 8, 4],
            CellSplit::Six,
        )
        .unwrap();
        let mut bvh = Bvh::build(&m.surface, &m.nodes);
        bvh.validate(&m.surface, &m.nodes).unwrap();
        let q = Aabb {
            min: Vec3::new(0.3, 0.3, 0.4),
            max: Vec3::new(0.6, 0.5, 0.7),
        };
        let mut found = vec![];
        bvh.query(&q, &m.surface, &m.nodes, |t| found.push(t));
        found.sort();
        let brute: Vec<u32> = (0..m.surface.len() as u32)
            .filter(|&t| tri_aabb(&m.surface[t as usize], &m.nodes).intersects(&q))
            .collect();
        assert_eq!(found, brute);
        assert!(!found.is_empty());
    }

    #[test]
    fn refit_keeps_invariants_after_deformation() {
        let m = blob(5, Vec3::new(1., 0.8, 0.6), 0.1).unwrap();
        let mut bvh = Bvh::build(&m.surface, &m.nodes);
        let x: Vec<Vec3> = m
            .nodes
            .iter()
            .map(|p| p * 1.3 + Vec3::new(p.y.sin(), 0.0, p.x * 0.2))
            .collect();
        bvh.refit(&x);
        bvh.validate(&m.surface, &x).unwrap();
        assert!(bvh.is_loose(1.0));
        // The refit's boxes are the tight ones a build at these positions has (the
        // same tree: the positions of the build only set its split).
        let mut fresh = Bvh::build(&m.surface, &m.nodes);
        fresh.nodes.iter_mut().for_each(|n| n.aabb = Aabb::empty());
        fresh.refit(&x);
        let tight = |b: &Bvh| -> Vec<Aabb> {
            b.nodes
                .iter()
                .map(|n| {
                    if n.count == 0 {
                        return n.aabb;
                    }
                    let mut a = Aabb::empty();
                    for &t in &b.order[n.start as usize..(n.start + n.count) as usize] {
                        a.merge(&tri_aabb(&m.surface[t as usize], &x));
                    }
                    a
                })
                .collect()
        };
        let leaves: Vec<Aabb> = fresh.nodes.iter().map(|n| n.aabb).collect();
        assert_eq!(leaves, tight(&fresh));
        assert_eq!(fresh.area, bvh.area);
    }
}
