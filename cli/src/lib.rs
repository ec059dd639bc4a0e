//! `resync`, the command-line tool around the firmware library (`controller`): scenarios
//! (loading and validating `scenarios/*.toml`), what a run leaves behind (`report`, `plot`), the
//! single-threaded simulation (`sim`), the plant's export (`export`), the commands (`cmd`), the distributed controller's agents and their orchestration (`distributed`), the live
//! monitor of a run (`monitor`) and the timing benchmarks (`bench`).

#![deny(unsafe_code)]

#[macro_use]
pub mod exit;
pub mod bench;
pub mod cmd;
pub mod distributed;
pub mod export;
pub mod inject;
pub mod monitor;
pub mod plot;
pub mod progress;
pub mod report;
pub mod scenario;
pub mod sim;
