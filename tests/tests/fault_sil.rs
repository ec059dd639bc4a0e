//! `resync sil --faults`: the fault injector (`hil_bridge::fault::FaultyTransport`) on the
//! controller's link, against the bundled emulator over loopback.
//!
//! - Lockstep, paper scenario, `loss=0.1,dup=0.01,reorder=0.02,jitter-us=2000`: the 1 kHz bands
//!   hold; more, the run is byte for byte the clean run (lockstep resends, the emulator answers
//!   duplicates without advancing, stale answers are ignored), and every injected fault is
//!   accounted for in summary.json `link.faults`, cross-checked against the link's and the
//!   emulator's own counters.
//! - Realtime, `cut=8..8.5`: Holding within 3 periods, FailSafe at `failsafe_after` (100 ms),
//!   recovery after the cut, nothing non-finite anywhere. (In lockstep a cut only stops the
//!   plant's time: the controller resends until the link is back; see docs/reliability.md.)

mod common;

use common::paper_for;
use controller::record::{Direction, RecordReader};
use hil_bridge::fault::FaultSpec;
use hil_bridge::wire::Format;
use resync::cmd::hil::{run_sil, run_sil_with_faults, SilMode};
use resync::scenario::Scenario;
use resync_tests::{assert_bands, json_u64 as u, one_at_a_time, summary_json};
use serde_json::Value;
use std::path::Path;

/// Every value of every datagram in session.rec is finite, and so is every CSV cell.
fn assert_all_finite(dir: &Path) {
    let text = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
    for (i, line) in text.lines().enumerate().skip(1) {
        for cell in line.split(',') {
            let x: f64 = cell.parse().unwrap_or(0.0);
            assert!(x.is_finite(), "timeseries.csv line {i}: {cell}");
            assert!(
                !cell.to_lowercase().contains("nan") && !cell.to_lowercase().contains("inf"),
                "timeseries.csv line {i}: {cell}"
            );
        }
    }
    let f = std::fs::File::open(dir.join("session.rec")).unwrap();
    let mut values = [0f64; 64];
    let mut n = 0;
    for e in RecordReader::new(std::io::BufReader::new(f)).unwrap() {
        let e = e.unwrap();
        let h = Format::OpalAsyncIp.decode(&e.bytes, &mut values).unwrap();
        assert!(
            values[..h.count].iter().all(|v| v.is_finite()),
            "non-finite value in a recorded {:?} frame at {} ns",
            e.direction,
            e.t_ns
        );
        n += 1;
    }
    assert!(n > 1000);
}

#[test]
fn lockstep_under_loss_dup_reorder_jitter_keeps_the_bands_and_counts_every_fault() {
    let _one = one_at_a_time();
    let s = Scenario::paper();
    let (clean, faulty) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    run_sil(&s, SilMode::Lockstep, clean.path(), false).unwrap();
    let spec: FaultSpec = "loss=0.1,dup=0.01,reorder=0.02,jitter-us=2000,seed=7"
        .parse()
        .unwrap();
    let r = run_sil_with_faults(&s, SilMode::Lockstep, faulty.path(), false, Some(spec)).unwrap();
    let sm = &r.summary;
    // The law issue's 1 kHz bands.
    assert_bands(sm, 0.2, "lockstep under loss, dup, reorder and jitter");
    assert_eq!(sm.steps, 20_000);
    // Lockstep keeps the plant's timeline: the faulty run is the clean run, byte for byte.
    let read = |d: &Path| std::fs::read(d.join("timeseries.csv")).unwrap();
    assert!(
        read(clean.path()) == read(faulty.path()),
        "faults changed the lockstep run"
    );

    let j = summary_json(faulty.path());
    let link = &j["link"];
    let f = &link["faults"];
    assert_eq!(u(&f["seed"]), 7);
    for dir in ["tx", "rx"] {
        let d = &f[dir];
        let offered = u(&d["offered"]);
        // Every injected fault is counted, by kind: the rates are those asked for.
        let rate = |k: &str| u(&d[k]) as f64 / offered as f64;
        assert!(
            (0.08..0.12).contains(&rate("lost")),
            "{dir} loss {}",
            rate("lost")
        );
        assert!((0.005..0.015).contains(&rate("duplicated")), "{dir} dup");
        assert!((0.012..0.028).contains(&rate("reordered")), "{dir} reorder");
        assert!(u(&d["delayed"]) > offered / 2, "{dir}: jitter delays most");
        assert!(u(&d["max_delay_ns"]) <= 4_000_000);
        for k in ["corrupted", "truncated", "cut", "queue_full", "oversize"] {
            assert_eq!(u(&d[k]), 0, "{dir}.{k} injected though not asked for");
        }
        // And every datagram is accounted for.
        assert_eq!(
            offered + u(&d["duplicated"]),
            u(&d["released"]) + u(&d["lost"]) + u(&d["queued"]),
            "{dir}: {d}"
        );
    }
    let stats = &link["stats"];
    let cycles = &link["cycles"];
    let emu = &link["emulator"];
    // tx: what the cycle sent (the run's frames, resends, one sync, one final fail-safe) went
    // into the injector; what it released is what the link sent and the emulator read.
    assert_eq!(
        u(&f["tx"]["offered"]),
        u(&cycles["law_steps"]) + u(&cycles["resends"]) + 2
    );
    assert_eq!(u(&f["tx"]["released"]), u(&stats["sent"]));
    assert_eq!(u(&stats["sent"]), u(&emu["link"]["datagrams"]));
    // rx: every datagram the emulator sent reached the link (loopback), and each one the link
    // handed over went into the injector — but for the emulator's answer to the final
    // fail-safe frame, which lands after the cycle stopped reading. Whether that frame left at
    // all is the injector's draw for it (lost, or held by the jitter queue past the end), and
    // which draw it gets depends on how many resends the run took, so both counts occur.
    let (sent, got) = (u(&emu["frames_sent"]), u(&stats["datagrams"]));
    assert!(
        got <= sent && sent - got <= 1,
        "the emulator sent {sent} frames, the link read {got}"
    );
    assert_eq!(
        u(&f["rx"]["offered"]),
        u(&stats["received_ok"]) - u(&stats["superseded"])
    );
    // Lost controller frames were made good by resends the emulator answered unadvanced.
    assert!(u(&cycles["resends"]) > 1000);
    assert!(u(&emu["duplicates_replied"]) > 1000);
    // Every period's frame was applied, up to the run's last one: whether that one reaches the
    // emulator before it stops is the injector's draw (lost with no resend after the end, or
    // held by the jitter queue) and the machine's timing, so 19 999 ± 1 occur.
    let applied = u(&emu["frames_applied"]);
    assert!(
        (19_998..=20_000).contains(&applied),
        "{applied} frames applied"
    );
    assert_eq!(u(&cycles["frames_rejected"]), 0);
    assert_eq!(u(&cycles["outputs_sanitized"]), 0);
}

