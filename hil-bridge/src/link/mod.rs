//! The UDP link to the plant: one socket bound to `local`, talking only to `remote`.
//!
//! - [`Link::recv_latest`] drains the receive queue without blocking, drops datagrams from
//!   anyone but `remote` (counted as foreign), decodes each, classifies its sequence number and
//!   keeps the newest valid frame. No allocation per datagram: the receive, send and scratch
//!   buffers are allocated once in [`Link::open`].
//! - [`Link::send`] encodes and sends without blocking; a full send buffer is counted as
//!   would-block and the frame is dropped, never waited for.
//! - [`LinkStats`] counts everything, `Copy` and serialisable; the round trip is measured from
//!   the plant's `echo_seq` slot against send times kept in a fixed ring.
//!
//! Time is passed in (`now_ns`), never read here. Real-time priority and CPU pinning are the
//! binary's business.

use std::io;
use std::net::{SocketAddr, UdpSocket};

use serde::{Deserialize, Serialize};
use socket2::{Domain, Protocol, Socket, Type};

use crate::seq::DEFAULT_RESTART_AFTER;
use crate::signals::{echoed_seq, slot_u32};
use crate::wire::{Emit, Format, Header, IntSlots, Timestamp, WireError};

/// Largest datagram the link reads (bigger ones cannot exist over UDP/IPv4).
pub const MAX_DATAGRAM: usize = 65_536;
/// Most values one received frame may carry through the link.
pub const MAX_LINK_VALUES: usize = 1024;
/// Depth of the send-time ring used for round trips: an echo older than this many sends is
/// not matched (counted in [`RttStats::unmatched`]).
pub const RTT_RING: usize = 64;

mod stats;
pub use stats::{LinkStats, MalformedCounts, OneWayStats, RttStats};

const fn default_restart_after() -> u32 {
    DEFAULT_RESTART_AFTER
}

/// Default of [`LinkConfig::confirm_restart`].
pub const DEFAULT_CONFIRM_RESTART: bool = true;

const fn default_confirm_restart() -> bool {
    DEFAULT_CONFIRM_RESTART
}

/// Configuration of a link, as found in a `[link]` table.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    /// Local address to bind (`"0.0.0.0:50001"`; port 0 picks one).
    pub local: SocketAddr,
    /// The only peer accepted and the one sent to. Port 0 accepts any port of that address
    /// (receive only: [`Link::send`] to port 0 fails and is counted in `send_errors`).
    pub remote: SocketAddr,
    /// Wire format (default `opal-asyncip`).
    #[serde(default)]
    pub format: Format,
    /// SO_RCVBUF in bytes (the kernel may double or clamp it; see [`Link::buffer_sizes`]).
    #[serde(default)]
    pub rcvbuf: Option<usize>,
    /// SO_SNDBUF in bytes.
    #[serde(default)]
    pub sndbuf: Option<usize>,
    /// DSCP code point 0..=63 (written as TOS/traffic class `dscp << 2`), e.g. 46 = EF.
    #[serde(default)]
    pub dscp: Option<u8>,
    /// SO_REUSEADDR.
    #[serde(default)]
    pub reuse_addr: bool,
    /// SO_BINDTODEVICE interface name (Linux; usually needs CAP_NET_RAW).
    #[serde(default)]
    pub bind_device: Option<String>,
    /// `dev_id` / villas `source_index` written in sent frames.
    #[serde(default)]
    pub dev_id: i16,
    /// Slot of `seq` in received values. When set it is the **authoritative** sequence number
    /// for every format — the plant's own counter, which loss, reorder and duplicate counting
    /// follow — and a header sequence that differs is counted (`header_seq_differs`: VILLASnode
    /// writes its own send counter there). When unset, the header's sequence is used, and for
    /// `raw` (no header) slot 0. The firmware and the emulator set it from their signal map, so
    /// it is not a `[link]` key: the `[signals]` table places `seq`.
    #[serde(skip)]
    pub seq_slot: Option<usize>,
    /// The `dev_id` (opal-asyncip) or villas `source_index` the peer must write: a frame with
    /// another is dropped and counted (`source_mismatch`). Unset: any (raw has none).
    #[serde(default)]
    pub peer_id: Option<i16>,
    /// Slot of `echo_seq` in received values; when set, round trips are measured. Set from the
    /// signal map, like `seq_slot` (not a `[link]` key).
    #[serde(skip)]
    pub echo_slot: Option<usize>,
    /// Backward sequence jump taken as a peer restart (see [`crate::seq`]).
    #[serde(default = "default_restart_after")]
    pub restart_after: u32,
    /// A jump back beyond `restart_after` is a restart only once three consecutive numbers
    /// confirm it, so one replayed old frame is stale, not the newest (default true; see
    /// [`crate::seq`]).
    #[serde(default = "default_confirm_restart")]
    pub confirm_restart: bool,
    /// villas-binary: received slots read as 32-bit integers (set from the map, not configured).
    #[serde(skip)]
    pub rx_ints: IntSlots,
    /// villas-binary: sent slots written as 32-bit integers (set from the map).
    #[serde(skip)]
    pub tx_ints: IntSlots,
}

