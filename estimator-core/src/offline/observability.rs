//! Observability along a trajectory, from the Jacobians the filter used: the observability
//! Gramian of the augmented state over a time window,
//!
//! W = sum_k Phi_k' H_k' R_k^-1 H_k Phi_k, Phi_k = J_k-1 ... J_k0,
//!
//! the information the window's measurements carry about the state at the window's start. It is
//! scaled by the filter's standard deviations there, W~ = D W D with D = diag(sigma), so that an
//! eigenvalue of 1 means "as much information along this direction as the prior had": the
//! verdicts do not depend on the units. Process noise is left out, as in the classical Gramian:
//! it tells what the data can pin down, not how fast the filter forgets.
//!
//! [`gramian`] takes the Jacobians the filter took, at its moving estimates, which can see
//! directions no trajectory of the model can ([`gramian_smoothed`] says why); [`gramian_smoothed`]
//! takes them along the iterated smoother's trajectory, and a recording re-linearised along any
//! other (the truth of a simulation: [`Recorder::relinearised`]) goes to [`gramian`].

use super::OfflineError;
use super::record::{Point, Recorder, Recording};
use super::smoother::{Iterations, smooth_iterated};
use crate::filter::KalmanFilter;
use nalgebra::{SMatrix, SVector};

/// What a window's data alone say about one component.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// The data alone would pin it to less than half its sigma at the window's start.
    Observable,
    /// The data pin it down, but only to between half and twice its sigma at the start.
    Weak,
    /// The data alone leave it at more than twice its sigma at the start (less than a quarter of
    /// the prior's information), or it moves along a direction they do not see at all.
    NotObservable,
    /// Its variance at the window's start is zero: nothing is left to learn.
    Known,
}

/// The observability of the augmented state over one time window.
#[derive(Debug, Clone, PartialEq)]
pub struct Observability<const N: usize> {
    /// The augmented components' names.
    pub names: [&'static str; N],
    /// The window's first and last recorded times \[s\].
    pub from: f64,
    /// See `from`.
    pub to: f64,
    /// Measurements fused in the window.
    pub updates: usize,
    /// The scaled Gramian W~.
    pub gramian: SMatrix<f64, N, N>,
    /// W~'s eigenvalues, smallest first.
    pub eigenvalues: SVector<f64, N>,
    /// The matching unit eigenvectors, as columns: directions in the scaled state.
    pub directions: SMatrix<f64, N, N>,
    /// The filter's sigmas at the window's start, the scale D.
    pub scale: SVector<f64, N>,
    /// sqrt([(I + W~)^-1]_ii): the fraction of each component's sigma that would remain after the
    /// window's measurements, from a prior of the filter's sigmas at the start and no process noise
    /// (the runtime rule "sigma shrinks", predicted).
    pub sigma_ratio: SVector<f64, N>,
    /// sqrt([W~^+]_ii): the Cramer-Rao sigma from the window's data alone, in units of the sigma
    /// at the start; infinite for a component on a direction the data do not see.
    pub data_ratio: SVector<f64, N>,
    /// Which components had zero variance at the start.
    pub known: [bool; N],
}

impl<const N: usize> Observability<N> {
    /// The numerical rank of W~: eigenvalues above 1e-9 of the largest.
    pub fn rank(&self) -> usize {
        let largest = self.eigenvalues[N - 1];
        if largest <= 0.0 {
            return 0;
        }
        self.eigenvalues.iter().filter(|&&l| l > 1e-9 * largest).count()
    }

    /// The condition number of W~ (infinite when it is singular).
    pub fn condition(&self) -> f64 {
        let (smallest, largest) = (self.eigenvalues[0], self.eigenvalues[N - 1]);
        if smallest <= 0.0 || self.rank() < N { f64::INFINITY } else { largest / smallest }
    }

    /// The smallest singular value of the scaled observability matrix, sqrt(smallest eigenvalue of W~).
    pub fn smallest_singular_value(&self) -> f64 {
        self.eigenvalues[0].max(0.0).sqrt()
    }

