//! The error-state (multiplicative) EKF, for models with unit-quaternion states.
//!
//! The mean holds every quaternion whole; the covariance lives on the tangent space, three
//! components per rotation (the rotation vector of the error about the body axes, see
//! [`crate::rotation`]). The model's generated Jacobians, taken in quaternion components, are
//! composed with the chart's derivatives: J = D Jm E, Ju = D Jum, H = Hm E, with E the derivative
//! of the retraction at the mean and D that of normalising and lifting the predicted mean. An update
//! moves the mean through the exponential map and resets P with the right Jacobian of the
//! correction. Everything else (validation, the Joseph form, the density noise, the repair of P,
//! bit-for-bit rejection) is the kernel's, shared with the [`Ekf`](crate::Ekf).

use crate::angle::wrap_angles;
use crate::chart::{Chart, Slot};
use crate::covariance;
use crate::covariance::{diagonal_covariance, symmetrise};
use crate::error::EstimatorError;
use crate::filter::Init;
use crate::filter::KalmanFilter;
use crate::kernel::Innovation;
use crate::kernel::{
    central_difference, check_gate, checked_init, checked_params, committed, estimated_mask, linearise_measurement,
    ordinary, retracted,
};
use crate::model::{ErrorStateFilter, Model, NamedVector, Observation};
use crate::noise::StepNoise;
use crate::validation::{check_finite, check_step, checked_covariance, inflated};
use core::marker::PhantomData;
use nalgebra::{SMatrix, SVector};

/// An error-state EKF over the mean X = [x; p_e] (`M` components) with its covariance on the
/// tangent space (`N` degrees of freedom) of filter `F`.
///
/// Users name it through the alias `model!` generates for a model with a `#[rotation]` state.
pub struct ErrorStateEkf<F, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>
where
    F: ErrorStateFilter<NX, NU, NP, M, N>,
{
    x: SVector<f64, M>,
    p: SMatrix<f64, N, N>,
    params: SVector<f64, NP>,
    step_noise: StepNoise<N, NU>,
    repairs: u64,
    noise: <F::Model as Model<NX, NU, NP>>::Noise,
    _filter: PhantomData<F>,
}

impl<F, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize> Clone
    for ErrorStateEkf<F, NX, NU, NP, M, N>
where
    F: ErrorStateFilter<NX, NU, NP, M, N>,
{
    fn clone(&self) -> Self {
        Self { ..*self }
    }
}

impl<F, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize> core::fmt::Debug
    for ErrorStateEkf<F, NX, NU, NP, M, N>
where
    F: ErrorStateFilter<NX, NU, NP, M, N>,
{
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct(F::NAME).field("x", &self.x).field("P", &self.p).finish_non_exhaustive()
    }
}

/// The Jacobians of one prediction step on the tangent space, for inspection and tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TangentJacobians<const M: usize, const N: usize, const NU: usize> {
    /// The predicted mean f(X, u), quaternions normalised.
    pub mean: SVector<f64, M>,
    /// J = d (f(X (+) d) (-) f(X)) / d d.
    pub state: SMatrix<f64, N, N>,
    /// Ju = d (f(X, u + w) (-) f(X, u)) / d w.
    pub input: SMatrix<f64, N, NU>,
}

/// The init of an [`ErrorStateEkf`]: the mean per component, the rest per degree of freedom.
type InitOf<F, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize> = Init<
    <F as ErrorStateFilter<NX, NU, NP, M, N>>::Augmented,
    <<F as ErrorStateFilter<NX, NU, NP, M, N>>::Model as Model<NX, NU, NP>>::Input,
    <<F as ErrorStateFilter<NX, NU, NP, M, N>>::Model as Model<NX, NU, NP>>::Params,
    <<F as ErrorStateFilter<NX, NU, NP, M, N>>::Model as Model<NX, NU, NP>>::Noise,
    <F as ErrorStateFilter<NX, NU, NP, M, N>>::Tangent,
>;

impl<F, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>
    ErrorStateEkf<F, NX, NU, NP, M, N>
