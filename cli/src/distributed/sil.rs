//! `resync sil --distributed`: the main job with one agent process per DG. Starts the OP5650
//! twin with one UDP link per DG (`op5650_emu`, `per_dg_links`) and one `resync agent` process
//! per DG (deployment in `OUT/distributed.toml`, each agent's files in `OUT/agents/dgK/`), waits
//! for them, and merges their outputs into the usual `timeseries.csv`, `summary.json` (with an
//! `agents` list) and plots.
//!
//! Order: in realtime the agents start first and say `ready` (mesh open) before the
//! twin's clock starts, so the plant's first periods are controlled; in lockstep the twin is
//! up first and waits for every agent. `--kill-agent dg2@8..12` (plug and play) sends SIGKILL
//! to dg2's agent 8 s after the twin started and starts a new one at 12 s, whose files go to
//! `OUT/agents/dg2.2/`. In lockstep an agent that ends early would leave the others waiting
//! for ever: the rest are then stopped (SIGTERM) and the run fails with the reason.

use super::config::{agent_dir, AgentAddrs, AgentMode, Deployment};
use super::merge;
use crate::cmd::hil::{EmuThread, RunResult, SilArgs, SilMode};
use crate::cmd::sim::ScenarioArgs;
use crate::exit::Status;
use crate::report::{self, Summary};
use anyhow::{bail, Context};
use hil_bridge::link::LinkConfig;
use hil_bridge::wire::Format;
use plant_model::attack::AttackSite;
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How long an agent may take to say `ready` (process start, Zenoh session), s.
const READY_TIMEOUT: Duration = Duration::from_secs(60);
/// The agents' SCHED_FIFO priority when they share the CPUs with each other and the twin:
/// below the twin's 70 (the plant must keep its clock), above the machine's other work.
const SHARED_CPU_PRIORITY: u8 = 60;
/// Above this many agents their poll sleep grows with their number ([`POLL_US_PER_AGENT`]) and
/// a lockstep twin runs at normal priority ([`EmuThread::spawn_shared`]): the paper's four keep
/// the default 20 µs and a SCHED_FIFO twin.
const POLL_SCALED_ABOVE: usize = 4;
/// The agents' poll sleep per agent, µs (`mesh64`: 640 µs, some 100 000 polls a second in all).
const POLL_US_PER_AGENT: u32 = 10;
/// How often the children are looked at.
const POLL: Duration = Duration::from_millis(5);
/// Wall seconds an agent may take to end after the twin reached its duration (its last step,
/// its files, its mesh's close) before the run stops it and fails: a lockstep agent waiting
/// for a message that will never come would otherwise hold the run up for ever.
const AFTER_TWIN_S: f64 = 30.0;

/// `--kill-agent DG@T1[..T2]`: SIGKILL agent DG at T1 s after the twin started; start it again
/// at T2.
#[derive(Clone, Debug, PartialEq)]
pub struct KillPlan {
    pub dg: String,
    pub kill_at_s: f64,
    pub restart_at_s: Option<f64>,
}

impl std::str::FromStr for KillPlan {
    type Err = String;
    fn from_str(v: &str) -> Result<Self, String> {
        let (dg, when) = v
            .split_once('@')
            .ok_or_else(|| format!("`{v}`: expected DG@T1 or DG@T1..T2 (e.g. dg2@8..12)"))?;
        let num = |x: &str| {
            x.parse::<f64>()
                .ok()
                .filter(|t| t.is_finite() && *t >= 0.0)
                .ok_or_else(|| format!("`{v}`: `{x}` is not a time ≥ 0 in s"))
        };
        let (kill, restart) = match when.split_once("..") {
            Some((a, b)) => (num(a)?, Some(num(b)?)),
            None => (num(when)?, None),
        };
        if restart.is_some_and(|r| r <= kill) {
            return Err(format!("`{v}`: the restart must come after the kill"));
        }
        Ok(KillPlan {
            dg: dg.to_owned(),
            kill_at_s: kill,
            restart_at_s: restart,
        })
    }
}

