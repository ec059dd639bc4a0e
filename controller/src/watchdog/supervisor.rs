//! The supervisor: a plain thread that watches the RT thread's [`Heartbeat`] and sends the
//! fail-safe frame when it stops ([`Supervisor`]); its logic is the pure [`StallDetector`].
//! This is the one part of the watchdogs that reads a clock: it exists to notice that the RT
//! thread stopped passing time in at all.

use crate::time::Nanos;
use serde::Serialize;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

/// The RT thread's cycle counter, watched by the [`Supervisor`]. Cheap to clone.
#[derive(Debug, Clone, Default)]
pub struct Heartbeat(Arc<AtomicU64>);

impl Heartbeat {
    /// A counter at 0 (no beat yet).
    pub fn new() -> Heartbeat {
        Heartbeat::default()
    }

    /// One relaxed atomic increment. O(1), no allocation, no lock.
    #[inline]
    pub fn beat(&self) {
        self.0.fetch_add(1, Ordering::Relaxed);
    }

    /// Beats so far (relaxed load). O(1).
    pub fn value(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
}

/// One detected stall of the RT thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StallEvent {
    /// When the stall was detected.
    pub t: Nanos,
    /// The heartbeat value it stopped at.
    pub beat: u64,
    /// How long it had been still.
    pub still: Nanos,
}

impl Serialize for StallEvent {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut st = s.serialize_struct("StallEvent", 3)?;
        st.serialize_field("t", &self.t.as_secs_f64())?;
        st.serialize_field("beat", &self.beat)?;
        st.serialize_field("still_ms", &(self.still.0 as f64 * 1e-6))?;
        st.end()
    }
}

/// The supervisor's pure logic: fires once when the heartbeat has been still for
/// `stall_after`, re-arms when it moves again. Armed only after the first beat, so a slow
/// start-up (mlockall, socket setup) is not a stall.
#[derive(Debug, Clone, Copy)]
pub struct StallDetector {
    stall_after: Nanos,
    last: u64,
    since: Nanos,
    fired: bool,
}

impl StallDetector {
    /// A detector that saw heartbeat value `beat` at `now`; unarmed until the first beat if
    /// `beat` is 0.
    pub fn new(stall_after: Nanos, now: Nanos, beat: u64) -> StallDetector {
        StallDetector {
            stall_after,
            last: beat,
            since: now,
            fired: beat == 0,
        }
    }

    /// O(1). Returns the event the first time the heartbeat is seen still for `stall_after`.
    pub fn check(&mut self, now: Nanos, beat: u64) -> Option<StallEvent> {
        if beat != self.last {
            self.last = beat;
            self.since = now;
            self.fired = false;
            return None;
        }
        let still = now.since(self.since);
        if !self.fired && still >= self.stall_after {
            self.fired = true;
            return Some(StallEvent {
                t: now,
                beat,
                still,
            });
        }
        None
    }
}

/// A plain thread that watches a [`Heartbeat`] and, when it stalls, calls the fail-safe sender
/// once per stall and records the event.
pub struct Supervisor {
    stop: Arc<AtomicBool>,
    stalls: Arc<AtomicU64>,
    handle: std::thread::JoinHandle<Vec<StallEvent>>,
}

impl Supervisor {
    /// Spawns the watcher; it polls every `stall_after / 4` (100 µs..10 ms) on the monotonic
    /// clock. `send_failsafe` runs on the supervisor thread.
    pub fn spawn(
        heartbeat: Heartbeat,
        stall_after: Nanos,
        mut send_failsafe: impl FnMut(&StallEvent) + Send + 'static,
    ) -> std::io::Result<Supervisor> {
        let stop = Arc::new(AtomicBool::new(false));
        let stalls = Arc::new(AtomicU64::new(0));
        let poll = std::time::Duration::from_nanos((stall_after.0 / 4).clamp(100_000, 10_000_000));
        let (stop2, stalls2) = (stop.clone(), stalls.clone());
        let handle = std::thread::Builder::new()
            .name("resync-supervisor".into())
            .spawn(move || {
                let now = || Nanos(crate::rtsys::monotonic_ns());
                let mut det = StallDetector::new(stall_after, now(), heartbeat.value());
                let mut events = Vec::new();
                while !stop2.load(Ordering::Relaxed) {
                    std::thread::sleep(poll);
                    if let Some(ev) = det.check(now(), heartbeat.value()) {
                        send_failsafe(&ev);
                        stalls2.fetch_add(1, Ordering::Relaxed);
                        events.push(ev);
                    }
                }
                events
            })?;
        Ok(Supervisor {
            stop,
            stalls,
            handle,
        })
    }

    /// Stalls detected so far.
    pub fn stalls(&self) -> u64 {
        self.stalls.load(Ordering::Relaxed)
    }

    /// Stops the thread and returns every stall it recorded.
    pub fn stop(self) -> Vec<StallEvent> {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stall_detector_fires_once_per_stall() {
        let ms = Nanos::from_ms;
        let mut d = StallDetector::new(ms(20), ms(0), 0);
        // Not armed before the first beat.
        assert_eq!(d.check(ms(100), 0), None);
        assert_eq!(d.check(ms(101), 1), None);
        assert_eq!(d.check(ms(120), 1), None);
        let ev = d.check(ms(121), 1).unwrap();
        assert_eq!((ev.beat, ev.still), (1, ms(20)));
        assert_eq!(d.check(ms(500), 1), None);
        assert_eq!(d.check(ms(501), 2), None);
        assert!(d.check(ms(521), 2).is_some());
        assert_eq!(d.check(ms(600), 2), None);
    }
}
