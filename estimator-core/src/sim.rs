//! A generic simulator driven by the same model declaration as the filters: ground truth from the
//! model's own process with the true (possibly time-varying) parameters, noisy inputs, and noisy
//! measurements on a schedule with visibility. Deterministic from a seed.

use crate::angle::wrap_angles;
use crate::model::{Model, NamedVector, Observation};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

/// The random source of a simulation; the same seed gives the same run.
pub fn rng(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}

/// Ground truth and the inputs a filter would see, on a fixed step `dt`.
///
/// `truth[k]` and `params[k]` hold at time `k * dt`; `inputs[k]` drives the step from `k` to `k + 1`.
#[derive(Debug, Clone)]
pub struct Simulation<S, U, P> {
    /// The step \[s\].
    pub dt: f64,
    /// True states, one more than inputs.
    pub truth: Vec<S>,
    /// True parameters at each truth time.
    pub params: Vec<P>,
    /// Inputs without noise, as the process model consumed them for the truth.
    pub true_inputs: Vec<U>,
    /// Inputs with noise, as a sensor reports them to the filter.
    pub inputs: Vec<U>,
}

/// The simulation of model `M`, with its own state, input and parameter types.
pub type ModelSimulation<M, const NX: usize, const NU: usize, const NP: usize> =
    Simulation<<M as Model<NX, NU, NP>>::State, <M as Model<NX, NU, NP>>::Input, <M as Model<NX, NU, NP>>::Params>;

impl<S, U, P> Simulation<S, U, P> {
    /// Number of steps.
    pub fn steps(&self) -> usize {
        self.inputs.len()
    }

    /// Time of truth sample `k` \[s\].
    pub fn time(&self, k: usize) -> f64 {
        k as f64 * self.dt
    }
}

/// Adds zero-mean Gaussian noise of standard deviation `std` to each component of `v`.
pub fn add_noise<T: NamedVector<K>, const K: usize>(v: &T, std: &T, rng: &mut StdRng) -> T {
    let mut out = v.to_vector();
    let s = std.to_vector();
    for (o, s) in out.iter_mut().zip(s.iter()) {
        let n: f64 = StandardNormal.sample(rng);
        *o += s * n;
    }
    T::from_vector(&out)
}

/// Simulates `steps` steps of model `M` from `x0`.
///
/// `params(t)` gives the true parameters at time t (constant, or a profile such as a slow drift);
/// `input(t, x, p)` gives the noiseless input, which may depend on the true state and parameters
/// (a gyro that reads the real rate plus the true bias). `input_std` is the noise added to what the
/// filter sees.
pub fn simulate<M, const NX: usize, const NU: usize, const NP: usize>(
    x0: M::State,
    steps: usize,
    dt: f64,
    params: impl Fn(f64) -> M::Params,
    mut input: impl FnMut(f64, &M::State, &M::Params) -> M::Input,
    input_std: &M::Input,
    rng: &mut StdRng,
) -> Simulation<M::State, M::Input, M::Params>
where
    M: Model<NX, NU, NP>,
{
    let mut sim = Simulation {
        dt,
        truth: Vec::with_capacity(steps + 1),
        params: Vec::with_capacity(steps + 1),
        true_inputs: Vec::with_capacity(steps),
        inputs: Vec::with_capacity(steps),
    };
    let mut x = x0;
    for k in 0..steps {
        let t = k as f64 * dt;
        let p = params(t);
        let u = input(t, &x, &p);
        sim.truth.push(x);
        sim.params.push(p);
        sim.inputs.push(add_noise(&u, input_std, rng));
        sim.true_inputs.push(u);
        let mut next = M::process(&x.to_vector(), &u.to_vector(), &p.to_vector(), dt);
        wrap_angles(&mut next, &<M::State as NamedVector<NX>>::ANGLES);
        x = M::State::from_vector(&next);
    }
    sim.truth.push(x);
    sim.params.push(params(steps as f64 * dt));
    sim
}

