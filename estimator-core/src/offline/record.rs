//! A filter run kept step by step, for the smoother, the observability Gramian and the
//! innovation diagnostics. Recording never changes the filter: the recorder takes the same
//! Jacobians the filter takes, from the same estimate, before each step.

use crate::angle::wrap_angles;
use crate::chart::Chart;
use crate::error::EstimatorError;
use crate::filter::{InputOf, KalmanFilter, NoiseOf};
use crate::gate::Gate;
use crate::kernel::Innovation;
use crate::model::{NamedVector, Observation, Transform};
use nalgebra::{SMatrix, SVector};

/// The filter's moments at one time, after the updates at that time: the mean's `M` components and
/// the covariance's `N` degrees of freedom (M = N without rotations).
#[derive(Debug, Clone, PartialEq)]
pub struct Point<const M: usize, const N: usize> {
    /// Time since the recording started \[s\].
    pub time: f64,
    /// The filtered mean.
    pub mean: SVector<f64, M>,
    /// The filtered covariance.
    pub covariance: SMatrix<f64, N, N>,
    /// The information the updates at this time brought, the sum of H' R^-1 H, each H taken at
    /// the estimate the update started from.
    pub information: SMatrix<f64, N, N>,
    /// How many measurements were fused at this time.
    pub updates: usize,
}

/// One predict from a point to the next.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition<const M: usize, const N: usize> {
    /// J = df/dX on the tangent space, at the filtered mean the step started from.
    pub jacobian: SMatrix<f64, N, N>,
    /// The predicted mean.
    pub mean: SVector<f64, M>,
    /// The predicted covariance.
    pub covariance: SMatrix<f64, N, N>,
}

/// One measurement's innovation, whitened: e = L^-1 (z - h(x)) with S = L L', so that a
/// consistent filter gives independent standard normal components.
#[derive(Debug, Clone, PartialEq)]
pub struct InnovationRecord {
    /// Time of the measurement \[s\].
    pub time: f64,
    /// The observation's name.
    pub observation: &'static str,
    /// The whitened innovation, one entry per output.
    pub normalised: Vec<f64>,
    /// e' e, the NIS.
    pub nis: f64,
    /// Whether the measurement was fused (false: rejected by the gate).
    pub fused: bool,
}

/// A recorded run: `points[k]` and `points[k + 1]` are joined by `transitions[k]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording<const M: usize, const N: usize> {
    /// The names of the degrees of freedom, the covariance's rows.
    pub names: [&'static str; N],
    /// The filter's chart: how means are moved and compared (angles wrapped, rotations turned).
    pub chart: Chart<M, N>,
    /// How each mean component is held (theta for a `#[positive]` or `#[bounded]` parameter):
    /// what maps a recorded or smoothed mean back to its own units.
    pub transforms: [Transform; M],
    /// The filtered moments, one per time.
    pub points: Vec<Point<M, N>>,
    /// The predicts between them.
    pub transitions: Vec<Transition<M, N>>,
    /// Every measurement's whitened innovation, fused or gated out.
    pub innovations: Vec<InnovationRecord>,
    /// The tangent components the filter held ([`KalmanFilter::held`]): the smoothers hold them
    /// too.
    pub considered: [bool; N],
    /// The rotations' world axes the filter held, by their tangent slots.
    pub considered_world: [bool; N],
}

impl<const M: usize, const N: usize> Recording<M, N> {
    /// The projection that holds the filter's held directions at the mean `x`, or `None` where the
    /// filter held none.
    pub(crate) fn holding(&self, x: &SVector<f64, M>) -> Option<SMatrix<f64, N, N>> {
        let any = Chart::<M, N>::holds_any(&self.considered, &self.considered_world);
        any.then(|| self.chart.holding(&self.considered, &self.considered_world, x))
    }
}

/// One output of a fused measurement linearised at a point of the iterated smoother's trajectory:
/// its residual z (-) h(X), its row of H, and its noise variance. R is diagonal, so the outputs
/// can be fused one at a time.
#[derive(Debug, Clone)]
pub(crate) struct Linearised<const N: usize> {
    pub(crate) residual: f64,
    pub(crate) h: SVector<f64, N>,
    pub(crate) variance: f64,
}

