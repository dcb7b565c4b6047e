//! From one label of a [`LabelImage`] to a conforming, simulation-ready tetrahedral
//! mesh, with a report of what each stage did to the volume.
//!
//! Common stages:
//!
//! 1. **Select** the label's voxels (an absent label is an error that lists the labels
//!    present); optionally keep only the largest 6-connected component.
//! 2. **Thin parts** ([`super::morphology`]): the voxels an opening by a ball of half
//!    the target edge removes (strands, sheets, spikes the mesh cannot resolve) and the
//!    background gaps the same opening of the background removes (what the mesh
//!    closes). Both are reported; [`ThinParts::Remove`] takes the thin parts out
//!    before meshing.
//!
//! Then one of two meshers ([`Method`]):
//!
//! - **Stuffing** (the default): the smoothed indicator ([`super::levelset`]), made
//!   to agree with the label at every voxel centre but those of thin parts and gaps
//!   ([`LevelSetKind`]; one label), its level chosen so the mesh keeps the label's volume, meshed by isosurface stuffing
//!   ([`super::stuffing`]) at the target edge. **Local refinement**
//!   ([`MeshOptions::surface_tolerance`]): a lattice of spacing `h` loses parts up to
//!   about `2 h` thick that it cuts across (a lattice node inside them is warped onto
//!   the surface, or there is none), which are not thin by the opening. Where a face of
//!   the label (beyond its thin parts and gaps) lies farther than the tolerance from
//!   the stuffed mesh, the label is stuffed again at `h / 2`, which resolves them, and
//!   coarsened back to `h` by edge collapses, the surface too, under a guard that
//!   keeps every such face within the tolerance of the surface and the new surface
//!   within it of the faces ([`crate::mesh::coarsen::SurfaceGuard`]); the volume the
//!   collapses cut off convex parts is then put back along the normals under the same
//!   guard. The fine elements stay only where coarse ones would stray: a mesh graded
//!   by the label's own detail, usually with fewer tetrahedra than the lattice at `h`.
//!   Skipped (a stage says so) when the mesh at `h / 2` would pass
//!   [`MAX_REFINE_TETS`]. Several labels: their union is stuffed and, when refined,
//!   cut along the interfaces at `h / 2` ([`super::regions`]) before the coarsening,
//!   which keeps the interfaces' nodes where the cut put them (a free node may move
//!   onto one) and gives each region its own volume back.
//! - **Voxels**, the earlier mesher:
//!   1. **Resample** to the target edge length: blocks of `f x f x f` voxels (`f` the
//!      target edge over the smallest voxel edge, rounded) become one voxel when at
//!      least half of the block carries the label.
//!   2. **Repair** configurations whose boundary would not be a 2-manifold: in every
//!      2 x 2 x 2 block both the voxels and the background must be 6-connected within
//!      the block (this excludes the edge-diagonal and vertex-diagonal configurations
//!      of well-composed images); a block that is not is filled. Repeated until none
//!      is left.
//!   3. **Split** every voxel into the six Kuhn tetrahedra of its main diagonal. Every
//!      voxel uses the same diagonal, so neighbouring voxels' faces conform.
//!   4. **Smooth** the boundary in physical space with Taubin's lambda/mu filter
//!      (`lambda = 0.5`, `mu = -0.53`, which removes the staircase without the
//!      shrinkage of plain Laplacian smoothing), moving only surface nodes along the
//!      surface neighbourhood average. A move is taken only if every tetrahedron
//!      around the node keeps a shape quality `q = 6 sqrt(2) V / l_rms^3` of at least
//!      0.3 (1 for a regular tetrahedron, 0.66 for a Kuhn tetrahedron, 0 when flat),
//!      so smoothing never inverts or flattens an element. Smoothing a convex
//!      staircase still shrinks it a little, so the surface is then moved along its
//!      area-weighted vertex normals by `(V_voxels - V) / A` (same guard, a few
//!      rounds) until the volume is back to that of the voxels.
//!
//! Last, **validate** through [`TetMesh::new`] (orientation, manifold surface) and
//! measure the surface's distance to the label's voxel boundary both ways.

use super::levelset::LevelSet;
use super::{ImageError, LabelImage};
use crate::mesh::{tet_volume, TetMesh, Vec3};
use serde::Serialize;
use std::collections::VecDeque;
use std::time::Instant;

/// How the label becomes tetrahedra.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Isosurface stuffing of the smoothed label ([`super::stuffing`]): a BCC lattice
    /// at the target edge, independent of the voxel grid, cut and warped to the
    /// boundary, with bounded dihedral angles; the volume kept by the choice of level.
    #[default]
    Stuffing,
    /// The voxels themselves: block-majority resampling, manifold repair, the Kuhn
    /// split of every voxel and Taubin smoothing (the mesher before stuffing; its
    /// tetrahedra are the split under which spring models shear).
    Voxels,
}

/// The level set stuffing meshes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LevelSetKind {
    /// The smoothed indicator, corrected to agree with the label at every voxel
    /// centre but those of thin parts and gaps ([`super::levelset`], "Consistent with
    /// the label"): one-voxel features the smoothing would erase are kept. One label
    /// only: several labels are meshed on the smoothed indicators (made consistent,
    /// an interface node by a triple junction moves 2.1 voxels off the voxel faces
    /// between the labels on AAL 3, 7 and 23 at 2 mm, against 1.5).
    #[default]
    Consistent,
    /// The smoothed indicator alone (parts thinner than about two sigma fall below
    /// the level and are lost at any target edge).
    Gaussian,
}

/// What to do with parts of the label thinner than the target edge.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ThinParts {
    /// Mesh them as well as the lattice can (it may lose them; stuffing's volume-keeping
    /// level then moves the rest of the surface out a little to make up).
    #[default]
    Keep,
    /// Remove them (an opening by a ball of half the target edge) before meshing, and
    /// keep the volume of what is left. Several labels: also each label's own thin
    /// parts inside the union, given to the neighbouring label
    /// ([`MeshingReport::thin_reassigned`]).
    Remove,
}

/// Meshing options.
#[derive(Debug, Clone)]
pub struct MeshOptions {
    /// The labels to mesh: one, or several meshed together with shared, conforming
    /// interfaces ([`super::regions`]), each tetrahedron tagged with its label.
    pub labels: Vec<i64>,
    /// Target edge length (m); `None` takes the smallest voxel edge.
    pub target_edge: Option<f64>,
    /// Keep only the largest connected component.
    pub largest_component: bool,
    /// Leave out the components (6-connected) of less than this volume (m^3).
    pub min_component_volume: Option<f64>,
    /// Fill the holes: background not connected (6-connected) to the image's border,
    /// i.e. cavities enclosed by the label (one label only).
    pub fill_holes: bool,
    /// Taubin iterations (each a lambda and a mu pass); 0 keeps the voxel boundary.
    /// Voxel method only.
    pub smooth_iterations: u32,
    /// The mesher.
    pub method: Method,
    /// Gaussian smoothing of the label's indicator, in voxels along each image axis
    /// (stuffing only).
    pub sigma: f64,
    /// The level set: consistent with the label at the voxel centres, or the smoothed
    /// indicator alone (stuffing only).
    pub level_set: LevelSetKind,
    /// The level of the smoothed indicator taken as the boundary (stuffing only);
    /// `None` chooses the one that keeps the label's volume.
    pub iso: Option<f64>,
    /// Parts thinner than the target edge.
    pub thin_parts: ThinParts,
    /// Grade the mesh: the interior coarsened up to this edge (m), the boundary and
    /// interfaces kept at the target edge ([`crate::mesh::coarsen`]). `None`: uniform.
    pub max_edge: Option<f64>,
    /// Stuffing, one label: where the lattice at the target edge leaves a face of the
    /// label (beyond its thin parts and gaps) farther than this from the mesh (in
    /// voxels, the smallest voxel edge), stuff at half the edge and coarsen back to the
    /// target edge wherever the surface stays within this of the label
    /// ([`crate::mesh::coarsen::SurfaceGuard`]): a mesh refined where the label needs it.
    /// `None`: never.
    pub surface_tolerance: Option<f64>,
}

/// The default [`MeshOptions::surface_tolerance`] (voxels): under the aim of two.
pub const SURFACE_TOLERANCE: f64 = 1.5;
/// The local refinement is skipped when the mesh at half the edge would have more
/// tetrahedra than this (about eight times the uniform mesh's): a stage says so.
pub const MAX_REFINE_TETS: usize = 4_000_000;

/// Growth of the graded mesh's target edge per unit of distance from the boundary.
pub const GRADING: f64 = 0.5;

impl MeshOptions {
    /// Defaults for `label`: stuffing at the smallest voxel edge, sigma one voxel,
    /// volume kept, every component.
    pub fn new(label: i64) -> MeshOptions {
        MeshOptions::labels(vec![label])
    }

    /// Defaults for several labels meshed together.
    pub fn labels(labels: Vec<i64>) -> MeshOptions {
        MeshOptions {
            labels,
            target_edge: None,
            largest_component: false,
            min_component_volume: None,
            fill_holes: false,
            smooth_iterations: 8,
            method: Method::Stuffing,
            sigma: 1.0,
            level_set: LevelSetKind::Consistent,
            iso: None,
            thin_parts: ThinParts::Keep,
            max_edge: None,
            surface_tolerance: Some(SURFACE_TOLERANCE),
        }
    }
}

/// What the local refinement did: why, and the guarded coarsening of the mesh made
/// at half the target edge.
#[derive(Debug, Clone, Serialize)]
pub struct Refinement {
    /// The uniform mesh's largest label-to-mesh distance (voxels, beyond the thin
    /// parts and gaps) that called for it.
    pub uniform_label_to_mesh_max: f64,
    /// Its tetrahedra.
    pub uniform_tets: usize,
    /// The tolerance (voxels).
    pub tolerance: f64,
    /// The lattice spacing of the fine mesh (m).
    pub fine_spacing: f64,
    /// The fine lattice's figures (the level is the uniform mesh's).
    pub fine_lattice: super::stuffing::StuffingReport,
    /// The coarsening back to the target edge.
    pub coarsening: crate::mesh::coarsen::CoarsenReport,
}

/// One stage of the pipeline: the volume it leaves and its time.
#[derive(Debug, Clone, Serialize)]
pub struct Stage {
    /// What the stage is.
    pub name: String,
    /// Volume (m^3) after it.
    pub volume: f64,
    /// `volume / label_volume - 1`.
    pub volume_error: f64,
    /// Seconds it took.
    pub seconds: f64,
}

