//! `--monitor` through the real binary (`docs/monitoring.md`): `/metrics` scraped during a
//! lockstep `resync sil` and parsed with a Prometheus text-format parser (`prometheus-parse`),
//! its values at the end equal to summary.json; the live page loaded in headless Chromium,
//! its curves drawn (an assertion on the page's own counts, and a screenshot); a scraper and a
//! page that never read do not hold the run up; an address in use is refused before the run.
//!
//! "During the run" needs no timing assumption: the runs use `--monitor-hold`, so the final
//! figures stay served (`resync_run_finished` 1) until the test sends SIGTERM; the test
//! scrapes until it sees them. Every wait is on an event, with a generous timeout.

use prometheus_parse::{Scrape, Value as PValue};
use resync_tests::run::summary_json;
use serde_json::Value;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// How long any one wait may take before the test fails (a loaded 2-core machine is slow;
/// nothing here relies on being fast).
const PATIENCE: Duration = Duration::from_secs(300);

/// A `resync sil --mode lockstep --monitor 127.0.0.1:0 --monitor-hold` run of `duration` s
/// into `out`, and the address it serves (read from its stderr).
struct Monitored {
    child: Child,
    addr: SocketAddr,
}

impl Monitored {
    fn start(out: &Path, duration: &str, extra: &[&str]) -> Monitored {
        let mut child = Command::new(env!("CARGO_BIN_EXE_resync"))
            .args([
                "sil",
                "--mode",
                "lockstep",
                "--no-plots",
                "--duration",
                duration,
            ])
            .args(["--monitor", "127.0.0.1:0", "--monitor-hold", "--out"])
            .arg(out)
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
        let addr = loop {
            let line = lines
                .next()
                .expect("resync ended before printing the monitor's address")
                .unwrap();
            if let Some(rest) = line.strip_prefix("monitor: http://") {
                break rest.split('/').next().unwrap().parse().unwrap();
            }
        };
        // Keep draining stderr so the process never blocks on a full pipe.
        std::thread::spawn(move || lines.for_each(drop));
        Monitored { child, addr }
    }

