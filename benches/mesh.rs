//! Criterion bench of `mesh from-image`'s default mesher on the size issue 13 names:
//! a 20,000-tetrahedron organ from a 256^3 label map, on one core.
//!
//! The label is an organ-like body (an ellipsoid of 100 x 60 x 45 mm semi-axes with a
//! lobe bent off it) in a 256^3 image of 1 mm voxels (16.7 million voxels, 1.3 million
//! in the label). Two runs of about 20,000 tetrahedra: the lattice alone at a 9 mm
//! target edge (`surface_tolerance: None`), and the default, refined where the
//! lattice strays more than 1.5 voxels from the label (at 9 voxels of edge the
//! lattice's chords do), at 7.8 mm. The time covers every stage: label selection and
//! components, thin parts and gaps, level set, the volume-keeping secant passes of
//! stuffing, the quality pass, the refinement's stuffing at half the edge and its
//! guarded coarsening, and the surface distance. Run: `cargo bench --bench mesh`.

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Matrix3;
use palpate::mesh::image::mesher::{mesh_label, MeshOptions};
use palpate::mesh::image::LabelImage;
use palpate::mesh::Vec3;
use std::hint::black_box;

fn organ() -> LabelImage {
    let n = 256usize;
    let mut labels = vec![0i64; n * n * n];
    let c = Vec3::new(128.0, 128.0, 128.0);
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let p = Vec3::new(i as f64, j as f64, k as f64) - c;
                // Main body, and a lobe whose axis bends up along x.
                let body = (p.x / 100.0).powi(2) + (p.y / 60.0).powi(2) + (p.z / 45.0).powi(2);
                let q = p - Vec3::new(40.0, -35.0, 20.0 + 0.004 * (p.x - 40.0).powi(2));
                let lobe = (q.x / 55.0).powi(2) + (q.y / 30.0).powi(2) + (q.z / 25.0).powi(2);
                if body <= 1.0 || lobe <= 1.0 {
                    labels[i + n * (j + n * k)] = 7;
                }
            }
        }
    }
    LabelImage {
        dims: [n; 3],
        labels,
        linear: Matrix3::identity() * 1e-3,
        origin: Vec3::zeros(),
        source: "organ 256^3".into(),
    }
}

fn bench(c: &mut Criterion) {
    let img = organ();
    let runs = [
        (
            "organ_256_cubed_20k_tets",
            MeshOptions {
                target_edge: Some(9e-3),
                surface_tolerance: None,
                ..MeshOptions::new(7)
            },
        ),
        (
            "organ_256_cubed_20k_tets_refined",
            MeshOptions {
                target_edge: Some(7.8e-3),
                ..MeshOptions::new(7)
            },
        ),
    ];
    let mut g = c.benchmark_group("mesh_from_image");
    g.sample_size(10);
    for (name, opt) in &runs {
        let (m, rep) = mesh_label(&img, opt).unwrap();
        eprintln!(
            "{name}: {} tetrahedra, volume {:+.3} % of the label's {} voxels, label to mesh max {:.2} voxels",
            m.tets.len(),
            100.0 * rep.volume_error,
            rep.label_voxels,
            rep.surface_distance.label_to_mesh_max
        );
        for st in &rep.stages {
            eprintln!("  {}: {:.3} s", st.name, st.seconds);
        }
        g.bench_function(*name, |b| {
            b.iter(|| black_box(mesh_label(black_box(&img), opt).unwrap().0.tets.len()))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
