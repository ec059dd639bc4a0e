//! The RTT probe: a [`Transport`] wrapped around the firmware's link that records, per frame,
//! the round trips and send delays the benches report, and can wait for each reply right after
//! the send (paced runs).

use super::stats::Samples;
use controller::firmware::MAX_VALUES;
use controller::rtsys;
use hil_bridge::link::{Received, SendOutcome, Transport, TransportWrapper};
use hil_bridge::signals::echoed_seq;
use hil_bridge::wire::Header;

/// Bytes of a received datagram the probe keeps (every firmware frame is ≤ 520 bytes).
const PROBE_MAX_BYTES: usize = 2048;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// A [`Transport`] around the firmware's link that records, per received frame, the round trip
/// the link measured from `echo_seq` (from the cycle start the firmware hands it to the clock
/// read that began the successful poll), the round trip from the moment of the actual send (a
/// clock read just before the send, to one just after the receive that returned the reply),
/// the delay between the cycle start and that send, and the time between successive receive
/// calls (in periodic mode: between successive cycle starts).
///
/// With `await_reply_ns` (paced runs, the firmware in periodic mode) it also polls the link
/// after each send, for at most that long, so the reply is seen when it lands rather than at
/// the next cycle start; the frame so taken is held and handed to the firmware at its next
/// receive, as if it had been read there. The firmware's own path is unchanged apart from
/// that early read. A few clock reads and relaxed stores per frame; no allocation, no lock.
pub(super) struct Probe<L: Transport> {
    inner: L,
    rec: Arc<ProbeSamples>,
    record_starts: bool,
    echo_slot: Option<usize>,
    /// Clock at the actual send, by `seq % 64`.
    sent_at: [(u32, u64); 64],
    rtt_seen: u64,
    prev: u64,
    /// Poll for the reply after each send for at most this long \[ns\]; `None`: do not wait.
    await_reply_ns: Option<u64>,
    /// The reply taken while waiting, not yet handed to the firmware.
    held: Option<Header>,
    /// Its values (capacity [`MAX_VALUES`]; emptied only while the wait writes into it).
    held_values: Box<[f64]>,
    /// The datagram `take` last returned, and the held reply's.
    bytes: Box<[u8]>,
    bytes_len: usize,
    held_bytes: Box<[u8]>,
    held_len: usize,
    /// Peer restarts as of the firmware's last receive, so one seen while waiting shows in the
    /// receive that hands the frame over (where the firmware compares before and after).
    restarts: u64,
}

pub(super) struct ProbeSamples {
    /// The firmware's own echo round trip (link statistics).
    pub(super) rtt: Arc<Samples>,
    /// Actual send → reply seen.
    pub(super) wire: Arc<Samples>,
    /// Cycle start → actual send.
    pub(super) pre_send: Arc<Samples>,
    /// Between successive receive calls.
    pub(super) starts: Arc<Samples>,
    /// Waits after a send that ended without a reply (`await_reply_ns` passed).
    pub(super) no_reply: AtomicU64,
}

impl ProbeSamples {
    pub(super) fn new(cap: usize, starts: bool) -> Arc<ProbeSamples> {
        Arc::new(ProbeSamples {
            rtt: Samples::new(cap),
            wire: Samples::new(cap),
            pre_send: Samples::new(cap),
            starts: Samples::new(if starts { cap } else { 0 }),
            no_reply: AtomicU64::new(0),
        })
    }
}

impl<L: Transport> Probe<L> {
    pub(super) fn new(
        inner: L,
        rec: Arc<ProbeSamples>,
        record_starts: bool,
        echo_slot: Option<usize>,
        await_reply_ns: Option<u64>,
    ) -> Self {
        let restarts = inner.peer_restarts();
        Probe {
            inner,
            rec,
            record_starts,
            echo_slot,
            sent_at: [(u32::MAX, 0); 64],
            rtt_seen: 0,
            prev: 0,
            await_reply_ns,
            held: None,
            held_values: vec![0.0; MAX_VALUES].into_boxed_slice(),
            bytes: vec![0u8; PROBE_MAX_BYTES].into_boxed_slice(),
            bytes_len: 0,
            held_bytes: vec![0u8; PROBE_MAX_BYTES].into_boxed_slice(),
            held_len: 0,
            restarts,
        }
    }

