//! A piecewise polynomial path: what the segments, waypoints and `.plan` trajectories become.
//!
//! Each piece is a polynomial of degree 7 in the local time `τ = (t − t_k)/T_k ∈ [0, 1]`, one
//! per axis, so that one sampler serves the stop-and-go segments (segments.rs) and the
//! minimum-snap waypoint spline (min_snap.rs). Before the first piece the path holds its first
//! point, after the last one its last point. Coefficients are in the local time so that a long
//! mission does not raise large times to the seventh power.

use nalgebra::Vector3;

use super::TrajectorySample;

/// Coefficients per piece: `p(τ) = Σ c[i] τ^i`, `i = 0..=7`.
pub type Coefficients = [Vector3<f64>; 8];

/// A path made of polynomial pieces flown one after the other.
#[derive(Clone, Debug, PartialEq)]
pub struct Piecewise {
    /// When the first piece starts, s.
    start_s: f64,
    /// Each piece's duration, s.
    durations_s: Vec<f64>,
    /// Start time of each piece, and the end of the last (`durations_s.len() + 1` entries), s.
    knots_s: Vec<f64>,
    /// Each piece's coefficients, in its local time.
    pieces: Vec<Coefficients>,
}

impl Piecewise {
    /// A path from pieces and their durations (both non-empty, of the same length, durations positive).
    pub fn new(start_s: f64, durations_s: Vec<f64>, pieces: Vec<Coefficients>) -> Self {
        debug_assert!(!pieces.is_empty() && pieces.len() == durations_s.len());
        let mut knots_s = Vec::with_capacity(durations_s.len() + 1);
        let mut t = start_s;
        knots_s.push(t);
        for d in &durations_s {
            t += d;
            knots_s.push(t);
        }
        Self { start_s, durations_s, knots_s, pieces }
    }

    /// The same pieces flown over other durations (positive, one per piece): in local time the
    /// shape does not change, only how fast it is flown.
    pub fn with_durations(&self, durations_s: Vec<f64>) -> Self {
        Self::new(self.start_s, durations_s, self.pieces.clone())
    }

    /// When the path starts moving, s.
    pub fn start_s(&self) -> f64 {
        self.start_s
    }

    /// When it arrives at its last point, s.
    pub fn end_s(&self) -> f64 {
        self.knots_s.last().copied().unwrap_or(self.start_s)
    }

    /// The times at which it passes its points (the first is `start_s`), s.
    pub fn knots_s(&self) -> &[f64] {
        &self.knots_s
    }

    /// Number of pieces.
    pub fn len(&self) -> usize {
        self.pieces.len()
    }

    /// Whether there are no pieces (never, for a path built by this module).
    pub fn is_empty(&self) -> bool {
        self.pieces.is_empty()
    }

    /// The sample at `t_s`.
    pub fn sample(&self, t_s: f64) -> TrajectorySample {
        let n = self.pieces.len();
        if n == 0 {
            return TrajectorySample::default();
        }
        if t_s <= self.start_s {
            return TrajectorySample { position_m: self.pieces[0][0], ..TrajectorySample::default() };
        }
        if t_s >= self.end_s() {
            let last = &self.pieces[n - 1];
            return TrajectorySample { position_m: last.iter().sum(), ..TrajectorySample::default() };
        }
        // The piece whose interval holds t: the last knot at or before it.
        let k = (self.knots_s.partition_point(|&knot| knot <= t_s) - 1).min(n - 1);
        let duration = self.durations_s[k];
        let tau = ((t_s - self.knots_s[k]) / duration).clamp(0.0, 1.0);
        let d = derivatives(&self.pieces[k], tau);
        let inv = 1.0 / duration;
        TrajectorySample {
            position_m: d[0],
            velocity_mps: d[1] * inv,
            accel_mps2: d[2] * (inv * inv),
            jerk_mps3: d[3] * (inv * inv * inv),
        }
    }
}

