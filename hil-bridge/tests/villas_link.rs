//! villas-binary over loopback as VILLASnode really speaks it (`docs/protocol.md`): its own send
//! counter in the header while the model's seq travels in a slot, the source index of each
//! message checked, CLOCK_REALTIME stamps both ways, and counters past 2²⁴ exact in integer
//! slots. The link hands on each frame's bytes exactly as they arrived.
//!
//! Loopback delivers in order and loses nothing at these rates; each check waits until the
//! kernel has handed over every datagram sent (counted by the link), never on a sleep alone.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use hil_bridge::link::{Link, LinkConfig};
use hil_bridge::signals::slot_u32;
use hil_bridge::wire::{Emit, Format, IntSlots, Timestamp};

fn loopback() -> SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

/// Slots of the test frames: `[seq, t_sim, echo_seq, x]`; seq and echo_seq are integers (the
/// link reads seq from slot 0 and echoes of our frames from slot 2).
const INTS: IntSlots = IntSlots(0b101);

/// A villas-binary link to `peer` with the test frames' slots, accepting source `peer_id`.
fn link_to(peer: &UdpSocket, peer_id: Option<i16>) -> Link {
    let mut cfg = LinkConfig::new(loopback(), peer.local_addr().unwrap(), Format::VillasBinary);
    cfg.rcvbuf = Some(1 << 20);
    cfg.seq_slot = Some(0);
    cfg.echo_slot = Some(2);
    cfg.peer_id = peer_id;
    cfg.rx_ints = INTS;
    cfg.tx_ints = INTS;
    Link::open(&cfg).unwrap()
}

/// A villas frame: header sequence `header_seq` (VILLASnode's own counter), slot seq `seq`.
fn frame(header_seq: u32, seq: u32, source: i16, ts: Timestamp) -> Vec<u8> {
    let mut buf = vec![0u8; 64];
    let e = Emit {
        seq: header_seq,
        source,
        ts,
        ints: INTS,
    };
    let v = [f64::from(seq), f64::from(seq) * 1e-3, -1.0, 0.5];
    let n = Format::VillasBinary.encode_with(&e, &v, &mut buf).unwrap();
    buf.truncate(n);
    buf
}

/// Drain until the link has counted `want` datagrams (5 s bound, then fail); returns the
/// slot seqs and bytes of the frames handed on.
fn drain(link: &mut Link, want: u64, now_ns: u64) -> Vec<(u32, Vec<u8>)> {
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut got = Vec::new();
    let mut v = [0.0; 8];
    while link.stats().datagrams < want {
        if let Some(r) = link.recv_latest(now_ns, &mut v) {
            got.push((slot_u32(v[0]), r.bytes.to_vec()));
        }
        assert!(Instant::now() < deadline, "{:?}", link.stats());
        std::thread::yield_now();
    }
    if let Some(r) = link.recv_latest(now_ns, &mut v) {
        got.push((slot_u32(v[0]), r.bytes.to_vec()));
    }
    got
}

#[test]
fn loss_is_counted_from_the_seq_slot_not_villas_own_header_counter() {
    let plant = UdpSocket::bind(loopback()).unwrap();
    let mut link = link_to(&plant, None);
    let to = link.local_addr().unwrap();
    // Model steps 0..40 with 5, 17 and 18 never sent; VILLASnode numbers its own sends
    // 1000, 1001, … without gaps, so the header alone would show no loss.
    let mut sent = Vec::new();
    let mut header = 1000;
    for seq in (0u32..40).filter(|s| ![5, 17, 18].contains(s)) {
        let f = frame(header, seq, 0, Timestamp::default());
        plant.send_to(&f, to).unwrap();
        sent.push(f);
        header += 1;
    }
    // A duplicate and a late frame, in the model's numbering.
    plant
        .send_to(&frame(header, 39, 0, Timestamp::default()), to)
        .unwrap();
    plant
        .send_to(&frame(header + 1, 17, 0, Timestamp::default()), to)
        .unwrap();
    let got = drain(&mut link, 39, 1_000);
    let s = link.stats();
    assert_eq!(s.received_ok, 39);
    assert_eq!(s.seq.lost, 2, "5 and 18; 17 came late");
    assert_eq!((s.seq.duplicated, s.seq.reordered), (1, 1));
    assert_eq!(
        s.header_seq_differs, 39,
        "every header is VILLAS's own counter"
    );
    // The frame handed on is the newest by the model's seq, with its bytes as received.
    let (seq, bytes) = got.last().unwrap();
    assert_eq!(*seq, 39);
    assert_eq!(bytes, sent.last().unwrap());
}

#[test]
fn a_foreign_source_index_is_dropped_and_counted() {
    let plant = UdpSocket::bind(loopback()).unwrap();
    let mut link = link_to(&plant, Some(3));
    let to = link.local_addr().unwrap();
    for (k, source) in [3i16, 4, 3, 0].into_iter().enumerate() {
        let f = frame(k as u32, k as u32, source, Timestamp::default());
        plant.send_to(&f, to).unwrap();
    }
    let got = drain(&mut link, 4, 1_000);
    let s = link.stats();
    assert_eq!((s.source_mismatch, s.received_ok), (2, 2));
    assert_eq!(
        s.datagrams,
        s.foreign + s.malformed.total() + s.source_mismatch + s.received_ok
    );
    assert_eq!(got.last().map(|g| g.0), Some(2));
}