impl LinkConfig {
    /// A configuration with every option at its default.
    pub fn new(local: SocketAddr, remote: SocketAddr, format: Format) -> LinkConfig {
        LinkConfig {
            local,
            remote,
            format,
            rcvbuf: None,
            sndbuf: None,
            dscp: None,
            reuse_addr: false,
            bind_device: None,
            dev_id: 0,
            seq_slot: None,
            peer_id: None,
            echo_slot: None,
            restart_after: DEFAULT_RESTART_AFTER,
            confirm_restart: default_confirm_restart(),
            rx_ints: IntSlots::NONE,
            tx_ints: IntSlots::NONE,
        }
    }
}

/// Why [`Link::open`] failed: the option (or step) and the OS error.
#[derive(Debug)]
pub struct LinkError {
    /// `"bind"`, `"SO_RCVBUF"`, `"dscp"`, …
    pub op: &'static str,
    /// The cause.
    pub source: io::Error,
}

impl std::fmt::Display for LinkError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "opening link: {}: {}", self.op, self.source)
    }
}

impl std::error::Error for LinkError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        Some(&self.source)
    }
}

/// What [`Link::send`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SendOutcome {
    /// Sent, this many bytes.
    Sent(usize),
    /// The socket's send buffer was full; the frame was dropped (counted).
    WouldBlock,
    /// The encoder refused the frame (counted).
    Encode(WireError),
    /// Another OS error (counted).
    Error(io::ErrorKind),
}

/// An open link. See the module doc.
#[derive(Debug)]
pub struct Link {
    sock: UdpSocket,
    remote: SocketAddr,
    format: Format,
    dev_id: i16,
    seq_slot: Option<usize>,
    peer_id: Option<i16>,
    echo_slot: Option<usize>,
    rx_ints: IntSlots,
    tx_ints: IntSlots,
    /// The datagram being received.
    rx: Box<[u8]>,
    /// The newest frame's datagram so far, as received (swapped with `rx`, never copied).
    kept: Box<[u8]>,
    kept_len: usize,
    tx: Box<[u8]>,
    tx_len: usize,
    scratch: Box<[f64]>,
    /// CLOCK_REALTIME − the callers' `now_ns`, once given ([`Transport::set_wall_offset`]).
    wall_offset: Option<i64>,
    stats: LinkStats,
    buffers: (usize, usize),
}

/// A received frame as the link hands it to the firmware: the decoded header and the
/// datagram's bytes exactly as they arrived (the values are in the caller's buffer). The
/// bytes are the link's own buffer, valid until the next receive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Received<'a> {
    /// What the header said.
    pub header: Header,
    /// The datagram, as received.
    pub bytes: &'a [u8],
}

/// `now_ns + offset` as a villas timestamp (0 before the epoch). O(1).
fn wall_stamp(now_ns: u64, offset: i64) -> Timestamp {
    let unix = i128::from(now_ns) + i128::from(offset);
    let unix = u128::try_from(unix).unwrap_or(0);
    Timestamp {
        sec: u32::try_from(unix / 1_000_000_000).unwrap_or(u32::MAX),
        nsec: (unix % 1_000_000_000) as u32,
    }
}

