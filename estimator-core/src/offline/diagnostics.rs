//! Does the model fit the data? Tests on the whitened innovations e = L^-1 (z - h(x)) that a
//! consistent filter makes independent standard normals: their autocorrelation (whiteness, with
//! the Ljung-Box test) and their NIS averaged over a sliding window. A wrong model (friction of
//! the wrong form, a missing bias) shows as correlated innovations long before its sigma looks
//! wrong: the filter's sigma only says how sure it is, given the model.

use super::record::InnovationRecord;
use crate::consistency::chi2_interval;
use statrs::distribution::{ChiSquared, ContinuousCDF};

/// The autocorrelation of one observation's whitened innovations.
#[derive(Debug, Clone, PartialEq)]
pub struct Whiteness {
    /// The observation's name.
    pub observation: &'static str,
    /// Innovations used (fused ones, in time order).
    pub samples: usize,
    /// The autocorrelation at lags 1, 2, ..., averaged over the outputs.
    pub autocorrelation: Vec<f64>,
    /// The 95 % bound of each lag's value for white innovations, 1.96 / sqrt(samples * outputs).
    pub bound: f64,
    /// The Ljung-Box statistic over the lags, chi-square with as many degrees of freedom as lags
    /// per output when the innovations are white.
    pub ljung_box: f64,
    /// Its p-value: below 0.01, whiteness is rejected.
    pub p_value: f64,
}

impl Whiteness {
    /// The share of lags outside the bound (about 5 % for white innovations).
    pub fn outside(&self) -> f64 {
        let n = self.autocorrelation.iter().filter(|r| r.abs() > self.bound).count();
        n as f64 / self.autocorrelation.len().max(1) as f64
    }

    /// Whether the innovations are white at the 1 % level.
    pub fn white(&self) -> bool {
        self.p_value >= 0.01
    }
}

/// The whiteness of `observation`'s fused innovations over lags 1 to `lags`. `None` when there
/// are fewer than `lags + 10` of them.
pub fn whiteness(innovations: &[InnovationRecord], observation: &str, lags: usize) -> Option<Whiteness> {
    let series: Vec<&InnovationRecord> =
        innovations.iter().filter(|i| i.fused && i.observation == observation).collect();
    let n = series.len();
    let outputs = series.first()?.normalised.len();
    if n < lags + 10 || lags == 0 || outputs == 0 {
        return None;
    }
    let mut autocorrelation = vec![0.0; lags];
    let mut ljung_box = 0.0;
    for c in 0..outputs {
        let e: Vec<f64> = series.iter().map(|i| i.normalised[c]).collect();
        let mean = e.iter().sum::<f64>() / n as f64;
        let var: f64 = e.iter().map(|v| (v - mean).powi(2)).sum();
        for (l, slot) in autocorrelation.iter_mut().enumerate() {
            let lag = l + 1;
            let r = if var > 0.0 {
                (0..n - lag).map(|t| (e[t] - mean) * (e[t + lag] - mean)).sum::<f64>() / var
            } else {
                0.0
            };
            *slot += r / outputs as f64;
            ljung_box += n as f64 * (n as f64 + 2.0) * r * r / (n - lag) as f64;
        }
    }
    let dof = (lags * outputs) as f64;
    let p_value = ChiSquared::new(dof).map_or(f64::NAN, |c| 1.0 - c.cdf(ljung_box));
    Some(Whiteness {
        observation: series[0].observation,
        samples: n,
        autocorrelation,
        bound: 1.96 / ((n * outputs) as f64).sqrt(),
        ljung_box,
        p_value,
    })
}

/// The NIS of one observation averaged over a sliding window of measurements.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowedNis {
    /// The window's last time \[s\], one per window.
    pub times: Vec<f64>,
    /// The mean NIS of the window.
    pub means: Vec<f64>,
    /// The 95 % interval of a window's mean NIS for a consistent filter.
    pub interval: (f64, f64),
}

