//! The augmented Extended Kalman Filter, one for every model: plain components, angles,
//! `#[positive]` and `#[bounded]` parameters and unit quaternions are slots of its [`Chart`].
//!
//! The mean X = [x; p_e] has `M` components (each quaternion four, whole); the covariance lives on
//! the tangent space, `N` degrees of freedom (each rotation three, the rotation vector of the error
//! about the body axes, see [`crate::rotation`]). Without rotations M = N and the chart is the
//! identity, which the filter's const parameters let the compiler see: the Euclidean step is the
//! plain EKF's arithmetic, with no chart pass. With rotations, the model's Jacobians, taken in the
//! mean's components, are composed with the chart's derivatives: J = D Jm E, Ju = D Jum, H = Hm E,
//! with E the derivative of the retraction at the mean and D that of normalising and lifting the
//! predicted mean; an update moves the mean through the exponential map and resets P with the right
//! Jacobian of the correction. A transformed parameter is held as theta (ln k, or a logit) whatever
//! the other slots are, its Jacobian columns taken by the chain rule.
//!
//! Every call validates first and commits last, so a rejected call leaves the mean and covariance
//! bit-for-bit as they were.
//!
//! This file is the extended filter's predict and update, which every kind shares where it can;
//! beside it: the kinds (`kind.rs`), the iterated update (`iterated.rs`), the unscented predict and
//! update (`unscented.rs`), the trust region on transformed parameters (`trust.rs`), construction
//! and the finite-difference checks (`construct.rs`), and the [`KalmanFilter`](crate::KalmanFilter)
//! implementation (`kalman_filter.rs`).

use crate::angle::wrap_angles;
use crate::chart::{Chart, Slot};
use crate::covariance;
use crate::error::EstimatorError;
pub use crate::filter::Init;
pub use crate::kernel::Innovation;
use crate::kernel::{Linearised, check_gate, committed, estimated_mask, linearise_measurement, ordinary};
use crate::model::{Filter, Model, ModelScalar, NamedVector, Observation, Transform};
use crate::noise::StepNoise;
use crate::scalar::KernelScalar;
use crate::validation::check_step;
use core::convert::identity;
use core::marker::PhantomData;
use nalgebra::{SMatrix, SVector};

mod consider;
mod construct;
mod iterated;
mod kalman_filter;
mod kind;
mod trust;
mod unscented;

pub use kind::{FilterKind, Jacobians, SigmaPoints};

/// The Jacobians of one prediction step on the tangent space, for inspection and tests, in the
/// filter's scalar `S`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcessJacobians<const M: usize, const N: usize, const NU: usize, S = f64> {
    /// The predicted mean f(X, u): quaternions normalised, angles not yet wrapped.
    pub mean: SVector<S, M>,
    /// J = d (f(X (+) d) (-) f(X)) / d d (df/dX without rotations).
    pub state: SMatrix<S, N, N>,
    /// Ju = d (f(X, u + w) (-) f(X, u)) / d w.
    pub input: SMatrix<S, N, NU>,
}

