//! A recording's writer keeps flat memory however many chunks it closes: the mcap
//! crate keeps every chunk's index (about 1 KB with 21 channels) until the summary is
//! written, 40 MB an hour at the recorder's ten chunks a second; Palpate's patch of it
//! (vendor/README.md, `Writer::spill_chunk_indexes`) writes them to a file instead.
//! A global allocator counts the live heap bytes while a writer closes 20,000
//! chunks; the file is then read back: every chunk is in the summary's index.

use std::alloc::{GlobalAlloc, Layout, System};
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::sync::atomic::{AtomicIsize, Ordering};

struct Counting;

static LIVE: AtomicIsize = AtomicIsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LIVE.fetch_add(layout.size() as isize, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size() as isize, Ordering::Relaxed);
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LIVE.fetch_add(
            new_size as isize - layout.size() as isize,
            Ordering::Relaxed,
        );
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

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
