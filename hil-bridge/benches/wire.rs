//! Encode and decode of a 64-value `opal-asyncip` frame and a 64-value `villas-binary`
//! message, each against a plain `copy_from_slice` of the same number of bytes in the same
//! run (the floor any codec is measured against). Target: decode within 3× of the copy.
//!
//! `cargo bench -p hil-bridge --bench wire -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use hil_bridge::wire::{opal_asyncip, villas, Format};

fn values() -> [f64; 64] {
    let mut v = [0.0; 64];
    for (i, x) in v.iter_mut().enumerate() {
        *x = (i as f64 - 31.5) * 0.125;
    }
    v
}

fn bench_format(c: &mut Criterion, name: &str, format: Format) {
    let v = values();
    let mut frame = vec![0u8; 1024];
    let n = format.encode(1, 1, &v, &mut frame).unwrap();
    frame.truncate(n);
    let mut group = c.benchmark_group(name);
    group.throughput(Throughput::Bytes(n as u64));

    let mut dst = vec![0u8; n];
    group.bench_function("copy_from_slice (frame bytes)", |b| {
        b.iter(|| {
            dst.copy_from_slice(black_box(&frame));
            black_box(&dst);
        })
    });
    let mut out = [0.0f64; 64];
    group.bench_function("decode", |b| {
        b.iter(|| {
            let h = format.decode(black_box(&frame), &mut out).unwrap();
            black_box((&out, h));
        })
    });
    let mut buf = vec![0u8; 1024];
    group.bench_function("encode", |b| {
        b.iter(|| {
            let n = format
                .encode(black_box(7), 1, black_box(&v), &mut buf)
                .unwrap();
            black_box((&buf, n));
        })
    });
    group.finish();
}

fn wire(c: &mut Criterion) {
    assert_eq!(
        Format::OpalAsyncIp.buffer_len(64),
        Some(opal_asyncip::MAX_LEN)
    );
    bench_format(c, "opal-asyncip 64", Format::OpalAsyncIp);
    assert_eq!(
        Format::VillasBinary.buffer_len(64),
        Some(villas::HEADER_LEN + 256)
    );
    bench_format(c, "villas-binary 64", Format::VillasBinary);
}

criterion_group!(benches, wire);
criterion_main!(benches);
