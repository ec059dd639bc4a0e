//! `network.json`: the plant's network as a lab would enter it in its own tool — buses with
//! their nominal voltages, lines and transformers, loads, capacitor banks and the DGs with
//! their coupling inductors and droop gains.
//!
//! Everything here is per phase of a balanced three-phase network, in the units a
//! distribution-feeder tool uses: ohms, line-to-line kV, three-phase W and var. Reactances are
//! taken at the plant's nominal frequency (`f_nominal_hz`): x = ω_b·L. A load written in the
//! plant's RL form (`r_ohm`, `l_h`) is exported as a constant-impedance load with its P and Q
//! at 1 pu: S = V_LL² / conj(Z), Z = R + jω_b·L.

use plant_model::params::{LoadKind, LoadModel};
use plant_model::PlantParams;
use serde::{Deserialize, Serialize};

/// Why the plant cannot be exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// A bus without a nominal voltage: per-unit values and the OpenDSS script need one.
    #[error(
        "bus \"{bus}\" has no nominal voltage: `resync plant` needs the plant's [[bus]] table \
         (name and kv of every bus) to give per-unit voltages and an OpenDSS network"
    )]
    NoBusKv {
        /// The bus's name (its number when it has none).
        bus: String,
    },
    /// Two names that OpenDSS cannot tell apart, or one it cannot read.
    #[error("{what} \"{name}\": {reason}")]
    Name {
        /// What the name names (`bus`, `line`, …).
        what: &'static str,
        /// The name.
        name: String,
        /// Why it cannot be used.
        reason: String,
    },
}

/// One bus.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bus {
    /// The bus's name (`PlantParams::bus_name`).
    pub name: String,
    /// Nominal line-to-line voltage [kV].
    pub kv: f64,
}

/// A series RL line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Line {
    /// The line's name.
    pub name: String,
    /// Bus the positive current leaves.
    pub from: String,
    /// Bus the positive current enters.
    pub to: String,
    /// Series resistance per phase [Ω].
    pub r_ohm: f64,
    /// Series reactance per phase at `f_nominal_hz` [Ω].
    pub x_ohm: f64,
    /// Series inductance per phase [H].
    pub l_h: f64,
}

/// A two-winding transformer or a fixed-ratio regulator, as the plant describes it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Transformer {
    /// The transformer's name.
    pub name: String,
    /// The winding-1 bus.
    pub from: String,
    /// The winding-2 bus.
    pub to: String,
    /// Winding-1 rated line-to-line voltage [kV].
    pub kv_from: f64,
    /// Winding-2 rated line-to-line voltage [kV].
    pub kv_to: f64,
    /// Rating [kVA].
    pub kva: f64,
    /// Total winding resistance [% on `kva` and `kv_to`].
    pub r_pct: f64,
    /// Leakage reactance at `f_nominal_hz` [% on `kva` and `kv_to`].
    pub x_pct: f64,
    /// Winding-2 tap [pu of `kv_to`].
    pub tap: f64,
    /// The leakage resistance referred to winding 2 [Ω] (`r_pct` of kv_to²/kva).
    pub r_ohm: f64,
    /// The leakage reactance referred to winding 2 at `f_nominal_hz` [Ω].
    pub x_ohm: f64,
}

/// A load to ground.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Load {
    /// The load's name.
    pub name: String,
    /// Its bus.
    pub bus: String,
    /// Three-phase active power at 1 pu [W].
    pub p_w: f64,
    /// Three-phase reactive power at 1 pu (and, for an impedance, at `f_nominal_hz`) [var].
    pub q_var: f64,
    /// `impedance`, `current` or `power` (OpenDSS's model 2, 5, 1).
    pub model: String,
    /// The per-phase impedance at 1 pu [Ω]: V_LL²/conj(S), the reactance at `f_nominal_hz`.
    pub r_ohm: f64,
    /// See `r_ohm`.
    pub x_ohm: f64,
}

/// A shunt capacitor bank behind its series reactor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Capacitor {
    /// The bank's name.
    pub name: String,
    /// Its bus.
    pub bus: String,
    /// The bus's nominal voltage, the bank's rated voltage [kV].
    pub kv: f64,
    /// Three-phase rating of the capacitors at `kv` [kvar] (the reactor not counted).
    pub kvar: f64,
    /// The reactor's reactance [% of the capacitors' reactance].
    pub reactor_pct: f64,
    /// The reactor's reactance per phase at `f_nominal_hz` [Ω].
    pub reactor_x_ohm: f64,
}

/// A DG's coupling inductor, from its terminal (filter capacitor) to its bus.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Coupling {
    /// Resistance [Ω].
    pub r_ohm: f64,
    /// Reactance at `f_nominal_hz` [Ω].
    pub x_ohm: f64,
    /// Inductance [H].
    pub l_h: f64,
}

/// The inverter's LC filter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Filter {
    /// L_f [H].
    pub lf_h: f64,
    /// r_Lf [Ω].
    pub rlf_ohm: f64,
    /// C_f [F].
    pub cf_f: f64,
}

