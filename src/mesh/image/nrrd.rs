//! NRRD label maps (`.nrrd` attached, `.nhdr` detached): a small reader of our own.
//!
//! Supported: `dimension: 3`; types `(u)int8/16/32/64` with their NRRD aliases,
//! `float`, `double`; encodings `raw`, `gzip`/`gz`, `ascii`/`text`; `endian`;
//! `space directions` + `space origin` (or `spacings`); `space units`; `data file`.

use super::{fmt_err, io_err, unit_factor, ImageError, LabelImage, MAX_VOXELS};
use crate::mesh::Vec3;
use nalgebra::Matrix3;
use std::io::Read;
use std::path::Path;

fn vector(path: &Path, s: &str) -> Result<Vec3, ImageError> {
    let t = s.trim().trim_start_matches('(').trim_end_matches(')');
    let v: Result<Vec<f64>, _> = t.split(',').map(|c| c.trim().parse::<f64>()).collect();
    match v {
        Ok(v) if v.len() == 3 => Ok(Vec3::new(v[0], v[1], v[2])),
        _ => Err(fmt_err(path, format!("bad vector '{s}'"))),
    }
}

pub(super) fn read(path: &Path, units_m: Option<f64>) -> Result<LabelImage, ImageError> {
    let bytes = std::fs::read(path).map_err(|e| io_err(path, e))?;
    if !bytes.starts_with(b"NRRD") {
        return Err(fmt_err(path, "not a NRRD file (no NRRD magic)"));
    }
    // Header: lines up to the first blank line.
    let mut pos = 0;
    let mut fields = std::collections::HashMap::new();
    let mut header_lines = 0;
    loop {
        let Some(end) = bytes[pos..].iter().position(|&b| b == b'\n') else {
            if bytes.len() > pos && !bytes[pos..].iter().all(|b| b.is_ascii_whitespace()) {
                let line = String::from_utf8_lossy(&bytes[pos..]).to_string();
                if let Some((k, v)) = line.split_once(':') {
                    fields.insert(
                        k.trim().to_ascii_lowercase(),
                        v.trim_start_matches('=').trim().to_string(),
                    );
                }
            }
            pos = bytes.len();
            break;
        };
        let line = String::from_utf8_lossy(&bytes[pos..pos + end])
            .trim_end_matches('\r')
            .to_string();
        pos += end + 1;
        header_lines += 1;
        if line.is_empty() {
            break;
        }
        if header_lines == 1 || line.starts_with('#') {
            continue;
        }
        if let Some((k, v)) = line.split_once(':') {
            fields.insert(
                k.trim().to_ascii_lowercase(),
                v.trim_start_matches('=').trim().to_string(),
            );
        } else {
            return Err(fmt_err(
                path,
                format!("header line {header_lines}: '{line}' is not 'field: value'"),
            ));
        }
    }
    let get = |k: &str| {
        fields
            .get(k)
            .ok_or_else(|| fmt_err(path, format!("header has no '{k}' field")))
    };
    let dim: usize = get("dimension")?
        .parse()
        .map_err(|_| fmt_err(path, "bad dimension"))?;
    if dim != 3 {
        return Err(fmt_err(
            path,
            format!("dimension {dim} (only 3 is supported)"),
        ));
    }
    let sizes: Result<Vec<usize>, _> = get("sizes")?.split_whitespace().map(str::parse).collect();
    let sizes = sizes.map_err(|_| fmt_err(path, "bad sizes"))?;
    if sizes.len() != 3 {
        return Err(fmt_err(
            path,
            format!("sizes has {} values for dimension 3", sizes.len()),
        ));
    }
    let ty = get("type")?.to_ascii_lowercase();
    let (width, kind) = match ty.as_str() {
        "signed char" | "int8" | "int8_t" => (1, 'i'),
        "uchar" | "unsigned char" | "uint8" | "uint8_t" => (1, 'u'),
        "short" | "short int" | "signed short" | "signed short int" | "int16" | "int16_t" => {
            (2, 'i')
        }
        "ushort" | "unsigned short" | "unsigned short int" | "uint16" | "uint16_t" => (2, 'u'),
        "int" | "signed int" | "int32" | "int32_t" => (4, 'i'),
        "uint" | "unsigned int" | "uint32" | "uint32_t" => (4, 'u'),
        "longlong" | "long long" | "int64" | "int64_t" => (8, 'i'),
        "ulonglong" | "unsigned long long" | "uint64" | "uint64_t" => (8, 'u'),
        "float" => (4, 'f'),
        "double" => (8, 'f'),
        o => return Err(fmt_err(path, format!("unsupported type '{o}'"))),
    };
    let big = fields.get("endian").map(|e| e == "big").unwrap_or(false);
    let encoding = fields
        .get("encoding")
        .cloned()
        .unwrap_or_else(|| "raw".into())
        .to_ascii_lowercase();
    let raw: Vec<u8> = match fields.get("data file").or(fields.get("datafile")) {
        Some(f) => {
            let p = path.parent().unwrap_or(Path::new(".")).join(f);
            // A device or a pipe (`/dev/zero`, a FIFO) would be read until memory
            // runs out, or forever: only a regular file is data.
            let meta = std::fs::metadata(&p).map_err(|e| io_err(&p, e))?;
            if !meta.is_file() {
                return Err(fmt_err(
                    path,
                    format!("data file '{f}' ({}) is not a regular file", p.display()),
                ));
            }
            std::fs::read(&p).map_err(|e| io_err(&p, e))?
        }
        None => bytes[pos..].to_vec(),
    };
    // Sizes are checked against the limit and against the data before anything is
    // allocated for them.
    let n = sizes
        .iter()
        .try_fold(1usize, |a, &s| a.checked_mul(s))
        .filter(|&n| n <= MAX_VOXELS)
        .ok_or_else(|| {
            fmt_err(
                path,
                format!("sizes {sizes:?}: more voxels than the limit of {MAX_VOXELS} (image::MAX_VOXELS)"),
            )
        })?;
    let need = n * width;
    let data = match encoding.as_str() {
        "raw" => raw,
        "gzip" | "gz" => {
            // Deflate shrinks data at most about 1032 times.
            let most = (raw.len() as u64).saturating_mul(1032);
            if need as u64 > most {
                return Err(fmt_err(
                    path,
                    format!(
                        "sizes {sizes:?} need {need} bytes of {ty}, more than the {} bytes of gzip data can hold",
                        raw.len()
                    ),
                ));
            }
            let mut out = Vec::new();
            flate2::read::MultiGzDecoder::new(&raw[..])
                .take(need as u64 + 1)
                .read_to_end(&mut out)
                .map_err(|e| fmt_err(path, format!("gzip data: {e}")))?;
            out
        }
        "ascii" | "text" | "txt" => {
            let text = String::from_utf8_lossy(&raw);
            let v: Result<Vec<f64>, _> = text.split_whitespace().map(str::parse::<f64>).collect();
            let v = v.map_err(|_| fmt_err(path, "ASCII data has a non-number"))?;
            if v.len() != n {
                return Err(fmt_err(
                    path,
                    format!(
                        "sizes {sizes:?} need {n} values, the data holds {}",
                        v.len()
                    ),
                ));
            }
            return finish(
                path,
                sizes,
                v.into_iter().map(|x| x.round() as i64).collect(),
                &fields,
                units_m,
            );
        }
        o => return Err(fmt_err(path, format!("unsupported encoding '{o}'"))),
    };
    if data.len() < need {
        return Err(fmt_err(
            path,
            format!(
                "truncated data: sizes {sizes:?} need {need} bytes of {ty}, the file holds {}",
                data.len()
            ),
        ));
    }
    let data = &data[data.len() - need..]; // NRRD allows a skipped prefix; data is at the end
    let labels = data
        .chunks_exact(width)
        .map(|c| {
            let mut b = [0u8; 8];
            if big {
                for (k, &x) in c.iter().rev().enumerate() {
                    b[k] = x;
                }
            } else {
                b[..width].copy_from_slice(c);
            }
            match (kind, width) {
                ('u', _) => u64::from_le_bytes(b) as i64,
                ('i', 1) => b[0] as i8 as i64,
                ('i', 2) => i16::from_le_bytes([b[0], b[1]]) as i64,
                ('i', 4) => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as i64,
                ('i', _) => i64::from_le_bytes(b),
                ('f', 4) => f32::from_le_bytes([b[0], b[1], b[2], b[3]]).round() as i64,
                _ => f64::from_le_bytes(b).round() as i64,
            }
        })
        .collect();
    finish(path, sizes, labels, &fields, units_m)
}

