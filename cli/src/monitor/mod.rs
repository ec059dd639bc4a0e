//! `--monitor ADDR` (`resync sil`, `run`, `soak`, `agent`): watch a run live over HTTP —
//! Prometheus `/metrics`, `/api/summary` and a live page — off the real-time path
//! (`docs/monitoring.md`).
//!
//! The data path: the RT thread's telemetry channel (unchanged, plus one `Telemetry::Live`
//! record every `controller::live::LIVE_BATCH` cycles in a monitored run) → the recorder
//! (`cmd::hil::RunSink`), which writes the run's files and then offers a copy to the monitor's
//! bounded queue ([`MonitorFeed`]: full → dropped and counted) → the monitor thread, which
//! updates the [`state::State`] → the HTTP server (axum on a tokio runtime of its own thread),
//! which renders from it. Nothing on that path waits for a browser or a scraper.

mod feed;
mod metrics;
mod server;
mod state;

pub use feed::{FeedCounters, MonitorFeed};
pub use metrics::CONTENT_TYPE;
pub use state::{RunInfo, MAX_POINTS};

use anyhow::Context;
use std::net::{Ipv4Addr, SocketAddr};
use std::sync::{Arc, Mutex};

/// Items the monitor's queue holds: at 1 kHz a point every 10 ms and ~16 counter records a
/// second, so about a minute of a stalled monitor thread before anything is dropped.
pub const QUEUE: usize = 4096;

/// The monitor's options, shared by the commands that run the firmware.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct MonitorArgs {
    /// Serve the run live over HTTP on ADDR: `/metrics` (Prometheus), `/api/summary`, `/` (a
    /// live page). A port alone (`9100`) is 127.0.0.1:9100; an address (`0.0.0.0:9100`,
    /// `[::1]:9100`) is used as given; port 0 takes a free one (printed on stderr). An address
    /// in use is refused before the run (exit code 1). `docs/monitoring.md`.
    #[arg(long, value_name = "ADDR", value_parser = parse_addr)]
    pub monitor: Option<SocketAddr>,
    /// With --monitor: once the run has ended, keep serving its final figures
    /// (`resync_run_finished` 1, summary.json at `/api/summary`) until SIGINT or SIGTERM, then
    /// exit with the run's own code.
    #[arg(long, requires = "monitor")]
    pub monitor_hold: bool,
}

/// `--monitor`'s value: a port (on 127.0.0.1) or a socket address.
pub fn parse_addr(v: &str) -> Result<SocketAddr, String> {
    if let Ok(port) = v.parse::<u16>() {
        return Ok(SocketAddr::from((Ipv4Addr::LOCALHOST, port)));
    }
    v.parse::<SocketAddr>().map_err(|_| {
        format!("`{v}` is neither a port (9100) nor an address (127.0.0.1:9100, [::1]:9100)")
    })
}

/// A running monitor: its threads, its state and the queue's sending side.
pub struct Monitor {
    addr: SocketAddr,
    state: Arc<Mutex<state::State>>,
    tx: crossbeam_channel::Sender<feed::Item>,
    counters: Arc<FeedCounters>,
    info: RunInfo,
    consumer: Option<std::thread::JoinHandle<()>>,
    server: Option<std::thread::JoinHandle<std::io::Result<()>>>,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
}

impl Monitor {
    /// Starts the monitor of `args` for the run `info`, if `--monitor` was given: binds the
    /// address (refused with the reason when in use), starts the monitor thread and the HTTP
    /// server, and prints the address on stderr.
    pub fn start(args: &MonitorArgs, info: RunInfo) -> anyhow::Result<Option<Monitor>> {
        args.monitor
            .map(|addr| Monitor::start_on(addr, info, QUEUE))
            .transpose()
    }

    /// [`Monitor::start`] on `addr` with a queue of `queue` items.
    pub fn start_on(addr: SocketAddr, info: RunInfo, queue: usize) -> anyhow::Result<Monitor> {
        let listener = std::net::TcpListener::bind(addr)
            .with_context(|| format!("--monitor {addr}: cannot listen there"))?;
        listener.set_nonblocking(true)?;
        let addr = listener.local_addr()?;
        let counters = Arc::new(FeedCounters::new(addr, queue));
        let state = Arc::new(Mutex::new(state::State::new(
            info.clone(),
            counters.clone(),
        )));
        let (tx, rx) = crossbeam_channel::bounded::<feed::Item>(queue.max(1));
        let (events, _) = tokio::sync::broadcast::channel(1024);
        let app = server::App {
            state: state.clone(),
            events: events.clone(),
        };
        let consumer = std::thread::Builder::new()
            .name("resync-monitor".into())
            .spawn(move || consume(rx, &app))?;
        let (stop, stop_rx) = tokio::sync::oneshot::channel();
        let app = server::App {
            state: state.clone(),
            events,
        };
        let server = std::thread::Builder::new()
            .name("resync-http".into())
            .spawn(move || {
                tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()?
                    .block_on(server::serve(listener, app, stop_rx))
            })?;
        eprintln!("monitor: http://{addr}/ (/metrics, /api/summary)");
        Ok(Monitor {
            addr,
            state,
            tx,
            counters,
            info,
            consumer: Some(consumer),
            server: Some(server),
            stop: Some(stop),
        })
    }

