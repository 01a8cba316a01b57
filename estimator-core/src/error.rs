//! The typed errors of the runtime. Every error leaves the filter exactly as it was before the call,
//! so a caller can log it and carry on with the next sample.

/// Why a `predict` or `update` call was rejected.
// The variant docs say what each field holds; documenting `name` and `value` again adds nothing.
#[allow(missing_docs)]
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimatorError {
    /// An input signal is NaN or infinite.
    #[error("input `{name}` is not finite ({value})")]
    NonFiniteInput { name: &'static str, value: f64 },
    /// The time step is NaN or infinite.
    #[error("time step dt = {dt} is not finite")]
    NonFiniteTimeStep { dt: f64 },
    /// The time step is negative: the events were not merged in time order.
    #[error("time step dt = {dt} is negative; events must be processed in time order")]
    NegativeTimeStep { dt: f64 },
    /// A measured output is NaN or infinite.
    #[error("output `{name}` of observation `{observation}` is not finite ({value})")]
    NonFiniteMeasurement { observation: &'static str, name: &'static str, value: f64 },
    /// An angle output so large that wrapping it would be meaningless (a wrong unit, a corrupt row).
    #[error("angle `{name}` of observation `{observation}` is {value:e} rad, beyond +-1e6 rad: not an angle")]
    ImplausibleAngle { observation: &'static str, name: &'static str, value: f64 },
    /// A `#[positive]` output (a range) measured zero or negative: a landmark at the sensor, or a
    /// sensor's "no return" code. Its other outputs (a bearing) mean nothing then.
    #[error(
        "output `{name}` of observation `{observation}` is {value:e}, but it is `#[positive]`: the measurement is refused"
    )]
    NotPositiveMeasurement { observation: &'static str, name: &'static str, value: f64 },
    /// A per-measurement datum (for example a landmark coordinate) is NaN or infinite.
    #[error("data `{name}` of observation `{observation}` is not finite ({value})")]
    NonFiniteData { observation: &'static str, name: &'static str, value: f64 },
    /// The innovation covariance S = H P H' + R is not positive definite (singular or not finite).
    #[error("innovation covariance S of observation `{observation}` is singular or not positive definite")]
    SingularInnovation { observation: &'static str },
    /// The model produced a NaN or infinite state, Jacobian or covariance (for example a landmark at
    /// the sensor's position, where the bearing is undefined, or a time step far too large).
    #[error("{step} produced a non-finite value in `{name}`")]
    NonFiniteResult { step: &'static str, name: &'static str },
    /// Rounding left P indefinite in a filter whose scalar has no repair for it: the dual numbers
    /// of a batch fit, which counts such a theta as one where the filter diverged.
    #[error("{step} left the covariance indefinite, and a filter in dual numbers has no repair for it")]
    IndefiniteCovariance { step: &'static str },
    /// A measurement noise standard deviation is negative or not finite.
    #[error("noise of output `{name}` of observation `{observation}` is invalid: {reason}")]
    InvalidNoise { observation: &'static str, name: &'static str, reason: &'static str },
    /// An update kind that cannot run ([`Ekf::with_kind`](crate::Ekf::with_kind)).
    #[error("invalid update: {reason}")]
    InvalidKind { reason: &'static str },
    /// A name given to [`Ekf::with_considered`](crate::Ekf::with_considered) that is not one of the
    /// filter's tangent components.
    #[error("filter `{filter}` has no component `{name}` to consider")]
    UnknownComponent { filter: &'static str, name: &'static str },
    /// A name given to [`Ekf::with_considered_world`](crate::Ekf::with_considered_world) that is
    /// a tangent component of the filter but not a rotation's.
    #[error(
        "`{name}` of filter `{filter}` is not a rotation's axis: a world axis is held by a rotation's tangent name (q_x, q_y, q_z)"
    )]
    NotARotationAxis { filter: &'static str, name: &'static str },
    /// The gate given to an update is invalid: a probability not strictly between 0 and 1, or a
    /// NIS threshold that is not positive.
    #[error("gate {value} is invalid: {reason}")]
    InvalidGate { value: f64, reason: &'static str },
    /// The measurement failed the chi-square gate.
    #[error("observation `{observation}` rejected by the gate: NIS {nis:.3} > threshold {threshold:.3}")]
    Gated { observation: &'static str, nis: f64, threshold: f64 },
    /// A covariance given to `set_covariance` has an eigenvalue below zero by more than the rounding
    /// of its eigendecomposition, `tolerance` = N eps times the largest eigenvalue's magnitude.
    #[error(
        "covariance given to `{filter}` is not positive semi-definite: smallest eigenvalue {smallest:e}, below the \
         rounding of its eigendecomposition (-{tolerance:e}, N eps times the largest magnitude)"
    )]
    NotPositiveSemiDefinite { filter: &'static str, smallest: f64, tolerance: f64 },
    /// An initial value is invalid (a negative or non-finite standard deviation, a non-finite mean).
    #[error("initial `{field}` of `{name}` is invalid: {reason}")]
    InvalidInit { field: &'static str, name: &'static str, reason: &'static str },
}
