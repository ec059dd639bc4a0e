//! [`EmuMode::Lockstep`](crate::EmuMode::Lockstep): one exchange period per valid controller
//! frame (sync answers without advancing; run and fail-safe advance and answer, after the step
//! or on receipt per [`Reply`]), duplicates answered again, refused frames answered with the
//! unchanged measurement, the idle exit and the (reported-only) wall-time watchdog.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::clock::{ns_since, sleep_until};
use crate::frame::{Cmd, Taken};
use crate::{Emulator, ExitReason, Reply};

impl Emulator {
    /// Serve one period per controller frame until stopped, done, idle or diverged (see the
    /// crate doc).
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
        let mut tripped = false;
        let mut dup_seen = self.link.stats().seq.duplicated;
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
            let now_ns = ns_since(start, now);
            let frame = self.take_frame(now_ns);
            let dups = self.link.stats().seq.duplicated;
            match frame {
                Taken::Valid(seq, cmd) => {
                    last_frame = now;
                    if tripped {
                        tripped = false;
                        self.report.watchdog_recoveries += 1;
                    }
                    self.report.watchdog_tripped_at_exit = false;
                    if self.last_advanced == Some(seq) && cmd != Cmd::Sync {
                        // Already advanced for this seq (a restarted tracker let it through).
                        self.resend_last(now_ns);
                        continue;
                    }
                    self.last_seq = Some(seq);
                    match cmd {
                        // A sync starts a new exchange: the next run frame advances whatever
                        // its seq (a restarted controller counts from 0 again).
                        Cmd::Sync => {
                            self.last_advanced = None;
                            self.send_measurement(ns_since(start, Instant::now()));
                        }
                        Cmd::Run | Cmd::FailSafe => {
                            let zero = cmd == Cmd::FailSafe;
                            if !zero {
                                self.hold_rates();
                                self.report.frames_applied += 1;
                            }
                            if on_receipt {
                                self.send_measurement(ns_since(start, Instant::now()));
                            }
                            if !self.step(zero) {
                                return ExitReason::PlantDiverged;
                            }
                            self.last_advanced = Some(seq);
                            if !on_receipt {
                                self.send_measurement(ns_since(start, Instant::now()));
                            }
                        }
                    }
                    dup_seen = self.link.stats().seq.duplicated;
                    if let Some(p) = pace {
                        sleep_until(now + p, Duration::ZERO, stop);
                    }
                    continue;
                }
                Taken::Rejected => {
                    // Not applied, not advanced: answer with the unchanged measurement (its
                    // echo_seq is still the last valid frame's), so the controller learns it
                    // at once instead of at its own timeout.
                    self.send_measurement(now_ns);
                    dup_seen = self.link.stats().seq.duplicated;
                    continue;
                }
                Taken::Nothing if dups > dup_seen => {
                    // The controller repeated a frame (its reply was lost or late): answer
                    // again, do not advance.
                    dup_seen = dups;
                    last_frame = now;
                    self.resend_last(now_ns);
                    continue;
                }
                Taken::Nothing => {}
            }
            let quiet = now.saturating_duration_since(last_frame);
            if quiet >= idle {
                return ExitReason::Idle;
            }
            if self.last_seq.is_some() && !tripped && quiet >= watchdog {
                // No time passes in lockstep: the rates are zero until a frame comes anyway.
                tripped = true;
                self.report.watchdog_trips += 1;
                self.report.watchdog_tripped_at_exit = true;
            }
            if quiet < SPIN_AFTER_ACTIVITY {
                std::thread::yield_now();
            } else {
                std::thread::sleep(POLL_SLEEP);
            }
        }
    }
}
