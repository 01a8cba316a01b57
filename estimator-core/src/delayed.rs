//! Out-of-sequence (delayed) measurements: a filter with a bounded history of its steps, so that
//! a measurement that arrives after the filter has moved past its time is fused at that time.
//! It rewinds to the step that holds the measurement's time, splits that step there, fuses, and
//! replays the stored steps forward: exactly what the filter would have done with the measurement
//! in time order. A measurement older than the window is rejected and the filter left as it was.
//!
//! The history is a ring of fixed capacity, allocated once: stepping allocates nothing. When it is
//! full, the oldest step is forgotten, so the window that can be rewound is the shorter of
//! `window` seconds and `capacity` steps (at most [`MAX_CAPACITY`]); a measurement older than that
//! is refused with the limit that applied ([`HistoryLimit`]).

use crate::error::EstimatorError;
use crate::filter::{InputOf, KalmanFilter, NoiseOf};
use crate::kernel::Innovation;
use crate::model::Observation;
use std::collections::VecDeque;

/// The most steps a history can hold: a million (83 minutes at 200 Hz). Each step keeps a copy of
/// the filter, and the history has two rings of `capacity + 3` entries, so a million steps of a
/// four-state filter (some 310 bytes a step) reserve about 0.6 GB, of a 20-state one some 7 GB.
/// The rings are reserved fallibly: a capacity the allocator cannot give is refused
/// ([`DelayedError::Allocation`]).
pub const MAX_CAPACITY: usize = 1_000_000;

/// Which limit of the history made a measurement too old to fuse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HistoryLimit {
    /// The rewind window: the measurement is more than `seconds` older than the filter's time.
    Window {
        /// The window given to [`Delayed::new`].
        seconds: f64,
    },
    /// The ring's capacity: it holds `steps` steps, and has forgotten older ones that the window
    /// would still have covered.
    Capacity {
        /// The capacity given to [`Delayed::new`].
        steps: usize,
    },
    /// The history's start: nothing before the first step it recorded (at time 0, where
    /// [`Delayed::new`] starts) can be rewound to.
    Start,
}

impl core::fmt::Display for HistoryLimit {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            HistoryLimit::Window { seconds } => write!(f, "the rewind window of {seconds} s"),
            HistoryLimit::Capacity { steps } => {
                write!(f, "the history's capacity of {steps} steps, which holds less than the window")
            }
            HistoryLimit::Start => write!(f, "the start of the history: nothing older was recorded"),
        }
    }
}

/// Why a delayed filter refused a call.
#[allow(missing_docs)]
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DelayedError {
    /// The measurement is older than what the history can rewind: `oldest` is the oldest time that
    /// can still be fused, and `limit` what set it.
    #[error(
        "measurement at t = {time} s is {age} s old, older than the oldest time that can still be fused, \
         t = {oldest} s, set by {limit}"
    )]
    TooOld { time: f64, age: f64, oldest: f64, limit: HistoryLimit },
    /// The rewind window given to [`Delayed::new`] is not a finite positive number of seconds.
    #[error("rewind window {window} s is invalid: it must be finite and positive")]
    InvalidWindow { window: f64 },
    /// The capacity given to [`Delayed::new`] is zero or above [`MAX_CAPACITY`].
    #[error("history capacity of {capacity} steps is invalid: it must be at least 1 and at most {max}")]
    InvalidCapacity { capacity: usize, max: usize },
    /// The allocator could not give the history's rings.
    #[error("the history of {capacity} steps could not be allocated ({bytes} bytes for its two rings)")]
    Allocation { capacity: usize, bytes: usize },
    /// The measurement is later than the filter's time: predict to it first.
    #[error("measurement at t = {time} s is ahead of the filter's time {now} s: predict to it first")]
    Ahead { time: f64, now: f64 },
    /// The measurement's time is not finite.
    #[error("measurement time {time} is not finite")]
    NonFiniteTime { time: f64 },
    /// The filter rejected a step (the new measurement, or a stored one replayed after it).
    #[error(transparent)]
    Filter(#[from] EstimatorError),
}

