//! The end of a lockstep agent's run (`docs/distributed.md`, "Scale": the 64-agent run that did
//! not end). Its neighbours need its state of the last period to step theirs; a message the
//! middleware dropped is sent again on the agent's next timeouts, but only while the agent is
//! there. So after its last law step a lockstep agent stays — republishing that state and
//! resending its last frame on its timeouts — until the plant answers its last frame, which the
//! twin does only once every port has sent its frame for the last period, i.e. once every
//! neighbour has stepped on it. Here agent dg2 of the paper graph against an in-process twin
//! that withholds that answer, as while another agent is still waiting.
mod common;

use common::{lockstep_agent_cycle, run_cycle};
use controller::executor::CycleControl;
use controller::firmware::{mode, AgentRole};
use controller::graph::Graph;
use controller::neighbour::{exchange, AgeBounds, InboxTx, Neighbours, StateMsg};
use hil_bridge::link::{LinkStats, Received, SendOutcome, Transport};
use hil_bridge::wire::{Format, Header};
use plant_model::{DgMeasurement, Plant};
use resync::scenario::Scenario;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// The lockstep twin's port of DG 2 (index 1), in-process: frames of DG 2 alone (seq, t_sim,
/// echo, six values) at the plant's steady measurement, plant time k·period. A run frame is
/// answered with period k + 1 while `k + 1 <= answer_up_to` (the other ports were ready), and
/// otherwise held; a repeated frame is answered with the last reply, as `op5650-emu` does.
/// Each new period's frame comes with dg1's and dg3's messages of that period in dg2's inbox.
struct Twin {
    meas: [DgMeasurement; 4],
    period: f64,
    k: u64,
    /// Set by the test: the periods the other ports are ready for.
    answer_up_to: Arc<AtomicU64>,
    /// A run frame taken but not answered yet (the other ports not ready).
    held: bool,
    seq: u32,
    echo: f64,
    last_ctrl_seq: Option<u32>,
    pending: bool,
    inbox: InboxTx,
    stats: LinkStats,
    rx_bytes: [u8; 520],
    rx_len: usize,
    tx_bytes: [u8; 520],
    tx_len: usize,
}

impl Twin {
    /// Period k + 1, answered (every port was ready for period k).
    fn advance(&mut self) {
        self.held = false;
        self.k += 1;
        self.seq += 1;
        self.pending = true;
        self.deliver_neighbours();
    }

    fn deliver_neighbours(&self) {
        for j in [0usize, 2] {
            self.inbox.deliver(StateMsg {
                from: j as u16,
                k: self.k,
                t_s: self.k as f64 * self.period,
                omega_n: self.meas[j].omega_n,
                v_n: self.meas[j].v_n,
            });
        }
    }

    /// A held frame is answered once the other ports are ready.
    fn answer_if_ready(&mut self) {
        if self.held && self.k < self.answer_up_to.load(Ordering::Relaxed) {
            self.advance();
        }
    }
}

