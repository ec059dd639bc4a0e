//! One block of one row of `resync bench mesh`: agent A's cycle steps its law and publishes
//! `n` messages, one a period, and agent B's cycle takes them, time-stamping each arrival.
//!
//! - **A** is the executor of `resync run` in periodic mode ([`Executor::run_periodic`], the
//!   bench's priority and CPU): each cycle steps the paper law for one agent
//!   ([`AgentWork`]: [`Law::step_agent`], eqs 20–21 for DG 2), stores a clock read, then
//!   calls [`Outbox::publish`] (the real RT-side call). The executor's wake-up and compute
//!   histograms of A are kept per block: on the `none` row (no exchange, B not running) they
//!   are the baseline the exchange's rows are compared with.
//! - **B** runs on the other CPU, SCHED_OTHER. It polls its source, yielding between looks
//!   (`sched_yield`: a middleware thread woken on B's CPU runs at once instead of waiting for
//!   B's time slice to end; a SCHED_FIFO poller would starve it until the load balancer moved
//!   it, measured as multi-ms tails on both rows), and once it has the latest message sleeps
//!   until `window` before the next is due (A's last publication + one period), so it polls
//!   around each arrival without spinning the whole period. An arrival B was not already
//!   polling for (it woke after A published) is counted as `receiver_late`: its latency may
//!   include B's own wake-up.
//!
//! Latency = B's clock read after the poll that returned message k − A's clock read before
//! publishing k: one process, one `CLOCK_MONOTONIC`.

use super::meshrow::Row;
use controller::executor::{CycleControl, Executor, Timing};
use controller::law::{Law, ALL_NEIGHBOURS};
use controller::neighbour::StateMsg;
use controller::rtsys::{self, RtReport, RtRequest};
use controller::time::MonotonicClock;
use hdrhistogram::Histogram;
use hil_bridge::signals::DgMeasurement;
use std::sync::atomic::{AtomicU64, Ordering};

/// How long after A's last publication B waits for stragglers before counting them lost.
const GRACE_NS: u64 = 200_000_000;

/// How one block is run.
pub(super) struct Pace {
    /// A's executor timing (period, spin).
    pub(super) timing: Timing,
    /// A's real-time requests.
    pub(super) a_rt: RtRequest,
    /// B's real-time requests.
    pub(super) b_rt: RtRequest,
    /// B starts polling this long before a message is due.
    pub(super) window_ns: u64,
}

/// The work of an agent's cycle besides the exchange: one step of the paper's resilient law
/// for DG 2 ([`Law::step_agent`], eqs 20–21, the paper graph's neighbours DG 1 and DG 3) on
/// measurements that move a little each period, so every row's cycle computes the same.
pub(super) struct AgentWork {
    law: Law,
    meas: Vec<DgMeasurement>,
    rates: Vec<(f64, f64)>,
    dt: f64,
    k: u64,
}

impl AgentWork {
    /// The paper scenario's law, its four DGs near their operating point, `dt` one period.
    pub(super) fn paper(dt: f64) -> AgentWork {
        let law = crate::scenario::Scenario::paper().build_law();
        let meas = (0..4)
            .map(|i| DgMeasurement {
                omega: 2.0 * std::f64::consts::PI * 60.0,
                v_od: 338.0 + i as f64,
                p: 2.0e3,
                q: 1.0e3,
                omega_n: 2.0 * std::f64::consts::PI * 60.05,
                v_n: 345.0,
            })
            .collect();
        AgentWork {
            law,
            meas,
            rates: vec![(0.0, 0.0); 4],
            dt,
            k: 0,
        }
    }

    /// One law step of agent 2, its message for the neighbours. O(the agent's neighbours), no
    /// allocation.
    fn step(&mut self) -> StateMsg {
        let t = self.k as f64 * self.dt;
        // A small wobble, so the law never sits on a fixed point.
        let w = 0.01 * (self.k % 97) as f64;
        for m in &mut self.meas {
            m.v_od += if self.k % 2 == 0 { w } else { -w };
        }
        self.law
            .step_agent(1, t, self.dt, &self.meas, ALL_NEIGHBOURS, &mut self.rates);
        self.k += 1;
        let (mut omega_n, mut v_n) = (self.meas[1].omega_n, self.meas[1].v_n);
        omega_n += self.rates[1].0 * self.dt;
        v_n += self.rates[1].1 * self.dt;
        StateMsg {
            from: 1,
            k: self.k,
            t_s: t,
            omega_n,
            v_n,
        }
    }
}

/// What one block measured.
pub(super) struct BlockRun {
    /// Latency of each message received, by message (0: not received), ns.
    pub(super) latency_ns: Vec<u64>,
    /// Messages A published (fewer than asked when SIGINT/SIGTERM stopped it).
    pub(super) published: usize,
    /// Arrivals B was not polling for already.
    pub(super) receiver_late: u64,
    /// Messages of earlier blocks that arrived during this one (ignored).
    pub(super) stale: u64,
    /// A's skipped deadlines.
    pub(super) overruns: u64,
    /// What the kernel granted A and B (B: `None` on the `none` row).
    pub(super) a_rt: RtReport,
    pub(super) b_rt: Option<RtReport>,
    /// A's wake-up latency and compute time per cycle, ns (the executor's own histograms).
    pub(super) a_wake: Histogram<u64>,
    pub(super) a_compute: Histogram<u64>,
}

