//! The firmware cycle: one period of the controller against an OP5650 (or `op5650-emu`).
//!
//! Per cycle: take the newest plant frame → validate it (finite, in range) → watchdog →
//! the law (eqs 9/11 or 20–21), the held rates when Holding, zero rates in FailSafe → output guard → encode
//! and send the controller frame → hand a [`StepRow`] and the datagrams to the logger thread.
//! The cycle allocates nothing, takes no lock, reads no clock (the executor's [`Tick`] carries
//! the time) and logs nothing itself. Bound: O(N + edges + slots) per cycle.

use crate::divergence::{Diverged, Envelope};
use crate::executor::{CycleControl, FrameSource};
use crate::law::Law;
use crate::live::{LinkCounters, LiveBatch, LiveCounters};
use crate::neighbour::{NeighbourReport, Neighbours};
use crate::record::{Datagram, Direction};
use crate::telemetry::{DgSample, StepRow, TelemetryTx};
use crate::time::{Nanos, Tick, Trigger};
use crate::watchdog::{self, FrameStatus, Heartbeat, InputRanges, Reaction, SignalKind, Watchdog};
use hil_bridge::link::{Link, SendOutcome, Transport};
use hil_bridge::signals::{
    echoed_seq, ControllerFrameLayout, DgMeasurement, PlantFrameLayout, MAX_DG, NO_ECHO,
};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;

mod counts;
pub use counts::CycleCounts;

/// Largest frame in values (the opal-asyncip limit).
pub const MAX_VALUES: usize = 64;
/// The most DGs the law of one firmware holds: all N of a distributed agent's law (which steps
/// its own row, its neighbours' values filled in; the neighbour mask is 64 bits wide), while a
/// frame carries at most `MAX_DG` of them.
pub const MAX_LAW_DG: usize = 64;
const TWO_PI: f64 = 2.0 * std::f64::consts::PI;
/// A lockstep agent waiting for a neighbour publishes its last state again at most this often
/// (a message the middleware dropped costs at most this much).
pub const REPUBLISH_EVERY: Nanos = Nanos(5_000_000);

/// `mode` slot values of the controller frame (see `docs/protocol.md`). By watchdog state: the
/// lockstep start sends `SYNC`; `Normal` (with or without `Degraded` timing) sends `RUN` with
/// the law's rates; `Starting` and `Holding` send `RUN` with zero rates (the link is late, not
/// lost: the plant keeps running with its setpoints held); `FailSafe`, a divergence stop,
/// shutdown and the supervisor's stall frame send `FAILSAFE` with zero rates.
pub mod mode {
    /// Do not apply rates or advance; reply with the current measurement.
    pub const SYNC: f64 = 0.0;
    /// Apply the rates.
    pub const RUN: f64 = 1.0;
    /// Zero rates: the controller is in fail-safe.
    pub const FAILSAFE: f64 = 2.0;
}

/// What the logger thread receives.
#[derive(Clone, Copy, Debug)]
pub enum Telemetry {
    /// One law step's row for steps.csv (sent after the frame left).
    Step(StepRow),
    /// A frame sent or received, for the record file.
    Datagram(Datagram),
    /// A watchdog state change, drained from the watchdog's ring every cycle so none is lost.
    Transition(watchdog::Transition),
    /// A monitored run's counters and samples, every [`crate::live::LIVE_BATCH`] cycles.
    Live(LiveCounters),
}

/// How cycles are started and the law's time is kept.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Clocking {
    /// The executor's own clock: t = (tick − start), dt = tick.dt().
    Periodic,
    /// Each plant frame starts a cycle (executor on-frame mode): at most one law step per
    /// frame, dt = period. `resend` (lockstep, where the plant waits for us and advances one
    /// period per frame we send): t = k·period for the k-th law step, and when no frame comes
    /// within the budget our last frame is sent again instead of counting the link silent;
    /// lockstep SIL then equals `resync sim` step for step. Without `resend` (a plant on its
    /// own clock) t is the plant's time in whole periods, from the frames' `t_sim` when the
    /// map has it (see [`FirmwareCycle::advance_plant_time`]): a lost frame or a Holding
    /// spell moves the law's time on as the plant's moved, and the run ends when the plant
    /// time covers the duration, not after a number of law steps.
    OnFrame {
        /// Lockstep: resend our last frame on a timeout, and t = k·period.
        resend: bool,
    },
}

