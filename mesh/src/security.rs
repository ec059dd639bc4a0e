//! The session's security (`docs/distributed.md`, "Security"): mutual TLS with the lab's
//! certificates, and Zenoh's access control by certificate common name, so that an agent's
//! session accepts only what the communication graph gives each neighbour.
//!
//! **TLS.** Every link is `tls/HOST:PORT`; a listener requires a client certificate
//! (`enable_mtls`) chaining to the lab CA (`root_ca_certificate`, the only anchor Zenoh's
//! listener trusts), and the agent presents its own certificate on the links it opens and on
//! those it accepts. The server's *name* is not checked on connect
//! (`verify_name_on_connect: false`): the agents' addresses are the deployment's, not the
//! certificates', and the identity that matters, the DG name, is the certificate's common name,
//! which the access control below binds on every link whichever side opened it. (Zenoh 1.10.2's
//! connecting side adds the Web PKI roots to the lab CA, and no setting removes them: a public
//! server certificate passes that handshake, but its common name is a domain name, not a DG's,
//! and the access control gives it nothing.)
//!
//! **Access control** (Zenoh's `access_control`, default deny), on agent i's session, per
//! link and by the common name of the certificate the link was opened with:
//!
//! | who (CN) | may, towards agent i | agent i may, towards it |
//! | --- | --- | --- |
//! | an in-neighbour j | `put` on `resync/<s>/<j>/state` (ingress) | declare its subscriber on j's key (egress) |
//! | an out-neighbour m (`readers`) | declare a subscriber on i's key (ingress) | `put` i's state (egress) |
//! | the lab's other names (`others`: non-neighbours, this agent's own) | nothing, refused by an explicit deny rule (logged with the name) | nothing |
//! | anyone else | nothing (the default) | nothing |
//!
//! So a certificate for dg3 cannot publish as dg2 (its `put` on dg2's key is dropped at the
//! receiving agent's ingress) nor read a key the graph does not give it.

use crate::config::MeshConfig;
use crate::error::MeshError;
use crate::keys::{check_chunk, state_key};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The PEM files of one agent's TLS: the lab CA's certificate (the only issuer its links
/// accept), and the agent's own certificate and private key.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsFiles {
    /// The lab CA's certificate.
    pub ca: PathBuf,
    /// This agent's certificate (common name: its DG's name), issued by `ca`.
    pub cert: PathBuf,
    /// This agent's private key (keep it mode 0600).
    pub key: PathBuf,
}

/// The id of the rule that denies the lab's other names everything.
const DENIED: &str = "others-denied";

/// Every message kind Zenoh's access control knows (`zenoh_config::AclMessage`).
const ALL_MESSAGES: [&str; 9] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
];

/// One ACL rule: `id`, what it allows, in which direction, on which key.
fn rule(id: &str, message: &str, flow: &str, key: &str) -> String {
    format!(
        "{{\"id\": \"{id}\", \"messages\": [\"{message}\"], \"flows\": [\"{flow}\"], \
         \"permission\": \"allow\", \"key_exprs\": [\"{key}\"]}}"
    )
}

/// Sets the TLS part of `c` for `tls`. The files are read by Zenoh when the session opens (a
/// missing one is an error then); the deployment file's loader checks them before.
pub(crate) fn insert_tls(c: &mut zenoh::Config, tls: &TlsFiles) -> Result<(), MeshError> {
    let path = |p: &PathBuf| crate::session::json_string(&p.to_string_lossy());
    for (key, value) in [
        ("root_ca_certificate", path(&tls.ca)),
        ("listen_certificate", path(&tls.cert)),
        ("listen_private_key", path(&tls.key)),
        ("connect_certificate", path(&tls.cert)),
        ("connect_private_key", path(&tls.key)),
        ("enable_mtls", "true".into()),
        ("verify_name_on_connect", "false".into()),
    ] {
        let key = format!("transport/link/tls/{key}");
        c.insert_json5(&key, &value)
            .map_err(|e| MeshError::Config(format!("{key}: {e}")))?;
    }
    Ok(())
}

