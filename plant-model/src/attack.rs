//! False-data-injection attacks at the actuator side of the plant on the control inputs (eq 5+): ū_fi = u_fi + μ_fi,
//! ū_vi = u_vi + μ_vi, with μ built from time windows of the shapes in Table 1:
//! constant b, polynomial (a·t)³ + b and exponential e^{ρt} + b (t absolute, in seconds).
//!
//! Two presets are built in: `table1` (the whole table) and `exp-only` (its last column from
//! t = 5 s, the paper's conventional case). Table 1 stops at 20 s, the end of the paper's run;
//! here its last column continues past 20 s so longer runs stay under attack.

use serde::{Deserialize, Serialize};

/// Which control input a signal attacks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Channel {
    /// μ_fi, rad/s², added to u_fi.
    F,
    /// μ_vi, V/s, added to u_vi.
    V,
}

/// The value of one signal inside its window.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Shape {
    /// μ = b.
    Constant {
        /// Offset b, in the channel's unit (rad/s² or V/s).
        b: f64,
    },
    /// μ = (a·t)³ + b.
    Polynomial {
        /// Rate a [1/s] (t in s; the cube is taken in the channel's unit).
        a: f64,
        /// Offset b, in the channel's unit (rad/s² or V/s).
        b: f64,
    },
    /// μ = e^{ρt} + b.
    Exponential {
        /// Growth rate ρ [1/s] (t in s; the exponential is taken in the channel's unit).
        rho: f64,
        /// Offset b, in the channel's unit (rad/s² or V/s).
        b: f64,
    },
}

impl Shape {
    /// μ(t). O(1).
    pub fn value(&self, t: f64) -> f64 {
        match *self {
            Shape::Constant { b } => b,
            Shape::Polynomial { a, b } => (a * t).powi(3) + b,
            Shape::Exponential { rho, b } => (rho * t).exp() + b,
        }
    }
}

/// One attack signal on one DG and one channel, active for `from ≤ t < to`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Signal {
    /// DG number, from 1.
    pub dg: usize,
    /// The control input attacked (u_fi or u_vi).
    pub channel: Channel,
    /// Start of the window, absolute plant time [s].
    pub from: f64,
    /// End of the window [s] (excluded); absent means "until the end of the run".
    #[serde(default = "forever")]
    pub to: f64,
    /// e.g. `shape = { kind = "exponential", rho = 0.25, b = 0.8 }`.
    pub shape: Shape,
}

fn forever() -> f64 {
    f64::INFINITY
}

/// A named preset.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// No attack.
    None,
    /// Table 1, all columns.
    Table1,
    /// Table 1's last column from t = 5 s.
    ExpOnly,
}

/// The attack section of a scenario: a preset, or explicit signals, or both (added).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AttackConfig {
    /// A built-in set of signals (`preset = "table1"`); `None` for none.
    #[serde(default)]
    pub preset: Option<Preset>,
    /// Explicit signals (the `[[signal]]` tables), added to the preset's.
    #[serde(default, rename = "signal")]
    pub signals: Vec<Signal>,
    /// Where μ is added to the secondary rates (`at = "plant"`, the default, or
    /// `"controller"`).
    #[serde(default)]
    pub at: AttackSite,
    /// With a preset: its DG rows applied to every `every`-th DG instead of DGs 1–4 — DG
    /// 1 + m·every gets the row of the preset's DG (m mod 4) + 1, m = 0, 1, … (`every = 4` on
    /// 64 DGs: Table 1 on DGs 1, 5, 9, …, 61, its four rows in turn). Explicit signals are
    /// not moved.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub every: Option<usize>,
}

/// DGs a preset's rows are written for (Table 1's four).
const PRESET_DGS: usize = 4;

