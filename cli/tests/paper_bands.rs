//! The law issue's "must show" runs of `resync sim`, end to end through the library: the
//! paper scenario, its bands, the conventional failure and the explicit discretisation's.

use controller::law::{Discretisation, LawKind};
use plant_model::attack::Preset;
use resync::scenario::{Overrides, Scenario};
use resync::sim;
use resync_tests::assert_bands;
use std::path::Path;

fn run(o: Overrides, dir: &Path) -> resync::report::Summary {
    let s = Scenario::paper().with(&o).unwrap();
    sim::run(&s, dir, false).unwrap().summary
}

/// No file of a run holds a non-finite number.
fn assert_files_finite(dir: &Path) {
    let csv = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
    let json = std::fs::read_to_string(dir.join("summary.json")).unwrap();
    for text in [&csv, &json] {
        let lower = text.to_lowercase();
        assert!(
            !lower.contains("nan") && !lower.contains("inf"),
            "non-finite value written"
        );
    }
    let rows = csv.lines().skip(1).count();
    assert!(rows > 0);
    for line in csv.lines().skip(1).step_by(997) {
        for v in line.split(',') {
            assert!(v.parse::<f64>().unwrap().is_finite());
        }
    }
}

#[test]
fn resilient_table1_implicit_1khz_meets_the_bands() {
    let dir = tempfile::tempdir().unwrap();
    let s = run(Overrides::default(), dir.path());
    assert_bands(&s, 0.2, "resilient, table 1, implicit, 1 kHz");
    assert!(!s.clamp_saturated);
    assert_eq!(s.steps, 20_000);
    assert_files_finite(dir.path());
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    for key in [
        "law",
        "attack",
        "rate_hz",
        "duration_s",
        "assess_from_s",
        "freq_dev_max_hz",
        "freq_dev_rms_last5s_hz",
        "vod_min_v",
        "vod_max_v",
        "sharing_spread_pct",
        "phi_f_max",
        "phi_v_max",
        "clamp_events",
        "nonfinite_law_values",
        "nonfinite_frames",
        "diverged",
        "scenario",
        "resync_version",
        "started_at",
        "predict_actuation",
        "covered_s",
        "interrupted",
        "realtime_factor",
    ] {
        assert!(json.get(key).is_some(), "summary.json lacks {key}");
    }
}

#[test]
fn resilient_table1_implicit_10khz_meets_the_tighter_bands() {
    let dir = tempfile::tempdir().unwrap();
    let s = run(
        Overrides {
            rate_hz: Some(10_000.0),
            log_every: Some(10),
            ..Default::default()
        },
        dir.path(),
    );
    assert!(!s.diverged);
    assert!(
        s.freq_dev_max_hz <= 0.1,
        "freq_dev_max_hz {}",
        s.freq_dev_max_hz
    );
    assert!(
        s.sharing_spread_pct <= 10.0,
        "sharing_spread_pct {}",
        s.sharing_spread_pct
    );
}

#[test]
fn conventional_exp_only_fails_as_the_paper_says() {
    let dir = tempfile::tempdir().unwrap();
    let s = run(
        Overrides {
            law: Some(LawKind::Conventional),
            attack: Some(Preset::ExpOnly),
            ..Default::default()
        },
        dir.path(),
    );
    assert!(
        s.freq_dev_max_hz > 0.5 || s.vod_min_v < 320.0 || s.vod_max_v > 360.0 || s.diverged,
        "conventional law held: {s:?}"
    );
    assert_files_finite(dir.path());
}

#[test]
fn explicit_1khz_is_reported_without_a_crash_or_a_nonfinite_value() {
    let dir = tempfile::tempdir().unwrap();
    let s = run(
        Overrides {
            discretisation: Some(Discretisation::Explicit),
            ..Default::default()
        },
        dir.path(),
    );
    assert!(
        s.diverged || s.clamp_saturated,
        "explicit step neither diverged nor saturated: {s:?}"
    );
    assert_files_finite(dir.path());
}

#[test]
fn the_run_is_deterministic() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let o = Overrides {
        duration_s: Some(6.0),
        ..Default::default()
    };
    run(o.clone(), a.path());
    run(o, b.path());
    let read = |d: &Path| std::fs::read(d.join("timeseries.csv")).unwrap();
    assert_eq!(read(a.path()), read(b.path()));
}

#[test]
fn plant_step_h_and_h_over_4_agree_within_0_1_percent() {
    // The closed loop through 9 s: primary + secondary start-up, the constant attacks and the
    // first second of the polynomial ones.
    let o = Overrides {
        duration_s: Some(9.0),
        ..Default::default()
    };
    let coarse = Scenario::paper().with(&o).unwrap();
    let mut fine = coarse.clone();
    fine.plant.step_s /= 4.0;
    let (da, db) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    sim::run(&coarse, da.path(), false).unwrap();
    sim::run(&fine, db.path(), false).unwrap();
    let load = |d: &Path| std::fs::read_to_string(d.join("timeseries.csv")).unwrap();
    let (a, b) = (load(da.path()), load(db.path()));
    let header: Vec<&str> = a.lines().next().unwrap().split(',').collect();
    let cols: Vec<usize> = (0..header.len())
        .filter(|&c| header[c].ends_with("_f_hz") || header[c].ends_with("_vod"))
        .collect();
    assert_eq!(cols.len(), 8);
    let mut worst = 0.0f64;
    for (la, lb) in a.lines().skip(1).zip(b.lines().skip(1)) {
        let va: Vec<f64> = la.split(',').map(|v| v.parse().unwrap()).collect();
        let vb: Vec<f64> = lb.split(',').map(|v| v.parse().unwrap()).collect();
        assert_eq!(va[0], vb[0]);
        for &c in &cols {
            worst = worst.max(((va[c] - vb[c]) / vb[c]).abs());
        }
    }
    assert!(worst <= 1e-3, "largest relative difference {worst}");
}
