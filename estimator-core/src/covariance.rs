//! The covariance algebra of one step, written for the structure an augmented filter has:
//!
//! - J is the identity's on every row the process leaves still (every estimated parameter, and
//!   states such as a landmark's position), so J P J' changes only the moving rows and columns;
//! - H is zero in every column h does not read (and, at run time, in every column that happens to
//!   be zero, such as the landmarks a one-hot observation does not see);
//! - P is symmetric: each result is computed on and below the diagonal and mirrored, so it is
//!   exactly symmetric.
//!
//! The products are the dense formulas' (J P J' + Ju Qu Ju' + Q; the Joseph form
//! (I - K H) P (I - K H)' + K R K'), with the zero terms left out. The tests compare them with
//! the dense formulas.

use nalgebra::{SMatrix, SVector};

/// The columns of a matrix that have a nonzero entry.
pub(crate) struct NonzeroColumns<const C: usize> {
    list: [usize; C],
    len: usize,
}

impl<const C: usize> NonzeroColumns<C> {
    fn of<const R: usize>(a: &SMatrix<f64, R, C>) -> Self {
        let mut cols = Self { list: [0; C], len: 0 };
        for j in (0..C).filter(|&j| a.column(j).iter().any(|&v| v != 0.0)) {
            cols.list[cols.len] = j;
            cols.len += 1;
        }
        cols
    }

    fn iter(&self) -> impl Iterator<Item = usize> + '_ {
        self.list[..self.len].iter().copied()
    }
}

/// J P J' where the rows of J not marked `moving` are the identity's.
pub(crate) fn propagate<const N: usize>(
    p: &SMatrix<f64, N, N>,
    j: &SMatrix<f64, N, N>,
    moving: &[bool; N],
) -> SMatrix<f64, N, N> {
    // T = P J' on the moving columns: T[:, i] = sum_k J[i, k] P[:, k].
    let mut t = SMatrix::<f64, N, N>::zeros();
    for i in (0..N).filter(|&i| moving[i]) {
        for k in 0..N {
            let jik = j[(i, k)];
            if jik != 0.0 {
                t.column_mut(i).axpy(jik, &p.column(k), 1.0);
            }
        }
    }
    // (J P J')[a, i] = J[a, :] T[:, i]: T[a, i] itself on a still row a.
    let mut out = *p;
    for i in (0..N).filter(|&i| moving[i]) {
        for a in 0..N {
            if moving[a] && a > i {
                continue;
            }
            let v = if moving[a] { j.row(a).transpose().dot(&t.column(i)) } else { t[(a, i)] };
            out[(a, i)] = v;
            out[(i, a)] = v;
        }
    }
    out
}

/// Adds B diag(q) B' where B is zero outside the `moving` rows (Ju Qu Ju').
pub(crate) fn add_input_noise<const N: usize, const NU: usize>(
    p: &mut SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, NU>,
    q: &SVector<f64, NU>,
    moving: &[bool; N],
) {
    for i in (0..N).filter(|&i| moving[i]) {
        for a in (0..=i).filter(|&a| moving[a]) {
            let v: f64 = (0..NU).map(|u| b[(a, u)] * q[u] * b[(i, u)]).sum();
            p[(a, i)] += v;
            if a != i {
                p[(i, a)] += v;
            }
        }
    }
}

/// Adds the density walk of component k over a step, integrated with what it feeds:
/// qk [m m' / 3 + (m e_k' + e_k m') / 2 + e_k e_k'] with m the column k of J - I, which is zero
/// outside the moving rows. Generic over the scalar, so that the batch likelihood (in dual
/// numbers of its unknowns) integrates the walk as the filter does.
pub(crate) fn add_walk<T: nalgebra::RealField + Copy, const N: usize>(
    p: &mut SMatrix<T, N, N>,
    j: &SMatrix<T, N, N>,
    k: usize,
    qk: T,
    moving: &[bool; N],
) {
    let two = T::one() + T::one();
    let (third, half) = (qk / (two + T::one()), qk / two);
    let m = |i: usize| if i == k { j[(i, k)] - T::one() } else { j[(i, k)] };
    for i in (0..N).filter(|&i| moving[i]) {
        for a in (0..=i).filter(|&a| moving[a]) {
            let v = m(a) * m(i) * third;
            p[(a, i)] += v;
            if a != i {
                p[(i, a)] += v;
            }
        }
        p[(i, k)] += m(i) * half;
        p[(k, i)] += m(i) * half;
    }
    p[(k, k)] += qk;
}

/// The parts of an update that come before the decision to correct.
pub(crate) struct Gain<const N: usize, const NZ: usize> {
    /// U = P H'.
    pub pht: SMatrix<f64, N, NZ>,
    /// S = H P H' + R, exactly symmetric.
    pub s: SMatrix<f64, NZ, NZ>,
    /// The columns H reads, for the correction too.
    cols: NonzeroColumns<N>,
}

/// U = P H' and S = H U + diag(r), over the columns of H that are not zero.
pub(crate) fn innovation_covariance<const N: usize, const NZ: usize>(
    p: &SMatrix<f64, N, N>,
    h: &SMatrix<f64, NZ, N>,
    r: &SVector<f64, NZ>,
) -> Gain<N, NZ> {
    let cols = NonzeroColumns::of(h);
    let mut pht = SMatrix::<f64, N, NZ>::zeros();
    for z in 0..NZ {
        for c in cols.iter() {
            pht.column_mut(z).axpy(h[(z, c)], &p.column(c), 1.0);
        }
    }
    let mut s = SMatrix::<f64, NZ, NZ>::zeros();
    for w in 0..NZ {
        for z in 0..=w {
            let v: f64 = cols.iter().map(|c| h[(z, c)] * pht[(c, w)]).sum();
            s[(z, w)] = v;
            s[(w, z)] = v;
        }
        s[(w, w)] += r[w];
    }
    Gain { pht, s, cols }
}

