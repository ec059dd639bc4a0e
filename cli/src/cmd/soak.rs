//! `resync soak`: `resync sil` for a long time (an hour by default), in this process, with a
//! sampler thread that reads this process's resident set (`VmRSS` of `/proc/self/status`)
//! every `--sample-s`. Reports deadline misses (the executor's overruns and the emulator's),
//! the watchdog's transitions, RSS at start-up, after it (`--startup-s`) and at the end, and
//! the link counters; writes `soak.json` next to the run's usual files. Not part of CI.
use crate::cmd::hil::{run_sil_inner, SilMode};
use crate::cmd::sim::ScenarioArgs;
use crate::exit::Status;
use anyhow::Context;
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(clap::Args, Clone, Debug)]
pub struct SoakArgs {
    /// The scenario; its `--duration S` is the soak's length (default one hour); `--attack`
    /// defaults to `none` here (Table 1's exponential attack grows without bound).
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    #[arg(long, value_enum, default_value = "realtime")]
    pub mode: SilMode,
    /// Link faults on the controller's link (the `resync sil --faults` spec).
    #[arg(long)]
    pub faults: Option<hil_bridge::fault::FaultSpec>,
    /// RSS sampling interval, s.
    #[arg(long, default_value_t = 10.0)]
    pub sample_s: f64,
    /// The reference RSS is taken this long after the run starts (start-up done), s.
    #[arg(long, default_value_t = 30.0)]
    pub startup_s: f64,
    #[arg(long)]
    pub require_rt: bool,
    #[command(flatten)]
    pub monitor: crate::monitor::MonitorArgs,
}

/// Default soak length, s.
pub const DEFAULT_DURATION_S: f64 = 3600.0;

/// Resident set size of this process, kB (`VmRSS`), if readable.
pub fn rss_kb() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    s.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// What `soak.json` holds.
#[derive(Debug, Serialize)]
pub struct SoakReport {
    pub duration_s: f64,
    pub wall_s: f64,
    pub mode: String,
    pub faults: Option<String>,
    /// Before the run (process start-up only).
    pub rss_before_kb: Option<u64>,
    /// `startup_s` into the run: the reference.
    pub rss_start_kb: Option<u64>,
    /// The last sample taken while the run was still going.
    pub rss_end_kb: Option<u64>,
    /// After the run returned (its threads gone).
    pub rss_after_kb: Option<u64>,
    pub rss_max_kb: Option<u64>,
    /// `rss_end − rss_start`, kB.
    pub rss_growth_kb: Option<i64>,
    /// (s since start, kB).
    pub rss_samples: Vec<(f64, u64)>,
    /// Executor overruns (deadlines missed or skipped).
    pub deadline_misses: u64,
    pub cycles: u64,
    pub emulator_overruns: Option<u64>,
    pub emulator_slips: Option<u64>,
    pub watchdog_transitions: usize,
    pub watchdog: Option<serde_json::Value>,
    pub timing: Option<serde_json::Value>,
    pub link: Option<serde_json::Value>,
    pub steps: u64,
    /// The plant time covered, s (less than `duration_s` when interrupted or diverged).
    pub covered_s: f64,
    /// SIGINT/SIGTERM ended the soak early.
    pub interrupted: bool,
    pub diverged: bool,
    pub freq_dev_max_hz: f64,
    pub vod_min_v: f64,
    pub vod_max_v: f64,
}

