//! `resync bench jitter`: wake-up latency, compute time and period jitter of the executor of
//! `resync run`, driving an empty cycle and the full paper cycle against `op5650-emu`,
//! optionally beside cyclictest (see the [module overview](super)). The rows run interleaved
//! in blocks (`--block-s`), their order rotating from block to block, and the host's steal time
//! (`/proc/stat`) is read around every run: a hiccup of the hypervisor lands on every row
//! alike and shows as steal in its block.

use super::cyclictest::{run_cyclictest, CyclicTotal};
use super::load::Load;
use super::machine::{cpu_times, loadavg, machine, other_cpu, CpuTimes, Steal};
use super::plot::{bin_hdr, bin_us_buckets, plot_panels, Curve, Panel};
use super::sil::{paper_at, run_sil_probed, SilRun};
use super::stats::{header_row, hist_of, new_hist, ratio, Percentiles};
use super::JitterArgs;
use anyhow::Context;
use controller::executor::{self, Cycle, CycleControl, Executor, ExecutorConfig};
use controller::rtsys::{self, RtReport};
use controller::time::{MonotonicClock, Tick};
use hdrhistogram::Histogram;
use serde::Serialize;
use serde_json::json;

/// What one executor run with the empty cycle measured.
struct EmptyRun {
    rt: RtReport,
    wake: Histogram<u64>,
    compute: Histogram<u64>,
    jitter: Histogram<u64>,
    overruns: u64,
    max_skipped: u64,
    bursts: Bursts,
    spin_us: f64,
}

/// Catch-up bursts: cycles that started less than half a period after the previous one. After
/// a late start the next on-time start is naturally closer than a period (one such interval);
/// a burst — the loop running missed deadlines back to back — is two or more in a row.
#[derive(Clone, Copy, Debug, Serialize)]
struct Bursts {
    short_intervals: u64,
    longest_run_of_short: u64,
    min_interval_us: f64,
    max_interval_us: f64,
}

impl Bursts {
    /// The bursts of two runs (one block's and the blocks' before), taken apart: a run of
    /// short intervals does not continue across two runs.
    fn merge(self, o: Bursts) -> Bursts {
        Bursts {
            short_intervals: self.short_intervals + o.short_intervals,
            longest_run_of_short: self.longest_run_of_short.max(o.longest_run_of_short),
            min_interval_us: self.min_interval_us.min(o.min_interval_us),
            max_interval_us: self.max_interval_us.max(o.max_interval_us),
        }
    }

    fn of(intervals: &[u64], period_ns: u64) -> Bursts {
        let (mut short, mut run, mut longest) = (0, 0, 0);
        for &d in intervals {
            if d < period_ns / 2 {
                short += 1;
                run += 1;
                longest = longest.max(run);
            } else {
                run = 0;
            }
        }
        Bursts {
            short_intervals: short,
            longest_run_of_short: longest,
            min_interval_us: intervals.iter().copied().min().unwrap_or(0) as f64 / 1e3,
            max_interval_us: intervals.iter().copied().max().unwrap_or(0) as f64 / 1e3,
        }
    }
}

fn exec_config(a: &JitterArgs) -> ExecutorConfig {
    ExecutorConfig {
        period_us: a.period_us,
        spin_us: a.spin_us,
        priority: a.priority,
        cpu: Some(a.cpu),
        ..ExecutorConfig::default()
    }
}

