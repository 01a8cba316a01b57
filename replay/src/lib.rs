//! Recorded logs through any filter that `model!` generates.
//!
//! The log is a set of CSV files named by the model's own words: the inputs `time,<input names>`,
//! one file per observation model `time,<output names>,<data names>` (or the data looked up by an id
//! column in a [`KeyTable`]), and optionally the truth `time,<state and parameter names>`. Columns
//! are found by header name in any order; a missing or unknown column is an error naming the file
//! and the column. The files are streamed, merged by time, and the filter runs over them with
//! optional chi-square gating and lockout recovery; the truth and the snapshots only look ahead, so
//! they never change the estimate. Outputs are written all or nothing.
//!
//! ```no_run
//! # use estimator_replay::Replay;
//! # fn run(ekf: models::pendulum::FrictionEkf) -> Result<(), estimator_replay::ReplayError> {
//! use models::pendulum::Encoder;
//! let report = Replay::new(ekf)                     // starts at the first event, from the Init given
//!     .observation(Encoder::observed(), "encoder.csv")?   // time,angle
//!     .truth("truth.csv")?                             // time,theta,omega,k1 (any of them)
//!     .gate(0.999)
//!     .snapshots(0.1)
//!     .run_to("out/pendulum")?;                        // estimates.csv, parameters.svg
//! println!("{report}");
//! # Ok(()) }
//! ```

pub mod error;
pub mod outputs;
mod recovery;
pub mod replay;
pub mod source;
pub mod streams;

pub use error::ReplayError;
pub use outputs::Outputs;
pub use replay::{Lockout, LockoutSpan, Replay, Report, Score, Settings, TrackPoint};
pub use source::Table;
pub use streams::{KeyTable, StreamReport};
