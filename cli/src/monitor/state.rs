//! The monitor's picture of the run, built on its own thread from what the recorder forwards
//! ([`Item`]): the latest values per DG, a bounded series of decimated points for the page, the
//! latest counters of the cycle, link and watchdog ([`LiveCounters`]), the wake-up and
//! round-trip histograms filled from the records' samples, and the watchdog's states and
//! transitions. `/metrics`, `/api/summary` and the page's events are rendered from it.

use super::feed::Item;
use controller::live::LiveCounters;
use controller::watchdog::{State as WdState, Transition};
use hdrhistogram::Histogram;
use hil_bridge::signals::MAX_DG;
use serde_json::{json, Value};
use std::collections::VecDeque;
use std::sync::Arc;

/// Points of a run's series: one every duration / `MAX_POINTS` of law time.
pub const MAX_POINTS: usize = 2000;

/// Points the page's series keeps (older ones are dropped first): a run of its duration makes
/// at most `MAX_POINTS` + 1 (one per interval, and its last step), so all of them.
const SERIES_CAPACITY: usize = MAX_POINTS + 2;

/// The states of the watchdog, by group, as `/metrics` shows them (one gauge per state).
pub const WATCHDOG_STATES: [(&str, WdState); 8] = [
    ("link", WdState::Starting),
    ("link", WdState::Normal),
    ("link", WdState::Holding),
    ("link", WdState::FailSafe),
    ("timing", WdState::OnTime),
    ("timing", WdState::Degraded),
    ("authority", WdState::WithinAuthority),
    ("authority", WdState::BeyondAuthority),
];

/// The group a watchdog state belongs to (see [`WATCHDOG_STATES`]).
fn group_of(s: WdState) -> usize {
    match s {
        WdState::Starting | WdState::Normal | WdState::Holding | WdState::FailSafe => 0,
        WdState::OnTime | WdState::Degraded => 1,
        WdState::WithinAuthority | WdState::BeyondAuthority => 2,
    }
}

/// What the monitor knows of the run before it starts.
#[derive(Clone, Debug)]
pub struct RunInfo {
    pub scenario: String,
    pub law: String,
    pub attack: String,
    pub rate_hz: f64,
    pub duration_s: f64,
    /// Law steps the run is asked for.
    pub steps: u64,
    /// The DGs the run's rows carry, and the number of the first (a distributed agent's own).
    pub n: usize,
    pub first_dg: usize,
    /// Droop gains m_P of those DGs, for m_P·P.
    pub m_p: Vec<f64>,
    /// Law time between two points of the page's series, s.
    pub point_every_s: f64,
}

impl RunInfo {
    /// The run of `s` over its DGs `first_dg..first_dg + n`: a point every
    /// duration / [`MAX_POINTS`] of law time (at least one period).
    pub fn of(s: &crate::scenario::Scenario, first_dg: usize, n: usize) -> RunInfo {
        RunInfo {
            scenario: s.name.clone(),
            law: format!("{:?}", s.law.kind).to_lowercase(),
            attack: s.attack_label(),
            rate_hz: s.rate_hz,
            duration_s: s.duration_s,
            steps: s.steps(),
            n,
            first_dg,
            m_p: s.plant.dg[first_dg..first_dg + n]
                .iter()
                .map(|d| d.m_p)
                .collect(),
            point_every_s: (s.duration_s / MAX_POINTS as f64).max(s.period_s()),
        }
    }
}

/// One DG's values at one law step: the CSV's row type (its μ columns zero: the monitor shows
/// what the law saw and sent).
pub type DgPoint = crate::report::DgRow;

/// One law step of every DG the rows carry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// Law time, s.
    pub t: f64,
    pub dg: [DgPoint; MAX_DG],
}

impl Point {
    /// The point of one firmware step (f = ω/2π). O(N).
    pub fn of(step: &controller::telemetry::StepRow) -> Point {
        let mut dg = [DgPoint::default(); MAX_DG];
        for (d, s) in dg.iter_mut().zip(&step.dg[..step.n]) {
            *d = DgPoint::new(&s.plant, &s.law, (0.0, 0.0));
        }
        Point { t: step.t, dg }
    }
}

/// One event for the page's stream (`/api/events`): its name and JSON data.
#[derive(Clone, Debug)]
pub struct Event {
    pub name: &'static str,
    pub data: Arc<str>,
}

impl Event {
    fn new(name: &'static str, data: &Value) -> Event {
        Event {
            name,
            data: data.to_string().into(),
        }
    }

    /// The stream's last event: the run has ended.
    pub fn is_end(&self) -> bool {
        self.name == "end"
    }
}

