//! Plant parameters: the serde schema of `scenarios/paper-plant.toml` (and of the `[plant]` table
//! of a full scenario), its validation, and the built-in paper microgrid.
//!
//! Units are SI throughout and are part of every key name (`_h` henry, `_f` farad, `_ohm`,
//! `_s`, `_hz`, `_v`, `_rad_s`). Buses are numbered from 1, as in GridKit's `Examples/Microgrid`
//! and in Bidram et al.'s figure; array indices in error keys (`dg[2]`) count from 0.

use serde::{Deserialize, Serialize};

use crate::PlantError;

mod cells;
mod elements;

pub use cells::{replicate, Cells, TieLine, CELL_BASES};

pub use elements::{
    base_peak_phase_v, rated_impedance, BusParams, BusRef, CapacitorParams, LineParams, LoadKind,
    LoadModel, LoadParams, TransformerParams,
};

/// One inverter-based DG: droop + power filter, PI voltage and current loops, LC filter and
/// coupling inductor (Pogaku et al. 2007; Bidram et al., the paper's `bidram2014distributed`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DgParams {
    /// Free-form label used in logs and signal maps (e.g. `"DG1"`).
    pub name: String,
    /// The bus at which the coupling inductor ends.
    pub bus: BusRef,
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
    /// Number of buses (numbered 1..=n_bus); 0 or absent: as many as the `[[bus]]` table has.
    #[serde(default)]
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
    /// The buses by name, with their nominal voltages (optional for a network that names its
    /// buses by number; needed by rated loads, capacitors and per-unit exports).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub bus: Vec<BusParams>,
    /// RL lines between buses.
    pub line: Vec<LineParams>,
    /// Two-winding transformers and fixed-ratio regulators.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub transformer: Vec<TransformerParams>,
    /// Loads to ground.
    pub load: Vec<LoadParams>,
    /// Shunt capacitor banks.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub capacitor: Vec<CapacitorParams>,
    /// Time constant of the voltage magnitude that constant-current and constant-power loads
    /// follow [s] (docs/plant.md, "Loads"); required when there are such loads.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load_voltage_tau_s: Option<f64>,
    /// Below this voltage [pu] constant-current and constant-power loads become constant
    /// impedance (OpenDSS's `Vminpu`); required with such loads.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load_vmin_pu: Option<f64>,
    /// Above this voltage [pu] they become constant impedance (OpenDSS's `Vmaxpu`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load_vmax_pu: Option<f64>,
}

/// The scenario file of the paper's plant, as shipped in `scenarios/paper-plant.toml`.
pub const PAPER_PLANT_TOML: &str = include_str!("../../../scenarios/paper-plant.toml");

/// The paper's own plant, the IEEE 34-bus feeder with four inverters, as shipped in
/// `scenarios/ieee34-plant.toml` (docs/plant.md, "The IEEE 34-bus feeder").
pub const IEEE34_PLANT_TOML: &str = include_str!("../../../scenarios/ieee34-plant.toml");

/// Four copies of the paper's 4-DG cell joined by tie lines (16 DGs, [`Cells`]), as shipped in
/// `scenarios/mesh16-plant.toml` (docs/plant.md, "Meshes of cells").
pub const MESH16_PLANT_TOML: &str = include_str!("../../../scenarios/mesh16-plant.toml");