impl Stage {
    /// A stage that leaves `volume` (m^3), its error against `reference`.
    fn new(name: String, volume: f64, reference: f64, seconds: f64) -> Stage {
        Stage {
            name,
            volume,
            volume_error: volume / reference - 1.0,
            seconds,
        }
    }
}

/// Distances between the mesh's surface and the label's voxel boundary (the faces
/// between kept and other voxels), in units of the smallest voxel edge. A smooth
/// surface through a staircase is a few tenths of a voxel from it on average.
#[derive(Debug, Clone, Default, Serialize)]
pub struct SurfaceDistance {
    /// Mean over the label's boundary faces (their centres) of the distance to the
    /// mesh surface, leaving out the faces of kept parts thinner than the target edge
    /// and the faces onto gaps thinner than it.
    pub label_to_mesh_mean: f64,
    /// Largest of those.
    pub label_to_mesh_max: f64,
    /// Largest over all boundary faces, thin parts and gaps included.
    pub label_to_mesh_max_with_thin: f64,
    /// Mean over the mesh's surface nodes of the distance to the label's boundary.
    pub mesh_to_label_mean: f64,
    /// Largest of those.
    pub mesh_to_label_max: f64,
}

/// What the voxel method did.
#[derive(Debug, Clone, Serialize)]
pub struct VoxelReport {
    /// Resampling factor per axis.
    pub resample_factor: usize,
    /// Voxels meshed (after resampling, component selection and repair).
    pub meshed_voxels: usize,
    /// Voxels added by the manifold repair.
    pub repaired_voxels: usize,
    /// Surface node moves rejected by the quality guard during smoothing.
    pub rejected_moves: usize,
}

/// What stuffing did beyond the lattice: the level chosen.
#[derive(Debug, Clone, Serialize)]
pub struct StuffingSummary {
    /// Gaussian sigma of the indicator (voxels).
    pub sigma: f64,
    /// The level set meshed.
    pub level_set: LevelSetKind,
    /// Level of the smoothed indicator taken as the boundary.
    pub iso: f64,
    /// Whether the level was chosen to keep the volume (else given).
    pub iso_chosen: bool,
    /// Meshes built while choosing it.
    pub passes: usize,
    /// The lattice's own report, for the mesh kept.
    pub lattice: super::stuffing::StuffingReport,
}

/// One label of a mesh of several: its voxels and its region of the mesh.
#[derive(Debug, Clone, Serialize)]
pub struct RegionReport {
    /// The label, which is the region's tag.
    pub label: i64,
    /// Volume (m^3) of its voxels kept (after the component and thin-part choices).
    pub label_volume: f64,
    /// Tetrahedra tagged with it.
    pub tets: usize,
    /// Their volume (m^3).
    pub mesh_volume: f64,
    /// `mesh_volume / label_volume - 1`.
    pub volume_error: f64,
    /// Volume (m^3) of its voxels in parts of it thinner than the target edge (what
    /// an opening of the label alone by a ball of half the edge removes: fingers into
    /// a neighbour, islands of a few voxels), which the mesh does not follow; kept in
    /// `label_volume`. Their faces are left out of the interface's label-to-mesh
    /// distance.
    pub thin_volume: f64,
}

/// Voxels of one label's thin parts given to a neighbouring label
/// ([`MeshingReport::thin_reassigned`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ThinMove {
    /// The label the voxels had.
    pub from: i64,
    /// The label they were given.
    pub to: i64,
    /// How many.
    pub voxels: usize,
    /// Their volume (m^3).
    pub volume: f64,
}

/// What the mesher did.
#[derive(Debug, Clone, Serialize)]
pub struct MeshingReport {
    /// The mesher used.
    pub method: Method,
    /// Voxels carrying the label in the input image.
    pub label_voxels: usize,
    /// Volume (m^3) of the label voxels kept (all, or the largest component's).
    pub label_volume: f64,
    /// Connected components of the label (6-connectivity).
    pub components: usize,
    /// Volume (m^3) in the components left out by `largest_component` or
    /// `min_component_volume` (0 otherwise).
    pub dropped_component_volume: f64,
    /// Components kept.
    pub components_kept: usize,
    /// Volume (m^3) of the holes filled (`fill_holes`), and how many there were.
    pub holes_filled_volume: f64,
    /// Holes (enclosed background components) filled.
    pub holes_filled: usize,
    /// Volume (m^3) of the parts thinner than the target edge (what an opening by a
    /// ball of half the edge removes), removed or not.
    pub thin_volume: f64,
    /// Whether those parts were removed before meshing (`ThinParts::Remove`).
    pub thin_removed: bool,
    /// Several labels, `ThinParts::Remove`: the voxels of each label's own thin parts
    /// that lay inside the union (a finger of one organ into its neighbour, where the
    /// union is not thin), given to the neighbouring label ([`reassign_thin_parts`]):
    /// from which label to which, and how much (m^3). The union keeps its shape and
    /// volume; each region aims at its voxels after the move, and the interfaces'
    /// distances ([`InterfaceDistance`]) and each region's `thin_volume` are measured
    /// against the labels after the move (a finger given away now belongs to the
    /// neighbour; against the labels as read it is as far from the mesh as if kept).
    pub thin_reassigned: Vec<ThinMove>,
    /// Volume (m^3) of the background gaps, cracks and cavities thinner than the target
    /// edge (what an opening of the background removes): the lattice closes them.
    pub thin_gap_volume: f64,
    /// Volume of the final mesh (m^3).
    pub mesh_volume: f64,
    /// Against the volume meshed: `mesh_volume / (label_volume - removed thin
    /// volume) - 1`.
    pub volume_error: f64,
    /// `mesh_volume / label_volume - 1`.
    pub volume_error_vs_label: f64,
    /// The stages in order, each with the volume it left.
    pub stages: Vec<Stage>,
    /// Mesh surface against the label's boundary.
    pub surface_distance: SurfaceDistance,
    /// Tetrahedra per minimum dihedral angle: bin `b` counts `[10 b, 10 b + 10)` degrees.
    pub min_dihedral_histogram: Vec<usize>,
    /// The voxel method's figures.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub voxels: Option<VoxelReport>,
    /// Stuffing's figures.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stuffing: Option<StuffingSummary>,
    /// Per label, when several were meshed together (empty for one).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub regions: Vec<RegionReport>,
    /// The interface cut, when several labels were meshed together.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub region_cut: Option<super::regions::RegionCutReport>,
    /// The interior's grading (`max_edge`), when asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub grading: Option<crate::mesh::coarsen::CoarsenReport>,
    /// The local refinement (`surface_tolerance`), when the lattice at the target
    /// edge strayed from the label.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refinement: Option<Refinement>,
    /// The mesh's interfaces against the voxel faces between the labels, when several
    /// were meshed together.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub interface_distance: Option<InterfaceDistance>,
}

/// Distances between the mesh's interface triangles (faces between tetrahedra of two
/// labels) and the voxel faces between those labels, in units of the smallest voxel
/// edge.
#[derive(Debug, Clone, Default, Serialize)]
pub struct InterfaceDistance {
    /// Voxel interface faces (their centres) to the mesh's interfaces: mean, leaving
    /// out the faces of a voxel in a part of its label thinner than the target edge
    /// ([`RegionReport::thin_volume`]).
    pub label_to_mesh_mean: f64,
    /// And max.
    pub label_to_mesh_max: f64,
    /// Largest over all voxel interface faces, thin parts included.
    pub label_to_mesh_max_with_thin: f64,
    /// Mesh interface nodes to the voxel interface faces: mean. Nodes also on the
    /// outer surface are left out: where an interface meets the outer surface the
    /// voxel faces between the labels end at the voxels' staircase, and those nodes'
    /// distance to the label is the outer surface's ([`SurfaceDistance`]).
    pub mesh_to_label_mean: f64,
    /// And max.
    pub mesh_to_label_max: f64,
}

const KUHN: [[usize; 4]; 6] = [
    [0, 1, 3, 7],
    [0, 1, 5, 7],
    [0, 2, 3, 7],
    [0, 2, 6, 7],
    [0, 4, 5, 7],
    [0, 4, 6, 7],
];

/// A padded boolean voxel grid.
#[derive(Clone)]
struct Grid {
    n: [usize; 3],
    v: Vec<bool>,
}

impl Grid {
    fn idx(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.n[0] * (j + self.n[1] * k)
    }
}

/// Whether a 2 x 2 x 2 configuration (bit `x + 2y + 4z`) has a disconnected
/// foreground or background (6-connectivity within the block).
fn critical_table() -> [bool; 256] {
    let mut t = [false; 256];
    let comps = |set: u8| -> usize {
        let mut seen = 0u8;
        let mut c = 0;
        for s in 0..8 {
            if set & (1 << s) == 0 || seen & (1 << s) != 0 {
                continue;
            }
            c += 1;
            let mut stack = vec![s];
            seen |= 1 << s;
            while let Some(a) = stack.pop() {
                for bit in [1, 2, 4] {
                    let b = a ^ bit;
                    if set & (1 << b) != 0 && seen & (1 << b) == 0 {
                        seen |= 1 << b;
                        stack.push(b);
                    }
                }
            }
        }
        c
    };
    for (cfg, slot) in t.iter_mut().enumerate() {
        let c = cfg as u8;
        *slot = comps(c) > 1 || comps(!c) > 1;
    }
    t
}

/// An error about `img` (named by its source) that says `msg`.
fn image_error(img: &LabelImage, msg: impl Into<String>) -> ImageError {
    super::fmt_err(std::path::Path::new(&img.source), msg)
}

/// The widest Gaussian stuffing accepts (voxels): wider would blur an organ away and
/// grow the level set's grid by six sigma per axis.
pub const MAX_SIGMA: f64 = 10.0;

/// `label 3` or `labels 3,4`, as the mesh's source name and errors say it.
fn labels_name(labels: &[i64]) -> String {
    let v: Vec<String> = labels.iter().map(|l| l.to_string()).collect();
    format!(
        "label{} {}",
        if v.len() > 1 { "s" } else { "" },
        v.join(",")
    )
}

