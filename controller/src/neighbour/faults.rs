//! Faults on the cyber links, applied where a neighbour's message enters an agent (after the
//! middleware, before the law): loss, delay, jitter, cut, and false data injected into ω_nj or
//! V_nj as received. Deterministic in plant time (the message's `t_s`) and a seeded stream, so
//! a run is repeatable.
//!
//! Grammar (the `--faults` of `resync sil --distributed`, one or more `;`-separated items):
//!
//! ```text
//! link=dg1-dg2:cut=8..10            both directions of the link dg1–dg2
//! link=dg2>dg1:fdi-omega=exp:0.2:1,fdi-from=10
//!                                   dg2's messages as dg1 receives them
//! keys: loss=P  delay-ms=D  jitter-ms=J  cut=T0..T1  seed=S
//!       fdi-omega=bias:B | exp:RHO:B   (rad/s added to ω_nj: B, or e^{ρt} + B as Table 1)
//!       fdi-v=bias:B | exp:RHO:B       (V added to V_nj)
//!       fdi-from=T0  fdi-to=T1         (the injection's window, plant s; default: always)
//! ```

use resync_rng::SplitMix64;

/// A value injected into a received setpoint (Table 1's shapes).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Injection {
    /// + b.
    Bias {
        /// b.
        b: f64,
    },
    /// + e^{ρt} + b (t: the message's plant time, s).
    Exp {
        /// ρ, 1/s.
        rho: f64,
        /// b.
        b: f64,
    },
}

impl Injection {
    fn value(&self, t: f64) -> f64 {
        match *self {
            Injection::Bias { b } => b,
            Injection::Exp { rho, b } => (rho * t).exp() + b,
        }
    }
}

/// What one directed cyber link does to the messages crossing it.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct LinkFault {
    /// Probability a message is lost.
    pub loss: f64,
    /// Fixed delay, s.
    pub delay_s: f64,
    /// Extra delay, uniform in [0, jitter), s.
    pub jitter_s: f64,
    /// Messages whose plant time lies in [t0, t1) are lost.
    pub cut: Option<(f64, f64)>,
    /// Added to ω_nj as received.
    pub fdi_omega: Option<Injection>,
    /// Added to V_nj as received.
    pub fdi_v: Option<Injection>,
    /// The injections' window [from, to), plant s.
    pub fdi_window: (f64, f64),
    /// Seed of the loss and jitter draws.
    pub seed: u64,
}

/// One item of the grammar: the directed link(s) it applies to, by DG name.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkFaultItem {
    /// The sending DG (`dg2`).
    pub from: String,
    /// The receiving DG.
    pub to: String,
    /// `dgA-dgB`: both directions.
    pub both: bool,
    /// What it does.
    pub fault: LinkFault,
}

/// Parses the grammar of the module doc. The error names the item and the reason.
pub fn parse_link_faults(spec: &str) -> Result<Vec<LinkFaultItem>, String> {
    spec.split(';')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(parse_item)
        .collect()
}

