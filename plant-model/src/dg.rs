//! One inverter-based DG in its own rotating dq frame (Pogaku, Prodanović & Green, "Modeling,
//! analysis and testing of autonomous operation of an inverter-based microgrid", IEEE TPEL 22(2),
//! 2007; the same equations are used by Bidram et al. and by GridKit's `DistributedGenerator`).
//!
//! State block of one DG (`BLOCK` = 15 values): the 13 states of the averaged model
//! `[δ, P, Q, φd, φq, γd, γq, ild, ilq, vod, voq, iod, ioq]` followed by the two secondary-control
//! setpoints `[ω_n, V_n]`, which the plant integrates from the held rates (paper eqs 3–4).

use crate::params::DgParams;

/// Number of states of the averaged DG model (δ … ioq).
pub const STATES: usize = 13;
/// States per DG in the plant vector: the 13 model states + ω_n + V_n.
pub const BLOCK: usize = 15;

// Indices into one DG's block (the state order of Pogaku 2007; `docs/plant.md`, "Model").
/// Index of δ [rad]: the angle of this DG's frame against the common frame (δ̇ = ω_i − ω_com).
pub const DELTA: usize = 0;
/// Index of P [W]: the low-pass filtered active power (cut-off ω_c).
pub const P: usize = 1;
/// Index of Q [var]: the low-pass filtered reactive power (cut-off ω_c).
pub const Q: usize = 2;
/// Index of φd [V·s]: the integral of the voltage-loop error v_od* − v_od.
pub const PHI_D: usize = 3;
/// Index of φq [V·s]: the integral of the voltage-loop error v_oq* − v_oq.
pub const PHI_Q: usize = 4;
/// Index of γd [A·s]: the integral of the current-loop error i_ld* − i_ld.
pub const GAMMA_D: usize = 5;
/// Index of γq [A·s]: the integral of the current-loop error i_lq* − i_lq.
pub const GAMMA_Q: usize = 6;
/// Index of ild [A]: the filter-inductor current, d axis.
pub const IL_D: usize = 7;
/// Index of ilq [A]: the filter-inductor current, q axis.
pub const IL_Q: usize = 8;
/// Index of vod [V]: the filter-capacitor (output) voltage, d axis.
pub const VO_D: usize = 9;
/// Index of voq [V]: the filter-capacitor (output) voltage, q axis.
pub const VO_Q: usize = 10;
/// Index of iod [A]: the coupling-inductor (output) current, d axis.
pub const IO_D: usize = 11;
/// Index of ioq [A]: the coupling-inductor (output) current, q axis.
pub const IO_Q: usize = 12;
/// Index of ω_n [rad/s]: the frequency setpoint, integrated from ū_f (paper eq 3).
pub const OMEGA_N: usize = 13;
/// Index of V_n [V]: the voltage setpoint, integrated from ū_v (paper eq 4).
pub const V_N: usize = 14;

/// Names of the block's states, for error messages.
pub const NAMES: [&str; BLOCK] = [
    "delta", "P", "Q", "phi_d", "phi_q", "gamma_d", "gamma_q", "il_d", "il_q", "vo_d", "vo_q",
    "io_d", "io_q", "omega_n", "V_n",
];

/// One DG's constants, with the reciprocals the right-hand side needs precomputed.
#[derive(Clone, Debug)]
pub struct Dg {
    /// Bus the coupling inductor ends at, 0-based (`DgParams::bus` − 1).
    pub bus: usize,
    /// P–ω droop gain m_P [rad/(s·W)] (paper eq 1).
    pub m_p: f64,
    /// Q–v droop gain n_Q [V/var] (paper eq 2).
    pub n_q: f64,
    /// Power-filter cut-off ω_c [rad/s].
    pub omega_c: f64,
    /// Output-current feed-forward gain F of the voltage loop [1].
    pub f_ff: f64,
    /// Voltage-loop proportional gain K_pv [A/V].
    pub kpv: f64,
    /// Voltage-loop integral gain K_iv [A/(V·s)].
    pub kiv: f64,
    /// Current-loop proportional gain K_pc [V/A].
    pub kpc: f64,
    /// Current-loop integral gain K_ic [V/(A·s)].
    pub kic: f64,
    /// Filter-inductor resistance r_Lf [Ω].
    pub rlf: f64,
    /// 1/L_f [1/H].
    pub inv_lf: f64,
    /// 1/C_f [1/F].
    pub inv_cf: f64,
    /// Coupling-inductor resistance r_Lc [Ω].
    pub rlc: f64,
    /// 1/L_c [1/H].
    pub inv_lc: f64,
    /// ω_b·C_f [S]: the voltage loop's cross-coupling term uses the nominal ω_b, not ω_i.
    pub wb_cf: f64,
    /// ω_b·L_f [Ω]: the current loop's cross-coupling term uses the nominal ω_b, not ω_i.
    pub wb_lf: f64,
}

