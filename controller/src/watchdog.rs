//! Watchdogs: named timeouts with defined reactions, as a pure state machine. The caller passes
//! the time in ([`Watchdog::on_cycle`]); nothing here reads a clock, except the [`Supervisor`]
//! thread, which exists to notice that the real-time thread stopped passing time in at all.
//!
//! | watchdog | trigger (default) | reaction |
//! | --- | --- | --- |
//! | `hold_after_periods` | link silent 3 periods | [`LinkState::Holding`]: zero rates, adaptation (φ, φ̂) frozen |
//! | `failsafe_after_ms` | link silent 100 ms | [`LinkState::FailSafe`]: zero rates or ramp to nominal (`failsafe`) |
//! | `recover_after_ms` | 50 ms of healthy frames | leave FailSafe (hysteresis) |
//! | `ranges` | a non-finite or out-of-range input | frame rejected and counted ([`validate_frame`]) |
//! | `overrun_streak` | 5 consecutive overruns | Degraded (reported; cleared after `degraded_clear_cycles` on-time cycles) |
//! | `stall_after_ms` | RT heartbeat still for 20 ms | [`Supervisor`] sends the fail-safe frame, records it |
//! | SIGINT/SIGTERM | [`crate::rtsys::shutdown_flag`] | [`Watchdog::force_failsafe`], one fail-safe frame, summary |
//!
//! Degraded is a flag orthogonal to the link state: it says the *loop* is late, the link state
//! says whether the *plant* is heard. A late loop with a live link still runs the law (its `dt`
//! grows by the skipped periods), so Degraded changes no reaction; it is logged and reported.
//! Every change of either is a [`Transition`] with its time, kept in a fixed ring
//! ([`TRANSITION_LOG`] entries, oldest overwritten and counted) that the cycle drains into
//! telemetry. Nothing non-finite leaves the controller: [`sanitize_rates`] is the last guard
//! before the encoder, in every state.
use crate::executor::Nanos;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

/// A configuration key and why its value is refused; found at load time.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{key}: {reason}")]
pub struct ConfigError {
    pub key: &'static str,
    pub reason: String,
}

impl ConfigError {
    pub fn new(key: &'static str, reason: impl Into<String>) -> ConfigError {
        ConfigError {
            key,
            reason: reason.into(),
        }
    }
}

/// What the fail-safe state sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailSafeAction {
    /// All rates zero: the plant holds its setpoints.
    #[default]
    ZeroRates,
    /// Rates that ramp the setpoints to nominal, within the law's rate limits.
    RampToNominal,
}

/// An accepted interval `[min, max]` for one kind of input.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Band {
    pub min: f64,
    pub max: f64,
}

impl Band {
    pub const fn new(min: f64, max: f64) -> Band {
        Band { min, max }
    }

    /// `v` is finite and within the band. O(1).
    #[inline]
    pub fn contains(&self, v: f64) -> bool {
        v.is_finite() && v >= self.min && v <= self.max
    }
}

/// Accepted input ranges per signal kind (SI units: rad/s, V, W, var).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputRanges {
    pub omega: Band,
    pub v_od: Band,
    pub p: Band,
    pub q: Band,
    pub omega_n: Band,
    pub v_n: Band,
}

const TWO_PI: f64 = 2.0 * std::f64::consts::PI;

impl Default for InputRanges {
    /// Frequencies 45–75 Hz, voltages 1–1000 V, powers ±10 MW/Mvar: wide enough for every
    /// transient of the case studies, narrow enough to catch unit and slot mistakes. The 1 V
    /// floor keeps −0, subnormal and dead-bus voltages away from the law (a secondary control
    /// has nothing to do on a collapsed bus); P and Q are not law inputs, and −0 W is what a
    /// product with zero gives, so their band is symmetric.
    fn default() -> Self {
        InputRanges {
            omega: Band::new(TWO_PI * 45.0, TWO_PI * 75.0),
            v_od: Band::new(1.0, 1000.0),
            p: Band::new(-1e7, 1e7),
            q: Band::new(-1e7, 1e7),
            omega_n: Band::new(TWO_PI * 45.0, TWO_PI * 75.0),
            v_n: Band::new(1.0, 1000.0),
        }
    }
}

/// Which range applies to a frame slot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SignalKind {
    Omega,
    VOd,
    P,
    Q,
    OmegaN,
    VN,
    /// Any finite value (sequence numbers, simulation time, …).
    Finite,
}

