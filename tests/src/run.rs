//! Reading what a run wrote, and running one run at a time.

use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::{Mutex, MutexGuard};

use serde_json::Value;

/// The time `t` (first column) of the last row of `dir/timeseries.csv`: where the run's law
/// time ended.
pub fn last_row_t(dir: &Path) -> f64 {
    let csv = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
    let last = csv.lines().last().unwrap();
    last.split(',').next().unwrap().parse().unwrap()
}

/// Runs `exe ARGS --out DIR --no-plots` (`exe`: the test's `CARGO_BIN_EXE_resync`), which must
/// succeed (else panics with its status and stderr); returns `DIR/summary.json`, parsed.
pub fn resync_ok(exe: &str, args: &[&str], out: &Path) -> Value {
    let o = std::process::Command::new(exe)
        .args(args)
        .arg("--out")
        .arg(out)
        .arg("--no-plots")
        .output()
        .expect("resync runs");
    assert!(
        o.status.success(),
        "resync {args:?}: {}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    summary_json(out)
}

/// `dir/summary.json`, parsed.
pub fn summary_json(dir: &Path) -> Value {
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("parsing {}: {e}", path.display()))
}

/// `v` as a `u64`; panics (naming `v`) if it is anything else.
pub fn json_u64(v: &Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a u64: {v}"))
}

static ONE: Mutex<()> = Mutex::new(());

/// Holds the test binary's one run lock while the guard lives: SIL runs and benches pin
/// SCHED_FIFO threads to CPUs 0 and 1, and two at once would starve each other (FIFO does
/// not preempt within a priority). A test that panicked while holding it does not poison it
/// for the next.
pub fn one_at_a_time() -> MutexGuard<'static, ()> {
    ONE.lock().unwrap_or_else(|e| e.into_inner())
}

/// A fresh stop flag (false) that lives for the rest of the test binary, for the functions
/// that take `&'static AtomicBool` (`run_firmware`). One leaked flag a run.
pub fn stop_flag() -> &'static AtomicBool {
    Box::leak(Box::new(AtomicBool::new(false)))
}
