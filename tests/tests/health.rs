//! The health report names what a run's answer cannot be trusted for: each misuse ends in a
//! suspect line that names it, and a consistent run is healthy.

use estimator_core::health::{Health, HealthReport};
use estimator_core::{Gate, InputNoise, KalmanFilter, NamedVector, ProcessNoise, wrap_angle};
use examples::lecture::{Data, Scenario, Tuning, bias_filter};
use models::unicycle::*;

/// The lecture's bias filter over `data` through the monitor, gated at 0.999; `z` may corrupt a
/// measurement and `truth` the truth row of a step.
fn monitored(
    data: &Data,
    z: impl Fn(RangeBearing) -> RangeBearing,
    truth: impl Fn(usize, BiasEkfAugmented) -> BiasEkfAugmented,
) -> HealthReport {
    let mut ekf = bias_filter(data, &Tuning::lecture()).expect("valid");
    let mut health = Health::new(&ekf);
    let mut next = 0;
    let sim = &data.sim;
    for k in 0..=sim.steps() {
        while next < data.measurements.len() && data.measurements[next].step == k {
            let m = &data.measurements[next];
            let _ = health.update(&mut ekf, &z(m.z), &m.data, Some(Gate::probability(0.999)));
            next += 1;
        }
        if k % 20 == 0 {
            let s = sim.truth[k];
            let t = truth(k, BiasEkfAugmented { x: s.x, y: s.y, phi: s.phi, b: sim.params[k].b });
            health.truth(k as f64 * sim.dt, ekf.nees(&t).expect("finite"), 4);
        }
        if k < sim.steps() {
            ekf.predict(&sim.inputs[k], sim.dt).expect("predicts");
        }
    }
    health.report()
}

fn suspects(report: &HealthReport) -> Vec<String> {
    report.suspects().map(|i| format!("{}: {}: {}", i.subject, i.finding, i.cause.as_deref().unwrap_or(""))).collect()
}

#[test]
fn a_consistent_run_is_healthy_and_a_wrong_unit_or_a_corrupt_truth_is_named() {
    for seed in [1, 2, 3] {
        let data = Scenario::lecture(seed).simulate();
        let report = monitored(&data, |z| z, |_, t| t);
        assert!(report.healthy(), "seed {seed}: {:?}\n{report}", suspects(&report));
        // Every item is there: the stream's NIS and gate share, each output's bias, whiteness and
        // (for the range, not the bearing) turns; b's sigma; the repairs; the truth.
        let subjects: Vec<&str> = report.items.iter().map(|i| i.subject.as_str()).collect();
        assert_eq!(
            subjects,
            [
                "RangeBearing",
                "RangeBearing",
                "RangeBearing.range",
                "RangeBearing.range",
                "RangeBearing.range",
                "RangeBearing.bearing",
                "RangeBearing.bearing",
                "b",
                "covariance",
                "truth"
            ],
            "{report}"
        );
    }
    let data = Scenario::lecture(1).simulate();
    // Ranges given in centimetres: the NIS and the gate say so, by the observation's name.
    let report = monitored(&data, |z| RangeBearing { range: 100.0 * z.range, ..z }, |_, t| t);
    let s = suspects(&report);
    assert!(s.iter().any(|l| l.starts_with("RangeBearing: NIS mean") && l.contains("a wrong unit")), "{s:?}");
    assert!(s.iter().any(|l| l.starts_with("RangeBearing: ") && l.contains("measurements refused")), "{s:?}");
    // A truth whose heading is a radian off for a third of the run, while the innovations are
    // consistent: the truth is named suspect, not the filter.
    let steps = data.sim.steps();
    let corrupt = |k: usize, t: BiasEkfAugmented| {
        if k > steps / 3 && k < 2 * steps / 3 { BiasEkfAugmented { phi: wrap_angle(t.phi + 1.0), ..t } } else { t }
    };
    let report = monitored(&data, |z| z, corrupt);
    let s = suspects(&report);
    assert_eq!(s.len(), 1, "{s:?}");
    assert!(s[0].starts_with("truth: ") && s[0].contains("the truth is suspect"), "{s:?}");
}

estimator_core::model! {
    /// A vehicle that takes bearings to landmarks, declared twice: with the bearing an angle, and
    /// without (the misuse). Its lidar offset d is read only by a range that the test never feeds.
    pub model Turn {
        states { x, y, #[angle] phi }
        inputs { v, omega }
        params { d = 0.3 }
        process(dt) {
            x = x + dt * v * phi.cos();
            y = y + dt * v * phi.sin();
            phi = phi + dt * omega;
        }
        observation Plain(xa, ya) { bearing = (ya - y).atan2(xa - x) - phi; }
        observation Wrapped(xa, ya) { #[angle] bearing = (ya - y).atan2(xa - x) - phi; }
        observation Range(xa, ya) {
            range = ((xa - x - d * phi.cos()).powi(2) + (ya - y - d * phi.sin()).powi(2)).sqrt();
        }
        filter TurnEkf estimates { d }
    }
}

/// A vehicle standing at the origin, a landmark behind it (its bearing at +-pi, the sensor's
/// reading wrapped as a real one is) and one ahead, read in turn for 60 s.
fn bearings<O>(observation: impl Fn(f64) -> O) -> HealthReport
where
    O: estimator_core::Observation<3, 1, 1, 2, Noise = TurnNoise>,
{
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let noise = Normal::new(0.0, 0.02).expect("valid");
    let mut ekf = TurnEkf::new(TurnEkfInit {
        mean: TurnEkfAugmented { x: 0.0, y: 0.0, phi: 0.0, d: 0.3 },
        std: TurnEkfAugmented { x: 0.05, y: 0.05, phi: 0.02, d: 0.1 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::Density(TurnInput { v: 0.01, omega: 0.001 }),
        params: TurnParams::default(),
        noise: TurnNoise {
            plain: Plain { bearing: 0.02 },
            wrapped: Wrapped { bearing: 0.02 },
            range: Range { range: 0.1 },
        },
    })
    .expect("valid");
    let mut health = Health::new(&ekf);
    for k in 0..600 {
        let (xa, ya) = if k % 2 == 0 { (-5.0, 0.0) } else { (5.0, 3.0) };
        let truth = wrap_angle(f64::atan2(ya, xa) + noise.sample(&mut rng));
        let data = O::Data::from_vector(&[xa, ya].into());
        let _ = health.update(&mut ekf, &observation(truth), &data, None);
        ekf.predict(&TurnInput { v: 0.0, omega: 0.0 }, 0.1).expect("predicts");
    }
    health.report()
}

#[test]
fn a_bearing_without_angle_and_a_parameter_the_log_never_sees_are_named() {
    let plain = bearings(|bearing| Plain { bearing });
    let s = suspects(&plain);
    assert!(
        s.iter()
            .any(|l| l.starts_with("Plain.bearing: ")
                && l.contains("if Plain.bearing is an angle, declare it `#[angle]`")),
        "{s:?}\n{plain}"
    );
    // The same bearings declared as an angle: nothing near a turn, no bearing suspect; only d,
    // which no bearing reads, stays at its prior.
    let wrapped = bearings(|bearing| Wrapped { bearing });
    let s = suspects(&wrapped);
    assert_eq!(s.len(), 1, "{s:?}\n{wrapped}");
    assert!(s[0].starts_with("d: ") && s[0].contains("d is not observed in this log"), "{s:?}");
    assert!(wrapped.items.iter().all(|i| !i.subject.starts_with("Wrapped") || !i.suspect()));
}
