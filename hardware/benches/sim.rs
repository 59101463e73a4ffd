//! Criterion benches of the simulator: one 640x480 fisheye frame, and one simulated second of
//! a headless 500 Hz lockstep loop.
//!
//! Run: `cargo bench -p softarm-hardware --bench sim`. `softarm bench sim` prints the same
//! figures plus the sPAM fill and vent times, as JSON with `--json`.
//!
//! Past results on the 2-core dev machine (2026-12-13, `softarm bench sim`): render p50 7.7 ms,
//! p99 10.0 ms; lockstep about 1600x real time.
#![allow(clippy::unwrap_used, missing_docs)]

#[path = "../tests/common/mod.rs"]
mod common;

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use softarm_hardware::rig::{Camera, Frame, Pneumatics, ValveCommand, VirtualClock};
use softarm_hardware::sim::SimHandle;

fn render(c: &mut Criterion) {
    let clock = VirtualClock::new();
    let sim = SimHandle::new(&common::model(), &common::default_sim(), clock.clone());
    sim.lock().set_static([10_000.0, 9_000.0, 3_000.0, 0.0]);
    let mut camera = sim.camera();
    let mut frame = Frame::default();
    c.bench_function("render 640x480 fisheye frame", |b| {
        b.iter(|| {
            clock.advance(1.0 / 30.0);
            black_box(camera.grab(&mut frame).unwrap())
        })
    });
}

fn lockstep(c: &mut Criterion) {
    let clock = VirtualClock::new();
    let mut sim = SimHandle::new(&common::model(), &common::default_sim(), clock.clone());
    let mut group = c.benchmark_group("lockstep");
    group.sample_size(20);
    group.bench_function("1 simulated second at 500 Hz (real time = 1 s)", |b| {
        b.iter(|| {
            for i in 0..500 {
                clock.advance(0.002);
                black_box(sim.read_pressures().unwrap());
                let u = if i < 250 { 1.0 } else { 0.0 };
                sim.write_valves(
                    &[ValveCommand {
                        inlet: u,
                        exhaust: 1.0 - u,
                    }; 4],
                )
                .unwrap();
            }
        })
    });
    group.finish();
}

criterion_group!(benches, render, lockstep);
criterion_main!(benches);
