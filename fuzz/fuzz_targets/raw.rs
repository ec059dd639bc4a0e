//! `raw`: the first byte picks width, order and the expected count; decoding never panics.
#![no_main]
use hil_bridge::wire::{raw, ByteOrder, Width};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&sel, bytes)) = data.split_first() else {
        return;
    };
    let width = if sel & 1 == 0 { Width::F32 } else { Width::F64 };
    let order = if sel & 2 == 0 {
        ByteOrder::Little
    } else {
        ByteOrder::Big
    };
    let mut out = vec![0.0f64; usize::from(sel >> 2)];
    let _ = raw::decode(width, order, bytes, &mut out);
    let v = raw::Values::new_unchecked(bytes, width, order);
    let _ = (v.len(), v.get(0), v.get(usize::MAX));
});
