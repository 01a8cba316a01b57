//! The update's gain shaped: the trust region on a transformed parameter's update, and the
//! considered components held.

use super::Ekf;
use super::consider::shaped_covariance;
use crate::chart::Slot;
use crate::model::{Filter, Transform};
use crate::scalar::KernelScalar;
use nalgebra::{SMatrix, SVector};

/// How far, in prior sigmas, one update may move a transformed parameter's theta
/// (`Ekf::trusted`). Measured (the `filter_kinds` example, a friction from k0 = 1e-6 +- 0.1 with
/// the unscented filter): 3 sigma left 20 of 50 runs refused, 1 sigma 5, half a sigma none. A
/// consistent update that would move further is only slowed: its covariance is the one of the
/// shorter step.
const TRUST: f64 = 0.5;

impl<F, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize, S>
    Ekf<F, NX, NU, NP, M, N, S>
where
    F: Filter<NX, NU, NP, M, N>,
    S: KernelScalar,
{
    /// How many updates the trust region on a transformed parameter cut back (each would have
    /// moved a `#[positive]` or `#[bounded]` theta by more than half its sigma): nonzero means a
    /// parameter started far from where the data put it, and the filter approached it in
    /// half-sigma steps rather than at once.
    pub fn trust_region_cuts(&self) -> u64 {
        self.trust_cuts
    }

    /// The update's correction and covariance as the filter takes them: considered components
    /// held (their rows of the gain zeroed, [`with_considered`](Self::with_considered)), and the
    /// trust region on a transformed parameter: where the correction K r would move a
    /// `#[positive]` or `#[bounded]` parameter's theta by more than half its prior sigma (a far prior,
    /// where the linearised or sigma-point update is least to be believed: from k0 = 1e-6 one
    /// update took k to 5e19), the gain is scaled by alpha < 1 so that it moves by half a sigma. The
    /// covariance is the one of that gain, exactly: P - alpha (2 - alpha) K S K', with K S K' =
    /// P - P+ of the full gain (the Joseph form of alpha K reduces to it for the optimal K), so
    /// the filter stays consistent with the step it took; with considered components,
    /// [`shaped_covariance`]'s.
    #[inline(always)]
    pub(super) fn trusted(&self, dx: SVector<S, N>, p: SMatrix<S, N, N>) -> (SVector<S, N>, SMatrix<S, N, N>, bool) {
        let considering = self.considering();
        if !considering && F::TRANSFORMS.iter().all(|t| *t == Transform::Identity) {
            return (dx, p, false);
        }
        let holding = considering.then(|| self.holding());
        let dx = holding.as_ref().map_or(dx, |m| m * dx);
        let mut alpha = 1.0_f64;
        for (t, slot) in Self::CHART.slots().iter().enumerate() {
            if let Slot::Plain { index, .. } = *slot
                && Self::transform(index) != Transform::Identity
            {
                let (step, reach) = (dx[t].re().abs(), TRUST * crate::math::sqrt(self.p[(t, t)].re()));
                if step > reach {
                    alpha = alpha.min(reach / step);
                }
            }
        }
        let cut = alpha < 1.0;
        if let Some(m) = holding {
            return (dx * S::from(alpha), shaped_covariance(&self.p, &p, alpha, &m), cut);
        }
        if !cut {
            return (dx, p, false);
        }
        let shrink = S::from(alpha * (2.0 - alpha));
        (dx * S::from(alpha), self.p - (self.p - p) * shrink, true)
    }
}
