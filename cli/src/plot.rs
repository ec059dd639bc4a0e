//! PNG plots of a run (plotters' bitmap backend with an embedded DejaVu Sans, so no system font
//! or library is needed): frequency, v_od, m_P·P and φ per DG, and the conventional-vs-resilient
//! comparison in the layout of the paper's Fig. 3.

use crate::report::Series;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

/// DGs named in a panel's legend (the 500 px panel has room for about this many rows).
const LEGEND_ROWS: usize = 16;
const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
const COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// Registers the embedded DejaVu Sans as plotters' `sans-serif`, once per process.
pub(crate) fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded file is a valid TrueType font; a failure here would only lose the labels.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

type PlotResult = Result<(), Box<dyn std::error::Error>>;

/// How a panel's axes are chosen.
#[derive(Clone, Copy, Debug)]
struct Axes {
    /// The last x value (and tick): where the run ended.
    x_end: f64,
    /// Take the y range from the samples with t ≥ this (the frequency plot: the assessed
    /// window, so the 0.01 Hz response is not hidden by the start-up dip); values outside are
    /// drawn at the edge of the panel.
    y_from: f64,
}

/// At most this many ticks on the x axis.
const X_TICKS: usize = 11;

/// The x ticks of a run ending at `end` s: 0, whole steps of a round size (1, 2 or 5 × 10ⁿ,
/// at most [`X_TICKS`] of them), and `end` itself as the last tick (a step tick closer to it
/// than half a step is dropped, so their labels do not overlap).
fn x_ticks(end: f64) -> Vec<f64> {
    if !(end.is_finite() && end > 0.0) {
        return vec![0.0];
    }
    let raw = end / (X_TICKS - 1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|&st| st >= raw)
        .unwrap_or(10.0 * mag);
    let mut ticks: Vec<f64> = (0..)
        .map(|i| i as f64 * step)
        .take_while(|&x| x < end - step / 2.0)
        .collect();
    ticks.push(end);
    ticks
}

/// The x axis of a panel: 0..end with the ticks of [`x_ticks`] (plotters' own f64 axis picks
/// round ticks, which leave the end of the run unlabelled).
struct TimeAxis {
    inner: plotters::coord::types::RangedCoordf64,
    ticks: Vec<f64>,
}

impl TimeAxis {
    fn new(end: f64) -> TimeAxis {
        TimeAxis {
            inner: (0.0..end).into(),
            ticks: x_ticks(end),
        }
    }
}

impl Ranged for TimeAxis {
    type ValueType = f64;
    // Labels come from `tick_label` (the mesh's x label formatter).
    type FormatOption = plotters::coord::ranged1d::DefaultFormatting;

    fn range(&self) -> std::ops::Range<f64> {
        self.inner.range()
    }

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(value, limit)
    }

    fn key_points<Hint: plotters::coord::ranged1d::KeyPointHint>(&self, _: Hint) -> Vec<f64> {
        self.ticks.clone()
    }
}

/// A tick's label: as few decimals as its value needs (at most 3).
fn tick_label(x: f64) -> String {
    let s = format!("{x:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_owned()
}

/// The y range of a panel: the finite values of the samples with `t ≥ from` (the frequency
/// panel's assessed window, so a start-up dip does not squash the response), or of every
/// sample when none is that late, or `0..1` when there is no finite value; padded by 5 %.
fn y_range(t: &[f64], y: &[Vec<f64>], from: f64) -> (f64, f64) {
    let range = |from: f64| {
        y.iter()
            .flat_map(|c| {
                c.iter()
                    .zip(t)
                    .filter(|&(_, &tt)| tt >= from)
                    .map(|(v, _)| *v)
            })
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
                (l.min(v), h.max(v))
            })
    };
    let (mut lo, mut hi) = range(from);
    if !lo.is_finite() || !hi.is_finite() {
        (lo, hi) = range(f64::NEG_INFINITY);
    }
    if !lo.is_finite() || !hi.is_finite() {
        (lo, hi) = (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-6 * hi.abs().max(1.0));
    (lo - pad, hi + pad)
}