    /// Each component's verdict, in state order.
    pub fn verdicts(&self) -> [Verdict; N] {
        core::array::from_fn(|i| match self.data_ratio[i] {
            _ if self.known[i] => Verdict::Known,
            r if r < 0.5 => Verdict::Observable,
            r if r <= 2.0 => Verdict::Weak,
            _ => Verdict::NotObservable,
        })
    }

    /// The `k`-th least observable direction (0: the least) in the model's own units (D v,
    /// normalised), as a combination of the components' names with weights above 0.1, largest
    /// first: for example "0.71 x - 0.71 d", the position and the lidar offset traded one for one.
    pub fn direction(&self, k: usize) -> String {
        let v = self.directions.column(k.min(N - 1)).component_mul(&self.scale);
        let v = if v.norm() > 0.0 { v.normalize() } else { v };
        super::combination(&super::terms(v.iter().copied(), &self.names))
    }

    /// A report in the model's own names: one line per component, then the least observable
    /// direction when it is weakly pinned down.
    pub fn report(&self) -> String {
        let mut out = format!(
            "over {:.1} s to {:.1} s ({} updates): rank {} of {N}, condition {:.2e}, smallest singular value {:.3}\n",
            self.from,
            self.to,
            self.updates,
            self.rank(),
            self.condition(),
            self.smallest_singular_value()
        );
        let why = if self.updates == 0 { " (no measurement in the window)" } else { "" };
        for (i, verdict) in self.verdicts().iter().enumerate() {
            let (name, r, d) = (self.names[i], self.sigma_ratio[i], self.data_ratio[i]);
            let line = match verdict {
                Verdict::Known => format!("  {name}: known exactly (zero variance at the start)\n"),
                Verdict::Observable => {
                    format!("  {name}: observable (data alone: {d:.3} of its sigma at the start; with it: {r:.3})\n")
                }
                Verdict::Weak => {
                    format!(
                        "  {name}: weakly observable (data alone: {d:.3} of its sigma at the start; with it: {r:.3})\n"
                    )
                }
                Verdict::NotObservable if r < 0.95 => format!(
                    "  {name}: not observable from the data in {:.1}-{:.1} s (data alone: {d:.3} of its sigma at \
                     the start); its sigma shrinks to {r:.3} only through the others' priors\n",
                    self.from, self.to
                ),
                Verdict::NotObservable => format!(
                    "  {name}: not observable in {:.1}-{:.1} s{why} (sigma stays at {r:.3} of its start)\n",
                    self.from, self.to
                ),
            };
            out.push_str(&line);
        }
        if self.eigenvalues[0] < 1.0 {
            out.push_str(&format!(
                "  least observable direction: {} (information {:.2e} of the prior's)\n",
                self.direction(0),
                self.eigenvalues[0]
            ));
        }
        out
    }
}

/// The first recorded point with `from <= time <= to`: where a window starts.
fn window_start<const M: usize, const N: usize>(
    points: &[Point<M, N>],
    from: f64,
    to: f64,
) -> Result<usize, OfflineError> {
    let first = points.iter().position(|p| p.time >= from).filter(|&i| points[i].time <= to);
    first.ok_or(OfflineError::EmptyWindow { from, to })
}

/// The observability over the recorded points with `from <= time <= to`.
pub fn gramian<const M: usize, const N: usize>(
    recording: &Recording<M, N>,
    from: f64,
    to: f64,
) -> Result<Observability<N>, OfflineError> {
    let points = &recording.points;
    let first = window_start(points, from, to)?;
    let mut last = first;
    let mut phi = SMatrix::<f64, N, N>::identity();
    let mut w = SMatrix::<f64, N, N>::zeros();
    let mut updates = 0;
    for (k, point) in points.iter().enumerate().skip(first) {
        if point.time > to {
            break;
        }
        if k > first {
            phi = recording.transitions[k - 1].jacobian * phi;
        }
        if point.updates > 0 {
            w += phi.transpose() * point.information * phi;
            updates += point.updates;
        }
        last = k;
    }
    let start = points[first].covariance.diagonal();
    let known: [bool; N] = core::array::from_fn(|i| start[i] <= 0.0);
    let d = SVector::<f64, N>::from_fn(|i, _| if known[i] { 0.0 } else { start[i].sqrt() });
    let scaled = SMatrix::<f64, N, N>::from_fn(|i, j| d[i] * w[(i, j)] * d[j]);
    let scaled = (scaled + scaled.transpose()) * 0.5;
    let (values, vectors) = crate::covariance::symmetric_eigen(&scaled);
    let mut order: [usize; N] = core::array::from_fn(|i| i);
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let eigenvalues = SVector::<f64, N>::from_fn(|i, _| values[order[i]]);
    let directions = SMatrix::<f64, N, N>::from_fn(|i, j| vectors[(i, order[j])]);
    // (I + W~)^-1 from the eigen-decomposition: V diag(1 / (1 + lambda)) V'.
    let sigma_ratio = SVector::<f64, N>::from_fn(|i, _| {
        (0..N).map(|j| directions[(i, j)].powi(2) / (1.0 + eigenvalues[j].max(0.0))).sum::<f64>().sqrt()
    });
    // W~^+ over the directions the data see; a component with weight on the others is not seen.
    let tol = 1e-9 * eigenvalues[N - 1].max(0.0);
    let data_ratio = SVector::<f64, N>::from_fn(|i, _| {
        let unseen: f64 = (0..N).filter(|&j| eigenvalues[j] <= tol).map(|j| directions[(i, j)].powi(2)).sum();
        // Without information every eigenvalue is at most tol = 0, and every component unseen.
        if unseen > 1e-6 {
            return f64::INFINITY;
        }
        (0..N)
            .filter(|&j| eigenvalues[j] > tol)
            .map(|j| directions[(i, j)].powi(2) / eigenvalues[j])
            .sum::<f64>()
            .sqrt()
    });
    Ok(Observability {
        names: recording.names,
        from: points[first].time,
        to: points[last].time,
        updates,
        gramian: scaled,
        eigenvalues,
        directions,
        scale: d,
        sigma_ratio,
        data_ratio,
        known,
    })
}

/// The observability over `from <= time <= to` with every Jacobian taken along the iterated
/// smoother's trajectory ([`smooth_iterated`]) instead of the filter's moving estimates.
///
/// Linearising at the moving estimate manufactures information: two gains that enter only as
/// their product, estimated online, are each re-estimated at every step, and Jacobians taken at
/// ever new values of the two span directions no constant pair can tell apart, so [`gramian`]
/// finds them both observable. Along one trajectory of the model, with its constant parameters
/// constant, the Gramian sees only what the data can: the product case is rank deficient, and the
/// least observable direction names the combination. Fails as the iterated smoother and
/// [`Recorder::relinearised`] do.
pub fn gramian_smoothed<K, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>(
    recorder: &Recorder<K, NX, NU, NP, M, N>,
    from: f64,
    to: f64,
) -> Result<Observability<N>, OfflineError>
where
    K: KalmanFilter<NX, NU, NP, M, N>,
{
    gramian(&along_smoothed(recorder)?, from, to)
}

/// The recording re-linearised along the iterated smoother's trajectory.
fn along_smoothed<K, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>(
    recorder: &Recorder<K, NX, NU, NP, M, N>,
) -> Result<Recording<M, N>, OfflineError>
where
    K: KalmanFilter<NX, NU, NP, M, N>,
{
    let smoothed = smooth_iterated(recorder, Iterations::default())?;
    let nominal: Vec<SVector<f64, M>> = smoothed.points.iter().map(|p| p.mean).collect();
    recorder.relinearised(&nominal)
}

/// Where a filter claims more than its data can give: over a window, the filter's covariance at
/// its end set against a consistent filter's along a trajectory that cannot manufacture
/// information. That filter starts from the filter's covariance at the window's start and runs
/// the covariance recursion alone along the trajectory: each predict P = J P J' + Q_k with J taken
/// along the trajectory and Q_k the filter's own step noise (its predicted covariance less
/// J_k P_k J_k' in its own Jacobian), each update P = (P^-1 + I_k)^-1 with the information I_k of
/// the measurements taken along the trajectory. Where the filter's covariance is smaller than that
/// one along a direction, its sigma there is not believable: the information came from its
/// linearisation at moving estimates, not from the data. Along the filter's own estimates (its
/// own recording given twice) the two recursions are one, and the ratio is 1; for a filter with
/// rotations nearly so, since the recursion leaves out the covariance's reset after each update
/// (the attitude filter against itself: 0.94, a bias of 6 % against the threshold's 30 %).
#[derive(Debug, Clone, PartialEq)]
pub struct Overconfidence<const N: usize> {
    /// The augmented components' names.
    pub names: [&'static str; N],
    /// The window's first and last recorded times \[s\].
    pub from: f64,
    /// See `from`.
    pub to: f64,
    /// The smallest ratio, over every direction at the window's end, of the filter's sigma to a
    /// consistent filter's: sqrt of the smallest eigenvalue of the one covariance against the
    /// other.
    pub ratio: f64,
    /// The direction of that ratio, in the components' own units (normalised).
    pub direction: SVector<f64, N>,
}

/// A sigma below this share of a consistent filter's is overconfident: the NEES along it twice
/// what it should be. A filter in coordinates where its model is nearly linear stays above 0.9
/// (a product's factors in log coordinates: 0.92 to 1.00 over 12 runs).
pub const OVERCONFIDENT: f64 = 0.7;

impl<const N: usize> Overconfidence<N> {
    /// Whether the filter's sigma along some direction is below [`OVERCONFIDENT`] of a
    /// consistent filter's.
    pub fn overconfident(&self) -> bool {
        self.ratio < OVERCONFIDENT
    }

