//! The baseline of `resync bench rtt`: a bare UDP ping-pong on loopback with the SIL run's
//! datagram sizes, paced the same way (one exchange per period) on the same cores.

use super::stats::new_hist;
use controller::executor::{self, CycleControl, Executor, ExecutorConfig};
use controller::rtsys::{self, RtReport, RtRequest};
use controller::time::{MonotonicClock, Tick};
use hdrhistogram::Histogram;
use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// The paced ping-pong baseline. See [`ping_pong`].
pub(super) struct PingPong {
    pub(super) count: u64,
    pub(super) warm: u64,
    pub(super) req_len: usize,
    pub(super) resp_len: usize,
    pub(super) server_cpu: usize,
    /// The client's executor: the SIL run's, so the same period, spin, core, priority and
    /// mlockall.
    pub(super) exec: ExecutorConfig,
    /// The server polls this long before the next datagram is due (the emulator's `spin_s`).
    pub(super) spin: Duration,
    /// The client's wait for each answer (the [`Probe`]'s `await_reply_ns`).
    ///
    /// [`Probe`]: super::probe::Probe
    pub(super) wait_ns: u64,
}

/// What the ping-pong measured.
pub(super) struct PingPongRun {
    pub(super) hist: Histogram<u64>,
    pub(super) rt: RtReport,
    /// Exchanges whose answer did not come within the wait.
    pub(super) no_reply: u64,
    /// The client executor's skipped deadlines.
    pub(super) overruns: u64,
}

/// Bare UDP ping-pong on loopback, paced as the SIL run is, one exchange per period: the
/// client is the executor of `resync run` in periodic mode, whose cycle sends one
/// `req_len`-byte datagram carrying its number and busy-polls a non-blocking socket for the
/// `resp_len`-byte answer (at most `wait_ns`), as the [`Probe`] polls the firmware's link;
/// the server (on `server_cpu`, SCHED_FIFO 70) polls its non-blocking socket, yielding, as
/// the emulator does in lockstep, answers each datagram at once with the number copied back,
/// and once its queue is empty sleeps until `period − spin` after it took the last one (the
/// emulator's `paced_controller`).
/// Each answer is recorded once, when seen: from a clock read just before its send to one
/// just after the receive. The first `warm` exchanges are not recorded.
///
/// [`Probe`]: super::probe::Probe
pub(super) fn ping_pong(p: &PingPong) -> anyhow::Result<PingPongRun> {
    let timing = p.exec.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    let pace = Duration::from_nanos(timing.period.0).saturating_sub(p.spin);
    let server = UdpSocket::bind("127.0.0.1:0")?;
    let client = UdpSocket::bind("127.0.0.1:0")?;
    server.set_nonblocking(true)?;
    client.set_nonblocking(true)?;
    let saddr = server.local_addr()?;
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    let (server_cpu, resp_len) = (p.server_cpu, p.resp_len);
    let srv = std::thread::Builder::new()
        .name("bench-pong".into())
        .spawn(move || {
            let _ = rtsys::apply(&RtRequest {
                priority: 70,
                mlockall: false,
                cpu: Some(server_cpu),
            });
            let mut buf = vec![0u8; 65_536];
            let mut resp = vec![0x5au8; resp_len];
            // When the last datagram answered was taken; the sleep starts once the queue is
            // empty (a backlog after a stall is answered at once, as the emulator's drain
            // clears it).
            let mut answered: Option<std::time::Instant> = None;
            while !stop2.load(Ordering::Relaxed) {
                let now = std::time::Instant::now();
                match server.recv_from(&mut buf) {
                    Ok((n, from)) => {
                        let k = n.min(4).min(resp_len);
                        resp[..k].copy_from_slice(&buf[..k]);
                        let _ = server.send_to(&resp, from);
                        answered = Some(now);
                    }
                    Err(_) => match answered.take() {
                        Some(t) => {
                            let until = t + pace;
                            while !stop2.load(Ordering::Relaxed) {
                                let left =
                                    until.saturating_duration_since(std::time::Instant::now());
                                if left.is_zero() {
                                    break;
                                }
                                std::thread::sleep(left.min(Duration::from_millis(10)));
                            }
                        }
                        None => std::thread::yield_now(),
                    },
                }
            }
        })?;
    let (total, warm, req_len, wait_ns) = (p.count + p.warm, p.warm, p.req_len, p.wait_ns);
    let h = executor::spawn_rt(
        "bench-ping",
        p.exec.rt_request(),
        move |rt| -> std::io::Result<PingPongRun> {
            let mut ex = Executor::with_timing(timing.for_rt(&rt), MonotonicClock);
            let mut hist = new_hist();
            let mut req = vec![0xa5u8; req_len];
            let mut buf = vec![0u8; 65_536];
            // Clock just before the send, by number % 64 (u32::MAX: answered or never sent).
            let mut sent_at = [(u32::MAX, 0u64); 64];
            let (mut seq, mut no_reply, mut err) = (0u32, 0u64, None);
            let mut cycle = |_: &Tick| {
                let t0 = rtsys::monotonic_ns();
                req[..4].copy_from_slice(&seq.to_le_bytes());
                sent_at[seq as usize % 64] = (seq, t0);
                if let Err(e) = client.send_to(&req, saddr) {
                    err = Some(e);
                    return CycleControl::Stop;
                }
                let limit = t0.saturating_add(wait_ns);
                loop {
                    match client.recv_from(&mut buf) {
                        Ok((n, _)) => {
                            let t1 = rtsys::monotonic_ns();
                            let Some(b) = buf.get(..4).filter(|_| n >= 4) else {
                                continue;
                            };
                            let s = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                            let slot = &mut sent_at[s as usize % 64];
                            if slot.0 == s {
                                if u64::from(s) >= warm {
                                    hist.saturating_record(t1.saturating_sub(slot.1).max(1));
                                }
                                slot.0 = u32::MAX;
                            }
                            if s == seq {
                                break;
                            }
                        }
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                            if rtsys::monotonic_ns() >= limit {
                                no_reply += 1;
                                break;
                            }
                            std::hint::spin_loop();
                        }
                        Err(e) => {
                            err = Some(e);
                            return CycleControl::Stop;
                        }
                    }
                }
                seq = seq.wrapping_add(1);
                if u64::from(seq) >= total {
                    CycleControl::Stop
                } else {
                    CycleControl::Continue
                }
            };
            ex.run_periodic(&mut cycle, rtsys::shutdown_flag());
            if let Some(e) = err {
                return Err(e);
            }
            Ok(PingPongRun {
                hist,
                rt,
                no_reply,
                overruns: ex.stats().overruns(),
            })
        },
    )?;
    let r = h
        .join()
        .map_err(|_| anyhow::anyhow!("the ping thread panicked"));
    stop.store(true, Ordering::SeqCst);
    let _ = srv.join();
    Ok(r??)
}
