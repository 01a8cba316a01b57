//! Maximum-likelihood (prediction-error) estimation over a whole log: the constant parameters,
//! and optionally the noise densities, that make the filter's innovations most likely,
//!
//! -ln L(theta) = 1/2 sum_k [ln det S_k + nu_k' S_k^-1 nu_k + nz ln 2 pi],
//!
//! with nu_k and S_k the innovations and their covariances of the production filter run at
//! theta: the batch takes an [`Ekf`] as the user built it and runs that filter's own step
//! ([`Ekf`] is generic over its scalar, [`KernelScalar`]), so its likelihood is the filter's by
//! construction, rotations, angles and transformed parameters included. The gradient is exact:
//! the filter runs in dual numbers of theta (num-dual), its Jacobians in dual numbers nested
//! inside those. The solver is argmin's L-BFGS with a More-Thuente line search; the uncertainty
//! is the inverse of the Hessian, by central differences of the exact gradient (the observed
//! Fisher information).
//!
//! theta holds known parameters of the filter (not those it estimates online) and, with
//! [`Tune`], the noises: measurement standard deviations, random-walk densities per degree of
//! freedom and input densities, estimated as their logarithms so that they stay positive; their
//! sigmas are reported through the transform (the delta method).

mod schedule;

use super::OfflineError;
use crate::ekf::Ekf;
use crate::error::EstimatorError;
use crate::filter::InputOf;
use crate::model::{Filter, Model, NamedVector, Observation};
use crate::scalar::KernelScalar;
use argmin::core::{CostFunction, Executor, Gradient, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use core::cell::Cell;
use nalgebra::SVector;
use num_dual::{DualSVec64, DualVec};
use std::rc::Rc;

/// One event of a log, in time order.
#[derive(Debug, Clone, PartialEq)]
pub enum Event<U, Z, D> {
    /// Advance by `dt` seconds under `input`.
    Predict {
        /// The input over the step.
        input: U,
        /// The step \[s\].
        dt: f64,
    },
    /// A measurement at the current time.
    Update {
        /// The measurement.
        z: Z,
        /// Its per-measurement data.
        data: D,
    },
}

/// Which noise densities to estimate beside the parameters. Only the components given a nonzero
/// starting value are estimated.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Tune {
    /// The measurement noise standard deviations.
    pub measurement: bool,
    /// The process noise densities of the states.
    pub process: bool,
    /// The input noise densities.
    pub input: bool,
}

/// One event of filter `F`'s log of observation `O`.
pub type LogEvent<
    F,
    O,
    const NX: usize,
    const NU: usize,
    const NP: usize,
    const M: usize,
    const N: usize,
    const NZ: usize,
    const ND: usize,
> = Event<InputOf<Ekf<F, NX, NU, NP, M, N>, NX, NU, NP, M, N>, O, <O as Observation<NX, NP, NZ, ND>>::Data>;

/// A batch problem: the filter, a log of its inputs and of one observation's measurements, and
/// the names of the known parameters to estimate.
///
/// # Example
///
/// A speed decaying at a rate c = 0.8 that the filter holds at 0.5: the fit finds it from 50
/// readings, its sigma from the likelihood's curvature.
///
/// ```
/// use estimator_core::offline::batch::{Batch, Event};
/// use estimator_core::{InputNoise, ProcessNoise};
///
/// estimator_core::model! {
///     pub model Drag {
///         states { v }
///         params { c = 0.5 }
///         process(dt) { v = v - dt * c * v; }
///         observation Speed() { s = v; }
///         filter DragEkf estimates {}
///     }
/// }
///
/// let filter = DragEkf::new(DragEkfInit {
///     mean: DragEkfAugmented { v: 1.0 },
///     std: DragEkfAugmented { v: 0.01 },
///     process_noise: ProcessNoise::default(),
///     input_noise: InputNoise::Density(DragInput {}),
///     params: DragParams::default(),
///     measurement_noise: DragNoise { speed: Speed { s: 0.01 } },
/// })?;
/// let (mut v, mut log) = (1.0_f64, Vec::new());
/// for k in 0..50 {
///     v -= 0.1 * 0.8 * v;
///     let wobble = 0.01 * [0.3, -1.1, 0.7, 1.4, -0.6][k % 5]; // a fixed noise sequence
///     log.push(Event::Predict { input: DragInput {}, dt: 0.1 });
///     log.push(Event::Update { z: Speed { s: v + wobble }, data: SpeedData {} });
/// }
/// let fit = Batch::new(&filter, &log, &["c"]).solve(100)?;
/// let c = &fit.estimates[0];
/// assert_eq!(c.name, "c");
/// assert!((c.value - 0.8).abs() < 3.0 * c.sigma && c.sigma < 0.05, "{c:?}");
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct Batch<
    'a,
    F,
    O,
    const NX: usize,
    const NU: usize,
    const NP: usize,
    const M: usize,
    const N: usize,
    const NZ: usize,
    const ND: usize,
> where
    F: Filter<NX, NU, NP, M, N>,
    O: Observation<NX, NP, NZ, ND>,
{
    filter: Ekf<F, NX, NU, NP, M, N>,
    log: &'a [LogEvent<F, O, NX, NU, NP, M, N, NZ, ND>],
    estimate: &'a [&'static str],
    tune: Tune,
    skip: Option<&'a [bool]>,
}

