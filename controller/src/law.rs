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
//! ω_i, v_odi, ω_ni and V_ni — no droop gain and no power.
//!
//! Discrete time is explained in `docs/law.md`. In short: [`Discretisation::Implicit`] (the
//! default) evaluates each agent's own ξ and Γ at the predicted end of the step (after Acary &
//! Brogliato's implicit discretisation of sliding-mode terms; closed form in
//! [`implicit_error`]) and integrates the linear φ/φ̂ pair exactly
//! ([`AdaptiveGain::advance_exact`]); [`Discretisation::Explicit`] is forward Euler of eqs
//! 20–21, kept so users can watch it fail at the paper's gains.

use crate::authority::{ActuatorLoop, AuthorityEvent, AuthorityMonitor};
use crate::delay::{RateHistory, HISTORY};
use crate::graph::Graph;
use serde::{Deserialize, Serialize};

/// Which law runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LawKind {
    /// Eqs 9 and 11.
    Conventional,
    /// Eqs 20–21.
    Resilient,
}

/// How the continuous law is turned into a step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Discretisation {
    /// Own-agent implicit step (closed form) plus exact φ/φ̂ update. Default.
    Implicit,
    /// Forward Euler of eqs 9, 11, 20, 21 with measured ξ.
    Explicit,
}

/// The form of η(t) in Γ = ξ·e^φ/(|ξ| + η). The paper's text says η = e^{−α}, a constant; its
/// proof (after eq 25) uses η = e^{−αt²}, which decays as Theorem 1 needs (|μ|·η → 0).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EtaForm {
    /// η = e^{−α} (the case-study text).
    Constant,
    /// η = e^{−αt²} (the proof). Default.
    Gaussian,
    /// η = e^{−αt}.
    Exponential,
}

/// Gains and engineering limits of one loop (frequency or voltage) — the same for every DG.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopConfig {
    /// c_i of eqs 9/11 (paper: c_f = 20, c_v = 10).
    pub c: f64,
    /// Adaptation gain β_i of eqs 20–21 (paper: β_f = 350, β_v = 20).
    pub beta: f64,
    /// α_i of η(t) (paper: 0.01).
    pub alpha: f64,
    /// υ_i, the leakage of φ towards φ̂ in eqs 20–21 (open in the paper; default 0.3).
    pub upsilon: f64,
    /// κ_i, the rate at which φ̂ follows φ (open in the paper; default 5).
    pub kappa: f64,
    /// φ(0), positive as the paper asks (open; default 1).
    pub phi0: f64,
    /// φ̂(0) ≤ φ(0) so that φ̃(0) = φ(0) − φ̂(0) ≥ 0 as the proof asks (open; default 0).
    pub phi_hat0: f64,
    /// The form of η(t).
    pub eta: EtaForm,
    /// Floor on η(t), keeping Γ's boundary layer finite when e^{−αt²} underflows.
    pub eta_min: f64,
    /// Clamp φ ≤ φ_max so e^φ stays finite (engineering; counted).
    pub phi_max: f64,
    /// Clamp |u| ≤ rate_max (rad/s² or V/s; engineering; counted).
    pub rate_max: f64,
    /// Setpoint band [lo, hi] in Hz (frequency loop) or V (voltage loop): the law never asks
    /// the setpoint to move further out of it (engineering; counted).
    pub band: [f64; 2],
}

impl LoopConfig {
    /// The paper's frequency loop (c_f = 20, β_f = 350, α = 0.01) with documented choices.
    pub fn paper_frequency() -> Self {
        LoopConfig {
            c: 20.0,
            beta: 350.0,
            alpha: 0.01,
            upsilon: 0.3,
            kappa: 5.0,
            phi0: 1.0,
            phi_hat0: 0.0,
            eta: EtaForm::Gaussian,
            eta_min: 1e-6,
            phi_max: 12.0,
            rate_max: 2.0e3,
            band: [57.0, 63.0],
        }
    }

    /// The paper's voltage loop (c_v = 10, β_v = 20, α = 0.01) with documented choices.
    pub fn paper_voltage() -> Self {
        LoopConfig {
            c: 10.0,
            beta: 20.0,
            band: [300.0, 380.0],
            rate_max: 2.0e4,
            ..Self::paper_frequency()
        }
    }

