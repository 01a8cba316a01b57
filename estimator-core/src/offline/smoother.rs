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
//!
//! Where the filter linearised far from the truth (a parameter's prior well off, early in the
//! run), the extended smoother keeps those Jacobians, and its early points and their sigmas are
//! wrong. [`smooth_iterated`] is the iterated extended smoother (Bell 1994; Särkkä, *Bayesian
//! Filtering and Smoothing*, the Gauss-Newton smoother): it re-linearises the whole recorded run
//! about the last pass's smoothed trajectory and smooths again, until the trajectory stops moving.
//! Its answer is the maximum a posteriori trajectory, with the Laplace covariance about it.
//!
//! A filter that held directions (consider components, held world axes: [`KalmanFilter::held`])
//! is smoothed holding them too: the backward gain is M C, M the projection that holds them at the
//! filtered mean, so that a held component's smoothed mean and sigma are the filter's, and the
//! iterated smoother's forward pass holds them in its gain. Its answer is then the fixed point of
//! the held passes, not the maximum a posteriori trajectory: the held directions keep what the
//! filter gave them.

use super::OfflineError;
use super::record::{Recorder, Recording};
use crate::filter::{InputOf, KalmanFilter};
use crate::model::NamedVector;
use nalgebra::{SMatrix, SVector};

/// One smoothed point.
#[derive(Debug, Clone, PartialEq)]
pub struct Smoothed<const M: usize, const N: usize> {
    /// Time \[s\].
    pub time: f64,
    /// The smoothed mean in the filter's own coordinates (theta for a `#[positive]` or
    /// `#[bounded]` parameter), as [`KalmanFilter::mean`].
    pub mean: SVector<f64, M>,
    /// The smoothed covariance on the tangent space, in those coordinates.
    pub covariance: SMatrix<f64, N, N>,
    /// The smoothed mean in every component's own units (k, not theta), as
    /// [`KalmanFilter::estimate`].
    pub estimate: SVector<f64, M>,
    /// The standard deviations in every degree of freedom's own units, as
    /// [`KalmanFilter::std`]: a transformed parameter's mapped from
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
        let holding = recording.holding(&filtered.mean);
        let (c, covariance) = backward(
            &filtered.covariance,
            &t.covariance,
            &t.jacobian,
            &next.covariance,
            holding.as_ref(),
            points[k + 1].time,
        )?;
        let step = recording.chart.boxminus(&next.mean, &t.mean);
        let mean = recording.chart.boxplus(&filtered.mean, &(c * step));
        out.push(Smoothed::new(recording, filtered.time, mean, covariance));
    }
    out.reverse();
    Ok(out)
}

/// One step of the RTS recursion backwards: the gain C = P_k|k J' P_k+1|k^-1 (solved, not
/// inverted) and the smoothed covariance P_k|k + A, A = C (P_k+1|n - P_k+1|k) C'. `time` names
/// the predicted covariance when it has no Cholesky factor.
///
/// Where the filter held directions (a Schmidt filter, [`KalmanFilter::held`]), `holding` is the
/// projection M that holds them and the smoother holds them too: the gain is M C, and with
/// Q = I - M the covariance is P_k|k + A - Q A Q. The held block keeps the filter's, the rest is
/// the extended smoother's; it is the unheld smoother's covariance plus -Q A Q, positive
/// semi-definite, so never surer than a smoother that may move the held directions.
fn backward<const N: usize>(
    filtered: &SMatrix<f64, N, N>,
    predicted: &SMatrix<f64, N, N>,
    jacobian: &SMatrix<f64, N, N>,
    smoothed_next: &SMatrix<f64, N, N>,
    holding: Option<&SMatrix<f64, N, N>>,
    time: f64,
) -> Result<(SMatrix<f64, N, N>, SMatrix<f64, N, N>), OfflineError> {
    let chol = predicted.cholesky().ok_or(OfflineError::SingularCovariance { time })?;
    let c = chol.solve(&(jacobian * filtered)).transpose();
    let a = c * (smoothed_next - predicted) * c.transpose();
    let (c, p) = match holding {
        None => (c, filtered + a),
        Some(m) => {
            let q = SMatrix::<f64, N, N>::identity() - m;
            (m * c, filtered + a - q * a * q)
        }
    };
    Ok((c, (p + p.transpose()) * 0.5))
}

/// When the iterated smoother stops: after `max_passes`, or at the first pass that moved no
/// smoothed component by more than `tolerance` of its smoothed sigma.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Iterations {
    /// The most passes over the run.
    pub max_passes: usize,
    /// The largest move left, in sigmas, at which the trajectory counts as converged.
    pub tolerance: f64,
}

impl Default for Iterations {
    /// 50 passes, 1e-6 sigma: a smooth problem converges in a handful.
    fn default() -> Self {
        Self { max_passes: 50, tolerance: 1e-6 }
    }
}

