//! Leader trajectories: where the formation's leader should be at time t, with the
//! derivatives the position law feeds forward.
//!
//! The paper assumes the reference and its first three derivatives are bounded; every
//! trajectory here returns them analytically, and every one is at least C² with a bounded jerk
//! (docs/trajectories.md). A trajectory is a pure function of time. [`Trajectory`] is the one
//! type the rest of the code sees; each kind lives in its own file: the periodic ones
//! (circle.rs, figure_eight.rs) share their spin-up (ramp.rs), the point-list ones
//! (segments.rs, min_snap.rs) both become a [`Piecewise`] polynomial (piecewise.rs), and
//! plan.rs reads QGroundControl `.plan` files into points.

mod circle;
mod figure_eight;
pub mod min_snap;
pub mod piecewise;
pub mod plan;
mod ramp;
pub mod segments;

use std::sync::Arc;

use nalgebra::Vector3;

pub use piecewise::{PathError, Peaks, Piecewise};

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
#[derive(Clone, Debug, PartialEq)]
pub enum Trajectory {
    /// Hold one point (mission kinds `"fixed"` and `"hover"`).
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
    /// A horizontal figure-eight (lemniscate of Gerono) through its centre:
    /// `x = cx + (L/2) sin φ`, `y = cy + (W/4) sin 2φ`, `φ = 2π t / period` after the spin-up.
    FigureEight {
        /// Centre (where the path crosses itself, and starts), m, NED.
        center_m: Vector3<f64>,
        /// Full extents `[L along north, W along east]`, m.
        size_m: [f64; 2],
        /// One loop of both lobes, s.
        period_s: f64,
        /// Held at the centre until this time, s.
        start_s: f64,
        /// Then spun up with the circle's quintic ramp over this long, s.
        ramp_s: f64,
    },
    /// A piecewise polynomial through points (mission kinds `"segments"`, `"waypoints"`, `"plan"`),
    /// shared because it can be long and missions are cloned.
    Path(Arc<Piecewise>),
    /// A leader flown by someone else (mission kind `"external"`): `quadform fly` takes its
    /// reference from the leader's telemetry. As a function of time (lockstep, checks) it holds
    /// the leader's start position.
    External {
        /// The leader's start position, m, NED.
        position_m: Vector3<f64>,
    },
}

impl Trajectory {
    /// The sample at `t_s`.
    pub fn sample(&self, t_s: f64) -> TrajectorySample {
        match self {
            Trajectory::Fixed { position_m } | Trajectory::External { position_m } => {
                TrajectorySample { position_m: *position_m, ..TrajectorySample::default() }
            }
            &Trajectory::Circle { center_m, radius_m, angular_rate_radps, phase_rad, start_s, ramp_s } => {
                circle::sample(center_m, radius_m, angular_rate_radps, phase_rad, start_s, ramp_s, t_s)
            }
            &Trajectory::FigureEight { center_m, size_m, period_s, start_s, ramp_s } => {
                figure_eight::sample(center_m, size_m, period_s, start_s, ramp_s, t_s)
            }
            Trajectory::Path(path) => path.sample(t_s),
        }
    }

    /// When the reference reaches the end and stops for good, s: the last point of a point
    /// list; `None` for the kinds that never end (fixed, circle, figure-eight, external).
    pub fn end_s(&self) -> Option<f64> {
        match self {
            Trajectory::Path(path) => Some(path.end_s()),
            Trajectory::Fixed { .. }
            | Trajectory::Circle { .. }
            | Trajectory::FigureEight { .. }
            | Trajectory::External { .. } => None,
        }
    }

    /// True for a leader flown by someone else (its reference comes from its telemetry).
    pub fn is_external(&self) -> bool {
        matches!(self, Trajectory::External { .. })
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
        assert_eq!(t.end_s(), None);
    }

    #[test]
    fn a_point_list_ends_when_it_stops() {
        let points = [Vector3::new(0.0, 0.0, -3.0), Vector3::new(4.0, 0.0, -3.0)];
        let path = segments::stop_and_go(2.0, &points, &[1.0]).expect("a valid path");
        let t = Trajectory::Path(Arc::new(path));
        let end = t.end_s().expect("a path has an end");
        assert!(end > 2.0 + 4.0, "a stop-and-go leg at a 1 m/s peak takes longer than 4 s, got {end}");
        assert!(t.sample(end - 0.1).velocity_mps.norm() > 0.0);
        assert_eq!(t.sample(end).velocity_mps, Vector3::zeros());
        assert_eq!(Trajectory::External { position_m: Vector3::zeros() }.end_s(), None);
    }
}
