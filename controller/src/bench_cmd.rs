//! `resync bench jitter` and `resync bench rtt`: timing benchmarks of the real loop, each beside
//! a baseline run in the same invocation (the machine is shared and noisy; only ratios taken
//! minutes apart on the same host mean anything). See `docs/timing.md` for the method.
//!
//! - **jitter**: the executor of `resync run` ([`executor::spawn_rt`], [`Executor`] in periodic
//!   mode, the same real-time requests) driving (1) an empty [`Cycle`] and (2) the full paper
//!   cycle — [`crate::hil_cmd::run_firmware_with`], the function `resync run` calls, with the
//!   real [`crate::firmware::FirmwareCycle`] exchanging UDP frames with an `op5650-emu` in
//!   realtime mode on the other core (as `resync sil` runs it) — and, with `--vs-cyclictest`,
//!   Debian's cyclictest with the same period, priority, core, mlockall and number of loops.
//!   Wake-up latency is `cycle start − deadline` for resync and cyclictest's own latency
//!   (`wake − programmed expiry`): the same quantity.
//! - **rtt**: the controller ⇄ `op5650-emu` round trip measured by the firmware itself through
//!   the plant's `echo_seq` slot, one round trip per period as in a real run: the firmware
//!   ([`crate::hil_cmd::run_firmware_with`], executor in periodic mode) against the emulator
//!   in lockstep answering each frame on receipt and advancing the plant after the answer
//!   ([`plant_model::emu::Reply::OnReceipt`], as an OP5650 answers from its own time step), and
//!   again answering after the advance ([`plant_model::emu::Reply::AfterStep`], the plant's
//!   compute inside the round trip); beside a bare UDP ping-pong of the same datagram sizes,
//!   paced the same way on the same cores, as the baseline.
//!
//! Results go to `DIR/jitter.json` / `DIR/rtt.json` and PNG histograms (log-scale counts).
//! This module is a measurement tool: it allocates and prints freely outside the timed loops;
//! inside them it does what the firmware does and nothing more (the probes below add one
//! atomic store per cycle).

use crate::executor::{self, Cycle, CycleControl, Executor, ExecutorConfig, MonotonicClock, Tick};
use crate::firmware::{Clocking, MAX_VALUES};
use crate::hil_cmd::{run_firmware_with, RunSetup};
use crate::rtsys::{self, RtReport, RtRequest};
use crate::scenario::{Overrides, Scenario};
use crate::watchdog::WatchdogConfig;
use anyhow::Context;
use hdrhistogram::Histogram;
use hil_bridge::link::{LinkConfig, LinkStats, SendOutcome, Transport};
use hil_bridge::signals::{echoed_seq, SignalMap};
use hil_bridge::wire::{Format, Header};
use plotters::prelude::*;
use serde::Serialize;
use serde_json::json;
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

#[derive(clap::Args, Clone, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub what: BenchWhat,
}

#[derive(clap::Subcommand, Clone, Debug)]
pub enum BenchWhat {
    /// Wake-up latency, compute time and period jitter of the executor (empty cycle and the
    /// full paper cycle against op5650-emu), optionally beside cyclictest
    Jitter(JitterArgs),
    /// Controller ⇄ op5650-emu round trip through the echo slots, beside a bare UDP ping-pong
    Rtt(RttArgs),
    /// The law's tolerance map: delay × loss × jitter through the deterministic actuation link,
    /// heat maps of freq_dev_max and the worst v_od excursion, delay-aware and earlier law
    Tolerance(crate::tolerance::ToleranceArgs),
}

#[derive(clap::Args, Clone, Debug)]
pub struct JitterArgs {
    /// Loop period, µs (the full cycle needs a whole multiple of the plant step, 50 µs).
    #[arg(long, default_value_t = 1000)]
    pub period_us: u32,
    /// Length of each measured run, s (empty cycle, full cycle, cyclictest: one after another).
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// Keep CPUs busy during the runs (SCHED_OTHER busy loops, started and stopped here).
    /// Default: every CPU but the measured one; see --load-cpus.
    #[arg(long)]
    pub load: bool,
    /// With --load: which CPUs to keep busy (e.g. `0` for the measured core itself).
    #[arg(long, value_delimiter = ',')]
    pub load_cpus: Option<Vec<usize>>,
    /// Also run cyclictest (rt-tests; installed with apt-get when missing) with the same
    /// period, priority, core and number of loops, and print the ratios.
    #[arg(long)]
    pub vs_cyclictest: bool,
    /// The measured core (the emulator of the full cycle runs on another one).
    #[arg(long, default_value_t = 0)]
    pub cpu: usize,
    /// SCHED_FIFO priority (0 = SCHED_OTHER), for resync and cyclictest alike.
    #[arg(long, default_value_t = 80)]
    pub priority: u8,
    /// Spin window before each deadline, µs (default: the executor's own rule).
    #[arg(long)]
    pub spin_us: Option<u32>,
    /// Skip the full paper cycle (empty cycle and cyclictest only).
    #[arg(long)]
    pub no_full: bool,
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
}

#[derive(clap::Args, Clone, Debug)]
pub struct RttArgs {
    /// Round trips measured on each row (each block after a warm-up of 10 %).
    #[arg(long, default_value_t = 10_000)]
    pub count: u64,
    /// Length of a block, s: the three rows (ping-pong, reply on receipt, reply after the
    /// step) run interleaved, a block of each in turn, so a change of load on a shared machine
    /// hits all three alike. Each SIL block is a fresh firmware run whose first tenth (the
    /// start-up) is dropped; much shorter blocks than 2 s leave start-up effects in.
    #[arg(long, default_value_t = 2.0)]
    pub block_s: f64,
    /// Exchange rate, Hz: every row makes one round trip per period of 1/rate, and the
    /// emulator advances 1/rate of plant time per frame (after its answer, or before it in the
    /// after-step row).
    #[arg(long, default_value_t = 1000.0)]
    pub rate_hz: f64,
    /// The controller's core (the emulator and the ping-pong server run on another one).
    #[arg(long, default_value_t = 0)]
    pub cpu: usize,
    #[arg(long, default_value_t = 80)]
    pub priority: u8,
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
}

