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

use crate::angle::wrap_angles;
use crate::chart::{Chart, Slot};
use crate::covariance::{self, diagonal_covariance, symmetrise};
use crate::error::EstimatorError;
pub use crate::filter::Init;
use crate::filter::KalmanFilter;
pub use crate::kernel::Innovation;
use crate::kernel::{
    Linearised, central_difference, check_gate, checked_init, checked_params, committed, estimated_mask,
    linearise_measurement, ordinary, retracted, validated_measurement,
};
use crate::model::{Filter, Model, ModelScalar, NamedVector, Observation, Transform};
use crate::noise::StepNoise;
use crate::scalar::KernelScalar;
use crate::validation::{
    FROZEN_PARAMETER, INTERNAL_STD_OVERFLOWS, check_finite, check_step, checked_covariance, inflated, std_problem,
};
use core::convert::identity;
use core::marker::PhantomData;
use nalgebra::{SMatrix, SVector};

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

/// How far, in prior sigmas, one update may move a transformed parameter's theta
/// (`Ekf::trusted`). Measured (the `filter_kinds` example, a friction from k0 = 1e-6 +- 0.1 with
/// the unscented filter): 3 sigma left 20 of 50 runs refused, 1 sigma 5, half a sigma none. A
/// consistent update that would move further is only slowed: its covariance is the one of the
/// shorter step.
const TRUST: f64 = 0.5;

/// The filter's kind: how its predict and update carry the mean and covariance through the
/// model. One filter, one model declaration, one `Init`; the kind is chosen at run time
/// ([`Ekf::with_kind`]), and every tool that takes a [`KalmanFilter`](crate::KalmanFilter) takes
/// every kind.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum FilterKind {
    /// The extended Kalman filter: f and h linearised once, at the estimate.
    #[default]
    Extended,
    /// The iterated EKF: Gauss-Newton on the update's MAP cost
    /// (X (-) X-)' P^-1 (X (-) X-) + (z - h(X))' R^-1 (z - h(X)), h re-linearised at each iterate,
    /// each step halved until the cost falls (so that it cannot diverge, and a step that leaves
    /// h's domain is not taken). It stops after `max_iterations` or at a step that moves no
    /// component by more than `tolerance` of its prior sigma; P is corrected with H at the last
    /// iterate. The gate and the innovation it returns are the first linearisation's. With a P
    /// that is only semi-definite (a component known exactly) the MAP cost is not defined, and the
    /// update is the extended one.
    /// Its predict is the extended one.
    Iterated {
        /// The most Gauss-Newton steps (at least 1).
        max_iterations: u32,
        /// The step, in prior sigmas, below which it stops.
        tolerance: f64,
    },
    /// The unscented (sigma-point) Kalman filter: 2N + 1 points X (+) +-sqrt(N + lambda) L_i
    /// (P = L L') carried through f and h, their spread giving the predicted covariance, S and the
    /// cross-covariance, with the differences taken through the chart (angles wrapped, rotations on
    /// the tangent space, as UKF-M does). The process noise is added as the extended predict adds
    /// it, integrated over the step through J at the mean; P = P - K S K'.
    Unscented(SigmaPoints),
}

impl FilterKind {
    /// The iterated update with 10 iterations at most, stopping at a step of 1e-4 sigma.
    pub const ITERATED: FilterKind = FilterKind::Iterated { max_iterations: 10, tolerance: 1e-4 };
    /// The unscented filter with [`SigmaPoints::default`].
    pub const UNSCENTED: FilterKind = FilterKind::Unscented(SigmaPoints { alpha: 1.0, beta: 2.0, kappa: 0.0 });
}

/// The scaled unscented transform's parameters (Julier, van der Merwe): lambda =
/// alpha^2 (N + kappa) - N; mean weights lambda / (N + lambda) at the centre and 1 / (2 (N +
/// lambda)) at the others, the centre's covariance weight adding 1 - alpha^2 + beta.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SigmaPoints {
    /// The points' spread (0 < alpha <= 1).
    pub alpha: f64,
    /// Prior knowledge of the distribution: 2 is optimal for a Gaussian.
    pub beta: f64,
    /// The secondary scaling (N + kappa > 0).
    pub kappa: f64,
}

