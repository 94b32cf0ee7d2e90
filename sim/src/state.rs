//! The state of one rigid body, as the model integrates it and as telemetry reports it.
//!
//! One plain struct shared by the simulator, the lockstep loop and (later) the commander's
//! telemetry decoder, so that every side means the same thing by "the vehicle's state".

use nalgebra::{UnitQuaternion, Vector3};

/// Position, velocity, attitude and body rates of a vehicle (eq. 6 state `ξ, v, q, ω`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidBodyState {
    /// Position in the world frame (NED), m.
    pub position_m: Vector3<f64>,
    /// Velocity in the world frame (NED), m/s.
    pub velocity_mps: Vector3<f64>,
    /// Attitude: rotation body FRD → world NED.
    pub attitude: UnitQuaternion<f64>,
    /// Angular velocity in the body frame (FRD), rad/s.
    pub body_rate_radps: Vector3<f64>,
}

impl RigidBodyState {
    /// At rest, level, nose north, at `position_m`.
    pub fn at_rest(position_m: Vector3<f64>) -> Self {
        Self {
            position_m,
            velocity_mps: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            body_rate_radps: Vector3::zeros(),
        }
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.position_m.iter().all(|v| v.is_finite())
            && self.velocity_mps.iter().all(|v| v.is_finite())
            && self.attitude.coords.iter().all(|v| v.is_finite())
            && self.body_rate_radps.iter().all(|v| v.is_finite())
    }
}