where
    F: ErrorStateFilter<NX, NU, NP, M, N>,
{
    const CONSISTENT: () = {
        assert!(M == NX + F::ESTIMATED.len(), "mean dimension mismatch");
        assert!(N + <F::Model as Model<NX, NU, NP>>::ROTATIONS.len() == M, "tangent dimension mismatch");
    };

    /// The tangent components the step moves: the rotations, and the states the model does not
    /// leave still. Estimated parameters stay, so their rows of J are the identity's.
    const MOVING: [bool; N] = {
        let still = <F::Model as Model<NX, NU, NP>>::STILL;
        let slots = Self::CHART.slots();
        let mut moving = [false; N];
        let mut t = 0;
        while t < N {
            moving[t] = match slots[t] {
                Slot::Rotation { .. } => true,
                Slot::Plain { index, .. } => index < NX && !still[index],
            };
            t += 1;
        }
        moving
    };

    /// Which parameters the filter estimates: the only columns of df/dp and dh/dp it needs.
    const ESTIMATED_MASK: [bool; NP] = estimated_mask(F::ESTIMATED);

    /// Creates a filter from named initial values: the mean per component (a quaternion of unit
    /// norm, to 1e-6, normalised exactly here), the standard deviations and the random walk per
    /// degree of freedom.
    ///
    /// Returns [`EstimatorError::InvalidInit`] or [`EstimatorError::InvalidNoise`] as
    /// [`Ekf::new`](crate::Ekf::new) does, and for a quaternion that is not of unit norm.
    pub fn new(init: InitOf<F, NX, NU, NP, M, N>) -> Result<Self, EstimatorError> {
        let () = Self::CONSISTENT;
        let x = Self::checked_mean(&init.mean.to_vector())?;
        let checked = checked_init::<F::Model, F::Tangent, NX, NU, NP, N>(
            init.std,
            init.process_noise,
            init.input_noise,
            init.params,
            &init.noise,
        )?;
        Ok(Self {
            x,
            p: diagonal_covariance(&checked.std),
            params: checked.params,
            step_noise: checked.noise,
            repairs: 0,
            noise: init.noise,
            _filter: PhantomData,
        })
    }

    /// The model's states and its full parameter vector, the estimated ones from the mean.
    fn split(&self, x: &SVector<f64, M>) -> (SVector<f64, NX>, SVector<f64, NP>) {
        let mut p = self.params;
        for (j, &k) in F::ESTIMATED.iter().enumerate() {
            p[k] = x[NX + j];
        }
        (x.fixed_rows::<NX>(0).into_owned(), p)
    }

    /// The augmented step in the mean's components: the states move by f, the estimated
    /// parameters stay. The quaternions are left as f gives them, not yet normalised.
    fn step(&self, x: &SVector<f64, M>, u: &SVector<f64, NU>, dt: f64) -> SVector<f64, M> {
        let (xs, p) = self.split(x);
        let mut out = *x;
        out.fixed_rows_mut::<NX>(0).copy_from(&<F::Model as Model<NX, NU, NP>>::process(&xs, u, &p, dt));
        out
    }

    /// The augmented observation at a mean.
    fn observe<O, const NZ: usize, const ND: usize>(
        &self,
        x: &SVector<f64, M>,
        d: &SVector<f64, ND>,
    ) -> SVector<f64, NZ>
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        let (xs, p) = self.split(x);
        O::observe(&xs, &p, d)
    }

    /// The predicted mean and J, Ju on the tangent space.
    fn linearise_step(&self, u: &SVector<f64, NU>, dt: f64, with_input: bool) -> TangentJacobians<M, N, NU> {
        let (xs, p) = self.split(&self.x);
        let l = <F::Model as Model<NX, NU, NP>>::linearise_process(&xs, u, &p, dt, with_input, &Self::ESTIMATED_MASK);
        let mut raw = self.x;
        raw.fixed_rows_mut::<NX>(0).copy_from(&l.value);
        // Jm in the mean's components: the model's blocks, the identity on the parameters' rows.
        let mut jm = SMatrix::<f64, M, M>::identity();
        jm.fixed_view_mut::<NX, NX>(0, 0).copy_from(&l.state);
        for (j, &k) in F::ESTIMATED.iter().enumerate() {
            jm.fixed_view_mut::<NX, 1>(0, NX + j).copy_from(&l.params.column(k));
        }
        let mut jum = SMatrix::<f64, M, NU>::zeros();
        jum.fixed_rows_mut::<NX>(0).copy_from(&l.input);
        // A quaternion the step sent to zero or beyond f64 has no direction: normalising and
        // lifting it give NaN, and the predict refuses the step.
        let lift = Self::CHART.lift(&raw);
        let mean = Self::CHART.normalise(&raw);
        TangentJacobians { mean, state: lift * jm * Self::CHART.retraction(&self.x), input: lift * jum }
    }

    /// f(X, u) and J, Ju on the tangent space at the current estimate: the model's generated
    /// Jacobians composed with the chart's.
    pub fn process_jacobians(&self, u: &<F::Model as Model<NX, NU, NP>>::Input, dt: f64) -> TangentJacobians<M, N, NU> {
        self.linearise_step(&u.to_vector(), dt, true)
    }

    /// f(X, u), J and Ju by central differences on the manifold, with step `h`: the mean
    /// perturbed through the exponential map, the result lifted by the logarithm. Independent of
    /// the model's Jacobians and of the chart's derivatives: a check, not a way to run the filter.
    pub fn process_jacobians_fd(
        &self,
        u: &<F::Model as Model<NX, NU, NP>>::Input,
        dt: f64,
        h: f64,
    ) -> TangentJacobians<M, N, NU> {
        let u = u.to_vector();
        let centre = self.step(&self.x, &u, dt);
        // Differences of the step on the tangent space: the mean moved by Exp, the result lifted by
        // Log about the centre (angle differences wrapped by `central_difference`).
        let angles = <F::Tangent as NamedVector<N>>::ANGLES;
        let lifted = |y: SVector<f64, M>| Self::CHART.boxminus(&y, &centre);
        let state = central_difference(&SVector::<f64, N>::zeros(), h, &angles, |d| {
            lifted(self.step(&Self::CHART.boxplus(&self.x, d), &u, dt))
        });
        let input = central_difference(&u, h, &angles, |u| lifted(self.step(&self.x, u, dt)));
        TangentJacobians { mean: Self::CHART.normalise(&centre), state, input }
    }

    /// h(X) and H by central differences on the manifold, with step `h`.
    pub fn observation_jacobian_fd<O, const NZ: usize, const ND: usize>(
        &self,
        data: &O::Data,
        h: f64,
    ) -> (SVector<f64, NZ>, SMatrix<f64, NZ, N>)
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        let d = data.to_vector();
        let jac = central_difference(&SVector::<f64, N>::zeros(), h, &O::ANGLES, |e| {
            self.observe::<O, NZ, ND>(&Self::CHART.boxplus(&self.x, e), &d)
        });
        (self.observe::<O, NZ, ND>(&self.x, &d), jac)
    }

    /// Stores a step's result after checking it, repairing a P that rounding made indefinite.
    fn commit(&mut self, step: &'static str, x: SVector<f64, M>, p: SMatrix<f64, N, N>) -> Result<(), EstimatorError> {
        if ordinary(&x, &p) {
            self.x = x;
            self.p = p;
            return Ok(());
        }
        let names = (<F::Augmented as NamedVector<M>>::NAMES, <F::Tangent as NamedVector<N>>::NAMES);
        let (p, repaired) = committed(step, &x, p, &names.0, &names.1)?;
        self.x = x;
        self.p = p;
        self.repairs += u64::from(repaired);
        Ok(())
    }

    /// A mean after `new`'s and `set_estimate`'s checks, quaternions normalised and angles wrapped.
    fn checked_mean(mean: &SVector<f64, M>) -> Result<SVector<f64, M>, EstimatorError> {
        let names = <F::Augmented as NamedVector<M>>::NAMES;
        let invalid = |name, reason| EstimatorError::InvalidInit { field: "mean", name, reason };
        check_finite(mean, &names, |name, _| invalid(name, "not finite"))?;
        if let Some(&s) = <F::Model as Model<NX, NU, NP>>::ROTATIONS
            .iter()
            .find(|&&s| (mean.fixed_rows::<4>(s).norm() - 1.0).abs() > 1e-6)
        {
            return Err(invalid(names[s], "a rotation's quaternion must have unit norm (to 1e-6)"));
        }
        let mut x = Self::CHART.normalise(mean);
        wrap_angles(&mut x, &<F::Augmented as NamedVector<M>>::ANGLES);
        Ok(x)
    }

    /// The error truth (-) X on the tangent space, by name: a rotation's is the rotation vector of
    /// X^-1 truth, in rad about the body axes. Angles wrapped.
    pub fn error(&self, truth: &F::Augmented) -> F::Tangent {
        F::Tangent::from_vector(&self.tangent_error(truth))
    }
}

