//! The autodiff Jacobians of the unicycle against the lecture's hand derivations (to 1e-12) and
//! against central finite differences, at many random points.

use estimator_core::KalmanFilter;
use estimator_core::nalgebra::{SMatrix, SVector};
use estimator_core::{InputNoise, ProcessNoise};
use models::unicycle::*;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::f64::consts::PI;

const POINTS: usize = 500;

fn noise() -> UnicycleNoise {
    UnicycleNoise { range_bearing: RangeBearing { range: 0.1, bearing: 0.01 } }
}

/// The largest absolute entry, NaN if any entry is (nalgebra's `max` skips a NaN).
fn max_abs<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> f64 {
    m.iter().fold(0.0, |acc: f64, v| if v.is_nan() || acc.is_nan() { f64::NAN } else { acc.max(v.abs()) })
}

struct Point {
    x: f64,
    y: f64,
    phi: f64,
    b: f64,
    d: f64,
    v: f64,
    omega: f64,
    dt: f64,
    xa: f64,
    ya: f64,
}

fn random_point(rng: &mut StdRng) -> Point {
    let mut p = Point {
        x: rng.random_range(-20.0..20.0),
        y: rng.random_range(-20.0..20.0),
        phi: rng.random_range(-PI..PI),
        b: rng.random_range(-0.02..0.02),
        d: rng.random_range(-0.5..0.5),
        v: rng.random_range(-2.0..2.0),
        omega: rng.random_range(-1.0..1.0),
        dt: rng.random_range(0.001..0.2),
        xa: 0.0,
        ya: 0.0,
    };
    // Keep the landmark at least 1 m from the sensor, where the bearing is smooth.
    loop {
        p.xa = rng.random_range(-25.0..25.0);
        p.ya = rng.random_range(-25.0..25.0);
        if ((p.xa - p.x).powi(2) + (p.ya - p.y).powi(2)).sqrt() > 1.0 + p.d.abs() {
            return p;
        }
    }
}

fn bias_ekf(p: &Point) -> BiasEkf {
    BiasEkf::new(BiasEkfInit {
        mean: BiasEkfAugmented { x: p.x, y: p.y, phi: p.phi, b: p.b },
        std: BiasEkfAugmented { x: 1.0, y: 1.0, phi: 0.1, b: 0.01 },
        process_noise: ProcessNoise::Density(BiasEkfAugmented::default()),
        input_noise: InputNoise::Density(UnicycleInput { v: 0.1, omega: 0.01 }),
        params: UnicycleParams::default(),
        measurement_noise: noise(),
    })
    .expect("valid init")
}

fn offset_ekf(p: &Point) -> BiasOffsetEkf {
    BiasOffsetEkf::new(BiasOffsetEkfInit {
        mean: BiasOffsetEkfAugmented { x: p.x, y: p.y, phi: p.phi, b: p.b, d: p.d },
        std: BiasOffsetEkfAugmented { x: 1.0, y: 1.0, phi: 0.1, b: 0.01, d: 0.1 },
        process_noise: ProcessNoise::Density(BiasOffsetEkfAugmented::default()),
        input_noise: InputNoise::Density(UnicycleInput { v: 0.1, omega: 0.01 }),
        params: UnicycleParams::default(),
        measurement_noise: noise(),
    })
    .expect("valid init")
}

/// The lecture's J for X = [x, y, phi, b] (page 13).
fn lecture_j(p: &Point) -> SMatrix<f64, 4, 4> {
    let t = p.dt;
    SMatrix::<f64, 4, 4>::new(
        1.0,
        0.0,
        -t * p.v * p.phi.sin(),
        0.0, //
        0.0,
        1.0,
        t * p.v * p.phi.cos(),
        0.0, //
        0.0,
        0.0,
        1.0,
        -t, //
        0.0,
        0.0,
        0.0,
        1.0,
    )
}

/// Ju = df/d[v, omega], the lecture's "you do that part": 4x2.
fn lecture_ju(p: &Point) -> SMatrix<f64, 4, 2> {
    let t = p.dt;
    SMatrix::<f64, 4, 2>::new(
        t * p.phi.cos(),
        0.0, //
        t * p.phi.sin(),
        0.0, //
        0.0,
        t, //
        0.0,
        0.0,
    )
}

