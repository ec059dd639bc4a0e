//! The feeder's elements, each checked at a settled operating point against what it must be
//! physically: a rated load's power against its voltage law (and OpenDSS's switch to constant
//! impedance outside its band), a capacitor bank's reactive power against its reactance, a
//! transformer's voltage ratio and tap, and power conservation through them.

use plant_model::params::{
    base_peak_phase_v, BusParams, BusRef, CapacitorParams, LoadModel, LoadParams, TransformerParams,
};
use plant_model::{DgMeasurement, Plant, PlantParams};

/// One 0.416 kV bus with DG1 of the paper plant on it and nothing else.
fn one_bus() -> PlantParams {
    let mut p = PlantParams::paper_4dg();
    p.dg.truncate(1);
    p.dg[0].bus = BusRef::Name("a".into());
    p.n_bus = 0;
    p.bus = vec![BusParams {
        name: "a".into(),
        kv: 0.416,
    }];
    p.line.clear();
    p.load.clear();
    p.settle_s = 2.0;
    p.load_voltage_tau_s = Some(0.01);
    p.load_vmin_pu = Some(0.5);
    p.load_vmax_pu = Some(1.5);
    // V_n below its paper value: the bus sits some 4 % under 1 pu, so that the voltage laws
    // differ measurably.
    p.dg[0].v_n0_v = 340.0;
    p
}

fn rated(bus: &str, p_w: f64, q_var: f64, model: LoadModel) -> LoadParams {
    LoadParams {
        name: format!("{bus}_{}", model.as_str()),
        bus: BusRef::Name(bus.into()),
        r_ohm: None,
        l_h: None,
        p_w: Some(p_w),
        q_var: Some(q_var),
        model: Some(model),
    }
}

/// Three-phase `(P, Q)` into the branch whose current is state `i` from bus `b`, and the
/// bus's voltage [pu] and the frequency [rad/s].
fn branch_power(plant: &Plant, i: usize, b: usize, kv: f64) -> (f64, f64, f64, f64) {
    let mut v = vec![[0.0; 2]; plant.params().bus_count()];
    plant.bus_voltages(&mut v);
    let [vd, vq] = v[b];
    let (id, iq) = (plant.state()[i], plant.state()[i + 1]);
    let mut m = [DgMeasurement::default()];
    plant.measure(&mut m);
    (
        1.5 * (vd * id + vq * iq),
        1.5 * (vq * id - vd * iq),
        vd.hypot(vq) / base_peak_phase_v(kv),
        m[0].omega,
    )
}

/// The load's current is the first state after the DG's 15.
const LOAD_I: usize = 15;

#[test]
fn rated_loads_follow_their_voltage_law() {
    for (model, exponent) in [
        (LoadModel::Power, 0),
        (LoadModel::Current, 1),
        (LoadModel::Impedance, 2),
    ] {
        let mut p = one_bus();
        p.load.push(rated("a", 30e3, 12e3, model));
        let plant = Plant::new(&p).unwrap();
        let (pw, qv, v, omega) = branch_power(&plant, LOAD_I, 0, 0.416);
        assert!((v - 1.0).abs() > 0.01, "the test needs V off 1 pu, got {v}");
        let (want_p, want_q) = if model == LoadModel::Impedance {
            // An RL branch: its reactance follows the frequency.
            let (r, x) = plant_model::params::rated_impedance(0.416, 30e3, 12e3);
            let x = x * omega / p.omega_b();
            let vll2 = (v * 416.0).powi(2);
            (vll2 * r / (r * r + x * x), vll2 * x / (r * r + x * x))
        } else {
            (30e3 * v.powi(exponent), 12e3 * v.powi(exponent))
        };
        assert!(
            (pw - want_p).abs() < 1e-6 * want_p && (qv - want_q).abs() < 1e-6 * want_q,
            "{model:?} at {v:.4} pu: P {pw} (want {want_p}), Q {qv} (want {want_q})"
        );
    }
}

