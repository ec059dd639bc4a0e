//! `resync agent --config FILE --dg dgK`: the firmware of one DG alone, as one board or process
//! of a distributed controller runs it — its own fixed-period loop, its own UDP link to the
//! plant (a frame carrying its DG only, `dev_id` = K), its own watchdogs, record and summary —
//! with its neighbours' setpoints over Zenoh (`resync_mesh`). The real-time thread never calls
//! Zenoh: it hands its state to the mesh's publisher thread and takes the neighbours' messages
//! through the bounded lock-free channels of `controller::neighbour`.

use super::config::{AgentMode, Deployment, Loaded};
use crate::cmd::hil::{run_firmware_agent, RunResult, RunSetup, DEFAULT_GRACE_S};
use crate::exit::Status;
use crate::report;
use anyhow::Context;
use controller::firmware::{AgentRole, Clocking};
use controller::graph::Graph;
use controller::neighbour::{exchange, AgeBounds, Neighbours};
use hil_bridge::link::LinkConfig;
use hil_bridge::signals::SignalMaps;
use hil_bridge::wire::Format;
use std::path::PathBuf;
use std::time::Duration;

/// The line an agent prints on stdout once its mesh is open, just before its link is bound
/// (what `resync sil --distributed` waits for before the plant's clock starts; a frame that
/// comes before the bind is lost, and the next one taken).
pub const READY_LINE: &str = "ready";

#[derive(clap::Args, Clone, Debug)]
pub struct AgentArgs {
    /// The deployment file (`docs/distributed.md`): scenario, mode, and every agent's
    /// addresses.
    #[arg(long)]
    pub config: PathBuf,
    /// The DG this agent controls (a follower name of the scenario's graph, e.g. `dg2`).
    #[arg(long)]
    pub dg: String,
    /// Output directory (timeseries.csv, session.rec, summary.json of this DG).
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Fail if SCHED_FIFO, mlockall or pinning is refused (otherwise a warning).
    #[arg(long)]
    pub require_rt: bool,
    /// Realtime: the run also ends at duration + grace of wall time, s.
    #[arg(long, default_value_t = DEFAULT_GRACE_S)]
    pub grace: f64,
    /// A restart: start the law's adaptive gains φ_f, φ_v from the last row of this DG in
    /// DIR/timeseries.csv (the previous life's output directory) instead of the scenario's
    /// phi0 (`super::resume`; recorded in the summary's `agent.resumed`).
    #[arg(long, value_name = "DIR")]
    pub resume_from: Option<PathBuf>,
    #[command(flatten)]
    pub monitor: crate::monitor::MonitorArgs,
}

/// `resync agent`.
pub fn run(a: &AgentArgs) -> anyhow::Result<Status> {
    controller::rtsys::install_shutdown_signals()?;
    let loaded = Deployment::load(&a.config)?;
    let i = loaded.index_of(&a.dg)?;
    let monitor = crate::monitor::start_for(&a.monitor, &loaded.scenario, i, 1)?;
    let feed = monitor.as_ref().map(crate::monitor::Monitor::feed);
    let resumed = a
        .resume_from
        .as_deref()
        .map(|dir| super::resume::Resumed::read(dir, &a.dg))
        .transpose()?;
    if let Some(r) = &resumed {
        eprintln!(
            "agent {}: resuming φ_f = {}, φ_v = {} from t = {} s of {}",
            a.dg,
            r.phi_f,
            r.phi_v,
            r.t_s,
            r.from.display()
        );
    }
    let result = run_agent(&loaded, &a.dg, &a.out, a.require_rt, a.grace, resumed, feed)?;
    crate::cmd::sim::print_summary(&a.out, &result.summary)?;
    crate::monitor::end(monitor, &a.monitor, &result.summary)?;
    Ok(Status::of(&result.summary))
}

/// The mesh's configuration for agent `dg`: it listens on its own endpoint, connects to every
/// neighbour's (in and out, so a restarted agent reaches them all by itself), subscribes to
/// its in-neighbours and lets its out-neighbours read its key (with TLS, the access control
/// allows nothing else, and names every other follower to deny it everything); its TLS files
/// checked ([`Loaded::tls_files`]). O(N).
pub fn mesh_config(loaded: &Loaded, dg: &str) -> anyhow::Result<resync_mesh::MeshConfig> {
    let s = &loaded.scenario;
    let graph = Graph::new(&s.graph)?;
    let i = loaded.index_of(dg)?;
    let names = &s.graph.followers;
    let ins: Vec<usize> = graph.neighbours(i).iter().map(|e| e.from).collect();
    let outs: Vec<usize> = (0..names.len())
        .filter(|&j| graph.neighbours(j).iter().any(|e| e.from == i))
        .collect();
    let mut peers: Vec<usize> = ins.iter().chain(&outs).copied().collect();
    peers.sort_unstable();
    peers.dedup();
    let agents = &loaded.deployment.agents;
    Ok(resync_mesh::MeshConfig {
        scenario: s.name.clone(),
        dg: dg.to_owned(),
        listen: vec![agents[dg].mesh.clone()],
        connect: peers
            .iter()
            .map(|&j| agents[&names[j]].mesh.clone())
            .collect(),
        subscribe: ins.iter().map(|&j| names[j].clone()).collect(),
        expect: ins.iter().map(|&j| (names[j].clone(), j as u16)).collect(),
        tls: loaded.tls_files(dg)?,
        readers: outs.iter().map(|&j| names[j].clone()).collect(),
        // Every other name the lab CA issues a certificate for, this agent's own included.
        others: (0..names.len())
            .filter(|j| !peers.contains(j))
            .map(|j| names[j].clone())
            .collect(),
    })
}

