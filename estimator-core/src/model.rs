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
    /// space ([`crate::ErrorStateEkf`]).
    const ROTATIONS: &'static [usize] = &[];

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

    /// Checks every observation's noise table entry (finite, not negative), so that a filter is
    /// rejected when it is built rather than at every update. `model!` generates it.
    fn validate_noise(_noise: &Self::Noise) -> Result<(), crate::EstimatorError> {
        Ok(())
    }
}

/// Checks the standard deviations of one observation, naming the output that is wrong.
pub fn check_observation_noise<O, const NX: usize, const NP: usize, const NZ: usize, const ND: usize>(
    std: &O,
) -> Result<(), crate::EstimatorError>
where
    O: Observation<NX, NP, NZ, ND>,
{
    crate::ekf::check_std(&std.to_vector(), &O::NAMES, |name, reason| crate::EstimatorError::InvalidNoise {
        observation: O::NAME,
        name,
        reason,
    })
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
}

/// One step of a process model and its Jacobians, in the model's own coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcessLinearisation<const NX: usize, const NU: usize, const NP: usize> {
    /// f(x, u, p).
    pub value: SVector<f64, NX>,
    /// df/dx.
    pub state: SMatrix<f64, NX, NX>,
    /// df/du.
    pub input: SMatrix<f64, NX, NU>,
    /// df/dp; a linearisation computes only the columns it is asked for.
    pub params: SMatrix<f64, NX, NP>,
}

impl<const NX: usize, const NU: usize, const NP: usize> ProcessLinearisation<NX, NU, NP> {
    /// All zeros; generated code fills in the entries that are not structurally zero.
    pub fn zeros() -> Self {
        Self { value: SVector::zeros(), state: SMatrix::zeros(), input: SMatrix::zeros(), params: SMatrix::zeros() }
    }
}

/// A predicted measurement and its Jacobians, in the model's own coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObservationLinearisation<const NZ: usize, const NX: usize, const NP: usize> {
    /// h(x, p; data).
    pub value: SVector<f64, NZ>,
    /// dh/dx.
    pub state: SMatrix<f64, NZ, NX>,
    /// dh/dp.
    pub params: SMatrix<f64, NZ, NP>,
}

impl<const NZ: usize, const NX: usize, const NP: usize> ObservationLinearisation<NZ, NX, NP> {
    /// All zeros; generated code fills in the entries that are not structurally zero.
    pub fn zeros() -> Self {
        Self { value: SVector::zeros(), state: SMatrix::zeros(), params: SMatrix::zeros() }
    }
}

/// One filter generated from a model: which parameters it appends to the state.
///
/// The augmented state is X = [x; p_e] with `N` = `NX` + the number of estimated parameters.
pub trait Filter<const NX: usize, const NU: usize, const NP: usize, const N: usize> {
    /// The filter's name, for messages.
    const NAME: &'static str;
    /// The model the filter runs.
    type Model: Model<NX, NU, NP>;
    /// The typed augmented vector, with one field per state and estimated parameter.
    type Augmented: NamedVector<N> + Default;
    /// Indices, into the parameter vector, of the parameters appended to the state (in order).
    const ESTIMATED: &'static [usize];
    /// How each augmented component is held internally, in augmented order (`#[positive]` and
    /// `#[bounded(lo, hi)]` parameters); components beyond the slice are held as they are.
    const TRANSFORMS: &'static [Transform] = &[];
}

/// One filter generated from a model with rotation states: the mean X = [x; p_e] has `M`
/// components (each quaternion four), the covariance `N` (each rotation three, about the body axes).
pub trait ErrorStateFilter<const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize> {
    /// The filter's name, for messages.
    const NAME: &'static str;
    /// The model the filter runs.
    type Model: Model<NX, NU, NP>;
    /// The typed mean, with one field per state component and estimated parameter.
    type Augmented: NamedVector<M> + Default;
    /// The typed tangent vector: standard deviations, noise and errors, one field per degree of
    /// freedom (a rotation `q` has `q_x, q_y, q_z`, in rad about the body axes).
    type Tangent: NamedVector<N> + Default;
    /// Indices, into the parameter vector, of the parameters appended to the state (in order).
    const ESTIMATED: &'static [usize];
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
            Transform::Logit { lo, hi } if lo < k && k < hi => crate::math::ln((k - lo) / (hi - k)),
            _ => f64::NAN,
        }
    }

    /// k from theta, in any scalar (dual numbers carry the derivative through).
    pub fn to_external<D: ModelScalar>(self, theta: D) -> D {
        match self {
            Transform::Identity => theta,
            Transform::Log => theta.exp(),
            Transform::Logit { lo, hi } => D::from(lo) + D::from(hi - lo) / (D::from(1.0) + (-theta).exp()),
        }
    }

    /// dk / dtheta at theta: what turns a derivative by k into one by theta, and theta's sigma
    /// into k's (the delta method).
    pub fn slope(self, theta: f64) -> f64 {
        match self {
            Transform::Identity => 1.0,
            Transform::Log => crate::math::exp(theta),
            Transform::Logit { lo, hi } => {
                let k = self.to_external(theta);
                (k - lo) * (hi - k) / (hi - lo)
            }
        }
    }

    /// theta's standard deviation for k's: for a log, the lognormal whose median is k and whose
    /// spread matches, sigma_theta^2 = ln(1 + (sigma_k / k)^2) (the delta method sigma_k / k when
    /// that is small); otherwise the delta method.
    pub fn std_to_internal(self, k: f64, sigma_k: f64) -> f64 {
        match self {
            Transform::Log => crate::math::sqrt(crate::math::ln_1p((sigma_k / k) * (sigma_k / k))),
            _ => sigma_k / self.slope(self.to_internal(k)),
        }
    }

    /// k's standard deviation for theta's: the inverse of [`std_to_internal`](Self::std_to_internal).
    pub fn std_to_external(self, theta: f64, sigma_theta: f64) -> f64 {
        match self {
            Transform::Log => {
                crate::math::exp(theta) * crate::math::sqrt(crate::math::exp_m1(sigma_theta * sigma_theta))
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
    let sign = if x.re() < 0.0 { -1.0 } else { 1.0 };
    let e = (x * D::from(-2.0 * sign)).exp();
    let smooth = (D::from(1.0) - e) / (D::from(1.0) + e) * D::from(sign);
    smooth - D::from(smooth.re()) + D::from(value)
}

#[cfg(all(test, feature = "std"))]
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
}
