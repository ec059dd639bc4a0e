//! `[watchdog]` configuration: the timeouts and input ranges, checked against the loop period
//! at load ([`WatchdogConfig::validate`]) and resolved once into [`Timeouts`].

use super::input::InputRanges;
use crate::time::Nanos;
use serde::{Deserialize, Serialize};

/// A configuration key and why its value is refused; found at load time.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{key}: {reason}")]
pub struct ConfigError {
    /// The full key, e.g. `executor.spin_us`.
    pub key: &'static str,
    /// Why its value is refused.
    pub reason: String,
}

impl ConfigError {
    /// The refusal of `key` for `reason`.
    pub fn new(key: &'static str, reason: impl Into<String>) -> ConfigError {
        ConfigError {
            key,
            reason: reason.into(),
        }
    }
}

/// `[watchdog]` configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WatchdogConfig {
    /// Link silent this many periods → Holding.
    pub hold_after_periods: u32,
    /// Link silent this long → FailSafe, ms.
    pub failsafe_after_ms: f64,
    /// Healthy frames for this long → leave FailSafe, ms.
    pub recover_after_ms: f64,
    /// Consecutive overrunning cycles → Degraded.
    pub overrun_streak: u32,
    /// Consecutive on-time cycles → Degraded cleared.
    pub degraded_clear_cycles: u32,
    /// RT heartbeat still this long → the supervisor sends the fail-safe frame, ms.
    pub stall_after_ms: f64,
    /// Physical ranges a plant frame's values must lie in.
    pub ranges: InputRanges,
}

impl Default for WatchdogConfig {
    fn default() -> Self {
        WatchdogConfig {
            hold_after_periods: 3,
            failsafe_after_ms: 100.0,
            recover_after_ms: 50.0,
            overrun_streak: 5,
            degraded_clear_cycles: 1000,
            stall_after_ms: 20.0,
            ranges: InputRanges::default(),
        }
    }
}

/// [`WatchdogConfig`] checked and resolved to nanoseconds for one loop period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timeouts {
    /// Link silent this long → Holding (`hold_after_periods` × period).
    pub hold_after: Nanos,
    /// Link silent this long → FailSafe (> `hold_after`).
    pub failsafe_after: Nanos,
    /// Healthy frames for this long → leave FailSafe.
    pub recover_after: Nanos,
    /// RT heartbeat still this long → the supervisor's fail-safe frame (≥ 2 periods).
    pub stall_after: Nanos,
    /// Consecutive overrunning cycles → Degraded.
    pub overrun_streak: u32,
    /// Consecutive on-time cycles → Degraded cleared.
    pub degraded_clear_cycles: u32,
}

fn ms_to_ns(key: &'static str, ms: f64) -> Result<Nanos, ConfigError> {
    if !(ms.is_finite() && ms > 0.0 && ms < 1e9) {
        return Err(ConfigError::new(
            key,
            format!("{ms} must be a positive number of ms"),
        ));
    }
    Ok(Nanos((ms * 1e6).round() as u64))
}

impl WatchdogConfig {
    /// Checks every key against the loop `period` (positive timeouts, hold < fail-safe,
    /// stall ≥ 2 periods, ordered finite ranges) and resolves them.
    pub fn validate(&self, period: Nanos) -> Result<Timeouts, ConfigError> {
        if self.hold_after_periods == 0 {
            return Err(ConfigError::new(
                "watchdog.hold_after_periods",
                "must be at least 1",
            ));
        }
        let hold_after = Nanos(period.0 * u64::from(self.hold_after_periods));
        let failsafe_after = ms_to_ns("watchdog.failsafe_after_ms", self.failsafe_after_ms)?;
        if failsafe_after <= hold_after {
            return Err(ConfigError::new(
                "watchdog.failsafe_after_ms",
                format!(
                    "{} ms must exceed hold_after ({} periods = {} ms)",
                    self.failsafe_after_ms,
                    self.hold_after_periods,
                    hold_after.0 as f64 * 1e-6
                ),
            ));
        }
        let recover_after = ms_to_ns("watchdog.recover_after_ms", self.recover_after_ms)?;
        let stall_after = ms_to_ns("watchdog.stall_after_ms", self.stall_after_ms)?;
        if stall_after.0 < 2 * period.0 {
            return Err(ConfigError::new(
                "watchdog.stall_after_ms",
                format!("{} ms is shorter than two periods", self.stall_after_ms),
            ));
        }
        if self.overrun_streak == 0 {
            return Err(ConfigError::new(
                "watchdog.overrun_streak",
                "must be at least 1",
            ));
        }
        if self.degraded_clear_cycles == 0 {
            return Err(ConfigError::new(
                "watchdog.degraded_clear_cycles",
                "must be at least 1",
            ));
        }
        self.ranges.validate()?;
        Ok(Timeouts {
            hold_after,
            failsafe_after,
            recover_after,
            stall_after,
            overrun_streak: self.overrun_streak,
            degraded_clear_cycles: self.degraded_clear_cycles,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::watchdog::Band;

    #[test]
    fn config_validation_names_the_key() {
        let p = Nanos::from_ms(1);
        assert!(WatchdogConfig::default().validate(p).is_ok());
        let c = WatchdogConfig {
            failsafe_after_ms: 2.0,
            ..Default::default()
        };
        assert_eq!(c.validate(p).unwrap_err().key, "watchdog.failsafe_after_ms");
        let c = WatchdogConfig {
            recover_after_ms: f64::NAN,
            ..Default::default()
        };
        assert_eq!(c.validate(p).unwrap_err().key, "watchdog.recover_after_ms");
        let mut c = WatchdogConfig::default();
        c.ranges.v_n = Band::new(400.0, 300.0);
        assert_eq!(c.validate(p).unwrap_err().key, "watchdog.ranges.v_n");
        let c: WatchdogConfig =
            toml::from_str("[ranges]\nv_n = { min = 300.0, max = 360.0 }").unwrap();
        assert_eq!(c.ranges.v_n, Band::new(300.0, 360.0));
        // Keys that did nothing are gone, and refused like any unknown key.
        assert!(toml::from_str::<WatchdogConfig>("failsafe = \"zero_rates\"").is_err());
        assert!(toml::from_str::<WatchdogConfig>("[output]\nmax_abs_u_f = 1.0").is_err());
        assert!(toml::from_str::<WatchdogConfig>("hold_after = 3").is_err());
    }
}
