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

use crate::seq::{SeqCounts, SeqEvent, SeqTracker, DEFAULT_RESTART_AFTER};
use crate::signals::echoed_seq;
use crate::wire::{Format, Header, WireError};

/// Largest datagram the link reads (bigger ones cannot exist over UDP/IPv4).
pub const MAX_DATAGRAM: usize = 65_536;
/// Most values one received frame may carry through the link.
pub const MAX_LINK_VALUES: usize = 1024;
/// Depth of the send-time ring used for round trips: an echo older than this many sends is
/// not matched (counted in [`RttStats::unmatched`]).
pub const RTT_RING: usize = 64;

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
    /// Slot of `seq` in received values, for `raw` frames that have no header (default 0,
    /// the default maps' order). Ignored by formats with a sequence in the header.
    #[serde(default)]
    pub seq_slot: Option<usize>,
    /// Slot of `echo_seq` in received values; when set, round trips are measured.
    #[serde(default)]
    pub echo_slot: Option<usize>,
    /// Backward sequence jump taken as a peer restart (see [`crate::seq`]).
    #[serde(default = "default_restart_after")]
    pub restart_after: u32,
    /// A jump back beyond `restart_after` is a restart only once three consecutive numbers
    /// confirm it, so one replayed old frame is stale, not the newest (default true; see
    /// [`crate::seq`]).
    #[serde(default = "default_confirm_restart")]
    pub confirm_restart: bool,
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
            echo_slot: None,
            restart_after: DEFAULT_RESTART_AFTER,
            confirm_restart: default_confirm_restart(),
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

/// Malformed datagrams by reason (one counter per [`crate::wire::ErrorKind`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct MalformedCounts {
    /// Datagrams refused as [`WireError::Truncated`].
    pub truncated: u64,
    /// Datagrams refused as [`WireError::LengthMismatch`].
    pub length_mismatch: u64,
    /// Datagrams refused as [`WireError::BadMsgLen`].
    pub bad_msg_len: u64,
    /// Datagrams refused as [`WireError::TooManyValues`].
    pub too_many_values: u64,
    /// Datagrams refused as [`WireError::BufferTooSmall`].
    pub buffer_too_small: u64,
    /// Datagrams refused as [`WireError::BadVersion`].
    pub bad_version: u64,
    /// Datagrams refused as [`WireError::BadType`].
    pub bad_type: u64,
    /// Datagrams refused as [`WireError::BadReserved`].
    pub bad_reserved: u64,
    /// Datagrams refused as [`WireError::FieldRange`].
    pub field_range: u64,
}

impl MalformedCounts {
    /// Count one error. O(1).
    pub fn count(&mut self, e: &WireError) {
        let c = match e {
            WireError::Truncated { .. } => &mut self.truncated,
            WireError::LengthMismatch { .. } => &mut self.length_mismatch,
            WireError::BadMsgLen { .. } => &mut self.bad_msg_len,
            WireError::TooManyValues { .. } => &mut self.too_many_values,
            WireError::BufferTooSmall { .. } => &mut self.buffer_too_small,
            WireError::BadVersion { .. } => &mut self.bad_version,
            WireError::BadType { .. } => &mut self.bad_type,
            WireError::BadReserved { .. } => &mut self.bad_reserved,
            WireError::FieldRange { .. } => &mut self.field_range,
        };
        *c += 1;
    }

    /// All malformed datagrams.
    pub fn total(&self) -> u64 {
        self.truncated
            + self.length_mismatch
            + self.bad_msg_len
            + self.too_many_values
            + self.buffer_too_small
            + self.bad_version
            + self.bad_type
            + self.bad_reserved
            + self.field_range
    }
}

/// Round-trip times measured from echoed sequence numbers, in nanoseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct RttStats {
    /// Round trips measured.
    pub samples: u64,
    /// Most recent.
    pub last_ns: u64,
    /// Smallest (0 while `samples == 0`).
    pub min_ns: u64,
    /// Largest.
    pub max_ns: u64,
    /// Sum, for the mean (u64 ns: centuries of accumulated round trips).
    pub sum_ns: u64,
    /// Echoes of a number not (or no longer) in the send ring.
    pub unmatched: u64,
}

