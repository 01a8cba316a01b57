//! The contracts between the code that `model!` generates and the generic filter. The macro
//! implements these traits with the user's equations; everything numeric lives in the runtime.

use nalgebra::{SMatrix, SVector};

/// A scalar the model equations are evaluated with: `f64` for values, dual numbers for Jacobians.
#[cfg(feature = "std")]
pub trait ModelScalar: num_dual::DualNum<Primitive = f64> + Copy {}
#[cfg(feature = "std")]
impl<D: num_dual::DualNum<Primitive = f64> + Copy> ModelScalar for D {}

/// A scalar the model equations are evaluated with: without `std` there are no dual numbers, and
/// the generic equations run at `f64` only (the filter uses the symbolic Jacobians).
#[cfg(not(feature = "std"))]
pub trait ModelScalar: crate::math::Scalar + nalgebra::RealField + From<f64> + Copy {}
#[cfg(not(feature = "std"))]
impl ModelScalar for f64 {}

/// A struct of `K` named `f64` fields that maps to and from a static vector, in declaration order.
///
/// Every struct that `model!` generates (states, inputs, parameters, measurements, per-measurement
/// data, augmented vectors) implements it, so the runtime never needs to know a field by name.
pub trait NamedVector<const K: usize>: Copy {
    /// The field names, in vector order.
    const NAMES: [&'static str; K];
    /// Which components are angles, wrapped to (-pi, pi].
    const ANGLES: [bool; K] = [false; K];
    /// Which components must be positive: an observation's `#[positive]` outputs (a range). A
    /// measurement whose such output is not is refused, and the filter left as it was.
    const POSITIVE: [bool; K] = [false; K];
    /// Returns the fields as a vector.
    fn to_vector(&self) -> SVector<f64, K>;
    /// Builds the struct from a vector.
    fn from_vector(v: &SVector<f64, K>) -> Self;
}

/// A process model x(k+1) = f(x(k), u(k), p) with `NX` states, `NU` inputs and `NP` parameters.
pub trait Model<const NX: usize, const NU: usize, const NP: usize> {
    /// The model's name, for messages.
    const NAME: &'static str;
    /// The typed state.
    type State: NamedVector<NX>;
    /// The typed input.
    type Input: NamedVector<NU>;
    /// The typed parameters; `Default` gives the declared nominal values.
    type Params: NamedVector<NP> + Default;
    /// The measurement noise (standard deviations) of every observation model of the model.
    type Noise: Copy;

    /// Advances the state by one step of length `dt`. For a model declared in continuous time this
    /// is the chosen integrator (Euler or RK4) applied to the user's derivative.
    fn process<D: ModelScalar>(x: &SVector<D, NX>, u: &SVector<D, NU>, p: &SVector<D, NP>, dt: f64) -> SVector<D, NX>;

    /// The states the process leaves exactly as they are (`l = l;`, or `dl/dt = 0`): their rows
    /// of J are the identity's and of Ju zero, so the covariance algebra skips them.
    const STILL: [bool; NX] = [false; NX];

    /// The index of the w component of every unit-quaternion state (`#[rotation] q` declares
    /// q_w, q_x, q_y, q_z): its filters hold it whole and keep its covariance on the 3-dof tangent
    /// space ([`crate::Ekf`]).
    const ROTATIONS: &'static [usize] = &[];

    /// What the step is of the continuous system its noise densities live on, so that a step's
    /// noise is integrated over the dynamics the step stands for ([`crate::noise`]).
    const STEP: StepKind = StepKind::Map;

    /// The step f and its Jacobians by the states, by the inputs if `input`, and by the
    /// parameters marked in `params` (the others' columns are left zero). `model!` generates it as
    /// straight-line code differentiated at compile time, or, for a model declared with
    /// `#[jacobians(autodiff)]`, with dual numbers ([`crate::autodiff::linearise_process`]).
    fn linearise_process(
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        p: &SVector<f64, NP>,
        dt: f64,
        input: bool,
        params: &[bool; NP],
    ) -> ProcessLinearisation<NX, NU, NP>;

