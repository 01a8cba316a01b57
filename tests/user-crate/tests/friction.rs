//! The user's pendulum filter converges to the true friction from a wrong initial guess.

use estimator_core::KalmanFilter;
use pendulum_user::*;

#[test]
fn friction_estimate_converges_to_the_truth() {
    let (ekf, k_true) = run_friction_filter(30.0, 7).expect("finite simulation");
    let (k, sigma) = (ekf.params().k, ekf.std().k);
    assert!(sigma < 0.05, "the friction's sigma did not shrink: {sigma}");
    assert!((k - k_true).abs() < 3.0 * sigma.max(1e-3), "k = {k} +- {sigma}, truth {k_true}");
    assert!((k - k_true).abs() < 0.05 * k_true, "k = {k}, truth {k_true}");
}

#[test]
fn friction_variance_shrinks_from_its_prior() {
    let (short, _) = run_friction_filter(2.0, 7).expect("finite simulation");
    let (long, _) = run_friction_filter(20.0, 7).expect("finite simulation");
    assert!(short.std().k < 1.0, "observable: one swing already informs k");
    assert!(long.std().k < 0.5 * short.std().k, "{} vs {}", long.std().k, short.std().k);
}
