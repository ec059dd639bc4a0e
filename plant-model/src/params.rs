//! Plant parameters: the serde schema of `scenarios/paper-plant.toml` (and of the `[plant]` table
//! of a full scenario), its validation, and the built-in paper microgrid.
//!
//! Units are SI throughout and are part of every key name (`_h` henry, `_f` farad, `_ohm`,
//! `_s`, `_hz`, `_v`, `_rad_s`). Buses are numbered from 1, as in GridKit's `Examples/Microgrid`
//! and in Bidram et al.'s figure; array indices in error keys (`dg[2]`) count from 0.

use serde::{Deserialize, Serialize};

use crate::PlantError;

/// One inverter-based DG: droop + power filter, PI voltage and current loops, LC filter and
/// coupling inductor (Pogaku et al. 2007; Bidram et al., the paper's `bidram2014distributed`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DgParams {
    /// Free-form label used in logs and signal maps (e.g. `"DG1"`).
    pub name: String,
    /// Bus (1-based) at which the coupling inductor ends.
    pub bus: usize,
    /// Filter inductance L_f [H].
    pub lf_h: f64,
    /// Filter inductor resistance r_Lf [Ω].
    pub rlf_ohm: f64,
    /// Filter capacitance C_f [F].
    pub cf_f: f64,
    /// Coupling inductance L_c [H].
    pub lc_h: f64,
    /// Coupling inductor resistance r_Lc [Ω].
    pub rlc_ohm: f64,
    /// Cut-off of the power-measurement low-pass filter ω_c [rad/s] (Pogaku 2007, power controller).
    pub omega_c_rad_s: f64,
    /// Output-current feed-forward gain F of the voltage loop (Pogaku 2007, voltage controller).
    pub f_ff: f64,
    /// Voltage-loop proportional gain K_pv [A/V].
    pub kpv: f64,
    /// Voltage-loop integral gain K_iv [A/(V·s)].
    pub kiv: f64,
    /// Current-loop proportional gain K_pc [V/A].
    pub kpc: f64,
    /// Current-loop integral gain K_ic [V/(A·s)].
    pub kic: f64,
    /// P–ω droop gain m_P [rad/(s·W)] (paper eq 1).
    pub m_p: f64,
    /// Q–v droop gain n_Q [V/var] (paper eq 2).
    pub n_q: f64,
    /// Nominal frequency setpoint ω_n(0)/2π [Hz], held during the settle phase.
    pub f_n0_hz: f64,
    /// Nominal voltage setpoint V_n(0) [V] (d-axis peak phase voltage), held during settle.
    pub v_n0_v: f64,
}

/// A series RL line between two buses (current positive from `from_bus` to `to_bus`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LineParams {
    /// Free-form label (e.g. `"line12"`).
    pub name: String,
    /// Bus (1-based) the positive current leaves.
    pub from_bus: usize,
    /// Bus (1-based) the positive current enters.
    pub to_bus: usize,
    /// Series resistance [Ω].
    pub r_ohm: f64,
    /// Series inductance [H] (the physical inductance; the reactance follows the frequency).
    pub l_h: f64,
}

/// A constant-impedance series RL load from a bus to ground.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadParams {
    /// Free-form label (e.g. `"load1"`).
    pub name: String,
    /// Bus (1-based) the load hangs from.
    pub bus: usize,
    /// Load resistance [Ω].
    pub r_ohm: f64,
    /// Load inductance [H].
    pub l_h: f64,
}

