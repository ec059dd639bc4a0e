//! RL lines, RL loads and the algebraic bus voltages, in the common dq frame (rotating at
//! ω_com = ω_1, as in Pogaku 2007).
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

use nalgebra::DMatrix;

use crate::params::PlantParams;
use crate::PlantError;

/// A series RL branch in the common frame.
#[derive(Clone, Debug)]
pub struct Branch {
    /// 0-based bus the current leaves.
    pub from: usize,
    /// 0-based bus the current enters; `None` for a load (to ground).
    pub to: Option<usize>,
    /// Series resistance R [Ω].
    pub r: f64,
    /// 1/L [1/H].
    pub inv_l: f64,
}

/// Lines and loads (their currents are states, 2 per branch), and the inverse bus matrix.
#[derive(Clone, Debug)]
pub struct Network {
    /// Number of buses.
    pub n_bus: usize,
    /// Lines first, then loads, in parameter order.
    pub branches: Vec<Branch>,
    /// Y⁻¹, row-major n_bus × n_bus.
    y_inv: Vec<f64>,
}

impl Network {
    /// Build the branches and factor the bus matrix (allocates; called once).
    pub fn new(p: &PlantParams) -> Result<Self, PlantError> {
        let n = p.n_bus;
        let mut branches = Vec::with_capacity(p.line.len() + p.load.len());
        for l in &p.line {
            branches.push(Branch {
                from: l.from_bus - 1,
                to: Some(l.to_bus - 1),
                r: l.r_ohm,
                inv_l: 1.0 / l.l_h,
            });
        }
        for l in &p.load {
            branches.push(Branch {
                from: l.bus - 1,
                to: None,
                r: l.r_ohm,
                inv_l: 1.0 / l.l_h,
            });
        }
        let mut y = DMatrix::<f64>::zeros(n, n);
        for b in &branches {
            y[(b.from, b.from)] += b.inv_l;
            if let Some(t) = b.to {
                y[(t, t)] += b.inv_l;
                y[(b.from, t)] -= b.inv_l;
                y[(t, b.from)] -= b.inv_l;
            }
        }
        for d in &p.dg {
            y[(d.bus - 1, d.bus - 1)] += 1.0 / d.lc_h;
        }
        let inv = y
            .clone()
            .lu()
            .try_inverse()
            .ok_or_else(|| PlantError::Invalid {
                key: "dg/line/load".into(),
                reason: "bus matrix is singular: every connected part needs a DG or a load".into(),
            })?;
        // Residual check of the inverse (guards against a numerically singular topology).
        let err = (&y * &inv - DMatrix::<f64>::identity(n, n)).abs().max();
        if !err.is_finite() || err > 1e-8 {
            return Err(PlantError::Invalid {
                key: "dg/line/load".into(),
                reason: format!("bus matrix is ill-conditioned (|Y·Y⁻¹ − I| = {err:e})"),
            });
        }
        let mut y_inv = vec![0.0; n * n];
        for r in 0..n {
            for c in 0..n {
                y_inv[r * n + c] = inv[(r, c)];
            }
        }
        Ok(Network {
            n_bus: n,
            branches,
            y_inv,
        })
    }

    /// Number of branch states (2 per line or load).
    pub fn n_states(&self) -> usize {
        2 * self.branches.len()
    }

    /// Add the branches' share of the KCL right-hand side into `rhs` (`[d0, q0, d1, q1, …]`)
    /// and their injections into `inj` (same layout). `i` are the branch currents
    /// `[id, iq]` per branch. O(branches), no allocation.
    #[inline]
    pub fn accumulate(&self, i: &[f64], rhs: &mut [f64], inj: &mut [f64]) {
        for (k, b) in self.branches.iter().enumerate() {
            let (id, iq) = (i[2 * k], i[2 * k + 1]);
            let (rd, rq) = (b.r * id * b.inv_l, b.r * iq * b.inv_l);
            let f = b.from;
            rhs[2 * f] += rd;
            rhs[2 * f + 1] += rq;
            inj[2 * f] -= id;
            inj[2 * f + 1] -= iq;
            if let Some(t) = b.to {
                rhs[2 * t] -= rd;
                rhs[2 * t + 1] -= rq;
                inj[2 * t] += id;
                inj[2 * t + 1] += iq;
            }
        }
    }

    /// Bus voltages from the assembled right-hand side: adds the rotation term
    /// `−j ω_com · inj` to `rhs`, then `v = Y⁻¹ rhs` for d and q. O(n_bus²), no allocation.
    #[inline]
    pub fn solve(&self, omega_com: f64, rhs: &mut [f64], inj: &[f64], v: &mut [f64]) {
        let n = self.n_bus;
        for b in 0..n {
            rhs[2 * b] += omega_com * inj[2 * b + 1];
            rhs[2 * b + 1] -= omega_com * inj[2 * b];
        }
        for r in 0..n {
            let row = &self.y_inv[r * n..(r + 1) * n];
            let (mut vd, mut vq) = (0.0, 0.0);
            for (c, &g) in row.iter().enumerate() {
                vd += g * rhs[2 * c];
                vq += g * rhs[2 * c + 1];
            }
            v[2 * r] = vd;
            v[2 * r + 1] = vq;
        }
    }

    /// Branch current derivatives in the common frame:
    /// `L di/dt = v_from − v_to − R i − j ω_com L i`. O(branches), no allocation.
    #[inline]
    pub fn derivative(&self, omega_com: f64, i: &[f64], v: &[f64], di: &mut [f64]) {
        for (k, b) in self.branches.iter().enumerate() {
            let (id, iq) = (i[2 * k], i[2 * k + 1]);
            let (mut ud, mut uq) = (v[2 * b.from], v[2 * b.from + 1]);
            if let Some(t) = b.to {
                ud -= v[2 * t];
                uq -= v[2 * t + 1];
            }
            di[2 * k] = (ud - b.r * id) * b.inv_l + omega_com * iq;
            di[2 * k + 1] = (uq - b.r * iq) * b.inv_l - omega_com * id;
        }
    }
}