/// An Extended Kalman Filter over the mean X = [x; p_e] (`M` components) of filter `F`, with its
/// covariance on the tangent space (`N` degrees of freedom; `N` = `M` without rotations).
///
/// Users name it through the alias `model!` generates (`BiasEkf`), never with its const parameters.
/// Its scalar `S` is `f64`; the batch fit runs the same filter in dual numbers of its unknowns
/// ([`KernelScalar`]), and only the `f64` filter is a [`KalmanFilter`](crate::KalmanFilter).
///
/// # Example
///
/// A cart read by a position sensor: the update pulls the position towards the reading and
/// shrinks its sigma; a reading the filter cannot use is refused and changes nothing.
///
/// ```
/// use estimator_core::{InputNoise, KalmanFilter, ProcessNoise};
///
/// estimator_core::model! {
///     pub model Cart {
///         states { p, v }
///         inputs { a }
///         process(dt) {
///             p = p + dt * v;
///             v = v + dt * a;
///         }
///         observation Position() { reading = p; }
///         filter CartEkf estimates {}
///     }
/// }
/// # fn unused() -> CartEkf {
/// #     CartEkf::new(CartEkfInit {
/// #         mean: CartEkfAugmented { p: 0.0, v: 1.0 },
/// #         std: CartEkfAugmented { p: 0.1, v: 0.1 },
/// #         process_noise: estimator_core::ProcessNoise::default(),
/// #         input_noise: estimator_core::InputNoise::Density(CartInput { a: 0.1 }),
/// #         params: CartParams {},
/// #         measurement_noise: CartNoise { position: Position { reading: 0.05 } },
/// #     })
/// #     .expect("valid")
/// # }
/// let mut ekf = CartEkf::new(CartEkfInit {
///     mean: CartEkfAugmented { p: 0.0, v: 1.0 },
///     std: CartEkfAugmented { p: 0.1, v: 0.1 },
///     process_noise: ProcessNoise::default(),
///     input_noise: InputNoise::Density(CartInput { a: 0.1 }),
///     params: CartParams {},
///     measurement_noise: CartNoise { position: Position { reading: 0.05 } },
/// })?;
/// ekf.predict(&CartInput { a: 0.0 }, 0.1)?;
/// assert!((ekf.estimate().p - 0.1).abs() < 1e-12); // p + dt v
/// let prior = ekf.std().p;
/// let innovation = ekf.update(&Position { reading: 0.2 }, &PositionData {})?;
/// assert!((innovation.residual[0] - 0.1).abs() < 1e-12);
/// assert!(ekf.estimate().p > 0.1 && ekf.std().p < prior);
/// let before = ekf.clone();
/// assert!(ekf.update(&Position { reading: f64::NAN }, &PositionData {}).is_err());
/// assert_eq!(ekf.mean(), before.mean());
/// # Ok::<(), estimator_core::EstimatorError>(())
/// ```
pub struct Ekf<F, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize, S = f64>
where
    F: Filter<NX, NU, NP, M, N>,
    S: KernelScalar,
{
    x: SVector<S, M>,
    p: SMatrix<S, N, N>,
    params: SVector<S, NP>,
    step_noise: StepNoise<N, NU, S>,
    repairs: u64,
    coarse_noise: u64,
    trust_cuts: u64,
    /// The tangent components the data never move (consider states, [`with_considered`](Self::with_considered)).
    considered: [bool; N],
    /// The rotations' world axes the data never turn ([`with_considered_world`](Self::with_considered_world)).
    considered_world: [bool; N],
    jacobians: Jacobians,
    kind: FilterKind,
    noise: <F::Model as Model<NX, NU, NP>>::Noise,
    _filter: PhantomData<F>,
}

impl<F, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize, S> Clone
    for Ekf<F, NX, NU, NP, M, N, S>
where
    F: Filter<NX, NU, NP, M, N>,
    S: KernelScalar,
{
    fn clone(&self) -> Self {
        Self { ..*self }
    }
}

impl<F, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize, S> core::fmt::Debug
    for Ekf<F, NX, NU, NP, M, N, S>
where
    F: Filter<NX, NU, NP, M, N>,
    S: KernelScalar,
{
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct(F::NAME).field("x", &self.x).field("P", &self.p).finish_non_exhaustive()
    }
}

/// The init of filter `F`: the mean per component, the rest per degree of freedom.
type InitOf<F, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize> = Init<
    <F as Filter<NX, NU, NP, M, N>>::Augmented,
    <<F as Filter<NX, NU, NP, M, N>>::Model as Model<NX, NU, NP>>::Input,
    <<F as Filter<NX, NU, NP, M, N>>::Model as Model<NX, NU, NP>>::Params,
    <<F as Filter<NX, NU, NP, M, N>>::Model as Model<NX, NU, NP>>::Noise,
    <F as Filter<NX, NU, NP, M, N>>::Tangent,
>;

/// The model's step and its Jacobians in the mean's components, before the chart: the unnormalised
/// f(X, u), Jm = df/dX and Jum = df/du, `K` square (M with rotations, N = M without).
struct MeanJacobians<const M: usize, const K: usize, const NU: usize, S> {
    value: SVector<S, M>,
    state: SMatrix<S, K, K>,
    input: SMatrix<S, K, NU>,
}

