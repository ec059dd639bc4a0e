//! `resync bench mesh`: the neighbour exchange's one-way latency, RT cycle to RT cycle, over
//! Zenoh (`resync-mesh`: two agents' meshes on loopback in this process) beside a bare UDP
//! exchange of the same 40-byte message, one message a period on both; and what the exchange
//! costs the sending agent's cycle: its wake-up and compute (law step + publish) beside the same
//! cycle with no exchange at all (`none`). The three rows run interleaved in blocks (see
//! [`super::meshblock`] for the timing of a block, [`super::meshrow`] for the two paths).
//! Writes `DIR/bench-mesh.json` and prints the tables.

use super::machine::{loadavg, machine, other_cpu};
use super::meshblock::{run_block, AgentWork, BlockRun, Pace};
use super::meshrow::{UdpRow, ZenohRow};
use super::stats::{header_row, hist_of, new_hist, ratio, Percentiles};
use super::MeshArgs;
use controller::executor::ExecutorConfig;
use controller::rtsys::{RtReport, RtRequest};
use hdrhistogram::Histogram;
use serde_json::json;

/// B starts polling this long before each message is due (the executor's default spin).
const WINDOW_NS: u64 = controller::executor::DEFAULT_SPIN_US as u64 * 1000;

/// The targets: Zenoh's p99 at most this many times bare UDP's, and at most this many
/// µs.
const TARGET_RATIO_P99: f64 = 2.0;
const TARGET_P99_US: f64 = 100.0;
/// "Unchanged with the exchange running": A's wake-up and compute p99 on the Zenoh row within
/// this factor of the `none` row's.
const TARGET_CYCLE_RATIO: f64 = 1.10;

/// One row's blocks added up.
struct Series {
    hist: Histogram<u64>,
    sent: u64,
    received: u64,
    receiver_late: u64,
    stale: u64,
    overruns: u64,
    rt: Option<(RtReport, Option<RtReport>)>,
    /// A's cycle: wake-up latency and compute time (law step + publish), ns.
    wake: Histogram<u64>,
    compute: Histogram<u64>,
}

impl Series {
    fn new() -> Series {
        Series {
            hist: new_hist(),
            sent: 0,
            received: 0,
            receiver_late: 0,
            stale: 0,
            overruns: 0,
            rt: None,
            wake: new_hist(),
            compute: new_hist(),
        }
    }

    /// Adds a block, its first `warm` messages left out of the latencies (and the counts);
    /// returns the block's p99, µs.
    fn add(&mut self, r: &BlockRun, warm: usize) -> anyhow::Result<f64> {
        let lat = r.latency_ns.get(warm..r.published).unwrap_or(&[]);
        let got: Vec<u64> = lat.iter().copied().filter(|&l| l > 0).collect();
        let h = hist_of(&got);
        self.hist.add(&h)?;
        self.sent += lat.len() as u64;
        self.received += got.len() as u64;
        self.receiver_late += r.receiver_late;
        self.stale += r.stale;
        self.overruns += r.overruns;
        self.rt.get_or_insert((r.a_rt, r.b_rt));
        self.wake.add(&r.a_wake)?;
        self.compute.add(&r.a_compute)?;
        Ok(Percentiles::of_hdr(&h).p99_us)
    }

    fn json(&self) -> serde_json::Value {
        json!({
            "latency": Percentiles::of_hdr(&self.hist),
            "sent": self.sent,
            "received": self.received,
            "lost": self.sent - self.received,
            "receiver_late": self.receiver_late,
            "stale": self.stale,
            "overruns": self.overruns,
            "cycle": self.cycle_json(),
        })
    }

    /// A's cycle figures.
    fn cycle_json(&self) -> serde_json::Value {
        json!({
            "wake": Percentiles::of_hdr(&self.wake),
            "compute": Percentiles::of_hdr(&self.compute),
        })
    }
}

