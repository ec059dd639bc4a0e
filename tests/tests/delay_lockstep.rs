//! Lockstep SIL through the emulator's deterministic actuation link (`EmuConfig.actuation`,
//! `resync sil --mode lockstep --faults delay-periods=…`) equals `resync sim --faults` with the
//! same spec byte for byte, and holds issue 11's bands: so the sim tests of
//! `controller/tests/delay_bands.rs` stand for lockstep too.

use plant_model::actuation::ActuationFaults;
use resync::cmd::hil::run_sil_lockstep_actuation;
use resync::scenario::Scenario;
use std::path::Path;

/// The delayed, lossy, fractional and jittered specs of the issue, 20 s each (one SIL at a time: SIL
/// runs pin SCHED_FIFO threads to CPUs 0 and 1).
#[test]
fn lockstep_with_actuation_faults_equals_sim_byte_for_byte() {
    let s = Scenario::paper();
    for spec in [
        "delay-periods=1,loss=0.1",
        "delay-us=200",
        "delay-periods=2",
        "delay-periods=1,jitter-us=500",
    ] {
        let faults: ActuationFaults = spec.parse().unwrap();
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let sim = resync::sim::run_faulty(&s, a.path(), false, faults)
            .unwrap()
            .summary;
        let r = run_sil_lockstep_actuation(&s, b.path(), false, faults).unwrap();
        let read = |d: &Path| std::fs::read(d.join("timeseries.csv")).unwrap();
        assert_eq!(r.summary.steps, 20_000, "{spec}");
        assert!(
            read(a.path()) == read(b.path()),
            "{spec}: lockstep differs from sim"
        );
        assert!(
            sim.freq_dev_max_hz <= 0.05,
            "{spec}: {}",
            sim.freq_dev_max_hz
        );
        assert!(
            r.summary.vod_min_v >= 327.0 && r.summary.vod_max_v <= 353.0,
            "{spec}: v_od [{}, {}]",
            r.summary.vod_min_v,
            r.summary.vod_max_v
        );
        assert_eq!(r.summary.clamp_events, 0, "{spec}");
        let j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(b.path().join("summary.json")).unwrap())
                .unwrap();
        let emu = &j["link"]["emulator"];
        assert!(emu["frames_applied"].as_u64().unwrap() >= 20_000, "{spec}");
    }
}
