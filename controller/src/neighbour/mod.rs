//! The neighbour exchange of one distributed agent (`docs/distributed.md`): the message
//! ([`StateMsg`]), the lock-free hand-off to the middleware thread ([`exchange`]), the faults
//! of the cyber links ([`faults`]) and, here, [`Neighbours`]: what agent i knows of its
//! in-neighbours, with each one's age.
//!
//! **Age, staleness, hold, drop** (the paper assumes a perfect network; a real one is not).
//! Each period the agent uses every in-neighbour's newest value; its age is the agent's own
//! plant period minus the message's, in periods. Past `stale_after_periods` the neighbour is
//! **stale** (reported: a silent neighbour is seen on the third period) and its last value is
//! **held**; past `drop_after_periods` it is **dropped** from ξ_i (eqs 9/11) until a newer
//! message comes: a value that old no longer says where the neighbour is. Holding first rides
//! out the few-millisecond stalls of a busy machine, during which a dropped edge would change
//! the law for nothing; d_i stays the graph's either way (`Law::step_agent`), so the agent
//! keeps cancelling the attack on its own input. Every change is an event in the run's summary
//! with Assumption 1 re-checked on the graph without agent i's dropped in-edges (precomputed
//! for every subset at start-up); the leaders' references are configuration (each pinned
//! agent has its g_ik and the leader's ω_k, V_k from the scenario), so a pinned agent never
//! loses its leader.

pub mod faults;

mod exchange;
mod msg;

pub use exchange::{exchange, Closed, Exchange, InboxTx, Outbox, OutboxRx, EXCHANGE_CAPACITY};
pub use msg::{MsgError, StateMsg, MSG_LEN};

use crate::graph::Graph;
use crate::law::ALL_NEIGHBOURS;
use crossbeam_channel::Receiver;
use faults::{Admit, FaultState, LinkFault};
use hil_bridge::signals::DgMeasurement;
use serde::Serialize;

/// In-neighbours one agent can have.
pub const MAX_NEIGHBOURS: usize = 16;
/// Messages of one neighbour delayed by a fault and not yet due.
const PENDING: usize = 64;
/// Delayed messages are due when their time is within this of the agent's, s.
const DUE_TOLERANCE_S: f64 = 1e-9;
/// Staleness events kept for the summary (later ones are counted, not kept): room for the
/// few-millisecond spells of a loaded 2-core machine over a 20 s run (a debug build saw ~120
/// per neighbour) with the ones that matter after them. 32 B each, allocated once.
pub const EVENT_CAP: usize = 1024;
/// Default of `stale_after_periods`: a neighbour silent for 3 periods is stale on the third.
pub const DEFAULT_STALE_AFTER_PERIODS: u64 = 2;
/// Default of `drop_after_periods`: a stale neighbour's value is held for 50 periods (50 ms at
/// 1 kHz: longer than the stalls of a loaded 2-core machine, short against the seconds the
/// secondary loop takes to move).
pub const DEFAULT_DROP_AFTER_PERIODS: u64 = 50;

/// Counters of one in-neighbour, for the summary.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct NeighbourCounts {
    /// Messages taken from the middleware.
    pub received: u64,
    /// Messages used (newer than the last one used).
    pub accepted: u64,
    /// Messages refused because they were not newer than the last one used.
    pub not_newer: u64,
    /// Lost by a `loss` fault.
    pub fault_lost: u64,
    /// Lost inside a `cut`.
    pub fault_cut: u64,
    /// Messages whose values a `fdi-*` fault changed.
    pub fault_injected: u64,
    /// Delayed messages dropped because too many were pending.
    pub pending_overflow: u64,
    /// Fresh → stale changes (a neighbour is stale until its first message).
    pub stale_events: u64,
    /// Stale → fresh changes (the first message included).
    pub fresh_events: u64,
    /// Stale → dropped changes.
    pub dropped_events: u64,
    /// Periods spent stale (held or dropped).
    pub stale_periods: u64,
    /// Periods spent dropped from ξ_i.
    pub dropped_periods: u64,
    /// Largest age of a value the law used, periods.
    pub max_age_periods: u64,
}

