//! The two rows of `resync bench mesh`, each a path from agent A's RT cycle to agent B's: the
//! real one (A's [`Outbox`] → A's mesh publisher thread → Zenoh over loopback TCP → B's
//! subscriber callback → B's inbox) and the baseline (an [`Outbox`] of its own → a sender
//! thread woken the same way → one UDP datagram on loopback → B's non-blocking socket). Both
//! carry the same 40-byte [`StateMsg`] encoding; A publishes the same way on both.

use controller::neighbour::{exchange, Closed, Exchange, Outbox, StateMsg};
use crossbeam_channel::Receiver;
use resync_mesh::{Mesh, MeshConfig, MeshStats};
use std::net::{TcpListener, UdpSocket};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long to wait for the two meshes to link and match.
const LINK_PATIENCE: Duration = Duration::from_secs(30);

/// Where B's cycle takes A's messages from.
pub(super) enum Source {
    /// B's inbox, filled by B's mesh.
    Inbox(Receiver<StateMsg>),
    /// A non-blocking UDP socket.
    Udp(UdpSocket),
}

impl Source {
    /// One non-blocking look: a message, or `None`. A datagram that does not decode is
    /// skipped (none is sent). O(1), no allocation.
    pub(super) fn poll(&self) -> Option<StateMsg> {
        match self {
            Source::Inbox(rx) => rx.try_recv().ok(),
            Source::Udp(s) => {
                let mut buf = [0u8; 64];
                let n = s.recv(&mut buf).ok()?;
                StateMsg::decode(&buf[..n]).ok()
            }
        }
    }

    /// Throws away whatever is waiting (late messages of the previous block).
    pub(super) fn drain(&self) {
        while self.poll().is_some() {}
    }
}

/// One path: the outbox A's cycle publishes into and the source B's cycle polls.
pub(super) struct Row {
    pub(super) outbox: Outbox,
    pub(super) source: Source,
}

/// The Zenoh row: agents `a` (follower 0) and `b` on two loopback TCP ports, each connecting
/// to the other; `b` subscribes to `a`'s key and checks its sender. Returns once `a`'s
/// publisher matches `b`'s subscriber.
pub(super) struct ZenohRow {
    pub(super) row: Row,
    a: Mesh,
    b: Mesh,
}

impl ZenohRow {
    pub(super) fn open() -> anyhow::Result<ZenohRow> {
        let (ea, eb) = (free_endpoint()?, free_endpoint()?);
        let cfg = |dg: &str, listen: &str, connect: &str, subscribe: &[&str]| MeshConfig {
            scenario: "bench-mesh".into(),
            dg: dg.into(),
            listen: vec![listen.into()],
            connect: vec![connect.into()],
            subscribe: subscribe.iter().map(|&s| s.into()).collect(),
            expect: subscribe.iter().map(|&s| (s.into(), 0)).collect(),
            tls: None,
            readers: vec![],
            others: vec![],
        };
        let xa = exchange();
        let Exchange {
            outbox_rx: b_outbox_rx,
            inbox_tx: b_inbox_tx,
            inbox_rx: b_inbox_rx,
            ..
        } = exchange();
        let a = Mesh::open(&cfg("a", &ea, &eb, &[]), xa.outbox_rx, xa.inbox_tx)?;
        // B publishes nothing: its outbox is gone, so its publisher thread ends at once.
        let b = Mesh::open(&cfg("b", &eb, &ea, &["a"]), b_outbox_rx, b_inbox_tx)?;
        let t0 = Instant::now();
        while !a.matched() {
            anyhow::ensure!(
                t0.elapsed() < LINK_PATIENCE,
                "the two meshes did not link within {LINK_PATIENCE:?} ({ea} ⇄ {eb})"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        Ok(ZenohRow {
            row: Row {
                outbox: xa.outbox,
                source: Source::Inbox(b_inbox_rx),
            },
            a,
            b,
        })
    }

    /// Closes both meshes; their counters (A's, B's).
    pub(super) fn close(self) -> (MeshStats, MeshStats) {
        drop(self.row);
        (self.a.close(), self.b.close())
    }
}

/// The UDP row: two loopback sockets and the sender thread (`bench-udp-tx`), registered with
/// its exchange as a mesh's publisher thread is.
pub(super) struct UdpRow {
    pub(super) row: Row,
    sender: JoinHandle<()>,
}

impl UdpRow {
    pub(super) fn open() -> anyhow::Result<UdpRow> {
        let rx = UdpSocket::bind("127.0.0.1:0")?;
        rx.set_nonblocking(true)?;
        let tx = UdpSocket::bind("127.0.0.1:0")?;
        tx.connect(rx.local_addr()?)?;
        let Exchange {
            outbox, outbox_rx, ..
        } = exchange();
        let sender = std::thread::Builder::new()
            .name("bench-udp-tx".into())
            .spawn(move || {
                outbox_rx.register();
                loop {
                    match outbox_rx.next(Duration::from_millis(100)) {
                        Ok(Some(m)) => {
                            // A refused send is a lost message, counted by the receiver.
                            let _ = tx.send(&m.encode());
                        }
                        Ok(None) => {}
                        Err(Closed) => break,
                    }
                }
            })?;
        Ok(UdpRow {
            row: Row {
                outbox,
                source: Source::Udp(rx),
            },
            sender,
        })
    }

    /// Ends the sender thread (its outbox dropped) and joins it.
    pub(super) fn close(self) {
        drop(self.row);
        let _ = self.sender.join();
    }
}

/// A `tcp/127.0.0.1:<port>` endpoint whose port was free a moment ago.
fn free_endpoint() -> std::io::Result<String> {
    Ok(format!(
        "tcp/{}",
        TcpListener::bind("127.0.0.1:0")?.local_addr()?
    ))
}
