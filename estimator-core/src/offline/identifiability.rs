//! Structural (local) identifiability of a declared filter, from the model itself: can the
//! outputs ever tell the augmented components apart? The test stacks the Jacobians of the
//! outputs along the discrete map's iterates, O = [H_0; H_1 J_0; H_2 J_1 J_0; ...], with the
//! parameters' zero dynamics, at random points and random inputs and data, and takes its rank.
//! A generic point has the generic rank, so a deficient rank at every one of several points says
//! the deficiency is structural (the probability argument of STRIKE-GOLDD's random-point test):
//! the null direction names the components that trade against each other.
//!
//! It differs from [`super::observability`]: that one asks whether this run's data did pin the
//! components down; this one whether any data could.

use crate::filter::{InputOf, KalmanFilter};
use crate::model::{NamedVector, Observation, Observed, Transform};
use nalgebra::{DMatrix, SVector};
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

/// The verdict of [`identifiability`].
#[derive(Debug, Clone, PartialEq)]
pub struct Identifiability<const N: usize> {
    /// The augmented components' names.
    pub names: [&'static str; N],
    /// The largest rank found over the points (the generic rank).
    pub rank: usize,
    /// The random points tried.
    pub points: usize,
    /// Relative tolerance on the singular values (of the largest).
    pub tolerance: f64,
    /// The rows of the stacked output Jacobians at the point of generic rank (`steps + 1`
    /// outputs of NZ rows each, less any that were not finite). Fewer than N rows cap the rank
    /// below N whatever the model: the verdict then says the horizon was too short.
    pub rows: usize,
    /// Unit directions, in the components' own units, that the outputs never see: one per
    /// missing rank, from the point of generic rank.
    pub unseen: Vec<SVector<f64, N>>,
    /// For each unseen direction, whether it is a scaling of parameters held in their own units:
    /// each named component moved in proportion to its value (v_i = +-c x_i), as when only their
    /// product or ratio enters. In their logarithms such a direction is fixed, and a filter stays
    /// consistent along it (`#[positive]`); in their own units it turns as the estimates move.
    pub scaling: Vec<bool>,
}

impl<const N: usize> Identifiability<N> {
    /// Whether every component can be told apart.
    pub fn identifiable(&self) -> bool {
        self.rank == N
    }

    /// The components that are unseen by themselves: those whose axis lies in the span of the
    /// [`unseen`](Self::unseen) directions (a level platform's `q_z` and `b_z`, whichever basis
    /// of that plane the directions are), in the components' order. These are the names to give
    /// [`Ekf::with_considered`](crate::Ekf::with_considered), so that a filter keeps their
    /// prior's sigma instead of learning them from its own linearisation. A combination that is
    /// unseen while each of its components is seen (a product's factors) names none.
    pub fn unseen_components(&self) -> Vec<&'static str> {
        // An orthonormal basis of the unseen span (Gram-Schmidt), then each axis's projection on it.
        let mut basis: Vec<SVector<f64, N>> = Vec::new();
        for v in &self.unseen {
            let rest = basis.iter().fold(*v, |r, b| r - b * b.dot(v));
            if rest.norm() > 1e-6 {
                basis.push(rest.normalize());
            }
        }
        (0..N).filter(|&i| basis.iter().map(|b| b[i] * b[i]).sum::<f64>() > 1.0 - 1e-6).map(|i| self.names[i]).collect()
    }

