//! Hostile and broken senders against the firmware (`run_firmware`, the code path of
//! `resync run`). The test itself is the plant: a script on the configured remote address
//! that sends a valid frame every period (constant measurements), and in between, from the
//! *legitimate* address (so the datagrams pass the source filter and meet the codec and the
//! range checks) and from foreign addresses and ports:
//!
//! zero-length, oversized (65 000 B), truncated and lying-length datagrams; valid frames with
//! absurd values (±1e308, NaN, ±Inf, −0, subnormals) in every measurement slot; frames whose
//! sequence number jumps backwards (inside the duplicate window and behind it) with marker
//! values; exact replays of old frames; foreign frames with marker values; and for half a second
//! a flood at 50× the frame rate.
//!
//! Nothing may crash the controller, stall its cycle (no Degraded), or reach the law: every row
//! the law ran on holds exactly the script's values, and every hostile datagram is counted.
//!
//! Counted exactly, on a busy machine too: the script sends a period's datagrams only once the
//! controller has answered the last period's valid frame (so the socket never overflows,
//! whatever the scheduler does), and after the hostile part it sends valid frames only until
//! one of those has been answered, which the controller reads after every hostile datagram
//! (one socket, in order); only then does the script stop the run (the run's stop flag).

mod common;

use common::{paper_for, run_setup};
use controller::executor::ExecutorConfig;
use controller::firmware::Clocking;
use controller::record::{Direction, RecordReader};
use controller::watchdog::WatchdogConfig;
use hil_bridge::link::LinkConfig;
use hil_bridge::wire::Format;
use resync::cmd::hil::{run_firmware, RunSetup};
use resync_tests::{free_port, json_u64 as u, one_at_a_time, stop_flag, summary_json};
use serde_json::Value;
use std::net::{SocketAddr, UdpSocket};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const N_DG: usize = 4;
const SLOTS: usize = 3 + 6 * N_DG;
const OMEGA: f64 = 2.0 * std::f64::consts::PI * 60.0;
const V: f64 = 340.0;
const MARK_V: f64 = 345.0;

/// What the script sent, by kind.
#[derive(Debug, Default, Clone, Copy)]
struct Sent {
    valid: u64,
    zero_len: u64,
    oversize: u64,
    truncated: u64,
    bad_len: u64,
    absurd: u64,
    back_dup: u64,
    back_stale: u64,
    replay_dup: u64,
    replay_stale: u64,
    foreign_port: u64,
    foreign_addr: u64,
    flood: u64,
    flood_dup: u64,
    flood_foreign: u64,
    flood_zero: u64,
    /// Datagrams the kernel dropped at the controller's socket (its receive buffer was full),
    /// read from `/proc/net/udp` once every hostile datagram had been sent and read.
    kernel_drops: u64,
}

/// The `drops` column of `/proc/net/udp` for the socket bound to 127.0.0.1:`port` (0 if the
/// file or the line is not there: not Linux, or the socket is gone).
fn kernel_drops(port: u16) -> u64 {
    let table = std::fs::read_to_string("/proc/net/udp").unwrap_or_default();
    let local = format!("0100007F:{port:04X}");
    table
        .lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            if f.get(1) == Some(&local.as_str()) {
                f.last()?.parse::<u64>().ok()
            } else {
                None
            }
        })
        .sum()
}

/// The script's measurement for DG i: constant.
fn frame(seq: u32, echo: f64, v_od: f64) -> [f64; SLOTS] {
    let mut v = [0.0; SLOTS];
    v[0] = f64::from(seq);
    v[1] = f64::from(seq) * 1e-3;
    v[2] = echo;
    for i in 0..N_DG {
        let b = 3 + 6 * i;
        v[b] = OMEGA;
        v[b + 1] = v_od;
        v[b + 2] = 1000.0 * (i + 1) as f64;
        v[b + 3] = 100.0;
        v[b + 4] = OMEGA;
        v[b + 5] = v_od;
    }
    v
}

