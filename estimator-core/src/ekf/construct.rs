//! The f64 filter: made from named initial values, converted to other scalars, checked against
//! finite differences.

use super::{Ekf, FilterKind, InitOf, Jacobians, ProcessJacobians};
use crate::angle::wrap_angles;
use crate::chart::Slot;
use crate::covariance::diagonal_covariance;
use crate::error::EstimatorError;
use crate::filter::KalmanFilter;
use crate::kernel::{central_difference, checked_init};
use crate::model::{Filter, Model, NamedVector, Observation};
use crate::validation::{FROZEN_PARAMETER, INTERNAL_STD_OVERFLOWS, check_finite, std_problem};
use core::convert::identity;
use core::marker::PhantomData;
use nalgebra::{SMatrix, SVector};

impl<F, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize> Ekf<F, NX, NU, NP, M, N>
where
    F: Filter<NX, NU, NP, M, N>,
{
    /// Creates a filter from named initial values: the mean per component (a quaternion of unit
    /// norm, to 1e-6, normalised exactly here), the standard deviations and the random walk per
    /// degree of freedom (the same fields without rotations).
    ///
    /// Returns [`EstimatorError::InvalidInit`] if a mean is not finite, a quaternion not of unit
    /// norm, or a standard deviation or noise density is negative, not finite or so large that its
    /// square overflows, a `#[positive]` or `#[bounded]` mean is outside its domain, or a
    /// `#[bounded]` parameter's sigma is beyond f64 in the filter's logit coordinate (see
    /// [`Transform::std_to_internal`](crate::model::Transform::std_to_internal)), and [`EstimatorError::InvalidNoise`] if a measurement noise is.
    pub fn new(init: InitOf<F, NX, NU, NP, M, N>) -> Result<Self, EstimatorError> {
        let () = Self::CONSISTENT;
        let mean = Self::checked_external_mean(&init.mean.to_vector())?;
        let checked = checked_init::<F::Model, F::Tangent, NX, NU, NP, N>(
            init.std,
            init.process_noise,
            init.input_noise,
            init.params,
            &init.measurement_noise,
        )?;
        // An estimated parameter that cannot move is a known one written as estimated.
        let (std, walk) = (init.std.to_vector(), init.process_noise.split().0.to_vector());
        for (t, slot) in Self::CHART.slots().iter().enumerate() {
            if let Slot::Plain { index, .. } = *slot
                && index >= NX
                && std[t] == 0.0
                && walk[t] == 0.0
            {
                let name = <F::Tangent as NamedVector<N>>::NAMES[t];
                return Err(EstimatorError::InvalidInit { field: "std", name, reason: FROZEN_PARAMETER });
            }
        }
        // A transformed parameter starts at theta(k0), with theta's sigma from k's
        // (`Transform::std_to_internal`: lognormal for a log, the delta method otherwise).
        let mut std = checked.std;
        for (t, slot) in Self::CHART.slots().iter().enumerate() {
            let Slot::Plain { index, .. } = *slot else { continue };
            let transform = Self::transform(index);
            std[t] = transform.std_to_internal(mean[index], std[t]);
            // Only a logit's can overflow: a sigma far wider than k's distance to a bound.
            if std_problem(std[t]).is_some() {
                return Err(EstimatorError::InvalidInit {
                    field: "std",
                    name: <F::Tangent as NamedVector<N>>::NAMES[t],
                    reason: INTERNAL_STD_OVERFLOWS,
                });
            }
        }
        Ok(Self {
            x: Self::internal(&mean),
            p: diagonal_covariance(&std),
            params: checked.params,
            step_noise: checked.noise,
            repairs: 0,
            coarse_noise: 0,
            trust_cuts: 0,
            considered: [false; N],
            considered_world: [false; N],
            jacobians: Jacobians::Generated,
            kind: FilterKind::Extended,
            noise: init.measurement_noise,
            _filter: PhantomData,
        })
    }

    /// A mean in the parameters' own units after `new`'s and `set_estimate`'s checks: finite,
    /// quaternions of unit norm (then normalised exactly), transformed values inside their domains;
    /// angles wrapped.
    pub(super) fn checked_external_mean(mean: &SVector<f64, M>) -> Result<SVector<f64, M>, EstimatorError> {
        let names = <F::Augmented as NamedVector<M>>::NAMES;
        let invalid = |name, reason| EstimatorError::InvalidInit { field: "mean", name, reason };
        check_finite(mean, &names, |name, _| invalid(name, "not finite"))?;
        if let Some(&s) = <F::Model as Model<NX, NU, NP>>::ROTATIONS
            .iter()
            .find(|&&s| (mean.fixed_rows::<4>(s).norm() - 1.0).abs() > 1e-6)
        {
            return Err(invalid(names[s], "a rotation's quaternion must have unit norm (to 1e-6)"));
        }
        let mut x = if Self::ROTATING { Self::CHART.normalise(mean) } else { *mean };
        wrap_angles(&mut x, &<F::Augmented as NamedVector<M>>::ANGLES);
        if let Some((i, reason)) = (0..M).find_map(|i| Self::transform(i).outside(x[i]).map(|r| (i, r))) {
            return Err(invalid(names[i], reason));
        }
        Ok(x)
    }

    /// A mean in the filter's own coordinates (theta for a transformed parameter).
    pub(super) fn internal(x: &SVector<f64, M>) -> SVector<f64, M> {
        SVector::from_fn(|i, _| Self::transform(i).to_internal(x[i]))
    }

    /// A mean in the parameters' own units.
    pub(super) fn external(x: &SVector<f64, M>) -> SVector<f64, M> {
        SVector::from_fn(|i, _| Self::transform(i).to_external(x[i]))
    }

    /// The filter in scalar `T`, its known parameters, random walk and input noise given by
    /// `params`, `walk` and `input_std` (index and `f64` value in, `T` out): the batch fit's filter
    /// at theta, in dual numbers of its unknowns. Mean and covariance are this filter's.
    #[cfg(feature = "offline")]
    pub(crate) fn in_scalar<T: crate::scalar::KernelScalar>(
        &self,
        params: impl Fn(usize, f64) -> T,
        walk: impl Fn(usize, f64) -> T,
        input_std: impl Fn(usize, f64) -> T,
    ) -> Ekf<F, NX, NU, NP, M, N, T> {
        Ekf {
            x: self.x.map(T::from),
            p: self.p.map(T::from),
            params: SVector::from_fn(|i, _| params(i, self.params[i])),
            step_noise: self.step_noise.with_scalar(walk, input_std),
            repairs: 0,
            coarse_noise: 0,
            trust_cuts: 0,
            considered: self.considered,
            considered_world: self.considered_world,
            jacobians: self.jacobians,
            kind: self.kind,
            noise: self.noise,
            _filter: PhantomData,
        }
    }

    /// The known parameters, the random walk's standard deviations (per degree of freedom) and the
    /// inputs', as the batch fit starts from them.
    #[cfg(feature = "offline")]
    pub(crate) fn known_params_and_noise(&self) -> (SVector<f64, NP>, SVector<f64, N>, SVector<f64, NU>) {
        let (walk, input) = self.step_noise.stds();
        (self.params, walk, input)
    }

    /// Computes f(X, u), J and Ju by central differences on the tangent space with step `h`: the
    /// mean moved by the chart's boxplus, the result lifted by its boxminus. Independent of the
    /// model's Jacobians and of the chart's derivatives: a check, not a way to run the filter.
    pub fn process_jacobians_fd(
        &self,
        u: &<F::Model as Model<NX, NU, NP>>::Input,
        dt: f64,
        h: f64,
    ) -> ProcessJacobians<M, N, NU> {
        let u = u.to_vector();
        let step = |x: &SVector<f64, M>, u: &SVector<f64, NU>| self.augmented_process(x, u, dt, identity);
        let centre = step(&self.x, &u);
        let angles = <F::Tangent as NamedVector<N>>::ANGLES;
        let lifted = |y: SVector<f64, M>| Self::CHART.boxminus(&y, &centre);
        let state = central_difference(&SVector::<f64, N>::zeros(), h, &angles, |d| {
            lifted(step(&Self::CHART.boxplus(&self.x, d), &u))
        });
        let input = central_difference(&u, h, &angles, |u| lifted(step(&self.x, u)));
        ProcessJacobians { mean: Self::CHART.normalise(&centre), state, input }
    }

    /// Computes h(X) and H for observation `O` by central differences on the tangent space with
    /// step `h`.
    pub fn observation_jacobian_fd<O, const NZ: usize, const ND: usize>(
        &self,
        data: &O::Data,
        h: f64,
    ) -> (SVector<f64, NZ>, SMatrix<f64, NZ, N>)
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        let d = data.to_vector();
        let g = |x: &SVector<f64, M>| self.augmented_observation::<O, f64, NZ, ND>(x, &d, identity);
        let jac =
            central_difference(&SVector::<f64, N>::zeros(), h, &O::ANGLES, |e| g(&Self::CHART.boxplus(&self.x, e)));
        (g(&self.x), jac)
    }

    /// The error truth (-) X on the tangent space, by name, in the filter's own coordinates: a
    /// rotation's is the rotation vector of X^-1 truth, in rad about the body axes. Angles wrapped.
    pub fn error(&self, truth: &F::Augmented) -> F::Tangent {
        F::Tangent::from_vector(&self.tangent_error(truth))
    }
}
