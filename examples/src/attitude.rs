//! The 3-D lecture case on a real IMU: `models::attitude`'s error-state EKF (attitude and three
//! gyro biases) over EuRoC V1_02_medium, with the datasheet's noise densities, scored against the
//! ground truth (attitude, b_w, NEES) beside the baselines of [`crate::euroc`].

use crate::euroc::{Baseline, Recording, rotate, truth_at};
use estimator_core::KalmanFilter;
use estimator_core::{EstimatorError, InputNoise, ProcessNoise};
use models::attitude::*;

/// How the EKF is run on the recording.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// The gyroscope's noise density [rad/s/sqrt(Hz)]; the datasheet's is 1.6968e-4.
    pub gyro_density: f64,
    /// The gyro bias's random walk [rad/s^2/sqrt(Hz)]; the datasheet's is 1.9393e-5.
    pub bias_walk: f64,
    /// The accelerometer's standard deviation as a gravity sensor [m/s^2]: not its datasheet
    /// noise (0.028 m/s^2 per sample) but the vehicle's own accelerations, which it cannot tell
    /// from gravity.
    pub gravity_std: f64,
    /// Fuse every n-th accelerometer sample: the vehicle's accelerations are correlated over
    /// tenths of a second, so fusing all 200 per second would count them as independent.
    pub gravity_every: usize,
    /// Fuse only samples whose magnitude is within this of g [m/s^2] (the usual acceleration
    /// detector of attitude filters).
    pub gravity_window: f64,
    /// The heading reference's rate [Hz] (from the ground truth's attitude, as a magnetometer or a
    /// vision system would give it), or none.
    pub heading_rate: Option<f64>,
    /// The heading reference's standard deviation [rad].
    pub heading_std: f64,
    /// The prior standard deviation of each gyro bias [rad/s].
    pub bias_prior: f64,
}

impl Default for Settings {
    /// The datasheet densities; gravity at 50 Hz, with 2 m/s^2, from samples within 1 m/s^2 of g
    /// (chosen on V1_02_medium so that the attitude's and the biases' NEES average 3, their
    /// degrees of freedom); a 1 Hz heading reference of 0.01 rad; a bias prior of 0.05 rad/s.
    fn default() -> Self {
        Settings {
            gyro_density: 1.6968e-4,
            bias_walk: 1.9393e-5,
            gravity_std: 2.0,
            gravity_every: 4,
            gravity_window: 1.0,
            heading_rate: Some(1.0),
            heading_std: 0.01,
            bias_prior: 0.05,
        }
    }
}

/// The EKF's run: its estimates at every IMU sample, their standard deviations and the NEES
/// against the ground truth.
#[derive(Debug, Clone, Default)]
pub struct EkfRun {
    /// The attitude and bias estimates, in the baselines' form.
    pub estimate: Baseline,
    /// The standard deviation of each bias [rad/s], per sample.
    pub bias_std: Vec<[f64; 3]>,
    /// The standard deviation of the attitude about each body axis [rad], per sample.
    pub attitude_std: Vec<[f64; 3]>,
    /// The NEES of the attitude (3 dof) and of the biases (3 dof) against the ground truth (q and
    /// b_w), per sample where the ground truth has a value (NaN elsewhere).
    pub nees_attitude: Vec<f64>,
    /// See [`nees_attitude`](Self::nees_attitude).
    pub nees_bias: Vec<f64>,
    /// How many accelerometer samples were fused, and how many heading references.
    pub gravity_updates: usize,
    /// See [`gravity_updates`](Self::gravity_updates).
    pub heading_updates: usize,
}

/// The body axis that is most horizontal in attitude q: the heading reference measures its
/// azimuth, which is well defined while it stays away from the vertical.
pub fn heading_axis(q: &[f64; 4]) -> HeadingData {
    let axes = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let up = |c: &[f64; 3]| rotate(q, c)[2].abs();
    let c = axes.iter().min_by(|a, b| up(a).total_cmp(&up(b))).copied().unwrap_or(axes[0]);
    HeadingData { c_x: c[0], c_y: c[1], c_z: c[2] }
}

/// The azimuth of body axis `c` in attitude q: what the heading reference reads.
pub fn azimuth(q: &[f64; 4], c: &HeadingData) -> f64 {
    let w = rotate(q, &[c.c_x, c.c_y, c.c_z]);
    w[1].atan2(w[0])
}