    /// [`linearise_process`](Self::linearise_process) with the states and parameters in scalar
    /// `D` (dual numbers of a batch fit's unknowns), the inputs and `dt` `f64`: the same
    /// straight-line code, so the fit's gradient takes first derivatives of the generated
    /// Jacobians rather than nested dual numbers through the model. `None` where the model has no
    /// generated Jacobians (`#[jacobians(autodiff)]`), and the filter nests dual numbers.
    #[cfg(feature = "std")]
    fn linearise_process_in<D: crate::KernelScalar>(
        _x: &SVector<D, NX>,
        _u: &SVector<f64, NU>,
        _p: &SVector<D, NP>,
        _dt: f64,
        _input: bool,
        _params: &[bool; NP],
    ) -> Option<ProcessLinearisation<NX, NU, NP, D>> {
        None
    }

    /// Checks every observation's noise table entry (finite, not negative), so that a filter is
    /// rejected when it is built rather than at every update. `model!` generates it.
    fn validate_noise(_noise: &Self::Noise) -> Result<(), crate::EstimatorError> {
        Ok(())
    }
}

/// How a model's step relates to the continuous system dx/dt = g(x, u) whose noise densities
/// the filter integrates over the step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepKind {
    /// A discrete `process(dt)`: a map whose motion within the step is not declared (it may be an
    /// Euler step, x + dt g, or an exact one, p + v dt + a dt^2 / 2, and the two give different
    /// noise). The noise is integrated over the first-order reading Phi(s) = I + (s / dt)(J - I):
    /// a walk with the one link it feeds, an input's noise as Ju S Ju' / dt. Declare the model
    /// with `dynamics(euler)` or `dynamics(rk4)` for the exact integral.
    Map,
    /// `dynamics(euler)`: x + dt g(x, u), so J = I + dt A and Ju = dt B, and within the step the
    /// state moves by exp(A s).
    Euler,
    /// The flow of g over the step (RK4): J = exp(A dt) and Ju = the integral of exp(A s) B, so
    /// within the step the state moves by J^(s / dt).
    Flow,
}

/// Checks the standard deviations of one observation, naming the output that is wrong.
pub fn check_observation_noise<O, const NX: usize, const NP: usize, const NZ: usize, const ND: usize>(
    std: &O,
) -> Result<(), crate::EstimatorError>
where
    O: Observation<NX, NP, NZ, ND>,
{
    crate::validation::check_std(&std.to_vector(), &O::NAMES, |name, reason| crate::EstimatorError::InvalidNoise {
        observation: O::NAME,
        name,
        reason,
    })
}

/// Observation `O` as a value: what a call that must be told which observation to use takes, so
/// that its sizes are inferred (`model!` gives each observation one, `Gps::observed()`), as in
/// `Replay::observation(Gps::observed(), path)` or `identifiability(&filter, Gps::observed(), ..)`.
pub struct Observed<O, const NZ: usize, const ND: usize>(core::marker::PhantomData<fn() -> O>);

impl<O, const NZ: usize, const ND: usize> Observed<O, NZ, ND> {
    /// The marker.
    pub const fn new() -> Self {
        Self(core::marker::PhantomData)
    }
}

impl<O, const NZ: usize, const ND: usize> Clone for Observed<O, NZ, ND> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<O, const NZ: usize, const ND: usize> Copy for Observed<O, NZ, ND> {}

impl<O, const NZ: usize, const ND: usize> Default for Observed<O, NZ, ND> {
    fn default() -> Self {
        Self::new()
    }
}

impl<O, const NZ: usize, const ND: usize> core::fmt::Debug for Observed<O, NZ, ND> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "Observed<{}>", core::any::type_name::<O>())
    }
}

