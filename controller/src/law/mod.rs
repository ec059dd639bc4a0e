//! The secondary control laws of the paper, as a pure step `state, measurements, t, dt → rates`.
//!
//! * Conventional (eqs 9, 11): u_fi = ξ_fi, u_vi = ξ_vi with the neighbourhood errors
//!   ξ_fi = c_fi·(Σ_j a_ij(ω_nj − ω_ni) + Σ_k g_ik(ω_nk − ω_ni)) and the same for V_n.
//! * Resilient (eqs 20–21): u = ξ + Γ, Γ = ξ·e^φ/(|ξ| + η), φ̇ = β(|ξ| − υ(φ − φ̂)),
//!   φ̂̇ = κ(φ − φ̂).
//!
//! The leader terms use the paper's ω_nk = ω_k + m_Pi·P_i and V_nk = v_k + n_Qi·Q_i (text after
//! eq 11), so g_ik(ω_nk − ω_ni) = g_ik(ω_k − ω_i) with ω_i = ω_ni − m_Pi·P_i the measured DG
//! frequency (eq 1), and likewise g_ik(v_k − v_odi) (eq 2). The law therefore needs, per DG,
//! ω_i, v_odi, ω_ni and V_ni — no droop gain and no power. It reads them from the firmware's
//! one measurement type, [`DgMeasurement`] (`hil_bridge::signals`: what the link reads from a
//! plant frame; its `p`, `q` are reported, not used here).
//!
//! Discrete time is explained in `docs/law.md`. In short: [`Discretisation::Implicit`] (the
//! default) evaluates each agent's own ξ and Γ at the predicted end of the step (after Acary &
//! Brogliato's implicit discretisation of sliding-mode terms; closed form in
//! [`implicit_error`]) and integrates the linear φ/φ̂ pair exactly
//! ([`AdaptiveGain::advance_exact`]); [`Discretisation::Explicit`] is forward Euler of eqs
//! 20–21, kept so users can watch it fail at the paper's gains.

mod config;
mod terms;

pub use config::{Discretisation, EtaForm, LawConfig, LawError, LawKind, LoopConfig};
pub use terms::{compensation, eta, implicit_error, AdaptiveGain};

use crate::authority::{ActuatorLoop, AuthorityEvent, AuthorityMonitor};
use crate::delay::{FrameWindow, RateHistory, HISTORY, MAX_HORIZON};
use crate::graph::Graph;
use hil_bridge::signals::DgMeasurement;
use serde::Serialize;

/// What the law produced for one DG in its last step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct AgentOutput {
    /// u_fi, rad/s²: the rate sent to the actuator (before any attack adds μ, eq 5+).
    pub u_f: f64,
    /// u_vi, V/s.
    pub u_v: f64,
    /// ξ_fi as measured this step (eq 9).
    pub xi_f: f64,
    /// ξ_vi as measured this step (eq 11).
    pub xi_v: f64,
    /// Γ_fi (eq 20); 0 for the conventional law.
    pub gamma_f: f64,
    /// Γ_vi (eq 21).
    pub gamma_v: f64,
    /// φ_fi after the step.
    pub phi_f: f64,
    /// φ_vi after the step.
    pub phi_v: f64,
}

/// Counts from one step; the caller accumulates them into the run's summary.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepReport {
    /// Engineering clamps that changed a value (φ_max, rate_max, setpoint band).
    pub clamps: u32,
    /// Non-finite intermediate values replaced by a zero rate.
    pub nonfinite: u32,
    /// A loop whose estimated attack passed the actuator's authority in this step (the first
    /// if several; [`crate::authority`]).
    pub authority: Option<AuthorityEvent>,
}

/// What an agent remembers of its last step, for the actuation residual.
#[derive(Clone, Copy, Debug, Default)]
struct LastStep {
    /// The setpoints and rates below are those of the last period as the plant applied them.
    valid: bool,
    /// The last residual estimate (held over a step whose data cannot be trusted).
    residual: (f64, f64),
    dt: f64,
    omega_n: f64,
    v_n: f64,
    u_f: f64,
    u_v: f64,
}

