//! `resync sil` (the controller against the bundled OP5650 twin over real UDP on loopback) and
//! `resync run` (against a real OP5650 or any peer speaking the configured format), plus
//! `resync opal-map`. Both runs drive the same firmware cycle through [`controller::runtime::run`].

use crate::cmd::sim::ScenarioArgs;
pub(crate) use crate::cmd::sink::RunSink;
use crate::exit::Status;
use crate::inject::ControllerAttack;
use crate::report::{self, Recorder, Summary};
use crate::scenario::Scenario;
use anyhow::Context;
use controller::executor::{ExecutorConfig, TimingMode};
use controller::firmware::Clocking;
use controller::record::{self, RecordWriter};
use controller::runtime;
use controller::time::Nanos;
use controller::watchdog::WatchdogConfig;
use hil_bridge::link::{Link, LinkConfig, Transport};
use hil_bridge::wire::Format;
use plant_model::actuation::ActuationFaults;
use plant_model::attack::AttackSite;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// How `resync sil` paces the emulator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SilMode {
    /// The emulator on its own real-time clock; the controller periodic on its own.
    Realtime,
    /// One emulator period per controller frame: deterministic, as fast as the CPU allows.
    Lockstep,
}

#[derive(clap::Args, Clone, Debug)]
pub struct SilArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    #[arg(long, value_enum, default_value = "realtime")]
    pub mode: SilMode,
    /// Fail if SCHED_FIFO, mlockall or pinning is refused (otherwise a warning).
    #[arg(long)]
    pub require_rt: bool,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Inject link faults on the controller's link, e.g.
    /// `loss=0.1,dup=0.01,reorder=0.02,jitter-us=2000,corrupt=0.01,seed=7` or `cut=8..8.5`
    /// (see `docs/reliability.md`); counted in summary.json `link.faults`. In lockstep a spec
    /// of the actuation keys only (`delay-periods=D,delay-us=U,jitter-us=J,loss=P,seed=S`,
    /// `plant_model::actuation`) goes to the emulator instead, deterministic in plant time:
    /// the run then equals `resync sim --faults` with the same spec, byte for byte.
    ///
    /// With `--distributed`: faults on the cyber links between agents instead, e.g.
    /// `link=dg1-dg2:cut=8..10` or `link=dg2>dg1:fdi-omega=exp:0.2:1,fdi-from=10`
    /// (`docs/distributed.md`; realtime only).
    #[arg(long)]
    pub faults: Option<String>,
    /// One `resync agent` process per DG, neighbours over Zenoh, each on its own link to the
    /// twin; their outputs merged (`docs/distributed.md`).
    #[arg(long)]
    pub distributed: bool,
    /// With `--distributed` (realtime): SIGKILL agent DG at T1 s after the twin started, and
    /// start it again at T2 (`dg2@8..12`; plug and play). Repeatable.
    #[arg(long, requires = "distributed")]
    pub kill_agent: Vec<crate::distributed::sil::KillPlan>,
    /// With `--distributed`: run the conventional and the resilient law one after the other
    /// (into `OUT/conventional/` and `OUT/resilient/`) and draw both side by side
    /// (`OUT/compare.png`), as `resync sim --compare`.
    #[arg(long, requires = "distributed", conflicts_with = "law")]
    pub compare: bool,
    /// With `--distributed`: plain TCP between the agents, no TLS, no access control
    /// (default: mutual TLS with throw-away certificates; recorded in the summary).
    #[arg(long, requires = "distributed")]
    pub insecure: bool,
    #[command(flatten)]
    pub monitor: crate::monitor::MonitorArgs,
}

#[derive(clap::Args, Clone, Debug)]
pub struct RunArgs {
    /// Scenario TOML with `[link]`, and optionally `[executor]` and `[watchdog]` tables.
    #[arg(long)]
    pub config: PathBuf,
    /// Override `[link].local`.
    #[arg(long)]
    pub local: Option<SocketAddr>,
    /// Override `[link].remote`.
    #[arg(long)]
    pub remote: Option<SocketAddr>,
    /// Run this long, s of plant time (default: the scenario's duration).
    #[arg(long, allow_negative_numbers = true, value_parser = crate::cmd::sim::positive)]
    pub duration: Option<f64>,
    /// Wall-clock grace, s: the run also ends at duration + grace of wall time, whatever the
    /// plant did (a silent plant advances no plant time).
    #[arg(long, default_value_t = DEFAULT_GRACE_S, allow_negative_numbers = true, value_parser = non_negative_secs)]
    pub grace: f64,
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    #[arg(long)]
    pub require_rt: bool,
    #[command(flatten)]
    pub monitor: crate::monitor::MonitorArgs,
}

