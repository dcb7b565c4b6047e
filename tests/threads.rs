//! The force pass on two threads gives the same bits as on one: the two halves and
//! their sum are fixed, only where they run changes (a recording made on either
//! replays on the other).

mod common;
use common::*;

fn run(threads: usize) -> (u64, f64) {
    let set = vec![format!("solver.threads={threads}")];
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
