//! Unit quaternions as states, and the chart between a filter's mean (quaternions held whole, four
//! components each) and its covariance (three tangent components each).
//!
//! Conventions: Hamilton quaternions [w, x, y, z], q maps body vectors to the world, and the error
//! is local (right): q = q_hat (x) Exp(delta), delta the rotation vector about the body axes [rad].
//! This is the multiplicative EKF of Markley and the error-state filter of Sola ("Quaternion
//! kinematics for the error-state Kalman filter", 2017), written as the boxplus method of Hertzberg
//! et al. (2013): the model's own Jacobians, in quaternion components, are composed with the
//! derivatives of the chart, so they come from the same generated code as every other model's.

use nalgebra::{SMatrix, SVector, Vector3, Vector4};

/// q (x) p, the Hamilton product.
pub fn multiply(q: &Vector4<f64>, p: &Vector4<f64>) -> Vector4<f64> {
    Vector4::new(
        q[0] * p[0] - q[1] * p[1] - q[2] * p[2] - q[3] * p[3],
        q[0] * p[1] + q[1] * p[0] + q[2] * p[3] - q[3] * p[2],
        q[0] * p[2] - q[1] * p[3] + q[2] * p[0] + q[3] * p[1],
        q[0] * p[3] + q[1] * p[2] - q[2] * p[1] + q[3] * p[0],
    )
}

/// The conjugate, the inverse of a unit quaternion.
pub fn conjugate(q: &Vector4<f64>) -> Vector4<f64> {
    Vector4::new(q[0], -q[1], -q[2], -q[3])
}

/// Exp(theta): the unit quaternion of the rotation vector theta [rad].
pub fn exp(theta: &Vector3<f64>) -> Vector4<f64> {
    let angle = theta.norm();
    let half = 0.5 * angle;
    // sin(a / 2) / a by its series below 1e-4 rad, where the quotient loses digits.
    let k = if angle < 1e-4 { 0.5 - angle * angle / 48.0 } else { crate::math::sin(half) / angle };
    Vector4::new(crate::math::cos(half), k * theta[0], k * theta[1], k * theta[2])
}

/// Log(q): the rotation vector of a unit quaternion, of the shorter of the two ways (angle <= pi).
pub fn log(q: &Vector4<f64>) -> Vector3<f64> {
    // q and -q are one rotation: take the one with w >= 0.
    let q = if q[0] < 0.0 { -q } else { *q };
    let v = Vector3::new(q[1], q[2], q[3]);
    let s = v.norm();
    // angle = 2 atan2(s, w); angle / s by its series where s is small.
    let k = if s < 1e-8 { 2.0 / q[0] } else { 2.0 * crate::math::atan2(s, q[0]) / s };
    v * k
}

/// Xi(q), 4 x 3: q (x) [0; v] = Xi(q) v. For a unit q, Xi' Xi = I and Xi' q = 0.
pub fn xi(q: &Vector4<f64>) -> SMatrix<f64, 4, 3> {
    SMatrix::<f64, 4, 3>::new(-q[1], -q[2], -q[3], q[0], -q[3], q[2], q[3], q[0], -q[1], -q[2], q[1], q[0])
}

/// One component of the tangent space: a component held as it is, or an axis of a rotation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Slot {
    /// The mean's component `index`, added to as a vector.
    Plain { index: usize },
    /// Axis `axis` of the rotation whose quaternion starts at the mean's component `start`.
    Rotation { start: usize, axis: usize },
}

/// The chart of a mean of `M` components, `rotations` of them quaternions (the indices of their w
/// components), onto a tangent space of `N` = `M` - 1 per rotation.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Chart<const M: usize, const N: usize> {
    slots: [Slot; N],
}

