//! Thrust and tilt limits for real vehicles, altitude first.
//!
//! The position law asks for a specific thrust `u = g e3 − a` (eq. 18). A real vehicle can
//! give at most `T_max/m` of it, should not tilt past `θ_max`, and needs a little thrust to
//! stay controllable. The policy, as PX4's position controller does it:
//! 1. the vertical component is kept first, within `[u_min, T_max/m]` (altitude first);
//! 2. the horizontal component gets what is left of the thrust and of the tilt cone,
//!    `‖u_xy‖ ≤ min(u_z tan θ_max, √((T_max/m)² − u_z²))`, scaled down with its direction kept.
//!
//! A vehicle is therefore never asked to tilt past its limit nor to thrust past its maximum,
//! and when it cannot do everything it holds its height first. A non-finite demand becomes
//! hover. With every limit infinite (the paper's ideal vehicle) `u` passes unchanged.
//! The function is total: any finite input gives a finite output.

use nalgebra::Vector3;

/// Smallest collective thrust commanded in flight, as a fraction of the largest (PX4's
/// `MPC_THR_MIN` default).
pub const MIN_THRUST_FRACTION: f64 = 0.12;

/// Margin kept between the tilt the commander asks for and the vehicle's tilt limit, rad:
/// the attitude loop overshoots a setpoint that swings onto the cap by a few degrees. 8° was
/// tried (docs/saturation.md §6) and not kept: it cost paper-udp's tight circle over a lossy
/// link its margin (`tests/lossy_sequence.rs`, a landing pair at 0.290 m).
pub const TILT_MARGIN_RAD: f64 = 5.0 * std::f64::consts::PI / 180.0;

/// Limits on the specific thrust `u` (thrust per unit mass along the body z axis).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThrustLimits {
    /// Largest specific thrust, m/s² (`T_max/m`; ∞ = unlimited).
    pub accel_max_mps2: f64,
    /// Smallest vertical specific thrust, m/s² (applies only when limited).
    pub vertical_min_mps2: f64,
    /// Tan of the largest tilt (∞ = unlimited).
    pub tan_tilt_max: f64,
    /// Gravity, m/s² (the hover demand for a non-finite input).
    pub gravity_mps2: f64,
}

impl ThrustLimits {
    /// No limits: the paper's ideal vehicle.
    pub fn unlimited(gravity_mps2: f64) -> Self {
        Self { accel_max_mps2: f64::INFINITY, vertical_min_mps2: 0.0, tan_tilt_max: f64::INFINITY, gravity_mps2 }
    }

    /// Limits from a vehicle's largest thrust, its mass and the largest tilt to command.
    /// The smallest vertical thrust is 12 % of the largest thrust (PX4's `MPC_THR_MIN`):
    /// a vehicle never idles its motors in flight, and its thrust direction stays
    /// meaningful while it descends fast.
    pub fn new(thrust_max_n: f64, mass_kg: f64, tilt_max_rad: f64, gravity_mps2: f64) -> Self {
        let tan = if tilt_max_rad.is_finite() && tilt_max_rad < std::f64::consts::FRAC_PI_2 {
            tilt_max_rad.tan()
        } else {
            f64::INFINITY
        };
        let accel_max_mps2 = thrust_max_n / mass_kg;
        Self {
            accel_max_mps2,
            vertical_min_mps2: MIN_THRUST_FRACTION * accel_max_mps2,
            tan_tilt_max: tan,
            gravity_mps2,
        }
    }

    /// True when nothing is limited.
    pub fn is_unlimited(&self) -> bool {
        self.accel_max_mps2 == f64::INFINITY && self.tan_tilt_max == f64::INFINITY
    }

    /// The specific thrust the vehicle will be asked for, and whether it was limited.
    pub fn apply(&self, u: &Vector3<f64>) -> (Vector3<f64>, bool) {
        if !(u.x.is_finite() && u.y.is_finite() && u.z.is_finite()) {
            return (Vector3::new(0.0, 0.0, self.gravity_mps2.min(self.accel_max_mps2)), true);
        }
        if self.is_unlimited() {
            return (*u, false);
        }
        let u_max = self.accel_max_mps2;
        let z = u.z.clamp(self.vertical_min_mps2.min(u_max), u_max);
        let horizontal_room = (u_max - z).max(0.0).sqrt() * (u_max + z).sqrt();
        let h_max = (z * self.tan_tilt_max).min(horizontal_room);
        let h = norm2(u.x, u.y);
        let mut out = Vector3::new(u.x, u.y, z);
        let mut limited = z != u.z;
        if h > h_max {
            let s = if h > 0.0 { h_max / h } else { 0.0 };
            out.x *= s;
            out.y *= s;
            limited = true;
        }
        (out, limited)
    }
}

