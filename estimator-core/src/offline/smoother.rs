//! The fixed-interval Rauch-Tung-Striebel smoother: every point of a recorded run estimated from
//! the whole run, past and future. It reuses the filter's own predictions and Jacobians:
//!
//! C_k = P_k|k J_k' P_k+1|k^-1,
//! x_k|n = x_k|k + C_k (x_k+1|n - x_k+1|k),
//! P_k|n = P_k|k + C_k (P_k+1|n - P_k+1|k) C_k',
//!
//! with the differences and the correction taken through the filter's chart (x (+) C (y (-) x):
//! angles wrapped, rotations turned on the tangent space, as kalmanif's smoother does on a Lie group). For a linear model it is the exact smoother; for a nonlinear
//! one, the extended RTS smoother, linearised where the filter linearised.

use super::OfflineError;
use super::record::Recording;
use nalgebra::{SMatrix, SVector};

/// One smoothed point.
#[derive(Debug, Clone, PartialEq)]
pub struct Smoothed<const M: usize, const N: usize> {
    /// Time [s].
    pub time: f64,
    /// The smoothed mean in the filter's own coordinates (theta for a `#[positive]` or
    /// `#[bounded]` parameter), as [`KalmanFilter::mean`](crate::KalmanFilter::mean).
    pub mean: SVector<f64, M>,
    /// The smoothed covariance on the tangent space, in those coordinates.
    pub covariance: SMatrix<f64, N, N>,
    /// The smoothed mean in every component's own units (k, not theta), as
    /// [`KalmanFilter::estimate`](crate::KalmanFilter::estimate).
    pub estimate: SVector<f64, M>,
    /// The standard deviations in every degree of freedom's own units, as
    /// [`KalmanFilter::std`](crate::KalmanFilter::std): a transformed parameter's mapped from
    /// theta's ([`Transform::std_to_external`](crate::Transform::std_to_external)).
    pub sigma: SVector<f64, N>,
}

impl<const M: usize, const N: usize> Smoothed<M, N> {
    /// The standard deviations in their own units ([`sigma`](Self::sigma)).
    pub fn std(&self) -> SVector<f64, N> {
        self.sigma
    }

    fn new(recording: &Recording<M, N>, time: f64, mean: SVector<f64, M>, covariance: SMatrix<f64, N, N>) -> Self {
        let transform = |i: usize| recording.transforms[i];
        let estimate = SVector::from_fn(|i, _| transform(i).to_external(mean[i]));
        let sigma = SVector::from_fn(|t, _| {
            let sd = covariance[(t, t)].max(0.0).sqrt();
            match recording.chart.plain_index(t) {
                Some(i) => transform(i).std_to_external(mean[i], sd),
                None => sd,
            }
        });
        Smoothed { time, mean, covariance, estimate, sigma }
    }
}

/// Smooths a recording: one [`Smoothed`] per recorded point. Fails with
/// [`OfflineError::SingularCovariance`] at the first predicted covariance that has no
/// Cholesky factor (a predict that lost definiteness), naming the step's time.
pub fn smooth<const M: usize, const N: usize>(
    recording: &Recording<M, N>,
) -> Result<Vec<Smoothed<M, N>>, OfflineError> {
    let points = &recording.points;
    let Some(last) = points.last() else {
        return Ok(Vec::new());
    };
    let mut out = vec![Smoothed::new(recording, last.time, last.mean, last.covariance)];
    for (k, t) in recording.transitions.iter().enumerate().rev() {
        let filtered = &points[k];
        let next = &out[out.len() - 1];
        let chol = t.covariance.cholesky().ok_or(OfflineError::SingularCovariance { time: points[k + 1].time })?;
        // C' = P_k+1|k^-1 J P_k|k, solved rather than inverted.
        let c = chol.solve(&(t.jacobian * filtered.covariance)).transpose();
        let step = recording.chart.boxminus(&next.mean, &t.mean);
        let mean = recording.chart.boxplus(&filtered.mean, &(c * step));
        let p = filtered.covariance + c * (next.covariance - t.covariance) * c.transpose();
        let covariance = (p + p.transpose()) * 0.5;
        out.push(Smoothed::new(recording, filtered.time, mean, covariance));
    }
    out.reverse();
    Ok(out)
}
