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
    feedback_weighted(gains, z1, e_dot, 1.0)
}

/// [`feedback`] for a vehicle whose own position enters its centre estimate with weight
/// `1 − own_weight` (a follower averaging itself with `m − 1` neighbours: `own_weight = 1 − 1/m`),
/// so that its own motion moves its error `z1` by only `own_weight` of it: the approach shaping
/// is then laid on the distance it has to fly, `z1 / own_weight`, with the virtual velocity
/// `α1 = −w φ(‖z1‖/w) ẑ1`. On a chain (w = ½) the solved loop's command `2 f(e/2)` is then
/// exactly the single vehicle's law `f(e)` on the relative error `e`, its braking the mission's
/// `approach_accel_mps2`; with `z1 = e/2` and no weight it braked at twice that, and each link
/// of the chain closed at twice the speed it could stop from (docs/saturation.md §7). In the
/// linear region (`‖z1‖ ≤ w r*`) the law is the paper's whatever `w`; `w = 1` is [`feedback`].
#[inline(always)]
pub fn feedback_weighted(
    gains: &PositionGains,
    z1: &Vector3<f64>,
    e_dot: &Vector3<f64>,
    own_weight: f64,
) -> PositionLawOutput {
    let (k1, k2) = (gains.k1, gains.k2);
    let w = if own_weight > 0.0 && own_weight <= 1.0 { own_weight } else { 1.0 };
    if z1.norm_squared() <= (w * gains.approach_accel_mps2 / (k1 * k1)).powi(2) {
        // The paper's linear law (eq. 18), and its derivative along ë = f.
        let f = -(k1 + k2) * e_dot - (1.0 + k1 * k2) * z1;
        let f_dot = -(k1 + k2) * f - (1.0 + k1 * k2) * e_dot;
        return PositionLawOutput { feedback_accel_mps2: f, feedback_jerk_mps3: f_dot };
    }
    let (alpha1, j_alpha) = if w == 1.0 {
        virtual_velocity(gains, z1)
    } else {
        // α1_w(z1) = w α1(z1/w), whose Jacobian is α1's at z1/w.
        let (a, j) = virtual_velocity(gains, &(z1 / w));
        (a * w, j)
    };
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

/// The delay margin of the nominal position loop, s: the largest pure delay `τ` in the loop
/// `ë = f(e, ė) e^(−sτ)` (the linear law, `s² + (k1+k2) s + (1+k1k2)`) that leaves it stable.
/// Its open loop `L(jω) = ((1+k1k2) + (k1+k2) jω)/(−ω²)` crosses `|L| = 1` at
/// `ω_c² = d²/2 + √(d⁴/4 + k²)` (`d = k1+k2`, `k = 1+k1k2`) with the phase margin
/// `atan(d ω_c / k)`; the margin is that phase over `ω_c`. The paper's gains: 64.6 ms.
pub fn delay_margin_s(gains: &PositionGains) -> f64 {
    let d = gains.k1 + gains.k2;
    let k = 1.0 + gains.k1 * gains.k2;
    let w = (0.5 * d * d + (0.25 * d.powi(4) + k * k).sqrt()).sqrt();
    (d * w / k).atan() / w
}

/// The largest angle the feedback may turn the thrust away from the reference's, rad, on a
/// vehicle that turns at no more than `angular_accel_max_radps2` (its torque over its inertia):
/// `θ_f = α τ_d²`, with `τ_d` the position loop's [`delay_margin_s`], i.e. the angle such that
/// the time to turn through it from rest, `√(θ_f/α)`, is the delay the loop tolerates. A larger
/// swing makes the attitude, torque-limited, a delay the loop cannot take: a vehicle at its slot
/// nudged at 0.5 m/s fell into a ±54° limit cycle at 2 Hz with the paper's gains (docs/saturation.md
/// §7). Infinite for an unlimited turn (the paper's ideal vehicle).
pub fn feedback_tilt_max_rad(gains: &PositionGains, angular_accel_max_radps2: f64) -> f64 {
    let tau = delay_margin_s(gains);
    let theta = angular_accel_max_radps2 * tau * tau;
    if theta.is_finite() && theta > 0.0 {
        theta
    } else {
        f64::INFINITY
    }
}

/// The feedback `f` on top of the reference acceleration `r` with its horizontal part
/// shortened (its direction kept, its vertical part whole: altitude first, as
/// [`super::saturation::ThrustLimits`] does) so that the specific thrust `g e3 − (r + f)` is at
/// most `atan(tan_max)` from the reference's `g e3 − r`, and whether it was shortened. An
/// infinite `tan_max`, a reference in free fall, or a feedback within the cone leave `f` exactly
/// as it is; a vertical part that alone leaves the cone keeps no horizontal part.
#[inline(always)]
pub fn feedback_in_cone(
    gravity_mps2: f64,
    reference_accel_mps2: &Vector3<f64>,
    feedback_mps2: &Vector3<f64>,
    tan_max: f64,
) -> (Vector3<f64>, bool) {
    if tan_max == f64::INFINITY {
        return (*feedback_mps2, false);
    }
    let p = specific_thrust(gravity_mps2, reference_accel_mps2);
    let pp = p.norm_squared();
    let cos2 = 1.0 / (1.0 + tan_max * tan_max);
    // inside(u) ⇔ angle(u, p) ≤ θ ⇔ p·u ≥ 0 and (p·u)² ≥ cos²θ |p|² |u|².
    let inside = |u: &Vector3<f64>| {
        let pu = p.dot(u);
        pu >= 0.0 && pu * pu >= cos2 * pp * u.norm_squared()
    };
    let u = p - feedback_mps2;
    if !(pp > 1e-12 && u.iter().all(|v| v.is_finite())) || inside(&u) {
        return (*feedback_mps2, false);
    }
    // u(s) = q + s h: the vertical part kept (q), the horizontal one (h) scaled. Along a line
    // the angle to p has one minimum, so {s : inside} is an interval; at s = 1 it is outside.
    let q = Vector3::new(p.x, p.y, p.z - feedback_mps2.z);
    let h = Vector3::new(-feedback_mps2.x, -feedback_mps2.y, 0.0);
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    if inside(&q) {
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            if inside(&(q + h * mid)) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
    }
    (Vector3::new(feedback_mps2.x * lo, feedback_mps2.y * lo, feedback_mps2.z), true)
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
    fn the_delay_margin_is_where_the_delayed_loop_stops_converging() {
        // The paper's gains: 64.6 ms (closed form).
        let tau = delay_margin_s(&PositionGains::paper());
        assert!((tau - 0.0646).abs() < 5e-4, "{tau}");
        // Simulated: ë(t) = f(e(t − τ), ė(t − τ)) decays just inside the margin and grows just
        // outside it (Euler, 0.1 ms, 20 s).
        let peak_after = |delay: f64| {
            let h = 1e-4;
            let lag = (delay / h).round() as usize;
            let (mut e, mut ed) = (vec![0.01f64; lag + 1], vec![0.0f64; lag + 1]);
            let mut worst: f64 = 0.0;
            for step in 0..200_000 {
                let k = e.len() - 1 - lag;
                let f = -20.0 * ed[k] - 101.0 * e[k];
                let (en, edn) = (e[e.len() - 1] + h * ed[ed.len() - 1], ed[ed.len() - 1] + h * f);
                e.push(en);
                ed.push(edn);
                if step > 150_000 {
                    worst = worst.max(en.abs());
                }
            }
            worst
        };
        assert!(peak_after(0.9 * tau) < 0.01, "decays inside the margin");
        assert!(peak_after(1.1 * tau) > 0.01, "grows outside it");
        // Lower gains tolerate more delay; the bound on the feedback's turn grows with α.
        let slower = PositionGains { k1: 8.0, k2: 8.0, ..PositionGains::paper() };
        assert!(delay_margin_s(&slower) > tau);
        let theta = feedback_tilt_max_rad(&PositionGains::paper(), 150.0);
        assert!((theta.to_degrees() - 35.9).abs() < 0.2, "{}", theta.to_degrees());
        assert_eq!(feedback_tilt_max_rad(&PositionGains::paper(), f64::INFINITY), f64::INFINITY);
    }

    #[test]
    fn the_feedback_cone_bounds_the_turn_from_the_reference_and_keeps_the_rest() {
        let g = 9.81;
        let tan = 30f64.to_radians().tan();
        let angle = |r: &Vector3<f64>, f: &Vector3<f64>| {
            let (p, u) = (specific_thrust(g, r), specific_thrust(g, &(r + f)));
            (p.cross(&u).norm()).atan2(p.dot(&u))
        };
        // Within the cone, or unbounded: exactly the same feedback.
        let small = Vector3::new(1.0, -0.5, 0.2);
        assert_eq!(feedback_in_cone(g, &Vector3::zeros(), &small, tan), (small, false));
        let big = Vector3::new(-14.0, 3.0, -2.0);
        assert_eq!(feedback_in_cone(g, &Vector3::zeros(), &big, f64::INFINITY), (big, false));
        // Outside it: the horizontal part shortened along itself onto the cone's surface, the
        // vertical part kept, around a hover and around a reference on a 45° circle alike.
        for r in [Vector3::zeros(), Vector3::new(0.0, 9.81, 0.0), Vector3::new(2.0, 0.0, -3.0)] {
            let (f, cut) = feedback_in_cone(g, &r, &big, tan);
            assert!(cut);
            assert!((angle(&r, &f) - 30f64.to_radians()).abs() < 1e-9, "{r:?}: {}", angle(&r, &f).to_degrees());
            assert_eq!(f.z, big.z, "altitude first");
            assert!(f.xy().normalize().dot(&big.xy().normalize()) > 1.0 - 1e-12 && f.xy().norm() < big.xy().norm());
        }
        // A climb that alone leaves the cone keeps no horizontal part (and all of its climb).
        let (f, cut) = feedback_in_cone(g, &Vector3::new(9.81, 0.0, 0.0), &Vector3::new(3.0, 1.0, -40.0), tan);
        assert!(cut && f == Vector3::new(0.0, 0.0, -40.0), "{f:?}");
    }

    #[test]
    fn a_weighted_follower_flies_the_single_vehicle_law_on_its_relative_error() {
        // A chain follower's z1 is half its relative error e; the solved loop commands 2 f(z1).
        let g = PositionGains { approach_accel_mps2: 3.0, ..PositionGains::paper() };
        for (e, ed) in [
            (Vector3::new(4.0, -1.0, 0.5), Vector3::new(0.3, 2.0, -0.1)),
            (Vector3::new(0.01, 0.0, 0.0), Vector3::new(0.0, 0.1, 0.0)),
        ] {
            let single = feedback(&g, &e, &ed);
            let chain = feedback_weighted(&g, &(e / 2.0), &(ed / 2.0), 0.5);
            assert!((chain.feedback_accel_mps2 * 2.0 - single.feedback_accel_mps2).norm() < 1e-9);
            assert!((chain.feedback_jerk_mps3 * 2.0 - single.feedback_jerk_mps3).norm() < 1e-7);
        }
        // Unweighted, the far follower brakes twice as hard as the mission says (the old law).
        let e = Vector3::new(4.0, 0.0, 0.0);
        let old = feedback(&g, &(e / 2.0), &Vector3::zeros()).feedback_accel_mps2 * 2.0;
        assert!(old.norm() > 1.3 * feedback(&g, &e, &Vector3::zeros()).feedback_accel_mps2.norm());
        // Within the linear region, and at w = 1, nothing changes.
        let (z, zd) = (Vector3::new(0.01, -0.005, 0.0), Vector3::new(0.1, 0.0, 0.0));
        assert_eq!(feedback_weighted(&g, &z, &zd, 0.5), feedback(&g, &z, &zd));
        assert_eq!(feedback_weighted(&g, &(e / 2.0), &zd, 1.0), feedback(&g, &(e / 2.0), &zd));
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
