//! Process and input noise, and how one step of length dt turns them into a covariance.
//!
//! The default is a continuous-time density, in the units of an IMU datasheet: splitting a
//! prediction into smaller steps leaves P where it was. The lecture's per-step convention stays
//! available under its own name, for the cases that reproduce the lecture's numbers on a fixed step.
//!
//! | convention | what you give | covariance of one step |
//! |---|---|---|
//! | [`ProcessNoise::Density`] | sigma per sqrt(s) of a random walk (a gyro's rate random walk, rad/s/sqrt(s)) | q = sigma^2 dt, integrated over the step with everything it feeds (a discrete map: with the one link) |
//! | [`ProcessNoise::PerStepRate`] | the lecture's rate r (unit per s) | q = (r dt)^2 |
//! | [`InputNoise::Density`] | the density of the noise on the input (a gyro's angle random walk, rad/s/sqrt(Hz) = rad/sqrt(s)) | S integrated over the step through the input map (a discrete map: Ju S Ju' / dt) |
//! | [`InputNoise::PerSample`] | a standard deviation per sample, added at every step | Ju diag(sigma^2) Ju' |
//!
//! A per-sample sigma measured at a sample period T is the density sigma sqrt(T) (see
//! [`density_from_sample_std`]); the lecture's q44 = (T r)^2 on its fixed step T is the density
//! r sqrt(T) (see [`density_from_per_step_rate`]).

use crate::model::StepKind;
use crate::scalar::KernelScalar;
use nalgebra::{RealField, SMatrix, SVector};

/// The random walk of every state and parameter of the augmented vector `A`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ProcessNoise<A> {
    /// Continuous-time density, sigma per sqrt(s): one step adds q = sigma^2 dt to the variance,
    /// and the covariance the walk builds up within the step with the states it feeds.
    Density(A),
    /// The lecture's per-step convention: one step adds q = (rate * dt)^2. It depends on how time
    /// is sliced (more, smaller steps add less noise), so use it only on a fixed step.
    PerStepRate(A),
}

/// The noise on the inputs `U`, propagated through Ju = df/du.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InputNoise<U> {
    /// Density of white noise on each input (unit sqrt(s)), S = diag(density^2): one step adds it
    /// integrated over the step through the input map (for a discrete map, Ju S Ju' / dt), to
    /// first order independent of dt and exactly so for a model declared with its dynamics.
    Density(U),
    /// A standard deviation per sample, the lecture's Qu: one step adds Ju diag(sigma^2) Ju'.
    PerSample(U),
}

impl<A: Default> Default for ProcessNoise<A> {
    /// No random walk at all.
    fn default() -> Self {
        ProcessNoise::Density(A::default())
    }
}

impl<U: Default> Default for InputNoise<U> {
    /// Noise-free inputs.
    fn default() -> Self {
        InputNoise::Density(U::default())
    }
}

/// The density of a noise whose per-sample standard deviation is `sample_std` at sample period
/// `period` \[s\]: sample_std * sqrt(period).
pub fn density_from_sample_std(sample_std: f64, period: f64) -> f64 {
    sample_std * crate::math::sqrt(period)
}

/// The density that adds, on a step of `period` \[s\], the same variance as the lecture's
/// q = (rate * period)^2: rate * sqrt(period).
pub fn density_from_per_step_rate(rate: f64, period: f64) -> f64 {
    rate * crate::math::sqrt(period)
}

/// How the filter turns its stored standard deviations into one step's covariance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Scaling {
    Density,
    PerStep,
}

impl Scaling {
    /// The factor that multiplies Ju diag(s^2) Ju' for one step; `None` when the step adds nothing
    /// (a zero step, where Ju = 0 and the density form would divide 0 by 0). Infinite for a
    /// positive dt below 1 / f64::MAX, which `StepNoise::add_to` takes another way.
    pub(crate) fn input_factor(self, dt: f64) -> Option<f64> {
        match self {
            Scaling::Density if dt > 0.0 => Some(1.0 / dt),
            Scaling::Density => None,
            Scaling::PerStep => Some(1.0),
        }
    }
}

/// A filter's random walk and input noise, checked, as one step of length dt turns them into a
/// covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct StepNoise<const N: usize, const NU: usize, S = f64> {
    walk: SVector<S, N>,
    walk_scaling: Scaling,
    input_var: SVector<S, NU>,
    input_scaling: Scaling,
}

impl<const N: usize, const NU: usize> StepNoise<N, NU> {
    /// From the random walk's and the inputs' standard deviations (both already checked).
    pub(crate) fn new(
        walk: SVector<f64, N>,
        walk_scaling: Scaling,
        input_std: SVector<f64, NU>,
        input_scaling: Scaling,
    ) -> Self {
        StepNoise { walk, walk_scaling, input_var: input_std.component_mul(&input_std), input_scaling }
    }

    #[cfg(feature = "offline")]
    /// The same noise in scalar `S`, with the walk's and the inputs' standard deviations that
    /// `walk` and `input_std` give (the batch fit's, in dual numbers of its unknowns).
    pub(crate) fn with_scalar<S: KernelScalar>(
        &self,
        walk: impl Fn(usize, f64) -> S,
        input_std: impl Fn(usize, f64) -> S,
    ) -> StepNoise<N, NU, S> {
        StepNoise {
            walk: SVector::from_fn(|i, _| walk(i, self.walk[i])),
            walk_scaling: self.walk_scaling,
            input_var: SVector::from_fn(|i, _| {
                let s = input_std(i, crate::math::sqrt(self.input_var[i]));
                s * s
            }),
            input_scaling: self.input_scaling,
        }
    }

