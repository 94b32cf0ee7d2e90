//! The onboard position controller that flies Position, Hold, Takeoff and Land: position →
//! velocity → acceleration → thrust vector → attitude setpoint for the vehicle's own attitude
//! law.
//!
//! It is a small cascade in PX4's shape (P on position, P on velocity, hover feed-forward),
//! not the paper's backstepping law, because the simulator crate must not depend on the
//! commander crate and an autopilot's hold/land controller only has to be steady and gentle:
//! ```text
//! v_sp = clamp(φ(p_t − p))                     (speed limits; Land sets v_sp,z itself)
//! a_sp = clamp(K_v (v_sp − v))                 (acceleration limits)
//! u    = g e3 − a_sp                           (specific thrust along body z, NED)
//! u    ← altitude first: u_z ≤ T_max/m, ‖u_xy‖ ≤ min(u_z tan θ_max, √((T_max/m)² − u_z²))
//! T    = m ‖u‖,  body z = u/‖u‖,  heading held  →  q_d
//! ```
//! With `K_v = 4 K_p` each axis is critically damped, `s² + K_v s + K_v K_p = (s + 2K_p)²`, so a
//! takeoff or a hold settles without overshoot. The position loop `φ` is that P law only near
//! the target: a linear law asks for a deceleration `K_p v` when approaching at `v`, more than
//! the acceleration limit above `a/K_p` (3 m/s), and the saturated cascade then overshoots by
//! metres and swings back. Beyond `r* = b/K_p²` (horizontal norm; vertical on its own) `φ`
//! asks for `√(2b(r − r*/2))`, the speed from which braking at `b` (the limits' `brake_*`,
//! below the acceleration limit to leave the velocity loop room) stops exactly at the target;
//! it is C¹ at `r*`. [`PositionController::braking_point`] inverts `φ`, so a hold entered at
//! any speed starts with `v_sp = v` and comes to rest on its point. The thrust and tilt
//! limits are the profile's;
//! an unlimited (ideal) profile still gets [`DEFAULT_TILT_MAX_RAD`] so that a hold never asks
//! for an absurd attitude. Everything here is a pure function of the state and the target,
//! total over its inputs: a non-finite input gives a level hover setpoint, never a NaN.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::profile::{Airframe, Profile};
use crate::setpoint::AttitudeSetpoint;
use crate::state::RigidBodyState;

/// Tilt limit used when the profile has none (the ideal profile), rad (35°).
pub const DEFAULT_TILT_MAX_RAD: f64 = 35.0 * std::f64::consts::PI / 180.0;

/// Gains of the cascade.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PositionGains {
    /// Horizontal position gain, 1/s (PX4 `MPC_XY_P` is 0.95).
    pub pos_xy_p_per_s: f64,
    /// Vertical position gain, 1/s (PX4 `MPC_Z_P` is 1.0).
    pub pos_z_p_per_s: f64,
    /// Horizontal velocity gain, 1/s.
    pub vel_xy_p_per_s: f64,
    /// Vertical velocity gain, 1/s (PX4 `MPC_Z_VEL_P_ACC` is 4.0).
    pub vel_z_p_per_s: f64,
}

impl Default for PositionGains {
    /// `K_p = 1/s, K_v = 4/s` on every axis: critically damped, poles at −2 rad/s, ten times
    /// slower than the attitude loop.
    fn default() -> Self {
        Self { pos_xy_p_per_s: 1.0, pos_z_p_per_s: 1.0, vel_xy_p_per_s: 4.0, vel_z_p_per_s: 4.0 }
    }
}

/// Speed and acceleration limits of the onboard modes (PX4's auto-mode defaults).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionLimits {
    /// Horizontal speed, m/s (PX4 `MPC_XY_CRUISE` 5).
    pub vel_xy_max_mps: f64,
    /// Climb speed, m/s (PX4 `MPC_Z_V_AUTO_UP` 3).
    pub vel_up_max_mps: f64,
    /// Descent speed, m/s (PX4 `MPC_Z_V_AUTO_DN` 1.5).
    pub vel_down_max_mps: f64,
    /// Horizontal acceleration, m/s² (PX4 `MPC_ACC_HOR` 3).
    pub acc_xy_max_mps2: f64,
    /// Upward acceleration, m/s² (PX4 `MPC_ACC_UP_MAX` 4).
    pub acc_up_max_mps2: f64,
    /// Downward acceleration, m/s² (PX4 `MPC_ACC_DOWN_MAX` 3).
    pub acc_down_max_mps2: f64,
    /// Horizontal deceleration the position loop plans its approach with, m/s² (2.5): below
    /// `acc_xy_max_mps2`, the rest being the velocity loop's room to catch up.
    pub brake_xy_mps2: f64,
    /// Vertical deceleration the position loop plans its approach with, m/s² (2.5, below
    /// both vertical acceleration limits).
    pub brake_z_mps2: f64,
}

