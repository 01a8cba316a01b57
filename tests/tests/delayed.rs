//! Out-of-sequence measurements: delaying every measurement's arrival by a random amount within
//! the window gives the estimates of the time-ordered log; a measurement past the window is
//! refused and the filter is left bit for bit as it was.

use estimator_core::KalmanFilter;
use estimator_core::delayed::{Delayed, DelayedError, HistoryLimit, MAX_CAPACITY};
use estimator_core::{InputNoise, Model, NamedVector, ProcessNoise};
use models::unicycle::*;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const DT: f64 = 0.01;

/// The delayed bias filter of these tests.
type Late = Delayed<BiasEkf, RangeBearing, 3, 2, 2, 4, 4, 2, 2>;
const STEPS: usize = 3000;

fn filter() -> BiasEkf {
    BiasEkf::new(BiasEkfInit {
        mean: BiasEkfAugmented { x: 0.0, y: 0.0, phi: 0.1, b: 0.0 },
        std: BiasEkfAugmented { x: 0.1, y: 0.1, phi: 0.05, b: 0.02 },
        process_noise: ProcessNoise::Density(BiasEkfAugmented { b: 1e-3, ..Default::default() }),
        input_noise: InputNoise::Density(UnicycleInput { v: 0.05, omega: 0.02 }),
        params: UnicycleParams { b: 0.0, d: 0.3 },
        measurement_noise: UnicycleNoise { range_bearing: RangeBearing { range: 0.1, bearing: 0.02 } },
    })
    .expect("valid")
}

fn input(k: usize) -> UnicycleInput {
    UnicycleInput { v: 1.0 + 0.3 * (k as f64 * 0.01).sin(), omega: 0.2 * (k as f64 * 0.003).cos() }
}

/// Sightings at random times (off the input grid), from a truth driven by the same inputs.
fn sightings(rng: &mut StdRng) -> Vec<(f64, RangeBearing, RangeBearingData)> {
    let landmarks = [(5.0, 5.0), (-4.0, 6.0), (0.0, -7.0), (9.0, -2.0)];
    let params = UnicycleParams { b: 0.01, d: 0.3 }.to_vector();
    let mut truth = vec![UnicycleState { x: 0.0, y: 0.0, phi: 0.1 }.to_vector()];
    for k in 0..STEPS {
        let x = *truth.last().unwrap();
        truth.push(<Unicycle as Model<3, 2, 2>>::process(&x, &input(k).to_vector(), &params, DT));
    }
    let mut out: Vec<(f64, RangeBearing, RangeBearingData)> = (0..400)
        .map(|i| {
            let at = rng.random_range(0.001..(STEPS as f64 * DT - 0.001));
            let x = truth[(at / DT) as usize];
            let (xa, ya) = landmarks[i % landmarks.len()];
            let (xs, ys) = (x[0] + 0.3 * x[2].cos(), x[1] + 0.3 * x[2].sin());
            let z = RangeBearing {
                range: ((xa - xs).powi(2) + (ya - ys).powi(2)).sqrt() + rng.random_range(-0.1..0.1),
                bearing: (ya - ys).atan2(xa - xs) - x[2] + rng.random_range(-0.02..0.02),
            };
            (at, z, RangeBearingData { xa, ya })
        })
        .collect();
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    out
}

/// The same log in time order: each step cut at the measurements inside it.
fn time_ordered(measurements: &[(f64, RangeBearing, RangeBearingData)]) -> BiasEkf {
    let mut ekf = filter();
    let (mut t, mut next) = (0.0_f64, 0);
    for k in 0..STEPS {
        let end = t + DT;
        let mut cur = t;
        while next < measurements.len() && measurements[next].0 < end {
            let (at, z, data) = measurements[next];
            if at > cur {
                ekf.predict(&input(k), at - cur).expect("finite");
                cur = at;
            }
            ekf.update(&z, &data).expect("finite");
            next += 1;
        }
        ekf.predict(&input(k), end - cur).expect("finite");
        t = end;
    }
    ekf
}

