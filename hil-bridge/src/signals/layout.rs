//! A map resolved to slot indices: what the cycle reads from a plant frame and writes into a
//! controller frame, O(1) and allocation-free.

use serde::Serialize;

use super::MAX_DG;
use crate::wire::IntSlots;

#[inline]
fn get(values: &[f64], slot: usize) -> f64 {
    values.get(slot).copied().unwrap_or(f64::NAN)
}

#[inline]
fn put(out: &mut [f64], slot: usize, v: f64) {
    if let Some(d) = out.get_mut(slot) {
        *d = v;
    }
}

/// Slots of one DG's measurements in a plant → controller frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct DgSlots {
    /// Slot of `dgK.omega`.
    pub omega: usize,
    /// Slot of `dgK.v_od`.
    pub v_od: usize,
    /// Slot of `dgK.p`, if mapped (the law does not need P: it is reported only).
    pub p: Option<usize>,
    /// Slot of `dgK.q`, if mapped (reported only).
    pub q: Option<usize>,
    /// Slot of `dgK.omega_n`.
    pub omega_n: usize,
    /// Slot of `dgK.v_n`.
    pub v_n: usize,
}

/// One DG's measurements: the one measurement type of the firmware. The link reads it from a
/// plant frame ([`DgSlots::read`]), the law steps on it (`controller::law::Law::step` reads ω,
/// v_od, ω_n, V_n), the telemetry row reports it. The plant model has its own state type
/// (`plant_model::DgMeasurement`, which knows nothing of the wire); the emulator and `resync
/// sim` convert it here at their boundary.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize)]
pub struct DgMeasurement {
    /// Angular frequency ω_i, rad/s.
    pub omega: f64,
    /// d-axis output voltage v_odi, V.
    pub v_od: f64,
    /// Active power P_i, W.
    pub p: f64,
    /// Reactive power Q_i, var.
    pub q: f64,
    /// Frequency setpoint ω_ni, rad/s.
    pub omega_n: f64,
    /// Voltage setpoint V_ni, V.
    pub v_n: f64,
}

impl DgSlots {
    /// Read this DG's values (NaN for an unmapped `p`/`q`, and for a slot past `values`, which
    /// a validated layout and a frame of `layout.len` values never produce). O(1), no
    /// allocation.
    #[inline]
    pub fn read(&self, values: &[f64]) -> DgMeasurement {
        DgMeasurement {
            omega: get(values, self.omega),
            v_od: get(values, self.v_od),
            p: self.p.map_or(f64::NAN, |s| get(values, s)),
            q: self.q.map_or(f64::NAN, |s| get(values, s)),
            omega_n: get(values, self.omega_n),
            v_n: get(values, self.v_n),
        }
    }
}

/// `echo_seq` of a plant frame sent before the plant took any controller frame.
pub const NO_ECHO: f64 = -1.0;

/// The sequence number an `echo_seq` slot value names: `None` for −1 ("no frame taken yet"),
/// a fraction, or a value outside `−2³¹..2³²`; a negative value otherwise is a u32 counter past
/// 2³¹ read back from a villas-binary integer slot ([`slot_u32`]). O(1).
#[inline]
pub fn echoed_seq(v: f64) -> Option<u32> {
    (v != NO_ECHO && v >= -2_147_483_648.0 && v <= f64::from(u32::MAX) && v.fract() == 0.0)
        .then(|| slot_u32(v))
}

/// A counter slot (`seq`, `echo_seq`) as a u32: the value's 32 bits, so a villas-binary integer
/// slot that came back negative (a counter past 2³¹, sent as the same 32 bits) reads as the
/// counter; other values saturate as `as u32` does. O(1).
#[inline]
pub fn slot_u32(v: f64) -> u32 {
    if v < 0.0 {
        v as i64 as u32
    } else {
        v as u32
    }
}

/// A plant → controller map resolved to slot indices.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PlantFrameLayout {
    /// Values per frame.
    pub len: usize,
    /// Slot of `seq`.
    pub seq: usize,
    /// Slot of `t_sim`, if mapped.
    pub t_sim: Option<usize>,
    /// Slot of `echo_seq`, if mapped.
    pub echo_seq: Option<usize>,
    /// Per DG, index 0 = `dg1`.
    pub dg: heapless::Vec<DgSlots, MAX_DG>,
}

impl PlantFrameLayout {
    /// `seq` as carried in its slot ([`slot_u32`]). O(1).
    #[inline]
    pub fn seq(&self, values: &[f64]) -> u32 {
        slot_u32(get(values, self.seq))
    }