impl Default for MotionLimits {
    fn default() -> Self {
        Self {
            vel_xy_max_mps: 5.0,
            vel_up_max_mps: 3.0,
            vel_down_max_mps: 1.5,
            acc_xy_max_mps2: 3.0,
            acc_up_max_mps2: 4.0,
            acc_down_max_mps2: 3.0,
            brake_xy_mps2: 2.5,
            brake_z_mps2: 2.5,
        }
    }
}

/// What the controller should hold.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PositionTarget {
    /// The position to hold (NED), m. Its z is ignored when `vertical_speed_mps` is set.
    pub position_m: Vector3<f64>,
    /// Track this vertical speed (NED: positive = down) instead of the height, m/s (Land).
    pub vertical_speed_mps: Option<f64>,
    /// Largest climb speed for this target, m/s (Takeoff's `MPC_TKO_SPEED`); the limits'
    /// own climb speed caps it.
    pub climb_speed_max_mps: f64,
    /// Heading to hold, rad.
    pub yaw_rad: f64,
}

impl PositionTarget {
    /// Hold `position_m` at heading `yaw_rad`.
    pub fn hold(position_m: Vector3<f64>, yaw_rad: f64) -> Self {
        Self { position_m, vertical_speed_mps: None, climb_speed_max_mps: f64::INFINITY, yaw_rad }
    }

    /// Hold the horizontal position of `position_m` and descend at `speed_mps`.
    pub fn descend(position_m: Vector3<f64>, speed_mps: f64, yaw_rad: f64) -> Self {
        Self { position_m, vertical_speed_mps: Some(speed_mps), climb_speed_max_mps: f64::INFINITY, yaw_rad }
    }

    /// True when every number is usable (the climb cap may be +∞).
    pub fn is_finite(&self) -> bool {
        self.position_m.iter().all(|v| v.is_finite())
            && self.vertical_speed_mps.is_none_or(f64::is_finite)
            && !self.climb_speed_max_mps.is_nan()
            && self.yaw_rad.is_finite()
    }
}

/// The cascade bound to a vehicle's mass and limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PositionController {
    /// Gains.
    pub gains: PositionGains,
    /// Speed and acceleration limits.
    pub limits: MotionLimits,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Gravity, m/s².
    pub gravity_mps2: f64,
    /// Largest collective thrust, N (∞ = unlimited).
    pub thrust_max_n: f64,
    /// Largest tilt commanded, rad.
    pub tilt_max_rad: f64,
}

impl PositionController {
    /// The controller for this airframe and profile, with default gains and limits.
    pub fn new(airframe: &Airframe, profile: &Profile) -> Self {
        let tilt = profile.tilt_max_rad;
        let tilt_max_rad = if tilt.is_finite() && tilt > 0.0 && tilt < std::f64::consts::FRAC_PI_2 {
            tilt
        } else {
            DEFAULT_TILT_MAX_RAD
        };
        let thrust_max_n = if profile.thrust_max_n > 0.0 { profile.thrust_max_n } else { f64::INFINITY };
        Self {
            gains: PositionGains::default(),
            limits: MotionLimits::default(),
            mass_kg: airframe.mass_kg,
            gravity_mps2: airframe.gravity_mps2,
            thrust_max_n,
            tilt_max_rad,
        }
    }

