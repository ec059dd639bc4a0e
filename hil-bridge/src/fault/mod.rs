//! A seeded link fault injector: [`FaultyTransport`] wraps any [`Transport`] (the UDP
//! [`crate::link::Link`], usually) and drops, duplicates, delays, reorders, corrupts and
//! truncates datagrams in each direction, and cuts the link for whole time windows.
//! smoltcp's `phy/fault_injector.rs` is the model: a wrapper with its own small RNG.
//!
//! - **Deterministic.** Every random decision comes from a SplitMix64 generator per direction,
//!   seeded from [`FaultSpec::seed`]; each datagram draws the same fixed number of values
//!   whatever happens to it, so datagram *i*'s fate depends only on the seed and *i*.
//! - **Time is passed in.** The `now_ns` the cycle hands to [`Transport::recv_latest`] and
//!   [`Transport::send_at`] is the only clock; delays release on the first call at or after
//!   their due time (the firmware polls often, so the granularity is its poll interval). Cut
//!   windows count from the first `now_ns` seen ([`FaultStats::t0_ns`]).
//! - **No allocation per datagram.** The delay queues (capacity [`QUEUE_CAPACITY`] per
//!   direction, each entry with its own value buffer) and the byte scratch are allocated once
//!   in [`FaultyTransport::new`]; a full queue drops the datagram and counts it.
//! - **Faults on values go through the codec.** A corrupted or truncated datagram is encoded
//!   with [`Format::encode`], damaged, and decoded again with [`Format::decode`], so the codec's
//!   checks run: a datagram the codec refuses is dropped (counted `*_refused`, as the receiver's
//!   codec would have refused it); one it accepts travels on with its damaged values (and the
//!   controller's range checks or the emulator's refusals meet it, as on a real link).
//! - **Everything is counted** ([`FaultStats`], serde), per direction and kind, with a
//!   conservation law ([`DirStats::balanced`]): every datagram offered is released, dropped for
//!   a named reason, or still queued.
//!
//! Direction names are the wrapped end's: `tx` is what it sends (controller → plant when the
//! controller's link is wrapped), `rx` what it receives.
//!
//! Received frames leave the injector the way [`crate::link::Link::recv_latest`] hands them
//! out: of the frames due, only the newest by sequence number (an own [`SeqTracker`]), so a
//! duplicate or an overtaken frame is dropped and counted (`rx.released_old`) instead of
//! reaching the cycle. Faults act on the frames the wrapped transport hands over, i.e. on the
//! newest of each socket drain.

use std::fmt;
use std::str::FromStr;

use serde::Serialize;

use crate::link::{LinkStats, SendOutcome, Transport};
use crate::seq::SeqTracker;
use crate::wire::{Format, Header};

/// Delay-queue entries per direction.
pub const QUEUE_CAPACITY: usize = 64;
/// Most values a frame may carry through the injector (larger frames pass untouched, counted
/// in [`DirStats::oversize`]).
pub const FAULT_MAX_VALUES: usize = 256;
/// Most `cut=` windows in one spec.
pub const MAX_CUTS: usize = 4;
const MAX_BYTES: usize = 64 + 8 * FAULT_MAX_VALUES;
/// Longest delay, jitter or reorder hold accepted, µs (1 s).
pub const MAX_DELAY_US: u64 = 1_000_000;

/// Faults of one direction.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DirFaults {
    /// Probability a datagram is lost.
    pub loss: f64,
    /// Probability a datagram is sent twice (the copy with its own jitter).
    pub dup: f64,
    /// Probability a datagram is held back `reorder_us` more, so later ones overtake it.
    pub reorder: f64,
    /// Extra hold of a reordered datagram, µs.
    pub reorder_us: u64,
    /// Fixed delay, µs.
    pub delay_us: u64,
    /// Uniform extra delay in `[0, jitter_us]`, µs.
    pub jitter_us: u64,
    /// Probability a datagram gets `corrupt_bits` random bit flips.
    pub corrupt: f64,
    /// Bits flipped in a corrupted datagram (1..=64).
    pub corrupt_bits: u32,
    /// Probability a datagram is cut to a random shorter length.
    pub truncate: f64,
    /// Total outages `[t0, t1)` in ns since [`FaultStats::t0_ns`].
    pub cuts: [Option<(u64, u64)>; MAX_CUTS],
}

