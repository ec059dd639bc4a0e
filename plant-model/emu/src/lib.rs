//! `op5650-emu`: the software OP5650. The plant of [`plant_model::Plant`], served on UDP exactly as the
//! real-time simulator serves it (the formats and signal maps of `hil-bridge`), in one of two
//! modes:
//!
//! - [`EmuMode::Realtime`]: a fixed-period loop at absolute deadlines (`start + k·period`;
//!   sleep, then a short spin). Each period: take the newest valid controller frame
//!   ([`Link::recv_latest`]), hold its rates (ZOH), add the attack μ(t), advance one period,
//!   send the measurement. The **model-side watchdog** (the one `opalrt/README.md` asks OPAL-RT
//!   users to build) zeroes the controller's rates when no valid frame came for
//!   `watchdog_after_s` of plant time; setpoints then hold. It re-arms on the next valid frame.
//! - [`EmuMode::Lockstep`]: one exchange period per controller frame, for deterministic SIL.
//!   A `mode = 0` (sync) frame is answered with the measurement at the current time; a
//!   `mode = 1` (run) frame with seq k sets ū = u + μ(t) (t before the step), advances one
//!   period and answers with the measurement at t + period, `echo_seq = k`; a `mode = 2`
//!   (fail-safe) frame does the same with u = 0. This is the order of `resync sim`
//!   (measure → law → `set_rates(u + μ(t))` → `advance(h)`, t = k·h), so a lockstep SIL run
//!   reproduces it bit for bit over the `f64` formats. That is [`Reply::AfterStep`], the
//!   default; with [`Reply::OnReceipt`] a run or fail-safe frame is answered at once with the
//!   measurement at t and the period is advanced after the answer left (a paced controller,
//!   one frame per period: the plant's compute is then not inside the round trip, and the
//!   loop has one period more delay). [`EmuConfig::paced_controller`] makes the emulator
//!   sleep between such frames instead of polling all the time.
//!
//! Plant time is `k as f64 * period_s` with k the number of periods advanced (the expression
//! `resync sim` uses), never a running sum.
//!
//! Frames from the controller are refused and counted (never applied) when their length is
//! not the controller map's, a value is not finite, or `mode` is not 0, 1 or 2; in lockstep a
//! refused frame is answered with the unchanged measurement (`echo_seq` still the last valid
//! frame's). A duplicate in lockstep is answered again with the last reply, not advanced.
//! `echo_seq` is −1 before any valid controller frame.
//!
//! The hot loop allocates nothing: every buffer is sized in [`Emulator::open`]. Time comes from
//! one `Instant` taken at the start of [`Emulator::run`]; the plant, the attack and the link are
//! handed the time, as everywhere in resync. See `docs/emulator.md`.

use std::net::SocketAddr;
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use hil_bridge::link::{Link, LinkConfig, LinkError, LinkStats, MAX_LINK_VALUES};
use hil_bridge::signals::{
    ControllerFrameLayout, PlantFrameLayout, SignalError, SignalMap, SignalMaps,
};
use hil_bridge::wire::Format;
use serde::{Deserialize, Serialize};

use plant_model::actuation::{ActuationFaults, DelayLine};
use plant_model::attack::{Attack, AttackConfig, AttackError};
use plant_model::{DgMeasurement, Plant, PlantError, PlantParams};

/// Default exchange rate [Hz].
pub const DEFAULT_RATE_HZ: f64 = 1000.0;
/// Default model-side watchdog timeout [s].
pub const DEFAULT_WATCHDOG_S: f64 = 0.050;
/// Default lockstep idle exit [s].
pub const DEFAULT_IDLE_EXIT_S: f64 = 5.0;
/// Default spin window before each realtime deadline [s].
pub const DEFAULT_SPIN_S: f64 = 50.0e-6;

/// Controller `mode` word: sync (lockstep: answer without advancing; realtime: zero rates).
pub const MODE_SYNC: f64 = 0.0;
/// Controller `mode` word: run (apply the rates).
pub const MODE_RUN: f64 = 1.0;
/// Controller `mode` word: fail-safe (the controller asks for zero rates).
pub const MODE_FAILSAFE: f64 = 2.0;

/// `echo_seq` sent before any controller frame was taken (the protocol's constant).
pub use hil_bridge::signals::NO_ECHO;

/// How the emulator is paced.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EmuMode {
    /// Own fixed-period loop in wall-clock time, as the OP5650.
    #[default]
    Realtime,
    /// One period per controller frame (deterministic SIL).
    Lockstep,
}

impl FromStr for EmuMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "realtime" => Ok(EmuMode::Realtime),
            "lockstep" => Ok(EmuMode::Lockstep),
            other => Err(format!(
                "unknown emulator mode `{other}` (realtime, lockstep)"
            )),
        }
    }
}

