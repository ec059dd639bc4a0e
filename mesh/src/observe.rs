//! What Zenoh refuses inside itself, counted for the run's summary. Zenoh 1.10.2 has no API
//! for it (its per-reason drop counters need its `stats` feature and its admin space): a link
//! whose TLS handshake failed never becomes a session, and a message the access control
//! denied never reaches a subscriber. Both are *logged* through `tracing`, so this module
//! installs a process-wide `tracing` subscriber that counts exactly those events and discards
//! everything else (no message of Zenoh's is printed, none is kept beyond its category):
//!
//! - target `zenoh_link_tls`, level WARN: the TLS listener's accept loop refused a connection
//!   (its handshake failed: no client certificate, another CA's, not TLS at all, a timeout),
//!   counted by [`TlsRefusal`] category. (Zenoh then pauses that listener's accept loop for
//!   100 ms: a flood of bad handshakes delays good ones, it does not let them in.)
//! - target `zenoh::net::routing::interceptor::access_control`, level TRACE, an
//!   "is unauthorized" or "authorization error" decision: kept, up to [`KEPT`] distinct ones,
//!   with the subject (the certificate's common name), the action and the key, and counted.
//!   Zenoh decides per link and key expression, for every kind of message at once when it
//!   first meets the key (and caches it), so this counts *decisions*, not messages, and
//!   includes decisions for message kinds never sent; [`refusals_where`] keeps those the
//!   caller calls refusals (the mesh: a certificate the graph gives nothing on that key).
//!
//! One agent per process: the counts are the process's (a bench with two meshes in one
//! process reports both together). Filtering is per call site (`register_callsite`), so every
//! other log statement of Zenoh costs nothing; the ones counted are formatted into a stack
//! buffer, off the real-time thread (they run on Zenoh's threads).

use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::{Mutex, OnceLock};
use tracing::field::{Field, Visit};
use tracing::span::{Attributes, Id, Record};
use tracing::subscriber::Interest;
use tracing::{Event, Level, Metadata, Subscriber};

/// Distinct access-control denials kept with their text.
pub const KEPT: usize = 4096;
const TLS_TARGET: &str = "zenoh_link_tls";
const ACL_TARGET: &str = "zenoh::net::routing::interceptor::access_control";

/// Why a TLS listener refused a connection (from the handshake's error text).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TlsRefusal {
    /// The peer presented no client certificate (mutual TLS is required).
    NoCertificate,
    /// The peer's certificate does not chain to the lab CA.
    UnknownIssuer,
    /// The peer's certificate was refused otherwise (expired, bad signature, wrong usage).
    BadCertificate,
    /// The peer did not speak TLS (plain TCP, say).
    NotTls,
    /// The handshake did not finish in time.
    Timeout,
    /// Anything else the listener logged as a warning.
    Other,
}

impl TlsRefusal {
    fn of(text: &str) -> TlsRefusal {
        if text.contains("no certificates") || text.contains("NoCertificate") {
            TlsRefusal::NoCertificate
        } else if text.contains("UnknownIssuer") || text.contains("UnknownCA") {
            TlsRefusal::UnknownIssuer
        } else if text.contains("invalid peer certificate") || text.contains("BadCertificate") {
            TlsRefusal::BadCertificate
        } else if text.contains("corrupt message") || text.contains("InvalidContentType") {
            TlsRefusal::NotTls
        } else if text.contains("Timeout") || text.contains("timed out") {
            TlsRefusal::Timeout
        } else {
            TlsRefusal::Other
        }
    }
}

/// What Zenoh refused in this process, so far.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Refusals {
    /// Whether the counting subscriber is installed (false: another `tracing` subscriber was
    /// there first, and the counts below are not known).
    pub observed: bool,
    /// Connections the TLS listener refused, by reason.
    pub tls_refused: BTreeMap<TlsRefusal, u64>,
    /// Access-control denials kept (decisions, see the module doc).
    pub acl_denied: u64,
    /// The distinct denials kept: who (the link's subject), what, on which key.
    pub acl_denials: Vec<String>,
}

#[derive(Default)]
struct Counts {
    tls: Mutex<BTreeMap<TlsRefusal, u64>>,
    acl: Mutex<BTreeMap<String, u64>>,
}

static COUNTS: OnceLock<Counts> = OnceLock::new();
static INSTALLED: OnceLock<bool> = OnceLock::new();

/// Installs the counting subscriber as the process's global `tracing` subscriber, once;
/// returns whether it is the one in place. Call before the first Zenoh session opens.
pub fn install() -> bool {
    *INSTALLED.get_or_init(|| {
        COUNTS.get_or_init(Counts::default);
        tracing::subscriber::set_global_default(Counter).is_ok()
    })
}

/// The refusals counted so far in this process, the access-control denials among them those
/// whose text (`"<subject> is unauthorized to <action> on <key>"`) `keep` accepts. Allocates.
pub fn refusals_where(keep: impl Fn(&str) -> bool) -> Refusals {
    let Some(c) = COUNTS.get() else {
        return Refusals::default();
    };
    let acl = c.acl.lock().unwrap_or_else(|e| e.into_inner());
    let kept: Vec<(&String, &u64)> = acl.iter().filter(|(w, _)| keep(w)).collect();
    Refusals {
        observed: INSTALLED.get().copied().unwrap_or(false),
        tls_refused: c.tls.lock().unwrap_or_else(|e| e.into_inner()).clone(),
        acl_denied: kept.iter().map(|(_, n)| **n).sum(),
        acl_denials: kept.into_iter().map(|(w, _)| w.clone()).collect(),
    }
}