fn enc(seq: u32, v: &[f64], buf: &mut [u8]) -> usize {
    Format::OpalAsyncIp.encode(seq, 0, v, buf).unwrap()
}

/// Periods of hostile traffic; the flood is periods 1000–1499.
const HOSTILE_PERIODS: u64 = 2000;

/// How long the script waits for the answer to its last valid frame before it sends on (a
/// frame the range check refused, or the cycle's own drain order, may leave it unanswered).
const ANSWER_WAIT: Duration = Duration::from_millis(100);

/// The plant script: one period per millisecond at most, each period once the controller
/// answered the last; hostile for [`HOSTILE_PERIODS`], then valid frames only until one is
/// answered, when it sets `stop` (the run's stop flag); then valid frames until `done`.
fn script(
    sock: UdpSocket,
    ctrl: SocketAddr,
    stop: &'static AtomicBool,
    done: Arc<AtomicBool>,
) -> Sent {
    let foreign_port = UdpSocket::bind("127.0.0.1:0").unwrap();
    // Another loopback address (all of 127/8 is local on Linux); fall back to a third port.
    let foreign_addr = UdpSocket::bind("127.0.0.2:0").unwrap_or_else(|_| {
        eprintln!("127.0.0.2 not bindable: foreign-address frames come from another port");
        UdpSocket::bind("127.0.0.1:0").unwrap()
    });
    sock.set_nonblocking(true).unwrap();
    let absurd = [
        1e308,
        -1e308,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        -0.0,
        5e-324,
        f64::MIN_POSITIVE / 4.0,
    ];
    let mut s = Sent::default();
    let mut buf = [0u8; 1024];
    let mut rx = [0u8; 2048];
    let mut vals = [0f64; 64];
    let mut history: Vec<Vec<u8>> = Vec::with_capacity(20_000);
    let big = vec![0x55u8; 65_000];
    let mut echo = -1.0;
    let mut seq: u32 = 0;
    let start = Instant::now();
    let mut next = start;
    let mut k: u64 = 0;
    // The controller's echo_seq: the newest plant frame it took.
    let mut answered: i64 = -1;
    // The first valid frame sent after the last hostile datagram.
    let mut first_quiet: Option<u32> = None;
    let mut read_answers = |answered: &mut i64, echo: &mut f64| {
        while let Ok((n, _)) = sock.recv_from(&mut rx) {
            if let Ok(h) = Format::OpalAsyncIp.decode(&rx[..n], &mut vals) {
                *echo = f64::from(h.seq.unwrap());
                if vals[1] >= 0.0 {
                    *answered = (*answered).max(vals[1] as i64);
                }
            }
        }
    };
    while !done.load(Ordering::SeqCst) && start.elapsed() < Duration::from_secs(60) {
        read_answers(&mut answered, &mut echo);
        // The socket is non-blocking (for the answers): a send the kernel cannot take yet
        // (the controller has not read enough of its queue, so this socket's buffer is full)
        // is retried, never counted as sent without being sent (until the run is over).
        let send = |b: &[u8]| loop {
            match sock.send_to(b, ctrl) {
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    if done.load(Ordering::SeqCst) {
                        break;
                    }
                    std::thread::yield_now();
                }
                _ => break,
            }
        };
        // The period's valid frame.
        let valid_seq = seq;
        let n = enc(seq, &frame(seq, echo, V), &mut buf);
        send(&buf[..n]);
        history.push(buf[..n].to_vec());
        s.valid += 1;
        seq += 1;
        if answered < 0 {
            // Until the controller has taken a frame its socket may not be bound yet: the
            // kernel refuses a datagram sent then (port unreachable) and nobody can count it.
            // The hostile schedule starts after the first answer.
            next += Duration::from_millis(1);
            if let Some(d) = next.checked_duration_since(Instant::now()) {
                std::thread::sleep(d);
            }
            continue;
        }
        if k >= HOSTILE_PERIODS {
            // The quiet tail: once a frame sent after every hostile datagram is answered, the
            // controller has read them all.
            let first_quiet = *first_quiet.get_or_insert(valid_seq);
            if answered >= i64::from(first_quiet) {
                s.kernel_drops = kernel_drops(ctrl.port());
                stop.store(true, Ordering::SeqCst);
            }
            k += 1;
            next += Duration::from_millis(1);
            if let Some(d) = next.checked_duration_since(Instant::now()) {
                std::thread::sleep(d);
            }
            continue;
        }
        match k % 10 {
            0 => {
                send(&[]);
                s.zero_len += 1;
            }
            1 => {
                send(&big);
                s.oversize += 1;
            }
            2 => {
                // Absurd values, one slot at a time over all measurement slots; the frame is
                // the newest of the drain, so the range check meets it.
                let j = (k / 10) as usize;
                let value = absurd[j % absurd.len()];
                let slot = 3 + (j / absurd.len()) % (6 * N_DG);
                // P and Q (slots 2 and 3 of a DG) may be 0: there a zero-like value is a 0.
                let value = if matches!((slot - 3) % 6, 2 | 3) && value.abs() < 1.0 {
                    1e308
                } else {
                    value
                };
                let mut v = frame(seq, echo, V);
                v[slot] = value;
                let n = enc(seq, &v, &mut buf);
                send(&buf[..n]);
                seq += 1;
                s.absurd += 1;
            }
            3 if seq > 200 => {
                // Backwards: inside the duplicate window and behind it, marker values.
                for (back, c) in [(30, &mut s.back_dup), (150, &mut s.back_stale)] {
                    let q = seq - back;
                    let n = enc(q, &frame(q, echo, MARK_V), &mut buf);
                    send(&buf[..n]);
                    *c += 1;
                }
            }
            4 if history.len() > 600 => {
                // Exact replays of old frames (within the window, and behind it).
                let l = history.len();
                send(&history[l - 40]);
                send(&history[l - 600]);
                s.replay_dup += 1;
                s.replay_stale += 1;
            }
            5 => {
                let n = enc(seq + 3, &frame(seq + 3, echo, MARK_V), &mut buf);
                let _ = foreign_port.send_to(&buf[..n], ctrl);
                let _ = foreign_addr.send_to(&buf[..n], ctrl);
                s.foreign_port += 1;
                s.foreign_addr += 1;
            }
            6 => {
                let n = enc(seq, &frame(seq, echo, MARK_V), &mut buf);
                send(&buf[..n.min(20)]);
                s.truncated += 1;
            }
            7 => {
                // msg_len says 8 values, 27 follow.
                let n = enc(seq, &frame(seq, echo, MARK_V), &mut buf);
                buf[6..8].copy_from_slice(&64i16.to_le_bytes());
                send(&buf[..n]);
                s.bad_len += 1;
            }
            _ => {}
        }
        // The flood: 50 datagrams per period for half a second.
        if (1000..1500).contains(&k) {
            let last = history.last().unwrap().clone();
            for i in 0..50 {
                match i % 5 {
                    0..=2 => {
                        send(&last);
                        s.flood_dup += 1;
                    }
                    3 => {
                        let _ = foreign_port.send_to(&last, ctrl);
                        s.flood_foreign += 1;
                    }
                    _ => {
                        send(&[]);
                        s.flood_zero += 1;
                    }
                }
                s.flood += 1;
            }
        }
        k += 1;
        next += Duration::from_millis(1);
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
        // Flow control: the next period waits for the answer to this one's valid frame — but
        // for the period whose absurd frame supersedes it (that one is answered by the next
        // period's, which the controller reads after the absurd one).
        let wait_for = if k % 10 == 3 {
            -1
        } else {
            i64::from(valid_seq)
        };
        let asked = Instant::now();
        while answered < wait_for && asked.elapsed() < ANSWER_WAIT {
            std::thread::sleep(Duration::from_micros(200));
            read_answers(&mut answered, &mut echo);
        }
        next = next.max(Instant::now());
    }
    s
}