fn op<T>(op: &'static str, r: io::Result<T>) -> Result<T, LinkError> {
    r.map_err(|source| LinkError { op, source })
}

impl Link {
    /// Create, configure and bind the socket (non-blocking), and allocate the buffers. This
    /// is the only allocation the link does. An option the OS refuses fails the open, with
    /// the option's name.
    pub fn open(cfg: &LinkConfig) -> Result<Link, LinkError> {
        let sock = op(
            "socket",
            Socket::new(
                Domain::for_address(cfg.local),
                Type::DGRAM,
                Some(Protocol::UDP),
            ),
        )?;
        if cfg.reuse_addr {
            op("SO_REUSEADDR", sock.set_reuse_address(true))?;
        }
        if let Some(n) = cfg.rcvbuf {
            op("SO_RCVBUF", sock.set_recv_buffer_size(n))?;
        }
        if let Some(n) = cfg.sndbuf {
            op("SO_SNDBUF", sock.set_send_buffer_size(n))?;
        }
        if let Some(dscp) = cfg.dscp {
            if dscp > 63 {
                return Err(LinkError {
                    op: "dscp",
                    source: io::Error::new(
                        io::ErrorKind::InvalidInput,
                        format!("DSCP {dscp} is above 63"),
                    ),
                });
            }
            let tos = u32::from(dscp) << 2;
            match cfg.local {
                SocketAddr::V4(_) => op("IP_TOS", sock.set_tos_v4(tos))?,
                SocketAddr::V6(_) => set_tclass(&sock, tos)?,
            }
        }
        if let Some(dev) = &cfg.bind_device {
            bind_device(&sock, dev)?;
        }
        op("bind", sock.bind(&cfg.local.into()))?;
        op("O_NONBLOCK", sock.set_nonblocking(true))?;
        let buffers = (
            op("SO_RCVBUF", sock.recv_buffer_size())?,
            op("SO_SNDBUF", sock.send_buffer_size())?,
        );
        Ok(Link {
            sock: sock.into(),
            remote: cfg.remote,
            format: cfg.format,
            dev_id: cfg.dev_id,
            seq_slot: cfg.seq_slot,
            peer_id: cfg.peer_id,
            echo_slot: cfg.echo_slot,
            rx_ints: cfg.rx_ints,
            tx_ints: cfg.tx_ints,
            rx: vec![0u8; MAX_DATAGRAM].into_boxed_slice(),
            kept: vec![0u8; MAX_DATAGRAM].into_boxed_slice(),
            kept_len: 0,
            tx: vec![0u8; MAX_DATAGRAM].into_boxed_slice(),
            tx_len: 0,
            scratch: vec![0f64; MAX_LINK_VALUES].into_boxed_slice(),
            wall_offset: None,
            stats: LinkStats::new(cfg.restart_after, cfg.confirm_restart),
            buffers,
        })
    }

    /// A second handle on the same socket, for a supervisor thread that must send a fail-safe
    /// frame from the link's own address when the real-time thread stalls. Start-up only.
    pub fn try_clone_socket(&self) -> io::Result<UdpSocket> {
        self.sock.try_clone()
    }

