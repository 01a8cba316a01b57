//! The generic augmented Extended Kalman Filter. It owns augmentation (splicing the estimated
//! parameters out of the state), autodiff Jacobians and the covariance algebra; it knows the model
//! only through the traits in `model`. Every call validates first and commits last, so a rejected
//! call leaves the mean and covariance bit-for-bit as they were.

use crate::angle::wrap_angles;
use crate::chart::Chart;
use crate::covariance::{self, diagonal_covariance};
use crate::error::EstimatorError;
pub use crate::filter::Init;
use crate::filter::KalmanFilter;
pub use crate::kernel::Innovation;
use crate::kernel::{
    Linearised, central_difference, check_gate, checked_init, checked_params, committed, estimated_mask,
    linearise_measurement, ordinary, retracted,
};
use crate::model::{Filter, Model, ModelScalar, NamedVector, Observation, Transform};
use crate::noise::StepNoise;
use crate::validation::{INTERNAL_STD_OVERFLOWS, check_finite, check_step, checked_covariance, inflated, std_problem};
use core::convert::identity;
use core::marker::PhantomData;
use nalgebra::{SMatrix, SVector};

/// The Jacobians of one prediction step, for inspection and tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcessJacobians<const N: usize, const NU: usize> {
    /// The predicted mean f(X, u), angles not yet wrapped.
    pub mean: SVector<f64, N>,
    /// J = df/dX.
    pub state: SMatrix<f64, N, N>,
    /// Ju = df/du.
    pub input: SMatrix<f64, N, NU>,
}

/// Where a filter's Jacobians come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Jacobians {
    /// The model's generated `linearise` functions: derivatives taken symbolically at compile
    /// time, or dual numbers for a model declared with `#[jacobians(autodiff)]`.
    #[default]
    Generated,
    /// Dual numbers through the augmented model at run time, whatever the model declares: the
    /// independent check of the generated Jacobians.
    #[cfg(feature = "std")]
    DualNumbers,
}

/// An Extended Kalman Filter over the augmented state X = [x; p_e] of filter `F`.
///
/// Users name it through the alias `model!` generates (`BiasEkf`), never with its const parameters.
pub struct Ekf<F, const NX: usize, const NU: usize, const NP: usize, const N: usize>
where
    F: Filter<NX, NU, NP, N>,
{
    x: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    params: SVector<f64, NP>,
    step_noise: StepNoise<N, NU>,
    repairs: u64,
    jacobians: Jacobians,
    noise: <F::Model as Model<NX, NU, NP>>::Noise,
    _filter: PhantomData<F>,
}

impl<F, const NX: usize, const NU: usize, const NP: usize, const N: usize> Clone for Ekf<F, NX, NU, NP, N>
where
    F: Filter<NX, NU, NP, N>,
{
    fn clone(&self) -> Self {
        Self { ..*self }
    }
}

impl<F, const NX: usize, const NU: usize, const NP: usize, const N: usize> core::fmt::Debug for Ekf<F, NX, NU, NP, N>
where
    F: Filter<NX, NU, NP, N>,
{
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct(F::NAME).field("x", &self.x).field("P", &self.p).finish_non_exhaustive()
    }
}