fn hostile_run(clocking: Clocking) {
    let _one = one_at_a_time();
    // Long enough never to end before the script stops it.
    let s = paper_for(60.0);
    let peer_sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let peer = peer_sock.local_addr().unwrap();
    let ctrl = free_port();
    let dir = tempfile::tempdir().unwrap();
    // −0 and subnormals are zeros; the default voltage bands start at 1 V, so they are
    // refused there (a DG at 0 V is no state to run secondary control from); P and Q, which
    // the law does not read, keep symmetric bands.
    let watchdog = WatchdogConfig::default();
    assert!(watchdog.ranges.v_od.min > 0.0 && watchdog.ranges.v_n.min > 0.0);
    let setup = RunSetup {
        watchdog,
        ..run_setup(&s, ctrl, peer, clocking, dir.path())
    };
    let done = Arc::new(AtomicBool::new(false));
    let done2 = done.clone();
    let stop = stop_flag();
    let peer_thread = std::thread::spawn(move || script(peer_sock, ctrl, stop, done2));
    let result = run_firmware(&s, setup, stop);
    done.store(true, Ordering::SeqCst);
    let sent = peer_thread.join().unwrap();
    let result = result.unwrap();
    eprintln!("{sent:?}");
    // The script stopped the run after its hostile part and the answer to its first quiet frame.
    assert!(
        stop.load(Ordering::SeqCst),
        "the script never saw its quiet frame answered"
    );
    assert!(!result.summary.diverged);

    let j = summary_json(dir.path());
    let st = &j["link"]["stats"];
    let cy = &j["link"]["cycles"];
    eprintln!("stats {st}\ncycles {cy}");
    // Every frame the controller took ran the law, and it took most of the script's periods
    // (periodic cycles can find the newest frame of a drain superseded or refused).
    assert_eq!(result.summary.steps, u(&cy["frames_ok"]), "{cy}");
    assert!(
        result.summary.steps >= HOSTILE_PERIODS / 2,
        "{} law steps",
        result.summary.steps
    );
    // Counted exactly: the run ended after the controller had read every hostile datagram
    // that reached its socket. A loaded machine can let the kernel drop a few when the socket's
    // buffer is full (the kernel counts them, `/proc/net/udp`): every datagram sent was either
    // read or dropped there, and a class can be short by at most the drops.
    let drops = sent.kernel_drops;
    let about = |counted: u64, sent: u64, what: &str| {
        assert!(
            counted <= sent && counted + drops >= sent,
            "{what}: counted {counted}, sent {sent}, dropped by the kernel {drops}"
        );
    };
    // Foreign: every datagram from another address or port, and only those.
    about(
        u(&st["foreign"]),
        sent.foreign_port + sent.foreign_addr + sent.flood_foreign,
        "foreign",
    );
    // Malformed: every zero-length, oversized, truncated and lying datagram.
    let m = &st["malformed"];
    let malformed: u64 = m
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    about(
        malformed,
        sent.zero_len + sent.flood_zero + sent.oversize + sent.truncated + sent.bad_len,
        "malformed",
    );
    // Zero-length → truncated; 20 bytes of a 224-byte frame and a lying msg_len → length
    // mismatch; 65 000 bytes of 0x55 → bad msg_len.
    about(
        u(&m["truncated"]),
        sent.zero_len + sent.flood_zero,
        "truncated",
    );
    about(
        u(&m["length_mismatch"]),
        sent.truncated + sent.bad_len,
        "length mismatch",
    );
    about(u(&m["bad_msg_len"]), sent.oversize, "oversize");
    // Sequence: the backwards frames and the replays are duplicates or stale, never newest.
    let seq = &st["seq"];
    assert_eq!(u(&seq["restarts"]), 0, "{seq}");
    assert!(
        u(&seq["stale"]) + drops >= sent.back_stale + sent.replay_stale,
        "{seq}"
    );
    assert!(
        u(&seq["duplicated"]) + drops >= sent.back_dup + sent.replay_dup + sent.flood_dup,
        "{seq}"
    );
    // Every datagram read is accounted for.
    assert_eq!(
        u(&st["datagrams"]),
        u(&st["foreign"]) + malformed + u(&st["received_ok"])
    );
    // Absurd values were refused by the range check (each one that was the newest frame of
    // its drain; the rest were superseded by the next valid frame).
    let rejected = u(&cy["frames_rejected"]);
    assert!(
        rejected > 0 && rejected <= sent.absurd,
        "{rejected} of {}",
        sent.absurd
    );
    assert_eq!(rejected, u(&j["watchdog"]["counts"]["rejected_frames"]));
    assert_eq!(u(&cy["plant_restarts"]), 0);
    assert_eq!(u(&cy["outputs_sanitized"]), 0);
    assert_eq!(u(&cy["nonfinite_events"]), 0);
    // The cycle kept its deadline: never Degraded (5 overruns in a row), never silent.
    let tr = j["watchdog"]["transitions"].as_array().unwrap();
    assert!(
        tr.iter()
            .all(|t| t["to"] != "degraded" && t["to"] != "fail_safe"),
        "{tr:?}"
    );
    assert_eq!(u(&j["watchdog"]["counts"]["failsafes"]), 0);
    // Nothing reached the law but the script's values.
    let csv = std::fs::read_to_string(dir.path().join("timeseries.csv")).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let mut rows = 0;
    for line in lines {
        rows += 1;
        for (name, cell) in head.iter().zip(line.split(',')) {
            let x: f64 = cell.parse().unwrap();
            assert!(x.is_finite(), "{name} = {cell}");
            let want = if name.ends_with("_vod") || name.ends_with("_v_n") {
                Some(V)
            } else if name.ends_with("_f_hz") || name.ends_with("_omega_n") {
                None
            } else if name.ends_with("_q") {
                Some(100.0)
            } else {
                None
            };
            if let Some(w) = want {
                assert_eq!(x, w, "{name} = {cell}: a hostile value reached the law");
            }
            if name.ends_with("_f_hz") {
                assert!((x - 60.0).abs() < 1e-9, "{name} = {cell}");
            }
        }
    }
    assert_eq!(rows as u64, result.summary.steps, "one row per law step");
    // What went out: every controller frame finite, rates within their bands.
    let f = std::fs::File::open(dir.path().join("session.rec")).unwrap();
    let mut vals = [0f64; 64];
    let (mut out, mut absurd_in) = (0, 0);
    for e in RecordReader::new(std::io::BufReader::new(f)).unwrap() {
        let e = e.unwrap();
        let h = Format::OpalAsyncIp.decode(&e.bytes, &mut vals).unwrap();
        let v = &vals[..h.count];
        match e.direction {
            Direction::ControllerToPlant => {
                out += 1;
                assert!(v.iter().all(|x| x.is_finite()), "{v:?}");
            }
            Direction::PlantToController => {
                absurd_in += v
                    .iter()
                    .any(|x| !x.is_finite() || x.abs() > 1e300 || x.is_subnormal())
                    as u64;
            }
        }
    }
    // One controller frame per cycle and the fail-safe frame at shutdown, all recorded.
    assert_eq!(out, u(&cy["cycles"]) + 1);
    // The record shows the refused frames too (it holds what arrived).
    assert!(absurd_in > 0);
    assert_outputs_written(dir.path());
}

