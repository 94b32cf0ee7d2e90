//! Optimal assignment: which vehicle takes which slot when the formation changes shape.
//!
//! The Hungarian algorithm (Kuhn–Munkres with potentials, O(n³)) on a square cost matrix:
//! it finds the permutation that minimises the total cost, here the total straight-line
//! travel from each vehicle's old slot to its new one. Pure and deterministic (ties go to the
//! lower index); it allocates its O(n) work arrays, so it runs when a shape change is planned,
//! never in a tick. Checked against brute force over every permutation for small n.

/// `assign(cost)[r]` is the column given to row `r`, minimising `Σ cost[r][assign[r]]`.
///
/// `cost` must be square (`n` rows of `n` finite values); an empty matrix gives an empty
/// assignment.
///
/// # Panics
/// When a row does not have `n` entries (a programming error).
pub fn assign(cost: &[Vec<f64>]) -> Vec<usize> {
    let n = cost.len();
    assert!(cost.iter().all(|r| r.len() == n), "a square cost matrix");
    if n == 0 {
        return Vec::new();
    }
    // 1-based arrays, column 0 a sentinel (the e-maxx formulation).
    let inf = f64::INFINITY;
    let mut u = vec![0.0; n + 1];
    let mut v = vec![0.0; n + 1];
    let mut row_of = vec![0usize; n + 1]; // row_of[col] = row holding col (0: none)
    let mut way = vec![0usize; n + 1];
    for row in 1..=n {
        row_of[0] = row;
        let mut col0 = 0usize;
        let mut min_to = vec![inf; n + 1];
        let mut used = vec![false; n + 1];
        loop {
            used[col0] = true;
            let r0 = row_of[col0];
            let mut delta = inf;
            let mut col1 = 0usize;
            for col in 1..=n {
                if !used[col] {
                    let reduced = cost[r0 - 1][col - 1] - u[r0] - v[col];
                    if reduced < min_to[col] {
                        min_to[col] = reduced;
                        way[col] = col0;
                    }
                    if min_to[col] < delta {
                        delta = min_to[col];
                        col1 = col;
                    }
                }
            }
            for col in 0..=n {
                if used[col] {
                    u[row_of[col]] += delta;
                    v[col] -= delta;
                } else {
                    min_to[col] -= delta;
                }
            }
            col0 = col1;
            if row_of[col0] == 0 {
                break;
            }
        }
        loop {
            let col1 = way[col0];
            row_of[col0] = row_of[col1];
            col0 = col1;
            if col0 == 0 {
                break;
            }
        }
    }
    let mut out = vec![0usize; n];
    for col in 1..=n {
        if row_of[col] > 0 {
            out[row_of[col] - 1] = col - 1;
        }
    }
    out
}

/// The total cost of an assignment.
pub fn total(cost: &[Vec<f64>], assignment: &[usize]) -> f64 {
    assignment.iter().enumerate().map(|(r, &c)| cost[r][c]).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn permutations(n: usize) -> Vec<Vec<usize>> {
        if n == 0 {
            return vec![Vec::new()];
        }
        let mut out = Vec::new();
        for p in permutations(n - 1) {
            for k in 0..n {
                let mut q = p.clone();
                q.insert(k, n - 1);
                out.push(q);
            }
        }
        out
    }

    /// A small deterministic generator (no dependency): xorshift.
    fn rng(seed: &mut u64) -> f64 {
        *seed ^= *seed << 13;
        *seed ^= *seed >> 7;
        *seed ^= *seed << 17;
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn it_matches_brute_force_on_random_matrices() {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        for n in 1..=7 {
            let all = permutations(n);
            for _ in 0..30 {
                let cost: Vec<Vec<f64>> =
                    (0..n).map(|_| (0..n).map(|_| (rng(&mut seed) * 10.0).round()).collect()).collect();
                let a = assign(&cost);
                let mut seen = a.clone();
                seen.sort_unstable();
                assert_eq!(seen, (0..n).collect::<Vec<_>>(), "a permutation: {a:?}");
                let best = all.iter().map(|p| total(&cost, p)).fold(f64::INFINITY, f64::min);
                assert!((total(&cost, &a) - best).abs() < 1e-9, "n {n}: {} vs {best} for {cost:?}", total(&cost, &a));
            }
        }
    }

    #[test]
    fn distances_between_points_pick_the_short_moves() {
        // Two points swapping sides would cross; the optimum keeps each on its side.
        let from: [(f64, f64); 2] = [(0.0, -1.0), (0.0, 1.0)];
        let to = [(1.0, 1.0), (1.0, -1.0)];
        let cost: Vec<Vec<f64>> =
            from.iter().map(|a| to.iter().map(|b| f64::hypot(a.0 - b.0, a.1 - b.1)).collect()).collect();
        assert_eq!(assign(&cost), vec![1, 0]);
        assert!(assign(&[]).is_empty());
    }
}
