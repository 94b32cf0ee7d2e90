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
/// distance, the first pair `(i, j)` in index order on a tie), without comparing every pair.
/// Sorted along the axis the points spread most on, two neighbours in that order give an upper
/// bound `d0` of the smallest distance; every pair at most `d0` apart then lies in the same or
/// neighbouring cells of a grid of cells a little wider than `d0` on the two widest axes, so
/// only those are compared: about O(N log N) for a formation's evenly spread slots, what lets
/// the per-tick figures and `check` run over 10,000 vehicles. Up to [`ALL_PAIRS_UP_TO`] points
/// it is the all-pairs loop, allocating nothing (the per-tick figures of today's formations).
pub fn closest_pair_of(p: &[Vector3<f64>]) -> Option<(usize, usize, f64)> {
    if p.len() <= ALL_PAIRS_UP_TO {
        return closest_pair_all_pairs(p);
    }
    // The axes by extent (NaN coordinates do not count; NaN distances never win, as in the loop).
    let extent = |a: usize| {
        let (lo, hi) = p.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), q| (lo.min(q[a]), hi.max(q[a])));
        hi - lo
    };
    let mut axes = [0usize, 1, 2];
    axes.sort_by(|&a, &b| extent(b).total_cmp(&extent(a)));
    let (a, b) = (axes[0], axes[1]);
    let mut order: Vec<usize> = (0..p.len()).collect();
    order.sort_by(|&i, &j| p[i][a].total_cmp(&p[j][a]).then(i.cmp(&j)));
    let d0 = order.windows(2).map(|w| (p[w[0]] - p[w[1]]).norm()).filter(|d| !d.is_nan()).fold(f64::INFINITY, f64::min);
    let mut best: Option<(usize, usize, f64)> = None;
    if d0 > 0.0 && d0.is_finite() {
        // Cells a hair wider than d0: two points at most d0 apart on an axis are at most one
        // cell apart there, whatever the rounding of the division.
        pairs_in_sorted_cells(p, a, b, d0 * (1.0 + 1e-6), &mut best);
    } else {
        // Coincident points (d0 = 0) or no finite distance: the sweep along the widest axis,
        // each point against those no further on it than the best so far.
        for (k, &i) in order.iter().enumerate() {
            for &j in &order[k + 1..] {
                if best.is_some_and(|x| p[j][a] - p[i][a] > x.2) {
                    break; // sorted: every later point is further still on this axis
                }
                consider_pair(p, &mut best, i, j);
            }
        }
    }
    // All-NaN distances: the loop keeps its first pair.
    best.or_else(|| closest_pair_all_pairs(&p[..2]))
}

