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

use crate::params::{base_peak_phase_v, rated_impedance, LoadKind, PlantParams};
use crate::PlantError;

/// A line or a transformer (`e` = 0). Its current is network state `2k`, `2k+1` for the k-th.
#[derive(Clone, Debug)]
struct Series {
    from: usize,
    to: usize,
    /// The ratio w on the `from` side (1 for a line).
    w: f64,
    r: f64,
    inv_l: f64,
}

/// A constant RL branch to ground (an RL load, or a rated constant-impedance load).
#[derive(Clone, Debug)]
struct Shunt {
    bus: usize,
    /// Index of its i_d among the network's states.
    i: usize,
    r: f64,
    inv_l: f64,
}

/// A constant-current (m = 1) or constant-power (m = 2) load to ground:
/// `e = (Z0·s − R − jω_com L)·i`, `s = clamp(V_f/V0, lo, hi)^m`, R = R0, L = X0/ω_b.
#[derive(Clone, Debug)]
struct Rated {
    bus: usize,
    i: usize,
    r0: f64,
    x0: f64,
    l: f64,
    inv_l: f64,
    /// m = 2 (constant power) rather than 1 (constant current).
    squared: bool,
    inv_v0: f64,
    lo: f64,
    hi: f64,
    /// Index of V_f among the network's states.
    v_f: usize,
}

/// A capacitor bank behind its reactor: `e = v_c`, `C dv_c/dt = i − jω_com C v_c`.
#[derive(Clone, Debug)]
struct Capacitor {
    bus: usize,
    i: usize,
    inv_l: f64,
    inv_c: f64,
    /// Index of v_c,d among the network's states (v_c,q follows).
    v_c: usize,
}