#[derive(Clone)]
enum Step<U, Z, D> {
    /// A predict ending at `end` (kept, not recomputed, so that splitting a step cannot move the
    /// times after it by a rounding).
    Predict {
        input: U,
        dt: f64,
        end: f64,
    },
    Update {
        z: Z,
        data: D,
    },
}

#[derive(Clone)]
struct Entry<E, U, Z, D> {
    /// The filter before the step, and the time the step starts at.
    before: E,
    start: f64,
    step: Step<U, Z, D>,
}

/// The history's ring: each step with the filter as it was before it.
type Ring<
    K,
    O,
    const NX: usize,
    const NU: usize,
    const NP: usize,
    const M: usize,
    const N: usize,
    const NZ: usize,
    const ND: usize,
> = VecDeque<Entry<K, InputOf<K, NX, NU, NP, M, N>, O, <O as Observation<NX, NP, NZ, ND>>::Data>>;

/// A filter of any kind that fuses measurements of observation `O` at their own time, within a
/// window.
///
/// # Example
///
/// A reading that arrives late is fused at its own time: the result equals the filter that got
/// it in time order.
///
/// ```
/// use estimator_core::KalmanFilter;
/// use estimator_core::delayed::Delayed;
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
/// let mut late = Delayed::new(cart(), 0.5, 100)?;
/// let mut ordered = cart();
/// for k in 0..10 {
///     late.predict(&CartInput { a: 0.0 }, 0.01)?;
///     ordered.predict(&CartInput { a: 0.0 }, 0.01)?;
///     if k == 4 {
///         ordered.update(&Position { reading: 0.06 }, &PositionData {})?;
///     }
/// }
/// late.update(&Position { reading: 0.06 }, &PositionData {}, 0.05)?; // measured at t = 0.05 s
/// assert!((late.filter().mean() - ordered.mean()).abs().max() < 1e-12);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct Delayed<
    K,
    O,
    const NX: usize,
    const NU: usize,
    const NP: usize,
    const M: usize,
    const N: usize,
    const NZ: usize,
    const ND: usize,
> where
    K: KalmanFilter<NX, NU, NP, M, N>,
    O: Observation<NX, NP, NZ, ND>,
{
    ekf: K,
    time: f64,
    window: f64,
    capacity: usize,
    /// Whether a step was ever forgotten: a ring whose oldest step is later than the window's start
    /// was trimmed by its capacity if so, and otherwise holds everything since it started.
    forgotten: bool,
    history: Ring<K, O, NX, NU, NP, M, N, NZ, ND>,
    /// The steps after a rewind point, set aside while the new measurement is fused.
    later: Ring<K, O, NX, NU, NP, M, N, NZ, ND>,
}

/// A clone keeps the ring's full capacity (a derived one would fit it to the length, and the
/// next step would allocate).
impl<
    K,
    O,
    const NX: usize,
    const NU: usize,
    const NP: usize,
    const M: usize,
    const N: usize,
    const NZ: usize,
    const ND: usize,
> Clone for Delayed<K, O, NX, NU, NP, M, N, NZ, ND>
where
    K: KalmanFilter<NX, NU, NP, M, N>,
    O: Observation<NX, NP, NZ, ND> + Clone,
    O::Data: Clone,
    InputOf<K, NX, NU, NP, M, N>: Clone,
{
    fn clone(&self) -> Self {
        let mut history = VecDeque::with_capacity(self.history.capacity());
        history.extend(self.history.iter().cloned());
        Self {
            ekf: self.ekf.clone(),
            time: self.time,
            window: self.window,
            capacity: self.capacity,
            forgotten: self.forgotten,
            history,
            later: VecDeque::with_capacity(self.later.capacity()),
        }
    }
}

impl<
    K,
    O,
    const NX: usize,
    const NU: usize,
    const NP: usize,
    const M: usize,
    const N: usize,
    const NZ: usize,
    const ND: usize,
