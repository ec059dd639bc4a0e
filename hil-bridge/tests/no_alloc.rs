//! A counting global allocator: after `Link::open`, receiving (drain, decode, classify, copy)
//! and sending allocate nothing, for every format.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::net::UdpSocket;
use std::time::{Duration, Instant};

use hil_bridge::link::{Link, LinkConfig, SendOutcome};
use hil_bridge::wire::Format;

struct Counting;

thread_local! {
    /// Allocations made by this thread while counting is on (const-initialised: no
    /// allocation, no destructor, usable inside the allocator).
    static COUNT: Cell<Option<u64>> = const { Cell::new(None) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = COUNT.try_with(|c| {
            if let Some(n) = c.get() {
                c.set(Some(n + 1));
            }
        });
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn counting<R>(f: impl FnOnce() -> R) -> (R, u64) {
    COUNT.with(|c| c.set(Some(0)));
    let r = f();
    let n = COUNT.with(|c| c.replace(None)).unwrap_or(0);
    (r, n)
}

#[test]
fn link_cycle_allocates_nothing() {
    // The counter itself works.
    let (v, n) = counting(|| Vec::<u8>::with_capacity(8));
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
            let ((), allocs) = counting(|| {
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
