//! The plant: N DGs (`dg.rs`) + lines, loads and algebraic buses (`network.rs`), integrated by
//! fixed-step RK4 (`solver.rs`), with the secondary-control interface of paper eqs 3–4.

use std::cell::RefCell;
use std::f64::consts::PI;

use serde::Serialize;

use crate::dg::{self, Dg, BLOCK};
use crate::network::Network;
use crate::params::PlantParams;
use crate::solver::{Rk4, System};
use crate::PlantError;

/// What the plant reports per DG (all in SI; angles in rad).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct DgMeasurement {
    /// DG frequency ω_i = ω_n,i − m_P,i·P_i [rad/s] (paper eq 1).
    pub omega: f64,
    /// ω_i / 2π [Hz].
    pub f_hz: f64,
    /// Capacitor (terminal) voltage in the DG's frame [V, peak phase]; the droop sets v_od* (eq 2).
    pub v_od: f64,
    /// Capacitor voltage, q axis, in the DG's frame [V] (the droop's v_oq* = 0).
    pub v_oq: f64,
    /// Low-pass filtered active power P_i [W] (the droop's P).
    pub p: f64,
    /// Low-pass filtered reactive power Q_i [var].
    pub q: f64,
    /// Frequency setpoint ω_n,i [rad/s] (integrated from ū_f, band-limited).
    pub omega_n: f64,
    /// Voltage setpoint V_n,i [V] (integrated from ū_v, band-limited).
    pub v_n: f64,
}

/// Where the DGs' active power goes (instantaneous, W). In steady state
/// `p_dg = p_load + p_line + p_coupling`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PowerBalance {
    /// Σ (v_od·i_od + v_oq·i_oq) over DGs (unfiltered).
    pub p_dg: f64,
    /// Σ R·|i|² over loads.
    pub p_load: f64,
    /// Σ R·|i|² over lines.
    pub p_line: f64,
    /// Σ r_Lc·|i_o|² over the DGs' coupling inductors.
    pub p_coupling: f64,
}

#[derive(Debug)]
struct Scratch {
    /// Per DG: (sin δ, cos δ).
    sc: Vec<(f64, f64)>,
    /// Per DG: ω_i.
    omega: Vec<f64>,
    rhs: Vec<f64>,
    inj: Vec<f64>,
    v: Vec<f64>,
    /// The rated loads' series voltages `[e_d, e_q]` (see `Network::accumulate`).
    e: Vec<f64>,
}

/// The ODE right-hand side of the whole microgrid.
#[derive(Debug)]
struct Model {
    dgs: Vec<Dg>,
    net: Network,
    omega_n_lo: f64,
    omega_n_hi: f64,
    v_n_lo: f64,
    v_n_hi: f64,
    u_f: Vec<f64>,
    u_v: Vec<f64>,
    scratch: RefCell<Scratch>,
}

impl Model {
    fn n_dg(&self) -> usize {
        self.dgs.len()
    }

    fn n_states(&self) -> usize {
        self.dgs.len() * BLOCK + self.net.n_states()
    }

