//! A lab file for `resync run` against a peer script on loopback (`cli/tests/*_peer.rs`).
use std::path::{Path, PathBuf};

/// Whether `python3` runs here (the peer scripts need it; a test without it skips).
pub fn python3_available() -> bool {
    std::process::Command::new("python3")
        .arg("--version")
        .output()
        .is_ok()
}

/// The ports and the lab file of one run against a peer.
pub struct PeerLab {
    /// The controller's UDP port on 127.0.0.1.
    pub ctrl_port: u16,
    /// The peer's UDP port on 127.0.0.1.
    pub peer_port: u16,
    /// `dir/lab.toml`: the paper scenario without its attack, a `[link]` between the two
    /// ports with `link_extra` (the format and its keys), on-frame timing without SCHED_FIFO.
    pub config: PathBuf,
}

/// Writes the lab file of [`PeerLab`] into `dir`; `link_extra` holds the `[link]` lines beyond
/// the addresses, e.g. `format = "opal-asyncip"`.
pub fn peer_lab(dir: &Path, link_extra: &str) -> PeerLab {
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
    let config = dir.join("lab.toml");
    std::fs::write(&config, cfg).unwrap();
    PeerLab {
        ctrl_port,
        peer_port,
        config,
    }
}
