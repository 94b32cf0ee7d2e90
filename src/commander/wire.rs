//! A setpoint of the control core as a MAVLink `SET_ATTITUDE_TARGET`.
//!
//! The control core speaks newtons; PX4 (and quadform's simulator) take a normalised collective
//! thrust. A commander maps one to the other with the vehicle's hover throttle `MPC_THR_HOVER`:
//! `thrust = T / (m g) · hover`, clamped to [0, 1] — linear, as PX4's own position controller
//! does. Every field is checked: a setpoint with anything non-finite is not sent at all (the
//! vehicle keeps its last one, and its offboard-loss failsafe covers a silent commander).

use mavlink::dialects::common::{AttitudeTargetTypemask, SET_ATTITUDE_TARGET_DATA};
use quadform_sim::AttitudeSetpoint;

use crate::control::inner_loop::ShapedSetpoint;

/// What a vehicle's thrust normalisation needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThrustScale {
    /// The vehicle's weight, N.
    pub weight_n: f64,
    /// `MPC_THR_HOVER`, the normalised thrust that holds the weight (0, 1].
    pub hover_throttle: f64,
}

impl ThrustScale {
    /// Normalised thrust for `thrust_n`, in [0, 1]; None if the inputs are not usable.
    pub fn normalise(&self, thrust_n: f64) -> Option<f32> {
        let ok = self.weight_n.is_finite()
            && self.weight_n > 0.0
            && self.hover_throttle.is_finite()
            && self.hover_throttle > 0.0
            && self.hover_throttle <= 1.0
            && thrust_n.is_finite();
        ok.then(|| (thrust_n / self.weight_n * self.hover_throttle).clamp(0.0, 1.0) as f32)
    }
}

/// `SET_ATTITUDE_TARGET` for `setpoint` to `(target_system, component 1)` at vehicle time
/// `time_boot_ms`, or None when any number in it is not finite or the quaternion is not unit.
pub fn set_attitude_target(
    setpoint: &AttitudeSetpoint,
    scale: &ThrustScale,
    target_system: u8,
    time_boot_ms: u32,
) -> Option<SET_ATTITUDE_TARGET_DATA> {
    let q = setpoint.attitude;
    let w = setpoint.body_rate_radps;
    let thrust = scale.normalise(setpoint.thrust_n)?;
    let quat = [q.w as f32, q.i as f32, q.j as f32, q.k as f32];
    let rates = [w.x as f32, w.y as f32, w.z as f32];
    if !(quat.iter().chain(&rates).all(|v| v.is_finite())) {
        return None;
    }
    let norm = quat.iter().map(|v| v * v).sum::<f32>().sqrt();
    if (norm - 1.0).abs() > 1e-4 {
        return None;
    }
    Some(SET_ATTITUDE_TARGET_DATA {
        time_boot_ms,
        q: quat,
        body_roll_rate: rates[0],
        body_pitch_rate: rates[1],
        body_yaw_rate: rates[2],
        thrust,
        target_system,
        target_component: 1,
        // Attitude, body rates and thrust are all given: nothing ignored.
        type_mask: AttitudeTargetTypemask::empty(),
    })
}

/// The `SET_ATTITUDE_TARGET` type_mask of a shaped setpoint.
pub fn type_mask(shaped: &ShapedSetpoint) -> AttitudeTargetTypemask {
    let mut mask = AttitudeTargetTypemask::empty();
    if shaped.ignore_body_rates {
        mask |= AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
            | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE;
    }
    if shaped.ignore_attitude {
        mask |= AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE;
    }
    mask
}