/// `resync soak`.
pub fn run(a: &SoakArgs) -> anyhow::Result<Status> {
    let mut args = a.scenario.clone();
    let duration = args.duration.unwrap_or(DEFAULT_DURATION_S);
    args.duration = Some(duration);
    // Table 1's exponential attack is defined for the paper's 20 s and grows without bound
    // (μ_f ≈ 5e97 rad/s² after 900 s, the setpoints pinned at their bands): a soak runs
    // without an attack unless one is asked for.
    args.attack = Some(args.attack.unwrap_or(plant_model::attack::Preset::None));
    let s = args.load()?;
    let out = args.out.clone();
    let monitor = crate::monitor::start_for(&a.monitor, &s, 0, s.maps()?.n_dg())?;
    crate::report::prepare_out_dir(&out)?;
    controller::rtsys::install_shutdown_signals()?;
    let rss_before = rss_kb();
    let samples: Arc<Mutex<Vec<(f64, u64)>>> = Arc::new(Mutex::new(Vec::with_capacity(4096)));
    let done = Arc::new(AtomicBool::new(false));
    let t0 = Instant::now();
    let sampler = {
        let samples = samples.clone();
        let done = done.clone();
        let every = Duration::from_secs_f64(a.sample_s.clamp(0.1, 3600.0));
        std::thread::Builder::new()
            .name("resync-soak-rss".into())
            .spawn(move || {
                let mut next = Instant::now();
                while !done.load(Ordering::Relaxed) {
                    if Instant::now() >= next {
                        if let Some(kb) = rss_kb() {
                            if let Ok(mut v) = samples.lock() {
                                v.push((t0.elapsed().as_secs_f64(), kb));
                            }
                        }
                        next += every;
                    }
                    std::thread::sleep(Duration::from_millis(100));
                }
            })?
    };
    eprintln!(
        "soak: {duration} s of `resync sil --mode {:?}`{}; RSS sampled every {} s",
        a.mode,
        a.faults.map(|_| " with faults").unwrap_or_default(),
        a.sample_s
    );
    let result = run_sil_inner(
        &s,
        a.mode,
        &out,
        a.require_rt,
        a.faults,
        plant_model::actuation::ActuationFaults::default(),
        Some("soak"),
        monitor.as_ref().map(crate::monitor::Monitor::feed),
    );
    let rss_after = rss_kb();
    done.store(true, Ordering::Relaxed);
    let _ = sampler.join();
    let wall = t0.elapsed().as_secs_f64();
    let r = result?;
    let samples = samples.lock().map(|v| v.clone()).unwrap_or_default();
    let rss_start = samples
        .iter()
        .find(|(t, _)| *t >= a.startup_s)
        .or(samples.last())
        .map(|s| s.1);
    let rss_end = samples.last().map(|s| s.1);
    let sm = &r.summary;
    let timing = sm.timing.clone();
    let get = |v: &Option<serde_json::Value>, path: &[&str]| {
        let mut x = v.as_ref()?;
        for p in path {
            x = x.get(p)?;
        }
        x.as_u64()
    };
    let report = SoakReport {
        duration_s: duration,
        wall_s: wall,
        mode: format!("{:?}", a.mode).to_lowercase(),
        faults: a.faults.map(|f| format!("{f:?}")),
        rss_before_kb: rss_before,
        rss_start_kb: rss_start,
        rss_end_kb: rss_end,
        rss_after_kb: rss_after,
        rss_max_kb: samples.iter().map(|s| s.1).max(),
        rss_growth_kb: rss_start.zip(rss_end).map(|(a, b)| b as i64 - a as i64),
        deadline_misses: get(&timing, &["overruns"]).unwrap_or(0),
        cycles: get(&timing, &["cycles"]).unwrap_or(0),
        emulator_overruns: get(&sm.link, &["emulator", "overruns"]),
        emulator_slips: get(&sm.link, &["emulator", "slips"]),
        watchdog_transitions: sm
            .watchdog
            .as_ref()
            .and_then(|w| w.get("transitions"))
            .and_then(|t| t.as_array())
            .map(|t| t.len())
            .unwrap_or(0),
        watchdog: sm.watchdog.clone(),
        timing,
        link: sm.link.clone(),
        steps: sm.steps,
        covered_s: sm.covered_s,
        interrupted: sm.interrupted,
        diverged: sm.diverged,
        freq_dev_max_hz: sm.freq_dev_max_hz,
        vod_min_v: sm.vod_min_v,
        vod_max_v: sm.vod_max_v,
        rss_samples: samples,
    };
    let path = out.join("soak.json");
    std::fs::write(&path, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    crate::report::print_warnings(sm);
    outln!(
        "soak: {:.0} s ({:.0} s wall), {} steps, deadline misses {} of {} cycles, watchdog \
         transitions {}, RSS start {:?} kB → end {:?} kB (growth {:?} kB, max {:?} kB), \
         diverged {}; {}",
        report.duration_s,
        report.wall_s,
        report.steps,
        report.deadline_misses,
        report.cycles,
        report.watchdog_transitions,
        report.rss_start_kb,
        report.rss_end_kb,
        report.rss_growth_kb,
        report.rss_max_kb,
        report.diverged,
        path.display()
    )?;
    crate::monitor::end(monitor, &a.monitor, sm)?;
    Ok(Status::of(sm))
}