/// One estimated quantity.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// "k1", "sigma angle", "q omega", ...
    pub name: String,
    /// The maximum-likelihood value.
    pub value: f64,
    /// Its standard deviation from the inverse Hessian (infinite in a direction the log does
    /// not determine, see [`Convergence::undetermined`]): right where the model is.
    pub sigma: f64,
    /// Its standard deviation from the sandwich, [`Batch::robust_covariance`]: right also where
    /// the model's noise is not (innovations that are not white). NaN where the Hessian is not
    /// positive definite.
    pub robust_sigma: f64,
}

/// The result of [`Batch::solve`].
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// Parameters, then the tuned noises, in the order of [`Batch::names`].
    pub estimates: Vec<Estimate>,
    /// -ln L at the optimum.
    pub negative_log_likelihood: f64,
    /// Measurements fused at the optimum.
    pub measurements: usize,
    /// L-BFGS iterations.
    pub iterations: u64,
    /// Cost and gradient evaluations.
    pub evaluations: u64,
    /// theta at the optimum (the noises as logarithms).
    pub theta: Vec<f64>,
    /// The covariance of theta, the inverse Hessian (entries in an undetermined direction
    /// infinite on the diagonal; see [`Convergence::undetermined`]).
    pub covariance: Vec<Vec<f64>>,
    /// Whether theta is the optimum, and how far it may be from it.
    pub convergence: Convergence,
}

/// How far a fit's theta may be from the optimum of -ln L, from the gradient g and the Hessian H
/// there: the Newton step H^-1 g, which reaches the optimum of the quadratic that -ln L is near
/// its minimum, measured in each entry's sigma.
#[derive(Debug, Clone, PartialEq)]
pub struct Convergence {
    /// Every entry's Newton step is within [`STEP_TOLERANCE`] of its sigma, and every direction
    /// of theta is determined: the estimates are the optimum's, to a small fraction of their
    /// sigmas.
    pub converged: bool,
    /// The Newton step of each entry of theta, in units of its sigma (NaN where H is not positive
    /// definite, which a minimum's is).
    pub newton_step: Vec<f64>,
    /// |g| at theta, in theta's own units (the noises' logarithms).
    pub gradient_norm: f64,
    /// The combinations of theta the log leaves undetermined, in its entries' names (a flat
    /// direction of -ln L: two parameters that enter only as a product, "0.71 a - 0.71 b", whose
    /// sigmas are infinite; or a noise the log cannot pin, "sigma angle", flat or pinned to no
    /// better than a factor of 20 either way, [`LOG_SIGMA_LIMIT`]).
    pub undetermined: Vec<String>,
    /// How often the quasi-Newton solver was restarted from where it stopped, and the Newton
    /// steps taken after it (each with the Hessian by differences of the exact gradient).
    pub restarts: u32,
    /// See [`restarts`](Self::restarts).
    pub newton_steps: u32,
}

/// The sigma of a noise's logarithm beyond which the log does not determine the noise (a factor
/// of e^3 = 20 either way).
pub const LOG_SIGMA_LIMIT: f64 = 3.0;

/// The Newton step, in units of an entry's sigma, below which a fit has converged.
pub const STEP_TOLERANCE: f64 = 0.01;

impl Solution {
    /// Akaike's information criterion, 2 k + 2 (-ln L): lower is better, for comparing models
    /// fitted to the same log.
    pub fn aic(&self) -> f64 {
        2.0 * self.theta.len() as f64 + 2.0 * self.negative_log_likelihood
    }

    /// The Bayesian information criterion, k ln n + 2 (-ln L), with n the measurements.
    pub fn bic(&self) -> f64 {
        self.theta.len() as f64 * (self.measurements.max(1) as f64).ln() + 2.0 * self.negative_log_likelihood
    }
}

/// The gradient and Hessian at a theta, and what follows from them.
struct Curvature {
    gradient: Vec<f64>,
    covariance: Vec<Vec<f64>>,
    /// H^-1 g, where H is positive definite and every direction determined.
    step: Option<Vec<f64>>,
    newton_step: Vec<f64>,
    undetermined: Vec<String>,
    evaluations: u64,
}

impl Curvature {
    fn converged(&self) -> bool {
        self.undetermined.is_empty()
            && self.newton_step.iter().all(|s| {
                matches!(
                    s.abs().partial_cmp(&STEP_TOLERANCE),
                    Some(core::cmp::Ordering::Less | core::cmp::Ordering::Equal)
                )
            })
    }
}

/// What theta holds, slot by slot.
#[derive(Debug, Clone, Copy)]
enum Slot {
    Param(usize),
    MeasurementStd(usize),
    ProcessDensity(usize),
    InputDensity(usize),
}

/// The most unknowns one batch estimates: one dual-number width per count is compiled.
pub const MAX_UNKNOWNS: usize = 8;

impl<
    'a,
    F,
    O,
    const NX: usize,
    const NU: usize,
    const NP: usize,
    const M: usize,
    const N: usize,
    const NZ: usize,
    const ND: usize,