/// An observation model z = h(x, p; data) with `NZ` outputs and `ND` per-measurement data.
///
/// The implementing type is the typed measurement itself, so `ekf.update(&z, &data)` infers the model.
pub trait Observation<const NX: usize, const NP: usize, const NZ: usize, const ND: usize>: NamedVector<NZ> {
    /// The observation's name, for messages.
    const NAME: &'static str;
    /// The per-measurement data, for example the position of the landmark that was observed.
    type Data: NamedVector<ND>;
    /// The model-wide noise table this observation takes its standard deviations from.
    type Noise: Copy;

    /// Picks this observation's standard deviations out of the model's noise table.
    fn noise_std(noise: &Self::Noise) -> Self;

    /// Predicts the measurement.
    fn observe<D: ModelScalar>(x: &SVector<D, NX>, p: &SVector<D, NP>, data: &SVector<f64, ND>) -> SVector<D, NZ>;

    /// The predicted measurement h and its Jacobians by the states and by the parameters marked
    /// in `params`, generated as [`Model::linearise_process`] is.
    fn linearise(
        x: &SVector<f64, NX>,
        p: &SVector<f64, NP>,
        data: &SVector<f64, ND>,
        params: &[bool; NP],
    ) -> ObservationLinearisation<NZ, NX, NP>;

    /// [`linearise`](Self::linearise) in scalar `D`, as [`Model::linearise_process_in`].
    #[cfg(feature = "std")]
    fn linearise_in<D: crate::KernelScalar>(
        _x: &SVector<D, NX>,
        _p: &SVector<D, NP>,
        _data: &SVector<f64, ND>,
        _params: &[bool; NP],
    ) -> Option<ObservationLinearisation<NZ, NX, NP, D>> {
        None
    }
}

/// One step of a process model and its Jacobians, in the model's own coordinates, in scalar `S`
/// (`f64` for the generated code).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcessLinearisation<const NX: usize, const NU: usize, const NP: usize, S = f64> {
    /// f(x, u, p).
    pub value: SVector<S, NX>,
    /// df/dx.
    pub state: SMatrix<S, NX, NX>,
    /// df/du.
    pub input: SMatrix<S, NX, NU>,
    /// df/dp; a linearisation computes only the columns it is asked for.
    pub params: SMatrix<S, NX, NP>,
}

impl<const NX: usize, const NU: usize, const NP: usize, S: nalgebra::Scalar + num_traits::Zero>
    ProcessLinearisation<NX, NU, NP, S>
{
    /// All zeros; generated code fills in the entries that are not structurally zero.
    pub fn zeros() -> Self {
        Self { value: SVector::zeros(), state: SMatrix::zeros(), input: SMatrix::zeros(), params: SMatrix::zeros() }
    }
}

/// A predicted measurement and its Jacobians, in the model's own coordinates, in scalar `S`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObservationLinearisation<const NZ: usize, const NX: usize, const NP: usize, S = f64> {
    /// h(x, p; data).
    pub value: SVector<S, NZ>,
    /// dh/dx.
    pub state: SMatrix<S, NZ, NX>,
    /// dh/dp.
    pub params: SMatrix<S, NZ, NP>,
}

impl<const NZ: usize, const NX: usize, const NP: usize, S: nalgebra::Scalar + num_traits::Zero>
    ObservationLinearisation<NZ, NX, NP, S>
{
    /// All zeros; generated code fills in the entries that are not structurally zero.
    pub fn zeros() -> Self {
        Self { value: SVector::zeros(), state: SMatrix::zeros(), params: SMatrix::zeros() }
    }
}

