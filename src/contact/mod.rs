//! Tool-tissue contact: rigid tools (parry shapes) against the deforming surface,
//! resolved as position constraints inside the step, and the force of the tissue on
//! each tool.
//!
//! ## Detection (once per substep, after the predicted positions)
//! 1. Each tool's box (parry's `compute_aabb` at its pose, loosened by `margin` and
//!    `max_push`) is tested against the box of the surface nodes. A tool far from
//!    the organ stops here: cost O(surface nodes) for the shared box, O(1) per tool.
//! 2. Otherwise the surface [`bvh::Bvh`] is refit (rebuilt when refitting has
//!    loosened it by 50 %) and queried: the candidate triangles, and their corners as
//!    candidate nodes.
//!
//! ## Response (every constraint iteration; MODEL.md section 3 style)
//! - **Node contacts**: a candidate node inside the tool is moved to its projection
//!   on the tool surface (`PointQuery::project_point`). With compliance `a` this is
//!   an XPBD constraint `C = -depth`, `dlambda = (depth - a~ lambda) / (w + a~)`,
//!   `a~ = a / h^2`, `dx = w dlambda n`; `a = 0` is a hard contact. A node pushed
//!   by an earlier sweep of the substep that is now clear of the tool gets that
//!   push back as far as it no longer needs it (`lambda` stays >= 0; see "Pushes
//!   taken back").
//! - **Triangle contacts**: a candidate triangle that the tool still penetrates
//!   (a needle tip or a box edge between nodes, a ball's curve next to the node it
//!   holds) is found with parry's `contact` query, unless its deepest point is a
//!   corner the node pass found inside (that node's contact already; see
//!   "Triangles next to a node in contact"). Its point `p = sum b_k x_k` is pushed
//!   out by the depth along the tool normal, the correction shared by the
//!   barycentric weights: `dx_k = w_k b_k dlambda n`,
//!   `dlambda = (depth - a~ lambda) / (sum w_l b_l^2 + a~)`, so that `p` moves by
//!   exactly the depth for `a = 0`. Which point: the triangle's point nearest the
//!   tool at the start of the substep (its *anchor*, found in the broad phase for
//!   every candidate within the tool's margin), while that material point is deeper
//!   in the tool than the slack; else the deepest point of the predicted triangle.
//!   See "Anchored triangle contacts".
//! - **The triangle pass's order.** The pass is Gauss-Seidel across groups and
//!   order-free within one: the triangles go from the tool outward, by their rest
//!   centroids' distance to the tool's origin, and the triangles at one distance (a
//!   mirror pair, a ring around a symmetric press) form a group whose pushes are
//!   solved together (`solve_group`: the group's contacts linearised at its start,
//!   `A dlambda = depth`, `dlambda >= 0`, by projected Gauss-Seidel on that small
//!   system to convergence), so no triangle of a group goes first. On a mesh with no
//!   such ties every group is one triangle and the pass is the plain Gauss-Seidel
//!   sweep. History: in index order a straight press on the mirror-symmetric
//!   five-tet block was pushed sideways by 0.47 % of the normal force (reversing
//!   the order flipped the sign); taking each group forward in one substep and
//!   backward in the next left 0.47 % at the recommended setting (0.00 % at 8
//!   substeps and 6 iterations); solved together, 0.000 %. Averaging the group's
//!   moves per node (Jacobi) also removed it but left the points inside, +8 % of
//!   force at 8 substeps; summing them (Jacobi without averaging) pushed shared
//!   corners twice, +6.9 % on the five-tet deep press.
//! - **Friction** (optional, node and triangle contacts): the contact point's
//!   displacement relative to the tool's surface point over the substep, tangential
//!   part `t`: if `|t| < mu_s d` (`d` the normal correction) it is cancelled (stick),
//!   otherwise reduced by `mu_k d` (slip). For a triangle contact the tangential
//!   correction of the point is shared among the corners like the normal one.
//! - Each correction is limited to `max_push` per iteration, so a tool teleported
//!   deep into the organ pushes the tissue out over several steps instead of in one
//!   explosive jump; such a step is counted in `deep_penetration_steps`.
//!
//! ## Triangles next to a node in contact
//! The triangle pass once skipped every triangle with a corner inside the tool.
//! Under a ball smaller than two cells (the 8 mm ball on the 5 mm common block) at
//! 0.5 to 1 mm deep, only the centre node touches; with its triangles skipped, the
//! ball could sink into the faces around it, nothing held the node at the ball's
//! apex, and at 2 substeps (h = 0.5 ms) the node slid and bounced on the ball: the
//! force varied by 25 to 34 % (standard deviation) from tick to tick, from 0.002 to
//! 0.083 N at 1 mm, and any compliance above zero settled it on the ball's side,
//! 30 % under the static reference. Pushing those faces too (as the static
//! reference and the implicit solve do, [`ContactWorld::tri_contacts`]) makes the
//! force steady (standard deviations of 0.07 and 0.11 %), 5.2 and 1.7 % under the
//! static linear reference (`tests/fem_contact.rs`). The six-tet block's deeper
//! presses, where several nodes touch, are unchanged. (The figures of that change;
//! those of today are in "Anchored triangle contacts".)
//!
//! ## Anchored triangle contacts
//! The constraints act on the predicted positions `x + h v + h^2 F / m`: at rest
//! against a tool, every substep the prediction carries the contact points into the
//! tool by `h^2 F / m` (about 20 um for the ball's light press at 2 substeps) and
//! the pass pushes them out. A node goes straight back to where it was (it moves
//! along the tool's normal), so the rest state is the static one. A triangle did
//! not: its deepest point on the predicted triangle, which the prediction has
//! tilted, is not the point that touches at rest, and the push with that point's
//! weights left the rest state a little off the static one, by an amount growing
//! as `h^2` (the ball 0.5 and 1 mm into the common block: 5.6 and 2.9 % under the
//! Neo-Hookean statics at 2 substeps, 0.2 to 0.3 % at 8). With the anchor, the
//! point that touched at the start of the substep is the one pushed back, and the
//! rest state no longer depends on `h` once every contact of it is anchored: at 4
//! and at 8 substeps the same 0.02132 and 0.05122 N (the statics 0.0213 and
//! 0.0512 N). At 2 substeps the press still settled low (0.5 mm 5.1 % and 1 mm 1.1 %
//! under the statics) until the node contacts gave back the pushes they no longer
//! needed (next section); now 2 substeps give the statics too. The deep presses at
//! 5 mm: +0.30 % on the Kuhn split, +2.2 % on the five-tet split
//! (`tests/fem_contact.rs`).
//!
//! ## Pushes taken back
//! Within a substep the sweeps are Gauss-Seidel: the node pass, then the triangle
//! pass, once per constraint iteration. Under the ball's light press the centre
//! node is not in contact at rest (the faces around it hold the ball, their anchors
//! at barycentric 0.79 towards it, and the node sits a few tens of um below the
//! ball), but the triangle pass's pushes move it too (it has most of their
//! weight), so it ends each substep off its own equilibrium, and at 2 substeps
//! the next prediction (`h^2 F / m`) carried it 32 um into the ball: the node pass
//! pushed it out, then the triangle pass pushed the faces out and took the node
//! 35 um clear, and the node's push, which the rest state does not need, stayed.
//! The rest state was then the fixed point of that sequence, not the static one:
//! 5.1 % under the Neo-Hookean statics at 0.5 mm (3 substeps, where the prediction
//! stops short of the ball, gave the statics). So the node pass keeps each node's accumulated
//! multiplier `lambda` (the push so far, over `w`) and, for a node it pushed that is
//! now outside the tool by `g`, applies the same XPBD update with `C = g`,
//! `dlambda = (-g - a~ lambda) / (w + a~)`, clamped so that `lambda >= 0`: the node
//! moves back towards the tool, at most by its own push and at most to the surface
//! (the complementarity `lambda >= 0, C >= 0, lambda C = 0` of a contact solver
//! with accumulated impulses). The next triangle sweep takes up the load. With the
//! recommended 2 iterations the press gives 0.02132 N at 0.5 mm and 0.05122 N at
//! 1 mm at 2 substeps, the statics' 0.02132 and 0.05122 N
//! (`tests/fem_contact.rs::a_light_press_is_steady`). The same taking back for the
//! triangle contacts changed nothing on these presses and is not done. The tool
//! force counts the taken-back motion with its sign, so it is the net push.
//!
//! ## Tool force
//! A correction `dx` of a node of mass `m` in a substep of length `h` is the effect
//! of the force `m dx / h^2` of the tool on the tissue; the tissue pushes back on the
//! tool with the opposite force. The tool's force and torque (about the tool frame's
//! origin) are the sums over its corrections, averaged over the substeps of a step.
//! At rest the tool force, the support reaction and gravity balance (tested).

