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
//!
//! **Vehicles that leave.** A vehicle whose telemetry went stale is [`Membership::Absent`]:
//! the graph used is the mission's with every edge to or from it removed
//! ([`Topology::reduced`]), so nobody hears it and its value is never read. A follower that
//! the reduced graph no longer connects to the leader is [`Membership::CutOff`]: it still
//! averages what it hears, but the feed-forward loop has no solution for it, so its centre
//! derivative is held at zero. The `_among` functions take the memberships and filter edges on
//! the fly, so a tick still allocates nothing; the plain functions are the all-present case.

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
    /// Whether vehicle `i` receives vehicle `j`'s state (`j` ≠ `i`).
    pub fn hears(&self, i: usize, j: usize) -> bool {
        match self {
            Topology::Complete => i != j,
            Topology::Graph { neighbours } => neighbours.get(i).is_some_and(|n| n.contains(&j)),
        }
    }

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
        // Information flows from j to i when j ∈ neighbours[i]; walk it forwards from the leader,
        // over the listeners of each vehicle (built once: O(edges), not O(N · edges)).
        let listeners = listeners_of(neighbours, vehicle_count);
        let mut reached = vec![false; vehicle_count];
        let mut stack = vec![leader];
        if leader < vehicle_count {
            reached[leader] = true;
        }
        while let Some(j) = stack.pop() {
            for &i in listeners.get(j).map_or(&[][..], Vec::as_slice) {
                if !reached[i] {
                    reached[i] = true;
                    stack.push(i);
                }
            }
        }
        (0..vehicle_count).filter(|&i| !reached[i]).collect()
    }

    /// The topology with every edge to or from a vehicle that is not `heard` removed (an
    /// explicit graph, also for [`Topology::Complete`]). `heard[i]` false: vehicle `i` is gone.
    /// A vehicle beyond `heard`'s length counts as heard. This is the definition the `_among`
    /// functions implement without building it.
    pub fn reduced(&self, heard: &[bool]) -> Topology {
        let is_heard = |i: usize| heard.get(i).copied().unwrap_or(true);
        let neighbours = match self {
            Topology::Complete => (0..heard.len())
                .map(|i| {
                    if is_heard(i) {
                        (0..heard.len()).filter(|&j| j != i && is_heard(j)).collect()
                    } else {
                        Vec::new()
                    }
                })
                .collect(),
            Topology::Graph { neighbours } => neighbours
                .iter()
                .enumerate()
                .map(
                    |(i, n)| {
                        if is_heard(i) {
                            n.iter().copied().filter(|&j| is_heard(j)).collect()
                        } else {
                            Vec::new()
                        }
                    },
                )
                .collect(),
        };
        Topology::Graph { neighbours }
    }

    /// The present followers that no chain of edges in the reduced graph connects to the
    /// leader: they no longer know where the formation is ("vehicle 4 lost; vehicles 5, 6 no
    /// longer hear the leader"). `present[i]` false: vehicle `i` has left. The leader counts as
    /// present whatever `present` says (a centralised commander flies a virtual leader in its
    /// place, see `FormationController::set_present`). Allocates; call it when presence changes.
    pub fn cut_off_from_leader(&self, leader: usize, present: &[bool]) -> Vec<usize> {
        let n = present.len();
        if matches!(self, Topology::Complete) {
            return Vec::new(); // every present follower hears the leader directly
        }
        let heard: Vec<bool> = (0..n).map(|i| i == leader || present[i]).collect();
        self.reduced(&heard).unreachable_from(leader, n).into_iter().filter(|&i| heard[i]).collect()
    }

    /// Each vehicle's [`Membership`] once the vehicles with `present[i]` false have left, into
    /// `out` (one per vehicle). The leader is always [`Membership::Joined`] (real or virtual).
    /// Allocates (through [`Topology::cut_off_from_leader`]); call it when presence changes.
    pub fn memberships(&self, leader: usize, present: &[bool], out: &mut [Membership]) {
        for (i, m) in out.iter_mut().enumerate() {
            *m = if i == leader || present.get(i).copied().unwrap_or(false) {
                Membership::Joined
            } else {
                Membership::Absent
            };
        }
        for i in self.cut_off_from_leader(leader, present) {
            if let Some(m) = out.get_mut(i) {
                *m = Membership::CutOff;
            }
        }
    }
}