/// Lockstep: when the answer to a run or fail-safe frame is sent.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Reply {
    /// Apply the frame's rates, advance one period, then answer with the measurement at
    /// t + period: `resync sim`'s order, so a lockstep SIL run equals it bit for bit. The
    /// round trip includes one period of plant integration.
    #[default]
    AfterStep,
    /// Answer at once with the measurement at t, as it stands before this frame's rates act
    /// (`echo_seq` = the frame's seq), then apply the rates and advance one period. This is
    /// an OP5650 whose model loops the echo slot straight back within its time step: the
    /// plant's compute is not inside the round trip, and the closed loop has **one period
    /// more delay** (frame k's rates show in the answer to frame k + 1). Meant for a
    /// controller that sends one frame per period, so the advance ends before its next frame
    /// arrives; a controller that sends on each reply finds the emulator still integrating.
    OnReceipt,
}

impl FromStr for Reply {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "after-step" => Ok(Reply::AfterStep),
            "on-receipt" => Ok(Reply::OnReceipt),
            other => Err(format!("unknown reply `{other}` (after-step, on-receipt)")),
        }
    }
}

/// Everything the emulator needs. [`EmuConfig::new`] fills the defaults.
#[derive(Clone, Debug)]
pub struct EmuConfig {
    /// The plant.
    pub plant: PlantParams,
    /// Actuator-side attack (eq 5+), `AttackConfig::default()` for none.
    pub attack: AttackConfig,
    /// Exchange period [s]: an integer multiple of `plant.step_s`.
    pub period_s: f64,
    /// Pacing.
    pub mode: EmuMode,
    /// The UDP link. `remote` must be the controller's address (with its port). If
    /// `echo_slot` is `None` it is set to the controller map's `echo_seq` slot (round trips
    /// seen from the plant side); for `raw`, `seq_slot` likewise from the map.
    pub link: LinkConfig,
    /// Plant → controller map; `None` = `SignalMap::plant_to_controller_default(n_dg)`.
    pub plant_map: Option<SignalMap>,
    /// Controller → plant map; `None` = `SignalMap::controller_to_plant_default(n_dg)`.
    pub controller_map: Option<SignalMap>,
    /// Model-side watchdog timeout [s] (realtime: plant time without a valid frame; lockstep:
    /// wall time, reported only).
    pub watchdog_after_s: f64,
    /// Stop after this much plant time [s] (rounded to whole periods).
    pub duration_s: Option<f64>,
    /// Lockstep: return when no controller frame came for this long [s] of wall time.
    pub idle_exit_s: f64,
    /// `dev_id` (villas `source_index`) of sent frames; overrides `link.dev_id`.
    pub dev_id: i16,
    /// Realtime: spin (yielding) this long before each deadline instead of sleeping [s].
    /// Lockstep with `paced_controller`: poll (yielding) this long before the next frame is
    /// due.
    pub spin_s: f64,
    /// Lockstep: when a run or fail-safe frame is answered (default [`Reply::AfterStep`]).
    pub reply: Reply,
    /// Lockstep: the controller sends one frame per `period_s` (e.g. `resync run` in periodic
    /// mode). After answering a valid frame the emulator then sleeps until one period after
    /// it took that frame, less `spin_s`, before it polls again, instead of polling (yielding)
    /// all the time: a SCHED_FIFO thread that keeps a core busy is stopped by the kernel for
    /// ≈ 50 ms of every second, and a frame arriving then waits that long. Default false.
    pub paced_controller: bool,
    /// Lockstep: the deterministic actuation link (`crate::actuation`): run frame k's rates
    /// reach the plant through a [`DelayLine`] (delay in plant periods and µs, jitter, loss by
    /// seed) and `echo_seq` names the frame acting at the end of each period — the same model
    /// as `resync sim --faults`, so the two stay equal bit for bit. Default clean (the frame
    /// acts at once, as before).
    pub actuation: ActuationFaults,
}

impl EmuConfig {
    /// A configuration with the defaults: 1 kHz, realtime, no attack, default maps, 50 ms
    /// watchdog, no duration, 5 s idle exit, `dev_id` 0, 50 µs spin, answer after the step,
    /// polling all the time.
    pub fn new(plant: PlantParams, link: LinkConfig) -> EmuConfig {
        EmuConfig {
            plant,
            attack: AttackConfig::default(),
            period_s: 1.0 / DEFAULT_RATE_HZ,
            mode: EmuMode::Realtime,
            link,
            plant_map: None,
            controller_map: None,
            watchdog_after_s: DEFAULT_WATCHDOG_S,
            duration_s: None,
            idle_exit_s: DEFAULT_IDLE_EXIT_S,
            dev_id: 0,
            spin_s: DEFAULT_SPIN_S,
            reply: Reply::AfterStep,
            paced_controller: false,
            actuation: ActuationFaults::default(),
        }
    }
}

