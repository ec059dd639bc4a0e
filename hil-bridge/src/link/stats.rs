//! The link's counters: [`LinkStats`] (everything received and sent, `Copy`, serialisable),
//! malformed datagrams by reason, round trips from the echo slot against a fixed send-time
//! ring, and one-way delays from sender timestamps. Every update is O(1), allocation-free, and
//! takes its time as an argument.

use serde::Serialize;

use super::RTT_RING;
use crate::seq::{SeqCounts, SeqEvent, SeqTracker};
use crate::wire::WireError;

/// Malformed datagrams by reason (one counter per [`crate::wire::ErrorKind`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct MalformedCounts {
    /// Datagrams refused as [`WireError::Truncated`].
    pub truncated: u64,
    /// Datagrams refused as [`WireError::LengthMismatch`].
    pub length_mismatch: u64,
    /// Datagrams refused as [`WireError::BadMsgLen`].
    pub bad_msg_len: u64,
    /// Datagrams refused as [`WireError::TooManyValues`].
    pub too_many_values: u64,
    /// Datagrams refused as [`WireError::BufferTooSmall`].
    pub buffer_too_small: u64,
    /// Datagrams refused as [`WireError::BadVersion`].
    pub bad_version: u64,
    /// Datagrams refused as [`WireError::BadType`].
    pub bad_type: u64,
    /// Datagrams refused as [`WireError::BadReserved`].
    pub bad_reserved: u64,
    /// Datagrams refused as [`WireError::FieldRange`].
    pub field_range: u64,
}

impl MalformedCounts {
    /// Count one error. O(1).
    pub fn count(&mut self, e: &WireError) {
        let c = match e {
            WireError::Truncated { .. } => &mut self.truncated,
            WireError::LengthMismatch { .. } => &mut self.length_mismatch,
            WireError::BadMsgLen { .. } => &mut self.bad_msg_len,
            WireError::TooManyValues { .. } => &mut self.too_many_values,
            WireError::BufferTooSmall { .. } => &mut self.buffer_too_small,
            WireError::BadVersion { .. } => &mut self.bad_version,
            WireError::BadType { .. } => &mut self.bad_type,
            WireError::BadReserved { .. } => &mut self.bad_reserved,
            WireError::FieldRange { .. } => &mut self.field_range,
        };
        *c += 1;
    }

    /// Add another link's counts to these. O(1).
    pub fn merge(&mut self, other: &MalformedCounts) {
        let MalformedCounts {
            truncated,
            length_mismatch,
            bad_msg_len,
            too_many_values,
            buffer_too_small,
            bad_version,
            bad_type,
            bad_reserved,
            field_range,
        } = *other;
        self.truncated += truncated;
        self.length_mismatch += length_mismatch;
        self.bad_msg_len += bad_msg_len;
        self.too_many_values += too_many_values;
        self.buffer_too_small += buffer_too_small;
        self.bad_version += bad_version;
        self.bad_type += bad_type;
        self.bad_reserved += bad_reserved;
        self.field_range += field_range;
    }

    /// All malformed datagrams.
    pub fn total(&self) -> u64 {
        self.truncated
            + self.length_mismatch
            + self.bad_msg_len
            + self.too_many_values
            + self.buffer_too_small
            + self.bad_version
            + self.bad_type
            + self.bad_reserved
            + self.field_range
    }
}

/// Round-trip times measured from echoed sequence numbers, in nanoseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct RttStats {
    /// Round trips measured.
    pub samples: u64,
    /// Most recent.
    pub last_ns: u64,
    /// Smallest (0 while `samples == 0`).
    pub min_ns: u64,
    /// Largest.
    pub max_ns: u64,
    /// Sum, for the mean (u64 ns: centuries of accumulated round trips).
    pub sum_ns: u64,
    /// Echoes of a number not (or no longer) in the send ring.
    pub unmatched: u64,
}

impl RttStats {
    /// Mean round trip, if any was measured.
    pub fn mean_ns(&self) -> Option<u64> {
        self.sum_ns.checked_div(self.samples)
    }

