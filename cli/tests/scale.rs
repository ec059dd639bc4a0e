//! Issue 15's scale part: the `mesh16` and `mesh64` scenarios (copies of the paper's 4-DG cell,
//! `docs/distributed.md`, "Scale") in `resync sim` within the paper's bands, clean and under
//! Table 1's attacks on every fourth DG; `resync sil --distributed --mode lockstep` with an
//! agent process per DG equal to `sim` byte for byte; and one link carrying them refused.

use resync::scenario::{Overrides, Scenario};
use resync_tests::bands::assert_bands;
use resync_tests::run::one_at_a_time;
use std::path::Path;
use std::process::Command;

const RESYNC: &str = env!("CARGO_BIN_EXE_resync");

fn sim(name: &str, o: Overrides, dir: &Path) -> resync::report::Summary {
    let s = Scenario::load(name).unwrap().with(&o).unwrap();
    resync::sim::run(&s, dir, false).unwrap().summary
}

/// 64 DGs, 10 s of plant time: the constant (5–8 s) and polynomial (8–12 s) windows of Table 1
/// on DGs 1, 5, …, 61, the bands assessed from 6 s (1 s after the attacks start), as the paper
/// scenario's. (20 s, the exponential window too, is the documented command.)
#[test]
fn mesh64_holds_the_paper_bands_clean_and_under_table1_on_every_fourth_dg() {
    let dir = tempfile::tempdir().unwrap();
    for (attack, what) in [
        (Some(plant_model::attack::Preset::None), "mesh64, no attack"),
        (None, "mesh64, Table 1 on every fourth DG"),
    ] {
        let o = Overrides {
            attack,
            duration_s: Some(10.0),
            log_every: Some(10),
            ..Default::default()
        };
        let s = sim("mesh64", o, dir.path());
        assert_eq!(s.steps, 10_000, "{what}");
        assert_bands(&s, 0.05, what);
        assert!(
            s.sharing_spread_pct <= 1.0,
            "{what}: {}",
            s.sharing_spread_pct
        );
        assert_eq!(s.clamp_events, 0, "{what}");
        if attack.is_none() {
            assert_eq!(s.attack, "table1-every4");
            // The attacks reached the law: φ grew on the attacked DGs.
            assert!(s.phi_f_max > 1.0 && s.phi_v_max > 1.0, "{what}: {s:?}");
        }
    }
}

/// Runs `resync ARGS --out DIR --no-plots`, which must succeed.
fn resync(args: &[&str], out: &Path) {
    resync_tests::run::resync_ok(RESYNC, args, out);
}

/// One agent process per DG in lockstep, against `sim` of the same scenario and duration.
fn lockstep_equals_sim(scenario: &str, duration: &str, agents: usize) {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let (sim, dist) = (dir.path().join("sim"), dir.path().join("dist"));
    let common = ["--scenario", scenario, "--duration", duration];
    resync(&[&["sim"][..], &common].concat(), &sim);
    resync(
        &[&["sil", "--distributed", "--mode", "lockstep"][..], &common].concat(),
        &dist,
    );
    let a = std::fs::read(sim.join("timeseries.csv")).unwrap();
    let b = std::fs::read(dist.join("timeseries.csv")).unwrap();
    let rows = a.iter().filter(|&&c| c == b'\n').count();
    let periods = (duration.parse::<f64>().unwrap() * 1000.0).round() as usize;
    assert_eq!(rows, 1 + periods, "a whole run");
    assert!(
        a == b,
        "{scenario}: the merged CSV differs from resync sim's"
    );
    let s = resync_tests::run::summary_json(&dist);
    let list = s["agents"].as_array().unwrap();
    assert_eq!(list.len(), agents);
    for a in list {
        let life = &a["lives"][0];
        assert_eq!(life["exit"]["code"], 0, "{a}");
        // Each agent connected to its graph neighbours only (2 or 3 of them here).
        let connect = life["mesh"]["connect"].as_array().unwrap();
        assert!((2..=3).contains(&connect.len()), "{a}");
        assert!(life["process"]["max_rss_kib"].as_u64().unwrap() > 0, "{a}");
        // It stayed past its last step until the plant answered its last frame (the cycle that
        // took the answer at least): no neighbour was left waiting on a message of it.
        assert!(
            life["cycles"]["finishing_cycles"].as_u64().unwrap() >= 1,
            "{a}"
        );
    }
}

#[test]
fn mesh16_lockstep_with_16_agents_equals_sim_byte_for_byte() {
    lockstep_equals_sim("mesh16", "1", 16);
}

/// 64 agent processes and the twin with 64 links on the CI machine: a short run (200 periods;
/// the run that did not end, before the agents stayed for the plant's last answer, did not at
/// this length either). Some 2 minutes of wall time on this loaded 2-core machine.
#[test]
fn mesh64_lockstep_with_64_agents_equals_sim_byte_for_byte() {
    lockstep_equals_sim("mesh64", "0.2", 64);
}

#[test]
fn one_link_refuses_more_dgs_than_its_frame_carries() {
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(RESYNC)
        .args([
            "sil",
            "--scenario",
            "mesh16",
            "--duration",
            "0.1",
            "--no-plots",
        ])
        .arg("--out")
        .arg(dir.path())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("graph.followers") && err.contains("at most 10"),
        "{err}"
    );
    assert!(err.contains("--distributed"), "{err}");
}