    /// The random walk's standard deviations, and the inputs'.
    #[cfg(feature = "offline")]
    pub(crate) fn stds(&self) -> (SVector<f64, N>, SVector<f64, NU>) {
        (self.walk, self.input_var.map(crate::math::sqrt))
    }
}

impl<const N: usize, const NU: usize, S: KernelScalar> StepNoise<N, NU, S> {
    /// The factor on Ju diag(input variances) Ju' for a step of `dt`; `None` when the step adds
    /// no input noise, so that Ju need not be computed.
    #[inline(always)]
    pub(crate) fn input_factor(&self, dt: f64) -> Option<f64> {
        self.input_scaling.input_factor(dt).filter(|_| self.input_var.iter().any(|q| !q.is_zero()))
    }

    /// Adds the step's noise to P = J P J': the input noise through Ju (with `input_factor`'s
    /// factor), and the random walk. Per step the walk is diag((rate dt)^2) and a per-sample input
    /// noise Ju diag(sigma^2) Ju'; as densities, [`add_density_noise`]'s. Returns false where the
    /// densities' exact series could not be summed and took the first-order form.
    // The step's Jacobians, its length, its mask and its kind: what the noise is integrated over.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn add_to(
        &self,
        p: &mut SMatrix<S, N, N>,
        j: &SMatrix<S, N, N>,
        ju: &SMatrix<S, N, NU>,
        input_factor: Option<f64>,
        dt: f64,
        moving: &[bool; N],
        step: StepKind,
    ) -> bool {
        let mut density_input = None;
        if let Some(factor) = input_factor {
            match self.input_scaling {
                Scaling::Density if factor.is_finite() => density_input = Some(self.input_var * S::from(factor)),
                Scaling::Density => Self::add_short_step_input_noise(p, ju, &self.input_var, dt, moving),
                // Per sample the factor is 1: Ju diag(sigma^2) Ju'.
                Scaling::PerStep => crate::covariance::add_input_noise(p, ju, &self.input_var, moving),
            }
        }
        let density_walk = self.walk_scaling == Scaling::Density;
        let summed = add_density_noise(
            p,
            j,
            density_input.as_ref().map(|s| (ju, s)),
            density_walk.then_some((&self.walk, S::from(dt))),
            moving,
            step,
        );
        if !density_walk {
            for k in (0..N).filter(|&k| !self.walk[k].is_zero()) {
                let s = self.walk[k];
                p[(k, k)] += (s * S::from(dt)) * (s * S::from(dt));
            }
        }
        summed
    }
}

/// The density noise of one step of `step`'s kind added to P: the inputs' S / dt through Ju, if
/// given, then the walk sigma_k^2 dt of each component with a nonzero sigma, if given. For a
/// model declared with its dynamics (`StepKind::Euler`, `StepKind::Flow`) both are integrated
/// exactly over the step ([`add_density_walk`], [`add_density_input`]): the covariance that white
/// noise builds up within the step through every link it feeds (a gyro's noise into the heading,
/// and the heading into the position), so that slicing a step finer leaves P where it was. For a
/// discrete map (`StepKind::Map`), whose motion within the step is not declared, and for a step
/// too long for the series to be summed (it returns false then), to first order: the walk with
/// the one link it feeds, the input as Ju S Ju' / dt. The filter and the batch likelihood (in
/// dual numbers) both take their noise from here. Inlined into the step: measured 11 % off the
/// pendulum's step and 8 % off the attitude's (the series' calls then see the step's constants).
#[inline(always)]
pub(crate) fn add_density_noise<T: RealField + Copy, const N: usize, const NU: usize>(
    p: &mut SMatrix<T, N, N>,
    j: &SMatrix<T, N, N>,
    input: Option<(&SMatrix<T, N, NU>, &SVector<T, NU>)>,
    walk: Option<(&SVector<T, N>, T)>,
    moving: &[bool; N],
    step: StepKind,
) -> bool {
    let mut summed = true;
    if step != StepKind::Map && (input.is_some() || walks(walk).next().is_some()) {
        // M = J - I (zero in the still rows), and what the series build up, added to P once.
        let m = j - SMatrix::<T, N, N>::identity();
        let mut built = SMatrix::<T, N, N>::zeros();
        if let Some((ju, s)) = input {
            summed &= add_density_input(&mut built, &m, ju, s, step);
        }
        for (k, q) in walks(walk) {
            summed &= add_density_walk(&mut built, &m, k, q, step);
        }
        if summed {
            add_symmetric(p, &built);
            return true;
        }
    }
    if let Some((ju, s)) = input {
        crate::covariance::add_input_noise(p, ju, s, moving);
    }
    for (k, q) in walks(walk) {
        crate::covariance::add_walk(p, j, k, q, moving);
    }
    summed
}

/// The walk's components with a nonzero sigma, and their q_k = sigma_k^2 dt.
fn walks<T: RealField + Copy, const N: usize>(
    walk: Option<(&SVector<T, N>, T)>,
) -> impl Iterator<Item = (usize, T)> + '_ {
    walk.into_iter()
        .flat_map(|(sigma, dt)| (0..N).filter(|&k| !sigma[k].is_zero()).map(move |k| (k, sigma[k] * sigma[k] * dt)))
}