/// Meshes `opt.labels` of `img` (one mesh; with several labels, one region each).
pub fn mesh_label(
    img: &LabelImage,
    opt: &MeshOptions,
) -> Result<(TetMesh, MeshingReport), ImageError> {
    let t0 = Instant::now();
    let [nx, ny, nz] = img.dims;
    let refuse = |msg: String| Err(image_error(img, msg));
    if let Some(e) = opt.target_edge {
        if !(e.is_finite() && e > 0.0) {
            return refuse(format!("target edge {e} m is not a positive length"));
        }
        // Longer than the image no tetrahedron of it fits the label; far longer, the
        // lattice's coordinates would overflow to infinity.
        let sp = img.spacing();
        let side = (0..3)
            .map(|a| img.dims[a] as f64 * sp[a])
            .fold(0.0, f64::max);
        if e > side {
            return refuse(format!(
                "target edge {:.4e} mm is longer than the image ({:.3} mm on its longest side): no tetrahedron of it fits; a smaller target edge",
                e * 1e3,
                side * 1e3
            ));
        }
    }
    if !(0.0..=MAX_SIGMA).contains(&opt.sigma) {
        return refuse(format!(
            "smoothing sigma {} is not between 0 and {MAX_SIGMA} voxels",
            opt.sigma
        ));
    }
    if let Some(iso) = opt.iso {
        if !(iso > 0.0 && iso < 1.0) {
            return refuse(format!("iso level {iso} is outside (0, 1)"));
        }
    }
    if let Some(e) = opt.max_edge {
        if !(e.is_finite() && e > 0.0) {
            return refuse(format!("max edge {e} m is not a positive length"));
        }
        if opt.method == Method::Voxels {
            return refuse("grading (--max-edge) works on the stuffing mesher's output".into());
        }
    }
    if opt.labels.is_empty() {
        return refuse("no label to mesh".into());
    }
    for (k, &l) in opt.labels.iter().enumerate() {
        if !(0..=i32::MAX as i64).contains(&l) {
            return refuse(format!(
                "label {l} cannot tag a region (tags are 0 to 2^31-1)"
            ));
        }
        if opt.labels[..k].contains(&l) {
            return refuse(format!("label {l} is given twice"));
        }
    }
    if opt.labels.len() > 1 && opt.method == Method::Voxels {
        return refuse(
            "the voxel method meshes one label: several labels need --mesher stuffing".into(),
        );
    }
    let selected = |l: i64| opt.labels.contains(&l);
    let count = img.labels.iter().filter(|&&l| selected(l)).count();
    let absent = opt
        .labels
        .iter()
        .copied()
        .find(|&l| !img.labels.contains(&l));
    if let Some(missing) = absent {
        let present: Vec<String> = img
            .histogram()
            .iter()
            .filter(|(l, _)| *l != 0)
            .take(40)
            .map(|(l, c)| format!("{l} ({c} voxels)"))
            .collect();
        return Err(ImageError::LabelAbsent {
            path: img.source.clone(),
            label: missing,
            present: if present.is_empty() {
                "none but 0".into()
            } else {
                present.join(", ")
            },
        });
    }
    // 1b. Components, on the image's own grid (one empty layer of padding).
    let mut fine = Grid {
        n: [nx + 2, ny + 2, nz + 2],
        v: vec![false; (nx + 2) * (ny + 2) * (nz + 2)],
    };
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                if selected(img.at(i, j, k)) {
                    let id = fine.idx(i + 1, j + 1, k + 1);
                    fine.v[id] = true;
                }
            }
        }
    }
    if opt.fill_holes && opt.labels.len() > 1 {
        return refuse("--fill-holes fills the holes of one label: a cavity between several would belong to none of them".into());
    }
    if let Some(v) = opt.min_component_volume {
        if !(v.is_finite() && v >= 0.0) {
            return refuse(format!("minimum component volume {v} m^3 is not a volume"));
        }
    }
    // 1b. Holes first (background the padded border does not reach, filled on
    // request), so a small component inside a cavity is filled with it, not dropped
    // and then filled; then the components of what there is.
    let t = Instant::now();
    let original = opt.fill_holes.then(|| fine.v.clone());
    let mut holes_filled = 0usize;
    if opt.fill_holes {
        let bg = Grid {
            n: fine.n,
            v: fine.v.iter().map(|&v| !v).collect(),
        };
        let (ids, sizes) = component_ids(&bg);
        // Index 0 is a padding corner: the outside.
        let outside = ids[0];
        holes_filled = sizes.len().saturating_sub(1);
        for (v, &c) in fine.v.iter_mut().zip(&ids) {
            if !*v && c != outside {
                *v = true;
            }
        }
    }
    let t_holes = t.elapsed().as_secs_f64();
    let (comp, sizes) = component_ids(&fine);
    let components = sizes.len();
    let largest = (0..sizes.len()).max_by_key(|&c| sizes[c]).unwrap_or(0);
    let min_voxels = opt
        .min_component_volume
        .map_or(0.0, |v| v / img.voxel_volume());
    let keep: Vec<bool> = (0..sizes.len())
        .map(|c| (!opt.largest_component || c == largest) && sizes[c] as f64 >= min_voxels)
        .collect();
    let components_kept = keep.iter().filter(|&&k| k).count();
    if components_kept == 0 {
        return refuse(format!(
            "no component of {} holds the minimum volume of {:.4e} m^3 (the largest holds {:.4e} m^3)",
            labels_name(&opt.labels),
            opt.min_component_volume.unwrap_or(0.0),
            sizes[largest] as f64 * img.voxel_volume()
        ));
    }
    for (v, &c) in fine.v.iter_mut().zip(&comp) {
        *v = *v && keep[c as usize];
    }
    drop(comp);
    let kept = fine.v.iter().filter(|&&v| v).count();
    // Of what is kept, the label's own voxels and the filled ones.
    let label_kept = match &original {
        Some(o) => fine.v.iter().zip(o).filter(|(&v, &o)| v && o).count(),
        None => kept,
    };
    let filled = kept - label_kept;
    drop(original);
    let label_volume = label_kept as f64 * img.voxel_volume();
    let mut stages = vec![Stage {
        name: match (opt.largest_component, opt.min_component_volume) {
            (true, _) => "label (largest component)".into(),
            (false, Some(v)) => format!(
                "label ({components_kept} of {components} components of {:.1} mm^3 or more)",
                v * 1e9
            ),
            (false, None) => "label".into(),
        },
        volume: label_volume,
        volume_error: 0.0,
        seconds: t0.elapsed().as_secs_f64() - t_holes,
    }];
    if opt.fill_holes {
        stages.push(Stage {
            name: format!("{holes_filled} holes filled (+{filled} voxels kept)"),
            volume: kept as f64 * img.voxel_volume(),
            volume_error: filled as f64 / label_kept as f64,
            seconds: t_holes,
        });
    }
    // 1c. Parts thinner than the target edge: what an opening by a ball of half the
    // edge removes.
    let t = Instant::now();
    let edge = opt.target_edge.unwrap_or_else(|| img.min_spacing());
    let mut mask = vec![false; nx * ny * nz];
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                mask[i + nx * (j + ny * k)] = fine.v[fine.idx(i + 1, j + 1, k + 1)];
            }
        }
    }
    let super::morphology::Thin { parts: thin, gaps } =
        super::morphology::thin_parts(&mask, img.dims, img.spacing(), edge / 2.0);
    let thin_gap_volume = gaps.iter().filter(|&&g| g).count() as f64 * img.voxel_volume();
    let thin_voxels = thin.iter().filter(|&&t| t).count();
    let thin_volume = thin_voxels as f64 * img.voxel_volume();
    let thin_removed = opt.thin_parts == ThinParts::Remove && thin_voxels > 0;
    // The voxels the level set may disagree with: the thin parts and gaps. One label
    // only ([`LevelSetKind::Consistent`]); with the union's field alone consistent and
    // the labels' own smoothed, a tetrahedron's aspect ratio passes 4 on the same
    // three labels.
    let exempt: Option<Vec<bool>> = (opt.level_set == LevelSetKind::Consistent
        && opt.labels.len() == 1)
        .then(|| thin.iter().zip(&gaps).map(|(t, g)| *t || *g).collect());
    let exempt = exempt.as_deref();
    let mut kept = kept;
    if thin_removed {
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let id = i + nx * (j + ny * k);
                    if thin[id] {
                        mask[id] = false;
                        let g = fine.idx(i + 1, j + 1, k + 1);
                        fine.v[g] = false;
                    }
                }
            }
        }
        kept -= thin_voxels;
        stages.push(Stage {
            name: format!("parts thinner than {:.3} mm removed", edge * 1e3),
            volume: kept as f64 * img.voxel_volume(),
            volume_error: -(thin_voxels as f64) / (kept + thin_voxels) as f64,
            seconds: t.elapsed().as_secs_f64(),
        });
    }
    let target_volume = kept as f64 * img.voxel_volume();
    if kept == 0 {
        return refuse(format!(
            "every part of {} is thinner than the target edge {:.3} mm: choose a smaller target edge or --thin-parts keep",
            labels_name(&opt.labels),
            edge * 1e3
        ));
    }
    // 1d. Several labels, --thin-parts remove: each label's own thin parts where the
    // union is not thin go to the neighbouring label.
    let relabelled;
    let (img, thin_reassigned) = if opt.thin_parts == ThinParts::Remove && opt.labels.len() > 1 {
        let t = Instant::now();
        let (im, moves) = reassign_thin_parts(img, opt, &fine, edge);
        if !moves.is_empty() {
            stages.push(Stage {
                name: format!(
                    "each label's parts thinner than {:.3} mm given to its neighbour ({})",
                    edge * 1e3,
                    moves
                        .iter()
                        .map(|m| format!("{} -> {}: {:.3} mm^3", m.from, m.to, m.volume * 1e9))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
                volume: target_volume,
                volume_error: 0.0,
                seconds: t.elapsed().as_secs_f64(),
            });
        }
        if let Some(&l) = opt
            .labels
            .iter()
            .find(|&&l| !kept_label_mask(&im, &fine, l).contains(&true))
        {
            return refuse(format!(
                "label {l} is thinner than the target edge {:.3} mm everywhere: --thin-parts remove would give all of it to its neighbours; choose a smaller target edge or --thin-parts keep",
                edge * 1e3
            ));
        }
        relabelled = im;
        (&relabelled, moves)
    } else {
        (img, Vec::new())
    };
    let thin_kept = if thin_removed { None } else { Some(&thin[..]) };
    let faces = label_faces(img, &fine, thin_kept, &gaps);
    let refine = opt.surface_tolerance.map(|tol_vox| Refine {
        faces: &faces,
        tol_vox,
    });
    // Several labels: the union's mesh cut along the interfaces, at the lattice's
    // edge or, when refined, at half of it before the coarsening.
    let cut_at = |m: TetMesh, h: f64, iso: f64, stages: &mut Vec<Stage>| {
        cut_labels(img, opt, &fine, m, h, iso, true, stages)
    };
    let cut: Option<&CutFn> = (opt.labels.len() > 1).then_some(&cut_at);
    let (mesh, voxels, stuffing, refinement, refined_cut) = match opt.method {
        Method::Voxels => {
            let (m, r) = voxel_mesh(img, opt, &fine, target_volume, &mut stages)?;
            (m, Some(r), None, None, None)
        }
        Method::Stuffing => {
            let s = stuffed_mesh(img, opt, mask, exempt, edge, kept, refine, cut, &mut stages)?;
            (s.mesh, None, Some(s.summary), s.refinement, s.cut)
        }
    };
    // Regions: one label tags every tetrahedron; several are cut apart.
    let (mesh, regions, region_cut) = if let Some((mut regions, cut)) = refined_cut {
        recount_regions(&mut regions, &mesh);
        (mesh, regions, Some(cut))
    } else if opt.labels.len() == 1 {
        let n = mesh.tets.len();
        let name = mesh_name(img, opt);
        (
            mesh.with_regions(vec![opt.labels[0] as u32; n], &name)?,
            Vec::new(),
            None,
        )
    } else {
        let iso = stuffing.as_ref().map_or(0.5, |s| s.iso);
        let (m, regions, cut) = cut_labels(img, opt, &fine, mesh, edge, iso, false, &mut stages)?;
        (m, regions, Some(cut))
    };
    let (mesh, grading) = match opt.max_edge {
        Some(hm) if hm > edge && refinement.is_none() => {
            let t = Instant::now();
            let locked = boundary_nodes(&mesh);
            let (mut nodes, mut tets, mut tags) = (mesh.nodes, mesh.tets, mesh.regions);
            let g = crate::mesh::coarsen::coarsen(
                &mut nodes, &mut tets, &mut tags, &locked, edge, hm, GRADING,
            );
            let name = mesh_name(img, opt);
            let m = TetMesh::new(nodes, tets, &name)?.with_regions(tags, &name)?;
            stages.push(Stage::new(
                format!(
                    "graded: interior up to {:.3} mm ({} collapses, {} -> {} tets)",
                    hm * 1e3,
                    g.collapses,
                    g.tets_before,
                    g.tets_after
                ),
                m.volume(),
                target_volume,
                t.elapsed().as_secs_f64(),
            ));
            (m, Some(g))
        }
        _ => (mesh, None),
    };
    let mut regions = regions;
    if grading.is_some() {
        recount_regions(&mut regions, &mesh);
    }
    let interface_distance = (opt.labels.len() > 1)
        .then(|| interface_distance(img, opt, &fine, &mesh, edge, &mut regions));
    let t = Instant::now();
    let surface_distance = surface_distance(img, &faces, &mesh);
    let mesh_volume = mesh.volume();
    let report = MeshingReport {
        method: opt.method,
        label_voxels: count,
        label_volume,
        components,
        dropped_component_volume: (count - label_kept) as f64 * img.voxel_volume(),
        components_kept,
        holes_filled_volume: filled as f64 * img.voxel_volume(),
        holes_filled,
        thin_volume,
        thin_removed,
        thin_reassigned,
        thin_gap_volume,
        mesh_volume,
        volume_error: mesh_volume / target_volume - 1.0,
        volume_error_vs_label: mesh_volume / label_volume - 1.0,
        stages,
        surface_distance,
        min_dihedral_histogram: crate::mesh::quality::min_dihedral_histogram(&mesh),
        voxels,
        stuffing,
        regions,
        region_cut,
        grading,
        refinement,
        interface_distance,
    };
    tracing::debug!("surface distance in {:.2} s", t.elapsed().as_secs_f64());
    Ok((mesh, report))
}