/// The lecture's H for range and bearing with the lidar at the axle (page 10).
fn lecture_h(p: &Point) -> SMatrix<f64, 2, 4> {
    let (dx, dy) = (p.xa - p.x, p.ya - p.y);
    let r2 = dx * dx + dy * dy;
    let r = r2.sqrt();
    SMatrix::<f64, 2, 4>::new(
        -dx / r,
        -dy / r,
        0.0,
        0.0, //
        dy / r2,
        -dx / r2,
        -1.0,
        0.0,
    )
}

/// H of the lidar-offset model by the chain rule, dh/dX = dg/dxs * dxs/dX, X = [x, y, phi, b, d].
fn chain_rule_h(p: &Point) -> SMatrix<f64, 2, 5> {
    let xs = p.x + p.d * p.phi.cos();
    let ys = p.y + p.d * p.phi.sin();
    let (dx, dy) = (p.xa - xs, p.ya - ys);
    let r2 = dx * dx + dy * dy;
    let r = r2.sqrt();
    // g(xs, ys, phi_s) = [r, atan2(dy, dx) - phi_s]
    let dg = SMatrix::<f64, 2, 3>::new(
        -dx / r,
        -dy / r,
        0.0, //
        dy / r2,
        -dx / r2,
        -1.0,
    );
    // xs = x + d cos(phi), ys = y + d sin(phi), phi_s = phi
    let dxs = SMatrix::<f64, 3, 5>::new(
        1.0,
        0.0,
        -p.d * p.phi.sin(),
        0.0,
        p.phi.cos(), //
        0.0,
        1.0,
        p.d * p.phi.cos(),
        0.0,
        p.phi.sin(), //
        0.0,
        0.0,
        1.0,
        0.0,
        0.0,
    );
    dg * dxs
}

#[test]
fn bias_model_j_ju_h_match_the_lecture() {
    let mut rng = StdRng::seed_from_u64(1);
    for _ in 0..POINTS {
        let p = random_point(&mut rng);
        let ekf = bias_ekf(&p);
        let jac = ekf.process_jacobians(&UnicycleInput { v: p.v, omega: p.omega }, p.dt);
        assert!(max_abs(&(jac.state - lecture_j(&p))) < 1e-12, "J differs at x={} phi={}", p.x, p.phi);
        assert!(max_abs(&(jac.input - lecture_ju(&p))) < 1e-12, "Ju differs");
        let (h, hj) = ekf.observation_jacobian::<RangeBearing, 2, 2>(&RangeBearingData { xa: p.xa, ya: p.ya });
        let scale = max_abs(&lecture_h(&p)).max(1.0);
        assert!(max_abs(&(hj - lecture_h(&p))) < 1e-12 * scale, "H differs: {hj} vs {}", lecture_h(&p));
        let range = ((p.xa - p.x).powi(2) + (p.ya - p.y).powi(2)).sqrt();
        assert!((h[0] - range).abs() < 1e-12);
    }
}

#[test]
fn lidar_offset_h_matches_the_chain_rule() {
    let mut rng = StdRng::seed_from_u64(2);
    for _ in 0..POINTS {
        let p = random_point(&mut rng);
        let ekf = offset_ekf(&p);
        let (_, hj) = ekf.observation_jacobian::<RangeBearing, 2, 2>(&RangeBearingData { xa: p.xa, ya: p.ya });
        let expected = chain_rule_h(&p);
        assert!(max_abs(&(hj - expected)) < 1e-12 * max_abs(&expected).max(1.0), "H differs: {hj} vs {expected}");
    }
}