#[test]
fn stamps_are_written_from_the_given_wall_clock_and_one_way_delays_measured() {
    let plant = UdpSocket::bind(loopback()).unwrap();
    let mut link = link_to(&plant, None);
    let to = link.local_addr().unwrap();
    // The caller's clocks: now_ns = 5 s on its monotonic clock is 1 700 000 000.25 s wall.
    let offset = 1_700_000_000_250_000_000i64 - 5_000_000_000;
    link.set_wall_offset(offset);
    assert!(matches!(
        link.send_at(7, &[7.0, 0.0, 3.0, 0.5], 5_000_000_000),
        hil_bridge::link::SendOutcome::Sent(32)
    ));
    let mut buf = [0u8; 64];
    let (n, _) = plant.recv_from(&mut buf).unwrap();
    assert_eq!(
        &buf[..n],
        link.sent_bytes(),
        "the bytes recorded are the bytes sent"
    );
    let mut v = [0.0; 4];
    let h = Format::VillasBinary
        .decode_with(&buf[..n], &mut v, INTS)
        .unwrap();
    assert_eq!(
        h.ts,
        Some(Timestamp {
            sec: 1_700_000_000,
            nsec: 250_000_000
        })
    );
    // The plant stamped its frames 1.5 ms and 0.5 ms before we read them at 5.002 s; a frame
    // without a stamp (0) gives no sample.
    let at = |ms: u32| Timestamp {
        sec: 1_700_000_000,
        nsec: 250_000_000 + ms * 1_000_000,
    };
    plant.send_to(&frame(0, 0, 0, at(0)), to).unwrap();
    plant
        .send_to(&frame(1, 1, 0, Timestamp::default()), to)
        .unwrap();
    plant.send_to(&frame(2, 2, 0, at(1)), to).unwrap();
    drain(&mut link, 3, 5_001_500_000);
    let o = link.stats().one_way;
    assert_eq!(o.samples, 2);
    assert_eq!((o.max_ns, o.min_ns), (1_500_000, 500_000));
}

#[test]
fn counters_past_2_pow_24_stay_exact_in_integer_slots() {
    let plant = UdpSocket::bind(loopback()).unwrap();
    let mut link = link_to(&plant, None);
    let to = link.local_addr().unwrap();
    // 2^24 − 2 … 2^24 + 6 (an f32 cannot tell 2^24 + 1 from 2^24), one missing.
    let base = (1u32 << 24) - 2;
    for seq in (base..base + 9).filter(|&s| s != base + 4) {
        plant
            .send_to(&frame(seq, seq, 0, Timestamp::default()), to)
            .unwrap();
    }
    let got = drain(&mut link, 8, 1_000);
    let s = link.stats();
    assert_eq!((s.seq.lost, s.seq.duplicated, s.seq.in_order), (1, 0, 8));
    assert_eq!(got.last().map(|g| g.0), Some(base + 8));
    // And past 2^31, where the i32 on the wire is negative: the same 32 bits.
    let high = (1u32 << 31) + 3;
    plant
        .send_to(&frame(high, high, 0, Timestamp::default()), to)
        .unwrap();
    let got = drain(&mut link, 9, 2_000);
    assert_eq!(got.last().map(|g| g.0), Some(high));
    // Our own counter past 2^24, echoed back in an integer slot: the round trip is matched.
    let ours = (1u32 << 24) + 1;
    assert!(matches!(
        link.send_at(ours, &[f64::from(ours), 0.0, -1.0, 0.5], 3_000),
        hil_bridge::link::SendOutcome::Sent(_)
    ));
    let e = Emit {
        seq: high + 1,
        source: 0,
        ts: Timestamp::default(),
        ints: INTS,
    };
    let v = [f64::from(high + 1), 0.0, f64::from(ours), 0.5];
    let mut echo = [0u8; 64];
    let n = Format::VillasBinary.encode_with(&e, &v, &mut echo).unwrap();
    plant.send_to(&echo[..n], to).unwrap();
    drain(&mut link, 10, 3_500);
    let rtt = link.stats().rtt;
    assert_eq!((rtt.samples, rtt.last_ns, rtt.unmatched), (1, 500, 0));
}

#[test]
fn the_first_message_of_a_datagram_is_the_frame_and_the_others_are_counted() {
    let plant = UdpSocket::bind(loopback()).unwrap();
    let mut link = link_to(&plant, None);
    let to = link.local_addr().unwrap();
    // VILLASnode reads the first message of a datagram; so does resync. The second here is
    // far ahead: taking it would make every later frame stale.
    let mut d = frame(0, 10, 0, Timestamp::default());
    d.extend(frame(1, 1_000, 0, Timestamp::default()));
    plant.send_to(&d, to).unwrap();
    plant
        .send_to(&frame(2, 11, 0, Timestamp::default()), to)
        .unwrap();
    let got = drain(&mut link, 2, 1_000);
    let s = link.stats();
    assert_eq!(s.villas_extra_messages, 1);
    assert_eq!((s.seq.in_order, s.seq.stale, s.seq.lost), (2, 0, 0));
    assert_eq!(got.last().map(|g| g.0), Some(11));
}
