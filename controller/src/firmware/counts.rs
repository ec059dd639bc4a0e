//! [`CycleCounts`]: what the firmware cycle counts, for the run's summary (`link.cycles`).

/// Counters the summary reports.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct CycleCounts {
    /// Cycles run.
    pub cycles: u64,
    /// Cycles in which the law stepped (a valid frame and `Reaction::Run`).
    pub law_steps: u64,
    /// Plant frames accepted (new, answering us, finite and in range).
    pub frames_ok: u64,
    /// Plant frames refused (non-finite, out of range, or a foreign echo).
    pub frames_rejected: u64,
    /// Cycles with no new plant frame (outside lockstep, which resends instead).
    pub cycles_without_frame: u64,
    /// Engineering clamps applied by the law (sum of [`crate::law::StepReport::clamps`]).
    pub clamp_events: u64,
    /// Non-finite law values replaced (sum of [`crate::law::StepReport::nonfinite`]).
    pub nonfinite_events: u64,
    /// Rates zeroed by the output guard ([`crate::watchdog::sanitize_rates`]) before encoding.
    pub outputs_sanitized: u64,
    /// Plant restarts the link saw (each resets the law's prediction).
    pub plant_restarts: u64,
    /// Lockstep: frames sent again after a timeout.
    pub resends: u64,
    /// Plant frames that repeated the last one's sequence (ignored).
    pub repeated_frames: u64,
    /// Loops whose estimated attack passed the actuator's authority (`crate::authority`).
    pub authority_events: u64,
    /// Plant frames whose echo_seq was not our last frame (it arrived late or was lost).
    pub echo_mismatches: u64,
    /// Plant frames refused because their echo_seq names no frame we sent in this run: they
    /// answer another controller (or an earlier run of this one) (also counted in
    /// `frames_rejected`).
    pub foreign_echoes: u64,
    /// A distributed agent in lockstep: cycles that found the plant frame waiting for a
    /// neighbour's message of the same period.
    pub neighbour_waits: u64,
    /// A distributed agent in lockstep: cycles after its last law step, until the plant
    /// answered its last frame (every neighbour had stepped on its last state).
    pub finishing_cycles: u64,
    /// Realtime on-frame with `t_sim` mapped: plant periods whose frame never reached the law,
    /// from the plant's own clock (each gap of k periods between accepted frames counts
    /// k − 1). Loss seen in the plant's data, whatever the datagram headers say.
    pub plant_periods_missed: u64,
}
