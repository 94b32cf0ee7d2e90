//! From a thrust direction and a heading to a desired attitude and its body rates (the
//! paper's step from eq. 18 through eq. 3 and eq. 2 to `q_id`).
//!
//! The desired body z axis is `n = u/‖u‖`. With the heading `ψ_d` (0 in the paper) the
//! desired rotation is the ZYX-Euler one of eq. 3: the body x axis is kept perpendicular to
//! the heading's right-hand axis `y_c = (−sin ψ, cos ψ, 0)`,
//! ```text
//! x_b = (y_c × n)/‖y_c × n‖,  y_b = n × x_b,  z_b = n,  R_d = [x_b y_b z_b],  q_d = q(R_d)
//! ```
//! (near `n ∥ y_c`, a 90° roll, the heading axis `x_c` is used instead).
//! The feed-forward body rates of that attitude follow from `Ṙ_d = R_d S(ω_d)`:
//! ```text
//! ṅ = (I − n nᵀ) u̇ / ‖u‖,   ω1 = −y_b·ṅ,   ω2 = x_b·ṅ,
//! ω3 = (ω2 (n·y_c) − x_b·ẏ_c) / (y_b·y_c),  ẏ_c = −ψ̇ (cos ψ, sin ψ, 0)
//! ```

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// The desired attitude and its feed-forward body rates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeReference {
    /// `q_d`, body FRD → world NED.
    pub attitude: UnitQuaternion<f64>,
    /// `ω_d` in the desired body frame, rad/s.
    pub body_rate_radps: Vector3<f64>,
}

/// The attitude whose body z axis is along `u` with heading `yaw_rad`, and its body rates
/// when `u` changes at `u_dot` and the heading at `yaw_rate_radps`.
///
/// Always inlined: in the tick's per-vehicle loop the heading's `sin_cos` is then computed once
/// per tick instead of once per vehicle (a call per vehicle cost the lockstep bench 8–10 %).
#[inline(always)]
pub fn attitude_reference(
    u: &Vector3<f64>,
    u_dot: &Vector3<f64>,
    yaw_rad: f64,
    yaw_rate_radps: f64,
) -> AttitudeReference {
    let norm = u.norm();
    let inv_norm = if norm > 1e-9 { 1.0 / norm } else { 0.0 };
    let n = if norm > 1e-9 { u * inv_norm } else { Vector3::z() };
    let (s, c) = yaw_rad.sin_cos();
    let y_c = Vector3::new(-s, c, 0.0);
    let x_c = Vector3::new(c, s, 0.0);
    let cross = y_c.cross(&n);
    let cross_norm = cross.norm();
    let (x_b, y_b) = if cross_norm > 1e-6 {
        let x_b = cross * (1.0 / cross_norm);
        (x_b, n.cross(&x_b))
    } else {
        let y_b = n.cross(&x_c).normalize();
        (y_b.cross(&n), y_b)
    };
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x_b, y_b, n]));
    let attitude = UnitQuaternion::from_rotation_matrix(&r);

    let n_dot = (u_dot - n * n.dot(u_dot)) * inv_norm;
    let w1 = -y_b.dot(&n_dot);
    let w2 = x_b.dot(&n_dot);
    let y_c_dot = -yaw_rate_radps * x_c;
    let denom = y_b.dot(&y_c);
    let w3 = if denom.abs() > 1e-6 { (w2 * n.dot(&y_c) - x_b.dot(&y_c_dot)) / denom } else { 0.0 };
    AttitudeReference { attitude, body_rate_radps: Vector3::new(w1, w2, w3) }
}

