//! The paper's method, pure: consensus centre, position law, saturation, attitude reference,
//! and the tick that chains them for a whole formation.
//!
//! Data flows one way per tick (see docs/architecture.md):
//! vehicle states → [`consensus`] centres → [`position`] law → [`saturation`] → [`separation`] →
//! [`attitude_reference`] → [`AttitudeSetpoint`](quadform_sim::AttitudeSetpoint).
//! Nothing here does I/O, reads a clock or spawns a task: lockstep simulation, the UDP
//! commander and the per-vehicle agent all call [`tick::FormationController::tick`].

pub mod adapter;
pub mod assignment;
pub mod attitude_reference;
pub mod consensus;
pub mod estimator;
pub mod fence;
pub mod frame;
pub mod handover;
pub mod hover_thrust;
pub mod inner_loop;
pub mod position;
pub mod saturation;
pub mod schedule;
pub mod separation;
pub mod tick;

pub use consensus::Topology;
pub use fence::Fence;
pub use frame::FormationFrame;
pub use inner_loop::{InnerLoopModel, SetpointMode};
pub use position::PositionGains;
pub use saturation::ThrustLimits;
pub use separation::SeparationConfig;
pub use tick::{CentreFeedforward, FormationController, FormationSpec, Offset, VehicleCommand};
