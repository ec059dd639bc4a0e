//! `op5650-emu`: the software OP5650. The plant of [`plant_model::Plant`], served on UDP exactly as the
//! real-time simulator serves it (the formats and signal maps of `hil-bridge`), in one of two
//! modes:
//!
//! - [`EmuMode::Realtime`]: a fixed-period loop at absolute deadlines (`start + k·period`;
//!   sleep, then a short spin). Each period: take the newest valid controller frame
//!   ([`Link::recv_latest`]), hold its rates (ZOH), add the attack μ(t), advance one period,
//!   send the measurement. The **model-side watchdog** (the one `opalrt/README.md` asks OPAL-RT
//!   users to build) opens the DG's secondary input (ū = 0: no rate, no attack) when no valid frame came for
//!   `watchdog_after_s` of plant time; setpoints then hold. It re-arms on the next valid frame
//!   (in realtime, on the next valid `run` frame: fail-safe frames keep the input open).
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
//! The plant is served on **ports**: by default one port, the single link carrying every DG in
//! one frame; with [`EmuConfig::per_dg_links`] one port per DG (a distributed controller, one
//! process per DG), port i carrying DG i + 1 alone under the 1-DG maps with `dev_id = i + 1`.
//! Then lockstep advances the plant once every port has sent its run or fail-safe frame for
//! the period and answers each port with its DG's measurement; realtime takes each port's
//! newest frame every period and keeps one model-side watchdog per port (a silent port's DG
//! alone falls back to zero rates). Work per period is O(ports · slots) besides the plant.
//!
//! Frames from the controller are refused and counted (never applied) when their length is
//! not the controller map's, a value is not finite, or `mode` is not 0, 1 or 2; in lockstep a
//! refused frame is answered with the unchanged measurement (`echo_seq` still the last valid
//! frame's). A duplicate in lockstep is answered again with the last reply, not advanced.
//! `echo_seq` is −1 before any valid controller frame.
//!
//! The hot loop allocates nothing: every buffer is sized in [`Emulator::open`]. Time comes from
//! one `Instant` taken at the start of [`Emulator::run`]; the plant, the attack and the links
//! are handed the time, as everywhere in resync. See `docs/emulator.md`.

#![deny(unsafe_code)]
#![warn(missing_docs)]

use std::net::SocketAddr;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use plant_model::actuation::DelayLine;
use plant_model::attack::Attack;
use plant_model::{DgMeasurement, Plant};

mod clock;
mod config;
mod frame;
mod lockstep;
mod port;
mod realtime;
mod report;
mod step;

pub use config::{
    EmuConfig, EmuError, EmuMode, PerDgLinksError, Reply, DEFAULT_IDLE_EXIT_S, DEFAULT_RATE_HZ,
    DEFAULT_SPIN_S, DEFAULT_WATCHDOG_S,
};
pub use frame::{measurement, MODE_FAILSAFE, MODE_RUN, MODE_SYNC, NO_ECHO};
pub use report::{EmuReport, ExitReason, PortReport};

use port::Port;

/// Allocated-once working storage of the plant side (every DG); the ports have their own
/// frame buffers.
struct Buffers {
    meas: Box<[DgMeasurement]>,
    /// Controller rates held (ZOH): (u_f, u_v) per DG.
    u: Box<[(f64, f64)]>,
    mu: Box<[(f64, f64)]>,
    u_f: Box<[f64]>,
    u_v: Box<[f64]>,
}

/// An emulator with its sockets bound and everything allocated; [`Emulator::run`] serves it.
pub struct Emulator {
    cfg: EmuConfig,
    plant: Plant,
    attack: Attack,
    /// The links: one carrying every DG, or one per DG in DG order.
    ports: Vec<Port>,
    buf: Buffers,
    /// Periods advanced (plant time = k · period).
    k: u64,
    /// `duration_s` in periods.
    k_end: Option<u64>,
    /// Lockstep with `actuation` faults: the delay line the rates pass through.
    line: Option<DelayLine>,
    report: EmuReport,
}

impl std::fmt::Debug for Emulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Emulator")
            .field("mode", &self.cfg.mode)
            .field("period_s", &self.cfg.period_s)
            .field("ports", &self.ports.len())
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
    /// sockets and allocate every buffer. All configuration errors are found here.
    pub fn open(cfg: &EmuConfig) -> Result<Emulator, EmuError> {
        cfg.check_options()?;
        cfg.plant.validate()?;
        cfg.check_per_dg_links()?;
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
        let ports = port::open_ports(cfg)?;
        let buf = Buffers {
            meas: vec![DgMeasurement::default(); n].into_boxed_slice(),
            u: vec![(0.0, 0.0); n].into_boxed_slice(),
            mu: vec![(0.0, 0.0); n].into_boxed_slice(),
            u_f: vec![0.0; n].into_boxed_slice(),
            u_v: vec![0.0; n].into_boxed_slice(),
        };
        let k_end = cfg
            .duration_s
            .map(|d| (d / cfg.period_s - 1e-9).ceil().max(0.0) as u64);
        let local_addr = ports.first().and_then(Port::local_addr);
        let listed = if cfg.per_dg_links.is_some() {
            ports.len()
        } else {
            0
        };
        let report = EmuReport::new(cfg.mode, cfg.period_s, n, listed, local_addr);
        Ok(Emulator {
            cfg: cfg.clone(),
            plant,
            attack,
            ports,
            buf,
            k: 0,
            k_end,
            line,
            report,
        })
    }

    /// The bound local address (to learn the port when `link.local` had port 0); with one
    /// link per DG, the first link's.
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.report.local_addr
    }

    /// The bound local address of every link, in DG order with one link per DG (one entry
    /// with the single link).
    pub fn local_addrs(&self) -> Vec<Option<SocketAddr>> {
        self.ports.iter().map(Port::local_addr).collect()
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
        for port in &mut self.ports {
            port.link.set_wall_offset(unix_ns);
        }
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
        r.periods = self.k;
        r.final_time_s = final_time_s;
        r.saturation_events = self.plant.saturation_events();
        // Totals over the ports; a single port's link counters are its own exactly.
        for (i, port) in self.ports.iter_mut().enumerate() {
            let p = port.finish();
            r.add_port(p);
            if i == 0 {
                r.link = p.link;
            } else {
                r.link.merge(&p.link);
            }
        }
        if self.cfg.per_dg_links.is_some() {
            r.ports.extend(self.ports.iter().map(|p| p.report.clone()));
        }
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
