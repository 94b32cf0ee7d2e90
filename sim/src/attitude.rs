//! The onboard unit-quaternion backstepping attitude law (the paper's eq. 19–20, derived
//! consistently; the derivation is in docs/attitude-law.md).
//!
//! ```text
//! q̃  = q_d* ⊗ q, sign chosen so that η̃ ≥ 0        (shortest rotation, no unwinding)
//! z3 = vec(q̃),  R̃ = R(q̃),  ω̃ = ω − R̃ᵀ ω_d
//! α2 = −k3 z3,  z4 = ω̃ − α2
//! τ  = ω × Jω + J (R̃ᵀ ω̇_d − S(ω̃) R̃ᵀ ω_d + α̇2) − k4 z4 − z3,   α̇2 = −½ k3 (η̃ I + S(z3)) ω̃
//! V  = 2 (1 − η̃) + ½ z4ᵀ J z4,   V̇ = −k3 ‖z3‖² − k4 ‖z4‖²
//! ```
//! With a rate-limited profile the rate reference `R̃ᵀ ω_d + α2` is clamped per axis to 90 %
//! of the limit (as PX4 clamps its rate setpoint, with room for overshoot) and its derivative
//! is dropped on a clamped axis; the torque is then cut to the profile's torque limit, axis by
//! axis or, with the profile's `torque_saturation = "mixer"`, roll and pitch together
//! ([`crate::mixer`]). On a torque-limited profile `α2` is shaped so that the vehicle can
//! always brake in time, per axis or (with the mixer) roll and pitch as one vector
//! ([`AttitudeLaw::virtual_rate`]).
//!
//! A law is a pure function of the state and the setpoint: it keeps no memory between calls.

use nalgebra::{UnitQuaternion, Vector3};

use crate::profile::{Airframe, Profile};
use crate::setpoint::AttitudeSetpoint;
use crate::state::RigidBodyState;

/// The rate reference is clamped to this fraction of the body-rate limit, so that the rate
/// itself, which overshoots its reference a little in a hard manoeuvre, stays within it.
pub const RATE_SETPOINT_FRACTION: f64 = 0.9;

/// Gains of the attitude backstepping law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeGains {
    /// Attitude-error gain `k3` (1/s): the rate that the error quaternion is driven at.
    pub k3: f64,
    /// Rate-error gain `k4` (N·m·s/rad): damping of the body-rate error.
    pub k4: f64,
}

impl Default for AttitudeGains {
    /// k3 = 100 /s and k4 = 30 N·m·s: for the paper's inertia the poles about roll and pitch
    /// are near −k3/2 = −50 and −k4/J = −150 rad/s, five to fifteen times faster than the
    /// position loop, which keeps the cascade's time-scale separation (k3 = 40, k4 = 16 was too
    /// slow on the paper's circle). See docs/attitude-law.md.
    fn default() -> Self {
        Self { k3: 100.0, k4: 30.0 }
    }
}

/// The error terms of the law at one instant, for tests, logs and telemetry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeError {
    /// Scalar part of the error quaternion, `η̃ ≥ 0`.
    pub eta: f64,
    /// Vector part of the error quaternion (`z3`).
    pub z3: Vector3<f64>,
    /// Body-rate error against the virtual control (`z4`), rad/s.
    pub z4: Vector3<f64>,
    /// The Lyapunov function `V = 2(1 − η̃) + ½ z4ᵀ J z4`.
    pub lyapunov: f64,
}

/// The attitude law bound to an airframe, a profile and gains.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeLaw {
    /// Inertia diagonal, kg·m².
    pub inertia_kgm2: Vector3<f64>,
    /// Gains.
    pub gains: AttitudeGains,
    /// Body-rate limit per axis, rad/s (∞ = none).
    pub body_rate_max_radps: Vector3<f64>,
    /// Torque limit per axis, N·m (∞ = none).
    pub torque_max_nm: Vector3<f64>,
    /// `τ_max/J` per axis, rad/s² (∞ = none): the angular acceleration the shaping of α2
    /// plans with.
    pub angular_accel_max_radps2: Vector3<f64>,
    /// How a torque past the limit is cut, and so whether roll and pitch are shaped as one
    /// vector (the mixer's) or axis by axis.
    pub torque_saturation: crate::mixer::TorqueSaturation,
}

