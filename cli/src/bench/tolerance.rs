//! `resync bench tolerance --out DIR`: the law's tolerance map on a link with delay, loss and
//! jitter (issue 11). Sweeps `delay-periods` × `loss` × `jitter-us` (jitter as a delay drawn per
//! frame) through the deterministic actuation link of `plant_model::actuation` in `resync sim`
//! — which lockstep SIL equals byte for byte with the same faults — for the delay-aware law
//! and for the earlier scheme (`delay_compensation = false`), and draws PNG heat maps of
//! freq_dev_max and of the worst v_od excursion beyond [327, 353] V, one panel per jitter.
//! Writes `tolerance.json` with every run's figures. Reporting tool: allocates freely.

use crate::scenario::{Overrides, Scenario};
use crate::sim;
use plant_model::actuation::ActuationFaults;
use plotters::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The v_od band of issue 11, V.
const VOD_BAND: [f64; 2] = [327.0, 353.0];

#[derive(clap::Args, Clone, Debug)]
pub struct ToleranceArgs {
    /// Whole periods of delay swept.
    #[arg(long, value_delimiter = ',', default_value = "0,1,2,3")]
    pub delays: Vec<u32>,
    /// Loss probabilities swept.
    #[arg(long, value_delimiter = ',', default_value = "0,0.05,0.1,0.2")]
    pub losses: Vec<f64>,
    /// Jitter bounds swept, µs (uniform extra delay per frame).
    #[arg(long, value_delimiter = ',', default_value = "0,500,1000")]
    pub jitters_us: Vec<u64>,
    /// Control rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    pub rate_hz: f64,
    /// Simulated duration of each run, s.
    #[arg(long, default_value_t = 20.0)]
    pub duration: f64,
    /// Seed of the loss and jitter draws.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long, default_value = "out/tolerance")]
    pub out: PathBuf,
}

/// One cell of the map.
#[derive(Clone, Debug, Serialize)]
pub struct Cell {
    pub law: &'static str,
    pub delay_periods: u32,
    pub loss: f64,
    pub jitter_us: u64,
    pub freq_dev_max_hz: f64,
    pub vod_min_v: f64,
    pub vod_max_v: f64,
    /// Worst distance of v_od outside [327, 353] V (0 inside).
    pub vod_excursion_v: f64,
    pub clamp_events: u64,
    pub diverged: bool,
}

/// `resync bench tolerance`.
pub fn run(a: &ToleranceArgs) -> anyhow::Result<()> {
    std::fs::create_dir_all(&a.out)?;
    let base = Scenario::paper().with(&Overrides {
        rate_hz: Some(a.rate_hz),
        duration_s: Some(a.duration),
        log_every: Some(1000),
        ..Default::default()
    })?;
    let mut jobs = Vec::new();
    for (law, aware) in [("delay-aware", true), ("earlier", false)] {
        for &j in &a.jitters_us {
            for &l in &a.losses {
                for &d in &a.delays {
                    jobs.push((law, aware, d, l, j));
                }
            }
        }
    }
    // Each worker's run directory (its timeseries.csv, thinned, is overwritten run by run).
    let scratch = a.out.join("runs");
    let next = std::sync::atomic::AtomicUsize::new(0);
    let cells = std::sync::Mutex::new(Vec::new());
    let bar = crate::progress::runs("bench tolerance", jobs.len() as u64);
    std::thread::scope(|sc| {
        for w in 0..2 {
            let (jobs, next, cells, base, scratch, bar) =
                (&jobs, &next, &cells, &base, &scratch, &bar);
            sc.spawn(move || loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(&(law, aware, d, l, j)) = jobs.get(i) else {
                    return;
                };
                let mut s = base.clone();
                s.law.delay_compensation = aware;
                let faults = ActuationFaults {
                    delay_periods: d,
                    delay_us: 0,
                    jitter_us: j,
                    loss: l,
                    seed: a.seed,
                };
                let dir = scratch.join(format!("w{w}"));
                let r = sim::run_faulty(&s, &dir, false, faults).map(|o| o.summary);
                let cell = match r {
                    // SIGINT/SIGTERM: the cells measured so far are written.
                    Ok(sum) if sum.interrupted => return,
                    Ok(sum) => Cell {
                        law,
                        delay_periods: d,
                        loss: l,
                        jitter_us: j,
                        freq_dev_max_hz: sum.freq_dev_max_hz,
                        vod_min_v: sum.vod_min_v,
                        vod_max_v: sum.vod_max_v,
                        vod_excursion_v: (VOD_BAND[0] - sum.vod_min_v)
                            .max(sum.vod_max_v - VOD_BAND[1])
                            .max(0.0),
                        clamp_events: sum.clamp_events,
                        diverged: sum.diverged,
                    },
                    Err(e) => {
                        crate::progress::note(
                            bar,
                            &format!("{law} d={d} loss={l} jitter={j}: {e}"),
                        );
                        return;
                    }
                };
                // Progress, on stderr: the map itself is the JSON and the heat maps.
                crate::progress::note(
                    bar,
                    &format!(
                        "{law:>11} delay {d} loss {l:.2} jitter {j:>4} µs: freq_dev_max {:.4} Hz, \
                         v_od [{:.1}, {:.1}] V, clamps {}{}",
                        cell.freq_dev_max_hz,
                        cell.vod_min_v,
                        cell.vod_max_v,
                        cell.clamp_events,
                        if cell.diverged { ", DIVERGED" } else { "" }
                    ),
                );
                crate::progress::runs_done(bar);
                cells.lock().expect("no panic holds it").push(cell);
            });
        }
    });
    crate::progress::finish(bar);
    let mut cells = cells.into_inner().expect("threads joined");
    cells.sort_by(|x, y| {
        (x.law, x.jitter_us, x.delay_periods)
            .cmp(&(y.law, y.jitter_us, y.delay_periods))
            .then(x.loss.total_cmp(&y.loss))
    });
    std::fs::write(
        a.out.join("tolerance.json"),
        serde_json::to_string_pretty(&cells)?,
    )?;
    for law in ["delay-aware", "earlier"] {
        let mine: Vec<&Cell> = cells.iter().filter(|c| c.law == law).collect();
        heat_map(
            &a.out.join(format!("tolerance-{law}-freq.png")),
            &format!("{law} law: freq_dev_max [Hz] (t ≥ 6 s)"),
            a,
            &mine,
            |c| c.freq_dev_max_hz,
            0.05,
        )
        .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        heat_map(
            &a.out.join(format!("tolerance-{law}-vod.png")),
            &format!("{law} law: worst v_od excursion beyond [327, 353] V [V]"),
            a,
            &mine,
            |c| c.vod_excursion_v,
            10.0,
        )
        .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    }
    outln!("wrote {}", a.out.display())?;
    Ok(())
}