    /// The acceleration (NED, m/s²) the cascade asks for, before the thrust and tilt limits.
    pub fn acceleration_mps2(&self, state: &RigidBodyState, target: &PositionTarget) -> Vector3<f64> {
        let g = &self.gains;
        let l = &self.limits;
        let e = target.position_m - state.position_m;
        let v = state.velocity_mps;
        let r_xy = e.x.hypot(e.y);
        let speed_xy = approach_speed_mps(r_xy, g.pos_xy_p_per_s, l.brake_xy_mps2);
        let scale = if r_xy > 0.0 { speed_xy / r_xy } else { 0.0 };
        let (vx, vy) = clamp_norm2(scale * e.x, scale * e.y, l.vel_xy_max_mps);
        let climb_max = target.climb_speed_max_mps.min(l.vel_up_max_mps).max(0.0);
        let vz = match target.vertical_speed_mps {
            Some(speed) => speed,
            None => e.z.signum() * approach_speed_mps(e.z.abs(), g.pos_z_p_per_s, l.brake_z_mps2),
        }
        .max(-climb_max)
        .min(l.vel_down_max_mps);
        let (ax, ay) = clamp_norm2(g.vel_xy_p_per_s * (vx - v.x), g.vel_xy_p_per_s * (vy - v.y), l.acc_xy_max_mps2);
        let az = (g.vel_z_p_per_s * (vz - v.z)).max(-l.acc_up_max_mps2).min(l.acc_down_max_mps2);
        Vector3::new(ax, ay, az)
    }

    /// The attitude setpoint that flies `state` towards `target`.
    pub fn setpoint(&self, state: &RigidBodyState, target: &PositionTarget) -> AttitudeSetpoint {
        if !state.is_finite() || !target.is_finite() {
            let yaw = if target.yaw_rad.is_finite() { target.yaw_rad } else { 0.0 };
            return self.hover(yaw);
        }
        let a = self.acceleration_mps2(state, target);
        let u = self.limit_specific_thrust(&Vector3::new(-a.x, -a.y, self.gravity_mps2 - a.z));
        let norm = u.norm();
        if !(norm.is_finite() && norm > 1e-9) {
            return self.hover(target.yaw_rad);
        }
        let thrust_n = (self.mass_kg * norm).min(self.thrust_max_n);
        AttitudeSetpoint {
            attitude: attitude_from_thrust_direction(&(u / norm), target.yaw_rad),
            body_rate_radps: Vector3::zeros(),
            thrust_n,
        }
    }

    /// Level at `yaw_rad`, thrust = weight (or the most the vehicle has).
    pub fn hover(&self, yaw_rad: f64) -> AttitudeSetpoint {
        AttitudeSetpoint {
            attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad),
            body_rate_radps: Vector3::zeros(),
            thrust_n: (self.mass_kg * self.gravity_mps2).min(self.thrust_max_n),
        }
    }

    /// Altitude first: keep the vertical specific thrust within `(0, T_max/m]`, then give the
    /// horizontal part what is left of the thrust and of the tilt cone, direction kept.
    fn limit_specific_thrust(&self, u: &Vector3<f64>) -> Vector3<f64> {
        let u_max = self.thrust_max_n / self.mass_kg;
        // max/min rather than clamp: never panics, whatever limits a caller put in the pub fields.
        let z = u.z.max(0.05 * self.gravity_mps2.min(u_max)).min(u_max);
        let thrust_room = if u_max.is_finite() { ((u_max - z).max(0.0) * (u_max + z)).sqrt() } else { f64::INFINITY };
        let h_max = (z * self.tilt_max_rad.tan()).min(thrust_room);
        let (x, y) = clamp_norm2(u.x, u.y, h_max);
        Vector3::new(x, y, z)
    }
}

/// The attitude whose body z axis (down) is `body_z_world` (unit) with heading `yaw_rad`:
/// body x is kept in the vertical plane of the heading, as PX4's `bodyzToAttitude` does.
pub fn attitude_from_thrust_direction(body_z_world: &Vector3<f64>, yaw_rad: f64) -> UnitQuaternion<f64> {
    let n = body_z_world;
    let (s, c) = yaw_rad.sin_cos();
    let y_c = Vector3::new(-s, c, 0.0);
    let cross = y_c.cross(n);
    let cross_norm = cross.norm();
    let (x_b, y_b) = if cross_norm > 1e-6 {
        let x_b = cross / cross_norm;
        (x_b, n.cross(&x_b))
    } else {
        // Body z along the heading's right axis (a 90° roll): use the heading axis instead.
        let x_c = Vector3::new(c, s, 0.0);
        let y_b = n.cross(&x_c).normalize();
        (y_b.cross(n), y_b)
    };
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x_b, y_b, *n]));
    UnitQuaternion::from_rotation_matrix(&r)
}