/// The empty cycle: the executor exactly as `resync run` builds it, a trivial cycle that only
/// counts. A warm-up run of 0.2 s (at most 1000 cycles) on the same thread comes first and is
/// discarded.
fn run_empty(a: &JitterArgs, cycles: u64) -> anyhow::Result<EmptyRun> {
    let cfg = exec_config(a);
    let timing = cfg.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    let period = timing.period.0;
    let warm = (200_000_000 / period).clamp(10, 1000);
    let h = executor::spawn_rt("resync-bench-rt", cfg.rt_request(), move |rt| {
        let timing = timing.for_rt(&rt);
        // SIGINT/SIGTERM end the measured loops early; what was measured is written.
        let stop = rtsys::shutdown_flag();
        let mut ex = Executor::with_timing(timing, MonotonicClock);
        let mut n = 0u64;
        let mut warm_cycle = |_: &Tick| {
            n += 1;
            if n >= warm {
                CycleControl::Stop
            } else {
                CycleControl::Continue
            }
        };
        ex.run_periodic(&mut warm_cycle, stop);
        let mut ex = Executor::with_timing(timing, MonotonicClock);
        let (mut n, mut max_skipped, mut prev) = (0u64, 0u64, 0u64);
        // Pre-sized: pushing never allocates inside the loop.
        let mut starts: Vec<u64> = Vec::with_capacity(cycles as usize + 1);
        let mut cycle = |t: &Tick| {
            n += 1;
            max_skipped = max_skipped.max(t.skipped);
            if prev != 0 && starts.len() < starts.capacity() {
                starts.push(t.woke.0.saturating_sub(prev));
            }
            prev = t.woke.0;
            if n >= cycles {
                CycleControl::Stop
            } else {
                CycleControl::Continue
            }
        };
        ex.run_periodic(&mut cycle as &mut dyn Cycle, stop);
        let s = ex.stats().clone();
        (rt, s, max_skipped, starts, timing.spin)
    })?;
    let (rt, s, max_skipped, starts, spin) = h
        .join()
        .map_err(|_| anyhow::anyhow!("the RT thread panicked"))?;
    Ok(EmptyRun {
        rt,
        wake: s.wake_histogram().clone(),
        compute: s.compute_histogram().clone(),
        jitter: s.jitter_histogram().clone(),
        overruns: s.overruns(),
        max_skipped,
        bursts: Bursts::of(&starts, period),
        spin_us: spin.as_us_f64(),
    })
}

/// One measurement of `resync bench jitter`; each block runs one of each asked for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Row {
    /// The executor with the empty cycle.
    Empty,
    /// The full paper cycle against `op5650-emu`.
    Full,
    /// Debian's cyclictest with the same period, priority and core.
    Cyclictest,
    /// The full cycle with a live monitor scraped (`--vs-monitor`, `super::monitored`).
    Monitored,
}

impl Row {
    /// The row's key in `jitter.json`'s `per_block`.
    fn key(self) -> &'static str {
        match self {
            Row::Empty => "empty",
            Row::Full => "full",
            Row::Cyclictest => "cyclictest",
            Row::Monitored => "full_monitored",
        }
    }
}

/// The rows of block `block` in the order they run: `rows` rotated by the block's index, so
/// none always follows the same one (as `bench rtt` interleaves its rows).
fn block_order(block: u64, rows: &[Row]) -> Vec<Row> {
    let n = rows.len().max(1);
    (0..rows.len())
        .map(|j| rows[(block as usize + j) % n])
        .collect()
}

/// The blocks of a bench of `cycles` cycles of `period_us` in blocks of about `block_s`:
/// (blocks, cycles per block), every block at least 10 cycles.
fn blocks_of(cycles: u64, period_us: u32, block_s: f64) -> (u64, u64) {
    let per = ((block_s * 1e6 / f64::from(period_us)).round() as u64).max(10);
    let blocks = cycles.div_ceil(per).max(1);
    (blocks, cycles.div_ceil(blocks).max(10))
}

/// The machine's and the measured core's `/proc/stat` counters at one moment.
#[derive(Clone, Copy)]
struct StealMark {
    all: Option<CpuTimes>,
    core: Option<CpuTimes>,
}

impl StealMark {
    fn now(cpu: usize) -> StealMark {
        StealMark {
            all: cpu_times("cpu"),
            core: cpu_times(&format!("cpu{cpu}")),
        }
    }

    /// The steal since `self`: the machine's (`steal`) and the measured core's (`steal_cpu`).
    fn since(&self, now: &StealMark) -> serde_json::Value {
        let d =
            |a: Option<CpuTimes>, b: Option<CpuTimes>| a.zip(b).map(|(a, b)| Steal::between(a, b));
        json!({ "steal": d(self.all, now.all), "steal_cpu": d(self.core, now.core) })
    }
}

/// The empty cycle's runs of every block, added up.
struct EmptyTotal {
    /// The first block's real-time report.
    rt: Option<RtReport>,
    wake: Histogram<u64>,
    compute: Histogram<u64>,
    jitter: Histogram<u64>,
    overruns: u64,
    max_skipped: u64,
    bursts: Option<Bursts>,
    spin_us: f64,
}

