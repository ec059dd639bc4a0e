//! The paper plant: scenario file, steady state, step-size convergence, setpoint integration and
//! saturation, error handling.

use std::f64::consts::PI;

use plant_model::{DgMeasurement, Plant, PlantError, PlantParams, PAPER_PLANT_TOML};

fn measure(p: &Plant) -> Vec<DgMeasurement> {
    let mut m = vec![DgMeasurement::default(); p.n_dg()];
    p.measure(&mut m);
    m
}

#[test]
fn the_paper_plant_round_trips_through_toml() {
    let parsed =
        PlantParams::from_toml_str(PAPER_PLANT_TOML).expect("scenarios/paper-plant.toml parses");
    assert_eq!(parsed.dg.len(), 4);
    let again = PlantParams::from_toml_str(&parsed.to_toml_string()).unwrap();
    assert_eq!(again, parsed);
}

#[test]
fn steady_state_after_settle() {
    let params = PlantParams::paper_4dg();
    let plant = Plant::new(&params).unwrap();
    assert_eq!(plant.time(), 0.0);
    let m = measure(&plant);
    for (x, d) in m.iter().zip(&params.dg) {
        // Frequencies equal across DGs (synchronised).
        assert!(
            (x.f_hz - m[0].f_hz).abs() < 1e-6,
            "f {} vs {}",
            x.f_hz,
            m[0].f_hz
        );
        // Droop, paper eq 1.
        assert!((x.omega - (x.omega_n - d.m_p * x.p)).abs() < 1e-12);
        assert!((x.omega_n - 2.0 * PI * 60.0).abs() < 1e-12);
        // Voltage level: inside the paper's containment band before secondary control acts.
        assert!(
            x.v_od > 330.0 && x.v_od < 350.0,
            "{}: v_od = {}",
            d.name,
            x.v_od
        );
        assert!(x.v_oq.abs() < 1e-3, "{}: v_oq = {}", d.name, x.v_oq);
        // Droop, paper eq 2, in steady state (voltage PI loop has no error).
        assert!((x.v_od - (x.v_n - d.n_q * x.q)).abs() < 1e-3);
        // Power sharing ∝ 1/m_P: m_P·P equal.
        let share = d.m_p * x.p;
        let share0 = params.dg[0].m_p * m[0].p;
        assert!(
            (share - share0).abs() < 1e-4 * share0,
            "m_P·P {share} vs {share0}"
        );
    }
    // Power balance: Σ P = load + line + coupling losses.
    let pb = plant.power_balance();
    let sum_p: f64 = m.iter().map(|x| x.p).sum();
    let consumed = pb.p_load + pb.p_line + pb.p_coupling;
    assert!(
        (sum_p - consumed).abs() < 0.01 * consumed,
        "ΣP {sum_p} vs {consumed}"
    );
    assert!((pb.p_dg - consumed).abs() < 1e-3 * consumed);
    // Below nominal frequency (droop) by m_P·P ≈ 2 rad/s.
    assert!(m[0].f_hz < 60.0 && m[0].f_hz > 59.5);
    // Kirchhoff at the buses holds to rounding.
    assert!(
        plant.kcl_residual() < 1e-6,
        "KCL residual {}",
        plant.kcl_residual()
    );
}

#[test]
fn settled_state_is_stationary() {
    let mut plant = Plant::new(&PlantParams::paper_4dg()).unwrap();
    let a = measure(&plant);
    plant.advance(0.5).unwrap();
    let b = measure(&plant);
    for (x, y) in a.iter().zip(&b) {
        assert!((x.f_hz - y.f_hz).abs() < 1e-6);
        assert!((x.v_od - y.v_od).abs() < 1e-3);
        assert!((x.p - y.p).abs() < 1e-3 * x.p.abs());
    }
}

