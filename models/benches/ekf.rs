//! Generated filters against hand-written nalgebra EKFs on the same data, and the growth of the cost
//! with the state dimension. Run with `cargo bench -p models --bench ekf`.

use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use estimator_core::KalmanFilter;
use estimator_core::{InputNoise, Jacobians, ProcessNoise};
use models::motor::*;
use models::pendulum::*;
use models::reference::{attitude_step, pendulum_step};
// Shared with `examples/bias_step.rs`, which FilterPy's comparison checks against.
use models::reference::bias_step::{DT, LANDMARK, U, Z, filters as bias_filters};
use std::hint::black_box;

mod scaling_models;

/// Predict plus one range-bearing update, from the same state every iteration.
fn bias_step(c: &mut Criterion) {
    let (generated, hand) = bias_filters();
    let z = Z;
    let mut group = c.benchmark_group("bias filter: predict + range-bearing update");
    let dual = generated.clone().with_jacobians(Jacobians::Autodiff);
    for (name, filter) in [("generated", &generated), ("dual numbers", &dual)] {
        group.bench_function(name, |b| {
            b.iter(|| {
                let mut e = filter.clone();
                e.predict(black_box(&U), black_box(DT)).expect("finite");
                black_box(e.update(black_box(&z), black_box(&LANDMARK)).expect("finite"));
                e
            })
        });
    }
    group.bench_function("hand-written", |b| {
        b.iter(|| {
            let mut e = hand;
            e.predict(black_box(U.v), black_box(U.omega), black_box(DT));
            black_box(e.update(
                black_box(z.range),
                black_box(z.bearing),
                black_box(LANDMARK.xa),
                black_box(LANDMARK.ya),
            ));
            e
        })
    });
    group.finish();
}

/// The same step in every filter kind: extended, iterated (three Gauss-Newton steps at most, a
/// tolerance no step meets) and unscented.
fn kinds_step(c: &mut Criterion) {
    use estimator_core::FilterKind;
    let (generated, _) = bias_filters();
    let mut group = c.benchmark_group("filter kinds: bias filter predict + range-bearing update");
    let iterated = FilterKind::Iterated { max_iterations: 3, tolerance: 1e-300 };
    for (name, kind) in
        [("extended", FilterKind::Extended), ("iterated, 3", iterated), ("unscented", FilterKind::UNSCENTED)]
    {
        let filter = generated.clone().with_kind(kind).expect("valid");
        group.bench_function(name, |b| {
            b.iter(|| {
                let mut e = filter.clone();
                e.predict(black_box(&U), black_box(DT)).expect("finite");
                black_box(e.update(black_box(&Z), black_box(&LANDMARK)).expect("finite"));
                e
            })
        });
    }
    group.finish();
}

/// One RK4 predict plus one encoder update.
fn pendulum_step(c: &mut Criterion) {
    let (generated, hand) = pendulum_step::filters();
    let mut group = c.benchmark_group("pendulum filter (RK4): predict + encoder update");
    let dual = generated.clone().with_jacobians(Jacobians::Autodiff);
    for (name, filter) in [("generated", &generated), ("dual numbers", &dual)] {
        group.bench_function(name, |b| {
            b.iter(|| {
                let mut e = filter.clone();
                e.predict(&PendulumInput {}, black_box(pendulum_step::DT)).expect("finite");
                black_box(e.update(black_box(&pendulum_step::Z), &EncoderData {}).expect("finite"));
                e
            })
        });
    }
    // The same filter with the RK4 step differentiated as one expression.
    let unrolled = {
        use models::pendulum::unrolled as u;
        let m = generated.mean();
        u::FrictionEkf::new(u::FrictionEkfInit {
            mean: u::FrictionEkfAugmented { theta: m[0], omega: m[1], k1: m[2] },
            std: u::FrictionEkfAugmented { theta: 0.01, omega: 0.1, k1: 1e-4 },
            process_noise: ProcessNoise::Density(u::FrictionEkfAugmented { k1: 1e-5, ..Default::default() }),
            input_noise: InputNoise::Density(u::PendulumInput {}),
            params: u::PendulumParams::default(),
            measurement_noise: u::PendulumNoise { encoder: u::Encoder { angle: 1e-3 } },
        })
        .expect("valid")
    };
    group.bench_function("generated, unrolled", |b| {
        use models::pendulum::unrolled as u;
        b.iter(|| {
            let mut e = unrolled.clone();
            e.predict(&u::PendulumInput {}, black_box(pendulum_step::DT)).expect("finite");
            let z = u::Encoder { angle: pendulum_step::Z.angle };
            black_box(e.update(black_box(&z), &u::EncoderData {}).expect("finite"));
            e
        })
    });
    group.bench_function("hand-written", |b| {
        b.iter(|| {
            let mut e = hand;
            e.predict(black_box(pendulum_step::DT));
            black_box(e.update(black_box(pendulum_step::Z.angle)));
            e
        })
    });
    group.finish();
}

