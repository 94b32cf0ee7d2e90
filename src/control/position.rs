//! The backstepping position law (the paper's eq. 14–18).
//!
//! ```text
//! z1 = ξ̃ = ξ − ξ_r,   ė = v − ξ̇_r
//! α1 = −k1 z1,  z2 = ė − α1
//! f  = α̇1 − z1 − k2 z2 = −(k1 + k2) ė − (1 + k1 k2) z1         (eq. 18's feedback part)
//! a  = ξ̈_r + f,   u = g e3 − a,   T = m ‖u‖,   n = u / ‖u‖     (eq. 18)
//! ```
//! so that `ξ̃̈ + (k1+k2) ξ̃̇ + (1+k1k2) ξ̃ = 0`: with k1 = k2 = 10 the poles are −10 ± 1i.
//!
//! **Approach shaping (realistic vehicles).** With a finite `approach_accel_mps2 = a_b`, the
//! virtual control is `α1 = −φ(‖z1‖) ẑ1` with `φ(r) = k1 r` up to `r* = a_b / k1²` and
//! `φ(r) = √(2 a_b (r − r*/2))` beyond (C¹ at r*). Far from its slot a vehicle then closes at
//! the speed it can still brake from at `a_b`, instead of building up a speed the linear law
//! would have to reverse with more thrust than the vehicle has. Near the slot (r ≤ r*) the law
//! is exactly the paper's. It stays a backstepping design: `V = ½‖z1‖² + ½‖z2‖²` gives
//! `V̇ = −φ(r) r − k2 ‖z2‖²`.

use nalgebra::{Matrix3, Vector3};

/// Gains of the position law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PositionGains {
    /// First backstepping gain `k1`, 1/s.
    pub k1: f64,
    /// Second backstepping gain `k2`, 1/s.
    pub k2: f64,
    /// Braking acceleration of the approach shaping, m/s² (`∞` = the paper's linear law).
    pub approach_accel_mps2: f64,
}

impl PositionGains {
    /// The paper's gains: k1 = k2 = 10, no approach shaping.
    pub fn paper() -> Self {
        Self { k1: 10.0, k2: 10.0, approach_accel_mps2: f64::INFINITY }
    }
}

/// The output of the law for one vehicle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PositionLawOutput {
    /// Feedback acceleration `f` on top of the reference acceleration, m/s² (NED).
    pub feedback_accel_mps2: Vector3<f64>,
    /// Time derivative of `f` along the nominal closed loop, m/s³.
    pub feedback_jerk_mps3: Vector3<f64>,
}

/// The feedback part of eq. 18 for position error `z1` and velocity error `e_dot`.
///
/// Its derivative is taken along the nominal closed loop (`ë = f`), which is what the
/// attitude reference needs for the feed-forward body rates; the curvature term of the
/// shaped virtual control (`J̇α ė`) is neglected.
///
/// Always inlined into the tick's per-vehicle loop (which has one copy for everyone present and
/// one for the rest): as a call it cost the lockstep bench about 2 %.
#[inline(always)]
pub fn feedback(gains: &PositionGains, z1: &Vector3<f64>, e_dot: &Vector3<f64>) -> PositionLawOutput {
    let (k1, k2) = (gains.k1, gains.k2);
    if z1.norm_squared() <= (gains.approach_accel_mps2 / (k1 * k1)).powi(2) {
        // The paper's linear law (eq. 18), and its derivative along ë = f.
        let f = -(k1 + k2) * e_dot - (1.0 + k1 * k2) * z1;
        let f_dot = -(k1 + k2) * f - (1.0 + k1 * k2) * e_dot;
        return PositionLawOutput { feedback_accel_mps2: f, feedback_jerk_mps3: f_dot };
    }
    let (alpha1, j_alpha) = virtual_velocity(gains, z1);
    let alpha1_dot = j_alpha * e_dot;
    let z2 = e_dot - alpha1;
    let f = alpha1_dot - z1 - gains.k2 * z2;
    // ḟ = J̇α ė + Jα ë − ė − k2 (ë − α̇1), with ë = f and J̇α ė neglected.
    let f_dot = j_alpha * f - e_dot - gains.k2 * (f - alpha1_dot);
    PositionLawOutput { feedback_accel_mps2: f, feedback_jerk_mps3: f_dot }
}

/// The virtual velocity `α1(z1)` and its Jacobian `∂α1/∂z1`.
fn virtual_velocity(gains: &PositionGains, z1: &Vector3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
    let k1 = gains.k1;
    let a_b = gains.approach_accel_mps2;
    let r = z1.norm();
    let r_star = a_b / (k1 * k1);
    if r <= r_star || r.is_nan() {
        // Linear region (always, for the paper's law): α1 = −k1 z1.
        return (-k1 * z1, Matrix3::from_diagonal_element(-k1));
    }
    let e = z1 / r;
    let phi = (2.0 * a_b * (r - 0.5 * r_star)).sqrt();
    let dphi = a_b / phi;
    let outer = e * e.transpose();
    let jac = -(outer * dphi + (Matrix3::identity() - outer) * (phi / r));
    (-phi * e, jac)
}

