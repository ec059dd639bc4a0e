//! `resync run` against a peer that is not `op5650-emu`: `peer.py`, a few lines of Python
//! speaking opal-asyncip as an OP5650's AsyncIP block does, with a toy plant. It also sends a
//! malformed datagram, a NaN frame and a frame from a foreign port; each must be counted, none
//! may reach the law, and every reply must be well-formed and finite.
use resync_tests::{peer_lab, peer_report};

#[test]
fn resync_run_serves_a_python_opal_asyncip_peer() {
    // The peer is paced by our replies, so its plant time runs at the round trip's pace, not
    // the wall clock's: on a busy machine it pauses for milliseconds and then runs ahead. With
    // the default watchdog, pauses restarted FailSafe's 50 ms (wall-clock) recovery count and
    // the run's 500 plant periods went by in FailSafe (seen with two CPU hogs: 248 and 511
    // fail-safe replies). This test is about the peer's wire, not the watchdog's timing
    // (`fault_sil` and `e2e_sil` test that): a pause of up to 20 periods is not silence here,
    // and 10 ms of healthy frames end FailSafe.
    let Some(lab) = peer_lab(
        "format = \"opal-asyncip\"\n\n[watchdog]\nhold_after_periods = 20\nrecover_after_ms = 10.0",
    ) else {
        return;
    };
    let mut controller = lab
        .controller(env!("CARGO_BIN_EXE_resync"))
        .spawn()
        .unwrap();
    let peer = lab.peer("peer.py", 700).output().unwrap();
    let status = controller.wait().unwrap();
    assert!(status.success(), "resync run failed");
    let report = peer_report(&peer);
    assert_eq!(report["finite"], true, "{report}");
    assert_eq!(report["bad_length"], 0, "{report}");
    let replies = report["replies"].as_u64().unwrap();
    assert!(replies >= 450, "{report}");
    // Replies answer the frame just sent, except around the rejected and foreign frames and
    // while the controller is in FailSafe before the peer starts (below).
    assert!(
        report["echo_ok"].as_u64().unwrap() >= replies - 20,
        "{report}"
    );
    // FailSafe frames (mode 2) only until the recovery, then normal ones (mode 1), and the one
    // fail-safe frame the controller sends when it stops, if the peer was still reading.
    let runs: Vec<(String, u64)> = report["mode_runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r[0].as_str().unwrap().to_owned(), r[1].as_u64().unwrap()))
        .collect();
    assert!(
        runs.len() == 2 || runs.get(2..) == Some(&[("2".to_owned(), 1)][..]),
        "{report}"
    );
    assert_eq!(
        (runs[0].0.as_str(), runs[1].0.as_str()),
        ("2", "1"),
        "{report}"
    );
    assert!(runs[1].1 >= 400, "{report}");

    let s = lab.summary();
    let link = &s["link"]["stats"];
    assert!(
        link["malformed"]["bad_msg_len"].as_u64().unwrap()
            + link["malformed"]["length_mismatch"].as_u64().unwrap()
            >= 1,
        "{link}"
    );
    assert!(link["foreign"].as_u64().unwrap() >= 1, "{link}");
    assert_eq!(
        s["link"]["cycles"]["frames_rejected"], 1,
        "the NaN frame: {}",
        s["link"]["cycles"]
    );
    // On-frame, the law's time is the peer's t_sim (= seq · h): the run ends when 500 periods
    // of it have passed; the law does not step while FailSafe recovers (10 ms of frames), and
    // steps on every other period whose frame it took (a busy machine lets the cycle
    // supersede some: those are `plant_periods_missed`).
    let steps = s["steps"].as_u64().unwrap();
    let missed = s["link"]["cycles"]["plant_periods_missed"]
        .as_u64()
        .unwrap();
    assert!(
        (440..500).contains(&(steps + missed)),
        "{steps} law steps, {missed} plant periods missed"
    );
    // The peer starts on the controller's first fail-safe frame (100 ms of silence), and the
    // watchdog returns to Normal once frames have been healthy for 10 ms.
    let tr = s["watchdog"]["transitions"].as_array().unwrap();
    assert!(
        tr.iter()
            .any(|t| t["from"] == "starting" && t["to"] == "fail_safe"),
        "{tr:?}"
    );
    assert!(
        tr.iter()
            .any(|t| t["from"] == "fail_safe" && t["to"] == "normal"),
        "{tr:?}"
    );
    let csv = std::fs::read_to_string(lab.out.join("timeseries.csv"))
        .unwrap()
        .to_lowercase();
    assert!(!csv.contains("nan") && !csv.contains("inf"));
}