pub mod bvh;
pub mod pose;
pub mod tool;

use crate::mesh::Vec3;
use bvh::{Aabb, Bvh};
use nalgebra::{Isometry3, Point3};
use parry3d_f64::query::PointQuery;
use parry3d_f64::shape::{SharedShape, Triangle};
use serde::Serialize;
pub use tool::{ContactParams, Friction, ShapeSpec};

/// What a tool reports after a step.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct ToolOutput {
    /// Force of the tissue on the tool (N), averaged over the step's substeps.
    pub force: [f64; 3],
    /// Torque of that force about the tool frame's origin (N m).
    pub torque: [f64; 3],
    /// Low-passed force (equals `force` without a filter).
    pub filtered_force: [f64; 3],
    /// Low-passed torque.
    pub filtered_torque: [f64; 3],
    /// Contact points active in the last substep (nodes and triangles).
    pub contact_points: usize,
    /// Deepest penetration of the tool into the undeformed surface (m).
    pub depth: f64,
}

/// Counters of a tool over a run.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct ToolCounters {
    /// Largest force magnitude seen (N).
    pub max_force: f64,
    /// Steps in which a node was deeper than the deep-penetration threshold.
    pub deep_penetration_steps: u64,
    /// Steps in which a correction was limited by `max_push`.
    pub limited_steps: u64,
}

/// What a tool's corrections did to the tissue in the current substep.
#[derive(Debug, Clone, Copy, Default)]
struct Reaction {
    /// Sum of `m dx` (kg m).
    impulse: Vec3,
    /// Sum of `(x - origin) x m dx` (kg m^2).
    angular: Vec3,
    /// Whether `max_push` limited a correction this step.
    limited: bool,
    /// Nodes held by the implicit solve in the current substep.
    held: usize,
}

impl Reaction {
    /// Moves a node by `dx` (limited to `max_push`) and records the reaction.
    #[inline]
    fn apply(&mut self, x: &mut Vec3, mut dx: Vec3, mass: f64, origin: &Vec3, max_push: f64) {
        let dn = dx.norm();
        if dn > max_push {
            dx *= max_push / dn;
            self.limited = true;
        }
        *x += dx;
        let imp = dx * mass;
        self.impulse += imp;
        self.angular += (*x - origin).cross(&imp);
    }
}

/// A node against a tool in the implicit solve ([`ContactWorld::node_contacts`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeContact {
    /// Index of the tool.
    pub tool: u32,
    /// The node.
    pub node: u32,
    /// Unit normal out of the tool.
    pub normal: Vec3,
    /// Motion along `normal` that takes the node to the tool's surface (m).
    pub depth: f64,
}

/// A triangle's point against a tool in the implicit solve
/// ([`ContactWorld::tri_contacts`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriContact {
    /// Index of the tool.
    pub tool: u32,
    /// The triangle's corners.
    pub nodes: [u32; 3],
    /// The deepest point's barycentric weights.
    pub weights: [f64; 3],
    /// Unit normal out of the tool.
    pub normal: Vec3,
    /// Penetration (m).
    pub depth: f64,
}

/// A tool in the contact world.
#[derive(Debug, Clone)]
pub struct Tool {
    /// Name (scene and topics).
    pub name: String,
    /// Parry shape in the tool frame.
    pub shape: SharedShape,
    /// Whether the shape is a triangle mesh (node contacts only).
    pub is_mesh: bool,
    /// Contact parameters.
    pub params: ContactParams,
    /// Whether the tool takes part in contact (false: retracted).
    pub active: bool,
    pose: Isometry3<f64>,
    pose_start: Isometry3<f64>,
    sub_pose: Isometry3<f64>,
    sub_prev: Isometry3<f64>,
    cand_nodes: Vec<u32>,
    node_lambda: Vec<f64>,
    cand_tris: Vec<u32>,
    /// Where each group of `cand_tris` at one distance from the tool starts, then
    /// their end (see [`ContactWorld::prepare`]).
    tri_groups: Vec<u32>,
    tri_lambda: Vec<f64>,
    /// Per candidate triangle, the barycentric weights of its point nearest the
    /// tool at the start of the substep, if within the tool's margin.
    tri_anchor: Vec<Option<[f64; 3]>>,
    reaction: Reaction,
    step_force: Vec3,
    step_torque: Vec3,
    contact_points: usize,
    deep: bool,
    /// The last step's output.
    pub output: ToolOutput,
    /// Counters over the run.
    pub counters: ToolCounters,
}

impl Tool {
    /// A tool at `pose`.
    pub fn new(
        name: impl Into<String>,
        shape: SharedShape,
        is_mesh: bool,
        params: ContactParams,
        pose: Isometry3<f64>,
    ) -> Tool {
        Tool {
            name: name.into(),
            shape,
            is_mesh,
            params,
            active: true,
            pose,
            pose_start: pose,
            sub_pose: pose,
            sub_prev: pose,
            cand_nodes: Vec::new(),
            node_lambda: Vec::new(),
            cand_tris: Vec::new(),
            tri_groups: Vec::new(),
            tri_lambda: Vec::new(),
            tri_anchor: Vec::new(),
            reaction: Reaction::default(),
            step_force: Vec3::zeros(),
            step_torque: Vec3::zeros(),
            contact_points: 0,
            deep: false,
            output: ToolOutput::default(),
            counters: ToolCounters::default(),
        }
    }

    /// The pose the tool reaches at the end of the current step.
    pub fn pose(&self) -> &Isometry3<f64> {
        &self.pose
    }

    /// Sets the target pose for the next step (already validated by
    /// [`pose::validate_pose`]); within the step the tool moves there linearly
    /// (slerp in rotation) over the substeps.
    pub fn set_pose(&mut self, pose: Isometry3<f64>) {
        self.pose = pose;
    }

    /// Puts the tool at `pose` with no motion in the next step.
    pub fn teleport(&mut self, pose: Isometry3<f64>) {
        self.pose = pose;
        self.pose_start = pose;
    }

