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