/// The Joseph form (I - K H) P (I - K H)' + K diag(r) K', as A - W K' with A = (I - K H) P =
/// P - K U' and W = A H' - K diag(r), A H' over the nonzero columns of H only.
pub(crate) fn joseph<const N: usize, const NZ: usize>(
    p: &SMatrix<f64, N, N>,
    h: &SMatrix<f64, NZ, N>,
    r: &SVector<f64, NZ>,
    k: &SMatrix<f64, N, NZ>,
    gain: &Gain<N, NZ>,
) -> SMatrix<f64, N, N> {
    let pht = &gain.pht;
    let mut a = *p;
    for z in 0..NZ {
        for c in 0..N {
            a.column_mut(c).axpy(-pht[(c, z)], &k.column(z), 1.0);
        }
    }
    let mut w = SMatrix::<f64, N, NZ>::zeros();
    for z in 0..NZ {
        for c in gain.cols.iter() {
            w.column_mut(z).axpy(h[(z, c)], &a.column(c), 1.0);
        }
        w.column_mut(z).axpy(-r[z], &k.column(z), 1.0);
    }
    let mut out = SMatrix::<f64, N, N>::zeros();
    for col in 0..N {
        for row in 0..=col {
            let v = a[(row, col)] - (0..NZ).map(|z| w[(row, z)] * k[(col, z)]).sum::<f64>();
            out[(row, col)] = v;
            out[(col, row)] = v;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix4, Matrix4x2, Vector2};

    fn spd() -> Matrix4<f64> {
        let a = Matrix4::new(1.0, 0.2, -0.3, 0.1, 0.0, 2.0, 0.5, -0.2, 0.4, 0.0, 1.5, 0.3, 0.1, -0.6, 0.2, 0.9);
        a * a.transpose() + Matrix4::identity() * 0.1
    }

    #[test]
    fn propagation_equals_the_dense_product() {
        let p = spd();
        // Rows 0..3 move (a unicycle-like J), row 3 is still.
        let j = Matrix4::new(1.0, 0.0, -0.3, 0.0, 0.0, 1.0, 0.7, 0.0, 0.0, 0.0, 1.0, -0.01, 0.0, 0.0, 0.0, 1.0);
        let moving = [true, true, true, false];
        let dense = j * p * j.transpose();
        let out = propagate(&p, &j, &moving);
        assert!((out - dense).norm() < 1e-15, "{out} vs {dense}");
        assert_eq!(out, out.transpose());
        // Only row 1 moves: the rest of P is untouched.
        let j1 = Matrix4::new(1.0, 0.0, 0.0, 0.0, 0.2, 1.0, 0.3, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
        let out = propagate(&p, &j1, &[false, true, false, false]);
        assert!((out - j1 * p * j1.transpose()).norm() < 1e-15);
    }

    #[test]
    fn input_noise_and_walk_equal_the_dense_terms() {
        let j = Matrix4::new(1.0, 0.0, -0.3, 0.0, 0.0, 1.0, 0.7, 0.0, 0.0, 0.0, 1.0, -0.01, 0.0, 0.0, 0.0, 1.0);
        let moving = [true, true, true, false];
        let b = Matrix4x2::new(0.1, 0.0, 0.05, 0.0, 0.0, 0.01, 0.0, 0.0);
        let q = Vector2::new(2.0, 3.0);
        let mut p = spd();
        add_input_noise(&mut p, &b, &q, &moving);
        let dense = spd() + b * Matrix2::from_diagonal(&q) * b.transpose();
        assert!((p - dense).norm() < 1e-15);
        // The walk of the still component 3 and of the moving component 2.
        for k in [3, 2] {
            let mut p = spd();
            add_walk(&mut p, &j, k, 0.5, &moving);
            let mut m = j.column(k).into_owned();
            m[k] -= 1.0;
            let e = Matrix4::identity().column(k).into_owned();
            let dense = spd()
                + (m * m.transpose() / 3.0 + (m * e.transpose() + e * m.transpose()) / 2.0 + e * e.transpose()) * 0.5;
            assert!((p - dense).norm() < 1e-15, "k = {k}");
        }
    }

    use nalgebra::Matrix2;

    #[test]
    fn the_update_equals_the_dense_joseph_form() {
        let p = spd();
        // h reads columns 0 and 2 only.
        let h = nalgebra::Matrix2x4::new(0.6, 0.0, -0.8, 0.0, 0.1, 0.0, 0.3, 0.0);
        let r = Vector2::new(0.04, 0.01);
        let g = innovation_covariance(&p, &h, &r);
        let s_dense = h * p * h.transpose() + Matrix2::from_diagonal(&r);
        assert!((g.pht - p * h.transpose()).norm() < 1e-15);
        assert!((g.s - s_dense).norm() < 1e-15);
        let k = g.pht * s_dense.try_inverse().expect("invertible");
        let ikh = Matrix4::identity() - k * h;
        let dense = ikh * p * ikh.transpose() + k * Matrix2::from_diagonal(&r) * k.transpose();
        let out = joseph(&p, &h, &r, &k, &g);
        assert!((out - dense).norm() < 1e-14, "{out} vs {dense}");
        assert_eq!(out, out.transpose());
    }
}
