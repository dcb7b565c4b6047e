//! Fixed-size statistics of the serve loop: step times and tick periods of a session
//! of any length in a constant amount of memory, allocated once before the loop.
//!
//! [`Histogram`] is a log-linear (HDR-style) histogram of durations in nanoseconds:
//! values below 2^7 ns have a bucket each; above, each power of two is split into
//! 2^7 buckets, so a bucket is at most 1/128 of its value wide and a quantile read
//! from it (the bucket's midpoint) is within 0.4 % of the exact one. 7,424 `u64`
//! counters (58 KiB) cover 1 ns to 584 years; the largest value is kept exactly.
//!
//! [`Spread`] is Welford's running mean and variance (exact up to rounding).

/// Sub-buckets per power of two (as a power of two).
const SUB_BITS: u32 = 7;
const SUB: u64 = 1 << SUB_BITS;
/// Buckets: the exact range [0, SUB) and SUB buckets for each power 2^7 .. 2^63.
const BUCKETS: usize = ((64 - SUB_BITS + 1) as usize) * SUB as usize;

/// A log-linear histogram of durations (ns), fixed size.
#[derive(Debug, Clone)]
pub struct Histogram {
    counts: Box<[u64]>,
    total: u64,
    max: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Histogram::new()
    }
}

fn bucket(v: u64) -> usize {
    if v < SUB {
        return v as usize;
    }
    let e = 63 - v.leading_zeros(); // floor(log2 v) >= SUB_BITS
    let shift = e - SUB_BITS;
    ((shift as u64 + 1) * SUB + ((v >> shift) - SUB)) as usize
}

/// The midpoint of bucket `i`.
fn value_of(i: usize) -> u64 {
    let i = i as u64;
    if i < SUB {
        return i;
    }
    let shift = i / SUB - 1;
    let low = (SUB + i % SUB) << shift;
    low + ((1u64 << shift) >> 1)
}

impl Histogram {
    /// An empty histogram (its one allocation).
    pub fn new() -> Histogram {
        Histogram {
            counts: vec![0; BUCKETS].into_boxed_slice(),
            total: 0,
            max: 0,
        }
    }

    /// Counts a duration of `ns` nanoseconds (no allocation).
    pub fn record(&mut self, ns: u64) {
        self.counts[bucket(ns)] += 1;
        self.total += 1;
        self.max = self.max.max(ns);
    }

    /// Counts a duration in seconds (negative and NaN count as 0).
    pub fn record_secs(&mut self, s: f64) {
        self.record((s * 1e9).round().max(0.0) as u64);
    }

    /// Values counted.
    pub fn len(&self) -> u64 {
        self.total
    }

    /// Whether nothing was counted.
    pub fn is_empty(&self) -> bool {
        self.total == 0
    }

    /// The largest value counted (exact, ns; 0 when empty).
    pub fn max(&self) -> u64 {
        self.max
    }

    /// The value at quantile `q` (0 to 1) in ns, as the loop always reported it: the
    /// `floor((n - 1) q)`-th smallest of the `n` values (within 0.4 %; `q = 1` is the
    /// exact largest). 0 when empty.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.total == 0 {
            return 0;
        }
        if q >= 1.0 {
            return self.max;
        }
        let rank = ((self.total - 1) as f64 * q.max(0.0)) as u64;
        let mut seen = 0;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen > rank {
                return value_of(i).min(self.max);
            }
        }
        self.max
    }

    /// Forgets every value, keeping the memory.
    pub fn clear(&mut self) {
        self.counts.fill(0);
        self.total = 0;
        self.max = 0;
    }

    /// Bytes this histogram holds, constant over its life.
    pub fn memory_bytes(&self) -> usize {
        std::mem::size_of::<Self>() + std::mem::size_of_val(&*self.counts)
    }
}

/// Running mean and standard deviation (Welford), fixed size.
#[derive(Debug, Clone, Copy, Default)]
pub struct Spread {
    n: u64,
    mean: f64,
    m2: f64,
}

impl Spread {
    /// Adds a value.
    pub fn add(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
    }

    /// Values added.
    pub fn len(&self) -> u64 {
        self.n
    }

    /// Whether nothing was added.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Mean (0 when empty).
    pub fn mean(&self) -> f64 {
        self.mean
    }

    /// Population standard deviation (0 when empty).
    pub fn std_dev(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            (self.m2 / self.n as f64).sqrt()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_contiguous_and_bounded() {
        assert_eq!(bucket(0), 0);
        assert_eq!(bucket(127), 127);
        assert_eq!(bucket(128), 128);
        assert_eq!(bucket(u64::MAX), BUCKETS - 1);
        let mut last = 0;
        for v in (0..1_000_000u64).step_by(7) {
            let b = bucket(v);
            assert!(b >= last);
            last = b;
            let m = value_of(b);
            assert!(
                (m as f64 - v as f64).abs() <= v as f64 / 256.0 + 1.0,
                "{v} {m}"
            );
        }
    }
}
