//! `resync replay DIR/session.rec --out DIR2`: the recorded plant frames fed through the
//! firmware cycle offline, and what it sends compared with what it sent then, bit for bit
//! (copper-rs's determinism test is the model: record, replay, compare).
//!
//! The same [`FirmwareCycle`] as the run, over a [`ReplayTransport`] instead of the UDP link:
//! it serves each recorded plant → controller frame when the cycle polls, at its recorded time
//! (the record's times are the cycle's own `now`: the poll time for a received frame, the
//! tick's `woke` for a sent one), and takes each frame the cycle sends in place of the next
//! recorded controller → plant frame, comparing the bytes. A small driver stands in for the
//! executor: a recorded plant frame is a poll and a frame-triggered cycle (woken at the time
//! of the send that follows it); a controller frame with no plant frame before it is a
//! timeout cycle (a lockstep resend, or a silent period in realtime); the first one of a
//! lockstep record is the sync frame; the last one, or any after the cycle stopped, is the
//! final fail-safe frame.
//!
//! In on-frame clocking (every `resync sil` run; `resync run` with `[executor] mode =
//! "on-frame"`) the law's time is k·period, so the outputs are a pure function of the frames
//! and the replay is exact. In periodic clocking the law's `t` and `dt` come from the
//! executor's deadlines, which the record does not hold: refused (`--clocking periodic` is
//! accepted, and compared, but is not expected to match).
//!
//! DIR2 receives `session.rec` (the replay's own record, with the original's header: equal to
//! the original byte for byte when the replay matches), `timeseries.csv` and `replay.json`.
use crate::cmd::hil::RunSink;
use crate::cmd::sim::ScenarioArgs;
use crate::exit::Status;
use crate::report::{Recorder, Summary};
use crate::scenario::Scenario;
use anyhow::Context;
use controller::executor::{Cycle, CycleControl, FrameSource};
use controller::firmware::{mode, Clocking, FirmwareCycle, FirmwareParts, Telemetry};
use controller::record::{Direction, Entry, RecordReader, RecordWriter};
use controller::telemetry;
use controller::time::{Nanos, Tick, Trigger};
use controller::watchdog::{Heartbeat, SignalKind, Watchdog, WatchdogConfig};
use hil_bridge::link::{LinkStats, Received, SendOutcome, Transport, DEFAULT_CONFIRM_RESTART};
use hil_bridge::seq::DEFAULT_RESTART_AFTER;
use hil_bridge::signals::SignalMaps;
use hil_bridge::wire::{ByteOrder, Emit, Format, IntSlots, Width, WireError};
use serde::Serialize;
use std::cell::RefCell;
use std::collections::VecDeque;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// How the recorded run's cycles were clocked.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ReplayClocking {
    /// Lockstep if the record starts with a sync frame, else on-frame (realtime SIL).
    Auto,
    /// `resync sil --mode lockstep`.
    Lockstep,
    /// Each plant frame started a cycle (`resync sil --mode realtime`, `resync run` on-frame).
    OnFrame,
    /// The executor's own clock (`resync run` default): not reproducible from the record.
    Periodic,
}

#[derive(clap::Args, Clone, Debug)]
pub struct ReplayArgs {
    /// The session record (`DIR/session.rec` of a `resync sil` or `resync run`).
    pub record: PathBuf,
    /// The scenario the run used (`paper` unless it was another); `--out` is the output
    /// directory.
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    #[arg(long, value_enum, default_value = "auto")]
    pub clocking: ReplayClocking,
}

/// The first frame that differed.
#[derive(Clone, Debug, Serialize)]
pub struct Mismatch {
    /// Index of the record entry (0-based, both directions counted).
    pub entry: u64,
    /// Its time, ns since the session start.
    pub t_ns: u64,
    /// What the record holds and what the replay sent (decoded values; seq first).
    pub recorded: Vec<f64>,
    pub replayed: Vec<f64>,
}