/// Everything the plant needs. Self-contained so that it can be embedded verbatim as the
/// `[plant]` table of a full scenario; the serde field names are stable API.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantParams {
    /// Fixed integration step h [s] (explicit RK4).
    pub step_s: f64,
    /// Time simulated at nominal setpoints and zero rates before t = 0 [s] (rounded to whole
    /// steps), so that t = 0 is the steady state of primary control alone.
    pub settle_s: f64,
    /// Nominal system frequency [Hz]: ω_b = 2π·f_nominal is the constant used in the inner loops'
    /// cross-coupling terms (Pogaku 2007, voltage and current controllers).
    pub f_nominal_hz: f64,
    /// Number of buses (numbered 1..=n_bus).
    pub n_bus: usize,
    /// Lower saturation band of every ω_n,i, as a frequency [Hz].
    pub f_n_min_hz: f64,
    /// Upper saturation band of every ω_n,i, as a frequency [Hz].
    pub f_n_max_hz: f64,
    /// Lower saturation band of every V_n,i [V].
    pub v_n_min_v: f64,
    /// Upper saturation band of every V_n,i [V].
    pub v_n_max_v: f64,
    /// The DGs; the first one defines the common reference frame (ω_com = ω_1, δ_1 ≡ 0).
    pub dg: Vec<DgParams>,
    /// RL lines between buses.
    pub line: Vec<LineParams>,
    /// RL loads to ground.
    pub load: Vec<LoadParams>,
}

/// The scenario file of the paper's plant, as shipped in `scenarios/paper-plant.toml`.
pub const PAPER_PLANT_TOML: &str = include_str!("../../scenarios/paper-plant.toml");

fn invalid(key: impl Into<String>, reason: impl Into<String>) -> PlantError {
    PlantError::Invalid {
        key: key.into(),
        reason: reason.into(),
    }
}

fn positive(key: &str, v: f64) -> Result<(), PlantError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(key, format!("must be finite and > 0, got {v}")))
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), PlantError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(key, format!("must be finite and >= 0, got {v}")))
    }
}

impl PlantParams {
    /// The 4-DG microgrid of Bidram et al. (values as carried by GridKit's
    /// `Examples/Microgrid`), at 60 Hz, with the paper's droop gains: the embedded
    /// [`PAPER_PLANT_TOML`], parsed. The values exist there only, each with its source.
    pub fn paper_4dg() -> Self {
        Self::from_toml_str(PAPER_PLANT_TOML).expect("the embedded paper plant is valid")
    }

    /// Parse and validate. Unknown keys are rejected (a typo is an error, not a default).
    pub fn from_toml_str(s: &str) -> Result<Self, PlantError> {
        let p: PlantParams = toml::from_str(s).map_err(|e| PlantError::Toml(e.to_string()))?;
        p.validate()?;
        Ok(p)
    }

    /// Serialise back to TOML (round-trips through [`PlantParams::from_toml_str`]).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Nominal angular frequency ω_b = 2π·f_nominal [rad/s].
    pub fn omega_b(&self) -> f64 {
        2.0 * std::f64::consts::PI * self.f_nominal_hz
    }