/// Why [`run`] / [`Emulator::run`] returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExitReason {
    /// The stop flag was set.
    Stopped,
    /// `duration_s` of plant time was done.
    Duration,
    /// Lockstep: no controller frame for `idle_exit_s`.
    Idle,
    /// The plant's state became non-finite (see [`EmuReport::plant_error`]); nothing more can
    /// be served.
    PlantDiverged,
}

/// What the emulator did. Serialisable; the binary prints it as JSON.
#[derive(Clone, Debug, Serialize)]
pub struct EmuReport {
    /// Pacing used.
    pub mode: EmuMode,
    /// Why it returned.
    pub exit: ExitReason,
    /// Exchange period [s].
    pub period_s: f64,
    /// Plant frames sent (the plant `seq` of the next frame, mod 2³²).
    pub frames_sent: u64,
    /// Valid controller frames taken (any mode).
    pub frames_received: u64,
    /// Valid `mode = 1` frames whose rates were applied.
    pub frames_applied: u64,
    /// Valid `mode = 0` frames.
    pub sync_frames: u64,
    /// Valid `mode = 2` frames.
    pub failsafe_frames: u64,
    /// Controller frames refused (sum of the three reasons below).
    pub rejected: u64,
    /// … because a value was NaN or infinite.
    pub rejected_nonfinite: u64,
    /// … because the frame's length is not the controller map's.
    pub rejected_length: u64,
    /// … because `mode` was not 0, 1 or 2.
    pub rejected_mode: u64,
    /// Lockstep: duplicate controller frames answered again with the last reply (not
    /// advanced).
    pub duplicates_replied: u64,
    /// Times the model-side watchdog fired (healthy → tripped transitions).
    pub watchdog_trips: u64,
    /// Times it recovered (a valid frame after a trip).
    pub watchdog_recoveries: u64,
    /// Realtime: periods advanced with the controller's rates zeroed by the watchdog.
    pub watchdog_periods: u64,
    /// Whether the watchdog was tripped when the run ended.
    pub watchdog_tripped_at_exit: bool,
    /// Periods advanced.
    pub periods: u64,
    /// Realtime: periods whose work ended after the next deadline.
    pub overruns: u64,
    /// Realtime: times the schedule was re-anchored after falling more than a period behind
    /// (plant time then lags wall time by the missed periods; no burst to catch up).
    pub slips: u64,
    /// Realtime: worst lateness of a period's start after its deadline [ns].
    pub max_late_ns: u64,
    /// The last controller `seq` taken.
    pub last_controller_seq: Option<u32>,
    /// Plant time at exit [s].
    pub final_time_s: f64,
    /// Wall time of the run [s].
    pub wall_s: f64,
    /// Per DG: (ω_n [rad/s], V_n [V]) at exit.
    pub final_setpoints: Vec<(f64, f64)>,
    /// Setpoint saturation events of the plant.
    pub saturation_events: u64,
    /// The plant's error, if it diverged.
    pub plant_error: Option<String>,
    /// The link's counters.
    pub link: LinkStats,
    /// The bound local address.
    pub local_addr: Option<SocketAddr>,
}

/// A configuration the emulator refuses, or a failure to set it up. Found in
/// [`Emulator::open`], never in the loop.
#[derive(Debug, thiserror::Error)]
pub enum EmuError {
    /// Plant parameters refused or the plant could not be built.
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    /// The attack configuration was refused.
    #[error("attack: {0}")]
    Attack(#[from] AttackError),
    /// A signal map was refused (or does not fit the format).
    #[error("signals: {0}")]
    Signals(#[from] SignalError),
    /// The maps address a different number of DGs than the plant has.
    #[error("signal maps address {maps} DGs, the plant has {plant}")]
    DgCount {
        /// DGs in the maps.
        maps: usize,
        /// DGs in the plant.
        plant: usize,
    },
    /// `period_s` is not a positive integer multiple of the plant step.
    #[error(
        "period_s = {period_s} s is not a positive integer multiple of the plant step {step_s} s"
    )]
    Period {
        /// The period asked for.
        period_s: f64,
        /// The plant's fixed step.
        step_s: f64,
    },
    /// A lockstep-only option (`reply = on-receipt`, `paced_controller`) with realtime pacing.
    #[error("{key} applies to lockstep pacing only")]
    LockstepOnly {
        /// Field name (`reply`).
        key: &'static str,
    },
    /// A numeric option out of range.
    #[error("{key} = {value}: {reason}")]
    Invalid {
        /// Field name (`watchdog_after_s`).
        key: &'static str,
        /// The value.
        value: f64,
        /// What is wrong.
        reason: &'static str,
    },
    /// The socket could not be opened.
    #[error("{0}")]
    Link(#[from] LinkError),
}

/// What a validated controller frame asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Cmd {
    Sync,
    Run,
    FailSafe,
}

