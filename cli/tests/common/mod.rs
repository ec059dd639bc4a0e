//! The paper firmware cycle around an in-process [`Transport`], for the cycle bench
//! (`benches/cycle.rs`, which includes this file by path) and the allocation test
//! (`tests/firmware_alloc.rs`): built as `resync run` builds it, on-frame at 1 kHz with the
//! default watchdog and maps, and without its threads but the logger's, which drains the
//! telemetry to a null sink. `controller` and `resync` cannot be normal dependencies of the
//! shared test kit (`resync_tests`, a dev-dependency of theirs), so this lives beside the tests
//! of the one package that has both.

use controller::executor::{Cycle, CycleControl, FrameSource};
use controller::firmware::{AgentRole, Clocking, FirmwareCycle, FirmwareParts, Telemetry};
use controller::telemetry::{self, Logger};
use controller::time::{Nanos, Tick, Trigger};
use controller::watchdog::{Heartbeat, SignalKind, Watchdog, WatchdogConfig};
use hil_bridge::link::Transport;
use hil_bridge::signals::SignalMap;
use resync::scenario::Scenario;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// The cycle's period.
pub const PERIOD: Nanos = Nanos(1_000_000);

/// The logger thread of [`paper_cycle`]: join it after dropping the cycle.
pub type NullLogger = Logger<fn(Telemetry)>;

/// The firmware cycle of `s` (its law, period and divergence envelope) with the default signal
/// maps for its DGs, around `link`: every plant slot finite-checked, the default watchdog and
/// input ranges, on-frame without resend, no step limit (the others: [`cycle_with`]'s
/// `clocking` and `steps_limit`).
#[allow(dead_code)] // used by the bench and the allocation test, not by every test
pub fn paper_cycle<L: Transport>(s: &Scenario, link: L) -> (FirmwareCycle<L>, NullLogger) {
    cycle_with(
        s,
        link,
        None,
        false,
        Clocking::OnFrame { resend: false },
        u64::MAX,
    )
}

/// [`Telemetry::Live`] records the null sink has seen (all cycles of the process).
pub static LIVE_RECORDS: AtomicU64 = AtomicU64::new(0);

/// [`paper_cycle`] watched by a monitor: it emits [`Telemetry::Live`] records (counted in
/// [`LIVE_RECORDS`]).
#[allow(dead_code)] // used by the allocation test, not by the bench
pub fn monitored_cycle<L: Transport>(s: &Scenario, link: L) -> (FirmwareCycle<L>, NullLogger) {
    cycle_with(
        s,
        link,
        None,
        true,
        Clocking::OnFrame { resend: false },
        u64::MAX,
    )
}

/// [`paper_cycle`] for one agent of a distributed controller: its frames carry its DG alone.
#[allow(dead_code)] // used by the allocation test, not by the bench
pub fn agent_cycle<L: Transport>(
    s: &Scenario,
    link: L,
    agent: AgentRole,
) -> (FirmwareCycle<L>, NullLogger) {
    cycle_with(
        s,
        link,
        Some(agent),
        false,
        Clocking::OnFrame { resend: false },
        u64::MAX,
    )
}

/// [`agent_cycle`] in lockstep (`resync agent` of a lockstep deployment: resends, waits for
/// its neighbours' messages of each period), ending after `steps` law steps.
#[allow(dead_code)] // used by the lockstep agent's test, not by the bench
pub fn lockstep_agent_cycle<L: Transport>(
    s: &Scenario,
    link: L,
    agent: AgentRole,
    steps: u64,
) -> (FirmwareCycle<L>, NullLogger) {
    cycle_with(
        s,
        link,
        Some(agent),
        false,
        Clocking::OnFrame { resend: true },
        steps,
    )
}

fn cycle_with<L: Transport>(
    s: &Scenario,
    link: L,
    agent: Option<AgentRole>,
    live: bool,
    clocking: Clocking,
    steps_limit: u64,
) -> (FirmwareCycle<L>, NullLogger) {
    let n = if agent.is_some() {
        1
    } else {
        s.graph.followers.len()
    };
    let plant_map = SignalMap::plant_to_controller_default(n);
    let ctrl_map = SignalMap::controller_to_plant_default(n);
    let wd = WatchdogConfig::default();
    let timeouts = wd.validate(PERIOD).expect("the default watchdog");
    let (tx, rx) = telemetry::channel::<Telemetry>(telemetry::DEFAULT_CAPACITY);
    let sink: fn(Telemetry) = |t| {
        if let Telemetry::Live(_) = t {
            LIVE_RECORDS.fetch_add(1, Ordering::Relaxed);
        }
    };
    let logger =
        Logger::spawn("sink", rx, Duration::from_micros(50), sink).expect("the logger thread");
    let cycle = FirmwareCycle::new(FirmwareParts {
        link,
        plant: plant_map.plant_layout().expect("the default plant layout"),
        ctrl: ctrl_map
            .controller_layout()
            .expect("the default controller layout"),
        kinds: vec![SignalKind::Finite; plant_map.len()],
        ranges: wd.ranges,
        law: s.build_law(),
        watchdog: Watchdog::new(timeouts),
        clocking,
        period_s: s.period_s(),
        steps_limit,
        telemetry: tx,
        heartbeat: Heartbeat::new(),
        seq_mirror: Arc::new(AtomicU32::new(0)),
        envelope: s.report.envelope(),
        agent,
        live,
    });
    (cycle, logger)
}

/// Cycle `k` as the on-frame executor runs it at 1 kHz from t = 1 s: a poll, then the cycle
/// with the tick of that poll (a frame, or the timeout if none came). Returns whether a frame
/// was taken and what the cycle said.
pub fn run_cycle<L: Transport>(cycle: &mut FirmwareCycle<L>, k: u64) -> (bool, CycleControl) {
    let now = Nanos(1_000_000_000 + k * PERIOD.0);
    let got = cycle.poll(now);
    let tick = Tick {
        k,
        deadline: now,
        woke: now,
        unix: None,
        period: PERIOD,
        overruns: 0,
        skipped: 0,
        trigger: if got {
            Trigger::Frame
        } else {
            Trigger::Timeout
        },
    };
    (got, cycle.run_cycle(&tick))
}