impl<const M: usize, const N: usize> Chart<M, N> {
    /// The layout: the mean's components in order, each quaternion's four replaced by three axes.
    /// The macro checks that the quaternions do not overlap and that N = M - rotations.
    pub(crate) const fn new(rotations: &'static [usize]) -> Self {
        let mut slots = [Slot::Plain { index: 0 }; N];
        let (mut i, mut t) = (0, 0);
        while i < M {
            let mut r = 0;
            let mut rotation = false;
            while r < rotations.len() {
                rotation |= rotations[r] == i;
                r += 1;
            }
            if rotation {
                let mut axis = 0;
                while axis < 3 {
                    slots[t] = Slot::Rotation { start: i, axis };
                    t += 1;
                    axis += 1;
                }
                i += 4;
            } else {
                slots[t] = Slot::Plain { index: i };
                t += 1;
                i += 1;
            }
        }
        assert!(t == N, "the tangent dimension must be the mean's less one per rotation");
        Self { slots }
    }

    pub(crate) const fn slots(&self) -> &[Slot; N] {
        &self.slots
    }

    fn quaternion(x: &SVector<f64, M>, start: usize) -> Vector4<f64> {
        Vector4::new(x[start], x[start + 1], x[start + 2], x[start + 3])
    }

    fn set_quaternion(x: &mut SVector<f64, M>, start: usize, q: &Vector4<f64>) {
        x.fixed_rows_mut::<4>(start).copy_from(q);
    }

    /// The tangent vector's three components of the rotation at `start`.
    fn axes(d: &SVector<f64, N>, first: usize) -> Vector3<f64> {
        Vector3::new(d[first], d[first + 1], d[first + 2])
    }

    /// The tangent index of each rotation's first axis, with its mean index.
    fn rotation_slots(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.slots.iter().enumerate().filter_map(|(t, s)| match *s {
            Slot::Rotation { start, axis: 0 } => Some((t, start)),
            _ => None,
        })
    }

    /// `x` with every quaternion scaled to unit norm.
    pub(crate) fn normalise(&self, x: &SVector<f64, M>) -> SVector<f64, M> {
        let mut out = *x;
        for (_, start) in self.rotation_slots() {
            let q = Self::quaternion(x, start);
            Self::set_quaternion(&mut out, start, &(q / q.norm()));
        }
        out
    }

    /// x (+) d: plain components added, each quaternion turned by Exp(d) on the right.
    pub(crate) fn boxplus(&self, x: &SVector<f64, M>, d: &SVector<f64, N>) -> SVector<f64, M> {
        let mut out = *x;
        for (t, slot) in self.slots.iter().enumerate() {
            if let Slot::Plain { index } = *slot {
                out[index] += d[t];
            }
        }
        for (t, start) in self.rotation_slots() {
            let q = multiply(&Self::quaternion(x, start), &exp(&Self::axes(d, t)));
            Self::set_quaternion(&mut out, start, &(q / q.norm()));
        }
        out
    }

    /// y (-) x, the tangent vector d with x (+) d = y: plain differences, Log(x^-1 (x) y) for each
    /// rotation, for quaternions of any positive norm.
    pub(crate) fn boxminus(&self, y: &SVector<f64, M>, x: &SVector<f64, M>) -> SVector<f64, N> {
        let mut d = SVector::<f64, N>::zeros();
        for (t, slot) in self.slots.iter().enumerate() {
            match *slot {
                Slot::Plain { index } => d[t] = y[index] - x[index],
                Slot::Rotation { start, axis } => {
                    // Log is invariant to a positive scale (atan2(s, w) and v / s are), so
                    // quaternions off the unit sphere need no normalising here.
                    let (qy, qx) = (Self::quaternion(y, start), Self::quaternion(x, start));
                    d[t] = log(&multiply(&conjugate(&qx), &qy))[axis];
                }
            }
        }
        d
    }

