//! What a run leaves behind: `trajectory.csv`, `summary.json` and the figures.
//!
//! These are the file-writing shell around a [`RunResult`](crate::lockstep::RunResult);
//! the schemas are documented in docs/outputs.md and are the same for `simulate` and, later,
//! `fly` (built from telemetry).

pub mod csv;
pub mod plot;
pub mod summary;
pub mod tlog;
