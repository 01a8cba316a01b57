//! The lecture's case 3 offline: the gyro bias b and the lidar offset Lx by batch maximum
//! likelihood over each whole simulated run, against the EKF's final estimate and the truth, and
//! the coverage of the batch sigmas over many seeds (the share of runs whose truth lies within
//! +-2 sigma; 95.4 % if the sigmas are right).
//!
//! `cargo run --release -p examples --example batch_lecture [-- --runs 50]`

use clap::Parser;
use estimator_core::montecarlo::monte_carlo;
use estimator_core::offline::batch::Batch;
use examples::lecture::{Case, Scenario, Tuning, run_case};
use models::unicycle::*;

#[derive(Parser)]
struct Args {
    /// Number of simulated runs.
    #[arg(long, default_value_t = 50)]
    runs: usize,
    /// Seed of the first run.
    #[arg(long, default_value_t = 1000)]
    seed: u64,
}

struct Outcome {
    batch: [(f64, f64); 2],
    ekf: [(f64, f64); 2],
    truth: [f64; 2],
    iterations: u64,
    seconds: f64,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let tuning = Tuning::lecture();
    let started = std::time::Instant::now();
    let outcomes = monte_carlo(args.runs, args.seed, "batch b, Lx", true, |seed| {
        let data = Scenario::lecture(seed).simulate();
        let log = data.batch_log();
        // The online filter first; the batch starts from its estimate, as one would.
        let run = run_case(Case::BiasOffset, &data, &tuning).map_err(|e| format!("seed {seed}: {e}"))?;
        let params = UnicycleParams { b: run.params[0].estimate, d: run.params[1].estimate };
        let filter = data.batch_filter(&tuning, params).map_err(|e| format!("seed {seed}: {e}"))?;
        let batch = Batch::new(&filter, &log, &["b", "d"]);
        // The sightings the batch's filter gates out at that start stay out of the fit.
        let gate = estimator_core::consistency::chi2_quantile(2.0, tuning.gate);
        let outliers = batch.outliers(gate).map_err(|e| format!("seed {seed}: {e}"))?;
        let batch = batch.skip(&outliers);
        let t = std::time::Instant::now();
        let fit = batch.solve(100).map_err(|e| format!("seed {seed}: {e}"))?;
        let seconds = t.elapsed().as_secs_f64();
        let ekf = [(run.params[0].estimate, run.params[0].sigma), (run.params[1].estimate, run.params[1].sigma)];
        let truth = data.sim.params[data.sim.steps()];
        Ok(Outcome {
            batch: [(fit.estimates[0].value, fit.estimates[0].sigma), (fit.estimates[1].value, fit.estimates[1].sigma)],
            ekf,
            truth: [truth.b, truth.d],
            iterations: fit.iterations,
            seconds,
        })
    })
    .into_iter()
    .collect::<Result<Vec<Outcome>, String>>()?;
    let n = outcomes.len() as f64;
    println!("\n{} runs of the lecture scenario (case 3), batch over each whole run (28 000 steps):", outcomes.len());
    println!(
        "{:<8} {:>26} {:>26} {:>16} {:>16}",
        "", "batch mean |error| / sigma", "EKF mean |error| / sigma", "batch coverage", "EKF coverage"
    );
    for (i, (name, scale, unit)) in [("b", 1f64.to_degrees(), "deg/s"), ("Lx", 1.0, "m")].into_iter().enumerate() {
        let stats = |pick: &dyn Fn(&Outcome) -> (f64, f64)| {
            let err: f64 = outcomes.iter().map(|o| (pick(o).0 - o.truth[i]).abs()).sum::<f64>() / n;
            let sigma: f64 = outcomes.iter().map(|o| pick(o).1).sum::<f64>() / n;
            let inside = outcomes.iter().filter(|o| (pick(o).0 - o.truth[i]).abs() <= 2.0 * pick(o).1).count();
            (err * scale, sigma * scale, inside)
        };
        let (be, bs, bi) = stats(&|o| o.batch[i]);
        let (ee, es, ei) = stats(&|o| o.ekf[i]);
        println!(
            "{:<8} {:>26} {:>26} {:>16} {:>16}",
            format!("{name} [{unit}]"),
            format!("{be:.4} / {bs:.4}"),
            format!("{ee:.4} / {es:.4}"),
            format!("{bi} of {}", outcomes.len()),
            format!("{ei} of {}", outcomes.len())
        );
    }
    let iterations = outcomes.iter().map(|o| o.iterations).sum::<u64>() as f64 / n;
    let seconds = outcomes.iter().map(|o| o.seconds).sum::<f64>() / n;
    println!(
        "batch: {iterations:.1} L-BFGS iterations and {seconds:.2} s per run on average; {:.1} s in all on 2 threads",
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
