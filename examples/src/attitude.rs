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
    /// The heading reference's rate \[Hz\] (from the ground truth's attitude, as a magnetometer or a
    /// vision system would give it), or none.
    pub heading_rate: Option<f64>,
    /// The heading reference's standard deviation \[rad\].
    pub heading_std: f64,
    /// The prior standard deviation of each gyro bias [rad/s].
    pub bias_prior: f64,
    /// Tangent components the filter considers rather than estimates
    /// ([`estimator_core::Ekf::with_considered`]): none by default.
    pub considered: &'static [&'static str],
    /// The world axes whose turn the filter holds ([`estimator_core::Ekf::with_considered_world`]):
    /// none by default.
    pub considered_world: &'static [&'static str],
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
            considered: &[],
            considered_world: &[],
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
    /// The standard deviation of the attitude about each body axis \[rad\], per sample.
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

/// The attitude and gyro-bias EKF of the recording: started at the ground truth's first attitude
/// (as the baselines are) with zero biases, with the settings' noise.
pub fn start_filter(rec: &Recording, settings: &Settings) -> Result<GyroBiasEkf, EstimatorError> {
    let q0 = first_truth(rec)?.q;
    let d = settings.gyro_density;
    GyroBiasEkf::new(GyroBiasEkfInit {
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
        measurement_noise: AttitudeNoise {
            gravity: Gravity { f_x: settings.gravity_std, f_y: settings.gravity_std, f_z: settings.gravity_std },
            heading: Heading { azimuth: settings.heading_std },
        },
    })?
    .with_considered(settings.considered)?
    .with_considered_world(settings.considered_world)
}

/// The ground truth's first sample, where the run starts.
fn first_truth(rec: &Recording) -> Result<&crate::euroc::TruthSample, EstimatorError> {
    rec.truth.first().ok_or(EstimatorError::InvalidInit {
        field: "mean",
        name: "q_w",
        reason: "the recording has no ground truth to start from",
    })
}

/// Which measurements the EKF fuses at each IMU sample: the accelerometer as gravity when the
/// sample is picked (every n-th, within the window of g), then the heading reference when one is
/// due (from the ground truth, at the settings' rate). The EKF's own run and the CSV log it is
/// replayed from ([`write_log`]) take their measurements from here, so they are the same.
pub struct Fusion<'a> {
    rec: &'a Recording,
    settings: Settings,
    axis: HeadingData,
    /// The first IMU sample at or after the first ground-truth time.
    pub start: usize,
    next_heading: f64,
}

/// The measurements of one IMU sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleMeasurements {
    /// The accelerometer as a gravity sensor, if fused.
    pub gravity: Option<Gravity>,
    /// The heading reference and the body axis it measures, if one is due.
    pub heading: Option<(Heading, HeadingData)>,
    /// The ground truth at the sample's time, where it has one.
    pub truth: Option<crate::euroc::TruthSample>,
}

impl<'a> Fusion<'a> {
    /// The schedule of a recording, refusing a heading rate that is not positive and finite.
    pub fn new(rec: &'a Recording, settings: &Settings) -> Result<Self, EstimatorError> {
        if let Some(rate) = settings.heading_rate
            && !(rate.is_finite() && rate > 0.0)
        {
            return Err(EstimatorError::InvalidInit {
                field: "heading_rate",
                name: "Heading",
                reason: "a reference's rate must be positive and finite",
            });
        }
        let first = first_truth(rec)?;
        let start = rec.imu.iter().position(|s| s.t >= first.t).unwrap_or(rec.imu.len());
        Ok(Fusion { rec, settings: *settings, axis: heading_axis(&first.q), start, next_heading: first.t })
    }

    /// The measurements of sample k; call it once per sample, in order, from `start`.
    pub fn at(&mut self, k: usize) -> SampleMeasurements {
        let s = &self.rec.imu[k];
        let a = s.accel;
        let magnitude = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        let picked = (k - self.start).is_multiple_of(self.settings.gravity_every.max(1));
        let g = AttitudeParams::default().g;
        let gravity = (picked && (magnitude - g).abs() < self.settings.gravity_window).then_some(Gravity {
            f_x: a[0],
            f_y: a[1],
            f_z: a[2],
        });
        let truth = truth_at(&self.rec.truth, s.t);
        let mut heading = None;
        if let (Some(rate), Some(truth)) = (self.settings.heading_rate, truth)
            && s.t >= self.next_heading
        {
            heading = Some((Heading { azimuth: azimuth(&truth.q, &self.axis) }, self.axis));
            self.next_heading += 1.0 / rate;
        }
        SampleMeasurements { gravity, heading, truth }
    }
}

/// Runs the attitude and gyro-bias EKF over the recording from the first ground-truth time: at
/// each IMU sample it fuses what [`Fusion`] gives, then steps to the next sample with this
/// sample's rate.
pub fn run_ekf(rec: &Recording, settings: &Settings) -> Result<EkfRun, EstimatorError> {
    let mut fusion = Fusion::new(rec, settings)?;
    let mut ekf = start_filter(rec, settings)?;
    let mut run = EkfRun::default();
    for k in fusion.start..rec.imu.len() {
        let s = &rec.imu[k];
        let m = fusion.at(k);
        if let Some(z) = m.gravity {
            ekf.update(&z, &GravityData {})?;
            run.gravity_updates += 1;
        }
        if let Some((z, axis)) = m.heading {
            ekf.update(&z, &axis)?;
            run.heading_updates += 1;
        }
        record(&mut run, &ekf, s.t, m.truth.as_ref());
        let Some(next) = rec.imu.get(k + 1) else { break };
        let w = s.gyro;
        ekf.predict(&AttitudeInput { w_x: w[0], w_y: w[1], w_z: w[2] }, next.t - s.t)?;
    }
    Ok(run)
}