    /// E = d (x (+) d) / d d at d = 0, M x N: the identity on plain components, Xi(q) / 2 on a
    /// rotation's (q (x) Exp(d) = q + Xi(q) d / 2 to first order).
    pub(crate) fn retraction(&self, x: &SVector<f64, M>) -> SMatrix<f64, M, N> {
        let mut e = SMatrix::<f64, M, N>::zeros();
        for (t, slot) in self.slots.iter().enumerate() {
            if let Slot::Plain { index } = *slot {
                e[(index, t)] = 1.0;
            }
        }
        for (t, start) in self.rotation_slots() {
            let half = xi(&Self::quaternion(x, start)) * 0.5;
            e.fixed_view_mut::<4, 3>(start, t).copy_from(&half);
        }
        e
    }

    /// D = d (normalise(y) (-) normalise(y0)) / d y at y = y0, N x M, for a y0 that a step left
    /// off the unit sphere: the identity on plain components, 2 Xi(n)' / |y0| on a rotation's, with
    /// n = y0 / |y0| (normalising takes out the radial part, and Xi(n)' n = 0).
    pub(crate) fn lift(&self, y: &SVector<f64, M>) -> SMatrix<f64, N, M> {
        let mut d = SMatrix::<f64, N, M>::zeros();
        for (t, slot) in self.slots.iter().enumerate() {
            if let Slot::Plain { index } = *slot {
                d[(t, index)] = 1.0;
            }
        }
        for (t, start) in self.rotation_slots() {
            let q = Self::quaternion(y, start);
            let norm = q.norm();
            let block = xi(&(q / norm)).transpose() * (2.0 / norm);
            d.fixed_view_mut::<3, 4>(t, start).copy_from(&block);
        }
        d
    }

    /// The covariance reset after an update that moved the mean by d: the error about the new mean
    /// is e' = Log(Exp(-d) Exp(e)), whose derivative at e = d is the right Jacobian of SO(3),
    /// Jr(d) = I - (1 - cos a) / a^2 [d x] + (a - sin a) / a^3 [d x]^2 with a = |d| (Sola's
    /// I - [d x] / 2 to first order). The identity elsewhere.
    pub(crate) fn reset(&self, d: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        let mut g = SMatrix::<f64, N, N>::identity();
        for (t, _) in self.rotation_slots() {
            g.fixed_view_mut::<3, 3>(t, t).copy_from(&right_jacobian(&Self::axes(d, t)));
        }
        g
    }
}

