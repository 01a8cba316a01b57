//! Monte Carlo checks of the lecture's cases and of its warnings: N runs (default 100) in parallel.

use clap::Parser;
use examples::lecture::{Case, Scenario, Tuning};
use examples::montecarlo::{ensemble, report, unicycle_units};

#[derive(Parser)]
#[command(about = "Monte Carlo consistency and observability checks of the lecture's cases")]
struct Args {
    /// Number of simulated runs per experiment.
    #[arg(long, default_value_t = 100)]
    runs: usize,
    /// Seed of the first run.
    #[arg(long, default_value_t = 1000)]
    seed: u64,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let started = std::time::Instant::now();
    let steps = Scenario::lecture(0).steps();
    let tuned = Tuning::lecture();
    let print = |title: &str, s: &[examples::montecarlo::CaseSummary]| {
        println!("\n== {title}\n{}", report(s, &unicycle_units));
    };

    let all = ensemble(Scenario::lecture, &tuned, &Case::ALL, args.runs, args.seed, "lecture cases", true)?;
    print("The four cases, correctly tuned (constant bias 0.4 deg/s, Lx = 0.4 m)", &all);

    let overconfident = Tuning { bias_std: 0.0, ..tuned };
    let s = ensemble(Scenario::lecture, &overconfident, &[Case::Bias], args.runs, args.seed, "p44(0) = 0", true)?;
    print("Warning 1: over-confident prior p44(0) = 0 (\"being overconfident is a risky matter\")", &s);

    let drift_tuned = Tuning { bias_drift: examples::lecture::DRIFT_TRACKING, ..tuned };
    let s = ensemble(Scenario::drifting, &drift_tuned, &[Case::Bias], args.runs, args.seed, "drifting, q44 > 0", true)?;
    print("Warning 2a: drifting bias, q44 = (T * 0.175 deg/s per s)^2 > 0", &s);
    let frozen = Tuning { bias_drift: 0.0, ..tuned };
    let s = ensemble(Scenario::drifting, &frozen, &[Case::Bias], args.runs, args.seed, "drifting, q44 = 0", true)?;
    print("Warning 2b: drifting bias, q44 = 0 (\"bias is constant\")", &s);

    let s = ensemble(Scenario::unobservable, &tuned, &[Case::Bias], args.runs, args.seed, "no landmark in view", true)?;
    print("Warning 3: no landmark ever in view: the augmented system is not observable", &s);

    let elapsed = started.elapsed().as_secs_f64();
    let total_steps = (args.runs * steps * (4 + 1 + 1) + args.runs * Scenario::drifting(0).steps() * 2) as f64;
    println!(
        "\n{} simulated filter steps (predict at 200 Hz, updates at 5 Hz) in {elapsed:.1} s: {:.2e} steps/s on {} threads",
        total_steps,
        total_steps / elapsed,
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    Ok(())
}
