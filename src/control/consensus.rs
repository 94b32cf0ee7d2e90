//! The consensus formation centre over a communication topology (the paper's eq. 21–23).
//!
//! Each follower `i` estimates the formation centre from what it hears: itself and its
//! neighbours `N_i`. The paper averages raw positions, which is only right when the
//! neighbours' offsets average to zero; the shape-independent form used here averages the
//! neighbours' own centre estimates `ξ_j − δ_j` (see docs/equations.md):
//! ```text
//! c_i = mean_{j ∈ {i} ∪ N_i} (ξ_j − δ_j),   ċ_i = mean_{j ∈ {i} ∪ N_i} (v_j − δ̇_j)
//! ```
//! On the complete graph every vehicle gets the same centre, eq. 23, and with the paper's
//! offsets (which sum to zero) it is the plain mean position.
//!
//! **The feed-forward loop.** The position law needs `c̈_i`, which is the mean of the
//! neighbours' accelerations — the very accelerations the law is about to command. With the
//! leader flown on its own trajectory this is a linear system that has one solution exactly
//! when every follower is reachable from the leader (the paper's connectivity assumption).
//! [`solve_centre_derivative`] solves it each tick: a closed form on the complete graph and
//! warm-started Gauss–Seidel on sparse graphs. Saturated vehicles enter with the
//! acceleration they will really get, so the feed-forward never asks for the impossible.

// Vehicles are indexed across several parallel arrays; index loops say so most plainly.
#![allow(clippy::needless_range_loop)]

use nalgebra::Vector3;

/// Who hears whom.
#[derive(Clone, Debug, PartialEq)]
pub enum Topology {
    /// Every vehicle hears every other (the paper's eq. 23).
    Complete,
    /// `neighbours[i]`: the vehicles whose state vehicle `i` receives (not `i` itself).
    Graph {
        /// Neighbour lists, by vehicle index.
        neighbours: Vec<Vec<usize>>,
    },
}

impl Topology {
    /// A topology from directed edges `(from, to)`: `to` hears `from`. Indices are 0-based.
    /// Duplicate edges and self-loops are dropped.
    pub fn from_edges(vehicle_count: usize, edges: &[(usize, usize)]) -> Self {
        let mut neighbours = vec![Vec::new(); vehicle_count];
        for &(from, to) in edges {
            if from != to && from < vehicle_count && to < vehicle_count && !neighbours[to].contains(&from) {
                neighbours[to].push(from);
            }
        }
        for n in &mut neighbours {
            n.sort_unstable();
        }
        Topology::Graph { neighbours }
    }

    /// The followers that no chain of edges connects to the leader (they would not know
    /// where the formation is). Empty when the topology satisfies the paper's assumption.
    pub fn unreachable_from(&self, leader: usize, vehicle_count: usize) -> Vec<usize> {
        let Topology::Graph { neighbours } = self else {
            return Vec::new();
        };
        // Information flows from j to i when j ∈ neighbours[i]; walk it forwards from the leader.
        let mut reached = vec![false; vehicle_count];
        let mut stack = vec![leader];
        if leader < vehicle_count {
            reached[leader] = true;
        }
        while let Some(j) = stack.pop() {
            for (i, n) in neighbours.iter().enumerate() {
                if !reached[i] && n.contains(&j) {
                    reached[i] = true;
                    stack.push(i);
                }
            }
        }
        (0..vehicle_count).filter(|&i| !reached[i]).collect()
    }
}

/// Eq. 21–23: each vehicle's centre estimate, the mean of `values` over itself and its
/// neighbours. `values[j]` is what vehicle `j` shares (`ξ_j − δ_j`, or `v_j − δ̇_j`).
pub fn centre_estimates(topology: &Topology, values: &[Vector3<f64>], out: &mut [Vector3<f64>]) {
    match topology {
        Topology::Complete => {
            let mean = mean(values);
            out.iter_mut().for_each(|o| *o = mean);
        }
        Topology::Graph { neighbours } => {
            for (i, o) in out.iter_mut().enumerate() {
                let mut sum = values[i];
                for &j in &neighbours[i] {
                    sum += values[j];
                }
                *o = sum / (neighbours[i].len() + 1) as f64;
            }
        }
    }
}

fn mean(values: &[Vector3<f64>]) -> Vector3<f64> {
    let sum = values.iter().fold(Vector3::zeros(), |acc, v| acc + v);
    sum / values.len().max(1) as f64
}

/// What a follower contributes to its neighbours' centre derivative, as a function of its
/// own centre derivative `x`: `x + c` while its command is feasible, a fixed value once
/// it is limited.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Contribution {
    /// `y = x + c`.
    Linear(Vector3<f64>),
    /// `y = value`, whatever `x`.
    Fixed(Vector3<f64>),
}

