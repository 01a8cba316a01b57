//! Offline estimation on the UW pendulum's free swing (data/pendulum_uw): the viscous friction k1
//! by batch maximum likelihood with the encoder noise and the rate's process noise autotuned,
//! against the online EKF and the authors' value; then a viscous-plus-Coulomb model on the same
//! log, compared by AIC and BIC and by the innovation diagnostics of both. Also times a batch
//! over 1e5 simulated steps.
//!
//! `cargo run --release -p runner --example batch_pendulum [-- --seconds 55]`

use clap::Parser;
use estimator_core::offline::batch::{Batch, Event, Solution, Tune};
use estimator_core::offline::diagnostics::{whiteness, windowed_nis};
use estimator_core::offline::record::Recorder;
use estimator_core::{InputNoise, KalmanFilter, ProcessNoise};
use estimator_plots::{BandSeries, Panel, bands};
use models::pendulum as viscous;
use models::pendulum::coulomb;
use runner::pendulum::{AUTHORS_K1, PendulumConfig, encoder_samples};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser)]
struct Args {
    #[arg(long, default_value = "data/pendulum_uw/single_pendulum_free_swing_1kHz.csv.gz")]
    file: PathBuf,
    /// Use only the first this many seconds of the recording.
    #[arg(long, default_value_t = 55.0)]
    seconds: f64,
    #[arg(long, default_value = "out/batch_pendulum")]
    out: PathBuf,
}

type Log<U, E, D> = Vec<Event<U, E, D>>;

/// The recording as events: a predict to each sample (split into steps of at most 2 ms, as the
/// runner does), then its encoder update.
fn events<U: Clone, E, D: Clone>(
    samples: &[(f64, f64)],
    input: U,
    encoder: impl Fn(f64) -> E,
    data: D,
) -> Log<U, E, D> {
    let mut out = Vec::with_capacity(2 * samples.len());
    for w in samples.windows(2) {
        let gap = w[1].0 - w[0].0;
        let n = (gap / 0.002).ceil().max(1.0) as usize;
        for _ in 0..n {
            out.push(Event::Predict { input: input.clone(), dt: gap / n as f64 });
        }
        out.push(Event::Update { z: encoder(w[1].1), data: data.clone() });
    }
    out
}