/// One panel: a curve per DG of `y[dg][sample]` against `t`, the legend to the right of the
/// plotting area (off the curves).
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    y_label: &str,
    t: &[f64],
    y: &[Vec<f64>],
    axes: Axes,
) -> PlotResult
where
    DB::ErrorType: 'static,
{
    let t1 = axes.x_end.max(t.last().copied().unwrap_or(0.0)).max(1e-9);
    let (y0, y1) = y_range(t, y, axes.y_from);
    let (w, _) = area.dim_in_pixel();
    // The legend's column: the right 80 px of the panel.
    let (plot_area, legend_area) = area.split_horizontally(w.saturating_sub(80));
    let mut chart = ChartBuilder::on(&plot_area)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(70)
        .build_cartesian_2d(TimeAxis::new(t1), y0..y1)?;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc(y_label)
        .x_label_formatter(&|x| tick_label(*x))
        .label_style(("sans-serif", 13))
        .draw()?;
    for (i, curve) in y.iter().enumerate() {
        let c = COLOURS[i % COLOURS.len()];
        chart.draw_series(LineSeries::new(
            t.iter().copied().zip(curve.iter().map(|v| v.clamp(y0, y1))),
            c.stroke_width(2),
        ))?;
        let row = 45 + 20 * i as i32;
        if i < LEGEND_ROWS {
            legend_area.draw(&PathElement::new(
                vec![(5, row), (25, row)],
                c.stroke_width(2),
            ))?;
        }
        // Past LEGEND_ROWS DGs (`mesh64`) the colours repeat; the legend says how many more.
        if i < LEGEND_ROWS || i == LEGEND_ROWS && y.len() > i {
            let text = match i < LEGEND_ROWS {
                true => format!("DG{}", i + 1),
                false => format!("+{} DGs", y.len() - LEGEND_ROWS),
            };
            legend_area.draw(&Text::new(text, (30, row - 7), ("sans-serif", 13)))?;
        }
    }
    Ok(())
}

