//! [`EmuMode::Lockstep`](crate::EmuMode::Lockstep): one exchange period per valid run or
//! fail-safe frame — from every port: with one link per DG the plant advances once each port
//! has sent its frame for the period. A sync answers at once on its port without advancing;
//! run and fail-safe frames advance and are answered after the step or on receipt per
//! [`Reply`]; duplicates are answered again, refused frames with the unchanged measurement.
//! Also the idle exit and the (reported-only) wall-time watchdog of each port.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::clock::{ns_since, sleep_until};
use crate::frame::{Cmd, Taken};
use crate::{Emulator, ExitReason, Reply};

/// What polling one port did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Polled {
    /// No frame.
    Nothing,
    /// A valid frame taken: a sync answered, or a run / fail-safe readied for the period.
    Taken,
    /// A repeated frame (a duplicate, or a seq already advanced) answered with the last
    /// reply.
    Repeated,
    /// A refused frame answered with the unchanged measurement.
    Refused,
}

impl Emulator {
    /// Serve one period per round of controller frames until stopped, done, idle or diverged
    /// (see the crate doc). Each poll is O(ports) receives.
    pub(crate) fn run_lockstep(&mut self, stop: &AtomicBool, start: Instant) -> ExitReason {
        let watchdog = Duration::from_secs_f64(self.cfg.watchdog_after_s);
        let idle = Duration::from_secs_f64(self.cfg.idle_exit_s);
        let on_receipt = self.cfg.reply == Reply::OnReceipt;
        // Paced controller: from taking a frame, sleep this long before polling again.
        let pace = self.cfg.paced_controller.then(|| {
            Duration::from_secs_f64(self.cfg.period_s)
                .saturating_sub(Duration::from_secs_f64(self.cfg.spin_s))
        });
        let mut last_frame = Instant::now();
        for port in &mut self.ports {
            port.heard = last_frame;
            port.dup_seen = port.duplicates();
        }
        // Poll: spin (yielding) for a while after activity, then sleep between polls.
        const SPIN_AFTER_ACTIVITY: Duration = Duration::from_millis(2);
        const POLL_SLEEP: Duration = Duration::from_micros(100);
        loop {
            if stop.load(Ordering::Relaxed) {
                return ExitReason::Stopped;
            }
            if self.done() {
                return ExitReason::Duration;
            }
            let now = Instant::now();
            let (mut active, mut took) = (false, false);
            for i in 0..self.ports.len() {
                let polled = self.poll(i, now, start);
                active |= polled != Polled::Nothing;
                took |= polled == Polled::Taken;
                if matches!(polled, Polled::Taken | Polled::Repeated) {
                    last_frame = now;
                }
            }
            if self.ports.iter().all(|p| p.ready) && !self.advance(on_receipt, start) {
                return ExitReason::PlantDiverged;
            }
            if active {
                // A paced controller sends its next frame a period on: sleep once every port
                // has been answered.
                if let Some(p) = pace.filter(|_| took && self.ports.iter().all(|p| !p.ready)) {
                    sleep_until(now + p, Duration::ZERO, stop);
                }
                continue;
            }
            let quiet = now.saturating_duration_since(last_frame);
            if quiet >= idle {
                return ExitReason::Idle;
            }
            for port in &mut self.ports {
                // No time passes in lockstep: the rates are zero until a frame comes anyway.
                // A port that sent its frame for the period waits on the others, not quiet.
                let silent = now.saturating_duration_since(port.heard) >= watchdog;
                if port.last_seq.is_some() && !port.tripped && !port.ready && silent {
                    port.tripped = true;
                    port.report.watchdog_trips += 1;
                }
            }
            if quiet < SPIN_AFTER_ACTIVITY {
                std::thread::yield_now();
            } else {
                std::thread::sleep(POLL_SLEEP);
            }
        }
    }

    /// Take port `i`'s newest frame and do what it asks, short of advancing: a sync is
    /// answered at once, a run or fail-safe frame holds its rates and makes the port ready
    /// for the period. O(slots of the port).
    fn poll(&mut self, i: usize, now: Instant, start: Instant) -> Polled {
        let now_ns = ns_since(start, now);
        let Some(port) = self.ports.get_mut(i) else {
            return Polled::Nothing;
        };
        let frame = port.take_frame(now_ns);
        let dups = port.duplicates();
        let polled = match frame {
            Taken::Valid(seq, cmd) => {
                port.heard = now;
                if port.tripped {
                    port.tripped = false;
                    port.report.watchdog_recoveries += 1;
                }
                if port.last_advanced == Some(seq) && cmd != Cmd::Sync {
                    // Already advanced for this seq (a restarted tracker let it through).
                    port.resend_last(now_ns);
                    return Polled::Repeated;
                }
                port.last_seq = Some(seq);
                match cmd {
                    // A sync starts a new exchange: the next run frame advances whatever its
                    // seq (a restarted controller counts from 0 again).
                    Cmd::Sync => {
                        port.last_advanced = None;
                        self.send_measurements(i..i + 1, ns_since(start, Instant::now()));
                    }
                    Cmd::Run | Cmd::FailSafe => {
                        port.zero_cmd = cmd == Cmd::FailSafe;
                        if cmd == Cmd::Run {
                            port.hold_rates(&mut self.buf.u);
                            port.report.frames_applied += 1;
                        }
                        port.ready = true;
                    }
                }
                Polled::Taken
            }
            Taken::Rejected => {
                // Not applied, not advanced: answer with the unchanged measurement (its
                // echo_seq is still the last valid frame's), so the controller learns it at
                // once instead of at its own timeout.
                self.send_measurements(i..i + 1, now_ns);
                Polled::Refused
            }
            Taken::Nothing if dups > port.dup_seen => {
                // The controller repeated a frame (its reply was lost or late): answer again,
                // do not advance.
                port.dup_seen = dups;
                port.heard = now;
                port.resend_last(now_ns);
                return Polled::Repeated;
            }
            Taken::Nothing => return Polled::Nothing,
        };
        if let Some(port) = self.ports.get_mut(i) {
            port.dup_seen = port.duplicates();
        }
        polled
    }

    /// Every port is ready: advance the plant one period and answer each port (after the
    /// step, or before it with [`Reply::OnReceipt`]). False if the plant diverged.
    fn advance(&mut self, on_receipt: bool, start: Instant) -> bool {
        let all = 0..self.ports.len();
        if self.k == 0 {
            self.report.first_period_wall_s = Some(start.elapsed().as_secs_f64());
        }
        if on_receipt {
            self.send_measurements(all.clone(), ns_since(start, Instant::now()));
        }
        if !self.step() {
            return false;
        }
        for port in &mut self.ports {
            port.last_advanced = port.last_seq;
            port.ready = false;
        }
        if !on_receipt {
            self.send_measurements(all, ns_since(start, Instant::now()));
        }
        true
    }
}
