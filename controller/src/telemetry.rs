//! Telemetry out of the real-time thread: a bounded crossbeam channel of `Copy` records,
//! [`TelemetryTx::send`] with `try_send` (full → dropped and counted, never blocking), and a
//! logger thread that hands every record to a sink (CSV rows, `session.rec` datagrams, …).
//!
//! The logger never parks *on the channel*: it drains with `try_recv` and sleeps
//! [`Logger::spawn`]'s `idle` between drains. A receiver parked in `recv` would make every
//! `try_send` take crossbeam's internal waker mutex and issue a futex wake-up from the RT thread;
//! with a polling receiver the sender's path is a few atomics on the array slot. The channel
//! capacity must hold `idle` worth of records (e.g. 3 per cycle × 1 kHz × 10 ms = 30; the default
//! [`DEFAULT_CAPACITY`] leaves room for a slow disk).
//!
//! Shutdown: drop every [`TelemetryTx`], then [`Logger::join`] — the logger drains what is left,
//! returns the sink (so the caller flushes and closes its files) and the record count.
use crate::law::AgentOutput;
use crossbeam_channel::{Receiver, Sender, TryRecvError, TrySendError};
use hil_bridge::signals::{DgMeasurement, MAX_DG};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Records the channel holds.
pub const DEFAULT_CAPACITY: usize = 8192;

/// One DG at one law step: what the plant reported and what the law produced.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DgSample {
    /// The DG's measurement slots of the plant frame the law stepped on.
    pub plant: DgMeasurement,
    /// The law's output for this DG (eqs 9/11 or 20–21).
    pub law: AgentOutput,
}

/// One law step of the firmware, for the logger: `Copy`, fixed size (the telemetry channel
/// carries it by value), [`MAX_DG`] DGs at most. What a run reports from it is the caller's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepRow {
    /// The law's time, s.
    pub t: f64,
    /// DGs in use in `dg`.
    pub n: usize,
    /// Per DG, the first `n` in use.
    pub dg: [DgSample; MAX_DG],
}

impl StepRow {
    /// An empty row for `n` DGs at time `t`. O(MAX_DG).
    pub fn new(t: f64, n: usize) -> Self {
        StepRow {
            t,
            n,
            dg: [DgSample::default(); MAX_DG],
        }
    }
}

/// The RT side of the channel. Clones share the drop counter.
#[derive(Debug)]
pub struct TelemetryTx<T> {
    tx: Sender<T>,
    dropped: Arc<AtomicU64>,
}

impl<T> Clone for TelemetryTx<T> {
    fn clone(&self) -> Self {
        TelemetryTx {
            tx: self.tx.clone(),
            dropped: self.dropped.clone(),
        }
    }
}

/// The logger side of the channel.
#[derive(Debug)]
pub struct TelemetryRx<T> {
    rx: Receiver<T>,
    dropped: Arc<AtomicU64>,
}

/// A bounded channel of `capacity` records (allocated here, once).
pub fn channel<T: Copy + Send>(capacity: usize) -> (TelemetryTx<T>, TelemetryRx<T>) {
    let (tx, rx) = crossbeam_channel::bounded(capacity.max(1));
    let dropped = Arc::new(AtomicU64::new(0));
    (
        TelemetryTx {
            tx,
            dropped: dropped.clone(),
        },
        TelemetryRx { rx, dropped },
    )
}