/// The largest jump of plant time, in periods, [`FirmwareCycle::advance_plant_time`] takes as
/// time that passed (10 min at 1 kHz); a longer one, or one backwards (a restarted plant),
/// counts as one period.
pub const MAX_PLANT_GAP_PERIODS: f64 = 600_000.0;

/// The firmware's per-period state, built once at start-up.
pub struct FirmwareCycle<L: Transport = Link> {
    link: L,
    plant: PlantFrameLayout,
    ctrl: ControllerFrameLayout,
    kinds: [SignalKind; MAX_VALUES],
    ranges: InputRanges,
    law: Law,
    watchdog: Watchdog,
    clocking: Clocking,
    period_s: f64,
    start: Option<Nanos>,
    rate_max: (f64, f64),
    rx: [f64; MAX_VALUES],
    tx: [f64; MAX_VALUES],
    /// Per law agent (all N, whatever the frame carries).
    meas: [DgMeasurement; MAX_LAW_DG],
    rates: [(f64, f64); MAX_LAW_DG],
    /// DGs the frames carry: law agents `first..first + n`.
    n: usize,
    first: usize,
    /// A distributed agent: its neighbours (`None`: the centralised controller).
    agent: Option<Neighbours>,
    /// The agent's last published state (k, t_s, ω_n, V_n), published again on a lockstep
    /// timeout: a message the middleware dropped would otherwise leave a neighbour waiting for
    /// ever, as a lost frame would the plant without [`Clocking::OnFrame`]'s resend.
    last_state: Option<(u64, f64, f64, f64)>,
    /// When the agent last published (or published again): a lockstep timeout publishes
    /// again only [`REPUBLISH_EVERY`] after it, not on every timeout (under load that flooded
    /// the neighbours' inboxes with copies).
    published_at: Option<Nanos>,
    /// A lockstep agent past its last law step, staying until the plant answers its last
    /// frame ([`FirmwareCycle::cycle`]): that answer comes once every port has sent its frame
    /// for the last period, i.e. once every neighbour has stepped on our last state. Until
    /// then it republishes that state on its timeouts (and resends its last frame); an agent
    /// that left at once took a dropped last message with it, and a neighbour waited for it
    /// for ever (the 64-agent run that did not end).
    finishing: bool,
    seq: u32,
    /// Frames sent in this run (saturating): an echo names one of ours only if it is one of
    /// the last `sent` numbers.
    sent: u32,
    /// The mode of the last frame sent (a resend repeats it).
    last_mode: f64,
    /// The last plant frame accepted (`None` before the first: sent as `echo_seq` −1).
    last_plant_seq: Option<u32>,
    /// Realtime on-frame: plant time in whole periods, and the last `t_sim` it was taken from.
    plant_periods: u64,
    last_t_sim: Option<f64>,
    /// Lockstep: the `t_sim` of the last frame that moved time on.
    lockstep_t_sim: Option<f64>,
    /// Lockstep: timeouts in a row since the last frame that moved time on (the resends back
    /// off, [`resend_now`]).
    lockstep_timeouts: u32,
    have_frame: bool,
    steps_limit: u64,
    telemetry: TelemetryTx<Telemetry>,
    heartbeat: Heartbeat,
    /// Our next sequence number, mirrored for the supervisor's fail-safe frame.
    seq_mirror: Arc<AtomicU32>,
    counts: CycleCounts,
    stopped_reason: Option<&'static str>,
    envelope: Envelope,
    diverged: Option<Diverged>,
    /// A monitored run: the batch of samples for the next [`Telemetry::Live`].
    live: Option<LiveBatch>,
}