impl Default for DirFaults {
    fn default() -> Self {
        DirFaults {
            loss: 0.0,
            dup: 0.0,
            reorder: 0.0,
            reorder_us: 2_000,
            delay_us: 0,
            jitter_us: 0,
            corrupt: 0.0,
            corrupt_bits: 1,
            truncate: 0.0,
            cuts: [None; MAX_CUTS],
        }
    }
}

impl DirFaults {
    /// True if nothing is injected.
    pub fn is_clean(&self) -> bool {
        *self
            == DirFaults {
                reorder_us: self.reorder_us,
                corrupt_bits: self.corrupt_bits,
                ..DirFaults::default()
            }
    }

    fn in_cut(&self, t_ns: u64) -> bool {
        self.cuts
            .iter()
            .flatten()
            .any(|&(a, b)| t_ns >= a && t_ns < b)
    }
}

/// A parsed `--faults` spec: comma-separated `key=value`, a key applying to both directions
/// unless prefixed `tx.` or `rx.`:
///
/// | key | value | meaning |
/// | --- | --- | --- |
/// | `loss`, `dup`, `reorder`, `corrupt`, `truncate` | probability 0..=1 | per datagram |
/// | `delay-us`, `jitter-us` | µs ≤ 1 s | fixed delay, uniform extra delay in `[0, jitter]` |
/// | `reorder-us` | µs ≤ 1 s | extra hold of a reordered datagram (default 2000) |
/// | `corrupt-bits` | 1..=64 | bits flipped per corrupted datagram (default 1) |
/// | `cut` | `T0..T1`, s | total outage from T0 to T1 (up to 4 windows) |
/// | `seed` | u64 | RNG seed (default 1; unprefixed only) |
///
/// e.g. `loss=0.1,dup=0.01,reorder=0.02,jitter-us=2000,corrupt=0.01,seed=7`,
/// `cut=8..8.5`, `rx.loss=0.5,tx.delay-us=300`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FaultSpec {
    /// Seed of both directions' generators.
    pub seed: u64,
    /// What the wrapped end sends.
    pub tx: DirFaults,
    /// What it receives.
    pub rx: DirFaults,
}

impl Default for FaultSpec {
    fn default() -> Self {
        FaultSpec {
            seed: 1,
            tx: DirFaults::default(),
            rx: DirFaults::default(),
        }
    }
}

/// A spec that does not parse: the key and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FaultSpecError {
    /// The offending `key=value` item (or key).
    pub key: String,
    /// Why it is refused.
    pub reason: String,
}

impl fmt::Display for FaultSpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "--faults {}: {}", self.key, self.reason)
    }
}

impl std::error::Error for FaultSpecError {}

fn prob(key: &str, v: &str) -> Result<f64, FaultSpecError> {
    let p: f64 = v.parse().map_err(|_| FaultSpecError {
        key: key.into(),
        reason: format!("{v:?} is not a number"),
    })?;
    if !(0.0..=1.0).contains(&p) {
        return Err(FaultSpecError {
            key: key.into(),
            reason: format!("{p} is not a probability in 0..=1"),
        });
    }
    Ok(p)
}

fn micros(key: &str, v: &str) -> Result<u64, FaultSpecError> {
    let us: u64 = v.parse().map_err(|_| FaultSpecError {
        key: key.into(),
        reason: format!("{v:?} is not a whole number of µs"),
    })?;
    if us > MAX_DELAY_US {
        return Err(FaultSpecError {
            key: key.into(),
            reason: format!("{us} µs is above the 1 s limit"),
        });
    }
    Ok(us)
}

fn cut(key: &str, v: &str) -> Result<(u64, u64), FaultSpecError> {
    let err = |reason: String| FaultSpecError {
        key: key.into(),
        reason,
    };
    let (a, b) = v
        .split_once("..")
        .ok_or_else(|| err(format!("{v:?} is not T0..T1 (seconds)")))?;
    let a: f64 = a
        .trim()
        .parse()
        .map_err(|_| err(format!("{a:?} is not a number of seconds")))?;
    let b: f64 = b
        .trim()
        .parse()
        .map_err(|_| err(format!("{b:?} is not a number of seconds")))?;
    if !(a.is_finite() && b.is_finite() && a >= 0.0 && a < b && b < 1e9) {
        return Err(err(format!(
            "{a}..{b}: need finite 0 ≤ T0 < T1 (seconds since the link's first use)"
        )));
    }
    Ok(((a * 1e9).round() as u64, (b * 1e9).round() as u64))
}

