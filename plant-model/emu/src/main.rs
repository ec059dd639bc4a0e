//! `op5650-emu`: the software OP5650 (see `op5650_emu` and `docs/emulator.md`).
//!
//! ```text
//! op5650-emu (--bind ADDR --remote ADDR | --dg-link LOCAL=REMOTE …) [--format opal-asyncip] [--rate-hz 1000]
//!            [--mode realtime|lockstep] [--reply after-step|on-receipt] [--paced-controller]
//!            [--spin-us 50] [--attack none|table1|exp-only] [--plant paper|ieee34|FILE]
//!            [--duration S] [--watchdog-ms 50] [--idle-exit-s 5] [--dev-id 0]
//! ```
//!
//! Prints `{"listening": "ADDR"}` on stderr once bound (with `--dg-link`: `{"listening":
//! ["ADDR", …]}`, one per DG), and the JSON report on stdout when it
//! ends (duration done, lockstep idle, or SIGINT/SIGTERM). Exit status: 0 after a clean end,
//! 1 if the plant diverged, 2 for a configuration error.

#![deny(unsafe_code)]

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use clap::Parser;
use hil_bridge::link::LinkConfig;
use hil_bridge::signals::{SignalMaps, SignalMapsConfig};
use hil_bridge::wire::Format;
use op5650_emu::{EmuConfig, EmuMode, Emulator, ExitReason, Reply};
use plant_model::attack::{AttackConfig, Preset};
use plant_model::PlantParams;

/// A flag set on SIGINT/SIGTERM (signal-hook's handler only stores to it); the emulator loop
/// polls it.
fn stop_on_signals() -> std::io::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone())?;
    }
    Ok(stop)
}

#[derive(Parser, Debug)]
#[command(
    name = "op5650-emu",
    version,
    about = "Software OP5650: the averaged microgrid served on UDP"
)]
struct Args {
    /// Local address to bind (port 0 picks one; printed on stderr).
    #[arg(long, required_unless_present = "dg_link", conflicts_with = "dg_link")]
    bind: Option<SocketAddr>,
    /// The controller's address (frames go there; only frames from there are accepted).
    #[arg(long, required_unless_present = "dg_link", conflicts_with = "dg_link")]
    remote: Option<SocketAddr>,
    /// One link per DG, for a distributed controller (`resync agent` per DG): given once per
    /// DG of the plant, in DG order, `LOCAL=REMOTE` (bind LOCAL, the DG's agent at REMOTE).
    /// Link i carries DG i + 1 alone with the 1-DG default maps and `dev_id` = i + 1
    /// (`EmuConfig::per_dg_links`). Instead of --bind/--remote.
    #[arg(long, value_name = "LOCAL=REMOTE", value_parser = dg_link)]
    dg_link: Vec<(SocketAddr, SocketAddr)>,
    /// Wire format: opal-asyncip, villas-binary, raw, raw-f32-le, raw-f32-be, raw-f64-le,
    /// raw-f64-be.
    #[arg(long, default_value = "opal-asyncip")]
    format: Format,
    /// Exchange rate [Hz] (the period must be a multiple of the plant step).
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// realtime (own fixed-period loop) or lockstep (one period per controller frame).
    #[arg(long, default_value = "realtime")]
    mode: EmuMode,
    /// Lockstep: answer a run frame after advancing the period (after-step, `resync sim`'s
    /// order) or at once with the state before its rates act, then advance (on-receipt: the
    /// plant's compute leaves the round trip, the loop gains one period of delay).
    #[arg(long, default_value = "after-step")]
    reply: Reply,
    /// Lockstep: the controller sends one frame per period; sleep between frames (until one
    /// period after the last, less --spin-us) instead of polling all the time.
    #[arg(long)]
    paced_controller: bool,
    /// Spin (yielding) this long before each realtime deadline, or before the next frame is
    /// due with --paced-controller [µs]; default 50.
    #[arg(long)]
    spin_us: Option<f64>,
    /// Actuator-side attack preset: none, table1, exp-only.
    #[arg(long, default_value = "none")]
    attack: Preset,
    /// Attack signals from a TOML file (an `[[signal]]` list, optionally `preset = …`); added
    /// to `--attack`.
    #[arg(long)]
    attack_file: Option<PathBuf>,
    /// The plant: `paper` (the 4-DG microgrid, default), `ieee34` (the IEEE 34-bus feeder with
    /// four inverters), or a plant TOML file (the schema of scenarios/paper-plant.toml).
    #[arg(long, default_value = "paper")]
    plant: String,
    /// Stop after this much plant time [s].
    #[arg(long)]
    duration: Option<f64>,
    /// Model-side watchdog timeout [ms].
    #[arg(long, default_value_t = 50.0)]
    watchdog_ms: f64,
    /// Lockstep: exit when no controller frame came for this long [s].
    #[arg(long, default_value_t = op5650_emu::DEFAULT_IDLE_EXIT_S)]
    idle_exit_s: f64,
    /// dev_id (villas source_index) of sent frames.
    #[arg(long, default_value_t = 0)]
    dev_id: i16,
    /// SO_RCVBUF [bytes].
    #[arg(long)]
    rcvbuf: Option<usize>,
    /// DSCP code point 0..=63 of sent frames.
    #[arg(long)]
    dscp: Option<u8>,
    /// Signal maps from the `[signals]` table of a TOML file — the scenario or lab file the
    /// controller runs, so both ends speak the same map; default: the default maps.
    #[arg(long)]
    signals: Option<PathBuf>,
}

