//! What a run leaves behind: `timeseries.csv` (one row per controller step, or every
//! `log_every`), `summary.json` (the band figures of the law issue) and the series the plots are
//! drawn from. Shared by `resync sim` and `resync sil`, so their files are comparable byte for
//! byte. Runs on the non-real-time side (it allocates and does file I/O).

use crate::scenario::ReportConfig;
use crate::scenario::MAX_RUN_DG;
use controller::law::AgentOutput;
use controller::telemetry;
use hil_bridge::signals::{DgMeasurement, PlantFrameLayout};
use serde::Serialize;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// One DG's values at one controller step: what the law saw and what it produced.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DgRow {
    pub f_hz: f64,
    pub vod: f64,
    pub p: f64,
    pub q: f64,
    pub omega_n: f64,
    pub v_n: f64,
    pub xi_f: f64,
    pub xi_v: f64,
    pub u_f: f64,
    pub u_v: f64,
    pub mu_f: f64,
    pub mu_v: f64,
    pub phi_f: f64,
    pub phi_v: f64,
}

impl DgRow {
    /// The row of one DG: what the plant reported, what the law produced (`out`), and the
    /// attack μ applied at the actuator. f = ω/2π. O(1).
    pub fn new(m: &DgMeasurement, out: &AgentOutput, mu: (f64, f64)) -> DgRow {
        DgRow {
            f_hz: m.omega / (2.0 * std::f64::consts::PI),
            vod: m.v_od,
            p: m.p,
            q: m.q,
            omega_n: m.omega_n,
            v_n: m.v_n,
            xi_f: out.xi_f,
            xi_v: out.xi_v,
            u_f: out.u_f,
            u_v: out.u_v,
            mu_f: mu.0,
            mu_v: mu.1,
            phi_f: out.phi_f,
            phi_v: out.phi_v,
        }
    }
}

/// Index of `p` in [`DG_COLUMNS`] (and [`DgRow`]'s values).
const P_COLUMN: usize = 2;
/// Index of `q` in [`DG_COLUMNS`].
const Q_COLUMN: usize = 3;

/// Column suffixes of [`DgRow`], in CSV order.
pub const DG_COLUMNS: [&str; 14] = [
    "f_hz", "vod", "p", "q", "omega_n", "v_n", "xi_f", "xi_v", "u_f", "u_v", "mu_f", "mu_v",
    "phi_f", "phi_v",
];

impl DgRow {
    fn values(&self) -> [f64; 14] {
        [
            self.f_hz,
            self.vod,
            self.p,
            self.q,
            self.omega_n,
            self.v_n,
            self.xi_f,
            self.xi_v,
            self.u_f,
            self.u_v,
            self.mu_f,
            self.mu_v,
            self.phi_f,
            self.phi_v,
        ]
    }
}

/// One controller step of the whole microgrid ([`MAX_RUN_DG`] DGs at most: a row is a fixed
/// array, so `sim` allocates nothing per step).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepRow {
    /// Controller time, s.
    pub t: f64,
    pub n: usize,
    pub dg: [DgRow; MAX_RUN_DG],
}

impl StepRow {
    pub fn new(t: f64, n: usize) -> Self {
        StepRow {
            t,
            n,
            dg: [DgRow::default(); MAX_RUN_DG],
        }
    }

    /// The row of one firmware step, with the attack's μ at its time. O(N).
    pub fn from_firmware(step: &telemetry::StepRow, mu: &[(f64, f64)]) -> Self {
        let mut row = StepRow::new(step.t, step.n);
        for ((dg, s), mu) in row.dg.iter_mut().zip(&step.dg[..step.n]).zip(mu) {
            *dg = DgRow::new(&s.plant, &s.law, *mu);
        }
        row
    }

    /// True when every value is finite.
    pub fn is_finite(&self) -> bool {
        self.t.is_finite()
            && self.dg[..self.n]
                .iter()
                .all(|d| d.values().iter().all(|v| v.is_finite()))
    }
}