/// `√(x² + y²)` without libm's slow `hypot`, except where the squares could overflow.
#[inline]
fn norm2(x: f64, y: f64) -> f64 {
    const BIG: f64 = 1e150;
    if x.abs() < BIG && y.abs() < BIG {
        (x * x + y * y).sqrt()
    } else {
        x.hypot(y)
    }
}

impl ThrustLimits {
    /// How fast the limited thrust changes when the demand `u` changes at `u_dot`: the
    /// directional derivative of [`ThrustLimits::apply`], by a central difference over a
    /// 0.1 ms step. Unlimited, it is `u_dot` itself; deep in a limit, it is what is left of
    /// `u_dot` along the limit's surface. Never non-finite.
    ///
    /// Always inlined into the tick's per-vehicle loop, where the unlimited case is one test.
    #[inline(always)]
    pub fn rate_of_change(&self, u: &Vector3<f64>, u_dot: &Vector3<f64>) -> Vector3<f64> {
        if !(u_dot.iter().all(|v| v.is_finite()) && u.iter().all(|v| v.is_finite())) {
            return Vector3::zeros();
        }
        if self.is_unlimited() {
            return *u_dot;
        }
        const H_S: f64 = 1e-4;
        let ahead = self.apply(&(u + u_dot * H_S)).0;
        let behind = self.apply(&(u - u_dot * H_S)).0;
        let d = (ahead - behind) / (2.0 * H_S);
        if d.iter().all(|v| v.is_finite()) {
            d
        } else {
            Vector3::zeros()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn limits() -> ThrustLimits {
        ThrustLimits::new(2.5 * 0.6 * 9.81, 0.6, 60f64.to_radians(), 9.81)
    }

    #[test]
    fn altitude_comes_first() {
        let l = limits();
        // Ask for a lot of sideways and a lot of up: the vertical part is kept whole.
        let (u, limited) = l.apply(&Vector3::new(100.0, 0.0, 20.0));
        assert!(limited);
        assert!((u.z - 20.0).abs() < 1e-12);
        assert!(u.norm() <= l.accel_max_mps2 + 1e-9);
        // Inside the limits nothing changes.
        let v = Vector3::new(1.0, -2.0, 9.81);
        assert_eq!(l.apply(&v), (v, false));
    }

    #[test]
    fn tilt_is_capped() {
        let l = limits();
        let (u, _) = l.apply(&Vector3::new(30.0, 30.0, 5.0));
        let tilt = u.xy().norm().atan2(u.z);
        assert!(tilt <= 60f64.to_radians() + 1e-12, "tilt {tilt}");
        // Asking to point the thrust downwards gives the minimum vertical thrust, upright.
        let (u, _) = l.apply(&Vector3::new(0.0, 0.0, -50.0));
        assert!(u.z > 0.0);
    }

    #[test]
    fn non_finite_becomes_hover() {
        let l = limits();
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let (u, limited) = l.apply(&Vector3::new(bad, 0.0, 1.0));
            assert!(limited && (u - Vector3::new(0.0, 0.0, 9.81)).norm() < 1e-12);
        }
        let (u, _) = ThrustLimits::unlimited(9.81).apply(&Vector3::new(0.0, f64::NAN, 0.0));
        assert!(u.iter().all(|v| v.is_finite()));
    }

    proptest! {
        #[test]
        fn finite_in_finite_out_and_bounds_hold(
            x in proptest::num::f64::NORMAL | proptest::num::f64::ZERO | proptest::num::f64::SUBNORMAL,
            y in proptest::num::f64::NORMAL | proptest::num::f64::ZERO,
            z in proptest::num::f64::NORMAL | proptest::num::f64::ZERO,
            t2w in 1.01f64..10.0,
            tilt_deg in 1.0f64..89.0,
        ) {
            let l = ThrustLimits::new(t2w * 0.6 * 9.81, 0.6, tilt_deg.to_radians(), 9.81);
            let (u, _) = l.apply(&Vector3::new(x, y, z));
            prop_assert!(u.iter().all(|v| v.is_finite()), "{:?} -> {:?}", (x, y, z), u);
            prop_assert!(u.norm() <= l.accel_max_mps2 * (1.0 + 1e-12));
            prop_assert!(u.z > 0.0);
            prop_assert!(u.xy().norm().atan2(u.z) <= tilt_deg.to_radians() + 1e-9);
            let (v, _) = ThrustLimits::unlimited(9.81).apply(&Vector3::new(x, y, z));
            prop_assert!(v.iter().all(|c| c.is_finite()));
        }
    }
}
