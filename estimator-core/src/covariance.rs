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

use crate::scalar::{KernelScalar, sum};
use nalgebra::{SMatrix, SVector};

/// The columns of a matrix that have a nonzero entry.
pub(crate) struct NonzeroColumns<const C: usize> {
    list: [usize; C],
    len: usize,
}

impl<const C: usize> NonzeroColumns<C> {
    fn of<S: KernelScalar, const R: usize>(a: &SMatrix<S, R, C>) -> Self {
        let mut cols = Self { list: [0; C], len: 0 };
        for j in (0..C).filter(|&j| a.column(j).iter().any(|v| !v.is_zero())) {
            cols.list[cols.len] = j;
            cols.len += 1;
        }
        cols
    }

    /// Every column: what a dense product reads.
    fn all() -> Self {
        let mut list = [0; C];
        for (j, c) in list.iter_mut().enumerate() {
            *c = j;
        }
        Self { list, len: C }
    }

    fn iter(&self) -> impl Iterator<Item = usize> + '_ {
        self.list[..self.len].iter().copied()
    }
}

/// Column i of y plus a times column k of x, one product and one sum an entry: nalgebra's
/// `axpy` computes a x 1 + 1 y, which costs three products where the scalar is dual numbers (the
/// batch fit's), and gives the same value in `f64`.
#[inline(always)]
fn add_scaled<S: KernelScalar, const R: usize, const C: usize, const D: usize>(
    y: &mut SMatrix<S, R, C>,
    i: usize,
    a: S,
    x: &SMatrix<S, R, D>,
    k: usize,
) {
    for r in 0..R {
        y[(r, i)] += a * x[(r, k)];
    }
}