    /// The slots a villas-binary plant frame carries as integers: `seq` and `echo_seq`.
    pub fn int_slots(&self) -> IntSlots {
        let ints = IntSlots::NONE.with(self.seq);
        self.echo_seq.map_or(ints, |s| ints.with(s))
    }

    /// `echo_seq`, if mapped and it names a frame ([`echoed_seq`]: not −1, "none taken
    /// yet"). O(1).
    #[inline]
    pub fn echo_seq(&self, values: &[f64]) -> Option<u32> {
        self.echo_seq.and_then(|s| echoed_seq(get(values, s)))
    }

    /// `t_sim`, if mapped. O(1).
    #[inline]
    pub fn t_sim(&self, values: &[f64]) -> Option<f64> {
        self.t_sim.map(|s| get(values, s))
    }
}

/// Slots of one DG's rates in a controller → plant frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct DgCmdSlots {
    /// Slot of `dgK.u_f` (frequency rate, rad/s²).
    pub u_f: usize,
    /// Slot of `dgK.u_v` (voltage rate, V/s).
    pub u_v: usize,
}

/// A controller → plant map resolved to slot indices.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ControllerFrameLayout {
    /// Values per frame.
    pub len: usize,
    /// Slot of `seq`.
    pub seq: usize,
    /// Slot of `echo_seq`, if mapped.
    pub echo_seq: Option<usize>,
    /// Slot of `mode`, if mapped.
    pub mode: Option<usize>,
    /// Per DG, index 0 = `dg1`.
    pub dg: heapless::Vec<DgCmdSlots, MAX_DG>,
}

impl ControllerFrameLayout {
    /// The slots a villas-binary controller frame carries as integers: `seq`, `echo_seq`
    /// and `mode`.
    pub fn int_slots(&self) -> IntSlots {
        let mut ints = IntSlots::NONE.with(self.seq);
        for s in [self.echo_seq, self.mode].into_iter().flatten() {
            ints = ints.with(s);
        }
        ints
    }

    /// Fill `out` (at least `len` values) with one frame: `seq`, `echo_seq` (−1, [`NO_ECHO`],
    /// when `None`: no plant frame taken yet) and `mode` where mapped, and `(u_f, u_v)` per DG
    /// from `rates` (missing DGs get 0). O(slots), no allocation.
    pub fn write(
        &self,
        out: &mut [f64],
        seq: u32,
        echo_seq: Option<u32>,
        mode: f64,
        rates: &[(f64, f64)],
    ) {
        put(out, self.seq, f64::from(seq));
        if let Some(s) = self.echo_seq {
            put(out, s, echo_seq.map_or(NO_ECHO, f64::from));
        }
        if let Some(s) = self.mode {
            put(out, s, mode);
        }
        for (i, slots) in self.dg.iter().enumerate() {
            let (u_f, u_v) = rates.get(i).copied().unwrap_or((0.0, 0.0));
            put(out, slots.u_f, u_f);
            put(out, slots.u_v, u_v);
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::signals::SignalMaps;

    #[test]
    fn layouts_read_and_write() {
        let maps = SignalMaps::default_for(2);
        let l = maps.plant_layout();
        let v: Vec<f64> = (0..l.len).map(|i| i as f64).collect();
        assert_eq!(l.seq(&v), 0);
        assert_eq!(l.echo_seq(&v), Some(2));
        let m = l.dg[1].read(&v);
        assert_eq!((m.omega, m.v_n), (9.0, 14.0));
        let c = maps.controller_layout();
        let mut out = [f64::NAN; 7];
        c.write(&mut out, 7, Some(5), 1.0, &[(0.1, 0.2), (0.3, 0.4)]);
        assert_eq!(out, [7.0, 5.0, 0.1, 0.2, 0.3, 0.4, 1.0]);
        c.write(&mut out, 0, None, 1.0, &[(0.1, 0.2), (0.3, 0.4)]);
        assert_eq!(out[1], -1.0, "no plant frame taken yet");
    }

    #[test]
    fn echo_and_counter_slots() {
        use super::{echoed_seq, slot_u32};
        assert_eq!(echoed_seq(-1.0), None);
        assert_eq!(echoed_seq(0.0), Some(0));
        assert_eq!(echoed_seq(2.5), None);
        assert_eq!(echoed_seq(f64::NAN), None);
        assert_eq!(echoed_seq(-2.0), Some(u32::MAX - 1));
        assert_eq!(slot_u32(f64::from(u32::MAX)), u32::MAX);
        assert_eq!(slot_u32(-2_147_483_643.0), (1u32 << 31) + 5);
    }
}
