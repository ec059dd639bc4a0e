//! End to end over real UDP on loopback: the firmware (`run_firmware`, the code path of
//! `resync run` and `resync sil`) against `op5650-emu` in a thread.

mod common;

use common::{paper_for, run_setup};
use controller::firmware::Clocking;
use hil_bridge::link::LinkConfig;
use hil_bridge::wire::Format;
use op5650_emu::{EmuConfig, EmuMode, EmuReport, Emulator};
use resync::cmd::hil::{run_firmware, run_sil, SilMode};
use resync::scenario::Scenario;
use resync_tests::{assert_bands, free_port, one_at_a_time, stop_flag, summary_json};
use std::net::{SocketAddr, UdpSocket};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// An emulator thread serving `s` at `emu`, talking to the controller at `ctrl`.
fn emulator(
    s: &Scenario,
    mode: EmuMode,
    emu: SocketAddr,
    ctrl: SocketAddr,
) -> (Arc<AtomicBool>, JoinHandle<EmuReport>) {
    let mut cfg = EmuConfig::new(
        s.plant.clone(),
        LinkConfig::new(emu, ctrl, Format::OpalAsyncIp),
    );
    cfg.attack = s.attack.clone();
    cfg.period_s = s.period_s();
    cfg.mode = mode;
    let e = Emulator::open(&cfg).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    (stop, std::thread::spawn(move || e.run(&stop2)))
}

fn assert_no_nonfinite(dir: &Path) {
    for f in ["timeseries.csv", "summary.json"] {
        let text = std::fs::read_to_string(dir.join(f)).unwrap().to_lowercase();
        assert!(
            !text.contains("nan") && !text.contains("inf"),
            "{f} holds a non-finite value"
        );
    }
}

#[test]
fn lockstep_sil_equals_sim_byte_for_byte() {
    let _one = one_at_a_time();
    let s = Scenario::paper();
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    resync::sim::run(&s, a.path(), false).unwrap();
    let r = run_sil(&s, SilMode::Lockstep, b.path(), false).unwrap();
    let read = |d: &Path| std::fs::read(d.join("timeseries.csv")).unwrap();
    assert_eq!(r.summary.steps, 20_000);
    assert!(
        read(a.path()) == read(b.path()),
        "lockstep SIL differs from sim"
    );
    let j = summary_json(b.path());
    for key in ["link", "watchdog", "timing"] {
        assert!(j.get(key).is_some(), "summary.json lacks {key}");
    }
    for key in [
        "wake_p50_us",
        "wake_p99_us",
        "wake_max_us",
        "cycle_p99_us",
        "overruns",
    ] {
        assert!(j["timing"].get(key).is_some(), "timing lacks {key}");
    }
    assert!(j["watchdog"]["transitions"].is_array());
}

#[test]
fn realtime_sil_meets_the_1khz_bands() {
    let _one = one_at_a_time();
    let s = Scenario::paper();
    let dir = tempfile::tempdir().unwrap();
    let r = run_sil(&s, SilMode::Realtime, dir.path(), false).unwrap();
    assert_bands(&r.summary, 0.2, "realtime SIL at 1 kHz");
    // The law's time is the plant's: the run covers 20 s of it, and a frame that came too late
    // for its period (rare on loopback) is a period without a law step.
    assert_plant_time_covered(dir.path(), 20.0);
    assert!(
        (19_500..=20_000).contains(&r.summary.steps),
        "{}",
        r.summary.steps
    );
    assert_no_nonfinite(dir.path());
}

/// Silence of a `reason` like "link silent 3.500 ms", in ms.
fn silent_ms(reason: &str) -> f64 {
    reason
        .trim_start_matches("link silent ")
        .trim_end_matches(" ms")
        .parse()
        .unwrap()
}

