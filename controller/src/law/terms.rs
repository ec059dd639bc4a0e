//! The terms of eqs 20–21 and their discretisation, one agent and one loop at a time: η(t), the
//! compensation Γ, the closed-form implicit error ξ̃ of the own-agent step, and the adaptive
//! pair (φ, φ̂) with its exact and its forward-Euler update. Pure functions, O(1).

use super::config::{EtaForm, LoopConfig};

/// The adaptive pair (φ, φ̂) of one agent and one loop (eqs 20–21).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveGain {
    /// φ, the adaptive exponent of Γ's amplitude e^φ (eqs 20–21).
    pub phi: f64,
    /// φ̂, the filtered φ that φ leaks towards (eqs 20–21).
    pub phi_hat: f64,
}

impl AdaptiveGain {
    /// Exact discretisation of the linear pair φ̇ = β(|ξ| − υ(φ − φ̂)), φ̂̇ = κ(φ − φ̂) with |ξ|
    /// held over the step (zero-order hold). With φ̃ = φ − φ̂ and s = κφ + βυφ̂ the pair splits
    /// into φ̃̇ = β|ξ| − λφ̃ (λ = βυ + κ) and ṡ = κβ|ξ| (the appendix's eq for φ̃), both solved in
    /// closed form. O(1).
    pub fn advance_exact(&mut self, abs_xi: f64, g: &LoopConfig, h: f64) {
        let lambda = g.beta * g.upsilon + g.kappa;
        let tilde = self.phi - self.phi_hat;
        let decay = (-lambda * h).exp();
        let tilde_next = tilde * decay + g.beta * abs_xi / lambda * (1.0 - decay);
        let s_next =
            g.kappa * self.phi + g.beta * g.upsilon * self.phi_hat + g.kappa * g.beta * abs_xi * h;
        self.phi = (s_next + g.beta * g.upsilon * tilde_next) / lambda;
        self.phi_hat = (s_next - g.kappa * tilde_next) / lambda;
    }

    /// Forward Euler of the same pair. O(1).
    pub fn advance_euler(&mut self, abs_xi: f64, g: &LoopConfig, h: f64) {
        let tilde = self.phi - self.phi_hat;
        self.phi += h * g.beta * (abs_xi - g.upsilon * tilde);
        self.phi_hat += h * g.kappa * tilde;
    }
}

/// η(t) of eqs 20–21 in the configured form, floored at `eta_min`. O(1).
pub fn eta(g: &LoopConfig, t: f64) -> f64 {
    let e = match g.eta {
        EtaForm::Constant => (-g.alpha).exp(),
        EtaForm::Gaussian => (-g.alpha * t * t).exp(),
        EtaForm::Exponential => (-g.alpha * t).exp(),
    };
    e.max(g.eta_min)
}

/// Γ = ξ·e^φ/(|ξ| + η) (eqs 20–21). O(1).
#[inline]
pub fn compensation(xi: f64, e_phi: f64, eta: f64) -> f64 {
    xi * e_phi / (xi.abs() + eta)
}

/// The implicit own-agent step: the error ξ̃ at the end of the step that satisfies
/// ξ̃ = ξ − a·(ξ̃ + Γ(ξ̃)), a = c_i·d_i·h, i.e. ξ̃(1 + a) + a·E·ξ̃/(|ξ̃| + η) = ξ with E = e^φ.
/// ξ̃ has the sign of ξ and r = |ξ̃| is the positive root of
/// (1 + a)r² + ((1 + a)η + aE − |ξ|)r − |ξ|η = 0, computed without cancellation. O(1).
pub fn implicit_error(xi: f64, a: f64, e_phi: f64, eta: f64) -> f64 {
    let m = xi.abs();
    let b = (1.0 + a) * eta + a * e_phi - m;
    let disc = (b * b + 4.0 * (1.0 + a) * m * eta).sqrt();
    let r = if b >= 0.0 {
        if m == 0.0 {
            0.0
        } else {
            2.0 * m * eta / (b + disc)
        }
    } else {
        (disc - b) / (2.0 * (1.0 + a))
    };
    r.copysign(xi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn implicit_error_solves_its_equation() {
        for &(xi, a, e, eta) in &[
            (30.0, 0.06, 2.7, 0.96),
            (-5.0, 0.02, 8000.0, 0.02),
            (1e-9, 0.04, 1e5, 1e-6),
            (250.0, 0.004, 1.0, 0.5),
        ] {
            let x = implicit_error(xi, a, e, eta);
            let residual = x * (1.0 + a) + a * e * x / (x.abs() + eta) - xi;
            assert!(
                residual.abs() <= 1e-9 * xi.abs().max(1.0),
                "{xi} {a} {e} {eta}: {residual}"
            );
            assert_eq!(x.signum(), xi.signum());
        }
        assert_eq!(implicit_error(0.0, 0.1, 10.0, 0.1), 0.0);
    }

    #[test]
    fn exact_adaptation_matches_fine_euler() {
        let g = crate::paper::law().frequency;
        let mut exact = AdaptiveGain {
            phi: 1.0,
            phi_hat: 0.0,
        };
        let mut fine = exact;
        exact.advance_exact(0.3, &g, 1e-2);
        for _ in 0..100_000 {
            fine.advance_euler(0.3, &g, 1e-7);
        }
        assert_relative_eq!(exact.phi, fine.phi, epsilon = 1e-5);
        assert_relative_eq!(exact.phi_hat, fine.phi_hat, epsilon = 1e-5);
    }
}
