//! The chart of a filter's mean onto the tangent space its covariance lives on: boxplus and
//! boxminus (Hertzberg et al., 2013). Every component is a slot: a plain number (added), an angle
//! (added and wrapped to (-pi, pi]), or an axis of a unit quaternion held whole in the mean (turned
//! on the right by Exp, see [`crate::rotation`]). A filter without rotations has one slot per
//! component and M = N; every tool that moves or compares means (the smoother, the delayed
//! filter's rewinds, NEES) goes through the chart, so it works for every filter alike.

use crate::rotation::{conjugate, exp, log, multiply, right_jacobian, xi};
use crate::scalar::KernelScalar;
use nalgebra::{SMatrix, SVector, Vector3, Vector4};

/// One component of the tangent space: a component held as it is, or an axis of a rotation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Slot {
    /// The mean's component `index`, added to as a vector; an angle's sum and difference are
    /// wrapped to (-pi, pi].
    Plain { index: usize, angle: bool },
    /// Axis `axis` of the rotation whose quaternion starts at the mean's component `start`.
    Rotation { start: usize, axis: usize },
}

/// The chart of a mean of `M` components, `rotations` of them quaternions (the indices of their w
/// components), onto a tangent space of `N` = `M` - 1 per rotation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chart<const M: usize, const N: usize> {
    slots: [Slot; N],
}