#[test]
fn every_unicycle_filter_matches_finite_differences() {
    let mut rng = StdRng::seed_from_u64(3);
    for _ in 0..POINTS {
        let p = random_point(&mut rng);
        let u = UnicycleInput { v: p.v, omega: p.omega };
        let data = RangeBearingData { xa: p.xa, ya: p.ya };
        let pose = PoseEkf::new(PoseEkfInit {
            mean: PoseEkfAugmented { x: p.x, y: p.y, phi: p.phi },
            std: PoseEkfAugmented { x: 1.0, y: 1.0, phi: 0.1 },
            process_noise: ProcessNoise::Density(PoseEkfAugmented::default()),
            input_noise: InputNoise::Density(UnicycleInput::default()),
            params: UnicycleParams { b: p.b, d: p.d },
            measurement_noise: noise(),
        })
        .expect("valid init");
        macro_rules! check {
            ($ekf:expr) => {{
                let ekf = $ekf;
                let (ad, fd) = (ekf.process_jacobians(&u, p.dt), ekf.process_jacobians_fd(&u, p.dt, 1e-6));
                assert!(max_abs(&(ad.state - fd.state)) < 1e-7, "J: {} vs {}", ad.state, fd.state);
                assert!(max_abs(&(ad.input - fd.input)) < 1e-7, "Ju: {} vs {}", ad.input, fd.input);
                let (_, h_ad) = ekf.observation_jacobian::<RangeBearing, 2, 2>(&data);
                let (_, h_fd) = ekf.observation_jacobian_fd::<RangeBearing, 2, 2>(&data, 1e-6);
                assert!(max_abs(&(h_ad - h_fd)) < 1e-6, "H: {h_ad} vs {h_fd}");
            }};
        }
        check!(pose);
        check!(bias_ekf(&p));
        check!(offset_ekf(&p));
    }
}

#[test]
fn the_filters_append_exactly_their_parameters() {
    assert_eq!(PoseEkfAugmented::DIM, 3);
    assert_eq!(BiasEkfAugmented::DIM, 4);
    assert_eq!(BiasEkfAugmented::B, 3);
    assert_eq!(BiasOffsetEkfAugmented::D, 4);
    assert_eq!(UnicycleState::PHI, 2);
    let p = Point { x: 1.0, y: 2.0, phi: 0.3, b: 0.01, d: 0.2, v: 1.0, omega: 0.1, dt: 0.1, xa: 5.0, ya: 5.0 };
    let ekf = offset_ekf(&p);
    assert_eq!(ekf.params(), UnicycleParams { b: 0.01, d: 0.2 });
    assert_eq!(ekf.state(), UnicycleState { x: 1.0, y: 2.0, phi: 0.3 });
    assert_eq!(ekf.std().d, 0.1);
    let _: SVector<f64, 5> = *ekf.mean();
}

#[test]
fn commanded_unicycle_matches_finite_differences() {
    use models::commanded as c;
    let mut rng = StdRng::seed_from_u64(4);
    for _ in 0..POINTS {
        let p = random_point(&mut rng);
        let ekf = c::BiasScaleEkf::new(c::BiasScaleEkfInit {
            mean: c::BiasScaleEkfAugmented { x: p.x, y: p.y, phi: p.phi, b: p.b, s: 1.0 + p.d / 5.0 },
            std: c::BiasScaleEkfAugmented { x: 1.0, y: 1.0, phi: 0.1, b: 0.01, s: 0.1 },
            process_noise: ProcessNoise::Density(c::BiasScaleEkfAugmented::default()),
            input_noise: InputNoise::Density(c::CommandedUnicycleInput { v: 0.1, omega: 0.1 }),
            params: c::CommandedUnicycleParams::default(),
            measurement_noise: c::CommandedUnicycleNoise {
                range_bearing: c::RangeBearing { range: 0.1, bearing: 0.01 },
            },
        })
        .expect("valid init");
        let u = c::CommandedUnicycleInput { v: p.v, omega: p.omega };
        let (ad, fd) = (ekf.process_jacobians(&u, p.dt), ekf.process_jacobians_fd(&u, p.dt, 1e-6));
        assert!(max_abs(&(ad.state - fd.state)) < 1e-7 && max_abs(&(ad.input - fd.input)) < 1e-7);
        // d phi(k+1) / d s = T omega, d / d b = -T: the scale and bias columns by hand.
        assert!((ad.state[(2, 4)] - p.dt * p.omega).abs() < 1e-15 && (ad.state[(2, 3)] + p.dt).abs() < 1e-15);
        let data = c::RangeBearingData { xa: p.xa, ya: p.ya };
        let (_, h_ad) = ekf.observation_jacobian::<c::RangeBearing, 2, 2>(&data);
        let (_, h_fd) = ekf.observation_jacobian_fd::<c::RangeBearing, 2, 2>(&data, 1e-6);
        assert!(max_abs(&(h_ad - h_fd)) < 1e-6);
    }
}
