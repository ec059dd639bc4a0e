//! The distributed controller across network namespaces: the twin (`op5650-emu --dg-link …`)
//! and each of the four `resync agent` processes run in a namespace of their own, joined by
//! veth pairs to a bridge in a fifth, so every plant frame and every neighbour message crosses
//! a (virtual) network instead of loopback — as on a lab's boards. Lockstep, paper scenario,
//! 2 s: the merged CSV equals `resync sim`'s byte for byte, and each agent's mesh received its
//! neighbours' states.
//!
//! Needs root (network namespaces), iproute2 and the kernel's veth and bridge; the test prints
//! `SKIP: …` and passes where any is missing.

use resync::distributed::merge::merge;
use resync::report::Summary;
use resync::scenario::Scenario;
use resync_tests::run::{one_at_a_time, summary_json};
use resync_tests::{emulator_binary, sh};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const RESYNC: &str = env!("CARGO_BIN_EXE_resync");
const DURATION_S: &str = "2";
/// A hang guard, not a timing assertion: a lockstep run waits for its slowest process.
const PATIENCE: Duration = Duration::from_secs(600);

/// The namespaces: `bridge` holds the bridge, `hosts[0]` the twin, `hosts[k]` agent dg`k`.
/// Deleting a namespace deletes the veth ends in it; all are deleted on drop.
struct Net {
    bridge: String,
    hosts: Vec<String>,
    subnet: String,
}

impl Drop for Net {
    fn drop(&mut self) {
        for ns in self.hosts.iter().chain([&self.bridge]) {
            let _ = sh(&["ip", "netns", "del", ns]);
        }
    }
}

impl Net {
    /// Host `k`'s address: .10 the twin, .11–.14 the agents.
    fn ip(&self, k: usize) -> String {
        format!("{}.{}", self.subnet, 10 + k)
    }
}

fn setup_net(id: u32, hosts: usize) -> Result<Net, String> {
    let bridge = format!("rsbr{id}");
    sh(&["ip", "netns", "add", &bridge])?;
    let mut net = Net {
        bridge: bridge.clone(),
        hosts: Vec::new(),
        subnet: format!("10.215.{}", id % 250),
    };
    sh(&["ip", "-n", &bridge, "link", "add", "br0", "type", "bridge"])?;
    sh(&["ip", "-n", &bridge, "link", "set", "br0", "up"])?;
    for k in 0..hosts {
        let ns = format!("rsh{id}-{k}");
        sh(&["ip", "netns", "add", &ns])?;
        net.hosts.push(ns.clone());
        let (b_if, h_if) = (format!("rvb{id}{k}"), format!("rvh{id}{k}"));
        sh(&[
            "ip", "link", "add", &b_if, "type", "veth", "peer", "name", &h_if,
        ])?;
        sh(&["ip", "link", "set", &b_if, "netns", &bridge])?;
        sh(&["ip", "link", "set", &h_if, "netns", &ns])?;
        sh(&["ip", "-n", &bridge, "link", "set", &b_if, "master", "br0"])?;
        sh(&["ip", "-n", &bridge, "link", "set", &b_if, "up"])?;
        let addr = format!("{}/24", net.ip(k));
        sh(&["ip", "-n", &ns, "addr", "add", &addr, "dev", &h_if])?;
        sh(&["ip", "-n", &ns, "link", "set", &h_if, "up"])?;
        sh(&["ip", "-n", &ns, "link", "set", "lo", "up"])?;
    }
    Ok(net)
}

/// `ip netns exec NS PROGRAM ARGS…`.
fn in_ns(ns: &str, program: &Path, args: &[&str]) -> Command {
    let mut c = Command::new("ip");
    c.args(["netns", "exec", ns]).arg(program).args(args);
    c
}

