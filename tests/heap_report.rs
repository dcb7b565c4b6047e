//! The node's heap report under the `palpate` binary's allocator (jemalloc, set in
//! `src/main.rs`; set the same way here): [`trim_heap`] counts the bytes jemalloc
//! has handed out and purges the pages freed since, which is what keeps a long
//! session's resident size with its heap (README, "Soak").

use palpate::ros::node::{heap_in_use, trim_heap};

#[global_allocator]
static ALLOCATOR: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

/// jemalloc's resident bytes (its data pages, metadata included).
fn resident() -> usize {
    tikv_jemalloc_ctl::epoch::advance().unwrap();
    tikv_jemalloc_ctl::stats::resident::read().unwrap()
}

#[test]
fn the_heap_report_counts_jemalloc_and_the_trim_hands_freed_pages_back() {
    const PIECES: usize = 256;
    const PIECE: usize = 16 << 10;
    trim_heap();
    let before = heap_in_use().expect("jemalloc counts the heap");
    // 4 MiB in 16 KiB pieces, each page written so that it is resident.
    let held: Vec<Vec<u8>> = (0..PIECES).map(|i| vec![i as u8 | 1; PIECE]).collect();
    trim_heap();
    let with = heap_in_use().unwrap();
    assert!(
        with >= before + (PIECES * PIECE) as u64,
        "{before} bytes before, {with} with 4 MiB more held"
    );
    assert!(held.iter().all(|p| p[PIECE - 1] != 0));
    drop(held);
    // Freed, the pages stay resident until jemalloc's decay (10 s) or a purge.
    let dirty = resident();
    trim_heap();
    let purged = resident();
    assert!(
        dirty >= purged + 3 * (1 << 20),
        "resident {dirty} bytes with the freed pages, {purged} after the trim"
    );
    let after = heap_in_use().unwrap();
    assert!(
        after < with - (3 << 20),
        "{after} bytes in use after the free, {with} before"
    );
}
