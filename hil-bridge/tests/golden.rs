//! The checked-in golden vectors (`opalrt/golden/*.bin`) are exactly what the Rust codec emits
//! and decode back to their values. `RESYNC_BLESS=1 cargo test -p hil-bridge --test golden`
//! rewrites them (only do that on purpose: the C side checks the same files).

mod common {
    pub mod golden_frames;
}
use common::golden_frames::{all_frames, asyncip_frames, golden_dir};
use hil_bridge::wire::Format;

#[test]
fn golden_files_match_the_codec() {
    let dir = golden_dir();
    let bless = std::env::var_os("RESYNC_BLESS").is_some();
    for (name, bytes) in all_frames() {
        let path = dir.join(name);
        if bless {
            std::fs::write(&path, &bytes).unwrap();
        }
        let file = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(file, bytes, "{name} differs from what the codec emits");
    }
}

#[test]
fn golden_asyncip_decode() {
    for (name, dev_id, msg_id, values) in asyncip_frames() {
        let file = std::fs::read(golden_dir().join(name)).unwrap();
        let mut out = [0.0; 64];
        let h = Format::OpalAsyncIp.decode(&file, &mut out).unwrap();
        assert_eq!(h.seq, Some(msg_id as u32), "{name}");
        assert_eq!(h.source, dev_id, "{name}");
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&out[..h.count]), bits(&values), "{name}");
    }
}

#[test]
fn golden_asyncip_first_bytes() {
    // The header of asyncip_p2c_1dg.bin, spelled out: dev_id 1, msg_id 42, msg_len 72.
    let file = std::fs::read(golden_dir().join("asyncip_p2c_1dg.bin")).unwrap();
    assert_eq!(file[..8], [0x01, 0x00, 0x2a, 0x00, 0x00, 0x00, 0x48, 0x00]);
    assert_eq!(file.len(), 80);
}
