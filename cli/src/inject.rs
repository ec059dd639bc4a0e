//! `[attack] at = "controller"`: the controller adds the attack μ (eq 5+) to the rates it sends,
//! for a lab whose plant model has no attack block. A [`Transport`] wrapper around the link, so
//! the firmware cycle is the same for both sites: the cycle hands its frame to
//! [`ControllerAttack::send_at`], which adds μ(t) to every DG's `u_f`, `u_v` slot of a
//! [`mode::RUN`] frame before the inner link encodes it. Sync and fail-safe frames pass
//! unchanged (a fail-safe frame's rates stay zero). t is the plant's time of the newest frame
//! received, `t_sim` minus the first frame's `t_sim` (the law's clock in on-frame clocking),
//! so μ is the μ the plant would have added at the period the rates answer; before the first
//! plant frame, t = 0.
//!
//! The session record holds the frames as they went on the wire (μ added), so `resync replay`
//! refuses a scenario with `at = "controller"`; `summary.json` says `"attack_at": "controller"`.

use controller::firmware::mode;
use hil_bridge::link::{Received, SendOutcome, Transport, TransportWrapper};
use hil_bridge::signals::{ControllerFrameLayout, PlantFrameLayout, MAX_DG};
use plant_model::attack::Attack;

/// Most values of a controller frame this wrapper copies (the firmware's limit).
const MAX_VALUES: usize = controller::firmware::MAX_VALUES;

/// The link with μ added to the rates of each RUN frame. Built once; `send_at` and
/// `recv_latest` are O(values + attack signals), no allocation. Everything else is the inner
/// link's: `sent_bytes` is the datagram as it went on the wire, μ added.
pub struct ControllerAttack<T: Transport> {
    inner: T,
    attack: Attack,
    plant: PlantFrameLayout,
    ctrl: ControllerFrameLayout,
    n: usize,
    /// `t_sim` of the first plant frame.
    t0: Option<f64>,
    /// The plant's time of the newest frame, s since the first.
    t: f64,
    mu: [(f64, f64); MAX_DG],
    out: [f64; MAX_VALUES],
}

impl<T: Transport> ControllerAttack<T> {
    /// Wraps `inner`; `plant` and `ctrl` are the run's layouts, `n` its DG count.
    pub fn new(
        inner: T,
        attack: Attack,
        plant: PlantFrameLayout,
        ctrl: ControllerFrameLayout,
        n: usize,
    ) -> Self {
        ControllerAttack {
            inner,
            attack,
            plant,
            ctrl,
            n: n.min(MAX_DG),
            t0: None,
            t: 0.0,
            mu: [(0.0, 0.0); MAX_DG],
            out: [0.0; MAX_VALUES],
        }
    }
}

impl<T: Transport> TransportWrapper for ControllerAttack<T> {
    type Inner = T;

    fn inner(&self) -> &T {
        &self.inner
    }

    fn inner_mut(&mut self) -> &mut T {
        &mut self.inner
    }

    fn recv_latest(&mut self, now_ns: u64, values: &mut [f64]) -> Option<Received<'_>> {
        let r = self.inner.recv_latest(now_ns, values)?;
        if let Some(ts) = self.plant.t_sim(values).filter(|v| v.is_finite()) {
            let t0 = *self.t0.get_or_insert(ts);
            self.t = (ts - t0).max(0.0);
        }
        Some(r)
    }

    fn send_at(&mut self, seq: u32, values: &[f64], now_ns: u64) -> SendOutcome {
        let run = self.ctrl.mode.and_then(|s| values.get(s)) == Some(&mode::RUN);
        if !run || values.len() > MAX_VALUES {
            return self.inner.send_at(seq, values, now_ns);
        }
        let out = &mut self.out[..values.len()];
        out.copy_from_slice(values);
        self.attack.eval(self.t, &mut self.mu[..self.n]);
        for (slots, mu) in self.ctrl.dg.iter().zip(&self.mu[..self.n]) {
            if let Some(u) = out.get_mut(slots.u_f) {
                *u += mu.0;
            }
            if let Some(u) = out.get_mut(slots.u_v) {
                *u += mu.1;
            }
        }
        self.inner.send_at(seq, &self.out[..values.len()], now_ns)
    }
}