impl Default for SigmaPoints {
    /// alpha = 1, beta = 2, kappa = 0: the points at +-sqrt(N) sigma, every weight non-negative
    /// (so the spread is positive semi-definite), and the mean and the variance of a quadratic
    /// of a Gaussian exact.
    fn default() -> Self {
        Self { alpha: 1.0, beta: 2.0, kappa: 0.0 }
    }
}

impl SigmaPoints {
    /// N + lambda, and the weights: the centre's mean and covariance weights, the others'.
    fn weights(&self, n: usize) -> (f64, f64, f64, f64) {
        let c = self.alpha * self.alpha * (n as f64 + self.kappa);
        let lambda = c - n as f64;
        (c, lambda / c, lambda / c + 1.0 - self.alpha * self.alpha + self.beta, 0.5 / c)
    }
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

/// An Extended Kalman Filter over the mean X = [x; p_e] (`M` components) of filter `F`, with its
/// covariance on the tangent space (`N` degrees of freedom; `N` = `M` without rotations).
///
/// Users name it through the alias `model!` generates (`BiasEkf`), never with its const parameters.
/// Its scalar `S` is `f64`; the batch fit runs the same filter in dual numbers of its unknowns
/// ([`KernelScalar`]), and only the `f64` filter is a [`KalmanFilter`].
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
                let (c, wm, wc, wi) = points.weights(N);
                if ![c, wm, wc, wi].iter().all(|w| w.is_finite()) {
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
    fn linearise_step(&self, u: &SVector<f64, NU>, dt: f64, with_input: bool) -> ProcessJacobians<M, N, NU, S> {
        if !Self::ROTATING {
            let l = self.mean_jacobians::<N>(u, dt, with_input);
            return ProcessJacobians { mean: l.value, state: l.state, input: l.input };
        }
        let l = self.mean_jacobians::<M>(u, dt, with_input);
        // A quaternion the step sent to zero or beyond f64 has no direction: normalising and
        // lifting it give NaN, and the predict refuses the step.
        let lift = Self::CHART.lift(&l.value);
        ProcessJacobians {
            mean: Self::CHART.normalise(&l.value),
            state: lift * l.state * Self::CHART.retraction(&self.x),
            input: lift * l.input,
        }
    }

    /// f(X, u), Jm and Jum in the mean's components, from the source `jacobians` names: the
    /// model's generated code where the scalar has it (`f64`), dual numbers otherwise.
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
            Jacobians::DualNumbers => None,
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
        linearise_measurement(&self.p, z, data, std, || self.tangent_observation_jacobian::<O, NZ, ND>(data))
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
            Jacobians::DualNumbers => None,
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
        (h, hm * Self::CHART.retraction(&self.x))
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

    /// The unscented filter's prediction: the sigma points' mean and spread, then the step's noise
    /// as the extended prediction adds it.
    // Out of line: the extended filter's step stays small enough to inline.
    #[cold]
    #[inline(never)]
    fn step_unscented(&mut self, u: &SVector<f64, NU>, dt: f64, points: SigmaPoints) -> Result<(), EstimatorError> {
        check_step(dt, u, &<<F::Model as Model<NX, NU, NP>>::Input as NamedVector<NU>>::NAMES)?;
        let input_factor = self.step_noise.input_factor(dt);
        let jac = self.linearise_step(u, dt, input_factor.is_some());
        let (mean, p) = self.unscented_step(u, dt, points)?;
        self.finish_step(&jac, mean, p, input_factor, dt)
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
            let g = Self::CHART.reset(&dx);
            let p = symmetrise(&(g * p * g.transpose()));
            self.commit("update", x, p)?;
        }
        self.trust_cuts += u64::from(cut);
        Ok(())
    }