    /// Add another link's round trips to these: counts and sums add, min and max combine,
    /// `last_ns` becomes `other`'s if it measured any. O(1).
    pub fn merge(&mut self, other: &RttStats) {
        if other.samples > 0 {
            self.min_ns = if self.samples == 0 {
                other.min_ns
            } else {
                self.min_ns.min(other.min_ns)
            };
            self.max_ns = self.max_ns.max(other.max_ns);
            self.last_ns = other.last_ns;
        }
        self.samples += other.samples;
        self.sum_ns = self.sum_ns.saturating_add(other.sum_ns);
        self.unmatched += other.unmatched;
    }
}

/// One-way delays from the sender's timestamps (villas-binary `ts_sec`/`ts_nsec`, its
/// CLOCK_REALTIME at sending) to the receiver's wall clock at receipt, in nanoseconds: signed,
/// since the two clocks are only as close as the hosts' time synchronisation (PTP, NTP). A
/// frame whose timestamp is 0 (the sender does not stamp) gives no sample.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct OneWayStats {
    /// Delays measured.
    pub samples: u64,
    /// Most recent.
    pub last_ns: i64,
    /// Smallest (0 while `samples == 0`).
    pub min_ns: i64,
    /// Largest.
    pub max_ns: i64,
    /// Sum, for the mean (saturating).
    pub sum_ns: i64,
}

impl OneWayStats {
    /// Count one delay. O(1).
    pub fn record(&mut self, d: i64) {
        self.min_ns = if self.samples == 0 {
            d
        } else {
            self.min_ns.min(d)
        };
        self.max_ns = if self.samples == 0 {
            d
        } else {
            self.max_ns.max(d)
        };
        self.samples += 1;
        self.last_ns = d;
        self.sum_ns = self.sum_ns.saturating_add(d);
    }

    /// Mean delay, if any was measured.
    pub fn mean_ns(&self) -> Option<i64> {
        self.sum_ns.checked_div(self.samples as i64)
    }

    /// Add another link's delays to these: as [`RttStats::merge`]. O(1).
    pub fn merge(&mut self, other: &OneWayStats) {
        if other.samples > 0 {
            if self.samples == 0 {
                (self.min_ns, self.max_ns) = (other.min_ns, other.max_ns);
            } else {
                self.min_ns = self.min_ns.min(other.min_ns);
                self.max_ns = self.max_ns.max(other.max_ns);
            }
            self.last_ns = other.last_ns;
        }
        self.samples += other.samples;
        self.sum_ns = self.sum_ns.saturating_add(other.sum_ns);
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct SentAt {
    seq: u32,
    t_ns: u64,
    /// A send was recorded in this slot.
    filled: bool,
    /// Not echoed yet.
    pending: bool,
}

/// Link counters. `Copy`, serialisable, wide (u64) counters.
///
/// Accounting of received datagrams: `datagrams = foreign + malformed.total() +
/// source_mismatch + received_ok`, and `received_ok = seq.in_order + seq.reordered +
/// seq.duplicated + seq.stale` (frames without a sequence number count as in order).
/// `seq.lost` counts numbers skipped and never seen late.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct LinkStats {
    /// Datagrams read from the socket, from anyone.
    pub datagrams: u64,
    /// From an address other than the configured remote; dropped.
    pub foreign: u64,
    /// From the remote but refused by the codec.
    pub malformed: MalformedCounts,
    /// From the remote and decoded, but carrying another `dev_id` / `source_index` than
    /// [`LinkConfig::peer_id`]; dropped.
    pub source_mismatch: u64,
    /// From the remote and decoded.
    pub received_ok: u64,
    /// Decoded frames whose header sequence differs from the `seq` slot (the authoritative
    /// one, see [`LinkConfig::seq_slot`]); informative.
    pub header_seq_differs: u64,
    /// villas-binary: messages after the first of a datagram (validated, not used: the first
    /// is the frame, as VILLASnode reads it).
    pub villas_extra_messages: u64,
    /// Sequence classification of `received_ok`.
    pub seq: SeqCounts,
    /// Newest-so-far frames overtaken by an even newer one in the same drain (never handed
    /// to the cycle).
    pub superseded: u64,
    /// Receive errors other than would-block.
    pub recv_errors: u64,
    /// Frames sent.
    pub sent: u64,
    /// Frames dropped because the send buffer was full.
    pub send_would_block: u64,
    /// Other send errors.
    pub send_errors: u64,
    /// Frames the encoder refused (too many values, …).
    pub encode_errors: u64,
    /// Round trips.
    pub rtt: RttStats,
    /// One-way delays from the sender's timestamps (villas-binary).
    pub one_way: OneWayStats,
    #[serde(skip)]
    tracker: SeqTracker,
    #[serde(skip)]
    ring: SendRing,
}

/// Send times by `seq mod RTT_RING` (a newtype: arrays this long have no `Default`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct SendRing([SentAt; RTT_RING]);

impl Default for SendRing {
    fn default() -> Self {
        SendRing([SentAt::default(); RTT_RING])
    }
}

impl LinkStats {
    /// Counters at zero; the sequence tracker with threshold `restart_after`, confirming far
    /// restarts if `confirm_restart`.
    pub fn new(restart_after: u32, confirm_restart: bool) -> LinkStats {
        LinkStats {
            tracker: SeqTracker::new(restart_after).confirm_restarts(confirm_restart),
            ..LinkStats::default()
        }
    }