#[test]
fn realtime_cut_holds_fails_safe_and_recovers() {
    let _one = one_at_a_time();
    let s = paper_for(9.5);
    let dir = tempfile::tempdir().unwrap();
    let spec: FaultSpec = "cut=8..8.5".parse().unwrap();
    let r = run_sil_with_faults(&s, SilMode::Realtime, dir.path(), false, Some(spec)).unwrap();
    assert!(!r.summary.diverged, "{:?}", r.summary.diverged_reason);
    // The run ends at 9.5 s of plant time; the law did not step during the cut (500 periods)
    // nor while recovering (50 ms of healthy frames).
    let last_t = resync_tests::last_row_t(dir.path());
    assert!(
        last_t > 9.49 && last_t < 9.5,
        "the run ended at t = {last_t} s"
    );
    // At most 9 500 − 540 steps; how many fewer depends on how many frames a busy machine
    // let the cycle supersede, so the lower bound only says the law ran.
    assert!(
        (4_750..=8_960).contains(&r.summary.steps),
        "{} law steps",
        r.summary.steps
    );
    // The one long pause of the law is the cut plus the recovery, 500 + 50 ms of wall time;
    // in the law's time (the plant's) a few ms less when the twin missed periods meanwhile
    // (seen: 0.547 s), so at least the cut's 500 periods.
    let csv = std::fs::read_to_string(dir.path().join("timeseries.csv")).unwrap();
    let ts: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    let longest = ts.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
    assert!(
        (0.5..=0.75).contains(&longest),
        "the law's longest pause was {longest} s"
    );
    assert_eq!(r.summary.nonfinite_law_values, 0);
    assert_eq!(r.summary.nonfinite_frames, 0);
    let j = summary_json(dir.path());
    // The plant's first frame after the cut echoes the last frame it took before it: ours,
    // 500 frames ago, and accepted.
    assert_eq!(u(&j["link"]["cycles"]["foreign_echoes"]), 0);
    let f = &j["link"]["faults"];
    // The injector's clock is CLOCK_MONOTONIC; the transitions are relative to the run's start,
    // the record's time origin.
    let rec = std::fs::File::open(dir.path().join("session.rec")).unwrap();
    let start = controller::record::RecordReader::new(std::io::BufReader::new(rec))
        .unwrap()
        .header()
        .start_mono_ns;
    let t0 = (u(&f["t0_ns"]) - start) as f64 * 1e-9;
    let (cut0, cut1) = (t0 + 8.0, t0 + 8.5);
    // Both directions were cut (about 500 datagrams each; how many exactly depends on how
    // often the cycle ran in the window), and no plant frame reached the cycle inside it.
    for dir in ["tx", "rx"] {
        let c = u(&f[dir]["cut"]);
        assert!((100..=700).contains(&c), "{dir}.cut = {c}");
    }
    let tr = j["watchdog"]["transitions"].as_array().unwrap();
    let find = |from: &str, to: &str, after: f64| {
        tr.iter()
            .find(|t| t["from"] == from && t["to"] == to && t["t"].as_f64().unwrap() >= after)
            .unwrap_or_else(|| panic!("no {from} → {to} after {after}: {tr:?}"))
    };
    let period = s.period_s();
    let hold = find("normal", "holding", cut0 - period);
    let fail = find("holding", "fail_safe", cut0);
    let back = find("fail_safe", "normal", cut0);
    let t = |v: &Value| v["t"].as_f64().unwrap();
    let silent = |v: &Value| -> f64 {
        v["reason"]
            .as_str()
            .unwrap()
            .trim_start_matches("link silent ")
            .trim_end_matches(" ms")
            .parse()
            .unwrap()
    };
    // Holding within 3 periods of the cut (the first cycle after 3 periods of silence; one
    // period of slack for the wake-up).
    let rel: Vec<(f64, &Value, &Value)> = tr
        .iter()
        .map(|x| (t(x) - cut0, &x["to"], &x["reason"]))
        .collect();
    assert!(
        t(hold) >= cut0 - period && t(hold) <= cut0 + 4.0 * period + 0.5e-3,
        "Holding at {} s from the cut: {rel:?}",
        t(hold) - cut0
    );
    assert!((3.0..=4.5).contains(&silent(hold)), "{}", silent(hold));
    // FailSafe at failsafe_after = 100 ms, still inside the cut.
    assert!((100.0..=102.0).contains(&silent(fail)), "{}", silent(fail));
    assert!(t(fail) < cut1);
    // Recovery after the cut: recover_after (50 ms) of healthy frames after the link is back.
    assert!(
        t(back) >= cut1 + 0.049,
        "recovered at {} (cut ends {cut1})",
        t(back)
    );
    assert!(t(back) <= cut1 + 0.2);
    // No other FailSafe: the link was healthy outside the cut.
    assert_eq!(u(&j["watchdog"]["counts"]["failsafes"]), 1);
    // The emulator's own watchdog saw the controller fall silent and come back.
    let emu = &j["link"]["emulator"];
    assert_eq!(u(&emu["watchdog_trips"]), 1);
    assert_eq!(u(&emu["watchdog_recoveries"]), 1);
    // The controller told the plant it was in fail-safe once the link was back.
    assert!(u(&emu["failsafe_frames"]) > 0);
    assert_all_finite(dir.path());
    // Fail-safe frames in the record: zero rates, mode 2, during the fail-safe state.
    let f = std::fs::File::open(dir.path().join("session.rec")).unwrap();
    let reader = RecordReader::new(std::io::BufReader::new(f)).unwrap();
    let mut values = [0f64; 64];
    let mut failsafe_frames = 0;
    for e in reader {
        let e = e.unwrap();
        let h = Format::OpalAsyncIp.decode(&e.bytes, &mut values).unwrap();
        // Since the run's start, as the transitions' times.
        let at = e.t_ns as f64 * 1e-9;
        assert!(
            e.direction == Direction::ControllerToPlant || at < cut0 || at >= cut1,
            "a plant frame at {at} inside the cut"
        );
        if e.direction != Direction::ControllerToPlant {
            continue;
        }
        if values[h.count - 1] == 2.0 && at > t(fail) && at < t(back) {
            failsafe_frames += 1;
            assert!(values[2..h.count - 1].iter().all(|v| *v == 0.0));
        }
    }
    assert!(failsafe_frames >= 400, "{failsafe_frames}");

    // The record replays bit for bit through Holding, FailSafe and recovery, and the replayed
    // watchdog makes the same link-state transitions at the same times.
    let out = tempfile::tempdir().unwrap();
    let rep = resync::cmd::replay::replay(
        &s,
        &dir.path().join("session.rec"),
        out.path(),
        resync::cmd::replay::ReplayClocking::Auto,
    )
    .unwrap();
    assert!(rep.identical, "{rep:?}");
    // (`t` to the nanosecond: summary.json's text parses back within an ulp.)
    let link_states = |v: &[Value]| -> Vec<(i64, Value, Value, Value)> {
        v.iter()
            .filter(|t| t["to"] != "degraded" && t["to"] != "on_time")
            .map(|t| {
                (
                    (t["t"].as_f64().unwrap() * 1e9).round() as i64,
                    t["from"].clone(),
                    t["to"].clone(),
                    t["reason"].clone(),
                )
            })
            .collect()
    };
    assert_eq!(link_states(tr), link_states(&rep.transitions));
    assert!(
        std::fs::read(dir.path().join("session.rec")).unwrap()
            == std::fs::read(out.path().join("session.rec")).unwrap()
    );
}
