//! Helpers shared by the integration tests (not every test uses every helper).
#![allow(dead_code)]

use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU16, Ordering};

use nalgebra::Vector3;
use quadform::metrics::formation_errors;
use quadform::mission::Mission;
use quadform_sim::link::PortPlan;

/// A port plan whose every port is free now, distinct from every other test's.
pub fn free_plan(n: usize) -> PortPlan {
    static NEXT: AtomicU16 = AtomicU16::new(0);
    let pid = std::process::id() as usize;
    for _ in 0..500 {
        let k = NEXT.fetch_add(1, Ordering::Relaxed) as usize;
        let base = 20_000 + ((pid * 7919 + k * 1231) % 400) * 100;
        let plan = PortPlan {
            host: "127.0.0.1".parse().unwrap_or(std::net::IpAddr::from([127, 0, 0, 1])),
            offboard_bind_base: base as u16,
            offboard_remote_base: (base + 30) as u16,
            gcs_bind_base: (base + 50) as u16,
            gcs_remote_port: (base + 80) as u16,
        };
        if plan.check(n).is_err() {
            continue;
        }
        let ports: Vec<u16> = (0..n)
            .flat_map(|i| {
                let v = plan.vehicle(i);
                [v.offboard_bind.port(), v.offboard_remote.port(), v.gcs_bind.port(), v.gcs_remote.port()]
            })
            .collect();
        let held: Vec<_> = ports.iter().filter_map(|&p| UdpSocket::bind(("127.0.0.1", p)).ok()).collect();
        let mut unique = ports.clone();
        unique.sort_unstable();
        unique.dedup();
        if held.len() == unique.len() {
            return plan;
        }
    }
    panic!("no free port range found");
}

/// `n` UDP ports on 127.0.0.1 that the OS has just handed out (bound to port 0 together, then
/// released): the OS never hands out a port that is bound, so unlike fixed offsets inside a
/// probed block these cannot be another test's, short of a bind in the moment between.
pub fn free_udp_ports(n: usize) -> Vec<u16> {
    let held: Vec<UdpSocket> = (0..n)
        .map(|_| UdpSocket::bind(("127.0.0.1", 0)).unwrap_or_else(|e| panic!("cannot bind a UDP port: {e}")))
        .collect();
    held.iter().map(|s| s.local_addr().map_or(0, |a| a.port())).collect()
}

pub fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Cargo's target directory for this build (`CARGO_TARGET_TMPDIR` is `<target>/tmp`).
pub fn target_dir() -> PathBuf {
    let tmp = Path::new(env!("CARGO_TARGET_TMPDIR"));
    tmp.parent().map(Path::to_path_buf).unwrap_or_else(|| tmp.to_path_buf())
}

pub fn setup_venv() -> PathBuf {
    let target = target_dir();
    let out = Command::new("bash")
        .arg(repo().join("tests/python/setup_venv.sh"))
        .env("CARGO_TARGET_DIR", &target)
        .stdin(Stdio::null())
        .output();
    match out {
        Ok(o) if o.status.success() => {}
        Ok(o) => panic!(
            "tests/python/setup_venv.sh failed ({}):\n{}{}",
            o.status,
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => panic!("cannot run bash tests/python/setup_venv.sh: {e}"),
    }
    let python = target.join("pyenv/bin/python");
    assert!(python.exists(), "setup_venv.sh succeeded but {} is missing", python.display());
    python
}

/// Three realistic vehicles on the ground 2 m apart: the leader (1) climbs to 2 m and holds,
/// 2 and 3 take slots 1.5 m north and east of it, for `duration_s` of formation at 50 Hz.
/// The flights of tests/fly_udp.rs and tests/fly_failures.rs.
pub fn three_vehicle_mission(name: &str, duration_s: f64) -> String {
    THREE_VEHICLES.replace("{name}", name).replace("{duration}", &format!("{duration_s:.1}"))
}

const THREE_VEHICLES: &str = r#"
[mission]
name = "{name}"
duration_s = {duration}
control_rate_hz = 50
physics_dt_s = 0.001
sample_rate_hz = 50

[airframe]
mass_kg = 0.6
inertia_kgm2 = [0.2, 0.2, 0.04]

[profile]
kind = "realistic"
thrust_to_weight = 2.5

[control]
k1 = 10.0
k2 = 10.0
k3 = 100.0
k4 = 30.0
approach_accel_mps2 = 3.0

[formation]
leader = 1
topology = "complete"

[leader_trajectory]
kind = "fixed"
position_m = [0.0, 0.0, -2.0]

[ground]
z_m = 0.0

[[vehicle]]
id = 1
position_m = [0.0, 0.0, 0.0]

[[vehicle]]
id = 2
position_m = [2.0, 0.0, 0.0]
offset_m = [1.5, 0.0, 0.0]

[[vehicle]]
id = 3
position_m = [0.0, 2.0, 0.0]
offset_m = [0.0, 1.5, 0.0]
"#;

/// A trajectory.csv as the formation error at each sample time: `(t, error)`, in file order.
/// Rows are grouped by their `t` field; each time must hold every vehicle once.
pub fn csv_errors(path: &Path, mission: &Mission) -> Vec<(f64, f64)> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("t,id,x,y,z,vx,vy,vz,qw,qx,qy,qz,wx,wy,wz,thrust,ref_x,ref_y,ref_z"),
        "{}: header",
        path.display()
    );
    let n = mission.vehicle_count();
    let offsets: Vec<Vector3<f64>> = mission.vehicles.iter().map(|v| v.offset_m).collect();
    let mut out = Vec::new();
    let mut current: Option<(String, Vec<Option<Vector3<f64>>>)> = None;
    let finish = |t: &str, at: Vec<Option<Vector3<f64>>>, out: &mut Vec<(f64, f64)>| {
        let positions: Vec<Vector3<f64>> = at
            .iter()
            .enumerate()
            .map(|(i, p)| p.unwrap_or_else(|| panic!("{}: t = {t} has no row for vehicle {}", path.display(), i + 1)))
            .collect();
        let t: f64 = t.parse().unwrap_or_else(|e| panic!("{}: t = {t:?}: {e}", path.display()));
        out.push((t, formation_errors(&positions, &offsets, mission.leader).0));
    };
    for (k, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 19, "{} line {}: {line}", path.display(), k + 2);
        let num = |j: usize| -> f64 {
            f[j].parse().unwrap_or_else(|e| panic!("{} line {} column {}: {e}: {line}", path.display(), k + 2, j + 1))
        };
        let id: usize = f[1].parse().unwrap_or(0);
        assert!((1..=n).contains(&id), "{} line {}: id {id}", path.display(), k + 2);
        if current.as_ref().is_some_and(|(t, _)| t != f[0]) {
            if let Some((t, at)) = current.take() {
                finish(&t, at, &mut out);
            }
        }
        let (_, at) = current.get_or_insert_with(|| (f[0].to_string(), vec![None; n]));
        assert!(at[id - 1].is_none(), "{} line {}: vehicle {id} twice at t = {}", path.display(), k + 2, f[0]);
        at[id - 1] = Some(Vector3::new(num(2), num(3), num(4)));
    }
    if let Some((t, at)) = current.take() {
        finish(&t, at, &mut out);
    }
    out
}
