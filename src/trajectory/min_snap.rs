//! Minimum-snap splines through waypoints: a smooth path that flows through every point.
//!
//! For fixed leg durations, the path through the points that minimises `∫ ‖x⁗‖² dt` (the snap)
//! and starts and ends at rest (velocity, acceleration and jerk zero) is a piecewise polynomial
//! of degree 7 whose derivatives up to the sixth are continuous at every interior point — the
//! classical result for `∫ (x^(m))²`: degree `2m − 1`, continuity `2m − 2`. So the spline is
//! built by solving that square linear system directly (per leg 8 coefficients; equations: the
//! two end positions of each leg, rest at both ends, continuity of derivatives 1–6 at each
//! interior point), once for the three axes, rather than by a quadratic program. Jerk is
//! continuous, so it is bounded, as the position law needs.
//!
//! Leg durations come from the speeds: `speed_mps` is the top speed allowed on the leg into a
//! point. The legs start with durations `L / v` (twice that for the first and the last, which
//! start or end at rest); after each solve all of them are stretched by one factor so that the
//! leg that comes closest to its speed reaches it exactly — a uniform factor changes no shape
//! (in local time the coefficients stay the same; every velocity scales by its inverse) — and
//! the legs left well below their speed are shortened, gently (by the square root of their
//! shortfall), for the next solve. The quickest of a few such rounds is kept. Shortening or
//! stretching legs one by one to their speed does not converge: a long leg next to short ones
//! makes the septic overshoot more, and such an iteration runs away.

use nalgebra::{DMatrix, Vector3};

use super::piecewise::{check, falling, Coefficients, PathError, Piecewise};

/// Refinements of the leg durations (the best is kept).
const ITERATIONS: usize = 8;
/// Samples per leg to find its top speed.
const SAMPLES: usize = 257;

/// A solved spline, and how much the first guess of its durations was stretched.
#[derive(Clone, Debug)]
pub struct MinSnap {
    /// The path.
    pub path: Piecewise,
    /// The spline's duration over the polyline's at speed, `Σ T / Σ (L / v)` (at least 1).
    pub time_scale: f64,
}

/// The minimum-snap spline through `points`, leaving the first at `start_s`; `speeds_mps[k]` is
/// the top speed allowed on the leg into point `k + 1`.
pub fn min_snap(start_s: f64, points: &[Vector3<f64>], speeds_mps: &[f64]) -> Result<MinSnap, PathError> {
    let lengths = check(points, speeds_mps)?;
    let n = lengths.len();
    let nominal: Vec<f64> = lengths.iter().zip(speeds_mps).map(|(l, v)| l / v).collect();
    // The first and the last leg start or end at rest: give them twice their time.
    let mut durations: Vec<f64> =
        nominal.iter().enumerate().map(|(k, d)| if k == 0 || k + 1 == n { 2.0 * d } else { *d }).collect();
    let mut best: Option<(f64, Piecewise, f64)> = None;
    for _ in 0..ITERATIONS {
        let path = solve(start_s, points, &durations)?;
        let ratios: Vec<f64> = (0..n).map(|k| path.piece_peaks(k, SAMPLES).speed_mps / speeds_mps[k]).collect();
        let scale = ratios.iter().copied().fold(0.0, f64::max);
        if !(scale.is_finite() && scale > 0.0) {
            return Err(PathError::Singular);
        }
        let total = scale * durations.iter().sum::<f64>();
        if best.as_ref().is_none_or(|(t, _, _)| total < *t) {
            let scaled = durations.iter().map(|d| d * scale).collect();
            let time_scale = scale * durations.iter().sum::<f64>() / nominal.iter().sum::<f64>();
            best = Some((total, path.with_durations(scaled), time_scale));
        }
        // Shorten the legs that stay well below their speed, gently: a leg's shape depends on its
        // neighbours' durations too.
        for (d, r) in durations.iter_mut().zip(&ratios) {
            *d *= (r / scale).sqrt();
        }
    }
    let (_, path, time_scale) = best.ok_or(PathError::Singular)?;
    Ok(MinSnap { path, time_scale })
}