/// The most powers of M = J - I the exact discretisation takes. Where the noise feeds a chain of
/// integrators (M nilpotent) the series ends by itself and is exact. Otherwise its truncation
/// error is about |M|^13 / 13! of the noise for an Euler step, and for a flow (RK4), whose series
/// is that of J^tau, about |M|^13 / 100: 1e-15 at |M| = 0.1 (a step a tenth of the model's time
/// constant), 1e-7 at 0.56, 3e-4 at 1.45 (measured against Van Loan's construction); the tolerance
/// below stops it at nine digits first.
pub const CHAIN_TERMS: usize = 12;

/// c_jk = the integral over tau in [0, 1] of C(tau, j) C(tau, k), with C(tau, k) = tau (tau - 1)
/// ... (tau - k + 1) / k! the binomial coefficient of the fractional power (I + M)^tau = sum_k
/// C(tau, k) M^k. Exact rationals (1, 1/2, -1/12, 1/24, ...; 1/3, -1/24, ...), computed once.
#[rustfmt::skip]
const CHAIN: [[f64; CHAIN_TERMS + 1]; CHAIN_TERMS + 1] = [
    [1.0, 0.5, -0.08333333333333333, 0.041666666666666664, -0.02638888888888889, 0.01875, -0.014269179894179895, 0.01136739417989418, -0.00935653659611993, 0.00789255401234568, -0.006785849984634707, 0.005924056412337663, -0.005236693257950285],
    [0.5, 0.3333333333333333, -0.041666666666666664, 0.019444444444444445, -0.011805555555555555, 0.008134920634920636, -0.006043320105820106, 0.004719466490299824, -0.0038193066578483246, 0.0031744862647640425, -0.0026938793106327827, 0.002324301440310865, -0.002032839803853982],
    [-0.08333333333333333, -0.041666666666666664, 0.008333333333333333, -0.004166666666666667, 0.002628968253968254, -0.0018601190476190475, 0.0014098324514991182, -0.0011188271604938272, 0.0009176148889690557, -0.0007714514941077441, 0.0006612010238622342, -0.000575531621569568, 0.0005073427243764201],
    [0.041666666666666664, 0.019444444444444445, -0.004166666666666667, 0.0021164021164021165, -0.00134755291005291, 0.0009595458553791887, -0.0007308201058201058, 0.0005822611030944365, -0.0004791247043851211, 0.00040394992662271103, -0.00034707988212245817, 0.00030277603279697633, -0.0002674317893687072],
    [-0.02638888888888889, -0.011805555555555555, 0.002628968253968254, -0.00134755291005291, 0.0008625440917107584, -0.0006164572310405643, 0.00047084185105018437, -0.0003759883056758057, 0.00030998145441969846, -0.00026177481537207893, 0.00022524429647738318, -0.00019674330251216894, 0.00017397598865424952],
    [0.01875, 0.008134920634920636, -0.0018601190476190475, 0.0009595458553791887, -0.0006164572310405643, 0.0004417187750521084, -0.0003380468875260542, 0.00027037734366603414, -0.0002232095041339833, 0.00018871377758268741, -0.00016254210975391185, 0.00014210174925316233, -0.0001257583282971527],
    [-0.014269179894179895, -0.006043320105820106, 0.0014098324514991182, -0.0007308201058201058, 0.00047084185105018437, -0.0003380468875260542, 0.0002590990863560308, -0.000207486890956633, 0.00017146591430703946, -0.00014509433120139483, 0.00012506811550253773, -0.00010941490734114309, 9.689023371082905e-05],
    [0.01136739417989418, 0.004719466490299824, -0.0011188271604938272, 0.0005822611030944365, -0.0003759883056758057, 0.00027037734366603414, -0.000207486890956633, 0.00016632006049995468, -0.00013755959317121065, 0.00011648545163159897, -0.00010047021696320328, 8.794403826060475e-05, -7.791564940828058e-05],
    [-0.00935653659611993, -0.0038193066578483246, 0.0009176148889690557, -0.0004791247043851211, 0.00030998145441969846, -0.0002232095041339833, 0.00017146591430703946, -0.00013755959317121065, 0.00011385118393914751, -9.646640829610437e-05, 8.32467212471303e-05, -7.29014549821185e-05, 6.461510692168554e-05],
    [0.00789255401234568, 0.0031744862647640425, -0.0007714514941077441, 0.00040394992662271103, -0.00026177481537207893, 0.00018871377758268741, -0.00014509433120139483, 0.00011648545163159897, -9.646640829610437e-05, 8.177786713057763e-05, -7.060250692322699e-05, 6.185299090154122e-05, -5.484191050860751e-05],
    [-0.006785849984634707, -0.0026938793106327827, 0.0006612010238622342, -0.00034707988212245817, 0.00022524429647738318, -0.00016254210975391185, 0.00012506811550253773, -0.00010047021696320328, 8.32467212471303e-05, -7.060250692322699e-05, 6.0978039299372646e-05, -5.3439694430020765e-05, 4.739695427616008e-05],
    [0.005924056412337663, 0.002324301440310865, -0.000575531621569568, 0.00030277603279697633, -0.00019674330251216894, 0.00014210174925316233, -0.00010941490734114309, 8.794403826060475e-05, -7.29014549821185e-05, 6.185299090154122e-05, -5.3439694430020765e-05, 4.684761426217274e-05, -4.156170367187731e-05],
    [-0.005236693257950285, -0.002032839803853982, 0.0005073427243764201, -0.0002674317893687072, 0.00017397598865424952, -0.0001257583282971527, 9.689023371082905e-05, -7.791564940828058e-05, 6.461510692168554e-05, -5.484191050860751e-05, 4.739695427616008e-05, -4.156170367187731e-05, 3.688131298873589e-05],
];

