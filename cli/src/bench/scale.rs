//! `resync bench scale`: how the distributed controller grows from 4 to 16 to 64 agents. For
//! each scenario (`paper`, `mesh16`, `mesh64` by default) one `resync sil --distributed --mode
//! lockstep` run ([`crate::distributed::sil::run`], an agent process per DG and the twin with a
//! link per DG) and one `resync sim` of the same scenario and duration, whose `timeseries.csv`
//! files must be equal byte for byte. Measured per run:
//!
//! - wall time per simulated second: the twin's wall time from its first period to its last
//!   over the plant time covered (the agents' start-up, before the first period, is reported
//!   apart);
//! - CPU per agent step: each agent's process CPU time (user + system, `getrusage`: its RT
//!   cycle, the mesh's publisher, Zenoh's runtime, start-up included) over the periods, and the
//!   RT cycle's own compute p99 (`timing.cycle_p99_us`: law step and send);
//! - memory per agent: its peak RSS (`ru_maxrss`);
//! - the plant's cost per period: the scenario's plant alone, in this process, stepped
//!   [`PLANT_PERIODS`] periods (`advance` of one period and `measure`, as the twin does per
//!   lockstep period), wall time per period — against the wall time per period of the run.
//!
//! Results: a table on stdout, `DIR/scale.json` (every figure, per agent too, and the load
//! average before and after each run) and `DIR/scale.png` (the three figures against N).

use crate::cmd::hil::SilMode;
use crate::cmd::sim::ScenarioArgs;
use crate::distributed::sil::{self, DistributedRun};
use anyhow::Context;
use serde::Serialize;
use serde_json::Value;
use std::path::PathBuf;

#[derive(clap::Args, Clone, Debug)]
pub struct ScaleArgs {
    /// Scenarios (shipped names or files), run in this order.
    #[arg(long, value_delimiter = ',', default_value = "paper,mesh16,mesh64")]
    pub scenarios: Vec<String>,
    /// Plant time of each run, s.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true, value_parser = crate::cmd::sim::positive)]
    pub duration: f64,
    #[arg(long, default_value = "out/scale")]
    pub out: PathBuf,
    /// Plain TCP between the agents, no TLS, no access control, as `sil --distributed
    /// --insecure` (default: mutual TLS with throw-away certificates, as `sil` runs).
    #[arg(long)]
    pub insecure: bool,
}

/// Median and maximum over the agents.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Spread {
    pub median: f64,
    pub max: f64,
}

impl Spread {
    fn of(mut v: Vec<f64>) -> Spread {
        v.sort_by(f64::total_cmp);
        Spread {
            median: v.get(v.len() / 2).copied().unwrap_or(f64::NAN),
            max: v.last().copied().unwrap_or(f64::NAN),
        }
    }
}

/// One scenario's figures.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub scenario: String,
    pub agents: usize,
    pub periods: u64,
    /// The merged CSV equals `resync sim`'s byte for byte.
    pub equals_sim: bool,
    /// The agents' links: `"tls"` (mutual, the default) or `"tcp"` (`--insecure`).
    pub links: &'static str,
    /// The agents' start-up: wall time before the twin's first period, s.
    pub startup_s: f64,
    /// Wall time per simulated second, from the first period to the last.
    pub wall_per_sim_s: f64,
    /// Process CPU time per plant period, per agent, µs.
    pub cpu_per_step_us: Spread,
    /// The RT cycle's compute p99, per agent, µs.
    pub cycle_p99_us: Spread,
    /// Peak RSS per agent, MiB.
    pub max_rss_mib: Spread,
    /// The plant alone: wall time per period (advance + measure), µs.
    pub plant_us_per_period: f64,
    /// The run's wall time per period over the plant's: what the plant is of a period.
    pub plant_share: f64,
    /// All agents' CPU time over the plant time covered: CPUs the agents kept busy.
    pub agents_cpus: f64,
    pub loadavg_before: String,
    pub loadavg_after: String,
}

/// The agents' lives from a distributed run's summary (`agents[].lives[0]`).
fn first_lives(summary: &crate::report::Summary) -> Vec<Value> {
    summary
        .agents
        .iter()
        .flatten()
        .map(|a| a["lives"][0].clone())
        .collect()
}

/// Periods of the plant-alone measurement.
pub const PLANT_PERIODS: u32 = 2000;

/// The plant of `s` alone: wall time per period of `advance(period)` and `measure`, with
/// rates of both signs on its DGs, over [`PLANT_PERIODS`] periods, µs.
fn plant_cost_us(s: &crate::scenario::Scenario) -> anyhow::Result<f64> {
    let n = s.plant.dg.len();
    let mut plant = plant_model::Plant::new(&s.plant)?;
    let mut m = vec![plant_model::DgMeasurement::default(); n];
    let u_f: Vec<f64> = (0..n).map(|i| [0.1, 0.0, -0.1, 0.0][i % 4]).collect();
    let u_v: Vec<f64> = (0..n).map(|i| [0.0, 0.5, 0.0, -0.5][i % 4]).collect();
    plant.set_rates(&u_f, &u_v);
    let h = s.period_s();
    let t0 = std::time::Instant::now();
    for _ in 0..PLANT_PERIODS {
        plant.advance(h)?;
        plant.measure(&mut m);
    }
    Ok(t0.elapsed().as_secs_f64() / f64::from(PLANT_PERIODS) * 1e6)
}

