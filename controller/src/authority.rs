//! Past the actuator's authority (issue 11): no controller can cancel an attack larger than
//! its actuator, but it can know. The law's actuation residual r (docs/law.md, "actuation
//! residual": what the actuator added to our rate, i.e. the estimated μ of eq 5+) is limited to
//! ±rate_max; when it sits at that limit for [`AUTHORITY_STREAK`] consistent periods in a row,
//! the estimated attack exceeds what the rate clamp lets the law send back, and the loop is
//! *beyond authority*. The reaction chosen: keep controlling (the law still cancels all it can:
//! zeroing the rates would hand the plant the whole attack), report the event once per DG and
//! loop with its time (summary.json `authority_exceeded`) and raise it as a watchdog reason.

use serde::Serialize;

/// Consistent periods in a row with |r| at rate_max before a loop counts as beyond authority
/// (one period of a step or a data error does not).
pub const AUTHORITY_STREAK: u32 = 10;

/// Which loop of a DG.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ActuatorLoop {
    /// The frequency loop (ω, index 0).
    Frequency,
    /// The voltage loop (v, index 1).
    Voltage,
}

/// A loop whose estimated attack passed the actuator's authority.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct AuthorityEvent {
    /// Law time of the detection, s.
    pub t_s: f64,
    /// DG number, from 1.
    pub dg: usize,
    /// The loop that passed its authority.
    #[serde(rename = "loop")]
    pub which: ActuatorLoop,
    /// The rate limit the estimate reached (rad/s² or V/s).
    pub rate_max: f64,
}

/// Per-agent streaks of both loops. O(1), no allocation.
#[derive(Clone, Copy, Debug, Default)]
pub struct AuthorityMonitor {
    streak: [u32; 2],
    beyond: [bool; 2],
}

impl AuthorityMonitor {
    /// One consistent period of loop `which` (0 frequency, 1 voltage) with the limited
    /// residual `r`: true the period the loop becomes beyond authority (once). O(1).
    pub fn observe(&mut self, which: usize, r: f64, rate_max: f64) -> bool {
        if r.abs() >= rate_max {
            self.streak[which] = self.streak[which].saturating_add(1);
        } else {
            self.streak[which] = 0;
        }
        if !self.beyond[which] && self.streak[which] >= AUTHORITY_STREAK {
            self.beyond[which] = true;
            return true;
        }
        false
    }

    /// Whether loop `which` has passed the actuator's authority in this run.
    pub fn beyond(&self, which: usize) -> bool {
        self.beyond[which]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_streak_at_the_limit_is_reported_once() {
        let mut m = AuthorityMonitor::default();
        for _ in 0..AUTHORITY_STREAK - 1 {
            assert!(!m.observe(1, 2e4, 2e4));
        }
        // One period below breaks the streak.
        assert!(!m.observe(1, 1e4, 2e4));
        let hits: usize = (0..3 * AUTHORITY_STREAK)
            .filter(|_| m.observe(1, -2e4, 2e4))
            .count();
        assert_eq!(hits, 1);
        assert!(m.beyond(1) && !m.beyond(0));
    }
}