/// One change of a neighbour's state.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct NeighbourEvent {
    /// The agent's plant time when it saw the change, s.
    pub t_s: f64,
    /// The neighbour (DG number, from 1).
    pub dg: usize,
    /// Stale (true) or fresh again (false).
    pub stale: bool,
    /// Dropped from ξ_i (stale past `drop_after_periods`, or never heard).
    pub dropped: bool,
    /// Plant time of the neighbour's newest message then, s (NaN: none yet).
    pub last_msg_t_s: f64,
    /// Assumption 1 on the graph without this agent's dropped in-edges, after the change.
    pub assumption1: bool,
}

#[derive(Clone, Debug)]
struct Slot {
    j: usize,
    latest: Option<StateMsg>,
    pending: heapless::Deque<(f64, StateMsg), PENDING>,
    fault: Option<FaultState>,
    stale: bool,
    dropped: bool,
    /// (stale, dropped) as this period's `fill` found them, for `record_changes`.
    next: (bool, bool),
    counts: NeighbourCounts,
}

/// Agent i's in-neighbours: their newest messages, ages, staleness and faults. Built once;
/// every method the cycle calls is O(neighbours + messages queued), allocates nothing, takes
/// no lock and reads no clock (plant time is passed in).
#[derive(Debug)]
pub struct Neighbours {
    own: usize,
    period_s: f64,
    stale_after: u64,
    drop_after: u64,
    inbox: Receiver<StateMsg>,
    outbox: Outbox,
    slots: heapless::Vec<Slot, MAX_NEIGHBOURS>,
    /// Assumption 1 by dropped mask (bit b: slot b dropped).
    assumption1: Box<[bool]>,
    foreign: u64,
    events: heapless::Vec<NeighbourEvent, EVENT_CAP>,
    events_lost: u64,
}

/// What [`Neighbours::report`] gives the summary.
#[derive(Clone, Debug, Serialize)]
pub struct NeighbourReport {
    /// Stale after this many periods without a newer message.
    pub stale_after_periods: u64,
    /// Dropped from ξ_i after this many.
    pub drop_after_periods: u64,
    /// Per in-neighbour: its DG number, its counters, the fault on its link.
    pub neighbours: Vec<(usize, NeighbourCounts, Option<LinkFault>)>,
    /// Messages from agents that are not in-neighbours (or from the agent itself).
    pub foreign: u64,
    /// Own messages dropped because the middleware fell behind.
    pub outbox_dropped: u64,
    /// The changes, in order (the first [`EVENT_CAP`]).
    pub events: Vec<NeighbourEvent>,
    /// Changes past [`EVENT_CAP`], counted only.
    pub events_not_kept: u64,
}

/// How ages are counted and judged (module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AgeBounds {
    /// The control period, s (ages are counted in its periods of plant time).
    pub period_s: f64,
    /// Stale (reported, the last value held) past this age.
    pub stale_after_periods: u64,
    /// Dropped from ξ_i past this age (at least `stale_after_periods`).
    pub drop_after_periods: u64,
}

/// A configuration [`Neighbours::new`] refuses.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum NeighbourError {
    /// More in-neighbours than [`MAX_NEIGHBOURS`], or one past follower 64 (the `present`
    /// mask's width).
    #[error("agent {agent} has {count} in-neighbours (at most {MAX_NEIGHBOURS})")]
    TooMany {
        /// The agent's DG number.
        agent: usize,
        /// Its in-degree.
        count: usize,
    },
    /// A link fault on a link the graph does not have.
    #[error("fault on dg{from} → dg{to}: dg{to} does not listen to dg{from} in the graph")]
    NoSuchLink {
        /// Sending DG number.
        from: usize,
        /// Receiving DG number.
        to: usize,
    },
}

