//! # quadform-sim: the quaternion quadrotor that stands in for a real vehicle
//!
//! This crate is the vehicle side of quadform. It holds the rigid-body model of the paper's
//! eq. 6 ([`dynamics`]), the vehicle limits ([`profile`]), the onboard unit-quaternion
//! backstepping attitude law of eq. 19–20 ([`attitude`]) and the airframe that ties them
//! together and steps them at a fixed rate ([`vehicle`]), in a wind ([`wind`]) and reporting
//! through noisy sensors ([`sensors`]) if a run asks for them (both seeded, [`rng`]). On top
//! of it sits the vehicle's onboard autopilot ([`autopilot`]): PX4-like modes, arming,
//! failsafes and parameters, so that a MAVLink shell can make a simulated vehicle behave like
//! a PX4 SITL one.
//!
//! It knows nothing of the commander: the root `quadform` crate depends on this one (lockstep
//! simulation needs the model), never the other way round. The few types both sides must agree
//! on — the state of a rigid body and the attitude setpoint a commander sends — live in
//! [`state`] and [`setpoint`], so that they are defined once.
//!
//! Conventions (see `docs/conventions.md`): world frame NED, body frame FRD, quaternions
//! `w, x, y, z` rotating body → world (Hamilton, as nalgebra and the MAVLink wire), SI units.
//! Every public function here is pure and synchronous: no sockets, clocks or threads.

pub mod attitude;
pub mod autopilot;
pub mod dynamics;
pub mod fleet;
pub mod frame;
pub mod handoff;
pub mod link;
pub mod mixer;
pub mod profile;
pub mod realtime;
pub mod refusal;
pub mod rng;
pub mod sensors;
pub mod setpoint;
pub mod stack;
pub mod state;
pub mod vehicle;
pub mod wind;

pub use attitude::{AttitudeGains, AttitudeLaw};
pub use autopilot::Autopilot;
pub use profile::{Airframe, Profile};
pub use sensors::{SensorNoise, Sensors};
pub use setpoint::AttitudeSetpoint;
pub use stack::FlightStack;
pub use state::RigidBodyState;
pub use vehicle::{Ground, Vehicle};
pub use wind::{Wind, WindConfig};
