//! A deterministic actuation link: transport delay, jitter and loss of the controller's frames
//! on their way to the plant, in *plant time* (whole plant steps), so `resync sim` and the
//! lockstep `op5650-emu` apply the same rates at the same plant step and stay equal bit for
//! bit.
//!
//! Controller frame k (its rates computed from the measurement at t_k = k·h) arrives at plant
//! step `(k + D)·n + round(U/Δ) + round(J·w_k/Δ)`, n = plant steps per period, Δ = plant step,
//! D = `delay-periods`, U = `delay-us`, J = `jitter-us`, w_k ∈ [0, 1) drawn by seed; it is
//! lost with probability `loss` (a second draw). From its arrival on the plant integrates
//! ū = u_k + μ(t) (eq 5+, μ evaluated at the start of the period as everywhere) — unless a
//! newer frame has already arrived (newest by sequence wins, as `Link::recv_latest`). Until
//! the first frame arrives the rates are zero. So with `delay-us=200` at 1 kHz the previous
//! rate acts for the first 200 µs of each period and the new one for the rest; with
//! `delay-periods=1` frame k acts over [t_{k+1}, t_{k+2}]. The plant reports, with every
//! measurement, the sequence of the frame acting at the end of the period ([`DelayLine::echo`],
//! the protocol's `echo_seq`).
//!
//! Every frame draws exactly two values from a SplitMix64 generator (`resync_rng`, the one
//! `hil_bridge::fault` draws from) seeded by `seed`, so frame k's fate depends only on the
//! seed and k: runs replay bit for bit.

use std::fmt;
use std::str::FromStr;

use resync_rng::SplitMix64;

use crate::{Plant, PlantError};

/// Frames in flight the line holds (a full line drops the oldest; see [`DelayLine::offer`]).
pub const LINE_CAPACITY: usize = 64;

/// The faults of the actuation link. `Default` is a clean link (frame k acts over
/// [t_k, t_{k+1}], exactly `resync sim`'s order).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct ActuationFaults {
    /// Whole periods of transport delay D.
    pub delay_periods: u32,
    /// Further fixed delay U, µs (rounded to plant steps).
    pub delay_us: u64,
    /// Uniform extra delay in [0, J), µs, drawn per frame.
    pub jitter_us: u64,
    /// Probability a frame is lost.
    pub loss: f64,
    /// Seed of the draws.
    pub seed: u64,
}

impl ActuationFaults {
    /// True when nothing is injected.
    pub fn is_clean(&self) -> bool {
        self.delay_periods == 0 && self.delay_us == 0 && self.jitter_us == 0 && self.loss == 0.0
    }
}

/// A `--faults` item this link does not know or cannot take.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ActuationFaultsError(pub String);

impl fmt::Display for ActuationFaultsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "--faults: {}", self.0)
    }
}

impl std::error::Error for ActuationFaultsError {}

impl FromStr for ActuationFaults {
    type Err = ActuationFaultsError;
    /// `delay-periods=D,delay-us=U,jitter-us=J,loss=P,seed=S`, any subset, comma-separated.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let mut f = ActuationFaults {
            seed: 1,
            ..ActuationFaults::default()
        };
        for item in s.split(',').map(str::trim).filter(|i| !i.is_empty()) {
            let (k, v) = item
                .split_once('=')
                .ok_or_else(|| ActuationFaultsError(format!("{item}: expected key=value")))?;
            let bad = |why: &str| ActuationFaultsError(format!("{item}: {why}"));
            let int = |v: &str| v.parse::<u64>().map_err(|_| bad("not a whole number"));
            match k {
                "delay-periods" => {
                    let d = int(v)?;
                    if d > 16 {
                        return Err(bad("at most 16 periods"));
                    }
                    f.delay_periods = d as u32;
                }
                "delay-us" | "jitter-us" => {
                    let us = int(v)?;
                    if us > 100_000 {
                        return Err(bad("at most 100 000 µs"));
                    }
                    if k == "delay-us" {
                        f.delay_us = us;
                    } else {
                        f.jitter_us = us;
                    }
                }
                "loss" => {
                    let p: f64 = v.parse().map_err(|_| bad("not a number"))?;
                    if !(0.0..1.0).contains(&p) {
                        return Err(bad("a probability in [0, 1)"));
                    }
                    f.loss = p;
                }
                "seed" => f.seed = int(v)?,
                _ => {
                    return Err(bad(
                        "unknown key (delay-periods, delay-us, jitter-us, loss, seed)",
                    ))
                }
            }
        }
        Ok(f)
    }
}

/// Counters of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct ActuationStats {
    /// Frames offered to the line ([`DelayLine::offer`]).
    pub offered: u64,
    /// Frames lost by the `loss` draw (never queued).
    pub lost: u64,
    /// Arrived after a newer frame (never applied).
    pub overtaken: u64,
    /// Dropped because the line was full.
    pub overflow: u64,
    /// Frames whose rates reached the plant (newest sequence at their arrival).
    pub applied: u64,
}

