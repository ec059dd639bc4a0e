//! A minimal test controller for the emulator tests: a plain `std` UDP socket on 127.0.0.1
//! and the `hil-bridge` codecs and layouts (no `Link`, so the tests see every datagram).
#![allow(dead_code)]

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use hil_bridge::link::LinkConfig;
use hil_bridge::signals::{ControllerFrameLayout, PlantFrameLayout, SignalMaps};
use hil_bridge::wire::Format;
use op5650_emu::{EmuConfig, EmuReport, Emulator};
use plant_model::{DgMeasurement, PlantParams};

/// One plant frame as received.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Header sequence.
    pub hdr_seq: u32,
    /// Header `dev_id` (villas `source_index`).
    pub source: i16,
    pub values: Vec<f64>,
}

pub struct TestCtrl {
    pub sock: UdpSocket,
    pub emu: SocketAddr,
    pub format: Format,
    pub plant: PlantFrameLayout,
    pub ctrl: ControllerFrameLayout,
    pub n_dg: usize,
    tx: Vec<u8>,
    rx: Vec<u8>,
    vals: Vec<f64>,
}

pub struct Running {
    pub ctrl: TestCtrl,
    pub stop: Arc<AtomicBool>,
    pub handle: JoinHandle<EmuReport>,
}

impl Running {
    pub fn stop_and_join(self) -> (TestCtrl, EmuReport) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let r = self.handle.join().expect("emulator thread panicked");
        (self.ctrl, r)
    }
}

/// An emulator with one link per DG, and one test controller per link (DG order).
pub struct RunningPorts {
    pub ctrls: Vec<TestCtrl>,
    pub stop: Arc<AtomicBool>,
    pub handle: JoinHandle<EmuReport>,
}

impl RunningPorts {
    pub fn stop_and_join(self) -> (Vec<TestCtrl>, EmuReport) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let r = self.handle.join().expect("emulator thread panicked");
        (self.ctrls, r)
    }
}

/// The paper plant with one link per DG: bind one test controller per DG, open the emulator
/// (after `tweak`) with `per_dg_links` towards them, start it in a thread. Each test
/// controller speaks the 1-DG default maps.
pub fn start_ports(tweak: impl FnOnce(&mut EmuConfig)) -> RunningPorts {
    let plant = PlantParams::paper_4dg();
    let n = plant.dg.len();
    let socks: Vec<UdpSocket> = (0..n)
        .map(|_| UdpSocket::bind("127.0.0.1:0").expect("bind test controller"))
        .collect();
    let any: SocketAddr = "127.0.0.1:0".parse().unwrap();
    let links: Vec<LinkConfig> = socks
        .iter()
        .map(|s| LinkConfig::new(any, s.local_addr().unwrap(), Format::OpalAsyncIp))
        .collect();
    let mut cfg = EmuConfig::new(plant, LinkConfig::new(any, any, Format::OpalAsyncIp));
    cfg.per_dg_links = Some(links);
    tweak(&mut cfg);
    let emu = Emulator::open(&cfg).expect("open emulator");
    let addrs = emu.local_addrs();
    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let handle = std::thread::spawn(move || emu.run(&s2));
    let ctrls = socks
        .into_iter()
        .zip(addrs)
        .map(|(sock, a)| TestCtrl::new(sock, a.expect("bound"), Format::OpalAsyncIp, 1))
        .collect();
    RunningPorts {
        ctrls,
        stop,
        handle,
    }
}

/// Bind the test controller, open the emulator (after `tweak`) towards it, start it in a
/// thread.
pub fn start(tweak: impl FnOnce(&mut EmuConfig)) -> Running {
    let sock = UdpSocket::bind("127.0.0.1:0").expect("bind test controller");
    let ctrl_addr = sock.local_addr().unwrap();
    let link = LinkConfig::new(
        "127.0.0.1:0".parse().unwrap(),
        ctrl_addr,
        Format::OpalAsyncIp,
    );
    let mut cfg = EmuConfig::new(PlantParams::paper_4dg(), link);
    tweak(&mut cfg);
    let format = cfg.link.format;
    let n_dg = cfg.plant.dg.len();
    let emu = Emulator::open(&cfg).expect("open emulator");
    let emu_addr = emu.local_addr().expect("bound");
    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let handle = std::thread::spawn(move || emu.run(&s2));
    Running {
        ctrl: TestCtrl::new(sock, emu_addr, format, n_dg),
        stop,
        handle,
    }
}

