//! resync's firmware library: the resilient secondary control law of the paper
//! (`shared/paper/resilient-secondary-control.tex`), its communication graph, the fixed-period
//! executor, the watchdogs, the firmware cycle and the threads that run it. It knows nothing of
//! argument parsing, plotting, report files or the plant model: those are the `resync` CLI's.
//!
//! Time is [`time::Nanos`] throughout; only the executor reads a clock. `unsafe` lives in
//! [`rtsys`] alone (the OS requests: scheduling, memory locking, signals).

#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod authority;
pub mod delay;
pub mod divergence;
pub mod executor;
pub mod firmware;
pub mod graph;
pub mod law;
pub mod live;
pub mod neighbour;
pub mod record;
pub mod rtsys;
pub mod runtime;
pub mod telemetry;
pub mod time;
pub mod watchdog;

#[cfg(test)]
mod paper;