/// The comparison, as `replay.json` holds it.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ReplayReport {
    pub record: String,
    pub clocking: String,
    pub entries: u64,
    pub plant_frames: u64,
    pub controller_frames: u64,
    /// Controller frames the replay sent that equal the recorded ones byte for byte.
    pub matched: u64,
    /// … that differ.
    pub mismatched: u64,
    /// Recorded controller frames the replayed cycle did not send, or sends where the record
    /// has a plant frame.
    pub structural: u64,
    pub first_mismatch: Option<Mismatch>,
    pub law_steps: u64,
    pub plant_restarts: u64,
    /// Every controller frame matched and none is missing or extra.
    pub identical: bool,
    /// SIGINT/SIGTERM stopped the replay before the record's end (`identical` is then false).
    pub interrupted: bool,
    pub telemetry_dropped: u64,
    /// The replayed watchdog's transitions (`{t, from, to, reason}`, as summary.json's
    /// `watchdog.transitions`; Degraded/OnTime need the ticks' overrun flags, which the record
    /// does not hold, so only the link states are comparable).
    pub transitions: Vec<serde_json::Value>,
}

/// The record's format name: the kebab-case name the writer uses (`opal-asyncip`), or the
/// `Debug` name of [`Format`] that records written before it hold.
pub fn parse_format(name: &str) -> Option<Format> {
    if let Ok(f) = name.parse::<Format>() {
        return Some(f);
    }
    match name {
        "OpalAsyncIp" => Some(Format::OpalAsyncIp),
        "VillasBinary" => Some(Format::VillasBinary),
        _ if name.starts_with("Raw") => {
            let width = if name.contains("F32") {
                Width::F32
            } else {
                Width::F64
            };
            let order = if name.contains("Big") {
                ByteOrder::Big
            } else {
                ByteOrder::Little
            };
            Some(Format::Raw { width, order })
        }
        _ => None,
    }
}

/// A [`Transport`] over a session record: see the module doc. Not real-time (it reads the
/// file as it goes and keeps a two-entry look-ahead).
pub struct ReplayTransport<R: Read> {
    st: RefCell<State<R>>,
    /// The frame the cycle last sent, as encoded (outside the cell: `sent_bytes` lends it).
    sent: Vec<u8>,
}

struct State<R: Read> {
    reader: RecordReader<R>,
    ahead: VecDeque<Entry>,
    read_error: Option<String>,
    format: Format,
    start_ns: u64,
    stats: LinkStats,
    index: u64,
    report: ReplayReport,
    /// Scratch for the cycle's frame (encoded as the recorded one was, see `send_at`).
    bytes: Vec<u8>,
    /// The recorded plant frame last served, as it was received.
    served: Vec<u8>,
    scratch: Vec<f64>,
    /// villas-binary integer slots of each direction, and the controller map's mode slot.
    rx_ints: IntSlots,
    tx_ints: IntSlots,
    mode_slot: Option<usize>,
    /// Telemetry datagrams the cycle emitted (one per frame served and per frame sent).
    emitted: u64,
}

impl<R: Read> ReplayTransport<R> {
    /// Over `reader`, decoding and encoding as the run's maps did.
    pub fn new(reader: RecordReader<R>, maps: &SignalMaps) -> anyhow::Result<ReplayTransport<R>> {
        let mut st = State::new(reader)?;
        st.rx_ints = maps.plant_layout().int_slots();
        st.tx_ints = maps.controller_layout().int_slots();
        st.mode_slot = maps.controller_layout().mode;
        Ok(ReplayTransport {
            st: RefCell::new(st),
            sent: Vec::with_capacity(64 * 1024),
        })
    }

    /// Direction and absolute time (`start_mono_ns + t_ns`) of the next entry.
    pub fn peek(&self) -> Option<(Direction, Nanos)> {
        let st = self.st.borrow();
        st.ahead
            .front()
            .map(|e| (e.direction, Nanos(st.start_ns + e.t_ns)))
    }

    /// The next entry is the record's last one.
    pub fn next_is_last(&self) -> bool {
        self.st.borrow().ahead.len() == 1
    }

    /// Skips the next entry (one the replayed cycle did not produce), counting it.
    pub fn skip(&self) {
        let mut st = self.st.borrow_mut();
        st.report.structural += 1;
        st.pop();
    }