/// Where the attack μ is added (eq 5+) in a run against a plant over the link.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AttackSite {
    /// The plant's model injects μ at its actuator (the bundled emulator does; an OPAL model
    /// needs its own attack block). `resync sim` adds it at the actuator too.
    #[default]
    Plant,
    /// The controller adds μ to the rates it sends: for a lab whose model has no attack
    /// block. The plant must then inject none.
    Controller,
}

impl AttackSite {
    /// The TOML name.
    pub fn name(self) -> &'static str {
        match self {
            AttackSite::Plant => "plant",
            AttackSite::Controller => "controller",
        }
    }
}

/// One row of Table 1: channel, DG (from 1), b of 5–8 s, (a, b) of 8–12 s, (ρ, b) of 12–20 s.
type Table1Row = (Channel, usize, f64, (f64, f64), (f64, f64));

/// Table 1 rows for μ_f1..μ_f4 then μ_v1..μ_v4.
const TABLE1: [Table1Row; 8] = [
    (Channel::F, 1, 0.5, (0.15, 0.7), (0.25, 0.8)),
    (Channel::F, 2, 0.5, (0.25, 0.6), (0.2, 1.0)),
    (Channel::F, 3, 0.23, (0.35, 0.3), (0.15, 1.4)),
    (Channel::F, 4, 0.6, (0.15, 0.7), (0.3, 0.8)),
    (Channel::V, 1, 2.0, (0.35, 2.1), (0.3, 3.2)),
    (Channel::V, 2, 1.0, (0.45, 1.0), (0.25, 3.5)),
    (Channel::V, 3, 2.0, (0.25, 2.1), (0.35, 2.6)),
    (Channel::V, 4, 1.5, (0.15, 1.5), (0.45, 1.7)),
];

impl std::str::FromStr for Preset {
    type Err = String;
    /// `none`, `table1` or `exp-only`.
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(Preset::None),
            "table1" => Ok(Preset::Table1),
            "exp-only" => Ok(Preset::ExpOnly),
            other => Err(format!(
                "unknown attack preset `{other}` (none, table1, exp-only)"
            )),
        }
    }
}

impl Preset {
    /// The preset's name as written in configuration.
    pub fn name(self) -> &'static str {
        match self {
            Preset::None => "none",
            Preset::Table1 => "table1",
            Preset::ExpOnly => "exp-only",
        }
    }

    /// The signals of this preset.
    pub fn signals(self) -> Vec<Signal> {
        let mut out = Vec::new();
        for &(channel, dg, constant, (a, b_poly), (rho, b_exp)) in &TABLE1 {
            let exp = Shape::Exponential { rho, b: b_exp };
            match self {
                Preset::None => {}
                Preset::Table1 => {
                    out.push(Signal {
                        dg,
                        channel,
                        from: 5.0,
                        to: 8.0,
                        shape: Shape::Constant { b: constant },
                    });
                    out.push(Signal {
                        dg,
                        channel,
                        from: 8.0,
                        to: 12.0,
                        shape: Shape::Polynomial { a, b: b_poly },
                    });
                    out.push(Signal {
                        dg,
                        channel,
                        from: 12.0,
                        to: f64::INFINITY,
                        shape: exp,
                    });
                }
                Preset::ExpOnly => out.push(Signal {
                    dg,
                    channel,
                    from: 5.0,
                    to: f64::INFINITY,
                    shape: exp,
                }),
            }
        }
        out
    }
}

/// A refused attack configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AttackError {
    /// A signal names a DG the plant does not have.
    #[error("attack.signal[{index}].dg = {dg}: the scenario has DGs 1..={n}")]
    NoSuchDg {
        /// The signal, 0-based (presets' signals first).
        index: usize,
        /// The DG it names (from 1).
        dg: usize,
        /// DGs in the plant.
        n: usize,
    },
    /// A window is empty (`from ≥ to`) or `from` is not finite.
    #[error("attack.signal[{index}]: window from = {from} to = {to} is empty or not a number")]
    BadWindow {
        /// The signal, 0-based (presets' signals first).
        index: usize,
        /// Start of the window [s].
        from: f64,
        /// End of the window [s].
        to: f64,
    },
    /// `every` is 0, or given without a preset.
    #[error("attack.every = {every}: must be >= 1, with a preset")]
    BadEvery {
        /// The refused value.
        every: usize,
    },
    /// A shape parameter (a, b or ρ) is NaN or infinite.
    #[error("attack.signal[{index}]: a shape parameter is not finite")]
    NonFinite {
        /// The signal, 0-based (presets' signals first).
        index: usize,
    },
}

