//! `resync bench jitter`: wake-up latency, compute time and period jitter of the executor of
//! `resync run`, driving an empty cycle and the full paper cycle against `op5650-emu`,
//! optionally beside cyclictest (see the [module overview](super)).

use super::cyclictest::run_cyclictest;
use super::load::Load;
use super::machine::{loadavg, machine, other_cpu};
use super::plot::{bin_hdr, bin_us_buckets, plot_panels, Curve, Panel};
use super::sil::{paper_at, run_sil_probed, SilRun};
use super::stats::{header_row, hist_of, ratio, Percentiles};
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
    compute: Percentiles,
    jitter: Percentiles,
    jitter_hist: Histogram<u64>,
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
        compute: Percentiles::of_hdr(s.compute_histogram()),
        jitter: Percentiles::of_hdr(s.jitter_histogram()),
        jitter_hist: s.jitter_histogram().clone(),
        overruns: s.overruns(),
        max_skipped,
        bursts: Bursts::of(&starts, period),
        spin_us: spin.as_us_f64(),
    })
}

/// `resync bench jitter`.
pub fn jitter(a: &JitterArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.duration.is_finite() && a.duration > 0.0,
        "--duration must be positive"
    );
    anyhow::ensure!(a.period_us > 0, "--period-us must be positive");
    rtsys::install_shutdown_signals()?;
    std::fs::create_dir_all(&a.out)?;
    let cycles = ((a.duration * 1e6 / f64::from(a.period_us)).round() as u64).max(10);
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

    let bar = crate::progress::runs(
        "bench jitter",
        1 + u64::from(!a.no_full) + u64::from(a.vs_cyclictest),
    );
    let note = |line: String| crate::progress::note(&bar, &line);
    note(format!(
        "empty cycle: {cycles} cycles of {} µs on CPU {}",
        a.period_us, a.cpu
    ));
    crate::progress::runs_step(&bar, "empty cycle");
    let empty = run_empty(a, cycles)?;
    crate::progress::runs_done(&bar);
    note(format!("real-time: {}", empty.rt));
    let wake = Percentiles::of_hdr(&empty.wake);

    let full = if a.no_full {
        None
    } else {
        note(format!(
            "full paper cycle: firmware ⇄ op5650-emu (realtime, CPU {})",
            other_cpu(a.cpu)
        ));
        crate::progress::runs_step(&bar, "full paper cycle");
        let rate = 1e6 / f64::from(a.period_us);
        let s = paper_at(rate, cycles as f64 / rate).context("the full cycle's scenario")?;
        let run = run_sil_probed(
            &s,
            |c| c.mode = op5650_emu::EmuMode::Realtime,
            exec_config(a),
            other_cpu(a.cpu),
            &a.out.join("full-cycle"),
            true,
            None,
        )?;
        crate::progress::runs_done(&bar);
        Some(run)
    };

    let cyclic = if a.vs_cyclictest {
        note(format!(
            "cyclictest: {cycles} loops of {} µs on CPU {}",
            a.period_us, a.cpu
        ));
        crate::progress::runs_step(&bar, "cyclictest");
        let c = run_cyclictest(a, cycles, &a.out);
        crate::progress::runs_done(&bar);
        Some(c)
    } else {
        None
    };
    crate::progress::finish(bar);
    drop(load);
    let load_after = loadavg();

    // Report.
    let full_json = full.as_ref().map(|f| full_json(f, a.period_us));
    let mut lines = vec![header_row("wake-up latency (start − deadline)")];
    lines.push(wake.row("resync, empty cycle"));
    if let Some(f) = &full {
        if let Some(t) = &f.summary.timing {
            let g = |k: &str| t.get(k).and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
            lines.push(format!(
                "{:<34} {:>9.2} {:>9.2} {:>9.2} {:>9.1} {:>9}",
                "resync, full paper cycle",
                g("wake_p50_us"),
                g("wake_p99_us"),
                g("wake_p999_us"),
                g("wake_max_us"),
                t.get("cycles").and_then(|v| v.as_u64()).unwrap_or(0)
            ));
        }
    }
    let (cyclic_json, cyclic_err) = match &cyclic {
        Some(Ok(c)) => {
            lines.push(c.stats.row("cyclictest"));
            (Some(c.stats), None)
        }
        Some(Err(e)) => {
            eprintln!("cyclictest could not run: {e}");
            (None, Some(e.clone()))
        }
        None => (None, None),
    };
    let full_p99 = full_json
        .as_ref()
        .and_then(|j| j["wake"]["p99_us"].as_f64())
        .unwrap_or(f64::NAN);
    let ratio_p99 = cyclic_json.and_then(|c| ratio(wake.p99_us, c.p99_us));
    let ratio_p999 = cyclic_json.and_then(|c| ratio(wake.p999_us, c.p999_us));
    let ratio_p99_full = cyclic_json.and_then(|c| ratio(full_p99, c.p99_us));
    lines.push(String::new());
    lines.push(header_row("resync, empty cycle"));
    lines.push(empty.compute.row("compute time"));
    lines.push(empty.jitter.row("period jitter"));
    let b = &empty.bursts;
    lines.push(format!(
        "overruns {}, largest skip {}; start intervals {:.2} ..= {:.1} µs (period {} µs); \
         short (< period/2) {}, longest run of short {} (≥ 2 = a burst)",
        empty.overruns,
        empty.max_skipped,
        b.min_interval_us,
        b.max_interval_us,
        a.period_us,
        b.short_intervals,
        b.longest_run_of_short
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
    for l in &lines {
        outln!("{l}")?;
    }

    let doc = json!({
        "period_us": a.period_us,
        "duration_s": a.duration,
        "cycles_requested": cycles,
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
            "compute": empty.compute,
            "jitter": empty.jitter,
            "overruns": empty.overruns,
            "max_skipped": empty.max_skipped,
            "bursts": empty.bursts,
        },
        "resync_full": full_json,
        "cyclictest": cyclic_json,
        "cyclictest_cmdline": cyclic.as_ref().and_then(|c| c.as_ref().ok()).map(|c| c.cmdline.clone()),
        "cyclictest_error": cyclic_err,
        "ratio_p99": ratio_p99,
        "ratio_p999": ratio_p999,
        "ratio_p99_full": ratio_p99_full,
    });
    let path = a.out.join("jitter.json");
    std::fs::write(&path, serde_json::to_string_pretty(&doc)? + "\n")?;
    let ct = cyclic.as_ref().and_then(|c| c.as_ref().ok());
    let mut wake_curves = vec![Curve {
        label: format!("resync, empty cycle (p99 {:.2} µs)", wake.p99_us),
        bins: bin_hdr(&empty.wake),
    }];
    if let Some(c) = ct {
        wake_curves.push(Curve {
            label: format!("cyclictest (p99 {:.0} µs)", c.stats.p99_us),
            bins: bin_us_buckets(&c.buckets),
        });
    }
    let mut jitter_curves = vec![Curve {
        label: format!("resync, empty cycle (p99 {:.2} µs)", empty.jitter.p99_us),
        bins: bin_hdr(&empty.jitter_hist),
    }];
    if let Some(f) = &full {
        let h = hist_of(&interval_errors(&f.starts, a.period_us));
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

fn full_json(f: &SilRun, period_us: u32) -> serde_json::Value {
    let t = f.summary.timing.clone().unwrap_or_default();
    let g = |k: &str| t.get(k).cloned().unwrap_or(serde_json::Value::Null);
    let jit = Percentiles::of_hdr(&hist_of(&interval_errors(&f.starts, period_us)));
    let bursts = Bursts::of(&f.starts, u64::from(period_us) * 1000);
    json!({
        "wake": {
            "p50_us": g("wake_p50_us"), "p99_us": g("wake_p99_us"),
            "p999_us": g("wake_p999_us"), "max_us": g("wake_max_us"), "samples": g("cycles"),
        },
        "compute": { "p99_us": g("cycle_p99_us"), "max_us": g("cycle_max_us") },
        "jitter": jit,
        "executor_jitter_p99_us": g("jitter_p99_us"),
        "overruns": g("overruns"),
        "bursts": bursts,
        "law_steps": f.summary.steps,
        "diverged": f.summary.diverged,
        "emulator": f.emu,
        "link": f.summary.link.as_ref().map(|l| l["cycles"].clone()),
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
}
