//! The lecture's project scenario and its four cases: the simple EKF with the bias ignored, the EKF
//! estimating the gyro bias, the EKF estimating bias and lidar offset Lx, and the traditional
//! calibration (average the gyro while stationary, subtract, run the simple EKF).

use estimator_core::KalmanFilter;
use estimator_core::consistency::is_observable;
use estimator_core::noise::density_from_sample_std;
use estimator_core::offline::batch::Event;
use estimator_core::offline::record::{Recorder, Recording};
use estimator_core::sim::{self, Measurement, Sensor, Simulation};
use estimator_core::{Ekf, EstimatorError, Filter, Gate, Innovation, NamedVector, wrap_angle};
use estimator_core::{InputNoise, ProcessNoise};
use models::unicycle::*;
use std::f64::consts::PI;
use std::io::Write;
use std::path::Path;

/// Degrees to radians.
pub fn deg(d: f64) -> f64 {
    d * PI / 180.0
}

/// How the true gyro bias evolves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BiasProfile {
    /// A constant bias [rad/s].
    Constant(f64),
    /// A slow, temperature-like drift from `start` towards `end` [rad/s] with time constant `tau` \[s\].
    Drifting {
        /// The bias at the start [rad/s].
        start: f64,
        /// The bias it drifts towards [rad/s].
        end: f64,
        /// The time constant \[s\].
        tau: f64,
    },
}

impl BiasProfile {
    /// The bias at time t.
    pub fn at(&self, t: f64) -> f64 {
        match *self {
            BiasProfile::Constant(b) => b,
            BiasProfile::Drifting { start, end, tau } => end + (start - end) * (-t / tau).exp(),
        }
    }
}

/// A platform driving a loop among landmarks, with a gyro at 200 Hz and a lidar at a few Hz.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// Seed of the noise.
    pub seed: u64,
    /// Step of the speed and gyro signals \[s\] (T in the lecture).
    pub dt: f64,
    /// Stationary period at the start \[s\], for the traditional calibration.
    pub stationary: f64,
    /// Driving time after it \[s\].
    pub driving: f64,
    /// Speed while driving [m/s].
    pub speed: f64,
    /// Time for one loop \[s\].
    pub loop_period: f64,
    /// True gyro bias.
    pub bias: BiasProfile,
    /// True lidar offset Lx \[m\].
    pub lidar_offset: f64,
    /// Landmark positions \[m\].
    pub landmarks: Vec<(f64, f64)>,
    /// Lidar period \[s\], maximum range \[m\] and half field of view \[rad\].
    pub lidar_period: f64,
    /// The lidar's maximum range \[m\].
    pub max_range: f64,
    /// Half its field of view \[rad\].
    pub half_fov: f64,
    /// Noise of the speed and gyro signals.
    pub input_std: UnicycleInput,
    /// Noise of the lidar.
    pub lidar_std: RangeBearing,
}

impl Scenario {
    /// The default scenario, like the lecture's project: a loop among six landmarks, a bias of
    /// 0.4 deg/s, a lidar 0.4 m ahead of the axle at 5 Hz, 20 s stationary then 120 s driving.
    pub fn lecture(seed: u64) -> Self {
        Scenario {
            seed,
            dt: 0.005,
            stationary: 20.0,
            driving: 120.0,
            speed: 1.0,
            loop_period: 60.0,
            bias: BiasProfile::Constant(deg(0.4)),
            lidar_offset: 0.4,
            landmarks: vec![(0.0, 18.0), (12.0, 15.0), (13.0, 2.0), (-10.0, 16.0), (-12.0, 3.0), (1.0, -4.0)],
            lidar_period: 0.2,
            max_range: 15.0,
            half_fov: deg(90.0),
            input_std: UnicycleInput { v: 0.05, omega: deg(1.0) },
            lidar_std: RangeBearing { range: 0.05, bearing: deg(0.5) },
        }
    }

    /// The same loop with a slowly drifting bias, from -0.3 to +0.4 deg/s ("in some dataset, the bias
    /// is slowly time varying").
    pub fn drifting(seed: u64) -> Self {
        Scenario {
            bias: BiasProfile::Drifting { start: deg(-0.3), end: deg(0.4), tau: 60.0 },
            driving: 240.0,
            ..Scenario::lecture(seed)
        }
    }