> Delayed<K, O, NX, NU, NP, M, N, NZ, ND>
where
    K: KalmanFilter<NX, NU, NP, M, N>,
    O: Observation<NX, NP, NZ, ND, Noise = NoiseOf<K, NX, NU, NP, M, N>>,
    O::Data: Copy,
    InputOf<K, NX, NU, NP, M, N>: Copy,
{
    /// Wraps `ekf`, at time 0, keeping up to `capacity` steps and `window` seconds of history.
    ///
    /// Returns [`DelayedError::InvalidWindow`] for a window that is not finite and positive (NaN,
    /// infinite, zero, negative), [`DelayedError::InvalidCapacity`] for a capacity of 0 or above
    /// [`MAX_CAPACITY`], and [`DelayedError::Allocation`] if the rings cannot be allocated.
    pub fn new(ekf: K, window: f64, capacity: usize) -> Result<Self, DelayedError> {
        if !(window.is_finite() && window > 0.0) {
            return Err(DelayedError::InvalidWindow { window });
        }
        if capacity == 0 || capacity > MAX_CAPACITY {
            return Err(DelayedError::InvalidCapacity { capacity, max: MAX_CAPACITY });
        }
        // Room for a split step and the new update beyond the capacity (see `trim`).
        let room = capacity + 3;
        let failed = |_| DelayedError::Allocation {
            capacity,
            bytes: 2 * room * core::mem::size_of::<Entry<K, InputOf<K, NX, NU, NP, M, N>, O, O::Data>>(),
        };
        let (mut history, mut later) = (VecDeque::new(), VecDeque::new());
        history.try_reserve_exact(room).map_err(failed)?;
        later.try_reserve_exact(room).map_err(failed)?;
        Ok(Self { ekf, time: 0.0, window, capacity, forgotten: false, history, later })
    }

    /// The filter at the latest time.
    pub fn filter(&self) -> &K {
        &self.ekf
    }

    /// The latest time \[s\].
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The oldest time a measurement can still be fused at.
    pub fn oldest(&self) -> f64 {
        self.stored_from().max(self.time - self.window)
    }

    /// When the oldest stored step starts (the latest time if none is).
    fn stored_from(&self) -> f64 {
        self.history.front().map_or(self.time, |e| e.start)
    }

    /// What sets [`oldest`](Self::oldest): the window, or, if the ring does not reach back to the
    /// window's start, its capacity (it has forgotten steps) or its start (it has not).
    pub fn limit(&self) -> HistoryLimit {
        if self.stored_from() <= self.time - self.window {
            HistoryLimit::Window { seconds: self.window }
        } else if self.forgotten {
            HistoryLimit::Capacity { steps: self.capacity }
        } else {
            HistoryLimit::Start
        }
    }

    /// Forgets the steps beyond the capacity and the window: a step is forgotten by age once the
    /// next one starts at or before the window's start, so the step that holds that time stays.
    /// Called after a call's steps are all recorded, never during a rewind, so that an error can
    /// restore the ring exactly; between trims it holds at most three steps more than its capacity
    /// (a split step and the new update), within the room allocated at `new`.
    fn trim(&mut self) {
        while self.history.len() > self.capacity {
            self.history.pop_front();
            self.forgotten = true;
        }
        while self.history.get(1).is_some_and(|e| e.start <= self.time - self.window) {
            self.history.pop_front();
            self.forgotten = true;
        }
    }

    /// Predicts by `dt` under `u`, and remembers the step.
    pub fn predict(&mut self, u: &InputOf<K, NX, NU, NP, M, N>, dt: f64) -> Result<(), EstimatorError> {
        let end = self.time + dt;
        self.step_predict(*u, dt, end)?;
        self.trim();
        Ok(())
    }

    fn step_predict(&mut self, input: InputOf<K, NX, NU, NP, M, N>, dt: f64, end: f64) -> Result<(), EstimatorError> {
        let before = self.ekf.clone();
        self.ekf.predict(&input, dt)?;
        self.history.push_back(Entry { before, start: self.time, step: Step::Predict { input, dt, end } });
        self.time = end;
        Ok(())
    }

    fn step_update(&mut self, z: O, data: O::Data) -> Result<Innovation<NZ>, EstimatorError> {
        let before = self.ekf.clone();
        let innovation = self.ekf.update(&z, &data)?;
        self.history.push_back(Entry { before, start: self.time, step: Step::Update { z, data } });
        Ok(innovation)
    }

    /// Fuses `z`, measured at time `at`. At the latest time it is an ordinary update; earlier, the
    /// filter rewinds to `at`, fuses and replays what came after. On any error the filter, its
    /// time and its history are exactly as they were.
    pub fn update(&mut self, z: &O, data: &O::Data, at: f64) -> Result<Innovation<NZ>, DelayedError> {
        if !at.is_finite() {
            return Err(DelayedError::NonFiniteTime { time: at });
        }
        if at > self.time {
            return Err(DelayedError::Ahead { time: at, now: self.time });
        }
        if at == self.time {
            let innovation = self.step_update(*z, *data)?;
            self.trim();
            return Ok(innovation);
        }
        let oldest = self.oldest();
        if at < oldest {
            return Err(DelayedError::TooOld { time: at, age: self.time - at, oldest, limit: self.limit() });
        }
        // The first step after `at`: one that starts later, or a predict that starts at `at` (an
        // update already fused at `at` stays before the new one); the step before may contain `at`.
        let after = |e: &Entry<_, _, _, _>| e.start > at || (e.start == at && matches!(e.step, Step::Predict { .. }));
        let k = self.history.iter().position(after).unwrap_or(self.history.len());
        let split = match k.checked_sub(1).map(|i| &self.history[i]) {
            Some(Entry { step: Step::Predict { input, end, .. }, start, .. }) if *end > at && *start < at => {
                Some((*input, *end))
            }
            _ => None,
        };
        let from = if split.is_some() { k - 1 } else { k };
        let (saved_ekf, saved_time) = (self.ekf.clone(), self.time);
        self.later.clear();
        self.later.extend(self.history.drain(from..));
        if let Some(first) = self.later.front() {
            self.ekf = first.before.clone();
            self.time = first.start;
        }
        let outcome = self.fuse_and_replay(z, data, at, split);
        if outcome.is_ok() {
            self.trim();
        } else {
            // Undo: drop what the replay recorded, put the set-aside steps back.
            let replayed = self.history.len() - from.min(self.history.len());
            for _ in 0..replayed {
                self.history.pop_back();
            }
            self.history.extend(self.later.drain(..));
            self.ekf = saved_ekf;
            self.time = saved_time;
        }
        self.later.clear();
        outcome
    }

    fn fuse_and_replay(
        &mut self,
        z: &O,
        data: &O::Data,
        at: f64,
        split: Option<(InputOf<K, NX, NU, NP, M, N>, f64)>,
    ) -> Result<Innovation<NZ>, DelayedError> {
        let Some((input, end)) = split else {
            let innovation = self.step_update(*z, *data)?;
            self.replay(0)?;
            return Ok(innovation);
        };
        // The step that holds `at`, cut in two around the measurement.
        self.step_predict(input, at - self.time, at)?;
        let innovation = self.step_update(*z, *data)?;
        self.step_predict(input, end - at, end)?;
        self.replay(1)?;
        Ok(innovation)
    }

    /// Re-applies the set-aside steps from index `skip` on.
    fn replay(&mut self, skip: usize) -> Result<(), DelayedError> {
        for i in skip..self.later.len() {
            match &self.later[i].step {
                Step::Predict { input, dt, end } => {
                    let (input, dt, end) = (*input, *dt, *end);
                    self.step_predict(input, dt, end)?;
                }
                Step::Update { z, data } => {
                    let (z, data) = (*z, *data);
                    self.step_update(z, data)?;
                }
            }
        }
        Ok(())
    }
}