/// Decimated series for the plots (at most ~[`PLOT_POINTS`] points).
#[derive(Clone, Debug, Default)]
pub struct Series {
    pub t: Vec<f64>,
    /// `[dg][sample]`
    pub f_hz: Vec<Vec<f64>>,
    pub vod: Vec<Vec<f64>>,
    /// m_Pi·P_i, rad/s (equal values mean proportional power sharing).
    pub mpp: Vec<Vec<f64>>,
    pub phi_f: Vec<Vec<f64>>,
    pub phi_v: Vec<Vec<f64>>,
    /// Where the run's law time ended, s (steps × period): the plots' last x tick.
    pub end_s: f64,
    /// Start of the assessment window, s: the frequency plot's y range is taken from t ≥ it.
    pub assess_from_s: f64,
}

/// Points kept per curve for the plots.
pub const PLOT_POINTS: u64 = 4000;

/// The summary of a run (`summary.json`; every key in `docs/outputs.md`). Band figures are
/// over t ≥ `assess_from_s`; a run that never reached it has no band figures: they are NaN
/// here, `null` in the JSON (serde_json writes a non-finite number as `null`), and `warnings`
/// says so.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Summary {
    /// The scenario's `name`.
    pub scenario: String,
    /// The `resync` version that made the run.
    pub resync_version: String,
    /// Wall-clock start of the run, RFC 3339 (UTC).
    pub started_at: String,
    pub law: String,
    pub attack: String,
    /// Where μ was added: `plant` (the plant's model injects it) or `controller` (resync adds it
    /// to the rates it sends; `[attack] at`).
    pub attack_at: String,
    pub discretisation: String,
    /// The implicit step's prediction of the last observed actuation residual (`[law]
    /// predict_actuation`).
    pub predict_actuation: bool,
    /// The delay-aware step (`[law] delay_compensation`).
    pub delay_compensation: bool,
    pub rate_hz: f64,
    /// The duration asked for, s.
    pub duration_s: f64,
    /// The law time the run actually covered, s (steps × period): less than `duration_s` when
    /// it diverged, was interrupted or ended on wall time.
    pub covered_s: f64,
    /// SIGINT or SIGTERM stopped the run; the files are complete up to `covered_s`.
    pub interrupted: bool,
    /// No plant frame arrived during the run (`resync run`/`sil`): every figure is empty.
    pub no_plant_frame: bool,
    /// The run ended on wall time (duration plus its grace) before its duration of plant time.
    pub wall_time_exceeded: bool,
    /// What a reader must know before reading the figures (an empty assessment window, no plant
    /// frame, an interrupt); also printed on stderr.
    pub warnings: Vec<String>,
    pub assess_from_s: f64,
    /// Steps with t ≥ assess_from_s (the band figures' sample count).
    pub assessed_steps: u64,
    /// max over DGs and t ≥ assess_from of |f_i − f_nominal|, Hz.
    pub freq_dev_max_hz: f64,
    /// RMS over DGs of f_i − f_nominal over the last 5 s, Hz.
    pub freq_dev_rms_last5s_hz: f64,
    pub vod_min_v: f64,
    pub vod_max_v: f64,
    /// 100·(max − min)/mean of m_Pi·P_i at the last step; NaN (written as null) when the
    /// signal map leaves a DG's P out ([`Recorder::carrying`]).
    pub sharing_spread_pct: f64,
    pub phi_f_max: f64,
    pub phi_v_max: f64,
    /// Engineering clamps of the law that changed a value (φ_max, rate limit, setpoint band).
    pub clamp_events: u64,
    /// Law time of the last step with a clamp event, s (`resync sim`; none without one).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub last_clamp_s: Option<f64>,
    /// Loops whose estimated attack passed the actuator's authority, when
    /// (`crate::authority`; `resync sim`, the SIL runs raise it as a watchdog transition).
    pub authority_exceeded: Vec<controller::authority::AuthorityEvent>,
    /// True when the clamps acted at least once per controller step on average: the law is
    /// riding its engineering limits, not controlling (the explicit discretisation at 1 kHz).
    pub clamp_saturated: bool,
    /// Plant steps in which a setpoint hit its saturation band.
    pub plant_saturation_events: u64,
    /// Non-finite values the law replaced in its own intermediates (a law step that met one).
    pub nonfinite_law_values: u64,
    /// Plant frames refused for a non-finite or out-of-range value (`resync run`/`sil`), and
    /// rows refused by the recorder for a non-finite value (`resync sim`, which then stops).
    pub nonfinite_frames: u64,
    pub diverged: bool,
    /// Why and when the run stopped early, if it did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub diverged_reason: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub diverged_at_s: Option<f64>,
    /// Controller steps actually run.
    pub steps: u64,
    /// Simulated seconds per wall-clock second.
    pub realtime_factor: f64,
    /// ‖e_f‖_∞ and ‖e_v‖_∞ of eqs 14–15 at the last step (rad/s, V).
    pub containment_error_f: f64,
    pub containment_error_v: f64,
    /// Link counters (SIL and HIL runs only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub link: Option<serde_json::Value>,
    /// Watchdog transitions (SIL and HIL runs only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub watchdog: Option<serde_json::Value>,
    /// Timing figures (SIL and HIL runs only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub timing: Option<serde_json::Value>,
    /// A distributed agent's own run (`resync agent`): its DG, process, endpoints, neighbours
    /// (counters, staleness events) and middleware counters.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub agent: Option<serde_json::Value>,
    /// A distributed run's agents (`resync sil --distributed`): each one's DG, pid, endpoints,
    /// exit status and counters.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub agents: Option<Vec<serde_json::Value>>,
    /// The live monitor (`--monitor`): its address, its queue and the records it forwarded
    /// and dropped (`docs/monitoring.md`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub monitor: Option<serde_json::Value>,
}