/// Everything the cycle is built from.
pub struct FirmwareParts<L: Transport = Link> {
    /// The transport to the plant.
    pub link: L,
    /// Slot layout of the plant frame (≤ [`MAX_VALUES`] values, ≤ `MAX_DG` DGs).
    pub plant: PlantFrameLayout,
    /// Slot layout of the controller frame (≤ [`MAX_VALUES`] values).
    pub ctrl: ControllerFrameLayout,
    /// How each plant slot is validated, by slot index (missing slots: finite only).
    pub kinds: Vec<SignalKind>,
    /// Physical ranges the plant frame's values must lie in.
    pub ranges: InputRanges,
    /// The control law, sized for the N DGs of the layouts.
    pub law: Law,
    /// The link and overrun watchdog.
    pub watchdog: Watchdog,
    /// How cycles start and the law's time is kept.
    pub clocking: Clocking,
    /// Loop period, s.
    pub period_s: f64,
    /// Stop after this many law steps.
    pub steps_limit: u64,
    /// The channel to the logger thread.
    pub telemetry: TelemetryTx<Telemetry>,
    /// Bumped every cycle, for the [`crate::watchdog::Supervisor`].
    pub heartbeat: Heartbeat,
    /// Our next sequence number, mirrored for the supervisor's fail-safe frame.
    pub seq_mirror: Arc<AtomicU32>,
    /// The divergence envelope (the same as `resync sim`'s).
    pub envelope: Envelope,
    /// A distributed agent ([`AgentRole`]); `None`: the centralised controller, whose frames
    /// carry every DG of the law.
    pub agent: Option<AgentRole>,
    /// Emit [`Telemetry::Live`] records for a monitor (`crate::live`); false: the cycle does
    /// nothing for one.
    pub live: bool,
}

/// One agent of a distributed controller (`docs/distributed.md`): the frames carry its own DG
/// alone (law agent `index`), its neighbours' setpoints come through [`Neighbours`], and the
/// law steps its own row ([`Law::step_agent`]). The plant map must carry `t_sim` (ages and
/// lockstep periods are counted in plant time).
pub struct AgentRole {
    /// The agent's 0-based follower index in the law's graph.
    pub index: usize,
    /// Its in-neighbours and the exchange with its middleware.
    pub neighbours: Neighbours,
}

impl<L: Transport> FirmwareCycle<L> {
    /// Builds the cycle. Allocates nothing later.
    pub fn new(p: FirmwareParts<L>) -> Self {
        let n_law = p.law.len();
        let n = p.plant.dg.len();
        let (first, agent) = match p.agent {
            Some(a) => (a.index, Some(a.neighbours)),
            None => (0, None),
        };
        assert!(n_law <= MAX_LAW_DG && p.plant.len <= MAX_VALUES && p.ctrl.len <= MAX_VALUES);
        assert!(first + n <= n_law && (agent.is_some() || n == n_law));
        let mut kinds = [SignalKind::Finite; MAX_VALUES];
        for (k, kind) in kinds.iter_mut().zip(&p.kinds) {
            *k = *kind;
        }
        let rate_max = (
            p.law.config().frequency.rate_max,
            p.law.config().voltage.rate_max,
        );
        FirmwareCycle {
            link: p.link,
            plant: p.plant,
            ctrl: p.ctrl,
            kinds,
            ranges: p.ranges,
            law: p.law,
            watchdog: p.watchdog,
            clocking: p.clocking,
            period_s: p.period_s,
            start: None,
            rate_max,
            rx: [0.0; MAX_VALUES],
            tx: [0.0; MAX_VALUES],
            meas: [DgMeasurement::default(); MAX_LAW_DG],
            rates: [(0.0, 0.0); MAX_LAW_DG],
            n,
            first,
            agent,
            last_state: None,
            published_at: None,
            finishing: false,
            seq: 0,
            sent: 0,
            last_mode: mode::SYNC,
            last_plant_seq: None,
            plant_periods: 0,
            last_t_sim: None,
            lockstep_t_sim: None,
            lockstep_timeouts: 0,
            have_frame: false,
            steps_limit: p.steps_limit,
            telemetry: p.telemetry,
            heartbeat: p.heartbeat,
            seq_mirror: p.seq_mirror,
            counts: CycleCounts::default(),
            stopped_reason: None,
            envelope: p.envelope,
            diverged: None,
            live: p.live.then(LiveBatch::default),
        }
    }