/// What one receive produced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Taken {
    Nothing,
    Valid(u32, Cmd),
    Rejected,
}

/// Why a controller frame was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Refusal {
    Length,
    NonFinite,
    Mode,
}

/// Allocated-once working storage.
struct Buffers {
    /// Received controller values (capacity: see `open`).
    rx: Box<[f64]>,
    /// Plant frame being sent.
    tx: Box<[f64]>,
    /// Last frame sent (lockstep duplicate answers).
    last_tx: Box<[f64]>,
    meas: Box<[DgMeasurement]>,
    /// Controller rates held (ZOH): (u_f, u_v) per DG.
    u: Box<[(f64, f64)]>,
    mu: Box<[(f64, f64)]>,
    u_f: Box<[f64]>,
    u_v: Box<[f64]>,
}

/// An emulator with its socket bound and everything allocated; [`Emulator::run`] serves it.
pub struct Emulator {
    cfg: EmuConfig,
    plant: Plant,
    attack: Attack,
    link: Link,
    plant_layout: PlantFrameLayout,
    ctrl_layout: ControllerFrameLayout,
    buf: Buffers,
    /// Periods advanced (plant time = k · period).
    k: u64,
    /// `duration_s` in periods.
    k_end: Option<u64>,
    /// Plant frames sent (the next plant `seq`).
    sent: u64,
    /// Seq of the last valid controller frame taken.
    last_seq: Option<u32>,
    /// Seq of the last lockstep frame that advanced the plant.
    last_advanced: Option<u32>,
    /// Lockstep with `actuation` faults: the delay line the rates pass through.
    line: Option<DelayLine>,
    report: EmuReport,
}

impl std::fmt::Debug for Emulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Emulator")
            .field("mode", &self.cfg.mode)
            .field("period_s", &self.cfg.period_s)
            .field("local_addr", &self.report.local_addr)
            .finish_non_exhaustive()
    }
}

/// Open and serve until `stop`, `duration_s` or (lockstep) idle; see [`Emulator::run`].
pub fn run(cfg: &EmuConfig, stop: &AtomicBool) -> Result<EmuReport, EmuError> {
    Ok(Emulator::open(cfg)?.run(stop))
}

fn positive(key: &'static str, value: f64) -> Result<(), EmuError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(EmuError::Invalid {
            key,
            value,
            reason: "must be a positive finite number",
        })
    }
}

