//! What a run did: [`EmuReport`] (the counters, serialised as the binary's JSON), the counters
//! of each link with one link per DG ([`PortReport`]), and why it ended ([`ExitReason`]).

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

/// What the emulator did. Serialisable; the binary prints it as JSON. With one link per DG
/// ([`EmuConfig::per_dg_links`](crate::EmuConfig::per_dg_links)) the frame, refusal, watchdog
/// and link counters are totals over the links (sums), and `ports` has each link's own.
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
    /// Realtime: periods advanced with the controller's rates zeroed by the watchdog (with
    /// one link per DG: summed over the links).
    pub watchdog_periods: u64,
    /// Whether the watchdog (of any link) was tripped when the run ended.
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
    /// The last controller `seq` taken (with one link per DG: the highest of the links').
    pub last_controller_seq: Option<u32>,
    /// Plant time at exit [s].
    pub final_time_s: f64,
    /// Wall time of the run [s].
    pub wall_s: f64,
    /// Lockstep: wall time from the start of the run to the first period advanced [s] (the
    /// controllers' start-up); `wall_s` minus it is the time the periods took.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub first_period_wall_s: Option<f64>,
    /// Per DG: (ω_n [rad/s], V_n [V]) at exit.
    pub final_setpoints: Vec<(f64, f64)>,
    /// Setpoint saturation events of the plant.
    pub saturation_events: u64,
    /// The plant's error, if it diverged.
    pub plant_error: Option<String>,
    /// The link's counters.
    pub link: LinkStats,
    /// The bound local address (with one link per DG: the first link's).
    pub local_addr: Option<SocketAddr>,
    /// With one link per DG: each link's counters, in DG order. Empty (and not serialised)
    /// with the single link.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub ports: Vec<PortReport>,
}

/// What one link did, with one link per DG
/// ([`EmuConfig::per_dg_links`](crate::EmuConfig::per_dg_links)). The fields mean what
/// [`EmuReport`]'s of the same name mean, for this link alone.
#[derive(Clone, Debug, Serialize)]
pub struct PortReport {
    /// The plant DG this link carries (1-based; `dg1` in the link's own frames).
    pub dg: usize,
    /// The bound local address.
    pub local_addr: Option<SocketAddr>,
    /// Plant frames sent on this link (its plant `seq` of the next frame, mod 2³²).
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
    /// Lockstep: duplicates answered again with the last reply.
    pub duplicates_replied: u64,
    /// Times this link's model-side watchdog fired.
    pub watchdog_trips: u64,
    /// Times it recovered.
    pub watchdog_recoveries: u64,
    /// Realtime: periods advanced with this link's DG's rates zeroed by its watchdog.
    pub watchdog_periods: u64,
    /// Whether its watchdog was tripped when the run ended.
    pub watchdog_tripped_at_exit: bool,
    /// The last controller `seq` taken on this link.
    pub last_controller_seq: Option<u32>,
    /// The link's counters.
    pub link: LinkStats,
}

impl PortReport {
    /// All counters zero, for the link carrying DG `dg` (1-based) bound to `local_addr`.
    pub(crate) fn new(dg: usize, local_addr: Option<SocketAddr>, link: LinkStats) -> PortReport {
        PortReport {
            dg,
            local_addr,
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
            last_controller_seq: None,
            link,
        }
    }
}

impl EmuReport {
    /// All counters zero, `exit` = [`ExitReason::Stopped`] until the run sets it; room for the
    /// setpoints of `n` DGs and `ports` port reports, so
    /// [`Emulator::run`](crate::Emulator::run) allocates nothing.
    pub(crate) fn new(
        mode: EmuMode,
        period_s: f64,
        n: usize,
        ports: usize,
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
            first_period_wall_s: None,
            final_setpoints: Vec::with_capacity(n),
            saturation_events: 0,
            plant_error: None,
            link: LinkStats::default(),
            local_addr,
            ports: Vec::with_capacity(ports),
        }
    }

    /// Add one port's counters to the totals (the link counters are merged by the caller, so
    /// a single link's are its own exactly). O(1).
    pub(crate) fn add_port(&mut self, p: &PortReport) {
        self.frames_sent += p.frames_sent;
        self.frames_received += p.frames_received;
        self.frames_applied += p.frames_applied;
        self.sync_frames += p.sync_frames;
        self.failsafe_frames += p.failsafe_frames;
        self.rejected += p.rejected;
        self.rejected_nonfinite += p.rejected_nonfinite;
        self.rejected_length += p.rejected_length;
        self.rejected_mode += p.rejected_mode;
        self.duplicates_replied += p.duplicates_replied;
        self.watchdog_trips += p.watchdog_trips;
        self.watchdog_recoveries += p.watchdog_recoveries;
        self.watchdog_periods += p.watchdog_periods;
        self.watchdog_tripped_at_exit |= p.watchdog_tripped_at_exit;
        self.last_controller_seq = self.last_controller_seq.max(p.last_controller_seq);
    }
}
