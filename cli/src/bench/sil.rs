//! One SIL run of the real firmware path for the benches: [`crate::cmd::hil::run_firmware_with`]
//! (the function `resync run` calls) against an in-process `op5650-emu` on another core, the
//! firmware's link wrapped in a [`Probe`], and the paper scenario at the bench's rate.

use super::probe::{Probe, ProbeSamples};
use crate::cmd::hil::{free_ports, run_firmware_with, EmuThread, RunSetup};
use crate::scenario::{Overrides, Scenario};
use controller::executor::ExecutorConfig;
use controller::firmware::Clocking;
use controller::rtsys;
use controller::watchdog::WatchdogConfig;
use hil_bridge::link::LinkConfig;
use hil_bridge::signals::SignalMap;
use hil_bridge::wire::Format;
use serde_json::json;
use std::path::Path;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// The paper scenario at `rate_hz` for `duration_s`.
pub(super) fn paper_at(rate_hz: f64, duration_s: f64) -> anyhow::Result<Scenario> {
    Ok(Scenario::paper().with(&Overrides {
        rate_hz: Some(rate_hz),
        duration_s: Some(duration_s),
        ..Default::default()
    })?)
}

/// One SIL run of the real firmware path, the executor in periodic mode (as `resync run` runs
/// by default), against an in-process `op5650-emu` pinned to `emu_cpu` (SCHED_FIFO 70, as
/// `resync sil`), through a [`Probe`].
pub(super) struct SilRun {
    pub(super) summary: crate::report::Summary,
    pub(super) rtt: Vec<u64>,
    pub(super) wire: Vec<u64>,
    pub(super) pre_send: Vec<u64>,
    pub(super) starts: Vec<u64>,
    /// Waits for a reply that ended without one.
    pub(super) no_reply: u64,
    pub(super) emu: serde_json::Value,
}

/// `emu` sets the emulator's pacing and reply on top of the scenario's plant, attack and
/// period; `await_reply_ns` is the [`Probe`]'s wait for each reply (`None`: none); `monitor`
/// feeds a live monitor (`bench jitter --vs-monitor`).
#[allow(clippy::too_many_arguments)]
pub(super) fn run_sil_probed(
    s: &Scenario,
    emu: impl FnOnce(&mut op5650_emu::EmuConfig),
    executor: ExecutorConfig,
    emu_cpu: usize,
    out: &Path,
    record_starts: bool,
    await_reply_ns: Option<u64>,
    monitor: Option<crate::monitor::MonitorFeed>,
) -> anyhow::Result<SilRun> {
    let (ctrl_addr, emu_addr) = free_ports()?;
    let mut emu_cfg = op5650_emu::EmuConfig::new(
        s.plant.clone(),
        LinkConfig::new(emu_addr, ctrl_addr, Format::OpalAsyncIp),
    );
    emu_cfg.attack = s.attack.clone();
    emu_cfg.period_s = s.period_s();
    emu(&mut emu_cfg);
    let emu = EmuThread::spawn(&emu_cfg, emu_cpu)?;
    let cap = (s.steps() as usize)
        .saturating_mul(2)
        .clamp(1024, 20_000_000);
    let rec = ProbeSamples::new(cap, record_starts);
    let echo_slot =
        SignalMap::plant_to_controller_default(s.graph.followers.len()).slot_of("echo_seq");
    let setup = RunSetup {
        link: LinkConfig::new(ctrl_addr, emu_addr, Format::OpalAsyncIp),
        executor,
        watchdog: WatchdogConfig::default(),
        clocking: Clocking::Periodic,
        out: out.to_path_buf(),
        steps: s.steps(),
        wall_limit: None,
        // The bench draws its own bar over its runs.
        progress: None,
        monitor,
    };
    if emu_cfg.mode == op5650_emu::EmuMode::Realtime {
        std::thread::sleep(Duration::from_millis(20));
    }
    let rec2 = rec.clone();
    let result = run_firmware_with(s, setup, rtsys::shutdown_flag(), move |link| {
        Probe::new(link, rec2, record_starts, echo_slot, await_reply_ns)
    });
    let emu_report = emu.stop()?;
    let result = result?;
    Ok(SilRun {
        summary: result.summary,
        rtt: rec.rtt.to_vec(),
        wire: rec.wire.to_vec(),
        pre_send: rec.pre_send.to_vec(),
        starts: rec.starts.to_vec(),
        no_reply: rec.no_reply.load(Ordering::Relaxed),
        emu: json!({
            "periods": emu_report.periods,
            "overruns": emu_report.overruns,
            "max_late_us": emu_report.max_late_ns as f64 / 1e3,
            "frames_received": emu_report.frames_received,
            "duplicates_replied": emu_report.duplicates_replied,
        }),
    })
}
