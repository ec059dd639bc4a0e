//! The deployment file of a distributed controller (`docs/distributed.md`): which scenario the
//! agents run, how (lockstep or realtime, neighbour staleness, cyber-link faults), and, per DG,
//! the agent's UDP link to the plant and its Zenoh endpoint. `resync sil --distributed` writes
//! one (`distributed.toml` in its output directory); a lab writes its own for real boards.
//!
//! ```toml
//! scenario = "paper"               # a shipped name, or a scenario file (relative to this file)
//! mode = "realtime"                # or "lockstep" (the twin waits for every agent)
//! stale_after_periods = 2          # a neighbour silent longer is stale (reported, held)
//! drop_after_periods = 50          # … and past this, dropped from ξ_i
//! faults = "link=dg1-dg2:cut=8..10"   # optional, the cyber-link grammar
//! rt_priority = 0                  # optional: the agents' SCHED_FIFO priority (0: none)
//! ca = "certs/ca.pem"              # the lab CA (`resync certs`); every link is mutual TLS
//! # insecure = true                # instead of `ca`, certs and keys: plain TCP, no authentication
//! poll_us = 640                    # optional: the agents' sleep between polls, µs (20)
//! # optional overrides of the scenario: law, attack, rate_hz, duration_s, discretisation,
//! # log_every, predict_actuation, delay_compensation
//! [agents.dg1]
//! local = "127.0.0.1:9101"         # the agent's end of its link to the plant
//! remote = "127.0.0.1:9001"        # the plant's end (the OP5650's AsyncIP for dev_id 1)
//! mesh = "tls/127.0.0.1:7451"      # its Zenoh endpoint (tcp/… with insecure); neighbours connect to it
//! cert = "certs/dg1.pem"           # its certificate (common name dg1) and key (mode 0600)
//! key = "certs/dg1.key"
//! ```
//!
//! Paths are relative to the deployment file. The CA is checked at load; an agent checks its
//! own certificate and key when it starts (a board has only its own key).

use crate::scenario::{Overrides, Scenario};
use anyhow::{bail, Context};
use controller::law::{Discretisation, LawKind};
use controller::neighbour::faults::{parse_link_faults, LinkFault};
use plant_model::attack::Preset;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

/// How the agents and the plant are paced.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AgentMode {
    /// Each agent steps on its plant frames as they come; neighbours' values with their age.
    #[default]
    Realtime,
    /// The plant advances when every agent answered; each agent steps period k only with its
    /// neighbours' period-k values: the run equals `resync sim`'s bit for bit.
    Lockstep,
}

/// One agent's addresses.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentAddrs {
    /// The agent's end of its UDP link to the plant.
    pub local: SocketAddr,
    /// The plant's end.
    pub remote: SocketAddr,
    /// Its Zenoh endpoint (`tls/HOST:PORT`, or `tcp/HOST:PORT` with `insecure`), listened
    /// on; its neighbours connect to it.
    pub mesh: String,
    /// Its certificate, issued by the lab CA with its DG's name as common name (TLS).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cert: Option<PathBuf>,
    /// Its private key (TLS; mode 0600: refused if the group or others may read it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub key: Option<PathBuf>,
}

/// The deployment file (module doc).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Deployment {
    /// The scenario: a shipped name or a file, relative to the deployment file.
    pub scenario: String,
    /// Pacing.
    #[serde(default)]
    pub mode: AgentMode,
    /// A neighbour is stale (reported, its last value held) when its newest message is more
    /// than this many periods old.
    #[serde(default = "default_stale")]
    pub stale_after_periods: u64,
    /// … and dropped from ξ_i when it is more than this many periods old.
    #[serde(default = "default_drop")]
    pub drop_after_periods: u64,
    /// SCHED_FIFO priority of each agent's RT thread, replacing the scenario's
    /// `[executor] priority` (0: none). A board per agent keeps the scenario's; `resync sil
    /// --distributed` writes 0 when the machine has fewer cores than agents plus the plant
    /// (four SCHED_FIFO agents polling on two cores keep the twin and the mesh off the CPUs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rt_priority: Option<u8>,
    /// An agent's sleep between polls for its frame and its neighbours' messages, µs (default
    /// 20, `controller::time::SHARING_POLL`). `resync sil --distributed` writes 10 µs a DG
    /// beyond four agents: tens of agents polling two cores every 20 µs keep the middleware
    /// and the twin off the CPUs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poll_us: Option<u32>,
    /// Cyber-link faults (`controller::neighbour::faults`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub faults: Option<String>,
    /// The lab CA's certificate: mutual TLS on every agent's links, and Zenoh's access
    /// control by certificate name (`docs/distributed.md`, "Security").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ca: Option<PathBuf>,
    /// Plain TCP between the agents instead: no authentication, no access control.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub insecure: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub law: Option<LawKind>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attack: Option<Preset>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub discretisation: Option<Discretisation>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub log_every: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub predict_actuation: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay_compensation: Option<bool>,
    /// Per DG (by follower name), its addresses.
    pub agents: BTreeMap<String, AgentAddrs>,
}

