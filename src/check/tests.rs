//! The check report: its figures against what the missions say by construction.

use super::*;
use crate::lockstep::{run, RunOptions};

const PAPER: &str = include_str!("../../mission/paper.toml");
const REALISTIC: &str = include_str!("../../mission/paper-realistic.toml");

fn mission(text: &str) -> Mission {
    Mission::parse(text, "m.toml").unwrap_or_else(|e| panic!("{e}"))
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn the_papers_mission_is_summarised_from_its_file() {
    let r = Report::new(&mission(PAPER));
    assert_eq!((r.name.as_str(), r.vehicles, r.leader), ("paper", 5, 5));
    assert_eq!(r.ids, vec![1, 2, 3, 4, 5]);
    // Slots (0, ±0.5, 0), (±0.5, 0, 0) and the leader's 0: the closest two are 0.5 m apart.
    assert_eq!(r.slots.offsets, BoundingBox { min_m: [-0.5, -0.5, 0.0], max_m: [0.5, 0.5, 0.0] });
    assert!(close(r.slots.min_slot_distance_m, 0.5, 1e-12));
    assert_eq!(r.topology.kind, "complete");
    assert_eq!((r.topology.edges, r.topology.max_hops, r.topology.all_reachable), (20, 1, true));
    // A 1 m circle around (0, 0, 5) at π rad/s: speed π, centripetal acceleration π².
    let t = &r.trajectory;
    assert_eq!(t.kind, "circle");
    assert!(close(t.peak_speed_mps, std::f64::consts::PI, 1e-9));
    assert!(close(t.peak_accel_mps2, std::f64::consts::PI.powi(2), 1e-9));
    for k in 0..2 {
        assert!(close(t.extent.min_m[k], -1.0, 1e-4) && close(t.extent.max_m[k], 1.0, 1e-4), "{t:?}");
    }
    assert!(close(t.extent.min_m[2], 5.0, 1e-12) && close(t.extent.max_m[2], 5.0, 1e-12));
    assert_eq!(t.samples, 9501, "every control tick of 9.5 s at 1 kHz, both ends");
    assert_eq!(r.profile.kind, "ideal");
    assert_eq!((r.profile.thrust_max_n, r.profile.tilt_max_deg), (None, None));
    let realistic = Report::new(&mission(REALISTIC));
    assert!(realistic.profile.thrust_to_weight.is_some_and(|w| close(w, 2.5, 1e-12)));
    assert!(realistic.profile.tilt_max_deg.is_some_and(|d| close(d, 60.0, 1e-9)));
}

#[test]
fn a_chain_is_counted_in_links_and_hops() {
    let text = PAPER.replace(
        "topology = \"complete\"",
        "topology = \"edges\"\nedges = [[5, 1], [1, 2], [2, 3], [3, 4]]\nundirected = true",
    );
    let r = Report::new(&mission(&text));
    assert_eq!(r.topology.kind, "edges");
    assert_eq!(r.topology.edges, 8, "four undirected edges are eight links");
    assert_eq!(r.topology.max_hops, 4, "vehicle 4 is four links from the leader");
    assert!(r.topology.all_reachable && r.topology.unreachable.is_empty());
}

#[test]
fn a_fixed_leader_has_no_extent_and_no_speed() {
    let text = PAPER.replace(
        "kind = \"circle\"\ncenter_m = [0.0, 0.0, 5.0]\nradius_m = 1.0\nangular_rate_radps = 3.141592653589793\nphase_rad = 0.0",
        "kind = \"fixed\"\nposition_m = [1.0, 2.0, -3.0]",
    );
    let r = Report::new(&mission(&text));
    assert_eq!(r.trajectory.kind, "fixed");
    assert_eq!(r.trajectory.extent, BoundingBox { min_m: [1.0, 2.0, -3.0], max_m: [1.0, 2.0, -3.0] });
    assert_eq!((r.trajectory.peak_speed_mps, r.trajectory.peak_accel_mps2), (0.0, 0.0));
}

#[test]
fn ids_are_printed_as_ranges() {
    assert_eq!(id_ranges(&[1, 2, 3, 4, 5]), "1–5");
    assert_eq!(id_ranges(&[7, 1, 2, 4]), "1–2, 4, 7");
    assert_eq!(id_ranges(&[255, 254]), "254–255");
    assert_eq!(id_ranges(&[]), "");
}

#[test]
fn a_run_is_planned_to_fit_the_budget() {
    let m = mission(PAPER); // 5 vehicles, 9.5 s at 1 ms: 47 500 vehicle-steps
    let full = plan(&m, 100.0, 2.0);
    assert_eq!((full.duration_s, full.shortened), (9.5, false));
    assert_eq!(full.sample_rate_hz, 100.0, "the mission's own rate when the rows are few");
    // 1 µs per vehicle-step and 10 ms of budget: 10 000 vehicle-steps, 2 s of 5 vehicles.
    let short = plan(&m, 1000.0, 0.01);
    assert!(short.shortened);
    assert!(close(short.duration_s, 2.0, 1e-12), "{short:?}");
    // Never less than ten control periods, whatever the clock says.
    let tiny = plan(&m, 1e9, 1e-6);
    assert!(close(tiny.duration_s, 0.01, 1e-12), "{tiny:?}");
    assert_eq!(plan(&m, 1.0, f64::INFINITY).duration_s, 9.5);
}

#[test]
fn a_quick_run_reports_its_peaks_and_the_limits() {
    let mut m = mission(REALISTIC);
    m.duration_s = 0.5;
    let plan = RunPlan { duration_s: 0.5, shortened: true, sample_rate_hz: 100.0 };
    let mut result = run(&m, RunOptions::default(), &mut |_| {});
    let q = QuickRun::new(&m, &result, &plan, 0.1);
    let thrust = result.peaks.iter().map(|p| p.thrust_n).fold(0.0, f64::max);
    assert_eq!(q.peak_thrust_n, thrust);
    assert_eq!(result.peaks[q.peak_thrust_vehicle as usize - 1].thrust_n, thrust);
    assert!(q.within_limits && q.over_limits.is_empty() && q.diverged.is_none(), "{q:?}");
    assert!(q.min_pairwise_distance_m > 0.0 && q.min_pairwise_distance_m.is_finite());
    let mut report = Report::new(&m);
    report.quick_run = Some(q);
    assert!(report.passes());
    let text = report.text("m.toml");
    assert!(text.contains("the first 0.5 s of 0.5 s (shortened"), "{text}");
    assert!(text.contains("within limits: yes"), "{text}");

    // Vehicle 3 over its thrust limit, vehicle 4 diverged: both are reported.
    result.peaks[2].thrust_n = m.profile.thrust_max_n * 1.01;
    result.diverged = Some((3, 0.25));
    let q = QuickRun::new(&m, &result, &plan, 0.1);
    assert!(!q.within_limits);
    assert_eq!(q.over_limits, vec![3]);
    assert_eq!((q.peak_thrust_vehicle, q.diverged), (3, Some(Divergence { vehicle: 4, t_s: 0.25 })));
    report.quick_run = Some(q);
    assert!(!report.passes());
    let text = report.text("m.toml");
    assert!(text.contains("within limits: NO (vehicles 3)") && text.contains("DIVERGED: vehicle 4"), "{text}");
}

#[test]
fn the_json_names_every_part() {
    let m = mission(PAPER);
    let outcome = Outcome::valid("m.toml", Report::new(&m));
    let v = serde_json::to_value(&outcome).unwrap_or_default();
    assert_eq!(v["valid"], true);
    assert_eq!(v["report"]["leader"], 5);
    assert_eq!(v["report"]["topology"]["edges"], 20);
    assert_eq!(v["report"]["trajectory"]["kind"], "circle");
    assert!(v["report"]["quick_run"].is_null());
    assert_eq!(v["report"]["autopilot"]["stack"], "quadform");
    assert_eq!(v["report"]["autopilot"]["dialect"], "PX4");
    assert_eq!(v["report"]["autopilot"]["offboard_mode"], "OFFBOARD");
    let text = Report::new(&m).text("m.toml");
    assert!(text.contains("  autopilot   quadform (flown in the PX4 dialect: OFFBOARD, take-off offboard"), "{text}");
    let e = Mission::parse(&PAPER.replace("k2 = 10.0", "k2 = -1.0"), "m.toml").err();
    let Some(e) = e else { panic!("accepted k2 = -1") };
    let v = serde_json::to_value(Outcome::invalid("m.toml", &e)).unwrap_or_default();
    assert_eq!(v["valid"], false);
    assert_eq!(v["error"]["line"], e.line);
    assert!(v["error"]["message"].as_str().is_some_and(|s| s.contains("k2 must be positive")));
    assert!(v.get("report").is_none());
}
