//! `resync bench rtt`: the controller ⇄ `op5650-emu` round trip measured by the firmware
//! through the echo slot, the emulator replying on receipt and after the step, interleaved in
//! blocks with the bare UDP ping-pong baseline (see the [module overview](super)).

use super::machine::{loadavg, machine, other_cpu};
use super::pingpong::{ping_pong, PingPong};
use super::plot::{bin_hdr, plot_panels, Curve, Panel};
use super::sil::{paper_at, run_sil_probed, SilRun};
use super::stats::{header_row, hist_of, new_hist, ratio, Percentiles};
use super::RttArgs;
use crate::scenario::Scenario;
use controller::executor::ExecutorConfig;
use controller::rtsys::{self, RtRequest};
use hdrhistogram::Histogram;
use hil_bridge::signals::SignalMap;
use serde_json::json;
use std::path::Path;
use std::time::Duration;

/// The round trips of paced SIL runs (one per block), warm-up dropped, and their counters.
struct SilRtt {
    /// Through the echo slot, as the firmware's link measures it (from the cycle start).
    echo: Histogram<u64>,
    /// From just before the actual send to just after the receive (the baseline's span).
    wire: Histogram<u64>,
    /// Cycle start → actual send.
    pre_send: Histogram<u64>,
    law_steps: u64,
    diverged: bool,
    overruns: u64,
    no_reply: u64,
    telemetry_dropped: u64,
    /// The last run's link cycle counters and emulator report.
    last_link: serde_json::Value,
    last_emu: serde_json::Value,
}

impl SilRtt {
    fn new() -> SilRtt {
        SilRtt {
            echo: new_hist(),
            wire: new_hist(),
            pre_send: new_hist(),
            law_steps: 0,
            diverged: false,
            overruns: 0,
            no_reply: 0,
            telemetry_dropped: 0,
            last_link: serde_json::Value::Null,
            last_emu: serde_json::Value::Null,
        }
    }

    /// Adds one run; returns the p99 of its echo round trips \[µs\].
    fn add(&mut self, run: SilRun, warm: u64) -> anyhow::Result<f64> {
        let skip = |v: &[u64]| hist_of(v.get(warm as usize..).unwrap_or(&[]));
        let echo = skip(&run.rtt);
        self.echo.add(&echo)?;
        self.wire.add(skip(&run.wire))?;
        self.pre_send.add(skip(&run.pre_send))?;
        let t = run.summary.timing.clone().unwrap_or_default();
        let link = run.summary.link.clone().unwrap_or_default();
        self.law_steps += run.summary.steps;
        self.diverged |= run.summary.diverged;
        self.overruns += t.get("overruns").and_then(|v| v.as_u64()).unwrap_or(0);
        self.no_reply += run.no_reply;
        self.telemetry_dropped += link["telemetry_dropped"].as_u64().unwrap_or(0);
        self.last_link = link["cycles"].clone();
        self.last_emu = run.emu;
        Ok(Percentiles::of_hdr(&echo).p99_us)
    }

    fn run_json(&self) -> serde_json::Value {
        json!({
            "law_steps": self.law_steps,
            "diverged": self.diverged,
            "overruns": self.overruns,
            "no_reply_within_wait": self.no_reply,
            "telemetry_dropped": self.telemetry_dropped,
            "last_block_link": self.last_link,
            "last_block_emulator": self.last_emu,
        })
    }
}

/// One paced SIL run: the firmware in periodic mode (`exec`) against the emulator in lockstep
/// with `reply` and `paced_controller`, polling `spin` before each frame is due, the [`Probe`]
/// waiting `wait_ns` for each reply.
///
/// [`Probe`]: super::probe::Probe
fn sil_paced(
    s: &Scenario,
    reply: op5650_emu::Reply,
    exec: &ExecutorConfig,
    emu_cpu: usize,
    spin: Duration,
    wait_ns: u64,
    out: &Path,
) -> anyhow::Result<SilRun> {
    run_sil_probed(
        s,
        |c| {
            c.mode = op5650_emu::EmuMode::Lockstep;
            c.reply = reply;
            c.paced_controller = true;
            c.spin_s = spin.as_secs_f64();
        },
        exec.clone(),
        emu_cpu,
        out,
        false,
        Some(wait_ns),
        None,
    )
}