impl AttitudeLaw {
    /// The law for this airframe and profile.
    pub fn new(airframe: &Airframe, profile: &Profile, gains: AttitudeGains) -> Self {
        Self {
            inertia_kgm2: airframe.inertia_kgm2,
            gains,
            body_rate_max_radps: profile.body_rate_max_radps,
            torque_max_nm: profile.torque_max_nm,
            angular_accel_max_radps2: profile.torque_max_nm.component_div(&airframe.inertia_kgm2),
            torque_saturation: profile.torque_saturation,
        }
    }

    /// The body torque (N·m) that tracks `setpoint` from `state`, and the error terms.
    ///
    /// `body_accel_ff_radps2` is the desired angular acceleration `ω̇_d` (zero when unknown,
    /// as it is over MAVLink).
    pub fn torque(
        &self,
        state: &RigidBodyState,
        setpoint: &AttitudeSetpoint,
        body_accel_ff_radps2: &Vector3<f64>,
    ) -> (Vector3<f64>, AttitudeError) {
        let j = self.inertia_kgm2;
        let k4 = self.gains.k4;
        let w = state.body_rate_radps;

        let (eta, z3, r_err) = error_quaternion(&state.attitude, &setpoint.attitude);
        // R̃ᵀ, built once for the two vectors it maps (cheaper than two quaternion rotations).
        let r_err_t = r_err.to_rotation_matrix().into_inner().transpose();
        // R̃ᵀ ω_d: the desired rate seen in the current body frame.
        let wd_body = r_err_t * setpoint.body_rate_radps;
        let w_err = w - wd_body; // ω̃
                                 // ż3 = ½ (η̃ I + S(z3)) ω̃
        let z3_dot = 0.5 * (eta * w_err + z3.cross(&w_err));
        let (alpha2, alpha2_dot) = self.virtual_rate(&z3, &z3_dot);
        // Rate reference and its derivative, clamped per axis on rate-limited vehicles.
        let mut rate_ref = wd_body + alpha2;
        let mut rate_ref_dot = r_err_t * body_accel_ff_radps2 - w_err.cross(&wd_body) + alpha2_dot;
        for i in 0..3 {
            let lim = RATE_SETPOINT_FRACTION * self.body_rate_max_radps[i];
            if rate_ref[i].abs() > lim {
                rate_ref[i] = rate_ref[i].clamp(-lim, lim);
                rate_ref_dot[i] = 0.0;
            }
        }
        let z4 = w - rate_ref;
        let jw = j.component_mul(&w);
        let tau = w.cross(&jw) + j.component_mul(&rate_ref_dot) - k4 * z4 - z3;
        let tau = crate::mixer::saturate(&tau, &self.torque_max_nm, self.torque_saturation);
        let lyapunov = 2.0 * (1.0 - eta) + 0.5 * z4.dot(&j.component_mul(&z4));
        (tau, AttitudeError { eta, z3, z4, lyapunov })
    }
}

