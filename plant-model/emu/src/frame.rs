//! The frames on the wire, seen from the plant, port by port: a controller frame is received,
//! validated (length, finite values, `mode` word) and counted, and its rates held (ZOH) for the
//! port's DGs; the plant frame is filled from the measurement of the port's DGs and sent, or
//! the last one sent again for a duplicate.

use std::ops::Range;

use plant_model::DgMeasurement;

use crate::port::Port;
use crate::Emulator;

/// Controller `mode` word: sync (lockstep: answer without advancing; realtime: zero rates).
pub const MODE_SYNC: f64 = 0.0;
/// Controller `mode` word: run (apply the rates).
pub const MODE_RUN: f64 = 1.0;
/// Controller `mode` word: fail-safe (the controller asks for zero rates).
pub const MODE_FAILSAFE: f64 = 2.0;

/// `echo_seq` sent before any controller frame was taken (the protocol's constant).
pub use hil_bridge::signals::NO_ECHO;

/// The plant's state of one DG as the wire reports it: the boundary between the plant model
/// (`plant_model::DgMeasurement`, which knows nothing of the wire) and the firmware's one
/// measurement type (`hil_bridge::signals::DgMeasurement`). `resync sim` uses it too, so both
/// report the same values. O(1).
pub fn measurement(m: &plant_model::DgMeasurement) -> hil_bridge::signals::DgMeasurement {
    hil_bridge::signals::DgMeasurement {
        omega: m.omega,
        v_od: m.v_od,
        p: m.p,
        q: m.q,
        omega_n: m.omega_n,
        v_n: m.v_n,
    }
}

/// What a validated controller frame asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Cmd {
    Sync,
    Run,
    FailSafe,
}

/// What one receive produced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Taken {
    Nothing,
    Valid(u32, Cmd),
    Rejected,
}

/// Why a controller frame was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Refusal {
    Length,
    NonFinite,
    Mode,
}

impl Port {
    /// Validate the frame in `rx[..count]`. O(slots), no allocation.
    fn validate(&self, count: usize) -> Result<(u32, Cmd), Refusal> {
        let l = &self.ctrl_layout;
        if count != l.len {
            return Err(Refusal::Length);
        }
        let v = self.rx.get(..count).ok_or(Refusal::Length)?;
        if v.iter().any(|x| !x.is_finite()) {
            return Err(Refusal::NonFinite);
        }
        let cmd = match l.mode.and_then(|s| v.get(s).copied()) {
            None => Cmd::Run,
            Some(m) if m == MODE_RUN => Cmd::Run,
            Some(m) if m == MODE_SYNC => Cmd::Sync,
            Some(m) if m == MODE_FAILSAFE => Cmd::FailSafe,
            Some(_) => return Err(Refusal::Mode),
        };
        let seq = hil_bridge::signals::slot_u32(v.get(l.seq).copied().unwrap_or(0.0));
        Ok((seq, cmd))
    }

    /// Receive the newest controller frame and validate it; count it. No allocation.
    pub(crate) fn take_frame(&mut self, now_ns: u64) -> Taken {
        let Some(h) = self
            .link
            .recv_latest(now_ns, &mut self.rx)
            .map(|r| r.header)
        else {
            return Taken::Nothing;
        };
        match self.validate(h.count) {
            Ok((slot_seq, cmd)) => {
                // The seq slot: the sender's own counter, the one the link tracked
                // (docs/protocol.md, which field is authoritative).
                let seq = slot_seq;
                let r = &mut self.report;
                r.frames_received += 1;
                match cmd {
                    Cmd::Sync => r.sync_frames += 1,
                    Cmd::Run => {}
                    Cmd::FailSafe => r.failsafe_frames += 1,
                }
                Taken::Valid(seq, cmd)
            }
            Err(why) => {
                let r = &mut self.report;
                r.rejected += 1;
                match why {
                    Refusal::Length => r.rejected_length += 1,
                    Refusal::NonFinite => r.rejected_nonfinite += 1,
                    Refusal::Mode => r.rejected_mode += 1,
                }
                Taken::Rejected
            }
        }
    }

    /// Copy the rates of the frame in `rx` into the held rates of the port's DGs, `u` being
    /// every plant DG's. O(DGs of the port).
    pub(crate) fn hold_rates(&self, u: &mut [(f64, f64)]) {
        let Some(u) = u.get_mut(self.dgs.clone()) else {
            return;
        };
        for (u, s) in u.iter_mut().zip(self.ctrl_layout.dg.iter()) {
            let get = |i: usize| self.rx.get(i).copied().unwrap_or(0.0);
            *u = (get(s.u_f), get(s.u_v));
        }
    }

    /// Fill the plant frame from `meas` (every plant DG's) for the port's DGs, with `t_sim`
    /// and `echo`, and send it with the port's next plant `seq`. O(slots), no allocation.
    fn send(&mut self, now_ns: u64, t_sim: f64, echo: Option<u32>, meas: &[DgMeasurement]) {
        let seq = self.sent as u32;
        let l = &self.plant_layout;
        let tx = &mut self.tx;
        let mut put = |slot: usize, v: f64| {
            if let Some(d) = tx.get_mut(slot) {
                *d = v;
            }
        };
        put(l.seq, f64::from(seq));
        if let Some(s) = l.t_sim {
            put(s, t_sim);
        }
        if let Some(s) = l.echo_seq {
            put(s, echo.map_or(NO_ECHO, f64::from));
        }
        let meas = meas.get(self.dgs.clone()).unwrap_or(&[]);
        for (slots, m) in l.dg.iter().zip(meas.iter()) {
            let m = measurement(m);
            put(slots.omega, m.omega);
            put(slots.v_od, m.v_od);
            for (slot, v) in [(slots.p, m.p), (slots.q, m.q)] {
                if let Some(s) = slot {
                    put(s, v);
                }
            }
            put(slots.omega_n, m.omega_n);
            put(slots.v_n, m.v_n);
        }
        self.link.send_at(seq, &self.tx, now_ns);
        self.last_tx.copy_from_slice(&self.tx);
        self.sent += 1;
    }

    /// Send the last reply again under a new plant `seq` (a duplicate controller frame).
    pub(crate) fn resend_last(&mut self, now_ns: u64) {
        if self.sent == 0 {
            return;
        }
        let seq = self.sent as u32;
        let slot = self.plant_layout.seq;
        if let Some(d) = self.last_tx.get_mut(slot) {
            *d = f64::from(seq);
        }
        self.link.send_at(seq, &self.last_tx, now_ns);
        self.sent += 1;
        self.report.duplicates_replied += 1;
    }
}

impl Emulator {
    /// Measure the plant once and send each port in `ports` its DGs' measurement.
    /// O(DGs + slots of those ports), no allocation.
    pub(crate) fn send_measurements(&mut self, ports: Range<usize>, now_ns: u64) {
        self.plant.measure(&mut self.buf.meas);
        let t_sim = self.time();
        // Through a delay line the echo names the frame acting now, not the last taken.
        let line_echo = self.line.as_ref().map(|line| line.echo());
        for port in self.ports.get_mut(ports).unwrap_or(&mut []) {
            let echo = line_echo.unwrap_or(port.last_seq);
            port.send(now_ns, t_sim, echo, &self.buf.meas);
        }
    }
}
