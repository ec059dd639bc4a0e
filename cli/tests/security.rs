//! The agents' security (`docs/distributed.md`, "Security"; issue 15): intruders during a
//! distributed lockstep run change nothing, and what refused each is counted in the agents'
//! summaries; key material never reaches the run directory or the output; `resync certs`
//! writes private keys 0600 and overwrites nothing unasked; bad TLS configuration is refused
//! at load with the key. The runs take real seconds; they run one at a time.

use resync_tests::run::{one_at_a_time, summary_json};
use serde_json::Value;
use std::collections::BTreeMap;
use std::io::BufRead;
use std::io::Read;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

const RESYNC: &str = env!("CARGO_BIN_EXE_resync");
/// Plant seconds of the intruded run and of the clean run it is compared with. The intruders
/// are at work before the intruded run's plant starts (it is held until they are), so its
/// length only decides how long they are at it: 1 000 lockstep periods.
const DURATION_S: &str = "1";
/// How long an intruder may take to be at work before the test fails (not a wait: the test
/// goes on as soon as each says so).
const ACTIVE_WITHIN: Duration = Duration::from_secs(300);

fn ok(o: &Output, what: &str) {
    assert!(
        o.status.success(),
        "{what}: {}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
}

fn lockstep(out: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(RESYNC);
    c.args(["sil", "--distributed", "--mode", "lockstep", "--no-plots"])
        .args(["--duration", DURATION_S])
        .args(extra)
        .arg("--out")
        .arg(out);
    c
}

/// The deployment `resync sil --distributed` wrote into `out`, once it is whole.
fn deployment(out: &Path, run: &mut Child) -> toml::Value {
    let t0 = Instant::now();
    loop {
        if let Ok(text) = std::fs::read_to_string(out.join("distributed.toml")) {
            if let Ok(v) = text.parse::<toml::Value>() {
                if v.get("agents")
                    .and_then(toml::Value::as_table)
                    .is_some_and(|a| a.len() == 4)
                {
                    return v;
                }
            }
        }
        assert!(run.try_wait().unwrap().is_none(), "the run ended early");
        assert!(t0.elapsed() < Duration::from_secs(60), "no deployment");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// An intruder process (`mesh/examples/intruder.rs`), its output read as it comes.
struct Intruder {
    child: Child,
    lines: mpsc::Receiver<String>,
    stderr: Option<JoinHandle<Vec<u8>>>,
}

impl Drop for Intruder {
    /// A test that failed leaves no intruder behind (one that ended is not signalled again).
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The intruded run: a test that failed while its plant was held lets it go and stops it
/// (SIGTERM: the run stops its agents), so no agent is left waiting for the plant.
struct Run(Child);

impl Drop for Run {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            signal("-CONT", self.0.id());
            signal("-TERM", self.0.id());
            let _ = self.0.wait();
        }
    }
}

fn intruder(args: &[String]) -> Intruder {
    let mut child = Command::new(resync_tests::intruder_binary())
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (tx, lines) = mpsc::channel();
    let out = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        for l in std::io::BufReader::new(out).lines().map_while(Result::ok) {
            let _ = tx.send(l);
        }
    });
    let mut err = child.stderr.take().unwrap();
    let stderr = std::thread::spawn(move || {
        let mut b = Vec::new();
        let _ = err.read_to_end(&mut b);
        b
    });
    Intruder {
        child,
        lines,
        stderr: Some(stderr),
    }
}

/// Returns once intruder `what` says it is at work (`active`); fails if it ends first or
/// takes longer than [`ACTIVE_WITHIN`].
fn await_active(i: &Intruder, what: &str) {
    match i.lines.recv_timeout(ACTIVE_WITHIN) {
        Ok(l) if l == "active" => {}
        other => panic!("intruder {what}: not at work: {other:?}"),
    }
}

/// Stops an intruder (its stdin closed) and returns its report and its whole output.
fn stop(mut i: Intruder) -> (Value, String) {
    drop(i.child.stdin.take());
    let status = i.child.wait().unwrap();
    let lines: Vec<String> = i.lines.iter().collect();
    let err = i.stderr.take().unwrap().join().unwrap();
    let err = String::from_utf8_lossy(&err).into_owned();
    assert!(status.success(), "intruder: {status}\n{err}");
    let report = lines.last().expect("the intruder's report");
    let v = serde_json::from_str(report).unwrap();
    (v, lines.join("\n") + &err)
}

