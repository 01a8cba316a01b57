//! What the rotation tests share: the ADIS16448's noise, the attitude filter built from it, and
//! the true gravity and yaw a simulation measures.

use estimator_core::nalgebra::{Vector3, Vector4};
use estimator_core::{InputNoise, ProcessNoise};
use models::attitude::*;
use rand::Rng;
use rand_distr::StandardNormal;

/// The ADIS16448 of EuRoC: gyro noise density [rad/s/sqrt(Hz)] and bias random walk [rad/s^2/sqrt(Hz)].
pub const GYRO_DENSITY: f64 = 1.6968e-4;
pub const BIAS_WALK: f64 = 1.9393e-5;
pub const DT: f64 = 0.005;
/// The heading of the body's x axis: the yaw of a level platform.
pub const FORWARD: HeadingData = HeadingData { c_x: 1.0, c_y: 0.0, c_z: 0.0 };

pub fn quaternion(q: Vector4<f64>) -> GyroBiasEkfAugmented {
    GyroBiasEkfAugmented { q_w: q[0], q_x: q[1], q_y: q[2], q_z: q[3], ..Default::default() }
}

pub fn filter(q: Vector4<f64>, b: Vector3<f64>, std: GyroBiasEkfTangent) -> GyroBiasEkf {
    GyroBiasEkf::new(GyroBiasEkfInit {
        mean: GyroBiasEkfAugmented { b_x: b[0], b_y: b[1], b_z: b[2], ..quaternion(q) },
        std,
        process_noise: ProcessNoise::Density(GyroBiasEkfTangent {
            b_x: BIAS_WALK,
            b_y: BIAS_WALK,
            b_z: BIAS_WALK,
            ..Default::default()
        }),
        input_noise: InputNoise::Density(AttitudeInput { w_x: GYRO_DENSITY, w_y: GYRO_DENSITY, w_z: GYRO_DENSITY }),
        params: AttitudeParams::default(),
        measurement_noise: AttitudeNoise {
            gravity: Gravity { f_x: 0.05, f_y: 0.05, f_z: 0.05 },
            heading: Heading { azimuth: 0.02 },
        },
    })
    .expect("valid init")
}

pub fn tangent_std(rot: f64, bias: f64) -> GyroBiasEkfTangent {
    GyroBiasEkfTangent { q_x: rot, q_y: rot, q_z: rot, b_x: bias, b_y: bias, b_z: bias }
}

/// The specific force of gravity seen from the body at rest, R(q)' [0, 0, g]: the third row of R.
pub fn specific_force(q: &Vector4<f64>) -> Vector3<f64> {
    Vector3::new(
        2.0 * (q[1] * q[3] - q[0] * q[2]),
        2.0 * (q[2] * q[3] + q[0] * q[1]),
        1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]),
    ) * AttitudeParams::default().g
}

/// The yaw of the body's x axis (the Z-Y-X Euler angle), what `FORWARD` headings measure.
pub fn yaw(q: &Vector4<f64>) -> f64 {
    (2.0 * (q[0] * q[3] + q[1] * q[2])).atan2(1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
}

/// A unit quaternion drawn uniformly over the rotations.
pub fn random_unit(rng: &mut impl Rng) -> Vector4<f64> {
    let q = Vector4::from_fn(|_, _| rng.sample::<f64, _>(StandardNormal));
    q / q.norm()
}

/// The accelerometer at rest: `specific_force(q)` with 0.05 m/s^2 of white noise on each axis,
/// the gravity noise of `filter`.
pub fn measured_force(q: &Vector4<f64>, rng: &mut impl Rng) -> Vector3<f64> {
    specific_force(q) + Vector3::from_fn(|_, _| 0.05 * rng.sample::<f64, _>(StandardNormal))
}