impl AttitudeLaw {
    /// The virtual control `α2(z3)` and its rate `α̇2` for `ż3`.
    ///
    /// `α2 = −k3 z3` (the paper's law) while the braking it implies is within the torque
    /// the vehicle has. On a torque-limited vehicle it is shaped like the position law's
    /// approach: with `a = τ_max/J` and `r* = a/k3²`, beyond `r*` the rate asked for is
    /// `√(2a(|z3| − r*/2))` (C¹ at `r*`). Since the remaining angle is `θ ≈ 2|z3|`, that is
    /// `ω ≈ √(2 (a/2) θ)`: a rate the vehicle can stop from within the remaining angle using
    /// half its angular acceleration, the other half being kept for motor lag, gyroscopic
    /// torque and the other axes. `z3ᵀ α2 ≤ 0` still holds, so V̇ stays negative, and a large
    /// error no longer winds the rate up into an overshoot.
    ///
    /// With [`crate::mixer::TorqueSaturation::Mixer`] roll and pitch are shaped together, on
    /// the length of their part of `z3`, with the smaller of their two `a`: the mixer keeps a
    /// roll-and-pitch torque's direction and cuts its size ([`crate::mixer`]), so a rate asked
    /// for along the error is braked along it. Shaped axis by axis, a large roll error took the
    /// roll axis to its limit, the mixer scaled the pitch torque down with it, and pitch, shaped
    /// for its full torque, overshot (paper-udp's windy form-up: 60.4° against a 60° limit).
    /// Yaw is shaped alone.
    fn virtual_rate(&self, z3: &Vector3<f64>, z3_dot: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let k3 = self.gains.k3;
        let shaped = |a: f64, r: f64| -> Option<(f64, f64)> {
            // (φ(r), φ'(r)) beyond r*, None within it (the linear law).
            let r_star = a / (k3 * k3);
            (!(r <= r_star || r.is_nan())).then(|| {
                let phi = (2.0 * a * (r - 0.5 * r_star)).sqrt();
                (phi, a / phi)
            })
        };
        let mut alpha = -k3 * z3;
        let mut alpha_dot = -k3 * z3_dot;
        let per_axis = self.torque_saturation == crate::mixer::TorqueSaturation::PerAxis;
        for i in if per_axis { 0..3 } else { 2..3 } {
            if let Some((phi, dphi)) = shaped(self.angular_accel_max_radps2[i], z3[i].abs()) {
                alpha[i] = -phi * z3[i].signum();
                alpha_dot[i] = -dphi * z3_dot[i];
            }
        }
        if per_axis {
            return (alpha, alpha_dot);
        }
        let a_rp = self.angular_accel_max_radps2.x.min(self.angular_accel_max_radps2.y);
        let rp = Vector3::new(z3.x, z3.y, 0.0);
        let r = rp.norm();
        if let Some((phi, dphi)) = shaped(a_rp, r) {
            // α2 = −φ(r) ẑ; α̇2 = −(φ/r)(ż − ẑ(ẑ·ż)) − φ′ ẑ(ẑ·ż), in the roll-pitch plane.
            let unit = rp / r;
            let zd = Vector3::new(z3_dot.x, z3_dot.y, 0.0);
            let along = unit.dot(&zd);
            let rate = -(phi / r) * (zd - unit * along) - unit * (dphi * along);
            alpha.x = -phi * unit.x;
            alpha.y = -phi * unit.y;
            alpha_dot.x = rate.x;
            alpha_dot.y = rate.y;
        }
        (alpha, alpha_dot)
    }
}

