//! Lines, transformers, loads and capacitor banks, and the algebraic bus voltages, in the
//! common dq frame (rotating at ω_com = ω_1, as in Pogaku 2007).
//!
//! # Why there is no virtual resistor
//! Every branch at a bus is inductive (the DGs' coupling inductors L_c, the RL lines, the RL
//! loads), and no capacitance sits at a bus. Pogaku and GridKit make the bus voltage a state by
//! tying each bus to ground through a large virtual resistor r_N (GridKit: 10 kΩ); against
//! L_c = 0.35 mH that is a time constant L_c/r_N ≈ 35 ns, hopeless for an explicit solver at a
//! fixed step of tens of µs. Here the bus voltages are algebraic instead: Kirchhoff's current law
//! at bus n, `Σ_k A_nk i_k = 0`, holds at all times, so its time derivative vanishes too. Every
//! branch obeys (common frame, complex notation x = x_d + j·x_q)
//!
//! ```text
//!     L_k di_k/dt = v_from − v_to − R_k i_k − j ω_com L_k i_k
//! ```
//!
//! (for a DG's coupling inductor `v_from` is its capacitor voltage v_o rotated by e^{jδ}; for a
//! load `v_to` = 0). Substituting into `Σ_k A_nk di_k/dt = 0` gives a real linear system
//!
//! ```text
//!     Y v_bus = Σ_k A_nk (v_src,k − R_k i_k)/L_k  −  j ω_com Σ_k A_nk i_k
//! ```
//!
//! with `Y = Σ_k a_k a_kᵀ / L_k` (a weighted Laplacian of the lines plus 1/L on the diagonal for
//! each DG and load at the bus). `Y` depends only on inductances, so it is inverted once at
//! construction and applied to d and q separately: O(n_bus²) per evaluation, no allocation.
//!
//! # The rotation terms
//! The dq rotation `−j ω_com L i` would make the matrix depend on ω_com (a state). It is kept in the
//! right-hand side instead, where it multiplies the KCL residual `Σ A_nk i_k` (a known quantity,
//! zero on the constraint manifold). Keeping it makes `d/dt Σ A_nk i_k ≡ 0` for *every* state, not
//! only for consistent ones, so the residual is an exact linear invariant of the ODE and
//! Runge–Kutta preserves it to rounding; starting from the flat start (all currents zero) KCL holds
//! for the whole run.

mod bus_solver;

use nalgebra::DMatrix;

pub use bus_solver::{BusSolver, SolverError};

use crate::params::{LoadKind, PlantParams};
use crate::PlantError;

/// What a branch is, beyond its series R and L.
#[derive(Clone, Debug)]
pub enum BranchKind {
    /// A line or a transformer between two buses (`e` = 0).
    Series,
    /// A constant RL load to ground (`e` = 0).
    Load,
    /// A constant-current (`m` = 1) or constant-power (`m` = 2) load to ground:
    /// `e = (Z0·s − R − jω_com L)·i`, `s = clamp(V_f/V0, lo, hi)^m`.
    Rated {
        /// Z0's resistance [Ω] (also the branch's R).
        r0: f64,
        /// Z0's reactance at the nominal frequency [Ω].
        x0: f64,
        /// The branch's series inductance X0/ω_b [H].
        l: f64,
        /// The impedance exponent m.
        m: i32,
        /// 1 pu [V, peak phase].
        v0: f64,
        /// `load_vmin_pu`, `load_vmax_pu`.
        band: (f64, f64),
        /// Index of V_f among the network's states.
        state: usize,
    },
    /// A capacitor bank behind its reactor: `e = v_c`, `C dv_c/dt = i − jω_com C v_c`.
    Capacitor {
        /// 1/C [1/F].
        inv_c: f64,
        /// Index of v_c,d among the network's states (v_c,q follows).
        state: usize,
    },
}