/// Runs agent `dg` of `loaded` to its end and writes its files into `out` (and feeds
/// `monitor`, `--monitor`); its law starts from the `resumed` gains, if any.
pub fn run_agent(
    loaded: &Loaded,
    dg: &str,
    out: &std::path::Path,
    require_rt: bool,
    grace_s: f64,
    resumed: Option<super::resume::Resumed>,
    monitor: Option<crate::monitor::MonitorFeed>,
) -> anyhow::Result<RunResult> {
    let i = loaded.index_of(dg)?;
    let d = &loaded.deployment;
    let addrs = &d.agents[dg];
    let mut s = loaded.scenario.clone();
    // The agent's link carries its own DG alone, named dg1 in the link's maps (the dev_id
    // says which DG it is), with t_sim: ages are counted in plant time.
    s.signals = Some(SignalMaps::default_for(1));
    if let Some(r) = &resumed {
        r.apply(&mut s.law);
    }
    let graph = Graph::new(&s.graph)?;
    let ex = exchange();
    let neighbours = Neighbours::new(
        &graph,
        i,
        AgeBounds {
            period_s: s.period_s(),
            stale_after_periods: d.stale_after_periods,
            drop_after_periods: d.drop_after_periods,
        },
        ex.inbox_rx,
        ex.outbox,
        &loaded.faults_into(i),
    )?;
    let mesh_cfg = mesh_config(loaded, dg)?;
    let mesh =
        resync_mesh::Mesh::open(&mesh_cfg, ex.outbox_rx, ex.inbox_tx).with_context(|| {
            format!(
                "agent {dg}: opening the Zenoh session on {:?}",
                mesh_cfg.listen
            )
        })?;
    outln!("{READY_LINE} {dg}")?;
    let mut link = LinkConfig::new(addrs.local, addrs.remote, Format::OpalAsyncIp);
    link.dev_id = (i + 1) as i16;
    if let Some(us) = d.poll_us {
        controller::time::set_sharing_poll(Duration::from_micros(us.into()));
    }
    let mut executor = s.executor.clone().unwrap_or_default();
    executor.require_rt |= require_rt;
    let lockstep = d.mode == AgentMode::Lockstep;
    if let Some(p) = d.rt_priority {
        executor.priority = p;
    }
    if lockstep {
        // Lockstep is not real time: an agent waits on its peers and the plant every period
        // (sleeping between polls, `controller::time::SharingClock`), and SCHED_FIFO agents polling
        // another would keep the plant and the mesh off the CPUs.
        executor.priority = 0;
        executor.mlockall = false;
    }
    let setup = RunSetup {
        link,
        executor,
        watchdog: s.watchdog.unwrap_or_default(),
        clocking: Clocking::OnFrame { resend: lockstep },
        out: out.to_path_buf(),
        steps: s.steps(),
        wall_limit: if lockstep {
            None
        } else {
            Duration::try_from_secs_f64(s.duration_s + grace_s).ok()
        },
        progress: None,
        monitor,
    };
    let role = AgentRole {
        index: i,
        neighbours,
    };
    let result = run_firmware_agent(&s, setup, controller::rtsys::shutdown_flag(), role);
    let stats = mesh.close();
    let mut result = result?;
    let neighbours = result
        .summary
        .agent
        .take()
        .and_then(|mut v| v.get_mut("neighbours").map(serde_json::Value::take));
    result.summary.agent = Some(serde_json::json!({
        "dg": dg,
        "index": i,
        "pid": std::process::id(),
        "mode": d.mode,
        "link": { "local": addrs.local, "remote": addrs.remote, "dev_id": i + 1 },
        "mesh": {
            "listen": mesh_cfg.listen,
            "connect": mesh_cfg.connect,
            "subscribe": mesh_cfg.subscribe,
            "stats": stats,
        },
        "neighbours": neighbours,
        "resumed": resumed,
        // The whole process (RT cycle, mesh and Zenoh threads) over its life.
        "process": controller::rtsys::usage().ok(),
    }));
    report::write_summary(out, &result.summary)?;
    Ok(result)
}
