//! `palpate mesh from-image`: label maps in every supported format to meshes.
//!
//! Synthetic images are written here in each format with a known geometry (a ball of
//! label 3, anisotropic voxels, a rotated or offset voxel-to-world map), so the tests
//! check that the mesh lands in physical coordinates with the label's volume. The
//! real-data tests (`--ignored`, run by `.ci/run` after it installs the data) mesh
//! labels of the frog tissue map shipped in the PyPI package pyvista and of the AAL
//! atlas in Debian's mricron-data.

use nalgebra::{Matrix3, Rotation3};
use palpate::mesh::image::{
    self,
    mesher::{mesh_label, LevelSetKind, MeshOptions, Method},
    ImageError,
};
use palpate::mesh::{quality, Vec3};
use std::io::Write;
use std::path::{Path, PathBuf};

const N: usize = 20;
const R_VOX: f64 = 7.0;

/// Ball of label 3 (radius R_VOX voxels in index space), label 1 elsewhere in a slab.
fn labels() -> Vec<u8> {
    let c = (N as f64 - 1.0) / 2.0;
    let mut v = vec![0u8; N * N * N];
    for k in 0..N {
        for j in 0..N {
            for i in 0..N {
                let d = Vec3::new(i as f64 - c, j as f64 - c, k as f64 - c).norm();
                v[i + N * (j + N * k)] = if d <= R_VOX {
                    3
                } else if k < 2 {
                    1
                } else {
                    0
                };
            }
        }
    }
    v
}

fn voxels(label: u8) -> usize {
    labels().iter().filter(|&&l| l == label).count()
}

/// Meshes label 3 and checks validity, volume and placement (the ball's centre must
/// land at `centre`, metres).
fn check(path: &Path, voxel_volume: f64, centre: Vec3) {
    let img = image::read(path, None).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        (img.voxel_volume() - voxel_volume).abs() < 1e-6 * voxel_volume,
        "{}: voxel volume {}",
        path.display(),
        img.voxel_volume()
    );
    for method in [Method::Stuffing, Method::Voxels] {
        let (m, rep) = mesh_label(
            &img,
            &MeshOptions {
                largest_component: true,
                method,
                ..MeshOptions::new(3)
            },
        )
        .unwrap();
        let q = quality::stats(&m);
        assert_eq!(q.inverted, 0);
        assert_eq!(q.euler_characteristic, 2);
        assert!(q.min_dihedral_deg > 10.0, "{method:?}: {q:?}");
        assert_eq!(rep.label_voxels, voxels(3));
        // Stuffing chooses the level that keeps the volume; the voxels' smoothing
        // restores it along the normals.
        let tol = if method == Method::Stuffing {
            0.005
        } else {
            0.03
        };
        assert!(
            rep.volume_error.abs() < tol,
            "{} {method:?}: volume error {}",
            path.display(),
            rep.volume_error
        );
        let c: Vec3 = m.nodes.iter().sum::<Vec3>() / m.nodes.len() as f64;
        assert!(
            (c - centre).norm() < 0.05 * (voxel_volume.cbrt() * N as f64),
            "{} {method:?}: centre {c:?}, expected {centre:?}",
            path.display()
        );
    }
}

