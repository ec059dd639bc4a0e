//! Time in the firmware: one type, [`Nanos`] (integer nanoseconds of `CLOCK_MONOTONIC`), the
//! [`Clock`] the executor reads it from ([`MonotonicClock`], or [`MockClock`] in tests) and the
//! [`Tick`] that carries one cycle's time into the cycle. Only the executor reads a clock; the
//! cycle, the watchdogs and the law are handed their time. f64 seconds appear only at the law's
//! boundary ([`Nanos::as_secs_f64`], [`Nanos::from_secs_f64`]).

use crate::rtsys;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// Monotonic time in integer nanoseconds.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize,
)]
#[serde(transparent)]
pub struct Nanos(pub u64);

impl Nanos {
    /// Time zero (also the zero duration).
    pub const ZERO: Nanos = Nanos(0);

    /// `us` microseconds. O(1).
    pub const fn from_us(us: u64) -> Nanos {
        Nanos(us * 1_000)
    }

    /// `ms` milliseconds. O(1).
    pub const fn from_ms(ms: u64) -> Nanos {
        Nanos(ms * 1_000_000)
    }

    /// `self − earlier`, 0 if `earlier` is later. O(1).
    #[inline]
    pub const fn since(self, earlier: Nanos) -> Nanos {
        Nanos(self.0.saturating_sub(earlier.0))
    }

    /// In seconds, s (the law's unit). O(1).
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-9
    }

    /// In microseconds, µs (for latency reports). O(1).
    pub fn as_us_f64(self) -> f64 {
        self.0 as f64 * 1e-3
    }

    /// Seconds (a period from a scenario's rate, say) to whole nanoseconds, rounded; a
    /// negative or non-finite value gives 0. The one place seconds become [`Nanos`]. O(1).
    pub fn from_secs_f64(s: f64) -> Nanos {
        Nanos((s * 1e9).round() as u64)
    }
}

impl std::ops::Add for Nanos {
    type Output = Nanos;
    #[inline]
    fn add(self, rhs: Nanos) -> Nanos {
        Nanos(self.0.saturating_add(rhs.0))
    }
}

/// The source of time and of waiting. O(1), no allocation, no lock in every method.
pub trait Clock {
    /// The current time.
    fn now(&self) -> Nanos;
    /// Blocks until at least `t` (may wake late).
    fn sleep_until(&mut self, t: Nanos);
    /// Busy-waits until at least `t`.
    fn spin_until(&mut self, t: Nanos);
    /// One iteration of a busy poll loop (a CPU relax hint; the mock advances time).
    fn relax(&mut self);
    /// The wall clock (`CLOCK_REALTIME`, ns since 1970) now, read next to [`now`](Self::now)
    /// at the cycle's boundary; `None` for a clock without one (the mock).
    fn unix_now(&self) -> Option<Nanos> {
        None
    }
}

/// `CLOCK_MONOTONIC` through libc.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    #[inline]
    fn now(&self) -> Nanos {
        Nanos(rtsys::monotonic_ns())
    }
    #[inline]
    fn sleep_until(&mut self, t: Nanos) {
        rtsys::sleep_until_ns(t.0)
    }
    #[inline]
    fn spin_until(&mut self, t: Nanos) {
        while self.now() < t {
            std::hint::spin_loop();
        }
    }
    #[inline]
    fn relax(&mut self) {
        std::hint::spin_loop();
    }
    #[inline]
    fn unix_now(&self) -> Option<Nanos> {
        Some(Nanos(rtsys::realtime_ns()))
    }
}

/// [`MonotonicClock`] whose waits sleep instead of spinning: for an agent of a distributed
/// controller, which shares the machine with its peers, the plant and its own middleware
/// threads (Zenoh's, at normal priority: a SCHED_FIFO agent spinning for a neighbour's message
/// would keep the very thread that delivers it off the CPU). A poll between frames sleeps
/// [`SHARING_POLL`] (or what [`set_sharing_poll`] set); the spin before an expected frame is a
/// sleep to it.
#[derive(Debug, Clone, Copy, Default)]
pub struct SharingClock;

/// [`SharingClock`]'s default sleep between polls (a SCHED_FIFO thread has no timer slack:
/// about this; a normal one up to 50 µs more).
pub const SHARING_POLL: std::time::Duration = std::time::Duration::from_micros(20);

/// The process's [`SharingClock`] poll sleep, ns ([`set_sharing_poll`]).
static SHARING_POLL_NS: AtomicU64 = AtomicU64::new(SHARING_POLL.as_nanos() as u64);