impl FaultSpec {
    /// The spec with no fault at all (a pass-through with counters).
    pub fn clean() -> FaultSpec {
        FaultSpec::default()
    }

    fn apply(&mut self, item: &str) -> Result<(), FaultSpecError> {
        let (k, v) = item.split_once('=').ok_or_else(|| FaultSpecError {
            key: item.into(),
            reason: "expected key=value".into(),
        })?;
        let (k, v) = (k.trim(), v.trim());
        if k == "seed" {
            self.seed = v.parse().map_err(|_| FaultSpecError {
                key: item.into(),
                reason: format!("{v:?} is not a u64"),
            })?;
            return Ok(());
        }
        let (dirs, name): (&mut [&mut DirFaults], &str) = match k.split_once('.') {
            Some(("tx", n)) => (&mut [&mut self.tx], n),
            Some(("rx", n)) => (&mut [&mut self.rx], n),
            Some((d, _)) => {
                return Err(FaultSpecError {
                    key: item.into(),
                    reason: format!("direction {d:?} is neither tx nor rx"),
                })
            }
            None => (&mut [&mut self.tx, &mut self.rx], k),
        };
        for d in dirs.iter_mut() {
            match name {
                "loss" => d.loss = prob(item, v)?,
                "dup" => d.dup = prob(item, v)?,
                "reorder" => d.reorder = prob(item, v)?,
                "corrupt" => d.corrupt = prob(item, v)?,
                "truncate" => d.truncate = prob(item, v)?,
                "delay-us" => d.delay_us = micros(item, v)?,
                "jitter-us" => d.jitter_us = micros(item, v)?,
                "reorder-us" => d.reorder_us = micros(item, v)?,
                "corrupt-bits" => {
                    d.corrupt_bits = match v.parse::<u32>() {
                        Ok(b @ 1..=64) => b,
                        _ => {
                            return Err(FaultSpecError {
                                key: item.into(),
                                reason: format!("{v:?} is not a bit count in 1..=64"),
                            })
                        }
                    }
                }
                "cut" => {
                    let w = cut(item, v)?;
                    let slot =
                        d.cuts
                            .iter_mut()
                            .find(|c| c.is_none())
                            .ok_or_else(|| FaultSpecError {
                                key: item.into(),
                                reason: format!("more than {MAX_CUTS} cut windows"),
                            })?;
                    *slot = Some(w);
                }
                _ => {
                    return Err(FaultSpecError {
                        key: item.into(),
                        reason: format!(
                            "unknown fault {name:?} (loss, dup, reorder, reorder-us, delay-us, \
                             jitter-us, corrupt, corrupt-bits, truncate, cut, seed)"
                        ),
                    })
                }
            }
        }
        Ok(())
    }
}

impl FromStr for FaultSpec {
    type Err = FaultSpecError;

    /// Parses a spec (see the type's doc); an empty string is [`FaultSpec::clean`].
    fn from_str(s: &str) -> Result<FaultSpec, FaultSpecError> {
        let mut spec = FaultSpec::default();
        for item in s.split(',').map(str::trim).filter(|i| !i.is_empty()) {
            spec.apply(item)?;
        }
        Ok(spec)
    }
}

/// Counters of one direction. Conservation ([`DirStats::balanced`]):
/// `offered + duplicated = released + lost + cut + corrupt_refused + truncate_refused +
/// queue_full + queued`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct DirStats {
    /// Datagrams handed to the injector.
    pub offered: u64,
    /// Released to the other side (tx: given to the wrapped transport to send; rx: taken out
    /// of the delay queue, delivered or dropped as old).
    pub released: u64,
    /// rx: released but not newer than the newest delivered (duplicates, overtaken frames):
    /// dropped, as the link drops them.
    pub released_old: u64,
    /// rx: released in the same call as a newer one (only the newest is handed on).
    pub superseded: u64,
    /// Lost (the `loss` draw).
    pub lost: u64,
    /// Dropped inside a `cut` window.
    pub cut: u64,
    /// Extra copies made (`dup`).
    pub duplicated: u64,
    /// Held back `reorder_us` (`reorder`).
    pub reordered: u64,
    /// Sent with a non-zero delay (fixed + jitter + reorder hold).
    pub delayed: u64,
    /// Datagrams with bits flipped.
    pub corrupted: u64,
    /// … of which the codec refused (dropped).
    pub corrupt_refused: u64,
    /// … of which the codec accepted (delivered with damaged values).
    pub corrupt_accepted: u64,
    /// Datagrams cut short.
    pub truncated: u64,
    /// … of which the codec refused (dropped).
    pub truncate_refused: u64,
    /// … of which the codec accepted.
    pub truncate_accepted: u64,
    /// Dropped because the delay queue was full.
    pub queue_full: u64,
    /// In the delay queue now.
    pub queued: u64,
    /// Frames with more than [`FAULT_MAX_VALUES`] values, passed through untouched.
    pub oversize: u64,
    /// Largest delay applied, ns.
    pub max_delay_ns: u64,
}

