//! The generic augmented Extended Kalman Filter. It owns augmentation (splicing the estimated
//! parameters out of the state), autodiff Jacobians and the covariance algebra; it knows the model
//! only through the traits in `model`. Every call validates first and commits last, so a rejected
//! call leaves the mean and covariance bit-for-bit as they were.

use crate::angle::wrap_angles;
use crate::error::EstimatorError;
use crate::model::{Filter, Model, ModelScalar, NamedVector, Observation};
use nalgebra::{SMatrix, SVector};
use num_dual::{DualSVec64, DualVec, jacobian};
use std::marker::PhantomData;

/// How a filter starts: every field is named after the model's own states and parameters.
///
/// `model!` generates an alias per filter (`BiasEkfInit`) with the type parameters filled in.
#[derive(Debug, Clone, Copy)]
pub struct Init<A, U, P, R> {
    /// Expected value of every state and estimated parameter, X(0|0).
    pub mean: A,
    /// Standard deviation of every state and estimated parameter; P(0|0) is diagonal with these squared.
    pub std: A,
    /// Random-walk standard deviation per unit time of every component: the process noise of one
    /// step of length dt is q = (drift * dt)^2, as in the lecture. "The bias can change up to
    /// 1 deg/s in 10 minutes" is `drift.b = 1.0_f64.to_radians() / 600.0`.
    pub drift: A,
    /// Standard deviation of the input noise, propagated through Ju.
    pub input_std: U,
    /// Values of the parameters; those the filter does not estimate are known constants.
    pub params: P,
    /// Standard deviation of every output of every observation model.
    pub noise: R,
}

/// The innovation of one update, for gating and logging.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation<const NZ: usize> {
    /// z - h(x), with angle outputs wrapped to (-pi, pi].
    pub residual: SVector<f64, NZ>,
    /// S = H P H' + R.
    pub covariance: SMatrix<f64, NZ, NZ>,
    /// Normalised innovation squared, residual' S^-1 residual; chi-square with NZ degrees of freedom
    /// when the filter is consistent.
    pub nis: f64,
}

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

/// A validated measurement, linearised at the current estimate.
struct Linearised<const N: usize, const NZ: usize> {
    innovation: Innovation<NZ>,
    h: SMatrix<f64, NZ, N>,
    pht: SMatrix<f64, N, NZ>,
    r: SMatrix<f64, NZ, NZ>,
    chol: nalgebra::Cholesky<f64, nalgebra::Const<NZ>>,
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
    drift: SVector<f64, N>,
    input_cov: SMatrix<f64, NU, NU>,
    noise: <F::Model as Model<NX, NU, NP>>::Noise,
    _filter: PhantomData<F>,
}

impl<F, const NX: usize, const NU: usize, const NP: usize, const N: usize> Clone for Ekf<F, NX, NU, NP, N>
where
    F: Filter<NX, NU, NP, N>,
{
    fn clone(&self) -> Self {
        Self { _filter: PhantomData, ..*self }
    }
}

impl<F, const NX: usize, const NU: usize, const NP: usize, const N: usize> std::fmt::Debug for Ekf<F, NX, NU, NP, N>
where
    F: Filter<NX, NU, NP, N>,
{
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct(F::NAME).field("x", &self.x).field("P", &self.p).finish_non_exhaustive()
    }
}

