//! Wake-up latency of the executor on this machine, measured, not asserted (`#[ignore]`d: it
//! runs for seconds and its numbers depend on the host). Each run is printed as the `timing`
//! object of summary.json, the sleep-only baseline (`spin_us = 0`) first:
//!
//! ```text
//! RESYNC_JITTER_SECS=10 cargo test -p controller --test executor_jitter -- --ignored --nocapture
//! ```
//!
//! Environment: `RESYNC_JITTER_SECS` (default 2 per run), `RESYNC_JITTER_PERIOD_US` (1000),
//! `RESYNC_JITTER_SPIN_US` (300), `RESYNC_JITTER_PRIO` (0 = no SCHED_FIFO),
//! `RESYNC_JITTER_CPU` (pin). The JSON lines are also written to `target/executor_jitter.jsonl`.
use controller::executor::{spawn_rt, CycleControl, Executor, ExecutorConfig};
use controller::time::{MonotonicClock, Tick};
use std::io::Write;
use std::sync::atomic::AtomicBool;

fn env<T: std::str::FromStr>(key: &str) -> Option<T> {
    std::env::var(key).ok().and_then(|v| v.parse().ok())
}

fn measure(cfg: ExecutorConfig, secs: u64) -> String {
    let cycles = secs * 1_000_000 / u64::from(cfg.period_us);
    let req = cfg.rt_request();
    spawn_rt("jitter", req, move |report| {
        let timing = cfg.validate().unwrap().for_rt(&report);
        let mut ex = Executor::with_timing(timing, MonotonicClock);
        let mut n = 0;
        let mut cycle = |_: &Tick| {
            n += 1;
            if n == cycles {
                CycleControl::Stop
            } else {
                CycleControl::Continue
            }
        };
        ex.run_periodic(&mut cycle, &AtomicBool::new(false));
        let t = ex.timing();
        format!(
            "{{\"period_us\":{},\"spin_us\":{},\"rt\":{},\"timing\":{}}}",
            t.period.0 / 1000,
            t.spin.0 / 1000,
            serde_json::to_string(&report).unwrap(),
            serde_json::to_string(&ex.summary()).unwrap()
        )
    })
    .unwrap()
    .join()
    .unwrap()
}

#[test]
#[ignore = "measurement: run with --ignored --nocapture"]
fn wake_latency_baseline_and_spin() {
    let secs = env("RESYNC_JITTER_SECS").unwrap_or(2);
    let base = ExecutorConfig {
        period_us: env("RESYNC_JITTER_PERIOD_US").unwrap_or(1000),
        priority: env("RESYNC_JITTER_PRIO").unwrap_or(0),
        cpu: env("RESYNC_JITTER_CPU"),
        mlockall: false,
        ..Default::default()
    };
    let runs = [
        ExecutorConfig {
            spin_us: Some(0),
            ..base.clone()
        },
        ExecutorConfig {
            spin_us: Some(env("RESYNC_JITTER_SPIN_US").unwrap_or(300)),
            ..base
        },
    ];
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../target");
    let mut out = std::fs::File::create(dir.join("executor_jitter.jsonl")).unwrap();
    for cfg in runs {
        let line = measure(cfg, secs);
        println!("{line}");
        writeln!(out, "{line}").unwrap();
    }
}
