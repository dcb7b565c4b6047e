//! A global allocator that counts the live heap and its peak, for the tests that
//! measure memory (`record_memory`, `dds_discovery_db`). A test binary installs it
//! itself:
//!
//! ```ignore
//! #[global_allocator]
//! static GLOBAL: common::counting::Counting = common::counting::Counting;
//! ```
//!
//! It can also keep the allocations made in a window of time ([`open_window`],
//! [`close_window`]) and tell, once, which of them are still live later
//! ([`survivors`]): memory a process keeps for good shows there, while the buffers
//! in flight at any one moment, which blur a comparison of the live heap at two
//! times, were either allocated outside the window or have been freed since.
//!
//! One heap per process: the tests of such a binary run one at a time.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicIsize, Ordering};
use std::sync::Mutex;

/// The bytes allocated and not yet freed.
pub static LIVE: AtomicIsize = AtomicIsize::new(0);
/// The most `LIVE` has been since a test last stored into it (allocations only).
pub static PEAK: AtomicIsize = AtomicIsize::new(0);

/// Whether allocations are being kept in [`WINDOW`] now.
static IN_WINDOW: AtomicBool = AtomicBool::new(false);
/// Whether [`WINDOW`] holds anything that a free must look for.
static KEEPING: AtomicBool = AtomicBool::new(false);
/// The allocations made in the window and not freed since: address -> size.
static WINDOW: Mutex<Option<HashMap<usize, usize>>> = Mutex::new(None);

thread_local! {
    /// Set while this thread updates [`WINDOW`] (whose own allocations must not
    /// be kept in it, nor wait on its lock).
    static BUSY: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f` on [`WINDOW`] unless this thread is already in it (or is exiting).
fn with_window(f: impl FnOnce(&mut HashMap<usize, usize>)) {
    let entered = BUSY.try_with(|b| !b.replace(true)).unwrap_or(false);
    if !entered {
        return;
    }
    if let Ok(mut w) = WINDOW.lock() {
        f(w.get_or_insert_with(HashMap::new));
    }
    let _ = BUSY.try_with(|b| b.set(false));
}

fn kept(ptr: *mut u8, size: usize, carried: bool) {
    if !ptr.is_null() && (carried || IN_WINDOW.load(Ordering::Relaxed)) {
        with_window(|w| {
            w.insert(ptr as usize, size);
        });
    }
}

/// Whether `ptr` was kept.
fn freed(ptr: *mut u8) -> bool {
    let mut was = false;
    if KEEPING.load(Ordering::Relaxed) {
        with_window(|w| was = w.remove(&(ptr as usize)).is_some());
    }
    was
}

/// Starts keeping every allocation made from now on (until [`close_window`]).
pub fn open_window() {
    with_window(|w| w.clear());
    KEEPING.store(true, Ordering::SeqCst);
    IN_WINDOW.store(true, Ordering::SeqCst);
}

/// Stops keeping new allocations; those kept are followed until they are freed
/// (and kept when they are reallocated).
pub fn close_window() {
    IN_WINDOW.store(false, Ordering::SeqCst);
}

/// The allocations made in the window and still live: (bytes, count). This ends
/// the window: from then on a free no longer looks it up.
pub fn survivors() -> (usize, usize) {
    IN_WINDOW.store(false, Ordering::SeqCst);
    KEEPING.store(false, Ordering::SeqCst);
    let mut out = (0, 0);
    with_window(|w| {
        out = (w.values().sum(), w.len());
        *w = HashMap::new();
    });
    out
}

/// The system allocator, counting into [`LIVE`] and [`PEAK`].
pub struct Counting;

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let now =
            LIVE.fetch_add(layout.size() as isize, Ordering::Relaxed) + layout.size() as isize;
        PEAK.fetch_max(now, Ordering::Relaxed);
        let ptr = unsafe { System.alloc(layout) };
        kept(ptr, layout.size(), false);
        ptr
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size() as isize, Ordering::Relaxed);
        freed(ptr);
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LIVE.fetch_add(
            new_size as isize - layout.size() as isize,
            Ordering::Relaxed,
        );
        // A block made in the window stays kept when it grows after it.
        let was = freed(ptr);
        let new = unsafe { System.realloc(ptr, layout, new_size) };
        kept(new, new_size, was);
        new
    }
}
