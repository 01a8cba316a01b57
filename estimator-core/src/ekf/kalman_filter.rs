//! The one filter trait, implemented by the filter of every kind.

use super::Ekf;
use crate::chart::{Chart, Slot};
use crate::error::EstimatorError;
use crate::filter::KalmanFilter;
use crate::kernel::{Innovation, checked_params, retracted};
use crate::model::{Filter, Model, NamedVector, Observation, Transform};
use crate::validation::{checked_covariance, inflated};
use core::convert::identity;
use nalgebra::{SMatrix, SVector};

impl<F, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>
    KalmanFilter<NX, NU, NP, M, N> for Ekf<F, NX, NU, NP, M, N>
where
    F: Filter<NX, NU, NP, M, N>,
{
    const NAME: &'static str = F::NAME;
    type Model = F::Model;
    type Estimate = F::Augmented;
    type Tangent = F::Tangent;
    const ESTIMATED: &'static [usize] = F::ESTIMATED;
    const CHART: Chart<M, N> = Self::CHART;

    fn component_transform(i: usize) -> Transform {
        Self::transform(i)
    }

    /// X = f(X, u) with every quaternion normalised and angles wrapped, P = J P J' + Ju Qu Ju' + Q
    /// on the tangent space; a step that sends a quaternion to zero is refused.
    fn predict(&mut self, u: &<F::Model as Model<NX, NU, NP>>::Input, dt: f64) -> Result<(), EstimatorError> {
        self.step(&u.to_vector(), dt)
    }

    fn transition_jacobian(&self, u: &<F::Model as Model<NX, NU, NP>>::Input, dt: f64) -> SMatrix<f64, N, N> {
        self.linearise_step(&u.to_vector(), dt, false).state
    }

    /// From the source [`Ekf::jacobians`] names, composed with the chart's retraction.
    fn observation_jacobian<O, const NZ: usize, const ND: usize>(
        &self,
        data: &O::Data,
    ) -> (SVector<f64, NZ>, SMatrix<f64, NZ, N>)
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        self.tangent_observation_jacobian::<O, NZ, ND>(data)
    }

    fn innovation<O, const NZ: usize, const ND: usize>(
        &self,
        z: &O,
        data: &O::Data,
    ) -> Result<Innovation<NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND, Noise = <F::Model as Model<NX, NU, NP>>::Noise>,
    {
        self.linearise(z, data, &O::noise_std(&self.noise).to_vector()).map(|l| l.innovation)
    }

    /// The correction K r moves the mean through the chart; with rotations, P is reset to the
    /// error about the new mean.
    fn fuse<O, const NZ: usize, const ND: usize>(
        &mut self,
        z: &O,
        data: &O::Data,
        std: &O,
        gate: Option<f64>,
    ) -> Result<Innovation<NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        self.correct(z, data, &std.to_vector(), gate).map(|(innovation, _)| innovation)
    }

    /// The mean X, in the order of [`Filter::Augmented`], quaternions whole, in the filter's own
    /// coordinates (theta for a `#[positive]` or `#[bounded]` parameter; [`estimate`](Self::estimate)
    /// gives k).
    fn mean(&self) -> &SVector<f64, M> {
        &self.x
    }

    fn covariance(&self) -> &SMatrix<f64, N, N> {
        &self.p
    }

    fn measurement_noise(&self) -> &<F::Model as Model<NX, NU, NP>>::Noise {
        &self.noise
    }

    fn estimate(&self) -> F::Augmented {
        F::Augmented::from_vector(&Self::external(&self.x))
    }

    /// The square roots of diag(P): a rotation's in rad about the body axes; a transformed
    /// parameter's in its own units ([`Transform::std_to_external`]: the lognormal's for
    /// `#[positive]`, the delta method for `#[bounded]`).
    fn std(&self) -> F::Tangent {
        let sd = self.p.diagonal().map(crate::math::sqrt);
        let slots = Self::CHART.slots();
        F::Tangent::from_vector(&SVector::from_fn(|t, _| match slots[t] {
            Slot::Plain { index, .. } => Self::transform(index).std_to_external(self.x[index], sd[t]),
            Slot::Rotation { .. } => sd[t],
        }))
    }

    fn params(&self) -> <F::Model as Model<NX, NU, NP>>::Params {
        NamedVector::from_vector(&self.full_params(&self.x, identity))
    }

    /// Angles wrapped, quaternions normalised exactly; a quaternion not of unit norm (to 1e-6) or a
    /// `#[positive]` or `#[bounded]` value outside its domain is refused.
    fn set_estimate(&mut self, estimate: &F::Augmented) -> Result<(), EstimatorError> {
        self.x = Self::internal(&Self::checked_external_mean(&estimate.to_vector())?);
        Ok(())
    }

    fn retract(&mut self, d: &SVector<f64, N>) -> Result<(), EstimatorError> {
        self.x = retracted(&Self::CHART, &self.x, d, &<F::Augmented as NamedVector<M>>::NAMES)?;
        Ok(())
    }

    fn set_covariance(&mut self, p: SMatrix<f64, N, N>) -> Result<(), EstimatorError> {
        self.p = checked_covariance(&p, &<F::Tangent as NamedVector<N>>::NAMES, F::NAME)?;
        Ok(())
    }

    fn set_known_params(&mut self, params: <F::Model as Model<NX, NU, NP>>::Params) -> Result<(), EstimatorError> {
        self.params = checked_params::<F::Model, NX, NU, NP>(&params)?;
        Ok(())
    }

    fn inflate_covariance(&mut self, factor: &F::Tangent) -> Result<(), EstimatorError> {
        let p = inflated(&self.p, &factor.to_vector(), &<F::Tangent as NamedVector<N>>::NAMES)?;
        self.commit("inflate_covariance", self.x, p)
    }

    fn held(&self) -> ([bool; N], [bool; N]) {
        (self.considered(), self.considered_world())
    }

    fn covariance_repairs(&self) -> u64 {
        self.repairs
    }

    /// In the filter's own coordinates: a transformed parameter's truth goes through its map. A
    /// non-finite or zero quaternion gives a NaN rotation error on its axes alone.
    fn tangent_error(&self, truth: &F::Augmented) -> SVector<f64, N> {
        Self::CHART.boxminus(&Self::internal(&truth.to_vector()), &self.x)
    }
}
