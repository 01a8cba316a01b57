//! Hand-written EKFs, as an expert would write them with nalgebra: the lecture's analytic J, Ju and
//! H for the bias filter, and the RK4 chain rule for the pendulum. They share the generated
//! filters' algebra (Joseph form, Cholesky solve, angle wrapping) but none of their code, so they
//! serve both as the benchmark baseline and as an independent check of the generated filters.

use crate::pendulum::PendulumParams;
use estimator_core::nalgebra::{Matrix2, Matrix2x3, Matrix2x4, Matrix3, Matrix4, Matrix4x2, Vector2, Vector3, Vector4};
use estimator_core::wrap_angle;

/// The lecture's bias EKF on X = [x, y, phi, b], written by hand.
#[derive(Debug, Clone, Copy)]
pub struct HandBiasEkf {
    /// Mean.
    pub x: Vector4<f64>,
    /// Covariance.
    pub p: Matrix4<f64>,
    /// Input noise density diag(s_v^2, s_omega^2); one step adds Ju S Ju' / dt.
    pub qu: Matrix2<f64>,
    /// Random-walk density of the bias [rad/s/sqrt(s)]: q44 = drift^2 dt.
    pub drift: f64,
    /// Measurement noise covariance diag(sigma_r^2, sigma_bearing^2).
    pub r: Matrix2<f64>,
    /// Lidar offset ahead of the axle \[m\].
    pub d: f64,
}

impl HandBiasEkf {
    /// x(k+1) = x + T v cos(phi), y + T v sin(phi), phi + T (omega - b), b.
    pub fn predict(&mut self, v: f64, omega: f64, dt: f64) {
        let (s, c) = self.x[2].sin_cos();
        let j = Matrix4::new(
            1.0,
            0.0,
            -dt * v * s,
            0.0, //
            0.0,
            1.0,
            dt * v * c,
            0.0, //
            0.0,
            0.0,
            1.0,
            -dt, //
            0.0,
            0.0,
            0.0,
            1.0,
        );
        let ju = Matrix4x2::new(dt * c, 0.0, dt * s, 0.0, 0.0, dt, 0.0, 0.0);
        self.x = Vector4::new(
            self.x[0] + dt * v * c,
            self.x[1] + dt * v * s,
            wrap_angle(self.x[2] + dt * (omega - self.x[3])),
            self.x[3],
        );
        let mut p = j * self.p * j.transpose();
        if dt > 0.0 {
            p += ju * self.qu * ju.transpose() / dt;
        }
        // The bias walk integrated over the step, with what it feeds into the heading
        // (phi' = -b): var phi += q dt^3 / 3, cov(phi, b) += -q dt^2 / 2, var b += q dt.
        let q = self.drift * self.drift;
        p[(2, 2)] += q * dt.powi(3) / 3.0;
        p[(2, 3)] -= q * dt * dt / 2.0;
        p[(3, 2)] -= q * dt * dt / 2.0;
        p[(3, 3)] += q * dt;
        self.p = (p + p.transpose()) * 0.5;
    }

    /// Range and bearing to (xa, ya) from the lidar at (x + d cos(phi), y + d sin(phi)); returns the NIS,
    /// or `None` if S is not positive definite.
    pub fn update(&mut self, range: f64, bearing: f64, xa: f64, ya: f64) -> Option<f64> {
        let (s, c) = self.x[2].sin_cos();
        let (dx, dy) = (xa - self.x[0] - self.d * c, ya - self.x[1] - self.d * s);
        let r2 = dx * dx + dy * dy;
        let r = r2.sqrt();
        // H = dg/dxs * dxs/dX (chain rule), with the columns of x, y, phi, b.
        let (dxs_dphi, dys_dphi) = (-self.d * s, self.d * c);
        let h = Matrix2x4::new(
            -dx / r,
            -dy / r,
            -(dx * dxs_dphi + dy * dys_dphi) / r,
            0.0,
            dy / r2,
            -dx / r2,
            (dy * dxs_dphi - dx * dys_dphi) / r2 - 1.0,
            0.0,
        );
        let innovation = Vector2::new(range - r, wrap_angle(bearing - (dy.atan2(dx) - self.x[2])));
        let pht = self.p * h.transpose();
        let s_mat = h * pht + self.r;
        let s_mat = (s_mat + s_mat.transpose()) * 0.5;
        let chol = s_mat.cholesky()?;
        let k = chol.solve(&pht.transpose()).transpose();
        let nis = innovation.dot(&chol.solve(&innovation));
        let mut x = self.x + k * innovation;
        x[2] = wrap_angle(x[2]);
        let ikh = Matrix4::identity() - k * h;
        let p = ikh * self.p * ikh.transpose() + k * self.r * k.transpose();
        self.x = x;
        self.p = (p + p.transpose()) * 0.5;
        Some(nis)
    }
}

