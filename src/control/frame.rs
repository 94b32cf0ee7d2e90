//! The formation frame: slots that turn with the leader's direction of travel, with the
//! derivatives the position law needs.
//!
//! A slot `b` is written in the formation frame (x forward, y right, z down). In a frame that
//! turns about the vertical by a heading `θ(t)` (0 = north, positive towards east, as a yaw in
//! NED) the offset flown is `δ = R(θ) b`, and because `θ` moves, so does `δ`:
//! ```text
//! δ̇ = θ̇ J δ,   δ̈ = θ̈ J δ − θ̇² δ_xy,   δ⃛ ≈ −3 θ̇ θ̈ δ_xy − θ̇³ J δ      (J: +90° about z)
//! ```
//! For [`FormationFrame::Velocity`] the heading is that of the leader reference's horizontal
//! velocity `v`, whose rates follow analytically from the reference's acceleration `a` and jerk
//! `j`: `θ̇ = (v_x a_y − v_y a_x)/|v|²`, `θ̈` its derivative. `θ⃛` would need the reference's snap,
//! which trajectories do not give: it is taken as zero in `δ⃛` (exact on a circle flown at a
//! constant rate; elsewhere only the body-rate feed-forward is slightly off). Below a minimum
//! speed the direction is meaningless, so the last one is held (and the rates are zero); between
//! that speed and twice it the heading blends smoothly from the held direction to the velocity's
//! ([`velocity_heading`]).
//!
//! Pure functions of the reference and the held heading: the tick calls them without
//! allocating. A constant rotation (the `"heading"` frame, offsets turned by the fixed ψ_d) needs
//! none of this: the mission turns its offsets once, and the frame is [`FormationFrame::Fixed`].

use nalgebra::Vector3;

use super::tick::Offset;
use crate::trajectory::TrajectorySample;

/// How the slots are turned each tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum FormationFrame {
    /// The offsets are NED offsets, constant.
    #[default]
    Fixed,
    /// The offsets turn with the leader reference's horizontal velocity.
    Velocity {
        /// Below this horizontal speed the last direction is held, m/s.
        min_speed_mps: f64,
        /// The heading held until the reference first moves fast enough, rad.
        initial_heading_rad: f64,
    },
}

/// A heading and its first two rates.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Heading {
    /// θ, rad (0 = north, positive towards east).
    pub angle_rad: f64,
    /// θ̇, rad/s.
    pub rate_radps: f64,
    /// θ̈, rad/s².
    pub accel_radps2: f64,
}

