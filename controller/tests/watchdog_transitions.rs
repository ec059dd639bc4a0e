//! Watchdog state machine with explicit times: Holding after hold_after, FailSafe after
//! failsafe_after, recovery only after recover_after of healthy frames, rejected frames counted,
//! the transition log; and the supervisor thread firing once per stall.
use controller::time::Nanos;
use controller::watchdog::{
    FrameStatus, Heartbeat, LinkState, Reaction, Reason, State, Supervisor, Transition, Watchdog,
    WatchdogConfig,
};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const MS: u64 = 1_000_000;
const T0: u64 = 10_000 * MS;

fn watchdog(cfg: WatchdogConfig) -> Watchdog {
    Watchdog::new(cfg.validate(Nanos(MS)).unwrap())
}

/// Feeds one cycle per ms from `from` to `to` (exclusive) with `frame(t_ms)`.
fn feed(
    wd: &mut Watchdog,
    from_ms: u64,
    to_ms: u64,
    frame: impl Fn(u64) -> FrameStatus,
) -> Vec<(u64, Reaction)> {
    (from_ms..to_ms)
        .map(|ms| (ms, wd.on_cycle(Nanos(T0 + ms * MS), frame(ms), false)))
        .collect()
}

fn at(ms: u64) -> Nanos {
    Nanos(T0 + ms * MS)
}

const HOLD: Reaction = Reaction::Hold;
const FS: Reaction = Reaction::FailSafe;

#[test]
fn starting_until_the_first_frame_then_normal() {
    let mut wd = watchdog(WatchdogConfig::default());
    let r = feed(&mut wd, 0, 5, |ms| {
        if ms < 2 {
            FrameStatus::Missing
        } else {
            FrameStatus::Ok
        }
    });
    assert_eq!(
        r.iter().map(|x| x.1).collect::<Vec<_>>(),
        [HOLD, HOLD, Reaction::Run, Reaction::Run, Reaction::Run]
    );
    let log: Vec<Transition> = wd.transitions().copied().collect();
    assert_eq!(
        log,
        [Transition {
            t: at(2),
            from: State::Starting,
            to: State::Normal,
            reason: Reason::FirstFrame
        }]
    );
}

#[test]
fn exact_transitions_hold_failsafe_recover() {
    let mut wd = watchdog(WatchdogConfig::default());
    // Frames 0..=9 ms; silence 10..=150 ms; healthy frames from 151 ms on.
    let r = feed(&mut wd, 0, 260, |ms| {
        if !(10..=150).contains(&ms) {
            FrameStatus::Ok
        } else {
            FrameStatus::Missing
        }
    });
    let reaction = |ms: u64| r[ms as usize].1;
    // Last frame at 9 ms; hold_after = 3 periods → Holding at 12 ms, not 11.
    assert_eq!(reaction(11), Reaction::Run);
    assert_eq!(reaction(12), HOLD);
    // failsafe_after = 100 ms → FailSafe at 109 ms.
    assert_eq!(reaction(108), HOLD);
    assert_eq!(reaction(109), FS);
    // Frames return at 151 ms; recover_after = 50 ms of healthy frames → Normal at 201 ms.
    assert_eq!(reaction(151), FS);
    assert_eq!(reaction(200), FS);
    assert_eq!(reaction(201), Reaction::Run);
    let log: Vec<(Nanos, State, State)> = wd.transitions().map(|t| (t.t, t.from, t.to)).collect();
    assert_eq!(
        log,
        [
            (at(0), State::Starting, State::Normal),
            (at(12), State::Normal, State::Holding),
            (at(109), State::Holding, State::FailSafe),
            (at(201), State::FailSafe, State::Normal),
        ]
    );
    let reasons: Vec<Reason> = wd.transitions().map(|t| t.reason).collect();
    assert_eq!(
        reasons[1],
        Reason::LinkSilent {
            silent: Nanos(3 * MS)
        }
    );
    assert_eq!(
        reasons[2],
        Reason::LinkSilent {
            silent: Nanos(100 * MS)
        }
    );
    assert_eq!(
        reasons[3],
        Reason::Recovered {
            healthy: Nanos(50 * MS)
        }
    );
    let c = wd.counts();
    assert_eq!((c.holds, c.failsafes, c.rejected_frames), (1, 1, 0));
}

#[test]
fn holding_returns_to_normal_on_one_good_frame() {
    let mut wd = watchdog(WatchdogConfig::default());
    let r = feed(&mut wd, 0, 20, |ms| {
        if (5..10).contains(&ms) {
            FrameStatus::Missing
        } else {
            FrameStatus::Ok
        }
    });
    assert_eq!(r[7].1, HOLD);
    assert_eq!(r[10].1, Reaction::Run);
    let last = wd.transitions().last().copied().unwrap();
    assert_eq!(
        (last.t, last.from, last.to),
        (at(10), State::Holding, State::Normal)
    );
    assert_eq!(
        last.reason,
        Reason::LinkBack {
            silent: Nanos(6 * MS)
        }
    );
}

