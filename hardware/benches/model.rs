//! Criterion benches of the models: one forward-kinematics solve and a 50-sample identification.
//!
//! Run: `cargo bench -p softarm-hardware --bench model`. The same-run comparison against scipy's
//! fsolve is `python3 benches/compare_scipy.py` (see the README).
//!
//! Past results on the 2-core dev machine (2026-12-13): fk 198 ns per random solve, 167 ns
//! straight; identification 5.2 ms for 50 samples. Same run, scipy fsolve: 97.9 us (479x).
#![allow(clippy::unwrap_used, missing_docs)]

#[path = "../tests/common/mod.rs"]
mod common;

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use rand::{Rng, SeedableRng};
use softarm_hardware::model::{identify, Sample};

fn fk(c: &mut Criterion) {
    let params = common::nominal_params();
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let triples: Vec<[f64; 3]> = (0..256)
        .map(|_| std::array::from_fn(|_| rng.random_range(0.0..25_000.0)))
        .collect();
    let mut i = 0;
    c.bench_function("fk solve (random pressures)", |b| {
        b.iter(|| {
            i = (i + 1) % triples.len();
            black_box(params.solve(black_box(triples[i])).unwrap())
        })
    });
    c.bench_function("fk solve (straight)", |b| {
        b.iter(|| black_box(params.solve(black_box([0.0; 3])).unwrap()))
    });
}

fn identification(c: &mut Criterion) {
    let start = common::nominal_params();
    let mut truth = start;
    truth.spam_angles_rad[1] += 0.05;
    truth.spam_stiffness_n_per_m_pa[0] *= 1.2;
    truth.backbone_rest_length_m -= 0.004;
    let mut rng = rand::rngs::StdRng::seed_from_u64(2);
    let data: Vec<Sample> = (0..50)
        .map(|_| {
            let p: [f64; 3] = std::array::from_fn(|_| rng.random_range(0.0..20_000.0));
            Sample {
                pressures_pa: p,
                tip_m: truth.solve(p).unwrap().tip_m,
            }
        })
        .collect();
    let mut group = c.benchmark_group("identify");
    group.sample_size(20);
    group.bench_function("50 samples", |b| {
        b.iter(|| black_box(identify(black_box(&data), &start).unwrap()))
    });
    group.finish();
}

criterion_group!(benches, fk, identification);
criterion_main!(benches);
