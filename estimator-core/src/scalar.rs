//! The scalar a filter's arithmetic runs in: `f64` for every filter that runs online, and, with
//! `std`, dual numbers of a batch fit's unknowns, so that the fit differentiates the production
//! filter itself rather than a copy of its loop (`offline::batch`). The kernel, the
//! chart, the noise and the filter's step are written once, generic over it; what differs
//! between the scalars is here: how an angle is wrapped, where the model's Jacobians come from,
//! and the repair of a covariance that rounding left indefinite.

use crate::model::{Model, ModelScalar, Observation, ObservationLinearisation, ProcessLinearisation};
use nalgebra::{RealField, SMatrix, SVector};

/// A scalar the filter's step runs in.
pub trait KernelScalar: ModelScalar + RealField + Copy {
    /// The angle wrapped to (-pi, pi]: `f64` exactly as [`crate::wrap_angle`]; a dual number
    /// shifted by its real part's wrap, its derivatives kept (a wrap is a shift by 2 pi k).
    fn wrapped(self) -> Self;

    /// The model's generated step and Jacobians at this scalar: `f64`'s code, or, for dual
    /// numbers, the same code generic over the scalar ([`Model::linearise_process_in`]); `None`
    /// where the model has none, and the filter takes dual numbers through its own equations.
    fn generated_process<Mo, const NX: usize, const NU: usize, const NP: usize>(
        x: &SVector<Self, NX>,
        u: &SVector<f64, NU>,
        p: &SVector<Self, NP>,
        dt: f64,
        input: bool,
        params: &[bool; NP],
    ) -> Option<ProcessLinearisation<NX, NU, NP, Self>>
    where
        Mo: Model<NX, NU, NP>;

    /// The observation's generated h and H at this scalar, as [`generated_process`](Self::generated_process).
    fn generated_observation<O, const NX: usize, const NP: usize, const NZ: usize, const ND: usize>(
        x: &SVector<Self, NX>,
        p: &SVector<Self, NP>,
        data: &SVector<f64, ND>,
        params: &[bool; NP],
    ) -> Option<ObservationLinearisation<NZ, NX, NP, Self>>
    where
        O: Observation<NX, NP, NZ, ND>;

    /// Whether P has a Cholesky factor. For dual numbers, whether their real part has, which is
    /// the same answer (the factor's pivots are the real part's): the derivatives are not carried
    /// through a factor nobody reads.
    fn definite<const N: usize>(p: &SMatrix<Self, N, N>) -> bool;

    /// P with its eigenvalues raised to a small floor (the covariance module's repair), where the
    /// scalar has the decomposition (`f64`); `None` otherwise, and the step is refused.
    fn repaired<const N: usize>(p: &SMatrix<Self, N, N>) -> Option<SMatrix<Self, N, N>>;
}

impl KernelScalar for f64 {
    #[inline(always)]
    fn wrapped(self) -> Self {
        crate::angle::wrap_angle(self)
    }

    #[inline(always)]
    fn generated_process<Mo, const NX: usize, const NU: usize, const NP: usize>(
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        p: &SVector<f64, NP>,
        dt: f64,
        input: bool,
        params: &[bool; NP],
    ) -> Option<ProcessLinearisation<NX, NU, NP>>
    where
        Mo: Model<NX, NU, NP>,
    {
        Some(Mo::linearise_process(x, u, p, dt, input, params))
    }

    #[inline(always)]
    fn generated_observation<O, const NX: usize, const NP: usize, const NZ: usize, const ND: usize>(
        x: &SVector<f64, NX>,
        p: &SVector<f64, NP>,
        data: &SVector<f64, ND>,
        params: &[bool; NP],
    ) -> Option<ObservationLinearisation<NZ, NX, NP>>
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        Some(O::linearise(x, p, data, params))
    }

    #[inline(always)]
    fn definite<const N: usize>(p: &SMatrix<f64, N, N>) -> bool {
        p.cholesky().is_some()
    }

    fn repaired<const N: usize>(p: &SMatrix<f64, N, N>) -> Option<SMatrix<f64, N, N>> {
        Some(crate::covariance::positive_definite(p))
    }
}

/// Dual numbers of `K` unknowns: the batch fit's scalar.
#[cfg(feature = "std")]
impl<const K: usize> KernelScalar for num_dual::DualSVec64<K> {
    fn wrapped(self) -> Self {
        let re = self.re;
        let shift = crate::angle::wrap_angle(re) - re;
        if shift == 0.0 { self } else { self + Self::from(shift) }
    }

    fn generated_process<Mo, const NX: usize, const NU: usize, const NP: usize>(
        x: &SVector<Self, NX>,
        u: &SVector<f64, NU>,
        p: &SVector<Self, NP>,
        dt: f64,
        input: bool,
        params: &[bool; NP],
    ) -> Option<ProcessLinearisation<NX, NU, NP, Self>>
    where
        Mo: Model<NX, NU, NP>,
    {
        Mo::linearise_process_in(x, u, p, dt, input, params)
    }

    fn generated_observation<O, const NX: usize, const NP: usize, const NZ: usize, const ND: usize>(
        x: &SVector<Self, NX>,
        p: &SVector<Self, NP>,
        data: &SVector<f64, ND>,
        params: &[bool; NP],
    ) -> Option<ObservationLinearisation<NZ, NX, NP, Self>>
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        O::linearise_in(x, p, data, params)
    }

    fn definite<const N: usize>(p: &SMatrix<Self, N, N>) -> bool {
        p.map(|v| v.re).cholesky().is_some()
    }

    fn repaired<const N: usize>(_: &SMatrix<Self, N, N>) -> Option<SMatrix<Self, N, N>> {
        None
    }
}

/// The sum of `terms` as `f64`'s `Sum` computes it (from -0.0, in order), in any scalar.
#[inline(always)]
pub(crate) fn sum<S: KernelScalar>(terms: impl Iterator<Item = S>) -> S {
    terms.fold(-S::zero(), |acc, t| acc + t)
}

/// Whether every value's real part is finite: the one check of a step's result, in every filter
/// kind. Folded without an early exit, so that the check of a whole P on every step compiles to
/// straight-line compares (an `all` that stops at the first failure is not vectorised: the bias
/// step's guard took 139 instructions a call with it, 131 with this).
#[inline(always)]
pub(crate) fn all_finite<'a, S: KernelScalar + 'a>(values: impl Iterator<Item = &'a S>) -> bool {
    values.fold(true, |ok, a| ok & a.re().is_finite())
}