/// The value and the first three derivatives (in τ) of one piece at τ, by Horner's rule.
fn derivatives(c: &Coefficients, tau: f64) -> [Vector3<f64>; 4] {
    let mut out = [Vector3::zeros(); 4];
    for (r, slot) in out.iter_mut().enumerate() {
        let mut acc = Vector3::zeros();
        for i in (r..8).rev() {
            acc = acc * tau + c[i] * falling(i, r);
        }
        *slot = acc;
    }
    out
}

/// `i! / (i − r)!`: the factor the r-th derivative brings to `τ^i`.
pub fn falling(i: usize, r: usize) -> f64 {
    ((i + 1 - r)..=i).map(|k| k as f64).product()
}

/// The closest two successive points may be, m: closer than this a leg's direction is noise
/// (and a zero-length leg has no duration).
pub const MIN_SPACING_M: f64 = 0.1;

/// The most points a path may have: the minimum-snap spline solves one dense system of
/// `8 × (points − 1)` unknowns.
pub const MAX_POINTS: usize = 100;

/// Why a list of points cannot be made into a path. `index` is the point's place in the list (0-based).
#[derive(Clone, Debug, PartialEq)]
pub enum PathError {
    /// Fewer than two points.
    TooFewPoints(usize),
    /// More than [`MAX_POINTS`].
    TooManyPoints(usize),
    /// A coordinate is NaN or infinite.
    NotFinite { index: usize },
    /// A speed is not a positive finite number.
    BadSpeed { index: usize, speed_mps: f64 },
    /// A point is closer than [`MIN_SPACING_M`] to the one before it.
    TooClose { index: usize, distance_m: f64 },
    /// The spline's linear system could not be solved (never seen with valid points).
    Singular,
}

impl std::fmt::Display for PathError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PathError::TooFewPoints(n) => write!(f, "a path needs at least 2 points, got {n}"),
            PathError::TooManyPoints(n) => write!(f, "a path takes at most {MAX_POINTS} points, got {n}"),
            PathError::NotFinite { index } => write!(f, "point {} is not three finite numbers", index + 1),
            PathError::BadSpeed { index, speed_mps } => {
                write!(f, "the speed to point {} must be a positive finite number, got {speed_mps}", index + 1)
            }
            PathError::TooClose { index, distance_m } => write!(
                f,
                "point {} is {distance_m:.3} m from the one before it (at least {MIN_SPACING_M} m apart)",
                index + 1
            ),
            PathError::Singular => write!(f, "the path's spline could not be solved"),
        }
    }
}

impl std::error::Error for PathError {}

/// Check a list of points and the speed of the leg into each (`speeds_mps[k]` for the leg from
/// point `k` to `k + 1`); returns the legs' lengths.
pub fn check(points: &[Vector3<f64>], speeds_mps: &[f64]) -> Result<Vec<f64>, PathError> {
    if points.len() < 2 {
        return Err(PathError::TooFewPoints(points.len()));
    }
    if points.len() > MAX_POINTS {
        return Err(PathError::TooManyPoints(points.len()));
    }
    if let Some(index) = points.iter().position(|p| !p.iter().all(|x| x.is_finite())) {
        return Err(PathError::NotFinite { index });
    }
    let mut lengths = Vec::with_capacity(points.len() - 1);
    for k in 1..points.len() {
        let speed_mps = speeds_mps.get(k - 1).copied().unwrap_or(f64::NAN);
        if !(speed_mps.is_finite() && speed_mps > 0.0) {
            return Err(PathError::BadSpeed { index: k, speed_mps });
        }
        let distance_m = (points[k] - points[k - 1]).norm();
        if distance_m < MIN_SPACING_M {
            return Err(PathError::TooClose { index: k, distance_m });
        }
        lengths.push(distance_m);
    }
    Ok(lengths)
}

/// Largest speed, acceleration and jerk along a path, sampled `per_piece` times in each piece.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Peaks {
    /// m/s.
    pub speed_mps: f64,
    /// m/s².
    pub accel_mps2: f64,
    /// m/s³.
    pub jerk_mps3: f64,
}

