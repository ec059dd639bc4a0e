//! `resync bench jitter --vs-monitor`: the full paper cycle once more in every block, with a
//! live monitor (`--monitor`, `crate::monitor`) fed by the run and scraped every
//! [`SCRAPE_EVERY`] by a client on this machine (`GET /metrics`, as Prometheus does) — so the
//! same invocation measures the cycle with and without a monitor watching, interleaved block by
//! block, and reports the ratios of wake-up and cycle p99 (`jitter.json` `monitor`).

use super::sil::{run_sil_probed, SilRun};
use crate::monitor::{Monitor, RunInfo, QUEUE};
use crate::scenario::Scenario;
use controller::executor::ExecutorConfig;
use serde_json::{json, Value};
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// How often the scraper asks for `/metrics` (a fast Prometheus scrape interval).
pub const SCRAPE_EVERY: Duration = Duration::from_millis(100);

/// Scrapes of one or more runs: answered (200 and a body) and failed.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Scrapes {
    pub ok: u64,
    pub failed: u64,
    /// Bytes of the answers.
    pub bytes: u64,
}

/// One `GET /metrics`: the body's length if it answered 200.
fn scrape_once(addr: SocketAddr) -> std::io::Result<usize> {
    let mut s = TcpStream::connect(addr)?;
    s.set_read_timeout(Some(Duration::from_secs(5)))?;
    write!(
        s,
        "GET /metrics HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )?;
    let mut text = Vec::new();
    s.read_to_end(&mut text)?;
    if text.starts_with(b"HTTP/1.1 200") {
        Ok(text.len())
    } else {
        Err(std::io::Error::other("not 200"))
    }
}

/// Scrapes `addr` every [`SCRAPE_EVERY`] until `stop` is set.
fn scraper(addr: SocketAddr, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<Scrapes> {
    std::thread::spawn(move || {
        let mut n = Scrapes::default();
        while !stop.load(Ordering::Relaxed) {
            match scrape_once(addr) {
                Ok(b) => {
                    n.ok += 1;
                    n.bytes += b as u64;
                }
                Err(_) => n.failed += 1,
            }
            std::thread::sleep(SCRAPE_EVERY);
        }
        n
    })
}

/// The full cycle of `s` (as the `full` row runs it) with a monitor on a free loopback port,
/// scraped throughout.
pub(super) fn run(
    s: &Scenario,
    executor: ExecutorConfig,
    emu_cpu: usize,
    out: &Path,
) -> anyhow::Result<(SilRun, Scrapes)> {
    let n = s.graph.followers.len();
    let monitor = Monitor::start_on("127.0.0.1:0".parse()?, RunInfo::of(s, 0, n), QUEUE)?;
    let stop = Arc::new(AtomicBool::new(false));
    let scraping = scraper(monitor.addr(), stop.clone());
    let run = run_sil_probed(
        s,
        |c| c.mode = op5650_emu::EmuMode::Realtime,
        executor,
        emu_cpu,
        out,
        true,
        None,
        Some(monitor.feed()),
    );
    stop.store(true, Ordering::Relaxed);
    let scrapes = scraping
        .join()
        .map_err(|_| anyhow::anyhow!("the scraper panicked"))?;
    let run = run?;
    monitor.finish(&run.summary)?;
    Ok((run, scrapes))
}

/// The median over blocks of `key` of the runs' `timing` (each block is a run of its own).
fn median_of_blocks(runs: &[SilRun], key: &str) -> f64 {
    let mut v: Vec<f64> = runs
        .iter()
        .filter_map(|r| r.summary.timing.as_ref()?.get(key)?.as_f64())
        .collect();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// The comparison of the full row's runs (`full`, aggregated by `jitter::full_json` into
/// `full_agg`) with the monitored row's: the ratios monitored / unmonitored of the median over
/// blocks of wake-up and cycle p99 (robust to one block a noisy host spoiled, which the worst
/// block's figure — also given — is not).
pub(super) fn compare(
    full: &[SilRun],
    full_agg: &Value,
    monitored: &[SilRun],
    monitored_agg: &Value,
    scrapes: Scrapes,
) -> Value {
    let m = |runs: &[SilRun], k: &str| median_of_blocks(runs, k);
    let (wake0, wake1) = (m(full, "wake_p99_us"), m(monitored, "wake_p99_us"));
    let (cyc0, cyc1) = (m(full, "cycle_p99_us"), m(monitored, "cycle_p99_us"));
    let g = |v: &Value, a: &str, b: &str| v[a][b].as_f64().unwrap_or(f64::NAN);
    json!({
        "scrape_every_ms": SCRAPE_EVERY.as_millis() as u64,
        "scrapes": scrapes,
        "blocks": monitored.len(),
        "wake_p99_us": { "without": wake0, "with": wake1, "of": "median over blocks" },
        "cycle_p99_us": { "without": cyc0, "with": cyc1, "of": "median over blocks" },
        "ratio_wake_p99": super::stats::ratio(wake1, wake0),
        "ratio_cycle_p99": super::stats::ratio(cyc1, cyc0),
        "worst_block": {
            "wake_p99_us": { "without": g(full_agg, "wake", "p99_us"), "with": g(monitored_agg, "wake", "p99_us") },
            "cycle_p99_us": { "without": g(full_agg, "compute", "p99_us"), "with": g(monitored_agg, "compute", "p99_us") },
        },
        "full_monitored": monitored_agg,
    })
}

/// The comparison's lines for the terminal.
pub(super) fn lines(c: &Value) -> Vec<String> {
    let f = |v: &Value| v.as_f64().map_or("-".into(), |x| format!("{x:.3}"));
    vec![
        String::new(),
        format!(
            "with --monitor scraped every {} ms ({} scrapes, {} failed) vs without, median \
             over blocks: wake p99 {} → {} µs (ratio {}), cycle p99 {} → {} µs (ratio {})",
            c["scrape_every_ms"],
            c["scrapes"]["ok"],
            c["scrapes"]["failed"],
            f(&c["wake_p99_us"]["without"]),
            f(&c["wake_p99_us"]["with"]),
            f(&c["ratio_wake_p99"]),
            f(&c["cycle_p99_us"]["without"]),
            f(&c["cycle_p99_us"]["with"]),
            f(&c["ratio_cycle_p99"]),
        ),
    ]
}
