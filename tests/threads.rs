//! The force pass on two threads gives the same bits as on one: the two halves and
//! their sum are fixed, only where they run changes (a recording made on either
//! replays on the other).

mod common;
use common::*;

fn run(threads: usize) -> (u64, f64) {
    run_with(threads, &[])
}

fn run_with(threads: usize, extra: &[&str]) -> (u64, f64) {
    let mut set = vec![format!("solver.threads={threads}")];
    set.extend(extra.iter().map(|s| s.to_string()));
    let mut sc = palpate::scene::load_with(scene("box_demo"), &set).unwrap();
    assert_eq!(sc.sim.threads(), threads);
    for _ in 0..400 {
        sc.drive_tools();
        sc.sim.step();
    }
    (sc.sim.state.hash(), sc.sim.contact.tools[0].output.force[2])
}

#[test]
fn one_and_two_threads_agree_bit_for_bit() {
    let (h1, f1) = run(1);
    let (h2, f2) = run(2);
    // In contact, so every term has worked.
    assert!(f1 > 0.01, "{f1}");
    assert_eq!(h1, h2);
    assert_eq!(f1.to_bits(), f2.to_bits());
}

#[test]
fn a_wrong_thread_count_is_named() {
    let e = palpate::scene::load_with(scene("box_demo"), &["solver.threads=3".into()])
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("solver.threads") && e.contains("1 or 2"), "{e}");
}

/// The FEM materials and backward Euler too: the per-tet passes, the rotations and
/// the implicit solve's products run in the same two fixed halves.
#[test]
fn fem_materials_agree_bit_for_bit_on_one_and_two_threads() {
    for extra in [
        &["material.model=neo_hookean"][..],
        &["material.model=corotated"][..],
        &[
            "material.model=corotated",
            "solver.integrator=backward_euler",
            "solver.substeps=1",
        ][..],
    ] {
        let (h1, f1) = run_with(1, extra);
        let (h2, f2) = run_with(2, extra);
        assert!(f1 > 1e-3, "{extra:?}: in contact: {f1}");
        assert_eq!(h1, h2, "{extra:?}");
        assert_eq!(f1.to_bits(), f2.to_bits(), "{extra:?}");
    }
}
