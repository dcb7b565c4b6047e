//! Triangle surface meshes (tool shapes): STL (ASCII or binary) and Wavefront OBJ.
//! Returns vertices and triangles; OBJ polygons are fan-triangulated, negative
//! (relative) indices are resolved, texture and normal indices are ignored.

use super::{io_err, parse_err};
use crate::mesh::{MeshError, Vec3};
use std::path::Path;

/// A triangle soup or indexed surface.
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceMesh {
    /// Vertex positions (in the file's units).
    pub vertices: Vec<Vec3>,
    /// Triangles (0-based vertex indices).
    pub triangles: Vec<[u32; 3]>,
}

/// Reads `.stl` or `.obj` by extension.
pub fn read(path: &Path) -> Result<SurfaceMesh, MeshError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let s = match ext.as_str() {
        "stl" => read_stl(path)?,
        "obj" => read_obj(path)?,
        _ => {
            return Err(MeshError::Unsupported {
                path: path.display().to_string(),
                what: format!("tool mesh extension '.{ext}' (expected .stl or .obj)"),
            })
        }
    };
    if s.triangles.is_empty() {
        return Err(parse_err(path, 0, "the surface has no triangles"));
    }
    if let Some(i) = s
        .vertices
        .iter()
        .position(|v| !v.iter().all(|c| c.is_finite()))
    {
        return Err(parse_err(
            path,
            0,
            format!("vertex {i} has a non-finite coordinate"),
        ));
    }
    Ok(s)
}

fn read_stl(path: &Path) -> Result<SurfaceMesh, MeshError> {
    let mut f = std::fs::File::open(path).map_err(|e| io_err(path, e))?;
    let m = stl_io::read_stl(&mut f).map_err(|e| parse_err(path, 0, format!("STL: {e}")))?;
    Ok(SurfaceMesh {
        vertices: m
            .vertices
            .iter()
            .map(|v| Vec3::new(v[0] as f64, v[1] as f64, v[2] as f64))
            .collect(),
        triangles: m
            .faces
            .iter()
            .map(|f| f.vertices.map(|i| i as u32))
            .collect(),
    })
}

fn read_obj(path: &Path) -> Result<SurfaceMesh, MeshError> {
    let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
    let mut s = SurfaceMesh {
        vertices: vec![],
        triangles: vec![],
    };
    for (ln, line) in text.lines().enumerate() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let c: Result<Vec<f64>, _> = it.take(3).map(str::parse).collect();
                match c {
                    Ok(c) if c.len() == 3 => s.vertices.push(Vec3::new(c[0], c[1], c[2])),
                    _ => return Err(parse_err(path, ln + 1, format!("bad vertex line '{line}'"))),
                }
            }
            Some("f") => {
                let mut idx = Vec::new();
                for tok in it {
                    let first = tok.split('/').next().unwrap_or("");
                    let i: i64 = first
                        .parse()
                        .map_err(|_| parse_err(path, ln + 1, format!("bad face index '{tok}'")))?;
                    let n = s.vertices.len() as i64;
                    let k = if i > 0 { i - 1 } else { n + i };
                    if k < 0 || k >= n {
                        return Err(parse_err(
                            path,
                            ln + 1,
                            format!("face index {i} out of range ({n} vertices so far)"),
                        ));
                    }
                    idx.push(k as u32);
                }
                if idx.len() < 3 {
                    return Err(parse_err(path, ln + 1, "a face needs at least 3 vertices"));
                }
                for k in 1..idx.len() - 1 {
                    s.triangles.push([idx[0], idx[k], idx[k + 1]]);
                }
            }
            _ => {}
        }
    }
    Ok(s)
}
