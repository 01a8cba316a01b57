//! Jacobians by forward-mode dual numbers (num-dual), at run time: the fallback a model chooses
//! with `#[jacobians(autodiff)]`, and the independent check of the symbolic Jacobians that
//! `model!` generates.

use crate::model::{Model, Observation, ObservationLinearisation, ProcessLinearisation};
use nalgebra::SVector;
use num_dual::{DualSVec64, DualVec, jacobian};

/// f and its Jacobians by x, u and p, each by one pass of dual numbers through the model.
pub fn linearise_process<M, const NX: usize, const NU: usize, const NP: usize>(
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    p: &SVector<f64, NP>,
    dt: f64,
) -> ProcessLinearisation<NX, NU, NP>
where
    M: Model<NX, NU, NP>,
{
    let (value, state) = jacobian(
        |x: SVector<DualSVec64<NX>, NX>| M::process(&x, &u.map(DualVec::from_re), &p.map(DualVec::from_re), dt),
        x,
    );
    let (_, input) = jacobian(
        |u: SVector<DualSVec64<NU>, NU>| M::process(&x.map(DualVec::from_re), &u, &p.map(DualVec::from_re), dt),
        u,
    );
    let (_, params) = jacobian(
        |p: SVector<DualSVec64<NP>, NP>| M::process(&x.map(DualVec::from_re), &u.map(DualVec::from_re), &p, dt),
        p,
    );
    ProcessLinearisation { value, state, input, params }
}

/// h and its Jacobians by x and p, each by one pass of dual numbers through the observation.
pub fn linearise_observation<O, const NX: usize, const NP: usize, const NZ: usize, const ND: usize>(
    x: &SVector<f64, NX>,
    p: &SVector<f64, NP>,
    data: &SVector<f64, ND>,
) -> ObservationLinearisation<NZ, NX, NP>
where
    O: Observation<NX, NP, NZ, ND>,
{
    let (value, state) = jacobian(|x: SVector<DualSVec64<NX>, NX>| O::observe(&x, &p.map(DualVec::from_re), data), x);
    let (_, params) = jacobian(|p: SVector<DualSVec64<NP>, NP>| O::observe(&x.map(DualVec::from_re), &p, data), p);
    ObservationLinearisation { value, state, params }
}

/// The largest difference between a model's generated step linearisation and dual numbers' at
/// one point, relative to the size of each entry: max |a - b| / (1 + |b|). NaN where either is
/// not finite. A check for a model's author: the symbolic derivatives agree to about 1e-15.
pub fn process_discrepancy<M, const NX: usize, const NU: usize, const NP: usize>(
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    p: &SVector<f64, NP>,
    dt: f64,
) -> f64
where
    M: Model<NX, NU, NP>,
{
    let a = M::linearise_process(x, u, p, dt, true, &[true; NP]);
    let b = linearise_process::<M, NX, NU, NP>(x, u, p, dt);
    discrepancy(
        a.value.iter().chain(&a.state).chain(&a.input).chain(&a.params),
        b.value.iter().chain(&b.state).chain(&b.input).chain(&b.params),
    )
}

/// [`process_discrepancy`] for an observation model.
pub fn observation_discrepancy<O, const NX: usize, const NP: usize, const NZ: usize, const ND: usize>(
    x: &SVector<f64, NX>,
    p: &SVector<f64, NP>,
    data: &SVector<f64, ND>,
) -> f64
where
    O: Observation<NX, NP, NZ, ND>,
{
    let (a, b) = (O::linearise(x, p, data, &[true; NP]), linearise_observation::<O, NX, NP, NZ, ND>(x, p, data));
    discrepancy(a.value.iter().chain(&a.state).chain(&a.params), b.value.iter().chain(&b.state).chain(&b.params))
}

fn discrepancy<'a>(a: impl Iterator<Item = &'a f64>, b: impl Iterator<Item = &'a f64>) -> f64 {
    let mut worst = 0.0_f64;
    for (a, b) in a.zip(b) {
        if !a.is_finite() || !b.is_finite() {
            return f64::NAN;
        }
        worst = worst.max((a - b).abs() / (1.0 + b.abs()));
    }
    worst
}
