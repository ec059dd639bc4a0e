//! Zero allocation in the loop: 10 000 executor cycles on the real clock, each running the
//! watchdog, the output guard, the timing statistics and a telemetry `try_send` of a row and a
//! datagram copy, allocate zero bytes on the RT thread after warm-up. A counting global
//! allocator (the kit's) counts per thread, so the logger thread (which may allocate) is not
//! counted.
use controller::executor::{CycleControl, Executor, ExecutorConfig};
use controller::record::{Datagram, Direction};
use controller::telemetry::{self, Logger};
use controller::time::{MonotonicClock, Nanos, Tick};
use controller::watchdog::{
    sanitize_rates, validate_frame, FrameStatus, InputRanges, SignalKind, Watchdog, WatchdogConfig,
};
use resync_tests::alloc::{this_thread, CountingAllocator};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// This thread's running (bytes, calls).
fn allocated() -> (u64, u64) {
    let a = this_thread();
    (a.bytes, a.calls)
}

/// What the lead's per-step row will look like: fixed arrays, `Copy`.
#[derive(Clone, Copy)]
#[allow(dead_code)]
// Not boxed: telemetry carries `Copy` values by value so the RT thread never allocates.
#[allow(clippy::large_enum_variant)]
enum Rec {
    Row { t: Nanos, u: [f64; 8] },
    Gram(Datagram),
}

const WARMUP: u64 = 100;
const CYCLES: u64 = 10_000;

#[test]
fn ten_thousand_cycles_allocate_nothing() {
    let cfg = ExecutorConfig {
        period_us: 100,
        priority: 0,
        mlockall: false,
        ..Default::default()
    };
    let wcfg = WatchdogConfig::default();
    let timing = cfg.validate().unwrap();
    let mut wd = Watchdog::new(wcfg.validate(timing.period).unwrap());
    let ranges = InputRanges::default();
    let kinds = [
        SignalKind::Finite,
        SignalKind::Omega,
        SignalKind::VOd,
        SignalKind::VN,
    ];
    let (tx, rx) = telemetry::channel::<Rec>(256);
    let logger = Logger::spawn("alloc-log", rx, Duration::from_micros(500), |r: Rec| {
        // The logger side may allocate (CSV, files); it is another thread, not counted.
        std::hint::black_box(Box::new(r));
    })
    .unwrap();
    // The counter sees this thread's allocations (so the zero below means something).
    let before = allocated();
    std::hint::black_box(vec![0u8; 64]);
    assert_eq!(allocated().0 - before.0, 64);
    let mut ex = Executor::new(&cfg, MonotonicClock).unwrap();
    let mut at_warmup = (0, 0);
    let frame = [7.0, 377.0, 340.0, 345.0];
    let mut wire = [0u8; 40];
    let mut n = 0u64;
    let mut cycle = |t: &Tick| {
        n += 1;
        if n == WARMUP {
            at_warmup = allocated();
        }
        let status = match validate_frame(&frame, &kinds, &ranges) {
            Ok(()) => FrameStatus::Ok,
            Err(_) => FrameStatus::Rejected,
        };
        wd.on_cycle(t.woke, status, t.overran());
        while let Some(tr) = wd.pop_transition() {
            std::hint::black_box(tr);
        }
        let mut u = [1.0, f64::NAN, 2.0, 3.0, 0.0, 0.0, 0.0, 0.0];
        sanitize_rates(&mut u, 1e3);
        tx.send(Rec::Row { t: t.woke, u });
        wire[..8].copy_from_slice(&t.k.to_le_bytes());
        tx.send(Rec::Gram(Datagram::capture(
            t.woke,
            Direction::ControllerToPlant,
            &wire,
        )));
        if n == WARMUP + CYCLES {
            CycleControl::Stop
        } else {
            CycleControl::Continue
        }
    };
    let end_alloc;
    {
        ex.run_periodic(&mut cycle, &AtomicBool::new(false));
        end_alloc = allocated();
    }
    let s = ex.summary();
    drop(tx);
    let end = logger.join().unwrap();
    assert_ne!(at_warmup, (0, 0), "warm-up point reached");
    assert_eq!(
        (end_alloc.0 - at_warmup.0, end_alloc.1 - at_warmup.1),
        (0, 0),
        "bytes and calls allocated on the RT thread after warm-up"
    );
    assert_eq!(s.cycles, WARMUP + CYCLES);
    assert!(end.received > 0);
}
