//! The rigid-body model of the paper's eq. 6, with its typos mended, and its integrator.
//!
//! ```text
//! ξ̇ = v
//! v̇ = g e3 − (T/m) R(q) e3 − (d/m)(v − w)  (NED, thrust along body −z, linear drag d, wind w)
//! q̇ = ½ q ⊗ (0, ω)
//! J ω̇ = τ − ω × J ω
//! ```
//! The paper prints `R(q)ᵀ e3` and `ω̇ = τ − S(ω)ω`; with `R` rotating body → world the thrust
//! direction is `R e3`, and Euler's equation needs the inertia (see docs/equations.md). The
//! drag acts on the velocity relative to the air, `w` being the wind ([`crate::wind`]), held
//! over the step like the inputs; with `w = 0` the term is exactly the paper's `−(d/m) v`.
//!
//! Integration is classical fourth-order Runge–Kutta with the inputs held over the step
//! (zero-order hold, as a digital controller applies them), then the quaternion is
//! renormalised. At 1 kHz this is far more accurate than the 1 mm the step-halving test asks.
//! The functions are plain and allocation-free: they are the physics hot path.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::profile::Airframe;
use crate::state::RigidBodyState;

/// Forces and torques held constant over one integration step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Wrench {
    /// Collective thrust, N, along body −z.
    pub thrust_n: f64,
    /// Body torque (FRD), N·m.
    pub torque_nm: Vector3<f64>,
}

/// Time derivative of the state, in the same layout (the quaternion rate is not unit).
#[derive(Clone, Copy, Debug)]
struct Derivative {
    velocity: Vector3<f64>,
    acceleration: Vector3<f64>,
    q_dot: Quaternion<f64>,
    body_accel: Vector3<f64>,
}

/// Everything the right-hand side needs besides the state, gathered once per step.
#[derive(Clone, Copy, Debug)]
struct Coefficients {
    gravity: f64,
    thrust_per_mass: f64,
    drag_per_mass: f64,
    /// The air's velocity (the wind), m/s, NED.
    air: Vector3<f64>,
    inertia: Vector3<f64>,
    inertia_inv: Vector3<f64>,
    torque: Vector3<f64>,
}

#[inline(always)]
fn derivative(c: &Coefficients, v: &Vector3<f64>, q: &Quaternion<f64>, w: &Vector3<f64>) -> Derivative {
    // Body z in world for a (near-)unit quaternion; RK stages drift from unit by O(dt⁵).
    let (qw, qx, qy, qz) = (q.w, q.i, q.j, q.k);
    let body_z =
        Vector3::new(2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx), qw * qw - qx * qx - qy * qy + qz * qz);
    let acceleration = Vector3::new(0.0, 0.0, c.gravity) - body_z * c.thrust_per_mass - (v - c.air) * c.drag_per_mass;
    // q̇ = ½ q ⊗ (0, ω)
    let q_dot = Quaternion::new(
        -0.5 * (qx * w.x + qy * w.y + qz * w.z),
        0.5 * (qw * w.x + qy * w.z - qz * w.y),
        0.5 * (qw * w.y + qz * w.x - qx * w.z),
        0.5 * (qw * w.z + qx * w.y - qy * w.x),
    );
    // J ω̇ = τ − ω × Jω, J diagonal.
    let jw = c.inertia.component_mul(w);
    let body_accel = (c.torque - w.cross(&jw)).component_mul(&c.inertia_inv);
    Derivative { velocity: *v, acceleration, q_dot, body_accel }
}

/// The world-frame acceleration the model gives for this state, wrench and wind (m/s², NED).
pub fn acceleration_mps2(
    airframe: &Airframe,
    drag_nspm: f64,
    air_mps: &Vector3<f64>,
    state: &RigidBodyState,
    thrust_n: f64,
) -> Vector3<f64> {
    let body_z = crate::frame::body_z_in_world(&state.attitude);
    Vector3::new(0.0, 0.0, airframe.gravity_mps2)
        - body_z * (thrust_n / airframe.mass_kg)
        - (state.velocity_mps - air_mps) * (drag_nspm / airframe.mass_kg)
}

