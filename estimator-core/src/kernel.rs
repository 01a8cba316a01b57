//! What every filter kind shares: a measurement validated and linearised, the Kalman correction
//! in Joseph form, a step's result checked and committed (P repaired when rounding made it
//! indefinite), the marginal NEES, the gate, and the checks of a filter's initial values. The
//! filter (`ekf`) takes from here what does not depend on its chart.

use crate::angle::wrap_angles;
use crate::chart::Chart;
use crate::covariance;
use crate::error::EstimatorError;
use crate::model::{Model, NamedVector, Observation};
use crate::noise::{InputNoise, ProcessNoise, StepNoise};
use crate::scalar::{KernelScalar, all_finite};
use crate::validation::{check_finite, check_std};
use nalgebra::{SMatrix, SVector};

/// The innovation of one update, for gating and logging, in the filter's scalar `S`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation<const NZ: usize, S = f64> {
    /// z - h(x), with angle outputs wrapped to (-pi, pi].
    pub residual: SVector<S, NZ>,
    /// S = H P H' + R.
    pub covariance: SMatrix<S, NZ, NZ>,
    /// Normalised innovation squared, residual' S^-1 residual; chi-square with NZ degrees of freedom
    /// when the filter is consistent.
    pub nis: S,
}

/// A validated measurement, linearised at the current estimate.
pub(crate) struct Linearised<const N: usize, const NZ: usize, S: KernelScalar = f64> {
    pub(crate) innovation: Innovation<NZ, S>,
    h: SMatrix<S, NZ, N>,
    /// P H', S and the columns H reads.
    gain: covariance::Gain<N, NZ, S>,
    /// The measurement variances, diag(R).
    r: SVector<S, NZ>,
    chol: nalgebra::Cholesky<S, nalgebra::Const<NZ>>,
}

/// A measurement's values and data after the checks every update makes: finite, angles within
/// +-1e6 rad, `#[positive]` outputs above zero, data finite.
pub(crate) fn validated_measurement<O, const NX: usize, const NP: usize, const NZ: usize, const ND: usize>(
    z: &O,
    data: &O::Data,
) -> Result<(SVector<f64, NZ>, SVector<f64, ND>), EstimatorError>
where
    O: Observation<NX, NP, NZ, ND>,
{
    let observation = O::NAME;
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
    Ok((z, d))
}

/// Validates a measurement of `O` and linearises it through `jacobian` (h and H at the estimate,
/// in the covariance's coordinates): the residual, S, its factor and the NIS. Changes nothing.
/// `std` holds the measurement's standard deviations, in the filter's scalar.
#[inline(always)]
pub(crate) fn linearise_measurement<
    O,
    S: KernelScalar,
    const NX: usize,
    const NP: usize,
    const N: usize,
    const NZ: usize,
    const ND: usize,
>(
    p: &SMatrix<S, N, N>,
    z: &O,
    data: &O::Data,
    std: &SVector<S, NZ>,
    jacobian: impl FnOnce(&O::Data) -> (SVector<S, NZ>, SMatrix<S, NZ, N>),
) -> Result<Linearised<N, NZ, S>, EstimatorError>
where
    O: Observation<NX, NP, NZ, ND>,
{
    let observation = O::NAME;
    let r = std.component_mul(std);
    let (z, _) = validated_measurement(z, data)?;
    let (h_value, h) = jacobian(data);

    if !(all_finite(h_value.iter()) & all_finite(h.iter())) {
        return Err(EstimatorError::NonFiniteResult { step: "update", name: observation });
    }
    let mut residual = z.map(S::from) - h_value;
    wrap_angles(&mut residual, &O::ANGLES);
    let gain = covariance::innovation_covariance(p, &h, &r);
    let s = gain.s;
    if !all_finite(s.iter()) {
        return Err(EstimatorError::SingularInnovation { observation });
    }
    let chol = s.cholesky().ok_or(EstimatorError::SingularInnovation { observation })?;
    let nis = residual.dot(&chol.solve(&residual));
    Ok(Linearised { innovation: Innovation { residual, covariance: s, nis }, h, gain, r, chol })
}

impl<const N: usize, const NZ: usize, S: KernelScalar> Linearised<N, NZ, S> {
    /// ln det S / 2, the sum of the logarithms of the factor's diagonal: with half the NIS, what
    /// the measurement adds to -ln L (less NZ ln(2 pi) / 2).
    pub(crate) fn half_ln_det(&self) -> S {
        crate::scalar::sum((0..NZ).map(|i| self.chol.l()[(i, i)].ln()))
    }

