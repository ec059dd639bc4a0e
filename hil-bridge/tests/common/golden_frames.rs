//! The golden frames shared by `golden.rs` (Rust bytes == checked-in files) and `c_header.rs`
//! (the C side decodes and re-encodes the same files). `opalrt/c/test_wire.c` builds the same
//! values from the same formulas.
#![allow(dead_code)]

use std::path::PathBuf;

use hil_bridge::wire::{opal_asyncip, raw, villas, ByteOrder, Width};

/// `opalrt/golden/`, from the crate directory.
pub fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("opalrt")
        .join("golden")
}

const TWO_PI_60: f64 = 376.99111843077515;

/// (file name, dev_id, msg_id, values) of each opal-asyncip golden frame.
pub fn asyncip_frames() -> Vec<(&'static str, i16, i32, Vec<f64>)> {
    let mut big: Vec<f64> = (0..64).map(|k| (k as f64 - 32.0) * 0.25).collect();
    big[0] = -0.0;
    big[63] = 1e300;
    vec![
        (
            "asyncip_p2c_1dg.bin",
            1,
            42,
            vec![
                42.0, 0.125, 41.0, TWO_PI_60, 350.0, 1000.0, 250.0, TWO_PI_60, 350.0,
            ],
        ),
        (
            "asyncip_c2p_1dg.bin",
            2,
            43,
            vec![43.0, 42.0, 0.5, -0.25, 0.0],
        ),
        ("asyncip_64.bin", -3, -2, big),
        ("asyncip_empty.bin", 0, i32::MAX, vec![]),
    ]
}

/// Every golden file and the bytes the Rust codec emits for it.
pub fn all_frames() -> Vec<(&'static str, Vec<u8>)> {
    let mut out = Vec::new();
    for (name, dev_id, msg_id, values) in asyncip_frames() {
        let mut buf = vec![0u8; opal_asyncip::MAX_LEN];
        let repr = opal_asyncip::Repr {
            dev_id,
            msg_id,
            values: &values,
        };
        let n = repr.emit(&mut buf).unwrap();
        buf.truncate(n);
        out.push((name, buf));
    }
    // Two VILLASnode messages in one datagram.
    let mut buf = vec![0u8; 256];
    let mut n = 0;
    for (seq, first) in [(7u32, 1.0), (8, 1.5)] {
        let r = villas::Repr {
            source_index: 3,
            sequence: seq,
            ts_sec: 1_700_000_000,
            ts_nsec: 250_000_000,
            values: &[first, -2.5, 60.0],
        };
        n += r.emit(&mut buf[n..]).unwrap();
    }
    buf.truncate(n);
    out.push(("villas_2msg.bin", buf));
    let mut buf = vec![0u8; 64];
    let n = raw::encode(Width::F32, ByteOrder::Big, &[1.0, -2.5, 60.0], &mut buf).unwrap();
    buf.truncate(n);
    out.push(("raw_f32_be_3.bin", buf));
    out
}