/// The speed the position loop asks for at `distance_m` from its target, m/s: `gain · r` up to
/// `r* = brake/gain²`, then `√(2·brake·(r − r*/2))`, the speed from which braking at
/// `brake_mps2` stops at the target (C¹ at `r*`). A gain or deceleration that is not
/// positive (or is ∞) leaves the law linear; a NaN distance gives 0.
fn approach_speed_mps(distance_m: f64, gain_per_s: f64, brake_mps2: f64) -> f64 {
    let r = if distance_m.is_nan() { 0.0 } else { distance_m.max(0.0) };
    let k = gain_per_s.max(1e-6);
    if !(brake_mps2 > 0.0 && brake_mps2.is_finite()) {
        return k * r;
    }
    let r_star = brake_mps2 / (k * k);
    if r <= r_star {
        k * r
    } else {
        (2.0 * brake_mps2 * (r - 0.5 * r_star)).sqrt()
    }
}

/// The inverse of [`approach_speed_mps`]: the distance at which the position loop asks for
/// `speed_mps`, m.
fn approach_distance_m(speed_mps: f64, gain_per_s: f64, brake_mps2: f64) -> f64 {
    let v = if speed_mps.is_nan() { 0.0 } else { speed_mps.abs() };
    let k = gain_per_s.max(1e-6);
    if !(brake_mps2 > 0.0 && brake_mps2.is_finite()) || v <= brake_mps2 / k {
        v / k
    } else {
        v * v / (2.0 * brake_mps2) + brake_mps2 / (2.0 * k * k)
    }
}

impl PositionController {
    /// Where to hold when switching to a hold while moving at `velocity_mps`: the point the
    /// cascade brings the vehicle to rest at without a jolt or an overshoot. It lies along
    /// the horizontal velocity at the distance where the position loop asks for the
    /// horizontal speed the vehicle has (and likewise vertically), so that the first velocity
    /// setpoint is the velocity the vehicle already has (up to the speed limits) and the
    /// deceleration asked for after it never exceeds the planned `brake_*`: `p + v/K_p` at
    /// low speed, `p + v̂ (v²/2b + b/2K_p²)` above `b/K_p`. A non-finite result gives `p`.
    pub fn braking_point(&self, position_m: &Vector3<f64>, velocity_mps: &Vector3<f64>) -> Vector3<f64> {
        let g = &self.gains;
        let l = &self.limits;
        let speed_xy = velocity_mps.x.hypot(velocity_mps.y);
        let d_xy = approach_distance_m(speed_xy, g.pos_xy_p_per_s, l.brake_xy_mps2);
        let scale = if speed_xy > 0.0 { d_xy / speed_xy } else { 0.0 };
        let d_z = velocity_mps.z.signum() * approach_distance_m(velocity_mps.z, g.pos_z_p_per_s, l.brake_z_mps2);
        let p = position_m + Vector3::new(scale * velocity_mps.x, scale * velocity_mps.y, d_z);
        if p.iter().all(|v| v.is_finite()) {
            p
        } else {
            *position_m
        }
    }
}

