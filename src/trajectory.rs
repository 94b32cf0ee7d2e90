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
    },
}

impl Trajectory {
    /// The sample at `t_s`.
    pub fn sample(&self, t_s: f64) -> TrajectorySample {
        match *self {
            Trajectory::Fixed { position_m } => TrajectorySample { position_m, ..TrajectorySample::default() },
            Trajectory::Circle { center_m, radius_m: r, angular_rate_radps: w, phase_rad } => {
                let (s, c) = (w * t_s + phase_rad).sin_cos();
                TrajectorySample {
                    position_m: center_m + Vector3::new(r * c, r * s, 0.0),
                    velocity_mps: Vector3::new(-r * w * s, r * w * c, 0.0),
                    accel_mps2: Vector3::new(-r * w * w * c, -r * w * w * s, 0.0),
                    jerk_mps3: Vector3::new(r * w * w * w * s, -r * w * w * w * c, 0.0),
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
        // About 1 g of centripetal acceleration, as the paper's note says.
        assert!((s0.accel_mps2.norm() - std::f64::consts::PI.powi(2)).abs() < 1e-12);
    }
}