/// Error quaternion `q̃ = q_d* ⊗ q` with the sign chosen so that `η̃ ≥ 0` (shortest rotation).
/// Returns `(η̃, vec(q̃), q̃ as a rotation)`.
pub fn error_quaternion(
    q: &UnitQuaternion<f64>,
    q_d: &UnitQuaternion<f64>,
) -> (f64, Vector3<f64>, UnitQuaternion<f64>) {
    let mut e = q_d.inverse() * q;
    if e.w < 0.0 {
        e = UnitQuaternion::new_unchecked(-e.into_inner());
    }
    (e.w, e.imag(), e)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{step_rk4, Wrench};

    fn law() -> (Airframe, AttitudeLaw) {
        let a = Airframe::paper();
        (a, AttitudeLaw::new(&a, &Profile::ideal(), AttitudeGains::default()))
    }

    /// Simulate the closed attitude loop; return (V samples, final angle error).
    fn fly(
        q0: UnitQuaternion<f64>,
        w0: Vector3<f64>,
        sp: AttitudeSetpoint,
        law: &AttitudeLaw,
        a: &Airframe,
        seconds: f64,
    ) -> (Vec<f64>, f64) {
        let mut s = RigidBodyState::at_rest(Vector3::zeros());
        s.attitude = q0;
        s.body_rate_radps = w0;
        let dt = 1e-3;
        let mut vs = Vec::new();
        let mut qd = sp.attitude;
        for _ in 0..(seconds / dt) as usize {
            let sp_now = AttitudeSetpoint { attitude: qd, ..sp };
            let (tau, err) = law.torque(&s, &sp_now, &Vector3::zeros());
            vs.push(err.lyapunov);
            step_rk4(a, 0.0, &Vector3::zeros(), &mut s, &Wrench { thrust_n: 0.0, torque_nm: tau }, dt);
            // The desired attitude itself moves with ω_d (a consistent reference).
            qd = UnitQuaternion::new_normalize(
                qd.into_inner() + qd.into_inner() * nalgebra::Quaternion::from_imag(sp.body_rate_radps) * (0.5 * dt),
            );
        }
        (vs, (qd.inverse() * s.attitude).angle())
    }

    #[test]
    fn lyapunov_decreases_along_a_170_degree_manoeuvre() {
        let (a, law) = law();
        let axis = nalgebra::Unit::new_normalize(Vector3::new(1.0, -0.4, 0.3));
        let q0 = UnitQuaternion::from_axis_angle(&axis, 170f64.to_radians());
        let sp = AttitudeSetpoint::level(0.0);
        let (vs, final_err) = fly(q0, Vector3::new(0.5, -1.0, 2.0), sp, &law, &a, 2.0);
        assert!(vs[0] > 1.5, "starts with a large error: V0 = {}", vs[0]);
        for (k, w) in vs.windows(2).enumerate() {
            assert!(w[1] <= w[0] + 1e-9, "V rose at step {k}: {} -> {}", w[0], w[1]);
        }
        assert!(final_err < 1e-3, "final error {final_err} rad");
    }

    #[test]
    fn lyapunov_decreases_while_tracking_a_rotating_reference() {
        let (a, law) = law();
        let q0 = UnitQuaternion::from_euler_angles(1.2, -0.8, 2.5);
        let sp = AttitudeSetpoint {
            attitude: UnitQuaternion::identity(),
            body_rate_radps: Vector3::new(0.7, -0.3, 1.5),
            thrust_n: 0.0,
        };
        let (vs, final_err) = fly(q0, Vector3::zeros(), sp, &law, &a, 3.0);
        for (k, w) in vs.windows(2).enumerate() {
            assert!(w[1] <= w[0] + 1e-9, "V rose at step {k}: {} -> {}", w[0], w[1]);
        }
        assert!(final_err < 1e-3, "final error {final_err} rad");
    }

    #[test]
    fn shortest_rotation_sign_is_chosen() {
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, 3.0);
        let qd = UnitQuaternion::from_euler_angles(0.0, 0.0, -3.0);
        // q is 0.283 rad past −π from qd: the short way round is through ±π, not 6 rad back.
        let (eta, z3, _) = error_quaternion(&q, &qd);
        assert!(eta >= 0.0);
        let angle = 2.0 * z3.norm().atan2(eta);
        assert!((angle - (2.0 * std::f64::consts::PI - 6.0)).abs() < 1e-12, "{angle}");
        // Negated quaternion, same rotation, same error.
        let qn = UnitQuaternion::new_unchecked(-q.into_inner());
        let (eta2, z32, _) = error_quaternion(&qn, &qd);
        assert!((eta - eta2).abs() < 1e-15 && (z3 - z32).norm() < 1e-15);
    }

    #[test]
    fn limits_are_honoured() {
        let a = Airframe::paper();
        let p = Profile::realistic(&a, 2.5);
        let law = AttitudeLaw::new(&a, &p, AttitudeGains::default());
        let mut s = RigidBodyState::at_rest(Vector3::zeros());
        s.attitude = UnitQuaternion::from_euler_angles(2.0, 0.5, -1.0);
        let (tau, _) = law.torque(&s, &AttitudeSetpoint::level(1.0), &Vector3::zeros());
        for i in 0..3 {
            assert!(tau[i].abs() <= p.torque_max_nm[i] + 1e-12);
        }
    }

    #[test]
    fn with_the_mixer_a_large_tilt_error_is_turned_along_itself_and_its_rate_matches_finite_differences() {
        let a = Airframe::paper();
        let mixer = Profile { torque_saturation: crate::mixer::TorqueSaturation::Mixer, ..Profile::realistic(&a, 2.5) };
        let law = AttitudeLaw::new(&a, &mixer, AttitudeGains::default());
        // 50° of roll and 20° of pitch to go, far past r*: the rate asked for points along the
        // error in the roll-pitch plane (axis by axis it would be near 45°).
        let z3 = Vector3::new(0.40, 0.15, 0.0);
        let (alpha, _) = law.virtual_rate(&z3, &Vector3::zeros());
        let cross = alpha.x * z3.y - alpha.y * z3.x;
        assert!(cross.abs() < 1e-12 && alpha.x < 0.0, "{alpha:?}");
        // And α̇2 is the derivative of α2 along ż3, radial and tangential parts alike.
        let zd = Vector3::new(-0.3, 0.7, 0.2);
        let h = 1e-6;
        let (ahead, _) = law.virtual_rate(&(z3 + zd * h), &Vector3::zeros());
        let (behind, _) = law.virtual_rate(&(z3 - zd * h), &Vector3::zeros());
        let (_, rate) = law.virtual_rate(&z3, &zd);
        assert!(((ahead - behind) / (2.0 * h) - rate).norm() < 1e-5, "{rate:?}");
    }
}