/// The pendulum's continuous dynamics g(x) and G = dg/d[theta, omega, k1].
pub fn pendulum_dynamics(x: Vector2<f64>, k1: f64, p: &PendulumParams) -> (Vector2<f64>, Matrix2x3<f64>) {
    let j = p.m1 * p.a1 * p.a1 + p.i1;
    let g = Vector2::new(x[1], -(k1 * x[1] - p.a1 * p.g * p.m1 * x[0].sin()) / j);
    let jac = Matrix2x3::new(0.0, 1.0, 0.0, p.a1 * p.g * p.m1 * x[0].cos() / j, -k1 / j, -x[1] / j);
    (g, jac)
}

/// One RK4 step of the pendulum and its Jacobian with respect to [theta, omega, k1], by the chain
/// rule through the four stages.
pub fn pendulum_rk4(x: Vector2<f64>, k1: f64, p: &PendulumParams, h: f64) -> (Vector2<f64>, Matrix2x3<f64>) {
    let seed = Matrix2x3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
    let stage = |xs: Vector2<f64>, dxs: Matrix2x3<f64>| {
        let (g, gj) = pendulum_dynamics(xs, k1, p);
        let gx = Matrix2::new(gj[(0, 0)], gj[(0, 1)], gj[(1, 0)], gj[(1, 1)]);
        let mut d = gx * dxs;
        d[(0, 2)] += gj[(0, 2)];
        d[(1, 2)] += gj[(1, 2)];
        (g, d)
    };
    let (k1v, dk1) = stage(x, seed);
    let (k2v, dk2) = stage(x + k1v * (h / 2.0), seed + dk1 * (h / 2.0));
    let (k3v, dk3) = stage(x + k2v * (h / 2.0), seed + dk2 * (h / 2.0));
    let (k4v, dk4) = stage(x + k3v * h, seed + dk3 * h);
    (x + (k1v + (k2v + k3v) * 2.0 + k4v) * (h / 6.0), seed + (dk1 + (dk2 + dk3) * 2.0 + dk4) * (h / 6.0))
}

/// The pendulum friction EKF on X = [theta, omega, k1], written by hand.
#[derive(Debug, Clone, Copy)]
pub struct HandPendulumEkf {
    /// Mean.
    pub x: Vector3<f64>,
    /// Covariance.
    pub p: Matrix3<f64>,
    /// Known parameters (k1 is taken from the state).
    pub params: PendulumParams,
    /// Random-walk density of k1: q33 = drift^2 dt.
    pub drift: f64,
    /// Encoder noise variance.
    pub r: f64,
}

