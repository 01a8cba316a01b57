//! The iterated EKF's update (`FilterKind::Iterated`) against independent derivations: on a linear
//! sensor it is the extended update; on a curved one its mean is the minimum of the update's MAP
//! cost written out by hand and its covariance the Joseph form with H at that mean; where
//! undamped Gauss-Newton runs away (an arctangent read from far off) it still reaches the minimum.

use estimator_core::nalgebra::{Matrix2, RowVector2, Vector2};
use estimator_core::{EstimatorError, FilterKind, InputNoise, KalmanFilter, ProcessNoise};

estimator_core::model! {
    /// A point in the plane, still; a range sensor at the origin, a position sensor, and a
    /// saturating sensor that reads atan(x).
    pub model Point {
        states { x, y }
        dynamics(euler) {
            x = 0.0;
            y = 0.0;
        }
        observation Range() { r = (x * x + y * y).sqrt(); }
        observation Position() { px = x; py = y; }
        observation Saturating() { s = x.atan(); }
        filter PointEkf estimates {}
    }
}

fn point(x: f64, y: f64, sx: f64, sy: f64, noise: f64) -> PointEkf {
    PointEkf::new(PointEkfInit {
        mean: PointEkfAugmented { x, y },
        std: PointEkfAugmented { x: sx, y: sy },
        process_noise: ProcessNoise::Density(PointEkfAugmented::default()),
        input_noise: InputNoise::Density(PointInput {}),
        params: PointParams::default(),
        measurement_noise: PointNoise {
            range: Range { r: noise },
            position: Position { px: noise, py: noise },
            saturating: Saturating { s: noise },
        },
    })
    .expect("valid")
}

/// The update's MAP cost at (x, y), written out: the prior's quadratic form and the reading's.
fn cost(prior: &PointEkf, at: Vector2<f64>, h: impl Fn(Vector2<f64>) -> f64, z: f64, noise: f64) -> f64 {
    let e = at - prior.mean();
    let p_inv = prior.covariance().try_inverse().expect("definite");
    (e.transpose() * p_inv * e)[0] + ((z - h(at)) / noise).powi(2)
}

/// The cost's gradient by central differences, each entry times `sigma` (the posterior's): its
/// change for a one-sigma move.
fn gradient(
    prior: &PointEkf,
    at: Vector2<f64>,
    h: impl Fn(Vector2<f64>) -> f64 + Copy,
    z: f64,
    noise: f64,
    sigma: Vector2<f64>,
) -> f64 {
    (0..2)
        .map(|i| {
            let step = 1e-4 * sigma[i];
            let (mut up, mut down) = (at, at);
            up[i] += step;
            down[i] -= step;
            (cost(prior, up, h, z, noise) - cost(prior, down, h, z, noise)) / (2.0 * step) * sigma[i]
        })
        .fold(0.0, |a: f64, g| a.max(g.abs()))
}

fn sigma(filter: &PointEkf) -> Vector2<f64> {
    filter.covariance().diagonal().map(f64::sqrt)
}

#[test]
fn on_a_linear_sensor_the_iterated_update_is_the_extended_one() {
    let extended = point(1.0, -2.0, 0.5, 2.0, 0.1);
    let mut iterated = extended.clone().with_kind(FilterKind::ITERATED).expect("valid");
    let mut plain = extended;
    let z = Position { px: 1.3, py: -1.1 };
    let a = plain.update(&z, &PositionData {}).expect("finite");
    let b = iterated.update(&z, &PositionData {}).expect("finite");
    assert_eq!(a, b, "the innovation is the first linearisation's");
    assert!((plain.mean() - iterated.mean()).amax() < 1e-12, "{} vs {}", plain.mean(), iterated.mean());
    assert!((plain.covariance() - iterated.covariance()).amax() < 1e-14);
}

/// A range of 3 read from a prior at (1, 0.2) +- 1: the extended update stops short on the line
/// through the prior; the iterated one lands on the cost's minimum, with P the Joseph form at it.
#[test]
fn on_a_curved_sensor_the_iterated_update_is_the_map_estimate() {
    let range = |v: Vector2<f64>| v.norm();
    let (z, noise) = (3.0, 0.01);
    let prior = point(1.0, 0.2, 1.0, 0.3, noise);
    let mut extended = prior.clone();
    let mut iterated = prior.clone().with_kind(FilterKind::ITERATED).expect("valid");
    extended.update(&Range { r: z }, &RangeData {}).expect("finite");
    iterated.update(&Range { r: z }, &RangeData {}).expect("finite");
    let s = sigma(&iterated);
    let (ge, gi) = (
        gradient(&prior, *extended.mean(), range, z, noise, s),
        gradient(&prior, *iterated.mean(), range, z, noise, s),
    );
    println!("gradient per sigma: iterated {gi:e}, extended {ge:e}");
    assert!(gi < 1e-4, "iterated: gradient {gi:e} per sigma at {}", iterated.mean());
    assert!(ge > 1.0, "extended: gradient {ge:e} per sigma at {}", extended.mean());
    // The Joseph form with H at the iterated mean.
    let m = iterated.mean();
    let h = RowVector2::new(m[0], m[1]) / m.norm();
    let p = prior.covariance();
    let s = (h * p * h.transpose())[0] + noise * noise;
    let k = p * h.transpose() / s;
    let a = Matrix2::identity() - k * h;
    let reference = a * p * a.transpose() + k * k.transpose() * noise * noise;
    assert!(
        (iterated.covariance() - reference).amax() < 1e-9 * reference.amax(),
        "{} vs {reference}",
        iterated.covariance()
    );
}

