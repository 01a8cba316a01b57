//! Looking at a whole run at once, after the fact: what the online filter cannot do.
//!
//! - [`record`]: a [`Recorder`](record::Recorder) runs a filter and keeps, for every step, what
//!   the offline tools need (filtered and predicted moments, the transition Jacobian, the
//!   information each update brought, the normalised innovations).
//! - [`smoother`]: the fixed-interval Rauch-Tung-Striebel smoother over a recording.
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
    /// A time window holds no recorded point.
    #[error("the window {from} s to {to} s holds no recorded point")]
    EmptyWindow { from: f64, to: f64 },
    /// A batch parameter is not one of the model's.
    #[error("`{name}` is not a parameter of model `{model}`")]
    UnknownParameter { model: &'static str, name: &'static str },
    /// The filter rejected a step of the log.
    #[error("event {event} of the log: {source}")]
    Filter { event: usize, source: EstimatorError },
    /// The optimiser stopped without an answer.
    #[error("the optimiser failed: {0}")]
    Solver(String),
}
