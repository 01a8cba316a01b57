//! A user's own model on a user's own log: the Victoria Park car (ACFR), dead reckoning from its
//! wheel speed and steering angle, corrected by GPS. The speed sensor's scale k and the steering
//! offset delta0 are unknown; the replay merges the 40 Hz inputs with the 5 Hz GPS (and its gaps
//! of up to 58 s), gates GPS jumps, and writes the estimates and the parameters' plot.

estimator_core::model! {
    /// A kinematic bicycle, rear axle at (x, y), wheelbase l; speed v is measured as v / k.
    pub model Car {
        states { x, y, #[angle] phi }
        inputs { v, steer }
        params { k = 1.0, delta0 = 0.0, l = 2.83 }
        process(dt) {
            x = x + dt * k * v * phi.cos();
            y = y + dt * k * v * phi.sin();
            phi = phi + dt * k * v * (steer - delta0).tan() / l;
        }
        /// A GPS fix of the car's position [m].
        observation Gps() { east = x; north = y; }
        filter CarEkf estimates { k, delta0 }
    }
}

/// Replays the committed Victoria Park slice through `CarEkf`, writing the outputs to `out`.
pub fn run(out: &str) -> Result<estimator_replay::Report, Box<dyn std::error::Error>> {
    use estimator_core::{InputNoise, ProcessNoise};
    let data = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/victoria_park");
    let ekf = CarEkf::new(CarEkfInit {
        // At rest where the first fix is, heading from the first 8 s of GPS track.
        mean: CarEkfAugmented { x: -67.73, y: -41.66, phi: 0.64, k: 1.0, delta0: 0.0 },
        std: CarEkfAugmented { x: 3.0, y: 3.0, phi: 0.3, k: 0.1, delta0: 0.05 },
        process_noise: ProcessNoise::Density(CarEkfAugmented { x: 0.2, y: 0.2, phi: 0.02, ..Default::default() }),
        input_noise: InputNoise::Density(CarInput { v: 0.05, steer: 0.01 }),
        params: CarParams::default(),
        measurement_noise: CarNoise { gps: Gps { east: 3.0, north: 3.0 } },
    })?;
    let report = estimator_replay::Replay::new(ekf)
        .inputs(format!("{data}/inputs.csv.gz"))?
        .observation(Gps::observed(), format!("{data}/gps.csv.gz"))?
        .gate(0.999)
        .snapshots(0.5)
        .run_to(out)?;
    Ok(report)
}

#[allow(dead_code)] // the test includes this file for `run`
fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("{}", run("out/victoria_park")?);
    Ok(())
}
