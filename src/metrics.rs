//! The figures a formation flight is judged by, as pure functions of states and offsets.
//!
//! - **Formation error** of vehicle i: `‖ξ_i − c − δ_i‖` with `c` the mean of `ξ_j − δ_j`
//!   over all vehicles (leader included). It is independent of the topology the controller
//!   used, so that runs over different topologies compare fairly.
//! - **Centroid-to-leader distance**: `‖c − ξ_L‖`, how far the formation's centre is from
//!   the leader (the paper's Fig. 6).

use nalgebra::Vector3;

/// `c`: the mean of `ξ_j − δ_j` over all vehicles.
pub fn formation_centroid(positions: &[Vector3<f64>], offsets: &[Vector3<f64>]) -> Vector3<f64> {
    let n = positions.len().max(1) as f64;
    positions.iter().zip(offsets).fold(Vector3::zeros(), |acc, (p, o)| acc + (p - o)) / n
}

/// Largest follower formation error, m, and the centroid-to-leader distance, m.
/// A non-finite position makes both NaN: a diverged run must not look formed.
pub fn formation_errors(positions: &[Vector3<f64>], offsets: &[Vector3<f64>], leader: usize) -> (f64, f64) {
    let c = formation_centroid(positions, offsets);
    let worst = positions
        .iter()
        .zip(offsets)
        .enumerate()
        .filter(|(i, _)| *i != leader)
        .map(|(_, (p, o))| (p - c - o).norm())
        .fold(0.0, max_nan);
    (worst, (c - positions[leader]).norm())
}

/// `max` that keeps NaN (`f64::max` drops it).
pub fn max_nan(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.max(b)
    }
}

/// Smallest distance between any two vehicles, m (∞ with fewer than two).
pub fn min_pairwise_distance(positions: &[Vector3<f64>]) -> f64 {
    closest_pair_of(positions).map_or(f64::INFINITY, |p| p.2)
}

/// The two closest of `points`: their indices (`i < j`) and their distance, m; `None` with
/// fewer than two. See [`closest_pair_of`].
pub fn closest_pair(points: impl Iterator<Item = Vector3<f64>>) -> Option<(usize, usize, f64)> {
    closest_pair_of(&points.collect::<Vec<_>>())
}

/// [`closest_pair`] of a slice: exactly the pair the all-pairs loop finds (the smallest
/// distance, the first pair `(i, j)` in index order on a tie), but by a sweep along the
/// coordinate axis the points spread most on: sorted on it, a point is compared only with the
/// ones less than the best distance so far further on that axis. A formation's slots are about
/// evenly spread, so that is a few neighbours each, O(N log N) instead of O(N²) — what lets the
/// per-tick figures and `check` run over 10,000 vehicles. Up to [`ALL_PAIRS_UP_TO`] points it
/// is the all-pairs loop, allocating nothing (the per-tick figures of today's formations).
pub fn closest_pair_of(p: &[Vector3<f64>]) -> Option<(usize, usize, f64)> {
    if p.len() <= ALL_PAIRS_UP_TO {
        return closest_pair_all_pairs(p);
    }
    // The axis of the largest extent (NaN coordinates make it the first axis; NaN distances
    // never win, as in the loop; a NaN point is still seen if every distance is NaN: below).
    let extent = |a: usize| {
        let (lo, hi) = p.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), q| (lo.min(q[a]), hi.max(q[a])));
        hi - lo
    };
    let axis = (0..3).fold(0, |best, a| if extent(a) > extent(best) { a } else { best });
    let mut order: Vec<usize> = (0..p.len()).collect();
    order.sort_by(|&a, &b| p[a][axis].total_cmp(&p[b][axis]).then(a.cmp(&b)));
    let mut best: Option<(usize, usize, f64)> = None;
    for (k, &a) in order.iter().enumerate() {
        for &b in &order[k + 1..] {
            let gap = p[b][axis] - p[a][axis];
            if best.is_some_and(|x| gap > x.2) {
                break; // sorted: every later point is further still on this axis
            }
            let (i, j) = if a < b { (a, b) } else { (b, a) };
            let d = (p[i] - p[j]).norm();
            let better = match best {
                None => true,
                Some((bi, bj, bd)) => d < bd || (d == bd && (i, j) < (bi, bj)),
            };
            if better && (best.is_some() || !d.is_nan()) {
                best = Some((i, j, d));
            }
        }
    }
    // All-NaN distances: the loop keeps its first pair.
    best.or_else(|| closest_pair_all_pairs(&p[..2]))
}

/// Up to this many points [`closest_pair_of`] compares all pairs.
pub const ALL_PAIRS_UP_TO: usize = 256;

