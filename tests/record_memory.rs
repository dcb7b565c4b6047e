//! Recordings of any length in bounded memory, counted by a global allocator.
//!
//! Writing: the mcap crate keeps every chunk's index (about 1 KB with 21 channels)
//! until the summary is written, 40 MB an hour at the recorder's ten chunks a second;
//! Palpate's patch of it (vendor/README.md, `Writer::spill_chunk_indexes`) writes
//! them to a file instead. The live heap is counted while a writer closes 20,000
//! chunks; the file is then read back: every chunk is in the summary's index.
//!
//! Reading: `replay --verify` reads the recording as it goes (`replay/feed.rs`), so
//! its peak heap is a fraction of the recording's messages, not all of them.

mod common;

use common::counting::{Counting, LIVE, PEAK};
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::sync::atomic::Ordering;
use std::sync::Mutex;

/// The tests count one process-wide heap: one at a time.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

#[global_allocator]
static GLOBAL: Counting = Counting;

const CHANNELS: u16 = 21;
const CHUNKS: usize = 20_000;

/// Writes `CHUNKS` chunks of one message per channel each (as the recorder's flush
/// closes one), spilling the chunk indexes or not; the live heap bytes after the
/// first 1,000 chunks and at the end.
fn write(path: &std::path::Path, spill: bool) -> (isize, isize) {
    let file = std::fs::File::create(path).unwrap();
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .create(BufWriter::new(file))
        .unwrap();
    if spill {
        w.spill_chunk_indexes(tempfile::tempfile_in(path.parent().unwrap()).unwrap());
    }
    let schema = w
        .add_schema("std_msgs/msg/UInt64", "ros2msg", b"uint64 data")
        .unwrap();
    let ids: Vec<u16> = (0..CHANNELS)
        .map(|k| {
            w.add_channel(schema, &format!("/t{k}"), "cdr", &BTreeMap::new())
                .unwrap()
        })
        .collect();
    let mut at_1000 = 0;
    for c in 0..CHUNKS {
        if c == 1000 {
            at_1000 = LIVE.load(Ordering::Relaxed);
        }
        for &id in &ids {
            let t = (c as u64 * CHANNELS as u64 + id as u64) * 1000;
            let header = mcap::records::MessageHeader {
                channel_id: id,
                sequence: c as u32,
                log_time: t,
                publish_time: t,
            };
            let mut data = vec![0, 1, 0, 0];
            data.extend_from_slice(&(c as u64).to_le_bytes());
            w.write_to_known_channel(&header, &data).unwrap();
        }
        w.flush().unwrap(); // closes the chunk
    }
    let end = LIVE.load(Ordering::Relaxed);
    let summary = w.finish().unwrap();
    assert_eq!(summary.stats.unwrap().chunk_count as usize, CHUNKS);
    (at_1000, end)
}

#[test]
fn a_recording_writer_spills_its_chunk_indexes_and_keeps_flat_memory() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let kept = dir.path().join("kept.mcap");
    let spilled = dir.path().join("spilled.mcap");
    let (a, b) = write(&kept, false);
    let grown_kept = b - a;
    let (a, b) = write(&spilled, true);
    let grown_spilled = b - a;
    eprintln!("live heap growth over chunks 1,000 to 20,000: {grown_kept} bytes kept, {grown_spilled} spilled");
    // Kept in memory, the 19,000 later chunks' indexes hold about 20 MB; spilled,
    // nothing grows but the writer's fixed buffers.
    assert!(
        grown_kept > 10 << 20,
        "without the spill the index should grow: {grown_kept} bytes"
    );
    assert!(
        grown_spilled < 64 << 10,
        "the writer grew by {grown_spilled} bytes over 19,000 chunks with its indexes spilled ({grown_kept} kept in memory)"
    );
    // Both files hold the same index, read by the mcap crate's own summary reader.
    let read = |p: &std::path::Path| {
        let buf = std::fs::read(p).unwrap();
        let s = mcap::Summary::read(&buf).unwrap().unwrap();
        let offsets: Vec<(u64, u64, u64)> = s
            .chunk_indexes
            .iter()
            .map(|c| {
                (
                    c.chunk_start_offset,
                    c.message_start_time,
                    c.message_end_time,
                )
            })
            .collect();
        let messages = mcap::MessageStream::new(&buf).unwrap().count();
        (s.stats.unwrap().chunk_count, offsets, messages)
    };
    let (n_kept, idx_kept, m_kept) = read(&kept);
    let (n_spilled, idx_spilled, m_spilled) = read(&spilled);
    assert_eq!(n_spilled as usize, CHUNKS);
    assert_eq!(idx_spilled.len(), CHUNKS);
    assert_eq!(
        (n_kept, &idx_kept, m_kept),
        (n_spilled, &idx_spilled, m_spilled)
    );
    assert_eq!(m_spilled, CHUNKS * CHANNELS as usize);
    // And Palpate's own reader (mcap info, recover, replay) reads it complete.
    let c = palpate::record::read::read_file(&spilled).unwrap();
    assert!(c.complete && c.stopped.is_none());
    assert_eq!(c.messages.len(), CHUNKS * CHANNELS as usize);
}

#[test]
fn a_verifying_replay_reads_the_recording_as_it_goes() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("long.mcap");
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    // 12 s of the demo press with every viewer topic: about 100 MB of messages.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_palpate"))
        .args(["simulate", "--scene"])
        .arg(root.join("launch_configs/scenes/box_demo.yaml"))
        .args(["--steps", "12000", "--record"])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (_, counts) = palpate::record::read::scan_file(&rec).unwrap();
    let bytes: u64 = counts.per_channel.values().map(|e| e.1).sum();
    assert!(
        bytes > 60 << 20,
        "the recording holds only {bytes} bytes of messages"
    );
    let before = LIVE.load(Ordering::Relaxed);
    PEAK.store(before, Ordering::Relaxed);
    let opt = palpate::replay::ReplayOptions {
        verify: true,
        ..Default::default()
    };
    let r = palpate::replay::replay(&rec, &opt).unwrap();
    let peak = PEAK.load(Ordering::Relaxed) - before;
    eprintln!(
        "replay --verify of {} ticks: peak heap {:.1} MB for {:.1} MB of messages",
        r.ticks,
        peak as f64 / 1e6,
        bytes as f64 / 1e6
    );
    assert!(r.divergence.is_none(), "{:?}", r.divergence);
    assert_eq!(r.ticks, 12_000);
    assert!(r.compared >= 24_000, "{} outputs compared", r.compared);
    // Read whole, the messages alone would be `bytes`; as it goes, about a second
    // of them (the look-ahead), one or two decompressed chunks (4.2 MB each here:
    // which depends on where the chunk boundaries fall against the look-ahead, so
    // on the recording's compressed sizes: two builds whose recordings differ in
    // rounding peaked at 24.4 and 28.7 MB here, with 4.2 and 8.4 MB of chunk
    // buffers live at their peaks by heaptrack) and the session: under a third of
    // `bytes`.
    assert!(
        (peak as u64) < bytes / 3,
        "the replay's heap peaked {peak} bytes above its start, for {bytes} bytes of messages"
    );
}
