//! `steady.json`: the plant's steady state under primary control alone (secondary control off:
//! every rate zero) — bus voltages, each DG's output at its terminal, the common frequency.
//!
//! `Plant::new` settles `settle_s` with zero rates; the state is then advanced further, with
//! zero rates still, in [`CHUNK_S`] pieces until no bus or terminal voltage moves by more than
//! [`TOL_PU`] over a piece and the frequency by no more than [`TOL_PU`]·f_nominal, for at most
//! [`MAX_EXTRA_S`] of plant time (a plant that keeps moving is an error, not an export).
//!
//! The dq values of the common frame (DG1's, rotating at ω_com) read as phasors: every branch
//! obeys L di/dt = v − R i − jω_com L i, so in steady state V = (R + jω_com L)·I. A voltage's
//! per-unit magnitude is |v| over the peak phase voltage of its bus's kv, its angle
//! atan2(v_q, v_d). A DG's three-phase output at its terminal is P + jQ = 3/2·v·conj(i)
//! (amplitude-invariant Park; the model's own P, Q are v·i without the 3/2).

use super::network::Network;
use plant_model::params::base_peak_phase_v;
use plant_model::{DgMeasurement, Plant, PlantError, PlantParams};
use serde::ser::SerializeMap;
use serde::Serialize;

/// Plant time of one settling piece [s].
pub const CHUNK_S: f64 = 0.1;
/// Largest change of any voltage over a piece that counts as settled [pu].
pub const TOL_PU: f64 = 1e-9;
/// Longest time the state is advanced beyond `settle_s` [s].
pub const MAX_EXTRA_S: f64 = 60.0;

/// Why no steady state could be had.
#[derive(Debug, thiserror::Error)]
pub enum SteadyError {
    /// The plant refused its parameters or blew up.
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    /// The state still moved after [`MAX_EXTRA_S`].
    #[error(
        "the plant did not settle with secondary control off: after {settle_s} s + {extra_s} s a \
         voltage still moves by {moved_pu:.3e} pu (frequency by {moved_hz:.3e} Hz) per {CHUNK_S} s, \
         more than the {TOL_PU:e} pu that counts as steady"
    )]
    NotSettled {
        /// The plant's own settle time [s].
        settle_s: f64,
        /// Time advanced beyond it [s].
        extra_s: f64,
        /// The last piece's largest voltage change [pu].
        moved_pu: f64,
        /// The last piece's frequency change [Hz].
        moved_hz: f64,
    },
}

/// A list of named values, serialised as a JSON object in its own order.
#[derive(Clone, Debug, PartialEq)]
pub struct Named<T>(pub Vec<(String, T)>);

impl<T> Named<T> {
    /// The value named `name`.
    pub fn get(&self, name: &str) -> Option<&T> {
        self.0.iter().find(|(n, _)| n == name).map(|(_, v)| v)
    }
}

impl<T: Serialize> Serialize for Named<T> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

/// One bus voltage.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct BusState {
    /// |V| over the bus's nominal voltage [pu].
    pub v_pu: f64,
    /// Phase angle in the common frame [°].
    pub angle_deg: f64,
}

/// One DG's output at its terminal (filter capacitor).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DgState {
    /// Three-phase active power into the coupling inductor [W].
    pub p_w: f64,
    /// Three-phase reactive power [var].
    pub q_var: f64,
    /// Terminal |V| over the bus's nominal voltage [pu].
    pub v_pu: f64,
    /// Terminal voltage angle in the common frame [°].
    pub angle_deg: f64,
    /// The DG's frequency [Hz].
    pub f_hz: f64,
    /// The droop's v_od, the terminal voltage in the DG's own frame [V, peak phase].
    pub v_od_v: f64,
}

/// Where the DGs' active power goes, three-phase [W] (the plant's `power_balance`, × 3/2).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Power {
    /// Σ of the DGs' outputs at their terminals.
    pub dg_w: f64,
    /// What the loads draw.
    pub load_w: f64,
    /// Lost in lines, transformers and capacitor reactors.
    pub series_w: f64,
    /// Lost in the DGs' coupling inductors.
    pub coupling_w: f64,
}

