//! Consider components (the Schmidt-Kalman filter): tangent components whose uncertainty the
//! filter carries, in P and in every other component's gain, but that no update moves. Where
//! the data cannot see a direction, an EKF linearised at its moving estimate still learns it from
//! its own Jacobians (a level platform's vertical gyro bias: errors of 2.4 sigma RMS); a
//! considered component keeps its prior's sigma, which the data never claimed to reduce. PX4's
//! EKF2 inhibits states the same way (their gains set to zero).

use super::Ekf;
use crate::chart::Slot;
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
    /// propagates them, with their noise. A rotation's tangent names (`q_x`, `q_y`, `q_z`) are
    /// turns about the body's axes; [`with_considered_world`](Self::with_considered_world) holds
    /// turns about the world's. The names are the filter's tangent components, the fields of its
    /// `Tangent` (as [`std`](crate::KalmanFilter::std) gives them): the states, the estimated
    /// parameters, a rotation's three axes. A name read at run time can be matched against
    /// [`NamedVector::NAMES`] of the tangent, which are `'static`.
    /// Returns [`EstimatorError::UnknownComponent`] for a name that is not a tangent component of
    /// the filter.
    pub fn with_considered(mut self, names: &[&'static str]) -> Result<Self, EstimatorError> {
        self.considered = Self::named(names, false)?;
        Ok(self)
    }

    /// The filter, holding the turns about the world's axes that `names` give by a rotation's
    /// tangent names (`q_z`: the turn about the world's z axis, a yaw when z is up), replacing any
    /// held before: no update turns the rotation about them, wherever the estimate points the
    /// body. This is the direction gravity can never see, whatever the tilt (a body axis is it only
    /// while the platform is level). Returns [`EstimatorError::UnknownComponent`] for a name that
    /// is not a tangent component, [`EstimatorError::NotARotationAxis`] for one that is not a
    /// rotation's.
    pub fn with_considered_world(mut self, names: &[&'static str]) -> Result<Self, EstimatorError> {
        self.considered_world = Self::named(names, true)?;
        Ok(self)
    }

    /// Which tangent components are considered ([`with_considered`](Self::with_considered)), in
    /// the tangent's order.
    pub fn considered(&self) -> [bool; N] {
        self.considered
    }

    /// Which world axes are held ([`with_considered_world`](Self::with_considered_world)), by the
    /// rotation's tangent slots.
    pub fn considered_world(&self) -> [bool; N] {
        self.considered_world
    }

    /// The mask of `names` over the tangent; with `rotations`, each must be a rotation's axis.
    fn named(names: &[&'static str], rotations: bool) -> Result<[bool; N], EstimatorError> {
        let all = <F::Tangent as NamedVector<N>>::NAMES;
        let mut mask = [false; N];
        for &name in names {
            let filter = F::NAME;
            let t = all.iter().position(|&n| n == name).ok_or(EstimatorError::UnknownComponent { filter, name })?;
            if rotations && !matches!(Self::CHART.slots()[t], Slot::Rotation { .. }) {
                return Err(EstimatorError::NotARotationAxis { filter, name });
            }
            mask[t] = true;
        }
        Ok(mask)
    }

    /// Whether anything is considered.
    #[inline(always)]
    pub(super) fn considering(&self) -> bool {
        crate::chart::Chart::<M, N>::holds_any(&self.considered, &self.considered_world)
    }

    /// The projection that holds the considered directions at the current estimate
    /// ([`Chart::holding`](crate::chart::Chart::holding)), from the real parts: the batch fit does not differentiate it.
    pub(super) fn holding(&self) -> SMatrix<S, N, N> {
        let x = self.x.map(|a| a.re());
        Self::CHART.holding(&self.considered, &self.considered_world, &x).map(S::from)
    }
}

/// The covariance after the gain alpha M K, where M is the symmetric projection that holds the
/// considered directions ([`Ekf::holding`]) and K the gain the update computed, given P and that
/// gain's P+: P - alpha (M D + D M) + alpha^2 M D M, with D = P - P+. This is the Joseph form of
/// alpha M K for any K that is optimal for its linearisation or sigma points (then K H P = K S K'
/// = D), so it needs no K: every kind's update shares it. With nothing considered it is P - alpha
/// (2 - alpha) D; at alpha = 1 with components considered, their block keeps P's, the
/// cross-blocks take the full update's, the rest the full P+ (Schmidt's filter).
pub(super) fn shaped_covariance<S: KernelScalar, const N: usize>(
    p: &SMatrix<S, N, N>,
    full: &SMatrix<S, N, N>,
    alpha: f64,
    m: &SMatrix<S, N, N>,
) -> SMatrix<S, N, N> {
    let d = p - full;
    let md = m * d;
    let a = S::from(alpha);
    let out = p - (md + md.transpose()) * a + md * m.transpose() * (a * a);
    crate::covariance::symmetrise(&out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, SMatrix, SVector};

    /// Against the Joseph form of the gain alpha M K itself, for a random P, H and R: every mask
    /// over four components at alpha 1, 0.3 and 0 (P unchanged), and the projection off a
    /// direction that is no axis.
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
        let w = SVector::<f64, 4>::new(0.3, -0.5, 0.8, 0.1).normalize();
        for bits in 0..16_u32 {
            let held: [bool; 4] = core::array::from_fn(|t| bits >> t & 1 == 1);
            let m = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::from_fn(|t, _| if held[t] { 0.0 } else { 1.0 }));
            let off_w = SMatrix::<f64, 4, 4>::identity() - w * w.transpose();
            for (m, alpha) in [(m, 1.0), (m, 0.3), (m, 0.0), (off_w, 1.0), (off_w, 0.6)] {
                let expected = joseph(&(m * k * alpha));
                let shaped = shaped_covariance(&p, &full, alpha, &m);
                assert!((shaped - expected).norm() < 1e-12, "{held:?} alpha {alpha}:\n{shaped}\n{expected}");
                assert_eq!(shaped, shaped.transpose());
            }
        }
    }
}