impl DirStats {
    /// Every datagram is accounted for.
    pub fn balanced(&self) -> bool {
        self.offered + self.duplicated
            == self.released
                + self.lost
                + self.cut
                + self.corrupt_refused
                + self.truncate_refused
                + self.queue_full
                + self.queued
    }

    /// Every fault injected, of any kind (copies, holds and damage included).
    pub fn injected(&self) -> u64 {
        self.lost + self.cut + self.duplicated + self.reordered + self.corrupted + self.truncated
    }
}

/// The injector's counters, both directions.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FaultStats {
    /// The spec's seed.
    pub seed: u64,
    /// The first `now_ns` seen: cut windows count from here (the cycle's clock,
    /// CLOCK_MONOTONIC in a firmware run).
    pub t0_ns: Option<u64>,
    /// What the wrapped end sent.
    pub tx: DirStats,
    /// What it received.
    pub rx: DirStats,
    /// The spec in force.
    pub spec: Option<FaultSpecSummary>,
}

/// The spec as the summary shows it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FaultSpecSummary {
    /// Faults on what the wrapped end sends.
    pub tx: DirFaults,
    /// Faults on what it receives.
    pub rx: DirFaults,
}

/// SplitMix64: tiny, seedable, good enough for fault draws.
#[derive(Clone, Copy, Debug)]
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