/// The inverter's inner loops (Pogaku 2007).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Control {
    /// Power-filter cut-off ω_c [rad/s].
    pub omega_c_rad_s: f64,
    /// Current feed-forward F.
    pub f_ff: f64,
    /// K_pv [A/V].
    pub kpv: f64,
    /// K_iv [A/(V·s)].
    pub kiv: f64,
    /// K_pc [V/A].
    pub kpc: f64,
    /// K_ic [V/(A·s)].
    pub kic: f64,
}

/// One DG.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Dg {
    /// The DG's name (`DG1`).
    pub name: String,
    /// The bus its coupling inductor ends at.
    pub bus: String,
    /// The name given to its terminal (filter-capacitor) bus in `network.dss` and
    /// `single-line.png` (`dg1_t`).
    pub terminal: String,
    /// Nominal voltage of the terminal, that of `bus` [kV].
    pub kv: f64,
    /// The coupling inductor.
    pub coupling: Coupling,
    /// P–ω droop gain m_P [rad/(s·W)] (on the model's P = v·i, 2/3 of the three-phase power).
    pub m_p: f64,
    /// Q–v droop gain n_Q [V/var] (likewise on the model's Q).
    pub n_q: f64,
    /// Nominal frequency setpoint [Hz].
    pub f_n0_hz: f64,
    /// Nominal voltage setpoint [V, d-axis peak phase].
    pub v_n0_v: f64,
    /// The LC filter.
    pub filter: Filter,
    /// The inner loops.
    pub control: Control,
}

/// The whole of `network.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Network {
    /// The scenario's name.
    pub scenario: String,
    /// The frequency the reactances are given at [Hz].
    pub f_nominal_hz: f64,
    /// Buses in the plant's order.
    pub buses: Vec<Bus>,
    /// Lines.
    pub lines: Vec<Line>,
    /// Transformers and regulators.
    pub transformers: Vec<Transformer>,
    /// Loads.
    pub loads: Vec<Load>,
    /// Capacitor banks.
    pub capacitors: Vec<Capacitor>,
    /// DGs in the plant's order (DG1 is the common frame's reference).
    pub dgs: Vec<Dg>,
    /// Below this voltage [pu] current and power loads become constant impedance.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load_vmin_pu: Option<f64>,
    /// Above this voltage [pu] they become constant impedance.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load_vmax_pu: Option<f64>,
}

/// The terminal bus name of DG `name`: lower case (OpenDSS's bus names are), `_t` appended.
pub fn terminal_name(name: &str) -> String {
    format!("{}_t", name.to_lowercase())
}

impl Network {
    /// `"30 buses, 22 lines, 7 transformers, 29 loads, 2 capacitors, 4 DGs"`: what the command
    /// prints and the diagram's title says.
    pub fn element_counts(&self) -> String {
        format!(
            "{} buses, {} lines, {} transformers, {} loads, {} capacitors, {} DGs",
            self.buses.len(),
            self.lines.len(),
            self.transformers.len(),
            self.loads.len(),
            self.capacitors.len(),
            self.dgs.len()
        )
    }

