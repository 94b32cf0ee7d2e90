//! Leader trajectories: where the formation's leader should be at time t, with the
//! derivatives the position law feeds forward.
//!
//! The paper assumes the reference and its first three derivatives are bounded; every
//! trajectory here returns them analytically. A trajectory is a pure function of time.

use nalgebra::Vector3;

/// Position and its first three derivatives at one instant (NED, SI).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrajectorySample {
    /// m.
    pub position_m: Vector3<f64>,
    /// m/s.
    pub velocity_mps: Vector3<f64>,
    /// m/s².
    pub accel_mps2: Vector3<f64>,
    /// m/s³.
    pub jerk_mps3: Vector3<f64>,
}

/// A leader trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Trajectory {
    /// Hold one point.
    Fixed {
        /// m, NED.
        position_m: Vector3<f64>,
    },
    /// A horizontal circle: `x = cx + r cos(ωt + φ)`, `y = cy + r sin(ωt + φ)`, `z = cz`.
    /// The paper's leader is `r = 1 m`, `ω = π rad/s`, centre `(0, 0, 5)`.
    Circle {
        /// Centre, m, NED.
        center_m: Vector3<f64>,
        /// Radius, m.
        radius_m: f64,
        /// Angular rate, rad/s (positive: clockwise seen from above in NED, north → east).
        angular_rate_radps: f64,
        /// Phase at t = 0, rad.
        phase_rad: f64,
        /// The leader holds the circle's first point until this time, s (0 = circles at once).
        start_s: f64,
        /// Then spins up to full rate over this long with a C² (quintic) ramp, s (0 = at once).
        ramp_s: f64,
    },
}

impl Trajectory {
    /// The sample at `t_s`.
    pub fn sample(&self, t_s: f64) -> TrajectorySample {
        match *self {
            Trajectory::Fixed { position_m } => TrajectorySample { position_m, ..TrajectorySample::default() },
            Trajectory::Circle { center_m, radius_m: r, angular_rate_radps: w, phase_rad, start_s, ramp_s } => {
                // Angle φ(t) and its derivatives: held, spun up with s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, then ω.
                let t = t_s - start_s;
                let (phi, d1, d2, d3) = if start_s == 0.0 && ramp_s == 0.0 {
                    (w * t, w, 0.0, 0.0) // the paper's circle, at any time
                } else if t <= 0.0 {
                    (0.0, 0.0, 0.0, 0.0)
                } else if t < ramp_s {
                    let u = t / ramp_s;
                    let integral = ramp_s * (2.5 * u.powi(4) - 3.0 * u.powi(5) + u.powi(6));
                    let s = 10.0 * u.powi(3) - 15.0 * u.powi(4) + 6.0 * u.powi(5);
                    let ds = (30.0 * u * u - 60.0 * u.powi(3) + 30.0 * u.powi(4)) / ramp_s;
                    let dds = (60.0 * u - 180.0 * u * u + 120.0 * u.powi(3)) / (ramp_s * ramp_s);
                    (w * integral, w * s, w * ds, w * dds)
                } else {
                    (w * (0.5 * ramp_s + (t - ramp_s)), w, 0.0, 0.0)
                };
                let (sn, cs) = (phi + phase_rad).sin_cos();
                let e1 = Vector3::new(cs, sn, 0.0); // radial
                let e2 = Vector3::new(-sn, cs, 0.0); // tangential
                TrajectorySample {
                    position_m: center_m + e1 * r,
                    velocity_mps: e2 * (r * d1),
                    accel_mps2: e2 * (r * d2) - e1 * (r * d1 * d1),
                    jerk_mps3: e2 * (r * (d3 - d1 * d1 * d1)) - e1 * (3.0 * r * d1 * d2),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circle_derivatives_are_consistent() {
        let t = Trajectory::Circle {
            center_m: Vector3::new(0.0, 0.0, 5.0),
            radius_m: 1.0,
            angular_rate_radps: std::f64::consts::PI,
            phase_rad: 0.0,
            start_s: 0.0,
            ramp_s: 0.0,
        };
        let s0 = t.sample(0.0);
        assert!((s0.position_m - Vector3::new(1.0, 0.0, 5.0)).norm() < 1e-15);
        let h = 1e-6;
        for time in [0.0, 0.37, 2.0] {
            let (a, b, m) = (t.sample(time - h), t.sample(time + h), t.sample(time));
            assert!(((b.position_m - a.position_m) / (2.0 * h) - m.velocity_mps).norm() < 1e-6);
            assert!(((b.velocity_mps - a.velocity_mps) / (2.0 * h) - m.accel_mps2).norm() < 1e-6);
            assert!(((b.accel_mps2 - a.accel_mps2) / (2.0 * h) - m.jerk_mps3).norm() < 1e-5);
        }
        // A held, smoothly spun-up circle is consistent too, through the ramp and after it.
        let spun = Trajectory::Circle {
            center_m: Vector3::new(0.0, 0.0, -5.0),
            radius_m: 1.0,
            angular_rate_radps: std::f64::consts::PI,
            phase_rad: 0.0,
            start_s: 2.0,
            ramp_s: 3.0,
        };
        assert_eq!(spun.sample(1.0).velocity_mps, Vector3::zeros());
        assert!((spun.sample(1.0).position_m - Vector3::new(1.0, 0.0, -5.0)).norm() < 1e-15);
        for time in [2.5, 3.5, 4.9, 6.0] {
            let (a, b, m) = (spun.sample(time - h), spun.sample(time + h), spun.sample(time));
            assert!(((b.position_m - a.position_m) / (2.0 * h) - m.velocity_mps).norm() < 1e-6, "v at {time}");
            assert!(((b.velocity_mps - a.velocity_mps) / (2.0 * h) - m.accel_mps2).norm() < 1e-5, "a at {time}");
            assert!(((b.accel_mps2 - a.accel_mps2) / (2.0 * h) - m.jerk_mps3).norm() < 1e-4, "j at {time}");
        }
        assert!((spun.sample(6.0).velocity_mps.norm() - std::f64::consts::PI).abs() < 1e-12);
        // About 1 g of centripetal acceleration, as the paper's note says.
        assert!((s0.accel_mps2.norm() - std::f64::consts::PI.powi(2)).abs() < 1e-12);
    }
}
