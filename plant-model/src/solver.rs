//! Fixed-step explicit Runge–Kutta 4 over a [`System`].
//!
//! After `ode_solvers`' `System::system(t, y, dy)`: the derivative writes into an output argument
//! and the stepper owns its stage buffers, allocated once in [`Rk4::new`]; a step allocates
//! nothing. RK4 (like every Runge–Kutta method) preserves linear invariants `c·y = const`
//! exactly whenever `c·f(t, y) ≡ 0`; the plant relies on this for Kirchhoff's current law at its
//! inductive buses (see `network.rs`).

/// A first-order ODE system `dy/dt = f(t, y)`.
pub trait System {
    /// Write `f(t, y)` into `dy` (`dy.len() == y.len()`). Must not allocate on the hot path.
    fn derivative(&self, t: f64, y: &[f64], dy: &mut [f64]);
}

/// Classical 4-stage, 4th-order Runge–Kutta with owned stage buffers.
#[derive(Clone, Debug)]
pub struct Rk4 {
    k1: Vec<f64>,
    k2: Vec<f64>,
    k3: Vec<f64>,
    k4: Vec<f64>,
    tmp: Vec<f64>,
}

impl Rk4 {
    /// Allocate the stage buffers for a system of dimension `n`.
    pub fn new(n: usize) -> Self {
        Rk4 {
            k1: vec![0.0; n],
            k2: vec![0.0; n],
            k3: vec![0.0; n],
            k4: vec![0.0; n],
            tmp: vec![0.0; n],
        }
    }

    /// Dimension the buffers were allocated for.
    pub fn dim(&self) -> usize {
        self.k1.len()
    }

    /// One step of size `h` from `(t, y)`; `y` is overwritten with y(t+h).
    ///
    /// Cost: 4 derivative evaluations + O(n) vector work; no allocation.
    /// Panics only if `y.len() != self.dim()` (a programming error, checked once per step).
    pub fn step<S: System + ?Sized>(&mut self, sys: &S, t: f64, h: f64, y: &mut [f64]) {
        let n = self.k1.len();
        assert_eq!(
            y.len(),
            n,
            "Rk4::step: state length differs from the allocated dimension"
        );
        let half = 0.5 * h;
        sys.derivative(t, y, &mut self.k1);
        for ((tmp, &y), &k) in self.tmp.iter_mut().zip(y.iter()).zip(self.k1.iter()) {
            *tmp = y + half * k;
        }
        sys.derivative(t + half, &self.tmp, &mut self.k2);
        for ((tmp, &y), &k) in self.tmp.iter_mut().zip(y.iter()).zip(self.k2.iter()) {
            *tmp = y + half * k;
        }
        sys.derivative(t + half, &self.tmp, &mut self.k3);
        for ((tmp, &y), &k) in self.tmp.iter_mut().zip(y.iter()).zip(self.k3.iter()) {
            *tmp = y + h * k;
        }
        sys.derivative(t + h, &self.tmp, &mut self.k4);
        let h6 = h / 6.0;
        let ks = self.k1.iter().zip(&self.k2).zip(&self.k3).zip(&self.k4);
        for (y, (((k1, k2), k3), k4)) in y.iter_mut().zip(ks) {
            *y += h6 * (k1 + 2.0 * (k2 + k3) + k4);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Decay(f64);
    impl System for Decay {
        fn derivative(&self, _t: f64, y: &[f64], dy: &mut [f64]) {
            dy[0] = -self.0 * y[0];
        }
    }

    #[test]
    fn fourth_order_convergence() {
        let err = |h: f64| {
            let mut s = Rk4::new(1);
            let mut y = [1.0];
            let n = (1.0 / h).round() as usize;
            for k in 0..n {
                s.step(&Decay(3.0), k as f64 * h, h, &mut y);
            }
            (y[0] - (-3.0f64).exp()).abs()
        };
        let ratio = err(0.02) / err(0.01);
        assert!(
            (ratio - 16.0).abs() < 1.0,
            "error ratio {ratio}, expected ~16"
        );
    }
}