impl From<hil_bridge::signals::Quantity> for SignalKind {
    /// The range a plant-frame slot is checked against.
    fn from(q: hil_bridge::signals::Quantity) -> SignalKind {
        use hil_bridge::signals::Quantity;
        match q {
            Quantity::Omega => SignalKind::Omega,
            Quantity::VOd => SignalKind::VOd,
            Quantity::P => SignalKind::P,
            Quantity::Q => SignalKind::Q,
            Quantity::OmegaN => SignalKind::OmegaN,
            Quantity::VN => SignalKind::VN,
            _ => SignalKind::Finite,
        }
    }
}

impl InputRanges {
    /// The band of `kind`; `None` for [`SignalKind::Finite`]. O(1).
    #[inline]
    pub fn band(&self, kind: SignalKind) -> Option<&Band> {
        match kind {
            SignalKind::Omega => Some(&self.omega),
            SignalKind::VOd => Some(&self.v_od),
            SignalKind::P => Some(&self.p),
            SignalKind::Q => Some(&self.q),
            SignalKind::OmegaN => Some(&self.omega_n),
            SignalKind::VN => Some(&self.v_n),
            SignalKind::Finite => None,
        }
    }

    fn validate(&self) -> Result<(), ConfigError> {
        let all = [
            ("watchdog.ranges.omega", self.omega),
            ("watchdog.ranges.v_od", self.v_od),
            ("watchdog.ranges.p", self.p),
            ("watchdog.ranges.q", self.q),
            ("watchdog.ranges.omega_n", self.omega_n),
            ("watchdog.ranges.v_n", self.v_n),
        ];
        for (key, b) in all {
            if !(b.min.is_finite() && b.max.is_finite() && b.min < b.max) {
                return Err(ConfigError::new(
                    key,
                    format!("min {} must be finite and below max {}", b.min, b.max),
                ));
            }
        }
        Ok(())
    }
}

/// A frame slot that failed [`validate_frame`].
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("slot {slot}: {value} is non-finite or outside its range")]
pub struct Rejected {
    pub slot: usize,
    pub value: f64,
}

/// Checks that every `values[i]` is finite and within the band of `kinds[i]` (slots beyond
/// `kinds` must be finite). O(slots), no allocation.
#[inline]
pub fn validate_frame(
    values: &[f64],
    kinds: &[SignalKind],
    ranges: &InputRanges,
) -> Result<(), Rejected> {
    for (slot, &value) in values.iter().enumerate() {
        let ok = match kinds.get(slot).and_then(|&k| ranges.band(k)) {
            Some(band) => band.contains(value),
            None => value.is_finite(),
        };
        if !ok {
            return Err(Rejected { slot, value });
        }
    }
    Ok(())
}

/// The last guard before the encoder: every non-finite rate, or one with `|r| > max_abs`, becomes
/// 0. Returns how many were replaced. O(len), no allocation.
#[inline]
pub fn sanitize_rates(rates: &mut [f64], max_abs: f64) -> usize {
    let mut n = 0;
    for r in rates.iter_mut() {
        if !(r.is_finite() && r.abs() <= max_abs) {
            *r = 0.0;
            n += 1;
        }
    }
    n
}

/// Per-kind bands of [`sanitize_rates`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputBands {
    /// |u_f| limit, rad/s².
    pub max_abs_u_f: f64,
    /// |u_v| limit, V/s.
    pub max_abs_u_v: f64,
}

impl Default for OutputBands {
    /// Far above any rate the law's own clamps let out: only garbage is caught here.
    fn default() -> Self {
        OutputBands {
            max_abs_u_f: 1e3,
            max_abs_u_v: 1e4,
        }
    }
}

/// `[watchdog]` configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WatchdogConfig {
    /// Link silent this many periods → Holding.
    pub hold_after_periods: u32,
    /// Link silent this long → FailSafe, ms.
    pub failsafe_after_ms: f64,
    /// Healthy frames for this long → leave FailSafe, ms.
    pub recover_after_ms: f64,
    pub failsafe: FailSafeAction,
    /// Consecutive overrunning cycles → Degraded.
    pub overrun_streak: u32,
    /// Consecutive on-time cycles → Degraded cleared.
    pub degraded_clear_cycles: u32,
    /// RT heartbeat still this long → the supervisor sends the fail-safe frame, ms.
    pub stall_after_ms: f64,
    pub ranges: InputRanges,
    pub output: OutputBands,
}

