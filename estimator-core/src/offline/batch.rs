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
        /// The step [s].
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
/// ```ignore
/// let fit = Batch::new(&filter, &log, &["k1"]).tune(Tune { measurement: true, ..Tune::default() }).solve(100)?;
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
    /// Its standard deviation from the inverse Hessian (NaN if the Hessian is not definite).
    pub sigma: f64,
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
    /// The covariance of theta, the inverse Hessian.
    pub covariance: Vec<Vec<f64>>,
}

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
        O::noise_std(self.filter.noise()).to_vector()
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
        let (_, walk, input) = self.filter.noise_stds();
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

    /// The names of theta's entries: a parameter's own, "sigma <output>", "q <degree of freedom>"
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
        let (p, walk, input) = self.filter.noise_stds();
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
        macro_rules! width {
            ($($k:literal)*) => {
                match theta.len() {
                    $($k => self.gradient_of::<$k>(&slots, theta),)*
                    n => Err(OfflineError::Solver(format!("theta has {n} entries, the problem {}", slots.len()))),
                }
            };
        }
        width!(1 2 3 4 5 6 7 8)
    }

    fn gradient_of<const K: usize>(&self, slots: &[Slot], theta: &[f64]) -> Result<(f64, Vec<f64>), OfflineError> {
        if theta.len() != slots.len() {
            return Err(OfflineError::Solver(format!(
                "theta has {} entries, the problem {}",
                theta.len(),
                slots.len()
            )));
        }
        let t: Vec<DualSVec64<K>> = (0..K)
            .map(|i| {
                let mut e = SVector::<f64, K>::zeros();
                e[i] = 1.0;
                DualVec::new(theta[i], num_dual::Derivative::some(e))
            })
            .collect();
        let (value, _, _) = self.run::<DualSVec64<K>>(slots, &t, None)?;
        let gradient = value.eps.unwrap_generic(nalgebra::Const::<K>, nalgebra::Const::<1>);
        Ok((value.re, gradient.iter().copied().collect()))
    }

    /// The filter over the log at theta, in scalar T (f64, or dual numbers of theta): -ln L, the
    /// updates fused, and, with a `gate`, which updates it rejected.
    fn run<T: KernelScalar>(
        &self,
        slots: &[Slot],
        theta: &[T],
        gate: Option<f64>,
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
                            nll += half_ln_det + innovation.nis * T::from(0.5) + half_ln_2pi;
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
    /// gradient's norm is below 1e-6 or the cost changes by less than 1e-12, at most `max_iters`.
    /// The solver works in theta scaled by the Hessian's diagonal at the start (a Newton step's
    /// size), so that a friction of 1e-4 and a log-noise of -6 are steps of one.
    pub fn solve(&self, max_iters: u64) -> Result<Solution, OfflineError> {
        let start = self.start()?;
        let (theta, _, iterations, evaluations) = self.minimise(&start, None, max_iters)?;
        self.summarise(theta, iterations, evaluations)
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

    /// The estimates, sigmas and criteria at theta.
    pub fn summarise(&self, theta: Vec<f64>, iterations: u64, evaluations: u64) -> Result<Solution, OfflineError> {
        let (nll, measurements) = self.negative_log_likelihood(&theta)?;
        let covariance = self.inverse_hessian(&theta)?;
        let names = self.names()?;
        let slots = self.slots()?;
        let estimates = slots
            .iter()
            .enumerate()
            .map(|(i, slot)| {
                let sd = covariance.as_ref().map_or(f64::NAN, |c| c[i][i].sqrt());
                let (value, sigma) = match slot {
                    Slot::Param(_) => (theta[i], sd),
                    // The delta method through sigma = exp(theta).
                    _ => (theta[i].exp(), theta[i].exp() * sd),
                };
                Estimate { name: names[i].clone(), value, sigma }
            })
            .collect();
        let n = theta.len();
        Ok(Solution {
            estimates,
            negative_log_likelihood: nll,
            measurements,
            iterations,
            evaluations,
            covariance: covariance.unwrap_or_else(|| vec![vec![f64::NAN; n]; n]),
            theta,
        })
    }

    /// The inverse of the Hessian of -ln L at theta, by central differences of the exact
    /// gradient; `None` if it is not positive definite.
    pub fn inverse_hessian(&self, theta: &[f64]) -> Result<Option<Vec<Vec<f64>>>, OfflineError> {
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
        let hessian = (&hessian + hessian.transpose()) * 0.5;
        Ok(hessian.cholesky().map(|c| {
            let inv = c.inverse();
            (0..n).map(|i| (0..n).map(|j| inv[(i, j)]).collect()).collect()
        }))
    }

    /// The profile likelihood of theta's entry `index`: at each value, -ln L minimised over the
    /// other entries (from `theta`, the optimum), or -ln L itself when it is the only one.
    pub fn profile(&self, theta: &[f64], index: usize, values: &[f64]) -> Result<Vec<(f64, f64)>, OfflineError> {
        if index >= theta.len() {
            return Err(OfflineError::Solver(format!("theta has no entry {index}")));
        }
        values.iter().map(|&v| Ok((v, self.minimise(theta, Some((index, v)), 50)?.1))).collect()
    }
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
