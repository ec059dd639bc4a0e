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
//! arithmetic is tested with [`MockClock`]. Real-time scheduling is not requested here: the binary
//! calls [`crate::rtsys::apply`] on the thread (see [`spawn_rt`]) and prints the report.
use crate::rtsys::{self, RtReport, RtRequest};
use crate::watchdog::{ConfigError, Heartbeat};
use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

/// Monotonic time in integer nanoseconds.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize,
)]
#[serde(transparent)]
pub struct Nanos(pub u64);

impl Nanos {
    pub const ZERO: Nanos = Nanos(0);

    pub const fn from_us(us: u64) -> Nanos {
        Nanos(us * 1_000)
    }

    pub const fn from_ms(ms: u64) -> Nanos {
        Nanos(ms * 1_000_000)
    }

    /// `self − earlier`, 0 if `earlier` is later. O(1).
    #[inline]
    pub const fn since(self, earlier: Nanos) -> Nanos {
        Nanos(self.0.saturating_sub(earlier.0))
    }

    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-9
    }

    pub fn as_us_f64(self) -> f64 {
        self.0 as f64 * 1e-3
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
    fn now(&self) -> Nanos;
    /// Blocks until at least `t` (may wake late).
    fn sleep_until(&mut self, t: Nanos);
    /// Busy-waits until at least `t`.
    fn spin_until(&mut self, t: Nanos);
    /// One iteration of a busy poll loop (a CPU relax hint; the mock advances time).
    fn relax(&mut self);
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
    pub fn new(start: Nanos) -> MockClock {
        MockClock {
            now: Arc::new(AtomicU64::new(start.0)),
            wake_latency: Arc::new(AtomicU64::new(0)),
            relax_step: 1_000,
        }
    }
    pub fn advance(&self, d: Nanos) {
        self.now.fetch_add(d.0, Ordering::SeqCst);
    }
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
    pub period: Nanos,
    /// Total overruns so far.
    pub overruns: u64,
    /// Deadlines skipped (or frame budgets missed) since the previous cycle; > 0 means the
    /// previous cycle overran.
    pub skipped: u64,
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

/// What the cycle asks of the executor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CycleControl {
    Continue,
    Stop,
}

/// The work of one period. `run_cycle` must allocate nothing, lock nothing and log nothing;
/// it reports through the telemetry channel.
pub trait Cycle {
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
    fn poll(&mut self, now: Nanos) -> bool;
}

/// The two timing modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TimingMode {
    #[default]
    Periodic,
    OnFrame,
}

/// Spin window for periods of 1 ms and more, µs (see the module doc).
pub const DEFAULT_SPIN_US: u32 = 300;

/// Spin window for periods under 1 ms, µs (capped at half the period; see the module doc).
pub const SHORT_PERIOD_SPIN_US: u32 = 50;

/// `[executor]` configuration.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExecutorConfig {
    /// Loop period, µs.
    pub period_us: u32,
    /// Spin before each deadline, µs. Default: 300 µs for periods ≥ 1 ms, else 50 µs (at most
    /// half the period).
    pub spin_us: Option<u32>,
    /// SCHED_FIFO priority 1..=99; 0 = do not ask.
    pub priority: u8,
    /// Pin the RT thread to this CPU.
    pub cpu: Option<usize>,
    pub mlockall: bool,
    /// Any refused RT request is fatal (otherwise a warning).
    pub require_rt: bool,
    pub mode: TimingMode,
    /// On-frame: how long past the expected arrival to wait for a frame, µs. Default: period/2.
    pub frame_budget_us: Option<u32>,
}

impl Default for ExecutorConfig {
    fn default() -> Self {
        ExecutorConfig {
            period_us: 1000,
            spin_us: None,
            priority: 80,
            cpu: None,
            mlockall: true,
            require_rt: false,
            mode: TimingMode::Periodic,
            frame_budget_us: None,
        }
    }
}

/// [`ExecutorConfig`] checked and resolved to nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timing {
    pub period: Nanos,
    pub spin: Nanos,
    pub budget: Nanos,
    /// `spin` is the default rule, not a configured `spin_us`.
    pub spin_default: bool,
    pub mode: TimingMode,
}

impl Timing {
    /// The timing to run with, given what the kernel granted: a *default* spin window of a
    /// period ≥ 1 ms becomes 0 without SCHED_FIFO (a spinning CFS thread is preempted; see the
    /// module doc). A configured `spin_us`, and the default window of shorter periods, stay.
    pub fn for_rt(mut self, rt: &RtReport) -> Timing {
        let fifo = rt.sched_fifo == crate::rtsys::Grant::Granted;
        if self.spin_default && !fifo && self.period >= Nanos::from_ms(1) {
            self.spin = Nanos::ZERO;
        }
        self
    }
}

