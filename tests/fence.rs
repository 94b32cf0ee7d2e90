//! The geofence in flight (issue "Missions", `[limits] fence`): a leader trajectory that leaves
//! the fence is not followed out. The mission is validated with a trajectory inside the fence,
//! then its trajectory is widened (after validation, as a test only can) so that the leader's
//! reference leaves it; the lockstep run must keep every reference inside the fence and every
//! vehicle within a small overshoot of it, holding at the boundary.

use std::path::Path;

use quadform::control::Fence;
use quadform::lockstep::{run, RunOptions, RunResult};
use quadform::mission::Mission;
use quadform::trajectory::Trajectory;

/// How far past the fence a vehicle may overshoot while its reference stops at the boundary, m.
const OVERSHOOT_TOLERANCE_M: f64 = 0.3;

/// The paper's mission with a box fence that its own 1 m circle (and the slots) fit in, x ≥ −2.
fn fenced_paper() -> (Mission, Fence) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("mission").join("paper.toml");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{e}"));
    let text = format!("{text}\n[limits]\nfence = {{ kind = \"box\", min_m = [-2, -3, -3], max_m = [3, 3, 6] }}\n");
    let mut m = Mission::parse(&text, "paper+fence").unwrap_or_else(|e| panic!("{e}"));
    let fence = m.limits.fence.unwrap_or_else(|| panic!("the fence was read"));
    // Now the leader flies a 2.5 m circle: x reaches −2.5 (its slot-mates −3), 0.5 m past the fence.
    match &mut m.trajectory {
        Trajectory::Circle { radius_m, .. } => *radius_m = 2.5,
        other => panic!("paper.toml flies a circle, not {other:?}"),
    }
    (m, fence)
}

fn fly(m: &Mission) -> RunResult {
    let r = run(m, RunOptions::default(), &mut |_| {});
    assert!(r.diverged.is_none(), "diverged: {:?}", r.diverged);
    r
}

/// How far outside the fence the run went (≤ 0 when inside), and the worst reference.
fn excursions(r: &RunResult, fence: &Fence) -> (f64, f64) {
    let out = r.samples.iter().map(|s| -fence.margin(&s.state.position_m)).fold(f64::NEG_INFINITY, f64::max);
    let reference = r.samples.iter().map(|s| -fence.margin(&s.reference_m)).fold(f64::NEG_INFINITY, f64::max);
    (out, reference)
}

#[test]
fn a_leader_trajectory_leaving_the_fence_is_held_at_the_boundary() {
    let (m, fence) = fenced_paper();
    let r = fly(&m);
    let (out, reference) = excursions(&r, &fence);
    println!("largest excursion past the fence: {out:.4} m; largest reference excursion {reference:.2e} m");
    assert!(reference <= 1e-12, "a reference left the fence by {reference} m");
    assert!(out <= OVERSHOOT_TOLERANCE_M, "a vehicle went {out:.3} m past the fence");
    // Holding: at t = 7 s the leader's trajectory is at x = −2.5; its reference is held at the
    // fence (x = −2) and so is it, within the overshoot; the others are inside or at the fence.
    let at_7: Vec<_> = r.samples.iter().filter(|s| (s.t_s - 7.0).abs() < 1e-9).collect();
    assert_eq!(at_7.len(), m.vehicle_count());
    for s in at_7 {
        let x = s.state.position_m.x;
        println!("t = 7 s: vehicle {} at x = {x:.3}, reference x = {:.3}", s.index + 1, s.reference_m.x);
        if s.index == m.leader {
            assert_eq!(s.reference_m.x, -2.0, "the leader's reference is held at the fence");
            assert!((x + 2.0).abs() < OVERSHOOT_TOLERANCE_M, "the leader holds at the fence (x = −2), not at {x:.3}");
        }
        assert!(x >= -2.0 - OVERSHOOT_TOLERANCE_M, "vehicle {} at x = {x:.3}", s.index + 1);
    }
}

#[test]
fn without_the_fence_the_same_run_leaves_it() {
    // The control: the same widened trajectory with the fence taken off goes 0.5 m past it and more.
    let (mut m, fence) = fenced_paper();
    m.limits.fence = None;
    let (out, reference) = excursions(&fly(&m), &fence);
    assert!(reference > 0.9, "the references leave the box by {reference} m");
    assert!(out > 0.5, "the vehicles leave the box by {out} m");
}
