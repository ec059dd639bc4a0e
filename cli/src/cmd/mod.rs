//! One module per `resync` subcommand (`bench` has its own tree), and the run's logger sink
//! (`sink`), which `sil`, `run`, `soak`, `agent` and `replay` share.

pub mod frame;
pub mod hil;
pub mod plant;
pub mod replay;
pub mod sim;
pub(crate) mod sink;
pub mod soak;
