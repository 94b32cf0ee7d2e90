//! The leader trajectories of issue 5 flown in lockstep: the figure-eight formation error is
//! within 5 cm once settled (the Done-when line), and the waypoint and `.plan` missions stay
//! within the vehicle's limits, with a leader reference that asks for no more than the
//! vehicle can give.

use std::path::Path;

use nalgebra::Vector3;
use quadform::lockstep::{run, RunOptions, RunResult};
use quadform::mission::Mission;
use quadform::trajectory::Trajectory;

fn load(name: &str) -> Mission {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("mission").join(name);
    match Mission::load(&path) {
        Ok(m) => m,
        Err(e) => panic!("{e}"),
    }
}

fn fly(m: &Mission) -> RunResult {
    let r = run(m, RunOptions { sample_rate_hz: Some(10.0), ..RunOptions::default() }, &mut |_| {});
    assert!(r.diverged.is_none(), "{} diverged: {:?}", m.name, r.diverged);
    r
}

/// Every vehicle's peaks are within the profile's limits.
fn within_limits(m: &Mission, r: &RunResult) {
    let p = &m.profile;
    assert!(!p.is_ideal(), "{}: a realistic profile", m.name);
    for (i, pk) in r.peaks.iter().enumerate() {
        assert!(pk.thrust_n <= p.thrust_max_n + 1e-9, "{} vehicle {} thrust {} N", m.name, i + 1, pk.thrust_n);
        assert!(pk.tilt_rad <= p.tilt_max_rad, "{} vehicle {} tilt {}°", m.name, i + 1, pk.tilt_rad.to_degrees());
        for k in 0..3 {
            assert!(pk.body_rate_radps[k] <= p.body_rate_max_radps[k], "{} vehicle {} rate axis {k}", m.name, i + 1);
            assert!(pk.torque_nm[k] <= p.torque_max_nm[k] + 1e-9, "{} vehicle {} torque axis {k}", m.name, i + 1);
        }
    }
}

/// The leader's reference, sampled every millisecond: its peak speed, acceleration and jerk,
/// and the thrust and tilt it asks for (m‖g e3 − a‖ and the angle of g e3 − a from vertical).
fn reference_demands(m: &Mission) -> (f64, f64, f64, f64, f64) {
    let g = Vector3::new(0.0, 0.0, m.airframe.gravity_mps2);
    let (mut v, mut a, mut j, mut thrust, mut tilt) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let steps = (m.duration_s * 1000.0) as usize;
    for i in 0..=steps {
        let s = m.trajectory.sample(i as f64 * 1e-3);
        let u = g - s.accel_mps2;
        v = v.max(s.velocity_mps.norm());
        a = a.max(s.accel_mps2.norm());
        j = j.max(s.jerk_mps3.norm());
        thrust = thrust.max(m.airframe.mass_kg * u.norm());
        tilt = tilt.max((u.z / u.norm()).acos());
    }
    assert!(j.is_finite(), "{}: the reference's jerk is bounded", m.name);
    (v, a, j, thrust, tilt)
}

#[test]
fn the_figure_eight_formation_error_is_within_5_cm_after_settling() {
    let m = load("figure-eight.toml");
    assert!(matches!(m.trajectory, Trajectory::FigureEight { .. }));
    assert_eq!(m.vehicle_count(), 5);
    let r = fly(&m);
    within_limits(&m, &r);
    let settle = r.settling_time(0.05);
    let after = r.max_error_since(4.0);
    let (v, a, j, _, _) = reference_demands(&m);
    eprintln!(
        "figure-eight: settles within 5 cm at {settle:?} s; largest error from 4 s {:.2} cm; reference peaks {v:.2} m/s, {a:.2} m/s², {j:.2} m/s³",
        after * 100.0
    );
    assert!(settle.is_some_and(|t| t <= 4.0), "settles within 5 cm by 4 s: {settle:?}");
    assert!(after <= 0.05, "largest formation error from t = 4 s: {after} m (target ≤ 5 cm)");
    // The leader really flew the eight: out to both lobes' tips.
    let xs: Vec<f64> = r.samples.iter().filter(|s| s.index == m.leader).map(|s| s.state.position_m.x).collect();
    let (lo, hi) = xs.iter().fold((f64::MAX, f64::MIN), |(lo, hi), &x| (lo.min(x), hi.max(x)));
    assert!(lo < -2.8 && hi > 2.8, "leader x from {lo} to {hi} m");
}

#[test]
fn waypoint_and_plan_missions_stay_within_the_vehicle_limits() {
    for name in ["waypoints.toml", "qgc-plan-leader.toml"] {
        let m = load(name);
        let Trajectory::Path(path) = &m.trajectory else { panic!("{name}: a point-list trajectory") };
        let (v, a, j, thrust, tilt) = reference_demands(&m);
        eprintln!("{name}: the path runs from {} s to {:.2} s", path.start_s(), path.end_s());
        assert!(path.end_s() < m.duration_s, "{name}: the path ends before the mission does");
        eprintln!(
            "{name}: reference peaks {v:.2} m/s, {a:.3} m/s², {j:.3} m/s³; asks {thrust:.2} N of {:.2} N, tilt {:.1}°",
            m.profile.thrust_max_n,
            tilt.to_degrees()
        );
        assert!(thrust < 0.8 * m.profile.thrust_max_n, "{name}: the reference alone asks {thrust} N");
        assert!(tilt < 0.5 * m.profile.tilt_max_rad, "{name}: the reference alone asks a {}° tilt", tilt.to_degrees());
        let r = fly(&m);
        within_limits(&m, &r);
        // Formed up while the leader holds its first point, and kept formed along the path.
        let during = r.max_error_since(path.start_s());
        eprintln!("{name}: largest formation error from {} s: {:.2} cm", path.start_s(), during * 100.0);
        assert!(during <= 0.05, "{name}: formation error along the path {during} m");
        // The leader ends at the path's last point.
        let end = m.trajectory.sample(m.duration_s).position_m;
        let leader_end = r.final_states[m.leader].position_m;
        assert!((leader_end - end).norm() < 0.05, "{name}: leader ends {leader_end:?}, path ends {end:?}");
    }
}
