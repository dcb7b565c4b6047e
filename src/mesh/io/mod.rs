//! Mesh file formats, chosen by extension:
//!
//! | extension | read | write |
//! |---|---|---|
//! | `.msh` (Gmsh 4.1, ASCII and binary) | yes | yes (ASCII, or binary with [`MeshFormat::MshBinary`]) |
//! | `.node` + `.ele` (TetGen; give either path) | yes | yes |
//! | `.vtk` (VTK legacy unstructured grid) | yes | yes |
//! | `.vtu` (VTK XML unstructured grid, raw, base64 or zlib-compressed) | yes | yes |
//!
//! Every reader returns a validated [`TetMesh`]; every error names the file and, where
//! it can, the line or element. Region tags ([`TetMesh::regions`]) travel in every
//! format: Gmsh physical groups, the TetGen region attribute, the VTK `region` cell
//! array. Elements that are not 4-node tetrahedra (surface
//! triangles, lines, points in a Gmsh file) are skipped.

pub mod gmsh;
pub mod surface;
pub mod tetgen;
pub mod vtk;

use super::{MeshError, TetMesh};
use std::path::Path;

/// A mesh file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeshFormat {
    /// Gmsh 4.1 ASCII.
    Msh,
    /// Gmsh 4.1 binary (little-endian, 8-byte sizes).
    MshBinary,
    /// TetGen `.node` / `.ele` pair.
    TetGen,
    /// VTK legacy ASCII.
    Vtk,
    /// VTK XML unstructured grid.
    Vtu,
}

impl MeshFormat {
    /// The format a path's extension names (`.msh` is ASCII here; the binary flag is
    /// read from the file itself when reading).
    pub fn from_path(path: &Path) -> Result<MeshFormat, MeshError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        match ext.as_str() {
            "msh" => Ok(MeshFormat::Msh),
            "node" | "ele" => Ok(MeshFormat::TetGen),
            "vtk" => Ok(MeshFormat::Vtk),
            "vtu" => Ok(MeshFormat::Vtu),
            _ => Err(MeshError::Unsupported {
                path: path.display().to_string(),
                what: format!("extension '.{ext}' (expected .msh, .node/.ele, .vtk or .vtu)"),
            }),
        }
    }
}

/// Reads a mesh, choosing the reader by extension.
pub fn read(path: impl AsRef<Path>) -> Result<TetMesh, MeshError> {
    let path = path.as_ref();
    match MeshFormat::from_path(path)? {
        MeshFormat::Msh | MeshFormat::MshBinary => gmsh::read(path),
        MeshFormat::TetGen => tetgen::read(path),
        MeshFormat::Vtk | MeshFormat::Vtu => vtk::read(path),
    }
}

/// Writes a mesh in `format` (or, with `None`, the format the extension names).
pub fn write(
    mesh: &TetMesh,
    path: impl AsRef<Path>,
    format: Option<MeshFormat>,
) -> Result<(), MeshError> {
    let path = path.as_ref();
    match format
        .map(Ok)
        .unwrap_or_else(|| MeshFormat::from_path(path))?
    {
        MeshFormat::Msh => gmsh::write(mesh, path, false),
        MeshFormat::MshBinary => gmsh::write(mesh, path, true),
        MeshFormat::TetGen => tetgen::write(mesh, path),
        MeshFormat::Vtk => vtk::write_legacy(mesh, path),
        MeshFormat::Vtu => vtk::write_vtu(mesh, &mesh.nodes, &[], path),
    }
}

pub(crate) fn io_err(path: &Path, e: std::io::Error) -> MeshError {
    MeshError::Io {
        path: path.display().to_string(),
        source: e,
    }
}

pub(crate) fn parse_err(path: &Path, line: usize, msg: impl Into<String>) -> MeshError {
    MeshError::Parse {
        path: path.display().to_string(),
        line,
        msg: msg.into(),
    }
}

thread_local! {
    /// Set while [`catch_panic`] runs a foreign parser on this thread.
    static IN_FOREIGN_PARSER: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs a foreign parser (`vtkio`) that may panic on malformed input, turning a panic
/// into `Err` with its message. The last resort where input cannot be fully checked
/// first: the panic hook stays quiet for this thread meanwhile (installed once, it
/// hands every other panic to the hook that was there before).
pub(crate) fn catch_panic<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !IN_FOREIGN_PARSER.with(|q| q.get()) {
                previous(info);
            }
        }));
    });
    let was = IN_FOREIGN_PARSER.with(|q| q.replace(true));
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    IN_FOREIGN_PARSER.with(|q| q.set(was));
    r.map_err(|payload| {
        payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".into())
    })
}
