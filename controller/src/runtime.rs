//! The threads of a firmware run, as `resync run` and `resync sil` start them: the RT thread
//! (the [`Executor`] driving the [`FirmwareCycle`]), the logger thread (the caller's
//! [`Sink`] of [`Telemetry`]) and the supervisor (the fail-safe frame when the RT thread's
//! heartbeat stalls). [`run`] opens the link, wires them, waits for the cycle to stop
//! (duration, divergence, a shutdown request) and returns what the run's summary is made of.
//! What a run writes and reports is the caller's: this module knows no file format.

use crate::divergence::{Diverged, Envelope};
use crate::executor::{Executor, ExecutorConfig, TimingMode, TimingSummary};
use crate::firmware::{
    self, AgentRole, Clocking, CycleCounts, FirmwareCycle, FirmwareParts, Telemetry,
};
use crate::law::Law;
use crate::neighbour::NeighbourReport;
use crate::rtsys::{self, RtReport};
use crate::telemetry::{self, Logger, Sink};
use crate::time::{Clock, MonotonicClock, Nanos, SharingClock};
use crate::watchdog::{
    self, Heartbeat, SignalKind, StallEvent, Supervisor, Watchdog, WatchdogConfig, WatchdogCounts,
};
use hil_bridge::fault::FaultStats;
use hil_bridge::link::{Link, LinkConfig, LinkStats, Transport};
use hil_bridge::signals::{ControllerFrameLayout, SignalMaps};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Everything a firmware run is made of beyond the sink.
pub struct RunSetup {
    /// The UDP link to the plant (its `echo_slot` is set from the plant map).
    pub link: LinkConfig,
    /// The executor (period and mode are set from `period_s` and `clocking`).
    pub executor: ExecutorConfig,
    /// Timeouts and input ranges.
    pub watchdog: WatchdogConfig,
    /// How cycles are started and the law's time is kept.
    pub clocking: Clocking,
    /// The control period, s: the law's step (the same f64 `resync sim` steps with, so a
    /// lockstep run reproduces it bit for bit); the executor's period is derived from it once.
    pub period_s: f64,
    /// Stop after this many law steps (or plant periods, see [`Clocking::OnFrame`]).
    pub steps: u64,
    /// The law, built and validated.
    pub law: Law,
    /// The divergence envelope.
    pub envelope: Envelope,
    /// The signal maps (the scenario's `[signals]`, or the defaults), validated at load.
    pub signals: SignalMaps,
    /// End the run after this much wall-clock time even if the plant's duration has not
    /// passed (a silent plant never advances plant time); `None`: no limit.
    pub wall_limit: Option<Duration>,
    /// A distributed agent: its index and neighbours (the signal maps then carry its DG
    /// alone, with `t_sim`); `None`: the centralised controller.
    pub agent: Option<AgentRole>,
    /// A monitor watches the run: the cycle emits [`Telemetry::Live`] records
    /// (`crate::live`); false: it does nothing for one.
    pub live: bool,
}

/// Why a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunEnd {
    /// The cycle stopped by itself: its duration passed, or it diverged.
    Finished,
    /// The caller's stop flag (SIGINT/SIGTERM) was set.
    Interrupted,
    /// [`RunSetup::wall_limit`] passed first.
    WallTime,
}

