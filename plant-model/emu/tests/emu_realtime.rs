//! Realtime: frames flow at the configured rate; when the controller goes silent the
//! model-side watchdog zeroes the rates (setpoints hold), a refused frame does not revive it,
//! valid frames do. Assertions are on counters and values, never on wall-clock bounds.

mod emu_common;

use std::time::{Duration, Instant};

use emu_common::{start, Frame, TestCtrl};
use op5650_emu::{EmuMode, ExitReason, MODE_FAILSAFE, MODE_RUN};

const H: f64 = 1e-3;

fn setpoints(ctrl: &TestCtrl, f: &Frame) -> Vec<(u64, u64)> {
    ctrl.dg(f)
        .iter()
        .map(|m| (m.omega_n.to_bits(), m.v_n.to_bits()))
        .collect()
}

fn next(ctrl: &mut TestCtrl) -> Frame {
    ctrl.recv(Duration::from_secs(10))
        .expect("the emulator keeps sending")
}

/// Receive until `count` consecutive frames carry identical setpoints; returns them.
fn until_frozen(ctrl: &mut TestCtrl, count: usize) -> Vec<(u64, u64)> {
    let deadline = Instant::now() + Duration::from_secs(20);
    let f = next(ctrl);
    let mut last = setpoints(ctrl, &f);
    let mut same = 1;
    while same < count {
        assert!(Instant::now() < deadline, "setpoints never froze");
        let f = next(ctrl);
        let s = setpoints(ctrl, &f);
        if s == last {
            same += 1;
        } else {
            same = 1;
            last = s;
        }
    }
    last
}

#[test]
fn frames_flow_and_watchdog_zeroes_rates() {
    let mut emu = start(|c| {
        c.mode = EmuMode::Realtime;
        c.period_s = H;
        c.watchdog_after_s = 0.05;
    });
    let ctrl = &mut emu.ctrl;
    let n = ctrl.n_dg;
    let rates = vec![(1.0, 2.0); n];

    // Phase A: answer every plant frame with a run frame, for about 0.3 s.
    let mut seq = 0u32;
    let mut frames = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(300) {
        let f = next(ctrl);
        seq += 1;
        ctrl.send(seq, MODE_RUN, &rates);
        frames.push(f);
    }
    assert!(frames.len() > 10, "frames flow");
    for w in frames.windows(2) {
        assert!(w[1].hdr_seq > w[0].hdr_seq, "plant seq increases");
    }
    for f in &frames {
        // The frame numbered s is sent after s + 1 periods: t_sim = (s + 1)·period exactly.
        assert_eq!(
            ctrl.t_sim(f).to_bits(),
            ((f.hdr_seq + 1) as f64 * H).to_bits(),
            "t_sim of frame {}",
            f.hdr_seq
        );
        assert_eq!(ctrl.plant.seq(&f.values), f.hdr_seq);
    }
    let first = ctrl.dg(&frames[0])[0];
    let last = ctrl.dg(frames.last().unwrap())[0];
    assert!(last.omega_n > first.omega_n, "the rates were applied");
    assert!(last.v_n > first.v_n);
    let echoed: Vec<f64> = frames.iter().map(|f| ctrl.echo_raw(f)).collect();
    assert_eq!(
        echoed[0], -1.0,
        "no controller frame taken before the first reply"
    );
    assert!(echoed.iter().any(|&e| e >= 1.0));

    // Phase B: silence. The watchdog fires, the setpoints stop moving.
    let frozen = until_frozen(ctrl, 20);
    // A refused frame does not revive the rates.
    let len = ctrl.ctrl.len;
    let mut v = vec![0.0; len];
    seq += 1;
    ctrl.ctrl.write(&mut v, seq, None, MODE_RUN, &rates);
    v[ctrl.ctrl.dg[0].u_f] = f64::NAN;
    ctrl.send_values(seq, &v);
    for _ in 0..20 {
        let f = next(ctrl);
        assert_eq!(setpoints(ctrl, &f), frozen, "a NaN frame was applied");
    }

    // Phase C: the controller comes back; the setpoints move again.
    let mut moved = false;
    for _ in 0..200 {
        let f = next(ctrl);
        seq += 1;
        ctrl.send(seq, MODE_RUN, &rates);
        if setpoints(ctrl, &f) != frozen {
            moved = true;
            break;
        }
    }
    assert!(moved, "rates resumed after valid frames");

    let (_, r) = emu.stop_and_join();
    assert_eq!(r.exit, ExitReason::Stopped);
    assert_eq!(r.watchdog_trips, 1);
    assert_eq!(r.watchdog_recoveries, 1);
    assert!(r.watchdog_periods >= 40, "{}", r.watchdog_periods);
    assert_eq!(r.rejected, 1);
    assert_eq!(r.rejected_nonfinite, 1);
    assert!(r.frames_applied > 10 && r.frames_applied <= u64::from(seq));
    assert_eq!(r.frames_sent, r.periods);
    assert_eq!(r.final_time_s.to_bits(), (r.periods as f64 * H).to_bits());
    assert_eq!(r.link.sent, r.frames_sent);
}

