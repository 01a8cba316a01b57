//! Checks of what a caller gives a filter: finite values, standard deviations, time steps, a
//! covariance. Each error names the field and the component, and nothing is changed by a call
//! that fails one.

use crate::covariance::{positive_definite, symmetric_eigen, symmetrise};
use crate::error::EstimatorError;
use nalgebra::{SMatrix, SVector};

pub(crate) fn check_finite<const K: usize>(
    v: &SVector<f64, K>,
    names: &[&'static str; K],
    err: impl Fn(&'static str, f64) -> EstimatorError,
) -> Result<(), EstimatorError> {
    match v.iter().position(|a| !a.is_finite()) {
        Some(i) => Err(err(names[i], v[i])),
        None => Ok(()),
    }
}

pub(crate) fn check_std<const K: usize>(
    v: &SVector<f64, K>,
    names: &[&'static str; K],
    err: impl Fn(&'static str, &'static str) -> EstimatorError,
) -> Result<(), EstimatorError> {
    match v.iter().enumerate().find_map(|(i, &s)| std_problem(s).map(|reason| (i, reason))) {
        Some((i, reason)) => Err(err(names[i], reason)),
        None => Ok(()),
    }
}

/// What is wrong with a standard deviation, if anything.
pub(crate) fn std_problem(s: f64) -> Option<&'static str> {
    if !s.is_finite() {
        Some("not finite")
    } else if s < 0.0 {
        Some("a standard deviation must not be negative")
    } else if !(s * s).is_finite() {
        Some("so large that its square overflows")
    } else {
        None
    }
}

/// Why a filter refuses an estimated parameter with a zero prior sigma and no random walk.
pub(crate) const FROZEN_PARAMETER: &str = "an estimated parameter with a zero prior standard deviation and no random \
     walk can never move (the other components absorb its error): give it a prior sigma, or leave it out of the \
     filter's estimates and make it a known parameter";

/// Why [`Ekf::new`] refuses a transformed parameter's prior whose sigma, held in the filter's
/// coordinate, is beyond f64.
pub(crate) const INTERNAL_STD_OVERFLOWS: &str = "its standard deviation in the filter's coordinate (the logit of a #[bounded] \
    parameter: sigma (1 / (k - lo) + 1 / (hi - k))), or that squared, overflows f64: the prior is far wider than the \
    mean's distance to its bound";

/// Checks a step's dt (finite, not negative) and inputs (finite), naming what is wrong.
pub(crate) fn check_step<const NU: usize>(
    dt: f64,
    u: &SVector<f64, NU>,
    names: &[&'static str; NU],
) -> Result<(), EstimatorError> {
    if !dt.is_finite() {
        return Err(EstimatorError::NonFiniteTimeStep { dt });
    }
    if dt < 0.0 {
        return Err(EstimatorError::NegativeTimeStep { dt });
    }
    check_finite(u, names, |name, value| EstimatorError::NonFiniteInput { name, value })
}

/// P after `Ekf::set_covariance`'s checks: finite, symmetric, and positive semi-definite to the
/// rounding of its eigendecomposition, tolerance = N eps max |eigenvalue|. A variance below
/// -tolerance is refused naming its component, a smallest eigenvalue below it naming the filter
/// ([`EstimatorError::NotPositiveSemiDefinite`]). Stored symmetrised; one whose negative
/// eigenvalues are within the rounding is stored repaired as a step's P is
/// ([`positive_definite`]: every eigenvalue raised to 1e-14 of the largest), so that the
/// filter never holds an indefinite P.
pub(crate) fn checked_covariance<const N: usize>(
    p: &SMatrix<f64, N, N>,
    names: &[&'static str; N],
    filter: &'static str,
) -> Result<SMatrix<f64, N, N>, EstimatorError> {
    let invalid = |name, reason| EstimatorError::InvalidInit { field: "covariance", name, reason };
    if let Some(k) = p.iter().position(|a| !a.is_finite()) {
        return Err(invalid(names[k % N], "not finite"));
    }
    if let Some(k) = (p - p.transpose()).iter().position(|d| d.abs() > 1e-12 * p.abs().max().max(1.0)) {
        return Err(invalid(names[k % N], "not symmetric"));
    }
    let p = symmetrise(p);
    let eigenvalues = symmetric_eigen(&p).0;
    let tolerance = psd_tolerance(&eigenvalues);
    if let Some(i) = p.diagonal().iter().position(|&v| v < -tolerance) {
        return Err(invalid(names[i], "a variance must not be negative"));
    }
    let smallest = eigenvalues.min();
    if smallest < -tolerance {
        return Err(EstimatorError::NotPositiveSemiDefinite { filter, smallest, tolerance });
    }
    Ok(if smallest < 0.0 { positive_definite(&p) } else { p })
}

/// How far below zero rounding can put the eigenvalues, as the Jacobi sweeps compute them, of a
/// positive semi-definite matrix: N eps times the largest magnitude.
fn psd_tolerance<const N: usize>(eigenvalues: &SVector<f64, N>) -> f64 {
    N as f64 * f64::EPSILON * eigenvalues.amax()
}

/// D P D with D = diag(sqrt(factor)), after checking every factor as a standard deviation.
pub(crate) fn inflated<const N: usize>(
    p: &SMatrix<f64, N, N>,
    factor: &SVector<f64, N>,
    names: &[&'static str; N],
) -> Result<SMatrix<f64, N, N>, EstimatorError> {
    check_std(factor, names, |name, reason| EstimatorError::InvalidInit { field: "inflation factor", name, reason })?;
    let d = factor.map(crate::math::sqrt);
    Ok(symmetrise(&SMatrix::<f64, N, N>::from_fn(|i, j| d[i] * p[(i, j)] * d[j])))
}
