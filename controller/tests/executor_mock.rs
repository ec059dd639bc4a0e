//! Executor logic on a mock clock: deadline arithmetic, skip-ahead on overrun, the overrun
//! streak reaching the watchdog's Degraded, and on-frame mode. Deterministic: time moves only
//! when the test moves it.
use controller::executor::{
    CycleControl, Executor, ExecutorConfig, FrameSource, RunEnd, TimingMode,
};
use controller::time::{Clock, MockClock, Nanos, Tick, Trigger};
use controller::watchdog::{FrameStatus, State, Watchdog, WatchdogConfig};
use std::sync::atomic::AtomicBool;

const T0: Nanos = Nanos(5_000_000_000);
const P: u64 = 1_000_000;

fn executor(clock: &MockClock) -> Executor<MockClock> {
    let cfg = ExecutorConfig {
        period_us: 1000,
        priority: 0,
        mlockall: false,
        ..Default::default()
    };
    Executor::new(&cfg, clock.clone()).unwrap()
}

/// Runs `n` cycles; `work(i)` is the compute time of the i-th cycle.
fn run(
    clock: &MockClock,
    n: usize,
    work: impl Fn(usize) -> u64,
) -> (Vec<Tick>, Executor<MockClock>) {
    let mut ex = executor(clock);
    let mut ticks = Vec::with_capacity(n);
    let c = clock.clone();
    let mut cycle = |t: &Tick| {
        ticks.push(*t);
        c.advance(Nanos(work(ticks.len() - 1)));
        if ticks.len() == n {
            CycleControl::Stop
        } else {
            CycleControl::Continue
        }
    };
    let end = ex.run_periodic(&mut cycle, &AtomicBool::new(false));
    assert_eq!(end, RunEnd::CycleStopped);
    (ticks, ex)
}

#[test]
fn deadlines_are_start_plus_k_periods() {
    let clock = MockClock::new(T0);
    let (ticks, ex) = run(&clock, 50, |_| 100_000);
    let start = T0.0 + P;
    for (i, t) in ticks.iter().enumerate() {
        assert_eq!(t.k, i as u64);
        assert_eq!(t.deadline, Nanos(start + i as u64 * P));
        assert_eq!(t.woke, t.deadline, "the mock spins exactly to the deadline");
        assert_eq!((t.skipped, t.overruns, t.trigger), (0, 0, Trigger::Clock));
        assert_eq!(t.dt(), Nanos(P));
    }
    let s = ex.summary();
    assert_eq!((s.cycles, s.overruns), (50, 0));
    assert_eq!(s.wake_max_us, 0.0);
    assert_eq!(s.cycle_max_us, 100.0);
    assert_eq!(ex.heartbeat().value(), 50);
}

#[test]
fn late_wake_within_the_period_is_latency_not_overrun() {
    let clock = MockClock::new(T0);
    // Wakes 400 µs after deadline − spin (300 µs): 100 µs late.
    clock.set_wake_latency(Nanos(400_000));
    let (ticks, ex) = run(&clock, 10, |_| 200_000);
    for (i, t) in ticks.iter().enumerate() {
        assert_eq!(t.k, i as u64);
        assert_eq!(t.woke, Nanos(t.deadline.0 + 100_000));
    }
    let s = ex.summary();
    assert_eq!(s.overruns, 0);
    assert_eq!(s.wake_max_us, 100.0);
}

#[test]
fn overrun_of_3_5_periods_skips_to_the_next_future_deadline_and_counts_3() {
    let clock = MockClock::new(T0);
    // Cycle 2 runs 3.5 periods; every other cycle 0.1 period.
    let (ticks, ex) = run(&clock, 6, |i| if i == 2 { 3 * P + P / 2 } else { P / 10 });
    let ks: Vec<u64> = ticks.iter().map(|t| t.k).collect();
    assert_eq!(
        ks,
        [0, 1, 2, 6, 7, 8],
        "deadlines 3, 4, 5 skipped, no catch-up burst"
    );
    assert_eq!(ticks[3].skipped, 3);
    assert_eq!(ticks[3].overruns, 3);
    assert_eq!(ticks[3].dt(), Nanos(4 * P));
    assert!(ticks[3].overran());
    assert_eq!(ticks[4].skipped, 0);
    // The cycle after the overrun starts on its own deadline, not at once.
    assert_eq!(ticks[3].woke, Nanos(T0.0 + P + 6 * P));
    for w in ticks.windows(2) {
        assert!(
            w[1].woke.0 - w[0].woke.0 >= P,
            "no two cycles within one period"
        );
    }
    assert_eq!(ex.summary().overruns, 3);
}

