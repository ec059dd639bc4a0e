//! A lab for `resync run` against a peer script on loopback (`cli/tests/*_peer.rs`).
use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;

/// Whether `python3` runs here (the peer scripts need it; a test without it skips).
pub fn python3_available() -> bool {
    Command::new("python3").arg("--version").output().is_ok()
}

/// The ports, the lab file and the output directory of one run against a peer, in a
/// temporary directory removed when this is dropped.
pub struct PeerLab {
    /// The controller's UDP port on 127.0.0.1.
    pub ctrl_port: u16,
    /// The peer's UDP port on 127.0.0.1.
    pub peer_port: u16,
    /// `lab.toml`: the paper scenario without its attack, a `[link]` between the two ports
    /// with `link_extra` (the format and its keys), on-frame timing without SCHED_FIFO.
    pub config: PathBuf,
    /// Where `resync run` writes (`out/`, not created).
    pub out: PathBuf,
    _dir: tempfile::TempDir,
}

/// The lab of [`PeerLab`] in a new temporary directory; `link_extra` holds the lab file's lines
/// after the `[link]` addresses, e.g. `format = "opal-asyncip"` (and any tables after it).
/// `None`, with a SKIP line on stderr, where `python3` is not installed: the peer scripts
/// cannot run, and the test returns.
pub fn peer_lab(link_extra: &str) -> Option<PeerLab> {
    if !python3_available() {
        eprintln!("SKIP: python3 is not installed; the peer script cannot run");
        return None;
    }
    let dir = tempfile::tempdir().unwrap();
    let (ctrl_port, peer_port) = (crate::free_port().port(), crate::free_port().port());
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let paper = std::fs::read_to_string(format!("{root}/scenarios/paper.toml")).unwrap();
    let cfg = paper
        .replace(
            "plant = \"paper-plant.toml\"",
            &format!("plant = \"{root}/scenarios/paper-plant.toml\""),
        )
        .replace("preset = \"table1\"", "preset = \"none\"")
        + &format!(
            "\n[link]\nlocal = \"127.0.0.1:{ctrl_port}\"\nremote = \"127.0.0.1:{peer_port}\"\n\
             {link_extra}\n\n[executor]\nmode = \"on-frame\"\npriority = 0\nmlockall = false\n"
        );
    let config = dir.path().join("lab.toml");
    std::fs::write(&config, cfg).unwrap();
    Some(PeerLab {
        ctrl_port,
        peer_port,
        config,
        out: dir.path().join("out"),
        _dir: dir,
    })
}

impl PeerLab {
    /// `python3 cli/tests/SCRIPT PEER_PORT CTRL_PORT FRAMES`: the peer, not yet started.
    pub fn peer(&self, script: &str, frames: u32) -> Command {
        let mut c = Command::new("python3");
        c.arg(concat!(env!("CARGO_MANIFEST_DIR"), "/../cli/tests/").to_owned() + script)
            .args([
                self.peer_port.to_string(),
                self.ctrl_port.to_string(),
                frames.to_string(),
            ]);
        c
    }

    /// `RESYNC run --config lab.toml --duration 0.5 --out out/`: the controller, not yet
    /// started (`resync` is the binary under test, `env!("CARGO_BIN_EXE_resync")`).
    pub fn controller(&self, resync: &str) -> Command {
        let mut c = Command::new(resync);
        c.args(["run", "--config"])
            .arg(&self.config)
            .args(["--duration", "0.5", "--out"])
            .arg(&self.out);
        c
    }

    /// The run's `summary.json`.
    pub fn summary(&self) -> Value {
        crate::summary_json(&self.out)
    }
}

/// The report a peer script printed on stdout, after asserting it exited successfully (its
/// stderr is the message if not).
pub fn peer_report(peer: &Output) -> Value {
    assert!(
        peer.status.success(),
        "{}",
        String::from_utf8_lossy(&peer.stderr)
    );
    serde_json::from_slice(&peer.stdout).unwrap()
}