impl<F, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>
    KalmanFilter<NX, NU, NP, M, N> for ErrorStateEkf<F, NX, NU, NP, M, N>
where
    F: ErrorStateFilter<NX, NU, NP, M, N>,
{
    const NAME: &'static str = F::NAME;
    type Model = F::Model;
    type Estimate = F::Augmented;
    type Tangent = F::Tangent;
    const ESTIMATED: &'static [usize] = F::ESTIMATED;
    const CHART: Chart<M, N> =
        Chart::new(<F::Model as Model<NX, NU, NP>>::ROTATIONS, &<F::Augmented as NamedVector<M>>::ANGLES);

    /// X = f(X, u) with every quaternion normalised, P = J P J' + Ju Qu Ju' + Q on the tangent
    /// space; a step that sends a quaternion to zero is refused.
    fn predict(&mut self, u: &<F::Model as Model<NX, NU, NP>>::Input, dt: f64) -> Result<(), EstimatorError> {
        let u = u.to_vector();
        check_step(dt, &u, &<<F::Model as Model<NX, NU, NP>>::Input as NamedVector<NU>>::NAMES)?;
        let input_factor = self.step_noise.input_factor(dt);
        let jac = self.linearise_step(&u, dt, input_factor.is_some());
        let mut p = covariance::propagate(&self.p, &jac.state, &Self::MOVING);
        self.step_noise.add_to(&mut p, &jac.state, &jac.input, input_factor, dt, &Self::MOVING);
        let mut x = jac.mean;
        wrap_angles(&mut x, &<F::Augmented as NamedVector<M>>::ANGLES);
        self.commit("predict", x, p)
    }

    fn transition_jacobian(&self, u: &<F::Model as Model<NX, NU, NP>>::Input, dt: f64) -> SMatrix<f64, N, N> {
        self.linearise_step(&u.to_vector(), dt, false).state
    }

    fn observation_jacobian<O, const NZ: usize, const ND: usize>(
        &self,
        data: &O::Data,
    ) -> (SVector<f64, NZ>, SMatrix<f64, NZ, N>)
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        let (xs, p) = self.split(&self.x);
        let l = O::linearise(&xs, &p, &data.to_vector(), &Self::ESTIMATED_MASK);
        let mut hm = SMatrix::<f64, NZ, M>::zeros();
        hm.fixed_columns_mut::<NX>(0).copy_from(&l.state);
        for (j, &k) in F::ESTIMATED.iter().enumerate() {
            hm.set_column(NX + j, &l.params.column(k));
        }
        (l.value, hm * Self::CHART.retraction(&self.x))
    }

    fn innovation<O, const NZ: usize, const ND: usize>(
        &self,
        z: &O,
        data: &O::Data,
    ) -> Result<Innovation<NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND, Noise = <F::Model as Model<NX, NU, NP>>::Noise>,
    {
        let std = O::noise_std(&self.noise);
        linearise_measurement(&self.p, z, data, &std, || self.observation_jacobian::<O, NZ, ND>(data))
            .map(|l| l.innovation)
    }

    /// The correction K r moves the mean through the exponential map, and P is reset to the error
    /// about the new mean.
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
        let l = linearise_measurement(&self.p, z, data, std, || self.observation_jacobian::<O, NZ, ND>(data))?;
        check_gate(O::NAME, &l.innovation, gate)?;
        let (dx, p) = l.correction(&self.p);
        let x = Self::CHART.boxplus(&self.x, &dx);
        let g = Self::CHART.reset(&dx);
        let p = symmetrise(&(g * p * g.transpose()));
        self.commit("update", x, p)?;
        Ok(l.innovation)
    }

    /// The mean X, in the order of [`ErrorStateFilter::Augmented`], quaternions whole.
    fn mean(&self) -> &SVector<f64, M> {
        &self.x
    }

    fn covariance(&self) -> &SMatrix<f64, N, N> {
        &self.p
    }

    fn noise(&self) -> &<F::Model as Model<NX, NU, NP>>::Noise {
        &self.noise
    }

    fn estimate(&self) -> F::Augmented {
        F::Augmented::from_vector(&self.x)
    }

    /// The square roots of diag(P); a rotation's are in rad about the body axes.
    fn std(&self) -> F::Tangent {
        F::Tangent::from_vector(&self.p.diagonal().map(crate::math::sqrt))
    }

    fn param(&self) -> <F::Model as Model<NX, NU, NP>>::Params {
        NamedVector::from_vector(&self.split(&self.x).1)
    }

    /// A quaternion not of unit norm (to 1e-6) is refused; angles are wrapped, quaternions
    /// normalised exactly.
    fn set_estimate(&mut self, estimate: &F::Augmented) -> Result<(), EstimatorError> {
        self.x = Self::checked_mean(&estimate.to_vector())?;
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

    fn covariance_repairs(&self) -> u64 {
        self.repairs
    }

    /// A non-finite or zero quaternion gives a NaN rotation error on its axes alone.
    fn tangent_error(&self, truth: &F::Augmented) -> SVector<f64, N> {
        Self::CHART.boxminus(&truth.to_vector(), &self.x)
    }
}