    /// Fills the scratch (ω_i, sin/cos δ, bus voltages) for state `y`; returns ω_com.
    /// O(DGs + branches + buses²), no allocation.
    fn network(&self, y: &[f64], s: &mut Scratch) -> f64 {
        let n = self.n_dg();
        let nb = n * BLOCK;
        for (i, d) in self.dgs.iter().enumerate() {
            let x = &y[i * BLOCK..(i + 1) * BLOCK];
            let wn = x[dg::OMEGA_N].clamp(self.omega_n_lo, self.omega_n_hi);
            s.omega[i] = wn - d.m_p * x[dg::P];
        }
        // Common frame: DG1's frequency (as in Pogaku 2007), δ_1 ≡ 0.
        let omega_com = s.omega[0];
        s.rhs.iter_mut().for_each(|v| *v = 0.0);
        s.inj.iter_mut().for_each(|v| *v = 0.0);
        for (i, d) in self.dgs.iter().enumerate() {
            let x = &y[i * BLOCK..(i + 1) * BLOCK];
            let (sn, cs) = x[dg::DELTA].sin_cos();
            s.sc[i] = (sn, cs);
            // Local → common frame: x_c = e^{jδ} x (Pogaku 2007, reference-frame transformation).
            let vd = cs * x[dg::VO_D] - sn * x[dg::VO_Q];
            let vq = sn * x[dg::VO_D] + cs * x[dg::VO_Q];
            let id = cs * x[dg::IO_D] - sn * x[dg::IO_Q];
            let iq = sn * x[dg::IO_D] + cs * x[dg::IO_Q];
            let b = d.bus;
            s.rhs[2 * b] += (vd - d.rlc * id) * d.inv_lc;
            s.rhs[2 * b + 1] += (vq - d.rlc * iq) * d.inv_lc;
            s.inj[2 * b] += id;
            s.inj[2 * b + 1] += iq;
        }
        self.net
            .accumulate(omega_com, &y[nb..], &mut s.rhs, &mut s.inj, &mut s.e);
        self.net.solve(omega_com, &mut s.rhs, &s.inj, &mut s.v);
        omega_com
    }
}

impl System for Model {
    /// O(states + buses²) per evaluation, no allocation.
    fn derivative(&self, _t: f64, y: &[f64], dy: &mut [f64]) {
        let mut guard = self.scratch.borrow_mut();
        let s = &mut *guard;
        let omega_com = self.network(y, s);
        let nb = self.n_dg() * BLOCK;
        for (i, d) in self.dgs.iter().enumerate() {
            let x = &y[i * BLOCK..(i + 1) * BLOCK];
            let dx = &mut dy[i * BLOCK..(i + 1) * BLOCK];
            let (sn, cs) = s.sc[i];
            // Common → local frame: e^{-jδ} v_bus.
            let (vbd_c, vbq_c) = (s.v[2 * d.bus], s.v[2 * d.bus + 1]);
            let vbd = cs * vbd_c + sn * vbq_c;
            let vbq = -sn * vbd_c + cs * vbq_c;
            let v_n = x[dg::V_N].clamp(self.v_n_lo, self.v_n_hi);
            d.derivative(
                x,
                v_n,
                s.omega[i],
                omega_com,
                vbd,
                vbq,
                self.u_f[i],
                self.u_v[i],
                dx,
            );
        }
        // The reference DG's angle is identically zero.
        dy[dg::DELTA] = 0.0;
        self.net
            .derivative(omega_com, &y[nb..], &s.v, &s.e, &mut dy[nb..]);
    }
}

/// The averaged microgrid, advanced in fixed RK4 steps of `step_size()`.
///
/// State vector: `BLOCK` = 15 values per DG (the 13 model states of `dg.rs`, then ω_n and V_n),
/// then the network's states in the common frame (`network::Network`: the branch currents —
/// lines, transformers, loads, capacitor banks — then the capacitor voltages and the rated loads'
/// filtered voltages).
#[derive(Debug)]
pub struct Plant {
    params: PlantParams,
    model: Model,
    solver: Rk4,
    y: Vec<f64>,
    h: f64,
    steps: u64,
    sat_events: u64,
    /// Per DG: [ω_n saturated, V_n saturated].
    sat_flags: Vec<[bool; 2]>,
    /// An input error from `set_rates`/`set_setpoints`, reported by the next `advance`.
    pending: Option<PlantError>,
    /// Set once a state went non-finite; every later `advance` returns it.
    poisoned: Option<PlantError>,
}