> Batch<'a, F, O, NX, NU, NP, M, N, NZ, ND>
where
    F: Filter<NX, NU, NP, M, N>,
    O: Observation<NX, NP, NZ, ND, Noise = <F::Model as Model<NX, NU, NP>>::Noise>,
{
    /// The problem of fitting the known parameters named in `estimate` to `log`, with `filter`
    /// run from the state it is in (its mean and covariance are the prior of the log's start),
    /// its noises as it holds them. Nothing is estimated beside the parameters until
    /// [`tune`](Self::tune) says so.
    pub fn new(
        filter: &Ekf<F, NX, NU, NP, M, N>,
        log: &'a [LogEvent<F, O, NX, NU, NP, M, N, NZ, ND>],
        estimate: &'a [&'static str],
    ) -> Self {
        Self { filter: filter.clone(), log, estimate, tune: Tune::default(), skip: None }
    }

    /// Which noises to estimate beside the parameters, from the filter's values.
    pub fn tune(self, tune: Tune) -> Self {
        Self { tune, ..self }
    }

    /// Updates left out of every evaluation, one flag per `Update` event in log order (true:
    /// left out); [`Batch::outliers`] finds the ones a chi-square gate rejects at the start. The
    /// set is fixed: gating at each theta would let the fit shrink a noise and gate away whatever
    /// then fails to fit.
    pub fn skip(self, skip: &'a [bool]) -> Self {
        Self { skip: Some(skip), ..self }
    }

    /// The measurement standard deviations the filter holds for `O`.
    fn measurement_std(&self) -> SVector<f64, NZ> {
        use crate::filter::KalmanFilter;
        O::noise_std(self.filter.measurement_noise()).to_vector()
    }

    fn slots(&self) -> Result<Vec<Slot>, OfflineError> {
        let names = <<F::Model as Model<NX, NU, NP>>::Params as NamedVector<NP>>::NAMES;
        let model = <F::Model as Model<NX, NU, NP>>::NAME;
        let mut slots = Vec::new();
        for name in self.estimate {
            let k = names.iter().position(|n| n == name).ok_or(OfflineError::UnknownParameter { model, name })?;
            if F::ESTIMATED.contains(&k) {
                return Err(OfflineError::EstimatedOnline { filter: F::NAME, name });
            }
            slots.push(Slot::Param(k));
        }
        let (_, walk, input) = self.filter.known_params_and_noise();
        let z = self.measurement_std();
        if self.tune.measurement {
            slots.extend((0..NZ).filter(|&i| z[i] > 0.0).map(Slot::MeasurementStd));
        }
        if self.tune.process {
            slots.extend((0..N).filter(|&i| walk[i] > 0.0).map(Slot::ProcessDensity));
        }
        if self.tune.input {
            slots.extend((0..NU).filter(|&i| input[i] > 0.0).map(Slot::InputDensity));
        }
        if slots.is_empty() || slots.len() > MAX_UNKNOWNS {
            return Err(OfflineError::Solver(format!(
                "{} unknowns: a batch estimates 1 to {MAX_UNKNOWNS}",
                slots.len()
            )));
        }
        Ok(slots)
    }

    /// The names of theta's entries: a parameter's own, "sigma `<output>`", "q `<degree of freedom>`"
    /// and "q <input>".
    pub fn names(&self) -> Result<Vec<String>, OfflineError> {
        let p = <<F::Model as Model<NX, NU, NP>>::Params as NamedVector<NP>>::NAMES;
        let (t, u) =
            (<F::Tangent as NamedVector<N>>::NAMES, <<F::Model as Model<NX, NU, NP>>::Input as NamedVector<NU>>::NAMES);
        Ok(self
            .slots()?
            .iter()
            .map(|s| match *s {
                Slot::Param(k) => p[k].to_string(),
                Slot::MeasurementStd(i) => format!("sigma {}", O::NAMES[i]),
                Slot::ProcessDensity(i) => format!("q {}", t[i]),
                Slot::InputDensity(i) => format!("q {}", u[i]),
            })
            .collect())
    }

    /// theta at the filter's values (noises as logarithms).
    pub fn start(&self) -> Result<Vec<f64>, OfflineError> {
        let (p, walk, input) = self.filter.known_params_and_noise();
        let z = self.measurement_std();
        Ok(self
            .slots()?
            .iter()
            .map(|s| match *s {
                Slot::Param(k) => p[k],
                Slot::MeasurementStd(i) => z[i].ln(),
                Slot::ProcessDensity(i) => walk[i].ln(),
                Slot::InputDensity(i) => input[i].ln(),
            })
            .collect())
    }

    /// -ln L at theta, and the measurements fused.
    pub fn negative_log_likelihood(&self, theta: &[f64]) -> Result<(f64, usize), OfflineError> {
        let slots = self.slots()?;
        self.run::<f64>(&slots, theta, None).map(|(v, n, _)| (v, n))
    }

    /// The updates a chi-square gate at `threshold` rejects when the filter runs at the starting
    /// values, as the online filter would: a flag per `Update` event, for [`Batch::skip`].
    pub fn outliers(&self, threshold: f64) -> Result<Vec<bool>, OfflineError> {
        let slots = self.slots()?;
        Ok(self.run::<f64>(&slots, &self.start()?, Some(threshold))?.2)
    }

    /// -ln L and its exact gradient at theta.
    pub fn value_and_gradient(&self, theta: &[f64]) -> Result<(f64, Vec<f64>), OfflineError> {
        let slots = self.slots()?;
        self.dual_pass(&slots, theta, false).map(|(value, gradient, _)| (value, gradient))
    }

    /// Each fused update's score, the gradient of its term of -ln L by theta, in log order.
    fn scores(&self, slots: &[Slot], theta: &[f64]) -> Result<Vec<Vec<f64>>, OfflineError> {
        self.dual_pass(slots, theta, true).map(|(_, _, scores)| scores)
    }

    /// The filter over the log in dual numbers of theta's entries: -ln L, its gradient, and, if
    /// `keep_scores`, each fused update's score. One dual-number width per count of unknowns.
    fn dual_pass(&self, slots: &[Slot], theta: &[f64], keep_scores: bool) -> DualPass {
        if theta.len() != slots.len() {
            return Err(OfflineError::Solver(format!(
                "theta has {} entries, the problem {}",
                theta.len(),
                slots.len()
            )));
        }
        macro_rules! width {
            ($($k:literal)*) => {
                match theta.len() {
                    $($k => self.dual_pass_of::<$k>(slots, theta, keep_scores),)*
                    n => Err(OfflineError::Solver(format!("theta has {n} entries: a batch estimates 1 to {MAX_UNKNOWNS}"))),
                }
            };
        }
        width!(1 2 3 4 5 6 7 8)
    }

    fn dual_pass_of<const K: usize>(&self, slots: &[Slot], theta: &[f64], keep_scores: bool) -> DualPass {
        let derivative = |d: DualSVec64<K>| -> Vec<f64> {
            d.eps.unwrap_generic(nalgebra::Const::<K>, nalgebra::Const::<1>).iter().copied().collect()
        };
        let mut scores = Vec::new();
        let (value, _, _) = self.run_terms::<DualSVec64<K>>(slots, &dual_theta::<K>(theta), None, &mut |l| {
            if keep_scores {
                scores.push(derivative(l));
            }
        })?;
        Ok((value.re, derivative(value), scores))
    }

    /// The misspecification-robust covariance of theta, H^-1 B H^-1 (the sandwich of White,
    /// 1982), with B the variance of the summed scores by Newey and West's (1987) estimator:
    /// the scores' autocovariances up to lag L = ceil(n^(1/3)) weighted by 1 - j / (L + 1). Where
    /// the model is right the scores of a prediction-error likelihood are uncorrelated with
    /// variance H, and the sandwich is H^-1; where it is wrong (innovations that are not white, a
    /// noise that is not the declared one) B is not H, and only the sandwich's sigma covers.
    /// `None` where H is not positive definite.
    pub fn robust_covariance(&self, theta: &[f64]) -> Result<Option<Vec<Vec<f64>>>, OfflineError> {
        let Some(inverse) = self.hessian(theta)?.cholesky().map(|c| c.inverse()) else { return Ok(None) };
        self.sandwich(theta, &inverse).map(Some)
    }

    /// H^-1 B H^-1 at theta, from H^-1.
    fn sandwich(&self, theta: &[f64], inverse: &nalgebra::DMatrix<f64>) -> Result<Vec<Vec<f64>>, OfflineError> {
        let slots = self.slots()?;
        let n = theta.len();
        let scores = self.scores(&slots, theta)?;
        let b = newey_west(&scores, n);
        let c = inverse * b * inverse;
        Ok((0..n).map(|i| (0..n).map(|j| c[(i, j)]).collect()).collect())
    }

    /// The filter over the log at theta, in scalar T (f64, or dual numbers of theta): -ln L, the
    /// updates fused, and, with a `gate`, which updates it rejected.
    fn run<T: KernelScalar>(
        &self,
        slots: &[Slot],
        theta: &[T],
        gate: Option<f64>,
    ) -> Result<(T, usize, Vec<bool>), OfflineError> {
        self.run_terms(slots, theta, gate, &mut |_| ())
    }

    /// [`run`](Self::run), handing each fused update's term of -ln L to `term` as it goes.
    fn run_terms<T: KernelScalar>(
        &self,
        slots: &[Slot],
        theta: &[T],
        gate: Option<f64>,
        term: &mut dyn FnMut(T),
    ) -> Result<(T, usize, Vec<bool>), OfflineError> {
        let theta_of =
            |wanted: &dyn Fn(&Slot) -> bool| slots.iter().zip(theta).find(|(s, _)| wanted(s)).map(|(_, &t)| t);
        let mut ekf = self.filter.in_scalar::<T>(
            |k, v| theta_of(&|s| matches!(s, Slot::Param(j) if *j == k)).unwrap_or(T::from(v)),
            |i, v| theta_of(&|s| matches!(s, Slot::ProcessDensity(j) if *j == i)).map_or(T::from(v), |t| t.exp()),
            |i, v| theta_of(&|s| matches!(s, Slot::InputDensity(j) if *j == i)).map_or(T::from(v), |t| t.exp()),
        );
        let z0 = self.measurement_std();
        let z_std = SVector::<T, NZ>::from_fn(|i, _| {
            theta_of(&|s| matches!(s, Slot::MeasurementStd(j) if *j == i)).map_or(T::from(z0[i]), |t| t.exp())
        });
        let mut nll = T::zero();
        let mut fused = 0;
        let mut rejected = Vec::new();
        let mut update = 0;
        let half_ln_2pi = T::from(0.5 * NZ as f64 * (2.0 * core::f64::consts::PI).ln());
        let failed = |event, source| OfflineError::Filter { event, source };
        for (event, e) in self.log.iter().enumerate() {
            match e {
                Event::Predict { input, dt } => ekf.step(&input.to_vector(), *dt).map_err(|e| failed(event, e))?,
                Event::Update { z, data } => {
                    update += 1;
                    if self.skip.is_some_and(|s| s.get(update - 1) == Some(&true)) {
                        if gate.is_some() {
                            rejected.push(true);
                        }
                        continue;
                    }
                    match ekf.correct(z, data, &z_std, gate) {
                        Ok((innovation, half_ln_det)) => {
                            let l = half_ln_det + innovation.nis * T::from(0.5) + half_ln_2pi;
                            term(l);
                            nll += l;
                            fused += 1;
                            if gate.is_some() {
                                rejected.push(false);
                            }
                        }
                        Err(EstimatorError::Gated { .. }) if gate.is_some() => rejected.push(true),
                        Err(e) => return Err(failed(event, e)),
                    }
                }
            }
            if !nll.re().is_finite() {
                return Err(failed(event, EstimatorError::NonFiniteResult { step: "likelihood", name: O::NAME }));
            }
        }
        Ok((nll, fused, rejected))
    }

    /// The maximum-likelihood estimate from the problem's starting values: L-BFGS until the
    /// gradient's norm is below 1e-6 or the cost changes by less than 1e-12, in theta scaled by the Hessian's diagonal at the start (a Newton step's size), so
    /// that a friction of 1e-4 and a log-noise of -6 are steps of one; then Newton steps with
    /// the Hessian until the [`Convergence`] test passes, and L-BFGS again from there (twice at
    /// most) where the Hessian is not positive definite: at most `max_iters` iterations and
    /// Newton steps in all.
    ///
    /// A result that is not the optimum is an error, [`OfflineError::NotConverged`], and so is
    /// one with a direction the log does not determine, [`OfflineError::Undetermined`]; both
    /// carry the partial result, which [`solve_partial`](Self::solve_partial) returns as it is.
    pub fn solve(&self, max_iters: u64) -> Result<Solution, OfflineError> {
        let solution = self.solve_partial(max_iters)?;
        let c = &solution.convergence;
        if !c.undetermined.is_empty() {
            return Err(OfflineError::Undetermined { directions: c.undetermined.clone(), partial: Box::new(solution) });
        }
        if !c.converged {
            let (iterations, gradient_norm) = (solution.iterations, c.gradient_norm);
            let step = c.newton_step.iter().fold(0.0f64, |m, s| if s.is_nan() { f64::NAN } else { m.max(s.abs()) });
            return Err(OfflineError::NotConverged { iterations, gradient_norm, step, partial: Box::new(solution) });
        }
        Ok(solution)
    }

    /// [`solve`](Self::solve)'s search, its result returned whether or not it converged: read
    /// [`Solution::convergence`] before trusting it.
    pub fn solve_partial(&self, max_iters: u64) -> Result<Solution, OfflineError> {
        let s = schedule::schedule(
            max_iters,
            self.start()?,
            |theta, budget| self.minimise(theta, None, budget).map(|(next, _, it, ev)| (next, it, ev)),
            |theta| self.curvature(theta),
            |theta, curvature| self.newton(theta, curvature),
        )?;
        self.summarise_at(s.theta, s.iterations, s.evaluations, s.curvature, s.restarts, s.newton_steps)
    }

    /// -ln L at theta, the cost the Newton steps and the backtracking read.
    fn cost(&self, theta: &[f64]) -> Result<f64, OfflineError> {
        self.negative_log_likelihood(theta).map(|(cost, _)| cost)
    }

    /// [`schedule::newton`] on -ln L, along the curvature's step.
    fn newton(&self, theta: &[f64], curvature: &Curvature) -> Result<Option<(Vec<f64>, u64)>, OfflineError> {
        schedule::newton(theta, curvature.step.as_deref(), |t| self.cost(t))
    }

    /// [`schedule::backtrack`] on -ln L.
    fn backtrack(&self, theta: &[f64], step: &[f64], at: f64) -> Option<(Vec<f64>, f64, u64)> {
        schedule::backtrack(theta, step, at, |t| self.cost(t).ok())
    }

    /// L-BFGS from `start` in Hessian-scaled coordinates, with entry `held.0` held at `held.1`
    /// if given: theta at the minimum, -ln L there, iterations, evaluations.
    fn minimise(
        &self,
        start: &[f64],
        held: Option<(usize, f64)>,
        max_iters: u64,
    ) -> Result<(Vec<f64>, f64, u64, u64), OfflineError> {
        let mut start = start.to_vec();
        if let Some((i, v)) = held {
            start[i] = v;
        }
        let scale = self.scale(&start)?;
        let at_start = self.negative_log_likelihood(&start)?.0;
        let free = start.len() - usize::from(held.is_some());
        let evaluations = Rc::new(Cell::new(0));
        let problem = Problem {
            batch: self,
            start: start.clone(),
            scale,
            held: held.map(|h| h.0),
            evaluations: evaluations.clone(),
            diverged: at_start + 1e3 * at_start.abs().max(1.0),
        };
        let to_theta = problem.mapping();
        if free == 0 {
            return Ok((start, at_start, 0, 1));
        }
        let solver = LBFGS::new(MoreThuenteLineSearch::new(), 7)
            .with_tolerance_grad(1e-6)
            .and_then(|s| s.with_tolerance_cost(1e-12))
            .map_err(|e| OfflineError::Solver(e.to_string()))?;
        let result = Executor::new(problem, solver)
            .configure(|state| state.param(vec![0.0; free]).max_iters(max_iters))
            .run()
            .map_err(|e| OfflineError::Solver(e.to_string()))?;
        let state = result.state();
        let best = state.get_best_param().cloned().ok_or_else(|| OfflineError::Solver("no estimate".into()))?;
        Ok((to_theta(&best), state.get_best_cost(), state.get_iter(), evaluations.get()))
    }

    /// 1 / sqrt of the Hessian's diagonal at theta (central differences of the exact gradient),
    /// or, where the curvature is not positive, a tenth of a parameter's size or of an e-fold of
    /// a noise.
    fn scale(&self, theta: &[f64]) -> Result<Vec<f64>, OfflineError> {
        let slots = self.slots()?;
        let mut out = Vec::with_capacity(theta.len());
        for i in 0..theta.len() {
            let fallback = match slots[i] {
                Slot::Param(_) => 0.1 * theta[i].abs().max(1e-3),
                _ => 0.1,
            };
            let h = 1e-5 * theta[i].abs().max(1e-3);
            let (mut up, mut down) = (theta.to_vec(), theta.to_vec());
            up[i] += h;
            down[i] -= h;
            let curvature = (self.value_and_gradient(&up)?.1[i] - self.value_and_gradient(&down)?.1[i]) / (2.0 * h);
            out.push(if curvature > 0.0 { 1.0 / curvature.sqrt() } else { fallback });
        }
        Ok(out)
    }

    /// The estimates, sigmas and criteria at theta, with its [`Convergence`].
    pub fn summarise(&self, theta: Vec<f64>, iterations: u64, evaluations: u64) -> Result<Solution, OfflineError> {
        let curvature = self.curvature(&theta)?;
        self.summarise_at(theta, iterations, evaluations, curvature, 0, 0)
    }

    fn summarise_at(
        &self,
        theta: Vec<f64>,
        iterations: u64,
        evaluations: u64,
        curvature: Curvature,
        restarts: u32,
        newton_steps: u32,
    ) -> Result<Solution, OfflineError> {
        let (nll, measurements) = self.negative_log_likelihood(&theta)?;
        let names = self.names()?;
        let slots = self.slots()?;
        let covariance = curvature.covariance.clone();
        // The sandwich where H is positive definite: H^-1 is then the covariance already taken.
        let robust = match curvature.step {
            Some(_) => {
                let n = theta.len();
                let inverse = nalgebra::DMatrix::from_fn(n, n, |i, j| covariance[i][j]);
                Some(self.sandwich(&theta, &inverse)?)
            }
            None => None,
        };
        let estimates = slots
            .iter()
            .enumerate()
            .map(|(i, slot)| {
                let sd = covariance[i][i].sqrt();
                let robust_sd = robust.as_ref().map_or(f64::NAN, |c| c[i][i].sqrt());
                let (value, sigma, robust_sigma) = match slot {
                    Slot::Param(_) => (theta[i], sd, robust_sd),
                    // The delta method through sigma = exp(theta).
                    _ => (theta[i].exp(), theta[i].exp() * sd, theta[i].exp() * robust_sd),
                };
                Estimate { name: names[i].clone(), value, sigma, robust_sigma }
            })
            .collect();
        let convergence = Convergence {
            converged: curvature.converged(),
            newton_step: curvature.newton_step.clone(),
            gradient_norm: curvature.gradient.iter().map(|g| g * g).sum::<f64>().sqrt(),
            undetermined: curvature.undetermined,
            restarts,
            newton_steps,
        };
        Ok(Solution {
            estimates,
            negative_log_likelihood: nll,
            measurements,
            iterations,
            evaluations,
            covariance,
            theta,
            convergence,
        })
    }

    /// The Hessian of -ln L at theta, by central differences of the exact gradient, symmetrised.
    fn hessian(&self, theta: &[f64]) -> Result<nalgebra::DMatrix<f64>, OfflineError> {
        let n = theta.len();
        let mut hessian = nalgebra::DMatrix::<f64>::zeros(n, n);
        for i in 0..n {
            let h = 1e-5 * theta[i].abs().max(1e-3);
            let (mut up, mut down) = (theta.to_vec(), theta.to_vec());
            up[i] += h;
            down[i] -= h;
            let (gu, gd) = (self.value_and_gradient(&up)?.1, self.value_and_gradient(&down)?.1);
            for j in 0..n {
                hessian[(i, j)] = (gu[j] - gd[j]) / (2.0 * h);
            }
        }
        Ok((&hessian + hessian.transpose()) * 0.5)
    }

    /// The inverse of the Hessian of -ln L at theta, by central differences of the exact
    /// gradient; `None` if it is not positive definite.
    pub fn inverse_hessian(&self, theta: &[f64]) -> Result<Option<Vec<Vec<f64>>>, OfflineError> {
        let hessian = self.hessian(theta)?;
        let n = theta.len();
        Ok(hessian.cholesky().map(|c| {
            let inv = c.inverse();
            (0..n).map(|i| (0..n).map(|j| inv[(i, j)]).collect()).collect()
        }))
    }

    /// The gradient and the Hessian at theta, and what they say: the Newton step, the
    /// directions the log does not determine, the covariance.
    fn curvature(&self, theta: &[f64]) -> Result<Curvature, OfflineError> {
        let n = theta.len();
        let gradient = nalgebra::DVector::from_vec(self.value_and_gradient(theta)?.1);
        let hessian = self.hessian(theta)?;
        let slots = self.slots()?;
        let names = self.names()?;
        let mut undetermined = Vec::new();
        // A noise whose e-fold changes -ln L by less than 1e-8 nats (its log's sigma beyond
        // 1e4): the log does not pin it, whatever the other entries.
        let flat: Vec<bool> =
            (0..n).map(|i| !matches!(slots[i], Slot::Param(_)) && hessian[(i, i)].abs() < 1e-8).collect();
        for i in (0..n).filter(|&i| flat[i]) {
            undetermined.push(names[i].clone());
        }
        // The other entries, scaled to a unit diagonal so that units do not matter: an eigenvalue
        // at or below 1e-9 of the largest is a combination they do not determine.
        let kept: Vec<usize> = (0..n).filter(|&i| !flat[i]).collect();
        let scale: Vec<f64> = kept.iter().map(|&i| 1.0 / hessian[(i, i)].abs().sqrt().max(f64::MIN_POSITIVE)).collect();
        let scaled = nalgebra::DMatrix::from_fn(kept.len(), kept.len(), |a, b| {
            hessian[(kept[a], kept[b])] * scale[a] * scale[b]
        });
        let eigen = scaled.clone().symmetric_eigen();
        let largest = eigen.eigenvalues.iter().fold(0.0f64, |m, &l| m.max(l));
        let mut unseen = vec![false; n];
        for (k, &l) in eigen.eigenvalues.iter().enumerate() {
            if l.abs() <= 1e-9 * largest || !l.is_finite() {
                let v = eigen.eigenvectors.column(k);
                let named: Vec<&str> = kept.iter().map(|&i| names[i].as_str()).collect();
                let terms = super::terms(v.iter().copied(), &named);
                for (a, w) in v.iter().enumerate() {
                    unseen[kept[a]] |= w.abs() > 0.1;
                }
                undetermined.push(super::combination(&terms));
            }
        }
        for i in (0..n).filter(|&i| flat[i]) {
            unseen[i] = true;
        }
        // The covariance: H^-1 where H is positive definite; otherwise the pseudo-inverse of the
        // scaled H over its determined directions, with the entries in an undetermined one infinite.
        let (covariance, step) = match hessian.clone().cholesky() {
            Some(c) if undetermined.is_empty() => {
                let inv = c.inverse();
                let step = c.solve(&gradient);
                ((0..n).map(|i| (0..n).map(|j| inv[(i, j)]).collect()).collect::<Vec<Vec<f64>>>(), Some(step))
            }
            _ => {
                let mut inv = nalgebra::DMatrix::<f64>::zeros(kept.len(), kept.len());
                for (k, &l) in eigen.eigenvalues.iter().enumerate() {
                    if l > 1e-9 * largest {
                        let v = eigen.eigenvectors.column(k);
                        inv += v * v.transpose() / l;
                    }
                }
                let mut cov = vec![vec![0.0; n]; n];
                for (a, &i) in kept.iter().enumerate() {
                    for (b, &j) in kept.iter().enumerate() {
                        cov[i][j] = inv[(a, b)] * scale[a] * scale[b];
                    }
                }
                for i in (0..n).filter(|&i| unseen[i]) {
                    cov[i][i] = f64::INFINITY;
                }
                (cov, None)
            }
        };
        // A noise the log pins to no better than a factor of 20 either way (its logarithm's
        // sigma beyond 3): its estimate is wherever the search stopped, most often on the way
        // to zero, where -ln L flattens out.
        for i in 0..n {
            if !matches!(slots[i], Slot::Param(_)) && !flat[i] && covariance[i][i] > LOG_SIGMA_LIMIT * LOG_SIGMA_LIMIT {
                undetermined.push(names[i].clone());
            }
        }
        let newton_step = match &step {
            Some(s) => (0..n).map(|i| s[i] / covariance[i][i].sqrt()).collect(),
            None => vec![f64::NAN; n],
        };
        Ok(Curvature {
            gradient: gradient.iter().copied().collect(),
            covariance,
            step: step.map(|s| s.iter().copied().collect()),
            newton_step,
            undetermined,
            evaluations: 2 * n as u64 + 1,
        })
    }

    /// The profile likelihood of theta's entry `index`: at each value, -ln L minimised over the
    /// other entries (from `theta`, the optimum), or -ln L itself when it is the only one. Each
    /// point is converged as a fit is (Newton steps on the other entries until each is within
    /// [`STEP_TOLERANCE`] of its conditional sigma), or the profile is
    /// [`OfflineError::ProfileNotConverged`], naming the value.
    pub fn profile(&self, theta: &[f64], index: usize, values: &[f64]) -> Result<Vec<(f64, f64)>, OfflineError> {
        if index >= theta.len() {
            return Err(OfflineError::Solver(format!("theta has no entry {index}")));
        }
        values
            .iter()
            .map(|&value| {
                let (mut at, mut cost, _, _) = self.minimise(theta, Some((index, value)), 50)?;
                if at.len() == 1 {
                    return Ok((value, cost));
                }
                let mut step = f64::NAN;
                for _ in 0..=8 {
                    let (newton, size) = self.held_newton_step(&at, index)?;
                    step = size;
                    if size <= STEP_TOLERANCE {
                        return Ok((value, cost));
                    }
                    if !size.is_finite() {
                        break;
                    }
                    let Some((next, c, _)) = self.backtrack(&at, &newton, cost) else { break };
                    (at, cost) = (next, c);
                }
                Err(OfflineError::ProfileNotConverged { index, value, step })
            })
            .collect()
    }

    /// The Newton step of every entry of theta but `held` (zero there), and the largest of them
    /// in units of its sigma given `held` (NaN where that block of H is not positive definite).
    fn held_newton_step(&self, theta: &[f64], held: usize) -> Result<(Vec<f64>, f64), OfflineError> {
        let gradient = self.value_and_gradient(theta)?.1;
        let hessian = self.hessian(theta)?;
        let free: Vec<usize> = (0..theta.len()).filter(|&i| i != held).collect();
        let block = nalgebra::DMatrix::from_fn(free.len(), free.len(), |a, b| hessian[(free[a], free[b])]);
        let g = nalgebra::DVector::from_iterator(free.len(), free.iter().map(|&i| gradient[i]));
        let Some(c) = block.cholesky() else { return Ok((vec![0.0; theta.len()], f64::NAN)) };
        let step = c.solve(&g);
        let inverse = c.inverse();
        let size = (0..free.len()).map(|a| (step[a] / inverse[(a, a)].sqrt()).abs()).fold(0.0, f64::max);
        let mut full = vec![0.0; theta.len()];
        for (a, &i) in free.iter().enumerate() {
            full[i] = step[a];
        }
        Ok((full, size))
    }
}

