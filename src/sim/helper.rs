//! A second core for the force pass: one helper thread that spins while work is
//! likely (within a step, between substeps) and parks when idle.
//!
//! A general thread pool hands work over with a sleep and a wake-up on both sides;
//! in a virtual machine that costs tens of microseconds, more than half a force pass
//! at haptic sizes (measured: rayon's `join` made a 12,000-tet step slower). Here the
//! helper spins for [`SPIN`] after each job, so the next substep's hand-over is a
//! store and a load; after a quiet spell (between the loop's ticks) it parks, and the
//! first hand-over of the next step pays one unpark.

use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long the helper spins for new work before it parks.
pub const SPIN: Duration = Duration::from_millis(2);

/// Spin iterations between two `yield_now`s of a spinning thread (a few
/// microseconds of spinning; a yield costs about one).
const YIELD_EVERY: u32 = 256;

const IDLE: u8 = 0;
const POSTED: u8 = 1;
const DONE: u8 = 2;
const RUNNING: u8 = 3;

/// A job: a borrowed closure whose lifetime [`Helper::join`] guarantees by waiting.
struct JobPtr(*const (dyn Fn() + Sync + 'static));
// SAFETY: the pointee is Sync, and `join` keeps it alive until the helper is done.
unsafe impl Send for JobPtr {}

struct Inner {
    job: Mutex<Option<JobPtr>>,
    state: AtomicU8,
    stop: AtomicBool,
    panicked: AtomicBool,
}

impl Inner {
    /// Takes a posted job (`POSTED` to `RUNNING`, so that the helper and the caller
    /// never both take it) and runs it, recording a panic; false when none was
    /// posted or the other side took it.
    fn take_and_run(&self) -> bool {
        if self.state.load(Ordering::Acquire) != POSTED
            || self
                .state
                .compare_exchange(POSTED, RUNNING, Ordering::AcqRel, Ordering::Acquire)
                .is_err()
        {
            return false;
        }
        let job = self.job.lock().unwrap_or_else(|e| e.into_inner()).take();
        if let Some(JobPtr(p)) = job {
            // SAFETY: `join` posted this pointer and waits (for DONE, or runs it
            // itself) before the closure goes out of scope.
            let f = unsafe { &*p };
            if std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).is_err() {
                self.panicked.store(true, Ordering::Release);
            }
        }
        true
    }
}

/// One round of a spin-wait: a spin hint, and every [`YIELD_EVERY`] rounds the core
/// given away (on a loaded machine the thread waited for may need this very core).
#[inline]
fn spin(spins: &mut u32) {
    *spins = spins.wrapping_add(1);
    if spins.is_multiple_of(YIELD_EVERY) {
        std::thread::yield_now();
    } else {
        std::hint::spin_loop();
    }
}

/// The helper thread. Cloning a simulation shares it; `join` calls are serialised.
pub struct Helper {
    inner: Arc<Inner>,
    busy: Mutex<()>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for Helper {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Helper")
    }
}

impl Helper {
    /// Starts the helper thread.
    pub fn new() -> std::io::Result<Helper> {
        let inner = Arc::new(Inner {
            job: Mutex::new(None),
            state: AtomicU8::new(IDLE),
            stop: AtomicBool::new(false),
            panicked: AtomicBool::new(false),
        });
        let me = inner.clone();
        let thread = std::thread::Builder::new()
            .name("palpate-helper".into())
            .spawn(move || {
                let mut last = Instant::now();
                let mut spins = 0u32;
                loop {
                    if me.stop.load(Ordering::Acquire) {
                        return;
                    }
                    if me.take_and_run() {
                        me.state.store(DONE, Ordering::Release);
                        last = Instant::now();
                        continue;
                    }
                    if last.elapsed() < SPIN {
                        spin(&mut spins);
                    } else {
                        std::thread::park_timeout(Duration::from_millis(5));
                    }
                }
            })?;
        Ok(Helper {
            inner,
            busy: Mutex::new(()),
            thread: Some(thread),
        })
    }

    /// Runs `a` here and `b` on the helper, and returns when both are done.
    pub fn join<A: FnOnce(), B: FnOnce() + Send>(&self, a: A, b: B) {
        let _busy = self.busy.lock().unwrap_or_else(|e| e.into_inner());
        let cell = Mutex::new(Some(b));
        let run = || {
            if let Some(f) = cell.lock().unwrap_or_else(|e| e.into_inner()).take() {
                f()
            }
        };
        let r: &(dyn Fn() + Sync) = &run;
        // SAFETY: only the lifetime is erased; `Wait` below blocks (also when `a`
        // panics) until the helper has finished with the closure.
        let p: *const (dyn Fn() + Sync + 'static) = unsafe { std::mem::transmute(r) };
        *self.inner.job.lock().unwrap_or_else(|e| e.into_inner()) = Some(JobPtr(p));
        self.inner.state.store(POSTED, Ordering::Release);
        if let Some(t) = &self.thread {
            t.thread().unpark();
        }
        struct Wait<'a>(&'a Inner);
        impl Drop for Wait<'_> {
            fn drop(&mut self) {
                // The helper has not started the job (it may not have a core): run
                // it here rather than wait for it.
                if self.0.take_and_run() {
                    self.0.state.store(IDLE, Ordering::Release);
                    return;
                }
                let mut spins = 0u32;
                while self.0.state.load(Ordering::Acquire) != DONE {
                    spin(&mut spins);
                }
                self.0.state.store(IDLE, Ordering::Release);
            }
        }
        let wait = Wait(&self.inner);
        a();
        drop(wait);
        if self.inner.panicked.swap(false, Ordering::AcqRel) {
            panic!("the force pass panicked on the helper thread");
        }
    }
}