/// `resync bench …`.
pub fn run(a: &BenchArgs) -> anyhow::Result<()> {
    match &a.what {
        BenchWhat::Jitter(j) => jitter(j),
        BenchWhat::Rtt(r) => rtt(r),
        BenchWhat::Tolerance(t) => crate::tolerance::run(t),
    }
}

// ---------------------------------------------------------------------------------------------
// Statistics

/// The figures of one latency distribution, µs.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Percentiles {
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    pub samples: u64,
}

impl Percentiles {
    fn of_hdr(h: &Histogram<u64>) -> Percentiles {
        let us = |q: f64| {
            if h.is_empty() {
                0.0
            } else {
                h.value_at_quantile(q) as f64 / 1e3
            }
        };
        Percentiles {
            p50_us: us(0.5),
            p99_us: us(0.99),
            p999_us: us(0.999),
            max_us: h.max() as f64 / 1e3,
            samples: h.len(),
        }
    }

    fn row(&self, name: &str) -> String {
        format!(
            "{name:<34} {:>9.2} {:>9.2} {:>9.2} {:>9.1} {:>9}",
            self.p50_us, self.p99_us, self.p999_us, self.max_us, self.samples
        )
    }
}

fn header_row(title: &str) -> String {
    format!(
        "{title:<34} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "p50 µs", "p99 µs", "p99.9 µs", "max µs", "samples"
    )
}

fn new_hist() -> Histogram<u64> {
    // 1 ns .. 10 s, 3 significant digits (0.1 % resolution).
    Histogram::new_with_bounds(1, 10_000_000_000, 3).expect("static bounds")
}

/// a / b, or None when b is 0 (JSON null).
fn ratio(a: f64, b: f64) -> Option<f64> {
    (b > 0.0 && a.is_finite() && b.is_finite()).then(|| a / b)
}

/// A fixed-capacity sample buffer written by the RT thread (one relaxed store per sample, no
/// allocation, no lock) and read after the run.
struct Samples {
    v: Box<[AtomicU64]>,
    n: AtomicUsize,
}

impl Samples {
    fn new(cap: usize) -> Arc<Samples> {
        Arc::new(Samples {
            v: (0..cap).map(|_| AtomicU64::new(0)).collect(),
            n: AtomicUsize::new(0),
        })
    }

    #[inline]
    fn push(&self, x: u64) {
        let i = self.n.fetch_add(1, Ordering::Relaxed);
        if let Some(s) = self.v.get(i) {
            s.store(x, Ordering::Relaxed);
        }
    }

    fn to_vec(&self) -> Vec<u64> {
        let n = self.n.load(Ordering::Acquire).min(self.v.len());
        self.v[..n]
            .iter()
            .map(|a| a.load(Ordering::Relaxed))
            .collect()
    }
}

/// A [`Transport`] around the firmware's link that records, per received frame, the round trip
/// the link measured from `echo_seq` (from the cycle start the firmware hands it to the clock
/// read that began the successful poll), the round trip from the moment of the actual send (a
/// clock read just before the send, to one just after the receive that returned the reply),
/// the delay between the cycle start and that send, and the time between successive receive
/// calls (in periodic mode: between successive cycle starts).
///
/// With `await_reply_ns` (paced runs, the firmware in periodic mode) it also polls the link
/// after each send, for at most that long, so the reply is seen when it lands rather than at
/// the next cycle start; the frame so taken is held and handed to the firmware at its next
/// receive, as if it had been read there. The firmware's own path is unchanged apart from
/// that early read. A few clock reads and relaxed stores per frame; no allocation, no lock.
struct Probe<L: Transport> {
    inner: L,
    rec: Arc<ProbeSamples>,
    record_starts: bool,
    echo_slot: Option<usize>,
    /// Clock at the actual send, by `seq % 64`.
    sent_at: [(u32, u64); 64],
    rtt_seen: u64,
    prev: u64,
    /// Poll for the reply after each send for at most this long [ns]; `None`: do not wait.
    await_reply_ns: Option<u64>,
    /// The reply taken while waiting, not yet handed to the firmware.
    held: Option<Header>,
    /// Its values (capacity [`MAX_VALUES`]; emptied only while the wait writes into it).
    held_values: Box<[f64]>,
    /// Peer restarts as of the firmware's last receive, so one seen while waiting shows in the
    /// receive that hands the frame over (where the firmware compares before and after).
    restarts: u64,
}

struct ProbeSamples {
    /// The firmware's own echo round trip (link statistics).
    rtt: Arc<Samples>,
    /// Actual send → reply seen.
    wire: Arc<Samples>,
    /// Cycle start → actual send.
    pre_send: Arc<Samples>,
    /// Between successive receive calls.
    starts: Arc<Samples>,
    /// Waits after a send that ended without a reply (`await_reply_ns` passed).
    no_reply: AtomicU64,
}

impl ProbeSamples {
    fn new(cap: usize, starts: bool) -> Arc<ProbeSamples> {
        Arc::new(ProbeSamples {
            rtt: Samples::new(cap),
            wire: Samples::new(cap),
            pre_send: Samples::new(cap),
            starts: Samples::new(if starts { cap } else { 0 }),
            no_reply: AtomicU64::new(0),
        })
    }
}

impl<L: Transport> Probe<L> {
    fn new(
        inner: L,
        rec: Arc<ProbeSamples>,
        record_starts: bool,
        echo_slot: Option<usize>,
        await_reply_ns: Option<u64>,
    ) -> Self {
        let restarts = inner.peer_restarts();
        Probe {
            inner,
            rec,
            record_starts,
            echo_slot,
            sent_at: [(u32::MAX, 0); 64],
            rtt_seen: 0,
            prev: 0,
            await_reply_ns,
            held: None,
            held_values: vec![0.0; MAX_VALUES].into_boxed_slice(),
            restarts,
        }
    }

    /// One poll of the link; records the round trips of a reply it returns. O(datagrams
    /// queued), no allocation.
    fn take(&mut self, now_ns: u64, values: &mut [f64]) -> Option<Header> {
        let h = self.inner.recv_latest(now_ns, values)?;
        let seen = rtsys::monotonic_ns();
        let r = self.inner.stats().rtt;
        if r.samples != self.rtt_seen {
            self.rtt_seen = r.samples;
            self.rec.rtt.push(r.last_ns);
            if let Some(e) = self
                .echo_slot
                .and_then(|i| values.get(i))
                .and_then(|v| echoed_seq(*v))
            {
                let (seq, t) = self.sent_at[e as usize % 64];
                if seq == e {
                    self.rec.wire.push(seen.saturating_sub(t));
                }
            }
        }
        Some(h)
    }