/// The attitude `lead_s` on along its own feed-forward body rates: `q_d ⊗ exp(ω_d·lead_s)`
/// (rates in the desired body frame). The commander sends this instead of `q_d` when the
/// mission sets `[control] setpoint_lead_s`: an autopilot holds an attitude setpoint until the
/// next one arrives (PX4 and quadform's own stack alike), and over a lossy, jittery link the
/// one it flies is often older than the newest sent (the next was lost, or overtaken by an
/// older one). On a turning thrust direction (paper-udp's circle) that age is a lag every
/// vehicle shares; the lead is its feed-forward (docs/separation.md, "Over a lossy link").
/// `lead_s` = 0, or non-finite rates or lead: `attitude` unchanged.
pub fn led(attitude: &UnitQuaternion<f64>, body_rate_radps: &Vector3<f64>, lead_s: f64) -> UnitQuaternion<f64> {
    let turn = body_rate_radps * lead_s;
    if lead_s == 0.0 || !turn.iter().all(|x| x.is_finite()) {
        return *attitude;
    }
    attitude * UnitQuaternion::from_scaled_axis(turn)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hover_is_level_and_heading_is_honoured() {
        let r = attitude_reference(&Vector3::new(0.0, 0.0, 9.81), &Vector3::zeros(), 0.0, 0.0);
        assert!(r.attitude.angle() < 1e-12);
        let r = attitude_reference(&Vector3::new(0.0, 0.0, 9.81), &Vector3::zeros(), 0.7, 0.0);
        let (roll, pitch, yaw) = r.attitude.euler_angles();
        assert!(roll.abs() < 1e-12 && pitch.abs() < 1e-12 && (yaw - 0.7).abs() < 1e-12);
    }

    #[test]
    fn body_z_is_along_u_and_yaw_is_the_zyx_euler_yaw() {
        for u in [Vector3::new(3.0, -2.0, 9.0), Vector3::new(-8.0, 1.0, 2.0), Vector3::new(1.0, 2.0, -5.0)] {
            for yaw in [0.0, 0.4, -2.0] {
                let r = attitude_reference(&u, &Vector3::zeros(), yaw, 0.0);
                let z = r.attitude * Vector3::z();
                assert!((z - u.normalize()).norm() < 1e-12);
                if u.z > 0.0 {
                    let (_, _, psi) = r.attitude.euler_angles();
                    assert!((psi - yaw).abs() < 1e-9, "yaw {psi} vs {yaw}");
                }
            }
        }
    }

    /// The analytic body rates equal the finite-difference rates of the attitude itself.
    #[test]
    fn body_rates_match_finite_differences() {
        let u0 = Vector3::new(2.0, -1.5, 8.0);
        let u_dot = Vector3::new(-3.0, 4.0, 1.0);
        let (yaw0, yaw_rate) = (0.3, 0.8);
        let h = 1e-6;
        let a = attitude_reference(&(u0 - u_dot * h), &u_dot, yaw0 - yaw_rate * h, yaw_rate);
        let b = attitude_reference(&(u0 + u_dot * h), &u_dot, yaw0 + yaw_rate * h, yaw_rate);
        let mid = attitude_reference(&u0, &u_dot, yaw0, yaw_rate);
        let fd = (a.attitude.inverse() * b.attitude).scaled_axis() / (2.0 * h);
        assert!((fd - mid.body_rate_radps).norm() < 1e-6, "fd {fd:?} vs {:?}", mid.body_rate_radps);
    }

    #[test]
    fn degenerate_directions_stay_finite() {
        for u in [Vector3::zeros(), Vector3::new(0.0, 1.0, 0.0), Vector3::new(0.0, -1e-12, 0.0)] {
            let r = attitude_reference(&u, &Vector3::new(1.0, 1.0, 1.0), 0.0, 0.0);
            assert!(r.attitude.coords.iter().all(|v| v.is_finite()));
            assert!(r.body_rate_radps.iter().all(|v| v.is_finite()));
        }
    }
    #[test]
    fn a_led_attitude_is_where_its_rates_take_it_and_no_lead_changes_nothing() {
        let q = UnitQuaternion::from_euler_angles(0.3, -0.2, 0.1);
        let w = Vector3::new(1.0, -2.0, 0.5);
        assert_eq!(led(&q, &w, 0.0), q);
        assert_eq!(led(&q, &Vector3::new(f64::NAN, 0.0, 0.0), 0.01), q);
        assert_eq!(led(&q, &w, f64::INFINITY), q);
        // 10 ms on: the same as integrating the body rates in small steps.
        let mut stepped = q;
        for _ in 0..1000 {
            stepped *= UnitQuaternion::from_scaled_axis(w * 1e-5);
        }
        let l = led(&q, &w, 0.01);
        assert!(l.angle_to(&stepped) < 1e-9, "{}", l.angle_to(&stepped));
        // It turned by |w| · 10 ms from where it was, about the body axis along w.
        assert!((l.angle_to(&q) - w.norm() * 0.01).abs() < 1e-12);
        let axis = (q.inverse() * l).axis().map(|a| a.into_inner()).unwrap_or_else(Vector3::zeros);
        assert!((axis - w.normalize()).norm() < 1e-9, "{axis:?}");
    }
}
