//! Offboard attitude setpoints: the in-crate form of MAVLink `SET_ATTITUDE_TARGET`, its
//! validation, and its conversion into what the vehicle's attitude law tracks.
//!
//! It is kept apart from the mode logic because it is the one place where untrusted numbers
//! from the network enter the vehicle: everything is checked here, once, and a setpoint that
//! fails any check is rejected whole (never partly applied). What passes is converted the way
//! PX4 uses it: the quaternion as the desired attitude, the body rates as feed-forward, the
//! normalised thrust mapped linearly to newtons through the hover throttle
//! (`thrust_n = thrust_norm · weight / MPC_THR_HOVER`, clamped to the profile's limit).

use std::fmt;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// `SET_ATTITUDE_TARGET.type_mask` bits.
pub mod type_mask {
    /// Ignore the body roll rate.
    pub const BODY_ROLL_RATE_IGNORE: u8 = 1;
    /// Ignore the body pitch rate.
    pub const BODY_PITCH_RATE_IGNORE: u8 = 2;
    /// Ignore the body yaw rate.
    pub const BODY_YAW_RATE_IGNORE: u8 = 4;
    /// `thrust_body` is set (a MAVLink 2 extension this vehicle does not use).
    pub const THRUST_BODY_SET: u8 = 32;
    /// Ignore the thrust: keep the previous one.
    pub const THROTTLE_IGNORE: u8 = 64;
    /// Ignore the attitude: keep the previous one (turned by the body rates, if any).
    pub const ATTITUDE_IGNORE: u8 = 128;
}

/// How far `‖q‖` may be from 1 (ArduPilot's tolerance; PX4 normalises silently).
pub const QUATERNION_UNIT_TOLERANCE: f64 = 1e-3;

/// An attitude setpoint as MAVLink `SET_ATTITUDE_TARGET` carries it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeTarget {
    /// Desired attitude `w, x, y, z`, body FRD → world NED.
    pub q_wxyz: [f32; 4],
    /// Body roll, pitch, yaw rate feed-forward (FRD), rad/s.
    pub body_rate_radps: [f32; 3],
    /// Normalised collective thrust, 0 … 1.
    pub thrust_norm: f32,
    /// [`type_mask`] bits.
    pub type_mask: u8,
}

impl AttitudeTarget {
    /// Level, no rates, the given normalised thrust, nothing ignored.
    pub fn level(thrust_norm: f32) -> Self {
        Self { q_wxyz: [1.0, 0.0, 0.0, 0.0], body_rate_radps: [0.0; 3], thrust_norm, type_mask: 0 }
    }

    /// Check the setpoint: every number finite (ignored fields included); unless the
    /// attitude is ignored, `‖q‖` within [`QUATERNION_UNIT_TOLERANCE`] of 1; unless the
    /// thrust is ignored, the thrust in `[0, 1]`.
    pub fn validate(&self) -> Result<(), SetpointError> {
        let all_finite = self.q_wxyz.iter().chain(self.body_rate_radps.iter()).all(|v| v.is_finite())
            && self.thrust_norm.is_finite();
        if !all_finite {
            return Err(SetpointError::NotFinite);
        }
        if self.type_mask & type_mask::ATTITUDE_IGNORE == 0 {
            let norm = self.q_wxyz.iter().map(|&c| f64::from(c) * f64::from(c)).sum::<f64>().sqrt();
            if (norm - 1.0).abs() > QUATERNION_UNIT_TOLERANCE {
                return Err(SetpointError::QuaternionNotUnit);
            }
        }
        if self.type_mask & type_mask::THROTTLE_IGNORE == 0 && !(0.0..=1.0).contains(&self.thrust_norm) {
            return Err(SetpointError::ThrustOutOfRange);
        }
        Ok(())
    }

    /// The attitude, normalised, unless ignored. Call on a validated setpoint.
    pub fn attitude(&self) -> Option<UnitQuaternion<f64>> {
        if self.type_mask & type_mask::ATTITUDE_IGNORE != 0 {
            return None;
        }
        let [w, x, y, z] = self.q_wxyz.map(f64::from);
        let q = Quaternion::new(w, x, y, z);
        (q.norm() > 0.5).then(|| UnitQuaternion::from_quaternion(q))
    }

    /// The feed-forward body rates, with ignored axes set to 0, rad/s.
    pub fn body_rate(&self) -> Vector3<f64> {
        let [p, q, r] = self.body_rate_radps.map(f64::from);
        let keep = |bit: u8, v: f64| if self.type_mask & bit == 0 { v } else { 0.0 };
        Vector3::new(
            keep(type_mask::BODY_ROLL_RATE_IGNORE, p),
            keep(type_mask::BODY_PITCH_RATE_IGNORE, q),
            keep(type_mask::BODY_YAW_RATE_IGNORE, r),
        )
    }

