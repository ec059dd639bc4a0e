//! [`FaultyTransport`]: the wrapper that puts the faults on a [`Transport`], both directions,
//! and hands received frames on as the link does (only the newest due, by sequence number).

use super::fate::{judge, Datagram, Draws, Fate};
use super::queue::{DelayQueue, FAULT_MAX_BYTES, FAULT_MAX_VALUES};
use super::spec::FaultSpec;
use super::stats::{FaultSpecSummary, FaultStats};
use crate::link::{Received, SendOutcome, Transport};
use crate::seq::SeqTracker;
use crate::signals::slot_u32;
use crate::wire::{Format, Header};
use resync_rng::SplitMix64;

/// The fault-injecting wrapper (see the module doc).
#[derive(Debug)]
pub struct FaultyTransport<T: Transport> {
    inner: T,
    spec: FaultSpec,
    rng_tx: SplitMix64,
    rng_rx: SplitMix64,
    stats: FaultStats,
    tx_q: DelayQueue,
    rx_q: DelayQueue,
    tracker: SeqTracker,
    /// Slot of the sequence number in `raw` frames.
    seq_slot: usize,
    /// The datagram being judged.
    bytes: Box<[u8]>,
    /// The frame handed on by the last `recv_latest`, as delivered.
    rx_bytes: Box<[u8]>,
    rx_len: usize,
    /// The last frame sent, as offered (before the tx faults).
    offered: Box<[u8]>,
    offered_len: usize,
    scratch: Box<[f64]>,
}

impl<T: Transport> FaultyTransport<T> {
    /// Wraps `inner`; allocates the queues and scratch once.
    pub fn new(inner: T, spec: FaultSpec) -> FaultyTransport<T> {
        FaultyTransport {
            inner,
            spec,
            rng_tx: SplitMix64::new(spec.seed ^ 0x7478_7478_7478_7478),
            rng_rx: SplitMix64::new(spec.seed ^ 0x7278_7278_7278_7278),
            stats: FaultStats {
                seed: spec.seed,
                spec: Some(FaultSpecSummary {
                    tx: spec.tx,
                    rx: spec.rx,
                }),
                ..FaultStats::default()
            },
            tx_q: DelayQueue::new(),
            rx_q: DelayQueue::new(),
            tracker: SeqTracker::default(),
            seq_slot: 0,
            bytes: vec![0u8; FAULT_MAX_BYTES].into_boxed_slice(),
            rx_bytes: vec![0u8; FAULT_MAX_BYTES].into_boxed_slice(),
            rx_len: 0,
            offered: vec![0u8; FAULT_MAX_BYTES].into_boxed_slice(),
            offered_len: 0,
            scratch: vec![0f64; FAULT_MAX_VALUES].into_boxed_slice(),
        }
    }

    /// For `raw` frames (no header sequence): the slot of `seq` (default 0).
    pub fn with_seq_slot(mut self, slot: usize) -> Self {
        self.seq_slot = slot;
        self
    }

    /// The wrapped transport.
    pub fn inner(&self) -> &T {
        &self.inner
    }

    /// The wrapped transport, mutably.
    pub fn inner_mut(&mut self) -> &mut T {
        &mut self.inner
    }

    /// The injector's counters.
    pub fn faults(&self) -> FaultStats {
        let mut s = self.stats;
        s.tx.queued = self.tx_q.queued();
        s.rx.queued = self.rx_q.queued();
        s
    }

    fn elapsed(&mut self, now_ns: u64) -> u64 {
        let t0 = *self.stats.t0_ns.get_or_insert(now_ns);
        now_ns.saturating_sub(t0)
    }

    /// Sends every tx datagram due at `now_ns`. O(queued × values).
    fn flush_tx(&mut self, now_ns: u64) {
        while let Some(i) = self.tx_q.due(now_ns) {
            let s = self.tx_q.take(i);
            self.stats.tx.released += 1;
            let _ = self.inner.send_at(s.seq, &s.values[..s.len], now_ns);
        }
    }

    /// The frame sent past the injector untouched is the wrapped transport's.
    fn note_offered_from_inner(&mut self) {
        let b = self.inner.sent_bytes();
        let n = b.len().min(FAULT_MAX_BYTES);
        self.offered[..n].copy_from_slice(&b[..n]);
        self.offered_len = n;
    }