/// [`set_attitude_target`] of a [`ShapedSetpoint`] (see [`crate::control::inner_loop::shape`]):
/// its fields, with its type_mask.
pub fn shaped_attitude_target(
    shaped: &ShapedSetpoint,
    scale: &ThrustScale,
    target_system: u8,
    time_boot_ms: u32,
) -> Option<SET_ATTITUDE_TARGET_DATA> {
    let mut m = set_attitude_target(&shaped.setpoint, scale, target_system, time_boot_ms)?;
    m.type_mask = type_mask(shaped);
    Some(m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::inner_loop::{shape, InnerLoopModel, SetpointMode};
    use nalgebra::{UnitQuaternion, Vector3};

    fn scale() -> ThrustScale {
        ThrustScale { weight_n: 0.6 * 9.80665, hover_throttle: 0.4 }
    }

    #[test]
    fn hover_thrust_maps_to_the_hover_throttle() {
        let sp = AttitudeSetpoint::level(0.6 * 9.80665);
        let m = set_attitude_target(&sp, &scale(), 3, 1234);
        let Some(m) = m else { panic!("a valid setpoint was refused") };
        assert!((m.thrust - 0.4).abs() < 1e-6);
        assert_eq!((m.target_system, m.target_component, m.time_boot_ms), (3, 1, 1234));
        assert_eq!(m.q, [1.0, 0.0, 0.0, 0.0]);
        assert!(m.type_mask.is_empty());
        // Twice the weight is twice the hover throttle; beyond the maximum it is clamped.
        assert!((scale().normalise(2.0 * 0.6 * 9.80665).unwrap_or(0.0) - 0.8).abs() < 1e-6);
        assert_eq!(scale().normalise(1e6), Some(1.0));
        assert_eq!(scale().normalise(-5.0), Some(0.0));
    }

    #[test]
    fn the_quaternion_goes_out_w_x_y_z_body_to_ned() {
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
        let sp = AttitudeSetpoint { attitude: q, body_rate_radps: Vector3::new(0.5, -0.25, 1.0), thrust_n: 3.0 };
        let m = set_attitude_target(&sp, &scale(), 1, 0).unwrap_or_else(|| panic!("refused"));
        assert_eq!(m.q, [q.w as f32, q.i as f32, q.j as f32, q.k as f32]);
        assert_eq!((m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate), (0.5, -0.25, 1.0));
    }

    #[test]
    fn each_stack_gets_the_fields_it_uses() {
        let sp = AttitudeSetpoint {
            attitude: UnitQuaternion::from_euler_angles(0.2, 0.0, 0.0),
            body_rate_radps: Vector3::new(0.65, 0.0, 0.0),
            thrust_n: 6.0,
        };
        let level = UnitQuaternion::identity();
        // quadform's own vehicle: today's message.
        let own = shape(&InnerLoopModel::quadform(), SetpointMode::Attitude, &sp, &sp.body_rate_radps, &level);
        assert_eq!((own.setpoint, type_mask(&own)), (sp, AttitudeTargetTypemask::empty()));
        // PX4, attitude mode: rates ignored, attitude led by 0.65/6.5 = 0.1 rad in roll.
        let px4 = shape(&InnerLoopModel::px4_default(), SetpointMode::Attitude, &sp, &sp.body_rate_radps, &level);
        assert_eq!(type_mask(&px4).bits(), 1 | 2 | 4);
        assert!((px4.setpoint.attitude.euler_angles().0 - 0.3).abs() < 1e-3);
        let m = shaped_attitude_target(&px4, &scale(), 2, 0).unwrap_or_else(|| panic!("refused"));
        assert_eq!(m.type_mask.bits(), 7);
        // Body-rate mode: attitude ignored, the rates close on the measured attitude.
        let rate = shape(&InnerLoopModel::px4_default(), SetpointMode::BodyRate, &sp, &sp.body_rate_radps, &level);
        assert_eq!(type_mask(&rate).bits(), 128);
        assert!(rate.setpoint.body_rate_radps.x > 0.65, "{}", rate.setpoint.body_rate_radps);
        assert_eq!(rate.setpoint.thrust_n, 6.0);
    }

    #[test]
    fn nothing_non_finite_is_ever_sent() {
        let good = AttitudeSetpoint::level(5.0);
        for bad in [
            AttitudeSetpoint { thrust_n: f64::NAN, ..good },
            AttitudeSetpoint { thrust_n: f64::INFINITY, ..good },
            AttitudeSetpoint { body_rate_radps: Vector3::new(0.0, f64::NAN, 0.0), ..good },
            AttitudeSetpoint { body_rate_radps: Vector3::new(1e300, 0.0, 0.0), ..good }, // inf as f32
        ] {
            assert!(set_attitude_target(&bad, &scale(), 1, 0).is_none(), "{bad:?}");
        }
        for s in [
            ThrustScale { hover_throttle: 0.0, ..scale() },
            ThrustScale { hover_throttle: f64::NAN, ..scale() },
            ThrustScale { weight_n: 0.0, ..scale() },
        ] {
            assert!(set_attitude_target(&good, &s, 1, 0).is_none());
        }
    }
}
