//! One agent's mesh: its Zenoh session, the publisher thread that puts the RT side's
//! messages on the agent's key, and the subscribers that hand the neighbours' messages to the
//! RT side's inbox.
//!
//! The path of one message, RT cycle of agent A to RT cycle of agent B:
//! `Outbox::publish` (A's RT thread: a channel slot and an unpark) → A's publisher thread
//! wakes, encodes 40 bytes, `put`s them (express: sent at once, not held for a batch) →
//! Zenoh's tx task writes them to the TCP link → B's Zenoh rx task reads them and runs B's
//! subscriber callback, which decodes, checks and `InboxTx::deliver`s (a channel slot) → B's
//! RT cycle `try_recv`s it. Neither RT thread ever calls Zenoh.
//!
//! Congestion control is `Drop`, not `Block`: a put that finds a link's queue full waits at
//! most 100 µs (`session`'s `WAIT_BEFORE_DROP_US`) and the message is then dropped for that
//! link, rather than blocking until the link drains. A neighbour's state is only of use
//! fresh: the next period brings a newer one, and a publisher held up by one stalled link
//! would only fall behind on all of them (the outbox channel would then drop at the RT side).
//! `express`: the message is written out at once, not held back for a batch. Priority is
//! `RealTime`, Zenoh's highest data priority, so the state never queues behind other traffic
//! of the session.

use crate::config::MeshConfig;
use crate::error::MeshError;
use crate::keys::state_key;
use crate::session::zenoh_config;
use crate::stats::{KeyCounters, MeshStats, PubCounters, Verdict};
use controller::neighbour::{Closed, InboxTx, OutboxRx, StateMsg};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;
use zenoh::{Session, Wait};

/// How long the publisher thread parks at most when nothing comes, to look at its stop flag
/// (closing unparks it at once; this only bounds a missed wake-up).
const IDLE_WAKE: Duration = Duration::from_millis(100);

/// One agent's Zenoh session, publisher thread and subscribers. Open with [`Mesh::open`],
/// end with [`Mesh::close`] (dropping it closes it too, without the summary).
pub struct Mesh {
    session: Session,
    publisher: Arc<Publisher<'static>>,
    subscribers: Vec<Subscriber<()>>,
    thread: Option<JoinHandle<()>>,
    stop: Arc<AtomicBool>,
    published: Arc<PubCounters>,
    keys: Vec<(String, Arc<KeyCounters>)>,
    inbox: InboxTx,
    tls: bool,
    /// (certificate name, key) pairs the access control allows something on.
    allowed: Vec<(String, String)>,
}

impl std::fmt::Debug for Mesh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mesh")
            .field("key", &self.publisher.key_expr().as_str())
            .field("subscribed", &self.keys.len())
            .finish_non_exhaustive()
    }
}

