//! The structural identifiability check on the repository's filters (all identifiable) and on
//! two deliberately broken models, flagged with the right names.

use estimator_core::offline::identifiability::identifiability;
use estimator_core::{InputNoise, ProcessNoise};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

fn landmark(rng: &mut StdRng) -> (f64, f64) {
    (rng.random_range(-10.0..10.0), rng.random_range(-10.0..10.0))
}

#[test]
fn the_lecture_filters_are_identifiable() {
    use models::unicycle::*;
    let mut rng = StdRng::seed_from_u64(1);
    let noise = UnicycleNoise { range_bearing: RangeBearing { range: 0.1, bearing: 0.01 } };
    let ekf = BiasOffsetEkf::new(BiasOffsetEkfInit {
        mean: BiasOffsetEkfAugmented { x: 0.0, y: 0.0, phi: 0.3, b: 0.01, d: 0.4 },
        std: BiasOffsetEkfAugmented { x: 0.5, y: 0.5, phi: 0.1, b: 0.02, d: 0.2 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::default(),
        params: UnicycleParams::default(),
        measurement_noise: noise,
    })
    .expect("valid");
    let input = |r: &mut StdRng| UnicycleInput { v: r.random_range(0.5..1.5), omega: r.random_range(-0.5..0.5) };
    let data = |r: &mut StdRng| {
        let (xa, ya) = landmark(r);
        RangeBearingData { xa, ya }
    };
    let v = identifiability(&ekf, RangeBearing::observed(), input, data, 10, 0.1, 5, 1.0, &mut rng);
    assert!(v.identifiable(), "{}", v.verdict());
    assert!(v.verdict().starts_with("identifiable (rank 5 of 5 at 5 random points"), "{}", v.verdict());

    use models::pendulum::*;
    let ekf = FrictionEkf::new(FrictionEkfInit {
        mean: FrictionEkfAugmented { theta: 2.5, omega: 0.0, k1: 2e-4 },
        std: FrictionEkfAugmented { theta: 0.1, omega: 0.5, k1: 1e-4 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::default(),
        params: PendulumParams::default(),
        measurement_noise: PendulumNoise { encoder: Encoder { angle: 1e-3 } },
    })
    .expect("valid");
    let v = identifiability(
        &ekf,
        Encoder::observed(),
        |_| PendulumInput {},
        |_| EncoderData {},
        20,
        0.01,
        5,
        1.0,
        &mut rng,
    );
    assert!(v.identifiable(), "{}", v.verdict());

    use models::commanded::{self as c};
    let ekf = c::BiasScaleEkf::new(c::BiasScaleEkfInit {
        mean: c::BiasScaleEkfAugmented { x: 0.0, y: 0.0, phi: 0.3, b: 0.01, s: 1.0 },
        std: c::BiasScaleEkfAugmented { x: 0.5, y: 0.5, phi: 0.1, b: 0.02, s: 0.1 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::default(),
        params: c::CommandedUnicycleParams::default(),
        measurement_noise: c::CommandedUnicycleNoise { range_bearing: c::RangeBearing { range: 0.1, bearing: 0.01 } },
    })
    .expect("valid");
    let v = identifiability(
        &ekf,
        c::RangeBearing::observed(),
        |r| c::CommandedUnicycleInput { v: r.random_range(0.5..1.5), omega: r.random_range(-0.5..0.5) },
        |r| {
            let (xa, ya) = landmark(r);
            c::RangeBearingData { xa, ya }
        },
        10,
        0.1,
        5,
        1.0,
        &mut rng,
    );
    assert!(v.identifiable(), "{}", v.verdict());

    use models::motor::*;
    let ekf = TorqueConstantEkf::new(TorqueConstantEkfInit {
        mean: TorqueConstantEkfAugmented { w: 10.0, i: 1.0, kt: 0.05 },
        std: TorqueConstantEkfAugmented { w: 1.0, i: 0.5, kt: 0.01 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::default(),
        params: DcMotorParams::default(),
        measurement_noise: DcMotorNoise { tachometer: Tachometer { speed: 0.1 } },
    })
    .expect("valid");
    let v = identifiability(
        &ekf,
        Tachometer::observed(),
        |r| DcMotorInput { v: r.random_range(-6.0..6.0) },
        |_| TachometerData {},
        20,
        0.001,
        5,
        1.0,
        &mut rng,
    );
    assert!(v.identifiable(), "{}", v.verdict());

    // The examples' models, declared as a user would.
    use examples::cases::lidar_misalignment as lidar;
    let ekf = lidar::BiasAlignmentEkf::new(lidar::BiasAlignmentEkfInit {
        mean: lidar::BiasAlignmentEkfAugmented { x: 0.0, y: 0.0, phi: 0.3, b: 0.01, alpha: 0.05 },
        std: lidar::BiasAlignmentEkfAugmented { x: 0.5, y: 0.5, phi: 0.1, b: 0.02, alpha: 0.05 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::default(),
        params: lidar::MisalignedLidarParams::default(),
        measurement_noise: lidar::MisalignedLidarNoise {
            range_bearing: lidar::RangeBearing { range: 0.1, bearing: 0.01 },
        },
    })
    .expect("valid");
    let v = identifiability(
        &ekf,
        lidar::RangeBearing::observed(),
        |r| lidar::MisalignedLidarInput { v: r.random_range(0.5..1.5), omega: r.random_range(-0.5..0.5) },
        |r| {
            let (xa, ya) = landmark(r);
            lidar::RangeBearingData { xa, ya }
        },
        10,
        0.1,
        5,
        1.0,
        &mut rng,
    );
    assert!(v.identifiable(), "lidar misalignment: {}", v.verdict());

    use examples::cases::unknown_speed as speed;
    let ekf = speed::SpeedEkf::new(speed::SpeedEkfInit {
        mean: speed::SpeedEkfAugmented { x: 0.0, y: 0.0, phi: 0.3, v: 1.0 },
        std: speed::SpeedEkfAugmented { x: 0.5, y: 0.5, phi: 0.1, v: 0.5 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::default(),
        params: speed::NoSpeedSensorParams::default(),
        measurement_noise: speed::NoSpeedSensorNoise {
            range_bearing: speed::RangeBearing { range: 0.1, bearing: 0.01 },
        },
    })
    .expect("valid");
    let v = identifiability(
        &ekf,
        speed::RangeBearing::observed(),
        |r| speed::NoSpeedSensorInput { omega: r.random_range(-0.5..0.5) },
        |r| {
            let (xa, ya) = landmark(r);
            speed::RangeBearingData { xa, ya }
        },
        10,
        0.1,
        5,
        1.0,
        &mut rng,
    );
    assert!(v.identifiable(), "unknown speed: {}", v.verdict());
}

estimator_core::model! {
    /// Two gains that enter only as their product.
    pub model Product {
        states { x }
        inputs { u }
        params { a = 2.0, b = 0.5 }
        process(dt) { x = x + dt * a * b * u; }
        observation Position() { p = x; }
        filter Gains estimates { a, b }
    }
}

estimator_core::model! {
    /// A lidar offset d ahead of the axle, checked with a bearing-only sensor at the vehicle's
    /// centre: only the lidar's range reads d (a parameter no equation reads is a compile error),
    /// and the bearings alone cannot tell it.
    pub model Centred {
        states { x, y, #[angle] phi }
        inputs { v, omega }
        params { d = 0.3 }
        process(dt) {
            x = x + dt * v * phi.cos();
            y = y + dt * v * phi.sin();
            phi = phi + dt * omega;
        }
        observation Bearing(xa, ya) { #[angle] bearing = (ya - y).atan2(xa - x) - phi; }
        observation LidarRange(xb, yb) {
            range = ((xb - x - d * phi.cos()).powi(2) + (yb - y - d * phi.sin()).powi(2)).sqrt();
        }
        filter Offset estimates { d }
    }
}

/// The two gains' filter, a and b at 2 and 0.5 (their product 1, as declared).
fn gains() -> Gains {
    gains_with_std(0.1, 0.5, 0.5)
}

/// The same with x's prior sigma given (0: x known exactly).
fn gains_with_x_std(x_std: f64) -> Gains {
    gains_with_std(x_std, 0.5, 0.5)
}

/// The same with the prior sigmas of x, a and b given.
fn gains_with_std(x: f64, a: f64, b: f64) -> Gains {
    Gains::new(GainsInit {
        mean: GainsAugmented { x: 0.0, a: 2.0, b: 0.5 },
        std: GainsAugmented { x, a, b },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::default(),
        params: ProductParams::default(),
        measurement_noise: ProductNoise { position: Position { p: 0.1 } },
    })
    .expect("valid")
}

#[test]
fn broken_models_are_flagged_with_the_right_names() {
    let mut rng = StdRng::seed_from_u64(2);
    let ekf = gains();
    let v = identifiability(
        &ekf,
        Position::observed(),
        |r| ProductInput { u: r.random_range(-1.0..1.0) },
        |_| PositionData {},
        10,
        0.1,
        5,
        0.5,
        &mut rng,
    );
    assert_eq!(v.rank, 2, "{}", v.verdict());
    assert!(
        v.verdict().contains("a and b trade against each other") || v.verdict().contains("b and a trade"),
        "{}",
        v.verdict()
    );
    // A product's factors: the unseen direction scales them, and the verdict says what to do.
    assert_eq!(v.scaling, [true], "{}", v.verdict());
    assert!(v.verdict().contains("declare them #[positive]"), "{}", v.verdict());
    // Each factor is seen by itself: nothing to consider.
    assert!(v.unseen_components().is_empty(), "{}", v.verdict());
    assert!(!v.verdict().contains("consider"), "{}", v.verdict());

    let ekf = Offset::new(OffsetInit {
        mean: OffsetAugmented { x: 0.0, y: 0.0, phi: 0.2, d: 0.3 },
        std: OffsetAugmented { x: 0.5, y: 0.5, phi: 0.1, d: 0.2 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::default(),
        params: CentredParams::default(),
        measurement_noise: CentredNoise { bearing: Bearing { bearing: 0.01 }, lidar_range: LidarRange { range: 0.05 } },
    })
    .expect("valid");
    let v = identifiability(
        &ekf,
        Bearing::observed(),
        |r| CentredInput { v: r.random_range(0.5..1.5), omega: r.random_range(-0.5..0.5) },
        |r| {
            let (xa, ya) = landmark(r);
            BearingData { xa, ya }
        },
        10,
        0.1,
        5,
        1.0,
        &mut rng,
    );
    assert!(!v.identifiable());
    assert!(v.verdict().contains("d: not identifiable from these outputs"), "{}", v.verdict());
    assert_eq!(v.scaling, [false], "one component alone is no scaling");
    assert_eq!(v.unseen_components(), ["d"]);
    assert!(v.verdict().contains("consider them (`with_considered(&[\"d\"])`)"), "{}", v.verdict());
}

#[test]
fn a_horizon_too_short_is_undecided_and_never_names_the_measured_component() {
    // One output row (steps = 0) for three components: the rank is one whatever the model. The
    // two unseen directions must be orthogonal to the one the output does see (x), and the
    // verdict must not call the model unidentifiable.
    let mut rng = StdRng::seed_from_u64(3);
    let ekf = gains();
    let v = identifiability(
        &ekf,
        Position::observed(),
        |r| ProductInput { u: r.random_range(-1.0..1.0) },
        |_| PositionData {},
        0,
        0.1,
        3,
        0.5,
        &mut rng,
    );
    assert_eq!((v.rank, v.rows), (1, 1), "{}", v.verdict());
    assert_eq!(v.unseen.len(), 2, "{}", v.verdict());
    for u in &v.unseen {
        assert!(u[0].abs() < 1e-12, "x is measured, yet named unseen: {u:?}");
        assert!((u.norm() - 1.0).abs() < 1e-12);
    }
    assert!(v.verdict().starts_with("undecided (rank 1 of 3): too few outputs to decide: 1 rows"), "{}", v.verdict());
    assert!(!v.verdict().contains("x:"), "{}", v.verdict());
    // Nor does it tell a filter to hold components it has not decided about.
    assert!(!v.verdict().contains("consider"), "{}", v.verdict());

    // Ten steps give the structural answer again, with ten rows or more.
    let v = identifiability(
        &ekf,
        Position::observed(),
        |r| ProductInput { u: r.random_range(-1.0..1.0) },
        |_| PositionData {},
        10,
        0.1,
        3,
        0.5,
        &mut rng,
    );
    assert_eq!((v.rank, v.rows), (2, 11), "{}", v.verdict());
    assert!(v.verdict().starts_with("not identifiable (rank 2 of 3)"), "{}", v.verdict());
}

/// As many rows as components decide: three rows for three (two steps) give the product's
/// unseen direction, not "undecided"; and a component known exactly (a zero sigma) is scaled by
/// its size, not dropped: x is still seen, and the rank is still two.
#[test]
fn as_many_rows_as_components_decide_and_a_zero_sigma_component_is_still_seen() {
    let mut rng = StdRng::seed_from_u64(4);
    for x_std in [0.1, 0.0] {
        let ekf = gains_with_x_std(x_std);
        let v = identifiability(
            &ekf,
            Position::observed(),
            |r| ProductInput { u: r.random_range(-1.0..1.0) },
            |_| PositionData {},
            2,
            0.1,
            3,
            0.5,
            &mut rng,
        );
        assert_eq!((v.rank, v.rows), (2, 3), "x sigma {x_std}: {}", v.verdict());
        assert!(v.verdict().starts_with("not identifiable (rank 2 of 3)"), "x sigma {x_std}: {}", v.verdict());
        assert!(!v.verdict().contains("too few"), "x sigma {x_std}: {}", v.verdict());
        assert!(v.unseen[0][0].abs() < 1e-9, "x sigma {x_std}: x named unseen: {:?}", v.unseen);
    }
}

/// The rank does not depend on the units: the two gains' sigmas all a million times smaller or
/// larger leave the product's direction the one unseen (a rank counted against a tolerance that
/// is not relative to the largest singular value would find none, or three, of them seen).
#[test]
fn the_rank_does_not_depend_on_the_sigmas_scale() {
    for s in [1e-6, 1.0, 1e6] {
        let ekf = gains_with_std(0.1 * s, 0.5 * s, 0.5 * s);
        let v = identifiability(
            &ekf,
            Position::observed(),
            |r| ProductInput { u: r.random_range(-1.0..1.0) },
            |_| PositionData {},
            10,
            0.1,
            3,
            0.5,
            &mut StdRng::seed_from_u64(8),
        );
        assert_eq!((v.rank, v.rows), (2, 11), "sigmas times {s}: {}", v.verdict());
        assert!(v.verdict().contains("trade against each other"), "sigmas times {s}: {}", v.verdict());
    }
}

estimator_core::model! {
    /// Two gains that enter only as their sum.
    pub model Sum {
        states { x }
        inputs { u }
        params { a = 1.0, b = 2.0 }
        process(dt) { x = x + dt * (a + b) * u; }
        observation Level() { p = x; }
        filter SumGains estimates { a, b }
    }
}

/// A sum's factors trade one for one, a direction that moves them by the same amount, not by
/// the same share (at a = 1 and b = 2 the shares differ by a factor of 2): unseen, and no
/// scaling; the verdict says nothing of products.
#[test]
fn a_sum_s_direction_is_unseen_and_no_scaling() {
    let ekf = SumGains::new(SumGainsInit {
        mean: SumGainsAugmented { x: 0.0, a: 1.0, b: 2.0 },
        std: SumGainsAugmented { x: 0.1, a: 0.1, b: 0.1 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::default(),
        params: SumParams::default(),
        measurement_noise: SumNoise { level: Level { p: 0.1 } },
    })
    .expect("valid");
    let v = identifiability(
        &ekf,
        Level::observed(),
        |r| SumInput { u: r.random_range(-1.0..1.0) },
        |_| LevelData {},
        10,
        0.1,
        3,
        0.5,
        &mut StdRng::seed_from_u64(10),
    );
    assert_eq!((v.rank, v.scaling.as_slice()), (2, &[false][..]), "{}", v.verdict());
    assert!((v.unseen[0][1].abs() - v.unseen[0][2].abs()).abs() < 1e-9, "{:?}", v.unseen);
    assert!(v.verdict().contains("trade against each other"), "{}", v.verdict());
    assert!(!v.verdict().contains("product"), "{}", v.verdict());
}

estimator_core::model! {
    /// A level read through its square root: the sensor is undefined below zero.
    pub model Root {
        states { x }
        inputs { u }
        params { a = 1.0 }
        process(dt) { x = x + dt * a * u; }
        observation Sqrt() { r = x.sqrt(); }
        filter RootEkf estimates { a }
    }
}

/// Points where the sensor is undefined (x below zero: their rows are not finite and left out,
/// rank 0) do not decide: the best point's rank does. From x = -1 with a sigma of 1, most points
/// fall below zero, the first of them among them; some above, where x and the gain a are seen.
#[test]
fn the_best_point_decides_where_the_sensor_is_undefined_at_others() {
    let ekf = RootEkf::new(RootEkfInit {
        mean: RootEkfAugmented { x: -1.0, a: 1.0 },
        std: RootEkfAugmented { x: 1.0, a: 0.5 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::default(),
        params: RootParams::default(),
        measurement_noise: RootNoise { sqrt: Sqrt { r: 0.1 } },
    })
    .expect("valid");
    let v = identifiability(
        &ekf,
        Sqrt::observed(),
        |r| RootInput { u: r.random_range(-1.0..1.0) },
        |_| SqrtData {},
        10,
        0.1,
        12,
        1.0,
        &mut StdRng::seed_from_u64(9),
    );
    assert_eq!(v.rank, 2, "{}", v.verdict());
    assert!(v.identifiable(), "{}", v.verdict());
}

estimator_core::model! {
    /// A sensor that reads nothing of the state: its Jacobian is zero everywhere.
    pub model Blind {
        states { x }
        dynamics(euler) { x = 0.0 * x; }
        observation Dark() { y = 0.0 * x; }
        filter BlindEkf estimates {}
    }
}

/// Outputs that see nothing: every singular value is zero, and none of them counts (a rank
/// counted against a zero largest value would call the state identifiable).
#[test]
fn outputs_that_see_nothing_have_rank_zero() {
    let ekf = BlindEkf::new(BlindEkfInit {
        mean: BlindEkfAugmented { x: 1.0 },
        std: BlindEkfAugmented { x: 1.0 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::default(),
        params: BlindParams::default(),
        measurement_noise: BlindNoise { dark: Dark { y: 0.1 } },
    })
    .expect("valid");
    let v = identifiability(
        &ekf,
        Dark::observed(),
        |_| BlindInput {},
        |_| DarkData {},
        3,
        0.1,
        2,
        0.5,
        &mut StdRng::seed_from_u64(6),
    );
    assert_eq!((v.rank, v.rows), (0, 4), "{}", v.verdict());
    assert!(v.verdict().starts_with("not identifiable (rank 0 of 1): x: not identifiable"), "{}", v.verdict());
}

/// The observability Gramian of the two gains along a recorded run: from the filter's own
/// Jacobians (taken at a and b as they are re-estimated step by step) it finds all three
/// components observable, information no constant pair of gains could give; along the iterated
/// smoother's trajectory, where a and b are constant, it finds the product's direction unseen and
/// names it in a and b, as the identifiability check does; and so it does along the truth.
#[test]
fn the_gramian_along_the_smoothed_trajectory_does_not_see_a_product_s_factors() {
    use estimator_core::KalmanFilter;
    use estimator_core::nalgebra::Vector3;
    use estimator_core::offline::observability::{Verdict, gramian, gramian_smoothed};
    use estimator_core::offline::record::Recorder;
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = StdRng::seed_from_u64(5);
    let (dt, a, b) = (0.1, 2.0, 0.5);
    let mut x = 0.0;
    let mut start = gains();
    // Start the gains off their truth, so that the filter moves them.
    start.set_estimate(&GainsAugmented { x: 0.0, a: 2.4, b: 0.7 }).expect("valid");
    let mut recorder = Recorder::new(start);
    let mut truth = vec![Vector3::new(x, a, b)];
    for _ in 0..300 {
        let u = rng.random_range(-1.0..1.0);
        x += dt * a * b * u;
        truth.push(Vector3::new(x, a, b));
        recorder.predict(&ProductInput { u }, dt).expect("finite");
        let n: f64 = StandardNormal.sample(&mut rng);
        recorder.update(&Position { p: x + 0.1 * n }, &PositionData {}).expect("finite");
    }
    let smoothed = gramian_smoothed(&recorder, 0.0, 30.0).expect("converges");
    // Along the truth, too: the same verdict.
    let along_truth = gramian(&recorder.relinearised(&truth).expect("finite"), 0.0, 30.0).expect("points");
    assert_eq!(along_truth.rank(), 2, "{}", along_truth.report());
    assert!(recorder.relinearised(&truth[1..]).is_err(), "one mean per point");
    let (_, recording) = recorder.finish();
    let online = gramian(&recording, 0.0, 30.0).expect("points");
    assert_eq!(online.rank(), 3, "{}", online.report());
    assert_eq!(smoothed.rank(), 2, "{}", smoothed.report());
    let [vx, va, vb] = smoothed.verdicts();
    assert_eq!(vx, Verdict::Observable, "{}", smoothed.report());
    assert_eq!((va, vb), (Verdict::NotObservable, Verdict::NotObservable), "{}", smoothed.report());
    let unseen = smoothed.direction(0);
    assert!(unseen.contains(" a") && unseen.contains(" b") && !unseen.contains(" x"), "{unseen}");
}