/// At most this many rounds of [`reassign_thin_parts`].
const THIN_REASSIGN_ROUNDS: usize = 8;

/// Several labels, [`ThinParts::Remove`]: each label's parts thinner than `edge`
/// (an opening of that label alone by a ball of half the edge, as
/// [`RegionReport::thin_volume`] finds them) that lie inside the union, which is not
/// thin there (the union's own thin parts are already out of `fine`): a finger of
/// one organ into its neighbour, an island of one inside the other, a one-voxel
/// layer of one over the other. Removing them would leave a hole in the union, so
/// they are given to the neighbouring label instead: in passes (each on the labels
/// as the last pass left them, so the order of the voxels does not matter), a thin
/// voxel with face neighbours of other selected labels takes the label most of
/// them have (a tie: the smaller label), and a strand is taken from its sides
/// inwards. A thin voxel with no other label anywhere near (none reached it) keeps
/// its label. Then again on the new labels (a voxel moves once at most), for up to
/// [`THIN_REASSIGN_ROUNDS`] rounds. Returns the image relabelled and what moved, per pair of labels.
fn reassign_thin_parts(
    img: &LabelImage,
    opt: &MeshOptions,
    fine: &Grid,
    edge: f64,
) -> (LabelImage, Vec<ThinMove>) {
    let [nx, ny, nz] = img.dims;
    let mut out = img.clone();
    let kept = |v: usize| {
        let (i, j, k) = (v % nx, (v / nx) % ny, v / (nx * ny));
        fine.v[fine.idx(i + 1, j + 1, k + 1)]
    };
    let mut moved: Vec<ThinMove> = Vec::new();
    // A voxel moves once at most, so the rounds end; each round looks for thin
    // parts again, on the labels as the last one left them (a finger given away can
    // leave a thin neck behind).
    let mut frozen = vec![false; nx * ny * nz];
    let mut is_pending = vec![false; nx * ny * nz];
    for _round in 0..THIN_REASSIGN_ROUNDS {
        // Thin voxels not yet given away, with the label they had.
        let mut pending: Vec<(usize, i64)> = Vec::new();
        for &l in &opt.labels {
            let mask = kept_label_mask(&out, fine, l);
            let parts =
                super::morphology::thin_parts(&mask, img.dims, img.spacing(), edge / 2.0).parts;
            pending.extend(
                parts
                    .iter()
                    .enumerate()
                    .filter(|&(v, &p)| p && !frozen[v])
                    .map(|(v, _)| (v, l)),
            );
        }
        for &(v, _) in &pending {
            is_pending[v] = true;
        }
        let before = moved.iter().map(|m| m.voxels).sum::<usize>();
        loop {
            let mut give = Vec::new();
            for &(v, l) in &pending {
                let (i, j, k) = (v % nx, (v / nx) % ny, v / (nx * ny));
                let mut counts: Vec<(i64, usize)> = Vec::new();
                let mut look = |w: usize| {
                    let m = out.labels[w];
                    if m != l && !is_pending[w] && opt.labels.contains(&m) && kept(w) {
                        match counts.iter_mut().find(|(x, _)| *x == m) {
                            Some(c) => c.1 += 1,
                            None => counts.push((m, 1)),
                        }
                    }
                };
                if i > 0 {
                    look(v - 1);
                }
                if i + 1 < nx {
                    look(v + 1);
                }
                if j > 0 {
                    look(v - nx);
                }
                if j + 1 < ny {
                    look(v + nx);
                }
                if k > 0 {
                    look(v - nx * ny);
                }
                if k + 1 < nz {
                    look(v + nx * ny);
                }
                if let Some(&(to, _)) = counts
                    .iter()
                    .max_by(|a, b| a.1.cmp(&b.1).then(b.0.cmp(&a.0)))
                {
                    give.push((v, l, to));
                }
            }
            if give.is_empty() {
                break;
            }
            for &(v, from, to) in &give {
                out.labels[v] = to;
                is_pending[v] = false;
                frozen[v] = true;
                match moved.iter_mut().find(|m| m.from == from && m.to == to) {
                    Some(m) => m.voxels += 1,
                    None => moved.push(ThinMove {
                        from,
                        to,
                        voxels: 1,
                        volume: 0.0,
                    }),
                }
            }
            pending.retain(|&(v, _)| is_pending[v]);
        }
        for &(v, _) in &pending {
            is_pending[v] = false;
        }
        if moved.iter().map(|m| m.voxels).sum::<usize>() == before {
            break;
        }
    }
    for m in &mut moved {
        m.volume = m.voxels as f64 * img.voxel_volume();
    }
    moved.sort_by_key(|m| (m.from, m.to));
    (out, moved)
}

/// The voxels of label `l` kept in `fine` (after the component choices), unpadded.
fn kept_label_mask(img: &LabelImage, fine: &Grid, l: i64) -> Vec<bool> {
    let [nx, ny, nz] = img.dims;
    let mut mask = vec![false; nx * ny * nz];
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                mask[i + nx * (j + ny * k)] =
                    fine.v[fine.idx(i + 1, j + 1, k + 1)] && img.at(i, j, k) == l;
            }
        }
    }
    mask
}

/// Each region's tetrahedra, volume and volume error counted on `mesh` (after the
/// cut, grading or the refinement's coarsening).
fn recount_regions(regions: &mut [RegionReport], mesh: &TetMesh) {
    for r in regions.iter_mut() {
        r.tets = 0;
        r.mesh_volume = 0.0;
    }
    for (tet, &tag) in mesh.tets.iter().zip(&mesh.regions) {
        if let Some(r) = regions.iter_mut().find(|r| r.label == tag as i64) {
            let p = tet.map(|v| mesh.nodes[v as usize]);
            r.tets += 1;
            r.mesh_volume += tet_volume(&p[0], &p[1], &p[2], &p[3]);
        }
    }
    for r in regions.iter_mut() {
        r.volume_error = r.mesh_volume / r.label_volume - 1.0;
    }
}

/// The nodes grading must not move: the surface's and those of the interfaces
/// between regions.
fn boundary_nodes(m: &TetMesh) -> Vec<bool> {
    let mut out = vec![false; m.nodes.len()];
    for &v in &m.surface_nodes {
        out[v as usize] = true;
    }
    for (f, _) in m.interfaces() {
        for v in f {
            out[v as usize] = true;
        }
    }
    out
}

/// The mesh's source name: the image and its labels.
fn mesh_name(img: &LabelImage, opt: &MeshOptions) -> String {
    format!("{} {}", img.source, labels_name(&opt.labels))
}

