//! What one agent's mesh is told: its scenario and DG name, where it listens and whom it
//! connects to, whose state it needs, and (optionally) which follower index each of those
//! publishes as.

use crate::error::MeshError;
use crate::keys::check_chunk;
use crate::security::TlsFiles;
use serde::Deserialize;

/// One agent's mesh, as read from its configuration file (TOML or JSON; unknown keys are
/// refused, so a misspelt `conect` is an error and not a silently isolated agent).
///
/// ```toml
/// scenario = "paper"
/// dg = "dg2"
/// listen = ["tcp/127.0.0.1:7452"]
/// connect = ["tcp/127.0.0.1:7451", "tcp/127.0.0.1:7453"]
/// subscribe = ["dg1", "dg3"]
/// expect = [["dg1", 0], ["dg3", 2]]
/// readers = ["dg1", "dg3"]
/// others = ["dg2", "dg4"]
/// [tls]
/// ca = "certs/ca.pem"
/// cert = "certs/dg2.pem"
/// key = "certs/dg2.key"
/// ```
///
/// With `tls` every endpoint must be `tls/…` and the session runs mutual TLS and Zenoh's
/// access control (`security`); without it, `tcp/…` only, no authentication at all.
#[derive(Clone, Debug, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshConfig {
    /// The scenario's name: the second chunk of every key, so two experiments on one network
    /// do not hear each other.
    pub scenario: String,
    /// This agent's DG name (`"dg2"`): the third chunk of the key it publishes on.
    pub dg: String,
    /// Zenoh endpoints this agent listens on (`"tcp/127.0.0.1:7452"`).
    pub listen: Vec<String>,
    /// The neighbours' endpoints, connected to explicitly (retried in the background until
    /// they answer; the order agents start in does not matter).
    pub connect: Vec<String>,
    /// The DGs whose state this agent needs (its in-neighbours), by name.
    pub subscribe: Vec<String>,
    /// Optional check of the sender: subscribed DG name → the follower index its messages
    /// carry in `from`. A message on that DG's key with another `from` is refused and counted
    /// (`wrong_sender`). DGs not listed are not checked.
    #[serde(default)]
    pub expect: Vec<(String, u16)>,
    /// Mutual TLS with these files; `None`: plain TCP, unauthenticated (`--insecure`).
    #[serde(default)]
    pub tls: Option<TlsFiles>,
    /// The DGs that may subscribe to this agent's key (its out-neighbours). With `tls`, the
    /// access control lets only their certificates do so; without it, unused.
    #[serde(default)]
    pub readers: Vec<String>,
    /// The lab's other certificate names (the scenario's DGs that are neither in `subscribe`
    /// nor in `readers`, this agent's own name among them). With `tls`, the access control
    /// names them and denies them everything, so that what a valid certificate for the wrong
    /// DG tries is refused *and counted with its name* (`observe`): Zenoh applies its default
    /// deny to a certificate no subject names without logging any decision. Without `tls`,
    /// unused.
    #[serde(default)]
    pub others: Vec<String>,
}