impl EmptyTotal {
    fn new() -> EmptyTotal {
        EmptyTotal {
            rt: None,
            wake: new_hist(),
            compute: new_hist(),
            jitter: new_hist(),
            overruns: 0,
            max_skipped: 0,
            bursts: None,
            spin_us: 0.0,
        }
    }

    /// Adds one block's run; returns its wake-up latency.
    fn add(&mut self, r: EmptyRun) -> anyhow::Result<Percentiles> {
        self.wake.add(&r.wake)?;
        self.compute.add(&r.compute)?;
        self.jitter.add(&r.jitter)?;
        self.overruns += r.overruns;
        self.max_skipped = self.max_skipped.max(r.max_skipped);
        self.bursts = Some(self.bursts.map_or(r.bursts, |b| b.merge(r.bursts)));
        self.spin_us = r.spin_us;
        self.rt.get_or_insert(r.rt);
        Ok(Percentiles::of_hdr(&r.wake))
    }
}

/// The latency figures of one block's run of a row, for `per_block`.
fn block_figures(p: &Percentiles) -> serde_json::Value {
    json!({ "p99_us": p.p99_us, "p999_us": p.p999_us, "max_us": p.max_us, "samples": p.samples })
}

/// One full-cycle run's wake-up latency, from its summary's timing.
fn full_wake(f: &SilRun) -> Percentiles {
    let t = f.summary.timing.clone().unwrap_or_default();
    let g = |k: &str| t.get(k).and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
    Percentiles {
        p50_us: g("wake_p50_us"),
        p99_us: g("wake_p99_us"),
        p999_us: g("wake_p999_us"),
        max_us: g("wake_max_us"),
        samples: t.get("cycles").and_then(|v| v.as_u64()).unwrap_or(0),
    }
}