    /// [`direction`](Self::direction) as a combination of the components' names: "0.71 gain -
    /// 0.71 inv_inertia".
    pub fn combination(&self) -> String {
        super::combination(&super::terms(self.direction.iter().copied(), &self.names))
    }

    /// One line: the verdict, the ratio and the direction.
    pub fn report(&self) -> String {
        if self.overconfident() {
            format!(
                "over {:.1} s to {:.1} s: OVERCONFIDENT: along {} the filter's sigma is {:.3} of what its data allow; \
                 the rest came from its linearisation, not from the data, and its sigmas there are not to be believed",
                self.from,
                self.to,
                self.combination(),
                self.ratio
            )
        } else {
            format!(
                "over {:.1} s to {:.1} s: no direction claims more than the data give (smallest ratio {:.3}, along {})",
                self.from,
                self.to,
                self.ratio,
                self.combination()
            )
        }
    }
}

/// The [`Overconfidence`] of the filter that made `recording` over its points with
/// `from <= time <= to`, against a consistent filter along the trajectory `along` was
/// re-linearised on ([`Recorder::relinearised`]: the smoother's, or a simulation's truth; see
/// [`overconfidence_smoothed`]). Fails for an empty window, recordings of different lengths, or
/// where a covariance cannot be factored (a component known exactly, with zero variance).
pub fn overconfidence<const M: usize, const N: usize>(
    recording: &Recording<M, N>,
    along: &Recording<M, N>,
    from: f64,
    to: f64,
) -> Result<Overconfidence<N>, OfflineError> {
    let points = &recording.points;
    if along.points.len() != points.len() || along.transitions.len() != recording.transitions.len() {
        return Err(OfflineError::TrajectoryLength { expected: points.len(), given: along.points.len() });
    }
    let first = window_start(points, from, to)?;
    let singular = |what| OfflineError::Singular { what };
    let mut p = points[first].covariance;
    let mut last = first;
    for k in first + 1..points.len() {
        if points[k].time > to {
            break;
        }
        // The filter's own step noise, and the step along the trajectory.
        let own = &recording.transitions[k - 1];
        let q = own.covariance - own.jacobian * points[k - 1].covariance * own.jacobian.transpose();
        let j = along.transitions[k - 1].jacobian;
        p = j * p * j.transpose() + (q + q.transpose()) * 0.5;
        // The update in information form, P (I + I_k P)^-1 = L (I + L' I_k L)^-1 L' with P = L L'.
        if along.points[k].updates > 0 {
            let l = p.cholesky().ok_or(singular("the consistent filter's covariance"))?.l();
            let k_ = SMatrix::<f64, N, N>::identity() + l.transpose() * along.points[k].information * l;
            p = l * k_.cholesky().ok_or(singular("an update's information"))?.solve(&l.transpose());
        }
        p = (p + p.transpose()) * 0.5;
        last = k;
    }
    let f = points[last].covariance;
    // The eigenvalues of F against C = P: those of L^-1 F L^-T, with C = L L'.
    let l = p.cholesky().ok_or(singular("the consistent filter's covariance"))?.l();
    let inv_l = l.try_inverse().ok_or(singular("the consistent filter's factor"))?;
    let (values, vectors) = crate::covariance::symmetric_eigen(&(inv_l * f * inv_l.transpose()));
    let smallest = (0..N).min_by(|&a, &b| values[a].total_cmp(&values[b])).unwrap_or(0);
    let direction = inv_l.transpose() * vectors.column(smallest);
    let direction = if direction.norm() > 0.0 { direction.normalize() } else { direction };
    Ok(Overconfidence {
        names: recording.names,
        from: points[first].time,
        to: points[last].time,
        ratio: values[smallest].max(0.0).sqrt(),
        direction,
    })
}

/// [`overconfidence`] along the iterated smoother's trajectory, as [`gramian_smoothed`] takes its
/// Gramian. Fails as the iterated smoother and [`Recorder::relinearised`] do (the smoother does not
/// converge where a direction is unobservable and moves: give a simulation's truth to
/// [`overconfidence`] then).
pub fn overconfidence_smoothed<K, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>(
    recorder: &Recorder<K, NX, NU, NP, M, N>,
    from: f64,
    to: f64,
) -> Result<Overconfidence<N>, OfflineError>
where
    K: KalmanFilter<NX, NU, NP, M, N>,
{
    overconfidence(recorder.recording(), &along_smoothed(recorder)?, from, to)
}

/// The observability over sliding windows of `window` seconds, one ending every `every` seconds
/// from `window` on: the smallest singular value over time is the picture to look at.
pub fn over_time<const M: usize, const N: usize>(
    recording: &Recording<M, N>,
    window: f64,
    every: f64,
) -> Vec<Observability<N>> {
    let end = recording.points.last().map_or(0.0, |p| p.time);
    let mut out = Vec::new();
    let mut t = window.min(end);
    while t <= end + 1e-9 && every > 0.0 {
        if let Ok(o) = gramian(recording, t - window, t) {
            out.push(o);
        }
        t += every;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chart::Chart;
    use crate::model::Transform;
    use crate::offline::record::Transition;

    const DT: f64 = 0.5;

    /// A position and a velocity, x(k+1) = x(k) + DT v(k), the position read with variance `r`:
    /// points at t = 0, 0.5, ..., 3 with [1, 1, 0, 2, 1, 1, 1] readings, the sigmas at t = 0.5
    /// (2 and `v_sigma`) the window's scale.
    fn recording(r: f64, v_sigma: f64) -> Recording<2, 2> {
        let readings = [1, 1, 0, 2, 1, 1, 1];
        let f = SMatrix::<f64, 2, 2>::new(1.0, DT, 0.0, 1.0);
        let covariance = SMatrix::<f64, 2, 2>::from_diagonal(&SVector::from([4.0, v_sigma * v_sigma]));
        let points = readings
            .iter()
            .enumerate()
            .map(|(k, &updates)| Point {
                time: k as f64 * DT,
                mean: SVector::zeros(),
                covariance,
                information: SMatrix::from_fn(|i, j| if i + j == 0 { updates as f64 / r } else { 0.0 }),
                updates,
            })
            .collect();
        let transitions = (0..6).map(|_| Transition { jacobian: f, mean: SVector::zeros(), covariance }).collect();
        Recording {
            names: ["x", "v"],
            chart: Chart::new(&[], &[false; 2]),
            transforms: [Transform::Identity; 2],
            points,
            transitions,
            innovations: Vec::new(),
            considered: [false; 2],
            considered_world: [false; 2],
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs()
    }

    /// The window t in [0.3, 2.5] starts at t = 0.5 and ends at 2.5 inclusive: readings at
    /// steps a = 0, 2, 3, 4 from its start (2 at a = 2), each H Phi = [1, a DT], so that
    /// W = sum_a n_a [[1, a DT], [a DT, (a DT)^2]] / r = [[5, 5.5], [5.5, 8.25]] / r, and with
    /// D = diag(2, 0.5), W~ = [[20, 5.5], [5.5, 2.0625]] * 10 / r. Its eigenvalues, (I + W~)^-1 and
    /// W~^-1 from the 2x2 formulas; an r of 1e7 (every eigenvalue below 1e-5) as well.
    #[test]
    fn a_window_s_gramian_is_the_sum_over_its_readings_of_the_propagated_information() {
        for r in [0.1, 1e7] {
            let o = gramian(&recording(r, 0.5), 0.3, 2.5).unwrap();
            assert_eq!((o.from, o.to, o.updates), (0.5, 2.5, 5));
            let (a, b, c) = (20.0 / r, 5.5 / r, 2.0625 / r);
            for (i, j, w) in [(0, 0, a), (0, 1, b), (1, 0, b), (1, 1, c)] {
                assert!(close(o.gramian[(i, j)], w), "W~[{i}{j}] = {} against {w}", o.gramian[(i, j)]);
            }
            let (mean, radius) = ((a + c) / 2.0, (((a - c) / 2.0).powi(2) + b * b).sqrt());
            assert!(close(o.eigenvalues[0], mean - radius) && close(o.eigenvalues[1], mean + radius));
            let det = (1.0 + a) * (1.0 + c) - b * b;
            assert!(close(o.sigma_ratio[0], ((1.0 + c) / det).sqrt()));
            assert!(close(o.sigma_ratio[1], ((1.0 + a) / det).sqrt()));
            let det = a * c - b * b;
            assert!(close(o.data_ratio[0], (c / det).sqrt()) && close(o.data_ratio[1], (a / det).sqrt()));
            assert_eq!((o.scale, o.known, o.rank()), (SVector::from([2.0, 0.5]), [false; 2], 2));
            // The eigenvectors: W~ v = lambda v, unit length.
            for k in 0..2 {
                let v = o.directions.column(k);
                assert!((o.gramian * v - v * o.eigenvalues[k]).norm() <= 1e-12 * o.eigenvalues[1]);
                assert!((v.norm() - 1.0).abs() <= 1e-12);
            }
        }
    }

    /// One time with two readings (t = 1.5, the window [1.2, 1.6]): W~ = diag(2 * 10 * 4, 0), the
    /// position seen to 1 / sqrt(80) of its sigma, the velocity not at all (its sigma stays);
    /// a velocity known exactly is known, and the position seen as before.
    #[test]
    fn a_single_time_sees_the_read_component_only() {
        let o = gramian(&recording(0.1, 0.5), 1.2, 1.6).unwrap();
        assert_eq!((o.from, o.to, o.updates, o.rank()), (1.5, 1.5, 2, 1));
        assert!(close(o.data_ratio[0], 80f64.sqrt().recip()) && o.data_ratio[1] == f64::INFINITY);
        assert!(close(o.sigma_ratio[0], 81f64.sqrt().recip()) && close(o.sigma_ratio[1], 1.0));
        assert_eq!(o.verdicts(), [Verdict::Observable, Verdict::NotObservable]);
        assert_eq!(o.condition(), f64::INFINITY);
        let known = gramian(&recording(0.1, 0.0), 1.2, 1.6).unwrap();
        assert_eq!((known.known, known.scale), ([false, true], SVector::from([2.0, 0.0])));
        assert!(close(known.data_ratio[0], 80f64.sqrt().recip()));
        assert_eq!(known.verdicts(), [Verdict::Observable, Verdict::Known]);
        // No reading in the window (t = 1.0 alone): nothing is seen, rank 0.
        let none = gramian(&recording(0.1, 0.5), 0.9, 1.1).unwrap();
        assert_eq!((none.updates, none.rank()), (0, 0));
        assert_eq!(none.data_ratio, SVector::from([f64::INFINITY; 2]));
        assert!(none.report().contains("x: not observable in 1.0-1.0 s (no measurement in the window)"));
    }

    #[test]
    fn a_window_between_two_times_is_empty() {
        let err = gramian(&recording(0.1, 0.5), 1.1, 1.4).unwrap_err();
        assert!(matches!(err, OfflineError::EmptyWindow { from: 1.1, to: 1.4 }), "{err:?}");
        assert!(gramian(&recording(0.1, 0.5), 3.1, 9.0).is_err());
    }

    /// Windows of 1 s ending every second from 1 s to the recording's end at 3 s (the last one
    /// ending exactly there); a window longer than the recording is the whole of it; a step of
    /// zero gives none.
    #[test]
    fn sliding_windows_end_every_step_up_to_the_recording_s_end() {
        let rec = recording(0.1, 0.5);
        let windows: Vec<(f64, f64)> = over_time(&rec, 1.0, 1.0).iter().map(|o| (o.from, o.to)).collect();
        assert_eq!(windows, [(0.0, 1.0), (1.0, 2.0), (2.0, 3.0)]);
        let whole: Vec<(f64, f64)> = over_time(&rec, 10.0, 1.0).iter().map(|o| (o.from, o.to)).collect();
        assert_eq!(whole, [(0.0, 3.0)]);
        assert!(over_time(&rec, 1.0, 0.0).is_empty());
    }

    /// An observability with the given eigenvalues (smallest first) and ratios, the directions the
    /// axes, every scale 1.
    fn with<const N: usize>(eigenvalues: [f64; N], data: [f64; N], sigma: [f64; N]) -> Observability<N> {
        Observability {
            names: core::array::from_fn(|i| ["a", "b", "c", "d", "e"][i]),
            from: 1.0,
            to: 2.0,
            updates: 3,
            gramian: SMatrix::from_diagonal(&SVector::from(eigenvalues)),
            eigenvalues: SVector::from(eigenvalues),
            directions: SMatrix::identity(),
            scale: SVector::repeat(1.0),
            sigma_ratio: SVector::from(sigma),
            data_ratio: SVector::from(data),
            known: [false; N],
        }
    }

    /// The rank counts eigenvalues above 1e-9 of the largest, also where the largest is small; the
    /// condition is infinite where the rank is short, even with a smallest eigenvalue above zero.
    #[test]
    fn rank_and_condition_count_eigenvalues_against_the_largest() {
        assert_eq!(with([0.5, 2.0], [0.0; 2], [0.0; 2]).condition(), 4.0);
        assert_eq!(with([0.5, 2.0], [0.0; 2], [0.0; 2]).rank(), 2);
        assert_eq!(with([2e-15, 1e-6], [0.0; 2], [0.0; 2]).rank(), 2);
        assert!(close(with([2e-15, 1e-6], [0.0; 2], [0.0; 2]).condition(), 5e8));
        assert_eq!(with([1e-12, 1.0], [0.0; 2], [0.0; 2]).rank(), 1);
        // 1e-9 of the largest itself is not counted.
        assert_eq!(with([1e-9, 1.0], [0.0; 2], [0.0; 2]).rank(), 1);
        assert_eq!(with([1e-12, 1.0], [0.0; 2], [0.0; 2]).condition(), f64::INFINITY);
        assert_eq!(with([-1e-17, 1.0], [0.0; 2], [0.0; 2]).condition(), f64::INFINITY);
        assert_eq!(with([0.0, 0.0], [0.0; 2], [0.0; 2]).rank(), 0);
        assert_eq!(with([0.25, 1.0], [0.0; 2], [0.0; 2]).smallest_singular_value(), 0.5);
        assert_eq!(with([-1e-17, 1.0], [0.0; 2], [0.0; 2]).smallest_singular_value(), 0.0);
    }

    /// The verdicts' bounds: below 0.5 observable, 0.5 to 2 (both included) weak, above that not
    /// observable; a zero variance known, whatever its ratio. The report says each in words.
    #[test]
    fn the_verdicts_and_the_report_follow_the_data_ratio() {
        let inf = f64::INFINITY;
        let mut o = with([0.5, 1.0, 2.0, 3.0, 4.0], [0.49, 0.5, 2.0, 2.01, inf], [0.4, 0.6, 0.5, 0.95, 1.0]);
        o.known[4] = true;
        assert_eq!(
            o.verdicts(),
            [Verdict::Observable, Verdict::Weak, Verdict::Weak, Verdict::NotObservable, Verdict::Known]
        );
        let expected = "over 1.0 s to 2.0 s (3 updates): rank 5 of 5, condition 8.00e0, smallest singular value 0.707\n\
             \x20 a: observable (data alone: 0.490 of its sigma at the start; with it: 0.400)\n\
             \x20 b: weakly observable (data alone: 0.500 of its sigma at the start; with it: 0.600)\n\
             \x20 c: weakly observable (data alone: 2.000 of its sigma at the start; with it: 0.500)\n\
             \x20 d: not observable in 1.0-2.0 s (sigma stays at 0.950 of its start)\n\
             \x20 e: known exactly (zero variance at the start)\n\
             \x20 least observable direction: 1.00 a (information 5.00e-1 of the prior's)\n";
        assert_eq!(o.report(), expected);
        // Not observable, the sigma shrinking through the others' priors; the least observable
        // direction left out once its information reaches the prior's.
        let o = with([1.0, 2.0], [inf, 0.1], [0.94, 0.1]);
        let report = o.report();
        assert!(report.contains(
            "  a: not observable from the data in 1.0-2.0 s (data alone: inf of its sigma at the start); \
             its sigma shrinks to 0.940 only through the others' priors\n"
        ));
        assert!(!report.contains("least observable"), "{report}");
    }

    /// A direction is turned into the model's units (D v), normalised, and named; an index past
    /// the last is the last.
    #[test]
    fn a_direction_is_named_in_the_model_s_units() {
        let mut o = with([1.0, 2.0], [0.0; 2], [0.0; 2]);
        o.directions = SMatrix::<f64, 2, 2>::new(0.6, -0.8, 0.8, 0.6);
        o.scale = SVector::from([1.0, 0.5]);
        // (0.6, 0.4) / |(0.6, 0.4)| = (0.83, 0.55).
        assert_eq!(o.direction(0), "0.83 a + 0.55 b");
        // (-0.8, 0.3) / 0.854 = (-0.94, 0.35), the largest turned positive.
        assert_eq!(o.direction(1), "0.94 a - 0.35 b");
        assert_eq!(o.direction(7), o.direction(1));
    }
}
