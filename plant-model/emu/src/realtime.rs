//! [`EmuMode::Realtime`](crate::EmuMode::Realtime): the paced loop at absolute deadlines
//! (`start + k·period`, re-anchored instead of bursting when more than a period behind) and the
//! model-side watchdog of each port, which zeroes the rates of that port's DGs after
//! `watchdog_after_s` of plant time without a valid frame on it.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::clock::{ns_since, sleep_until};
use crate::frame::{Cmd, Taken};
use crate::port::Port;
use crate::{Emulator, ExitReason};

impl Port {
    /// One realtime period of this port: take its newest valid frame (holding its rates into
    /// `u`, every plant DG's), then run its watchdog, which fires after `wd_periods` periods
    /// without a valid frame. A tripped port closes again on the first `run` frame: a
    /// controller that is back but still in fail-safe (or sync) commands no rates, so its
    /// DGs' secondary inputs stay open (ū = 0, setpoints held) rather than taking the attack
    /// alone (ū = μ) until it runs — a restarted agent sends fail-safe frames for its
    /// watchdog's `recover_after` before its first step. O(slots of the port).
    fn serve_period(&mut self, now_ns: u64, u: &mut [(f64, f64)], wd_periods: u64) {
        if let Taken::Valid(seq, cmd) = self.take_frame(now_ns) {
            self.last_seq = Some(seq);
            self.since = Some(0);
            match cmd {
                Cmd::Run => {
                    if self.tripped {
                        self.tripped = false;
                        self.report.watchdog_recoveries += 1;
                    }
                    self.hold_rates(u);
                    self.report.frames_applied += 1;
                    self.zero_cmd = false;
                }
                Cmd::Sync | Cmd::FailSafe => self.zero_cmd = true,
            }
        }
        if let Some(s) = self.since {
            if !self.tripped && s >= wd_periods {
                self.tripped = true;
                self.report.watchdog_trips += 1;
            }
        }
        if self.tripped {
            self.report.watchdog_periods += 1;
        }
    }
}

impl Emulator {
    /// Serve in wall-clock time until stopped, done or diverged (see the crate doc). Each
    /// period is O(ports) receives and sends and one plant period.
    pub(crate) fn run_realtime(&mut self, stop: &AtomicBool, start: Instant) -> ExitReason {
        let period = Duration::from_secs_f64(self.cfg.period_s);
        let spin = Duration::from_secs_f64(self.cfg.spin_s);
        let wd_periods = (self.cfg.watchdog_after_s / self.cfg.period_s - 1e-9)
            .ceil()
            .max(1.0) as u64;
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

            for port in &mut self.ports {
                port.serve_period(now_ns, &mut self.buf.u, wd_periods);
            }
            if !self.step() {
                return ExitReason::PlantDiverged;
            }
            for port in &mut self.ports {
                port.since = port.since.map(|s| s.saturating_add(1));
            }
            self.send_measurements(0..self.ports.len(), ns_since(start, Instant::now()));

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
