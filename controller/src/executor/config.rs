//! `[executor]` configuration: period, spin window, real-time requests and timing mode, checked
//! at load and resolved once into [`Timing`] (see the module doc of [`crate::executor`] for
//! why the spin defaults are what they are).

use crate::rtsys::{RtReport, RtRequest};
use crate::time::Nanos;
use crate::watchdog::ConfigError;
use serde::{Deserialize, Serialize};

/// The two timing modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TimingMode {
    /// A cycle at every deadline `start + k·period` of the executor's own clock.
    #[default]
    Periodic,
    /// A cycle per arriving frame, or one per missed frame budget (`on-frame`).
    OnFrame,
}

/// Spin window for periods of 1 ms and more, µs (see the module doc).
pub const DEFAULT_SPIN_US: u32 = 300;

/// Spin window for periods under 1 ms, µs (capped at half the period; see the module doc).
pub const SHORT_PERIOD_SPIN_US: u32 = 50;

/// `[executor]` configuration.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExecutorConfig {
    /// Loop period, µs.
    pub period_us: u32,
    /// Spin before each deadline, µs. Default: 300 µs for periods ≥ 1 ms, else 50 µs (at most
    /// half the period).
    pub spin_us: Option<u32>,
    /// SCHED_FIFO priority 1..=99; 0 = do not ask.
    pub priority: u8,
    /// Pin the RT thread to this CPU.
    pub cpu: Option<usize>,
    /// Lock all current and future memory (`mlockall`) so the RT thread never page-faults.
    pub mlockall: bool,
    /// Any refused RT request is fatal (otherwise a warning).
    pub require_rt: bool,
    /// Periodic or on-frame cycles.
    pub mode: TimingMode,
    /// On-frame: how long past the expected arrival to wait for a frame, µs. Default: period/2.
    pub frame_budget_us: Option<u32>,
}

impl Default for ExecutorConfig {
    fn default() -> Self {
        ExecutorConfig {
            period_us: 1000,
            spin_us: None,
            priority: 80,
            cpu: None,
            mlockall: true,
            require_rt: false,
            mode: TimingMode::Periodic,
            frame_budget_us: None,
        }
    }
}

/// [`ExecutorConfig`] checked and resolved to nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timing {
    /// Loop period.
    pub period: Nanos,
    /// Busy-wait window before each deadline (0: sleep all the way).
    pub spin: Nanos,
    /// On-frame: how long past the expected arrival to wait for a frame.
    pub budget: Nanos,
    /// `spin` is the default rule, not a configured `spin_us`.
    pub spin_default: bool,
    /// Periodic or on-frame cycles.
    pub mode: TimingMode,
}

impl Timing {
    /// The timing to run with, given what the kernel granted: a *default* spin window of a
    /// period ≥ 1 ms becomes 0 without SCHED_FIFO (a spinning CFS thread is preempted; see the
    /// module doc). A configured `spin_us`, and the default window of shorter periods, stay.
    pub fn for_rt(mut self, rt: &RtReport) -> Timing {
        let fifo = rt.sched_fifo == crate::rtsys::Grant::Granted;
        if self.spin_default && !fifo && self.period >= Nanos::from_ms(1) {
            self.spin = Nanos::ZERO;
        }
        self
    }
}

impl ExecutorConfig {
    /// Checks every key (positive period, spin ≤ period, budget < period, priority ≤ 99) and
    /// resolves the defaults.
    pub fn validate(&self) -> Result<Timing, ConfigError> {
        if self.period_us == 0 {
            return Err(ConfigError::new("executor.period_us", "must be positive"));
        }
        let spin_us = self.spin_us.unwrap_or(if self.period_us >= 1000 {
            DEFAULT_SPIN_US
        } else {
            SHORT_PERIOD_SPIN_US.min(self.period_us / 2)
        });
        if spin_us > self.period_us {
            return Err(ConfigError::new(
                "executor.spin_us",
                format!("{spin_us} exceeds the period {}", self.period_us),
            ));
        }
        let budget_us = self.frame_budget_us.unwrap_or(self.period_us / 2);
        if budget_us == 0 || budget_us >= self.period_us {
            return Err(ConfigError::new(
                "executor.frame_budget_us",
                format!(
                    "{budget_us} must be positive and below the period {}",
                    self.period_us
                ),
            ));
        }
        if self.priority > 99 {
            return Err(ConfigError::new(
                "executor.priority",
                format!("{} is outside 0..=99 (0 = no SCHED_FIFO)", self.priority),
            ));
        }
        Ok(Timing {
            period: Nanos::from_us(u64::from(self.period_us)),
            spin: Nanos::from_us(u64::from(spin_us)),
            budget: Nanos::from_us(u64::from(budget_us)),
            mode: self.mode,
            spin_default: self.spin_us.is_none(),
        })
    }

    /// The real-time requests (priority, memory locking, CPU) to make of the OS.
    pub fn rt_request(&self) -> RtRequest {
        RtRequest {
            priority: self.priority,
            mlockall: self.mlockall,
            cpu: self.cpu,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rtsys;

    #[test]
    fn config_defaults_and_errors() {
        let t = ExecutorConfig::default().validate().unwrap();
        assert_eq!(t.period, Nanos::from_ms(1));
        assert_eq!(t.spin, Nanos::from_us(300));
        assert_eq!(t.budget, Nanos::from_us(500));
        let short = ExecutorConfig {
            period_us: 100,
            ..Default::default()
        };
        assert_eq!(short.validate().unwrap().spin, Nanos::from_us(50));
        let tiny = ExecutorConfig {
            period_us: 60,
            ..Default::default()
        };
        assert_eq!(tiny.validate().unwrap().spin, Nanos::from_us(30));
        let bad = ExecutorConfig {
            spin_us: Some(2000),
            ..Default::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "executor.spin_us");
        let rt = |fifo| RtReport {
            priority: 80,
            sched_fifo: fifo,
            mlockall: rtsys::Grant::NotRequested,
            cpu: None,
            affinity: rtsys::Grant::NotRequested,
            timer_slack: rtsys::Grant::Granted,
            preempt_rt: false,
        };
        let refused = rtsys::Grant::Refused { errno: 1 };
        assert_eq!(
            t.for_rt(&rt(rtsys::Grant::Granted)).spin,
            Nanos::from_us(300)
        );
        assert_eq!(t.for_rt(&rt(refused)).spin, Nanos::ZERO);
        let explicit = ExecutorConfig {
            spin_us: Some(300),
            ..Default::default()
        };
        let te = explicit.validate().unwrap();
        assert_eq!(te.for_rt(&rt(refused)).spin, Nanos::from_us(300));
        let ts = short.validate().unwrap();
        assert_eq!(ts.for_rt(&rt(refused)).spin, Nanos::from_us(50));
        let bad = ExecutorConfig {
            period_us: 0,
            ..Default::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "executor.period_us");
        let cfg: ExecutorConfig =
            toml::from_str("period_us = 100\nmode = \"on-frame\"\ncpu = 1").unwrap();
        assert_eq!(cfg.mode, TimingMode::OnFrame);
        assert_eq!(cfg.cpu, Some(1));
        assert!(toml::from_str::<ExecutorConfig>("perod_us = 1").is_err());
    }
}