/// A matrix of one size read as another of the same size: `M` and `N` are equal without
/// rotations, which the type system does not know.
#[cfg(feature = "std")]
fn same_size<S: KernelScalar, const R: usize, const C: usize, const R2: usize, const C2: usize>(
    a: &SMatrix<S, R, C>,
) -> SMatrix<S, R2, C2> {
    debug_assert!(R == R2 && C == C2);
    SMatrix::from_fn(|i, j| a[(i, j)])
}

impl<F, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize, S>
    Ekf<F, NX, NU, NP, M, N, S>
where
    F: Filter<NX, NU, NP, M, N>,
    S: KernelScalar,
{
    const CONSISTENT: () = {
        assert!(M == NX + F::ESTIMATED.len(), "mean dimension mismatch");
        assert!(N + <F::Model as Model<NX, NU, NP>>::ROTATIONS.len() == M, "tangent dimension mismatch");
    };

    /// Whether any slot is a rotation: a constant, so each filter compiles one path.
    const ROTATING: bool = !<F::Model as Model<NX, NU, NP>>::ROTATIONS.is_empty();

    /// The chart of the mean: its rotations and angles.
    const CHART: Chart<M, N> =
        Chart::new(<F::Model as Model<NX, NU, NP>>::ROTATIONS, &<F::Augmented as NamedVector<M>>::ANGLES);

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

    /// How mean component `i` is held (`#[positive]`, `#[bounded]`, or as it is).
    fn transform(i: usize) -> Transform {
        F::TRANSFORMS.get(i).copied().unwrap_or(Transform::Identity)
    }

    /// The full parameter vector, with the estimated parameters taken from the mean (mapped back
    /// to their own units) and the others made scalars by `constant`.
    fn full_params<D: ModelScalar>(&self, x: &SVector<D, M>, constant: impl Fn(S) -> D) -> SVector<D, NP> {
        let mut p = self.params.map(constant);
        for (j, &k) in F::ESTIMATED.iter().enumerate() {
            p[k] = Self::transform(NX + j).to_external(x[NX + j]);
        }
        p
    }

    /// Splits a mean into the model's states and its full parameter vector.
    fn split<D: ModelScalar>(&self, x: &SVector<D, M>, constant: impl Fn(S) -> D) -> (SVector<D, NX>, SVector<D, NP>) {
        (x.fixed_rows::<NX>(0).into_owned(), self.full_params(x, constant))
    }

    /// The augmented step in the mean's components: the states move by f, the estimated
    /// parameters stay. Quaternions are left as f gives them, not yet normalised.
    fn augmented_process<D: ModelScalar>(
        &self,
        x: &SVector<D, M>,
        u: &SVector<D, NU>,
        dt: f64,
        constant: impl Fn(S) -> D,
    ) -> SVector<D, M> {
        let (xs, p) = self.split(x, constant);
        let next = <F::Model as Model<NX, NU, NP>>::process(&xs, u, &p, dt);
        let mut out = *x;
        out.fixed_rows_mut::<NX>(0).copy_from(&next);
        out
    }

    fn augmented_observation<O, D, const NZ: usize, const ND: usize>(
        &self,
        x: &SVector<D, M>,
        data: &SVector<f64, ND>,
        constant: impl Fn(S) -> D,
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

    /// The filter, of kind `kind` from now on ([`FilterKind::ITERATED`] for the iterated EKF,
    /// [`FilterKind::UNSCENTED`] for the sigma-point filter). Returns
    /// [`EstimatorError::InvalidKind`] for an iterated update with no iteration or a tolerance that
    /// is not finite and positive, or sigma points with alpha outside (0, 1], N + kappa not
    /// positive or a weight not finite.
    pub fn with_kind(mut self, kind: FilterKind) -> Result<Self, EstimatorError> {
        let invalid = |reason| Err(EstimatorError::InvalidKind { reason });
        match kind {
            FilterKind::Iterated { max_iterations: 0, .. } => {
                return invalid("an iterated update needs at least one iteration");
            }
            FilterKind::Iterated { tolerance, .. } if !(tolerance.is_finite() && tolerance > 0.0) => {
                return invalid("the tolerance must be finite and positive");
            }
            FilterKind::Unscented(points) => {
                if !(points.alpha > 0.0 && points.alpha <= 1.0) {
                    return invalid("the sigma points' alpha must be in (0, 1]");
                }
                let spread = N as f64 + points.kappa;
                if spread.is_nan() || spread <= 0.0 {
                    return invalid("the sigma points' N + kappa must be positive");
                }
                let (c, wc, wi) = points.weights(N);
                if ![c, wc, wi].iter().all(|w| w.is_finite()) {
                    return invalid("the sigma points' weights are not finite");
                }
            }
            _ => {}
        }
        self.kind = kind;
        Ok(self)
    }

    /// The filter's kind.
    pub fn kind(&self) -> FilterKind {
        self.kind
    }

    /// Computes f(X, u), J and Ju on the tangent space at the current estimate, from the source
    /// [`jacobians`](Self::jacobians) names, composed with the chart's.
    pub fn process_jacobians(
        &self,
        u: &<F::Model as Model<NX, NU, NP>>::Input,
        dt: f64,
    ) -> ProcessJacobians<M, N, NU, S> {
        self.linearise_step(&u.to_vector(), dt, true)
    }

    /// The predicted mean and J, Ju on the tangent space. Without rotations the model's blocks are
    /// placed straight into the N x N matrices; with them, in the mean's components first, then
    /// composed with the chart's derivatives.
    #[inline(always)]
    fn linearise_step(&self, u: &SVector<f64, NU>, dt: f64, with_input: bool) -> ProcessJacobians<M, N, NU, S> {
        if !Self::ROTATING {
            let l = self.mean_jacobians::<N>(u, dt, with_input);
            return ProcessJacobians { mean: l.value, state: l.state, input: l.input };
        }
        let l = self.mean_jacobians::<M>(u, dt, with_input);
        // A quaternion the step sent to zero or beyond f64 has no direction: normalising and
        // lifting it give NaN, and the predict refuses the step.
        let (state, input) = Self::CHART.lifted(&l.value, &Self::CHART.times_retraction(&l.state, &self.x), &l.input);
        ProcessJacobians { mean: Self::CHART.normalise(&l.value), state, input }
    }

    /// f(X, u), Jm and Jum in the mean's components, from the source `jacobians` names: the
    /// model's generated code where the scalar has it (`f64`), dual numbers otherwise.
    #[inline(always)]
    fn mean_jacobians<const K: usize>(
        &self,
        u: &SVector<f64, NU>,
        dt: f64,
        with_input: bool,
    ) -> MeanJacobians<M, K, NU, S> {
        let (xs, p) = self.split(&self.x, identity);
        let generated = match self.jacobians {
            Jacobians::Generated => {
                S::generated_process::<F::Model, NX, NU, NP>(&xs, u, &p, dt, with_input, &Self::ESTIMATED_MASK)
            }
            #[cfg(feature = "std")]
            Jacobians::Autodiff => None,
        };
        let Some(l) = generated else {
            return self.mean_jacobians_dual(u, dt, with_input);
        };
        // The model's blocks placed in the augmented matrices: estimated parameters stay, so
        // their rows are the identity's.
        let mut value = self.x;
        value.fixed_rows_mut::<NX>(0).copy_from(&l.value);
        let mut state = SMatrix::<S, K, K>::identity();
        state.fixed_view_mut::<NX, NX>(0, 0).copy_from(&l.state);
        // By the chain rule, a transformed parameter's column is df/dk dk/dtheta.
        for (j, &k) in F::ESTIMATED.iter().enumerate() {
            let slope = Self::transform(NX + j).slope_of(self.x[NX + j]);
            state.fixed_view_mut::<NX, 1>(0, NX + j).copy_from(&(l.params.column(k) * slope));
        }
        let mut input = SMatrix::<S, K, NU>::zeros();
        input.fixed_rows_mut::<NX>(0).copy_from(&l.input);
        MeanJacobians { value, state, input }
    }

    /// The augmented process differentiated whole, independently of the block placement above:
    /// one pass of dual numbers over the mean, one over the inputs, nested over the filter's
    /// scalar (itself dual numbers in a batch fit).
    #[cfg(feature = "std")]
    fn mean_jacobians_dual<const K: usize>(
        &self,
        u: &SVector<f64, NU>,
        dt: f64,
        with_input: bool,
    ) -> MeanJacobians<M, K, NU, S> {
        use crate::autodiff::constant_of;
        use nalgebra::Const;
        use num_dual::{DualVec, jacobian};
        let lift = |v: f64| constant_of::<S, M>(S::from(v));
        let (value, state) = jacobian(
            |x: SVector<DualVec<S, Const<M>>, M>| self.augmented_process(&x, &u.map(lift), dt, constant_of::<S, M>),
            &self.x,
        );
        let input = if with_input {
            jacobian(
                |w: SVector<DualVec<S, Const<NU>>, NU>| {
                    self.augmented_process(&self.x.map(constant_of::<S, NU>), &w, dt, constant_of::<S, NU>)
                },
                &u.map(S::from),
            )
            .1
        } else {
            SMatrix::zeros()
        };
        MeanJacobians { value, state: same_size(&state), input: same_size(&input) }
    }

    /// Without `std` the only scalar is `f64`, which has its generated Jacobians: never reached.
    #[cfg(not(feature = "std"))]
    fn mean_jacobians_dual<const K: usize>(&self, _: &SVector<f64, NU>, _: f64, _: bool) -> MeanJacobians<M, K, NU, S> {
        let nan = S::from(f64::NAN);
        MeanJacobians { value: self.x.map(|_| nan), state: SMatrix::repeat(nan), input: SMatrix::repeat(nan) }
    }

    /// How many steps took their density noise to first order because the exact series could
    /// not be summed (a step as long as the model's time constants, |J - I| near or beyond 1;
    /// [`crate::noise`]). Such a step's noise is the earlier approximation, not step-invariant:
    /// predict in shorter steps (the replay's `max_step`) to avoid it.
    pub fn coarse_noise_steps(&self) -> u64 {
        self.coarse_noise
    }

    /// Stores a step's result after checking it. A P that rounding made indefinite (it happens
    /// when a direction gets no process noise and its variance shrinks towards zero) is repaired by
    /// raising its eigenvalues to a small floor, so P stays positive definite and NEES defined.
    fn commit(&mut self, step: &'static str, x: SVector<S, M>, p: SMatrix<S, N, N>) -> Result<(), EstimatorError> {
        // The ordinary step stores directly; the rare rest is `committed`'s.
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

    /// Validates a measurement and linearises h at the estimate: everything an update needs
    /// before it decides to correct. Changes nothing. `std` is valid: the filter's own noise was
    /// checked by `new`, a caller's by `update_with_noise`.
    #[inline(always)]
    fn linearise<O, const NZ: usize, const ND: usize>(
        &self,
        z: &O,
        data: &O::Data,
        std: &SVector<S, NZ>,
    ) -> Result<Linearised<N, NZ, S>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        linearise_measurement(
            &self.p,
            z,
            data,
            std,
            #[inline(always)]
            |d| self.tangent_observation_jacobian::<O, NZ, ND>(d),
        )
    }

    /// h(X) and Hm = dh/dX in the mean's components, `K` wide, from the source `jacobians` names.
    #[inline(always)]
    fn mean_observation_jacobian<O, const NZ: usize, const ND: usize, const K: usize>(
        &self,
        d: &SVector<f64, ND>,
    ) -> (SVector<S, NZ>, SMatrix<S, NZ, K>)
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        let (xs, p) = self.split(&self.x, identity);
        let generated = match self.jacobians {
            Jacobians::Generated => S::generated_observation::<O, NX, NP, NZ, ND>(&xs, &p, d, &Self::ESTIMATED_MASK),
            #[cfg(feature = "std")]
            Jacobians::Autodiff => None,
        };
        let Some(l) = generated else {
            return self.mean_observation_jacobian_dual::<O, NZ, ND, K>(d);
        };
        let mut hm = SMatrix::<S, NZ, K>::zeros();
        hm.fixed_columns_mut::<NX>(0).copy_from(&l.state);
        for (j, &k) in F::ESTIMATED.iter().enumerate() {
            let slope = Self::transform(NX + j).slope_of(self.x[NX + j]);
            hm.set_column(NX + j, &(l.params.column(k) * slope));
        }
        (l.value, hm)
    }

    /// h(X) and Hm by one pass of dual numbers through the augmented observation.
    #[cfg(feature = "std")]
    fn mean_observation_jacobian_dual<O, const NZ: usize, const ND: usize, const K: usize>(
        &self,
        d: &SVector<f64, ND>,
    ) -> (SVector<S, NZ>, SMatrix<S, NZ, K>)
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        use crate::autodiff::constant_of;
        use num_dual::{DualVec, jacobian};
        let (h, hm) = jacobian(
            |x: SVector<DualVec<S, nalgebra::Const<M>>, M>| {
                self.augmented_observation::<O, _, NZ, ND>(&x, d, constant_of::<S, M>)
            },
            &self.x,
        );
        (h, same_size(&hm))
    }

    /// Without `std` the only scalar is `f64`, which has its generated Jacobians: never reached.
    #[cfg(not(feature = "std"))]
    #[allow(clippy::extra_unused_type_parameters)] // the std version's signature
    fn mean_observation_jacobian_dual<O, const NZ: usize, const ND: usize, const K: usize>(
        &self,
        _: &SVector<f64, ND>,
    ) -> (SVector<S, NZ>, SMatrix<S, NZ, K>)
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        let nan = S::from(f64::NAN);
        (SVector::repeat(nan), SMatrix::repeat(nan))
    }

    /// h(X) and H on the tangent space: the mean's Jacobian composed with the chart's retraction.
    #[inline(always)]
    fn tangent_observation_jacobian<O, const NZ: usize, const ND: usize>(
        &self,
        data: &O::Data,
    ) -> (SVector<S, NZ>, SMatrix<S, NZ, N>)
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        let d = data.to_vector();
        if !Self::ROTATING {
            return self.mean_observation_jacobian::<O, NZ, ND, N>(&d);
        }
        let (h, hm) = self.mean_observation_jacobian::<O, NZ, ND, M>(&d);
        (h, Self::CHART.times_retraction(&hm, &self.x))
    }

    /// The prediction: X = f(X, u) with every quaternion normalised and angles wrapped,
    /// P = J P J' + the step's noise on the tangent space. What [`KalmanFilter::predict`] runs.
    pub(crate) fn step(&mut self, u: &SVector<f64, NU>, dt: f64) -> Result<(), EstimatorError> {
        if let FilterKind::Unscented(points) = self.kind {
            return self.step_unscented(u, dt, points);
        }
        check_step(dt, u, &<<F::Model as Model<NX, NU, NP>>::Input as NamedVector<NU>>::NAMES)?;
        let input_factor = self.step_noise.input_factor(dt);
        let jac = self.linearise_step(u, dt, input_factor.is_some());
        let p = covariance::propagate(&self.p, &jac.state, &Self::MOVING);
        self.finish_step(&jac, jac.mean, p, input_factor, dt)
    }

    /// A prediction's end: the step's noise added to `p` through J, angles wrapped, the result
    /// checked and stored.
    #[inline(always)]
    fn finish_step(
        &mut self,
        jac: &ProcessJacobians<M, N, NU, S>,
        mut x: SVector<S, M>,
        mut p: SMatrix<S, N, N>,
        input_factor: Option<f64>,
        dt: f64,
    ) -> Result<(), EstimatorError> {
        let summed = self.step_noise.add_to(
            &mut p,
            &jac.state,
            &jac.input,
            input_factor,
            dt,
            &Self::MOVING,
            <F::Model as Model<NX, NU, NP>>::STEP,
        );
        wrap_angles(&mut x, &<F::Augmented as NamedVector<M>>::ANGLES);
        self.commit("predict", x, p)?;
        self.coarse_noise += u64::from(!summed);
        Ok(())
    }

    /// The update with measurement standard deviations `std`: the correction K r moves the mean
    /// through the chart; with rotations, P is reset to the error about the new mean. Returns the
    /// innovation and ln det S / 2 (from the factor the update took). What
    /// [`KalmanFilter::fuse`] runs.
    pub(crate) fn correct<O, const NZ: usize, const ND: usize>(
        &mut self,
        z: &O,
        data: &O::Data,
        std: &SVector<S, NZ>,
        gate: Option<f64>,
    ) -> Result<(Innovation<NZ, S>, S), EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        if !matches!(self.kind, FilterKind::Extended) {
            return self.correct_other(z, data, std, gate);
        }
        self.correct_extended(z, data, std, gate)
    }

    /// [`correct`](Self::correct) for the extended filter.
    #[inline(always)]
    fn correct_extended<O, const NZ: usize, const ND: usize>(
        &mut self,
        z: &O,
        data: &O::Data,
        std: &SVector<S, NZ>,
        gate: Option<f64>,
    ) -> Result<(Innovation<NZ, S>, S), EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        let linearised = self.linearise(z, data, std)?;
        let innovation = linearised.innovation;
        check_gate(O::NAME, &innovation, gate)?;
        let half_ln_det = linearised.half_ln_det();
        let (dx, p) = linearised.correction(&self.p);
        self.commit_correction(dx, p)?;
        Ok((innovation, half_ln_det))
    }

    /// [`correct`](Self::correct) for the iterated and the unscented filter.
    // Out of line: the extended filter's update stays small enough to inline.
    #[cold]
    #[inline(never)]
    fn correct_other<O, const NZ: usize, const ND: usize>(
        &mut self,
        z: &O,
        data: &O::Data,
        std: &SVector<S, NZ>,
        gate: Option<f64>,
    ) -> Result<(Innovation<NZ, S>, S), EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        if let FilterKind::Unscented(points) = self.kind {
            let (innovation, half_ln_det, dx, p) = self.unscented_correction(z, data, std, gate, points)?;
            return self.commit_correction(dx, p).map(|()| (innovation, half_ln_det));
        }
        let linearised = self.linearise(z, data, std)?;
        let innovation = linearised.innovation;
        check_gate(O::NAME, &innovation, gate)?;
        let half_ln_det = linearised.half_ln_det();
        let (dx, p) = match self.kind {
            FilterKind::Iterated { max_iterations, tolerance } => {
                self.iterate(z, data, std, linearised, max_iterations, tolerance)
            }
            _ => linearised.correction(&self.p),
        };
        self.commit_correction(dx, p)?;
        Ok((innovation, half_ln_det))
    }

    /// Moves the mean by the correction `dx` through the chart and stores P; with rotations, P is
    /// reset to the error about the new mean. A correction that would move a transformed
    /// parameter's theta by more than half its sigma is cut back to that ([`trusted`](Self::trusted)).
    #[inline(always)]
    fn commit_correction(&mut self, dx: SVector<S, N>, p: SMatrix<S, N, N>) -> Result<(), EstimatorError> {
        let (dx, p, cut) = self.trusted(dx, p);
        if !Self::ROTATING {
            // The chart's boxplus without rotations, written as a vector add with the angles
            // wrapped: the update's hot path has no rotation to look for.
            let mut x = self.x;
            let mut moved = x.fixed_rows_mut::<N>(0);
            moved += &dx;
            wrap_angles(&mut x, &<F::Augmented as NamedVector<M>>::ANGLES);
            self.commit("update", x, p)?;
        } else {
            let x = Self::CHART.boxplus(&self.x, &dx);
            let p = Self::CHART.reset_covariance(&dx, &p);
            self.commit("update", x, p)?;
        }
        self.trust_cuts += u64::from(cut);
        Ok(())
    }

    /// The mean moved by `d` on the tangent space: X (+) d, angles wrapped.
    fn moved(&self, d: &SVector<S, N>) -> SVector<S, M> {
        if Self::ROTATING {
            return Self::CHART.boxplus(&self.x, d);
        }
        let mut x = self.x;
        let mut moved = x.fixed_rows_mut::<N>(0);
        moved += d;
        wrap_angles(&mut x, &<F::Augmented as NamedVector<M>>::ANGLES);
        x
    }
}