impl Transport for Twin {
    fn recv_latest(&mut self, _now_ns: u64, values: &mut [f64]) -> Option<Received<'_>> {
        self.answer_if_ready();
        if !std::mem::take(&mut self.pending) {
            return None;
        }
        let m = self.meas[1];
        values[..9].copy_from_slice(&[
            self.seq as f64,
            self.k as f64 * self.period,
            self.echo,
            m.omega,
            m.v_od,
            m.p,
            m.q,
            m.omega_n,
            m.v_n,
        ]);
        self.stats.received_ok += 1;
        self.rx_len = Format::OpalAsyncIp
            .encode(self.seq, 0, &values[..9], &mut self.rx_bytes)
            .ok()?;
        Some(Received {
            header: Header {
                seq: Some(self.seq),
                count: 9,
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
        // Controller frame of one DG: seq, echo_seq, u_f, u_v, mode.
        self.tx_len = Format::OpalAsyncIp
            .encode(seq, 0, values, &mut self.tx_bytes)
            .unwrap_or(0);
        self.stats.sent += 1;
        if self.last_ctrl_seq == Some(seq) || values[4] == mode::SYNC {
            // A repeat (or a sync): the last reply again, not advanced.
            self.pending = true;
        } else {
            self.last_ctrl_seq = Some(seq);
            self.echo = values[0];
            self.held = true;
            self.answer_if_ready();
        }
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
fn a_lockstep_agent_stays_republishing_until_the_plant_answers_its_last_frame() {
    const STEPS: u64 = 5;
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
    let up_to = Arc::new(AtomicU64::new(STEPS - 1));
    let twin = Twin {
        meas,
        period: s.period_s(),
        k: 0,
        // Periods 0 … STEPS − 1 are served; the answer to the last step's frame is held.
        answer_up_to: up_to.clone(),
        held: false,
        seq: 0,
        echo: -1.0,
        last_ctrl_seq: None,
        pending: true,
        inbox: ex.inbox_tx,
        stats: LinkStats::default(),
        rx_bytes: [0; 520],
        rx_len: 0,
        tx_bytes: [0; 520],
        tx_len: 0,
    };
    twin.deliver_neighbours();
    let role = AgentRole {
        index: 1,
        neighbours,
    };
    let (mut cycle, logger) = lockstep_agent_cycle(&s, twin, role, STEPS);
    let outbox = ex.outbox_rx;
    let published = |outbox: &controller::neighbour::OutboxRx| {
        let mut ks = Vec::new();
        while let Ok(Some(m)) = outbox.next(Duration::ZERO) {
            assert_eq!(m.from, 1);
            ks.push(m.k);
        }
        ks
    };
    let mut c = 0;
    for k in 0..STEPS {
        let (got, ctl) = run_cycle(&mut cycle, c);
        c += 1;
        assert!(got, "period {k}: a frame");
        assert_eq!(ctl, CycleControl::Continue, "period {k}");
    }
    assert_eq!(cycle.counts().law_steps, STEPS, "every period stepped");
    // Its state of each period, published as the frame came.
    assert_eq!(published(&outbox), (0..STEPS).collect::<Vec<_>>());

    // Past its last step, the plant's answer held: the agent stays, and on its timeouts (the
    // 1st, 2nd, 4th, 8th … in a row, the resends' back-off) its last state goes out again and
    // its last frame too (answered with the last reply, which moves nothing on but is
    // published as it comes, as every frame is).
    let (mut lingered, mut again) = (0, Vec::new());
    while again.len() < 4 {
        assert!(lingered < 100, "republished {again:?} in {lingered} cycles");
        let (_, ctl) = run_cycle(&mut cycle, c);
        c += 1;
        lingered += 1;
        assert_eq!(ctl, CycleControl::Continue, "the agent is still there");
        again.extend(published(&outbox));
    }
    assert_eq!(again, vec![STEPS - 1; 4], "its last state, again");
    let n = cycle.counts();
    assert!(n.resends >= 2, "its last frame, again: {n:?}");
    assert!(n.repeated_frames >= 1, "the last reply again: {n:?}");
    assert_eq!(n.law_steps, STEPS, "no step past the last");
    assert_eq!(n.finishing_cycles, lingered);

    // Every port has sent its last frame: the answer comes and the agent ends, on it.
    up_to.store(STEPS, Ordering::Relaxed);
    let (got, ctl) = run_cycle(&mut cycle, c);
    assert!(got, "the answer to the last frame");
    assert_eq!(ctl, CycleControl::Stop);
    assert_eq!(cycle.stopped_reason(), Some("duration"));
    assert_eq!(cycle.counts().law_steps, STEPS);
    assert_eq!(cycle.counts().finishing_cycles, lingered + 1);
    drop(cycle);
    logger.join().unwrap();
}