/// Advance `state` by `dt_s` under a constant `wrench` and air velocity `air_mps` (m/s, NED)
/// with RK4; the attitude stays unit.
pub fn step_rk4(
    airframe: &Airframe,
    drag_nspm: f64,
    air_mps: &Vector3<f64>,
    state: &mut RigidBodyState,
    wrench: &Wrench,
    dt_s: f64,
) {
    let c = Coefficients {
        gravity: airframe.gravity_mps2,
        thrust_per_mass: wrench.thrust_n / airframe.mass_kg,
        drag_per_mass: drag_nspm / airframe.mass_kg,
        air: *air_mps,
        inertia: airframe.inertia_kgm2,
        inertia_inv: airframe.inertia_kgm2.map(|j| 1.0 / j),
        torque: wrench.torque_nm,
    };
    let p0 = state.position_m;
    let v0 = state.velocity_mps;
    let q0 = *state.attitude.quaternion();
    let w0 = state.body_rate_radps;
    let h = dt_s;

    let k1 = derivative(&c, &v0, &q0, &w0);
    let v = v0 + k1.acceleration * (0.5 * h);
    let q = q0 + k1.q_dot * (0.5 * h);
    let w = w0 + k1.body_accel * (0.5 * h);
    let k2 = derivative(&c, &v, &q, &w);
    let v = v0 + k2.acceleration * (0.5 * h);
    let q = q0 + k2.q_dot * (0.5 * h);
    let w = w0 + k2.body_accel * (0.5 * h);
    let k3 = derivative(&c, &v, &q, &w);
    let v = v0 + k3.acceleration * h;
    let q = q0 + k3.q_dot * h;
    let w = w0 + k3.body_accel * h;
    let k4 = derivative(&c, &v, &q, &w);

    let sixth = h / 6.0;
    state.position_m = p0 + (k1.velocity + (k2.velocity + k3.velocity) * 2.0 + k4.velocity) * sixth;
    state.velocity_mps = v0 + (k1.acceleration + (k2.acceleration + k3.acceleration) * 2.0 + k4.acceleration) * sixth;
    state.body_rate_radps = w0 + (k1.body_accel + (k2.body_accel + k3.body_accel) * 2.0 + k4.body_accel) * sixth;
    let q1 = q0 + (k1.q_dot + (k2.q_dot + k3.q_dot) * 2.0 + k4.q_dot) * sixth;
    // Renormalise with one division (a quaternion `/ norm` would take four).
    state.attitude = UnitQuaternion::new_unchecked(q1 * (1.0 / q1.norm()));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::STANDARD_GRAVITY_MPS2;

    const CALM: Vector3<f64> = Vector3::new(0.0, 0.0, 0.0);

    fn paper() -> Airframe {
        Airframe::paper()
    }

    #[test]
    fn hover_equilibrium_holds() {
        let a = paper();
        let mut s = RigidBodyState::at_rest(Vector3::new(1.0, -2.0, -3.0));
        let w = Wrench { thrust_n: a.weight_n(), torque_nm: Vector3::zeros() };
        for _ in 0..10_000 {
            step_rk4(&a, 0.0, &CALM, &mut s, &w, 1e-3);
        }
        assert!((s.position_m - Vector3::new(1.0, -2.0, -3.0)).norm() < 1e-9, "{:?}", s.position_m);
        assert!(s.velocity_mps.norm() < 1e-9);
        assert!(s.attitude.angle() < 1e-12);
    }

    #[test]
    fn free_fall_matches_g() {
        let a = paper();
        let mut s = RigidBodyState::at_rest(Vector3::zeros());
        let w = Wrench { thrust_n: 0.0, torque_nm: Vector3::zeros() };
        let t = 2.0;
        for _ in 0..2000 {
            step_rk4(&a, 0.0, &CALM, &mut s, &w, 1e-3);
        }
        let g = STANDARD_GRAVITY_MPS2;
        assert!((s.position_m.z - 0.5 * g * t * t).abs() < 1e-9, "z = {}", s.position_m.z);
        assert!((s.velocity_mps.z - g * t).abs() < 1e-9);
        assert!(s.position_m.xy().norm() < 1e-12);
    }

    #[test]
    fn thrust_tilted_accelerates_sideways_in_ned() {
        // Roll right (positive roll about forward axis): thrust tilts to the right (east, +y).
        let a = paper();
        let mut s = RigidBodyState::at_rest(Vector3::zeros());
        s.attitude = UnitQuaternion::from_euler_angles(0.3, 0.0, 0.0);
        let acc = acceleration_mps2(&a, 0.0, &CALM, &s, a.weight_n() / 0.3f64.cos());
        assert!(acc.y > 0.0 && acc.z.abs() < 1e-12 && acc.x.abs() < 1e-12, "{acc:?}");
        let w = Wrench { thrust_n: a.weight_n() / 0.3f64.cos(), torque_nm: Vector3::zeros() };
        step_rk4(&a, 0.0, &CALM, &mut s, &w, 1e-3);
        assert!(s.velocity_mps.y > 0.0);
    }

    #[test]
    fn torque_free_spin_keeps_unit_quaternion_and_angular_momentum() {
        // An asymmetric body tumbling about a non-principal axis: ω changes, L = R J ω does not.
        let a = Airframe { mass_kg: 1.0, inertia_kgm2: Vector3::new(0.2, 0.3, 0.05), gravity_mps2: 0.0 };
        let mut s = RigidBodyState::at_rest(Vector3::zeros());
        s.body_rate_radps = Vector3::new(3.0, 0.2, 5.0);
        let momentum = |s: &RigidBodyState| s.attitude * a.inertia_kgm2.component_mul(&s.body_rate_radps);
        let energy =
            |s: &RigidBodyState| 0.5 * s.body_rate_radps.dot(&a.inertia_kgm2.component_mul(&s.body_rate_radps));
        let l0 = momentum(&s);
        let e0 = energy(&s);
        let w = Wrench { thrust_n: 0.0, torque_nm: Vector3::zeros() };
        let mut max_unit_err: f64 = 0.0;
        for _ in 0..20_000 {
            step_rk4(&a, 0.0, &CALM, &mut s, &w, 1e-3);
            max_unit_err = max_unit_err.max((s.attitude.quaternion().norm() - 1.0).abs());
        }
        assert!(max_unit_err < 1e-12, "|q| drifted by {max_unit_err}");
        assert!((momentum(&s) - l0).norm() < 1e-6 * l0.norm(), "L drifted: {:?} vs {:?}", momentum(&s), l0);
        assert!((energy(&s) - e0).abs() < 1e-6 * e0);
        // The spin really did tumble (ω is not constant for an asymmetric body).
        assert!((s.body_rate_radps - Vector3::new(3.0, 0.2, 5.0)).norm() > 0.1);
    }

    #[test]
    fn linear_drag_gives_terminal_velocity() {
        let a = paper();
        let d = 0.3;
        let mut s = RigidBodyState::at_rest(Vector3::zeros());
        let w = Wrench { thrust_n: 0.0, torque_nm: Vector3::zeros() };
        for _ in 0..60_000 {
            step_rk4(&a, d, &CALM, &mut s, &w, 1e-3);
        }
        let terminal = a.mass_kg * a.gravity_mps2 / d;
        assert!((s.velocity_mps.z - terminal).abs() < 1e-3 * terminal);
    }

    #[test]
    fn drag_carries_the_vehicle_with_the_wind() {
        // Weight balanced, level: drag alone accelerates it towards the wind's velocity, with
        // the time constant m/d, and it ends moving with the air.
        let a = paper();
        let d = 0.3;
        let wind = Vector3::new(3.0, -1.0, 0.0);
        let mut s = RigidBodyState::at_rest(Vector3::zeros());
        let acc = acceleration_mps2(&a, d, &wind, &s, a.weight_n());
        assert!((acc - wind * (d / a.mass_kg)).norm() < 1e-12, "{acc:?}");
        let w = Wrench { thrust_n: a.weight_n(), torque_nm: Vector3::zeros() };
        let tau_s = a.mass_kg / d;
        for _ in 0..(tau_s * 1000.0).round() as usize {
            step_rk4(&a, d, &wind, &mut s, &w, 1e-3);
        }
        // After one time constant: 1 − e⁻¹ of the wind's velocity.
        let expected = wind * (1.0 - (-1.0f64).exp());
        assert!((s.velocity_mps - expected).norm() < 1e-9, "{:?} vs {:?}", s.velocity_mps, expected);
    }
}