/// Eq. 18: collective thrust `T = m‖u‖` and thrust direction `n = u/‖u‖` for the commanded
/// acceleration `accel_mps2` (NED). `n` is the desired body z axis in the world; the thrust
/// pushes along `−n`. A zero `u` (commanded free fall) keeps `n = e3`.
pub fn thrust_and_direction(mass_kg: f64, gravity_mps2: f64, accel_mps2: &Vector3<f64>) -> (f64, Vector3<f64>) {
    let u = specific_thrust(gravity_mps2, accel_mps2);
    let norm = u.norm();
    if norm > 1e-9 {
        (mass_kg * norm, u / norm)
    } else {
        (0.0, Vector3::z())
    }
}

/// `u = g e3 − a`: the thrust per unit mass, along the body z axis, that gives acceleration `a`.
#[inline]
pub fn specific_thrust(gravity_mps2: f64, accel_mps2: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(-accel_mps2.x, -accel_mps2.y, gravity_mps2 - accel_mps2.z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn feedback_is_eq_18() {
        let g = PositionGains::paper();
        let z1 = Vector3::new(0.3, -1.0, 2.0);
        let ed = Vector3::new(-0.5, 0.2, 0.1);
        let out = feedback(&g, &z1, &ed);
        let expected = -(g.k1 + g.k2) * ed - (1.0 + g.k1 * g.k2) * z1;
        assert!((out.feedback_accel_mps2 - expected).norm() < 1e-12);
        let expected_jerk = -(g.k1 + g.k2) * expected - (1.0 + g.k1 * g.k2) * ed;
        assert!((out.feedback_jerk_mps3 - expected_jerk).norm() < 1e-9);
    }

    /// Integrate the error dynamics ë = f exactly enough (RK4, 0.1 ms) and compare with the
    /// analytic step response of s² + 20 s + 101: e(t) = e0 e^(−10t) (cos t + 10 sin t).
    #[test]
    fn position_loop_matches_its_analytic_step_response() {
        let g = PositionGains::paper();
        let f = |e: Vector3<f64>, ed: Vector3<f64>| feedback(&g, &e, &ed).feedback_accel_mps2;
        let e0 = Vector3::new(1.0, -2.0, 0.5);
        let (mut e, mut ed) = (e0, Vector3::zeros());
        let h = 1e-4;
        let mut t: f64 = 0.0;
        let mut worst: f64 = 0.0;
        for _ in 0..20_000 {
            let k1 = (ed, f(e, ed));
            let k2 = (ed + k1.1 * h / 2.0, f(e + k1.0 * h / 2.0, ed + k1.1 * h / 2.0));
            let k3 = (ed + k2.1 * h / 2.0, f(e + k2.0 * h / 2.0, ed + k2.1 * h / 2.0));
            let k4 = (ed + k3.1 * h, f(e + k3.0 * h, ed + k3.1 * h));
            e += (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0) * h / 6.0;
            ed += (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1) * h / 6.0;
            t += h;
            let analytic = e0 * (-10.0 * t).exp() * (t.cos() + 10.0 * t.sin());
            worst = worst.max((e - analytic).norm());
        }
        assert!(worst < 1e-9, "largest deviation from e^(-10t)(cos t + 10 sin t): {worst}");
        assert!(e.norm() < 1e-6);
    }

    #[test]
    fn shaping_is_linear_near_the_slot_and_bounded_braking_far_from_it() {
        let g = PositionGains { approach_accel_mps2: 8.0, ..PositionGains::paper() };
        let near = Vector3::new(0.01, 0.0, -0.02);
        let a = feedback(&g, &near, &Vector3::zeros()).feedback_accel_mps2;
        let b = feedback(&PositionGains::paper(), &near, &Vector3::zeros()).feedback_accel_mps2;
        assert!((a - b).norm() < 1e-12);
        // Far away: the virtual velocity is √(2 a_b r) and continuous at r*.
        let r_star = 8.0 / 100.0;
        let (v_in, _) = virtual_velocity(&g, &Vector3::new(r_star * (1.0 - 1e-9), 0.0, 0.0));
        let (v_out, _) = virtual_velocity(&g, &Vector3::new(r_star * (1.0 + 1e-9), 0.0, 0.0));
        assert!((v_in - v_out).norm() < 1e-6);
        let (v_far, jac) = virtual_velocity(&g, &Vector3::new(7.0, 0.0, 0.0));
        assert!((v_far.x + (2.0 * 8.0 * (7.0 - r_star / 2.0)).sqrt()).abs() < 1e-12);
        // The Jacobian matches a finite difference.
        let h = 1e-6;
        let z = Vector3::new(3.0, -2.0, 1.0);
        let (_, jz) = virtual_velocity(&g, &z);
        for k in 0..3 {
            let mut dz = Vector3::zeros();
            dz[k] = h;
            let fd = (virtual_velocity(&g, &(z + dz)).0 - virtual_velocity(&g, &(z - dz)).0) / (2.0 * h);
            assert!((fd - jz.column(k)).norm() < 1e-6, "column {k}: {fd:?} vs {:?}", jz.column(k));
        }
        assert!(jac.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn hover_needs_weight_along_down() {
        let (t, n) = thrust_and_direction(0.6, 9.81, &Vector3::zeros());
        assert!((t - 0.6 * 9.81).abs() < 1e-12);
        assert!((n - Vector3::z()).norm() < 1e-15);
        let (t, n) = thrust_and_direction(0.6, 9.81, &Vector3::new(0.0, 0.0, 9.81));
        assert_eq!((t, n), (0.0, Vector3::z()));
    }
}