#[test]
fn a_constant_power_load_below_its_band_is_a_constant_impedance() {
    let mut p = one_bus();
    p.load.push(rated("a", 30e3, 12e3, LoadModel::Power));
    let plant = Plant::new(&p).unwrap();
    let (_, _, v, _) = branch_power(&plant, LOAD_I, 0, 0.416);
    // Put the band's floor above the operating voltage: the load is Z0·vmin² there.
    let vmin = v + 0.02;
    p.load_vmin_pu = Some(vmin);
    let plant = Plant::new(&p).unwrap();
    let (pw, _, v, _) = branch_power(&plant, LOAD_I, 0, 0.416);
    let want = 30e3 * (v / vmin).powi(2);
    assert!(v < vmin);
    assert!((pw - want).abs() < 1e-6 * want, "P {pw}, want {want}");
}

#[test]
fn a_capacitor_bank_delivers_its_rating_through_its_reactor() {
    let mut p = one_bus();
    p.load.push(rated("a", 30e3, 12e3, LoadModel::Impedance));
    p.capacitor.push(CapacitorParams {
        name: "C".into(),
        bus: BusRef::Name("a".into()),
        kvar: 10.0,
        reactor_pct: 7.0,
    });
    let plant = Plant::new(&p).unwrap();
    // The bank's current follows the load's.
    let (pw, qv, v, omega) = branch_power(&plant, LOAD_I + 2, 0, 0.416);
    let r = omega / p.omega_b();
    let want_q = -10e3 * v * v / (1.0 / r - 0.07 * r);
    assert!(
        pw.abs() < 1e-6 * want_q.abs(),
        "a lossless bank draws P {pw}"
    );
    assert!(
        (qv - want_q).abs() < 1e-6 * want_q.abs(),
        "Q {qv}, want {want_q}"
    );
}

#[test]
fn a_transformer_steps_the_voltage_by_its_ratio_and_tap_and_conserves_power() {
    for tap in [1.0, 1.05] {
        let mut p = one_bus();
        p.bus.push(BusParams {
            name: "b".into(),
            kv: 24.9,
        });
        p.transformer.push(TransformerParams {
            name: "T".into(),
            from_bus: BusRef::Name("a".into()),
            to_bus: BusRef::Name("b".into()),
            kv_from: 0.416,
            kv_to: 24.9,
            kva: 50.0,
            r_pct: 1.0,
            x_pct: 5.0,
            tap,
        });
        p.load.push(rated("b", 20e3, 8e3, LoadModel::Power));
        let plant = Plant::new(&p).unwrap();
        let (_, _, va, _) = branch_power(&plant, LOAD_I, 0, 0.416);
        let (p_out, _, vb, _) = branch_power(&plant, LOAD_I + 2, 1, 24.9);
        // Power in on the low side: the transformer's current is state 15, the low side
        // supplies w·i. P_in = P_load + R|i|².
        let w = 24.9 * tap / 0.416;
        let (p_in, i2) = {
            let x = plant.state();
            let mut v = vec![[0.0; 2]; 2];
            plant.bus_voltages(&mut v);
            (
                1.5 * w * (v[0][0] * x[LOAD_I] + v[0][1] * x[LOAD_I + 1]),
                x[LOAD_I].powi(2) + x[LOAD_I + 1].powi(2),
            )
        };
        let r = 0.01 * 24.9e3f64.powi(2) / 50e3;
        assert!(
            (p_in - (p_out + 1.5 * r * i2)).abs() < 1e-6 * p_in,
            "P in {p_in}, out {p_out}, loss {}",
            1.5 * r * i2
        );
        assert!((p_out - 20e3).abs() < 1e-6 * 20e3);
        // |v_b| = tap·|v_a| in pu, less the leakage drop (< 2 % at this loading).
        let drop = tap * va - vb;
        assert!(drop > 0.0 && drop < 0.02, "tap {tap}: {va} pu → {vb} pu");
    }
}
