//! What happens to a torque the motors cannot give: clipped axis by axis, or cut as a
//! multirotor's motor mixer cuts it ([`TorqueSaturation`], the profile's choice).
//!
//! The vehicle model takes a wrench (collective thrust and body torque), not four motor
//! commands, so saturation is modelled on the torque: each axis has its limit (the profile's
//! `torque_max_nm`, or ±1 in a stack's normalised units). A mixer does not clip roll and
//! pitch axis by axis. PX4's control allocation desaturates roll and pitch together, and
//! ArduPilot's `AP_MotorsMatrix::output_armed_stabilizing` scales roll, pitch and yaw by one
//! `rpy_scale`; either way a roll-and-pitch demand past the limit keeps its direction and
//! loses its size. Clipping each axis alone turns a large tilt demand to 45° (both axes at
//! their limits), and the thrust then swings out of the plane it was asked to turn in
//! (docs/simulator.md, "Torque saturation").
//!
//! Yaw, the weakest axis on a quadrotor and the first both stacks give up, is clamped alone.
//!
//! Per-axis clipping stays the default: every figure in docs/ was measured with it, and the
//! mixer's sweeps (docs/separation.md, "A vehicle whose mixer keeps the direction") are not
//! yet all within the separation line's bounds.

use nalgebra::Vector3;

pub use crate::profile::TorqueSaturation;

/// `torque` within `limit`, cut the way `mode` says. A non-finite axis gives 0.
pub fn saturate(torque: &Vector3<f64>, limit: &Vector3<f64>, mode: TorqueSaturation) -> Vector3<f64> {
    match mode {
        TorqueSaturation::PerAxis => torque.zip_map(limit, |t, m| if t.is_finite() { t.max(-m).min(m) } else { 0.0 }),
        TorqueSaturation::Mixer => desaturate(torque, limit),
    }
}

/// `torque` with roll and pitch scaled down together until both are within `limit`, and yaw
/// clamped to its own. A non-finite axis gives 0 on that axis; an infinite limit is no limit.
pub fn desaturate(torque: &Vector3<f64>, limit: &Vector3<f64>) -> Vector3<f64> {
    let t = torque.map(|v| if v.is_finite() { v } else { 0.0 });
    let over = |i: usize| if limit[i] > 0.0 { t[i].abs() / limit[i] } else { 0.0 };
    let scale = over(0).max(over(1)).max(1.0);
    Vector3::new(t.x / scale, t.y / scale, t.z.clamp(-limit.z, limit.z))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_roll_and_pitch_demand_past_the_limit_keeps_its_direction() {
        let lim = Vector3::new(1.0, 2.0, 0.5);
        let out = desaturate(&Vector3::new(4.0, 2.0, 0.0), &lim);
        assert!((out.x - 1.0).abs() < 1e-12 && (out.y - 0.5).abs() < 1e-12, "{out:?}");
        // Clipped axis by axis it would be (1, 2): 63° off the demand instead of on it.
        let out = desaturate(&Vector3::new(-3.0, 12.0, 0.0), &lim);
        assert!((out.y - 2.0).abs() < 1e-12 && (out.x + 0.5).abs() < 1e-12, "{out:?}");
    }

    #[test]
    fn within_the_limit_nothing_changes_and_yaw_is_clamped_alone() {
        let lim = Vector3::new(1.0, 1.0, 0.2);
        let t = Vector3::new(0.3, -0.9, 0.1);
        assert_eq!(desaturate(&t, &lim), t);
        let out = desaturate(&Vector3::new(0.5, 0.5, -3.0), &lim);
        assert_eq!(out, Vector3::new(0.5, 0.5, -0.2));
    }

    #[test]
    fn per_axis_clips_each_axis_and_the_mixer_keeps_the_direction() {
        let lim = Vector3::repeat(1.0);
        let t = Vector3::new(4.0, 2.0, -3.0);
        assert_eq!(saturate(&t, &lim, TorqueSaturation::PerAxis), Vector3::new(1.0, 1.0, -1.0));
        assert_eq!(saturate(&t, &lim, TorqueSaturation::Mixer), Vector3::new(1.0, 0.5, -1.0));
        let bad = Vector3::new(f64::NAN, 0.5, f64::INFINITY);
        assert_eq!(saturate(&bad, &lim, TorqueSaturation::PerAxis), Vector3::new(0.0, 0.5, 0.0));
    }

    #[test]
    fn non_finite_torque_and_infinite_limits_are_safe() {
        let out = desaturate(&Vector3::new(f64::NAN, f64::INFINITY, 2.0), &Vector3::repeat(1.0));
        assert_eq!(out, Vector3::new(0.0, 0.0, 1.0));
        let t = Vector3::new(1e6, -1e6, 1e3);
        assert_eq!(desaturate(&t, &Vector3::repeat(f64::INFINITY)), t);
    }
}
