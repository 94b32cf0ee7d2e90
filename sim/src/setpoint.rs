//! The attitude setpoint a commander sends and a vehicle's attitude controller tracks.
//!
//! This is the in-process twin of MAVLink `SET_ATTITUDE_TARGET`: a desired attitude, the
//! feed-forward body rates of that attitude, and a collective thrust. It carries thrust in
//! newtons; normalising it with the hover throttle is the job of the link that puts it on
//! the wire, not of the control law.

use nalgebra::{UnitQuaternion, Vector3};

/// Desired attitude, feed-forward body rates and collective thrust.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeSetpoint {
    /// Desired attitude `q_d`, body FRD → world NED.
    pub attitude: UnitQuaternion<f64>,
    /// Feed-forward body rates `ω_d` of the desired attitude, in the desired body frame, rad/s.
    pub body_rate_radps: Vector3<f64>,
    /// Collective thrust, N (along body −z).
    pub thrust_n: f64,
}

impl AttitudeSetpoint {
    /// Level, no rates, the given thrust.
    pub fn level(thrust_n: f64) -> Self {
        Self { attitude: UnitQuaternion::identity(), body_rate_radps: Vector3::zeros(), thrust_n }
    }

    /// True when every number in the setpoint is finite and the thrust is not negative.
    pub fn is_valid(&self) -> bool {
        self.attitude.coords.iter().all(|v| v.is_finite())
            && self.body_rate_radps.iter().all(|v| v.is_finite())
            && self.thrust_n.is_finite()
            && self.thrust_n >= 0.0
    }
}
