//! Cost of one law step (eqs 9/11 and 20–21, implicit discretisation) for N = 4 (the paper's
//! graph), 64 and 256 agents, on ring graphs and on random sparse graphs.
//!
//! `cargo bench -p controller --bench law_step`. The step is O(N + edges): before the
//! Criterion runs, a direct table prints ns per step and ns per (agent + edge) for every case,
//! which is the figure `docs/timing.md` uses to show the linear growth.
//!
//! Graphs (undirected, as the paper's, so that ΣΦ_k is positive definite — Lemma 1): *ring* —
//! follower i exchanges with i − 1 and i + 1 (2N directed edges); *random* — the ring (so
//! every follower is reachable from the leaders, Assumption 1) plus one chord per follower to
//! a follower drawn with a fixed-seed generator (about 4N directed edges). Two leaders (60 Hz,
//! 350 V and 330 V) pin DG1 and DG(N/2 + 1), as in the paper.

use controller::graph::{Graph, GraphConfig, LeaderConfig};
use controller::law::Law;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use hil_bridge::signals::DgMeasurement;
use std::collections::BTreeMap;
use std::hint::black_box;
use std::time::{Duration, Instant};

fn leaders(n: usize) -> Vec<LeaderConfig> {
    let leader = |name: &str, v: f64, dg: usize| LeaderConfig {
        name: name.into(),
        f_hz: 60.0,
        v,
        pins: BTreeMap::from([(format!("dg{dg}"), 1.0)]),
    };
    vec![
        leader("leader5", 350.0, 1),
        leader("leader6", 330.0, n / 2 + 1),
    ]
}

fn names(n: usize) -> Vec<String> {
    (1..=n).map(|i| format!("dg{i}")).collect()
}

fn ring(n: usize) -> GraphConfig {
    let mut a = vec![vec![0.0; n]; n];
    for (i, row) in a.iter_mut().enumerate() {
        row[(i + n - 1) % n] = 1.0;
        row[(i + 1) % n] = 1.0;
    }
    GraphConfig {
        followers: names(n),
        adjacency: a,
        leaders: leaders(n),
    }
}

// Symmetric writes a[i][j] and a[j][i]: index loops are clearer than iterators here.
#[allow(clippy::needless_range_loop)]
fn random_sparse(n: usize, chords: usize, seed: u64) -> GraphConfig {
    let mut x = seed;
    let mut next = || {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (x >> 33) as usize
    };
    let mut a = vec![vec![0.0; n]; n];
    for i in 0..n {
        let j = (i + 1) % n;
        a[i][j] = 1.0;
        a[j][i] = 1.0;
    }
    for i in 0..n {
        let mut added = 0;
        while added < chords {
            let j = next() % n;
            if j != i && a[i][j] == 0.0 {
                a[i][j] = 1.0;
                a[j][i] = 1.0;
                added += 1;
            }
        }
    }
    GraphConfig {
        followers: names(n),
        adjacency: a,
        leaders: leaders(n),
    }
}

fn measurements(n: usize) -> Vec<DgMeasurement> {
    let two_pi = 2.0 * std::f64::consts::PI;
    (0..n)
        .map(|i| {
            let d = (i as f64).sin();
            DgMeasurement {
                omega: two_pi * (60.0 + 0.01 * d),
                v_od: 340.0 + 2.0 * d,
                omega_n: two_pi * (60.3 + 0.01 * d),
                v_n: 345.0 + 2.0 * d,
                ..DgMeasurement::default()
            }
        })
        .collect()
}

struct Case {
    name: &'static str,
    cfg: GraphConfig,
}

fn cases() -> Vec<Case> {
    vec![
        Case {
            name: "paper",
            cfg: paper_table("graph"),
        },
        Case {
            name: "ring",
            cfg: ring(64),
        },
        Case {
            name: "ring",
            cfg: ring(256),
        },
        Case {
            name: "random",
            cfg: random_sparse(64, 1, 7),
        },
        Case {
            name: "random",
            cfg: random_sparse(256, 1, 7),
        },
    ]
}

fn law_of(cfg: &GraphConfig) -> Law {
    let graph = Graph::new(cfg).expect("a valid benchmark graph");
    Law::new(paper_table("law"), graph).expect("the paper's law")
}

/// A table of the embedded paper scenario (the one place the paper's values live).
fn paper_table<T: serde::de::DeserializeOwned>(key: &str) -> T {
    let doc: toml::Table =
        toml::from_str(include_str!("../../scenarios/paper.toml")).expect("paper.toml parses");
    doc[key]
        .clone()
        .try_into()
        .expect("a table of the paper scenario")
}

fn bench(c: &mut Criterion) {
    let dt = 1e-3;
    println!("law_step: direct figures (resilient law, implicit, dt = 1 ms)");
    println!(
        "{:<8} {:>5} {:>6} {:>12} {:>16}",
        "graph", "N", "edges", "ns/step", "ns/(N + edges)"
    );
    for case in cases() {
        let mut law = law_of(&case.cfg);
        let n = law.len();
        let edges = law.graph().edge_count();
        let meas = measurements(n);
        let mut rates = vec![(0.0, 0.0); n];
        let iters = (2_000_000 / (n + edges)).max(1000) as u64;
        let mut t = 0.0;
        for _ in 0..iters / 10 {
            t += dt;
            black_box(law.step(t, dt, &meas, &mut rates));
        }
        let t0 = Instant::now();
        for _ in 0..iters {
            t += dt;
            black_box(law.step(black_box(t), dt, black_box(&meas), &mut rates));
        }
        let ns = t0.elapsed().as_nanos() as f64 / iters as f64;
        println!(
            "{:<8} {:>5} {:>6} {:>12.1} {:>16.2}",
            case.name,
            n,
            edges,
            ns,
            ns / (n + edges) as f64
        );
    }

    let mut g = c.benchmark_group("law_step");
    g.warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    for case in cases() {
        let mut law = law_of(&case.cfg);
        let n = law.len();
        let edges = law.graph().edge_count();
        let meas = measurements(n);
        let mut rates = vec![(0.0, 0.0); n];
        let mut t = 0.0;
        g.bench_with_input(
            BenchmarkId::new(case.name, format!("N{n}_E{edges}")),
            &meas,
            |b, meas| {
                b.iter(|| {
                    t += dt;
                    black_box(law.step(black_box(t), dt, black_box(meas), &mut rates))
                })
            },
        );
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