    /// Polls (spinning) until a reply is taken into `held` or `wait_ns` after `from` passed.
    fn await_reply(&mut self, from: u64, wait_ns: u64) {
        let mut buf = std::mem::take(&mut self.held_values);
        let limit = from.saturating_add(wait_ns);
        loop {
            let now = rtsys::monotonic_ns();
            if let Some(h) = self.take(now, &mut buf) {
                self.held = Some(h);
                break;
            }
            if now >= limit {
                self.rec.no_reply.fetch_add(1, Ordering::Relaxed);
                break;
            }
            std::hint::spin_loop();
        }
        self.held_values = buf;
    }
}

impl<L: Transport> Transport for Probe<L> {
    fn recv_latest(&mut self, now_ns: u64, values: &mut [f64]) -> Option<Header> {
        if self.record_starts {
            if self.prev != 0 {
                self.rec.starts.push(now_ns.saturating_sub(self.prev));
            }
            self.prev = now_ns;
        }
        let h = match self.take(now_ns, values) {
            // Newer than a held reply, which is then superseded.
            Some(h) => {
                self.held = None;
                Some(h)
            }
            None => self.held.take().inspect(|h| {
                let n = h.count.min(values.len()).min(self.held_values.len());
                values[..n].copy_from_slice(&self.held_values[..n]);
            }),
        };
        self.restarts = self.inner.peer_restarts();
        h
    }
    fn send_at(&mut self, seq: u32, values: &[f64], now_ns: u64) -> SendOutcome {
        let t = rtsys::monotonic_ns();
        self.sent_at[seq as usize % 64] = (seq, t);
        self.rec.pre_send.push(t.saturating_sub(now_ns));
        let out = self.inner.send_at(seq, values, now_ns);
        if let (Some(wait), SendOutcome::Sent(_)) = (self.await_reply_ns, &out) {
            self.await_reply(t, wait);
        }
        out
    }
    fn stats(&self) -> LinkStats {
        self.inner.stats()
    }
    fn peer_restarts(&self) -> u64 {
        self.restarts
    }
    fn format(&self) -> Format {
        self.inner.format()
    }
}

// ---------------------------------------------------------------------------------------------
// The machine

fn read_trim(p: &str) -> Option<String> {
    std::fs::read_to_string(p).ok().map(|s| s.trim().to_owned())
}

fn loadavg() -> String {
    read_trim("/proc/loadavg").unwrap_or_default()
}

fn machine() -> serde_json::Value {
    let version = read_trim("/proc/sys/kernel/version").unwrap_or_default();
    let preempt = read_trim("/sys/kernel/debug/sched/preempt").unwrap_or_else(|| {
        if read_trim("/sys/kernel/realtime").as_deref() == Some("1")
            || version.contains("PREEMPT_RT")
        {
            "PREEMPT_RT".into()
        } else if version.contains("PREEMPT_DYNAMIC") {
            "PREEMPT_DYNAMIC".into()
        } else if version.contains("PREEMPT") {
            "PREEMPT".into()
        } else {
            "unknown".into()
        }
    });
    let cpus = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(0);
    let governor = read_trim("/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor")
        .unwrap_or_else(|| "none (no cpufreq: a VM)".into());
    json!({
        "kernel": read_trim("/proc/sys/kernel/osrelease").unwrap_or_default(),
        "version": version,
        "preemption": preempt,
        "cpus": cpus,
        "governor": governor,
        "isolcpus": read_trim("/sys/devices/system/cpu/isolated").unwrap_or_default(),
        "nohz_full": read_trim("/sys/devices/system/cpu/nohz_full").unwrap_or_default(),
        "sched_rt_runtime_us": read_trim("/proc/sys/kernel/sched_rt_runtime_us"),
    })
}

// ---------------------------------------------------------------------------------------------
// Load

/// SCHED_OTHER busy loops pinned to `cpus`, stopped on drop.
struct Load {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
    cpus: Vec<usize>,
}

