//! Monte Carlo checks of the lecture's cases: N independent noise draws of a scenario, every case run
//! on each, and per case the averaged NEES and NIS against their 95 % chi-square intervals, the
//! spread of the final parameter errors, the convergence time and the run-time observability test.

use crate::lecture::{Case, Run, Scenario, Tuning, run_case};
use estimator_core::EstimatorError;
use estimator_core::consistency::{ConsistencyReport, chi2_interval};
use estimator_core::montecarlo::monte_carlo;

/// The ensemble statistics of one parameter of one case.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamSummary {
    /// The parameter's name.
    pub name: &'static str,
    /// Mean and standard deviation over runs of the final error (estimate - truth).
    pub error_mean: f64,
    /// The final error's standard deviation over runs.
    pub error_std: f64,
    /// Mean over runs of the filter's own final sigma: close to `error_std` when consistent.
    pub sigma_mean: f64,
    /// Median convergence time over the runs that converged, and how many did.
    pub convergence_median: Option<f64>,
    /// How many runs converged.
    pub converged: usize,
    /// Runs in which the variance shrank enough for the parameter to count as observable, out of
    /// the runs where the test applies (a prior sigma of zero has nothing to shrink).
    pub observable: usize,
    /// The runs where the observability test applies.
    pub tested: usize,
}

impl ParamSummary {
    /// The harness's verdict: the variance failed to shrink in most of the runs where it was tested.
    pub fn not_observable(&self) -> bool {
        self.tested > 0 && 2 * self.observable <= self.tested
    }
}

/// The ensemble statistics of one case.
#[derive(Debug, Clone)]
pub struct CaseSummary {
    /// The lecture's case.
    pub case: Case,
    /// The runs.
    pub runs: usize,
    /// Dimension of the filter's augmented state.
    pub dim: usize,
    /// Ensemble-averaged NEES at each snapshot against chi2(N dim) / N.
    pub nees: ConsistencyReport,
    /// NIS averaged over every measurement of every run (gated ones included), and its 95 % interval.
    pub nis_mean: f64,
    /// The NIS mean's 95 % interval.
    pub nis_interval: (f64, f64),
    /// Estimated parameters only.
    pub params: Vec<ParamSummary>,
    /// Lidar updates rejected by the gate, over all runs.
    pub gated: usize,
    /// Mean position RMSE over runs \[m\].
    pub position_rmse: f64,
}

impl CaseSummary {
    /// Whether every parameter the case estimates was observable in most runs.
    pub fn all_observable(&self) -> bool {
        self.params.iter().all(|p| !p.not_observable())
    }
}

fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (mean, var.sqrt())
}

/// Summarises the runs of one case.
pub fn summarise(case: Case, runs: &[Run]) -> CaseSummary {
    let dim = runs.first().map_or(0, |r| r.names.len());
    let nees_series: Vec<Vec<f64>> = runs.iter().map(|r| r.nees.clone()).collect();
    let nis: Vec<f64> = runs.iter().flat_map(|r| r.nis.iter().map(|n| n.1)).collect();
    let nis_mean = nis.iter().sum::<f64>() / nis.len().max(1) as f64;
    let nis_interval = chi2_interval(2.0 * nis.len() as f64, nis.len().max(1) as f64, 0.95);
    let mut params = Vec::new();
    for name in ["b", "d"] {
        let results: Vec<_> = runs.iter().filter_map(|r| r.param(name)).filter(|p| p.estimated).collect();
        if results.is_empty() {
            continue;
        }
        let errors: Vec<f64> = results.iter().map(|p| p.estimate - p.truth).collect();
        let (error_mean, error_std) = mean_std(&errors);
        let sigma_mean = results.iter().map(|p| p.sigma).sum::<f64>() / results.len() as f64;
        let mut times: Vec<f64> = results.iter().filter_map(|p| p.converged_at).collect();
        times.sort_by(f64::total_cmp);
        params.push(ParamSummary {
            name,
            error_mean,
            error_std,
            sigma_mean,
            convergence_median: (!times.is_empty()).then(|| times[times.len() / 2]),
            converged: times.len(),
            observable: results.iter().filter(|p| p.observable() == Some(true)).count(),
            tested: results.iter().filter(|p| p.observable().is_some()).count(),
        });
    }
    CaseSummary {
        case,
        runs: runs.len(),
        dim,
        nees: ConsistencyReport::from_runs(&nees_series, dim),
        nis_mean,
        nis_interval,
        params,
        gated: runs.iter().map(Run::gated).sum(),
        position_rmse: runs.iter().map(|r| r.position_rmse).sum::<f64>() / runs.len().max(1) as f64,
    }
}

