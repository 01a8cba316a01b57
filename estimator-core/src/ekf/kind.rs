//! The filter kinds: extended, iterated and unscented, and the unscented filter's sigma points;
//! where the Jacobians come from.

/// The filter's kind: how its predict and update carry the mean and covariance through the
/// model. One filter, one model declaration, one `Init`; the kind is chosen at run time
/// ([`Ekf::with_kind`](crate::Ekf::with_kind)), and every tool that takes a [`KalmanFilter`](crate::KalmanFilter) takes
/// every kind.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum FilterKind {
    /// The extended Kalman filter: f and h linearised once, at the estimate.
    #[default]
    Extended,
    /// The iterated EKF: Gauss-Newton on the update's MAP cost
    /// (X (-) X-)' P^-1 (X (-) X-) + (z - h(X))' R^-1 (z - h(X)), h re-linearised at each iterate,
    /// each step halved until the cost falls (so that it cannot diverge, and a step that leaves
    /// h's domain is not taken). It stops after `max_iterations` or at a step that moves no
    /// component by more than `tolerance` of its prior sigma; P is corrected with H at the last
    /// iterate. The gate and the innovation it returns are the first linearisation's. With a P
    /// that is only semi-definite (a component known exactly) the MAP cost is not defined, and the
    /// update is the extended one.
    /// Its predict is the extended one.
    Iterated {
        /// The most Gauss-Newton steps (at least 1).
        max_iterations: u32,
        /// The step, in prior sigmas, below which it stops.
        tolerance: f64,
    },
    /// The unscented (sigma-point) Kalman filter: 2N + 1 points X (+) +-sqrt(N + lambda) L_i
    /// (P = L L') carried through f and h, their spread giving the predicted covariance, S and the
    /// cross-covariance, with the differences taken through the chart (angles wrapped, rotations on
    /// the tangent space, as UKF-M does). The process noise is added as the extended predict adds
    /// it, integrated over the step through J at the mean; P = P - K S K'.
    Unscented(SigmaPoints),
}

impl FilterKind {
    /// The iterated update with 10 iterations at most, stopping at a step of 1e-4 sigma.
    pub const ITERATED: FilterKind = FilterKind::Iterated { max_iterations: 10, tolerance: 1e-4 };
    /// The unscented filter with [`SigmaPoints::default`].
    pub const UNSCENTED: FilterKind = FilterKind::Unscented(SigmaPoints { alpha: 1.0, beta: 2.0, kappa: 0.0 });
}

/// The scaled unscented transform's parameters (Julier, van der Merwe): lambda =
/// alpha^2 (N + kappa) - N; mean weights lambda / (N + lambda) at the centre and 1 / (2 (N +
/// lambda)) at the others, the centre's covariance weight adding 1 - alpha^2 + beta.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SigmaPoints {
    /// The points' spread (0 < alpha <= 1).
    pub alpha: f64,
    /// Prior knowledge of the distribution: 2 is optimal for a Gaussian.
    pub beta: f64,
    /// The secondary scaling (N + kappa > 0).
    pub kappa: f64,
}

impl Default for SigmaPoints {
    /// alpha = 1, beta = 2, kappa = 0: the points at +-sqrt(N) sigma, every weight non-negative
    /// (so the spread is positive semi-definite), and the mean and the variance of a quadratic
    /// of a Gaussian exact.
    fn default() -> Self {
        Self { alpha: 1.0, beta: 2.0, kappa: 0.0 }
    }
}

impl SigmaPoints {
    /// N + lambda, the centre's covariance weight and the other points' weight. The centre's mean
    /// weight, 1 less the others', is never needed: every point is taken as its offset from the
    /// centre's image, and the centre's own offset is zero.
    pub(super) fn weights(&self, n: usize) -> (f64, f64, f64) {
        let c = self.alpha * self.alpha * (n as f64 + self.kappa);
        let lambda = c - n as f64;
        (c, lambda / c + 1.0 - self.alpha * self.alpha + self.beta, 0.5 / c)
    }
}

#[cfg(test)]
mod tests {
    use super::SigmaPoints;

    /// The weights against the scaled transform's formulas, written out for N = 4, alpha = 0.5,
    /// beta = 2, kappa = 1: lambda = 0.25 * 5 - 4 = -2.75, N + lambda = 1.25, the centre's
    /// covariance weight -2.75 / 1.25 + 1 - 0.25 + 2 = 0.55, the others' 1 / 2.5 = 0.4; and the
    /// default's, for which the mean weights (lambda / c at the centre) sum to one.
    #[test]
    fn weights_follow_the_scaled_unscented_transform() {
        let (c, wc0, wi) = SigmaPoints { alpha: 0.5, beta: 2.0, kappa: 1.0 }.weights(4);
        assert!((c - 1.25).abs() < 1e-15 && (wc0 - 0.55).abs() < 1e-15 && (wi - 0.4).abs() < 1e-15);
        let (c, wc0, wi) = SigmaPoints::default().weights(6);
        assert_eq!((c, wc0, wi), (6.0, 2.0, 1.0 / 12.0));
        assert!(((c - 6.0) / c + 12.0 * wi - 1.0).abs() < 1e-15);
    }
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
    Autodiff,
}