/// Several labels: the stuffed union `mesh` cut along the interfaces between them
/// ([`super::regions`]), each label's indicator smoothed as the union's was, and the
/// per-label volumes against their voxels kept in `fine`.
/// `own_volumes`: each region aims at its label's volume (the refinement, whose
/// coarsening gives the regions with an outer surface theirs back and leaves the
/// enclosed ones as cut); else at its share of the union mesh's volume.
#[allow(clippy::too_many_arguments)]
fn cut_labels(
    img: &LabelImage,
    opt: &MeshOptions,
    fine: &Grid,
    mesh: TetMesh,
    h: f64,
    iso: f64,
    own_volumes: bool,
    stages: &mut Vec<Stage>,
) -> Result<(TetMesh, Vec<RegionReport>, super::regions::RegionCutReport), ImageError> {
    let t = Instant::now();
    let [nx, ny, nz] = img.dims;
    let mut sets = Vec::with_capacity(opt.labels.len());
    let mut union = vec![false; nx * ny * nz];
    let mut volumes = Vec::with_capacity(opt.labels.len());
    for &l in &opt.labels {
        let mask = kept_label_mask(img, fine, l);
        volumes.push(mask.iter().filter(|&&m| m).count() as f64 * img.voxel_volume());
        for (u, m) in union.iter_mut().zip(&mask) {
            *u |= *m;
        }
        // The smoothed indicators alone ([`LevelSetKind::Consistent`]: one label only).
        sets.push(LevelSet::new(img, &mask, [opt.sigma; 3], None));
    }
    let mut whole = LevelSet::new(img, &union, [opt.sigma; 3], None);
    drop(union);
    whole.iso = iso;
    if let Some(k) = volumes.iter().position(|&v| v == 0.0) {
        return Err(image_error(
            img,
            format!(
                "label {} keeps no voxels after the component and thin-part choices",
                opt.labels[k]
            ),
        ));
    }
    let tags: Vec<u32> = opt.labels.iter().map(|&l| l as u32).collect();
    let name = mesh_name(img, opt);
    // The regions share the union mesh's volume (its surface is fixed): each aims at
    // its label's share of it.
    let share = if own_volumes {
        1.0
    } else {
        mesh.volume() / volumes.iter().sum::<f64>()
    };
    let euler = mesh.surface_euler_characteristic();
    // One cut with the labels' indicators weighted by `exp(bias)`: the mesh and each
    // region's volume error against its share.
    let run = |bias: &[f64]| {
        let w: Vec<f64> = bias.iter().map(|b| b.exp()).collect();
        let s = |p: &Vec3, out: &mut [f64]| {
            for ((o, ls), w) in out.iter_mut().zip(&sets).zip(&w) {
                *o = ls.smoothed(p) * w;
            }
        };
        let cut = super::regions::cut_regions(
            mesh.nodes.clone(),
            mesh.tets.clone(),
            &tags,
            &s,
            &|p| whole.value(p),
            h,
        );
        let mut vol = vec![0.0; tags.len()];
        for (tet, &k) in cut.tets.iter().zip(&cut.region) {
            let p = tet.map(|v| cut.nodes[v as usize]);
            vol[k] += tet_volume(&p[0], &p[1], &p[2], &p[3]);
        }
        let err: Vec<f64> = vol
            .iter()
            .zip(&volumes)
            .map(|(v, l)| v / (l * share) - 1.0)
            .collect();
        (cut, err)
    };
    // The interfaces keep each label's volume as the level keeps the union's: each
    // label's indicator is weighted, one secant per label on the log of its weight
    // and its own volume error, the largest label's weight held at 1 (a common weight
    // changes nothing). A small organ inside a large one loses volume to the chords of
    // its curved interface otherwise, as the union's surface would at the 1/2 level. A
    // weight, unlike an offset, cannot make a label win where its indicator is 0.
    let reference = (0..tags.len())
        .max_by(|&a, &b| volumes[a].total_cmp(&volumes[b]))
        .unwrap_or(0);
    let worst = |e: &[f64]| {
        e.iter()
            .enumerate()
            .filter(|(k, _)| *k != reference)
            .fold(0.0f64, |a, (_, x)| a.max(x.abs()))
    };
    let mut bias = vec![0.0; tags.len()];
    let (mut cut, mut err) = run(&bias);
    let mut passes = 1;
    let (mut b0, mut e0) = (bias.clone(), err.clone());
    let mut best = worst(&err);
    let clamp = |k: usize, b: f64| {
        if k == reference {
            0.0
        } else {
            b.clamp(-1.5, 1.5)
        }
    };
    let mut next: Vec<f64> = (0..tags.len()).map(|k| clamp(k, -4.0 * err[k])).collect();
    while best > 1e-3 && passes < 6 {
        let (c1, e1) = run(&next);
        passes += 1;
        if worst(&e1) < best {
            best = worst(&e1);
            cut = c1;
            err = e1.clone();
            bias = next.clone();
        }
        let step: Vec<f64> = (0..tags.len())
            .map(|k| {
                let de = e1[k] - e0[k];
                if de.abs() < 1e-12 {
                    next[k]
                } else {
                    clamp(k, next[k] - e1[k] * (next[k] - b0[k]) / de)
                }
            })
            .collect();
        (b0, e0) = (next, e1);
        next = step;
    }
    let region_tags = cut.region.iter().map(|&k| tags[k]).collect();
    let mesh = TetMesh::new(cut.nodes, cut.tets, &name)?.with_regions(region_tags, &name)?;
    // The cut splits faces, never adds one: the outer surface keeps its topology (a
    // pair of neighbours splitting a face two ways would leave a pocket).
    if mesh.surface_euler_characteristic() != euler {
        return Err(image_error(
            img,
            format!(
                "the interface cut changed the surface's Euler characteristic from {euler} to {} (a bug: please report it with this image)",
                mesh.surface_euler_characteristic()
            ),
        ));
    }
    let mut regions: Vec<RegionReport> = opt
        .labels
        .iter()
        .zip(&volumes)
        .map(|(&label, &v)| RegionReport {
            label,
            label_volume: v,
            tets: 0,
            mesh_volume: 0.0,
            volume_error: 0.0,
            thin_volume: 0.0,
        })
        .collect();
    recount_regions(&mut regions, &mesh);
    let _ = err;
    let mut report = cut.report;
    report.bias = bias;
    report.passes = passes;
    stages.push(Stage::new(
        format!(
            "cut along the label interfaces ({} snapped, {} tets cut, {} junctions, {passes} pass{})",
            report.snapped,
            report.cut_tets,
            report.junction_tets,
            if passes == 1 { "" } else { "es" }
        ),
        mesh.volume(),
        volumes.iter().sum::<f64>(),
        t.elapsed().as_secs_f64(),
    ));
    Ok((mesh, regions, report))
}

/// The voxel face centred at fractional index `c`, normal to `axis`, as two
/// triangles in world coordinates.
fn voxel_face(
    img: &LabelImage,
    c: [f64; 3],
    axis: usize,
    verts: &mut Vec<nalgebra::Point3<f64>>,
    tris: &mut Vec<[u32; 3]>,
) {
    let (u, w) = ((axis + 1) % 3, (axis + 2) % 3);
    let base = verts.len() as u32;
    for (du, dw) in [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)] {
        let mut p = c;
        p[u] += du;
        p[w] += dw;
        verts.push(nalgebra::Point3::from(img.world(p[0], p[1], p[2])));
    }
    tris.push([base, base + 1, base + 2]);
    tris.push([base, base + 2, base + 3]);
}

/// [`InterfaceDistance`] between the mesh's interfaces and the voxel faces between two
/// different labels of `opt.labels` (both voxels kept in `fine`); each region's
/// [`RegionReport::thin_volume`] at the target edge `edge`.
fn interface_distance(
    img: &LabelImage,
    opt: &MeshOptions,
    fine: &Grid,
    mesh: &TetMesh,
    edge: f64,
    regions: &mut [RegionReport],
) -> InterfaceDistance {
    use nalgebra::{Isometry3, Point3};
    use parry3d_f64::query::PointQuery;
    use parry3d_f64::shape::TriMesh;
    let unit = img.min_spacing();
    let [nx, ny, nz] = img.dims;
    let label = |i: usize, j: usize, k: usize| -> Option<i64> {
        let l = img.at(i, j, k);
        (fine.v[fine.idx(i + 1, j + 1, k + 1)] && opt.labels.contains(&l)).then_some(l)
    };
    // Each label's parts thinner than the edge, by the opening the union's use.
    let mut thin = vec![false; nx * ny * nz];
    for r in regions.iter_mut() {
        let mask = kept_label_mask(img, fine, r.label);
        let parts = super::morphology::thin_parts(&mask, img.dims, img.spacing(), edge / 2.0).parts;
        let mut n = 0usize;
        for (t, p) in thin.iter_mut().zip(&parts) {
            if *p {
                *t = true;
                n += 1;
            }
        }
        r.thin_volume = n as f64 * img.voxel_volume();
    }
    let (mut centres, mut verts, mut tris) = (Vec::new(), Vec::new(), Vec::new());
    let mut in_thin = Vec::new();
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let Some(a) = label(i, j, k) else { continue };
                for axis in 0..3 {
                    let mut q = [i, j, k];
                    q[axis] += 1;
                    if q[axis] >= img.dims[axis] {
                        continue;
                    }
                    match label(q[0], q[1], q[2]) {
                        Some(b) if b != a => {}
                        _ => continue,
                    }
                    let mut c = [i as f64, j as f64, k as f64];
                    c[axis] += 0.5;
                    centres.push(Point3::from(img.world(c[0], c[1], c[2])));
                    in_thin
                        .push(thin[i + nx * (j + ny * k)] || thin[q[0] + nx * (q[1] + ny * q[2])]);
                    voxel_face(img, c, axis, &mut verts, &mut tris);
                }
            }
        }
    }
    let faces: Vec<[u32; 3]> = mesh.interfaces().into_iter().map(|(f, _)| f).collect();
    let mut on: Vec<u32> = faces.iter().flatten().copied().collect();
    on.sort_unstable();
    on.dedup();
    on.retain(|v| mesh.surface_nodes.binary_search(v).is_err());
    let pts: Vec<Point3<f64>> = mesh.nodes.iter().map(|p| Point3::from(*p)).collect();
    let (Ok(mesh_tm), Ok(label_tm)) = (TriMesh::new(pts, faces), TriMesh::new(verts, tris)) else {
        return InterfaceDistance::default();
    };
    let id = Isometry3::identity();
    let stats = |d: &mut dyn Iterator<Item = f64>| {
        let (mut sum, mut max, mut n) = (0.0, 0.0f64, 0usize);
        for x in d {
            sum += x;
            max = max.max(x);
            n += 1;
        }
        (sum / n.max(1) as f64 / unit, max / unit)
    };
    let to_mesh: Vec<f64> = centres
        .iter()
        .map(|c| mesh_tm.distance_to_point(&id, c, false))
        .collect();
    let (_, with_thin) = stats(&mut to_mesh.iter().copied());
    let (lm, lx) = stats(
        &mut to_mesh
            .iter()
            .zip(&in_thin)
            .filter(|(_, &t)| !t)
            .map(|(d, _)| *d),
    );
    let (ml, mx) =
        stats(&mut on.iter().map(|&v| {
            label_tm.distance_to_point(&id, &Point3::from(mesh.nodes[v as usize]), false)
        }));
    InterfaceDistance {
        label_to_mesh_mean: lm,
        label_to_mesh_max: lx,
        label_to_mesh_max_with_thin: with_thin,
        mesh_to_label_mean: ml,
        mesh_to_label_max: mx,
    }
}

