//! For statically sized models, predict and update make no heap allocation. A counting global
//! allocator counts the allocations of this thread between two points.

use estimator_core::KalmanFilter;
use estimator_core::{InputNoise, ProcessNoise};
use models::pendulum::*;
use models::unicycle::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    // Per thread, so the tests running beside this one on other threads cannot disturb the count.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count() {
    if COUNTING.with(Cell::get) {
        ALLOCATIONS.with(|a| a.set(a.get() + 1));
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_in(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.with(Cell::get);
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.with(Cell::get) - before
}

#[test]
fn the_counter_sees_a_heap_allocation() {
    let n = allocations_in(|| drop(std::hint::black_box(vec![1u8; 64])));
    assert_eq!(n, 1);
}

#[test]
fn bias_filter_steps_do_not_allocate() {
    let mut ekf = BiasOffsetEkf::new(BiasOffsetEkfInit {
        mean: BiasOffsetEkfAugmented::default(),
        std: BiasOffsetEkfAugmented { x: 0.1, y: 0.1, phi: 0.05, b: 0.02, d: 0.1 },
        process_noise: ProcessNoise::Density(BiasOffsetEkfAugmented { b: 1e-4, ..Default::default() }),
        input_noise: InputNoise::Density(UnicycleInput { v: 0.05, omega: 0.02 }),
        params: UnicycleParams::default(),
        measurement_noise: UnicycleNoise { range_bearing: RangeBearing { range: 0.1, bearing: 0.01 } },
    })
    .expect("valid");
    let landmark = RangeBearingData { xa: 10.0, ya: 5.0 };
    let n = allocations_in(|| {
        for k in 0..1000 {
            ekf.predict(&UnicycleInput { v: 1.0, omega: 0.1 }, 0.005).expect("finite");
            if k % 10 == 0 {
                let z = ekf.innovation(&RangeBearing { range: 1.0, bearing: 0.0 }, &landmark).expect("finite");
                let _ = ekf.update_gated(
                    &RangeBearing { range: 1.0 - z.residual[0] + 0.01, bearing: 0.1 },
                    &landmark,
                    estimator_core::Gate::nis(1e9),
                );
            }
        }
        // The error path allocates nothing either.
        assert!(ekf.predict(&UnicycleInput { v: f64::NAN, omega: 0.0 }, 0.005).is_err());
    });
    assert_eq!(n, 0, "{n} heap allocations in 1000 predict/update steps");
}

#[test]
fn pendulum_rk4_steps_do_not_allocate() {
    let mut ekf = FrictionEkf::new(FrictionEkfInit {
        mean: FrictionEkfAugmented { theta: 2.5, omega: 0.0, k1: 1e-4 },
        std: FrictionEkfAugmented { theta: 0.01, omega: 0.1, k1: 1e-4 },
        process_noise: ProcessNoise::Density(FrictionEkfAugmented::default()),
        input_noise: InputNoise::Density(PendulumInput {}),
        params: PendulumParams::default(),
        measurement_noise: PendulumNoise { encoder: Encoder { angle: 1e-3 } },
    })
    .expect("valid");
    let n = allocations_in(|| {
        for _ in 0..1000 {
            ekf.predict(&PendulumInput {}, 0.001).expect("finite");
            let angle = ekf.state().theta + 1e-4;
            ekf.update(&Encoder { angle }, &EncoderData {}).expect("finite");
        }
    });
    assert_eq!(n, 0, "{n} heap allocations in 1000 predict/update steps");
}

/// The delayed-measurement history is a ring allocated once: stepping, fusing in time, and
/// rewinding for a late measurement allocate nothing, even with the ring full.
#[test]
fn delayed_measurements_do_not_allocate() {
    let ekf = BiasEkf::new(BiasEkfInit {
        mean: BiasEkfAugmented::default(),
        std: BiasEkfAugmented { x: 0.1, y: 0.1, phi: 0.05, b: 0.02 },
        process_noise: ProcessNoise::Density(BiasEkfAugmented { b: 1e-4, ..Default::default() }),
        input_noise: InputNoise::Density(UnicycleInput { v: 0.05, omega: 0.02 }),
        params: UnicycleParams::default(),
        measurement_noise: UnicycleNoise { range_bearing: RangeBearing { range: 0.1, bearing: 0.01 } },
    })
    .expect("valid");
    let mut delayed = estimator_core::delayed::Delayed::new(ekf, 1.0, 100).expect("valid window and capacity");
    let landmark = RangeBearingData { xa: 10.0, ya: 5.0 };
    let u = UnicycleInput { v: 1.0, omega: 0.1 };
    let n = allocations_in(|| {
        for k in 0..1000 {
            delayed.predict(&u, 0.005).expect("finite");
            if k % 10 == 5 {
                let z = RangeBearing { range: 11.0 - 0.005 * k as f64, bearing: 0.45 };
                delayed.update(&z, &landmark, delayed.time() - 0.0123).expect("fused late");
            }
        }
    });
    assert_eq!(n, 0, "{n} heap allocations in 1000 steps with 100 late measurements");
    // A clone keeps the ring's capacity, so it does not allocate on its next steps either.
    let mut copy = delayed.clone();
    let z = RangeBearing { range: 6.0, bearing: 0.45 };
    let n = allocations_in(|| {
        copy.predict(&u, 0.005).expect("finite");
        copy.update(&z, &landmark, copy.time() - 0.0123).expect("fused late");
    });
    assert_eq!(n, 0, "{n} heap allocations after a clone");
}