/// c_jk = the integral over tau in [0, 1] of tau^(j + k) / (j! k!) = 1 / ((j + k + 1) j! k!):
/// the same integral for an Euler step, whose state moves by exp(tau M) = sum_k tau^k M^k / k!.
const EXP_CHAIN: [[f64; CHAIN_TERMS + 1]; CHAIN_TERMS + 1] = {
    let mut c = [[0.0; CHAIN_TERMS + 1]; CHAIN_TERMS + 1];
    let mut factorial = [1.0; CHAIN_TERMS + 1];
    let mut n = 1;
    while n <= CHAIN_TERMS {
        factorial[n] = factorial[n - 1] * n as f64;
        n += 1;
    }
    let mut a = 0;
    while a <= CHAIN_TERMS {
        let mut b = 0;
        while b <= CHAIN_TERMS {
            c[a][b] = 1.0 / ((a + b + 1) as f64 * factorial[a] * factorial[b]);
            b += 1;
        }
        a += 1;
    }
    c
};

/// The coefficients of the step's kind.
const fn chain(step: StepKind) -> &'static [[f64; CHAIN_TERMS + 1]; CHAIN_TERMS + 1] {
    match step {
        StepKind::Flow => &CHAIN,
        // A map never reaches the series (`add_density_noise` takes its first-order form).
        StepKind::Euler | StepKind::Map => &EXP_CHAIN,
    }
}

/// A term of the series is negligible below this fraction of the largest earlier one, component
/// by component: nine digits, far finer than any noise density is known, and the series' cost on
/// an ordinary step (|M| about 0.005 at 200 Hz: four terms, where the earlier form took two).
const CHAIN_TOLERANCE: f64 = 1e-9;

/// The vectors v_j = M^j g, j = 0, 1, ..., for M = J - I (zero in the rows the step leaves still):
/// until
/// one is exactly zero, or every component of it, weighted by its term's coefficient, is below
/// `CHAIN_TOLERANCE` of that component's largest weighted earlier value (so the test does not mix units),
/// or `CHAIN_TERMS`. Returns how many, and whether the series counts as summed.
fn krylov<T: RealField + Copy, const N: usize>(
    m: &SMatrix<T, N, N>,
    g: SVector<T, N>,
    step: StepKind,
    v: &mut [SVector<T, N>; CHAIN_TERMS + 1],
) -> (usize, bool) {
    // Each term weighted by its coefficient c_n0 (1 / (n + 1)! for an Euler step), component by
    // component, against the largest weighted term so far.
    let weight = |n: usize| nalgebra::convert::<f64, T>(chain(step)[n][0].abs());
    let mut largest = g.map(|x| x.abs());
    v[0] = g;
    let negligible = |w: T, x: &SVector<T, N>, largest: &SVector<T, N>, tolerance: T| {
        x.iter().zip(largest.iter()).all(|(x, l)| x.abs() * w <= tolerance * *l)
    };
    let tolerance = nalgebra::convert::<f64, T>(CHAIN_TOLERANCE);
    for n in 1..=CHAIN_TERMS {
        let next = m * v[n - 1];
        let w = weight(n);
        if negligible(w, &next, &largest, tolerance) {
            return (n, true);
        }
        largest.zip_apply(&next, |l, x| *l = l.max(x.abs() * w));
        v[n] = next;
    }
    // Every term kept: summed where the last one is below `SUMMED`, not where the series
    // converges too slowly or diverges (|M| near or beyond 1: a step as long as the model's
    // time constants).
    let last = negligible(weight(CHAIN_TERMS), &v[CHAIN_TERMS], &largest, nalgebra::convert::<f64, T>(SUMMED));
    (CHAIN_TERMS + 1, last)
}

/// Where every term is kept, the series counts as summed if its last weighted term is below this
/// fraction of the largest: the truncation then stays about as small.
const SUMMED: f64 = 1e-3;

/// Adds to S q sum_jk c_jk v_j v_k' = q times the integral over the step of Phi g g' Phi', with
/// Phi(tau) the linearised step's transition over a fraction tau of it (J^tau for a flow,
/// exp(tau M) for an Euler step), for the vectors v_j = M^j g of [`krylov`]; both triangles,
/// exactly symmetric.
fn add_chain<T: RealField + Copy, const N: usize>(
    s: &mut SMatrix<T, N, N>,
    v: &[SVector<T, N>; CHAIN_TERMS + 1],
    terms: usize,
    q: T,
    step: StepKind,
) {
    let table = chain(step);
    // The short chains of an ordinary step as fixed-size products V C V' (unrolled by nalgebra).
    macro_rules! fixed {
        ($k:literal) => {{
            let vk = SMatrix::<T, N, $k>::from_fn(|i, a| v[a][i]);
            let ck = SMatrix::<T, $k, $k>::from_fn(|a, b| nalgebra::convert::<f64, T>(table[a][b]) * q);
            *s += vk * ck * vk.transpose();
        }};
    }
    match terms {
        1 => s.ger(q, &v[0], &v[0], T::one()),
        2 => fixed!(2),
        3 => fixed!(3),
        4 => fixed!(4),
        5 => fixed!(5),
        _ => {
            // S += sum_a v_a w_a' with w_a = q sum_b c_ab v_b.
            for a in 0..terms {
                let mut w = SVector::<T, N>::zeros();
                for (b, vb) in v.iter().enumerate().take(terms) {
                    w.axpy(nalgebra::convert::<f64, T>(table[a][b]) * q, vb, T::one());
                }
                s.ger(T::one(), &v[a], &w, T::one());
            }
        }
    }
}

