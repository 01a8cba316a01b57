//! The lecture's models, declared with `model!`, with their hand-derived Jacobians checked in tests.

pub mod unicycle;