/// `listeners[j]`: the vehicles `i < vehicle_count` that hear `j` (`j ∈ neighbours[i]`), in
/// increasing `i`: the graph walked the way information flows.
pub fn listeners_of(neighbours: &[Vec<usize>], vehicle_count: usize) -> Vec<Vec<usize>> {
    let mut listeners = vec![Vec::new(); vehicle_count];
    for (i, heard) in neighbours.iter().enumerate().take(vehicle_count) {
        for &j in heard {
            if let Some(l) = listeners.get_mut(j) {
                l.push(i);
            }
        }
    }
    listeners
}

/// How a vehicle takes part in the consensus this tick.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Membership {
    /// Heard, and connected to the leader through the (reduced) graph.
    #[default]
    Joined,
    /// Heard, but no chain of edges from the leader reaches it: it averages what it hears
    /// (only itself when it hears nobody, so it holds its own centre estimate) and its centre
    /// derivative is held at zero (the feed-forward loop has no solution there).
    CutOff,
    /// Gone: its value is never read and nobody hears it.
    Absent,
}

impl Membership {
    /// True unless the vehicle is [`Membership::Absent`].
    #[inline]
    pub fn heard(self) -> bool {
        self != Membership::Absent
    }
}

/// Eq. 21–23: each vehicle's centre estimate, the mean of `values` over itself and its
/// neighbours. `values[j]` is what vehicle `j` shares (`ξ_j − δ_j`, or `v_j − δ̇_j`).
///
/// A vehicle that hears nobody gets its own value: it holds its own centre estimate.
pub fn centre_estimates(topology: &Topology, values: &[Vector3<f64>], out: &mut [Vector3<f64>]) {
    centre_estimates_among(topology, &[], values, out);
}

/// [`centre_estimates`] once some vehicles have left: the mean over itself and its heard
/// neighbours (the reduced graph of [`Topology::reduced`]). An absent vehicle's value is never
/// read; its own entry of `out` is set to its value (nobody should use it). A vehicle beyond
/// `membership`'s length is heard (so `&[]` is everyone present: the common case, which skips
/// the membership checks).
#[inline]
pub fn centre_estimates_among(
    topology: &Topology,
    membership: &[Membership],
    values: &[Vector3<f64>],
    out: &mut [Vector3<f64>],
) {
    if membership.is_empty() {
        means(topology, |_| true, values, out);
    } else {
        means(topology, |j| role_in(membership, j).heard(), values, out);
    }
}

/// `membership[j]`, [`Membership::Joined`] beyond its end.
#[inline]
fn role_in(membership: &[Membership], j: usize) -> Membership {
    membership.get(j).copied().unwrap_or_default()
}

