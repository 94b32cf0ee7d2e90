//! A sparse communication topology flies: followers that hear only part of the formation
//! still reach their slots, and the reference each one tracks is built only from what it hears.

use quadform::control::Topology;
use quadform::lockstep::{run, RunOptions};
use quadform::mission::Mission;

const CHAIN: &str = r#"
[mission]
name = "chain"
duration_s = 8.0
control_rate_hz = 250
physics_dt_s = 0.001

[airframe]
mass_kg = 0.6
inertia_kgm2 = [0.2, 0.2, 0.04]

[control]
k1 = 10.0
k2 = 10.0
k3 = 100.0
k4 = 30.0

[formation]
leader = 1
topology = "edges"
edges = [[1, 2], [2, 3], [3, 4]]   # a chain: 4 hears only 3, 3 only 2, 2 only the leader

[leader_trajectory]
kind = "fixed"
position_m = [0.0, 0.0, -10.0]

[[vehicle]]
id = 1

[[vehicle]]
id = 2
position_m = [1.0, 3.0, -9.0]
offset_m = [1.0, 0.0, 0.0]

[[vehicle]]
id = 3
position_m = [-2.0, 1.0, -11.0]
offset_m = [2.0, 0.0, 0.0]

[[vehicle]]
id = 4
position_m = [0.0, -2.0, -10.5]
offset_m = [3.0, 0.0, 0.0]
"#;

#[test]
fn a_chain_topology_converges_to_the_formation() {
    let m = match Mission::parse(CHAIN, "chain.toml") {
        Ok(m) => m,
        Err(e) => panic!("{e}"),
    };
    assert!(matches!(m.topology, Topology::Graph { .. }));
    let r = run(&m, RunOptions::default(), &mut |_| {});
    assert!(r.diverged.is_none());
    let end = r.ticks.last().map(|t| t.formation_error_m).unwrap_or(f64::NAN);
    assert!(end < 1e-3, "formation error at the end: {end} m");
    // The leader holds its point and the formation centre sits on it.
    assert!(r.ticks.last().map(|t| t.centroid_to_leader_m).unwrap_or(f64::NAN) < 1e-3);
    // Vehicle 4 reached its slot 3 m north of the leader.
    let p4 = r.final_states[3].position_m;
    assert!((p4 - nalgebra::Vector3::new(3.0, 0.0, -10.0)).norm() < 2e-3, "{p4:?}");
}