    /// Refuses an unusable loop at load, naming `prefix.key` and the reason.
    pub fn validate(&self, prefix: &str) -> Result<(), LawError> {
        let positive = [
            ("c", self.c),
            ("beta", self.beta),
            ("alpha", self.alpha),
            ("kappa", self.kappa),
            ("eta_min", self.eta_min),
            ("rate_max", self.rate_max),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(LawError::new(prefix, key, v, "must be finite and > 0"));
            }
        }
        if !(self.upsilon.is_finite() && self.upsilon >= 0.0) {
            return Err(LawError::new(
                prefix,
                "upsilon",
                self.upsilon,
                "must be finite and ≥ 0",
            ));
        }
        if !(self.phi0.is_finite() && self.phi0 > 0.0) {
            return Err(LawError::new(
                prefix,
                "phi0",
                self.phi0,
                "must be > 0 (paper, after eq 21)",
            ));
        }
        if !(self.phi_hat0.is_finite() && self.phi_hat0 <= self.phi0) {
            return Err(LawError::new(
                prefix,
                "phi_hat0",
                self.phi_hat0,
                "must be finite and ≤ phi0 (φ̃(0) ≥ 0, appendix)",
            ));
        }
        if !(self.phi_max.is_finite() && self.phi_max >= self.phi0 && self.phi_max <= 50.0) {
            return Err(LawError::new(
                prefix,
                "phi_max",
                self.phi_max,
                "must lie in [phi0, 50] so e^φ stays finite",
            ));
        }
        if !(self.band[0].is_finite() && self.band[1].is_finite() && self.band[0] < self.band[1]) {
            return Err(LawError::new(
                prefix,
                "band",
                self.band[0],
                "needs finite lo < hi",
            ));
        }
        Ok(())
    }
}

/// The law section of a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LawConfig {
    pub kind: LawKind,
    pub discretisation: Discretisation,
    /// Implicit step only: predict the own setpoint at the end of the step with the actuation
    /// residual observed in the last step, r = (x_k − x_{k−1})/h − u_{k−1} (whatever the
    /// actuator added to our rate, eq 5+), so the one-step delay of a sampled controller does not
    /// leave an offset of h·μ. The cancelling itself is still Γ's (|Γ| < e^φ). Default true.
    pub predict_actuation: bool,
    /// Implicit step only: the delay-aware discretisation (`docs/law.md`, beyond the paper).
    /// The residual is attributed to the rate the plant applied (named by its `echo_seq`, see
    /// [`Law::note_applied`]), the own setpoint is predicted over the rates still in flight,
    /// φ/φ̂ are driven by the predicted post-step error and advance only on consistent
    /// periods. `false` is the earlier scheme (residual against our last rate, adaptation by
    /// the measured |ξ|). Default true.
    #[serde(default = "default_true")]
    pub delay_compensation: bool,
    pub frequency: LoopConfig,
    pub voltage: LoopConfig,
}

fn default_true() -> bool {
    true
}

impl LawConfig {
    pub fn paper(kind: LawKind) -> Self {
        LawConfig {
            kind,
            discretisation: Discretisation::Implicit,
            predict_actuation: true,
            delay_compensation: true,
            frequency: LoopConfig::paper_frequency(),
            voltage: LoopConfig::paper_voltage(),
        }
    }

    pub fn validate(&self) -> Result<(), LawError> {
        self.frequency.validate("law.frequency")?;
        self.voltage.validate("law.voltage")
    }
}

/// A refused law configuration: the key, its value and the reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key} = {value}: {reason}")]
pub struct LawError {
    pub key: String,
    pub value: f64,
    pub reason: &'static str,
}

impl LawError {
    fn new(prefix: &str, key: &str, value: f64, reason: &'static str) -> Self {
        LawError {
            key: format!("{prefix}.{key}"),
            value,
            reason,
        }
    }
}

/// What the law reads of one DG each step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Measurement {
    /// ω_i, rad/s (eq 1).
    pub omega: f64,
    /// v_odi, V (eq 2).
    pub v_od: f64,
    /// ω_ni, rad/s: the primary setpoint the plant integrates (eq 3).
    pub omega_n: f64,
    /// V_ni, V (eq 4).
    pub v_n: f64,
}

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