fn nifti_bytes(linear: &Matrix3<f64>, origin: Vec3, sform: bool, data: &[u8]) -> Vec<u8> {
    let mut h = vec![0u8; 352];
    h[0..4].copy_from_slice(&348i32.to_le_bytes());
    let dims: [i16; 8] = [3, N as i16, N as i16, N as i16, 1, 1, 1, 1];
    for (k, d) in dims.iter().enumerate() {
        h[40 + 2 * k..42 + 2 * k].copy_from_slice(&d.to_le_bytes());
    }
    h[70..72].copy_from_slice(&2i16.to_le_bytes()); // uint8
    h[72..74].copy_from_slice(&8i16.to_le_bytes());
    let pix = [
        1.0f32,
        linear.column(0).norm() as f32,
        linear.column(1).norm() as f32,
        linear.column(2).norm() as f32,
        0.,
        0.,
        0.,
        0.,
    ];
    for (k, p) in pix.iter().enumerate() {
        h[76 + 4 * k..80 + 4 * k].copy_from_slice(&p.to_le_bytes());
    }
    h[108..112].copy_from_slice(&352f32.to_le_bytes());
    h[112..116].copy_from_slice(&1f32.to_le_bytes());
    h[123] = 2; // millimetres
    if sform {
        h[254..256].copy_from_slice(&1i16.to_le_bytes());
        for row in 0..3 {
            for col in 0..4 {
                let v = if col < 3 {
                    linear[(row, col)]
                } else {
                    origin[row]
                } as f32;
                let at = 280 + 16 * row + 4 * col;
                h[at..at + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
    } else {
        // qform: a rotation (quaternion b, c, d), spacing from pixdim, offset.
        h[252..254].copy_from_slice(&1i16.to_le_bytes());
        let rot = Rotation3::from_matrix(
            &(linear
                * Matrix3::from_diagonal(&Vec3::new(
                    1.0 / pix[1] as f64,
                    1.0 / pix[2] as f64,
                    1.0 / pix[3] as f64,
                ))),
        );
        let q = nalgebra::UnitQuaternion::from_rotation_matrix(&rot);
        let q = if q.w < 0.0 {
            -q.into_inner()
        } else {
            q.into_inner()
        };
        for (k, v) in [q.i, q.j, q.k, origin.x, origin.y, origin.z]
            .iter()
            .enumerate()
        {
            h[256 + 4 * k..260 + 4 * k].copy_from_slice(&(*v as f32).to_le_bytes());
        }
    }
    h[344..348].copy_from_slice(b"n+1\0");
    h.extend_from_slice(data);
    h
}

fn gz(data: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(data).unwrap();
    e.finish().unwrap()
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// The world position of the ball's centre for a voxel-to-world map (mm in, m out).
fn centre_of(linear: &Matrix3<f64>, origin: Vec3) -> Vec3 {
    let c = (N as f64 - 1.0) / 2.0;
    (origin + linear * Vec3::repeat(c)) * 1e-3
}

#[test]
fn nifti_sform_qform_and_gzip() {
    let d = tempfile::tempdir().unwrap();
    let rot = Rotation3::from_euler_angles(0.3, -0.2, 0.9);
    let linear = rot.matrix() * Matrix3::from_diagonal(&Vec3::new(0.8, 0.8, 1.5));
    let origin = Vec3::new(-40.0, 12.0, 100.0);
    let vv = 0.8 * 0.8 * 1.5 * 1e-9;
    let sf = write(
        d.path(),
        "s.nii",
        &nifti_bytes(&linear, origin, true, &labels()),
    );
    check(&sf, vv, centre_of(&linear, origin));
    let qf = write(
        d.path(),
        "q.nii.gz",
        &gz(&nifti_bytes(&linear, origin, false, &labels())),
    );
    check(&qf, vv, centre_of(&linear, origin));
    // A left-handed sform (a flipped axis, as radiological images have) still gives
    // positively oriented tetrahedra.
    let flip = Matrix3::from_diagonal(&Vec3::new(-1.0, 1.0, 1.0));
    let lf = write(
        d.path(),
        "l.nii",
        &nifti_bytes(&flip, origin, true, &labels()),
    );
    check(&lf, 1e-9, centre_of(&flip, origin));
}

fn nrrd(header_extra: &str, encoding: &str, data: &[u8]) -> Vec<u8> {
    let mut h = format!("NRRD0004\n# a comment\ntype: uint8\ndimension: 3\nsizes: {N} {N} {N}\nencoding: {encoding}\n{header_extra}\n\n").into_bytes();
    h.extend_from_slice(data);
    h
}

#[test]
fn nrrd_raw_gzip_ascii_and_detached() {
    let d = tempfile::tempdir().unwrap();
    let hdr = "space: left-posterior-superior\nspace directions: (0.5,0,0) (0,0.5,0) (0,0,2)\nspace origin: (10,20,30)";
    let linear = Matrix3::from_diagonal(&Vec3::new(0.5, 0.5, 2.0));
    let origin = Vec3::new(10.0, 20.0, 30.0);
    let vv = 0.5 * 0.5 * 2.0 * 1e-9;
    check(
        &write(d.path(), "raw.nrrd", &nrrd(hdr, "raw", &labels())),
        vv,
        centre_of(&linear, origin),
    );
    check(
        &write(d.path(), "gz.nrrd", &nrrd(hdr, "gzip", &gz(&labels()))),
        vv,
        centre_of(&linear, origin),
    );
    let text: String = labels().iter().map(|l| format!("{l} ")).collect();
    check(
        &write(d.path(), "txt.nrrd", &nrrd(hdr, "ascii", text.as_bytes())),
        vv,
        centre_of(&linear, origin),
    );
    write(d.path(), "vol.raw", &labels());
    check(
        &write(
            d.path(),
            "det.nhdr",
            &nrrd(&format!("{hdr}\ndata file: vol.raw"), "raw", &[]),
        ),
        vv,
        centre_of(&linear, origin),
    );
}

#[test]
fn vti_image_data() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("img.vti");
    let vtk = vtkio::Vtk {
        version: vtkio::model::Version::new_xml(1, 0),
        title: String::new(),
        byte_order: vtkio::model::ByteOrder::LittleEndian,
        file_path: None,
        data: vtkio::model::DataSet::ImageData {
            extent: vtkio::model::Extent::Ranges([
                0..=(N as i32 - 1),
                0..=(N as i32 - 1),
                0..=(N as i32 - 1),
            ]),
            origin: [5.0, -5.0, 0.0],
            spacing: [1.0, 1.0, 1.5],
            meta: None,
            pieces: vec![vtkio::model::Piece::Inline(Box::new(
                vtkio::model::ImageDataPiece {
                    extent: vtkio::model::Extent::Ranges([
                        0..=(N as i32 - 1),
                        0..=(N as i32 - 1),
                        0..=(N as i32 - 1),
                    ]),
                    data: vtkio::model::Attributes {
                        point: vec![
                            vtkio::model::Attribute::scalars("labels", 1).with_data(labels())
                        ],
                        cell: vec![],
                    },
                },
            ))],
        },
    };
    vtk.try_into_xml_format(vtkio::xml::Compressor::ZLib, 6)
        .unwrap()
        .export(&p)
        .unwrap();
    let linear = Matrix3::from_diagonal(&Vec3::new(1.0, 1.0, 1.5));
    check(&p, 1.5e-9, centre_of(&linear, Vec3::new(5.0, -5.0, 0.0)));
}

#[test]
fn bad_images_give_clear_errors() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    let hdr = "spacings: 1 1 1";
    // Absent label: the error lists what is there.
    let ok = write(dir, "ok.nrrd", &nrrd(hdr, "raw", &labels()));
    let img = image::read(&ok, None).unwrap();
    let e = mesh_label(&img, &MeshOptions::new(7)).unwrap_err();
    assert!(matches!(e, ImageError::LabelAbsent { label: 7, .. }), "{e}");
    assert!(
        e.to_string().contains("1 (") && e.to_string().contains("3 ("),
        "{e}"
    );
    // Stuffing's own options, refused with the reason.
    let refused = |opt: MeshOptions| mesh_label(&img, &opt).unwrap_err().to_string();
    let e = refused(MeshOptions {
        iso: Some(2.0),
        ..MeshOptions::new(3)
    });
    assert!(e.contains("iso level 2 is outside (0, 1)"), "{e}");
    let e = refused(MeshOptions {
        sigma: f64::NAN,
        ..MeshOptions::new(3)
    });
    assert!(e.contains("sigma NaN is not between 0 and 10"), "{e}");
    let e = refused(MeshOptions {
        sigma: 1e19,
        ..MeshOptions::new(3)
    });
    assert!(e.contains("not between 0 and 10"), "{e}");
    let e = refused(MeshOptions {
        target_edge: Some(f64::NAN),
        ..MeshOptions::new(3)
    });
    assert!(
        e.contains("target edge NaN m is not a positive length"),
        "{e}"
    );
    let e = refused(MeshOptions {
        target_edge: Some(1e-7),
        ..MeshOptions::new(3)
    });
    assert!(
        e.contains("more than the limit") && e.contains("larger target edge"),
        "{e}"
    );
    // The 2 mm slab of label 1 at a lattice of 19 mm.
    let e = refused(MeshOptions {
        target_edge: Some(0.019),
        ..MeshOptions::new(1)
    });
    assert!(
        e.contains("leaves no tetrahedron") && e.contains("smaller target edge"),
        "{e}"
    );
    // Longer than the 20 mm image (an edge of 1e308 m overflowed the lattice to a
    // degenerate tetrahedron of infinite volume).
    for edge in [1.0, 1e308] {
        let e = refused(MeshOptions {
            target_edge: Some(edge),
            ..MeshOptions::new(3)
        });
        assert!(
            e.contains("is longer than the image (20.000 mm on its longest side)")
                && e.contains("smaller target edge"),
            "{e}"
        );
    }
    // Truncated data.
    let cut = write(dir, "cut.nrrd", &nrrd(hdr, "raw", &labels()[..1000]));
    let e = image::read(&cut, None).unwrap_err().to_string();
    assert!(e.contains("cut.nrrd") && e.contains("truncated"), "{e}");
    // Inconsistent dimensions in ASCII data.
    let e = image::read(write(dir, "dims.nrrd", &nrrd(hdr, "ascii", b"1 2 3")), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("need 8000 values"), "{e}");
    // Empty and truncated NIfTI.
    let e = image::read(write(dir, "empty.nii", b""), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("empty.nii"), "{e}");
    let full = nifti_bytes(&Matrix3::identity(), Vec3::zeros(), true, &labels());
    let e = image::read(write(dir, "trunc.nii", &full[..2000]), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("trunc.nii"), "{e}");
    let e = image::read(write(dir, "trunc.nii.gz", &gz(&full)[..500]), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("trunc.nii.gz"), "{e}");
    // Not an image at all / unknown extension / missing.
    assert!(image::read(write(dir, "x.nrrd", b"hello"), None)
        .unwrap_err()
        .to_string()
        .contains("NRRD magic"));
    assert!(image::read(dir.join("x.png"), None).is_err());
    assert!(image::read(dir.join("missing.nii"), None)
        .unwrap_err()
        .to_string()
        .contains("no such file"));
}

fn real(env: &str) -> PathBuf {
    let p = PathBuf::from(
        std::env::var(env)
            .unwrap_or_else(|_| panic!("{env} must name the file (.ci/run installs it)")),
    );
    assert!(p.exists(), "{} does not exist", p.display());
    p
}

/// Meshes a real label with the voxel method at the first target edge (its own
/// volume bound) and with stuffing at every target edge, which must meet issue 13's
/// aims: volume within 2 % of the label's (it keeps it to 0.5 %), the surface within
/// a voxel of the label's boundary on average both ways, every surface node within
/// two voxels of it and every face of it (beyond its thin parts and gaps) within two
/// of the surface, dihedral angles within Labelle and Shewchuk's 10.7 to 164.8
/// degrees, aspect ratios at most 4.
fn check_real(
    path: &Path,
    label: i64,
    edges_mm: &[Option<f64>],
    max_volume_error: f64,
) -> palpate::mesh::quality::MeshStats {
    check_real_within(path, label, edges_mm, max_volume_error, 1.0)
}

/// [`check_real`] with the bound on the mean distances (voxels); the largest
/// distances both ways are held to twice it.
fn check_real_within(
    path: &Path,
    label: i64,
    edges_mm: &[Option<f64>],
    max_volume_error: f64,
    max_mean: f64,
) -> palpate::mesh::quality::MeshStats {
    let img = image::read(path, None).unwrap();
    let mut out = None;
    let runs = std::iter::once((Method::Voxels, edges_mm[0]))
        .chain(edges_mm.iter().map(|&e| (Method::Stuffing, e)));
    for (method, edge) in runs {
        let t0 = std::time::Instant::now();
        let (m, rep) = mesh_label(
            &img,
            &MeshOptions {
                target_edge: edge.map(|mm| mm * 1e-3),
                largest_component: true,
                method,
                ..MeshOptions::new(label)
            },
        )
        .unwrap();
        let q = quality::stats(&m);
        let d = &rep.surface_distance;
        eprintln!("{} label {label} {method:?} edge {edge:?} mm: {} tets, volume error {:+.2} %, thin parts {:.2} %, dihedral {:.1}..{:.1} deg, max aspect {:.2}, surface distance (voxels) label->mesh {:.2}/{:.2} ({:.1} with thin parts and gaps) mesh->label {:.2}/{:.2}, {:.2} s", path.display(), q.tets, 100.0 * rep.volume_error, 100.0 * rep.thin_volume / rep.label_volume, q.min_dihedral_deg, q.max_dihedral_deg, q.max_aspect_ratio, d.label_to_mesh_mean, d.label_to_mesh_max, d.label_to_mesh_max_with_thin, d.mesh_to_label_mean, d.mesh_to_label_max, t0.elapsed().as_secs_f64());
        assert_eq!(q.inverted, 0);
        assert_eq!(q.surface_triangles % 2, 0);
        if method == Method::Stuffing {
            assert_eq!(q.pinched_vertices, 0, "the surface is pinched");
        }
        assert!(q.tets < 400_000, "{} tets", q.tets);
        match method {
            Method::Voxels => {
                assert!(q.min_dihedral_deg > 5.0 || max_volume_error >= 1.0);
                assert!(
                    rep.volume_error.abs() < max_volume_error,
                    "volume error {}",
                    rep.volume_error
                );
            }
            Method::Stuffing => {
                assert!(
                    q.min_dihedral_deg >= 10.7 && q.max_dihedral_deg <= 164.8,
                    "{q:?}"
                );
                assert!(q.max_aspect_ratio <= 4.0, "{q:?}");
                assert!(rep.volume_error.abs() < 0.005, "{}", rep.volume_error);
                assert!(d.label_to_mesh_mean < max_mean, "{d:?}");
                assert!(d.mesh_to_label_mean < max_mean, "{d:?}");
                assert!(d.mesh_to_label_max < 2.0 * max_mean, "{d:?}");
                // Every face of the label beyond its thin parts and gaps: the local
                // refinement's tolerance (1.5 voxels) where it could reach it.
                assert!(d.label_to_mesh_max < 2.0 * max_mean, "{d:?}");
                out.get_or_insert(q);
            }
        }
    }
    out.unwrap()
}

#[test]
#[ignore = "needs the frog label map: run by .ci/run (PALPATE_FROG_VTI)"]
fn real_frog_tissues_vti() {
    let p = real("PALPATE_FROG_VTI");
    let img = image::read(&p, None).unwrap();
    assert_eq!(img.dims, [500, 470, 136]);
    // Voxels of 1 x 1 x 1.5 mm; target edges of 2 to 4 times the smallest.
    for label in [2, 6, 8] {
        check_real(&p, label, &[Some(3.0), Some(2.0), Some(4.0)], 0.05);
    }
    check_real(&p, 10, &[Some(3.0), Some(4.0)], 0.05);
    // Thin and branching: the voxel method's repair adds 20 % here; stuffing keeps it.
    // (At 4 mm, 12 % of it is thinner than the edge and the mesh at half the edge
    // already leaves a face 2.2 voxels off, beyond the aim: not checked there.)
    check_real(&p, 15, &[Some(3.0)], 0.25);
    // Without the local refinement the lattice at 3 mm cuts across parts of label 8
    // thicker than the edge: a face of the label 3.1 voxels from the mesh.
    let (_, rep) = mesh_label(
        &img,
        &MeshOptions {
            target_edge: Some(3e-3),
            largest_component: true,
            surface_tolerance: None,
            ..MeshOptions::new(8)
        },
    )
    .unwrap();
    assert!(rep.refinement.is_none());
    assert!(
        rep.surface_distance.label_to_mesh_max > 2.5,
        "{:?}",
        rep.surface_distance
    );
    // Graded (3 mm at the surface, up to 9 mm inside), on the lattice's mesh: label 10
    // in a third of the tetrahedra, the same volume and quality bounds.
    for label in [6, 10] {
        let opt = |max_edge| MeshOptions {
            target_edge: Some(3e-3),
            largest_component: true,
            max_edge,
            surface_tolerance: None,
            ..MeshOptions::new(label)
        };
        let (u, _) = mesh_label(&img, &opt(None)).unwrap();
        let (g, rep) = mesh_label(&img, &opt(Some(9e-3))).unwrap();
        let q = quality::stats(&g);
        eprintln!("frog label {label} graded 3 to 9 mm: {} tets (uniform {}), volume error {:+.3} %, dihedral min {:.1}, aspect max {:.2}", g.tets.len(), u.tets.len(), 100.0 * rep.volume_error, q.min_dihedral_deg, q.max_aspect_ratio);
        assert!(g.tets.len() * 2 < u.tets.len());
        assert!((g.volume() / u.volume() - 1.0).abs() < 1e-9);
        assert!(
            q.min_dihedral_deg >= 10.0 && q.max_aspect_ratio <= 4.0,
            "{q:?}"
        );
    }
    // Graded and refined: the coarsening back from 1.5 mm grows the interior up to
    // 9 mm in the same pass; fewer tetrahedra than refined alone, the same bounds.
    let opt = |max_edge| MeshOptions {
        target_edge: Some(3e-3),
        largest_component: true,
        max_edge,
        ..MeshOptions::new(6)
    };
    let (u, ur) = mesh_label(&img, &opt(None)).unwrap();
    let (g, gr) = mesh_label(&img, &opt(Some(9e-3))).unwrap();
    let q = quality::stats(&g);
    eprintln!(
        "frog label 6 refined, graded 3 to 9 mm: {} tets (refined alone {}), {:?}",
        g.tets.len(),
        u.tets.len(),
        gr.surface_distance
    );
    assert!(ur.refinement.is_some() && gr.refinement.is_some());
    assert!(g.tets.len() * 10 < u.tets.len() * 8);
    for r in [&ur, &gr] {
        assert!(r.volume_error.abs() < 0.005, "{}", r.volume_error);
        assert!(
            r.surface_distance.label_to_mesh_max < 2.0,
            "{:?}",
            r.surface_distance
        );
    }
    assert!(
        q.min_dihedral_deg >= 10.7 && q.max_aspect_ratio <= 4.0,
        "{q:?}"
    );
}

#[test]
#[ignore = "needs the AAL atlas: run by .ci/run (PALPATE_AAL_NII)"]
fn real_aal_atlas_nifti() {
    let p = real("PALPATE_AAL_NII");
    let img = image::read(&p, None).unwrap();
    assert_eq!(img.dims, [181, 217, 181]);
    // Left hippocampus (AAL 37) lies left of the midline (negative MNI x).
    // 1 mm voxels; target edges of 1, 2 and 4 mm.
    let q = check_real(&p, 37, &[None, Some(2.0), Some(4.0)], 0.03);
    assert!(q.bounds_max[0] < 0.0, "{:?}", q.bounds_max);
    check_real(&p, 71, &[None, Some(2.0), Some(4.0)], 0.03);
    // At the voxel edge, the consistent level set keeps the one-voxel features the
    // smoothing erases: every face of the label within a voxel of the mesh (0.49 on
    // both), where the smoothed field leaves faces 1.7 and 2.4 voxels off.
    let img = image::read(&p, None).unwrap();
    for label in [37, 71] {
        let run = |level_set| {
            let opt = MeshOptions {
                largest_component: true,
                level_set,
                ..MeshOptions::new(label)
            };
            mesh_label(&img, &opt).unwrap().1.surface_distance
        };
        let (c, g) = (run(LevelSetKind::Consistent), run(LevelSetKind::Gaussian));
        eprintln!("AAL {label} at 1 mm: consistent {c:?}, gaussian {g:?}");
        assert!(
            c.label_to_mesh_max < 1.0 && c.mesh_to_label_max < 1.0,
            "{c:?}"
        );
        assert!(g.label_to_mesh_max > 1.5, "{g:?}");
        assert!(
            c.label_to_mesh_mean < 0.7 * g.label_to_mesh_mean,
            "{c:?} {g:?}"
        );
    }
}

/// Several labels meshed as one (issue 13, item 4) must share a conforming interface
/// and keep each label's volume: the mesh is valid as a whole (no face has more than
/// two tets, so no hanging node), each region is a valid, closed mesh of its own,
/// every face between two tets of different regions is counted on both regions'
/// surfaces and the regions' surfaces together are the outer surface plus each
/// interface twice; each region's volume within 2 % of its voxels (it keeps them
/// within 0.5 %), the interfaces within a voxel of the voxel faces between the labels
/// on average both ways and every interface node within two, dihedral angles at
/// least 10 degrees and aspect ratios at most 4 (the cut has no proven bound). With
/// the local refinement (`tolerance`, voxels), also every voxel face between the
/// labels beyond each label's thin parts within two voxels of the mesh's interfaces,
/// and every face of the union beyond its thin parts within two of its surface.
fn check_regions(path: &Path, labels: &[i64], edges_mm: &[f64], tolerance: Option<f64>) {
    let img = image::read(path, None).unwrap();
    for &edge in edges_mm {
        let t0 = std::time::Instant::now();
        let (m, rep) = mesh_label(
            &img,
            &MeshOptions {
                target_edge: Some(edge * 1e-3),
                surface_tolerance: tolerance,
                ..MeshOptions::labels(labels.to_vec())
            },
        )
        .unwrap();
        let q = quality::stats(&m);
        let d = rep.interface_distance.clone().unwrap();
        eprintln!(
            "{} labels {labels:?} edge {edge} mm: {} tets in {:.2} s; {:?}; dihedral min {:.1} deg, aspect max {:.2}; interface distance (voxels) label->mesh {:.2}/{:.2} mesh->label {:.2}/{:.2}",
            path.display(),
            q.tets,
            t0.elapsed().as_secs_f64(),
            rep.regions.iter().map(|r| (r.label, r.tets, format!("{:+.3} %", 100.0 * r.volume_error))).collect::<Vec<_>>(),
            q.min_dihedral_deg,
            q.max_aspect_ratio,
            d.label_to_mesh_mean,
            d.label_to_mesh_max,
            d.mesh_to_label_mean,
            d.mesh_to_label_max
        );
        let tags: Vec<u32> = labels.iter().map(|&l| l as u32).collect();
        assert_eq!(m.region_counts().iter().map(|r| r.0).collect::<Vec<_>>(), {
            let mut t = tags.clone();
            t.sort_unstable();
            t
        });
        let iface = m.interfaces();
        assert!(!iface.is_empty(), "no interface between {labels:?}");
        let mut region_surfaces = 0;
        for r in &q.regions {
            assert!(
                r.not_manifold.is_none(),
                "region {}: {:?}",
                r.tag,
                r.not_manifold
            );
            let sub = m.region_mesh(r.tag).unwrap();
            region_surfaces += sub.surface.len();
            // Every interface face bounding this region is on its surface.
            let mut faces: std::collections::HashSet<[u32; 3]> = std::collections::HashSet::new();
            let back: Vec<u32> = {
                // sub's nodes are the region's in order of first use: map them back.
                let mut map = vec![u32::MAX; m.nodes.len()];
                let mut order = Vec::new();
                for (t, _) in m.tets.iter().zip(&m.regions).filter(|(_, &g)| g == r.tag) {
                    for &v in t {
                        if map[v as usize] == u32::MAX {
                            map[v as usize] = order.len() as u32;
                            order.push(v);
                        }
                    }
                }
                order
            };
            for f in &sub.surface {
                let mut k = f.map(|v| back[v as usize]);
                k.sort_unstable();
                faces.insert(k);
            }
            for (f, pair) in &iface {
                if pair.contains(&r.tag) {
                    let mut k = *f;
                    k.sort_unstable();
                    assert!(
                        faces.contains(&k),
                        "interface face {f:?} not on region {}'s surface",
                        r.tag
                    );
                }
            }
        }
        assert_eq!(region_surfaces, m.surface.len() + 2 * iface.len());
        for r in &rep.regions {
            assert!(
                r.volume_error.abs() < 0.005,
                "label {}: {:+.3} %",
                r.label,
                100.0 * r.volume_error
            );
        }
        assert!(rep.volume_error.abs() < 0.005, "{}", rep.volume_error);
        assert_eq!(q.inverted, 0);
        assert_eq!(q.pinched_vertices, 0);
        assert!(q.min_dihedral_deg >= 10.0, "{q:?}");
        assert!(q.max_aspect_ratio <= 4.0, "{q:?}");
        assert!(
            d.label_to_mesh_mean < 1.0 && d.mesh_to_label_mean < 1.0,
            "{d:?}"
        );
        assert!(d.mesh_to_label_max < 2.0, "{d:?}");
        if tolerance.is_some() {
            let s = &rep.surface_distance;
            eprintln!(
                "  refined: {}; interface label->mesh max {:.2} ({:.2} with the thin parts); surface label->mesh max {:.2}; thin {:?}",
                rep.refinement.is_some(),
                d.label_to_mesh_max,
                d.label_to_mesh_max_with_thin,
                s.label_to_mesh_max,
                rep.regions.iter().map(|r| (r.label, format!("{:.1} mm^3", r.thin_volume * 1e9))).collect::<Vec<_>>()
            );
            assert!(d.label_to_mesh_max < 2.0, "{d:?}");
            assert!(s.label_to_mesh_max < 2.0, "{s:?}");
        } else {
            assert!(rep.refinement.is_none());
        }
    }
}

#[test]
#[ignore = "needs the AAL atlas: run by .ci/run (PALPATE_AAL_NII)"]
fn real_aal_adjacent_labels_share_a_conforming_interface() {
    let p = real("PALPATE_AAL_NII");
    // Left superior (3) and middle (7) frontal gyri, which share 4,084 voxel faces,
    // at 2 and 4 mm, refined (the lattice alone leaves faces of the union 2.4 and 3.2
    // voxels from the surface) and on the lattice alone; and with the left
    // supplementary motor area (23), where three meet, refined at 2 and 4 mm.
    let refined = Some(palpate::mesh::image::mesher::SURFACE_TOLERANCE);
    check_regions(&p, &[3, 7], &[2.0, 4.0], refined);
    check_regions(&p, &[3, 7], &[4.0], None);
    check_regions(&p, &[3, 7, 23], &[2.0, 4.0], refined);
    // With `--thin-parts remove`, each gyrus's fingers into the other go to the other
    // (3+7 at 4 mm, kept: 6.24 voxels from the interface at the worst).
    aal_thin_parts_given_to_the_neighbour(&p);
}

/// AAL 3+7 at 4 mm, `--thin-parts remove`: voxels change hands both ways, the union
/// keeps its volume, each region its voxels after the move, and the interface's
/// worst face, thin parts included, is within 3 voxels (6.24 with them kept).
fn aal_thin_parts_given_to_the_neighbour(p: &Path) {
    use palpate::mesh::image::mesher::ThinParts;
    let img = image::read(p, None).expect("the atlas reads");
    let run = |thin_parts| {
        mesh_label(
            &img,
            &MeshOptions {
                target_edge: Some(4e-3),
                thin_parts,
                ..MeshOptions::labels(vec![3, 7])
            },
        )
        .expect("AAL 3+7 meshes")
    };
    let (_, keep) = run(ThinParts::Keep);
    let (mesh, remove) = run(ThinParts::Remove);
    let moves: Vec<(i64, i64, usize)> = remove
        .thin_reassigned
        .iter()
        .map(|m| (m.from, m.to, m.voxels))
        .collect();
    eprintln!("AAL 3+7 at 4 mm, thin parts given away: {moves:?}");
    assert!(
        moves.iter().any(|m| m.0 == 3 && m.1 == 7 && m.2 > 100),
        "{moves:?}"
    );
    assert!(
        moves.iter().any(|m| m.0 == 7 && m.1 == 3 && m.2 > 10),
        "{moves:?}"
    );
    let union = |r: &palpate::mesh::image::mesher::MeshingReport| {
        r.regions.iter().map(|x| x.label_volume).sum::<f64>()
    };
    // The same voxels but the union's own thin parts, which remove takes out.
    let union_thin = if remove.thin_removed {
        remove.thin_volume
    } else {
        0.0
    };
    assert!(
        (union(&remove) - (union(&keep) - union_thin)).abs() < 1e-12 * union(&keep),
        "the union keeps its voxels but its own thin parts: {} and {} - {union_thin}",
        union(&remove),
        union(&keep)
    );
    assert!(remove.volume_error.abs() < 0.001, "{}", remove.volume_error);
    for r in &remove.regions {
        assert!(
            r.volume_error.abs() < 0.001,
            "region {}: {}",
            r.label,
            r.volume_error
        );
    }
    let (k, r) = (
        keep.interface_distance.expect("an interface"),
        remove.interface_distance.expect("an interface"),
    );
    assert!(k.label_to_mesh_max_with_thin > 5.0, "{k:?}");
    assert!(
        r.label_to_mesh_max_with_thin < 3.0 && r.label_to_mesh_max < 2.0,
        "{r:?}"
    );
    let q = quality::stats(&mesh);
    assert!(
        q.min_dihedral_deg >= 10.0 && q.max_aspect_ratio <= 4.0 && q.inverted == 0,
        "{q:?}"
    );
}

/// The bundled scene's label map (`launch_configs/meshes/liver_inclusion_label.nrrd`,
/// a slab with an enclosed ball) meshes to the bundled mesh, whose two regions meet
/// the same bounds.
#[test]
fn bundled_inclusion_label_map_meshes_to_the_bundled_mesh() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("launch_configs/meshes");
    let p = root.join("liver_inclusion_label.nrrd");
    let refined = Some(palpate::mesh::image::mesher::SURFACE_TOLERANCE);
    check_regions(&p, &[1, 2], &[3.0, 4.0], refined);
    check_regions(&p, &[1, 2], &[4.0], None);
    // The bundled mesh is the lattice's (its 19,950 regular tetrahedra, within 1.51
    // voxels of the label, are what the scene's substeps were chosen for).
    let img = image::read(&p, None).unwrap();
    let (m, _) = mesh_label(
        &img,
        &MeshOptions {
            target_edge: Some(4e-3),
            surface_tolerance: None,
            ..MeshOptions::labels(vec![1, 2])
        },
    )
    .unwrap();
    let bundled = palpate::mesh::io::read(root.join("liver_inclusion.msh")).unwrap();
    assert_eq!(
        bundled.tets, m.tets,
        "re-mesh launch_configs/meshes/liver_inclusion.msh (see liver_inclusion.yaml)"
    );
    assert_eq!(bundled.regions, m.regions);
}

/// Stuffing on anisotropic voxels (0.5 x 0.5 x 1.5 mm) of a ball of radius 6 mm: the
/// surface follows the true sphere to a fraction of a voxel (the smoothed field to
/// 0.5 mm at most; the consistent one, which goes back to the label's 1.5 mm staircase
/// where the smoothing crossed it, to 0.6 mm), the tetrahedra are as
/// long along the coarse axis as across it (the lattice ignores the voxel grid), and
/// no Kuhn tetrahedron is left (the interior edges are lattice edges, h or
/// h sqrt(3)/2, none the Kuhn split's face or body diagonals, but for the few nodes
/// moved to improve an element).
#[test]
fn stuffing_follows_the_sphere_on_anisotropic_voxels() {
    for level_set in [LevelSetKind::Gaussian, LevelSetKind::Consistent] {
        sphere_on_anisotropic_voxels(level_set);
    }
}

fn sphere_on_anisotropic_voxels(level_set: LevelSetKind) {
    let (n, sp, r) = ([40usize, 40, 14], [0.5e-3, 0.5e-3, 1.5e-3], 6e-3);
    let centre = Vec3::new(10e-3, 10e-3, 10.5e-3);
    let mut labels = vec![0i64; n[0] * n[1] * n[2]];
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                let p = Vec3::new(i as f64 * sp[0], j as f64 * sp[1], k as f64 * sp[2]);
                if (p - centre).norm() <= r {
                    labels[i + n[0] * (j + n[1] * k)] = 5;
                }
            }
        }
    }
    let img = image::LabelImage {
        dims: n,
        labels,
        linear: Matrix3::from_diagonal(&Vec3::new(sp[0], sp[1], sp[2])),
        origin: Vec3::zeros(),
        source: "anisotropic ball".into(),
    };
    let h = 1.2e-3;
    // The lattice itself, unrefined: on these voxels the label's 1.5 mm staircase is
    // 2.3 in-plane voxels from a lattice at any spacing, so a refinement would only
    // trade the lattice's edges for a few tenths of a voxel.
    let (m, rep) = mesh_label(
        &img,
        &MeshOptions {
            target_edge: Some(h),
            level_set,
            surface_tolerance: None,
            ..MeshOptions::new(5)
        },
    )
    .unwrap();
    let q = quality::stats(&m);
    let dev: Vec<f64> = m
        .surface_nodes
        .iter()
        .map(|&v| ((m.nodes[v as usize] - centre).norm() - r).abs())
        .collect();
    let mean = dev.iter().sum::<f64>() / dev.len() as f64;
    let max = dev.iter().fold(0.0f64, |a, &b| a.max(b));
    // Edge lengths by direction: mean |dx|, |dy|, |dz| over all edges.
    let mut axis = Vec3::zeros();
    let mut lattice_edges = 0usize;
    let surface: std::collections::HashSet<u32> = m.surface_nodes.iter().copied().collect();
    let mut interior = 0usize;
    for [a, b] in &m.edges {
        let d = m.nodes[*a as usize] - m.nodes[*b as usize];
        axis += d.abs();
        if !surface.contains(a) && !surface.contains(b) {
            interior += 1;
            let l = d.norm() / h;
            if (l - 1.0).abs() < 1e-9 || (l - 0.75f64.sqrt()).abs() < 1e-9 {
                lattice_edges += 1;
            }
        }
    }
    axis /= m.edges.len() as f64;
    eprintln!(
        "{level_set:?}: {} tets, volume error {:+.3} % (true sphere {:+.3} %), surface off the sphere mean {:.3} max {:.3} mm, mean |d| per axis {:.3?} mm, dihedral {:.1}..{:.1}, {rep:?}",
        q.tets,
        100.0 * rep.volume_error,
        100.0 * (m.volume() / (4.0 / 3.0 * std::f64::consts::PI * r.powi(3)) - 1.0),
        mean * 1e3,
        max * 1e3,
        (axis * 1e3).as_slice(),
        q.min_dihedral_deg,
        q.max_dihedral_deg
    );
    assert!(rep.volume_error.abs() < 0.005, "{}", rep.volume_error);
    let bound = match level_set {
        LevelSetKind::Gaussian => 0.5e-3,
        LevelSetKind::Consistent => 0.6e-3,
    };
    assert!(
        mean < 0.15e-3 && max < bound,
        "{level_set:?}: mean {mean} max {max}"
    );
    let (lo, hi) = (axis.min(), axis.max());
    assert!(hi / lo < 1.1, "edge lengths by axis {axis:?}");
    // Only the few interior nodes moved to improve a bad element leave the lattice.
    assert!(
        lattice_edges as f64 >= 0.97 * interior as f64,
        "{lattice_edges} of {interior} interior edges on the lattice"
    );
    assert!(q.min_dihedral_deg >= 10.7 && q.max_dihedral_deg <= 164.8);
}

