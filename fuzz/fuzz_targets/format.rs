//! The format-agnostic entry point, every format, with a fuzzed output capacity.
#![no_main]
use hil_bridge::wire::{ByteOrder, Format, Width};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&cap, bytes)) = data.split_first() else {
        return;
    };
    let mut out = vec![0.0f64; usize::from(cap)];
    for f in [
        Format::OpalAsyncIp,
        Format::VillasBinary,
        Format::Raw {
            width: Width::F32,
            order: ByteOrder::Big,
        },
        Format::Raw {
            width: Width::F64,
            order: ByteOrder::Little,
        },
    ] {
        if let Ok(h) = f.decode(bytes, &mut out) {
            assert!(h.count <= out.len());
        }
    }
});
