//! Discretisation of continuous-time models, dx/dt = g(x, u, p). The integrators are generic over the
//! scalar, so the Jacobian of the discrete map comes out of autodiff through the integrator itself.

use crate::model::ModelScalar;
use nalgebra::SVector;

/// One explicit Euler step: x + dt * g(x).
pub fn euler<D: ModelScalar, const NX: usize>(
    x: &SVector<D, NX>,
    dt: f64,
    g: impl Fn(&SVector<D, NX>) -> SVector<D, NX>,
) -> SVector<D, NX> {
    x + g(x) * D::from(dt)
}

/// One classical fourth-order Runge-Kutta step.
///
/// ```
/// use estimator_core::integrate::rk4;
/// use nalgebra::SVector;
/// // dx/dt = -x from x = 1 over 0.1 s: exp(-0.1) to O(dt^5).
/// let x = rk4(&SVector::<f64, 1>::new(1.0), 0.1, |x| -x);
/// assert!((x[0] - (-0.1f64).exp()).abs() < 1e-7);
/// ```
pub fn rk4<D: ModelScalar, const NX: usize>(
    x: &SVector<D, NX>,
    dt: f64,
    g: impl Fn(&SVector<D, NX>) -> SVector<D, NX>,
) -> SVector<D, NX> {
    let h = D::from(dt);
    let half = D::from(0.5 * dt);
    let k1 = g(x);
    let k2 = g(&(x + k1 * half));
    let k3 = g(&(x + k2 * half));
    let k4 = g(&(x + k3 * h));
    x + (k1 + (k2 + k3) * D::from(2.0) + k4) * (h * D::from(1.0 / 6.0))
}