impl MeshConfig {
    /// Refuses names that would not make one key chunk each (empty, `/`, wildcards), a DG
    /// subscribing to itself or to a name twice, an `expect` entry for a DG not subscribed or
    /// given twice, and a mesh with no endpoint at all. The endpoints themselves are checked
    /// by Zenoh when the session opens.
    pub fn validate(&self) -> Result<(), MeshError> {
        check_chunk("scenario", &self.scenario)?;
        check_chunk("dg", &self.dg)?;
        for (i, s) in self.subscribe.iter().enumerate() {
            check_chunk("subscribe", s)?;
            if *s == self.dg {
                return Err(MeshError::Config(format!(
                    "subscribe: {s:?} is this agent's own DG"
                )));
            }
            if self.subscribe[..i].contains(s) {
                return Err(MeshError::Config(format!("subscribe: {s:?} given twice")));
            }
        }
        for (i, (name, _)) in self.expect.iter().enumerate() {
            if !self.subscribe.contains(name) {
                return Err(MeshError::Config(format!(
                    "expect: {name:?} is not in subscribe"
                )));
            }
            if self.expect[..i].iter().any(|(n, _)| n == name) {
                return Err(MeshError::Config(format!("expect: {name:?} given twice")));
            }
        }
        for (i, r) in self.readers.iter().enumerate() {
            check_chunk("readers", r)?;
            if *r == self.dg || self.readers[..i].contains(r) {
                return Err(MeshError::Config(format!(
                    "readers: {r:?} is this agent's own DG or given twice"
                )));
            }
        }
        for (i, o) in self.others.iter().enumerate() {
            check_chunk("others", o)?;
            if self.subscribe.contains(o)
                || self.readers.contains(o)
                || self.others[..i].contains(o)
            {
                return Err(MeshError::Config(format!(
                    "others: {o:?} is subscribed to, a reader, or given twice"
                )));
            }
        }
        let scheme = if self.tls.is_some() { "tls/" } else { "tcp/" };
        if let Some(e) = self
            .listen
            .iter()
            .chain(&self.connect)
            .find(|e| !e.starts_with(scheme))
        {
            return Err(MeshError::Config(format!(
                "endpoint {e:?}: expected {scheme}HOST:PORT ({})",
                if self.tls.is_some() {
                    "TLS is configured"
                } else {
                    "no TLS configured: plain TCP"
                }
            )));
        }
        if self.listen.is_empty() && self.connect.is_empty() {
            return Err(MeshError::Config(
                "neither listen nor connect endpoints: this agent could reach no neighbour".into(),
            ));
        }
        Ok(())
    }

    /// The follower index `expect` gives `dg`, if any.
    pub(crate) fn expected_from(&self, dg: &str) -> Option<u16> {
        self.expect.iter().find(|(n, _)| n == dg).map(|&(_, i)| i)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dg2() -> MeshConfig {
        toml::from_str(
            r#"
            scenario = "paper"
            dg = "dg2"
            listen = ["tcp/127.0.0.1:7452"]
            connect = ["tcp/127.0.0.1:7451", "tcp/127.0.0.1:7453"]
            subscribe = ["dg1", "dg3"]
            expect = [["dg1", 0], ["dg3", 2]]
            readers = ["dg1", "dg3"]
            "#,
        )
        .unwrap()
    }

    #[test]
    fn reads_toml_and_checks_the_sender_table() {
        let c = dg2();
        c.validate().unwrap();
        assert_eq!(c.expected_from("dg3"), Some(2));
        assert_eq!(c.expected_from("dg4"), None);
        // `expect` is optional.
        let c: MeshConfig = toml::from_str(
            "scenario = \"s\"\ndg = \"a\"\nlisten = []\nconnect = [\"tcp/127.0.0.1:1\"]\n\
             subscribe = [\"b\"]\n",
        )
        .unwrap();
        c.validate().unwrap();
        assert!(c.expect.is_empty());
    }

    #[test]
    fn refuses_unknown_keys_and_bad_names() {
        let r: Result<MeshConfig, _> = toml::from_str(
            "scenario = \"s\"\ndg = \"a\"\nlisten = []\nconect = []\nsubscribe = []\n",
        );
        assert!(r.is_err());
        let bad = |f: fn(&mut MeshConfig)| {
            let mut c = dg2();
            f(&mut c);
            c.validate().unwrap_err().to_string()
        };
        assert!(bad(|c| c.scenario = "a/b".into()).contains("scenario"));
        assert!(bad(|c| c.dg = "dg*".into()).contains("dg"));
        assert!(bad(|c| c.dg = String::new()).contains("dg"));
        assert!(bad(|c| c.subscribe.push("dg2".into())).contains("own DG"));
        assert!(bad(|c| c.subscribe.push("dg1".into())).contains("twice"));
        assert!(bad(|c| c.expect.push(("dg4".into(), 3))).contains("not in subscribe"));
        assert!(bad(|c| c.expect.push(("dg1".into(), 3))).contains("twice"));
        assert!(bad(|c| c.readers.push("dg2".into())).contains("own DG"));
        assert!(bad(|c| c.listen.push("tls/127.0.0.1:1".into())).contains("plain TCP"));
        assert!(bad(|c| {
            c.tls = Some(TlsFiles {
                ca: "ca.pem".into(),
                cert: "dg2.pem".into(),
                key: "dg2.key".into(),
            })
        })
        .contains("expected tls/"));
        assert!(bad(|c| {
            c.listen.clear();
            c.connect.clear();
        })
        .contains("no neighbour"));
    }
}