/// A uniform draw in [0, 1) from 53 random bits.
fn unit(x: u64) -> f64 {
    (x >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// The draws of one datagram, taken all at once so each datagram consumes the same amount of
/// the stream.
#[derive(Clone, Copy, Debug)]
struct Draws {
    loss: f64,
    dup: f64,
    reorder: f64,
    corrupt: f64,
    truncate: f64,
    jitter: [u64; 2],
    bits: u64,
    cut_len: u64,
}

impl Draws {
    fn take(r: &mut Rng) -> Draws {
        Draws {
            loss: unit(r.next()),
            dup: unit(r.next()),
            reorder: unit(r.next()),
            corrupt: unit(r.next()),
            truncate: unit(r.next()),
            jitter: [r.next(), r.next()],
            bits: r.next(),
            cut_len: r.next(),
        }
    }
}

/// One delayed datagram.
#[derive(Clone, Copy, Debug)]
struct Slot {
    due_ns: u64,
    /// Insertion order, to release equal due times in order.
    order: u64,
    seq: u32,
    header: Header,
    len: usize,
    values: [f64; FAULT_MAX_VALUES],
}

impl Slot {
    const EMPTY: Slot = Slot {
        due_ns: 0,
        order: 0,
        seq: 0,
        header: Header {
            seq: None,
            count: 0,
            source: 0,
            ts: None,
        },
        len: 0,
        values: [0.0; FAULT_MAX_VALUES],
    };
}

/// A fixed-capacity queue of delayed datagrams (allocated once).
#[derive(Debug)]
struct DelayQueue {
    slots: Box<[Slot]>,
    used: usize,
    next_order: u64,
}

impl DelayQueue {
    fn new() -> DelayQueue {
        DelayQueue {
            slots: vec![Slot::EMPTY; QUEUE_CAPACITY].into_boxed_slice(),
            used: 0,
            next_order: 0,
        }
    }

    /// Queues a copy; false if full. O(values).
    fn push(&mut self, due_ns: u64, seq: u32, header: Header, values: &[f64]) -> bool {
        let Some(slot) = self.slots.get_mut(self.used) else {
            return false;
        };
        let len = values.len().min(FAULT_MAX_VALUES);
        slot.due_ns = due_ns;
        slot.order = self.next_order;
        slot.seq = seq;
        slot.header = header;
        slot.len = len;
        slot.values[..len].copy_from_slice(&values[..len]);
        self.next_order += 1;
        self.used += 1;
        true
    }

    /// Index of the earliest entry due at `now_ns`. O(capacity).
    fn due(&self, now_ns: u64) -> Option<usize> {
        self.slots[..self.used]
            .iter()
            .enumerate()
            .filter(|(_, s)| s.due_ns <= now_ns)
            .min_by_key(|(_, s)| (s.due_ns, s.order))
            .map(|(i, _)| i)
    }

    /// Removes entry `i` (the last takes its place). O(values).
    fn take(&mut self, i: usize) -> Slot {
        let s = self.slots[i];
        self.used -= 1;
        self.slots.swap(i, self.used);
        s
    }
}

/// What happened to one offered datagram before queueing.
enum Fate {
    /// Dropped (already counted).
    Dropped,
    /// Travels on, with these copies' delays (the second only if duplicated).
    Go { delays: [Option<u64>; 2] },
}

/// The fault-injecting wrapper (see the module doc).
#[derive(Debug)]
pub struct FaultyTransport<T: Transport> {
    inner: T,
    spec: FaultSpec,
    rng_tx: Rng,
    rng_rx: Rng,
    stats: FaultStats,
    tx_q: DelayQueue,
    rx_q: DelayQueue,
    tracker: SeqTracker,
    /// Slot of the sequence number in `raw` frames.
    seq_slot: usize,
    bytes: Box<[u8]>,
    scratch: Box<[f64]>,
}

impl<T: Transport> FaultyTransport<T> {
    /// Wraps `inner`; allocates the queues and scratch once.
    pub fn new(inner: T, spec: FaultSpec) -> FaultyTransport<T> {
        FaultyTransport {
            inner,
            spec,
            rng_tx: Rng(spec.seed ^ 0x7478_7478_7478_7478),
            rng_rx: Rng(spec.seed ^ 0x7278_7278_7278_7278),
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
            bytes: vec![0u8; MAX_BYTES].into_boxed_slice(),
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
        s.tx.queued = self.tx_q.used as u64;
        s.rx.queued = self.rx_q.used as u64;
        s
    }

    fn elapsed(&mut self, now_ns: u64) -> u64 {
        let t0 = *self.stats.t0_ns.get_or_insert(now_ns);
        now_ns.saturating_sub(t0)
    }

    /// Decides a datagram's fate; damages `values` in place (through the codec) when it is
    /// corrupted or truncated, updating `seq`/`header`. O(values), no allocation.
    #[allow(clippy::too_many_arguments)]
    fn judge(
        faults: &DirFaults,
        st: &mut DirStats,
        d: &Draws,
        in_cut: bool,
        format: Format,
        bytes: &mut [u8],
        values: &mut [f64],
        header: &mut Header,
    ) -> Fate {
        st.offered += 1;
        if in_cut {
            st.cut += 1;
            return Fate::Dropped;
        }
        if d.loss < faults.loss {
            st.lost += 1;
            return Fate::Dropped;
        }
        let corrupt = d.corrupt < faults.corrupt;
        // Exclusive, so each damaged datagram is counted under one kind.
        let truncate = !corrupt && d.truncate < faults.truncate;
        if corrupt || truncate {
            let n = format
                .encode(
                    header.seq.unwrap_or(0),
                    header.source,
                    &values[..header.count],
                    bytes,
                )
                .unwrap_or_default();
            let mut len = n;
            if corrupt && n > 0 {
                st.corrupted += 1;
                let mut x = d.bits;
                for _ in 0..faults.corrupt_bits {
                    let bit = (x % (8 * n as u64)) as usize;
                    bytes[bit / 8] ^= 1 << (bit % 8);
                    x = x.rotate_left(17).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (x >> 7);
                }
            }
            if truncate {
                st.truncated += 1;
                len = if n == 0 {
                    0
                } else {
                    (d.cut_len % n as u64) as usize
                };
            }
            match format.decode(&bytes[..len], values) {
                Ok(h) => {
                    *header = h;
                    if truncate {
                        st.truncate_accepted += 1;
                    } else {
                        st.corrupt_accepted += 1;
                    }
                }
                Err(_) => {
                    if truncate {
                        st.truncate_refused += 1;
                    } else {
                        st.corrupt_refused += 1;
                    }
                    return Fate::Dropped;
                }
            }
        }
        let delay = |j: u64| {
            let jit = if faults.jitter_us == 0 {
                0
            } else {
                j % (faults.jitter_us * 1000 + 1)
            };
            faults.delay_us * 1000 + jit
        };
        let mut first = delay(d.jitter[0]);
        if d.reorder < faults.reorder {
            st.reordered += 1;
            first += faults.reorder_us * 1000;
        }
        let second = (d.dup < faults.dup).then(|| {
            st.duplicated += 1;
            delay(d.jitter[1])
        });
        for dl in [Some(first), second].into_iter().flatten() {
            if dl > 0 {
                st.delayed += 1;
                st.max_delay_ns = st.max_delay_ns.max(dl);
            }
        }
        Fate::Go {
            delays: [Some(first), second],
        }
    }

    /// Sends every tx datagram due at `now_ns`. O(queued × values).
    fn flush_tx(&mut self, now_ns: u64) {
        while let Some(i) = self.tx_q.due(now_ns) {
            let s = self.tx_q.take(i);
            self.stats.tx.released += 1;
            let _ = self.inner.send_at(s.seq, &s.values[..s.len], now_ns);
        }
    }

    fn seq_of(&self, h: &Header, values: &[f64]) -> Option<u32> {
        h.seq.or_else(|| {
            matches!(self.inner.format(), Format::Raw { .. })
                .then(|| values.get(self.seq_slot).map(|v| *v as u32))
                .flatten()
        })
    }
}

impl<T: Transport> Transport for FaultyTransport<T> {
    /// Takes what the wrapped transport received, injects the rx faults, then hands on the
    /// newest frame due. O(queue × values), no allocation.
    fn recv_latest(&mut self, now_ns: u64, values: &mut [f64]) -> Option<Header> {
        let t = self.elapsed(now_ns);
        self.flush_tx(now_ns);
        let cap = values.len().min(FAULT_MAX_VALUES);
        if let Some(mut h) = self.inner.recv_latest(now_ns, &mut self.scratch[..cap]) {
            if h.count > FAULT_MAX_VALUES || values.len() > FAULT_MAX_VALUES {
                // Cannot be queued: hand it on untouched.
                self.stats.rx.oversize += 1;
                let n = h.count.min(values.len()).min(cap);
                values[..n].copy_from_slice(&self.scratch[..n]);
                return Some(h);
            }
            let d = Draws::take(&mut self.rng_rx);
            let in_cut = self.spec.rx.in_cut(t);
            let format = self.inner.format();
            let fate = Self::judge(
                &self.spec.rx,
                &mut self.stats.rx,
                &d,
                in_cut,
                format,
                &mut self.bytes,
                &mut self.scratch[..cap],
                &mut h,
            );
            if let Fate::Go { delays } = fate {
                let count = h.count.min(cap);
                let seq = self.seq_of(&h, &self.scratch[..count]).unwrap_or(0);
                for dl in delays.into_iter().flatten() {
                    if !self.rx_q.push(now_ns + dl, seq, h, &self.scratch[..count]) {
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
            best = Some(s.header);
        }
        best
    }

    /// Injects the tx faults: a datagram lost, cut or refused after damage is reported
    /// [`SendOutcome::Sent`] (it left this end; the network lost it). O(queue × values).
    fn send_at(&mut self, seq: u32, values: &[f64], now_ns: u64) -> SendOutcome {
        let t = self.elapsed(now_ns);
        self.flush_tx(now_ns);
        let format = self.inner.format();
        let n = values.len();
        if n > FAULT_MAX_VALUES {
            self.stats.tx.oversize += 1;
            return self.inner.send_at(seq, values, now_ns);
        }
        let Ok(wire_len) = format.encode(seq, 0, values, &mut self.bytes) else {
            // The wrapped transport counts the encoder's refusal.
            return self.inner.send_at(seq, values, now_ns);
        };
        let d = Draws::take(&mut self.rng_tx);
        let in_cut = self.spec.tx.in_cut(t);
        self.scratch[..n].copy_from_slice(values);
        let mut h = Header {
            seq: Some(seq),
            count: n,
            source: 0,
            ts: None,
        };
        let fate = Self::judge(
            &self.spec.tx,
            &mut self.stats.tx,
            &d,
            in_cut,
            format,
            &mut self.bytes,
            &mut self.scratch[..n],
            &mut h,
        );
        let mut outcome = SendOutcome::Sent(wire_len);
        if let Fate::Go { delays } = fate {
            let count = h.count.min(n);
            let seq = h.seq.unwrap_or(seq);
            for dl in delays.into_iter().flatten() {
                if dl == 0 {
                    self.stats.tx.released += 1;
                    outcome = self.inner.send_at(seq, &self.scratch[..count], now_ns);
                } else if !self.tx_q.push(now_ns + dl, seq, h, &self.scratch[..count]) {
                    self.stats.tx.queue_full += 1;
                }
            }
        }
        outcome
    }

    fn stats(&self) -> LinkStats {
        self.inner.stats()
    }

    fn format(&self) -> Format {
        self.inner.format()
    }

    fn fault_stats(&self) -> Option<FaultStats> {
        Some(self.faults())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A transport that records what is sent and serves a scripted receive queue.
    struct Mock {
        sent: Vec<(u32, Vec<f64>)>,
        inbox: std::collections::VecDeque<(u32, Vec<f64>)>,
        stats: LinkStats,
    }

    impl Mock {
        fn new() -> Mock {
            Mock {
                sent: vec![],
                inbox: Default::default(),
                stats: LinkStats::new(1024, true),
            }
        }
    }

    impl Transport for Mock {
        fn recv_latest(&mut self, _now: u64, values: &mut [f64]) -> Option<Header> {
            let (seq, v) = self.inbox.pop_front()?;
            values[..v.len()].copy_from_slice(&v);
            Some(Header {
                seq: Some(seq),
                count: v.len(),
                source: 0,
                ts: None,
            })
        }
        fn send_at(&mut self, seq: u32, values: &[f64], _now: u64) -> SendOutcome {
            self.sent.push((seq, values.to_vec()));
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
    fn parses_the_issue_example() {
        let s: FaultSpec = "loss=0.1,dup=0.01,reorder=0.02,jitter-us=2000,corrupt=0.01,seed=7"
            .parse()
            .unwrap();
        assert_eq!(s.seed, 7);
        assert_eq!(s.tx.loss, 0.1);
        assert_eq!(s.rx.jitter_us, 2000);
        let s: FaultSpec = "cut=8..8.5,rx.loss=0.5,tx.delay-us=300".parse().unwrap();
        assert_eq!(s.tx.cuts[0], Some((8_000_000_000, 8_500_000_000)));
        assert_eq!(s.rx.cuts[0], s.tx.cuts[0]);
        assert_eq!((s.rx.loss, s.tx.loss), (0.5, 0.0));
        assert_eq!((s.tx.delay_us, s.rx.delay_us), (300, 0));
        for bad in [
            "loss=1.5",
            "loss",
            "nope=1",
            "up.loss=0.1",
            "cut=3..2",
            "cut=a..b",
            "jitter-us=-1",
            "delay-us=2000000",
            "corrupt-bits=0",
        ] {
            let e = bad.parse::<FaultSpec>().unwrap_err();
            assert!(!e.reason.is_empty(), "{bad}");
        }
        assert_eq!("".parse::<FaultSpec>().unwrap(), FaultSpec::clean());
    }

    #[test]
    fn clean_spec_passes_everything_in_order() {
        let mut f = FaultyTransport::new(Mock::new(), FaultSpec::clean());
        let mut v = [0.0; 8];
        for k in 0..100u32 {
            f.inner_mut().inbox.push_back((k, vec![k as f64, 1.0]));
            let h = f.recv_latest(u64::from(k) * 1000, &mut v).unwrap();
            assert_eq!(h.seq, Some(k));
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
            if let Some(h) = f.recv_latest(now, &mut v) {
                got.push(h.seq.unwrap());
            }
            f.send_at(k, &[k as f64, 0.5, 1.0], now);
        }
        // Drain the queues.
        for k in n..n + 2000 {
            if let Some(h) = f.recv_latest(u64::from(k) * 1_000_000, &mut v) {
                got.push(h.seq.unwrap());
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