/// Sync and fail-safe frames feed the watchdog but hold the rates at zero.
#[test]
fn sync_and_failsafe_hold_setpoints() {
    let mut emu = start(|c| c.mode = EmuMode::Realtime);
    let ctrl = &mut emu.ctrl;
    let n = ctrl.n_dg;
    let rates = vec![(1.0, 2.0); n];
    let mut seq = 0;
    let mut sps = Vec::new();
    for i in 0..120 {
        let f = next(ctrl);
        seq += 1;
        let mode = if i < 60 { 0.0 } else { 2.0 };
        ctrl.send(seq, mode, &rates);
        sps.push(setpoints(ctrl, &f));
    }
    assert!(sps.windows(2).all(|w| w[0] == w[1]), "setpoints moved");
    let (_, r) = emu.stop_and_join();
    assert_eq!(r.frames_applied, 0);
    assert!(r.sync_frames > 0 && r.failsafe_frames > 0);
    assert_eq!(r.watchdog_trips, 0);
}

/// A tripped port closes again on a `run` frame only: a controller that comes back in
/// fail-safe commands no rates, so its DGs' secondary inputs stay open and the attack the
/// model injects there does not move their setpoints until the controller runs.
#[test]
fn a_tripped_port_stays_open_through_failsafe_frames_until_a_run_frame() {
    use plant_model::attack::{Channel, Shape, Signal};
    let mut emu = start(|c| {
        c.mode = EmuMode::Realtime;
        c.period_s = H;
        c.watchdog_after_s = 0.02;
        // 50 V/s on the paper plant's four voltage inputs from t = 0: ū = μ moves V_n 0.05 V a period.
        c.attack.signals = (1..=4)
            .map(|dg| Signal {
                dg,
                channel: Channel::V,
                from: 0.0,
                to: f64::INFINITY,
                shape: Shape::Constant { b: 50.0 },
            })
            .collect();
    });
    let ctrl = &mut emu.ctrl;
    let n = ctrl.n_dg;
    let zero = vec![(0.0, 0.0); n];
    let mut seq = 0u32;
    // Armed by run frames (zero rates: the attack alone moves the setpoints).
    for _ in 0..20 {
        next(ctrl);
        seq += 1;
        ctrl.send(seq, MODE_RUN, &zero);
    }
    // Silence: the watchdog opens the inputs; the setpoints hold against the attack.
    let frozen = until_frozen(ctrl, 20);
    // The controller is back, in fail-safe: every frame valid and taken, none closes the port.
    for _ in 0..100 {
        let f = next(ctrl);
        assert_eq!(
            setpoints(ctrl, &f),
            frozen,
            "a fail-safe frame closed the port"
        );
        seq += 1;
        ctrl.send(seq, MODE_FAILSAFE, &zero);
    }
    // Its first run frame closes it: the attack acts again.
    let mut moved = false;
    for _ in 0..200 {
        let f = next(ctrl);
        if setpoints(ctrl, &f) != frozen {
            moved = true;
            break;
        }
        seq += 1;
        ctrl.send(seq, MODE_RUN, &zero);
    }
    assert!(moved, "a run frame closed the port");
    let (_, r) = emu.stop_and_join();
    assert_eq!(r.watchdog_trips, 1);
    assert_eq!(r.watchdog_recoveries, 1);
    assert!(r.failsafe_frames >= 90, "{}", r.failsafe_frames);
}
