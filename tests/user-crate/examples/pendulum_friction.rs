//! Estimates a pendulum's unknown friction from a simulated encoder, from a user's own crate.

use estimator_core::KalmanFilter;
fn main() -> Result<(), estimator_core::EstimatorError> {
    let (ekf, k_true) = pendulum_user::run_friction_filter(30.0, 7)?;
    println!("friction k: estimate {:.4} +- {:.4} 1/s, truth {k_true}", ekf.params().k, ekf.std().k);
    Ok(())
}