fn finish(
    path: &Path,
    sizes: Vec<usize>,
    labels: Vec<i64>,
    fields: &std::collections::HashMap<String, String>,
    units_m: Option<f64>,
) -> Result<LabelImage, ImageError> {
    let unit = match (units_m, fields.get("space units")) {
        (Some(u), _) => u,
        (None, Some(s)) => {
            let first = s.split_whitespace().next().unwrap_or("mm");
            unit_factor(first)
                .ok_or_else(|| fmt_err(path, format!("unknown space unit {first}")))?
        }
        (None, None) => 1e-3,
    };
    let linear = if let Some(sd) = fields.get("space directions") {
        let parts: Vec<&str> = sd
            .split(')')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .collect();
        if parts.len() != 3 {
            return Err(fmt_err(
                path,
                format!("space directions needs 3 vectors, got '{sd}'"),
            ));
        }
        let cols: Result<Vec<Vec3>, _> = parts.iter().map(|p| vector(path, p)).collect();
        let c = cols?;
        Matrix3::from_columns(&[c[0], c[1], c[2]])
    } else if let Some(sp) = fields.get("spacings") {
        let v: Result<Vec<f64>, _> = sp.split_whitespace().map(str::parse).collect();
        match v {
            Ok(v) if v.len() == 3 => Matrix3::from_diagonal(&Vec3::new(v[0], v[1], v[2])),
            _ => return Err(fmt_err(path, format!("bad spacings '{sp}'"))),
        }
    } else {
        Matrix3::identity()
    };
    let origin = match fields.get("space origin") {
        Some(o) => vector(path, o)?,
        None => Vec3::zeros(),
    };
    Ok(LabelImage {
        dims: [sizes[0], sizes[1], sizes[2]],
        labels,
        linear: linear * unit,
        origin: origin * unit,
        source: path.display().to_string(),
    })
}