/// Waits until every agent of the run in `out` has its mesh open (its `ready` line in
/// `agents/<dg>/agent.log`).
fn agents_ready(out: &Path, run: &mut Child) {
    let t0 = Instant::now();
    for dg in ["dg1", "dg2", "dg3", "dg4"] {
        let log = out.join("agents").join(dg).join("agent.log");
        while !std::fs::read_to_string(&log)
            .is_ok_and(|t| t.lines().any(|l| l.starts_with("ready")))
        {
            assert!(run.try_wait().unwrap().is_none(), "the run ended early");
            assert!(t0.elapsed() < Duration::from_secs(120), "{dg} never ready");
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// SIGSTOP or SIGCONT to `pid`: the run's process (and with it the plant, which runs in it)
/// held and let go; its lockstep agents wait for the plant, in plant time nothing passes.
fn signal(sig: &str, pid: u32) {
    if let Err(e) = resync_tests::sh(&["kill", sig, &pid.to_string()]) {
        eprintln!("{e}");
    }
}

/// The base64 lines of a PEM file's body (what a leak of it would contain).
fn pem_body(pem: &str) -> Vec<String> {
    pem.lines()
        .filter(|l| !l.starts_with("-----") && l.len() >= 16)
        .map(str::to_owned)
        .collect()
}

/// Every file under `dir` (recursively) with its bytes.
fn files_under(dir: &Path, out: &mut Vec<(PathBuf, Vec<u8>)>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            files_under(&p, out);
        } else {
            out.push((p.clone(), std::fs::read(&p).unwrap()));
        }
    }
}

fn assert_no_key_material(keys: &[String], haystacks: &[(PathBuf, Vec<u8>)]) {
    assert!(!keys.is_empty());
    for (path, bytes) in haystacks {
        let text = String::from_utf8_lossy(bytes);
        for line in keys {
            assert!(
                !text.contains(line.as_str()),
                "key material in {}",
                path.display()
            );
        }
    }
}

/// One agent's summary entry (its first life).
fn life<'a>(s: &'a Value, dg: &str) -> &'a Value {
    let a = s["agents"].as_array().unwrap();
    &a.iter().find(|a| a["dg"] == dg).unwrap()["lives"][0]
}

/// Agent `dg`'s counters about neighbour `about` (DG number).
fn about(s: &Value, dg: &str, about: u64) -> Value {
    let nb = life(s, dg)["neighbours"]["neighbours"].as_array().unwrap();
    let n = nb.iter().find(|n| n[0] == about).expect("a neighbour");
    n[1].clone()
}

