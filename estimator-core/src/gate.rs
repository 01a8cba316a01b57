//! The gate: which measurements an update rejects, by how far the innovation lies from the
//! prediction. One vocabulary for every gate of the workspace: [`KalmanFilter::update_gated`](crate::KalmanFilter::update_gated),
//! the recorder, the simulator's replay, the replay's `gate` and the command line's
//! `--gate-probability` all speak of the probability that a consistent measurement passes; a NIS
//! threshold is the explicit other form. A bare number is never taken, so 0.999 cannot be read as
//! a NIS threshold (which rejects almost everything).

use crate::EstimatorError;

/// The degrees of freedom whose thresholds [`Gate::probability`] computes once; a larger
/// observation computes its own at each update.
#[cfg(feature = "std")]
const TABLE: usize = 6;

/// Which measurements an update rejects: those whose NIS exceeds a threshold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gate {
    form: Form,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Form {
    /// The chi-square quantile of `probability`, with the quantiles of 1 to TABLE degrees of
    /// freedom computed once (a quantile costs more than an update).
    #[cfg(feature = "std")]
    Probability {
        probability: f64,
        thresholds: [f64; TABLE],
    },
    Nis(f64),
}

impl Gate {
    /// Passes a measurement whose NIS lies within the `probability` quantile of the chi-square
    /// distribution with as many degrees of freedom as the observation has outputs: a consistent
    /// filter rejects a share 1 - `probability` of its good measurements (0.999: one in a
    /// thousand). `probability` must lie strictly between 0 and 1; the update that uses a gate
    /// outside refuses, changing nothing.
    ///
    /// ```
    /// use estimator_core::Gate;
    /// let gate = Gate::probability(0.99);
    /// assert!((gate.threshold(2).unwrap() - 9.2103404).abs() < 1e-6);
    /// assert!(Gate::probability(1.5).threshold(2).is_err());
    /// ```
    #[cfg(feature = "std")]
    pub fn probability(probability: f64) -> Self {
        let thresholds = core::array::from_fn(|i| quantile(i + 1, probability));
        Gate { form: Form::Probability { probability, thresholds } }
    }

    /// Passes a measurement whose NIS is at most `threshold` (for example 9.21, the 99 %
    /// quantile for two outputs). `threshold` must be positive (infinity passes everything).
    pub fn nis(threshold: f64) -> Self {
        Gate { form: Form::Nis(threshold) }
    }

    /// The NIS threshold for an observation of `outputs` components, or
    /// [`EstimatorError::InvalidGate`] if the probability is not strictly between 0 and 1 or the
    /// threshold is not positive.
    #[cfg_attr(not(feature = "std"), allow(unused_variables))]
    pub fn threshold(&self, outputs: usize) -> Result<f64, EstimatorError> {
        match self.form {
            Form::Nis(t) if t > 0.0 => Ok(t),
            Form::Nis(value) => Err(EstimatorError::InvalidGate { value, reason: "a NIS threshold must be positive" }),
            #[cfg(feature = "std")]
            Form::Probability { probability, thresholds } => {
                if !(probability > 0.0 && probability < 1.0) {
                    return Err(EstimatorError::InvalidGate {
                        value: probability,
                        reason: "a gate probability must lie strictly between 0 and 1",
                    });
                }
                Ok(match outputs.checked_sub(1).and_then(|i| thresholds.get(i)) {
                    Some(&t) => t,
                    None => quantile(outputs, probability),
                })
            }
        }
    }
}

#[cfg(feature = "std")]
fn quantile(dof: usize, probability: f64) -> f64 {
    crate::consistency::chi2_quantile(dof as f64, probability)
}

#[cfg(test)]
#[cfg(feature = "std")]
mod tests {
    use super::*;

    #[test]
    fn a_probability_gate_is_the_chi_square_quantile_of_each_output_count() {
        // The table (1 to 6 outputs) and the quantiles computed on demand (7, 9) are the same
        // function's values, for the count asked for and not its neighbour.
        let gate = Gate::probability(0.95);
        for outputs in 1..=9 {
            let expected = crate::consistency::chi2_quantile(outputs as f64, 0.95);
            assert_eq!(gate.threshold(outputs), Ok(expected), "{outputs} outputs");
        }
        assert!((gate.threshold(1).unwrap() - 3.841_458_8).abs() < 1e-6);
        assert_eq!(Gate::nis(9.21).threshold(4), Ok(9.21));
        assert_eq!(Gate::nis(f64::INFINITY).threshold(2), Ok(f64::INFINITY));
    }
}