    /// The tool's surface as triangles in its own frame, for viewers: a ball or a
    /// capsule tessellated 16 x 16, a cylinder or a cone with 24 sides, a box, a
    /// convex hull or a mesh tool as its own triangles. Empty for a shape parry does
    /// not tessellate (none that a scene can declare).
    pub fn surface_triangles(&self) -> Vec<[Vec3; 3]> {
        let s = &self.shape;
        let (v, t) = if let Some(b) = s.as_ball() {
            b.to_trimesh(16, 16)
        } else if let Some(c) = s.as_cuboid() {
            c.to_trimesh()
        } else if let Some(c) = s.as_capsule() {
            c.to_trimesh(16, 16)
        } else if let Some(c) = s.as_cylinder() {
            c.to_trimesh(24)
        } else if let Some(c) = s.as_cone() {
            c.to_trimesh(24)
        } else if let Some(c) = s.as_convex_polyhedron() {
            c.to_trimesh()
        } else if let Some(m) = s.as_trimesh() {
            (m.vertices().to_vec(), m.indices().to_vec())
        } else {
            return Vec::new();
        };
        t.iter().map(|f| f.map(|i| v[i as usize].coords)).collect()
    }

    /// Where the tool touches the surface at its current pose, for viewers (the
    /// contact points drawn; the loop's own contact handling does not use it): for
    /// each of the `surface` triangles within `tolerance` (m) of the tool or
    /// penetrating it, the triangle's point nearest the tool (deepest inside it).
    pub fn contact_points(
        &self,
        x: &[Vec3],
        surface: &[[u32; 3]],
        tolerance: f64,
        out: &mut Vec<Vec3>,
    ) {
        out.clear();
        if !self.active {
            return;
        }
        let a = self.aabb(&self.pose, tolerance);
        let identity = Isometry3::identity();
        for t in surface {
            let p = t.map(|n| x[n as usize]);
            let outside = (0..3)
                .any(|d| p.iter().all(|q| q[d] < a.min[d]) || p.iter().all(|q| q[d] > a.max[d]));
            if outside {
                continue;
            }
            let tri = Triangle::new(p[0].into(), p[1].into(), p[2].into());
            if let Ok(Some(c)) =
                parry3d_f64::query::contact(&self.pose, &*self.shape, &identity, &tri, tolerance)
            {
                out.push(c.point2.coords);
            }
        }
    }

    /// If `p` is inside the tool at `pose`, its projection on the tool's surface.
    /// (Parry reports `is_inside` for convex shapes from one non-solid projection; for
    /// a triangle mesh it does not, so the inside test is `contains_point`.)
    fn inside(&self, pose: &Isometry3<f64>, p: &Point3<f64>) -> Option<Point3<f64>> {
        let (point, inside) = self.projection(pose, p);
        inside.then_some(point)
    }

    /// `p`'s projection on the tool's surface at `pose`, and whether `p` is inside.
    fn projection(&self, pose: &Isometry3<f64>, p: &Point3<f64>) -> (Point3<f64>, bool) {
        let proj = self.shape.project_point(pose, p, false);
        let inside = if self.is_mesh {
            self.shape.contains_point(pose, p)
        } else {
            proj.is_inside
        };
        (proj.point, inside)
    }

    fn aabb(&self, pose: &Isometry3<f64>, extra: f64) -> Aabb {
        let a = self.shape.compute_aabb(pose);
        Aabb {
            min: a.mins.coords,
            max: a.maxs.coords,
        }
        .loosened(self.params.margin + extra)
    }
}

/// Relative difference of squared distances under which two triangles are at one
/// distance from a tool (one group of the triangle pass).
const TIE: f64 = 1e-9;

/// The tools and the surface acceleration structure.
#[derive(Debug, Clone)]
pub struct ContactWorld {
    /// The tools.
    pub tools: Vec<Tool>,
    tris: Vec<[u32; 3]>,
    surface_nodes: Vec<u32>,
    bvh: Bvh,
    stamp: Vec<u32>,
    stamp_id: u32,
    inside: Vec<u32>,
    inside_id: u32,
    /// Each surface triangle's centroid at rest (the triangle pass's order).
    rest_centroids: Vec<Vec3>,
    /// Per node, the sum of the moves of the triangle pass's current group and
    /// whether it has one (scratch, zero between groups).
    acc: Vec<(Vec3, bool)>,
    /// The nodes `acc` holds moves for.
    touched: Vec<u32>,
    /// The triangle pass's current group (scratch).
    group: Vec<TriPush>,
    /// The candidate triangles with their distance keys (scratch of the sort).
    keyed: Vec<(f64, u32)>,
    default_max_push: f64,
    deep_threshold: f64,
    /// Penetration below which a contact counts as satisfied (1e-9 of the mean edge),
    /// so that a node projected exactly onto the tool surface is not found violated
    /// again by round-off and the sweeps can stop early.
    slack: f64,
    /// BVH rebuilds so far.
    pub rebuilds: u64,
    /// Substeps in which no tool was near the organ (contact skipped).
    pub skipped_substeps: u64,
    /// Each tool's query box of the current substep (scratch, kept so that the broad
    /// phase allocates nothing).
    boxes: Vec<Option<Aabb>>,
}

impl ContactWorld {
    /// A contact world over `surface` triangles with rest positions `x0`.
    /// `mean_edge` sets the default `max_push` (half of it) and the deep-penetration
    /// threshold (a node more than one mean edge length inside a tool).
    pub fn new(
        tools: Vec<Tool>,
        surface: &[[u32; 3]],
        surface_nodes: &[u32],
        x0: &[Vec3],
        mean_edge: f64,
    ) -> ContactWorld {
        ContactWorld {
            tools,
            tris: surface.to_vec(),
            surface_nodes: surface_nodes.to_vec(),
            bvh: Bvh::build(surface, x0),
            stamp: vec![0; x0.len()],
            stamp_id: 0,
            inside: vec![0; x0.len()],
            inside_id: 0,
            rest_centroids: surface
                .iter()
                .map(|f| f.iter().map(|&v| x0[v as usize]).sum::<Vec3>() / 3.0)
                .collect(),
            acc: vec![(Vec3::zeros(), false); x0.len()],
            touched: Vec::new(),
            group: Vec::new(),
            keyed: Vec::new(),
            default_max_push: 0.5 * mean_edge,
            deep_threshold: mean_edge,
            slack: 1e-9 * mean_edge,
            rebuilds: 0,
            skipped_substeps: 0,
            boxes: Vec::new(),
        }
    }

    /// Whether any active tool's box overlaps the box of the nodes `x` (loosened by
    /// the tool's margin): the test the sleeping body uses to wake.
    pub fn any_tool_near(&self, x: &[Vec3]) -> bool {
        if !self.tools.iter().any(|t| t.active) {
            return false;
        }
        let b = self.surface_box(x);
        self.tools.iter().filter(|t| t.active).any(|t| {
            t.aabb(&t.pose, self.max_push(t)).intersects(&b)
                || t.aabb(&t.pose_start, self.max_push(t)).intersects(&b)
        })
    }

    fn max_push(&self, t: &Tool) -> f64 {
        t.params.max_push.unwrap_or(self.default_max_push)
    }

    fn surface_box(&self, x: &[Vec3]) -> Aabb {
        let mut b = Aabb::empty();
        for &v in &self.surface_nodes {
            b.grow(&x[v as usize]);
        }
        b
    }

    /// Starts a step: clears the per-step accumulators.
    pub fn begin_step(&mut self) {
        for t in &mut self.tools {
            t.step_force = Vec3::zeros();
            t.step_torque = Vec3::zeros();
            t.deep = false;
            t.reaction.limited = false;
            t.contact_points = 0;
        }
    }