/// P += (S + S') / 2: the noise the chains built up. S + S' is exactly symmetric (its two
/// triangles add the same two numbers), so a symmetric P stays so.
pub(crate) fn add_symmetric<T: RealField + Copy, const N: usize>(p: &mut SMatrix<T, N, N>, s: &SMatrix<T, N, N>) {
    *p += (s + s.transpose()) * nalgebra::convert::<f64, T>(0.5);
}

/// The density walk of component k over a step, q_k = sigma_k^2 dt, integrated exactly with what
/// it feeds: q_k times the integral of Phi e_k e_k' Phi' over the step, with Phi(tau) the
/// transition over a fraction tau of the step of the linearisation held over it (J the step's
/// Jacobian, M = J - I): J^tau for a flow (RK4), by its binomial series in M; exp(tau M) for an
/// Euler step. Either way q_k sum_jk c_jk (M^j e_k) (M^k e_k)', whose first terms are the earlier
/// form q_k [e_k e_k' + (m e_k' + e_k m') / 2 + m m' / 3] (m = M e_k), exact when the walk feeds
/// one integrator; the rest carry it on down a chain (a bias into a heading into a position).
/// Generic over the scalar, so that the batch likelihood (in dual numbers of its unknowns)
/// integrates the walk as the filter does.
pub(crate) fn add_density_walk<T: RealField + Copy, const N: usize>(
    s: &mut SMatrix<T, N, N>,
    m: &SMatrix<T, N, N>,
    k: usize,
    qk: T,
    step: StepKind,
) -> bool {
    let mut v = [SVector::<T, N>::zeros(); CHAIN_TERMS + 1];
    let mut e = SVector::<T, N>::zeros();
    e[k] = T::one();
    let (terms, summed) = krylov(m, e, step, &mut v);
    add_chain(s, &v, terms, qk, step);
    summed
}

/// White noise of density S (variance per input, per second) on the inputs, integrated exactly
/// over the step: the integral of Phi B S B' Phi' with B the continuous input map; per input i,
/// S_i / dt sum_jk c_jk (M^j g_i) (M^k g_i)' with g_i = B_i dt (`var_over_dt` is S / dt). An Euler
/// step's Ju is dt B. A flow's is the integral of Phi B, dt W B with W = sum_k d_k M^k (d = 1,
/// 1/2, -1/12, ...), so B dt = W^-1 Ju = sum_k (-1)^k M^k Ju / (k + 1), the series of
/// log(I + M) M^-1. With M = 0 it is the earlier Ju S Ju' / dt. Generic over the scalar, as the
/// walk is.
pub(crate) fn add_density_input<T: RealField + Copy, const N: usize, const NU: usize>(
    s: &mut SMatrix<T, N, N>,
    m: &SMatrix<T, N, N>,
    ju: &SMatrix<T, N, NU>,
    var_over_dt: &SVector<T, NU>,
    step: StepKind,
) -> bool {
    let mut v = [SVector::<T, N>::zeros(); CHAIN_TERMS + 1];
    let mut summed = true;
    for i in (0..NU).filter(|&i| !var_over_dt[i].is_zero()) {
        let g = match step {
            // An Euler step's Ju is dt B itself.
            StepKind::Euler | StepKind::Map => ju.column(i).into_owned(),
            // A flow's is W dt B: g = W^-1 Ju_i, from the powers of M.
            StepKind::Flow => {
                let (terms, inverted) = krylov(m, ju.column(i).into_owned(), StepKind::Flow, &mut v);
                summed &= inverted;
                let mut g = SVector::<T, N>::zeros();
                for (n, vn) in v.iter().enumerate().take(terms) {
                    let d = nalgebra::convert::<f64, T>(if n % 2 == 0 { 1.0 } else { -1.0 } / (n as f64 + 1.0));
                    g += vn * d;
                }
                g
            }
        };
        let (terms, chained) = krylov(m, g, step, &mut v);
        summed &= chained;
        add_chain(s, &v, terms, var_over_dt[i], step);
    }
    summed
}

impl<const N: usize, const NU: usize, S: KernelScalar> StepNoise<N, NU, S> {
    /// The input noise Ju S Ju' / dt of a step so short that 1 / dt overflows (a subnormal dt,
    /// below 1 / f64::MAX = 5.6e-309 s), as (Ju / sqrt(dt)) S (Ju / sqrt(dt))': 1 / sqrt(dt) is
    /// at most 4.5e161, and Ju, about dt times df/du, scaled by it is about sqrt(dt) df/du, so no
    /// intermediate overflows and the noise underflows towards dt S, as it should. Kept out of
    /// line: the ordinary step takes the 1 / dt above.
    #[cold]
    #[inline(never)]
    fn add_short_step_input_noise(
        p: &mut SMatrix<S, N, N>,
        ju: &SMatrix<S, N, NU>,
        input_var: &SVector<S, NU>,
        dt: f64,
        moving: &[bool; N],
    ) {
        let scaled = ju * S::from(1.0 / crate::math::sqrt(dt));
        crate::covariance::add_input_noise(p, &scaled, input_var, moving);
    }
}

impl<A> ProcessNoise<A> {
    pub(crate) fn split(self) -> (A, Scaling) {
        match self {
            ProcessNoise::Density(a) => (a, Scaling::Density),
            ProcessNoise::PerStepRate(a) => (a, Scaling::PerStep),
        }
    }
}