impl Default for WatchdogConfig {
    fn default() -> Self {
        WatchdogConfig {
            hold_after_periods: 3,
            failsafe_after_ms: 100.0,
            recover_after_ms: 50.0,
            failsafe: FailSafeAction::ZeroRates,
            overrun_streak: 5,
            degraded_clear_cycles: 1000,
            stall_after_ms: 20.0,
            ranges: InputRanges::default(),
            output: OutputBands::default(),
        }
    }
}

/// [`WatchdogConfig`] checked and resolved to nanoseconds for one loop period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timeouts {
    pub hold_after: Nanos,
    pub failsafe_after: Nanos,
    pub recover_after: Nanos,
    pub stall_after: Nanos,
    pub overrun_streak: u32,
    pub degraded_clear_cycles: u32,
    pub failsafe: FailSafeAction,
}

fn ms_to_ns(key: &'static str, ms: f64) -> Result<Nanos, ConfigError> {
    if !(ms.is_finite() && ms > 0.0 && ms < 1e9) {
        return Err(ConfigError::new(
            key,
            format!("{ms} must be a positive number of ms"),
        ));
    }
    Ok(Nanos((ms * 1e6).round() as u64))
}

impl WatchdogConfig {
    /// Checks every key against the loop `period` (positive timeouts, hold < fail-safe,
    /// stall ≥ 2 periods, ordered finite ranges) and resolves them.
    pub fn validate(&self, period: Nanos) -> Result<Timeouts, ConfigError> {
        if self.hold_after_periods == 0 {
            return Err(ConfigError::new(
                "watchdog.hold_after_periods",
                "must be at least 1",
            ));
        }
        let hold_after = Nanos(period.0 * u64::from(self.hold_after_periods));
        let failsafe_after = ms_to_ns("watchdog.failsafe_after_ms", self.failsafe_after_ms)?;
        if failsafe_after <= hold_after {
            return Err(ConfigError::new(
                "watchdog.failsafe_after_ms",
                format!(
                    "{} ms must exceed hold_after ({} periods = {} ms)",
                    self.failsafe_after_ms,
                    self.hold_after_periods,
                    hold_after.0 as f64 * 1e-6
                ),
            ));
        }
        let recover_after = ms_to_ns("watchdog.recover_after_ms", self.recover_after_ms)?;
        let stall_after = ms_to_ns("watchdog.stall_after_ms", self.stall_after_ms)?;
        if stall_after.0 < 2 * period.0 {
            return Err(ConfigError::new(
                "watchdog.stall_after_ms",
                format!("{} ms is shorter than two periods", self.stall_after_ms),
            ));
        }
        if self.overrun_streak == 0 {
            return Err(ConfigError::new(
                "watchdog.overrun_streak",
                "must be at least 1",
            ));
        }
        if self.degraded_clear_cycles == 0 {
            return Err(ConfigError::new(
                "watchdog.degraded_clear_cycles",
                "must be at least 1",
            ));
        }
        self.ranges.validate()?;
        for (key, v) in [
            ("watchdog.output.max_abs_u_f", self.output.max_abs_u_f),
            ("watchdog.output.max_abs_u_v", self.output.max_abs_u_v),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError::new(key, format!("{v} must be positive")));
            }
        }
        Ok(Timeouts {
            hold_after,
            failsafe_after,
            recover_after,
            stall_after,
            overrun_streak: self.overrun_streak,
            degraded_clear_cycles: self.degraded_clear_cycles,
            failsafe: self.failsafe,
        })
    }
}

/// Whether the plant is heard.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkState {
    /// No valid frame yet: zero rates, adaptation frozen.
    Starting,
    Normal,
    /// Briefly silent: zero rates, adaptation frozen.
    Holding,
    /// Silent too long: the configured fail-safe, left only after `recover_after` of health.
    FailSafe,
}

/// The states a [`Transition`] moves between: the link states, and the timing pair
/// `on_time`/`degraded`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum State {
    Starting,
    Normal,
    Holding,
    FailSafe,
    OnTime,
    Degraded,
    /// The law's estimated attack is within what the rate clamps let it cancel.
    WithinAuthority,
    /// … and past it, for one DG's loop (`crate::authority`).
    BeyondAuthority,
}

