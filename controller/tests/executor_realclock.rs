//! The executor on CLOCK_MONOTONIC: 200 cycles at 1 kHz. Asserts behaviour only (deadline
//! arithmetic, one cycle per deadline, skips accounted), never wall-clock bounds: this machine is
//! shared, an overrun is allowed, a burst is not.
use controller::executor::{CycleControl, Executor, ExecutorConfig};
use controller::time::{MonotonicClock, Tick};
use std::sync::atomic::AtomicBool;

#[test]
fn two_hundred_cycles_at_1_khz() {
    let cfg = ExecutorConfig {
        period_us: 1000,
        priority: 0,
        mlockall: false,
        ..Default::default()
    };
    let mut ex = Executor::new(&cfg, MonotonicClock).unwrap();
    let mut ticks: Vec<Tick> = Vec::with_capacity(200);
    let mut cycle = |t: &Tick| {
        ticks.push(*t);
        if ticks.len() == 200 {
            CycleControl::Stop
        } else {
            CycleControl::Continue
        }
    };
    ex.run_periodic(&mut cycle, &AtomicBool::new(false));
    assert_eq!(ticks.len(), 200);
    let start = ticks[0].deadline.0 - ticks[0].k * 1_000_000;
    assert_eq!(ticks[0].k, 0);
    for w in ticks.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        assert_eq!(
            b.k,
            a.k + 1 + b.skipped,
            "k advances by one plus the deadlines skipped"
        );
        assert_eq!(b.deadline.0, start + b.k * 1_000_000);
        assert!(
            b.woke >= b.deadline,
            "a cycle never starts before its deadline"
        );
        assert!(
            b.deadline >= a.woke,
            "no catch-up: each deadline is after the previous start"
        );
        assert_eq!(b.overruns, a.overruns + b.skipped);
    }
    let s = ex.summary();
    assert_eq!(s.cycles, 200);
    assert_eq!(s.overruns, ticks.iter().map(|t| t.skipped).sum::<u64>());
    assert!(s.wake_p50_us <= s.wake_p99_us && s.wake_p99_us <= s.wake_max_us * 1.01 + 0.001);
}