/// One filter generated from a model: which parameters it appends to the state, and how each
/// component of its mean is held.
///
/// The mean X = [x; p_e] has `M` = `NX` + the number of estimated parameters components (each
/// quaternion four); the covariance `N` degrees of freedom (each rotation three, about the body
/// axes; `N` = `M` without rotations).
pub trait Filter<const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize> {
    /// The filter's name, for messages.
    const NAME: &'static str;
    /// The model the filter runs.
    type Model: Model<NX, NU, NP>;
    /// The typed mean, with one field per state component and estimated parameter.
    type Augmented: NamedVector<M> + Default;
    /// The typed tangent vector: standard deviations, noise and errors, one field per degree of
    /// freedom (a rotation `q` has `q_x, q_y, q_z`, in rad about the body axes). Without rotations
    /// it is [`Filter::Augmented`].
    type Tangent: NamedVector<N> + Default;
    /// Indices, into the parameter vector, of the parameters appended to the state (in order).
    const ESTIMATED: &'static [usize];
    /// How each mean component is held internally, in mean order (`#[positive]` and
    /// `#[bounded(lo, hi)]` parameters); components beyond the slice are held as they are.
    const TRANSFORMS: &'static [Transform] = &[];
}

/// How the filter holds an estimated parameter: as it is, or through a map that keeps it inside
/// its domain whatever the update does. The mean and sigma a user gives and reads are in the
/// parameter's own units; the filter's mean and P (`Ekf::mean`, `Ekf::covariance`) are internal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Transform {
    /// k itself.
    Identity,
    /// theta = ln k, for k > 0 (`#[positive]`).
    Log,
    /// theta = ln((k - lo) / (hi - k)), for lo < k < hi (`#[bounded(lo, hi)]`).
    Logit {
        /// The lower bound.
        lo: f64,
        /// The upper bound.
        hi: f64,
    },
}

impl Transform {
    /// theta from k; NaN outside the domain.
    pub fn to_internal(self, k: f64) -> f64 {
        match self {
            Transform::Identity => k,
            Transform::Log if k > 0.0 => crate::math::ln(k),
            Transform::Logit { lo, hi } if lo < k && k < hi => {
                let (above, below) = (k - lo, hi - k);
                let ratio = above / below;
                // A ratio beyond f64 (k within a rounding of hi with a far lower bound) or below
                // its normal range takes the logarithms apart: ln(above) - ln(below) is finite.
                if ratio.is_finite() && ratio >= f64::MIN_POSITIVE {
                    crate::math::ln(ratio)
                } else {
                    crate::math::ln(above) - crate::math::ln(below)
                }
            }
            _ => f64::NAN,
        }
    }

    /// k from theta, in any scalar (dual numbers carry the derivative through).
    pub fn to_external<D: ModelScalar>(self, theta: D) -> D {
        match self {
            Transform::Identity => theta,
            Transform::Log => theta.exp(),
            // The logistic through e = exp(-|theta|) <= 1: for theta < 0, lo + (hi - lo) e / (1 + e),
            // which keeps k - lo where 1 / (1 + exp(-theta)) would overflow to lo exactly.
            Transform::Logit { lo, hi } if theta.re() < 0.0 => {
                let e = theta.exp();
                D::from(lo) + D::from(hi - lo) * e / (D::from(1.0) + e)
            }
            Transform::Logit { lo, hi } => D::from(lo) + D::from(hi - lo) / (D::from(1.0) + (-theta).exp()),
        }
    }

    /// dk / dtheta at theta: what turns a derivative by k into one by theta, and theta's sigma
    /// into k's (the delta method).
    pub fn slope(self, theta: f64) -> f64 {
        self.slope_of(theta)
    }

    /// [`slope`](Self::slope) in any scalar: dual numbers carry the slope's own derivative.
    pub fn slope_of<D: ModelScalar>(self, theta: D) -> D {
        match self {
            Transform::Identity => D::from(1.0),
            Transform::Log => theta.exp(),
            Transform::Logit { lo, hi } => {
                // (k - lo)(hi - k) / (hi - lo) = (hi - lo) e / (1 + e)^2 with e = exp(-|theta|) <= 1:
                // from theta itself, so that it underflows only where the slope does (k - lo
                // recomputed from theta is lost to rounding near a bound).
                let e = if theta.re() < 0.0 { theta.exp() } else { (-theta).exp() };
                let one = D::from(1.0);
                D::from(hi - lo) * e / ((one + e) * (one + e))
            }
        }
    }