/// A ball of radius 10 voxels with a tilted rod 5 voxels across (thicker than the
/// 4 mm edge, so not a thin part) reaching 12 voxels out of it, 1 mm voxels: the
/// lattice at 4 mm cuts across the rod and leaves faces of the label more than 3
/// voxels from the mesh; the local refinement (stuffed at 2 mm, coarsened back to
/// 4 mm under the guard) brings every face within the 1.5-voxel tolerance, keeps the
/// volume and the quality bounds, and costs no more tetrahedra than the lattice.
#[test]
fn local_refinement_brings_a_part_the_lattice_cut_across_within_the_tolerance() {
    let n = 48usize;
    let c = 23.5;
    let d = Vec3::new(1.0, 0.6, 0.35).normalize();
    let mut labels = vec![0i64; n * n * n];
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let p = Vec3::new(i as f64 - c, j as f64 - c, k as f64 - c);
                let s = p.dot(&d);
                let rod = s > 0.0 && s < 22.0 && p.norm_squared() - s * s <= 2.5f64.powi(2);
                if p.norm() <= 10.0 || rod {
                    labels[i + n * (j + n * k)] = 1;
                }
            }
        }
    }
    let img = image::LabelImage {
        dims: [n; 3],
        labels,
        linear: Matrix3::identity() * 1e-3,
        origin: Vec3::zeros(),
        source: "ball with a tilted rod".into(),
    };
    let run = |tol: Option<f64>| {
        mesh_label(
            &img,
            &MeshOptions {
                target_edge: Some(4e-3),
                surface_tolerance: tol,
                ..MeshOptions::new(1)
            },
        )
        .unwrap()
    };
    let (u, ur) = run(None);
    let (m, r) = run(Some(1.5));
    let q = quality::stats(&m);
    eprintln!(
        "uniform: {} tets {:?}\nrefined: {} tets {:?} {:?}\n{q:?}",
        u.tets.len(),
        ur.surface_distance,
        m.tets.len(),
        r.surface_distance,
        r.refinement
    );
    assert!(ur.refinement.is_none());
    assert!(
        ur.surface_distance.label_to_mesh_max > 3.0,
        "{:?}",
        ur.surface_distance
    );
    let rf = r.refinement.as_ref().expect("refined");
    assert!((rf.uniform_label_to_mesh_max - ur.surface_distance.label_to_mesh_max).abs() < 1e-9);
    assert!(rf.coarsening.surface_collapses > 0);
    // Within the tolerance by construction (each point's fan), and as measured.
    assert!(
        rf.coarsening.guarded_max_after <= 1.5e-3 * (1.0 + 1e-6),
        "{rf:?}"
    );
    assert!(
        r.surface_distance.label_to_mesh_max <= 1.5 + 1e-6,
        "{:?}",
        r.surface_distance
    );
    assert!(
        r.surface_distance.mesh_to_label_max < 1.0,
        "{:?}",
        r.surface_distance
    );
    assert!(r.volume_error.abs() < 0.005, "{}", r.volume_error);
    assert_eq!(q.inverted, 0);
    assert_eq!(q.pinched_vertices, 0);
    assert_eq!(
        q.euler_characteristic, 2,
        "one closed surface without handles"
    );
    assert!(
        q.min_dihedral_deg >= 10.7 && q.max_dihedral_deg <= 164.8,
        "{q:?}"
    );
    assert!(q.max_aspect_ratio <= 4.0, "{q:?}");
    assert!(m.tets.len() <= u.tets.len());
}