/// `resync bench mesh`.
pub fn mesh(a: &MeshArgs) -> anyhow::Result<()> {
    std::fs::create_dir_all(&a.out)?;
    let load_before = loadavg();
    let count = (a.seconds * a.rate_hz).round() as u64;
    anyhow::ensure!(count > 0, "--seconds × --rate-hz is less than one message");
    let blocks = count.div_ceil(((a.block_s * a.rate_hz).round() as u64).max(1));
    let per_block = count.div_ceil(blocks) as usize;
    let warm = (per_block / 10).min(100);
    let exec = ExecutorConfig {
        period_us: (1e6 / a.rate_hz).round() as u32,
        priority: a.priority,
        cpu: Some(a.cpu),
        ..ExecutorConfig::default()
    };
    let timing = exec.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    let b_cpu = other_cpu(a.cpu);
    let pace = Pace {
        timing,
        a_rt: exec.rt_request(),
        b_rt: RtRequest {
            priority: 0,
            mlockall: false,
            cpu: Some(b_cpu),
        },
        window_ns: WINDOW_NS.min(timing.period.0 / 2),
    };
    let runtime = std::env::var(resync_mesh::runtime::ENV)
        .unwrap_or_else(|_| "unset (Zenoh's default runtimes)".into());
    let zenoh = ZenohRow::open()?;
    let udp = UdpRow::open()?;
    eprintln!(
        "{blocks} blocks × 2 rows × {per_block} messages ({warm} of warm-up), one per {} µs; \
         A on CPU {} (FIFO {}), B on CPU {b_cpu} (SCHED_OTHER); {} = {runtime}",
        exec.period_us,
        a.cpu,
        a.priority,
        resync_mesh::runtime::ENV,
    );

    const ROWS: [&str; 3] = ["zenoh", "udp", "none"];
    let rows = [Some(&zenoh.row), Some(&udp.row), None];
    let mut series = [Series::new(), Series::new(), Series::new()];
    let mut work = AgentWork::paper(timing.period.0 as f64 * 1e-9);
    let mut per_block_p99 = Vec::new();
    let bar = crate::progress::runs("bench mesh", blocks * ROWS.len() as u64);
    // Half a second of each row first, not measured: the links' first messages, Zenoh's
    // blocking threads started, the pages the runs touch mapped (and locked, under mlockall).
    let settle = ((0.5 * a.rate_hz).round() as usize).max(10);
    let mut base = 0u64;
    for row in rows {
        run_block(row, &mut work, base, settle, &pace)?;
        base += settle as u64;
    }
    let stop = || controller::rtsys::shutdown_flag().load(std::sync::atomic::Ordering::SeqCst);
    for i in 0..blocks {
        let (mut p99, mut wake99) = ([0.0f64; 3], [0.0f64; 3]);
        // The rows rotate which goes first, so none always follows another.
        for j in 0..ROWS.len() {
            let row = (i as usize + j) % ROWS.len();
            crate::progress::runs_step(&bar, &format!("block {}/{blocks}: {}", i + 1, ROWS[row]));
            let run = run_block(rows[row], &mut work, base, per_block, &pace)?;
            base += per_block as u64;
            p99[row] = series[row].add(&run, warm)?;
            wake99[row] = Percentiles::of_hdr(&run.a_wake).p99_us;
            crate::progress::runs_done(&bar);
            if stop() {
                break;
            }
        }
        crate::progress::note(
            &bar,
            &format!(
                "block {}/{blocks}: p99 zenoh {:.1} µs, udp {:.1} µs; A's wake-up p99 zenoh \
                 {:.1}, udp {:.1}, none {:.1} µs",
                i + 1,
                p99[0],
                p99[1],
                wake99[0],
                wake99[1],
                wake99[2]
            ),
        );
        per_block_p99.push(json!({
            "zenoh": p99[0],
            "udp": p99[1],
            "ratio": ratio(p99[0], p99[1]),
            "a_wake": {"zenoh": wake99[0], "udp": wake99[1], "none": wake99[2]},
        }));
        if stop() {
            break;
        }
    }
    let [zs, us, ns] = series;
    crate::progress::finish(bar);
    let threads = resync_mesh::runtime::zenoh_threads();
    let process_threads = std::fs::read_dir("/proc/self/task").map_or(0, |d| d.count());
    let (stats_a, stats_b) = zenoh.close();
    udp.close();
    let load_after = loadavg();

    let (z, u) = (Percentiles::of_hdr(&zs.hist), Percentiles::of_hdr(&us.hist));
    let r99 = ratio(z.p99_us, u.p99_us);
    outln!(
        "{}",
        header_row(&format!("one way, RT cycle to RT cycle, {} Hz", a.rate_hz))
    )?;
    outln!("{}", z.row("zenoh (resync-mesh, TCP)"))?;
    outln!("{}", u.row("bare UDP (baseline)"))?;
    let fmt = |r: Option<f64>| r.map_or("-".into(), |r| format!("{r:.2}"));
    outln!(
        "ratio p99 zenoh / udp: {} (target ≤ {TARGET_RATIO_P99}); zenoh p99 {:.1} µs (target ≤ \
         {TARGET_P99_US} µs)",
        fmt(r99),
        z.p99_us
    )?;
    outln!(
        "lost: zenoh {} of {}, udp {} of {}; receiver late: zenoh {}, udp {}; A overruns: zenoh \
         {}, udp {}",
        zs.sent - zs.received,
        zs.sent,
        us.sent - us.received,
        us.sent,
        zs.receiver_late,
        us.receiver_late,
        zs.overruns,
        us.overruns
    )?;
    outln!()?;
    outln!("{}", header_row("A's cycle (law step_agent + publish)"))?;
    for (name, s) in [("zenoh", &zs), ("udp", &us), ("none (no exchange)", &ns)] {
        outln!(
            "{}",
            Percentiles::of_hdr(&s.wake).row(&format!("wake-up, {name}"))
        )?;
        outln!(
            "{}",
            Percentiles::of_hdr(&s.compute).row(&format!("compute, {name}"))
        )?;
    }
    let p99 = |h: &Histogram<u64>| Percentiles::of_hdr(h).p99_us;
    let cycle_ratio = json!({
        "wake_p99": {"zenoh": ratio(p99(&zs.wake), p99(&ns.wake)), "udp": ratio(p99(&us.wake), p99(&ns.wake))},
        "compute_p99": {"zenoh": ratio(p99(&zs.compute), p99(&ns.compute)), "udp": ratio(p99(&us.compute), p99(&ns.compute))},
    });
    let (rw, rc) = (
        ratio(p99(&zs.wake), p99(&ns.wake)),
        ratio(p99(&zs.compute), p99(&ns.compute)),
    );
    let cycle_met =
        rw.is_some_and(|r| r <= TARGET_CYCLE_RATIO) && rc.is_some_and(|r| r <= TARGET_CYCLE_RATIO);
    outln!(
        "ratio p99 zenoh / none: wake-up {}, compute {} (target ≤ {TARGET_CYCLE_RATIO}); A \
         overruns with no exchange: {}",
        fmt(rw),
        fmt(rc),
        ns.overruns
    )?;
    outln!(
        "zenoh threads {threads:?} of {process_threads} in the process; load {load_before} → \
         {load_after}"
    )?;
    let doc = json!({
        "method": "one message a period from A's cycle (the executor in periodic mode, \
                   Outbox::publish) to B's (busy-polling from a window before each is due, on \
                   the other CPU); latency = B's clock after the poll that returned message k − \
                   A's clock before publishing k. zenoh = resync-mesh's path (publisher thread, \
                   Zenoh peer-to-peer over loopback TCP, subscriber callback, B's inbox); udp = \
                   the same outbox and a sender thread woken the same way, one datagram, B \
                   polling a non-blocking socket. A's cycle steps the paper law for DG 2 \
                   (Law::step_agent) before publishing; its wake-up and compute (the executor's \
                   histograms, every cycle) are compared with the row none: the same cycle, no \
                   exchange, B not running. Rows interleaved in blocks; each block's first \
                   messages are warm-up, left out of the latencies",
        "rate_hz": a.rate_hz,
        "seconds": a.seconds,
        "block_s": a.block_s,
        "blocks": blocks,
        "per_block": per_block,
        "warmup_per_block": warm,
        "settle_per_row": settle,
        "cpu": a.cpu,
        "receiver_cpu": b_cpu,
        "priority": a.priority,
        "receiver_window_us": pace.window_ns as f64 / 1e3,
        "message_bytes": controller::neighbour::MSG_LEN,
        "zenoh": zs.json(),
        "udp": us.json(),
        "none": {"cycle": ns.cycle_json(), "overruns": ns.overruns},
        "ratio_p99": r99,
        "cycle_ratio_vs_none": cycle_ratio,
        "target": {
            "ratio_p99_max": TARGET_RATIO_P99,
            "p99_us_max": TARGET_P99_US,
            "met": r99.is_some_and(|r| r <= TARGET_RATIO_P99) && z.p99_us <= TARGET_P99_US,
            "cycle_ratio_max": TARGET_CYCLE_RATIO,
            "cycle_met": cycle_met,
        },
        "per_block_p99_us": per_block_p99,
        "zenoh_runtime": runtime,
        "zenoh_threads": threads,
        "process_threads": process_threads,
        "mesh": {"a": stats_a, "b": stats_b},
        "rt": zs.rt.map(|(a, b)| json!({"a": a, "b": b})),
        "loadavg_before": load_before,
        "loadavg_after": load_after,
        "machine": machine(),
    });
    let path = a.out.join("bench-mesh.json");
    std::fs::write(&path, serde_json::to_string_pretty(&doc)? + "\n")?;
    eprintln!("wrote {}", path.display());
    Ok(())
}
