//! `resync run` against a plant that speaks villas-binary as VILLASnode's RT-LAB asynchronous
//! process does (`villas_peer.py`, written from `docs/protocol.md` and `opalrt/README.md`):
//! the header sequence is VILLAS's own send counter, the message's source index is its send
//! ID, stamps are CLOCK_REALTIME, counters travel as integer signals and the model's seq
//! crosses 2²⁴ during the run. Model steps that never arrive must be counted from the seq
//! slot and from t_sim (issue 12, items 10–13 and 16).
use controller::record::{Direction, RecordReader};
use hil_bridge::wire::Format;
use resync_tests::{peer_lab, peer_report};
use std::process::Stdio;

#[test]
fn resync_run_counts_what_a_villas_plant_really_sends() {
    let Some(lab) = peer_lab("format = \"villas-binary\"\ndev_id = 7\npeer_id = 3") else {
        return;
    };
    // The peer binds first and waits for the controller's first frame, so none is lost.
    let peer = lab
        .peer("villas_peer.py", 700)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let status = lab
        .controller(env!("CARGO_BIN_EXE_resync"))
        .status()
        .unwrap();
    let peer = peer.wait_with_output().unwrap();
    assert!(status.success(), "resync run failed");
    let r = peer_report(&peer);

    // Our frames, as the plant read them: well formed, finite, our dev_id as the source index
    // (the RecvID VILLAS routes by), the header sequence our own seq, stamped in real time
    // (CLOCK_REALTIME, not the monotonic clock: within an hour of the peer's), and before the
    // first plant frame a zero-rate frame (Starting: run, FailSafe: fail-safe) whose echo_seq
    // is −1, not 0.
    assert_eq!(
        (r["malformed"].as_u64(), r["finite"].as_bool()),
        (Some(0), Some(true)),
        "{r}"
    );
    assert_eq!(r["sources"], serde_json::json!([7]), "{r}");
    assert_eq!(r["header_is_slot_seq"], true, "{r}");
    assert!(r["stamp_off_s"].as_f64().unwrap() < 3600.0, "{r}");
    assert_eq!(r["first"]["echo_seq"], -1, "{r}");
    assert!(
        [1.0, 2.0].contains(&r["first"]["mode"].as_f64().unwrap()),
        "{r}"
    );
    assert_eq!(r["first"]["rates_zero"], true, "{r}");
    // Every frame the plant sent until the run ended was answered, its seq echoed exactly
    // past 2^24 (integer signals).
    let replies = r["echo_ok"].as_u64().unwrap();
    assert!(replies >= 450, "{r}");

    let s = lab.summary();
    let link = &s["link"]["stats"];
    let cycles = &s["link"]["cycles"];
    // The run ended at t_sim 0.5 s (model step 500), after the skipped steps 100..104 and 250:
    // six steps lost, seen in the seq slot although VILLAS's header counter has no gap, and
    // six plant periods missed, seen in t_sim.
    assert_eq!(link["seq"]["lost"], 6, "{link}");
    assert_eq!(cycles["plant_periods_missed"], 6, "{cycles}");
    assert_eq!(
        link["header_seq_differs"], link["received_ok"],
        "every header is VILLAS's own counter: {link}"
    );
    // The message from send ID 9 is dropped and counted; of the two-message datagram the
    // first message is the frame (taking the second would have jumped seq by 1000 and made
    // every later frame stale).
    assert_eq!(link["source_mismatch"], 1, "{link}");
    assert_eq!(link["villas_extra_messages"], 1, "{link}");
    assert_eq!(link["seq"]["stale"], 0, "{link}");
    assert_eq!(link["seq"]["duplicated"], 0, "{link}");
    // One-way delays from the plant's stamps: one per frame taken, against our real-time
    // clock (a monotonic one would be decades off; the receipt time is the poll's, read just
    // before the drain, so on one host a delay may read a few µs below 0).
    let one_way = &link["one_way"];
    assert_eq!(one_way["samples"], link["received_ok"], "{link}");
    for k in ["min_ns", "max_ns"] {
        assert!(one_way[k].as_i64().unwrap().abs() < 1_000_000_000, "{link}");
    }
    assert_eq!(cycles["frames_rejected"], 0, "{cycles}");

    // session.rec holds the datagrams exactly as on the wire, not re-encoded: VILLAS's header
    // counter (from 1000), its source index and stamps, both messages of the two-message
    // datagram; and our frames with our dev_id and our stamps.
    let f = std::fs::File::open(lab.out.join("session.rec")).unwrap();
    let reader = RecordReader::new(std::io::BufReader::new(f)).unwrap();
    assert_eq!(reader.header().format, "villas-binary");
    let (mut plant, mut ours, mut pairs) = (0u64, 0u64, 0u64);
    let mut v = [0.0; 64];
    for e in reader.map(Result::unwrap) {
        let h = Format::VillasBinary.decode(&e.bytes, &mut v).unwrap();
        assert!(h.ts.is_some_and(|t| t.sec > 0), "stamped: {h:?}");
        match e.direction {
            Direction::PlantToController => {
                plant += 1;
                assert!(h.seq.unwrap() >= 1000 && h.source == 3, "{h:?}");
                pairs += u64::from(h.messages == 2);
            }
            Direction::ControllerToPlant => {
                ours += 1;
                assert_eq!(h.source, 7, "{h:?}");
            }
        }
    }
    // One record per frame the cycle took: every decoded one but those a newer overtook.
    let took = link["received_ok"].as_u64().unwrap() - link["superseded"].as_u64().unwrap();
    assert_eq!(plant, took);
    assert_eq!(pairs, 1);
    assert_eq!(ours, link["sent"].as_u64().unwrap());
}