/// The voxel method: resample, repair, Kuhn split, smooth.
fn voxel_mesh(
    img: &LabelImage,
    opt: &MeshOptions,
    fine: &Grid,
    label_volume: f64,
    stages: &mut Vec<Stage>,
) -> Result<(TetMesh, VoxelReport), ImageError> {
    let t0 = Instant::now();
    let [nx, ny, nz] = img.dims;
    // 2. Resampling factor.
    let min_edge = img.min_spacing();
    // (The target edge was checked to be positive and finite.)
    let f = opt
        .target_edge
        .map_or(1, |t| ((t / min_edge).round() as usize).max(1));
    let cd = [nx.div_ceil(f), ny.div_ceil(f), nz.div_ceil(f)];
    // Padded coarse grid (one empty layer all round).
    let mut g = Grid {
        n: [cd[0] + 2, cd[1] + 2, cd[2] + 2],
        v: vec![false; (cd[0] + 2) * (cd[1] + 2) * (cd[2] + 2)],
    };
    for ck in 0..cd[2] {
        for cj in 0..cd[1] {
            for ci in 0..cd[0] {
                let (mut inside, mut total) = (0usize, 0usize);
                for k in ck * f..((ck + 1) * f).min(nz) {
                    for j in cj * f..((cj + 1) * f).min(ny) {
                        for i in ci * f..((ci + 1) * f).min(nx) {
                            total += 1;
                            inside += fine.v[fine.idx(i + 1, j + 1, k + 1)] as usize;
                        }
                    }
                }
                if 2 * inside >= total && inside > 0 {
                    let id = g.idx(ci + 1, cj + 1, ck + 1);
                    g.v[id] = true;
                }
            }
        }
    }
    if !g.v.iter().any(|&v| v) {
        return Err(ImageError::LabelAbsent {
            path: img.source.clone(),
            label: opt.labels[0],
            present: format!(
                "label {} vanishes at the target edge length (factor {f})",
                opt.labels[0]
            ),
        });
    }
    // 3. Repair.
    let table = critical_table();
    let mut repaired = 0;
    for _round in 0..64 {
        let mut changed = 0;
        for k in 0..g.n[2] - 1 {
            for j in 0..g.n[1] - 1 {
                for i in 0..g.n[0] - 1 {
                    let mut cfg = 0usize;
                    for b in 0..8 {
                        if g.v[g.idx(i + (b & 1), j + ((b >> 1) & 1), k + ((b >> 2) & 1))] {
                            cfg |= 1 << b;
                        }
                    }
                    if cfg != 0 && table[cfg] {
                        for b in 0..8 {
                            let id = g.idx(i + (b & 1), j + ((b >> 1) & 1), k + ((b >> 2) & 1));
                            if !g.v[id] {
                                g.v[id] = true;
                                changed += 1;
                            }
                        }
                    }
                }
            }
        }
        repaired += changed;
        if changed == 0 {
            break;
        }
    }
    // The repair may have reached the padding; a filled padding voxel is still inside
    // the padded grid (its corners exist), so nothing is lost.
    // 4. Nodes at voxel corners, tetrahedra by the Kuhn split.
    let cn = [g.n[0] + 1, g.n[1] + 1, g.n[2] + 1];
    let corner = |i: usize, j: usize, k: usize| i + cn[0] * (j + cn[1] * k);
    let mut node_of = vec![u32::MAX; cn[0] * cn[1] * cn[2]];
    let mut nodes: Vec<Vec3> = Vec::new();
    let mut index_pos: Vec<Vec3> = Vec::new();
    let mut tets: Vec<[u32; 4]> = Vec::new();
    let mut meshed = 0;
    // Corner (I, J, K) of the padded coarse grid sits at fine index f (I - 1) - 1/2.
    let world = |ci: usize, cj: usize, ck: usize| {
        let fi = |c: usize| f as f64 * (c as f64 - 1.0) - 0.5;
        img.world(fi(ci), fi(cj), fi(ck))
    };
    for k in 0..g.n[2] {
        for j in 0..g.n[1] {
            for i in 0..g.n[0] {
                if !g.v[g.idx(i, j, k)] {
                    continue;
                }
                meshed += 1;
                let mut ids = [0u32; 8];
                for (b, id) in ids.iter_mut().enumerate() {
                    let (a, bb, c) = (i + (b & 1), j + ((b >> 1) & 1), k + ((b >> 2) & 1));
                    let slot = &mut node_of[corner(a, bb, c)];
                    if *slot == u32::MAX {
                        *slot = nodes.len() as u32;
                        nodes.push(world(a, bb, c));
                        index_pos.push(Vec3::new(a as f64, bb as f64, c as f64));
                    }
                    *id = *slot;
                }
                for t in KUHN {
                    let mut tet = t.map(|b| ids[b]);
                    let p = tet.map(|v| index_pos[v as usize]);
                    if tet_volume(&p[0], &p[1], &p[2], &p[3]) < 0.0 {
                        tet.swap(2, 3);
                    }
                    tets.push(tet);
                }
            }
        }
    }
    let mut mesh = TetMesh::new(nodes, tets, &mesh_name(img, opt))?;
    let mut stage = |name: &str, volume: f64, t: &mut Instant| {
        stages.push(Stage {
            name: name.into(),
            volume,
            volume_error: volume / label_volume - 1.0,
            seconds: t.elapsed().as_secs_f64(),
        });
        *t = Instant::now();
    };
    let mut t = t0;
    stage(
        &format!("resampled by {f}, repaired (+{repaired} voxels)"),
        (meshed * f * f * f) as f64 * img.voxel_volume(),
        &mut t,
    );
    stage("Kuhn split of the voxels", mesh.volume(), &mut t);
    // 5. Taubin smoothing of the surface nodes.
    let rejected = smooth(&mut mesh, opt.smooth_iterations);
    let mesh = TetMesh::new(mesh.nodes, mesh.tets, &mesh_name(img, opt))?;
    stage(
        &format!("Taubin smoothing ({} iterations)", opt.smooth_iterations),
        mesh.volume(),
        &mut t,
    );
    let report = VoxelReport {
        resample_factor: f,
        meshed_voxels: meshed,
        repaired_voxels: repaired,
        rejected_moves: rejected,
    };
    Ok((mesh, report))
}

/// What the local refinement needs: the label's faces and the tolerance (voxels).
#[derive(Clone, Copy)]
struct Refine<'a> {
    faces: &'a LabelFaces,
    tol_vox: f64,
}