    /// theta's standard deviation for k's: for a log, the lognormal whose median is k and whose
    /// spread matches, sigma_theta^2 = ln(1 + (sigma_k / k)^2) (the delta method sigma_k / k when
    /// that is small); for a logit the delta method, sigma_k (1 / (k - lo) + 1 / (hi - k)).
    ///
    /// Finite for every k inside the domain and finite sigma_k for a log (at most 54 for any
    /// f64): where (sigma_k / k)^2 overflows it is 2 ln(sigma_k / k) + ln(1 + (k / sigma_k)^2).
    /// A logit's overflows only for a sigma_k beyond f64::MAX times k's distance to a bound;
    /// [`Ekf::new`](crate::Ekf::new) refuses such a prior.
    pub fn std_to_internal(self, k: f64, sigma_k: f64) -> f64 {
        match self {
            Transform::Identity => sigma_k,
            Transform::Log => {
                let r = sigma_k / k;
                if r < 1e-8 {
                    // ln(1 + r^2) = r^2 (1 - r^2 / 2 + ...): r itself to rounding, also where r^2
                    // is below the normal range.
                    r
                } else if (r * r).is_finite() {
                    crate::math::sqrt(crate::math::ln_1p(r * r))
                } else {
                    // r > 1.3e154: ln(1 + r^2) = 2 ln r + ln(1 + 1 / r^2), the second term
                    // (below 1e-308) far under the first's rounding (it is at least 709); ln r
                    // taken apart so that r itself may overflow.
                    crate::math::sqrt(2.0 * (crate::math::ln(sigma_k) - crate::math::ln(k)))
                }
            }
            // Each term alone: (hi - lo) / ((k - lo)(hi - k)) would lose a product below f64's range.
            Transform::Logit { lo, hi } => sigma_k / (k - lo) + sigma_k / (hi - k),
        }
    }

    /// k's standard deviation for theta's: the inverse of [`std_to_internal`](Self::std_to_internal).
    /// For a log, e^theta sqrt(e^(sigma_theta^2) - 1) computed as
    /// e^(theta + sigma_theta^2 / 2) sqrt(1 - e^(-sigma_theta^2)): one exponential, which
    /// overflows only where the result does.
    pub fn std_to_external(self, theta: f64, sigma_theta: f64) -> f64 {
        match self {
            Transform::Log => {
                let s2 = sigma_theta * sigma_theta;
                crate::math::exp(theta + 0.5 * s2) * crate::math::sqrt(-crate::math::exp_m1(-s2))
            }
            _ => self.slope(theta) * sigma_theta,
        }
    }

    /// Why `k` is outside the domain, if it is.
    pub fn outside(self, k: f64) -> Option<&'static str> {
        match self {
            // NaN is outside every domain.
            Transform::Log if k.is_nan() || k <= 0.0 => Some("a #[positive] parameter must be positive"),
            Transform::Logit { lo, hi } if k.is_nan() || k <= lo || k >= hi => {
                Some("a #[bounded(lo, hi)] parameter must lie strictly inside its bounds")
            }
            _ => None,
        }
    }
}

/// atan2(y, x) with its derivative (x dy - y dx) / (x^2 + y^2) right wherever (x, y) != (0, 0).
/// num-dual's goes through atan(y / x), which is NaN on the whole line x = 0 (a landmark dead
/// ahead along y); here the derivative goes through whichever of y / x and x / y is bounded,
/// and the value is `f64::atan2`'s exactly.
pub fn atan2<D: ModelScalar>(y: D, x: D) -> D {
    let value = crate::math::atan2(y.re(), x.re());
    let smooth = if crate::math::abs(x.re()) >= crate::math::abs(y.re()) { (y / x).atan() } else { -(x / y).atan() };
    // Shift the value, keep the derivatives: smooth - re(smooth) has a zero real part.
    smooth - D::from(smooth.re()) + D::from(value)
}

