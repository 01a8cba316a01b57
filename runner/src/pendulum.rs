//! A single-pendulum encoder recording through `models::pendulum::FrictionEkf` (RK4), as a thin
//! user of the replay. The physical constants are settings (defaults: the UW pendulum's, by the
//! authors), so another pendulum needs a TOML file, not code.
//!
//! The recording has columns `time,angle` (the UW files' `time_s,segment,theta_rad` are read as
//! such, the segment label ignored); the angle is pi when the arm hangs down.

use crate::config::read_config;
use estimator_core::{InputNoise, ProcessNoise};
use estimator_replay::{Lockout, Outputs, Replay, ReplayError, Report, Settings, Table};
use models::pendulum::*;
use serde::Deserialize;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicU64;

/// The UW single-pendulum recording the command line runs by default.
pub const UW_RECORDING: &str = "data/pendulum_uw/single_pendulum_free_swing_1kHz.csv.gz";

/// The authors' identified viscous friction of the UW pendulum [N m s / rad].
pub const AUTHORS_K1: f64 = 2.239_401_254_935_462e-4;

/// The pendulum's known constants (the model's parameters other than k1).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Physical {
    /// Pivot to centre of mass \[m\].
    pub a1: f64,
    /// Mass \[kg\].
    pub m1: f64,
    /// Inertia about the centre of mass [kg m^2].
    pub i1: f64,
    /// Gravity [m/s^2].
    pub g: f64,
}

impl Default for Physical {
    /// The UW single pendulum, by the authors' identification.
    fn default() -> Self {
        let p = PendulumParams::default();
        Physical { a1: p.a1, m1: p.m1, i1: p.i1, g: 9.810_013_101_274_65 }
    }
}

/// Noise, priors and constants of a pendulum run.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PendulumConfig {
    /// Encoder noise \[rad\] (quantisation and jitter).
    pub encoder_std: f64,
    /// Random-walk density of the rate state [rad/s per sqrt(s)]: what the viscous model misses.
    pub omega_walk: f64,
    /// Prior mean of k1 [N m s / rad].
    pub k1_mean: f64,
    /// Prior sigma of k1 [N m s / rad].
    pub k1_std: f64,
    /// Prior sigma of the initial rate [rad/s] (its mean comes from the first 10 ms).
    pub omega_std: f64,
    /// Period of the look-ahead rows of the estimates CSV \[s\].
    pub snapshot_period: f64,
    /// Longest RK4 step \[s\]: a gap in the recording is integrated in steps no longer than this.
    pub max_step: f64,
    /// Chi-square gate probability for the encoder (1 degree of freedom).
    pub gate_probability: f64,
    /// The known constants.
    pub physical: Physical,
    /// A reference k1 to draw beside the estimate and divide it by (none by default: the
    /// command line takes the UW authors' value only for the UW recording it runs by default).
    pub reference_k1: Option<f64>,
}

impl Default for PendulumConfig {
    fn default() -> Self {
        PendulumConfig {
            encoder_std: 1e-3,
            omega_walk: 0.063,
            k1_mean: 0.0,
            k1_std: 1e-3,
            omega_std: 0.5,
            snapshot_period: 0.05,
            max_step: 0.002,
            gate_probability: 0.999_999,
            physical: Physical::default(),
            reference_k1: None,
        }
    }
}

impl PendulumConfig {
    /// Reads a TOML file; keys it leaves out keep their defaults.
    pub fn from_file(path: &Path) -> Result<Self, crate::config::ConfigError> {
        let text = read_config(path)?;
        let toml = |message: String| crate::config::ConfigError::Toml { path: path.to_path_buf(), message };
        let c: Self = toml::from_str(&text).map_err(|e| toml(e.to_string()))?;
        c.validate().map_err(|e| toml(e.to_string()))?;
        Ok(c)
    }

    /// The constants must describe a pendulum, and the reference must be a friction.
    pub fn validate(&self) -> Result<(), ReplayError> {
        let Physical { a1, m1, i1, g } = self.physical;
        for (setting, value, zero_ok) in [
            ("physical.a1", a1, false),
            ("physical.m1", m1, false),
            ("physical.i1", i1, true),
            ("physical.g", g, false),
        ] {
            if !(value.is_finite() && (value > 0.0 || zero_ok && value == 0.0)) {
                return Err(ReplayError::Setting {
                    setting,
                    message: format!("{value:e} must be finite and positive"),
                });
            }
        }
        if let Some(r) = self.reference_k1
            && !(r.is_finite() && r > 0.0)
        {
            return Err(ReplayError::Setting {
                setting: "reference_k1",
                message: format!("{r:e} must be a finite, positive friction"),
            });
        }
        Ok(())
    }
}

