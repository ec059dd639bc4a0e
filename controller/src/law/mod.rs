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
use crate::delay::{RateHistory, HISTORY};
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
    fn actuation_residual(&self, i: usize, m: &DgMeasurement) -> ((f64, f64), (f64, f64)) {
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
    fn neighbourhood_error(&self, i: usize, meas: &[DgMeasurement], which: Loop) -> f64 {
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
    /// (u_fi, u_vi) into `rates`. (In Holding and FailSafe the law is not stepped at all.)
    /// The delay-aware step also reads the lag of [`Law::note_applied`]. O(N·(degree + lag)),
    /// lag < [`HISTORY`]; no allocation, no lock, no clock. A non-finite intermediate never
    /// leaves: that agent's rate is set to 0 and counted.
    pub fn step(
        &mut self,
        t: f64,
        dt: f64,
        meas: &[DgMeasurement],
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
            let freeze = aware && !self.agents[i].last.valid;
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
        meas: &[DgMeasurement],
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
        let mut cfg = crate::paper::law();
        cfg.kind = kind;
        cfg.discretisation = disc;
        Law::new(cfg, graph).unwrap()
    }

    fn meas() -> [DgMeasurement; 2] {
        let w0 = 2.0 * std::f64::consts::PI * 60.0;
        [
            DgMeasurement {
                omega: w0 - 1.0,
                v_od: 335.0,
                omega_n: w0 + 1.5,
                v_n: 345.0,
                ..DgMeasurement::default()
            },
            DgMeasurement {
                omega: w0 - 0.5,
                v_od: 338.0,
                omega_n: w0 + 1.0,
                v_n: 348.0,
                ..DgMeasurement::default()
            },
        ]
    }

    #[test]
    fn conventional_explicit_step_matches_hand_computation() {
        let mut law = two_agents(LawKind::Conventional, Discretisation::Explicit);
        let mut rates = [(0.0, 0.0); 2];
        law.step(0.0, 1e-3, &meas(), &mut rates);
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
        law.step(t, 1e-3, &meas(), &mut rates);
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
    fn implicit_conventional_is_backward_euler_on_own_state() {
        let mut law = two_agents(LawKind::Conventional, Discretisation::Implicit);
        let mut rates = [(0.0, 0.0); 2];
        law.step(0.0, 1e-3, &meas(), &mut rates);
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
    fn adaptation_holds_on_a_period_whose_data_are_not_consistent() {
        let mut law = two_agents(LawKind::Resilient, Discretisation::Implicit);
        assert!(law.config().delay_compensation);
        let mut rates = [(0.0, 0.0); 2];
        let before = law.adaptive(0);
        // The first step has no previous period to check: φ, φ̂ hold.
        law.step(1.0, 1e-3, &meas(), &mut rates);
        assert_eq!(law.adaptive(0), before);
        law.step(1.001, 1e-3, &meas(), &mut rates);
        let moved = law.adaptive(0);
        assert_ne!(moved, before);
        // A missed frame (or a lag the history cannot cover) distrusts the last period.
        law.distrust_last_step();
        law.step(1.002, 1e-3, &meas(), &mut rates);
        assert_eq!(law.adaptive(0), moved);
    }

    #[test]
    fn nonfinite_input_gives_zero_rate_and_is_counted() {
        let mut law = two_agents(LawKind::Resilient, Discretisation::Implicit);
        let mut m = meas();
        m[1].v_n = f64::NAN;
        let mut rates = [(1.0, 1.0); 2];
        let r = law.step(1.0, 1e-3, &m, &mut rates);
        assert!(r.nonfinite >= 1);
        for (f, v) in rates {
            assert!(f.is_finite() && v.is_finite());
        }
    }
}