fn parse_item(item: &str) -> Result<LinkFaultItem, String> {
    let err = |why: String| format!("--faults `{item}`: {why}");
    let rest = item.strip_prefix("link=").ok_or_else(|| {
        err("a cyber-link fault starts with `link=dgA-dgB:` or `link=dgA>dgB:`".into())
    })?;
    let (sel, keys) = rest
        .split_once(':')
        .ok_or_else(|| err("expected `link=SELECTOR:KEY=VALUE,…`".into()))?;
    let (from, to, both) = if let Some((a, b)) = sel.split_once('>') {
        (a, b, false)
    } else if let Some((a, b)) = sel.split_once('-') {
        (a, b, true)
    } else {
        return Err(err(format!(
            "link selector `{sel}` is neither dgA-dgB nor dgA>dgB"
        )));
    };
    if from.is_empty() || to.is_empty() || from == to {
        return Err(err(format!(
            "link selector `{sel}` needs two different DGs"
        )));
    }
    let mut f = LinkFault {
        fdi_window: (f64::NEG_INFINITY, f64::INFINITY),
        seed: 1,
        ..LinkFault::default()
    };
    for kv in keys.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (k, v) = kv
            .split_once('=')
            .ok_or_else(|| err(format!("`{kv}` is not KEY=VALUE")))?;
        let num = |v: &str| -> Result<f64, String> {
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| err(format!("{k}: `{v}` is not a finite number")))
        };
        let non_neg = |v: &str| -> Result<f64, String> {
            let x = num(v)?;
            if x < 0.0 {
                return Err(err(format!("{k}: {x} is negative")));
            }
            Ok(x)
        };
        match k {
            "loss" => {
                let p = num(v)?;
                if !(0.0..=1.0).contains(&p) {
                    return Err(err(format!("loss: {p} is not a probability in [0, 1]")));
                }
                f.loss = p;
            }
            "delay-ms" => f.delay_s = non_neg(v)? * 1e-3,
            "jitter-ms" => f.jitter_s = non_neg(v)? * 1e-3,
            "cut" => {
                let (a, b) = v
                    .split_once("..")
                    .ok_or_else(|| err(format!("cut: `{v}` is not T0..T1")))?;
                let (a, b) = (num(a)?, num(b)?);
                if b <= a {
                    return Err(err(format!("cut: {a}..{b} is empty")));
                }
                f.cut = Some((a, b));
            }
            "fdi-omega" => f.fdi_omega = Some(parse_injection(v).map_err(|w| err(format!("{k}: {w}")))?),
            "fdi-v" => f.fdi_v = Some(parse_injection(v).map_err(|w| err(format!("{k}: {w}")))?),
            "fdi-from" => f.fdi_window.0 = num(v)?,
            "fdi-to" => f.fdi_window.1 = num(v)?,
            "seed" => {
                f.seed = v
                    .parse()
                    .map_err(|_| err(format!("seed: `{v}` is not an unsigned integer")))?
            }
            _ => {
                return Err(err(format!(
                    "unknown key `{k}` (loss, delay-ms, jitter-ms, cut, fdi-omega, fdi-v, fdi-from, fdi-to, seed)"
                )))
            }
        }
    }
    Ok(LinkFaultItem {
        from: from.to_owned(),
        to: to.to_owned(),
        both,
        fault: f,
    })
}

fn parse_injection(v: &str) -> Result<Injection, String> {
    let parts: Vec<&str> = v.split(':').collect();
    let num = |s: &str| {
        s.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("`{s}` is not a finite number"))
    };
    match parts.as_slice() {
        ["bias", b] => Ok(Injection::Bias { b: num(b)? }),
        ["exp", rho, b] => Ok(Injection::Exp {
            rho: num(rho)?,
            b: num(b)?,
        }),
        _ => Err(format!("`{v}` is neither bias:B nor exp:RHO:B")),
    }
}

/// What the fault did to one message on arrival.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Admit {
    /// Deliver it once the receiver's plant time reaches the given time, s.
    At(f64),
    /// Lost (by `loss`).
    Lost,
    /// Lost (inside `cut`).
    Cut,
}

/// A [`LinkFault`] with its random stream. O(1) per message, no allocation.
#[derive(Clone, Copy, Debug)]
pub struct FaultState {
    fault: LinkFault,
    rng: SplitMix64,
}

impl FaultState {
    /// The fault's state at the start of a run.
    pub fn new(fault: LinkFault) -> FaultState {
        FaultState {
            fault,
            rng: SplitMix64::new(fault.seed),
        }
    }

