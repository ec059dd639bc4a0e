//! The network's elements besides the DGs — buses, lines, two-winding transformers (a
//! fixed-ratio regulator is one with equal voltages and a tap), loads (constant impedance,
//! current or power) and shunt capacitor banks: their serde schema and the electrical values the
//! model derives from them.
//!
//! Conventions (docs/plant.md, "Network"): voltages in the model are dq values of the peak
//! phase voltage; a bus's `kv` is the line-to-line rms voltage a lab would write, so its 1 pu
//! is `kv·1000·√(2/3)` volts of v_d. Powers `p_w`, `q_var`, `kvar` are three-phase, as in
//! OpenDSS; with the amplitude-invariant Park transform the three-phase power is 3/2·v·i of
//! the dq values, and a load of three-phase S at V_LL is the per-phase impedance V_LL²/S*.

use std::fmt;

use serde::{Deserialize, Serialize};

/// A bus as the file names it: its number (1-based) or, when the plant has a `[[bus]]` table,
/// its name (`"848"`).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum BusRef {
    /// 1-based bus number.
    Number(usize),
    /// A name from the `[[bus]]` table.
    Name(String),
}

impl fmt::Display for BusRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BusRef::Number(n) => write!(f, "{n}"),
            BusRef::Name(s) => write!(f, "\"{s}\""),
        }
    }
}

/// One bus: its name and nominal voltage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BusParams {
    /// The bus's name (`"800"`); unique.
    pub name: String,
    /// Nominal line-to-line rms voltage [kV]: the base of the bus's per-unit voltage.
    pub kv: f64,
}

impl BusParams {
    /// 1 pu in the model's units: the peak phase voltage `kv·1000·√(2/3)` [V].
    pub fn v_base_v(&self) -> f64 {
        base_peak_phase_v(self.kv)
    }
}

/// The peak phase voltage [V] of a line-to-line rms voltage `kv` [kV].
pub fn base_peak_phase_v(kv: f64) -> f64 {
    kv * 1.0e3 * (2.0f64 / 3.0).sqrt()
}

/// A series RL line between two buses (current positive from `from_bus` to `to_bus`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LineParams {
    /// Free-form label (e.g. `"line12"`).
    pub name: String,
    /// Bus the positive current leaves.
    pub from_bus: BusRef,
    /// Bus the positive current enters.
    pub to_bus: BusRef,
    /// Series resistance [Ω].
    pub r_ohm: f64,
    /// Series inductance [H] (the physical inductance; the reactance follows the frequency).
    pub l_h: f64,
}

fn one() -> f64 {
    1.0
}

fn is_one(v: &f64) -> bool {
    *v == 1.0
}

/// A balanced two-winding transformer, modelled as an ideal transformer followed by its
/// leakage impedance on the `to` side:
/// `L di/dt = w·v_from − v_to − R i − jω L i`, the `from` bus supplying `w·i`, with
/// `w = kv_to·tap / kv_from` (docs/plant.md, "Transformers"). A fixed-ratio voltage regulator is
/// one with `kv_from = kv_to` and a `tap` off 1.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransformerParams {
    /// Free-form label (e.g. `"XFM1"`).
    pub name: String,
    /// The winding-1 bus.
    pub from_bus: BusRef,
    /// The winding-2 bus.
    pub to_bus: BusRef,
    /// Winding-1 rated line-to-line voltage [kV].
    pub kv_from: f64,
    /// Winding-2 rated line-to-line voltage [kV].
    pub kv_to: f64,
    /// Rating [kVA]: with `kv_to`, the base `kv_to²/kva` of `r_pct`, `x_pct`.
    pub kva: f64,
    /// Total winding resistance [% of `kv_to²/kva`] (OpenDSS's `%r` of both windings summed,
    /// at tap 1: OpenDSS takes it on the tapped voltage, and `resync plant` converts).
    pub r_pct: f64,
    /// Leakage reactance at the nominal frequency [% of `kv_to²/kva`] (OpenDSS's `XHL` at tap
    /// 1, as `r_pct`).
    pub x_pct: f64,
    /// Winding-2 tap [pu of `kv_to`]; 1 unless a regulator's fixed tap.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub tap: f64,
}

impl TransformerParams {
    /// The ratio `w = kv_to·tap / kv_from`: winding 2's open-circuit voltage is `w·v_from`.
    pub fn ratio(&self) -> f64 {
        self.kv_to * self.tap / self.kv_from
    }

    /// The leakage impedance referred to winding 2: `(R [Ω], L [H])`, the reactance taken at
    /// `omega_b` (the nominal angular frequency).
    pub fn series_rl(&self, omega_b: f64) -> (f64, f64) {
        let z_base = (self.kv_to * 1.0e3).powi(2) / (self.kva * 1.0e3);
        (
            self.r_pct / 100.0 * z_base,
            self.x_pct / 100.0 * z_base / omega_b,
        )
    }
}

