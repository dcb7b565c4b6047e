//! NIfTI-1 label maps through the `nifti` crate.

use super::{fmt_err, io_err, unit_factor, ImageError, LabelImage, MAX_VOXELS};
use crate::mesh::Vec3;
use nalgebra::{Matrix3, Quaternion, UnitQuaternion};
use nifti::{NiftiObject, NiftiVolume, RandomAccessNiftiVolume, ReaderOptions};
use std::path::Path;

pub(super) fn read(path: &Path, units_m: Option<f64>) -> Result<LabelImage, ImageError> {
    let obj = ReaderOptions::new()
        .read_file(path)
        .map_err(|e| io_err(path, format!("NIfTI: {e}")))?;
    let h = obj.header().clone();
    let vol = obj.into_volume();
    let d = vol.dim().to_vec();
    if d.len() < 3 || d.iter().skip(3).any(|&x| x > 1) {
        return Err(fmt_err(
            path,
            format!("expected a 3-D volume, dim is {d:?}"),
        ));
    }
    let dims = [d[0] as usize, d[1] as usize, d[2] as usize];
    let n: usize = dims.iter().product(); // at most 65535^3: no overflow
    if n > MAX_VOXELS {
        return Err(fmt_err(
            path,
            format!(
                "dim {dims:?}: {n} voxels, more than the limit of {MAX_VOXELS} (image::MAX_VOXELS)"
            ),
        ));
    }
    let mut labels = Vec::with_capacity(n);
    let mut idx = vec![0u16; d.len()];
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                idx[0] = i;
                idx[1] = j;
                idx[2] = k;
                let v = vol
                    .get_f64(&idx)
                    .map_err(|e| fmt_err(path, format!("voxel ({i}, {j}, {k}): {e}")))?;
                if !v.is_finite() {
                    return Err(fmt_err(
                        path,
                        format!("voxel ({i}, {j}, {k}) is {v}, not a label"),
                    ));
                }
                labels.push(v.round() as i64);
            }
        }
    }
    let unit = match h.xyzt_units & 7 {
        1 => 1.0,
        2 => 1e-3,
        3 => 1e-6,
        _ => units_m.or_else(|| unit_factor("mm")).unwrap_or(1e-3),
    };
    let unit = units_m.unwrap_or(unit);
    let (linear, origin) = if h.sform_code > 0 {
        let r = [h.srow_x, h.srow_y, h.srow_z];
        let m = Matrix3::from_fn(|row, col| r[row][col] as f64);
        (m, Vec3::new(r[0][3] as f64, r[1][3] as f64, r[2][3] as f64))
    } else if h.qform_code > 0 {
        let (b, c, dq) = (h.quatern_b as f64, h.quatern_c as f64, h.quatern_d as f64);
        let a = (1.0 - (b * b + c * c + dq * dq)).max(0.0).sqrt();
        let rot = UnitQuaternion::from_quaternion(Quaternion::new(a, b, c, dq))
            .to_rotation_matrix()
            .into_inner();
        let qfac = if h.pixdim[0] < 0.0 { -1.0 } else { 1.0 };
        let s = Matrix3::from_diagonal(&Vec3::new(
            h.pixdim[1] as f64,
            h.pixdim[2] as f64,
            qfac * h.pixdim[3] as f64,
        ));
        (
            rot * s,
            Vec3::new(h.quatern_x as f64, h.quatern_y as f64, h.quatern_z as f64),
        )
    } else {
        (
            Matrix3::from_diagonal(&Vec3::new(
                h.pixdim[1] as f64,
                h.pixdim[2] as f64,
                h.pixdim[3] as f64,
            )),
            Vec3::zeros(),
        )
    };
    Ok(LabelImage {
        dims,
        labels,
        linear: linear * unit,
        origin: origin * unit,
        source: path.display().to_string(),
    })
}