/// `(x, y)` scaled down, direction kept, so that its norm is at most `max`.
fn clamp_norm2(x: f64, y: f64, max: f64) -> (f64, f64) {
    let n = x.hypot(y);
    if n > max {
        let s = if n.is_finite() { max / n } else { 0.0 };
        (x * s, y * s)
    } else {
        (x, y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::AttitudeGains;
    use crate::frame::{body_z_in_world, tilt_rad};
    use crate::vehicle::Vehicle;
    use proptest::prelude::*;

    fn controller() -> (Airframe, Profile, PositionController) {
        let a = Airframe::paper();
        let p = Profile::realistic(&a, 2.5);
        (a, p, PositionController::new(&a, &p))
    }

    #[test]
    fn at_the_target_it_hovers_level_at_its_weight() {
        let (a, _, c) = controller();
        let s = RigidBodyState::at_rest(Vector3::new(1.0, 2.0, -3.0));
        let sp = c.setpoint(&s, &PositionTarget::hold(s.position_m, 0.0));
        assert!((sp.thrust_n - a.weight_n()).abs() < 1e-9);
        assert!(sp.attitude.angle() < 1e-12);
    }

    #[test]
    fn heading_is_held() {
        let (_, _, c) = controller();
        let s = RigidBodyState::at_rest(Vector3::zeros());
        let yaw = 2.0;
        let sp = c.setpoint(&s, &PositionTarget::hold(Vector3::new(1.0, 0.0, 0.0), yaw));
        let (_, _, got) = sp.attitude.euler_angles();
        assert!((got - yaw).abs() < 1e-9, "{got}");
    }

    #[test]
    fn tilts_towards_a_target_ahead_and_climbs_to_one_above() {
        let (a, _, c) = controller();
        let s = RigidBodyState::at_rest(Vector3::zeros());
        // Target north: thrust (−body z) leans north, i.e. nose down (negative pitch).
        let sp = c.setpoint(&s, &PositionTarget::hold(Vector3::new(1.0, 0.0, 0.0), 0.0));
        let thrust_dir = -body_z_in_world(&sp.attitude);
        assert!(thrust_dir.x > 0.0 && thrust_dir.y.abs() < 1e-12);
        // Target above: more than the weight, level.
        let sp = c.setpoint(&s, &PositionTarget::hold(Vector3::new(0.0, 0.0, -1.0), 0.0));
        assert!(sp.thrust_n > a.weight_n());
        assert!(tilt_rad(&sp.attitude) < 1e-12);
        // Land: descend at the given speed with less than the weight.
        let sp = c.setpoint(&s, &PositionTarget::descend(Vector3::zeros(), 0.7, 0.0));
        assert!(sp.thrust_n < a.weight_n());
    }

    #[test]
    fn far_targets_respect_thrust_and_tilt_limits() {
        let (_, p, c) = controller();
        let ideal = PositionController::new(&Airframe::paper(), &Profile::ideal());
        assert_eq!(ideal.tilt_max_rad, DEFAULT_TILT_MAX_RAD);
        for ctl in [c, ideal] {
            let mut s = RigidBodyState::at_rest(Vector3::zeros());
            s.velocity_mps = Vector3::new(-30.0, 20.0, 15.0);
            let sp = ctl.setpoint(&s, &PositionTarget::hold(Vector3::new(1e6, -1e6, -1e6), 0.0));
            assert!(sp.thrust_n <= p.thrust_max_n + 1e-9);
            assert!(tilt_rad(&sp.attitude) <= ctl.tilt_max_rad + 1e-9);
        }
    }

    #[test]
    fn non_finite_inputs_give_a_level_hover() {
        let (a, _, c) = controller();
        let mut s = RigidBodyState::at_rest(Vector3::zeros());
        s.velocity_mps.x = f64::NAN;
        let sp = c.setpoint(&s, &PositionTarget::hold(Vector3::zeros(), 0.0));
        assert!(sp.is_valid() && (sp.thrust_n - a.weight_n()).abs() < 1e-9);
        let s = RigidBodyState::at_rest(Vector3::zeros());
        let sp = c.setpoint(&s, &PositionTarget::hold(Vector3::new(f64::INFINITY, 0.0, 0.0), f64::NAN));
        assert!(sp.is_valid());
        // Finite, but the error overflows to ∞.
        let s = RigidBodyState::at_rest(Vector3::repeat(-f64::MAX));
        let sp = c.setpoint(&s, &PositionTarget::hold(Vector3::repeat(f64::MAX), 0.0));
        assert!(sp.is_valid() && sp.thrust_n <= c.thrust_max_n);
    }

    #[test]
    fn approach_speed_is_linear_then_a_braking_curve_and_c1_at_the_knee() {
        let (k, b) = (1.0, 2.5);
        let knee = b / (k * k);
        assert!((approach_speed_mps(1.0, k, b) - 1.0).abs() < 1e-12, "linear near the target");
        let (below, above) = (approach_speed_mps(knee - 1e-7, k, b), approach_speed_mps(knee + 1e-7, k, b));
        assert!((below - above).abs() < 1e-6, "continuous at the knee");
        let slope = |r: f64| (approach_speed_mps(r + 1e-6, k, b) - approach_speed_mps(r - 1e-6, k, b)) / 2e-6;
        assert!((slope(knee - 1e-4) - slope(knee + 1e-4)).abs() < 1e-3, "C¹ at the knee");
        for i in 0..2000 {
            let r = 0.01 * f64::from(i);
            let v = approach_speed_mps(r, k, b);
            // Following v_sp = φ(r) in to the target asks for a deceleration φ'(r)·φ(r) ≤ b.
            assert!(slope(r + 1e-3) * v <= b + 1e-3, "r {r}: {}", slope(r + 1e-3) * v);
            assert!((approach_distance_m(v, k, b) - r).abs() < 1e-9, "inverse at r {r}");
        }
        // Degenerate limits fall back to the linear law; NaN and negative distances to 0.
        for bad in [0.0, -1.0, f64::INFINITY, f64::NAN] {
            assert_eq!(approach_speed_mps(7.0, k, bad), 7.0);
            assert_eq!(approach_distance_m(7.0, k, bad), 7.0);
        }
        assert_eq!(approach_speed_mps(f64::NAN, k, b), 0.0);
        assert_eq!(approach_speed_mps(-3.0, k, b), 0.0);
        assert_eq!(approach_distance_m(f64::NAN, k, b), 0.0);
    }

    #[test]
    fn braking_point_is_far_enough_to_stop_at_the_planned_deceleration() {
        let (_, _, c) = controller();
        let p = Vector3::new(1.0, 2.0, -10.0);
        // 8 m/s across: v²/2b + b/2K_p² = 12.8 + 1.25 m ahead, along the velocity.
        let bp = c.braking_point(&p, &Vector3::new(0.0, -8.0, 0.0));
        assert!((bp - Vector3::new(1.0, 2.0 - 14.05, -10.0)).norm() < 1e-9, "{bp:?}");
        // Slow: the linear law's p + v/K_p.
        let bp = c.braking_point(&p, &Vector3::new(0.6, 0.8, -1.0));
        assert!((bp - Vector3::new(1.6, 2.8, -11.0)).norm() < 1e-9, "{bp:?}");
        // Not finite: where the vehicle is.
        for v in
            [Vector3::new(f64::NAN, 0.0, 0.0), Vector3::new(0.0, f64::INFINITY, 0.0), Vector3::new(0.0, 0.0, 1e300)]
        {
            assert_eq!(c.braking_point(&p, &v), p, "{v:?}");
        }
    }

    #[test]
    fn braking_point_starts_the_hold_without_a_jolt() {
        let (_, _, c) = controller();
        let mut s = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -5.0));
        s.velocity_mps = Vector3::new(1.0, -0.5, -2.0);
        let t = PositionTarget::hold(c.braking_point(&s.position_m, &s.velocity_mps), 0.0);
        assert!(c.acceleration_mps2(&s, &t).norm() < 1e-12);
    }

    /// A closed loop with the real vehicle: from 3 m off in every axis it settles without
    /// overshooting by more than a centimetre.
    #[test]
    fn closed_loop_settles_without_overshoot() {
        for profile in [Profile::realistic(&Airframe::paper(), 2.5), Profile::ideal()] {
            let a = Airframe::paper();
            let c = PositionController::new(&a, &profile);
            let start = Vector3::new(3.0, -3.0, -2.0);
            let mut v = Vehicle::new(a, profile, AttitudeGains::default(), RigidBodyState::at_rest(start), None);
            let target = PositionTarget::hold(Vector3::new(0.0, 0.0, -5.0), 0.0);
            for _ in 0..10_000 {
                v.command(c.setpoint(&v.state, &target));
                v.step(1e-3);
                let e = v.state.position_m - target.position_m;
                // Never past the target on any axis (start is on the + side of x, − side of y, + side of z).
                assert!(e.x > -0.01 && e.y < 0.01 && e.z > -0.01, "overshoot: {e:?}");
            }
            assert!((v.state.position_m - target.position_m).norm() < 0.01, "{:?}", v.state.position_m);
        }
    }

    proptest! {
        #[test]
        fn output_is_always_a_valid_limited_setpoint(
            px in -1e4f64..1e4, py in -1e4f64..1e4, pz in -1e4f64..1e4,
            vx in -100f64..100.0, vy in -100f64..100.0, vz in -100f64..100.0,
            tx in -1e4f64..1e4, ty in -1e4f64..1e4, tz in -1e4f64..1e4,
            yaw in -10f64..10.0, t2w in 0.5f64..5.0,
        ) {
            let a = Airframe::paper();
            let p = Profile::realistic(&a, t2w);
            let c = PositionController::new(&a, &p);
            let mut s = RigidBodyState::at_rest(Vector3::new(px, py, pz));
            s.velocity_mps = Vector3::new(vx, vy, vz);
            let sp = c.setpoint(&s, &PositionTarget::hold(Vector3::new(tx, ty, tz), yaw));
            prop_assert!(sp.is_valid());
            prop_assert!(sp.thrust_n <= p.thrust_max_n + 1e-9);
            prop_assert!(tilt_rad(&sp.attitude) <= c.tilt_max_rad + 1e-6);
        }
    }
}
