//! The `op5650-emu` binary: serves, exits cleanly on SIGTERM/SIGINT with a JSON report, and
//! ends a lockstep run after `--duration`.

use std::io::Read;
use std::net::{SocketAddr, UdpSocket};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use hil_bridge::signals::SignalMaps;
use hil_bridge::wire::Format;

const BIN: &str = env!("CARGO_BIN_EXE_op5650-emu");

/// Spawn with `args`, wait for the `{"listening": …}` line on stderr, return the address.
fn spawn(args: &[&str]) -> (Child, SocketAddr) {
    let mut child = Command::new(BIN)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn op5650-emu");
    let addr = resync_tests::wait_listening(&mut child);
    (child, addr)
}

fn wait_report(mut child: Child) -> serde_json::Value {
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < deadline, "op5650-emu did not exit");
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut out = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    assert!(status.success(), "exit status {status}, stdout {out}");
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}"))
}

#[test]
fn sigterm_exits_cleanly_with_a_report() {
    for sig in ["TERM", "INT"] {
        let ctrl = UdpSocket::bind("127.0.0.1:0").unwrap();
        let remote = ctrl.local_addr().unwrap().to_string();
        let (child, _addr) = spawn(&[
            "--bind",
            "127.0.0.1:0",
            "--remote",
            &remote,
            "--rate-hz",
            "1000",
        ]);
        // Wait until it serves: one plant frame arrives.
        ctrl.set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        let mut buf = [0u8; 1024];
        let (n, _) = ctrl.recv_from(&mut buf).expect("a plant frame");
        let mut vals = [0.0; 64];
        let h = Format::OpalAsyncIp.decode(&buf[..n], &mut vals).unwrap();
        assert_eq!(h.count, SignalMaps::default_for(4).plant_layout().len);
        let killed = std::process::Command::new("kill")
            .args([&format!("-{sig}"), &child.id().to_string()])
            .status()
            .unwrap();
        assert!(killed.success());
        let r = wait_report(child);
        assert_eq!(r["exit"], "stopped");
        assert_eq!(r["mode"], "realtime");
        assert!(r["periods"].as_u64().unwrap() >= 1);
        assert_eq!(r["frames_sent"], r["periods"]);
        assert!(r["link"]["sent"].as_u64().unwrap() >= 1);
        assert_eq!(
            r["watchdog_trips"], 0,
            "never armed: no controller frame came"
        );
    }
}