    /// The verdict in the model's names: "identifiable", or each unseen direction, as a single
    /// component ("d: not identifiable from these outputs") or a combination ("b and d trade
    /// against each other: 0.71 b + 0.71 d"); "undecided" when the horizon gave fewer rows than
    /// components.
    pub fn verdict(&self) -> String {
        if self.identifiable() {
            return format!(
                "identifiable (rank {N} of {N} at {} random points, tolerance {:.0e})",
                self.points, self.tolerance
            );
        }
        let mut lines = Vec::new();
        if self.rows < N {
            // A short horizon is not a structural deficiency: say so before naming directions.
            lines.push(format!(
                "too few outputs to decide: {} rows for {N} components, so the rank cannot reach \
                 {N} (take more steps)",
                self.rows
            ));
        }
        for v in &self.unseen {
            let terms = super::terms(v.iter().copied(), &self.names);
            match terms.as_slice() {
                [(_, name)] => lines.push(format!("{name}: not identifiable from these outputs")),
                _ => {
                    let names: Vec<&str> = terms.iter().map(|t| t.1).collect();
                    lines.push(format!(
                        "{} trade against each other: {} is never seen",
                        names.join(" and "),
                        super::combination(&terms)
                    ));
                }
            }
        }
        for (v, _) in self.unseen.iter().zip(&self.scaling).filter(|(_, s)| **s) {
            let names: Vec<&str> = super::terms(v.iter().copied(), &self.names).iter().map(|t| t.1).collect();
            lines.push(format!(
                "{} enter only as a product or ratio (the direction scales them): an online filter \
                 holding them in their own units turns its Jacobians along it and becomes \
                 overconfident there; declare them #[positive], so that it holds their \
                 logarithms, in which the direction stays unseen, or fix all but one",
                names.join(" and ")
            ));
        }
        let alone = self.unseen_components();
        if self.rows >= N && !alone.is_empty() {
            lines.push(format!(
                "a filter linearised at its moving estimate still learns {} from its own Jacobians \
                 and becomes overconfident there; consider them (`with_considered(&[{}])`), so that \
                 it keeps their prior's sigma",
                alone.join(" and "),
                alone.iter().map(|n| format!("\"{n}\"")).collect::<Vec<_>>().join(", ")
            ));
        }
        let verdict = if self.rows < N { "undecided" } else { "not identifiable" };
        format!("{verdict} (rank {} of {N}): {}", self.rank, lines.join("; "))
    }
}

/// Tests the filter's augmented system with observation `O`: `points` random points around the
/// filter's estimate (each degree of freedom moved through the chart by `spread` times its sigma,
/// or its size where the sigma is zero), each followed for `steps` steps of `dt` under random
/// inputs and data from `input` and `data`. Works for every filter kind, on its tangent space and
/// in its own coordinates (theta for a transformed parameter); the columns are scaled by the
/// filter's sigmas, as in the Gramian.
#[allow(clippy::too_many_arguments)]
pub fn identifiability<
    K,
    O,
    const NX: usize,
    const NU: usize,
    const NP: usize,
    const M: usize,
    const N: usize,
    const NZ: usize,
    const ND: usize,