fn single(
    path: &Path,
    title: &str,
    y_label: &str,
    s: &Series,
    y: &[Vec<f64>],
    y_from: f64,
) -> PlotResult {
    let root = BitMapBackend::new(path, (1000, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let axes = Axes {
        x_end: s.end_s,
        y_from,
    };
    panel(&root, title, y_label, &s.t, y, axes)?;
    root.present()?;
    Ok(())
}

/// The axes of a whole-run panel (y from every sample).
fn whole(s: &Series) -> Axes {
    Axes {
        x_end: s.end_s,
        y_from: f64::NEG_INFINITY,
    }
}

/// The frequency panel's title note.
fn freq_note(s: &Series) -> String {
    format!("y range from t ≥ {} s", s.assess_from_s)
}

/// Writes `frequency.png`, `vod.png`, `sharing.png` and `phi.png` into `dir`.
pub fn plot_run(dir: &Path, label: &str, s: &Series) -> PlotResult {
    register_font();
    single(
        &dir.join("frequency.png"),
        &format!("Frequency — {label} ({})", freq_note(s)),
        "f [Hz]",
        s,
        &s.f_hz,
        s.assess_from_s,
    )?;
    let all = f64::NEG_INFINITY;
    single(
        &dir.join("vod.png"),
        &format!("Voltage v_od — {label}"),
        "v_od [V]",
        s,
        &s.vod,
        all,
    )?;
    single(
        &dir.join("sharing.png"),
        &format!("Power sharing m_P·P — {label}"),
        "m_P·P [rad/s]",
        s,
        &s.mpp,
        all,
    )?;
    let phi_path = dir.join("phi.png");
    let root = BitMapBackend::new(&phi_path, (1000, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(400);
    panel(
        &top,
        &format!("Adaptive gain φ_f — {label}"),
        "φ_f",
        &s.t,
        &s.phi_f,
        whole(s),
    )?;
    panel(
        &bottom,
        &format!("Adaptive gain φ_v — {label}"),
        "φ_v",
        &s.t,
        &s.phi_v,
        whole(s),
    )?;
    root.present()?;
    Ok(())
}

/// Writes `compare.png`: conventional (left) and resilient (right), rows f, v_od and m_P·P,
/// as in the paper's Fig. 3.
pub fn plot_compare(path: &Path, conventional: &Series, resilient: &Series) -> PlotResult {
    register_font();
    let root = BitMapBackend::new(path, (1600, 1200)).into_drawing_area();
    root.fill(&WHITE)?;
    let cells = root.split_evenly((3, 2));
    for (col, (name, s)) in [("conventional", conventional), ("resilient", resilient)]
        .into_iter()
        .enumerate()
    {
        panel(
            &cells[col],
            &format!("Frequency — {name} ({})", freq_note(s)),
            "f [Hz]",
            &s.t,
            &s.f_hz,
            Axes {
                x_end: s.end_s,
                y_from: s.assess_from_s,
            },
        )?;
        panel(
            &cells[2 + col],
            &format!("Voltage v_od — {name}"),
            "v_od [V]",
            &s.t,
            &s.vod,
            whole(s),
        )?;
        panel(
            &cells[4 + col],
            &format!("Power sharing m_P·P — {name}"),
            "m_P·P [rad/s]",
            &s.t,
            &s.mpp,
            whole(s),
        )?;
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_frequency_range_leaves_out_the_start_up_dip() {
        // A start-up dip to 59.68 Hz in the first second, then a 0.01 Hz response.
        let t: Vec<f64> = (0..200).map(|i| i as f64 * 0.1).collect();
        let f: Vec<f64> = t
            .iter()
            .map(|&tt| {
                if tt < 1.0 {
                    59.68
                } else {
                    60.0 + 0.01 * (tt / 20.0)
                }
            })
            .collect();
        let (lo, hi) = y_range(&t, std::slice::from_ref(&f), 2.0);
        assert!(lo > 59.99 && hi < 60.02, "{lo}..{hi}");
        assert!(hi - lo < 0.02, "the response fills the panel: {lo}..{hi}");
        // The whole run, dip included, when asked.
        let (lo_all, _) = y_range(&t, &[f], f64::NEG_INFINITY);
        assert!(lo_all < 59.68);
    }

    #[test]
    fn the_range_falls_back_when_no_sample_is_late_enough_or_finite() {
        let t = [0.0, 0.5];
        let (lo, hi) = y_range(&t, &[vec![1.0, 3.0]], 10.0);
        assert!(lo < 1.0 && hi > 3.0 && hi < 3.2, "{lo}..{hi}");
        let (lo, hi) = y_range(&t, &[vec![f64::NAN, f64::INFINITY]], 0.0);
        assert!(lo < 0.0 && hi > 1.0 && hi < 1.1, "{lo}..{hi}");
    }

    #[test]
    fn the_last_x_tick_is_the_end_of_the_run() {
        for end in [20.0, 7.3, 0.25, 3600.0, 19.95] {
            let ticks = x_ticks(end);
            assert_eq!(ticks.first(), Some(&0.0), "{end}");
            assert_eq!(ticks.last(), Some(&end), "{end}");
            assert!(ticks.len() <= X_TICKS + 1, "{end}: {ticks:?}");
            let step = ticks[1] - ticks[0];
            assert!(
                ticks.windows(2).all(|w| w[1] - w[0] >= step / 2.0 - 1e-12),
                "{end}: no two ticks closer than half a step: {ticks:?}"
            );
        }
        assert_eq!(
            x_ticks(20.0),
            (0..=10).map(|i| 2.0 * i as f64).collect::<Vec<_>>()
        );
        assert_eq!(tick_label(7.3), "7.3");
        assert_eq!(tick_label(20.0), "20");
    }
}