/// -ln L, its gradient and the per-update scores of one pass in dual numbers.
type DualPass = Result<(f64, Vec<f64>, Vec<Vec<f64>>), OfflineError>;

/// theta as dual numbers of its own `K` entries: entry i with the unit derivative e_i.
fn dual_theta<const K: usize>(theta: &[f64]) -> Vec<DualSVec64<K>> {
    (0..K)
        .map(|i| {
            let mut e = SVector::<f64, K>::zeros();
            e[i] = 1.0;
            DualVec::new(theta[i], num_dual::Derivative::some(e))
        })
        .collect()
}

/// The Newey-West estimate of the variance of the sum of `scores` (n x k): the lag-0 sum of
/// outer products plus the lags up to L = ceil(n^(1/3)), each with its transpose, weighted by
/// Bartlett's 1 - j / (L + 1), which keeps the estimate positive semi-definite.
fn newey_west(scores: &[Vec<f64>], k: usize) -> nalgebra::DMatrix<f64> {
    let n = scores.len();
    let lags = (n as f64).cbrt().ceil() as usize;
    let mut b = nalgebra::DMatrix::<f64>::zeros(k, k);
    for lag in 0..=lags.min(n.saturating_sub(1)) {
        let weight = if lag == 0 { 1.0 } else { 1.0 - lag as f64 / (lags as f64 + 1.0) };
        let mut gamma = nalgebra::DMatrix::<f64>::zeros(k, k);
        for t in lag..n {
            for i in 0..k {
                for j in 0..k {
                    gamma[(i, j)] += scores[t][i] * scores[t - lag][j];
                }
            }
        }
        if lag == 0 {
            b += gamma;
        } else {
            b += (&gamma + gamma.transpose()) * weight;
        }
    }
    b
}

