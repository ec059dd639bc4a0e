//! The emulator's loop allocates nothing per frame (lockstep and realtime, one link or one link
//! per DG): a counting global allocator (the kit's), read for the whole process (the loop runs
//! on a thread of its own) before and after many exchanges once warmed up. One test in this
//! binary, so no other test thread allocates meanwhile; the test side uses fixed buffers only.

use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use hil_bridge::link::LinkConfig;
use hil_bridge::signals::SignalMaps;
use hil_bridge::wire::Format;
use op5650_emu::{EmuConfig, EmuMode, Emulator};
use plant_model::PlantParams;
use resync_tests::alloc::{all_threads, assert_installed, CountingAllocator};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn exchange_allocations(mode: EmuMode) -> u64 {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let link = LinkConfig::new(
        "127.0.0.1:0".parse().unwrap(),
        sock.local_addr().unwrap(),
        Format::OpalAsyncIp,
    );
    let mut cfg = EmuConfig::new(PlantParams::paper_4dg(), link);
    cfg.mode = mode;
    cfg.attack.preset = Some(plant_model::attack::Preset::Table1);
    let emu = Emulator::open(&cfg).unwrap();
    let addr = emu.local_addr().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let h = std::thread::spawn(move || emu.run(&s2));

    let maps = SignalMaps::default_for(4);
    let cl = maps.controller_layout().clone();
    let mut v = [0.0f64; 64];
    let mut vals = [0.0f64; 64];
    let mut tx = [0u8; 1024];
    let mut rx = [0u8; 1024];
    let rates = [(0.01, 0.02); 4];
    sock.set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let mut seq = 0u32;
    let send = |seq: u32, mode: f64, v: &mut [f64], tx: &mut [u8]| {
        cl.write(&mut v[..cl.len], seq, None, mode, &rates);
        let n = Format::OpalAsyncIp
            .encode(seq, 0, &v[..cl.len], tx)
            .unwrap();
        sock.send_to(&tx[..n], addr).unwrap();
    };
    if mode == EmuMode::Lockstep {
        send(0, 0.0, &mut v, &mut tx);
    }
    let mut before = 0;
    for i in 0..1200 {
        let (n, _) = sock.recv_from(&mut rx).expect("plant frame");
        Format::OpalAsyncIp.decode(&rx[..n], &mut vals).unwrap();
        if i == 200 {
            before = all_threads().calls;
        }
        seq += 1;
        send(seq, 1.0, &mut v, &mut tx);
    }
    let after = all_threads().calls;
    stop.store(true, Ordering::Relaxed);
    let r = h.join().unwrap();
    assert!(r.frames_applied >= 1000, "{}", r.frames_applied);
    after - before
}

/// As [`exchange_allocations`] with one link per DG: every round, a plant frame from each of
/// the four ports is answered with a run frame on that port.
fn ports_exchange_allocations(mode: EmuMode) -> u64 {
    const N: usize = 4;
    let any = "127.0.0.1:0".parse().unwrap();
    let socks: Vec<UdpSocket> = (0..N)
        .map(|_| UdpSocket::bind("127.0.0.1:0").unwrap())
        .collect();
    let links = socks
        .iter()
        .map(|s| LinkConfig::new(any, s.local_addr().unwrap(), Format::OpalAsyncIp))
        .collect();
    let mut cfg = EmuConfig::new(
        PlantParams::paper_4dg(),
        LinkConfig::new(any, any, Format::OpalAsyncIp),
    );
    cfg.per_dg_links = Some(links);
    cfg.mode = mode;
    cfg.attack.preset = Some(plant_model::attack::Preset::Table1);
    let emu = Emulator::open(&cfg).unwrap();
    let addrs: Vec<_> = emu.local_addrs().into_iter().map(Option::unwrap).collect();
    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let h = std::thread::spawn(move || emu.run(&s2));

    let maps = SignalMaps::default_for(1);
    let cl = maps.controller_layout().clone();
    let mut v = [0.0f64; 64];
    let mut vals = [0.0f64; 64];
    let mut tx = [0u8; 1024];
    let mut rx = [0u8; 1024];
    let send = |p: usize, seq: u32, mode: f64, v: &mut [f64], tx: &mut [u8]| {
        cl.write(&mut v[..cl.len], seq, None, mode, &[(0.01, 0.02)]);
        let n = Format::OpalAsyncIp
            .encode(seq, 0, &v[..cl.len], tx)
            .unwrap();
        socks[p].send_to(&tx[..n], addrs[p]).unwrap();
    };
    for s in &socks {
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    }
    if mode == EmuMode::Lockstep {
        for p in 0..N {
            send(p, 0, 0.0, &mut v, &mut tx);
        }
    }
    let mut before = 0;
    for i in 0..1200u32 {
        if i == 200 {
            before = all_threads().calls;
        }
        for (p, s) in socks.iter().enumerate() {
            let (n, _) = s.recv_from(&mut rx).expect("plant frame");
            Format::OpalAsyncIp.decode(&rx[..n], &mut vals).unwrap();
            send(p, i + 1, 1.0, &mut v, &mut tx);
        }
    }
    let after = all_threads().calls;
    stop.store(true, Ordering::Relaxed);
    let r = h.join().unwrap();
    assert!(r.frames_applied >= 4000, "{}", r.frames_applied);
    after - before
}

#[test]
fn loop_allocates_nothing_per_frame() {
    assert_installed();
    assert_eq!(exchange_allocations(EmuMode::Lockstep), 0, "lockstep");
    assert_eq!(exchange_allocations(EmuMode::Realtime), 0, "realtime");
    assert_eq!(
        ports_exchange_allocations(EmuMode::Lockstep),
        0,
        "lockstep, per-DG links"
    );
    assert_eq!(
        ports_exchange_allocations(EmuMode::Realtime),
        0,
        "realtime, per-DG links"
    );
}