/// Sixteen copies of the paper's 4-DG cell joined by tie lines (64 DGs), as shipped in
/// `scenarios/mesh64-plant.toml`.
pub const MESH64_PLANT_TOML: &str = include_str!("../../../scenarios/mesh64-plant.toml");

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

    /// The IEEE 34-bus feeder with four inverters: the embedded [`IEEE34_PLANT_TOML`], parsed.
    pub fn ieee34() -> Self {
        Self::from_toml_str(IEEE34_PLANT_TOML).expect("the embedded IEEE 34 plant is valid")
    }

    /// Parse and validate. Unknown keys are rejected (a typo is an error, not a default). A
    /// file holding a `[cells]` table is expanded first ([`Cells`]).
    pub fn from_toml_str(s: &str) -> Result<Self, PlantError> {
        let p: PlantParams = match Cells::parse(s)? {
            Some(cells) => cells.expand()?,
            None => toml::from_str(s).map_err(|e| PlantError::Toml(e.to_string()))?,
        };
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
    /// Besides ranges this checks the topology: every bus reference names a bus, no self-loops,
    /// a connected network (one common frame), and every element that needs a nominal voltage
    /// (rated loads, capacitors, transformers' windings) on a bus that has one, matching.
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
        self.validate_buses()?;
        if self.dg.is_empty() {
            return Err(invalid("dg", "at least one DG is required"));
        }
        for (i, d) in self.dg.iter().enumerate() {
            let k = |f: &str| format!("dg[{i}].{f}");
            self.resolve(&k("bus"), &d.bus)?;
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
            let from = self.resolve(&k("from_bus"), &l.from_bus)?;
            if self.resolve(&k("to_bus"), &l.to_bus)? == from {
                return Err(invalid(k("to_bus"), "a line must join two different buses"));
            }
            non_negative(&k("r_ohm"), l.r_ohm)?;
            positive(&k("l_h"), l.l_h)?;
        }
        for (i, t) in self.transformer.iter().enumerate() {
            let k = |f: &str| format!("transformer[{i}].{f}");
            let from = self.resolve(&k("from_bus"), &t.from_bus)?;
            let to = self.resolve(&k("to_bus"), &t.to_bus)?;
            if to == from {
                return Err(invalid(
                    k("to_bus"),
                    "a transformer must join two different buses",
                ));
            }
            positive(&k("kv_from"), t.kv_from)?;
            positive(&k("kv_to"), t.kv_to)?;
            self.matches_bus_kv(&k("kv_from"), from, t.kv_from)?;
            self.matches_bus_kv(&k("kv_to"), to, t.kv_to)?;
            positive(&k("kva"), t.kva)?;
            non_negative(&k("r_pct"), t.r_pct)?;
            positive(&k("x_pct"), t.x_pct)?;
            positive(&k("tap"), t.tap)?;
            if !(0.8..=1.2).contains(&t.tap) {
                return Err(invalid(
                    k("tap"),
                    format!("{} is outside 0.8–1.2 pu", t.tap),
                ));
            }
        }
        let mut rated = false;
        for (i, l) in self.load.iter().enumerate() {
            let k = |f: &str| format!("load[{i}].{f}");
            let bus = self.resolve(&k("bus"), &l.bus)?;
            match l.kind() {
                Some(LoadKind::Rl { r_ohm, l_h }) => {
                    non_negative(&k("r_ohm"), r_ohm)?;
                    positive(&k("l_h"), l_h)?;
                }
                Some(LoadKind::Rated { p_w, q_var, .. }) => {
                    non_negative(&k("p_w"), p_w)?;
                    positive(&k("q_var"), q_var)?;
                    self.bus_kv(&k("bus"), bus)?;
                    rated |= l.model != Some(LoadModel::Impedance);
                }
                None => {
                    return Err(invalid(
                        format!("load[{i}]"),
                        "give either r_ohm and l_h, or p_w, q_var and model",
                    ))
                }
            }
        }
        if rated {
            positive(
                "load_voltage_tau_s",
                self.load_voltage_tau_s.unwrap_or(f64::NAN),
            )?;
            let lo = self.load_vmin_pu.unwrap_or(f64::NAN);
            let hi = self.load_vmax_pu.unwrap_or(f64::NAN);
            positive("load_vmin_pu", lo)?;
            if !(hi.is_finite() && hi > lo) {
                return Err(invalid("load_vmax_pu", "must be finite and > load_vmin_pu"));
            }
        }
        for (i, c) in self.capacitor.iter().enumerate() {
            let k = |f: &str| format!("capacitor[{i}].{f}");
            let bus = self.resolve(&k("bus"), &c.bus)?;
            self.bus_kv(&k("bus"), bus)?;
            positive(&k("kvar"), c.kvar)?;
            positive(&k("reactor_pct"), c.reactor_pct)?;
        }
        self.validate_connected()
    }

    /// Number of buses: `n_bus`, or the `[[bus]]` table's length.
    pub fn bus_count(&self) -> usize {
        if self.n_bus == 0 {
            self.bus.len()
        } else {
            self.n_bus
        }
    }

    /// The 0-based index of a bus reference, if it names a bus.
    pub fn bus_index(&self, r: &BusRef) -> Option<usize> {
        match r {
            BusRef::Number(n) if (1..=self.bus_count()).contains(n) => Some(n - 1),
            BusRef::Number(_) => None,
            BusRef::Name(name) => self.bus.iter().position(|b| &b.name == name),
        }
    }

    /// The name of bus `index` (0-based): its `[[bus]]` name, or its number.
    pub fn bus_name(&self, index: usize) -> String {
        self.bus
            .get(index)
            .map(|b| b.name.clone())
            .unwrap_or_else(|| (index + 1).to_string())
    }

    /// The nominal line-to-line voltage [kV] of bus `index`, if the plant has a `[[bus]]` table.
    pub fn bus_nominal_kv(&self, index: usize) -> Option<f64> {
        self.bus.get(index).map(|b| b.kv)
    }

    fn resolve(&self, key: &str, r: &BusRef) -> Result<usize, PlantError> {
        self.bus_index(r).ok_or_else(|| match r {
            BusRef::Number(n) => {
                invalid(key, format!("bus {n} is outside 1..={}", self.bus_count()))
            }
            BusRef::Name(name) => invalid(key, format!("no bus named \"{name}\" in [[bus]]")),
        })
    }

    fn bus_kv(&self, key: &str, bus: usize) -> Result<f64, PlantError> {
        self.bus_nominal_kv(bus).ok_or_else(|| {
            invalid(
                key,
                "needs the bus's nominal voltage: give the plant a [[bus]] table",
            )
        })
    }

    fn matches_bus_kv(&self, key: &str, bus: usize, kv: f64) -> Result<(), PlantError> {
        match self.bus_nominal_kv(bus) {
            Some(b) if ((b - kv) / b).abs() > 1e-6 => Err(invalid(
                key,
                format!("{kv} kV, but bus \"{}\" is {b} kV", self.bus_name(bus)),
            )),
            _ => Ok(()),
        }
    }

    fn validate_buses(&self) -> Result<(), PlantError> {
        if self.bus_count() == 0 {
            return Err(invalid("n_bus", "must be >= 1 (or give a [[bus]] table)"));
        }
        if !self.bus.is_empty() && self.bus.len() != self.bus_count() {
            return Err(invalid(
                "n_bus",
                format!(
                    "{} but the [[bus]] table has {}",
                    self.n_bus,
                    self.bus.len()
                ),
            ));
        }
        for (i, b) in self.bus.iter().enumerate() {
            if b.name.is_empty() {
                return Err(invalid(format!("bus[{i}].name"), "must not be empty"));
            }
            if self.bus[..i].iter().any(|o| o.name == b.name) {
                return Err(invalid(
                    format!("bus[{i}].name"),
                    format!("\"{}\" is named twice", b.name),
                ));
            }
            positive(&format!("bus[{i}].kv"), b.kv)?;
        }
        Ok(())
    }

    /// Connectivity (union-find over lines and transformers): one island, one common frame. A
    /// connected network with at least one DG has a non-singular bus matrix.
    fn validate_connected(&self) -> Result<(), PlantError> {
        let n = self.bus_count();
        let mut parent: Vec<usize> = (0..n).collect();
        fn find(p: &mut [usize], mut x: usize) -> usize {
            while p[x] != x {
                p[x] = p[p[x]];
                x = p[x];
            }
            x
        }
        let index = |r: &BusRef| self.bus_index(r).expect("resolved above");
        let pairs = self
            .line
            .iter()
            .map(|l| (index(&l.from_bus), index(&l.to_bus)))
            .chain(
                self.transformer
                    .iter()
                    .map(|t| (index(&t.from_bus), index(&t.to_bus))),
            );
        for (a, b) in pairs {
            let (a, b) = (find(&mut parent, a), find(&mut parent, b));
            parent[a] = b;
        }
        let root = find(&mut parent, 0);
        for b in 0..n {
            if find(&mut parent, b) != root {
                return Err(invalid(
                    "line",
                    format!(
                        "bus {} is not connected to bus {} by lines or transformers",
                        self.bus_name(b),
                        self.bus_name(0)
                    ),
                ));
            }
        }
        Ok(())
    }
}
