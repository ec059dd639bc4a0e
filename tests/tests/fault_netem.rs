//! The fault scenario of `fault_sil.rs`, but with the kernel making the faults: the emulator
//! process runs in its own network namespace behind a veth pair, and `tc netem` on both ends
//! loses 10 %, duplicates 1 %, reorders 2 % and delays uniformly 0–2 ms
//! (`netem loss 10% duplicate 1% reorder 2% delay 1ms 1ms`, the kernel's counterpart of
//! `loss=0.1,dup=0.01,reorder=0.02,jitter-us=2000`). Lockstep, paper scenario: the 1 kHz bands
//! hold and the run equals the clean in-process lockstep run byte for byte.
//!
//! Needs root (network namespaces), iproute2 and the `sch_netem` qdisc; the test prints
//! `SKIP: …` and passes where any is missing. `RESYNC_NETNS_WITHOUT_NETEM=1` runs it across
//! the veth pair without netem (checks the plumbing where the kernel has no netem).

mod common;

use common::run_setup;
use controller::firmware::Clocking;
use resync::cmd::hil::{run_firmware, run_sil, SilMode};
use resync::scenario::Scenario;
use resync_tests::{assert_bands, emulator_binary, json_u64 as u, sh, spawn_emulator, stop_flag};
use serde_json::Value;
use std::io::Read;
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Command, Stdio};

/// The namespace and veth pair; removed on drop (also when the test fails).
struct Net {
    ns: String,
    host_if: String,
}

impl Drop for Net {
    fn drop(&mut self) {
        let _ = sh(&["ip", "link", "del", &self.host_if]);
        let _ = sh(&["ip", "netns", "del", &self.ns]);
    }
}

fn setup_net(id: u32) -> Result<(Net, String, String), String> {
    let ns = format!("resync-t{id}");
    let host_if = format!("rsh{id}");
    let ns_if = format!("rsn{id}");
    let sub = id % 250;
    let (host_ip, ns_ip) = (format!("10.213.{sub}.1"), format!("10.213.{sub}.2"));
    sh(&["ip", "netns", "add", &ns])?;
    let net = Net {
        ns: ns.clone(),
        host_if: host_if.clone(),
    };
    sh(&[
        "ip", "link", "add", &host_if, "type", "veth", "peer", "name", &ns_if,
    ])?;
    sh(&["ip", "link", "set", &ns_if, "netns", &ns])?;
    sh(&[
        "ip",
        "addr",
        "add",
        &format!("{host_ip}/30"),
        "dev",
        &host_if,
    ])?;
    sh(&["ip", "link", "set", &host_if, "up"])?;
    sh(&[
        "ip",
        "-n",
        &ns,
        "addr",
        "add",
        &format!("{ns_ip}/30"),
        "dev",
        &ns_if,
    ])?;
    sh(&["ip", "-n", &ns, "link", "set", &ns_if, "up"])?;
    sh(&["ip", "-n", &ns, "link", "set", "lo", "up"])?;
    if std::env::var_os("RESYNC_NETNS_WITHOUT_NETEM").is_none() {
        let netem = [
            "netem",
            "loss",
            "10%",
            "duplicate",
            "1%",
            "reorder",
            "2%",
            "delay",
            "1ms",
            "1ms",
        ];
        let mut a = vec!["tc", "qdisc", "add", "dev", &host_if, "root"];
        a.extend(netem);
        sh(&a)?;
        let mut b = vec!["tc", "-n", &ns, "qdisc", "add", "dev", &ns_if, "root"];
        b.extend(netem);
        sh(&b)?;
    }
    Ok((net, host_ip, ns_ip))
}

#[test]
fn lockstep_across_a_netem_veth_pair_keeps_the_bands() {
    let id = std::process::id() % 10_000;
    let (net, host_ip, ns_ip) = match setup_net(id) {
        Ok(n) => n,
        Err(e) => {
            eprintln!(
                "SKIP: network namespace + veth + tc netem not available here ({e}); \
                 the same faults are injected in process by tests/fault_sil.rs"
            );
            return;
        }
    };
    let with_netem = std::env::var_os("RESYNC_NETNS_WITHOUT_NETEM").is_none();
    let bin = emulator_binary();
    let s = Scenario::paper();
    let emu: SocketAddr = format!("{ns_ip}:50000").parse().unwrap();
    let ctrl: SocketAddr = format!("{host_ip}:50001").parse().unwrap();
    let mut ip = Command::new("ip");
    ip.args(["netns", "exec", &net.ns]).arg(&bin);
    let mut child = spawn_emulator(ip, emu, ctrl, "lockstep", Stdio::piped());
    let dir = tempfile::tempdir().unwrap();
    let setup = run_setup(
        &s,
        ctrl,
        emu,
        Clocking::OnFrame { resend: true },
        dir.path(),
    );
    let stop = stop_flag();
    let r = run_firmware(&s, setup, stop);
    let _ = sh(&["kill", "-TERM", &child.id().to_string()]);
    let mut report = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut report)
        .unwrap();
    child.wait().unwrap();
    let r = r.unwrap();
    let emu_report: Value = serde_json::from_str(report.trim()).unwrap_or(Value::Null);
    eprintln!("emulator: {emu_report}");
    let sm = &r.summary;
    assert_bands(sm, 0.2, "lockstep across the netem veth pair");
    assert_eq!(sm.steps, 20_000);
    let link = sm.link.as_ref().unwrap();
    eprintln!("controller link: {}", link["stats"]);
    eprintln!("controller cycles: {}", link["cycles"]);
    if with_netem {
        // The kernel lost frames both ways: the firmware resent, the emulator re-answered.
        assert!(u(&link["cycles"]["resends"]) > 1000);
        assert!(u(&emu_report["duplicates_replied"]) > 1000);
    }
    // The plant's timeline did not change: equal to the clean in-process lockstep run.
    let clean = tempfile::tempdir().unwrap();
    run_sil(&s, SilMode::Lockstep, clean.path(), false).unwrap();
    let read = |d: &Path| std::fs::read(d.join("timeseries.csv")).unwrap();
    assert!(
        read(clean.path()) == read(dir.path()),
        "the netem run differs from the clean run"
    );
    drop(net);
}
