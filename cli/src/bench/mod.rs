//! `resync bench jitter`, `resync bench rtt` and `resync bench mesh`: timing benchmarks of the
//! real loop, each beside a baseline run in the same invocation (the machine is shared and
//! noisy; only ratios taken minutes apart on the same host mean anything). See
//! `docs/timing.md` for the method.
//!
//! - **jitter**: the executor of `resync run` ([`controller::executor::spawn_rt`],
//!   [`controller::executor::Executor`] in periodic mode, the same real-time requests) driving
//!   (1) an empty [`controller::executor::Cycle`] and (2) the full paper cycle —
//!   [`crate::cmd::hil::run_firmware_with`], the function `resync run` calls, with the
//!   real [`controller::firmware::FirmwareCycle`] exchanging UDP frames with an `op5650-emu` in
//!   realtime mode on the other core (as `resync sil` runs it) — and, with `--vs-cyclictest`,
//!   Debian's cyclictest with the same period, priority, core, mlockall and number of loops,
//!   the three interleaved in blocks (`--block-s`) with the host's steal time (`/proc/stat`)
//!   read around each run. Wake-up latency is `cycle start − deadline` for resync and
//!   cyclictest's own latency (`wake − programmed expiry`): the same quantity.
//! - **rtt**: the controller ⇄ `op5650-emu` round trip measured by the firmware itself through
//!   the plant's `echo_seq` slot, one round trip per period as in a real run: the firmware
//!   ([`crate::cmd::hil::run_firmware_with`], executor in periodic mode) against the emulator
//!   in lockstep answering each frame on receipt and advancing the plant after the answer
//!   ([`op5650_emu::Reply::OnReceipt`], as an OP5650 answers from its own time step), and
//!   again answering after the advance ([`op5650_emu::Reply::AfterStep`], the plant's
//!   compute inside the round trip); beside a bare UDP ping-pong of the same datagram sizes,
//!   paced the same way on the same cores, as the baseline.
//! - **mesh**: the neighbour exchange of the distributed controller, one way from agent A's
//!   cycle to agent B's, through `resync-mesh` (Zenoh peers on loopback TCP) beside a bare UDP
//!   datagram sent and polled the same way (`docs/distributed.md`).
//! - **scale**: the distributed controller in lockstep at 4, 16 and 64 agents ([`scale`]).
//!
//! Results go to `DIR/jitter.json` / `DIR/rtt.json` and PNG histograms (log-scale counts), and
//! `DIR/bench-mesh.json`.
//! This module is a measurement tool: it allocates and prints freely outside the timed loops;
//! inside them it does what the firmware does and nothing more (the probe adds a few clock
//! reads and relaxed stores per frame).
//!
//! One concept a module: `stats` (percentiles, histograms, sample buffers), `machine` (load
//! average and machine facts), `load` (the CPU load generator), `cyclictest` (install, run,
//! parse), `probe` (the RTT probe transport), `sil` (one probed SIL run), `jitter`, `pingpong`
//! (the rtt baseline), `rtt` and `plot` (histogram panels), `meshrow` (the mesh bench's two
//! paths), `meshblock` (one block of it), `mesh`, `scale`, `monitored` (the full cycle with a live
//! monitor scraped, `jitter --vs-monitor`); here, the command-line arguments.

mod cyclictest;
mod jitter;
mod load;
mod machine;
mod mesh;
mod meshblock;
mod meshrow;
mod monitored;
mod pingpong;
mod plot;
mod probe;
mod rtt;
pub mod scale;
mod sil;
mod stats;
pub mod tolerance;

pub use cyclictest::parse_cyclictest_json;
pub use jitter::jitter;
pub use mesh::mesh;
pub use rtt::rtt;
pub use stats::Percentiles;

use std::path::PathBuf;

#[derive(clap::Args, Clone, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub what: BenchWhat,
}

#[derive(clap::Subcommand, Clone, Debug)]
pub enum BenchWhat {
    /// Wake-up latency, compute time and period jitter of the executor (empty cycle and the
    /// full paper cycle against op5650-emu), optionally beside cyclictest
    Jitter(JitterArgs),
    /// Controller ⇄ op5650-emu round trip through the echo slots, beside a bare UDP ping-pong
    Rtt(RttArgs),
    /// The law's tolerance map: delay × loss × jitter through the deterministic actuation link,
    /// heat maps of freq_dev_max and the worst v_od excursion, delay-aware and earlier law
    Tolerance(tolerance::ToleranceArgs),
    /// The distributed controller's neighbour exchange, one way between two agents' cycles:
    /// over Zenoh (resync-mesh) beside bare UDP
    Mesh(MeshArgs),
    /// The distributed controller at 4, 16 and 64 agents (paper, mesh16, mesh64) in lockstep:
    /// wall time per simulated second, CPU per agent step, memory per agent; each run's CSV
    /// checked equal to resync sim's
    Scale(scale::ScaleArgs),
}