/// What the solver asks of a batch: -ln L, and with its exact gradient.
trait Objective {
    fn cost(&self, theta: &[f64]) -> Result<f64, OfflineError>;
    fn cost_and_gradient(&self, theta: &[f64]) -> Result<(f64, Vec<f64>), OfflineError>;
}

impl<
    F,
    O,
    const NX: usize,
    const NU: usize,
    const NP: usize,
    const M: usize,
    const N: usize,
    const NZ: usize,
    const ND: usize,
> Objective for Batch<'_, F, O, NX, NU, NP, M, N, NZ, ND>
where
    F: Filter<NX, NU, NP, M, N>,
    O: Observation<NX, NP, NZ, ND, Noise = <F::Model as Model<NX, NU, NP>>::Noise>,
{
    fn cost(&self, theta: &[f64]) -> Result<f64, OfflineError> {
        self.negative_log_likelihood(theta).map(|v| v.0)
    }

    fn cost_and_gradient(&self, theta: &[f64]) -> Result<(f64, Vec<f64>), OfflineError> {
        self.value_and_gradient(theta)
    }
}

/// The batch as argmin's problem, in scaled coordinates u over the entries not held:
/// theta_i = start_i + scale_i u_j.
struct Problem<'b> {
    batch: &'b dyn Objective,
    start: Vec<f64>,
    scale: Vec<f64>,
    /// The entry held at its start (a profile likelihood's), if any.
    held: Option<usize>,
    evaluations: Rc<Cell<u64>>,
    /// The cost returned where the filter diverges or u leaves the box |u| < 1000: above
    /// anything near the start, and finite, so that the line search backs off.
    diverged: f64,
}