    /// The next entry's mode slot (of a controller frame).
    pub fn next_mode(&self) -> Option<f64> {
        let mut st = self.st.borrow_mut();
        let st = &mut *st;
        let e = st.ahead.front()?;
        let h = st
            .format
            .decode_with(&e.bytes, &mut st.scratch, st.tx_ints)
            .ok()?;
        st.mode_slot.filter(|&i| i < h.count).map(|i| st.scratch[i])
    }

    /// The comparison so far.
    pub fn report(&self) -> ReplayReport {
        self.st.borrow().report.clone()
    }

    /// Entries consumed plus entries counted structural: changes whenever the cycle (or a
    /// skip) took an entry.
    pub fn progress(&self) -> (u64, u64) {
        let st = self.st.borrow();
        (st.report.entries + st.report.structural, st.emitted)
    }

    /// A read error met in the record, if any.
    pub fn read_error(&self) -> Option<String> {
        self.st.borrow().read_error.clone()
    }
}

impl<R: Read> State<R> {
    fn new(reader: RecordReader<R>) -> anyhow::Result<State<R>> {
        let h = reader.header().clone();
        let format = parse_format(&h.format)
            .ok_or_else(|| anyhow::anyhow!("unknown wire format {:?} in the record", h.format))?;
        let mut t = State {
            reader,
            ahead: VecDeque::with_capacity(2),
            read_error: None,
            format,
            start_ns: h.start_mono_ns,
            stats: LinkStats::new(DEFAULT_RESTART_AFTER, DEFAULT_CONFIRM_RESTART),
            index: 0,
            report: ReplayReport::default(),
            bytes: vec![0u8; 64 * 1024],
            served: Vec::new(),
            scratch: vec![0f64; 1024],
            rx_ints: IntSlots::NONE,
            tx_ints: IntSlots::NONE,
            mode_slot: None,
            emitted: 0,
        };
        t.fill();
        Ok(t)
    }

    fn fill(&mut self) {
        while self.ahead.len() < 2 && self.read_error.is_none() {
            match self.reader.next() {
                Some(Ok(e)) => self.ahead.push_back(e),
                Some(Err(e)) => self.read_error = Some(e.to_string()),
                None => break,
            }
        }
    }

    fn pop(&mut self) -> Option<Entry> {
        let e = self.ahead.pop_front();
        if let Some(e) = &e {
            self.index += 1;
            self.report.entries += 1;
            match e.direction {
                Direction::PlantToController => self.report.plant_frames += 1,
                Direction::ControllerToPlant => self.report.controller_frames += 1,
            }
        }
        self.fill();
        e
    }
}