fn check_finite<const K: usize>(
    v: &SVector<f64, K>,
    names: &[&'static str; K],
    err: impl Fn(&'static str, f64) -> EstimatorError,
) -> Result<(), EstimatorError> {
    match v.iter().position(|a| !a.is_finite()) {
        Some(i) => Err(err(names[i], v[i])),
        None => Ok(()),
    }
}

fn check_std<const K: usize>(
    v: &SVector<f64, K>,
    names: &[&'static str; K],
    err: impl Fn(&'static str, &'static str) -> EstimatorError,
) -> Result<(), EstimatorError> {
    for (i, &s) in v.iter().enumerate() {
        let reason = if !s.is_finite() {
            "not finite"
        } else if s < 0.0 {
            "a standard deviation must not be negative"
        } else {
            continue;
        };
        return Err(err(names[i], reason));
    }
    Ok(())
}

/// d g / d v by central differences; differences of angle outputs are wrapped.
fn central_difference<const K: usize, const M: usize>(
    v: &SVector<f64, K>,
    h: f64,
    angles: &[bool; M],
    g: impl Fn(&SVector<f64, K>) -> SVector<f64, M>,
) -> SMatrix<f64, M, K> {
    let mut jac = SMatrix::<f64, M, K>::zeros();
    for j in 0..K {
        let (mut plus, mut minus) = (*v, *v);
        plus[j] += h;
        minus[j] -= h;
        let mut diff = g(&plus) - g(&minus);
        wrap_angles(&mut diff, angles);
        jac.set_column(j, &(diff / (2.0 * h)));
    }
    jac
}

fn symmetrise<const K: usize>(p: &SMatrix<f64, K, K>) -> SMatrix<f64, K, K> {
    (p + p.transpose()) * 0.5
}

fn diagonal_covariance<const K: usize>(std: &SVector<f64, K>) -> SMatrix<f64, K, K> {
    SMatrix::from_diagonal(&std.component_mul(std))
}

impl<F, const NX: usize, const NU: usize, const NP: usize, const N: usize> Ekf<F, NX, NU, NP, N>
where
    F: Filter<NX, NU, NP, N>,
{
    const CONSISTENT: () = assert!(N == NX + F::ESTIMATED.len(), "augmented dimension mismatch");

    /// Creates a filter from named initial values.
    ///
    /// Returns [`EstimatorError::InvalidInit`] if a mean is not finite, or a standard deviation or
    /// drift is negative or not finite.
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
        let invalid = |field| move |name, reason| EstimatorError::InvalidInit { field, name, reason };
        let std = init.std.to_vector();
        check_std(&std, &names, invalid("std"))?;
        let drift = init.drift.to_vector();
        check_std(&drift, &names, invalid("drift"))?;
        let input_std = init.input_std.to_vector();
        check_std(
            &input_std,
            &<<F::Model as Model<NX, NU, NP>>::Input as NamedVector<NU>>::NAMES,
            invalid("input_std"),
        )?;
        let params = init.params.to_vector();
        check_finite(&params, &<<F::Model as Model<NX, NU, NP>>::Params as NamedVector<NP>>::NAMES, |name, _| {
            EstimatorError::InvalidInit { field: "params", name, reason: "not finite" }
        })?;
        let mut x = mean;
        wrap_angles(&mut x, &<F::Augmented as NamedVector<N>>::ANGLES);
        Ok(Self {
            x,
            p: diagonal_covariance(&std),
            params,
            drift,
            input_cov: diagonal_covariance(&input_std),
            noise: init.noise,
            _filter: PhantomData,
        })
    }

    /// The full parameter vector, with the estimated parameters taken from the augmented state.
    fn full_params<D: ModelScalar>(&self, x: &SVector<D, N>) -> SVector<D, NP> {
        let mut p = self.params.map(D::from);
        for (j, &k) in F::ESTIMATED.iter().enumerate() {
            p[k] = x[NX + j];
        }
        p
    }

    /// Splits an augmented vector into the model's states and its full parameter vector.
    fn split<D: ModelScalar>(&self, x: &SVector<D, N>) -> (SVector<D, NX>, SVector<D, NP>) {
        (x.fixed_rows::<NX>(0).into_owned(), self.full_params(x))
    }

    /// The augmented process model: the states move by f, the estimated parameters stay (random walk).
    fn augmented_process<D: ModelScalar>(&self, x: &SVector<D, N>, u: &SVector<D, NU>, dt: f64) -> SVector<D, N> {
        let (xs, p) = self.split(x);
        let next = <F::Model as Model<NX, NU, NP>>::process(&xs, u, &p, dt);
        let mut out = *x;
        out.fixed_rows_mut::<NX>(0).copy_from(&next);
        out
    }

    fn augmented_observation<O, D, const NZ: usize, const ND: usize>(
        &self,
        x: &SVector<D, N>,
        data: &SVector<f64, ND>,
    ) -> SVector<D, NZ>
    where
        O: Observation<NX, NP, NZ, ND>,
        D: ModelScalar,
    {
        let (xs, p) = self.split(x);
        O::observe(&xs, &p, data)
    }

    /// Computes f(X, u), J = df/dX and Ju = df/du at the current estimate, by forward-mode autodiff.
    pub fn process_jacobians(&self, u: &<F::Model as Model<NX, NU, NP>>::Input, dt: f64) -> ProcessJacobians<N, NU> {
        self.process_jacobians_vec(&u.to_vector(), dt, true)
    }

    fn process_jacobians_vec(&self, u: &SVector<f64, NU>, dt: f64, with_input: bool) -> ProcessJacobians<N, NU> {
        let u_const = u.map(DualVec::from_re);
        let (mean, state) = jacobian(|x: SVector<DualSVec64<N>, N>| self.augmented_process(&x, &u_const, dt), &self.x);
        let input = if with_input {
            let x_const = self.x.map(DualVec::from_re);
            jacobian(|u: SVector<DualSVec64<NU>, NU>| self.augmented_process(&x_const, &u, dt), u).1
        } else {
            SMatrix::zeros()
        };
        ProcessJacobians { mean, state, input }
    }

    /// Computes h(X) and H = dh/dX for observation `O` at the current estimate, by forward-mode autodiff.
    pub fn observation_jacobian<O, const NZ: usize, const ND: usize>(
        &self,
        data: &O::Data,
    ) -> (SVector<f64, NZ>, SMatrix<f64, NZ, N>)
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        let d = data.to_vector();
        jacobian(|x: SVector<DualSVec64<N>, N>| self.augmented_observation::<O, _, NZ, ND>(&x, &d), &self.x)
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
        let f = |x: &SVector<f64, N>, u: &SVector<f64, NU>| self.augmented_process(x, u, dt);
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
        let g = |x: &SVector<f64, N>| self.augmented_observation::<O, f64, NZ, ND>(x, &d);
        (g(&self.x), central_difference(&self.x, h, &O::ANGLES, g))
    }

    /// Propagates the estimate over a time step `dt` with input `u`:
    /// X = f(X, u), P = J P J' + Ju Qu Ju' + Q, angles wrapped.
    ///
    /// Returns an error, and changes nothing, if `u` or `dt` is not finite, `dt` is negative, or the
    /// model produces a non-finite value.
    pub fn predict(&mut self, u: &<F::Model as Model<NX, NU, NP>>::Input, dt: f64) -> Result<(), EstimatorError> {
        if !dt.is_finite() {
            return Err(EstimatorError::NonFiniteTimeStep { dt });
        }
        if dt < 0.0 {
            return Err(EstimatorError::NegativeTimeStep { dt });
        }
        let u = u.to_vector();
        check_finite(&u, &<<F::Model as Model<NX, NU, NP>>::Input as NamedVector<NU>>::NAMES, |name, value| {
            EstimatorError::NonFiniteInput { name, value }
        })?;
        let with_input = self.input_cov.iter().any(|&q| q != 0.0);
        let jac = self.process_jacobians_vec(&u, dt, with_input);
        let mut p = jac.state * self.p * jac.state.transpose();
        if with_input {
            p += jac.input * self.input_cov * jac.input.transpose();
        }
        for i in 0..N {
            let q = self.drift[i] * dt;
            p[(i, i)] += q * q;
        }
        let mut x = jac.mean;
        wrap_angles(&mut x, &<F::Augmented as NamedVector<N>>::ANGLES);
        self.commit("predict", x, symmetrise(&p))
    }

    fn commit(&mut self, step: &'static str, x: SVector<f64, N>, p: SMatrix<f64, N, N>) -> Result<(), EstimatorError> {
        let names = <F::Augmented as NamedVector<N>>::NAMES;
        if let Some(i) = x.iter().position(|a| !a.is_finite()) {
            return Err(EstimatorError::NonFiniteResult { step, name: names[i] });
        }
        if let Some(k) = p.iter().position(|a| !a.is_finite()) {
            return Err(EstimatorError::NonFiniteResult { step, name: names[k % N] });
        }
        self.x = x;
        self.p = p;
        Ok(())
    }

    /// Computes the innovation of a measurement without changing the filter.
    pub fn innovation<O, const NZ: usize, const ND: usize>(
        &self,
        z: &O,
        data: &O::Data,
    ) -> Result<Innovation<NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND, Noise = <F::Model as Model<NX, NU, NP>>::Noise>,
    {
        self.linearise(z, data, &O::noise_std(&self.noise)).map(|l| l.innovation)
    }

    /// Validates a measurement and its noise and linearises h at the estimate: everything an
    /// update needs before it decides to correct. Changes nothing.
    fn linearise<O, const NZ: usize, const ND: usize>(
        &self,
        z: &O,
        data: &O::Data,
        std: &O,
    ) -> Result<Linearised<N, NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        let observation = O::NAME;
        let std = std.to_vector();
        check_std(&std, &O::NAMES, |name, reason| EstimatorError::InvalidNoise { observation, name, reason })?;
        let r = diagonal_covariance(&std);
        let z = z.to_vector();
        check_finite(&z, &O::NAMES, |name, value| EstimatorError::NonFiniteMeasurement { observation, name, value })?;
        let d = data.to_vector();
        check_finite(&d, &<O::Data as NamedVector<ND>>::NAMES, |name, value| EstimatorError::NonFiniteData {
            observation,
            name,
            value,
        })?;
        let (h_value, h) = self.observation_jacobian::<O, NZ, ND>(data);
        if h_value.iter().chain(h.iter()).any(|a| !a.is_finite()) {
            return Err(EstimatorError::NonFiniteResult { step: "update", name: observation });
        }
        let mut residual = z - h_value;
        wrap_angles(&mut residual, &O::ANGLES);
        let pht = self.p * h.transpose();
        let s = symmetrise(&(h * pht + r));
        if s.iter().any(|a| !a.is_finite()) {
            return Err(EstimatorError::SingularInnovation { observation });
        }
        let chol = s.cholesky().ok_or(EstimatorError::SingularInnovation { observation })?;
        let nis = residual.dot(&chol.solve(&residual));
        Ok(Linearised { innovation: Innovation { residual, covariance: s, nis }, h, pht, r, chol })
    }

    /// The corrected mean and covariance from a linearised measurement.
    fn correct<const NZ: usize>(&self, l: &Linearised<N, NZ>) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
        // K = P H' S^-1, computed as the solution of S K' = H P (S and P are symmetric).
        let k = l.chol.solve(&l.pht.transpose()).transpose();
        let mut x = self.x + k * l.innovation.residual;
        wrap_angles(&mut x, &<F::Augmented as NamedVector<N>>::ANGLES);
        // Joseph form: stays symmetric positive semi-definite even when K is not the optimal gain.
        let ikh = SMatrix::<f64, N, N>::identity() - k * l.h;
        (x, symmetrise(&(ikh * self.p * ikh.transpose() + k * l.r * k.transpose())))
    }

    /// Corrects the estimate with a measurement `z` of observation `O`, using the noise given at
    /// initialisation, and returns the innovation.
    ///
    /// Returns an error, and changes nothing, if `z` or `data` is not finite, S is singular, or the
    /// model produces a non-finite value.
    pub fn update<O, const NZ: usize, const ND: usize>(
        &mut self,
        z: &O,
        data: &O::Data,
    ) -> Result<Innovation<NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND, Noise = <F::Model as Model<NX, NU, NP>>::Noise>,
    {
        self.update_inner(z, data, &O::noise_std(&self.noise), None)
    }

    /// Like [`update`](Self::update), but rejects the measurement, changing nothing, when its NIS
    /// exceeds `threshold` (for example the 99 % chi-square quantile with NZ degrees of freedom).
    pub fn update_gated<O, const NZ: usize, const ND: usize>(
        &mut self,
        z: &O,
        data: &O::Data,
        threshold: f64,
    ) -> Result<Innovation<NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND, Noise = <F::Model as Model<NX, NU, NP>>::Noise>,
    {
        self.update_inner(z, data, &O::noise_std(&self.noise), Some(threshold))
    }

    /// Like [`update`](Self::update), with this measurement's own standard deviations `std`.
    pub fn update_with_noise<O, const NZ: usize, const ND: usize>(
        &mut self,
        z: &O,
        data: &O::Data,
        std: &O,
    ) -> Result<Innovation<NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        self.update_inner(z, data, std, None)
    }

    fn update_inner<O, const NZ: usize, const ND: usize>(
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
        // A NaN NIS compares as neither, so it fails the gate too.
        let within = |threshold: f64| {
            matches!(innovation.nis.partial_cmp(&threshold), Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal))
        };
        if let Some(threshold) = gate
            && !within(threshold)
        {
            return Err(EstimatorError::Gated { observation: O::NAME, nis: innovation.nis, threshold });
        }
        let (x, p) = self.correct(&linearised);
        self.commit("update", x, p)?;
        Ok(innovation)
    }

    /// The augmented mean X, in the order of [`Filter::Augmented`].
    pub fn mean(&self) -> &SVector<f64, N> {
        &self.x
    }

    /// The covariance P of the augmented state.
    pub fn covariance(&self) -> &SMatrix<f64, N, N> {
        &self.p
    }

    /// Replaces the covariance. Returns [`EstimatorError::InvalidInit`] if it is not finite and
    /// symmetric, or if it is not positive semi-definite (a Cholesky factorisation of P + eps I fails).
    pub fn set_covariance(&mut self, p: SMatrix<f64, N, N>) -> Result<(), EstimatorError> {
        let invalid = |reason| EstimatorError::InvalidInit { field: "covariance", name: F::NAME, reason };
        if p.iter().any(|a| !a.is_finite()) {
            return Err(invalid("not finite"));
        }
        if (p - p.transpose()).abs().max() > 1e-12 * p.abs().max().max(1.0) {
            return Err(invalid("not symmetric"));
        }
        let eps = 1e-12 * p.diagonal().abs().max().max(1e-300);
        if (p + SMatrix::<f64, N, N>::identity() * eps).cholesky().is_none() {
            return Err(invalid("not positive semi-definite"));
        }
        self.p = p;
        Ok(())
    }

    /// The estimate of every state and estimated parameter, by name.
    pub fn estimate(&self) -> F::Augmented {
        F::Augmented::from_vector(&self.x)
    }

    /// Replaces the augmented mean, angles wrapped. Returns [`EstimatorError::InvalidInit`] if it is not finite.
    pub fn set_estimate(&mut self, estimate: &F::Augmented) -> Result<(), EstimatorError> {
        let mut x = estimate.to_vector();
        check_finite(&x, &<F::Augmented as NamedVector<N>>::NAMES, |name, _| EstimatorError::InvalidInit {
            field: "mean",
            name,
            reason: "not finite",
        })?;
        wrap_angles(&mut x, &<F::Augmented as NamedVector<N>>::ANGLES);
        self.x = x;
        Ok(())
    }

    /// The standard deviation of every state and estimated parameter, the square roots of diag(P).
    pub fn std(&self) -> F::Augmented {
        F::Augmented::from_vector(&self.p.diagonal().map(f64::sqrt))
    }

    /// The estimated model state.
    pub fn state(&self) -> <F::Model as Model<NX, NU, NP>>::State {
        NamedVector::from_vector(&self.x.fixed_rows::<NX>(0).into_owned())
    }

    /// Every parameter: the current estimate of those the filter estimates, the known value of the others.
    pub fn param(&self) -> <F::Model as Model<NX, NU, NP>>::Params {
        NamedVector::from_vector(&self.full_params(&self.x))
    }

    /// Sets the values of the parameters the filter does not estimate; estimated ones are ignored.
    pub fn set_known_params(&mut self, params: <F::Model as Model<NX, NU, NP>>::Params) -> Result<(), EstimatorError> {
        let p = params.to_vector();
        check_finite(&p, &<<F::Model as Model<NX, NU, NP>>::Params as NamedVector<NP>>::NAMES, |name, _| {
            EstimatorError::InvalidInit { field: "params", name, reason: "not finite" }
        })?;
        self.params = p;
        Ok(())
    }

    /// Builds the augmented vector of this filter from a model state and parameters, for example
    /// the ground truth of a simulation to compare the estimate with.
    pub fn augment(
        state: &<F::Model as Model<NX, NU, NP>>::State,
        params: &<F::Model as Model<NX, NU, NP>>::Params,
    ) -> F::Augmented {
        let (x, p) = (state.to_vector(), params.to_vector());
        let mut a = SVector::<f64, N>::zeros();
        a.fixed_rows_mut::<NX>(0).copy_from(&x);
        for (j, &k) in F::ESTIMATED.iter().enumerate() {
            a[NX + j] = p[k];
        }
        F::Augmented::from_vector(&a)
    }

    /// Normalised estimation error squared against a true augmented vector, (X - X_true)' P^-1 (X - X_true),
    /// with angle errors wrapped. `None` if P is not positive definite.
    pub fn nees(&self, truth: &F::Augmented) -> Option<f64> {
        let mut e = self.x - truth.to_vector();
        wrap_angles(&mut e, &<F::Augmented as NamedVector<N>>::ANGLES);
        let chol = self.p.cholesky()?;
        Some(e.dot(&chol.solve(&e)))
    }
}