    /// How many updates the trust region on a transformed parameter cut back (each would have
    /// moved a `#[positive]` or `#[bounded]` theta by more than half its sigma): nonzero means a
    /// parameter started far from where the data put it, and the filter approached it in
    /// half-sigma steps rather than at once.
    pub fn trust_region_cuts(&self) -> u64 {
        self.trust_cuts
    }

    /// The trust region on a transformed parameter: where the correction K r would move a
    /// `#[positive]` or `#[bounded]` parameter's theta by more than half its prior sigma (a far prior,
    /// where the linearised or sigma-point update is least to be believed: from k0 = 1e-6 one
    /// update took k to 5e19), the gain is scaled by alpha < 1 so that it moves by half a sigma. The
    /// covariance is the one of that gain, exactly: P - alpha (2 - alpha) K S K', with K S K' =
    /// P - P+ of the full gain (the Joseph form of alpha K reduces to it for the optimal K), so
    /// the filter stays consistent with the step it took.
    #[inline(always)]
    fn trusted(&self, dx: SVector<S, N>, p: SMatrix<S, N, N>) -> (SVector<S, N>, SMatrix<S, N, N>, bool) {
        if F::TRANSFORMS.iter().all(|t| *t == Transform::Identity) {
            return (dx, p, false);
        }
        let mut alpha = 1.0_f64;
        for (t, slot) in Self::CHART.slots().iter().enumerate() {
            if let Slot::Plain { index, .. } = *slot
                && Self::transform(index) != Transform::Identity
            {
                let (step, reach) = (dx[t].re().abs(), TRUST * crate::math::sqrt(self.p[(t, t)].re()));
                if step > reach {
                    alpha = alpha.min(reach / step);
                }
            }
        }
        if alpha >= 1.0 {
            return (dx, p, false);
        }
        let shrink = S::from(alpha * (2.0 - alpha));
        (dx * S::from(alpha), self.p - (self.p - p) * shrink, true)
    }

    /// The sigma points' offsets from the mean on the tangent space, +-sqrt(N + lambda) L_i as the
    /// columns of two matrices, with P = L L' (positive semi-definite: a zero-variance direction
    /// gets no spread).
    fn sigma_offsets(
        &self,
        c: f64,
        step: &'static str,
    ) -> Result<(SMatrix<S, N, N>, SMatrix<S, N, N>), EstimatorError> {
        let l = covariance::psd_factor(&self.p).ok_or(EstimatorError::IndefiniteCovariance { step })?;
        let l = l * S::from(crate::math::sqrt(c));
        Ok((l, -l))
    }

    /// The unscented predict without the process noise: the predicted mean and the points' spread
    /// about it.
    // Out of line: the extended filter's step stays small enough to inline.
    #[inline(never)]
    fn unscented_step(
        &self,
        u: &SVector<f64, NU>,
        dt: f64,
        points: SigmaPoints,
    ) -> Result<(SVector<S, M>, SMatrix<S, N, N>), EstimatorError> {
        let (c, wm0, wc0, wi) = points.weights(N);
        let (plus, minus) = self.sigma_offsets(c, "predict")?;
        let u = u.map(S::from);
        let f = |d: &SVector<S, N>| {
            let y = self.augmented_process(&self.moved(d), &u, dt, identity);
            if Self::ROTATING { Self::CHART.normalise(&y) } else { y }
        };
        let centre = f(&SVector::zeros());
        // Each point's offset from the centre's image, on the tangent space there.
        let image = |d: &SVector<S, N>| Self::CHART.boxminus(&f(d), &centre);
        let (up, down): (SMatrix<S, N, N>, SMatrix<S, N, N>) = (
            SMatrix::from_columns(&core::array::from_fn::<_, N, _>(|i| image(&plus.column(i).into_owned()))),
            SMatrix::from_columns(&core::array::from_fn::<_, N, _>(|i| image(&minus.column(i).into_owned()))),
        );
        let _ = wm0; // the centre's offset from itself is zero
        let mean = (up.column_sum() + down.column_sum()) * S::from(wi);
        let mut p = mean * mean.transpose() * S::from(wc0);
        for i in 0..N {
            for d in [up.column(i) - mean, down.column(i) - mean] {
                p += d * d.transpose() * S::from(wi);
            }
        }
        let x = Self::CHART.boxplus(&centre, &mean);
        if x.iter().chain(p.iter()).any(|a| !a.re().is_finite()) {
            return Err(EstimatorError::NonFiniteResult { step: "predict", name: F::NAME });
        }
        Ok((x, symmetrise(&p)))
    }