/// tanh(x) with its derivative right for every finite x. num-dual's is sinh(x) / cosh(x), NaN
/// beyond |x| = 710 where both overflow (a smoothed Coulomb friction tanh(omega / 0.01) at 7 rad/s);
/// here it is sign(x) (1 - e) / (1 + e) with e = exp(-2 |x|) <= 1, and the value is `f64::tanh`'s
/// exactly.
pub fn tanh<D: ModelScalar>(x: D) -> D {
    let value = crate::math::tanh(x.re());
    let negative = x.re() < 0.0;
    // |x| with its derivative; tanh is odd.
    let e = (if negative { -x } else { x } * D::from(-2.0)).exp();
    let magnitude = (D::from(1.0) - e) / (D::from(1.0) + e);
    let smooth = if negative { -magnitude } else { magnitude };
    smooth - D::from(smooth.re()) + D::from(value)
}

#[cfg(test)]
#[cfg(feature = "std")]
mod tests {
    use super::*;
    use num_dual::Dual64;

    /// tanh and its derivative 1 - tanh^2 wherever f64 has them, far beyond num-dual's 710.
    #[test]
    fn tanh_is_right_for_every_finite_argument() {
        for x in [-1e6, -800.0, -20.0, -0.7, -1e-9, 0.0, 1e-9, 0.3, 5.0, 711.0, 1e300] {
            let t = tanh(Dual64::from_re(x).derivative());
            assert_eq!(t.re, x.tanh(), "value at {x}");
            // 1 - tanh^2 = 4 e / (1 + e)^2 with e = exp(-2 |x|), free of the cancellation.
            let e = (-2.0 * x.abs()).exp();
            let expected = 4.0 * e / ((1.0 + e) * (1.0 + e));
            assert!((t.eps - expected).abs() <= 1e-15 * expected.max(1e-300) + 1e-300, "slope at {x}: {}", t.eps);
        }
        // num-dual's own is NaN out there: the reason for this one.
        assert!(num_dual::DualNum::tanh(&Dual64::from_re(800.0).derivative()).re.is_nan());
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * b.abs()
    }

    /// A small mean with a wide sigma: ln(1 + (sigma / k)^2) is finite, 2 ln(sigma / k) to f64
    /// (the decimal exponents give it exactly, 600 ln 10 for 1 against 1e-300), where (sigma /
    /// k)^2 overflows and the plain formula gave infinity; and it comes back to sigma.
    #[test]
    fn log_sigma_is_finite_for_a_small_mean_and_a_wide_prior() {
        let ln10 = core::f64::consts::LN_10;
        let log = Transform::Log;
        for (k, sigma, variance) in
            [(1e-300, 1.0, 600.0 * ln10), (1e-200, 1e10, 420.0 * ln10), (1e-10, 1e150, 320.0 * ln10)]
        {
            let s = log.std_to_internal(k, sigma);
            assert!(close(s * s, variance, 1e-14), "k {k}, sigma {sigma}: {} vs {variance}", s * s);
            let back = log.std_to_external(log.to_internal(k), s);
            assert!(close(back, sigma, 1e-11), "k {k}: sigma back {back}");
        }
        // The smallest positive f64, 2^-1074: sigma / k overflows itself; 2 ln(2^1074).
        let s = log.std_to_internal(f64::from_bits(1), 1.0);
        assert!(close(s * s, 2.0 * 1074.0 * core::f64::consts::LN_2, 1e-14), "{s}");
        // Either side of the switch, r^2 just finite and just beyond: both 2 ln r to rounding.
        for r in [1.3e154, 1.35e154] {
            let s = log.std_to_internal(1.0, r);
            assert!(close(s * s, 2.0 * r.ln(), 1e-15), "r {r}: {}", s * s);
        }
        // An ordinary prior: ln(1 + 100) for sigma ten times k; and a tiny r is r itself, where
        // r^2 is below the normal range (the plain formula gave 0 there).
        assert!(close(log.std_to_internal(0.01, 0.1).powi(2), 101f64.ln(), 1e-15));
        assert_eq!(log.std_to_internal(1.0, 1e-200), 1e-200);
        assert!(close(log.std_to_internal(1.0, 1e-9), 1e-9, 1e-16));
        assert_eq!(log.std_to_internal(0.5, 0.0), 0.0);
        // The way back of an ordinary one: k sqrt(e^(s^2) - 1).
        let s = 0.3;
        assert!(close(log.std_to_external(0.2, s), 0.2f64.exp() * (s * s).exp_m1().sqrt(), 1e-14));
    }