/// The adaptive pair (φ, φ̂) of one agent and one loop (eqs 20–21).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveGain {
    pub phi: f64,
    pub phi_hat: f64,
}

impl AdaptiveGain {
    /// Exact discretisation of the linear pair φ̇ = β(|ξ| − υ(φ − φ̂)), φ̂̇ = κ(φ − φ̂) with |ξ|
    /// held over the step (zero-order hold). With φ̃ = φ − φ̂ and s = κφ + βυφ̂ the pair splits
    /// into φ̃̇ = β|ξ| − λφ̃ (λ = βυ + κ) and ṡ = κβ|ξ| (the appendix's eq for φ̃), both solved in
    /// closed form. O(1).
    pub fn advance_exact(&mut self, abs_xi: f64, g: &LoopConfig, h: f64) {
        let lambda = g.beta * g.upsilon + g.kappa;
        let tilde = self.phi - self.phi_hat;
        let decay = (-lambda * h).exp();
        let tilde_next = tilde * decay + g.beta * abs_xi / lambda * (1.0 - decay);
        let s_next =
            g.kappa * self.phi + g.beta * g.upsilon * self.phi_hat + g.kappa * g.beta * abs_xi * h;
        self.phi = (s_next + g.beta * g.upsilon * tilde_next) / lambda;
        self.phi_hat = (s_next - g.kappa * tilde_next) / lambda;
    }

    /// Forward Euler of the same pair. O(1).
    pub fn advance_euler(&mut self, abs_xi: f64, g: &LoopConfig, h: f64) {
        let tilde = self.phi - self.phi_hat;
        self.phi += h * g.beta * (abs_xi - g.upsilon * tilde);
        self.phi_hat += h * g.kappa * tilde;
    }
}

/// η(t) of eqs 20–21 in the configured form, floored at `eta_min`. O(1).
pub fn eta(g: &LoopConfig, t: f64) -> f64 {
    let e = match g.eta {
        EtaForm::Constant => (-g.alpha).exp(),
        EtaForm::Gaussian => (-g.alpha * t * t).exp(),
        EtaForm::Exponential => (-g.alpha * t).exp(),
    };
    e.max(g.eta_min)
}

/// Γ = ξ·e^φ/(|ξ| + η) (eqs 20–21). O(1).
#[inline]
pub fn compensation(xi: f64, e_phi: f64, eta: f64) -> f64 {
    xi * e_phi / (xi.abs() + eta)
}

