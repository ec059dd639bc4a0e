//! The executor's timing statistics: wake-up latency, compute time and overruns in fixed-bound
//! histograms allocated once ([`TimingStats`]), and the `timing` object of summary.json
//! ([`TimingSummary`]).

use crate::time::Nanos;
use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Largest value the histograms hold (10 s); larger ones saturate there.
const HIST_MAX_NS: u64 = 10_000_000_000;

/// Fixed-bound latency statistics (2 significant digits, 1 ns..10 s), allocated once in
/// [`TimingStats::new`]; [`TimingStats::record`] never resizes.
#[derive(Debug, Clone)]
pub struct TimingStats {
    wake: Histogram<u64>,
    compute: Histogram<u64>,
    jitter: Histogram<u64>,
    wake_max: u64,
    compute_max: u64,
    cycles: u64,
    overruns: u64,
}

impl Default for TimingStats {
    fn default() -> Self {
        Self::new()
    }
}

impl TimingStats {
    /// Empty statistics; allocates the three histograms (wake, compute, jitter) once.
    pub fn new() -> TimingStats {
        let h = || {
            let mut h = Histogram::new_with_bounds(1, HIST_MAX_NS, 2).expect("static bounds");
            h.auto(false);
            h
        };
        TimingStats {
            wake: h(),
            compute: h(),
            jitter: h(),
            wake_max: 0,
            compute_max: 0,
            cycles: 0,
            overruns: 0,
        }
    }

    /// One cycle's wake latency, compute time and (after the first) period jitter.
    /// O(1), no allocation, no lock.
    #[inline]
    pub fn record(&mut self, wake: Nanos, compute: Nanos, jitter: Option<Nanos>) {
        self.wake.saturating_record(wake.0);
        self.compute.saturating_record(compute.0);
        if let Some(j) = jitter {
            self.jitter.saturating_record(j.0);
        }
        self.wake_max = self.wake_max.max(wake.0);
        self.compute_max = self.compute_max.max(compute.0);
        self.cycles += 1;
    }

    /// Counts `n` more overruns (deadlines skipped). O(1), no allocation.
    #[inline]
    pub fn add_overruns(&mut self, n: u64) {
        self.overruns += n;
    }

    /// Cycles recorded.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// Overruns counted.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Wake latencies (cycle start − deadline), ns.
    pub fn wake_histogram(&self) -> &Histogram<u64> {
        &self.wake
    }

    /// Cycle compute times, ns.
    pub fn compute_histogram(&self) -> &Histogram<u64> {
        &self.compute
    }

    /// Period jitter (|interval between starts − nominal interval|), ns.
    pub fn jitter_histogram(&self) -> &Histogram<u64> {
        &self.jitter
    }

    /// The `timing` object of summary.json. Not for the hot path.
    pub fn summary(&self) -> TimingSummary {
        let us = |h: &Histogram<u64>, q: f64| {
            if h.is_empty() {
                0.0
            } else {
                h.value_at_quantile(q) as f64 / 1000.0
            }
        };
        TimingSummary {
            wake_p50_us: us(&self.wake, 0.50),
            wake_p99_us: us(&self.wake, 0.99),
            wake_p999_us: us(&self.wake, 0.999),
            wake_max_us: self.wake_max as f64 / 1000.0,
            cycle_p99_us: us(&self.compute, 0.99),
            cycle_max_us: self.compute_max as f64 / 1000.0,
            jitter_p99_us: us(&self.jitter, 0.99),
            overruns: self.overruns,
            cycles: self.cycles,
        }
    }
}

/// The `timing` object of summary.json. Percentiles are histogram values (≤ 1 % resolution);
/// maxima are exact.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimingSummary {
    /// Wake latency (cycle start − deadline), median, µs.
    pub wake_p50_us: f64,
    /// Wake latency, 99th percentile, µs.
    pub wake_p99_us: f64,
    /// Wake latency, 99.9th percentile, µs.
    pub wake_p999_us: f64,
    /// Wake latency, maximum, µs.
    pub wake_max_us: f64,
    /// Cycle compute time (start to end of `run_cycle`), 99th percentile, µs.
    pub cycle_p99_us: f64,
    /// Cycle compute time, maximum, µs.
    pub cycle_max_us: f64,
    /// Period jitter (|interval between starts − nominal interval|), 99th percentile, µs.
    pub jitter_p99_us: f64,
    /// Deadlines skipped over the run.
    pub overruns: u64,
    /// Cycles run.
    pub cycles: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_record_zero_and_saturate() {
        let mut s = TimingStats::new();
        s.record(Nanos(0), Nanos(5_000), None);
        s.record(Nanos(20_000_000_000), Nanos(5_000), Some(Nanos(1)));
        let sum = s.summary();
        assert_eq!(sum.cycles, 2);
        assert_eq!(sum.wake_max_us, 20_000_000.0);
        assert!(sum.wake_p999_us <= 10_100_000.0);
    }
}
