//! Out-of-sequence (delayed) measurements: a filter with a bounded history of its steps, so that
//! a measurement that arrives after the filter has moved past its time is fused at that time.
//! It rewinds to the step that holds the measurement's time, splits that step there, fuses, and
//! replays the stored steps forward: exactly what the filter would have done with the measurement
//! in time order. A measurement older than the window is rejected and the filter left as it was.
//!
//! The history is a ring of fixed capacity, allocated once: stepping allocates nothing. When it is
//! full, the oldest step is forgotten, so the window that can be rewound is the shorter of
//! `window` seconds and `capacity` steps.

use crate::ekf::{Ekf, Innovation};
use crate::error::EstimatorError;
use crate::model::{Filter, Model, Observation};
use std::collections::VecDeque;

/// Why a delayed filter refused a call.
#[allow(missing_docs)]
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DelayedError {
    /// The measurement is older than what the history can rewind.
    #[error(
        "measurement at t = {time} s is {age} s old, beyond the rewind window ({window} s, back to t = {oldest} s)"
    )]
    TooOld { time: f64, age: f64, window: f64, oldest: f64 },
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

type Input<F, const NX: usize, const NU: usize, const NP: usize, const N: usize> =
    <<F as Filter<NX, NU, NP, N>>::Model as Model<NX, NU, NP>>::Input;

/// The history's ring: each step with the filter as it was before it.
type Ring<F, O, const NX: usize, const NU: usize, const NP: usize, const N: usize, const NZ: usize, const ND: usize> =
    VecDeque<Entry<Ekf<F, NX, NU, NP, N>, Input<F, NX, NU, NP, N>, O, <O as Observation<NX, NP, NZ, ND>>::Data>>;

/// A filter that fuses measurements of observation `O` at their own time, within a window.
pub struct Delayed<
    F,
    O,
    const NX: usize,
    const NU: usize,
    const NP: usize,
    const N: usize,
    const NZ: usize,
    const ND: usize,
> where
    F: Filter<NX, NU, NP, N>,
    O: Observation<NX, NP, NZ, ND>,
{
    ekf: Ekf<F, NX, NU, NP, N>,
    time: f64,
    window: f64,
    capacity: usize,
    history: Ring<F, O, NX, NU, NP, N, NZ, ND>,
    /// The steps after a rewind point, set aside while the new measurement is fused.
    later: Ring<F, O, NX, NU, NP, N, NZ, ND>,
}

/// A clone keeps the ring's full capacity (a derived one would fit it to the length, and the
/// next step would allocate).
impl<F, O, const NX: usize, const NU: usize, const NP: usize, const N: usize, const NZ: usize, const ND: usize> Clone
    for Delayed<F, O, NX, NU, NP, N, NZ, ND>
where
    F: Filter<NX, NU, NP, N>,
    O: Observation<NX, NP, NZ, ND> + Clone,
    O::Data: Clone,
    Input<F, NX, NU, NP, N>: Clone,
{
    fn clone(&self) -> Self {
        let mut history = VecDeque::with_capacity(self.history.capacity());
        history.extend(self.history.iter().cloned());
        Self {
            ekf: self.ekf.clone(),
            time: self.time,
            window: self.window,
            capacity: self.capacity,
            history,
            later: VecDeque::with_capacity(self.later.capacity()),
        }
    }
}

impl<F, O, const NX: usize, const NU: usize, const NP: usize, const N: usize, const NZ: usize, const ND: usize>
    Delayed<F, O, NX, NU, NP, N, NZ, ND>
where
    F: Filter<NX, NU, NP, N>,
    O: Observation<NX, NP, NZ, ND, Noise = <F::Model as Model<NX, NU, NP>>::Noise>,
    O::Data: Copy,
    Input<F, NX, NU, NP, N>: Copy,
{
    /// Wraps `ekf`, at time 0, keeping up to `capacity` steps and `window` seconds of history.
    pub fn new(ekf: Ekf<F, NX, NU, NP, N>, window: f64, capacity: usize) -> Self {
        Self {
            ekf,
            time: 0.0,
            window,
            capacity: capacity.max(1),
            history: VecDeque::with_capacity(capacity.max(1) + 3),
            later: VecDeque::with_capacity(capacity.max(1) + 3),
        }
    }

    /// The filter at the latest time.
    pub fn filter(&self) -> &Ekf<F, NX, NU, NP, N> {
        &self.ekf
    }

    /// The latest time [s].
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The oldest time a measurement can still be fused at.
    pub fn oldest(&self) -> f64 {
        let stored = self.history.front().map_or(self.time, |e| e.start);
        stored.max(self.time - self.window)
    }

    /// Forgets the steps beyond the capacity and the window. Called after a call's steps are all
    /// recorded, never during a rewind, so that an error can restore the ring exactly; between
    /// trims it holds at most three steps more than its capacity (a split step and the new
    /// update), within the room allocated at `new`.
    fn trim(&mut self) {
        while self.history.len() > self.capacity {
            self.history.pop_front();
        }
        while self.history.front().is_some_and(|e| e.start < self.time - self.window) && self.history.len() > 1 {
            self.history.pop_front();
        }
    }

    /// Predicts by `dt` under `u`, and remembers the step.
    pub fn predict(&mut self, u: &Input<F, NX, NU, NP, N>, dt: f64) -> Result<(), EstimatorError> {
        let end = self.time + dt;
        self.step_predict(*u, dt, end)?;
        self.trim();
        Ok(())
    }

    fn step_predict(&mut self, input: Input<F, NX, NU, NP, N>, dt: f64, end: f64) -> Result<(), EstimatorError> {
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
            return Err(DelayedError::TooOld { time: at, age: self.time - at, window: self.window, oldest });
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
        split: Option<(Input<F, NX, NU, NP, N>, f64)>,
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
