//! The firmware cycle allocates nothing: 10 000 cycles of the real `FirmwareCycle` (frame
//! validation, watchdog, the resilient law of eqs 20–21 on the paper graph, output guard,
//! encode, telemetry of a row and two datagrams) after 1 000 cycles of warm-up allocate zero
//! bytes on the cycle's thread. The plant is an in-process `Plant` behind a `Transport`
//! (itself allocation-free), so the whole closed loop runs, under Table 1's attacks.
mod common;

use common::{agent_cycle, monitored_cycle, paper_cycle, run_cycle, LIVE_RECORDS};
use controller::firmware::AgentRole;
use controller::graph::Graph;
use controller::neighbour::{exchange, AgeBounds, InboxTx, Neighbours, StateMsg};
use hil_bridge::link::{LinkStats, Received, SendOutcome, Transport};
use hil_bridge::wire::{Format, Header};
use plant_model::attack::Attack;
use plant_model::{DgMeasurement, Plant};
use resync::scenario::Scenario;
use resync_tests::alloc::{assert_installed, this_thread, CountingAllocator};
use std::sync::atomic::Ordering;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

/// Allocation calls this thread has made so far.
fn calls() -> u64 {
    this_thread().calls
}

/// The plant side of the wire, in-process: applies u + μ, advances one period, answers.
struct PlantTransport {
    plant: Plant,
    attack: Attack,
    period: f64,
    k: u64,
    seq: u32,
    echo: f64,
    meas: [DgMeasurement; 4],
    mu: [(f64, f64); 4],
    u_f: [f64; 4],
    u_v: [f64; 4],
    pending: bool,
    stats: LinkStats,
    /// The plant frame as it would be on the wire (encoded in `recv_latest`, no allocation).
    rx_bytes: [u8; 520],
    rx_len: usize,
    tx_bytes: [u8; 520],
    tx_len: usize,
}

impl PlantTransport {
    fn frame(&self, out: &mut [f64]) -> usize {
        out[0] = self.seq as f64;
        out[1] = self.k as f64 * self.period;
        out[2] = self.echo;
        for (i, m) in self.meas.iter().enumerate() {
            let o = 3 + 6 * i;
            out[o..o + 6].copy_from_slice(&[m.omega, m.v_od, m.p, m.q, m.omega_n, m.v_n]);
        }
        27
    }
}

impl Transport for PlantTransport {
    fn recv_latest(&mut self, _now_ns: u64, values: &mut [f64]) -> Option<Received<'_>> {
        if !std::mem::take(&mut self.pending) {
            return None;
        }
        let count = self.frame(values);
        self.stats.received_ok += 1;
        self.rx_len = Format::OpalAsyncIp
            .encode(self.seq, 0, &values[..count], &mut self.rx_bytes)
            .ok()?;
        Some(Received {
            header: Header {
                seq: Some(self.seq),
                count,
                source: 0,
                ts: None,
                messages: 1,
            },
            bytes: &self.rx_bytes[..self.rx_len],
        })
    }

    fn sent_bytes(&self) -> &[u8] {
        &self.tx_bytes[..self.tx_len]
    }

    fn send_at(&mut self, seq: u32, values: &[f64], _now_ns: u64) -> SendOutcome {
        self.tx_len = Format::OpalAsyncIp
            .encode(seq, 0, values, &mut self.tx_bytes)
            .unwrap_or(0);
        // Controller frame: seq, echo_seq, (u_f, u_v) × 4, mode.
        let t = self.k as f64 * self.period;
        self.attack.eval(t, &mut self.mu);
        for i in 0..4 {
            self.u_f[i] = values[2 + 2 * i] + self.mu[i].0;
            self.u_v[i] = values[3 + 2 * i] + self.mu[i].1;
        }
        self.echo = values[0];
        self.plant.set_rates(&self.u_f, &self.u_v);
        self.plant
            .advance(self.period)
            .expect("the plant stays finite");
        self.k += 1;
        self.plant.measure(&mut self.meas);
        self.seq += 1;
        self.pending = true;
        self.stats.sent += 1;
        SendOutcome::Sent(8 + 8 * values.len())
    }

    fn stats(&self) -> LinkStats {
        self.stats
    }

    fn format(&self) -> Format {
        Format::OpalAsyncIp
    }
}

#[test]
fn ten_thousand_firmware_cycles_allocate_nothing() {
    paper_cycles_allocate_nothing(false);
}

/// The same with a monitor watching (`controller::live`): the cycle fills its batch and emits
/// a `Telemetry::Live` record every `LIVE_BATCH` cycles, still without allocating.
#[test]
fn a_monitored_cycle_allocates_nothing() {
    paper_cycles_allocate_nothing(true);
}