#[test]
fn cycle_ending_exactly_on_the_next_deadline_is_not_an_overrun() {
    let clock = MockClock::new(T0);
    let (ticks, ex) = run(&clock, 4, |_| P);
    assert_eq!(ticks.iter().map(|t| t.k).collect::<Vec<_>>(), [0, 1, 2, 3]);
    assert_eq!(ex.summary().overruns, 0);
}

#[test]
fn overrun_streak_reaches_degraded_with_its_time() {
    let clock = MockClock::new(T0);
    let wcfg = WatchdogConfig {
        overrun_streak: 3,
        degraded_clear_cycles: 2,
        ..Default::default()
    };
    let mut wd = Watchdog::new(wcfg.validate(Nanos(P)).unwrap());
    let mut ex = executor(&clock);
    let c = clock.clone();
    let mut n = 0;
    let mut degraded_at = Vec::new();
    let mut cycle = |t: &Tick| {
        wd.on_cycle(t.woke, FrameStatus::Ok, t.overran());
        degraded_at.push(wd.degraded());
        // Cycles 1..=4 each run 1.5 periods; the rest 0.1 period.
        n += 1;
        c.advance(Nanos(if (1..=4).contains(&(n - 1)) {
            P + P / 2
        } else {
            P / 10
        }));
        if n == 9 {
            CycleControl::Stop
        } else {
            CycleControl::Continue
        }
    };
    ex.run_periodic(&mut cycle, &AtomicBool::new(false));
    // Cycles 2..=5 see `overran`; the third in a row (cycle 4) is Degraded; two on-time
    // cycles (6, 7) clear it.
    assert_eq!(
        degraded_at,
        [false, false, false, false, true, true, true, false, false]
    );
    let log: Vec<_> = wd.transitions().copied().collect();
    let deg: Vec<_> = log
        .iter()
        .filter(|t| t.to == State::Degraded || t.from == State::Degraded)
        .collect();
    assert_eq!(deg.len(), 2);
    assert_eq!(deg[0].to, State::Degraded);
    assert_eq!(deg[1].to, State::OnTime);
    assert!(deg[0].t < deg[1].t);
    assert_eq!(ex.summary().overruns, 4);
}

#[test]
fn stop_flag_ends_the_run_before_the_next_cycle() {
    let clock = MockClock::new(T0);
    let mut ex = executor(&clock);
    let stop = AtomicBool::new(false);
    let mut n = 0;
    let mut cycle = |_: &Tick| {
        n += 1;
        if n == 3 {
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
        }
        CycleControl::Continue
    };
    assert_eq!(ex.run_periodic(&mut cycle, &stop), RunEnd::StopFlag);
    assert_eq!(n, 3);
}

/// A plant that sends a frame at given times; the cycle records its ticks.
struct FramePlant {
    clock: MockClock,
    arrivals: Vec<Nanos>,
    next: usize,
    ticks: Vec<Tick>,
    work: u64,
    n: usize,
}

impl FrameSource for FramePlant {
    fn poll(&mut self, now: Nanos) -> bool {
        if self.next < self.arrivals.len() && self.arrivals[self.next] <= now {
            self.next += 1;
            true
        } else {
            false
        }
    }
}

impl controller::executor::Cycle for FramePlant {
    fn run_cycle(&mut self, tick: &Tick) -> CycleControl {
        self.ticks.push(*tick);
        self.clock.advance(Nanos(self.work));
        if self.ticks.len() == self.n {
            CycleControl::Stop
        } else {
            CycleControl::Continue
        }
    }
}