impl<const M: usize, const N: usize> Chart<M, N> {
    /// The layout: the mean's components in order, each quaternion's four replaced by three axes,
    /// the components `angles` marks wrapped. The macro checks that the quaternions do not overlap
    /// and that N = M - rotations.
    pub const fn new(rotations: &[usize], angles: &[bool; M]) -> Self {
        let mut slots = [Slot::Plain { index: 0, angle: false }; N];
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
                slots[t] = Slot::Plain { index: i, angle: angles[i] };
                t += 1;
                i += 1;
            }
        }
        assert!(t == N, "the tangent dimension must be the mean's less one per rotation");
        Self { slots }
    }

    /// The degrees of freedom of the mean's components marked in `which`: a plain component's own,
    /// a rotation's three axes when all four of its quaternion components are marked.
    pub fn tangent_mask(&self, which: &[bool; M]) -> [bool; N] {
        core::array::from_fn(|t| match self.slots[t] {
            Slot::Plain { index, .. } => which[index],
            Slot::Rotation { start, .. } => which[start..start + 4].iter().all(|&w| w),
        })
    }

    /// The mean's component that tangent component `t` adds to, if it is a plain one.
    #[cfg(feature = "offline")]
    pub(crate) fn plain_index(&self, t: usize) -> Option<usize> {
        match self.slots[t] {
            Slot::Plain { index, .. } => Some(index),
            Slot::Rotation { .. } => None,
        }
    }

    pub(crate) const fn slots(&self) -> &[Slot; N] {
        &self.slots
    }

    fn quaternion<S: KernelScalar>(x: &SVector<S, M>, start: usize) -> Vector4<S> {
        Vector4::new(x[start], x[start + 1], x[start + 2], x[start + 3])
    }

    fn set_quaternion<S: KernelScalar>(x: &mut SVector<S, M>, start: usize, q: &Vector4<S>) {
        x.fixed_rows_mut::<4>(start).copy_from(q);
    }

    /// The tangent vector's three components of the rotation at `start`.
    fn axes<S: KernelScalar>(d: &SVector<S, N>, first: usize) -> Vector3<S> {
        Vector3::new(d[first], d[first + 1], d[first + 2])
    }

    /// Each rotation: the tangent index of its first axis and the mean index of its q_w.
    pub fn rotations(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.slots.iter().enumerate().filter_map(|(t, s)| match *s {
            Slot::Rotation { start, axis: 0 } => Some((t, start)),
            _ => None,
        })
    }

    /// Whether the masks hold anything: where they do not, [`holding`](Self::holding) is the
    /// identity and the filters and smoothers skip it.
    #[inline(always)]
    pub(crate) fn holds_any(considered: &[bool; N], world: &[bool; N]) -> bool {
        considered.iter().chain(world).any(|&h| h)
    }

    /// The projection M that holds the considered directions at the mean `x`: the identity less
    /// each `considered` plain component's axis, and, in each rotation's 3 x 3 block, less an
    /// orthonormal basis of its `considered` body axes and of its `world` axes in body
    /// coordinates (R' e). A gain M K moves nothing along them; the filters' updates and the
    /// smoothers' gains share it.
    pub(crate) fn holding(&self, considered: &[bool; N], world: &[bool; N], x: &SVector<f64, M>) -> SMatrix<f64, N, N> {
        let mut m = SMatrix::<f64, N, N>::identity();
        for (t, slot) in self.slots.iter().enumerate() {
            if let Slot::Plain { .. } = slot
                && considered[t]
            {
                m[(t, t)] = 0.0;
            }
        }
        for (t, start) in self.rotations() {
            let q = Self::quaternion(x, start);
            let mut basis = [Vector3::<f64>::zeros(); 3];
            let mut count = 0;
            for axis in 0..3 {
                let mut held = [None, None];
                if considered[t + axis] {
                    held[0] = Some(Vector3::ith(axis, 1.0));
                }
                if world[t + axis] {
                    // The world's axis in body coordinates: q* (0, e) q.
                    let e = Vector4::from_fn(|i, _| if i == axis + 1 { 1.0 } else { 0.0 });
                    let v = multiply(&multiply(&conjugate(&q), &e), &q);
                    held[1] = Some(Vector3::new(v[1], v[2], v[3]));
                }
                for v in held.into_iter().flatten() {
                    let rest = basis[..count].iter().fold(v, |r, b| r - b * b.dot(&v));
                    if rest.norm() > 1e-9 && count < 3 {
                        basis[count] = rest.normalize();
                        count += 1;
                    }
                }
            }
            let mut block = m.fixed_view_mut::<3, 3>(t, t);
            for b in &basis[..count] {
                block -= b * b.transpose();
            }
        }
        m
    }

    /// `x` with every quaternion scaled to unit norm.
    #[inline(always)]
    pub(crate) fn normalise<S: KernelScalar>(&self, x: &SVector<S, M>) -> SVector<S, M> {
        let mut out = *x;
        for (_, start) in self.rotations() {
            let q = Self::quaternion(x, start);
            Self::set_quaternion(&mut out, start, &(q / q.norm()));
        }
        out
    }

    /// x (+) d: plain components added (angles wrapped), each quaternion turned by Exp(d) on the
    /// right.
    #[inline(always)]
    pub fn boxplus<S: KernelScalar>(&self, x: &SVector<S, M>, d: &SVector<S, N>) -> SVector<S, M> {
        let mut out = *x;
        for (t, slot) in self.slots.iter().enumerate() {
            if let Slot::Plain { index, angle } = *slot {
                out[index] += d[t];
                if angle {
                    out[index] = out[index].wrapped();
                }
            }
        }
        for (t, start) in self.rotations() {
            let q = multiply(&Self::quaternion(x, start), &exp(&Self::axes(d, t)));
            Self::set_quaternion(&mut out, start, &(q / q.norm()));
        }
        out
    }

    /// y (-) x, the tangent vector d with x (+) d = y: plain differences (angles the short way
    /// round), Log(x^-1 (x) y) for each rotation, for quaternions of any positive norm.
    pub fn boxminus<S: KernelScalar>(&self, y: &SVector<S, M>, x: &SVector<S, M>) -> SVector<S, N> {
        let mut d = SVector::<S, N>::zeros();
        for (t, slot) in self.slots.iter().enumerate() {
            match *slot {
                Slot::Plain { index, angle: false } => d[t] = y[index] - x[index],
                Slot::Plain { index, angle: true } => d[t] = (y[index] - x[index]).wrapped(),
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
    /// rotation's (q (x) Exp(d) = q + Xi(q) d / 2 to first order). The filters take it through
    /// [`times_retraction`](Self::times_retraction); the dense matrix is the tests' reference.
    #[cfg(test)]
    pub(crate) fn retraction<S: KernelScalar>(&self, x: &SVector<S, M>) -> SMatrix<S, M, N> {
        let mut e = SMatrix::<S, M, N>::zeros();
        for (t, slot) in self.slots.iter().enumerate() {
            if let Slot::Plain { index, .. } = *slot {
                e[(index, t)] = S::one();
            }
        }
        for (t, start) in self.rotations() {
            let half = xi(&Self::quaternion(x, start)) * S::from(0.5);
            e.fixed_view_mut::<4, 3>(start, t).copy_from(&half);
        }
        e
    }

    /// D = d (normalise(y) (-) normalise(y0)) / d y at y = y0, N x M, for a y0 that a step left
    /// off the unit sphere: the identity on plain components, 2 Xi(n)' / |y0| on a rotation's, with
    /// n = y0 / |y0| (normalising takes out the radial part, and Xi(n)' n = 0). The filters take
    /// it through [`lifted`](Self::lifted); the dense matrix is the tests' reference.
    #[cfg(test)]
    pub(crate) fn lift<S: KernelScalar>(&self, y: &SVector<S, M>) -> SMatrix<S, N, M> {
        let mut d = SMatrix::<S, N, M>::zeros();
        for (t, slot) in self.slots.iter().enumerate() {
            if let Slot::Plain { index, .. } = *slot {
                d[(t, index)] = S::one();
            }
        }
        for (t, start) in self.rotations() {
            let q = Self::quaternion(y, start);
            let norm = q.norm();
            let block = xi(&(q / norm)).transpose() * (S::from(2.0) / norm);
            d.fixed_view_mut::<3, 4>(t, start).copy_from(&block);
        }
        d
    }

    /// The covariance reset after an update that moved the mean by d: the error about the new mean
    /// is e' = Log(Exp(-d) Exp(e)), whose derivative at e = d is the right Jacobian of SO(3),
    /// Jr(d) = I - (1 - cos a) / a^2 [d x] + (a - sin a) / a^3 [d x]^2 with a = |d| (Sola's
    /// I - [d x] / 2 to first order). The identity elsewhere. The filters take it through
    /// [`reset_covariance`](Self::reset_covariance); the dense matrix is the tests' reference.
    #[cfg(test)]
    pub(crate) fn reset<S: KernelScalar>(&self, d: &SVector<S, N>) -> SMatrix<S, N, N> {
        let mut g = SMatrix::<S, N, N>::identity();
        for (t, _) in self.rotations() {
            g.fixed_view_mut::<3, 3>(t, t).copy_from(&right_jacobian(&Self::axes(d, t)));
        }
        g
    }
}

/// The chart's derivatives applied slot by slot, not as dense products: each is the identity's
/// on the plain components, so only a rotation's rows or columns take arithmetic (a 3 x 4 or 4 x
/// 3 block, against the whole M x N matrix).
impl<const M: usize, const N: usize> Chart<M, N> {
    /// a E, with E the [`retraction`](Self::retraction) at x: a plain component's column of `a`
    /// as it is, a rotation's four columns times Xi(q) / 2.
    #[inline(always)]
    pub(crate) fn times_retraction<S: KernelScalar, const R: usize>(
        &self,
        a: &SMatrix<S, R, M>,
        x: &SVector<S, M>,
    ) -> SMatrix<S, R, N> {
        let mut out = SMatrix::<S, R, N>::zeros();
        for (t, slot) in self.slots.iter().enumerate() {
            match *slot {
                Slot::Plain { index, .. } => out.set_column(t, &a.column(index)),
                Slot::Rotation { start, axis: 0 } => {
                    let half = xi(&Self::quaternion(x, start)) * S::from(0.5);
                    out.fixed_columns_mut::<3>(t).copy_from(&(a.fixed_columns::<4>(start) * half));
                }
                Slot::Rotation { .. } => {}
            }
        }
        out
    }

    /// (D a, D b), with D the [`lift`](Self::lift) at y: a plain component's row as it is, a
    /// rotation's three rows 2 Xi(n)' / |y| times its four; each rotation's block computed once for
    /// both (the step's J and Ju).
    #[inline(always)]
    pub(crate) fn lifted<S: KernelScalar, const C: usize, const C2: usize>(
        &self,
        y: &SVector<S, M>,
        a: &SMatrix<S, M, C>,
        b: &SMatrix<S, M, C2>,
    ) -> (SMatrix<S, N, C>, SMatrix<S, N, C2>) {
        let (mut da, mut db) = (SMatrix::<S, N, C>::zeros(), SMatrix::<S, N, C2>::zeros());
        for (t, slot) in self.slots.iter().enumerate() {
            match *slot {
                Slot::Plain { index, .. } => {
                    da.set_row(t, &a.row(index));
                    db.set_row(t, &b.row(index));
                }
                Slot::Rotation { start, axis: 0 } => {
                    let q = Self::quaternion(y, start);
                    let norm = q.norm();
                    let block = xi(&(q / norm)).transpose() * (S::from(2.0) / norm);
                    da.fixed_rows_mut::<3>(t).copy_from(&(block * a.fixed_rows::<4>(start)));
                    db.fixed_rows_mut::<3>(t).copy_from(&(block * b.fixed_rows::<4>(start)));
                }
                Slot::Rotation { .. } => {}
            }
        }
        (da, db)
    }

    /// G P G' with G the [`reset`](Self::reset) for the correction d: each rotation's three rows,
    /// then its three columns, turned by Jr(d); symmetrised.
    #[inline(always)]
    pub(crate) fn reset_covariance<S: KernelScalar>(
        &self,
        d: &SVector<S, N>,
        p: &SMatrix<S, N, N>,
    ) -> SMatrix<S, N, N> {
        let mut out = *p;
        for (t, _) in self.rotations() {
            let jr = right_jacobian(&Self::axes(d, t));
            let rows = jr * out.fixed_rows::<3>(t);
            out.fixed_rows_mut::<3>(t).copy_from(&rows);
            let columns = out.fixed_columns::<3>(t) * jr.transpose();
            out.fixed_columns_mut::<3>(t).copy_from(&columns);
        }
        crate::covariance::symmetrise(&out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rotation::tests::{nalgebra_of, random, unit};
    use nalgebra::UnitQuaternion;

    /// A mean [a, q (4), b] is a tangent [a, rotation (3), b]; boxplus and boxminus invert each other.
    #[test]
    fn the_chart_places_rotations_and_inverts() {
        const CHART: Chart<6, 5> = Chart::new(&[1], &[false; 6]);
        assert_eq!(
            CHART.slots(),
            &[
                Slot::Plain { index: 0, angle: false },
                Slot::Rotation { start: 1, axis: 0 },
                Slot::Rotation { start: 1, axis: 1 },
                Slot::Rotation { start: 1, axis: 2 },
                Slot::Plain { index: 5, angle: false }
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

    /// An angle slot's sum and difference are wrapped to (-pi, pi], the short way round; a plain
    /// one's are not; a rotation's degrees of freedom are marked only with its whole quaternion.
    #[test]
    fn angle_slots_wrap_and_masks_follow_the_slots() {
        use core::f64::consts::PI;
        const CHART: Chart<7, 6> = Chart::new(&[2], &[true, false, false, false, false, false, false]);
        let mut x = SVector::<f64, 7>::zeros();
        x[0] = 3.0;
        x[1] = 3.0;
        x[2] = 1.0;
        let mut d = SVector::<f64, 6>::zeros();
        d[0] = 0.5;
        d[1] = 0.5;
        let y = CHART.boxplus(&x, &d);
        assert!((y[0] - (3.5 - 2.0 * PI)).abs() < 1e-15, "the angle wraps: {}", y[0]);
        assert_eq!(y[1], 3.5, "a plain component does not");
        let back = CHART.boxminus(&y, &x);
        assert!((back[0] - 0.5).abs() < 1e-15, "the short way round: {}", back[0]);
        assert_eq!(back[1], 0.5);
        let mut which = [false; 7];
        which[0] = true;
        which[2..5].copy_from_slice(&[true; 3]);
        assert_eq!(CHART.tangent_mask(&which), [true, false, false, false, false, false]);
        which[5] = true;
        assert_eq!(CHART.tangent_mask(&which), [true, false, true, true, true, false]);
        #[cfg(feature = "offline")]
        {
            assert_eq!(CHART.plain_index(1), Some(1));
            assert_eq!(CHART.plain_index(3), None);
            assert_eq!(CHART.plain_index(5), Some(6));
        }
    }

    /// E, D and G against central differences through Exp and Log, on a quaternion off the unit
    /// sphere for D.
    #[test]
    fn chart_derivatives_agree_with_finite_differences() {
        const CHART: Chart<5, 4> = Chart::new(&[0], &[false; 5]);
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

    /// The slot-by-slot products equal the dense ones to rounding, on a mean with a plain
    /// component before, between and after two rotations.
    #[test]
    fn block_products_equal_the_dense_ones() {
        const CHART: Chart<11, 9> = Chart::new(&[1, 6], &[false; 11]);
        let mut seed = 21;
        for _ in 0..50 {
            let (q, r) = (unit(&mut seed), unit(&mut seed));
            let mut x = SVector::<f64, 11>::from_fn(|_, _| random(&mut seed));
            x.fixed_rows_mut::<4>(1).copy_from(&q);
            x.fixed_rows_mut::<4>(6).copy_from(&r);
            let a = SMatrix::<f64, 11, 11>::from_fn(|_, _| random(&mut seed));
            let d = SVector::<f64, 9>::from_fn(|_, _| random(&mut seed));
            let p = {
                let b = SMatrix::<f64, 9, 9>::from_fn(|_, _| random(&mut seed));
                b * b.transpose()
            };
            let y = x * 1.3;
            let close = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(u, v)| (u - v).abs() <= 1e-14 * (1.0 + v.abs()));
            let (e, lift, g) = (CHART.retraction(&x), CHART.lift(&y), CHART.reset(&d));
            assert!(close(CHART.times_retraction(&a, &x).as_slice(), (a * e).as_slice()), "a E");
            let b = SMatrix::<f64, 11, 2>::from_fn(|_, _| random(&mut seed));
            let (da, db) = CHART.lifted(&y, &a, &b);
            assert!(close(da.as_slice(), (lift * a).as_slice()), "D a");
            assert!(close(db.as_slice(), (lift * b).as_slice()), "D b");
            let reset = CHART.reset_covariance(&d, &p);
            assert!(
                close(reset.as_slice(), crate::covariance::symmetrise(&(g * p * g.transpose())).as_slice()),
                "G P G'"
            );
            assert_eq!(reset, reset.transpose());
        }
    }

    /// The projection that holds directions, by hand: a plain component's axis, a world axis in
    /// body coordinates (R' e_z = e_y after a quarter turn about x), a body axis beside it, the
    /// same axis named twice (held once, not twice), and at any attitude a symmetric projection
    /// with the world's z in its null space.
    #[test]
    fn holding_projects_out_the_held_directions() {
        const CHART: Chart<6, 5> = Chart::new(&[1], &[false; 6]);
        let at = |q: &Vector4<f64>| SVector::<f64, 6>::from_column_slice(&[0.3, q[0], q[1], q[2], q[3], -0.2]);
        let diagonal = |d: [f64; 5]| SMatrix::<f64, 5, 5>::from_diagonal(&SVector::from(d));
        let (none, z, plain) = ([false; 5], [false, false, false, true, false], [true, false, false, false, false]);
        let level = at(&Vector4::new(1.0, 0.0, 0.0, 0.0));
        let quarter = at(&crate::rotation::exp(&Vector3::new(core::f64::consts::FRAC_PI_2, 0.0, 0.0)));
        // Every entry compared, so that a NaN fails.
        let close = |a: SMatrix<f64, 5, 5>, b: SMatrix<f64, 5, 5>| {
            assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-12), "{a} against {b}")
        };
        close(CHART.holding(&plain, &none, &level), diagonal([0.0, 1.0, 1.0, 1.0, 1.0]));
        close(CHART.holding(&none, &z, &level), diagonal([1.0, 1.0, 1.0, 0.0, 1.0]));
        close(CHART.holding(&none, &z, &quarter), diagonal([1.0, 1.0, 0.0, 1.0, 1.0]));
        close(CHART.holding(&z, &z, &quarter), diagonal([1.0, 1.0, 0.0, 0.0, 1.0]));
        close(CHART.holding(&z, &z, &level), diagonal([1.0, 1.0, 1.0, 0.0, 1.0]));
        close(CHART.holding(&none, &none, &quarter), SMatrix::identity());
        let mut seed = 11;
        for run in 0..20 {
            let q = unit(&mut seed);
            let x = at(&q);
            let m = CHART.holding(&plain, &z, &x);
            close(m, m.transpose());
            close(m * m, m);
            let v = multiply(&multiply(&conjugate(&q), &Vector4::new(0.0, 0.0, 0.0, 1.0)), &q);
            let world_z = SVector::<f64, 5>::from_column_slice(&[0.0, v[1], v[2], v[3], 0.0]);
            assert!((m * world_z).norm() < 1e-12 && (m.trace() - 3.0).abs() < 1e-12, "run {run}: {m}");
        }
    }
}