impl From<LinkState> for State {
    fn from(s: LinkState) -> State {
        match s {
            LinkState::Starting => State::Starting,
            LinkState::Normal => State::Normal,
            LinkState::Holding => State::Holding,
            LinkState::FailSafe => State::FailSafe,
        }
    }
}

impl State {
    pub fn name(self) -> &'static str {
        match self {
            State::Starting => "starting",
            State::Normal => "normal",
            State::Holding => "holding",
            State::FailSafe => "fail_safe",
            State::OnTime => "on_time",
            State::Degraded => "degraded",
            State::WithinAuthority => "within_authority",
            State::BeyondAuthority => "beyond_authority",
        }
    }
}

/// Why a transition happened, with its numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reason {
    FirstFrame,
    /// A valid frame after `silent` of silence (Holding → Normal).
    LinkBack {
        silent: Nanos,
    },
    LinkSilent {
        silent: Nanos,
    },
    /// Healthy frames for `healthy` (FailSafe → Normal).
    Recovered {
        healthy: Nanos,
    },
    OverrunStreak {
        cycles: u32,
    },
    OnTimeAgain {
        cycles: u32,
    },
    /// SIGINT/SIGTERM.
    Shutdown,
    /// DG `dg` (from 1): the estimated attack on its frequency (or voltage) loop passed the
    /// rate limit (`crate::authority`).
    BeyondAuthority {
        dg: u8,
        frequency: bool,
    },
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let ms = |n: Nanos| n.0 as f64 * 1e-6;
        match *self {
            Reason::FirstFrame => f.write_str("first valid frame"),
            Reason::LinkBack { silent } => {
                write!(f, "valid frame after {:.3} ms of silence", ms(silent))
            }
            Reason::LinkSilent { silent } => write!(f, "link silent {:.3} ms", ms(silent)),
            Reason::Recovered { healthy } => {
                write!(f, "healthy frames for {:.3} ms", ms(healthy))
            }
            Reason::OverrunStreak { cycles } => write!(f, "{cycles} consecutive overruns"),
            Reason::OnTimeAgain { cycles } => write!(f, "{cycles} consecutive on-time cycles"),
            Reason::Shutdown => f.write_str("shutdown signal"),
            Reason::BeyondAuthority { dg, frequency } => write!(
                f,
                "DG{dg} {} attack estimate beyond the rate limit",
                if frequency { "frequency" } else { "voltage" }
            ),
        }
    }
}

/// One logged state change. Serialises as `{t, from, to, reason}`, `t` in seconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Transition {
    pub t: Nanos,
    pub from: State,
    pub to: State,
    pub reason: Reason,
}

impl Serialize for Transition {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut st = s.serialize_struct("Transition", 4)?;
        st.serialize_field("t", &self.t.as_secs_f64())?;
        st.serialize_field("from", self.from.name())?;
        st.serialize_field("to", self.to.name())?;
        st.serialize_field("reason", &self.reason.to_string())?;
        st.end()
    }
}

/// What the cycle must do this period.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reaction {
    /// Run the law and send its rates.
    Run,
    /// Send zero rates; do not advance the adaptive states φ, φ̂.
    HoldZeroRates { freeze_adaptation: bool },
    /// Send the fail-safe (adaptation frozen too).
    FailSafe { action: FailSafeAction },
}

/// The frame this cycle received, as far as the watchdog cares.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameStatus {
    /// A frame arrived and passed [`validate_frame`].
    Ok,
    /// No frame this cycle.
    Missing,
    /// A frame arrived and was rejected (counted; breaks a recovery run).
    Rejected,
}

/// Capacity of the transition ring.
pub const TRANSITION_LOG: usize = 64;

/// Counters for the summary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct WatchdogCounts {
    pub rejected_frames: u64,
    pub holds: u64,
    pub failsafes: u64,
    pub degraded: u64,
    /// Transitions overwritten in the ring before being drained.
    pub lost_transitions: u64,
}

/// The link and timing watchdog of one controller.
#[derive(Debug, Clone)]
pub struct Watchdog {
    t: Timeouts,
    link: LinkState,
    degraded: bool,
    started: bool,
    last_ok: Nanos,
    healthy_since: Option<Nanos>,
    streak: u32,
    on_time: u32,
    counts: WatchdogCounts,
    log: heapless::Deque<Transition, TRANSITION_LOG>,
}