fn print(title: &str, s: &Solution, seconds: f64) {
    println!(
        "{title}: -ln L = {:.1} over {} measurements, AIC {:.1}, BIC {:.1}; {} iterations, {} evaluations in {seconds:.2} s",
        s.negative_log_likelihood,
        s.measurements,
        s.aic(),
        s.bic(),
        s.iterations,
        s.evaluations
    );
    for e in &s.estimates {
        println!("  {:<12} {:>12.5e} +- {:.2e} (robust {:.2e})", e.name, e.value, e.sigma, e.robust_sigma);
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    std::fs::create_dir_all(&args.out)?;
    let all = encoder_samples(&args.file)?;
    let t0 = all.first().map_or(0.0, |s| s.0);
    let samples: Vec<(f64, f64)> = all.into_iter().filter(|s| s.0 - t0 <= args.seconds).collect();
    let (theta0, omega0) = (samples[0].1, (samples[10].1 - samples[0].1) / (samples[10].0 - samples[0].0));
    let c = PendulumConfig::default();
    let physical = c.physical;
    println!(
        "UW single pendulum, free swing: {} samples over {:.1} s",
        samples.len(),
        samples[samples.len() - 1].0 - t0
    );

    // The viscous model, as the online filter runs it, with its noises tuned by the batch.
    let log = events(&samples, viscous::PendulumInput {}, |angle| viscous::Encoder { angle }, viscous::EncoderData {});
    let params = viscous::PendulumParams { k1: 1e-4, a1: physical.a1, m1: physical.m1, i1: physical.i1, g: physical.g };
    let filter = viscous::AngleEkf::new(viscous::AngleEkfInit {
        mean: viscous::AngleEkfAugmented { theta: theta0, omega: omega0 },
        std: viscous::AngleEkfAugmented { theta: c.encoder_std, omega: c.omega_std },
        process_noise: ProcessNoise::Density(viscous::AngleEkfAugmented { theta: 0.0, omega: c.omega_walk }),
        input_noise: InputNoise::Density(viscous::PendulumInput {}),
        params,
        measurement_noise: viscous::PendulumNoise { encoder: viscous::Encoder { angle: c.encoder_std } },
    })?;
    let tune = Tune { measurement: true, process: true, input: false };
    let batch = Batch::new(&filter, &log, &["k1"]).tune(tune);
    let started = Instant::now();
    let one = batch.value_and_gradient(&batch.start()?)?;
    let per_evaluation = started.elapsed().as_secs_f64();
    let started = Instant::now();
    let fit_viscous = batch.solve(200)?;
    print("viscous k1, noises autotuned", &fit_viscous, started.elapsed().as_secs_f64());
    println!(
        "  one cost + exact gradient over the log: {:.0} ms (-ln L {:.1} at the start)",
        per_evaluation * 1e3,
        one.0
    );

    // The online EKF, with the runner's hand-set defaults.
    let online = runner::pendulum::run(&args.file, &c, false, None)?;
    let slot = online.names.iter().position(|n| *n == "k1").ok_or("no k1 in the online report")?;
    let (k1_online, k1_sigma) = (online.estimate[slot], online.sigma[slot]);
    println!("online EKF (runner defaults): k1 = {k1_online:.5e} +- {k1_sigma:.2e}; authors: {AUTHORS_K1:.5e}");

    // Viscous plus Coulomb on the same log.
    let log_c =
        events(&samples, coulomb::CoulombPendulumInput {}, |angle| coulomb::Encoder { angle }, coulomb::EncoderData {});
    let filter_c = coulomb::AngleEkf::new(coulomb::AngleEkfInit {
        mean: coulomb::AngleEkfAugmented { theta: theta0, omega: omega0 },
        std: coulomb::AngleEkfAugmented { theta: c.encoder_std, omega: c.omega_std },
        process_noise: ProcessNoise::Density(coulomb::AngleEkfAugmented { theta: 0.0, omega: c.omega_walk }),
        input_noise: InputNoise::Density(coulomb::CoulombPendulumInput {}),
        params: coulomb::CoulombPendulumParams {
            k1: 1e-4,
            c1: 1e-5,
            a1: physical.a1,
            m1: physical.m1,
            i1: physical.i1,
            g: physical.g,
        },
        measurement_noise: coulomb::CoulombPendulumNoise { encoder: coulomb::Encoder { angle: c.encoder_std } },
    })?;
    let batch_c = Batch::new(&filter_c, &log_c, &["k1", "c1"]).tune(tune);
    let started = Instant::now();
    let fit_coulomb = batch_c.solve(200)?;
    print("viscous + Coulomb, noises autotuned", &fit_coulomb, started.elapsed().as_secs_f64());
    println!(
        "  AIC {:.1} against {:.1} for viscous only: {} (BIC {:.1} against {:.1})",
        fit_coulomb.aic(),
        fit_viscous.aic(),
        if fit_coulomb.aic() < fit_viscous.aic() { "Coulomb friction is supported" } else { "viscous suffices" },
        fit_coulomb.bic(),
        fit_viscous.bic()
    );

    // The diagnostics of both fits: the production filter at each optimum, recorded.
    let q = |s: &Solution, name: &str| s.estimates.iter().find(|e| e.name == name).map_or(f64::NAN, |e| e.value);
    let mut recorder = Recorder::new(viscous::AngleEkf::new(viscous::AngleEkfInit {
        mean: viscous::AngleEkfAugmented { theta: theta0, omega: omega0 },
        std: viscous::AngleEkfAugmented { theta: c.encoder_std, omega: c.omega_std },
        process_noise: ProcessNoise::Density(viscous::AngleEkfAugmented {
            theta: 0.0,
            omega: q(&fit_viscous, "q omega"),
        }),
        input_noise: InputNoise::default(),
        params: viscous::PendulumParams { k1: q(&fit_viscous, "k1"), ..params },
        measurement_noise: viscous::PendulumNoise {
            encoder: viscous::Encoder { angle: q(&fit_viscous, "sigma angle") },
        },
    })?);
    for e in &log {
        match e {
            Event::Predict { input, dt } => recorder.predict(input, *dt)?,
            Event::Update { z, data } => drop(recorder.update(z, data)?),
        }
    }
    let viscous_innovations = recorder.finish().1.innovations;
    let mut recorder = Recorder::new(coulomb::AngleEkf::new(coulomb::AngleEkfInit {
        mean: coulomb::AngleEkfAugmented { theta: theta0, omega: omega0 },
        std: coulomb::AngleEkfAugmented { theta: c.encoder_std, omega: c.omega_std },
        process_noise: ProcessNoise::Density(coulomb::AngleEkfAugmented {
            theta: 0.0,
            omega: q(&fit_coulomb, "q omega"),
        }),
        input_noise: InputNoise::default(),
        params: coulomb::CoulombPendulumParams {
            k1: q(&fit_coulomb, "k1"),
            c1: q(&fit_coulomb, "c1"),
            ..filter_c.params()
        },
        measurement_noise: coulomb::CoulombPendulumNoise {
            encoder: coulomb::Encoder { angle: q(&fit_coulomb, "sigma angle") },
        },
    })?);
    for e in &log_c {
        match e {
            Event::Predict { input, dt } => recorder.predict(input, *dt)?,
            Event::Update { z, data } => drop(recorder.update(z, data)?),
        }
    }
    let coulomb_innovations = recorder.finish().1.innovations;
    let mut windows = Vec::new();
    for (name, innovations) in [("viscous", &viscous_innovations), ("viscous + Coulomb", &coulomb_innovations)] {
        let w = whiteness(innovations, "Encoder", 50).ok_or("too few innovations")?;
        let nis = windowed_nis(innovations, "Encoder", 1000);
        println!(
            "{name}: innovation autocorrelation at lag 1 {:.3}, {:.0} % of 50 lags outside +-{:.4}, Ljung-Box p = {:.2e} ({}); \
             mean NIS over 1000-sample windows outside its 95 % interval in {:.0} % of windows",
            w.autocorrelation[0],
            100.0 * w.outside(),
            w.bound,
            w.p_value,
            if w.white() { "white" } else { "not white: the model misses something" },
            100.0 * nis.outside()
        );
        windows.push((name, nis));
    }
    let panels: Vec<Panel> = windows
        .iter()
        .map(|(name, nis)| Panel {
            title: format!("{name}: mean NIS over sliding 1000-sample windows"),
            y_label: "mean NIS".into(),
            series: vec![BandSeries {
                label: "mean NIS",
                times: &nis.times,
                estimates: nis.means.clone(),
                sigmas: vec![0.0; nis.means.len()],
                color: 0,
            }],
            reference: Some(("upper 95 % bound".into(), nis.times.iter().map(|&t| (t, nis.interval.1)).collect())),
        })
        .collect();
    bands(&args.out.join("nis.svg"), &panels)?;

    // The profile likelihood of k1 (noises re-optimised at each value).
    let k1 = q(&fit_viscous, "k1");
    let sigma = fit_viscous.estimates[0].sigma;
    let grid: Vec<f64> = (-4..=4).map(|i| k1 + i as f64 * sigma).collect();
    let profile = batch.profile(&fit_viscous.theta, 0, &grid)?;
    let best = profile.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    println!("profile likelihood of k1 (-ln L above its minimum; 1.92 marks the 95 % interval):");
    for (v, nll) in &profile {
        println!("  k1 = {v:.5e}: {:.2}", nll - best);
    }
    let values: Vec<f64> = profile.iter().map(|p| p.1 - best).collect();
    let ks: Vec<f64> = profile.iter().map(|p| p.0).collect();
    bands(
        &args.out.join("profile_k1.svg"),
        &[Panel {
            title: "profile likelihood of k1 (x axis: k1 [N m s/rad], offset to the grid's first value)".into(),
            y_label: "-ln L - min".into(),
            series: vec![BandSeries {
                label: "profile",
                times: &ks,
                estimates: values,
                sigmas: vec![0.0; ks.len()],
                color: 0,
            }],
            reference: Some(("1.92 (95 %)".into(), ks.iter().map(|&k| (k, 1.92)).collect())),
        }],
    )?;

    // Cost: a batch over 1e5 simulated steps of the same pendulum (100 s at 1 kHz).
    let simulated = simulate(1e-3, 100_000, params);
    let mut sim_filter = filter.clone();
    sim_filter.set_estimate(&viscous::AngleEkfAugmented { theta: 2.5, omega: 0.0 })?;
    sim_filter.set_covariance(estimator_core::nalgebra::Matrix2::from_diagonal(
        &estimator_core::nalgebra::Vector2::new(1e-3f64.powi(2), 0.01f64.powi(2)),
    ))?;
    let sim_batch = Batch::new(&sim_filter, &simulated, &["k1"]).tune(tune);
    let started = Instant::now();
    let fit = sim_batch.solve(200)?;
    let elapsed = started.elapsed().as_secs_f64();
    println!(
        "1e5 simulated steps: k1 = {:.5e} +- {:.1e} (truth {:.5e}), sigma angle {:.3e} (1e-3), q omega {:.3e} (0.05); \
         {} iterations, {} evaluations, {:.2} s, {:.0} ms per iteration",
        fit.estimates[0].value,
        fit.estimates[0].sigma,
        AUTHORS_K1,
        fit.estimates[1].value,
        fit.estimates[2].value,
        fit.iterations,
        fit.evaluations,
        elapsed,
        1e3 * elapsed / fit.iterations.max(1) as f64
    );
    println!("plots in {}", args.out.display());
    Ok(())
}

/// The viscous pendulum with the authors' k1, released at 2.5 rad, its rate disturbed by white
/// noise of density 0.05 rad/s/sqrt(s), its encoder read at every 1 ms step with 1 mrad of noise
/// (a deterministic generator, so the example needs no RNG crate).
fn simulate(
    dt: f64,
    steps: usize,
    params: viscous::PendulumParams,
) -> Log<viscous::PendulumInput, viscous::Encoder, viscous::EncoderData> {
    use estimator_core::Model;
    use estimator_core::nalgebra::{SVector, Vector2};
    let mut p = <viscous::PendulumParams as estimator_core::NamedVector<5>>::to_vector(&params);
    p[0] = AUTHORS_K1;
    let mut x = Vector2::new(2.5, 0.0);
    let mut seed = 0x2545_F491_4F6C_DD1D_u64;
    let mut normal = || {
        // Box-Muller on xorshift64*.
        let mut u = || {
            seed ^= seed >> 12;
            seed ^= seed << 25;
            seed ^= seed >> 27;
            ((seed.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (a, b) = (u(), u());
        (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
    };
    let mut log = Vec::with_capacity(2 * steps);
    for _ in 0..steps {
        x = <viscous::Pendulum as Model<2, 0, 5>>::process(&x, &SVector::zeros(), &p, dt);
        x[1] += 0.05 * dt.sqrt() * normal();
        log.push(Event::Predict { input: viscous::PendulumInput {}, dt });
        log.push(Event::Update {
            z: viscous::Encoder { angle: x[0] + 1e-3 * normal() },
            data: viscous::EncoderData {},
        });
    }
    log
}