/// `--grace`: a finite number of seconds ≥ 0.
fn non_negative_secs(v: &str) -> Result<f64, String> {
    match v.parse::<f64>() {
        Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
        Ok(_) => Err("must be a finite number of seconds ≥ 0".into()),
        Err(e) => Err(e.to_string()),
    }
}

/// The wall limit of a run of `duration_s` with `grace_s`.
fn wall_limit(duration_s: f64, grace_s: f64) -> Option<Duration> {
    Duration::try_from_secs_f64(duration_s + grace_s).ok()
}

#[derive(clap::Args, Clone, Debug)]
pub struct OpalMapArgs {
    /// Scenario: a shipped name (`paper`, `ieee34`, `ieee34-hil`: no `[link]`, so the default ports) or a TOML file (its `[link]` table gives the ports).
    #[arg(long, default_value = "paper")]
    pub config: String,
}

/// The run-level configuration a firmware run needs beyond the scenario.
pub struct RunSetup {
    pub link: LinkConfig,
    pub executor: ExecutorConfig,
    pub watchdog: WatchdogConfig,
    pub clocking: Clocking,
    pub out: PathBuf,
    pub steps: u64,
    /// End on wall time after this long (`None`: on the plant's duration alone).
    pub wall_limit: Option<Duration>,
    /// The label of the run's progress bar over its steps, drawn when stderr is a terminal
    /// (`crate::progress`); `None`: no bar (a library caller, a bench's inner run).
    pub progress: Option<&'static str>,
    /// The live monitor's feed (`--monitor`); `None`: the cycle does nothing for one.
    pub monitor: Option<crate::monitor::MonitorFeed>,
}

/// The wall-clock grace of `resync run` and realtime `resync sil` beyond the run's duration,
/// s (default of `--grace`): a run whose plant is slow to start, pauses or never speaks ends
/// at duration + grace of wall time.
pub const DEFAULT_GRACE_S: f64 = 10.0;

/// What a firmware run ends with.
pub struct RunResult {
    pub summary: Summary,
    pub series: report::Series,
}

/// Runs the firmware ([`controller::runtime::run`]: RT thread, logger, supervisor) and writes
/// `timeseries.csv`, `session.rec` and `summary.json`. Returns once the cycle stops (duration,
/// divergence) or a shutdown signal arrives.
pub fn run_firmware(
    s: &Scenario,
    setup: RunSetup,
    stop: &'static AtomicBool,
) -> anyhow::Result<RunResult> {
    run_firmware_with(s, setup, stop, |link| link)
}

/// [`run_firmware`] with the opened [`Link`] wrapped by `wrap` (a fault injector, say) before
/// the cycle uses it. With `[attack] at = "controller"` the wrapped link is wrapped once more,
/// in [`ControllerAttack`], which adds μ to the rates sent.
pub fn run_firmware_with<T, F>(
    s: &Scenario,
    setup: RunSetup,
    stop: &'static AtomicBool,
    wrap: F,
) -> anyhow::Result<RunResult>
where
    T: Transport + Send + 'static,
    F: FnOnce(Link) -> T,
{
    match s.attack.at {
        AttackSite::Plant => run_firmware_inner(s, setup, stop, wrap, None),
        AttackSite::Controller => {
            let n = s.graph.followers.len();
            let plant = s.maps()?.plant_layout().clone();
            let ctrl = s.maps()?.controller_layout().clone();
            let attack = s.build_attack();
            run_firmware_inner(
                s,
                setup,
                stop,
                move |link| ControllerAttack::new(wrap(link), attack, plant, ctrl, n),
                None,
            )
        }
    }
}