impl RttStats {
    /// Mean round trip, if any was measured.
    pub fn mean_ns(&self) -> Option<u64> {
        self.sum_ns.checked_div(self.samples)
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct SentAt {
    seq: u32,
    t_ns: u64,
    /// A send was recorded in this slot.
    filled: bool,
    /// Not echoed yet.
    pending: bool,
}

/// Link counters. `Copy`, serialisable, wide (u64) counters.
///
/// Accounting of received datagrams: `datagrams = foreign + malformed.total() + received_ok`,
/// and `received_ok = seq.in_order + seq.reordered + seq.duplicated + seq.stale` (frames
/// without a sequence number count as in order). `seq.lost` counts numbers skipped and never
/// seen late.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct LinkStats {
    /// Datagrams read from the socket, from anyone.
    pub datagrams: u64,
    /// From an address other than the configured remote; dropped.
    pub foreign: u64,
    /// From the remote but refused by the codec.
    pub malformed: MalformedCounts,
    /// From the remote and decoded.
    pub received_ok: u64,
    /// Sequence classification of `received_ok`.
    pub seq: SeqCounts,
    /// Newest-so-far frames overtaken by an even newer one in the same drain (never handed
    /// to the cycle).
    pub superseded: u64,
    /// Receive errors other than would-block.
    pub recv_errors: u64,
    /// Frames sent.
    pub sent: u64,
    /// Frames dropped because the send buffer was full.
    pub send_would_block: u64,
    /// Other send errors.
    pub send_errors: u64,
    /// Frames the encoder refused (too many values, …).
    pub encode_errors: u64,
    /// Round trips.
    pub rtt: RttStats,
    #[serde(skip)]
    tracker: SeqTracker,
    #[serde(skip)]
    ring: SendRing,
}

/// Send times by `seq mod RTT_RING` (a newtype: arrays this long have no `Default`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct SendRing([SentAt; RTT_RING]);

impl Default for SendRing {
    fn default() -> Self {
        SendRing([SentAt::default(); RTT_RING])
    }
}

impl LinkStats {
    /// Counters at zero; the sequence tracker with threshold `restart_after`, confirming far
    /// restarts if `confirm_restart`.
    pub fn new(restart_after: u32, confirm_restart: bool) -> LinkStats {
        LinkStats {
            tracker: SeqTracker::new(restart_after).confirm_restarts(confirm_restart),
            ..LinkStats::default()
        }
    }

    /// Count a datagram from the remote that decoded, with its sequence number if it has
    /// one: returns true if it is the newest so far (the one to act on). Frames without a
    /// sequence number count as in order. O(1).
    pub fn count_decoded(&mut self, seq: Option<u32>) -> bool {
        self.received_ok += 1;
        match seq {
            Some(s) => self.observe_seq(s).is_newest(),
            None => {
                self.seq.in_order += 1;
                true
            }
        }
    }

    /// Classify a received sequence number and count it. O(1).
    pub fn observe_seq(&mut self, seq: u32) -> SeqEvent {
        let ev = self.tracker.observe(seq);
        self.seq.apply(ev);
        ev
    }

    /// Count a datagram the codec refused.
    pub fn count_malformed(&mut self, e: &WireError) {
        self.malformed.count(e);
    }

    /// Remember that `seq` was sent at `now_ns`, for [`observe_echo`](Self::observe_echo).
    /// O(1): the ring slot is `seq mod RTT_RING`.
    pub fn note_sent(&mut self, seq: u32, now_ns: u64) {
        if let Some(slot) = self.ring.0.get_mut(seq as usize % RTT_RING) {
            *slot = SentAt {
                seq,
                t_ns: now_ns,
                filled: true,
                pending: true,
            };
        }
    }

    /// The peer echoes `echo_seq`, observed at `now_ns`: returns the round trip the first
    /// time a sent number is echoed (later repeats of the same echo return `None` and count
    /// nothing; an echo not in the ring counts as unmatched). O(1).
    pub fn observe_echo(&mut self, echo_seq: u32, now_ns: u64) -> Option<u64> {
        let slot = self.ring.0.get_mut(echo_seq as usize % RTT_RING)?;
        if !slot.filled || slot.seq != echo_seq {
            self.rtt.unmatched += 1;
            return None;
        }
        if !slot.pending {
            return None;
        }
        slot.pending = false;
        let rtt = now_ns.saturating_sub(slot.t_ns);
        let r = &mut self.rtt;
        r.min_ns = if r.samples == 0 {
            rtt
        } else {
            r.min_ns.min(rtt)
        };
        r.max_ns = r.max_ns.max(rtt);
        r.samples += 1;
        r.last_ns = rtt;
        r.sum_ns = r.sum_ns.saturating_add(rtt);
        Some(rtt)
    }

    /// Forget the peer's sequence (counters stay).
    pub fn reset_seq(&mut self) {
        self.tracker.reset();
    }