/// `resync bench jitter`.
pub fn jitter(a: &JitterArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.duration.is_finite() && a.duration > 0.0,
        "--duration must be positive"
    );
    anyhow::ensure!(
        a.block_s.is_finite() && a.block_s > 0.0,
        "--block-s must be positive"
    );
    anyhow::ensure!(a.period_us > 0, "--period-us must be positive");
    rtsys::install_shutdown_signals()?;
    std::fs::create_dir_all(&a.out)?;
    let cycles = ((a.duration * 1e6 / f64::from(a.period_us)).round() as u64).max(10);
    let (blocks, per_block) = blocks_of(cycles, a.period_us, a.block_s);
    let load_before = loadavg();
    let load = if a.load {
        let cpus = a.load_cpus.clone().unwrap_or_else(|| {
            let n = std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(2);
            (0..n).filter(|&c| c != a.cpu).collect()
        });
        eprintln!("load: busy loops on CPU {cpus:?}");
        Some(Load::start(&cpus)?)
    } else {
        None
    };
    let load_cpus = load.as_ref().map(|l| l.cpus.clone());

    let mut rows = vec![Row::Empty];
    if !a.no_full {
        rows.push(Row::Full);
    }
    if a.vs_cyclictest {
        rows.push(Row::Cyclictest);
    }
    if a.vs_monitor {
        rows.push(Row::Monitored);
    }
    let bar = crate::progress::runs("bench jitter", blocks * rows.len() as u64);
    let note = |line: String| crate::progress::note(&bar, &line);
    note(format!(
        "{blocks} blocks × {} rows ({}) × {per_block} cycles of {} µs on CPU {} (FIFO {}), \
         interleaved; the full cycle's emulator on CPU {}",
        rows.len(),
        rows.iter().map(|r| r.key()).collect::<Vec<_>>().join(", "),
        a.period_us,
        a.cpu,
        a.priority,
        other_cpu(a.cpu)
    ));
    let rate = 1e6 / f64::from(a.period_us);
    let full_scenario =
        paper_at(rate, per_block as f64 / rate).context("the full cycle's scenario")?;

    let stop = rtsys::shutdown_flag();
    let mut empty = EmptyTotal::new();
    let mut full: Vec<SilRun> = Vec::new();
    let (mut monitored, mut scrapes) = (Vec::new(), super::monitored::Scrapes::default());
    let mut cyclic = CyclicTotal::default();
    let mut cyclic_err: Option<String> = None;
    let mut per_block_json = Vec::new();
    let start = StealMark::now(a.cpu);
    'blocks: for i in 0..blocks {
        let order = block_order(i, &rows);
        let block_start = StealMark::now(a.cpu);
        let mut entry = serde_json::Map::new();
        entry.insert("block".into(), json!(i + 1));
        entry.insert(
            "order".into(),
            json!(order.iter().map(|r| r.key()).collect::<Vec<_>>()),
        );
        let mut line = Vec::new();
        for row in order {
            if stop.load(std::sync::atomic::Ordering::SeqCst) {
                break 'blocks;
            }
            if row == Row::Cyclictest && cyclic_err.is_some() {
                crate::progress::runs_done(&bar);
                continue;
            }
            crate::progress::runs_step(&bar, &format!("block {}/{blocks}: {}", i + 1, row.key()));
            let before = StealMark::now(a.cpu);
            let figures = match row {
                Row::Empty => {
                    let first = empty.rt.is_none();
                    let p = empty.add(run_empty(a, per_block)?)?;
                    if first {
                        if let Some(rt) = &empty.rt {
                            note(format!("real-time: {rt}"));
                        }
                    }
                    Some(p)
                }
                Row::Full => {
                    let run = run_sil_probed(
                        &full_scenario,
                        |c| c.mode = op5650_emu::EmuMode::Realtime,
                        exec_config(a),
                        other_cpu(a.cpu),
                        &a.out.join("full-cycle"),
                        true,
                        None,
                        None,
                    )?;
                    let p = full_wake(&run);
                    full.push(run);
                    Some(p)
                }
                Row::Monitored => {
                    let out = a.out.join("full-monitored");
                    let cpu = other_cpu(a.cpu);
                    let (run, n) =
                        super::monitored::run(&full_scenario, exec_config(a), cpu, &out)?;
                    (scrapes.ok, scrapes.failed) = (scrapes.ok + n.ok, scrapes.failed + n.failed);
                    scrapes.bytes += n.bytes;
                    let p = full_wake(&run);
                    monitored.push(run);
                    Some(p)
                }
                Row::Cyclictest => match run_cyclictest(a, per_block, &a.out) {
                    Ok(r) => {
                        cyclic.add(&r);
                        Some(r.stats)
                    }
                    Err(e) => {
                        note(format!("cyclictest could not run: {e}"));
                        cyclic_err = Some(e);
                        None
                    }
                },
            };
            let mut v = figures.as_ref().map_or(json!({}), block_figures);
            if let (Some(o), serde_json::Value::Object(st)) =
                (v.as_object_mut(), before.since(&StealMark::now(a.cpu)))
            {
                o.extend(st);
            }
            if let Some(p) = figures {
                line.push(format!(
                    "{} p99.9 {:.1} max {:.1}",
                    row.key(),
                    p.p999_us,
                    p.max_us
                ));
            }
            entry.insert(row.key().into(), v);
            crate::progress::runs_done(&bar);
        }
        let steal = block_start.since(&StealMark::now(a.cpu));
        let steal_txt = steal["steal"]["steal_ms"].as_f64().map_or(
            "steal unknown (no /proc/stat)".into(),
            |ms| {
                format!(
                    "steal {ms:.0} ms ({:.2} % of CPU time; CPU {}: {:.0} ms)",
                    100.0 * steal["steal"]["share"].as_f64().unwrap_or(0.0),
                    a.cpu,
                    steal["steal_cpu"]["steal_ms"].as_f64().unwrap_or(f64::NAN)
                )
            },
        );
        note(format!(
            "block {}/{blocks} (µs): {}; {steal_txt}",
            i + 1,
            line.join(", ")
        ));
        if let serde_json::Value::Object(st) = steal {
            entry.extend(st);
        }
        per_block_json.push(serde_json::Value::Object(entry));
    }
    crate::progress::finish(bar);
    let steal_total = start.since(&StealMark::now(a.cpu));
    drop(load);
    let load_after = loadavg();

    // Report.
    let wake = Percentiles::of_hdr(&empty.wake);
    let compute = Percentiles::of_hdr(&empty.compute);
    let jit = Percentiles::of_hdr(&empty.jitter);
    let bursts = empty.bursts.unwrap_or_else(|| Bursts::of(&[], 0));
    let full_json = (!full.is_empty()).then(|| full_json(&full, a.period_us));
    let full_starts: Vec<u64> = full.iter().flat_map(|f| f.starts.iter().copied()).collect();
    let mut lines = vec![header_row("wake-up latency (start − deadline)")];
    lines.push(wake.row("resync, empty cycle"));
    if let Some(j) = &full_json {
        let g = |k: &str| j["wake"][k].as_f64().unwrap_or(f64::NAN);
        lines.push(format!(
            "{:<34} {:>9.2} {:>9.2} {:>9.2} {:>9.1} {:>9}",
            "resync, full paper cycle",
            g("p50_us"),
            g("p99_us"),
            g("p999_us"),
            g("max_us"),
            j["wake"]["samples"].as_u64().unwrap_or(0)
        ));
    }
    let cyclic_json = (!cyclic.is_empty()).then(|| cyclic.stats());
    if let Some(c) = &cyclic_json {
        lines.push(c.row("cyclictest"));
    }
    let full_p99 = full_json
        .as_ref()
        .and_then(|j| j["wake"]["p99_us"].as_f64())
        .unwrap_or(f64::NAN);
    let ratio_p99 = cyclic_json.and_then(|c| ratio(wake.p99_us, c.p99_us));
    let ratio_p999 = cyclic_json.and_then(|c| ratio(wake.p999_us, c.p999_us));
    let ratio_p99_full = cyclic_json.and_then(|c| ratio(full_p99, c.p99_us));
    lines.push(String::new());
    lines.push(header_row("resync, empty cycle"));
    lines.push(compute.row("compute time"));
    lines.push(jit.row("period jitter"));
    lines.push(format!(
        "overruns {}, largest skip {}; start intervals {:.2} ..= {:.1} µs (period {} µs); \
         short (< period/2) {}, longest run of short {} (≥ 2 = a burst)",
        empty.overruns,
        empty.max_skipped,
        bursts.min_interval_us,
        bursts.max_interval_us,
        a.period_us,
        bursts.short_intervals,
        bursts.longest_run_of_short
    ));
    if let Some(j) = &full_json {
        lines.push(String::new());
        lines.push(format!(
            "full paper cycle: compute p99 {:.2} µs, max {:.1} µs; period jitter p99 {:.2} µs; \
             overruns {}; start intervals {:.2} ..= {:.1} µs; short {}, longest run of short {}",
            j["compute"]["p99_us"].as_f64().unwrap_or(f64::NAN),
            j["compute"]["max_us"].as_f64().unwrap_or(f64::NAN),
            j["jitter"]["p99_us"].as_f64().unwrap_or(f64::NAN),
            j["overruns"],
            j["bursts"]["min_interval_us"].as_f64().unwrap_or(f64::NAN),
            j["bursts"]["max_interval_us"].as_f64().unwrap_or(f64::NAN),
            j["bursts"]["short_intervals"],
            j["bursts"]["longest_run_of_short"],
        ));
    }
    if let Some(r) = ratio_p99 {
        lines.push(format!(
            "ratio resync/cyclictest: p99 {r:.3}, p99.9 {}, full-cycle p99 {}",
            ratio_p999.map_or("-".into(), |r| format!("{r:.3}")),
            ratio_p99_full.map_or("-".into(), |r| format!("{r:.3}")),
        ));
    }
    lines.push(steal_total["steal"]["steal_ms"].as_f64().map_or(
        "host steal time: unknown (no /proc/stat)".into(),
        |ms| {
            format!(
                "host steal time over the {} blocks: {ms:.0} ms ({:.2} % of CPU time; CPU \
                     {}: {:.0} ms); per block and row in jitter.json `per_block`",
                per_block_json.len(),
                100.0 * steal_total["steal"]["share"].as_f64().unwrap_or(0.0),
                a.cpu,
                steal_total["steal_cpu"]["steal_ms"]
                    .as_f64()
                    .unwrap_or(f64::NAN)
            )
        },
    ));
    let monitor_json = (!monitored.is_empty()).then(|| {
        let with = self::full_json(&monitored, a.period_us);
        let without = full_json.as_ref().unwrap_or(&serde_json::Value::Null);
        super::monitored::compare(&full, without, &monitored, &with, scrapes)
    });
    lines.extend(monitor_json.iter().flat_map(super::monitored::lines));
    for l in &lines {
        outln!("{l}")?;
    }

    let doc = json!({
        "period_us": a.period_us,
        "duration_s": a.duration,
        "cycles_requested": cycles,
        "block_s": a.block_s,
        "blocks": blocks,
        "blocks_run": per_block_json.len(),
        "cycles_per_block": per_block,
        "cpu": a.cpu,
        "priority": a.priority,
        "spin_us": empty.spin_us,
        "load_cpus": load_cpus,
        "loadavg_before": load_before,
        "loadavg_after": load_after,
        "machine": machine(),
        "rt": empty.rt,
        "resync": {
            "p50_us": wake.p50_us, "p99_us": wake.p99_us, "p999_us": wake.p999_us,
            "max_us": wake.max_us, "samples": wake.samples,
            "compute": compute,
            "jitter": jit,
            "overruns": empty.overruns,
            "max_skipped": empty.max_skipped,
            "bursts": bursts,
        },
        "resync_full": full_json,
        "monitor": monitor_json,
        "cyclictest": cyclic_json,
        "cyclictest_cmdline": (!cyclic.is_empty()).then(|| cyclic.cmdline.clone()),
        "cyclictest_error": cyclic_err,
        "ratio_p99": ratio_p99,
        "ratio_p999": ratio_p999,
        "ratio_p99_full": ratio_p99_full,
        "steal": steal_total["steal"],
        "steal_cpu": steal_total["steal_cpu"],
        "per_block": per_block_json,
    });
    let path = a.out.join("jitter.json");
    std::fs::write(&path, serde_json::to_string_pretty(&doc)? + "\n")?;
    let mut wake_curves = vec![Curve {
        label: format!("resync, empty cycle (p99 {:.2} µs)", wake.p99_us),
        bins: bin_hdr(&empty.wake),
    }];
    if let Some(c) = &cyclic_json {
        wake_curves.push(Curve {
            label: format!("cyclictest (p99 {:.0} µs)", c.p99_us),
            bins: bin_us_buckets(&cyclic.buckets()),
        });
    }
    let mut jitter_curves = vec![Curve {
        label: format!("resync, empty cycle (p99 {:.2} µs)", jit.p99_us),
        bins: bin_hdr(&empty.jitter),
    }];
    if !full.is_empty() {
        let h = hist_of(&interval_errors(&full_starts, a.period_us));
        jitter_curves.push(Curve {
            label: format!(
                "resync, full paper cycle (p99 {:.2} µs)",
                Percentiles::of_hdr(&h).p99_us
            ),
            bins: bin_hdr(&h),
        });
    }
    let png = a.out.join("jitter.png");
    let load_txt = load_cpus
        .as_ref()
        .map_or(", no added load".to_string(), |c| {
            format!(", load on CPU {c:?}")
        });
    plot_panels(
        &png,
        &[
            Panel {
                title: format!(
                    "wake-up latency (start − deadline), {} µs period, CPU {}, FIFO {}{load_txt}",
                    a.period_us, a.cpu, a.priority
                ),
                x_label: "latency [µs]",
                curves: wake_curves,
            },
            Panel {
                title: "period jitter |start interval − n·period|".into(),
                x_label: "jitter [µs]",
                curves: jitter_curves,
            },
        ],
    )
    .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    eprintln!("wrote {} and {}", path.display(), png.display());
    Ok(())
}