/// Writes the CSV and accumulates the summary's figures, one row at a time.
pub struct Recorder {
    csv: BufWriter<File>,
    n: usize,
    m_p: Vec<f64>,
    cfg: ReportConfig,
    rms_from: f64,
    /// duration / expected steps: the period, s.
    period_s: f64,
    decimate: u64,
    rows: u64,
    freq_dev_max: f64,
    rms_sum: f64,
    rms_count: u64,
    vod_min: f64,
    vod_max: f64,
    assessed: u64,
    phi_f_max: f64,
    phi_v_max: f64,
    last: Option<StepRow>,
    series: Series,
    line: String,
    /// Per DG: (P, Q) carried by the plant frames ([`Recorder::carrying`]).
    carried: Vec<(bool, bool)>,
}

impl Recorder {
    /// Creates `dir/timeseries.csv`. `m_p` are the plant's droop gains (for m_P·P),
    /// `expected_steps` sizes the plot decimation.
    pub fn create(
        dir: &Path,
        m_p: &[f64],
        cfg: &ReportConfig,
        duration_s: f64,
        expected_steps: u64,
    ) -> std::io::Result<Self> {
        Self::create_numbered(dir, 1, m_p, cfg, duration_s, expected_steps)
    }

    /// [`Recorder::create`] for the DGs numbered from `first_dg` (a distributed agent's CSV
    /// holds its own DG's columns, `dg3_…`).
    pub fn create_numbered(
        dir: &Path,
        first_dg: usize,
        m_p: &[f64],
        cfg: &ReportConfig,
        duration_s: f64,
        expected_steps: u64,
    ) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let csv_path = dir.join("timeseries.csv");
        let mut csv = BufWriter::new(File::create(&csv_path)?);
        let n = m_p.len();
        let mut header = String::from("t");
        for i in first_dg..first_dg + n {
            for c in DG_COLUMNS {
                header.push_str(&format!(",dg{i}_{c}"));
            }
        }
        writeln!(csv, "{header}")?;
        // The plot series is sized once: it then never grows during a run (a soak's RSS stays
        // flat; `vec![v; n]` would not keep the capacity of the clones).
        let decimate = (expected_steps / PLOT_POINTS).max(1);
        let points = (expected_steps / decimate + 2) as usize;
        let empty = || {
            (0..n)
                .map(|_| Vec::with_capacity(points))
                .collect::<Vec<_>>()
        };
        Ok(Recorder {
            csv,
            n,
            m_p: m_p.to_vec(),
            cfg: cfg.clone(),
            rms_from: duration_s - 5.0,
            period_s: duration_s / expected_steps.max(1) as f64,
            decimate,
            rows: 0,
            freq_dev_max: 0.0,
            rms_sum: 0.0,
            rms_count: 0,
            vod_min: f64::INFINITY,
            vod_max: f64::NEG_INFINITY,
            assessed: 0,
            phi_f_max: f64::NEG_INFINITY,
            phi_v_max: f64::NEG_INFINITY,
            last: None,
            series: Series {
                f_hz: empty(),
                vod: empty(),
                mpp: empty(),
                phi_f: empty(),
                phi_v: empty(),
                t: Vec::with_capacity(points),
                end_s: 0.0,
                assess_from_s: cfg.assess_from_s,
            },
            line: String::with_capacity(4096),
            carried: vec![(true, true); n],
        })
    }

    /// Which DGs' P and Q the plant frames carry: a signal map may leave them out, since the
    /// law does not read them (`docs/protocol.md`). A power not carried is an empty CSV field
    /// (never a NaN), has no sharing curve, and makes `sharing_spread_pct` null.
    #[must_use]
    pub fn carrying(mut self, plant: &PlantFrameLayout) -> Self {
        for (c, d) in self.carried.iter_mut().zip(&plant.dg) {
            *c = (d.p.is_some(), d.q.is_some());
        }
        self
    }

    /// True when every value of `row` is finite, powers not carried aside. O(N).
    fn finite(&self, row: &StepRow) -> bool {
        row.t.is_finite()
            && row.dg[..self.n]
                .iter()
                .zip(&self.carried)
                .all(|(d, &(p, q))| {
                    d.values().iter().enumerate().all(|(k, v)| {
                        v.is_finite() || (k == P_COLUMN && !p) || (k == Q_COLUMN && !q)
                    })
                })
    }

    /// Takes one controller step. Refuses (returns false, writes nothing) a row with a
    /// non-finite value, so no file ever holds one. Rows are written every `log_every`.
    pub fn record(&mut self, row: &StepRow) -> std::io::Result<bool> {
        if !self.finite(row) {
            return Ok(false);
        }
        let k = self.rows;
        self.rows += 1;
        let f0 = self.cfg.f_nominal_hz;
        if row.t >= self.cfg.assess_from_s {
            self.assessed += 1;
        }
        for d in &row.dg[..self.n] {
            if row.t >= self.cfg.assess_from_s {
                self.freq_dev_max = self.freq_dev_max.max((d.f_hz - f0).abs());
                self.vod_min = self.vod_min.min(d.vod);
                self.vod_max = self.vod_max.max(d.vod);
            }
            if row.t >= self.rms_from {
                self.rms_sum += (d.f_hz - f0).powi(2);
                self.rms_count += 1;
            }
            self.phi_f_max = self.phi_f_max.max(d.phi_f);
            self.phi_v_max = self.phi_v_max.max(d.phi_v);
        }
        if k % self.cfg.log_every as u64 == 0 {
            use std::fmt::Write as _;
            self.line.clear();
            let _ = write!(self.line, "{}", row.t);
            for (d, &(p, q)) in row.dg[..self.n].iter().zip(&self.carried) {
                for (k, v) in d.values().into_iter().enumerate() {
                    if (k == P_COLUMN && !p) || (k == Q_COLUMN && !q) {
                        self.line.push(',');
                    } else {
                        let _ = write!(self.line, ",{v}");
                    }
                }
            }
            self.line.push('\n');
            self.csv.write_all(self.line.as_bytes())?;
        }
        if k % self.decimate == 0 {
            self.series.t.push(row.t);
            for (i, d) in row.dg[..self.n].iter().enumerate() {
                self.series.f_hz[i].push(d.f_hz);
                self.series.vod[i].push(d.vod);
                if self.carried[i].0 {
                    self.series.mpp[i].push(self.m_p[i] * d.p);
                }
                self.series.phi_f[i].push(d.phi_f);
                self.series.phi_v[i].push(d.phi_v);
            }
        }
        self.last = Some(*row);
        Ok(true)
    }

    /// Rows taken so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// The last row taken.
    pub fn last(&self) -> Option<&StepRow> {
        self.last.as_ref()
    }

    /// Flushes the CSV and fills in the figures of `summary` (the caller sets the labels,
    /// counters and SIL objects). Returns the plot series.
    pub fn finish(mut self, summary: &mut Summary) -> std::io::Result<Series> {
        self.csv.flush()?;
        let finite_or_zero = |v: f64| if v.is_finite() { v } else { 0.0 };
        summary.assess_from_s = self.cfg.assess_from_s;
        summary.assessed_steps = self.assessed;
        let empty = self.assessed == 0;
        let band = |v: f64| if empty { f64::NAN } else { v };
        summary.freq_dev_max_hz = band(self.freq_dev_max);
        summary.freq_dev_rms_last5s_hz = if self.rms_count > 0 {
            (self.rms_sum / self.rms_count as f64).sqrt()
        } else {
            f64::NAN
        };
        summary.vod_min_v = band(self.vod_min);
        summary.vod_max_v = band(self.vod_max);
        summary.phi_f_max = finite_or_zero(self.phi_f_max);
        summary.phi_v_max = finite_or_zero(self.phi_v_max);
        if empty {
            summary.warn(format!(
                "no step reached the assessment window (t ≥ assess_from_s = {} s): the band \
                 figures are null, not a pass",
                self.cfg.assess_from_s
            ));
        }
        summary.steps = self.rows;
        self.series.end_s = self.rows as f64 * self.period_s;
        self.series.assess_from_s = self.cfg.assess_from_s;
        if let Some(last) = &self.last {
            let mpp: Vec<f64> = (0..self.n).map(|i| self.m_p[i] * last.dg[i].p).collect();
            let (lo, hi) = mpp
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
                    (l.min(v), h.max(v))
                });
            let mean = mpp.iter().sum::<f64>() / self.n as f64;
            summary.sharing_spread_pct = if self.carried.iter().any(|c| !c.0) {
                // Not every P reached us: no spread to report (NaN is written as null).
                f64::NAN
            } else if mean.abs() > 0.0 {
                finite_or_zero(100.0 * (hi - lo) / mean.abs())
            } else {
                0.0
            };
        }
        Ok(self.series)
    }
}