#[test]
fn on_frame_mode_starts_on_frames_and_times_out_on_silence() {
    let clock = MockClock::new(T0);
    let cfg = ExecutorConfig {
        period_us: 1000,
        mode: TimingMode::OnFrame,
        frame_budget_us: Some(500),
        priority: 0,
        mlockall: false,
        ..Default::default()
    };
    let mut ex = Executor::new(&cfg, clock.clone()).unwrap();
    // Frames every period at T0 + 1.05 ms + i·P, except the 4th (i = 3) which is lost.
    let arrivals: Vec<Nanos> = (0..8u64)
        .filter(|&i| i != 3)
        .map(|i| Nanos(T0.0 + P + 50_000 + i * P))
        .collect();
    let mut plant = FramePlant {
        clock: clock.clone(),
        arrivals: arrivals.clone(),
        next: 0,
        ticks: Vec::new(),
        work: 100_000,
        n: 8,
    };
    assert_eq!(
        ex.run(&mut plant, &AtomicBool::new(false)),
        RunEnd::CycleStopped
    );
    let t = &plant.ticks;
    let triggers: Vec<Trigger> = t.iter().map(|t| t.trigger).collect();
    use Trigger::{Frame as F, Timeout as X};
    assert_eq!(triggers, [F, F, F, X, F, F, F, F]);
    assert_eq!(
        t.iter().map(|t| t.k).collect::<Vec<_>>(),
        (0..8).collect::<Vec<_>>()
    );
    // A frame starts its cycle within one poll step (1 µs on the mock) of its arrival.
    for (tick, at) in t.iter().filter(|t| t.trigger == F).zip(&arrivals) {
        assert!(
            tick.woke >= *at && tick.woke.0 - at.0 <= 1_000,
            "{tick:?} {at:?}"
        );
    }
    // The lost frame: the cycle ran at expected + budget. Plant silence is not our deadline
    // miss: no overrun (issue 11).
    assert_eq!(t[3].deadline, Nanos(t[2].woke.0 + P));
    assert_eq!(t[3].woke, Nanos(t[3].deadline.0 + 500_000));
    assert_eq!((t[3].skipped, t[3].overruns), (0, 0));
    assert_eq!(ex.summary().overruns, 0);
    assert!(clock.now() > T0);
}

#[test]
fn on_frame_compute_overrun_is_counted_and_the_queued_frame_starts_at_once() {
    let clock = MockClock::new(T0);
    let cfg = ExecutorConfig {
        period_us: 1000,
        mode: TimingMode::OnFrame,
        priority: 0,
        mlockall: false,
        ..Default::default()
    };
    let mut ex = Executor::new(&cfg, clock.clone()).unwrap();
    let arrivals: Vec<Nanos> = (0..4u64).map(|i| Nanos(T0.0 + P + i * P)).collect();
    let mut plant = FramePlant {
        clock: clock.clone(),
        arrivals,
        next: 0,
        ticks: Vec::new(),
        // Each cycle runs 1.2 periods: it ends after the next frame was due.
        work: P + P / 5,
        n: 3,
    };
    ex.run(&mut plant, &AtomicBool::new(false));
    let t = &plant.ticks;
    assert!(t.iter().all(|t| t.trigger == Trigger::Frame));
    assert_eq!(t[1].skipped, 1);
    assert_eq!(
        t[1].woke,
        Nanos(t[0].woke.0 + P + P / 5),
        "no wait: the frame was queued"
    );
    assert_eq!(t[2].overruns, 2);
}

#[test]
fn on_frame_stall_after_a_timeout_is_skipped_not_worked_off_in_a_burst() {
    let clock = MockClock::new(T0);
    let cfg = ExecutorConfig {
        period_us: 1000,
        mode: TimingMode::OnFrame,
        frame_budget_us: Some(500),
        priority: 0,
        mlockall: false,
        ..Default::default()
    };
    let mut ex = Executor::new(&cfg, clock.clone()).unwrap();
    // The plant is silent; the first timed-out cycle is stalled for 50 periods.
    let mut plant = StallingCycle {
        clock: clock.clone(),
        ticks: Vec::new(),
        stall: 50 * P,
    };
    ex.run(&mut plant, &AtomicBool::new(false));
    let t = &plant.ticks;
    assert!(t.iter().all(|t| t.trigger == Trigger::Timeout));
    // After the stall, the next timeout comes a period and a budget after the stalled cycle
    // ended, not at once: timeouts stay a period apart.
    for w in t.windows(2) {
        assert!(w[1].woke.0 - w[0].woke.0 >= P, "{:?}", w);
    }
    assert_eq!(t[1].deadline, Nanos(t[0].woke.0 + 50 * P + P));
    // The 50 expectations the stall swallowed are overruns (the timeout itself, plant
    // silence, is not).
    assert_eq!(t[1].skipped, 50);
}

/// A cycle that never gets a frame; its first cycle takes `stall`, the others nothing.
struct StallingCycle {
    clock: MockClock,
    ticks: Vec<Tick>,
    stall: u64,
}

impl FrameSource for StallingCycle {
    fn poll(&mut self, _now: Nanos) -> bool {
        false
    }
}

impl controller::executor::Cycle for StallingCycle {
    fn run_cycle(&mut self, tick: &Tick) -> CycleControl {
        self.ticks.push(*tick);
        if self.ticks.len() == 1 {
            self.clock.advance(Nanos(self.stall));
        }
        if self.ticks.len() == 5 {
            CycleControl::Stop
        } else {
            CycleControl::Continue
        }
    }
}
