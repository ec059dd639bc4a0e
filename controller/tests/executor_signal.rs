//! SIGTERM while the loop runs: the handler sets the shutdown flag, the executor returns
//! `StopFlag` before its next cycle, and the caller's last act is one fail-safe reaction.
//! Its own test binary: the flag and the signal handlers are process-wide.
use controller::executor::{CycleControl, Executor, ExecutorConfig, RunEnd};
use controller::rtsys;
use controller::time::{MonotonicClock, Tick};
use controller::watchdog::{FrameStatus, Reaction, Watchdog, WatchdogConfig};
use std::time::{Duration, Instant};

#[test]
fn sigterm_stops_the_loop_then_one_failsafe() {
    rtsys::install_shutdown_signals().unwrap();
    let cfg = ExecutorConfig {
        period_us: 1000,
        priority: 0,
        mlockall: false,
        ..Default::default()
    };
    let mut ex = Executor::new(&cfg, MonotonicClock).unwrap();
    let hb = ex.heartbeat();
    let raiser = std::thread::spawn(move || {
        let t = Instant::now();
        while hb.value() < 20 {
            assert!(t.elapsed() < Duration::from_secs(10), "loop never ran");
            std::thread::sleep(Duration::from_millis(1));
        }
        // SAFETY: raising a signal whose handler is installed; delivered to some thread of
        // the process, the handler only stores to an atomic.
        unsafe { libc::kill(libc::getpid(), libc::SIGTERM) };
    });
    let period = ex.timing().period;
    let mut wd = Watchdog::new(WatchdogConfig::default().validate(period).unwrap());
    let mut cycles = 0u64;
    let mut last = None;
    let mut cycle = |t: &Tick| {
        cycles += 1;
        wd.on_cycle(t.woke, FrameStatus::Ok, t.overran());
        last = Some(t.woke);
        CycleControl::Continue
    };
    let end = ex.run_periodic(&mut cycle, rtsys::shutdown_flag());
    raiser.join().unwrap();
    assert_eq!(end, RunEnd::StopFlag);
    assert!(cycles >= 20);
    assert_eq!(ex.summary().cycles, cycles);
    let r = wd.force_failsafe(last.unwrap());
    assert_eq!(r, Reaction::FailSafe);
    assert_eq!(wd.counts().failsafes, 1);
}
