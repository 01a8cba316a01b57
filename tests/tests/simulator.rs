//! The simulator against its own definition, written out: the truth is the process's recursion
//! with the parameters and inputs of each step's time (angles wrapped), the noise is the seed's
//! normal draws scaled by the sigmas, the sensor reads on its schedule what it sees, and the
//! replay updates, looks and predicts in that order, ending at the first error that is not a gate.

use estimator_core::sim::{self, Measurement, Sensor, Simulation};
use estimator_core::{EstimatorError, Gate, InputNoise, KalmanFilter, ProcessNoise, wrap_angle};
use rand_distr::{Distribution, StandardNormal};

estimator_core::model! {
    /// A position driven by a gain, and a heading turned by a rate input; the heading is read
    /// through a known offset.
    pub model Turn {
        states { x, #[angle] phi }
        inputs { w }
        params { g = 1.0 }
        process(dt) {
            x = x + dt * g;
            phi = phi + dt * w;
        }
        observation Heading(offset) { #[angle] psi = phi + offset; }
        filter TurnEkf estimates { g }
    }
}

const DT: f64 = 0.5;

/// Four steps from a heading near pi, with a gain that grows with time and an input that reads
/// the true state and parameter (x + g), so that each must be the step's own.
fn run(input_std: f64, seed: u64) -> Simulation<TurnState, TurnInput, TurnParams> {
    sim::simulate::<Turn, 2, 1, 1>(
        TurnState { x: 0.0, phi: 3.0 },
        4,
        DT,
        |t| TurnParams { g: 1.0 + t },
        |_, x, p| TurnInput { w: x.x + p.g },
        &TurnInput { w: input_std },
        &mut sim::rng(seed),
    )
}

#[test]
fn the_truth_is_the_process_recursion_with_each_step_s_parameters_and_inputs() {
    let sim = run(0.0, 1);
    assert_eq!((sim.steps(), sim.truth.len(), sim.params.len(), sim.true_inputs.len()), (4, 5, 5, 4));
    assert_eq!(sim.time(3), 1.5);
    let (mut x, mut phi) = (0.0, 3.0);
    for k in 0..4 {
        let (t, g) = (k as f64 * DT, 1.0 + k as f64 * DT);
        assert_eq!((sim.truth[k].x, sim.truth[k].phi, sim.params[k].g), (x, phi, g), "step {k}");
        let w = x + g;
        assert_eq!((sim.true_inputs[k].w, sim.inputs[k].w), (w, w), "step {k} at {t} s: no input noise");
        x += DT * g;
        phi = wrap_angle(phi + DT * w);
    }
    assert_eq!((sim.truth[4].x, sim.truth[4].phi, sim.params[4].g), (x, phi, 3.0));
    assert!(sim.truth.iter().all(|s| s.phi.abs() <= std::f64::consts::PI), "the heading is wrapped");
    assert!(sim.truth[1].phi < 0.0, "it crossed pi in the first step: {}", sim.truth[1].phi);
}

/// The inputs a filter sees are the true ones plus sigma times the seed's standard normal draws,
/// in order; the same seed gives the same run.
#[test]
fn input_noise_is_the_seed_s_normal_draws_scaled_by_the_sigma() {
    let sim = run(0.3, 7);
    let mut rng = sim::rng(7);
    for k in 0..4 {
        let n: f64 = StandardNormal.sample(&mut rng);
        assert_eq!(sim.inputs[k].w, sim.true_inputs[k].w + 0.3 * n, "step {k}");
    }
    assert_eq!(
        run(0.3, 7).inputs.iter().map(|u| u.w).collect::<Vec<_>>(),
        sim.inputs.iter().map(|u| u.w).collect::<Vec<_>>()
    );
    let noisy = sim::add_noise(&TurnState { x: 1.0, phi: -2.0 }, &TurnState { x: 2.0, phi: 0.0 }, &mut sim::rng(3));
    let mut rng = sim::rng(3);
    let n: f64 = StandardNormal.sample(&mut rng);
    assert_eq!((noisy.x, noisy.phi), (1.0 + 2.0 * n, -2.0), "a zero sigma leaves its component");
}

fn sensor(period: f64, std: f64) -> Sensor<'static, Heading, HeadingData, TurnState> {
    Sensor {
        period,
        std: Heading { psi: std },
        candidates: vec![HeadingData { offset: 0.0 }, HeadingData { offset: 1.0 }],
        // The offset-free candidate only while x < 2.
        visible: Box::new(|x: &TurnState, d: &HeadingData| d.offset > 0.5 || x.x < 2.0),
    }
}

/// A period of 2.5 steps rounds to 3 (the first reading at step 3, none at the start); one below
/// a step reads at every step from the first; each reading is h at the truth, wrapped, plus the
/// seed's noise; candidates out of view are skipped.
#[test]
fn the_sensor_reads_on_its_schedule_what_it_sees() {
    let sim = sim::simulate::<Turn, 2, 1, 1>(
        TurnState { x: 0.0, phi: 3.0 },
        9,
        0.1,
        |_| TurnParams { g: 4.0 },
        |_, _, _| TurnInput { w: 0.5 },
        &TurnInput { w: 0.0 },
        &mut sim::rng(1),
    );
    let exact = sim::observe::<Turn, Heading, 2, 1, 1, 1, 1>(&sim, &sensor(0.25, 0.0), &mut sim::rng(2));
    let steps: Vec<(usize, f64)> = exact.iter().map(|m| (m.step, m.data.offset)).collect();
    // x = 0.4 k: the offset-free candidate is in view at step 3 (x = 1.2), not at 6 or 9.
    assert_eq!(steps, vec![(3, 0.0), (3, 1.0), (6, 1.0), (9, 1.0)]);
    for m in &exact {
        assert_eq!(m.z.psi, wrap_angle(sim.truth[m.step].phi + m.data.offset), "step {}", m.step);
    }
    assert!(exact[1].z.psi < 0.0, "wrapped: {}", exact[1].z.psi);
    let every = sim::observe::<Turn, Heading, 2, 1, 1, 1, 1>(&sim, &sensor(0.01, 0.0), &mut sim::rng(2));
    assert_eq!(
        every.iter().filter(|m| m.data.offset > 0.5).map(|m| m.step).collect::<Vec<_>>(),
        (1..=9).collect::<Vec<_>>()
    );
    let noisy = sim::observe::<Turn, Heading, 2, 1, 1, 1, 1>(&sim, &sensor(0.25, 0.2), &mut sim::rng(2));
    let mut rng = sim::rng(2);
    assert_eq!(noisy.len(), exact.len());
    for m in &noisy {
        let n: f64 = StandardNormal.sample(&mut rng);
        assert_eq!(m.z.psi, wrap_angle(sim.truth[m.step].phi + m.data.offset + 0.2 * n), "step {}", m.step);
    }
}

fn filter() -> TurnEkf {
    TurnEkf::new(TurnEkfInit {
        mean: TurnEkfAugmented { x: 0.0, phi: 3.0, g: 1.0 },
        std: TurnEkfAugmented { x: 0.5, phi: 0.2, g: 0.5 },
        process_noise: ProcessNoise::Density(TurnEkfAugmented { x: 0.1, phi: 0.01, g: 0.01 }),
        input_noise: InputNoise::Density(TurnInput { w: 0.05 }),
        params: TurnParams::default(),
        measurement_noise: TurnNoise { heading: Heading { psi: 0.05 } },
    })
    .expect("valid")
}

/// At each step its measurements, then the look, then the predict (none after the last); the
/// filter ends where the same calls made by hand leave it, bit for bit. A gated reading is
/// reported and passed over; any other refusal ends the replay with its error.
#[test]
fn the_replay_updates_looks_and_predicts_in_order_and_stops_at_a_refusal() {
    let sim = run(0.1, 5);
    let at = |step, offset, psi| Measurement { step, z: Heading { psi }, data: HeadingData { offset } };
    let measurements = [at(0, 0.0, 2.9), at(2, 0.0, -2.5), at(2, 1.0, -1.4), at(4, 0.0, -1.0)];
    // Both callbacks write here, in the order they are called.
    let calls = std::cell::RefCell::new(Vec::new());
    let mut replayed = filter();
    let mut looked = Vec::new();
    sim::replay(
        &mut replayed,
        &sim,
        &measurements,
        None,
        |k, outcome| calls.borrow_mut().push(format!("update {k} {}", outcome.is_ok())),
        |k, f: &TurnEkf| {
            calls.borrow_mut().push(format!("look {k}"));
            looked.push(*f.mean());
        },
    )
    .expect("runs");
    let expected = ["update 0 true", "look 0", "look 1", "update 2 true", "update 2 true", "look 2", "look 3"];
    let calls = calls.into_inner();
    assert_eq!(calls[..7], expected);
    assert_eq!(calls[7..], ["update 4 true", "look 4"]);
    let mut by_hand = filter();
    let mut next = 0;
    assert_eq!(looked.len(), 5);
    for (k, look) in looked.iter().enumerate() {
        while next < measurements.len() && measurements[next].step == k {
            by_hand.update(&measurements[next].z, &measurements[next].data).expect("update");
            next += 1;
        }
        assert_eq!(look, by_hand.mean(), "the look at step {k}");
        if k < 4 {
            by_hand.predict(&sim.inputs[k], DT).expect("predict");
        }
    }
    assert_eq!((replayed.mean(), replayed.covariance()), (by_hand.mean(), by_hand.covariance()));

    // A gate that passes nothing: every reading reported gated, the filter only predicted.
    let (mut gated, mut outcomes) = (filter(), Vec::new());
    sim::replay(&mut gated, &sim, &measurements, Some(Gate::nis(1e-12)), |_, o| outcomes.push(o.clone()), |_, _| ())
        .expect("gated readings do not end it");
    assert_eq!(outcomes.len(), 4);
    assert!(outcomes.iter().all(|o| matches!(o, Err(EstimatorError::Gated { .. }))), "{outcomes:?}");
    // A reading that is not finite ends the replay at its step, the rest not taken.
    let broken = [at(1, 0.0, 0.5), at(2, 0.0, f64::NAN), at(3, 0.0, 0.5)];
    let (mut stopped, mut seen, mut last) = (filter(), 0, 0);
    let err = sim::replay(&mut stopped, &sim, &broken, None, |_, _| seen += 1, |k, _| last = k).unwrap_err();
    assert!(matches!(err, EstimatorError::NonFiniteMeasurement { .. }), "{err:?}");
    assert_eq!((seen, last), (2, 1), "two readings tried, the last look at step 1");
}
