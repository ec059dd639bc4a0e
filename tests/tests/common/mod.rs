//! What the end-to-end test binaries of `tests/tests/` share that needs the `resync` crate:
//! the kit (`resync_tests`, `tests/src/`) cannot depend on it, since `resync`'s own tests use
//! the kit (a dependency cycle). Each binary includes this file with `mod common;`.
#![allow(dead_code)]

use std::net::SocketAddr;
use std::path::Path;

use controller::executor::ExecutorConfig;
use controller::firmware::Clocking;
use controller::watchdog::WatchdogConfig;
use hil_bridge::link::LinkConfig;
use hil_bridge::wire::Format;
use resync::cmd::hil::RunSetup;
use resync::scenario::{Overrides, Scenario};

/// The paper scenario, cut to `duration_s` seconds.
pub fn paper_for(duration_s: f64) -> Scenario {
    Scenario::paper()
        .with(&Overrides {
            duration_s: Some(duration_s),
            ..Default::default()
        })
        .unwrap()
}

/// A `run_firmware` set-up for `s`: opal-asyncip from `ctrl` to the plant at `plant`, the RT
/// thread pinned to CPU 0, the default watchdog, `clocking`, outputs in `out`.
pub fn run_setup(
    s: &Scenario,
    ctrl: SocketAddr,
    plant: SocketAddr,
    clocking: Clocking,
    out: &Path,
) -> RunSetup {
    RunSetup {
        link: LinkConfig::new(ctrl, plant, Format::OpalAsyncIp),
        executor: ExecutorConfig {
            cpu: Some(0),
            ..ExecutorConfig::default()
        },
        watchdog: WatchdogConfig::default(),
        clocking,
        out: out.to_path_buf(),
        steps: s.steps(),
        wall_limit: None,
        progress: None,
        monitor: None,
    }
}
