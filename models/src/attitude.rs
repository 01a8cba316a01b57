//! The lecture's gyro-bias augmentation in three dimensions: the attitude q of an IMU (body to
//! world, a unit quaternion held by an error-state EKF) and the gyroscope's three biases b. The
//! gyroscope drives the attitude; the accelerometer's gravity direction corrects roll and pitch,
//! and a low-rate heading reference (a magnetometer, or a vision system's yaw) corrects yaw,
//! which gravity alone cannot see: without it the z-bias is observable only through the tilt.

macro_rules! attitude {
    ($($jacobians:tt)*) => {
        estimator_core::model! {
            $($jacobians)*
            /// Attitude kinematics dq/dt = q (x) [0; w - b] / 2, integrated by RK4 (the filter
            /// renormalises q after every step); the gyro reads w + b + noise.
            pub model Attitude {
                states {
                    /// Body to world, Hamilton [w, x, y, z].
                    #[rotation] q,
                }
                inputs {
                    /// The gyroscope's reading, body axes [rad/s].
                    w[3],
                }
                params {
                    /// The gyroscope's bias [rad/s].
                    b[3] = 0.0,
                    /// Gravity [m/s^2].
                    g = 9.81,
                }
                dynamics(rk4) {
                    let wx = w_x - b_x;
                    let wy = w_y - b_y;
                    let wz = w_z - b_z;
                    q_w = -0.5 * (q_x * wx + q_y * wy + q_z * wz);
                    q_x = 0.5 * (q_w * wx + q_y * wz - q_z * wy);
                    q_y = 0.5 * (q_w * wy - q_x * wz + q_z * wx);
                    q_z = 0.5 * (q_w * wz + q_x * wy - q_y * wx);
                }
                /// The accelerometer at rest or moving slowly: the specific force R(q)' [0, 0, g], gravity
                /// seen from the body (the third row of R).
                observation Gravity() {
                    f_x = g * 2.0 * (q_x * q_z - q_w * q_y);
                    f_y = g * 2.0 * (q_y * q_z + q_w * q_x);
                    f_z = g * (1.0 - 2.0 * (q_x * q_x + q_y * q_y));
                }
                /// A heading reference (a magnetometer's, a vision system's): the azimuth in the world's
                /// horizontal plane of the body axis c, atan2 of the y and x components of R(q) c. With c the
                /// body x axis it is the yaw of the Z-Y-X Euler angles; choose a c that stays away from the
                /// vertical (an IMU mounted x up, as EuRoC's, takes its y or z axis).
                observation Heading(c_x, c_y, c_z) {
                    let east = 2.0 * (q_x * q_y + q_w * q_z) * c_x + (1.0 - 2.0 * (q_x * q_x + q_z * q_z)) * c_y
                        + 2.0 * (q_y * q_z - q_w * q_x) * c_z;
                    let north = (1.0 - 2.0 * (q_y * q_y + q_z * q_z)) * c_x + 2.0 * (q_x * q_y - q_w * q_z) * c_y
                        + 2.0 * (q_x * q_z + q_w * q_y) * c_z;
                    #[angle] azimuth = east.atan2(north);
                }
                /// The attitude with the biases known (zero unless set).
                filter AttitudeEkf estimates {}
                /// The attitude and the three gyro biases.
                filter GyroBiasEkf estimates { b }
            }
        }
    };
}

attitude!();

/// The same model with its Jacobians from dual numbers at run time (`#[jacobians(autodiff)]`): the
/// other machinery, composed with the same chart.
pub mod autodiff {
    attitude!(#[jacobians(autodiff)]);
}
