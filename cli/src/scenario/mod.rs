//! A scenario: graph, law, attack, plant and reporting, loaded from TOML and validated as a
//! whole at load, so that a bad file is refused with the key and the reason before anything
//! runs. The shipped scenarios are embedded (`paper`, `ieee34`, `ieee34-hil`, `mesh16`,
//! `mesh64`: see [`EMBEDDED_SCENARIOS`]); `--scenario FILE` reads another one. A `[cells]`
//! table repeats the graph ([`cells`]), as a `[cells]` plant file repeats the plant.
//!
//! Composition: a scenario file may start from another with `extends = "paper"` (an embedded
//! name, or a file relative to it) and write only what differs; its tables are merged key by
//! key over the base's (an array replaces the base's array). A lab file (`scenario = …`) adds
//! the lab's tables to a scenario it names.

use controller::divergence::{DivergenceConfig, Envelope};
use controller::graph::{Graph, GraphConfig};
use controller::law::{Discretisation, Law, LawConfig, LawKind};
use hil_bridge::signals::{SignalMaps, SignalMapsConfig, MAX_DG};

pub mod cells;
use plant_model::attack::{Attack, AttackConfig, Preset};
use plant_model::PlantParams;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The paper scenario, as shipped.
pub const PAPER_SCENARIO_TOML: &str = include_str!("../../../scenarios/paper.toml");

/// The scenarios shipped in the binary, by the name `--scenario` takes: the paper's case on the
/// 4-DG microgrid, and on the IEEE 34-bus feeder (Table 1, 20 s; and the paper's HIL case,
/// 10 s of exponential attacks from t = 5 s).
pub const EMBEDDED_SCENARIOS: &[(&str, &str)] = &[
    ("paper", PAPER_SCENARIO_TOML),
    ("ieee34", include_str!("../../../scenarios/ieee34.toml")),
    (
        "ieee34-hil",
        include_str!("../../../scenarios/ieee34-hil.toml"),
    ),
    ("mesh16", include_str!("../../../scenarios/mesh16.toml")),
    ("mesh64", include_str!("../../../scenarios/mesh64.toml")),
];

/// The most DGs a run may have: the firmware's law holds as many
/// ([`controller::firmware::MAX_LAW_DG`]: the distributed agents' neighbour mask is 64 bits),
/// and so do a run's rows ([`crate::report::StepRow`]).
pub const MAX_RUN_DG: usize = controller::firmware::MAX_LAW_DG;

/// The plant files shipped in the binary, by the file name a scenario's `plant` key gives.
const EMBEDDED_PLANTS: &[(&str, &str)] = &[
    ("paper-plant.toml", plant_model::PAPER_PLANT_TOML),
    ("ieee34-plant.toml", plant_model::IEEE34_PLANT_TOML),
    ("mesh16-plant.toml", plant_model::MESH16_PLANT_TOML),
    ("mesh64-plant.toml", plant_model::MESH64_PLANT_TOML),
];

/// How deep `extends` may chain (a loop is refused at this depth).
const MAX_EXTENDS: usize = 4;

fn embedded_scenario(name: &str) -> Option<&'static str> {
    EMBEDDED_SCENARIOS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, text)| *text)
}

/// Merges `over` into `base` key by key: tables merge recursively, any other value (an array
/// included) replaces the base's.
fn merge_tables(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_tables(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

/// What a run reports and how.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReportConfig {
    /// Start of the assessment window of the summary's band figures, s.
    pub assess_from_s: f64,
    /// Write one CSV row every N controller steps.
    pub log_every: u32,
    /// Nominal frequency the summary measures deviation from, Hz.
    pub f_nominal_hz: f64,
    pub divergence: DivergenceConfig,
}

impl ReportConfig {
    /// The divergence envelope the run is checked against.
    pub fn envelope(&self) -> Envelope {
        Envelope {
            f_nominal_hz: self.f_nominal_hz,
            limits: self.divergence.clone(),
        }
    }
}

/// The scenario file's own keys (the plant is read separately, see [`Scenario::from_toml`]).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: String,
    duration_s: f64,
    rate_hz: f64,
    plant: toml::Value,
    graph: GraphConfig,
    /// Copies of `graph` ([`cells`]).
    #[serde(default)]
    cells: Option<cells::CellsConfig>,
    law: LawConfig,
    #[serde(default)]
    attack: AttackConfig,
    report: ReportConfig,
    #[serde(default)]
    link: Option<hil_bridge::link::LinkConfig>,
    #[serde(default)]
    executor: Option<toml::Value>,
    #[serde(default)]
    watchdog: Option<controller::watchdog::WatchdogConfig>,
    #[serde(default)]
    signals: Option<SignalMapsConfig>,
}

