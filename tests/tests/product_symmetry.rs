//! Two parameters that enter only as their product: a motor's gain and inverse inertia. No data
//! tells them apart (scaling one up and the other down by the same factor changes nothing), and
//! a filter in the wrong coordinates says otherwise. In the parameters' own units the unseen
//! direction (a, -b) turns as the estimates move, so the extended filter's Jacobians, taken at
//! the moving estimates, give information along it; declared `#[positive]`, the filter holds
//! ln a and ln b, in which the symmetry is a translation: the product's logarithm is their sum,
//! its Jacobian always along (1, 1), and the unseen direction (1, -1) stays unseen, for every
//! filter kind. (This is the invariant error of the scaling group, as a rotation's error on the
//! tangent space is the rotation group's.)

use estimator_core::consistency::chi2_interval;
use estimator_core::offline::identifiability::identifiability;
use estimator_core::offline::observability::{gramian, overconfidence, overconfidence_smoothed};
use estimator_core::offline::record::Recorder;
use estimator_core::{FilterKind, InputNoise, KalmanFilter, ProcessNoise};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};

estimator_core::model! {
    /// The motor's speed driven by a command u, the factors in their own units.
    pub model Motor {
        states { omega }
        inputs { u }
        params { gain = 2.0, inv_inertia = 0.5 }
        process(dt) { omega = omega + dt * gain * inv_inertia * u; }
        observation Tachometer() { w = omega; }
        filter Factors estimates { gain, inv_inertia }
    }
}