impl Neighbours {
    /// Agent `own`'s neighbourhood in `graph`, its exchange channels, and the faults on its
    /// incoming links (`(j, fault)`: agent j's messages as agent `own` receives them).
    /// Allocates (and checks Assumption 1 for every subset of stale in-neighbours); call at
    /// start-up.
    pub fn new(
        graph: &Graph,
        own: usize,
        ages: AgeBounds,
        inbox: Receiver<StateMsg>,
        outbox: Outbox,
        faults: &[(usize, LinkFault)],
    ) -> Result<Neighbours, NeighbourError> {
        let edges = graph.neighbours(own);
        if edges.len() > MAX_NEIGHBOURS || edges.iter().any(|e| e.from >= 64) {
            return Err(NeighbourError::TooMany {
                agent: own + 1,
                count: edges.len(),
            });
        }
        for (j, _) in faults {
            if !edges.iter().any(|e| e.from == *j) {
                return Err(NeighbourError::NoSuchLink {
                    from: j + 1,
                    to: own + 1,
                });
            }
        }
        let mut slots = heapless::Vec::new();
        for e in edges {
            let fault = faults
                .iter()
                .find(|(j, _)| *j == e.from)
                .map(|(_, f)| FaultState::new(*f));
            let _ = slots.push(Slot {
                j: e.from,
                latest: None,
                pending: heapless::Deque::new(),
                fault,
                // Nothing heard yet: stale and dropped until the first message (an event).
                stale: true,
                dropped: true,
                next: (true, true),
                counts: NeighbourCounts::default(),
            });
        }
        let assumption1 = (0..1usize << edges.len())
            .map(|mask| {
                let dropped: Vec<usize> = (0..edges.len())
                    .filter(|b| mask & (1 << b) != 0)
                    .map(|b| edges[b].from)
                    .collect();
                graph.assumption1_without(own, &dropped)
            })
            .collect();
        Ok(Neighbours {
            own,
            period_s: ages.period_s,
            stale_after: ages.stale_after_periods,
            drop_after: ages.drop_after_periods.max(ages.stale_after_periods),
            inbox,
            outbox,
            slots,
            assumption1,
            foreign: 0,
            events: heapless::Vec::new(),
            events_lost: 0,
        })
    }

    /// Publishes this agent's state for its out-neighbours (through the middleware). O(1).
    pub fn publish(&self, k: u64, t_s: f64, omega_n: f64, v_n: f64) {
        self.outbox.publish(StateMsg {
            from: self.own as u16,
            k,
            t_s,
            omega_n,
            v_n,
        });
    }

    /// The plant period of plant time `t_s`. O(1).
    pub fn period_of(&self, t_s: f64) -> u64 {
        (t_s / self.period_s).round().max(0.0) as u64
    }

    /// Takes every message the middleware delivered: refuses foreign ones, applies the link
    /// faults, keeps each neighbour's newest. O(messages queued).
    pub fn drain(&mut self) {
        while let Ok(mut m) = self.inbox.try_recv() {
            let Some(s) = self.slots.iter_mut().find(|s| s.j == usize::from(m.from)) else {
                self.foreign += 1;
                continue;
            };
            s.counts.received += 1;
            let due = match s.fault.as_mut() {
                None => m.t_s,
                Some(f) => match f.admit(m.t_s) {
                    Admit::Lost => {
                        s.counts.fault_lost += 1;
                        continue;
                    }
                    Admit::Cut => {
                        s.counts.fault_cut += 1;
                        continue;
                    }
                    Admit::At(due) => {
                        if f.inject(m.t_s, &mut m.omega_n, &mut m.v_n) {
                            s.counts.fault_injected += 1;
                        }
                        due
                    }
                },
            };
            if due <= m.t_s {
                Self::take(s, m);
            } else if s.pending.push_back((due, m)).is_err() {
                s.counts.pending_overflow += 1;
            }
        }
    }

    fn take(s: &mut Slot, m: StateMsg) {
        if s.latest.is_some_and(|l| m.k <= l.k) {
            s.counts.not_newer += 1;
        } else {
            s.counts.accepted += 1;
            s.latest = Some(m);
        }
    }

    /// Lockstep: whether every in-neighbour's newest message is of plant period `k`. O(degree).
    pub fn ready_for(&self, k: u64) -> bool {
        self.slots
            .iter()
            .all(|s| s.latest.is_some_and(|m| m.k == k))
    }

