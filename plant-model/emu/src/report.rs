//! What a run did: [`EmuReport`] (the counters, serialised as the binary's JSON) and why it
//! ended ([`ExitReason`]).

use std::net::SocketAddr;

use hil_bridge::link::LinkStats;
use serde::Serialize;

use crate::config::EmuMode;

/// Why [`run`](crate::run) / [`Emulator::run`](crate::Emulator::run) returned.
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

impl EmuReport {
    /// All counters zero, `exit` = [`ExitReason::Stopped`] until the run sets it; room for the
    /// setpoints of `n` DGs so [`Emulator::run`](crate::Emulator::run) allocates nothing.
    pub(crate) fn new(
        mode: EmuMode,
        period_s: f64,
        n: usize,
        link: LinkStats,
        local_addr: Option<SocketAddr>,
    ) -> EmuReport {
        EmuReport {
            mode,
            exit: ExitReason::Stopped,
            period_s,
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
            link,
            local_addr,
        }
    }
}
