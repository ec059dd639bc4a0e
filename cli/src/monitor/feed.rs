//! The recorder's side of the monitor: [`MonitorFeed`] sits in the run's sink
//! (`cmd::hil::RunSink`) and, after the sink has written a record to the run's files, hands a
//! copy to the monitor's bounded queue with `try_send`. A full queue (a monitor thread that
//! cannot keep up) drops the copy and counts it (`dropped`): the recorder never waits for the
//! monitor, so the CSV and `session.rec` get every record whatever a browser or a scraper
//! does. Law steps are decimated to one point every [`RunInfo::point_every_s`] of law time
//! (the page's resolution; `/metrics` shows the newest); the run's last step is forwarded with
//! its last counters.

use super::state::{Point, RunInfo};
use controller::live::LiveCounters;
use controller::watchdog::Transition;
use crossbeam_channel::{Sender, TrySendError};
use serde_json::{json, Value};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// What the recorder forwards to the monitor's thread. Unboxed: the bounded queue's slots are
/// allocated once, and boxing a point would allocate for every one.
#[allow(clippy::large_enum_variant)]
pub enum Item {
    /// A (decimated) law step.
    Point(Point),
    /// A watchdog transition.
    Transition(Transition),
    /// The cycle's counters and samples (`controller::live`).
    Live(LiveCounters),
    /// The run has ended with this summary.json; the sender is told once it is applied.
    Finish(Box<Value>, Sender<()>),
}

/// The feed's counters, shared with the monitor (which shows them) and the summary.
#[derive(Debug)]
pub struct FeedCounters {
    pub address: SocketAddr,
    /// The queue's capacity, items.
    pub queue: usize,
    forwarded: AtomicU64,
    dropped: AtomicU64,
}

impl FeedCounters {
    pub fn new(address: SocketAddr, queue: usize) -> FeedCounters {
        FeedCounters {
            address,
            queue,
            forwarded: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
        }
    }

    /// Items handed to the monitor's queue.
    pub fn forwarded(&self) -> u64 {
        self.forwarded.load(Ordering::Relaxed)
    }

    /// Items dropped because the monitor's queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// The summary's `monitor` object.
    pub fn report(&self) -> Value {
        json!({
            "address": self.address.to_string(),
            "queue": self.queue,
            "forwarded": self.forwarded(),
            "dropped": self.dropped(),
        })
    }
}

/// The recorder's handle on the monitor's queue.
pub struct MonitorFeed {
    tx: Sender<Item>,
    counters: Arc<FeedCounters>,
    point_every_s: f64,
    /// Index (t / point_every_s) of the last point forwarded.
    last_k: Option<i64>,
    /// The newest step not forwarded (sent with the run's last counters).
    held: Option<Point>,
}

impl MonitorFeed {
    pub(super) fn new(tx: Sender<Item>, counters: Arc<FeedCounters>, info: &RunInfo) -> Self {
        MonitorFeed {
            tx,
            counters,
            point_every_s: info.point_every_s,
            last_k: None,
            held: None,
        }
    }

    /// The feed's counters.
    pub fn counters(&self) -> &Arc<FeedCounters> {
        &self.counters
    }

    fn offer(&self, item: Item) {
        match self.tx.try_send(item) {
            Ok(()) => self.counters.forwarded.fetch_add(1, Ordering::Relaxed),
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.counters.dropped.fetch_add(1, Ordering::Relaxed)
            }
        };
    }

    /// A law step (after the sink recorded it): forwarded when it starts a new point
    /// interval, else held. O(N).
    pub fn step(&mut self, step: &controller::telemetry::StepRow) {
        let p = Point::of(step);
        let k = (step.t / self.point_every_s).floor() as i64;
        let new_interval = match self.last_k {
            None => true,
            Some(last) => k > last,
        };
        if new_interval {
            self.last_k = Some(k);
            self.held = None;
            self.offer(Item::Point(p));
        } else {
            self.held = Some(p);
        }
    }

    /// A watchdog transition.
    pub fn transition(&mut self, t: Transition) {
        self.offer(Item::Transition(t));
    }

    /// The cycle's counters; the last of the run first forwards the step held back.
    pub fn live(&mut self, l: LiveCounters) {
        if l.last {
            if let Some(p) = self.held.take() {
                self.offer(Item::Point(p));
            }
        }
        self.offer(Item::Live(l));
    }
}