/// Runs `cases` on `runs` noise draws of `scenario(seed)`, in parallel, and summarises each case.
pub fn ensemble(
    scenario: impl Fn(u64) -> Scenario + Sync + Send,
    tuning: &Tuning,
    cases: &[Case],
    runs: usize,
    base_seed: u64,
    label: &str,
    progress: bool,
) -> Result<Vec<CaseSummary>, EstimatorError> {
    let per_run = monte_carlo(runs, base_seed, label, progress, |seed| {
        let data = scenario(seed).simulate();
        cases.iter().map(|&c| run_case(c, &data, tuning)).collect::<Result<Vec<Run>, _>>()
    });
    // Regrouped by case, each run moved, not copied.
    let mut by_case: Vec<Vec<Run>> = cases.iter().map(|_| Vec::with_capacity(runs)).collect();
    for run in per_run {
        for (case, r) in by_case.iter_mut().zip(run?) {
            case.push(r);
        }
    }
    Ok(cases.iter().zip(&by_case).map(|(&case, runs)| summarise(case, runs)).collect())
}

/// The Monte Carlo table: one row per case, one line per estimated parameter.
pub fn report(summaries: &[CaseSummary], units: &dyn Fn(&str) -> (f64, &'static str)) -> String {
    let mut out = format!(
        "{:<26} {:>4} {:>9} {:>17} {:>8} {:>9} {:>17} {:>7} {:>9}\n",
        "case", "dim", "ANEES", "95% interval", "inside", "ANIS", "95% interval", "gated", "pos RMSE"
    );
    for s in summaries {
        let (nis, nis_interval) = if s.nis_interval.0.is_finite() {
            (format!("{:.2}", s.nis_mean), format!("[{:.2}, {:.2}]", s.nis_interval.0, s.nis_interval.1))
        } else {
            ("-".to_string(), "no updates".to_string())
        };
        out.push_str(&format!(
            "{:<26} {:>4} {:>9.2} {:>17} {:>7.0}% {:>9} {:>17} {:>7} {:>7.3} m\n",
            s.case.label(),
            s.dim,
            s.nees.mean,
            format!("[{:.2}, {:.2}]", s.nees.interval.0, s.nees.interval.1),
            100.0 * s.nees.inside,
            nis,
            nis_interval,
            s.gated,
            s.position_rmse,
        ));
        for p in &s.params {
            let (scale, unit) = units(p.name);
            if p.not_observable() {
                out.push_str(&format!(
                    "    {}: NOT OBSERVABLE (sigma stayed at {:.3} {unit}, above half its prior, in {} of {} runs)\n",
                    p.name,
                    p.sigma_mean * scale,
                    p.tested - p.observable,
                    p.tested
                ));
                continue;
            }
            let conv = match p.convergence_median {
                Some(t) => format!("median {t:.1} s ({} of {} runs)", p.converged, s.runs),
                None => "never".to_string(),
            };
            out.push_str(&format!(
                "    {}: final error {:+.4} +- {:.4} {unit} (mean +- std over runs), mean sigma {:.4} {unit}, converged {conv}\n",
                p.name,
                p.error_mean * scale,
                p.error_std * scale,
                p.sigma_mean * scale,
            ));
        }
    }
    out
}

/// Units of the unicycle's parameters for reports: b in deg/s, d in m.
pub fn unicycle_units(name: &str) -> (f64, &'static str) {
    match name {
        "b" => (180.0 / std::f64::consts::PI, "deg/s"),
        _ => (1.0, "m"),
    }
}
