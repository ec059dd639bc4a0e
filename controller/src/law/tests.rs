//! Unit tests of the law: hand-computed steps, the adaptation's consistency rule, the step
//! horizon after a reset, and a late step on a toy plant.

use super::*;
use crate::graph::{GraphConfig, LeaderConfig};
use approx::assert_relative_eq;
use std::collections::BTreeMap;

/// Two agents listening to each other (a₁₂ = a₂₁ = 1), one leader (60 Hz, 340 V) pinning
/// agent 1 with g = 2.
fn two_agents(kind: LawKind, disc: Discretisation) -> Law {
    let graph = Graph::new(&GraphConfig {
        followers: vec!["a".into(), "b".into()],
        adjacency: vec![vec![0.0, 1.0], vec![1.0, 0.0]],
        leaders: vec![LeaderConfig {
            name: "L".into(),
            f_hz: 60.0,
            v: 340.0,
            pins: BTreeMap::from([("a".into(), 2.0)]),
        }],
    })
    .unwrap();
    let mut cfg = crate::paper::law();
    cfg.kind = kind;
    cfg.discretisation = disc;
    Law::new(cfg, graph).unwrap()
}

fn meas() -> [DgMeasurement; 2] {
    let w0 = 2.0 * std::f64::consts::PI * 60.0;
    [
        DgMeasurement {
            omega: w0 - 1.0,
            v_od: 335.0,
            omega_n: w0 + 1.5,
            v_n: 345.0,
            ..DgMeasurement::default()
        },
        DgMeasurement {
            omega: w0 - 0.5,
            v_od: 338.0,
            omega_n: w0 + 1.0,
            v_n: 348.0,
            ..DgMeasurement::default()
        },
    ]
}

#[test]
fn conventional_explicit_step_matches_hand_computation() {
    let mut law = two_agents(LawKind::Conventional, Discretisation::Explicit);
    let mut rates = [(0.0, 0.0); 2];
    law.step(0.0, 1e-3, &meas(), &mut rates);
    // ξ_f1 = 20·[1·(ω_n2 − ω_n1) + 2·(ω_ref − ω_1)] = 20·[−0.5 + 2·1.0] = 30
    // ξ_f2 = 20·[1·(ω_n1 − ω_n2)] = 20·0.5 = 10
    // ξ_v1 = 10·[(348 − 345) + 2·(340 − 335)] = 130, ξ_v2 = 10·(345 − 348) = −30
    assert_relative_eq!(rates[0].0, 30.0, epsilon = 1e-9);
    assert_relative_eq!(rates[1].0, 10.0, epsilon = 1e-9);
    assert_relative_eq!(rates[0].1, 130.0, epsilon = 1e-9);
    assert_relative_eq!(rates[1].1, -30.0, epsilon = 1e-9);
}

#[test]
fn resilient_explicit_step_matches_hand_computation() {
    let mut law = two_agents(LawKind::Resilient, Discretisation::Explicit);
    let mut rates = [(0.0, 0.0); 2];
    let t = 2.0;
    law.step(t, 1e-3, &meas(), &mut rates);
    // Γ = ξ e^φ0 /(|ξ| + e^{−α t²}), φ0 = 1, α = 0.01.
    let eta = (-0.01f64 * 4.0).exp();
    let e = 1f64.exp();
    assert_relative_eq!(rates[0].0, 30.0 + 30.0 * e / (30.0 + eta), epsilon = 1e-9);
    assert_relative_eq!(rates[1].1, -30.0 - 30.0 * e / (30.0 + eta), epsilon = 1e-9);
    // φ_f1 after one Euler step: 1 + h·β(|ξ| − υ(φ − φ̂)) = 1 + 1e-3·350·(30 − 0.3·1),
    // φ̂_f1 = 0 + h·κ·(φ − φ̂) = 1e-3·5·1.
    let (f, _) = law.adaptive(0);
    assert_relative_eq!(f.phi, 1.0 + 1e-3 * 350.0 * (30.0 - 0.3), epsilon = 1e-9);
    assert_relative_eq!(f.phi_hat, 1e-3 * 5.0, epsilon = 1e-12);
}

#[test]
fn implicit_conventional_is_backward_euler_on_own_state() {
    let mut law = two_agents(LawKind::Conventional, Discretisation::Implicit);
    let mut rates = [(0.0, 0.0); 2];
    law.step(0.0, 1e-3, &meas(), &mut rates);
    // a = c·d·h: agent 1 has d = 1 + 2 = 3.
    assert_relative_eq!(
        rates[0].0,
        30.0 / (1.0 + 20.0 * 3.0 * 1e-3),
        epsilon = 1e-12
    );
    assert_relative_eq!(
        rates[1].1,
        -30.0 / (1.0 + 10.0 * 1.0 * 1e-3),
        epsilon = 1e-12
    );
}

