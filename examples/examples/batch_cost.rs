//! What the batch fit costs against the filter it runs: the lecture's loop driven for 480 s
//! (1e5 predicts at 200 Hz and the lidar's sightings at 5 Hz), the bias b and the offset Lx fitted.
//! Each figure is the median of `--repeats` timings, taken in turn within one run: one plain filter
//! pass over the log (f64, ungated), one likelihood (the batch's own pass in f64), one likelihood
//! with its exact gradient (dual numbers: what each L-BFGS evaluation takes), and a whole fit
//! divided by its L-BFGS iterations.
//!
//! `cargo run --release -p examples --example batch_cost [-- --repeats 5]`

use clap::Parser;
use estimator_core::noise::density_from_sample_std;
use estimator_core::offline::batch::{Batch, Event};
use estimator_core::{InputNoise, KalmanFilter, ProcessNoise};
use examples::lecture::{Scenario, Tuning};
use models::unicycle::*;
use std::time::Instant;

#[derive(Parser)]
struct Args {
    /// Timings of each kind, interleaved; the medians are printed.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// The simulation's seed.
    #[arg(long, default_value_t = 1000)]
    seed: u64,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let data = Scenario { driving: 480.0, ..Scenario::lecture(args.seed) }.simulate();
    let s = &data.scenario;
    let mut log = Vec::with_capacity(data.sim.steps() + data.measurements.len());
    let mut next = 0;
    for k in 0..=data.sim.steps() {
        while next < data.measurements.len() && data.measurements[next].step == k {
            let m = &data.measurements[next];
            log.push(Event::Update { z: m.z, data: m.data });
            next += 1;
        }
        if k < data.sim.steps() {
            log.push(Event::Predict { input: data.sim.inputs[k], dt: data.sim.dt });
        }
    }
    let tuning = Tuning::lecture();
    let (x0, (sx, sy, sphi)) = (data.sim.truth[0], tuning.pose_std);
    let filter = PoseEkf::new(PoseEkfInit {
        mean: PoseEkfAugmented { x: x0.x, y: x0.y, phi: x0.phi },
        std: PoseEkfAugmented { x: sx, y: sy, phi: sphi },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::Density(UnicycleInput {
            v: density_from_sample_std(s.input_std.v, s.dt),
            omega: density_from_sample_std(s.input_std.omega, s.dt),
        }),
        params: UnicycleParams { b: 0.0, d: 0.3 },
        measurement_noise: UnicycleNoise { range_bearing: s.lidar_std },
    })?;
    let batch = Batch::new(&filter, &log, &["b", "d"]);
    let theta = batch.start()?;
    let predicts = log.iter().filter(|e| matches!(e, Event::Predict { .. })).count();
    println!("{predicts} predicts, {} sightings, {} repeats", log.len() - predicts, args.repeats);

    let pass = || -> Result<f64, Box<dyn std::error::Error>> {
        let mut f = filter.clone();
        let t = Instant::now();
        for event in &log {
            match event {
                Event::Predict { input, dt } => f.predict(input, *dt)?,
                Event::Update { z, data } => {
                    f.update(z, data)?;
                }
            }
        }
        let seconds = t.elapsed().as_secs_f64();
        std::hint::black_box(f.mean());
        Ok(seconds)
    };
    let (mut plain, mut value, mut gradient) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..args.repeats {
        plain.push(pass()?);
        let t = Instant::now();
        std::hint::black_box(batch.negative_log_likelihood(&theta)?);
        value.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        std::hint::black_box(batch.value_and_gradient(&theta)?);
        gradient.push(t.elapsed().as_secs_f64());
    }
    let t = Instant::now();
    let fit = batch.solve(100)?;
    let fit_seconds = t.elapsed().as_secs_f64();
    let (plain, value, gradient) = (median(plain), median(value), median(gradient));
    println!("plain filter pass        {:8.1} ms", 1e3 * plain);
    println!("likelihood (f64)         {:8.1} ms  {:5.2}x the pass", 1e3 * value, value / plain);
    println!("likelihood and gradient  {:8.1} ms  {:5.2}x the pass", 1e3 * gradient, gradient / plain);
    let per_iteration = fit_seconds / fit.iterations.max(1) as f64;
    println!(
        "fit: {} L-BFGS iterations, {} evaluations, {:.2} s: {:.1} ms an iteration, {:.1}x the pass",
        fit.iterations,
        fit.evaluations,
        fit_seconds,
        1e3 * per_iteration,
        per_iteration / plain
    );
    println!(
        "b = {:.5} +- {:.5}, Lx = {:.4} +- {:.4}",
        fit.estimates[0].value, fit.estimates[0].sigma, fit.estimates[1].value, fit.estimates[1].sigma
    );
    Ok(())
}