#[derive(Clone, Copy, Debug)]
struct Pending {
    seq: u32,
    due: u64,
}

/// The actuation link between a controller and a [`Plant`]. Sized once in [`DelayLine::new`];
/// [`DelayLine::offer`] and [`DelayLine::advance`] allocate nothing.
#[derive(Clone, Debug)]
pub struct DelayLine {
    faults: ActuationFaults,
    n_dg: usize,
    /// Plant steps per period n and the step Δ [s].
    steps_per_period: u64,
    step_s: f64,
    pending: Vec<Pending>,
    /// Rates of each pending entry, `n_dg` pairs per entry, same index as `pending`.
    rates: Vec<(f64, f64)>,
    applied_seq: Option<u32>,
    applied: Box<[(f64, f64)]>,
    u_f: Box<[f64]>,
    u_v: Box<[f64]>,
    rng: SplitMix64,
    stats: ActuationStats,
}

impl DelayLine {
    /// A line for `plant` exchanging every `period_s` (a whole multiple of the plant step).
    /// Allocates; call at start-up.
    pub fn new(
        faults: ActuationFaults,
        plant: &Plant,
        period_s: f64,
    ) -> Result<DelayLine, PlantError> {
        let n = plant.n_dg();
        Ok(DelayLine {
            faults,
            n_dg: n,
            steps_per_period: plant.steps_per(period_s)?.max(1),
            step_s: plant.step_size(),
            pending: Vec::with_capacity(LINE_CAPACITY),
            rates: Vec::with_capacity(LINE_CAPACITY * n),
            applied_seq: None,
            applied: vec![(0.0, 0.0); n].into(),
            u_f: vec![0.0; n].into(),
            u_v: vec![0.0; n].into(),
            rng: SplitMix64::new(faults.seed),
            stats: ActuationStats::default(),
        })
    }

    /// The faults this line injects.
    pub fn faults(&self) -> &ActuationFaults {
        &self.faults
    }

    /// The counters so far.
    pub fn stats(&self) -> ActuationStats {
        self.stats
    }

    /// The sequence of the frame acting now (the protocol's `echo_seq`); `None` before any.
    pub fn echo(&self) -> Option<u32> {
        self.applied_seq
    }

    /// Forgets every frame in flight and the applied rates (a restarted plant). O(1).
    pub fn clear(&mut self) {
        self.pending.clear();
        self.rates.clear();
        self.applied_seq = None;
        self.applied.iter_mut().for_each(|r| *r = (0.0, 0.0));
    }

    /// Controller frame `seq` with `rates` (one pair per DG), sent at the start of period
    /// `k` (plant time k·h). Draws its fate (two draws, whatever happens). Returns false if it
    /// is lost. O(DGs); a full line drops its oldest entry (counted).
    pub fn offer(&mut self, k: u64, seq: u32, rates: &[(f64, f64)]) -> bool {
        self.stats.offered += 1;
        let lost = self.rng.next_unit() < self.faults.loss;
        let w = self.rng.next_unit();
        if lost {
            self.stats.lost += 1;
            return false;
        }
        let steps = |us: f64| (us * 1e-6 / self.step_s).round() as u64;
        let due = (k + u64::from(self.faults.delay_periods)) * self.steps_per_period
            + steps(self.faults.delay_us as f64)
            + steps(self.faults.jitter_us as f64 * w);
        if self.pending.len() == LINE_CAPACITY {
            self.remove(0);
            self.stats.overflow += 1;
        }
        self.pending.push(Pending { seq, due });
        self.rates.extend(rates.iter().take(self.n_dg).copied());
        true
    }

    fn remove(&mut self, i: usize) {
        self.pending.remove(i);
        self.rates.drain(i * self.n_dg..(i + 1) * self.n_dg);
    }

    /// Applies every frame due at or before plant step `now` (newest sequence wins). O(Q·DGs).
    fn release(&mut self, now: u64) {
        let mut i = 0;
        while i < self.pending.len() {
            let p = self.pending[i];
            if p.due > now {
                i += 1;
                continue;
            }
            let newer = self
                .applied_seq
                .map_or(true, |a| p.seq.wrapping_sub(a) as i32 > 0);
            if newer {
                self.applied_seq = Some(p.seq);
                let n = self.n_dg;
                self.applied
                    .copy_from_slice(&self.rates[i * n..(i + 1) * n]);
                self.stats.applied += 1;
            } else {
                self.stats.overtaken += 1;
            }
            self.remove(i);
        }
    }

