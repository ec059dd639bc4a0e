//! Plant crash and restart: the `op5650-emu` *process* is killed with SIGKILL in the middle of a
//! run and started again on the same port. The firmware (`run_firmware`, the code path of
//! `resync run`, periodic clocking) must hold, fail safe, detect the restart from the plant's
//! sequence number, re-synchronise and finish its run; `session.rec` shows exactly when.

mod common;

use common::{paper_for, run_setup};
use controller::firmware::Clocking;
use controller::record::{Direction, RecordReader};
use hil_bridge::wire::Format;
use resync::cmd::hil::run_firmware;
use resync_tests::{
    emulator_binary, free_port, json_u64 as u, spawn_emulator, stop_flag, summary_json,
};
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// The emulator process in real time, bound (its `{"listening":…}` line seen).
fn start_emulator(bin: &Path, emu: SocketAddr, ctrl: SocketAddr) -> Child {
    spawn_emulator(Command::new(bin), emu, ctrl, "realtime", Stdio::null())
}

#[test]
fn emulator_sigkilled_and_restarted_is_detected_resynchronised_and_recorded() {
    let bin = emulator_binary();
    let s = paper_for(4.0);
    let (ctrl, emu) = (free_port(), free_port());
    let dir = tempfile::tempdir().unwrap();
    let mut first = start_emulator(&bin, emu, ctrl);
    let setup = run_setup(&s, ctrl, emu, Clocking::Periodic, dir.path());
    let stop = stop_flag();
    let s2 = s.clone();
    let fw = std::thread::spawn(move || run_firmware(&s2, setup, stop));
    std::thread::sleep(Duration::from_millis(1500));
    first.kill().unwrap(); // SIGKILL: no report, no last frame, the socket just goes.
    first.wait().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let mut second = start_emulator(&bin, emu, ctrl);
    let result = fw.join().unwrap().unwrap();
    second.kill().unwrap();
    second.wait().unwrap();

    let j = summary_json(dir.path());
    assert_eq!(
        result.summary.steps, 4000,
        "the run finished after the restart"
    );
    assert!(!result.summary.diverged);
    // Counters: exactly one restart, seen by the link and by the cycle.
    let link = &j["link"];
    assert_eq!(u(&link["stats"]["seq"]["restarts"]), 1);
    assert_eq!(u(&link["cycles"]["plant_restarts"]), 1);
    assert_eq!(u(&link["cycles"]["outputs_sanitized"]), 0);
    assert_eq!(u(&link["cycles"]["nonfinite_events"]), 0);
    assert!(u(&link["cycles"]["cycles_without_frame"]) >= 250);
    // Watchdog: Holding → FailSafe → (restart) → Normal.
    let tr = j["watchdog"]["transitions"].as_array().unwrap();
    let is = |i: usize, from: &str, to: &str| tr[i]["from"] == from && tr[i]["to"] == to;
    let t = |i: usize| tr[i]["t"].as_f64().unwrap();
    // The FailSafe, the Holding that led to it and the recovery after it (a brief Holding on a
    // late frame elsewhere in the run is not this one).
    let fail_i = (0..tr.len())
        .find(|&i| is(i, "holding", "fail_safe"))
        .unwrap_or_else(|| panic!("no holding → fail_safe: {tr:?}"));
    let hold_i = (0..fail_i)
        .rev()
        .find(|&i| is(i, "normal", "holding"))
        .unwrap_or_else(|| panic!("no normal → holding before the FailSafe: {tr:?}"));
    let back_i = (fail_i..tr.len())
        .find(|&i| is(i, "fail_safe", "normal"))
        .unwrap_or_else(|| panic!("no fail_safe → normal after the FailSafe: {tr:?}"));
    let (hold, fail, back) = (t(hold_i), t(fail_i), t(back_i));
    assert!(hold < fail && fail < back);
    assert!((0.0950..=0.0985).contains(&(fail - hold)), "{hold} {fail}");
    assert_eq!(u(&j["watchdog"]["counts"]["failsafes"]), 1);

    // The record shows when: the plant's sequence goes back to 0 exactly once, on a frame of a
    // fresh plant (t_sim near 0), after the FailSafe and 50 ms (recover_after) before Normal.
    let f = std::fs::File::open(dir.path().join("session.rec")).unwrap();
    let reader = RecordReader::new(std::io::BufReader::new(f)).unwrap();
    let mut values = [0f64; 64];
    let mut last: Option<(u32, f64)> = None;
    let mut restarts = vec![];
    let mut gap: f64 = 0.0;
    for e in reader {
        let e = e.unwrap();
        let h = Format::OpalAsyncIp.decode(&e.bytes, &mut values).unwrap();
        assert!(values[..h.count].iter().all(|v| v.is_finite()));
        if e.direction != Direction::PlantToController {
            continue;
        }
        // ns since the record's `start_mono_ns`, the run's start: the origin of the summary's
        // watchdog times too.
        let t = e.t_ns as f64 * 1e-9;
        let seq = h.seq.unwrap();
        if let Some((prev, prev_t)) = last {
            gap = gap.max(t - prev_t);
            if seq < prev {
                restarts.push((t, seq, values[1], prev));
            }
        }
        last = Some((seq, t));
    }
    eprintln!(
        "kill → Holding {hold:.6}, FailSafe {fail:.6} (+{:.1} ms), restart seen {:.6}, Normal \
         {back:.6} (+{:.1} ms after the restart); outage in the record {:.1} ms; {restarts:?}",
        (fail - hold) * 1e3,
        restarts.first().map(|r| r.0).unwrap_or(0.0),
        (back - restarts.first().map(|r| r.0).unwrap_or(0.0)) * 1e3,
        gap * 1e3
    );
    assert_eq!(restarts.len(), 1, "{restarts:?}");
    let (t_restart, seq, t_sim, prev) = restarts[0];
    assert!(prev > 1000, "the first plant had run ({prev} frames)");
    // The first frame of the fresh plant the controller read: a busy machine may have let a
    // few go by in one drain, but its seq and its time agree, and both are near 0.
    assert!(seq <= 10, "a fresh plant counts from 0 (got {seq})");
    assert!(t_sim < 0.0115, "fresh plant time {t_sim}");
    // (The plant stamps each frame with the time after its step: t_sim = (seq + 1)·h.)
    assert!(
        (t_sim - f64::from(seq + 1) * 1e-3).abs() < 1e-9,
        "seq {seq}, t_sim {t_sim}"
    );
    assert!(gap >= 0.3, "the outage is in the record ({gap} s)");
    assert!(
        fail < t_restart && t_restart < back,
        "{fail} {t_restart} {back}"
    );
    assert!(
        back - t_restart >= 0.049,
        "recovered {} s after the restart",
        back - t_restart
    );
}