    /// The logit's delta method sigma (1 / (k - lo) + 1 / (hi - k)) where the product
    /// (k - lo)(hi - k) is below f64's range, and its slope and k where exp(-theta) overflows
    /// (k recomputed from theta lost k - lo there: a slope of 0, a k of lo itself).
    #[test]
    fn logit_sigma_slope_and_value_near_a_bound() {
        let narrow = Transform::Logit { lo: 0.0, hi: 1e-100 };
        // k = 1e-250: (k - lo)(hi - k) = 1e-350 underflowed, and sigma / 0 was infinite.
        let s = narrow.std_to_internal(1e-250, 1e-260);
        assert!(close(s, 1e-10 + 1e-160, 1e-15), "{s}");
        let unit = Transform::Logit { lo: 0.0, hi: 1.0 };
        assert!(close(unit.std_to_internal(0.25, 0.1), 0.1 / (0.25 * 0.75), 1e-15));
        // Slope: (hi - lo) e / (1 + e)^2, e = exp(-|theta|), against the logistic's derivative.
        let g = Transform::Logit { lo: 5.0, hi: 15.0 };
        assert_eq!(g.slope(0.0), 2.5);
        assert!(close(g.slope(1.5f64.ln()), 6.0 * 4.0 / 10.0, 1e-15));
        for theta in [-40.0, 40.0] {
            let e = (-40f64).exp();
            assert!(close(g.slope(theta), 10.0 * e / ((1.0 + e) * (1.0 + e)), 1e-15), "{theta}: {}", g.slope(theta));
        }
        // The value below theta = -709.8, where 1 / (1 + exp(-theta)) is 1 / inf: e^theta / (1 + e^theta).
        assert_eq!(unit.to_external(-720.0f64), (-720f64).exp());
        assert!(unit.to_external(-720.0f64) > 0.0);
        // Dual numbers through both branches give the slope.
        for theta in [-720.0, -40.0, -1.0, 0.0, 2.0, 40.0] {
            let k = g.to_external(Dual64::from_re(theta).derivative());
            assert!(close(k.eps, g.slope(theta), 1e-15), "{theta}: {} vs {}", k.eps, g.slope(theta));
            assert_eq!(k.re, g.to_external(theta));
        }
        // A ratio (k - lo) / (hi - k) beyond f64: the logarithms taken apart, 300 ln 10 + 53 ln 2.
        let wide = Transform::Logit { lo: -1e300, hi: 1.0 };
        let theta = wide.to_internal(1.0 - f64::EPSILON / 2.0);
        let expected = 300.0 * core::f64::consts::LN_10 + 53.0 * core::f64::consts::LN_2;
        assert!(close(theta, expected, 1e-15), "{theta} vs {expected}");
        // A ratio below the normal range rounds to its few bits (3/4 of 2^-1074 to 2^-1074): the
        // logarithms apart too, ln(3 2^-1074) - ln 4.
        let theta = Transform::Logit { lo: 0.0, hi: 4.0 }.to_internal(f64::from_bits(3));
        let expected = -1074.0 * core::f64::consts::LN_2 + 0.75f64.ln();
        assert!(close(theta, expected, 1e-15), "{theta} vs {expected}");
        assert_eq!(unit.to_internal(0.5), 0.0);
        assert!(close(unit.to_internal(0.75), 3f64.ln(), 1e-15));
        assert!(close(unit.to_internal(0.25), -(3f64.ln()), 1e-15));
        // Bounds away from zero: ln((7 - 5) / (15 - 7)) = -ln 4, sigma 0.2 (1 / 2 + 1 / 8).
        assert!(close(g.to_internal(7.0), -(4f64.ln()), 1e-15));
        assert!(close(g.std_to_internal(7.0, 0.2), 0.125, 1e-15));
        // Beyond theta = 709.8, where exp(theta) overflows: the slope from exp(-theta), tiny and
        // the same on both sides (the logistic's derivative is even in theta).
        let far = g.slope(720.0);
        assert!(far > 0.0 && far == g.slope(-720.0), "{far}");
    }