    /// Integrates period `k` (plant steps [k·n, (k+1)·n)): the applied rates plus `mu`
    /// (μ(t_k), eq 5+, one (μ_f [rad/s²], μ_v [V/s]) pair per DG), switching to each frame at its arrival step. Without a switch inside
    /// the period this is one `set_rates` + `advance(period)`, bit for bit `resync sim`'s
    /// step. O(period steps + Q·DGs), no allocation.
    pub fn advance(
        &mut self,
        plant: &mut Plant,
        k: u64,
        mu: &[(f64, f64)],
    ) -> Result<(), PlantError> {
        let n = self.steps_per_period;
        let end = (k + 1) * n;
        let mut cursor = k * n;
        while cursor < end {
            self.release(cursor);
            let next = self
                .pending
                .iter()
                .map(|p| p.due)
                .filter(|&d| d > cursor && d < end)
                .min()
                .unwrap_or(end);
            let rates = self.applied.iter().zip(mu);
            for ((uf, uv), (a, m)) in self.u_f.iter_mut().zip(self.u_v.iter_mut()).zip(rates) {
                *uf = a.0 + m.0;
                *uv = a.1 + m.1;
            }
            plant.set_rates(&self.u_f, &self.u_v);
            plant.advance((next - cursor) as f64 * self.step_s)?;
            cursor = next;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::PlantParams;

    fn plant() -> Plant {
        Plant::new(&PlantParams::paper_4dg()).unwrap()
    }

    #[test]
    fn parses_and_refuses() {
        let f: ActuationFaults = "delay-periods=2,delay-us=200,jitter-us=50,loss=0.1,seed=9"
            .parse()
            .unwrap();
        assert_eq!(
            f,
            ActuationFaults {
                delay_periods: 2,
                delay_us: 200,
                jitter_us: 50,
                loss: 0.1,
                seed: 9
            }
        );
        assert!("loss=1".parse::<ActuationFaults>().is_err());
        assert!("dup=0.1".parse::<ActuationFaults>().is_err());
        assert!("".parse::<ActuationFaults>().unwrap().is_clean());
    }

    #[test]
    fn whole_period_delay_applies_frame_k_at_step_k_plus_d() {
        let p = plant();
        let mut line = DelayLine::new("delay-periods=2".parse().unwrap(), &p, 1e-3).unwrap();
        let mut p = p;
        let mu = [(0.0, 0.0); 4];
        for k in 0..5u64 {
            line.offer(k, k as u32, &[(k as f64, 0.0); 4]);
            line.advance(&mut p, k, &mu).unwrap();
            assert_eq!(line.echo(), k.checked_sub(2).map(|e| e as u32));
        }
    }

    #[test]
    fn clean_line_is_bit_for_bit_the_direct_step() {
        let mut a = plant();
        let mut b = plant();
        let mut line = DelayLine::new(ActuationFaults::default(), &a, 1e-3).unwrap();
        let mu = [(3.0, 40.0); 4];
        let (mut ma, mut mb) = (vec![Default::default(); 4], vec![Default::default(); 4]);
        for k in 0..20u64 {
            let r = [(k as f64 * 0.1, -(k as f64)); 4];
            line.offer(k, k as u32, &r);
            line.advance(&mut a, k, &mu).unwrap();
            let uf: Vec<f64> = r.iter().zip(&mu).map(|(r, m)| r.0 + m.0).collect();
            let uv: Vec<f64> = r.iter().zip(&mu).map(|(r, m)| r.1 + m.1).collect();
            b.set_rates(&uf, &uv);
            b.advance(1e-3).unwrap();
        }
        a.measure(&mut ma);
        b.measure(&mut mb);
        assert_eq!(format!("{ma:?}"), format!("{mb:?}"));
    }

    #[test]
    fn fractional_delay_splits_the_period() {
        // Frame 0 with u_v = 1000 V/s arriving 200 µs into period 0: V_n moves by 0.8 ms·1000.
        let mut p = plant();
        let mut m = vec![Default::default(); 4];
        p.measure(&mut m);
        let v0 = m[0].v_n;
        let mut line = DelayLine::new("delay-us=200".parse().unwrap(), &p, 1e-3).unwrap();
        line.offer(0, 0, &[(0.0, 1000.0); 4]);
        line.advance(&mut p, 0, &[(0.0, 0.0); 4]).unwrap();
        p.measure(&mut m);
        assert!((m[0].v_n - v0 - 0.8).abs() < 1e-9, "{}", m[0].v_n - v0);
        assert_eq!(line.echo(), Some(0));
    }

    #[test]
    fn loss_is_reproducible_by_seed() {
        let p = plant();
        let fates = |seed: u64| {
            let f = ActuationFaults {
                loss: 0.3,
                seed,
                ..Default::default()
            };
            let mut l = DelayLine::new(f, &p, 1e-3).unwrap();
            (0..200u32)
                .map(|k| l.offer(u64::from(k), k, &[(0.0, 0.0); 4]))
                .collect::<Vec<_>>()
        };
        assert_eq!(fates(4), fates(4));
        assert_ne!(fates(4), fates(5));
        let lost = fates(4).iter().filter(|ok| !**ok).count();
        assert!((30..90).contains(&lost), "{lost}");
    }
}
