//! VTK unstructured grids through `vtkio`: legacy `.vtk` (ASCII or binary) and XML
//! `.vtu` (inline raw, base64 or zlib-compressed data; a parallel file's pieces are
//! loaded too). Tetra cells (type 10) are kept; other cells are skipped.
//!
//! [`write_vtu`] also writes point data (displacement, velocity, ...) so that any
//! simulated frame can be opened in ParaView.
//!
//! Regions ([`TetMesh::regions`]) are the cell data array `region` (Int32), written
//! whenever a mesh has them; on read, the first of the cell arrays `region`,
//! `gmsh:physical` (meshio's name for Gmsh physical groups) and `CellEntityIds`
//! (Slicer's and VTK's) that a file has.

use super::{catch_panic, io_err};
use crate::mesh::{MeshError, TetMesh, Vec3};
use std::path::Path;
use vtkio::model::{
    Attribute, Attributes, ByteOrder, CellType, Cells, DataSet, ElementType, IOBuffer, Piece,
    UnstructuredGridPiece, Version, VertexNumbers, Vtk,
};

fn vtk_err(path: &Path, e: impl std::fmt::Display) -> MeshError {
    MeshError::Parse {
        path: path.display().to_string(),
        line: 0,
        msg: format!("VTK: {e}"),
    }
}

/// The most bytes one compressed data array of a VTK XML file may declare it holds
/// uncompressed (4 GiB): checked, with the bound deflate puts on what the file's own
/// bytes can expand to, before `vtkio` allocates it.
pub const MAX_DECOMPRESSED_BYTES: u64 = 1 << 32;

/// Standard base64, as VTK writes it, without insisting on padding; `None` on any
/// other byte.
fn base64_decode(text: &[u8]) -> Option<Vec<u8>> {
    use base64::engine::{DecodePaddingMode, GeneralPurpose, GeneralPurposeConfig};
    use base64::Engine;
    const VTK: GeneralPurpose = GeneralPurpose::new(
        &base64::alphabet::STANDARD,
        GeneralPurposeConfig::new()
            .with_decode_padding_mode(DecodePaddingMode::Indifferent)
            .with_decode_allow_trailing_bits(true),
    );
    VTK.decode(text).ok()
}

/// The value of attribute `name` in the tag text `tag` (`name="value"`).
fn attribute<'a>(tag: &'a str, name: &str) -> Option<&'a str> {
    let mut from = 0;
    while let Some(i) = tag[from..].find(name) {
        let at = from + i;
        let before = tag[..at].chars().next_back();
        let rest = &tag[at + name.len()..];
        if before.is_some_and(char::is_whitespace) {
            if let Some(v) = rest.trim_start().strip_prefix('=') {
                let v = v.trim_start();
                if let Some(q) = v.chars().next().filter(|&q| q == '"' || q == '\'') {
                    return v[1..].find(q).map(|e| &v[1..1 + e]);
                }
            }
        }
        from = at + name.len();
    }
    None
}

