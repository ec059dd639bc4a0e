//! `[attack] at`: μ added by the plant (the twin, default) or by the controller (the twin then
//! adds none). In lockstep both reach the actuator as the same u + μ at the same period, so
//! the two runs write the same timeseries.csv, byte for byte.

use plant_model::attack::AttackSite;
use resync::cmd::hil::{run_sil, SilMode};
use resync::scenario::{Overrides, Scenario};
use resync_tests::run::{one_at_a_time, summary_json};

#[test]
fn the_attack_added_by_the_controller_equals_the_one_added_by_the_plant() {
    let _one = one_at_a_time();
    // Table 1 starts at 5 s: a second of attack in both polynomial and constant windows.
    let plant_side = Scenario::paper()
        .with(&Overrides {
            duration_s: Some(6.5),
            ..Default::default()
        })
        .unwrap();
    let mut ctrl_side = plant_side.clone();
    ctrl_side.attack.at = AttackSite::Controller;
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let ra = run_sil(&plant_side, SilMode::Lockstep, a.path(), false).unwrap();
    let rb = run_sil(&ctrl_side, SilMode::Lockstep, b.path(), false).unwrap();
    assert_eq!(ra.summary.steps, 6500);
    assert_eq!(rb.summary.steps, 6500);
    assert_eq!(summary_json(a.path())["attack_at"], "plant");
    assert_eq!(summary_json(b.path())["attack_at"], "controller");
    let csv = |d: &std::path::Path| std::fs::read(d.join("timeseries.csv")).unwrap();
    assert!(csv(a.path()) == csv(b.path()), "the two sites differ");
    // And the attack did act: φ grew past its initial value.
    assert!(rb.summary.phi_f_max > 1.0, "{}", rb.summary.phi_f_max);
}

#[test]
fn the_attack_site_is_read_from_the_scenario() {
    let text = resync::scenario::PAPER_SCENARIO_TOML.replacen(
        "preset = \"table1\"",
        "preset = \"table1\"\nat = \"controller\"",
        1,
    );
    let s = Scenario::from_toml(&text, "t", None).unwrap();
    assert_eq!(s.attack.at, AttackSite::Controller);
    let bad = resync::scenario::PAPER_SCENARIO_TOML.replacen(
        "preset = \"table1\"",
        "preset = \"table1\"\nat = \"wire\"",
        1,
    );
    let e = Scenario::from_toml(&bad, "t", None).unwrap_err();
    assert_eq!(e.key, "attack.at", "{e}");
}
