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
/// exactly over the step ([`integrated_noise`]): the covariance that white noise builds up within
/// the step through every link it feeds (a gyro's noise into the heading, and the heading into the
/// position), so that slicing a step finer leaves P where it was. For a discrete map
/// (`StepKind::Map`), whose motion within the step is not declared, and for a step too long for
/// the series to be summed (it returns false then), to first order: the walk with the one link it
/// feeds, the input as Ju S Ju' / dt. The filter and the batch likelihood (in dual numbers) both
/// take their noise from here.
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
        let (built, exact) = integrated_noise(j, input, walk, moving, step);
        if exact {
            *p += built;
            return true;
        }
        summed = false;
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

/// The most terms the noise's series take. The integral's series (`integrated_noise`) always
/// converges, its n-th term about |2A|^n / (n + 1)!; where the noise feeds a chain of integrators
/// (M nilpotent) it ends by itself and is exact. The logarithm a flow needs converges for |M| < 1
/// only, as |M|^n / n: its truncation is about 1e-15 at |M| = 0.1 (a step a tenth of the model's
/// time constant), 1e-6 at 0.56 (measured against Van Loan's construction); the tolerance below
/// stops both at nine digits first.
pub const CHAIN_TERMS: usize = 40;

/// A term of a series is negligible below this fraction of the largest earlier one, entry by
/// entry: nine digits, far finer than any noise density is known, and the series' cost on an
/// ordinary step (|M| about 0.005 at 200 Hz: four terms).
const CHAIN_TOLERANCE: f64 = 1e-9;

/// Where every term is kept, the series counts as summed if its last term is below this fraction
/// of the largest earlier one: the truncation then stays about as small.
const SUMMED: f64 = 1e-3;

/// Q = the integral over the step of Phi(tau) Qc Phi(tau)', with Phi(tau) the transition of the
/// linearisation held over a fraction tau of the step and Qc the noise entering over it (each walk
/// q_k e_k e_k', each input G_i (S_i / dt) G_i'): J^tau for a flow (RK4), exp(tau M) for an Euler
/// step, with M = J - I (zero in the rows the step leaves still). Written Phi(tau) = exp(tau A)
/// (A = M for Euler, log(I + M) for a flow), so that Phi X Phi' = exp(tau L)(X) with
/// L(X) = A X + X A', and the integral is sum_n L^n(Qc) / (n + 1)!: one product A X a term for all
/// the sources at once. A flow's Ju is dt W B with W = sum_k d_k M^k (d = 1, 1/2, -1/12, ...), so
/// B dt = W^-1 Ju = sum_k (-1)^k M^k Ju / (k + 1), the series of log(I + M) M^-1. With M = 0 it
/// is the first-order Ju S Ju' / dt + diag(q). Exactly symmetric. Returns false where a series
/// could not be summed (|M| near or beyond 1: a step as long as the model's time constants).
/// Generic over the scalar, so that the batch likelihood (in dual numbers of its unknowns)
/// integrates the noise as the filter does.
fn integrated_noise<T: RealField + Copy, const N: usize, const NU: usize>(
    j: &SMatrix<T, N, N>,
    input: Option<(&SMatrix<T, N, NU>, &SVector<T, NU>)>,
    walk: Option<(&SVector<T, N>, T)>,
    moving: &[bool; N],
    step: StepKind,
) -> (SMatrix<T, N, N>, bool) {
    let m = j - SMatrix::<T, N, N>::identity();
    let mut summed = true;
    let generator = match step {
        StepKind::Flow => {
            // log(I + M) = M - M^2 / 2 + M^3 / 3 - ...: t_n = -t_{n-1} M n / (n + 1) from t_0 = M.
            let (a, ok) =
                series(m, |n, t| moving_product(&m, t, moving) * convert::<T>(-(n as f64) / (n as f64 + 1.0)));
            summed &= ok;
            a
        }
        StepKind::Euler | StepKind::Map => m,
    };
    let mut qc = SMatrix::<T, N, N>::zeros();
    if let Some((ju, var_over_dt)) = input {
        let g = match step {
            // A flow's B dt: t_n = -M t_{n-1} n / (n + 1) from t_0 = Ju.
            StepKind::Flow => {
                let (g, ok) =
                    series(*ju, |n, t| moving_product(&m, t, moving) * convert::<T>(-(n as f64) / (n as f64 + 1.0)));
                summed &= ok;
                g
            }
            // An Euler step's Ju is dt B itself.
            StepKind::Euler | StepKind::Map => *ju,
        };
        for i in (0..NU).filter(|&i| !var_over_dt[i].is_zero()) {
            qc.ger(var_over_dt[i], &g.column(i), &g.column(i), T::one());
        }
    }
    for (k, q) in walks(walk) {
        qc[(k, k)] += q;
    }
    // t_n = L(t_{n-1}) / (n + 1) = L^n(Qc) / (n + 1)!, each exactly symmetric.
    let (q, ok) = series(qc, |n, t| {
        let y = moving_product(&generator, t, moving);
        (y + y.transpose()) * convert::<T>(1.0 / (n as f64 + 1.0))
    });
    (q, summed && ok)
}