/// J P J' where the rows of J not marked `moving` are the identity's.
pub(crate) fn propagate<S: KernelScalar, const N: usize>(
    p: &SMatrix<S, N, N>,
    j: &SMatrix<S, N, N>,
    moving: &[bool; N],
) -> SMatrix<S, N, N> {
    // T = P J' on the moving columns: T[:, i] = sum_k J[i, k] P[:, k].
    let mut t = SMatrix::<S, N, N>::zeros();
    for i in (0..N).filter(|&i| moving[i]) {
        for k in 0..N {
            let jik = j[(i, k)];
            if !jik.is_zero() {
                add_scaled(&mut t, i, jik, p, k);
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
/// Generic over the scalar, as [`add_walk`] is.
pub(crate) fn add_input_noise<T: nalgebra::RealField + Copy, const N: usize, const NU: usize>(
    p: &mut SMatrix<T, N, N>,
    b: &SMatrix<T, N, NU>,
    q: &SVector<T, NU>,
    moving: &[bool; N],
) {
    for i in (0..N).filter(|&i| moving[i]) {
        for a in (0..=i).filter(|&a| moving[a]) {
            let v = (0..NU).fold(T::zero(), |acc, u| acc + b[(a, u)] * q[u] * b[(i, u)]);
            p[(a, i)] += v;
            if a != i {
                p[(i, a)] += v;
            }
        }
    }
}

/// Adds the density walk of component k over a step of a discrete map (`StepKind::Map`), integrated
/// with the one link it feeds:
/// qk [m m' / 3 + (m e_k' + e_k m') / 2 + e_k e_k'] with m the column k of J - I, which is zero
/// outside the moving rows. Generic over the scalar, so that the batch likelihood (in dual
/// numbers of its unknowns) integrates the walk as the filter does.
#[inline(always)]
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
pub(crate) struct Gain<const N: usize, const NZ: usize, S = f64> {
    /// U = P H'.
    pub pht: SMatrix<S, N, NZ>,
    /// S = H P H' + R, exactly symmetric.
    pub s: SMatrix<S, NZ, NZ>,
    /// The columns H reads, for the correction too.
    cols: NonzeroColumns<N>,
}

/// Up to this many tangent components the update's products are dense: skipping H's zero
/// columns costs more in bookkeeping than it saves (the bias filter's step, N = 4: 2674 against
/// 2819 instructions). Beyond it an observation reads a few of many columns (a landmark of a map
/// in the state), and the products run over those alone.
const DENSE_UP_TO: usize = 8;

/// U = P H' and S = H U + diag(r), over the columns of H that are not zero.
#[inline(always)]
pub(crate) fn innovation_covariance<S: KernelScalar, const N: usize, const NZ: usize>(
    p: &SMatrix<S, N, N>,
    h: &SMatrix<S, NZ, N>,
    r: &SVector<S, NZ>,
) -> Gain<N, NZ, S> {
    if N <= DENSE_UP_TO {
        let pht = p * h.transpose();
        let mut s = h * pht;
        for w in 0..NZ {
            for z in 0..w {
                s[(w, z)] = s[(z, w)];
            }
            s[(w, w)] += r[w];
        }
        return Gain { pht, s, cols: NonzeroColumns::all() };
    }
    let cols = NonzeroColumns::of(h);
    let mut pht = SMatrix::<S, N, NZ>::zeros();
    for z in 0..NZ {
        for c in cols.iter() {
            add_scaled(&mut pht, z, h[(z, c)], p, c);
        }
    }
    let mut s = SMatrix::<S, NZ, NZ>::zeros();
    for w in 0..NZ {
        for z in 0..=w {
            let v = sum(cols.iter().map(|c| h[(z, c)] * pht[(c, w)]));
            s[(z, w)] = v;
            s[(w, z)] = v;
        }
        s[(w, w)] += r[w];
    }
    Gain { pht, s, cols }
}

/// The Joseph form (I - K H) P (I - K H)' + K diag(r) K', as A - W K' with A = (I - K H) P =
/// P - K U' and W = A H' - K diag(r), A H' over the nonzero columns of H only.
#[inline(always)]
pub(crate) fn joseph<S: KernelScalar, const N: usize, const NZ: usize>(
    p: &SMatrix<S, N, N>,
    h: &SMatrix<S, NZ, N>,
    r: &SVector<S, NZ>,
    k: &SMatrix<S, N, NZ>,
    gain: &Gain<N, NZ, S>,
) -> SMatrix<S, N, N> {
    if N <= DENSE_UP_TO {
        let a = p - k * gain.pht.transpose();
        let mut w = a * h.transpose();
        for z in 0..NZ {
            add_scaled(&mut w, z, -r[z], k, z);
        }
        let mut out = a - w * k.transpose();
        for col in 0..N {
            for row in 0..col {
                out[(col, row)] = out[(row, col)];
            }
        }
        return out;
    }
    let pht = &gain.pht;
    let mut a = *p;
    for z in 0..NZ {
        for c in 0..N {
            add_scaled(&mut a, c, -pht[(c, z)], k, z);
        }
    }
    let mut w = SMatrix::<S, N, NZ>::zeros();
    for z in 0..NZ {
        for c in gain.cols.iter() {
            add_scaled(&mut w, z, h[(z, c)], &a, c);
        }
        add_scaled(&mut w, z, -r[z], k, z);
    }
    let mut out = SMatrix::<S, N, N>::zeros();
    for col in 0..N {
        for row in 0..=col {
            let v = a[(row, col)] - sum((0..NZ).map(|z| w[(row, z)] * k[(col, z)]));
            out[(row, col)] = v;
            out[(col, row)] = v;
        }
    }
    out
}

pub(crate) fn symmetrise<S: KernelScalar, const K: usize>(p: &SMatrix<S, K, K>) -> SMatrix<S, K, K> {
    (p + p.transpose()) * S::from(0.5)
}

/// The eigenvalues and eigenvectors (columns) of a symmetric matrix, by cyclic Jacobi rotations
/// on the stack: nalgebra's decomposition is not generic over a const dimension, and a
/// dynamically sized one would need an allocator, which an embedded build has not. Only the rare
/// repair and `set_covariance` need it, never an ordinary step.
pub(crate) fn symmetric_eigen<const K: usize>(p: &SMatrix<f64, K, K>) -> (SVector<f64, K>, SMatrix<f64, K, K>) {
    let mut a = symmetrise(p);
    let mut v = SMatrix::<f64, K, K>::identity();
    let scale = a.iter().map(|x| x * x).sum::<f64>();
    for _sweep in 0..64 {
        let off: f64 = (0..K).flat_map(|j| (0..j).map(move |i| (i, j))).map(|(i, j)| a[(i, j)] * a[(i, j)]).sum();
        if off <= 1e-34 * scale || off == 0.0 {
            break;
        }
        for q in 1..K {
            for p in 0..q {
                let apq = a[(p, q)];
                if apq == 0.0 {
                    continue;
                }
                // The rotation that zeroes a[p][q]: t = tan(angle), the smaller root.
                let theta = (a[(q, q)] - a[(p, p)]) / (2.0 * apq);
                let t = if theta.abs() > 1e150 {
                    0.5 / theta
                } else {
                    let t = 1.0 / (theta.abs() + crate::math::sqrt(theta * theta + 1.0));
                    if theta < 0.0 { -t } else { t }
                };
                let c = 1.0 / crate::math::sqrt(t * t + 1.0);
                let s = t * c;
                for k in 0..K {
                    let (akp, akq) = (a[(k, p)], a[(k, q)]);
                    a[(k, p)] = c * akp - s * akq;
                    a[(k, q)] = s * akp + c * akq;
                }
                for k in 0..K {
                    let (apk, aqk) = (a[(p, k)], a[(q, k)]);
                    a[(p, k)] = c * apk - s * aqk;
                    a[(q, k)] = s * apk + c * aqk;
                }
                for k in 0..K {
                    let (vkp, vkq) = (v[(k, p)], v[(k, q)]);
                    v[(k, p)] = c * vkp - s * vkq;
                    v[(k, q)] = s * vkp + c * vkq;
                }
            }
        }
    }
    (a.diagonal(), v)
}

/// A lower-triangular L with L L' = P for a positive semi-definite P: the Cholesky factor, with a
/// column left zero where its pivot is zero to rounding (a component known exactly, a direction
/// with no variance), which nalgebra's factor refuses. `None` for a pivot below zero beyond
/// rounding. What the sigma points spread along: a zero-variance direction gets none.
pub(crate) fn psd_factor<S: KernelScalar, const K: usize>(p: &SMatrix<S, K, K>) -> Option<SMatrix<S, K, K>> {
    if let Some(chol) = p.cholesky() {
        return Some(chol.l());
    }
    let scale = p.diagonal().iter().fold(0.0_f64, |a, v| a.max(v.re().abs()));
    let floor = 1e-12 * scale;
    let mut l = SMatrix::<S, K, K>::zeros();
    for j in 0..K {
        let pivot = p[(j, j)] - sum((0..j).map(|k| l[(j, k)] * l[(j, k)]));
        if pivot.re() < -floor {
            return None;
        }
        if pivot.re() <= floor {
            continue;
        }
        let d = pivot.sqrt();
        l[(j, j)] = d;
        for i in j + 1..K {
            l[(i, j)] = (p[(i, j)] - sum((0..j).map(|k| l[(i, k)] * l[(j, k)]))) / d;
        }
    }
    Some(l)
}

/// The nearest symmetric matrix whose eigenvalues are at least a floor of 1e-14 of the largest
/// (and of 1e-300): P = V max(L, floor) V'. Rare, and kept out of line so that the ordinary step
/// stays small enough to inline.
#[cold]
#[inline(never)]
pub(crate) fn positive_definite<const K: usize>(p: &SMatrix<f64, K, K>) -> SMatrix<f64, K, K> {
    let (l, v) = symmetric_eigen(p);
    let floor = (1e-14 * l.max()).max(1e-300);
    let l = l.map(|x| x.max(floor));
    symmetrise(&(v * SMatrix::<f64, K, K>::from_diagonal(&l) * v.transpose()))
}

pub(crate) fn diagonal_covariance<S: KernelScalar, const K: usize>(std: &SVector<S, K>) -> SMatrix<S, K, K> {
    SMatrix::from_diagonal(&std.component_mul(std))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix4, Matrix4x2, Vector2};

    fn spd() -> Matrix4<f64> {
        let a = Matrix4::new(1.0, 0.2, -0.3, 0.1, 0.0, 2.0, 0.5, -0.2, 0.4, 0.0, 1.5, 0.3, 0.1, -0.6, 0.2, 0.9);
        a * a.transpose() + Matrix4::identity() * 0.1
    }

    /// The semi-definite factor: Cholesky's where it exists; for a rank-2 P (a zero row and
    /// column, and a dependent pair) a lower-triangular L with L L' = P; none for an indefinite P.
    #[test]
    fn the_semi_definite_factor_reproduces_a_rank_deficient_covariance() {
        let p = spd();
        assert_eq!(psd_factor(&p), Some(p.cholesky().expect("definite").l()));
        let b = Matrix4x2::new(0.0, 0.0, 1.0, 0.5, 2.0, 1.0, -1.0, 3.0);
        let deficient = b * b.transpose();
        assert!(deficient.cholesky().is_none());
        let l = psd_factor(&deficient).expect("semi-definite");
        assert!((0..4).all(|j| (0..j).all(|i| l[(i, j)] == 0.0)), "lower triangular: {l}");
        assert!((l * l.transpose() - deficient).amax() < 1e-12 * deficient.amax(), "{}", l * l.transpose());
        assert_eq!(l.column(0).amax(), 0.0, "the zero variance gets no spread");
        let mut indefinite = deficient;
        indefinite[(0, 0)] = -1.0;
        assert_eq!(psd_factor(&indefinite), None);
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
    fn input_noise_equals_the_dense_term() {
        let moving = [true, true, true, false];
        let b = Matrix4x2::new(0.1, 0.0, 0.05, 0.0, 0.0, 0.01, 0.0, 0.0);
        let q = Vector2::new(2.0, 3.0);
        let mut p = spd();
        add_input_noise(&mut p, &b, &q, &moving);
        let dense = spd() + b * Matrix2::from_diagonal(&q) * b.transpose();
        assert!((p - dense).norm() < 1e-15);
    }

    #[test]
    fn the_first_order_walk_equals_the_dense_terms() {
        let j = Matrix4::new(1.0, 0.0, -0.3, 0.0, 0.0, 1.0, 0.7, 0.0, 0.0, 0.0, 1.0, -0.01, 0.0, 0.0, 0.0, 1.0);
        let moving = [true, true, true, false];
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
        // h reads columns 0 and 2 only; N = 4 takes the dense products.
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

    /// Beyond `DENSE_UP_TO` the products skip H's zero columns: the same S, gain and Joseph form
    /// as the dense products, on a map-like state where h reads 3 of 12 columns.
    #[test]
    fn the_update_over_the_columns_h_reads_equals_the_dense_joseph_form() {
        const N: usize = 12;
        const { assert!(N > DENSE_UP_TO) };
        let m = SMatrix::<f64, N, N>::from_fn(|i, j| ((3 * i + j) as f64).sin());
        let p = m * m.transpose() + SMatrix::<f64, N, N>::identity();
        let mut h = SMatrix::<f64, 2, N>::zeros();
        for (c, (a, b)) in [(0, (0.6, 0.1)), (5, (-0.8, 0.3)), (11, (0.2, -0.7))] {
            h[(0, c)] = a;
            h[(1, c)] = b;
        }
        let r = Vector2::new(0.04, 0.01);
        let g = innovation_covariance(&p, &h, &r);
        assert_eq!(g.cols.list[..g.cols.len], [0, 5, 11]);
        let s_dense = h * p * h.transpose() + Matrix2::from_diagonal(&r);
        assert!((g.pht - p * h.transpose()).norm() < 1e-13);
        assert!((g.s - s_dense).norm() < 1e-13);
        assert_eq!(g.s, g.s.transpose());
        let k = g.pht * s_dense.try_inverse().expect("invertible");
        let ikh = SMatrix::<f64, N, N>::identity() - k * h;
        let dense = ikh * p * ikh.transpose() + k * Matrix2::from_diagonal(&r) * k.transpose();
        let out = joseph(&p, &h, &r, &k, &g);
        assert!((out - dense).norm() < 1e-12, "{out} vs {dense}");
        assert_eq!(out, out.transpose());
    }
}

/// The eigendecomposition, the repair and the covariance check built on them.
#[cfg(test)]
#[cfg(feature = "std")]
mod decomposition_tests {
    use super::*;
    use crate::error::EstimatorError;
    use crate::validation::checked_covariance;
    use nalgebra::{Matrix3, Vector3};

    /// The Jacobi decomposition against nalgebra's (dynamically sized) one, on random symmetric
    /// matrices: the same eigenvalues, and V L V' gives the matrix back.
    #[test]
    fn jacobi_eigen_agrees_with_nalgebra() {
        let mut seed = 3_u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for _ in 0..200 {
            let a = SMatrix::<f64, 5, 5>::from_fn(|_, _| next());
            let m = a + a.transpose();
            let (l, v) = symmetric_eigen(&m);
            assert!((v * SMatrix::<f64, 5, 5>::from_diagonal(&l) * v.transpose() - m).norm() < 1e-13);
            assert!((v.transpose() * v - SMatrix::<f64, 5, 5>::identity()).norm() < 1e-13);
            let mut ours: Vec<f64> = l.iter().copied().collect();
            let mut theirs: Vec<f64> = nalgebra::DMatrix::from_column_slice(5, 5, m.as_slice())
                .symmetric_eigen()
                .eigenvalues
                .iter()
                .copied()
                .collect();
            ours.sort_by(f64::total_cmp);
            theirs.sort_by(f64::total_cmp);
            for (a, b) in ours.iter().zip(&theirs) {
                assert!((a - b).abs() < 1e-13, "{ours:?} vs {theirs:?}");
            }
        }
    }

    /// Equal diagonal entries (theta = 0, the 45 degree rotation), as a sigma^2 I prior with a
    /// correlation has: eigenvalues 1 -+ c in closed form.
    #[test]
    fn jacobi_eigen_handles_equal_diagonal_entries() {
        for c in [1e-3, 0.5, -0.9] {
            let m = Matrix3::new(1.0, c, 0.0, c, 1.0, 0.0, 0.0, 0.0, 2.0);
            let (l, v) = symmetric_eigen(&m);
            let mut l: Vec<f64> = l.iter().copied().collect();
            l.sort_by(f64::total_cmp);
            let mut expected = [1.0 - c.abs(), 1.0 + c.abs(), 2.0];
            expected.sort_by(f64::total_cmp);
            for (a, b) in l.iter().zip(expected) {
                assert!((a - b).abs() < 1e-15, "{l:?} vs {expected:?}");
            }
            assert!((v.transpose() * v - Matrix3::identity()).norm() < 1e-15);
        }
    }

    /// The smallest eigenvalue of a symmetric matrix, by nalgebra's decomposition (independent of
    /// the Jacobi sweeps the check uses).
    fn smallest_eigenvalue(p: &Matrix3<f64>) -> f64 {
        nalgebra::DMatrix::from_column_slice(3, 3, p.as_slice()).symmetric_eigen().eigenvalues.min()
    }

    const NAMES: [&str; 3] = ["a", "b", "c"];

    /// The rule of `checked_covariance`: below zero by more than N eps times the largest magnitude
    /// is refused, within it is accepted and stored repaired. A diagonal P has its eigenvalues
    /// exactly, so the variance check (the same tolerance) is tested at the boundary itself.
    #[test]
    fn a_covariance_indefinite_beyond_rounding_is_refused_and_within_it_repaired() {
        let tolerance = 3.0 * f64::EPSILON * 2.0;
        let diag = |c: f64| Matrix3::from_diagonal(&Vector3::new(2.0, 1.0, c));
        let err = checked_covariance(&diag(-1.01 * tolerance), &NAMES, "f").unwrap_err();
        assert_eq!(
            err,
            EstimatorError::InvalidInit { field: "covariance", name: "c", reason: "a variance must not be negative" }
        );
        let stored = checked_covariance(&diag(-0.99 * tolerance), &NAMES, "f").expect("within rounding");
        // Raised as a step's repair raises it: to 1e-14 of the largest, nothing else moved.
        assert_eq!(stored, diag(2e-14));
        assert_eq!(checked_covariance(&diag(0.0), &NAMES, "f").expect("semi-definite"), diag(0.0));
        // Rotated: an eigenvalue of -1e-9 beside 1 is refused, with its value; one of -1e-17 is
        // accepted and stored with none negative.
        let q = nalgebra::Rotation3::from_euler_angles(0.4, -1.1, 2.3).into_inner();
        let rotated = |c: f64| symmetrise(&(q * diag(c) * q.transpose()));
        match checked_covariance(&rotated(-1e-9), &NAMES, "f") {
            Err(EstimatorError::NotPositiveSemiDefinite { filter: "f", smallest, tolerance: t }) => {
                assert!((smallest + 1e-9).abs() < 1e-14, "{smallest}");
                assert!((t - tolerance).abs() < 1e-15 * tolerance, "{t}");
            }
            other => panic!("{other:?}"),
        }
        for c in [-1e-17, -0.25 * tolerance] {
            let stored = checked_covariance(&rotated(c), &NAMES, "f").expect("within rounding");
            assert!(smallest_eigenvalue(&stored) > 0.0, "{c}: {stored}");
            assert!(stored.cholesky().is_some());
            assert!((stored - rotated(c)).abs().max() < 1e-13, "{c}: moved by {}", (stored - rotated(c)).abs().max());
        }
        // Beyond the rounding by a margin the rounding cannot close: four times the tolerance.
        assert!(matches!(
            checked_covariance(&rotated(-4.0 * tolerance), &NAMES, "f"),
            Err(EstimatorError::NotPositiveSemiDefinite { .. })
        ));
        // The message names the filter and the value.
        let err = checked_covariance(&rotated(-1e-9), &NAMES, "BiasEkf").unwrap_err();
        let EstimatorError::NotPositiveSemiDefinite { smallest, .. } = err else { panic!("{err:?}") };
        let named = format!("`BiasEkf` is not positive semi-definite: smallest eigenvalue {smallest:e}, below");
        assert!(err.to_string().contains(&named), "{err}");
    }

    /// The repair raises only the eigenvalues below the floor, and moves P by no more than that.
    #[test]
    fn positive_definite_lifts_only_what_is_below_the_floor() {
        let q = nalgebra::Rotation3::from_euler_angles(0.3, -0.2, 0.7).into_inner();
        let p: Matrix3<f64> = q * Matrix3::from_diagonal(&Vector3::new(-1e-20, 1.0, 2.0)) * q.transpose();
        assert!(p.cholesky().is_none());
        let r = positive_definite(&p);
        assert!(r.cholesky().is_some());
        assert!((r - p).norm() < 1e-13, "moved by {}", (r - p).abs().max());
        let eig = symmetric_eigen(&r).0;
        assert!((eig.min() - 2e-14).abs() < 1e-15, "smallest eigenvalue {}", eig.min());
        // An already positive definite P comes back as it was, to rounding.
        let spd = Matrix3::new(2.0, 0.5, 0.0, 0.5, 1.0, 0.1, 0.0, 0.1, 0.5);
        assert!((positive_definite(&spd) - spd).norm() < 1e-14);
    }
}