#[test]
fn recovery_restarts_when_the_healthy_run_breaks() {
    let mut wd = watchdog(WatchdogConfig::default());
    // Silence 0..200 ms (FailSafe from 100 ms: no frame ever), frames from 200 ms, a rejected
    // frame at 230 ms, frames again: Normal only 50 ms after 231 ms.
    let r = feed(&mut wd, 0, 320, |ms| match ms {
        0..=199 => FrameStatus::Missing,
        230 => FrameStatus::Rejected,
        _ => FrameStatus::Ok,
    });
    assert_eq!(r[99].1, HOLD, "Starting holds");
    assert_eq!(r[100].1, FS);
    assert_eq!(
        r[250].1, FS,
        "the run that started at 200 ms was broken at 230 ms"
    );
    assert_eq!(r[280].1, FS);
    assert_eq!(r[281].1, Reaction::Run);
    assert_eq!(wd.counts().rejected_frames, 1);
    let log: Vec<(Nanos, State)> = wd.transitions().map(|t| (t.t, t.to)).collect();
    assert_eq!(log, [(at(100), State::FailSafe), (at(281), State::Normal)]);
}

#[test]
fn short_gaps_while_recovering_do_not_restart_the_run() {
    let mut wd = watchdog(WatchdogConfig::default());
    let r = feed(&mut wd, 0, 300, |ms| match ms {
        0..=199 => FrameStatus::Missing,
        // One lost frame (< hold_after) inside the healthy run.
        220 => FrameStatus::Missing,
        _ => FrameStatus::Ok,
    });
    assert_eq!(r[249].1, FS);
    assert_eq!(r[250].1, Reaction::Run);
}

#[test]
fn rejected_frames_count_as_silence_and_are_counted() {
    let mut wd = watchdog(WatchdogConfig::default());
    let r = feed(&mut wd, 0, 20, |ms| {
        if ms >= 5 {
            FrameStatus::Rejected
        } else {
            FrameStatus::Ok
        }
    });
    // Last valid frame at 4 ms: Holding at 7 ms.
    assert_eq!(r[6].1, Reaction::Run);
    assert_eq!(r[7].1, HOLD);
    assert_eq!(wd.counts().rejected_frames, 15);
}

#[test]
fn shutdown_forces_failsafe() {
    let mut wd = watchdog(WatchdogConfig::default());
    feed(&mut wd, 0, 3, |_| FrameStatus::Ok);
    assert_eq!(wd.force_failsafe(at(3)), Reaction::FailSafe);
    assert_eq!(wd.link(), LinkState::FailSafe);
    let last = wd.transitions().last().copied().unwrap();
    assert_eq!((last.t, last.reason), (at(3), Reason::Shutdown));
    let json = serde_json::to_value(last).unwrap();
    assert_eq!(json["from"], "normal");
    assert_eq!(json["to"], "fail_safe");
    assert_eq!(json["reason"], "shutdown signal");
    assert!((json["t"].as_f64().unwrap() - 10.003).abs() < 1e-9);
}

#[test]
fn transition_log_is_a_ring_drained_in_order() {
    let mut wd = watchdog(WatchdogConfig::default());
    // 100 hold/normal flaps → 200 transitions into a 64-entry ring.
    let mut ms = 0;
    for _ in 0..100 {
        feed(&mut wd, ms, ms + 1, |_| FrameStatus::Ok);
        feed(&mut wd, ms + 1, ms + 5, |_| FrameStatus::Missing);
        ms += 5;
    }
    let c = wd.counts();
    assert_eq!(c.holds, 100);
    assert_eq!(
        c.lost_transitions as usize,
        1 + 199 - controller::watchdog::TRANSITION_LOG
    );
    let mut prev = Nanos::ZERO;
    let mut n = 0;
    while let Some(t) = wd.pop_transition() {
        assert!(t.t >= prev);
        prev = t.t;
        n += 1;
    }
    assert_eq!(n, controller::watchdog::TRANSITION_LOG);
    assert!(wd.pop_transition().is_none());
}

/// Waits (up to 10 s, a failure bound, not a timing assertion) for `cond`.
fn wait_for(cond: impl Fn() -> bool) {
    let t = Instant::now();
    while !cond() {
        assert!(
            t.elapsed() < Duration::from_secs(10),
            "condition never became true"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn supervisor_sends_failsafe_once_per_stall() {
    let hb = Heartbeat::new();
    let sent = Arc::new(AtomicU64::new(0));
    let s2 = sent.clone();
    let sup = Supervisor::spawn(hb.clone(), Nanos(5 * MS), move |_| {
        s2.fetch_add(1, Ordering::SeqCst);
    })
    .unwrap();
    // Not armed before the first beat.
    std::thread::sleep(Duration::from_millis(30));
    assert_eq!(sent.load(Ordering::SeqCst), 0);
    hb.beat();
    wait_for(|| sent.load(Ordering::SeqCst) >= 1);
    // Still stalled: no second send however long it lasts.
    std::thread::sleep(Duration::from_millis(50));
    assert_eq!(sent.load(Ordering::SeqCst), 1);
    // The heartbeat moves, then stops again: one more.
    hb.beat();
    wait_for(|| sent.load(Ordering::SeqCst) >= 2);
    std::thread::sleep(Duration::from_millis(50));
    assert_eq!(sent.load(Ordering::SeqCst), 2);
    assert_eq!(sup.stalls(), 2);
    let events = sup.stop();
    assert_eq!(events.iter().map(|e| e.beat).collect::<Vec<_>>(), [1, 2]);
    assert!(events.iter().all(|e| e.still >= Nanos(5 * MS)));
}