/// [`run_firmware`] for one agent of a distributed controller (`crate::distributed`): `s`'s
/// signal maps carry its DG alone; the files report that DG's columns (`dg3_…`).
pub fn run_firmware_agent(
    s: &Scenario,
    setup: RunSetup,
    stop: &'static AtomicBool,
    agent: controller::firmware::AgentRole,
) -> anyhow::Result<RunResult> {
    if s.attack.at == AttackSite::Controller {
        anyhow::bail!(
            "attack.at = \"controller\" is not supported by a distributed agent (the plant adds μ)"
        );
    }
    run_firmware_inner(s, setup, stop, |link| link, Some(agent))
}

fn run_firmware_inner<T, F>(
    s: &Scenario,
    setup: RunSetup,
    stop: &'static AtomicBool,
    wrap: F,
    agent: Option<controller::firmware::AgentRole>,
) -> anyhow::Result<RunResult>
where
    T: Transport + Send + 'static,
    F: FnOnce(Link) -> T,
{
    let maps = s.maps()?;
    let n = maps.n_dg();
    let first = agent.as_ref().map_or(0, |a| a.index);
    let period = Nanos::from_secs_f64(s.period_s());
    let m_p: Vec<f64> = s.plant.dg[first..first + n].iter().map(|d| d.m_p).collect();
    report::prepare_out_dir(&setup.out)?;
    let csv_path = setup.out.join("timeseries.csv");
    let recorder = Recorder::create_numbered(
        &setup.out,
        first + 1,
        &m_p,
        &s.report,
        s.duration_s,
        setup.steps,
    )
    .with_context(|| format!("cannot create {}", csv_path.display()))?
    .carrying(maps.plant_layout());
    let rec_path = setup.out.join("session.rec");
    let rec_file = std::io::BufWriter::new(
        std::fs::File::create(&rec_path)
            .with_context(|| format!("cannot create {}", rec_path.display()))?,
    );
    let mut summary = Summary::start(s);
    let start_mono_ns = controller::rtsys::monotonic_ns();
    let rec_header = record::Header {
        format: setup.link.format.to_string(),
        n_dg: n as u16,
        period_ns: period.0,
        start_unix_ns: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0),
        start_mono_ns,
    };
    let writer = RecordWriter::new(rec_file, &rec_header)?;
    let sink = RunSink {
        progress: setup
            .progress
            .and_then(|what| crate::progress::bar(what, setup.steps)),
        first_dg: first,
        monitor: setup.monitor,
        ..RunSink::new(recorder, writer, s.build_attack())
    };
    let runtime_setup = runtime::RunSetup {
        link: setup.link,
        executor: setup.executor,
        watchdog: setup.watchdog,
        clocking: setup.clocking,
        period_s: s.period_s(),
        steps: setup.steps,
        law: s.build_law(),
        envelope: s.report.envelope(),
        signals: maps.clone(),
        wall_limit: setup.wall_limit,
        agent,
        live: sink.monitor.is_some(),
    };
    let end = runtime::run(runtime_setup, sink, stop, wrap)?;
    let RunSink {
        recorder,
        writer,
        error,
        transitions: mut all_transitions,
        progress,
        monitor,
        ..
    } = end.sink;
    summary.monitor = monitor.map(|m| m.counters().report());
    crate::progress::finish(progress);
    all_transitions.extend(end.late_transitions);
    // Times relative to the run's start (the record's time origin), not since boot.
    let since_start = |t: Nanos| Nanos(t.0.saturating_sub(start_mono_ns));
    let transitions: Vec<serde_json::Value> = all_transitions
        .iter()
        .map(|t| {
            let rel = controller::watchdog::Transition {
                t: since_start(t.t),
                ..*t
            };
            serde_json::to_value(rel).unwrap_or_default()
        })
        .collect();
    let stalls: Vec<controller::watchdog::StallEvent> = end
        .stalls
        .iter()
        .map(|st| controller::watchdog::StallEvent {
            t: since_start(st.t),
            ..*st
        })
        .collect();
    if let Some(e) = error {
        return Err(e).context(format!(
            "writing the run's files in {}",
            setup.out.display()
        ));
    }
    writer.finish()?;
    let counts = end.counts;
    summary.clamp_events = counts.clamp_events;
    summary.nonfinite_law_values = counts.nonfinite_events;
    // Frames refused for a non-finite or out-of-range value; not those refused for a
    // foreign echo (a finite frame that answers someone else).
    summary.nonfinite_frames = counts.frames_rejected - counts.foreign_echoes;
    if let Some(d) = end.diverged {
        summary.diverged = true;
        summary.diverged_reason = Some(d.to_string());
    }
    summary.interrupted = end.end == runtime::RunEnd::Interrupted;
    summary.wall_time_exceeded = end.end == runtime::RunEnd::WallTime;
    summary.no_plant_frame = counts.frames_ok == 0;
    let series = recorder.finish(&mut summary)?;
    summary.covered_s = summary.steps as f64 * s.period_s();
    if summary.no_plant_frame {
        summary.warn(format!(
            "no plant frame arrived in {:.1} s of wall time: nothing was controlled",
            end.elapsed_s
        ));
    }
    if summary.interrupted {
        summary.warn(format!(
            "interrupted after {:.3} s of {} s",
            summary.covered_s, s.duration_s
        ));
    }
    if summary.wall_time_exceeded {
        summary.warn(format!(
            "ended on wall time ({:.1} s) with {:.3} s of {} s of plant time covered",
            end.elapsed_s, summary.covered_s, s.duration_s
        ));
    }
    summary.clamp_saturated = summary.steps > 0 && summary.clamp_events >= summary.steps;
    summary.realtime_factor = if end.elapsed_s > 0.0 {
        summary.steps as f64 * s.period_s() / end.elapsed_s
    } else {
        0.0
    };
    summary.link = Some(serde_json::json!({
        "faults": end.fault_stats,
        "stats": end.link_stats,
        "cycles": counts,
        "telemetry_dropped": end.telemetry_dropped,
    }));
    summary.watchdog = Some(serde_json::json!({
        "transitions": transitions,
        "counts": end.watchdog_counts,
        "supervisor_stalls": stalls,
    }));
    summary.timing = Some(serde_json::to_value(end.timing)?);
    if let Some(nb) = &end.neighbours {
        summary.agent = Some(serde_json::json!({ "neighbours": nb }));
    }
    report::write_summary(&setup.out, &summary)?;
    Ok(RunResult { summary, series })
}