impl Load {
    fn start(cpus: &[usize]) -> anyhow::Result<Load> {
        let stop = Arc::new(AtomicBool::new(false));
        let mut threads = Vec::new();
        for &cpu in cpus {
            let stop = stop.clone();
            threads.push(
                std::thread::Builder::new()
                    .name(format!("bench-load-{cpu}"))
                    .spawn(move || {
                        let r = rtsys::apply(&RtRequest {
                            priority: 0,
                            mlockall: false,
                            cpu: Some(cpu),
                        });
                        if r.affinity.is_refused() {
                            eprintln!("load: pinning to CPU {cpu} {}", r.affinity);
                        }
                        let mut x = 1u64;
                        while !stop.load(Ordering::Relaxed) {
                            for _ in 0..1000 {
                                x = std::hint::black_box(x.wrapping_mul(6364136223846793005) + 1);
                            }
                        }
                    })?,
            );
        }
        Ok(Load {
            stop,
            threads,
            cpus: cpus.to_vec(),
        })
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

// ---------------------------------------------------------------------------------------------
// jitter

/// What one executor run with the empty cycle measured.
struct EmptyRun {
    rt: RtReport,
    wake: Histogram<u64>,
    compute: Percentiles,
    jitter: Percentiles,
    jitter_hist: Histogram<u64>,
    overruns: u64,
    max_skipped: u64,
    bursts: Bursts,
    spin_us: f64,
}

/// Catch-up bursts: cycles that started less than half a period after the previous one. After
/// a late start the next on-time start is naturally closer than a period (one such interval);
/// a burst — the loop running missed deadlines back to back — is two or more in a row.
#[derive(Clone, Copy, Debug, Serialize)]
struct Bursts {
    short_intervals: u64,
    longest_run_of_short: u64,
    min_interval_us: f64,
    max_interval_us: f64,
}

impl Bursts {
    fn of(intervals: &[u64], period_ns: u64) -> Bursts {
        let (mut short, mut run, mut longest) = (0, 0, 0);
        for &d in intervals {
            if d < period_ns / 2 {
                short += 1;
                run += 1;
                longest = longest.max(run);
            } else {
                run = 0;
            }
        }
        Bursts {
            short_intervals: short,
            longest_run_of_short: longest,
            min_interval_us: intervals.iter().copied().min().unwrap_or(0) as f64 / 1e3,
            max_interval_us: intervals.iter().copied().max().unwrap_or(0) as f64 / 1e3,
        }
    }
}

fn exec_config(a: &JitterArgs) -> ExecutorConfig {
    ExecutorConfig {
        period_us: a.period_us,
        spin_us: a.spin_us,
        priority: a.priority,
        cpu: Some(a.cpu),
        ..ExecutorConfig::default()
    }
}

/// The empty cycle: the executor exactly as `resync run` builds it, a trivial cycle that only
/// counts. A warm-up run of 0.2 s (at most 1000 cycles) on the same thread comes first and is
/// discarded.
fn run_empty(a: &JitterArgs, cycles: u64) -> anyhow::Result<EmptyRun> {
    let cfg = exec_config(a);
    let timing = cfg.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    let period = timing.period.0;
    let warm = (200_000_000 / period).clamp(10, 1000);
    let h = executor::spawn_rt("resync-bench-rt", cfg.rt_request(), move |rt| {
        let timing = timing.for_rt(&rt);
        let stop = AtomicBool::new(false);
        let mut ex = Executor::with_timing(timing, MonotonicClock);
        let mut n = 0u64;
        let mut warm_cycle = |_: &Tick| {
            n += 1;
            if n >= warm {
                CycleControl::Stop
            } else {
                CycleControl::Continue
            }
        };
        ex.run_periodic(&mut warm_cycle, &stop);
        let mut ex = Executor::with_timing(timing, MonotonicClock);
        let (mut n, mut max_skipped, mut prev) = (0u64, 0u64, 0u64);
        // Pre-sized: pushing never allocates inside the loop.
        let mut starts: Vec<u64> = Vec::with_capacity(cycles as usize + 1);
        let mut cycle = |t: &Tick| {
            n += 1;
            max_skipped = max_skipped.max(t.skipped);
            if prev != 0 && starts.len() < starts.capacity() {
                starts.push(t.woke.0.saturating_sub(prev));
            }
            prev = t.woke.0;
            if n >= cycles {
                CycleControl::Stop
            } else {
                CycleControl::Continue
            }
        };
        ex.run_periodic(&mut cycle as &mut dyn Cycle, &stop);
        let s = ex.stats().clone();
        (rt, s, max_skipped, starts, timing.spin)
    })?;
    let (rt, s, max_skipped, starts, spin) = h
        .join()
        .map_err(|_| anyhow::anyhow!("the RT thread panicked"))?;
    Ok(EmptyRun {
        rt,
        wake: s.wake_histogram().clone(),
        compute: Percentiles::of_hdr(s.compute_histogram()),
        jitter: Percentiles::of_hdr(s.jitter_histogram()),
        jitter_hist: s.jitter_histogram().clone(),
        overruns: s.overruns(),
        max_skipped,
        bursts: Bursts::of(&starts, period),
        spin_us: spin.as_us_f64(),
    })
}

/// Two free loopback UDP ports.
fn free_ports() -> std::io::Result<(SocketAddr, SocketAddr)> {
    let a = UdpSocket::bind("127.0.0.1:0")?;
    let b = UdpSocket::bind("127.0.0.1:0")?;
    Ok((a.local_addr()?, b.local_addr()?))
}

/// The other core of a two-core machine (or the next one).
fn other_cpu(cpu: usize) -> usize {
    let n = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(2);
    if n <= 1 {
        cpu
    } else {
        (cpu + 1) % n
    }
}

/// The paper scenario at `rate_hz` for `duration_s`.
fn paper_at(rate_hz: f64, duration_s: f64) -> anyhow::Result<Scenario> {
    Ok(Scenario::paper().with(&Overrides {
        rate_hz: Some(rate_hz),
        duration_s: Some(duration_s),
        ..Default::default()
    })?)
}

/// One SIL run of the real firmware path, the executor in periodic mode (as `resync run` runs
/// by default), against an in-process `op5650-emu` pinned to `emu_cpu` (SCHED_FIFO 70, as
/// `resync sil`), through a [`Probe`].
struct SilRun {
    summary: crate::report::Summary,
    rtt: Vec<u64>,
    wire: Vec<u64>,
    pre_send: Vec<u64>,
    starts: Vec<u64>,
    /// Waits for a reply that ended without one.
    no_reply: u64,
    emu: serde_json::Value,
}

/// `emu` sets the emulator's pacing and reply on top of the scenario's plant, attack and
/// period; `await_reply_ns` is the [`Probe`]'s wait for each reply (`None`: none).
fn run_sil_probed(
    s: &Scenario,
    emu: impl FnOnce(&mut plant_model::emu::EmuConfig),
    executor: ExecutorConfig,
    emu_cpu: usize,
    out: &Path,
    record_starts: bool,
    await_reply_ns: Option<u64>,
) -> anyhow::Result<SilRun> {
    let (ctrl_addr, emu_addr) = free_ports()?;
    let mut emu_cfg = plant_model::emu::EmuConfig::new(
        s.plant.clone(),
        LinkConfig::new(emu_addr, ctrl_addr, Format::OpalAsyncIp),
    );
    emu_cfg.attack = s.attack.clone();
    emu_cfg.period_s = s.period_s();
    emu(&mut emu_cfg);
    let emulator = plant_model::emu::Emulator::open(&emu_cfg)?;
    let emu_stop = Arc::new(AtomicBool::new(false));
    let emu_stop2 = emu_stop.clone();
    let emu = std::thread::Builder::new()
        .name("op5650-emu".into())
        .spawn(move || {
            let _ = rtsys::apply(&RtRequest {
                priority: 70,
                mlockall: false,
                cpu: Some(emu_cpu),
            });
            emulator.run(&emu_stop2)
        })?;
    let cap = (s.steps() as usize)
        .saturating_mul(2)
        .clamp(1024, 20_000_000);
    let rec = ProbeSamples::new(cap, record_starts);
    let echo_slot =
        SignalMap::plant_to_controller_default(s.graph.followers.len()).slot_of("echo_seq");
    let setup = RunSetup {
        link: LinkConfig::new(ctrl_addr, emu_addr, Format::OpalAsyncIp),
        executor,
        watchdog: WatchdogConfig::default(),
        clocking: Clocking::Periodic,
        out: out.to_path_buf(),
        steps: s.steps(),
    };
    if emu_cfg.mode == plant_model::emu::EmuMode::Realtime {
        std::thread::sleep(Duration::from_millis(20));
    }
    let rec2 = rec.clone();
    let result = run_firmware_with(s, setup, rtsys::shutdown_flag(), move |link| {
        Probe::new(link, rec2, record_starts, echo_slot, await_reply_ns)
    });
    emu_stop.store(true, Ordering::SeqCst);
    let emu_report = emu
        .join()
        .map_err(|_| anyhow::anyhow!("the emulator thread panicked"))?;
    let result = result?;
    Ok(SilRun {
        summary: result.summary,
        rtt: rec.rtt.to_vec(),
        wire: rec.wire.to_vec(),
        pre_send: rec.pre_send.to_vec(),
        starts: rec.starts.to_vec(),
        no_reply: rec.no_reply.load(Ordering::Relaxed),
        emu: json!({
            "periods": emu_report.periods,
            "overruns": emu_report.overruns,
            "max_late_us": emu_report.max_late_ns as f64 / 1e3,
            "frames_received": emu_report.frames_received,
            "duplicates_replied": emu_report.duplicates_replied,
        }),
    })
}

/// cyclictest's result: its latency histogram (1 µs buckets) and summary.
struct CyclicRun {
    /// (latency µs, count)
    buckets: Vec<(u64, u64)>,
    stats: Percentiles,
    cmdline: String,
}

/// Finds cyclictest, installing Debian's rt-tests when it is missing. Err: why it cannot run.
fn ensure_cyclictest() -> Result<(), String> {
    let present = || {
        Command::new("cyclictest")
            .arg("--help")
            .output()
            .map(|_| ())
            .is_ok()
    };
    if present() {
        return Ok(());
    }
    eprintln!("cyclictest not found: installing Debian's rt-tests (apt-get install -y rt-tests)");
    // SAFETY: plain syscall without arguments.
    if unsafe { libc::geteuid() } != 0 {
        return Err(
            "cyclictest is not installed and installing rt-tests needs root \
                    (run `sudo apt-get install rt-tests` once)"
                .into(),
        );
    }
    let install = || {
        Command::new("apt-get")
            .args(["install", "-y", "-qq", "rt-tests"])
            .status()
            .map(|s| s.success())
            .unwrap_or(false)
    };
    if !install() {
        eprintln!("apt-get install failed; running apt-get update and retrying");
        let _ = Command::new("apt-get").args(["update", "-qq"]).status();
        if !install() {
            return Err(
                "apt-get install -y rt-tests failed (no apt-get, no network or no \
                        Debian registry): install cyclictest by hand"
                    .into(),
            );
        }
    }
    if present() {
        eprintln!("rt-tests installed");
        Ok(())
    } else {
        Err("rt-tests installed but no cyclictest on PATH".into())
    }
}

/// Runs cyclictest for `loops` cycles with the same period, priority, core and mlockall.
fn run_cyclictest(a: &JitterArgs, loops: u64, out: &Path) -> Result<CyclicRun, String> {
    ensure_cyclictest()?;
    let json_path = out.join("cyclictest.json");
    let hist_max_us = 100_000u64.max(u64::from(a.period_us) * 10);
    let args: Vec<String> = vec![
        "-m".into(),
        "-p".into(),
        a.priority.to_string(),
        "-a".into(),
        a.cpu.to_string(),
        "-t".into(),
        "1".into(),
        "-i".into(),
        a.period_us.to_string(),
        "-l".into(),
        loops.to_string(),
        "-q".into(),
        "-h".into(),
        hist_max_us.to_string(),
        format!("--json={}", json_path.display()),
    ];
    let cmdline = format!("cyclictest {}", args.join(" "));
    let output = Command::new("cyclictest")
        .args(&args)
        .output()
        .map_err(|e| format!("{cmdline}: {e}"))?;
    if !output.status.success() {
        return Err(format!(
            "{cmdline} failed ({}): {}",
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        ));
    }
    let text = std::fs::read_to_string(&json_path).map_err(|e| format!("{json_path:?}: {e}"))?;
    parse_cyclictest_json(&text)
        .map(|(buckets, stats)| CyclicRun {
            buckets,
            stats,
            cmdline,
        })
        .ok_or_else(|| format!("{json_path:?}: not the JSON cyclictest 2.x writes"))
}

/// Parses cyclictest's `--json` file (thread 0): the histogram (µs → count) and `cycles`,
/// `max`. Percentiles are bucket values (1 µs resolution, rounded down as cyclictest counts);
/// latencies above the histogram's range count at `max`.
pub fn parse_cyclictest_json(text: &str) -> Option<(Vec<(u64, u64)>, Percentiles)> {
    let v: serde_json::Value = serde_json::from_str(text).ok()?;
    let t = v.get("thread")?.get("0")?;
    let mut buckets: Vec<(u64, u64)> = t
        .get("histogram")?
        .as_object()?
        .iter()
        .filter_map(|(k, c)| Some((k.parse().ok()?, c.as_u64()?)))
        .collect();
    buckets.sort_unstable();
    let cycles = t.get("cycles")?.as_u64()?;
    let max = t.get("max")?.as_f64()?;
    let at = |q: f64| {
        let want = (q * cycles as f64).ceil() as u64;
        let mut cum = 0;
        for &(v, c) in &buckets {
            cum += c;
            if cum >= want.max(1) {
                return v as f64;
            }
        }
        max
    };
    Some((
        buckets.clone(),
        Percentiles {
            p50_us: at(0.5),
            p99_us: at(0.99),
            p999_us: at(0.999),
            max_us: max,
            samples: cycles,
        },
    ))
}

/// `resync bench jitter`.
pub fn jitter(a: &JitterArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.duration.is_finite() && a.duration > 0.0,
        "--duration must be positive"
    );
    anyhow::ensure!(a.period_us > 0, "--period-us must be positive");
    rtsys::install_shutdown_signals()?;
    std::fs::create_dir_all(&a.out)?;
    let cycles = ((a.duration * 1e6 / f64::from(a.period_us)).round() as u64).max(10);
    let load_before = loadavg();
    let load = if a.load {
        let cpus = a.load_cpus.clone().unwrap_or_else(|| {
            let n = std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(2);
            (0..n).filter(|&c| c != a.cpu).collect()
        });
        eprintln!("load: busy loops on CPU {cpus:?}");
        Some(Load::start(&cpus)?)
    } else {
        None
    };
    let load_cpus = load.as_ref().map(|l| l.cpus.clone());

    eprintln!(
        "empty cycle: {cycles} cycles of {} µs on CPU {}",
        a.period_us, a.cpu
    );
    let empty = run_empty(a, cycles)?;
    eprintln!("real-time: {}", empty.rt);
    let wake = Percentiles::of_hdr(&empty.wake);

    let full = if a.no_full {
        None
    } else {
        eprintln!(
            "full paper cycle: firmware ⇄ op5650-emu (realtime, CPU {})",
            other_cpu(a.cpu)
        );
        let rate = 1e6 / f64::from(a.period_us);
        let s = paper_at(rate, cycles as f64 / rate).context("the full cycle's scenario")?;
        let run = run_sil_probed(
            &s,
            |c| c.mode = plant_model::emu::EmuMode::Realtime,
            exec_config(a),
            other_cpu(a.cpu),
            &a.out.join("full-cycle"),
            true,
            None,
        )?;
        Some(run)
    };

    let cyclic = if a.vs_cyclictest {
        eprintln!(
            "cyclictest: {cycles} loops of {} µs on CPU {}",
            a.period_us, a.cpu
        );
        Some(run_cyclictest(a, cycles, &a.out))
    } else {
        None
    };
    drop(load);
    let load_after = loadavg();

    // Report.
    let full_json = full.as_ref().map(|f| full_json(f, a.period_us));
    let mut lines = vec![header_row("wake-up latency (start − deadline)")];
    lines.push(wake.row("resync, empty cycle"));
    if let Some(f) = &full {
        if let Some(t) = &f.summary.timing {
            let g = |k: &str| t.get(k).and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
            lines.push(format!(
                "{:<34} {:>9.2} {:>9.2} {:>9.2} {:>9.1} {:>9}",
                "resync, full paper cycle",
                g("wake_p50_us"),
                g("wake_p99_us"),
                g("wake_p999_us"),
                g("wake_max_us"),
                t.get("cycles").and_then(|v| v.as_u64()).unwrap_or(0)
            ));
        }
    }
    let (cyclic_json, cyclic_err) = match &cyclic {
        Some(Ok(c)) => {
            lines.push(c.stats.row("cyclictest"));
            (Some(c.stats), None)
        }
        Some(Err(e)) => {
            eprintln!("cyclictest could not run: {e}");
            (None, Some(e.clone()))
        }
        None => (None, None),
    };
    let full_p99 = full_json
        .as_ref()
        .and_then(|j| j["wake"]["p99_us"].as_f64())
        .unwrap_or(f64::NAN);
    let ratio_p99 = cyclic_json.and_then(|c| ratio(wake.p99_us, c.p99_us));
    let ratio_p999 = cyclic_json.and_then(|c| ratio(wake.p999_us, c.p999_us));
    let ratio_p99_full = cyclic_json.and_then(|c| ratio(full_p99, c.p99_us));
    lines.push(String::new());
    lines.push(header_row("resync, empty cycle"));
    lines.push(empty.compute.row("compute time"));
    lines.push(empty.jitter.row("period jitter"));
    let b = &empty.bursts;
    lines.push(format!(
        "overruns {}, largest skip {}; start intervals {:.2} ..= {:.1} µs (period {} µs); \
         short (< period/2) {}, longest run of short {} (≥ 2 = a burst)",
        empty.overruns,
        empty.max_skipped,
        b.min_interval_us,
        b.max_interval_us,
        a.period_us,
        b.short_intervals,
        b.longest_run_of_short
    ));
    if let Some(j) = &full_json {
        lines.push(String::new());
        lines.push(format!(
            "full paper cycle: compute p99 {:.2} µs, max {:.1} µs; period jitter p99 {:.2} µs; \
             overruns {}; start intervals {:.2} ..= {:.1} µs; short {}, longest run of short {}",
            j["compute"]["p99_us"].as_f64().unwrap_or(f64::NAN),
            j["compute"]["max_us"].as_f64().unwrap_or(f64::NAN),
            j["jitter"]["p99_us"].as_f64().unwrap_or(f64::NAN),
            j["overruns"],
            j["bursts"]["min_interval_us"].as_f64().unwrap_or(f64::NAN),
            j["bursts"]["max_interval_us"].as_f64().unwrap_or(f64::NAN),
            j["bursts"]["short_intervals"],
            j["bursts"]["longest_run_of_short"],
        ));
    }
    if let Some(r) = ratio_p99 {
        lines.push(format!(
            "ratio resync/cyclictest: p99 {r:.3}, p99.9 {}, full-cycle p99 {}",
            ratio_p999.map_or("-".into(), |r| format!("{r:.3}")),
            ratio_p99_full.map_or("-".into(), |r| format!("{r:.3}")),
        ));
    }
    for l in &lines {
        println!("{l}");
    }

    let doc = json!({
        "period_us": a.period_us,
        "duration_s": a.duration,
        "cycles_requested": cycles,
        "cpu": a.cpu,
        "priority": a.priority,
        "spin_us": empty.spin_us,
        "load_cpus": load_cpus,
        "loadavg_before": load_before,
        "loadavg_after": load_after,
        "machine": machine(),
        "rt": empty.rt,
        "resync": {
            "p50_us": wake.p50_us, "p99_us": wake.p99_us, "p999_us": wake.p999_us,
            "max_us": wake.max_us, "samples": wake.samples,
            "compute": empty.compute,
            "jitter": empty.jitter,
            "overruns": empty.overruns,
            "max_skipped": empty.max_skipped,
            "bursts": empty.bursts,
        },
        "resync_full": full_json,
        "cyclictest": cyclic_json,
        "cyclictest_cmdline": cyclic.as_ref().and_then(|c| c.as_ref().ok()).map(|c| c.cmdline.clone()),
        "cyclictest_error": cyclic_err,
        "ratio_p99": ratio_p99,
        "ratio_p999": ratio_p999,
        "ratio_p99_full": ratio_p99_full,
    });
    let path = a.out.join("jitter.json");
    std::fs::write(&path, serde_json::to_string_pretty(&doc)? + "\n")?;
    let ct = cyclic.as_ref().and_then(|c| c.as_ref().ok());
    let mut wake_curves = vec![Curve {
        label: format!("resync, empty cycle (p99 {:.2} µs)", wake.p99_us),
        bins: bin_hdr(&empty.wake),
    }];
    if let Some(c) = ct {
        wake_curves.push(Curve {
            label: format!("cyclictest (p99 {:.0} µs)", c.stats.p99_us),
            bins: bin_us_buckets(&c.buckets),
        });
    }
    let mut jitter_curves = vec![Curve {
        label: format!("resync, empty cycle (p99 {:.2} µs)", empty.jitter.p99_us),
        bins: bin_hdr(&empty.jitter_hist),
    }];
    if let Some(f) = &full {
        let h = hist_of(&interval_errors(&f.starts, a.period_us));
        jitter_curves.push(Curve {
            label: format!(
                "resync, full paper cycle (p99 {:.2} µs)",
                Percentiles::of_hdr(&h).p99_us
            ),
            bins: bin_hdr(&h),
        });
    }
    let png = a.out.join("jitter.png");
    let load_txt = load_cpus
        .as_ref()
        .map_or(", no added load".to_string(), |c| {
            format!(", load on CPU {c:?}")
        });
    plot_panels(
        &png,
        &[
            Panel {
                title: format!(
                    "wake-up latency (start − deadline), {} µs period, CPU {}, FIFO {}{load_txt}",
                    a.period_us, a.cpu, a.priority
                ),
                x_label: "latency [µs]",
                curves: wake_curves,
            },
            Panel {
                title: "period jitter |start interval − n·period|".into(),
                x_label: "jitter [µs]",
                curves: jitter_curves,
            },
        ],
    )
    .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    eprintln!("wrote {} and {}", path.display(), png.display());
    Ok(())
}

/// |interval − n·period| for start intervals (n = the whole number of periods nearest).
fn interval_errors(starts: &[u64], period_us: u32) -> Vec<u64> {
    let p = u64::from(period_us) * 1000;
    starts
        .iter()
        .map(|&d| {
            let n = ((d + p / 2) / p).max(1);
            d.abs_diff(n * p)
        })
        .collect()
}

fn hist_of(v: &[u64]) -> Histogram<u64> {
    let mut h = new_hist();
    for &x in v {
        h.saturating_record(x.max(1));
    }
    h
}

fn full_json(f: &SilRun, period_us: u32) -> serde_json::Value {
    let t = f.summary.timing.clone().unwrap_or_default();
    let g = |k: &str| t.get(k).cloned().unwrap_or(serde_json::Value::Null);
    let jit = Percentiles::of_hdr(&hist_of(&interval_errors(&f.starts, period_us)));
    let bursts = Bursts::of(&f.starts, u64::from(period_us) * 1000);
    json!({
        "wake": {
            "p50_us": g("wake_p50_us"), "p99_us": g("wake_p99_us"),
            "p999_us": g("wake_p999_us"), "max_us": g("wake_max_us"), "samples": g("cycles"),
        },
        "compute": { "p99_us": g("cycle_p99_us"), "max_us": g("cycle_max_us") },
        "jitter": jit,
        "executor_jitter_p99_us": g("jitter_p99_us"),
        "overruns": g("overruns"),
        "bursts": bursts,
        "law_steps": f.summary.steps,
        "diverged": f.summary.diverged,
        "emulator": f.emu,
        "link": f.summary.link.as_ref().map(|l| l["cycles"].clone()),
    })
}

// ---------------------------------------------------------------------------------------------
// rtt

/// The paced ping-pong baseline. See [`ping_pong`].
struct PingPong {
    count: u64,
    warm: u64,
    req_len: usize,
    resp_len: usize,
    server_cpu: usize,
    /// The client's executor: the SIL run's, so the same period, spin, core, priority and
    /// mlockall.
    exec: ExecutorConfig,
    /// The server polls this long before the next datagram is due (the emulator's `spin_s`).
    spin: Duration,
    /// The client's wait for each answer (the [`Probe`]'s `await_reply_ns`).
    wait_ns: u64,
}

/// What the ping-pong measured.
struct PingPongRun {
    hist: Histogram<u64>,
    rt: RtReport,
    /// Exchanges whose answer did not come within the wait.
    no_reply: u64,
    /// The client executor's skipped deadlines.
    overruns: u64,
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
fn ping_pong(p: &PingPong) -> anyhow::Result<PingPongRun> {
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

    /// Adds one run; returns the p99 of its echo round trips [µs].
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
fn sil_paced(
    s: &Scenario,
    reply: plant_model::emu::Reply,
    exec: &ExecutorConfig,
    emu_cpu: usize,
    spin: Duration,
    wait_ns: u64,
    out: &Path,
) -> anyhow::Result<SilRun> {
    run_sil_probed(
        s,
        |c| {
            c.mode = plant_model::emu::EmuMode::Lockstep;
            c.reply = reply;
            c.paced_controller = true;
            c.spin_s = spin.as_secs_f64();
        },
        exec.clone(),
        emu_cpu,
        out,
        false,
        Some(wait_ns),
    )
}

/// `resync bench rtt`.
pub fn rtt(a: &RttArgs) -> anyhow::Result<()> {
    use plant_model::emu::Reply;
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
    for i in 0..blocks {
        let mut p99 = [0.0f64; 3];
        // The rows rotate within each block, so none always follows the same one.
        for j in 0..3 {
            let row = (i + j) % 3;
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
                        eprintln!("real-time: {}", r.rt);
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
        }
        eprintln!(
            "block {}/{blocks}: p99 ping-pong {:.2} µs, on receipt {:.2} µs, after the step {:.2} µs",
            i + 1,
            p99[0],
            p99[1],
            p99[2]
        );
        per_block_p99.push(json!({
            "baseline": p99[0], "sil": p99[1], "sil_after_step": p99[2],
            "ratio": ratio(p99[1], p99[0]),
        }));
    }
    let load_after = loadavg();

    // The emulator's compute per frame: one period of plant time, timed here on its core.
    let plant_cost = plant_period_cost(&s, server_cpu, 2000)?;

    let b = Percentiles::of_hdr(&base);
    let c = Percentiles::of_hdr(&on.echo);
    let w = Percentiles::of_hdr(&on.wire);
    let p = Percentiles::of_hdr(&on.pre_send);
    let ca = Percentiles::of_hdr(&after.echo);
    let wa = Percentiles::of_hdr(&after.wire);
    println!("{}", header_row(&format!("round trip, {} Hz", a.rate_hz)));
    println!("{}", b.row("UDP ping-pong (baseline)"));
    println!("{}", c.row("SIL, reply on receipt (echo)"));
    println!("{}", w.row("  from the actual send"));
    println!("{}", p.row("  cycle start → send"));
    println!("{}", ca.row("SIL, reply after the step (echo)"));
    println!("{}", wa.row("  from the actual send"));
    println!("{}", plant_cost.row("emulator: plant, one period"));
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
    println!(
        "ratio SIL (on receipt) / baseline: p50 {}, p99 {}, p99.9 {} (from the actual send: p99 {})",
        fmt(r50),
        fmt(r99),
        fmt(r999),
        fmt(w99)
    );
    println!(
        "ratio SIL (after the step) / baseline: p50 {}, p99 {} (from the actual send: p99 {})",
        fmt(ra50),
        fmt(ra99),
        fmt(wa99)
    );
    println!(
        "no reply within {} µs: baseline {base_no_reply}, on receipt {}, after the step {}; \
         overruns: baseline {base_overruns}, on receipt {}, after the step {}",
        wait_ns / 1000,
        on.no_reply,
        after.no_reply,
        on.overruns,
        after.overruns,
    );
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

// ---------------------------------------------------------------------------------------------
// Plots

const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Log-spaced bins: 20 per decade from 10 ns to 100 s. (bin centre µs, count).
struct Curve {
    label: String,
    bins: Vec<(f64, u64)>,
}

const BINS_PER_DECADE: f64 = 20.0;
const BIN_LO_US: f64 = 0.01;

fn bin_index(us: f64) -> usize {
    ((us.max(BIN_LO_US) / BIN_LO_US).log10() * BINS_PER_DECADE).floor() as usize
}

fn bin_centre(i: usize) -> f64 {
    BIN_LO_US * 10f64.powf((i as f64 + 0.5) / BINS_PER_DECADE)
}

fn collect_bins(it: impl Iterator<Item = (f64, u64)>) -> Vec<(f64, u64)> {
    let mut counts = vec![0u64; 200];
    for (us, c) in it {
        let i = bin_index(us).min(counts.len() - 1);
        counts[i] += c;
    }
    counts
        .iter()
        .enumerate()
        .filter(|(_, &c)| c > 0)
        .map(|(i, &c)| (bin_centre(i), c))
        .collect()
}

fn bin_hdr(h: &Histogram<u64>) -> Vec<(f64, u64)> {
    collect_bins(
        h.iter_recorded()
            .map(|v| (v.value_iterated_to() as f64 / 1e3, v.count_at_value())),
    )
}

/// cyclictest's 1 µs buckets: bucket v holds [v, v+1) µs; plotted at v + 0.5.
fn bin_us_buckets(b: &[(u64, u64)]) -> Vec<(f64, u64)> {
    collect_bins(b.iter().map(|&(v, c)| (v as f64 + 0.5, c)))
}

const COLOURS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(255, 127, 14),
];

struct Panel {
    title: String,
    x_label: &'static str,
    curves: Vec<Curve>,
}

/// Histograms as lines over log-spaced bins, log-scale counts; one panel per row.
fn plot_panels(path: &Path, panels: &[Panel]) -> Result<(), Box<dyn std::error::Error>> {
    register_font();
    let root = BitMapBackend::new(path, (1100, 480 * panels.len() as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((panels.len(), 1));
    for (area, p) in areas.iter().zip(panels) {
        draw_panel(area, p)?;
    }
    root.present()?;
    Ok(())
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    p: &Panel,
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    let (mut lo, mut hi, mut cmax) = (f64::INFINITY, 0f64, 1u64);
    for &(x, c) in p.curves.iter().flat_map(|c| c.bins.iter()) {
        lo = lo.min(x);
        hi = hi.max(x);
        cmax = cmax.max(c);
    }
    if !lo.is_finite() {
        (lo, hi) = (0.01, 10.0);
    }
    let (lo, hi) = (lo / 2.0, (hi * 2.0).max(lo * 10.0));
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 19))
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(70)
        .build_cartesian_2d(
            (lo..hi).log_scale(),
            (0.5f64..(cmax as f64 * 3.0)).log_scale(),
        )?;
    chart
        .configure_mesh()
        .x_desc(p.x_label)
        .y_desc("count (20 bins per decade)")
        .label_style(("sans-serif", 14))
        .draw()?;
    for (i, c) in p.curves.iter().enumerate() {
        let col = COLOURS[i % COLOURS.len()];
        let pts: Vec<(f64, f64)> = c.bins.iter().map(|&(x, n)| (x, n as f64)).collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))?
            .label(c.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
        chart.draw_series(pts.into_iter().map(|pt| Circle::new(pt, 3, col.filled())))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cyclictest_json_percentiles() {
        let text = r#"{"thread": {"0": {"histogram": {"4": 50, "5": 40, "9": 9, "300": 1},
            "cycles": 100, "min": 4, "max": 300, "avg": 6.0}}}"#;
        let (b, p) = parse_cyclictest_json(text).unwrap();
        assert_eq!(b.len(), 4);
        assert_eq!(
            (p.p50_us, p.p99_us, p.p999_us, p.max_us),
            (4.0, 9.0, 300.0, 300.0)
        );
        assert_eq!(p.samples, 100);
        assert!(parse_cyclictest_json("{}").is_none());
    }

    #[test]
    fn interval_errors_fold_skips() {
        let e = interval_errors(&[1_000_100, 999_000, 2_000_050], 1000);
        assert_eq!(e, vec![100, 1000, 50]);
    }

    #[test]
    fn bins_are_log_spaced() {
        assert_eq!(bin_index(0.01), 0);
        assert_eq!(bin_index(0.1), 20);
        assert!((bin_centre(20) / 0.1 - 10f64.powf(0.025)).abs() < 1e-9);
    }
}