/// Stuffing: the smoothed indicator's level set (made consistent with the label but
/// at the `exempt` voxels, when given), meshed by a BCC lattice at the target edge; unless the level is given, it is chosen so the mesh's volume is the
/// label's (a first guess from the sampled field, then secant steps on the mesh's own
/// volume, within `[0.25, 0.75]`). With `refine`, the local refinement follows
/// where that mesh strays (the module docs); the mesh returned is then the refined one.
#[allow(clippy::too_many_arguments)]
fn stuffed_mesh(
    img: &LabelImage,
    opt: &MeshOptions,
    mask: Vec<bool>,
    exempt: Option<&[bool]>,
    h: f64,
    kept: usize,
    refine: Option<Refine>,
    cut: Option<&CutFn>,
    stages: &mut Vec<Stage>,
) -> Result<Stuffed, ImageError> {
    let mut t = Instant::now();
    let label_volume = kept as f64 * img.voxel_volume();
    let sigma = opt.sigma;
    let mut ls = LevelSet::new(img, &mask, [sigma; 3], exempt);
    drop(mask);
    let (first, chosen) = match opt.iso {
        Some(iso) => (iso, false),
        None => (ls.iso_for_count(kept).clamp(0.25, 0.75), true),
    };
    stages.push(Stage::new(
        format!(
            "level set (Gaussian sigma {sigma} voxels{}, sampled at iso {first:.4})",
            if exempt.is_some() {
                ", consistent with the label"
            } else {
                ""
            }
        ),
        ls.sampled_volume(first),
        label_volume,
        t.elapsed().as_secs_f64(),
    ));
    t = Instant::now();
    let (lo, hi) = ls.bounds(img);
    let name = mesh_name(img, opt);
    let mut build = |iso: f64,
                     h: f64|
     -> Result<(TetMesh, super::stuffing::StuffingReport), ImageError> {
        ls.iso = iso;
        let super::stuffing::Stuffed {
            nodes,
            tets,
            report: rep,
        } = super::stuffing::stuff(|p| ls.value(p), lo, hi, h).map_err(|e| image_error(img, e))?;
        if tets.is_empty() {
            return Err(image_error(
                img,
                format!(
                    "{} leaves no tetrahedron at a target edge of {:.3} mm (iso {iso:.3}): choose a smaller target edge",
                    labels_name(&opt.labels),
                    h * 1e3
                ),
            ));
        }
        Ok((TetMesh::new(nodes, tets, &name)?, rep))
    };
    let (mut mesh, mut rep) = build(first, h)?;
    let mut iso = first;
    let mut passes = 1;
    if chosen {
        // Secant on v(iso) = mesh volume / label volume - 1 (decreasing in iso).
        let err = |m: &TetMesh| m.volume() / label_volume - 1.0;
        let (mut x0, mut e0) = (iso, err(&mesh));
        let mut best = e0.abs();
        let mut x1 = (iso + if e0 > 0.0 { 0.03 } else { -0.03 }).clamp(0.25, 0.75);
        while best > 1e-3 && passes < 6 && x1 != x0 {
            // A probe that fails (a thin label emptied at a high level) ends the search
            // with the best mesh so far.
            let Ok((m, r)) = build(x1, h) else {
                break;
            };
            passes += 1;
            let e1 = err(&m);
            if e1.abs() < best {
                best = e1.abs();
                mesh = m;
                rep = r;
                iso = x1;
            }
            if e1 == e0 {
                break;
            }
            let x2 = (x1 - e1 * (x1 - x0) / (e1 - e0)).clamp(0.25, 0.75);
            (x0, e0, x1) = (x1, e1, x2);
        }
    }
    stages.push(Stage::new(
        format!(
            "isosurface stuffing (BCC lattice {:.3} mm, iso {iso:.4}, {passes} pass{})",
            h * 1e3,
            if passes == 1 { "" } else { "es" }
        ),
        mesh.volume(),
        label_volume,
        t.elapsed().as_secs_f64(),
    ));
    let summary = StuffingSummary {
        sigma,
        level_set: if exempt.is_some() {
            LevelSetKind::Consistent
        } else {
            LevelSetKind::Gaussian
        },
        iso,
        iso_chosen: chosen,
        passes,
        lattice: rep,
    };
    // Local refinement: the same level set and level at half the edge (one pass; the
    // volume is put back after the coarsening), coarsened back under the guard.
    let lattice = |mesh: TetMesh, summary: StuffingSummary| Stuffed {
        mesh,
        summary,
        refinement: None,
        cut: None,
    };
    let Some(Refine { faces, tol_vox }) = refine else {
        return Ok(lattice(mesh, summary));
    };
    let d = surface_distance(img, faces, &mesh);
    if d.label_to_mesh_max <= tol_vox {
        return Ok(lattice(mesh, summary));
    }
    // The lattice's mesh is kept, with a stage saying why.
    let not_refined = |stages: &mut Vec<Stage>, mesh: &TetMesh, why: String| {
        stages.push(Stage::new(
            format!("not refined: {why}"),
            mesh.volume(),
            label_volume,
            0.0,
        ));
    };
    let estimate = 8 * mesh.tets.len();
    if estimate > MAX_REFINE_TETS {
        let why = format!(
            "a face of the label lies {:.2} voxels from the lattice at {:.3} mm, but half the edge would make about {estimate} tetrahedra (mesher::MAX_REFINE_TETS {MAX_REFINE_TETS}); a larger target edge, or --surface-tolerance off",
            d.label_to_mesh_max,
            h * 1e3
        );
        not_refined(stages, &mesh, why);
        return Ok(lattice(mesh, summary));
    }
    let t = Instant::now();
    let (fine, fine_rep) = match build(iso, h / 2.0) {
        Ok(x) => x,
        Err(e) => {
            let why = format!("stuffing at {:.3} mm failed: {e}", h * 0.5e3);
            tracing::warn!("{why}");
            not_refined(stages, &mesh, why);
            return Ok(lattice(mesh, summary));
        }
    };
    let fine_tets = fine.tets.len();
    stages.push(Stage::new(
        format!(
            "local refinement: a face of the label {:.2} voxels from the lattice, stuffed again at {:.3} mm (iso {iso:.4})",
            d.label_to_mesh_max,
            h * 0.5e3
        ),
        fine.volume(),
        label_volume,
        t.elapsed().as_secs_f64(),
    ));
    // Several labels are cut apart at half the edge, and the coarsening keeps their
    // interfaces.
    let (fine, regions) = match cut {
        None => (fine, None),
        Some(cut) => match cut(fine, h / 2.0, iso, stages) {
            Ok((m, regions, report)) => (m, Some((regions, report))),
            Err(e) => {
                let why = format!("the cut at {:.3} mm failed: {e}", h * 0.5e3);
                tracing::warn!("{why}");
                not_refined(stages, &mesh, why);
                return Ok(lattice(mesh, summary));
            }
        },
    };
    let t = Instant::now();
    let regions_cut = regions.as_ref().map(|r| &r.0[..]);
    let (m, c) = match refine_coarsen(
        img,
        opt,
        Refine { faces, tol_vox },
        fine,
        h,
        label_volume,
        regions_cut,
    ) {
        Ok(x) => x,
        Err(e) => {
            let why = format!("the coarsened mesh is not valid: {e}");
            tracing::warn!("{why}");
            not_refined(stages, &mesh, why);
            return Ok(lattice(mesh, summary));
        }
    };
    stages.push(Stage::new(
        format!(
            "coarsened back to {:.3} mm within {tol_vox} voxels of the label ({} collapses, {} on the surface, {fine_tets} -> {} tets)",
            h * 1e3,
            c.collapses,
            c.surface_collapses,
            c.tets_after
        ),
        m.volume(),
        label_volume,
        t.elapsed().as_secs_f64(),
    ));
    let refinement = Refinement {
        uniform_label_to_mesh_max: d.label_to_mesh_max,
        uniform_tets: mesh.tets.len(),
        tolerance: tol_vox,
        fine_spacing: h / 2.0,
        fine_lattice: fine_rep,
        coarsening: c,
    };
    Ok(Stuffed {
        mesh: m,
        summary,
        refinement: Some(refinement),
        cut: regions,
    })
}

/// The cut of several labels' union mesh along their interfaces ([`cut_labels`]):
/// `(mesh, edge, iso, stages)` to the regions' mesh and reports.
type CutFn<'a> = dyn Fn(
        TetMesh,
        f64,
        f64,
        &mut Vec<Stage>,
    ) -> Result<(TetMesh, Vec<RegionReport>, super::regions::RegionCutReport), ImageError>
    + 'a;

/// What [`stuffed_mesh`] made.
struct Stuffed {
    mesh: TetMesh,
    summary: StuffingSummary,
    refinement: Option<Refinement>,
    /// Several labels, refined: the regions, cut at half the edge before the
    /// coarsening (their volumes as cut; the caller counts them again).
    cut: Option<(Vec<RegionReport>, super::regions::RegionCutReport)>,
}

/// The label's boundary faces (between a kept voxel of the padded mask and one that
/// is not): each face's centre, whether it belongs to a thin part or faces a thin
/// gap, and the faces as a triangle mesh (two triangles each).
struct LabelFaces {
    centres: Vec<Vec3>,
    in_thin: Vec<bool>,
    /// `None` when there are no faces.
    mesh: Option<parry3d_f64::shape::TriMesh>,
}

impl LabelFaces {
    /// Distance (m) from `p` to the label's boundary.
    fn distance(&self, p: &Vec3) -> f64 {
        use parry3d_f64::query::PointQuery;
        self.mesh.as_ref().map_or(f64::INFINITY, |m| {
            m.distance_to_local_point(&nalgebra::Point3::from(*p), false)
        })
    }
}

/// [`LabelFaces`] of `fine`; the faces of `thin` voxels (kept parts thinner than the
/// target edge) and the faces onto thin `gaps` are marked.
fn label_faces(img: &LabelImage, fine: &Grid, thin: Option<&[bool]>, gaps: &[bool]) -> LabelFaces {
    use nalgebra::Point3;
    let mut centres = Vec::new();
    let mut in_thin = Vec::new();
    let [nx, ny] = [img.dims[0], img.dims[1]];
    let mut verts: Vec<Point3<f64>> = Vec::new();
    let mut tris: Vec<[u32; 3]> = Vec::new();
    let [gx, gy, gz] = fine.n;
    for k in 1..gz - 1 {
        for j in 1..gy - 1 {
            for i in 1..gx - 1 {
                if !fine.v[fine.idx(i, j, k)] {
                    continue;
                }
                for axis in 0..3 {
                    for d in [-1i64, 1] {
                        let mut q = [i as i64, j as i64, k as i64];
                        q[axis] += d;
                        if fine.v[fine.idx(q[0] as usize, q[1] as usize, q[2] as usize)] {
                            continue;
                        }
                        // Image index of the voxel is (i, j, k) - 1; the face is half a
                        // voxel along the axis.
                        let mut c = [i as f64 - 1.0, j as f64 - 1.0, k as f64 - 1.0];
                        c[axis] += 0.5 * d as f64;
                        centres.push(img.world(c[0], c[1], c[2]));
                        let gap = (1..=img.dims[0]).contains(&(q[0] as usize))
                            && (1..=img.dims[1]).contains(&(q[1] as usize))
                            && (1..=img.dims[2]).contains(&(q[2] as usize))
                            && gaps[(q[0] as usize - 1)
                                + nx * ((q[1] as usize - 1) + ny * (q[2] as usize - 1))];
                        in_thin.push(
                            gap || thin.is_some_and(|t| t[(i - 1) + nx * ((j - 1) + ny * (k - 1))]),
                        );
                        voxel_face(img, c, axis, &mut verts, &mut tris);
                    }
                }
            }
        }
    }
    LabelFaces {
        centres,
        in_thin,
        mesh: parry3d_f64::shape::TriMesh::new(verts, tris).ok(),
    }
}

/// [`SurfaceDistance`] between `mesh` and the label's boundary `faces`; the faces of
/// thin parts and gaps count only in `label_to_mesh_max_with_thin`.
fn surface_distance(img: &LabelImage, faces: &LabelFaces, mesh: &TetMesh) -> SurfaceDistance {
    use nalgebra::{Isometry3, Point3};
    use parry3d_f64::query::PointQuery;
    use parry3d_f64::shape::TriMesh;
    let unit = img.min_spacing();
    let surf: Vec<Point3<f64>> = mesh.nodes.iter().map(|p| Point3::from(*p)).collect();
    let (Ok(mesh_tm), Some(_)) = (TriMesh::new(surf, mesh.surface.clone()), &faces.mesh) else {
        return SurfaceDistance::default();
    };
    let id = Isometry3::identity();
    let stats = |d: Vec<f64>| {
        let n = d.len().max(1) as f64;
        (
            d.iter().sum::<f64>() / n / unit,
            d.iter().fold(0.0f64, |a, &b| a.max(b)) / unit,
        )
    };
    let to_mesh: Vec<f64> = faces
        .centres
        .iter()
        .map(|c| mesh_tm.distance_to_point(&id, &Point3::from(*c), false))
        .collect();
    let (_, with_thin) = stats(to_mesh.clone());
    let (lm, lx) = stats(
        to_mesh
            .iter()
            .zip(&faces.in_thin)
            .filter(|(_, &t)| !t)
            .map(|(d, _)| *d)
            .collect(),
    );
    let (ml, mx) = stats(
        mesh.surface_nodes
            .iter()
            .map(|&v| faces.distance(&mesh.nodes[v as usize]))
            .collect(),
    );
    SurfaceDistance {
        label_to_mesh_mean: lm,
        label_to_mesh_max: lx,
        label_to_mesh_max_with_thin: with_thin,
        mesh_to_label_mean: ml,
        mesh_to_label_max: mx,
    }
}