/// The subject's certificate common name and the key of a denial's text, if it names them.
pub fn denial_cn_and_key(text: &str) -> (Option<&str>, Option<&str>) {
    let cn = text
        .split_once("CertCommonName(")
        .and_then(|(_, r)| r.split_once(')'))
        .map(|(cn, _)| cn);
    (cn, text.rsplit_once(" on ").map(|(_, k)| k))
}

struct Counter;

fn counted(m: &Metadata<'_>) -> bool {
    m.is_event()
        && ((m.target().starts_with(TLS_TARGET) && *m.level() <= Level::WARN)
            || m.target() == ACL_TARGET)
}

/// An event's `message` written into a fixed buffer (longer text is cut: the categories are
/// at its start).
struct Text {
    buf: [u8; 512],
    len: usize,
}

impl std::fmt::Write for Text {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        let room = self.buf.len() - self.len;
        let mut n = s.len().min(room);
        while !s.is_char_boundary(n) {
            n -= 1;
        }
        self.buf[self.len..self.len + n].copy_from_slice(&s.as_bytes()[..n]);
        self.len += n;
        Ok(())
    }
}

impl Text {
    fn as_str(&self) -> &str {
        std::str::from_utf8(&self.buf[..self.len]).unwrap_or("")
    }
}

impl Visit for Text {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self, "{value:?}");
        }
    }
}

/// `"{zid} on {subject} is unauthorized to {action} on {key}"` → the text without the zid.
fn denial(text: &str) -> Option<&str> {
    [" is unauthorized to ", " has an authorization error to "]
        .into_iter()
        .find(|v| text.contains(v))?;
    Some(text.split_once(" on ").map_or(text, |(_, rest)| rest))
}

impl Subscriber for Counter {
    fn register_callsite(&self, m: &'static Metadata<'static>) -> Interest {
        if counted(m) {
            Interest::always()
        } else {
            Interest::never()
        }
    }

    fn enabled(&self, m: &Metadata<'_>) -> bool {
        counted(m)
    }

    fn new_span(&self, _: &Attributes<'_>) -> Id {
        // No span is ever enabled (`counted` takes events only); an id is still required.
        Id::from_u64(1)
    }

    fn record(&self, _: &Id, _: &Record<'_>) {}

    fn record_follows_from(&self, _: &Id, _: &Id) {}

    fn event(&self, e: &Event<'_>) {
        let Some(c) = COUNTS.get() else {
            return;
        };
        let mut t = Text {
            buf: [0; 512],
            len: 0,
        };
        e.record(&mut t);
        let text = t.as_str();
        if e.metadata().target().starts_with(TLS_TARGET) {
            let mut tls = c.tls.lock().unwrap_or_else(|e| e.into_inner());
            *tls.entry(TlsRefusal::of(text)).or_insert(0) += 1;
        } else if let Some(who) = denial(text) {
            let mut acl = c.acl.lock().unwrap_or_else(|e| e.into_inner());
            if let Some(n) = acl.get_mut(who) {
                *n += 1;
            } else if acl.len() < KEPT {
                acl.insert(who.to_owned(), 1);
            }
        }
    }

    fn enter(&self, _: &Id) {}

    fn exit(&self, _: &Id) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fmt::Write;

    #[test]
    fn reads_the_categories_from_zenohs_texts() {
        assert_eq!(
            TlsRefusal::of("peer sent no certificates. Hint: increase the system open file limit."),
            TlsRefusal::NoCertificate
        );
        assert_eq!(
            TlsRefusal::of("invalid peer certificate: UnknownIssuer. Hint: …"),
            TlsRefusal::UnknownIssuer
        );
        assert_eq!(
            TlsRefusal::of("received corrupt message of type InvalidContentType. Hint: …"),
            TlsRefusal::NotTls
        );
        assert_eq!(
            TlsRefusal::of("Timeout during TLS handshake. Hint: …"),
            TlsRefusal::Timeout
        );
        let who = denial(
            "1f2e on Interface(lo)+CertCommonName(dg3)+Transport(Tls)+41bb is unauthorized to Put (ingress) on resync/paper/dg2/state",
        )
        .unwrap();
        assert!(
            who.starts_with("Interface(lo)+CertCommonName(dg3)"),
            "{who}"
        );
        assert_eq!(
            denial_cn_and_key(who),
            (Some("dg3"), Some("resync/paper/dg2/state"))
        );
        assert!(denial("1f2e on x is authorized to Put (ingress) on k").is_none());
        let mut t = Text {
            buf: [0; 512],
            len: 0,
        };
        let long = "é".repeat(400);
        write!(t, "{long}").unwrap();
        assert_eq!(
            t.as_str().chars().count(),
            256,
            "cut on a character boundary"
        );
    }
}
