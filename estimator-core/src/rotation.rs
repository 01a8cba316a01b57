//! Unit quaternions as states, and the chart between a filter's mean (quaternions held whole, four
//! components each) and its covariance (three tangent components each).
//!
//! Conventions: Hamilton quaternions [w, x, y, z], q maps body vectors to the world, and the error
//! is local (right): q = q_hat (x) Exp(delta), delta the rotation vector about the body axes \[rad\].
//! This is the multiplicative EKF of Markley and the error-state filter of Sola ("Quaternion
//! kinematics for the error-state Kalman filter", 2017), written as the boxplus method of Hertzberg
//! et al. (2013): the model's own Jacobians, in quaternion components, are composed with the
//! derivatives of the chart, so they come from the same generated code as every other model's.

use crate::scalar::KernelScalar;
use nalgebra::{ComplexField, RealField, SMatrix, Vector3, Vector4};

/// q (x) p, the Hamilton product.
pub fn multiply<S: KernelScalar>(q: &Vector4<S>, p: &Vector4<S>) -> Vector4<S> {
    Vector4::new(
        q[0] * p[0] - q[1] * p[1] - q[2] * p[2] - q[3] * p[3],
        q[0] * p[1] + q[1] * p[0] + q[2] * p[3] - q[3] * p[2],
        q[0] * p[2] - q[1] * p[3] + q[2] * p[0] + q[3] * p[1],
        q[0] * p[3] + q[1] * p[2] - q[2] * p[1] + q[3] * p[0],
    )
}

/// The conjugate, the inverse of a unit quaternion.
pub fn conjugate<S: KernelScalar>(q: &Vector4<S>) -> Vector4<S> {
    Vector4::new(q[0], -q[1], -q[2], -q[3])
}

/// Exp(theta): the unit quaternion of the rotation vector theta \[rad\].
pub fn exp<S: KernelScalar>(theta: &Vector3<S>) -> Vector4<S> {
    let angle = theta.norm();
    let half = S::from(0.5) * angle;
    // sin(a / 2) / a by its series below 1e-4 rad, where the quotient loses digits.
    let k =
        if angle.re() < 1e-4 { S::from(0.5) - angle * angle / S::from(48.0) } else { ComplexField::sin(half) / angle };
    Vector4::new(ComplexField::cos(half), k * theta[0], k * theta[1], k * theta[2])
}

/// Log(q): the rotation vector of a unit quaternion, of the shorter of the two ways (angle <= pi).
pub fn log<S: KernelScalar>(q: &Vector4<S>) -> Vector3<S> {
    // q and -q are one rotation: take the one with w >= 0.
    let q = if q[0].re() < 0.0 { -q } else { *q };
    let v = Vector3::new(q[1], q[2], q[3]);
    let s = v.norm();
    // angle = 2 atan2(s, w); angle / s by its series where s is small.
    let two = S::from(2.0);
    let k = if s.re() < 1e-8 { two / q[0] } else { two * RealField::atan2(s, q[0]) / s };
    v * k
}

/// Xi(q), 4 x 3: q (x) [0; v] = Xi(q) v. For a unit q, Xi' Xi = I and Xi' q = 0.
pub fn xi<S: KernelScalar>(q: &Vector4<S>) -> SMatrix<S, 4, 3> {
    SMatrix::<S, 4, 3>::new(-q[1], -q[2], -q[3], q[0], -q[3], q[2], q[3], q[0], -q[1], -q[2], q[1], q[0])
}