/// Two free loopback UDP ports (bound and released; the window in which another program could
/// take one is a few microseconds).
pub(crate) fn free_ports() -> std::io::Result<(SocketAddr, SocketAddr)> {
    let a = std::net::UdpSocket::bind("127.0.0.1:0")?;
    let b = std::net::UdpSocket::bind("127.0.0.1:0")?;
    Ok((a.local_addr()?, b.local_addr()?))
}

/// `resync sil`.
pub fn sil(a: &SilArgs) -> anyhow::Result<Status> {
    if a.distributed {
        anyhow::ensure!(
            a.monitor.monitor.is_none(),
            "--monitor is not taken with --distributed: each agent serves its own \
             (`resync agent --monitor`, docs/monitoring.md)"
        );
        return crate::distributed::sil::command(a);
    }
    let s = a.scenario.load()?;
    let out = a.scenario.out.clone();
    let monitor = crate::monitor::start_for(&a.monitor, &s, 0, s.maps()?.n_dg())?;
    let feed = || monitor.as_ref().map(crate::monitor::Monitor::feed);
    controller::rtsys::install_shutdown_signals()?;
    let actuation = match (&a.faults, a.mode) {
        (Some(f), SilMode::Lockstep) => f.parse::<ActuationFaults>().ok(),
        _ => None,
    };
    let result = match actuation {
        Some(act) => run_sil_inner(
            &s,
            SilMode::Lockstep,
            &out,
            a.require_rt,
            None,
            act,
            Some("sil"),
            feed(),
        )?,
        None => {
            let spec = a
                .faults
                .as_deref()
                .map(str::parse::<hil_bridge::fault::FaultSpec>)
                .transpose()
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            run_sil_inner(
                &s,
                a.mode,
                &out,
                a.require_rt,
                spec,
                ActuationFaults::default(),
                Some("sil"),
                feed(),
            )?
        }
    };
    if !a.no_plots {
        let label = format!(
            "SIL {:?}: {} law, {} attack",
            a.mode, result.summary.law, result.summary.attack
        );
        crate::plot::plot_run(&out, &label, &result.series)
            .map_err(|e| anyhow::anyhow!("plots: {e}"))?;
    }
    crate::cmd::sim::print_summary(&out, &result.summary)?;
    if let Some(t) = &result.summary.timing {
        outln!("timing: {t}")?;
    }
    crate::monitor::end(monitor, &a.monitor, &result.summary)?;
    Ok(Status::of(&result.summary))
}

