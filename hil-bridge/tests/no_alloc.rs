//! A counting global allocator (the kit's, per thread): after `Link::open`, receiving (drain,
//! decode, classify, copy) and sending allocate nothing, for every format.

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use hil_bridge::link::{Link, LinkConfig, SendOutcome};
use hil_bridge::wire::Format;
use resync_tests::alloc::{count, CountingAllocator};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn link_cycle_allocates_nothing() {
    // The counter itself works.
    let (v, n, _) = count(|| Vec::<u8>::with_capacity(8));
    assert!(n >= 1 && v.capacity() >= 8);
    for format in [
        Format::OpalAsyncIp,
        Format::VillasBinary,
        "raw-f32-be".parse().unwrap(),
    ] {
        let plant = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut cfg = LinkConfig::new(
            "127.0.0.1:0".parse().unwrap(),
            plant.local_addr().unwrap(),
            format,
        );
        cfg.echo_slot = Some(2);
        let mut link = Link::open(&cfg).unwrap();
        let to = link.local_addr().unwrap();
        let frames: Vec<Vec<u8>> = (1..=50u32)
            .map(|seq| {
                let mut b = vec![0u8; 512];
                let n = format
                    .encode(seq, 1, &[seq as f64, 0.0, seq as f64, 1.0, 2.0], &mut b)
                    .unwrap();
                b.truncate(n);
                b
            })
            .collect();
        let mut values = [0.0; 5];
        let tx = [1.0, 2.0, 3.0];
        let mut seen = 0u64;
        let deadline = Instant::now() + Duration::from_secs(5);
        for (i, f) in frames.iter().enumerate() {
            plant.send_to(f, to).unwrap();
            let seq = i as u32 + 1;
            let ((), allocs, _) = count(|| {
                assert!(matches!(
                    link.send_at(seq, &tx, seq as u64 * 1000),
                    SendOutcome::Sent(_)
                ));
                while link.stats().datagrams == seen {
                    let _ = link.recv_latest(seq as u64 * 1000 + 500, &mut values);
                    assert!(Instant::now() < deadline, "datagram did not arrive");
                }
            });
            seen = link.stats().datagrams;
            assert_eq!(allocs, 0, "{format}: allocation in cycle {seq}");
        }
        let s = link.stats();
        assert_eq!((s.received_ok, s.sent, s.seq.lost), (50, 50, 0), "{format}");
        assert_eq!(s.rtt.samples, 50, "{format}");
    }
}
