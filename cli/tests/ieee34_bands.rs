//! The IEEE 34-bus feeder issue's "must show" runs, end to end through the library: the
//! paper's law on the paper's own plant (`ieee34`, Table 1, 20 s at 1 kHz), the conventional
//! law failing under the exponential attacks, and the HIL case (`ieee34-hil`) over the wire in
//! lockstep, equal to `sim` byte for byte.

use controller::law::LawKind;
use plant_model::attack::Preset;
use resync::cmd::hil::{run_sil, SilMode};
use resync::scenario::{Overrides, Scenario};
use resync::sim;
use std::path::Path;

fn run(name: &str, o: Overrides, dir: &Path) -> resync::report::Summary {
    let s = Scenario::load(name).unwrap().with(&o).unwrap();
    sim::run(&s, dir, false).unwrap().summary
}

/// The paper's containment band, at the inverter terminal (v_od).
fn assert_contained(s: &resync::report::Summary) {
    assert!(
        s.vod_min_v >= 330.0 && s.vod_max_v <= 350.0,
        "v_od [{}, {}] V outside 330–350 V",
        s.vod_min_v,
        s.vod_max_v
    );
}

#[test]
fn resilient_table1_on_the_feeder_meets_the_paper_bands() {
    let dir = tempfile::tempdir().unwrap();
    let s = run("ieee34", Overrides::default(), dir.path());
    assert!(!s.diverged, "{:?}", s.diverged_reason);
    assert_eq!(s.steps, 20_000);
    assert!(
        s.freq_dev_max_hz <= 0.05,
        "freq_dev_max_hz {}",
        s.freq_dev_max_hz
    );
    assert!(
        s.sharing_spread_pct <= 1.0,
        "sharing_spread_pct {}",
        s.sharing_spread_pct
    );
    assert_contained(&s);
    assert!(!s.clamp_saturated);
}

#[test]
fn conventional_law_on_the_feeder_fails_under_the_exponential_attacks() {
    let dir = tempfile::tempdir().unwrap();
    let s = run(
        "ieee34",
        Overrides {
            law: Some(LawKind::Conventional),
            attack: Some(Preset::ExpOnly),
            ..Default::default()
        },
        dir.path(),
    );
    assert!(
        s.freq_dev_max_hz > 0.5 && s.vod_max_v > 360.0,
        "the conventional law held on the feeder: {s:?}"
    );
}

#[test]
fn the_hil_case_in_lockstep_equals_sim_and_meets_the_bands_from_5_5_s() {
    let _one = resync_tests::one_at_a_time();
    let s = Scenario::load("ieee34-hil").unwrap();
    assert_eq!((s.duration_s, s.report.assess_from_s), (10.0, 5.5));
    assert_eq!(s.attack.preset, Some(Preset::ExpOnly));
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let sim = sim::run(&s, a.path(), false).unwrap().summary;
    let sil = run_sil(&s, SilMode::Lockstep, b.path(), false)
        .unwrap()
        .summary;
    let read = |d: &Path| std::fs::read(d.join("timeseries.csv")).unwrap();
    assert!(
        read(a.path()) == read(b.path()),
        "lockstep SIL differs from sim"
    );
    assert_eq!(sil.steps, 10_000);
    assert!(
        sim.freq_dev_max_hz <= 0.05,
        "freq_dev_max_hz {}",
        sim.freq_dev_max_hz
    );
    assert!(sim.sharing_spread_pct <= 1.0);
    assert_contained(&sim);
}
