//! The delay-aware discretisation of eqs 20–21 (`law.delay_compensation`, `docs/law.md`):
//! what an agent remembers of the rates it sent, so that the rates still in flight to the
//! plant can be predicted and the actuation residual attributed to the rate the plant
//! actually applied.
//!
//! With the plant reporting, every period, which of our frames it applied (`echo_seq`), the
//! lag L = (our last seq) − echo counts the frames sent after the applied one. At step k the
//! plant integrated u_{k−1−L} over the last period, and u_{k−L}, …, u_{k−1} are in flight:
//! they act, one period each, before the rate computed now does. [`RateHistory`] keeps the
//! last [`HISTORY`] rates sent, so both are O(L) reads with no allocation.

/// Rates remembered per agent; a lag of `HISTORY` or more cannot be attributed (the step is
/// then distrusted).
pub const HISTORY: usize = 16;

/// The last [`HISTORY`] rates (u_f, u_v) one agent sent, newest first. O(1) push, no
/// allocation.
#[derive(Clone, Copy, Debug)]
pub struct RateHistory {
    buf: [(f64, f64); HISTORY],
    /// Index of the newest entry.
    head: usize,
}

impl Default for RateHistory {
    fn default() -> Self {
        RateHistory {
            buf: [(0.0, 0.0); HISTORY],
            head: 0,
        }
    }
}

impl RateHistory {
    /// Records the rate just sent. O(1).
    pub fn push(&mut self, u: (f64, f64)) {
        self.head = (self.head + 1) % HISTORY;
        self.buf[self.head] = u;
    }

    /// u_{k−1−j}: the rate sent j frames before the newest (j < HISTORY; zero before the
    /// first push, the rate a plant holds before it has any frame). O(1).
    pub fn get(&self, j: usize) -> (f64, f64) {
        self.buf[(self.head + HISTORY - j % HISTORY) % HISTORY]
    }

    /// Σ_{j<lag} u_{k−1−j}: the rates in flight when the plant applied the frame `lag` before
    /// the newest (lag ≤ HISTORY). O(lag).
    pub fn in_flight(&self, lag: usize) -> (f64, f64) {
        (0..lag.min(HISTORY)).fold((0.0, 0.0), |s, j| {
            let u = self.get(j);
            (s.0 + u.0, s.1 + u.1)
        })
    }

    /// Forgets everything: the plant holds zero rates (FailSafe, a plant restart). O(HISTORY).
    pub fn clear(&mut self) {
        *self = RateHistory::default();
    }
}

/// The longest step horizon, periods.
pub const MAX_HORIZON: usize = 32;

/// The longest lag window `law.horizon_lag_window` may ask for, frames.
pub const MAX_LAG_WINDOW: usize = 256;

/// One small count per law step over the last steps (`law.horizon_lag_window`): the plant's
/// lag L, whose changes from frame to frame a dead-beat step cannot predict, and the number
/// of periods between law steps, for which a rate may be held before it is corrected. Fixed
/// capacity, no allocation.
#[derive(Clone, Copy, Debug)]
pub struct FrameWindow {
    buf: [u8; MAX_LAG_WINDOW],
    /// Steps watched (0: none; the spread and the maximum are then 0).
    len: usize,
    /// Entries written so far, up to `len`.
    filled: usize,
    /// Where the next count goes.
    next: usize,
}

impl FrameWindow {
    /// A window over the last `len` steps (at most [`MAX_LAG_WINDOW`]).
    pub fn new(len: usize) -> Self {
        FrameWindow {
            buf: [0; MAX_LAG_WINDOW],
            len: len.min(MAX_LAG_WINDOW),
            filled: 0,
            next: 0,
        }
    }

    /// Records one step's count (saturated at 255). O(1).
    pub fn push(&mut self, count: usize) {
        if self.len == 0 {
            return;
        }
        self.buf[self.next] = count.min(u8::MAX as usize) as u8;
        self.next = (self.next + 1) % self.len;
        self.filled = (self.filled + 1).min(self.len);
    }

    /// The largest count in the window (0 while it is empty). O(len).
    pub fn max(&self) -> usize {
        self.buf[..self.filled].iter().copied().max().unwrap_or(0) as usize
    }

    /// max − min over the window (0 while it is empty). O(len).
    pub fn spread(&self) -> usize {
        let seen = &self.buf[..self.filled];
        match (seen.iter().max(), seen.iter().min()) {
            (Some(hi), Some(lo)) => (hi - lo) as usize,
            _ => 0,
        }
    }
}

/// The step horizon M, periods: at least ⌈horizon_min_s/h⌉ (and one), and at least
/// G + L + the lag's spread, with G ≥ 1 the longest run of periods between two law steps in
/// the window (a rate sent now may be held that long before the next step corrects it); at
/// most [`MAX_HORIZON`]. O(1).
pub fn horizon(horizon_min_s: f64, dt: f64, lag: usize, lag_spread: usize, gap: usize) -> usize {
    let min = (horizon_min_s / dt - 1e-9).ceil().max(1.0) as usize;
    min.max(gap.max(1) + lag + lag_spread).min(MAX_HORIZON)
}

