//! [`EmuMode::Realtime`](crate::EmuMode::Realtime): the paced loop at absolute deadlines
//! (`start + k·period`, re-anchored instead of bursting when more than a period behind) and the
//! model-side watchdog that zeroes the controller's rates after `watchdog_after_s` of plant
//! time without a valid frame.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::clock::{ns_since, sleep_until};
use crate::frame::{Cmd, Taken};
use crate::{Emulator, ExitReason};

impl Emulator {
    /// Serve in wall-clock time until stopped, done or diverged (see the crate doc).
    pub(crate) fn run_realtime(&mut self, stop: &AtomicBool, start: Instant) -> ExitReason {
        let period = Duration::from_secs_f64(self.cfg.period_s);
        let spin = Duration::from_secs_f64(self.cfg.spin_s);
        let wd_periods = (self.cfg.watchdog_after_s / self.cfg.period_s - 1e-9)
            .ceil()
            .max(1.0) as u64;
        // Periods since the last valid frame; None before the first (watchdog not armed).
        let mut since: Option<u64> = None;
        let mut tripped = false;
        // Whether the held rates are zero by command (sync / fail-safe).
        let mut zero_cmd = true;
        let mut anchor = start;
        let mut j: u64 = 0;
        loop {
            if stop.load(Ordering::Relaxed) {
                return ExitReason::Stopped;
            }
            if self.done() {
                return ExitReason::Duration;
            }
            let deadline = anchor + period.saturating_mul(j as u32);
            sleep_until(deadline, spin, stop);
            let now = Instant::now();
            let late = now.saturating_duration_since(deadline);
            let late_ns = u64::try_from(late.as_nanos()).unwrap_or(u64::MAX);
            self.report.max_late_ns = self.report.max_late_ns.max(late_ns);
            let now_ns = ns_since(start, now);

            if let Taken::Valid(seq, cmd) = self.take_frame(now_ns) {
                self.last_seq = Some(seq);
                since = Some(0);
                if tripped {
                    tripped = false;
                    self.report.watchdog_recoveries += 1;
                }
                match cmd {
                    Cmd::Run => {
                        self.hold_rates();
                        self.report.frames_applied += 1;
                        zero_cmd = false;
                    }
                    Cmd::Sync | Cmd::FailSafe => zero_cmd = true,
                }
            }
            if let Some(s) = since {
                if !tripped && s >= wd_periods {
                    tripped = true;
                    self.report.watchdog_trips += 1;
                }
            }
            if tripped {
                self.report.watchdog_periods += 1;
            }
            if !self.step(zero_cmd || tripped) {
                self.report.watchdog_tripped_at_exit = tripped;
                return ExitReason::PlantDiverged;
            }
            since = since.map(|s| s.saturating_add(1));
            self.send_measurement(ns_since(start, Instant::now()));
            self.report.watchdog_tripped_at_exit = tripped;

            // Next deadline; never a burst: more than a period behind → re-anchor.
            j += 1;
            if j >= u64::from(u32::MAX) {
                anchor += period.saturating_mul(j as u32);
                j = 0;
            }
            let next = anchor + period.saturating_mul(j as u32);
            let after = Instant::now();
            if after > next {
                self.report.overruns += 1;
                if after > next + period {
                    self.report.slips += 1;
                    anchor = after;
                    j = 0;
                }
            }
        }
    }
}