/// The network's branches and extra states, and the factored bus matrix.
///
/// States (after the DGs'): `[i_d, i_q]` per branch — lines, transformers, loads, capacitor
/// banks, each in parameter order — then `[v_c,d, v_c,q]` per capacitor bank and then V_f per
/// constant-current or constant-power load.
#[derive(Clone, Debug)]
pub struct Network {
    /// Number of buses.
    pub n_bus: usize,
    series: Vec<Series>,
    shunts: Vec<Shunt>,
    rated: Vec<Rated>,
    capacitors: Vec<Capacitor>,
    n_states: usize,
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
        let mut series = Vec::new();
        for l in &p.line {
            series.push(Series {
                from: bus(&l.from_bus),
                to: bus(&l.to_bus),
                w: 1.0,
                r: l.r_ohm,
                inv_l: 1.0 / l.l_h,
            });
        }
        for t in &p.transformer {
            let (r, l) = t.series_rl(omega_b);
            series.push(Series {
                from: bus(&t.from_bus),
                to: bus(&t.to_bus),
                w: t.ratio(),
                r,
                inv_l: 1.0 / l,
            });
        }
        let n_branches = series.len() + p.load.len() + p.capacitor.len();
        // Extra states after all branch currents: capacitors first, then rated loads.
        let mut next_v_c = 2 * n_branches;
        let mut next_v_f = next_v_c + 2 * p.capacitor.len();
        let (mut shunts, mut rated) = (Vec::new(), Vec::new());
        for (k, load) in p.load.iter().enumerate() {
            let b = bus(&load.bus);
            let i = 2 * (series.len() + k);
            match load.kind().expect("validated") {
                LoadKind::Rl { r_ohm, l_h } => shunts.push(Shunt {
                    bus: b,
                    i,
                    r: r_ohm,
                    inv_l: 1.0 / l_h,
                }),
                LoadKind::Rated { p_w, q_var, model } => {
                    let (r0, x0) = rated_impedance(kv(b), p_w, q_var);
                    let l = x0 / omega_b;
                    match model.impedance_exponent() {
                        0 => shunts.push(Shunt {
                            bus: b,
                            i,
                            r: r0,
                            inv_l: 1.0 / l,
                        }),
                        m => {
                            rated.push(Rated {
                                bus: b,
                                i,
                                r0,
                                x0,
                                l,
                                inv_l: 1.0 / l,
                                squared: m == 2,
                                inv_v0: 1.0 / base_peak_phase_v(kv(b)),
                                lo: p.load_vmin_pu.expect("validated"),
                                hi: p.load_vmax_pu.expect("validated"),
                                v_f: next_v_f,
                            });
                            next_v_f += 1;
                        }
                    }
                }
            }
        }
        let mut capacitors = Vec::new();
        for (k, c) in p.capacitor.iter().enumerate() {
            let b = bus(&c.bus);
            let (cap, l) = c.per_phase(kv(b), omega_b);
            capacitors.push(Capacitor {
                bus: b,
                i: 2 * (series.len() + p.load.len() + k),
                inv_l: 1.0 / l,
                inv_c: 1.0 / cap,
                v_c: next_v_c,
            });
            next_v_c += 2;
        }
        let mut y = DMatrix::<f64>::zeros(n, n);
        for s in &series {
            y[(s.from, s.from)] += s.w * s.w * s.inv_l;
            y[(s.to, s.to)] += s.inv_l;
            y[(s.from, s.to)] -= s.w * s.inv_l;
            y[(s.to, s.from)] -= s.w * s.inv_l;
        }
        // The shunts in parameter order (the 4-DG microgrid's matrix as before, bit for bit).
        let mut to_ground: Vec<(usize, usize, f64)> = shunts
            .iter()
            .map(|s| (s.i, s.bus, s.inv_l))
            .chain(rated.iter().map(|r| (r.i, r.bus, r.inv_l)))
            .chain(capacitors.iter().map(|c| (c.i, c.bus, c.inv_l)))
            .collect();
        to_ground.sort_by_key(|&(i, _, _)| i);
        for (_, b, inv_l) in to_ground {
            y[(b, b)] += inv_l;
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
            series,
            shunts,
            rated,
            capacitors,
            n_states: next_v_f,
            inv_tau_v: p.load_voltage_tau_s.map_or(0.0, |t| 1.0 / t),
            solver,
        })
    }

    /// Number of network states (2 per branch, 2 per capacitor bank, 1 per rated load).
    pub fn n_states(&self) -> usize {
        self.n_states
    }

    /// Number of constant-current and constant-power loads: the length of the `e` scratch
    /// [`Network::accumulate`] and [`Network::derivative`] share is twice this.
    pub fn n_rated(&self) -> usize {
        self.rated.len()
    }

    /// Whether the bus matrix is solved by its sparse factor (see [`bus_solver`]).
    pub fn is_sparse(&self) -> bool {
        self.solver.is_sparse()
    }

    /// The flat start of the network's states: currents and capacitor voltages 0, every V_f
    /// at its 1 pu. O(branches).
    pub fn initial_state(&self, x: &mut [f64]) {
        x.iter_mut().for_each(|v| *v = 0.0);
        for r in &self.rated {
            x[r.v_f] = 1.0 / r.inv_v0;
        }
    }

    /// A rated load's series voltage `e` (module doc). O(1).
    #[inline]
    fn rated_source(r: &Rated, omega_com: f64, x: &[f64]) -> (f64, f64) {
        let (id, iq) = (x[r.i], x[r.i + 1]);
        let u = (x[r.v_f] * r.inv_v0).clamp(r.lo, r.hi);
        let s = if r.squared { u * u } else { u };
        let a = r.r0 * (s - 1.0);
        let bx = r.x0 * s - omega_com * r.l;
        (a * id - bx * iq, a * iq + bx * id)
    }

    /// Add the branches' share of the KCL right-hand side into `rhs` (`[d0, q0, d1, q1, …]`)
    /// and their injections into `inj` (same layout); the rated loads' `e` go to `e`
    /// (`[e_d, e_q]` per rated load, for [`Network::derivative`]). `x` are the network's states.
    /// O(branches), no allocation.
    #[inline]
    pub fn accumulate(
        &self,
        omega_com: f64,
        x: &[f64],
        rhs: &mut [f64],
        inj: &mut [f64],
        e: &mut [f64],
    ) {
        #[inline(always)]
        fn to_ground(b: usize, i: (f64, f64), rd: f64, rq: f64, rhs: &mut [f64], inj: &mut [f64]) {
            rhs[2 * b] += rd;
            rhs[2 * b + 1] += rq;
            inj[2 * b] -= i.0;
            inj[2 * b + 1] -= i.1;
        }
        for (k, s) in self.series.iter().enumerate() {
            let (id, iq) = (x[2 * k], x[2 * k + 1]);
            let (rd, rq) = (s.r * id * s.inv_l, s.r * iq * s.inv_l);
            rhs[2 * s.from] += s.w * rd;
            rhs[2 * s.from + 1] += s.w * rq;
            inj[2 * s.from] -= s.w * id;
            inj[2 * s.from + 1] -= s.w * iq;
            rhs[2 * s.to] -= rd;
            rhs[2 * s.to + 1] -= rq;
            inj[2 * s.to] += id;
            inj[2 * s.to + 1] += iq;
        }
        for s in &self.shunts {
            let (id, iq) = (x[s.i], x[s.i + 1]);
            to_ground(
                s.bus,
                (id, iq),
                s.r * id * s.inv_l,
                s.r * iq * s.inv_l,
                rhs,
                inj,
            );
        }
        for (r, e) in self.rated.iter().zip(e.chunks_exact_mut(2)) {
            let (id, iq) = (x[r.i], x[r.i + 1]);
            let (ed, eq) = Self::rated_source(r, omega_com, x);
            (e[0], e[1]) = (ed, eq);
            let (rd, rq) = ((r.r0 * id + ed) * r.inv_l, (r.r0 * iq + eq) * r.inv_l);
            to_ground(r.bus, (id, iq), rd, rq, rhs, inj);
        }
        for c in &self.capacitors {
            let (id, iq) = (x[c.i], x[c.i + 1]);
            let (rd, rq) = (x[c.v_c] * c.inv_l, x[c.v_c + 1] * c.inv_l);
            to_ground(c.bus, (id, iq), rd, rq, rhs, inj);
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
    /// loads' filtered voltage magnitude; `e` as [`Network::accumulate`] left it for the same
    /// state. O(branches), no allocation.
    #[inline]
    pub fn derivative(&self, omega_com: f64, x: &[f64], v: &[f64], e: &[f64], dx: &mut [f64]) {
        #[inline(always)]
        #[allow(clippy::too_many_arguments)]
        fn current(
            k: usize,
            ud: f64,
            uq: f64,
            r: f64,
            inv_l: f64,
            omega_com: f64,
            x: &[f64],
            dx: &mut [f64],
        ) {
            let (id, iq) = (x[k], x[k + 1]);
            dx[k] = (ud - r * id) * inv_l + omega_com * iq;
            dx[k + 1] = (uq - r * iq) * inv_l - omega_com * id;
        }
        for (k, s) in self.series.iter().enumerate() {
            let ud = s.w * v[2 * s.from] - v[2 * s.to];
            let uq = s.w * v[2 * s.from + 1] - v[2 * s.to + 1];
            current(2 * k, ud, uq, s.r, s.inv_l, omega_com, x, dx);
        }
        for s in &self.shunts {
            let (ud, uq) = (v[2 * s.bus], v[2 * s.bus + 1]);
            current(s.i, ud, uq, s.r, s.inv_l, omega_com, x, dx);
        }
        for (r, e) in self.rated.iter().zip(e.chunks_exact(2)) {
            let (vd, vq) = (v[2 * r.bus], v[2 * r.bus + 1]);
            current(r.i, vd - e[0], vq - e[1], r.r0, r.inv_l, omega_com, x, dx);
            dx[r.v_f] = ((vd * vd + vq * vq).sqrt() - x[r.v_f]) * self.inv_tau_v;
        }
        for c in &self.capacitors {
            let ud = v[2 * c.bus] - x[c.v_c];
            let uq = v[2 * c.bus + 1] - x[c.v_c + 1];
            current(c.i, ud, uq, 0.0, c.inv_l, omega_com, x, dx);
            dx[c.v_c] = x[c.i] * c.inv_c + omega_com * x[c.v_c + 1];
            dx[c.v_c + 1] = x[c.i + 1] * c.inv_c - omega_com * x[c.v_c];
        }
    }

    /// Active power `(series, loads)` [W, dq: 3/2 of it is three-phase] at the state `x`: the
    /// lines' and transformers' R|i|², and what the loads draw (R|i|² plus the rated loads'
    /// Re(e·i*)). O(branches).
    pub fn active_power(&self, omega_com: f64, x: &[f64]) -> (f64, f64) {
        let sq = |i: usize| x[i] * x[i] + x[i + 1] * x[i + 1];
        let series = self
            .series
            .iter()
            .enumerate()
            .map(|(k, s)| s.r * sq(2 * k))
            .sum();
        let shunts: f64 = self.shunts.iter().map(|s| s.r * sq(s.i)).sum();
        let rated: f64 = self
            .rated
            .iter()
            .map(|r| {
                let (ed, eq) = Self::rated_source(r, omega_com, x);
                r.r0 * sq(r.i) + ed * x[r.i] + eq * x[r.i + 1]
            })
            .sum();
        (series, shunts + rated)
    }

    /// Name of network state `index` (for a blow-up report).
    pub fn state_name(&self, index: usize) -> &'static str {
        let axis = index & 1 == 0;
        if index < 2 * self.series.len() {
            if axis {
                "branch i_d"
            } else {
                "branch i_q"
            }
        } else if self.capacitors.iter().any(|c| index & !1 == c.i) {
            if axis {
                "capacitor i_d"
            } else {
                "capacitor i_q"
            }
        } else if self.capacitors.iter().any(|c| index & !1 == c.v_c) {
            "capacitor v_c"
        } else if self.rated.iter().any(|r| index == r.v_f) {
            "load V_f"
        } else if axis {
            "load i_d"
        } else {
            "load i_q"
        }
    }
}
