//! Sequence-number tracking with wrapping arithmetic.
//!
//! [`SeqTracker::observe`] classifies each arriving sequence number against the newest seen so
//! far, using the signed wrapping distance `d = seq − newest` (so `u32::MAX → 0` is one step
//! forward):
//!
//! | `d`                                   | event                                    |
//! | ------------------------------------- | ---------------------------------------- |
//! | first ever, or after [`SeqTracker::reset`] | [`SeqEvent::First`]                  |
//! | `d > 0`                               | [`SeqEvent::InOrder`] with `d − 1` lost  |
//! | `d ≤ 0`, within the 64-deep window, already seen | [`SeqEvent::Duplicate`]       |
//! | `d < 0`, within the window, not seen  | [`SeqEvent::Reordered`] (takes back one loss) |
//! | `−restart_after ≤ d < −64`            | [`SeqEvent::Stale`]                      |
//! | `d < −restart_after`                  | [`SeqEvent::Restart`] (tracking restarts here), or, when restarts must be confirmed, [`SeqEvent::Stale`] opening a run (below) |
//!
//! A peer that restarts after sending only a few frames lands *inside* the window, where its
//! new numbers look like duplicates. So a run of [`RESTART_RUN`] consecutive numbers
//! (`s, s+1, s+2`) that are all duplicate or stale is also taken as a restart, and the
//! earlier members of the run are reported back in [`SeqEvent::Restart::reclassified`] so
//! counters can move them from duplicate/stale to ok. (A replay of old traffic in order looks
//! the same and is reported the same way.)
//!
//! [`SeqTracker::confirm_restarts`] makes a far backward jump need the same run: a single
//! frame replayed from long ago is then [`SeqEvent::Stale`] and never the newest, at the cost
//! of dropping the first `RESTART_RUN − 1` frames of a genuinely restarted peer. The
//! controller's link confirms (a replayed plant frame must not reach the law); the emulator's
//! does not (a restarted controller in lockstep repeats one number until it is answered, so
//! it could never form a run).
//!
//! Everything here is `Copy`, O(1) per call and allocation-free; a fault-injection layer can
//! embed its own tracker.

use serde::Serialize;

/// Depth of the duplicate/reorder window (bits of a `u64`).
pub const WINDOW: u32 = 64;
/// Consecutive duplicate/stale numbers taken as a peer restart.
pub const RESTART_RUN: u32 = 3;
/// Default backward jump beyond which a number means the peer restarted.
pub const DEFAULT_RESTART_AFTER: u32 = 1024;

/// Classification of one arriving sequence number.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SeqEvent {
    /// First number seen.
    First,
    /// Newer than anything seen; `lost` numbers were skipped.
    InOrder {
        /// Numbers skipped between the previous newest and this one.
        lost: u32,
    },
    /// Older than the newest, never seen: arrived late. It had been counted lost.
    Reordered,
    /// Seen before (within the window).
    Duplicate,
    /// Too old to tell (behind the window, not far enough for a restart).
    Stale,
    /// The peer's sequence restarted; tracking restarts from this number.
    Restart {
        /// Earlier frames of the detecting run, previously reported duplicate or stale, that
        /// were in fact the restarted stream's first frames.
        reclassified: ReclassifiedRun,
    },
}

impl SeqEvent {
    /// True if the frame is the newest so far (first, in order or restart): the one a
    /// receiver should act on.
    pub const fn is_newest(&self) -> bool {
        matches!(
            self,
            SeqEvent::First | SeqEvent::InOrder { .. } | SeqEvent::Restart { .. }
        )
    }
}

/// How many members of a restart-detecting run were reported duplicate and stale.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize)]
pub struct ReclassifiedRun {
    /// Reported [`SeqEvent::Duplicate`].
    pub duplicate: u32,
    /// Reported [`SeqEvent::Stale`].
    pub stale: u32,
}

/// The sequence tracker. `Copy`, a few words, O(1) per observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SeqTracker {
    newest: Option<u32>,
    /// Bit k set: `newest − k` was seen (bit 0 is `newest` itself).
    seen: u64,
    restart_after: u32,
    /// The current run of consecutive duplicate/stale numbers: last number and its make-up.
    run_last: u32,
    run_len: u32,
    run: ReclassifiedRun,
    /// A jump back of more than `restart_after` needs a run of [`RESTART_RUN`] too.
    confirm_far: bool,
}

impl Default for SeqTracker {
    fn default() -> Self {
        SeqTracker::new(DEFAULT_RESTART_AFTER)
    }
}