/// `resync bench rtt`.
pub fn rtt(a: &RttArgs) -> anyhow::Result<()> {
    use op5650_emu::Reply;
    anyhow::ensure!(a.count > 0, "--count must be positive");
    anyhow::ensure!(
        a.block_s.is_finite() && a.block_s > 0.0,
        "--block-s must be positive"
    );
    anyhow::ensure!(
        a.rate_hz.is_finite() && a.rate_hz > 0.0,
        "--rate-hz must be positive"
    );
    rtsys::install_shutdown_signals()?;
    std::fs::create_dir_all(&a.out)?;
    let load_before = loadavg();
    let n = Scenario::paper().graph.followers.len();
    let req_len = 8 + 8 * SignalMap::controller_to_plant_default(n).len();
    let resp_len = 8 + 8 * SignalMap::plant_to_controller_default(n).len();
    let server_cpu = other_cpu(a.cpu);
    let blocks = a
        .count
        .div_ceil(((a.block_s * a.rate_hz).round() as u64).max(1));
    let per_block = a.count.div_ceil(blocks);
    let warm = (per_block / 10).max(10);
    let s = paper_at(a.rate_hz, (per_block + warm) as f64 / a.rate_hz)?;

    // Every row: one round trip per period, the executor of `resync run` in periodic mode with
    // its default spin rule on the controller side; the other side polls from `spin` before
    // each frame is due. The wait for a reply is half a period.
    let exec = ExecutorConfig {
        period_us: (s.period_s() * 1e6).round() as u32,
        priority: a.priority,
        cpu: Some(a.cpu),
        ..ExecutorConfig::default()
    };
    let timing = exec.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    let spin = Duration::from_nanos(timing.spin.0);
    let wait_ns = timing.period.0 / 2;
    eprintln!(
        "{blocks} blocks × 3 rows × {} exchanges ({warm} of warm-up), one per {} µs period; \
         {req_len} B out, {resp_len} B back; CPU {} (FIFO {}) ⇄ CPU {server_cpu} (FIFO 70), \
         spin {} µs",
        per_block + warm,
        exec.period_us,
        a.cpu,
        a.priority,
        spin.as_micros()
    );

    let mut base = new_hist();
    let (mut base_no_reply, mut base_overruns, mut rt_base) = (0u64, 0u64, None);
    let mut on = SilRtt::new();
    let mut after = SilRtt::new();
    let mut per_block_p99 = Vec::new();
    let bar = crate::progress::runs("bench rtt", blocks * 3);
    for i in 0..blocks {
        let mut p99 = [0.0f64; 3];
        // The rows rotate within each block, so none always follows the same one.
        for j in 0..3 {
            let row = (i + j) % 3;
            crate::progress::runs_step(
                &bar,
                &format!(
                    "block {}/{blocks}: {}",
                    i + 1,
                    ["ping-pong", "on receipt", "after the step"][row as usize]
                ),
            );
            p99[row as usize] = match row {
                0 => {
                    let r = ping_pong(&PingPong {
                        count: per_block,
                        warm,
                        req_len,
                        resp_len,
                        server_cpu,
                        exec: exec.clone(),
                        spin,
                        wait_ns,
                    })?;
                    base.add(&r.hist)?;
                    base_no_reply += r.no_reply;
                    base_overruns += r.overruns;
                    if rt_base.is_none() {
                        crate::progress::note(&bar, &format!("real-time: {}", r.rt));
                    }
                    rt_base = Some(r.rt);
                    Percentiles::of_hdr(&r.hist).p99_us
                }
                1 => {
                    let out = a.out.join("rtt-sil");
                    let r =
                        sil_paced(&s, Reply::OnReceipt, &exec, server_cpu, spin, wait_ns, &out)?;
                    on.add(r, warm)?
                }
                _ => {
                    let out = a.out.join("rtt-sil-after-step");
                    let r =
                        sil_paced(&s, Reply::AfterStep, &exec, server_cpu, spin, wait_ns, &out)?;
                    after.add(r, warm)?
                }
            };
            crate::progress::runs_done(&bar);
        }
        crate::progress::note(
            &bar,
            &format!(
                "block {}/{blocks}: p99 ping-pong {:.2} µs, on receipt {:.2} µs, after the step \
                 {:.2} µs",
                i + 1,
                p99[0],
                p99[1],
                p99[2]
            ),
        );
        per_block_p99.push(json!({
            "baseline": p99[0], "sil": p99[1], "sil_after_step": p99[2],
            "ratio": ratio(p99[1], p99[0]),
        }));
    }
    crate::progress::finish(bar);
    let load_after = loadavg();

    // The emulator's compute per frame: one period of plant time, timed here on its core.
    let plant_cost = plant_period_cost(&s, server_cpu, 2000)?;

    let b = Percentiles::of_hdr(&base);
    let c = Percentiles::of_hdr(&on.echo);
    let w = Percentiles::of_hdr(&on.wire);
    let p = Percentiles::of_hdr(&on.pre_send);
    let ca = Percentiles::of_hdr(&after.echo);
    let wa = Percentiles::of_hdr(&after.wire);
    outln!("{}", header_row(&format!("round trip, {} Hz", a.rate_hz)))?;
    outln!("{}", b.row("UDP ping-pong (baseline)"))?;
    outln!("{}", c.row("SIL, reply on receipt (echo)"))?;
    outln!("{}", w.row("  from the actual send"))?;
    outln!("{}", p.row("  cycle start → send"))?;
    outln!("{}", ca.row("SIL, reply after the step (echo)"))?;
    outln!("{}", wa.row("  from the actual send"))?;
    outln!("{}", plant_cost.row("emulator: plant, one period"))?;
    let fmt = |r: Option<f64>| r.map_or("-".into(), |r| format!("{r:.3}"));
    let (r50, r99, r999) = (
        ratio(c.p50_us, b.p50_us),
        ratio(c.p99_us, b.p99_us),
        ratio(c.p999_us, b.p999_us),
    );
    let w99 = ratio(w.p99_us, b.p99_us);
    let (ra50, ra99, wa99) = (
        ratio(ca.p50_us, b.p50_us),
        ratio(ca.p99_us, b.p99_us),
        ratio(wa.p99_us, b.p99_us),
    );
    outln!(
        "ratio SIL (on receipt) / baseline: p50 {}, p99 {}, p99.9 {} (from the actual send: p99 {})",
        fmt(r50),
        fmt(r99),
        fmt(r999),
        fmt(w99)
    )?;
    outln!(
        "ratio SIL (after the step) / baseline: p50 {}, p99 {} (from the actual send: p99 {})",
        fmt(ra50),
        fmt(ra99),
        fmt(wa99)
    )?;
    outln!(
        "no reply within {} µs: baseline {base_no_reply}, on receipt {}, after the step {}; \
         overruns: baseline {base_overruns}, on receipt {}, after the step {}",
        wait_ns / 1000,
        on.no_reply,
        after.no_reply,
        on.overruns,
        after.overruns,
    )?;
    let doc = json!({
        "method": "one round trip per period on every row (the controller side is the executor \
                   of `resync run` in periodic mode), the three rows interleaved in blocks; \
                   baseline = bare UDP ping-pong; sil = the firmware ⇄ op5650-emu (lockstep, \
                   reply on receipt: answered at once, the plant advanced after the answer) \
                   measured by the firmware's link through the echo slot, from the cycle start; \
                   sil_after_step = the same with the emulator answering after advancing one \
                   period (the plant's compute inside the round trip)",
        "count": a.count,
        "blocks": blocks,
        "per_block": per_block,
        "warmup_per_block": warm,
        "rate_hz": a.rate_hz,
        "period_us": exec.period_us,
        "spin_us": spin.as_secs_f64() * 1e6,
        "reply_wait_us": wait_ns as f64 / 1e3,
        "cpu": a.cpu,
        "server_cpu": server_cpu,
        "priority": a.priority,
        "request_bytes": req_len,
        "response_bytes": resp_len,
        "loadavg_before": load_before,
        "loadavg_after": load_after,
        "machine": machine(),
        "rt": rt_base,
        "baseline": b,
        "baseline_no_reply_within_wait": base_no_reply,
        "baseline_overruns": base_overruns,
        "sil_reply": "on-receipt",
        "sil": c,
        "sil_from_send": w,
        "sil_cycle_start_to_send": p,
        "ratio_p50": r50,
        "ratio_p99": r99,
        "ratio_p999": r999,
        "ratio_p99_from_send": w99,
        "sil_run": on.run_json(),
        "sil_after_step": {
            "echo": ca,
            "from_send": wa,
            "cycle_start_to_send": Percentiles::of_hdr(&after.pre_send),
            "ratio_p50": ra50,
            "ratio_p99": ra99,
            "ratio_p99_from_send": wa99,
            "run": after.run_json(),
        },
        "per_block_p99_us": per_block_p99,
        "plant_period": plant_cost,
    });
    let path = a.out.join("rtt.json");
    std::fs::write(&path, serde_json::to_string_pretty(&doc)? + "\n")?;
    let png = a.out.join("rtt.png");
    plot_panels(
        &png,
        &[Panel {
            title: format!(
                "round trip on loopback, one per period at {} Hz, CPU {} ⇄ CPU {server_cpu}, {req_len} B / {resp_len} B",
                a.rate_hz, a.cpu
            ),
            x_label: "round trip [µs]",
            curves: vec![
                Curve {
                    label: format!("UDP ping-pong (p99 {:.1} µs)", b.p99_us),
                    bins: bin_hdr(&base),
                },
                Curve {
                    label: format!("SIL, reply on receipt, echo (p99 {:.1} µs)", c.p99_us),
                    bins: bin_hdr(&on.echo),
                },
                Curve {
                    label: format!("  from the actual send (p99 {:.1} µs)", w.p99_us),
                    bins: bin_hdr(&on.wire),
                },
                Curve {
                    label: format!("SIL, reply after the step, echo (p99 {:.1} µs)", ca.p99_us),
                    bins: bin_hdr(&after.echo),
                },
            ],
        }],
    )
    .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    eprintln!("wrote {} and {}", path.display(), png.display());
    Ok(())
}

/// Wall time of `Plant::advance(period)` + `measure`, the emulator's work per lockstep frame,
/// on `cpu` (after the plant's own settle).
fn plant_period_cost(s: &Scenario, cpu: usize, n: u64) -> anyhow::Result<Percentiles> {
    let params = s.plant.clone();
    let period = s.period_s();
    let h = std::thread::spawn(move || -> anyhow::Result<Histogram<u64>> {
        let _ = rtsys::apply(&RtRequest {
            priority: 70,
            mlockall: false,
            cpu: Some(cpu),
        });
        let mut plant = plant_model::Plant::new(&params)?;
        let mut m = vec![plant_model::DgMeasurement::default(); params.dg.len()];
        let mut h = new_hist();
        for i in 0..(n + n / 10) {
            let t0 = rtsys::monotonic_ns();
            plant.advance(period)?;
            plant.measure(&mut m);
            let t1 = rtsys::monotonic_ns();
            if i >= n / 10 {
                h.saturating_record((t1 - t0).max(1));
            }
        }
        Ok(h)
    });
    let h = h
        .join()
        .map_err(|_| anyhow::anyhow!("the plant timing thread panicked"))??;
    Ok(Percentiles::of_hdr(&h))
}
