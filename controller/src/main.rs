//! `resync`: the command-line entry point. Each subcommand lives in its own module.
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "resync",
    version,
    about = "Resilient secondary control firmware for inverter-based AC microgrids"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario against the averaged plant, faster than real time (no sockets)
    Sim(controller::sim_cmd::SimArgs),
    /// The controller against the bundled OP5650 twin over UDP on loopback (the main job)
    Sil(controller::hil_cmd::SilArgs),
    /// The firmware against a real OP5650 (or any peer speaking the configured format)
    Run(controller::hil_cmd::RunArgs),
    /// Print the signal table and ports for the OPAL-RT model's UDP blocks
    OpalMap(controller::hil_cmd::OpalMapArgs),
    /// Decode, encode and listen to resync datagrams
    Frame(controller::frame_cmd::FrameArgs),
    /// Timing benchmarks: wake-up jitter and round trip, beside their baselines
    Bench(controller::bench_cmd::BenchArgs),
    /// `resync sil` for a long time (default 1 h): deadline misses, watchdog, RSS, link counters
    Soak(controller::soak_cmd::SoakArgs),
    /// Feed a session record's plant frames through the law offline; compare bit for bit
    Replay(controller::replay::ReplayArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Sim(a) => controller::sim_cmd::run(&a),
        Command::Sil(a) => controller::hil_cmd::sil(&a),
        Command::Run(a) => controller::hil_cmd::run(&a),
        Command::OpalMap(a) => controller::hil_cmd::opal_map(&a),
        Command::Frame(a) => controller::frame_cmd::run(&a),
        Command::Bench(a) => controller::bench_cmd::run(&a),
        Command::Soak(a) => controller::soak_cmd::run(&a),
        Command::Replay(a) => controller::replay::run(&a),
    }
}
