//! No speed sensor: the speed is augmented as a random walk and estimated from the gyro and landmarks.

fn main() -> Result<(), estimator_core::EstimatorError> {
    let track = examples::cases::unknown_speed::run(1, 1.0)?;
    let (e, s, t) = track.last();
    println!("speed at the end: {e:.3} +- {s:.3} m/s (truth {t:.3})");
    println!("RMS speed error after 10 s: {:.3} m/s (the true speed swings by +-0.3 m/s)", track.rmse_after(10.0));
    Ok(())
}