estimator_core::model! {
    /// The same motor with both factors kept positive.
    pub model PositiveMotor {
        states { omega }
        inputs { u }
        params { #[positive] gain = 2.0, #[positive] inv_inertia = 0.5 }
        process(dt) { omega = omega + dt * gain * inv_inertia * u; }
        observation Tach() { w = omega; }
        filter PositiveFactors estimates { gain, inv_inertia }
    }
}

const DT: f64 = 0.1;
const SEEDS: u64 = 50;

/// A run's end: the NEES of the two factors, the product's error, and the recorder.
type End<K> = (f64, f64, Recorder<K, 1, 1, 2, 3, 3>);

/// 30 s of commands and tachometer readings (0.1 rad/s) from a speed of 0 +- 0.1, the factors
/// drawn from the filter's own prior (gain 2 +- 0.5, inverse inertia 0.5 +- 0.2: a normal in
/// their units, or a lognormal of that spread for the positive ones), as the NEES assumes.
macro_rules! run {
    ($name:ident, $filter:ident, $init:ident, $mean:ident, $params:ident, $noise:ident, $input:ident,
     $obs:ident, $data:ident, $field:ident, $draw:expr) => {
        fn $name(seed: u64, kind: FilterKind) -> End<$filter> {
            let mut rng = StdRng::seed_from_u64(seed);
            let normal = |rng: &mut StdRng| -> f64 { StandardNormal.sample(rng) };
            let filter = $filter::new($init {
                mean: $mean { omega: 0.0, gain: 2.0, inv_inertia: 0.5 },
                std: $mean { omega: 0.1, gain: 0.5, inv_inertia: 0.2 },
                process_noise: ProcessNoise::default(),
                input_noise: InputNoise::default(),
                params: $params::default(),
                measurement_noise: $noise { $field: $obs { w: 0.1 } },
            })
            .and_then(|f| f.with_kind(kind))
            .expect("valid");
            // The factors' prior sigmas as the filter holds them (of ln k when positive).
            let sigma = |i: usize| filter.covariance()[(i, i)].sqrt();
            let draw: fn(f64, f64) -> f64 = $draw;
            let (a, b) = (draw(2.0, sigma(1) * normal(&mut rng)), draw(0.5, sigma(2) * normal(&mut rng)));
            let mut omega = 0.1 * normal(&mut rng);
            let mut recorder = Recorder::new(filter);
            for _ in 0..300 {
                let u = rng.random_range(-1.0..1.0);
                omega += DT * a * b * u;
                recorder.predict(&$input { u }, DT).expect("finite");
                recorder.update(&$obs { w: omega + 0.1 * normal(&mut rng) }, &$data {}).expect("finite");
            }
            let f = recorder.filter();
            let nees = f.nees_of(&$mean { omega, gain: a, inv_inertia: b }, &[false, true, true]).expect("defined");
            let e = f.estimate();
            (nees, e.gain * e.inv_inertia - a * b, recorder)
        }
    };
}

run!(
    linear,
    Factors,
    FactorsInit,
    FactorsAugmented,
    MotorParams,
    MotorNoise,
    MotorInput,
    Tachometer,
    TachometerData,
    tachometer,
    |k, e| k + e
);
run!(
    logarithmic,
    PositiveFactors,
    PositiveFactorsInit,
    PositiveFactorsAugmented,
    PositiveMotorParams,
    PositiveMotorNoise,
    PositiveMotorInput,
    Tach,
    TachData,
    tach,
    |k, e| k * e.exp()
);

/// The ensemble's average NEES of the factors (2 dof) and the product's RMS error.
fn ensemble<K>(run: impl Fn(u64) -> (f64, f64, K)) -> (f64, f64) {
    let ends: Vec<_> = (0..SEEDS).map(run).collect();
    let n = SEEDS as f64;
    (ends.iter().map(|e| e.0).sum::<f64>() / n, (ends.iter().map(|e| e.1 * e.1).sum::<f64>() / n).sqrt())
}

/// 50 runs: every filter finds the product (to 0.05 RMS, for a product near 1). In the factors'
/// own units the extended and the iterated filter are far more confident than their errors, and
/// the unscented one less so but still (its points see some of the hyperbola's curvature); in
/// log coordinates every kind's NEES lies inside its 95 % interval.
#[test]
fn a_product_s_factors_are_consistent_in_log_coordinates_with_every_kind() {
    let (lo, hi) = chi2_interval(2.0 * SEEDS as f64, SEEDS as f64, 0.95);
    for kind in [FilterKind::Extended, FilterKind::ITERATED, FilterKind::UNSCENTED] {
        let (anees, product) = ensemble(|s| linear(s, kind));
        eprintln!("own units, {kind:?}: ANEES {anees:.2} ({lo:.2}-{hi:.2}), product RMSE {product:.4}");
        // The sigma points see some of the curvature: closer, still outside.
        let beyond = if matches!(kind, FilterKind::Unscented(_)) { hi } else { 5.0 * hi };
        assert!(anees > beyond, "own units, {kind:?}: ANEES {anees}");
        assert!(product < 0.05, "own units, {kind:?}: product RMSE {product}");
    }
    for kind in [FilterKind::Extended, FilterKind::ITERATED, FilterKind::UNSCENTED] {
        let (anees, product) = ensemble(|s| logarithmic(s, kind));
        eprintln!("log coordinates, {kind:?}: ANEES {anees:.2}, product RMSE {product:.4}");
        assert!(anees > lo && anees < hi, "{kind:?}: ANEES {anees} outside {lo}-{hi}");
        assert!(product < 0.05, "{kind:?}: product RMSE {product}");
    }
}

/// The Gramian from the filter's own Jacobians: in the factors' units it finds all three
/// components observable (the information the moving Jacobians manufacture); in log coordinates
/// it finds the product's direction unseen and names it in the two factors, as the
/// identifiability check and the Gramian along the smoothed trajectory do.
#[test]
fn the_filter_s_own_gramian_sees_the_symmetry_in_log_coordinates() {
    let (_, _, recorder) = linear(3, FilterKind::Extended);
    let own_units = gramian(&recorder.finish().1, 0.0, 30.0).expect("points");
    assert_eq!(own_units.rank(), 3, "{}", own_units.report());
    let (_, _, recorder) = logarithmic(3, FilterKind::Extended);
    let g = gramian(&recorder.finish().1, 0.0, 30.0).expect("points");
    assert_eq!(g.rank(), 2, "{}", g.report());
    let unseen = g.direction(0);
    eprintln!("log coordinates: {unseen}");
    assert!(unseen.contains(" gain") && unseen.contains(" inv_inertia") && !unseen.contains(" omega"), "{unseen}");
}

/// The overconfidence check on the filter's own runs, 12 seeds: in the factors' own units the
/// filter's sigmas fall far below what its data allow (the information its moving Jacobians
/// manufactured; measured 0.09 to 0.93 of it, 10 of 12 runs flagged), in log coordinates never
/// (0.92 to 1.00). On the filter's own recording (its own Jacobians, no process noise) the check
/// shares the filter's mistake, and the closed form of the Kalman filter's information form
/// says the ratio is exactly 1.
#[test]
fn the_overconfidence_check_flags_the_factors_in_their_own_units_only() {
    let (mut own_flagged, mut log_flagged) = (0, 0);
    for seed in 0..12 {
        let (_, _, recorder) = linear(seed, FilterKind::Extended);
        let own = overconfidence_smoothed(&recorder, 0.0, 30.0).expect("smoothed");
        eprintln!("own units, seed {seed}: {}", own.report());
        own_flagged += usize::from(own.overconfident());
        assert!((own.direction.norm() - 1.0).abs() < 1e-12, "a unit direction: {}", own.direction);
        if own.overconfident() {
            assert!(own.report().contains("OVERCONFIDENT: along") && !own.combination().is_empty(), "{}", own.report());
        }
        let itself = overconfidence(recorder.recording(), recorder.recording(), 0.0, 30.0).expect("points");
        assert!((itself.ratio - 1.0).abs() < 1e-6, "against its own Jacobians: {}", itself.ratio);
        let (_, _, recorder) = logarithmic(seed, FilterKind::Extended);
        let log = overconfidence_smoothed(&recorder, 0.0, 30.0).expect("smoothed");
        eprintln!("log coordinates, seed {seed}: {}", log.report());
        log_flagged += usize::from(log.overconfident());
        assert!(log.ratio > 0.85, "{}", log.report());
        if !log.overconfident() {
            assert!(log.report().contains("no direction claims more"), "{}", log.report());
        }
    }
    assert!(own_flagged >= 9, "own units: {own_flagged} of 12 flagged");
    assert_eq!(log_flagged, 0, "log coordinates");
}

/// The check's window and its refusals: a window ends at its last point within `to`, and on the
/// filter's own recording is still exactly consistent; a window with no point, or a trajectory
/// whose points or steps do not match the recording's, is refused; the direction is named with
/// its weights, largest first, signed so that the largest reads positive.
#[test]
fn the_overconfidence_check_reads_its_window_and_refuses_mismatches() {
    use estimator_core::nalgebra::Vector3;
    use estimator_core::offline::OfflineError;
    use estimator_core::offline::observability::Overconfidence;
    let (_, _, recorder) = linear(5, FilterKind::Extended);
    let own = recorder.recording();
    let end = own.points[100].time;
    let early = overconfidence(own, own, 0.0, end).expect("window");
    assert!(early.to == end && early.from == 0.0, "{} to {} for {end}", early.from, early.to);
    assert!((early.ratio - 1.0).abs() < 1e-6, "{}", early.ratio);
    let late = overconfidence(own, own, 20.0, 30.0).expect("window");
    assert!(late.from >= 20.0 && late.from < 20.2, "{}", late.from);
    assert!(matches!(overconfidence(own, own, 100.0, 200.0), Err(OfflineError::EmptyWindow { .. })));
    let mut fewer_steps = own.clone();
    fewer_steps.transitions.pop();
    let mut fewer_points = own.clone();
    fewer_points.points.pop();
    for cut in [&fewer_steps, &fewer_points] {
        let err = overconfidence(own, cut, 0.0, 30.0).expect_err("mismatched");
        assert!(matches!(err, OfflineError::TrajectoryLength { .. }), "{err:?}");
    }
    let named = Overconfidence {
        names: ["omega", "gain", "inv_inertia"],
        from: 0.0,
        to: 1.0,
        ratio: 0.5,
        direction: Vector3::new(0.05, -0.8, 0.6),
    };
    assert_eq!(named.combination(), "0.80 gain - 0.60 inv_inertia");
    assert!(named.overconfident() && !Overconfidence { ratio: 0.75, ..named.clone() }.overconfident());
    // Below the threshold, not at it.
    let at = Overconfidence { ratio: estimator_core::offline::observability::OVERCONFIDENT, ..named.clone() };
    assert!(!at.overconfident());
    assert!(named.report().contains("OVERCONFIDENT: along 0.80 gain - 0.60 inv_inertia the filter's sigma is 0.500"));
}

/// The identifiability check calls the factors' unseen direction a scaling and says to declare
/// them `#[positive]`, in their own units; in log coordinates the same direction is unseen, and
/// no longer a scaling of what the filter holds.
#[test]
fn the_identifiability_check_names_a_scaling_and_what_to_declare() {
    let mut rng = StdRng::seed_from_u64(4);
    let command = |r: &mut StdRng| r.random_range(-1.0..1.0);
    let (_, _, recorder) = linear(0, FilterKind::Extended);
    let own = identifiability(
        &recorder.finish().0,
        Tachometer::observed(),
        |r| MotorInput { u: command(r) },
        |_| TachometerData {},
        10,
        DT,
        5,
        0.5,
        &mut rng,
    );
    eprintln!("{}", own.verdict());
    assert_eq!((own.rank, own.scaling.as_slice()), (2, &[true][..]), "{}", own.verdict());
    assert!(own.verdict().contains("gain and inv_inertia enter only as a product or ratio"), "{}", own.verdict());
    let (_, _, recorder) = logarithmic(0, FilterKind::Extended);
    let log = identifiability(
        &recorder.finish().0,
        Tach::observed(),
        |r| PositiveMotorInput { u: command(r) },
        |_| TachData {},
        10,
        DT,
        5,
        0.5,
        &mut rng,
    );
    assert_eq!((log.rank, log.scaling.as_slice()), (2, &[false][..]), "{}", log.verdict());
    assert!(!log.verdict().contains("#[positive]"), "{}", log.verdict());
}

/// In log coordinates the factors' unseen direction is no scaling, even where it moves what the
/// filter holds in proportion: at gain = e and inv_inertia = 1 / e (log sigmas 0.02 each) the
/// logarithms are 1 and -1, and the unseen (0.71, -0.71) changes them by the same share. They
/// are logarithms: the check must not tell the user to declare positive what already is.
#[test]
fn a_direction_proportional_to_logarithms_is_no_scaling() {
    use core::f64::consts::E;
    let filter = PositiveFactors::new(PositiveFactorsInit {
        mean: PositiveFactorsAugmented { omega: 0.0, gain: E, inv_inertia: 1.0 / E },
        std: PositiveFactorsAugmented { omega: 0.1, gain: 0.02 * E, inv_inertia: 0.02 / E },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::default(),
        params: PositiveMotorParams::default(),
        measurement_noise: PositiveMotorNoise { tach: Tach { w: 0.1 } },
    })
    .expect("valid");
    let v = identifiability(
        &filter,
        Tach::observed(),
        |r| PositiveMotorInput { u: r.random_range(-1.0..1.0) },
        |_| TachData {},
        10,
        DT,
        5,
        0.5,
        &mut StdRng::seed_from_u64(5),
    );
    assert_eq!((v.rank, v.scaling.as_slice()), (2, &[false][..]), "{}", v.verdict());
    let direction = &v.unseen[0];
    assert!((direction[1].abs() - direction[2].abs()).abs() < 1e-6, "{direction:?}");
    assert!(!v.verdict().contains("#[positive]"), "{}", v.verdict());
}

/// The observation as a value names its type, and is the same value however it is made.
#[test]
fn an_observation_as_a_value_names_its_type() {
    let observed = Tachometer::observed();
    let named = format!("{observed:?}");
    assert!(named.starts_with("Observed<") && named.ends_with("Tachometer>"), "{named}");
    assert_eq!(format!("{:?}", estimator_core::Observed::<Tachometer, 1, 0>::default()), named);
}