impl HandPendulumEkf {
    /// One RK4 step.
    pub fn predict(&mut self, dt: f64) {
        let (next, j2) = pendulum_rk4(Vector2::new(self.x[0], self.x[1]), self.x[2], &self.params, dt);
        let mut j = Matrix3::identity();
        j.fixed_view_mut::<2, 3>(0, 0).copy_from(&j2);
        self.x = Vector3::new(wrap_angle(next[0]), next[1], self.x[2]);
        let mut p = j * self.p * j.transpose();
        // The friction walk over the step, with what it feeds into the angle and rate: with
        // m = dx/dk1 over the step, q dt [m m' / 3, m / 2; m' / 2, 1].
        let q = self.drift * self.drift;
        for r in 0..3 {
            for c in 0..3 {
                let (mr, mc) = (if r < 2 { j[(r, 2)] } else { 0.0 }, if c < 2 { j[(c, 2)] } else { 0.0 });
                let (er, ec) = (f64::from(u8::from(r == 2)), f64::from(u8::from(c == 2)));
                p[(r, c)] += q * dt * (mr * mc / 3.0 + (mr * ec + er * mc) / 2.0 + er * ec);
            }
        }
        self.p = (p + p.transpose()) * 0.5;
    }

    /// The encoder angle; returns the NIS, or `None` if S is not positive.
    pub fn update(&mut self, angle: f64) -> Option<f64> {
        let y = wrap_angle(angle - self.x[0]);
        let s = self.p[(0, 0)] + self.r;
        if s.is_nan() || s <= 0.0 {
            return None;
        }
        let k = self.p.column(0) / s;
        let mut ikh = Matrix3::identity();
        ikh.set_column(0, &(Vector3::new(1.0, 0.0, 0.0) - k));
        let p = ikh * self.p * ikh.transpose() + k * self.r * k.transpose();
        self.x += k * y;
        self.x[0] = wrap_angle(self.x[0]);
        self.p = (p + p.transpose()) * 0.5;
        Some(y * y / s)
    }
}

/// The bias filter's benchmark step: the generated filter beside the hand-written one, its
/// input, step and sighting. `benches/ekf.rs` times it and `examples/bias_step.rs` prints its
/// result for FilterPy's comparison (`benches/filterpy/compare.sh`), so both use the same step.
pub mod bias_step {
    use super::HandBiasEkf;
    use crate::unicycle::*;
    use estimator_core::nalgebra::{Matrix2, Matrix4, Vector4};
    use estimator_core::{InputNoise, ProcessNoise};

    /// The step \[s\].
    pub const DT: f64 = 0.005;
    /// The speed and turn rate.
    pub const U: UnicycleInput = UnicycleInput { v: 1.0, omega: 0.1 };
    /// The landmark sighted.
    pub const LANDMARK: RangeBearingData = RangeBearingData { xa: 10.0, ya: 5.0 };
    /// The sighting.
    pub const Z: RangeBearing = RangeBearing { range: 11.0, bearing: 0.35 };

    /// The generated and the hand-written filter, at the same start.
    pub fn filters() -> (BiasEkf, HandBiasEkf) {
        let generated = BiasEkf::new(BiasEkfInit {
            mean: BiasEkfAugmented { x: 0.0, y: 0.0, phi: 0.1, b: 0.0 },
            std: BiasEkfAugmented { x: 0.1, y: 0.1, phi: 0.05, b: 0.02 },
            process_noise: ProcessNoise::Density(BiasEkfAugmented { b: 1e-4, ..Default::default() }),
            input_noise: InputNoise::Density(UnicycleInput { v: 0.05, omega: 0.02 }),
            params: UnicycleParams { b: 0.0, d: 0.4 },
            measurement_noise: UnicycleNoise { range_bearing: RangeBearing { range: 0.1, bearing: 0.01 } },
        })
        .expect("valid constants");
        let hand = HandBiasEkf {
            x: Vector4::new(0.0, 0.0, 0.1, 0.0),
            p: Matrix4::from_diagonal(&Vector4::new(0.01, 0.01, 0.0025, 0.0004)),
            qu: Matrix2::new(0.0025, 0.0, 0.0, 0.0004),
            drift: 1e-4,
            r: Matrix2::new(0.01, 0.0, 0.0, 0.0001),
            d: 0.4,
        };
        (generated, hand)
    }
}

