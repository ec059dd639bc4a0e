//! PNG plots of a run (plotters' bitmap backend with an embedded DejaVu Sans, so no system font
//! or library is needed): frequency, v_od, m_P·P and φ per DG, and the conventional-vs-resilient
//! comparison in the layout of the paper's Fig. 3.

use crate::report::Series;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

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

pub(crate) fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded file is a valid TrueType font; a failure here would only lose the labels.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

type PlotResult = Result<(), Box<dyn std::error::Error>>;

/// One panel: a curve per DG of `y[dg][sample]` against `t`.
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    y_label: &str,
    t: &[f64],
    y: &[Vec<f64>],
) -> PlotResult
where
    DB::ErrorType: 'static,
{
    let (t0, t1) = (
        t.first().copied().unwrap_or(0.0),
        t.last().copied().unwrap_or(1.0).max(1e-9),
    );
    let (mut lo, mut hi) = y
        .iter()
        .flatten()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    if !lo.is_finite() || !hi.is_finite() {
        (lo, hi) = (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-6 * hi.abs().max(1.0));
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(70)
        .build_cartesian_2d(t0..t1, (lo - pad)..(hi + pad))?;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc(y_label)
        .label_style(("sans-serif", 13))
        .draw()?;
    for (i, curve) in y.iter().enumerate() {
        let c = COLOURS[i % COLOURS.len()];
        chart
            .draw_series(LineSeries::new(
                t.iter().copied().zip(curve.iter().copied()),
                c.stroke_width(2),
            ))?
            .label(format!("DG{}", i + 1))
            .legend(move |(x, yy)| {
                PathElement::new(vec![(x, yy), (x + 18, yy)], c.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()?;
    Ok(())
}

fn single(path: &Path, title: &str, y_label: &str, t: &[f64], y: &[Vec<f64>]) -> PlotResult {
    let root = BitMapBackend::new(path, (1000, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    panel(&root, title, y_label, t, y)?;
    root.present()?;
    Ok(())
}

/// Writes `frequency.png`, `vod.png`, `sharing.png` and `phi.png` into `dir`.
pub fn plot_run(dir: &Path, label: &str, s: &Series) -> PlotResult {
    register_font();
    single(
        &dir.join("frequency.png"),
        &format!("Frequency — {label}"),
        "f [Hz]",
        &s.t,
        &s.f_hz,
    )?;
    single(
        &dir.join("vod.png"),
        &format!("Voltage v_od — {label}"),
        "v_od [V]",
        &s.t,
        &s.vod,
    )?;
    single(
        &dir.join("sharing.png"),
        &format!("Power sharing m_P·P — {label}"),
        "m_P·P [rad/s]",
        &s.t,
        &s.mpp,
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
    )?;
    panel(
        &bottom,
        &format!("Adaptive gain φ_v — {label}"),
        "φ_v",
        &s.t,
        &s.phi_v,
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
            &format!("Frequency — {name}"),
            "f [Hz]",
            &s.t,
            &s.f_hz,
        )?;
        panel(
            &cells[2 + col],
            &format!("Voltage v_od — {name}"),
            "v_od [V]",
            &s.t,
            &s.vod,
        )?;
        panel(
            &cells[4 + col],
            &format!("Power sharing m_P·P — {name}"),
            "m_P·P [rad/s]",
            &s.t,
            &s.mpp,
        )?;
    }
    root.present()?;
    Ok(())
}
