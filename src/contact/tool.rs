//! Tool descriptions: shapes (built on parry) and contact parameters.
//!
//! Shapes are given in the tool's own frame, in metres. Parry's conventions apply:
//! capsules, cylinders and cones have their axis along local `y`, centred at the
//! origin; a cone's apex is at `+y`.

use crate::mesh::io::surface;
use crate::mesh::Vec3;
use nalgebra::Point3;
use parry3d_f64::shape::{SharedShape, TriMeshFlags};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A tool's shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ShapeSpec {
    /// A sphere.
    Ball {
        /// Radius (m).
        radius: f64,
    },
    /// A capsule along local y.
    Capsule {
        /// Half the length of the segment (m).
        half_height: f64,
        /// Radius (m).
        radius: f64,
    },
    /// A cylinder along local y.
    Cylinder {
        /// Half height (m).
        half_height: f64,
        /// Radius (m).
        radius: f64,
    },
    /// A box.
    Cuboid {
        /// Half extents (m).
        half_extents: [f64; 3],
    },
    /// A cone along local y.
    Cone {
        /// Half height (m).
        half_height: f64,
        /// Base radius (m).
        radius: f64,
    },
    /// The convex hull of points.
    ConvexHull {
        /// Points in the tool frame (m).
        points: Vec<[f64; 3]>,
    },
    /// A closed triangle mesh from an STL or OBJ file (relative to the scene file).
    Mesh {
        /// File path.
        path: PathBuf,
        /// Factor from the file's units to metres.
        #[serde(default = "one")]
        scale: f64,
    },
}

fn one() -> f64 {
    1.0
}

/// Coulomb friction coefficients.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Friction {
    /// Static coefficient: tangential slip is cancelled while it is below
    /// `static_coefficient` times the normal correction.
    #[serde(rename = "static")]
    pub static_coefficient: f64,
    /// Kinetic coefficient: otherwise the slip is reduced by `kinetic_coefficient`
    /// times the normal correction.
    #[serde(rename = "kinetic")]
    pub kinetic_coefficient: f64,
}

/// Contact parameters of a tool.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactParams {
    /// XPBD compliance (m/N), the inverse of the contact stiffness; 0 is a rigid,
    /// exactly enforced contact.
    #[serde(default)]
    pub compliance: f64,
    /// Coulomb friction; none when omitted.
    #[serde(default)]
    pub friction: Option<Friction>,
    /// Distance (m) by which the broad phase looks beyond the tool.
    #[serde(default = "default_margin")]
    pub margin: f64,
    /// Largest displacement (m) contact may give one node in one iteration; bounds
    /// the response to a tool teleported deep into the tissue. Default: half the mean
    /// edge length of the mesh.
    #[serde(default)]
    pub max_push: Option<f64>,
    /// Cut-off (Hz) of the first-order low-pass on the haptic output; the raw force
    /// is always reported too.
    #[serde(default)]
    pub filter_hz: Option<f64>,
}

fn default_margin() -> f64 {
    1e-3
}

impl Default for ContactParams {
    fn default() -> Self {
        ContactParams {
            compliance: 0.0,
            friction: None,
            margin: default_margin(),
            max_push: None,
            filter_hz: None,
        }
    }
}

impl ShapeSpec {
    /// Builds the parry shape; `base` is the folder that relative mesh paths are
    /// resolved against. Returns the shape and whether it is a triangle mesh.
    pub fn build(&self, base: &Path) -> Result<(SharedShape, bool), String> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(format!("{name} must be a positive finite number, got {v}"))
            }
        };
        Ok(match self {
            ShapeSpec::Ball { radius } => (SharedShape::ball(pos("radius", *radius)?), false),
            ShapeSpec::Capsule {
                half_height,
                radius,
            } => (
                SharedShape::capsule_y(pos("half_height", *half_height)?, pos("radius", *radius)?),
                false,
            ),
            ShapeSpec::Cylinder {
                half_height,
                radius,
            } => (
                SharedShape::cylinder(pos("half_height", *half_height)?, pos("radius", *radius)?),
                false,
            ),
            ShapeSpec::Cone {
                half_height,
                radius,
            } => (
                SharedShape::cone(pos("half_height", *half_height)?, pos("radius", *radius)?),
                false,
            ),
            ShapeSpec::Cuboid { half_extents: h } => (
                SharedShape::cuboid(
                    pos("half_extents.x", h[0])?,
                    pos("half_extents.y", h[1])?,
                    pos("half_extents.z", h[2])?,
                ),
                false,
            ),
            ShapeSpec::ConvexHull { points } => {
                if points.iter().flatten().any(|c| !c.is_finite()) {
                    return Err("convex_hull has a non-finite point".into());
                }
                let pts: Vec<Point3<f64>> = points
                    .iter()
                    .map(|p| Point3::new(p[0], p[1], p[2]))
                    .collect();
                (
                    SharedShape::convex_hull(&pts)
                        .ok_or("convex_hull: the points span no volume")?,
                    false,
                )
            }
            ShapeSpec::Mesh { path, scale } => {
                let scale = pos("scale", *scale)?;
                let full = if path.is_absolute() {
                    path.clone()
                } else {
                    base.join(path)
                };
                let s = surface::read(&full).map_err(|e| e.to_string())?;
                // A coordinate below 1e-30 m is taken as zero: one below f64's
                // normal range (1e-320, found by tests/fuzz_smoke.rs) made parry's
                // bounding-volume tree divide by a subnormal extent and index its
                // bins with usize::MAX, a panic.
                let v: Vec<Point3<f64>> = s
                    .vertices
                    .iter()
                    .map(|p: &Vec3| {
                        Point3::from((p * scale).map(|c| if c.abs() < 1e-30 { 0.0 } else { c }))
                    })
                    .collect();
                let flags = TriMeshFlags::ORIENTED
                    | TriMeshFlags::MERGE_DUPLICATE_VERTICES
                    | TriMeshFlags::DELETE_DEGENERATE_TRIANGLES;
                (
                    SharedShape::trimesh_with_flags(v, s.triangles, flags)
                        .map_err(|e| format!("{}: {e:?}", full.display()))?,
                    true,
                )
            }
        })
    }
}
