//! The lecture's bias filter on a microcontroller: `estimator-core` without its `std` feature
//! (no allocator, math from libm), the model declared here as a user's firmware would. Built by CI
//! for `thumbv7em-none-eabihf`, a Cortex-M4F:
//!
//! ```text
//! cargo build -p estimator-embedded --release --target thumbv7em-none-eabihf
//! ```
//!
//! `bias_ekf_step` is one predict and one range-bearing update, the code whose size docs/performance.md
//! reports.
#![no_std]

use estimator_core::KalmanFilter;
use estimator_core::{InputNoise, ProcessNoise};

estimator_core::model! {
    /// The lecture's unicycle; the gyro reads omega + b.
    pub model Unicycle {
        states { x, y, #[angle] phi }
        inputs { v, omega }
        params { b = 0.0 }
        process(dt) {
            x = x + dt * v * phi.cos();
            y = y + dt * v * phi.sin();
            phi = phi + dt * (omega - b);
        }
        observation RangeBearing(xa, ya) {
            range = ((xa - x).powi(2) + (ya - y).powi(2)).sqrt();
            #[angle] bearing = (ya - y).atan2(xa - x) - phi;
        }
        filter BiasEkf estimates { b }
    }
}

/// A filter at the origin, as firmware would start one; `None` if the values were invalid.
pub fn start() -> Option<BiasEkf> {
    BiasEkf::new(BiasEkfInit {
        mean: BiasEkfAugmented::default(),
        std: BiasEkfAugmented { x: 0.1, y: 0.1, phi: 0.05, b: 0.02 },
        process_noise: ProcessNoise::Density(BiasEkfAugmented { b: 1e-4, ..Default::default() }),
        input_noise: InputNoise::Density(UnicycleInput { v: 0.05, omega: 0.02 }),
        params: UnicycleParams::default(),
        measurement_noise: UnicycleNoise { range_bearing: RangeBearing { range: 0.1, bearing: 0.01 } },
    })
    .ok()
}

/// One predict over `dt` and one update with a landmark seen at (range, bearing); false if either
/// was rejected (the filter is then as it was before that call).
#[unsafe(no_mangle)]
pub extern "C" fn bias_ekf_step(
    ekf: &mut BiasEkf,
    v: f64,
    omega: f64,
    dt: f64,
    range: f64,
    bearing: f64,
    xa: f64,
    ya: f64,
) -> bool {
    ekf.predict(&UnicycleInput { v, omega }, dt).is_ok()
        && ekf.update(&RangeBearing { range, bearing }, &RangeBearingData { xa, ya }).is_ok()
}
