//! Meshes on 127.0.0.1 with mutual TLS and the access control (`security`), against the
//! intruder (`examples/intruder.rs`): who gets in, what reaches the RT side, and what Zenoh's
//! refusals the mesh counted. Every wait is on an event, with a generous limit; nothing here
//! asserts on time.

use controller::neighbour::{exchange, Exchange, Outbox, StateMsg};
use crossbeam_channel::Receiver;
use resync_mesh::certs::{self, CertSet};
use resync_mesh::observe::TlsRefusal;
use resync_mesh::{Mesh, MeshConfig};
use serde_json::Value;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const PATIENCE: Duration = Duration::from_secs(30);

fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}

fn wait_for(what: &str, mut done: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !done() {
        assert!(t0.elapsed() < PATIENCE, "waited {PATIENCE:?} for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

struct Agent {
    mesh: Mesh,
    outbox: Outbox,
    inbox: Receiver<StateMsg>,
}

/// A TLS agent of scenario `s` on `port`, connecting to `connect`'s ports.
fn agent(
    set: &CertSet,
    dg: &str,
    port: u16,
    connect: &[u16],
    subscribe: &[(&str, u16)],
    readers: &[&str],
) -> Agent {
    let cfg = MeshConfig {
        scenario: "s".into(),
        dg: dg.into(),
        listen: vec![format!("tls/127.0.0.1:{port}")],
        connect: connect
            .iter()
            .map(|p| format!("tls/127.0.0.1:{p}"))
            .collect(),
        subscribe: subscribe.iter().map(|&(d, _)| d.into()).collect(),
        expect: subscribe.iter().map(|&(d, i)| (d.into(), i)).collect(),
        tls: set.tls(dg),
        readers: readers.iter().map(|&r| r.into()).collect(),
        others: vec![],
    };
    let Exchange {
        outbox,
        outbox_rx,
        inbox_tx,
        inbox_rx,
    } = exchange();
    Agent {
        mesh: Mesh::open(&cfg, outbox_rx, inbox_tx).unwrap(),
        outbox,
        inbox: inbox_rx,
    }
}

fn msg(from: u16, k: u64) -> StateMsg {
    StateMsg {
        from,
        k,
        t_s: k as f64 * 1e-3,
        omega_n: 314.0,
        v_n: 340.0,
    }
}

/// Starts the intruder in `mode` with `args`; returns it (stdin piped: dropping it stops it).
fn intruder(args: &[String]) -> std::process::Child {
    Command::new(resync_tests::intruder_binary())
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap()
}

fn report(mut c: std::process::Child) -> Value {
    drop(c.stdin.take());
    let o = c.wait_with_output().unwrap();
    assert!(o.status.success(), "intruder: {}", o.status);
    // Its report is its last line (an `active` line may come before it).
    let out = String::from_utf8_lossy(&o.stdout);
    let last = out.lines().last().unwrap_or_default();
    serde_json::from_str(last).unwrap_or_else(|e| panic!("intruder's report: {e}: {out:?}"))
}

fn s(v: &str) -> String {
    v.to_owned()
}

/// dg2 hears dg1 and dg3. Intruders at dg2's endpoint publish "dg1" states (ω_n 400 rad/s) on
/// dg1's key: one without a certificate (TLS, and plain TCP to the same port), one with a
/// certificate for dg1 from another CA, one with the lab's valid certificate for dg3 (which
/// also puts the forged states on dg3's own key). None reaches dg2's RT side; dg1's genuine
/// messages do; and each refusal is counted where it happened.
#[test]
fn tls_and_the_access_control_admit_the_graph_and_nothing_else() {
    let dir = tempfile::tempdir().unwrap();
    let lab = certs::make(
        &dir.path().join("lab"),
        &[s("dg1"), s("dg2"), s("dg3")],
        1,
        false,
    )
    .unwrap();
    let other = certs::make(&dir.path().join("other"), &[s("dg1")], 1, false).unwrap();
    let (p1, p2) = (free_port(), free_port());
    let a = agent(&lab, "dg1", p1, &[p2], &[], &["dg2"]);
    let b = agent(&lab, "dg2", p2, &[p1], &[("dg1", 0), ("dg3", 2)], &[]);
    wait_for("dg1's publisher to match dg2's subscriber", || {
        a.mesh.matched()
    });
    let tls = format!("tls/127.0.0.1:{p2}");
    let ca = lab.ca.to_string_lossy().into_owned();
    let path = |p: &std::path::Path| p.to_string_lossy().into_owned();
    let forge = |extra: &[String], keys: &[&str]| {
        let mut v = vec![
            s("forge"),
            s("--connect"),
            tls.clone(),
            s("--ca"),
            ca.clone(),
        ];
        v.extend_from_slice(extra);
        for k in keys {
            v.extend([s("--put"), s(k)]);
        }
        v.extend([s("--from"), s("0"), s("--seconds"), s("20")]);
        intruder(&v)
    };
    let dg1_key = "resync/s/dg1/state";
    let dg3_key = "resync/s/dg3/state";
    let none = forge(&[s("--connect"), format!("tcp/127.0.0.1:{p2}")], &[dg1_key]);
    let (oc, ok) = &other.agents["dg1"];
    let foreign_ca = forge(&[s("--cert"), path(oc), s("--key"), path(ok)], &[dg1_key]);
    let (c3, k3) = &lab.agents["dg3"];
    let dg3 = forge(
        &[s("--cert"), path(c3), s("--key"), path(k3)],
        &[dg1_key, dg3_key],
    );
    // Genuine traffic until every refusal has been seen at dg2 (events, not a time).
    let mut k = 0;
    let mut genuine = 0;
    let mut forged = 0;
    let t0 = Instant::now();
    wait_for("the refusals", || {
        if t0.elapsed() > PATIENCE - Duration::from_millis(50) {
            eprintln!("dg2's counters: {:?}", b.mesh.stats());
        }
        a.outbox.publish(msg(0, k));
        k += 1;
        for m in b.inbox.try_iter() {
            if m.omega_n == 400.0 {
                forged += 1;
            } else {
                genuine += 1;
            }
        }
        let st = b.mesh.stats();
        let r = &st.refused;
        let tls_seen = [
            TlsRefusal::NoCertificate,
            TlsRefusal::UnknownIssuer,
            TlsRefusal::NotTls,
        ]
        .iter()
        .all(|c| r.tls_refused.get(c).copied().unwrap_or(0) > 0);
        tls_seen && r.acl_denied > 0 && st.received[dg3_key].wrong_sender > 0
    });
    let (none, foreign_ca, dg3) = (report(none), report(foreign_ca), report(dg3));
    for m in b.inbox.try_iter() {
        if m.omega_n == 400.0 {
            forged += 1;
        }
    }
    assert_eq!(forged, 0, "a forged state reached dg2's RT side");
    assert!(genuine > 0);
    // TLS: the first two never became peers; dg3's certificate did.
    assert_eq!(none["most_peers"], 0, "{none}");
    assert_eq!(foreign_ca["most_peers"], 0, "{foreign_ca}");
    assert!(dg3["most_peers"].as_u64().unwrap() >= 1, "{dg3}");
    // The access control: dg2's subscription to dg1's key was never declared to dg3 (its
    // forged puts on it went nowhere); to dg3's own key it was, and those puts arrived and
    // were refused by the sender check (`from` 0 on dg3's key).
    assert_eq!(dg3["puts_matched"][dg1_key], 0, "{dg3}");
    assert!(dg3["puts_matched"][dg3_key].as_u64().unwrap() > 0, "{dg3}");
    let st = b.mesh.close();
    assert!(st.tls);
    assert!(st.refused.observed);
    assert!(
        st.refused
            .acl_denials
            .iter()
            .any(|d| d.contains("CertCommonName(dg3)") && d.contains(dg1_key)),
        "{:?}",
        st.refused
    );
    assert_eq!(st.received[dg1_key].wrong_sender, 0);
    assert!(st.received[dg1_key].delivered > 0);
    assert_eq!(
        st.received[dg3_key].delivered, 0,
        "nothing on dg3's key was dg3's"
    );
    a.mesh.close();
}