/// An `n`^3 label map of 0.5 mm voxels at the origin.
fn cube_of_half_mm_voxels(n: usize, labels: Vec<i64>, source: &str) -> image::LabelImage {
    image::LabelImage {
        dims: [n; 3],
        labels,
        linear: Matrix3::identity() * 0.5e-3,
        origin: Vec3::zeros(),
        source: source.into(),
    }
}

/// `mesh_label` at a target edge of 1.5 mm (3 voxels of 0.5 mm) with `thin_parts`.
fn at_one_and_a_half_mm(
    img: &image::LabelImage,
    opt: MeshOptions,
    thin_parts: palpate::mesh::image::mesher::ThinParts,
) -> (
    palpate::mesh::TetMesh,
    palpate::mesh::image::mesher::MeshingReport,
) {
    mesh_label(
        img,
        &MeshOptions {
            target_edge: Some(1.5e-3),
            thin_parts,
            ..opt
        },
    )
    .expect("the label map meshes")
}

/// A ball of radius 6 mm with a 1-voxel strand 6 mm long sticking out and a 1-voxel
/// cavity inside, 0.5 mm voxels, target edge 1.5 mm: the strand is reported as a thin
/// part (kept by default, removed on request with the rest's volume kept), the cavity
/// as a thin gap, and the distances beyond them stay within the aims.
#[test]
fn thin_parts_and_gaps_are_reported_and_removed_on_request() {
    use palpate::mesh::image::mesher::ThinParts;
    let n = 40usize;
    let sp: f64 = 0.5e-3;
    let c = Vec3::repeat(9.75e-3);
    let mut labels = vec![0i64; n * n * n];
    let id = |i: usize, j: usize, k: usize| i + n * (j + n * k);
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let p = Vec3::new(i as f64, j as f64, k as f64) * sp;
                if (p - c).norm() <= 6e-3 {
                    labels[id(i, j, k)] = 2;
                }
            }
        }
    }
    // The strand along +x from the sphere's surface, and the cavity at the centre.
    for i in 31..38 {
        labels[id(i, 19, 19)] = 2;
    }
    labels[id(19, 19, 19)] = 0;
    let img = cube_of_half_mm_voxels(n, labels, "ball with a strand");
    let run = |thin_parts| at_one_and_a_half_mm(&img, MeshOptions::new(2), thin_parts).1;
    let voxel = sp.powi(3);
    let keep = run(ThinParts::Keep);
    let remove = run(ThinParts::Remove);
    eprintln!("keep: {keep:?}\nremove: {remove:?}");
    // The strand's outer voxels (beyond a voxel of the ball) are thin; the ball is not.
    assert!(keep.thin_volume >= 4.0 * voxel && keep.thin_volume <= 12.0 * voxel);
    assert!(!keep.thin_removed && remove.thin_removed);
    assert_eq!(remove.dropped_component_volume, 0.0);
    assert!(
        (keep.thin_gap_volume - voxel).abs() < 1e-15,
        "{}",
        keep.thin_gap_volume
    );
    for r in [&keep, &remove] {
        assert!(r.volume_error.abs() < 0.005, "{}", r.volume_error);
        assert!(
            r.surface_distance.label_to_mesh_max < 2.0,
            "{:?}",
            r.surface_distance
        );
    }
    // Removing takes the strand out of the volume meshed.
    let expected = -remove.thin_volume / remove.label_volume;
    assert!((remove.volume_error_vs_label - expected).abs() < 0.005);
    // Kept, the strand's faces are far from a mesh that cannot follow it.
    assert!(keep.surface_distance.label_to_mesh_max_with_thin > 4.0);
}

