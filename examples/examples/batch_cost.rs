//! What the batch fit costs against the filter it runs: the lecture's loop driven for 480 s
//! (1e5 predicts at 200 Hz and the lidar's sightings at 5 Hz), the bias b and the offset Lx fitted.
//! Each figure is the median of `--repeats` timings, taken in turn within one run: one plain filter
//! pass over the log (f64, ungated), one likelihood (the batch's own pass in f64), one likelihood
//! with its exact gradient (dual numbers: what each L-BFGS evaluation takes), and a whole fit
//! divided by its L-BFGS iterations.
//!
//! `cargo run --release -p examples --example batch_cost [-- --repeats 5]`

use clap::Parser;
use estimator_core::KalmanFilter;
use estimator_core::offline::batch::{Batch, Event};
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
    let log = data.batch_log();
    let filter = data.batch_filter(&Tuning::lecture(), UnicycleParams { b: 0.0, d: 0.3 })?;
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
    // A fit that stopped early would time a different amount of work: say so.
    if !fit.convergence.converged {
        println!(
            "WARNING: the fit did not converge (gradient norm {:.3e}), so its time per iteration is not a converged fit's",
            fit.convergence.gradient_norm
        );
    }
    Ok(())
}
