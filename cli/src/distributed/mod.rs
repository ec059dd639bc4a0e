//! The distributed controller (`docs/distributed.md`): one agent per DG (`resync agent`), the
//! deployment file that says where each one is, the lab certificates of their mutual TLS
//! (`resync certs`), a restarted agent's resumed gains, and `resync sil --distributed`, which runs them against the twin and
//! merges their outputs.

pub mod agent;
pub mod certs;
pub mod config;
pub mod merge;
pub mod resume;
pub mod sil;
