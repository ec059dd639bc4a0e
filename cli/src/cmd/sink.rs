//! The logger thread's sink of a firmware run and of a replay ([`RunSink`]): each record of
//! the telemetry channel into the run's files — a step into `timeseries.csv` (with the attack's
//! μ) and the summary's figures, a datagram into `session.rec`, a watchdog transition into the
//! summary's list — and then, with `--monitor`, a copy to the live monitor's feed.

use crate::report::{Recorder, StepRow};
use controller::firmware::Telemetry;
use controller::record::RecordWriter;
use controller::telemetry;
use plant_model::attack::Attack;
use std::sync::atomic::Ordering;
use std::sync::Arc;

/// The logger thread's end of a run (and of a replay): the CSV/summary recorder, the session
/// record and the watchdog transitions.
pub(crate) struct RunSink {
    pub(crate) recorder: Recorder,
    pub(crate) writer: RecordWriter<std::io::BufWriter<std::fs::File>>,
    /// The first write error; the run reports it at the end.
    pub(crate) error: Option<std::io::Error>,
    /// Every watchdog transition of the run, in order.
    pub(crate) transitions: Vec<controller::watchdog::Transition>,
    /// Records taken so far, for a caller that waits for the logger to catch up (replay).
    pub(crate) consumed: Option<Arc<std::sync::atomic::AtomicU64>>,
    /// The scenario's attack, for the μ columns (eq 5+): the firmware's rates plus μ (added by
    /// the plant, or by [`crate::inject::ControllerAttack`]) reach the actuator; the row reports the μ of its
    /// time.
    pub(crate) attack: Attack,
    pub(crate) mu: [(f64, f64); crate::scenario::MAX_RUN_DG],
    /// The law agent of the rows' first DG (a distributed agent's own; 0 otherwise): the row's
    /// μ is the attack's on that DG.
    pub(crate) first_dg: usize,
    /// The run's progress bar (a terminal only), moved by the steps as they are logged.
    pub(crate) progress: Option<indicatif::ProgressBar>,
    /// Steps logged so far (the bar's position).
    pub(crate) steps_seen: u64,
    /// The live monitor's feed (`--monitor`): a copy of each record once it is written.
    pub(crate) monitor: Option<crate::monitor::MonitorFeed>,
}

impl RunSink {
    pub(crate) fn new(
        recorder: Recorder,
        writer: RecordWriter<std::io::BufWriter<std::fs::File>>,
        attack: Attack,
    ) -> RunSink {
        RunSink {
            recorder,
            writer,
            error: None,
            transitions: Vec::new(),
            consumed: None,
            attack,
            mu: [(0.0, 0.0); crate::scenario::MAX_RUN_DG],
            first_dg: 0,
            progress: None,
            steps_seen: 0,
            monitor: None,
        }
    }
}

impl telemetry::Sink<Telemetry> for RunSink {
    fn put(&mut self, item: Telemetry) {
        let r = match item {
            Telemetry::Step(step) => {
                // Every DG's μ (the attack names DGs of the whole plant), the row's from `first_dg`.
                self.attack.eval(step.t, &mut self.mu);
                let row = StepRow::from_firmware(&step, &self.mu[self.first_dg..]);
                crate::progress::update(&self.progress, self.steps_seen, step.t);
                self.steps_seen += 1;
                let r = self.recorder.record(&row).map(|_| ());
                if let Some(m) = self.monitor.as_mut() {
                    m.step(&step);
                }
                r
            }
            Telemetry::Datagram(d) => self.writer.write(&d),
            Telemetry::Transition(t) => {
                self.transitions.push(t);
                if let Some(m) = self.monitor.as_mut() {
                    m.transition(t);
                }
                Ok(())
            }
            Telemetry::Live(l) => {
                if let Some(m) = self.monitor.as_mut() {
                    m.live(l);
                }
                Ok(())
            }
        };
        if let Err(e) = r {
            self.error.get_or_insert(e);
        }
        if let Some(c) = &self.consumed {
            c.fetch_add(1, Ordering::Release);
        }
    }
}
