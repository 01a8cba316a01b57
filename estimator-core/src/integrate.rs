//! Discretisation of continuous-time models, dx/dt = g(x, u, p). The integrators are generic over the
//! scalar, so the Jacobian of the discrete map comes out of autodiff through the integrator itself.

use crate::model::{ModelScalar, ProcessLinearisation};
use nalgebra::{SMatrix, SVector};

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

/// One Euler step and its Jacobians, from the derivative g and its Jacobians at x:
/// x + dt g, with J = I + dt G_x, Ju = dt G_u, Jp = dt G_p. `input` and `params` say which
/// blocks `g` filled, as for [`rk4_linearised`]; scaling the others' zeros costs as little as
/// skipping them.
pub fn euler_linearised<S: crate::KernelScalar, const NX: usize, const NU: usize, const NP: usize>(
    x: &SVector<S, NX>,
    dt: f64,
    _input: bool,
    _params: &[bool; NP],
    g: impl Fn(&SVector<S, NX>) -> ProcessLinearisation<NX, NU, NP, S>,
) -> ProcessLinearisation<NX, NU, NP, S> {
    let l = g(x);
    let dt = S::from(dt);
    ProcessLinearisation {
        value: x + l.value * dt,
        state: SMatrix::identity() + l.state * dt,
        input: l.input * dt,
        params: l.params * dt,
    }
}

/// One RK4 step and its Jacobians: the stages' Jacobians G (from `g`, symbolic) composed by the
/// chain rule, dk_s/dw = G_x(z_s) dz_s/dw + G_w(z_s) with z_s the stage's state. Only the
/// blocks asked for are composed: Ju if `input`, and the columns of Jp marked in `params` (the
/// parameters the filter estimates); the others stay zero. The value is computed in the same
/// order as [`rk4`], so it equals the generic step's bit for bit.
pub fn rk4_linearised<S: crate::KernelScalar, const NX: usize, const NU: usize, const NP: usize>(
    x: &SVector<S, NX>,
    dt: f64,
    input: bool,
    params: &[bool; NP],
    g: impl Fn(&SVector<S, NX>) -> ProcessLinearisation<NX, NU, NP, S>,
) -> ProcessLinearisation<NX, NU, NP, S> {
    let (h, half) = (S::from(dt), S::from(0.5 * dt));
    let eye = SMatrix::<S, NX, NX>::identity();
    let wanted = || (0..NP).filter(|&j| params[j]);
    // A stage from the previous one's slope k and its derivatives, stepped by `by`.
    let stage = |prev: &ProcessLinearisation<NX, NU, NP, S>, by: S| {
        let mut l = g(&(x + prev.value * by));
        let gx = l.state;
        l.state = gx * (eye + prev.state * by);
        if input {
            l.input += gx * (prev.input * by);
        }
        for j in wanted() {
            let column = gx * (prev.params.column(j) * by) + l.params.column(j);
            l.params.set_column(j, &column);
        }
        l
    };
    let k1 = g(x);
    let k2 = stage(&k1, half);
    let k3 = stage(&k2, half);
    let k4 = stage(&k3, h);
    let (two, w) = (S::from(2.0), h * S::from(1.0 / 6.0));
    let mut out = ProcessLinearisation {
        value: x + (k1.value + (k2.value + k3.value) * two + k4.value) * w,
        state: eye + (k1.state + (k2.state + k3.state) * two + k4.state) * w,
        input: SMatrix::zeros(),
        params: SMatrix::zeros(),
    };
    if input {
        out.input = (k1.input + (k2.input + k3.input) * two + k4.input) * w;
    }
    for j in wanted() {
        let column =
            (k1.params.column(j) + (k2.params.column(j) + k3.params.column(j)) * two + k4.params.column(j)) * w;
        out.params.set_column(j, &column);
    }
    out
}