impl<T: Copy + Send> TelemetryTx<T> {
    /// Hands `item` to the logger, or drops and counts it if the channel is full (or the logger
    /// is gone). Returns whether it was queued. O(1), no allocation, never blocks; no lock while
    /// the logger polls (see the module doc).
    #[inline]
    pub fn send(&self, item: T) -> bool {
        match self.tx.try_send(item) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Hands `item` to the logger, waiting while the channel is full; for runs that are not
    /// real-time (lockstep SIL, replay), where losing a record would break the comparison with
    /// `resync sim`. Returns false (and counts a drop) only if the logger is gone.
    pub fn send_wait(&self, item: T) -> bool {
        if self.tx.send(item).is_ok() {
            return true;
        }
        self.dropped.fetch_add(1, Ordering::Relaxed);
        false
    }

    /// Records dropped so far (all clones).
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// A handle that reads the drop counter after the senders are gone.
    pub fn drop_counter(&self) -> DropCounter {
        DropCounter(self.dropped.clone())
    }
}

/// Shared view of the drop counter, for the summary.
#[derive(Debug, Clone)]
pub struct DropCounter(Arc<AtomicU64>);

impl DropCounter {
    /// Records dropped so far.
    pub fn get(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
}

impl<T> TelemetryRx<T> {
    /// A handle that reads the senders' drop counter.
    pub fn drop_counter(&self) -> DropCounter {
        DropCounter(self.dropped.clone())
    }
}

/// Where the logger puts records. Any `FnMut(T)` is a sink; a struct implementing it can be
/// recovered from [`Logger::join`] to flush its files.
pub trait Sink<T> {
    /// Takes one record (on the logger thread, never the RT one).
    fn put(&mut self, item: T);
}

impl<T, F: FnMut(T)> Sink<T> for F {
    fn put(&mut self, item: T) {
        self(item)
    }
}

/// What [`Logger::join`] hands back.
#[derive(Debug)]
pub struct LoggerEnd<S> {
    /// The sink, for the caller to flush and close.
    pub sink: S,
    /// Records handed to the sink.
    pub received: u64,
    /// Records dropped on the RT side because the channel was full.
    pub dropped: u64,
}

/// The logger thread.
pub struct Logger<S> {
    handle: std::thread::JoinHandle<(S, u64)>,
    dropped: DropCounter,
}

impl<S: Send + 'static> Logger<S> {
    /// Spawns a thread named `name` that feeds every record to `sink` until all senders are
    /// dropped and the channel is empty, sleeping `idle` whenever the channel is empty.
    pub fn spawn<T>(
        name: &str,
        rx: TelemetryRx<T>,
        idle: Duration,
        mut sink: S,
    ) -> std::io::Result<Logger<S>>
    where
        T: Copy + Send + 'static,
        S: Sink<T>,
    {
        let dropped = rx.drop_counter();
        let handle = std::thread::Builder::new()
            .name(name.to_owned())
            .spawn(move || {
                let mut received = 0u64;
                loop {
                    match rx.rx.try_recv() {
                        Ok(item) => {
                            sink.put(item);
                            received += 1;
                        }
                        Err(TryRecvError::Empty) => std::thread::sleep(idle),
                        Err(TryRecvError::Disconnected) => break,
                    }
                }
                (sink, received)
            })?;
        Ok(Logger { handle, dropped })
    }

    /// Waits for the logger to drain and stop (drop the senders first), and returns the sink.
    /// A panic in the sink is passed on as `Err`.
    pub fn join(self) -> std::thread::Result<LoggerEnd<S>> {
        let (sink, received) = self.handle.join()?;
        Ok(LoggerEnd {
            sink,
            received,
            dropped: self.dropped.get(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_channel_drops_and_counts() {
        let (tx, rx) = channel::<u32>(4);
        for i in 0..10 {
            tx.send(i);
        }
        assert_eq!(tx.dropped(), 6);
        let mut got = Vec::new();
        let logger = Logger::spawn("t-log", rx, Duration::from_millis(1), move |x: u32| {
            got.push(x)
        })
        .unwrap();
        drop(tx);
        let end = logger.join().unwrap();
        assert_eq!(end.received, 4);
        assert_eq!(end.dropped, 6);
    }

    #[derive(Default)]
    struct Collect(Vec<u64>);
    impl Sink<u64> for Collect {
        fn put(&mut self, x: u64) {
            self.0.push(x);
        }
    }

    #[test]
    fn logger_drains_everything_in_order_then_returns_the_sink() {
        let (tx, rx) = channel::<u64>(16);
        let logger =
            Logger::spawn("t-log", rx, Duration::from_micros(200), Collect::default()).unwrap();
        let mut queued = Vec::new();
        for i in 0..5_000u64 {
            if tx.send(i) {
                queued.push(i);
            }
        }
        let dropped = tx.dropped();
        drop(tx);
        let end = logger.join().unwrap();
        assert_eq!(end.sink.0, queued);
        assert_eq!(end.received + dropped, 5_000);
        assert_eq!(end.dropped, dropped);
    }
}