/// The frame's heading for the reference `sample`, given the direction `held_rad` it holds.
///
/// Below `min_speed_mps` the held direction; from twice that speed on, the direction of the
/// horizontal velocity; in between a smooth blend `θ = θ_h + w(s)·wrap(θ_v − θ_h)` with
/// `w` the smoothstep of the speed `s`, so that the heading *and its rate* are continuous when
/// the leader starts or stops (a step in `θ̇` would be a step in every slot's velocity). All
/// rates are analytic in the reference's velocity, acceleration and jerk. The second value is
/// the direction to hold from now on: the velocity's when it is followed fully, else `held_rad`.
pub fn velocity_heading(sample: &TrajectorySample, min_speed_mps: f64, held_rad: f64) -> (Heading, f64) {
    let (v, a, j) = (&sample.velocity_mps, &sample.accel_mps2, &sample.jerk_mps3);
    let s2 = v.x * v.x + v.y * v.y;
    let held = (Heading { angle_rad: held_rad, ..Heading::default() }, held_rad);
    let speed = s2.sqrt();
    if !(speed.is_finite() && speed > min_speed_mps && speed > 0.0) {
        return held;
    }
    // The velocity's own direction and rates.
    let cross = v.x * a.y - v.y * a.x;
    let cross_dot = v.x * j.y - v.y * j.x;
    let s2_dot = 2.0 * (v.x * a.x + v.y * a.y);
    let rate = cross / s2;
    let own = Heading { angle_rad: v.y.atan2(v.x), rate_radps: rate, accel_radps2: (cross_dot - rate * s2_dot) / s2 };
    if !(own.rate_radps.is_finite() && own.accel_radps2.is_finite()) {
        return held;
    }
    let x = if min_speed_mps > 0.0 { (speed - min_speed_mps) / min_speed_mps } else { 1.0 };
    if x >= 1.0 || !held_rad.is_finite() {
        return (own, own.angle_rad);
    }
    // The blend: w(s) = 3x² − 2x³ with x = (s − s_min)/s_min, and its time derivatives.
    let speed_dot = 0.5 * s2_dot / speed;
    let speed_ddot = (a.x * a.x + a.y * a.y + v.x * j.x + v.y * j.y - speed_dot * speed_dot) / speed;
    let (w, dw_ds, d2w_ds2) = (
        x * x * (3.0 - 2.0 * x),
        6.0 * x * (1.0 - x) / min_speed_mps,
        (6.0 - 12.0 * x) / (min_speed_mps * min_speed_mps),
    );
    let w_dot = dw_ds * speed_dot;
    let w_ddot = d2w_ds2 * speed_dot * speed_dot + dw_ds * speed_ddot;
    let gap =
        (own.angle_rad - held_rad + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    let out = Heading {
        angle_rad: held_rad + w * gap,
        rate_radps: w_dot * gap + w * own.rate_radps,
        accel_radps2: w_ddot * gap + 2.0 * w_dot * own.rate_radps + w * own.accel_radps2,
    };
    (out, held_rad)
}

/// The offset flown for formation-frame slot `slot_m` in a frame turned by `h`.
pub fn rotate(slot_m: &Vector3<f64>, h: &Heading) -> Offset {
    let (sin, cos) = h.angle_rad.sin_cos();
    let p = Vector3::new(cos * slot_m.x - sin * slot_m.y, sin * slot_m.x + cos * slot_m.y, slot_m.z);
    let jp = Vector3::new(-p.y, p.x, 0.0);
    let p_xy = Vector3::new(p.x, p.y, 0.0);
    let (w, dw) = (h.rate_radps, h.accel_radps2);
    Offset {
        position_m: p,
        velocity_mps: w * jp,
        accel_mps2: dw * jp - w * w * p_xy,
        jerk_mps3: -3.0 * w * dw * p_xy - w * w * w * jp,
    }
}

/// A slot turned by a constant heading `angle_rad` (the `"heading"` frame), m.
pub fn rotate_fixed(slot_m: &Vector3<f64>, angle_rad: f64) -> Vector3<f64> {
    rotate(slot_m, &Heading { angle_rad, ..Heading::default() }).position_m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::Trajectory;

    fn circle() -> Trajectory {
        Trajectory::Circle {
            center_m: Vector3::new(1.0, -2.0, -5.0),
            radius_m: 3.0,
            angular_rate_radps: 0.4,
            phase_rad: 0.3,
            start_s: 1.0,
            ramp_s: 4.0,
        }
    }

    fn speed(tr: &Trajectory, t: f64) -> f64 {
        let v = tr.sample(t).velocity_mps;
        v.x.hypot(v.y)
    }

    /// The first time the circle's speed reaches `s`.
    fn when(tr: &Trajectory, s: f64) -> f64 {
        (0..100_000).map(|k| k as f64 * 1e-4).find(|&t| speed(tr, t) >= s).unwrap_or(f64::NAN)
    }

    /// Along a spinning-up circle — through the hold, the blend and the full follow — the
    /// offset's rates are the time derivatives of its position (central differences), and the
    /// jerk is exact once the rate is constant.
    #[test]
    fn the_rotating_offsets_rates_are_their_derivatives() {
        let slot = Vector3::new(-2.0, 1.5, 0.25);
        let tr = circle();
        let held = -2.0;
        let at = |t: f64| rotate(&slot, &velocity_heading(&tr.sample(t), 0.1, held).0);
        let h = 1e-5;
        let blend = [when(&tr, 0.12), when(&tr, 0.15), when(&tr, 0.19)];
        assert!(blend.iter().all(|t| t.is_finite() && *t > 1.0));
        for t in [0.5, blend[0], blend[1], blend[2], 2.0, 3.0, 4.5, 6.0, 9.0] {
            let (m, o, p) = (at(t - h), at(t), at(t + h));
            let vel = (p.position_m - m.position_m) / (2.0 * h);
            let acc = (p.velocity_mps - m.velocity_mps) / (2.0 * h);
            assert!((vel - o.velocity_mps).norm() < 1e-6, "t {t}: {vel} vs {}", o.velocity_mps);
            assert!((acc - o.accel_mps2).norm() < 1e-4, "t {t}: {acc} vs {}", o.accel_mps2);
            if t > 5.0 {
                let jerk = (p.accel_mps2 - m.accel_mps2) / (2.0 * h);
                assert!((jerk - o.jerk_mps3).norm() < 1e-4, "t {t}: {jerk} vs {}", o.jerk_mps3);
            }
            assert!((o.position_m.norm() - slot.norm()).abs() < 1e-12, "a rotation keeps lengths");
            assert_eq!(o.position_m.z, slot.z);
        }
    }

    /// The heading and its rate are continuous where the hold ends and where the blend ends.
    #[test]
    fn the_heading_and_its_rate_do_not_jump_at_the_speed_thresholds() {
        let tr = circle();
        let held = 0.7;
        for s in [0.1, 0.2] {
            let t = when(&tr, s);
            let (before, _) = velocity_heading(&tr.sample(t - 1e-6), 0.1, held);
            let (after, _) = velocity_heading(&tr.sample(t + 1e-6), 0.1, held);
            assert!((before.angle_rad - after.angle_rad).abs() < 1e-3, "at {s} m/s: {before:?} vs {after:?}");
            assert!((before.rate_radps - after.rate_radps).abs() < 1e-3, "at {s} m/s: {before:?} vs {after:?}");
        }
        // Fully following: the velocity's direction becomes the one to hold.
        let fast = tr.sample(8.0);
        let (h, hold) = velocity_heading(&fast, 0.1, held);
        assert_eq!(hold, h.angle_rad);
        let (_, hold) = velocity_heading(&tr.sample(when(&tr, 0.15)), 0.1, held);
        assert_eq!(hold, held, "in the blend the held direction stays");
    }

    /// At full rate on the circle the heading is the tangent's and turns at ω.
    #[test]
    fn on_the_circle_the_heading_is_the_tangent() {
        let tr = circle();
        let (h, _) = velocity_heading(&tr.sample(8.0), 0.1, 0.0);
        let v = tr.sample(8.0).velocity_mps;
        assert!((h.angle_rad - v.y.atan2(v.x)).abs() < 1e-12);
        assert!((h.rate_radps - 0.4).abs() < 1e-12, "{h:?}");
        assert!(h.accel_radps2.abs() < 1e-12, "{h:?}");
    }

    /// Slow or at rest, the held heading and no rates; a quarter turn maps forward to east.
    #[test]
    fn a_slow_reference_holds_the_last_heading() {
        let at_rest = circle().sample(0.5);
        assert_eq!(velocity_heading(&at_rest, 0.1, 1.25), (Heading { angle_rad: 1.25, ..Heading::default() }, 1.25));
        let mut nan = at_rest;
        nan.velocity_mps.x = f64::NAN;
        assert_eq!(velocity_heading(&nan, 0.0, -0.5).0.angle_rad, -0.5);
        let east = rotate_fixed(&Vector3::new(1.0, 0.0, 0.0), std::f64::consts::FRAC_PI_2);
        assert!((east - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-15);
        let right_of_east = rotate_fixed(&Vector3::new(0.0, 1.0, 0.0), std::f64::consts::FRAC_PI_2);
        assert!((right_of_east - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-15, "right of east is south");
    }
}
