//! The unscented filter: sigma points through f and h, on the chart for rotations.

use super::{Ekf, SigmaPoints};
use crate::angle::wrap_angles;
use crate::covariance::{self, symmetrise};
use crate::error::EstimatorError;
use crate::kernel::{Innovation, check_gate, validated_measurement};
use crate::model::{Filter, Model, NamedVector, Observation};
use crate::scalar::{KernelScalar, all_finite};
use crate::validation::check_step;
use core::convert::identity;
use nalgebra::{SMatrix, SVector};

impl<F, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize, S>
    Ekf<F, NX, NU, NP, M, N, S>
where
    F: Filter<NX, NU, NP, M, N>,
    S: KernelScalar,
{
    /// The unscented filter's prediction: the sigma points' mean and spread, then the step's noise
    /// as the extended prediction adds it.
    // Out of line: the extended filter's step stays small enough to inline.
    #[cold]
    #[inline(never)]
    pub(super) fn step_unscented(
        &mut self,
        u: &SVector<f64, NU>,
        dt: f64,
        points: SigmaPoints,
    ) -> Result<(), EstimatorError> {
        check_step(dt, u, &<<F::Model as Model<NX, NU, NP>>::Input as NamedVector<NU>>::NAMES)?;
        let input_factor = self.step_noise.input_factor(dt);
        let jac = self.linearise_step(u, dt, input_factor.is_some());
        let (mean, p) = self.unscented_step(u, dt, points)?;
        self.finish_step(&jac, mean, p, input_factor, dt)
    }
    /// The sigma points' offsets from the mean on the tangent space, +-sqrt(N + lambda) L_i as the
    /// columns of two matrices, with P = L L' (positive semi-definite: a zero-variance direction
    /// gets no spread).
    fn sigma_offsets(
        &self,
        c: f64,
        step: &'static str,
    ) -> Result<(SMatrix<S, N, N>, SMatrix<S, N, N>), EstimatorError> {
        let l = covariance::psd_factor(&self.p).ok_or(EstimatorError::IndefiniteCovariance { step })?;
        let l = l * S::from(crate::math::sqrt(c));
        Ok((l, -l))
    }

    /// The unscented predict without the process noise: the predicted mean and the points' spread
    /// about it.
    // Out of line: the extended filter's step stays small enough to inline.
    #[inline(never)]
    fn unscented_step(
        &self,
        u: &SVector<f64, NU>,
        dt: f64,
        points: SigmaPoints,
    ) -> Result<(SVector<S, M>, SMatrix<S, N, N>), EstimatorError> {
        let (c, wc0, wi) = points.weights(N);
        let (plus, minus) = self.sigma_offsets(c, "predict")?;
        let u = u.map(S::from);
        let f = |d: &SVector<S, N>| {
            let y = self.augmented_process(&self.moved(d), &u, dt, identity);
            if Self::ROTATING { Self::CHART.normalise(&y) } else { y }
        };
        let centre = f(&SVector::zeros());
        // Each point's offset from the centre's image, on the tangent space there.
        let image = |d: &SVector<S, N>| Self::CHART.boxminus(&f(d), &centre);
        let (up, down): (SMatrix<S, N, N>, SMatrix<S, N, N>) = (
            SMatrix::from_columns(&core::array::from_fn::<_, N, _>(|i| image(&plus.column(i).into_owned()))),
            SMatrix::from_columns(&core::array::from_fn::<_, N, _>(|i| image(&minus.column(i).into_owned()))),
        );
        let mean = (up.column_sum() + down.column_sum()) * S::from(wi);
        let mut p = mean * mean.transpose() * S::from(wc0);
        for i in 0..N {
            for d in [up.column(i) - mean, down.column(i) - mean] {
                p += d * d.transpose() * S::from(wi);
            }
        }
        let x = Self::CHART.boxplus(&centre, &mean);
        if !all_finite(x.iter().chain(p.iter())) {
            return Err(EstimatorError::NonFiniteResult { step: "predict", name: F::NAME });
        }
        Ok((x, symmetrise(&p)))
    }

    /// The unscented update: the innovation, ln det S / 2, the correction K r and P - K S K'.
    #[allow(clippy::type_complexity)]
    // Out of line: the extended filter's step stays small enough to inline.
    #[inline(never)]
    pub(super) fn unscented_correction<O, const NZ: usize, const ND: usize>(
        &self,
        z: &O,
        data: &O::Data,
        std: &SVector<S, NZ>,
        gate: Option<f64>,
        points: SigmaPoints,
    ) -> Result<(Innovation<NZ, S>, S, SVector<S, N>, SMatrix<S, N, N>), EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        let observation = O::NAME;
        let (zv, d) = validated_measurement(z, data)?;
        let (c, wc0, wi) = points.weights(N);
        let (plus, minus) = self.sigma_offsets(c, "update")?;
        let h = |offset: &SVector<S, N>| self.augmented_observation::<O, S, NZ, ND>(&self.moved(offset), &d, identity);
        let centre = h(&SVector::zeros());
        // Each point's reading less the centre's, angle outputs wrapped.
        let spread = |offset: &SVector<S, N>| {
            let mut e = h(offset) - centre;
            wrap_angles(&mut e, &O::ANGLES);
            e
        };
        let up: [SVector<S, NZ>; N] = core::array::from_fn(|i| spread(&plus.column(i).into_owned()));
        let down: [SVector<S, NZ>; N] = core::array::from_fn(|i| spread(&minus.column(i).into_owned()));
        let mean = (up.iter().chain(&down).fold(SVector::<S, NZ>::zeros(), |a, e| a + e)) * S::from(wi);
        let mut s = mean * mean.transpose() * S::from(wc0);
        let mut cross = SMatrix::<S, N, NZ>::zeros();
        for i in 0..N {
            for (offset, e) in [(plus.column(i), up[i]), (minus.column(i), down[i])] {
                let e = e - mean;
                s += e * e.transpose() * S::from(wi);
                cross += offset * e.transpose() * S::from(wi);
            }
        }
        for i in 0..NZ {
            s[(i, i)] += std[i] * std[i];
        }
        let s = symmetrise(&s);
        let mut residual = zv.map(S::from) - centre - mean;
        wrap_angles(&mut residual, &O::ANGLES);
        if !all_finite(residual.iter().chain(s.iter()).chain(cross.iter())) {
            return Err(EstimatorError::NonFiniteResult { step: "update", name: observation });
        }
        let chol = s.cholesky().ok_or(EstimatorError::SingularInnovation { observation })?;
        let nis = residual.dot(&chol.solve(&residual));
        let innovation = Innovation { residual, covariance: s, nis };
        check_gate(observation, &innovation, gate)?;
        let half_ln_det = crate::scalar::sum((0..NZ).map(|i| chol.l()[(i, i)].ln()));
        // K = C S^-1, solved: S K' = C'.
        let k = chol.solve(&cross.transpose()).transpose();
        let p = symmetrise(&(self.p - k * s * k.transpose()));
        Ok((innovation, half_ln_det, k * residual, p))
    }
}