/// The implicit own-agent step: the error ξ̃ at the end of the step that satisfies
/// ξ̃ = ξ − a·(ξ̃ + Γ(ξ̃)), a = c_i·d_i·h, i.e. ξ̃(1 + a) + a·E·ξ̃/(|ξ̃| + η) = ξ with E = e^φ.
/// ξ̃ has the sign of ξ and r = |ξ̃| is the positive root of
/// (1 + a)r² + ((1 + a)η + aE − |ξ|)r − |ξ|η = 0, computed without cancellation. O(1).
pub fn implicit_error(xi: f64, a: f64, e_phi: f64, eta: f64) -> f64 {
    let m = xi.abs();
    let b = (1.0 + a) * eta + a * e_phi - m;
    let disc = (b * b + 4.0 * (1.0 + a) * m * eta).sqrt();
    let r = if b >= 0.0 {
        if m == 0.0 {
            0.0
        } else {
            2.0 * m * eta / (b + disc)
        }
    } else {
        (disc - b) / (2.0 * (1.0 + a))
    };
    r.copysign(xi)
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
    /// Setpoint bands in SI (rad/s, V).
    band_f: [f64; 2],
    band_v: [f64; 2],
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
            cfg,
            graph,
            self_weight,
            agents: vec![agent; n].into(),
            lag: 0,
        })
    }

    pub fn config(&self) -> &LawConfig {
        &self.cfg
    }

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

    /// Forgets the actuation residual entirely: the next step predicts none. Call it when the
    /// plant restarted or the rates were held at zero (Holding, FailSafe). O(N).
    pub fn reset_prediction(&mut self) {
        self.agents.iter_mut().for_each(|a| {
            a.last.valid = false;
            a.last.residual = (0.0, 0.0);
            a.sent.clear();
        });
    }

    /// Names the rate the plant applied over the last period, for the next [`Law::step`]:
    /// `lag` frames were sent after it (0: our newest; see [`crate::delay::lag`]). A lag the
    /// history cannot cover distrusts the last step. Only the delay-aware step reads it. O(N).
    pub fn note_applied(&mut self, lag: u32) {
        let lag = lag as usize;
        if lag >= HISTORY {
            self.lag = HISTORY - 1;
            self.distrust_last_step();
        } else {
            self.lag = lag;
        }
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
    /// delay-aware (returned first; the period's own value second), limited to ±rate_max; the held estimate when the last step is distrusted, zero after a
    /// reset or when prediction is off. O(1).
    fn actuation_residual(&self, i: usize, m: &Measurement) -> ((f64, f64), (f64, f64)) {
        let last = &self.agents[i].last;
        if !(self.cfg.predict_actuation && self.cfg.discretisation == Discretisation::Implicit) {
            return ((0.0, 0.0), (0.0, 0.0));
        }
        if !last.valid {
            return (last.residual, last.residual);
        }
        // The rate the plant integrated over the last period: ours `lag` frames back
        // (delay-aware), else the last one we sent.
        let (u_f, u_v) = if self.delay_aware() {
            self.agents[i].sent.get(self.lag)
        } else {
            (last.u_f, last.u_v)
        };
        let r = |x: f64, x0: f64, u0: f64, lim: f64| {
            let r = (x - x0) / last.dt - u0;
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

    /// ξ_i of eq 9 (frequency) or eq 11 (voltage) from the measurements. O(degree).
    fn neighbourhood_error(&self, i: usize, meas: &[Measurement], which: Loop) -> f64 {
        let (own_setpoint, own_output, c) = match which {
            Loop::Frequency => (meas[i].omega_n, meas[i].omega, self.cfg.frequency.c),
            Loop::Voltage => (meas[i].v_n, meas[i].v_od, self.cfg.voltage.c),
        };
        let mut sum = 0.0;
        for e in self.graph.neighbours(i) {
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
    /// caller's watchdog), the law's time `t` (s) and step `dt` (s); writes the rates
    /// (u_fi, u_vi) into `rates`. `freeze_adaptation` holds φ and φ̂ (the watchdog's *Holding*).
    /// The delay-aware step also reads the lag of [`Law::note_applied`]. O(N·(degree + lag)),
    /// lag < [`HISTORY`]; no allocation, no lock, no clock. A non-finite intermediate never
    /// leaves: that agent's rate is set to 0 and counted.
    pub fn step(
        &mut self,
        t: f64,
        dt: f64,
        meas: &[Measurement],
        freeze_adaptation: bool,
        rates: &mut [(f64, f64)],
    ) -> StepReport {
        let mut report = StepReport::default();
        for i in 0..self.agents.len() {
            let xi_f = self.neighbourhood_error(i, meas, Loop::Frequency);
            let xi_v = self.neighbourhood_error(i, meas, Loop::Voltage);
            let ((r_f, r_v), (raw_f, raw_v)) = self.actuation_residual(i, &meas[i]);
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
            let freeze = freeze_adaptation || (aware && !self.agents[i].last.valid);
            let (u_f, gamma_f) = self.loop_rate(
                i,
                Loop::Frequency,
                xi_f,
                r_f,
                s_f,
                t,
                dt,
                freeze,
                meas,
                &mut report,
            );
            let (u_v, gamma_v) = self.loop_rate(
                i,
                Loop::Voltage,
                xi_v,
                r_v,
                s_v,
                t,
                dt,
                freeze,
                meas,
                &mut report,
            );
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
            rates[i] = (u_f, u_v);
        }
        report
    }

    /// The rate and Γ of one loop of agent i, advancing that loop's φ/φ̂. `residual` is the
    /// predicted actuation residual (0 unless the implicit step predicts it); `in_flight` the
    /// own setpoint's predicted move, per unit h, before this step's rate acts (0 unless the
    /// step is delay-aware). O(1).
    #[allow(clippy::too_many_arguments)]
    fn loop_rate(
        &mut self,
        i: usize,
        which: Loop,
        xi: f64,
        residual: f64,
        in_flight: f64,
        t: f64,
        dt: f64,
        freeze: bool,
        meas: &[Measurement],
        report: &mut StepReport,
    ) -> (f64, f64) {
        let (g, gain, band, setpoint) = match which {
            Loop::Frequency => (
                &self.cfg.frequency,
                &mut self.agents[i].f,
                self.band_f,
                meas[i].omega_n,
            ),
            Loop::Voltage => (
                &self.cfg.voltage,
                &mut self.agents[i].v,
                self.band_v,
                meas[i].v_n,
            ),
        };
        if !xi.is_finite() {
            report.nonfinite += 1;
            return (0.0, 0.0);
        }
        let implicit = self.cfg.discretisation == Discretisation::Implicit;
        let aware = implicit && self.cfg.delay_compensation;
        let a = g.c * self.self_weight[i] * dt;
        // The error the step would end with if we sent no rate: ξ − a·(s + r), s the in-flight
        // move (0 unless delay-aware), r the residual (0 when explicit).
        let xi_free = xi - a * (in_flight + residual);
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
                let (p, clamped) =
                    crate::delay::implicit_adaptation(xi_free, a, eta, zero.phi, k_phi, g.phi_max);
                let x = implicit_error(xi_free, a, p.exp(), eta);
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
mod tests {
    use super::*;
    use crate::graph::{GraphConfig, LeaderConfig};
    use approx::assert_relative_eq;
    use std::collections::BTreeMap;

    /// Two agents listening to each other (a₁₂ = a₂₁ = 1), one leader (60 Hz, 340 V) pinning
    /// agent 1 with g = 2.
    fn two_agents(kind: LawKind, disc: Discretisation) -> Law {
        let graph = Graph::new(&GraphConfig {
            followers: vec!["a".into(), "b".into()],
            adjacency: vec![vec![0.0, 1.0], vec![1.0, 0.0]],
            leaders: vec![LeaderConfig {
                name: "L".into(),
                f_hz: 60.0,
                v: 340.0,
                pins: BTreeMap::from([("a".into(), 2.0)]),
            }],
        })
        .unwrap();
        let mut cfg = LawConfig::paper(kind);
        cfg.discretisation = disc;
        Law::new(cfg, graph).unwrap()
    }

    fn meas() -> [Measurement; 2] {
        let w0 = 2.0 * std::f64::consts::PI * 60.0;
        [
            Measurement {
                omega: w0 - 1.0,
                v_od: 335.0,
                omega_n: w0 + 1.5,
                v_n: 345.0,
            },
            Measurement {
                omega: w0 - 0.5,
                v_od: 338.0,
                omega_n: w0 + 1.0,
                v_n: 348.0,
            },
        ]
    }

    #[test]
    fn conventional_explicit_step_matches_hand_computation() {
        let mut law = two_agents(LawKind::Conventional, Discretisation::Explicit);
        let mut rates = [(0.0, 0.0); 2];
        law.step(0.0, 1e-3, &meas(), false, &mut rates);
        // ξ_f1 = 20·[1·(ω_n2 − ω_n1) + 2·(ω_ref − ω_1)] = 20·[−0.5 + 2·1.0] = 30
        // ξ_f2 = 20·[1·(ω_n1 − ω_n2)] = 20·0.5 = 10
        // ξ_v1 = 10·[(348 − 345) + 2·(340 − 335)] = 130, ξ_v2 = 10·(345 − 348) = −30
        assert_relative_eq!(rates[0].0, 30.0, epsilon = 1e-9);
        assert_relative_eq!(rates[1].0, 10.0, epsilon = 1e-9);
        assert_relative_eq!(rates[0].1, 130.0, epsilon = 1e-9);
        assert_relative_eq!(rates[1].1, -30.0, epsilon = 1e-9);
    }

    #[test]
    fn resilient_explicit_step_matches_hand_computation() {
        let mut law = two_agents(LawKind::Resilient, Discretisation::Explicit);
        let mut rates = [(0.0, 0.0); 2];
        let t = 2.0;
        law.step(t, 1e-3, &meas(), false, &mut rates);
        // Γ = ξ e^φ0 /(|ξ| + e^{−α t²}), φ0 = 1, α = 0.01.
        let eta = (-0.01f64 * 4.0).exp();
        let e = 1f64.exp();
        assert_relative_eq!(rates[0].0, 30.0 + 30.0 * e / (30.0 + eta), epsilon = 1e-9);
        assert_relative_eq!(rates[1].1, -30.0 - 30.0 * e / (30.0 + eta), epsilon = 1e-9);
        // φ_f1 after one Euler step: 1 + h·β(|ξ| − υ(φ − φ̂)) = 1 + 1e-3·350·(30 − 0.3·1),
        // φ̂_f1 = 0 + h·κ·(φ − φ̂) = 1e-3·5·1.
        let (f, _) = law.adaptive(0);
        assert_relative_eq!(f.phi, 1.0 + 1e-3 * 350.0 * (30.0 - 0.3), epsilon = 1e-9);
        assert_relative_eq!(f.phi_hat, 1e-3 * 5.0, epsilon = 1e-12);
    }

    #[test]
    fn implicit_error_solves_its_equation() {
        for &(xi, a, e, eta) in &[
            (30.0, 0.06, 2.7, 0.96),
            (-5.0, 0.02, 8000.0, 0.02),
            (1e-9, 0.04, 1e5, 1e-6),
            (250.0, 0.004, 1.0, 0.5),
        ] {
            let x = implicit_error(xi, a, e, eta);
            let residual = x * (1.0 + a) + a * e * x / (x.abs() + eta) - xi;
            assert!(
                residual.abs() <= 1e-9 * xi.abs().max(1.0),
                "{xi} {a} {e} {eta}: {residual}"
            );
            assert_eq!(x.signum(), xi.signum());
        }
        assert_eq!(implicit_error(0.0, 0.1, 10.0, 0.1), 0.0);
    }

    #[test]
    fn implicit_conventional_is_backward_euler_on_own_state() {
        let mut law = two_agents(LawKind::Conventional, Discretisation::Implicit);
        let mut rates = [(0.0, 0.0); 2];
        law.step(0.0, 1e-3, &meas(), false, &mut rates);
        // a = c·d·h: agent 1 has d = 1 + 2 = 3.
        assert_relative_eq!(
            rates[0].0,
            30.0 / (1.0 + 20.0 * 3.0 * 1e-3),
            epsilon = 1e-12
        );
        assert_relative_eq!(
            rates[1].1,
            -30.0 / (1.0 + 10.0 * 1.0 * 1e-3),
            epsilon = 1e-12
        );
    }

    #[test]
    fn exact_adaptation_matches_fine_euler() {
        let g = LoopConfig::paper_frequency();
        let mut exact = AdaptiveGain {
            phi: 1.0,
            phi_hat: 0.0,
        };
        let mut fine = exact;
        exact.advance_exact(0.3, &g, 1e-2);
        for _ in 0..100_000 {
            fine.advance_euler(0.3, &g, 1e-7);
        }
        assert_relative_eq!(exact.phi, fine.phi, epsilon = 1e-5);
        assert_relative_eq!(exact.phi_hat, fine.phi_hat, epsilon = 1e-5);
    }

    #[test]
    fn freeze_holds_adaptation() {
        let mut law = two_agents(LawKind::Resilient, Discretisation::Implicit);
        let mut rates = [(0.0, 0.0); 2];
        let before = law.adaptive(0);
        law.step(1.0, 1e-3, &meas(), true, &mut rates);
        assert_eq!(law.adaptive(0), before);
        law.step(1.0, 1e-3, &meas(), false, &mut rates);
        assert_ne!(law.adaptive(0), before);
    }

    #[test]
    fn nonfinite_input_gives_zero_rate_and_is_counted() {
        let mut law = two_agents(LawKind::Resilient, Discretisation::Implicit);
        let mut m = meas();
        m[1].v_n = f64::NAN;
        let mut rates = [(1.0, 1.0); 2];
        let r = law.step(1.0, 1e-3, &m, false, &mut rates);
        assert!(r.nonfinite >= 1);
        for (f, v) in rates {
            assert!(f.is_finite() && v.is_finite());
        }
    }

    #[test]
    fn bad_configuration_names_key() {
        let mut cfg = LawConfig::paper(LawKind::Resilient);
        cfg.voltage.kappa = 0.0;
        let e = cfg.validate().unwrap_err();
        assert_eq!(e.key, "law.voltage.kappa");
        cfg.voltage.kappa = 1.0;
        cfg.frequency.phi_hat0 = 2.0;
        assert_eq!(cfg.validate().unwrap_err().key, "law.frequency.phi_hat0");
    }
}
