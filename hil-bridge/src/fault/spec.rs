//! The `--faults` spec: [`FaultSpec`] (a seed and one [`DirFaults`] per direction) and its
//! `key=value` parser ([`FaultSpec::from_str`], refusals as [`FaultSpecError`]).

use std::fmt;
use std::str::FromStr;

use serde::Serialize;

/// Most `cut=` windows in one spec.
pub const MAX_CUTS: usize = 4;
/// Longest delay, jitter or reorder hold accepted, µs (1 s).
pub const MAX_DELAY_US: u64 = 1_000_000;
/// Latest end of a `cut=` window, s (its nanoseconds fit a u64 with room: 1e19 < 1.8e19).
pub const MAX_CUT_S: f64 = 1e10;

/// Faults of one direction.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DirFaults {
    /// Probability a datagram is lost.
    pub loss: f64,
    /// Probability a datagram is sent twice (the copy with its own jitter).
    pub dup: f64,
    /// Probability a datagram is held back `reorder_us` more, so later ones overtake it.
    pub reorder: f64,
    /// Extra hold of a reordered datagram, µs.
    pub reorder_us: u64,
    /// Fixed delay, µs.
    pub delay_us: u64,
    /// Uniform extra delay in `[0, jitter_us]`, µs.
    pub jitter_us: u64,
    /// Probability a datagram gets `corrupt_bits` random bit flips.
    pub corrupt: f64,
    /// Bits flipped in a corrupted datagram (1..=64).
    pub corrupt_bits: u32,
    /// Probability a datagram is cut to a random shorter length.
    pub truncate: f64,
    /// Total outages `[t0, t1)` in ns since [`FaultStats::t0_ns`](super::FaultStats::t0_ns).
    pub cuts: [Option<(u64, u64)>; MAX_CUTS],
}

impl Default for DirFaults {
    fn default() -> Self {
        DirFaults {
            loss: 0.0,
            dup: 0.0,
            reorder: 0.0,
            reorder_us: 2_000,
            delay_us: 0,
            jitter_us: 0,
            corrupt: 0.0,
            corrupt_bits: 1,
            truncate: 0.0,
            cuts: [None; MAX_CUTS],
        }
    }
}

impl DirFaults {
    /// True if nothing is injected.
    pub fn is_clean(&self) -> bool {
        *self
            == DirFaults {
                reorder_us: self.reorder_us,
                corrupt_bits: self.corrupt_bits,
                ..DirFaults::default()
            }
    }

    /// True if `t_ns` (since [`FaultStats::t0_ns`](super::FaultStats::t0_ns)) falls in a `cut`
    /// window. O([`MAX_CUTS`]).
    pub(super) fn in_cut(&self, t_ns: u64) -> bool {
        self.cuts
            .iter()
            .flatten()
            .any(|&(a, b)| t_ns >= a && t_ns < b)
    }
}

/// A parsed `--faults` spec: comma-separated `key=value`, a key applying to both directions
/// unless prefixed `tx.` or `rx.`:
///
/// | key | value | meaning |
/// | --- | --- | --- |
/// | `loss`, `dup`, `reorder`, `corrupt`, `truncate` | probability 0..=1 | per datagram |
/// | `delay-us`, `jitter-us` | µs ≤ 1 s | fixed delay, uniform extra delay in `[0, jitter]` |
/// | `reorder-us` | µs ≤ 1 s | extra hold of a reordered datagram (default 2000) |
/// | `corrupt-bits` | 1..=64 | bits flipped per corrupted datagram (default 1) |
/// | `cut` | `T0..T1`, s | total outage from T0 to T1 (up to 4 windows) |
/// | `seed` | u64 | RNG seed (default 1; unprefixed only) |
///
/// e.g. `loss=0.1,dup=0.01,reorder=0.02,jitter-us=2000,corrupt=0.01,seed=7`,
/// `cut=8..8.5`, `rx.loss=0.5,tx.delay-us=300`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FaultSpec {
    /// Seed of both directions' generators.
    pub seed: u64,
    /// What the wrapped end sends.
    pub tx: DirFaults,
    /// What it receives.
    pub rx: DirFaults,
}

impl Default for FaultSpec {
    fn default() -> Self {
        FaultSpec {
            seed: 1,
            tx: DirFaults::default(),
            rx: DirFaults::default(),
        }
    }
}

