//! mission/reconfigure.toml: five realistic vehicles take off in a line and change shape in
//! flight (line → wedge → ring). The Done-when line of issue 5, checked: each shape change is
//! settled (formation error ≤ 5 cm, against the slots being flown) within 3 s of its start, the
//! error stays ≤ 5 cm between changes (against the new shape), no two vehicles come closer than
//! the mission's minimum separation, and summary.json records the minimum distance.
//! `cargo test --test reconfigure -- --nocapture` prints the figures.

use std::process::Command;

use quadform::lockstep::{run, RunOptions};
use quadform::metrics::{formation_errors, min_pairwise_distance};
use quadform::mission::Mission;

const SETTLED_M: f64 = 0.05;

fn path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("mission").join("reconfigure.toml")
}

#[test]
fn every_shape_change_settles_within_3_s_and_keeps_its_distance() {
    let m = Mission::load(&path()).unwrap_or_else(|e| panic!("{e}"));
    let changes: Vec<_> = m.timeline.phases.iter().filter_map(|p| p.change.as_ref()).collect();
    assert_eq!(changes.iter().map(|c| c.shape.as_str()).collect::<Vec<_>>(), ["wedge", "ring"]);
    let r = run(&m, RunOptions::default(), &mut |_| {});
    assert!(r.diverged.is_none(), "diverged: {:?}", r.diverged);
    assert_eq!(r.timeline_events.len(), m.timeline.phases.len(), "every phase fired: {:?}", r.timeline_events);
    let end_s = r.ticks.last().map_or(0.0, |t| t.t_s);
    eprintln!("run ends at {end_s:.2} s (land phase); min_separation_m = {}", m.timeline.min_separation_m);

    let shape_events: Vec<_> =
        r.timeline_events.iter().filter(|e| m.timeline.phases[e.phase].change.is_some()).copied().collect();
    for (k, e) in shape_events.iter().enumerate() {
        let change = m.timeline.phases[e.phase].change.as_ref().map_or("?", |c| c.shape.as_str());
        let next_s = shape_events.get(k + 1).map_or(end_s, |n| n.t_s);
        let window: Vec<_> = r.ticks.iter().filter(|t| t.t_s >= e.t_s - 1e-9 && t.t_s < next_s - 1e-9).collect();
        let peak = window.iter().map(|t| t.formation_error_m).fold(0.0, f64::max);
        // Settled: the first tick after which the error stays ≤ 5 cm until the next change.
        let last_above = window.iter().rposition(|t| t.formation_error_m.is_nan() || t.formation_error_m > SETTLED_M);
        let settled_s = match last_above {
            None => e.t_s,
            Some(i) => window.get(i + 1).map_or(f64::INFINITY, |t| t.t_s),
        };
        let between = r
            .ticks
            .iter()
            .filter(|t| t.t_s >= e.transition_end_s && t.t_s < next_s - 1e-9)
            .map(|t| t.formation_error_m)
            .fold(0.0, f64::max);
        eprintln!(
            "→ {change:6} at {:6.2} s: transition {:.2} s, peak error {:.1} mm, settled after {:.2} s, max error until the next change {:.1} mm (slots no closer than {:.3} m)",
            e.t_s,
            e.transition_end_s - e.t_s,
            peak * 1e3,
            settled_s - e.t_s,
            between * 1e3,
            m.timeline.phases[e.phase].change.as_ref().map_or(f64::NAN, |c| c.closest_m),
        );
        // Stronger: when the vehicles are within 5 cm of the *new* shape's slots for good.
        let target = &m.timeline.phases[e.phase].change.as_ref().map_or_else(Vec::new, |c| c.blend.to.clone());
        let n = m.vehicle_count();
        let in_window: Vec<(f64, f64)> = r
            .samples
            .chunks(n)
            .filter(|c| c[0].t_s >= e.t_s && c[0].t_s < next_s - 1e-9)
            .map(|c| {
                let p: Vec<_> = c.iter().map(|s| s.state.position_m).collect();
                (c[0].t_s, formation_errors(&p, target, m.leader).0)
            })
            .collect();
        let reached_s = in_window
            .iter()
            .rposition(|(_, err)| err.is_nan() || *err > SETTLED_M)
            .map_or(e.t_s, |i| in_window.get(i + 1).map_or(f64::INFINITY, |x| x.0));
        eprintln!("  within 5 cm of the new {change} itself {:.2} s after the start", reached_s - e.t_s);
        assert!(reached_s - e.t_s <= 3.0, "{change}: the new shape reached only after {:.2} s", reached_s - e.t_s);
        assert!(settled_s - e.t_s <= 3.0, "{change}: settled only {:.2} s after its start", settled_s - e.t_s);
        assert!(between <= SETTLED_M, "{change}: {between} m between changes");
    }

    // At the end the vehicles hold the ring itself (not merely the slots they were told).
    let ring = &changes[1].blend.to;
    let positions: Vec<_> = r.final_states.iter().map(|s| s.position_m).collect();
    let (err, _) = formation_errors(&positions, ring, m.leader);
    eprintln!("final error against the ring: {:.1} mm", err * 1e3);
    assert!(err <= SETTLED_M, "{err}");

    // Separation over every recorded sample.
    let n = m.vehicle_count();
    let min = r
        .samples
        .chunks(n)
        .map(|c| min_pairwise_distance(&c.iter().map(|s| s.state.position_m).collect::<Vec<_>>()))
        .fold(f64::INFINITY, f64::min);
    eprintln!("min pairwise distance (in-process samples): {min:.3} m");
    assert!(min >= m.timeline.min_separation_m, "{min} m");
}

#[test]
fn summary_json_records_the_minimum_distance() {
    let m = Mission::load(&path()).unwrap_or_else(|e| panic!("{e}"));
    let dir = std::env::temp_dir().join(format!("quadform-reconfigure-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_quadform"))
        .args(["simulate", &path().display().to_string(), "--out", &dir.display().to_string()])
        .output()
        .unwrap_or_else(|e| panic!("cannot run quadform: {e}"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(dir.join("summary.json")).unwrap_or_else(|e| panic!("{e}"));
    let summary: serde_json::Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}"));
    let min = summary["min_pairwise_distance_m"].as_f64().unwrap_or(f64::NAN);
    eprintln!("summary.json min_pairwise_distance_m = {min:.3} m (min_separation_m = {})", m.timeline.min_separation_m);
    assert!(min.is_finite() && min >= m.timeline.min_separation_m, "{min}");
    // It is the minimum over the run: below the line's spacing the wedge and the ring brought.
    assert!(min < 2.0, "{min}");
    let _ = std::fs::remove_dir_all(&dir);
}