/// One simulated measurement, taken at truth sample `step`.
#[derive(Debug, Clone, Copy)]
pub struct Measurement<O, D> {
    /// Index of the truth sample (and of the filter step) it belongs to.
    pub step: usize,
    /// The noisy measurement.
    pub z: O,
    /// Its per-measurement data.
    pub data: D,
}

/// Whether a candidate is observable from a true state.
pub type Visibility<'a, S, D> = Box<dyn Fn(&S, &D) -> bool + Sync + 'a>;

/// A sensor for observation `O`: its rate, its noise, the candidates it may observe (for example
/// every landmark), and when a candidate is in view.
pub struct Sensor<'a, O, D, S> {
    /// Time between measurements \[s\].
    pub period: f64,
    /// Standard deviation of each output.
    pub std: O,
    /// What the sensor may observe at each measurement time.
    pub candidates: Vec<D>,
    /// Whether a candidate is observable from a true state (range, field of view, ...).
    pub visible: Visibility<'a, S, D>,
}

/// Takes noisy measurements of every visible candidate at the sensor's rate, from the truth.
pub fn observe<M, O, const NX: usize, const NU: usize, const NP: usize, const NZ: usize, const ND: usize>(
    sim: &Simulation<M::State, M::Input, M::Params>,
    sensor: &Sensor<'_, O, O::Data, M::State>,
    rng: &mut StdRng,
) -> Vec<Measurement<O, O::Data>>
where
    M: Model<NX, NU, NP>,
    O: Observation<NX, NP, NZ, ND>,
{
    let every = (sensor.period / sim.dt).round().max(1.0) as usize;
    let mut out = Vec::new();
    for k in (every..sim.truth.len()).step_by(every) {
        let x = &sim.truth[k];
        for data in &sensor.candidates {
            if !(sensor.visible)(x, data) {
                continue;
            }
            let h = O::observe(&x.to_vector(), &sim.params[k].to_vector(), &data.to_vector());
            let mut z = add_noise(&O::from_vector(&h), &sensor.std, rng).to_vector();
            wrap_angles(&mut z, &O::ANGLES);
            out.push(Measurement { step: k, z: O::from_vector(&z), data: *data });
        }
    }
    out
}

/// Replays a simulation through a filter: at each truth sample `k`, the measurements of step `k`
/// (gated at `gate` when given), then `on_step(k, ekf)`, then a prediction with `inputs[k]`.
///
/// `on_update` sees every update's outcome, so that gated and rejected measurements can be
/// counted; any other error of an update, and any error of a prediction, ends the replay.
#[allow(clippy::too_many_arguments)]
pub fn replay<
    K,
    O,
    const NX: usize,
    const NU: usize,
    const NP: usize,
    const M: usize,
    const N: usize,
    const NZ: usize,
    const ND: usize,
>(
    ekf: &mut K,
    sim: &ModelSimulation<K::Model, NX, NU, NP>,
    measurements: &[Measurement<O, O::Data>],
    gate: Option<crate::Gate>,
    mut on_update: impl FnMut(usize, &Result<crate::Innovation<NZ>, crate::EstimatorError>),
    mut on_step: impl FnMut(usize, &K),
) -> Result<(), crate::EstimatorError>
where
    K: crate::KalmanFilter<NX, NU, NP, M, N>,
    O: Observation<NX, NP, NZ, ND, Noise = crate::NoiseOf<K, NX, NU, NP, M, N>>,
{
    let mut next = 0;
    for k in 0..=sim.steps() {
        while next < measurements.len() && measurements[next].step == k {
            let m = &measurements[next];
            let outcome = ekf.update_with_gate(&m.z, &m.data, gate);
            on_update(k, &outcome);
            match outcome {
                Ok(_) | Err(crate::EstimatorError::Gated { .. }) => {}
                Err(e) => return Err(e),
            }
            next += 1;
        }
        on_step(k, ekf);
        if k < sim.steps() {
            ekf.predict(&sim.inputs[k], sim.dt)?;
        }
    }
    Ok(())
}
