//! The command-line runner's library: log readers (UTIAS MRCLAM, a generic CSV layout, the UW
//! pendulum), configuration, the time-merged filter run with scoring, and outputs.

pub mod config;
pub mod log;
pub mod output;
pub mod pendulum;
pub mod readers;
pub mod run;