/// The iterated smoother's answer.
#[derive(Debug, Clone, PartialEq)]
pub struct IteratedSmoothing<const M: usize, const N: usize> {
    /// One smoothed point per recorded point.
    pub points: Vec<Smoothed<M, N>>,
    /// The passes it took, the extended smoother that starts it not counted.
    pub passes: usize,
    /// The last pass's largest move, in sigmas (at most the tolerance).
    pub step: f64,
}

/// The shortest share of the Gauss-Newton step the iterated smoother takes: ten halvings.
const SMALLEST_STEP: f64 = 1.0 / 1024.0;

/// The share of the Gauss-Newton step the next pass takes, after one whose largest move was
/// `step` and one before it whose move was `last`: halved where the move grew, doubled back up to
/// the full step where it shrank, kept on a tie; `None` below [`SMALLEST_STEP`].
fn next_share(alpha: f64, step: f64, last: f64) -> Option<f64> {
    if step > last {
        let half = 0.5 * alpha;
        (half >= SMALLEST_STEP).then_some(half)
    } else if step < last {
        Some((2.0 * alpha).min(1.0))
    } else {
        Some(alpha)
    }
}

/// One forward and backward pass about `nominal`: the smoothed corrections to it and their
/// covariances, on the tangent space at each nominal point.
type Pass<const N: usize> = Vec<(SVector<f64, N>, SMatrix<f64, N, N>)>;

/// The iterated extended RTS smoother over what `recorder` ran: every fused measurement and every
/// predict re-linearised about the last pass's smoothed trajectory, starting from the extended
/// smoother's ([`smooth`]), until a pass moves no component by more than
/// [`Iterations::tolerance`] of its sigma. A gated-out measurement stays out. Gauss-Newton with
/// step control, so that a badly curved problem does not diverge: a pass whose largest move grew
/// halves the step taken, one whose move shrank doubles it again, up to the full step (a step left
/// halved for good would converge only linearly, and not at all in the passes allowed).
///
/// Fails with [`OfflineError::SmootherNotConverged`] when it has not converged after
/// [`Iterations::max_passes`] (or the step fell below 1 / 1024 of Gauss-Newton's), [`OfflineError::Relinearisation`]
/// when the model cannot be evaluated at a point of the trajectory, and as [`smooth`] does.
pub fn smooth_iterated<K, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>(
    recorder: &Recorder<K, NX, NU, NP, M, N>,
    iterations: Iterations,
) -> Result<IteratedSmoothing<M, N>, OfflineError>
where
    K: KalmanFilter<NX, NU, NP, M, N>,
{
    let recording = recorder.recording();
    let mut nominal: Vec<SVector<f64, M>> = smooth(recording)?.iter().map(|s| s.mean).collect();
    if nominal.is_empty() {
        return Ok(IteratedSmoothing { points: Vec::new(), passes: 0, step: 0.0 });
    }
    let mut alpha = 1.0;
    let mut last_step = f64::INFINITY;
    for passes in 1..=iterations.max_passes {
        let pass = one_pass(recorder, &nominal)?;
        let step = pass
            .iter()
            .flat_map(|(d, p)| (0..N).map(move |i| (d[i], p[(i, i)])))
            .map(|(d, v)| if v > 0.0 { d.abs() / v.sqrt() } else { 0.0 })
            .fold(0.0, f64::max);
        if !step.is_finite() {
            return Err(OfflineError::SmootherNotConverged { passes, step });
        }
        if step <= iterations.tolerance {
            let points = pass
                .iter()
                .zip(&nominal)
                .zip(&recording.points)
                .map(|(((d, p), x), point)| Smoothed::new(recording, point.time, recording.chart.boxplus(x, d), *p))
                .collect();
            return Ok(IteratedSmoothing { points, passes, step });
        }
        let Some(share) = next_share(alpha, step, last_step) else {
            return Err(OfflineError::SmootherNotConverged { passes, step });
        };
        (alpha, last_step) = (share, step);
        for (x, (d, _)) in nominal.iter_mut().zip(&pass) {
            *x = recording.chart.boxplus(x, &(d * alpha));
        }
    }
    Err(OfflineError::SmootherNotConverged { passes: iterations.max_passes, step: last_step })
}