    /// The bound local address (useful with port 0).
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.sock.local_addr()
    }

    /// The configured remote.
    pub fn remote(&self) -> SocketAddr {
        self.remote
    }

    /// The format.
    pub fn format(&self) -> Format {
        self.format
    }

    /// (SO_RCVBUF, SO_SNDBUF) as the kernel reports them after configuration.
    pub fn buffer_sizes(&self) -> (usize, usize) {
        self.buffers
    }

    /// A copy of the counters.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// The counters, e.g. to feed an echo the link cannot see.
    pub fn stats_mut(&mut self) -> &mut LinkStats {
        &mut self.stats
    }

    fn accepts(&self, src: SocketAddr) -> bool {
        src.ip() == self.remote.ip()
            && (self.remote.port() == 0 || src.port() == self.remote.port())
    }

    /// Drain the receive queue without blocking; write the newest valid frame's values into
    /// `values` and return its header and bytes, or `None` if no new frame arrived.
    ///
    /// `values.len()` is the capacity (for `raw`: exactly the map's slot count). Older,
    /// duplicate, malformed, foreign and wrong-source datagrams are counted and dropped;
    /// `values` is written only for a frame that is returned. The sequence number is the
    /// `seq_slot`'s when configured (see [`LinkConfig::seq_slot`]). Round trips are observed
    /// from `echo_slot` of the returned frame, one-way delays from its sender timestamp once
    /// the wall offset is known. O(datagrams queued × values), no allocation: the newest
    /// datagram's buffer is swapped aside, not copied.
    pub fn recv_latest(&mut self, now_ns: u64, values: &mut [f64]) -> Option<Received<'_>> {
        let mut best: Option<Header> = None;
        let cap = values.len().min(self.scratch.len());
        loop {
            let (n, src) = match self.sock.recv_from(&mut self.rx) {
                Ok(r) => r,
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(_) => {
                    self.stats.recv_errors += 1;
                    break;
                }
            };
            self.stats.datagrams += 1;
            if !self.accepts(src) {
                self.stats.foreign += 1;
                continue;
            }
            let bytes = self.rx.get(..n).unwrap_or(&[]);
            let Some(scratch) = self.scratch.get_mut(..cap) else {
                break;
            };
            let h = match self.format.decode_with(bytes, scratch, self.rx_ints) {
                Ok(h) => h,
                Err(e) => {
                    self.stats.count_malformed(&e);
                    continue;
                }
            };
            if self.peer_id.is_some_and(|id| id != h.source)
                && !matches!(self.format, Format::Raw { .. })
            {
                self.stats.source_mismatch += 1;
                continue;
            }
            self.stats.villas_extra_messages += u64::from(h.messages.saturating_sub(1));
            let slot_seq = match (self.seq_slot, self.format) {
                (Some(s), _) => scratch.get(s).map(|v| slot_u32(*v)),
                (None, Format::Raw { .. }) => scratch.first().map(|v| slot_u32(*v)),
                (None, _) => None,
            };
            if let (Some(a), Some(b)) = (slot_seq, h.seq) {
                if a != b {
                    self.stats.header_seq_differs += 1;
                }
            }
            if !self.stats.count_decoded(slot_seq.or(h.seq)) {
                continue;
            }
            if best.is_some() {
                self.stats.superseded += 1;
            }
            if let (Some(dst), Some(src)) = (values.get_mut(..h.count), scratch.get(..h.count)) {
                dst.copy_from_slice(src);
            }
            if let Some(echo) = self
                .echo_slot
                .and_then(|s| scratch.get(s))
                .and_then(|v| echoed_seq(*v))
            {
                self.stats.observe_echo(echo, now_ns);
            }
            if let (Some(ts), Some(off)) = (h.ts, self.wall_offset) {
                if ts != Timestamp::default() {
                    let sent = i128::from(ts.sec) * 1_000_000_000 + i128::from(ts.nsec);
                    let got = i128::from(now_ns) + i128::from(off);
                    let d = i64::try_from(got - sent).unwrap_or(i64::MAX);
                    self.stats.one_way.record(d);
                }
            }
            std::mem::swap(&mut self.rx, &mut self.kept);
            self.kept_len = n;
            best = Some(h);
        }
        let header = best?;
        Some(Received {
            header,
            bytes: self.kept.get(..self.kept_len).unwrap_or(&[]),
        })
    }

    /// Encode one frame as this link sends it: its format, `dev_id`, integer slots, and —
    /// once the wall offset is known and `now_ns` given — a villas timestamp of CLOCK_REALTIME
    /// at `now_ns`. O(values), no allocation.
    pub fn encode_frame(
        &self,
        seq: u32,
        values: &[f64],
        now_ns: Option<u64>,
        out: &mut [u8],
    ) -> Result<usize, WireError> {
        let ts = match (now_ns, self.wall_offset) {
            (Some(t), Some(off)) => wall_stamp(t, off),
            _ => Timestamp::default(),
        };
        let e = Emit {
            seq,
            source: self.dev_id,
            ts,
            ints: self.tx_ints,
        };
        self.format.encode_with(&e, values, out)
    }

    /// Encode and send one frame without blocking; no round-trip bookkeeping and no sender
    /// timestamp. O(values).
    pub fn send(&mut self, seq: u32, values: &[f64]) -> SendOutcome {
        self.send_stamped(seq, values, None)
    }

    fn send_stamped(&mut self, seq: u32, values: &[f64], now_ns: Option<u64>) -> SendOutcome {
        let mut tx = std::mem::take(&mut self.tx);
        let encoded = self.encode_frame(seq, values, now_ns, &mut tx);
        self.tx = tx;
        let n = match encoded {
            Ok(n) => n,
            Err(e) => {
                self.stats.encode_errors += 1;
                return SendOutcome::Encode(e);
            }
        };
        self.tx_len = n;
        let frame = self.tx.get(..n).unwrap_or(&[]);
        loop {
            return match self.sock.send_to(frame, self.remote) {
                Ok(n) => {
                    self.stats.sent += 1;
                    SendOutcome::Sent(n)
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    self.stats.send_would_block += 1;
                    SendOutcome::WouldBlock
                }
                Err(e) => {
                    self.stats.send_errors += 1;
                    SendOutcome::Error(e.kind())
                }
            };
        }
    }

    /// [`send`](Self::send) with the sender timestamp of `now_ns`, and if sent remember
    /// `now_ns` for the round trip of `seq`.
    pub fn send_at(&mut self, seq: u32, values: &[f64], now_ns: u64) -> SendOutcome {
        let out = self.send_stamped(seq, values, Some(now_ns));
        if matches!(out, SendOutcome::Sent(_)) {
            self.stats.note_sent(seq, now_ns);
        }
        out
    }

    /// The bytes of the last datagram encoded for sending (as put on the wire when the send
    /// returned [`SendOutcome::Sent`]).
    pub fn sent_bytes(&self) -> &[u8] {
        self.tx.get(..self.tx_len).unwrap_or(&[])
    }

    /// Set CLOCK_REALTIME − `now_ns` (ns): the caller reads both clocks at its boundary (the
    /// executor, once per cycle) and the link uses the offset to stamp villas frames and to
    /// measure one-way delays; it never reads a clock itself. O(1).
    pub fn set_wall_offset(&mut self, offset_ns: i64) {
        self.wall_offset = Some(offset_ns);
    }
}

