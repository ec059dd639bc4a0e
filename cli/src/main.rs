//! `resync`: the command-line entry point. Each subcommand lives in its own module.
use clap::{Parser, Subcommand};
use resync::exit::{self, Status};
use std::process::ExitCode;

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

// Parsed once at start-up; boxing the larger argument sets would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
enum Command {
    /// Run a scenario against the averaged plant, faster than real time (no sockets)
    Sim(resync::cmd::sim::SimArgs),
    /// The controller against the bundled OP5650 twin over UDP on loopback (the main job)
    Sil(resync::cmd::hil::SilArgs),
    /// The firmware against a real OP5650 (or any peer speaking the configured format)
    Run(resync::cmd::hil::RunArgs),
    /// Print the signal table and ports for the OPAL-RT model's UDP blocks
    OpalMap(resync::cmd::hil::OpalMapArgs),
    /// Decode, encode and listen to resync datagrams
    Frame(resync::cmd::frame::FrameArgs),
    /// Timing benchmarks: wake-up jitter and round trip, beside their baselines
    Bench(resync::bench::BenchArgs),
    /// `resync sil` for a long time (default 1 h): deadline misses, watchdog, RSS, link counters
    Soak(resync::cmd::soak::SoakArgs),
    /// Feed a session record's plant frames through the law offline; compare bit for bit
    Replay(resync::cmd::replay::ReplayArgs),
    /// One DG's controller alone, as one agent of a distributed controller (neighbours over Zenoh)
    Agent(resync::distributed::agent::AgentArgs),
    /// A lab CA and one certificate and key per agent, for the agents' mutual TLS
    Certs(resync::distributed::certs::CertsArgs),
    /// Export the plant: network.json, steady.json, network.dss (OpenDSS), single-line.png
    Plant(resync::cmd::plant::PlantArgs),
}

/// Runs the command and maps how it ended to the exit codes of [`resync::exit`].
fn main() -> ExitCode {
    let cli = Cli::parse();
    // Zenoh reads its runtime sizes once, from the environment: set them while this process
    // still has one thread (only the command that opens Zenoh sessions needs them).
    // An agent's must be one worker: Zenoh 1.10.2's TLS link reads and writes one rustls
    // connection from its rx and tx tasks at once, a data race on two threads
    // (`docs/distributed.md`, "Security").
    if let Command::Agent(_)
    | Command::Bench(resync::bench::BenchArgs {
        what: resync::bench::BenchWhat::Mesh(_),
    }) = &cli.command
    {
        resync_mesh::runtime::limit_threads();
    }
    let ok = |r: anyhow::Result<()>| r.map(|()| Status::Ok);
    let result = match cli.command {
        Command::Sim(a) => resync::cmd::sim::run(&a),
        Command::Sil(a) => resync::cmd::hil::sil(&a),
        Command::Run(a) => resync::cmd::hil::run(&a),
        Command::OpalMap(a) => ok(resync::cmd::hil::opal_map(&a)),
        Command::Frame(a) => ok(resync::cmd::frame::run(&a)),
        Command::Bench(a) => resync::bench::run(&a),
        Command::Soak(a) => resync::cmd::soak::run(&a),
        Command::Replay(a) => resync::cmd::replay::run(&a),
        Command::Plant(a) => resync::cmd::plant::run(&a),
        Command::Agent(a) => resync::distributed::agent::run(&a),
        Command::Certs(a) => resync::distributed::certs::run(&a),
    };
    match result {
        Ok(status) => status.into(),
        Err(e) if exit::is_broken_pipe(&e) => ExitCode::from(exit::BROKEN_PIPE),
        Err(e) => {
            eprintln!("Error: {e:#}");
            ExitCode::from(exit::ERROR)
        }
    }
}
