//! The capture path end to end: a real-clock executor cycle copies datagrams in both directions
//! into `Datagram`s and `try_send`s them; the logger thread writes `session.rec` in a temp dir
//! with `RecordWriter`; reading it back gives every queued datagram, in order, with its time.
use controller::executor::{CycleControl, Executor, ExecutorConfig};
use controller::record::{Datagram, Direction, Header, RecordReader, RecordWriter};
use controller::telemetry::{self, Logger, Sink};
use controller::time::{MonotonicClock, Nanos, Tick};
use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

struct RecSink(RecordWriter<BufWriter<File>>);

impl Sink<Datagram> for RecSink {
    fn put(&mut self, d: Datagram) {
        self.0.write(&d).expect("write session.rec");
    }
}

#[test]
fn cycles_record_every_queued_datagram() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("session.rec");
    let cfg = ExecutorConfig {
        period_us: 500,
        priority: 0,
        mlockall: false,
        ..Default::default()
    };
    let start = Nanos(controller::rtsys::monotonic_ns());
    let header = Header {
        format: "opal-asyncip".into(),
        n_dg: 4,
        period_ns: 500_000,
        start_unix_ns: 0,
        start_mono_ns: start.0,
    };
    let writer = RecordWriter::new(BufWriter::new(File::create(&path).unwrap()), &header).unwrap();
    let (tx, rx) = telemetry::channel::<Datagram>(1024);
    let logger = Logger::spawn("rec-log", rx, Duration::from_millis(1), RecSink(writer)).unwrap();

    let mut queued: Vec<(Nanos, Direction, [u8; 16])> = Vec::with_capacity(400);
    let mut ex = Executor::new(&cfg, MonotonicClock).unwrap();
    let mut cycle = |t: &Tick| {
        for (dir, tag) in [
            (Direction::PlantToController, 0xA0u8),
            (Direction::ControllerToPlant, 0xB0),
        ] {
            let mut bytes = [tag; 16];
            bytes[..8].copy_from_slice(&t.k.to_le_bytes());
            let now = Nanos(controller::rtsys::monotonic_ns());
            if tx.send(Datagram::capture(now, dir, &bytes)) {
                queued.push((now, dir, bytes));
            }
        }
        if queued.len() >= 400 {
            CycleControl::Stop
        } else {
            CycleControl::Continue
        }
    };
    ex.run_periodic(&mut cycle, &AtomicBool::new(false));
    drop(tx);
    let end = logger.join().unwrap();
    assert_eq!(end.received as usize, queued.len());
    end.sink.0.finish().unwrap();

    let reader = RecordReader::new(BufReader::new(File::open(&path).unwrap())).unwrap();
    assert_eq!(reader.header(), &header);
    let entries: Vec<_> = reader.collect::<Result<_, _>>().unwrap();
    assert_eq!(entries.len(), queued.len());
    for (e, (t, dir, bytes)) in entries.iter().zip(&queued) {
        assert_eq!(e.t_ns, t.0 - start.0);
        assert_eq!(e.direction, *dir);
        assert_eq!(e.bytes, bytes);
    }
}
