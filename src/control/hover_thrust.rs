//! The hover throttle of a vehicle whose autopilot does not know it, measured in flight.
//!
//! The commander sends a normalised collective thrust `u ∈ [0, 1]`; the control core speaks
//! newtons. The map between them is the hover throttle `h` (`u = T/(m g) · h`). ArduCopter
//! learns `h` in flight and publishes it (`MOT_THST_HOVER`); PX4's `MPC_THR_HOVER` is only a
//! tuning value of its own position controller (default 0.5), so on a PX4 vehicle whose true
//! hover throttle is 0.4 every thrust would be 25 % off.
//!
//! Vertically, with the attitude's body z axis `z_b` and a linear thrust model,
//! `v̇_z = g − g (u / h) z_b·e3`. Over a window `[t0, t1]` of telemetry that integrates to
//! `g Δt − Δv_z = (1/h) · g ∫ u (z_b·e3) dt`: one linear equation in `x = 1/h` per window, with
//! no differentiated velocity; the integral is taken over the thrusts the commander actually
//! sent, stamped in the vehicle's time. [`HoverThrustEstimator`] solves them by recursive least squares
//! with forgetting (PX4's own hover-thrust estimator is the same idea with a Kalman filter on
//! measured acceleration). It is pure: the commander feeds it telemetry and the thrust it sent,
//! and reads [`HoverThrustEstimator::hover_throttle`].

use std::collections::VecDeque;

/// Gravity, m/s² (the control core's value).
const G: f64 = 9.80665;

/// Windows shorter than this are accumulated further before they count, s.
pub const WINDOW_S: f64 = 0.2;

/// Each window's weight decays with this time constant: the estimate follows a change of the
/// true hover throttle (a battery sagging) within a few seconds, and rides out one bad window.
pub const MEMORY_S: f64 = 4.0;

/// The estimate is clamped to this range (a hover throttle outside it is a broken airframe).
pub const HOVER_RANGE: (f64, f64) = (0.05, 0.95);

/// Recursive least squares on `1/h`.
#[derive(Clone, Debug, PartialEq)]
pub struct HoverThrustEstimator {
    /// The prior, used until enough has been measured.
    prior: f64,
    /// Σ w·H·y and Σ w·H² of the windows so far.
    hy: f64,
    hh: f64,
    /// The thrusts sent, `(vehicle time, u)`, newest last: the throttle is piecewise constant
    /// between them. Bounded ([`SENT_KEPT`]).
    sent: VecDeque<(f64, f64)>,
    /// The window being accumulated: its start time, velocity and `z_b·e3`.
    window: Option<(f64, f64, f64)>,
    /// Windows used.
    windows: u32,
}

/// Thrusts remembered: more than a window's worth at any control rate up to 1 kHz.
pub const SENT_KEPT: usize = 512;

impl HoverThrustEstimator {
    /// An estimator starting from `prior` (the autopilot's parameter).
    pub fn new(prior: f64) -> Self {
        let prior = if prior.is_finite() { prior.clamp(HOVER_RANGE.0, HOVER_RANGE.1) } else { 0.5 };
        Self { prior, hy: 0.0, hh: 0.0, sent: VecDeque::new(), window: None, windows: 0 }
    }

    /// The commander sent normalised thrust `u`, to be flown from vehicle time `t_s`.
    pub fn sent(&mut self, t_s: f64, u: f64) {
        if !(t_s.is_finite() && u.is_finite()) || self.sent.back().is_some_and(|&(t, _)| t_s < t) {
            return;
        }
        if self.sent.len() == SENT_KEPT {
            self.sent.pop_front();
        }
        self.sent.push_back((t_s, u));
    }

    /// `∫ u dt` over `[t0, t1]` from the thrusts sent, or None when they do not cover it.
    fn thrust_integral(&self, t0: f64, t1: f64) -> Option<f64> {
        let first = self.sent.iter().rposition(|&(t, _)| t <= t0)?;
        let mut total = 0.0;
        for k in first..self.sent.len() {
            let (t, u) = self.sent[k];
            let end = self.sent.get(k + 1).map_or(t1, |&(next, _)| next.min(t1));
            let start = t.max(t0);
            if end > start {
                total += u * (end - start);
            }
        }
        Some(total)
    }