#[test]
fn delayed_arrivals_give_the_time_ordered_estimates() {
    for seed in 0..3 {
        let mut rng = StdRng::seed_from_u64(seed);
        let measurements = sightings(&mut rng);
        let reference = time_ordered(&measurements);
        // Each arrives up to 0.5 s late, in arrival order; the window is 1 s.
        let mut arrivals: Vec<(f64, usize)> =
            measurements.iter().enumerate().map(|(i, m)| (m.0 + rng.random_range(0.0..0.5), i)).collect();
        arrivals.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut delayed = Delayed::new(filter(), 1.0, 200).expect("valid window and capacity");
        let mut next = 0;
        let mut rewound = 0;
        for k in 0..STEPS {
            delayed.predict(&input(k), DT).expect("finite");
            while next < arrivals.len() && (arrivals[next].0 <= delayed.time() || k == STEPS - 1) {
                let (at, z, data) = measurements[arrivals[next].1];
                if at < delayed.time() {
                    rewound += 1;
                }
                delayed.update(&z, &data, at).expect("within the window");
                next += 1;
            }
        }
        assert_eq!(next, arrivals.len());
        assert!(rewound > 350, "{rewound} of 400 arrived late");
        let (a, b) = (delayed.filter(), &reference);
        let scale = b.covariance().abs().max();
        assert!(
            (a.mean() - b.mean()).norm() < 1e-12 * b.mean().abs().max(),
            "seed {seed}: {} vs {}",
            a.mean(),
            b.mean()
        );
        assert!((a.covariance() - b.covariance()).norm() < 1e-12 * scale, "seed {seed}");
    }
}

#[test]
fn a_measurement_past_the_window_is_refused_and_changes_nothing() {
    let mut delayed = Delayed::new(filter(), 1.0, 500).expect("valid window and capacity");
    for k in 0..300 {
        delayed.predict(&input(k), DT).expect("finite");
    }
    let z = RangeBearing { range: 7.0, bearing: 0.3 };
    let data = RangeBearingData { xa: 5.0, ya: 5.0 };
    delayed.update(&z, &data, 2.5).expect("0.5 s late is inside the window");
    let bits = |d: &Late| {
        let f = d.filter();
        (f.mean().map(f64::to_bits), f.covariance().map(f64::to_bits), d.time().to_bits(), d.oldest().to_bits())
    };
    let before = bits(&delayed);
    let err = delayed.update(&z, &data, 1.5).unwrap_err();
    assert!(matches!(err, DelayedError::TooOld { limit: HistoryLimit::Window { seconds: 1.0 }, .. }), "{err}");
    let message = err.to_string();
    assert!(message.contains("t = 1.5 s") && message.contains("set by the rewind window of 1 s"), "{message}");
    assert_eq!(bits(&delayed), before);
    // Ahead of the filter, and not finite: refused too.
    assert!(matches!(delayed.update(&z, &data, 3.5), Err(DelayedError::Ahead { .. })));
    assert!(matches!(delayed.update(&z, &data, f64::NAN), Err(DelayedError::NonFiniteTime { .. })));
    // A late measurement the filter cannot fuse (a landmark at the sensor) leaves all as it was.
    let x = delayed.filter().mean();
    let at_sensor = RangeBearingData { xa: x[0] + 0.3 * x[2].cos(), ya: x[1] + 0.3 * x[2].sin() };
    let _ = delayed.update(&z, &at_sensor, 2.9);
    let before = bits(&delayed);
    let err = delayed.update(&RangeBearing { range: f64::NAN, bearing: 0.0 }, &data, 2.8).unwrap_err();
    assert!(matches!(err, DelayedError::Filter(_)), "{err}");
    assert_eq!(bits(&delayed), before);
    assert!(delayed.update(&z, &data, 2.8).is_ok(), "and the history is intact: the same time fuses after");
}

/// A measurement stamped exactly at a step boundary is fused at that time, as in time order.
#[test]
fn a_measurement_on_a_step_boundary_is_fused_at_its_time() {
    let z = RangeBearing { range: 7.0, bearing: 0.6 };
    let data = RangeBearingData { xa: 5.0, ya: 5.0 };
    let mut ordered = filter();
    ordered.predict(&input(0), 1.0).expect("valid");
    ordered.update(&z, &data).expect("valid");
    ordered.predict(&input(1), 1.0).expect("valid");
    let mut delayed = Delayed::new(filter(), 5.0, 10).expect("valid window and capacity");
    delayed.predict(&input(0), 1.0).expect("valid");
    delayed.predict(&input(1), 1.0).expect("valid");
    delayed.update(&z, &data, 1.0).expect("inside the window");
    let got = delayed.filter().mean();
    assert!((got - ordered.mean()).norm() < 1e-12, "{got} vs {}", ordered.mean());
}