>(
    ekf: &K,
    _observation: Observed<O, NZ, ND>,
    mut input: impl FnMut(&mut StdRng) -> InputOf<K, NX, NU, NP, M, N>,
    mut data: impl FnMut(&mut StdRng) -> O::Data,
    steps: usize,
    dt: f64,
    points: usize,
    spread: f64,
    rng: &mut StdRng,
) -> Identifiability<N>
where
    K: KalmanFilter<NX, NU, NP, M, N>,
    O: Observation<NX, NP, NZ, ND>,
{
    let names = <K::Tangent as NamedVector<N>>::NAMES;
    let tolerance = 1e-9;
    let centre = ekf.mean();
    let sigma = ekf.covariance().diagonal().map(f64::sqrt);
    // A component's size where its sigma is zero: a rotation's axes are of order one radian.
    let size = |t: usize| K::CHART.plain_index(t).map_or(1.0, |i| centre[i].abs().max(1.0));
    let scale = SVector::<f64, N>::from_fn(|t, _| if sigma[t] > 0.0 { sigma[t] } else { size(t) });
    // The point of the largest rank so far: the rank, the rows, their SVD and the mean there.
    let mut best: Option<(usize, usize, Svd, SVector<f64, M>)> = None;
    for _ in 0..points.max(1) {
        let mut at = ekf.clone();
        let offset = SVector::<f64, N>::from_fn(|t, _| {
            let n: f64 = StandardNormal.sample(rng);
            spread * scale[t] * n
        });
        if at.retract(&offset).is_err() {
            continue;
        }
        let point = *at.mean();
        let mut rows: Vec<f64> = Vec::new();
        let mut phi = nalgebra::SMatrix::<f64, N, N>::identity();
        let mut count = 0;
        for _ in 0..=steps {
            let d = data(rng);
            let (_, h) = at.observation_jacobian::<O, NZ, ND>(&d);
            let o = h * phi * nalgebra::SMatrix::<f64, N, N>::from_diagonal(&scale);
            if o.iter().all(|v| v.is_finite()) {
                for r in 0..NZ {
                    rows.extend(o.row(r).iter());
                    count += 1;
                }
            }
            let u = input(rng);
            phi = at.transition_jacobian(&u, dt) * phi;
            // The mean moves on (the parameters stay, their zero dynamics); its covariance is not read.
            if at.predict(&u, dt).is_err() {
                break;
            }
        }
        // Zero rows up to N: a thin SVD of fewer rows than columns has fewer right singular
        // vectors than N, and would miss the null space (or name a seen direction as unseen).
        let filled = count.max(N);
        rows.resize(filled * N, 0.0);
        let svd = DMatrix::from_row_slice(filled, N, &rows).svd(false, true);
        let largest = svd.singular_values.iter().copied().fold(0.0, f64::max);
        let rank = svd.singular_values.iter().filter(|&&s| s > tolerance * largest).count();
        if best.as_ref().is_none_or(|(r, _, _, _)| rank > *r) {
            best = Some((rank, count, svd, point));
        }
    }
    let Some((rank, rows, svd, point)) = best else {
        return Identifiability { names, rank: 0, points, tolerance, rows: 0, unseen: Vec::new(), scaling: Vec::new() };
    };
    // The right singular vectors of the smallest singular values span what is never seen.
    let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
    order.sort_by(|&a, &b| svd.singular_values[a].total_cmp(&svd.singular_values[b]));
    // In the model's own units (D v, normalised), as the Gramian reports its directions.
    let unseen = match &svd.v_t {
        Some(vt) => order
            .iter()
            .take(N - rank)
            // Never zero: vt's rows are unit vectors and every scale is positive (a zero sigma is
            // replaced by the component's size).
            .map(|&i| SVector::<f64, N>::from_fn(|c, _| vt[(i, c)] * scale[c]).normalize())
            .collect(),
        None => Vec::new(),
    };
    let scaling = unseen.iter().map(|v| scales::<K, NX, NU, NP, M, N>(v, &point)).collect();
    Identifiability { names, rank, points, tolerance, rows, unseen, scaling }
}

type Svd = nalgebra::SVD<f64, nalgebra::Dyn, nalgebra::Dyn>;

/// Whether the unit direction `v` moves the components it names (those `terms` names) in
/// proportion to their values at `point`, to 10 %: at least two of them, each a parameter held in
/// its own units (no rotation, no transform) and not zero.
fn scales<K, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>(
    v: &SVector<f64, N>,
    point: &SVector<f64, M>,
) -> bool
where
    K: KalmanFilter<NX, NU, NP, M, N>,
{
    let mut ratios = Vec::new();
    for (t, w) in v.iter().enumerate().filter(|(_, w)| w.abs() > super::NAMED_WEIGHT) {
        match K::CHART.plain_index(t) {
            Some(i) if i >= NX && K::component_transform(i) == Transform::Identity && point[i] != 0.0 => {
                ratios.push((w / point[i]).abs())
            }
            _ => return false,
        }
    }
    let (lo, hi) = ratios.iter().fold((f64::INFINITY, 0.0_f64), |(lo, hi), r| (lo.min(*r), hi.max(*r)));
    ratios.len() >= 2 && hi <= 1.1 * lo
}