/// A spec that does not parse: the key and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FaultSpecError {
    /// The offending `key=value` item (or key).
    pub key: String,
    /// Why it is refused.
    pub reason: String,
}

impl fmt::Display for FaultSpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "--faults {}: {}", self.key, self.reason)
    }
}

impl std::error::Error for FaultSpecError {}

fn prob(key: &str, v: &str) -> Result<f64, FaultSpecError> {
    let p: f64 = v.parse().map_err(|_| FaultSpecError {
        key: key.into(),
        reason: format!("{v:?} is not a number"),
    })?;
    if !(0.0..=1.0).contains(&p) {
        return Err(FaultSpecError {
            key: key.into(),
            reason: format!("{p} is not a probability in 0..=1"),
        });
    }
    Ok(p)
}

fn micros(key: &str, v: &str) -> Result<u64, FaultSpecError> {
    let us: u64 = v.parse().map_err(|_| FaultSpecError {
        key: key.into(),
        reason: format!("{v:?} is not a whole number of µs"),
    })?;
    if us > MAX_DELAY_US {
        return Err(FaultSpecError {
            key: key.into(),
            reason: format!("{us} µs is above the 1 s limit"),
        });
    }
    Ok(us)
}

fn cut(key: &str, v: &str) -> Result<(u64, u64), FaultSpecError> {
    let err = |reason: String| FaultSpecError {
        key: key.into(),
        reason,
    };
    let (a, b) = v
        .split_once("..")
        .ok_or_else(|| err(format!("{v:?} is not T0..T1 (seconds)")))?;
    let a: f64 = a
        .trim()
        .parse()
        .map_err(|_| err(format!("{a:?} is not a number of seconds")))?;
    let b: f64 = b
        .trim()
        .parse()
        .map_err(|_| err(format!("{b:?} is not a number of seconds")))?;
    if !(a.is_finite() && b.is_finite() && a >= 0.0 && a < b) {
        return Err(err(format!(
            "{a}..{b}: need finite 0 ≤ T0 < T1 (seconds since the link's first use)"
        )));
    }
    if b > MAX_CUT_S {
        return Err(err(format!("T1 = {b} s is past the {MAX_CUT_S:e} s limit")));
    }
    Ok(((a * 1e9).round() as u64, (b * 1e9).round() as u64))
}

impl FaultSpec {
    /// The spec with no fault at all (a pass-through with counters).
    pub fn clean() -> FaultSpec {
        FaultSpec::default()
    }

    /// Applies one `key=value` item. `seen` holds the keys given so far, per direction
    /// (`tx.loss`, `rx.loss`, `seed`): a key given twice for a direction is refused, whichever
    /// value was meant (`cut`, which adds a window each time, excepted).
    fn apply(&mut self, item: &str, seen: &mut Vec<String>) -> Result<(), FaultSpecError> {
        let (k, v) = item.split_once('=').ok_or_else(|| FaultSpecError {
            key: item.into(),
            reason: "expected key=value".into(),
        })?;
        let (k, v) = (k.trim(), v.trim());
        let mut once = |key: String| {
            if seen.contains(&key) {
                return Err(FaultSpecError {
                    key: item.into(),
                    reason: format!("{key} is given twice"),
                });
            }
            seen.push(key);
            Ok(())
        };
        if k == "seed" {
            once("seed".into())?;
            self.seed = v.parse().map_err(|_| FaultSpecError {
                key: item.into(),
                reason: format!("{v:?} is not a u64"),
            })?;
            return Ok(());
        }
        let (dirs, name): (&mut [&mut DirFaults], &str) = match k.split_once('.') {
            Some(("tx", n)) => (&mut [&mut self.tx], n),
            Some(("rx", n)) => (&mut [&mut self.rx], n),
            Some((d, _)) => {
                return Err(FaultSpecError {
                    key: item.into(),
                    reason: format!("direction {d:?} is neither tx nor rx"),
                })
            }
            None => (&mut [&mut self.tx, &mut self.rx], k),
        };
        if name != "cut" {
            match k.split_once('.') {
                Some((d, _)) => once(format!("{d}.{name}"))?,
                None => {
                    once(format!("tx.{name}"))?;
                    once(format!("rx.{name}"))?;
                }
            }
        }
        for d in dirs.iter_mut() {
            match name {
                "loss" => d.loss = prob(item, v)?,
                "dup" => d.dup = prob(item, v)?,
                "reorder" => d.reorder = prob(item, v)?,
                "corrupt" => d.corrupt = prob(item, v)?,
                "truncate" => d.truncate = prob(item, v)?,
                "delay-us" => d.delay_us = micros(item, v)?,
                "jitter-us" => d.jitter_us = micros(item, v)?,
                "reorder-us" => d.reorder_us = micros(item, v)?,
                "corrupt-bits" => {
                    d.corrupt_bits = match v.parse::<u32>() {
                        Ok(b @ 1..=64) => b,
                        _ => {
                            return Err(FaultSpecError {
                                key: item.into(),
                                reason: format!("{v:?} is not a bit count in 1..=64"),
                            })
                        }
                    }
                }
                "cut" => {
                    let w = cut(item, v)?;
                    let slot =
                        d.cuts
                            .iter_mut()
                            .find(|c| c.is_none())
                            .ok_or_else(|| FaultSpecError {
                                key: item.into(),
                                reason: format!("more than {MAX_CUTS} cut windows"),
                            })?;
                    *slot = Some(w);
                }
                _ => {
                    return Err(FaultSpecError {
                        key: item.into(),
                        reason: format!(
                            "unknown fault {name:?} (loss, dup, reorder, reorder-us, delay-us, \
                             jitter-us, corrupt, corrupt-bits, truncate, cut, seed)"
                        ),
                    })
                }
            }
        }
        Ok(())
    }
}

