//! resync controller: the resilient secondary control law of the paper
//! (`shared/paper/resilient-secondary-control.tex`), its communication graph, the
//! fixed-period loop and watchdogs, and the pieces of the `resync` binary.

pub mod graph;
pub mod law;
pub mod plot;
pub mod report;
pub mod scenario;
pub mod sim;
pub mod sim_cmd;
pub mod executor;
pub mod frame_cmd;
pub mod record;
pub mod rtsys;
pub mod telemetry;
pub mod watchdog;