    /// Count a datagram from the remote that decoded, with its sequence number if it has
    /// one: returns true if it is the newest so far (the one to act on). Frames without a
    /// sequence number count as in order. O(1).
    pub fn count_decoded(&mut self, seq: Option<u32>) -> bool {
        self.received_ok += 1;
        match seq {
            Some(s) => self.observe_seq(s).is_newest(),
            None => {
                self.seq.in_order += 1;
                true
            }
        }
    }

    /// Classify a received sequence number and count it. O(1).
    pub fn observe_seq(&mut self, seq: u32) -> SeqEvent {
        let ev = self.tracker.observe(seq);
        self.seq.apply(ev);
        ev
    }

    /// Count a datagram the codec refused.
    pub fn count_malformed(&mut self, e: &WireError) {
        self.malformed.count(e);
    }

    /// Remember that `seq` was sent at `now_ns`, for [`observe_echo`](Self::observe_echo).
    /// O(1): the ring slot is `seq mod RTT_RING`.
    pub fn note_sent(&mut self, seq: u32, now_ns: u64) {
        if let Some(slot) = self.ring.0.get_mut(seq as usize % RTT_RING) {
            *slot = SentAt {
                seq,
                t_ns: now_ns,
                filled: true,
                pending: true,
            };
        }
    }

    /// The peer echoes `echo_seq`, observed at `now_ns`: returns the round trip the first
    /// time a sent number is echoed (later repeats of the same echo return `None` and count
    /// nothing; an echo not in the ring counts as unmatched). O(1).
    pub fn observe_echo(&mut self, echo_seq: u32, now_ns: u64) -> Option<u64> {
        let slot = self.ring.0.get_mut(echo_seq as usize % RTT_RING)?;
        if !slot.filled || slot.seq != echo_seq {
            self.rtt.unmatched += 1;
            return None;
        }
        if !slot.pending {
            return None;
        }
        slot.pending = false;
        let rtt = now_ns.saturating_sub(slot.t_ns);
        let r = &mut self.rtt;
        r.min_ns = if r.samples == 0 {
            rtt
        } else {
            r.min_ns.min(rtt)
        };
        r.max_ns = r.max_ns.max(rtt);
        r.samples += 1;
        r.last_ns = rtt;
        r.sum_ns = r.sum_ns.saturating_add(rtt);
        Some(rtt)
    }