/// A series RL branch in the common frame.
#[derive(Clone, Debug)]
pub struct Branch {
    /// 0-based bus the current leaves.
    pub from: usize,
    /// 0-based bus the current enters; `None` for a branch to ground.
    pub to: Option<usize>,
    /// The ratio w on the `from` side (1 but for transformers).
    pub w: f64,
    /// Series resistance R [Ω].
    pub r: f64,
    /// 1/L [1/H].
    pub inv_l: f64,
    /// What else the branch is.
    pub kind: BranchKind,
}

/// The network's branches and extra states, and the factored bus matrix.
///
/// States (after the DGs'): `[i_d, i_q]` per branch — lines, transformers, loads, capacitors,
/// each in parameter order — then `[v_c,d, v_c,q]` per capacitor bank and V_f per
/// constant-current or constant-power load.
#[derive(Clone, Debug)]
pub struct Network {
    /// Number of buses.
    pub n_bus: usize,
    /// Lines, transformers, loads, capacitors, in that order.
    pub branches: Vec<Branch>,
    n_extra: usize,
    /// 1/τ of the rated loads' voltage filter [1/s].
    inv_tau_v: f64,
    solver: BusSolver,
}

impl Network {
    /// Build the branches and factor the bus matrix (allocates; called once). `p` is validated.
    pub fn new(p: &PlantParams) -> Result<Self, PlantError> {
        let n = p.bus_count();
        let omega_b = p.omega_b();
        let bus = |r| p.bus_index(r).expect("validated");
        let kv = |b: usize| p.bus_nominal_kv(b).expect("validated");
        let mut branches = Vec::new();
        let mut n_extra = 0;
        for l in &p.line {
            branches.push(Branch {
                from: bus(&l.from_bus),
                to: Some(bus(&l.to_bus)),
                w: 1.0,
                r: l.r_ohm,
                inv_l: 1.0 / l.l_h,
                kind: BranchKind::Series,
            });
        }
        for t in &p.transformer {
            let (r, l) = t.series_rl(omega_b);
            branches.push(Branch {
                from: bus(&t.from_bus),
                to: Some(bus(&t.to_bus)),
                w: t.ratio(),
                r,
                inv_l: 1.0 / l,
                kind: BranchKind::Series,
            });
        }
        for load in &p.load {
            let from = bus(&load.bus);
            let branch = match load.kind().expect("validated") {
                LoadKind::Rl { r_ohm, l_h } => (r_ohm, l_h, BranchKind::Load),
                LoadKind::Rated { p_w, q_var, model } => {
                    let (r0, x0) = crate::params::rated_impedance(kv(from), p_w, q_var);
                    let l = x0 / omega_b;
                    let m = model.impedance_exponent();
                    let kind = if m == 0 {
                        BranchKind::Load
                    } else {
                        n_extra += 1;
                        BranchKind::Rated {
                            r0,
                            x0,
                            l,
                            m,
                            v0: crate::params::base_peak_phase_v(kv(from)),
                            band: (
                                p.load_vmin_pu.expect("validated"),
                                p.load_vmax_pu.expect("validated"),
                            ),
                            state: usize::MAX,
                        }
                    };
                    (r0, l, kind)
                }
            };
            branches.push(Branch {
                from,
                to: None,
                w: 1.0,
                r: branch.0,
                inv_l: 1.0 / branch.1,
                kind: branch.2,
            });
        }
        for c in &p.capacitor {
            let from = bus(&c.bus);
            let (cap, l) = c.per_phase(kv(from), omega_b);
            n_extra += 2;
            branches.push(Branch {
                from,
                to: None,
                w: 1.0,
                r: 0.0,
                inv_l: 1.0 / l,
                kind: BranchKind::Capacitor {
                    inv_c: 1.0 / cap,
                    state: usize::MAX,
                },
            });
        }
        // Extra states after all branch currents: capacitors first, then rated loads.
        let mut next = 2 * branches.len();
        for b in branches.iter_mut() {
            if let BranchKind::Capacitor { state, .. } = &mut b.kind {
                *state = next;
                next += 2;
            }
        }
        for b in branches.iter_mut() {
            if let BranchKind::Rated { state, .. } = &mut b.kind {
                *state = next;
                next += 1;
            }
        }
        let mut y = DMatrix::<f64>::zeros(n, n);
        for b in &branches {
            y[(b.from, b.from)] += b.w * b.w * b.inv_l;
            if let Some(t) = b.to {
                y[(t, t)] += b.inv_l;
                y[(b.from, t)] -= b.w * b.inv_l;
                y[(t, b.from)] -= b.w * b.inv_l;
            }
        }
        for d in &p.dg {
            let b = bus(&d.bus);
            y[(b, b)] += 1.0 / d.lc_h;
        }
        let solver = BusSolver::new(&y).map_err(|e| PlantError::Invalid {
            key: "dg/line/load".into(),
            reason: match e {
                SolverError::Singular => {
                    "bus matrix is singular: every connected part needs a DG or a load".into()
                }
                SolverError::IllConditioned(r) => {
                    format!("bus matrix is ill-conditioned (relative residual {r:e})")
                }
            },
        })?;
        Ok(Network {
            n_bus: n,
            branches,
            n_extra,
            inv_tau_v: p.load_voltage_tau_s.map_or(0.0, |t| 1.0 / t),
            solver,
        })
    }