impl Contribution {
    #[inline]
    fn value(&self, x: &Vector3<f64>) -> Vector3<f64> {
        match self {
            Contribution::Linear(c) => x + c,
            Contribution::Fixed(v) => *v,
        }
    }
}

/// Iteration limits of [`solve_centre_derivative`].
const TOLERANCE: f64 = 1e-10;
const MAX_ITERATIONS: usize = 200;

/// Solve the feed-forward loop for one derivative order (acceleration or jerk):
/// ```text
/// x_i = mean_{j ∈ {i} ∪ N_i} y_j,   y_j = contribution(j, x_j) for followers, y_L = leader_value
/// ```
/// `x` holds the previous tick's solution on entry (warm start) and the new one on return;
/// the leader's entry is set to `leader_value`. Returns the number of iterations used.
pub fn solve_centre_derivative<F>(
    topology: &Topology,
    leader: usize,
    leader_value: Vector3<f64>,
    contribution: F,
    x: &mut [Vector3<f64>],
    y: &mut [Vector3<f64>],
) -> usize
where
    F: Fn(usize, &Vector3<f64>) -> Contribution,
{
    let n = x.len();
    match topology {
        Topology::Complete => {
            // Every follower shares one centre: x = (Σ y_j(x) + y_L) / N, solved with an
            // active set (linear contributors move with x, limited ones do not).
            let mut xc = if leader == 0 && n > 1 { x[1] } else { x[0] };
            let mut iterations = 0;
            while iterations < MAX_ITERATIONS.min(20) {
                iterations += 1;
                let mut linear_sum = Vector3::zeros();
                let mut linear_count = 0usize;
                let mut fixed_sum = leader_value;
                for j in (0..n).filter(|&j| j != leader) {
                    match contribution(j, &xc) {
                        Contribution::Linear(c) => {
                            linear_sum += c;
                            linear_count += 1;
                        }
                        Contribution::Fixed(v) => fixed_sum += v,
                    }
                }
                let next = (linear_sum + fixed_sum) / (n - linear_count).max(1) as f64;
                let done = (next - xc).norm() <= TOLERANCE * (1.0 + next.norm());
                xc = next;
                if done {
                    break;
                }
            }
            for (j, xj) in x.iter_mut().enumerate() {
                *xj = if j == leader { leader_value } else { xc };
            }
            for j in 0..n {
                y[j] = if j == leader { leader_value } else { contribution(j, &xc).value(&xc) };
            }
            iterations
        }
        Topology::Graph { neighbours } => {
            x[leader] = leader_value;
            for j in 0..n {
                y[j] = if j == leader { leader_value } else { contribution(j, &x[j]).value(&x[j]) };
            }
            for sweep in 1..=MAX_ITERATIONS {
                let mut largest_change: f64 = 0.0;
                let mut largest_value: f64 = 0.0;
                for i in (0..n).filter(|&i| i != leader) {
                    let heard = &neighbours[i];
                    if heard.is_empty() {
                        continue; // cut off: nothing to follow (refused by mission validation)
                    }
                    let others = heard.iter().fold(Vector3::zeros(), |acc, &j| acc + y[j]);
                    let count = (heard.len() + 1) as f64;
                    let mut xi = x[i];
                    // Local solve of x_i = (others + y_i(x_i)) / count.
                    for _ in 0..4 {
                        let next = match contribution(i, &xi) {
                            Contribution::Linear(c) => (others + c) / (count - 1.0),
                            Contribution::Fixed(v) => (others + v) / count,
                        };
                        let settled = (next - xi).norm() <= TOLERANCE * (1.0 + next.norm());
                        xi = next;
                        if settled {
                            break;
                        }
                    }
                    largest_change = largest_change.max((xi - x[i]).norm());
                    largest_value = largest_value.max(xi.norm());
                    x[i] = xi;
                    y[i] = contribution(i, &xi).value(&xi);
                }
                if largest_change <= TOLERANCE * (1.0 + largest_value) {
                    return sweep;
                }
            }
            MAX_ITERATIONS
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    #[test]
    fn complete_graph_centre_is_eq_23() {
        let pos = [v(0.8, 1.5, 0.0), v(-1.5, 0.9, -2.0), v(-0.4, -0.5, -1.5), v(1.0, -1.2, 0.0), v(1.0, 0.0, 5.0)];
        let mut out = [Vector3::zeros(); 5];
        centre_estimates(&Topology::Complete, &pos, &mut out);
        let eq23 = pos.iter().sum::<Vector3<f64>>() / 5.0;
        for o in out {
            assert!((o - eq23).norm() < 1e-15);
        }
        // The explicit complete graph gives the same.
        let edges: Vec<_> = (0..5).flat_map(|a| (0..5).map(move |b| (a, b))).collect();
        let mut out2 = [Vector3::zeros(); 5];
        centre_estimates(&Topology::from_edges(5, &edges), &pos, &mut out2);
        for o in out2 {
            assert!((o - eq23).norm() < 1e-15);
        }
    }

    #[test]
    fn sparse_topology_uses_only_what_is_heard() {
        // Chain leader 0 → 1 → 2: vehicle 2 never hears the leader.
        let t = Topology::from_edges(3, &[(0, 1), (1, 2)]);
        let vals = [v(10.0, 0.0, 0.0), v(2.0, 0.0, 0.0), v(-4.0, 0.0, 0.0)];
        let mut out = [Vector3::zeros(); 3];
        centre_estimates(&t, &vals, &mut out);
        assert_eq!(out[1], v(6.0, 0.0, 0.0));
        assert_eq!(out[2], v(-1.0, 0.0, 0.0));
        assert_eq!(out[0], vals[0]);
        // Changing the leader's value does not reach vehicle 2 in one step.
        let vals2 = [v(100.0, 0.0, 0.0), vals[1], vals[2]];
        let mut out3 = [Vector3::zeros(); 3];
        centre_estimates(&t, &vals2, &mut out3);
        assert_eq!(out3[2], out[2]);
        assert_ne!(out3[1], out[1]);
    }

    #[test]
    fn reachability_names_the_cut_off_vehicles() {
        let t = Topology::from_edges(5, &[(0, 1), (1, 2), (3, 4), (4, 3)]);
        assert_eq!(t.unreachable_from(0, 5), vec![3, 4]);
        assert!(Topology::Complete.unreachable_from(0, 5).is_empty());
        let ring = Topology::from_edges(4, &[(0, 1), (1, 2), (2, 3), (3, 0)]);
        assert!(ring.unreachable_from(2, 4).is_empty());
    }

    /// The solved feed-forward satisfies its defining equations, on the complete graph
    /// (closed form) and on a sparse graph (Gauss–Seidel), and both agree with a dense solve.
    #[test]
    fn feedforward_solves_the_loop() {
        let f = [v(0.0, 0.0, 0.0), v(1.0, -2.0, 3.0), v(-0.5, 0.5, 0.0), v(2.0, 1.0, -1.0)];
        let lead = v(0.3, 0.2, -0.1);
        let contribution = |j: usize, _: &Vector3<f64>| Contribution::Linear(f[j]);
        for topology in [Topology::Complete, Topology::from_edges(4, &[(0, 1), (1, 2), (2, 1), (2, 3), (3, 1)])] {
            let mut x = [Vector3::zeros(); 4];
            let mut y = [Vector3::zeros(); 4];
            solve_centre_derivative(&topology, 0, lead, contribution, &mut x, &mut y);
            let heard = |i: usize| -> Vec<usize> {
                match &topology {
                    Topology::Complete => (0..4).collect(),
                    Topology::Graph { neighbours } => std::iter::once(i).chain(neighbours[i].iter().copied()).collect(),
                }
            };
            for i in 1..4 {
                let ys: Vec<_> = heard(i).iter().map(|&j| if j == 0 { lead } else { x[j] + f[j] }).collect();
                let rhs = ys.iter().sum::<Vector3<f64>>() / ys.len() as f64;
                assert!((x[i] - rhs).norm() < 1e-8, "{topology:?} vehicle {i}: {:?} vs {rhs:?}", x[i]);
            }
        }
        // Complete graph closed form: c̈ = Σ f + a_L.
        let mut x = [Vector3::zeros(); 4];
        let mut y = [Vector3::zeros(); 4];
        solve_centre_derivative(&Topology::Complete, 0, lead, contribution, &mut x, &mut y);
        assert!((x[1] - (f.iter().sum::<Vector3<f64>>() + lead)).norm() < 1e-12);
    }

    #[test]
    fn limited_vehicles_enter_with_what_they_can_do() {
        // Vehicle 2 is limited to a fixed contribution: the others' centre follows from it.
        let lead = v(1.0, 0.0, 0.0);
        let contribution = |j: usize, _: &Vector3<f64>| {
            if j == 2 {
                Contribution::Fixed(v(0.0, 5.0, 0.0))
            } else {
                Contribution::Linear(Vector3::zeros())
            }
        };
        let mut x = [Vector3::zeros(); 3];
        let mut y = [Vector3::zeros(); 3];
        solve_centre_derivative(&Topology::Complete, 0, lead, contribution, &mut x, &mut y);
        // x = (x + 0 + 5ŷ + lead) / 3  →  x = (5ŷ + lead) / 2
        assert!((x[1] - v(0.5, 2.5, 0.0)).norm() < 1e-12);
    }
}
