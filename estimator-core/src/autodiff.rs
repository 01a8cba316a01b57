//! Jacobians by forward-mode dual numbers (num-dual), at run time: the fallback a model chooses
//! with `#[jacobians(autodiff)]`, and the independent check of the symbolic Jacobians that
//! `model!` generates.

use crate::model::{Model, Observation, ObservationLinearisation, ProcessLinearisation};
use nalgebra::{SMatrix, SVector};
use num_dual::{Derivative, DualSVec64, DualVec, jacobian};

/// A constant for a pass of `K` dual directions: its derivative is an explicit zero, not
/// num-dual's `None`. The stiff motor at rest (`models::motor`) ran its input pass (one direction,
/// every other operand constant) 1.8x slower without flush-to-zero than with it, although every
/// value and derivative of the pass is a normal number: the subnormals are in what the compiler
/// reads branch-free from `None`'s uninitialised payload and then discards. Explicit zeros leave
/// nothing uninitialised to read.
pub(crate) fn constant<const K: usize>(value: f64) -> DualSVec64<K> {
    DualVec::new(value, Derivative::some(SVector::zeros()))
}

/// [`constant`] over any scalar: a value of `T` (itself `f64`, or dual numbers of a batch fit's
/// unknowns) as a constant of a pass of `K` directions nested over it.
pub(crate) fn constant_of<T: crate::KernelScalar, const K: usize>(value: T) -> DualVec<T, nalgebra::Const<K>> {
    DualVec::new(value, Derivative::some(SVector::zeros()))
}

/// f and its Jacobians by x, by u if `input`, and by the parameters marked in `params` (the
/// others' columns are left zero), each by one pass of dual numbers through the model.
pub fn linearise_process<M, const NX: usize, const NU: usize, const NP: usize>(
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    p: &SVector<f64, NP>,
    dt: f64,
    input: bool,
    params: &[bool; NP],
) -> ProcessLinearisation<NX, NU, NP>
where
    M: Model<NX, NU, NP>,
{
    let (value, state) =
        jacobian(|x: SVector<DualSVec64<NX>, NX>| M::process(&x, &u.map(constant), &p.map(constant), dt), x);
    let input = if input {
        jacobian(|u: SVector<DualSVec64<NU>, NU>| M::process(&x.map(constant), &u, &p.map(constant), dt), u).1
    } else {
        SMatrix::zeros()
    };
    let params = if params.contains(&true) {
        let (x, u) = (x.map(constant), u.map(constant));
        marked_columns(jacobian(|p: SVector<DualSVec64<NP>, NP>| M::process(&x, &u, &p, dt), p).1, params)
    } else {
        SMatrix::zeros()
    };
    ProcessLinearisation { value, state, input, params }
}

/// h and its Jacobians by x and by the parameters marked in `params`, each by one pass of dual
/// numbers through the observation.
pub fn linearise_observation<O, const NX: usize, const NP: usize, const NZ: usize, const ND: usize>(
    x: &SVector<f64, NX>,
    p: &SVector<f64, NP>,
    data: &SVector<f64, ND>,
    params: &[bool; NP],
) -> ObservationLinearisation<NZ, NX, NP>
where
    O: Observation<NX, NP, NZ, ND>,
{
    let (value, state) = jacobian(|x: SVector<DualSVec64<NX>, NX>| O::observe(&x, &p.map(constant), data), x);
    let params = if params.contains(&true) {
        let x = x.map(constant);
        marked_columns(jacobian(|p: SVector<DualSVec64<NP>, NP>| O::observe(&x, &p, data), p).1, params)
    } else {
        SMatrix::zeros()
    };
    ObservationLinearisation { value, state, params }
}

/// `m` with the columns of the parameters not marked set to zero, as the generated code leaves them.
fn marked_columns<const R: usize, const NP: usize>(
    mut m: SMatrix<f64, R, NP>,
    marked: &[bool; NP],
) -> SMatrix<f64, R, NP> {
    for k in (0..NP).filter(|&k| !marked[k]) {
        m.column_mut(k).fill(0.0);
    }
    m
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
    let b = linearise_process::<M, NX, NU, NP>(x, u, p, dt, true, &[true; NP]);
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
    let (a, b) =
        (O::linearise(x, p, data, &[true; NP]), linearise_observation::<O, NX, NP, NZ, ND>(x, p, data, &[true; NP]));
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

#[cfg(test)]
mod tests {
    use super::discrepancy;

    /// max |a - b| / (1 + |b|) over the entries, by hand; NaN as soon as either side is not finite.
    #[test]
    fn the_discrepancy_is_the_largest_relative_difference() {
        let (a, b) = ([1.0, 2.0, -3.0], [1.5, 2.0, -2.0]);
        // 0.5 / 2.5 = 0.2 and 1 / 3 = 0.333...
        assert_eq!(discrepancy(a.iter(), b.iter()), 1.0 / 3.0);
        assert_eq!(discrepancy(b.iter(), b.iter()), 0.0);
        for bad in [f64::NAN, f64::INFINITY] {
            assert!(discrepancy([1.0, bad].iter(), [1.0, 2.0].iter()).is_nan());
            assert!(discrepancy([1.0, 2.0].iter(), [1.0, bad].iter()).is_nan());
        }
    }
}
