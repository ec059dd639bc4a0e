//! One module per `resync` subcommand (`bench` has its own tree).

pub mod frame;
pub mod hil;
pub mod plant;
pub mod replay;
pub mod sim;
pub mod soak;