    /// Number of network states (2 per branch, 2 per capacitor bank, 1 per rated load).
    pub fn n_states(&self) -> usize {
        2 * self.branches.len() + self.n_extra
    }

    /// Whether the bus matrix is solved by its sparse factor (see [`bus_solver`]).
    pub fn is_sparse(&self) -> bool {
        self.solver.is_sparse()
    }

    /// The flat start of the network's states: currents and capacitor voltages 0, every V_f
    /// at its 1 pu. O(branches).
    pub fn initial_state(&self, x: &mut [f64]) {
        x.iter_mut().for_each(|v| *v = 0.0);
        for b in &self.branches {
            if let BranchKind::Rated { v0, state, .. } = b.kind {
                x[state] = v0;
            }
        }
    }

    /// The branch's state-dependent series voltage `e` (module doc). O(1).
    #[inline]
    fn source(b: &Branch, omega_com: f64, x: &[f64], id: f64, iq: f64) -> (f64, f64) {
        match b.kind {
            BranchKind::Series | BranchKind::Load => (0.0, 0.0),
            BranchKind::Capacitor { state, .. } => (x[state], x[state + 1]),
            BranchKind::Rated {
                r0,
                x0,
                l,
                m,
                v0,
                band,
                state,
            } => {
                let s = (x[state] / v0).clamp(band.0, band.1).powi(m);
                let a = r0 * (s - 1.0);
                let bx = x0 * s - omega_com * l;
                (a * id - bx * iq, a * iq + bx * id)
            }
        }
    }

    /// Add the branches' share of the KCL right-hand side into `rhs` (`[d0, q0, d1, q1, …]`)
    /// and their injections into `inj` (same layout). `x` are the network's states.
    /// O(branches), no allocation.
    #[inline]
    pub fn accumulate(&self, omega_com: f64, x: &[f64], rhs: &mut [f64], inj: &mut [f64]) {
        for (k, b) in self.branches.iter().enumerate() {
            let (id, iq) = (x[2 * k], x[2 * k + 1]);
            let (ed, eq) = Self::source(b, omega_com, x, id, iq);
            let (rd, rq) = ((b.r * id + ed) * b.inv_l, (b.r * iq + eq) * b.inv_l);
            let f = b.from;
            rhs[2 * f] += b.w * rd;
            rhs[2 * f + 1] += b.w * rq;
            inj[2 * f] -= b.w * id;
            inj[2 * f + 1] -= b.w * iq;
            if let Some(t) = b.to {
                rhs[2 * t] -= rd;
                rhs[2 * t + 1] -= rq;
                inj[2 * t] += id;
                inj[2 * t + 1] += iq;
            }
        }
    }