/// Green (0) → yellow (`scale`/2) → red (≥ `scale`).
fn colour(v: f64, scale: f64) -> RGBColor {
    let x = (v / scale).clamp(0.0, 1.0);
    if x < 0.5 {
        RGBColor((510.0 * x) as u8, 170, 60)
    } else {
        RGBColor(255, (170.0 * (2.0 - 2.0 * x)) as u8, 60)
    }
}

/// One panel per jitter value: delay periods across, loss down, each cell coloured by
/// `value` against `scale` and labelled with it.
fn heat_map(
    path: &Path,
    title: &str,
    a: &ToleranceArgs,
    cells: &[&Cell],
    value: impl Fn(&Cell) -> f64,
    scale: f64,
) -> Result<(), Box<dyn std::error::Error>> {
    crate::plot::register_font();
    let panels = a.jitters_us.len().max(1);
    let root = BitMapBackend::new(path, (420 * panels as u32, 420)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, body) = root.split_vertically(40);
    top.titled(title, ("sans-serif", 20))?;
    for (p, area) in body.split_evenly((1, panels)).iter().enumerate() {
        let j = a.jitters_us[p];
        let nx = a.delays.len();
        let ny = a.losses.len();
        let mut chart = ChartBuilder::on(area)
            .caption(format!("jitter {j} µs"), ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(
                (0..nx.saturating_sub(1)).into_segmented(),
                (0..ny.saturating_sub(1)).into_segmented(),
            )?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("delay [periods]")
            .y_desc("loss")
            .x_labels(nx)
            .y_labels(ny)
            // Each label at the centre of its cell.
            .x_label_formatter(&|x| match x {
                SegmentValue::CenterOf(x) => {
                    a.delays.get(*x).map_or(String::new(), |d| d.to_string())
                }
                _ => String::new(),
            })
            .y_label_formatter(&|y| match y {
                SegmentValue::CenterOf(y) => {
                    a.losses.get(*y).map_or(String::new(), |l| format!("{l}"))
                }
                _ => String::new(),
            })
            .draw()?;
        for c in cells.iter().filter(|c| c.jitter_us == j) {
            let (Some(x), Some(y)) = (
                a.delays.iter().position(|&d| d == c.delay_periods),
                a.losses.iter().position(|&l| l == c.loss),
            ) else {
                continue;
            };
            let v = value(c);
            let (x0, y0) = (SegmentValue::Exact(x), SegmentValue::Exact(y));
            let (x1, y1) = (SegmentValue::Exact(x + 1), SegmentValue::Exact(y + 1));
            chart.draw_series(std::iter::once(Rectangle::new(
                [(x0.clone(), y0.clone()), (x1.clone(), y1.clone())],
                colour(v, scale).filled(),
            )))?;
            let label = if c.diverged {
                "div".to_string()
            } else if v >= 1.0 {
                format!("{v:.1}")
            } else {
                format!("{v:.3}")
            };
            let px = chart.backend_coord(&(x0, y0));
            let px1 = chart.backend_coord(&(x1, y1));
            root.draw(&Text::new(
                label,
                ((px.0 + px1.0) / 2 - 18, (px.1 + px1.1) / 2 - 6),
                ("sans-serif", 14),
            ))?;
        }
    }
    root.present()?;
    Ok(())
}