impl Plant {
    /// Validate `p`, allocate everything, flat-start (all currents and voltages zero, setpoints
    /// at their nominal values, rates zero), integrate for `settle_s`, then set t = 0: the plant
    /// starts at the steady state of primary control alone.
    pub fn new(p: &PlantParams) -> Result<Plant, PlantError> {
        p.validate()?;
        let omega_b = p.omega_b();
        let dgs: Vec<Dg> =
            p.dg.iter()
                .map(|d| Dg::new(d, p.bus_index(&d.bus).expect("validated"), omega_b))
                .collect();
        let net = Network::new(p)?;
        let n = dgs.len();
        let scratch = Scratch {
            sc: vec![(0.0, 1.0); n],
            omega: vec![0.0; n],
            rhs: vec![0.0; 2 * net.n_bus],
            inj: vec![0.0; 2 * net.n_bus],
            v: vec![0.0; 2 * net.n_bus],
            e: vec![0.0; 2 * net.n_rated()],
        };
        let model = Model {
            dgs,
            net,
            omega_n_lo: 2.0 * PI * p.f_n_min_hz,
            omega_n_hi: 2.0 * PI * p.f_n_max_hz,
            v_n_lo: p.v_n_min_v,
            v_n_hi: p.v_n_max_v,
            u_f: vec![0.0; n],
            u_v: vec![0.0; n],
            scratch: RefCell::new(scratch),
        };
        let n_states = model.n_states();
        let mut y = vec![0.0; n_states];
        for (i, d) in p.dg.iter().enumerate() {
            y[i * BLOCK + dg::OMEGA_N] = 2.0 * PI * d.f_n0_hz;
            y[i * BLOCK + dg::V_N] = d.v_n0_v;
        }
        model.net.initial_state(&mut y[n * BLOCK..]);
        let mut plant = Plant {
            params: p.clone(),
            model,
            solver: Rk4::new(n_states),
            y,
            h: p.step_s,
            steps: 0,
            sat_events: 0,
            sat_flags: vec![[false; 2]; n],
            pending: None,
            poisoned: None,
        };
        let settle = (p.settle_s / p.step_s).round() as u64;
        for _ in 0..settle {
            plant.step_once()?;
        }
        plant.steps = 0;
        plant.sat_events = 0;
        Ok(plant)
    }

    /// The parameters the plant was built from.
    pub fn params(&self) -> &PlantParams {
        &self.params
    }

    /// Number of DGs.
    pub fn n_dg(&self) -> usize {
        self.model.n_dg()
    }

    /// Simulated time [s] since the end of the settle phase (= steps · h, no drift).
    pub fn time(&self) -> f64 {
        self.steps as f64 * self.h
    }

    /// The fixed integration step h [s].
    pub fn step_size(&self) -> f64 {
        self.h
    }

    /// Number of fixed steps in `dt`: `dt` must be a non-negative integer multiple of h within
    /// 1e-9 relative. Call it once when configuring a loop period; O(1).
    pub fn steps_per(&self, dt: f64) -> Result<u64, PlantError> {
        let mismatch = PlantError::StepMismatch { dt, h: self.h };
        if !dt.is_finite() || dt < 0.0 {
            return Err(mismatch);
        }
        let n = (dt / self.h).round();
        if (n * self.h - dt).abs() > 1e-9 * dt.max(self.h) || n > 1e15 {
            return Err(mismatch);
        }
        Ok(n as u64)
    }

    /// Set the rates ū_f,i [rad/s²] and ū_v,i [V/s] (paper eqs 3–4 with eq 5+), held (ZOH) until
    /// the next call. Never panics: a wrong length or a non-finite value is not applied (the
    /// previous rates stay held) and is reported as `Err` by the next [`Plant::advance`].
    /// O(DGs), no allocation.
    pub fn set_rates(&mut self, u_f: &[f64], u_v: &[f64]) {
        if let Err(e) = self.try_set_rates(u_f, u_v) {
            self.pending = Some(e);
        }
    }

    /// As [`Plant::set_rates`], returning the error immediately instead of latching it.
    pub fn try_set_rates(&mut self, u_f: &[f64], u_v: &[f64]) -> Result<(), PlantError> {
        self.check_input("rate u_f", u_f)?;
        self.check_input("rate u_v", u_v)?;
        self.model.u_f.copy_from_slice(u_f);
        self.model.u_v.copy_from_slice(u_v);
        Ok(())
    }

