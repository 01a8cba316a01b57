//! Consistency checks: does the filter's covariance tell the truth? Chi-square bounds for NEES and
//! NIS, averaged over Monte Carlo runs, and the run-time observability test on P.

use statrs::distribution::{ChiSquared, ContinuousCDF};

/// The two-sided `confidence` interval of a chi-square variable with `dof` degrees of freedom,
/// divided by `runs`: the bounds of an average of `runs` independent NEES or NIS values of dimension
/// `dof / runs`. For one run, pass `dof` = the dimension and `runs` = 1.
///
/// ```
/// use estimator_core::consistency::chi2_interval;
/// let (lo, hi) = chi2_interval(2.0, 1.0, 0.95);
/// assert!((lo - 0.0506356).abs() < 1e-6 && (hi - 7.3777589).abs() < 1e-6);
/// assert!(chi2_interval(2.0, 1.0, 1.5).0.is_nan());
/// ```
pub fn chi2_interval(dof: f64, runs: f64, confidence: f64) -> (f64, f64) {
    let tail = 0.5 * (1.0 - confidence);
    if !(0.0..=1.0).contains(&confidence) {
        return (f64::NAN, f64::NAN);
    }
    match ChiSquared::new(dof) {
        Ok(chi2) => (chi2.inverse_cdf(tail) / runs, chi2.inverse_cdf(1.0 - tail) / runs),
        Err(_) => (f64::NAN, f64::NAN),
    }
}

/// The gate threshold: the `probability` quantile of a chi-square with `dof` degrees of freedom.
///
/// ```
/// use estimator_core::consistency::chi2_quantile;
/// assert!((chi2_quantile(2.0, 0.99) - 9.2103404).abs() < 1e-6);
/// assert!(chi2_quantile(2.0, 1.5).is_nan() && chi2_quantile(2.0, f64::NAN).is_nan());
/// ```
pub fn chi2_quantile(dof: f64, probability: f64) -> f64 {
    // statrs panics outside [0, 1] (NaN included); a caller's bad probability is a NaN here.
    if !(0.0..=1.0).contains(&probability) {
        return f64::NAN;
    }
    ChiSquared::new(dof).map(|c| c.inverse_cdf(probability)).unwrap_or(f64::NAN)
}

/// How the averaged NEES or NIS of an ensemble compares with its chi-square interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConsistencyReport {
    /// The mean over time of the ensemble average.
    pub mean: f64,
    /// The 95 % interval of the ensemble average at one time.
    pub interval: (f64, f64),
    /// The fraction of times at which the ensemble average lies inside the interval.
    pub inside: f64,
}

impl ConsistencyReport {
    /// Builds the report from `series[run][time]` of NEES (or NIS) values of dimension `dim`.
    /// Times where some run has no value (NaN) are skipped.
    pub fn from_runs(series: &[Vec<f64>], dim: usize) -> Self {
        let runs = series.len();
        let len = series.iter().map(Vec::len).min().unwrap_or(0);
        let interval = chi2_interval((dim * runs) as f64, runs as f64, 0.95);
        let averages: Vec<f64> = (0..len)
            .map(|t| series.iter().map(|s| s[t]).sum::<f64>() / runs as f64)
            .filter(|a| a.is_finite())
            .collect();
        let n = averages.len().max(1) as f64;
        let mean = averages.iter().sum::<f64>() / n;
        let inside = averages.iter().filter(|&&a| a >= interval.0 && a <= interval.1).count() as f64 / n;
        ConsistencyReport { mean, interval, inside }
    }

    /// Whether the time-averaged value lies inside the interval.
    pub fn is_consistent(&self) -> bool {
        self.mean >= self.interval.0 && self.mean <= self.interval.1
    }
}

/// The run-time observability test of the lecture: a parameter is taken as observable when the
/// measurements shrank its standard deviation to at most `ratio` of its prior (0.5 is the default
/// of the reports here).
pub fn is_observable(prior_std: f64, final_std: f64, ratio: f64) -> bool {
    final_std <= ratio * prior_std
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn averaged_interval_narrows_around_the_dimension() {
        let (lo1, hi1) = chi2_interval(4.0, 1.0, 0.95);
        let (lo, hi) = chi2_interval(400.0, 100.0, 0.95);
        assert!(lo1 < lo && lo < 4.0 && 4.0 < hi && hi < hi1);
        // Closed form for 2 dof: the quantile of an exponential, -2 ln(1 - p).
        assert!((chi2_quantile(2.0, 0.95) + 2.0 * (0.05f64).ln()).abs() < 1e-9);
    }

    /// One run of dimension 2 (95 % interval 0.0506 to 7.38): two of four times inside, a NaN
    /// time skipped, and the mean over the finite times.
    #[test]
    fn report_counts_the_times_inside() {
        let series = vec![vec![1.0, 100.0, f64::NAN, 7.0, 0.01]];
        let report = ConsistencyReport::from_runs(&series, 2);
        assert_eq!(report.inside, 0.5);
        assert!((report.mean - 108.01 / 4.0).abs() < 1e-12, "{}", report.mean);
        assert_eq!(report.interval, chi2_interval(2.0, 1.0, 0.95));
        assert!(!report.is_consistent());
        // Averaged over two runs, the interval is that of a chi-square with 4 dof, halved.
        let two = ConsistencyReport::from_runs(&[vec![2.0, 2.0], vec![1.0, 3.0]], 2);
        assert_eq!((two.mean, two.inside), (2.0, 1.0));
        assert_eq!(two.interval, chi2_interval(4.0, 2.0, 0.95));
        assert!(two.is_consistent());
    }

    /// The run-time rule: a sigma at most `ratio` of its prior, inclusive.
    #[test]
    fn observable_when_the_sigma_shrank_enough() {
        assert!(is_observable(1.0, 0.5, 0.5));
        assert!(!is_observable(1.0, 0.51, 0.5));
        assert!(is_observable(2.0, 0.2, 0.1));
    }

    #[test]
    fn report_flags_an_overconfident_ensemble() {
        let good: Vec<Vec<f64>> =
            (0..50).map(|r| (0..20).map(|t| 1.5 + 0.5 * ((r + t) % 3) as f64).collect()).collect();
        let report = ConsistencyReport::from_runs(&good, 2);
        assert!(report.is_consistent(), "{report:?}");
        let bad: Vec<Vec<f64>> = good.iter().map(|s| s.iter().map(|v| v * 10.0).collect()).collect();
        assert!(!ConsistencyReport::from_runs(&bad, 2).is_consistent());
    }
}
