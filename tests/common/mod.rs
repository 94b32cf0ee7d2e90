//! Helpers shared by the integration tests (not every test uses every helper).
#![allow(dead_code)]

use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use nalgebra::Vector3;
use quadform::metrics::formation_errors;
use quadform::mission::Mission;
use quadform_sim::link::PortPlan;

pub mod browser;
pub mod clients;
pub mod process;

/// Ports per block of [`reserve_port_block`].
pub const BLOCK_PORTS: u16 = 200;
/// The blocks tile 20000..32600: below Linux's ephemeral range (32768..60999), so no socket
/// bound to port 0 (by a test, the commander or pymavlink) can land in one, and away from PX4's
/// defaults (14540.., 14550, 18570..).
const FIRST_BLOCK_PORT: u16 = 20_000;
const BLOCKS: u16 = 63;

/// A block of [`BLOCK_PORTS`] consecutive UDP ports on 127.0.0.1, this test's alone until it is
/// dropped.
///
/// Probing ports free and letting them go is not enough: two tests (in one process or two) can
/// probe the same block before either's simulator binds it, which is what failed CI. So each
/// block has a lock file in the system's temporary directory, shared by every test binary and
/// every checkout on the machine, and a block is taken only under its exclusive `flock`, which
/// the kernel releases when the holder exits, however it exits. Its ports are then probed too,
/// for anything else on the machine that holds one.
pub struct PortBlock {
    pub base: u16,
    _lock: std::fs::File,
}

pub fn reserve_port_block() -> PortBlock {
    reserve_port_block_keeping(|_| Vec::new()).0
}

/// [`reserve_port_block`], handing over bound the sockets of the ports `keep(base)` names (each
/// inside the block): they are never let go between the probe and their use, so a test's own
/// listener (a ground station, a commander's stand-in) cannot lose its port to anything.
pub fn reserve_port_block_keeping(keep: impl Fn(u16) -> Vec<u16>) -> (PortBlock, Vec<UdpSocket>) {
    // One directory for every checkout and every CI run on the machine, whatever TMPDIR says.
    let root = if Path::new("/tmp").is_dir() { PathBuf::from("/tmp") } else { std::env::temp_dir() };
    let dir = root.join("quadform-test-ports");
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("create {}: {e}", dir.display()));
    // Start at a place of our own so that concurrent binaries rarely contend for one lock.
    let start = (std::process::id() % u32::from(BLOCKS)) as u16;
    for round in 0..20 {
        for k in 0..BLOCKS {
            let index = (start + k) % BLOCKS;
            let path = dir.join(format!("block-{index}.lock"));
            let file = std::fs::OpenOptions::new()
                .create(true)
                .truncate(false)
                .write(true)
                .open(&path)
                .unwrap_or_else(|e| panic!("open {}: {e}", path.display()));
            if file.try_lock().is_err() {
                continue;
            }
            let base = FIRST_BLOCK_PORT + index * BLOCK_PORTS;
            let mut held: Vec<Option<UdpSocket>> =
                (base..base + BLOCK_PORTS).map_while(|p| UdpSocket::bind(("127.0.0.1", p)).ok()).map(Some).collect();
            if held.len() == usize::from(BLOCK_PORTS) {
                let kept = keep(base)
                    .into_iter()
                    .map(|p| {
                        let i = usize::from(p.checked_sub(base).unwrap_or(BLOCK_PORTS));
                        held.get_mut(i)
                            .and_then(Option::take)
                            .unwrap_or_else(|| panic!("port {p} is not in the block at {base}, or kept twice"))
                    })
                    .collect();
                return (PortBlock { base, _lock: file }, kept);
            }
        }
        // Every block is held or busy: wait for a test to finish.
        std::thread::sleep(std::time::Duration::from_millis(100 * (round + 1)));
    }
    panic!("no free block of {BLOCK_PORTS} UDP ports in {FIRST_BLOCK_PORT}.. after 20 rounds");
}

/// A [`PortPlan`] for `n` vehicles in a [`PortBlock`] of its own, which it holds while it lives.
pub struct PlanLease {
    pub plan: PortPlan,
    _block: PortBlock,
}

impl std::ops::Deref for PlanLease {
    type Target = PortPlan;
    fn deref(&self) -> &PortPlan {
        &self.plan
    }
}

/// A port plan for `n` ≤ 40 vehicles in a block reserved for the caller (see [`PortBlock`]).
pub fn free_plan(n: usize) -> PlanLease {
    free_plan_keeping_gcs(n).0
}

/// [`free_plan`] and the ground station's socket on its `gcs_remote_port`, bound since the
/// block's probe (see [`reserve_port_block_keeping`]).
pub fn free_plan_keeping_gcs(n: usize) -> (PlanLease, UdpSocket) {
    assert!(n <= 40, "free_plan is for up to 40 vehicles, not {n}");
    let (block, mut kept) = reserve_port_block_keeping(|base| vec![base + 120]);
    let base = block.base;
    let plan = PortPlan {
        host: std::net::IpAddr::from([127, 0, 0, 1]),
        offboard_bind_base: base,
        offboard_remote_base: base + 40,
        gcs_bind_base: base + 80,
        gcs_remote_port: base + 120,
    };
    plan.check(n).unwrap_or_else(|e| panic!("{e}"));
    let gcs = kept.pop().unwrap_or_else(|| panic!("the block kept no ground-station socket"));
    (PlanLease { plan, _block: block }, gcs)
}