/// `LOCAL=REMOTE` of `--dg-link`.
fn dg_link(v: &str) -> Result<(SocketAddr, SocketAddr), String> {
    let (l, r) = v
        .split_once('=')
        .ok_or_else(|| format!("{v:?}: expected LOCAL=REMOTE (two socket addresses)"))?;
    let addr = |a: &str| {
        a.trim()
            .parse::<SocketAddr>()
            .map_err(|e| format!("{a:?}: {e}"))
    };
    Ok((addr(l)?, addr(r)?))
}

/// The `[signals]` table of `path` (other tables are the controller's and ignored), refused
/// with its key (`signals.plant_to_controller[4]: …`) as the controller refuses it.
fn signal_maps(path: &std::path::Path, format: &Format) -> Result<SignalMaps, String> {
    #[derive(serde::Deserialize)]
    struct File {
        signals: Option<SignalMapsConfig>,
    }
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let f: File = toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let cfg = f
        .signals
        .ok_or_else(|| format!("{}: no [signals] table", path.display()))?;
    SignalMaps::load(cfg, format).map_err(|e| format!("{}: signals.{e}", path.display()))
}

fn config(a: &Args) -> Result<EmuConfig, String> {
    let plant = match a.plant.as_str() {
        "paper" => PlantParams::paper_4dg(),
        "ieee34" => PlantParams::ieee34(),
        p => {
            let text = std::fs::read_to_string(p).map_err(|e| format!("{p}: {e}"))?;
            PlantParams::from_toml_str(&text).map_err(|e| format!("{p}: {e}"))?
        }
    };
    let mut attack = match &a.attack_file {
        None => AttackConfig::default(),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?;
            toml::from_str::<AttackConfig>(&text).map_err(|e| format!("{}: {e}", p.display()))?
        }
    };
    if a.attack != Preset::None {
        if attack.preset.is_some_and(|p| p != a.attack) {
            return Err("--attack and the preset in --attack-file differ".into());
        }
        attack.preset = Some(a.attack);
    }
    if !(a.rate_hz.is_finite() && a.rate_hz > 0.0) {
        return Err(format!("--rate-hz {}: must be positive", a.rate_hz));
    }
    let with_options = |local, remote| {
        let mut link = LinkConfig::new(local, remote, a.format);
        link.rcvbuf = a.rcvbuf;
        link.dscp = a.dscp;
        link
    };
    let per_dg: Vec<LinkConfig> = a.dg_link.iter().map(|&(l, r)| with_options(l, r)).collect();
    let link = match (a.bind, a.remote, per_dg.first()) {
        (Some(b), Some(r), _) => with_options(b, r),
        (_, _, Some(first)) => first.clone(),
        _ => return Err("--bind and --remote, or --dg-link, are required".into()),
    };
    if !per_dg.is_empty() && a.signals.is_some() {
        return Err(
            "--signals: not with --dg-link (each DG's link uses the 1-DG default maps)".into(),
        );
    }
    let maps = a
        .signals
        .as_deref()
        .map(|p| signal_maps(p, &a.format))
        .transpose()?;
    let mut cfg = EmuConfig::new(plant, link);
    if let Some(m) = maps {
        cfg.plant_map = Some(m.plant_to_controller().clone());
        cfg.controller_map = Some(m.controller_to_plant().clone());
    }
    cfg.attack = attack;
    cfg.period_s = 1.0 / a.rate_hz;
    cfg.mode = a.mode;
    cfg.reply = a.reply;
    cfg.paced_controller = a.paced_controller;
    if let Some(us) = a.spin_us {
        cfg.spin_s = us * 1e-6;
    }
    cfg.duration_s = a.duration;
    cfg.watchdog_after_s = a.watchdog_ms * 1e-3;
    cfg.idle_exit_s = a.idle_exit_s;
    cfg.dev_id = a.dev_id;
    if !per_dg.is_empty() {
        cfg.per_dg_links = Some(per_dg);
    }
    Ok(cfg)
}

fn main() -> ExitCode {
    let args = Args::parse();
    let stop = match stop_on_signals() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("op5650-emu: installing signal handlers: {e}");
            return ExitCode::from(2);
        }
    };
    let cfg = match config(&args) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("op5650-emu: {e}");
            return ExitCode::from(2);
        }
    };
    let emu = match Emulator::open(&cfg) {
        Ok(e) => e,
        Err(e) => {
            eprintln!("op5650-emu: {e}");
            return ExitCode::from(2);
        }
    };
    if cfg.per_dg_links.is_some() {
        let addrs: Vec<String> = emu
            .local_addrs()
            .iter()
            .map(|a| a.map_or_else(|| "?".into(), |a| a.to_string()))
            .collect();
        eprintln!("{}", serde_json::json!({ "listening": addrs }));
    } else if let Some(addr) = emu.local_addr() {
        eprintln!("{}", serde_json::json!({ "listening": addr.to_string() }));
    }
    let report = emu.run(&stop);
    match serde_json::to_string_pretty(&report) {
        Ok(j) => println!("{j}"),
        Err(e) => eprintln!("op5650-emu: report: {e}"),
    }
    if report.exit == ExitReason::PlantDiverged {
        eprintln!(
            "op5650-emu: plant diverged: {}",
            report.plant_error.as_deref().unwrap_or("?")
        );
        return ExitCode::from(1);
    }
    ExitCode::SUCCESS
}