/// Runs the paper plant at step h with ramps on ω_n of DG1 and V_n of DG3 (and a negative V_n
/// ramp on DG2) for 1 s, then steps V_n of DG4 by +10 V and ω_n of DG2 by +0.1 Hz (exciting the
/// fast modes) and holds for 0.5 s; returns (f, v_od) per DG every 10 ms.
fn ramp_run(h: f64) -> Vec<Vec<(f64, f64)>> {
    let mut p = PlantParams::paper_4dg();
    p.step_s = h;
    let mut plant = Plant::new(&p).unwrap();
    let u_f = [2.0 * PI * 0.4, 0.0, 0.0, 0.0]; // DG1: ω_n ramps at 0.4 Hz/s
    let u_v = [0.0, -4.0, 8.0, 0.0]; // DG2 −4 V/s, DG3 +8 V/s
    let mut out = Vec::new();
    let mut m = vec![DgMeasurement::default(); 4];
    for k in 0..150 {
        if k == 0 {
            plant.set_rates(&u_f, &u_v);
        }
        if k == 100 {
            plant.set_rates(&[0.0; 4], &[0.0; 4]);
            let mut w: Vec<f64> = m.iter().map(|x| x.omega_n).collect();
            let mut v: Vec<f64> = m.iter().map(|x| x.v_n).collect();
            w[1] += 2.0 * PI * 0.1;
            v[3] += 10.0;
            plant.set_setpoints(&w, &v);
        }
        plant.advance(0.01).unwrap();
        plant.measure(&mut m);
        out.push(m.iter().map(|x| (x.f_hz, x.v_od)).collect());
    }
    out
}

#[test]
fn step_h_and_h_over_4_agree() {
    let h = PlantParams::paper_4dg().step_s;
    let a = ramp_run(h);
    let b = ramp_run(h / 4.0);
    let (mut ef, mut ev) = (0.0f64, 0.0f64);
    for (ra, rb) in a.iter().zip(&b) {
        for (&(fa, va), &(fb, vb)) in ra.iter().zip(rb) {
            ef = ef.max((fa - fb).abs() / fb);
            ev = ev.max((va - vb).abs() / vb);
        }
    }
    eprintln!("h vs h/4: max relative difference f {ef:e}, v_od {ev:e}");
    assert!(ef < 1e-3 && ev < 1e-3, "f {ef:e}, v_od {ev:e}");
    // The ramps did move the operating point.
    let (f_end, f_0) = (a[149][0].0, a[0][0].0);
    assert!(
        (f_end - f_0).abs() > 0.05,
        "frequency moved by {}",
        f_end - f_0
    );
}

#[test]
fn rates_integrate_into_setpoints_exactly() {
    let mut plant = Plant::new(&PlantParams::paper_4dg()).unwrap();
    let m0 = measure(&plant);
    let u_f = [1.5, -2.0, 0.25, 0.0];
    let u_v = [5.0, 0.0, -3.0, 1.0];
    plant.set_rates(&u_f, &u_v);
    for _ in 0..500 {
        plant.advance(1e-3).unwrap();
    }
    let t = plant.time();
    assert!((t - 0.5).abs() < 1e-12);
    let m = measure(&plant);
    for i in 0..4 {
        assert!(
            (m[i].omega_n - (m0[i].omega_n + u_f[i] * t)).abs() < 1e-9,
            "omega_n[{i}]"
        );
        assert!(
            (m[i].v_n - (m0[i].v_n + u_v[i] * t)).abs() < 1e-9,
            "v_n[{i}]"
        );
    }
    assert_eq!(plant.saturation_events(), 0);
}