/// The spline for given leg durations.
fn solve(start_s: f64, points: &[Vector3<f64>], durations_s: &[f64]) -> Result<Piecewise, PathError> {
    let n = durations_s.len();
    let size = 8 * n;
    let mut a = DMatrix::<f64>::zeros(size, size);
    let mut b = DMatrix::<f64>::zeros(size, 3);
    let mut row = 0;
    let set_rhs = |b: &mut DMatrix<f64>, row: usize, p: &Vector3<f64>| {
        for axis in 0..3 {
            b[(row, axis)] = p[axis];
        }
    };
    // Positions at both ends of each leg.
    for k in 0..n {
        a[(row, 8 * k)] = 1.0;
        set_rhs(&mut b, row, &points[k]);
        row += 1;
        for i in 0..8 {
            a[(row, 8 * k + i)] = 1.0;
        }
        set_rhs(&mut b, row, &points[k + 1]);
        row += 1;
    }
    // At rest at the start and at the end: velocity, acceleration, jerk zero.
    for r in 1..=3 {
        a[(row, r)] = falling(r, r);
        row += 1;
        for i in r..8 {
            a[(row, 8 * (n - 1) + i)] = falling(i, r);
        }
        row += 1;
    }
    // Derivatives 1–6 continuous at each interior point: p_k^(r)(1)/T_k^r = p_{k+1}^(r)(0)/T_{k+1}^r,
    // written times T_k^r so that the coefficients stay of order one.
    for k in 0..n.saturating_sub(1) {
        let ratio = durations_s[k] / durations_s[k + 1];
        for r in 1..=6 {
            for i in r..8 {
                a[(row, 8 * k + i)] = falling(i, r);
            }
            a[(row, 8 * (k + 1) + r)] = -falling(r, r) * ratio.powi(r as i32);
            row += 1;
        }
    }
    debug_assert_eq!(row, size);
    let x = a.lu().solve(&b).ok_or(PathError::Singular)?;
    if x.iter().any(|v| !v.is_finite()) {
        return Err(PathError::Singular);
    }
    let pieces = (0..n)
        .map(|k| {
            let mut c: Coefficients = [Vector3::zeros(); 8];
            for (i, ci) in c.iter_mut().enumerate() {
                *ci = Vector3::new(x[(8 * k + i, 0)], x[(8 * k + i, 1)], x[(8 * k + i, 2)]);
            }
            c
        })
        .collect();
    Ok(Piecewise::new(start_s, durations_s.to_vec(), pieces))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::TrajectorySample;

    fn square() -> Vec<Vector3<f64>> {
        [[0.0, 0.0, -5.0], [4.0, 0.0, -5.0], [4.0, 4.0, -5.0], [0.0, 4.0, -6.0], [0.0, 0.0, -5.0]]
            .iter()
            .map(|p| Vector3::new(p[0], p[1], p[2]))
            .collect()
    }

    fn build(points: &[Vector3<f64>], speeds: &[f64]) -> MinSnap {
        match min_snap(2.0, points, speeds) {
            Ok(m) => m,
            Err(e) => panic!("{e}"),
        }
    }

    fn derivs(s: &TrajectorySample) -> [Vector3<f64>; 4] {
        [s.position_m, s.velocity_mps, s.accel_mps2, s.jerk_mps3]
    }

    #[test]
    fn the_spline_passes_every_point_and_rests_at_the_ends() {
        let pts = square();
        let m = build(&pts, &[1.0, 1.5, 1.0, 2.0]);
        let path = &m.path;
        for (k, &t) in path.knots_s().iter().enumerate() {
            assert!((path.sample(t).position_m - pts[k]).norm() < 1e-9, "point {k}");
        }
        for t in [path.start_s(), path.end_s()] {
            let s = path.sample(t);
            assert!(s.velocity_mps.norm() < 1e-9 && s.accel_mps2.norm() < 1e-9 && s.jerk_mps3.norm() < 1e-9);
        }
        // It flows through the interior points rather than stopping there.
        assert!(path.sample(path.knots_s()[2]).velocity_mps.norm() > 0.3);
    }

    #[test]
    fn derivatives_are_continuous_through_jerk_and_match_finite_differences() {
        let m = build(&square(), &[1.0, 1.5, 1.0, 2.0]);
        let path = &m.path;
        // Across each interior point: position, velocity, acceleration and jerk agree on both sides.
        for &t in &path.knots_s()[1..path.len()] {
            let (l, r) = (derivs(&path.sample(t - 1e-9)), derivs(&path.sample(t + 1e-9)));
            for d in 0..4 {
                assert!((l[d] - r[d]).norm() < 1e-6, "derivative {d} jumps by {} at {t}", (l[d] - r[d]).norm());
            }
        }
        // Finely sampled, central differences of each derivative give the next one.
        let h = 1e-5;
        let (t0, t1) = (path.start_s() - 0.5, path.end_s() + 0.5);
        let steps = 4000;
        let mut worst = [0.0f64; 3];
        for i in 0..=steps {
            let t = t0 + (t1 - t0) * i as f64 / steps as f64;
            let (a, b, c) = (derivs(&path.sample(t - h)), derivs(&path.sample(t + h)), derivs(&path.sample(t)));
            for d in 0..3 {
                worst[d] = worst[d].max(((b[d] - a[d]) / (2.0 * h) - c[d + 1]).norm());
            }
        }
        assert!(worst[0] < 1e-6 && worst[1] < 1e-5 && worst[2] < 1e-4, "finite differences: {worst:?}");
        let peaks = path.peaks(400);
        eprintln!("min-snap square: {peaks:?}, time scale {:.3}", m.time_scale);
        assert!(peaks.jerk_mps3.is_finite() && peaks.jerk_mps3 > 0.0 && peaks.jerk_mps3 < 20.0, "{peaks:?}");
    }

    #[test]
    fn legs_reach_their_speed_and_not_more() {
        let speeds = [1.0, 1.5, 1.0, 2.0];
        let m = build(&square(), &speeds);
        let mut closest: f64 = 0.0;
        for (k, v) in speeds.iter().enumerate() {
            let top = m.path.piece_peaks(k, 2001).speed_mps;
            assert!(top <= v * (1.0 + 1e-4), "leg {k}: top speed {top} above {v}");
            closest = closest.max(top / v);
        }
        assert!(closest > 0.999, "the fastest leg reaches its speed: {closest}");
        eprintln!("time scale {}", m.time_scale);
        // Two points: a single rest-to-rest leg.
        let two = build(&square()[..2], &[1.0]);
        assert!((two.path.peaks(1001).speed_mps - 1.0).abs() < 0.01);
    }
}