    /// The counters so far.
    pub fn counts(&self) -> CycleCounts {
        self.counts
    }

    /// The link and overrun watchdog.
    pub fn watchdog(&self) -> &Watchdog {
        &self.watchdog
    }

    /// The transport to the plant (for its statistics).
    pub fn link(&self) -> &L {
        &self.link
    }

    /// A distributed agent's neighbourhood: counters and events. Allocates (end of run).
    pub fn neighbour_report(&self) -> Option<NeighbourReport> {
        self.agent.as_ref().map(Neighbours::report)
    }

    /// The divergence that stopped the run, if any.
    pub fn diverged(&self) -> Option<Diverged> {
        self.diverged
    }

    /// Why the cycle asked to stop, if it did (`duration`, `diverged`).
    pub fn stopped_reason(&self) -> Option<&'static str> {
        self.stopped_reason
    }

    /// Sends a `sync` frame (zero rates, mode 0): the emulator answers with its measurement
    /// without advancing. Used once before a lockstep run.
    pub fn send_sync(&mut self, now: Nanos) {
        self.rates = [(0.0, 0.0); MAX_LAW_DG];
        self.send(now, mode::SYNC);
    }

    /// A monitored run, after its last cycle and fail-safe frame: the last
    /// [`Telemetry::Live`] record, with the final counters and the samples not yet sent
    /// (`overruns`: the executor's). Nothing when not monitored.
    pub fn flush_live(&mut self, overruns: u64) {
        self.emit_live(overruns, true);
    }

    /// Takes the batch into a [`Telemetry::Live`] record and emits it. O(batch).
    fn emit_live(&mut self, overruns: u64, last: bool) {
        let link = LinkCounters::of(&self.link.stats());
        let (counts, watchdog) = (self.counts, self.watchdog.counts());
        if let Some(b) = self.live.as_mut() {
            let r = b.take(counts, link, watchdog, overruns, last);
            self.emit(Telemetry::Live(r));
        }
    }

    /// Sends the fail-safe frame (zero rates, mode 2); for shutdown and the supervisor.
    pub fn send_failsafe(&mut self, now: Nanos) {
        self.rates = [(0.0, 0.0); MAX_LAW_DG];
        self.send(now, mode::FAILSAFE);
    }

    /// Takes the newest plant frame: its values into `rx`, its bytes — exactly as the
    /// transport received them — into the record. O(datagrams queued × slots), no allocation.
    fn receive(&mut self, now: Nanos) -> bool {
        let before = self.link.peer_restarts();
        let got = self
            .link
            .recv_latest(now.0, &mut self.rx)
            .map(|r| Datagram::capture(now, Direction::PlantToController, r.bytes));
        if self.link.peer_restarts() > before {
            self.counts.plant_restarts += 1;
            self.law.reset_prediction();
        }
        if let Some(d) = got {
            self.emit(Telemetry::Datagram(d));
            self.publish_own(now);
        }
        got.is_some()
    }

    /// A distributed agent: publishes its own DG's setpoints from the frame just received, at
    /// once (before the cycle steps on it: in lockstep the neighbours wait for them). A frame
    /// that fails validation, or has no `t_sim`, is not published. O(slots).
    fn publish_own(&mut self, now: Nanos) {
        let Some(nb) = self.agent.as_ref() else {
            return;
        };
        let Some(t_s) = self.plant.t_sim(&self.rx) else {
            return;
        };
        let len = self.plant.len;
        if watchdog::validate_frame(&self.rx[..len], &self.kinds[..len], &self.ranges).is_err() {
            return;
        }
        let m = self.plant.dg[0].read(&self.rx);
        let k = nb.period_of(t_s);
        nb.publish(k, t_s, m.omega_n, m.v_n);
        self.last_state = Some((k, t_s, m.omega_n, m.v_n));
        self.published_at = Some(now);
    }

    /// Lockstep agent, on a timeout: its last state once more (neighbours refuse it as not
    /// newer if they had it), at most every [`REPUBLISH_EVERY`]. O(1).
    fn republish(&mut self, now: Nanos) {
        if self
            .published_at
            .is_some_and(|t| now.since(t) < REPUBLISH_EVERY)
        {
            return;
        }
        if let (Some(nb), Some((k, t_s, w, v))) = (self.agent.as_ref(), self.last_state) {
            nb.publish(k, t_s, w, v);
            self.published_at = Some(now);
        }
    }

    /// Lockstep agent: a plant frame is here but a neighbour's message of its period is not
    /// (the law must step on the same values as `resync sim`). In realtime an agent steps on
    /// its frame at once, with each neighbour's newest message. O(degree + messages queued).
    fn awaiting_neighbours(&mut self) -> bool {
        if self.clocking != (Clocking::OnFrame { resend: true }) || !self.have_frame {
            return false;
        }
        if self.finishing {
            // Past the last step: the frame ends the run, no neighbour's message is needed.
            return false;
        }
        let Some(t_s) = self.plant.t_sim(&self.rx) else {
            return false;
        };
        let Some(nb) = self.agent.as_mut() else {
            return false;
        };
        nb.drain(t_s);
        !nb.ready_for(nb.period_of(t_s))
    }

    /// To the logger: never blocking in real time (a full channel drops and counts); in
    /// lockstep, which is not real-time, waiting so no record is lost.
    fn emit(&self, item: Telemetry) {
        if self.clocking == (Clocking::OnFrame { resend: true }) {
            self.telemetry.send_wait(item);
        } else {
            self.telemetry.send(item);
        }
    }

    fn send(&mut self, now: Nanos, mode: f64) {
        self.last_mode = mode;
        let mut flat = [0.0f64; 2 * MAX_DG];
        let own = self.first..self.first + self.n;
        for (i, r) in self.rates[own.clone()].iter().enumerate() {
            flat[2 * i] = r.0;
            flat[2 * i + 1] = r.1;
        }
        let (mf, mv) = self.rate_max;
        let mut bad = 0;
        for (i, v) in flat[..2 * self.n].iter_mut().enumerate() {
            let lim = if i % 2 == 0 { mf } else { mv };
            bad += watchdog::sanitize_rates(std::slice::from_mut(v), lim);
        }
        self.counts.outputs_sanitized += bad as u64;
        for i in 0..self.n {
            self.rates[self.first + i] = (flat[2 * i], flat[2 * i + 1]);
        }
        self.tx[..self.ctrl.len].fill(0.0);
        self.ctrl.write(
            &mut self.tx,
            self.seq,
            self.last_plant_seq,
            mode,
            &self.rates[own],
        );
        if let SendOutcome::Sent(_) = self
            .link
            .send_at(self.seq, &self.tx[..self.ctrl.len], now.0)
        {
            // The datagram as it went out (the transport's own bytes).
            let d = Datagram::capture(now, Direction::ControllerToPlant, self.link.sent_bytes());
            self.emit(Telemetry::Datagram(d));
        }
        self.seq = self.seq.wrapping_add(1);
        self.sent = self.sent.saturating_add(1);
        self.seq_mirror.store(self.seq, Ordering::Relaxed);
    }

    /// [`Self::plant_timed`]: moves the law's time on by the whole periods between this
    /// frame's `t_sim` and the last one's (1 period if it went back, as after a plant restart,
    /// or jumped more than [`MAX_PLANT_GAP_PERIODS`]). **The law's clock** here is
    /// `t = round((t_sim − t_sim of the first accepted frame) / period) · period`: it starts at
    /// 0 with the first frame, as the paper's t starts when the controller is engaged (the
    /// plant may have run before). Called for every valid frame, so frames the law did not step
    /// on (Holding) and frames that were lost still count; a gap of k periods adds k − 1 to
    /// [`CycleCounts::plant_periods_missed`]. O(1).
    fn advance_plant_time(&mut self) {
        if !self.plant_timed() {
            return;
        }
        let Some(ts) = self.plant.t_sim(&self.rx) else {
            return;
        };
        if let Some(prev) = self.last_t_sim {
            let gap = ((ts - prev) / self.period_s).round();
            let periods = if (1.0..=MAX_PLANT_GAP_PERIODS).contains(&gap) {
                gap as u64
            } else {
                1
            };
            self.plant_periods += periods;
            self.counts.plant_periods_missed += periods - 1;
        } else if self.agent.is_some() {
            // A distributed agent keeps the plant's own time from its first frame: the agents
            // (and one restarted mid-run) then share one time base, row for row.
            self.plant_periods = (ts / self.period_s).round().max(0.0) as u64;
        }
        self.last_t_sim = Some(ts);
    }

    /// Realtime on-frame with `t_sim` in the map: the law's time and the run's end follow the
    /// plant's time (from 0 at the first frame; a distributed agent's from the plant's own 0).
    /// O(1).
    fn plant_timed(&self) -> bool {
        self.clocking == (Clocking::OnFrame { resend: false }) && self.plant.t_sim.is_some()
    }

    /// Whether the received plant frame answers us: its `echo_seq` is −1 (it has taken no
    /// frame yet), unmapped, or names a frame we sent in this run — however long ago: after
    /// an outage the plant's first frame echoes the last one it took before. O(1).
    fn answers_us(&self) -> bool {
        let Some(slot) = self.plant.echo_seq else {
            return true;
        };
        let raw = self.rx.get(slot).copied().unwrap_or(NO_ECHO);
        if raw == NO_ECHO {
            return true;
        }
        match echoed_seq(raw) {
            Some(e) => self.seq.wrapping_sub(1).wrapping_sub(e) < self.sent,
            None => false,
        }
    }

    /// The frame's DGs into `meas` (law agents `first..first + n`). O(n).
    fn read_measurements(&mut self) {
        for i in 0..self.n {
            self.meas[self.first + i] = self.plant.dg[i].read(&self.rx);
        }
    }

    /// The step's row: the measurements the law stepped on and its output. O(N).
    fn row(&self, t: f64) -> StepRow {
        let mut row = StepRow::new(t, self.n);
        for i in 0..self.n {
            row.dg[i] = DgSample {
                plant: self.meas[self.first + i],
                law: *self.law.output(self.first + i),
            };
        }
        row
    }
}