/// A run that could not start or finish.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// A configuration refused at start (the key and the reason).
    #[error("{0}")]
    Config(String),
    /// Opening the link, spawning a thread.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// One of the run's threads panicked.
    #[error("the {0} thread panicked")]
    Panicked(&'static str),
    /// `require_rt` was set and a real-time request was refused.
    #[error("--require-rt: a real-time request was refused ({0})")]
    RtRefused(String),
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> RuntimeError {
    let what = what.into();
    move |source| RuntimeError::Io { what, source }
}

/// What a finished run hands back to its caller.
pub struct RunOutcome<S> {
    /// The logger's sink, after the last record.
    pub sink: S,
    /// Records dropped on the RT side because the telemetry channel was full.
    pub telemetry_dropped: u64,
    /// The cycle's counters.
    pub counts: CycleCounts,
    /// The link's statistics.
    pub link_stats: LinkStats,
    /// The fault injector's counters, when the link was wrapped in one.
    pub fault_stats: Option<FaultStats>,
    /// Watchdog transitions still in the watchdog's ring after the last cycle (the rest went
    /// through the sink as [`Telemetry::Transition`]).
    pub late_transitions: Vec<watchdog::Transition>,
    /// The watchdog's counters.
    pub watchdog_counts: WatchdogCounts,
    /// The supervisor's stalls.
    pub stalls: Vec<StallEvent>,
    /// The divergence that stopped the run, if any.
    pub diverged: Option<Diverged>,
    /// The executor's timing.
    pub timing: TimingSummary,
    /// What the OS granted of the real-time requests.
    pub rt: RtReport,
    /// Wall-clock seconds the RT thread ran.
    pub elapsed_s: f64,
    /// Why the run ended.
    pub end: RunEnd,
    /// A distributed agent's neighbourhood: counters and staleness events.
    pub neighbours: Option<NeighbourReport>,
}

/// Runs the firmware until the cycle stops, `stop` is set or the wall limit passes; the opened [`Link`] is wrapped by
/// `wrap` (a fault injector, say) before the cycle uses it. Every record the cycle emits goes to
/// `sink` on the logger thread. Allocates at start-up only; the RT thread then runs the cycle.
pub fn run<T, F, S>(
    setup: RunSetup,
    sink: S,
    stop: &'static AtomicBool,
    wrap: F,
) -> Result<RunOutcome<S>, RuntimeError>
where
    T: Transport + Send + 'static,
    F: FnOnce(Link) -> T,
    S: Sink<Telemetry> + Send + 'static,
{
    let n = setup.law.len();
    let period = Nanos::from_secs_f64(setup.period_s);
    let config = |e: &dyn std::fmt::Display| RuntimeError::Config(e.to_string());
    let frame_dgs = setup.signals.n_dg();
    match &setup.agent {
        None if frame_dgs != n => {
            return Err(config(&format!(
                "the signal maps address {frame_dgs} DGs, the law {n}"
            )))
        }
        Some(a) if frame_dgs != 1 || a.index >= n => {
            return Err(config(&format!(
                "agent dg{}: its signal maps must address its own DG alone (they address {frame_dgs}), of the law's {n}",
                a.index + 1
            )))
        }
        Some(a) if setup.signals.plant_layout().t_sim.is_none() => {
            return Err(config(&format!(
                "agent dg{}: signals.plant_to_controller must carry t_sim (neighbour ages are counted in plant time)",
                a.index + 1
            )))
        }
        _ => {}
    }
    let plant = setup.signals.plant_layout().clone();
    let ctrl = setup.signals.controller_layout().clone();
    let kinds: Vec<SignalKind> = setup
        .signals
        .plant_to_controller()
        .signals()
        .iter()
        .map(|sg| SignalKind::from(sg.quantity))
        .collect();
    let timeouts = setup.watchdog.validate(period).map_err(|e| config(&e))?;
    let mut link_cfg = setup.link.clone();
    link_cfg.echo_slot = plant.echo_seq;
    // The plant's own counter is the authoritative sequence (docs/protocol.md).
    link_cfg.seq_slot = Some(plant.seq);
    link_cfg.rx_ints = plant.int_slots();
    link_cfg.tx_ints = ctrl.int_slots();
    let opened = Link::open(&link_cfg).map_err(|e| {
        RuntimeError::Config(format!("opening the link on {}: {e}", link_cfg.local))
    })?;
    let supervisor_socket = opened
        .try_clone_socket()
        .map_err(io("cloning the link's socket"))?;
    let link = wrap(opened);
    let (tx, rx) = telemetry::channel::<Telemetry>(telemetry::DEFAULT_CAPACITY);
    // An agent's logger wakes less often: tens of agents' loggers polling every 200 µs were
    // a fifth of the wake-ups of a 64-agent run on two cores (an agent logs ≤ 3 items a period).
    let log_idle = match setup.agent {
        Some(_) => AGENT_LOG_IDLE,
        None => Duration::from_micros(200),
    };
    let logger =
        Logger::spawn("resync-log", rx, log_idle, sink).map_err(io("spawning the logger"))?;

    let lockstep = setup.clocking == (Clocking::OnFrame { resend: true });
    let setup_is_agent = setup.agent.is_some();
    let heartbeat = Heartbeat::new();
    let seq_mirror = Arc::new(AtomicU32::new(0));
    let supervisor = spawn_supervisor(
        &heartbeat,
        &seq_mirror,
        timeouts.stall_after,
        supervisor_socket,
        &link_cfg,
        &ctrl,
        frame_dgs,
        lockstep,
    )
    .map_err(io("spawning the supervisor"))?;
    let mut cycle = FirmwareCycle::new(FirmwareParts {
        link,
        plant,
        ctrl,
        kinds,
        ranges: setup.watchdog.ranges,
        law: setup.law,
        watchdog: Watchdog::new(timeouts),
        clocking: setup.clocking,
        period_s: setup.period_s,
        steps_limit: setup.steps,
        telemetry: tx,
        heartbeat,
        seq_mirror,
        envelope: setup.envelope,
        agent: setup.agent,
        live: setup.live,
    });
    let mut exec_cfg = setup.executor.clone();
    exec_cfg.period_us = ((period.0 + 500) / 1_000) as u32;
    exec_cfg.mode = match setup.clocking {
        Clocking::OnFrame { .. } => TimingMode::OnFrame,
        Clocking::Periodic => TimingMode::Periodic,
    };
    if lockstep {
        // The plant answers within microseconds and waits for us: poll the whole period
        // instead of sleeping to the expected arrival, so lockstep runs as fast as it can.
        exec_cfg.spin_us = Some(exec_cfg.period_us);
    }
    let timing = exec_cfg.validate().map_err(|e| config(&e))?;
    let require_rt = exec_cfg.require_rt;
    let wall = std::time::Instant::now();
    let (rt_stop, watcher) = spawn_stop_watcher(stop, setup.wall_limit.map(|d| wall + d))
        .map_err(io("spawning the stop watcher"))?;
    let rt_stop2 = rt_stop.clone();
    // An agent shares the CPUs with its peers and its middleware: its waits sleep.
    let sharing = setup_is_agent;
    let handle = crate::executor::spawn_rt("resync-rt", exec_cfg.rt_request(), move |rt| {
        // Reported once at start, before the loop; a refusal is fatal only with --require-rt.
        eprintln!("real-time: {rt}");
        let timing = timing.for_rt(&rt);
        let summary = if sharing {
            drive(
                &mut cycle,
                Executor::with_timing(timing, SharingClock),
                &rt,
                require_rt,
                lockstep,
                &rt_stop2,
            )
        } else {
            drive(
                &mut cycle,
                Executor::with_timing(timing, MonotonicClock),
                &rt,
                require_rt,
                lockstep,
                &rt_stop2,
            )
        };
        (cycle, summary, rt)
    })
    .map_err(io("spawning the RT thread"))?;
    let joined = handle.join().map_err(|_| RuntimeError::Panicked("RT"));
    // Wake the watcher (the cycle has stopped) and learn whether it stopped the cycle.
    rt_stop.store(true, Ordering::SeqCst);
    watcher.thread().unpark();
    let run_end = watcher
        .join()
        .map_err(|_| RuntimeError::Panicked("stop watcher"))?;
    let stalls = supervisor.stop();
    let (cycle, timing, rt) = joined?;
    let elapsed_s = wall.elapsed().as_secs_f64();
    if require_rt && rt.any_refused() {
        return Err(RuntimeError::RtRefused(rt.to_string()));
    }
    let counts = cycle.counts();
    let link_stats = cycle.link().stats();
    let fault_stats = cycle.link().fault_stats();
    let late_transitions = cycle.watchdog().transitions().copied().collect();
    let diverged = cycle.diverged();
    let watchdog_counts = cycle.watchdog().counts();
    let neighbours = cycle.neighbour_report();
    drop(cycle); // drops the telemetry sender: the logger drains and stops
    let end = logger
        .join()
        .map_err(|_| RuntimeError::Panicked("logger"))?;
    Ok(RunOutcome {
        sink: end.sink,
        telemetry_dropped: end.dropped,
        counts,
        link_stats,
        fault_stats,
        late_transitions,
        watchdog_counts,
        stalls,
        diverged,
        timing,
        rt,
        elapsed_s,
        end: run_end,
        neighbours,
    })
}

/// The RT thread's body: the fail-safe frame and return if real time was required and
/// refused; else the lockstep sync frame, the loop, and the fail-safe frame at the end.
fn drive<C: Clock, L: Transport>(
    cycle: &mut FirmwareCycle<L>,
    mut ex: Executor<C>,
    rt: &RtReport,
    require_rt: bool,
    lockstep: bool,
    stop: &AtomicBool,
) -> TimingSummary {
    if require_rt && rt.any_refused() {
        cycle.send_failsafe(Nanos(rtsys::monotonic_ns()));
        cycle.flush_live(ex.stats().overruns());
        return ex.summary();
    }
    if lockstep {
        cycle.send_sync(Nanos(rtsys::monotonic_ns()));
    }
    ex.run(cycle, stop);
    cycle.send_failsafe(Nanos(rtsys::monotonic_ns()));
    cycle.flush_live(ex.stats().overruns());
    ex.summary()
}

/// The RT thread's stop flag and the thread that sets it: when the caller's `stop` is set
/// (Interrupted) or at `deadline` (WallTime). The thread returns once the flag is set, by it
/// or by the caller after the cycle stopped (Finished; the caller unparks it, so the run
/// returns without waiting out a poll). Polls every 5 ms, off the RT path.
fn spawn_stop_watcher(
    stop: &'static AtomicBool,
    deadline: Option<std::time::Instant>,
) -> std::io::Result<(Arc<AtomicBool>, std::thread::JoinHandle<RunEnd>)> {
    let rt_stop = Arc::new(AtomicBool::new(false));
    let flag = rt_stop.clone();
    let handle = std::thread::Builder::new()
        .name("resync-stop".into())
        .spawn(move || loop {
            if flag.load(Ordering::SeqCst) {
                return RunEnd::Finished;
            }
            let why = if stop.load(Ordering::SeqCst) {
                Some(RunEnd::Interrupted)
            } else if deadline.is_some_and(|d| std::time::Instant::now() >= d) {
                Some(RunEnd::WallTime)
            } else {
                None
            };
            if let Some(why) = why {
                // The cycle may have stopped by itself in the meantime: it ran to its end.
                return if flag.swap(true, Ordering::SeqCst) {
                    RunEnd::Finished
                } else {
                    why
                };
            }
            std::thread::park_timeout(Duration::from_millis(5));
        })?;
    Ok((rt_stop, handle))
}

/// A distributed agent's logger sleep while the telemetry channel is empty (2 ms: about six
/// items queue meanwhile, of [`telemetry::DEFAULT_CAPACITY`]).
const AGENT_LOG_IDLE: Duration = Duration::from_millis(2);

/// The supervisor: when the RT thread's heartbeat stops for `stall_after`, it sends the
/// fail-safe frame (zero rates, mode 2) from the link's own socket and records the stall.
#[allow(clippy::too_many_arguments)]
fn spawn_supervisor(
    heartbeat: &Heartbeat,
    seq: &Arc<AtomicU32>,
    stall_after: Nanos,
    socket: std::net::UdpSocket,
    link: &LinkConfig,
    ctrl: &ControllerFrameLayout,
    n: usize,
    lockstep: bool,
) -> std::io::Result<Supervisor> {
    let (seq, ctrl, format, remote, dev_id) = (
        seq.clone(),
        ctrl.clone(),
        link.format,
        link.remote,
        link.dev_id,
    );
    let zero = vec![(0.0, 0.0); n];
    let mut values = vec![0.0; ctrl.len];
    let mut bytes = vec![0u8; 8 + 8 * firmware::MAX_VALUES];
    Supervisor::spawn(heartbeat.clone(), stall_after, move |_stall| {
        // In lockstep the plant waits for us, so a stall is harmless; a fail-safe frame
        // would advance it a period behind the cycle's back (its number is one the cycle
        // has not sent) and every later answer would echo a frame the cycle never sent.
        if lockstep {
            return;
        }
        let k = seq.load(Ordering::Relaxed);
        // The supervisor does not know the last plant frame: echo −1, "none".
        ctrl.write(&mut values, k, None, firmware::mode::FAILSAFE, &zero);
        let e = hil_bridge::wire::Emit {
            seq: k,
            source: dev_id,
            ints: ctrl.int_slots(),
            ..Default::default()
        };
        if let Ok(len) = format.encode_with(&e, &values, &mut bytes) {
            let _ = socket.send_to(&bytes[..len], remote);
        }
    })
}
