//! Cross-check of the model equations against an independent solution: GridKit's
//! `Examples/Microgrid` (ORNL/GridKit) ships the state of this same 4-DG microgrid at t = 1 s from
//! a flat start, computed in MATLAB with tolerances 1e-12 — at 50 Hz, with its own droop gains
//! (DG3/DG4: m_P 12.5e-5, n_Q 1.5e-3), V_n = 380 V, and buses tied to ground by 10 kΩ virtual
//! resistors (which this model replaces by algebraic buses; their 38 mA per bus against 60–150 A
//! branch currents bounds the expected difference at ~0.1 %).

use std::f64::consts::PI;

use plant_model::{DgMeasurement, Plant, PlantParams};

fn gridkit_params() -> PlantParams {
    let mut p = PlantParams::paper_4dg();
    p.f_nominal_hz = 50.0;
    p.f_n_min_hz = 45.0;
    p.f_n_max_hz = 55.0;
    p.settle_s = 1.0; // GridKit integrates 0 → 1 s from the flat start
    for (i, d) in p.dg.iter_mut().enumerate() {
        d.f_n0_hz = 50.0;
        d.v_n0_v = 380.0;
        if i >= 2 {
            d.m_p = 12.5e-5;
            d.n_q = 1.5e-3;
        }
    }
    p
}

#[test]
// The reference values are GridKit's published output, kept digit for digit as it prints them.
#[allow(clippy::excessive_precision)]
fn matches_gridkit_reference_state_at_1_s() {
    let plant = Plant::new(&gridkit_params()).unwrap();
    let mut m = [DgMeasurement::default(); 4];
    plant.measure(&mut m);
    // GridKit reference (P, Q, v_od per DG; ω_ref; δ of DG2..4), t = 1 s.
    let p_ref = [
        22975.43153595780,
        22975.80486511343,
        17277.75042678524,
        17277.23725566433,
    ];
    let q_ref = [
        12753.11524125022,
        8742.028429066131,
        16493.65247247288,
        9182.386962936238,
    ];
    let vod_ref = [
        363.4209302905854,
        368.6353885026506,
        355.2597163751238,
        366.2262287803608,
    ];
    let delta_ref = [
        0.0,
        -7.555954467454730e-03,
        -8.273939686941580e-02,
        -8.445727984408551e-02,
    ];
    let omega_ref = 311.9995747945993;
    let y = plant.state();
    let (mut ep, mut eq, mut ev) = (0.0f64, 0.0f64, 0.0f64);
    for i in 0..4 {
        ep = ep.max((m[i].p - p_ref[i]).abs() / p_ref[i]);
        eq = eq.max((m[i].q - q_ref[i]).abs() / q_ref[i]);
        ev = ev.max((m[i].v_od - vod_ref[i]).abs() / vod_ref[i]);
        let delta = y[i * plant_model::dg::BLOCK + plant_model::dg::DELTA];
        assert!(
            (delta - delta_ref[i]).abs() < 1e-3,
            "DG{}: δ = {delta} vs {}",
            i + 1,
            delta_ref[i]
        );
    }
    eprintln!(
        "relative difference to GridKit: P {ep:e}, Q {eq:e}, v_od {ev:e}; ω {} vs {omega_ref}",
        m[0].omega
    );
    assert!(
        ep < 1e-3 && eq < 5e-4 && ev < 1e-4,
        "P {ep:e}, Q {eq:e}, v_od {ev:e}"
    );
    assert!((m[0].omega - omega_ref).abs() < 1e-3 * 2.0 * PI);
    // Bus voltages (GridKit's common frame is the same: DG1's).
    let vb_ref = [
        [3.576922945168803e+02, -5.850795361581618e+00],
        [3.641193316268954e+02, -8.846325267612976e+00],
        [3.472146752739036e+02, -3.272400970143252e+01],
        [3.604108939430972e+02, -3.492842627398574e+01],
    ];
    let mut vb = [[0.0; 2]; 4];
    plant.bus_voltages(&mut vb);
    for b in 0..4 {
        let d = (vb[b][0] - vb_ref[b][0]).hypot(vb[b][1] - vb_ref[b][1]);
        assert!(
            d < 1e-3 * 360.0,
            "bus {}: {:?} vs {:?}",
            b + 1,
            vb[b],
            vb_ref[b]
        );
    }
    // The active-power difference is GridKit's virtual-resistor loss, Σ|v_bus|²/10 kΩ.
    let shunt: f64 = vb_ref
        .iter()
        .map(|v| (v[0] * v[0] + v[1] * v[1]) / 1.0e4)
        .sum();
    let dp = p_ref.iter().sum::<f64>() - m.iter().map(|x| x.p).sum::<f64>();
    eprintln!("ΣP(GridKit) − ΣP = {dp:.2} W, virtual-resistor loss {shunt:.2} W");
    assert!(
        (dp - shunt).abs() < 0.1 * shunt,
        "ΣP difference {dp} W vs shunt loss {shunt} W"
    );
}