#[test]
fn intruders_change_nothing_and_each_refusal_is_counted_where_it_happened() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let (clean, dirty) = (dir.path().join("clean"), dir.path().join("dirty"));
    let o = lockstep(&clean, &[]).output().unwrap();
    ok(&o, "the clean run");
    let clean_s = summary_json(&clean);
    // Another CA's certificate for dg2 (what an outsider can make).
    let other = dir.path().join("other");
    let o = Command::new(RESYNC)
        .args(["certs", "--dgs", "dg2", "--out"])
        .arg(&other)
        .output()
        .unwrap();
    ok(&o, "resync certs");

    let mut run = Run(lockstep(&dirty, &[])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap());
    // Read the run's output as it comes (a full pipe would stall it).
    let mut streams = Vec::new();
    for mut r in [
        Box::new(run.0.stdout.take().unwrap()) as Box<dyn Read + Send>,
        Box::new(run.0.stderr.take().unwrap()),
    ] {
        streams.push(std::thread::spawn(move || {
            let mut b = Vec::new();
            r.read_to_end(&mut b).unwrap();
            b
        }));
    }
    let d = deployment(&dirty, &mut run.0);
    // The agents up, the plant held: the intruders go to work before its first period.
    agents_ready(&dirty, &mut run.0);
    signal("-STOP", run.0.id());
    let agent = |dg: &str, key: &str| d["agents"][dg][key].as_str().unwrap().to_owned();
    let ca = d["ca"].as_str().unwrap().to_owned();
    let tls = |dg: &str| agent(dg, "mesh");
    let tcp = |dg: &str| tls(dg).replacen("tls/", "tcp/", 1);
    // The run's keys: private, and remembered to look for them afterwards.
    let mut keys = Vec::new();
    for dg in ["dg1", "dg2", "dg3", "dg4"] {
        let k = agent(dg, "key");
        let mode = std::fs::metadata(&k).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600, "{k}");
        keys.extend(pem_body(&std::fs::read_to_string(&k).unwrap()));
    }
    let s = |x: &str| x.to_owned();
    let dg2_key = s("resync/paper/dg2/state");
    let dg3_key = s("resync/paper/dg3/state");
    let forge = |connect: &[String], id: Option<(String, String)>, puts: &[&String]| {
        let mut a = vec![s("forge"), s("--ca"), ca.clone(), s("--from"), s("1")];
        a.extend([s("--seconds"), s("600")]);
        for c in connect {
            a.extend([s("--connect"), c.clone()]);
        }
        if let Some((cert, key)) = id {
            a.extend([s("--cert"), cert, s("--key"), key]);
        }
        for p in puts {
            a.extend([s("--put"), (*p).clone()]);
        }
        intruder(&a)
    };
    // dg2's states go to dg1 and dg3 (its out-neighbours in the paper's ring).
    // (a) no certificate: TLS without one, and plain TCP, to dg1 and dg3.
    let a = forge(
        &[tls("dg1"), tcp("dg1"), tls("dg3"), tcp("dg3")],
        None,
        &[&dg2_key],
    );
    // (b) a certificate for dg2 from another CA.
    let b = forge(
        &[tls("dg1"), tls("dg3")],
        Some((
            other.join("dg2.pem").to_string_lossy().into_owned(),
            other.join("dg2.key").to_string_lossy().into_owned(),
        )),
        &[&dg2_key],
    );
    // (c) the lab's valid certificate for dg3: dg2's states on dg2's key, and on its own.
    let c = forge(
        &[tls("dg1"), tls("dg2"), tls("dg3"), tls("dg4")],
        Some((agent("dg3", "cert"), agent("dg3", "key"))),
        &[&dg2_key, &dg3_key],
    );
    // (d) a replay: dg2's messages captured with dg1's credentials, injected 20 periods late
    // with dg2's (stolen keys: the strongest intruder the freshness check faces).
    let replay = intruder(&[
        s("replay"),
        s("--ca"),
        ca.clone(),
        s("--capture"),
        tls("dg2"),
        s("--capture-cert"),
        agent("dg1", "cert"),
        s("--capture-key"),
        agent("dg1", "key"),
        s("--inject"),
        tls("dg1"),
        s("--inject"),
        tls("dg3"),
        s("--inject-cert"),
        agent("dg2", "cert"),
        s("--inject-key"),
        agent("dg2", "key"),
        s("--put"),
        dg2_key.clone(),
        s("--lag"),
        s("20"),
        s("--seconds"),
        s("600"),
    ]);
    for (i, what) in [(&a, "a"), (&b, "b"), (&c, "c"), (&replay, "replay")] {
        await_active(i, what);
    }
    signal("-CONT", run.0.id());
    let status = run.0.wait().unwrap();
    let output: Vec<Vec<u8>> = streams.into_iter().map(|t| t.join().unwrap()).collect();
    assert!(
        status.success(),
        "the intruded run: {status}\n{}",
        String::from_utf8_lossy(&output[1])
    );
    let reports: Vec<(Value, String)> = [a, b, c, replay].into_iter().map(stop).collect();

    // The law's inputs were the clean run's: the merged CSV is byte-identical.
    let x = std::fs::read(clean.join("timeseries.csv")).unwrap();
    let y = std::fs::read(dirty.join("timeseries.csv")).unwrap();
    assert!(x.len() > 100_000, "a whole run: {} bytes", x.len());
    assert!(
        x == y,
        "the intruded run's CSV differs from the clean run's"
    );

    let st = summary_json(&dirty);
    assert_eq!(st["link"]["mesh"]["tls"], true);
    let mesh = |dg: &str| life(&st, dg)["mesh"]["stats"].clone();
    for dg in ["dg1", "dg3"] {
        let m = mesh(dg);
        assert_eq!(m["tls"], true);
        assert_eq!(m["refused"]["observed"], true);
        let t = &m["refused"]["tls_refused"];
        // TLS handshake: (a) with no certificate and with no TLS at all, (b) another CA.
        for why in ["no_certificate", "not_tls", "unknown_issuer"] {
            assert!(t[why].as_u64().unwrap_or(0) > 0, "{dg}: {why}: {m}");
        }
    }
    // The access control: (c)'s puts on dg2's key, refused at dg1 and dg3, each of which
    // names dg3's certificate and denies it everything (the decision that hides their
    // subscription to dg2's key from it, so its puts there never had a subscriber).
    for dg in ["dg1", "dg3"] {
        let denials = mesh(dg)["refused"]["acl_denials"].clone();
        let denials: Vec<&str> = denials
            .as_array()
            .unwrap()
            .iter()
            .map(|d| d.as_str().unwrap())
            .collect();
        assert!(
            denials.iter().any(|d| d.contains("CertCommonName(dg3)")
                && d.contains("Declare Subscriber (egress)")
                && d.ends_with(dg2_key.as_str())),
            "{dg}: {denials:?}"
        );
    }
    assert_eq!(
        reports[2].0["puts_matched"][dg2_key.as_str()],
        0,
        "{:?}",
        reports[2]
    );
    // The sender check: (c)'s dg2 states on dg3's own key, at dg2 and dg4 (dg3's readers).
    for dg in ["dg2", "dg4"] {
        let r = &mesh(dg)["received"][dg3_key.as_str()];
        assert!(r["wrong_sender"].as_u64().unwrap() > 0, "{dg}: {r}");
    }
    // (a) and (b) never became a peer, every one of their links refused; (c) and the replay
    // did.
    for r in &reports[..2] {
        let refused = r.0["refused"].as_object().unwrap();
        assert!(refused.values().all(|n| n.as_u64().unwrap() > 0), "{r:?}");
    }
    assert_eq!(reports[0].0["refused"].as_object().unwrap().len(), 4);
    assert_eq!(reports[1].0["refused"].as_object().unwrap().len(), 2);
    assert_eq!(reports[0].0["most_peers"], 0, "{:?}", reports[0]);
    assert_eq!(reports[1].0["most_peers"], 0, "{:?}", reports[1]);
    assert!(reports[2].0["most_peers"].as_u64().unwrap() > 0);
    // Freshness: the replayed messages reached dg1 and dg3 and were refused as not newer.
    assert!(
        reports[3].0["replayed"].as_u64().unwrap() > 0,
        "{:?}",
        reports[3]
    );
    let mut replays_refused = 0;
    for dg in ["dg1", "dg3"] {
        let (dirty_n, clean_n) = (about(&st, dg, 2), about(&clean_s, dg, 2));
        assert_eq!(dirty_n["ahead"], 0);
        assert_eq!(dirty_n["bad_time"], 0);
        let n = |v: &Value| v["not_newer"].as_u64().unwrap();
        replays_refused += n(&dirty_n).saturating_sub(n(&clean_n));
    }
    assert!(replays_refused > 0, "no replay refused");
    // Nothing of the clean run was refused anywhere for what an intruder is refused for
    // (its genuine peers' links can fail otherwise: a handshake cut short under load, counted
    // `other` or `timeout`; seen: 3 `other` at dg1 at load ~80).
    for dg in ["dg1", "dg2", "dg3", "dg4"] {
        let m = &life(&clean_s, dg)["mesh"]["stats"];
        let t = &m["refused"]["tls_refused"];
        for why in [
            "no_certificate",
            "unknown_issuer",
            "bad_certificate",
            "not_tls",
        ] {
            assert_eq!(t[why].as_u64().unwrap_or(0), 0, "{dg}: {why}: {m}");
        }
    }

    // The run's keys: gone with the run, and in none of its files or output.
    for dg in ["dg1", "dg2", "dg3", "dg4"] {
        assert!(
            !Path::new(&agent(dg, "key")).exists(),
            "{dg}'s key left behind"
        );
    }
    let mut haystacks = Vec::new();
    files_under(&dirty, &mut haystacks);
    assert!(haystacks.len() > 10, "the run's files: {}", haystacks.len());
    for (i, o) in output.into_iter().enumerate() {
        haystacks.push((PathBuf::from(format!("the run's stream {i}")), o));
    }
    assert_no_key_material(&keys, &haystacks);
}