/// A lab file: the scenario it runs, by name, and what the lab adds to it. The scenario's own
/// values (graph, law, attack, plant, report) are not repeated: they exist once, in the named
/// scenario (a shipped name such as `paper`, the embedded `scenarios/paper.toml`).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LabFile {
    /// A shipped scenario name ([`EMBEDDED_SCENARIOS`]), or a scenario file relative to the
    /// lab file's directory.
    scenario: String,
    /// The lab's name (default: the scenario's).
    #[serde(default)]
    name: Option<String>,
    /// Overrides the scenario's duration, s.
    #[serde(default)]
    duration_s: Option<f64>,
    /// Overrides the scenario's attack (`none`, `table1`, `exp-only`): a lab whose model
    /// injects no attack runs the scenario with `none`.
    #[serde(default)]
    attack: Option<Preset>,
    #[serde(default)]
    link: Option<hil_bridge::link::LinkConfig>,
    #[serde(default)]
    executor: Option<toml::Value>,
    #[serde(default)]
    watchdog: Option<controller::watchdog::WatchdogConfig>,
    /// The lab's signal maps (an OPAL model's Mux order), replacing the scenario's.
    #[serde(default)]
    signals: Option<SignalMapsConfig>,
}

/// The message of a TOML error, with its line when the error has a span in `text`.
fn toml_error(e: &toml::de::Error, text: Option<&str>) -> String {
    match (e.span(), text) {
        (Some(span), Some(text)) if span.start <= text.len() => {
            let line = text[..span.start].matches('\n').count() + 1;
            format!("{} (line {line})", e.message())
        }
        _ => e.message().to_string(),
    }
}

/// Deserialises `text` as a `T`; a refusal names the key path (`law.frequency.beta`, from
/// `serde_path_to_error`) and the line (from toml's span).
fn parse_toml<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, (String, String)> {
    serde_path_to_error::deserialize(toml::Deserializer::new(text)).map_err(|e| {
        let path = e.path().to_string();
        let key = if path.is_empty() || path == "." {
            "(toml)".to_string()
        } else {
            path
        };
        (key, toml_error(e.inner(), Some(text)))
    })
}

/// A validated scenario.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub name: String,
    pub duration_s: f64,
    pub rate_hz: f64,
    pub graph: GraphConfig,
    pub law: LawConfig,
    pub attack: AttackConfig,
    pub plant: PlantParams,
    pub report: ReportConfig,
    /// `[link]`: the UDP link to the plant (`resync run`).
    pub link: Option<hil_bridge::link::LinkConfig>,
    /// `[executor]`: the fixed-period loop (`resync run`).
    pub executor: Option<controller::executor::ExecutorConfig>,
    /// `[watchdog]`: timeouts and input ranges (`resync run`).
    pub watchdog: Option<controller::watchdog::WatchdogConfig>,
    /// `[signals]` as written (`None`: the default maps for the plant's DGs).
    pub signals_config: Option<SignalMapsConfig>,
    /// The signal maps both ends of one link speak (`[signals]`, or the defaults), validated
    /// against the link's format and the plant's DGs at load; `None` when the plant has more
    /// DGs than one frame carries ([`MAX_DG`]): such a scenario runs in `sim` or with one link
    /// per DG (`sil --distributed`) only ([`Scenario::maps`]).
    pub signals: Option<SignalMaps>,
}

/// A refused scenario: which key, and why.
#[derive(Debug, thiserror::Error)]
#[error("scenario `{source_name}`: {key}: {reason}")]
pub struct ScenarioError {
    pub source_name: String,
    pub key: String,
    pub reason: String,
}

impl ScenarioError {
    fn new(source_name: &str, key: &str, reason: String) -> ScenarioError {
        ScenarioError {
            source_name: source_name.into(),
            key: key.into(),
            reason,
        }
    }
}

