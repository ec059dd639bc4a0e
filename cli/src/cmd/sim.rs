//! `resync sim`: the paper's case study (or any scenario) faster than real time, no sockets.

use crate::exit::Status;
use crate::plot;
use crate::scenario::{Overrides, Scenario};
use crate::sim;
use controller::law::{Discretisation, LawKind};
use plant_model::actuation::ActuationFaults;
use plant_model::attack::Preset;
use std::path::PathBuf;

/// `--law`: the firmware's [`LawKind`] on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LawArg {
    /// Eqs 9 and 11.
    Conventional,
    /// Eqs 20–21.
    Resilient,
}

impl From<LawArg> for LawKind {
    fn from(a: LawArg) -> LawKind {
        match a {
            LawArg::Conventional => LawKind::Conventional,
            LawArg::Resilient => LawKind::Resilient,
        }
    }
}

/// `--discretisation`: the firmware's [`Discretisation`] on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum DiscretisationArg {
    /// Own-agent implicit step (closed form) plus exact φ/φ̂ update. Default.
    Implicit,
    /// Forward Euler of eqs 9, 11, 20, 21 with measured ξ.
    Explicit,
}

impl From<DiscretisationArg> for Discretisation {
    fn from(a: DiscretisationArg) -> Discretisation {
        match a {
            DiscretisationArg::Implicit => Discretisation::Implicit,
            DiscretisationArg::Explicit => Discretisation::Explicit,
        }
    }
}

/// A command-line number that must be finite and > 0 (`--rate-hz`, `--duration`): `-1` is
/// refused with that reason, not as an unknown option.
pub fn positive(v: &str) -> Result<f64, String> {
    match v.parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
        Ok(x) => Err(format!("{x} must be finite and > 0")),
        Err(e) => Err(format!("{v:?}: {e}")),
    }
}

/// Options shared by `sim` and `sil`: which scenario, and what to change in it.
#[derive(clap::Args, Clone, Debug)]
pub struct ScenarioArgs {
    /// `paper` (embedded) or a scenario TOML file.
    #[arg(long, default_value = "paper")]
    pub scenario: String,
    /// Override the scenario's law.
    #[arg(long, value_enum)]
    pub law: Option<LawArg>,
    /// Override the attack: none, table1, exp-only.
    #[arg(long)]
    pub attack: Option<Preset>,
    /// Control rate, Hz (a whole multiple of the plant step must fit a period).
    #[arg(long, allow_negative_numbers = true, value_parser = positive)]
    pub rate_hz: Option<f64>,
    /// Simulated duration, s.
    #[arg(long, allow_negative_numbers = true, value_parser = positive)]
    pub duration: Option<f64>,
    /// Discretisation of the law.
    #[arg(long, value_enum)]
    pub discretisation: Option<DiscretisationArg>,
    /// Write one CSV row every N controller steps.
    #[arg(long)]
    pub log_every: Option<u32>,
    /// Implicit step: predict the last observed actuation residual (true/false).
    #[arg(long)]
    pub predict_actuation: Option<bool>,
    /// Implicit step: the delay-aware discretisation (true/false; docs/law.md).
    #[arg(long)]
    pub delay_compensation: Option<bool>,
    /// Output directory.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
}

impl ScenarioArgs {
    /// Loads the scenario and applies the overrides (validated; errors name the key).
    pub fn load(&self) -> anyhow::Result<Scenario> {
        let o = Overrides {
            law: self.law.map(LawKind::from),
            attack: self.attack,
            rate_hz: self.rate_hz,
            duration_s: self.duration,
            discretisation: self.discretisation.map(Discretisation::from),
            log_every: self.log_every,
            predict_actuation: self.predict_actuation,
        };
        let mut s = Scenario::load(&self.scenario)?.with(&o)?;
        if let Some(d) = self.delay_compensation {
            s.law.delay_compensation = d;
        }
        Ok(s)
    }
}

#[derive(clap::Args, Clone, Debug)]
pub struct SimArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Also run the other law and draw both side by side (`compare.png`, as the paper's Fig. 3);
    /// each run writes into its own sub-directory `conventional/` and `resilient/`.
    #[arg(long)]
    pub compare: bool,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Deterministic actuation link: `delay-periods=D,delay-us=U,jitter-us=J,loss=P,seed=S`
    /// (any subset; `plant_model::actuation`), the same model as lockstep `sil --faults`.
    #[arg(long)]
    pub faults: Option<ActuationFaults>,
}

