//! The generated filters equal the hand-written ones step for step: same mean, covariance and NIS.

use estimator_core::KalmanFilter;
use estimator_core::nalgebra::{Matrix2, Matrix3, Matrix4, Vector3, Vector4};
use estimator_core::{InputNoise, ProcessNoise};
use models::pendulum::*;
use models::reference::{HandBiasEkf, HandPendulumEkf};
use models::unicycle::*;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

#[test]
fn generated_bias_filter_equals_the_hand_written_one() {
    let (sv, sw, sr, sb, drift, d) = (0.05, 0.02, 0.1, 0.01, 1e-4, 0.4);
    let mut generated = BiasEkf::new(BiasEkfInit {
        mean: BiasEkfAugmented { x: 0.0, y: 0.0, phi: 0.1, b: 0.0 },
        std: BiasEkfAugmented { x: 0.1, y: 0.1, phi: 0.05, b: 0.02 },
        process_noise: ProcessNoise::Density(BiasEkfAugmented { b: drift, ..Default::default() }),
        input_noise: InputNoise::Density(UnicycleInput { v: sv, omega: sw }),
        params: UnicycleParams { b: 0.0, d },
        measurement_noise: UnicycleNoise { range_bearing: RangeBearing { range: sr, bearing: sb } },
    })
    .expect("valid");
    let mut hand = HandBiasEkf {
        x: Vector4::new(0.0, 0.0, 0.1, 0.0),
        p: Matrix4::from_diagonal(&Vector4::new(0.01, 0.01, 0.0025, 0.0004)),
        qu: Matrix2::new(sv * sv, 0.0, 0.0, sw * sw),
        drift,
        r: Matrix2::new(sr * sr, 0.0, 0.0, sb * sb),
        d,
    };
    let mut rng = StdRng::seed_from_u64(9);
    for k in 0..3000 {
        let (v, omega, dt) = (rng.random_range(0.0..2.0), rng.random_range(-1.0..1.0), 0.005);
        generated.predict(&UnicycleInput { v, omega }, dt).expect("finite");
        hand.predict(v, omega, dt);
        if k % 20 == 0 {
            let (xa, ya) = (rng.random_range(-20.0..20.0), rng.random_range(-20.0..20.0));
            let (range, bearing) = (rng.random_range(1.0..30.0), rng.random_range(-3.0..3.0));
            let data = RangeBearingData { xa, ya };
            // Skip what the generated filter would gate anyway, to stay on the same path.
            let Ok(i) = generated.update_gated(&RangeBearing { range, bearing }, &data, estimator_core::Gate::nis(1e6))
            else {
                continue;
            };
            let nis = hand.update(range, bearing, xa, ya).expect("positive definite S");
            assert!((i.nis - nis).abs() < 1e-8 * nis.max(1.0), "step {k}: NIS {} vs {nis}", i.nis);
        }
        assert!((generated.mean() - hand.x).norm() < 1e-8, "step {k}: {} vs {}", generated.mean(), hand.x);
        assert!((generated.covariance() - hand.p).norm() < 1e-10, "step {k}: P");
    }
}

/// Without a random walk: the hand-written filter integrates a walk over the step to first order
/// only, where the generated RK4 filter integrates it exactly (`tests/tests/noise_units.rs`
/// checks that against Van Loan's construction on this pendulum).
#[test]
fn generated_pendulum_filter_equals_the_hand_written_one() {
    let (r, drift) = (1e-3f64, 0.0);
    let mut generated = FrictionEkf::new(FrictionEkfInit {
        mean: FrictionEkfAugmented { theta: 2.5, omega: 0.0, k1: 1e-4 },
        std: FrictionEkfAugmented { theta: 0.01, omega: 0.1, k1: 1e-4 },
        process_noise: ProcessNoise::Density(FrictionEkfAugmented { k1: drift, ..Default::default() }),
        input_noise: InputNoise::Density(PendulumInput {}),
        params: PendulumParams::default(),
        measurement_noise: PendulumNoise { encoder: Encoder { angle: r } },
    })
    .expect("valid");
    let mut hand = HandPendulumEkf {
        x: Vector3::new(2.5, 0.0, 1e-4),
        p: Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-2, 1e-8)),
        params: PendulumParams::default(),
        drift,
        r: r * r,
    };
    let mut rng = StdRng::seed_from_u64(10);
    for k in 0..3000 {
        generated.predict(&PendulumInput {}, 0.001).expect("finite");
        hand.predict(0.001);
        let z = hand.x[0] + rng.random_range(-0.01..0.01);
        let i = generated.update(&Encoder { angle: z }, &EncoderData {}).expect("finite");
        let nis = hand.update(z).expect("positive S");
        assert!((i.nis - nis).abs() < 1e-8 * nis.max(1.0), "step {k}: NIS");
        let scale = Vector3::new(1.0, 1.0, 1e-4);
        assert!(
            (generated.mean() - hand.x).component_div(&scale).norm() < 1e-8,
            "step {k}: {} vs {}",
            generated.mean(),
            hand.x
        );
        assert!((generated.covariance() - hand.p).norm() < 1e-10, "step {k}: P");
    }
}
