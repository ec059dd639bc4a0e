//! Loopback (127.0.0.1 only): a plant socket and a controller link, a foreign sender, a
//! duplicated, a reordered and a truncated datagram — every counter shows exactly what was sent.
//!
//! Datagrams on loopback are delivered in order and not lost unless a buffer overflows; the
//! test sends few small datagrams and waits until the kernel reports them queued before
//! draining, so no assertion depends on timing.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use hil_bridge::link::{Link, LinkConfig, SendOutcome};
use hil_bridge::wire::Format;

fn loopback() -> SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

fn frame(format: Format, seq: u32, values: &[f64]) -> Vec<u8> {
    let mut buf = vec![0u8; 1024];
    let n = format.encode(seq, 1, values, &mut buf).unwrap();
    buf.truncate(n);
    buf
}

/// Drain the link until it has seen `want` datagrams (bounded: 5 s, then fail).
fn drain_until(link: &mut Link, want: u64, values: &mut [f64], now_ns: u64) -> Vec<Option<u32>> {
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut delivered = Vec::new();
    while link.stats().datagrams < want {
        if let Some(h) = link.recv_latest(now_ns, values) {
            delivered.push(h.header.seq);
        }
        assert!(
            Instant::now() < deadline,
            "only {} of {want} datagrams arrived: {:?}",
            link.stats().datagrams,
            link.stats()
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    delivered
}

#[test]
fn every_counter_shows_what_was_sent() {
    let format = Format::OpalAsyncIp;
    let plant = UdpSocket::bind(loopback()).unwrap();
    let foreign = UdpSocket::bind(loopback()).unwrap();
    let mut cfg = LinkConfig::new(loopback(), plant.local_addr().unwrap(), format);
    cfg.rcvbuf = Some(1 << 20);
    cfg.echo_slot = Some(2);
    let mut link = Link::open(&cfg).unwrap();
    let to = link.local_addr().unwrap();

    // Controller sends 3 frames at known times; the plant echoes seq 101 then 102.
    for (seq, t) in [(100u32, 1_000u64), (101, 2_000), (102, 3_000)] {
        assert!(matches!(
            link.send_at(seq, &[seq as f64, 0.0, 0.5], t),
            SendOutcome::Sent(32)
        ));
    }
    let mut got = [0u8; 64];
    for seq in [100, 101, 102] {
        let (n, src) = plant.recv_from(&mut got).unwrap();
        assert_eq!(src, to);
        let mut v = [0.0; 3];
        let h = format.decode(&got[..n], &mut v).unwrap();
        assert_eq!(h.seq, Some(seq));
    }

    // Plant → controller: values [seq, t_sim, echo_seq].
    let f = |seq: u32, echo: u32| frame(format, seq, &[seq as f64, seq as f64 * 1e-4, echo as f64]);
    let send = |b: &[u8]| plant.send_to(b, to).unwrap();
    send(&f(1, 0)); // in order (first)
    send(&f(2, 101)); // in order, echoes 101 → RTT sample
    send(&f(2, 101)); // duplicate
    send(&f(4, 101)); // in order, 3 skipped
    send(&f(3, 101)); // reordered: 3 was not lost after all
    foreign.send_to(&f(5, 102), to).unwrap(); // foreign: dropped, counted
    let trunc = f(5, 102);
    send(&trunc[..trunc.len() - 1]); // truncated: length mismatch
    send(&trunc[..5]); // shorter than the header: truncated
    send(&f(6, 102)); // in order, 5 lost; echoes 102 → second RTT sample

    let mut values = [f64::NAN; 8];
    let delivered = drain_until(&mut link, 9, &mut values, 10_000);
    let s = link.stats();
    assert_eq!(s.datagrams, 9);
    assert_eq!(s.foreign, 1);
    assert_eq!(s.malformed.length_mismatch, 1);
    assert_eq!(s.malformed.truncated, 1);
    assert_eq!(s.malformed.total(), 2);
    assert_eq!(s.received_ok, 6);
    assert_eq!(s.seq.in_order, 4, "1, 2, 4, 6");
    assert_eq!(s.seq.duplicated, 1);
    assert_eq!(s.seq.reordered, 1);
    assert_eq!(s.seq.lost, 1, "only 5 never arrived from the remote");
    assert_eq!(s.seq.stale, 0);
    assert_eq!(s.seq.restarts, 0);
    assert_eq!(s.sent, 3);
    assert_eq!(s.send_would_block, 0);
    assert_eq!(s.rtt.samples, 2);
    assert_eq!(s.rtt.unmatched, 1, "echo 0 was never sent");
    // Newest valid frame kept: seq 6, values written.
    assert_eq!(delivered.last(), Some(&Some(6)));
    assert_eq!(values[..3], [6.0, 6.0 * 1e-4, 102.0]);
    assert!(values[3].is_nan(), "nothing written past the frame");
    // Accounting identities documented on LinkStats.
    assert_eq!(s.datagrams, s.foreign + s.malformed.total() + s.received_ok);
    assert_eq!(
        s.received_ok,
        s.seq.in_order + s.seq.reordered + s.seq.duplicated + s.seq.stale
    );
    assert_eq!(
        s.superseded + delivered.len() as u64,
        s.seq.in_order,
        "every in-order frame was delivered or superseded"
    );

    // Nothing queued: None, values untouched.
    values = [f64::NAN; 8];
    assert!(link.recv_latest(20_000, &mut values).is_none());
    assert!(values[0].is_nan());

    // Peer restart: the plant restarts and counts 1, 2, 3 again. Those lie inside the
    // duplicate window (newest is 6) and were seen: three consecutive duplicates are taken
    // as a restart, and the first two are moved back from duplicated to in order.
    for seq in [1u32, 2, 3] {
        send(&f(seq, 102));
    }
    drain_until(&mut link, 12, &mut values, 30_000);
    let s = link.stats();
    assert_eq!(s.seq.restarts, 1);
    assert_eq!(
        s.seq.duplicated, 1,
        "unchanged: the restart run was taken back"
    );
    assert_eq!(s.seq.in_order, 4 + 3);
    assert_eq!(link.stats().newest_seq(), Some(3));
}

#[test]
fn send_would_block_is_counted_not_waited_for() {
    // A tiny send buffer and a burst of large frames: some sends must report would-block
    // (Linux loopback may also deliver them all; then the count is simply zero). What is
    // asserted is the accounting, not the split.
    let sink = UdpSocket::bind(loopback()).unwrap();
    let mut cfg = LinkConfig::new(loopback(), sink.local_addr().unwrap(), Format::VillasBinary);
    cfg.sndbuf = Some(4096);
    let mut link = Link::open(&cfg).unwrap();
    let values = vec![1.0; 2000];
    let mut outcomes = (0u64, 0u64);
    for seq in 0..200 {
        match link.send(seq, &values) {
            SendOutcome::Sent(_) => outcomes.0 += 1,
            SendOutcome::WouldBlock => outcomes.1 += 1,
            other => panic!("unexpected {other:?}"),
        }
    }
    let s = link.stats();
    assert_eq!((s.sent, s.send_would_block), outcomes);
    assert_eq!(s.sent + s.send_would_block, 200);
}

#[test]
fn encode_refusal_is_counted() {
    let sink = UdpSocket::bind(loopback()).unwrap();
    let cfg = LinkConfig::new(loopback(), sink.local_addr().unwrap(), Format::OpalAsyncIp);
    let mut link = Link::open(&cfg).unwrap();
    assert!(matches!(
        link.send(1, &[0.0; 65]),
        SendOutcome::Encode(hil_bridge::wire::WireError::TooManyValues { count: 65, max: 64 })
    ));
    assert_eq!(link.stats().encode_errors, 1);
    assert_eq!(link.stats().sent, 0);
}

#[test]
fn socket_options_apply() {
    let sink = UdpSocket::bind(loopback()).unwrap();
    let mut cfg = LinkConfig::new(loopback(), sink.local_addr().unwrap(), Format::OpalAsyncIp);
    cfg.rcvbuf = Some(65536);
    cfg.sndbuf = Some(65536);
    cfg.dscp = Some(46);
    cfg.reuse_addr = true;
    let link = Link::open(&cfg).unwrap();
    let (r, s) = link.buffer_sizes();
    assert!(r >= 65536 && s >= 65536, "{r} {s}");
    cfg.dscp = Some(64);
    let e = Link::open(&cfg).unwrap_err();
    assert_eq!(e.op, "dscp");
    cfg.dscp = None;
    cfg.bind_device = Some("no-such-device0".into());
    let e = Link::open(&cfg).unwrap_err();
    assert_eq!(e.op, "SO_BINDTODEVICE");
}

#[test]
fn raw_frames_take_seq_from_slot() {
    let format: Format = "raw-f32-be".parse().unwrap();
    let plant = UdpSocket::bind(loopback()).unwrap();
    let cfg = LinkConfig::new(loopback(), plant.local_addr().unwrap(), format);
    let mut link = Link::open(&cfg).unwrap();
    let to = link.local_addr().unwrap();
    for seq in [10u32, 12, 11] {
        plant
            .send_to(&frame(format, 0, &[seq as f64, 1.0, 2.0]), to)
            .unwrap();
    }
    plant.send_to(&frame(format, 0, &[13.0, 1.0]), to).unwrap(); // wrong count
    let mut values = [0.0; 3];
    drain_until(&mut link, 4, &mut values, 0);
    let s = link.stats();
    assert_eq!((s.seq.in_order, s.seq.lost, s.seq.reordered), (2, 0, 1));
    assert_eq!(s.malformed.length_mismatch, 1);
    assert_eq!(values, [12.0, 1.0, 2.0]);
}