    /// One poll of the link; records the round trips of a reply it returns. O(datagrams
    /// queued), no allocation.
    fn take(&mut self, now_ns: u64, values: &mut [f64]) -> Option<Header> {
        let r = self.inner.recv_latest(now_ns, values)?;
        let h = r.header;
        let n = r.bytes.len().min(PROBE_MAX_BYTES);
        self.bytes[..n].copy_from_slice(&r.bytes[..n]);
        self.bytes_len = n;
        let seen = rtsys::monotonic_ns();
        let r = self.inner.stats().rtt;
        if r.samples != self.rtt_seen {
            self.rtt_seen = r.samples;
            self.rec.rtt.push(r.last_ns);
            if let Some(e) = self
                .echo_slot
                .and_then(|i| values.get(i))
                .and_then(|v| echoed_seq(*v))
            {
                let (seq, t) = self.sent_at[e as usize % 64];
                if seq == e {
                    self.rec.wire.push(seen.saturating_sub(t));
                }
            }
        }
        Some(h)
    }

    /// Polls (spinning) until a reply is taken into `held` or `wait_ns` after `from` passed.
    fn await_reply(&mut self, from: u64, wait_ns: u64) {
        let mut buf = std::mem::take(&mut self.held_values);
        let limit = from.saturating_add(wait_ns);
        loop {
            let now = rtsys::monotonic_ns();
            if let Some(h) = self.take(now, &mut buf) {
                self.held = Some(h);
                self.held_bytes[..self.bytes_len].copy_from_slice(&self.bytes[..self.bytes_len]);
                self.held_len = self.bytes_len;
                break;
            }
            if now >= limit {
                self.rec.no_reply.fetch_add(1, Ordering::Relaxed);
                break;
            }
            std::hint::spin_loop();
        }
        self.held_values = buf;
    }
}

impl<L: Transport> TransportWrapper for Probe<L> {
    type Inner = L;

    fn inner(&self) -> &L {
        &self.inner
    }

    fn inner_mut(&mut self) -> &mut L {
        &mut self.inner
    }

    fn recv_latest(&mut self, now_ns: u64, values: &mut [f64]) -> Option<Received<'_>> {
        if self.record_starts {
            if self.prev != 0 {
                self.rec.starts.push(now_ns.saturating_sub(self.prev));
            }
            self.prev = now_ns;
        }
        let h = match self.take(now_ns, values) {
            // Newer than a held reply, which is then superseded.
            Some(h) => {
                self.held = None;
                Some(h)
            }
            None => self.held.take().inspect(|h| {
                let n = h.count.min(values.len()).min(self.held_values.len());
                values[..n].copy_from_slice(&self.held_values[..n]);
                self.bytes[..self.held_len].copy_from_slice(&self.held_bytes[..self.held_len]);
                self.bytes_len = self.held_len;
            }),
        };
        self.restarts = self.inner.peer_restarts();
        Some(Received {
            header: h?,
            bytes: &self.bytes[..self.bytes_len],
        })
    }
    fn send_at(&mut self, seq: u32, values: &[f64], now_ns: u64) -> SendOutcome {
        let t = rtsys::monotonic_ns();
        self.sent_at[seq as usize % 64] = (seq, t);
        self.rec.pre_send.push(t.saturating_sub(now_ns));
        let out = self.inner.send_at(seq, values, now_ns);
        if let (Some(wait), SendOutcome::Sent(_)) = (self.await_reply_ns, &out) {
            self.await_reply(t, wait);
        }
        out
    }
    fn peer_restarts(&self) -> u64 {
        self.restarts
    }
}