impl Mesh {
    /// Opens `cfg`'s session (a peer on `cfg.listen`, connecting to `cfg.connect`, no
    /// scouting, with `cfg.tls` mutual TLS and access control: see `session`, `security`;
    /// the process's counting `tracing` subscriber is installed first, `observe`), declares the publisher on `resync/<scenario>/<dg>/state`
    /// and a subscriber on each of `cfg.subscribe`'s keys, and starts the publisher thread
    /// (`mesh-pub`), which registers itself with `outbox_rx`. Returns once the listeners are
    /// bound; neighbours not reachable yet are connected to in the background. Allocates and
    /// spawns: call at start-up, not from the RT thread.
    pub fn open(
        cfg: &MeshConfig,
        outbox_rx: OutboxRx,
        inbox_tx: InboxTx,
    ) -> Result<Mesh, MeshError> {
        cfg.validate()?;
        let own = state_key(&cfg.scenario, &cfg.dg)?;
        let subscribed = cfg
            .subscribe
            .iter()
            .map(|dg| Ok((dg.as_str(), state_key(&cfg.scenario, dg)?)))
            .collect::<Result<Vec<_>, MeshError>>()?;
        crate::observe::install();
        let session = zenoh::open(zenoh_config(cfg)?)
            .wait()
            .map_err(MeshError::Zenoh)?;
        let publisher = session
            .declare_publisher(own)
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::RealTime)
            .express(true)
            .wait()
            .map_err(MeshError::Zenoh)?;
        let mut subscribers = Vec::with_capacity(subscribed.len());
        let mut keys = Vec::with_capacity(subscribed.len());
        for (dg, key) in subscribed {
            let counters = Arc::new(KeyCounters::default());
            keys.push((key.as_str().to_owned(), counters.clone()));
            let expect = cfg.expected_from(dg);
            let inbox = inbox_tx.clone();
            let sub = session
                .declare_subscriber(key)
                .callback(move |s: Sample| receive(&s, expect, &counters, &inbox))
                .wait()
                .map_err(MeshError::Zenoh)?;
            subscribers.push(sub);
        }
        let publisher = Arc::new(publisher);
        let stop = Arc::new(AtomicBool::new(false));
        let published = Arc::new(PubCounters::default());
        let thread = {
            let (publisher, stop, published) = (publisher.clone(), stop.clone(), published.clone());
            std::thread::Builder::new()
                .name("mesh-pub".into())
                .spawn(move || publish_loop(&outbox_rx, &publisher, &stop, &published))
                .map_err(MeshError::Thread)?
        };
        Ok(Mesh {
            session,
            publisher,
            subscribers,
            thread: Some(thread),
            stop,
            published,
            keys,
            inbox: inbox_tx,
            tls: cfg.tls.is_some(),
            allowed: cfg
                .subscribe
                .iter()
                .map(|j| Ok((j.clone(), state_key(&cfg.scenario, j)?.as_str().to_owned())))
                .chain(cfg.readers.iter().map(|r| {
                    Ok((
                        r.clone(),
                        state_key(&cfg.scenario, &cfg.dg)?.as_str().to_owned(),
                    ))
                }))
                .collect::<Result<_, MeshError>>()?,
        })
    }

    /// Whether some subscriber (a neighbour's, over a link that is up) matches this agent's
    /// key now: the neighbours have connected and declared their interest. Answered from the
    /// session's routing tables (no round trip), under Zenoh's locks: not for the RT thread.
    pub fn matched(&self) -> bool {
        self.publisher
            .matching_status()
            .wait()
            .is_ok_and(|s| s.matching())
    }

    /// Peers this session has a link with now.
    pub fn peers(&self) -> usize {
        self.session.info().peers_zid().wait().count()
    }

    /// The counters so far. O(subscribed keys), allocates.
    pub fn stats(&self) -> MeshStats {
        let r = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
        MeshStats {
            key: self.publisher.key_expr().as_str().to_owned(),
            tls: self.tls,
            published: r(&self.published.published),
            put_errors: r(&self.published.put_errors),
            inbox_dropped: self.inbox.dropped(),
            received: self
                .keys
                .iter()
                .map(|(k, c)| (k.clone(), c.snapshot()))
                .collect(),
            // A denial on a key the certificate is given something on is a decision for a
            // message kind it never sent (`observe`): not a refusal.
            refused: crate::observe::refusals_where(|text| {
                let (cn, key) = crate::observe::denial_cn_and_key(text);
                !self
                    .allowed
                    .iter()
                    .any(|(c, k)| Some(c.as_str()) == cn && Some(k.as_str()) == key)
            }),
        }
    }

    /// Stops and joins the publisher thread, undeclares the subscribers and closes the
    /// session (its links to the neighbours), and returns the final counters.
    pub fn close(mut self) -> MeshStats {
        self.shut_down();
        self.stats()
    }

    /// The work of [`Mesh::close`]; a second call does nothing.
    fn shut_down(&mut self) {
        let Some(t) = self.thread.take() else {
            return;
        };
        self.stop.store(true, Ordering::Release);
        t.thread().unpark();
        // A panic of the publisher thread has been printed already; the session still closes.
        let _ = t.join();
        for s in self.subscribers.drain(..) {
            let _ = s.undeclare().wait();
        }
        // Closing ends the links and leaves what is still declared (the publisher) inert.
        let _ = self.session.close().wait();
    }
}

impl Drop for Mesh {
    fn drop(&mut self) {
        self.shut_down();
    }
}

/// The publisher thread: registers with the outbox, then puts each message the RT side
/// publishes until the mesh closes or the RT side drops its outbox — and then what is still in
/// the outbox: the agent's last states (a lockstep neighbour waits for them; the session's
/// close flushes what was put). Ends once the outbox is empty.
fn publish_loop(
    outbox: &OutboxRx,
    publisher: &Publisher<'static>,
    stop: &AtomicBool,
    counters: &PubCounters,
) {
    outbox.register();
    let put = |m: StateMsg| {
        let c = match publisher.put(m.encode()).wait() {
            Ok(()) => &counters.published,
            Err(_) => &counters.put_errors,
        };
        c.fetch_add(1, Ordering::Relaxed);
    };
    while !stop.load(Ordering::Acquire) {
        match outbox.next(IDLE_WAKE) {
            Ok(Some(m)) => put(m),
            Ok(None) => {}
            Err(Closed) => return,
        }
    }
    // What the RT side published before the stop goes out too: a lockstep agent's last
    // state, published as its last frame came, is what its neighbours wait for to take their
    // own last step, and it cannot publish it again once it has ended (under load this
    // thread often had not run yet when the run ended, and the run's others waited for ever).
    while let Ok(Some(m)) = outbox.next(Duration::ZERO) {
        put(m);
    }
}

/// A subscriber callback, on Zenoh's receive thread: decodes `s`, checks its sender against
/// `expect`, counts it, and hands it to the RT side. O(1), no allocation for a payload that
/// arrived in one piece (a 40-byte message always does).
fn receive(s: &Sample, expect: Option<u16>, counters: &KeyCounters, inbox: &InboxTx) {
    let verdict = match StateMsg::decode(&s.payload().to_bytes()) {
        Err(e) => Verdict::Undecodable(e),
        Ok(m) if expect.is_some_and(|i| i != m.from) => Verdict::WrongSender,
        Ok(m) => {
            inbox.deliver(m);
            Verdict::Delivered
        }
    };
    counters.count(verdict);
}