/// The pendulum's benchmark step (RK4, an encoder update): the generated filter beside the
/// hand-written one, at the same start. `benches/ekf.rs` times it, `examples/step_loop.rs` counts
/// its instructions.
pub mod pendulum_step {
    use super::HandPendulumEkf;
    use crate::pendulum::*;
    use estimator_core::nalgebra::{Matrix3, Vector3};
    use estimator_core::{InputNoise, ProcessNoise};

    /// The step \[s\].
    pub const DT: f64 = 0.001;
    /// The encoder's reading.
    pub const Z: Encoder = Encoder { angle: 2.5001 };

    /// The generated and the hand-written filter, at the same start.
    pub fn filters() -> (FrictionEkf, HandPendulumEkf) {
        let generated = FrictionEkf::new(FrictionEkfInit {
            mean: FrictionEkfAugmented { theta: 2.5, omega: 0.0, k1: 1e-4 },
            std: FrictionEkfAugmented { theta: 0.01, omega: 0.1, k1: 1e-4 },
            process_noise: ProcessNoise::Density(FrictionEkfAugmented { k1: 1e-5, ..Default::default() }),
            input_noise: InputNoise::Density(PendulumInput {}),
            params: PendulumParams::default(),
            measurement_noise: PendulumNoise { encoder: Encoder { angle: 1e-3 } },
        })
        .expect("valid constants");
        let hand = HandPendulumEkf {
            x: Vector3::new(2.5, 0.0, 1e-4),
            p: Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-2, 1e-8)),
            params: PendulumParams::default(),
            drift: 1e-5,
            r: 1e-6,
        };
        (generated, hand)
    }
}

/// The attitude's benchmark step (an error-state filter, a mean of 7, P of 6): one IMU sample, a
/// predict with the gyro and an update with the accelerometer. `benches/ekf.rs` times it,
/// `examples/step_loop.rs` counts its instructions.
pub mod attitude_step {
    use crate::attitude::{self, autodiff};
    use estimator_core::{InputNoise, ProcessNoise};

    /// The step \[s\].
    pub const DT: f64 = 0.005;
    /// The gyro's sample.
    pub const U: attitude::AttitudeInput = attitude::AttitudeInput { w_x: 0.3, w_y: -0.1, w_z: 0.5 };
    /// The accelerometer's sample.
    pub const Z: attitude::Gravity = attitude::Gravity { f_x: 1.0, f_y: 2.0, f_z: 9.5 };

    macro_rules! filter {
        ($m:path) => {{
            use $m as m;
            let q: [f64; 4] = [0.9, 0.1, -0.3, 0.2];
            let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
            m::GyroBiasEkf::new(m::GyroBiasEkfInit {
                mean: m::GyroBiasEkfAugmented {
                    q_w: q[0] / n,
                    q_x: q[1] / n,
                    q_y: q[2] / n,
                    q_z: q[3] / n,
                    b_x: 0.01,
                    b_y: -0.02,
                    b_z: 0.07,
                },
                std: m::GyroBiasEkfTangent { q_x: 0.01, q_y: 0.01, q_z: 0.01, b_x: 1e-3, b_y: 1e-3, b_z: 1e-3 },
                process_noise: ProcessNoise::Density(m::GyroBiasEkfTangent {
                    b_x: 1.9e-5,
                    b_y: 1.9e-5,
                    b_z: 1.9e-5,
                    ..Default::default()
                }),
                input_noise: InputNoise::Density(m::AttitudeInput { w_x: 1.7e-4, w_y: 1.7e-4, w_z: 1.7e-4 }),
                params: m::AttitudeParams::default(),
                measurement_noise: m::AttitudeNoise {
                    gravity: m::Gravity { f_x: 2.0, f_y: 2.0, f_z: 2.0 },
                    heading: m::Heading { azimuth: 0.01 },
                },
            })
            .expect("valid constants")
        }};
    }

    /// The filter with the model's generated Jacobians, and the same model's by dual numbers.
    pub fn filters() -> (attitude::GyroBiasEkf, autodiff::GyroBiasEkf) {
        (filter!(attitude), filter!(autodiff))
    }
}