#[test]
fn setpoints_saturate_at_the_bands_and_are_counted() {
    let mut p = PlantParams::paper_4dg();
    p.f_n_min_hz = 59.9; // narrow bands so that small rates reach them quickly
    p.v_n_max_v = 380.0;
    let mut plant = Plant::new(&p).unwrap();
    let lo = 2.0 * PI * 59.9;
    // DG2: ω_n falls at 1 rad/s² (reaches the band after 0.628 s); DG4: V_n rises 20 V/s (0.2 s).
    plant.set_rates(&[0.0, -1.0, 0.0, 0.0], &[0.0, 0.0, 0.0, 20.0]);
    plant.advance(1.0).unwrap();
    let m = measure(&plant);
    assert_eq!(m[1].omega_n, lo);
    assert_eq!(m[3].v_n, 380.0);
    assert_eq!(plant.saturated(1), [true, false]);
    assert_eq!(plant.saturated(3), [false, true]);
    assert_eq!(plant.saturation_events(), 2);
    // Held at the band: no new events while pushing further.
    plant.advance(0.2).unwrap();
    assert_eq!(plant.saturation_events(), 2);
    // Leave the band, come back: a new activation.
    plant.set_rates(&[0.0, 1.0, 0.0, 0.0], &[0.0; 4]);
    plant.advance(0.1).unwrap();
    assert!(!plant.saturated(1)[0]);
    plant.set_rates(&[0.0, -1.0, 0.0, 0.0], &[0.0; 4]);
    plant.advance(0.2).unwrap();
    assert_eq!(plant.saturation_events(), 3);
    // set_setpoints clamps too (and counts).
    plant.set_setpoints(&[2.0 * PI * 60.0; 4], &[500.0, 352.0, 376.0, 376.0]);
    assert_eq!(measure(&plant)[0].v_n, 380.0);
    assert_eq!(plant.saturation_events(), 4);
}

#[test]
fn set_setpoints_restarts_from_given_values() {
    let mut plant = Plant::new(&PlantParams::paper_4dg()).unwrap();
    let w = [2.0 * PI * 60.2; 4];
    let v = [345.0, 345.0, 370.0, 370.0];
    plant.set_setpoints(&w, &v);
    plant.advance(0.001).unwrap();
    let m = measure(&plant);
    for i in 0..4 {
        assert_eq!(m[i].omega_n, w[i]);
        assert_eq!(m[i].v_n, v[i]);
    }
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let mut plant = Plant::new(&PlantParams::paper_4dg()).unwrap();
    let before = plant.state().to_vec();
    plant.set_rates(&[0.0, f64::NAN, 0.0, 0.0], &[0.0; 4]);
    assert!(matches!(
        plant.advance(1e-3),
        Err(PlantError::NonFiniteInput { dg: 1, .. })
    ));
    assert_eq!(plant.state(), &before[..], "nothing advanced");
    // Reported once; the previous (zero) rates stay held.
    plant.advance(1e-3).unwrap();
    plant.set_rates(&[0.0; 4], &[f64::INFINITY, 0.0, 0.0, 0.0]);
    assert!(matches!(
        plant.advance(1e-3),
        Err(PlantError::NonFiniteInput { dg: 0, .. })
    ));
    plant.set_rates(&[0.0; 3], &[0.0; 4]);
    assert!(matches!(
        plant.advance(1e-3),
        Err(PlantError::Length {
            expected: 4,
            got: 3,
            ..
        })
    ));
    assert!(plant.try_set_rates(&[0.0; 4], &[0.0; 5]).is_err());
    plant.set_setpoints(&[f64::NAN; 4], &[340.0; 4]);
    assert!(plant.advance(1e-3).is_err());
    // dt that is not a whole number of steps.
    assert!(matches!(
        plant.advance(3e-5),
        Err(PlantError::StepMismatch { .. })
    ));
    assert!(plant.advance(f64::NAN).is_err());
    assert!(plant.advance(-1e-3).is_err());
    assert_eq!(plant.steps_per(1e-3), Ok(20));
    assert_eq!(plant.steps_per(1e-4), Ok(2));
    assert_eq!(plant.steps_per(0.0), Ok(0));
    // measure() with a short buffer fills what fits.
    let mut short = [DgMeasurement::default(); 2];
    plant.measure(&mut short);
    assert!(short[1].v_od > 300.0);
}

