//! The mesh's counters: relaxed atomics bumped by the publisher thread and by Zenoh's receive
//! callbacks (one `fetch_add` a message), read into a serialisable [`MeshStats`] for a run's
//! summary.

use crate::observe::Refusals;
use controller::neighbour::MsgError;
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};

/// What a mesh did, for a run's summary.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct MeshStats {
    /// The key this agent publishes on.
    pub key: String,
    /// Mutual TLS and access control on (false: plain TCP, `--insecure`).
    pub tls: bool,
    /// Messages handed to Zenoh (`put` returned Ok). With congestion control `Drop`, Zenoh
    /// may still drop one on a congested link without saying so.
    pub published: u64,
    /// `put`s Zenoh refused (the session closing, say).
    pub put_errors: u64,
    /// Neighbours' messages accepted here that the RT side's inbox had no room for
    /// ([`controller::neighbour::InboxTx::dropped`]).
    pub inbox_dropped: u64,
    /// By subscribed key.
    pub received: BTreeMap<String, KeyStats>,
    /// What Zenoh itself refused in this process: TLS handshakes, access-control decisions
    /// (`observe`).
    pub refused: Refusals,
}

/// One subscribed key's messages.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct KeyStats {
    /// Samples that arrived on the key, whatever they held.
    pub received: u64,
    /// Decoded, from the expected sender, and handed to the RT side.
    pub delivered: u64,
    /// Decoded, but `from` was not the follower index `expect` gives this key's DG.
    pub wrong_sender: u64,
    /// Not a [`controller::neighbour::StateMsg`], by reason.
    pub decode_errors: DecodeErrors,
}

/// Samples that did not decode, by [`MsgError`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct DecodeErrors {
    /// Not 40 bytes (a delete sample has none).
    pub length: u64,
    /// Without the `RSN1` magic.
    pub magic: u64,
    /// With a NaN or infinite value.
    pub non_finite: u64,
}

/// The publisher thread's counters.
#[derive(Debug, Default)]
pub(crate) struct PubCounters {
    pub(crate) published: AtomicU64,
    pub(crate) put_errors: AtomicU64,
}

/// One subscribed key's counters (see [`KeyStats`]).
#[derive(Debug, Default)]
pub(crate) struct KeyCounters {
    received: AtomicU64,
    delivered: AtomicU64,
    wrong_sender: AtomicU64,
    length: AtomicU64,
    magic: AtomicU64,
    non_finite: AtomicU64,
}

/// How one sample on a subscribed key ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Verdict {
    Delivered,
    WrongSender,
    Undecodable(MsgError),
}

impl KeyCounters {
    /// Counts one sample and how it ended. Two relaxed increments.
    pub(crate) fn count(&self, v: Verdict) {
        self.received.fetch_add(1, Ordering::Relaxed);
        let c = match v {
            Verdict::Delivered => &self.delivered,
            Verdict::WrongSender => &self.wrong_sender,
            Verdict::Undecodable(MsgError::Length(_)) => &self.length,
            Verdict::Undecodable(MsgError::Magic) => &self.magic,
            Verdict::Undecodable(MsgError::NonFinite) => &self.non_finite,
        };
        c.fetch_add(1, Ordering::Relaxed);
    }

    pub(crate) fn snapshot(&self) -> KeyStats {
        let r = |a: &AtomicU64| a.load(Ordering::Relaxed);
        KeyStats {
            received: r(&self.received),
            delivered: r(&self.delivered),
            wrong_sender: r(&self.wrong_sender),
            decode_errors: DecodeErrors {
                length: r(&self.length),
                magic: r(&self.magic),
                non_finite: r(&self.non_finite),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_sample_counted_once_by_verdict() {
        let k = KeyCounters::default();
        k.count(Verdict::Delivered);
        k.count(Verdict::Delivered);
        k.count(Verdict::WrongSender);
        k.count(Verdict::Undecodable(MsgError::Length(3)));
        k.count(Verdict::Undecodable(MsgError::Magic));
        k.count(Verdict::Undecodable(MsgError::NonFinite));
        let s = k.snapshot();
        assert_eq!(s.received, 6);
        assert_eq!((s.delivered, s.wrong_sender), (2, 1));
        assert_eq!(
            s.decode_errors,
            DecodeErrors {
                length: 1,
                magic: 1,
                non_finite: 1
            }
        );
    }
}
