//! The monitor's pieces without a run: the address option, `/metrics` parsed by a Prometheus
//! text-format parser, the feed's decimation and its drops when the monitor thread is
//! stalled, and the Grafana dashboard of `docs/`.

use super::feed::{FeedCounters, Item};
use super::state::{Point, RunInfo, State};
use super::*;
use controller::live::{LiveCounters, LIVE_BATCH};
use controller::time::Nanos;
use controller::watchdog::{Reason, State as WdState, Transition};
use std::collections::BTreeSet;

fn info(n: usize) -> RunInfo {
    RunInfo {
        scenario: "paper".into(),
        law: "resilient".into(),
        attack: "table1".into(),
        rate_hz: 1000.0,
        duration_s: 2.0,
        steps: 2000,
        n,
        first_dg: 0,
        m_p: vec![1e-4; n],
        point_every_s: 0.01,
    }
}

fn step(t: f64, n: usize) -> controller::telemetry::StepRow {
    let mut r = controller::telemetry::StepRow::new(t, n);
    for (i, d) in r.dg[..n].iter_mut().enumerate() {
        d.plant.omega = 2.0 * std::f64::consts::PI * 50.0;
        d.plant.v_od = 340.0 + i as f64;
        d.plant.p = 1000.0 * (i + 1) as f64;
        d.law.phi_f = 0.5;
    }
    r
}

fn live(law_steps: u64, wake: &[u32], last: bool) -> LiveCounters {
    let mut wake_ns = [0u32; LIVE_BATCH];
    wake_ns[..wake.len()].copy_from_slice(wake);
    let mut l = LiveCounters {
        counts: Default::default(),
        link: Default::default(),
        watchdog: Default::default(),
        overruns: 2,
        wake_ns,
        wake_len: wake.len() as u8,
        rtt_ns: [0; LIVE_BATCH],
        rtt_len: 0,
        last,
    };
    l.counts.law_steps = law_steps;
    l.link.received_ok = law_steps;
    l.link.seq.lost = 3;
    l.link.malformed.truncated = 1;
    l
}

fn parse(text: &str) -> prometheus_parse::Scrape {
    prometheus_parse::Scrape::parse(text.lines().map(|l| Ok(l.to_owned()))).expect("parses")
}

/// The value of `name` with the labels `labels` in `scrape`.
fn value(s: &prometheus_parse::Scrape, name: &str, labels: &[(&str, &str)]) -> f64 {
    let sample = s
        .samples
        .iter()
        .find(|x| x.metric == name && labels.iter().all(|(k, v)| x.labels.get(k) == Some(*v)))
        .unwrap_or_else(|| panic!("no sample {name} {labels:?}"));
    match &sample.value {
        prometheus_parse::Value::Counter(v)
        | prometheus_parse::Value::Gauge(v)
        | prometheus_parse::Value::Untyped(v) => *v,
        other => panic!("{name}: not a single value: {other:?}"),
    }
}

fn state(n: usize) -> State {
    let counters = Arc::new(FeedCounters::new("127.0.0.1:9".parse().unwrap(), 8));
    State::new(info(n), counters)
}

fn rendered(st: &State) -> String {
    let mut out = String::new();
    metrics::render(st, &mut out);
    out
}

#[test]
fn a_port_alone_is_loopback_and_an_address_is_used_as_given() {
    assert_eq!(
        parse_addr("9100").unwrap(),
        "127.0.0.1:9100".parse().unwrap()
    );
    assert_eq!(
        parse_addr("0.0.0.0:9100").unwrap(),
        "0.0.0.0:9100".parse().unwrap()
    );
    assert_eq!(parse_addr("[::1]:80").unwrap(), "[::1]:80".parse().unwrap());
    let e = parse_addr("localhost").unwrap_err();
    assert!(e.contains("neither a port"), "{e}");
}

