//! How a run ends, through the real binary: a silent plant (wall time), SIGINT, divergence, an
//! empty assessment window, stale artefacts of an earlier run, a header-only record, and a
//! closed or full standard output. Every wait is on an event (a file's rows, the process's
//! exit), with a generous timeout, never on a sleep being long enough.

use std::io::Write;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

use resync_tests::run::summary_json;

fn resync() -> Command {
    Command::new(env!("CARGO_BIN_EXE_resync"))
}

fn output(args: &[&str]) -> Output {
    resync().args(args).stdin(Stdio::null()).output().unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Waits (polling, 120 s at most) until `f` holds.
fn wait_for(what: &str, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "timed out waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits for `child` to exit (120 s at most; killed and failed past that).
fn wait_exit(child: &mut Child) -> ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            return st;
        }
        if t0.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!("the run did not end");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn csv_lines(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("timeseries.csv"))
        .map(|t| t.lines().count())
        .unwrap_or(0)
}

#[test]
fn sigint_ends_a_sim_with_whole_files_and_exit_130() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut child = resync()
        .args(["sim", "--duration", "3600", "--no-plots", "--out"])
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for("timeseries.csv rows", || csv_lines(&out) > 200);
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let st = wait_exit(&mut child);
    assert_eq!(st.code(), Some(130), "{st:?}");
    let csv = std::fs::read_to_string(out.join("timeseries.csv")).unwrap();
    assert!(csv.ends_with('\n'), "the last row is whole");
    let cols = csv.lines().next().unwrap().split(',').count();
    assert!(csv.lines().all(|l| l.split(',').count() == cols));
    let s = summary_json(&out);
    assert_eq!(s["interrupted"], true);
    let rows = (csv.lines().count() - 1) as u64;
    assert_eq!(s["steps"].as_u64().unwrap(), rows, "one row per step");
    let covered = s["covered_s"].as_f64().unwrap();
    assert!(covered > 0.0 && covered < 3600.0, "{covered}");
    assert!((covered - rows as f64 * 1e-3).abs() < 1e-9);
}

#[test]
fn run_against_a_silent_port_ends_on_wall_time_with_exit_4() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (
        std::net::UdpSocket::bind("127.0.0.1:0").unwrap(),
        std::net::UdpSocket::bind("127.0.0.1:0").unwrap(),
    );
    let (local, remote) = (a.local_addr().unwrap(), b.local_addr().unwrap());
    drop(a); // `b` stays bound and silent: nobody ever sends to `local`
    let lab = dir.path().join("lab.toml");
    std::fs::write(
        &lab,
        format!(
            "scenario = \"paper\"\n[link]\nlocal = \"{local}\"\nremote = \"{remote}\"\n\
             format = \"opal-asyncip\"\n"
        ),
    )
    .unwrap();
    let out = dir.path().join("run");
    let o = resync()
        .args(["run", "--duration", "0.2", "--grace", "0.3", "--config"])
        .arg(&lab)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(4), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("NO PLANT FRAME"),
        "{}",
        text(&o.stdout)
    );
    let s = summary_json(&out);
    assert_eq!(s["no_plant_frame"], true);
    assert_eq!(s["wall_time_exceeded"], true);
    assert_eq!(s["diverged"], false);
    assert!(s["freq_dev_max_hz"].is_null(), "{}", s["freq_dev_max_hz"]);
    assert!(s["vod_min_v"].is_null() && s["vod_max_v"].is_null());
    drop(b);
}

/// A scenario whose divergence envelope the start-up dip leaves at once.
fn tight_envelope(dir: &Path) -> String {
    let text = resync::scenario::PAPER_SCENARIO_TOML.replace("f_dev_hz = 5.0", "f_dev_hz = 0.01");
    let plant = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scenarios/paper-plant.toml"
    ))
    .unwrap();
    std::fs::write(dir.join("paper-plant.toml"), plant).unwrap();
    let path = dir.join("tight.toml");
    std::fs::write(&path, text).unwrap();
    path.to_string_lossy().into_owned()
}

#[test]
fn a_diverged_sim_exits_3() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = tight_envelope(dir.path());
    let out = dir.path().join("run");
    let out_s = out.to_string_lossy();
    let o = output(&[
        "sim",
        "--scenario",
        &scenario,
        "--no-plots",
        "--out",
        &out_s,
    ]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o.stderr));
    assert!(text(&o.stdout).contains("DIVERGED"));
    assert_eq!(summary_json(&out)["diverged"], true);
}

