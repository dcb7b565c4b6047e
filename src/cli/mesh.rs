//! `palpate mesh`: mesh files' quality, generated meshes, conversion, and meshes
//! from segmented images ([`palpate::mesh`]).

use clap::Subcommand;
use palpate::mesh::{io, quality};
use std::path::PathBuf;

/// `mesh from-image --mesher`.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Mesher {
    /// Isosurface stuffing of the smoothed label (BCC lattice, bounded angles).
    Stuffing,
    /// Kuhn split of the resampled voxels, Taubin-smoothed.
    Voxels,
}

/// `mesh from-image --surface-tolerance`: a number of voxels, or none.
#[derive(Clone, Copy, Debug)]
pub struct Tolerance(Option<f64>);

fn parse_tolerance(s: &str) -> Result<Tolerance, String> {
    if s == "off" {
        return Ok(Tolerance(None));
    }
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(Tolerance(Some(v))),
        _ => Err(format!(
            "expected a positive number of voxels or `off`, got `{s}`"
        )),
    }
}

/// `mesh from-image --thin-parts`.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum ThinPartsArg {
    /// Mesh them as well as the target edge allows.
    Keep,
    /// Remove them before meshing and keep the volume of the rest. Several labels:
    /// also each label's own thin parts inside the union (a finger of one into its
    /// neighbour), given to the neighbouring label, so the union keeps its shape.
    Remove,
}

/// `mesh from-image --level-set`.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum LevelSetArg {
    /// The smoothed label, agreeing with the label at every voxel centre.
    Consistent,
    /// The smoothed label alone.
    Gaussian,
}