/// The local refinement's second half: `fine` (stuffed at half the target edge `h`)
/// coarsened back to `h` at the surface (and up to `max_edge` inside, or `h`) wherever
/// its surface stays within `tol_vox` voxels of the label's boundary, both ways: every
/// face of the label beyond its thin parts and gaps within that of the surface, and
/// the new triangles within it of the faces ([`crate::mesh::coarsen::SurfaceGuard`]).
/// When `fine` has regions (several labels, cut at half the edge), the nodes of their
/// interfaces are locked: the interfaces keep the fine cut, and each tetrahedron its
/// region.
fn refine_coarsen(
    img: &LabelImage,
    opt: &MeshOptions,
    Refine { faces, tol_vox }: Refine,
    fine: TetMesh,
    h: f64,
    target_volume: f64,
    regions_cut: Option<&[RegionReport]>,
) -> Result<(TetMesh, crate::mesh::coarsen::CoarsenReport), ImageError> {
    // Each region's share of the target volume, by its voxels.
    let region_volumes: Vec<(u32, f64)> = regions_cut.map_or_else(Vec::new, |rs| {
        let sum: f64 = rs.iter().map(|r| r.label_volume).sum();
        rs.iter()
            .map(|r| (r.label as u32, r.label_volume * target_volume / sum))
            .collect()
    });
    let points: Vec<Vec3> = faces
        .centres
        .iter()
        .zip(&faces.in_thin)
        .filter(|(_, &t)| !t)
        .map(|(c, _)| *c)
        .collect();
    let distance = |p: &Vec3| faces.distance(p);
    let guard = crate::mesh::coarsen::SurfaceGuard {
        points: &points,
        tolerance: tol_vox * img.min_spacing(),
        distance: &distance,
        volume: Some(target_volume),
        region_volumes: &region_volumes,
    };
    // The interfaces between regions stay as cut: their nodes are those with
    // tetrahedra of two regions or more.
    let mut locked = vec![false; fine.nodes.len()];
    let regions = !fine.regions.is_empty();
    if regions {
        let mut first = vec![u32::MAX; fine.nodes.len()];
        for (t, &r) in fine.tets.iter().zip(&fine.regions) {
            for &v in t {
                let f = &mut first[v as usize];
                if *f == u32::MAX {
                    *f = r;
                } else if *f != r {
                    locked[v as usize] = true;
                }
            }
        }
    }
    let mut tags = if regions {
        fine.regions
    } else {
        vec![0u32; fine.tets.len()]
    };
    let (mut nodes, mut tets) = (fine.nodes, fine.tets);
    let h_max = opt.max_edge.unwrap_or(h).max(h);
    let c = crate::mesh::coarsen::coarsen_guarded(
        &mut nodes,
        &mut tets,
        &mut tags,
        &locked,
        h,
        h_max,
        GRADING,
        Some(&guard),
    );
    let name = mesh_name(img, opt);
    let m = TetMesh::new(nodes, tets, &name)?;
    let m = if regions {
        m.with_regions(tags, &name)?
    } else {
        m
    };
    Ok((m, c))
}

/// Number of 6-connected components and the mask of the largest.
/// The 6-connected components of `g`'s true voxels: each voxel's component
/// (`u32::MAX` for false voxels) and each component's voxel count.
fn component_ids(g: &Grid) -> (Vec<u32>, Vec<usize>) {
    let mut comp = vec![u32::MAX; g.v.len()];
    let mut sizes = Vec::new();
    let mut queue = VecDeque::new();
    for start in 0..g.v.len() {
        if !g.v[start] || comp[start] != u32::MAX {
            continue;
        }
        let id = sizes.len() as u32;
        let mut size = 0usize;
        comp[start] = id;
        queue.push_back(start);
        while let Some(c) = queue.pop_front() {
            size += 1;
            let i = c % g.n[0];
            let j = (c / g.n[0]) % g.n[1];
            let k = c / (g.n[0] * g.n[1]);
            let mut nb = |ii: usize, jj: usize, kk: usize| {
                let d = g.idx(ii, jj, kk);
                if g.v[d] && comp[d] == u32::MAX {
                    comp[d] = id;
                    queue.push_back(d);
                }
            };
            if i > 0 {
                nb(i - 1, j, k);
            }
            if i + 1 < g.n[0] {
                nb(i + 1, j, k);
            }
            if j > 0 {
                nb(i, j - 1, k);
            }
            if j + 1 < g.n[1] {
                nb(i, j + 1, k);
            }
            if k > 0 {
                nb(i, j, k - 1);
            }
            if k + 1 < g.n[2] {
                nb(i, j, k + 1);
            }
        }
        sizes.push(size);
    }
    (comp, sizes)
}

/// Smallest shape quality smoothing may leave.
const MIN_QUALITY: f64 = 0.3;

/// Taubin smoothing of the surface nodes with the quality guard; returns the number
/// of rejected moves.
fn smooth(mesh: &mut TetMesh, iterations: u32) -> usize {
    if iterations == 0 {
        return 0;
    }
    let n = mesh.nodes.len();
    let mut nbrs: Vec<Vec<u32>> = vec![Vec::new(); n];
    for f in &mesh.surface {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            nbrs[a as usize].push(b);
            nbrs[b as usize].push(a);
        }
    }
    for l in nbrs.iter_mut() {
        l.sort_unstable();
        l.dedup();
    }
    let mut node_tets: Vec<Vec<u32>> = vec![Vec::new(); n];
    for (t, tet) in mesh.tets.iter().enumerate() {
        for &v in tet {
            node_tets[v as usize].push(t as u32);
        }
    }
    let volume = |m: &TetMesh| m.volume();
    let target = volume(mesh);
    let mut rejected = 0;
    let guarded_move = |mesh: &mut TetMesh, vi: usize, new: Vec3| -> bool {
        let old = mesh.nodes[vi];
        mesh.nodes[vi] = new;
        let ok = node_tets[vi].iter().all(|&t| {
            let p = mesh.tets[t as usize].map(|u| mesh.nodes[u as usize]);
            crate::mesh::quality::shape_quality(&p) >= MIN_QUALITY
        });
        if !ok {
            mesh.nodes[vi] = old;
        }
        ok
    };
    let surface_nodes = mesh.surface_nodes.clone();
    for _ in 0..iterations {
        for factor in [0.5, -0.53] {
            for &v in &surface_nodes {
                let vi = v as usize;
                if nbrs[vi].is_empty() {
                    continue;
                }
                let avg: Vec3 = nbrs[vi]
                    .iter()
                    .map(|&u| mesh.nodes[u as usize])
                    .sum::<Vec3>()
                    / nbrs[vi].len() as f64;
                let old = mesh.nodes[vi];
                if !guarded_move(mesh, vi, old + (avg - old) * factor) {
                    rejected += 1;
                }
            }
        }
    }
    // Restore the voxel volume along the vertex normals.
    for _ in 0..6 {
        let dv = target - volume(mesh);
        if dv.abs() <= 1e-4 * target.abs() {
            break;
        }
        let mut normal = vec![Vec3::zeros(); n];
        let mut area = 0.0;
        for f in &mesh.surface {
            let [a, b, c] = f.map(|v| mesh.nodes[v as usize]);
            let cr = (b - a).cross(&(c - a));
            area += cr.norm() / 2.0;
            for &v in f {
                normal[v as usize] += cr / 6.0; // a third of the area vector each
            }
        }
        if area <= 0.0 {
            break;
        }
        let delta = dv / area;
        for &v in &surface_nodes {
            let vi = v as usize;
            let nv = normal[vi];
            let l = nv.norm();
            if l > 0.0 && !guarded_move(mesh, vi, mesh.nodes[vi] + nv / l * delta) {
                rejected += 1;
            }
        }
    }
    rejected
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    fn sphere(n: usize, r: f64, spacing: [f64; 3]) -> LabelImage {
        let c = (n as f64 - 1.0) / 2.0;
        let mut labels = vec![0i64; n * n * n];
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    let d = Vec3::new(
                        (i as f64 - c) * spacing[0],
                        (j as f64 - c) * spacing[1],
                        (k as f64 - c) * spacing[2],
                    );
                    if d.norm() <= r {
                        labels[i + n * (j + n * k)] = 3;
                    }
                }
            }
        }
        LabelImage {
            dims: [n; 3],
            labels,
            linear: Matrix3::from_diagonal(&Vec3::from(spacing)),
            origin: Vec3::zeros(),
            source: "sphere".into(),
        }
    }

    #[test]
    fn critical_configurations() {
        let t = critical_table();
        assert!(!t[0b0000_0001]); // one voxel
        assert!(!t[0b0000_0011]); // two face neighbours
        assert!(t[0b0000_1001]); // edge-diagonal in a face
        assert!(t[0b1000_0001]); // vertex-diagonal
        assert!(t[0b0111_1110]); // background vertex-diagonal
        assert!(!t[0b1111_1111]);
    }

    #[test]
    fn sphere_volume_and_validity() {
        let img = sphere(24, 10.0, [1.0, 1.0, 1.0]);
        for method in [Method::Voxels, Method::Stuffing] {
            let opt = MeshOptions {
                method,
                ..MeshOptions::new(3)
            };
            let (m, rep) = mesh_label(&img, &opt).unwrap();
            assert_eq!(m.surface_euler_characteristic(), 2);
            assert!(rep.volume_error.abs() < 0.03, "{rep:?}");
            let q = crate::mesh::quality::stats(&m);
            assert_eq!(q.inverted, 0);
            assert!(q.min_dihedral_deg > 10.0, "{q:?}");
        }
    }

    #[test]
    fn diagonal_voxels_are_repaired_into_a_manifold() {
        let mut labels = vec![0i64; 27];
        labels[0] = 1;
        labels[1 + 3 + 9] = 1; // touches voxel 0 only at a vertex
        let img = LabelImage {
            dims: [3; 3],
            labels,
            linear: Matrix3::identity(),
            origin: Vec3::zeros(),
            source: "diag".into(),
        };
        let (m, rep) = mesh_label(
            &img,
            &MeshOptions {
                smooth_iterations: 0,
                method: Method::Voxels,
                ..MeshOptions::new(1)
            },
        )
        .unwrap();
        assert!(rep.voxels.unwrap().repaired_voxels > 0);
        assert_eq!(m.surface_euler_characteristic(), 2);
    }

    #[test]
    fn absent_label_lists_the_present_ones() {
        let img = sphere(8, 3.0, [1.0; 3]);
        let e = mesh_label(&img, &MeshOptions::new(9))
            .unwrap_err()
            .to_string();
        assert!(e.contains("label 9 is absent") && e.contains("3 ("), "{e}");
    }
}
