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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2, Vector3};

    const NAMES: [&str; 3] = ["a", "b", "c"];

    /// The first non-finite component is the one named, with its value.
    #[test]
    fn a_non_finite_value_is_named_with_its_component() {
        let err = |name, value| EstimatorError::NonFiniteInput { name, value };
        assert_eq!(check_finite(&Vector3::new(1.0, -1e308, 0.0), &NAMES, err), Ok(()));
        let v = Vector3::new(1.0, f64::INFINITY, f64::NAN);
        assert_eq!(
            check_finite(&v, &NAMES, err),
            Err(EstimatorError::NonFiniteInput { name: "b", value: f64::INFINITY })
        );
    }

    /// A sigma is finite, not negative and has a finite square; zero (of either sign) is one.
    #[test]
    fn a_standard_deviation_is_checked_for_sign_size_and_finiteness() {
        assert_eq!(std_problem(f64::NAN), Some("not finite"));
        assert_eq!(std_problem(f64::NEG_INFINITY), Some("not finite"));
        assert_eq!(std_problem(-1e-300), Some("a standard deviation must not be negative"));
        assert_eq!(std_problem(1.5e154), Some("so large that its square overflows"));
        for fine in [0.0, -0.0, 1e-300, 1.3e154] {
            assert_eq!(std_problem(fine), None, "{fine}");
        }
        let err = |name, reason| EstimatorError::InvalidInit { field: "std", name, reason };
        assert_eq!(check_std(&Vector3::new(1.0, 0.0, 2.0), &NAMES, err), Ok(()));
        assert_eq!(
            check_std(&Vector3::new(1.0, 0.0, -2.0), &NAMES, err),
            Err(EstimatorError::InvalidInit {
                field: "std",
                name: "c",
                reason: "a standard deviation must not be negative"
            })
        );
    }

    /// dt must be finite and not negative (zero is a step: a measurement at the same time), the
    /// inputs finite.
    #[test]
    fn a_step_is_checked_for_its_time_step_and_its_inputs() {
        let (u, names) = (Vector2::new(0.5, -2.0), ["v", "w"]);
        assert_eq!(check_step(0.0, &u, &names), Ok(()));
        assert!(
            matches!(check_step(f64::NAN, &u, &names), Err(EstimatorError::NonFiniteTimeStep { dt }) if dt.is_nan())
        );
        assert_eq!(check_step(f64::INFINITY, &u, &names), Err(EstimatorError::NonFiniteTimeStep { dt: f64::INFINITY }));
        assert_eq!(check_step(-1e-9, &u, &names), Err(EstimatorError::NegativeTimeStep { dt: -1e-9 }));
        let bad = Vector2::new(0.5, f64::NAN);
        assert!(
            matches!(check_step(0.1, &bad, &names), Err(EstimatorError::NonFiniteInput { name: "w", value }) if value.is_nan())
        );
    }

    fn invalid(name: &'static str, reason: &'static str) -> Result<Matrix2<f64>, EstimatorError> {
        Err(EstimatorError::InvalidInit { field: "covariance", name, reason })
    }

    /// Each refusal names the component: nalgebra stores by columns, so entry (1, 0) is the
    /// second element, and its row is `b`.
    #[test]
    fn a_covariance_s_refusals_name_the_component() {
        let names = ["a", "b"];
        let nan_below = Matrix2::new(1.0, 0.0, f64::NAN, 1.0);
        assert_eq!(checked_covariance(&nan_below, &names, "f"), invalid("b", "not finite"));
        // Asymmetric by 1e-6 on entries of 1e6: beyond the rounding, whose tolerance is 1e-12 of
        // the largest entry.
        let lopsided = Matrix2::new(1e6, 0.0, 1.0, 1e6);
        assert_eq!(checked_covariance(&lopsided, &names, "f"), invalid("b", "not symmetric"));
        assert_eq!(
            checked_covariance(&Matrix2::new(1.0, 0.0, 0.0, -1.0), &names, "f"),
            invalid("b", "a variance must not be negative")
        );
        // Indefinite with positive variances: eigenvalues 3 and -1, the tolerance N eps 3.
        match checked_covariance(&Matrix2::new(1.0, 2.0, 2.0, 1.0), &names, "f") {
            Err(EstimatorError::NotPositiveSemiDefinite { filter: "f", smallest, tolerance }) => {
                assert!((smallest + 1.0).abs() < 1e-14, "{smallest}");
                assert!((tolerance - 2.0 * f64::EPSILON * 3.0).abs() < 1e-28, "{tolerance}");
            }
            other => panic!("{other:?}"),
        }
    }

    /// What passes is stored as given where it is semi-definite (a zero variance stays zero, a
    /// zero matrix stays zero, an asymmetry within rounding is averaged out), repaired only where
    /// rounding put an eigenvalue below zero.
    #[test]
    fn a_covariance_that_passes_is_kept_or_repaired_only_within_rounding() {
        let names = ["a", "b"];
        for exact in [Matrix2::new(4.0, 0.0, 0.0, 0.0), Matrix2::zeros(), Matrix2::new(1e6, 0.5, 0.5, 2.0)] {
            assert_eq!(checked_covariance(&exact, &names, "f"), Ok(exact));
        }
        let within = Matrix2::new(1e6, 0.5, 0.5 + 1e-7, 2.0);
        let kept = checked_covariance(&within, &names, "f").expect("within rounding");
        assert_eq!(kept[(0, 1)], kept[(1, 0)]);
        assert!((kept[(0, 1)] - 0.5).abs() < 1e-7);
        // A variance of -1e-17 beside 1: within 2 eps of zero, raised to 1e-14 of the largest.
        let repaired = checked_covariance(&Matrix2::new(1.0, 0.0, 0.0, -1e-17), &names, "f").expect("repaired");
        assert!((repaired[(1, 1)] - 1e-14).abs() < 1e-20 && repaired[(0, 0)] == 1.0, "{repaired}");
    }

    /// D P D with D = diag(sqrt(factor)); a factor is checked as a sigma is.
    #[test]
    fn inflation_scales_rows_and_columns_by_the_factors_square_roots() {
        let p = Matrix2::new(4.0, 1.0, 1.0, 9.0);
        assert_eq!(inflated(&p, &Vector2::new(4.0, 1.0), &["a", "b"]), Ok(Matrix2::new(16.0, 2.0, 2.0, 9.0)));
        assert_eq!(
            inflated(&p, &Vector2::new(4.0, -1.0), &["a", "b"]),
            Err(EstimatorError::InvalidInit {
                field: "inflation factor",
                name: "b",
                reason: "a standard deviation must not be negative"
            })
        );
    }
}