    fn seq_of(&self, h: &Header, values: &[f64]) -> Option<u32> {
        h.seq.or_else(|| {
            matches!(self.inner.format(), Format::Raw { .. })
                .then(|| values.get(self.seq_slot).map(|v| slot_u32(*v)))
                .flatten()
        })
    }
}

impl<T: Transport> crate::link::TransportWrapper for FaultyTransport<T> {
    type Inner = T;

    fn inner(&self) -> &T {
        &self.inner
    }

    fn inner_mut(&mut self) -> &mut T {
        &mut self.inner
    }

    /// Takes what the wrapped transport received, injects the rx faults (on its bytes, decoded
    /// again by the wrapped transport's codec), then hands on the newest frame due with its
    /// bytes as delivered. O(queue × values), no allocation.
    fn recv_latest(&mut self, now_ns: u64, values: &mut [f64]) -> Option<Received<'_>> {
        let t = self.elapsed(now_ns);
        self.flush_tx(now_ns);
        let cap = values.len().min(FAULT_MAX_VALUES);
        let got = self
            .inner
            .recv_latest(now_ns, &mut self.scratch[..cap])
            .map(|r| {
                let n = r.bytes.len().min(FAULT_MAX_BYTES);
                self.bytes[..n].copy_from_slice(&r.bytes[..n]);
                (r.header, n)
            });
        if let Some((mut h, mut blen)) = got {
            if h.count > FAULT_MAX_VALUES || values.len() > FAULT_MAX_VALUES {
                // Cannot be queued: hand it on untouched.
                self.stats.rx.oversize += 1;
                let n = h.count.min(values.len()).min(cap);
                values[..n].copy_from_slice(&self.scratch[..n]);
                self.rx_bytes[..blen].copy_from_slice(&self.bytes[..blen]);
                self.rx_len = blen;
                return Some(Received {
                    header: h,
                    bytes: &self.rx_bytes[..blen],
                });
            }
            let d = Draws::take(&mut self.rng_rx);
            let in_cut = self.spec.rx.in_cut(t);
            let inner = &self.inner;
            let fate = judge(
                &self.spec.rx,
                &mut self.stats.rx,
                &d,
                in_cut,
                Datagram {
                    bytes: &mut self.bytes,
                    len: &mut blen,
                    values: &mut self.scratch[..cap],
                    header: &mut h,
                    decode: |b: &[u8], v: &mut [f64]| inner.decode(b, v),
                },
            );
            if let Fate::Go { delays } = fate {
                let count = h.count.min(cap);
                let seq = self.seq_of(&h, &self.scratch[..count]).unwrap_or(0);
                for dl in delays.into_iter().flatten() {
                    let (v, b) = (&self.scratch[..count], &self.bytes[..blen]);
                    if !self.rx_q.push(now_ns + dl, seq, h, v, b) {
                        self.stats.rx.queue_full += 1;
                    }
                }
            }
        }
        let mut best = None;
        while let Some(i) = self.rx_q.due(now_ns) {
            let s = self.rx_q.take(i);
            self.stats.rx.released += 1;
            let newest = match self.seq_of(&s.header, &s.values[..s.len]) {
                Some(q) => self.tracker.observe(q).is_newest(),
                None => true,
            };
            if !newest {
                self.stats.rx.released_old += 1;
                continue;
            }
            if best.is_some() {
                self.stats.rx.superseded += 1;
            }
            let n = s.len.min(values.len());
            values[..n].copy_from_slice(&s.values[..n]);
            self.rx_bytes[..s.blen].copy_from_slice(&s.bytes[..s.blen]);
            self.rx_len = s.blen;
            best = Some(s.header);
        }
        Some(Received {
            header: best?,
            bytes: &self.rx_bytes[..self.rx_len],
        })
    }

    /// Injects the tx faults: a datagram lost, cut or refused after damage is reported
    /// [`SendOutcome::Sent`] (it left this end; the network lost it). O(queue × values).
    fn send_at(&mut self, seq: u32, values: &[f64], now_ns: u64) -> SendOutcome {
        let t = self.elapsed(now_ns);
        self.flush_tx(now_ns);
        let n = values.len();
        if n > FAULT_MAX_VALUES {
            self.stats.tx.oversize += 1;
            let out = self.inner.send_at(seq, values, now_ns);
            self.note_offered_from_inner();
            return out;
        }
        let Ok(wire_len) = self.inner.encode(seq, values, now_ns, &mut self.bytes) else {
            // The wrapped transport counts the encoder's refusal.
            let out = self.inner.send_at(seq, values, now_ns);
            self.note_offered_from_inner();
            return out;
        };
        self.offered[..wire_len].copy_from_slice(&self.bytes[..wire_len]);
        self.offered_len = wire_len;
        let d = Draws::take(&mut self.rng_tx);
        let in_cut = self.spec.tx.in_cut(t);
        self.scratch[..n].copy_from_slice(values);
        let mut h = Header {
            seq: Some(seq),
            count: n,
            source: 0,
            ts: None,
            messages: 1,
        };
        let mut blen = wire_len;
        let format = self.inner.format();
        let fate = judge(
            &self.spec.tx,
            &mut self.stats.tx,
            &d,
            in_cut,
            Datagram {
                bytes: &mut self.bytes,
                len: &mut blen,
                values: &mut self.scratch[..n],
                header: &mut h,
                decode: |b: &[u8], v: &mut [f64]| format.decode(b, v),
            },
        );
        let mut outcome = SendOutcome::Sent(wire_len);
        if let Fate::Go { delays } = fate {
            let count = h.count.min(n);
            let seq = h.seq.unwrap_or(seq);
            for dl in delays.into_iter().flatten() {
                if dl == 0 {
                    self.stats.tx.released += 1;
                    outcome = self.inner.send_at(seq, &self.scratch[..count], now_ns);
                } else {
                    let (v, b) = (&self.scratch[..count], &self.bytes[..blen]);
                    if !self.tx_q.push(now_ns + dl, seq, h, v, b) {
                        self.stats.tx.queue_full += 1;
                    }
                }
            }
        }
        outcome
    }

    fn sent_bytes(&self) -> &[u8] {
        &self.offered[..self.offered_len]
    }

    fn fault_stats(&self) -> Option<FaultStats> {
        Some(self.faults())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::LinkStats;

    /// A transport that records what is sent and serves a scripted receive queue.
    struct Mock {
        sent: Vec<(u32, Vec<f64>)>,
        inbox: std::collections::VecDeque<(u32, Vec<f64>)>,
        stats: LinkStats,
        rx: [u8; 1024],
    }

    impl Mock {
        fn new() -> Mock {
            Mock {
                sent: vec![],
                inbox: Default::default(),
                stats: LinkStats::new(1024, true),
                rx: [0; 1024],
            }
        }
    }

    impl Transport for Mock {
        fn recv_latest(&mut self, _now: u64, values: &mut [f64]) -> Option<Received<'_>> {
            let (seq, v) = self.inbox.pop_front()?;
            values[..v.len()].copy_from_slice(&v);
            let n = Format::OpalAsyncIp
                .encode(seq, 0, &v, &mut self.rx)
                .unwrap();
            Some(Received {
                header: Header {
                    seq: Some(seq),
                    count: v.len(),
                    source: 0,
                    ts: None,
                    messages: 1,
                },
                bytes: &self.rx[..n],
            })
        }
        fn send_at(&mut self, seq: u32, values: &[f64], _now: u64) -> SendOutcome {
            self.sent.push((seq, values.to_vec()));
            SendOutcome::Sent(8 + 8 * values.len())
        }
        fn sent_bytes(&self) -> &[u8] {
            &[]
        }
        fn stats(&self) -> LinkStats {
            self.stats
        }
        fn format(&self) -> Format {
            Format::OpalAsyncIp
        }
    }

    #[test]
    fn clean_spec_passes_everything_in_order() {
        let mut f = FaultyTransport::new(Mock::new(), FaultSpec::clean());
        let mut v = [0.0; 8];
        for k in 0..100u32 {
            f.inner_mut().inbox.push_back((k, vec![k as f64, 1.0]));
            let r = f.recv_latest(u64::from(k) * 1000, &mut v).unwrap();
            assert_eq!(r.header.seq, Some(k));
            // The bytes handed on are the frame as received.
            let mut back = [0.0; 8];
            let h = Format::OpalAsyncIp.decode(r.bytes, &mut back).unwrap();
            assert_eq!((h.seq, back[0]), (Some(k), k as f64));
            assert_eq!(v[0], k as f64);
            f.send_at(k, &[1.0, 2.0, 3.0], u64::from(k) * 1000);
        }
        assert_eq!(f.inner().sent.len(), 100);
        let s = f.faults();
        assert_eq!((s.rx.released, s.tx.released), (100, 100));
        assert_eq!(s.rx.injected() + s.tx.injected(), 0);
        assert!(s.rx.balanced() && s.tx.balanced());
    }

    type Run = (FaultStats, Vec<(u32, Vec<f64>)>, Vec<u32>);

    fn run(spec: &str, n: u32) -> Run {
        let mut f = FaultyTransport::new(Mock::new(), spec.parse().unwrap());
        let mut v = [0.0; 8];
        let mut got = vec![];
        for k in 0..n {
            let now = u64::from(k) * 1_000_000;
            f.inner_mut()
                .inbox
                .push_back((k, vec![k as f64, 350.0, 60.0]));
            if let Some(r) = f.recv_latest(now, &mut v) {
                got.push(r.header.seq.unwrap());
            }
            f.send_at(k, &[k as f64, 0.5, 1.0], now);
        }
        // Drain the queues.
        for k in n..n + 2000 {
            if let Some(r) = f.recv_latest(u64::from(k) * 1_000_000, &mut v) {
                got.push(r.header.seq.unwrap());
            }
        }
        (f.faults(), f.inner.sent, got)
    }

    #[test]
    fn faults_are_counted_balanced_and_deterministic() {
        let spec =
            "loss=0.1,dup=0.05,reorder=0.05,jitter-us=2000,corrupt=0.02,truncate=0.02,seed=7";
        let (a, sent_a, got_a) = run(spec, 10_000);
        let (b, sent_b, got_b) = run(spec, 10_000);
        assert_eq!(a, b, "same seed, same faults");
        assert_eq!(sent_a, sent_b);
        assert_eq!(got_a, got_b);
        for d in [a.tx, a.rx] {
            assert!(d.balanced(), "{d:?}");
            assert_eq!(d.offered, 10_000);
            assert_eq!(d.queued, 0);
            let near = |x: u64, p: f64| (x as f64 - p * 10_000.0).abs() < 0.35 * p * 10_000.0;
            assert!(near(d.lost, 0.1), "{d:?}");
            assert!(d.duplicated > 300 && d.reordered > 300, "{d:?}");
            assert!(d.corrupted > 100 && d.truncated > 100, "{d:?}");
            // opal-asyncip checks the length: every truncation is refused.
            assert_eq!(d.truncate_accepted, 0);
            assert_eq!(d.truncated, d.truncate_refused);
            assert_eq!(d.corrupted, d.corrupt_accepted + d.corrupt_refused);
            assert!(d.max_delay_ns <= 4_000_000);
        }
        assert_eq!(a.tx.released as usize, sent_a.len());
        // Only newer frames come out of rx (without damage, which can rewrite the number).
        let (_, _, got) = run(
            "loss=0.1,dup=0.05,reorder=0.05,jitter-us=2000,seed=7",
            10_000,
        );
        assert!(got.windows(2).all(|w| w[1] > w[0]));
        assert!(got.len() > 5_000, "{}", got.len());
        let (c, _, _) = run(&spec.replace("seed=7", "seed=8"), 10_000);
        assert_ne!(a.rx, c.rx, "another seed, other faults");
    }

    #[test]
    fn cut_drops_both_directions_in_its_window() {
        // 1 ms per datagram, cut from 2 s to 2.5 s: datagrams 2000..2500 both ways.
        let (s, sent, got) = run("cut=2..2.5", 4000);
        assert_eq!((s.tx.cut, s.rx.cut), (500, 500));
        assert_eq!(sent.len(), 3500);
        assert!(!got.contains(&2000) && !got.contains(&2499));
        assert!(got.contains(&1999) && got.contains(&2500));
        assert_eq!(s.t0_ns, Some(0));
    }

    #[test]
    fn corrupt_goes_through_the_codec() {
        let (s, sent, _) = run("tx.corrupt=1,tx.corrupt-bits=3,seed=3", 2000);
        assert_eq!(s.tx.corrupted, 2000);
        assert!(s.tx.corrupt_refused > 0, "header damage is refused: {s:?}");
        assert!(s.tx.corrupt_accepted > 0, "value damage passes: {s:?}");
        assert_eq!(sent.len() as u64, s.tx.corrupt_accepted);
        assert!(s.tx.balanced());
        assert_eq!(s.rx.corrupted, 0);
    }

    #[test]
    fn full_queue_drops_and_counts() {
        let (s, _, _) = run("rx.delay-us=500000", 1000);
        assert!(s.rx.queue_full > 0);
        assert!(s.rx.balanced(), "{:?}", s.rx);
    }
}
