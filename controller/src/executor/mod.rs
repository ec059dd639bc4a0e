//! The fixed-period executor: one dedicated thread that wakes at absolute deadlines and drives a
//! [`Cycle`].
//!
//! # Timing
//! Deadlines are `start + k·period` on `CLOCK_MONOTONIC`, never `now + period`, so errors do not
//! accumulate. The thread sleeps (`clock_nanosleep`, `TIMER_ABSTIME`) to `deadline − spin`, then
//! spins to the deadline: measured with cyclictest at 1 kHz on this kind of VM, an idle vCPU wakes
//! with p99 ≈ 240 µs (spikes past 1 ms) and a busy one with p99 ≈ 13 µs, so waking early and
//! spinning turns the idle-wake tail into on-time starts. The default spin window is
//! [`DEFAULT_SPIN_US`] = 300 µs for periods of 1 ms and more (it covers the measured idle p99 of
//! 240 µs with margin at a cost of 30 % of one core at 1 kHz; spikes past 1 ms cannot be covered by
//! any window shorter than the period), and [`SHORT_PERIOD_SPIN_US`] = 50 µs (at most half the
//! period) for shorter periods. Spinning the whole of a short period at SCHED_FIFO uses the whole
//! core, and the kernel's RT throttling (`sched_rt_runtime_us` = 950 000) then takes it away
//! for 50 ms every second: measured at 10 kHz, ~560 deadlines skipped at once and the paper
//! scenario diverging in realtime SIL; with 50 µs, wake p99 4.4 µs and no burst
//! (`docs/timing.md`). `spin_us` overrides both; see `docs/timing-loop.md`.
//!
//! The default spin for periods ≥ 1 ms assumes SCHED_FIFO: measured on this 2-vCPU VM under
//! load, a SCHED_OTHER thread that spins is preempted by CFS and does far worse than one that
//! sleeps (p99 wake 3.5 ms against 33 µs, see the doc). [`Timing::for_rt`] therefore drops the
//! *default* window to 0 when SCHED_FIFO was not granted; an explicit `spin_us` is kept.
//!
//! # Overruns
//! A cycle *overruns* when it ends after the next deadline. The executor then skips to the first
//! deadline not yet passed and counts every deadline it skipped: a cycle that starts on deadline
//! `k` and runs 3.5 periods ends between deadlines `k+3` and `k+4`, so deadlines `k+1..=k+3` are
//! skipped, 3 overruns are counted and the next cycle runs at deadline `k+4`. Missed deadlines are
//! never caught up in a burst. The next [`Tick`] carries `skipped`, so the law can use
//! `dt = (1 + skipped)·period` and the watchdog can count the streak.
//!
//! # Modes
//! `periodic`: the executor's own clock starts each cycle. `on-frame`: each OP5650 frame starts a
//! cycle; the executor polls a [`FrameSource`] from `expected − spin` until `expected + budget`,
//! and if no frame came the cycle runs anyway (trigger [`Trigger::Timeout`]) so the watchdogs
//! see the silence. A timeout is the plant's silence, not our lateness: it is not an overrun
//! (the link watchdog judges silence; the overrun streak only the controller's own deadline
//! misses). After a frame, the next expected arrival is
//! `woke + period` (the plant's clock leads); after a timeout it is `expected + period`, unless
//! the timed-out cycle ended past that (the thread itself was stalled): then it is
//! `end + period` and the expectations the stall swallowed count as overruns, so a stall never
//! turns into a burst of back-to-back timeouts (each of which, in lockstep, resends a frame).
//!
//! Time is passed into the cycle in the [`Tick`]; the executor is generic over a [`Clock`] so its
//! arithmetic is tested with [`crate::time::MockClock`]. Real-time scheduling is not requested here: the binary
//! calls [`crate::rtsys::apply`] on the thread (see [`spawn_rt`]) and prints the report.

mod config;
mod stats;

pub use config::{ExecutorConfig, Timing, TimingMode, DEFAULT_SPIN_US, SHORT_PERIOD_SPIN_US};
pub use stats::{TimingStats, TimingSummary};

use crate::rtsys::{self, RtReport, RtRequest};
use crate::time::{Clock, Nanos, Tick, Trigger};
use crate::watchdog::{ConfigError, Heartbeat};
use std::sync::atomic::{AtomicBool, Ordering};

/// What the cycle asks of the executor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CycleControl {
    /// Run the next cycle.
    Continue,
    /// Return from [`Executor::run`] with [`RunEnd::CycleStopped`].
    Stop,
}

/// The work of one period. `run_cycle` must allocate nothing, lock nothing and log nothing;
/// it reports through the telemetry channel.
pub trait Cycle {
    /// Runs one period's work at `tick`; on the real-time path.
    fn run_cycle(&mut self, tick: &Tick) -> CycleControl;
}

