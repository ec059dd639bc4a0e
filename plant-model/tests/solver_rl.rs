//! The fixed-step RK4 of `solver.rs` against analytic series-RL responses, at the plant's step.

use plant_model::{PlantParams, Rk4, System};

/// Series RL driven by a constant source, in a frame rotating at ω (ω = 0: plain DC circuit;
/// ω ≠ 0: the dq image of an AC source, exactly the branch equation of `network.rs`):
/// L di/dt = v − R i − jωL i.
struct Rl {
    r: f64,
    l: f64,
    omega: f64,
    vd: f64,
    vq: f64,
}

impl System for Rl {
    fn derivative(&self, _t: f64, y: &[f64], dy: &mut [f64]) {
        dy[0] = (self.vd - self.r * y[0]) / self.l + self.omega * y[1];
        dy[1] = (self.vq - self.r * y[1]) / self.l - self.omega * y[0];
    }
}

/// Analytic i(t) = V/Z · (1 − e^{−(R/L + jω) t}), Z = R + jωL, from i(0) = 0.
fn analytic(c: &Rl, t: f64) -> (f64, f64) {
    let (zr, zi) = (c.r, c.omega * c.l);
    let z2 = zr * zr + zi * zi;
    // V / Z
    let (ar, ai) = ((c.vd * zr + c.vq * zi) / z2, (c.vq * zr - c.vd * zi) / z2);
    let decay = (-c.r / c.l * t).exp();
    let (er, ei) = (decay * (c.omega * t).cos(), -decay * (c.omega * t).sin());
    let (br, bi) = (1.0 - er, -ei);
    (ar * br - ai * bi, ar * bi + ai * br)
}

fn max_error(c: &Rl, h: f64, t_end: f64) -> (f64, f64) {
    let mut s = Rk4::new(2);
    let mut y = [0.0, 0.0];
    let n = (t_end / h).round() as usize;
    let mut err = 0.0f64;
    for k in 0..n {
        s.step(c, k as f64 * h, h, &mut y);
        let (ad, aq) = analytic(c, (k + 1) as f64 * h);
        err = err.max((y[0] - ad).hypot(y[1] - aq));
    }
    let (fd, fq) = analytic(c, 1e3);
    (err, fd.hypot(fq))
}

#[test]
fn dc_rl_step_response_matches_analytic() {
    let h = PlantParams::paper_4dg().step_s;
    // line12 of the paper plant: τ = L/R = 1.38 ms, driven by 340 V DC.
    let c = Rl {
        r: 0.23,
        l: 0.0003183098861837907,
        omega: 0.0,
        vd: 340.0,
        vq: 0.0,
    };
    let (err, i_final) = max_error(&c, h, 10e-3);
    assert!(err / i_final < 1e-7, "relative error {:e}", err / i_final);
}

#[test]
fn stiff_rl_like_the_current_loop_is_accurate() {
    let h = PlantParams::paper_4dg().step_s;
    // The current PI loop's pole: R_eff = Kpc + rLf = 15.1 Ω against Lf = 1.35 mH,
    // |λ| = 1.12e4 rad/s, h·|λ| = 0.56 — the fastest mode of the plant.
    let c = Rl {
        r: 15.1,
        l: 1.35e-3,
        omega: 0.0,
        vd: 340.0,
        vq: 0.0,
    };
    // A step input excites this mode fully: the worst error is in the first steps of the
    // transient, below 0.1 % of the final value, and falls 4th-order with h.
    let (err, i_final) = max_error(&c, h, 2e-3);
    assert!(err / i_final < 1e-3, "relative error {:e}", err / i_final);
    let (err2, _) = max_error(&c, h / 2.0, 2e-3);
    assert!(err2 < err / 12.0, "h: {err:e}, h/2: {err2:e}");
    // And the response settles to the exact DC value.
    let mut s = Rk4::new(2);
    let mut y = [0.0, 0.0];
    for k in 0..200 {
        s.step(&c, k as f64 * h, h, &mut y);
    }
    assert!((y[0] - i_final).abs() < 1e-9 * i_final);
}

#[test]
fn rotating_frame_rl_matches_analytic() {
    let h = PlantParams::paper_4dg().step_s;
    // load1 (3 Ω, 6.37 mH) fed by a 340 V, 60 Hz source, in the synchronous frame.
    let c = Rl {
        r: 3.0,
        l: 0.006366197723675813,
        omega: 2.0 * std::f64::consts::PI * 60.0,
        vd: 340.0,
        vq: 0.0,
    };
    let (err, i_final) = max_error(&c, h, 20e-3);
    assert!(err / i_final < 1e-7, "relative error {:e}", err / i_final);
}