/// A latency histogram as the executor keeps its own (1 ns..10 s, 2 significant digits), with
/// the sum and maximum of what went in.
pub struct Latency {
    pub hist: Histogram<u64>,
    pub sum_ns: u128,
    pub max_ns: u64,
}

impl Latency {
    fn new() -> Latency {
        let mut hist = Histogram::new_with_bounds(1, 10_000_000_000, 2).expect("static bounds");
        hist.auto(false);
        Latency {
            hist,
            sum_ns: 0,
            max_ns: 0,
        }
    }

    fn record(&mut self, ns: &[u32]) {
        for &v in ns {
            let v = u64::from(v);
            self.hist.saturating_record(v);
            self.sum_ns += u128::from(v);
            self.max_ns = self.max_ns.max(v);
        }
    }

    /// The `q` quantile, ns (0 while empty), as `TimingStats::summary` takes it.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.hist.is_empty() {
            0
        } else {
            self.hist.value_at_quantile(q)
        }
    }

    /// [`Latency::quantile_ns`] in µs, as summary.json's `timing` writes it.
    pub fn quantile_us(&self, q: f64) -> f64 {
        self.quantile_ns(q) as f64 / 1000.0
    }
}

/// The monitor's picture of the run.
pub struct State {
    pub info: RunInfo,
    /// The newest point.
    pub last: Option<Point>,
    pub series: VecDeque<Point>,
    /// Points taken since the start (the series keeps the last `SERIES_CAPACITY`).
    pub points_total: u64,
    /// The newest counters.
    pub live: Option<LiveCounters>,
    pub wake: Latency,
    pub rtt: Latency,
    /// The current state of each group of [`WATCHDOG_STATES`] (link, timing, authority).
    pub current: [WdState; 3],
    pub transitions: Vec<Transition>,
    /// Transitions into each of [`WATCHDOG_STATES`].
    pub entered: [u64; 8],
    /// The run's summary.json once it has ended.
    pub final_summary: Option<Value>,
    /// The feed's counters (forwarded, dropped), read when rendering.
    pub feed: Arc<super::feed::FeedCounters>,
    /// CLOCK_MONOTONIC when the monitor started: transitions are reported from it.
    start_ns: u64,
}

impl State {
    /// The picture before the run: the watchdog starting, on time, within authority.
    pub fn new(info: RunInfo, feed: Arc<super::feed::FeedCounters>) -> State {
        State {
            info,
            last: None,
            series: VecDeque::with_capacity(SERIES_CAPACITY),
            points_total: 0,
            live: None,
            wake: Latency::new(),
            rtt: Latency::new(),
            current: [WdState::Starting, WdState::OnTime, WdState::WithinAuthority],
            transitions: Vec::new(),
            entered: [0; 8],
            final_summary: None,
            feed,
            start_ns: controller::rtsys::monotonic_ns(),
        }
    }

    /// Whether the run has ended (its summary is in).
    pub fn finished(&self) -> bool {
        self.final_summary.is_some()
    }

    /// Takes one item; returns the events for the page. (`Item::Finish` is applied by the
    /// caller, which acknowledges it: [`State::finish`].)
    pub fn apply(&mut self, item: Item) -> Vec<Event> {
        match item {
            Item::Point(p) => {
                if self.series.len() == SERIES_CAPACITY {
                    self.series.pop_front();
                }
                self.series.push_back(p);
                self.points_total += 1;
                self.last = Some(p);
                vec![Event::new("point", &self.point_json(&p))]
            }
            Item::Transition(t) => {
                self.current[group_of(t.to)] = t.to;
                if let Some(i) = WATCHDOG_STATES.iter().position(|(_, s)| *s == t.to) {
                    self.entered[i] += 1;
                }
                let t0 = controller::time::Nanos(t.t.0.saturating_sub(self.start_ns));
                self.transitions.push(Transition { t: t0, ..t });
                vec![Event::new("status", &self.status_json())]
            }
            Item::Live(l) => {
                self.wake.record(&l.wake_ns[..usize::from(l.wake_len)]);
                self.rtt.record(&l.rtt_ns[..usize::from(l.rtt_len)]);
                self.live = Some(l);
                vec![Event::new("status", &self.status_json())]
            }
            Item::Finish(..) => Vec::new(),
        }
    }

    /// The run has ended with `summary` (summary.json): served from now on; the page's
    /// stream gets the last status and its end.
    pub fn finish(&mut self, summary: Value) -> Vec<Event> {
        self.final_summary = Some(summary);
        vec![
            Event::new("status", &self.status_json()),
            Event::new("end", &json!({})),
        ]
    }

