//! Label maps (segmented medical images) and their conversion into simulation-ready
//! tetrahedral meshes: the seed's step 1, "three-dimensional reconstruction".
//!
//! Readers: NIfTI-1 (`.nii`, `.nii.gz`, through the `nifti` crate), VTK ImageData
//! (`.vti`, through `vtkio`, with the `Direction` attribute read from the file's
//! header) and NRRD (`.nrrd`, `.nhdr` with a detached data file; raw, gzip or ASCII
//! encoding; a small reader of our own since no maintained crate exists). Each returns
//! a [`LabelImage`] with the affine map from voxel indices to physical coordinates in
//! metres:
//!
//! - NIfTI: the sform if `sform_code > 0`, else the qform if `qform_code > 0` (the
//!   quaternion with `qfac` from `pixdim[0]`), else the pixel spacing alone; units from
//!   `xyzt_units` (metres, millimetres or micrometres; unknown is read as millimetres).
//! - VTI: `Origin`, `Spacing` and `Direction`, in millimetres unless told otherwise.
//! - NRRD: `space directions` and `space origin` (or `spacings`), in millimetres
//!   unless `space units` says otherwise.
//!
//! The mesher is in [`mesher`].

pub mod levelset;
pub mod mesher;
pub mod morphology;
mod nifti_reader;
mod nrrd;
pub mod regions;
pub mod stuffing;
mod vti;

use crate::mesh::Vec3;
use nalgebra::Matrix3;
use std::path::Path;

/// The most voxels an image may have (labels are kept as `i64`, so 2 GiB): a 512^3
/// scan has half as many. Checked against the header before anything is allocated.
pub const MAX_VOXELS: usize = 1 << 28;

/// Errors reading an image or meshing a label.
#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    /// The file could not be read.
    #[error("{path}: {msg}")]
    Io {
        /// File.
        path: String,
        /// What happened.
        msg: String,
    },
    /// The file's content is malformed or inconsistent.
    #[error("{path}: {msg}")]
    Format {
        /// File.
        path: String,
        /// What is wrong.
        msg: String,
    },
    /// The requested label has no voxel.
    #[error("{path}: label {label} is absent (labels present: {present})")]
    LabelAbsent {
        /// File.
        path: String,
        /// The label asked for.
        label: i64,
        /// The labels that are there.
        present: String,
    },
    /// The mesh built from the label failed validation.
    #[error("{0}")]
    Mesh(#[from] crate::mesh::MeshError),
}

pub(crate) fn fmt_err(path: &Path, msg: impl Into<String>) -> ImageError {
    ImageError::Format {
        path: path.display().to_string(),
        msg: msg.into(),
    }
}

pub(crate) fn io_err(path: &Path, e: impl std::fmt::Display) -> ImageError {
    ImageError::Io {
        path: path.display().to_string(),
        msg: e.to_string(),
    }
}

/// A 3-D label map: one integer label per voxel, x fastest.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelImage {
    /// Voxels along i, j, k.
    pub dims: [usize; 3],
    /// Labels, index `i + dims[0] (j + dims[1] k)`.
    pub labels: Vec<i64>,
    /// Linear part of the voxel-to-world map (columns: world step per index, metres).
    pub linear: Matrix3<f64>,
    /// World position (m) of the centre of voxel (0, 0, 0).
    pub origin: Vec3,
    /// Where the image came from.
    pub source: String,
}

impl LabelImage {
    /// The world position (m) of fractional voxel index `(i, j, k)` (voxel centres
    /// are at integer indices, so corners are at half-integers).
    pub fn world(&self, i: f64, j: f64, k: f64) -> Vec3 {
        self.origin + self.linear * Vec3::new(i, j, k)
    }

    /// Voxel edge lengths (m) along i, j, k.
    pub fn spacing(&self) -> [f64; 3] {
        [0, 1, 2].map(|c| self.linear.column(c).norm())
    }

    /// The smallest voxel edge (m).
    pub fn min_spacing(&self) -> f64 {
        self.spacing().into_iter().fold(f64::INFINITY, f64::min)
    }