/// The whole of `steady.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Steady {
    /// The scenario's name.
    pub scenario: String,
    /// The common (DG1's) frequency [Hz].
    pub f_hz: f64,
    /// Plant time advanced beyond `settle_s` until steady [s].
    pub extra_settle_s: f64,
    /// The last piece's largest voltage change [pu].
    pub residual_pu: f64,
    /// Every bus, in the plant's order.
    pub buses: Named<BusState>,
    /// Every DG, in the plant's order.
    pub dgs: Named<DgState>,
    /// The active-power balance.
    pub power: Power,
}

/// The voltages a settling piece compares, in pu (d, q), and the frequency.
struct Snapshot {
    v: Vec<[f64; 2]>,
    f_hz: f64,
}

fn snapshot(plant: &Plant, bases: &[f64], dg_bases: &[f64], m: &mut [DgMeasurement]) -> Snapshot {
    let mut v = vec![[0.0; 2]; bases.len()];
    plant.bus_voltages(&mut v);
    for (x, b) in v.iter_mut().zip(bases) {
        *x = [x[0] / b, x[1] / b];
    }
    for (i, b) in dg_bases.iter().enumerate() {
        let (t, _) = plant.dg_terminal(i);
        v.push([t[0] / b, t[1] / b]);
    }
    plant.measure(m);
    Snapshot { v, f_hz: m[0].f_hz }
}

fn angle_deg(v: [f64; 2]) -> f64 {
    v[1].atan2(v[0]).to_degrees()
}

/// Settles the plant of `p` (exported as `net`) and reads its steady state.
pub fn settle(p: &PlantParams, net: &Network) -> Result<Steady, SteadyError> {
    let mut plant = Plant::new(p)?;
    let n = plant.n_dg();
    plant.try_set_rates(&vec![0.0; n], &vec![0.0; n])?;
    let bases: Vec<f64> = net.buses.iter().map(|b| base_peak_phase_v(b.kv)).collect();
    let dg_bases: Vec<f64> = net.dgs.iter().map(|d| base_peak_phase_v(d.kv)).collect();
    let mut m = vec![DgMeasurement::default(); n];
    let h = plant.step_size();
    let dt = (CHUNK_S / h).round().max(1.0) * h;
    let mut prev = snapshot(&plant, &bases, &dg_bases, &mut m);
    let mut extra = 0.0;
    let moved_pu = loop {
        plant.advance(dt)?;
        extra += dt;
        let now = snapshot(&plant, &bases, &dg_bases, &mut m);
        let moved_pu = prev
            .v
            .iter()
            .zip(&now.v)
            .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
            .fold(0.0f64, f64::max);
        let moved_hz = (now.f_hz - prev.f_hz).abs();
        prev = now;
        if moved_pu <= TOL_PU && moved_hz <= TOL_PU * p.f_nominal_hz {
            break moved_pu;
        }
        if extra >= MAX_EXTRA_S {
            return Err(SteadyError::NotSettled {
                settle_s: p.settle_s,
                extra_s: extra,
                moved_pu,
                moved_hz,
            });
        }
    };
    let mut v = vec![[0.0; 2]; bases.len()];
    plant.bus_voltages(&mut v);
    let buses = net
        .buses
        .iter()
        .zip(v.iter().zip(&bases))
        .map(|(b, (v, base))| {
            let state = BusState {
                v_pu: v[0].hypot(v[1]) / base,
                angle_deg: angle_deg(*v),
            };
            (b.name.clone(), state)
        })
        .collect();
    plant.measure(&mut m);
    let dgs = net
        .dgs
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let (v, c) = plant.dg_terminal(i);
            // P + jQ = 3/2·v·conj(i).
            let p_w = 1.5 * (v[0] * c[0] + v[1] * c[1]);
            let q_var = 1.5 * (v[1] * c[0] - v[0] * c[1]);
            let state = DgState {
                p_w,
                q_var,
                v_pu: v[0].hypot(v[1]) / dg_bases[i],
                angle_deg: angle_deg(v),
                f_hz: m[i].f_hz,
                v_od_v: m[i].v_od,
            };
            (d.name.clone(), state)
        })
        .collect();
    let pb = plant.power_balance();
    Ok(Steady {
        scenario: net.scenario.clone(),
        f_hz: m[0].f_hz,
        extra_settle_s: extra,
        residual_pu: moved_pu,
        buses: Named(buses),
        dgs: Named(dgs),
        power: Power {
            dg_w: 1.5 * pb.p_dg,
            load_w: 1.5 * pb.p_load,
            series_w: 1.5 * pb.p_line,
            coupling_w: 1.5 * pb.p_coupling,
        },
    })
}
