//! The sequence tracker: any sequence of numbers keeps the counters consistent.
#![no_main]
use hil_bridge::seq::{SeqCounts, SeqTracker};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut t = SeqTracker::new(u32::from(data.first().copied().unwrap_or(0)) * 16);
    let mut c = SeqCounts::default();
    let mut n = 0u64;
    for w in data.chunks_exact(4) {
        c.apply(t.observe(u32::from_le_bytes([w[0], w[1], w[2], w[3]])));
        n += 1;
    }
    assert_eq!(c.in_order + c.reordered + c.duplicated + c.stale, n);
});