impl Summary {
    /// A summary with the labels every run reports: the scenario, this version, the start
    /// time (now), the law's switches.
    pub fn start(s: &crate::scenario::Scenario) -> Summary {
        Summary {
            scenario: s.name.clone(),
            resync_version: env!("CARGO_PKG_VERSION").to_string(),
            started_at: humantime::format_rfc3339_millis(std::time::SystemTime::now()).to_string(),
            law: format!("{:?}", s.law.kind).to_lowercase(),
            attack: s.attack_label(),
            attack_at: s.attack.at.name().to_string(),
            discretisation: format!("{:?}", s.law.discretisation).to_lowercase(),
            predict_actuation: s.law.predict_actuation,
            delay_compensation: s.law.delay_compensation,
            rate_hz: s.rate_hz,
            duration_s: s.duration_s,
            ..Summary::default()
        }
    }

    /// Adds a warning (also printed on stderr, once, by [`print_warnings`]).
    pub fn warn(&mut self, w: String) {
        self.warnings.push(w);
    }
}

/// Prints the summary's warnings on stderr.
pub fn print_warnings(s: &Summary) {
    for w in &s.warnings {
        eprintln!("warning: {w}");
    }
}

/// Every file name a `resync` run writes into its output directory. [`prepare_out_dir`] removes
/// them all before a run, so a directory never mixes two runs' files (a `sim` into a former
/// `sil` directory keeps no `session.rec`, `--no-plots` no old PNG); other files are left.
pub const ARTEFACTS: [&str; 10] = [
    "timeseries.csv",
    "summary.json",
    "session.rec",
    "replay.json",
    "soak.json",
    "frequency.png",
    "vod.png",
    "sharing.png",
    "phi.png",
    "compare.png",
];

/// Creates `dir` (and its parents) and removes the [`ARTEFACTS`] an earlier run left in it.
/// Errors name the path.
pub fn prepare_out_dir(dir: &Path) -> anyhow::Result<()> {
    use anyhow::Context;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    for name in ARTEFACTS {
        let path = dir.join(name);
        match std::fs::remove_file(&path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(e)
                    .with_context(|| format!("cannot remove the stale {}", path.display()))
            }
            _ => {}
        }
    }
    Ok(())
}

/// Writes `dir/summary.json`.
pub fn write_summary(dir: &Path, summary: &Summary) -> std::io::Result<()> {
    let text = serde_json::to_string_pretty(summary).map_err(std::io::Error::other)?;
    std::fs::write(dir.join("summary.json"), text + "\n")
}