#[cfg(any(target_os = "linux", target_os = "android", target_os = "fuchsia"))]
fn bind_device(sock: &Socket, dev: &str) -> Result<(), LinkError> {
    op("SO_BINDTODEVICE", sock.bind_device(Some(dev.as_bytes())))
}

#[cfg(not(any(target_os = "linux", target_os = "android", target_os = "fuchsia")))]
fn bind_device(_sock: &Socket, _dev: &str) -> Result<(), LinkError> {
    Err(LinkError {
        op: "SO_BINDTODEVICE",
        source: io::Error::new(io::ErrorKind::Unsupported, "not supported on this OS"),
    })
}

#[cfg(any(target_os = "linux", target_os = "android", target_os = "fuchsia"))]
fn set_tclass(sock: &Socket, tos: u32) -> Result<(), LinkError> {
    op("IPV6_TCLASS", sock.set_tclass_v6(tos))
}

#[cfg(not(any(target_os = "linux", target_os = "android", target_os = "fuchsia")))]
fn set_tclass(_sock: &Socket, _tos: u32) -> Result<(), LinkError> {
    Err(LinkError {
        op: "IPV6_TCLASS",
        source: io::Error::new(io::ErrorKind::Unsupported, "not supported on this OS"),
    })
}

/// What the firmware cycle needs of a link: the UDP [`Link`], or a stand-in (recorded frames
/// for `resync replay`, a fault-injecting wrapper in tests). Same contract as [`Link`]:
/// non-blocking, no allocation, time passed in.
pub trait Transport {
    /// See [`Link::recv_latest`]: the newest frame's header and its bytes as received (by
    /// this transport: a fault injector hands on the bytes as it delivers them).
    fn recv_latest(&mut self, now_ns: u64, values: &mut [f64]) -> Option<Received<'_>>;
    /// See [`Link::send_at`].
    fn send_at(&mut self, seq: u32, values: &[f64], now_ns: u64) -> SendOutcome;
    /// See [`Link::sent_bytes`]: the datagram the last `send_at` sent (a fault injector: the
    /// frame as it offered it to the injected network, before loss, damage or delay).
    fn sent_bytes(&self) -> &[u8];
    /// See [`Link::encode_frame`] (with `now_ns`). Default: this transport's format, with
    /// `dev_id` 0, no timestamp and no integer slots (`Format::encode`).
    fn encode(
        &self,
        seq: u32,
        values: &[f64],
        _now_ns: u64,
        out: &mut [u8],
    ) -> Result<usize, WireError> {
        self.format().encode(seq, 0, values, out)
    }
    /// See [`Link::set_wall_offset`]; a transport with no sender timestamps ignores it.
    fn set_wall_offset(&mut self, _offset_ns: i64) {}
    /// Decode a received datagram as this transport does (its format and, for villas-binary,
    /// its integer slots). O(values), no allocation.
    fn decode(&self, bytes: &[u8], out: &mut [f64]) -> Result<Header, WireError> {
        self.format().decode(bytes, out)
    }
    /// See [`Link::stats`].
    fn stats(&self) -> LinkStats;
    /// See [`Link::format`].
    fn format(&self) -> Format;
    /// Peer restarts seen so far (`stats().seq.restarts`), without copying the whole
    /// statistics: the cycle asks on every poll. O(1).
    fn peer_restarts(&self) -> u64 {
        self.stats().seq.restarts
    }
    /// The round trips so far (`stats().rtt`), without copying the whole statistics: a
    /// monitored cycle asks every cycle (`controller::live`). O(1).
    fn rtt(&self) -> RttStats {
        self.stats().rtt
    }
    /// The fault injector's counters, if this transport is one
    /// ([`crate::fault::FaultyTransport`]); `None` for a plain link.
    fn fault_stats(&self) -> Option<crate::fault::FaultStats> {
        None
    }
}

