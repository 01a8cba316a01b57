//! The pendulum's friction changes mid-run: with q > 0 the estimate follows, with q = 0 it lags.

use examples::cases::pendulum_friction::{FrictionChange, run};

fn main() -> Result<(), estimator_core::EstimatorError> {
    for (label, k_drift) in [("q > 0 (drift 0.2 1/s per s)", 0.2), ("q = 0 (friction constant)", 0.0)] {
        let c = FrictionChange { k_drift, ..Default::default() };
        let track = run(&c)?;
        let before = track.times.iter().position(|&t| t >= c.switch_at - 0.1).unwrap_or(0);
        let (e, s, t) = track.last();
        println!("{label}:");
        println!(
            "  k before the change: {:.4} +- {:.4} 1/s (truth {})",
            track.estimates[before], track.sigmas[before], c.k_before
        );
        println!(
            "  k at the end:        {e:.4} +- {s:.4} 1/s (truth {t}); RMS error over the last 20 s {:.4}",
            track.rmse_after(c.duration - 20.0)
        );
    }
    Ok(())
}