/// The CSV log of a run, in the model's own words, for `estimator-replay`: the gyro as inputs
/// (`inputs.csv`: time,w_x,w_y,w_z), the measurements [`Fusion`] picks (`gravity.csv`:
/// time,f_x,f_y,f_z; `heading.csv`: time,azimuth,c_x,c_y,c_z), and the ground truth at every IMU
/// sample that has one, the attitude and the biases apart so that each is scored on its own
/// degrees of freedom (`truth_attitude.csv`: time,q_w,q_x,q_y,q_z; `truth_bias.csv`:
/// time,b_x,b_y,b_z). Numbers are written in Rust's shortest round-trip form, so the replay reads
/// back exactly what the run used.
pub fn write_log(
    rec: &Recording,
    settings: &Settings,
    dir: &std::path::Path,
) -> Result<(), Box<dyn std::error::Error>> {
    use std::io::Write;
    std::fs::create_dir_all(dir)?;
    let file = |name: &str, header: &str| -> std::io::Result<std::io::BufWriter<std::fs::File>> {
        let mut w = std::io::BufWriter::new(std::fs::File::create(dir.join(name))?);
        writeln!(w, "{header}")?;
        Ok(w)
    };
    let mut inputs = file("inputs.csv", "time,w_x,w_y,w_z")?;
    let mut gravity = file("gravity.csv", "time,f_x,f_y,f_z")?;
    let mut heading = file("heading.csv", "time,azimuth,c_x,c_y,c_z")?;
    let mut attitude = file("truth_attitude.csv", "time,q_w,q_x,q_y,q_z")?;
    let mut bias = file("truth_bias.csv", "time,b_x,b_y,b_z")?;
    let mut fusion = Fusion::new(rec, settings)?;
    for k in fusion.start..rec.imu.len() {
        let s = &rec.imu[k];
        let t = s.t;
        let m = fusion.at(k);
        writeln!(inputs, "{t},{},{},{}", s.gyro[0], s.gyro[1], s.gyro[2])?;
        if let Some(z) = m.gravity {
            writeln!(gravity, "{t},{},{},{}", z.f_x, z.f_y, z.f_z)?;
        }
        if let Some((z, c)) = m.heading {
            writeln!(heading, "{t},{},{},{},{}", z.azimuth, c.c_x, c.c_y, c.c_z)?;
        }
        if let Some(g) = m.truth {
            writeln!(attitude, "{t},{},{},{},{}", g.q[0], g.q[1], g.q[2], g.q[3])?;
            writeln!(bias, "{t},{},{},{}", g.bias[0], g.bias[1], g.bias[2])?;
        }
    }
    for mut w in [inputs, gravity, heading, attitude, bias] {
        w.flush()?;
    }
    Ok(())
}

/// What `estimator-replay` gives for a log [`write_log`] wrote: the replay scored once against
/// the attitude's truth (3 dof) and once against the biases' (3 dof).
#[derive(Debug, Clone)]
pub struct Replayed {
    /// The attitude error angle's RMS over the flight \[rad\].
    pub attitude_rmse: f64,
    /// The mean NEES of the attitude and of the biases.
    pub anees_attitude: f64,
    /// See [`anees_attitude`](Self::anees_attitude).
    pub anees_bias: f64,
    /// The final mean (q_w, q_x, q_y, q_z, b_x, b_y, b_z) and the measurements fused.
    pub mean: Vec<f64>,
    /// Gravity and heading updates accepted.
    pub accepted: usize,
    /// The replay's own summary (the attitude-scored run).
    pub report: estimator_replay::Report,
}

/// Replays the log in `dir` through `estimator-replay`, ungated (the EKF's own run gates nothing),
/// from the same filter [`start_filter`] builds.
pub fn replay_log(
    rec: &Recording,
    settings: &Settings,
    dir: &std::path::Path,
) -> Result<Replayed, Box<dyn std::error::Error>> {
    use estimator_replay::Replay;
    let run = |truth: &str| -> Result<estimator_replay::Report, Box<dyn std::error::Error>> {
        let mut replay = Replay::new(start_filter(rec, settings)?).inputs(dir.join("inputs.csv"))?;
        replay = replay.observation(Gravity::observed(), dir.join("gravity.csv"))?;
        if settings.heading_rate.is_some() {
            replay = replay.observation(Heading::observed(), dir.join("heading.csv"))?;
        }
        let s =
            estimator_replay::Settings { gate_probability: None, lockout: None, progress: false, ..Default::default() };
        Ok(replay.truth(dir.join(truth))?.settings(s).run(None)?)
    };
    let (attitude, bias) = (run("truth_attitude.csv")?, run("truth_bias.csv")?);
    let score = |r: &estimator_replay::Report| r.score.clone().ok_or("the replay scored no truth row");
    let (sa, sb) = (score(&attitude)?, score(&bias)?);
    let attitude_rmse = sa.rotation_rmse.first().map(|r| r.1).ok_or("no rotation scored")?;
    Ok(Replayed {
        attitude_rmse,
        anees_attitude: sa.nees_mean,
        anees_bias: sb.nees_mean,
        mean: attitude.estimate.clone(),
        accepted: attitude.updates().0,
        report: attitude,
    })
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