fn assert_outputs_written(dir: &Path) {
    for f in ["summary.json", "timeseries.csv", "session.rec"] {
        assert!(dir.join(f).exists(), "{f}");
    }
}

#[test]
fn hostile_senders_periodic() {
    hostile_run(Clocking::Periodic);
}

#[test]
fn hostile_senders_on_frame() {
    hostile_run(Clocking::OnFrame { resend: false });
}

/// Runs the paper scenario (periodic, 2.5 s) against a peer sending well-formed in-order
/// frames each millisecond (echo −1) and, right after its frame 1500, one odd frame
/// `(odd_seq, odd_echo)` carrying v_od = 345 V. Returns the CSV and the summary.
fn run_with_one_odd_frame(odd_seq: u32, odd_echo: f64) -> (String, Value) {
    let _one = one_at_a_time();
    let s = paper_for(2.5);
    let peer_sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let peer = peer_sock.local_addr().unwrap();
    let ctrl = free_port();
    let dir = tempfile::tempdir().unwrap();
    let setup = RunSetup {
        link: LinkConfig::new(ctrl, peer, Format::OpalAsyncIp),
        executor: ExecutorConfig::default(),
        watchdog: WatchdogConfig::default(),
        clocking: Clocking::Periodic,
        out: dir.path().to_path_buf(),
        steps: s.steps(),
        wall_limit: None,
        progress: None,
        monitor: None,
    };
    let done = Arc::new(AtomicBool::new(false));
    let done2 = done.clone();
    let t = std::thread::spawn(move || {
        let mut buf = [0u8; 1024];
        let mut next = Instant::now();
        let mut seq: u32 = 0;
        while !done2.load(Ordering::SeqCst) && seq < 60_000 {
            let n = enc(seq, &frame(seq, -1.0, V), &mut buf);
            let _ = peer_sock.send_to(&buf[..n], ctrl);
            if seq == 1500 {
                let n = enc(odd_seq, &frame(odd_seq, odd_echo, MARK_V), &mut buf);
                let _ = peer_sock.send_to(&buf[..n], ctrl);
            }
            seq += 1;
            next += Duration::from_millis(1);
            if let Some(d) = next.checked_duration_since(Instant::now()) {
                std::thread::sleep(d);
            }
        }
    });
    let stop = stop_flag();
    let r = run_firmware(&s, setup, stop);
    done.store(true, Ordering::SeqCst);
    t.join().unwrap();
    r.unwrap();
    let csv = std::fs::read_to_string(dir.path().join("timeseries.csv")).unwrap();
    let j = summary_json(dir.path());
    (csv, j)
}