fn run_one(
    s: &Scenario,
    out: &std::path::Path,
    plots: bool,
    faults: ActuationFaults,
) -> anyhow::Result<sim::SimOutcome> {
    // A bar on a terminal only (`crate::progress`).
    let outcome = sim::run_faulty(s, out, true, faults)?;
    if plots {
        let label = format!(
            "{} law, {} attack",
            outcome.summary.law, outcome.summary.attack
        );
        plot::plot_run(out, &label, &outcome.series).map_err(|e| anyhow::anyhow!("plots: {e}"))?;
    }
    print_summary(out, &outcome.summary)?;
    Ok(outcome)
}

/// One line per figure, and a clear word when the run diverged, was interrupted or heard no
/// plant; the summary's warnings go to stderr. Band figures of an empty window print as `-`.
pub fn print_summary(out: &std::path::Path, s: &crate::report::Summary) -> std::io::Result<()> {
    crate::report::print_warnings(s);
    let fig = |v: f64, prec: usize| {
        if v.is_finite() {
            format!("{v:.prec$}")
        } else {
            "-".to_string()
        }
    };
    outln!(
        "{} law, {} attack, {} at {} Hz, {} s: freq_dev_max {} Hz, v_od [{}, {}] V, sharing spread {:.2} %, φ_max (f {:.2}, v {:.2}), clamps {}, realtime ×{:.1}",
        s.law,
        s.attack,
        s.discretisation,
        s.rate_hz,
        s.covered_s,
        fig(s.freq_dev_max_hz, 4),
        fig(s.vod_min_v, 1),
        fig(s.vod_max_v, 1),
        s.sharing_spread_pct,
        s.phi_f_max,
        s.phi_v_max,
        s.clamp_events,
        s.realtime_factor
    )?;
    if s.clamp_saturated {
        outln!(
            "CLAMP-SATURATED: the engineering clamps acted {} times in {} steps",
            s.clamp_events,
            s.steps
        )?;
    }
    if s.diverged {
        match s.diverged_at_s {
            Some(t) => outln!(
                "DIVERGED at t = {t:.3} s: {}",
                s.diverged_reason.as_deref().unwrap_or("?")
            )?,
            None => outln!("DIVERGED: {}", s.diverged_reason.as_deref().unwrap_or("?"))?,
        }
    }
    if s.no_plant_frame {
        outln!("NO PLANT FRAME: nothing arrived from the plant; no figure above means anything")?;
    }
    if s.interrupted {
        outln!(
            "INTERRUPTED after {:.3} s of {} s",
            s.covered_s,
            s.duration_s
        )?;
    }
    outln!("wrote {}", out.display())
}

/// `resync sim`. SIGINT/SIGTERM end the run after the step in hand, with its files complete.
pub fn run(a: &SimArgs) -> anyhow::Result<Status> {
    let s = a.scenario.load()?;
    let faults = a.faults.unwrap_or_default();
    controller::rtsys::install_shutdown_signals()?;
    if !a.compare {
        let o = run_one(&s, &a.scenario.out, !a.no_plots, faults)?;
        return Ok(Status::of(&o.summary));
    }
    crate::report::prepare_out_dir(&a.scenario.out)?;
    let conv = s.clone().with(&Overrides {
        law: Some(LawKind::Conventional),
        ..Default::default()
    })?;
    let res = s.with(&Overrides {
        law: Some(LawKind::Resilient),
        ..Default::default()
    })?;
    let c = run_one(
        &conv,
        &a.scenario.out.join("conventional"),
        !a.no_plots,
        faults,
    )?;
    if c.summary.interrupted {
        return Ok(Status::Interrupted);
    }
    let r = run_one(&res, &a.scenario.out.join("resilient"), !a.no_plots, faults)?;
    if !a.no_plots {
        let path = a.scenario.out.join("compare.png");
        plot::plot_compare(&path, &c.series, &r.series)
            .map_err(|e| anyhow::anyhow!("plots: {e}"))?;
        outln!("wrote {}", path.display())?;
    }
    Ok(Status::of(&c.summary).worst(Status::of(&r.summary)))
}
