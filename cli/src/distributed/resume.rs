//! `resync agent --resume-from DIR`: a restarted agent takes up its adaptive gains where its
//! previous life left them.
//!
//! The resilient law's compensation Γ_i = ξ_i·e^{φ_i}/(|ξ_i| + η_i) (eqs 20–21) cancels an
//! attack on the DG's control input only once e^{φ_i} has grown past the attack's size. A
//! controller that starts again with the scenario's φ_i(0) (`phi0`, 1 in the paper) meets
//! Table 1's exponential attack grown in the meantime (μ_v2 ≈ 24 V/s at 12 s) with e^1 ≈ 2.7
//! of authority, and V_n rises until φ has grown back (measured: DG2's v_od 353.1–354.5 V
//! for ~50 ms after a restart at 12 s, above the 353 V band). The paper's analysis starts
//! once, at t = 0; a restart is outside it, and this is the choice made for it: like a
//! controller with retained memory, the new process starts φ_f, φ_v from its previous life's
//! last recorded row (its `timeseries.csv`, written by the logger off the real-time path),
//! with φ̂ = φ (φ̂ is not recorded; it follows φ through φ̂̇ = κ(φ − φ̂), and φ̂ ≤ φ is the
//! law's own start condition). Everything else of the law (prediction, residual estimate,
//! rate history) starts afresh, as at t = 0. `resync sil --distributed --kill-agent` passes
//! it on every restart whose previous life left a usable row (one killed before its first row
//! starts from `phi0`, said on the run's stderr); an agent started without it uses `phi0`.

use anyhow::{bail, Context};
use controller::law::LawConfig;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// How much of the end of the previous life's CSV is read for its last complete row (a row
/// of one agent is ~400 bytes; a SIGKILLed writer may leave a partial last line).
const TAIL_BYTES: u64 = 64 * 1024;

/// The gains a restarted agent resumes, and where they were read.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Resumed {
    /// The previous life's `timeseries.csv`.
    pub from: PathBuf,
    /// Plant time of the row read, s.
    pub t_s: f64,
    /// φ_f and φ_v of that row.
    pub phi_f: f64,
    pub phi_v: f64,
}

impl Resumed {
    /// Reads `dir/timeseries.csv`'s last complete row of DG `dg`: its `t`, `{dg}_phi_f` and
    /// `{dg}_phi_v`. Refused, with the file and the reason, when the file or the columns are
    /// missing, no row is complete, or a φ is not finite and positive (`phi0`'s condition).
    pub fn read(dir: &Path, dg: &str) -> anyhow::Result<Resumed> {
        let from = dir.join("timeseries.csv");
        let mut f = std::fs::File::open(&from)
            .with_context(|| format!("--resume-from: cannot open {}", from.display()))?;
        let len = f.metadata()?.len();
        let mut head = String::new();
        (&mut f)
            .take(4096)
            .read_to_string(&mut head)
            .with_context(|| format!("--resume-from: cannot read {}", from.display()))?;
        let header: Vec<&str> = head.lines().next().unwrap_or_default().split(',').collect();
        let col = |name: &str| {
            header
                .iter()
                .position(|h| *h == name)
                .with_context(|| format!("--resume-from: {} has no column {name}", from.display()))
        };
        let (ct, cf, cv) = (
            col("t")?,
            col(&format!("{dg}_phi_f"))?,
            col(&format!("{dg}_phi_v"))?,
        );
        f.seek(SeekFrom::Start(len.saturating_sub(TAIL_BYTES)))?;
        let mut tail = Vec::new();
        f.read_to_end(&mut tail)?;
        let tail = String::from_utf8_lossy(&tail);
        let row = tail.lines().rev().find_map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            if cells.len() != header.len() {
                return None;
            }
            let num = |c: usize| cells[c].parse::<f64>().ok();
            Some((num(ct)?, num(cf)?, num(cv)?))
        });
        let Some((t_s, phi_f, phi_v)) = row else {
            bail!("--resume-from: no complete row in {}", from.display());
        };
        for (name, phi) in [("phi_f", phi_f), ("phi_v", phi_v)] {
            if !(phi.is_finite() && phi > 0.0) {
                bail!(
                    "--resume-from: {dg}_{name} = {phi} at t = {t_s} s in {}: not a usable φ (finite, > 0)",
                    from.display()
                );
            }
        }
        Ok(Resumed {
            from,
            t_s,
            phi_f,
            phi_v,
        })
    }

    /// The law's start: φ(0) = φ̂(0) = the resumed φ, per loop, at most the loop's `phi_max`
    /// (the law never goes past it; a record of another configuration might).
    pub fn apply(&self, law: &mut LawConfig) {
        for (g, phi) in [
            (&mut law.frequency, self.phi_f),
            (&mut law.voltage, self.phi_v),
        ] {
            g.phi0 = phi.min(g.phi_max);
            g.phi_hat0 = g.phi0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn csv(dir: &Path, body: &str) {
        std::fs::write(
            dir.join("timeseries.csv"),
            format!("t,dg2_vod,dg2_phi_f,dg2_phi_v\n{body}"),
        )
        .unwrap();
    }

    #[test]
    fn the_last_complete_row_is_taken() {
        let d = tempfile::tempdir().unwrap();
        // A SIGKILLed writer's partial last line is passed over.
        csv(
            d.path(),
            "0.001,350,1,1\n7.992,352.4,3.19,4.20\n7.993,352.4,3.",
        );
        let r = Resumed::read(d.path(), "dg2").unwrap();
        assert_eq!((r.t_s, r.phi_f, r.phi_v), (7.992, 3.19, 4.20));
        let mut law = crate::scenario::Scenario::paper().law;
        r.apply(&mut law);
        assert_eq!((law.frequency.phi0, law.frequency.phi_hat0), (3.19, 3.19));
        assert_eq!((law.voltage.phi0, law.voltage.phi_hat0), (4.20, 4.20));
        law.validate().unwrap();
        // Never past phi_max.
        let mut law = crate::scenario::Scenario::paper().law;
        let big = Resumed {
            phi_v: law.voltage.phi_max + 5.0,
            ..r
        };
        big.apply(&mut law);
        assert_eq!(law.voltage.phi0, law.voltage.phi_max);
        law.validate().unwrap();
    }

    #[test]
    fn a_missing_file_column_or_row_is_refused_with_the_reason() {
        let d = tempfile::tempdir().unwrap();
        let e = Resumed::read(d.path(), "dg2").unwrap_err();
        assert!(format!("{e:#}").contains("cannot open"), "{e:#}");
        csv(d.path(), "");
        let e = Resumed::read(d.path(), "dg2").unwrap_err();
        assert!(format!("{e:#}").contains("no complete row"), "{e:#}");
        let e = Resumed::read(d.path(), "dg3").unwrap_err();
        assert!(format!("{e:#}").contains("no column dg3_phi_f"), "{e:#}");
        csv(d.path(), "1.0,350,NaN,2\n");
        let e = Resumed::read(d.path(), "dg2").unwrap_err();
        assert!(format!("{e:#}").contains("not a usable φ"), "{e:#}");
    }
}