/// The all-pairs loop [`closest_pair_of`] is defined by.
pub fn closest_pair_all_pairs(p: &[Vector3<f64>]) -> Option<(usize, usize, f64)> {
    let mut best: Option<(usize, usize, f64)> = None;
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            let d = (p[i] - p[j]).norm();
            if best.is_none_or(|b| d < b.2) {
                best = Some((i, j, d));
            }
        }
    }
    best
}

/// The closest two vehicles came over a flight: which pair, how close, when.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClosestApproach {
    /// The two vehicles' indices, `i < j` (MAVLink ids are index + 1).
    pub pair: (usize, usize),
    /// Their distance, m.
    pub distance_m: f64,
    /// When, s.
    pub t_s: f64,
}

impl ClosestApproach {
    /// The closer of `best` and the closest pair of `positions` at `t_s` (the earlier one on
    /// a tie); `best` unchanged with fewer than two vehicles.
    pub fn update(best: Option<Self>, t_s: f64, positions: &[Vector3<f64>]) -> Option<Self> {
        let now = closest_pair_of(positions).map(|(i, j, d)| Self { pair: (i, j), distance_m: d, t_s });
        match (best, now) {
            (Some(b), Some(n)) if n.distance_m < b.distance_m => Some(n),
            (None, n) => n,
            (b, _) => b,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_perfect_formation_has_zero_error_wherever_it_is() {
        let offsets = [Vector3::new(0.0, 0.5, 0.0), Vector3::new(-0.5, 0.0, 0.0), Vector3::zeros()];
        let centre = Vector3::new(3.0, -1.0, 5.0);
        let pos: Vec<_> = offsets.iter().map(|o| centre + o).collect();
        let (err, lead) = formation_errors(&pos, &offsets, 2);
        assert!(err < 1e-15 && lead < 1e-15);
        let mut moved = pos.clone();
        moved[0].x += 0.3;
        let (err, lead) = formation_errors(&moved, &offsets, 2);
        assert!((err - 0.2).abs() < 1e-12, "{err}"); // 0.3 away, the centroid moved 0.1 towards it
        assert!((lead - 0.1).abs() < 1e-12);
        assert!((min_pairwise_distance(&pos) - 0.5).abs() < 1e-12);
        assert_eq!(closest_pair(pos.iter().copied()).map(|(i, j, _)| (i, j)), Some((0, 2)));
    }

    #[test]
    fn the_closest_approach_keeps_the_closest_pair_and_its_time() {
        let far = [Vector3::zeros(), Vector3::new(3.0, 0.0, 0.0), Vector3::new(0.0, 5.0, 0.0)];
        let near = [Vector3::zeros(), Vector3::new(3.0, 0.0, 0.0), Vector3::new(2.5, 0.0, 0.0)];
        let mut best = ClosestApproach::update(None, 0.0, &far);
        assert_eq!(best.map(|c| (c.pair, c.distance_m)), Some(((0, 1), 3.0)));
        best = ClosestApproach::update(best, 1.0, &near);
        best = ClosestApproach::update(best, 2.0, &far);
        assert_eq!(best, Some(ClosestApproach { pair: (1, 2), distance_m: 0.5, t_s: 1.0 }));
        assert_eq!(ClosestApproach::update(None, 0.0, &far[..1]), None);
    }

    /// The sweep finds the all-pairs loop's pair, ties and all, on grids (many equal
    /// distances), on a line along one axis and on scattered points.
    #[test]
    fn the_sweep_finds_the_pair_the_all_pairs_loop_finds() {
        let mut state = 12345u64;
        let mut rnd = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let grid: Vec<_> = (0..900).map(|k| Vector3::new((k / 30) as f64 * 2.0, (k % 30) as f64 * 2.0, -5.0)).collect();
        let line: Vec<_> = (0..400).map(|k| Vector3::new(0.0, k as f64 * 1.5, 0.0)).collect();
        let scattered: Vec<_> = (0..700).map(|_| Vector3::new(rnd() * 50.0, rnd() * 50.0, rnd() * 3.0)).collect();
        let mut nudged = grid.clone();
        nudged[417].x += 0.3;
        for points in [grid, line, scattered, nudged] {
            assert_eq!(closest_pair_of(&points), closest_pair_all_pairs(&points));
        }
    }

    #[test]
    fn a_diverged_vehicle_is_not_reported_as_formed() {
        let offsets = [Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0)];
        let pos = [Vector3::zeros(), Vector3::new(f64::NAN, 0.0, 0.0)];
        let (err, lead) = formation_errors(&pos, &offsets, 0);
        assert!(err.is_nan() && lead.is_nan());
    }
}