/// The ring keeps `capacity` steps, and a measurement older than the oldest is refused with its
/// age and the limit that set the oldest time; one exactly at the oldest step's start is fused.
#[test]
fn the_capacity_and_the_window_bound_the_rewind_exactly() {
    let z = RangeBearing { range: 7.0, bearing: 0.6 };
    let data = RangeBearingData { xa: 5.0, ya: 5.0 };
    // Capacity 3, a long window: steps of 1 s to t = 10 keep the steps from 7, 8 and 9.
    let mut by_count = Delayed::new(filter(), 100.0, 3).expect("valid window and capacity");
    // Window 2 s, a large capacity: steps of 0.5 s to t = 10 keep those from 8 on.
    let mut by_age = Delayed::new(filter(), 2.0, 100).expect("valid window and capacity");
    for k in 0..20 {
        if k < 10 {
            by_count.predict(&input(k), 1.0).expect("valid");
        }
        by_age.predict(&input(k), 0.5).expect("valid");
    }
    for (delayed, oldest, limit) in [
        (&mut by_count, 7.0, HistoryLimit::Capacity { steps: 3 }),
        (&mut by_age, 8.0, HistoryLimit::Window { seconds: 2.0 }),
    ] {
        assert_eq!(delayed.oldest(), oldest);
        assert_eq!(delayed.limit(), limit);
        let err = delayed.update(&z, &data, oldest - 0.5).unwrap_err();
        assert_eq!(err, DelayedError::TooOld { time: oldest - 0.5, age: 10.5 - oldest, oldest, limit });
        delayed.update(&z, &data, oldest).expect("at the oldest time");
    }
    let err = by_count.update(&z, &data, 6.0).unwrap_err().to_string();
    assert!(err.contains("set by the history's capacity of 3 steps"), "{err}");
    // Before anything was forgotten, the history's start limits it: nothing before t = 0.
    let mut young = Delayed::new(filter(), 5.0, 10).expect("valid window and capacity");
    assert_eq!((young.oldest(), young.limit()), (0.0, HistoryLimit::Start));
    young.predict(&input(0), 1.0).expect("valid");
    let err = young.update(&z, &data, -0.5).unwrap_err();
    assert_eq!(err, DelayedError::TooOld { time: -0.5, age: 1.5, oldest: 0.0, limit: HistoryLimit::Start });
    assert!(err.to_string().contains("the start of the history"), "{err}");
}

/// The step that holds the window's start stays in the ring: a measurement inside the window but
/// inside a step that began before it is fused at its time, as in time order (the ring used to
/// forget that step, refusing the measurement as too old); one before the window's start is refused.
#[test]
fn a_measurement_in_the_step_across_the_window_start_is_fused() {
    let z = RangeBearing { range: 7.0, bearing: 0.6 };
    let data = RangeBearingData { xa: 5.0, ya: 5.0 };
    // Steps of 0.25 s to t = 10 with a window of 2.1 s: its start, 7.9, is inside the step from 7.75.
    let mut delayed = Delayed::new(filter(), 2.1, 100).expect("valid window and capacity");
    for k in 0..40 {
        delayed.predict(&input(k), 0.25).expect("valid");
    }
    assert_eq!((delayed.oldest(), delayed.limit()), (10.0 - 2.1, HistoryLimit::Window { seconds: 2.1 }));
    let err = delayed.update(&z, &data, 7.85).unwrap_err();
    assert!(matches!(err, DelayedError::TooOld { limit: HistoryLimit::Window { .. }, .. }), "{err}");
    delayed.update(&z, &data, 7.95).expect("inside the window");
    let mut ordered = filter();
    for k in 0..40 {
        if k == 31 {
            // The step from 7.75 to 8, cut at 7.95.
            ordered.predict(&input(k), 7.95 - 7.75).expect("valid");
            ordered.update(&z, &data).expect("valid");
            ordered.predict(&input(k), 8.0 - 7.95).expect("valid");
        } else {
            ordered.predict(&input(k), 0.25).expect("valid");
        }
    }
    let (a, b) = (delayed.filter(), &ordered);
    assert!((a.mean() - b.mean()).norm() < 1e-12, "{} vs {}", a.mean(), b.mean());
    assert!((a.covariance() - b.covariance()).norm() < 1e-12 * b.covariance().norm());
}

/// `new` refuses a window that is not finite and positive and a capacity of 0 or above
/// `MAX_CAPACITY`, by value, instead of running with no limit, refusing everything, or
/// aborting on a 31 GB allocation.
#[test]
fn new_refuses_a_bad_window_or_capacity() {
    for window in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 0.0, -0.0, -1.0] {
        match Late::new(filter(), window, 10).err() {
            Some(DelayedError::InvalidWindow { window: w }) => assert!(w.to_bits() == window.to_bits()),
            other => panic!("window {window}: {other:?}"),
        }
    }
    let err = Late::new(filter(), -1.0, 10).err().expect("refused");
    assert_eq!(err.to_string(), "rewind window -1 s is invalid: it must be finite and positive");
    for capacity in [0, MAX_CAPACITY + 1, 100_000_000, usize::MAX] {
        let err = Late::new(filter(), 1.0, capacity).err();
        assert_eq!(err, Some(DelayedError::InvalidCapacity { capacity, max: MAX_CAPACITY }), "{capacity}");
    }
    let err = Late::new(filter(), 1.0, 100_000_000).err().expect("refused").to_string();
    assert!(err.contains("100000000 steps is invalid") && err.contains("at most 1000000"), "{err}");
    // The smallest window and capacity that are valid.
    let mut tiny = Late::new(filter(), f64::MIN_POSITIVE, 1).expect("valid");
    tiny.predict(&input(0), 0.5).expect("valid");
    tiny.predict(&input(1), 0.5).expect("valid");
    assert_eq!((tiny.oldest(), tiny.limit()), (1.0, HistoryLimit::Window { seconds: f64::MIN_POSITIVE }));
    tiny.update(&RangeBearing { range: 7.0, bearing: 0.6 }, &RangeBearingData { xa: 5.0, ya: 5.0 }, 1.0).expect("now");
}