impl<R: Read> Transport for ReplayTransport<R> {
    /// Serves the next recorded plant frame: its stored bytes, decoded as the run decoded
    /// them, handed on as received.
    fn recv_latest(&mut self, _now_ns: u64, values: &mut [f64]) -> Option<Received<'_>> {
        let st = self.st.get_mut();
        if st.ahead.front()?.direction != Direction::PlantToController {
            return None;
        }
        let e = st.pop()?;
        match st.format.decode_with(&e.bytes, values, st.rx_ints) {
            Ok(h) => {
                st.stats.count_decoded(h.seq);
                st.emitted += 1;
                st.served = e.bytes;
                Some(Received {
                    header: h,
                    bytes: &st.served,
                })
            }
            Err(_) => {
                // The cycle records only frames it decoded, so this cannot happen with its
                // records.
                st.report.structural += 1;
                None
            }
        }
    }

    /// Encodes the cycle's frame with the recorded frame's `dev_id` / `source_index` and
    /// sender timestamp (the link's configuration and the wall clock of the run, not the
    /// firmware's output) and compares the bytes.
    fn send_at(&mut self, seq: u32, values: &[f64], _now_ns: u64) -> SendOutcome {
        let st = self.st.get_mut();
        let recorded = st
            .ahead
            .front()
            .filter(|e| e.direction == Direction::ControllerToPlant)
            .and_then(|e| {
                st.format
                    .decode_with(&e.bytes, &mut st.scratch, st.tx_ints)
                    .ok()
            });
        let e = Emit {
            seq,
            source: recorded.map_or(0, |h| h.source),
            ts: recorded.and_then(|h| h.ts).unwrap_or_default(),
            ints: st.tx_ints,
        };
        let n = match st.format.encode_with(&e, values, &mut st.bytes) {
            Ok(n) => n,
            Err(e) => return SendOutcome::Encode(e),
        };
        self.sent.clear();
        self.sent.extend_from_slice(&st.bytes[..n]);
        // Every path from here returns `Sent`: the cycle records the frame.
        st.emitted += 1;
        let is_ctrl = st
            .ahead
            .front()
            .is_some_and(|e| e.direction == Direction::ControllerToPlant);
        if !is_ctrl {
            st.report.structural += 1;
            return SendOutcome::Sent(n);
        }
        let entry = st.index;
        let Some(e) = st.pop() else {
            return SendOutcome::Sent(n);
        };
        if e.bytes == st.bytes[..n] {
            st.report.matched += 1;
        } else {
            st.report.mismatched += 1;
            if st.report.first_mismatch.is_none() {
                let mut rec = vec![0f64; 1024];
                let (count, rec_seq) = st
                    .format
                    .decode_with(&e.bytes, &mut rec, st.tx_ints)
                    .map(|h| (h.count, h.seq.unwrap_or(0)))
                    .unwrap_or((0, 0));
                rec.truncate(count);
                rec.insert(0, f64::from(rec_seq));
                let mut rep = values.to_vec();
                rep.insert(0, f64::from(seq));
                st.report.first_mismatch = Some(Mismatch {
                    entry,
                    t_ns: e.t_ns,
                    recorded: rec,
                    replayed: rep,
                });
            }
        }
        SendOutcome::Sent(n)
    }

    fn sent_bytes(&self) -> &[u8] {
        &self.sent
    }

    fn encode(
        &self,
        seq: u32,
        values: &[f64],
        _now_ns: u64,
        out: &mut [u8],
    ) -> Result<usize, WireError> {
        let st = self.st.borrow();
        let e = Emit {
            seq,
            ints: st.tx_ints,
            ..Emit::default()
        };
        st.format.encode_with(&e, values, out)
    }

    fn stats(&self) -> LinkStats {
        self.st.borrow().stats
    }

    fn format(&self) -> Format {
        self.st.borrow().format
    }
}