    /// No landmark ever in view: the bias is not observable.
    pub fn unobservable(seed: u64) -> Self {
        Scenario { landmarks: vec![(200.0, 200.0)], ..Scenario::lecture(seed) }
    }

    /// Number of steps of the whole run.
    pub fn steps(&self) -> usize {
        ((self.stationary + self.driving) / self.dt).round() as usize
    }

    /// The true turn rate: a loop with a gentle weave, zero while stationary.
    fn turn_rate(&self, t: f64) -> f64 {
        if t < self.stationary {
            return 0.0;
        }
        let s = t - self.stationary;
        2.0 * PI / self.loop_period * (1.0 + 0.5 * (2.0 * PI * s / 17.0).sin())
    }

    /// The scenario's lidar for any model whose state starts with (x, y, phi) and whose
    /// observation data are a landmark's (xa, ya): every landmark within range and field of view.
    pub fn lidar<'a, O, D: NamedVector<2>, S: NamedVector<NS>, const NS: usize>(&self, std: O) -> Sensor<'a, O, D, S> {
        let (max_range, half_fov) = (self.max_range, self.half_fov);
        Sensor {
            period: self.lidar_period,
            std,
            candidates: self.landmarks.iter().map(|&(xa, ya)| D::from_vector(&[xa, ya].into())).collect(),
            visible: Box::new(move |s: &S, l: &D| {
                let (s, l) = (s.to_vector(), l.to_vector());
                let (dx, dy) = (l[0] - s[0], l[1] - s[1]);
                (dx * dx + dy * dy).sqrt() <= max_range && wrap_angle(dy.atan2(dx) - s[2]).abs() <= half_fov
            }),
        }
    }

    /// Simulates the ground truth, the noisy speed and gyro, and the lidar.
    pub fn simulate(&self) -> Data {
        let mut rng = sim::rng(self.seed);
        let d = self.lidar_offset;
        let bias = self.bias;
        let sim = sim::simulate::<Unicycle, 3, 2, 2>(
            UnicycleState { x: 0.0, y: 0.0, phi: 0.0 },
            self.steps(),
            self.dt,
            |t| UnicycleParams { b: bias.at(t), d },
            // The gyro reads the real rate plus the bias; the model subtracts the true bias.
            |t, _, p| {
                let moving = t >= self.stationary;
                UnicycleInput { v: if moving { self.speed } else { 0.0 }, omega: self.turn_rate(t) + p.b }
            },
            &self.input_std,
            &mut rng,
        );
        let sensor = self.lidar(self.lidar_std);
        let measurements = sim::observe::<Unicycle, RangeBearing, 3, 2, 2, 2, 2>(&sim, &sensor, &mut rng);
        Data { scenario: self.clone(), sim, measurements }
    }
}

/// One simulated run: truth, inputs and lidar measurements.
pub struct Data {
    /// The scenario it was simulated from.
    pub scenario: Scenario,
    /// The true states and the measured inputs at every step.
    pub sim: Simulation<UnicycleState, UnicycleInput, UnicycleParams>,
    /// The lidar's range-bearing measurements.
    pub measurements: Vec<Measurement<RangeBearing, RangeBearingData>>,
}

impl Data {
    /// The run as a batch fit's log: at each step its sightings, then the predict to the next.
    pub fn batch_log(&self) -> Vec<Event<UnicycleInput, RangeBearing, RangeBearingData>> {
        let steps = self.sim.steps();
        let mut log = Vec::with_capacity(steps + self.measurements.len());
        let mut next = 0;
        for k in 0..=steps {
            while next < self.measurements.len() && self.measurements[next].step == k {
                let m = &self.measurements[next];
                log.push(Event::Update { z: m.z, data: m.data });
                next += 1;
            }
            if k < steps {
                log.push(Event::Predict { input: self.sim.inputs[k], dt: self.sim.dt });
            }
        }
        log
    }

