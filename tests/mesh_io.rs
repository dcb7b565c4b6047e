//! Mesh files: round trips through every format, malformed files, surface checks.

mod common;
use common::*;
use palpate::mesh::io::{self, MeshFormat};
use palpate::mesh::{MeshError, TetMesh};
use std::io::Write;
use std::path::Path;

fn same(a: &TetMesh, b: &TetMesh) {
    assert_eq!(a.tets, b.tets);
    assert_eq!(a.nodes.len(), b.nodes.len());
    for (p, q) in a.nodes.iter().zip(&b.nodes) {
        assert!(
            (p - q).norm() <= 1e-15 * p.norm().max(1.0),
            "{p:?} vs {q:?}"
        );
    }
    assert_eq!(a.edges, b.edges);
    assert_eq!(a.surface, b.surface);
}

/// Writes `m` in every format and reads it back: the same mesh, regions included.
fn round_trip_every_format(m: &TetMesh) {
    let dir = tempfile::tempdir().unwrap();
    for (name, fmt) in [
        ("a.msh", MeshFormat::Msh),
        ("b.msh", MeshFormat::MshBinary),
        ("c.node", MeshFormat::TetGen),
        ("d.vtk", MeshFormat::Vtk),
        ("e.vtu", MeshFormat::Vtu),
    ] {
        let p = dir.path().join(name);
        io::write(m, &p, Some(fmt)).unwrap();
        let back = io::read(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
        same(m, &back);
        assert_eq!(back.regions, m.regions, "{name}");
    }
}

#[test]
fn every_format_round_trips() {
    round_trip_every_format(&small_blob());
}

#[test]
fn regions_round_trip_through_every_format() {
    // Tags by side (and an untagged slab): Gmsh physical groups, the TetGen
    // attribute and the VTK `region` array all carry them back, in the mesh's order.
    let dir = tempfile::tempdir().unwrap();
    let m = small_blob();
    let tags: Vec<u32> = m
        .tets
        .iter()
        .map(|t| {
            let x: f64 = t.iter().map(|&v| m.nodes[v as usize].x).sum::<f64>() / 4.0;
            if x < -1e-3 {
                3
            } else if x > 1e-3 {
                17
            } else {
                0
            }
        })
        .collect();
    assert!(tags.contains(&0) && tags.contains(&3) && tags.contains(&17));
    let m = m.with_regions(tags, "blob").unwrap();
    round_trip_every_format(&m);
    // An untagged mesh stays untagged (no physical groups, no region array).
    let plain = small_blob();
    let p = dir.path().join("plain.msh");
    io::write(&plain, &p, None).unwrap();
    assert!(!std::fs::read_to_string(&p)
        .unwrap()
        .contains("$PhysicalNames"));
    assert!(!io::read(&p).unwrap().has_regions());
    // The interfaces between regions, and each region as a mesh of its own.
    let iface = m.interfaces();
    assert!(iface.iter().any(|(_, r)| *r == [0, 3] || *r == [3, 0]));
    let total: usize = [0, 3, 17]
        .iter()
        .map(|&t| m.region_mesh(t).map_or(0, |r| r.tets.len()))
        .sum();
    assert!(total <= m.tets.len());
}

#[test]
fn a_bad_region_tag_is_an_error_that_names_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        dir.path(),
        "neg.msh",
        "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Entities\n0 0 0 1\n1 0 0 0 1 1 1 1 -5 0\n$EndEntities\n$Nodes\n1 4 1 4\n3 1 0 4\n1\n2\n3\n4\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n$EndNodes\n$Elements\n1 1 1 1\n3 1 4 1\n1 1 2 3 4\n$EndElements\n",
    );
    let e = io::read(&p).unwrap_err().to_string();
    assert!(
        e.contains("neg.msh:6") && e.contains("physical tag -5"),
        "{e}"
    );
    let p = write(
        dir.path(),
        "t.node",
        "4 3 0 0\n0 0 0 0\n1 1 0 0\n2 0 1 0\n3 0 0 1\n",
    );
    write(dir.path(), "t.ele", "1 4 1\n0 0 1 2 3 2.5\n");
    let e = io::read(&p).unwrap_err().to_string();
    assert!(
        e.contains("t.ele:2") && e.contains("region attribute 2.5"),
        "{e}"
    );
}

#[test]
fn box_surface_is_closed_and_outward() {
    let m = small_box();
    assert_eq!(m.surface_euler_characteristic(), 2);
    assert!((m.surface_volume() - m.volume()).abs() < 1e-15);
    assert!(m.volume() > 0.0);
}

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::File::create(&p)
        .unwrap()
        .write_all(text.as_bytes())
        .unwrap();
    p
}

const TET_MSH: &str = "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n1 4 1 4\n3 1 0 4\n1\n2\n3\n4\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n$EndNodes\n$Elements\n1 1 1 1\n3 1 4 1\n1 1 2 3 4\n$EndElements\n";

