//! The Zenoh configuration of an agent's session: a peer, listening and connecting only on
//! the configured endpoints, discovering nothing by itself.
//!
//! - `mode: "peer"`: agents talk to each other directly, no router in between (and no router
//!   to start, or to lose, in an experiment).
//! - `scouting/multicast/enabled: false`: no UDP multicast discovery, so an agent never links
//!   to a session it was not told of (another experiment on the same host or LAN).
//! - `scouting/gossip/enabled: false`: peers do not pass each other's locators on either, so
//!   dg1 and dg3 of a chain dg1–dg2–dg3 do not link directly behind the configuration's back.
//!   With the default peer-to-peer routing a peer forwards nothing to other peers, so each
//!   agent receives exactly its configured neighbours' keys over its configured links.
//! - `connect/retry`: a neighbour not up yet is retried in the background (Zenoh's peer default
//!   of an unbounded connect timeout), from 100 ms, backing off to 1 s; both ends of a link
//!   normally connect to each other, so the link comes up as soon as the later one starts.
//! - `transport/link/tx/queue/congestion_control/drop/wait_before_drop`: see
//!   [`WAIT_BEFORE_DROP_US`].
//! - The transport is Zenoh's default ("universal": per-link priority queues drained by a tx
//!   task), not its `lowlatency` one: the latter writes each message to the socket from the
//!   publishing thread and ignores congestion control, so one stalled neighbour's full TCP
//!   buffer would block the publisher, and every other neighbour's copy, until the link's
//!   lease expired (10 s). Measured with `resync bench mesh` it was no faster here.
//! - With `tls`: mutual TLS on every link and the access control of `security`.

use crate::config::MeshConfig;
use crate::error::MeshError;
use crate::security;

/// How long a `put` waits for room in a link's queue before dropping the message, µs (Zenoh's
/// default: 1000). A put is routed to each neighbour's link in turn, so a stalled neighbour
/// holds up the others' copy of every message by this much: 10 % of a 1 kHz period, not all
/// of it. A link merely slow to drain for less than this drops nothing.
const WAIT_BEFORE_DROP_US: u32 = 100;

/// The Zenoh configuration of `cfg`'s session. Allocates; call at start-up.
pub(crate) fn zenoh_config(cfg: &MeshConfig) -> Result<zenoh::Config, MeshError> {
    let json = |v: &[String]| {
        let quoted: Vec<String> = v.iter().map(|e| json_string(e)).collect();
        format!("[{}]", quoted.join(","))
    };
    let mut c = zenoh::Config::default();
    for (key, value) in [
        ("mode", "\"peer\"".to_owned()),
        ("listen/endpoints", json(&cfg.listen)),
        ("connect/endpoints", json(&cfg.connect)),
        (
            "connect/retry",
            "{\"period_init_ms\": 100, \"period_max_ms\": 1000}".into(),
        ),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
        (
            "transport/link/tx/queue/congestion_control/drop/wait_before_drop",
            WAIT_BEFORE_DROP_US.to_string(),
        ),
    ] {
        c.insert_json5(key, &value)
            .map_err(|e| MeshError::Config(format!("{key} = {value}: {e}")))?;
    }
    if let Some(tls) = &cfg.tls {
        security::insert_tls(&mut c, tls)?;
        c.insert_json5("access_control", &security::access_control(cfg)?)
            .map_err(|e| MeshError::Config(format!("access_control: {e}")))?;
    }
    Ok(c)
}

/// `s` as a JSON string literal.
pub(crate) fn json_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for ch in s.chars() {
        match ch {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peer_on_the_configured_endpoints_only() {
        let cfg = MeshConfig {
            scenario: "s".into(),
            dg: "dg1".into(),
            listen: vec!["tcp/127.0.0.1:7451".into()],
            connect: vec!["tcp/127.0.0.1:7452".into(), "tcp/127.0.0.1:7453".into()],
            subscribe: vec!["dg2".into()],
            expect: vec![],
            tls: None,
            readers: vec![],
            others: vec![],
        };
        let c = zenoh_config(&cfg).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"peer\"");
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(c.get_json("scouting/gossip/enabled").unwrap(), "false");
        assert_eq!(
            c.get_json("transport/link/tx/queue/congestion_control/drop/wait_before_drop")
                .unwrap(),
            "100"
        );
        assert!(c
            .get_json("connect/endpoints")
            .unwrap()
            .contains("tcp/127.0.0.1:7453"));
        assert!(c
            .get_json("listen/endpoints")
            .unwrap()
            .contains("tcp/127.0.0.1:7451"));
        let bad = MeshConfig {
            connect: vec!["nonsense".into()],
            ..cfg
        };
        assert!(zenoh_config(&bad).is_err());
        assert_eq!(c.get_json("access_control/enabled").unwrap(), "false");
        let tls = MeshConfig {
            listen: vec!["tls/127.0.0.1:7451".into()],
            connect: vec![],
            tls: Some(security::TlsFiles {
                ca: "/c/ca.pem".into(),
                cert: "/c/dg1.pem".into(),
                key: "/c/dg1.key".into(),
            }),
            ..bad
        };
        let c = zenoh_config(&tls).unwrap();
        assert_eq!(
            c.get_json("transport/link/tls/enable_mtls").unwrap(),
            "true"
        );
        assert_eq!(
            c.get_json("transport/link/tls/root_ca_certificate")
                .unwrap(),
            "\"/c/ca.pem\""
        );
        assert_eq!(c.get_json("access_control/enabled").unwrap(), "true");
        assert_eq!(json_string("a\"b\\c\n"), "\"a\\\"b\\\\c\\u000a\"");
    }
}
