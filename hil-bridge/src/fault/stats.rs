//! The injector's counters: [`DirStats`] per direction (with its conservation law,
//! [`DirStats::balanced`]) and [`FaultStats`] for both, serialisable for the run summary.

use serde::Serialize;

use super::spec::DirFaults;

/// Counters of one direction. Conservation ([`DirStats::balanced`]):
/// `offered + duplicated = released + lost + cut + corrupt_refused + truncate_refused +
/// queue_full + queued`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct DirStats {
    /// Datagrams handed to the injector.
    pub offered: u64,
    /// Released to the other side (tx: given to the wrapped transport to send; rx: taken out
    /// of the delay queue, delivered or dropped as old).
    pub released: u64,
    /// rx: released but not newer than the newest delivered (duplicates, overtaken frames):
    /// dropped, as the link drops them.
    pub released_old: u64,
    /// rx: released in the same call as a newer one (only the newest is handed on).
    pub superseded: u64,
    /// Lost (the `loss` draw).
    pub lost: u64,
    /// Dropped inside a `cut` window.
    pub cut: u64,
    /// Extra copies made (`dup`).
    pub duplicated: u64,
    /// Held back `reorder_us` (`reorder`).
    pub reordered: u64,
    /// Sent with a non-zero delay (fixed + jitter + reorder hold).
    pub delayed: u64,
    /// Datagrams with bits flipped.
    pub corrupted: u64,
    /// … of which the codec refused (dropped).
    pub corrupt_refused: u64,
    /// … of which the codec accepted (delivered with damaged values).
    pub corrupt_accepted: u64,
    /// Datagrams cut short.
    pub truncated: u64,
    /// … of which the codec refused (dropped).
    pub truncate_refused: u64,
    /// … of which the codec accepted.
    pub truncate_accepted: u64,
    /// Dropped because the delay queue was full.
    pub queue_full: u64,
    /// In the delay queue now.
    pub queued: u64,
    /// Frames with more than [`FAULT_MAX_VALUES`](super::FAULT_MAX_VALUES) values, passed through untouched.
    pub oversize: u64,
    /// Largest delay applied, ns.
    pub max_delay_ns: u64,
}

impl DirStats {
    /// Every datagram is accounted for.
    pub fn balanced(&self) -> bool {
        self.offered + self.duplicated
            == self.released
                + self.lost
                + self.cut
                + self.corrupt_refused
                + self.truncate_refused
                + self.queue_full
                + self.queued
    }

    /// Every fault injected, of any kind (copies, holds and damage included).
    pub fn injected(&self) -> u64 {
        self.lost + self.cut + self.duplicated + self.reordered + self.corrupted + self.truncated
    }
}

/// The injector's counters, both directions.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FaultStats {
    /// The spec's seed.
    pub seed: u64,
    /// The first `now_ns` seen: cut windows count from here (the cycle's clock,
    /// CLOCK_MONOTONIC in a firmware run).
    pub t0_ns: Option<u64>,
    /// What the wrapped end sent.
    pub tx: DirStats,
    /// What it received.
    pub rx: DirStats,
    /// The spec in force.
    pub spec: Option<FaultSpecSummary>,
}

/// The spec as the summary shows it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FaultSpecSummary {
    /// Faults on what the wrapped end sends.
    pub tx: DirFaults,
    /// Faults on what it receives.
    pub rx: DirFaults,
}
