//! The benchmark's bias-filter step (`models::reference::bias_step`, timed in `benches/ekf.rs`),
//! once: prints the mean and P after it, so that `benches/filterpy/compare.sh` can check that
//! FilterPy is timed on the same step.

use estimator_core::KalmanFilter;
use models::reference::bias_step::{DT, LANDMARK, U, Z, filters};

fn main() -> Result<(), estimator_core::EstimatorError> {
    let (mut ekf, _) = filters();
    ekf.predict(&U, DT)?;
    ekf.update(&Z, &LANDMARK)?;
    let values: Vec<String> = ekf.mean().iter().chain(ekf.covariance().iter()).map(|v| format!("{v:e}")).collect();
    println!("{}", values.join(" "));
    Ok(())
}