    /// The pose filter a batch fit of `params` runs: the truth's first pose with the tuning's
    /// sigmas, the scenario's input sigmas as densities, `params` held known.
    pub fn batch_filter(&self, tuning: &Tuning, params: UnicycleParams) -> Result<PoseEkf, EstimatorError> {
        let (s, x0, (sx, sy, sphi)) = (&self.scenario, self.sim.truth[0], tuning.pose_std);
        PoseEkf::new(PoseEkfInit {
            mean: PoseEkfAugmented { x: x0.x, y: x0.y, phi: x0.phi },
            std: PoseEkfAugmented { x: sx, y: sy, phi: sphi },
            process_noise: ProcessNoise::default(),
            input_noise: InputNoise::Density(UnicycleInput {
                v: density_from_sample_std(s.input_std.v, s.dt),
                omega: density_from_sample_std(s.input_std.omega, s.dt),
            }),
            params,
            measurement_noise: UnicycleNoise { range_bearing: s.lidar_std },
        })
    }
}

/// A bias drift that tracks the drifting scenario: 0.175 deg/s per s, so q44 = (T * 0.175 deg/s/s)^2.
///
/// The lecture's per-step mapping q44 = (T * rate)^2 makes a random walk whose sigma grows as
/// rate * sqrt(T * t), not rate * t: at T = 5 ms, following a change of R deg/s per s over a time
/// scale tau takes a rate of order R * sqrt(tau / T). The drifting scenario changes by up to
/// 0.7 deg/s per minute; 100 Monte Carlo runs put the consistent rates at 10 to 30 times that raw
/// 0.0117 deg/s/s (ANEES 5.3 at 10 times, 3.4 at 30 times, interval [3.46, 4.57]); this is 15 times,
/// ANEES 3.97.
pub const DRIFT_TRACKING: f64 = 0.175 * PI / 180.0;

/// How the filters are started and tuned.
#[derive(Debug, Clone, Copy)]
pub struct Tuning {
    /// Prior standard deviation of the pose.
    pub pose_std: (f64, f64, f64),
    /// Prior mean and standard deviation of the bias [rad/s]: p44(0) = bias_std^2.
    pub bias_mean: f64,
    /// The bias's prior standard deviation [rad/s].
    pub bias_std: f64,
    /// Random-walk rate of the bias [rad/s per s]: q44 = (T * bias_drift)^2.
    pub bias_drift: f64,
    /// Prior mean and standard deviation of the lidar offset \[m\].
    pub offset_mean: f64,
    /// The offset's prior standard deviation \[m\].
    pub offset_std: f64,
    /// Chi-square gate probability for lidar updates.
    pub gate: f64,
    /// The filters' kind: extended, iterated or unscented.
    pub kind: estimator_core::FilterKind,
}

impl Tuning {
    /// The lecture's tuning: p44(0) = (1 deg/s)^2, "the bias can change up to 1 deg/s in 10 minutes".
    pub fn lecture() -> Self {
        Tuning {
            pose_std: (0.05, 0.05, deg(1.0)),
            bias_mean: 0.0,
            bias_std: deg(1.0),
            bias_drift: deg(1.0) / 600.0,
            offset_mean: 0.0,
            offset_std: 0.5,
            gate: 0.999,
            kind: estimator_core::FilterKind::Extended,
        }
    }
}

/// The four cases of the lecture's "let us run some cases".
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Case {
    /// Simple EKF, bias ignored.
    Simple,
    /// EKF estimating the gyro bias.
    Bias,
    /// EKF estimating the gyro bias and the lidar offset Lx.
    BiasOffset,
    /// Average the gyro while stationary, subtract, run the simple EKF.
    Calibrated,
}

impl Case {
    /// Every case, in the lecture's order.
    pub const ALL: [Case; 4] = [Case::Simple, Case::Bias, Case::BiasOffset, Case::Calibrated];

    /// A label for tables and legends.
    pub fn label(self) -> &'static str {
        match self {
            Case::Simple => "1 simple EKF (b ignored)",
            Case::Bias => "2 EKF estimating b",
            Case::BiasOffset => "3 EKF estimating b, Lx",
            Case::Calibrated => "4 offline calibration",
        }
    }
}

/// The estimate of one parameter at the end of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamResult {
    /// Parameter name.
    pub name: &'static str,
    /// Final estimate, its sigma (0 when the filter holds it fixed) and the final truth.
    pub estimate: f64,
    /// Its final sigma (0 when the filter holds it fixed).
    pub sigma: f64,
    /// The final truth.
    pub truth: f64,
    /// Prior sigma, for the observability test.
    pub prior_sigma: f64,
    /// Whether the filter estimates it.
    pub estimated: bool,
    /// Time after which the error stays within 10 % of the prior sigma, if it does.
    pub converged_at: Option<f64>,
}