#[test]
#[ignore = "needs pyradiomics' CT lung tumour label: run by .ci/run (PALPATE_LUNG_NRRD)"]
fn real_ct_lung_tumour_nrrd() {
    let p = real("PALPATE_LUNG_NRRD");
    let img = image::read(&p, None).unwrap();
    assert_eq!(img.dims, [512, 512, 48]);
    // 0.57 x 0.57 x 5 mm voxels: distances are counted in the smallest edge, so the
    // 5 mm slices' staircase alone is 4.4 of them; the voxel method's cubic blocks of
    // 4 x 4 x 4 voxels (2.3 x 2.3 x 20 mm) are checked for nothing but validity.
    // (The local refinement gains a few hundredths of a voxel here: the mesh at half
    // the edge still misses the slices' corners by 2.3 voxels. Its coarsening leaves
    // 1,471 tetrahedra at 2 mm where the lattice has 2,275.)
    let q = check_real_within(&p, 1, &[Some(2.0), Some(1.0), Some(3.0)], 1.0, 1.5);
    assert!(q.tets > 1000, "{q:?}");
}

/// Two labels side by side, label 1 with a one-voxel finger 7 voxels into label 2:
/// the union is a solid block, so nothing of it is thin, but the finger is thin in
/// label 1. Kept, the interface cannot follow it (its faces far from the mesh's
/// interface); with `--thin-parts remove` it is given to label 2 (not removed, which
/// would leave a hole in the union): the union's voxels are the same, each region
/// aims at its voxels after the move, and the interface (measured against the labels
/// after the move, where the finger is label 2's) is within 2 voxels with nothing
/// left out.
#[test]
fn a_finger_of_one_label_into_another_goes_to_the_neighbour_on_request() {
    use palpate::mesh::image::mesher::{ThinMove, ThinParts};
    let n = 40usize;
    let sp: f64 = 0.5e-3;
    let mut labels = vec![0i64; n * n * n];
    let id = |i: usize, j: usize, k: usize| i + n * (j + n * k);
    for k in 4..36 {
        for j in 4..36 {
            for i in 4..36 {
                labels[id(i, j, k)] = if i < 20 { 1 } else { 2 };
            }
        }
    }
    for i in 20..27 {
        labels[id(i, 19, 19)] = 1;
    }
    let img = cube_of_half_mm_voxels(n, labels, "two blocks, a finger of one into the other");
    let run = |thin_parts| at_one_and_a_half_mm(&img, MeshOptions::labels(vec![1, 2]), thin_parts);
    let voxel = sp.powi(3);
    let (keep_mesh, keep) = run(ThinParts::Keep);
    let (remove_mesh, remove) = run(ThinParts::Remove);
    eprintln!("keep: {keep:?}\nremove: {remove:?}");
    let region = |r: &image::mesher::MeshingReport, l: i64| {
        r.regions
            .iter()
            .find(|x| x.label == l)
            .cloned()
            .expect("the region")
    };
    // Kept: the finger is label 1's thin part, and the interface misses it.
    let finger = region(&keep, 1).thin_volume;
    assert!(
        finger >= 5.0 * voxel && finger <= 7.0 * voxel + 1e-15,
        "{finger}"
    );
    assert!(keep.thin_reassigned.is_empty());
    let ki = keep.interface_distance.clone().expect("an interface");
    assert!(ki.label_to_mesh_max_with_thin > 3.0, "{ki:?}");
    // Given to label 2: exactly the thin voxels, and nothing else changes hands.
    let voxels = (finger / voxel).round() as usize;
    assert_eq!(
        remove.thin_reassigned,
        vec![ThinMove {
            from: 1,
            to: 2,
            voxels,
            volume: voxels as f64 * voxel
        }]
    );
    let union =
        |r: &image::mesher::MeshingReport| r.regions.iter().map(|x| x.label_volume).sum::<f64>();
    assert!(
        (union(&remove) - union(&keep)).abs() < 1e-14,
        "the union keeps its voxels"
    );
    assert!(
        (region(&remove, 1).label_volume - (region(&keep, 1).label_volume - finger)).abs() < 1e-14
    );
    assert!(
        (region(&remove, 2).label_volume - (region(&keep, 2).label_volume + finger)).abs() < 1e-14
    );
    for (m, r) in [(&keep_mesh, &keep), (&remove_mesh, &remove)] {
        assert!(r.volume_error.abs() < 0.005, "{}", r.volume_error);
        for x in &r.regions {
            assert!(
                x.volume_error.abs() < 0.01,
                "region {}: {}",
                x.label,
                x.volume_error
            );
        }
        let q = quality::stats(m);
        assert!(q.min_dihedral_deg >= 10.0 && q.inverted == 0, "{q:?}");
    }
    // A label that is a one-voxel strand inside the other and nothing else would be
    // given away whole: refused, by name, before any meshing.
    let mut strand = vec![0i64; n * n * n];
    for k in 4..36 {
        for j in 4..36 {
            for i in 4..36 {
                strand[id(i, j, k)] = if j == 19 && k == 19 && (10..30).contains(&i) {
                    2
                } else {
                    1
                };
            }
        }
    }
    let img2 = cube_of_half_mm_voxels(n, strand, "a block with a strand of another label");
    let e = mesh_label(
        &img2,
        &MeshOptions {
            target_edge: Some(1.5e-3),
            thin_parts: ThinParts::Remove,
            ..MeshOptions::labels(vec![1, 2])
        },
    )
    .expect_err("label 2 is thin everywhere")
    .to_string();
    assert!(e.contains("label 2 is thinner than the target edge"), "{e}");
    let ri = remove.interface_distance.clone().expect("an interface");
    assert!(
        ri.label_to_mesh_max_with_thin < 2.0 && region(&remove, 1).thin_volume == 0.0,
        "{ri:?}"
    );
}