    /// What happens to a message of plant time `t_s` on arrival.
    pub fn admit(&mut self, t_s: f64) -> Admit {
        let f = &self.fault;
        if f.cut.is_some_and(|(a, b)| (a..b).contains(&t_s)) {
            return Admit::Cut;
        }
        if f.loss > 0.0 && self.rng.next_unit() < f.loss {
            return Admit::Lost;
        }
        let jitter = if f.jitter_s > 0.0 {
            f.jitter_s * self.rng.next_unit()
        } else {
            0.0
        };
        Admit::At(t_s + f.delay_s + jitter)
    }

    /// The message's values as received: (ω_nj, V_nj) with the injections of its time.
    /// Returns whether one applied.
    pub fn inject(&self, t_s: f64, omega_n: &mut f64, v_n: &mut f64) -> bool {
        let f = &self.fault;
        if !(f.fdi_window.0..f.fdi_window.1).contains(&t_s) {
            return false;
        }
        let mut hit = false;
        if let Some(i) = f.fdi_omega {
            *omega_n += i.value(t_s);
            hit = true;
        }
        if let Some(i) = f.fdi_v {
            *v_n += i.value(t_s);
            hit = true;
        }
        hit
    }

    /// The fault.
    pub fn fault(&self) -> &LinkFault {
        &self.fault
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_grammar_and_refuses_with_the_reason() {
        let v = parse_link_faults(
            "link=dg1-dg2:cut=8..10; link=dg2>dg1:fdi-omega=exp:0.2:1,fdi-from=10",
        )
        .unwrap();
        assert_eq!(v.len(), 2);
        assert!(v[0].both && v[0].from == "dg1" && v[0].to == "dg2");
        assert_eq!(v[0].fault.cut, Some((8.0, 10.0)));
        assert!(!v[1].both);
        assert_eq!(
            v[1].fault.fdi_omega,
            Some(Injection::Exp { rho: 0.2, b: 1.0 })
        );
        assert_eq!(v[1].fault.fdi_window.0, 10.0);
        for (bad, why) in [
            ("loss=0.1", "starts with `link="),
            ("link=dg1:loss=0.1", "neither dgA-dgB"),
            ("link=dg1-dg2", "expected `link=SELECTOR"),
            ("link=dg1-dg1:loss=0.1", "two different DGs"),
            ("link=dg1-dg2:loss=2", "probability"),
            ("link=dg1-dg2:cut=5..4", "empty"),
            ("link=dg1-dg2:fdi-omega=ramp:1", "neither bias"),
            ("link=dg1-dg2:bogus=1", "unknown key `bogus`"),
        ] {
            let e = parse_link_faults(bad).unwrap_err();
            assert!(e.contains(why), "{bad}: {e}");
        }
    }

    #[test]
    fn cut_loss_delay_and_injection() {
        let cut = parse_link_faults("link=dg1-dg2:cut=8..10,delay-ms=5").unwrap()[0].fault;
        let mut s = FaultState::new(cut);
        assert_eq!(s.admit(7.999), Admit::At(7.999 + 0.005));
        assert_eq!(s.admit(8.0), Admit::Cut);
        assert_eq!(s.admit(10.0), Admit::At(10.005));
        let lossy = parse_link_faults("link=dg1-dg2:loss=0.5,seed=3").unwrap()[0].fault;
        let mut s = FaultState::new(lossy);
        let lost = (0..10_000)
            .filter(|&k| s.admit(k as f64) == Admit::Lost)
            .count();
        assert!((4_500..5_500).contains(&lost), "{lost}");
        let fdi =
            parse_link_faults("link=dg2>dg1:fdi-omega=exp:0.2:1,fdi-from=10").unwrap()[0].fault;
        let s = FaultState::new(fdi);
        let (mut w, mut v) = (314.0, 340.0);
        assert!(!s.inject(9.0, &mut w, &mut v));
        assert!(s.inject(12.0, &mut w, &mut v));
        assert_eq!(w, 314.0 + (0.2f64 * 12.0).exp() + 1.0);
        assert_eq!(v, 340.0);
    }
}