/// Checks the block headers of a compressed VTK XML file (`compressor=` on its
/// `VTKFile` element) before `vtkio` reads it: `vtkio` allocates, for each data
/// array, the uncompressed size its header declares (`nu * (nb - 1) + np`, in
/// wrapping arithmetic), and a size no allocation can meet aborts the process. Each
/// array's header (inline `format="binary"` or at its offset in the appended data)
/// must declare no more blocks than the file has bytes for, and no more bytes than
/// [`MAX_DECOMPRESSED_BYTES`] or than deflate can expand the rest of the file to.
/// A file without a compressor, or a header this does not find, is left to `vtkio`.
pub(crate) fn check_compressed_headers(bytes: &[u8]) -> Result<(), String> {
    let text = String::from_utf8_lossy(bytes);
    let Some(root) = text.find("<VTKFile") else {
        return Ok(());
    };
    let root_tag = &text[root..text[root..].find('>').map_or(text.len(), |e| root + e)];
    if attribute(root_tag, "compressor").is_none() {
        return Ok(());
    }
    let hb: usize = match attribute(root_tag, "header_type") {
        Some("UInt64") => 8,
        _ => 4,
    };
    let big = attribute(root_tag, "byte_order") == Some("BigEndian");
    let appended = text.find("<AppendedData").and_then(|a| {
        let gt = a + text[a..].find('>')?;
        Some(gt + 1 + text[gt + 1..].find('_')? + 1)
    });
    let mut from = 0;
    while let Some(i) = text[from..].find("<DataArray") {
        let at = from + i;
        let Some(gt) = text[at..].find('>').map(|e| at + e) else {
            break;
        };
        from = gt + 1;
        let tag = &text[at..gt];
        let start = match attribute(tag, "format") {
            Some("binary") if !tag.ends_with('/') => {
                gt + 1 + text[gt + 1..].len() - text[gt + 1..].trim_start().len()
            }
            Some("appended") => {
                // No offset is offset 0 to vtkio; one that is not a number, its error.
                let off = match attribute(tag, "offset").map(|o| o.trim().parse::<u32>()) {
                    None => 0,
                    Some(Ok(o)) => o as usize,
                    Some(Err(_)) => continue,
                };
                let Some(base) = appended else {
                    continue;
                };
                match base.checked_add(off) {
                    Some(s) if s <= text.len() => s,
                    _ => continue, // vtkio reports an offset past the data
                }
            }
            _ => continue,
        };
        let rest = &text.as_bytes()[start..];
        let head_chars = 4 * (3 * hb).div_ceil(3);
        let Some(head) = rest.get(..head_chars).and_then(base64_decode) else {
            continue;
        };
        let num = |k: usize| -> u64 {
            let b = &head[k * hb..(k + 1) * hb];
            let mut v = [0u8; 8];
            if big {
                v[8 - hb..].copy_from_slice(b);
                u64::from_be_bytes(v)
            } else {
                v[..hb].copy_from_slice(b);
                u64::from_le_bytes(v)
            }
        };
        if head.len() < 3 * hb {
            continue;
        }
        let (nb, nu, np) = (num(0), num(1), num(2));
        let name = attribute(tag, "Name").unwrap_or("");
        let room = rest.len() as u64 / 4 * 3; // decoded bytes left in the file
        if nb.saturating_add(3).saturating_mul(hb as u64) > room {
            return Err(format!(
                "data array '{name}': its compression header declares {nb} blocks, more than the {room} bytes after it hold"
            ));
        }
        let size = nu.wrapping_mul(nb.wrapping_sub(1)).wrapping_add(np);
        let most = room.saturating_mul(1032).min(MAX_DECOMPRESSED_BYTES);
        if size > most {
            return Err(format!(
                "data array '{name}': its compression header declares {nb} blocks of {nu} bytes (last {np}), {size} bytes uncompressed, more than {most} (deflate's bound on the file's bytes, at most MAX_DECOMPRESSED_BYTES)"
            ));
        }
    }
    Ok(())
}

