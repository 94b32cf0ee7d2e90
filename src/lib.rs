//! # quadform: a formation commander for quadrotor swarms
//!
//! quadform flies formations with the method of Wang, Yang & Dong (2018): a consensus
//! formation centre over a communication topology, a backstepping position law, and a
//! unit-quaternion backstepping attitude law. This crate is the commander side:
//!
//! - [`control`]: the paper's method, pure code (one tick maps states to setpoints);
//! - [`trajectory`]: leader trajectories;
//! - [`mission`]: the mission file (TOML), parsed and validated;
//! - [`lockstep`]: `quadform simulate`, the control core and the vehicle models in one
//!   deterministic loop;
//! - [`metrics`]: formation error and the other figures a run is judged by;
//! - [`record`]: trajectory.csv, summary.json and figures;
//! - [`bench`]: `quadform bench`, the speed figures of docs/performance.md;
//! - [`check`]: `quadform check`, what a mission will do before it flies;
//! - [`view`]: the web view of a flight, live (`fly --view`) or replayed (`quadform view`).
//!
//! The vehicle model and the onboard attitude law live in the `quadform-sim` crate.

pub mod bench;
pub mod check;
pub mod cli;
pub mod commander;
pub mod commands;
pub mod control;
pub mod lockstep;
pub mod metrics;
pub mod mission;
pub mod record;
pub mod sweep;
pub mod trajectory;
pub mod view;

pub use quadform_sim as sim;