/// [`closest_pair_of`] when its distance is below `bound` (`None` otherwise, and for a bound
/// that is not positive): the same pair, found among the pairs less than `bound` apart only.
/// Those lie in the same or neighbouring cells of a grid of cells a hair wider than `bound` on
/// the two widest axes; when that grid has at most a few cells per point it is an array
/// (counted into, no sort: O(N + cells)), otherwise the sorted cells of [`closest_pair_of`].
/// Non-finite coordinates take the full search.
pub fn closest_pair_below(p: &[Vector3<f64>], bound: f64) -> Option<(usize, usize, f64)> {
    // NaN and ≤ 0 bounds: no distance is below them.
    if bound.is_nan() || bound <= 0.0 {
        return None;
    }
    let below = |c: Option<(usize, usize, f64)>| c.filter(|&(_, _, d)| d < bound);
    if p.len() <= ALL_PAIRS_UP_TO || !bound.is_finite() || !p.iter().all(|q| q.iter().all(|v| v.is_finite())) {
        return below(closest_pair_of(p));
    }
    let (lo, hi) =
        p.iter().fold((Vector3::repeat(f64::INFINITY), Vector3::repeat(f64::NEG_INFINITY)), |(lo, hi), q| {
            (lo.inf(q), hi.sup(q))
        });
    let extent = hi - lo;
    let mut axes = [0usize, 1, 2];
    axes.sort_by(|&a, &b| extent[b].total_cmp(&extent[a]));
    let (a, b) = (axes[0], axes[1]);
    // As in closest_pair_of: two points less than `bound` apart on an axis are at most one cell
    // apart there, whatever the rounding of the division.
    let h = bound * (1.0 + 1e-6);
    let (nx, ny) = ((extent[a] / h).floor() + 1.0, (extent[b] / h).floor() + 1.0);
    let mut best: Option<(usize, usize, f64)> = None;
    if nx * ny > (4 * p.len() + 64) as f64 {
        pairs_in_sorted_cells(p, a, b, h, &mut best);
        return below(best);
    }
    let (nx, ny) = (nx as usize, ny as usize);
    let cell_of = |q: &Vector3<f64>| {
        let x = (((q[a] - lo[a]) / h).floor() as usize).min(nx - 1);
        let y = (((q[b] - lo[b]) / h).floor() as usize).min(ny - 1);
        x * ny + y
    };
    // Counting sort of the points by cell: `start[c]..start[c + 1]` of `order` are cell c's, in
    // index order.
    let cells: Vec<usize> = p.iter().map(cell_of).collect();
    let mut start = vec![0usize; nx * ny + 1];
    for &c in &cells {
        start[c + 1] += 1;
    }
    for c in 0..nx * ny {
        start[c + 1] += start[c];
    }
    let mut fill = start.clone();
    let mut order = vec![0usize; p.len()];
    for (i, &c) in cells.iter().enumerate() {
        order[fill[c]] = i;
        fill[c] += 1;
    }
    for x in 0..nx {
        for y in 0..ny {
            let own = &order[start[x * ny + y]..start[x * ny + y + 1]];
            for (k, &i) in own.iter().enumerate() {
                // The rest of its own cell, then the forward half of its neighbours (each
                // neighbouring pair of cells once).
                for &j in &own[k + 1..] {
                    consider_pair(p, &mut best, i, j);
                }
                for (dx, dy) in [(0usize, 1isize), (1, -1), (1, 0), (1, 1)] {
                    let (cx, cy) = (x + dx, y as isize + dy);
                    if cx >= nx || cy < 0 || cy as usize >= ny {
                        continue;
                    }
                    let c = cx * ny + cy as usize;
                    for &j in &order[start[c]..start[c + 1]] {
                        consider_pair(p, &mut best, i, j);
                    }
                }
            }
        }
    }
    below(best)
}

/// Keep the pair `(i, j)` in `best` when it is closer, or as close and earlier in index order
/// (the all-pairs loop's choice); a NaN distance never wins.
#[inline]
fn consider_pair(p: &[Vector3<f64>], best: &mut Option<(usize, usize, f64)>, i: usize, j: usize) {
    let (i, j) = if i < j { (i, j) } else { (j, i) };
    let d = (p[i] - p[j]).norm();
    let better = match *best {
        None => !d.is_nan(),
        Some((bi, bj, bd)) => d < bd || (d == bd && (i, j) < (bi, bj)),
    };
    if better {
        *best = Some((i, j, d));
    }
}