/// The validated attack: evaluated once per step.
#[derive(Clone, Debug)]
pub struct Attack {
    signals: Box<[Signal]>,
}

impl Attack {
    /// Validates against `n_dg` DGs. Allocates; call at load.
    pub fn new(cfg: &AttackConfig, n_dg: usize) -> Result<Self, AttackError> {
        let mut signals = cfg.preset.map(Preset::signals).unwrap_or_default();
        if let Some(every) = cfg.every {
            if every == 0 || cfg.preset.is_none() {
                return Err(AttackError::BadEvery { every });
            }
            let rows = signals;
            signals = (0..)
                .map(|m| (m, 1 + m * every))
                .take_while(|&(_, dg)| dg <= n_dg)
                .flat_map(|(m, dg)| {
                    rows.iter()
                        .filter(move |s| s.dg == m % PRESET_DGS + 1)
                        .map(move |s| Signal { dg, ..*s })
                })
                .collect();
        }
        signals.extend_from_slice(&cfg.signals);
        for (index, s) in signals.iter().enumerate() {
            if s.dg == 0 || s.dg > n_dg {
                return Err(AttackError::NoSuchDg {
                    index,
                    dg: s.dg,
                    n: n_dg,
                });
            }
            if !(s.from.is_finite() && s.from < s.to) {
                return Err(AttackError::BadWindow {
                    index,
                    from: s.from,
                    to: s.to,
                });
            }
            let finite = match s.shape {
                Shape::Constant { b } => b.is_finite(),
                Shape::Polynomial { a, b } => a.is_finite() && b.is_finite(),
                Shape::Exponential { rho, b } => rho.is_finite() && b.is_finite(),
            };
            if !finite {
                return Err(AttackError::NonFinite { index });
            }
        }
        Ok(Attack {
            signals: signals.into(),
        })
    }

    /// No signal at all.
    pub fn none() -> Self {
        Attack {
            signals: Box::new([]),
        }
    }