impl Drop for Helper {
    fn drop(&mut self) {
        self.inner.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

/// Runs `a` here and `b` on the helper thread when there is one, else one after the
/// other; they must touch disjoint data, so the results are the same either way.
pub fn both<RA, RB: Send>(
    pool: &Option<Arc<Helper>>,
    a: impl FnOnce() -> RA,
    b: impl FnOnce() -> RB + Send,
) -> (RA, RB) {
    match pool {
        Some(p) => {
            let (mut ra, mut rb) = (None, None);
            p.join(|| ra = Some(a()), || rb = Some(b()));
            (
                ra.expect("join ran the first half"),
                rb.expect("join ran the second half"),
            )
        }
        None => {
            let ra = a();
            (ra, b())
        }
    }
}

/// One constraint sweep in the blocks of [`crate::model::Springs::blocks`]: the two
/// node-disjoint blocks side by side on their halves of `x` (or one after the other:
/// the same result), then the springs between them on all of it. `sweep(range,
/// offset, x, support)` sweeps the springs of `range` on positions starting at node
/// `offset`. Adds the supports in a fixed order; returns the constraints found
/// violated.
pub fn sweep_in_blocks(
    pool: &Option<Arc<Helper>>,
    springs: &crate::model::Springs,
    x: &mut [crate::mesh::Vec3],
    support: &mut crate::mesh::Vec3,
    sweep: impl Fn(
            std::ops::Range<usize>,
            usize,
            &mut [crate::mesh::Vec3],
            &mut crate::mesh::Vec3,
        ) -> crate::sim::constraints::SweepStats
        + Sync,
) -> u32 {
    use crate::mesh::Vec3;
    let [a, b] = springs.blocks;
    let split = springs.split_node.min(x.len());
    let (xa, xb) = x.split_at_mut(split);
    let block = |range, offset, x: &mut [Vec3]| {
        let mut s = Vec3::zeros();
        let v = sweep(range, offset, x, &mut s);
        (v.violated, s)
    };
    let ((va, sa), (vb, sb)) = both(pool, || block(0..a, 0, xa), || block(a..b, split, xb));
    let (vi, si) = block(b..springs.ends.len(), 0, x);
    *support += sa + sb + si;
    va + vb + vi
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_halves_run_and_borrow() {
        let h = Helper::new().unwrap();
        let mut a = vec![0u64; 1000];
        let mut b = vec![0u64; 1000];
        for round in 0..200u64 {
            h.join(
                || a.iter_mut().for_each(|x| *x += round),
                || b.iter_mut().for_each(|x| *x += 2 * round),
            );
            if round % 50 == 0 {
                // Let the helper park, then wake it.
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        let s: u64 = (0..200).sum();
        assert!(a.iter().all(|&x| x == s) && b.iter().all(|&x| x == 2 * s));
    }

    #[test]
    fn a_panic_on_the_helper_reaches_the_caller() {
        let h = Helper::new().unwrap();
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            h.join(|| (), || panic!("boom"))
        }));
        assert!(r.is_err());
        // And it still works afterwards.
        let mut x = 0;
        h.join(|| x += 1, || ());
        assert_eq!(x, 1);
    }

    /// With more busy threads than cores the caller often takes the helper's half
    /// back; every half still runs exactly once, whoever runs it.
    #[test]
    fn each_half_runs_once_also_when_the_caller_takes_it_back() {
        let stop = Arc::new(AtomicBool::new(false));
        let hogs: Vec<_> = (0..4)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    while !stop.load(Ordering::Relaxed) {
                        std::hint::spin_loop();
                    }
                })
            })
            .collect();
        let h = Helper::new().unwrap();
        let (mut a, mut b) = (0u64, 0u64);
        for _ in 0..20_000 {
            h.join(|| a += 1, || b += 1);
        }
        stop.store(true, Ordering::Relaxed);
        hogs.into_iter().for_each(|t| t.join().unwrap());
        assert_eq!((a, b), (20_000, 20_000));
    }
}