/// Overrides from the command line, applied before validation.
#[derive(Clone, Debug, Default)]
pub struct Overrides {
    pub law: Option<LawKind>,
    pub attack: Option<Preset>,
    pub rate_hz: Option<f64>,
    pub duration_s: Option<f64>,
    pub discretisation: Option<Discretisation>,
    pub log_every: Option<u32>,
    pub predict_actuation: Option<bool>,
}

impl Scenario {
    /// The embedded paper scenario.
    pub fn paper() -> Self {
        Self::from_toml(PAPER_SCENARIO_TOML, "paper", None)
            .expect("the embedded paper scenario is valid")
    }

    /// An embedded scenario by name ([`EMBEDDED_SCENARIOS`]) or a path to a TOML file.
    pub fn load(name_or_path: &str) -> Result<Self, ScenarioError> {
        if let Some(text) = embedded_scenario(name_or_path) {
            return Self::from_toml(text, name_or_path, None);
        }
        let path = Path::new(name_or_path);
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            source_name: name_or_path.into(),
            key: "(file)".into(),
            reason: e.to_string(),
        })?;
        Self::from_toml(&text, name_or_path, path.parent())
    }

    /// Parses and validates. `plant` is either a table (the [`PlantParams`] keys) or a file name,
    /// resolved against `base_dir`; `paper-plant.toml` without a base dir is the embedded one.
    pub fn from_toml(
        text: &str,
        source_name: &str,
        base_dir: Option<&Path>,
    ) -> Result<Self, ScenarioError> {
        let err = |key: &str, reason: String| ScenarioError::new(source_name, key, reason);
        let doc: toml::Table =
            toml::from_str(text).map_err(|e| err("(toml)", toml_error(&e, Some(text))))?;
        if doc.contains_key("scenario") {
            return Self::from_lab(text, source_name, base_dir);
        }
        if doc.contains_key("extends") {
            let merged = Self::resolve_extends(doc, source_name, base_dir, 0)?;
            let text = toml::to_string(&merged)
                .map_err(|e| err("extends", format!("cannot re-serialise the merge: {e}")))?;
            return Self::from_toml(&text, source_name, base_dir);
        }
        let mut file: ScenarioFile = parse_toml(text).map_err(|(key, reason)| err(&key, reason))?;
        if let Some(c) = &file.cells {
            file.graph = c
                .expand(&file.graph)
                .map_err(|(key, reason)| err(&key, reason))?;
        }
        let plant = match &file.plant {
            toml::Value::String(name) => {
                let in_dir = base_dir.map(|d| d.join(name)).filter(|p| p.exists());
                let embedded = EMBEDDED_PLANTS.iter().find(|(n, _)| n == name);
                let plant_text = match (in_dir, embedded) {
                    (Some(path), _) => std::fs::read_to_string(&path)
                        .map_err(|e| err("plant", format!("{}: {e}", path.display())))?,
                    (None, Some((_, text))) => text.to_string(),
                    (None, None) => {
                        return Err(err(
                            "plant",
                            format!(
                                "`{name}` is neither a file next to the scenario nor a shipped plant ({})",
                                EMBEDDED_PLANTS
                                    .iter()
                                    .map(|(n, _)| *n)
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            ),
                        ))
                    }
                };
                PlantParams::from_toml_str(&plant_text).map_err(|e| err("plant", e.to_string()))?
            }
            table @ toml::Value::Table(_) => {
                let p: PlantParams = table
                    .clone()
                    .try_into()
                    .map_err(|e: toml::de::Error| err("plant", toml_error(&e, None)))?;
                p.validate().map_err(|e| err("plant", e.to_string()))?;
                p
            }
            _ => return Err(err("plant", "must be a file name or a table".into())),
        };
        let s = Scenario {
            name: file.name,
            duration_s: file.duration_s,
            rate_hz: file.rate_hz,
            graph: file.graph,
            law: file.law,
            attack: file.attack,
            plant,
            report: file.report,
            link: file.link,
            executor: None,
            watchdog: file.watchdog,
            signals_config: file.signals,
            signals: None,
        };
        let mut s = s
            .with_executor(file.executor)
            .map_err(|(key, reason)| err(&key, reason))?;
        s.validate().map_err(|(key, reason)| err(&key, reason))?;
        s.signals = s
            .resolve_signals()
            .map_err(|(key, reason)| err(&key, reason))?;
        Ok(s)
    }

    /// The table `doc` with its `extends` chain merged under it (the base first, each file's
    /// keys over it). The base is an embedded scenario name or a file relative to `base_dir`;
    /// a lab file as a base, or a chain deeper than [`MAX_EXTENDS`], is refused.
    fn resolve_extends(
        mut doc: toml::Table,
        source_name: &str,
        base_dir: Option<&Path>,
        depth: usize,
    ) -> Result<toml::Table, ScenarioError> {
        let err = |reason: String| ScenarioError::new(source_name, "extends", reason);
        let Some(base) = doc.remove("extends") else {
            return Ok(doc);
        };
        let base = base
            .as_str()
            .ok_or_else(|| err("must be a scenario name or a file".into()))?
            .to_string();
        if depth >= MAX_EXTENDS {
            return Err(err(format!(
                "more than {MAX_EXTENDS} levels of `extends` (a loop?) at `{base}`"
            )));
        }
        let (text, dir) = match embedded_scenario(&base) {
            Some(text) => (text.to_string(), None),
            None => {
                let path =
                    base_dir.map_or_else(|| Path::new(&base).to_path_buf(), |d| d.join(&base));
                let text = std::fs::read_to_string(&path)
                    .map_err(|e| err(format!("{}: {e}", path.display())))?;
                (text, path.parent().map(Path::to_path_buf))
            }
        };
        let base_doc: toml::Table = toml::from_str(&text)
            .map_err(|e| err(format!("{base}: {}", toml_error(&e, Some(&text)))))?;
        if base_doc.contains_key("scenario") {
            return Err(err(format!("{base} is a lab file; name a scenario")));
        }
        let mut merged = Self::resolve_extends(base_doc, &base, dir.as_deref(), depth + 1)?;
        merge_tables(&mut merged, doc);
        Ok(merged)
    }

    /// The `[signals]` maps, validated: names, duplicates, what the law needs (refused with
    /// `signals.plant_to_controller[4]` and the reason), the link format's slot limit
    /// (`opal-asyncip` without a `[link]`), and the plant's number of DGs; the defaults for
    /// the plant's DGs when the table is absent.
    fn resolve_signals(&self) -> Result<Option<SignalMaps>, (String, String)> {
        let n = self.plant.dg.len();
        let Some(cfg) = &self.signals_config else {
            return Ok((n <= MAX_DG).then(|| SignalMaps::default_for(n)));
        };
        let format = self.link.as_ref().map(|l| l.format).unwrap_or_default();
        let key = |e: &hil_bridge::signals::SignalError| match e.key() {
            "" => "signals".to_string(),
            k => format!("signals.{k}"),
        };
        let maps = SignalMaps::load(cfg.clone(), &format).map_err(|e| {
            let reason = e.to_string();
            let reason = reason
                .strip_prefix(&format!("{}: ", e.key()))
                .unwrap_or(&reason)
                .to_string();
            (key(&e), reason)
        })?;
        if maps.n_dg() != n {
            return Err((
                "signals".into(),
                format!("the maps address {} DGs but the plant has {n}", maps.n_dg()),
            ));
        }
        Ok(Some(maps))
    }

    /// The signal maps of one link to the plant carrying every DG (`resync sil`, `run`,
    /// `opal-map`, `replay`), or the error naming the frame's limit for a scenario with more
    /// DGs than [`MAX_DG`].
    pub fn maps(&self) -> Result<&SignalMaps, ScenarioError> {
        self.signals.as_ref().ok_or_else(|| {
            ScenarioError::new(
                &self.name,
                "graph.followers",
                format!(
                    "{} DGs: one link's frame carries at most {MAX_DG} (hil_bridge::signals::MAX_DG:                      seq, t_sim, echo_seq and six values per DG fit one 64-value opal-asyncip                      frame); run it with `resync sim` or `resync sil --distributed` (one link                      per DG)",
                    self.graph.followers.len()
                ),
            )
        })
    }

    /// A lab file ([`LabFile`]): loads the scenario it names, then adds its `[link]`,
    /// `[executor]` and `[watchdog]` and applies its overrides. A lab file naming another lab
    /// file is refused (one level of composition, so a chain cannot loop).
    fn from_lab(
        text: &str,
        source_name: &str,
        base_dir: Option<&Path>,
    ) -> Result<Self, ScenarioError> {
        let err = |key: &str, reason: String| ScenarioError::new(source_name, key, reason);
        let lab: LabFile = parse_toml(text).map_err(|(key, reason)| err(&key, reason))?;
        let base = if let Some(text) = embedded_scenario(&lab.scenario) {
            Scenario::from_toml(text, &lab.scenario, None)?
        } else {
            let path = match base_dir {
                Some(dir) => dir.join(&lab.scenario),
                None => Path::new(&lab.scenario).to_path_buf(),
            };
            let text = std::fs::read_to_string(&path)
                .map_err(|e| err("scenario", format!("{}: {e}", path.display())))?;
            let doc: toml::Table = toml::from_str(&text).map_err(|e| {
                err(
                    "scenario",
                    format!("{}: {}", path.display(), toml_error(&e, Some(&text))),
                )
            })?;
            if doc.contains_key("scenario") {
                return Err(err(
                    "scenario",
                    format!("{} is a lab file itself; name a scenario", path.display()),
                ));
            }
            let name = path.to_string_lossy();
            Scenario::from_toml(&text, &name, path.parent())?
        };
        let mut s = base
            .with(&Overrides {
                duration_s: lab.duration_s,
                attack: lab.attack,
                ..Default::default()
            })
            .map_err(|e| err(&e.key, e.reason))?;
        if let Some(name) = lab.name {
            s.name = name;
        }
        s.link = lab.link.or(s.link);
        s.watchdog = lab.watchdog.or(s.watchdog);
        s.signals_config = lab.signals.or(s.signals_config);
        let mut s = s
            .with_executor(lab.executor)
            .map_err(|(key, reason)| err(&key, reason))?;
        s.validate().map_err(|(key, reason)| err(&key, reason))?;
        s.signals = s
            .resolve_signals()
            .map_err(|(key, reason)| err(&key, reason))?;
        Ok(s)
    }

    /// Reads an `[executor]` table. The loop period is the scenario's `rate_hz`: the table may
    /// repeat it as `period_us` (the OP5650's exchange rate written next to the lab's other
    /// timing), but a `period_us` that differs from 1/`rate_hz` sets the period twice,
    /// differently, and is refused.
    fn with_executor(mut self, table: Option<toml::Value>) -> Result<Self, (String, String)> {
        let Some(table) = table else {
            return Ok(self);
        };
        let given = table.get("period_us").and_then(|v| v.as_integer());
        let mut e: controller::executor::ExecutorConfig = table
            .try_into()
            .map_err(|e: toml::de::Error| ("executor".to_string(), toml_error(&e, None)))?;
        let period_us = (1e6 / self.rate_hz).round();
        if let Some(p) = given {
            if p as f64 != period_us {
                return Err((
                    "executor.period_us".into(),
                    format!(
                        "{p} µs, but rate_hz = {} gives a period of {period_us} µs: the period \
                         is set twice, differently (drop period_us, or make them agree)",
                        self.rate_hz
                    ),
                ));
            }
        }
        e.period_us = period_us as u32;
        self.executor = Some(e);
        Ok(self)
    }

    /// Applies command-line overrides and validates again.
    pub fn with(mut self, o: &Overrides) -> Result<Self, ScenarioError> {
        if let Some(k) = o.law {
            self.law.kind = k;
        }
        if let Some(d) = o.discretisation {
            self.law.discretisation = d;
        }
        if let Some(p) = o.attack {
            self.attack = AttackConfig {
                preset: Some(p),
                signals: vec![],
                at: self.attack.at,
                // The scenario's choice of DGs stays (`mesh64`: every fourth DG).
                every: self.attack.every,
            };
        }
        if let Some(r) = o.rate_hz {
            self.rate_hz = r;
            if let Some(e) = self.executor.as_mut() {
                e.period_us = (1e6 / r).round() as u32;
            }
        }
        if let Some(d) = o.duration_s {
            self.duration_s = d;
        }
        if let Some(p) = o.predict_actuation {
            self.law.predict_actuation = p;
        }
        if let Some(n) = o.log_every {
            self.report.log_every = n;
        }
        self.validate().map_err(|(key, reason)| ScenarioError {
            source_name: self.name.clone(),
            key,
            reason,
        })?;
        Ok(self)
    }

    /// Whole-scenario checks: each section, and that they fit together (N, the step sizes).
    fn validate(&self) -> Result<(), (String, String)> {
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0) {
            return Err((
                "rate_hz".into(),
                format!("{} must be finite and > 0", self.rate_hz),
            ));
        }
        if !(self.duration_s.is_finite() && self.duration_s > 0.0) {
            return Err((
                "duration_s".into(),
                format!("{} must be finite and > 0", self.duration_s),
            ));
        }
        let n = self.graph.followers.len();
        if n > MAX_RUN_DG {
            return Err((
                "graph.followers".into(),
                format!(
                    "{n} DGs: at most {MAX_RUN_DG} (the distributed agents' 64-bit neighbour \
                     mask, controller::neighbour)"
                ),
            ));
        }
        let graph = Graph::new(&self.graph).map_err(|e| ("graph".to_string(), e.to_string()))?;
        if graph.len() != self.plant.dg.len() {
            return Err((
                "graph.followers".into(),
                format!(
                    "{} followers but the plant has {} DGs",
                    graph.len(),
                    self.plant.dg.len()
                ),
            ));
        }
        self.law
            .validate()
            .map_err(|e| (e.key.clone(), e.to_string()))?;
        self.check_leaders_in_band()?;
        Attack::new(&self.attack, graph.len())
            .map_err(|e| ("attack".to_string(), e.to_string()))?;
        let period = self.period_s();
        let ratio = period / self.plant.step_s;
        if (ratio - ratio.round()).abs() > 1e-9 * ratio || ratio.round() < 1.0 {
            return Err((
                "rate_hz".into(),
                format!(
                    "the control period {period} s is not a whole multiple of the plant step plant.step_s = {} s",
                    self.plant.step_s
                ),
            ));
        }
        let period_ns = controller::time::Nanos::from_secs_f64(period);
        if let Some(w) = &self.watchdog {
            w.validate(period_ns)
                .map_err(|e| (e.key.to_string(), e.reason.clone()))?;
        }
        if let Some(e) = &self.executor {
            e.validate()
                .map_err(|e| (e.key.to_string(), e.reason.clone()))?;
        }
        let r = &self.report;
        if r.log_every == 0 {
            return Err(("report.log_every".into(), "must be ≥ 1".into()));
        }
        if !(r.assess_from_s.is_finite() && r.assess_from_s >= 0.0) {
            return Err((
                "report.assess_from_s".into(),
                "must be finite and ≥ 0".into(),
            ));
        }
        let d = &r.divergence;
        if !(d.f_dev_hz > 0.0 && d.vod_min_v < d.vod_max_v) {
            return Err((
                "report.divergence".into(),
                "needs f_dev_hz > 0 and vod_min_v < vod_max_v".into(),
            ));
        }
        Ok(())
    }

    /// Every leader's reference inside the law's setpoint band: a reference outside it asks
    /// for a setpoint the law refuses to move to.
    fn check_leaders_in_band(&self) -> Result<(), (String, String)> {
        for l in &self.graph.leaders {
            for (what, value, band, unit, key) in [
                (
                    "f_hz",
                    l.f_hz,
                    self.law.frequency.band,
                    "Hz",
                    "law.frequency.band",
                ),
                ("v", l.v, self.law.voltage.band, "V", "law.voltage.band"),
            ] {
                if !(band[0]..=band[1]).contains(&value) {
                    return Err((
                        format!("graph.leader `{}`.{what}", l.name),
                        format!(
                            "{value} {unit} is outside {key} = [{}, {}] {unit}",
                            band[0], band[1]
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The control period 1/rate_hz, s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Number of controller steps in the run.
    pub fn steps(&self) -> u64 {
        (self.duration_s * self.rate_hz).round() as u64
    }

    /// Builds the law (validated already, so this only allocates).
    pub fn build_law(&self) -> Law {
        let graph = Graph::new(&self.graph).expect("validated at load");
        Law::new(self.law.clone(), graph).expect("validated at load")
    }

    /// Builds the attack.
    pub fn build_attack(&self) -> Attack {
        Attack::new(&self.attack, self.graph.followers.len()).expect("validated at load")
    }

    /// A short label of the attack for summaries: the preset name (`table1-every4` on every
    /// fourth DG), `custom`, or `none`.
    pub fn attack_label(&self) -> String {
        match (self.attack.preset, self.attack.signals.is_empty()) {
            (Some(p), true) => match self.attack.every {
                Some(k) if p != Preset::None => format!("{}-every{k}", p.name()),
                _ => p.name().into(),
            },
            (None, true) => "none".into(),
            _ => "custom".into(),
        }
    }
}

#[cfg(test)]
mod tests;