#[derive(Clone, Copy, Debug)]
struct AgentState {
    f: AdaptiveGain,
    v: AdaptiveGain,
    out: AgentOutput,
    last: LastStep,
    /// The rates sent, newest first (delay-aware step).
    sent: RateHistory,
    /// Whether the estimated attack passed the rate limit ([`crate::authority`]).
    authority: AuthorityMonitor,
}

/// The law over N agents: validated configuration, graph, and per-agent state, all sized once
/// at construction. [`Law::step`] allocates nothing.
#[derive(Clone, Debug)]
pub struct Law {
    cfg: LawConfig,
    graph: Graph,
    /// d_i per agent (see [`Graph::self_weight`]).
    self_weight: Box<[f64]>,
    agents: Box<[AgentState]>,
    /// Frames sent after the one the plant applied over the last period (delay-aware step;
    /// [`Law::note_applied`]).
    lag: usize,
    /// The lags of the last frames, whose spread lengthens the step horizon.
    lags: FrameWindow,
    /// Their spread, max L − min L (updated by [`Law::note_applied`]).
    lag_spread: usize,
    /// Law time stepped since the last reset of the prediction (the recovery horizon).
    since_reset_s: f64,
    /// The law time `t` of the last step; `None` after a hold or a reset.
    last_t: Option<f64>,
    /// Periods between the last law steps (1 on a controller that steps every period; more
    /// when it got the CPU late, or the plant ran several periods on our last rate).
    gaps: FrameWindow,
    /// Their largest value, for the step horizon.
    gap_max: usize,
    /// Setpoint bands in SI (rad/s, V).
    band_f: [f64; 2],
    band_v: [f64; 2],
}

/// `present` of [`Law::step_agent`] with every neighbour in.
pub const ALL_NEIGHBOURS: u64 = u64::MAX;

/// Whether agent `j`'s bit is set in a `present` mask (agents past 64 always are).
fn is_present(present: u64, j: usize) -> bool {
    j >= 64 || present & (1 << j) != 0
}

/// What one loop's rate needs of its own agent's step.
#[derive(Clone, Copy)]
struct Own<'a> {
    i: usize,
    /// d_i ([`Graph::self_weight`]).
    d_i: f64,
    t: f64,
    dt: f64,
    freeze: bool,
    meas: &'a DgMeasurement,
}

/// Which loop a helper works on.
#[derive(Clone, Copy)]
enum Loop {
    Frequency,
    Voltage,
}

impl Law {
    /// Validates the configuration and sizes the state. Allocates; call at start-up.
    pub fn new(cfg: LawConfig, graph: Graph) -> Result<Self, LawError> {
        cfg.validate()?;
        let n = graph.len();
        let self_weight = (0..n).map(|i| graph.self_weight(i)).collect();
        let init = |g: &LoopConfig| AdaptiveGain {
            phi: g.phi0,
            phi_hat: g.phi_hat0,
        };
        let agent = AgentState {
            f: init(&cfg.frequency),
            v: init(&cfg.voltage),
            out: AgentOutput {
                phi_f: cfg.frequency.phi0,
                phi_v: cfg.voltage.phi0,
                ..AgentOutput::default()
            },
            last: LastStep::default(),
            sent: RateHistory::default(),
            authority: AuthorityMonitor::default(),
        };
        let two_pi = 2.0 * std::f64::consts::PI;
        Ok(Law {
            band_f: [
                cfg.frequency.band[0] * two_pi,
                cfg.frequency.band[1] * two_pi,
            ],
            band_v: cfg.voltage.band,
            lags: FrameWindow::new(cfg.horizon_lag_window),
            lag_spread: 0,
            since_reset_s: 0.0,
            last_t: None,
            gaps: FrameWindow::new(cfg.horizon_lag_window),
            gap_max: 1,
            cfg,
            graph,
            self_weight,
            agents: vec![agent; n].into(),
            lag: 0,
        })
    }