    /// The network of `p`. Every bus needs its nominal voltage ([`ExportError::NoBusKv`]);
    /// a DG's terminal name must not be a bus's.
    pub fn from_params(scenario: &str, p: &PlantParams) -> Result<Network, ExportError> {
        let omega_b = p.omega_b();
        let buses = (0..p.bus_count())
            .map(|i| {
                p.bus_nominal_kv(i)
                    .map(|kv| Bus {
                        name: p.bus_name(i),
                        kv,
                    })
                    .ok_or_else(|| ExportError::NoBusKv { bus: p.bus_name(i) })
            })
            .collect::<Result<Vec<_>, _>>()?;
        // Validated plants resolve every reference.
        let idx = |r| p.bus_index(r).expect("a validated plant");
        let name = |r| buses[idx(r)].name.clone();
        let kv = |r| buses[idx(r)].kv;
        let lines = p
            .line
            .iter()
            .map(|l| Line {
                name: l.name.clone(),
                from: name(&l.from_bus),
                to: name(&l.to_bus),
                r_ohm: l.r_ohm,
                x_ohm: omega_b * l.l_h,
                l_h: l.l_h,
            })
            .collect();
        let transformers = p
            .transformer
            .iter()
            .map(|t| {
                let (r_ohm, l_h) = t.series_rl(omega_b);
                Transformer {
                    name: t.name.clone(),
                    from: name(&t.from_bus),
                    to: name(&t.to_bus),
                    kv_from: t.kv_from,
                    kv_to: t.kv_to,
                    kva: t.kva,
                    r_pct: t.r_pct,
                    x_pct: t.x_pct,
                    tap: t.tap,
                    r_ohm,
                    x_ohm: omega_b * l_h,
                }
            })
            .collect();
        let loads = p
            .load
            .iter()
            .map(|l| {
                let v_ll = kv(&l.bus) * 1e3;
                let (p_w, q_var, model, r_ohm, x_ohm) = match l.kind().expect("a validated plant") {
                    LoadKind::Rl { r_ohm, l_h } => {
                        let x = omega_b * l_h;
                        let z2 = r_ohm * r_ohm + x * x;
                        // S = V²/conj(Z) = V²·Z/|Z|².
                        let (p_w, q_var) = (v_ll * v_ll * r_ohm / z2, v_ll * v_ll * x / z2);
                        (p_w, q_var, LoadModel::Impedance, r_ohm, x)
                    }
                    LoadKind::Rated { p_w, q_var, model } => {
                        let (r, x) = plant_model::params::rated_impedance(kv(&l.bus), p_w, q_var);
                        (p_w, q_var, model, r, x)
                    }
                };
                Load {
                    name: l.name.clone(),
                    bus: name(&l.bus),
                    p_w,
                    q_var,
                    model: model.as_str().to_string(),
                    r_ohm,
                    x_ohm,
                }
            })
            .collect();
        let capacitors = p
            .capacitor
            .iter()
            .map(|c| {
                let kv = kv(&c.bus);
                let (_, l_h) = c.per_phase(kv, omega_b);
                Capacitor {
                    name: c.name.clone(),
                    bus: name(&c.bus),
                    kv,
                    kvar: c.kvar,
                    reactor_pct: c.reactor_pct,
                    reactor_x_ohm: omega_b * l_h,
                }
            })
            .collect();
        let dgs =
            p.dg.iter()
                .map(|d| {
                    let terminal = terminal_name(&d.name);
                    if buses.iter().any(|b| b.name.eq_ignore_ascii_case(&terminal)) {
                        return Err(ExportError::Name {
                            what: "dg",
                            name: d.name.clone(),
                            reason: format!("its terminal bus `{terminal}` is the name of a bus"),
                        });
                    }
                    Ok(Dg {
                        name: d.name.clone(),
                        bus: name(&d.bus),
                        terminal,
                        kv: kv(&d.bus),
                        coupling: Coupling {
                            r_ohm: d.rlc_ohm,
                            x_ohm: omega_b * d.lc_h,
                            l_h: d.lc_h,
                        },
                        m_p: d.m_p,
                        n_q: d.n_q,
                        f_n0_hz: d.f_n0_hz,
                        v_n0_v: d.v_n0_v,
                        filter: Filter {
                            lf_h: d.lf_h,
                            rlf_ohm: d.rlf_ohm,
                            cf_f: d.cf_f,
                        },
                        control: Control {
                            omega_c_rad_s: d.omega_c_rad_s,
                            f_ff: d.f_ff,
                            kpv: d.kpv,
                            kiv: d.kiv,
                            kpc: d.kpc,
                            kic: d.kic,
                        },
                    })
                })
                .collect::<Result<Vec<_>, _>>()?;
        Ok(Network {
            scenario: scenario.to_string(),
            f_nominal_hz: p.f_nominal_hz,
            buses,
            lines,
            transformers,
            loads,
            capacitors,
            dgs,
            load_vmin_pu: p.load_vmin_pu,
            load_vmax_pu: p.load_vmax_pu,
        })
    }

    /// The nominal voltage [kV] of the bus named `name`.
    pub fn bus_kv(&self, name: &str) -> Option<f64> {
        self.buses.iter().find(|b| b.name == name).map(|b| b.kv)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_rl_load_is_an_impedance_with_its_power_at_1_pu() {
        let mut p = PlantParams::paper_4dg();
        if p.bus.is_empty() {
            p.bus = (1..=4)
                .map(|i| plant_model::params::BusParams {
                    name: i.to_string(),
                    kv: 0.416,
                })
                .collect();
        }
        let n = Network::from_params("paper", &p).unwrap();
        let l = &n.loads[0];
        assert_eq!(l.model, "impedance");
        // load1: 3 Ω + 2 Ω at 50 Hz → 2.4 Ω at 60 Hz.
        assert!((l.x_ohm - 2.4).abs() < 1e-12, "{}", l.x_ohm);
        let s = 416.0f64.powi(2) / (3.0f64.powi(2) + 2.4f64.powi(2));
        assert!((l.p_w - 3.0 * s).abs() < 1e-9 && (l.q_var - 2.4 * s).abs() < 1e-9);
        assert!((n.lines[0].x_ohm - 0.12).abs() < 1e-12, "0.1 Ω at 50 Hz");
        assert_eq!(n.dgs[2].terminal, "dg3_t");
    }

    #[test]
    fn a_bus_without_kv_is_refused_by_name() {
        let mut p = PlantParams::paper_4dg();
        p.bus.clear();
        p.n_bus = 4;
        let e = Network::from_params("paper", &p).unwrap_err().to_string();
        assert!(e.contains("bus \"1\" has no nominal voltage"), "{e}");
        assert!(e.contains("[[bus]]"), "{e}");
    }
}