impl ParamResult {
    /// The lecture's run-time test: did the measurements shrink the variance to half its prior or
    /// less? `None` when the filter does not estimate it or its prior sigma is zero (nothing to shrink).
    pub fn observable(&self) -> Option<bool> {
        (self.estimated && self.prior_sigma > 0.0).then(|| is_observable(self.prior_sigma, self.sigma, 0.5))
    }
}

/// Everything recorded from one filter over one run.
#[derive(Debug, Clone)]
pub struct Run {
    /// The lecture's case.
    pub case: Case,
    /// Component names of the filter's augmented state.
    pub names: Vec<&'static str>,
    /// Snapshot times \[s\] and, at each, the estimate, sigmas and truth of the augmented state.
    pub times: Vec<f64>,
    /// The estimate at each snapshot.
    pub estimates: Rows,
    /// The sigmas at each.
    pub sigmas: Rows,
    /// The truth at each.
    pub truths: Rows,
    /// NEES at each snapshot (dimension = names.len()).
    pub nees: Vec<f64>,
    /// Time, NIS and gate decision (true = accepted) of every lidar measurement.
    pub nis: Vec<(f64, f64, bool)>,
    /// Position and heading RMSE over every step \[m\], \[rad\].
    pub position_rmse: f64,
    /// The heading's RMSE \[rad\].
    pub heading_rmse: f64,
    /// Final estimate of b and Lx (estimated, calibrated or fixed).
    pub params: Vec<ParamResult>,
}

impl Run {
    /// Lidar measurements the gate rejected.
    pub fn gated(&self) -> usize {
        self.nis.iter().filter(|n| !n.2).count()
    }

    /// Mean NEES over the snapshots.
    pub fn mean_nees(&self) -> f64 {
        self.nees.iter().sum::<f64>() / self.nees.len().max(1) as f64
    }

    /// Mean NIS over every measurement, gated ones included (the gate would bias it low).
    pub fn mean_nis(&self) -> f64 {
        self.nis.iter().map(|n| n.1).sum::<f64>() / self.nis.len().max(1) as f64
    }

    /// The result for parameter `name`.
    pub fn param(&self, name: &str) -> Option<&ParamResult> {
        self.params.iter().find(|p| p.name == name)
    }
}

/// Rows of one width in one buffer: a run's snapshots without an allocation for each (a Monte
/// Carlo ensemble records hundreds per run).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Rows {
    width: usize,
    values: Vec<f64>,
}

impl Rows {
    /// No rows yet, room for `rows` of `width` values.
    pub fn with_capacity(width: usize, rows: usize) -> Self {
        Rows { width, values: Vec::with_capacity(width * rows) }
    }

    /// Appends a row of exactly the width's values.
    pub fn push(&mut self, row: &[f64]) {
        assert_eq!(row.len(), self.width, "a row of {} values in rows of {}", row.len(), self.width);
        self.values.extend_from_slice(row);
    }

    /// The number of rows.
    pub fn len(&self) -> usize {
        self.values.len().checked_div(self.width).unwrap_or(0)
    }

    /// No rows.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// The rows in order.
    pub fn iter(&self) -> std::slice::ChunksExact<'_, f64> {
        self.values.chunks_exact(self.width.max(1))
    }
}

impl std::ops::Index<usize> for Rows {
    type Output = [f64];
    fn index(&self, i: usize) -> &[f64] {
        &self.values[i * self.width..(i + 1) * self.width]
    }
}

