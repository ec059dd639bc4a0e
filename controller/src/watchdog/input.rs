//! The input guard and the output guard: the accepted range of every plant-frame slot
//! ([`InputRanges`], [`validate_frame`]) and the last check before the encoder
//! ([`sanitize_rates`]). O(slots), no allocation.

use super::config::ConfigError;
use serde::{Deserialize, Serialize};

/// An accepted interval `[min, max]` for one kind of input.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Band {
    /// Lower end, inclusive (SI units of the kind).
    pub min: f64,
    /// Upper end, inclusive.
    pub max: f64,
}

impl Band {
    /// The band `[min, max]`; checked only by [`crate::watchdog::WatchdogConfig::validate`].
    pub const fn new(min: f64, max: f64) -> Band {
        Band { min, max }
    }

    /// `v` is finite and within the band. O(1).
    #[inline]
    pub fn contains(&self, v: f64) -> bool {
        v.is_finite() && v >= self.min && v <= self.max
    }
}

/// Accepted input ranges per signal kind (SI units: rad/s, V, W, var).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputRanges {
    /// ω_i, rad/s (eq 1).
    pub omega: Band,
    /// v_odi, V (eq 2).
    pub v_od: Band,
    /// P_i, W (eq 1).
    pub p: Band,
    /// Q_i, var (eq 2).
    pub q: Band,
    /// ω_ni, rad/s (eq 3).
    pub omega_n: Band,
    /// V_ni, V (eq 4).
    pub v_n: Band,
}

const TWO_PI: f64 = 2.0 * std::f64::consts::PI;

impl Default for InputRanges {
    /// Frequencies 45–75 Hz, voltages 1–1000 V, powers ±10 MW/Mvar: wide enough for every
    /// transient of the case studies, narrow enough to catch unit and slot mistakes. The 1 V
    /// floor keeps −0, subnormal and dead-bus voltages away from the law (a secondary control
    /// has nothing to do on a collapsed bus); P and Q are not law inputs, and −0 W is what a
    /// product with zero gives, so their band is symmetric.
    fn default() -> Self {
        InputRanges {
            omega: Band::new(TWO_PI * 45.0, TWO_PI * 75.0),
            v_od: Band::new(1.0, 1000.0),
            p: Band::new(-1e7, 1e7),
            q: Band::new(-1e7, 1e7),
            omega_n: Band::new(TWO_PI * 45.0, TWO_PI * 75.0),
            v_n: Band::new(1.0, 1000.0),
        }
    }
}

/// Which range applies to a frame slot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SignalKind {
    /// ω_i, rad/s: [`InputRanges::omega`].
    Omega,
    /// v_odi, V: [`InputRanges::v_od`].
    VOd,
    /// P_i, W: [`InputRanges::p`].
    P,
    /// Q_i, var: [`InputRanges::q`].
    Q,
    /// ω_ni, rad/s: [`InputRanges::omega_n`].
    OmegaN,
    /// V_ni, V: [`InputRanges::v_n`].
    VN,
    /// Any finite value (sequence numbers, simulation time, …).
    Finite,
}

impl From<hil_bridge::signals::Quantity> for SignalKind {
    /// The range a plant-frame slot is checked against.
    fn from(q: hil_bridge::signals::Quantity) -> SignalKind {
        use hil_bridge::signals::Quantity;
        match q {
            Quantity::Omega => SignalKind::Omega,
            Quantity::VOd => SignalKind::VOd,
            Quantity::P => SignalKind::P,
            Quantity::Q => SignalKind::Q,
            Quantity::OmegaN => SignalKind::OmegaN,
            Quantity::VN => SignalKind::VN,
            _ => SignalKind::Finite,
        }
    }
}

impl InputRanges {
    /// The band of `kind`; `None` for [`SignalKind::Finite`]. O(1).
    #[inline]
    pub fn band(&self, kind: SignalKind) -> Option<&Band> {
        match kind {
            SignalKind::Omega => Some(&self.omega),
            SignalKind::VOd => Some(&self.v_od),
            SignalKind::P => Some(&self.p),
            SignalKind::Q => Some(&self.q),
            SignalKind::OmegaN => Some(&self.omega_n),
            SignalKind::VN => Some(&self.v_n),
            SignalKind::Finite => None,
        }
    }

    pub(super) fn validate(&self) -> Result<(), ConfigError> {
        let all = [
            ("watchdog.ranges.omega", self.omega),
            ("watchdog.ranges.v_od", self.v_od),
            ("watchdog.ranges.p", self.p),
            ("watchdog.ranges.q", self.q),
            ("watchdog.ranges.omega_n", self.omega_n),
            ("watchdog.ranges.v_n", self.v_n),
        ];
        for (key, b) in all {
            if !(b.min.is_finite() && b.max.is_finite() && b.min < b.max) {
                return Err(ConfigError::new(
                    key,
                    format!("min {} must be finite and below max {}", b.min, b.max),
                ));
            }
        }
        Ok(())
    }
}

/// A frame slot that failed [`validate_frame`].
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("slot {slot}: {value} is non-finite or outside its range")]
pub struct Rejected {
    /// The first failing slot, 0-based.
    pub slot: usize,
    /// Its value.
    pub value: f64,
}

/// Checks that every `values[i]` is finite and within the band of `kinds[i]` (slots beyond
/// `kinds` must be finite). O(slots), no allocation.
#[inline]
pub fn validate_frame(
    values: &[f64],
    kinds: &[SignalKind],
    ranges: &InputRanges,
) -> Result<(), Rejected> {
    for (slot, &value) in values.iter().enumerate() {
        let ok = match kinds.get(slot).and_then(|&k| ranges.band(k)) {
            Some(band) => band.contains(value),
            None => value.is_finite(),
        };
        if !ok {
            return Err(Rejected { slot, value });
        }
    }
    Ok(())
}

/// The last guard before the encoder: every non-finite rate, or one with `|r| > max_abs`, becomes
/// 0. Returns how many were replaced. O(len), no allocation.
#[inline]
pub fn sanitize_rates(rates: &mut [f64], max_abs: f64) -> usize {
    let mut n = 0;
    for r in rates.iter_mut() {
        if !(r.is_finite() && r.abs() <= max_abs) {
            *r = 0.0;
            n += 1;
        }
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_validation() {
        let r = InputRanges::default();
        let kinds = [SignalKind::Finite, SignalKind::Omega, SignalKind::VN];
        assert!(validate_frame(&[1.0, 377.0, 340.0], &kinds, &r).is_ok());
        assert_eq!(
            validate_frame(&[1.0, 377.0, 2000.0], &kinds, &r),
            Err(Rejected {
                slot: 2,
                value: 2000.0
            })
        );
        let e = validate_frame(&[f64::INFINITY, 377.0, 340.0], &kinds, &r).unwrap_err();
        assert_eq!(e.slot, 0);
        let e = validate_frame(&[1.0, 377.0, 340.0, f64::NAN], &kinds, &r).unwrap_err();
        assert_eq!(e.slot, 3);
        assert!(e.value.is_nan());
    }

    #[test]
    fn sanitize_counts_and_zeroes() {
        let mut u = [1.0, f64::NAN, -5.0, f64::NEG_INFINITY, 1e9, -0.5];
        assert_eq!(sanitize_rates(&mut u, 100.0), 3);
        assert_eq!(u, [1.0, 0.0, -5.0, 0.0, 0.0, -0.5]);
        assert!(u.iter().all(|v| v.is_finite()));
    }
}
