//! The horizontal circle (the paper's leader): `x = cx + r cos(φ + φ₀)`, `y = cy + r sin(φ + φ₀)`.
//!
//! φ(t) comes from the shared spin-up (ramp.rs), so the circle can hold its first point and
//! reach its rate smoothly; the derivatives are analytic up to the jerk.

use nalgebra::Vector3;

use super::ramp::spin_up;
use super::TrajectorySample;

/// The sample at `t_s` of the circle of centre `c`, radius `r`, rate `w`, phase `phase_rad`.
pub fn sample(
    c: Vector3<f64>,
    r: f64,
    w: f64,
    phase_rad: f64,
    start_s: f64,
    ramp_s: f64,
    t_s: f64,
) -> TrajectorySample {
    let [phi, d1, d2, d3] = spin_up(t_s, w, start_s, ramp_s);
    let (sn, cs) = (phi + phase_rad).sin_cos();
    let e1 = Vector3::new(cs, sn, 0.0); // radial
    let e2 = Vector3::new(-sn, cs, 0.0); // tangential
    TrajectorySample {
        position_m: c + e1 * r,
        velocity_mps: e2 * (r * d1),
        accel_mps2: e2 * (r * d2) - e1 * (r * d1 * d1),
        jerk_mps3: e2 * (r * (d3 - d1 * d1 * d1)) - e1 * (3.0 * r * d1 * d2),
    }
}
