//! `resync`: the command-line entry point. Each subcommand lives in its own module.
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "resync", version, about = "Resilient secondary control firmware for inverter-based AC microgrids")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario against the averaged plant, faster than real time (no sockets)
    Sim(controller::sim_cmd::SimArgs),
    /// Decode, encode and listen to resync datagrams
    Frame(controller::frame_cmd::FrameArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Sim(a) => controller::sim_cmd::run(&a),
        Command::Frame(a) => controller::frame_cmd::run(&a),
    }
}