/// The stiff motor at rest, estimating nothing or its torque constant, with either Jacobians.
/// The dual-number filter estimating nothing once ran 1.3x slower than the one estimating kt: its
/// input pass (one direction, every other operand constant) multiplied subnormal leftovers (see
/// `estimator_core::autodiff`). Compare with a baseline saved on a commit before the fix.
fn motor_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("stiff DC motor at rest (RK4): predict + tachometer update");
    let speed = SpeedEkf::new(SpeedEkfInit {
        mean: SpeedEkfAugmented { w: 0.0, i: 0.0 },
        std: SpeedEkfAugmented { w: 0.1, i: 0.1 },
        process_noise: ProcessNoise::Density(SpeedEkfAugmented::default()),
        input_noise: InputNoise::Density(DcMotorInput { v: 0.01 }),
        params: DcMotorParams::default(),
        measurement_noise: DcMotorNoise { tachometer: Tachometer { speed: 0.01 } },
    })
    .expect("valid");
    let kt = TorqueConstantEkf::new(TorqueConstantEkfInit {
        mean: TorqueConstantEkfAugmented { w: 0.0, i: 0.0, kt: 0.05 },
        std: TorqueConstantEkfAugmented { w: 0.1, i: 0.1, kt: 0.01 },
        process_noise: ProcessNoise::Density(TorqueConstantEkfAugmented::default()),
        input_noise: InputNoise::Density(DcMotorInput { v: 0.01 }),
        params: DcMotorParams::default(),
        measurement_noise: DcMotorNoise { tachometer: Tachometer { speed: 0.01 } },
    })
    .expect("valid");
    let at_rest = DcMotorInput { v: 0.0 };
    for jacobians in [Jacobians::Generated, Jacobians::Autodiff] {
        let name = if jacobians == Jacobians::Generated { "generated" } else { "dual numbers" };
        let filter = speed.clone().with_jacobians(jacobians);
        group.bench_function(format!("{name}, estimating nothing"), |b| {
            b.iter(|| {
                let mut e = filter.clone();
                e.predict(black_box(&at_rest), black_box(0.001)).expect("finite");
                black_box(e.update(&Tachometer { speed: black_box(0.0) }, &TachometerData {}).expect("finite"));
                e
            })
        });
        let filter = kt.clone().with_jacobians(jacobians);
        group.bench_function(format!("{name}, estimating kt"), |b| {
            b.iter(|| {
                let mut e = filter.clone();
                e.predict(black_box(&at_rest), black_box(0.001)).expect("finite");
                black_box(e.update(&Tachometer { speed: black_box(0.0) }, &TachometerData {}).expect("finite"));
                e
            })
        });
    }
    group.finish();
}