/// a x where a is zero outside the `moving` rows: those rows only.
#[inline(always)]
fn moving_product<T: RealField + Copy, const N: usize, const C: usize>(
    a: &SMatrix<T, N, N>,
    x: &SMatrix<T, N, C>,
    moving: &[bool; N],
) -> SMatrix<T, N, C> {
    let mut out = SMatrix::<T, N, C>::zeros();
    for i in (0..N).filter(|&i| moving[i]) {
        for c in 0..C {
            out[(i, c)] = a.row(i).tr_dot(&x.column(c));
        }
    }
    out
}

fn convert<T: RealField + Copy>(v: f64) -> T {
    nalgebra::convert::<f64, T>(v)
}

/// t_0 + t_1 + ... with t_n = next(n, t_{n-1}): until a term is exactly zero, or every entry of it
/// is below `CHAIN_TOLERANCE` of that entry's largest earlier term (so that the test does not mix
/// units), or `CHAIN_TERMS` terms. Returns the sum and whether it counts as summed: where every
/// term was kept, whether the last one is below `SUMMED` of the largest earlier.
#[inline(always)]
fn series<T: RealField + Copy, const R: usize, const C: usize>(
    t0: SMatrix<T, R, C>,
    mut next: impl FnMut(usize, &SMatrix<T, R, C>) -> SMatrix<T, R, C>,
) -> (SMatrix<T, R, C>, bool) {
    let below = |t: &SMatrix<T, R, C>, largest: &SMatrix<T, R, C>, tolerance: f64| {
        let tolerance = convert::<T>(tolerance);
        t.iter().zip(largest.iter()).all(|(x, l)| x.abs() <= tolerance * *l)
    };
    let mut largest = t0.abs();
    let (mut sum, mut term) = (t0, t0);
    for n in 1..CHAIN_TERMS {
        term = next(n, &term);
        if below(&term, &largest, CHAIN_TOLERANCE) {
            return (sum, true);
        }
        largest.zip_apply(&term, |l, x| *l = l.max(x.abs()));
        sum += term;
    }
    let summed = below(&term, &largest, SUMMED);
    (sum, summed)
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

    /// The noise of one walk or one input alone, through `add_density_noise` with every row moving.
    fn exact<const NU: usize>(
        j: &Matrix4<f64>,
        input: Option<(&SMatrix<f64, 4, NU>, &SVector<f64, NU>)>,
        walk: Option<(&Vector4<f64>, f64)>,
        step: StepKind,
    ) -> Matrix4<f64> {
        let mut got = Matrix4::zeros();
        assert!(add_density_noise(&mut got, j, input, walk, &[true; 4], step), "summed");
        assert_eq!(got, got.transpose(), "exactly symmetric");
        got
    }

    /// The walk of each component, alone, against Van Loan's Qd, to `bound` of its largest entry,
    /// and the input noise of each input alone; on a chain of integrators exactly (M nilpotent).
    /// The walk of an Euler step too, against Van Loan's for its A = (J - I) / dt.
    #[test]
    fn the_exact_discretisation_is_van_loans() {
        for (name, a, b) in systems() {
            for dt in [0.01, 0.1, 1.0] {
                for k in 0..4 {
                    let mut sigma = Vector4::zeros();
                    sigma[k] = 0.3f64.sqrt();
                    let e = sigma / sigma[k];
                    let (phi, _, want) = van_loan(&a, &b, &(e * e.transpose() * 0.3), dt);
                    let got = exact::<1>(&phi, None, Some((&sigma, dt)), StepKind::Flow);
                    let err = (got - want).abs().max() / want.abs().max();
                    let bound = bound((phi - Matrix4::identity()).norm());
                    assert!(err < bound, "{name}, dt {dt}, walk of {k}: {err:e}\n{got}\n{want}");
                    let got = exact::<1>(&(Matrix4::identity() + a * dt), None, Some((&sigma, dt)), StepKind::Euler);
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
                    let got = exact(&phi, Some((&ju, &(s / dt))), None, StepKind::Flow);
                    let err = (got - want).abs().max() / want.abs().max();
                    let bound = bound((phi - Matrix4::identity()).norm());
                    assert!(err < bound, "{name}, dt {dt}, input {i}: {err:e}\n{got}\n{want}");
                    // An Euler step of the same system (J = I + A dt, Ju = B dt) integrates the
                    // noise over exp(A s), Van Loan's, to the series' truncation.
                    let got =
                        exact(&(Matrix4::identity() + a * dt), Some((&(b * dt), &(s / dt))), None, StepKind::Euler);
                    let err = (got - want).abs().max() / want.abs().max();
                    assert!(err < 1e-7, "{name}, dt {dt}, input {i}, Euler: {err:e}");
                }
                // Every source at once is the sum of each alone, to rounding: the sources share
                // the series, not their terms' stopping.
                let (phi, ju, _) = van_loan(&a, &b, &Matrix4::zeros(), dt);
                let (sigma, s) = (Vector4::new(0.1, 0.0, 0.3, 0.2), Vector2::new(0.2, 0.5));
                let all = exact(&phi, Some((&ju, &(s / dt))), Some((&sigma, dt)), StepKind::Flow);
                let mut each = exact(&phi, Some((&ju, &(s / dt))), None, StepKind::Flow);
                for k in [0, 2, 3] {
                    let mut alone = Vector4::zeros();
                    alone[k] = sigma[k];
                    each += exact::<1>(&phi, None, Some((&alone, dt)), StepKind::Flow);
                }
                let err = (all - each).abs().max() / all.abs().max();
                assert!(err < bound((phi - Matrix4::identity()).norm()), "{name}, dt {dt}: {err:e}");
            }
        }
    }

    /// Where the series stops, counted on t_n = eps t_{n-1} from t_0 = 1: at eps = 0.01, t_4 = 1e-8
    /// is above the tolerance 1e-9 and t_5 below, so five terms are kept; at 0.9 it never stops
    /// (CHAIN_TERMS), and is not summed; at 0.7 it never stops either, but its last term,
    /// 0.7^39 = 9e-7, is below 1e-3 and it counts as summed; an exact zero ends it at once. Entry
    /// by entry: a term that is new in an entry (zero before) is never negligible there.
    #[test]
    fn the_series_stops_where_its_terms_are_negligible() {
        let run = |t0: SMatrix<f64, 1, 2>, eps: f64| {
            let mut terms = 1;
            let (sum, summed) = series(t0, |_, t| {
                terms += 1;
                t * eps
            });
            (sum, summed, terms)
        };
        let one = SMatrix::<f64, 1, 2>::new(1.0, 0.0);
        let (sum, summed, terms) = run(one, 0.01);
        assert_eq!((summed, terms), (true, 6), "five kept, the sixth below");
        assert!((sum[0] - (1.0 + 0.01 + 1e-4 + 1e-6 + 1e-8)).abs() < 1e-18);
        assert_eq!((run(one, 0.9).1, run(one, 0.9).2), (false, CHAIN_TERMS));
        assert_eq!((run(one, 0.7).1, run(one, 0.7).2), (true, CHAIN_TERMS));
        assert_eq!((run(one, 0.0).1, run(one, 0.0).2), (true, 2));
        // The second entry is zero in t_0 and 1 from t_1 on (a link the first term does not
        // show): the series goes on while it grows, 1, 2, 3, ... up to CHAIN_TERMS.
        let mut count = 0;
        let (sum, summed) = series(one, |_, t| {
            count += 1;
            SMatrix::<f64, 1, 2>::new(t[0] * 1e-12, 1.0)
        });
        assert!(!summed && count == CHAIN_TERMS - 1, "{count}");
        assert_eq!(sum[1], (CHAIN_TERMS - 1) as f64);
    }

    /// A step the series cannot sum (M = 1.5 I, beyond the logarithm's radius; M = 10 I for
    /// Euler, whose terms grow as 20^n / (n + 1)! for longer than the series is kept): the noise is
    /// the first-order form exactly, and the call says so; a short step of the same system is
    /// summed.
    #[test]
    fn a_step_too_long_for_the_series_takes_the_first_order_form_and_says_so() {
        let moving = [true, true, true, true];
        let ju = Matrix4x2::new(0.1, 0.0, 0.0, 0.2, 0.05, 0.0, 0.0, 0.0);
        let (sigma, s) = (Vector4::new(0.0, 0.0, 0.3, 0.1), Vector2::new(2.0, 3.0));
        for step in [StepKind::Flow, StepKind::Euler] {
            let j = Matrix4::identity() * if step == StepKind::Flow { 2.5 } else { 31.0 };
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

    /// Rows marked still are never read: the products skip them, so a mask that marks the still
    /// rows of J gives the dense result, bit for bit.
    #[test]
    fn the_still_rows_are_skipped_and_give_the_dense_result() {
        let m = Matrix4::new(0.0, 0.02, 0.01, 0.0, -0.01, 0.0, 0.03, 0.005, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let ju = Matrix4x2::new(0.1, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0);
        let (sigma, s) = (Vector4::new(0.0, 0.1, 0.3, 0.1), Vector2::new(2.0, 3.0));
        for step in [StepKind::Flow, StepKind::Euler] {
            let (mut masked, mut dense) = (Matrix4::zeros(), Matrix4::zeros());
            let j = Matrix4::identity() + m;
            let mask = [true, true, false, false];
            assert!(add_density_noise(&mut masked, &j, Some((&ju, &s)), Some((&sigma, 0.5)), &mask, step));
            assert!(add_density_noise(&mut dense, &j, Some((&ju, &s)), Some((&sigma, 0.5)), &[true; 4], step));
            assert_eq!(masked, dense, "{step:?}");
            assert_eq!(moving_product(&m, &Matrix4::identity(), &mask), m);
            assert_eq!(moving_product(&m, &Matrix4::identity(), &[false, true, false, false]).row(0).sum(), 0.0);
        }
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
