//! Extended Kalman filters that estimate a system's state and its unknown model parameters together.
//!
//! Declare a model once with [`model!`]; it generates typed structs for the states, inputs,
//! parameters and measurements, and one filter per `filter` over the augmented state
//! X = [states; estimated parameters]: an [`Ekf`], whose chart holds plain components, angles,
//! transformed parameters and unit quaternions alike, of any [`FilterKind`] (extended, iterated,
//! unscented), chosen at run time. Every filter implements [`KalmanFilter`], and every tool
//! (delayed measurements, the recorder and smoothers, identifiability, the replay) takes any filter
//! through it. Jacobians
//! are differentiated symbolically by the macro, with forward-mode dual numbers as the check and
//! fallback (feature `std`). See the README and docs/ for the model language and a worked example.
//!
//! Layers, bottom up: validation and linear algebra (`math`, `covariance`, `angle`, `rotation`),
//! the scalar the arithmetic runs in (`scalar`: f64, or the batch fit's dual numbers), the chart
//! (`chart`), the model's traits (`model`, `noise`, `integrate`), the filter (`ekf`, with the
//! shared steps in `kernel`) and its trait (`filter`), the wrappers (`delayed`), then the tools behind
//! features: `sim` and `montecarlo`, `offline`.
#![deny(missing_docs)]
#![cfg_attr(not(feature = "std"), no_std)]

pub mod angle;
#[cfg(feature = "std")]
pub mod autodiff;
pub mod chart;
#[cfg(feature = "std")]
pub mod consistency;
mod covariance;
#[cfg(feature = "std")]
pub mod delayed;
pub mod ekf;
pub mod error;
pub mod filter;
pub mod gate;
#[cfg(feature = "std")]
pub mod health;
pub mod integrate;
mod kernel;
pub mod math;
pub mod model;
#[cfg(feature = "montecarlo")]
pub mod montecarlo;
pub mod noise;
#[cfg(feature = "offline")]
pub mod offline;
pub mod rotation;
pub mod scalar;
#[cfg(feature = "sim")]
pub mod sim;
mod validation;

pub use angle::{wrap_angle, wrap_angles};
pub use chart::Chart;
pub use ekf::{Ekf, FilterKind, Init, Innovation, Jacobians, ProcessJacobians, SigmaPoints};
pub use error::EstimatorError;
pub use estimator_macros::model;
pub use filter::{InputOf, KalmanFilter, NoiseOf};
pub use gate::Gate;
pub use model::{
    Filter, Model, ModelScalar, NamedVector, Observation, ObservationLinearisation, Observed, ProcessLinearisation,
    StepKind, Transform,
};
pub use nalgebra;
pub use noise::{InputNoise, ProcessNoise};
pub use scalar::KernelScalar;

/// The names a program that runs a filter needs in scope: `use estimator_core::prelude::*;`.
pub mod prelude {
    pub use crate::{Ekf, EstimatorError, Gate, Init, InputNoise, KalmanFilter, NamedVector, ProcessNoise};
}

/// Generated code that only exists with `std` (the Jacobians in dual numbers a batch fit takes):
/// the macro cannot see the features of `estimator-core`, so the runtime decides.
#[cfg(feature = "std")]
#[doc(hidden)]
#[macro_export]
macro_rules! __std_only {
    ($($item:tt)*) => { $($item)* };
}

/// Without `std`: nothing.
#[cfg(not(feature = "std"))]
#[doc(hidden)]
#[macro_export]
macro_rules! __std_only {
    ($($item:tt)*) => {};
}

/// What generated code names; not part of the public API.
#[doc(hidden)]
pub mod __private {
    pub use crate::__std_only as std_only;
    pub use crate::EstimatorError;
    #[cfg(feature = "std")]
    pub use crate::autodiff;
    pub use crate::integrate::{euler, euler_linearised, rk4, rk4_linearised};
    pub use crate::math;
    #[cfg(not(feature = "std"))]
    pub use crate::math::Scalar as DualNum;
    pub use crate::model::{
        Filter, Model, ModelScalar, NamedVector, Observation, ObservationLinearisation, Observed, ProcessLinearisation,
        StepKind, Transform, atan2, check_observation_noise, tanh,
    };
    pub use crate::scalar::KernelScalar;
    pub use nalgebra::SVector;
    #[cfg(feature = "std")]
    pub use num_dual::DualNum;
    pub use num_traits::Signed;
}