/// A single frame replayed from more than `restart_after` (1024) frames back: the link's
/// tracker needs three consecutive numbers to confirm a restart (`LinkConfig::
/// confirm_restart`), so the replayed frame is stale and its values never reach the law.
#[test]
fn a_far_back_replayed_frame_does_not_reach_the_law() {
    let (csv, j) = run_with_one_odd_frame(100, -1.0);
    assert!(
        !csv.contains(",345,"),
        "the replayed frame's values reached the law"
    );
    let seq = &j["link"]["stats"]["seq"];
    assert_eq!(u(&seq["restarts"]), 0, "{seq}");
    assert_eq!(
        u(&seq["stale"]),
        1,
        "the replayed frame is counted stale: {seq}"
    );
    assert_eq!(u(&j["link"]["cycles"]["plant_restarts"]), 0);
    assert_eq!(u(&j["link"]["cycles"]["foreign_echoes"]), 0);
}

/// A frame in sequence whose echo_seq names no frame the controller sent (it has sent about
/// 1500) answers someone else: refused and counted in `foreign_echoes`.
#[test]
fn a_frame_echoing_a_frame_we_never_sent_does_not_reach_the_law() {
    let (csv, j) = run_with_one_odd_frame(1501, 900_000.0);
    assert!(
        !csv.contains(",345,"),
        "the foreign-echo frame's values reached the law"
    );
    let cy = &j["link"]["cycles"];
    assert_eq!(u(&cy["foreign_echoes"]), 1, "{cy}");
    assert_eq!(u(&cy["frames_rejected"]), 1, "{cy}");
    assert_eq!(u(&cy["plant_restarts"]), 0);
}