    /// Bus voltages from the assembled right-hand side: adds the rotation term
    /// `−j ω_com · inj` to `rhs`, then solves `Y v = rhs` for d and q. No allocation; O(n_bus²)
    /// with the dense inverse, O(n_bus) on a radial feeder with the sparse factor.
    #[inline]
    pub fn solve(&self, omega_com: f64, rhs: &mut [f64], inj: &[f64], v: &mut [f64]) {
        for b in 0..self.n_bus {
            rhs[2 * b] += omega_com * inj[2 * b + 1];
            rhs[2 * b + 1] -= omega_com * inj[2 * b];
        }
        self.solver.solve(rhs, v);
    }

    /// Derivatives of the network's states in the common frame:
    /// `L di/dt = w v_from − v_to − R i − e − j ω_com L i`, the capacitor voltages and the rated
    /// loads' filtered voltage magnitude. O(branches), no allocation.
    #[inline]
    pub fn derivative(&self, omega_com: f64, x: &[f64], v: &[f64], dx: &mut [f64]) {
        for (k, b) in self.branches.iter().enumerate() {
            let (id, iq) = (x[2 * k], x[2 * k + 1]);
            let (ed, eq) = Self::source(b, omega_com, x, id, iq);
            let (mut ud, mut uq) = (b.w * v[2 * b.from] - ed, b.w * v[2 * b.from + 1] - eq);
            if let Some(t) = b.to {
                ud -= v[2 * t];
                uq -= v[2 * t + 1];
            }
            dx[2 * k] = (ud - b.r * id) * b.inv_l + omega_com * iq;
            dx[2 * k + 1] = (uq - b.r * iq) * b.inv_l - omega_com * id;
            match b.kind {
                BranchKind::Capacitor { inv_c, state } => {
                    dx[state] = id * inv_c + omega_com * x[state + 1];
                    dx[state + 1] = iq * inv_c - omega_com * x[state];
                }
                BranchKind::Rated { state, .. } => {
                    let vb = v[2 * b.from].hypot(v[2 * b.from + 1]);
                    dx[state] = (vb - x[state]) * self.inv_tau_v;
                }
                BranchKind::Series | BranchKind::Load => {}
            }
        }
    }

    /// Active power `(series, loads)` [W, dq: 3/2 of it is three-phase] at the state `x`: the
    /// series elements' R|i|², and what the loads draw (R|i|² plus the rated loads'
    /// Re(e·i*)). O(branches).
    pub fn active_power(&self, omega_com: f64, x: &[f64]) -> (f64, f64) {
        let (mut series, mut loads) = (0.0, 0.0);
        for (k, b) in self.branches.iter().enumerate() {
            let (id, iq) = (x[2 * k], x[2 * k + 1]);
            let p = b.r * (id * id + iq * iq);
            match b.kind {
                BranchKind::Series => series += p,
                BranchKind::Load => loads += p,
                BranchKind::Rated { .. } => {
                    let (ed, eq) = Self::source(b, omega_com, x, id, iq);
                    loads += p + ed * id + eq * iq;
                }
                BranchKind::Capacitor { .. } => series += p,
            }
        }
        (series, loads)
    }

    /// Name of network state `index` (for a blow-up report).
    pub fn state_name(&self, index: usize) -> &'static str {
        if index < 2 * self.branches.len() {
            match (&self.branches[index / 2].kind, index & 1) {
                (BranchKind::Capacitor { .. }, 0) => "capacitor i_d",
                (BranchKind::Capacitor { .. }, _) => "capacitor i_q",
                (BranchKind::Series, 0) => "branch i_d",
                (BranchKind::Series, _) => "branch i_q",
                (_, 0) => "load i_d",
                (_, _) => "load i_q",
            }
        } else if self
            .branches
            .iter()
            .any(|b| matches!(b.kind, BranchKind::Rated { state, .. } if state == index))
        {
            "load V_f"
        } else {
            "capacitor v_c"
        }
    }
}