/// A window shorter than one step still rewinds inside the last step; a measurement at the
/// current time is an ordinary update.
#[test]
fn a_window_shorter_than_a_step_and_a_measurement_now() {
    let z = RangeBearing { range: 7.0, bearing: 0.6 };
    let data = RangeBearingData { xa: 5.0, ya: 5.0 };
    let mut delayed = Delayed::new(filter(), 0.1, 10).expect("valid window and capacity");
    let mut ordered = filter();
    for k in 0..3 {
        delayed.predict(&input(k), 1.0).expect("valid");
        ordered.predict(&input(k), if k < 2 { 1.0 } else { 0.95 }).expect("valid");
    }
    assert!((delayed.oldest() - 2.9).abs() < 1e-15, "{}", delayed.oldest());
    delayed.update(&z, &data, 2.95).expect("inside the window, inside the last step");
    ordered.update(&z, &data).expect("valid");
    ordered.predict(&input(2), 0.05).expect("valid");
    assert!((delayed.filter().mean() - ordered.mean()).norm() < 1e-12);
    delayed.update(&z, &data, 3.0).expect("now");
    ordered.update(&z, &data).expect("valid");
    assert!((delayed.filter().mean() - ordered.mean()).norm() < 1e-12);
}

/// Two measurements at one time are fused in arrival order, as in time order, whether the
/// second arrives before or after the next step.
#[test]
fn measurements_at_one_time_are_fused_in_arrival_order() {
    let (z1, z2) = (RangeBearing { range: 7.0, bearing: 0.6 }, RangeBearing { range: 6.0, bearing: 0.9 });
    let (d1, d2) = (RangeBearingData { xa: 5.0, ya: 5.0 }, RangeBearingData { xa: 2.0, ya: 6.0 });
    let mut ordered = filter();
    ordered.predict(&input(0), 1.0).expect("valid");
    ordered.update(&z1, &d1).expect("valid");
    ordered.update(&z2, &d2).expect("valid");
    ordered.predict(&input(1), 1.0).expect("valid");
    let mut delayed = Delayed::new(filter(), 5.0, 10).expect("valid window and capacity");
    delayed.predict(&input(0), 1.0).expect("valid");
    delayed.update(&z1, &d1, 1.0).expect("now");
    delayed.predict(&input(1), 1.0).expect("valid");
    delayed.update(&z2, &d2, 1.0).expect("inside the window");
    assert!(
        (delayed.filter().mean() - ordered.mean()).norm() < 1e-12,
        "{} vs {}",
        delayed.filter().mean(),
        ordered.mean()
    );
}

/// A delayed measurement that the filter rejects after the rewind leaves the ring as it was:
/// the next delayed measurement gives what it gives on a copy that never saw the rejected one.
#[test]
fn a_rejected_rewind_restores_the_ring() {
    let z = RangeBearing { range: 7.0, bearing: 0.6 };
    let data = RangeBearingData { xa: 5.0, ya: 5.0 };
    let mut delayed = Delayed::new(filter(), 5.0, 20).expect("valid window and capacity");
    for k in 0..6 {
        delayed.predict(&input(k), 0.5).expect("valid");
    }
    let untouched = delayed.clone();
    let bad = RangeBearingData { xa: f64::NAN, ya: 5.0 };
    for at in [1.25, 1.5] {
        assert!(matches!(delayed.update(&z, &bad, at), Err(DelayedError::Filter(_))), "at {at}");
    }
    let mut copy = untouched;
    for d in [&mut delayed, &mut copy] {
        // Inside the step from 1.0 to 1.5, which the rejected update at 1.5 had set aside.
        d.update(&z, &data, 1.25).expect("valid");
        d.predict(&input(6), 0.5).expect("valid");
    }
    assert_eq!(delayed.filter().mean(), copy.filter().mean());
    assert_eq!(delayed.filter().covariance(), copy.filter().covariance());
    assert_eq!((delayed.time(), delayed.oldest()), (copy.time(), copy.oldest()));
}