/// The means of [`centre_estimates_among`], for whom `heard` says (a closure, so that the
/// everyone-present case compiles without the checks; each case its own function).
fn means(topology: &Topology, heard: impl Fn(usize) -> bool, values: &[Vector3<f64>], out: &mut [Vector3<f64>]) {
    match topology {
        Topology::Complete => {
            let mut sum = Vector3::zeros();
            let mut count = 0usize;
            for (j, v) in values.iter().enumerate() {
                if heard(j) {
                    sum += v;
                    count += 1;
                }
            }
            let mean = sum / count.max(1) as f64;
            for (i, o) in out.iter_mut().enumerate() {
                *o = if heard(i) { mean } else { values[i] };
            }
        }
        Topology::Graph { neighbours } => {
            for (i, o) in out.iter_mut().enumerate() {
                if !heard(i) {
                    *o = values[i];
                    continue;
                }
                let mut sum = values[i];
                let mut count = 1usize;
                for &j in &neighbours[i] {
                    if heard(j) {
                        sum += values[j];
                        count += 1;
                    }
                }
                *o = sum / count as f64;
            }
        }
    }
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

/// Vehicles per rayon task in [`solve_centre_derivative_pooled`].
const POOL_TASK: usize = 256;

/// Iteration limits of [`solve_centre_derivative`].
const TOLERANCE: f64 = 1e-10;
const MAX_ITERATIONS: usize = 200;

/// Solve the feed-forward loop for one derivative order (acceleration or jerk):
/// ```text
/// x_i = mean_{j ∈ {i} ∪ N_i} y_j,   y_j = contribution(j, x_j) for followers, y_L = leader_value
/// ```
/// `x` holds the previous tick's solution on entry (warm start) and the new one on return;
/// the leader's entry is set to `leader_value`. Returns the number of iterations used.
/// A follower that hears nobody is left at its warm start (mission validation refuses such a
/// topology; once vehicles leave, [`solve_centre_derivative_among`] holds it at zero).
pub fn solve_centre_derivative<F>(
    topology: &Topology,
    leader: usize,
    leader_value: Vector3<f64>,
    contribution: F,
    x: &mut [Vector3<f64>],
    y: &mut [Vector3<f64>],
) -> usize
where
    F: Fn(usize, &Vector3<f64>) -> Contribution + Sync,
{
    solve_centre_derivative_among(topology, &[], leader, leader_value, contribution, x, y)
}

/// [`solve_centre_derivative`] once some vehicles have left, on the reduced graph:
/// an [`Membership::Absent`] vehicle is never heard and `contribution` is never called for it
/// (its `x` and `y` are set to zero); a [`Membership::CutOff`] follower's `x` is held at zero
/// and it enters its neighbours' sums with `contribution(j, 0)`. The leader always enters with
/// `leader_value`, whatever its membership (a virtual leader when it is gone). A vehicle beyond
/// `membership`'s length is [`Membership::Joined`] (so `&[]` is everyone present: the common
/// case, which skips the membership checks).
pub fn solve_centre_derivative_among<F>(
    topology: &Topology,
    membership: &[Membership],
    leader: usize,
    leader_value: Vector3<f64>,
    contribution: F,
    x: &mut [Vector3<f64>],
    y: &mut [Vector3<f64>],
) -> usize
where
    F: Fn(usize, &Vector3<f64>) -> Contribution + Sync,
{
    solve_among(topology, membership, leader, leader_value, contribution, x, y, None)
}

/// [`solve_centre_derivative_among`], with `scratch` (one entry per vehicle) the complete
/// graph's contributions, the costly part of a limited formation's solve (each is a vehicle's
/// limits), evaluated on the current rayon pool and then summed on this thread in index order:
/// the same solution, bit for bit. Without `scratch`, or on a sparse graph (its Gauss–Seidel
/// sweep is sequential by nature), exactly [`solve_centre_derivative_among`].
#[allow(clippy::too_many_arguments)]
pub fn solve_centre_derivative_pooled<F>(
    topology: &Topology,
    membership: &[Membership],
    leader: usize,
    leader_value: Vector3<f64>,
    contribution: F,
    x: &mut [Vector3<f64>],
    y: &mut [Vector3<f64>],
    scratch: Option<&mut [Contribution]>,
) -> usize
where
    F: Fn(usize, &Vector3<f64>) -> Contribution + Sync,
{
    solve_among(topology, membership, leader, leader_value, contribution, x, y, scratch)
}

#[allow(clippy::too_many_arguments)]
#[inline]
fn solve_among<F>(
    topology: &Topology,
    membership: &[Membership],
    leader: usize,
    leader_value: Vector3<f64>,
    contribution: F,
    x: &mut [Vector3<f64>],
    y: &mut [Vector3<f64>],
    scratch: Option<&mut [Contribution]>,
) -> usize
where
    F: Fn(usize, &Vector3<f64>) -> Contribution + Sync,
{
    if membership.is_empty() {
        solve(topology, |_| Membership::Joined, leader, leader_value, contribution, x, y, scratch)
    } else {
        let role = |j: usize| if j == leader { Membership::Joined } else { role_in(membership, j) };
        solve(topology, role, leader, leader_value, contribution, x, y, scratch)
    }
}

/// The solve of [`solve_centre_derivative_among`], with each vehicle's part from `role` (the
/// leader's is [`Membership::Joined`]; a closure, so that the everyone-present case compiles
/// without the checks).
#[allow(clippy::too_many_arguments)]
#[inline]
fn solve<R, F>(
    topology: &Topology,
    role: R,
    leader: usize,
    leader_value: Vector3<f64>,
    contribution: F,
    x: &mut [Vector3<f64>],
    y: &mut [Vector3<f64>],
    mut scratch: Option<&mut [Contribution]>,
) -> usize
where
    R: Fn(usize) -> Membership + Sync,
    F: Fn(usize, &Vector3<f64>) -> Contribution + Sync,
{
    use rayon::prelude::*;
    let n = x.len();
    // Who is held, and at what: absent vehicles at zero (never read), cut-off ones at zero.
    for j in (0..n).filter(|&j| j != leader && role(j) != Membership::Joined) {
        x[j] = Vector3::zeros();
        y[j] = match role(j) {
            Membership::CutOff => contribution(j, &x[j]).value(&x[j]),
            _ => Vector3::zeros(),
        };
    }
    match topology {
        Topology::Complete => {
            // Every follower shares one centre: x = (Σ y_j(x) + y_L) / N, solved with an
            // active set (linear contributors move with x, limited ones do not).
            let warm = (0..n).find(|&j| j != leader && role(j) == Membership::Joined).unwrap_or(leader);
            let mut xc = x[warm];
            let heard_count = (0..n).filter(|&j| role(j).heard()).count();
            let mut iterations = 0;
            while iterations < MAX_ITERATIONS.min(20) {
                iterations += 1;
                let mut linear_sum = Vector3::zeros();
                let mut linear_count = 0usize;
                let mut fixed_sum = leader_value;
                if let Some(buffer) = scratch.as_deref_mut() {
                    let at = xc;
                    buffer.par_iter_mut().enumerate().with_min_len(POOL_TASK).for_each(|(j, c)| {
                        if j != leader && role(j) == Membership::Joined {
                            *c = contribution(j, &at);
                        }
                    });
                }
                let pooled = scratch.as_deref();
                for j in (0..n).filter(|&j| j != leader) {
                    match role(j) {
                        Membership::Joined => match pooled.map_or_else(|| contribution(j, &xc), |b| b[j]) {
                            Contribution::Linear(c) => {
                                linear_sum += c;
                                linear_count += 1;
                            }
                            Contribution::Fixed(v) => fixed_sum += v,
                        },
                        Membership::CutOff => fixed_sum += y[j],
                        Membership::Absent => {}
                    }
                }
                let next = (linear_sum + fixed_sum) / heard_count.saturating_sub(linear_count).max(1) as f64;
                let done = (next - xc).norm() <= TOLERANCE * (1.0 + next.norm());
                xc = next;
                if done {
                    break;
                }
            }
            let settle = |j: usize, xj: &mut Vector3<f64>, yj: &mut Vector3<f64>| {
                if j == leader {
                    *xj = leader_value;
                    *yj = leader_value;
                } else if role(j) == Membership::Joined {
                    *xj = xc;
                    *yj = contribution(j, &xc).value(&xc);
                }
            };
            if scratch.is_some() {
                x.par_iter_mut()
                    .zip(y.par_iter_mut())
                    .enumerate()
                    .with_min_len(POOL_TASK)
                    .for_each(|(j, (xj, yj))| settle(j, xj, yj));
            } else {
                for (j, (xj, yj)) in x.iter_mut().zip(y.iter_mut()).enumerate() {
                    settle(j, xj, yj);
                }
            }
            iterations
        }
        Topology::Graph { neighbours } => {
            x[leader] = leader_value;
            for j in 0..n {
                if j == leader {
                    y[j] = leader_value;
                } else if role(j) == Membership::Joined {
                    y[j] = contribution(j, &x[j]).value(&x[j]);
                }
            }
            for sweep in 1..=MAX_ITERATIONS {
                let mut largest_change: f64 = 0.0;
                let mut largest_value: f64 = 0.0;
                for i in (0..n).filter(|&i| i != leader && role(i) == Membership::Joined) {
                    let mut others = Vector3::zeros();
                    let mut heard = 0usize;
                    for &j in &neighbours[i] {
                        if role(j).heard() {
                            others += y[j];
                            heard += 1;
                        }
                    }
                    if heard == 0 {
                        continue; // cut off: nothing to follow (refused by mission validation)
                    }
                    let count = (heard + 1) as f64;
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

    /// The `_among` functions are the plain ones on the reduced graph, for every heard vehicle;
    /// an absent vehicle's contribution is never asked for.
    #[test]
    fn leaving_vehicles_reduce_the_graph() {
        let vals = [v(1.0, 2.0, 3.0), v(-4.0, 0.5, 1.0), v(f64::NAN, 0.0, 0.0), v(2.0, -2.0, 0.0), v(0.0, 7.0, -1.0)];
        let present = [true, true, false, true, true];
        let f = [v(0.0, 0.0, 0.0), v(1.0, -2.0, 3.0), v(f64::NAN, 0.0, 0.0), v(2.0, 1.0, -1.0), v(0.5, 0.5, 0.5)];
        let lead = v(0.3, 0.2, -0.1);
        let sparse = Topology::from_edges(5, &[(0, 1), (1, 2), (2, 3), (0, 3), (3, 4), (4, 1), (1, 3)]);
        for topology in [Topology::Complete, sparse] {
            let mut membership = [Membership::Joined; 5];
            topology.memberships(0, &present, &mut membership);
            assert_eq!(membership[2], Membership::Absent);
            let reduced = topology.reduced(&present);
            let (mut a, mut b) = ([Vector3::zeros(); 5], [Vector3::zeros(); 5]);
            centre_estimates_among(&topology, &membership, &vals, &mut a);
            centre_estimates(&reduced, &vals, &mut b);
            for i in [0, 1, 3, 4] {
                assert!((a[i] - b[i]).norm() < 1e-12 && a[i].iter().all(|c| c.is_finite()), "{topology:?} {i}");
            }
            let contribution = |j: usize, _: &Vector3<f64>| {
                assert_ne!(j, 2, "the gone vehicle's contribution was asked for");
                Contribution::Linear(f[j])
            };
            let (mut xa, mut ya) = ([Vector3::zeros(); 5], [Vector3::zeros(); 5]);
            solve_centre_derivative_among(&topology, &membership, 0, lead, contribution, &mut xa, &mut ya);
            let (mut xb, mut yb) = ([Vector3::zeros(); 5], [Vector3::zeros(); 5]);
            let on_reduced =
                |j: usize, _: &Vector3<f64>| Contribution::Linear(if j == 2 { Vector3::zeros() } else { f[j] });
            solve_centre_derivative(&reduced, 0, lead, on_reduced, &mut xb, &mut yb);
            for i in [0, 1, 3, 4] {
                assert!((xa[i] - xb[i]).norm() < 1e-8, "{topology:?} {i}: {:?} vs {:?}", xa[i], xb[i]);
            }
            assert_eq!(xa[2], Vector3::zeros());
        }
    }

    /// A follower cut off from the leader holds its centre derivative at zero instead of
    /// keeping a stale warm start, and still enters what the others hear with what it does.
    #[test]
    fn cut_off_followers_hold_a_zero_centre_derivative() {
        // 0 → 1, 2 ↔ 3, 3 → 1: with everyone present 2 and 3 are cut off (a directed graph).
        let t = Topology::from_edges(4, &[(0, 1), (2, 3), (3, 2), (3, 1)]);
        let mut membership = [Membership::Joined; 4];
        t.memberships(0, &[true; 4], &mut membership);
        assert_eq!(membership, [Membership::Joined, Membership::Joined, Membership::CutOff, Membership::CutOff]);
        assert_eq!(t.cut_off_from_leader(0, &[true; 4]), vec![2, 3]);
        let f = [v(0.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(0.0, 1.0, 0.0), v(0.0, 0.0, 1.0)];
        let contribution = |j: usize, _: &Vector3<f64>| Contribution::Linear(f[j]);
        let mut x = [v(9.0, 9.0, 9.0); 4];
        let mut y = [Vector3::zeros(); 4];
        let lead = v(3.0, 0.0, 0.0);
        solve_centre_derivative_among(&t, &membership, 0, lead, contribution, &mut x, &mut y);
        assert_eq!(x[2], Vector3::zeros());
        assert_eq!(x[3], Vector3::zeros());
        // Vehicle 1 hears 0 and 3: x1 = (lead + (x1 + f1) + f3) / 3.
        assert!((x[1] - (lead + f[1] + f[3]) / 2.0).norm() < 1e-9, "{:?}", x[1]);
        // Nobody left to hear: a follower holds its own estimate.
        let mut out = [Vector3::zeros(); 2];
        let alone = Topology::from_edges(2, &[]);
        centre_estimates(&alone, &[v(1.0, 0.0, 0.0), v(5.0, 6.0, 7.0)], &mut out);
        assert_eq!(out[1], v(5.0, 6.0, 7.0));
    }

    /// A little deterministic generator for the tests below.
    fn lcg(state: &mut u64) -> f64 {
        *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }

    /// The means over neighbour lists (O(edges)) and the complete graph's from one sum (O(N))
    /// are the naive mean over every pair that hears: on a ring, a random sparse graph with
    /// vehicles gone, and the complete graph against its N² explicit edges.
    #[test]
    fn the_fast_means_are_the_naive_ones() {
        let n = 300;
        let mut seed = 7;
        let values: Vec<_> = (0..n).map(|_| v(lcg(&mut seed) * 40.0, lcg(&mut seed) * 40.0, lcg(&mut seed))).collect();
        let ring: Vec<_> = (0..n).flat_map(|i| [(i, (i + 1) % n), ((i + 1) % n, i)]).collect();
        let random: Vec<_> = (0..4 * n)
            .map(|_| {
                (((lcg(&mut seed) + 0.5) * n as f64) as usize % n, ((lcg(&mut seed) + 0.5) * n as f64) as usize % n)
            })
            .collect();
        let all: Vec<_> = (0..n).flat_map(|a| (0..n).map(move |b| (a, b))).collect();
        let present: Vec<bool> = (0..n).map(|i| i % 17 != 5).collect();
        for (topology, edges) in [
            (Topology::from_edges(n, &ring), ring.clone()),
            (Topology::from_edges(n, &random), random.clone()),
            (Topology::Complete, all.clone()),
        ] {
            for mask in [vec![true; n], present.clone()] {
                let mut membership = vec![Membership::Joined; n];
                topology.memberships(0, &mask, &mut membership);
                let mut fast = vec![Vector3::zeros(); n];
                centre_estimates_among(&topology, &membership, &values, &mut fast);
                for i in (0..n).filter(|&i| mask[i] || i == 0) {
                    // Naive: i itself and every heard j with an edge (j, i), once each.
                    let mut heard: Vec<usize> = edges
                        .iter()
                        .filter(|&&(from, to)| to == i && from != i && mask[from])
                        .map(|&(from, _)| from)
                        .collect();
                    heard.sort_unstable();
                    heard.dedup();
                    let naive =
                        (values[i] + heard.iter().map(|&j| values[j]).sum::<Vector3<f64>>()) / (heard.len() + 1) as f64;
                    assert!(
                        (fast[i] - naive).norm() <= 1e-12 * (1.0 + naive.norm()),
                        "{i}: {:?} vs {naive:?}",
                        fast[i]
                    );
                }
            }
        }
    }

    /// The feed-forward solve on the complete graph (closed form, O(N) a pass) is the solve on
    /// its N² explicit edges, limited vehicles and all; on a sparse graph its answer satisfies
    /// the naive equations x_i = mean over i and its neighbours of y_j.
    #[test]
    fn the_fast_feedforward_is_the_naive_one() {
        let n = 120;
        let mut seed = 11;
        let f: Vec<_> = (0..n).map(|_| v(lcg(&mut seed), lcg(&mut seed), lcg(&mut seed))).collect();
        let lead = v(0.3, -0.2, 0.1);
        let contribution = |j: usize, x: &Vector3<f64>| {
            if j % 9 == 4 {
                Contribution::Fixed(v(0.5, 0.0, 0.0))
            } else if x.norm() > 50.0 {
                Contribution::Fixed(Vector3::zeros())
            } else {
                Contribution::Linear(f[j])
            }
        };
        let all: Vec<_> = (0..n).flat_map(|a| (0..n).map(move |b| (a, b))).collect();
        let (mut xa, mut ya) = (vec![Vector3::zeros(); n], vec![Vector3::zeros(); n]);
        solve_centre_derivative(&Topology::Complete, 0, lead, contribution, &mut xa, &mut ya);
        let (mut xb, mut yb) = (vec![Vector3::zeros(); n], vec![Vector3::zeros(); n]);
        solve_centre_derivative(&Topology::from_edges(n, &all), 0, lead, contribution, &mut xb, &mut yb);
        for i in 1..n {
            assert!((xa[i] - xb[i]).norm() < 1e-8, "{i}: {:?} vs {:?}", xa[i], xb[i]);
        }
        let ring: Vec<_> = (0..n).flat_map(|i| [(i, (i + 1) % n), ((i + 1) % n, i), (0, i)]).collect();
        let t = Topology::from_edges(n, &ring);
        let (mut x, mut y) = (vec![Vector3::zeros(); n], vec![Vector3::zeros(); n]);
        solve_centre_derivative(&t, 0, lead, contribution, &mut x, &mut y);
        let Topology::Graph { neighbours } = &t else { return };
        for i in 1..n {
            let y_of = |j: usize| if j == 0 { lead } else { contribution(j, &x[j]).value(&x[j]) };
            let naive = (y_of(i) + neighbours[i].iter().map(|&j| y_of(j)).sum::<Vector3<f64>>())
                / (neighbours[i].len() + 1) as f64;
            assert!((x[i] - naive).norm() < 1e-8, "{i}: {:?} vs {naive:?}", x[i]);
        }
    }
}
