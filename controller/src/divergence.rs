//! The divergence envelope: a run whose DG frequency or voltage leaves it stops and says so
//! (`resync sim` stops its loop; the firmware sends the fail-safe frame and stops). The same
//! check serves both, so a diverged `sim` and a diverged lockstep SIL stop at the same step.

use serde::{Deserialize, Serialize};

/// When a run counts as diverged (the scenario's `[report.divergence]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DivergenceConfig {
    /// |f_i − f_nominal| above this, in Hz.
    pub f_dev_hz: f64,
    /// v_od below this, in V.
    pub vod_min_v: f64,
    /// v_od above this, in V.
    pub vod_max_v: f64,
}

/// The envelope a run is checked against: the limits around a nominal frequency.
#[derive(Clone, Debug, PartialEq)]
pub struct Envelope {
    /// The nominal frequency the deviation is measured from, Hz.
    pub f_nominal_hz: f64,
    /// The limits.
    pub limits: DivergenceConfig,
}

/// A measurement outside the divergence envelope.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Diverged {
    /// DG number, from 1.
    pub dg: usize,
    /// Its frequency, Hz.
    pub f_hz: f64,
    /// Its terminal voltage v_od, V.
    pub v_od: f64,
}

impl std::fmt::Display for Diverged {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "DG{} left the divergence envelope: f = {:.3} Hz, v_od = {:.1} V",
            self.dg, self.f_hz, self.v_od
        )
    }
}

impl Envelope {
    /// Checks each DG's (f_i in Hz, v_odi in V); the first DG outside the envelope. O(N), no
    /// allocation (the firmware cycle calls it every step).
    pub fn check(&self, f_and_vod: impl Iterator<Item = (f64, f64)>) -> Option<Diverged> {
        let d = &self.limits;
        for (i, (f_hz, v_od)) in f_and_vod.enumerate() {
            let f_ok = (f_hz - self.f_nominal_hz).abs() <= d.f_dev_hz;
            let v_ok = v_od >= d.vod_min_v && v_od <= d.vod_max_v;
            if !(f_ok && v_ok) {
                return Some(Diverged {
                    dg: i + 1,
                    f_hz,
                    v_od,
                });
            }
        }
        None
    }
}