impl Emulator {
    /// Validate the configuration, build the plant (including its settle phase), bind the
    /// socket and allocate every buffer. All configuration errors are found here.
    pub fn open(cfg: &EmuConfig) -> Result<Emulator, EmuError> {
        positive("watchdog_after_s", cfg.watchdog_after_s)?;
        positive("idle_exit_s", cfg.idle_exit_s)?;
        if !(cfg.spin_s.is_finite() && cfg.spin_s >= 0.0) {
            return Err(EmuError::Invalid {
                key: "spin_s",
                value: cfg.spin_s,
                reason: "must be a non-negative finite number",
            });
        }
        if let Some(d) = cfg.duration_s {
            if !(d.is_finite() && d >= 0.0) {
                return Err(EmuError::Invalid {
                    key: "duration_s",
                    value: d,
                    reason: "must be a non-negative finite number",
                });
            }
        }
        if cfg.mode == EmuMode::Realtime {
            if cfg.reply != Reply::AfterStep {
                return Err(EmuError::LockstepOnly { key: "reply" });
            }
            if cfg.paced_controller {
                return Err(EmuError::LockstepOnly {
                    key: "paced_controller",
                });
            }
            if !cfg.actuation.is_clean() {
                return Err(EmuError::LockstepOnly { key: "actuation" });
            }
        }
        cfg.plant.validate()?;
        let n = cfg.plant.dg.len();
        let period_err = EmuError::Period {
            period_s: cfg.period_s,
            step_s: cfg.plant.step_s,
        };
        if !(cfg.period_s.is_finite() && cfg.period_s > 0.0) {
            return Err(period_err);
        }
        let plant = Plant::new(&cfg.plant)?;
        match plant.steps_per(cfg.period_s) {
            Ok(s) if s >= 1 => {}
            _ => return Err(period_err),
        }
        let line = (!cfg.actuation.is_clean())
            .then(|| DelayLine::new(cfg.actuation, &plant, cfg.period_s))
            .transpose()?;
        let attack = Attack::new(&cfg.attack, n)?;
        let pmap = cfg
            .plant_map
            .clone()
            .unwrap_or_else(|| SignalMap::plant_to_controller_default(n));
        let cmap = cfg
            .controller_map
            .clone()
            .unwrap_or_else(|| SignalMap::controller_to_plant_default(n));
        let maps = SignalMaps::new(pmap, cmap)?;
        maps.check_format(&cfg.link.format)?;
        if maps.n_dg() != n {
            return Err(EmuError::DgCount {
                maps: maps.n_dg(),
                plant: n,
            });
        }
        let plant_layout = maps.plant_layout().clone();
        let ctrl_layout = maps.controller_layout().clone();

        let mut link_cfg = cfg.link.clone();
        link_cfg.dev_id = cfg.dev_id;
        if link_cfg.echo_slot.is_none() {
            link_cfg.echo_slot = ctrl_layout.echo_seq;
        }
        if link_cfg.seq_slot.is_none() {
            link_cfg.seq_slot = Some(ctrl_layout.seq);
        }
        // A restarted controller is answered at once: in lockstep it repeats its first number
        // until answered, so a confirming run could never form (hil_bridge::seq).
        link_cfg.confirm_restart = false;
        let link = Link::open(&link_cfg)?;
        let local_addr = link.local_addr().ok();

        // Raw frames decode exactly the map's count; the others get room for any legal frame,
        // so a too-long frame reaches us and is counted as a wrong length.
        let rx_cap = match cfg.link.format {
            Format::Raw { .. } => ctrl_layout.len,
            f => f.max_values().min(MAX_LINK_VALUES).max(ctrl_layout.len),
        };
        let buf = Buffers {
            rx: vec![0.0; rx_cap].into_boxed_slice(),
            tx: vec![0.0; plant_layout.len].into_boxed_slice(),
            last_tx: vec![0.0; plant_layout.len].into_boxed_slice(),
            meas: vec![DgMeasurement::default(); n].into_boxed_slice(),
            u: vec![(0.0, 0.0); n].into_boxed_slice(),
            mu: vec![(0.0, 0.0); n].into_boxed_slice(),
            u_f: vec![0.0; n].into_boxed_slice(),
            u_v: vec![0.0; n].into_boxed_slice(),
        };
        let k_end = cfg
            .duration_s
            .map(|d| (d / cfg.period_s - 1e-9).ceil().max(0.0) as u64);
        let report = EmuReport {
            mode: cfg.mode,
            exit: ExitReason::Stopped,
            period_s: cfg.period_s,
            frames_sent: 0,
            frames_received: 0,
            frames_applied: 0,
            sync_frames: 0,
            failsafe_frames: 0,
            rejected: 0,
            rejected_nonfinite: 0,
            rejected_length: 0,
            rejected_mode: 0,
            duplicates_replied: 0,
            watchdog_trips: 0,
            watchdog_recoveries: 0,
            watchdog_periods: 0,
            watchdog_tripped_at_exit: false,
            periods: 0,
            overruns: 0,
            slips: 0,
            max_late_ns: 0,
            last_controller_seq: None,
            final_time_s: 0.0,
            wall_s: 0.0,
            final_setpoints: Vec::with_capacity(n),
            saturation_events: 0,
            plant_error: None,
            link: link.stats(),
            local_addr,
        };
        Ok(Emulator {
            cfg: cfg.clone(),
            plant,
            attack,
            link,
            plant_layout,
            ctrl_layout,
            buf,
            k: 0,
            k_end,
            sent: 0,
            last_seq: None,
            last_advanced: None,
            line,
            report,
        })
    }