#[test]
fn metrics_parse_with_help_and_type_and_carry_the_state() {
    let mut st = state(4);
    st.apply(Item::Point(Point::of(&step(0.5, 4))));
    st.apply(Item::Transition(Transition {
        t: Nanos(10),
        from: WdState::Starting,
        to: WdState::Normal,
        reason: Reason::FirstFrame,
    }));
    st.apply(Item::Live(live(500, &[1_000, 2_000, 3_000], false)));
    let text = rendered(&st);
    let s = parse(&text);
    // Every family has its HELP and its TYPE, and every name is resync_….
    for x in &s.samples {
        assert!(x.metric.starts_with("resync_"), "{}", x.metric);
        let family = x.metric.trim_end_matches("_sum").trim_end_matches("_count");
        assert!(s.docs.contains_key(family), "no HELP for {}", x.metric);
        assert!(
            text.contains(&format!("# TYPE {family} ")),
            "no TYPE for {}",
            x.metric
        );
    }
    assert_eq!(value(&s, "resync_law_steps_total", &[]), 500.0);
    assert_eq!(value(&s, "resync_link_received_total", &[]), 500.0);
    assert_eq!(value(&s, "resync_link_lost_total", &[]), 3.0);
    assert_eq!(
        value(
            &s,
            "resync_link_malformed_total",
            &[("reason", "truncated")]
        ),
        1.0
    );
    assert_eq!(value(&s, "resync_overruns_total", &[]), 2.0);
    assert_eq!(value(&s, "resync_run_finished", &[]), 0.0);
    let on = |g, st| value(&s, "resync_watchdog_state", &[("group", g), ("state", st)]);
    assert_eq!((on("link", "normal"), on("link", "starting")), (1.0, 0.0));
    assert_eq!(on("timing", "on_time"), 1.0);
    assert_eq!(
        value(&s, "resync_watchdog_transitions_total", &[("to", "normal")]),
        1.0
    );
    assert_eq!(
        value(&s, "resync_dg_vod_volts", &[("dg", "dg3")]),
        342.0,
        "per-DG gauges labelled dg1…"
    );
    assert_eq!(
        value(&s, "resync_dg_frequency_hertz", &[("dg", "dg1")]),
        50.0
    );
    assert_eq!(
        value(&s, "resync_dg_mp_p_radians_per_second", &[("dg", "dg2")]),
        1e-4 * 2000.0
    );
    // The wake-up summary: quantiles of the samples, their count.
    let wake = s
        .samples
        .iter()
        .find(|x| x.metric == "resync_wakeup_latency_seconds")
        .expect("the wake-up summary");
    match &wake.value {
        prometheus_parse::Value::Summary(q) => {
            let p50 = q.iter().find(|c| c.quantile == 0.5).unwrap().count;
            assert!((p50 - 2e-6).abs() < 2e-8, "p50 {p50}");
        }
        v => panic!("not a summary: {v:?}"),
    }
    assert_eq!(value(&s, "resync_wakeup_latency_seconds_count", &[]), 3.0);
}

#[test]
fn the_feed_decimates_steps_and_forwards_the_last_with_the_last_counters() {
    let (tx, rx) = crossbeam_channel::bounded(1000);
    let counters = Arc::new(FeedCounters::new("127.0.0.1:9".parse().unwrap(), 1000));
    let mut feed = MonitorFeed::new(tx, counters.clone(), &info(2));
    // 1 kHz for 0.1 s, a point every 10 ms: 10 points, then the held last one.
    for k in 0..100 {
        feed.step(&step(k as f64 * 1e-3, 2));
    }
    feed.live(live(100, &[], true));
    drop(feed);
    let items: Vec<Item> = rx.iter().collect();
    let points: Vec<f64> = items
        .iter()
        .filter_map(|i| match i {
            Item::Point(p) => Some(p.t),
            _ => None,
        })
        .collect();
    assert_eq!(points.len(), 11, "{points:?}");
    assert_eq!(points[1], 0.01);
    assert_eq!(*points.last().unwrap(), 0.099, "the run's last step");
    assert!(matches!(items.last(), Some(Item::Live(l)) if l.last));
    assert_eq!((counters.forwarded(), counters.dropped()), (12, 0));
}

#[test]
fn a_stalled_monitor_thread_makes_the_feed_drop_and_count_never_wait() {
    let m = Monitor::start_on("127.0.0.1:0".parse().unwrap(), info(1), 4).unwrap();
    let mut feed = m.feed();
    {
        let _stalled = m.stall();
        // The monitor thread takes at most one item and blocks on the state: the queue (4)
        // fills and the rest is dropped, while this thread goes on.
        for k in 0..100 {
            feed.step(&step(k as f64 * 0.02, 1));
        }
    }
    let c = feed.counters().clone();
    assert_eq!(c.forwarded() + c.dropped(), 100);
    assert!(c.dropped() >= 95, "dropped {}", c.dropped());
    drop(feed);
    let summary = crate::report::Summary::default();
    m.finish(&summary).unwrap();
    let st = m.stall();
    drop(st);
}