impl Dg {
    /// The constants of one DG from its parameters and its bus (0-based); `omega_b` =
    /// 2π·f_nominal [rad/s] (the decoupling terms' ω_b).
    pub fn new(p: &DgParams, bus: usize, omega_b: f64) -> Self {
        Dg {
            bus,
            m_p: p.m_p,
            n_q: p.n_q,
            omega_c: p.omega_c_rad_s,
            f_ff: p.f_ff,
            kpv: p.kpv,
            kiv: p.kiv,
            kpc: p.kpc,
            kic: p.kic,
            rlf: p.rlf_ohm,
            inv_lf: 1.0 / p.lf_h,
            inv_cf: 1.0 / p.cf_f,
            rlc: p.rlc_ohm,
            inv_lc: 1.0 / p.lc_h,
            wb_cf: omega_b * p.cf_f,
            wb_lf: omega_b * p.lf_h,
        }
    }

    /// Right-hand side of one DG block, in the DG's own frame.
    ///
    /// * `x`, `dx`: the DG's `BLOCK` states and their derivatives;
    /// * `v_n_eff`: the band-limited voltage setpoint, `omega`: this DG's droop frequency
    ///   ω_i = ω_n − m_P·P (paper eq 1, ω_n band-limited), `omega_com`: the common frame's ω;
    /// * `vb_d`, `vb_q`: its bus voltage rotated into this DG's frame;
    /// * `u_f`, `u_v`: the held setpoint rates (paper eqs 3–4).
    ///
    /// O(1), no allocation.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub fn derivative(
        &self,
        x: &[f64],
        v_n_eff: f64,
        omega: f64,
        omega_com: f64,
        vb_d: f64,
        vb_q: f64,
        u_f: f64,
        u_v: f64,
        dx: &mut [f64],
    ) {
        let (p, q) = (x[P], x[Q]);
        let (ild, ilq) = (x[IL_D], x[IL_Q]);
        let (vod, voq) = (x[VO_D], x[VO_Q]);
        let (iod, ioq) = (x[IO_D], x[IO_Q]);

        // Angle of this DG's frame against the common frame (Pogaku 2007, reference-frame transformation).
        dx[DELTA] = omega - omega_com;
        // Instantaneous powers and their low-pass filters (Pogaku 2007, power controller).
        let p_inst = vod * iod + voq * ioq;
        let q_inst = voq * iod - vod * ioq;
        dx[P] = self.omega_c * (p_inst - p);
        dx[Q] = self.omega_c * (q_inst - q);
        // Voltage droop (paper eq 2): v_od* = V_n − n_Q·Q, v_oq* = 0.
        let ed = v_n_eff - self.n_q * q - vod;
        let eq = -voq;
        // Voltage PI loop (Pogaku 2007, voltage controller; F = current feed-forward).
        dx[PHI_D] = ed;
        dx[PHI_Q] = eq;
        let ild_ref = self.f_ff * iod - self.wb_cf * voq + self.kpv * ed + self.kiv * x[PHI_D];
        let ilq_ref = self.f_ff * ioq + self.wb_cf * vod + self.kpv * eq + self.kiv * x[PHI_Q];
        // Current PI loop (Pogaku 2007, current controller); the averaged inverter delivers v_i = v_i*.
        let cd = ild_ref - ild;
        let cq = ilq_ref - ilq;
        dx[GAMMA_D] = cd;
        dx[GAMMA_Q] = cq;
        let vid = -self.wb_lf * ilq + self.kpc * cd + self.kic * x[GAMMA_D];
        let viq = self.wb_lf * ild + self.kpc * cq + self.kic * x[GAMMA_Q];
        // LC filter and coupling inductor in the frame rotating at ω_i (Pogaku 2007, output LC filter and coupling inductance).
        dx[IL_D] = (vid - vod - self.rlf * ild) * self.inv_lf + omega * ilq;
        dx[IL_Q] = (viq - voq - self.rlf * ilq) * self.inv_lf - omega * ild;
        dx[VO_D] = (ild - iod) * self.inv_cf + omega * voq;
        dx[VO_Q] = (ilq - ioq) * self.inv_cf - omega * vod;
        dx[IO_D] = (vod - vb_d - self.rlc * iod) * self.inv_lc + omega * ioq;
        dx[IO_Q] = (voq - vb_q - self.rlc * ioq) * self.inv_lc - omega * iod;
        // Secondary-control setpoints integrate the held rates (paper eqs 3–4, 5+).
        dx[OMEGA_N] = u_f;
        dx[V_N] = u_v;
    }
}