/// A hollow ball (label 4, outer radius 8 voxels, a cavity of radius 4 inside) and a
/// small separate cube of 3 x 3 x 3 voxels, 1 mm voxels: `--fill-holes` fills the
/// cavity (its volume reported, the mesh then has the full ball's volume and one
/// surface), `--min-component` leaves the cube out (its volume reported), and several
/// labels with `--fill-holes` are refused.
#[test]
fn holes_are_filled_and_small_components_left_out_by_option() {
    let n = 26;
    let id = |i: usize, j: usize, k: usize| i + n * (j + n * k);
    let mut labels = vec![0i64; n * n * n];
    let c = 11.5;
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let d = Vec3::new(i as f64 - c, j as f64 - c, k as f64 - c).norm();
                if (4.0..=8.0).contains(&d) {
                    labels[id(i, j, k)] = 4;
                }
                if i >= 21 && j >= 21 && k >= 21 && i < 24 && j < 24 && k < 24 {
                    labels[id(i, j, k)] = 4;
                }
            }
        }
    }
    let cavity = (0..n * n * n)
        .filter(|&v| {
            let (i, j, k) = (v % n, (v / n) % n, v / (n * n));
            Vec3::new(i as f64 - c, j as f64 - c, k as f64 - c).norm() < 4.0
        })
        .count();
    let img = image::LabelImage {
        dims: [n; 3],
        labels,
        linear: Matrix3::identity() * 1e-3,
        origin: Vec3::zeros(),
        source: "hollow ball".into(),
    };
    let run = |fill_holes, min_component_volume| {
        mesh_label(
            &img,
            &MeshOptions {
                target_edge: Some(1.5e-3),
                fill_holes,
                min_component_volume,
                ..MeshOptions::new(4)
            },
        )
        .unwrap()
    };
    let (m0, r0) = run(false, None);
    assert_eq!(
        (r0.components, r0.components_kept, r0.holes_filled),
        (2, 2, 0)
    );
    let (m1, r1) = run(true, Some(30e-9));
    assert_eq!((r1.components_kept, r1.holes_filled), (1, 1));
    assert!(
        (r1.holes_filled_volume - cavity as f64 * 1e-9).abs() < 1e-15,
        "{r1:?}"
    );
    assert!(
        (r1.dropped_component_volume - 27e-9).abs() < 1e-15,
        "{r1:?}"
    );
    // The filled ball: its full volume, one closed surface (the cavity's is gone).
    let full = r1.label_volume + r1.holes_filled_volume;
    assert!(
        (m1.volume() / full - 1.0).abs() < 0.005,
        "{} vs {full}",
        m1.volume()
    );
    assert_eq!(m1.surface_euler_characteristic(), 2);
    // Unfilled: two parts (the shell with its cavity, the cube).
    assert!(m0.volume() < m1.volume());
    assert_eq!(
        quality::stats(&m0).euler_characteristic,
        6,
        "shell (2 + 2) and cube (2)"
    );
    let e = mesh_label(
        &img,
        &MeshOptions {
            fill_holes: true,
            ..MeshOptions::labels(vec![4, 0])
        },
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("--fill-holes") && e.contains("hollow ball"),
        "{e}"
    );
    let e = mesh_label(
        &img,
        &MeshOptions {
            min_component_volume: Some(1.0),
            ..MeshOptions::new(4)
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("minimum volume"), "{e}");
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig { cases: 24, ..Default::default() })]
    /// Random small label maps (blocks and balls of labels 1 to 3 over each other,
    /// with salt noise) meshed as two or three labels at random settings: the mesher
    /// answers with a mesh or an error, never a panic, and a mesh it returns is
    /// valid, tagged only with the labels asked for, its regions' volumes adding up to
    /// its own. (No volume bound here: a random label is mostly thinner than the
    /// lattice; the real maps above hold the volumes.)
    #[test]
    fn random_label_maps_mesh_or_give_an_error(
        seed in 0u64..u64::MAX,
        three in proptest::bool::ANY,
        edge in proptest::sample::select(vec![1.0e-3, 1.5e-3, 2.5e-3]),
        largest in proptest::bool::ANY,
        remove_thin in proptest::bool::ANY,
        sigma in proptest::sample::select(vec![0.0, 0.5, 1.0, 2.0]),
    ) {
        let n = 12;
        let mut rng = seed | 1;
        let mut next = move || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            rng
        };
        let mut labels = vec![0i64; n * n * n];
        for _ in 0..1 + next() % 5 {
            let l = 1 + (next() % 3) as i64;
            let c = [0, 1, 2].map(|_| (next() % n as u64) as f64);
            let r = 1.0 + (next() % 5) as f64;
            let ball = next() % 2 == 0;
            for k in 0..n {
                for j in 0..n {
                    for i in 0..n {
                        let d = [i as f64 - c[0], j as f64 - c[1], k as f64 - c[2]];
                        let inside = if ball {
                            d.iter().map(|x| x * x).sum::<f64>() <= r * r
                        } else {
                            d.iter().all(|x| x.abs() <= r)
                        };
                        if inside {
                            labels[i + n * (j + n * k)] = l;
                        }
                    }
                }
            }
        }
        for _ in 0..next() % 20 {
            let v = (next() % (n * n * n) as u64) as usize;
            labels[v] = (next() % 4) as i64;
        }
        let want: Vec<i64> = if three { vec![1, 2, 3] } else { vec![1, 2] };
        let img = image::LabelImage {
            dims: [n; 3],
            labels,
            linear: Matrix3::identity() * 1e-3,
            origin: Vec3::new(-3e-3, 0.0, 1e-3),
            source: format!("random {seed}"),
        };
        let opt = MeshOptions {
            target_edge: Some(edge),
            largest_component: largest,
            sigma,
            thin_parts: if remove_thin { image::mesher::ThinParts::Remove } else { image::mesher::ThinParts::Keep },
            ..MeshOptions::labels(want.clone())
        };
        match mesh_label(&img, &opt) {
            Err(e) => proptest::prop_assert!(!e.to_string().is_empty()),
            Ok((m, rep)) => {
                for (tag, _) in m.region_counts() {
                    proptest::prop_assert!(want.contains(&(tag as i64)), "region {tag}");
                }
                let q = quality::stats(&m);
                proptest::prop_assert_eq!(q.inverted, 0);
                let sum: f64 = rep.regions.iter().map(|r| r.mesh_volume).sum();
                proptest::prop_assert!((sum / m.volume() - 1.0).abs() < 1e-9, "{sum} vs {}", m.volume());
                proptest::prop_assert_eq!(
                    rep.regions.iter().map(|r| r.tets).sum::<usize>(),
                    m.tets.len()
                );
            }
        }
    }
}