impl<U> InputNoise<U> {
    pub(crate) fn split(self) -> (U, Scaling) {
        match self {
            InputNoise::Density(u) => (u, Scaling::Density),
            InputNoise::PerSample(u) => (u, Scaling::PerStep),
        }
    }
}

#[cfg(test)]
#[cfg(feature = "std")]
mod tests {
    use super::*;

    #[test]
    fn input_factor_is_one_over_dt_for_densities_and_skips_zero_steps() {
        assert_eq!(Scaling::Density.input_factor(0.25), Some(4.0));
        assert_eq!(Scaling::Density.input_factor(0.0), None);
        assert_eq!(Scaling::PerStep.input_factor(0.0), Some(1.0));
        assert_eq!(Scaling::PerStep.input_factor(0.25), Some(1.0));
    }

    /// Ju S Ju' / dt for Ju = dt B (an Euler step): dt B S B', through 1 / dt on an ordinary step
    /// and through Ju / sqrt(dt) where 1 / dt overflows, with nothing infinite on the way.
    #[test]
    fn input_noise_of_a_subnormal_step_is_finite_and_dt_b_s_b() {
        let b = SMatrix::<f64, 2, 1>::new(0.8, 0.6);
        let noise = StepNoise::<2, 1>::new(SVector::zeros(), Scaling::Density, SVector::from([0.5]), Scaling::Density);
        let eye = SMatrix::<f64, 2, 2>::identity();
        let added = |dt: f64| {
            let mut p = SMatrix::<f64, 2, 2>::zeros();
            noise.add_to(&mut p, &eye, &(b * dt), noise.input_factor(dt), dt, &[true, true], StepKind::Euler);
            p
        };
        // 1 / dt is finite at 1e-300 and infinite at 1e-310.
        for dt in [1e-3, 1e-300] {
            let want = b * b.transpose() * (0.25 * dt);
            assert!((added(dt) - want).abs().max() <= 1e-15 * want.abs().max(), "{dt}: {}", added(dt));
        }
        let mut p = SMatrix::<f64, 2, 2>::zeros();
        let dt = 1e-3;
        StepNoise::<2, 1>::add_short_step_input_noise(&mut p, &(b * dt), &SVector::from([0.25]), dt, &[true, true]);
        let want = b * b.transpose() * (0.25 * dt);
        assert!((p - want).abs().max() <= 1e-15 * want.abs().max(), "the short-step form at 1e-3: {p}");
        // Subnormal: Ju = dt B and the result hold few bits, so to their grid (4.9e-324), 0 at 5e-324.
        for dt in [1e-310, 5e-324] {
            assert!(noise.input_factor(dt).is_some_and(f64::is_infinite));
            let (got, want) = (added(dt), b * b.transpose() * (0.25 * dt));
            assert!(got.iter().all(|v| v.is_finite()), "{dt}: {got:?}");
            assert!((got - want).abs().max() <= 1e-9 * want.abs().max() + 1e-322, "{dt}: {got:?} vs {want:?}");
        }
    }

    use nalgebra::{DMatrix, Matrix4, Matrix4x2, Vector2, Vector4};

    /// Van Loan's construction, the independent derivation: for dx = A x dt + G dw with
    /// E[dw dw'] = Qc dt, exp([[-A, G Qc G'], [0, A']] dt) holds Phi(dt)' in its lower right block
    /// and Phi(dt)^-1 Qd in its upper right, so Qd = F22' F12. Also Phi(dt) = exp(A dt) and the
    /// integral of Phi B over the step, from exp([[A, B], [0, 0]] dt).
    fn van_loan(
        a: &Matrix4<f64>,
        b: &Matrix4x2<f64>,
        gqg: &Matrix4<f64>,
        dt: f64,
    ) -> (Matrix4<f64>, Matrix4x2<f64>, Matrix4<f64>) {
        let mut big = DMatrix::<f64>::zeros(8, 8);
        big.view_mut((0, 0), (4, 4)).copy_from(&(-a * dt));
        big.view_mut((0, 4), (4, 4)).copy_from(&(gqg * dt));
        big.view_mut((4, 4), (4, 4)).copy_from(&(a.transpose() * dt));
        let f = big.exp();
        let f22: Matrix4<f64> = f.view((4, 4), (4, 4)).into_owned().fixed_view::<4, 4>(0, 0).into_owned();
        let f12: Matrix4<f64> = f.view((0, 4), (4, 4)).into_owned().fixed_view::<4, 4>(0, 0).into_owned();
        let qd = f22.transpose() * f12;
        let mut generator = DMatrix::<f64>::zeros(6, 6);
        generator.view_mut((0, 0), (4, 4)).copy_from(&(a * dt));
        generator.view_mut((0, 4), (4, 2)).copy_from(&(b * dt));
        let e = generator.exp();
        let phi: Matrix4<f64> = e.view((0, 0), (4, 4)).into_owned().fixed_view::<4, 4>(0, 0).into_owned();
        let ju: Matrix4x2<f64> = e.view((0, 4), (4, 2)).into_owned().fixed_view::<4, 2>(0, 0).into_owned();
        (phi, ju, (qd + qd.transpose()) * 0.5)
    }

