//! The UW single-pendulum recording: encoder angle at 1 kHz. The friction filter of
//! `models::pendulum` estimates the viscous friction k1 with the authors' other parameters as known
//! constants, for comparison with the authors' identified k1 = 2.2394e-4 N m s/rad.

use crate::log::{LogError, read_text};
use estimator_core::EstimatorError;
use estimator_core::{InputNoise, ProcessNoise};
use models::pendulum::*;
use std::path::Path;

/// The authors' identified viscous friction [N m s / rad].
pub const AUTHORS_K1: f64 = 2.239_401_254_935_462e-4;

/// Reads `time_s,segment,theta_rad[,...]` rows (a header line first).
pub fn read_encoder(path: &Path) -> Result<Vec<(f64, f64)>, LogError> {
    let text = read_text(path)?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let parse = |col: usize, name: &str| -> Result<f64, LogError> {
            let field = fields.get(col).copied().unwrap_or("");
            field.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| LogError::Parse {
                path: path.to_path_buf(),
                line: i + 1,
                message: format!("column `{name}`: `{field}` is not a finite number"),
            })
        };
        rows.push((parse(0, "time_s")?, parse(2, "theta_rad")?));
    }
    if rows.len() < 2 {
        return Err(LogError::Invalid(format!("{}: fewer than two samples", path.display())));
    }
    Ok(rows)
}

/// Noise and priors of the pendulum run.
#[derive(Debug, Clone, Copy)]
pub struct PendulumConfig {
    /// Encoder noise [rad] (quantisation and jitter).
    pub encoder_std: f64,
    /// Random-walk rate of the rate state [rad/s per s]: absorbs what the viscous model misses.
    pub omega_drift: f64,
    /// Prior mean and sigma of k1 [N m s / rad].
    pub k1_mean: f64,
    pub k1_std: f64,
}

impl Default for PendulumConfig {
    fn default() -> Self {
        PendulumConfig { encoder_std: 1e-3, omega_drift: 2.0, k1_mean: 0.0, k1_std: 1e-3 }
    }
}

/// The friction estimate over time.
#[derive(Debug, Clone, Default)]
pub struct PendulumResult {
    pub times: Vec<f64>,
    pub k1: Vec<f64>,
    pub sigma: Vec<f64>,
    /// RMS of the encoder innovations [rad].
    pub innovation_rms: f64,
}

/// Runs the friction filter over the encoder samples (no samples: an empty result).
pub fn run_pendulum(samples: &[(f64, f64)], c: &PendulumConfig) -> Result<PendulumResult, EstimatorError> {
    let Some(&(t0, theta0)) = samples.first() else { return Ok(PendulumResult::default()) };
    // The initial rate from the first 10 ms; one sample alone says nothing about it.
    let ahead = samples.len().min(11) - 1;
    let omega0 = if ahead > 0 { (samples[ahead].1 - theta0) / (samples[ahead].0 - t0) } else { 0.0 };
    let omega0 = if omega0.is_finite() { omega0 } else { 0.0 };
    let mut ekf = FrictionEkf::new(FrictionEkfInit {
        mean: FrictionEkfAugmented { theta: theta0, omega: omega0, k1: c.k1_mean },
        std: FrictionEkfAugmented { theta: c.encoder_std, omega: 0.5, k1: c.k1_std },
        process_noise: ProcessNoise::Density(FrictionEkfAugmented { omega: c.omega_drift, ..Default::default() }),
        input_noise: InputNoise::Density(PendulumInput {}),
        params: PendulumParams::default(),
        noise: PendulumNoise { encoder: Encoder { angle: c.encoder_std } },
    })?;
    let mut result = PendulumResult::default();
    let (mut now, mut sq) = (t0, 0.0);
    for (i, &(t, theta)) in samples.iter().enumerate() {
        ekf.predict(&PendulumInput {}, t - now)?;
        now = t;
        let innovation = ekf.update(&Encoder { angle: theta }, &EncoderData {})?;
        sq += innovation.residual[0].powi(2);
        if i % 50 == 0 || i + 1 == samples.len() {
            result.times.push(t);
            result.k1.push(ekf.param().k1);
            result.sigma.push(ekf.std().k1);
        }
    }
    result.innovation_rms = (sq / samples.len() as f64).sqrt();
    Ok(result)
}