impl Watchdog {
    pub fn new(t: Timeouts) -> Watchdog {
        Watchdog {
            t,
            link: LinkState::Starting,
            degraded: false,
            started: false,
            last_ok: Nanos::ZERO,
            healthy_since: None,
            streak: 0,
            on_time: 0,
            counts: WatchdogCounts::default(),
            log: heapless::Deque::new(),
        }
    }

    pub fn link(&self) -> LinkState {
        self.link
    }

    pub fn degraded(&self) -> bool {
        self.degraded
    }

    pub fn counts(&self) -> WatchdogCounts {
        self.counts
    }

    pub fn timeouts(&self) -> &Timeouts {
        &self.t
    }

    /// The reaction the current state calls for. O(1).
    #[inline]
    pub fn reaction(&self) -> Reaction {
        match self.link {
            LinkState::Normal => Reaction::Run,
            LinkState::Starting | LinkState::Holding => Reaction::HoldZeroRates {
                freeze_adaptation: true,
            },
            LinkState::FailSafe => Reaction::FailSafe {
                action: self.t.failsafe,
            },
        }
    }

    /// Advances the state machine by one cycle at `now` (silence before the first frame counts
    /// from the first call). O(1), no allocation, no lock.
    pub fn on_cycle(&mut self, now: Nanos, frame: FrameStatus, overran: bool) -> Reaction {
        if !self.started {
            self.started = true;
            self.last_ok = now;
        }
        match frame {
            FrameStatus::Ok => {
                if self.healthy_since.is_none() {
                    self.healthy_since = Some(now);
                }
            }
            FrameStatus::Rejected => {
                self.counts.rejected_frames += 1;
                self.healthy_since = None;
            }
            FrameStatus::Missing => {}
        }
        let silent = now.since(self.last_ok);
        if frame != FrameStatus::Ok && silent >= self.t.hold_after {
            self.healthy_since = None;
        }
        let ok = frame == FrameStatus::Ok;
        let next = match self.link {
            LinkState::Starting if ok => Some((LinkState::Normal, Reason::FirstFrame)),
            LinkState::Holding if ok => Some((LinkState::Normal, Reason::LinkBack { silent })),
            LinkState::Starting | LinkState::Normal | LinkState::Holding
                if !ok && silent >= self.t.failsafe_after =>
            {
                Some((LinkState::FailSafe, Reason::LinkSilent { silent }))
            }
            LinkState::Normal if !ok && silent >= self.t.hold_after => {
                Some((LinkState::Holding, Reason::LinkSilent { silent }))
            }
            LinkState::FailSafe => match self.healthy_since {
                Some(h) if ok && now.since(h) >= self.t.recover_after => Some((
                    LinkState::Normal,
                    Reason::Recovered {
                        healthy: now.since(h),
                    },
                )),
                _ => None,
            },
            _ => None,
        };
        if ok {
            self.last_ok = now;
        }
        if let Some((to, reason)) = next {
            self.set_link(now, to, reason);
        }
        self.on_timing(now, overran);
        self.reaction()
    }

    fn on_timing(&mut self, now: Nanos, overran: bool) {
        if overran {
            self.streak = self.streak.saturating_add(1);
            self.on_time = 0;
            if !self.degraded && self.streak >= self.t.overrun_streak {
                self.degraded = true;
                self.counts.degraded += 1;
                self.push(Transition {
                    t: now,
                    from: State::OnTime,
                    to: State::Degraded,
                    reason: Reason::OverrunStreak {
                        cycles: self.streak,
                    },
                });
            }
        } else {
            self.streak = 0;
            self.on_time = self.on_time.saturating_add(1);
            if self.degraded && self.on_time >= self.t.degraded_clear_cycles {
                self.degraded = false;
                self.push(Transition {
                    t: now,
                    from: State::Degraded,
                    to: State::OnTime,
                    reason: Reason::OnTimeAgain {
                        cycles: self.on_time,
                    },
                });
            }
        }
    }

    /// Records that DG `dg`'s loop passed the actuator's authority (`crate::authority`): a
    /// transition within → beyond authority with that reason, once per DG and loop (the law
    /// reports each once). The link state and reaction do not change: the law keeps
    /// cancelling what it can. O(1), no allocation.
    pub fn on_authority(&mut self, now: Nanos, dg: usize, frequency: bool) {
        self.push(Transition {
            t: now,
            from: State::WithinAuthority,
            to: State::BeyondAuthority,
            reason: Reason::BeyondAuthority {
                dg: dg.min(u8::MAX as usize) as u8,
                frequency,
            },
        });
    }