/// A measurement that arrives k steps late: rewind, split the step, fuse, replay k steps.
fn delayed_rewind(c: &mut Criterion) {
    let (generated, _) = bias_filters();
    let mut delayed = estimator_core::delayed::Delayed::new(generated, 10.0, 200).expect("valid window and capacity");
    for _ in 0..150 {
        delayed.predict(&U, DT).expect("finite");
    }
    let z = Z;
    let mut group = c.benchmark_group("delayed measurement: rewind and replay k steps");
    group.bench_function("in time (k = 0)", |b| {
        b.iter_batched(
            || delayed.clone(),
            |mut d| {
                black_box(d.update(&z, &LANDMARK, d.time()).expect("fused"));
                d // dropped outside the timing
            },
            BatchSize::SmallInput,
        )
    });
    for k in [1usize, 10, 100] {
        let at = delayed.time() - (k as f64 - 0.5) * DT;
        group.bench_with_input(BenchmarkId::from_parameter(k), &at, |b, &at| {
            b.iter_batched(
                || delayed.clone(),
                |mut d| {
                    black_box(d.update(&z, &LANDMARK, at).expect("fused"));
                    d
                },
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();
}

macro_rules! scaling_case {
    ($group:expr, $module:ident, $n:expr) => {{
        use scaling_models::$module::*;
        type Aug = SlamEkfAugmented;
        let mut mean = <Aug as estimator_core::NamedVector<{ 3 + 2 * $n }>>::to_vector(&Aug::default());
        let mut std = mean;
        for i in 0..$n {
            mean[3 + 2 * i] = 5.0 + i as f64;
            mean[4 + 2 * i] = 3.0 - i as f64;
        }
        std.fill(0.1);
        let ekf = SlamEkf::new(SlamEkfInit {
            mean: <Aug as estimator_core::NamedVector<{ 3 + 2 * $n }>>::from_vector(&mean),
            std: <Aug as estimator_core::NamedVector<{ 3 + 2 * $n }>>::from_vector(&std),
            process_noise: ProcessNoise::Density(Aug::default()),
            input_noise: InputNoise::Density(LandmarksInput { v: 0.05, omega: 0.02 }),
            params: LandmarksParams::default(),
            measurement_noise: LandmarksNoise { range_bearing: RangeBearing { range: 0.1, bearing: 0.01 } },
        })
        .expect("valid");
        let mut select = <RangeBearingData as estimator_core::NamedVector<$n>>::to_vector(&RangeBearingData::default());
        select[$n / 2] = 1.0;
        let data = <RangeBearingData as estimator_core::NamedVector<$n>>::from_vector(&select);
        let z = RangeBearing { range: 6.0, bearing: 0.5 };
        $group.bench_with_input(BenchmarkId::from_parameter(3 + 2 * $n), &ekf, |b, ekf| {
            b.iter(|| {
                let mut e = ekf.clone();
                e.predict(black_box(&LandmarksInput { v: 1.0, omega: 0.1 }), black_box(DT)).expect("finite");
                black_box(e.update(black_box(&z), black_box(&data)).expect("finite"));
                e
            })
        });
    }};
}

/// Pose plus N landmark positions as augmented parameters: 3 + 2N states.
fn scaling(c: &mut Criterion) {
    let mut group = c.benchmark_group("state dimension 3 + 2N: predict + update");
    scaling_case!(group, n1, 1);
    scaling_case!(group, n5, 5);
    scaling_case!(group, n10, 10);
    scaling_case!(group, n20, 20);
    group.finish();
}

/// The 3-D attitude and three gyro biases (an error-state EKF, a mean of 7, P of 6): one IMU
/// sample, a predict with the gyro and an update with the accelerometer, from the same state.
fn attitude_step(c: &mut Criterion) {
    use models::attitude::{self, autodiff};
    let mut group = c.benchmark_group("attitude (error-state, 6 dof): predict + gravity update");
    let (symbolic, dual) = attitude_step::filters();
    group.bench_function("generated", |b| {
        b.iter(|| {
            let mut e = symbolic.clone();
            e.predict(black_box(&attitude_step::U), black_box(attitude_step::DT)).expect("finite");
            black_box(e.update(black_box(&attitude_step::Z), &attitude::GravityData {}).expect("finite"));
            e
        })
    });
    group.bench_function("dual numbers", |b| {
        b.iter(|| {
            let mut e = dual.clone();
            let u = attitude_step::U;
            let u = autodiff::AttitudeInput { w_x: u.w_x, w_y: u.w_y, w_z: u.w_z };
            e.predict(black_box(&u), black_box(attitude_step::DT)).expect("finite");
            let z = attitude_step::Z;
            let z = autodiff::Gravity { f_x: z.f_x, f_y: z.f_y, f_z: z.f_z };
            black_box(e.update(black_box(&z), &autodiff::GravityData {}).expect("finite"));
            e
        })
    });
    group.finish();
}

criterion_group!(benches, bias_step, kinds_step, pendulum_step, motor_step, delayed_rewind, scaling, attitude_step);
criterion_main!(benches);