#[test]
fn lockstep_duration_and_bad_config() {
    let ctrl = UdpSocket::bind("127.0.0.1:0").unwrap();
    let remote = ctrl.local_addr().unwrap().to_string();
    let (child, addr) = spawn(&[
        "--bind",
        "127.0.0.1:0",
        "--remote",
        &remote,
        "--mode",
        "lockstep",
        "--duration",
        "0.01",
        "--attack",
        "table1",
    ]);
    let maps = SignalMaps::default_for(4);
    let cl = maps.controller_layout();
    let pl = maps.plant_layout();
    let mut v = vec![0.0; cl.len];
    let mut tx = [0u8; 1024];
    let mut rx = [0u8; 1024];
    let mut vals = [0.0; 64];
    ctrl.set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    for seq in 0..=10u32 {
        let mode = if seq == 0 { 0.0 } else { 1.0 };
        cl.write(&mut v, seq, None, mode, &[(0.1, 0.1); 4]);
        let n = Format::OpalAsyncIp.encode(seq, 0, &v, &mut tx).unwrap();
        ctrl.send_to(&tx[..n], addr).unwrap();
        let (n, _) = ctrl.recv_from(&mut rx).expect("reply");
        Format::OpalAsyncIp.decode(&rx[..n], &mut vals).unwrap();
        assert_eq!(pl.echo_seq(&vals), Some(seq));
        assert_eq!(pl.t_sim(&vals), Some(f64::from(seq) * 1e-3));
    }
    let r = wait_report(child);
    assert_eq!(r["exit"], "duration");
    assert_eq!(r["periods"], 10);
    assert_eq!(r["frames_applied"], 10);
    assert_eq!(r["sync_frames"], 1);

    // A period that is not a multiple of the plant step: refused, exit status 2.
    let out = Command::new(BIN)
        .args([
            "--bind",
            "127.0.0.1:0",
            "--remote",
            &remote,
            "--rate-hz",
            "3000",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("not a positive integer multiple"), "{err}");
}

/// `--signals FILE` sets both maps from the file's `[signals]` table (a lab's own slot order):
/// the emulator reads the controller's frames and writes its own in that order. A bad map is
/// refused before anything is bound, naming the entry (exit status 2).
#[test]
fn signals_file_sets_both_maps_and_a_bad_one_names_its_entry() {
    const TABLE: &str = r#"
[signals]
plant_to_controller = [
  "dg4.v_n", "dg4.omega_n", "dg4.v_od", "dg4.omega", "dg3.omega", "dg3.v_od", "dg3.omega_n",
  "dg3.v_n", "dg2.v_od", "dg2.omega", "dg2.v_n", "dg2.omega_n", "dg1.omega_n", "dg1.v_n",
  "dg1.omega", "dg1.v_od", "t_sim", "echo_seq", "seq",
]
controller_to_plant = ["mode", "dg4.u_v", "dg4.u_f", "dg3.u_f", "dg3.u_v", "dg2.u_f",
                       "dg2.u_v", "dg1.u_v", "dg1.u_f", "echo_seq", "seq"]
"#;
    #[derive(serde::Deserialize)]
    struct File {
        signals: hil_bridge::signals::SignalMapsConfig,
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lab.toml");
    std::fs::write(&path, format!("[link]\nformat = \"opal-asyncip\"\n{TABLE}")).unwrap();
    let file: File = toml::from_str(TABLE).unwrap();
    let maps = SignalMaps::load(file.signals, &Format::OpalAsyncIp).unwrap();
    let (cl, pl) = (maps.controller_layout(), maps.plant_layout());
    assert_eq!((cl.seq, pl.seq, pl.len), (10, 18, 19));

    let ctrl = UdpSocket::bind("127.0.0.1:0").unwrap();
    let remote = ctrl.local_addr().unwrap().to_string();
    let path_arg = path.to_str().unwrap();
    let (child, addr) = spawn(&[
        "--bind",
        "127.0.0.1:0",
        "--remote",
        &remote,
        "--mode",
        "lockstep",
        "--duration",
        "0.003",
        "--signals",
        path_arg,
    ]);
    ctrl.set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let (mut v, mut tx, mut rx, mut vals) =
        (vec![0.0; cl.len], [0u8; 1024], [0u8; 1024], [0.0; 64]);
    for seq in 0..=3u32 {
        let mode = if seq == 0 { 0.0 } else { 1.0 };
        cl.write(&mut v, seq, None, mode, &[(0.0, 0.0); 4]);
        let n = Format::OpalAsyncIp.encode(seq, 0, &v, &mut tx).unwrap();
        ctrl.send_to(&tx[..n], addr).unwrap();
        let (n, _) = ctrl.recv_from(&mut rx).expect("reply");
        let h = Format::OpalAsyncIp.decode(&rx[..n], &mut vals).unwrap();
        assert_eq!(h.count, 19, "the plant frame in the file's order");
        assert_eq!(
            pl.echo_seq(&vals),
            Some(seq),
            "seq read from the file's slot 10"
        );
        assert_eq!(pl.t_sim(&vals), Some(f64::from(seq) * 1e-3));
        assert_eq!(pl.seq(&vals), seq);
    }
    let r = wait_report(child);
    assert_eq!(
        (r["exit"].as_str(), r["frames_applied"].as_u64()),
        (Some("duration"), Some(3))
    );

    // A duplicate entry: refused with its key, nothing served.
    let bad = TABLE.replace("\"dg1.v_od\", \"t_sim\"", "\"dg1.v_od\", \"dg1.v_n\"");
    std::fs::write(&path, bad).unwrap();
    let out = Command::new(BIN)
        .args([
            "--bind",
            "127.0.0.1:0",
            "--remote",
            &remote,
            "--signals",
            path_arg,
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("signals.plant_to_controller[16]: duplicate signal \"dg1.v_n\""),
        "{err}"
    );
}

/// `--dg-link` ×4: one link per DG (the distributed controller's twin); each controller socket
/// gets frames of its own DG alone, `dev_id` = its DG's number; the report has one port per
/// DG. Three links for the 4-DG plant are refused (exit 2, naming `per_dg_links`).
#[test]
fn one_link_per_dg_from_the_command_line() {
    let ctrls: Vec<UdpSocket> = (0..4)
        .map(|_| UdpSocket::bind("127.0.0.1:0").unwrap())
        .collect();
    let links: Vec<String> = ctrls
        .iter()
        .map(|c| format!("127.0.0.1:0={}", c.local_addr().unwrap()))
        .collect();
    let mut args = vec!["--rate-hz", "1000"];
    for l in &links {
        args.extend(["--dg-link", l.as_str()]);
    }
    let mut child = Command::new(BIN)
        .args(&args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn op5650-emu");
    let addrs = resync_tests::wait_listening_all(&mut child);
    assert_eq!(addrs.len(), 4, "{addrs:?}");
    let one_dg = SignalMaps::default_for(1).plant_layout().len;
    for (i, c) in ctrls.iter().enumerate() {
        c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let mut buf = [0u8; 1024];
        let (n, from) = c
            .recv_from(&mut buf)
            .expect("a plant frame on every DG's link");
        assert_eq!(
            from,
            addrs[i],
            "DG {}'s frames come from its own port",
            i + 1
        );
        let mut vals = [0.0; 64];
        let h = Format::OpalAsyncIp.decode(&buf[..n], &mut vals).unwrap();
        assert_eq!(h.count, one_dg, "DG {} alone in its frame", i + 1);
        assert_eq!(h.source, i as i16 + 1, "dev_id selects the DG");
    }
    let killed = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let r = wait_report(child);
    assert_eq!(r["exit"], "stopped");
    assert_eq!(r["ports"].as_array().map(Vec::len), Some(4), "{r}");

    let out = Command::new(BIN)
        .args([
            "--dg-link",
            &links[0],
            "--dg-link",
            &links[1],
            "--dg-link",
            &links[2],
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("per_dg_links"), "{err}");
}