#[derive(clap::Args, Clone, Debug)]
pub struct JitterArgs {
    /// Loop period, µs (the full cycle needs a whole multiple of the plant step, 50 µs).
    #[arg(long, default_value_t = 1000)]
    pub period_us: u32,
    /// Length of each measured row, s (empty cycle, full cycle, cyclictest), run in blocks of
    /// --block-s.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true, value_parser = crate::cmd::sim::positive)]
    pub duration: f64,
    /// Length of a block, s: the rows run interleaved, a block of each in turn (the order
    /// rotating from block to block), so a hiccup of a shared or virtual host lands on every
    /// row alike; the host's steal time (`/proc/stat`) is reported per block and row. Each
    /// block of the full cycle is a fresh firmware run.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true, value_parser = crate::cmd::sim::positive)]
    pub block_s: f64,
    /// Keep CPUs busy during the runs (SCHED_OTHER busy loops, started and stopped here).
    /// Default: every CPU but the measured one; see --load-cpus.
    #[arg(long)]
    pub load: bool,
    /// With --load: which CPUs to keep busy (e.g. `0` for the measured core itself).
    #[arg(long, value_delimiter = ',')]
    pub load_cpus: Option<Vec<usize>>,
    /// Also run cyclictest (rt-tests; installed with apt-get when missing) with the same
    /// period, priority, core and number of loops, and print the ratios.
    #[arg(long)]
    pub vs_cyclictest: bool,
    /// The measured core (the emulator of the full cycle runs on another one).
    #[arg(long, default_value_t = 0)]
    pub cpu: usize,
    /// SCHED_FIFO priority (0 = SCHED_OTHER), for resync and cyclictest alike.
    #[arg(long, default_value_t = 80)]
    pub priority: u8,
    /// Spin window before each deadline, µs (default: the executor's own rule).
    #[arg(long)]
    pub spin_us: Option<u32>,
    /// Skip the full paper cycle (empty cycle and cyclictest only).
    #[arg(long, conflicts_with = "vs_monitor")]
    pub no_full: bool,
    /// Also run the full paper cycle with a live monitor (`--monitor`) scraped every 100 ms,
    /// interleaved with the full cycle without one, and print the ratios of wake-up and cycle
    /// p99 (`docs/monitoring.md`).
    #[arg(long)]
    pub vs_monitor: bool,
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
}

#[derive(clap::Args, Clone, Debug)]
pub struct RttArgs {
    /// Round trips measured on each row (each block after a warm-up of 10 %).
    #[arg(long, default_value_t = 10_000)]
    pub count: u64,
    /// Length of a block, s: the three rows (ping-pong, reply on receipt, reply after the
    /// step) run interleaved, a block of each in turn, so a change of load on a shared machine
    /// hits all three alike. Each SIL block is a fresh firmware run whose first tenth (the
    /// start-up) is dropped; much shorter blocks than 2 s leave start-up effects in.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true, value_parser = crate::cmd::sim::positive)]
    pub block_s: f64,
    /// Exchange rate, Hz: every row makes one round trip per period of 1/rate, and the
    /// emulator advances 1/rate of plant time per frame (after its answer, or before it in the
    /// after-step row).
    #[arg(long, default_value_t = 1000.0, allow_negative_numbers = true, value_parser = crate::cmd::sim::positive)]
    pub rate_hz: f64,
    /// The controller's core (the emulator and the ping-pong server run on another one).
    #[arg(long, default_value_t = 0)]
    pub cpu: usize,
    #[arg(long, default_value_t = 80)]
    pub priority: u8,
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
}

#[derive(clap::Args, Clone, Debug)]
pub struct MeshArgs {
    /// Messages a second, A to B (one each period of A's cycle).
    #[arg(long, default_value_t = 1000.0, allow_negative_numbers = true, value_parser = crate::cmd::sim::positive)]
    pub rate_hz: f64,
    /// Measured length of each row (Zenoh, UDP), s, run in blocks of --block-s.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true, value_parser = crate::cmd::sim::positive)]
    pub seconds: f64,
    /// Length of a block, s: the two rows run interleaved, a block of each in turn, so a change
    /// of load on a shared machine hits both alike.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true, value_parser = crate::cmd::sim::positive)]
    pub block_s: f64,
    /// A's core (B, the receiving cycle, runs on another one).
    #[arg(long, default_value_t = 0)]
    pub cpu: usize,
    /// SCHED_FIFO priority of A's cycle (0 = SCHED_OTHER); B's polling cycle, Zenoh's threads
    /// and the senders are SCHED_OTHER.
    #[arg(long, default_value_t = 80)]
    pub priority: u8,
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
}

/// Refuses a CPU index this process cannot run on (a result labelled CPU 7 measured on CPU 0
/// would mislead).
fn check_cpu(option: &str, cpu: usize) -> anyhow::Result<()> {
    let n = std::thread::available_parallelism().map_or(1, |n| n.get());
    anyhow::ensure!(
        cpu < n,
        "{option} {cpu}: this machine has {n} CPUs available to resync (0..={})",
        n - 1
    );
    Ok(())
}

/// `resync bench …`: exits [`crate::exit::INTERRUPTED`] when SIGINT/SIGTERM cut it short
/// (what it measured until then is written).
pub fn run(a: &BenchArgs) -> anyhow::Result<crate::exit::Status> {
    match &a.what {
        BenchWhat::Jitter(j) => {
            check_cpu("--cpu", j.cpu)?;
            for &c in j.load_cpus.iter().flatten() {
                check_cpu("--load-cpus", c)?;
            }
        }
        BenchWhat::Rtt(r) => check_cpu("--cpu", r.cpu)?,
        BenchWhat::Mesh(m) => check_cpu("--cpu", m.cpu)?,
        BenchWhat::Tolerance(_) | BenchWhat::Scale(_) => {}
    }
    controller::rtsys::install_shutdown_signals()?;
    match &a.what {
        BenchWhat::Jitter(j) => jitter(j),
        BenchWhat::Rtt(r) => rtt(r),
        BenchWhat::Mesh(m) => mesh(m),
        BenchWhat::Tolerance(t) => tolerance::run(t),
        BenchWhat::Scale(s) => scale::run(s),
    }?;
    Ok(
        if controller::rtsys::shutdown_flag().load(std::sync::atomic::Ordering::SeqCst) {
            crate::exit::Status::Interrupted
        } else {
            crate::exit::Status::Ok
        },
    )
}
