//! Issue 11's "must show" on a link with transport delay and loss: the paper scenario
//! (Table 1, 20 s, bands on t ≥ 6 s) through the deterministic actuation link of
//! `plant_model::actuation`, in `resync sim` (which lockstep SIL equals byte for byte with the
//! same faults: `tests/tests/delay_lockstep.rs`). Nothing here reads a clock.

use plant_model::actuation::ActuationFaults;
use resync::report::Summary;
use resync::scenario::{Overrides, Scenario};
use resync::sim;
use resync_tests::assert_bands;

/// The link specs of the issue.
const SPECS: [&str; 4] = [
    "delay-periods=1",
    "delay-periods=2",
    "delay-us=200",
    "delay-periods=1,loss=0.1",
];

/// Jittered links (a per-frame delay, uniform in [0, J]), alone, on top of whole periods, and
/// heavier loss: the step horizon's cases (`law.horizon_min_s`, `docs/law.md`).
const JITTER_SPECS: [&str; 5] = [
    "jitter-us=500",
    "jitter-us=1000",
    "delay-periods=1,jitter-us=500",
    "delay-periods=2,jitter-us=1000",
    "delay-periods=1,loss=0.2",
];

fn run(rate_hz: f64, spec: &str, delay_compensation: bool) -> Summary {
    run_with(rate_hz, spec, |s| {
        s.law.delay_compensation = delay_compensation
    })
}

fn run_with(rate_hz: f64, spec: &str, edit: impl FnOnce(&mut Scenario)) -> Summary {
    let mut s = Scenario::paper()
        .with(&Overrides {
            rate_hz: Some(rate_hz),
            ..Default::default()
        })
        .unwrap();
    edit(&mut s);
    let faults: ActuationFaults = spec.parse().unwrap();
    let dir = tempfile::tempdir().unwrap();
    sim::run_faulty(&s, dir.path(), false, faults)
        .unwrap()
        .summary
}

/// freq_dev_max ≤ 0.05 Hz, v_od ∈ [327, 353] V, no clamp event after t = 1 s.
fn assert_tight_bands(s: &Summary, what: &str) {
    assert_bands(s, 0.05, what);
    assert!(
        s.last_clamp_s.map_or(true, |t| t < 1.0),
        "{what}: clamp event at t = {:?} s ({} in all)",
        s.last_clamp_s,
        s.clamp_events
    );
}

#[test]
fn delay_aware_law_holds_the_bands_at_1khz() {
    for spec in SPECS {
        assert_tight_bands(&run(1000.0, spec, true), &format!("1 kHz {spec}"));
    }
}

#[test]
fn delay_aware_law_holds_the_bands_at_10khz() {
    for spec in SPECS {
        assert_tight_bands(&run(10_000.0, spec, true), &format!("10 kHz {spec}"));
    }
}

#[test]
fn delay_aware_law_holds_the_bands_on_a_jittered_link() {
    for spec in JITTER_SPECS {
        assert_tight_bands(&run(1000.0, spec, true), &format!("1 kHz {spec}"));
    }
}

/// The same law with a dead-beat step (a horizon of one period whatever the link:
/// `horizon_min_s = 0`, `horizon_lag_window = 0`) oscillates on a millisecond of jitter: the
/// bands above are the horizon's doing.
#[test]
fn dead_beat_step_loses_the_band_on_a_jittered_link() {
    let s = run_with(1000.0, "jitter-us=1000", |s| {
        s.law.horizon_min_s = 0.0;
        s.law.horizon_lag_window = 0;
    });
    assert!(
        s.freq_dev_max_hz > 0.05 || s.vod_max_v > 353.0 || s.vod_min_v < 327.0,
        "freq_dev_max {} Hz, v_od [{}, {}] V",
        s.freq_dev_max_hz,
        s.vod_min_v,
        s.vod_max_v
    );
}

/// The earlier scheme (`delay_compensation = false`) loses the band with one period of delay:
/// the bands above are the new discretisation's doing.
#[test]
fn earlier_scheme_loses_the_band_with_one_period_of_delay() {
    let s = run(1000.0, "delay-periods=1", false);
    assert!(
        s.freq_dev_max_hz > 0.05 || s.vod_max_v > 353.0 || s.vod_min_v < 327.0,
        "freq_dev_max {} Hz, v_od [{}, {}] V",
        s.freq_dev_max_hz,
        s.vod_min_v,
        s.vod_max_v
    );
}

/// On a clean link the delay-aware law is no worse than the earlier scheme's figures
/// (issue 11: 1 kHz ≤ 0.0104 Hz, spread ≤ 0.1 %, 10 kHz ≤ 0.0063 Hz), and touches no clamp at
/// 1 kHz or 10 kHz, start-up included.
#[test]
fn clean_link_figures_are_no_worse() {
    let s1 = run(1000.0, "", true);
    let old = run(1000.0, "", false);
    assert!(!s1.diverged);
    assert!(s1.freq_dev_max_hz <= 0.0104, "{}", s1.freq_dev_max_hz);
    assert!(s1.freq_dev_max_hz <= old.freq_dev_max_hz + 1e-5);
    assert!(s1.sharing_spread_pct <= 0.1, "{}", s1.sharing_spread_pct);
    assert_eq!(s1.clamp_events, 0, "clamps at {:?}", s1.last_clamp_s);
    let s10 = run(10_000.0, "", true);
    assert!(s10.freq_dev_max_hz <= 0.0063, "{}", s10.freq_dev_max_hz);
    assert_eq!(s10.clamp_events, 0, "clamps at {:?}", s10.last_clamp_s);
}

/// Past the actuator's authority: Table 1's μ_v4 = e^{0.45t} passes rate_max = 2·10⁴ V/s at
/// t = ln(2·10⁴)/0.45 ≈ 22 s. A 30 s run reports it for DG4's voltage loop within a few
/// periods of the crossing (read off the scenario's own attack), and the 20 s run reports none.
#[test]
fn attack_beyond_the_actuator_is_reported_with_time_and_dg() {
    let s = Scenario::paper()
        .with(&Overrides {
            duration_s: Some(30.0),
            ..Default::default()
        })
        .unwrap();
    let attack = s.build_attack();
    let n = s.graph.followers.len();
    let lim = s.law.voltage.rate_max;
    let mut mu = vec![(0.0, 0.0); n];
    let h = s.period_s();
    let crossing = (0..s.steps())
        .map(|k| k as f64 * h)
        .find(|&t| {
            attack.eval(t, &mut mu);
            mu[3].1.abs() >= lim
        })
        .expect("the attack passes the limit within 30 s");
    let dir = tempfile::tempdir().unwrap();
    let sum = sim::run(&s, dir.path(), false).unwrap().summary;
    let e = sum
        .authority_exceeded
        .iter()
        .find(|e| e.dg == 4 && e.which == controller::authority::ActuatorLoop::Voltage)
        .expect("DG4 voltage reported");
    assert!(
        e.t_s >= crossing && e.t_s <= crossing + 0.05,
        "detected at {} s, crossing at {crossing} s",
        e.t_s
    );
    assert!(sum.authority_exceeded.iter().all(|e| e.t_s >= crossing));
    let json = std::fs::read_to_string(dir.path().join("summary.json")).unwrap();
    assert!(json.contains("authority_exceeded"));
    assert!(run(1000.0, "", true).authority_exceeded.is_empty());
}
