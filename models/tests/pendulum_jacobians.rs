//! The pendulum's autodiff Jacobians through RK4 against a hand derivation of the RK4 chain rule
//! (`models::reference`) and against finite differences.

use estimator_core::KalmanFilter;
use estimator_core::nalgebra::Vector2;
use estimator_core::{InputNoise, ProcessNoise};
use models::pendulum::*;
use models::reference::pendulum_rk4;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

fn ekf(theta: f64, omega: f64, k1: f64) -> FrictionEkf {
    FrictionEkf::new(FrictionEkfInit {
        mean: FrictionEkfAugmented { theta, omega, k1 },
        std: FrictionEkfAugmented { theta: 0.01, omega: 0.1, k1: 1e-4 },
        process_noise: ProcessNoise::Density(FrictionEkfAugmented::default()),
        input_noise: InputNoise::Density(PendulumInput {}),
        params: PendulumParams::default(),
        measurement_noise: PendulumNoise { encoder: Encoder { angle: 1e-3 } },
    })
    .expect("valid init")
}

#[test]
fn rk4_jacobian_matches_the_chain_rule_by_hand() {
    let mut rng = StdRng::seed_from_u64(5);
    let p = PendulumParams::default();
    for _ in 0..500 {
        let (theta, omega, k1) =
            (rng.random_range(-3.1..3.1), rng.random_range(-10.0..10.0), rng.random_range(0.0..1e-3));
        let h = rng.random_range(1e-4..0.02);
        let jac = ekf(theta, omega, k1).process_jacobians(&PendulumInput {}, h);
        let (mean, j) = pendulum_rk4(Vector2::new(theta, omega), k1, &p, h);
        assert!(
            (jac.mean[0] - mean[0]).abs() < 1e-12 && (jac.mean[1] - mean[1]).abs() < 1e-12 * mean[1].abs().max(1.0)
        );
        for r in 0..2 {
            for c in 0..3 {
                let tol = 1e-12 * j[(r, c)].abs().max(1.0);
                assert!(
                    (jac.state[(r, c)] - j[(r, c)]).abs() < tol,
                    "J[{r},{c}] {} vs {}",
                    jac.state[(r, c)],
                    j[(r, c)]
                );
            }
        }
        // k1 is a random-walk parameter: its row is [0, 0, 1].
        assert_eq!((jac.state[(2, 0)], jac.state[(2, 1)], jac.state[(2, 2)]), (0.0, 0.0, 1.0));
    }
}

#[test]
fn pendulum_jacobians_match_finite_differences() {
    let mut rng = StdRng::seed_from_u64(6);
    for _ in 0..500 {
        let e = ekf(rng.random_range(-3.1..3.1), rng.random_range(-10.0..10.0), rng.random_range(0.0..1e-3));
        let h = rng.random_range(1e-4..0.02);
        let (ad, fd) = (e.process_jacobians(&PendulumInput {}, h), e.process_jacobians_fd(&PendulumInput {}, h, 1e-7));
        // Column k1 is scaled by omega / J ~ 3000: compare relative to each column's size.
        for c in 0..3 {
            let scale = ad.state.column(c).abs().max().max(1.0);
            assert!(
                (ad.state.column(c) - fd.state.column(c)).norm() < 1e-6 * scale,
                "J col {c}: {} vs {}",
                ad.state,
                fd.state
            );
        }
        let (_, h_ad) = e.observation_jacobian::<Encoder, 1, 0>(&EncoderData {});
        let (_, h_fd) = e.observation_jacobian_fd::<Encoder, 1, 0>(&EncoderData {}, 1e-6);
        assert!((h_ad - h_fd).norm() < 1e-8);
        assert_eq!((h_ad[0], h_ad[1], h_ad[2]), (1.0, 0.0, 0.0));
    }
}
