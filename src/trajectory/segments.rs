//! Straight lines through a list of points, stopping at each one.
//!
//! Each leg is flown along its straight line with the rest-to-rest septic
//! `s(τ) = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷`, whose velocity, acceleration and jerk are all zero at both
//! ends: the vehicle comes to rest at every corner, so the path stays exactly on the lines and
//! the jerk is continuous (not just bounded) through every corner. `speed_mps` is the top speed
//! of each leg, reached half-way: `ṡ` peaks at `35/16`, so a leg of length `L` lasts
//! `35 L / (16 v)`. For a path that flows through its points without stopping, use the
//! minimum-snap waypoints (min_snap.rs).

use nalgebra::Vector3;

use super::piecewise::{check, Coefficients, PathError, Piecewise};

/// The septic's peak rate, `max ṡ = s'(½) = 35/16`.
const PEAK_RATE: f64 = 35.0 / 16.0;

/// Straight legs through `points`, at rest at each; the leg into point `k + 1` peaks at
/// `speeds_mps[k]`. The path leaves its first point at `start_s`.
pub fn stop_and_go(start_s: f64, points: &[Vector3<f64>], speeds_mps: &[f64]) -> Result<Piecewise, PathError> {
    let lengths = check(points, speeds_mps)?;
    let mut durations = Vec::with_capacity(lengths.len());
    let mut pieces = Vec::with_capacity(lengths.len());
    for (k, length) in lengths.iter().enumerate() {
        let delta = points[k + 1] - points[k];
        let mut c: Coefficients = [Vector3::zeros(); 8];
        c[0] = points[k];
        c[4] = delta * 35.0;
        c[5] = delta * -84.0;
        c[6] = delta * 70.0;
        c[7] = delta * -20.0;
        pieces.push(c);
        durations.push(PEAK_RATE * length / speeds_mps[k]);
    }
    Ok(Piecewise::new(start_s, durations, pieces))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn legs_are_straight_stop_at_each_point_and_peak_at_the_speed() {
        let pts = [Vector3::new(0.0, 0.0, -5.0), Vector3::new(4.0, 0.0, -5.0), Vector3::new(4.0, 3.0, -6.0)];
        let path = match stop_and_go(1.0, &pts, &[1.0, 2.0]) {
            Ok(p) => p,
            Err(e) => panic!("{e}"),
        };
        // Through every point, at rest there.
        for (k, &t) in path.knots_s().iter().enumerate() {
            let s = path.sample(t);
            assert!((s.position_m - pts[k]).norm() < 1e-12, "point {k}");
            assert!(s.velocity_mps.norm() < 1e-12 && s.accel_mps2.norm() < 1e-12 && s.jerk_mps3.norm() < 1e-12);
        }
        // On the line: the first leg never leaves y = 0.
        let mid = path.sample(path.knots_s()[0] + 0.3);
        assert!(mid.position_m.y.abs() < 1e-15 && mid.position_m.x > 0.0);
        let peaks = [path.piece_peaks(0, 1001).speed_mps, path.piece_peaks(1, 1001).speed_mps];
        assert!((peaks[0] - 1.0).abs() < 1e-6 && (peaks[1] - 2.0).abs() < 1e-6, "{peaks:?}");
        // First leg: 4 m at a 1 m/s peak lasts 35·4/16 = 8.75 s.
        assert!((path.knots_s()[1] - 9.75).abs() < 1e-12);
    }
}
