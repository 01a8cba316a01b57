//! The command-line runner's library: thin users of `estimator-replay` for the landmark robot
//! (UTIAS MRCLAM, a generic CSV layout) and the pendulum, and their configuration.

pub mod config;
pub mod landmarks;
pub mod pendulum;