    /// One telemetry sample at vehicle time `t_s`: its vertical velocity (NED, m/s) and the
    /// z component of its body z axis in the world (`cos(tilt)`). `airborne` false (on the
    /// ground, landing, motors off) breaks the window: the ground carries the weight there.
    /// Non-finite or out-of-order samples are ignored.
    pub fn observe(&mut self, t_s: f64, velocity_z_mps: f64, body_z_down: f64, airborne: bool) {
        let finite = t_s.is_finite() && velocity_z_mps.is_finite() && body_z_down.is_finite();
        if !finite || !airborne || body_z_down < 0.5 {
            self.window = None;
            return;
        }
        let Some((t0, v0, c0)) = self.window else {
            self.window = Some((t_s, velocity_z_mps, body_z_down));
            return;
        };
        let span = t_s - t0;
        if !(0.0..=1.0).contains(&span) {
            // A gap or a clock jump: start again from here.
            self.window = Some((t_s, velocity_z_mps, body_z_down));
            return;
        }
        if span < WINDOW_S {
            return;
        }
        self.window = Some((t_s, velocity_z_mps, body_z_down));
        let Some(integral) = self.thrust_integral(t0, t_s) else { return };
        if integral <= 0.02 * span {
            return;
        }
        let h = G * integral * 0.5 * (c0 + body_z_down);
        let y = G * span - (velocity_z_mps - v0);
        let decay = (-span / MEMORY_S).exp();
        self.hy = self.hy * decay + h * y;
        self.hh = self.hh * decay + h * h;
        self.windows = self.windows.saturating_add(1);
    }

    /// Windows measured so far.
    pub fn windows(&self) -> u32 {
        self.windows
    }

    /// The hover throttle: the measured one once a second of flight has been seen, the prior
    /// before; always finite and in [`HOVER_RANGE`].
    pub fn hover_throttle(&self) -> f64 {
        if self.windows < (1.0 / WINDOW_S) as u32 || self.hy <= 0.0 || self.hh <= 0.0 {
            return self.prior;
        }
        let inv_h = self.hy / self.hh;
        let h = 1.0 / inv_h;
        if h.is_finite() {
            h.clamp(HOVER_RANGE.0, HOVER_RANGE.1)
        } else {
            self.prior
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A point mass whose thrust is `u/h_true · m g` along a body axis tilted by `tilt`, its
    /// throttle changed at 50 Hz by a position-loop-like wander, its telemetry at 30 Hz.
    fn fly(h_true: f64, prior: f64, seconds: f64, tilt: f64) -> HoverThrustEstimator {
        let mut est = HoverThrustEstimator::new(prior);
        let dt = 1e-3;
        let (mut v, mut u) = (0.0, prior);
        for k in 0..(seconds / dt) as usize {
            let t = k as f64 * dt;
            if k % 20 == 0 {
                u = est.hover_throttle() / tilt.cos() * (1.0 + 0.2 * (3.0 * t).sin()) - 0.05 * v;
                est.sent(t, u);
            }
            if k % 33 == 0 {
                est.observe(t, v, tilt.cos(), true);
            }
            v += (G - G * u / h_true * tilt.cos()) * dt;
        }
        est
    }

    #[test]
    fn learns_the_true_hover_throttle_from_a_wrong_prior() {
        for (h_true, tilt) in [(0.4, 0.0), (0.4, 0.6), (0.25, 0.3)] {
            let est = fly(h_true, 0.5, 5.0, tilt);
            let h = est.hover_throttle();
            assert!((h - h_true).abs() < 0.005, "true {h_true}, tilt {tilt}: {h}");
        }
    }

    #[test]
    fn keeps_the_prior_until_it_has_seen_enough_and_ignores_the_ground() {
        let mut est = HoverThrustEstimator::new(0.5);
        for k in 0..1000 {
            // On the ground: no acceleration, whatever the throttle; never counted.
            est.sent(k as f64 * 0.02, 0.3);
            est.observe(k as f64 * 0.02, 0.0, 1.0, false);
        }
        assert_eq!(est.windows(), 0);
        assert_eq!(est.hover_throttle(), 0.5);
        est.observe(f64::NAN, 0.0, 1.0, true);
        est.observe(1.0, f64::INFINITY, 1.0, true);
        est.sent(f64::NAN, 0.3);
        assert_eq!(est.hover_throttle(), 0.5);
        assert_eq!(HoverThrustEstimator::new(f64::NAN).hover_throttle(), 0.5);
        assert_eq!(HoverThrustEstimator::new(3.0).hover_throttle(), HOVER_RANGE.1);
    }
}