/// Reads a `.vtk` or `.vtu` unstructured grid.
pub fn read(path: &Path) -> Result<TetMesh, MeshError> {
    if !path.exists() {
        return Err(io_err(
            path,
            std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        ));
    }
    // vtkio panics on some malformed files (a missing count, an offset past the
    // data): caught here and reported as the file's error.
    let panicked =
        |m: String| vtk_err(path, format!("malformed file (the VTK reader failed: {m})"));
    let bytes = std::fs::read(path).map_err(|e| io_err(path, e))?;
    check_compressed_headers(&bytes).map_err(|m| vtk_err(path, m))?;
    let vtk = catch_panic(|| -> Result<Vtk, vtkio::Error> {
        let mut vtk = Vtk::import(path)?;
        vtk.load_all_pieces()?;
        Ok(vtk)
    })
    .map_err(panicked)?
    .map_err(|e| vtk_err(path, e))?;
    let DataSet::UnstructuredGrid { pieces, .. } = vtk.data else {
        return Err(MeshError::Unsupported {
            path: path.display().to_string(),
            what: "VTK data set is not an unstructured grid".into(),
        });
    };
    let mut nodes: Vec<Vec3> = Vec::new();
    let mut tets: Vec<[u32; 4]> = Vec::new();
    let mut regions: Vec<u32> = Vec::new();
    let mut tagged = false;
    for piece in pieces {
        let piece = catch_panic(|| piece.into_loaded_piece_data(None))
            .map_err(panicked)?
            .map_err(|e| vtk_err(path, e))?;
        let base = nodes.len() as u64;
        let pts: Vec<f64> = catch_panic(|| piece.points.cast_into())
            .map_err(panicked)?
            .ok_or_else(|| vtk_err(path, "points are not numeric"))?;
        if !pts.len().is_multiple_of(3) {
            return Err(vtk_err(
                path,
                format!("{} point components is not a multiple of 3", pts.len()),
            ));
        }
        nodes.extend(pts.chunks_exact(3).map(|c| Vec3::new(c[0], c[1], c[2])));
        let types = &piece.cells.types;
        let tags = region_array(&piece.data.cell, types.len()).map_err(|m| vtk_err(path, m))?;
        tagged |= tags.is_some();
        let mut push = |ci: usize, verts: &[u64]| -> Result<(), MeshError> {
            if types.get(ci) == Some(&CellType::Tetra) {
                if verts.len() != 4 {
                    return Err(vtk_err(
                        path,
                        format!("cell {ci} is a Tetra with {} vertices", verts.len()),
                    ));
                }
                let mut t = [0u32; 4];
                for k in 0..4 {
                    t[k] = u32::try_from(verts[k] + base)
                        .map_err(|_| vtk_err(path, format!("cell {ci}: index too large")))?;
                }
                tets.push(t);
                regions.push(tags.as_ref().map_or(0, |r| r[ci]));
            }
            Ok(())
        };
        match piece.cells.cell_verts {
            VertexNumbers::Legacy { vertices, .. } => {
                let mut i = 0usize;
                let mut ci = 0usize;
                while i < vertices.len() {
                    let n = vertices[i] as usize;
                    if i + 1 + n > vertices.len() {
                        return Err(vtk_err(
                            path,
                            format!("cell {ci} runs past the end of the CELLS list"),
                        ));
                    }
                    let v: Vec<u64> = vertices[i + 1..i + 1 + n]
                        .iter()
                        .map(|&x| x as u64)
                        .collect();
                    push(ci, &v)?;
                    i += 1 + n;
                    ci += 1;
                }
            }
            VertexNumbers::XML {
                connectivity,
                offsets,
            } => {
                let mut start = 0u64;
                let skip_zero = offsets.first() == Some(&0);
                for (ci, &end) in offsets.iter().skip(skip_zero as usize).enumerate() {
                    if end < start || end as usize > connectivity.len() {
                        return Err(vtk_err(
                            path,
                            format!("cell {ci}: offset {end} out of range"),
                        ));
                    }
                    push(ci, &connectivity[start as usize..end as usize])?;
                    start = end;
                }
            }
        }
    }
    let name = path.display().to_string();
    let mesh = TetMesh::new(nodes, tets, &name)?;
    if tagged {
        mesh.with_regions(regions, &name)
    } else {
        Ok(mesh)
    }
}

/// The names a region array goes by, in the order they are looked for.
pub const REGION_ARRAYS: [&str; 3] = ["region", "gmsh:physical", "CellEntityIds"];

/// A piece's region tags, one per cell, from the first array of [`REGION_ARRAYS`] it
/// has; `Err` if that array is not one whole non-negative number per cell.
fn region_array(cell: &[Attribute], cells: usize) -> Result<Option<Vec<u32>>, String> {
    for want in REGION_ARRAYS {
        for a in cell {
            let (name, data) = match a {
                Attribute::DataArray(d) => (&d.name, &d.data),
                Attribute::Field { .. } => continue,
            };
            if name != want {
                continue;
            }
            let v: Vec<f64> = data
                .clone()
                .cast_into()
                .ok_or_else(|| format!("cell array '{name}' is not numeric"))?;
            if v.len() != cells {
                return Err(format!(
                    "cell array '{name}' has {} values for {cells} cells",
                    v.len()
                ));
            }
            return v
                .iter()
                .enumerate()
                .map(|(i, &x)| {
                    if x >= 0.0 && x <= u32::MAX as f64 && x.fract() == 0.0 {
                        Ok(x as u32)
                    } else {
                        Err(format!(
                            "cell array '{name}': cell {i} has region {x}, not a whole number >= 0"
                        ))
                    }
                })
                .collect::<Result<Vec<u32>, String>>()
                .map(Some);
        }
    }
    Ok(None)
}

/// Cell data of a `.vtu` file: a name, values per cell (1: scalar, 9: a tensor
/// row by row) and the values, cell after cell.
pub type CellField<'a> = (&'a str, usize, &'a [f64]);