    /// Writes (μ_fi, μ_vi) for every DG at time t into `mu`. O(signals), no allocation.
    pub fn eval(&self, t: f64, mu: &mut [(f64, f64)]) {
        mu.iter_mut().for_each(|m| *m = (0.0, 0.0));
        for s in self.signals.iter() {
            if t >= s.from && t < s.to {
                let m = &mut mu[s.dg - 1];
                match s.channel {
                    Channel::F => m.0 += s.shape.value(t),
                    Channel::V => m.1 += s.shape.value(t),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn table1() -> Attack {
        Attack::new(
            &AttackConfig {
                preset: Some(Preset::Table1),
                ..Default::default()
            },
            4,
        )
        .unwrap()
    }

    #[test]
    fn table1_at_sample_times() {
        let a = table1();
        let mut mu = [(0.0, 0.0); 4];
        a.eval(4.999, &mut mu);
        assert!(mu.iter().all(|&m| m == (0.0, 0.0)));
        a.eval(6.0, &mut mu);
        assert_eq!(mu, [(0.5, 2.0), (0.5, 1.0), (0.23, 2.0), (0.6, 1.5)]);
        a.eval(10.0, &mut mu);
        assert_relative_eq!(mu[0].0, 1.5f64.powi(3) + 0.7);
        assert_relative_eq!(mu[1].0, 2.5f64.powi(3) + 0.6);
        assert_relative_eq!(mu[2].0, 3.5f64.powi(3) + 0.3);
        assert_relative_eq!(mu[3].1, 1.5f64.powi(3) + 1.5);
        assert_relative_eq!(mu[1].1, 4.5f64.powi(3) + 1.0);
        a.eval(16.0, &mut mu);
        assert_relative_eq!(mu[0].0, (0.25f64 * 16.0).exp() + 0.8);
        assert_relative_eq!(mu[3].0, (0.3f64 * 16.0).exp() + 0.8);
        assert_relative_eq!(mu[2].1, (0.35f64 * 16.0).exp() + 2.6);
        assert_relative_eq!(mu[3].1, (0.45f64 * 16.0).exp() + 1.7);
        // Window edges: 8 s belongs to the polynomial window, 12 s to the exponential one.
        a.eval(8.0, &mut mu);
        assert_relative_eq!(mu[0].0, 1.2f64.powi(3) + 0.7);
        a.eval(12.0, &mut mu);
        assert_relative_eq!(mu[1].0, (0.2f64 * 12.0).exp() + 1.0);
    }

    #[test]
    fn exp_only_starts_at_five_seconds() {
        let a = Attack::new(
            &AttackConfig {
                preset: Some(Preset::ExpOnly),
                ..Default::default()
            },
            4,
        )
        .unwrap();
        let mut mu = [(0.0, 0.0); 4];
        a.eval(4.9, &mut mu);
        assert_eq!(mu[0], (0.0, 0.0));
        a.eval(6.0, &mut mu);
        assert_relative_eq!(mu[0].0, (0.25f64 * 6.0).exp() + 0.8);
        assert_relative_eq!(mu[3].1, (0.45f64 * 6.0).exp() + 1.7);
    }

    #[test]
    fn custom_signals_parse_and_validate() {
        let cfg: AttackConfig = toml::from_str(
            r#"
            [[signal]]
            dg = 2
            channel = "v"
            from = 1.0
            to = 2.0
            shape = { kind = "polynomial", a = 0.5, b = 1.0 }
            "#,
        )
        .unwrap();
        let a = Attack::new(&cfg, 4).unwrap();
        let mut mu = [(0.0, 0.0); 4];
        a.eval(1.5, &mut mu);
        assert_relative_eq!(mu[1].1, 0.75f64.powi(3) + 1.0);
        let mut bad = cfg.clone();
        bad.signals[0].dg = 5;
        assert_eq!(
            Attack::new(&bad, 4).unwrap_err(),
            AttackError::NoSuchDg {
                index: 0,
                dg: 5,
                n: 4
            }
        );
        bad.signals[0].dg = 1;
        bad.signals[0].to = 0.5;
        assert!(matches!(
            Attack::new(&bad, 4),
            Err(AttackError::BadWindow { .. })
        ));
    }

    #[test]
    fn every_fourth_dg_takes_table1_rows_in_turn() {
        let cfg = AttackConfig {
            preset: Some(Preset::Table1),
            every: Some(4),
            ..Default::default()
        };
        let a = Attack::new(&cfg, 64).unwrap();
        let mut mu = [(0.0, 0.0); 64];
        a.eval(6.0, &mut mu);
        let mut four = [(0.0, 0.0); 4];
        table1().eval(6.0, &mut four);
        for (d, m) in mu.iter().enumerate() {
            if d % 4 == 0 {
                // DG 1 + 4m carries Table 1's row of DG (m mod 4) + 1.
                assert_eq!(*m, four[(d / 4) % 4], "DG {}", d + 1);
            } else {
                assert_eq!(*m, (0.0, 0.0), "DG {}", d + 1);
            }
        }
        for bad in [
            AttackConfig {
                every: Some(0),
                ..cfg.clone()
            },
            AttackConfig {
                preset: None,
                ..cfg
            },
        ] {
            assert!(matches!(
                Attack::new(&bad, 64),
                Err(AttackError::BadEvery { .. })
            ));
        }
    }
}