/// Waits for `child` to end (within [`PATIENCE`]); its status.
fn wait(child: &mut Child, what: &str) -> std::process::ExitStatus {
    let deadline = Instant::now() + PATIENCE;
    loop {
        if let Some(st) = child.try_wait().expect("try_wait") {
            return st;
        }
        assert!(Instant::now() < deadline, "{what} did not end");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn lockstep_agents_in_their_own_namespaces_equal_sim() {
    let _one = one_at_a_time();
    let id = std::process::id() % 10_000;
    let net = match setup_net(id, 5) {
        Ok(n) => n,
        Err(e) => {
            eprintln!(
                "SKIP: network namespaces + veth + bridge not available here ({e}); \
                 cli/tests/distributed.rs runs the same agents on loopback"
            );
            return;
        }
    };
    let dir = tempfile::tempdir().unwrap();
    let (sim, dist) = (dir.path().join("sim"), dir.path().join("dist"));
    let st = Command::new(RESYNC)
        .args(["sim", "--duration", DURATION_S, "--no-plots", "--out"])
        .arg(&sim)
        .status()
        .unwrap();
    assert!(st.success(), "resync sim: {st}");

    // The lab's certificates (mutual TLS between the agents, as by default).
    let certs = dir.path().join("certs");
    let st = Command::new(RESYNC)
        .args(["certs", "--dgs", "dg1,dg2,dg3,dg4", "--out"])
        .arg(&certs)
        .status()
        .unwrap();
    assert!(st.success(), "resync certs: {st}");
    // The deployment: agent dgK at host K, its link to the twin's port 6000 + K.
    let names = ["dg1", "dg2", "dg3", "dg4"];
    let mut toml = format!(
        "scenario = \"paper\"\nmode = \"lockstep\"\nduration_s = {DURATION_S}\nca = {:?}\n",
        certs.join("ca.pem")
    );
    for (i, dg) in names.iter().enumerate() {
        let k = i + 1;
        toml.push_str(&format!(
            "[agents.{dg}]\nlocal = \"{a}:5000\"\nremote = \"{t}:{p}\"\nmesh = \"tls/{a}:7447\"\n\
             cert = {c:?}\nkey = {key:?}\n",
            a = net.ip(k),
            t = net.ip(0),
            p = 6000 + k,
            c = certs.join(format!("{dg}.pem")),
            key = certs.join(format!("{dg}.key")),
        ));
    }
    std::fs::create_dir_all(&dist).unwrap();
    let dep = dist.join("distributed.toml");
    std::fs::write(&dep, toml).unwrap();

    let links: Vec<String> = (1..=names.len())
        .map(|k| format!("{}:{}={}:5000", net.ip(0), 6000 + k, net.ip(k)))
        .collect();
    let mut emu_args = vec![
        "--mode",
        "lockstep",
        "--attack",
        "table1",
        "--idle-exit-s",
        "600",
    ];
    for l in &links {
        emu_args.extend(["--dg-link", l.as_str()]);
    }
    let mut emu = in_ns(&net.hosts[0], &emulator_binary(), &emu_args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting the twin in its namespace");
    let bound = resync_tests::wait_listening_all(&mut emu);
    assert_eq!(bound.len(), names.len(), "{bound:?}");

    let dep_s = dep.to_string_lossy().to_string();
    let mut agents: Vec<(Child, PathBuf)> = names
        .iter()
        .enumerate()
        .map(|(i, dg)| {
            let out = dist.join("agents").join(dg);
            std::fs::create_dir_all(&out).unwrap();
            let log = std::fs::File::create(out.join("agent.log")).unwrap();
            let out_s = out.to_string_lossy().to_string();
            let child = in_ns(
                &net.hosts[i + 1],
                Path::new(RESYNC),
                &["agent", "--config", &dep_s, "--dg", dg, "--out", &out_s],
            )
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .expect("starting an agent in its namespace");
            (child, out)
        })
        .collect();
    for ((child, out), dg) in agents.iter_mut().zip(names) {
        let st = wait(child, dg);
        let log = std::fs::read_to_string(out.join("agent.log")).unwrap_or_default();
        assert!(st.success(), "agent {dg}: {st}\n{log}");
    }
    let _ = sh(&["kill", "-TERM", &emu.id().to_string()]);
    assert!(wait(&mut emu, "the twin").success());

    // Every agent heard each of its graph neighbours through the bridge.
    let s = Scenario::paper();
    for (i, (_, out)) in agents.iter().enumerate() {
        let summary = summary_json(out);
        let keys = &summary["agent"]["mesh"]["stats"]["received"];
        for (j, &a) in s.graph.adjacency[i].iter().enumerate() {
            if a != 0.0 {
                let key = format!("resync/paper/{}/state", names[j]);
                let got = keys[&key]["delivered"].as_u64().unwrap_or(0);
                assert!(
                    got > 0,
                    "{} heard nothing from {}: {keys}",
                    names[i],
                    names[j]
                );
            }
        }
    }

    let files: Vec<Vec<PathBuf>> = agents
        .iter()
        .map(|(_, out)| vec![out.join("timeseries.csv")])
        .collect();
    let mut summary = Summary::start(&s);
    merge(&s, &files, &dist, &mut summary).unwrap();
    let a = std::fs::read(sim.join("timeseries.csv")).unwrap();
    let b = std::fs::read(dist.join("timeseries.csv")).unwrap();
    assert!(a.len() > 100_000, "a whole run: {} bytes", a.len());
    assert!(
        a == b,
        "the agents across namespaces differ from sim ({} vs {} bytes)",
        a.len(),
        b.len()
    );
    drop(net);
}
