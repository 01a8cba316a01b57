//! Consider components (the Schmidt-Kalman filter): tangent components whose uncertainty the
//! filter carries, in P and in every other component's gain, but that no update moves. Where
//! the data cannot see a direction, an EKF linearised at its moving estimate still learns it from
//! its own Jacobians (a level platform's vertical gyro bias: errors of 2.4 sigma RMS); a
//! considered component keeps its prior's sigma, which the data never claimed to reduce. PX4's
//! EKF2 inhibits states the same way (their gains set to zero).

use super::Ekf;
use crate::error::EstimatorError;
use crate::model::{Filter, NamedVector};
use crate::scalar::KernelScalar;
use nalgebra::SMatrix;

impl<F, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize, S>
    Ekf<F, NX, NU, NP, M, N, S>
where
    F: Filter<NX, NU, NP, M, N>,
    S: KernelScalar,
{
    /// The filter, with the tangent components `names` considered from now on (replacing any
    /// considered before; none by default): every kind's update leaves them and their variances
    /// as they were, and moves the other components with the gain that is optimal given that
    /// (Schmidt's), so P stays the covariance of the filter's actual error. The predict still
    /// propagates them, with their noise. Name a rotation's axis by its tangent name (`q_z`, about
    /// the body's z axis). Returns [`EstimatorError::UnknownComponent`] for a name that is not a
    /// tangent component of the filter.
    pub fn with_considered(mut self, names: &[&'static str]) -> Result<Self, EstimatorError> {
        let all = <F::Tangent as NamedVector<N>>::NAMES;
        let mut considered = [false; N];
        for &name in names {
            let t = all.iter().position(|&n| n == name);
            let t = t.ok_or(EstimatorError::UnknownComponent { filter: F::NAME, name })?;
            considered[t] = true;
        }
        self.considered = considered;
        Ok(self)
    }

    /// Which tangent components are considered ([`with_considered`](Self::with_considered)), in
    /// the tangent's order.
    pub fn considered(&self) -> [bool; N] {
        self.considered
    }
}

/// The covariance after the gain alpha M K, where M zeroes the considered components' rows and K
/// is the gain the update computed, given P and that gain's P+: P - alpha (M D + D M) + alpha^2 M
/// D M, with D = P - P+. This is the Joseph form of alpha M K for any K that is optimal for its
/// linearisation or sigma points (then K H P = K S K' = D), so it needs no K: every kind's update
/// shares it. With nothing considered it is P - alpha (2 - alpha) D; at alpha = 1, the
/// considered block keeps P's, the cross-blocks take the full update's, the rest the full P+.
pub(super) fn shaped_covariance<S: KernelScalar, const N: usize>(
    p: &SMatrix<S, N, N>,
    full: &SMatrix<S, N, N>,
    alpha: f64,
    considered: &[bool; N],
) -> SMatrix<S, N, N> {
    let d = p - full;
    let mut md = d;
    for (t, &c) in considered.iter().enumerate() {
        if c {
            md.row_mut(t).fill(S::zero());
        }
    }
    let mut mdm = md;
    for (t, &c) in considered.iter().enumerate() {
        if c {
            mdm.column_mut(t).fill(S::zero());
        }
    }
    let a = S::from(alpha);
    let out = p - (md + md.transpose()) * a + mdm * (a * a);
    crate::covariance::symmetrise(&out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, SMatrix, SVector};

    /// Against the Joseph form of the gain alpha M K itself, for a random P, H and R: every mask
    /// over four components and alpha 1, 0.3 and 0 (P unchanged).
    #[test]
    fn the_shaped_covariance_is_the_joseph_form_of_the_shaped_gain() {
        #[rustfmt::skip]
        let a = SMatrix::<f64, 4, 4>::new(
            1.0, 0.2, -0.3, 0.5,
            0.0, 0.8, 0.4, -0.1,
            0.3, 0.0, 1.2, 0.2,
            -0.2, 0.6, 0.0, 0.9,
        );
        let p = a * a.transpose() + SMatrix::<f64, 4, 4>::identity() * 0.1;
        let h = SMatrix::<f64, 2, 4>::new(1.0, 0.5, 0.0, -0.3, 0.0, 0.2, 1.0, 0.7);
        let r = Matrix2::new(0.3, 0.05, 0.05, 0.2);
        let s = h * p * h.transpose() + r;
        let k = p * h.transpose() * s.try_inverse().expect("invertible");
        let joseph = |k: &SMatrix<f64, 4, 2>| {
            let i_kh = SMatrix::<f64, 4, 4>::identity() - k * h;
            i_kh * p * i_kh.transpose() + k * r * k.transpose()
        };
        let full = joseph(&k);
        for bits in 0..16_u32 {
            let considered: [bool; 4] = core::array::from_fn(|t| bits >> t & 1 == 1);
            let m =
                SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from_fn(|t, _| if considered[t] { 0.0 } else { 1.0 }));
            for alpha in [1.0, 0.3, 0.0] {
                let expected = joseph(&(m * k * alpha));
                let shaped = shaped_covariance(&p, &full, alpha, &considered);
                assert!((shaped - expected).norm() < 1e-12, "{considered:?} alpha {alpha}:\n{shaped}\n{expected}");
                assert_eq!(shaped, shaped.transpose());
            }
        }
    }
}
