//! Frame conventions, defined once and tested.
//!
//! - World frame: NED (x north, y east, z down). Gravity is `+g` along z.
//! - Body frame: FRD (x forward, y right, z down). Thrust acts along body `−z`.
//! - Attitude: a unit quaternion `q = (w, x, y, z)` rotating body vectors into the world,
//!   `v_world = q ⋅ v_body` (Hamilton product, nalgebra's convention, MAVLink's
//!   `SET_ATTITUDE_TARGET.q`).
//!
//! These helpers exist so that no module re-derives a column of the rotation matrix by hand.

use nalgebra::{UnitQuaternion, Vector3};

/// Standard gravity, m/s².
pub const STANDARD_GRAVITY_MPS2: f64 = 9.80665;

/// The world z axis (down, NED). `e3` in the paper.
#[inline]
pub fn e3() -> Vector3<f64> {
    Vector3::z()
}

/// The body z axis (down, FRD) expressed in the world: the last column of `R(q)`, `R e3`.
/// Thrust pushes the vehicle along the negative of this vector.
#[inline]
pub fn body_z_in_world(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    Vector3::new(2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))
}

/// Tilt: the angle between the body z axis and the world z axis, in radians (0 = level).
#[inline]
pub fn tilt_rad(q: &UnitQuaternion<f64>) -> f64 {
    body_z_in_world(q).z.clamp(-1.0, 1.0).acos()
}

/// Skew-symmetric matrix `S(v)` with `S(v) w = v × w` (the paper's eq. 7).
#[inline]
pub fn skew(v: &Vector3<f64>) -> nalgebra::Matrix3<f64> {
    v.cross_matrix()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn level_vehicle_body_z_points_down() {
        let q = UnitQuaternion::identity();
        assert!((body_z_in_world(&q) - e3()).norm() < 1e-15);
        assert_eq!(tilt_rad(&q), 0.0);
    }

    #[test]
    fn quaternion_rotates_body_to_world() {
        // Yaw 90° (nose east): the body forward axis points east in NED.
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, FRAC_PI_2);
        let fwd_world = q * Vector3::x();
        assert!((fwd_world - Vector3::y()).norm() < 1e-12);
        // Roll 90° right wing down: the body z (down) axis points west (−y) in NED.
        let q = UnitQuaternion::from_euler_angles(FRAC_PI_2, 0.0, 0.0);
        let z_world = body_z_in_world(&q);
        assert!((z_world - q * Vector3::z()).norm() < 1e-12);
        assert!((z_world + Vector3::y()).norm() < 1e-12);
        // Pitch up 30° (nose up): thrust (−body z) tilts backwards, towards −x.
        let q = UnitQuaternion::from_euler_angles(0.0, 30f64.to_radians(), 0.0);
        let thrust_dir = -body_z_in_world(&q);
        assert!(thrust_dir.x < 0.0 && thrust_dir.z < 0.0);
        assert!((tilt_rad(&q) - 30f64.to_radians()).abs() < 1e-12);
    }

    #[test]
    fn quaternion_components_are_w_x_y_z() {
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, FRAC_PI_2);
        // A yaw of +90° about the down axis: w = cos 45°, z = sin 45°.
        assert!((q.w - (0.25 * std::f64::consts::PI).cos()).abs() < 1e-12);
        assert!((q.k - (0.25 * std::f64::consts::PI).sin()).abs() < 1e-12);
        assert!(q.i.abs() < 1e-15 && q.j.abs() < 1e-15);
    }
}