    /// At the agent's plant time `t_s`: releases the delayed messages now due, ages every
    /// neighbour, records staleness changes, and writes each fresh neighbour's ω_nj, V_nj into
    /// `meas[j]`. Returns the `present` mask of [`crate::law::Law::step_agent`] (stale
    /// neighbours' bits clear). O(degree + messages due).
    pub fn fill(&mut self, t_s: f64, meas: &mut [DgMeasurement]) -> u64 {
        let k = self.period_of(t_s);
        let mut present = ALL_NEIGHBOURS;
        let mut changed = false;
        for s in self.slots.iter_mut() {
            while let Some(&(due, m)) = s.pending.front() {
                // A nanosecond's tolerance: `t + delay` and `k·h` rounded differently.
                if due > t_s + DUE_TOLERANCE_S {
                    break;
                }
                s.pending.pop_front();
                Self::take(s, m);
            }
            let age = s.latest.map(|m| k.saturating_sub(m.k));
            let (stale, dropped) = match age {
                Some(a) => (a > self.stale_after, a > self.drop_after),
                None => (true, true),
            };
            changed |= stale != s.stale || dropped != s.dropped;
            if let (false, Some(a)) = (stale, age) {
                s.counts.max_age_periods = s.counts.max_age_periods.max(a);
            }
            if stale {
                s.counts.stale_periods += 1;
            }
            match (dropped, s.latest) {
                (false, Some(m)) => {
                    meas[s.j].omega_n = m.omega_n;
                    meas[s.j].v_n = m.v_n;
                }
                _ => {
                    present &= !(1u64 << s.j);
                    s.counts.dropped_periods += 1;
                }
            }
            s.next = (stale, dropped);
        }
        if changed {
            self.record_changes(t_s, present);
        }
        present
    }

    fn record_changes(&mut self, t_s: f64, present: u64) {
        let a1 = self
            .assumption1
            .get(self.dropped_mask(present))
            .copied()
            .unwrap_or(false);
        for s in self.slots.iter_mut() {
            let (stale, dropped) = s.next;
            if (stale, dropped) == (s.stale, s.dropped) {
                continue;
            }
            if stale && !s.stale {
                s.counts.stale_events += 1;
            }
            if !stale && s.stale {
                s.counts.fresh_events += 1;
            }
            if dropped && !s.dropped {
                s.counts.dropped_events += 1;
            }
            (s.stale, s.dropped) = (stale, dropped);
            let ev = NeighbourEvent {
                t_s,
                dg: s.j + 1,
                stale,
                dropped,
                last_msg_t_s: s.latest.map_or(f64::NAN, |m| m.t_s),
                assumption1: a1,
            };
            if self.events.push(ev).is_err() {
                self.events_lost += 1;
            }
        }
    }

    /// The slots whose bit is clear in `present`, as a mask over slots. O(degree).
    fn dropped_mask(&self, present: u64) -> usize {
        self.slots
            .iter()
            .enumerate()
            .filter(|(_, s)| present & (1u64 << s.j) == 0)
            .fold(0, |m, (b, _)| m | (1 << b))
    }

    /// Whether Assumption 1 holds with this agent's dropped in-edges removed. O(degree).
    pub fn assumption1_holds(&self) -> bool {
        let present = self
            .slots
            .iter()
            .filter(|s| s.dropped)
            .fold(ALL_NEIGHBOURS, |p, s| p & !(1u64 << s.j));
        self.assumption1
            .get(self.dropped_mask(present))
            .copied()
            .unwrap_or(false)
    }

    /// The neighbourhood's counters and events, for the summary. Allocates (end of run).
    pub fn report(&self) -> NeighbourReport {
        NeighbourReport {
            stale_after_periods: self.stale_after,
            drop_after_periods: self.drop_after,
            neighbours: self
                .slots
                .iter()
                .map(|s| (s.j + 1, s.counts, s.fault.map(|f| *f.fault())))
                .collect(),
            foreign: self.foreign,
            outbox_dropped: self.outbox.dropped(),
            events: self.events.to_vec(),
            events_not_kept: self.events_lost,
        }
    }
}

#[cfg(test)]
mod tests;