    /// The unscented update: the innovation, ln det S / 2, the correction K r and P - K S K'.
    #[allow(clippy::type_complexity)]
    // Out of line: the extended filter's step stays small enough to inline.
    #[inline(never)]
    fn unscented_correction<O, const NZ: usize, const ND: usize>(
        &self,
        z: &O,
        data: &O::Data,
        std: &SVector<S, NZ>,
        gate: Option<f64>,
        points: SigmaPoints,
    ) -> Result<(Innovation<NZ, S>, S, SVector<S, N>, SMatrix<S, N, N>), EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        let observation = O::NAME;
        let (zv, d) = validated_measurement(z, data)?;
        let (c, _, wc0, wi) = points.weights(N);
        let (plus, minus) = self.sigma_offsets(c, "update")?;
        let h = |offset: &SVector<S, N>| self.augmented_observation::<O, S, NZ, ND>(&self.moved(offset), &d, identity);
        let centre = h(&SVector::zeros());
        // Each point's reading less the centre's, angle outputs wrapped.
        let spread = |offset: &SVector<S, N>| {
            let mut e = h(offset) - centre;
            wrap_angles(&mut e, &O::ANGLES);
            e
        };
        let up: [SVector<S, NZ>; N] = core::array::from_fn(|i| spread(&plus.column(i).into_owned()));
        let down: [SVector<S, NZ>; N] = core::array::from_fn(|i| spread(&minus.column(i).into_owned()));
        let mean = (up.iter().chain(&down).fold(SVector::<S, NZ>::zeros(), |a, e| a + e)) * S::from(wi);
        let mut s = mean * mean.transpose() * S::from(wc0);
        let mut cross = SMatrix::<S, N, NZ>::zeros();
        for i in 0..N {
            for (offset, e) in [(plus.column(i), up[i]), (minus.column(i), down[i])] {
                let e = e - mean;
                s += e * e.transpose() * S::from(wi);
                cross += offset * e.transpose() * S::from(wi);
            }
        }
        for i in 0..NZ {
            s[(i, i)] += std[i] * std[i];
        }
        let s = symmetrise(&s);
        let mut residual = zv.map(S::from) - centre - mean;
        wrap_angles(&mut residual, &O::ANGLES);
        if residual.iter().chain(s.iter()).chain(cross.iter()).any(|a| !a.re().is_finite()) {
            return Err(EstimatorError::NonFiniteResult { step: "update", name: observation });
        }
        let chol = s.cholesky().ok_or(EstimatorError::SingularInnovation { observation })?;
        let nis = residual.dot(&chol.solve(&residual));
        let innovation = Innovation { residual, covariance: s, nis };
        check_gate(observation, &innovation, gate)?;
        let half_ln_det = crate::scalar::sum((0..NZ).map(|i| chol.l()[(i, i)].ln()));
        // K = C S^-1, solved: S K' = C'.
        let k = chol.solve(&cross.transpose()).transpose();
        let p = symmetrise(&(self.p - k * s * k.transpose()));
        Ok((innovation, half_ln_det, k * residual, p))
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