    /// Overwrite the setpoints ω_n,i [rad/s] and V_n,i [V] (restart/hold scenarios). Values are
    /// clamped to the bands (a clamp counts as a saturation event). Same error handling as
    /// [`Plant::set_rates`]. O(DGs), no allocation.
    pub fn set_setpoints(&mut self, omega_n: &[f64], v_n: &[f64]) {
        let r = self
            .check_input("setpoint omega_n", omega_n)
            .and_then(|_| self.check_input("setpoint v_n", v_n));
        if let Err(e) = r {
            self.pending = Some(e);
            return;
        }
        for i in 0..self.n_dg() {
            self.y[i * BLOCK + dg::OMEGA_N] = omega_n[i];
            self.y[i * BLOCK + dg::V_N] = v_n[i];
        }
        self.apply_bands();
    }

    fn check_input(&self, what: &'static str, u: &[f64]) -> Result<(), PlantError> {
        if u.len() != self.n_dg() {
            return Err(PlantError::Length {
                what,
                expected: self.n_dg(),
                got: u.len(),
            });
        }
        if let Some((dg, &value)) = u.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(PlantError::NonFiniteInput { what, dg, value });
        }
        Ok(())
    }

    /// Advance by `dt` = an integer number of fixed steps (see [`Plant::steps_per`]).
    ///
    /// Cost: `steps_per(dt)` × (4 RHS evaluations, each O(states + buses²)); no allocation.
    /// Errors: `StepMismatch` (nothing done), a latched input error from `set_rates` /
    /// `set_setpoints` (nothing done, reported once), `NonFinite` if a state blew up (the plant
    /// stays poisoned).
    pub fn advance(&mut self, dt: f64) -> Result<(), PlantError> {
        if let Some(e) = &self.poisoned {
            return Err(e.clone());
        }
        if let Some(e) = self.pending.take() {
            return Err(e);
        }
        let n = self.steps_per(dt)?;
        for _ in 0..n {
            self.step_once()?;
        }
        Ok(())
    }

    fn step_once(&mut self) -> Result<(), PlantError> {
        let t = self.time();
        self.solver.step(&self.model, t, self.h, &mut self.y);
        self.steps += 1;
        self.apply_bands();
        // Sum of all states: finite iff every state is (up to overflow, itself a blow-up).
        if !self.y.iter().sum::<f64>().is_finite() {
            let index = self.y.iter().position(|v| !v.is_finite()).unwrap_or(0);
            let e = PlantError::NonFinite {
                t: self.time(),
                index,
                name: self.state_name(index),
            };
            self.poisoned = Some(e.clone());
            return Err(e);
        }
        Ok(())
    }

    /// Clamp ω_n, V_n into their bands; count transitions into saturation. O(DGs).
    fn apply_bands(&mut self) {
        let m = &self.model;
        let bands = [
            (dg::OMEGA_N, m.omega_n_lo, m.omega_n_hi),
            (dg::V_N, m.v_n_lo, m.v_n_hi),
        ];
        for i in 0..self.sat_flags.len() {
            for (k, &(idx, lo, hi)) in bands.iter().enumerate() {
                let x = &mut self.y[i * BLOCK + idx];
                if *x < lo || *x > hi {
                    *x = x.clamp(lo, hi);
                    if !self.sat_flags[i][k] {
                        self.sat_flags[i][k] = true;
                        self.sat_events += 1;
                    }
                } else if *x > lo && *x < hi {
                    self.sat_flags[i][k] = false;
                }
            }
        }
    }

    fn state_name(&self, index: usize) -> &'static str {
        let nb = self.n_dg() * BLOCK;
        if index < nb {
            dg::NAMES[index % BLOCK]
        } else {
            self.model.net.state_name(index - nb)
        }
    }

    /// Write one [`DgMeasurement`] per DG into `out` (fills `min(out.len(), n_dg)` entries).
    /// O(DGs), no allocation.
    pub fn measure(&self, out: &mut [DgMeasurement]) {
        for (i, (m, d)) in out.iter_mut().zip(self.model.dgs.iter()).enumerate() {
            let x = &self.y[i * BLOCK..(i + 1) * BLOCK];
            let omega = x[dg::OMEGA_N] - d.m_p * x[dg::P];
            *m = DgMeasurement {
                omega,
                f_hz: omega / (2.0 * PI),
                v_od: x[dg::VO_D],
                v_oq: x[dg::VO_Q],
                p: x[dg::P],
                q: x[dg::Q],
                omega_n: x[dg::OMEGA_N],
                v_n: x[dg::V_N],
            };
        }
    }

    /// Number of times a setpoint entered its saturation band since t = 0.
    pub fn saturation_events(&self) -> u64 {
        self.sat_events
    }

    /// Whether DG `i`'s `[ω_n, V_n]` currently sit at a band edge after being clamped.
    pub fn saturated(&self, i: usize) -> [bool; 2] {
        self.sat_flags.get(i).copied().unwrap_or([false; 2])
    }

    /// Whether the bus voltages are solved by the sparse factor of the bus matrix (a feeder)
    /// rather than its dense inverse (a few buses); see `network::bus_solver`.
    pub fn sparse_bus_solve(&self) -> bool {
        self.model.net.is_sparse()
    }

    /// The full state vector (layout in the type's doc).
    pub fn state(&self) -> &[f64] {
        &self.y
    }

    /// Total number of states (15 per DG + 2 per line and load).
    pub fn n_states(&self) -> usize {
        self.y.len()
    }

    /// Evaluate the right-hand side at an arbitrary state (for linearisation and tests).
    /// Panics if the lengths differ from `n_states()`.
    pub fn derivative_at(&self, y: &[f64], dy: &mut [f64]) {
        assert!(
            y.len() == self.y.len() && dy.len() == self.y.len(),
            "derivative_at: wrong length"
        );
        self.model.derivative(self.time(), y, dy);
    }

    /// DG `i`'s terminal (filter-capacitor) voltage and output current `([v_d, v_q], [i_d, i_q])`
    /// in the common frame at the current state (its own frame rotated by e^{jδ}). The
    /// instantaneous output power is `v·i` (dq; three-phase: 3/2 of it). Panics if `i >= n_dg`.
    pub fn dg_terminal(&self, i: usize) -> ([f64; 2], [f64; 2]) {
        let x = &self.y[i * BLOCK..(i + 1) * BLOCK];
        let (sn, cs) = x[dg::DELTA].sin_cos();
        let rot = |d: f64, q: f64| [cs * d - sn * q, sn * d + cs * q];
        (rot(x[dg::VO_D], x[dg::VO_Q]), rot(x[dg::IO_D], x[dg::IO_Q]))
    }

    /// Bus voltages `[v_d, v_q]` per bus in the common frame at the current state. Allocates
    /// nothing; O(states + buses²). Fills `min(out.len(), n_bus)` entries.
    pub fn bus_voltages(&self, out: &mut [[f64; 2]]) {
        let mut s = self.model.scratch.borrow_mut();
        self.model.network(&self.y, &mut s);
        for (b, o) in out.iter_mut().enumerate().take(self.model.net.n_bus) {
            *o = [s.v[2 * b], s.v[2 * b + 1]];
        }
    }

    /// Largest |Kirchhoff current residual| over the buses [A] (zero up to rounding).
    pub fn kcl_residual(&self) -> f64 {
        let mut s = self.model.scratch.borrow_mut();
        self.model.network(&self.y, &mut s);
        s.inj.iter().fold(0.0f64, |a, v| a.max(v.abs()))
    }

    /// Where the active power goes at the current state.
    pub fn power_balance(&self) -> PowerBalance {
        let mut pb = PowerBalance::default();
        for (i, d) in self.model.dgs.iter().enumerate() {
            let x = &self.y[i * BLOCK..(i + 1) * BLOCK];
            pb.p_dg += x[dg::VO_D] * x[dg::IO_D] + x[dg::VO_Q] * x[dg::IO_Q];
            pb.p_coupling += d.rlc * (x[dg::IO_D].powi(2) + x[dg::IO_Q].powi(2));
        }
        let nb = self.n_dg() * BLOCK;
        let omega_com = self.model.dgs.first().map_or(0.0, |d| {
            self.y[dg::OMEGA_N].clamp(self.model.omega_n_lo, self.model.omega_n_hi)
                - d.m_p * self.y[dg::P]
        });
        (pb.p_line, pb.p_load) = self.model.net.active_power(omega_com, &self.y[nb..]);
        pb
    }
}
