//! Looking at a whole run at once, after the fact: what the online filter cannot do.
//!
//! - [`record`]: a [`Recorder`](record::Recorder) runs a filter and keeps, for every step, what
//!   the offline tools need (filtered and predicted moments, the transition Jacobian, the
//!   information each update brought, the normalised innovations).
//! - [`smoother`]: the fixed-interval Rauch-Tung-Striebel smoother over a recording, and its
//!   iterated form, re-linearised about its own trajectory.
//! - [`observability`]: the observability Gramian of the augmented state over a time window, its
//!   rank and conditioning, and which named components the data did not pin down.
//! - [`diagnostics`]: model-mismatch tests on the innovations (whiteness, NIS over a sliding
//!   window).
//! - [`identifiability`]: the structural (local) identifiability of a declared filter, at random
//!   points, with the unseen combinations named.
//! - [`batch`]: maximum-likelihood (prediction-error) estimation of constant parameters and noise
//!   densities over a whole log, with exact gradients.

pub mod batch;
pub mod diagnostics;
pub mod identifiability;
pub mod observability;
pub mod record;
pub mod smoother;

use crate::error::EstimatorError;

/// Why an offline computation failed.
#[allow(missing_docs)]
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OfflineError {
    /// A predicted covariance the smoother must invert has no Cholesky factor.
    #[error("the predicted covariance at t = {time} s is not positive definite")]
    SingularCovariance { time: f64 },
    /// The iterated smoother did not converge: `step` is the last pass's largest move, in sigmas.
    #[error("the iterated smoother did not converge: after {passes} passes it still moves {step:.3e} sigma")]
    SmootherNotConverged { passes: usize, step: f64 },
    /// The iterated smoother could not evaluate the model at a point of its trajectory.
    #[error("the iterated smoother could not re-linearise at t = {time} s: {source}")]
    Relinearisation { time: f64, source: EstimatorError },
    /// A trajectory given to re-linearise a recording has not one mean per recorded point.
    #[error("the trajectory has {given} points, the recording {expected}")]
    TrajectoryLength { expected: usize, given: usize },
    /// A matrix an offline check must invert or factor is singular; `what` names it.
    #[error("{what} is singular")]
    Singular { what: &'static str },
    /// A time window holds no recorded point.
    #[error("the window {from} s to {to} s holds no recorded point")]
    EmptyWindow { from: f64, to: f64 },
    /// A batch parameter is not one of the model's.
    #[error("`{name}` is not a parameter of model `{model}`")]
    UnknownParameter { model: &'static str, name: &'static str },
    /// A batch parameter is one the filter estimates online: the batch fits known ones.
    #[error("`{name}` is estimated online by filter `{filter}`; a batch fits the parameters it holds known")]
    EstimatedOnline { filter: &'static str, name: &'static str },
    /// The filter rejected a step of the log.
    #[error("event {event} of the log: {source}")]
    Filter { event: usize, source: EstimatorError },
    /// The batch fit stopped away from the optimum: `step` is the largest Newton step left, in
    /// units of its entry's sigma (NaN where the Hessian is not positive definite). `partial`
    /// is the result where it stopped.
    #[error(
        "the batch fit did not converge: after {iterations} iterations the gradient's norm is {gradient_norm:.3e} and \
         the optimum may be {step:.3} sigma away"
    )]
    NotConverged { iterations: u64, gradient_norm: f64, step: f64, partial: Box<batch::Solution> },
    /// The log does not determine these combinations of the batch's unknowns (their sigmas are
    /// infinite); `partial` is the result, the others' sigmas finite.
    #[error("the log does not determine {}: fix or drop what they name", directions.join("; "))]
    Undetermined { directions: Vec<String>, partial: Box<batch::Solution> },
    /// A profile likelihood's point where the minimisation over the other entries did not
    /// converge: `step` is the largest Newton step left, in units of its conditional sigma (NaN
    /// where the Hessian of the other entries is not positive definite).
    #[error(
        "the profile of entry {index} did not converge at {value}: the other entries' optimum may be {step:.3} sigma away"
    )]
    ProfileNotConverged { index: usize, value: f64, step: f64 },
    /// The optimiser stopped without an answer.
    #[error("the optimiser failed: {0}")]
    Solver(String),
}

/// The weight above which a unit direction's component is named in a verdict.
pub(crate) const NAMED_WEIGHT: f64 = 0.1;

/// The components of a direction `v` with weight above [`NAMED_WEIGHT`], largest first, signed so that the
/// largest reads positive: the words of the observability and identifiability reports.
pub(crate) fn terms<'n>(v: impl IntoIterator<Item = f64>, names: &[&'n str]) -> Vec<(f64, &'n str)> {
    let mut terms: Vec<(f64, &'n str)> =
        v.into_iter().zip(names).filter(|(w, _)| w.abs() > NAMED_WEIGHT).map(|(w, n)| (w, *n)).collect();
    terms.sort_by(|a, b| b.0.abs().total_cmp(&a.0.abs()));
    if terms.first().is_some_and(|t| t.0 < 0.0) {
        terms.iter_mut().for_each(|t| t.0 = -t.0);
    }
    terms
}

/// `terms` written out: "0.71 x - 0.71 d".
pub(crate) fn combination(terms: &[(f64, &str)]) -> String {
    let mut out = String::new();
    for (i, (w, name)) in terms.iter().enumerate() {
        match (i, *w < 0.0) {
            (0, _) => out.push_str(&format!("{w:.2} {name}")),
            (_, true) => out.push_str(&format!(" - {:.2} {name}", -w)),
            (_, false) => out.push_str(&format!(" + {w:.2} {name}")),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Weights above 0.1 in magnitude only (0.1 itself is not), largest first, the signs turned
    /// so that the largest reads positive; a largest that is positive already keeps them.
    #[test]
    fn a_direction_s_terms_are_its_heavy_components_largest_first() {
        let names = ["a", "b", "c", "d", "e"];
        let flipped = terms([0.5, -0.8, 0.1, 0.05, 0.3], &names);
        assert_eq!(flipped, vec![(0.8, "b"), (-0.5, "a"), (-0.3, "e")]);
        let kept = terms([-0.5, 0.8, -0.1, 0.05, 0.3], &names);
        assert_eq!(kept, vec![(0.8, "b"), (-0.5, "a"), (0.3, "e")]);
        assert_eq!(terms([0.1, -0.1], &names), vec![]);
        assert_eq!(combination(&kept), "0.80 b - 0.50 a + 0.30 e");
        assert_eq!(combination(&[(-0.25, "x")]), "-0.25 x");
    }
}
