//! The figure-eight: a horizontal lemniscate of Gerono, `x = cx + (L/2) sin φ`,
//! `y = cy + (W/4) sin 2φ`, with `φ = 2π t / period` after the shared spin-up (ramp.rs).
//!
//! Gerono's lemniscate rather than Bernoulli's: each coordinate is one sine of φ, so position,
//! velocity, acceleration and jerk are exact and cheap (chain rule on `A sin(kφ)`), and the two
//! lobes are as wide as asked (`L` along north, `W` along east, both full extents). The path
//! crosses itself at the centre, where it starts (φ = 0), heading north-east.

use nalgebra::Vector3;

use super::ramp::spin_up;
use super::TrajectorySample;

/// `A sin(kφ)` and its first three time derivatives, given `[φ, φ̇, φ̈, φ⃛]`.
fn sine(a: f64, k: f64, phi: [f64; 4]) -> [f64; 4] {
    let [p, d1, d2, d3] = phi;
    let (s, c) = (k * p).sin_cos();
    let (g1, g2, g3) = (k * c, -k * k * s, -k * k * k * c);
    [a * s, a * g1 * d1, a * (g2 * d1 * d1 + g1 * d2), a * (g3 * d1 * d1 * d1 + 3.0 * g2 * d1 * d2 + g1 * d3)]
}

/// The sample at `t_s` of the figure-eight of centre `c`, extents `size_m = [north, east]`.
pub fn sample(
    c: Vector3<f64>,
    size_m: [f64; 2],
    period_s: f64,
    start_s: f64,
    ramp_s: f64,
    t_s: f64,
) -> TrajectorySample {
    let phi = spin_up(t_s, std::f64::consts::TAU / period_s, start_s, ramp_s);
    let x = sine(0.5 * size_m[0], 1.0, phi);
    let y = sine(0.25 * size_m[1], 2.0, phi);
    TrajectorySample {
        position_m: c + Vector3::new(x[0], y[0], 0.0),
        velocity_mps: Vector3::new(x[1], y[1], 0.0),
        accel_mps2: Vector3::new(x[2], y[2], 0.0),
        jerk_mps3: Vector3::new(x[3], y[3], 0.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_figure_eight_has_its_size_and_consistent_derivatives() {
        let c = Vector3::new(1.0, 2.0, -5.0);
        let (size, period, start, ramp) = ([6.0, 3.0], 6.0, 1.0, 2.0);
        let at = |t: f64| sample(c, size, period, start, ramp, t);
        assert_eq!(at(0.5).position_m, c);
        assert_eq!(at(0.5).velocity_mps, Vector3::zeros());
        let h = 1e-6;
        let mut extent = [0.0f64; 2];
        let mut max_jerk: f64 = 0.0;
        for i in 0..=2000 {
            let t = 0.5 + 12.0 * i as f64 / 2000.0;
            let (a, b, m) = (at(t - h), at(t + h), at(t));
            assert!(((b.position_m - a.position_m) / (2.0 * h) - m.velocity_mps).norm() < 1e-6, "v at {t}");
            assert!(((b.velocity_mps - a.velocity_mps) / (2.0 * h) - m.accel_mps2).norm() < 1e-5, "a at {t}");
            assert!(((b.accel_mps2 - a.accel_mps2) / (2.0 * h) - m.jerk_mps3).norm() < 1e-4, "j at {t}");
            extent[0] = extent[0].max((m.position_m.x - c.x).abs());
            extent[1] = extent[1].max((m.position_m.y - c.y).abs());
            max_jerk = max_jerk.max(m.jerk_mps3.norm());
        }
        assert!((extent[0] - 3.0).abs() < 1e-3 && (extent[1] - 0.75).abs() < 1e-3, "{extent:?}");
        // After the ramp: periodic.
        let t = start + ramp + 0.7;
        assert!((at(t).position_m - at(t + period).position_m).norm() < 1e-9);
        let w = std::f64::consts::TAU / period;
        assert!(max_jerk.is_finite() && max_jerk <= 3.0 * w.powi(3) + 0.75 * 8.0 * w.powi(3) + 5.0, "{max_jerk}");
    }
}
