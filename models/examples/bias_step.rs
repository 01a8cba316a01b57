//! The benchmark's bias-filter step (`benches/ekf.rs`, "bias filter: predict + range-bearing
//! update"), once: prints the mean and P after it, so that `benches/filterpy/compare.sh` can check
//! that FilterPy is timed on the same step.

use estimator_core::{InputNoise, ProcessNoise};
use models::unicycle::*;

fn main() -> Result<(), estimator_core::EstimatorError> {
    let mut ekf = BiasEkf::new(BiasEkfInit {
        mean: BiasEkfAugmented { x: 0.0, y: 0.0, phi: 0.1, b: 0.0 },
        std: BiasEkfAugmented { x: 0.1, y: 0.1, phi: 0.05, b: 0.02 },
        process_noise: ProcessNoise::Density(BiasEkfAugmented { b: 1e-4, ..Default::default() }),
        input_noise: InputNoise::Density(UnicycleInput { v: 0.05, omega: 0.02 }),
        params: UnicycleParams { b: 0.0, d: 0.4 },
        noise: UnicycleNoise { range_bearing: RangeBearing { range: 0.1, bearing: 0.01 } },
    })?;
    ekf.predict(&UnicycleInput { v: 1.0, omega: 0.1 }, 0.005)?;
    ekf.update(&RangeBearing { range: 11.0, bearing: 0.35 }, &RangeBearingData { xa: 10.0, ya: 5.0 })?;
    let values: Vec<String> = ekf.mean().iter().chain(ekf.covariance().iter()).map(|v| format!("{v:e}")).collect();
    println!("{}", values.join(" "));
    Ok(())
}