    /// The validated configuration.
    pub fn config(&self) -> &LawConfig {
        &self.cfg
    }

    /// The communication graph.
    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// Number of agents N.
    pub fn len(&self) -> usize {
        self.agents.len()
    }

    /// Always false for a valid law.
    pub fn is_empty(&self) -> bool {
        self.agents.is_empty()
    }

    /// Agent i's output of the last step.
    pub fn output(&self, i: usize) -> &AgentOutput {
        &self.agents[i].out
    }

    /// Agent i's adaptive gains (frequency, voltage).
    pub fn adaptive(&self, i: usize) -> (AdaptiveGain, AdaptiveGain) {
        (self.agents[i].f, self.agents[i].v)
    }

    /// Forgets the actuation residual entirely: the next step predicts none, and the step
    /// horizon starts again from `horizon_recovery_s`. Call it when the plant restarted or the
    /// rates were held at zero (FailSafe). O(N).
    pub fn reset_prediction(&mut self) {
        self.since_reset_s = 0.0;
        self.last_t = None;
        self.agents.iter_mut().for_each(|a| {
            a.last.valid = false;
            a.last.residual = (0.0, 0.0);
            a.sent.clear();
        });
    }

    /// Holding (the watchdog's reaction to a silent link, [`crate::watchdog::Reaction::Hold`]):
    /// writes into `rates` the rates that hold each setpoint still against the attack last
    /// estimated, u = −r̄ (the actuation residual of part 3, `docs/law.md`; limited to
    /// ±rate_max, and zero without the prediction or after a reset), and remembers them as
    /// sent. φ/φ̂ do not advance and the residual estimate is held: the step after Holding
    /// keeps r̄ instead of computing one across the gap. Zero rates instead would hand the
    /// plant the whole attack for as long as the link is silent, and a reset would leave it
    /// uncancelled until r̄ is learnt again. O(N), no allocation.
    pub fn hold(&mut self, rates: &mut [(f64, f64)]) {
        self.last_t = None;
        let lim = (self.cfg.frequency.rate_max, self.cfg.voltage.rate_max);
        for (a, r) in self.agents.iter_mut().zip(rates.iter_mut()) {
            let u = |res: f64, lim: f64| {
                if res.is_finite() {
                    (-res).clamp(-lim, lim)
                } else {
                    0.0
                }
            };
            *r = (u(a.last.residual.0, lim.0), u(a.last.residual.1, lim.1));
            a.last.valid = false;
            a.sent.push(*r);
        }
    }

    /// A cycle with no usable frame on a normal link: the last rates go out again (`rates`,
    /// as the law left them), remembered as sent so the lag of later frames still names the
    /// right rate, and the next step holds the residual estimate. O(N), no allocation.
    pub fn repeat(&mut self, rates: &[(f64, f64)]) {
        for (a, r) in self.agents.iter_mut().zip(rates) {
            a.last.valid = false;
            a.sent.push(*r);
        }
    }

    /// Names the rate the plant applied over the last period, for the next [`Law::step`]:
    /// `lag` frames were sent after it (0: our newest; see [`crate::delay::lag`]). A lag the
    /// history cannot cover distrusts the last step. The lag also enters the window whose
    /// spread sets the step horizon (`law.horizon_lag_window`). Only the delay-aware step
    /// reads it. O(N + horizon_lag_window).
    pub fn note_applied(&mut self, lag: u32) {
        let lag = lag as usize;
        self.lags.push(lag);
        self.lag_spread = self.lags.spread();
        if lag >= HISTORY {
            self.lag = HISTORY - 1;
            self.distrust_last_step();
        } else {
            self.lag = lag;
        }
    }