/// A distributed SIL run's request.
pub struct DistributedRun<'a> {
    /// The scenario and its overrides, as for `resync sil`.
    pub scenario: &'a ScenarioArgs,
    pub mode: SilMode,
    /// Cyber-link faults (`controller::neighbour::faults`).
    pub faults: Option<String>,
    pub kills: Vec<KillPlan>,
    /// Plain TCP between the agents (otherwise mutual TLS with a throw-away lab CA).
    pub insecure: bool,
    /// The `resync` binary the agents run.
    pub exe: PathBuf,
}

/// One process of an agent.
struct Life {
    child: Child,
    pid: u32,
    out: PathBuf,
    started_s: f64,
    ended_s: Option<f64>,
    status: Option<std::process::ExitStatus>,
    killed: bool,
    ready: Arc<AtomicBool>,
}

/// Free loopback ports for every agent: (the twin's UDP end, the agent's UDP end, its Zenoh
/// TCP endpoint) each. The sockets are held until all are found, so no two agents are given
/// the same port (64 agents ask for 192; the kernel may hand a port just released out again).
fn free_ports(n: usize) -> std::io::Result<Vec<(SocketAddr, SocketAddr, SocketAddr)>> {
    let mut held = Vec::with_capacity(n);
    for _ in 0..n {
        let plant = std::net::UdpSocket::bind("127.0.0.1:0")?;
        let local = std::net::UdpSocket::bind("127.0.0.1:0")?;
        let mesh = std::net::TcpListener::bind("127.0.0.1:0")?;
        held.push((plant, local, mesh));
    }
    held.iter()
        .map(|(p, l, m)| Ok((p.local_addr()?, l.local_addr()?, m.local_addr()?)))
        .collect()
}

/// Starts `resync agent` for `dg`, its stdout and stderr into `out/agent.log`; `ready` is set
/// when it prints its `ready` line. A restart passes `--resume-from` its last life's `out`.
fn spawn_agent(
    exe: &Path,
    deployment: &Path,
    dg: &str,
    out: &Path,
    resume_from: Option<&Path>,
    t0: Instant,
) -> anyhow::Result<Life> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let log_path = out.join("agent.log");
    let log = std::fs::File::create(&log_path)
        .with_context(|| format!("cannot create {}", log_path.display()))?;
    let mut child = Command::new(exe)
        .arg("agent")
        .arg("--config")
        .arg(deployment)
        .arg("--dg")
        .arg(dg)
        .arg("--out")
        .arg(out)
        .args(
            resume_from
                .map(|d| [std::ffi::OsStr::new("--resume-from"), d.as_os_str()])
                .into_iter()
                .flatten(),
        )
        .stdout(Stdio::piped())
        .stderr(log.try_clone()?)
        .spawn()
        .with_context(|| format!("cannot start {} agent --dg {dg}", exe.display()))?;
    let pid = child.id();
    let ready = Arc::new(AtomicBool::new(false));
    let flag = ready.clone();
    let stdout = child.stdout.take();
    std::thread::Builder::new()
        .name(format!("agent-{dg}-out"))
        .spawn(move || {
            let mut log = log;
            if let Some(o) = stdout {
                for line in BufReader::new(o).lines().map_while(Result::ok) {
                    if line.starts_with(super::agent::READY_LINE) {
                        flag.store(true, Ordering::SeqCst);
                    }
                    let _ = writeln!(log, "{line}");
                }
            }
        })?;
    Ok(Life {
        child,
        pid,
        out: out.to_path_buf(),
        started_s: t0.elapsed().as_secs_f64(),
        ended_s: None,
        status: None,
        killed: false,
        ready,
    })
}

