//! Meshes on 127.0.0.1 exchanging the neighbour messages through the real path (the
//! `controller::neighbour` channels, the publisher thread, Zenoh over TCP, the subscriber
//! callbacks). Every wait is on an event, with a generous limit (the machine is shared and
//! busy); nothing here asserts on latency.

use controller::neighbour::{exchange, Exchange, Outbox, StateMsg};
use crossbeam_channel::Receiver;
use resync_mesh::{state_key, Mesh, MeshConfig};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// The limit of every wait for something that should happen.
const PATIENCE: Duration = Duration::from_secs(30);

/// A `tcp/127.0.0.1:<port>` endpoint whose port was free a moment ago (bound to port 0, read
/// back, released). Another process may take it in between; the tests accept that race.
fn free_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    format!("tcp/{}", l.local_addr().unwrap())
}

/// Polls `done` every few ms until it holds; panics after [`PATIENCE`].
fn wait_for(what: &str, mut done: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !done() {
        assert!(t0.elapsed() < PATIENCE, "waited {PATIENCE:?} for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// One agent: its mesh and the RT side's ends of its exchange.
struct Agent {
    mesh: Mesh,
    outbox: Outbox,
    inbox: Receiver<StateMsg>,
}

fn agent(
    scenario: &str,
    dg: &str,
    listen: &str,
    connect: &[&str],
    subscribe: &[(&str, u16)],
) -> Agent {
    let cfg = MeshConfig {
        scenario: scenario.into(),
        dg: dg.into(),
        listen: vec![listen.into()],
        connect: connect.iter().map(|&s| s.into()).collect(),
        subscribe: subscribe.iter().map(|&(d, _)| d.into()).collect(),
        expect: subscribe.iter().map(|&(d, i)| (d.into(), i)).collect(),
        tls: None,
        readers: vec![],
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
        omega_n: 314.0 + f64::from(from),
        v_n: 340.0 + k as f64,
    }
}

/// Publishes `from`'s messages k = 0, 1, … from `a` every 10 ms until `b` has received one
/// from `from` (the first ones may go out before the link and the subscription are up);
/// returns it.
fn first_through(a: &Agent, from: u16, b: &Agent) -> StateMsg {
    let t0 = Instant::now();
    let mut k = 0;
    loop {
        a.outbox.publish(msg(from, k));
        k += 1;
        std::thread::sleep(Duration::from_millis(10));
        while let Ok(m) = b.inbox.try_recv() {
            if m.from == from {
                return m;
            }
        }
        assert!(
            t0.elapsed() < PATIENCE,
            "no message from {from} within {PATIENCE:?}"
        );
    }
}

#[test]
fn two_agents_exchange_both_ways() {
    let (e1, e2) = (free_endpoint(), free_endpoint());
    let a = agent("two", "dg1", &e1, &[&e2], &[("dg2", 1)]);
    let b = agent("two", "dg2", &e2, &[&e1], &[("dg1", 0)]);
    wait_for("the two publishers to match", || {
        a.mesh.matched() && b.mesh.matched()
    });
    let m = first_through(&a, 0, &b);
    assert_eq!(m, msg(0, m.k), "decoded as encoded");
    let m = first_through(&b, 1, &a);
    assert_eq!(m, msg(1, m.k));
    // Once matched and through, a burst arrives whole and in order (reliable TCP link, well
    // under the channels' capacity).
    for k in 1000..1020 {
        a.outbox.publish(msg(0, k));
    }
    let mut got = Vec::new();
    wait_for("the burst", || {
        got.extend(b.inbox.try_iter().filter(|m| m.k >= 1000).map(|m| m.k));
        got.len() >= 20
    });
    assert_eq!(got, (1000..1020).collect::<Vec<_>>());
    assert_eq!(a.mesh.peers(), 1);
    let (sa, sb) = (a.mesh.close(), b.mesh.close());
    assert_eq!(sa.key, "resync/two/dg1/state");
    assert!(sa.published >= 21, "{sa:?}");
    let r = sb.received["resync/two/dg1/state"];
    assert!(r.delivered >= 21 && r.received == r.delivered, "{sb:?}");
    assert_eq!(r.wrong_sender, 0);
    assert_eq!(sa.received["resync/two/dg2/state"].wrong_sender, 0);
}

#[test]
fn a_chain_of_three_hears_its_neighbours_only() {
    let (e1, e2, e3) = (free_endpoint(), free_endpoint(), free_endpoint());
    // dg1 — dg2 — dg3: dg1 also subscribes to dg3, which it has no link to; with gossip
    // scouting off it learns no route to dg3, and dg2 (a peer) forwards nothing.
    let d1 = agent("chain", "dg1", &e1, &[&e2], &[("dg2", 1), ("dg3", 2)]);
    let d2 = agent("chain", "dg2", &e2, &[&e1, &e3], &[("dg1", 0), ("dg3", 2)]);
    let d3 = agent("chain", "dg3", &e3, &[&e2], &[("dg2", 1)]);
    wait_for("the chain's links", || {
        d1.mesh.matched() && d2.mesh.matched() && d3.mesh.matched() && d2.mesh.peers() == 2
    });
    first_through(&d1, 0, &d2);
    first_through(&d3, 2, &d2);
    first_through(&d2, 1, &d1);
    first_through(&d2, 1, &d3);
    // dg3 keeps publishing while dg2 hears it (so the traffic is there to leak): dg1 must
    // not.
    for k in 0..50 {
        d3.outbox.publish(msg(2, 10_000 + k));
        std::thread::sleep(Duration::from_millis(2));
    }
    wait_for("dg2 to hear dg3's last", || {
        d2.inbox.try_iter().any(|m| m.from == 2 && m.k == 10_049)
    });
    assert_eq!(d1.mesh.peers(), 1, "dg1 linked to dg2 only");
    assert_eq!(d3.mesh.peers(), 1, "dg3 linked to dg2 only");
    let s1 = d1.mesh.close();
    assert_eq!(s1.received["resync/chain/dg3/state"].received, 0, "{s1:?}");
    assert!(d1.inbox.try_iter().all(|m| m.from == 1));
    d2.mesh.close();
    d3.mesh.close();
}

/// A bare Zenoh peer connected to `endpoint`, scouting off.
fn raw_session(endpoint: &str) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]"))
        .unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    c.insert_json5("scouting/gossip/enabled", "false").unwrap();
    zenoh::open(c).wait().unwrap()
}

#[test]
fn malformed_and_foreign_messages_are_counted_not_delivered() {
    let e = free_endpoint();
    let b = agent("bad", "dg2", &e, &[], &[("dg1", 0)]);
    let raw = raw_session(&e);
    let key = state_key("bad", "dg1").unwrap();
    let p = raw.declare_publisher(key.clone()).wait().unwrap();
    wait_for("the raw publisher to match", || {
        p.matching_status().wait().unwrap().matching()
    });
    let mut no_magic = msg(0, 1).encode();
    no_magic[0] = b'X';
    let nan = StateMsg {
        v_n: f64::NAN,
        ..msg(0, 2)
    };
    p.put(&b"garbage"[..]).wait().unwrap();
    p.put(no_magic).wait().unwrap();
    p.put(nan.encode()).wait().unwrap();
    p.delete().wait().unwrap();
    // A well-formed message on dg1's key claiming to come from follower 5.
    p.put(msg(5, 3).encode()).wait().unwrap();
    // The fence: a good one, sent after the others on the same link, in order.
    let good = msg(0, 4);
    let t0 = Instant::now();
    let got = loop {
        p.put(good.encode()).wait().unwrap();
        if let Ok(m) = b.inbox.recv_timeout(Duration::from_millis(200)) {
            break m;
        }
        assert!(t0.elapsed() < PATIENCE, "the good message never came");
    };
    assert_eq!(got, good, "only the good message is delivered");
    let s = b.mesh.stats();
    let r = s.received[key.as_str()];
    assert_eq!(r.decode_errors.length, 2, "garbage and the delete: {s:?}");
    assert_eq!(r.decode_errors.magic, 1);
    assert_eq!(r.decode_errors.non_finite, 1);
    assert_eq!(r.wrong_sender, 1);
    assert!(r.delivered >= 1);
    assert_eq!(
        r.received,
        r.delivered + r.wrong_sender + 4,
        "every sample counted once: {s:?}"
    );
    drop(p);
    raw.close().wait().unwrap();
    b.mesh.close();
}

#[test]
fn a_session_not_configured_as_an_endpoint_receives_nothing() {
    let (e1, e2) = (free_endpoint(), free_endpoint());
    let a = agent("quiet", "dg1", &e1, &[&e2], &[("dg2", 1)]);
    let b = agent("quiet", "dg2", &e2, &[&e1], &[("dg1", 0)]);
    // An intruder on a port of its own, with Zenoh's default scouting (multicast and gossip
    // on), subscribed to every key of the scenario.
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("listen/endpoints", &format!("[\"{}\"]", free_endpoint()))
        .unwrap();
    let intruder = zenoh::open(c).wait().unwrap();
    let heard = intruder
        .declare_subscriber("resync/quiet/**")
        .wait()
        .unwrap();
    wait_for("a and b to match", || a.mesh.matched() && b.mesh.matched());
    first_through(&a, 0, &b);
    first_through(&b, 1, &a);
    // Traffic for three seconds more, which multicast scouting would have found by now had the
    // agents answered it (Zenoh scouts every few hundred ms).
    let t0 = Instant::now();
    let mut k = 0;
    while t0.elapsed() < Duration::from_secs(3) {
        a.outbox.publish(msg(0, k));
        b.outbox.publish(msg(1, k));
        k += 1;
        std::thread::sleep(Duration::from_millis(5));
    }
    if let Some(s) = heard.try_recv().unwrap() {
        panic!("the intruder heard {}", s.key_expr());
    }
    assert_eq!(intruder.info().peers_zid().wait().count(), 0);
    assert_eq!(a.mesh.peers(), 1);
    intruder.close().wait().unwrap();
    a.mesh.close();
    b.mesh.close();
}

#[test]
fn the_publisher_ends_with_the_rt_side_and_the_mesh_still_closes() {
    let e = free_endpoint();
    let a = agent("end", "dg1", &e, &[], &[]);
    drop(a.outbox);
    let s = a.mesh.close();
    assert_eq!((s.published, s.put_errors), (0, 0));
    assert!(s.received.is_empty());
}

#[test]
fn a_listen_endpoint_in_use_is_an_error_at_open() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let Exchange {
        outbox_rx,
        inbox_tx,
        ..
    } = exchange();
    let cfg = MeshConfig {
        scenario: "s".into(),
        dg: "dg1".into(),
        listen: vec![format!("tcp/{}", taken.local_addr().unwrap())],
        connect: vec![],
        subscribe: vec![],
        expect: vec![],
        tls: None,
        readers: vec![],
        others: vec![],
    };
    assert!(Mesh::open(&cfg, outbox_rx, inbox_tx).is_err());
}
