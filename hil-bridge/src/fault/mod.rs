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
//!
//! The parts, one concept each: `spec` ([`FaultSpec`], the `--faults` spec and its parser),
//! `fate` (one datagram's draws from its direction's seeded stream — `resync_rng`'s SplitMix64,
//! one per direction, seeded from [`FaultSpec::seed`] — and what they and the spec do to it), `queue` (the delay queue of held datagrams), `stats` ([`FaultStats`]) and
//! `transport` ([`FaultyTransport`], the `impl Transport`).
//!
//! [`Transport`]: crate::link::Transport
//! [`Transport::recv_latest`]: crate::link::Transport::recv_latest
//! [`Transport::send_at`]: crate::link::Transport::send_at
//! [`Format::encode`]: crate::wire::Format::encode
//! [`Format::decode`]: crate::wire::Format::decode
//! [`SeqTracker`]: crate::seq::SeqTracker

mod fate;
mod queue;
mod spec;
mod stats;
mod transport;

pub use queue::{FAULT_MAX_VALUES, QUEUE_CAPACITY};
pub use spec::{DirFaults, FaultSpec, FaultSpecError, MAX_CUTS, MAX_DELAY_US};
pub use stats::{DirStats, FaultSpecSummary, FaultStats};
pub use transport::FaultyTransport;