    /// The iterated update's Gauss-Newton target from an iterate e (on the tangent space at the
    /// prior mean, h linearised at the iterate): K (r + H e), the prior's correction by the
    /// measurement linearised there.
    pub(crate) fn target_about(&self, e: &SVector<S, N>) -> SVector<S, N> {
        let k = self.chol.solve(&self.gain.pht.transpose()).transpose();
        k * (self.innovation.residual + self.h * e)
    }

    /// The measurement's share of the update's MAP cost: r' R^-1 r.
    pub(crate) fn measurement_cost(&self) -> S {
        crate::scalar::sum((0..NZ).map(|i| self.innovation.residual[i] * self.innovation.residual[i] / self.r[i]))
    }

    /// The correction K r of the mean and the Joseph-form covariance, with K = P H' S^-1.
    #[inline(always)]
    pub(crate) fn correction(&self, p: &SMatrix<S, N, N>) -> (SVector<S, N>, SMatrix<S, N, N>) {
        // K as the solution of S K' = H P (S and P are symmetric).
        let k = self.chol.solve(&self.gain.pht.transpose()).transpose();
        // Joseph form: stays symmetric positive semi-definite even when K is not the optimal gain.
        (k * self.innovation.residual, covariance::joseph(p, &self.h, &self.r, &k, &self.gain))
    }
}

/// Rejects an innovation whose NIS exceeds the gate's threshold; a NaN NIS fails it too.
pub(crate) fn check_gate<S: KernelScalar, const NZ: usize>(
    observation: &'static str,
    innovation: &Innovation<NZ, S>,
    gate: Option<f64>,
) -> Result<(), EstimatorError> {
    let nis = innovation.nis.re();
    // A NaN NIS compares as neither.
    let within = |threshold: f64| {
        matches!(nis.partial_cmp(&threshold), Some(core::cmp::Ordering::Less | core::cmp::Ordering::Equal))
    };
    match gate {
        Some(threshold) if !within(threshold) => Err(EstimatorError::Gated { observation, nis, threshold }),
        _ => Ok(()),
    }
}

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

/// A step's result as a filter stores it: its P, and whether rounding had left P indefinite so
/// that it was repaired (raised to an eigenvalue floor, see `positive_definite`). An error names
/// the first non-finite component of the mean, or of P (by column).
/// Whether a step's result is the ordinary one: finite, and a Cholesky factor of P exists (the
/// test `nees` relies on).
#[inline]
pub(crate) fn ordinary<S: KernelScalar, const M: usize, const N: usize>(
    x: &SVector<S, M>,
    p: &SMatrix<S, N, N>,
) -> bool {
    all_finite(x.iter()) & all_finite(p.iter()) && S::definite(p)
}

pub(crate) fn committed<S: KernelScalar, const M: usize, const N: usize>(
    step: &'static str,
    x: &SVector<S, M>,
    p: SMatrix<S, N, N>,
    mean_names: &[&'static str; M],
    covariance_names: &[&'static str; N],
) -> Result<(SMatrix<S, N, N>, bool), EstimatorError> {
    if ordinary(x, &p) {
        return Ok((p, false));
    }
    repaired(step, x, &p, mean_names, covariance_names)
}

/// The rare rest of [`committed`]: name what is not finite, or repair P. Kept out of line so that
/// the ordinary step stays small enough to inline.
#[cold]
#[inline(never)]
fn repaired<S: KernelScalar, const M: usize, const N: usize>(
    step: &'static str,
    x: &SVector<S, M>,
    p: &SMatrix<S, N, N>,
    mean_names: &[&'static str; M],
    covariance_names: &[&'static str; N],
) -> Result<(SMatrix<S, N, N>, bool), EstimatorError> {
    if let Some(i) = x.iter().position(|a| !a.re().is_finite()) {
        return Err(EstimatorError::NonFiniteResult { step, name: mean_names[i] });
    }
    if let Some(k) = p.iter().position(|a| !a.re().is_finite()) {
        return Err(EstimatorError::NonFiniteResult { step, name: covariance_names[k % N] });
    }
    let p = S::repaired(p).ok_or(EstimatorError::IndefiniteCovariance { step })?;
    Ok((p, true))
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

/// The mean moved through the chart, x (+) d, after checking that it is finite (naming the first
/// component that is not): what every filter's `retract` stores.
pub(crate) fn retracted<const M: usize, const N: usize>(
    chart: &Chart<M, N>,
    x: &SVector<f64, M>,
    d: &SVector<f64, N>,
    names: &[&'static str; M],
) -> Result<SVector<f64, M>, EstimatorError> {
    let x = chart.boxplus(x, d);
    check_finite(&x, names, |name, _| EstimatorError::NonFiniteResult { step: "retract", name })?;
    Ok(x)
}