/// The SIL run itself (for the binary and the tests): `op5650-emu` in a thread pinned to CPU 1,
/// the firmware's RT thread pinned to CPU 0, real UDP on loopback.
pub fn run_sil(
    s: &Scenario,
    mode: SilMode,
    out: &Path,
    require_rt: bool,
) -> anyhow::Result<RunResult> {
    run_sil_with_faults(s, mode, out, require_rt, None)
}

/// Lockstep [`run_sil`] with the emulator's actuation link faulty (`plant_model::actuation`):
/// deterministic in plant time, equal to `sim::run_faulty` with the same `faults`.
pub fn run_sil_lockstep_actuation(
    s: &Scenario,
    out: &Path,
    require_rt: bool,
    faults: ActuationFaults,
) -> anyhow::Result<RunResult> {
    run_sil_inner(
        s,
        SilMode::Lockstep,
        out,
        require_rt,
        None,
        faults,
        None,
        None,
    )
}

/// [`run_sil`] with the controller's link wrapped in a [`hil_bridge::fault::FaultyTransport`]
/// when `faults` is given.
pub fn run_sil_with_faults(
    s: &Scenario,
    mode: SilMode,
    out: &Path,
    require_rt: bool,
    faults: Option<hil_bridge::fault::FaultSpec>,
) -> anyhow::Result<RunResult> {
    run_sil_inner(
        s,
        mode,
        out,
        require_rt,
        faults,
        ActuationFaults::default(),
        None,
        None,
    )
}

/// The in-process twin's idle exit: 10⁹ s, i.e. never within a run.
const IN_PROCESS_IDLE_EXIT_S: f64 = 1.0e9;

/// An in-process `op5650-emu` on a thread of its own, SCHED_FIFO 70 pinned to one CPU as far
/// as the machine allows (a refusal is not an error), as `resync sil` and the benches run it.
pub(crate) struct EmuThread {
    stop: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<op5650_emu::EmuReport>,
}

impl EmuThread {
    /// Opens the emulator of `cfg` — bound, its plant settled, before this returns, so the
    /// firmware's first frame is not lost — and runs it on CPU `cpu`.
    ///
    /// An in-process twin ends when [`EmuThread::stop`] tells it to, never on its own idle
    /// timeout (`idle_exit_s`, 5 s for the standalone `op5650-emu`): on a starved machine the
    /// firmware can be silent that long, and a lockstep firmware whose twin has gone waits for
    /// an answer that never comes.
    pub(crate) fn spawn(cfg: &op5650_emu::EmuConfig, cpu: usize) -> anyhow::Result<EmuThread> {
        Self::spawn_with(
            cfg,
            Some(controller::rtsys::RtRequest {
                priority: 70,
                mlockall: false,
                cpu: Some(cpu),
            }),
        )
    }

    /// [`EmuThread::spawn`] at normal priority on any CPU: for a lockstep twin serving tens of
    /// agent processes on the same two cores (its poll spins, yielding, for 2 ms after each
    /// frame: at SCHED_FIFO it kept a whole core from them).
    pub(crate) fn spawn_shared(cfg: &op5650_emu::EmuConfig) -> anyhow::Result<EmuThread> {
        Self::spawn_with(cfg, None)
    }

    fn spawn_with(
        cfg: &op5650_emu::EmuConfig,
        rt: Option<controller::rtsys::RtRequest>,
    ) -> anyhow::Result<EmuThread> {
        let mut cfg = cfg.clone();
        cfg.idle_exit_s = IN_PROCESS_IDLE_EXIT_S;
        let emulator = op5650_emu::Emulator::open(&cfg)?;
        let stop = Arc::new(AtomicBool::new(false));
        let stop2 = stop.clone();
        let thread = std::thread::Builder::new()
            .name("op5650-emu".into())
            .spawn(move || {
                if let Some(rt) = rt {
                    let _ = controller::rtsys::apply(&rt);
                }
                emulator.run(&stop2)
            })?;
        Ok(EmuThread { stop, thread })
    }

