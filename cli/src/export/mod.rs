//! What `resync plant` writes: the scenario's plant as a lab needs it to build the same network
//! in its own model and to check it against the reference tool (`docs/outputs.md`, "resync
//! plant").
//!
//! * [`network`] — `network.json`, the elements;
//! * [`steady`] — `steady.json`, the settled state with secondary control off;
//! * [`dss`] — `network.dss`, a standalone OpenDSS script of the same network with the DGs at
//!   their steady output;
//! * [`layout`] and [`diagram`] — `single-line.png`, the network with the communication graph.

pub mod diagram;
pub mod dss;
pub mod layout;
pub mod network;
pub mod steady;