#[test]
fn certs_are_private_and_never_overwritten_unasked() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("lab");
    let certs = |extra: &[&str]| {
        Command::new(RESYNC)
            .args(["certs", "--dgs", "dg1,dg2,dg3"])
            .arg("--out")
            .arg(&out)
            .args(extra)
            .output()
            .unwrap()
    };
    let first = certs(&[]);
    ok(&first, "resync certs");
    let mut keys = Vec::new();
    let mut modes = BTreeMap::new();
    for e in std::fs::read_dir(&out).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        modes.insert(
            name.clone(),
            e.metadata().unwrap().permissions().mode() & 0o777,
        );
        if name.ends_with(".key") {
            keys.extend(pem_body(&std::fs::read_to_string(e.path()).unwrap()));
        }
    }
    assert_eq!(
        modes.len(),
        7,
        "ca.pem and a certificate and key each: {modes:?}"
    );
    for dg in ["dg1", "dg2", "dg3"] {
        assert_eq!(modes[&format!("{dg}.key")], 0o600);
        assert_eq!(modes[&format!("{dg}.pem")] & 0o022, 0, "{modes:?}");
    }
    let again = certs(&[]);
    assert_eq!(again.status.code(), Some(1));
    let e = String::from_utf8_lossy(&again.stderr);
    assert!(
        e.contains("refusing to overwrite") && e.contains("--force"),
        "{e}"
    );
    let forced = certs(&["--force"]);
    ok(&forced, "resync certs --force");
    let outputs: Vec<(PathBuf, Vec<u8>)> = [first, again, forced]
        .into_iter()
        .flat_map(|o| {
            [
                (PathBuf::from("stdout"), o.stdout),
                (PathBuf::from("stderr"), o.stderr),
            ]
        })
        .collect();
    assert_no_key_material(&keys, &outputs);
}

