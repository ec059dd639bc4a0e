//! The `op5650-emu` binary, for the tests that run the emulator as a process of its own.

use std::io::{BufRead, BufReader, Read};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// `target/<profile>/op5650-emu`, built with `cargo build -p op5650-emu --bin op5650-emu` in
/// the profile and target directory of the running test binary (a no-op when up to date).
///
/// For test binaries outside the `op5650-emu` package: there `CARGO_BIN_EXE_op5650-emu` does
/// not exist.
pub fn emulator_binary() -> PathBuf {
    let exe = std::env::current_exe().expect("path of the test binary");
    // target/<profile>/deps/<test>-<hash> → target/<profile>
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("test binary under target/<profile>/deps")
        .to_path_buf();
    let profile = profile_dir
        .file_name()
        .and_then(|n| n.to_str())
        .expect("profile directory name")
        .to_owned();
    let target_dir = profile_dir.parent().expect("target directory");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root above tests/");
    let mut cmd = Command::new(cargo);
    cmd.current_dir(workspace)
        .args(["build", "-q", "-p", "op5650-emu", "--bin", "op5650-emu"]);
    // `debug` is the dev profile's directory; every other profile's directory is its name.
    if profile != "debug" {
        cmd.args(["--profile", &profile]);
    }
    cmd.env("CARGO_TARGET_DIR", target_dir);
    let st = cmd.status().expect("running cargo build for op5650-emu");
    assert!(st.success(), "building op5650-emu failed");
    let bin = profile_dir.join("op5650-emu");
    assert!(bin.exists(), "{} missing after the build", bin.display());
    bin
}

/// Starts the emulator process — `run` with the emulator's arguments appended: the binary
/// itself, or a command that runs it (`ip netns exec NS BIN`) — for the paper's plant under
/// Table 1's attack, bound to `emu`, answering `ctrl`, paced `mode` (`realtime`, `lockstep`),
/// its stdout `stdout` (null, or piped for its report), and waits until it has bound
/// ([`wait_listening`]).
pub fn spawn_emulator(
    mut run: Command,
    emu: SocketAddr,
    ctrl: SocketAddr,
    mode: &str,
    stdout: Stdio,
) -> Child {
    let mut child = run
        .args(["--bind", &emu.to_string(), "--remote", &ctrl.to_string()])
        .args(["--mode", mode, "--attack", "table1"])
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("starting {run:?}: {e}"));
    wait_listening(&mut child);
    child
}

/// Waits until the emulator process `child` (spawned with `stderr(Stdio::piped())`) prints its
/// `{"listening": "ADDR"}` line on stderr and returns ADDR; lines before it are skipped.
/// From then on a thread drains the rest of stderr (so the child never blocks on a full pipe)
/// and echoes it to the test's output when the child closes it.
///
/// Panics if the child exits (closes stderr) before that line.
pub fn wait_listening(child: &mut Child) -> SocketAddr {
    let addrs = wait_listening_all(child);
    assert_eq!(addrs.len(), 1, "one link expected, got {addrs:?}");
    addrs[0]
}

/// As [`wait_listening`], for every link: one address, or (`--dg-link`) one per DG in DG
/// order.
pub fn wait_listening_all(child: &mut Child) -> Vec<SocketAddr> {
    let mut err = BufReader::new(child.stderr.take().expect("the emulator's stderr is piped"));
    let mut line = String::new();
    let parse = |a: &serde_json::Value| -> SocketAddr {
        let a = a
            .as_str()
            .unwrap_or_else(|| panic!("listening address {a}"));
        a.parse()
            .unwrap_or_else(|e| panic!("listening address {a:?}: {e}"))
    };
    let addrs = loop {
        line.clear();
        let n = err.read_line(&mut line).expect("reading op5650-emu stderr");
        assert!(n > 0, "op5650-emu exited before binding");
        if let Ok(v) = serde_json::from_str::<serde_json::Value>(line.trim()) {
            match v.get("listening") {
                Some(serde_json::Value::Array(list)) => break list.iter().map(parse).collect(),
                Some(a) => break vec![parse(a)],
                None => {}
            }
        }
    };
    std::thread::spawn(move || {
        let mut rest = String::new();
        let _ = err.read_to_string(&mut rest);
        if !rest.is_empty() {
            eprintln!("op5650-emu stderr: {rest}");
        }
    });
    addrs
}