    /// Broad phase for substep `s` of `n`: interpolates each tool's pose and collects
    /// candidate nodes and triangles from the predicted positions `x`.
    pub fn prepare(&mut self, x: &[Vec3], x_before: &[Vec3], inv_mass: &[f64], s: u32, n: u32) {
        for t in &mut self.tools {
            t.sub_prev = t.pose_start.lerp_slerp(&t.pose, s as f64 / n as f64);
            t.sub_pose = t.pose_start.lerp_slerp(&t.pose, (s + 1) as f64 / n as f64);
            t.cand_nodes.clear();
            t.cand_tris.clear();
            t.tri_groups.clear();
            t.reaction.impulse = Vec3::zeros();
            t.reaction.angular = Vec3::zeros();
        }
        if !self.tools.iter().any(|t| t.active) {
            self.skipped_substeps += 1;
            return;
        }
        let body = self.surface_box(x);
        let mut boxes = std::mem::take(&mut self.boxes);
        boxes.clear();
        boxes.extend(self.tools.iter().map(|t| {
            let b = t.aabb(&t.sub_pose, self.max_push(t));
            (t.active && b.intersects(&body)).then_some(b)
        }));
        if boxes.iter().all(Option::is_none) {
            self.boxes = boxes;
            self.skipped_substeps += 1;
            return;
        }
        if self.bvh.is_loose(1.5) {
            self.bvh = Bvh::build(&self.tris, x);
            self.rebuilds += 1;
        } else {
            self.bvh.refit(x);
        }
        for (t, b) in self.tools.iter_mut().zip(&boxes) {
            let Some(b) = *b else { continue };
            self.stamp_id = self.stamp_id.wrapping_add(1);
            if self.stamp_id == 0 {
                self.stamp.iter_mut().for_each(|s| *s = 0);
                self.stamp_id = 1;
            }
            let (tris, stamp, id) = (&self.tris, &mut self.stamp, self.stamp_id);
            let (cn, ct) = (&mut t.cand_nodes, &mut t.cand_tris);
            self.bvh.query(&b, tris, x, |tri| {
                ct.push(tri);
                for &v in &tris[tri as usize] {
                    if stamp[v as usize] != id && inv_mass[v as usize] > 0.0 {
                        stamp[v as usize] = id;
                        cn.push(v);
                    }
                }
            });
            // The triangle pass goes from the tool outward (the distance of each
            // triangle's rest centroid to the tool's origin), an order set by the
            // geometry, not by how the mesh was numbered; triangles at the same
            // distance form a group solved together (module docs, "The triangle
            // pass's order"). Rest centroids, not deformed ones: with the deformed
            // ones, two triangles at nearly one distance swapped places from
            // substep to substep and a held tool's force chattered by 15 % tick to
            // tick.
            let centre = t.sub_pose.translation.vector;
            let keyed = &mut self.keyed;
            keyed.clear();
            keyed.extend(ct.iter().map(|&tri| {
                (
                    (self.rest_centroids[tri as usize] - centre).norm_squared(),
                    tri,
                )
            }));
            keyed.sort_unstable_by(|p, q| p.0.total_cmp(&q.0).then(p.1.cmp(&q.1)));
            ct.clear();
            // (A tie of more than GROUP_SOLVE_MAX triangles is cut into groups of
            // that many, taken one after another.)
            let (mut first, mut start) = (0.0, 0);
            for (k, &(d, tri)) in keyed.iter().enumerate() {
                ct.push(tri);
                if k == 0 || d - first > TIE * first || k - start == GROUP_SOLVE_MAX {
                    t.tri_groups.push(k as u32);
                    (first, start) = (d, k);
                }
            }
            t.tri_groups.push(ct.len() as u32);
            t.node_lambda.clear();
            t.node_lambda.resize(t.cand_nodes.len(), 0.0);
            t.tri_lambda.clear();
            t.tri_lambda.resize(t.cand_tris.len(), 0.0);
            // Each candidate's anchor: its point nearest the tool at the start of
            // the substep (module docs, "Anchored triangle contacts").
            let prediction = t.params.margin.max(self.default_max_push);
            t.tri_anchor.clear();
            for &tri in &t.cand_tris {
                let f = self.tris[tri as usize];
                let c = f.map(|v| x_before[v as usize]);
                let anchor = if c.iter().all(|p| p.iter().all(|v| v.is_finite())) {
                    tri_gap(t, &c[0], &c[1], &c[2], prediction)
                        .map(|(_, _, on_tri, _)| barycentric(&c[0], &c[1], &c[2], &on_tri))
                } else {
                    None
                };
                t.tri_anchor.push(anchor);
            }
        }
        self.boxes = boxes;
    }