    /// The shortest step horizon now, s: `horizon_recovery_s` right after a reset, falling
    /// linearly over `horizon_recovery_ramp_s` to `horizon_min_s`. O(1).
    fn horizon_floor_s(&self) -> f64 {
        let c = &self.cfg;
        let left = if c.horizon_recovery_ramp_s > 0.0 {
            (1.0 - self.since_reset_s / c.horizon_recovery_ramp_s).max(0.0)
        } else {
            0.0
        };
        c.horizon_min_s.max(c.horizon_recovery_s * left)
    }

    /// Whether the delay-aware step runs (implicit, `delay_compensation`). O(1).
    fn delay_aware(&self) -> bool {
        self.cfg.delay_compensation && self.cfg.discretisation == Discretisation::Implicit
    }

    /// The last period's data cannot be trusted (a frame was missed, or the plant applied
    /// another of our frames than the last): the next step keeps the previous residual estimate
    /// instead of computing one. The attack changes little in one period, so this is far better
    /// than predicting none. O(N).
    pub fn distrust_last_step(&mut self) {
        self.agents.iter_mut().for_each(|a| a.last.valid = false);
    }

    /// The actuation residual r = (x_k − x_{k−1})/h − u_{k−1} of agent i (frequency, voltage),
    /// with u_{k−1−L} the rate the plant applied and averaged with the last estimate when
    /// delay-aware (returned first; the period's own value second), limited to ±rate_max,
    /// taken over the `gap` periods since the last step; the held estimate when the last step
    /// is distrusted, zero after a reset or when prediction is off. O(1).
    fn actuation_residual(
        &self,
        i: usize,
        m: &DgMeasurement,
        gap: usize,
    ) -> ((f64, f64), (f64, f64)) {
        let last = &self.agents[i].last;
        if !(self.cfg.predict_actuation && self.cfg.discretisation == Discretisation::Implicit) {
            return ((0.0, 0.0), (0.0, 0.0));
        }
        if !last.valid {
            return (last.residual, last.residual);
        }
        // The rate the plant integrated since the last step — `gap` periods, each of the last
        // step's dt, over which no other rate of ours was sent: ours `lag` frames back
        // (delay-aware), else the last one we sent.
        let elapsed = gap as f64 * last.dt;
        let (u_f, u_v) = if self.delay_aware() {
            self.agents[i].sent.get(self.lag)
        } else {
            (last.u_f, last.u_v)
        };
        let r = |x: f64, x0: f64, u0: f64, lim: f64| {
            let r = (x - x0) / elapsed - u0;
            if r.is_finite() {
                r.clamp(-lim, lim)
            } else {
                0.0
            }
        };
        let now = (
            r(m.omega_n, last.omega_n, u_f, self.cfg.frequency.rate_max),
            r(m.v_n, last.v_n, u_v, self.cfg.voltage.rate_max),
        );
        if self.delay_aware() {
            // Averaged with the last estimate, r̄_k = ½(r_k + r̄_{k−1}): a switch of rate inside
            // the period (a fractional or jittered delay, invisible in the echo) adds
            // δ(u_{k−2} − u_{k−1}) to r, of alternating sign, which the mean cancels; it lags
            // a smooth μ by about h (docs/law.md).
            let mean = (
                0.5 * (now.0 + last.residual.0),
                0.5 * (now.1 + last.residual.1),
            );
            (mean, now)
        } else {
            (now, now)
        }
    }