/// Jr(theta) of SO(3): Exp(theta + s) = Exp(theta) Exp(Jr(theta) s) to first order in s.
pub fn right_jacobian<S: KernelScalar>(theta: &Vector3<S>) -> nalgebra::Matrix3<S> {
    let a2 = theta.norm_squared();
    let a = ComplexField::sqrt(a2);
    let c = S::from;
    // The two coefficients by their series below 1e-3 rad, where they cancel.
    let (c1, c2) = if a.re() < 1e-3 {
        (c(0.5) - a2 / c(24.0), c(1.0 / 6.0) - a2 / c(120.0))
    } else {
        ((c(1.0) - ComplexField::cos(a)) / a2, (a - ComplexField::sin(a)) / (a2 * a))
    };
    let k = theta.cross_matrix();
    nalgebra::Matrix3::identity() - k * c1 + k * k * c2
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use nalgebra::{Quaternion, UnitQuaternion};

    pub(crate) fn random(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }

    pub(crate) fn unit(seed: &mut u64) -> Vector4<f64> {
        let q = Vector4::from_fn(|_, _| random(seed));
        q / q.norm()
    }

    pub(crate) fn nalgebra_of(q: &Vector4<f64>) -> UnitQuaternion<f64> {
        UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
    }

    /// The product, Exp and Log against nalgebra's UnitQuaternion (which stores [x, y, z, w]).
    #[test]
    fn quaternion_algebra_agrees_with_nalgebra() {
        let mut seed = 11;
        for _ in 0..200 {
            let (q, p) = (unit(&mut seed), unit(&mut seed));
            let ours = multiply(&q, &p);
            let theirs = nalgebra_of(&q) * nalgebra_of(&p);
            let theirs = Vector4::new(theirs.w, theirs.i, theirs.j, theirs.k);
            assert!((ours - theirs).norm() < 1e-15, "{ours} vs {theirs}");
            // Rotation vectors shorter than pi (Log's range: |theta| < 2.95), and of 1e-6 rad for the series.
            for scale in [3.4, 2e-6] {
                let theta = Vector3::from_fn(|_, _| random(&mut seed) * scale);
                let ours = exp(&theta);
                let theirs = UnitQuaternion::from_scaled_axis(theta);
                assert!((ours - Vector4::new(theirs.w, theirs.i, theirs.j, theirs.k)).norm() < 1e-15);
                assert!((log(&ours) - theta).norm() < 1e-14 * theta.norm().max(1.0), "log(exp({theta}))");
            }
            // Near the series' switch (1e-4 rad for Exp, a sine of 1e-8 for Log) and below it, to
            // 1e-14 of the rotation itself.
            for angle in [9.9e-5, 1.01e-4, 3e-5, 1.5e-8, 1e-9] {
                let axis = Vector3::from_fn(|_, _| random(&mut seed)).normalize();
                let theta = axis * angle;
                let ours = exp(&theta);
                let theirs = UnitQuaternion::from_scaled_axis(theta);
                let v = Vector3::new(ours[1], ours[2], ours[3]);
                assert!((v - theirs.imag()).norm() < 1e-14 * angle, "Exp at {angle}");
                assert!((log(&ours) - theta).norm() < 1e-14 * angle, "Log at {angle}");
            }
            // Log takes the shorter way: -q is the same rotation.
            assert!((log(&-q) - nalgebra_of(&q).scaled_axis()).norm() < 1e-13);
            // Xi(q) v is q (x) [0; v], and Xi is orthonormal with q in its left null space.
            let v = Vector3::from_fn(|_, _| random(&mut seed));
            assert!((xi(&q) * v - multiply(&q, &Vector4::new(0.0, v[0], v[1], v[2]))).norm() < 1e-15);
            assert!((xi(&q).transpose() * xi(&q) - nalgebra::Matrix3::identity()).norm() < 1e-15);
            assert!((xi(&q).transpose() * q).norm() < 1e-15);
        }
    }

    /// Jr against its coefficients computed without cancellation, 2 sin^2(a / 2) / a^2 and a series
    /// of (a - sin a) / a^3, on both sides of the switch to the series at 1e-3 rad.
    #[test]
    fn the_right_jacobian_agrees_with_its_coefficients_on_both_sides_of_the_series() {
        let mut seed = 21;
        for angle in [0.0, 1e-9, 1e-6, 5e-4, 9.9e-4, 1.01e-3, 0.05, 1.0, 3.0] {
            let axis = Vector3::from_fn(|_, _| random(&mut seed)).normalize();
            let theta = axis * angle;
            let c1 = if angle == 0.0 { 0.5 } else { 2.0 * (0.5 * angle).sin().powi(2) / (angle * angle) };
            let a2 = angle * angle;
            // (a - sin a) / a^3 = 1/6 - a^2/120 + a^4/5040 - a^6/362880 + ...; in closed form from 0.05 on.
            let c2 = if angle < 0.05 {
                1.0 / 6.0 - a2 / 120.0 + a2 * a2 / 5040.0 - a2 * a2 * a2 / 362880.0
            } else {
                (angle - angle.sin()) / (a2 * angle)
            };
            let k = theta.cross_matrix();
            let expected = nalgebra::Matrix3::identity() - k * c1 + k * k * c2;
            // Above the switch the code's closed form loses 1e-16 / a^2 of c1 to cancellation.
            let tolerance = if angle < 1e-3 { 1e-16 } else { 1e-16 / a2 * angle + 1e-15 };
            assert!((right_jacobian(&theta) - expected).norm() < tolerance, "at {angle}");
        }
    }
}