/// Opens the recording as `time,angle`.
fn encoder_table(path: &Path, counter: Arc<AtomicU64>) -> Result<Table, ReplayError> {
    let mut table = Table::csv(path, counter)?;
    table.rename("time_s", "time")?;
    table.rename("theta_rad", "angle")?;
    table.ignore("segment");
    Ok(table)
}

/// The first sample and the rate over the first 10 samples (about 10 ms at 1 kHz).
fn first_samples(path: &Path) -> Result<(f64, f64, f64), ReplayError> {
    let mut table = encoder_table(path, Arc::new(AtomicU64::new(0)))?;
    let cols = table.resolve(&["time", "angle"], &[])?;
    let (tc, ac) = (cols[0].unwrap_or_default(), cols[1].unwrap_or_default());
    let mut samples = Vec::new();
    while samples.len() < 11 && table.advance()? {
        samples.push((table.time(tc)?, table.number(ac)?));
    }
    let Some(&(t0, theta0)) = samples.first() else {
        return Err(ReplayError::Columns { path: path.to_path_buf(), message: "no samples".into() });
    };
    let &(t1, theta1) = samples.last().unwrap_or(&(t0, theta0));
    let omega0 = if t1 > t0 { (theta1 - theta0) / (t1 - t0) } else { 0.0 };
    Ok((t0, theta0, if omega0.is_finite() { omega0 } else { 0.0 }))
}

/// Every `(time, angle)` sample of the recording, in file order.
pub fn encoder_samples(path: &Path) -> Result<Vec<(f64, f64)>, ReplayError> {
    let mut table = encoder_table(path, Arc::new(AtomicU64::new(0)))?;
    let cols = table.resolve(&["time", "angle"], &[])?;
    let (tc, ac) = (cols[0].unwrap_or_default(), cols[1].unwrap_or_default());
    let mut samples = Vec::new();
    while table.advance()? {
        samples.push((table.time(tc)?, table.number(ac)?));
    }
    Ok(samples)
}

/// Runs the friction filter over the recording; with `outputs`, stages `estimates.csv` and
/// `parameters.svg` there.
pub fn run(
    path: &Path,
    c: &PendulumConfig,
    progress: bool,
    outputs: Option<&mut Outputs>,
) -> Result<Report, ReplayError> {
    c.validate()?;
    crate::landmarks::require_file(path)?;
    let (_, theta0, omega0) = first_samples(path)?;
    let filter_error = |e| ReplayError::Filter {
        context: "pendulum settings (encoder_std, omega_walk, k1_mean, k1_std, omega_std, physical)".into(),
        source: e,
    };
    let Physical { a1, m1, i1, g } = c.physical;
    let ekf = FrictionEkf::new(FrictionEkfInit {
        mean: FrictionEkfAugmented { theta: theta0, omega: omega0, k1: c.k1_mean },
        std: FrictionEkfAugmented { theta: c.encoder_std, omega: c.omega_std, k1: c.k1_std },
        process_noise: ProcessNoise::Density(FrictionEkfAugmented { omega: c.omega_walk, ..Default::default() }),
        input_noise: InputNoise::default(),
        params: PendulumParams { k1: c.k1_mean, a1, m1, i1, g },
        measurement_noise: PendulumNoise { encoder: Encoder { angle: c.encoder_std } },
    })
    .map_err(filter_error)?;
    let settings = Settings {
        snapshot_period: Some(c.snapshot_period),
        max_step: Some(c.max_step),
        gate_probability: (c.gate_probability != 1.0).then_some(c.gate_probability),
        // Detected and reported like every other replay's, so that a recording the model does not
        // fit (a run gated almost throughout) says so.
        lockout: Some(Lockout::default()),
        progress,
        ..Settings::default()
    };
    let replay = Replay::new(ekf).settings(settings);
    let table = encoder_table(path, replay.counter())?;
    replay.observation_from::<Encoder, 1, 0>(table, None)?.run(outputs)
}

/// The friction estimate with its +-2 sigma band against the reference k1, staged as `friction.svg`.
pub fn plot_friction(outputs: &mut Outputs, report: &Report, reference: Option<f64>) -> Result<(), ReplayError> {
    let Some(k1) = report.parameters.iter().find(|p| p.name == "k1") else { return Ok(()) };
    let span = (k1.times.first().copied().unwrap_or(0.0), k1.times.last().copied().unwrap_or(0.0));
    let panel = estimator_plots::Panel {
        title: "Pendulum: viscous friction k1 with its +-2 sigma band".into(),
        y_label: "k1 [N m s / rad]".into(),
        series: vec![estimator_plots::BandSeries {
            label: "estimate",
            times: &k1.times,
            estimates: k1.values.clone(),
            sigmas: k1.sigmas.clone(),
            color: 0,
        }],
        reference: reference.map(|r| ("reference k1".to_string(), vec![(span.0, r), (span.1, r)])),
    };
    outputs.draw("friction.svg", || estimator_plots::bands_svg(&[panel]))
}