impl<L: Transport> FrameSource for FirmwareCycle<L> {
    /// On-frame (lockstep) trigger: a non-blocking drain of the socket. O(datagrams queued).
    fn poll(&mut self, now: Nanos) -> bool {
        if self.receive(now) {
            self.have_frame = true;
        }
        self.have_frame && !self.awaiting_neighbours()
    }
}

/// Lockstep: whether the `n`-th timeout in a row resends the last frame and state — the 1st,
/// 2nd, 4th, 8th, … and then every [`RESEND_EVERY_MAX`]-th. A resend is for a datagram or a
/// message lost on the way; on a starved machine (64 agents on two cores) every period outlasts
/// the frame budget, and resending at each timeout answered the load with more load. O(1).
fn resend_now(n: u32) -> bool {
    n.is_power_of_two() || n % RESEND_EVERY_MAX == 0
}

/// The longest run of timeouts between two lockstep resends.
pub const RESEND_EVERY_MAX: u32 = 64;

impl<L: Transport> crate::executor::Cycle for FirmwareCycle<L> {
    /// [`FirmwareCycle::cycle`], then, in a monitored run, the cycle's wake-up latency and
    /// round trip into the batch, emitted every [`crate::live::LIVE_BATCH`] cycles.
    fn run_cycle(&mut self, tick: &Tick) -> CycleControl {
        let ctl = self.cycle(tick);
        if self.live.is_some() {
            let rtt = self.link.rtt();
            let wake = tick.woke.since(tick.deadline).0;
            if self.live.as_mut().is_some_and(|b| b.note(wake, &rtt)) {
                self.emit_live(tick.overruns, false);
            }
        }
        ctl
    }
}