    /// Three linear systems over a step: a chain of integrators (a bias into a heading into a
    /// position, as the unicycle's), a damped oscillator with a bias on its rate (the pendulum's
    /// friction), and a dense coupling; steps of 0.01 to 1 s.
    fn systems() -> Vec<(&'static str, Matrix4<f64>, Matrix4x2<f64>)> {
        let chain = Matrix4::new(0.0, 0.0, -0.8, 0.0, 0.0, 0.0, 0.6, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0);
        let oscillator =
            Matrix4::new(0.0, 1.0, 0.0, 0.0, -0.4, -0.05, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let dense = Matrix4::new(-0.2, 0.3, 0.1, 0.0, 0.1, -0.3, 0.2, 0.05, 0.0, 0.2, -0.1, 0.3, 0.0, 0.0, 0.0, 0.0);
        let b = Matrix4x2::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0);
        vec![
            ("chain", chain, b),
            ("oscillator", oscillator, Matrix4x2::new(0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0)),
            ("dense", dense, b),
        ]
    }

    /// The truncation of the series at |M| = |J - I| (Frobenius), as measured: a step a fifth of the
    /// time constants or shorter to the tolerance's nine digits, a long one to less.
    fn bound(m: f64) -> f64 {
        if m < 0.2 {
            1e-8
        } else if m < 0.6 {
            1e-6
        } else {
            1e-3
        }
    }

    /// The walk of each component, alone, against Van Loan's Qd, to `bound` of its largest entry,
    /// and the input noise of each input alone; on a chain of integrators exactly (M nilpotent).
    /// The walk of an Euler step too, against Van Loan's for its A = (J - I) / dt.
    #[test]
    fn the_exact_discretisation_is_van_loans() {
        for (name, a, b) in systems() {
            for dt in [0.01, 0.1, 1.0] {
                for k in 0..4 {
                    let mut e = Vector4::zeros();
                    e[k] = 1.0;
                    let (phi, _, want) = van_loan(&a, &b, &(e * e.transpose() * 0.3), dt);
                    let mut got = Matrix4::zeros();
                    add_density_walk(&mut got, &(phi - Matrix4::identity()), k, 0.3 * dt, StepKind::Flow);
                    let got = (got + got.transpose()) * 0.5;
                    let err = (got - want).abs().max() / want.abs().max();
                    let bound = bound((phi - Matrix4::identity()).norm());
                    assert!(err < bound, "{name}, dt {dt}, walk of {k}: {err:e}\n{got}\n{want}");
                    let mut got = Matrix4::zeros();
                    add_density_walk(&mut got, &(a * dt), k, 0.3 * dt, StepKind::Euler);
                    let got = (got + got.transpose()) * 0.5;
                    let err = (got - want).abs().max() / want.abs().max();
                    assert!(err < 1e-7, "{name}, dt {dt}, walk of {k}, Euler: {err:e}");
                    // The earlier form (two powers of M) misses what the chain carries further.
                    if name == "chain" && k == 3 && dt == 1.0 {
                        let m = phi - Matrix4::identity();
                        let first = (e * e.transpose()
                            + (m * e * e.transpose() + e * e.transpose() * m.transpose()) / 2.0
                            + m * e * e.transpose() * m.transpose() / 3.0)
                            * (0.3 * dt);
                        assert!((first - want).abs().max() > 1e-3 * want.abs().max(), "the old form would do");
                    }
                }
                for i in 0..2 {
                    let s = if i == 0 { Vector2::new(0.2, 0.0) } else { Vector2::new(0.0, 0.5) };
                    let (phi, ju, want) = van_loan(&a, &b, &(b * Matrix2::from_diagonal(&s) * b.transpose()), dt);
                    let mut got = Matrix4::zeros();
                    add_density_input(&mut got, &(phi - Matrix4::identity()), &ju, &(s / dt), StepKind::Flow);
                    let got = (got + got.transpose()) * 0.5;
                    let err = (got - want).abs().max() / want.abs().max();
                    let bound = bound((phi - Matrix4::identity()).norm());
                    assert!(err < bound, "{name}, dt {dt}, input {i}: {err:e}\n{got}\n{want}");
                    // An Euler step of the same system (J = I + A dt, Ju = B dt) integrates the
                    // noise over exp(A s), Van Loan's, to the series' truncation.
                    let mut got = Matrix4::zeros();
                    add_density_input(&mut got, &(a * dt), &(b * dt), &(s / dt), StepKind::Euler);
                    let got = (got + got.transpose()) * 0.5;
                    let err = (got - want).abs().max() / want.abs().max();
                    assert!(err < 1e-7, "{name}, dt {dt}, input {i}, Euler: {err:e}");
                }
            }
        }
    }