impl TestCtrl {
    /// A test controller on `sock` talking to the emulator at `emu`, with the default maps
    /// of `n_dg` DGs.
    pub fn new(sock: UdpSocket, emu: SocketAddr, format: Format, n_dg: usize) -> TestCtrl {
        let maps = SignalMaps::default_for(n_dg);
        TestCtrl {
            sock,
            emu,
            format,
            plant: maps.plant_layout().clone(),
            ctrl: maps.controller_layout().clone(),
            n_dg,
            tx: vec![0; 65536],
            rx: vec![0; 65536],
            vals: vec![0.0; 64],
        }
    }

    /// Send a frame of the default controller map. No allocation.
    pub fn send(&mut self, seq: u32, mode: f64, rates: &[(f64, f64)]) {
        let len = self.ctrl.len;
        let mut v = [0.0f64; 64];
        self.ctrl.write(&mut v[..len], seq, None, mode, rates);
        self.send_values(seq, &v[..len]);
    }

    /// Send arbitrary values (any length). No allocation.
    pub fn send_values(&mut self, seq: u32, values: &[f64]) {
        let n = self
            .format
            .encode(seq, 0, values, &mut self.tx)
            .expect("encode");
        self.sock.send_to(&self.tx[..n], self.emu).expect("send");
    }

    /// Receive one plant frame, waiting at most `timeout`.
    pub fn recv(&mut self, timeout: Duration) -> Option<Frame> {
        self.sock.set_read_timeout(Some(timeout)).unwrap();
        let (n, src) = self.sock.recv_from(&mut self.rx).ok()?;
        assert_eq!(src, self.emu, "frame from an unexpected source");
        let h = self
            .format
            .decode(&self.rx[..n], &mut self.vals)
            .expect("emulator sent a frame its own codec refuses");
        Some(Frame {
            hdr_seq: h.seq.unwrap_or(0),
            source: h.source,
            values: self.vals[..h.count].to_vec(),
        })
    }

    /// True if no datagram is waiting on the socket now (a non-blocking look; not a wait).
    pub fn nothing_queued(&mut self) -> bool {
        self.sock.set_nonblocking(true).unwrap();
        let r = self.sock.peek_from(&mut self.rx);
        self.sock.set_nonblocking(false).unwrap();
        matches!(r, Err(e) if e.kind() == std::io::ErrorKind::WouldBlock)
    }

    /// Receive until a frame echoing `echo` arrives (panics after 10 s).
    pub fn recv_echo(&mut self, echo: u32) -> Frame {
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            if let Some(f) = self.recv(Duration::from_millis(200)) {
                if self.plant.echo_seq(&f.values) == Some(echo) {
                    return f;
                }
            }
        }
        panic!("no reply echoing {echo} within 10 s");
    }

    /// The per-DG measurements in a frame.
    pub fn dg(&self, f: &Frame) -> Vec<hil_bridge::signals::DgMeasurement> {
        self.plant.dg.iter().map(|s| s.read(&f.values)).collect()
    }

    pub fn t_sim(&self, f: &Frame) -> f64 {
        self.plant.t_sim(&f.values).unwrap()
    }

    /// Raw echo slot value (−1 before any controller frame).
    pub fn echo_raw(&self, f: &Frame) -> f64 {
        f.values[self.plant.echo_seq.unwrap()]
    }
}

/// Assert that a received frame carries exactly (bit for bit) `m` per DG.
pub fn assert_bits(ctrl: &TestCtrl, f: &Frame, m: &[DgMeasurement], what: &str) {
    for (i, (got, want)) in ctrl.dg(f).iter().zip(m).enumerate() {
        let pairs = [
            ("omega", got.omega, want.omega),
            ("v_od", got.v_od, want.v_od),
            ("p", got.p, want.p),
            ("q", got.q, want.q),
            ("omega_n", got.omega_n, want.omega_n),
            ("v_n", got.v_n, want.v_n),
        ];
        for (name, g, w) in pairs {
            assert_eq!(
                g.to_bits(),
                w.to_bits(),
                "{what}: dg{}.{name}: got {g:e}, want {w:e}",
                i + 1
            );
        }
    }
}