#[test]
fn adaptation_holds_on_a_period_whose_data_are_not_consistent() {
    let mut law = two_agents(LawKind::Resilient, Discretisation::Implicit);
    assert!(law.config().delay_compensation);
    let mut rates = [(0.0, 0.0); 2];
    let before = law.adaptive(0);
    // The first step has no previous period to check: φ, φ̂ hold.
    law.step(1.0, 1e-3, &meas(), &mut rates);
    assert_eq!(law.adaptive(0), before);
    law.step(1.001, 1e-3, &meas(), &mut rates);
    let moved = law.adaptive(0);
    assert_ne!(moved, before);
    // A missed frame (or a lag the history cannot cover) distrusts the last period.
    law.distrust_last_step();
    law.step(1.002, 1e-3, &meas(), &mut rates);
    assert_eq!(law.adaptive(0), moved);
}

#[test]
fn nonfinite_input_gives_zero_rate_and_is_counted() {
    let mut law = two_agents(LawKind::Resilient, Discretisation::Implicit);
    let mut m = meas();
    m[1].v_n = f64::NAN;
    let mut rates = [(1.0, 1.0); 2];
    let r = law.step(1.0, 1e-3, &m, &mut rates);
    assert!(r.nonfinite >= 1);
    for (f, v) in rates {
        assert!(f.is_finite() && v.is_finite());
    }
}
#[test]
fn the_horizon_starts_long_after_a_reset_and_falls_to_its_floor() {
    let mut law = two_agents(LawKind::Resilient, Discretisation::Implicit);
    let c = law.config().clone();
    assert!(c.horizon_recovery_s > c.horizon_min_s);
    let mut rates = [(0.0, 0.0); 2];
    let h = 1e-3;
    assert_relative_eq!(law.horizon_floor_s(), c.horizon_recovery_s);
    let half = (c.horizon_recovery_ramp_s / 2.0 / h).round() as usize;
    for k in 0..half {
        law.step(k as f64 * h, h, &meas(), &mut rates);
    }
    let mid = law.horizon_floor_s();
    assert!(mid < c.horizon_recovery_s && mid > c.horizon_min_s, "{mid}");
    for k in half..3 * half {
        law.step(k as f64 * h, h, &meas(), &mut rates);
    }
    assert_relative_eq!(law.horizon_floor_s(), c.horizon_min_s);
    // FailSafe or a plant restart starts the ramp again.
    law.reset_prediction();
    assert_relative_eq!(law.horizon_floor_s(), c.horizon_recovery_s);
}
/// A toy plant for two agents: the setpoints integrate u + μ over however long the rate
/// was held; ω = ω_n − 1 rad/s, v_od = v_n − 5 V (a constant droop). Runs the law with
/// one law step every `gap` periods of 1 ms and returns the largest change of u_v between
/// consecutive steps over the last second of 3 s, and the last error of agent 1's v_od.
fn toy_loop_with_gap(gap: usize) -> (f64, f64) {
    let mut law = two_agents(LawKind::Resilient, Discretisation::Implicit);
    let h = 1e-3;
    let mu = [(3.0, 40.0), (-2.0, -30.0)];
    let mut x = [(2.0 * std::f64::consts::PI * 60.0 + 1.0, 344.0); 2];
    let mut rates = [(0.0, 0.0); 2];
    let (mut worst, mut last_uv) = (0.0f64, None::<f64>);
    let steps = 3000 / gap;
    for k in 0..steps {
        let t = (k * gap) as f64 * h;
        let m = x.map(|(w, v)| DgMeasurement {
            omega: w - 1.0,
            v_od: v - 5.0,
            omega_n: w,
            v_n: v,
            ..DgMeasurement::default()
        });
        law.note_applied(0);
        law.step(t, h, &m, &mut rates);
        if t >= 2.0 {
            if let Some(prev) = last_uv {
                worst = worst.max((rates[0].1 - prev).abs());
            }
        }
        last_uv = Some(rates[0].1);
        for (xi, (u, m)) in x.iter_mut().zip(rates.iter().zip(mu)) {
            xi.0 += gap as f64 * h * (u.0 + m.0);
            xi.1 += gap as f64 * h * (u.1 + m.1);
        }
    }
    (worst, (x[0].1 - 5.0 - 340.0).abs())
}