/// The lag L of a plant frame: how many of our frames were sent after the one its `echo_seq`
/// names. `last_sent` is our newest seq, `sent` how many we sent; `None` for no echo yet gives
/// L = `sent` (the plant has applied none of ours: it integrates zero, which
/// [`RateHistory::get`] returns beyond the pushes). O(1).
pub fn lag(last_sent: u32, echo: Option<u32>, sent: u32) -> u32 {
    match echo {
        Some(e) => last_sent.wrapping_sub(e),
        None => sent,
    }
}

/// The adaptation step solved jointly with the implicit own-agent step (delay-aware scheme,
/// `docs/law.md`): φ_{k+1} is driven by the predicted post-step error ξ̃, and ξ̃ is computed
/// with E = e^{φ_{k+1}}. The exact φ/φ̂ update is affine in the driver, φ_{k+1} = φ₀ + k_φ·|ξ̃|
/// (φ₀ = φ after a step with |ξ| = 0, k_φ its slope), and |ξ̃| decreases in φ, so
/// p = φ₀ + k_φ·|ξ̃(e^p)| has one root; it lies in [φ₀, φ₀ + k_φ|ξ_free|] and is found by
/// bisection to 1e-9. Returns (φ_{k+1}, whether it had to be clamped at φ_max, i.e. the root
/// lies beyond). O(40) evaluations of [`crate::law::implicit_error`].
pub fn implicit_adaptation(
    xi_free: f64,
    a: f64,
    eta: f64,
    phi0: f64,
    k_phi: f64,
    phi_max: f64,
) -> (f64, bool) {
    let excess =
        |p: f64| phi0 + k_phi * crate::law::implicit_error(xi_free, a, p.exp(), eta).abs() - p;
    if phi0 >= phi_max {
        return (phi_max, true);
    }
    let mut lo = phi0;
    let mut hi = (phi0 + k_phi * xi_free.abs()).min(phi_max);
    if excess(hi) > 0.0 {
        return (hi, hi >= phi_max);
    }
    while hi - lo > 1e-9 {
        let mid = 0.5 * (lo + hi);
        if excess(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (0.5 * (lo + hi), false)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn implicit_adaptation_is_its_fixed_point() {
        let (xi, a, eta, phi0, k) = (40.0, 0.04, 0.9, 1.0, 0.35);
        let (p, clamped) = implicit_adaptation(xi, a, eta, phi0, k, 12.0);
        assert!(!clamped);
        let x = crate::law::implicit_error(xi, a, p.exp(), eta).abs();
        assert!((phi0 + k * x - p).abs() < 1e-8, "{p} {x}");
        // Far below the explicit jump φ₀ + k·|ξ| = 15 that would hit φ_max = 12.
        assert!(p < 8.0, "{p}");
        let (p, clamped) = implicit_adaptation(1e6, a, eta, phi0, k, 12.0);
        assert!(clamped && p == 12.0);
    }

    #[test]
    fn history_is_newest_first_and_sums_in_flight() {
        let mut h = RateHistory::default();
        for k in 1..=5 {
            h.push((k as f64, -(k as f64)));
        }
        assert_eq!(h.get(0), (5.0, -5.0));
        assert_eq!(h.get(2), (3.0, -3.0));
        assert_eq!(h.get(7), (0.0, 0.0));
        assert_eq!(h.in_flight(0), (0.0, 0.0));
        assert_eq!(h.in_flight(2), (9.0, -9.0));
        h.clear();
        assert_eq!(h.get(0), (0.0, 0.0));
    }

    #[test]
    fn frame_window_spread_and_max_forget_old_steps() {
        let mut w = FrameWindow::new(4);
        assert_eq!(w.spread(), 0);
        for l in [1, 1, 3, 1] {
            w.push(l);
        }
        assert_eq!((w.spread(), w.max()), (2, 3));
        for _ in 0..4 {
            w.push(2);
        }
        assert_eq!((w.spread(), w.max()), (0, 2), "the 3 left the window");
        let mut off = FrameWindow::new(0);
        off.push(1);
        off.push(9);
        assert_eq!(off.spread(), 0);
    }

    #[test]
    fn horizon_is_the_longer_of_time_and_lag_gap_and_spread() {
        assert_eq!(horizon(3e-4, 1e-3, 0, 0, 1), 1);
        assert_eq!(horizon(3e-4, 1e-4, 0, 0, 1), 3);
        assert_eq!(horizon(3e-4, 1e-3, 0, 2, 1), 3);
        assert_eq!(horizon(3e-4, 1e-3, 2, 1, 1), 4);
        assert_eq!(horizon(0.0, 1e-3, 0, 0, 0), 1);
        assert_eq!(horizon(3e-4, 1e-3, 0, 200, 1), MAX_HORIZON);
        assert_eq!(horizon(3e-4, 2e-4, 0, 0, 1), 2, "1.5 periods round up");
        // Steps 4 periods apart: a rate is held 4 periods, the horizon covers them.
        assert_eq!(horizon(2e-3, 1e-3, 0, 0, 4), 4);
        assert_eq!(horizon(2e-3, 1e-3, 1, 1, 4), 6);
    }

    #[test]
    fn lag_counts_frames_after_the_echo() {
        assert_eq!(lag(10, Some(10), 11), 0);
        assert_eq!(lag(10, Some(8), 11), 2);
        assert_eq!(lag(1, Some(u32::MAX), 5), 2);
        assert_eq!(lag(2, None, 3), 3);
    }
}