/// A port plan for `n` ≤ 19 `ardupilot` vehicles in a reserved block: ArduPilot's plan steps
/// 10 ports per instance from each base (docs/autopilots.md), so the four bases sit 2 apart as
/// SITL's 5760/5762 and 14550/14551 do, not 40 apart as [`free_plan`]'s.
pub fn free_plan_ardupilot(n: usize) -> PlanLease {
    assert!(n <= 19, "free_plan_ardupilot is for up to 19 vehicles, not {n}");
    let block = reserve_port_block();
    let base = block.base;
    let plan = PortPlan {
        host: std::net::IpAddr::from([127, 0, 0, 1]),
        gcs_bind_base: base,
        offboard_bind_base: base + 2,
        gcs_remote_port: base + 4,
        offboard_remote_base: base + 6,
    };
    plan.check_stacks(&vec![quadform_sim::FlightStack::ArduPilot; n]).unwrap_or_else(|e| panic!("{e}"));
    PlanLease { plan, _block: block }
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
    venv(None)
}

/// The venv of one client's tests: `setup_venv.sh NAME` (`mavsdk`, `mavproxy`), at
/// `<target>/pyenv-NAME`; its interpreter.
pub fn setup_client_venv(name: &str) -> PathBuf {
    venv(Some(name))
}

fn venv(name: Option<&str>) -> PathBuf {
    let target = target_dir();
    let mut cmd = Command::new("bash");
    cmd.arg(repo().join("tests/python/setup_venv.sh"));
    cmd.args(name);
    let out = cmd.env("CARGO_TARGET_DIR", &target).stdin(Stdio::null()).output();
    let what = format!("tests/python/setup_venv.sh {}", name.unwrap_or_default());
    match out {
        Ok(o) if o.status.success() => {}
        Ok(o) => panic!(
            "{what} failed ({}):\n{}{}",
            o.status,
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => panic!("cannot run bash {what}: {e}"),
    }
    let dir = name.map_or_else(|| "pyenv".to_string(), |n| format!("pyenv-{n}"));
    let python = target.join(dir).join("bin/python");
    assert!(python.exists(), "{what} succeeded but {} is missing", python.display());
    python
}

/// Three realistic vehicles on the ground 2 m apart: the leader (1) climbs to 2 m and holds,
/// 2 and 3 take slots 1.5 m east and north of it, for `duration_s` of formation at 50 Hz. They
/// stand where `quadform sim --vehicles 3` puts its grid (vehicle 2 at 2 m east, 3 at 2 m north),
/// as `fly` checks.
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
position_m = [0.0, 2.0, 0.0]
offset_m = [0.0, 1.5, 0.0]

[[vehicle]]
id = 3
position_m = [2.0, 0.0, 0.0]
offset_m = [1.5, 0.0, 0.0]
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

/// Every frame of a .tlog with its record time (s since the epoch).
pub fn tlog_frames(path: &Path) -> Vec<(f64, quadform_sim::link::codec::Inbound)> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let mut out = Vec::new();
    let mut at = 0;
    let mut frames = Vec::new();
    while at + 8 + 2 <= bytes.len() {
        let t_us = u64::from_be_bytes(bytes[at..at + 8].try_into().unwrap_or([0; 8]));
        let frame = &bytes[at + 8..];
        let len = match frame[0] {
            0xFD => 12 + usize::from(frame[1]) + if frame.get(2).is_some_and(|f| f & 1 == 1) { 13 } else { 0 },
            0xFE => 8 + usize::from(frame[1]),
            other => panic!("{}: not a record start at byte {at}: {other:#x}", path.display()),
        };
        if len > frame.len() {
            break;
        }
        frames.clear();
        quadform_sim::link::codec::decode_datagram(&frame[..len], &mut frames);
        out.extend(frames.drain(..).map(|f| (t_us as f64 * 1e-6, f)));
        at += 8 + len;
    }
    out
}

/// Landed simulated vehicles (paper airframe, realistic profile, quadform's attitude law) in a
/// row 2 m apart along north, at the given `(network, system id)` addresses, in this order.
pub fn landed_nodes(addresses: &[(u16, u8)]) -> Vec<quadform_sim::link::VehicleNode> {
    use quadform_sim::{autopilot::Autopilot, link::GeoPoint, link::VehicleNode};
    use quadform_sim::{Airframe, AttitudeGains, Ground, Profile, RigidBodyState, Vehicle};
    let airframe = Airframe::paper();
    let profile = Profile::realistic(&airframe, 2.5);
    addresses
        .iter()
        .enumerate()
        .map(|(i, &(network, id))| {
            let v = Vehicle::new(
                airframe,
                profile,
                AttitudeGains::default(),
                RigidBodyState::at_rest(Vector3::new(2.0 * i as f64, 0.0, 0.0)),
                Some(Ground { z_m: 0.0 }),
            );
            let ap = Autopilot::new(&airframe, &profile, AttitudeGains::default());
            VehicleNode::new(id, v, ap, GeoPoint::default(), 0.0).on_network(network)
        })
        .collect()
}