    /// Check every value; the error names the key (TOML path) and the reason.
    ///
    /// Besides ranges this checks the topology: bus numbers in 1..=n_bus, no self-loops, a
    /// connected network (one common frame), and every bus reached by at least one inductive
    /// branch (so the bus-voltage system of `network.rs` is non-singular).
    pub fn validate(&self) -> Result<(), PlantError> {
        positive("step_s", self.step_s)?;
        if self.step_s > 1.0e-3 {
            return Err(invalid(
                "step_s",
                format!(
                    "{} s is too coarse for the inner loops (use <= 1e-3)",
                    self.step_s
                ),
            ));
        }
        non_negative("settle_s", self.settle_s)?;
        if self.settle_s > 60.0 {
            return Err(invalid("settle_s", "must be <= 60 s"));
        }
        positive("f_nominal_hz", self.f_nominal_hz)?;
        if self.n_bus == 0 {
            return Err(invalid("n_bus", "must be >= 1"));
        }
        positive("f_n_min_hz", self.f_n_min_hz)?;
        positive("f_n_max_hz", self.f_n_max_hz)?;
        if self.f_n_min_hz >= self.f_n_max_hz {
            return Err(invalid("f_n_max_hz", "must be > f_n_min_hz"));
        }
        positive("v_n_min_v", self.v_n_min_v)?;
        positive("v_n_max_v", self.v_n_max_v)?;
        if self.v_n_min_v >= self.v_n_max_v {
            return Err(invalid("v_n_max_v", "must be > v_n_min_v"));
        }
        if self.dg.is_empty() {
            return Err(invalid("dg", "at least one DG is required"));
        }
        let bus_ok = |key: String, b: usize| -> Result<(), PlantError> {
            if b >= 1 && b <= self.n_bus {
                Ok(())
            } else {
                Err(invalid(
                    key,
                    format!("bus {b} is outside 1..={}", self.n_bus),
                ))
            }
        };
        for (i, d) in self.dg.iter().enumerate() {
            let k = |f: &str| format!("dg[{i}].{f}");
            bus_ok(k("bus"), d.bus)?;
            positive(&k("lf_h"), d.lf_h)?;
            non_negative(&k("rlf_ohm"), d.rlf_ohm)?;
            positive(&k("cf_f"), d.cf_f)?;
            positive(&k("lc_h"), d.lc_h)?;
            non_negative(&k("rlc_ohm"), d.rlc_ohm)?;
            positive(&k("omega_c_rad_s"), d.omega_c_rad_s)?;
            non_negative(&k("f_ff"), d.f_ff)?;
            non_negative(&k("kpv"), d.kpv)?;
            non_negative(&k("kiv"), d.kiv)?;
            positive(&k("kpc"), d.kpc)?;
            non_negative(&k("kic"), d.kic)?;
            non_negative(&k("m_p"), d.m_p)?;
            non_negative(&k("n_q"), d.n_q)?;
            positive(&k("f_n0_hz"), d.f_n0_hz)?;
            positive(&k("v_n0_v"), d.v_n0_v)?;
            if d.f_n0_hz < self.f_n_min_hz || d.f_n0_hz > self.f_n_max_hz {
                return Err(invalid(
                    k("f_n0_hz"),
                    "must lie within [f_n_min_hz, f_n_max_hz]",
                ));
            }
            if d.v_n0_v < self.v_n_min_v || d.v_n0_v > self.v_n_max_v {
                return Err(invalid(
                    k("v_n0_v"),
                    "must lie within [v_n_min_v, v_n_max_v]",
                ));
            }
        }
        for (i, l) in self.line.iter().enumerate() {
            let k = |f: &str| format!("line[{i}].{f}");
            bus_ok(k("from_bus"), l.from_bus)?;
            bus_ok(k("to_bus"), l.to_bus)?;
            if l.from_bus == l.to_bus {
                return Err(invalid(k("to_bus"), "a line must join two different buses"));
            }
            non_negative(&k("r_ohm"), l.r_ohm)?;
            positive(&k("l_h"), l.l_h)?;
        }
        for (i, l) in self.load.iter().enumerate() {
            let k = |f: &str| format!("load[{i}].{f}");
            bus_ok(k("bus"), l.bus)?;
            non_negative(&k("r_ohm"), l.r_ohm)?;
            positive(&k("l_h"), l.l_h)?;
        }
        // Connectivity (union-find over lines): one island, one common frame.
        let mut parent: Vec<usize> = (0..self.n_bus).collect();
        fn find(p: &mut [usize], mut x: usize) -> usize {
            while p[x] != x {
                p[x] = p[p[x]];
                x = p[x];
            }
            x
        }
        for l in &self.line {
            let (a, b) = (
                find(&mut parent, l.from_bus - 1),
                find(&mut parent, l.to_bus - 1),
            );
            parent[a] = b;
        }
        let root = find(&mut parent, 0);
        for b in 0..self.n_bus {
            if find(&mut parent, b) != root {
                return Err(invalid(
                    "line",
                    format!("bus {} is not connected to bus 1 by lines", b + 1),
                ));
            }
        }
        // A connected network with at least one DG or load has a non-singular bus matrix.
        Ok(())
    }
}