impl<F: FnMut(&Tick) -> CycleControl> Cycle for F {
    fn run_cycle(&mut self, tick: &Tick) -> CycleControl {
        self(tick)
    }
}

/// On-frame mode's trigger: a non-blocking receive. `poll` returns true when a frame has been
/// taken in (the implementor keeps it for the cycle). Must be O(1), non-blocking, no allocation.
pub trait FrameSource {
    /// Tries once to take in a frame at `now`; true if one was taken.
    fn poll(&mut self, now: Nanos) -> bool;
}

/// Starts a named thread that applies `req` to itself, then runs `f` with the report (which the
/// caller prints and, under `--require-rt`, refuses with [`RtReport::any_refused`]). Build the
/// executor inside `f` with `Executor::with_timing(cfg.validate()?.for_rt(&report), clock)`.
pub fn spawn_rt<R: Send + 'static>(
    name: &str,
    req: RtRequest,
    f: impl FnOnce(RtReport) -> R + Send + 'static,
) -> std::io::Result<std::thread::JoinHandle<R>> {
    std::thread::Builder::new()
        .name(name.to_owned())
        .spawn(move || f(rtsys::apply(&req)))
}

/// Why [`Executor::run`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunEnd {
    /// The cycle returned [`CycleControl::Stop`].
    CycleStopped,
    /// The stop flag (SIGINT/SIGTERM) was set. The caller sends one fail-safe frame next.
    StopFlag,
}

/// Drives a [`Cycle`] at fixed deadlines on a [`Clock`].
pub struct Executor<C: Clock> {
    clock: C,
    timing: Timing,
    stats: TimingStats,
    heartbeat: Heartbeat,
}

impl<C: Clock> Executor<C> {
    /// Validates `cfg` and pre-allocates the statistics. Start-up work.
    pub fn new(cfg: &ExecutorConfig, clock: C) -> Result<Self, ConfigError> {
        Ok(Self::with_timing(cfg.validate()?, clock))
    }

    /// An executor with already-resolved `timing` (see [`Timing::for_rt`]); pre-allocates the
    /// statistics. Start-up work.
    pub fn with_timing(timing: Timing, clock: C) -> Self {
        Executor {
            clock,
            timing,
            stats: TimingStats::new(),
            heartbeat: Heartbeat::new(),
        }
    }

    /// The timing it runs with.
    pub fn timing(&self) -> Timing {
        self.timing
    }

    /// Timing statistics so far.
    pub fn stats(&self) -> &TimingStats {
        &self.stats
    }

    /// The `timing` object of summary.json. Not for the hot path.
    pub fn summary(&self) -> TimingSummary {
        self.stats.summary()
    }

    /// The cycle counter the [`crate::watchdog::Supervisor`] watches; bumped after every cycle.
    pub fn heartbeat(&self) -> Heartbeat {
        self.heartbeat.clone()
    }

    /// Runs in the configured mode; `on-frame` polls `cycle` as its [`FrameSource`].
    pub fn run<Y: Cycle + FrameSource>(&mut self, cycle: &mut Y, stop: &AtomicBool) -> RunEnd {
        match self.timing.mode {
            TimingMode::Periodic => self.run_periodic(cycle, stop),
            TimingMode::OnFrame => self.run_on_frame(cycle, stop),
        }
    }

    /// Periodic mode until the cycle stops or `stop` is set. Per cycle: O(1), no allocation,
    /// no lock, no log — one sleep, one spin, four clock reads.
    pub fn run_periodic<Y: Cycle + ?Sized>(&mut self, cycle: &mut Y, stop: &AtomicBool) -> RunEnd {
        let p = self.timing.period.0;
        let start = self.clock.now() + self.timing.period;
        let mut k: u64 = 0;
        let mut skipped: u64 = 0;
        let mut prev: Option<(u64, Nanos)> = None;
        loop {
            if stop.load(Ordering::Relaxed) {
                return RunEnd::StopFlag;
            }
            let deadline = Nanos(start.0 + k * p);
            let spin_from = Nanos(deadline.0.saturating_sub(self.timing.spin.0));
            if self.clock.now() < spin_from {
                self.clock.sleep_until(spin_from);
            }
            self.clock.spin_until(deadline);
            let woke = self.clock.now();
            let unix = self.clock.unix_now();
            let tick = Tick {
                k,
                deadline,
                woke,
                unix,
                period: self.timing.period,
                overruns: self.stats.overruns(),
                skipped,
                trigger: Trigger::Clock,
            };
            let ctl = cycle.run_cycle(&tick);
            let end = self.clock.now();
            let jitter = prev.map(|(pk, pw)| {
                let nominal = (k - pk) * p;
                Nanos(woke.since(pw).0.abs_diff(nominal))
            });
            self.stats
                .record(woke.since(deadline), end.since(woke), jitter);
            self.heartbeat.beat();
            prev = Some((k, woke));
            if ctl == CycleControl::Stop {
                return RunEnd::CycleStopped;
            }
            let (next, missed) = next_deadline(start, self.timing.period, k, end);
            skipped = missed;
            self.stats.add_overruns(missed);
            k = next;
        }
    }