    /// Whether the emulator has ended by itself (its duration reached, or its plant diverged).
    pub(crate) fn finished(&self) -> bool {
        self.thread.is_finished()
    }

    /// Stops the emulator and returns its report.
    pub(crate) fn stop(self) -> anyhow::Result<op5650_emu::EmuReport> {
        self.stop.store(true, Ordering::SeqCst);
        self.thread
            .join()
            .map_err(|_| anyhow::anyhow!("the emulator thread panicked"))
    }
}

/// The SIL run of [`run_sil_with_faults`] and [`run_sil_lockstep_actuation`], with a
/// progress bar labelled `progress` on a terminal (the `sil` and `soak` commands; the library
/// functions draw none) and the live `monitor`'s feed (`--monitor`).
#[allow(clippy::too_many_arguments)]
pub(crate) fn run_sil_inner(
    s: &Scenario,
    mode: SilMode,
    out: &Path,
    require_rt: bool,
    faults: Option<hil_bridge::fault::FaultSpec>,
    actuation: ActuationFaults,
    progress: Option<&'static str>,
    monitor: Option<crate::monitor::MonitorFeed>,
) -> anyhow::Result<RunResult> {
    let (ctrl_addr, emu_addr) = free_ports()?;
    let mut emu_cfg = op5650_emu::EmuConfig::new(
        s.plant.clone(),
        LinkConfig::new(emu_addr, ctrl_addr, Format::OpalAsyncIp),
    );
    // With `[attack] at = "controller"` the controller adds μ; the twin must then add none.
    emu_cfg.attack = match s.attack.at {
        AttackSite::Plant => s.attack.clone(),
        AttackSite::Controller => Default::default(),
    };
    // The emulator speaks the scenario's signal maps, as an OPAL model built from the same
    // file would.
    emu_cfg.plant_map = Some(s.maps()?.plant_to_controller().clone());
    emu_cfg.controller_map = Some(s.maps()?.controller_to_plant().clone());
    emu_cfg.period_s = s.period_s();
    emu_cfg.actuation = actuation;
    emu_cfg.mode = match mode {
        SilMode::Realtime => op5650_emu::EmuMode::Realtime,
        SilMode::Lockstep => op5650_emu::EmuMode::Lockstep,
    };
    let emu = EmuThread::spawn(&emu_cfg, 1)?;
    let executor = ExecutorConfig {
        cpu: Some(0),
        require_rt,
        ..ExecutorConfig::default()
    };
    let setup = RunSetup {
        link: LinkConfig::new(ctrl_addr, emu_addr, Format::OpalAsyncIp),
        executor,
        watchdog: WatchdogConfig::default(),
        // Each emulator frame starts a cycle: the OP5650's own rate paces the firmware.
        clocking: Clocking::OnFrame {
            resend: mode == SilMode::Lockstep,
        },
        out: out.to_path_buf(),
        steps: s.steps(),
        // Lockstep runs as fast as the CPU allows, slower than real time on a busy machine:
        // it ends on plant time alone (its plant cannot fall silent: it is in this process).
        wall_limit: match mode {
            SilMode::Realtime => wall_limit(s.duration_s, DEFAULT_GRACE_S),
            SilMode::Lockstep => None,
        },
        progress,
        monitor,
    };
    if mode == SilMode::Realtime {
        // Let the emulator start its clock and send its first frames.
        std::thread::sleep(Duration::from_millis(20));
    }
    let result = match faults {
        Some(spec) => run_firmware_with(s, setup, controller::rtsys::shutdown_flag(), move |l| {
            hil_bridge::fault::FaultyTransport::new(l, spec)
        }),
        None => run_firmware(s, setup, controller::rtsys::shutdown_flag()),
    };
    let emu_report = emu.stop()?;
    let mut result = result?;
    if let Some(link) = result.summary.link.as_mut() {
        link["emulator"] = serde_json::to_value(emu_report)?;
    }
    report::write_summary(out, &result.summary)?;
    Ok(result)
}

