//! Latency statistics shared by the benches: the [`Percentiles`] of one distribution (µs), the
//! HDR histograms they are read from, the fixed-capacity [`Samples`] buffer the real-time
//! threads write into, and the text rows and ratios the reports print.

use hdrhistogram::Histogram;
use serde::Serialize;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;

/// The figures of one latency distribution, µs.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Percentiles {
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    pub samples: u64,
}

impl Percentiles {
    pub(super) fn of_hdr(h: &Histogram<u64>) -> Percentiles {
        let us = |q: f64| {
            if h.is_empty() {
                0.0
            } else {
                h.value_at_quantile(q) as f64 / 1e3
            }
        };
        Percentiles {
            p50_us: us(0.5),
            p99_us: us(0.99),
            p999_us: us(0.999),
            max_us: h.max() as f64 / 1e3,
            samples: h.len(),
        }
    }

    pub(super) fn row(&self, name: &str) -> String {
        format!(
            "{name:<34} {:>9.2} {:>9.2} {:>9.2} {:>9.1} {:>9}",
            self.p50_us, self.p99_us, self.p999_us, self.max_us, self.samples
        )
    }
}

pub(super) fn header_row(title: &str) -> String {
    format!(
        "{title:<34} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "p50 µs", "p99 µs", "p99.9 µs", "max µs", "samples"
    )
}

pub(super) fn new_hist() -> Histogram<u64> {
    // 1 ns .. 10 s, 3 significant digits (0.1 % resolution).
    Histogram::new_with_bounds(1, 10_000_000_000, 3).expect("static bounds")
}

/// a / b, or None when b is 0 (JSON null).
pub(super) fn ratio(a: f64, b: f64) -> Option<f64> {
    (b > 0.0 && a.is_finite() && b.is_finite()).then(|| a / b)
}

/// A fixed-capacity sample buffer written by the RT thread (one relaxed store per sample, no
/// allocation, no lock) and read after the run.
pub(super) struct Samples {
    v: Box<[AtomicU64]>,
    n: AtomicUsize,
}

impl Samples {
    pub(super) fn new(cap: usize) -> Arc<Samples> {
        Arc::new(Samples {
            v: (0..cap).map(|_| AtomicU64::new(0)).collect(),
            n: AtomicUsize::new(0),
        })
    }

    #[inline]
    pub(super) fn push(&self, x: u64) {
        let i = self.n.fetch_add(1, Ordering::Relaxed);
        if let Some(s) = self.v.get(i) {
            s.store(x, Ordering::Relaxed);
        }
    }

    pub(super) fn to_vec(&self) -> Vec<u64> {
        let n = self.n.load(Ordering::Acquire).min(self.v.len());
        self.v[..n]
            .iter()
            .map(|a| a.load(Ordering::Relaxed))
            .collect()
    }
}

pub(super) fn hist_of(v: &[u64]) -> Histogram<u64> {
    let mut h = new_hist();
    for &x in v {
        h.saturating_record(x.max(1));
    }
    h
}