impl WindowedNis {
    /// The share of windows whose mean lies outside the interval.
    pub fn outside(&self) -> f64 {
        let (lo, hi) = self.interval;
        let n = self.means.iter().filter(|&&m| m < lo || m > hi).count();
        n as f64 / self.means.len().max(1) as f64
    }
}

/// The mean NIS of `observation`'s fused innovations over every window of `window` consecutive
/// measurements.
pub fn windowed_nis(innovations: &[InnovationRecord], observation: &str, window: usize) -> WindowedNis {
    let series: Vec<&InnovationRecord> =
        innovations.iter().filter(|i| i.fused && i.observation == observation).collect();
    let dof = series.first().map_or(1, |i| i.normalised.len()) as f64;
    let window = window.max(1);
    let mut times = Vec::new();
    let mut means = Vec::new();
    let mut sum = 0.0;
    for (k, record) in series.iter().enumerate() {
        sum += record.nis;
        if k >= window {
            sum -= series[k - window].nis;
        }
        if k + 1 >= window {
            times.push(record.time);
            means.push(sum / window as f64);
        }
    }
    let interval = chi2_interval(dof * window as f64, window as f64, 0.95);
    WindowedNis { times, means, interval }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An innovation record of `observation`, fused or not, with its NIS the sum of squares.
    fn record(time: f64, observation: &'static str, normalised: Vec<f64>, fused: bool) -> InnovationRecord {
        let nis = normalised.iter().map(|e| e * e).sum();
        InnovationRecord { time, observation, normalised, nis, fused }
    }

    /// Whiteness on two outputs whose autocorrelations are known in closed form (they do not
    /// depend on the amplitudes): output 1 alternates 3 +- 2 (r_l = (-1)^l (n - l) / n), output 2
    /// runs 0.5, 0.5, -0.5, -0.5, ... (r1 = 1 / n, r2 = -(n - 2) / n, r3 = -1 / n), n = 16, three
    /// lags; gated records and another observation's between them are left out. Ljung-Box's
    /// chi-square of 6 dof has the survival exp(-x / 2) (1 + x / 2 + x^2 / 8).
    #[test]
    fn whiteness_is_the_ljung_box_test_of_the_whitened_innovations() {
        let n = 16;
        let mut innovations = Vec::new();
        for t in 0..n {
            let alternating = if t % 2 == 0 { 2.0 } else { -2.0 };
            let paired = if t % 4 < 2 { 0.5 } else { -0.5 };
            innovations.push(record(t as f64, "Gps", vec![3.0 + alternating, paired], true));
            innovations.push(record(t as f64, "Gps", vec![40.0, -40.0], false));
            innovations.push(record(t as f64, "Compass", vec![7.0], true));
        }
        let white = whiteness(&innovations, "Gps", 3).expect("16 fused records for 3 lags");
        let nf = n as f64;
        let first = [-(nf - 1.0) / nf, (nf - 2.0) / nf, -(nf - 3.0) / nf];
        let second = [1.0 / nf, -(nf - 2.0) / nf, -1.0 / nf];
        assert_eq!(white.samples, n);
        assert_eq!(white.observation, "Gps");
        for l in 0..3 {
            let want = (first[l] + second[l]) / 2.0;
            assert!((white.autocorrelation[l] - want).abs() < 1e-15, "lag {}: {:?}", l + 1, white.autocorrelation);
        }
        let q: f64 =
            (0..3).map(|l| nf * (nf + 2.0) * (first[l].powi(2) + second[l].powi(2)) / (nf - 1.0 - l as f64)).sum();
        assert!((white.ljung_box - q).abs() < 1e-12 * q, "Q = {} against {q}", white.ljung_box);
        let p = (-q / 2.0).exp() * (1.0 + q / 2.0 + q * q / 8.0);
        // p is about 1e-11 here, so 1 - cdf carries the cdf's absolute rounding: relative 1e-3
        // (5 dof instead of 6 would give 3.8 times less).
        assert!((white.p_value - p).abs() < 1e-3 * p, "p = {} against {p}", white.p_value);
        assert!(!white.white(), "p = {p}");
        assert_eq!(white.bound, 1.96 / (2.0 * nf).sqrt());
        // Lags 1 and 3 (|-7 / 16| = 0.4375) are outside the bound 0.347, lag 2 (0) inside.
        assert_eq!(white.outside(), 2.0 / 3.0);

        // Too few records for the lags, no lags, or no such observation: no test.
        assert!(whiteness(&innovations, "Gps", 7).is_none(), "16 records for 7 lags");
        assert!(whiteness(&innovations, "Gps", 6).is_some());
        assert!(whiteness(&innovations, "Gps", 0).is_none());
        assert!(whiteness(&innovations, "Lidar", 2).is_none());
        // A constant output has no autocorrelation (not a division by zero), and nothing outside.
        let flat = whiteness(&innovations, "Compass", 2).expect("16 records");
        assert_eq!(flat.autocorrelation, vec![0.0, 0.0]);
        assert_eq!((flat.ljung_box, flat.p_value, flat.outside()), (0.0, 1.0, 0.0));
        assert!(flat.white());
        // A lag exactly at the bound is inside it.
        let at_bound = Whiteness { autocorrelation: vec![0.5, -0.5, 0.6], bound: 0.5, ..flat };
        assert_eq!(at_bound.outside(), 1.0 / 3.0);
    }

    /// The windowed NIS by hand: fused NIS 1, 2, ..., 6 in windows of 3 (a gated record between
    /// them left out), means 2, 3, 4, 5 at the windows' last times; two outputs, so a window's sum is
    /// chi-square with 6 dof, whose cdf is 1 - exp(-x / 2) (1 + x / 2 + x^2 / 8).
    #[test]
    fn the_windowed_nis_is_each_window_s_mean_against_its_chi_square_interval() {
        let mut innovations = Vec::new();
        for k in 1..=6 {
            let e = (k as f64 / 2.0).sqrt();
            innovations.push(record(10.0 + k as f64, "Gps", vec![e, e], true));
            innovations.push(record(10.5 + k as f64, "Gps", vec![9.0, 9.0], false));
        }
        let nis = windowed_nis(&innovations, "Gps", 3);
        assert_eq!(nis.times, vec![13.0, 14.0, 15.0, 16.0]);
        for (got, want) in nis.means.iter().zip([2.0, 3.0, 4.0, 5.0]) {
            assert!((got - want).abs() < 1e-14, "{:?}", nis.means);
        }
        let cdf = |x: f64| 1.0 - (-x / 2.0).exp() * (1.0 + x / 2.0 + x * x / 8.0);
        let (lo, hi) = nis.interval;
        assert!((cdf(3.0 * lo) - 0.025).abs() < 1e-9 && (cdf(3.0 * hi) - 0.975).abs() < 1e-9, "{lo}, {hi}");
        // The interval is (0.41, 4.82): the last window's mean, 5, is outside.
        assert_eq!(nis.outside(), 0.25);
        // A mean exactly at either end of the interval is inside it.
        let (lo, hi) = nis.interval;
        let ends = WindowedNis { means: vec![lo, hi, 0.5 * (lo + hi)], ..nis.clone() };
        assert_eq!(ends.outside(), 0.0);
        // A window of 0 is a window of 1: every fused NIS, against one NIS's interval (chi-square
        // with 2 dof, cdf 1 - exp(-x / 2)).
        let single = windowed_nis(&innovations, "Gps", 0);
        assert_eq!(single.means.len(), 6);
        assert!((single.means[5] - 6.0).abs() < 1e-14);
        assert!((1.0 - (-single.interval.1 / 2.0).exp() - 0.975).abs() < 1e-9, "{:?}", single.interval);
    }
}