/// Sets the sleep between a [`SharingClock`]'s polls for this process, once at start-up
/// (`resync agent`, from its deployment's `poll_us`): tens of agents polling two cores every
/// 20 µs keep the threads that deliver their frames and messages off the CPUs.
pub fn set_sharing_poll(poll: std::time::Duration) {
    SHARING_POLL_NS.store(
        u64::try_from(poll.as_nanos()).unwrap_or(u64::MAX),
        Ordering::Relaxed,
    );
}

impl Clock for SharingClock {
    #[inline]
    fn now(&self) -> Nanos {
        MonotonicClock.now()
    }
    #[inline]
    fn sleep_until(&mut self, t: Nanos) {
        MonotonicClock.sleep_until(t)
    }
    #[inline]
    fn spin_until(&mut self, t: Nanos) {
        MonotonicClock.sleep_until(t)
    }
    #[inline]
    fn relax(&mut self) {
        std::thread::sleep(std::time::Duration::from_nanos(
            SHARING_POLL_NS.load(Ordering::Relaxed),
        ));
    }
    #[inline]
    fn unix_now(&self) -> Option<Nanos> {
        MonotonicClock.unix_now()
    }
}

/// A deterministic clock for tests: time moves only when someone moves it. Clones share the
/// same time, so a test's cycle can [`advance`](MockClock::advance) it to simulate compute time.
#[derive(Debug, Clone)]
pub struct MockClock {
    now: Arc<AtomicU64>,
    wake_latency: Arc<AtomicU64>,
    relax_step: u64,
}

impl MockClock {
    /// A clock standing at `start`, waking on time, each [`relax`](Clock::relax) 1 µs.
    pub fn new(start: Nanos) -> MockClock {
        MockClock {
            now: Arc::new(AtomicU64::new(start.0)),
            wake_latency: Arc::new(AtomicU64::new(0)),
            relax_step: 1_000,
        }
    }
    /// Moves time forward by `d` (for every clone).
    pub fn advance(&self, d: Nanos) {
        self.now.fetch_add(d.0, Ordering::SeqCst);
    }
    /// Sets time to `t` (for every clone; may move it back).
    pub fn set(&self, t: Nanos) {
        self.now.store(t.0, Ordering::SeqCst);
    }
    /// Every later `sleep_until` wakes this late.
    pub fn set_wake_latency(&self, d: Nanos) {
        self.wake_latency.store(d.0, Ordering::SeqCst);
    }
}

impl Clock for MockClock {
    fn now(&self) -> Nanos {
        Nanos(self.now.load(Ordering::SeqCst))
    }
    fn sleep_until(&mut self, t: Nanos) {
        let late = self.wake_latency.load(Ordering::SeqCst);
        self.now.fetch_max(t.0 + late, Ordering::SeqCst);
    }
    fn spin_until(&mut self, t: Nanos) {
        self.now.fetch_max(t.0, Ordering::SeqCst);
    }
    fn relax(&mut self) {
        self.advance(Nanos(self.relax_step));
    }
}

/// What started a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Trigger {
    /// The executor's own deadline (periodic mode).
    Clock,
    /// A frame arrived (on-frame mode).
    Frame,
    /// On-frame mode: no frame within the budget; the cycle runs without one.
    Timeout,
}

/// One cycle's time, handed to the cycle (and by it to the law and the watchdogs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// Periodic: the deadline index (`deadline = start + k·period`; jumps by `1 + skipped`).
    /// On-frame: the cycle count.
    pub k: u64,
    /// When the cycle was due (on-frame: the expected frame arrival).
    pub deadline: Nanos,
    /// When the cycle started.
    pub woke: Nanos,
    /// The wall clock (`CLOCK_REALTIME`, ns since 1970) read right after `woke`, for sender
    /// timestamps and one-way delays; `None` where there is none (mock clock, replay).
    pub unix: Option<Nanos>,
    /// The executor's nominal period.
    pub period: Nanos,
    /// Total overruns so far.
    pub overruns: u64,
    /// Deadlines skipped (or frame budgets missed) since the previous cycle; > 0 means the
    /// previous cycle overran.
    pub skipped: u64,
    /// What started this cycle.
    pub trigger: Trigger,
}

impl Tick {
    /// The time step since the previous cycle's deadline: `(1 + skipped)·period`. O(1).
    #[inline]
    pub fn dt(&self) -> Nanos {
        Nanos(self.period.0 * (1 + self.skipped))
    }

    /// The previous cycle overran (its end passed this cycle's first deadline).
    #[inline]
    pub fn overran(&self) -> bool {
        self.skipped > 0
    }
}