impl<'a> IntoIterator for &'a Rows {
    type Item = &'a [f64];
    type IntoIter = std::slice::ChunksExact<'a, f64>;
    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

/// Snapshot rate of the recorded traces [s].
const SNAPSHOT: f64 = 0.1;

/// Runs one filter over the data: predict at every input, update at every lidar measurement.
pub fn run_filter<F, const N: usize>(
    case: Case,
    mut ekf: Ekf<F, 3, 2, 2, N, N>,
    data: &Data,
    tuning: &Tuning,
) -> Result<Run, EstimatorError>
where
    F: Filter<3, 2, 2, N, N, Model = Unicycle>,
{
    let sim = &data.sim;
    let names = <F::Augmented as NamedVector<N>>::NAMES.to_vec();
    let prior_sigma = ekf.std().to_vector();
    let gate = Gate::probability(tuning.gate);
    let every = (SNAPSHOT / sim.dt).round() as usize;
    // Every buffer sized once: a snapshot at every `every` steps and at the last, a NIS for each
    // measurement.
    let rows = sim.steps().checked_div(every).unwrap_or(0) + 2;
    let mut run = Run {
        case,
        names,
        times: Vec::new(),
        estimates: Rows::default(),
        sigmas: Rows::default(),
        truths: Rows::default(),
        nees: Vec::new(),
        nis: Vec::new(),
        position_rmse: 0.0,
        heading_rmse: 0.0,
        params: Vec::new(),
    };
    let (mut sq_pos, mut sq_phi) = (0.0, 0.0);
    let mut nis = Vec::with_capacity(data.measurements.len());
    let mut snapshots = (
        Vec::with_capacity(rows),
        Rows::with_capacity(N, rows),
        Rows::with_capacity(N, rows),
        Rows::with_capacity(N, rows),
        Vec::with_capacity(rows),
    );
    let on_update = |k: usize, outcome: &Result<Innovation<2>, EstimatorError>| match outcome {
        Ok(innovation) => nis.push((sim.time(k), innovation.nis, true)),
        Err(EstimatorError::Gated { nis: value, .. }) => nis.push((sim.time(k), *value, false)),
        Err(_) => {}
    };
    let on_step = |k: usize, ekf: &Ekf<F, 3, 2, 2, N, N>| {
        let truth = &sim.truth[k];
        let s = ekf.state();
        sq_pos += (s.x - truth.x).powi(2) + (s.y - truth.y).powi(2);
        sq_phi += wrap_angle(s.phi - truth.phi).powi(2);
        if k.is_multiple_of(every) || k == sim.steps() {
            let truth_aug = Ekf::<F, 3, 2, 2, N, N>::augment(truth, &sim.params[k]);
            snapshots.0.push(sim.time(k));
            snapshots.1.push(ekf.mean().as_slice());
            snapshots.2.push(ekf.std().to_vector().as_slice());
            snapshots.3.push(truth_aug.to_vector().as_slice());
            snapshots.4.push(ekf.nees(&truth_aug).unwrap_or(f64::NAN));
        }
    };
    sim::replay(&mut ekf, sim, &data.measurements, Some(gate), on_update, on_step)?;
    run.nis = nis;
    (run.times, run.estimates, run.sigmas, run.truths, run.nees) = snapshots;
    let count = (sim.steps() + 1) as f64;
    run.position_rmse = (sq_pos / count).sqrt();
    run.heading_rmse = (sq_phi / count).sqrt();
    let truth_params = sim.params[sim.steps()];
    let param = ekf.params();
    let std = ekf.std().to_vector();
    for (i, name) in ["b", "d"].into_iter().enumerate() {
        let slot = run.names.iter().position(|n| *n == name);
        let truth = truth_params.to_vector()[i];
        let converged_at = slot.and_then(|j| convergence_time(&run, j, 0.1 * prior_sigma[j]));
        run.params.push(ParamResult {
            name,
            estimate: param.to_vector()[i],
            sigma: slot.map_or(0.0, |j| std[j]),
            truth,
            prior_sigma: slot.map_or(0.0, |j| prior_sigma[j]),
            estimated: slot.is_some(),
            converged_at,
        });
    }
    Ok(run)
}

/// The earliest snapshot time after which |estimate - truth| stays within `tolerance`.
fn convergence_time(run: &Run, j: usize, tolerance: f64) -> Option<f64> {
    let mut since = None;
    for (i, t) in run.times.iter().enumerate() {
        if (run.estimates[i][j] - run.truths[i][j]).abs() <= tolerance {
            since.get_or_insert(*t);
        } else {
            since = None;
        }
    }
    since
}

/// The traditional calibration: the mean gyro reading over the stationary period.
pub fn calibrate_bias(data: &Data) -> f64 {
    let n = (data.scenario.stationary / data.sim.dt).floor() as usize;
    let n = n.min(data.sim.inputs.len()).max(1);
    data.sim.inputs[..n].iter().map(|u| u.omega).sum::<f64>() / n as f64
}

fn noise(data: &Data) -> UnicycleNoise {
    UnicycleNoise { range_bearing: data.scenario.lidar_std }
}

/// Runs one case of the lecture on the data.
pub fn run_case(case: Case, data: &Data, tuning: &Tuning) -> Result<Run, EstimatorError> {
    let s = &data.scenario;
    let x0 = data.sim.truth[0];
    let (sx, sy, sphi) = tuning.pose_std;
    let known_offset = UnicycleParams { b: 0.0, d: s.lidar_offset };
    match case {
        Case::Simple | Case::Calibrated => {
            let b = if case == Case::Calibrated { calibrate_bias(data) } else { 0.0 };
            let ekf = PoseEkf::new(PoseEkfInit {
                mean: PoseEkfAugmented { x: x0.x, y: x0.y, phi: x0.phi },
                std: PoseEkfAugmented { x: sx, y: sy, phi: sphi },
                process_noise: ProcessNoise::PerStepRate(PoseEkfAugmented::default()),
                input_noise: InputNoise::PerSample(s.input_std),
                params: UnicycleParams { b, ..known_offset },
                measurement_noise: noise(data),
            })?
            .with_kind(tuning.kind)?;
            run_filter(case, ekf, data, tuning)
        }
        Case::Bias => run_filter(case, bias_filter(data, tuning)?, data, tuning),
        Case::BiasOffset => run_filter(case, bias_offset_filter(data, tuning)?, data, tuning),
    }
}

/// Case 2's filter, estimating b, started at the truth's first pose.
pub fn bias_filter(data: &Data, tuning: &Tuning) -> Result<BiasEkf, EstimatorError> {
    let (s, x0) = (&data.scenario, data.sim.truth[0]);
    let (sx, sy, sphi) = tuning.pose_std;
    BiasEkf::new(BiasEkfInit {
        mean: BiasEkfAugmented { x: x0.x, y: x0.y, phi: x0.phi, b: tuning.bias_mean },
        std: BiasEkfAugmented { x: sx, y: sy, phi: sphi, b: tuning.bias_std },
        process_noise: ProcessNoise::PerStepRate(BiasEkfAugmented { b: tuning.bias_drift, ..Default::default() }),
        input_noise: InputNoise::PerSample(s.input_std),
        params: UnicycleParams { b: 0.0, d: s.lidar_offset },
        measurement_noise: noise(data),
    })?
    .with_kind(tuning.kind)
}

/// Case 3's filter, estimating b and Lx, started at the truth's first pose.
pub fn bias_offset_filter(data: &Data, tuning: &Tuning) -> Result<BiasOffsetEkf, EstimatorError> {
    let (s, x0) = (&data.scenario, data.sim.truth[0]);
    let (sx, sy, sphi) = tuning.pose_std;
    BiasOffsetEkf::new(BiasOffsetEkfInit {
        mean: BiasOffsetEkfAugmented { x: x0.x, y: x0.y, phi: x0.phi, b: tuning.bias_mean, d: tuning.offset_mean },
        std: BiasOffsetEkfAugmented { x: sx, y: sy, phi: sphi, b: tuning.bias_std, d: tuning.offset_std },
        process_noise: ProcessNoise::PerStepRate(BiasOffsetEkfAugmented { b: tuning.bias_drift, ..Default::default() }),
        input_noise: InputNoise::PerSample(s.input_std),
        params: UnicycleParams::default(),
        measurement_noise: noise(data),
    })?
    .with_kind(tuning.kind)
}

/// Runs `ekf` over the data as [`run_filter`] does (updates at a step before its predict, the
/// tuning's gate) and keeps the recording, for the smoother and the observability analysis.
pub fn record<F, const N: usize>(
    ekf: Ekf<F, 3, 2, 2, N, N>,
    data: &Data,
    tuning: &Tuning,
) -> Result<Recording<N, N>, EstimatorError>
where
    F: Filter<3, 2, 2, N, N, Model = Unicycle>,
{
    let sim = &data.sim;
    let gate = Gate::probability(tuning.gate);
    let mut recorder = Recorder::new(ekf);
    let mut next = 0;
    for k in 0..=sim.steps() {
        while next < data.measurements.len() && data.measurements[next].step == k {
            let m = &data.measurements[next];
            match recorder.update_gated(&m.z, &m.data, gate) {
                Ok(_) | Err(EstimatorError::Gated { .. }) => {}
                Err(e) => return Err(e),
            }
            next += 1;
        }
        if k < sim.steps() {
            recorder.predict(&sim.inputs[k], sim.dt)?;
        }
    }
    Ok(recorder.finish().1)
}

/// The four-case table, as printed by the main job.
pub fn table(runs: &[Run]) -> String {
    let mut out = String::new();
    out.push_str(&format!(
        "{:<26} {:>9} {:>10} {:>24} {:>8} {:>20} {:>6} {:>8} {:>8} {:>11} {:>8}\n",
        "case",
        "pos RMSE",
        "head RMSE",
        "b [deg/s] est +- sigma",
        "b true",
        "Lx [m] est +- sigma",
        "Lx",
        "t_b [s]",
        "t_Lx [s]",
        "mean NEES",
        "mean NIS"
    ));
    for run in runs {
        let fmt_param = |p: &ParamResult, scale: f64, prec: usize| -> String {
            if !p.estimated {
                let how = if run.case == Case::Calibrated && p.name == "b" { "calibrated" } else { "fixed" };
                format!("{:.*} ({how})", prec, p.estimate * scale)
            } else if p.observable() == Some(false) {
                format!("not observable (sigma {:.*})", prec, p.sigma * scale)
            } else {
                format!("{:.*} +- {:.*}", prec, p.estimate * scale, prec, p.sigma * scale)
            }
        };
        let conv = |p: &ParamResult| match (p.estimated, p.converged_at) {
            (false, _) => "-".to_string(),
            (true, Some(t)) => format!("{t:.1}"),
            (true, None) => "never".to_string(),
        };
        let (b, d) = (run.param("b").expect("b"), run.param("d").expect("d"));
        let to_deg = 180.0 / PI;
        out.push_str(&format!(
            "{:<26} {:>7.3} m {:>6.2} deg {:>24} {:>8.3} {:>20} {:>6.2} {:>8} {:>8} {:>6.2} ({}) {:>8.2}\n",
            run.case.label(),
            run.position_rmse,
            run.heading_rmse * to_deg,
            fmt_param(b, to_deg, 3),
            b.truth * to_deg,
            fmt_param(d, 1.0, 3),
            d.truth,
            conv(b),
            conv(d),
            run.mean_nees(),
            run.names.len(),
            run.mean_nis(),
        ));
    }
    out
}

/// The lecture's far start: no stationary start, 140 s of driving, the lidar every
/// `lidar_period` s, simulated from `seed`; with the heading error a filter is to start with,
/// `error` turned one way on even seeds and the other way on odd ones.
pub fn far_start(seed: u64, lidar_period: f64, error: f64) -> (Data, f64) {
    let scenario = Scenario { stationary: 0.0, driving: 140.0, lidar_period, ..Scenario::lecture(seed) };
    (scenario.simulate(), if seed.is_multiple_of(2) { error } else { -error })
}

/// Writes the run's inputs (`time,v,omega`) and lidar (`time,range,bearing,xa,ya`) as CSV files in `dir`.
pub fn write_log(data: &Data, dir: &Path) -> std::io::Result<()> {
    let sim = &data.sim;
    let mut inputs = std::io::BufWriter::new(std::fs::File::create(dir.join("inputs.csv"))?);
    writeln!(inputs, "time,v,omega")?;
    for (k, u) in sim.inputs.iter().enumerate() {
        writeln!(inputs, "{:.6},{:.17e},{:.17e}", k as f64 * sim.dt, u.v, u.omega)?;
    }
    let mut lidar = std::io::BufWriter::new(std::fs::File::create(dir.join("lidar.csv"))?);
    writeln!(lidar, "time,range,bearing,xa,ya")?;
    for m in &data.measurements {
        writeln!(
            lidar,
            "{:.6},{:.17e},{:.17e},{},{}",
            m.step as f64 * sim.dt,
            m.z.range,
            m.z.bearing,
            m.data.xa,
            m.data.ya
        )?;
    }
    Ok(())
}

/// Case 2's filter started `heading_error` off its true heading with the sigma `heading_std`
/// (the lecture's, `Tuning::lecture().pose_std.2`, is 1 degree: an overconfident start for an
/// error of tens of degrees), replayed through `estimator-replay` from the CSV files of the run written to
/// `dir`, with `settings`, correcting with `update` (the filter's kind): whether it converged
/// (the final position within 0.1 m, the bias within 3 sigma).
pub fn converges_through_replay(
    data: &Data,
    dir: &Path,
    heading_error: f64,
    heading_std: f64,
    settings: estimator_replay::Settings,
    update: estimator_core::FilterKind,
) -> Result<bool, Box<dyn std::error::Error>> {
    write_log(data, dir)?;
    let (s, x0) = (&data.scenario, data.sim.truth[0]);
    let tuning = Tuning::lecture();
    let (sx, sy, _) = tuning.pose_std;
    let ekf = BiasEkf::new(BiasEkfInit {
        mean: BiasEkfAugmented { x: x0.x, y: x0.y, phi: x0.phi + heading_error, b: tuning.bias_mean },
        std: BiasEkfAugmented { x: sx, y: sy, phi: heading_std, b: tuning.bias_std },
        process_noise: ProcessNoise::PerStepRate(BiasEkfAugmented { b: tuning.bias_drift, ..Default::default() }),
        input_noise: InputNoise::PerSample(s.input_std),
        params: UnicycleParams { b: 0.0, d: s.lidar_offset },
        measurement_noise: UnicycleNoise { range_bearing: s.lidar_std },
    })?
    .with_kind(update)?;
    let report = estimator_replay::Replay::new(ekf)
        .inputs(dir.join("inputs.csv"))?
        .observation(RangeBearing::observed(), dir.join("lidar.csv"))?
        .settings(settings)
        .run(None)?;
    let last = data.sim.truth.last().expect("truth");
    let (x, _) = report.get("x").expect("x");
    let (y, _) = report.get("y").expect("y");
    let (b, sb) = report.get("b").expect("b");
    let bias = data.sim.params.last().expect("params").b;
    Ok(converged((x - last.x, y - last.y), (b - bias, sb)))
}

/// A run converged: its final position `error` within 0.1 m of the truth, and its bias's error
/// within 3 of its sigma, both strictly.
fn converged(error: (f64, f64), (bias_error, bias_sigma): (f64, f64)) -> bool {
    (error.0.powi(2) + error.1.powi(2)).sqrt() < 0.1 && bias_error.abs() < 3.0 * bias_sigma
}

#[cfg(test)]
mod tests {
    use super::Rows;

