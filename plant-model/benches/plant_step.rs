//! Cost of one control period of the plants at their default step: the paper's 4-DG microgrid,
//! the IEEE 34-bus feeder with four inverters, and the meshes of 4, 16 and 64 DGs (copies of
//! the paper's cell, `scenarios/mesh*-plant.toml`), in one invocation (the machine is shared:
//! compare them to each other, not to another day's run).
//!
//! `cargo bench -p plant-model --bench plant_step`. Criterion reports the wall time to simulate
//! 1 ms (20 steps of 50 µs, one 1 kHz period, and one `measure`); before the Criterion runs a
//! direct figure is printed for each plant (2 s simulated in a 1 kHz loop): µs per period, the
//! real-time factor, and for the meshes the ratio to the 4-DG cell (the growth with N).

use std::hint::black_box;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use plant_model::{DgMeasurement, Plant, PlantParams};

/// µs of wall time per 1 ms period over 2 s of plant time, and prints it.
fn direct(name: &str, params: &PlantParams, base_us: Option<f64>) -> f64 {
    let n = params.dg.len();
    let mut plant = Plant::new(params).unwrap();
    let mut m = vec![DgMeasurement::default(); n];
    let u_f: Vec<f64> = (0..n).map(|i| [0.1, 0.0, -0.1, 0.0][i % 4]).collect();
    let u_v: Vec<f64> = (0..n).map(|i| [0.0, 0.5, 0.0, -0.5][i % 4]).collect();
    plant.set_rates(&u_f, &u_v);
    let t0 = Instant::now();
    for _ in 0..2000 {
        plant.advance(1e-3).unwrap();
        plant.measure(&mut m);
    }
    let wall = t0.elapsed().as_secs_f64();
    let per_period_us = wall / 2000.0 * 1e6;
    let ratio = base_us.map_or(String::new(), |b| {
        format!(
            ", ×{:.2} the 4-DG cell for ×{} DGs",
            per_period_us / b,
            n / 4
        )
    });
    println!(
        "plant_step: {name}, {n} DGs, {} states, {} buses ({} solve), h = {} µs: {per_period_us:.1} µs per 1 ms period, real-time factor {:.1}{ratio}",
        plant.n_states(),
        params.bus_count(),
        if plant.sparse_bus_solve() { "sparse" } else { "dense" },
        params.step_s * 1e6,
        2.0 / wall
    );
    per_period_us
}

fn bench(c: &mut Criterion) {
    let plants = [
        ("4dg", PlantParams::paper_4dg()),
        ("ieee34", PlantParams::ieee34()),
        (
            "mesh16",
            PlantParams::from_toml_str(plant_model::MESH16_PLANT_TOML).unwrap(),
        ),
        (
            "mesh64",
            PlantParams::from_toml_str(plant_model::MESH64_PLANT_TOML).unwrap(),
        ),
    ];
    let base = direct(plants[0].0, &plants[0].1, None);
    for (name, params) in &plants[1..] {
        direct(name, params, name.starts_with("mesh").then_some(base));
    }
    for (name, params) in &plants {
        let mut plant = Plant::new(params).unwrap();
        let mut m = vec![DgMeasurement::default(); params.dg.len()];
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