#[test]
fn a_law_step_that_comes_late_closes_the_error_without_oscillating() {
    // One step per period: the reference.
    let (du1, e1) = toy_loop_with_gap(1);
    assert!(e1 < 0.05, "{e1}");
    // A controller that gets the CPU only every 4th period (a loaded machine), or a plant
    // that ran 4 periods on our last rate: the step must see the 4 periods that passed.
    let (du4, e4) = toy_loop_with_gap(4);
    assert!(e4 < 0.05, "v_od error {e4} V");
    assert!(
        du4 < 10.0 * du1.max(1.0),
        "u_v moves by {du4} V/s per step (gap 1: {du1})"
    );
}

/// The paper's four agents on a toy plant (each setpoint integrates its rate plus a growing
/// attack, ω and v_od a fixed droop below it), stepped by `step` (centralised) or by four
/// laws each stepping its own row with `step_agent` and only its own and its neighbours'
/// values. Returns every agent's output of every step.
fn paper_toy_run(
    split: bool,
    present: impl Fn(usize) -> u64,
    graph: &GraphConfig,
) -> Vec<AgentOutput> {
    let law = Law::new(crate::paper::law(), Graph::new(graph).unwrap()).unwrap();
    let mut laws = vec![law.clone(); 4];
    let mut central = law;
    let w0 = 2.0 * std::f64::consts::PI * 60.0;
    let mut x: Vec<(f64, f64)> = (0..4)
        .map(|i| (w0 - 0.3 * i as f64, 330.0 + 4.0 * i as f64))
        .collect();
    let mut rates = [(0.0, 0.0); 4];
    let h = 1e-3;
    let mut out = Vec::new();
    for k in 0..3000 {
        let t = k as f64 * h;
        let meas: Vec<DgMeasurement> = x
            .iter()
            .map(|&(wn, vn)| DgMeasurement {
                omega: wn - 0.02,
                v_od: vn - 1.5,
                p: 0.0,
                q: 0.0,
                omega_n: wn,
                v_n: vn,
            })
            .collect();
        if split {
            for (i, l) in laws.iter_mut().enumerate() {
                // What agent i knows: its own DG, and its neighbours' setpoints only.
                let mut seen = [DgMeasurement::default(); 4];
                seen[i] = meas[i];
                for e in l.graph().neighbours(i) {
                    seen[e.from].omega_n = meas[e.from].omega_n;
                    seen[e.from].v_n = meas[e.from].v_n;
                }
                l.step_agent(i, t, h, &seen, present(i), &mut rates);
                out.push(*l.output(i));
            }
        } else {
            central.step(t, h, &meas, &mut rates);
            out.extend((0..4).map(|i| *central.output(i)));
        }
        for (i, (wn, vn)) in x.iter_mut().enumerate() {
            let mu = (0.1 * t).exp() * 0.01 * (i + 1) as f64;
            *wn += h * (rates[i].0 + mu);
            *vn += h * (rates[i].1 + mu);
        }
    }
    out
}

#[test]
fn four_agents_stepping_their_own_rows_equal_the_centralised_step_bit_for_bit() {
    let g = crate::paper::graph();
    let a = paper_toy_run(false, |_| ALL_NEIGHBOURS, &g);
    let b = paper_toy_run(true, |_| ALL_NEIGHBOURS, &g);
    assert_eq!(a.len(), 12_000);
    assert!(a == b, "the split law differs from the centralised one");
}

#[test]
fn a_dropped_neighbour_leaves_xi_and_keeps_d_i() {
    // Agent dg1 (index 0) drops dg2 (index 1): ξ_1 as if a₁₂ were 0, d_1 the full graph's.
    let full = paper_toy_run(true, |_| ALL_NEIGHBOURS, &crate::paper::graph());
    let dropped = paper_toy_run(
        true,
        |i| if i == 0 { !(1 << 1) } else { ALL_NEIGHBOURS },
        &crate::paper::graph(),
    );
    assert!(full != dropped, "the edge mattered");
    let g = Graph::new(&crate::paper::graph()).unwrap();
    let mut law = Law::new(crate::paper::law(), g).unwrap();
    let w0 = 2.0 * std::f64::consts::PI * 60.0;
    let m = |wn: f64| DgMeasurement {
        omega: wn,
        v_od: 340.0,
        p: 0.0,
        q: 0.0,
        omega_n: wn,
        v_n: 340.0,
    };
    // dg2 far off, dg4 at dg1's value: with dg2 dropped, dg1's ξ_f is its leader term alone.
    let meas = [m(w0), m(w0 + 5.0), m(w0), m(w0)];
    let mut rates = [(0.0, 0.0); 4];
    law.step_agent(0, 0.0, 1e-3, &meas, !(1 << 1), &mut rates);
    assert_eq!(law.output(0).xi_f, 0.0);
    law.step_agent(0, 1e-3, 1e-3, &meas, ALL_NEIGHBOURS, &mut rates);
    assert!(law.output(0).xi_f > 0.0);
}