impl SeqTracker {
    /// A tracker that takes a backward jump of more than `restart_after` (at least
    /// [`WINDOW`]) as a peer restart.
    pub const fn new(restart_after: u32) -> SeqTracker {
        SeqTracker {
            newest: None,
            seen: 0,
            restart_after: if restart_after < WINDOW {
                WINDOW
            } else {
                restart_after
            },
            run_last: 0,
            run_len: 0,
            run: ReclassifiedRun {
                duplicate: 0,
                stale: 0,
            },
            confirm_far: false,
        }
    }

    /// The same tracker, but a jump back of more than `restart_after` is a restart only once
    /// [`RESTART_RUN`] consecutive numbers confirm it (see the module doc).
    pub const fn confirm_restarts(mut self, confirm: bool) -> SeqTracker {
        self.confirm_far = confirm;
        self
    }

    /// Forget everything; the next number is [`SeqEvent::First`].
    pub fn reset(&mut self) {
        *self = SeqTracker::new(self.restart_after).confirm_restarts(self.confirm_far);
    }

    /// Newest number seen, if any.
    pub const fn newest(&self) -> Option<u32> {
        self.newest
    }

    /// Classify `seq` and update the tracker. O(1), no allocation.
    pub fn observe(&mut self, seq: u32) -> SeqEvent {
        let Some(newest) = self.newest else {
            self.start(seq);
            return SeqEvent::First;
        };
        let d = seq.wrapping_sub(newest) as i32;
        if d > 0 {
            let d = d as u32;
            self.seen = if d >= WINDOW { 0 } else { self.seen << d } | 1;
            self.newest = Some(seq);
            self.run_len = 0;
            return SeqEvent::InOrder { lost: d - 1 };
        }
        let back = d.unsigned_abs();
        if back > self.restart_after && !self.confirm_far {
            self.start(seq);
            return SeqEvent::Restart {
                reclassified: ReclassifiedRun::default(),
            };
        }
        if back < WINDOW && self.seen & (1u64 << back) == 0 {
            self.seen |= 1u64 << back;
            self.run_len = 0;
            return SeqEvent::Reordered;
        }
        let event = if back < WINDOW {
            SeqEvent::Duplicate
        } else {
            SeqEvent::Stale
        };
        // Track runs of consecutive duplicate/stale numbers: a restarted peer.
        if self.run_len > 0 && seq == self.run_last.wrapping_add(1) {
            self.run_len += 1;
        } else {
            self.run_len = 1;
            self.run = ReclassifiedRun::default();
        }
        self.run_last = seq;
        if self.run_len >= RESTART_RUN {
            let reclassified = self.run;
            self.start(seq);
            return SeqEvent::Restart { reclassified };
        }
        match event {
            SeqEvent::Duplicate => self.run.duplicate += 1,
            _ => self.run.stale += 1,
        }
        event
    }

    fn start(&mut self, seq: u32) {
        self.newest = Some(seq);
        self.seen = 1;
        self.run_len = 0;
        self.run = ReclassifiedRun::default();
    }
}

/// Counters fed by [`SeqEvent`]s. Wide (u64) so they never overflow in practice.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize)]
pub struct SeqCounts {
    /// Frames that were the newest when they arrived (first, in order, restart), plus frames
    /// taken back from duplicate/stale by a restart.
    pub in_order: u64,
    /// Numbers skipped and never seen late.
    pub lost: u64,
    /// Arrived late within the window.
    pub reordered: u64,
    /// Seen before.
    pub duplicated: u64,
    /// Too old to classify.
    pub stale: u64,
    /// Peer restarts.
    pub restarts: u64,
}

impl SeqCounts {
    /// Add another receiver's counters to these (totals over several links). O(1).
    pub fn merge(&mut self, other: &SeqCounts) {
        let SeqCounts {
            in_order,
            lost,
            reordered,
            duplicated,
            stale,
            restarts,
        } = *other;
        self.in_order += in_order;
        self.lost += lost;
        self.reordered += reordered;
        self.duplicated += duplicated;
        self.stale += stale;
        self.restarts += restarts;
    }

