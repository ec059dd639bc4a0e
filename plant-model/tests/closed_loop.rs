//! The plant under the paper's conventional secondary control (eqs 9, 11; c_f = 20, c_v = 10,
//! ring communication graph, leader 5 at DG1 (60 Hz, 350 V), leader 6 at DG3 (60 Hz, 330 V)),
//! sampled at 1 kHz with ZOH rates: frequency regulated to 60 Hz, m_P·P shared, v_od near the band.
//! A stand-in for the controller crate, to check the plant interface end to end.

use std::f64::consts::PI;

use plant_model::{DgMeasurement, Plant, PlantParams};

#[test]
fn conventional_secondary_control_restores_60_hz() {
    let p = PlantParams::paper_4dg();
    let mut plant = Plant::new(&p).unwrap();
    let a = [
        [0.0, 1.0, 0.0, 1.0],
        [1.0, 0.0, 1.0, 0.0],
        [0.0, 1.0, 0.0, 1.0],
        [1.0, 0.0, 1.0, 0.0],
    ];
    // Pinning: g_15 = 1 (leader 5: 60 Hz, 350 V), g_36 = 1 (leader 6: 60 Hz, 330 V).
    let g = [1.0, 0.0, 1.0, 0.0];
    let v_ref = [350.0, 0.0, 330.0, 0.0];
    let (c_f, c_v) = (20.0, 10.0);
    let w_ref = 2.0 * PI * 60.0;
    let mut m = [DgMeasurement::default(); 4];
    let (mut u_f, mut u_v) = ([0.0; 4], [0.0; 4]);
    for _ in 0..8000 {
        plant.measure(&mut m);
        for i in 0..4 {
            let (mut sf, mut sv) = (0.0, 0.0);
            for j in 0..4 {
                sf += a[i][j] * (m[j].omega_n - m[i].omega_n);
                sv += a[i][j] * (m[j].v_n - m[i].v_n);
            }
            // ω_nk − ω_ni = (ω_ref + m_P P_i) − ω_ni = ω_ref − ω_i; likewise for V.
            sf += g[i] * (w_ref - m[i].omega);
            sv += g[i] * (v_ref[i] - m[i].v_od);
            u_f[i] = c_f * sf;
            u_v[i] = c_v * sv;
        }
        plant.set_rates(&u_f, &u_v);
        plant.advance(1e-3).unwrap();
    }
    plant.measure(&mut m);
    for (x, d) in m.iter().zip(&p.dg) {
        eprintln!(
            "{}: f {:.5} Hz, v_od {:.2} V, P {:.0} W, Q {:.0} var, V_n {:.2}",
            d.name, x.f_hz, x.v_od, x.p, x.q, x.v_n
        );
        assert!((x.f_hz - 60.0).abs() < 1e-3, "{}: f = {}", d.name, x.f_hz);
        // Containment in the paper is on V_n (eq 15, with the droop-compensated leader values);
        // the terminal voltages land near the 330–350 V band, not necessarily inside it.
        assert!(
            x.v_od > 325.0 && x.v_od < 355.0,
            "{}: v_od = {}",
            d.name,
            x.v_od
        );
        let share = d.m_p * x.p;
        let share0 = p.dg[0].m_p * m[0].p;
        assert!(
            (share - share0).abs() < 1e-3 * share0,
            "{}: m_P·P {share} vs {share0}",
            d.name
        );
    }
    assert_eq!(plant.saturation_events(), 0);
}