/// A deployment file of the paper's four agents in `dir` with `top` and each agent's `extra`
/// lines.
fn deployment_file(dir: &Path, top: &str, agent_extra: &dyn Fn(&str) -> String) -> PathBuf {
    let mut t = format!("scenario = \"paper\"\n{top}\n");
    for (i, dg) in ["dg1", "dg2", "dg3", "dg4"].iter().enumerate() {
        t += &format!(
            "[agents.{dg}]\nlocal = \"127.0.0.1:{}\"\nremote = \"127.0.0.1:{}\"\n{}\n",
            19101 + i,
            19001 + i,
            agent_extra(dg)
        );
    }
    let p = dir.join("distributed.toml");
    std::fs::write(&p, t).unwrap();
    p
}

fn agent_error(config: &Path) -> String {
    let o = Command::new(RESYNC)
        .args(["agent", "--dg", "dg1", "--config"])
        .arg(config)
        .arg("--out")
        .arg(config.parent().unwrap().join("out"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "refused at load");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn tls_configuration_is_refused_at_load_with_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let set = resync_mesh::certs::make(
        &dir.path().join("certs"),
        &["dg1", "dg2", "dg3", "dg4"].map(String::from),
        1,
        false,
    )
    .unwrap();
    let tls_agent = |dg: &str| {
        format!(
            "mesh = \"tls/127.0.0.1:1{}\"\ncert = \"certs/{dg}.pem\"\nkey = \"certs/{dg}.key\"",
            &dg[2..]
        )
    };
    let e = agent_error(&deployment_file(dir.path(), "", &tls_agent));
    assert!(
        e.contains("ca: missing") && e.contains("insecure = true"),
        "{e}"
    );
    let e = agent_error(&deployment_file(
        dir.path(),
        "ca = \"certs/nope.pem\"",
        &tls_agent,
    ));
    assert!(e.contains("ca: cannot read"), "{e}");
    let e = agent_error(&deployment_file(
        dir.path(),
        "ca = \"certs/ca.pem\"",
        &|dg| format!("mesh = \"tcp/127.0.0.1:1{}\"", &dg[2..]),
    ));
    assert!(e.contains("agents.dg1.mesh") && e.contains("tls/"), "{e}");
    let e = agent_error(&deployment_file(dir.path(), "insecure = true", &tls_agent));
    assert!(e.contains("agents.dg1.mesh") && e.contains("tcp/"), "{e}");
    std::fs::set_permissions(&set.agents["dg1"].1, std::fs::Permissions::from_mode(0o644)).unwrap();
    let e = agent_error(&deployment_file(
        dir.path(),
        "ca = \"certs/ca.pem\"",
        &tls_agent,
    ));
    assert!(e.contains("agents.dg1.key") && e.contains("0644"), "{e}");
    std::fs::remove_file(&set.agents["dg1"].0).unwrap();
    let e = agent_error(&deployment_file(
        dir.path(),
        "ca = \"certs/ca.pem\"",
        &tls_agent,
    ));
    assert!(e.contains("agents.dg1.cert: cannot read"), "{e}");
}

#[test]
fn insecure_runs_are_recorded_as_such() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(RESYNC)
        .args(["sil", "--distributed", "--mode", "lockstep", "--insecure"])
        .args(["--duration", "0.5", "--no-plots", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    ok(&o, "an insecure run");
    let s = summary_json(dir.path());
    assert_eq!(s["link"]["mesh"]["tls"], false);
    assert!(
        s["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w.as_str().unwrap().contains("--insecure")),
        "{}",
        s["warnings"]
    );
    assert_eq!(life(&s, "dg2")["mesh"]["stats"]["tls"], false);
    let d = std::fs::read_to_string(dir.path().join("distributed.toml")).unwrap();
    assert!(d.contains("insecure = true") && d.contains("tcp/") && !d.contains("tls/"));
}