    /// The sequence tracker's newest number.
    pub fn newest_seq(&self) -> Option<u32> {
        self.tracker.newest()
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
    echo_slot: Option<usize>,
    rx: Box<[u8]>,
    tx: Box<[u8]>,
    scratch: Box<[f64]>,
    stats: LinkStats,
    buffers: (usize, usize),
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
            echo_slot: cfg.echo_slot,
            rx: vec![0u8; MAX_DATAGRAM].into_boxed_slice(),
            tx: vec![0u8; MAX_DATAGRAM].into_boxed_slice(),
            scratch: vec![0f64; MAX_LINK_VALUES].into_boxed_slice(),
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
    /// `values` and return its header, or `None` if no new frame arrived.
    ///
    /// `values.len()` is the capacity (for `raw`: exactly the map's slot count). Older,
    /// duplicate, malformed and foreign datagrams are counted and dropped; `values` is
    /// written only for a frame that is returned. Round trips are observed from
    /// `echo_slot` of the returned frame. O(datagrams queued × values), no allocation.
    pub fn recv_latest(&mut self, now_ns: u64, values: &mut [f64]) -> Option<Header> {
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
            let h = match self.format.decode(bytes, scratch) {
                Ok(h) => h,
                Err(e) => {
                    self.stats.count_malformed(&e);
                    continue;
                }
            };
            let seq = h.seq.or_else(|| {
                let slot = self.seq_slot.unwrap_or(0);
                matches!(self.format, Format::Raw { .. })
                    .then(|| scratch.get(slot).map(|v| *v as u32))
                    .flatten()
            });
            if !self.stats.count_decoded(seq) {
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
            best = Some(h);
        }
        best
    }

    /// Encode and send one frame without blocking; no round-trip bookkeeping. O(values).
    pub fn send(&mut self, seq: u32, values: &[f64]) -> SendOutcome {
        let n = match self.format.encode(seq, self.dev_id, values, &mut self.tx) {
            Ok(n) => n,
            Err(e) => {
                self.stats.encode_errors += 1;
                return SendOutcome::Encode(e);
            }
        };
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

    /// [`send`](Self::send), and if sent remember `now_ns` for the round trip of `seq`.
    pub fn send_at(&mut self, seq: u32, values: &[f64], now_ns: u64) -> SendOutcome {
        let out = self.send(seq, values);
        if matches!(out, SendOutcome::Sent(_)) {
            self.stats.note_sent(seq, now_ns);
        }
        out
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
    /// See [`Link::recv_latest`].
    fn recv_latest(&mut self, now_ns: u64, values: &mut [f64]) -> Option<Header>;
    /// See [`Link::send_at`].
    fn send_at(&mut self, seq: u32, values: &[f64], now_ns: u64) -> SendOutcome;
    /// See [`Link::stats`].
    fn stats(&self) -> LinkStats;
    /// See [`Link::format`].
    fn format(&self) -> Format;
    /// Peer restarts seen so far (`stats().seq.restarts`), without copying the whole
    /// statistics: the cycle asks on every poll. O(1).
    fn peer_restarts(&self) -> u64 {
        self.stats().seq.restarts
    }
    /// The fault injector's counters, if this transport is one
    /// ([`crate::fault::FaultyTransport`]); `None` for a plain link.
    fn fault_stats(&self) -> Option<crate::fault::FaultStats> {
        None
    }
}

impl Transport for Link {
    fn recv_latest(&mut self, now_ns: u64, values: &mut [f64]) -> Option<Header> {
        Link::recv_latest(self, now_ns, values)
    }
    fn send_at(&mut self, seq: u32, values: &[f64], now_ns: u64) -> SendOutcome {
        Link::send_at(self, seq, values, now_ns)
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
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rtt_ring() {
        let mut s = LinkStats::new(1024, true);
        s.note_sent(10, 1_000);
        s.note_sent(11, 2_000);
        assert_eq!(s.observe_echo(10, 1_500), Some(500));
        assert_eq!(s.observe_echo(10, 1_900), None, "repeat echo counts once");
        assert_eq!(s.observe_echo(11, 2_300), Some(300));
        assert_eq!(s.rtt.samples, 2);
        assert_eq!((s.rtt.min_ns, s.rtt.max_ns, s.rtt.last_ns), (300, 500, 300));
        assert_eq!(s.rtt.mean_ns(), Some(400));
        // Overwritten after RTT_RING sends: unmatched.
        s.note_sent(10 + RTT_RING as u32, 9_000);
        assert_eq!(s.observe_echo(10, 9_100), None);
        assert_eq!(s.rtt.unmatched, 1);
        assert_eq!(s.observe_echo(999, 9_100), None);
        assert_eq!(s.rtt.unmatched, 2);
    }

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

    #[test]
    fn stats_serialise() {
        let s = LinkStats::new(100, true);
        let j = serde_json::to_value(s).unwrap();
        assert_eq!(j["seq"]["lost"], 0);
        assert_eq!(j["malformed"]["truncated"], 0);
        assert!(j.get("tracker").is_none());
    }
}
