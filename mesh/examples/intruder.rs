//! A test helper, not a tool: an intruder on the agents' Zenoh mesh, for the intruder tests
//! of `cli/tests/security.rs` (`docs/distributed.md`, "Security"). It speaks Zenoh as the
//! agents do but with whatever credentials it is given, for a bounded time, and prints one
//! JSON line of what it did.
//!
//! ```text
//! intruder forge --connect EP… [--ca PEM] [--cert PEM --key PEM] --put KEY… --from N --seconds S
//!     puts forged states (from = N, ω_n 400 rad/s, V_n 500 V, k counting up from 0 every ms)
//!     on every KEY, through links to every EP (tls/… or tcp/…); without --cert no client
//!     certificate is offered. Reports, per KEY, the puts made while some subscriber
//!     matched (one had been declared to it: the access control lets that through or not)
//! intruder replay --ca PEM --capture EP --capture-cert PEM --capture-key PEM
//!                 --inject EP… --inject-cert PEM --inject-key PEM --put KEY --lag N --seconds S
//!     subscribes to KEY through EP with the capture credentials, and for every message
//!     captured re-publishes the one captured N messages before it, unchanged, on KEY
//!     through links to the inject endpoints with the inject credentials
//! ```
//!
//! It stops after S seconds or when its standard input closes, whichever comes first. It
//! prints `active` on a line of its own, once, as soon as it is doing what it came for (the
//! test holds the run until then): `forge`, when every endpoint has refused its link at
//! least once (no certificate, another CA's), or when it is a peer of every endpoint and a
//! put of it had a subscriber (a lab certificate); `replay`, when its capture side has a peer and its inject side
//! is a peer of every inject endpoint with a subscriber for its puts. Then, at its end, the
//! report: one JSON line.

use controller::neighbour::StateMsg;
use std::collections::{BTreeMap, VecDeque};
use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;
use zenoh::Wait;

/// Command-line options: `--name value` pairs, a name given more than once collects values.
struct Opts(Vec<(String, String)>);

impl Opts {
    fn parse(args: impl Iterator<Item = String>) -> Opts {
        let mut v = Vec::new();
        let mut name = None;
        for a in args {
            match (a.strip_prefix("--"), name.take()) {
                (Some(n), None) => name = Some(n.to_owned()),
                (None, Some(n)) => v.push((n, a)),
                _ => panic!("intruder: unexpected argument {a:?}"),
            }
        }
        Opts(v)
    }
    fn all(&self, name: &str) -> Vec<&str> {
        self.0
            .iter()
            .filter(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
            .collect()
    }
    fn one(&self, name: &str) -> Option<&str> {
        self.all(name).first().copied()
    }
    fn need(&self, name: &str) -> &str {
        self.one(name)
            .unwrap_or_else(|| panic!("intruder: --{name} is required"))
    }
}

/// A peer session linked to `endpoints`, trusting `ca`, presenting `cert`/`key` if given.
fn session(endpoints: &[&str], ca: Option<&str>, id: Option<(&str, &str)>) -> zenoh::Session {
    let q = |s: &str| format!("\"{s}\"");
    let eps: Vec<String> = endpoints.iter().map(|e| q(e)).collect();
    let mut set = vec![
        ("mode", q("peer")),
        ("connect/endpoints", format!("[{}]", eps.join(","))),
        (
            "connect/retry",
            "{\"period_init_ms\": 100, \"period_max_ms\": 500}".into(),
        ),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
        ("transport/link/tls/verify_name_on_connect", "false".into()),
        ("transport/link/tls/enable_mtls", id.is_some().to_string()),
    ];
    if let Some(ca) = ca {
        set.push(("transport/link/tls/root_ca_certificate", q(ca)));
    }
    if let Some((cert, key)) = id {
        set.push(("transport/link/tls/connect_certificate", q(cert)));
        set.push(("transport/link/tls/connect_private_key", q(key)));
    }
    let mut c = zenoh::Config::default();
    for (k, v) in set {
        c.insert_json5(k, &v)
            .unwrap_or_else(|e| panic!("intruder: {k} = {v}: {e}"));
    }
    zenoh::open(c).wait().expect("intruder: session")
}

/// Set when standard input closes.
static STOP: AtomicBool = AtomicBool::new(false);

fn running(until: Instant) -> bool {
    Instant::now() < until && !STOP.load(Ordering::Relaxed)
}

fn peers(s: &zenoh::Session) -> usize {
    s.info().peers_zid().wait().count()
}

/// Prints `active` once (module doc).
fn active(done: &mut bool) {
    if !*done {
        *done = true;
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "active");
        let _ = out.flush();
    }
}