    /// ξ_i of eq 9 (frequency) or eq 11 (voltage) from the measurements, over the
    /// in-neighbours in `present`. O(degree).
    fn neighbourhood_error(
        &self,
        i: usize,
        meas: &[DgMeasurement],
        which: Loop,
        present: u64,
    ) -> f64 {
        let (own_setpoint, own_output, c) = match which {
            Loop::Frequency => (meas[i].omega_n, meas[i].omega, self.cfg.frequency.c),
            Loop::Voltage => (meas[i].v_n, meas[i].v_od, self.cfg.voltage.c),
        };
        let mut sum = 0.0;
        for e in self.graph.neighbours(i) {
            if !is_present(present, e.from) {
                continue;
            }
            let other = match which {
                Loop::Frequency => meas[e.from].omega_n,
                Loop::Voltage => meas[e.from].v_n,
            };
            sum += e.weight * (other - own_setpoint);
        }
        for p in self.graph.pins(i) {
            let leader = &self.graph.leaders()[p.leader];
            let reference = match which {
                Loop::Frequency => leader.omega_ref,
                Loop::Voltage => leader.v_ref,
            };
            // g_ik(ω_nk − ω_ni) with ω_nk = ω_k + m_Pi·P_i, i.e. g_ik(ω_k − ω_i).
            sum += p.gain * (reference - own_output);
        }
        c * sum
    }

    /// One control step for every agent: reads `meas` (one per DG, validated finite by the
    /// caller's watchdog), the law's time `t` (s) and its period `dt` (s); writes the rates
    /// (u_fi, u_vi) into `rates`. (In Holding and FailSafe the law is not stepped at all.)
    /// A step that comes G periods after the last (t − t_last = G·dt: the controller got the
    /// CPU late, or the plant ran G periods on our last rate) takes the residual over those
    /// G periods. The delay-aware step also reads the lag of [`Law::note_applied`].
    /// O(N·(degree + lag) + horizon_lag_window), lag < [`HISTORY`]; no allocation, no lock,
    /// no clock. A non-finite intermediate never leaves: that agent's rate is set to 0 and
    /// counted.
    pub fn step(
        &mut self,
        t: f64,
        dt: f64,
        meas: &[DgMeasurement],
        rates: &mut [(f64, f64)],
    ) -> StepReport {
        let mut report = StepReport::default();
        let gap = self.begin_step(t, dt);
        for (i, r) in rates.iter_mut().enumerate().take(self.agents.len()) {
            *r = self.step_one(i, t, dt, gap, meas, ALL_NEIGHBOURS, &mut report);
        }
        self.end_step(t, dt, gap);
        report
    }

    /// One control step of agent `i` alone, as one agent of a distributed controller steps it
    /// (`docs/distributed.md`): the same arithmetic as [`Law::step`] for row i, so N agents
    /// each stepping their own row reproduce [`Law::step`] bit for bit. Reads `meas[i]` (the
    /// own DG's measurement) and, of each in-neighbour j whose bit is set in `present`, only
    /// `meas[j].omega_n` and `meas[j].v_n` (what the neighbour published). A neighbour whose
    /// bit is clear (dropped, [`crate::neighbour`]) is left out of ξ_i (eqs 9/11); d_i stays
    /// the graph's (see the step).
    /// Writes only `rates[i]`. O(degree + lag), no allocation, no lock, no clock.
    pub fn step_agent(
        &mut self,
        i: usize,
        t: f64,
        dt: f64,
        meas: &[DgMeasurement],
        present: u64,
        rates: &mut [(f64, f64)],
    ) -> StepReport {
        let mut report = StepReport::default();
        let gap = self.begin_step(t, dt);
        rates[i] = self.step_one(i, t, dt, gap, meas, present, &mut report);
        self.end_step(t, dt, gap);
        report
    }

    /// Periods since the last step (1 unless this step comes late, or the plant ran several
    /// periods on our last rate): the residual is taken over them, and the horizon covers the
    /// longest such run in the window. O(horizon_lag_window).
    fn begin_step(&mut self, t: f64, dt: f64) -> usize {
        match self.last_t {
            Some(t0) => {
                let g = ((t - t0) / dt).round();
                let g = if g.is_finite() {
                    g.clamp(1.0, MAX_HORIZON as f64)
                } else {
                    1.0
                };
                self.gaps.push(g as usize);
                self.gap_max = self.gaps.max().max(1);
                g as usize
            }
            None => 1,
        }
    }

    fn end_step(&mut self, t: f64, dt: f64, gap: usize) {
        self.since_reset_s += gap as f64 * dt;
        self.last_t = Some(t);
    }