/// A [`Transport`] around another that changes part of what it does: a fault injector
/// ([`crate::fault::FaultyTransport`]), the controller-side attack, a measuring probe.
/// Implementing it implements [`Transport`]: every method the wrapper does not define is the
/// inner transport's, so a wrapper writes only what it changes. The forwarding is static (no
/// `dyn`), as cheap as calling the inner transport.
pub trait TransportWrapper {
    /// The transport wrapped.
    type Inner: Transport;
    /// The transport wrapped.
    fn inner(&self) -> &Self::Inner;
    /// The transport wrapped, mutably.
    fn inner_mut(&mut self) -> &mut Self::Inner;
    /// [`Transport::recv_latest`]; default: the inner transport's.
    fn recv_latest(&mut self, now_ns: u64, values: &mut [f64]) -> Option<Received<'_>> {
        self.inner_mut().recv_latest(now_ns, values)
    }
    /// [`Transport::send_at`]; default: the inner transport's.
    fn send_at(&mut self, seq: u32, values: &[f64], now_ns: u64) -> SendOutcome {
        self.inner_mut().send_at(seq, values, now_ns)
    }
    /// [`Transport::sent_bytes`]; default: the inner transport's.
    fn sent_bytes(&self) -> &[u8] {
        self.inner().sent_bytes()
    }
    /// [`Transport::encode`]; default: the inner transport's.
    fn encode(
        &self,
        seq: u32,
        values: &[f64],
        now_ns: u64,
        out: &mut [u8],
    ) -> Result<usize, WireError> {
        self.inner().encode(seq, values, now_ns, out)
    }
    /// [`Transport::set_wall_offset`]; default: the inner transport's.
    fn set_wall_offset(&mut self, offset_ns: i64) {
        self.inner_mut().set_wall_offset(offset_ns);
    }
    /// [`Transport::decode`]; default: the inner transport's.
    fn decode(&self, bytes: &[u8], out: &mut [f64]) -> Result<Header, WireError> {
        self.inner().decode(bytes, out)
    }
    /// [`Transport::stats`]; default: the inner transport's.
    fn stats(&self) -> LinkStats {
        self.inner().stats()
    }
    /// [`Transport::format`]; default: the inner transport's.
    fn format(&self) -> Format {
        self.inner().format()
    }
    /// [`Transport::peer_restarts`]; default: the inner transport's.
    fn peer_restarts(&self) -> u64 {
        self.inner().peer_restarts()
    }
    /// [`Transport::rtt`]; default: the inner transport's.
    fn rtt(&self) -> RttStats {
        self.inner().rtt()
    }
    /// [`Transport::fault_stats`]; default: the inner transport's.
    fn fault_stats(&self) -> Option<crate::fault::FaultStats> {
        self.inner().fault_stats()
    }
}