/// The `access_control` section of `cfg`'s session (table in the module doc), as JSON.
/// O(neighbours), allocates.
pub(crate) fn access_control(cfg: &MeshConfig) -> Result<String, MeshError> {
    let own = state_key(&cfg.scenario, &cfg.dg)?;
    let mut rules = Vec::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    let mut peers: Vec<&String> = cfg.subscribe.iter().chain(&cfg.readers).collect();
    peers.sort();
    peers.dedup();
    for dg in peers {
        let mut ids = Vec::new();
        if cfg.subscribe.contains(dg) {
            let theirs = state_key(&cfg.scenario, dg)?;
            rules.push(rule(&format!("{dg}-puts"), "put", "ingress", &theirs));
            rules.push(rule(
                &format!("{dg}-told"),
                "declare_subscriber",
                "egress",
                &theirs,
            ));
            ids.extend([format!("\"{dg}-puts\""), format!("\"{dg}-told\"")]);
        }
        if cfg.readers.contains(dg) {
            rules.push(rule(
                &format!("{dg}-reads"),
                "declare_subscriber",
                "ingress",
                &own,
            ));
            rules.push(rule(&format!("{dg}-gets"), "put", "egress", &own));
            ids.extend([format!("\"{dg}-reads\""), format!("\"{dg}-gets\"")]);
        }
        subjects.push(format!(
            "{{\"id\": \"{dg}\", \"cert_common_names\": [\"{dg}\"]}}"
        ));
        policies.push(format!(
            "{{\"rules\": [{}], \"subjects\": [\"{dg}\"]}}",
            ids.join(", ")
        ));
    }
    // The lab's other names: denied everything, explicitly, so the decisions are logged with
    // the certificate's name (a certificate no subject names gets the default silently).
    let others: Vec<&String> = cfg
        .others
        .iter()
        .filter(|o| !cfg.subscribe.contains(o) && !cfg.readers.contains(o))
        .collect();
    if !others.is_empty() {
        rules.push(format!(
            "{{\"id\": \"{DENIED}\", \"messages\": [{}], \"flows\": [\"ingress\", \"egress\"], \
             \"permission\": \"deny\", \"key_exprs\": [\"**\"]}}",
            ALL_MESSAGES.map(|m| format!("\"{m}\"")).join(", ")
        ));
        let mut ids = Vec::new();
        for o in others {
            check_chunk("others", o)?;
            subjects.push(format!(
                "{{\"id\": \"{o}\", \"cert_common_names\": [\"{o}\"]}}"
            ));
            ids.push(format!("\"{o}\""));
        }
        policies.push(format!(
            "{{\"rules\": [\"{DENIED}\"], \"subjects\": [{}]}}",
            ids.join(", ")
        ));
    }
    Ok(format!(
        "{{\"enabled\": true, \"default_permission\": \"deny\", \"rules\": [{}], \
         \"subjects\": [{}], \"policies\": [{}]}}",
        rules.join(", "),
        subjects.join(", "),
        policies.join(", ")
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_neighbour_gets_its_own_key_and_nothing_else() {
        let cfg = MeshConfig {
            scenario: "paper".into(),
            dg: "dg1".into(),
            listen: vec!["tls/127.0.0.1:7451".into()],
            connect: vec![],
            subscribe: vec!["dg2".into(), "dg4".into()],
            expect: vec![],
            tls: None,
            readers: vec!["dg2".into(), "dg4".into()],
            others: vec!["dg1".into(), "dg3".into()],
        };
        let acl = access_control(&cfg).unwrap();
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &acl).unwrap();
        let v: serde_json::Value =
            serde_json::from_str(&c.get_json("access_control").unwrap()).unwrap();
        assert_eq!(v["default_permission"], "deny");
        assert_eq!(v["subjects"].as_array().unwrap().len(), 4);
        let rules = v["rules"].as_array().unwrap();
        let find = |id: &str| rules.iter().find(|r| r["id"] == id).unwrap();
        assert_eq!(find("dg2-puts")["key_exprs"][0], "resync/paper/dg2/state");
        assert_eq!(find("dg2-puts")["flows"][0], "ingress");
        assert_eq!(find("dg4-gets")["key_exprs"][0], "resync/paper/dg1/state");
        assert_eq!(find("dg4-gets")["flows"][0], "egress");
        // The others are named, and denied everything.
        let denied = find(DENIED);
        assert_eq!(denied["permission"], "deny");
        assert_eq!(denied["key_exprs"][0], "**");
        assert_eq!(
            denied["messages"].as_array().unwrap().len(),
            ALL_MESSAGES.len()
        );
        let names: Vec<&str> = v["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["id"].as_str().unwrap())
            .collect();
        assert_eq!(names, ["dg2", "dg4", "dg1", "dg3"]);
        // No rule lets anyone put on a key other than their own.
        for r in rules
            .iter()
            .filter(|r| r["messages"][0] == "put" && r["permission"] == "allow")
        {
            let who = r["id"].as_str().unwrap().split('-').next().unwrap();
            let key = r["key_exprs"][0].as_str().unwrap();
            let ingress = r["flows"][0] == "ingress";
            assert!(
                (ingress && key == format!("resync/paper/{who}/state"))
                    || (!ingress && key == "resync/paper/dg1/state"),
                "{r}"
            );
        }
    }
}