#[test]
fn emulator_killed_then_restarted_holding_failsafe_recovery() {
    let _one = one_at_a_time();
    let s = paper_for(3.0);
    let (ctrl, emu) = (free_port(), free_port());
    let dir = tempfile::tempdir().unwrap();
    let (stop_a, a) = emulator(&s, EmuMode::Realtime, emu, ctrl);
    let su = run_setup(
        &s,
        ctrl,
        emu,
        Clocking::OnFrame { resend: false },
        dir.path(),
    );
    let s2 = s.clone();
    let fw = std::thread::spawn(move || run_firmware(&s2, su, stop_flag()));
    std::thread::sleep(Duration::from_millis(1000));
    // "Kill": the emulator stops answering and its socket closes.
    stop_a.store(true, Ordering::SeqCst);
    let report_a = a.join().unwrap();
    assert!(report_a.frames_applied > 100);
    std::thread::sleep(Duration::from_millis(400));
    // Restart on the same address: its sequence starts again from 0.
    let (stop_b, b) = emulator(&s, EmuMode::Realtime, emu, ctrl);
    let result = fw.join().unwrap().unwrap();
    stop_b.store(true, Ordering::SeqCst);
    b.join().unwrap();

    let j = summary_json(dir.path());
    let tr = j["watchdog"]["transitions"].as_array().unwrap();
    let is = |i: usize, from: &str, to: &str| tr[i]["from"] == from && tr[i]["to"] == to;
    let fail = (0..tr.len())
        .find(|&i| is(i, "holding", "fail_safe"))
        .expect("no FailSafe transition");
    // The Holding that led to it (a brief Holding earlier in the run, on a late frame, may
    // have come and gone), and the recovery after it.
    let hold = (0..fail)
        .rev()
        .find(|&i| is(i, "normal", "holding"))
        .expect("no Holding transition");
    let back = (fail..tr.len())
        .find(|&i| is(i, "fail_safe", "normal"))
        .expect("no recovery");
    // Holding within 3 periods of silence (one period of slack for the wake-up), FailSafe at
    // failsafe_after = 100 ms.
    let h = silent_ms(tr[hold]["reason"].as_str().unwrap());
    assert!((3.0..=4.5).contains(&h), "Holding after {h} ms of silence");
    let f = silent_ms(tr[fail]["reason"].as_str().unwrap());
    assert!(
        (100.0..=102.0).contains(&f),
        "FailSafe after {f} ms of silence"
    );
    let dt = tr[fail]["t"].as_f64().unwrap() - tr[hold]["t"].as_f64().unwrap();
    assert!(
        (0.0950..=0.0985).contains(&dt),
        "Holding → FailSafe took {dt} s"
    );
    assert!(tr[back]["reason"]
        .as_str()
        .unwrap()
        .starts_with("healthy frames"));
    assert!(
        j["link"]["cycles"]["plant_restarts"].as_u64().unwrap() >= 1,
        "restart not detected"
    );
    assert!(j["link"]["stats"]["seq"]["restarts"].as_u64().unwrap() >= 1);
    // The run covered 3 s of plant frames (the outage has none, and the restarted plant's
    // time counts on from where the law's was); the law did not step while it was Holding,
    // FailSafe or recovering.
    assert_plant_time_covered(dir.path(), 3.0);
    assert!(
        (2_500..3_000).contains(&result.summary.steps),
        "{} law steps",
        result.summary.steps
    );
    assert_no_nonfinite(dir.path());
}

#[test]
fn foreign_datagrams_during_a_lockstep_run_are_counted_and_change_nothing() {
    let _one = one_at_a_time();
    let s = paper_for(6.0);
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    resync::sim::run(&s, a.path(), false).unwrap();
    let (ctrl, emu) = (free_port(), free_port());
    let (stop_e, e) = emulator(&s, EmuMode::Lockstep, emu, ctrl);
    // A foreign sender: valid-looking frames from another port, and garbage.
    let done = Arc::new(AtomicBool::new(false));
    let done2 = done.clone();
    let hostile = std::thread::spawn(move || {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut frame = [0u8; 8 + 8 * 27];
        let values = [1e308f64; 27];
        let len = Format::OpalAsyncIp
            .encode(5, 1, &values, &mut frame)
            .unwrap();
        let mut sent = 0u64;
        while !done2.load(Ordering::SeqCst) && sent < 20_000 {
            let _ = sock.send_to(&frame[..len], ctrl);
            let _ = sock.send_to(&[0xff; 13], ctrl);
            sent += 2;
            std::thread::sleep(Duration::from_micros(500));
        }
        sent
    });
    let su = run_setup(&s, ctrl, emu, Clocking::OnFrame { resend: true }, b.path());
    let r = run_firmware(&s, su, stop_flag()).unwrap();
    done.store(true, Ordering::SeqCst);
    let sent = hostile.join().unwrap();
    stop_e.store(true, Ordering::SeqCst);
    e.join().unwrap();
    let j = summary_json(b.path());
    let foreign = j["link"]["stats"]["foreign"].as_u64().unwrap();
    assert!(
        sent > 0 && foreign > 0,
        "foreign datagrams sent {sent}, counted {foreign}"
    );
    assert!(foreign <= sent);
    assert_eq!(r.summary.steps, 6000);
    let read = |d: &Path| std::fs::read(d.join("timeseries.csv")).unwrap();
    assert!(
        read(a.path()) == read(b.path()),
        "foreign traffic changed the run"
    );
}

/// The last CSV row is within the last 10 ms of `duration` s of law time.
fn assert_plant_time_covered(dir: &Path, duration: f64) {
    let t = resync_tests::last_row_t(dir);
    assert!(
        t > duration - 0.01 && t < duration,
        "the run ended at t = {t} s, not in the last period of {duration} s"
    );
}