    /// Agent i's step (the body of [`Law::step`] for one row); returns its rates. O(degree +
    /// lag).
    #[allow(clippy::too_many_arguments)]
    fn step_one(
        &mut self,
        i: usize,
        t: f64,
        dt: f64,
        gap: usize,
        meas: &[DgMeasurement],
        present: u64,
        report: &mut StepReport,
    ) -> (f64, f64) {
        let xi_f = self.neighbourhood_error(i, meas, Loop::Frequency, present);
        let xi_v = self.neighbourhood_error(i, meas, Loop::Voltage, present);
        let ((r_f, r_v), (raw_f, raw_v)) = self.actuation_residual(i, &meas[i], gap);
        if self.agents[i].last.valid && self.cfg.predict_actuation {
            let lim = (self.cfg.frequency.rate_max, self.cfg.voltage.rate_max);
            let mon = &mut self.agents[i].authority;
            for (which, r, lim, l) in [
                (0, raw_f, lim.0, ActuatorLoop::Frequency),
                (1, raw_v, lim.1, ActuatorLoop::Voltage),
            ] {
                if mon.observe(which, r, lim) && report.authority.is_none() {
                    report.authority = Some(AuthorityEvent {
                        t_s: t,
                        dg: i + 1,
                        which: l,
                        rate_max: lim,
                    });
                }
            }
        }
        // Delay-aware: what the rates in flight, plus the residual over their periods,
        // move the own setpoint by (per unit h) before this step's rate acts.
        let aware = self.delay_aware();
        let (s_f, s_v) = if aware {
            let s = self.agents[i].sent.in_flight(self.lag);
            let l = self.lag as f64;
            (s.0 + l * r_f, s.1 + l * r_v)
        } else {
            (0.0, 0.0)
        };
        // φ/φ̂ advance only on a period whose data are consistent (delay-aware).
        let freeze = aware && !self.agents[i].last.valid;
        // d_i over the whole graph, whatever is present: it sets how hard the implicit step
        // leans on the own setpoint (a = c·d_i·h), which is also what cancels the estimated
        // attack (the a·r term). An agent whose every neighbour dropped out keeps cancelling it
        // and holds its setpoint, instead of handing the plant the whole attack (d_i = 0).
        let d_i = self.self_weight[i];
        let own = Own {
            i,
            d_i,
            t,
            dt,
            freeze,
            meas: &meas[i],
        };
        let (u_f, gamma_f) = self.loop_rate(&own, Loop::Frequency, xi_f, r_f, s_f, report);
        let (u_v, gamma_v) = self.loop_rate(&own, Loop::Voltage, xi_v, r_v, s_v, report);
        let a = &mut self.agents[i];
        a.last = LastStep {
            valid: true,
            residual: (r_f, r_v),
            dt,
            omega_n: meas[i].omega_n,
            v_n: meas[i].v_n,
            u_f,
            u_v,
        };
        a.sent.push((u_f, u_v));
        a.out = AgentOutput {
            u_f,
            u_v,
            xi_f,
            xi_v,
            gamma_f,
            gamma_v,
            phi_f: a.f.phi,
            phi_v: a.v.phi,
        };
        (u_f, u_v)
    }

