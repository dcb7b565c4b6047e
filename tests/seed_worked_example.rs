//! The derivable parts of the seed's worked example (MODEL.md section 4), through the
//! public API, in the seed's own numbers (the unit system cancels out of each check).
//!
//! Derivable: spring force 6, damping coefficient 0.9 at speed 4, volume force 5,
//! length correction 0.01 per node from 2.42 to 2.40, bending angle 0, p2 final
//! (0.01, 0, 0). Not derivable: the printed final p1 = (2.20, 0, 0): the correction
//! implies 2.41, and the speed's direction and the integrated step are not given.

use nalgebra::Matrix3;
use palpate::mesh::Vec3;
use palpate::model::{Springs, Tets};
use palpate::sim::constraints::{bending_sweep, length_sweep, max_bend};
use palpate::sim::forces::{spring_pass, volume_centroid_pass, CubicLinearLaw, Damping, SpringLaw};

fn seed_spring() -> Springs {
    // p1 rest (2, 0, 0), p2 rest (0, 0, 0).
    Springs {
        ends: vec![[0, 1]],
        rest_length: vec![2.0],
        rest_vector: vec![Vec3::new(2., 0., 0.)],
        rest_dir: vec![Vec3::new(1., 0., 0.)],
        stiffness_scale: vec![1.0],
        damping_cap: vec![f64::INFINITY],
        ..Default::default()
    }
}

#[test]
fn spring_force_is_six_towards_p2() {
    let law = CubicLinearLaw {
        k1: 4.0,
        k2: 2.0,
        dl_c: 1.5,
    };
    let x = vec![Vec3::new(3., 0., 0.), Vec3::zeros()];
    let v = vec![Vec3::zeros(); 2];
    let mut f = vec![Vec3::zeros(); 2];
    spring_pass::<_, false>(
        law,
        Damping { b0: 0.0, b1: 0.0 },
        0.1,
        &seed_spring(),
        &x,
        &v,
        &mut f,
    );
    assert!((f[0] - Vec3::new(-6., 0., 0.)).norm() < 1e-12, "{:?}", f[0]);
    assert!((f[1] - Vec3::new(6., 0., 0.)).norm() < 1e-12);
    // The same through the scene-level law (dl = 1 < dl_c = 1.5: cubic branch).
    assert_eq!(
        SpringLaw::CubicLinear {
            k1: 4.0,
            k2: 2.0,
            dl_c: 1.5
        }
        .force(1.0),
        6.0
    );
}

#[test]
fn damping_coefficient_is_point_nine_at_speed_four() {
    // p1 moving at 4 along the spring, p2 at rest: c = 0.5 + 0.1 * 4 = 0.9, force c s.
    let x = vec![Vec3::new(3., 0., 0.), Vec3::zeros()];
    let v = vec![Vec3::new(4., 0., 0.), Vec3::zeros()];
    let mut f = vec![Vec3::zeros(); 2];
    let law = CubicLinearLaw {
        k1: 0.0,
        k2: 0.0,
        dl_c: 1.5,
    };
    spring_pass::<_, true>(
        law,
        Damping { b0: 0.5, b1: 0.1 },
        0.1,
        &seed_spring(),
        &x,
        &v,
        &mut f,
    );
    assert!((f[0].x + 0.9 * 4.0).abs() < 1e-12, "{:?}", f[0]);
}

#[test]
fn volume_force_is_five() {
    // A tetrahedron with p1 as a corner, centroid (1, 0, 0), volume change -5 (compressed).
    let p1 = Vec3::new(3., 0., 0.);
    let others = [
        Vec3::new(0., 1., -1.),
        Vec3::new(0., -1., -1.),
        Vec3::new(1., 0., 2.),
    ];
    let c = (p1 + others[0] + others[1] + others[2]) / 4.0;
    assert!((c - Vec3::new(1., 0., 0.)).norm() < 1e-12);
    let x = vec![p1, others[0], others[1], others[2]];
    let mut t = [0u32, 1, 2, 3];
    if palpate::mesh::tet_volume(&x[0], &x[1], &x[2], &x[3]) < 0.0 {
        t.swap(2, 3);
    }
    let v = palpate::mesh::tet_volume(
        &x[t[0] as usize],
        &x[t[1] as usize],
        &x[t[2] as usize],
        &x[t[3] as usize],
    );
    let tets = Tets {
        nodes: vec![t],
        rest_volume: vec![v + 5.0],
        k3_scale: vec![1.0],
        stiffness: vec![1.0],
        poisson_ratio: vec![None],
    };
    let mut f = vec![Vec3::zeros(); 4];
    volume_centroid_pass(1.0, &tets, &x, &mut f);
    assert!((f[0] - Vec3::new(5., 0., 0.)).norm() < 1e-12, "{:?}", f[0]);
}

#[test]
fn length_correction_and_final_p2() {
    // After the dynamics the spring is 2.42 long (21 % > 20 %): each end moves 0.01.
    let mut x = vec![Vec3::new(2.42, 0., 0.), Vec3::zeros()];
    let mut support = Vec3::zeros();
    let st = length_sweep(
        0.2,
        &seed_spring(),
        &[1.0, 1.0],
        &[1.0, 1.0],
        &mut x,
        &mut support,
    );
    assert_eq!(st.violated, 1);
    assert!(
        (x[1] - Vec3::new(0.01, 0., 0.)).norm() < 1e-12,
        "p2 final {:?}",
        x[1]
    );
    // p1 ends at 2.41 (not the printed 2.20, which does not follow from the numbers).
    assert!((x[0].x - 2.41).abs() < 1e-12);
    assert!(((x[0] - x[1]).norm() - 2.40).abs() < 1e-12);
}

#[test]
fn bending_is_zero_and_satisfied() {
    let mut x = vec![Vec3::new(2.42, 0., 0.), Vec3::zeros()];
    let id = Matrix3::identity();
    assert_eq!(max_bend(&id, &seed_spring(), &x), 0.0);
    let mut support = Vec3::zeros();
    let st = bending_sweep(
        30f64.to_radians(),
        None,
        &seed_spring(),
        &[1.0, 1.0],
        &[1.0, 1.0],
        &mut x,
        &mut support,
    );
    assert_eq!(st.violated, 0);
}
