//! A control cycle never allocates: a counting global allocator watches 2000 cycles of the loop
//! against the simulator, with the supervisor, the controllers and the state publishing.
#![allow(clippy::unwrap_used, unsafe_code)]

use softarm_hardware::rig::Clock;
use softarm_server::control::Setpoints;
use softarm_server::lab::lockstep::LockstepRobot;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: the caller's layout is passed through.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: ptr came from System.alloc with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: as for alloc and dealloc.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_control_cycle_does_not_allocate() {
    let arc = softarm_server::config::load(&[]).unwrap();
    // The rod truth solves inside the cycle's read, every sim.body.rod_period_s.
    let rod =
        softarm_server::config::load(&[format!("{}/../config/robots/rod.toml", env!("CARGO_MANIFEST_DIR")).into()])
            .unwrap();
    assert_eq!(rod.sim.body.truth, softarm_hardware::sim::config::BodyTruth::Rod);
    // One test, not two: the counting allocator is the process's.
    for config in [arc, rod] {
        cycles_do_not_allocate(&config);
    }
}

fn cycles_do_not_allocate(config: &softarm_server::config::Config) {
    let LockstepRobot {
        mut control,
        clock,
        shared,
        ..
    } = LockstepRobot::with_queue(config, 8192).unwrap();
    shared.setpoints.set(Setpoints {
        backbone_pa: 10_000.0,
        spam_pa: [8_000.0, 2_000.0, 0.0],
    });
    let mut cycle = |n: usize| {
        for _ in 0..n {
            clock.advance(0.002);
            shared.beat();
            control.process();
            control.record_timing(10.0, 5.0, clock.now_s());
            let _ = shared.samples.pop();
        }
    };
    cycle(100);
    // The counter counts: one box is one allocation.
    COUNTING.store(true, Ordering::SeqCst);
    let probe = std::hint::black_box(Box::new(7u64));
    assert_eq!(ALLOCATIONS.swap(0, Ordering::SeqCst), 1);
    drop(probe);
    cycle(2000);
    COUNTING.store(false, Ordering::SeqCst);
    assert_eq!(
        ALLOCATIONS.load(Ordering::SeqCst),
        0,
        "allocations in 2000 control cycles"
    );
}