impl<F, const NX: usize, const NU: usize, const NP: usize, const N: usize> Ekf<F, NX, NU, NP, N>
where
    F: Filter<NX, NU, NP, N>,
{
    const CONSISTENT: () = assert!(N == NX + F::ESTIMATED.len(), "augmented dimension mismatch");

    /// The components the step moves: the states the model does not leave still. Estimated
    /// parameters stay, so their rows of J are the identity's.
    const MOVING: [bool; N] = {
        let mut moving = [false; N];
        let mut i = 0;
        while i < NX {
            moving[i] = !<F::Model as Model<NX, NU, NP>>::STILL[i];
            i += 1;
        }
        moving
    };

    /// Which parameters the filter estimates: the only columns of df/dp and dh/dp it needs.
    const ESTIMATED_MASK: [bool; NP] = estimated_mask(F::ESTIMATED);

    /// Creates a filter from named initial values.
    ///
    /// Returns [`EstimatorError::InvalidInit`] if a mean is not finite, or a standard deviation or
    /// noise density is negative, not finite or so large that its square overflows, a
    /// `#[positive]` or `#[bounded]` mean is outside its domain, or a `#[bounded]` parameter's
    /// sigma is beyond f64 in the filter's logit coordinate (see [`Transform::std_to_internal`]),
    /// and [`EstimatorError::InvalidNoise`] if a measurement noise is.
    #[allow(clippy::type_complexity)]
    pub fn new(
        init: Init<
            F::Augmented,
            <F::Model as Model<NX, NU, NP>>::Input,
            <F::Model as Model<NX, NU, NP>>::Params,
            <F::Model as Model<NX, NU, NP>>::Noise,
        >,
    ) -> Result<Self, EstimatorError> {
        let () = Self::CONSISTENT;
        let names = <F::Augmented as NamedVector<N>>::NAMES;
        let mean = init.mean.to_vector();
        check_finite(&mean, &names, |name, _| EstimatorError::InvalidInit {
            field: "mean",
            name,
            reason: "not finite",
        })?;
        let checked = checked_init::<F::Model, F::Augmented, NX, NU, NP, N>(
            init.std,
            init.process_noise,
            init.input_noise,
            init.params,
            &init.noise,
        )?;
        // A transformed parameter starts at theta(k0), with theta's sigma from k's
        // (`Transform::std_to_internal`: lognormal for a log, the delta method otherwise).
        let (mut mean, mut std) = (mean, checked.std);
        for i in 0..N {
            let t = Self::transform(i);
            if let Some(reason) = t.outside(mean[i]) {
                return Err(EstimatorError::InvalidInit { field: "mean", name: names[i], reason });
            }
            std[i] = t.std_to_internal(mean[i], std[i]);
            // Only a logit's can overflow: a sigma far wider than k's distance to a bound.
            if std_problem(std[i]).is_some() {
                return Err(EstimatorError::InvalidInit {
                    field: "std",
                    name: names[i],
                    reason: INTERNAL_STD_OVERFLOWS,
                });
            }
            mean[i] = t.to_internal(mean[i]);
        }
        let mut x = mean;
        wrap_angles(&mut x, &<F::Augmented as NamedVector<N>>::ANGLES);
        Ok(Self {
            x,
            p: diagonal_covariance(&std),
            params: checked.params,
            step_noise: checked.noise,
            repairs: 0,
            jacobians: Jacobians::Generated,
            noise: init.noise,
            _filter: PhantomData,
        })
    }

    /// How augmented component `i` is held (`#[positive]`, `#[bounded]`, or as it is).
    fn transform(i: usize) -> Transform {
        F::TRANSFORMS.get(i).copied().unwrap_or(Transform::Identity)
    }

    /// The full parameter vector, with the estimated parameters taken from the augmented state
    /// (mapped back to their own units) and the others made scalars by `constant`.
    fn full_params<D: ModelScalar>(&self, x: &SVector<D, N>, constant: fn(f64) -> D) -> SVector<D, NP> {
        let mut p = self.params.map(constant);
        for (j, &k) in F::ESTIMATED.iter().enumerate() {
            p[k] = Self::transform(NX + j).to_external(x[NX + j]);
        }
        p
    }

    /// The augmented vector in the parameters' own units.
    fn external(&self, x: &SVector<f64, N>) -> SVector<f64, N> {
        SVector::from_fn(|i, _| Self::transform(i).to_external(x[i]))
    }

    /// Splits an augmented vector into the model's states and its full parameter vector.
    fn split<D: ModelScalar>(&self, x: &SVector<D, N>, constant: fn(f64) -> D) -> (SVector<D, NX>, SVector<D, NP>) {
        (x.fixed_rows::<NX>(0).into_owned(), self.full_params(x, constant))
    }

    /// The augmented process model: the states move by f, the estimated parameters stay (random walk).
    fn augmented_process<D: ModelScalar>(
        &self,
        x: &SVector<D, N>,
        u: &SVector<D, NU>,
        dt: f64,
        constant: fn(f64) -> D,
    ) -> SVector<D, N> {
        let (xs, p) = self.split(x, constant);
        let next = <F::Model as Model<NX, NU, NP>>::process(&xs, u, &p, dt);
        let mut out = *x;
        out.fixed_rows_mut::<NX>(0).copy_from(&next);
        out
    }

    fn augmented_observation<O, D, const NZ: usize, const ND: usize>(
        &self,
        x: &SVector<D, N>,
        data: &SVector<f64, ND>,
        constant: fn(f64) -> D,
    ) -> SVector<D, NZ>
    where
        O: Observation<NX, NP, NZ, ND>,
        D: ModelScalar,
    {
        let (xs, p) = self.split(x, constant);
        O::observe(&xs, &p, data)
    }

    /// The filter, taking its Jacobians from `jacobians` from now on.
    pub fn with_jacobians(mut self, jacobians: Jacobians) -> Self {
        self.jacobians = jacobians;
        self
    }

    /// Where the filter's Jacobians come from.
    pub fn jacobians(&self) -> Jacobians {
        self.jacobians
    }

    /// Computes f(X, u), J = df/dX and Ju = df/du at the current estimate, from the source
    /// [`jacobians`](Self::jacobians) names.
    pub fn process_jacobians(&self, u: &<F::Model as Model<NX, NU, NP>>::Input, dt: f64) -> ProcessJacobians<N, NU> {
        self.process_jacobians_vec(&u.to_vector(), dt, true)
    }

    fn process_jacobians_vec(&self, u: &SVector<f64, NU>, dt: f64, with_input: bool) -> ProcessJacobians<N, NU> {
        #[cfg(feature = "std")]
        if self.jacobians == Jacobians::DualNumbers {
            return self.process_jacobians_dual(u, dt, with_input);
        }
        // The model's blocks placed in the augmented matrices: estimated parameters stay, so
        // their rows are the identity's.
        let (xs, p) = self.split(&self.x, identity);
        let l = <F::Model as Model<NX, NU, NP>>::linearise_process(&xs, u, &p, dt, with_input, &Self::ESTIMATED_MASK);
        let mut mean = self.x;
        mean.fixed_rows_mut::<NX>(0).copy_from(&l.value);
        let mut state = SMatrix::<f64, N, N>::identity();
        state.fixed_view_mut::<NX, NX>(0, 0).copy_from(&l.state);
        // By the chain rule, a transformed parameter's column is df/dk dk/dtheta.
        for (j, &k) in F::ESTIMATED.iter().enumerate() {
            let slope = Self::transform(NX + j).slope(self.x[NX + j]);
            state.fixed_view_mut::<NX, 1>(0, NX + j).copy_from(&(l.params.column(k) * slope));
        }
        let mut input = SMatrix::<f64, N, NU>::zeros();
        input.fixed_rows_mut::<NX>(0).copy_from(&l.input);
        ProcessJacobians { mean, state, input }
    }

    /// The augmented process differentiated whole, independently of the block placement above:
    /// one pass of dual numbers over the augmented state, one over the inputs.
    #[cfg(feature = "std")]
    fn process_jacobians_dual(&self, u: &SVector<f64, NU>, dt: f64, with_input: bool) -> ProcessJacobians<N, NU> {
        use crate::autodiff::constant;
        use num_dual::{DualSVec64, jacobian};
        let (mean, state) = jacobian(
            |x: SVector<DualSVec64<N>, N>| self.augmented_process(&x, &u.map(constant), dt, constant),
            &self.x,
        );
        let input = if with_input {
            jacobian(
                |u: SVector<DualSVec64<NU>, NU>| self.augmented_process(&self.x.map(constant), &u, dt, constant),
                u,
            )
            .1
        } else {
            SMatrix::zeros()
        };
        ProcessJacobians { mean, state, input }
    }

    /// Computes f(X, u), J and Ju by central finite differences with step `h`, independently of
    /// autodiff: a check for Jacobians, not a way to run the filter.
    pub fn process_jacobians_fd(
        &self,
        u: &<F::Model as Model<NX, NU, NP>>::Input,
        dt: f64,
        h: f64,
    ) -> ProcessJacobians<N, NU> {
        let u = u.to_vector();
        let angles = <F::Augmented as NamedVector<N>>::ANGLES;
        let f = |x: &SVector<f64, N>, u: &SVector<f64, NU>| self.augmented_process(x, u, dt, identity);
        let mean = f(&self.x, &u);
        let state = central_difference(&self.x, h, &angles, |x| f(x, &u));
        let input = central_difference(&u, h, &angles, |u| f(&self.x, u));
        ProcessJacobians { mean, state, input }
    }

    /// Computes h(X) and H for observation `O` by central finite differences with step `h`.
    pub fn observation_jacobian_fd<O, const NZ: usize, const ND: usize>(
        &self,
        data: &O::Data,
        h: f64,
    ) -> (SVector<f64, NZ>, SMatrix<f64, NZ, N>)
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        let d = data.to_vector();
        let g = |x: &SVector<f64, N>| self.augmented_observation::<O, f64, NZ, ND>(x, &d, identity);
        (g(&self.x), central_difference(&self.x, h, &O::ANGLES, g))
    }

    /// Stores a step's result after checking it. A P that rounding made indefinite (it happens
    /// when a direction gets no process noise and its variance shrinks towards zero) is repaired by
    /// raising its eigenvalues to a small floor, so P stays positive definite and NEES defined.
    fn commit(&mut self, step: &'static str, x: SVector<f64, N>, p: SMatrix<f64, N, N>) -> Result<(), EstimatorError> {
        // The ordinary step stores directly; the rare rest is `committed`'s.
        if ordinary(&x, &p) {
            self.x = x;
            self.p = p;
            return Ok(());
        }
        let names = <F::Augmented as NamedVector<N>>::NAMES;
        let (p, repaired) = committed(step, &x, p, &names, &names)?;
        self.x = x;
        self.p = p;
        self.repairs += u64::from(repaired);
        Ok(())
    }

    /// Validates a measurement and linearises h at the estimate: everything an update needs
    /// before it decides to correct. Changes nothing. `std` is valid: the filter's own noise was
    /// checked by `new`, a caller's by `update_with_noise`.
    fn linearise<O, const NZ: usize, const ND: usize>(
        &self,
        z: &O,
        data: &O::Data,
        std: &O,
    ) -> Result<Linearised<N, NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        linearise_measurement(&self.p, z, data, std, || self.observation_jacobian::<O, NZ, ND>(data))
    }
}