/// Runs the distributed SIL of `r`, writing into `out`.
pub fn run(r: &DistributedRun<'_>, out: &Path) -> anyhow::Result<RunResult> {
    let s = r.scenario.load()?;
    if s.attack.at == AttackSite::Controller {
        bail!("attack.at = \"controller\": a distributed run has the plant add μ (use at = \"plant\")");
    }
    let names = s.graph.followers.clone();
    for k in &r.kills {
        if !names.contains(&k.dg) {
            bail!(
                "--kill-agent {}: not a follower ({})",
                k.dg,
                names.join(", ")
            );
        }
        if r.mode == SilMode::Lockstep {
            bail!("--kill-agent: plug and play needs --mode realtime (lockstep waits for every agent)");
        }
    }
    report::prepare_out_dir(out)?;
    let mode = match r.mode {
        SilMode::Realtime => AgentMode::Realtime,
        SilMode::Lockstep => AgentMode::Lockstep,
    };
    // The run's certificates, in a private temporary directory removed when the run ends
    // (`certs`): never in OUT, the summary or a log.
    let certs = if r.insecure {
        None
    } else {
        let dir = tempfile::Builder::new()
            .prefix("resync-certs-")
            .tempdir()
            .context("a temporary directory for the run's certificates")?;
        let set = resync_mesh::certs::make(dir.path(), &names, 1, false)?;
        Some((dir, set))
    };
    let scheme = if r.insecure { "tcp" } else { "tls" };
    // Addresses: the twin's end and the agent's end of each DG's link, and each mesh endpoint.
    let mut agents = BTreeMap::new();
    let mut emu_links = Vec::new();
    for (name, (plant, local, mesh)) in names.iter().zip(free_ports(names.len())?) {
        emu_links.push(LinkConfig::new(plant, local, Format::OpalAsyncIp));
        agents.insert(
            name.clone(),
            AgentAddrs {
                local,
                remote: plant,
                mesh: format!("{scheme}/{mesh}"),
                cert: certs.as_ref().map(|(_, set)| set.agents[name].0.clone()),
                key: certs.as_ref().map(|(_, set)| set.agents[name].1.clone()),
            },
        );
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let a = r.scenario;
    let scenario = match Path::new(&a.scenario) {
        p if p.is_file() => std::fs::canonicalize(p)?.to_string_lossy().to_string(),
        _ => a.scenario.clone(),
    };
    let deployment = Deployment {
        scenario,
        mode,
        stale_after_periods: controller::neighbour::DEFAULT_STALE_AFTER_PERIODS,
        drop_after_periods: controller::neighbour::DEFAULT_DROP_AFTER_PERIODS,
        rt_priority: (cores < names.len() + 1).then_some(SHARED_CPU_PRIORITY),
        poll_us: (names.len() > POLL_SCALED_ABOVE).then(|| POLL_US_PER_AGENT * names.len() as u32),
        faults: r.faults.clone(),
        ca: certs.as_ref().map(|(_, set)| set.ca.clone()),
        insecure: r.insecure,
        law: a.law.map(Into::into),
        attack: a.attack,
        rate_hz: a.rate_hz,
        duration_s: a.duration,
        discretisation: a.discretisation.map(Into::into),
        log_every: a.log_every,
        predict_actuation: a.predict_actuation,
        delay_compensation: a.delay_compensation,
        agents,
    };
    let dep_path = out.join("distributed.toml");
    deployment.write(&dep_path)?;
    // Check it as the agents will, before anything starts.
    Deployment::load(&dep_path)?;

    let mut emu_cfg = op5650_emu::EmuConfig::new(s.plant.clone(), emu_links[0].clone());
    emu_cfg.per_dg_links = Some(emu_links);
    emu_cfg.attack = s.attack.clone();
    emu_cfg.period_s = s.period_s();
    emu_cfg.mode = match r.mode {
        SilMode::Realtime => op5650_emu::EmuMode::Realtime,
        SilMode::Lockstep => op5650_emu::EmuMode::Lockstep,
    };
    let t0 = Instant::now();
    let stop = controller::rtsys::shutdown_flag();
    let mut lives: Vec<Vec<Life>> = Vec::new();
    let mut emu = None;
    if r.mode == SilMode::Lockstep {
        emu = Some(if names.len() > POLL_SCALED_ABOVE {
            EmuThread::spawn_shared(&emu_cfg)?
        } else {
            EmuThread::spawn(&emu_cfg, 1)?
        });
    }
    for name in &names {
        lives.push(vec![spawn_agent(
            &r.exe,
            &dep_path,
            name,
            &agent_dir(out, name),
            None,
            t0,
        )?]);
    }
    if r.mode == SilMode::Realtime {
        let deadline = Instant::now() + READY_TIMEOUT;
        while !lives.iter().all(|l| l[0].ready.load(Ordering::SeqCst)) {
            if Instant::now() > deadline || stop.load(Ordering::SeqCst) {
                stop_all(&mut lives);
                bail!("not every agent was ready within {READY_TIMEOUT:?} (see OUT/agents/*/agent.log)");
            }
            if let Some((i, st)) = lives
                .iter_mut()
                .enumerate()
                .find_map(|(i, l)| l[0].child.try_wait().ok().flatten().map(|st| (i, st)))
            {
                stop_all(&mut lives);
                bail!(
                    "agent {} ended before it was ready ({st}); see {}",
                    names[i],
                    lives[i][0].out.join("agent.log").display()
                );
            }
            std::thread::sleep(POLL);
        }
        emu = Some(EmuThread::spawn(&emu_cfg, 1)?);
    }
    let emu_start = Instant::now();
    let failure = supervise(
        r,
        &names,
        &mut lives,
        &dep_path,
        out,
        (emu_start, emu.as_ref()),
        t0,
    );
    let emu_report = emu.map(EmuThread::stop).transpose()?;
    let mut summary = Summary::start(&s);
    let files: Vec<Vec<PathBuf>> = lives
        .iter()
        .map(|l| {
            l.iter()
                .map(|x| x.out.join("timeseries.csv"))
                .filter(|p| p.exists())
                .collect()
        })
        .collect();
    let (series, merged) = merge::merge(&s, &files, out, &mut summary)?;
    let mut agents_json = Vec::new();
    for (i, l) in lives.iter().enumerate() {
        agents_json.push(agent_json(
            &names[i],
            &deployment.agents[&names[i]],
            l,
            &mut summary,
        )?);
    }
    summary.agents = Some(agents_json);
    summary.interrupted = stop.load(Ordering::SeqCst);
    summary.link = Some(serde_json::json!({
        "emulator": emu_report,
        "merge": merged,
        "mesh": { "tls": !r.insecure, "access_control": !r.insecure },
    }));
    if r.insecure {
        summary.warn(
            "--insecure: the agents' links were plain TCP, unauthenticated, without access control"
                .into(),
        );
    }
    drop(certs);
    let wall = emu_start.elapsed().as_secs_f64();
    summary.realtime_factor = if wall > 0.0 {
        summary.covered_s / wall
    } else {
        0.0
    };
    if let Some(why) = &failure {
        summary.warn(why.clone());
    }
    report::write_summary(out, &summary)?;
    if let Some(why) = failure {
        if !summary.interrupted {
            bail!("{why}");
        }
    }
    Ok(RunResult { summary, series })
}

/// `resync sil --distributed` (the command), once, or once per law with
/// `--compare`.
pub fn command(a: &SilArgs) -> anyhow::Result<Status> {
    controller::rtsys::install_shutdown_signals()?;
    let out = a.scenario.out.clone();
    if !a.compare {
        let r = run_one(a, &a.scenario, &out)?;
        return Ok(Status::of(&r.summary));
    }
    report::prepare_out_dir(&out)?;
    let mut status = Status::Ok;
    let mut series = Vec::new();
    for law in [
        crate::cmd::sim::LawArg::Conventional,
        crate::cmd::sim::LawArg::Resilient,
    ] {
        let mut sc = a.scenario.clone();
        sc.law = Some(law);
        let dir = out.join(format!("{law:?}").to_lowercase());
        let r = run_one(a, &sc, &dir)?;
        status = status.worst(Status::of(&r.summary));
        if r.summary.interrupted {
            return Ok(status);
        }
        series.push(r.series);
    }
    if !a.no_plots {
        let path = out.join("compare.png");
        crate::plot::plot_compare(&path, &series[0], &series[1])
            .map_err(|e| anyhow::anyhow!("plots: {e}"))?;
        outln!("wrote {}", path.display())?;
    }
    Ok(status)
}

fn run_one(
    a: &SilArgs,
    scenario: &crate::cmd::sim::ScenarioArgs,
    out: &Path,
) -> anyhow::Result<RunResult> {
    let request = DistributedRun {
        scenario,
        mode: a.mode,
        faults: a.faults.clone(),
        kills: a.kill_agent.clone(),
        insecure: a.insecure,
        exe: std::env::current_exe().context("the path of the resync binary")?,
    };
    let result = run(&request, out)?;
    if !a.no_plots {
        let label = format!(
            "SIL distributed {:?}: {} law, {} attack",
            a.mode, result.summary.law, result.summary.attack
        );
        crate::plot::plot_run(out, &label, &result.series)
            .map_err(|e| anyhow::anyhow!("plots: {e}"))?;
    }
    crate::cmd::sim::print_summary(out, &result.summary)?;
    Ok(result)
}

/// Waits for every agent; carries out the kill plans; in lockstep stops the rest when one
/// ends early, and every agent still running [`AFTER_TWIN_S`] after the twin (`twin`: when it
/// started, and its thread) reached its duration. Returns what went wrong, if anything.
fn supervise(
    r: &DistributedRun<'_>,
    names: &[String],
    lives: &mut [Vec<Life>],
    dep_path: &Path,
    out: &Path,
    twin: (Instant, Option<&EmuThread>),
    t0: Instant,
) -> Option<String> {
    let (emu_start, emu) = twin;
    let stop = controller::rtsys::shutdown_flag();
    let mut killed = vec![false; r.kills.len()];
    let mut restarted = vec![false; r.kills.len()];
    let mut failure = None;
    let mut forwarded = false;
    let mut twin_ended: Option<Instant> = None;
    loop {
        if twin_ended.is_none() && emu.is_some_and(EmuThread::finished) {
            twin_ended = Some(Instant::now());
        }
        if let Some(at) = twin_ended.filter(|at| at.elapsed().as_secs_f64() > AFTER_TWIN_S) {
            if failure.is_none() {
                let late: Vec<&str> = lives
                    .iter()
                    .enumerate()
                    .filter(|(_, l)| l.iter().any(|l| l.status.is_none()))
                    .map(|(i, _)| names[i].as_str())
                    .collect();
                if !late.is_empty() {
                    failure = Some(format!(
                        "agents {} had not ended {:.0} s after the twin reached its end; \
                         stopped (see OUT/agents/*/agent.log)",
                        late.join(", "),
                        at.elapsed().as_secs_f64()
                    ));
                    for l in lives.iter().flatten().filter(|l| l.status.is_none()) {
                        let _ = controller::rtsys::terminate(l.pid);
                    }
                }
            }
        }
        let now = emu_start.elapsed().as_secs_f64();
        for (p, plan) in r.kills.iter().enumerate() {
            let i = names.iter().position(|n| *n == plan.dg).unwrap_or(0);
            if !killed[p] && now >= plan.kill_at_s {
                killed[p] = true;
                if let Some(l) = lives[i].last_mut() {
                    let _ = l.child.kill(); // SIGKILL
                    l.killed = true;
                }
            }
            if killed[p] && !restarted[p] && plan.restart_at_s.is_some_and(|t| now >= t) {
                restarted[p] = true;
                let dir = out
                    .join("agents")
                    .join(format!("{}.{}", plan.dg, lives[i].len() + 1));
                // The new life takes up its adaptive gains from the last one's record, if it
                // left a usable one (killed before its first row, it starts from phi0).
                let resume = lives[i].last().map(|l| l.out.clone()).filter(|d| {
                    super::resume::Resumed::read(d, &plan.dg)
                        .map_err(|e| eprintln!("restarting {}: from phi0: {e:#}", plan.dg))
                        .is_ok()
                });
                match spawn_agent(&r.exe, dep_path, &plan.dg, &dir, resume.as_deref(), t0) {
                    Ok(l) => lives[i].push(l),
                    Err(e) => failure = Some(format!("restarting {}: {e:#}", plan.dg)),
                }
            }
        }
        let mut running = 0;
        for (i, ls) in lives.iter_mut().enumerate() {
            for l in ls.iter_mut().filter(|l| l.status.is_none()) {
                match l.child.try_wait() {
                    Ok(Some(st)) => {
                        l.status = Some(st);
                        l.ended_s = Some(t0.elapsed().as_secs_f64());
                        if !st.success() && !l.killed && failure.is_none() {
                            failure = Some(format!(
                                "agent {} (pid {}) ended with {st}; see {}",
                                names[i],
                                l.pid,
                                l.out.join("agent.log").display()
                            ));
                        }
                    }
                    _ => running += 1,
                }
            }
        }
        let pending_restart = r
            .kills
            .iter()
            .enumerate()
            .any(|(p, k)| k.restart_at_s.is_some() && !restarted[p]);
        if running == 0 && !pending_restart {
            return failure;
        }
        let lockstep_broken = r.mode == SilMode::Lockstep && failure.is_some();
        if (stop.load(Ordering::SeqCst) || lockstep_broken) && !forwarded {
            forwarded = true;
            for l in lives.iter().flatten().filter(|l| l.status.is_none()) {
                let _ = controller::rtsys::terminate(l.pid);
            }
        }
        if forwarded && pending_restart {
            // Interrupted: no restart any more.
            restarted.iter_mut().for_each(|x| *x = true);
        }
        std::thread::sleep(POLL);
    }
}

fn stop_all(lives: &mut [Vec<Life>]) {
    for l in lives.iter_mut().flatten() {
        let _ = l.child.kill();
        let _ = l.child.wait();
    }
}

/// One agent's entry of the summary's `agents` list: its DG, endpoints, every life's pid,
/// exit and counters (from its own summary.json). Its warnings join the run's, prefixed.
fn agent_json(
    dg: &str,
    addrs: &AgentAddrs,
    lives: &[Life],
    summary: &mut Summary,
) -> anyhow::Result<serde_json::Value> {
    let mut out = Vec::new();
    for l in lives {
        let own: Option<serde_json::Value> = std::fs::read_to_string(l.out.join("summary.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok());
        if let Some(w) = own.as_ref().and_then(|o| o["warnings"].as_array()) {
            for w in w.iter().filter_map(|w| w.as_str()) {
                summary.warn(format!("{dg} (pid {}): {w}", l.pid));
            }
        }
        if own
            .as_ref()
            .is_some_and(|o| o["diverged"].as_bool() == Some(true))
        {
            summary.diverged = true;
        }
        let exit = l.status.map(|st| {
            serde_json::json!({ "code": st.code(), "signal": std::os::unix::process::ExitStatusExt::signal(&st) })
        });
        out.push(serde_json::json!({
            "pid": l.pid,
            "out": l.out,
            "started_s": l.started_s,
            "ended_s": l.ended_s,
            "killed": l.killed,
            "exit": exit,
            "cycles": own.as_ref().map(|o| o["link"]["cycles"].clone()),
            "link": own.as_ref().map(|o| o["link"]["stats"].clone()),
            "timing": own.as_ref().map(|o| o["timing"].clone()),
            "resumed": own.as_ref().map(|o| o["agent"]["resumed"].clone()),
            "neighbours": own.as_ref().map(|o| o["agent"]["neighbours"].clone()),
            "mesh": own.as_ref().map(|o| o["agent"]["mesh"].clone()),
            "process": own.as_ref().map(|o| o["agent"]["process"].clone()),
        }));
    }
    Ok(serde_json::json!({
        "dg": dg,
        "pid": lives.first().map(|l| l.pid),
        "endpoints": { "local": addrs.local, "remote": addrs.remote, "mesh": addrs.mesh },
        "lives": out,
    }))
}