    /// What a page that connects now is sent first: the series so far and the status (and
    /// the end, if the run has ended).
    pub fn history(&self) -> Vec<Event> {
        let points: Vec<Value> = self.series.iter().map(|p| self.point_json(p)).collect();
        let mut v = vec![
            Event::new(
                "history",
                &json!({ "info": self.info_json(), "points": points }),
            ),
            Event::new("status", &self.status_json()),
        ];
        if self.finished() {
            v.push(Event::new("end", &json!({})));
        }
        v
    }

    fn info_json(&self) -> Value {
        let i = &self.info;
        json!({
            "scenario": i.scenario, "law": i.law, "attack": i.attack, "rate_hz": i.rate_hz,
            "duration_s": i.duration_s, "steps": i.steps,
            "dgs": (0..i.n).map(|k| format!("dg{}", i.first_dg + k + 1)).collect::<Vec<_>>(),
        })
    }

    /// A point for the page: f, v_od, m_P·P, φ_f and φ_v per DG.
    fn point_json(&self, p: &Point) -> Value {
        let dg = &p.dg[..self.info.n];
        let col = |f: &dyn Fn(usize, &DgPoint) -> f64| -> Vec<Value> {
            dg.iter()
                .enumerate()
                .map(|(i, d)| finite(f(i, d)))
                .collect()
        };
        json!({
            "t": p.t,
            "f": col(&|_, d| d.f_hz),
            "vod": col(&|_, d| d.vod),
            "mpp": col(&|i, d| self.info.m_p[i] * d.p),
            "phi_f": col(&|_, d| d.phi_f),
            "phi_v": col(&|_, d| d.phi_v),
        })
    }

    /// The page's status: watchdog states and transitions, link counters, progress.
    pub fn status_json(&self) -> Value {
        let l = self.live.as_ref();
        let link = l.map(|l| &l.link);
        json!({
            "finished": self.finished(),
            "law_steps": l.map_or(0, |l| l.counts.law_steps),
            "steps": self.info.steps,
            "t": self.last.map(|p| p.t),
            "watchdog": {
                "link": self.current[0].name(),
                "timing": self.current[1].name(),
                "authority": self.current[2].name(),
                "transitions": self.transitions.len(),
                "recent": self.transitions.iter().rev().take(12).collect::<Vec<_>>(),
            },
            "link": {
                "received": link.map_or(0, |k| k.received_ok),
                "lost": link.map_or(0, |k| k.seq.lost),
                "duplicated": link.map_or(0, |k| k.seq.duplicated),
                "reordered": link.map_or(0, |k| k.seq.reordered),
                "malformed": link.map_or(0, |k| k.malformed.total()),
                "foreign": link.map_or(0, |k| k.foreign),
                "sent": link.map_or(0, |k| k.sent),
                "rtt_p99_us": self.rtt.quantile_us(0.99),
            },
            "timing": {
                "wake_p99_us": self.wake.quantile_us(0.99),
                "overruns": l.map_or(0, |l| l.overruns),
            },
            "monitor_dropped": self.feed.dropped(),
        })
    }

    /// `/api/summary`: summary.json once the run has ended; before, the figures so far in
    /// its shape (`link.stats`, `link.cycles`, `watchdog`, `timing`, `monitor`), with
    /// `"running": true`.
    pub fn summary_json(&self) -> Value {
        if let Some(s) = &self.final_summary {
            return s.clone();
        }
        let i = &self.info;
        let l = self.live.as_ref();
        let steps = l.map_or(0, |l| l.counts.law_steps);
        json!({
            "running": true,
            "scenario": i.scenario,
            "law": i.law,
            "attack": i.attack,
            "rate_hz": i.rate_hz,
            "duration_s": i.duration_s,
            "steps": steps,
            "covered_s": steps as f64 / i.rate_hz,
            "link": l.map(|l| json!({ "stats": l.link, "cycles": l.counts })),
            "watchdog": {
                "transitions": self.transitions,
                "counts": l.map(|l| l.watchdog),
            },
            "timing": {
                "wake_p50_us": self.wake.quantile_us(0.5),
                "wake_p99_us": self.wake.quantile_us(0.99),
                "wake_p999_us": self.wake.quantile_us(0.999),
                "wake_max_us": self.wake.max_ns as f64 / 1000.0,
                "overruns": l.map_or(0, |l| l.overruns),
                "cycles": self.wake.hist.len(),
            },
            "monitor": self.feed.report(),
        })
    }
}

/// A finite value, or JSON null (the page leaves a gap).
fn finite(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}