/// `resync run`.
pub fn run(a: &RunArgs) -> anyhow::Result<Status> {
    let path = a.config.to_string_lossy().to_string();
    let s = Scenario::load(&path)?;
    let s = match a.duration {
        Some(d) => s.with(&crate::scenario::Overrides {
            duration_s: Some(d),
            ..Default::default()
        })?,
        None => s,
    };
    let mut link = s
        .link
        .clone()
        .ok_or_else(|| anyhow::anyhow!("{path}: a `[link]` table is required by `resync run`"))?;
    if let Some(l) = a.local {
        link.local = l;
    }
    if let Some(r) = a.remote {
        link.remote = r;
    }
    let mut executor = s.executor.clone().unwrap_or_default();
    executor.require_rt |= a.require_rt;
    let monitor = crate::monitor::start_for(&a.monitor, &s, 0, s.maps()?.n_dg())?;
    let setup = RunSetup {
        link,
        executor,
        watchdog: s.watchdog.unwrap_or_default(),
        clocking: match s.executor.as_ref().map(|e| e.mode) {
            Some(TimingMode::OnFrame) => Clocking::OnFrame { resend: false },
            _ => Clocking::Periodic,
        },
        out: a.out.clone(),
        steps: s.steps(),
        wall_limit: wall_limit(s.duration_s, a.grace),
        progress: Some("run"),
        monitor: monitor.as_ref().map(crate::monitor::Monitor::feed),
    };
    controller::rtsys::install_shutdown_signals()?;
    let result = run_firmware(&s, setup, controller::rtsys::shutdown_flag())?;
    crate::cmd::sim::print_summary(&a.out, &result.summary)?;
    crate::monitor::end(monitor, &a.monitor, &result.summary)?;
    Ok(Status::of(&result.summary))
}

/// `resync opal-map`: the signal table and ports for the OPAL-RT blocks, in the sizes of the
/// configured format. Refuses a map the format cannot carry (nothing is printed then).
pub fn opal_map(a: &OpalMapArgs) -> anyhow::Result<()> {
    let s = Scenario::load(&a.config)?;
    let format = s.link.as_ref().map_or(Format::OpalAsyncIp, |l| l.format);
    let maps = [
        (
            "OP5650 → resync (OpAsyncSend)",
            s.maps()?.plant_to_controller(),
        ),
        (
            "resync → OP5650 (OpAsyncRecv)",
            s.maps()?.controller_to_plant(),
        ),
    ];
    // Check every map before printing anything.
    let mut sizes = Vec::with_capacity(maps.len());
    for (title, map) in &maps {
        let bytes = format.buffer_len(map.len()).ok_or_else(|| {
            anyhow::anyhow!(
                "{title}: {} signals, more than one {format} datagram carries ({})",
                map.len(),
                format.max_values()
            )
        })?;
        sizes.push(bytes);
    }
    if let Some(l) = &s.link {
        outln!(
            "controller (resync) at {} ⇄ OP5650 at {}, format {format}",
            l.local,
            l.remote
        )?;
        let target = if l.local.ip().is_unspecified() {
            format!(
                "this controller host's address on the OP5650's network, port {} (resync \
                 listens on every interface: {} is not an address to send to)",
                l.local.port(),
                l.local
            )
        } else {
            l.local.to_string()
        };
        outln!("OpIPSocketCtrl: remote = {target}")?;
        outln!("OpIPSocketCtrl: local port = {}", l.remote.port())?;
    } else {
        outln!("(no [link] table: ports not configured; format {format})")?;
    }
    for ((title, map), bytes) in maps.iter().zip(sizes) {
        let detail = match format {
            Format::OpalAsyncIp => format!("{} data bytes (msg_len)", 8 * map.len()),
            Format::VillasBinary => format!(
                "{} bytes of f32 values after a {}-byte header",
                4 * map.len(),
                hil_bridge::wire::villas::HEADER_LEN
            ),
            Format::Raw { width, .. } => format!("{} bytes per value", width.bytes()),
        };
        outln!(
            "\n{title}: {} signals, a {bytes}-byte datagram ({detail})",
            map.len()
        )?;
        outln!("{:>5}  {:<14} {:<8}", "index", "name", "unit")?;
        for (i, sg) in map.signals().iter().enumerate() {
            outln!("{:>5}  {:<14} {:<8}", i, sg.name, sg.unit)?;
        }
    }
    Ok(())
}