    /// The rate and Γ of one loop of agent `own.i`, advancing that loop's φ/φ̂. `residual` is
    /// the predicted actuation residual (0 unless the implicit step predicts it); `in_flight`
    /// the own setpoint's predicted move, per unit h, before this step's rate acts (0 unless
    /// the step is delay-aware). O(1).
    fn loop_rate(
        &mut self,
        own: &Own<'_>,
        which: Loop,
        xi: f64,
        residual: f64,
        in_flight: f64,
        report: &mut StepReport,
    ) -> (f64, f64) {
        let Own {
            i,
            d_i,
            t,
            dt,
            freeze,
            meas,
        } = *own;
        let horizon_floor_s = self.horizon_floor_s();
        let (g, gain, band, setpoint) = match which {
            Loop::Frequency => (
                &self.cfg.frequency,
                &mut self.agents[i].f,
                self.band_f,
                meas.omega_n,
            ),
            Loop::Voltage => (
                &self.cfg.voltage,
                &mut self.agents[i].v,
                self.band_v,
                meas.v_n,
            ),
        };
        if !xi.is_finite() {
            report.nonfinite += 1;
            return (0.0, 0.0);
        }
        let implicit = self.cfg.discretisation == Discretisation::Implicit;
        let aware = implicit && self.cfg.delay_compensation;
        let a = g.c * d_i * dt;
        // The error the step would end with if we sent no rate: ξ − a·(s + r), s the in-flight
        // move (0 unless delay-aware), r the residual (0 when explicit).
        let xi_free = xi - a * (in_flight + residual);
        // Delay-aware: the error at the end of the step horizon of M periods
        // (crate::delay::horizon) if we sent no rate, ξ − a·s − M·a·r; the implicit step over
        // that horizon has a_M = M·a (M = 1: the line above).
        let (xi_free_m, a_m) = match crate::delay::horizon(
            horizon_floor_s,
            dt,
            self.lag,
            self.lag_spread,
            self.gap_max,
        ) {
            1 => (xi_free, a),
            m => (xi - a * in_flight - m as f64 * a * residual, m as f64 * a),
        };
        let setpoint = setpoint + dt * in_flight;
        let (mut u, gamma) = match self.cfg.kind {
            LawKind::Conventional if implicit => (xi_free / (1.0 + a), 0.0),
            LawKind::Conventional => (xi, 0.0),
            LawKind::Resilient if aware && !freeze => {
                // φ_{k+1} and ξ̃ solved together (crate::delay::implicit_adaptation).
                let eta = eta(g, t);
                let mut zero = *gain;
                zero.advance_exact(0.0, g, dt);
                let mut one = *gain;
                one.advance_exact(1.0, g, dt);
                let k_phi = one.phi - zero.phi;
                let (p, clamped) = crate::delay::implicit_adaptation(
                    xi_free_m, a_m, eta, zero.phi, k_phi, g.phi_max,
                );
                let x = implicit_error(xi_free_m, a_m, p.exp(), eta);
                gain.advance_exact(((p - zero.phi) / k_phi).max(0.0), g, dt);
                if clamped || gain.phi > g.phi_max {
                    gain.phi = g.phi_max;
                    report.clamps += 1;
                }
                let gamma = compensation(x, gain.phi.exp(), eta);
                (x + gamma, gamma)
            }
            LawKind::Resilient => {
                let e_phi = gain.phi.min(g.phi_max).exp();
                let eta = eta(g, t);
                let x = if implicit {
                    implicit_error(xi_free, a, e_phi, eta)
                } else {
                    xi
                };
                let gamma = compensation(x, e_phi, eta);
                if !freeze {
                    if implicit {
                        gain.advance_exact(xi.abs(), g, dt);
                    } else {
                        gain.advance_euler(xi.abs(), g, dt);
                    }
                    if gain.phi > g.phi_max {
                        gain.phi = g.phi_max;
                        report.clamps += 1;
                    }
                }
                (x + gamma, gamma)
            }
        };
        if u.abs() > g.rate_max {
            u = g.rate_max.copysign(u);
            report.clamps += 1;
        }
        // Setpoint band: never ask the setpoint to leave [lo, hi] within this step.
        let up = ((band[1] - setpoint) / dt).max(0.0);
        let down = ((band[0] - setpoint) / dt).min(0.0);
        if u > up || u < down {
            u = u.clamp(down, up);
            report.clamps += 1;
        }
        if !(u.is_finite() && gamma.is_finite()) {
            report.nonfinite += 1;
            return (0.0, 0.0);
        }
        (u, gamma)
    }
}

#[cfg(test)]
mod tests;
