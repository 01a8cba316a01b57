//! The Monte Carlo harness: many independent simulated runs in parallel (rayon), with a progress bar
//! (indicatif) on a terminal. Each run gets its own seed, so the ensemble is reproducible.

use indicatif::{ParallelProgressIterator, ProgressBar, ProgressStyle};
use rayon::prelude::*;

/// Runs `run(seed)` for `runs` seeds `base_seed, base_seed + 1, ...` in parallel and returns the
/// results in seed order. Shows a progress bar labelled `label` when `progress` is true.
pub fn monte_carlo<R: Send>(
    runs: usize,
    base_seed: u64,
    label: &str,
    progress: bool,
    run: impl Fn(u64) -> R + Sync + Send,
) -> Vec<R> {
    let bar = if progress { ProgressBar::new(runs as u64) } else { ProgressBar::hidden() };
    if let Ok(style) = ProgressStyle::with_template("{msg:>28} [{bar:40}] {pos}/{len} runs ({elapsed})") {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(label.to_string());
    let out = (0..runs as u64).into_par_iter().progress_with(bar.clone()).map(|i| run(base_seed + i)).collect();
    bar.finish();
    out
}

#[cfg(test)]
mod tests {
    /// Every seed from the base on, once, the results in seed order whatever the threads did.
    #[test]
    fn each_run_gets_its_own_seed_in_order() {
        assert_eq!(super::monte_carlo(5, 10, "seeds", false, |seed| seed * seed), vec![100, 121, 144, 169, 196]);
        assert!(super::monte_carlo(0, 10, "none", false, |seed| seed).is_empty());
    }
}
