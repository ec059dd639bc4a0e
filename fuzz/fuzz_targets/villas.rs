//! `villas-binary`: iterating and parsing messages never panics; every accepted message
//! re-emits to its own bytes (values round-trip through f64 exactly, NaN payloads aside).
#![no_main]
use hil_bridge::wire::villas::{Messages, Repr};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    for m in Messages::new(data) {
        let Ok(m) = m else { break };
        let mut out = vec![0.0f64; usize::from(m.length())];
        let mut again = vec![0u8; m.total_len()];
        let _ = (m.version(), m.sequence(), m.ts_sec(), m.value(0));
        let r = Repr::parse(&m, &mut out).expect("a checked message parses");
        if r.values.iter().all(|v| !v.is_nan()) {
            let n = r.emit(&mut again).expect("a parsed message emits");
            assert_eq!(&again[..n], m.into_inner());
        }
    }
});
