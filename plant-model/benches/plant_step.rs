//! Real-time factor of the plants at their default step: the paper's 4-DG microgrid and the
//! IEEE 34-bus feeder with four inverters, in one invocation (the machine is shared: compare
//! them to each other, not to another day's run).
//!
//! `cargo bench -p plant-model --bench plant_step`. Criterion reports the wall time to simulate
//! 1 ms (20 steps of 50 µs); the real-time factor is 1 ms divided by that time, and is also
//! printed directly (simulating 2 s in a 1 kHz loop with `measure`) before the Criterion runs.

use std::hint::black_box;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use plant_model::{DgMeasurement, Plant, PlantParams};

fn bench(c: &mut Criterion) {
    for (name, params) in [
        ("4dg", PlantParams::paper_4dg()),
        ("ieee34", PlantParams::ieee34()),
    ] {
        let mut plant = Plant::new(&params).unwrap();
        let mut m = [DgMeasurement::default(); 4];
        plant.set_rates(&[0.1, 0.0, -0.1, 0.0], &[0.0, 0.5, 0.0, -0.5]);
        let t0 = Instant::now();
        for _ in 0..2000 {
            plant.advance(1e-3).unwrap();
            plant.measure(&mut m);
        }
        let wall = t0.elapsed().as_secs_f64();
        println!(
            "plant_step: {name}, {} states, {} buses ({} solve), h = {} µs: 2 s simulated in {wall:.4} s wall → real-time factor {:.1}",
            plant.n_states(),
            params.bus_count(),
            if plant.sparse_bus_solve() { "sparse" } else { "dense" },
            params.step_s * 1e6,
            2.0 / wall
        );
        plant.set_rates(&[0.0; 4], &[0.0; 4]);
        c.bench_function(&format!("advance_1ms_{name}"), |b| {
            b.iter(|| {
                plant.advance(black_box(1e-3)).unwrap();
                plant.measure(&mut m);
                black_box(&m);
            })
        });
    }
    let params = PlantParams::paper_4dg();
    c.bench_function("new_with_settle_4dg", |b| {
        b.iter(|| black_box(Plant::new(&params).unwrap()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
