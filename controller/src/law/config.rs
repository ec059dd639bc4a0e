//! The law's configuration (the scenario's `[law]` table): which law, its discretisation, and
//! each loop's gains and engineering limits, validated at load with the key and the reason.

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
    /// the setpoint to move further out of it (engineering; counted). Exactly two numbers.
    #[serde(deserialize_with = "pair")]
    pub band: [f64; 2],
}

/// `[lo, hi]`: exactly two numbers. (serde's fixed-size array lets a TOML array of three
/// be read as its first two.)
fn pair<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
    use serde::de::Error as _;
    let v = Vec::<f64>::deserialize(d)?;
    <[f64; 2]>::try_from(v.as_slice())
        .map_err(|_| D::Error::invalid_length(v.len(), &"two numbers [lo, hi]"))
}

impl LoopConfig {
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
    /// Conventional (eqs 9, 11) or resilient (eqs 20–21).
    pub kind: LawKind,
    /// How the continuous law becomes a step.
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
    /// Delay-aware step only: the implicit step looks at least this far ahead, s (rounded up
    /// to whole periods). The step closes the predicted error over a horizon of M periods,
    /// M = max(⌈horizon_min_s/h⌉, 1 + L + spread of L) ([`crate::delay::horizon`];
    /// `docs/law.md`, "step horizon"), instead of the dead-beat single period: a switch of
    /// rate that lands at a varying point of the period (jitter) or a lag that varies makes a
    /// dead-beat step oscillate. Default 2·10⁻³ (two periods at 1 kHz, twenty at 10 kHz).
    #[serde(default = "default_horizon_min_s")]
    pub horizon_min_s: f64,
    /// Delay-aware step only: the law steps over which the spread of the plant's lag and the
    /// longest gap between steps are watched. The horizon is lengthened to G_max + L +
    /// (max L − min L) over the last `horizon_lag_window` steps (a jittered link changes L
    /// from frame to frame, a late step leaves a rate held G periods, and a dead-beat step on
    /// either oscillates), at most [`crate::delay::MAX_HORIZON`] periods; 0 keeps the horizon
    /// at 1 + L. Default 64.
    #[serde(default = "default_horizon_lag_window")]
    pub horizon_lag_window: usize,
    /// Delay-aware step only: the horizon right after a reset of the prediction (start-up,
    /// leaving FailSafe, a plant restart), s. It falls linearly to `horizon_min_s` over
    /// `horizon_recovery_ramp_s`: a large error is then closed without the overshoot a
    /// two-period horizon gives it (`docs/law.md`, "step horizon"). Default 10⁻².
    #[serde(default = "default_horizon_recovery_s")]
    pub horizon_recovery_s: f64,
    /// The time over which the recovery horizon falls back to `horizon_min_s`, s. Default 0.3.
    #[serde(default = "default_horizon_recovery_ramp_s")]
    pub horizon_recovery_ramp_s: f64,
    /// Gains and limits of the frequency loop (u_f, ω_n).
    pub frequency: LoopConfig,
    /// Gains and limits of the voltage loop (u_v, V_n).
    pub voltage: LoopConfig,
}

fn default_true() -> bool {
    true
}

fn default_horizon_min_s() -> f64 {
    2e-3
}

fn default_horizon_lag_window() -> usize {
    64
}

fn default_horizon_recovery_s() -> f64 {
    1e-2
}

fn default_horizon_recovery_ramp_s() -> f64 {
    0.3
}

impl LawConfig {
    /// Refuses an unusable configuration at load, naming `law.<loop>.<key>` and the reason.
    pub fn validate(&self) -> Result<(), LawError> {
        self.frequency.validate("law.frequency")?;
        self.voltage.validate("law.voltage")?;
        for (key, v) in [
            ("horizon_min_s", self.horizon_min_s),
            ("horizon_recovery_s", self.horizon_recovery_s),
            ("horizon_recovery_ramp_s", self.horizon_recovery_ramp_s),
        ] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                return Err(LawError::new("law", key, v, "must be finite, in [0, 1] s"));
            }
        }
        if self.horizon_lag_window > crate::delay::MAX_LAG_WINDOW {
            return Err(LawError::new(
                "law",
                "horizon_lag_window",
                self.horizon_lag_window as f64,
                "must be at most 256 frames",
            ));
        }
        Ok(())
    }
}

/// A refused law configuration: the key, its value and the reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key} = {value}: {reason}")]
pub struct LawError {
    /// The full key, e.g. `law.voltage.kappa`.
    pub key: String,
    /// The refused value (for `band`, its lower end).
    pub value: f64,
    /// Why it was refused.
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

#[cfg(test)]
mod tests {
    #[test]
    fn bad_configuration_names_key() {
        let mut cfg = crate::paper::law();
        cfg.voltage.kappa = 0.0;
        let e = cfg.validate().unwrap_err();
        assert_eq!(e.key, "law.voltage.kappa");
        cfg.voltage.kappa = 1.0;
        cfg.frequency.phi_hat0 = 2.0;
        assert_eq!(cfg.validate().unwrap_err().key, "law.frequency.phi_hat0");
        cfg.frequency.phi_hat0 = 0.0;
        cfg.horizon_min_s = f64::NAN;
        assert_eq!(cfg.validate().unwrap_err().key, "law.horizon_min_s");
        cfg.horizon_min_s = 3e-4;
        cfg.horizon_lag_window = 1000;
        assert_eq!(cfg.validate().unwrap_err().key, "law.horizon_lag_window");
    }
}