/// Replays `record` through the firmware cycle of scenario `s` into `out`. Returns the
/// comparison (also written to `out/replay.json`).
pub fn replay(
    s: &Scenario,
    record: &Path,
    out: &Path,
    clocking: ReplayClocking,
) -> anyhow::Result<ReplayReport> {
    let file =
        std::fs::File::open(record).with_context(|| format!("opening {}", record.display()))?;
    let reader = RecordReader::new(BufReader::new(file))
        .with_context(|| format!("reading {}", record.display()))?;
    let header = reader.header().clone();
    let n = s.graph.followers.len();
    anyhow::ensure!(
        usize::from(header.n_dg) == n,
        "the record has {} DGs, the scenario {n}",
        header.n_dg
    );
    let period = Nanos::from_secs_f64(s.period_s());
    anyhow::ensure!(
        header.period_ns == period.0,
        "the record's period is {} ns, the scenario's {} ns (pass its --scenario/--rate-hz)",
        header.period_ns,
        period.0
    );
    anyhow::ensure!(
        s.attack.at == plant_model::attack::AttackSite::Plant,
        "the scenario has [attack] at = \"controller\": its record holds the frames as they \
         went on the wire, with μ added, and replay does not add it again (not supported)"
    );
    let maps = s.maps()?;
    let link = ReplayTransport::new(reader, maps)?;
    if link.peek().is_none() {
        match link.read_error() {
            Some(e) => anyhow::bail!("{}: {e}", record.display()),
            None => anyhow::bail!(
                "{} holds only its header: no frame to replay (the run it records never \
                 exchanged a datagram)",
                record.display()
            ),
        }
    }
    let lockstep_start = link.peek().map(|p| p.0) == Some(Direction::ControllerToPlant)
        && link.next_mode() == Some(mode::SYNC);
    let clocking = match clocking {
        ReplayClocking::Auto if lockstep_start => ReplayClocking::Lockstep,
        ReplayClocking::Auto => ReplayClocking::OnFrame,
        c => c,
    };
    let fw_clocking = match clocking {
        ReplayClocking::Lockstep => Clocking::OnFrame { resend: true },
        ReplayClocking::OnFrame | ReplayClocking::Auto => Clocking::OnFrame { resend: false },
        ReplayClocking::Periodic => Clocking::Periodic,
    };
    let wd_cfg: WatchdogConfig = s.watchdog.unwrap_or_default();
    let timeouts = wd_cfg
        .validate(period)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    crate::report::prepare_out_dir(out)?;
    let m_p: Vec<f64> = s.plant.dg.iter().map(|d| d.m_p).collect();
    let recorder = Recorder::create(out, &m_p, &s.report, s.duration_s, s.steps())?
        .carrying(maps.plant_layout());
    let rec_file = std::io::BufWriter::new(std::fs::File::create(out.join("session.rec"))?);
    let writer = RecordWriter::new(rec_file, &header)?;
    let consumed = Arc::new(AtomicU64::new(0));
    let (tx, rx) = telemetry::channel::<Telemetry>(telemetry::DEFAULT_CAPACITY);
    let drops = tx.drop_counter();
    let logger = telemetry::Logger::spawn(
        "resync-replay-log",
        rx,
        Duration::from_micros(100),
        RunSink {
            consumed: Some(consumed.clone()),
            ..RunSink::new(recorder, writer, s.build_attack())
        },
    )?;
    let mut cycle = FirmwareCycle::new(FirmwareParts {
        link,
        plant: maps.plant_layout().clone(),
        ctrl: maps.controller_layout().clone(),
        kinds: maps
            .plant_to_controller()
            .signals()
            .iter()
            .map(|sg| SignalKind::from(sg.quantity))
            .collect(),
        ranges: wd_cfg.ranges,
        law: s.build_law(),
        watchdog: Watchdog::new(timeouts),
        clocking: fw_clocking,
        period_s: s.period_s(),
        // The record ends where the run ended; the last controller frame is its fail-safe.
        steps_limit: u64::MAX,
        telemetry: tx,
        heartbeat: Heartbeat::new(),
        seq_mirror: Arc::new(AtomicU32::new(0)),
        envelope: s.report.envelope(),
        agent: None,
        live: false,
    });

    let mut k: u64 = 0;
    let mut stopped = false;
    let mut synced = false;
    let stop = controller::rtsys::shutdown_flag();
    let mut interrupted = false;
    while let Some((dir, t)) = cycle.link().peek() {
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let (before, _) = cycle.link().progress();
        match dir {
            Direction::PlantToController => {
                cycle.poll(t);
                let woke = match cycle.link().peek() {
                    Some((Direction::ControllerToPlant, t2)) => t2,
                    _ => t,
                };
                if !stopped {
                    let tick = Tick {
                        k,
                        deadline: t,
                        woke,
                        unix: None,
                        period,
                        overruns: 0,
                        skipped: 0,
                        trigger: Trigger::Frame,
                    };
                    stopped = cycle.run_cycle(&tick) == CycleControl::Stop;
                    k += 1;
                }
            }
            Direction::ControllerToPlant => {
                let sync = !synced && k == 0 && clocking == ReplayClocking::Lockstep;
                let last = cycle.link().next_is_last();
                if sync {
                    synced = true;
                    cycle.send_sync(t);
                } else if stopped || last {
                    cycle.send_failsafe(t);
                } else {
                    // A timeout that sent this frame. In lockstep the run's timeouts resend
                    // only at the 1st, 2nd, 4th, … of a row (`firmware::RESEND_EVERY_MAX`):
                    // the silent ones before it left nothing in the record, and are run
                    // again until the cycle sends (at most that many).
                    for _ in 0..controller::firmware::RESEND_EVERY_MAX {
                        let tick = Tick {
                            k,
                            deadline: t,
                            woke: t,
                            unix: None,
                            period,
                            overruns: 0,
                            skipped: 1,
                            trigger: Trigger::Timeout,
                        };
                        stopped = cycle.run_cycle(&tick) == CycleControl::Stop;
                        k += 1;
                        if stopped
                            || clocking != ReplayClocking::Lockstep
                            || cycle.link().progress().0 != before
                        {
                            break;
                        }
                    }
                }
            }
        }
        let (after, emitted) = cycle.link().progress();
        if after == before {
            // The replayed cycle did not take this entry (it sent nothing, or something else).
            cycle.link().skip();
        }
        // Never let the telemetry channel fill: a full channel drops (on-frame clocking).
        let emitted = emitted + cycle.counts().law_steps;
        let t_wait = std::time::Instant::now();
        while emitted.saturating_sub(consumed.load(Ordering::Acquire))
            > (telemetry::DEFAULT_CAPACITY / 2) as u64
            && t_wait.elapsed() < Duration::from_secs(5)
        {
            std::thread::sleep(Duration::from_micros(50));
        }
    }
    let counts = cycle.counts();
    let late: Vec<controller::watchdog::Transition> =
        cycle.watchdog().transitions().copied().collect();
    let mut report = cycle.link().report();
    let read_error = cycle.link().read_error();
    drop(cycle);
    let end = logger
        .join()
        .map_err(|_| anyhow::anyhow!("the replay logger thread panicked"))?;
    let RunSink {
        recorder,
        writer,
        error,
        mut transitions,
        ..
    } = end.sink;
    transitions.extend(late);
    // Relative to the session's start, as summary.json's.
    report.transitions = transitions
        .iter()
        .map(|t| {
            let rel = controller::watchdog::Transition {
                t: Nanos(t.t.0.saturating_sub(header.start_mono_ns)),
                ..*t
            };
            serde_json::to_value(rel).unwrap_or_default()
        })
        .collect();
    if let Some(e) = error {
        return Err(e).context("writing the replay's files");
    }
    writer.finish()?;
    let mut summary = Summary::default();
    recorder.finish(&mut summary)?;
    report.record = record.display().to_string();
    report.clocking = format!("{clocking:?}").to_lowercase();
    report.law_steps = counts.law_steps;
    report.plant_restarts = counts.plant_restarts;
    report.telemetry_dropped = drops.get();
    report.interrupted = interrupted;
    report.identical = !interrupted
        && report.mismatched == 0
        && report.structural == 0
        && report.matched == report.controller_frames
        && read_error.is_none();
    std::fs::write(
        out.join("replay.json"),
        serde_json::to_string_pretty(&report)? + "\n",
    )?;
    if let Some(e) = read_error {
        anyhow::bail!("{}: {e}", record.display());
    }
    Ok(report)
}

