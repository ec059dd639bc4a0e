//! `hil-bridge`: everything between the controller and the OP5650 (or its software twin) that
//! is not control.
//!
//! - [`wire`]: the three datagram formats (`opal-asyncip`, `villas-binary`, `raw`) as zero-copy
//!   views plus parse/emit representations. No allocation, no panics on any input.
//! - [`signals`]: which named value sits in which slot, per direction, validated at load and
//!   resolved once into index layouts the cycle uses without string work.
//! - [`seq`]: the wrapping sequence-number tracker (lost, reordered, duplicate, stale, restart),
//!   reusable by a fault-injection layer.
//! - [`link`]: the UDP endpoint (socket2) with its [`link::LinkStats`].
//! - [`fault`]: a seeded fault injector wrapping any [`link::Transport`] (tests, `resync sil --faults`).
//!
//! The library never reads a clock: every function that needs the time takes `now_ns: u64`.
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod fault;
pub mod link;
pub mod seq;
pub mod signals;
pub mod wire;