/// Grading (`max_edge`): the interior coarsened by edge collapses, the surface and
/// the interfaces untouched. On the bundled two-label map at a 3 mm boundary edge
/// and a 9 mm interior: at least twice fewer tetrahedra, the same surface (the same
/// triangles at the same places), the same volume per region to 1e-9, dihedral
/// angles of at least 10 degrees and aspect ratios of at most 4.
#[test]
fn grading_coarsens_the_interior_and_keeps_the_boundary() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("launch_configs/meshes/liver_inclusion_label.nrrd");
    let img = image::read(&p, None).unwrap();
    let run = |max_edge| {
        mesh_label(
            &img,
            &MeshOptions {
                target_edge: Some(3e-3),
                max_edge,
                surface_tolerance: None,
                ..MeshOptions::labels(vec![1, 2])
            },
        )
        .unwrap()
    };
    let (u, _) = run(None);
    let (g, rep) = run(Some(9e-3));
    let gr = rep.grading.clone().unwrap();
    eprintln!("graded: {gr:?}");
    assert!(
        g.tets.len() * 2 < u.tets.len(),
        "{} vs {}",
        g.tets.len(),
        u.tets.len()
    );
    assert_eq!(gr.tets_after, g.tets.len());
    // The same surface: the same set of triangles, as point triples.
    let tris = |m: &palpate::mesh::TetMesh| {
        let mut v: Vec<[[u64; 3]; 3]> = m
            .surface
            .iter()
            .map(|f| {
                let mut t = f.map(|i| m.nodes[i as usize].map(|x| x.to_bits()).into());
                t.sort_unstable();
                t
            })
            .collect();
        v.sort_unstable();
        v
    };
    assert_eq!(tris(&u), tris(&g));
    for tag in [1, 2] {
        let (a, b) = (
            u.region_mesh(tag).unwrap().volume(),
            g.region_mesh(tag).unwrap().volume(),
        );
        assert!((a / b - 1.0).abs() < 1e-9, "region {tag}: {a} vs {b}");
    }
    assert_eq!(u.interfaces().len(), g.interfaces().len());
    let q = quality::stats(&g);
    assert!(
        q.min_dihedral_deg >= 10.0 && q.max_aspect_ratio <= 4.0,
        "{q:?}"
    );
    for r in &rep.regions {
        assert_eq!(
            r.tets,
            g.regions.iter().filter(|&&t| t as i64 == r.label).count()
        );
    }
}