/// Runs one block on `row` (`None`: A's cycle alone, no exchange): messages k = `base` ..
/// `base + n`.
pub(super) fn run_block(
    row: Option<&Row>,
    work: &mut AgentWork,
    base: u64,
    n: usize,
    p: &Pace,
) -> anyhow::Result<BlockRun> {
    anyhow::ensure!(n > 0, "an empty block");
    if let Some(row) = row {
        row.source.drain();
    }
    let sent: Vec<AtomicU64> = (0..n).map(|_| AtomicU64::new(0)).collect();
    // A's end (clock), 0 while it runs.
    let a_end = AtomicU64::new(0);
    std::thread::scope(|s| {
        let a = std::thread::Builder::new()
            .name("bench-mesh-a".into())
            .spawn_scoped(s, || {
                let rt = rtsys::apply(&p.a_rt);
                let mut ex = Executor::with_timing(p.timing.for_rt(&rt), MonotonicClock);
                let mut i = 0usize;
                let mut cycle = |_: &controller::time::Tick| {
                    let stepped = work.step();
                    let m = StateMsg {
                        from: 0,
                        k: base + i as u64,
                        ..stepped
                    };
                    sent[i].store(rtsys::monotonic_ns(), Ordering::Release);
                    if let Some(row) = row {
                        row.outbox.publish(m);
                    }
                    i += 1;
                    if i == n {
                        CycleControl::Stop
                    } else {
                        CycleControl::Continue
                    }
                };
                ex.run_periodic(&mut cycle, rtsys::shutdown_flag());
                a_end.store(rtsys::monotonic_ns(), Ordering::Release);
                let st = ex.stats();
                (
                    rt,
                    st.overruns(),
                    i,
                    st.wake_histogram().clone(),
                    st.compute_histogram().clone(),
                )
            })?;
        let b = row
            .map(|row| {
                std::thread::Builder::new()
                    .name("bench-mesh-b".into())
                    .spawn_scoped(s, || receive(row, base, &sent, &a_end, p))
            })
            .transpose()?;
        let (a_rt, overruns, published, a_wake, a_compute) = a
            .join()
            .map_err(|_| anyhow::anyhow!("A's cycle panicked"))?;
        let (latency_ns, receiver_late, stale, b_rt) = match b {
            Some(b) => {
                let (l, late, stale, rt) = b
                    .join()
                    .map_err(|_| anyhow::anyhow!("B's cycle panicked"))?;
                (l, late, stale, Some(rt))
            }
            None => (vec![0; n], 0, 0, None),
        };
        Ok(BlockRun {
            latency_ns,
            published,
            receiver_late,
            stale,
            overruns,
            a_rt,
            b_rt,
            a_wake,
            a_compute,
        })
    })
}

/// B's side of a block (see the module doc): latencies by message, late arrivals, stale ones,
/// and what the kernel granted.
fn receive(
    row: &Row,
    base: u64,
    sent: &[AtomicU64],
    a_end: &AtomicU64,
    p: &Pace,
) -> (Vec<u64>, u64, u64, RtReport) {
    let rt = rtsys::apply(&p.b_rt);
    let n = sent.len();
    let period_ns = p.timing.period.0;
    let mut latency = vec![0u64; n];
    let (mut seen, mut late, mut stale) = (0usize, 0u64, 0u64);
    // One past the latest message seen; when B last started polling.
    let mut next = 0usize;
    let mut polling_since = rtsys::monotonic_ns();
    while seen < n {
        if let Some(m) = row.source.poll() {
            let t1 = rtsys::monotonic_ns();
            let i = m.k.wrapping_sub(base) as usize;
            match (latency.get_mut(i), sent.get(i)) {
                (Some(l), Some(t0)) if *l == 0 => {
                    let t0 = t0.load(Ordering::Acquire);
                    *l = t1.saturating_sub(t0).max(1);
                    seen += 1;
                    late += u64::from(polling_since > t0);
                    next = next.max(i + 1);
                }
                _ => stale += 1,
            }
            continue;
        }
        let now = rtsys::monotonic_ns();
        let end = a_end.load(Ordering::Acquire);
        if end != 0 && now > end + GRACE_NS {
            break;
        }
        // The latest message seen, and the next not published yet: sleep until it is due.
        if next > 0 && next < n && sent[next].load(Ordering::Acquire) == 0 {
            let due = sent[next - 1].load(Ordering::Acquire) + period_ns;
            if now + p.window_ns < due {
                rtsys::sleep_until_ns(due - p.window_ns);
                polling_since = rtsys::monotonic_ns();
                continue;
            }
        }
        std::thread::yield_now();
    }
    (latency, late, stale, rt)
}