/// `resync replay`.
pub fn run(a: &ReplayArgs) -> anyhow::Result<Status> {
    let s = a.scenario.load()?;
    let out = a.scenario.out.clone();
    controller::rtsys::install_shutdown_signals()?;
    let r = replay(&s, &a.record, &out, a.clocking)?;
    if r.interrupted {
        outln!(
            "replay INTERRUPTED after {} entries; wrote {}",
            r.entries,
            out.display()
        )?;
        return Ok(Status::Interrupted);
    }
    outln!(
        "replay ({}): {} entries, {} plant frames, {} controller frames: {} identical, {} \
         differ, {} missing/extra; {} law steps; {}",
        r.clocking,
        r.entries,
        r.plant_frames,
        r.controller_frames,
        r.matched,
        r.mismatched,
        r.structural,
        r.law_steps,
        if r.identical {
            "BIT FOR BIT"
        } else {
            "DIFFERENT"
        }
    )?;
    if let Some(m) = &r.first_mismatch {
        outln!(
            "first difference at entry {} (t = {} ns): recorded {:?}, replayed {:?}",
            m.entry,
            m.t_ns,
            m.recorded,
            m.replayed
        )?;
    }
    outln!("wrote {}", out.display())?;
    if !r.identical {
        anyhow::bail!("the replay differs from the record");
    }
    Ok(Status::Ok)
}
