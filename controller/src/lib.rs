//! resync controller: the resilient secondary control law of the paper
//! (`shared/paper/resilient-secondary-control.tex`), its communication graph, the
//! fixed-period loop and watchdogs, and the pieces of the `resync` binary.

pub mod authority;
pub mod bench_cmd;
pub mod delay;
pub mod executor;
pub mod firmware;
pub mod frame_cmd;
pub mod graph;
pub mod hil_cmd;
pub mod law;
pub mod plot;
pub mod record;
pub mod replay;
pub mod report;
pub mod rtsys;
pub mod scenario;
pub mod sim;
pub mod sim_cmd;
pub mod soak_cmd;
pub mod telemetry;
pub mod tolerance;
pub mod watchdog;
