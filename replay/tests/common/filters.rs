//! The filters the replay's tests drive, shared by its integration tests (`tests/common`) and the
//! recovery's unit tests (`src/recovery/tests.rs`, by path): a crate's unit tests cannot import
//! its integration tests' helpers.

use estimator_core::{InputNoise, ProcessNoise};
use models::commanded::*;

/// The bias filter at the origin: pose sigmas 0.1, the bias's 0.01.
pub fn ekf() -> BiasEkf {
    BiasEkf::new(BiasEkfInit {
        mean: BiasEkfAugmented { x: 0.0, y: 0.0, phi: 0.0, b: 0.0 },
        std: BiasEkfAugmented { x: 0.1, y: 0.1, phi: 0.1, b: 0.01 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::Density(CommandedUnicycleInput { v: 0.05, omega: 0.05 }),
        params: CommandedUnicycleParams::default(),
        measurement_noise: CommandedUnicycleNoise { range_bearing: RangeBearing { range: 0.2, bearing: 0.1 } },
    })
    .expect("valid")
}

/// The attitude filter with the gyro's three biases, level: attitude sigmas 0.1 rad about each
/// axis, the biases' `bias_std`.
pub fn gyro_bias(bias_std: [f64; 3]) -> models::attitude::GyroBiasEkf {
    use models::attitude::*;
    let [b_x, b_y, b_z] = bias_std;
    GyroBiasEkf::new(GyroBiasEkfInit {
        mean: GyroBiasEkfAugmented { q_w: 1.0, ..Default::default() },
        std: GyroBiasEkfTangent { q_x: 0.1, q_y: 0.1, q_z: 0.1, b_x, b_y, b_z },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::Density(AttitudeInput { w_x: 1e-3, w_y: 1e-3, w_z: 1e-3 }),
        params: AttitudeParams::default(),
        measurement_noise: AttitudeNoise {
            gravity: Gravity { f_x: 0.1, f_y: 0.1, f_z: 0.1 },
            heading: Heading { azimuth: 0.05 },
        },
    })
    .expect("valid")
}