/// The `region` cell array of a mesh that has regions (none otherwise).
fn region_cells(mesh: &TetMesh) -> Option<Attribute> {
    mesh.has_regions().then(|| {
        Attribute::DataArray(vtkio::model::DataArray {
            name: REGION_ARRAYS[0].into(),
            elem: ElementType::Scalars {
                num_comp: 1,
                lookup_table: None,
            },
            data: IOBuffer::I32(mesh.regions.iter().map(|&r| r as i32).collect()),
        })
    })
}

fn grid(mesh: &TetMesh, positions: &[Vec3], point_data: &[(&str, &[Vec3])], xml: bool) -> Vtk {
    grid_with(mesh, positions, point_data, &[], xml)
}

fn grid_with(
    mesh: &TetMesh,
    positions: &[Vec3],
    point_data: &[(&str, &[Vec3])],
    cell_data: &[CellField],
    xml: bool,
) -> Vtk {
    let points: Vec<f64> = positions.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
    let cell_verts = if xml {
        VertexNumbers::XML {
            connectivity: mesh.tets.iter().flatten().map(|&v| v as u64).collect(),
            offsets: (1..=mesh.tets.len() as u64).map(|i| 4 * i).collect(),
        }
    } else {
        VertexNumbers::Legacy {
            num_cells: mesh.tets.len() as u32,
            vertices: mesh
                .tets
                .iter()
                .flat_map(|t| [4, t[0], t[1], t[2], t[3]])
                .collect(),
        }
    };
    let point = point_data
        .iter()
        .map(|(name, v)| {
            Attribute::DataArray(vtkio::model::DataArray {
                name: name.to_string(),
                elem: ElementType::Vectors,
                data: IOBuffer::F64(v.iter().flat_map(|p| [p.x, p.y, p.z]).collect()),
            })
        })
        .collect();
    Vtk {
        version: if xml {
            Version::new_xml(1, 0)
        } else {
            Version::new_legacy(4, 2)
        },
        title: "palpate".into(),
        byte_order: ByteOrder::LittleEndian,
        file_path: None,
        data: DataSet::UnstructuredGrid {
            meta: None,
            pieces: vec![Piece::Inline(Box::new(UnstructuredGridPiece {
                points: IOBuffer::F64(points),
                cells: Cells {
                    cell_verts,
                    types: vec![CellType::Tetra; mesh.tets.len()],
                },
                data: Attributes {
                    point,
                    cell: region_cells(mesh)
                        .into_iter()
                        .chain(cell_data.iter().map(|(name, comps, v)| {
                            Attribute::DataArray(vtkio::model::DataArray {
                                name: name.to_string(),
                                elem: if *comps == 9 {
                                    ElementType::Tensors
                                } else {
                                    ElementType::Scalars {
                                        num_comp: *comps as u32,
                                        lookup_table: None,
                                    }
                                },
                                data: IOBuffer::F64(v.to_vec()),
                            })
                        }))
                        .collect(),
                },
            }))],
        },
    }
}

/// Writes a `.vtu` file of `mesh` with nodes at `positions`, plus named vector point
/// data (each slice one vector per node).
pub fn write_vtu(
    mesh: &TetMesh,
    positions: &[Vec3],
    point_data: &[(&str, &[Vec3])],
    path: &Path,
) -> Result<(), MeshError> {
    grid(mesh, positions, point_data, true)
        .export(path)
        .map_err(|e| vtk_err(path, e))
}

/// Writes a `.vtu` file as [`write_vtu`] does, plus cell data (each field one value
/// or one 3 x 3 tensor per tetrahedron, in the mesh's order). A field of the wrong
/// length is an error naming it.
pub fn write_vtu_with_cells(
    mesh: &TetMesh,
    positions: &[Vec3],
    point_data: &[(&str, &[Vec3])],
    cell_data: &[CellField],
    path: &Path,
) -> Result<(), MeshError> {
    for (name, comps, v) in cell_data {
        if v.len() != comps * mesh.tets.len() {
            return Err(vtk_err(
                path,
                format!(
                    "cell field '{name}' has {} values for {} tetrahedra of {comps}",
                    v.len(),
                    mesh.tets.len()
                ),
            ));
        }
    }
    grid_with(mesh, positions, point_data, cell_data, true)
        .export(path)
        .map_err(|e| vtk_err(path, e))
}

/// Writes a legacy ASCII `.vtk` file.
pub fn write_legacy(mesh: &TetMesh, path: &Path) -> Result<(), MeshError> {
    grid(mesh, &mesh.nodes, &[], false)
        .export_ascii(path)
        .map_err(|e| vtk_err(path, e))
}
