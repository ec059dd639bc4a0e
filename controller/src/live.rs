//! What a monitored run's cycle hands the live monitor (`resync … --monitor`,
//! `docs/monitoring.md`): every [`LIVE_BATCH`] cycles one [`LiveCounters`] record — the cycle's,
//! the link's and the watchdog's counters as they stand, and the wake-up latencies and round
//! trips of the cycles since the last record — through the run's existing telemetry channel,
//! like a [`crate::telemetry::StepRow`]. The record is `Copy` and no larger than a
//! [`crate::record::Datagram`] (so the channel's slots do not grow); filling it takes no lock,
//! no allocation and no clock of its own (the wake-up latency is the tick's `woke − deadline`,
//! as the executor records it; the round trip is the link's newest).
//!
//! Off unless the run asks for it (`runtime::RunSetup::live`): an unmonitored cycle does
//! nothing it did not do before. `resync bench jitter --vs-monitor` measures what it costs.

use crate::firmware::CycleCounts;
use crate::watchdog::WatchdogCounts;
use hil_bridge::link::{LinkStats, MalformedCounts, RttStats};
use hil_bridge::seq::SeqCounts;

/// Cycles per [`LiveCounters`] record (at 1 kHz, ~16 records a second).
pub const LIVE_BATCH: usize = 64;

/// The link's counters a monitor shows: [`LinkStats`] without its send ring (serialised with
/// the same keys).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct LinkCounters {
    /// Datagrams read from the socket, from anyone.
    pub datagrams: u64,
    /// From an address other than the configured remote.
    pub foreign: u64,
    /// Refused by the codec, by reason.
    pub malformed: MalformedCounts,
    /// Decoded, but from another `dev_id`.
    pub source_mismatch: u64,
    /// From the remote and decoded.
    pub received_ok: u64,
    /// Sequence classification of `received_ok` (lost, duplicated, reordered, …).
    pub seq: SeqCounts,
    /// Newest frames overtaken by an even newer one in the same drain.
    pub superseded: u64,
    /// Frames sent.
    pub sent: u64,
    /// Round trips from the echo slot.
    pub rtt: RttStats,
}

impl LinkCounters {
    /// The counters of `s`. O(1).
    pub fn of(s: &LinkStats) -> LinkCounters {
        LinkCounters {
            datagrams: s.datagrams,
            foreign: s.foreign,
            malformed: s.malformed,
            source_mismatch: s.source_mismatch,
            received_ok: s.received_ok,
            seq: s.seq,
            superseded: s.superseded,
            sent: s.sent,
            rtt: s.rtt,
        }
    }
}

/// One record for the monitor: the counters as they stand and the samples since the last one.
#[derive(Clone, Copy, Debug)]
pub struct LiveCounters {
    /// The cycle's counters (law steps, frames, …).
    pub counts: CycleCounts,
    /// The link's counters.
    pub link: LinkCounters,
    /// The watchdog's counters.
    pub watchdog: WatchdogCounts,
    /// The executor's overruns (deadlines skipped) up to the last cycle.
    pub overruns: u64,
    /// Wake-up latency (start − deadline) of each cycle since the last record, ns (saturated
    /// at `u32::MAX`, 4.3 s), the first `wake_len`.
    pub wake_ns: [u32; LIVE_BATCH],
    /// Entries of `wake_ns` in use.
    pub wake_len: u8,
    /// Round trips measured since the last record (the newest of each cycle), ns, the first
    /// `rtt_len`.
    pub rtt_ns: [u32; LIVE_BATCH],
    /// Entries of `rtt_ns` in use.
    pub rtt_len: u8,
    /// The run's last record (after its fail-safe frame): the counters are final.
    pub last: bool,
}

// The telemetry channel's slots are sized by its largest record, the datagram copy.
const _: () =
    assert!(std::mem::size_of::<LiveCounters>() <= std::mem::size_of::<crate::record::Datagram>());