    /// Where the series stops: on M = eps I with g = e_1, v_n = eps^n e_1 against the tolerance
    /// 1e-9 / |c_n0| (Flow: 1/2, 1/12, 1/24, 19/720; Euler: 1 / n!). At eps = 0.01, v_3 = 1e-6 is
    /// above both kinds' tolerances and v_4 = 1e-8 below (Flow 3.8e-8, Euler 2.4e-8), so four
    /// vectors are kept; at 0.9 (a flow) or 10 (Euler, whose weights fall as 1 / (n + 1)!) it never stops,
    /// 13; on a chain of two integrators it ends at the
    /// exact zero, 3; on M = 0 at once, 1.
    #[test]
    fn the_series_stops_where_its_terms_are_negligible() {
        let e1 = Vector4::new(1.0, 0.0, 0.0, 0.0);
        let mut v = [Vector4::zeros(); CHAIN_TERMS + 1];
        for step in [StepKind::Flow, StepKind::Euler] {
            assert_eq!(krylov(&(Matrix4::identity() * 0.01), e1, step, &mut v), (4, true), "{step:?}");
            assert!((v[3] - e1 * 1e-6).norm() < 1e-20);
            let never = if step == StepKind::Flow { 0.9 } else { 10.0 };
            assert_eq!(krylov(&(Matrix4::identity() * never), e1, step, &mut v), (CHAIN_TERMS + 1, false), "{step:?}");
            let chain = Matrix4::new(0.0, 0.3, 0.0, 0.0, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
            assert_eq!(krylov(&chain, Vector4::new(0.0, 0.0, 1.0, 0.0), step, &mut v), (3, true), "{step:?}");
            assert_eq!(krylov(&Matrix4::zeros(), e1, step, &mut v), (1, true), "{step:?}");
        }
    }

    /// A step the series cannot sum (M = 1.5 I, beyond the binomial series' radius): the noise is
    /// the first-order form exactly, and the call says so; a short step of the same system is
    /// summed. Every term kept but a last one below 1e-3 still counts as summed (M = 0.7 I).
    #[test]
    fn a_step_too_long_for_the_series_takes_the_first_order_form_and_says_so() {
        let moving = [true, true, true, true];
        let ju = Matrix4x2::new(0.1, 0.0, 0.0, 0.2, 0.05, 0.0, 0.0, 0.0);
        let (sigma, s) = (Vector4::new(0.0, 0.0, 0.3, 0.1), Vector2::new(2.0, 3.0));
        for step in [StepKind::Flow, StepKind::Euler] {
            let j = Matrix4::identity() * if step == StepKind::Flow { 2.5 } else { 11.0 };
            let mut got = Matrix4::zeros();
            assert!(!add_density_noise(&mut got, &j, Some((&ju, &s)), Some((&sigma, 0.5)), &moving, step));
            let mut want = Matrix4::zeros();
            crate::covariance::add_input_noise(&mut want, &ju, &s, &moving);
            for k in [2, 3] {
                crate::covariance::add_walk(&mut want, &j, k, sigma[k] * sigma[k] * 0.5, &moving);
            }
            assert_eq!(got, want, "{step:?}");
            let mut short = Matrix4::zeros();
            assert!(add_density_noise(
                &mut short,
                &(Matrix4::identity() * 1.01),
                Some((&ju, &s)),
                Some((&sigma, 0.5)),
                &moving,
                step
            ));
        }
        let mut v = [Vector4::zeros(); CHAIN_TERMS + 1];
        let e1 = Vector4::new(1.0, 0.0, 0.0, 0.0);
        assert_eq!(krylov(&(Matrix4::identity() * 0.7), e1, StepKind::Flow, &mut v), (CHAIN_TERMS + 1, true));
        // A discrete map takes the first-order form by design, and that is not a failure.
        let j = Matrix4::identity() * 2.5;
        let mut map = Matrix4::zeros();
        assert!(add_density_noise(&mut map, &j, Some((&ju, &s)), Some((&sigma, 0.5)), &moving, StepKind::Map));
        let mut want = Matrix4::zeros();
        crate::covariance::add_input_noise(&mut want, &ju, &s, &moving);
        for k in [2, 3] {
            crate::covariance::add_walk(&mut want, &j, k, sigma[k] * sigma[k] * 0.5, &moving);
        }
        assert_eq!(map, want);
        // The input alone, or the walk alone: each summed on a short step, each taken to first
        // order on a long one.
        let m = Matrix4::new(0.0, 0.02, 0.0, 0.0, -0.01, 0.0, 0.03, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let short = Matrix4::identity() + m;
        let mut got = Matrix4::zeros();
        assert!(add_density_noise::<f64, 4, 2>(&mut got, &short, Some((&ju, &s)), None, &moving, StepKind::Flow));
        let mut exact = Matrix4::zeros();
        assert!(add_density_input(&mut exact, &m, &ju, &s, StepKind::Flow));
        assert_eq!(got, (exact + exact.transpose()) * 0.5);
        let mut got = Matrix4::zeros();
        assert!(add_density_noise::<f64, 4, 2>(&mut got, &short, None, Some((&sigma, 0.5)), &moving, StepKind::Flow));
        let mut first = Matrix4::zeros();
        for k in [2, 3] {
            crate::covariance::add_walk(&mut first, &short, k, sigma[k] * sigma[k] * 0.5, &moving);
        }
        assert!((got - first).abs().max() > 1e-12, "the exact walk reaches further than one link");
        let long = Matrix4::identity() * 2.5;
        let mut got = Matrix4::zeros();
        assert!(!add_density_noise::<f64, 4, 2>(&mut got, &long, Some((&ju, &s)), None, &moving, StepKind::Flow));
        let mut want = Matrix4::zeros();
        crate::covariance::add_input_noise(&mut want, &ju, &s, &moving);
        assert_eq!(got, want);
        let mut got = Matrix4::zeros();
        assert!(!add_density_noise::<f64, 4, 2>(&mut got, &long, None, Some((&sigma, 0.5)), &moving, StepKind::Flow));
    }

    use nalgebra::Matrix2;

    #[test]
    fn conversions_match_the_per_step_forms_on_their_step() {
        let (sigma, period) = (0.02, 0.005);
        let d = density_from_sample_std(sigma, period);
        // Per sample: sigma^2; as a density over the same period: d^2 / period.
        assert!((d * d / period - sigma * sigma).abs() < 1e-18);
        // Density d: d^2 T over one step T; the lecture's rate r: (r T)^2.
        let r = 1f64.to_radians() / 600.0;
        let d = density_from_per_step_rate(r, period);
        assert!((d * d * period - (r * period).powi(2)).abs() < 1e-24);
    }
}