/// Links refused to this process, per endpoint: Zenoh's connector logs each failed attempt
/// ("Unable to connect to [configured peer] EP! …", DEBUG or WARN, `zenoh::net::runtime`),
/// and nothing else tells a session its link was refused.
static REFUSED: Mutex<BTreeMap<String, u64>> = Mutex::new(BTreeMap::new());

/// The `tracing` subscriber that counts [`REFUSED`] for the endpoints given.
struct Refusals(Vec<String>);

struct Message(String);

impl tracing::field::Visit for Message {
    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }
}

fn counted(m: &tracing::Metadata<'_>) -> bool {
    m.is_event() && m.target().starts_with("zenoh::net::runtime")
}

impl tracing::Subscriber for Refusals {
    fn register_callsite(
        &self,
        m: &'static tracing::Metadata<'static>,
    ) -> tracing::subscriber::Interest {
        if counted(m) {
            tracing::subscriber::Interest::always()
        } else {
            tracing::subscriber::Interest::never()
        }
    }
    fn enabled(&self, m: &tracing::Metadata<'_>) -> bool {
        counted(m)
    }
    fn new_span(&self, _: &tracing::span::Attributes<'_>) -> tracing::span::Id {
        tracing::span::Id::from_u64(1)
    }
    fn record(&self, _: &tracing::span::Id, _: &tracing::span::Record<'_>) {}
    fn record_follows_from(&self, _: &tracing::span::Id, _: &tracing::span::Id) {}
    fn event(&self, e: &tracing::Event<'_>) {
        let mut m = Message(String::new());
        e.record(&mut m);
        let Some(rest) = m.0.split_once("Unable to connect to ").map(|(_, r)| r) else {
            return;
        };
        let rest = rest.strip_prefix("configured peer ").unwrap_or(rest);
        if let Some(ep) = self.0.iter().find(|ep| rest.starts_with(&format!("{ep}!"))) {
            let mut r = REFUSED.lock().unwrap_or_else(|e| e.into_inner());
            *r.entry(ep.clone()).or_insert(0) += 1;
        }
    }
    fn enter(&self, _: &tracing::span::Id) {}
    fn exit(&self, _: &tracing::span::Id) {}
}

/// Every endpoint of `eps` has refused a link at least once.
fn all_refused(eps: &[&str]) -> bool {
    let r = REFUSED.lock().unwrap_or_else(|e| e.into_inner());
    eps.iter().all(|ep| r.get(*ep).is_some_and(|&n| n > 0))
}

fn refused_json() -> String {
    let r = REFUSED.lock().unwrap_or_else(|e| e.into_inner());
    let v: Vec<String> = r.iter().map(|(ep, n)| format!("\"{ep}\": {n}")).collect();
    format!("{{{}}}", v.join(", "))
}

fn forge(o: &Opts, until: Instant) -> String {
    let from: u16 = o.need("from").parse().expect("--from N");
    let id = o.one("cert").map(|c| (c, o.need("key")));
    let s = session(&o.all("connect"), o.one("ca"), id);
    let pubs: Vec<_> = o
        .all("put")
        .into_iter()
        .map(|k| {
            s.declare_publisher(k.to_owned())
                .congestion_control(CongestionControl::Drop)
                .wait()
                .expect("intruder: publisher")
        })
        .collect();
    let (mut puts, mut most_peers) = (0u64, 0);
    let mut matched = vec![0u64; pubs.len()];
    let mut k = 0u64;
    let connect = o.all("connect");
    let mut done = false;
    while running(until) {
        let m = StateMsg {
            from,
            k,
            t_s: k as f64 * 1e-3,
            omega_n: 400.0,
            v_n: 500.0,
        };
        for (p, n) in pubs.iter().zip(matched.iter_mut()) {
            if p.matching_status().wait().is_ok_and(|m| m.matching()) {
                *n += 1;
            }
            if p.put(m.encode()).wait().is_ok() {
                puts += 1;
            }
        }
        most_peers = most_peers.max(peers(&s));
        // Refused everywhere (no certificate, another CA's), or a peer everywhere with a
        // subscriber for a put (a lab certificate).
        if all_refused(&connect) || (most_peers >= connect.len() && matched.iter().any(|&n| n > 0))
        {
            active(&mut done);
        }
        k += 1;
        std::thread::sleep(Duration::from_millis(1));
    }
    let matched: Vec<String> = pubs
        .iter()
        .zip(&matched)
        .map(|(p, n)| format!("\"{}\": {n}", p.key_expr()))
        .collect();
    let _ = s.close().wait();
    format!(
        "{{\"mode\": \"forge\", \"puts\": {puts}, \"most_peers\": {most_peers}, \"puts_matched\": {{{}}}, \"refused\": {}}}",
        matched.join(", "),
        refused_json()
    )
}

fn replay(o: &Opts, until: Instant) -> String {
    let key = o.need("put").to_owned();
    let lag: usize = o.need("lag").parse().expect("--lag N");
    let ca = Some(o.need("ca"));
    let capture = session(
        &[o.need("capture")],
        ca,
        Some((o.need("capture-cert"), o.need("capture-key"))),
    );
    let inject = session(
        &o.all("inject"),
        ca,
        Some((o.need("inject-cert"), o.need("inject-key"))),
    );
    let sub = capture
        .declare_subscriber(key.clone())
        .wait()
        .expect("intruder: subscriber");
    let publisher = inject
        .declare_publisher(key)
        .congestion_control(CongestionControl::Drop)
        .wait()
        .expect("intruder: publisher");
    let mut kept: VecDeque<Vec<u8>> = VecDeque::new();
    let (mut captured, mut replayed) = (0u64, 0u64);
    let injects = o.all("inject").len();
    let mut done = false;
    while running(until) {
        if !done
            && peers(&capture) > 0
            && peers(&inject) >= injects
            && publisher
                .matching_status()
                .wait()
                .is_ok_and(|m| m.matching())
        {
            active(&mut done);
        }
        let Ok(Some(s)) = sub.recv_timeout(Duration::from_millis(50)) else {
            continue;
        };
        captured += 1;
        kept.push_back(s.payload().to_bytes().into_owned());
        if kept.len() > lag {
            let old = kept.pop_front().expect("a captured message");
            if publisher.put(old).wait().is_ok() {
                replayed += 1;
            }
        }
    }
    let _ = (capture.close().wait(), inject.close().wait());
    format!("{{\"mode\": \"replay\", \"captured\": {captured}, \"replayed\": {replayed}}}")
}

fn main() {
    // One Zenoh worker thread, as the agents (Zenoh 1.10.2's TLS link is not safe on two).
    resync_mesh::runtime::limit_threads();
    let mut args = std::env::args().skip(1);
    let mode = args.next().expect("intruder: forge or replay");
    let o = Opts::parse(args);
    let eps = ["connect", "capture", "inject"]
        .iter()
        .flat_map(|n| o.all(n))
        .map(str::to_owned)
        .collect();
    tracing::subscriber::set_global_default(Refusals(eps)).expect("intruder: tracing");
    let secs: f64 = o.need("seconds").parse().expect("--seconds S");
    let until = Instant::now() + Duration::from_secs_f64(secs);
    std::thread::spawn(|| {
        let _ = std::io::stdin().read_to_end(&mut Vec::new());
        STOP.store(true, Ordering::Relaxed);
    });
    let report = match mode.as_str() {
        "forge" => forge(&o, until),
        "replay" => replay(&o, until),
        m => panic!("intruder: unknown mode {m:?}"),
    };
    println!("{report}");
}