/// Runs the attitude and gyro-bias EKF over the recording from the first ground-truth time,
/// started at the ground truth's attitude (as the baselines are) with zero biases.
pub fn run_ekf(rec: &Recording, settings: &Settings) -> Result<EkfRun, EstimatorError> {
    if let Some(rate) = settings.heading_rate
        && !(rate.is_finite() && rate > 0.0)
    {
        return Err(EstimatorError::InvalidInit {
            field: "heading_rate",
            name: "Heading",
            reason: "a reference's rate must be positive and finite",
        });
    }
    let first = rec.truth.first().ok_or(EstimatorError::InvalidInit {
        field: "mean",
        name: "q_w",
        reason: "the recording has no ground truth to start from",
    })?;
    let q0 = first.q;
    let d = settings.gyro_density;
    let mut ekf = GyroBiasEkf::new(GyroBiasEkfInit {
        mean: GyroBiasEkfAugmented { q_w: q0[0], q_x: q0[1], q_y: q0[2], q_z: q0[3], ..Default::default() },
        std: GyroBiasEkfTangent {
            q_x: 0.01,
            q_y: 0.01,
            q_z: 0.01,
            b_x: settings.bias_prior,
            b_y: settings.bias_prior,
            b_z: settings.bias_prior,
        },
        process_noise: ProcessNoise::Density(GyroBiasEkfTangent {
            b_x: settings.bias_walk,
            b_y: settings.bias_walk,
            b_z: settings.bias_walk,
            ..Default::default()
        }),
        input_noise: InputNoise::Density(AttitudeInput { w_x: d, w_y: d, w_z: d }),
        params: AttitudeParams::default(),
        noise: AttitudeNoise {
            gravity: Gravity { f_x: settings.gravity_std, f_y: settings.gravity_std, f_z: settings.gravity_std },
            heading: Heading { azimuth: settings.heading_std },
        },
    })?;
    let axis = heading_axis(&q0);
    let g = AttitudeParams::default().g;
    let start = rec.imu.iter().position(|s| s.t >= first.t).unwrap_or(rec.imu.len());
    let mut run = EkfRun::default();
    let mut next_heading = first.t;
    for k in start..rec.imu.len() {
        let s = &rec.imu[k];
        // Correct at the sample's time, then step to the next sample with this sample's rate.
        let a = s.accel;
        let magnitude = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        if (k - start) % settings.gravity_every.max(1) == 0 && (magnitude - g).abs() < settings.gravity_window {
            ekf.update(&Gravity { f_x: a[0], f_y: a[1], f_z: a[2] }, &GravityData {})?;
            run.gravity_updates += 1;
        }
        let truth = truth_at(&rec.truth, s.t);
        if let (Some(rate), Some(truth)) = (settings.heading_rate, truth)
            && s.t >= next_heading
        {
            ekf.update(&Heading { azimuth: azimuth(&truth.q, &axis) }, &axis)?;
            run.heading_updates += 1;
            next_heading += 1.0 / rate;
        }
        record(&mut run, &ekf, s.t, truth.as_ref());
        let Some(next) = rec.imu.get(k + 1) else { break };
        let w = s.gyro;
        ekf.predict(&AttitudeInput { w_x: w[0], w_y: w[1], w_z: w[2] }, next.t - s.t)?;
    }
    Ok(run)
}

/// Stores the estimate at time t, with its NEES against the truth where there is one.
fn record(run: &mut EkfRun, ekf: &GyroBiasEkf, t: f64, truth: Option<&crate::euroc::TruthSample>) {
    let (e, sd) = (ekf.estimate(), ekf.std());
    run.estimate.t.push(t);
    run.estimate.q.push([e.q_w, e.q_x, e.q_y, e.q_z]);
    run.estimate.bias.push([e.b_x, e.b_y, e.b_z]);
    run.bias_std.push([sd.b_x, sd.b_y, sd.b_z]);
    run.attitude_std.push([sd.q_x, sd.q_y, sd.q_z]);
    let (attitude, bias) = match truth {
        Some(g) => {
            let truth = GyroBiasEkfAugmented {
                q_w: g.q[0],
                q_x: g.q[1],
                q_y: g.q[2],
                q_z: g.q[3],
                b_x: g.bias[0],
                b_y: g.bias[1],
                b_z: g.bias[2],
            };
            let (a, b) = ([true, true, true, false, false, false], [false, false, false, true, true, true]);
            (ekf.nees_of(&truth, &a).unwrap_or(f64::NAN), ekf.nees_of(&truth, &b).unwrap_or(f64::NAN))
        }
        None => (f64::NAN, f64::NAN),
    };
    run.nees_attitude.push(attitude);
    run.nees_bias.push(bias);
}

/// The time average of a NEES series, over the samples that have one.
pub fn mean_finite(values: &[f64]) -> f64 {
    let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    finite.iter().sum::<f64>() / finite.len().max(1) as f64
}

/// The lecture's offline calibration: the gyro averaged while the platform is at rest (the
/// samples before the ground truth starts), then the attitude integrated with that bias removed,
/// from the ground truth's first attitude, with no correction at all.
pub fn stationary_average(rec: &Recording) -> Baseline {
    let t0 = rec.truth.first().map_or(f64::INFINITY, |g| g.t);
    let rest: Vec<_> = rec.imu.iter().filter(|s| s.t < t0).collect();
    let bias = [0, 1, 2].map(|k| rest.iter().map(|s| s.gyro[k]).sum::<f64>() / rest.len().max(1) as f64);
    let mut out = Baseline::default();
    let Some(first) = rec.truth.first() else { return out };
    let mut q = first.q;
    let start = rec.imu.iter().position(|s| s.t >= t0).unwrap_or(rec.imu.len());
    for k in start..rec.imu.len() {
        out.t.push(rec.imu[k].t);
        out.q.push(q);
        out.bias.push(bias);
        let Some(next) = rec.imu.get(k + 1) else { break };
        let w = [0, 1, 2].map(|i| (rec.imu[k].gyro[i] - bias[i]) * (next.t - rec.imu[k].t));
        let e = estimator_core::rotation::exp(&estimator_core::nalgebra::Vector3::from(w));
        let turned = crate::euroc::quat_mul(&q, &[e[0], e[1], e[2], e[3]]);
        let n = turned.iter().map(|v| v * v).sum::<f64>().sqrt();
        q = turned.map(|v| v / n);
    }
    out
}