    /// Account for one event. O(1).
    pub fn apply(&mut self, event: SeqEvent) {
        match event {
            SeqEvent::First => self.in_order += 1,
            SeqEvent::InOrder { lost } => {
                self.in_order += 1;
                self.lost += u64::from(lost);
            }
            SeqEvent::Reordered => {
                self.reordered += 1;
                self.lost = self.lost.saturating_sub(1);
            }
            SeqEvent::Duplicate => self.duplicated += 1,
            SeqEvent::Stale => self.stale += 1,
            SeqEvent::Restart { reclassified } => {
                self.restarts += 1;
                let d = u64::from(reclassified.duplicate);
                let s = u64::from(reclassified.stale);
                self.duplicated = self.duplicated.saturating_sub(d);
                self.stale = self.stale.saturating_sub(s);
                self.in_order += 1 + d + s;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(t: &mut SeqTracker, seqs: &[u32]) -> SeqCounts {
        let mut c = SeqCounts::default();
        for &s in seqs {
            c.apply(t.observe(s));
        }
        c
    }

    #[test]
    fn in_order_loss_reorder_duplicate() {
        let mut t = SeqTracker::default();
        assert_eq!(t.observe(10), SeqEvent::First);
        assert_eq!(t.observe(11), SeqEvent::InOrder { lost: 0 });
        assert_eq!(t.observe(14), SeqEvent::InOrder { lost: 2 });
        assert_eq!(t.observe(12), SeqEvent::Reordered);
        assert_eq!(t.observe(12), SeqEvent::Duplicate);
        assert_eq!(t.observe(14), SeqEvent::Duplicate);
        assert_eq!(t.newest(), Some(14));
        let c = run(&mut SeqTracker::default(), &[10, 11, 14, 12, 12, 14]);
        assert_eq!(
            c,
            SeqCounts {
                in_order: 3,
                lost: 1,
                reordered: 1,
                duplicated: 2,
                stale: 0,
                restarts: 0
            }
        );
    }

    #[test]
    fn wraps_around() {
        let mut t = SeqTracker::default();
        t.observe(u32::MAX - 1);
        assert_eq!(t.observe(u32::MAX), SeqEvent::InOrder { lost: 0 });
        assert_eq!(t.observe(0), SeqEvent::InOrder { lost: 0 });
        assert_eq!(t.observe(2), SeqEvent::InOrder { lost: 1 });
        assert_eq!(t.observe(1), SeqEvent::Reordered);
        assert_eq!(t.observe(u32::MAX), SeqEvent::Duplicate);
        // Across the wrap, reorder of a number from before it.
        let mut t = SeqTracker::default();
        t.observe(u32::MAX - 2);
        t.observe(1);
        assert_eq!(t.observe(u32::MAX), SeqEvent::Reordered);
    }

    #[test]
    fn stale_and_far_restart() {
        let mut t = SeqTracker::new(1000);
        t.observe(5000);
        assert_eq!(t.observe(4900), SeqEvent::Stale);
        assert_eq!(
            t.observe(0),
            SeqEvent::Restart {
                reclassified: ReclassifiedRun::default()
            }
        );
        assert_eq!(t.newest(), Some(0));
        assert_eq!(t.observe(1), SeqEvent::InOrder { lost: 0 });
    }

    #[test]
    fn confirmed_far_restart_needs_a_run() {
        let mut t = SeqTracker::new(1000).confirm_restarts(true);
        t.observe(5000);
        // One frame replayed from far back: stale, and the stream goes on undisturbed.
        assert_eq!(t.observe(100), SeqEvent::Stale);
        assert_eq!(t.observe(5001), SeqEvent::InOrder { lost: 0 });
        // A restarted peer: 0 and 1 are held back, 2 confirms and takes them back.
        assert_eq!(t.observe(0), SeqEvent::Stale);
        assert_eq!(t.observe(1), SeqEvent::Stale);
        assert_eq!(
            t.observe(2),
            SeqEvent::Restart {
                reclassified: ReclassifiedRun {
                    duplicate: 0,
                    stale: 2
                }
            }
        );
        assert_eq!(t.newest(), Some(2));
        assert_eq!(t.observe(3), SeqEvent::InOrder { lost: 0 });
        t.reset();
        t.observe(5000);
        assert_eq!(
            t.observe(0),
            SeqEvent::Stale,
            "reset keeps the confirmation"
        );
    }

    #[test]
    fn early_restart_by_run() {
        // Peer sent 0..=9, restarted and sends 0, 1, 2, 3 again.
        let mut t = SeqTracker::default();
        let mut seqs: Vec<u32> = (0..10).collect();
        seqs.extend([0, 1, 2, 3]);
        let c = run(&mut t, &seqs);
        assert_eq!(c.restarts, 1);
        assert_eq!(c.duplicated, 0);
        assert_eq!(c.in_order, 14);
        assert_eq!(t.newest(), Some(3));
    }

    #[test]
    fn big_forward_jump_is_loss_not_restart() {
        let mut t = SeqTracker::default();
        t.observe(1);
        assert_eq!(t.observe(100_001), SeqEvent::InOrder { lost: 99_999 });
        assert_eq!(t.observe(100_000), SeqEvent::Reordered);
        assert_eq!(t.observe(100_001 - 500), SeqEvent::Stale);
    }
}
