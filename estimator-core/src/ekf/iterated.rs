//! The iterated update: Gauss-Newton on the update's cost, with a backtracking line search.

use super::Ekf;
use crate::kernel::Linearised;
use crate::model::{Filter, Observation};
use crate::scalar::KernelScalar;
use nalgebra::{SMatrix, SVector};

impl<F, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize, S>
    Ekf<F, NX, NU, NP, M, N, S>
where
    F: Filter<NX, NU, NP, M, N>,
    S: KernelScalar,
{
    /// The iterated update's Gauss-Newton iterations from the first linearisation: the correction
    /// e of the mean at the last accepted iterate, and P corrected with H there. Changes nothing.
    // Out of line: the extended filter's step stays small enough to inline.
    #[inline(never)]
    pub(super) fn iterate<O, const NZ: usize, const ND: usize>(
        &self,
        z: &O,
        data: &O::Data,
        std: &SVector<S, NZ>,
        first: Linearised<N, NZ, S>,
        max_iterations: u32,
        tolerance: f64,
    ) -> (SVector<S, N>, SMatrix<S, N, N>)
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        // P is positive definite after every committed step; without a factor, the extended update.
        let Some(prior) = self.p.cholesky() else {
            return first.correction(&self.p);
        };
        let sigma = self.p.diagonal().map(|v| crate::math::sqrt(v.re()));
        let cost = |e: &SVector<S, N>, at: &Linearised<N, NZ, S>| (e.dot(&prior.solve(e)) + at.measurement_cost()).re();
        let mut e = SVector::<S, N>::zeros();
        let mut best = cost(&e, &first);
        let mut last = first;
        let mut at = self.clone();
        for _ in 0..max_iterations {
            let step = last.target_about(&e) - e;
            let mut accepted = None;
            let mut alpha = 1.0;
            for _ in 0..12 {
                let trial = e + step * S::from(alpha);
                at.x = self.moved(&trial);
                // A trial where h is not finite counts as a cost that did not fall.
                if let Ok(l) = at.linearise(z, data, std) {
                    let c = cost(&trial, &l);
                    if c < best {
                        accepted = Some((trial, l, c));
                        break;
                    }
                }
                alpha *= 0.5;
            }
            let Some((trial, l, c)) = accepted else { break };
            let moved = (0..N).map(|i| (trial[i] - e[i]).re().abs() / sigma[i]).fold(0.0, f64::max);
            (e, last, best) = (trial, l, c);
            if moved <= tolerance {
                break;
            }
        }
        (e, last.correction(&self.p).1)
    }
}
