//! The generic augmented Extended Kalman Filter. It owns augmentation (splicing the estimated
//! parameters out of the state), autodiff Jacobians and the covariance algebra; it knows the model
//! only through the traits in `model`. Every call validates first and commits last, so a rejected
//! call leaves the mean and covariance bit-for-bit as they were.

use crate::angle::wrap_angles;
use crate::chart::Chart;
use crate::covariance;
use crate::error::EstimatorError;
use crate::filter::KalmanFilter;
use crate::model::{Filter, Model, ModelScalar, NamedVector, Observation, Transform};
use crate::noise::{InputNoise, ProcessNoise, StepNoise};
use core::convert::identity;
use core::marker::PhantomData;
use nalgebra::{SMatrix, SVector};

/// How a filter starts: every field is named after the model's own states and parameters.
///
/// `model!` generates an alias per filter (`BiasEkfInit`) with the type parameters filled in.
///
/// For an [`ErrorStateEkf`](crate::ErrorStateEkf) the standard deviations and the random walk are
/// given per degree of freedom, `T` (a rotation's three axes), the mean per component, `A`.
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

/// A validated measurement, linearised at the current estimate.
pub(crate) struct Linearised<const N: usize, const NZ: usize> {
    pub(crate) innovation: Innovation<NZ>,
    h: SMatrix<f64, NZ, N>,
    /// P H', S and the columns H reads.
    gain: covariance::Gain<N, NZ>,
    /// The measurement variances, diag(R).
    r: SVector<f64, NZ>,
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

pub(crate) fn check_finite<const K: usize>(
    v: &SVector<f64, K>,
    names: &[&'static str; K],
    err: impl Fn(&'static str, f64) -> EstimatorError,
) -> Result<(), EstimatorError> {
    match v.iter().position(|a| !a.is_finite()) {
        Some(i) => Err(err(names[i], v[i])),
        None => Ok(()),
    }
}

pub(crate) fn check_std<const K: usize>(
    v: &SVector<f64, K>,
    names: &[&'static str; K],
    err: impl Fn(&'static str, &'static str) -> EstimatorError,
) -> Result<(), EstimatorError> {
    match v.iter().enumerate().find_map(|(i, &s)| std_problem(s).map(|reason| (i, reason))) {
        Some((i, reason)) => Err(err(names[i], reason)),
        None => Ok(()),
    }
}

/// What is wrong with a standard deviation, if anything.
fn std_problem(s: f64) -> Option<&'static str> {
    if !s.is_finite() {
        Some("not finite")
    } else if s < 0.0 {
        Some("a standard deviation must not be negative")
    } else if !(s * s).is_finite() {
        Some("so large that its square overflows")
    } else {
        None
    }
}

/// Why [`Ekf::new`] refuses a transformed parameter's prior whose sigma, held in the filter's
/// coordinate, is beyond f64.
const INTERNAL_STD_OVERFLOWS: &str = "its standard deviation in the filter's coordinate (the logit of a #[bounded] \
    parameter: sigma (1 / (k - lo) + 1 / (hi - k))), or that squared, overflows f64: the prior is far wider than the \
    mean's distance to its bound";

/// d g / d v by central differences; differences of angle outputs are wrapped.
pub(crate) fn central_difference<const K: usize, const M: usize>(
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

pub(crate) fn symmetrise<const K: usize>(p: &SMatrix<f64, K, K>) -> SMatrix<f64, K, K> {
    (p + p.transpose()) * 0.5
}

/// The eigenvalues and eigenvectors (columns) of a symmetric matrix, by cyclic Jacobi rotations
/// on the stack: nalgebra's decomposition is not generic over a const dimension, and a
/// dynamically sized one would need an allocator, which an embedded build has not. Only the rare
/// repair and `set_covariance` need it, never an ordinary step.
pub(crate) fn symmetric_eigen<const K: usize>(p: &SMatrix<f64, K, K>) -> (SVector<f64, K>, SMatrix<f64, K, K>) {
    let mut a = symmetrise(p);
    let mut v = SMatrix::<f64, K, K>::identity();
    let scale = a.iter().map(|x| x * x).sum::<f64>();
    for _sweep in 0..64 {
        let off: f64 = (0..K).flat_map(|j| (0..j).map(move |i| (i, j))).map(|(i, j)| a[(i, j)] * a[(i, j)]).sum();
        if off <= 1e-34 * scale || off == 0.0 {
            break;
        }
        for q in 1..K {
            for p in 0..q {
                let apq = a[(p, q)];
                if apq == 0.0 {
                    continue;
                }
                // The rotation that zeroes a[p][q]: t = tan(angle), the smaller root.
                let theta = (a[(q, q)] - a[(p, p)]) / (2.0 * apq);
                let t = if theta.abs() > 1e150 {
                    0.5 / theta
                } else {
                    let t = 1.0 / (theta.abs() + crate::math::sqrt(theta * theta + 1.0));
                    if theta < 0.0 { -t } else { t }
                };
                let c = 1.0 / crate::math::sqrt(t * t + 1.0);
                let s = t * c;
                for k in 0..K {
                    let (akp, akq) = (a[(k, p)], a[(k, q)]);
                    a[(k, p)] = c * akp - s * akq;
                    a[(k, q)] = s * akp + c * akq;
                }
                for k in 0..K {
                    let (apk, aqk) = (a[(p, k)], a[(q, k)]);
                    a[(p, k)] = c * apk - s * aqk;
                    a[(q, k)] = s * apk + c * aqk;
                }
                for k in 0..K {
                    let (vkp, vkq) = (v[(k, p)], v[(k, q)]);
                    v[(k, p)] = c * vkp - s * vkq;
                    v[(k, q)] = s * vkp + c * vkq;
                }
            }
        }
    }
    (a.diagonal(), v)
}

/// The nearest symmetric matrix whose eigenvalues are at least a floor of 1e-14 of the largest
/// (and of 1e-300): P = V max(L, floor) V'. Rare, and kept out of line so that the ordinary step
/// stays small enough to inline.
#[cold]
#[inline(never)]
pub(crate) fn positive_definite<const K: usize>(p: &SMatrix<f64, K, K>) -> SMatrix<f64, K, K> {
    let (l, v) = symmetric_eigen(p);
    let floor = (1e-14 * l.max()).max(1e-300);
    let l = l.map(|x| x.max(floor));
    symmetrise(&(v * SMatrix::<f64, K, K>::from_diagonal(&l) * v.transpose()))
}

pub(crate) fn diagonal_covariance<const K: usize>(std: &SVector<f64, K>) -> SMatrix<f64, K, K> {
    SMatrix::from_diagonal(&std.component_mul(std))
}

/// Validates a measurement of `O` and linearises it through `jacobian` (h and H at the estimate,
/// in the covariance's coordinates): the residual, S, its factor and the NIS. Changes nothing.
pub(crate) fn linearise_measurement<
    O,
    const NX: usize,
    const NP: usize,
    const N: usize,
    const NZ: usize,
    const ND: usize,
>(
    p: &SMatrix<f64, N, N>,
    z: &O,
    data: &O::Data,
    std: &O,
    jacobian: impl FnOnce() -> (SVector<f64, NZ>, SMatrix<f64, NZ, N>),
) -> Result<Linearised<N, NZ>, EstimatorError>
where
    O: Observation<NX, NP, NZ, ND>,
{
    let observation = O::NAME;
    let std = std.to_vector();
    let r = std.component_mul(&std);
    let z = z.to_vector();
    check_finite(&z, &O::NAMES, |name, value| EstimatorError::NonFiniteMeasurement { observation, name, value })?;
    if let Some(i) = (0..NZ).find(|&i| O::ANGLES[i] && z[i].abs() > 1e6) {
        return Err(EstimatorError::ImplausibleAngle { observation, name: O::NAMES[i], value: z[i] });
    }
    if let Some(i) = (0..NZ).find(|&i| O::POSITIVE[i] && z[i] <= 0.0) {
        return Err(EstimatorError::NotPositiveMeasurement { observation, name: O::NAMES[i], value: z[i] });
    }
    let d = data.to_vector();
    check_finite(&d, &<O::Data as NamedVector<ND>>::NAMES, |name, value| EstimatorError::NonFiniteData {
        observation,
        name,
        value,
    })?;
    let (h_value, h) = jacobian();
    if h_value.iter().chain(h.iter()).any(|a| !a.is_finite()) {
        return Err(EstimatorError::NonFiniteResult { step: "update", name: observation });
    }
    let mut residual = z - h_value;
    wrap_angles(&mut residual, &O::ANGLES);
    let gain = covariance::innovation_covariance(p, &h, &r);
    let s = gain.s;
    if s.iter().any(|a| !a.is_finite()) {
        return Err(EstimatorError::SingularInnovation { observation });
    }
    let chol = s.cholesky().ok_or(EstimatorError::SingularInnovation { observation })?;
    let nis = residual.dot(&chol.solve(&residual));
    Ok(Linearised { innovation: Innovation { residual, covariance: s, nis }, h, gain, r, chol })
}

/// P after `Ekf::set_covariance`'s checks: finite, symmetric, and positive semi-definite to the
/// rounding of its eigendecomposition, tolerance = N eps max |eigenvalue|. A variance below
/// -tolerance is refused naming its component, a smallest eigenvalue below it naming the filter
/// ([`EstimatorError::NotPositiveSemiDefinite`]). Stored symmetrised; one whose negative
/// eigenvalues are within the rounding is stored repaired as a step's P is
/// ([`positive_definite`]: every eigenvalue raised to 1e-14 of the largest), so that the
/// filter never holds an indefinite P.
pub(crate) fn checked_covariance<const N: usize>(
    p: &SMatrix<f64, N, N>,
    names: &[&'static str; N],
    filter: &'static str,
) -> Result<SMatrix<f64, N, N>, EstimatorError> {
    let invalid = |name, reason| EstimatorError::InvalidInit { field: "covariance", name, reason };
    if let Some(k) = p.iter().position(|a| !a.is_finite()) {
        return Err(invalid(names[k % N], "not finite"));
    }
    if let Some(k) = (p - p.transpose()).iter().position(|d| d.abs() > 1e-12 * p.abs().max().max(1.0)) {
        return Err(invalid(names[k % N], "not symmetric"));
    }
    let p = symmetrise(p);
    let eigenvalues = symmetric_eigen(&p).0;
    let tolerance = psd_tolerance(&eigenvalues);
    if let Some(i) = p.diagonal().iter().position(|&v| v < -tolerance) {
        return Err(invalid(names[i], "a variance must not be negative"));
    }
    let smallest = eigenvalues.min();
    if smallest < -tolerance {
        return Err(EstimatorError::NotPositiveSemiDefinite { filter, smallest, tolerance });
    }
    Ok(if smallest < 0.0 { positive_definite(&p) } else { p })
}

/// How far below zero rounding can put the eigenvalues, as the Jacobi sweeps compute them, of a
/// positive semi-definite matrix: N eps times the largest magnitude.
fn psd_tolerance<const N: usize>(eigenvalues: &SVector<f64, N>) -> f64 {
    N as f64 * f64::EPSILON * eigenvalues.amax()
}

/// D P D with D = diag(sqrt(factor)), after checking every factor as a standard deviation.
pub(crate) fn inflated<const N: usize>(
    p: &SMatrix<f64, N, N>,
    factor: &SVector<f64, N>,
    names: &[&'static str; N],
) -> Result<SMatrix<f64, N, N>, EstimatorError> {
    check_std(factor, names, |name, reason| EstimatorError::InvalidInit { field: "inflation factor", name, reason })?;
    let d = factor.map(crate::math::sqrt);
    Ok(symmetrise(&SMatrix::<f64, N, N>::from_fn(|i, j| d[i] * p[(i, j)] * d[j])))
}

/// Checks a step's dt (finite, not negative) and inputs (finite), naming what is wrong.
pub(crate) fn check_step<const NU: usize>(
    dt: f64,
    u: &SVector<f64, NU>,
    names: &[&'static str; NU],
) -> Result<(), EstimatorError> {
    if !dt.is_finite() {
        return Err(EstimatorError::NonFiniteTimeStep { dt });
    }
    if dt < 0.0 {
        return Err(EstimatorError::NegativeTimeStep { dt });
    }
    check_finite(u, names, |name, value| EstimatorError::NonFiniteInput { name, value })
}

/// A step's result as a filter stores it: its P, and whether rounding had left P indefinite so
/// that it was repaired (raised to an eigenvalue floor, see `positive_definite`). An error names
/// the first non-finite component of the mean, or of P (by column).
/// Whether a step's result is the ordinary one: finite, and a Cholesky factor of P exists (the
/// test `nees` relies on).
#[inline]
pub(crate) fn ordinary<const M: usize, const N: usize>(x: &SVector<f64, M>, p: &SMatrix<f64, N, N>) -> bool {
    x.iter().chain(p.iter()).all(|a| a.is_finite()) && p.cholesky().is_some()
}

pub(crate) fn committed<const M: usize, const N: usize>(
    step: &'static str,
    x: &SVector<f64, M>,
    p: SMatrix<f64, N, N>,
    mean_names: &[&'static str; M],
    covariance_names: &[&'static str; N],
) -> Result<(SMatrix<f64, N, N>, bool), EstimatorError> {
    if ordinary(x, &p) {
        return Ok((p, false));
    }
    repaired(step, x, &p, mean_names, covariance_names)
}

/// The rare rest of [`committed`]: name what is not finite, or repair P. Kept out of line so that
/// the ordinary step stays small enough to inline.
#[cold]
#[inline(never)]
fn repaired<const M: usize, const N: usize>(
    step: &'static str,
    x: &SVector<f64, M>,
    p: &SMatrix<f64, N, N>,
    mean_names: &[&'static str; M],
    covariance_names: &[&'static str; N],
) -> Result<(SMatrix<f64, N, N>, bool), EstimatorError> {
    if let Some(i) = x.iter().position(|a| !a.is_finite()) {
        return Err(EstimatorError::NonFiniteResult { step, name: mean_names[i] });
    }
    if let Some(k) = p.iter().position(|a| !a.is_finite()) {
        return Err(EstimatorError::NonFiniteResult { step, name: covariance_names[k % N] });
    }
    Ok((positive_definite(p), true))
}

/// Which parameters a filter estimates, as a mask over the parameter vector: the only columns of
/// df/dp and dh/dp it needs.
pub(crate) const fn estimated_mask<const NP: usize>(estimated: &[usize]) -> [bool; NP] {
    let mut mask = [false; NP];
    let mut j = 0;
    while j < estimated.len() {
        mask[estimated[j]] = true;
        j += 1;
    }
    mask
}

/// The parts of an [`Init`] beside the mean, checked: the standard deviations, the step's noise
/// and the known parameters.
pub(crate) struct CheckedInit<const N: usize, const NU: usize, const NP: usize> {
    pub(crate) std: SVector<f64, N>,
    pub(crate) noise: StepNoise<N, NU>,
    pub(crate) params: SVector<f64, NP>,
}

/// Checks an init's standard deviations, noise densities, parameters and measurement noise: each
/// error names its field and component ([`EstimatorError::InvalidInit`], or
/// [`EstimatorError::InvalidNoise`] for a measurement's).
pub(crate) fn checked_init<Mo, T, const NX: usize, const NU: usize, const NP: usize, const N: usize>(
    std: T,
    process_noise: ProcessNoise<T>,
    input_noise: InputNoise<Mo::Input>,
    params: Mo::Params,
    noise: &Mo::Noise,
) -> Result<CheckedInit<N, NU, NP>, EstimatorError>
where
    Mo: Model<NX, NU, NP>,
    T: NamedVector<N>,
{
    let invalid = |field| move |name, reason| EstimatorError::InvalidInit { field, name, reason };
    let std = std.to_vector();
    check_std(&std, &T::NAMES, invalid("std"))?;
    let (walk, walk_scaling) = process_noise.split();
    let walk = walk.to_vector();
    check_std(&walk, &T::NAMES, invalid("process_noise"))?;
    let (input_std, input_scaling) = input_noise.split();
    let input_std = input_std.to_vector();
    check_std(&input_std, &<Mo::Input as NamedVector<NU>>::NAMES, invalid("input_noise"))?;
    let params = checked_params::<Mo, NX, NU, NP>(&params)?;
    // Every observation's noise now, not at its first update.
    Mo::validate_noise(noise)?;
    Ok(CheckedInit { std, noise: StepNoise::new(walk, walk_scaling, input_std, input_scaling), params })
}

/// The known parameters as a vector, after checking that each is finite.
pub(crate) fn checked_params<Mo, const NX: usize, const NU: usize, const NP: usize>(
    params: &Mo::Params,
) -> Result<SVector<f64, NP>, EstimatorError>
where
    Mo: Model<NX, NU, NP>,
{
    let p = params.to_vector();
    check_finite(&p, &<Mo::Params as NamedVector<NP>>::NAMES, |name, _| EstimatorError::InvalidInit {
        field: "params",
        name,
        reason: "not finite",
    })?;
    Ok(p)
}

/// The augmented vector [x; p_e] of a model state and its parameters: the states, then the
/// estimated parameters in order.
pub(crate) fn augmented_vector<const NX: usize, const NP: usize, const M: usize>(
    x: &SVector<f64, NX>,
    p: &SVector<f64, NP>,
    estimated: &[usize],
) -> SVector<f64, M> {
    let mut a = SVector::<f64, M>::zeros();
    a.fixed_rows_mut::<NX>(0).copy_from(x);
    for (j, &k) in estimated.iter().enumerate() {
        a[NX + j] = p[k];
    }
    a
}

/// The NEES e' P^-1 e of the marginal over the components marked in `which`: the unmarked ones
/// are decoupled with a zero error and a unit variance, so their values never matter. `None` if a
/// marked error is not finite or P's marked block is not positive definite.
pub(crate) fn marginal_nees<const N: usize>(
    mut e: SVector<f64, N>,
    p: &SMatrix<f64, N, N>,
    which: &[bool; N],
) -> Option<f64> {
    let mut marginal = SMatrix::<f64, N, N>::identity();
    for i in 0..N {
        if !which[i] {
            e[i] = 0.0;
            continue;
        }
        for j in (0..N).filter(|&j| which[j]) {
            marginal[(i, j)] = p[(i, j)];
        }
    }
    if e.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let chol = marginal.cholesky()?;
    Some(e.dot(&chol.solve(&e)))
}

/// Rejects an innovation whose NIS exceeds the gate's threshold; a NaN NIS fails it too.
pub(crate) fn check_gate<const NZ: usize>(
    observation: &'static str,
    innovation: &Innovation<NZ>,
    gate: Option<f64>,
) -> Result<(), EstimatorError> {
    // A NaN NIS compares as neither.
    let within = |threshold: f64| {
        matches!(innovation.nis.partial_cmp(&threshold), Some(core::cmp::Ordering::Less | core::cmp::Ordering::Equal))
    };
    match gate {
        Some(threshold) if !within(threshold) => {
            Err(EstimatorError::Gated { observation, nis: innovation.nis, threshold })
        }
        _ => Ok(()),
    }
}

impl<const N: usize, const NZ: usize> Linearised<N, NZ> {
    /// The correction K r of the mean and the Joseph-form covariance, with K = P H' S^-1.
    pub(crate) fn correction(&self, p: &SMatrix<f64, N, N>) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
        // K as the solution of S K' = H P (S and P are symmetric).
        let k = self.chol.solve(&self.gain.pht.transpose()).transpose();
        // Joseph form: stays symmetric positive semi-definite even when K is not the optimal gain.
        (k * self.innovation.residual, covariance::joseph(p, &self.h, &self.r, &k, &self.gain))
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
        let x = Self::CHART.boxplus(&self.x, &dx);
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
        let x = Self::CHART.boxplus(&self.x, d);
        check_finite(&x, &<F::Augmented as NamedVector<N>>::NAMES, |name, _| EstimatorError::NonFiniteResult {
            step: "retract",
            name,
        })?;
        self.x = x;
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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    /// The Jacobi decomposition against nalgebra's (dynamically sized) one, on random symmetric
    /// matrices: the same eigenvalues, and V L V' gives the matrix back.
    #[test]
    fn jacobi_eigen_agrees_with_nalgebra() {
        let mut seed = 3_u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for _ in 0..200 {
            let a = SMatrix::<f64, 5, 5>::from_fn(|_, _| next());
            let m = a + a.transpose();
            let (l, v) = symmetric_eigen(&m);
            assert!((v * SMatrix::<f64, 5, 5>::from_diagonal(&l) * v.transpose() - m).norm() < 1e-13);
            assert!((v.transpose() * v - SMatrix::<f64, 5, 5>::identity()).norm() < 1e-13);
            let mut ours: Vec<f64> = l.iter().copied().collect();
            let mut theirs: Vec<f64> = nalgebra::DMatrix::from_column_slice(5, 5, m.as_slice())
                .symmetric_eigen()
                .eigenvalues
                .iter()
                .copied()
                .collect();
            ours.sort_by(f64::total_cmp);
            theirs.sort_by(f64::total_cmp);
            for (a, b) in ours.iter().zip(&theirs) {
                assert!((a - b).abs() < 1e-13, "{ours:?} vs {theirs:?}");
            }
        }
    }

    /// Equal diagonal entries (theta = 0, the 45 degree rotation), as a sigma^2 I prior with a
    /// correlation has: eigenvalues 1 -+ c in closed form.
    #[test]
    fn jacobi_eigen_handles_equal_diagonal_entries() {
        for c in [1e-3, 0.5, -0.9] {
            let m = Matrix3::new(1.0, c, 0.0, c, 1.0, 0.0, 0.0, 0.0, 2.0);
            let (l, v) = symmetric_eigen(&m);
            let mut l: Vec<f64> = l.iter().copied().collect();
            l.sort_by(f64::total_cmp);
            let mut expected = [1.0 - c.abs(), 1.0 + c.abs(), 2.0];
            expected.sort_by(f64::total_cmp);
            for (a, b) in l.iter().zip(expected) {
                assert!((a - b).abs() < 1e-15, "{l:?} vs {expected:?}");
            }
            assert!((v.transpose() * v - Matrix3::identity()).norm() < 1e-15);
        }
    }

    /// The smallest eigenvalue of a symmetric matrix, by nalgebra's decomposition (independent of
    /// the Jacobi sweeps the check uses).
    fn smallest_eigenvalue(p: &Matrix3<f64>) -> f64 {
        nalgebra::DMatrix::from_column_slice(3, 3, p.as_slice()).symmetric_eigen().eigenvalues.min()
    }

    const NAMES: [&str; 3] = ["a", "b", "c"];

    /// The rule of `checked_covariance`: below zero by more than N eps times the largest magnitude
    /// is refused, within it is accepted and stored repaired. A diagonal P has its eigenvalues
    /// exactly, so the variance check (the same tolerance) is tested at the boundary itself.
    #[test]
    fn a_covariance_indefinite_beyond_rounding_is_refused_and_within_it_repaired() {
        let tolerance = 3.0 * f64::EPSILON * 2.0;
        let diag = |c: f64| Matrix3::from_diagonal(&Vector3::new(2.0, 1.0, c));
        let err = checked_covariance(&diag(-1.01 * tolerance), &NAMES, "f").unwrap_err();
        assert_eq!(
            err,
            EstimatorError::InvalidInit { field: "covariance", name: "c", reason: "a variance must not be negative" }
        );
        let stored = checked_covariance(&diag(-0.99 * tolerance), &NAMES, "f").expect("within rounding");
        // Raised as a step's repair raises it: to 1e-14 of the largest, nothing else moved.
        assert_eq!(stored, diag(2e-14));
        assert_eq!(checked_covariance(&diag(0.0), &NAMES, "f").expect("semi-definite"), diag(0.0));
        // Rotated: an eigenvalue of -1e-9 beside 1 is refused, with its value; one of -1e-17 is
        // accepted and stored with none negative.
        let q = nalgebra::Rotation3::from_euler_angles(0.4, -1.1, 2.3).into_inner();
        let rotated = |c: f64| symmetrise(&(q * diag(c) * q.transpose()));
        match checked_covariance(&rotated(-1e-9), &NAMES, "f") {
            Err(EstimatorError::NotPositiveSemiDefinite { filter: "f", smallest, tolerance: t }) => {
                assert!((smallest + 1e-9).abs() < 1e-14, "{smallest}");
                assert!((t - tolerance).abs() < 1e-15 * tolerance, "{t}");
            }
            other => panic!("{other:?}"),
        }
        for c in [-1e-17, -0.25 * tolerance] {
            let stored = checked_covariance(&rotated(c), &NAMES, "f").expect("within rounding");
            assert!(smallest_eigenvalue(&stored) > 0.0, "{c}: {stored}");
            assert!(stored.cholesky().is_some());
            assert!((stored - rotated(c)).abs().max() < 1e-13, "{c}: moved by {}", (stored - rotated(c)).abs().max());
        }
        // Beyond the rounding by a margin the rounding cannot close: four times the tolerance.
        assert!(matches!(
            checked_covariance(&rotated(-4.0 * tolerance), &NAMES, "f"),
            Err(EstimatorError::NotPositiveSemiDefinite { .. })
        ));
        // The message names the filter and the value.
        let err = checked_covariance(&rotated(-1e-9), &NAMES, "BiasEkf").unwrap_err();
        let EstimatorError::NotPositiveSemiDefinite { smallest, .. } = err else { panic!("{err:?}") };
        let named = format!("`BiasEkf` is not positive semi-definite: smallest eigenvalue {smallest:e}, below");
        assert!(err.to_string().contains(&named), "{err}");
    }

    /// The repair raises only the eigenvalues below the floor, and moves P by no more than that.
    #[test]
    fn positive_definite_lifts_only_what_is_below_the_floor() {
        let q = nalgebra::Rotation3::from_euler_angles(0.3, -0.2, 0.7).into_inner();
        let p: Matrix3<f64> = q * Matrix3::from_diagonal(&Vector3::new(-1e-20, 1.0, 2.0)) * q.transpose();
        assert!(p.cholesky().is_none());
        let r = positive_definite(&p);
        assert!(r.cholesky().is_some());
        assert!((r - p).norm() < 1e-13, "moved by {}", (r - p).abs().max());
        let eig = symmetric_eigen(&r).0;
        assert!((eig.min() - 2e-14).abs() < 1e-15, "smallest eigenvalue {}", eig.min());
        // An already positive definite P comes back as it was, to rounding.
        let spd = Matrix3::new(2.0, 0.5, 0.0, 0.5, 1.0, 0.1, 0.0, 0.1, 0.5);
        assert!((positive_definite(&spd) - spd).norm() < 1e-14);
    }
}