impl Piecewise {
    /// The peaks of the path, sampled `per_piece` times in each piece (ends included).
    pub fn peaks(&self, per_piece: usize) -> Peaks {
        let mut p = Peaks::default();
        for k in 0..self.pieces.len() {
            let s = self.piece_peaks(k, per_piece);
            p.speed_mps = p.speed_mps.max(s.speed_mps);
            p.accel_mps2 = p.accel_mps2.max(s.accel_mps2);
            p.jerk_mps3 = p.jerk_mps3.max(s.jerk_mps3);
        }
        p
    }

    /// The peaks of piece `k`.
    pub fn piece_peaks(&self, k: usize, per_piece: usize) -> Peaks {
        let n = per_piece.max(2);
        let inv = 1.0 / self.durations_s[k];
        let mut p = Peaks::default();
        for i in 0..n {
            let d = derivatives(&self.pieces[k], i as f64 / (n - 1) as f64);
            p.speed_mps = p.speed_mps.max(d[1].norm() * inv);
            p.accel_mps2 = p.accel_mps2.max(d[2].norm() * inv * inv);
            p.jerk_mps3 = p.jerk_mps3.max(d[3].norm() * inv * inv * inv);
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_point_lists_are_refused() {
        let p = |x: f64| Vector3::new(x, 0.0, 0.0);
        assert_eq!(check(&[p(0.0)], &[]), Err(PathError::TooFewPoints(1)));
        assert_eq!(check(&[p(0.0), p(f64::NAN)], &[1.0]), Err(PathError::NotFinite { index: 1 }));
        assert!(matches!(check(&[p(0.0), p(1.0)], &[0.0]), Err(PathError::BadSpeed { index: 1, .. })));
        assert!(matches!(check(&[p(0.0), p(1.0)], &[f64::INFINITY]), Err(PathError::BadSpeed { .. })));
        assert!(matches!(check(&[p(0.0), p(1.0)], &[]), Err(PathError::BadSpeed { .. })));
        assert!(matches!(check(&[p(0.0), p(1.0), p(1.05)], &[1.0, 1.0]), Err(PathError::TooClose { index: 2, .. })));
        let many: Vec<_> = (0..=MAX_POINTS).map(|i| p(i as f64)).collect();
        assert_eq!(check(&many, &vec![1.0; MAX_POINTS]), Err(PathError::TooManyPoints(MAX_POINTS + 1)));
        assert_eq!(check(&[p(0.0), p(1.0), p(3.0)], &[1.0, 1.0]), Ok(vec![1.0, 2.0]));
    }

    #[test]
    fn falling_factorials() {
        assert_eq!(falling(7, 0), 1.0);
        assert_eq!(falling(7, 1), 7.0);
        assert_eq!(falling(7, 3), 210.0);
        assert_eq!(falling(3, 3), 6.0);
    }

    #[test]
    fn pieces_are_sampled_in_their_own_time_and_held_outside() {
        // x = τ² on a 2 s piece: x(t) = (t − 1)²/4 from t = 1 s.
        let mut c = [Vector3::zeros(); 8];
        c[2] = Vector3::new(1.0, 0.0, 0.0);
        c[0] = Vector3::new(0.0, 2.0, 0.0);
        let p = Piecewise::new(1.0, vec![2.0], vec![c]);
        let s = p.sample(2.0);
        assert!((s.position_m - Vector3::new(0.25, 2.0, 0.0)).norm() < 1e-15);
        assert!((s.velocity_mps.x - 0.5).abs() < 1e-15);
        assert!((s.accel_mps2.x - 0.5).abs() < 1e-15);
        assert_eq!(s.jerk_mps3.x, 0.0);
        assert_eq!(p.sample(0.0).position_m, Vector3::new(0.0, 2.0, 0.0));
        assert_eq!(p.sample(5.0).position_m, Vector3::new(1.0, 2.0, 0.0));
        assert_eq!(p.sample(5.0).velocity_mps, Vector3::zeros());
        assert_eq!((p.start_s(), p.end_s(), p.len()), (1.0, 3.0, 1));
    }
}