    /// SIGTERM (the run has ended: the process stops holding) and its exit code.
    fn stop(mut self) -> Option<i32> {
        let kill = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(kill.success());
        let t0 = Instant::now();
        loop {
            if let Some(st) = self.child.try_wait().unwrap() {
                return st.code();
            }
            if t0.elapsed() > PATIENCE {
                let _ = self.child.kill();
                panic!("resync did not exit on SIGTERM");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// A GET over HTTP/1.1: the status code and the body.
fn get(addr: SocketAddr, path: &str) -> (u16, String) {
    let mut s = TcpStream::connect(addr).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    let (head, body) = text.split_once("\r\n\r\n").expect("an HTTP response");
    let code = head.split(' ').nth(1).unwrap().parse().unwrap();
    (code, body.to_owned())
}

fn scrape(addr: SocketAddr) -> Scrape {
    let (code, body) = get(addr, "/metrics");
    assert_eq!(code, 200);
    Scrape::parse(body.lines().map(|l| Ok(l.to_owned()))).expect("/metrics parses")
}

fn value(s: &Scrape, name: &str, labels: &[(&str, &str)]) -> f64 {
    let x = s
        .samples
        .iter()
        .find(|x| x.metric == name && labels.iter().all(|(k, v)| x.labels.get(k) == Some(*v)))
        .unwrap_or_else(|| panic!("no sample {name} {labels:?}"));
    match &x.value {
        PValue::Counter(v) | PValue::Gauge(v) | PValue::Untyped(v) => *v,
        v => panic!("{name}: {v:?}"),
    }
}

fn quantile(s: &Scrape, name: &str, q: f64) -> f64 {
    let x = s.samples.iter().find(|x| x.metric == name).unwrap();
    match &x.value {
        PValue::Summary(qs) => qs.iter().find(|c| c.quantile == q).unwrap().count,
        v => panic!("{name}: not a summary: {v:?}"),
    }
}

/// Scrapes until the run's end is served; returns every scrape taken, the last final.
fn scrape_to_the_end(addr: SocketAddr) -> Vec<Scrape> {
    let t0 = Instant::now();
    let mut all = Vec::new();
    loop {
        let s = scrape(addr);
        let done = value(&s, "resync_run_finished", &[]) == 1.0;
        all.push(s);
        if done {
            return all;
        }
        assert!(t0.elapsed() < PATIENCE, "the run did not end");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn u(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn metrics_scraped_during_a_lockstep_run_equal_its_summary_at_the_end() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let run = Monitored::start(&out, "3", &[]);
    let addr = run.addr;
    let scrapes = scrape_to_the_end(run.addr);
    let (code, live_summary) = get(run.addr, "/api/summary");
    assert_eq!(code, 200);
    let (code, page) = get(run.addr, "/");
    assert_eq!(code, 200);
    assert!(page.contains("EventSource(\"/api/events\")"));
    assert_eq!(run.stop(), Some(0), "the run's own exit code after SIGTERM");

    // Every scrape during the run is consistent: counters never go back, never past the end.
    let total = value(&scrapes[0], "resync_run_steps", &[]);
    assert_eq!(total, 3000.0);
    let mut last = 0.0;
    for s in &scrapes {
        let steps = value(s, "resync_law_steps_total", &[]);
        assert!(steps >= last && steps <= total, "{steps} after {last}");
        last = steps;
    }
    let during = scrapes
        .iter()
        .filter(|s| value(s, "resync_run_finished", &[]) == 0.0)
        .count();
    eprintln!("{} scrapes, {during} before the end", scrapes.len());

    let m = scrapes.last().unwrap();
    let s = summary_json(&out);
    assert_eq!(
        serde_json::from_str::<Value>(&live_summary).unwrap(),
        s,
        "/api/summary serves summary.json once the run has ended"
    );
    let mon = &s["monitor"];
    assert_eq!(mon["address"].as_str().unwrap(), addr.to_string());
    assert_eq!(
        u(&mon["dropped"]),
        value(m, "resync_monitor_dropped_total", &[])
    );
    assert_eq!(
        u(&mon["dropped"]),
        0.0,
        "nothing dropped: every sample reached the monitor"
    );

    assert_eq!(value(m, "resync_law_steps_total", &[]), u(&s["steps"]));
    let cycles = &s["link"]["cycles"];
    assert_eq!(
        value(m, "resync_law_steps_total", &[]),
        u(&cycles["law_steps"])
    );
    assert_eq!(value(m, "resync_cycles_total", &[]), u(&cycles["cycles"]));
    assert_eq!(
        value(m, "resync_frames_accepted_total", &[]),
        u(&cycles["frames_ok"])
    );
    let link = &s["link"]["stats"];
    for (name, key) in [
        ("resync_link_datagrams_total", &link["datagrams"]),
        ("resync_link_received_total", &link["received_ok"]),
        ("resync_link_sent_total", &link["sent"]),
        ("resync_link_foreign_total", &link["foreign"]),
        ("resync_link_lost_total", &link["seq"]["lost"]),
        ("resync_link_duplicated_total", &link["seq"]["duplicated"]),
        ("resync_link_reordered_total", &link["seq"]["reordered"]),
        ("resync_link_rtt_seconds_count", &link["rtt"]["samples"]),
    ] {
        assert_eq!(value(m, name, &[]), u(key), "{name}");
    }
    for (reason, n) in link["malformed"].as_object().unwrap() {
        assert_eq!(
            value(m, "resync_link_malformed_total", &[("reason", reason)]),
            u(n),
            "malformed {reason}"
        );
    }
    let ns = |v: &Value| u(v) / 1e9;
    assert_eq!(
        value(m, "resync_link_rtt_seconds_sum", &[]),
        ns(&link["rtt"]["sum_ns"])
    );
    assert_eq!(
        value(m, "resync_link_rtt_max_seconds", &[]),
        ns(&link["rtt"]["max_ns"])
    );
    let t = &s["timing"];
    assert_eq!(value(m, "resync_overruns_total", &[]), u(&t["overruns"]));
    assert_eq!(
        value(m, "resync_wakeup_latency_seconds_count", &[]),
        u(&t["cycles"])
    );
    for (q, key) in [
        (0.5, "wake_p50_us"),
        (0.99, "wake_p99_us"),
        (0.999, "wake_p999_us"),
    ] {
        let got = quantile(m, "resync_wakeup_latency_seconds", q);
        assert!((got - u(&t[key]) / 1e6).abs() < 1e-12, "{key}: {got}");
    }
    // Watchdog: the transitions by the state entered, and the state the run ended in.
    let trans = s["watchdog"]["transitions"].as_array().unwrap();
    assert!(!trans.is_empty(), "a run starts with starting → normal");
    for to in [
        "normal",
        "holding",
        "fail_safe",
        "degraded",
        "beyond_authority",
    ] {
        let n = trans.iter().filter(|x| x["to"] == to).count() as f64;
        assert_eq!(
            value(m, "resync_watchdog_transitions_total", &[("to", to)]),
            n,
            "to {to}"
        );
    }
    let last_link = trans.iter().rev().find(|x| {
        ["starting", "normal", "holding", "fail_safe"].contains(&x["to"].as_str().unwrap())
    });
    let state = last_link.map_or("starting", |x| x["to"].as_str().unwrap());
    assert_eq!(
        value(
            m,
            "resync_watchdog_state",
            &[("group", "link"), ("state", state)]
        ),
        1.0
    );
    // Per DG: the values of the run's last CSV row.
    let csv = std::fs::read_to_string(out.join("timeseries.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let row: Vec<f64> = csv
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    let col = |name: &str| row[header.iter().position(|h| *h == name).unwrap()];
    assert_eq!(value(m, "resync_law_time_seconds", &[]), col("t"));
    for dg in ["dg1", "dg2", "dg3", "dg4"] {
        for (metric, c) in [
            ("resync_dg_frequency_hertz", "f_hz"),
            ("resync_dg_vod_volts", "vod"),
            ("resync_dg_active_power_watts", "p"),
            ("resync_dg_reactive_power_vars", "q"),
            ("resync_dg_omega_n_radians_per_second", "omega_n"),
            ("resync_dg_v_n_volts", "v_n"),
            ("resync_dg_u_f_radians_per_second_squared", "u_f"),
            ("resync_dg_u_v_volts_per_second", "u_v"),
            ("resync_dg_phi_f", "phi_f"),
            ("resync_dg_phi_v", "phi_v"),
        ] {
            let want = col(&format!("{dg}_{c}"));
            let got = value(m, metric, &[("dg", dg)]);
            assert!(
                (got - want).abs() <= 1e-9 * want.abs().max(1.0),
                "{metric}{{dg={dg}}}: {got} vs {want}"
            );
        }
    }
}

/// The browser: `RESYNC_CHROMIUM`, else `chromium` (Debian) or `chromium-browser` on PATH.
fn chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("RESYNC_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .flat_map(|d| ["chromium", "chromium-browser"].map(|n| d.join(n)))
        .find(|p| p.is_file())
}

/// Headless Chromium as root: no sandbox, no GPU, nothing fetched from the network, a fresh
/// profile.
fn headless(browser: &Path, profile: &Path) -> Command {
    let mut c = Command::new(browser);
    c.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--disable-quic",
        "--hide-scrollbars",
        "--window-size=1280,1000",
    ])
    .arg(format!("--user-data-dir={}", profile.display()))
    .stdin(Stdio::null());
    c
}

/// An attribute's value in the first element of `html` with `id="{id}"`.
fn attr(html: &str, id: &str, name: &str) -> String {
    let at = html
        .find(&format!("id=\"{id}\""))
        .unwrap_or_else(|| panic!("no #{id} in the page"));
    let tag_start = html[..at].rfind('<').unwrap();
    let tag = &html[tag_start..tag_start + html[tag_start..].find('>').unwrap()];
    let key = format!("{name}=\"");
    let v = &tag[tag
        .find(&key)
        .unwrap_or_else(|| panic!("no {name} on #{id}: {tag}"))
        + key.len()..];
    v[..v.find('"').unwrap()].to_owned()
}

#[test]
fn the_live_page_draws_the_curves_in_headless_chromium() {
    let Some(browser) = chromium() else {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "no chromium under CI: .ci/run installs Debian's `chromium`"
        );
        eprintln!("skipped: no chromium binary (RESYNC_CHROMIUM, chromium or chromium-browser)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    // The paper's run up to 10 s: Table 1's attacks start at 5 s, φ rises to meet them.
    let run = Monitored::start(&out, "10", &[]);
    // The page is loaded while the run goes: it gets the points so far, then each new one,
    // until the run's end closes its stream; --dump-dom then prints what it wrote.
    let url = format!("http://{}/", run.addr);
    let dom = headless(&browser, &dir.path().join("profile-1"))
        .args(["--virtual-time-budget=5000", "--dump-dom"])
        .arg(&url)
        .stderr(Stdio::null())
        .output()
        .unwrap();
    assert!(dom.status.success(), "chromium: {:?}", dom.status);
    let html = String::from_utf8_lossy(&dom.stdout).into_owned();
    let finals = scrape_to_the_end(run.addr);
    let m = finals.last().unwrap();
    let points = value(m, "resync_monitor_points_total", &[]) as usize;
    // A point every duration/2000 of law time, and the last step.
    assert!(points > 1000 && points <= 2002, "{points} points");
    assert_eq!(
        attr(&html, "status", "data-finished"),
        "true",
        "the page saw the end"
    );
    let steps = summary_json(&out)["steps"].as_u64().unwrap();
    assert_eq!(attr(&html, "status", "data-law-steps"), steps.to_string());
    assert_eq!(attr(&html, "status", "data-points"), points.to_string());
    for panel in ["f", "vod", "mpp", "phi"] {
        let drawn: Vec<usize> = attr(&html, panel, "data-drawn")
            .split(',')
            .map(|n| n.parse().unwrap())
            .collect();
        assert_eq!(
            drawn,
            vec![points; 4],
            "{panel}: every point of every DG drawn"
        );
    }

    // The screenshot, of the page loaded after the end (the whole run at once).
    let png = Path::new(env!("CARGO_TARGET_TMPDIR")).join("monitor-live.png");
    let _ = std::fs::remove_file(&png);
    let shot = headless(&browser, &dir.path().join("profile-2"))
        .args(["--virtual-time-budget=5000"])
        .arg(format!("--screenshot={}", png.display()))
        .arg(&url)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(shot.success());
    let bytes = std::fs::read(&png).expect("the screenshot");
    assert!(bytes.starts_with(b"\x89PNG"), "a PNG");
    if std::env::var_os("RESYNC_WRITE_FIGURES").is_some() {
        let doc = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/figures/monitor-live.png");
        std::fs::copy(&png, doc).unwrap();
    }
    assert_eq!(run.stop(), Some(0));
}

#[test]
fn a_scraper_and_a_page_that_never_read_do_not_hold_the_run_up() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let run = Monitored::start(&out, "3", &[]);
    // Ask, then never read: the server's writes to these stall, the run must not.
    let mut stalled = Vec::new();
    for path in ["/api/events", "/metrics", "/api/events", "/"] {
        let mut s = TcpStream::connect(run.addr).unwrap();
        write!(s, "GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
        stalled.push(s);
    }
    let m = scrape_to_the_end(run.addr);
    let m = m.last().unwrap();
    let s = summary_json(&out);
    assert_eq!(s["steps"].as_u64(), Some(3000));
    let rows = std::fs::read_to_string(out.join("timeseries.csv"))
        .unwrap()
        .lines()
        .count();
    assert_eq!(rows, 3001, "every step in the CSV");
    assert_eq!(value(m, "resync_law_steps_total", &[]), 3000.0);
    assert_eq!(run.stop(), Some(0));
    drop(stalled);
}

#[test]
fn an_address_in_use_is_refused_before_the_run_with_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let o = Command::new(env!("CARGO_BIN_EXE_resync"))
        .args([
            "sil",
            "--mode",
            "lockstep",
            "--duration",
            "1",
            "--monitor",
            &addr,
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&addr) && err.to_lowercase().contains("in use"),
        "{err}"
    );
    assert!(
        !out.join("timeseries.csv").exists(),
        "refused before the run"
    );
    // A malformed address is a usage error (2).
    let o = Command::new(env!("CARGO_BIN_EXE_resync"))
        .args(["sil", "--monitor", "nowhere"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
}