/// atan(x) = atan(1.5) read from a prior at 10 +- 100: undamped Gauss-Newton's first step from 10
/// goes to about -39, where the cost is far higher. With step control it reaches the minimum near
/// 1.5, and the cost never rose (each accepted step lowered it).
#[test]
fn where_undamped_gauss_newton_runs_away_the_iterated_update_reaches_the_minimum() {
    let atan = |v: Vector2<f64>| v[0].atan();
    let (z, noise) = (1.5f64.atan(), 1e-3);
    let prior = point(10.0, 0.0, 100.0, 1.0, noise);
    // Undamped: one Gauss-Newton step from the prior, by hand.
    let slope = 1.0 / (1.0 + 100.0);
    let undamped = 10.0 + 1e4 * slope / (1e4 * slope * slope + noise * noise) * (z - 10f64.atan());
    assert!(undamped < -30.0, "undamped step to {undamped}");
    let at = |x: f64| Vector2::new(x, 0.0);
    assert!(cost(&prior, at(undamped), atan, z, noise) > cost(&prior, at(10.0), atan, z, noise));
    let mut iterated =
        prior.clone().with_kind(FilterKind::Iterated { max_iterations: 100, tolerance: 1e-9 }).expect("valid");
    iterated.update(&Saturating { s: z }, &SaturatingData {}).expect("finite");
    let x = iterated.mean()[0];
    assert!((x - 1.5).abs() < 0.01, "x = {x}");
    let g = gradient(&prior, *iterated.mean(), atan, z, noise, sigma(&iterated));
    println!("gradient per sigma {g:e} at {x}");
    assert!(g < 1e-4, "gradient {g:e} at {x}");
    // Few iterations stop early, but never above the prior's cost.
    let mut short =
        prior.clone().with_kind(FilterKind::Iterated { max_iterations: 2, tolerance: 1e-9 }).expect("valid");
    short.update(&Saturating { s: z }, &SaturatingData {}).expect("finite");
    assert!(cost(&prior, *short.mean(), atan, z, noise) < cost(&prior, at(10.0), atan, z, noise));
}

#[test]
fn an_iterated_update_without_iterations_or_with_a_bad_tolerance_is_refused() {
    for (max_iterations, tolerance) in [(0, 1e-4), (5, 0.0), (5, -1.0), (5, f64::NAN), (5, f64::INFINITY)] {
        let err =
            point(0.0, 0.0, 1.0, 1.0, 0.1).with_kind(FilterKind::Iterated { max_iterations, tolerance }).unwrap_err();
        assert!(matches!(err, EstimatorError::InvalidKind { .. }), "{max_iterations}, {tolerance}: {err:?}");
    }
    let ok = point(0.0, 0.0, 1.0, 1.0, 0.1).with_kind(FilterKind::ITERATED).expect("valid");
    assert_eq!(ok.kind(), FilterKind::ITERATED);
    assert_eq!(point(0.0, 0.0, 1.0, 1.0, 0.1).kind(), FilterKind::Extended);
}

/// The stopping rule, against the iterates themselves: with the tolerance never met, n iterations
/// give the n-th iterate, so the largest move of each (per prior sigma) can be read off; a
/// tolerance between two of those moves stops at the first iterate that moved less, bit for bit.
#[test]
fn the_iterated_update_stops_at_the_first_step_below_its_tolerance() {
    let (z, noise) = (1.5f64.atan(), 1e-3);
    let prior = point(10.0, 0.0, 100.0, 1.0, noise);
    let sigma = sigma(&prior);
    let after = |max_iterations: u32, tolerance: f64| {
        let mut f = prior.clone().with_kind(FilterKind::Iterated { max_iterations, tolerance }).expect("valid");
        f.update(&Saturating { s: z }, &SaturatingData {}).expect("finite");
        *f.mean()
    };
    let iterates: Vec<Vector2<f64>> =
        std::iter::once(*prior.mean()).chain((1..=10).map(|n| after(n, 1e-300))).collect();
    let moves: Vec<f64> = iterates.windows(2).map(|w| ((w[1] - w[0]).component_div(&sigma)).abs().max()).collect();
    println!("moves per sigma: {moves:.3?}");
    assert!(moves[0] > 0.01 && moves[3] < moves[0], "the iterates move, and settle: {moves:?}");
    let mut sorted: Vec<f64> = moves.iter().copied().filter(|m| *m > 0.0).collect();
    sorted.sort_by(f64::total_cmp);
    let mut checked = 0;
    for w in sorted.windows(2).filter(|w| w[1] > 1.5 * w[0]) {
        let tolerance = (w[0] * w[1]).sqrt();
        let stop = moves.iter().position(|m| *m <= tolerance).map_or(10, |i| i + 1);
        assert_eq!(after(10, tolerance), iterates[stop], "tolerance {tolerance:e}: the iterate {stop}");
        checked += 1;
    }
    assert!(checked >= 2, "distinct moves: {moves:?}");
}