impl FromStr for FaultSpec {
    type Err = FaultSpecError;

    /// Parses a spec (see the type's doc); an empty string is [`FaultSpec::clean`].
    fn from_str(s: &str) -> Result<FaultSpec, FaultSpecError> {
        let mut spec = FaultSpec::default();
        let mut seen = Vec::new();
        for item in s.split(',').map(str::trim).filter(|i| !i.is_empty()) {
            spec.apply(item, &mut seen)?;
        }
        Ok(spec)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_issue_example() {
        let s: FaultSpec = "loss=0.1,dup=0.01,reorder=0.02,jitter-us=2000,corrupt=0.01,seed=7"
            .parse()
            .unwrap();
        assert_eq!(s.seed, 7);
        assert_eq!(s.tx.loss, 0.1);
        assert_eq!(s.rx.jitter_us, 2000);
        let s: FaultSpec = "cut=8..8.5,rx.loss=0.5,tx.delay-us=300".parse().unwrap();
        assert_eq!(s.tx.cuts[0], Some((8_000_000_000, 8_500_000_000)));
        assert_eq!(s.rx.cuts[0], s.tx.cuts[0]);
        assert_eq!((s.rx.loss, s.tx.loss), (0.5, 0.0));
        assert_eq!((s.tx.delay_us, s.rx.delay_us), (300, 0));
        for bad in [
            "loss=1.5",
            "loss",
            "nope=1",
            "up.loss=0.1",
            "cut=3..2",
            "cut=a..b",
            "jitter-us=-1",
            "delay-us=2000000",
            "corrupt-bits=0",
            "cut=0..2e10",
        ] {
            let e = bad.parse::<FaultSpec>().unwrap_err();
            assert!(!e.reason.is_empty(), "{bad}");
        }
        assert_eq!("".parse::<FaultSpec>().unwrap(), FaultSpec::clean());
    }

    #[test]
    fn a_key_given_twice_is_refused() {
        for bad in [
            "loss=0.1,loss=0.2",
            "loss=0.1,rx.loss=0.2",
            "tx.delay-us=1,tx.delay-us=1",
            "seed=1,seed=2",
        ] {
            let e = bad.parse::<FaultSpec>().unwrap_err();
            assert!(e.reason.contains("given twice"), "{bad}: {e}");
        }
        // One key per direction, and repeated cut windows, are fine.
        let s: FaultSpec = "tx.loss=0.1,rx.loss=0.2,cut=1..2,cut=3..4".parse().unwrap();
        assert_eq!((s.tx.loss, s.rx.loss), (0.1, 0.2));
        assert_eq!(s.tx.cuts[1], Some((3_000_000_000, 4_000_000_000)));
    }

    #[test]
    fn a_long_cut_is_accepted() {
        let s: FaultSpec = "cut=0..1e9".parse().unwrap();
        assert_eq!(s.rx.cuts[0], Some((0, 1_000_000_000_000_000_000)));
    }
}