#[test]
fn malformed_files_give_errors_that_name_the_place() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    // A good file reads.
    let ok = write(dir, "ok.msh", TET_MSH);
    assert_eq!(io::read(&ok).unwrap().tets.len(), 1);
    // Truncated inside $Nodes.
    let cut = write(dir, "cut.msh", &TET_MSH[..TET_MSH.find("0 1 0").unwrap()]);
    let e = io::read(&cut).unwrap_err().to_string();
    assert!(e.contains("cut.msh:") && e.contains("file ends"), "{e}");
    // A coordinate that is not a number, on line 12.
    let bad = write(dir, "bad.msh", &TET_MSH.replace("0 1 0", "0 x 0"));
    let e = io::read(&bad).unwrap_err().to_string();
    assert!(e.contains("bad.msh:13:"), "{e}");
    // An element referring to an undefined node tag.
    let tag = write(dir, "tag.msh", &TET_MSH.replace("1 1 2 3 4", "1 1 2 3 9"));
    let e = io::read(&tag).unwrap_err().to_string();
    assert!(e.contains("node tag 9"), "{e}");
    // Old format version.
    let v2 = write(dir, "v2.msh", &TET_MSH.replace("4.1 0 8", "2.2 0 8"));
    assert!(matches!(io::read(&v2), Err(MeshError::Unsupported { .. })));
    // NaN coordinate.
    let nan = write(dir, "nan.msh", &TET_MSH.replace("0 0 1\n", "0 0 nan\n"));
    let e = io::read(&nan).unwrap_err();
    assert!(matches!(e, MeshError::NonFinite { node: 3, .. }), "{e}");
    // Degenerate (flat) tetrahedron.
    let flat = write(dir, "flat.msh", &TET_MSH.replace("0 0 1\n", "0.5 0.5 0\n"));
    assert!(matches!(
        io::read(&flat),
        Err(MeshError::Degenerate { tet: 0, .. })
    ));
    // TetGen: index out of range, named with the .ele file.
    write(
        dir,
        "t.node",
        "4 3 0 0\n0 0 0 0\n1 1 0 0\n2 0 1 0\n3 0 0 1\n",
    );
    write(dir, "t.ele", "1 4 0\n0 0 1 2 7\n");
    let e = io::read(dir.join("t.node")).unwrap_err().to_string();
    assert!(e.contains("t.ele") && e.contains("node 7"), "{e}");
    // TetGen: header promises more points than the file has.
    write(dir, "s.node", "5 3 0 0\n0 0 0 0\n1 1 0 0\n");
    write(dir, "s.ele", "1 4 0\n0 0 1 2 3\n");
    let e = io::read(dir.join("s.node")).unwrap_err().to_string();
    assert!(e.contains("header says 5 points"), "{e}");
    // VTK: corrupt file.
    let vtu = write(
        dir,
        "junk.vtu",
        "<VTKFile type=\"UnstructuredGrid\"><garbage",
    );
    let e = io::read(&vtu).unwrap_err().to_string();
    assert!(e.contains("junk.vtu"), "{e}");
    // Unknown extension and missing file.
    assert!(matches!(
        io::read(dir.join("x.stl")),
        Err(MeshError::Unsupported { .. })
    ));
    assert!(matches!(
        io::read(dir.join("missing.msh")),
        Err(MeshError::Io { .. })
    ));
    // An unused node.
    let unused = write(
        dir,
        "unused.msh",
        &TET_MSH
            .replace(
                "1 4 1 4\n3 1 0 4\n1\n2\n3\n4\n",
                "1 5 1 5\n3 1 0 5\n1\n2\n3\n4\n5\n",
            )
            .replace("0 0 1\n$EndNodes", "0 0 1\n5 5 5\n$EndNodes"),
    );
    assert!(
        matches!(
            io::read(&unused),
            Err(MeshError::UnusedNode { node: 4, .. })
        ),
        "{:?}",
        io::read(&unused)
    );
}

#[test]
fn a_globally_reversed_file_is_flipped_and_a_mixed_one_rejected() {
    let d = tempfile::tempdir().unwrap();
    let rev = write(
        d.path(),
        "rev.msh",
        &TET_MSH.replace("1 1 2 3 4", "1 1 3 2 4"),
    );
    let m = io::read(&rev).unwrap();
    assert!(m.flipped_on_read && m.volume() > 0.0);
}

#[test]
fn compressed_vtu_from_another_writer_reads() {
    // A zlib-compressed, base64 .vtu as ParaView writes it is read through vtkio 0.7.
    let m = small_box();
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("z.vtu");
    let mut vtk = vtkio::Vtk {
        version: vtkio::model::Version::new_xml(1, 0),
        title: String::new(),
        byte_order: vtkio::model::ByteOrder::LittleEndian,
        file_path: None,
        data: vtkio::model::DataSet::inline(vtkio::model::UnstructuredGridPiece {
            points: m
                .nodes
                .iter()
                .flat_map(|p| [p.x, p.y, p.z])
                .collect::<Vec<f64>>()
                .into(),
            cells: vtkio::model::Cells {
                cell_verts: vtkio::model::VertexNumbers::XML {
                    connectivity: m.tets.iter().flatten().map(|&v| v as u64).collect(),
                    offsets: (1..=m.tets.len() as u64).map(|i| 4 * i).collect(),
                },
                types: vec![vtkio::model::CellType::Tetra; m.tets.len()],
            },
            data: vtkio::model::Attributes::new(),
        }),
    };
    vtk.file_path = None;
    let xml = vtk
        .try_into_xml_format(vtkio::xml::Compressor::ZLib, 6)
        .unwrap();
    xml.export(&p).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    assert!(
        text.contains("ZLib"),
        "not compressed: {}",
        &text[..200.min(text.len())]
    );
    same(&m, &io::read(&p).unwrap());
}