/// The Kalman filter and RTS smoother of the run linearised about `nominal`, on the errors
/// d_k = X_k (-) nominal_k: the predict d' = (f(nominal_k) (-) nominal_k+1) + J d with J and Q at
/// nominal_k, each fused output's residual z (-) h(nominal_k) - H d with H at nominal_k.
fn one_pass<K, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>(
    recorder: &Recorder<K, NX, NU, NP, M, N>,
    nominal: &[SVector<f64, M>],
) -> Result<Pass<N>, OfflineError>
where
    K: KalmanFilter<NX, NU, NP, M, N>,
{
    let recording = recorder.recording();
    let chart = &recording.chart;
    let time = |k: usize| recording.points[k].time;
    let failed = |k: usize| move |source| OfflineError::Relinearisation { time: time(k), source };
    let zero = recorder.zeroed_start().map_err(failed(0))?;
    let at = |k: usize| Recorder::moved(&zero, &nominal[k]).map_err(failed(k));
    let n = nominal.len();
    let mut d = chart.boxminus(recorder.start.mean(), &nominal[0]);
    let mut p = *recorder.start.covariance();
    let mut filtered = Vec::with_capacity(n);
    let mut predicted = Vec::with_capacity(n - 1);
    let mut holdings = Vec::with_capacity(n);
    let mut fused = recorder.fused.iter().peekable();
    for k in 0..n {
        let here = at(k)?;
        // The projection at nominal_k, for this point's updates and its backward gain.
        holdings.push(recording.holding(&nominal[k]));
        let holding = &holdings[k];
        while let Some(m) = fused.next_if(|m| m.point == k) {
            for row in (m.linearise)(&here, &m.z, &m.data).map_err(failed(k))? {
                let ph = p * row.h;
                let s = row.h.dot(&ph) + row.variance;
                // A held direction is held here as in the filter; Joseph's form is exact for
                // any gain.
                let gain = match holding {
                    Some(m) => m * (ph / s),
                    None => ph / s,
                };
                d += gain * (row.residual - row.h.dot(&d));
                // Joseph form: (I - K h') P (I - K h')' + K r K'.
                let a = SMatrix::<f64, N, N>::identity() - gain * row.h.transpose();
                p = a * p * a.transpose() + gain * gain.transpose() * row.variance;
            }
        }
        filtered.push((d, p));
        if k + 1 < n {
            let (u, dt) = recorder.inputs[k];
            let u = InputOf::<K, NX, NU, NP, M, N>::from_vector(&u);
            let j = here.transition_jacobian(&u, dt);
            let ahead = here.predicted(&u, dt).map_err(failed(k))?;
            d = chart.boxminus(ahead.mean(), &nominal[k + 1]) + j * d;
            let next = j * p * j.transpose() + ahead.covariance();
            p = (next + next.transpose()) * 0.5;
            predicted.push((d, p, j));
        }
    }
    let mut out = vec![filtered[n - 1]];
    for (k, (dp, pp, j)) in predicted.iter().enumerate().rev() {
        let (df, pf) = &filtered[k];
        let (ds, ps) = &out[out.len() - 1];
        let (c, covariance) = backward(pf, pp, j, ps, holdings[k].as_ref(), time(k + 1))?;
        out.push((df + c * (ds - dp), covariance));
    }
    out.reverse();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The step control's rule, case by case.
    #[test]
    fn the_step_halves_on_a_growing_move_and_doubles_back_on_a_shrinking_one() {
        assert_eq!(next_share(1.0, 2.0, 1.0), Some(0.5));
        assert_eq!(next_share(0.25, 1.0, 2.0), Some(0.5));
        assert_eq!(next_share(0.75, 1.0, 2.0), Some(1.0), "never beyond the full step");
        assert_eq!(next_share(0.5, 1.0, 1.0), Some(0.5), "a tie keeps the step");
        assert_eq!(next_share(1.0, 3.0, f64::INFINITY), Some(1.0), "the first pass takes the full step");
        assert_eq!(next_share(1.0 / 512.0, 2.0, 1.0), Some(1.0 / 1024.0), "ten halvings are taken");
        assert_eq!(next_share(1.0 / 1024.0, 2.0, 1.0), None, "an eleventh is not");
    }

    /// A held component (the third) is not moved and keeps the filter's variance; the covariance
    /// is the unheld one's plus a positive semi-definite term, so positive definite itself.
    #[test]
    fn a_held_component_keeps_the_filtered_moments_and_the_rest_is_not_surer() {
        let filtered = SMatrix::<f64, 3, 3>::new(2.0, 0.6, 0.5, 0.6, 1.0, 0.3, 0.5, 0.3, 0.8);
        let jacobian = SMatrix::<f64, 3, 3>::new(1.0, 0.1, 0.2, 0.0, 1.0, 0.1, 0.0, 0.0, 1.0);
        let predicted = jacobian * filtered * jacobian.transpose() + SMatrix::<f64, 3, 3>::identity() * 0.1;
        let smoothed_next = predicted * 0.4;
        let m = SMatrix::<f64, 3, 3>::from_diagonal(&SVector::from([1.0, 1.0, 0.0]));
        let (c, free) = backward(&filtered, &predicted, &jacobian, &smoothed_next, None, 1.0).expect("definite");
        let (held_c, held) =
            backward(&filtered, &predicted, &jacobian, &smoothed_next, Some(&m), 1.0).expect("definite");
        assert_eq!(held_c.row(2).abs().max(), 0.0);
        assert_eq!(held_c.rows(0, 2), c.rows(0, 2));
        assert!((held[(2, 2)] - filtered[(2, 2)]).abs() < 1e-15);
        assert!((held.fixed_view::<2, 2>(0, 0) - free.fixed_view::<2, 2>(0, 0)).abs().max() < 1e-15);
        assert!(held[(2, 2)] > free[(2, 2)] + 1e-3, "the unheld smoother is surer along it");
        assert!((held - free).symmetric_eigenvalues().min() > -1e-15);
        assert!(held.symmetric_eigenvalues().min() > 0.0);
    }
}