#[test]
fn blow_up_is_an_error_and_poisons_the_plant() {
    // RK4 at 1 ms is far outside its stability region for the 1.1e4 rad/s current loop.
    let mut p = PlantParams::paper_4dg();
    p.step_s = 1e-3;
    assert!(matches!(Plant::new(&p), Err(PlantError::NonFinite { .. })));
    p.settle_s = 0.0;
    let mut plant = Plant::new(&p).unwrap();
    let e = plant.advance(2.0).unwrap_err();
    assert!(matches!(e, PlantError::NonFinite { .. }), "{e}");
    assert_eq!(plant.advance(1e-3).unwrap_err(), e);
}

#[test]
fn invalid_parameters_name_the_key() {
    let key_of = |s: String| match PlantParams::from_toml_str(&s) {
        Err(PlantError::Invalid { key, .. }) => key,
        other => panic!("expected Invalid, got {other:?}"),
    };
    let base = PAPER_PLANT_TOML;
    assert_eq!(
        key_of(base.replacen("kpc = 15.0", "kpc = -15.0", 1)),
        "dg[0].kpc"
    );
    assert_eq!(
        key_of(base.replacen("bus = 4                 # [B] DG4 at bus 4", "bus = 7", 1)),
        "dg[3].bus"
    );
    assert_eq!(
        key_of(base.replacen("step_s = 5.0e-5", "step_s = 0.0", 1)),
        "step_s"
    );
    assert_eq!(
        key_of(base.replacen("to_bus = 3", "to_bus = 2", 1)),
        "line[1].to_bus"
    );
    assert_eq!(
        key_of(base.replacen("v_n_max_v = 450.0", "v_n_max_v = 200.0", 1)),
        "v_n_max_v"
    );
    // Disconnected network.
    assert_eq!(
        key_of(base.replacen("from_bus = 3\nto_bus = 4", "from_bus = 3\nto_bus = 3", 1)),
        "line[2].to_bus"
    );
    // Unknown or missing keys are parse errors that name the key.
    match PlantParams::from_toml_str(&base.replacen("kpc = 15.0", "kpc = 15.0\nkpcc = 1.0", 1)) {
        Err(PlantError::Toml(m)) => assert!(m.contains("kpcc"), "{m}"),
        other => panic!("{other:?}"),
    }
    match PlantParams::from_toml_str(&base.replacen("settle_s = 1.5", "", 1)) {
        Err(PlantError::Toml(m)) => assert!(m.contains("settle_s"), "{m}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn kcl_holds_through_transients() {
    let mut plant = Plant::new(&PlantParams::paper_4dg()).unwrap();
    plant.set_rates(&[3.0, 0.0, -3.0, 0.0], &[0.0, 20.0, 0.0, -20.0]);
    plant.advance(0.5).unwrap();
    assert!(plant.kcl_residual() < 1e-6, "{}", plant.kcl_residual());
}

#[test]
fn plant_can_move_to_another_thread() {
    fn is_send<T: Send>() {}
    is_send::<Plant>();
    is_send::<PlantParams>();
    is_send::<PlantError>();
}

#[test]
fn embeds_as_the_plant_table_of_a_scenario() {
    #[derive(serde::Deserialize)]
    struct Scenario {
        plant: PlantParams,
    }
    let body = PAPER_PLANT_TOML
        .replace("[[bus]]", "[[plant.bus]]")
        .replace("[[dg]]", "[[plant.dg]]")
        .replace("[[line]]", "[[plant.line]]")
        .replace("[[load]]", "[[plant.load]]");
    let s: Scenario = toml::from_str(&format!("[plant]\n{body}")).unwrap();
    s.plant.validate().unwrap();
    assert_eq!(s.plant, PlantParams::paper_4dg());
}

/// The feeder's file has every kind of element; it round-trips through TOML like the 4-DG one.
#[test]
fn the_feeder_round_trips_through_toml() {
    let p = PlantParams::ieee34();
    assert_eq!(PlantParams::from_toml_str(&p.to_toml_string()).unwrap(), p);
    assert_eq!((p.bus_count(), p.dg.len()), (30, 4));
    assert_eq!((p.transformer.len(), p.capacitor.len()), (7, 2));
}
