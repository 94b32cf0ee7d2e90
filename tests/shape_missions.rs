//! The shape missions shipped in mission/ fly their whole duration in lockstep: they form up,
//! hold their shape (also while it turns), and stay within every limit of their vehicles.

use quadform::lockstep::{run, RunOptions, RunResult};
use quadform::mission::Mission;

fn load(name: &str) -> Mission {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("mission").join(name);
    Mission::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn fly(m: &Mission) -> RunResult {
    let r = run(m, RunOptions { record_samples: false, ..RunOptions::default() }, &mut |_| {});
    assert!(r.diverged.is_none(), "{} diverged", m.name);
    r
}

#[track_caller]
fn within_limits(m: &Mission, r: &RunResult) {
    let p = &m.profile;
    for (i, pk) in r.peaks.iter().enumerate() {
        assert!(pk.thrust_n <= p.thrust_max_n + 1e-9, "{}: vehicle {} thrust {} N", m.name, i + 1, pk.thrust_n);
        assert!(pk.tilt_rad <= p.tilt_max_rad, "{}: vehicle {} tilt {}°", m.name, i + 1, pk.tilt_rad.to_degrees());
        for k in 0..3 {
            assert!(pk.body_rate_radps[k] <= p.body_rate_max_radps[k], "{}: vehicle {} rate axis {k}", m.name, i + 1);
            assert!(pk.torque_nm[k] <= p.torque_max_nm[k] + 1e-9, "{}: vehicle {} torque axis {k}", m.name, i + 1);
        }
    }
}

/// Every shape mission: formed to 5 cm by `formed_s` and held there to the end, within limits.
#[test]
fn every_shape_mission_forms_and_holds_its_shape_within_limits() {
    for (name, formed_s) in [
        ("shape-line.toml", 12.0),
        ("shape-column.toml", 1.0),
        ("shape-wedge.toml", 4.0),
        ("shape-diamond.toml", 5.0),
        // The leader feed-forward (as line and grid): the take-off climb spreads round the ring
        // through the positions alone; formed at 9.0 s (docs/separation.md, "Sweeps").
        ("shape-ring.toml", 10.0),
        // With the feedback's turn bounded (`feedback_turn_bound = "always"`) the grid's own
        // start forms at 6.5 s (13.5 s before, the leader held off a follower; docs/separation.md).
        ("shape-grid.toml", 8.0),
        ("swarm-20.toml", 1.0),
    ] {
        let m = load(name);
        assert!(!m.profile.is_ideal() && m.ground.is_some(), "{name}: realistic, from the ground");
        let r = fly(&m);
        within_limits(&m, &r);
        let late = r.max_error_since(formed_s);
        assert!(late <= 0.05, "{name}: largest formation error from t = {formed_s} s: {:.2} cm", late * 100.0);
    }
}

/// The wedge turns with the leader round the circle: once the circle is flown at its full rate
/// the formation error stays under 5 mm (the slots move at up to 1.3 m/s relative to the
/// leader, so a slot flown without its rates δ̇, δ̈ would lag by centimetres), and the slots
/// really turn: at the end they are not where they were at the start.
#[test]
fn the_turning_wedge_holds_its_shape_on_the_circle() {
    let m = load("shape-wedge.toml");
    assert!(matches!(m.formation_frame, quadform::control::FormationFrame::Velocity { .. }));
    let r = fly(&m);
    let on_circle = r.max_error_since(12.0);
    assert!(on_circle <= 0.005, "largest formation error on the circle: {:.3} cm", on_circle * 100.0);
    let c = quadform::lockstep::controller_for(&m);
    let mut now = vec![nalgebra::Vector3::zeros(); m.vehicle_count()];
    c.offset_positions_for(&m.trajectory.sample(m.duration_s), &mut now);
    let turned = m.vehicles.iter().zip(&now).map(|(v, o)| (v.offset_m - o).norm()).fold(0.0, f64::max);
    assert!(turned > 1.0, "the slots turned with the leader: {turned} m");
}