impl<W: TransportWrapper> Transport for W {
    fn recv_latest(&mut self, now_ns: u64, values: &mut [f64]) -> Option<Received<'_>> {
        TransportWrapper::recv_latest(self, now_ns, values)
    }
    fn send_at(&mut self, seq: u32, values: &[f64], now_ns: u64) -> SendOutcome {
        TransportWrapper::send_at(self, seq, values, now_ns)
    }
    fn sent_bytes(&self) -> &[u8] {
        TransportWrapper::sent_bytes(self)
    }
    fn encode(
        &self,
        seq: u32,
        values: &[f64],
        now_ns: u64,
        out: &mut [u8],
    ) -> Result<usize, WireError> {
        TransportWrapper::encode(self, seq, values, now_ns, out)
    }
    fn set_wall_offset(&mut self, offset_ns: i64) {
        TransportWrapper::set_wall_offset(self, offset_ns);
    }
    fn decode(&self, bytes: &[u8], out: &mut [f64]) -> Result<Header, WireError> {
        TransportWrapper::decode(self, bytes, out)
    }
    fn stats(&self) -> LinkStats {
        TransportWrapper::stats(self)
    }
    fn format(&self) -> Format {
        TransportWrapper::format(self)
    }
    fn peer_restarts(&self) -> u64 {
        TransportWrapper::peer_restarts(self)
    }
    fn rtt(&self) -> RttStats {
        TransportWrapper::rtt(self)
    }
    fn fault_stats(&self) -> Option<crate::fault::FaultStats> {
        TransportWrapper::fault_stats(self)
    }
}

impl Transport for Link {
    fn recv_latest(&mut self, now_ns: u64, values: &mut [f64]) -> Option<Received<'_>> {
        Link::recv_latest(self, now_ns, values)
    }
    fn send_at(&mut self, seq: u32, values: &[f64], now_ns: u64) -> SendOutcome {
        Link::send_at(self, seq, values, now_ns)
    }
    fn sent_bytes(&self) -> &[u8] {
        Link::sent_bytes(self)
    }
    fn encode(
        &self,
        seq: u32,
        values: &[f64],
        now_ns: u64,
        out: &mut [u8],
    ) -> Result<usize, WireError> {
        self.encode_frame(seq, values, Some(now_ns), out)
    }
    fn set_wall_offset(&mut self, offset_ns: i64) {
        Link::set_wall_offset(self, offset_ns);
    }
    fn decode(&self, bytes: &[u8], out: &mut [f64]) -> Result<Header, WireError> {
        self.format.decode_with(bytes, out, self.rx_ints)
    }
    fn stats(&self) -> LinkStats {
        Link::stats(self)
    }
    fn format(&self) -> Format {
        Link::format(self)
    }
    fn peer_restarts(&self) -> u64 {
        self.stats.seq.restarts
    }
    fn rtt(&self) -> RttStats {
        self.stats.rtt
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_serde() {
        let j = r#"{"local":"0.0.0.0:50001","remote":"192.0.2.10:50000",
                    "format":"villas-binary","dscp":46,"rcvbuf":262144}"#;
        let c: LinkConfig = serde_json::from_str(j).unwrap();
        assert_eq!(c.format, Format::VillasBinary);
        assert_eq!(c.dscp, Some(46));
        assert_eq!(c.restart_after, DEFAULT_RESTART_AFTER);
        assert!(!c.reuse_addr);
    }
}
