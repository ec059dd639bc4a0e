//! The merge of a distributed run: each agent's `timeseries.csv` (its own DG's columns, one row
//! per law step at plant time t) into the run's one `timeseries.csv` with every DG's columns, as
//! `resync sim` and `resync sil` write it, plus the band figures of `summary.json` and the plot
//! series.
//!
//! Rows are joined on the plant period of their t. The cells are copied as the agents wrote
//! them (no number is parsed and printed again), so a lockstep run, where every agent steps
//! every period, gives `resync sim`'s file byte for byte. A period some DG has no row for (its
//! agent was down, or missed that frame) keeps its row with that DG's cells empty; the figures
//! are taken over the values present, and the plots over the rows every DG has.

use crate::report::{Series, Summary, DG_COLUMNS};
use crate::scenario::Scenario;
use anyhow::Context;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// What the merge found, beyond the summary's figures.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct MergeReport {
    /// Rows of the merged CSV.
    pub rows: u64,
    /// Rows where every DG had its values.
    pub complete_rows: u64,
    /// Per DG (from 1): rows it had.
    pub rows_per_dg: Vec<u64>,
}

/// Index of a column in [`DG_COLUMNS`].
fn col(name: &str) -> usize {
    DG_COLUMNS.iter().position(|c| *c == name).unwrap_or(0)
}

/// One DG's rows: plant period → its 14 cells, as written.
type DgRows = BTreeMap<u64, String>;

/// Reads the agent CSVs of DG `dg` (1-based; one file per life of the agent, in order; a later
/// life's row for a period replaces an earlier one's; an empty file, of a life killed before
/// its header, has none). Also collects t's text per period.
fn read_dg(
    dg: usize,
    files: &[PathBuf],
    period_s: f64,
    t_text: &mut BTreeMap<u64, String>,
) -> anyhow::Result<DgRows> {
    let want: String = DG_COLUMNS.iter().map(|c| format!(",dg{dg}_{c}")).collect();
    let mut rows = DgRows::new();
    for f in files {
        let text =
            std::fs::read_to_string(f).with_context(|| format!("cannot read {}", f.display()))?;
        if text.is_empty() {
            // A life killed before its logger wrote the header: it left no row.
            continue;
        }
        let mut lines = text.lines();
        let header = lines.next().unwrap_or("");
        if header != format!("t{want}") {
            anyhow::bail!("{}: header is not DG {dg}'s columns: {header}", f.display());
        }
        for line in lines {
            let Some((t, cells)) = line.split_once(',') else {
                anyhow::bail!("{}: a row without cells: {line}", f.display());
            };
            let tv: f64 = t
                .parse()
                .with_context(|| format!("{}: t = {t:?}", f.display()))?;
            let k = (tv / period_s).round() as u64;
            t_text.entry(k).or_insert_with(|| t.to_owned());
            rows.insert(k, cells.to_owned());
        }
    }
    Ok(rows)
}

/// Writes `out/timeseries.csv` from `lives[i]` (DG i+1's agent CSVs) and fills `summary`'s
/// band figures. Returns the plot series and the merge's counts.
pub fn merge(
    s: &Scenario,
    lives: &[Vec<PathBuf>],
    out: &Path,
    summary: &mut Summary,
) -> anyhow::Result<(Series, MergeReport)> {
    let period = s.period_s();
    let n = lives.len();
    let mut t_text = BTreeMap::new();
    let per_dg: Vec<DgRows> = lives
        .iter()
        .enumerate()
        .map(|(i, files)| read_dg(i + 1, files, period, &mut t_text))
        .collect::<anyhow::Result<_>>()?;
    let path = out.join("timeseries.csv");
    let mut csv = std::io::BufWriter::new(
        std::fs::File::create(&path)
            .with_context(|| format!("cannot create {}", path.display()))?,
    );
    let mut header = String::from("t");
    for i in 1..=n {
        for c in DG_COLUMNS {
            header.push_str(&format!(",dg{i}_{c}"));
        }
    }
    writeln!(csv, "{header}")?;
    let empty = ",".repeat(DG_COLUMNS.len() - 1);
    let cfg = &s.report;
    let f0 = cfg.f_nominal_hz;
    let rms_from = s.duration_s - 5.0;
    let m_p: Vec<f64> = s.plant.dg.iter().map(|d| d.m_p).collect();
    let mut fig = Figures::default();
    let mut series = Series {
        f_hz: vec![Vec::new(); n],
        vod: vec![Vec::new(); n],
        mpp: vec![Vec::new(); n],
        phi_f: vec![Vec::new(); n],
        phi_v: vec![Vec::new(); n],
        assess_from_s: cfg.assess_from_s,
        ..Series::default()
    };
    let mut report = MergeReport {
        rows_per_dg: per_dg.iter().map(|r| r.len() as u64).collect(),
        ..MergeReport::default()
    };
    let decimate = (t_text.len() as u64 / crate::report::PLOT_POINTS).max(1);
    let mut last_complete: Option<Vec<Vec<f64>>> = None;
    for (k, t) in &t_text {
        let tv: f64 = t.parse().unwrap_or(f64::NAN);
        let mut line = t.clone();
        let mut values = Vec::with_capacity(n);
        for rows in &per_dg {
            line.push(',');
            match rows.get(k) {
                Some(cells) => {
                    line.push_str(cells);
                    values.push(Some(parse_cells(cells)));
                }
                None => {
                    line.push_str(&empty);
                    values.push(None);
                }
            }
        }
        line.push('\n');
        csv.write_all(line.as_bytes())?;
        report.rows += 1;
        fig.take(tv, &values, f0, cfg.assess_from_s, rms_from);
        if values.iter().all(Option::is_some) {
            let v: Vec<Vec<f64>> = values.into_iter().flatten().collect();
            if report.complete_rows % decimate == 0 {
                series.t.push(tv);
                for (i, d) in v.iter().enumerate() {
                    series.f_hz[i].push(d[col("f_hz")]);
                    series.vod[i].push(d[col("vod")]);
                    series.mpp[i].push(m_p[i] * d[col("p")]);
                    series.phi_f[i].push(d[col("phi_f")]);
                    series.phi_v[i].push(d[col("phi_v")]);
                }
            }
            report.complete_rows += 1;
            last_complete = Some(v);
        }
    }
    csv.flush()?;
    series.end_s = t_text.len() as f64 * period;
    fig.fill(summary, cfg.assess_from_s);
    summary.steps = report.rows;
    summary.covered_s = report.rows as f64 * period;
    if let Some(v) = last_complete {
        let mpp: Vec<f64> = v.iter().zip(&m_p).map(|(d, m)| m * d[col("p")]).collect();
        let (lo, hi) = mpp
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
                (l.min(x), h.max(x))
            });
        let mean = mpp.iter().sum::<f64>() / n as f64;
        summary.sharing_spread_pct = if mean.abs() > 0.0 && (hi - lo).is_finite() {
            100.0 * (hi - lo) / mean.abs()
        } else {
            f64::NAN
        };
    }
    Ok((series, report))
}

