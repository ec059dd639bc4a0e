//! What the emulator is asked to do: [`EmuConfig`] with its pacing ([`EmuMode`]) and lockstep
//! answer timing ([`Reply`]), the defaults, and the configuration errors ([`EmuError`]) that
//! [`Emulator::open`](crate::Emulator::open) reports before anything is served.

use std::str::FromStr;

use hil_bridge::link::{LinkConfig, LinkError};
use hil_bridge::signals::{SignalError, SignalMap};
use serde::{Deserialize, Serialize};

use plant_model::actuation::ActuationFaults;
use plant_model::attack::{AttackConfig, AttackError};
use plant_model::{PlantError, PlantParams};

/// Default exchange rate [Hz].
pub const DEFAULT_RATE_HZ: f64 = 1000.0;
/// Default model-side watchdog timeout [s].
pub const DEFAULT_WATCHDOG_S: f64 = 0.050;
/// Default lockstep idle exit [s].
pub const DEFAULT_IDLE_EXIT_S: f64 = 5.0;
/// Default spin window before each realtime deadline [s].
pub const DEFAULT_SPIN_S: f64 = 50.0e-6;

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
    /// seen from the plant side); for `raw`, `seq_slot` likewise from the map. Unused with
    /// `per_dg_links`.
    pub link: LinkConfig,
    /// One link per DG, for a distributed controller (one process per DG, each with its own
    /// link to the plant). `None` (default): the single `link` carries every DG in one frame.
    /// `Some(v)`, `v.len()` = the plant's DG count: link i (bound to `v[i].local`, sending to
    /// `v[i].remote`) carries DG i + 1 alone, with the 1-DG default maps (its DG is `dg1` in
    /// that link's frames), `dev_id` = i + 1 (overriding `v[i].dev_id` and `dev_id`), and the
    /// echo and seq slots set as for `link`. Lockstep advances the plant once every link has
    /// sent its run (or fail-safe) frame for the period; realtime keeps one model-side
    /// watchdog per link. Not with `plant_map` / `controller_map`, `reply = on-receipt` or
    /// `actuation` faults ([`EmuError::PerDgLinks`]).
    pub per_dg_links: Option<Vec<LinkConfig>>,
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
    /// `dev_id` (villas `source_index`) of sent frames; overrides `link.dev_id` (with
    /// `per_dg_links`, link i sends i + 1 instead).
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
    /// Lockstep: the deterministic actuation link (`plant_model::actuation`): run frame k's
    /// rates reach the plant through a [`DelayLine`](plant_model::actuation::DelayLine) (delay in plant periods and µs, jitter, loss by
    /// seed) and `echo_seq` names the frame acting at the end of each period — the same model
    /// as `resync sim --faults`, so the two stay equal bit for bit. Default clean (the frame
    /// acts at once, as before).
    pub actuation: ActuationFaults,
}

impl EmuConfig {
    /// A configuration with the defaults: 1 kHz, realtime, no attack, one link, default maps,
    /// 50 ms watchdog, no duration, 5 s idle exit, `dev_id` 0, 50 µs spin, answer after the step,
    /// polling all the time.
    pub fn new(plant: PlantParams, link: LinkConfig) -> EmuConfig {
        EmuConfig {
            plant,
            attack: AttackConfig::default(),
            period_s: 1.0 / DEFAULT_RATE_HZ,
            mode: EmuMode::Realtime,
            link,
            per_dg_links: None,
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

    /// The checks that need neither the plant nor the socket, in the order
    /// [`Emulator::open`](crate::Emulator::open) reports them: the numeric options, then the
    /// lockstep-only options under realtime pacing.
    pub(crate) fn check_options(&self) -> Result<(), EmuError> {
        positive("watchdog_after_s", self.watchdog_after_s)?;
        positive("idle_exit_s", self.idle_exit_s)?;
        if !(self.spin_s.is_finite() && self.spin_s >= 0.0) {
            return Err(EmuError::Invalid {
                key: "spin_s",
                value: self.spin_s,
                reason: "must be a non-negative finite number",
            });
        }
        if let Some(d) = self.duration_s {
            if !(d.is_finite() && d >= 0.0) {
                return Err(EmuError::Invalid {
                    key: "duration_s",
                    value: d,
                    reason: "must be a non-negative finite number",
                });
            }
        }
        if self.mode == EmuMode::Realtime {
            if self.reply != Reply::AfterStep {
                return Err(EmuError::LockstepOnly { key: "reply" });
            }
            if self.paced_controller {
                return Err(EmuError::LockstepOnly {
                    key: "paced_controller",
                });
            }
            if !self.actuation.is_clean() {
                return Err(EmuError::LockstepOnly { key: "actuation" });
            }
        }
        Ok(())
    }

    /// The checks of `per_dg_links` (none without it): one link per DG of the plant, and none
    /// of the options it does not support.
    pub(crate) fn check_per_dg_links(&self) -> Result<(), EmuError> {
        let Some(links) = &self.per_dg_links else {
            return Ok(());
        };
        let dgs = self.plant.dg.len();
        let refusal = if links.len() != dgs {
            Some(PerDgLinksError::Count {
                links: links.len(),
                dgs,
            })
        } else if i16::try_from(dgs).is_err() {
            Some(PerDgLinksError::DevId { dgs })
        } else if self.plant_map.is_some() || self.controller_map.is_some() {
            Some(PerDgLinksError::Maps)
        } else if self.reply == Reply::OnReceipt {
            Some(PerDgLinksError::OnReceipt)
        } else if !self.actuation.is_clean() {
            Some(PerDgLinksError::Actuation)
        } else {
            None
        };
        refusal.map_or(Ok(()), |r| Err(EmuError::PerDgLinks(r)))
    }
}

/// Why [`EmuConfig::per_dg_links`] was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum PerDgLinksError {
    /// Not one link per DG.
    #[error("{links} links for a plant of {dgs} DGs: give one link per DG")]
    Count {
        /// Links given.
        links: usize,
        /// DGs in the plant.
        dgs: usize,
    },
    /// More DGs than a `dev_id` (i16) can number.
    #[error("{dgs} DGs: dev_id 1..={dgs} does not fit a 16-bit dev_id")]
    DevId {
        /// DGs in the plant.
        dgs: usize,
    },
    /// `plant_map` or `controller_map` set as well.
    #[error(
        "each link uses the 1-DG default signal maps; plant_map / controller_map cannot be set"
    )]
    Maps,
    /// `reply = on-receipt`.
    #[error("reply = on-receipt is not supported (lockstep answers after the step)")]
    OnReceipt,
    /// `actuation` faults.
    #[error("actuation faults (the delay line) are not supported")]
    Actuation,
}

/// A configuration the emulator refuses, or a failure to set it up. Found in
/// [`Emulator::open`](crate::Emulator::open), never in the loop.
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
    /// `per_dg_links` refused.
    #[error("per_dg_links: {0}")]
    PerDgLinks(PerDgLinksError),
    /// The socket could not be opened.
    #[error("{0}")]
    Link(#[from] LinkError),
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