impl<F, const NX: usize, const NU: usize, const NP: usize, const N: usize> KalmanFilter<NX, NU, NP, N, N>
    for Ekf<F, NX, NU, NP, N>
where
    F: Filter<NX, NU, NP, N>,
{
    const NAME: &'static str = F::NAME;
    type Model = F::Model;
    type Estimate = F::Augmented;
    type Tangent = F::Augmented;
    const ESTIMATED: &'static [usize] = F::ESTIMATED;
    const CHART: Chart<N, N> = Chart::new(&[], &<F::Augmented as NamedVector<N>>::ANGLES);

    /// X = f(X, u), P = J P J' + Ju Qu Ju' + Q, angles wrapped.
    fn predict(&mut self, u: &<F::Model as Model<NX, NU, NP>>::Input, dt: f64) -> Result<(), EstimatorError> {
        let u = u.to_vector();
        check_step(dt, &u, &<<F::Model as Model<NX, NU, NP>>::Input as NamedVector<NU>>::NAMES)?;
        let input_factor = self.step_noise.input_factor(dt);
        let jac = self.process_jacobians_vec(&u, dt, input_factor.is_some());
        let mut p = covariance::propagate(&self.p, &jac.state, &Self::MOVING);
        self.step_noise.add_to(&mut p, &jac.state, &jac.input, input_factor, dt, &Self::MOVING);
        let mut x = jac.mean;
        wrap_angles(&mut x, &<F::Augmented as NamedVector<N>>::ANGLES);
        self.commit("predict", x, p)
    }

    fn transition_jacobian(&self, u: &<F::Model as Model<NX, NU, NP>>::Input, dt: f64) -> SMatrix<f64, N, N> {
        self.process_jacobians_vec(&u.to_vector(), dt, false).state
    }

    /// From the source [`Ekf::jacobians`] names.
    fn observation_jacobian<O, const NZ: usize, const ND: usize>(
        &self,
        data: &O::Data,
    ) -> (SVector<f64, NZ>, SMatrix<f64, NZ, N>)
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        let d = data.to_vector();
        #[cfg(feature = "std")]
        if self.jacobians == Jacobians::DualNumbers {
            use crate::autodiff::constant;
            use num_dual::{DualSVec64, jacobian};
            return jacobian(
                |x: SVector<DualSVec64<N>, N>| self.augmented_observation::<O, _, NZ, ND>(&x, &d, constant),
                &self.x,
            );
        }
        let (xs, p) = self.split(&self.x, identity);
        let l = O::linearise(&xs, &p, &d, &Self::ESTIMATED_MASK);
        let mut h = SMatrix::<f64, NZ, N>::zeros();
        h.fixed_columns_mut::<NX>(0).copy_from(&l.state);
        for (j, &k) in F::ESTIMATED.iter().enumerate() {
            let slope = Self::transform(NX + j).slope(self.x[NX + j]);
            h.set_column(NX + j, &(l.params.column(k) * slope));
        }
        (l.value, h)
    }

    fn innovation<O, const NZ: usize, const ND: usize>(
        &self,
        z: &O,
        data: &O::Data,
    ) -> Result<Innovation<NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND, Noise = <F::Model as Model<NX, NU, NP>>::Noise>,
    {
        self.linearise(z, data, &O::noise_std(&self.noise)).map(|l| l.innovation)
    }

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
        let linearised = self.linearise(z, data, std)?;
        let innovation = linearised.innovation;
        check_gate(O::NAME, &innovation, gate)?;
        let (dx, p) = linearised.correction(&self.p);
        // The chart's boxplus for plain and angle slots, written as a vector add: the update's hot
        // path has no rotation to look for.
        let mut x = self.x + dx;
        wrap_angles(&mut x, &<F::Augmented as NamedVector<N>>::ANGLES);
        self.commit("update", x, p)?;
        Ok(innovation)
    }

    /// The augmented mean X, in the order of [`Filter::Augmented`], in the filter's own coordinates
    /// (theta for a `#[positive]` or `#[bounded]` parameter; [`estimate`](Self::estimate) gives k).
    fn mean(&self) -> &SVector<f64, N> {
        &self.x
    }

    fn covariance(&self) -> &SMatrix<f64, N, N> {
        &self.p
    }

    fn noise(&self) -> &<F::Model as Model<NX, NU, NP>>::Noise {
        &self.noise
    }

    fn estimate(&self) -> F::Augmented {
        F::Augmented::from_vector(&self.external(&self.x))
    }

    /// The square roots of diag(P); for a transformed parameter, in its own units
    /// ([`Transform::std_to_external`]: the lognormal's for `#[positive]`, the delta method for
    /// `#[bounded]`).
    fn std(&self) -> F::Augmented {
        let sd = self.p.diagonal().map(crate::math::sqrt);
        F::Augmented::from_vector(&SVector::from_fn(|i, _| Self::transform(i).std_to_external(self.x[i], sd[i])))
    }

    fn param(&self) -> <F::Model as Model<NX, NU, NP>>::Params {
        NamedVector::from_vector(&self.full_params(&self.x, identity))
    }

    /// Angles wrapped; a `#[positive]` or `#[bounded]` value outside its domain is refused.
    fn set_estimate(&mut self, estimate: &F::Augmented) -> Result<(), EstimatorError> {
        let mut x = estimate.to_vector();
        check_finite(&x, &<F::Augmented as NamedVector<N>>::NAMES, |name, _| EstimatorError::InvalidInit {
            field: "mean",
            name,
            reason: "not finite",
        })?;
        wrap_angles(&mut x, &<F::Augmented as NamedVector<N>>::ANGLES);
        for i in 0..N {
            let t = Self::transform(i);
            if let Some(reason) = t.outside(x[i]) {
                return Err(EstimatorError::InvalidInit {
                    field: "mean",
                    name: <F::Augmented as NamedVector<N>>::NAMES[i],
                    reason,
                });
            }
            x[i] = t.to_internal(x[i]);
        }
        self.x = x;
        Ok(())
    }

    fn retract(&mut self, d: &SVector<f64, N>) -> Result<(), EstimatorError> {
        self.x = retracted(&Self::CHART, &self.x, d, &<F::Augmented as NamedVector<N>>::NAMES)?;
        Ok(())
    }

    fn set_covariance(&mut self, p: SMatrix<f64, N, N>) -> Result<(), EstimatorError> {
        self.p = checked_covariance(&p, &<F::Augmented as NamedVector<N>>::NAMES, F::NAME)?;
        Ok(())
    }

    fn set_known_params(&mut self, params: <F::Model as Model<NX, NU, NP>>::Params) -> Result<(), EstimatorError> {
        self.params = checked_params::<F::Model, NX, NU, NP>(&params)?;
        Ok(())
    }

    fn inflate_covariance(&mut self, factor: &F::Augmented) -> Result<(), EstimatorError> {
        let p = inflated(&self.p, &factor.to_vector(), &<F::Augmented as NamedVector<N>>::NAMES)?;
        self.commit("inflate_covariance", self.x, p)
    }

    fn covariance_repairs(&self) -> u64 {
        self.repairs
    }

    fn tangent_error(&self, truth: &F::Augmented) -> SVector<f64, N> {
        // In the filter's own coordinates: a transformed parameter's truth goes through its map.
        let t = truth.to_vector();
        let internal = SVector::<f64, N>::from_fn(|i, _| Self::transform(i).to_internal(t[i]));
        Self::CHART.boxminus(&internal, &self.x)
    }
}