    /// On-frame mode (see the module doc). Per cycle: O(1), no allocation, no lock, no log.
    pub fn run_on_frame<Y: Cycle + FrameSource + ?Sized>(
        &mut self,
        cycle: &mut Y,
        stop: &AtomicBool,
    ) -> RunEnd {
        let period = self.timing.period;
        let mut expected = self.clock.now() + period;
        let mut k: u64 = 0;
        let mut late: u64 = 0;
        let mut prev: Option<Nanos> = None;
        loop {
            if stop.load(Ordering::Relaxed) {
                return RunEnd::StopFlag;
            }
            let got = self.wait_frame(cycle, expected, stop);
            if !got && stop.load(Ordering::Relaxed) {
                return RunEnd::StopFlag;
            }
            let woke = self.clock.now();
            let unix = self.clock.unix_now();
            // Only our own lateness: a cycle that ended past the next expected arrival, or
            // the expectations a stall swallowed; a timeout (plant silence) is no overrun.
            let missed = late;
            self.stats.add_overruns(missed);
            let tick = Tick {
                k,
                deadline: expected,
                woke,
                unix,
                period,
                overruns: self.stats.overruns(),
                skipped: missed,
                trigger: if got {
                    Trigger::Frame
                } else {
                    Trigger::Timeout
                },
            };
            let ctl = cycle.run_cycle(&tick);
            let end = self.clock.now();
            let jitter = prev.map(|pw| Nanos(woke.since(pw).0.abs_diff(period.0)));
            self.stats
                .record(woke.since(expected), end.since(woke), jitter);
            self.heartbeat.beat();
            prev = Some(woke);
            if ctl == CycleControl::Stop {
                return RunEnd::CycleStopped;
            }
            if got {
                expected = woke + period;
                late = u64::from(end > expected);
            } else if expected + period > end {
                expected = expected + period;
                late = 0;
            } else {
                // Stalled past the next expectation: skip the ones the stall swallowed.
                late = end.since(expected + period).0 / period.0 + 1;
                expected = end + period;
            }
            k += 1;
        }
    }

    /// Polls once, sleeps to `expected − spin`, then polls until `expected + budget`.
    /// O(spin + budget) polls, no allocation.
    fn wait_frame<F: FrameSource + ?Sized>(
        &mut self,
        src: &mut F,
        expected: Nanos,
        stop: &AtomicBool,
    ) -> bool {
        if src.poll(self.clock.now()) {
            return true;
        }
        let spin_from = Nanos(expected.0.saturating_sub(self.timing.spin.0));
        if self.clock.now() < spin_from {
            self.clock.sleep_until(spin_from);
        }
        let limit = expected + self.timing.budget;
        loop {
            let now = self.clock.now();
            if src.poll(now) {
                return true;
            }
            if now >= limit || stop.load(Ordering::Relaxed) {
                return false;
            }
            self.clock.relax();
        }
    }
}

/// After the cycle on deadline `k` (of `start + k·period`) ended at `end`: the next deadline
/// index to run and how many deadlines were skipped. The next index is `k + 1` if `end` is not
/// past that deadline, else the first index whose deadline is at or after `end`. O(1).
#[inline]
pub fn next_deadline(start: Nanos, period: Nanos, k: u64, end: Nanos) -> (u64, u64) {
    let next = k + 1;
    if end.0 <= start.0 + next * period.0 {
        return (next, 0);
    }
    let j = end.since(start).0.div_ceil(period.0);
    (j, j - next)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn next_deadline_arithmetic() {
        let s = Nanos(1_000);
        let p = Nanos(100);
        // On time, exactly on the next deadline, just past it, 3.5 periods.
        assert_eq!(next_deadline(s, p, 0, Nanos(1_050)), (1, 0));
        assert_eq!(next_deadline(s, p, 0, Nanos(1_100)), (1, 0));
        assert_eq!(next_deadline(s, p, 0, Nanos(1_101)), (2, 1));
        assert_eq!(next_deadline(s, p, 4, Nanos(1_400 + 350)), (8, 3));
    }
}