    /// One contact sweep; returns the number of contacts found violated.
    /// `x_before` are the positions at the start of the substep (for friction).
    pub fn project(
        &mut self,
        x: &mut [Vec3],
        x_before: &[Vec3],
        inv_mass: &[f64],
        mass: &[f64],
        h: f64,
    ) -> u32 {
        let mut violated = 0;
        for ti in 0..self.tools.len() {
            if self.tools[ti].cand_tris.is_empty() {
                continue;
            }
            self.inside_id = self.inside_id.wrapping_add(1);
            if self.inside_id == 0 {
                self.inside.iter_mut().for_each(|s| *s = 0);
                self.inside_id = 1;
            }
            let max_push = self.max_push(&self.tools[ti]);
            let deep_threshold = self.deep_threshold;
            let slack = self.slack;
            let t = &mut self.tools[ti];
            // Parry is only asked about points and triangles within the tool's box
            // (nothing outside it can be inside the tool): a diverging step's huge
            // or non-finite coordinates, before the quarantine restores them, make
            // its queries panic (a triangle-mesh tool's point projection does).
            let reach = t.aabb(&t.sub_pose, 0.0);
            let alpha = t.params.compliance / (h * h);
            let origin = t.sub_pose.translation.vector;
            let inv_sub = t.sub_pose.inverse();
            let mut points = 0;
            for (slot, &v) in t.cand_nodes.iter().enumerate() {
                let vi = v as usize;
                if !reach.contains(&x[vi]) {
                    continue;
                }
                let p = Point3::from(x[vi]);
                let (proj_point, inside) = t.projection(&t.sub_pose, &p);
                // From the node to its nearest point on the tool's surface.
                let delta = proj_point - p;
                let w = inv_mass[vi];
                if !inside {
                    // A node an earlier sweep of this substep pushed that has come
                    // clear of the tool (the triangles next to it took it further)
                    // is given back the push it no longer needs, at most back to
                    // the surface: the accumulated multiplier stays >= 0 (module
                    // docs, "Pushes taken back").
                    let held = t.node_lambda[slot];
                    if held <= 0.0 {
                        continue;
                    }
                    let gap = delta.norm();
                    if gap > slack {
                        let dl = ((-gap - alpha * held) / (w + alpha)).max(-held);
                        t.node_lambda[slot] += dl;
                        violated += 1;
                        let dx = delta * (-w * dl / gap);
                        t.reaction
                            .apply(&mut x[vi], dx, mass[vi], &origin, max_push);
                    }
                    continue;
                }
                self.inside[vi] = self.inside_id;
                let depth = delta.norm();
                if depth <= slack {
                    continue;
                }
                violated += 1;
                points += 1;
                if depth > deep_threshold {
                    t.deep = true;
                }
                let n = delta / depth;
                let dl = (depth - alpha * t.node_lambda[slot]) / (w + alpha);
                t.node_lambda[slot] += dl;
                let mut dx = n * (w * dl);
                if let Some(fr) = t.params.friction {
                    let d = dx.norm();
                    let q = proj_point.coords;
                    let tool_disp = q - t
                        .sub_prev
                        .transform_point(&inv_sub.transform_point(&proj_point))
                        .coords;
                    dx -= friction_correction(fr, (x[vi] + dx - x_before[vi]) - tool_disp, &n, d);
                }
                t.reaction
                    .apply(&mut x[vi], dx, mass[vi], &origin, max_push);
            }
            if !t.is_mesh {
                let (acc, touched, group) = (&mut self.acc, &mut self.touched, &mut self.group);
                for g in t.tri_groups.windows(2) {
                    // The group's triangles that the tool penetrates, from the
                    // positions at the group's start.
                    group.clear();
                    for slot in g[0] as usize..g[1] as usize {
                        let tri = t.cand_tris[slot];
                        let f = self.tris[tri as usize];
                        let Some([a, b, c]) = corners_within(x, f, &reach) else {
                            continue;
                        };
                        let anchored = t.tri_anchor[slot].and_then(|w| {
                            let p = a * w[0] + b * w[1] + c * w[2];
                            let q = t.inside(&t.sub_pose, &Point3::from(p))?;
                            let delta = q.coords - p;
                            let depth = delta.norm();
                            (depth > slack).then(|| (depth, delta / depth, w, q.coords))
                        });
                        let (depth, n, bary, on_tool) = match anchored {
                            Some(v) => v,
                            None => {
                                let Some((depth, n, on_tri, on_tool)) =
                                    tri_penetration(t, &a, &b, &c)
                                else {
                                    continue;
                                };
                                (depth, n, barycentric(&a, &b, &c, &on_tri), on_tool)
                            }
                        };
                        if depth <= slack {
                            continue;
                        }
                        // A deepest point at a corner the node pass found inside is
                        // that node's contact already; anywhere else on the triangle
                        // it is not (module docs, "Triangles next to a node in
                        // contact").
                        if (0..3).any(|k| {
                            bary[k] > 1.0 - 1e-9 && self.inside[f[k] as usize] == self.inside_id
                        }) {
                            continue;
                        }
                        let ws: f64 = (0..3)
                            .map(|k| inv_mass[f[k] as usize] * bary[k] * bary[k])
                            .sum();
                        if ws <= 0.0 {
                            continue;
                        }
                        violated += 1;
                        points += 1;
                        if depth > deep_threshold {
                            t.deep = true;
                        }
                        group.push(TriPush {
                            slot: slot as u32,
                            f,
                            bary,
                            n,
                            depth,
                            ws,
                            on_tool,
                            dl: 0.0,
                        });
                    }
                    if group.is_empty() {
                        continue;
                    }
                    solve_group(group, inv_mass, alpha, &t.tri_lambda);
                    for p in group.iter() {
                        let (f, bary, n, ws, dl) = (p.f, p.bary, p.n, p.ws, p.dl);
                        t.tri_lambda[p.slot as usize] += dl;
                        // Displacement of the contact point p = sum b_k x_k, then
                        // shared among the corners: dx_k = w_k b_k / ws * D, so p
                        // moves by D (alone in its group, exactly the depth).
                        let mut disp = n * (dl * ws);
                        if let Some(fr) = t.params.friction {
                            let d = disp.norm();
                            let p_now: Vec3 = (0..3).map(|k| x[f[k] as usize] * bary[k]).sum();
                            let p_before: Vec3 =
                                (0..3).map(|k| x_before[f[k] as usize] * bary[k]).sum();
                            let q = Point3::from(p.on_tool);
                            let tool_disp = q.coords
                                - t.sub_prev
                                    .transform_point(&inv_sub.transform_point(&q))
                                    .coords;
                            disp -= friction_correction(
                                fr,
                                (p_now + disp - p_before) - tool_disp,
                                &n,
                                d,
                            );
                        }
                        for k in 0..3 {
                            let vi = f[k] as usize;
                            let e = &mut acc[vi];
                            if !e.1 {
                                touched.push(vi as u32);
                                e.1 = true;
                            }
                            e.0 += disp * (inv_mass[vi] * bary[k] / ws);
                        }
                    }
                    for &v in touched.iter() {
                        let vi = v as usize;
                        let (dx, _) = std::mem::take(&mut acc[vi]);
                        t.reaction
                            .apply(&mut x[vi], dx, mass[vi], &origin, max_push);
                    }
                    touched.clear();
                }
            }
            t.contact_points = t.contact_points.max(points);
        }
        violated
    }

    /// The contact of point `p` with tool `t` at its substep pose, for the implicit
    /// solve: the unit normal out of the tool and the motion along it that takes `p`
    /// to the surface (positive inside, negative outside). A point outside counts
    /// only when it was `kept` (its normal of the last round, also used where `p`
    /// lies on the surface, where the projection gives no direction); else `None`.
    fn signed_contact(&self, t: &Tool, p: &Vec3, kept: Option<Vec3>) -> Option<(Vec3, f64)> {
        match signed_projection(t, p, self.slack) {
            Some((n, depth)) if depth > 0.0 || kept.is_some() => Some((n, depth)),
            Some(_) => None,
            None => kept.map(|n| (n, 0.0)),
        }
    }

    /// The frictionless node contacts of the implicit solve ([`crate::sim::implicit`]),
    /// at the substep's tool poses: every candidate node of [`ContactWorld::prepare`]
    /// inside a tool, and every node of `keep` (held in an earlier round, pushed by
    /// its tool) wherever it is now, each with the outward normal and the depth along
    /// it that takes the node to the tool's surface (negative for a kept node outside
    /// it). Written into `out`, in tool and candidate order.
    pub fn node_contacts(&self, x: &[Vec3], keep: &[NodeContact], out: &mut Vec<NodeContact>) {
        out.clear();
        for (ti, t) in self.tools.iter().enumerate() {
            if !t.active {
                continue;
            }
            // Parry only sees points within the tool's box, as in `project`.
            let reach = t.aabb(&t.sub_pose, 0.0);
            for &v in &t.cand_nodes {
                if !reach.contains(&x[v as usize]) {
                    continue;
                }
                let kept = keep.iter().find(|c| c.tool == ti as u32 && c.node == v);
                let Some((normal, depth)) =
                    self.signed_contact(t, &x[v as usize], kept.map(|k| k.normal))
                else {
                    continue;
                };
                out.push(NodeContact {
                    tool: ti as u32,
                    node: v,
                    normal,
                    depth,
                });
            }
        }
    }