impl<L: Transport> FirmwareCycle<L> {
    /// One period's work (the module doc's steps) at `tick`. O(N + edges + slots).
    fn cycle(&mut self, tick: &Tick) -> CycleControl {
        let now = tick.woke;
        if let Some(unix) = tick.unix {
            // The executor read both clocks at `woke`: the link stamps and measures with it.
            self.link
                .set_wall_offset((i128::from(unix.0) - i128::from(now.0)) as i64);
        }
        let start = *self.start.get_or_insert(tick.deadline);
        self.counts.cycles += 1;
        self.heartbeat.beat();
        let lockstep_timeout = self.clocking == (Clocking::OnFrame { resend: true })
            && tick.trigger == Trigger::Timeout
            && {
                self.lockstep_timeouts = self.lockstep_timeouts.saturating_add(1);
                resend_now(self.lockstep_timeouts)
            };
        if lockstep_timeout {
            self.republish(now);
        }
        if self.awaiting_neighbours() {
            // Lockstep: the plant waits for us, we for a neighbour (not a silent link).
            self.counts.neighbour_waits += 1;
            return CycleControl::Continue;
        }
        let mut got = match self.clocking {
            Clocking::Periodic => self.receive(now),
            Clocking::OnFrame { .. } => std::mem::take(&mut self.have_frame),
        };
        let lockstep = self.clocking == (Clocking::OnFrame { resend: true });
        let repeated = self.last_plant_seq == Some(self.plant.seq(&self.rx));
        // In lockstep only the answer to our last frame moves time on; an answer to an older
        // one (a resend crossed the reply) carries nothing new. With `t_sim` in the map that
        // is a frame whose plant time moved on (its echo may name an older frame of ours: the
        // plant's actuation has a delay); without, one echoing our last frame.
        let stale_echo = lockstep
            && match (self.plant.t_sim(&self.rx), self.lockstep_t_sim) {
                (Some(ts), Some(prev)) => ts <= prev,
                (Some(_), None) => false,
                (None, _) => self.plant.echo_seq(&self.rx) != Some(self.seq.wrapping_sub(1)),
            };
        if got && (repeated || stale_echo) {
            self.counts.repeated_frames += 1;
            got = false;
        }
        if got {
            self.lockstep_timeouts = 0;
        }
        if self.finishing {
            self.counts.finishing_cycles += 1;
        }
        if self.finishing && got {
            // The plant's answer to our last frame: every port sent its frame for the last
            // period, so every neighbour has stepped on our last state.
            self.stopped_reason = Some("duration");
            return CycleControl::Stop;
        }
        if self.clocking == (Clocking::OnFrame { resend: true }) && !got {
            // The plant waits for us in lockstep: our last frame may have been lost; send it
            // again (the emulator answers a repeated sequence without advancing).
            if lockstep_timeout && self.seq > 0 {
                self.seq = self.seq.wrapping_sub(1);
                self.send(now, self.last_mode);
                self.counts.resends += 1;
            }
            return CycleControl::Continue;
        }
        let status = if !got {
            self.counts.cycles_without_frame += 1;
            FrameStatus::Missing
        } else if !self.answers_us() {
            self.counts.foreign_echoes += 1;
            self.counts.frames_rejected += 1;
            FrameStatus::Rejected
        } else if watchdog::validate_frame(
            &self.rx[..self.plant.len],
            &self.kinds[..self.plant.len],
            &self.ranges,
        )
        .is_err()
        {
            self.counts.frames_rejected += 1;
            FrameStatus::Rejected
        } else {
            self.counts.frames_ok += 1;
            FrameStatus::Ok
        };
        if status == FrameStatus::Ok {
            let seq = self.plant.seq(&self.rx);
            let echo = self.plant.echo_seq(&self.rx);
            if echo != Some(self.seq.wrapping_sub(1)) {
                self.counts.echo_mismatches += 1;
                // The earlier scheme: the plant did not apply our last frame, so the last
                // period's residual cannot be computed; hold the previous estimate. The
                // delay-aware one attributes it to the frame the echo names instead.
                if !self.law.config().delay_compensation {
                    self.law.distrust_last_step();
                }
            }
            // Without an echo slot the plant cannot say: assume it applied our last frame.
            if self.law.config().delay_compensation && self.plant.echo_seq.is_some() {
                self.law.note_applied(crate::delay::lag(
                    self.seq.wrapping_sub(1),
                    echo,
                    self.counts.law_steps as u32,
                ));
            }
            if lockstep {
                self.lockstep_t_sim = self.plant.t_sim(&self.rx);
            }
            self.last_plant_seq = Some(seq);
            self.advance_plant_time();
        }
        let reaction = self.watchdog.on_cycle(now, status, tick.overran());
        while let Some(tr) = self.watchdog.pop_transition() {
            self.emit(Telemetry::Transition(tr));
        }
        let (t, dt) = match self.clocking {
            Clocking::Periodic => (
                Nanos(now.0.saturating_sub(start.0)).as_secs_f64(),
                tick.dt().as_secs_f64(),
            ),
            Clocking::OnFrame { .. } => {
                let k = if self.plant_timed() {
                    self.plant_periods
                } else {
                    self.counts.law_steps
                };
                (k as f64 * self.period_s, self.period_s)
            }
        };
        let mut frame_mode = mode::RUN;
        let mut stepped = false;
        match (reaction, status) {
            (Reaction::Run, FrameStatus::Ok) => {
                self.read_measurements();
                let m = &self.meas[self.first..self.first + self.n];
                if let Some(d) = self
                    .envelope
                    .check(m.iter().map(|m| (m.omega / TWO_PI, m.v_od)))
                {
                    self.diverged = Some(d);
                    self.stopped_reason = Some("diverged");
                    self.send_failsafe(now);
                    return CycleControl::Stop;
                }
                let n_law = self.law.len();
                let r = match self.agent.as_mut() {
                    None => self
                        .law
                        .step(t, dt, &self.meas[..n_law], &mut self.rates[..n_law]),
                    Some(nb) => {
                        let t_s = self.plant.t_sim(&self.rx).unwrap_or(t);
                        nb.drain(t_s);
                        let present = nb.fill(t_s, &mut self.meas[..n_law]);
                        self.law.step_agent(
                            self.first,
                            t,
                            dt,
                            &self.meas[..n_law],
                            present,
                            &mut self.rates[..n_law],
                        )
                    }
                };
                self.counts.clamp_events += r.clamps as u64;
                self.counts.nonfinite_events += r.nonfinite as u64;
                if let Some(e) = r.authority {
                    self.counts.authority_events += 1;
                    let f = e.which == crate::authority::ActuatorLoop::Frequency;
                    self.watchdog.on_authority(now, e.dg, f);
                }
                self.counts.law_steps += 1;
                stepped = true;
            }
            (Reaction::Run, _) => {
                // Normal link, but nothing usable this cycle: the last rates go out again.
                self.law.repeat(&self.rates[..self.law.len()]);
            }
            (Reaction::Hold, _) => {
                let n_law = self.law.len();
                self.law.hold(&mut self.rates[..n_law]);
            }
            (Reaction::FailSafe, _) => {
                self.rates = [(0.0, 0.0); MAX_LAW_DG];
                self.law.reset_prediction();
                frame_mode = mode::FAILSAFE;
            }
        }
        self.send(now, frame_mode);
        // The row for the logger after the frame left: it is not on the output's path.
        if stepped {
            let row = self.row(t);
            self.emit(Telemetry::Step(row));
        }
        let done = if self.plant_timed() {
            // The step on plant period `steps_limit − 1` (or the cycle that saw it) was the last.
            self.counts.law_steps > 0 && self.plant_periods + 1 >= self.steps_limit
        } else {
            self.counts.law_steps >= self.steps_limit
        };
        if done && lockstep && self.agent.is_some() {
            // Stay until the plant answers this frame (see `finishing`).
            self.finishing = true;
            return CycleControl::Continue;
        }
        if done {
            self.stopped_reason = Some("duration");
            return CycleControl::Stop;
        }
        CycleControl::Continue
    }
}
