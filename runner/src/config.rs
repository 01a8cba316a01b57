//! Noise and initial values of a landmark-robot run, from defaults, a TOML file and command-line
//! flags (in that order of precedence, flags last). Unknown keys in the file are errors, and so are
//! values that cannot work (a negative noise, a gate probability outside (0, 1)), before any data
//! is read.

use estimator_replay::{Lockout, Settings};
use serde::Deserialize;
use std::path::Path;

/// Which filter of `models::commanded` to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum FilterKind {
    /// Pose only.
    Plain,
    /// Pose and yaw-rate bias.
    Bias,
    /// Pose, yaw-rate bias and yaw-rate scale factor.
    BiasScale,
}

impl FilterKind {
    /// Every filter, in the order of docs/real-data.md's table.
    pub const ALL: [FilterKind; 3] = [FilterKind::Plain, FilterKind::Bias, FilterKind::BiasScale];

    /// The name used on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            FilterKind::Plain => "plain",
            FilterKind::Bias => "bias",
            FilterKind::BiasScale => "bias-scale",
        }
    }
}

/// Noise densities of the speed [m/s sqrt(s)] and the yaw rate [rad/s sqrt(s)] commands: one step
/// of dt adds Ju S Ju' / dt, whatever the command rate.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputNoise {
    /// The speed command's \[m/s sqrt(s)\].
    pub v: f64,
    /// The yaw rate command's \[rad/s sqrt(s)\].
    pub omega: f64,
}

/// Standard deviations of range \[m\] and bearing \[rad\].
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeasurementStd {
    /// The range's \[m\].
    pub range: f64,
    /// The bearing's \[rad\].
    pub bearing: f64,
}

/// A pose [m, m, rad], or the prior standard deviation of one.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    /// East \[m\].
    pub x: f64,
    /// North \[m\].
    pub y: f64,
    /// Heading \[rad\].
    pub phi: f64,
}

/// Prior mean and standard deviation of a parameter, and its random-walk density (per sqrt(s)).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParamPrior {
    /// The prior mean.
    pub mean: f64,
    /// The prior standard deviation.
    pub std: f64,
    /// The random walk's density per sqrt(s) (0: a constant).
    #[serde(default)]
    pub walk: f64,
}

/// Lockout detection and recovery (see `estimator_replay::Lockout`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LockoutConfig {
    /// Whether lockouts are looked for.
    pub enabled: bool,
    /// How long \[s\] every measurement must have been gated before a lockout is declared.
    pub after: f64,
    /// How many gated measurements that takes at least.
    pub min_gated: usize,
    /// The factor a candidate's covariance is inflated by.
    pub inflation: f64,
}

/// Everything a run needs besides the log.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// Which filter: plain, with a gyro bias, or with a bias and a speed scale.
    pub filter: FilterKind,
    /// Chi-square gate probability for the landmark updates (2 degrees of freedom).
    pub gate_probability: f64,
    /// Period of the look-ahead rows of the estimates CSV \[s\].
    pub snapshot_period: f64,
    /// Longest single prediction step \[s\]; longer gaps between events are split.
    pub max_step: f64,
    /// Longest gap between two events \[s\]; a longer one is an error.
    pub max_gap: f64,
    /// The most rows the estimates CSV may have.
    pub max_rows: u64,
    /// The commands' noise densities.
    pub input_noise: InputNoise,
    /// The landmark measurements' standard deviations.
    pub measurement_std: MeasurementStd,
    /// The start pose; without it, the first truth pose (and no truth is an error).
    pub initial_pose: Option<Pose>,
    /// The start pose's prior standard deviations.
    pub pose_std: Pose,
    /// The gyro bias's prior \[rad/s\].
    pub bias: ParamPrior,
    /// The speed scale's prior (1: the odometry is right).
    pub scale: ParamPrior,
    /// Lockout detection and recovery.
    pub lockout: LockoutConfig,
}

impl Default for RunConfig {
    /// Defaults for MRCLAM, chosen for consistency rather than for the lowest error: with them the
    /// mean pose NEES against the Vicon truth is near its 3 degrees of freedom on Dataset 6 (the
    /// docs/real-data.md's table). The commands are loose (the robots slip and lag the command), the
    /// camera's range and bearing are good to about 0.15 m and 0.05 rad, the bias is within a
    /// few tens of mrad/s and the scale within 20 %.
    fn default() -> Self {
        RunConfig {
            filter: FilterKind::BiasScale,
            gate_probability: 0.999,
            snapshot_period: 0.1,
            max_step: 0.05,
            max_gap: 600.0,
            max_rows: 5_000_000,
            input_noise: InputNoise { v: 0.04, omega: 0.12 },
            measurement_std: MeasurementStd { range: 0.5, bearing: 0.15 },
            initial_pose: None,
            pose_std: Pose { x: 0.05, y: 0.05, phi: 0.05 },
            bias: ParamPrior { mean: 0.0, std: 0.02, walk: 0.0 },
            scale: ParamPrior { mean: 1.0, std: 0.2, walk: 0.0 },
            lockout: LockoutConfig { enabled: true, after: 5.0, min_gated: 5, inflation: 25.0 },
        }
    }
}

/// Why a configuration was rejected.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{}: cannot read: {source}", estimator_replay::error::shown(path))]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The system's error.
        source: std::io::Error,
    },
    /// The file is not valid TOML for a run, or a value is out of its range.
    #[error("{}: {}", estimator_replay::error::shown(path), estimator_replay::error::escaped(message))]
    Toml {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong, with the line and the key.
        message: String,
    },
    /// A setting the replay refuses.
    #[error("{0}")]
    Invalid(#[from] estimator_replay::ReplayError),
}

impl RunConfig {
    /// Reads a TOML file; keys it leaves out keep their defaults. Files over 1 MiB are refused.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = read_config(path)?;
        let c: Self = toml::from_str(&text)
            .map_err(|e| ConfigError::Toml { path: path.to_path_buf(), message: e.to_string() })?;
        c.settings(false).map_err(|e| ConfigError::Toml { path: path.to_path_buf(), message: e.to_string() })?;
        Ok(c)
    }

    /// The replay settings of this configuration; validated.
    pub fn settings(&self, progress: bool) -> Result<Settings, estimator_replay::ReplayError> {
        let s = Settings {
            // 1 is the whole distribution: no gate.
            gate_probability: (self.gate_probability != 1.0).then_some(self.gate_probability),
            snapshot_period: Some(self.snapshot_period),
            lockout: self.lockout.enabled.then_some(Lockout {
                after: self.lockout.after,
                min_gated: self.lockout.min_gated,
                inflation: self.lockout.inflation,
                ..Lockout::default()
            }),
            max_step: Some(self.max_step),
            max_gap: self.max_gap,
            max_rows: self.max_rows,
            progress,
            ..Settings::default()
        };
        s.validate()?;
        Ok(s)
    }
}

/// Reads a configuration file of at most 1 MiB.
pub fn read_config(path: &Path) -> Result<String, ConfigError> {
    use std::io::Read;
    let io = |source| ConfigError::Io { path: path.to_path_buf(), source };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut bytes = Vec::new();
    file.take((1 << 20) + 1).read_to_end(&mut bytes).map_err(io)?;
    let invalid = |message: &str| ConfigError::Toml { path: path.to_path_buf(), message: message.into() };
    if bytes.len() > 1 << 20 {
        return Err(invalid("larger than 1 MiB; not a configuration"));
    }
    String::from_utf8(bytes).map_err(|_| invalid("not valid UTF-8"))
}
