//! The step-size argument, checked: eigenvalues of each shipped plant (the paper's 4-DG
//! microgrid and the IEEE 34-bus feeder) linearised at its t = 0 operating point (finite
//! differences of the RHS), and h·|λ|max inside RK4's stability region.

use nalgebra::DMatrix;
use plant_model::{Plant, PlantParams};

#[test]
fn fastest_mode_fits_the_default_step() {
    fastest_mode_fits(PlantParams::paper_4dg());
}

#[test]
fn the_feeders_fastest_mode_fits_the_default_step() {
    fastest_mode_fits(PlantParams::ieee34());
}

fn fastest_mode_fits(p: PlantParams) {
    let plant = Plant::new(&p).unwrap();
    let n = plant.n_states();
    let y0 = plant.state().to_vec();
    let mut j = DMatrix::<f64>::zeros(n, n);
    let (mut fp, mut fm) = (vec![0.0; n], vec![0.0; n]);
    for c in 0..n {
        let eps = 1e-6 * y0[c].abs().max(1e-3);
        let mut y = y0.clone();
        y[c] = y0[c] + eps;
        plant.derivative_at(&y, &mut fp);
        y[c] = y0[c] - eps;
        plant.derivative_at(&y, &mut fm);
        for r in 0..n {
            j[(r, c)] = (fp[r] - fm[r]) / (2.0 * eps);
        }
    }
    let ev = j.complex_eigenvalues();
    let mut by_mag: Vec<_> = ev.iter().map(|z| (z.norm(), z.re, z.im)).collect();
    by_mag.sort_by(|a, b| b.0.partial_cmp(&a.0).unwrap());
    eprintln!("largest |λ| (rad/s): re, im");
    for (m, re, im) in by_mag.iter().take(8) {
        eprintln!("  |λ| = {m:9.1}  ({re:9.1}, {im:9.1})");
    }
    eprintln!("slowest non-zero modes (rad/s):");
    for (m, re, im) in by_mag.iter().rev().filter(|x| x.0 > 1e-2).take(6) {
        eprintln!("  |λ| = {m:9.3}  ({re:9.3}, {im:9.3})");
    }
    let max_re = ev.iter().map(|z| z.re).fold(f64::MIN, f64::max);
    eprintln!(
        "max Re λ = {max_re:e} (0 from the setpoint integrators, the KCL invariants and δ_1)"
    );
    let rho = by_mag[0].0;
    let h = p.step_s;
    eprintln!("h = {h} s, h·|λ|max = {:.3}", h * rho);
    // RK4's stability region reaches 2.78 on the negative real axis and 2.83 on the imaginary one.
    assert!(h * rho < 1.0, "h·|λ|max = {}", h * rho);
    // The operating point is stable (small-signal): no eigenvalue with a positive real part
    // beyond the numerical noise of the zero eigenvalues.
    assert!(max_re < 1e-3 * rho, "max Re λ = {max_re}");
}
