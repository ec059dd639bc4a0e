//! Watchdogs: named timeouts with defined reactions, as a pure state machine. The caller passes
//! the time in ([`Watchdog::on_cycle`]); nothing here reads a clock, except the [`Supervisor`]
//! thread, which exists to notice that the real-time thread stopped passing time in at all.
//!
//! | watchdog | trigger (default) | reaction |
//! | --- | --- | --- |
//! | `hold_after_periods` | link silent 3 periods | [`LinkState::Holding`]: [`Reaction::Hold`], the setpoints held against the estimated attack, adaptation (φ, φ̂) frozen |
//! | `failsafe_after_ms` | link silent 100 ms | [`LinkState::FailSafe`]: zero rates, `mode` 2 (the plant holds its setpoints) |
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

mod config;
mod input;
mod supervisor;

pub use config::{ConfigError, Timeouts, WatchdogConfig};
pub use input::{sanitize_rates, validate_frame, Band, InputRanges, Rejected, SignalKind};
pub use supervisor::{Heartbeat, StallDetector, StallEvent, Supervisor};

use crate::time::Nanos;
use serde::Serialize;
use std::fmt;

/// Whether the plant is heard.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkState {
    /// No valid frame yet: [`Reaction::Hold`] with nothing estimated, i.e. zero rates.
    Starting,
    /// Valid frames within `hold_after`: the law runs.
    Normal,
    /// Briefly silent: [`Reaction::Hold`], adaptation frozen.
    Holding,
    /// Silent too long: the configured fail-safe, left only after `recover_after` of health.
    FailSafe,
}

/// The states a [`Transition`] moves between: the link states, and the timing pair
/// `on_time`/`degraded`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum State {
    /// [`LinkState::Starting`].
    Starting,
    /// [`LinkState::Normal`].
    Normal,
    /// [`LinkState::Holding`].
    Holding,
    /// [`LinkState::FailSafe`].
    FailSafe,
    /// Not Degraded: the loop keeps its deadlines.
    OnTime,
    /// `overrun_streak` consecutive overruns: the loop is late.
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
    /// The snake_case name used in summary.json and the logs.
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
    /// The first valid frame (Starting → Normal).
    FirstFrame,
    /// A valid frame after `silent` of silence (Holding → Normal).
    LinkBack {
        /// Time since the last valid frame.
        silent: Nanos,
    },
    /// No valid frame for `silent` (→ Holding or → FailSafe).
    LinkSilent {
        /// Time since the last valid frame (or the first cycle).
        silent: Nanos,
    },
    /// Healthy frames for `healthy` (FailSafe → Normal).
    Recovered {
        /// Time since the healthy run began.
        healthy: Nanos,
    },
    /// `cycles` consecutive overruns (OnTime → Degraded).
    OverrunStreak {
        /// Length of the streak.
        cycles: u32,
    },
    /// `cycles` consecutive on-time cycles (Degraded → OnTime).
    OnTimeAgain {
        /// Length of the on-time run.
        cycles: u32,
    },
    /// SIGINT/SIGTERM.
    Shutdown,
    /// DG `dg` (from 1): the estimated attack on its frequency (or voltage) loop passed the
    /// rate limit (`crate::authority`).
    BeyondAuthority {
        /// DG number, from 1 (saturated at 255).
        dg: u8,
        /// The frequency loop; false for the voltage loop.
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
    /// When it happened (the cycle's time).
    pub t: Nanos,
    /// The state left.
    pub from: State,
    /// The state entered.
    pub to: State,
    /// Why, with its numbers.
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
    /// Hold the setpoints: do not step the law (φ, φ̂ do not advance) and send the rates that
    /// cancel the attack the law last estimated, so the setpoints the plant integrates stand
    /// still ([`crate::law::Law::hold`]; zero rates when nothing is estimated: before the
    /// first frame, after FailSafe, or without the actuation-residual prediction).
    Hold,
    /// Send the fail-safe frame: zero rates, `mode` 2, the plant holds its setpoints
    /// (adaptation frozen too).
    FailSafe,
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
    /// Frames rejected ([`FrameStatus::Rejected`]).
    pub rejected_frames: u64,
    /// Entries into Holding.
    pub holds: u64,
    /// Entries into FailSafe.
    pub failsafes: u64,
    /// Entries into Degraded.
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
    /// A watchdog in Starting and OnTime, with an empty transition ring.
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

    /// The current link state.
    pub fn link(&self) -> LinkState {
        self.link
    }

    /// Whether the loop is Degraded (late).
    pub fn degraded(&self) -> bool {
        self.degraded
    }

    /// The counters so far.
    pub fn counts(&self) -> WatchdogCounts {
        self.counts
    }

    /// The resolved timeouts it runs with.
    pub fn timeouts(&self) -> &Timeouts {
        &self.t
    }

    /// The reaction the current state calls for. O(1).
    #[inline]
    pub fn reaction(&self) -> Reaction {
        match self.link {
            LinkState::Normal => Reaction::Run,
            LinkState::Starting | LinkState::Holding => Reaction::Hold,
            LinkState::FailSafe => Reaction::FailSafe,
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