impl ExecutorConfig {
    /// Checks every key (positive period, spin ≤ period, budget < period, priority ≤ 99) and
    /// resolves the defaults.
    pub fn validate(&self) -> Result<Timing, ConfigError> {
        if self.period_us == 0 {
            return Err(ConfigError::new("executor.period_us", "must be positive"));
        }
        let spin_us = self.spin_us.unwrap_or(if self.period_us >= 1000 {
            DEFAULT_SPIN_US
        } else {
            SHORT_PERIOD_SPIN_US.min(self.period_us / 2)
        });
        if spin_us > self.period_us {
            return Err(ConfigError::new(
                "executor.spin_us",
                format!("{spin_us} exceeds the period {}", self.period_us),
            ));
        }
        let budget_us = self.frame_budget_us.unwrap_or(self.period_us / 2);
        if budget_us == 0 || budget_us >= self.period_us {
            return Err(ConfigError::new(
                "executor.frame_budget_us",
                format!(
                    "{budget_us} must be positive and below the period {}",
                    self.period_us
                ),
            ));
        }
        if self.priority > 99 {
            return Err(ConfigError::new(
                "executor.priority",
                format!("{} is outside 0..=99 (0 = no SCHED_FIFO)", self.priority),
            ));
        }
        Ok(Timing {
            period: Nanos::from_us(u64::from(self.period_us)),
            spin: Nanos::from_us(u64::from(spin_us)),
            budget: Nanos::from_us(u64::from(budget_us)),
            mode: self.mode,
            spin_default: self.spin_us.is_none(),
        })
    }

    pub fn rt_request(&self) -> RtRequest {
        RtRequest {
            priority: self.priority,
            mlockall: self.mlockall,
            cpu: self.cpu,
        }
    }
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

    /// O(1), no allocation.
    #[inline]
    pub fn add_overruns(&mut self, n: u64) {
        self.overruns += n;
    }

    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    pub fn wake_histogram(&self) -> &Histogram<u64> {
        &self.wake
    }

    pub fn compute_histogram(&self) -> &Histogram<u64> {
        &self.compute
    }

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
    /// Wake latency: cycle start − deadline.
    pub wake_p50_us: f64,
    pub wake_p99_us: f64,
    pub wake_p999_us: f64,
    pub wake_max_us: f64,
    /// Cycle compute time (start to end of `run_cycle`).
    pub cycle_p99_us: f64,
    pub cycle_max_us: f64,
    /// |interval between starts − nominal interval|.
    pub jitter_p99_us: f64,
    pub overruns: u64,
    pub cycles: u64,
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

    pub fn with_timing(timing: Timing, clock: C) -> Self {
        Executor {
            clock,
            timing,
            stats: TimingStats::new(),
            heartbeat: Heartbeat::new(),
        }
    }

    pub fn timing(&self) -> Timing {
        self.timing
    }

    pub fn stats(&self) -> &TimingStats {
        &self.stats
    }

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
            let tick = Tick {
                k,
                deadline,
                woke,
                period: self.timing.period,
                overruns: self.stats.overruns,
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
            // Only our own lateness: a cycle that ended past the next expected arrival, or
            // the expectations a stall swallowed; a timeout (plant silence) is no overrun.
            let missed = late;
            self.stats.add_overruns(missed);
            let tick = Tick {
                k,
                deadline: expected,
                woke,
                period,
                overruns: self.stats.overruns,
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

    #[test]
    fn config_defaults_and_errors() {
        let t = ExecutorConfig::default().validate().unwrap();
        assert_eq!(t.period, Nanos::from_ms(1));
        assert_eq!(t.spin, Nanos::from_us(300));
        assert_eq!(t.budget, Nanos::from_us(500));
        let short = ExecutorConfig {
            period_us: 100,
            ..Default::default()
        };
        assert_eq!(short.validate().unwrap().spin, Nanos::from_us(50));
        let tiny = ExecutorConfig {
            period_us: 60,
            ..Default::default()
        };
        assert_eq!(tiny.validate().unwrap().spin, Nanos::from_us(30));
        let bad = ExecutorConfig {
            spin_us: Some(2000),
            ..Default::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "executor.spin_us");
        let rt = |fifo| RtReport {
            priority: 80,
            sched_fifo: fifo,
            mlockall: rtsys::Grant::NotRequested,
            cpu: None,
            affinity: rtsys::Grant::NotRequested,
            timer_slack: rtsys::Grant::Granted,
            preempt_rt: false,
        };
        let refused = rtsys::Grant::Refused { errno: 1 };
        assert_eq!(
            t.for_rt(&rt(rtsys::Grant::Granted)).spin,
            Nanos::from_us(300)
        );
        assert_eq!(t.for_rt(&rt(refused)).spin, Nanos::ZERO);
        let explicit = ExecutorConfig {
            spin_us: Some(300),
            ..Default::default()
        };
        let te = explicit.validate().unwrap();
        assert_eq!(te.for_rt(&rt(refused)).spin, Nanos::from_us(300));
        let ts = short.validate().unwrap();
        assert_eq!(ts.for_rt(&rt(refused)).spin, Nanos::from_us(50));
        let bad = ExecutorConfig {
            period_us: 0,
            ..Default::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "executor.period_us");
        let cfg: ExecutorConfig =
            toml::from_str("period_us = 100\nmode = \"on-frame\"\ncpu = 1").unwrap();
        assert_eq!(cfg.mode, TimingMode::OnFrame);
        assert_eq!(cfg.cpu, Some(1));
        assert!(toml::from_str::<ExecutorConfig>("perod_us = 1").is_err());
    }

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