#[test]
fn an_address_in_use_is_refused_with_the_reason() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap();
    let e = Monitor::start_on(addr, info(1), 4).err().expect("refused");
    let msg = format!("{e:#}");
    assert!(msg.contains(&addr.to_string()), "{msg}");
    assert!(msg.to_lowercase().contains("in use"), "{msg}");
}

/// Every `resync_…` name in `text` (a PromQL expression, a dashboard).
fn metric_names(text: &str) -> BTreeSet<String> {
    let mut names = BTreeSet::new();
    let b = text.as_bytes();
    let mut i = 0;
    while let Some(at) = text[i..].find("resync_") {
        let start = i + at;
        let mut end = start;
        while end < b.len() && (b[end].is_ascii_alphanumeric() || b[end] == b'_') {
            end += 1;
        }
        names.insert(text[start..end].to_owned());
        i = end;
    }
    names
}

#[test]
fn the_grafana_dashboard_is_json_and_names_only_exported_metrics() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/grafana-resync.json");
    let text = std::fs::read_to_string(path).expect("docs/grafana-resync.json");
    let dash: serde_json::Value = serde_json::from_str(&text).expect("valid JSON");
    let panels = dash["panels"].as_array().expect("panels");
    assert!(!panels.is_empty());
    let mut exprs = Vec::new();
    for p in panels {
        for t in p["targets"].as_array().map(Vec::as_slice).unwrap_or(&[]) {
            exprs.push(t["expr"].as_str().expect("a target's expr").to_owned());
        }
    }
    assert!(exprs.len() >= 8, "{} queries", exprs.len());
    // What /metrics exports, for a run of 4 DGs with every family filled.
    let mut st = state(4);
    st.apply(Item::Point(Point::of(&step(0.5, 4))));
    st.apply(Item::Live(live(1, &[1], false)));
    let exported: BTreeSet<String> = parse(&rendered(&st))
        .samples
        .into_iter()
        .map(|s| s.metric)
        .collect();
    // Every name in the file: the panels' queries and the variables'.
    let used = metric_names(&text);
    assert!(exprs.iter().all(|e| !metric_names(e).is_empty()));
    for n in &used {
        assert!(
            exported.contains(n),
            "the dashboard queries {n}, which /metrics does not export"
        );
    }
}

#[test]
fn a_stalled_monitor_costs_the_runs_files_nothing_and_its_drops_are_counted() {
    let _one = resync_tests::run::one_at_a_time();
    let s = crate::scenario::Scenario::paper()
        .with(&crate::scenario::Overrides {
            duration_s: Some(1.0),
            ..Default::default()
        })
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let m = Monitor::start_on("127.0.0.1:0".parse().unwrap(), RunInfo::of(&s, 0, 4), 8).unwrap();
    let stalled = m.stall();
    let r = crate::cmd::hil::run_sil_inner(
        &s,
        crate::cmd::hil::SilMode::Lockstep,
        dir.path(),
        false,
        None,
        plant_model::actuation::ActuationFaults::default(),
        None,
        Some(m.feed()),
    )
    .unwrap();
    drop(stalled);
    let csv = std::fs::read_to_string(dir.path().join("timeseries.csv")).unwrap();
    assert_eq!(
        csv.lines().count(),
        1001,
        "every one of the 1000 steps in the CSV"
    );
    assert_eq!(r.summary.steps, 1000);
    let on_disk = resync_tests::run::summary_json(dir.path());
    let mon = &on_disk["monitor"];
    // 1000 points (one per step at this length) and the counters, into a queue of 8 that
    // nobody empties: all but 8 (and the one the monitor thread holds) dropped, and counted.
    let (fwd, dropped) = (
        mon["forwarded"].as_u64().unwrap(),
        mon["dropped"].as_u64().unwrap(),
    );
    assert!(fwd <= 9, "forwarded {fwd}");
    assert!(fwd + dropped > 1000, "forwarded {fwd} + dropped {dropped}");
    m.finish(&r.summary).unwrap();
}
