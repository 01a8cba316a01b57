//! The noise-units table of docs/noise.md, measured with the filter itself: the sigma of the gyro bias b
//! and of the heading phi after 10 minutes without any measurement, at 200 Hz and at 20 Hz, under
//! the density forms and under the lecture's per-step forms with the same numbers.

use estimator_core::KalmanFilter;
use estimator_core::noise::{density_from_per_step_rate, density_from_sample_std};
use estimator_core::{EstimatorError, InputNoise, ProcessNoise};
use models::unicycle::*;

/// The lecture's tuning on its 200 Hz step: q44 = (T * 1 deg/s / 600 s)^2, gyro 1 deg/s per sample.
const LECTURE_STEP: f64 = 0.005;

fn sigmas(rate_hz: f64, densities: bool) -> Result<(f64, f64), EstimatorError> {
    let (rate, gyro) = (1f64.to_radians() / 600.0, 1f64.to_radians());
    let (process_noise, input_noise) = if densities {
        // The same numbers, converted once on the lecture's step: they mean the same at any rate.
        let walk = BiasEkfAugmented { b: density_from_per_step_rate(rate, LECTURE_STEP), ..Default::default() };
        let input = UnicycleInput { v: 0.0, omega: density_from_sample_std(gyro, LECTURE_STEP) };
        (ProcessNoise::Density(walk), InputNoise::Density(input))
    } else {
        let walk = BiasEkfAugmented { b: rate, ..Default::default() };
        (ProcessNoise::PerStepRate(walk), InputNoise::PerSample(UnicycleInput { v: 0.0, omega: gyro }))
    };
    let mut ekf = BiasEkf::new(BiasEkfInit {
        mean: BiasEkfAugmented::default(),
        std: BiasEkfAugmented { x: 0.01, y: 0.01, phi: 1e-6, b: 1e-9 },
        process_noise,
        input_noise,
        params: UnicycleParams::default(),
        measurement_noise: UnicycleNoise { range_bearing: RangeBearing { range: 0.05, bearing: 0.01 } },
    })?;
    let steps = (600.0 * rate_hz).round() as usize;
    for _ in 0..steps {
        ekf.predict(&UnicycleInput { v: 0.0, omega: 0.0 }, 1.0 / rate_hz)?;
    }
    Ok((ekf.std().b.to_degrees(), ekf.std().phi.to_degrees()))
}

fn main() -> Result<(), EstimatorError> {
    println!("| convention | sigma b after 10 min, 200 Hz | 20 Hz | sigma phi after 10 min, 200 Hz | 20 Hz |");
    println!("|---|---|---|---|---|");
    for (label, densities) in [("density (default)", true), ("lecture per step", false)] {
        let (b200, phi200) = sigmas(200.0, densities)?;
        let (b20, phi20) = sigmas(20.0, densities)?;
        println!("| {label} | {b200:.5} deg/s | {b20:.5} deg/s | {phi200:.3} deg | {phi20:.3} deg |");
    }
    Ok(())
}