fn paper_cycles_allocate_nothing(live: bool) {
    assert_installed();
    let s = Scenario::paper();
    let plant = Plant::new(&s.plant).unwrap();
    let mut meas = [DgMeasurement::default(); 4];
    plant.measure(&mut meas);
    let transport = PlantTransport {
        plant,
        attack: s.build_attack(),
        period: s.period_s(),
        k: 0,
        seq: 0,
        echo: -1.0,
        meas,
        mu: [(0.0, 0.0); 4],
        u_f: [0.0; 4],
        u_v: [0.0; 4],
        pending: true,
        stats: LinkStats::default(),
        rx_bytes: [0; 520],
        rx_len: 0,
        tx_bytes: [0; 520],
        tx_len: 0,
    };
    let (mut cycle, logger) = if live {
        monitored_cycle(&s, transport)
    } else {
        paper_cycle(&s, transport)
    };
    let mut run = |k: u64| assert!(run_cycle(&mut cycle, k).0, "a frame every cycle");
    // Warm-up: 1 000 cycles (past the start-up transient of the law).
    for k in 0..1_000 {
        run(k);
    }
    let before = calls();
    // 10 000 cycles: t = 1 … 11 s, through the attacks that start at 5 s.
    for k in 1_000..11_000 {
        run(k);
    }
    let allocations = calls() - before;
    assert_eq!(cycle.counts().law_steps, 11_000, "every cycle ran the law");
    assert_eq!(cycle.counts().frames_ok, 11_000);
    assert!(cycle.diverged().is_none());
    assert_eq!(
        allocations, 0,
        "the firmware cycle allocated {allocations} times"
    );
    drop(cycle);
    logger.join().unwrap();
    if live {
        // The logger drained every record before it returned.
        let batches = 11_000 / controller::live::LIVE_BATCH as u64;
        assert!(
            LIVE_RECORDS.load(Ordering::Relaxed) >= batches,
            "a Live record every LIVE_BATCH cycles"
        );
    }
}

/// Agent dg2's side of the wire, in-process: the plant with the other DGs' rates zero, a
/// frame of DG 2 alone (seq, t_sim, echo, its six values), and after each period the
/// messages of dg2's in-neighbours dg1 and dg3 into its inbox, as their agents would publish
/// them.
struct AgentTransport {
    inner: PlantTransport,
    inbox: InboxTx,
}

impl Transport for AgentTransport {
    fn recv_latest(&mut self, now_ns: u64, values: &mut [f64]) -> Option<Received<'_>> {
        let p = &mut self.inner;
        if !std::mem::take(&mut p.pending) {
            return None;
        }
        let m = p.meas[1];
        values[..9].copy_from_slice(&[
            p.seq as f64,
            p.k as f64 * p.period,
            p.echo,
            m.omega,
            m.v_od,
            m.p,
            m.q,
            m.omega_n,
            m.v_n,
        ]);
        for j in [0usize, 2] {
            self.inbox.deliver(StateMsg {
                from: j as u16,
                k: p.k,
                t_s: p.k as f64 * p.period,
                omega_n: p.meas[j].omega_n,
                v_n: p.meas[j].v_n,
            });
        }
        let _ = now_ns;
        p.stats.received_ok += 1;
        p.rx_len = Format::OpalAsyncIp
            .encode(p.seq, 0, &values[..9], &mut p.rx_bytes)
            .ok()?;
        Some(Received {
            header: Header {
                seq: Some(p.seq),
                count: 9,
                source: 0,
                ts: None,
                messages: 1,
            },
            bytes: &p.rx_bytes[..p.rx_len],
        })
    }

    fn sent_bytes(&self) -> &[u8] {
        self.inner.sent_bytes()
    }

    fn send_at(&mut self, seq: u32, values: &[f64], now_ns: u64) -> SendOutcome {
        // Controller frame of one DG: seq, echo_seq, u_f, u_v, mode → DG 2's rates.
        let mut full = [0.0; 11];
        full[0] = values[0];
        full[1] = values[1];
        full[4] = values[2];
        full[5] = values[3];
        full[10] = values[4];
        self.inner.send_at(seq, &full, now_ns)
    }

    fn stats(&self) -> LinkStats {
        self.inner.stats
    }

    fn format(&self) -> Format {
        Format::OpalAsyncIp
    }
}

#[test]
fn an_agents_cycle_allocates_nothing() {
    assert_installed();
    let s = Scenario::paper();
    let plant = Plant::new(&s.plant).unwrap();
    let mut meas = [DgMeasurement::default(); 4];
    plant.measure(&mut meas);
    let ex = exchange();
    let graph = Graph::new(&s.graph).unwrap();
    let neighbours = Neighbours::new(
        &graph,
        1,
        AgeBounds {
            period_s: s.period_s(),
            stale_after_periods: 2,
            drop_after_periods: 50,
        },
        ex.inbox_rx,
        ex.outbox,
        &[],
    )
    .unwrap();
    let transport = AgentTransport {
        inner: PlantTransport {
            plant,
            attack: s.build_attack(),
            period: s.period_s(),
            k: 0,
            seq: 0,
            echo: -1.0,
            meas,
            mu: [(0.0, 0.0); 4],
            u_f: [0.0; 4],
            u_v: [0.0; 4],
            pending: true,
            stats: LinkStats::default(),
            rx_bytes: [0; 520],
            rx_len: 0,
            tx_bytes: [0; 520],
            tx_len: 0,
        },
        inbox: ex.inbox_tx,
    };
    let role = AgentRole {
        index: 1,
        neighbours,
    };
    let (mut cycle, logger) = agent_cycle(&s, transport, role);
    let mut run = |k: u64| assert!(run_cycle(&mut cycle, k).0, "a frame every cycle");
    for k in 0..1_000 {
        run(k);
    }
    let before = calls();
    for k in 1_000..11_000 {
        run(k);
    }
    let allocations = calls() - before;
    assert_eq!(cycle.counts().law_steps, 11_000, "every cycle ran the law");
    let report = cycle.neighbour_report().unwrap();
    // Both neighbours were heard every period: fresh once, never stale after.
    for (dg, c, _) in &report.neighbours {
        assert_eq!((c.fresh_events, c.stale_events), (1, 0), "dg{dg}: {c:?}");
        assert_eq!(c.accepted, 11_000, "dg{dg}");
    }
    assert_eq!(
        allocations, 0,
        "the agent's cycle allocated {allocations} times"
    );
    drop(cycle);
    logger.join().unwrap();
}