    /// The triangle contacts of the implicit solve: each candidate triangle of a
    /// convex tool that the tool penetrates, unless its deepest point is a corner in
    /// `nodes` (the node contacts of the same round): the deepest point's
    /// barycentric weights, the tool's outward normal, the depth. Written into
    /// `out`. (So no part of the surface stays inside the tool, also next to a held
    /// node, as the explicit sweeps reach once a node sits on the tool's surface.)
    ///
    /// A triangle point of `keep` (those its tool pushed in the last round) stays a
    /// contact wherever it is now, at its weights, with its signed depth (negative
    /// outside the tool), as a kept node does in [`ContactWorld::node_contacts`]: the
    /// solve then lets it go only when the tool would have to pull it. Without it, a
    /// point pushed exactly onto the surface dropped out of the next round and the
    /// body sprang back into the tool, so the set alternated round by round.
    pub fn tri_contacts(
        &self,
        x: &[Vec3],
        nodes: &[NodeContact],
        keep: &[TriContact],
        out: &mut Vec<TriContact>,
    ) {
        out.clear();
        for (ti, t) in self.tools.iter().enumerate() {
            if !t.active || t.is_mesh {
                continue;
            }
            let reach = t.aabb(&t.sub_pose, 0.0);
            for &tri in &t.cand_tris {
                let f = self.tris[tri as usize];
                let Some([a, b, c]) = corners_within(x, f, &reach) else {
                    continue;
                };
                let Some((depth, n, on_tri, _)) = tri_penetration(t, &a, &b, &c) else {
                    continue;
                };
                if depth <= self.slack {
                    continue;
                }
                let weights = barycentric(&a, &b, &c, &on_tri);
                // A point at a held corner is that node's contact already.
                let at_held = (0..3).any(|k| {
                    weights[k] > 1.0 - 1e-9
                        && nodes.iter().any(|c| c.tool == ti as u32 && c.node == f[k])
                });
                if at_held {
                    continue;
                }
                out.push(TriContact {
                    tool: ti as u32,
                    nodes: f,
                    weights,
                    normal: n,
                    depth,
                });
            }
        }
        let found = out.len();
        for k in keep {
            if out[..found]
                .iter()
                .any(|c| c.tool == k.tool && c.nodes == k.nodes)
                || nodes
                    .iter()
                    .any(|c| c.tool == k.tool && k.nodes.contains(&c.node))
            {
                continue;
            }
            let t = &self.tools[k.tool as usize];
            if !t.active {
                continue;
            }
            let p: Vec3 = (0..3).map(|j| x[k.nodes[j] as usize] * k.weights[j]).sum();
            let Some((normal, depth)) = self.signed_contact(t, &p, Some(k.normal)) else {
                continue;
            };
            out.push(TriContact {
                normal,
                depth,
                ..*k
            });
        }
    }

    /// The static reference's contact points ([`crate::bench::fem`]) within `gap` of
    /// a tool (after [`ContactWorld::prepare`]), each with the tool's outward normal
    /// and its signed depth (negative outside, down to `-gap`):
    /// - every candidate node, as a [`TriContact`] whose corners are that node
    ///   thrice, with weights `(1, 0, 0)`;
    /// - every surface triangle's point deepest in the tool where that point is
    ///   deeper than the triangle's corners (the tool between the nodes: a ball
    ///   over a face), with its barycentric weights.
    ///
    /// A flat tool on a flat face is deepest at a corner or equally deep all over,
    /// so it gets node points only: one constraint a node, none twice.
    pub fn tri_gaps(&self, x: &[Vec3], gap: f64, out: &mut Vec<TriContact>) {
        out.clear();
        for (ti, t) in self.tools.iter().enumerate() {
            if !t.active || t.is_mesh {
                continue;
            }
            let reach = t.aabb(&t.sub_pose, gap);
            let depth_of = |p: &Vec3| -> Option<(Vec3, f64)> {
                if !reach.contains(p) || !p.iter().all(|c| c.is_finite()) {
                    return None;
                }
                signed_projection(t, p, 0.0).filter(|(_, d)| *d > -gap)
            };
            for &v in &t.cand_nodes {
                if let Some((normal, depth)) = depth_of(&x[v as usize]) {
                    out.push(TriContact {
                        tool: ti as u32,
                        nodes: [v; 3],
                        weights: [1.0, 0.0, 0.0],
                        normal,
                        depth,
                    });
                }
            }
            for &tri in &t.cand_tris {
                let f = self.tris[tri as usize];
                let Some([a, b, c]) = corners_within(x, f, &reach) else {
                    continue;
                };
                let Some((depth, normal, on_tri, _)) = tri_gap(t, &a, &b, &c, gap) else {
                    continue;
                };
                let weights = barycentric(&a, &b, &c, &on_tri);
                if weights.iter().any(|w| *w > 1.0 - 1e-9) {
                    continue;
                }
                let corner = [a, b, c]
                    .iter()
                    .map(|p| depth_of(p).map_or(-gap, |(_, d)| d))
                    .fold(f64::NEG_INFINITY, f64::max);
                if depth <= corner + 1e-6 * corner.abs().max(depth.abs()) + self.slack {
                    continue;
                }
                out.push(TriContact {
                    tool: ti as u32,
                    nodes: f,
                    weights,
                    normal,
                    depth,
                });
            }
        }
    }

    /// Adds the forces of the implicit solve's triangle contacts: `lambda[k]` (N)
    /// pushed the point of `contacts[k]` along its normal.
    pub fn add_pushed_forces(&mut self, contacts: &[TriContact], lambda: &[f64], x: &[Vec3]) {
        for (c, &l) in contacts.iter().zip(lambda) {
            let t = &mut self.tools[c.tool as usize];
            let f = c.normal * (-l);
            let p: Vec3 = (0..3).map(|k| x[c.nodes[k] as usize] * c.weights[k]).sum();
            let origin = t.sub_pose.translation.vector;
            t.step_force += f;
            t.step_torque += (p - origin).cross(&f);
        }
    }

    /// The velocity (m/s) of tool `tool`'s material point at `p` over the current
    /// substep of `h` (from its interpolated poses at the substep's start and end).
    pub fn tool_velocity_at(&self, tool: u32, p: &Vec3, h: f64) -> Vec3 {
        let t = &self.tools[tool as usize];
        let local = t.sub_pose.inverse_transform_point(&(*p).into());
        (p - t.sub_prev.transform_point(&local).coords) / h
    }

    /// Adds the implicit solve's contact forces of a substep to the tools: the node
    /// of `contacts[k]`, now at `x`, was pushed by `lambda[k]` (N) along its normal,
    /// so its tool feels the opposite.
    pub fn add_held_forces(&mut self, contacts: &[NodeContact], lambda: &[f64], x: &[Vec3]) {
        for t in &mut self.tools {
            t.reaction.held = 0;
        }
        for (c, &l) in contacts.iter().zip(lambda) {
            let t = &mut self.tools[c.tool as usize];
            let f = c.normal * (-l);
            let origin = t.sub_pose.translation.vector;
            t.step_force += f;
            t.step_torque += (x[c.node as usize] - origin).cross(&f);
            t.reaction.held += 1;
        }
        for t in &mut self.tools {
            t.contact_points = t.contact_points.max(t.reaction.held);
        }
    }

    /// Ends a substep of length `h`: turns the corrections into tool forces.
    pub fn finish_substep(&mut self, h: f64) {
        for t in &mut self.tools {
            // The tissue pushes back on the tool: minus the force the tool applied.
            t.step_force -= t.reaction.impulse / (h * h);
            t.step_torque -= t.reaction.angular / (h * h);
        }
    }