/// Every pair in the same or neighbouring cells `h` wide on axes `a` and `b`, into `best`
/// ([`consider_pair`]); the cells sorted, so any number of them.
fn pairs_in_sorted_cells(p: &[Vector3<f64>], a: usize, b: usize, h: f64, best: &mut Option<(usize, usize, f64)>) {
    let cell = |q: &Vector3<f64>| ((q[a] / h).floor() as i64, (q[b] / h).floor() as i64);
    let mut cells: Vec<((i64, i64), usize)> = p.iter().enumerate().map(|(i, q)| (cell(q), i)).collect();
    cells.sort_unstable();
    let run_of = |key: (i64, i64)| {
        let lo = cells.partition_point(|c| c.0 < key);
        let hi = cells.partition_point(|c| c.0 <= key);
        lo..hi
    };
    for (k, &(key, i)) in cells.iter().enumerate() {
        // The rest of its own cell, then the forward half of its neighbours (each neighbouring
        // pair of cells once).
        for &(_, j) in cells[k + 1..].iter().take_while(|c| c.0 == key) {
            consider_pair(p, best, i, j);
        }
        for (dx, dy) in [(0, 1), (1, -1), (1, 0), (1, 1)] {
            for &(_, j) in &cells[run_of((key.0.saturating_add(dx), key.1.saturating_add(dy)))] {
                consider_pair(p, best, i, j);
            }
        }
    }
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
    ///
    /// With a `best` already, only a pair closer than it can change the answer, so only those
    /// are looked for ([`closest_pair_below`]: a grid of cells `best` wide, O(N) and no sort):
    /// the same answer as the full search, at a fraction of its cost every tick of a swarm.
    pub fn update(best: Option<Self>, t_s: f64, positions: &[Vector3<f64>]) -> Option<Self> {
        let now = match best {
            Some(b) => closest_pair_below(positions, b.distance_m),
            None => closest_pair_of(positions),
        };
        let now = now.map(|(i, j, d)| Self { pair: (i, j), distance_m: d, t_s });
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
        let mut coincident = scattered.clone();
        coincident[600] = coincident[3];
        coincident[650] = coincident[2];
        let tall: Vec<_> = (0..500).map(|_| Vector3::new(rnd(), rnd() * 0.5, rnd() * 80.0)).collect();
        for points in [grid, line, scattered, nudged, coincident, tall] {
            assert_eq!(closest_pair_of(&points), closest_pair_all_pairs(&points));
        }
    }

    /// Below a bound, the grid of cells finds exactly the full search's pair when it is closer
    /// than the bound, and nothing otherwise: on grids (the bound their spacing exactly, and a
    /// hair more or less), scatters, a line, a tall column, coincident points, a sparse spread
    /// (the sorted cells), non-finite coordinates and bounds that are not positive.
    #[test]
    fn the_pair_below_a_bound_is_the_full_searchs() {
        let mut state = 99u64;
        let mut rnd = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let grid: Vec<_> = (0..900).map(|k| Vector3::new((k / 30) as f64 * 2.0, (k % 30) as f64 * 2.0, -5.0)).collect();
        let mut nudged = grid.clone();
        nudged[417].x += 0.3;
        nudged[3].y -= 0.3;
        let scattered: Vec<_> = (0..700).map(|_| Vector3::new(rnd() * 50.0, rnd() * 50.0, rnd() * 3.0)).collect();
        let line: Vec<_> = (0..400).map(|k| Vector3::new(0.0, k as f64 * 1.5, 0.0)).collect();
        let tall: Vec<_> = (0..500).map(|_| Vector3::new(rnd(), rnd() * 0.5, rnd() * 80.0)).collect();
        let mut coincident = scattered.clone();
        coincident[600] = coincident[3];
        let mut spread: Vec<_> = (0..300).map(|_| Vector3::new(rnd() * 1e5, rnd() * 1e5, 0.0)).collect();
        spread[7] = spread[200] + Vector3::new(0.01, 0.0, 0.0);
        let mut nan = grid.clone();
        nan[10].x = f64::NAN;
        let mut small: Vec<_> = grid[..40].to_vec();
        small[5].z += 0.5;
        for points in [grid, nudged, scattered, line, tall, coincident, spread, nan, small] {
            let full = closest_pair_of(&points);
            let d = full.map_or(1.0, |c| c.2);
            for bound in [d, d * (1.0 + 1e-12), d * 0.999, d * 1.5, 2.0, 10.0, 0.0, -1.0, f64::NAN, f64::INFINITY] {
                let expected = full.filter(|c| c.2 < bound);
                assert_eq!(closest_pair_below(&points, bound), expected, "bound {bound}");
            }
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