/// What re-linearises a measurement at another estimate: `filter` is the filter moved there (with
/// P zero), `z` and `data` the measurement's values.
pub(crate) type Relinearise<K, const N: usize> = fn(&K, &[f64], &[f64]) -> Result<Vec<Linearised<N>>, EstimatorError>;

/// A fused measurement kept for the iterated smoother, which re-linearises it at each pass.
#[derive(Debug, Clone)]
pub(crate) struct Fused<K, const N: usize> {
    /// The recorded point it was fused at.
    pub(crate) point: usize,
    pub(crate) z: Vec<f64>,
    pub(crate) data: Vec<f64>,
    pub(crate) linearise: Relinearise<K, N>,
}

/// Runs a filter of any kind and records it. Use it as the filter itself: `predict`, `update`,
/// `update_gated`, then [`finish`](Self::finish). It also keeps the filter it started from, every
/// predict's input and step and every fused measurement, which the iterated smoother
/// ([`smooth_iterated`](super::smoother::smooth_iterated)) re-linearises.
///
/// # Example
///
/// The smoothed estimate at the start uses every later reading, so its sigma is below the
/// filter's there.
///
/// ```
/// use estimator_core::offline::{record::Recorder, smoother};
///
/// estimator_core::model! {
///     pub model Cart {
///         states { p, v }
///         inputs { a }
///         process(dt) {
///             p = p + dt * v;
///             v = v + dt * a;
///         }
///         observation Position() { reading = p; }
///         filter CartEkf estimates {}
///     }
/// }
/// # fn cart() -> CartEkf {
/// #     CartEkf::new(CartEkfInit {
/// #         mean: CartEkfAugmented { p: 0.0, v: 1.0 },
/// #         std: CartEkfAugmented { p: 0.1, v: 0.1 },
/// #         process_noise: estimator_core::ProcessNoise::default(),
/// #         input_noise: estimator_core::InputNoise::Density(CartInput { a: 0.1 }),
/// #         params: CartParams {},
/// #         measurement_noise: CartNoise { position: Position { reading: 0.05 } },
/// #     })
/// #     .expect("valid")
/// # }
/// let mut run = Recorder::new(cart());
/// for k in 1..=20 {
///     run.predict(&CartInput { a: 0.0 }, 0.1)?;
///     run.update(&Position { reading: 0.1 * k as f64 }, &PositionData {})?;
/// }
/// let (_, recording) = run.finish();
/// let smoothed = smoother::smooth(&recording)?;
/// let (first, filtered) = (&smoothed[0], &recording.points[0]);
/// assert!(first.covariance[(1, 1)] < filtered.covariance[(1, 1)]);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone)]
pub struct Recorder<K, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>
where
    K: KalmanFilter<NX, NU, NP, M, N>,
{
    ekf: K,
    recording: Recording<M, N>,
    pub(crate) start: K,
    /// `inputs[k]`: the input and the step of `transitions[k]`.
    pub(crate) inputs: Vec<(SVector<f64, NU>, f64)>,
    pub(crate) fused: Vec<Fused<K, N>>,
}

/// Re-linearises a fused measurement of observation `O` at `filter`'s mean.
fn relinearise<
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
    filter: &K,
    z: &[f64],
    data: &[f64],
) -> Result<Vec<Linearised<N>>, EstimatorError>
where
    K: KalmanFilter<NX, NU, NP, M, N>,
    O: Observation<NX, NP, NZ, ND, Noise = NoiseOf<K, NX, NU, NP, M, N>>,
{
    // The measurement was validated when it was fused; only the model can fail here.
    let data = O::Data::from_vector(&SVector::from_column_slice(data));
    let (predicted, h) = filter.observation_jacobian::<O, NZ, ND>(&data);
    if predicted.iter().chain(h.iter()).any(|a| !a.is_finite()) {
        return Err(EstimatorError::NonFiniteResult { step: "update", name: O::NAME });
    }
    let mut residual = SVector::<f64, NZ>::from_column_slice(z) - predicted;
    wrap_angles(&mut residual, &O::ANGLES);
    let std = O::noise_std(filter.measurement_noise()).to_vector();
    Ok((0..NZ)
        .map(|i| Linearised { residual: residual[i], h: h.row(i).transpose(), variance: std[i] * std[i] })
        .collect())
}

