//! Process and input noise, and how one step of length dt turns them into a covariance.
//!
//! The default is a continuous-time density, in the units of an IMU datasheet: splitting a
//! prediction into smaller steps leaves P where it was. The lecture's per-step convention stays
//! available under its own name, for the cases that reproduce the lecture's numbers on a fixed step.
//!
//! | convention | what you give | covariance of one step |
//! |---|---|---|
//! | [`ProcessNoise::Density`] | sigma per sqrt(s) of a random walk (a gyro's rate random walk, rad/s/sqrt(s)) | q = sigma^2 dt, integrated with what it feeds (see `Ekf::predict`) |
//! | [`ProcessNoise::PerStepRate`] | the lecture's rate r (unit per s) | q = (r dt)^2 |
//! | [`InputNoise::Density`] | the density of the noise on the input (a gyro's angle random walk, rad/s/sqrt(Hz) = rad/sqrt(s)) | Ju S Ju' / dt |
//! | [`InputNoise::PerSample`] | a standard deviation per sample, added at every step | Ju diag(sigma^2) Ju' |
//!
//! A per-sample sigma measured at a sample period T is the density sigma sqrt(T) (see
//! [`density_from_sample_std`]); the lecture's q44 = (T r)^2 on its fixed step T is the density
//! r sqrt(T) (see [`density_from_per_step_rate`]).

use nalgebra::{SMatrix, SVector};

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
    /// Density of white noise on each input (unit sqrt(s)): one step adds Ju S Ju' / dt with
    /// S = diag(density^2), to first order independent of dt.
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
/// `period` [s]: sample_std * sqrt(period).
pub fn density_from_sample_std(sample_std: f64, period: f64) -> f64 {
    sample_std * crate::math::sqrt(period)
}

/// The density that adds, on a step of `period` [s], the same variance as the lecture's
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
pub(crate) struct StepNoise<const N: usize, const NU: usize> {
    walk: SVector<f64, N>,
    walk_scaling: Scaling,
    input_var: SVector<f64, NU>,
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

    /// The factor on Ju diag(input variances) Ju' for a step of `dt`; `None` when the step adds
    /// no input noise, so that Ju need not be computed.
    #[inline(always)]
    pub(crate) fn input_factor(&self, dt: f64) -> Option<f64> {
        self.input_scaling.input_factor(dt).filter(|_| self.input_var.iter().any(|&q| q != 0.0))
    }

    /// Adds the step's noise to P = J P J': the input noise through Ju (with `input_factor`'s
    /// factor), and the random walk. Per step the walk is diag((rate dt)^2). As a density
    /// Qc = diag(sigma^2) it is the integral of Phi(s) Qc Phi(s)' over the step, to third order in
    /// dt with M = J - I, dt [Qc + (M Qc + Qc M') / 2 + M Qc M' / 3]: sigma^2 dt for a parameter
    /// that nothing moves, and exact for a random walk that feeds an integrator (a bias into a
    /// heading, a rate into an angle), so slicing a step finer leaves P where it was.
    #[inline(always)]
    pub(crate) fn add_to(
        &self,
        p: &mut SMatrix<f64, N, N>,
        j: &SMatrix<f64, N, N>,
        ju: &SMatrix<f64, N, NU>,
        input_factor: Option<f64>,
        dt: f64,
        moving: &[bool; N],
    ) {
        if let Some(factor) = input_factor {
            if factor.is_finite() {
                crate::covariance::add_input_noise(p, ju, &(self.input_var * factor), moving);
            } else {
                Self::add_short_step_input_noise(p, ju, &self.input_var, dt, moving);
            }
        }
        for k in (0..N).filter(|&k| self.walk[k] != 0.0) {
            let s = self.walk[k];
            match self.walk_scaling {
                Scaling::PerStep => p[(k, k)] += (s * dt) * (s * dt),
                // One rank-one term per component that walks (usually a parameter or two).
                Scaling::Density => crate::covariance::add_walk(p, j, k, s * s * dt, moving),
            }
        }
    }
}

impl<const N: usize, const NU: usize> StepNoise<N, NU> {
    /// The input noise Ju S Ju' / dt of a step so short that 1 / dt overflows (a subnormal dt,
    /// below 1 / f64::MAX = 5.6e-309 s), as (Ju / sqrt(dt)) S (Ju / sqrt(dt))': 1 / sqrt(dt) is
    /// at most 4.5e161, and Ju, about dt times df/du, scaled by it is about sqrt(dt) df/du, so no
    /// intermediate overflows and the noise underflows towards dt S, as it should. Kept out of
    /// line: the ordinary step takes the 1 / dt above.
    #[cold]
    #[inline(never)]
    fn add_short_step_input_noise(
        p: &mut SMatrix<f64, N, N>,
        ju: &SMatrix<f64, N, NU>,
        input_var: &SVector<f64, NU>,
        dt: f64,
        moving: &[bool; N],
    ) {
        let scaled = ju * (1.0 / crate::math::sqrt(dt));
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
            noise.add_to(&mut p, &eye, &(b * dt), noise.input_factor(dt), dt, &[true, true]);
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