/// Jr(theta) of SO(3): Exp(theta + s) = Exp(theta) Exp(Jr(theta) s) to first order in s.
pub fn right_jacobian(theta: &Vector3<f64>) -> nalgebra::Matrix3<f64> {
    let a2 = theta.norm_squared();
    let a = crate::math::sqrt(a2);
    // The two coefficients by their series below 1e-3 rad, where they cancel.
    let (c1, c2) = if a < 1e-3 {
        (0.5 - a2 / 24.0, 1.0 / 6.0 - a2 / 120.0)
    } else {
        ((1.0 - crate::math::cos(a)) / a2, (a - crate::math::sin(a)) / (a2 * a))
    };
    let k = theta.cross_matrix();
    nalgebra::Matrix3::identity() - k * c1 + k * k * c2
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Quaternion, UnitQuaternion};

    fn random(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }

    fn unit(seed: &mut u64) -> Vector4<f64> {
        let q = Vector4::from_fn(|_, _| random(seed));
        q / q.norm()
    }

    fn nalgebra_of(q: &Vector4<f64>) -> UnitQuaternion<f64> {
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

    /// A mean [a, q (4), b] is a tangent [a, rotation (3), b]; boxplus and boxminus invert each other.
    #[test]
    fn the_chart_places_rotations_and_inverts() {
        const CHART: Chart<6, 5> = Chart::new(&[1]);
        assert_eq!(
            CHART.slots(),
            &[
                Slot::Plain { index: 0 },
                Slot::Rotation { start: 1, axis: 0 },
                Slot::Rotation { start: 1, axis: 1 },
                Slot::Rotation { start: 1, axis: 2 },
                Slot::Plain { index: 5 }
            ]
        );
        let mut seed = 5;
        for _ in 0..100 {
            let q = unit(&mut seed);
            let x = SVector::<f64, 6>::from_column_slice(&[0.3, q[0], q[1], q[2], q[3], -2.0]);
            let d = SVector::<f64, 5>::from_fn(|_, _| random(&mut seed) * 2.0);
            let y = CHART.boxplus(&x, &d);
            assert!((y.fixed_rows::<4>(1).norm() - 1.0).abs() < 1e-15);
            // It renormalises: a quaternion that drifted off the sphere comes back to it.
            let mut drifted = x;
            drifted.fixed_rows_mut::<4>(1).scale_mut(1.0 + 1e-9);
            assert!((CHART.boxplus(&drifted, &d).fixed_rows::<4>(1).norm() - 1.0).abs() < 1e-15);
            assert!((CHART.boxminus(&y, &x) - d).norm() < 1e-13);
            // Both sides are normalised first: off the sphere, the same rotations.
            let (mut y_off, mut x_off) = (y, x);
            y_off.fixed_rows_mut::<4>(1).scale_mut(1.0 + 1e-6);
            x_off.fixed_rows_mut::<4>(1).scale_mut(1.0 - 1e-6);
            let rotation = |t: &SVector<f64, 5>| Vector3::new(t[1], t[2], t[3]);
            assert!((rotation(&CHART.boxminus(&y_off, &x_off)) - rotation(&CHART.boxminus(&y, &x))).norm() < 1e-14);
            // The plain components move by d; the rotation turns on the right, in body axes.
            assert_eq!((y[0], y[5]), (x[0] + d[0], x[5] + d[4]));
            let turned = nalgebra_of(&q) * UnitQuaternion::from_scaled_axis(Vector3::new(d[1], d[2], d[3]));
            assert!((nalgebra_of(&y.fixed_rows::<4>(1).into_owned()).angle_to(&turned)) < 1e-14);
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

    /// E, D and G against central differences through Exp and Log, on a quaternion off the unit
    /// sphere for D.
    #[test]
    fn chart_derivatives_agree_with_finite_differences() {
        const CHART: Chart<5, 4> = Chart::new(&[0]);
        let mut seed = 9;
        let h = 1e-6;
        for _ in 0..50 {
            let q = unit(&mut seed);
            let x = SVector::<f64, 5>::from_column_slice(&[q[0], q[1], q[2], q[3], 1.5]);
            let e = CHART.retraction(&x);
            let d = CHART.lift(&(x * 1.3));
            // Rotations up to 1.7 rad, and down to 1e-5 rad for the series.
            let scale = if seed % 3 == 0 { 2e-5 } else { 2.0 };
            let delta = SVector::<f64, 4>::from_fn(|_, _| random(&mut seed) * scale);
            let g = CHART.reset(&delta);
            for j in 0..4 {
                let step = SVector::<f64, 4>::from_fn(|i, _| if i == j { h } else { 0.0 });
                let fd = (CHART.boxplus(&x, &step) - CHART.boxplus(&x, &-step)) / (2.0 * h);
                assert!((fd - e.column(j)).norm() < 1e-9, "E column {j}");
                // The error about the moved mean x (+) delta of a true state x (+) (delta + s).
                let moved = CHART.boxplus(&x, &delta);
                let err = |s: &SVector<f64, 4>| CHART.boxminus(&CHART.boxplus(&x, &(delta + s)), &moved);
                let fd = (err(&step) - err(&-step)) / (2.0 * h);
                assert!((fd - g.column(j)).norm() < 1e-8, "G column {j}");
            }
            for j in 0..5 {
                let y0 = x * 1.3;
                let step = SVector::<f64, 5>::from_fn(|i, _| if i == j { h } else { 0.0 });
                let fd = (CHART.boxminus(&(y0 + step), &y0) - CHART.boxminus(&(y0 - step), &y0)) / (2.0 * h);
                assert!((fd - d.column(j)).norm() < 1e-9, "D column {j}");
            }
        }
    }
}