#[derive(Subcommand)]
pub enum MeshCmd {
    /// Counts, volume, edge lengths and quality of a mesh file.
    Info {
        /// .msh, .node/.ele, .vtk or .vtu
        file: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Generate a box grid or an organ-like blob and write it (SI metres).
    Generate {
        /// `box` or `blob`.
        kind: String,
        /// Box: size x y z (m); blob: semi-axes (m).
        #[arg(long, value_delimiter = ',', num_args = 1.., default_values_t = [0.04, 0.03, 0.02])]
        size: Vec<f64>,
        /// Box: cells along x y z; blob: cells per axis (first value).
        #[arg(long, value_delimiter = ',', num_args = 1.., default_values_t = [7])]
        cells: Vec<usize>,
        /// Blob bend.
        #[arg(long, default_value_t = 0.2)]
        bend: f64,
        /// Tetrahedra per box cell (5 or 6).
        #[arg(long, default_value_t = 6)]
        split: u8,
        /// Output file.
        #[arg(long)]
        out: PathBuf,
    },
    /// Turn one label of a segmented image (.nii, .nii.gz, .vti, .nrrd, .nhdr), or
    /// several adjacent ones, into a tetrahedral mesh, and print each stage's volume
    /// and the mesh's quality.
    ///
    /// The default mesher, `stuffing`, smooths the label's indicator (Gaussian,
    /// `--sigma` voxels), takes the level that keeps the label's volume and fills it
    /// with a body-centred cubic lattice of the target edge, cut and warped to the
    /// boundary (isosurface stuffing: dihedral angles within 10.7 to 164.8 degrees).
    /// Where that lattice leaves a face of the label farther than
    /// `--surface-tolerance` from the mesh (a part it cut across), the label is
    /// stuffed at half the edge and coarsened back to the target edge wherever the
    /// surface stays within the tolerance: a mesh refined where the label needs it.
    /// `voxels` splits the (resampled) voxels into Kuhn tetrahedra and smooths them.
    ///
    /// Several labels (`--label 3,4`) are meshed as one: their union is stuffed, then
    /// cut along the interfaces between them, so adjacent organs share conforming
    /// faces (when refined, cut at half the edge, the interfaces kept as cut while
    /// the rest is coarsened, and each region's volume given back). Every tetrahedron is tagged with its label (Gmsh physical group, VTU
    /// `region` cell data), the tag a scene's `material.regions` refers to.
    FromImage {
        /// The label map.
        image: PathBuf,
        /// The label to mesh, or several, comma-separated (e.g. 3,4).
        #[arg(long, value_delimiter = ',', required = true)]
        label: Vec<i64>,
        /// Target edge length in millimetres (default: the smallest voxel edge). For
        /// stuffing, the lattice spacing (long edges; short edges are 0.87 of it),
        /// free of the voxel grid; for voxels, the resampling block.
        #[arg(long, value_name = "MM")]
        target_edge: Option<f64>,
        /// Grade the mesh: keep the target edge at the surface and the interfaces, and
        /// coarsen the interior by edge collapses up to this edge (millimetres; the
        /// target grows by half the distance from the boundary). Fewer tetrahedra for
        /// the same surface, or a fine target edge that keeps thin parts without
        /// paying for it inside.
        #[arg(long, value_name = "MM")]
        max_edge: Option<f64>,
        /// Keep only the largest connected component (the volume left out is reported).
        #[arg(long)]
        largest_component: bool,
        /// Leave out the connected components smaller than this (cubic millimetres;
        /// the volume left out is reported).
        #[arg(long, value_name = "MM3")]
        min_component: Option<f64>,
        /// Fill the holes: cavities of background the image's border does not reach
        /// (6-connected), e.g. vessels left out of an organ's label (one label only).
        #[arg(long)]
        fill_holes: bool,
        /// The mesher.
        #[arg(long, value_enum, default_value_t = Mesher::Stuffing)]
        mesher: Mesher,
        /// Stuffing: Gaussian smoothing of the label in voxels along each image axis (0: none).
        #[arg(long, value_name = "VOXELS", default_value_t = 1.0)]
        sigma: f64,
        /// Stuffing: the level set. `consistent`: the smoothed label, taken back to the
        /// label's own 1 or 0 at every voxel centre where the smoothing put it on the
        /// other side of 1/2 (but in thin parts and gaps), so one-voxel features stay
        /// (one label; several labels use the smoothed ones); `gaussian`: the smoothed
        /// label alone.
        #[arg(long, value_enum, default_value_t = LevelSetArg::Consistent)]
        level_set: LevelSetArg,
        /// Stuffing: the level of the smoothed label (0 to 1) taken as the boundary
        /// (default: the one that keeps the label's volume).
        #[arg(long, value_name = "LEVEL")]
        iso: Option<f64>,
        /// Parts of the label thinner than the target edge (found by an opening with a
        /// ball of half the edge; their volume is always reported).
        #[arg(long, value_enum, default_value_t = ThinPartsArg::Keep)]
        thin_parts: ThinPartsArg,
        /// Stuffing: refine locally where the lattice at the target edge
        /// leaves a face of the label (beyond its thin parts and gaps) farther than this
        /// from the mesh, in voxels (the smallest voxel edge): the label is stuffed at
        /// half the edge and coarsened back to the target edge wherever the surface
        /// stays within this of the label both ways (several labels: their union, cut
        /// along the interfaces at half the edge). `off`: never refine.
        #[arg(long, value_name = "VOXELS|off", default_value = "1.5", value_parser = parse_tolerance)]
        surface_tolerance: Tolerance,
        /// Voxels: Taubin smoothing iterations of the boundary.
        #[arg(long, default_value_t = 8)]
        smooth: u32,
        /// Length unit of the image when the file does not say (mm, m, um).
        #[arg(long)]
        units: Option<String>,
        /// Output mesh (.msh, .vtu, .vtk, .node).
        #[arg(long)]
        out: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Convert between formats (by extension).
    Convert {
        /// Input mesh.
        input: PathBuf,
        /// Output mesh.
        output: PathBuf,
        /// Write Gmsh .msh as binary.
        #[arg(long)]
        binary: bool,
    },
}

/// Runs a `palpate mesh` command.
pub fn run(cmd: MeshCmd) -> anyhow::Result<()> {
    match cmd {
        MeshCmd::Info { file, json } => {
            let m = io::read(&file)?;
            let s = quality::stats(&m);
            if json {
                outln!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                outln!("{}", file.display());
                outln!(
                    "  nodes {}  tetrahedra {}  edges {}  surface triangles {}  surface nodes {}",
                    s.nodes,
                    s.tets,
                    s.edges,
                    s.surface_triangles,
                    s.surface_nodes
                );
                outln!(
                    "  volume {:.6e} m^3 (from surface {:.6e}); surface Euler characteristic {}",
                    s.volume,
                    s.surface_volume,
                    s.euler_characteristic
                );
                outln!(
                    "  bounds [{:.4e}, {:.4e}, {:.4e}] .. [{:.4e}, {:.4e}, {:.4e}]",
                    s.bounds_min[0],
                    s.bounds_min[1],
                    s.bounds_min[2],
                    s.bounds_max[0],
                    s.bounds_max[1],
                    s.bounds_max[2]
                );
                outln!(
                    "  edge length min {:.4e}  mean {:.4e}  max {:.4e} m",
                    s.edge_min,
                    s.edge_mean,
                    s.edge_max
                );
                outln!("  dihedral angle min {:.2} max {:.2} deg; aspect ratio max {:.3} mean {:.3}; inverted {}", s.min_dihedral_deg, s.max_dihedral_deg, s.max_aspect_ratio, s.mean_aspect_ratio, s.inverted);
                if s.flipped_on_read {
                    outln!("  note: every tetrahedron had negative orientation in the file and was flipped on read");
                }
                if s.pinched_vertices > 0 {
                    outln!(
                        "  warning: the surface is pinched at {} vertices (not a 2-manifold there)",
                        s.pinched_vertices
                    );
                }
                for r in &s.regions {
                    outln!(
                        "  region {}: {} tets, volume {:.6e} m^3, {} surface triangles ({} on interfaces), dihedral min {:.2} deg, aspect max {:.3}{}",
                        r.tag,
                        r.tets,
                        r.volume,
                        r.surface_triangles,
                        r.interface_triangles,
                        r.min_dihedral_deg,
                        r.max_aspect_ratio,
                        match &r.not_manifold {
                            None => String::new(),
                            Some(e) => format!("; NOT a closed manifold: {e}"),
                        }
                    );
                }
            }
        }
        MeshCmd::Generate {
            kind,
            size,
            cells,
            bend,
            split,
            out,
        } => {
            use palpate::mesh::generate::{blob, box_grid, CellSplit};
            use palpate::mesh::Vec3;
            if size.len() != 3 {
                anyhow::bail!("--size takes 3 values x,y,z");
            }
            let sz = Vec3::new(size[0], size[1], size[2]);
            let m = match kind.as_str() {
                "box" => {
                    let c = match cells.as_slice() {
                        [n] => [*n; 3],
                        [a, b, c] => [*a, *b, *c],
                        _ => anyhow::bail!("--cells takes 1 or 3 values"),
                    };
                    let split = match split {
                        5 => CellSplit::Five,
                        6 => CellSplit::Six,
                        s => anyhow::bail!("--split {s}: expected 5 or 6"),
                    };
                    box_grid(Vec3::zeros(), sz, c, split)?
                }
                "blob" => blob(cells[0], sz, bend)?,
                k => anyhow::bail!("unknown generator '{k}' (expected box or blob)"),
            };
            io::write(&m, &out, None)?;
            eprintln!(
                "wrote {} ({} nodes, {} tetrahedra)",
                out.display(),
                m.nodes.len(),
                m.tets.len()
            );
        }
        MeshCmd::FromImage {
            image,
            label,
            target_edge,
            largest_component,
            max_edge,
            min_component,
            fill_holes,
            mesher: method,
            sigma,
            level_set,
            iso,
            thin_parts,
            surface_tolerance,
            smooth,
            units,
            out,
            json,
        } => {
            use palpate::mesh::image::{self, mesher};
            let units_m = match units.as_deref() {
                Some(u) => Some(
                    image::unit_factor(u)
                        .ok_or_else(|| anyhow::anyhow!("--units {u}: expected mm, m, cm or um"))?,
                ),
                None => None,
            };
            let t0 = std::time::Instant::now();
            let img = image::read(&image, units_m)?;
            let t_read = t0.elapsed().as_secs_f64();
            let opt = mesher::MeshOptions {
                labels: label.clone(),
                target_edge: target_edge.map(|mm| mm * 1e-3),
                largest_component,
                min_component_volume: min_component.map(|mm3| mm3 * 1e-9),
                max_edge: max_edge.map(|mm| mm * 1e-3),
                fill_holes,
                smooth_iterations: smooth,
                method: match method {
                    Mesher::Stuffing => mesher::Method::Stuffing,
                    Mesher::Voxels => mesher::Method::Voxels,
                },
                sigma,
                level_set: match level_set {
                    LevelSetArg::Consistent => mesher::LevelSetKind::Consistent,
                    LevelSetArg::Gaussian => mesher::LevelSetKind::Gaussian,
                },
                iso,
                thin_parts: match thin_parts {
                    ThinPartsArg::Keep => mesher::ThinParts::Keep,
                    ThinPartsArg::Remove => mesher::ThinParts::Remove,
                },
                surface_tolerance: surface_tolerance.0,
            };
            let (m, rep) = mesher::mesh_label(&img, &opt)?;
            let t_mesh = t0.elapsed().as_secs_f64() - t_read;
            io::write(&m, &out, None)?;
            let q = quality::stats(&m);
            if json {
                outln!(
                    "{}",
                    serde_json::to_string_pretty(
                        &serde_json::json!({ "image": image, "dims": img.dims, "meshing": rep, "quality": q, "read_s": t_read, "mesh_s": t_mesh, "out": out })
                    )?
                );
            } else {
                let names: Vec<String> = label.iter().map(|l| l.to_string()).collect();
                outln!(
                    "{}: {} x {} x {} voxels, label{} {}: {} voxels, {:.4e} m^3 in {} component(s)",
                    image.display(),
                    img.dims[0],
                    img.dims[1],
                    img.dims[2],
                    if label.len() > 1 { "s" } else { "" },
                    names.join(","),
                    rep.label_voxels,
                    rep.label_volume,
                    rep.components
                );
                for st in &rep.stages {
                    outln!(
                        "  {:<70} {:.4e} m^3 ({:+.2} %), {:.2} s",
                        st.name,
                        st.volume,
                        100.0 * st.volume_error,
                        st.seconds
                    );
                }
                outln!(
                    "  parts thinner than the target edge: {:.4e} m^3 ({:.2} % of the label), {}",
                    rep.thin_volume,
                    100.0 * rep.thin_volume / rep.label_volume,
                    if rep.thin_removed {
                        "removed"
                    } else if !rep.thin_reassigned.is_empty() {
                        "none removed (each label's own given to its neighbour, above)"
                    } else {
                        "kept (--thin-parts remove removes them)"
                    }
                );
                outln!("  gaps and cavities thinner than the target edge (the lattice closes them): {:.4e} m^3 ({:.2} % of the label)", rep.thin_gap_volume, 100.0 * rep.thin_gap_volume / rep.label_volume);
                if rep.dropped_component_volume > 0.0 {
                    outln!(
                        "  left out with the smaller components: {:.4e} m^3 ({} of {} components kept)",
                        rep.dropped_component_volume,
                        rep.components_kept,
                        rep.components
                    );
                }
                if let Some(g) = &rep.grading {
                    outln!("  graded: boundary edge {:.3} mm, interior up to {:.3} mm: {} collapses ({} refused for quality, {} for the link condition), {} -> {} tetrahedra", g.h * 1e3, g.h_max * 1e3, g.collapses, g.refused_quality, g.refused_topology, g.tets_before, g.tets_after);
                }
                if rep.holes_filled > 0 {
                    outln!(
                        "  holes filled: {} ({:.4e} m^3)",
                        rep.holes_filled,
                        rep.holes_filled_volume
                    );
                }
                if let Some(v) = &rep.voxels {
                    outln!("  resampled by {}, {} voxels meshed ({} added by the manifold repair), {} smoothing moves rejected", v.resample_factor, v.meshed_voxels, v.repaired_voxels, v.rejected_moves);
                }
                if let Some(st) = &rep.stuffing {
                    let l = &st.lattice;
                    outln!("  lattice: {} vertices, {} cut edges, {} vertices warped to the surface, {} flat tetrahedra left out, {} removed where parts touched along an edge ({:.3e} m^3)", l.lattice_vertices, l.cut_edges, l.warped, l.flat_dropped, l.nonmanifold_removed, l.nonmanifold_removed_volume);
                }
                if let Some(c) = &rep.region_cut {
                    outln!("  interfaces: {} nodes snapped ({} snaps refused), {} edges cut, {} tetrahedra cut, {} junctions of three or more labels; {} nodes moved by the improvement, worst aspect {:.2} -> {:.2}", c.snapped, c.snaps_refused, c.cut_edges, c.cut_tets, c.junction_tets, c.improved_nodes, c.worst_aspect_before, c.worst_aspect_after);
                }
                if let Some(d) = &rep.interface_distance {
                    outln!("  interfaces to the voxel faces between the labels (voxels): label to mesh mean {:.2} max {:.2} beyond each label's thin parts ({:.2} with them), mesh to label mean {:.2} max {:.2}", d.label_to_mesh_mean, d.label_to_mesh_max, d.label_to_mesh_max_with_thin, d.mesh_to_label_mean, d.mesh_to_label_max);
                }
                for r in &rep.regions {
                    outln!("  region {}: {} tetrahedra, {:.4e} m^3 ({:+.2} % of its voxels kept, {:.4e} m^3; {:.4e} m^3 of it in parts thinner than the edge)", r.label, r.tets, r.mesh_volume, 100.0 * r.volume_error, r.label_volume, r.thin_volume);
                }
                for r in &q.regions {
                    if let Some(e) = &r.not_manifold {
                        outln!("  warning: region {} is not a closed manifold: {e}", r.tag);
                    }
                }
                let d = &rep.surface_distance;
                outln!("  surface to the label's voxel boundary (voxels): label to mesh mean {:.2} max {:.2} ({:.2} with the thin parts and gaps), mesh to label mean {:.2} max {:.2}", d.label_to_mesh_mean, d.label_to_mesh_max, d.label_to_mesh_max_with_thin, d.mesh_to_label_mean, d.mesh_to_label_max);
                outln!(
                    "  tetrahedra by smallest dihedral angle (10-degree bins from 0): {:?}",
                    rep.min_dihedral_histogram
                );
                outln!("  mesh: {} nodes, {} tetrahedra, {} surface triangles; volume {:.4e} m^3 ({:+.2} % of the volume meshed, {:+.2} % of the label)", q.nodes, q.tets, q.surface_triangles, rep.mesh_volume, 100.0 * rep.volume_error, 100.0 * rep.volume_error_vs_label);
                outln!("  quality: min dihedral {:.2} deg, max aspect ratio {:.2}, inverted {}, surface Euler characteristic {}", q.min_dihedral_deg, q.max_aspect_ratio, q.inverted, q.euler_characteristic);
                outln!(
                    "  read {t_read:.2} s, meshed {t_mesh:.2} s; wrote {}",
                    out.display()
                );
            }
        }
        MeshCmd::Convert {
            input,
            output,
            binary,
        } => {
            let m = io::read(&input)?;
            let fmt = io::MeshFormat::from_path(&output)?;
            let fmt = if binary && fmt == io::MeshFormat::Msh {
                io::MeshFormat::MshBinary
            } else {
                fmt
            };
            io::write(&m, &output, Some(fmt))?;
            eprintln!(
                "wrote {} ({} nodes, {} tetrahedra)",
                output.display(),
                m.nodes.len(),
                m.tets.len()
            );
        }
    }
    Ok(())
}
