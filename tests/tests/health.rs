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
    assert!(!report.healthy(), "{s:?}");
    assert!(s.iter().any(|l| l.starts_with("RangeBearing: NIS mean") && l.contains("a wrong unit")), "{s:?}");
    // The printed report: one line per item, the suspect ones with their cause.
    let text = report.to_string();
    assert_eq!(text.lines().count(), report.items.len(), "{text}");
    assert!(
        text.lines().any(|l| l.starts_with("  SUSPECT  RangeBearing: NIS mean") && l.contains("a wrong unit")),
        "{text}"
    );
    assert!(text.lines().any(|l| l == "  ok       covariance: repaired 0 times"), "{text}");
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
        observation Offset(xa, ya) { dx = xa - x - d; dy = ya - y; }
        filter TurnEkf estimates { d }
    }
}

/// The vehicle standing at the origin, heading along x; d at its prior.
fn turn_ekf(input_noise: InputNoise<TurnInput>) -> TurnEkf {
    TurnEkf::new(TurnEkfInit {
        mean: TurnEkfAugmented { x: 0.0, y: 0.0, phi: 0.0, d: 0.3 },
        std: TurnEkfAugmented { x: 0.05, y: 0.05, phi: 0.02, d: 0.1 },
        process_noise: ProcessNoise::default(),
        input_noise,
        params: TurnParams::default(),
        measurement_noise: TurnNoise {
            plain: Plain { bearing: 0.02 },
            wrapped: Wrapped { bearing: 0.02 },
            range: Range { range: 0.1 },
            offset: Offset { dx: 0.1, dy: 0.1 },
        },
    })
    .expect("valid")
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
    let mut ekf = turn_ekf(InputNoise::Density(TurnInput { v: 0.01, omega: 0.001 }));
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

/// Each item's figure against its closed form, from innovations made up for it: what the report
/// says is what was fed, not only whether it is suspect.
/// The covariance item counts the filter's repairs (a P made singular, x and d known exactly with
/// nothing to feed them, is repaired at the next predict), and a parameter whose prior sigma is
/// zero, set exactly, is never called unobserved.
#[test]
fn the_repairs_are_reported_and_an_exact_parameter_is_not_called_unobserved() {
    let mut ekf = turn_ekf(InputNoise::default());
    let mut p = *ekf.covariance();
    for i in 0..4 {
        for k in [0, 3] {
            p[(i, k)] = 0.0;
            p[(k, i)] = 0.0;
        }
    }
    ekf.set_covariance(p).expect("positive semi-definite is accepted");
    let mut health = Health::new(&ekf);
    let find = |report: &HealthReport, subject: &str| {
        report
            .items
            .iter()
            .find(|i| i.subject == subject)
            .unwrap_or_else(|| panic!("no {subject} in\n{report}"))
            .clone()
    };
    let fresh = find(&health.report(), "covariance");
    assert_eq!(fresh.finding, "repaired 0 times");
    assert!(!fresh.suspect(), "{fresh:?}");
    ekf.predict(&TurnInput { v: 0.0, omega: 0.0 }, 0.1).expect("predicts");
    health.filter(&ekf);
    assert_eq!(ekf.covariance_repairs(), 1);
    let report = health.report();
    let repaired = find(&report, "covariance");
    assert_eq!(repaired.finding, "repaired 1 times");
    assert!(repaired.cause.as_deref().is_some_and(|c| c.contains("indefinite")), "{repaired:?}");
    let d = find(&report, "d");
    assert_eq!(d.finding, "sigma fell to 100 % of its prior's at least");
    assert!(!d.suspect(), "a parameter known exactly is not unobserved: {d:?}");
}

#[test]
fn each_item_reports_its_closed_form_figure() {
    use estimator_core::Innovation;
    use estimator_core::nalgebra::{SMatrix, SVector};
    let ekf = turn_ekf(InputNoise::default());
    let item = |report: &HealthReport, subject: &str, starts: &str| {
        report
            .items
            .iter()
            .find(|i| i.subject == subject && i.finding.starts_with(starts))
            .unwrap_or_else(|| panic!("no {subject} item starting {starts:?} in\n{report}"))
            .clone()
    };
    let innovation = |r: f64, s: f64| Innovation::<1> {
        residual: SVector::from([r]),
        covariance: SMatrix::from([[s * s]]),
        nis: r * r / (s * s),
    };
    // 80 residuals alternating +3 and -1 with S = 4: e = r / 2 alternates +1.5 and -0.5, so the
    // bias is +0.5 sigma (4.5 of its standard errors), the variance 1, and the lag-one
    // autocorrelation -1. NIS alternates 2.25 and 0.25: mean 1.25, inside a factor of 2 of 1.
    let mut health = Health::new(&ekf);
    for k in 0..80 {
        health.innovation::<Plain, 3, 1, 1, 2>(&innovation(if k % 2 == 0 { 3.0 } else { -1.0 }, 2.0), true);
    }
    let report = health.report();
    let bias = item(&report, "Plain.bearing", "innovation bias");
    assert_eq!(bias.finding, "innovation bias +0.500 sigma");
    assert!(bias.suspect(), "{bias:?}");
    let rho = item(&report, "Plain.bearing", "lag-one");
    assert_eq!(rho.finding, "lag-one autocorrelation -1.000");
    assert!(rho.suspect());
    let nis = item(&report, "Plain", "NIS mean");
    assert!(nis.finding.starts_with("NIS mean 1.250 over 80 innovations"), "{}", nis.finding);
    // The same pattern with S = 1 (e = 3 and -1: a variance of 4, not 1) is still -1; constant
    // residuals (no variance at all) are not correlated.
    // n residuals alternating r[0] and r[1] with S = s^2.
    let alternating = |n: usize, r: [f64; 2], s: f64| {
        let mut h = Health::new(&ekf);
        for k in 0..n {
            h.innovation::<Plain, 3, 1, 1, 2>(&innovation(r[k % 2], s), true);
        }
        h.report()
    };
    let lag_one = |r: [f64; 2]| item(&alternating(80, r, 1.0), "Plain.bearing", "lag-one").finding;
    assert_eq!(lag_one([3.0, -1.0]), "lag-one autocorrelation -1.000");
    assert_eq!(lag_one([0.5, 0.5]), "lag-one autocorrelation +0.000");
    // At exactly 4 standard errors neither is called: 64 residuals of bias +0.5 (0.5 sqrt(64) =
    // 4), 16 of lag-one -1 (sqrt(16) = 4; their bias, 2 standard errors, not either).
    let pattern = |n: usize| alternating(n, [3.0, -1.0], 2.0);
    let bias = item(&pattern(64), "Plain.bearing", "innovation bias +0.500");
    assert!(!bias.suspect(), "{bias:?}");
    let sixteen = pattern(16);
    let rho = item(&sixteen, "Plain.bearing", "lag-one autocorrelation -1.000");
    assert!(!rho.suspect(), "{rho:?}");
    assert!(!item(&sixteen, "Plain.bearing", "innovation bias +0.500").suspect());
    // An output's items from its tenth innovation on.
    assert!(pattern(9).items.iter().all(|i| i.subject != "Plain.bearing"));
    item(&pattern(10), "Plain.bearing", "innovation bias");
    // 3 innovations beyond pi are suspect in 84 (above), not in 400 (below 1 %).
    let mut h = Health::new(&ekf);
    for k in 0..400 {
        let r = if k < 3 { 4.0 } else { 0.05 };
        h.innovation::<Plain, 3, 1, 1, 2>(&innovation(r, 0.1), true);
    }
    assert!(!item(&h.report(), "Plain.bearing", "3 of 400 innovations beyond pi").suspect());
    assert!(!nis.suspect());
    // Residuals of 2 pi + 0.01 and of 4 with a sigma of 0.1: beyond pi, one near a turn.
    health.innovation::<Plain, 3, 1, 1, 2>(&innovation(std::f64::consts::TAU + 0.01, 0.1), false);
    health.innovation::<Plain, 3, 1, 1, 2>(&innovation(4.0, 0.1), false);
    for _ in 0..3 {
        health.refused("Plain");
    }
    let report = health.report();
    let turns = item(&report, "Plain.bearing", "2 of 82 innovations beyond pi");
    assert!(turns.finding.ends_with("(1 within 3 sigma of a turn)"), "{}", turns.finding);
    assert!(!turns.suspect(), "2 < 3");
    let refused = item(&report, "Plain", "5 of 85 measurements refused");
    assert_eq!(refused.finding, "5 of 85 measurements refused (2 gated, 3 invalid, 5.9 %)");
    assert!(refused.suspect());
    // d's sigma is its prior's until the filter says otherwise; then the ratio is P's.
    assert_eq!(item(&report, "d", "sigma").finding, "sigma fell to 100 % of its prior's at least");
    let mut narrower = ekf.clone();
    let mut p = *narrower.covariance();
    p[(3, 3)] *= 0.25;
    narrower.set_covariance(p).expect("valid");
    health.filter(&narrower);
    let d = item(&health.report(), "d", "sigma");
    assert_eq!(d.finding, "sigma fell to 50 % of its prior's at least");
    assert!(!d.suspect());
    // Truth rows: 2 of 100 beyond the 99.99 % quantile for 3 dof (21.1).
    for k in 0..100 {
        health.truth(k as f64, if k == 10 || k == 20 { 30.0 } else { 3.0 }, 3);
    }
    let truth = item(&health.report(), "truth", "2 of 100 rows");
    assert!(truth.finding.ends_with("for 3 dof, between t = 10 s and 20 s"), "{}", truth.finding);
    assert!(truth.suspect() && truth.cause.as_deref().is_some_and(|c| c.contains("the filter, not the truth")));
    // A row of another dimension takes its own quantile: a NEES of 18 is beyond chi-square(1)'s
    // 15.1, within chi-square(3)'s 21.1, both ways round.
    health.truth(100.0, 18.0, 1);
    assert!(item(&health.report(), "truth", "3 of 101 rows").finding.contains("for 1 dof"));
    health.truth(101.0, 18.0, 3);
    assert!(item(&health.report(), "truth", "3 of 102 rows").finding.contains("for 3 dof"));

    // The NIS verdict: its interval is chi-square(80 n) / 80 for 80 innovations; a mean outside it
    // is suspect only off its dimension by a factor of 2 either way, and says which way.
    use estimator_core::consistency::chi2_interval;
    let mut health = Health::new(&ekf);
    for (mean, count) in [(1.6, 80), (2.5, 80)] {
        for _ in 0..count {
            let i = innovation(f64::sqrt(mean), 1.0);
            if mean < 2.0 {
                health.innovation::<Wrapped, 3, 1, 1, 2>(&i, true);
            } else {
                health.innovation::<Range, 3, 1, 1, 2>(&i, true);
            }
        }
    }
    // Three residuals within 3 sigma of a turn, one of them below -pi, and one far from any.
    for r in [std::f64::consts::TAU + 0.01, -std::f64::consts::TAU - 0.02, 4.0 * std::f64::consts::PI + 0.05, 4.0] {
        health.innovation::<Range, 3, 1, 1, 2>(&innovation(r, 0.1), false);
    }
    health.refused("Plain");
    health.truth(1.0, f64::NAN, 3);
    health.truth(2.0, 3.0, 0);
    let report = health.report();
    let (lo, hi) = chi2_interval(80.0, 80.0, 0.95);
    let wrapped = item(&report, "Wrapped", "NIS mean");
    assert_eq!(wrapped.finding, format!("NIS mean 1.600 over 80 innovations, 95 % interval [{lo:.3}, {hi:.3}] for 1"));
    assert!(1.6 > hi && !wrapped.suspect(), "{wrapped:?}");
    let range = item(&report, "Range", "NIS mean");
    assert!(range.cause.as_deref().is_some_and(|c| c.starts_with("the filter is surer than Range")), "{range:?}");
    let turns = item(&report, "Range.range", "4 of 84 innovations beyond pi");
    assert!(turns.finding.ends_with("(3 within 3 sigma of a turn)"), "{}", turns.finding);
    assert!(turns.suspect());
    // A stream only ever refused has no NIS; a truth row that is not finite, or of no degree of
    // freedom, is not counted.
    assert!(report.items.iter().all(|i| !(i.subject == "Plain" && i.finding.starts_with("NIS"))), "{report}");
    assert!(report.items.iter().all(|i| i.subject != "truth"), "{report}");
    let mut low = Health::new(&ekf);
    for _ in 0..80 {
        low.innovation::<Plain, 3, 1, 1, 2>(&innovation(f64::sqrt(0.3), 1.0), true);
    }
    let plain = item(&low.report(), "Plain", "NIS mean");
    assert!(plain.cause.as_deref().is_some_and(|c| c.starts_with("the noise of Plain is larger")), "{plain:?}");
    // Below its interval but within a factor of 2 of its dimension (0.6 against 1): not suspect.
    for _ in 0..80 {
        low.innovation::<Wrapped, 3, 1, 1, 2>(&innovation(f64::sqrt(0.6), 1.0), true);
    }
    let within = item(&low.report(), "Wrapped", "NIS mean 0.600 over 80");
    assert!(0.6 < chi2_interval(80.0, 80.0, 0.95).0 && !within.suspect(), "{within:?}");

    // A far truth blames the truth only when the innovations are consistent: not when the NIS
    // alone is suspect, nor when the refused share alone is.
    let blame = |nis: f64, refused: usize| {
        let mut h = Health::new(&ekf);
        for _ in 0..80 {
            h.innovation::<Wrapped, 3, 1, 1, 2>(&innovation(f64::sqrt(nis), 1.0), true);
        }
        for _ in 0..refused {
            h.refused("Wrapped");
        }
        for k in 0..10 {
            h.truth(k as f64, 100.0, 3);
        }
        item(&h.report(), "truth", "10 of 10 rows").cause.expect("suspect")
    };
    assert!(blame(1.0, 0).starts_with("the innovations are consistent"));
    assert!(blame(2.5, 0).starts_with("the innovations are not consistent"));
    assert!(blame(1.0, 6).starts_with("the innovations are not consistent"));
    // The robust factor: residuals of +-2 with S = 1, alternating, have NIS 4 and a lag-one
    // autocorrelation of -1 (clamped to 0): sqrt(4 / 1 x 1) = 2.
    let mut h = Health::new(&ekf);
    for k in 0..80 {
        h.innovation::<Wrapped, 3, 1, 1, 2>(&innovation(if k % 2 == 0 { 2.0 } else { -2.0 }, 1.0), true);
    }
    assert!((h.report().robust_factor - 2.0).abs() < 1e-12, "{}", h.report().robust_factor);
    // Per output: residuals of +-2 on both of two outputs with S = I have NIS 8 over 2 outputs,
    // 4 per output, and the same factor.
    let mut h = Health::new(&ekf);
    for k in 0..80 {
        let r = if k % 2 == 0 { 2.0 } else { -2.0 };
        let pair =
            Innovation::<2> { residual: SVector::from([r, r]), covariance: SMatrix::identity(), nis: 2.0 * r * r };
        h.innovation::<Offset, 3, 1, 2, 2>(&pair, true);
    }
    assert!((h.report().robust_factor - 2.0).abs() < 1e-12, "{}", h.report().robust_factor);
    // One far row in 200 is within the 1 % a truth may have.
    let mut h = Health::new(&ekf);
    for k in 0..200 {
        h.truth(k as f64, if k == 50 { 100.0 } else { 3.0 }, 3);
    }
    assert!(!item(&h.report(), "truth", "1 of 200 rows").suspect());
}

estimator_core::model! {
    /// A sensor's constant offset m, read with noise, estimated online.
    pub model Reader {
        states { x }
        params { m = 0.0 }
        dynamics(euler) { x = 0.0; }
        observation Reading() { y = x + m; }
        filter OffsetEkf estimates { m }
    }
}

/// The online robust sigma where the model's noise is wrong: readings of m = 0.5 whose noise is
/// AR(1) (rho = 0.7, sigma 0.1) where the model takes it white. The filter's sigma of m is
/// 0.1 / sqrt(n), while the mean's true sd is sqrt((1 + rho) / (1 - rho)) = 2.38 times that; the
/// health report's factor estimates it from the innovations. Over 50 seeds the model's 2 sigma
/// covers m far less often than the nominal 95 %, the robust one about that often; on white
/// readings the factor stays near 1.
#[test]
fn the_online_robust_sigma_covers_where_the_noise_is_correlated() {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let run = |rho: f64, seed: u64| {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let mut ekf = OffsetEkf::new(OffsetEkfInit {
            mean: OffsetEkfAugmented { x: 0.0, m: 0.4 },
            std: OffsetEkfAugmented { x: 1e-9, m: 1.0 },
            process_noise: ProcessNoise::default(),
            input_noise: InputNoise::Density(ReaderInput {}),
            params: ReaderParams::default(),
            measurement_noise: ReaderNoise { reading: Reading { y: 0.1 } },
        })
        .expect("valid");
        let mut health = Health::new(&ekf);
        let mut e = 0.0;
        for _ in 0..1000 {
            let w: f64 = StandardNormal.sample(&mut rng);
            e = rho * e + (1.0 - rho * rho).sqrt() * 0.1 * w;
            health.update(&mut ekf, &Reading { y: 0.5 + e }, &ReadingData {}, None).expect("valid");
            ekf.predict(&ReaderInput {}, 0.01).expect("predicts");
        }
        let (m, sigma) = (ekf.estimate().m, ekf.std().m);
        (m, sigma, health.report().robust_factor)
    };
    let (_, sigma, factor) = run(0.7, 1);
    assert!((sigma * 1000f64.sqrt() / 0.1 - 1.0).abs() < 0.01, "{sigma}");
    assert!((1.9..2.9).contains(&factor), "{factor}");
    let (mut model, mut robust) = (0, 0);
    for seed in 0..50 {
        let (m, sigma, factor) = run(0.7, 100 + seed);
        model += usize::from((m - 0.5).abs() <= 2.0 * sigma);
        robust += usize::from((m - 0.5).abs() <= 2.0 * sigma * factor);
    }
    eprintln!("correlated readings: the filter's sigma covers m in {model} of 50, the robust one in {robust}");
    assert!(model <= 40, "{model} of 50 within the model's 2 sigma");
    assert!(robust >= 44, "{robust} of 50 within the robust 2 sigma");
    let (_, _, factor) = run(0.0, 7);
    assert!(factor < 1.2, "{factor}");
}