    /// Rows pushed one by one read back by index and in order, each of the width's values.
    #[test]
    fn rows_read_back_as_pushed() {
        let mut rows = Rows::with_capacity(3, 1);
        assert_eq!((rows.is_empty(), rows.len(), rows.iter().next()), (true, 0, None));
        rows.push(&[1.0, 2.0, 3.0]);
        rows.push(&[4.0, 5.0, 6.0]);
        assert_eq!((rows.len(), rows.is_empty()), (2, false));
        assert_eq!((&rows[0], &rows[1]), (&[1.0, 2.0, 3.0][..], &[4.0, 5.0, 6.0][..]));
        let all: Vec<&[f64]> = (&rows).into_iter().collect();
        assert_eq!(all, [&[1.0, 2.0, 3.0][..], &[4.0, 5.0, 6.0][..]]);
        // No width: no rows, whatever is asked.
        assert_eq!((Rows::default().len(), Rows::default().iter().count()), (0, 0));
    }

    /// Converged: within 0.1 m (the distance, not either axis) and 3 sigmas, each bound excluded.
    #[test]
    fn a_run_converges_strictly_inside_both_bounds() {
        use super::converged;
        assert!(converged((0.05, -0.05), (-0.29, 0.1)));
        // 0.06 and 0.08 are 0.1 m apart; 0.2 on one axis is beyond whatever the other.
        assert!(!converged((0.06, 0.08), (0.0, 0.1)) && !converged((0.2, 0.0), (0.0, 0.1)));
        assert!(!converged((0.08, 0.07), (0.0, 0.1)));
        assert!(!converged((0.0, 0.0), (-3.0, 1.0)) && !converged((0.0, 0.0), (3.5, 1.0)));
        // 3 sigmas of 0.1 are 0.3.
        assert!(!converged((0.0, 0.0), (0.5, 0.1)));
    }

    #[test]
    #[should_panic(expected = "a row of 2 values in rows of 3")]
    fn a_row_of_another_width_is_refused() {
        Rows::with_capacity(3, 1).push(&[1.0, 2.0]);
    }
}