    /// theta is NaN outside a domain, its bounds included (they are outside), and inside it the
    /// logarithm; `outside` says why for the same values.
    #[test]
    fn outside_its_domain_a_parameter_has_no_internal_value() {
        let unit = Transform::Logit { lo: 0.0, hi: 1.0 };
        for (transform, k) in
            [(Transform::Log, 0.0), (Transform::Log, -1.0), (unit, 0.0), (unit, 1.0), (unit, -0.5), (unit, 2.0)]
        {
            assert!(transform.to_internal(k).is_nan(), "{transform:?} at {k}: {}", transform.to_internal(k));
            assert!(transform.outside(k).is_some(), "{transform:?} at {k}");
        }
        assert!(Transform::Log.outside(f64::NAN).is_some() && unit.outside(f64::NAN).is_some());
        assert_eq!(Transform::Log.to_internal(f64::MIN_POSITIVE), f64::MIN_POSITIVE.ln());
        assert_eq!(
            (Transform::Log.outside(1e-300), unit.outside(1e-300), Transform::Identity.outside(-1.0)),
            (None, None, None)
        );
        assert_eq!(Transform::Identity.to_internal(-3.0), -3.0);
    }

    /// atan2's value is f64's, bit for bit, and its gradient (-y, x) / (x^2 + y^2) in both
    /// branches (|x| >= |y| through y / x, else through x / y) and on the axes, x = 0 included.
    #[test]
    fn atan2_has_f64_s_value_and_the_exact_gradient_everywhere_but_the_origin() {
        for (y, x) in
            [(1.0, 2.0), (2.0, 1.0), (0.5, -1.0), (-1.0, 0.5), (-3.0, -3.0), (0.0, 1.0), (1.0, 0.0), (-2.0, 0.0)]
        {
            let dy = atan2(Dual64::from_re(y).derivative(), Dual64::from_re(x));
            let dx = atan2(Dual64::from_re(y), Dual64::from_re(x).derivative());
            assert_eq!(dy.re, y.atan2(x), "value at ({y}, {x})");
            let r2 = x * x + y * y;
            assert!(
                (dy.eps - x / r2).abs() < 1e-15 && (dx.eps + y / r2).abs() < 1e-15,
                "({y}, {x}): {} {}",
                dy.eps,
                dx.eps
            );
        }
    }

    /// A logit parameter's sigma back from theta's: the slope times it (the delta method).
    #[test]
    fn a_logit_sigma_comes_back_through_the_slope() {
        let g = Transform::Logit { lo: 5.0, hi: 15.0 };
        assert!(close(g.std_to_external(0.0, 0.1), 0.25, 1e-15));
        let theta = g.to_internal(7.0);
        assert!(close(g.std_to_external(theta, g.std_to_internal(7.0, 0.2)), 0.2, 1e-14));
        assert_eq!(Transform::Identity.std_to_external(3.0, 0.5), 0.5);
    }

    /// An observation marker prints the observation it stands for.
    #[test]
    fn an_observation_marker_prints_its_observation() {
        assert_eq!(format!("{:?}", Observed::<u8, 1, 0>::new()), "Observed<u8>");
    }
}
