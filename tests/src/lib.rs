//! The shared test kit of the resync workspace. End-to-end tests live in `tests/tests/`; this
//! library holds what tests of several crates use:
//!
//! - [`alloc`]: the counting global allocator of the "allocates nothing" tests;
//! - [`bands`]: the paper's bands, asserted on a run's summary;
//! - [`net`]: free loopback ports;
//! - [`emu`]: the `op5650-emu` binary, built and waited for;
//! - [`run`]: reading a run's `summary.json` and `timeseries.csv`, one run at a time;
//! - [`peer`]: a lab for `resync run` against a peer script (skipped without python3).
//!
//! Every workspace crate takes it as a dev-dependency, so its normal dependencies include
//! no workspace crate (a crate whose tests use the kit): that would be a dependency cycle.
#![deny(unsafe_code)]
#![warn(missing_docs)]

#[allow(unsafe_code)]
pub mod alloc;
pub mod bands;
pub mod emu;
pub mod net;
pub mod peer;
pub mod run;

pub use alloc::{count, CountingAllocator};
pub use bands::{assert_bands, VOD_BAND_V};
pub use emu::{emulator_binary, spawn_emulator, wait_listening, wait_listening_all};
pub use net::{free_port, sh};
pub use peer::{peer_lab, peer_report, python3_available, PeerLab};
pub use run::{json_u64, last_row_t, one_at_a_time, stop_flag, summary_json};
