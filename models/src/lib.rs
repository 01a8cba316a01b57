//! The lecture's models, declared with `model!`, with their hand-derived Jacobians checked in tests.

pub mod attitude;
pub mod commanded;
pub mod motor;
pub mod pendulum;
pub mod reference;
pub mod unicycle;

// The README's code blocks compile and run as doctests here.
#[doc = include_str!("../../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;