    /// The address served (port 0 resolved).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// A feed for the run's recorder.
    pub fn feed(&self) -> MonitorFeed {
        MonitorFeed::new(self.tx.clone(), self.counters.clone(), &self.info)
    }

    /// The run has ended with `summary`: once the monitor thread has taken everything
    /// queued before, the final figures are served (`resync_run_finished` 1) and the page's
    /// stream ends.
    pub fn finish(&self, summary: &crate::report::Summary) -> anyhow::Result<()> {
        let (ack, done) = crossbeam_channel::bounded(1);
        self.tx
            .send(feed::Item::Finish(
                Box::new(serde_json::to_value(summary)?),
                ack,
            ))
            .map_err(|_| anyhow::anyhow!("the monitor thread has stopped"))?;
        done.recv()
            .map_err(|_| anyhow::anyhow!("the monitor thread has stopped"))
    }

    /// Blocks the monitor thread until the guard is dropped (its queue then fills and the
    /// feed drops): what a monitor that cannot keep up does, on purpose, for the tests.
    pub fn stall(&self) -> std::sync::MutexGuard<'_, impl Sized> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// After [`Monitor::finish`], with `--monitor-hold`: serves until SIGINT/SIGTERM (the
    /// flag of `controller::rtsys::install_shutdown_signals`, polled every 50 ms).
    pub fn hold(&self) {
        eprintln!(
            "monitor: the run has ended; serving its final figures on http://{}/ until \
             SIGINT/SIGTERM",
            self.addr
        );
        let flag = controller::rtsys::shutdown_flag();
        while !flag.load(std::sync::atomic::Ordering::SeqCst) {
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
    }
}

impl Drop for Monitor {
    /// Stops the server (dropping its connections) and the monitor thread.
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(s) = self.server.take() {
            match s.join() {
                Ok(Err(e)) => eprintln!("monitor: the HTTP server failed: {e}"),
                Err(_) => eprintln!("monitor: the HTTP server panicked"),
                Ok(Ok(())) => {}
            }
        }
        // The consumer ends when every sender is gone: ours here, the feeds with their runs.
        let (dead, _) = crossbeam_channel::bounded(0);
        drop(std::mem::replace(&mut self.tx, dead));
        if let Some(c) = self.consumer.take() {
            let _ = c.join();
        }
    }
}

/// The monitor thread: applies every item to the state and broadcasts the page's events
/// under the same lock (see `server::events`).
fn consume(rx: crossbeam_channel::Receiver<feed::Item>, app: &server::App) {
    for item in rx {
        let mut st = app.state.lock().unwrap_or_else(|e| e.into_inner());
        let events = match item {
            feed::Item::Finish(summary, ack) => {
                let ev = st.finish(*summary);
                let _ = ack.send(());
                ev
            }
            other => st.apply(other),
        };
        for e in events {
            // No page connected is no error.
            let _ = app.events.send(e);
        }
    }
}

/// Starts the monitor of a command's `args` for the run of `s` over DGs
/// `first_dg..first_dg + n`, if asked (`None` otherwise).
pub fn start_for(
    args: &MonitorArgs,
    s: &crate::scenario::Scenario,
    first_dg: usize,
    n: usize,
) -> anyhow::Result<Option<Monitor>> {
    Monitor::start(args, RunInfo::of(s, first_dg, n))
}

/// After a command's run: the final figures to the monitor, and with `--monitor-hold`, serve
/// them until SIGINT/SIGTERM. A run that was itself interrupted does not hold.
pub fn end(
    monitor: Option<Monitor>,
    args: &MonitorArgs,
    summary: &crate::report::Summary,
) -> anyhow::Result<()> {
    if let Some(m) = monitor {
        m.finish(summary)?;
        if args.monitor_hold && !summary.interrupted {
            m.hold();
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests;