    /// The thrust in newtons, unless ignored: linear through the hover throttle, clamped to
    /// `[0, thrust_max_n]`.
    pub fn thrust_n(&self, weight_n: f64, hover_throttle: f64, thrust_max_n: f64) -> Option<f64> {
        if self.type_mask & type_mask::THROTTLE_IGNORE != 0 {
            return None;
        }
        let t = f64::from(self.thrust_norm) * weight_n / hover_throttle;
        Some(if t.is_finite() { t.max(0.0).min(thrust_max_n) } else { 0.0 })
    }
}

/// Why an offboard setpoint was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SetpointError {
    /// A NaN or infinity somewhere in it.
    NotFinite,
    /// The quaternion is more than 1e-3 from unit length.
    QuaternionNotUnit,
    /// The thrust is outside `[0, 1]`.
    ThrustOutOfRange,
}

impl fmt::Display for SetpointError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            SetpointError::NotFinite => "setpoint has a NaN or infinite field",
            SetpointError::QuaternionNotUnit => "setpoint quaternion is not unit length",
            SetpointError::ThrustOutOfRange => "setpoint thrust is outside [0, 1]",
        })
    }
}

impl std::error::Error for SetpointError {}

/// `q ⊗ exp(½ ω dt)`: the attitude `q` turned at body rate `ω` for `dt` (exact for constant ω).
pub fn integrate_body_rate(q: &UnitQuaternion<f64>, body_rate_radps: &Vector3<f64>, dt_s: f64) -> UnitQuaternion<f64> {
    let rot = body_rate_radps * dt_s;
    if !(rot.iter().all(|v| v.is_finite())) || rot.norm() == 0.0 {
        return *q;
    }
    q * UnitQuaternion::from_scaled_axis(rot)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation() {
        assert_eq!(AttitudeTarget::level(0.5).validate(), Ok(()));
        let mut t = AttitudeTarget::level(0.5);
        t.q_wxyz[2] = f32::NAN;
        assert_eq!(t.validate(), Err(SetpointError::NotFinite));
        let mut t = AttitudeTarget::level(0.5);
        t.body_rate_radps[1] = f32::INFINITY;
        assert_eq!(t.validate(), Err(SetpointError::NotFinite));
        let mut t = AttitudeTarget::level(f32::NEG_INFINITY);
        t.type_mask = type_mask::THROTTLE_IGNORE;
        assert_eq!(t.validate(), Err(SetpointError::NotFinite), "NaN/inf anywhere, ignored or not");
        let mut t = AttitudeTarget::level(0.5);
        t.q_wxyz[0] = 1.002;
        assert_eq!(t.validate(), Err(SetpointError::QuaternionNotUnit));
        t.q_wxyz[0] = 1.0009;
        assert_eq!(t.validate(), Ok(()));
        assert_eq!(AttitudeTarget::level(1.5).validate(), Err(SetpointError::ThrustOutOfRange));
        assert_eq!(AttitudeTarget::level(-0.1).validate(), Err(SetpointError::ThrustOutOfRange));
        assert_eq!(AttitudeTarget::level(1.0).validate(), Ok(()));
        assert_eq!(AttitudeTarget::level(0.0).validate(), Ok(()));
        // An ignored attitude may be all zeros (rust-mavlink's default).
        let t = AttitudeTarget { q_wxyz: [0.0; 4], body_rate_radps: [0.0, 0.0, 1.0], thrust_norm: 0.5, type_mask: 128 };
        assert_eq!(t.validate(), Ok(()));
        assert_eq!(t.attitude(), None);
    }

    #[test]
    fn conversion() {
        let t = AttitudeTarget {
            q_wxyz: [0.0, 0.0, 0.0, 1.0005],
            body_rate_radps: [1.0, 2.0, 3.0],
            thrust_norm: 0.2,
            type_mask: type_mask::BODY_PITCH_RATE_IGNORE,
        };
        let q = t.attitude().map(|q| q.into_inner());
        assert!(q.is_some_and(|q| (q.norm() - 1.0).abs() < 1e-12 && (q.k - 1.0).abs() < 1e-12));
        assert_eq!(t.body_rate(), Vector3::new(1.0, 0.0, 3.0));
        assert!((t.thrust_n(6.0, 0.4, f64::INFINITY).unwrap_or(f64::NAN) - 3.0).abs() < 1e-6);
        assert_eq!(AttitudeTarget::level(1.0).thrust_n(6.0, 0.4, 10.0), Some(10.0));
    }

    #[test]
    fn body_rate_integration_turns_the_attitude() {
        let q = UnitQuaternion::identity();
        let q1 = integrate_body_rate(&q, &Vector3::new(0.0, 0.0, 1.0), 0.5);
        let (_, _, yaw) = q1.euler_angles();
        assert!((yaw - 0.5).abs() < 1e-12);
        assert_eq!(integrate_body_rate(&q, &Vector3::new(f64::NAN, 0.0, 0.0), 0.5), q);
    }
}