    /// Enters FailSafe now (the SIGINT/SIGTERM path) and returns its reaction. O(1).
    pub fn force_failsafe(&mut self, now: Nanos) -> Reaction {
        if self.link != LinkState::FailSafe {
            self.healthy_since = None;
            self.set_link(now, LinkState::FailSafe, Reason::Shutdown);
        }
        self.reaction()
    }

    fn set_link(&mut self, now: Nanos, to: LinkState, reason: Reason) {
        match to {
            LinkState::Holding => self.counts.holds += 1,
            LinkState::FailSafe => self.counts.failsafes += 1,
            _ => {}
        }
        let from = self.link;
        self.link = to;
        self.push(Transition {
            t: now,
            from: from.into(),
            to: to.into(),
            reason,
        });
    }

    fn push(&mut self, tr: Transition) {
        if self.log.is_full() {
            self.log.pop_front();
            self.counts.lost_transitions += 1;
        }
        // Cannot fail: a slot was freed above.
        let _ = self.log.push_back(tr);
    }

    /// The oldest transition not yet drained. O(1), no allocation.
    #[inline]
    pub fn pop_transition(&mut self) -> Option<Transition> {
        self.log.pop_front()
    }

    /// The transitions not yet drained, oldest first.
    pub fn transitions(&self) -> impl Iterator<Item = &Transition> {
        self.log.iter()
    }
}

/// The RT thread's cycle counter, watched by the [`Supervisor`]. Cheap to clone.
#[derive(Debug, Clone, Default)]
pub struct Heartbeat(Arc<AtomicU64>);

impl Heartbeat {
    pub fn new() -> Heartbeat {
        Heartbeat::default()
    }

    /// One relaxed atomic increment. O(1), no allocation, no lock.
    #[inline]
    pub fn beat(&self) {
        self.0.fetch_add(1, Ordering::Relaxed);
    }

    pub fn value(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
}

/// One detected stall of the RT thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StallEvent {
    /// When the stall was detected.
    pub t: Nanos,
    /// The heartbeat value it stopped at.
    pub beat: u64,
    /// How long it had been still.
    pub still: Nanos,
}

impl Serialize for StallEvent {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut st = s.serialize_struct("StallEvent", 3)?;
        st.serialize_field("t", &self.t.as_secs_f64())?;
        st.serialize_field("beat", &self.beat)?;
        st.serialize_field("still_ms", &(self.still.0 as f64 * 1e-6))?;
        st.end()
    }
}

/// The supervisor's pure logic: fires once when the heartbeat has been still for
/// `stall_after`, re-arms when it moves again. Armed only after the first beat, so a slow
/// start-up (mlockall, socket setup) is not a stall.
#[derive(Debug, Clone, Copy)]
pub struct StallDetector {
    stall_after: Nanos,
    last: u64,
    since: Nanos,
    fired: bool,
}

impl StallDetector {
    pub fn new(stall_after: Nanos, now: Nanos, beat: u64) -> StallDetector {
        StallDetector {
            stall_after,
            last: beat,
            since: now,
            fired: beat == 0,
        }
    }

    /// O(1). Returns the event the first time the heartbeat is seen still for `stall_after`.
    pub fn check(&mut self, now: Nanos, beat: u64) -> Option<StallEvent> {
        if beat != self.last {
            self.last = beat;
            self.since = now;
            self.fired = false;
            return None;
        }
        let still = now.since(self.since);
        if !self.fired && still >= self.stall_after {
            self.fired = true;
            return Some(StallEvent {
                t: now,
                beat,
                still,
            });
        }
        None
    }
}

/// A plain thread that watches a [`Heartbeat`] and, when it stalls, calls the fail-safe sender
/// once per stall and records the event.
pub struct Supervisor {
    stop: Arc<AtomicBool>,
    stalls: Arc<AtomicU64>,
    handle: std::thread::JoinHandle<Vec<StallEvent>>,
}

