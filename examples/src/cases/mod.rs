//! More models of the lecture, declared here exactly as a user would in their own crate, each with a
//! simulated run in which its parameter converges.

pub mod lidar_misalignment;
pub mod pendulum_friction;
pub mod unknown_speed;

/// The track of one estimated parameter over a run.
#[derive(Debug, Clone, Default)]
pub struct ParamTrack {
    /// Times \[s\].
    pub times: Vec<f64>,
    /// The estimate at each.
    pub estimates: Vec<f64>,
    /// Its sigma at each.
    pub sigmas: Vec<f64>,
    /// The truth at each.
    pub truths: Vec<f64>,
}

impl ParamTrack {
    /// Appends one sample.
    pub fn push(&mut self, t: f64, estimate: f64, sigma: f64, truth: f64) {
        self.times.push(t);
        self.estimates.push(estimate);
        self.sigmas.push(sigma);
        self.truths.push(truth);
    }

    /// RMS error over the samples at or after time `from`.
    pub fn rmse_after(&self, from: f64) -> f64 {
        let errors: Vec<f64> = self
            .times
            .iter()
            .zip(self.estimates.iter().zip(&self.truths))
            .filter(|(t, _)| **t >= from)
            .map(|(_, (e, t))| (e - t).powi(2))
            .collect();
        (errors.iter().sum::<f64>() / errors.len().max(1) as f64).sqrt()
    }

    /// The last sample: (estimate, sigma, truth).
    pub fn last(&self) -> (f64, f64, f64) {
        let n = self.times.len().saturating_sub(1);
        match (self.estimates.get(n), self.sigmas.get(n), self.truths.get(n)) {
            (Some(&e), Some(&s), Some(&t)) => (e, s, t),
            _ => (f64::NAN, f64::NAN, f64::NAN),
        }
    }
}