fn measure(a: &ScaleArgs, scenario: &str) -> anyhow::Result<Row> {
    let dir = a.out.join(scenario.replace('/', "_"));
    let args = ScenarioArgs {
        scenario: scenario.to_owned(),
        law: None,
        attack: None,
        rate_hz: None,
        duration: Some(a.duration),
        discretisation: None,
        log_every: None,
        predict_actuation: None,
        delay_compensation: None,
        out: dir.join("dist"),
    };
    let loadavg_before = super::machine::loadavg();
    let run = DistributedRun {
        scenario: &args,
        mode: SilMode::Lockstep,
        faults: None,
        kills: vec![],
        insecure: a.insecure,
        exe: std::env::current_exe().context("the path of the resync binary")?,
    };
    let dist = sil::run(&run, &args.out)?;
    let loadavg_after = super::machine::loadavg();
    let s = args.load()?;
    let sim_dir = dir.join("sim");
    crate::sim::run(&s, &sim_dir, false)?;
    let read = |p: PathBuf| std::fs::read(&p).with_context(|| format!("{}", p.display()));
    let equals_sim =
        read(sim_dir.join("timeseries.csv"))? == read(args.out.join("timeseries.csv"))?;
    let emu = dist
        .summary
        .link
        .as_ref()
        .map(|l| l["emulator"].clone())
        .unwrap_or_default();
    let num = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    let (wall, first, t_end) = (
        num(&emu["wall_s"]),
        num(&emu["first_period_wall_s"]),
        num(&emu["final_time_s"]),
    );
    let periods = dist.summary.steps;
    let plant_us = plant_cost_us(&s)?;
    let wall_per_sim_s = (wall - first) / (t_end - s.period_s()).max(f64::MIN_POSITIVE);
    let lives = first_lives(&dist.summary);
    let cpu_s: Vec<f64> = lives
        .iter()
        .map(|l| num(&l["process"]["user_s"]) + num(&l["process"]["system_s"]))
        .collect();
    let row = Row {
        scenario: scenario.to_owned(),
        agents: lives.len(),
        periods,
        equals_sim,
        links: if a.insecure { "tcp" } else { "tls" },
        startup_s: first,
        wall_per_sim_s,
        cpu_per_step_us: Spread::of(
            cpu_s
                .iter()
                .map(|c| c / periods.max(1) as f64 * 1e6)
                .collect(),
        ),
        cycle_p99_us: Spread::of(
            lives
                .iter()
                .map(|l| num(&l["timing"]["cycle_p99_us"]))
                .collect(),
        ),
        max_rss_mib: Spread::of(
            lives
                .iter()
                .map(|l| num(&l["process"]["max_rss_kib"]) / 1024.0)
                .collect(),
        ),
        plant_us_per_period: plant_us,
        plant_share: plant_us * 1e-6 / (wall_per_sim_s * s.period_s()),
        agents_cpus: cpu_s.iter().sum::<f64>() / (wall - first).max(f64::MIN_POSITIVE),
        loadavg_before,
        loadavg_after,
    };
    Ok(row)
}

/// `resync bench scale`.
pub fn run(a: &ScaleArgs) -> anyhow::Result<()> {
    crate::report::prepare_out_dir(&a.out)?;
    let stop = controller::rtsys::shutdown_flag();
    let mut rows = Vec::new();
    outln!(
        "agents' links: {}",
        if a.insecure {
            "plain TCP (--insecure)"
        } else {
            "mutual TLS (throw-away certificates)"
        }
    )?;
    outln!(
        "{:<10} {:>6} {:>8} {:>9} {:>12} {:>22} {:>20} {:>18} {:>11} {:>16}",
        "scenario",
        "agents",
        "= sim",
        "start s",
        "wall/sim s",
        "CPU/agent step µs",
        "cycle p99 µs",
        "RSS/agent MiB",
        "agent CPUs",
        "plant µs/period"
    )?;
    for sc in &a.scenarios {
        if stop.load(std::sync::atomic::Ordering::SeqCst) {
            break;
        }
        let r = measure(a, sc).with_context(|| format!("bench scale: {sc}"))?;
        outln!(
            "{:<10} {:>6} {:>8} {:>9.1} {:>12.2} {:>10.0} (max {:>6.0}) {:>8.0} (max {:>5.0}) {:>6.1} (max {:>5.1}) {:>11.2} {:>16.1}",
            r.scenario,
            r.agents,
            if r.equals_sim { "yes" } else { "NO" },
            r.startup_s,
            r.wall_per_sim_s,
            r.cpu_per_step_us.median,
            r.cpu_per_step_us.max,
            r.cycle_p99_us.median,
            r.cycle_p99_us.max,
            r.max_rss_mib.median,
            r.max_rss_mib.max,
            r.agents_cpus,
            r.plant_us_per_period
        )?;
        rows.push(r);
    }
    let json = serde_json::json!({
        "duration_s": a.duration,
        "insecure": a.insecure,
        "machine": super::machine::machine(),
        "rows": rows,
    });
    let path = a.out.join("scale.json");
    std::fs::write(&path, serde_json::to_string_pretty(&json)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    outln!("wrote {}", path.display())?;
    let png = a.out.join("scale.png");
    super::plot::plot_scale(&png, &rows).map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    outln!("wrote {}", png.display())?;
    anyhow::ensure!(
        rows.iter().all(|r| r.equals_sim),
        "a merged timeseries.csv differs from resync sim's (see {})",
        path.display()
    );
    Ok(())
}