impl Supervisor {
    /// Spawns the watcher; it polls every `stall_after / 4` (100 µs..10 ms) on the monotonic
    /// clock. `send_failsafe` runs on the supervisor thread.
    pub fn spawn(
        heartbeat: Heartbeat,
        stall_after: Nanos,
        mut send_failsafe: impl FnMut(&StallEvent) + Send + 'static,
    ) -> std::io::Result<Supervisor> {
        let stop = Arc::new(AtomicBool::new(false));
        let stalls = Arc::new(AtomicU64::new(0));
        let poll = std::time::Duration::from_nanos((stall_after.0 / 4).clamp(100_000, 10_000_000));
        let (stop2, stalls2) = (stop.clone(), stalls.clone());
        let handle = std::thread::Builder::new()
            .name("resync-supervisor".into())
            .spawn(move || {
                let now = || Nanos(crate::rtsys::monotonic_ns());
                let mut det = StallDetector::new(stall_after, now(), heartbeat.value());
                let mut events = Vec::new();
                while !stop2.load(Ordering::Relaxed) {
                    std::thread::sleep(poll);
                    if let Some(ev) = det.check(now(), heartbeat.value()) {
                        send_failsafe(&ev);
                        stalls2.fetch_add(1, Ordering::Relaxed);
                        events.push(ev);
                    }
                }
                events
            })?;
        Ok(Supervisor {
            stop,
            stalls,
            handle,
        })
    }

    /// Stalls detected so far.
    pub fn stalls(&self) -> u64 {
        self.stalls.load(Ordering::Relaxed)
    }

    /// Stops the thread and returns every stall it recorded.
    pub fn stop(self) -> Vec<StallEvent> {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_validation() {
        let r = InputRanges::default();
        let kinds = [SignalKind::Finite, SignalKind::Omega, SignalKind::VN];
        assert!(validate_frame(&[1.0, 377.0, 340.0], &kinds, &r).is_ok());
        assert_eq!(
            validate_frame(&[1.0, 377.0, 2000.0], &kinds, &r),
            Err(Rejected {
                slot: 2,
                value: 2000.0
            })
        );
        let e = validate_frame(&[f64::INFINITY, 377.0, 340.0], &kinds, &r).unwrap_err();
        assert_eq!(e.slot, 0);
        let e = validate_frame(&[1.0, 377.0, 340.0, f64::NAN], &kinds, &r).unwrap_err();
        assert_eq!(e.slot, 3);
        assert!(e.value.is_nan());
    }

    #[test]
    fn sanitize_counts_and_zeroes() {
        let mut u = [1.0, f64::NAN, -5.0, f64::NEG_INFINITY, 1e9, -0.5];
        assert_eq!(sanitize_rates(&mut u, 100.0), 3);
        assert_eq!(u, [1.0, 0.0, -5.0, 0.0, 0.0, -0.5]);
        assert!(u.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn config_validation_names_the_key() {
        let p = Nanos::from_ms(1);
        assert!(WatchdogConfig::default().validate(p).is_ok());
        let c = WatchdogConfig {
            failsafe_after_ms: 2.0,
            ..Default::default()
        };
        assert_eq!(c.validate(p).unwrap_err().key, "watchdog.failsafe_after_ms");
        let c = WatchdogConfig {
            recover_after_ms: f64::NAN,
            ..Default::default()
        };
        assert_eq!(c.validate(p).unwrap_err().key, "watchdog.recover_after_ms");
        let mut c = WatchdogConfig::default();
        c.ranges.v_n = Band::new(400.0, 300.0);
        assert_eq!(c.validate(p).unwrap_err().key, "watchdog.ranges.v_n");
        let c: WatchdogConfig = toml::from_str(
            "failsafe = \"ramp_to_nominal\"\n[ranges]\nv_n = { min = 300.0, max = 360.0 }",
        )
        .unwrap();
        assert_eq!(c.failsafe, FailSafeAction::RampToNominal);
        assert_eq!(c.ranges.v_n, Band::new(300.0, 360.0));
        assert!(toml::from_str::<WatchdogConfig>("hold_after = 3").is_err());
    }

    #[test]
    fn stall_detector_fires_once_per_stall() {
        let ms = Nanos::from_ms;
        let mut d = StallDetector::new(ms(20), ms(0), 0);
        // Not armed before the first beat.
        assert_eq!(d.check(ms(100), 0), None);
        assert_eq!(d.check(ms(101), 1), None);
        assert_eq!(d.check(ms(120), 1), None);
        let ev = d.check(ms(121), 1).unwrap();
        assert_eq!((ev.beat, ev.still), (1, ms(20)));
        assert_eq!(d.check(ms(500), 1), None);
        assert_eq!(d.check(ms(501), 2), None);
        assert!(d.check(ms(521), 2).is_some());
        assert_eq!(d.check(ms(600), 2), None);
    }
}
