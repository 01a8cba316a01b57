//! Noise and initial values of a run, from defaults, a TOML file and command-line flags (in that
//! order of precedence, flags last). Unknown keys in the file are errors, not silently ignored.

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
    /// Every filter, in the README table's order.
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

/// A standard deviation pair for the speed and the yaw rate.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputStd {
    pub v: f64,
    pub omega: f64,
}

/// Standard deviations of range and bearing.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeasurementStd {
    pub range: f64,
    pub bearing: f64,
}

/// Prior standard deviation of the initial pose (its mean is the first ground-truth pose).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseStd {
    pub x: f64,
    pub y: f64,
    pub phi: f64,
}

/// Prior mean, standard deviation and random-walk drift (per second) of a parameter.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParamPrior {
    pub mean: f64,
    pub std: f64,
    #[serde(default)]
    pub drift: f64,
}

/// Everything a run needs besides the log.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    pub filter: FilterKind,
    /// Chi-square gate probability for the landmark updates (2 degrees of freedom).
    pub gate_probability: f64,
    /// Period of the predict-only rows of the estimates CSV [s].
    pub snapshot_period: f64,
    pub input_std: InputStd,
    pub measurement_std: MeasurementStd,
    pub pose_std: PoseStd,
    pub bias: ParamPrior,
    pub scale: ParamPrior,
}

impl Default for RunConfig {
    /// Defaults for MRCLAM: commanded velocities are loose (the robots slip and lag), the camera's
    /// range and bearing are good to about 0.2 m and 0.1 rad, the bias lies within a few tens of
    /// mrad/s and the scale within 20 %. Chosen on Dataset 6 as the noise levels at which no robot's
    /// filter diverges (tighter ones gate hundreds of measurements on robots 3 and 5).
    fn default() -> Self {
        RunConfig {
            filter: FilterKind::BiasScale,
            gate_probability: 0.999,
            snapshot_period: 0.1,
            input_std: InputStd { v: 0.1, omega: 0.3 },
            measurement_std: MeasurementStd { range: 0.2, bearing: 0.1 },
            pose_std: PoseStd { x: 0.05, y: 0.05, phi: 0.05 },
            bias: ParamPrior { mean: 0.0, std: 0.02, drift: 0.0 },
            scale: ParamPrior { mean: 1.0, std: 0.2, drift: 0.0 },
        }
    }
}

/// Why a configuration file was rejected.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{}: cannot read: {source}", path.display())]
    Io { path: std::path::PathBuf, source: std::io::Error },
    #[error("{}: {message}", path.display())]
    Toml { path: std::path::PathBuf, message: String },
}

impl RunConfig {
    /// Reads a TOML file; keys it leaves out keep their defaults.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text =
            std::fs::read_to_string(path).map_err(|source| ConfigError::Io { path: path.to_path_buf(), source })?;
        toml::from_str(&text).map_err(|e| ConfigError::Toml { path: path.to_path_buf(), message: e.to_string() })
    }
}