/// How a load's power follows its voltage (the ZIP families of OpenDSS's `model` 2, 5, 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LoadModel {
    /// Constant impedance: S ∝ V² (OpenDSS model 2).
    Impedance,
    /// Constant current magnitude: S ∝ V (OpenDSS model 5).
    Current,
    /// Constant power (OpenDSS model 1).
    Power,
}

impl LoadModel {
    /// The exponent m of the load's impedance: `Z(V) = Z0·(V/V0)^m` (0, 1, 2).
    pub fn impedance_exponent(self) -> i32 {
        match self {
            LoadModel::Impedance => 0,
            LoadModel::Current => 1,
            LoadModel::Power => 2,
        }
    }

    /// The name used in files and exports (`impedance`, `current`, `power`).
    pub fn as_str(self) -> &'static str {
        match self {
            LoadModel::Impedance => "impedance",
            LoadModel::Current => "current",
            LoadModel::Power => "power",
        }
    }
}

/// A balanced load from a bus to ground. Either a series RL branch (`r_ohm`, `l_h`: the 4-DG
/// microgrid's form) or a rated power at the bus's nominal voltage (`p_w`, `q_var`, `model`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadParams {
    /// Free-form label (e.g. `"load1"`).
    pub name: String,
    /// The bus the load hangs from.
    pub bus: BusRef,
    /// Series resistance [Ω] (RL form).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub r_ohm: Option<f64>,
    /// Series inductance [H] (RL form).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub l_h: Option<f64>,
    /// Three-phase active power at 1 pu [W] (rated form).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p_w: Option<f64>,
    /// Three-phase reactive power at 1 pu [var], > 0 (lagging; rated form).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q_var: Option<f64>,
    /// How the power follows the voltage (rated form).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<LoadModel>,
}

/// A load's electrical description once validated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LoadKind {
    /// A constant series RL branch: R [Ω], L [H].
    Rl {
        /// Resistance [Ω].
        r_ohm: f64,
        /// Inductance [H].
        l_h: f64,
    },
    /// A rated load: three-phase P [W], Q [var] at 1 pu, and its voltage dependence.
    Rated {
        /// Three-phase active power at 1 pu [W].
        p_w: f64,
        /// Three-phase reactive power at 1 pu [var].
        q_var: f64,
        /// The voltage dependence.
        model: LoadModel,
    },
}

impl LoadParams {
    /// Which form the load is written in; `None` if it mixes or lacks the keys of both.
    pub fn kind(&self) -> Option<LoadKind> {
        match (self.r_ohm, self.l_h, self.p_w, self.q_var, self.model) {
            (Some(r_ohm), Some(l_h), None, None, None) => Some(LoadKind::Rl { r_ohm, l_h }),
            (None, None, Some(p_w), Some(q_var), Some(model)) => {
                Some(LoadKind::Rated { p_w, q_var, model })
            }
            _ => None,
        }
    }
}

/// The per-phase impedance `(R0 [Ω], X0 [Ω])` of a three-phase load `p_w + j·q_var` at the
/// line-to-line voltage `kv` [kV]: `Z0 = V_LL² / S*`.
pub fn rated_impedance(kv: f64, p_w: f64, q_var: f64) -> (f64, f64) {
    let v2 = (kv * 1.0e3).powi(2);
    let s2 = p_w * p_w + q_var * q_var;
    (v2 * p_w / s2, v2 * q_var / s2)
}

/// A balanced, wye-connected shunt capacitor bank behind a series (detuning) reactor, from a
/// bus to ground: `L di/dt = v − v_c − R i − jω L i`, `C dv_c/dt = i − jω C v_c`
/// (docs/plant.md, "Capacitors": why the reactor, and how it is exported to OpenDSS).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CapacitorParams {
    /// Free-form label (e.g. `"C844"`).
    pub name: String,
    /// The bus the bank hangs from.
    pub bus: BusRef,
    /// The capacitors' three-phase rating at the bus's nominal voltage [kvar] (OpenDSS's
    /// `kvar`: the reactor is not counted).
    pub kvar: f64,
    /// The series reactor's reactance [% of the capacitors' reactance] at the nominal frequency.
    pub reactor_pct: f64,
}

impl CapacitorParams {
    /// `(C [F], L [H])` per phase at the bus's line-to-line voltage `kv` [kV] and nominal
    /// angular frequency `omega_b`.
    pub fn per_phase(&self, kv: f64, omega_b: f64) -> (f64, f64) {
        let x_c = (kv * 1.0e3).powi(2) / (self.kvar * 1.0e3);
        (
            1.0 / (omega_b * x_c),
            self.reactor_pct / 100.0 * x_c / omega_b,
        )
    }
}
