//! session.rec: write → read round trip, and clear errors for truncated and foreign files.
use controller::record::{
    Datagram, Direction, Header, RecordError, RecordReader, RecordWriter, HEADER_FIXED, MAGIC,
    RECORD_FIXED,
};
use controller::time::Nanos;
use std::io::Cursor;

fn header() -> Header {
    Header {
        format: "opal-asyncip".into(),
        n_dg: 4,
        period_ns: 1_000_000,
        start_unix_ns: 1_765_000_000_000_000_000,
        start_mono_ns: 42_000_000_000,
    }
}

fn sample() -> (Vec<u8>, Vec<Datagram>) {
    let h = header();
    let grams: Vec<Datagram> = (0..20u64)
        .map(|i| {
            let bytes: Vec<u8> = (0..(8 + 8 * (i as usize % 5)))
                .map(|b| (b as u8) ^ i as u8)
                .collect();
            let dir = if i % 2 == 0 {
                Direction::PlantToController
            } else {
                Direction::ControllerToPlant
            };
            Datagram::capture(Nanos(h.start_mono_ns + i * 500_000), dir, &bytes)
        })
        .collect();
    let mut w = RecordWriter::new(Vec::new(), &h).unwrap();
    for g in &grams {
        w.write(g).unwrap();
    }
    assert_eq!(w.records(), 20);
    (w.finish().unwrap(), grams)
}

#[test]
fn write_read_round_trip() {
    let (file, grams) = sample();
    let r = RecordReader::new(Cursor::new(&file)).unwrap();
    assert_eq!(r.header(), &header());
    let entries: Vec<_> = r.collect::<Result<_, _>>().unwrap();
    assert_eq!(entries.len(), grams.len());
    for (i, (e, g)) in entries.iter().zip(&grams).enumerate() {
        assert_eq!(
            e.t_ns,
            i as u64 * 500_000,
            "times relative to start_mono_ns"
        );
        assert_eq!(e.direction, g.direction);
        assert_eq!(e.bytes, g.bytes());
    }
}

#[test]
fn layout_matches_the_documented_bytes() {
    let h = header();
    let mut w = RecordWriter::new(Vec::new(), &h).unwrap();
    w.write_raw(0x0102, Direction::ControllerToPlant, &[0xAA, 0xBB])
        .unwrap();
    let f = w.finish().unwrap();
    let hl = HEADER_FIXED + h.format.len();
    assert_eq!(&f[0..8], &MAGIC);
    assert_eq!(&f[8..10], &1u16.to_le_bytes());
    assert_eq!(&f[10..12], &(hl as u16).to_le_bytes());
    assert_eq!(&f[12..14], &4u16.to_le_bytes());
    assert_eq!(&f[14..16], &12u16.to_le_bytes());
    assert_eq!(&f[16..24], &1_000_000u64.to_le_bytes());
    assert_eq!(&f[40..hl], b"opal-asyncip");
    assert_eq!(
        &f[hl..],
        &[0x02, 0x01, 0, 0, 0, 0, 0, 0, 1, 2, 0, 0xAA, 0xBB]
    );
    assert_eq!(f.len(), hl + RECORD_FIXED + 2);
}

#[test]
fn truncated_record_is_an_error_after_the_good_ones() {
    let (file, _) = sample();
    // Cut 3 bytes into the last record's payload.
    let cut = &file[..file.len() - 3];
    let results: Vec<_> = RecordReader::new(Cursor::new(cut)).unwrap().collect();
    assert_eq!(results.len(), 20);
    assert!(results[..19].iter().all(|r| r.is_ok()));
    match &results[19] {
        Err(RecordError::Truncated { needed, got, .. }) => assert_eq!(needed - got, 3),
        other => panic!("expected Truncated, got {other:?}"),
    }
    let msg = results[19].as_ref().unwrap_err().to_string();
    assert!(msg.contains("truncated record at byte"), "{msg}");
}

#[test]
fn truncated_header_is_an_error() {
    let (file, _) = sample();
    for n in [8, 20, HEADER_FIXED + 3] {
        match RecordReader::new(Cursor::new(&file[..n])) {
            Err(RecordError::TruncatedHeader { got, .. }) => assert_eq!(got, n),
            Err(e) => panic!("{n}: {e}"),
            Ok(_) => panic!("{n}: accepted a truncated header"),
        }
    }
}

#[test]
fn foreign_file_is_rejected_by_its_magic() {
    let (mut file, _) = sample();
    file[0..8].copy_from_slice(b"PK\x03\x04zip!");
    let err = RecordReader::new(Cursor::new(&file))
        .err()
        .expect("must be rejected");
    assert!(matches!(err, RecordError::BadMagic { .. }));
    assert!(err.to_string().contains("not a session record"), "{err}");
    // A short foreign file too.
    assert!(matches!(
        RecordReader::new(Cursor::new(b"GIF89a\0\0\0")).err(),
        Some(RecordError::BadMagic { .. })
    ));
}

#[test]
fn future_version_and_bad_direction_are_named() {
    let (mut file, _) = sample();
    file[8..10].copy_from_slice(&2u16.to_le_bytes());
    assert!(matches!(
        RecordReader::new(Cursor::new(&file)).err(),
        Some(RecordError::UnsupportedVersion { found: 2 })
    ));
    let (mut file, _) = sample();
    let hl = HEADER_FIXED + header().format.len();
    file[hl + 8] = 7;
    let first = RecordReader::new(Cursor::new(&file))
        .unwrap()
        .next()
        .unwrap();
    assert!(matches!(
        first,
        Err(RecordError::BadDirection { value: 7, .. })
    ));
}

#[test]
fn file_round_trip_in_a_temp_dir() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("session.rec");
    let (bytes, _) = sample();
    std::fs::write(&path, &bytes).unwrap();
    let f = std::io::BufReader::new(std::fs::File::open(&path).unwrap());
    assert_eq!(RecordReader::new(f).unwrap().count(), 20);
}
