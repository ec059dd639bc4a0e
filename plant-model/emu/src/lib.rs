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

#![deny(unsafe_code)]
#![warn(missing_docs)]

use std::net::SocketAddr;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use hil_bridge::link::{Link, MAX_LINK_VALUES};
use hil_bridge::signals::{ControllerFrameLayout, PlantFrameLayout, SignalMap, SignalMaps};
use hil_bridge::wire::Format;

use plant_model::actuation::DelayLine;
use plant_model::attack::Attack;
use plant_model::{DgMeasurement, Plant};

mod clock;
mod config;
mod frame;
mod lockstep;
mod realtime;
mod report;
mod step;

pub use config::{
    EmuConfig, EmuError, EmuMode, Reply, DEFAULT_IDLE_EXIT_S, DEFAULT_RATE_HZ, DEFAULT_SPIN_S,
    DEFAULT_WATCHDOG_S,
};
pub use frame::{measurement, MODE_FAILSAFE, MODE_RUN, MODE_SYNC, NO_ECHO};
pub use report::{EmuReport, ExitReason};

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

impl Emulator {
    /// Validate the configuration, build the plant (including its settle phase), bind the
    /// socket and allocate every buffer. All configuration errors are found here.
    pub fn open(cfg: &EmuConfig) -> Result<Emulator, EmuError> {
        cfg.check_options()?;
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
        link_cfg.rx_ints = ctrl_layout.int_slots();
        link_cfg.tx_ints = plant_layout.int_slots();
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
        let report = EmuReport::new(cfg.mode, cfg.period_s, n, link.stats(), local_addr);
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
        // The emulator's clock is ns since `start`; the wall clock read here, once, lets the
        // link stamp villas frames with CLOCK_REALTIME (as VILLASnode does).
        let unix_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX));
        self.link.set_wall_offset(unix_ns);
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
}