    /// The iterated update's Gauss-Newton iterations from the first linearisation: the correction
    /// e of the mean at the last accepted iterate, and P corrected with H there. Changes nothing.
    // Out of line: the extended filter's step stays small enough to inline.
    #[inline(never)]
    fn iterate<O, const NZ: usize, const ND: usize>(
        &self,
        z: &O,
        data: &O::Data,
        std: &SVector<S, NZ>,
        first: Linearised<N, NZ, S>,
        max_iterations: u32,
        tolerance: f64,
    ) -> (SVector<S, N>, SMatrix<S, N, N>)
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        // P is positive definite after every committed step; without a factor, the extended update.
        let Some(prior) = self.p.cholesky() else {
            return first.correction(&self.p);
        };
        let sigma = self.p.diagonal().map(|v| crate::math::sqrt(v.re()));
        let cost = |e: &SVector<S, N>, at: &Linearised<N, NZ, S>| (e.dot(&prior.solve(e)) + at.measurement_cost()).re();
        let mut e = SVector::<S, N>::zeros();
        let mut best = cost(&e, &first);
        let mut last = first;
        let mut at = self.clone();
        for _ in 0..max_iterations {
            let step = last.target_about(&e) - e;
            let mut accepted = None;
            let mut alpha = 1.0;
            for _ in 0..12 {
                let trial = e + step * S::from(alpha);
                at.x = self.moved(&trial);
                // A trial where h is not finite counts as a cost that did not fall.
                if let Ok(l) = at.linearise(z, data, std) {
                    let c = cost(&trial, &l);
                    if c < best {
                        accepted = Some((trial, l, c));
                        break;
                    }
                }
                alpha *= 0.5;
            }
            let Some((trial, l, c)) = accepted else { break };
            let moved = (0..N).map(|i| (trial[i] - e[i]).re().abs() / sigma[i]).fold(0.0, f64::max);
            (e, last, best) = (trial, l, c);
            if moved <= tolerance {
                break;
            }
        }
        (e, last.correction(&self.p).1)
    }
}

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
    /// [`Transform::std_to_internal`]), and [`EstimatorError::InvalidNoise`] if a measurement noise is.
    pub fn new(init: InitOf<F, NX, NU, NP, M, N>) -> Result<Self, EstimatorError> {
        let () = Self::CONSISTENT;
        let mean = Self::checked_external_mean(&init.mean.to_vector())?;
        let checked = checked_init::<F::Model, F::Tangent, NX, NU, NP, N>(
            init.std,
            init.process_noise,
            init.input_noise,
            init.params,
            &init.noise,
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
            jacobians: Jacobians::Generated,
            kind: FilterKind::Extended,
            noise: init.noise,
            _filter: PhantomData,
        })
    }

    /// A mean in the parameters' own units after `new`'s and `set_estimate`'s checks: finite,
    /// quaternions of unit norm (then normalised exactly), transformed values inside their domains;
    /// angles wrapped.
    fn checked_external_mean(mean: &SVector<f64, M>) -> Result<SVector<f64, M>, EstimatorError> {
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
    fn internal(x: &SVector<f64, M>) -> SVector<f64, M> {
        SVector::from_fn(|i, _| Self::transform(i).to_internal(x[i]))
    }

    /// A mean in the parameters' own units.
    fn external(x: &SVector<f64, M>) -> SVector<f64, M> {
        SVector::from_fn(|i, _| Self::transform(i).to_external(x[i]))
    }

    /// The filter in scalar `T`, its known parameters, random walk and input noise given by
    /// `params`, `walk` and `input_std` (index and `f64` value in, `T` out): the batch fit's filter
    /// at theta, in dual numbers of its unknowns. Mean and covariance are this filter's.
    #[cfg(feature = "offline")]
    pub(crate) fn in_scalar<T: KernelScalar>(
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

    fn noise(&self) -> &<F::Model as Model<NX, NU, NP>>::Noise {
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

    fn param(&self) -> <F::Model as Model<NX, NU, NP>>::Params {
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

    fn covariance_repairs(&self) -> u64 {
        self.repairs
    }

    /// In the filter's own coordinates: a transformed parameter's truth goes through its map. A
    /// non-finite or zero quaternion gives a NaN rotation error on its axes alone.
    fn tangent_error(&self, truth: &F::Augmented) -> SVector<f64, N> {
        Self::CHART.boxminus(&Self::internal(&truth.to_vector()), &self.x)
    }
}