impl Problem<'_> {
    fn free(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.start.len()).filter(|&i| Some(i) != self.held)
    }

    fn theta(&self, u: &[f64]) -> Vec<f64> {
        self.mapping()(u)
    }

    /// u to theta, apart from the problem (argmin keeps the problem).
    fn mapping(&self) -> impl Fn(&[f64]) -> Vec<f64> + use<> {
        let (start, scale, free): (Vec<f64>, Vec<f64>, Vec<usize>) =
            (self.start.clone(), self.scale.clone(), self.free().collect());
        move |u| {
            let mut theta = start.clone();
            for (j, &i) in free.iter().enumerate() {
                theta[i] += scale[i] * u[j];
            }
            theta
        }
    }
}

impl CostFunction for Problem<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, u: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        self.evaluations.set(self.evaluations.get() + 1);
        if u.iter().any(|v| v.abs().partial_cmp(&1e3) != Some(core::cmp::Ordering::Less)) {
            return Ok(self.diverged);
        }
        Ok(self.batch.cost(&self.theta(u)).unwrap_or(self.diverged))
    }
}

impl Gradient for Problem<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, u: &Vec<f64>) -> Result<Vec<f64>, argmin::core::Error> {
        self.evaluations.set(self.evaluations.get() + 1);
        let g = self.batch.cost_and_gradient(&self.theta(u)).map_or_else(|_| vec![0.0; self.start.len()], |v| v.1);
        Ok(self.free().map(|i| g[i] * self.scale[i]).collect())
    }
}
