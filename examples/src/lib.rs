//! The lecture's cases end to end, as a user of `estimator-core` would write them: scenarios of the
//! generic simulator, the four-case comparison, Monte Carlo consistency checks and SVG plots.

pub mod attitude;
pub mod cases;
pub mod euroc;
pub mod lecture;
pub mod montecarlo;
pub mod plot;