    /// The bound local address (to learn the port when `link.local` had port 0).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.report.local_addr
    }

    /// The plant (e.g. to read its initial state before serving).
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// Serve until `stop` is set, `duration_s` of plant time is done, or (lockstep) no
    /// controller frame came for `idle_exit_s`, or the plant diverged. Consumes the emulator:
    /// a new run is a new emulator (plant `seq` from 0 again, as a restarted OP5650).
    pub fn run(mut self, stop: &AtomicBool) -> EmuReport {
        let start = Instant::now();
        let exit = match self.cfg.mode {
            EmuMode::Realtime => self.run_realtime(stop, start),
            EmuMode::Lockstep => self.run_lockstep(stop, start),
        };
        self.finish(exit, start)
    }

    fn finish(mut self, exit: ExitReason, start: Instant) -> EmuReport {
        let final_time_s = self.time();
        let mut r = self.report;
        r.exit = exit;
        r.wall_s = start.elapsed().as_secs_f64();
        r.frames_sent = self.sent;
        r.periods = self.k;
        r.final_time_s = final_time_s;
        r.last_controller_seq = self.last_seq;
        r.saturation_events = self.plant.saturation_events();
        r.link = self.link.stats();
        self.plant.measure(&mut self.buf.meas);
        r.final_setpoints.clear();
        r.final_setpoints
            .extend(self.buf.meas.iter().map(|m| (m.omega_n, m.v_n)));
        r
    }

    /// Plant time: periods advanced × period (the expression `resync sim` uses).
    fn time(&self) -> f64 {
        self.k as f64 * self.cfg.period_s
    }

    fn done(&self) -> bool {
        self.k_end.is_some_and(|e| self.k >= e)
    }

    /// Validate the frame in `buf.rx[..count]`. O(slots), no allocation.
    fn validate(&self, count: usize) -> Result<(u32, Cmd), Refusal> {
        let l = &self.ctrl_layout;
        if count != l.len {
            return Err(Refusal::Length);
        }
        let v = self.buf.rx.get(..count).ok_or(Refusal::Length)?;
        if v.iter().any(|x| !x.is_finite()) {
            return Err(Refusal::NonFinite);
        }
        let cmd = match l.mode.and_then(|s| v.get(s).copied()) {
            None => Cmd::Run,
            Some(m) if m == MODE_RUN => Cmd::Run,
            Some(m) if m == MODE_SYNC => Cmd::Sync,
            Some(m) if m == MODE_FAILSAFE => Cmd::FailSafe,
            Some(_) => return Err(Refusal::Mode),
        };
        let seq = v.get(l.seq).copied().unwrap_or(0.0) as u32;
        Ok((seq, cmd))
    }

    /// Receive the newest controller frame and validate it; count refusals. No allocation.
    fn take_frame(&mut self, now_ns: u64) -> Taken {
        let Some(h) = self.link.recv_latest(now_ns, &mut self.buf.rx) else {
            return Taken::Nothing;
        };
        match self.validate(h.count) {
            Ok((slot_seq, cmd)) => {
                // The header's sequence when the format has one (the one the link tracked).
                let seq = h.seq.unwrap_or(slot_seq);
                let r = &mut self.report;
                r.frames_received += 1;
                match cmd {
                    Cmd::Sync => r.sync_frames += 1,
                    Cmd::Run => {}
                    Cmd::FailSafe => r.failsafe_frames += 1,
                }
                Taken::Valid(seq, cmd)
            }
            Err(why) => {
                let r = &mut self.report;
                r.rejected += 1;
                match why {
                    Refusal::Length => r.rejected_length += 1,
                    Refusal::NonFinite => r.rejected_nonfinite += 1,
                    Refusal::Mode => r.rejected_mode += 1,
                }
                Taken::Rejected
            }
        }
    }

    /// Copy the rates of the frame in `buf.rx` into the held `buf.u`. O(DGs).
    fn hold_rates(&mut self) {
        for (u, s) in self.buf.u.iter_mut().zip(self.ctrl_layout.dg.iter()) {
            let get = |i: usize| self.buf.rx.get(i).copied().unwrap_or(0.0);
            *u = (get(s.u_f), get(s.u_v));
        }
    }

    /// ū = u + μ(t) (eq 5+), `set_rates`, advance one period. `zero`: u = 0. Returns false if
    /// the plant diverged (error kept in the report). Cost: one period of RK4 steps.
    fn step(&mut self, zero: bool) -> bool {
        let t = self.time();
        self.attack.eval(t, &mut self.buf.mu);
        if let Some(line) = self.line.as_mut() {
            // Lockstep through the delay line: this frame (zero rates for fail-safe) joins
            // the line, which integrates the period with whatever has arrived.
            if zero {
                self.buf.u.iter_mut().for_each(|u| *u = (0.0, 0.0));
            }
            line.offer(self.k, self.last_seq.unwrap_or(0), &self.buf.u);
            return match line.advance(&mut self.plant, self.k, &self.buf.mu) {
                Ok(()) => {
                    self.k += 1;
                    true
                }
                Err(e) => {
                    self.report.plant_error = Some(format!("at t = {t} s: {e}"));
                    false
                }
            };
        }
        let b = &mut self.buf;
        for i in 0..b.u.len() {
            let (uf, uv) = if zero { (0.0, 0.0) } else { b.u[i] };
            b.u_f[i] = uf + b.mu[i].0;
            b.u_v[i] = uv + b.mu[i].1;
        }
        self.plant.set_rates(&b.u_f, &b.u_v);
        match self.plant.advance(self.cfg.period_s) {
            Ok(()) => {
                self.k += 1;
                true
            }
            Err(e) => {
                self.report.plant_error = Some(format!("at t = {t} s: {e}"));
                false
            }
        }
    }

    /// Measure, fill the plant frame, send it with the next plant `seq`. O(slots), no
    /// allocation.
    fn send_measurement(&mut self, now_ns: u64) {
        self.plant.measure(&mut self.buf.meas);
        let seq = self.sent as u32;
        let l = &self.plant_layout;
        let tx = &mut self.buf.tx;
        let mut put = |slot: usize, v: f64| {
            if let Some(d) = tx.get_mut(slot) {
                *d = v;
            }
        };
        put(l.seq, f64::from(seq));
        if let Some(s) = l.t_sim {
            put(s, self.k as f64 * self.cfg.period_s);
        }
        if let Some(s) = l.echo_seq {
            // Through a delay line the echo names the frame acting now, not the last taken.
            let echo = match &self.line {
                Some(line) => line.echo(),
                None => self.last_seq,
            };
            put(s, echo.map_or(NO_ECHO, f64::from));
        }
        for (slots, m) in l.dg.iter().zip(self.buf.meas.iter()) {
            put(slots.omega, m.omega);
            put(slots.v_od, m.v_od);
            put(slots.p, m.p);
            put(slots.q, m.q);
            put(slots.omega_n, m.omega_n);
            put(slots.v_n, m.v_n);
        }
        self.link.send_at(seq, &self.buf.tx, now_ns);
        self.buf.last_tx.copy_from_slice(&self.buf.tx);
        self.sent += 1;
    }

    /// Send the last reply again under a new plant `seq` (a duplicate controller frame).
    fn resend_last(&mut self, now_ns: u64) {
        if self.sent == 0 {
            return;
        }
        let seq = self.sent as u32;
        let slot = self.plant_layout.seq;
        if let Some(d) = self.buf.last_tx.get_mut(slot) {
            *d = f64::from(seq);
        }
        self.link.send_at(seq, &self.buf.last_tx, now_ns);
        self.sent += 1;
        self.report.duplicates_replied += 1;
    }

    fn run_realtime(&mut self, stop: &AtomicBool, start: Instant) -> ExitReason {
        let period = Duration::from_secs_f64(self.cfg.period_s);
        let spin = Duration::from_secs_f64(self.cfg.spin_s);
        let wd_periods = (self.cfg.watchdog_after_s / self.cfg.period_s - 1e-9)
            .ceil()
            .max(1.0) as u64;
        // Periods since the last valid frame; None before the first (watchdog not armed).
        let mut since: Option<u64> = None;
        let mut tripped = false;
        // Whether the held rates are zero by command (sync / fail-safe).
        let mut zero_cmd = true;
        let mut anchor = start;
        let mut j: u64 = 0;
        loop {
            if stop.load(Ordering::Relaxed) {
                return ExitReason::Stopped;
            }
            if self.done() {
                return ExitReason::Duration;
            }
            let deadline = anchor + period.saturating_mul(j as u32);
            sleep_until(deadline, spin, stop);
            let now = Instant::now();
            let late = now.saturating_duration_since(deadline);
            let late_ns = u64::try_from(late.as_nanos()).unwrap_or(u64::MAX);
            self.report.max_late_ns = self.report.max_late_ns.max(late_ns);
            let now_ns = ns_since(start, now);

            if let Taken::Valid(seq, cmd) = self.take_frame(now_ns) {
                self.last_seq = Some(seq);
                since = Some(0);
                if tripped {
                    tripped = false;
                    self.report.watchdog_recoveries += 1;
                }
                match cmd {
                    Cmd::Run => {
                        self.hold_rates();
                        self.report.frames_applied += 1;
                        zero_cmd = false;
                    }
                    Cmd::Sync | Cmd::FailSafe => zero_cmd = true,
                }
            }
            if let Some(s) = since {
                if !tripped && s >= wd_periods {
                    tripped = true;
                    self.report.watchdog_trips += 1;
                }
            }
            if tripped {
                self.report.watchdog_periods += 1;
            }
            if !self.step(zero_cmd || tripped) {
                self.report.watchdog_tripped_at_exit = tripped;
                return ExitReason::PlantDiverged;
            }
            since = since.map(|s| s.saturating_add(1));
            self.send_measurement(ns_since(start, Instant::now()));
            self.report.watchdog_tripped_at_exit = tripped;

            // Next deadline; never a burst: more than a period behind → re-anchor.
            j += 1;
            if j >= u64::from(u32::MAX) {
                anchor += period.saturating_mul(j as u32);
                j = 0;
            }
            let next = anchor + period.saturating_mul(j as u32);
            let after = Instant::now();
            if after > next {
                self.report.overruns += 1;
                if after > next + period {
                    self.report.slips += 1;
                    anchor = after;
                    j = 0;
                }
            }
        }
    }

    fn run_lockstep(&mut self, stop: &AtomicBool, start: Instant) -> ExitReason {
        let watchdog = Duration::from_secs_f64(self.cfg.watchdog_after_s);
        let idle = Duration::from_secs_f64(self.cfg.idle_exit_s);
        let on_receipt = self.cfg.reply == Reply::OnReceipt;
        // Paced controller: from taking a frame, sleep this long before polling again.
        let pace = self.cfg.paced_controller.then(|| {
            Duration::from_secs_f64(self.cfg.period_s)
                .saturating_sub(Duration::from_secs_f64(self.cfg.spin_s))
        });
        let mut last_frame = Instant::now();
        let mut tripped = false;
        let mut dup_seen = self.link.stats().seq.duplicated;
        // Poll: spin (yielding) for a while after activity, then sleep between polls.
        const SPIN_AFTER_ACTIVITY: Duration = Duration::from_millis(2);
        const POLL_SLEEP: Duration = Duration::from_micros(100);
        loop {
            if stop.load(Ordering::Relaxed) {
                return ExitReason::Stopped;
            }
            if self.done() {
                return ExitReason::Duration;
            }
            let now = Instant::now();
            let now_ns = ns_since(start, now);
            let frame = self.take_frame(now_ns);
            let dups = self.link.stats().seq.duplicated;
            match frame {
                Taken::Valid(seq, cmd) => {
                    last_frame = now;
                    if tripped {
                        tripped = false;
                        self.report.watchdog_recoveries += 1;
                    }
                    self.report.watchdog_tripped_at_exit = false;
                    if self.last_advanced == Some(seq) && cmd != Cmd::Sync {
                        // Already advanced for this seq (a restarted tracker let it through).
                        self.resend_last(now_ns);
                        continue;
                    }
                    self.last_seq = Some(seq);
                    match cmd {
                        // A sync starts a new exchange: the next run frame advances whatever
                        // its seq (a restarted controller counts from 0 again).
                        Cmd::Sync => {
                            self.last_advanced = None;
                            self.send_measurement(ns_since(start, Instant::now()));
                        }
                        Cmd::Run | Cmd::FailSafe => {
                            let zero = cmd == Cmd::FailSafe;
                            if !zero {
                                self.hold_rates();
                                self.report.frames_applied += 1;
                            }
                            if on_receipt {
                                self.send_measurement(ns_since(start, Instant::now()));
                            }
                            if !self.step(zero) {
                                return ExitReason::PlantDiverged;
                            }
                            self.last_advanced = Some(seq);
                            if !on_receipt {
                                self.send_measurement(ns_since(start, Instant::now()));
                            }
                        }
                    }
                    dup_seen = self.link.stats().seq.duplicated;
                    if let Some(p) = pace {
                        sleep_until(now + p, Duration::ZERO, stop);
                    }
                    continue;
                }
                Taken::Rejected => {
                    // Not applied, not advanced: answer with the unchanged measurement (its
                    // echo_seq is still the last valid frame's), so the controller learns it
                    // at once instead of at its own timeout.
                    self.send_measurement(now_ns);
                    dup_seen = self.link.stats().seq.duplicated;
                    continue;
                }
                Taken::Nothing if dups > dup_seen => {
                    // The controller repeated a frame (its reply was lost or late): answer
                    // again, do not advance.
                    dup_seen = dups;
                    last_frame = now;
                    self.resend_last(now_ns);
                    continue;
                }
                Taken::Nothing => {}
            }
            let quiet = now.saturating_duration_since(last_frame);
            if quiet >= idle {
                return ExitReason::Idle;
            }
            if self.last_seq.is_some() && !tripped && quiet >= watchdog {
                // No time passes in lockstep: the rates are zero until a frame comes anyway.
                tripped = true;
                self.report.watchdog_trips += 1;
                self.report.watchdog_tripped_at_exit = true;
            }
            if quiet < SPIN_AFTER_ACTIVITY {
                std::thread::yield_now();
            } else {
                std::thread::sleep(POLL_SLEEP);
            }
        }
    }
}

fn ns_since(start: Instant, now: Instant) -> u64 {
    u64::try_from(now.saturating_duration_since(start).as_nanos()).unwrap_or(u64::MAX)
}

/// Sleep until `deadline − spin`, then spin (yielding) to the deadline. Returns early if `stop`
/// is set (sleeps are cut into ≤ 10 ms pieces for that).
fn sleep_until(deadline: Instant, spin: Duration, stop: &AtomicBool) {
    const SLICE: Duration = Duration::from_millis(10);
    loop {
        let now = Instant::now();
        if now >= deadline || stop.load(Ordering::Relaxed) {
            return;
        }
        let left = deadline - now;
        if left > spin {
            std::thread::sleep((left - spin).min(SLICE));
        } else {
            std::thread::yield_now();
        }
    }
}
