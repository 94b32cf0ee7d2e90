//! The paper's section V experiment, reproduced offline (issue "Foundation", Done-when lines).
//!
//! Formation error of a follower: ‖ξ_i − c − δ_i‖ with c the mean of ξ_j − δ_j over all
//! vehicles; these tests read it from the lockstep run's per-tick metrics.

use std::path::Path;

use quadform::lockstep::{run, RunOptions, RunResult};
use quadform::mission::Mission;

fn load(name: &str) -> Mission {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("mission").join(name);
    match Mission::load(&path) {
        Ok(m) => m,
        Err(e) => panic!("{e}"),
    }
}

fn fly(m: &Mission, options: RunOptions) -> RunResult {
    let r = run(m, options, &mut |_| {});
    assert!(r.diverged.is_none(), "diverged: {:?}", r.diverged);
    r
}

#[test]
fn paper_mission_is_section_v_exactly() {
    let m = load("paper.toml");
    assert_eq!(m.vehicle_count(), 5);
    assert_eq!(m.leader, 4, "vehicle 5 leads");
    assert_eq!((m.duration_s, m.physics_dt_s, m.control_rate_hz), (9.5, 0.001, 1000.0));
    assert_eq!((m.airframe.mass_kg, m.airframe.inertia_kgm2.as_slice()), (0.6, &[0.2, 0.2, 0.04][..]));
    assert_eq!((m.position_gains.k1, m.position_gains.k2), (10.0, 10.0));
    assert!(m.profile.is_ideal() && m.ground.is_none());
    let starts = [[0.8, 1.5, 0.0], [-1.5, 0.9, -2.0], [-0.4, -0.5, -1.5], [1.0, -1.2, 0.0]];
    let offsets = [[0.0, 0.5, 0.0], [-0.5, 0.0, 0.0], [0.0, -0.5, 0.0], [0.5, 0.0, 0.0]];
    for i in 0..4 {
        assert_eq!(m.vehicles[i].initial_state.position_m.as_slice(), &starts[i][..]);
        assert_eq!(m.vehicles[i].offset_m.as_slice(), &offsets[i][..]);
        assert_eq!(m.vehicles[i].initial_state.velocity_mps.norm(), 0.0);
    }
    // The leader starts on its circle x = cos πt, y = sin πt, z = 5, moving with it.
    let lead = &m.vehicles[4].initial_state;
    assert!((lead.position_m - nalgebra::Vector3::new(1.0, 0.0, 5.0)).norm() < 1e-12);
    assert!((lead.velocity_mps - nalgebra::Vector3::new(0.0, std::f64::consts::PI, 0.0)).norm() < 1e-12);
}

#[test]
fn ideal_profile_reproduces_the_paper() {
    let m = load("paper.toml");
    let r = fly(&m, RunOptions::default());
    let at_1s = r.at(1.0).formation_error_m;
    assert!(at_1s <= 0.02, "formation error at t = 1 s: {at_1s} m (target ≤ 2 cm)");
    let after_2s = r.max_error_since(2.0);
    assert!(after_2s <= 0.001, "largest formation error from t = 2 s: {after_2s} m (target ≤ 1 mm)");
    let lead = r.at(9.5).centroid_to_leader_m;
    assert!(lead <= 0.005, "centroid-to-leader at t = 9.5 s: {lead} m (target ≤ 5 mm)");
    // The transient the paper does not mention: hundreds of newtons from a 0.6 kg vehicle.
    let peak = r.peaks.iter().map(|p| p.thrust_n).fold(0.0, f64::max);
    assert!(peak > 100.0, "the unlimited law asks for a huge thrust at first: {peak} N");
}

#[test]
fn halving_the_physics_step_changes_the_result_by_less_than_a_millimetre() {
    let m = load("paper.toml");
    let coarse = fly(&m, RunOptions { physics_dt_s: Some(0.001), ..RunOptions::default() });
    let fine = fly(&m, RunOptions { physics_dt_s: Some(0.0005), ..RunOptions::default() });
    // Both record at 100 Hz: the same instants, in the same order.
    assert_eq!(coarse.samples.len(), fine.samples.len());
    let mut worst: f64 = 0.0;
    for (a, b) in coarse.samples.iter().zip(&fine.samples) {
        assert!((a.t_s - b.t_s).abs() < 1e-9 && a.index == b.index);
        worst = worst.max((a.state.position_m - b.state.position_m).norm());
    }
    eprintln!("largest position difference between dt = 1 ms and 0.5 ms: {worst:.3e} m");
    assert!(worst < 0.001, "largest position difference between dt = 1 ms and 0.5 ms: {worst} m");
    assert!(worst > 0.0, "the two runs really used different steps");
}

#[test]
fn lockstep_is_deterministic() {
    let m = load("paper.toml");
    let a = fly(&m, RunOptions::default());
    let b = fly(&m, RunOptions::default());
    assert_eq!(a.final_states, b.final_states);
    assert_eq!(a.samples, b.samples);
}

#[test]
fn realistic_profile_forms_up_by_4_s_within_every_limit() {
    let m = load("paper-realistic.toml");
    assert!(!m.profile.is_ideal() && m.ground.is_none());
    assert!((m.profile.thrust_max_n - 2.5 * m.airframe.weight_n()).abs() < 1e-9, "thrust-to-weight 2.5");
    let r = fly(&m, RunOptions::default());
    let p = &m.profile;
    for (i, pk) in r.peaks.iter().enumerate() {
        assert!(pk.thrust_n <= p.thrust_max_n + 1e-9, "vehicle {} thrust {} N", i + 1, pk.thrust_n);
        assert!(pk.tilt_rad <= p.tilt_max_rad, "vehicle {} tilt {}°", i + 1, pk.tilt_rad.to_degrees());
        for k in 0..3 {
            assert!(pk.body_rate_radps[k] <= p.body_rate_max_radps[k], "vehicle {} rate axis {k}", i + 1);
            assert!(pk.torque_nm[k] <= p.torque_max_nm[k] + 1e-9, "vehicle {} torque axis {k}", i + 1);
        }
    }
    let after_4s = r.max_error_since(4.0);
    assert!(after_4s <= 0.05, "largest formation error from t = 4 s: {after_4s} m (target ≤ 5 cm)");
    // The same experiment with the paper's plain linear law (no approach shaping) under the same
    // limits does not form up by then: the shaping is what makes the difference.
    let mut naive = m.clone();
    naive.position_gains.approach_accel_mps2 = f64::INFINITY;
    let n = fly(&naive, RunOptions::default());
    assert!(n.at(4.0).formation_error_m > 0.05, "without shaping: {} m at 4 s", n.at(4.0).formation_error_m);
}
