//! The hand-off between an agent's real-time cycle and its middleware thread (Zenoh, in the
//! `mesh` crate): two bounded crossbeam channels of [`StateMsg`], one each way.
//!
//! The RT side only ever calls `try_send` and `try_recv`, and never parks on a channel, so its
//! path is a few atomics on an array slot (the same reasoning as `crate::telemetry`). To wake
//! the middleware's publisher without it polling, [`Outbox::publish`] unparks the thread that
//! registered itself ([`OutboxRx::register`]): an atomic swap, and a futex wake only when that
//! thread is parked — no lock. A full channel drops the message and counts it: the neighbours
//! then see the next period's, one period older; the cycle is never held up by the middleware.

use super::StateMsg;
use crossbeam_channel::{Receiver, Sender, TryRecvError, TrySendError};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::thread::Thread;
use std::time::Duration;

/// Messages each channel holds: at 1 kHz, 64 ms of publications or of a neighbourhood's
/// messages.
pub const EXCHANGE_CAPACITY: usize = 64;

/// The RT side's outgoing end: the agent's own state, every period.
#[derive(Debug)]
pub struct Outbox {
    tx: Sender<StateMsg>,
    publisher: Arc<OnceLock<Thread>>,
    dropped: Arc<AtomicU64>,
}

/// The middleware's end of the outbox.
#[derive(Debug)]
pub struct OutboxRx {
    rx: Receiver<StateMsg>,
    publisher: Arc<OnceLock<Thread>>,
}

/// The middleware's end of the inbox: neighbours' messages as received.
#[derive(Debug, Clone)]
pub struct InboxTx {
    tx: Sender<StateMsg>,
    /// The same channel's receiving end, to make room: a full inbox loses its oldest message,
    /// never the one arriving (the RT side wants each neighbour's newest; a lockstep agent
    /// waits for it, and a neighbour that has ended sends it no more).
    oldest: Receiver<StateMsg>,
    dropped: Arc<AtomicU64>,
}

/// Both ends of both channels of one agent, allocated once.
#[derive(Debug)]
pub struct Exchange {
    /// RT: own state out.
    pub outbox: Outbox,
    /// Middleware: own state to publish.
    pub outbox_rx: OutboxRx,
    /// Middleware: neighbours' messages in.
    pub inbox_tx: InboxTx,
    /// RT: neighbours' messages to take (given to [`super::Neighbours::new`]).
    pub inbox_rx: Receiver<StateMsg>,
}

/// The channels of one agent, of [`EXCHANGE_CAPACITY`] each. Allocates; call at start-up.
pub fn exchange() -> Exchange {
    let (tx, rx) = crossbeam_channel::bounded(EXCHANGE_CAPACITY);
    let (in_tx, in_rx) = crossbeam_channel::bounded(EXCHANGE_CAPACITY);
    let publisher = Arc::new(OnceLock::new());
    Exchange {
        outbox: Outbox {
            tx,
            publisher: publisher.clone(),
            dropped: Arc::new(AtomicU64::new(0)),
        },
        outbox_rx: OutboxRx { rx, publisher },
        inbox_tx: InboxTx {
            tx: in_tx,
            oldest: in_rx.clone(),
            dropped: Arc::new(AtomicU64::new(0)),
        },
        inbox_rx: in_rx,
    }
}

impl Outbox {
    /// Hands `m` to the middleware and wakes its publisher. Never blocks: a full channel
    /// drops `m` and counts it. O(1), no allocation, no lock.
    pub fn publish(&self, m: StateMsg) {
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = self.tx.try_send(m) {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
        if let Some(t) = self.publisher.get() {
            t.unpark();
        }
    }

    /// Messages dropped because the middleware fell behind.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

impl OutboxRx {
    /// Makes the calling thread the one [`Outbox::publish`] wakes (once; later calls are
    /// ignored).
    pub fn register(&self) {
        let _ = self.publisher.set(std::thread::current());
    }

    /// The next message to publish, waiting at most `timeout` (parked) for one; `Err` once
    /// the RT side has dropped its [`Outbox`] and nothing is left. Call from the registered
    /// thread.
    pub fn next(&self, timeout: Duration) -> Result<Option<StateMsg>, Closed> {
        match self.rx.try_recv() {
            Ok(m) => return Ok(Some(m)),
            Err(TryRecvError::Disconnected) => return Err(Closed),
            Err(TryRecvError::Empty) => {}
        }
        std::thread::park_timeout(timeout);
        match self.rx.try_recv() {
            Ok(m) => Ok(Some(m)),
            Err(TryRecvError::Disconnected) => Err(Closed),
            Err(TryRecvError::Empty) => Ok(None),
        }
    }
}

/// The RT side of an exchange has gone.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Closed;

impl InboxTx {
    /// Hands a neighbour's message to the RT side. A full channel loses its oldest message
    /// (counted) to make room for `m`: under load the inbox fills with a lockstep neighbour's
    /// repeated states, and dropping the arriving one instead lost the last message of a
    /// neighbour that then ended, leaving the agent waiting for it for ever. O(1).
    pub fn deliver(&self, mut m: StateMsg) {
        for _ in 0..2 {
            match self.tx.try_send(m) {
                Ok(()) => return,
                Err(TrySendError::Disconnected(_)) => break,
                Err(TrySendError::Full(back)) => {
                    m = back;
                    if self.oldest.try_recv().is_ok() {
                        self.dropped.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        }
        self.dropped.fetch_add(1, Ordering::Relaxed);
    }

    /// Messages dropped (the oldest, or one that found no room) because the RT side did not
    /// take them in time.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}