fn default_drop() -> u64 {
    controller::neighbour::DEFAULT_DROP_AFTER_PERIODS
}

fn default_stale() -> u64 {
    controller::neighbour::DEFAULT_STALE_AFTER_PERIODS
}

/// A deployment with its scenario loaded and everything checked against it.
#[derive(Clone, Debug)]
pub struct Loaded {
    /// The file as read.
    pub deployment: Deployment,
    /// The scenario with the deployment's overrides.
    pub scenario: Scenario,
    /// The cyber-link faults, per directed link (from, to) by follower index.
    pub faults: Vec<(usize, usize, LinkFault)>,
}

impl Deployment {
    /// Reads and checks `path` (errors name the file, the key and the reason).
    pub fn load(path: &Path) -> anyhow::Result<Loaded> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let d: Deployment = serde_path_to_error::deserialize(toml::Deserializer::new(&text))
            .map_err(|e| {
                anyhow::anyhow!("{}: {}: {}", path.display(), e.path(), e.inner().message())
            })?;
        let dir = path.parent().unwrap_or(Path::new("."));
        d.resolve(dir)
            .with_context(|| format!("{}", path.display()))
    }

    /// Loads the scenario (a file relative to `dir`) with the overrides and checks the
    /// agents and faults against its graph.
    pub fn resolve(mut self, dir: &Path) -> anyhow::Result<Loaded> {
        self.check_security(dir)?;
        let file = dir.join(&self.scenario);
        let name = if file.is_file() {
            file.to_string_lossy().to_string()
        } else {
            self.scenario.clone()
        };
        let o = Overrides {
            law: self.law,
            attack: self.attack,
            rate_hz: self.rate_hz,
            duration_s: self.duration_s,
            discretisation: self.discretisation,
            log_every: self.log_every,
            predict_actuation: self.predict_actuation,
        };
        let mut s = Scenario::load(&name)?.with(&o)?;
        if let Some(d) = self.delay_compensation {
            s.law.delay_compensation = d;
        }
        if self.poll_us == Some(0) {
            bail!("poll_us: must be >= 1 µs");
        }
        if self.drop_after_periods < self.stale_after_periods {
            bail!(
                "drop_after_periods: {} is less than stale_after_periods ({}): a neighbour is held while stale, then dropped",
                self.drop_after_periods, self.stale_after_periods
            );
        }
        let followers = &s.graph.followers;
        for name in self.agents.keys() {
            if !followers.contains(name) {
                bail!(
                    "agents.{name}: not a follower of the scenario's graph ({})",
                    followers.join(", ")
                );
            }
        }
        for f in followers {
            if !self.agents.contains_key(f) {
                bail!("agents: no addresses for follower `{f}` (every DG needs its agent)");
            }
        }
        let idx = |n: &str| -> anyhow::Result<usize> {
            followers.iter().position(|f| f == n).ok_or_else(|| {
                anyhow::anyhow!("faults: `{n}` is not a follower ({})", followers.join(", "))
            })
        };
        let mut faults = Vec::new();
        if let Some(spec) = &self.faults {
            if self.mode == AgentMode::Lockstep {
                bail!("faults: cyber-link faults need mode = \"realtime\" (in lockstep an agent waits for every neighbour's message of its period)");
            }
            for item in parse_link_faults(spec).map_err(anyhow::Error::msg)? {
                let (a, b) = (idx(&item.from)?, idx(&item.to)?);
                faults.push((a, b, item.fault));
                if item.both {
                    faults.push((b, a, item.fault));
                }
            }
        }
        Ok(Loaded {
            deployment: self,
            scenario: s,
            faults,
        })
    }

    /// Checks the TLS keys against `insecure` and each endpoint's scheme, makes the paths
    /// absolute (relative to `dir`) and reads the CA's certificate.
    fn check_security(&mut self, dir: &Path) -> anyhow::Result<()> {
        let scheme = if self.insecure { "tcp/" } else { "tls/" };
        let abs = |p: &mut Option<PathBuf>| {
            if let Some(x) = p.as_mut() {
                *x = dir.join(&*x);
            }
        };
        abs(&mut self.ca);
        for (name, a) in self.agents.iter_mut() {
            if !a.mesh.starts_with(scheme) {
                bail!(
                    "agents.{name}.mesh: `{}` is not a {scheme}HOST:PORT endpoint ({})",
                    a.mesh,
                    if self.insecure {
                        "insecure = true: plain TCP"
                    } else {
                        "mutual TLS, the default"
                    }
                );
            }
            for (key, v) in [("cert", &a.cert), ("key", &a.key)] {
                match (self.insecure, v) {
                    (true, Some(_)) => bail!(
                        "agents.{name}.{key}: given with insecure = true (plain TCP uses no certificate): remove one"
                    ),
                    (false, None) => bail!(
                        "agents.{name}.{key}: missing: mutual TLS (the default) needs each agent's certificate and key (`resync certs`), or insecure = true"
                    ),
                    _ => {}
                }
            }
            abs(&mut a.cert);
            abs(&mut a.key);
        }
        match (self.insecure, &self.ca) {
            (true, Some(_)) => {
                bail!("ca: given with insecure = true (plain TCP uses no certificate): remove one")
            }
            (false, None) => bail!(
                "ca: missing: mutual TLS (the default) needs the lab CA's certificate (`resync certs --out DIR --dgs …` makes one), or insecure = true"
            ),
            (false, Some(ca)) => {
                let pem = std::fs::read_to_string(ca)
                    .with_context(|| format!("ca: cannot read {}", ca.display()))?;
                if !pem.contains("-----BEGIN CERTIFICATE-----") {
                    bail!("ca: {} holds no PEM certificate", ca.display());
                }
            }
            (true, None) => {}
        }
        Ok(())
    }

    /// Writes the file (`resync sil --distributed`).
    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        let text = toml::to_string(self).context("serialising the deployment")?;
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
    }
}

