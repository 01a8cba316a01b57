//! The filter kinds side by side, on the cases where one linearisation per step is wrong: the
//! extended, the iterated and the unscented filter, all from the same declarations and the same
//! `Init`s (`FilterKind`, chosen at run time).
//!
//! 1. The lecture's Monte Carlo (case 2, the bias, 100 runs): ANEES against its 95 % interval.
//! 2. The lecture without its stationary start, 60 and 90 deg of initial heading error, ungated,
//!    lidar at 5 Hz and 1 Hz (50 seeds), the heading's prior sigma the lecture's 1 deg or 60 deg:
//!    how many converge.
//! 3. A `#[positive]` friction (true k = 0.3) from k0 = 1e-6 and 1e-3 (sigma 0.1), 30 s of swing
//!    (50 seeds): refused steps, and how often the final k is within 2 sigma.
//! 4. A battery's `#[positive]` capacity with its prior 13 % high (40 seeds): how often the final
//!    capacity is within 2 sigma.
//!
//! `cargo run --release -p examples --example filter_kinds`

use estimator_core::nalgebra::SVector;
use estimator_core::{FilterKind, InputNoise, KalmanFilter, Model, ProcessNoise};
use estimator_replay::Settings;
use examples::lecture::{Case, Scenario, Tuning, converges_through_replay, deg, far_start};
use examples::montecarlo::ensemble;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