    /// Ends a step of `substeps` substeps lasting `dt`: averages, filters and reports.
    /// `rest` are the rest positions (for the depth into the undeformed surface).
    pub fn finish_step(&mut self, substeps: u32, dt: f64, rest: &[Vec3]) {
        for t in &mut self.tools {
            let f = t.step_force / substeps as f64;
            let tq = t.step_torque / substeps as f64;
            let mut depth = 0.0f64;
            for &v in &t.cand_nodes {
                let p = Point3::from(rest[v as usize]);
                if let Some(q) = t.inside(&t.pose, &p) {
                    depth = depth.max((q - p).norm());
                }
            }
            let (ff, ft) = match t.params.filter_hz {
                Some(fc) if fc > 0.0 => {
                    let a = dt / (dt + 1.0 / (2.0 * std::f64::consts::PI * fc));
                    let pf = Vec3::from(t.output.filtered_force);
                    let pt = Vec3::from(t.output.filtered_torque);
                    (pf + (f - pf) * a, pt + (tq - pt) * a)
                }
                _ => (f, tq),
            };
            t.output = ToolOutput {
                force: f.into(),
                torque: tq.into(),
                filtered_force: ff.into(),
                filtered_torque: ft.into(),
                contact_points: t.contact_points,
                depth,
            };
            t.counters.max_force = t.counters.max_force.max(f.norm());
            t.counters.deep_penetration_steps += t.deep as u64;
            t.counters.limited_steps += t.reaction.limited as u64;
            t.pose_start = t.pose;
        }
    }

    /// Sum of the forces of the tissue on every tool (N).
    pub fn total_tool_force(&self) -> Vec3 {
        self.tools.iter().map(|t| Vec3::from(t.output.force)).sum()
    }
}

/// The unit normal out of tool `t` (at its substep pose) at point `p`, and the
/// motion along it that takes `p` to the tool's surface: positive inside, negative
/// outside. `None` within `min_dist` of the surface, where the projection gives no
/// direction.
fn signed_projection(t: &Tool, p: &Vec3, min_dist: f64) -> Option<(Vec3, f64)> {
    let q = Point3::from(*p);
    let (point, inside) = t.projection(&t.sub_pose, &q);
    let delta = point - q;
    let dist = delta.norm();
    (dist > min_dist).then(|| {
        if inside {
            (delta / dist, dist)
        } else {
            (-delta / dist, -dist)
        }
    })
}

/// The corners of triangle `f` at `x`, if all are finite and its box meets `reach`
/// (the tool's box): only such a triangle is handed to parry, whose queries panic on
/// a diverging step's huge or non-finite coordinates.
fn corners_within(x: &[Vec3], f: [u32; 3], reach: &Aabb) -> Option<[Vec3; 3]> {
    let corners = f.map(|v| x[v as usize]);
    let finite = corners.iter().all(|p| p.iter().all(|c| c.is_finite()));
    let mut tri_box = Aabb::empty();
    corners.iter().for_each(|p| tri_box.grow(p));
    (finite && tri_box.intersects(reach)).then_some(corners)
}

/// Penetration of the tool into the triangle `(a, b, c)`: depth, the tool's outward
/// normal, the deepest point on the triangle and the matching point on the tool.
/// A ball is handled exactly and cheaply (closest point of the triangle to its
/// centre); other convex shapes go through parry's `contact` query (GJK/EPA).
fn tri_penetration(t: &Tool, a: &Vec3, b: &Vec3, c: &Vec3) -> Option<(f64, Vec3, Vec3, Vec3)> {
    tri_gap(t, a, b, c, 0.0)
}

/// [`tri_penetration`], also for a triangle up to `prediction` outside the tool
/// (then the depth is negative, minus the gap).
fn tri_gap(
    t: &Tool,
    a: &Vec3,
    b: &Vec3,
    c: &Vec3,
    prediction: f64,
) -> Option<(f64, Vec3, Vec3, Vec3)> {
    let tri = Triangle::new(Point3::from(*a), Point3::from(*b), Point3::from(*c));
    if let Some(ball) = t.shape.as_ball() {
        let centre = Point3::from(t.sub_pose.translation.vector);
        let q = tri
            .project_point(&Isometry3::identity(), &centre, true)
            .point;
        let d = q - centre;
        let dist = d.norm();
        if dist >= ball.radius + prediction || dist <= 0.0 {
            return None;
        }
        let n = d / dist;
        return Some((
            ball.radius - dist,
            n,
            q.coords,
            centre.coords + n * ball.radius,
        ));
    }
    let ct = parry3d_f64::query::contact(
        &t.sub_pose,
        &*t.shape,
        &Isometry3::identity(),
        &tri,
        prediction,
    )
    .ok()??;
    (ct.dist < prediction).then(|| {
        (
            -ct.dist,
            ct.normal1.into_inner(),
            ct.point2.coords,
            ct.point1.coords,
        )
    })
}

/// A triangle of the triangle pass's current group that the tool penetrates: its
/// corners, the deepest point's barycentric weights, the tool's outward normal,
/// the depth, `sum w_k b_k^2`, the tool's surface point, and the solved push
/// `dl` (the multiplier's increment).
#[derive(Debug, Clone, Copy)]
struct TriPush {
    slot: u32,
    f: [u32; 3],
    bary: [f64; 3],
    n: Vec3,
    depth: f64,
    ws: f64,
    on_tool: Vec3,
    dl: f64,
}

/// The most triangles solved together: a larger tie is cut into groups of this
/// many ([`ContactWorld::prepare`]).
const GROUP_SOLVE_MAX: usize = 16;

/// How far a unit push `dl` of `q` moves `p`'s point along `p`'s normal:
/// `n_p . n_q sum_(shared corners v) w_v b_pv b_qv` (an entry of `solve_group`'s
/// matrix).
fn coupling(p: &TriPush, q: &TriPush, inv_mass: &[f64]) -> f64 {
    let mut s = 0.0;
    for k in 0..3 {
        for l in 0..3 {
            if p.f[k] == q.f[l] {
                s += inv_mass[p.f[k] as usize] * p.bary[k] * q.bary[l];
            }
        }
    }
    s * p.n.dot(&q.n)
}

/// The pushes `dl` of one group of the triangle pass, solved together so that
/// their order does not matter: the frictionless contacts of the group's points,
/// linearised at the group's start, `A dl = depth - a~ lambda` with `dl >= 0`,
/// where `A_ij = n_i . n_j sum_(shared corners v) w_v b_iv b_jv + a~ delta_ij`
/// (for `dl_j` pushing point `j`, `dx_v = w_v b_jv dl_j n_j`, point `i` moves along
/// `n_i` by `sum_j A_ij dl_j`). A lone triangle gets `dl = (depth - a~ lambda) /
/// (ws + a~)`, the Gauss-Seidel push; a group (a mirror pair, a ring around a
/// symmetric press) is solved by projected Gauss-Seidel on its small system,
/// iterated until it no longer changes (1e-13 of the largest push, at most 200
/// rounds), a solution that does not depend on the order in which the group's
/// triangles are taken. Friction then acts per triangle on that push.
fn solve_group(group: &mut [TriPush], inv_mass: &[f64], alpha: f64, lambda: &[f64]) {
    let m = group.len();
    let rhs = |p: &TriPush| p.depth - alpha * lambda[p.slot as usize];
    debug_assert!(m <= GROUP_SOLVE_MAX);
    if m == 1 {
        for p in group.iter_mut() {
            p.dl = rhs(p) / (p.ws + alpha);
        }
        return;
    }
    let mut a = [[0.0f64; GROUP_SOLVE_MAX]; GROUP_SOLVE_MAX];
    for i in 0..m {
        for j in i..m {
            let v = coupling(&group[i], &group[j], inv_mass);
            a[i][j] = v;
            a[j][i] = v;
        }
        a[i][i] += alpha;
    }
    let b: [f64; GROUP_SOLVE_MAX] =
        std::array::from_fn(|i| if i < m { rhs(&group[i]) } else { 0.0 });
    let mut dl = [0.0f64; GROUP_SOLVE_MAX];
    for _ in 0..200 {
        let (mut change, mut largest) = (0.0f64, 0.0f64);
        for i in 0..m {
            let r = b[i]
                - (0..m)
                    .filter(|&j| j != i)
                    .map(|j| a[i][j] * dl[j])
                    .sum::<f64>();
            let new = (r / a[i][i]).max(0.0);
            change = change.max((new - dl[i]).abs());
            largest = largest.max(new);
            dl[i] = new;
        }
        if change <= 1e-13 * largest {
            break;
        }
    }
    for (p, &d) in group.iter_mut().zip(&dl) {
        p.dl = d;
    }
}