    /// Add another link's counters to these: the totals over several links (an emulator
    /// serving one link per DG). Counts add; round-trip and one-way extremes combine. The
    /// sequence tracker and send ring stay this one's. O(1).
    pub fn merge(&mut self, other: &LinkStats) {
        let LinkStats {
            datagrams,
            foreign,
            malformed,
            source_mismatch,
            received_ok,
            header_seq_differs,
            villas_extra_messages,
            seq,
            superseded,
            recv_errors,
            sent,
            send_would_block,
            send_errors,
            encode_errors,
            rtt,
            one_way,
            tracker: _,
            ring: _,
        } = other;
        self.datagrams += datagrams;
        self.foreign += foreign;
        self.malformed.merge(malformed);
        self.source_mismatch += source_mismatch;
        self.received_ok += received_ok;
        self.header_seq_differs += header_seq_differs;
        self.villas_extra_messages += villas_extra_messages;
        self.seq.merge(seq);
        self.superseded += superseded;
        self.recv_errors += recv_errors;
        self.sent += sent;
        self.send_would_block += send_would_block;
        self.send_errors += send_errors;
        self.encode_errors += encode_errors;
        self.rtt.merge(rtt);
        self.one_way.merge(one_way);
    }

    /// Forget the peer's sequence (counters stay).
    pub fn reset_seq(&mut self) {
        self.tracker.reset();
    }

    /// The sequence tracker's newest number.
    pub fn newest_seq(&self) -> Option<u32> {
        self.tracker.newest()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rtt_ring() {
        let mut s = LinkStats::new(1024, true);
        s.note_sent(10, 1_000);
        s.note_sent(11, 2_000);
        assert_eq!(s.observe_echo(10, 1_500), Some(500));
        assert_eq!(s.observe_echo(10, 1_900), None, "repeat echo counts once");
        assert_eq!(s.observe_echo(11, 2_300), Some(300));
        assert_eq!(s.rtt.samples, 2);
        assert_eq!((s.rtt.min_ns, s.rtt.max_ns, s.rtt.last_ns), (300, 500, 300));
        assert_eq!(s.rtt.mean_ns(), Some(400));
        // Overwritten after RTT_RING sends: unmatched.
        s.note_sent(10 + RTT_RING as u32, 9_000);
        assert_eq!(s.observe_echo(10, 9_100), None);
        assert_eq!(s.rtt.unmatched, 1);
        assert_eq!(s.observe_echo(999, 9_100), None);
        assert_eq!(s.rtt.unmatched, 2);
    }

    #[test]
    fn stats_serialise() {
        let s = LinkStats::new(100, true);
        let j = serde_json::to_value(s).unwrap();
        assert_eq!(j["seq"]["lost"], 0);
        assert_eq!(j["malformed"]["truncated"], 0);
        assert!(j.get("tracker").is_none());
    }

    #[test]
    fn merge_adds_counts_and_combines_extremes() {
        let mut a = LinkStats::new(1024, true);
        a.note_sent(1, 0);
        a.observe_echo(1, 400);
        a.count_decoded(Some(5));
        a.one_way.record(-30);
        let mut b = LinkStats::new(1024, true);
        b.note_sent(1, 0);
        b.observe_echo(1, 100);
        b.note_sent(2, 0);
        b.observe_echo(2, 900);
        b.count_decoded(Some(5));
        b.count_decoded(Some(5));
        b.sent = 7;
        let mut total = LinkStats::default();
        total.merge(&a);
        total.merge(&b);
        assert_eq!(total.received_ok, 3);
        assert_eq!((total.seq.in_order, total.seq.duplicated), (2, 1));
        assert_eq!(total.sent, 7);
        let r = total.rtt;
        assert_eq!(
            (r.samples, r.min_ns, r.max_ns, r.last_ns),
            (3, 100, 900, 900)
        );
        assert_eq!(r.sum_ns, 1400);
        let o = total.one_way;
        assert_eq!(
            (o.samples, o.min_ns, o.max_ns, o.last_ns),
            (1, -30, -30, -30)
        );
        // Merging into an empty total gives the other's counters back.
        let mut only = LinkStats::default();
        only.merge(&a);
        assert_eq!(
            (only.rtt, only.one_way, only.seq),
            (a.rtt, a.one_way, a.seq)
        );
    }

    #[test]
    fn one_way_delays_are_signed() {
        let mut o = OneWayStats::default();
        o.record(500);
        o.record(-100);
        assert_eq!(
            (o.samples, o.min_ns, o.max_ns, o.last_ns),
            (2, -100, 500, -100)
        );
        assert_eq!(o.mean_ns(), Some(200));
    }
}