#[test]
fn a_run_shorter_than_the_assessment_window_reports_null_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_string_lossy().into_owned();
    let o = output(&["sim", "--duration", "0.5", "--no-plots", "--out", &out]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("warning: no step reached the assessment window"),
        "{}",
        text(&o.stderr)
    );
    let s = summary_json(dir.path());
    for k in ["freq_dev_max_hz", "vod_min_v", "vod_max_v"] {
        assert!(s[k].is_null(), "{k} = {}", s[k]);
    }
    assert_eq!(s["assessed_steps"], 0);
    assert_eq!(s["warnings"].as_array().unwrap().len(), 1);
}

#[test]
fn a_run_removes_the_stale_artefacts_of_an_earlier_one() {
    let dir = tempfile::tempdir().unwrap();
    for f in ["session.rec", "frequency.png", "replay.json", "notes.txt"] {
        std::fs::write(dir.path().join(f), b"old").unwrap();
    }
    let out = dir.path().to_string_lossy().into_owned();
    let o = output(&["sim", "--duration", "0.05", "--no-plots", "--out", &out]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    for f in ["session.rec", "frequency.png", "replay.json"] {
        assert!(
            !dir.path().join(f).exists(),
            "{f} was left from the old run"
        );
    }
    assert!(dir.path().join("notes.txt").exists(), "not ours: kept");
    assert!(dir.path().join("timeseries.csv").exists());
}

#[test]
fn an_output_path_that_is_a_file_is_named_in_the_error() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("taken");
    std::fs::write(&file, b"").unwrap();
    let o = output(&[
        "sim",
        "--duration",
        "0.05",
        "--out",
        &file.to_string_lossy(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o.stderr);
    assert!(
        err.contains(&format!("cannot create {}", file.display())),
        "{err}"
    );
}

#[test]
fn a_record_holding_only_its_header_does_not_replay() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("session.rec");
    let header = controller::record::Header {
        format: "OpalAsyncIp".into(),
        n_dg: 4,
        period_ns: 1_000_000,
        start_unix_ns: 0,
        start_mono_ns: 0,
    };
    let w = controller::record::RecordWriter::new(std::fs::File::create(&rec).unwrap(), &header)
        .unwrap();
    w.finish().unwrap();
    let out = dir.path().join("replay");
    let o = output(&[
        "replay",
        &rec.to_string_lossy(),
        "--out",
        &out.to_string_lossy(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stdout));
    assert!(
        text(&o.stderr).contains("only its header"),
        "{}",
        text(&o.stderr)
    );
    assert!(!text(&o.stdout).contains("BIT FOR BIT"));
}

#[test]
fn a_full_or_closed_stdout_is_an_error_not_a_panic() {
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let o = resync()
        .args(["opal-map"])
        .stdout(full)
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o.stderr);
    assert!(err.contains("writing to standard output"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    // A reader that went away: quiet, 141 (as SIGPIPE would end a C program). The shell
    // starts resync only once the pipe's reader is gone (it waits for a line on stdin), so
    // resync cannot have written into the pipe's buffer before.
    let mut child = Command::new("sh")
        .args([
            "-c",
            "read _ && exec \"$0\" opal-map",
            env!("CARGO_BIN_EXE_resync"),
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    child.stdin.take().unwrap().write_all(b"go\n").unwrap();
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(141));
    assert!(o.stderr.is_empty(), "{}", text(&o.stderr));
}

#[test]
fn a_negative_rate_and_a_cpu_that_is_not_there_are_refused_with_the_reason() {
    let o = output(&["sim", "--rate-hz", "-1"]);
    assert_eq!(o.status.code(), Some(2));
    let err = text(&o.stderr);
    assert!(err.contains("-1 must be finite and > 0"), "{err}");
    let cpus = std::thread::available_parallelism().unwrap().get();
    let cpu = cpus.to_string();
    let o = output(&["bench", "jitter", "--cpu", &cpu, "--duration", "0.1"]);
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o.stderr);
    assert!(
        err.contains(&format!("this machine has {cpus} CPUs available")),
        "{err}"
    );
}
