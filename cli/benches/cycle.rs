//! Cost of one whole control cycle of the real [`FirmwareCycle`]: decode the plant datagram
//! (opal-asyncip bytes), validate it, watchdog, the resilient law on the paper's graph, output
//! guard, encode the controller datagram, hand a row and two datagram records to telemetry.
//!
//! `cargo bench -p resync --bench cycle`. The socket is replaced by an in-process
//! [`Transport`] that decodes a pre-encoded plant datagram on every receive (with a fresh
//! sequence number and the echo of the last controller frame patched into its bytes) and
//! encodes every send into a byte buffer: the codec work of the real link, without the
//! system calls (those are `resync bench rtt`'s subject). A logger thread drains the
//! telemetry to a null sink, as in `resync run`.

#[path = "../tests/common/mod.rs"]
mod common;

use common::{paper_cycle, run_cycle};
use criterion::{criterion_group, criterion_main, Criterion};
use hil_bridge::link::{LinkStats, Received, SendOutcome, Transport};
use hil_bridge::signals::SignalMap;
use hil_bridge::wire::Format;
use plant_model::{DgMeasurement, Plant};
use resync::scenario::Scenario;
use std::hint::black_box;
use std::time::{Duration, Instant};

/// Bytes in, bytes out, no socket.
struct BytesTransport {
    rx_bytes: Vec<u8>,
    tx_bytes: Vec<u8>,
    seq: u32,
    echo_off: usize,
    stats: LinkStats,
}

impl BytesTransport {
    /// opal-asyncip: `i16 dev_id, i32 msg_id, i16 msg_len`, then f64 LE values.
    fn patch(&mut self, echo: f64) {
        self.seq = self.seq.wrapping_add(1);
        let s = self.seq;
        self.rx_bytes[2..6].copy_from_slice(&(s as i32).to_le_bytes());
        self.rx_bytes[8..16].copy_from_slice(&f64::from(s).to_le_bytes());
        let o = self.echo_off;
        self.rx_bytes[o..o + 8].copy_from_slice(&echo.to_le_bytes());
    }
}

impl Transport for BytesTransport {
    fn recv_latest(&mut self, _now_ns: u64, values: &mut [f64]) -> Option<Received<'_>> {
        let h = Format::OpalAsyncIp.decode(&self.rx_bytes, values).ok()?;
        self.stats.received_ok += 1;
        Some(Received {
            header: h,
            bytes: &self.rx_bytes,
        })
    }

    fn sent_bytes(&self) -> &[u8] {
        &self.tx_bytes
    }

    fn send_at(&mut self, seq: u32, values: &[f64], _now_ns: u64) -> SendOutcome {
        match Format::OpalAsyncIp.encode(seq, 0, values, &mut self.tx_bytes) {
            Ok(n) => {
                self.stats.sent += 1;
                self.patch(f64::from(seq));
                SendOutcome::Sent(n)
            }
            Err(e) => SendOutcome::Encode(e),
        }
    }

    fn stats(&self) -> LinkStats {
        self.stats
    }

    fn format(&self) -> Format {
        Format::OpalAsyncIp
    }
}

fn bench(c: &mut Criterion) {
    let s = Scenario::paper();
    let n = s.graph.followers.len();
    let plant_map = SignalMap::plant_to_controller_default(n);
    let ctrl_map = SignalMap::controller_to_plant_default(n);
    // A settled plant's measurement, as the first frame of a SIL run.
    let plant = Plant::new(&s.plant).expect("the paper plant");
    let mut meas = vec![DgMeasurement::default(); n];
    plant.measure(&mut meas);
    let mut values = vec![0.0; plant_map.len()];
    let slot = |name: &str| plant_map.slot_of(name).expect("default plant map slot");
    for (i, m) in meas.iter().enumerate() {
        let k = i + 1;
        values[slot(&format!("dg{k}.omega"))] = m.omega;
        values[slot(&format!("dg{k}.v_od"))] = m.v_od;
        values[slot(&format!("dg{k}.p"))] = m.p;
        values[slot(&format!("dg{k}.q"))] = m.q;
        values[slot(&format!("dg{k}.omega_n"))] = m.omega_n;
        values[slot(&format!("dg{k}.v_n"))] = m.v_n;
    }
    values[slot("echo_seq")] = -1.0;
    let mut rx_bytes = vec![0u8; 8 + 8 * values.len()];
    Format::OpalAsyncIp
        .encode(0, 0, &values, &mut rx_bytes)
        .expect("encodes");
    let transport = BytesTransport {
        rx_bytes,
        tx_bytes: vec![0u8; 8 + 8 * ctrl_map.len()],
        seq: 0,
        echo_off: 8 + 8 * slot("echo_seq"),
        stats: LinkStats::default(),
    };
    let (mut cycle, logger) = paper_cycle(&s, transport);
    let mut k = 0u64;
    let mut one = |cycle: &mut _| {
        k += 1;
        black_box(run_cycle(cycle, k - 1))
    };
    for _ in 0..2000 {
        one(&mut cycle);
    }
    let iters = 200_000u64;
    let t0 = Instant::now();
    for _ in 0..iters {
        one(&mut cycle);
    }
    let ns = t0.elapsed().as_nanos() as f64 / iters as f64;
    println!(
        "cycle: paper firmware cycle (decode, validate, watchdog, law, guard, encode, telemetry): \
         {ns:.0} ns per cycle; law steps {} of {} cycles, frames ok {}",
        cycle.counts().law_steps,
        cycle.counts().cycles,
        cycle.counts().frames_ok
    );
    c.bench_function("firmware_cycle_paper_4dg", |b| {
        b.iter(|| one(&mut cycle));
    });
    drop(cycle);
    let _ = logger.join();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