estimator_core::model! {
    /// The domains tests' pendulum: viscous friction k, kept positive.
    pub model Swing {
        states { #[angle] theta, omega }
        params { #[positive] k = 0.3 }
        dynamics(rk4) {
            theta = omega;
            omega = -9.81 * theta.sin() - k * omega;
        }
        observation Encoder() { #[angle] angle = theta; }
        filter Friction estimates { k }
    }
}

estimator_core::model! {
    /// A cell's state of charge drawn by a current, its capacity [Ah] kept positive; a curved
    /// open-circuit voltage less an ohmic drop.
    pub model Cell {
        states { s }
        inputs { i }
        params { #[positive] capacity = 2.0 }
        dynamics(euler) {
            s = -i / (3600.0 * capacity);
        }
        observation Terminal(current) { v = 3.0 + 0.2 * s + 0.8 * s * s * s - 0.05 * current; }
        filter Charge estimates { capacity }
    }
}

const KINDS: [(&str, FilterKind); 3] =
    [("extended", FilterKind::Extended), ("iterated", FilterKind::ITERATED), ("unscented", FilterKind::UNSCENTED)];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    lecture_anees()?;
    lecture_heading()?;
    friction()?;
    battery()?;
    Ok(())
}

fn lecture_anees() -> Result<(), Box<dyn std::error::Error>> {
    println!("## 1. The lecture's Monte Carlo, case 2 (100 runs)\n");
    println!(
        "| kind | ANEES (4 dof) | 95 % interval | inside | bias error sd [deg/s] | bias sigma [deg/s] | position RMSE [m] |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (name, kind) in KINDS {
        let tuning = Tuning { kind, ..Tuning::lecture() };
        let s = &ensemble(Scenario::lecture, &tuning, &[Case::Bias], 100, 1000, name, false)?[0];
        let b = s.params.iter().find(|p| p.name == "b").ok_or("no bias")?;
        println!(
            "| {name} | {:.2} | {:.2}-{:.2} | {:.0} % | {:.4} | {:.4} | {:.3} |",
            s.nees.mean,
            s.nees.interval.0,
            s.nees.interval.1,
            100.0 * s.nees.inside,
            b.error_std.to_degrees(),
            b.sigma_mean.to_degrees(),
            s.position_rmse
        );
    }
    Ok(())
}

fn lecture_heading() -> Result<(), Box<dyn std::error::Error>> {
    println!("\n## 2. No stationary start, heading prior off, ungated (50 seeds)\n");
    println!("| lidar | heading error | heading sigma | {} |", KINDS.map(|k| k.0).join(" | "));
    println!("|---|---|---|---|---|---|");
    let dir = std::env::temp_dir().join(format!("filter-kinds-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let ungated = Settings { gate_probability: None, ..Settings::default() };
    // The lecture's 1 degree, which believes the wrong start, and 60 degrees, which owns up to it.
    for sigma in [Tuning::lecture().pose_std.2, deg(60.0)] {
        for period in [0.2, 1.0] {
            for error in [60.0, 90.0] {
                let mut converged = [0; 3];
                for seed in 0..50 {
                    let (data, e) = far_start(seed, period, deg(error));
                    for (c, (_, kind)) in KINDS.iter().enumerate() {
                        converged[c] += usize::from(converges_through_replay(&data, &dir, e, sigma, ungated, *kind)?);
                    }
                }
                let cells: Vec<String> = converged.iter().map(|n| format!("{n} of 50")).collect();
                let sigma = sigma.to_degrees();
                println!("| {:.0} Hz | {error:.0} deg | {sigma:.0} deg | {} |", 1.0 / period, cells.join(" | "));
            }
        }
    }
    std::fs::remove_dir_all(&dir).ok();
    Ok(())
}

fn swing(seed: u64) -> Vec<f64> {
    let mut rng = StdRng::seed_from_u64(seed);
    let p = SVector::<f64, 1>::new(0.3);
    let mut x = SVector::<f64, 2>::new(1.0, 0.0);
    (0..3000)
        .map(|_| {
            x = <Swing as Model<2, 0, 1>>::process(&x, &SVector::zeros(), &p, 0.01);
            let n: f64 = StandardNormal.sample(&mut rng);
            x[0] + 1e-3 * n
        })
        .collect()
}

fn friction() -> Result<(), Box<dyn std::error::Error>> {
    println!("\n## 3. `#[positive]` friction k = 0.3 from a far prior, 30 s (50 seeds)\n");
    println!("| k0 +- 0.1 | kind | runs refused | final k within 2 sigma | median final k |");
    println!("|---|---|---|---|---|");
    for k0 in [1e-6, 1e-3] {
        for (name, kind) in KINDS {
            let (mut refused, mut covered, mut finals) = (0, 0, Vec::new());
            for seed in 0..50 {
                let mut f = Friction::new(FrictionInit {
                    mean: FrictionAugmented { theta: 1.0, omega: 0.0, k: k0 },
                    std: FrictionAugmented { theta: 0.01, omega: 0.05, k: 0.1 },
                    process_noise: ProcessNoise::Density(FrictionAugmented { omega: 1e-3, ..Default::default() }),
                    input_noise: InputNoise::Density(SwingInput {}),
                    params: SwingParams::default(),
                    measurement_noise: SwingNoise { encoder: Encoder { angle: 1e-3 } },
                })?
                .with_kind(kind)?;
                let ran = swing(seed).iter().try_for_each(|z| {
                    f.predict(&SwingInput {}, 0.01)?;
                    f.update(&Encoder { angle: *z }, &EncoderData {}).map(|_| ())
                });
                if let Err(e) = &ran {
                    if std::env::var("DEBUG").is_ok() {
                        eprintln!("{k0} {name} seed {seed}: {e} at k = {:e} +- {:e}", f.estimate().k, f.std().k);
                    }
                    refused += 1;
                    continue;
                }
                let (k, sk) = (f.estimate().k, f.std().k);
                covered += usize::from((k - 0.3).abs() < 2.0 * sk);
                finals.push(k);
            }
            finals.sort_by(f64::total_cmp);
            let median = finals.get(finals.len() / 2).map_or("-".to_string(), |k| format!("{k:.4}"));
            println!("| {k0:e} | {name} | {refused} | {covered} of 50 | {median} |");
        }
    }
    Ok(())
}

fn battery() -> Result<(), Box<dyn std::error::Error>> {
    println!("\n## 4. A battery's `#[positive]` capacity, prior 13 % high, 25 min (40 seeds)\n");
    println!("| kind | capacity within 2 sigma | charge within 2 sigma | median capacity sigma [Ah] |");
    println!("|---|---|---|---|");
    for (name, kind) in KINDS {
        let (mut capacity, mut charge, mut sigmas) = (0, 0, Vec::new());
        for seed in 0..40 {
            let mut rng = StdRng::seed_from_u64(1000 + seed);
            let n: f64 = StandardNormal.sample(&mut rng);
            let mut s = 0.9 + 0.1 * n;
            let mut f = Charge::new(ChargeInit {
                mean: ChargeAugmented { s: 0.9, capacity: 2.26 },
                std: ChargeAugmented { s: 0.1, capacity: 0.3 },
                process_noise: ProcessNoise::Density(ChargeAugmented { s: 1e-5, capacity: 0.0 }),
                input_noise: InputNoise::Density(CellInput { i: 0.0 }),
                params: CellParams::default(),
                measurement_noise: CellNoise { terminal: Terminal { v: 0.01 } },
            })?
            .with_kind(kind)?;
            for k in 0..1500 {
                let i = if (k / 120) % 2 == 0 { 2.0 } else { 0.5 };
                if k % 10 == 0 {
                    let n: f64 = StandardNormal.sample(&mut rng);
                    let v = 3.0 + 0.2 * s + 0.8 * s * s * s - 0.05 * i + 0.01 * n;
                    f.update(&Terminal { v }, &TerminalData { current: i })?;
                }
                f.predict(&CellInput { i }, 1.0)?;
                s -= i / (3600.0 * 2.0);
            }
            let (e, sd) = (f.estimate(), f.std());
            capacity += usize::from((e.capacity - 2.0).abs() < 2.0 * sd.capacity);
            charge += usize::from((e.s - s).abs() < 2.0 * sd.s);
            sigmas.push(sd.capacity);
        }
        sigmas.sort_by(f64::total_cmp);
        println!("| {name} | {capacity} of 40 | {charge} of 40 | {:.4} |", sigmas[20]);
    }
    Ok(())
}
