//! The one abstraction every filter implements. The tools that run, wrap or look at a filter (the
//! delayed measurements, the recorder and its smoother, the replay, the simulator's replay, the
//! Monte Carlo harness) take any [`KalmanFilter`], so that they compose for every kind: a model
//! with rotations gets them as a plain one does.
//!
//! A filter has a mean of `M` components and a covariance of `N` degrees of freedom on the tangent
//! space its [`Chart`] maps the mean onto (M = N without rotations; each unit quaternion is four
//! components of the mean and three of the tangent). The const parameters `NX`, `NU`, `NP` are its
//! model's states, inputs and parameters, which the observations it takes are declared over.

use crate::chart::Chart;
use crate::error::EstimatorError;
use crate::gate::Gate;
use crate::kernel::{Innovation, augmented_vector, marginal_nees};
use crate::model::{Model, NamedVector, Observation, Transform, check_observation_noise};
use crate::noise::{InputNoise, ProcessNoise};
use nalgebra::{SMatrix, SVector};

/// How a filter starts: every field is named after the model's own states and parameters.
///
/// `model!` generates an alias per filter (`BiasEkfInit`) with the type parameters filled in.
///
/// The standard deviations and the random walk are given per degree of freedom, `T` (a rotation's
/// three axes), the mean per component, `A`; they are the same type without rotations.
#[derive(Debug, Clone, Copy)]
pub struct Init<A, U, P, R, T = A> {
    /// Expected value of every state and estimated parameter, X(0|0).
    pub mean: A,
    /// Standard deviation of every state and estimated parameter; P(0|0) is diagonal with these squared.
    pub std: T,
    /// The random walk of every component: a density, sigma per sqrt(s), with q = sigma^2 dt
    /// ([`ProcessNoise::Density`]), or the lecture's per-step rate ([`ProcessNoise::PerStepRate`]).
    pub process_noise: ProcessNoise<T>,
    /// The noise on the inputs, propagated through Ju: a density ([`InputNoise::Density`]) or a
    /// per-sample standard deviation ([`InputNoise::PerSample`]).
    pub input_noise: InputNoise<U>,
    /// Values of the parameters; those the filter does not estimate are known constants.
    pub params: P,
    /// Standard deviation of every output of every observation model.
    pub measurement_noise: R,
}

/// The model's input type of filter `K`.
pub type InputOf<K, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize> =
    <<K as KalmanFilter<NX, NU, NP, M, N>>::Model as Model<NX, NU, NP>>::Input;

/// The model's measurement noise table of filter `K`.
pub type NoiseOf<K, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize> =
    <<K as KalmanFilter<NX, NU, NP, M, N>>::Model as Model<NX, NU, NP>>::Noise;

