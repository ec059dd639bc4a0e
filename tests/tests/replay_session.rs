//! `resync replay`: record a SIL run, replay its session.rec through the firmware cycle
//! offline, compare (copper-rs's determinism test: record, replay, compare byte for byte).

mod common;

use common::paper_for;
use controller::record::{Direction, RecordReader, RecordWriter};
use hil_bridge::wire::Format;
use resync::cmd::hil::{run_sil, run_sil_with_faults, SilMode};
use resync::cmd::replay::{replay, ReplayClocking};
use resync_tests::one_at_a_time;
use std::path::Path;

fn read(d: &Path, f: &str) -> Vec<u8> {
    std::fs::read(d.join(f)).unwrap()
}

#[test]
fn lockstep_run_under_faults_replays_bit_for_bit() {
    let _one = one_at_a_time();
    let s = paper_for(5.0);
    let (run, out) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    // Faults make the record interesting: resends, stale answers ignored, frames lost.
    let spec = "loss=0.05,dup=0.02,reorder=0.02,seed=11".parse().unwrap();
    run_sil_with_faults(&s, SilMode::Lockstep, run.path(), false, Some(spec)).unwrap();
    let rec = run.path().join("session.rec");
    let r = replay(&s, &rec, out.path(), ReplayClocking::Auto).unwrap();
    assert_eq!(r.clocking, "lockstep");
    assert!(r.identical, "{r:?}");
    assert_eq!(r.law_steps, 5000);
    assert_eq!(r.matched, r.controller_frames);
    assert!(
        r.controller_frames > 5000,
        "resends are in the record: {r:?}"
    );
    assert_eq!(r.telemetry_dropped, 0);
    // The replay's own record and series equal the run's, byte for byte.
    assert!(read(run.path(), "session.rec") == read(out.path(), "session.rec"));
    assert!(read(run.path(), "timeseries.csv") == read(out.path(), "timeseries.csv"));
}

#[test]
fn realtime_run_replays_bit_for_bit() {
    let _one = one_at_a_time();
    let s = paper_for(3.0);
    let (run, out) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let res = run_sil(&s, SilMode::Realtime, run.path(), false).unwrap();
    let dropped = res.summary.link.as_ref().unwrap()["telemetry_dropped"]
        .as_u64()
        .unwrap();
    assert_eq!(dropped, 0, "the record is complete");
    let r = replay(
        &s,
        &run.path().join("session.rec"),
        out.path(),
        ReplayClocking::Auto,
    )
    .unwrap();
    assert_eq!(r.clocking, "onframe");
    assert!(r.identical, "{r:?}");
    assert_eq!(r.law_steps, res.summary.steps);
    assert!(read(run.path(), "session.rec") == read(out.path(), "session.rec"));
    assert!(read(run.path(), "timeseries.csv") == read(out.path(), "timeseries.csv"));
}

#[test]
fn a_changed_plant_frame_is_found() {
    let _one = one_at_a_time();
    let s = paper_for(2.0);
    let (run, out) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    run_sil(&s, SilMode::Lockstep, run.path(), false).unwrap();
    // Rewrite the record with dg1.v_od of the 1000th plant frame 0.1 V higher.
    let f = std::fs::File::open(run.path().join("session.rec")).unwrap();
    let reader = RecordReader::new(std::io::BufReader::new(f)).unwrap();
    let header = reader.header().clone();
    let tampered = run.path().join("tampered.rec");
    let mut w = RecordWriter::new(
        std::io::BufWriter::new(std::fs::File::create(&tampered).unwrap()),
        &header,
    )
    .unwrap();
    let mut plant = 0;
    let mut values = [0f64; 64];
    let mut bytes = [0u8; 1024];
    let mut tampered_at = 0u64;
    for (i, e) in reader.enumerate() {
        let e = e.unwrap();
        let mut b = e.bytes.clone();
        if e.direction == Direction::PlantToController {
            plant += 1;
            if plant == 1000 {
                let h = Format::OpalAsyncIp.decode(&e.bytes, &mut values).unwrap();
                values[4] += 0.1; // seq, t_sim, echo_seq, dg1.omega, dg1.v_od
                let n = Format::OpalAsyncIp
                    .encode(h.seq.unwrap(), h.source, &values[..h.count], &mut bytes)
                    .unwrap();
                b = bytes[..n].to_vec();
                tampered_at = i as u64;
            }
        }
        w.write_raw(e.t_ns, e.direction, &b).unwrap();
    }
    w.finish().unwrap();
    let r = replay(&s, &tampered, out.path(), ReplayClocking::Auto).unwrap();
    assert!(!r.identical);
    assert!(r.mismatched > 0, "{r:?}");
    let m = r.first_mismatch.unwrap();
    // The first difference is the controller's answer to that very frame.
    assert_eq!(m.entry, tampered_at + 1, "{m:?}");
    assert_eq!(m.recorded[0], m.replayed[0], "same frame number");
}
