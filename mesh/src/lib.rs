//! resync's neighbour exchange over Zenoh (`docs/distributed.md`, "The exchange over Zenoh"):
//! the middleware side of one distributed agent. The agent's real-time cycle talks only to the
//! lock-free channels of [`controller::neighbour`]; a [`Mesh`] takes the other ends, publishes
//! the agent's [`StateMsg`](controller::neighbour::StateMsg) on
//! `resync/<scenario>/<dg>/state` from a thread of its own, and hands the neighbours' messages,
//! decoded and checked, to the RT side's inbox from Zenoh's receive callbacks.
//!
//! The session is a Zenoh *peer* that listens and connects only where it is told
//! ([`MeshConfig`]): no router, multicast and gossip scouting off, TCP the only transport
//! compiled in. Zenoh's tokio runtime threads are capped per process by [`runtime`]. By
//! default the links are mutual TLS and Zenoh's access control lets each neighbour publish
//! its own key only (`security`); what Zenoh refused is counted by [`observe`].
//!
//! One concept a module: `config` (what an agent is told), `keys` (the key expressions),
//! `session` (the Zenoh configuration), `stats` (the counters and their summary), `mesh` (the
//! session, its publisher thread and subscribers), `runtime` (Zenoh's thread pools),
//! `security` (TLS and the access control), `certs` (the lab's certificates), `observe` (Zenoh's refusals, counted), `error`.

#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod certs;
mod config;
mod error;
mod keys;
mod mesh;
pub mod observe;
pub mod runtime;
mod security;
mod session;
mod stats;

pub use config::MeshConfig;
pub use error::MeshError;
pub use keys::state_key;
pub use mesh::Mesh;
pub use observe::Refusals;
pub use security::TlsFiles;
pub use stats::{DecodeErrors, KeyStats, MeshStats};
