//! The benches' PNG histograms: latency distributions as lines over log-spaced bins (20 per
//! decade), log-scale counts, one panel per row, in the embedded font of [`crate::plot`].

use hdrhistogram::Histogram;
use plotters::prelude::*;
use std::path::Path;

pub(super) struct Curve {
    pub(super) label: String,
    pub(super) bins: Vec<(f64, u64)>,
}

const BINS_PER_DECADE: f64 = 20.0;
const BIN_LO_US: f64 = 0.01;

fn bin_index(us: f64) -> usize {
    ((us.max(BIN_LO_US) / BIN_LO_US).log10() * BINS_PER_DECADE).floor() as usize
}

fn bin_centre(i: usize) -> f64 {
    BIN_LO_US * 10f64.powf((i as f64 + 0.5) / BINS_PER_DECADE)
}

fn collect_bins(it: impl Iterator<Item = (f64, u64)>) -> Vec<(f64, u64)> {
    let mut counts = vec![0u64; 200];
    for (us, c) in it {
        let i = bin_index(us).min(counts.len() - 1);
        counts[i] += c;
    }
    counts
        .iter()
        .enumerate()
        .filter(|(_, &c)| c > 0)
        .map(|(i, &c)| (bin_centre(i), c))
        .collect()
}

pub(super) fn bin_hdr(h: &Histogram<u64>) -> Vec<(f64, u64)> {
    collect_bins(
        h.iter_recorded()
            .map(|v| (v.value_iterated_to() as f64 / 1e3, v.count_at_value())),
    )
}

/// cyclictest's 1 µs buckets: bucket v holds [v, v+1) µs; plotted at v + 0.5.
pub(super) fn bin_us_buckets(b: &[(u64, u64)]) -> Vec<(f64, u64)> {
    collect_bins(b.iter().map(|&(v, c)| (v as f64 + 0.5, c)))
}

const COLOURS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(255, 127, 14),
];

pub(super) struct Panel {
    pub(super) title: String,
    pub(super) x_label: &'static str,
    pub(super) curves: Vec<Curve>,
}

/// Histograms as lines over log-spaced bins, log-scale counts; one panel per row.
pub(super) fn plot_panels(path: &Path, panels: &[Panel]) -> Result<(), Box<dyn std::error::Error>> {
    crate::plot::register_font();
    let root = BitMapBackend::new(path, (1100, 480 * panels.len() as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((panels.len(), 1));
    for (area, p) in areas.iter().zip(panels) {
        draw_panel(area, p)?;
    }
    root.present()?;
    Ok(())
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    p: &Panel,
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    let (mut lo, mut hi, mut cmax) = (f64::INFINITY, 0f64, 1u64);
    for &(x, c) in p.curves.iter().flat_map(|c| c.bins.iter()) {
        lo = lo.min(x);
        hi = hi.max(x);
        cmax = cmax.max(c);
    }
    if !lo.is_finite() {
        (lo, hi) = (0.01, 10.0);
    }
    let (lo, hi) = (lo / 2.0, (hi * 2.0).max(lo * 10.0));
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 19))
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(70)
        .build_cartesian_2d(
            (lo..hi).log_scale(),
            (0.5f64..(cmax as f64 * 3.0)).log_scale(),
        )?;
    chart
        .configure_mesh()
        .x_desc(p.x_label)
        .y_desc("count (20 bins per decade)")
        .label_style(("sans-serif", 14))
        .draw()?;
    for (i, c) in p.curves.iter().enumerate() {
        let col = COLOURS[i % COLOURS.len()];
        let pts: Vec<(f64, f64)> = c.bins.iter().map(|&(x, n)| (x, n as f64)).collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))?
            .label(c.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
        chart.draw_series(pts.into_iter().map(|pt| Circle::new(pt, 3, col.filled())))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()?;
    Ok(())
}

/// One panel of [`plot_scale`]: title, unit, the medians and (dashed) the maxima.
type ScalePanel<'a> = (&'a str, &'a str, Vec<f64>, Option<Vec<f64>>);

/// `resync bench scale`'s figure: wall time per simulated second, CPU per agent step, peak RSS
/// per agent and the plant's cost per period against the number of agents (log–log), one
/// panel each, medians with the agents' maxima dashed.
pub(super) fn plot_scale(
    path: &Path,
    rows: &[super::scale::Row],
) -> Result<(), Box<dyn std::error::Error>> {
    crate::plot::register_font();
    let root = BitMapBackend::new(path, (2000, 450)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((1, 4));
    let n: Vec<f64> = rows.iter().map(|r| r.agents as f64).collect();
    let panels: [ScalePanel; 4] = [
        (
            "wall time per simulated second (lockstep)",
            "s / s",
            rows.iter().map(|r| r.wall_per_sim_s).collect(),
            None,
        ),
        (
            "CPU per agent step (process, median; max dashed)",
            "µs",
            rows.iter().map(|r| r.cpu_per_step_us.median).collect(),
            Some(rows.iter().map(|r| r.cpu_per_step_us.max).collect()),
        ),
        (
            "peak RSS per agent (median; max dashed)",
            "MiB",
            rows.iter().map(|r| r.max_rss_mib.median).collect(),
            Some(rows.iter().map(|r| r.max_rss_mib.max).collect()),
        ),
        (
            "the plant alone, per 1 ms period (DGs = agents)",
            "µs",
            rows.iter().map(|r| r.plant_us_per_period).collect(),
            None,
        ),
    ];
    for (area, (title, unit, y, ymax)) in areas.iter().zip(panels) {
        let all = y.iter().chain(ymax.iter().flatten()).copied();
        let (lo, hi) = all
            .filter(|v| v.is_finite() && *v > 0.0)
            .fold((f64::INFINITY, 0f64), |(l, h), v| (l.min(v), h.max(v)));
        let (lo, hi) = if lo.is_finite() {
            (lo / 2.0, hi * 2.0)
        } else {
            (0.1, 10.0)
        };
        let (x0, x1) = (
            n.iter().copied().fold(f64::INFINITY, f64::min) / 1.5,
            n.iter().copied().fold(1.0, f64::max) * 1.5,
        );
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((x0..x1).log_scale(), (lo..hi).log_scale())?;
        chart
            .configure_mesh()
            .x_desc("agents (DGs)")
            .y_desc(unit)
            .label_style(("sans-serif", 13))
            .draw()?;
        let col = COLOURS[0];
        let pts: Vec<(f64, f64)> = n.iter().copied().zip(y).collect();
        chart.draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))?;
        chart.draw_series(pts.into_iter().map(|pt| Circle::new(pt, 4, col.filled())))?;
        if let Some(m) = ymax {
            let col = COLOURS[2];
            chart.draw_series(DashedLineSeries::new(
                n.iter().copied().zip(m),
                6,
                4,
                col.stroke_width(2),
            ))?;
        }
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_are_log_spaced() {
        assert_eq!(bin_index(0.01), 0);
        assert_eq!(bin_index(0.1), 20);
        assert!((bin_centre(20) / 0.1 - 10f64.powf(0.025)).abs() < 1e-9);
    }
}