/// |interval − n·period| for start intervals (n = the whole number of periods nearest).
fn interval_errors(starts: &[u64], period_us: u32) -> Vec<u64> {
    let p = u64::from(period_us) * 1000;
    starts
        .iter()
        .map(|&d| {
            let n = ((d + p / 2) / p).max(1);
            d.abs_diff(n * p)
        })
        .collect()
}

/// The full cycle's runs of every block: wake-up latency as the worst block's percentiles (a
/// block is a separate firmware run whose summary holds percentiles, not its histogram), the
/// maximum and the samples over every block; period jitter and bursts from every block's start
/// times; compute as the worst block's; counters summed; the emulator and link of the last.
fn full_json(runs: &[SilRun], period_us: u32) -> serde_json::Value {
    let timing: Vec<serde_json::Value> = runs
        .iter()
        .map(|f| f.summary.timing.clone().unwrap_or_default())
        .collect();
    let worst = |k: &str| {
        timing
            .iter()
            .filter_map(|t| t.get(k).and_then(|v| v.as_f64()))
            .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))))
    };
    let sum = |k: &str| {
        timing
            .iter()
            .filter_map(|t| t.get(k).and_then(|v| v.as_u64()))
            .sum::<u64>()
    };
    let errors: Vec<u64> = runs
        .iter()
        .flat_map(|f| interval_errors(&f.starts, period_us))
        .collect();
    let jit = Percentiles::of_hdr(&hist_of(&errors));
    let bursts = runs
        .iter()
        .map(|f| Bursts::of(&f.starts, u64::from(period_us) * 1000))
        .reduce(Bursts::merge);
    let last = runs.last();
    json!({
        "blocks": runs.len(),
        "wake": {
            "p50_us": worst("wake_p50_us"), "p99_us": worst("wake_p99_us"),
            "p999_us": worst("wake_p999_us"), "max_us": worst("wake_max_us"),
            "samples": sum("cycles"),
            "of": "the worst block's percentiles; max and samples over every block",
        },
        "compute": { "p99_us": worst("cycle_p99_us"), "max_us": worst("cycle_max_us") },
        "jitter": jit,
        "executor_jitter_p99_us": worst("jitter_p99_us"),
        "overruns": sum("overruns"),
        "bursts": bursts,
        "law_steps": runs.iter().map(|f| f.summary.steps).sum::<u64>(),
        "diverged": runs.iter().any(|f| f.summary.diverged),
        "emulator": last.map(|f| f.emu.clone()),
        "link": last.and_then(|f| f.summary.link.as_ref()).map(|l| l["cycles"].clone()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interval_errors_fold_skips() {
        let e = interval_errors(&[1_000_100, 999_000, 2_000_050], 1000);
        assert_eq!(e, vec![100, 1000, 50]);
    }

    #[test]
    fn the_rows_rotate_from_block_to_block() {
        use Row::*;
        let rows = [Empty, Full, Cyclictest];
        assert_eq!(block_order(0, &rows), vec![Empty, Full, Cyclictest]);
        assert_eq!(block_order(1, &rows), vec![Full, Cyclictest, Empty]);
        assert_eq!(block_order(2, &rows), vec![Cyclictest, Empty, Full]);
        assert_eq!(block_order(3, &rows), block_order(0, &rows));
        // Every block runs every row once.
        for b in 0..6 {
            let mut o = block_order(b, &[Empty, Cyclictest]);
            assert_eq!(o.len(), 2);
            o.dedup();
            assert_eq!(o.len(), 2);
        }
        assert_eq!(block_order(5, &[Empty]), vec![Empty]);
    }

    #[test]
    fn a_run_splits_into_blocks_of_about_block_s() {
        // 30 s at 1 kHz in 2 s blocks: 15 blocks of 2000 cycles.
        assert_eq!(blocks_of(30_000, 1000, 2.0), (15, 2000));
        // Shorter than one block: one block of the whole run.
        assert_eq!(blocks_of(200, 1000, 2.0), (1, 200));
        // Not a whole number of blocks: every block a little longer, none left over.
        let (b, per) = blocks_of(25_000, 1000, 2.0);
        assert_eq!(b, 13);
        assert!(b * per >= 25_000 && (b - 1) * per < 25_000);
    }

    #[test]
    fn bursts_of_two_runs_add_up() {
        let a = Bursts::of(&[1000, 100, 100, 1000], 1000);
        let b = Bursts::of(&[100, 900, 2000], 1000);
        let m = a.merge(b);
        assert_eq!((m.short_intervals, m.longest_run_of_short), (3, 2));
        assert_eq!((m.min_interval_us, m.max_interval_us), (0.1, 2.0));
    }
}