impl Loaded {
    /// Follower index of `dg` (`dg2`), or the error naming the followers.
    pub fn index_of(&self, dg: &str) -> anyhow::Result<usize> {
        let f = &self.scenario.graph.followers;
        f.iter().position(|x| x == dg).ok_or_else(|| {
            anyhow::anyhow!(
                "--dg {dg}: not a follower of the scenario ({})",
                f.join(", ")
            )
        })
    }

    /// Agent `dg`'s TLS files (`None`: insecure), its certificate and key checked readable
    /// and the key not readable by the group or others (errors name the key).
    pub fn tls_files(&self, dg: &str) -> anyhow::Result<Option<resync_mesh::TlsFiles>> {
        use std::os::unix::fs::PermissionsExt;
        let d = &self.deployment;
        let (Some(ca), Some(a)) = (&d.ca, d.agents.get(dg)) else {
            return Ok(None);
        };
        let (Some(cert), Some(key)) = (&a.cert, &a.key) else {
            bail!("agents.{dg}: a certificate and a key are needed with TLS");
        };
        let pem = std::fs::read_to_string(cert)
            .with_context(|| format!("agents.{dg}.cert: cannot read {}", cert.display()))?;
        if !pem.contains("-----BEGIN CERTIFICATE-----") {
            bail!(
                "agents.{dg}.cert: {} holds no PEM certificate",
                cert.display()
            );
        }
        let f = std::fs::File::open(key)
            .with_context(|| format!("agents.{dg}.key: cannot read {}", key.display()))?;
        let mode = f.metadata()?.permissions().mode() & 0o777;
        if mode & 0o077 != 0 {
            bail!(
                "agents.{dg}.key: {} has mode {mode:04o}: a private key must be readable by its owner only (chmod 600)",
                key.display()
            );
        }
        Ok(Some(resync_mesh::TlsFiles {
            ca: ca.clone(),
            cert: cert.clone(),
            key: key.clone(),
        }))
    }

    /// The faults on the links into agent `i`: (sender j, fault).
    pub fn faults_into(&self, i: usize) -> Vec<(usize, LinkFault)> {
        self.faults
            .iter()
            .filter(|(_, to, _)| *to == i)
            .map(|(from, _, f)| (*from, *f))
            .collect()
    }
}

/// Where `sil --distributed` writes agent K's files.
pub fn agent_dir(out: &Path, dg: &str) -> PathBuf {
    out.join("agents").join(dg)
}