/// The cycle's side: the samples of the batch being filled. Built once; O(1) per cycle.
#[derive(Clone, Debug)]
pub struct LiveBatch {
    wake: [u32; LIVE_BATCH],
    wake_len: usize,
    rtt: [u32; LIVE_BATCH],
    rtt_len: usize,
    /// `RttStats::samples` when last looked at.
    rtt_seen: u64,
}

impl Default for LiveBatch {
    fn default() -> Self {
        LiveBatch {
            wake: [0; LIVE_BATCH],
            wake_len: 0,
            rtt: [0; LIVE_BATCH],
            rtt_len: 0,
            rtt_seen: 0,
        }
    }
}

fn saturate(ns: u64) -> u32 {
    u32::try_from(ns).unwrap_or(u32::MAX)
}

impl LiveBatch {
    /// Notes one cycle: its wake-up latency and, if the link measured a round trip since the
    /// last cycle, the newest one. Returns true when the batch is full (take it). O(1).
    #[inline]
    pub fn note(&mut self, wake_ns: u64, rtt: &RttStats) -> bool {
        if self.wake_len < LIVE_BATCH {
            self.wake[self.wake_len] = saturate(wake_ns);
            self.wake_len += 1;
        }
        if rtt.samples != self.rtt_seen && self.rtt_len < LIVE_BATCH {
            self.rtt[self.rtt_len] = saturate(rtt.last_ns);
            self.rtt_len += 1;
        }
        self.rtt_seen = rtt.samples;
        self.wake_len == LIVE_BATCH
    }

    /// The record of the counters given and the samples so far; empties the batch. O(batch).
    pub fn take(
        &mut self,
        counts: CycleCounts,
        link: LinkCounters,
        watchdog: WatchdogCounts,
        overruns: u64,
        last: bool,
    ) -> LiveCounters {
        let r = LiveCounters {
            counts,
            link,
            watchdog,
            overruns,
            wake_ns: self.wake,
            wake_len: self.wake_len as u8,
            rtt_ns: self.rtt,
            rtt_len: self.rtt_len as u8,
            last,
        };
        self.wake_len = 0;
        self.rtt_len = 0;
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rtt(samples: u64, last_ns: u64) -> RttStats {
        RttStats {
            samples,
            last_ns,
            ..RttStats::default()
        }
    }

    #[test]
    fn a_batch_fills_after_live_batch_cycles_and_keeps_only_new_round_trips() {
        let mut b = LiveBatch::default();
        for k in 0..LIVE_BATCH as u64 - 1 {
            // A round trip every other cycle; the others repeat the last.
            assert!(!b.note(1_000 + k, &rtt(k / 2 + 1, 50_000 + k)));
        }
        assert!(b.note(5_000_000_000, &rtt(LIVE_BATCH as u64, 7)));
        let r = b.take(
            CycleCounts::default(),
            LinkCounters::default(),
            WatchdogCounts::default(),
            3,
            false,
        );
        assert_eq!(usize::from(r.wake_len), LIVE_BATCH);
        assert_eq!(r.wake_ns[0], 1_000);
        assert_eq!(
            r.wake_ns[LIVE_BATCH - 1],
            u32::MAX,
            "saturated, not wrapped"
        );
        // samples 1, 1, 2, 2, … 32, then 64: 33 distinct changes.
        assert_eq!(r.rtt_len, 33);
        assert_eq!(r.rtt_ns[0], 50_000);
        assert_eq!(r.rtt_ns[32], 7);
        assert_eq!(r.overruns, 3);
        let again = b.take(
            CycleCounts::default(),
            LinkCounters::default(),
            WatchdogCounts::default(),
            3,
            true,
        );
        assert_eq!((again.wake_len, again.rtt_len, again.last), (0, 0, true));
    }

    #[test]
    fn link_counters_copy_the_stats() {
        let mut s = LinkStats::new(100, true);
        s.count_decoded(Some(1));
        s.count_decoded(Some(3));
        s.foreign = 2;
        let c = LinkCounters::of(&s);
        assert_eq!((c.received_ok, c.seq.lost, c.foreign), (2, 1, 2));
    }
}