/// The tangential correction Coulomb friction asks for: `rel` is the contact point's
/// displacement relative to the tool over the substep, `n` the contact normal and `d`
/// the normal correction. Static (stick) when the slip is below `mu_s d`: the whole
/// tangential slip is undone; otherwise (slip) it is reduced by `mu_k d`.
fn friction_correction(fr: Friction, rel: Vec3, n: &Vec3, d: f64) -> Vec3 {
    let tang = rel - n * rel.dot(n);
    let tl = tang.norm();
    if tl <= 0.0 {
        Vec3::zeros()
    } else if tl < fr.static_coefficient * d {
        tang
    } else {
        tang * (fr.kinetic_coefficient * d / tl).min(1.0)
    }
}

/// Barycentric coordinates of `p` (assumed on the triangle's plane) in `(a, b, c)`,
/// clamped to the triangle (NaN-safe: `max`/`min` never panic, unlike `clamp`).
#[allow(clippy::manual_clamp)] // clamp panics on NaN; max/min pass it through safely
fn barycentric(a: &Vec3, b: &Vec3, c: &Vec3, p: &Vec3) -> [f64; 3] {
    let (v0, v1, v2) = (b - a, c - a, p - a);
    let (d00, d01, d11, d20, d21) = (
        v0.dot(&v0),
        v0.dot(&v1),
        v1.dot(&v1),
        v2.dot(&v0),
        v2.dot(&v1),
    );
    let den = d00 * d11 - d01 * d01;
    if den.abs() < 1e-300 {
        return [1.0 / 3.0; 3];
    }
    let v = ((d11 * d20 - d01 * d21) / den).max(0.0).min(1.0);
    let w = ((d00 * d21 - d01 * d20) / den).max(0.0).min(1.0 - v);
    [1.0 - v - w, v, w]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A node pushed out of the ball and then taken further by another pass gets
    /// back the push it no longer needs: all of it when it went further than the
    /// push, else back to the surface; never into the tool; the reaction counts
    /// the net push (module docs, "Pushes taken back").
    #[test]
    fn a_push_no_longer_needed_is_taken_back_to_the_surface_at_most() {
        // One face sloping down from node 0 under the ball: its point nearest the
        // ball is that corner, so only the node pass acts.
        let x0 = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(0.02, 0.0, -0.01),
            Vec3::new(0.0, 0.02, -0.01),
        ];
        let (r, depth, h) = (0.01, 1e-4, 1e-3);
        let (inv_mass, mass) = ([0.5; 3], [2.0; 3]);
        for (further, back) in [(3e-4, depth), (0.4e-4, 0.4e-4)] {
            let ball = Tool::new(
                "ball",
                SharedShape::ball(r),
                false,
                ContactParams::default(),
                Isometry3::translation(0.0, 0.0, r - depth),
            );
            let mut w = ContactWorld::new(vec![ball], &[[0, 1, 2]], &[0, 1, 2], &x0, 0.01);
            let mut x = x0.clone();
            w.prepare(&x, &x0, &inv_mass, 0, 1);
            w.project(&mut x, &x0, &inv_mass, &mass, h);
            assert!(
                (x[0].z + depth).abs() < 1e-12,
                "pushed to the surface: {:?}",
                x[0]
            );
            // Another pass takes the node further out.
            x[0].z -= further;
            let n = w.project(&mut x, &x0, &inv_mass, &mass, h);
            let want = -depth - further + back;
            assert!(
                n == 1 && (x[0].z - want).abs() < 1e-12,
                "{further}: {:?}, {n}",
                x[0]
            );
            // Nothing more to give back, and never into the tool.
            assert_eq!(w.project(&mut x, &x0, &inv_mass, &mass, h), 0);
            assert!((x[0].z - want).abs() < 1e-12, "{further}: {:?}", x[0]);
            assert_eq!((x[1], x[2]), (x0[1], x0[2]));
            // The tissue's net motion under the tool, times its mass.
            let net = w.tools[0].reaction.impulse;
            assert!((net.z + mass[0] * (depth - back)).abs() < 1e-15, "{net:?}");
            assert!(net.x.abs() < 1e-15 && net.y.abs() < 1e-15, "{net:?}");
        }
    }

    /// Three triangles of one group sharing corners (a fan around node 0), pushed
    /// along different normals: the solved pushes leave every point on the surface
    /// (or untouched with a zero push) and do not depend on the group's order.
    #[test]
    fn a_group_is_solved_the_same_in_any_order() {
        let inv_mass = [1.0, 2.0, 1.0, 0.5, 1.0];
        let push = |slot: u32, f: [u32; 3], bary: [f64; 3], n: Vec3, depth: f64| TriPush {
            slot,
            f,
            bary,
            n: n.normalize(),
            depth,
            ws: (0..3)
                .map(|k| inv_mass[f[k] as usize] * bary[k] * bary[k])
                .sum(),
            on_tool: Vec3::zeros(),
            dl: 0.0,
        };
        let group = [
            push(
                0,
                [0, 1, 2],
                [0.6, 0.2, 0.2],
                Vec3::new(0.1, 0.0, 1.0),
                1e-4,
            ),
            push(
                1,
                [0, 2, 3],
                [0.5, 0.3, 0.2],
                Vec3::new(-0.1, 0.1, 1.0),
                2e-4,
            ),
            push(
                2,
                [0, 3, 4],
                [0.7, 0.1, 0.2],
                Vec3::new(0.0, -0.1, 1.0),
                1e-6,
            ),
        ];
        let lambda = [0.0; 3];
        let mut forward = group;
        solve_group(&mut forward, &inv_mass, 0.0, &lambda);
        let mut backward = [group[2], group[1], group[0]];
        solve_group(&mut backward, &inv_mass, 0.0, &lambda);
        for (i, p) in forward.iter().enumerate() {
            let q = backward.iter().find(|q| q.slot == p.slot).unwrap();
            assert!(
                (p.dl - q.dl).abs() <= 1e-12 * p.dl.abs().max(1e-300),
                "{i}: {p:?} {q:?}"
            );
            assert!(p.dl >= 0.0);
        }
        // Each point's motion along its normal, from every push of the group.
        for p in &forward {
            let moved: f64 = forward
                .iter()
                .map(|q| coupling(p, q, &inv_mass) * q.dl)
                .sum();
            if p.dl > 0.0 {
                assert!(
                    (moved - p.depth).abs() <= 1e-9 * p.depth,
                    "{p:?}: moved {moved}"
                );
            } else {
                assert!(moved >= p.depth * (1.0 - 1e-9), "{p:?}: moved {moved}");
            }
        }
        // The shallow third point is carried out by its neighbours' pushes.
        assert_eq!(forward[2].dl, 0.0);
    }
}