impl<K, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize> Recorder<K, NX, NU, NP, M, N>
where
    K: KalmanFilter<NX, NU, NP, M, N>,
{
    /// Starts recording at time 0, from the filter as it is.
    pub fn new(ekf: K) -> Self {
        let first = Point {
            time: 0.0,
            mean: *ekf.mean(),
            covariance: *ekf.covariance(),
            information: SMatrix::zeros(),
            updates: 0,
        };
        let (considered, considered_world) = ekf.held();
        let recording = Recording {
            names: <K::Tangent as NamedVector<N>>::NAMES,
            chart: K::CHART,
            transforms: core::array::from_fn(K::component_transform),
            points: vec![first],
            transitions: Vec::new(),
            innovations: Vec::new(),
            considered,
            considered_world,
        };
        Self { start: ekf.clone(), ekf, recording, inputs: Vec::new(), fused: Vec::new() }
    }

    /// The filter being recorded.
    pub fn filter(&self) -> &K {
        &self.ekf
    }

    /// The recording so far.
    pub fn recording(&self) -> &Recording<M, N> {
        &self.recording
    }

    /// The time of the latest point \[s\].
    pub fn time(&self) -> f64 {
        self.last().time
    }

    fn last(&self) -> &Point<M, N> {
        // `new` pushes the first point and nothing removes one.
        &self.recording.points[self.recording.points.len() - 1]
    }

    /// [`KalmanFilter::predict`], recorded as a new point. On an error nothing is recorded and the
    /// filter is unchanged.
    pub fn predict(&mut self, u: &InputOf<K, NX, NU, NP, M, N>, dt: f64) -> Result<(), EstimatorError> {
        let jacobian = self.ekf.transition_jacobian(u, dt);
        self.ekf.predict(u, dt)?;
        self.inputs.push((u.to_vector(), dt));
        let time = self.time() + dt;
        self.recording.transitions.push(Transition {
            jacobian,
            mean: *self.ekf.mean(),
            covariance: *self.ekf.covariance(),
        });
        self.recording.points.push(Point {
            time,
            mean: *self.ekf.mean(),
            covariance: *self.ekf.covariance(),
            information: SMatrix::zeros(),
            updates: 0,
        });
        Ok(())
    }

    /// [`KalmanFilter::update`], recorded at the latest point.
    pub fn update<O, const NZ: usize, const ND: usize>(
        &mut self,
        z: &O,
        data: &O::Data,
    ) -> Result<Innovation<NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND, Noise = NoiseOf<K, NX, NU, NP, M, N>>,
    {
        self.update_inner(z, data, None)
    }

    /// [`KalmanFilter::update_gated`], recorded at the latest point; a gated-out measurement's innovation
    /// is recorded too, marked not fused.
    pub fn update_gated<O, const NZ: usize, const ND: usize>(
        &mut self,
        z: &O,
        data: &O::Data,
        gate: Gate,
    ) -> Result<Innovation<NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND, Noise = NoiseOf<K, NX, NU, NP, M, N>>,
    {
        self.update_inner(z, data, Some(gate))
    }

    fn update_inner<O, const NZ: usize, const ND: usize>(
        &mut self,
        z: &O,
        data: &O::Data,
        gate: Option<Gate>,
    ) -> Result<Innovation<NZ>, EstimatorError>
    where
        O: Observation<NX, NP, NZ, ND, Noise = NoiseOf<K, NX, NU, NP, M, N>>,
    {
        let (_, h) = self.ekf.observation_jacobian::<O, NZ, ND>(data);
        let std = O::noise_std(self.ekf.measurement_noise()).to_vector();
        let outcome = self.ekf.update_with_gate(z, data, gate);
        let time = self.time();
        let (innovation, fused) = match &outcome {
            Ok(innovation) => (*innovation, true),
            Err(EstimatorError::Gated { .. }) => (self.ekf.innovation(z, data)?, false),
            Err(_) => return outcome,
        };
        if let Some(chol) = innovation.covariance.cholesky() {
            let e = chol.l().solve_lower_triangular(&innovation.residual).unwrap_or(innovation.residual);
            self.recording.innovations.push(InnovationRecord {
                time,
                observation: O::NAME,
                normalised: e.iter().copied().collect(),
                nis: innovation.nis,
                fused,
            });
        }
        if fused {
            let r_inv = SMatrix::<f64, NZ, NZ>::from_diagonal(&std.map(|s| 1.0 / (s * s)));
            let last = self.recording.points.len() - 1;
            let point = &mut self.recording.points[last];
            point.information += h.transpose() * r_inv * h;
            point.updates += 1;
            point.mean = *self.ekf.mean();
            point.covariance = *self.ekf.covariance();
            self.fused.push(Fused {
                point: last,
                z: z.to_vector().iter().copied().collect(),
                data: data.to_vector().iter().copied().collect(),
                linearise: relinearise::<K, O, NX, NU, NP, M, N, NZ, ND>,
            });
        }
        outcome
    }

    /// The filter and its recording.
    pub fn finish(self) -> (K, Recording<M, N>) {
        (self.ekf, self.recording)
    }

    /// The filter it started from with P = 0: moved to a point of another trajectory
    /// ([`moved`](Self::moved)), its predict gives f and Q there, its innovation z (-) h there.
    pub(crate) fn zeroed_start(&self) -> Result<K, EstimatorError> {
        let mut zero = self.start.clone();
        zero.set_covariance(SMatrix::zeros())?;
        Ok(zero)
    }

    /// `zero` ([`zeroed_start`](Self::zeroed_start)) moved to the mean `x`.
    pub(crate) fn moved(zero: &K, x: &SVector<f64, M>) -> Result<K, EstimatorError> {
        let mut filter = zero.clone();
        filter.retract(&K::CHART.boxminus(x, zero.mean()))?;
        Ok(filter)
    }

    /// The recording with its Jacobians taken along another trajectory, `nominal` (one mean per
    /// recorded point, in the filter's own coordinates): each transition's J and each point's
    /// information H' R^-1 H at the nominal mean, the means `nominal`; the covariances and the
    /// innovations stay the filter's. The observability Gramian along a trajectory that cannot
    /// manufacture information ([`gramian_smoothed`](super::observability::gramian_smoothed))
    /// is computed on it. Fails where the model cannot be evaluated, naming the point's time.
    pub fn relinearised(&self, nominal: &[SVector<f64, M>]) -> Result<Recording<M, N>, super::OfflineError> {
        let mut out = self.recording.clone();
        if nominal.len() != out.points.len() {
            return Err(super::OfflineError::TrajectoryLength { expected: out.points.len(), given: nominal.len() });
        }
        let failed = |time: f64| move |source| super::OfflineError::Relinearisation { time, source };
        let zero = self.zeroed_start().map_err(failed(0.0))?;
        let mut fused = self.fused.iter().peekable();
        for (k, x) in nominal.iter().enumerate() {
            let time = out.points[k].time;
            let here = Self::moved(&zero, x).map_err(failed(time))?;
            let mut information = SMatrix::<f64, N, N>::zeros();
            while let Some(m) = fused.next_if(|m| m.point == k) {
                for row in (m.linearise)(&here, &m.z, &m.data).map_err(failed(time))? {
                    information += row.h * row.h.transpose() / row.variance;
                }
            }
            out.points[k].information = information;
            out.points[k].mean = *x;
            if let Some((u, dt)) = self.inputs.get(k) {
                let u = InputOf::<K, NX, NU, NP, M, N>::from_vector(u);
                out.transitions[k].jacobian = here.transition_jacobian(&u, *dt);
            }
        }
        Ok(out)
    }
}