    /// Volume of one voxel (m^3).
    pub fn voxel_volume(&self) -> f64 {
        self.linear.determinant().abs()
    }

    /// The label at `(i, j, k)`.
    pub fn at(&self, i: usize, j: usize, k: usize) -> i64 {
        self.labels[i + self.dims[0] * (j + self.dims[1] * k)]
    }

    /// Counts of each label present, ascending by label.
    pub fn histogram(&self) -> Vec<(i64, usize)> {
        let mut m = std::collections::BTreeMap::new();
        for &l in &self.labels {
            *m.entry(l).or_insert(0usize) += 1;
        }
        m.into_iter().collect()
    }

    fn check(&self, path: &Path) -> Result<(), ImageError> {
        if self.dims.contains(&0) {
            return Err(fmt_err(
                path,
                format!("image has an empty dimension {:?}", self.dims),
            ));
        }
        let n = self
            .dims
            .iter()
            .try_fold(1usize, |a, &d| a.checked_mul(d))
            .unwrap_or(usize::MAX);
        if self.labels.len() != n {
            return Err(fmt_err(
                path,
                format!(
                    "dimensions {:?} need {n} voxels, the data holds {}",
                    self.dims,
                    self.labels.len()
                ),
            ));
        }
        if !self
            .linear
            .iter()
            .chain(self.origin.iter())
            .all(|v| v.is_finite())
            || self.linear.determinant().abs() < 1e-30
        {
            return Err(fmt_err(
                path,
                format!(
                    "degenerate or non-finite voxel-to-world map {:?}",
                    self.linear
                ),
            ));
        }
        Ok(())
    }
}

/// The smallest and largest voxel index along each axis of the set voxels of `mask`
/// (image `dims`, x fastest); `None` when none is set.
pub fn mask_bounds(mask: &[bool], dims: [usize; 3]) -> Option<([usize; 3], [usize; 3])> {
    let (mut lo, mut hi) = ([usize::MAX; 3], [0usize; 3]);
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                if mask[i + dims[0] * (j + dims[1] * k)] {
                    for (c, x) in [i, j, k].into_iter().enumerate() {
                        lo[c] = lo[c].min(x);
                        hi[c] = hi[c].max(x);
                    }
                }
            }
        }
    }
    (lo[0] != usize::MAX).then_some((lo, hi))
}

/// Factor to metres of a length unit name (`m`, `mm`, `um`, `micron`; `None` for others).
pub fn unit_factor(name: &str) -> Option<f64> {
    match name.trim().trim_matches('"').to_ascii_lowercase().as_str() {
        "m" | "meter" | "meters" | "metre" | "metres" => Some(1.0),
        "cm" => Some(1e-2),
        "mm" | "millimeter" | "millimeters" | "millimetre" => Some(1e-3),
        "um" | "micron" | "microns" | "micrometer" => Some(1e-6),
        _ => None,
    }
}

/// Reads a label map by extension (`.nii`, `.nii.gz`, `.vti`, `.nrrd`, `.nhdr`).
/// `units_m` overrides the length unit of formats that do not store one (VTI) or that
/// say "unknown": metres per file unit (default millimetres, 1e-3).
pub fn read(path: impl AsRef<Path>, units_m: Option<f64>) -> Result<LabelImage, ImageError> {
    let path = path.as_ref();
    if !path.exists() {
        return Err(io_err(path, "no such file"));
    }
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let img = if name.ends_with(".nii") || name.ends_with(".nii.gz") {
        nifti_reader::read(path, units_m)?
    } else if name.ends_with(".vti") {
        vti::read(path, units_m.unwrap_or(1e-3))?
    } else if name.ends_with(".nrrd") || name.ends_with(".nhdr") {
        nrrd::read(path, units_m)?
    } else {
        return Err(fmt_err(
            path,
            "unsupported image format (expected .nii, .nii.gz, .vti, .nrrd or .nhdr)",
        ));
    };
    img.check(path)?;
    Ok(img)
}