/// The 14 cells as numbers (an empty cell, a power not carried, is NaN).
fn parse_cells(cells: &str) -> Vec<f64> {
    cells
        .split(',')
        .map(|c| c.parse().unwrap_or(f64::NAN))
        .collect()
}

/// The band figures over the values present.
#[derive(Default)]
struct Figures {
    assessed: u64,
    freq_dev_max: f64,
    rms_sum: f64,
    rms_count: u64,
    vod_min: Option<f64>,
    vod_max: Option<f64>,
    phi_f_max: Option<f64>,
    phi_v_max: Option<f64>,
}

impl Figures {
    fn take(
        &mut self,
        t: f64,
        values: &[Option<Vec<f64>>],
        f0: f64,
        assess_from: f64,
        rms_from: f64,
    ) {
        if t >= assess_from {
            self.assessed += 1;
        }
        for d in values.iter().flatten() {
            let (f, v) = (d[col("f_hz")], d[col("vod")]);
            if t >= assess_from {
                self.freq_dev_max = self.freq_dev_max.max((f - f0).abs());
                self.vod_min = Some(self.vod_min.map_or(v, |m| m.min(v)));
                self.vod_max = Some(self.vod_max.map_or(v, |m| m.max(v)));
            }
            if t >= rms_from {
                self.rms_sum += (f - f0).powi(2);
                self.rms_count += 1;
            }
            let (pf, pv) = (d[col("phi_f")], d[col("phi_v")]);
            self.phi_f_max = Some(self.phi_f_max.map_or(pf, |m| m.max(pf)));
            self.phi_v_max = Some(self.phi_v_max.map_or(pv, |m| m.max(pv)));
        }
    }

    fn fill(&self, s: &mut Summary, assess_from: f64) {
        s.assess_from_s = assess_from;
        s.assessed_steps = self.assessed;
        let band = |v: Option<f64>| v.unwrap_or(f64::NAN);
        s.freq_dev_max_hz = if self.assessed > 0 {
            self.freq_dev_max
        } else {
            f64::NAN
        };
        s.freq_dev_rms_last5s_hz = if self.rms_count > 0 {
            (self.rms_sum / self.rms_count as f64).sqrt()
        } else {
            f64::NAN
        };
        s.vod_min_v = band(self.vod_min);
        s.vod_max_v = band(self.vod_max);
        s.phi_f_max = self.phi_f_max.unwrap_or(0.0);
        s.phi_v_max = self.phi_v_max.unwrap_or(0.0);
        if self.assessed == 0 {
            s.warn(format!(
                "no step reached the assessment window (t ≥ assess_from_s = {assess_from} s): the band figures are null, not a pass"
            ));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A life killed before its header left an empty file: it adds no row, and the next
    /// life's rows are read; a file of another DG is refused.
    #[test]
    fn an_empty_life_adds_nothing_and_a_foreign_header_is_refused() {
        let d = tempfile::tempdir().unwrap();
        let header: String = DG_COLUMNS.iter().map(|c| format!(",dg2_{c}")).collect();
        let cells = vec!["1"; DG_COLUMNS.len()].join(",");
        let (empty, second, foreign) = (
            d.path().join("a.csv"),
            d.path().join("b.csv"),
            d.path().join("c.csv"),
        );
        std::fs::write(&empty, "").unwrap();
        std::fs::write(&second, format!("t{header}\n2.001,{cells}\n")).unwrap();
        std::fs::write(&foreign, format!("t{}\n", header.replace("dg2_", "dg3_"))).unwrap();
        let mut t = BTreeMap::new();
        let rows = read_dg(2, &[empty.clone(), second], 1e-3, &mut t).unwrap();
        assert_eq!(rows.keys().copied().collect::<Vec<_>>(), [2001]);
        assert_eq!(t[&2001], "2.001");
        let e = read_dg(2, &[empty, foreign], 1e-3, &mut t).unwrap_err();
        assert!(
            format!("{e:#}").contains("header is not DG 2's columns"),
            "{e:#}"
        );
    }
}
