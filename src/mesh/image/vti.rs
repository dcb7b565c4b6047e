//! VTK XML ImageData (`.vti`) label maps through `vtkio`.

use super::{fmt_err, io_err, ImageError, LabelImage};
use crate::mesh::Vec3;
use nalgebra::Matrix3;
use std::path::Path;
use vtkio::model::{Attribute, DataSet, Extent};

/// The `Direction` attribute of the ImageData element (vtkio does not keep it).
fn direction(path: &Path) -> Result<Matrix3<f64>, ImageError> {
    use std::io::Read;
    let mut head = vec![0u8; 4096];
    let n = std::fs::File::open(path)
        .and_then(|mut f| f.read(&mut head))
        .map_err(|e| io_err(path, e))?;
    let text = String::from_utf8_lossy(&head[..n]);
    let Some(tag) = text.find("<ImageData") else {
        return Ok(Matrix3::identity());
    };
    let tag_text = &text[tag..text[tag..].find('>').map_or(text.len(), |e| tag + e)];
    let Some(p) = tag_text.find("Direction=\"") else {
        return Ok(Matrix3::identity());
    };
    let rest = &tag_text[p + 11..];
    let vals: Result<Vec<f64>, _> = rest[..rest.find('"').unwrap_or(rest.len())]
        .split_whitespace()
        .map(str::parse)
        .collect();
    match vals {
        Ok(v) if v.len() == 9 => Ok(Matrix3::from_row_slice(&v)),
        _ => Err(fmt_err(path, "ImageData Direction must be 9 numbers")),
    }
}

pub(super) fn read(path: &Path, unit: f64) -> Result<LabelImage, ImageError> {
    let dir = direction(path)?;
    // vtkio panics on some malformed files (a missing count, an offset past the
    // data): caught here and reported as the file's error.
    let panicked = |m: String| {
        fmt_err(
            path,
            format!("VTK: malformed file (the VTK reader failed: {m})"),
        )
    };
    let bytes = std::fs::read(path).map_err(|e| io_err(path, e))?;
    crate::mesh::io::vtk::check_compressed_headers(&bytes)
        .map_err(|m| fmt_err(path, format!("VTK: {m}")))?;
    let vtk = crate::mesh::io::catch_panic(|| -> Result<vtkio::Vtk, vtkio::Error> {
        let mut vtk = vtkio::Vtk::import(path)?;
        vtk.load_all_pieces()?;
        Ok(vtk)
    })
    .map_err(panicked)?
    .map_err(|e| fmt_err(path, format!("VTK: {e}")))?;
    let DataSet::ImageData {
        extent,
        origin,
        spacing,
        pieces,
        ..
    } = vtk.data
    else {
        return Err(fmt_err(path, "not an ImageData file"));
    };
    let ext = match extent {
        Extent::Ranges(r) => r,
        Extent::Dims(d) => [
            0..=(d[0].min(i32::MAX as u32) as i32 - 1),
            0..=(d[1].min(i32::MAX as u32) as i32 - 1),
            0..=(d[2].min(i32::MAX as u32) as i32 - 1),
        ],
    };
    let dims =
        [0, 1, 2].map(|a| (*ext[a].end() as i64 - *ext[a].start() as i64 + 1).max(0) as usize);
    let piece = pieces
        .into_iter()
        .next()
        .ok_or_else(|| fmt_err(path, "no piece"))?;
    let piece = crate::mesh::io::catch_panic(|| piece.into_loaded_piece_data(None))
        .map_err(panicked)?
        .map_err(|e| fmt_err(path, format!("VTK: {e}")))?;
    let arrays = piece.data.point.into_iter().chain(piece.data.cell);
    let mut labels = None;
    for a in arrays {
        if let Attribute::DataArray(da) = a {
            let v: Vec<f64> = da
                .data
                .cast_into()
                .ok_or_else(|| fmt_err(path, format!("array '{}' is not numeric", da.name)))?;
            labels = Some(
                v.into_iter()
                    .map(|x| x.round() as i64)
                    .collect::<Vec<i64>>(),
            );
            break;
        }
    }
    let labels = labels.ok_or_else(|| fmt_err(path, "the image has no data array"))?;
    let spacing = Vec3::new(spacing[0] as f64, spacing[1] as f64, spacing[2] as f64);
    let linear = dir * Matrix3::from_diagonal(&spacing) * unit;
    let start = Vec3::new(
        *ext[0].start() as f64,
        *ext[1].start() as f64,
        *ext[2].start() as f64,
    );
    let origin =
        (Vec3::new(origin[0] as f64, origin[1] as f64, origin[2] as f64) * unit) + linear * start;
    Ok(LabelImage {
        dims,
        labels,
        linear,
        origin,
        source: path.display().to_string(),
    })
}