/// A recursive estimator of a model's augmented state X = [x; p_e]: predict, update, and read or set
/// its moments by name. Every call validates first and commits last, so a rejected call leaves the
/// filter bit-for-bit as it was.
pub trait KalmanFilter<const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>:
    Clone
{
    /// The filter's name, for messages.
    const NAME: &'static str;
    /// The model the filter runs.
    type Model: Model<NX, NU, NP>;
    /// The typed mean: one field per state component and estimated parameter, in their own units.
    type Estimate: NamedVector<M> + Default;
    /// The typed tangent vector: standard deviations, noise and errors, one field per degree of
    /// freedom (a rotation `q` has `q_x, q_y, q_z`, in rad about the body axes).
    type Tangent: NamedVector<N> + Default;
    /// Indices, into the parameter vector, of the parameters appended to the state (in order).
    const ESTIMATED: &'static [usize];
    /// The chart between the mean and the tangent space of the covariance.
    const CHART: Chart<M, N>;

    /// How mean component `i` is held: as it is, or theta for a `#[positive]` or `#[bounded]`
    /// parameter. What the offline tools need to report a mean in its own units.
    fn component_transform(i: usize) -> Transform {
        let _ = i;
        Transform::Identity
    }

    /// Propagates the estimate over a time step `dt` with input `u`. Returns an error, and changes
    /// nothing, if `u` or `dt` is not finite, `dt` is negative, or the model produces a non-finite
    /// value.
    fn predict(&mut self, u: &InputOf<Self, NX, NU, NP, M, N>, dt: f64) -> Result<(), EstimatorError>;

    /// The filter as it would be after [`predict`](Self::predict)`(u, dt)`, leaving this one
    /// untouched: scoring, snapshots and plots between measurements look through it, so how often
    /// one looks never changes the estimate.
    fn predicted(&self, u: &InputOf<Self, NX, NU, NP, M, N>, dt: f64) -> Result<Self, EstimatorError> {
        let mut ahead = self.clone();
        ahead.predict(u, dt)?;
        Ok(ahead)
    }

    /// J = d (f(X (+) d) (-) f(X)) / d d, the transition of a predict's error on the tangent space,
    /// at the current estimate (the matrix the predict propagates P with).
    fn transition_jacobian(&self, u: &InputOf<Self, NX, NU, NP, M, N>, dt: f64) -> SMatrix<f64, N, N>;

    /// h(X) and H = d h(X (+) d) / d d for observation `O` at the current estimate.
    fn observation_jacobian<O, const NZ: usize, const ND: usize>(
        &self,
        data: &O::Data,
    ) -> (SVector<f64, NZ>, SMatrix<f64, NZ, N>)
    where
        O: Observation<NX, NP, NZ, ND>;

    /// Computes the innovation of a measurement without changing the filter.
    fn innovation<O, const NZ: usize, const ND: usize>(
        &self,
        z: &O,
        data: &O::Data,
    ) -> Result<Innovation<NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND, Noise = NoiseOf<Self, NX, NU, NP, M, N>>;

    /// The update every form below goes through: validates `z` and `data`, linearises, rejects the
    /// measurement when its NIS exceeds `gate`, corrects. `std` must already be valid (the filter's
    /// own noise was checked when it was built, a caller's by [`update_with_noise`](Self::update_with_noise)).
    #[doc(hidden)]
    fn fuse<O, const NZ: usize, const ND: usize>(
        &mut self,
        z: &O,
        data: &O::Data,
        std: &O,
        gate: Option<f64>,
    ) -> Result<Innovation<NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND>;

    /// Corrects the estimate with a measurement `z` of observation `O`, using the noise given at
    /// initialisation, and returns the innovation. Returns an error, and changes nothing, if `z` or
    /// `data` is not finite, S is singular, or the model produces a non-finite value.
    fn update<O, const NZ: usize, const ND: usize>(
        &mut self,
        z: &O,
        data: &O::Data,
    ) -> Result<Innovation<NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND, Noise = NoiseOf<Self, NX, NU, NP, M, N>>,
    {
        let std = O::noise_std(self.measurement_noise());
        self.fuse(z, data, &std, None)
    }

    /// Like [`update`](Self::update), but rejects the measurement, changing nothing, when its NIS
    /// fails `gate` ([`Gate::probability(0.999)`](Gate::probability): beyond the 99.9 % chi-square
    /// quantile with NZ degrees of freedom), with [`EstimatorError::Gated`]; an invalid gate is
    /// [`EstimatorError::InvalidGate`].
    fn update_gated<O, const NZ: usize, const ND: usize>(
        &mut self,
        z: &O,
        data: &O::Data,
        gate: Gate,
    ) -> Result<Innovation<NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND, Noise = NoiseOf<Self, NX, NU, NP, M, N>>,
    {
        self.update_with_gate(z, data, Some(gate))
    }

    /// [`update_gated`](Self::update_gated) through `gate` where there is one, [`update`](Self::update)
    /// where there is none: what a driver with an optional gate calls.
    fn update_with_gate<O, const NZ: usize, const ND: usize>(
        &mut self,
        z: &O,
        data: &O::Data,
        gate: Option<Gate>,
    ) -> Result<Innovation<NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND, Noise = NoiseOf<Self, NX, NU, NP, M, N>>,
    {
        let threshold = gate.map(|g| g.threshold(NZ)).transpose()?;
        let std = O::noise_std(self.measurement_noise());
        self.fuse(z, data, &std, threshold)
    }

    /// Like [`update`](Self::update), with this measurement's own standard deviations `std`.
    fn update_with_noise<O, const NZ: usize, const ND: usize>(
        &mut self,
        z: &O,
        data: &O::Data,
        std: &O,
    ) -> Result<Innovation<NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        check_observation_noise(std)?;
        self.fuse(z, data, std, None)
    }

    /// The mean X in the filter's own coordinates: quaternions whole, theta for a `#[positive]` or
    /// `#[bounded]` parameter ([`estimate`](Self::estimate) gives k).
    fn mean(&self) -> &SVector<f64, M>;

    /// The covariance P on the tangent space, in the order of [`Tangent`](Self::Tangent).
    fn covariance(&self) -> &SMatrix<f64, N, N>;

    /// The measurement noise table the filter was built with.
    fn measurement_noise(&self) -> &NoiseOf<Self, NX, NU, NP, M, N>;

    /// The estimate of every state component and estimated parameter, by name, in their own units.
    fn estimate(&self) -> Self::Estimate;

    /// The standard deviation of every degree of freedom, in its own units.
    fn std(&self) -> Self::Tangent;

    /// The estimated model state.
    fn state(&self) -> <Self::Model as Model<NX, NU, NP>>::State {
        NamedVector::from_vector(&self.mean().fixed_rows::<NX>(0).into_owned())
    }

    /// Every parameter: the current estimate of those the filter estimates, the known value of the
    /// others.
    fn params(&self) -> <Self::Model as Model<NX, NU, NP>>::Params;

    /// Replaces the mean, given in its own units. Returns [`EstimatorError::InvalidInit`], and
    /// changes nothing, if it is not finite or outside a component's domain.
    fn set_estimate(&mut self, estimate: &Self::Estimate) -> Result<(), EstimatorError>;

    /// Moves the mean by `d` through the chart, X = X (+) d, in the filter's own coordinates
    /// (theta for a transformed parameter), keeping P. Returns
    /// [`EstimatorError::NonFiniteResult`], and changes nothing, if the result is not finite.
    fn retract(&mut self, d: &SVector<f64, N>) -> Result<(), EstimatorError>;

    /// Replaces the covariance. Returns [`EstimatorError::InvalidInit`], and changes nothing, if it
    /// is not finite, not symmetric or has a negative variance, and
    /// [`EstimatorError::NotPositiveSemiDefinite`] if an eigenvalue is below zero by more than the
    /// rounding of the eigendecomposition (N eps times the largest magnitude); one indefinite only
    /// within that rounding is stored repaired, as a step repairs one.
    fn set_covariance(&mut self, p: SMatrix<f64, N, N>) -> Result<(), EstimatorError>;

    /// Sets the values of the parameters the filter does not estimate; estimated ones are ignored.
    /// Returns [`EstimatorError::InvalidInit`], and changes nothing, if one is not finite.
    fn set_known_params(&mut self, params: <Self::Model as Model<NX, NU, NP>>::Params) -> Result<(), EstimatorError>;

    /// Scales the variance of every degree of freedom i by `factor_i` (>= 1 widens), keeping the
    /// correlations: P = D P D with D = diag(sqrt(factor)). The way back from a lockout, where the
    /// filter is surer than it should be and the gate rejects every measurement.
    fn inflate_covariance(&mut self, factor: &Self::Tangent) -> Result<(), EstimatorError>;

    /// The directions no update moves, as masks over the tangent: the considered components
    /// ([`Ekf::with_considered`](crate::Ekf::with_considered)) and the rotations' held world axes
    /// ([`Ekf::with_considered_world`](crate::Ekf::with_considered_world)). The recorder keeps
    /// them, so that the smoothers hold the same directions.
    fn held(&self) -> ([bool; N], [bool; N]);

    /// How many times rounding left P indefinite after a step and the filter repaired it;
    /// nonzero means the model has directions with no noise at all.
    fn covariance_repairs(&self) -> u64;

    /// Builds the mean of this filter from a model state and parameters, for example the ground
    /// truth of a simulation to compare the estimate with.
    fn augment(
        state: &<Self::Model as Model<NX, NU, NP>>::State,
        params: &<Self::Model as Model<NX, NU, NP>>::Params,
    ) -> Self::Estimate {
        Self::Estimate::from_vector(&augmented_vector(&state.to_vector(), &params.to_vector(), Self::ESTIMATED))
    }

    /// The error truth (-) X on the tangent space, in the filter's own coordinates (a rotation's is
    /// the rotation vector of X^-1 truth about the body axes, an angle's the short way round, a
    /// transformed parameter's theta(truth) - theta).
    fn tangent_error(&self, truth: &Self::Estimate) -> SVector<f64, N>;

    /// Normalised estimation error squared against a true mean, e' P^-1 e with e =
    /// [`tangent_error`](Self::tangent_error): chi-square with N degrees of freedom when the filter
    /// is consistent. `None` if P is not positive definite or the error is not finite.
    fn nees(&self, truth: &Self::Estimate) -> Option<f64> {
        self.nees_of(truth, &[true; N])
    }

    /// The NEES of the marginal over the degrees of freedom marked in `which` (a truth that knows
    /// only the pose, not the parameters), chi-square with as many degrees of freedom as are
    /// marked. The others' values in `truth` are ignored. `None` as for [`nees`](Self::nees).
    fn nees_of(&self, truth: &Self::Estimate, which: &[bool; N]) -> Option<f64> {
        marginal_nees(self.tangent_error(truth), self.covariance(), which)
    }
}
