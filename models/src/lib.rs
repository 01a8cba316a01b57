//! The lecture's models, declared with `model!`, with their hand-derived Jacobians checked in tests.

pub mod attitude;
pub mod commanded;
pub mod motor;
pub mod pendulum;
pub mod reference;
pub mod unicycle;

// The README's and the guide's code blocks compile and run as doctests here.
#[doc = include_str!("../../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;

/// The guide's pages (`docs/`), one doctest item each.
#[cfg(doctest)]
pub mod guide {
    #[doc = include_str!("../../docs/model-language.md")]
    pub struct ModelLanguage;
    #[doc = include_str!("../../docs/running-a-filter.md")]
    pub struct RunningAFilter;
    #[doc = include_str!("../../docs/filter-kinds.md")]
    pub struct FilterKinds;
    #[doc = include_str!("../../docs/noise.md")]
    pub struct Noise;
    #[doc = include_str!("../../docs/replay.md")]
    pub struct Replay;
    #[doc = include_str!("../../docs/lecture.md")]
    pub struct Lecture;
    #[doc = include_str!("../../docs/rotations.md")]
    pub struct Rotations;
    #[doc = include_str!("../../docs/delayed.md")]
    pub struct Delayed;
    #[doc = include_str!("../../docs/offline.md")]
    pub struct Offline;
    #[doc = include_str!("../../docs/real-data.md")]
    pub struct RealData;
    #[doc = include_str!("../../docs/performance.md")]
    pub struct Performance;
}
