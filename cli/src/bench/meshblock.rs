//! One block of one row of `resync bench mesh`: agent A's cycle publishes `n` messages, one a
//! period, and agent B's cycle takes them, time-stamping each arrival.
//!
//! - **A** is the executor of `resync run` in periodic mode ([`Executor::run_periodic`], the
//!   bench's priority and CPU): each cycle stores a clock read, then calls
//!   [`Outbox::publish`] (the real RT-side call).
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
use controller::neighbour::StateMsg;
use controller::rtsys::{self, RtReport, RtRequest};
use controller::time::MonotonicClock;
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
    /// What the kernel granted A and B.
    pub(super) a_rt: RtReport,
    pub(super) b_rt: RtReport,
}

/// Runs one block on `row`: messages k = `base` .. `base + n`.
pub(super) fn run_block(row: &Row, base: u64, n: usize, p: &Pace) -> anyhow::Result<BlockRun> {
    anyhow::ensure!(n > 0, "an empty block");
    row.source.drain();
    let sent: Vec<AtomicU64> = (0..n).map(|_| AtomicU64::new(0)).collect();
    // A's end (clock), 0 while it runs.
    let a_end = AtomicU64::new(0);
    let period_ns = p.timing.period.0;
    std::thread::scope(|s| {
        let a = std::thread::Builder::new()
            .name("bench-mesh-a".into())
            .spawn_scoped(s, || {
                let rt = rtsys::apply(&p.a_rt);
                let mut ex = Executor::with_timing(p.timing.for_rt(&rt), MonotonicClock);
                let mut i = 0usize;
                let mut cycle = |_: &controller::time::Tick| {
                    let m = StateMsg {
                        from: 0,
                        k: base + i as u64,
                        t_s: i as f64 * period_ns as f64 * 1e-9,
                        omega_n: 314.159,
                        v_n: 340.0,
                    };
                    sent[i].store(rtsys::monotonic_ns(), Ordering::Release);
                    row.outbox.publish(m);
                    i += 1;
                    if i == n {
                        CycleControl::Stop
                    } else {
                        CycleControl::Continue
                    }
                };
                ex.run_periodic(&mut cycle, rtsys::shutdown_flag());
                a_end.store(rtsys::monotonic_ns(), Ordering::Release);
                (rt, ex.stats().overruns(), i)
            })?;
        let b = std::thread::Builder::new()
            .name("bench-mesh-b".into())
            .spawn_scoped(s, || receive(row, base, &sent, &a_end, p))?;
        let (a_rt, overruns, published) = a
            .join()
            .map_err(|_| anyhow::anyhow!("A's cycle panicked"))?;
        let (latency_ns, receiver_late, stale, b_rt) = b
            .join()
            .map_err(|_| anyhow::anyhow!("B's cycle panicked"))?;
        Ok(BlockRun {
            latency_ns,
            published,
            receiver_late,
            stale,
            overruns,
            a_rt,
            b_rt,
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
