//! Failsafes per stack, end to end over real processes and loopback UDP: `quadform sim --mission
//! mission/paper-udp.toml --autopilot STACK` flies the paper's five vehicles, a `quadform fly
//! --external` commanding them is SIGKILLed on the circle, the vehicles' own failsafes catch them,
//! and `quadform fly --external --resume` takes them back and lands them.
//!
//! Everything is measured on the vehicles' own reports, heard on their ground-station links (as
//! QGroundControl would hear them; the test asks for HEARTBEAT at 20 Hz and LOCAL_POSITION_NED and
//! ATTITUDE at 50 Hz there): the mode in HEARTBEAT `custom_mode` (named by the commander's own
//! dialect tables), armed and `system_status`, STATUSTEXT, EXTENDED_SYS_STATE and positions.
//!
//! - `px4`: PX4's configured fallback is `COM_OBL_RC_ACT` = 0 (its default): POSCTL after
//!   `COM_OF_LOSS_T` (the mission's `offboard_loss_timeout_s` = 0.3 s, written by `fly`).
//! - `ardupilot`: GUIDED first flies the last attitude target for `GUID_TIMEOUT` (0.3 s, written
//!   by `fly`), then levels with a zero climb rate — still GUIDED, but not holding position. The
//!   configured fallback this test checks is the GCS failsafe on top of that: it sets
//!   `FS_GCS_ENABLE` = 7 (Brake) before the flight, as a formation operator would (ArduCopter's
//!   default 0 leaves the vehicles drifting level in GUIDED), so `FS_GCS_TIMEOUT` (3 s, written
//!   by `fly`) after the commander's last heartbeat each vehicle says "GCS Failsafe" and BRAKEs.
//!
//! The figures are printed: `cargo test --test failsafes -- --nocapture`.

mod common;

use common::process::port_args;

use std::collections::BTreeMap;
use std::net::{SocketAddr, UdpSocket};
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mavlink::dialects::common::{
    MavCmd, MavLandedState, MavMessage, MavModeFlag, MavParamType, MavState, COMMAND_LONG_DATA, PARAM_SET_DATA,
};
use quadform::commander::dialect::{Dialect, ModeClass};
use quadform::mission::Mission;
use quadform_sim::link::codec::{decode_datagram, encode, Inbound};
use quadform_sim::link::PortPlan;

const VEHICLES: usize = 5;
/// How long the vehicles are left to their failsafes before the new commander starts, s.
const GAP_S: f64 = 6.0;

/// A child process killed (by its handle) when the test ends, however it ends.
struct Guard(Child);

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// One report from a vehicle, at `t` s since the test started listening.
#[derive(Clone, Debug)]
struct Report {
    t: f64,
    id: u8,
    what: What,
}

#[derive(Clone, Debug)]
enum What {
    Heartbeat { base_mode: MavModeFlag, custom_mode: u32, status: MavState },
    Position { boot_s: f64, p: [f64; 3], v: [f64; 3] },
    Tilt(f64),
    Landed(MavLandedState),
    Text(String),
}

/// The vehicles' ground-station traffic, recorded by a thread from the moment it starts.
struct Listener {
    start: Instant,
    reports: Arc<Mutex<Vec<Report>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Listener {
    /// Listen on `sockets`, bound already (kept from the port block's probe).
    fn start(sockets: Vec<UdpSocket>) -> Self {
        for s in &sockets {
            let _ = s.set_nonblocking(true);
        }
        let start = Instant::now();
        let reports = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (r, st) = (reports.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let mut buf = [0u8; 2048];
            let mut frames = Vec::new();
            while !st.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(2));
                for s in &sockets {
                    while let Ok(n) = s.recv(&mut buf) {
                        let t = start.elapsed().as_secs_f64();
                        frames.clear();
                        decode_datagram(&buf[..n], &mut frames);
                        for f in frames.drain(..) {
                            let Inbound::Message { header, message, .. } = f else { continue };
                            if header.component_id != 1 {
                                continue;
                            }
                            let Ok(id) = u8::try_from(header.system_id) else { continue };
                            let what = match *message {
                                MavMessage::HEARTBEAT(h) => What::Heartbeat {
                                    base_mode: h.base_mode,
                                    custom_mode: h.custom_mode,
                                    status: h.system_status,
                                },
                                MavMessage::LOCAL_POSITION_NED(l) => What::Position {
                                    boot_s: f64::from(l.time_boot_ms) * 1e-3,
                                    p: [f64::from(l.x), f64::from(l.y), f64::from(l.z)],
                                    v: [f64::from(l.vx), f64::from(l.vy), f64::from(l.vz)],
                                },
                                MavMessage::ATTITUDE(a) => {
                                    What::Tilt(f64::from(a.roll).hypot(f64::from(a.pitch)).to_degrees())
                                }
                                MavMessage::EXTENDED_SYS_STATE(e) => What::Landed(e.landed_state),
                                MavMessage::STATUSTEXT(s) => {
                                    What::Text(s.text.to_str().unwrap_or("").trim_end_matches('\0').to_string())
                                }
                                _ => continue,
                            };
                            if let Ok(mut v) = r.lock() {
                                v.push(Report { t, id, what });
                            }
                        }
                    }
                }
            }
        });
        Listener { start, reports, stop, thread: Some(thread) }
    }

    fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    fn snapshot(&self) -> Vec<Report> {
        self.reports.lock().map(|v| v.clone()).unwrap_or_default()
    }
}

impl Drop for Listener {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A plan inside `base..base + 200` that both PX4's plan (`+ i`) and ArduPilot SITL's (`+ 10·i`)
/// keep collision-free for five vehicles.
fn plan_in(base: u16) -> PortPlan {
    PortPlan {
        host: std::net::IpAddr::from([127, 0, 0, 1]),
        offboard_bind_base: base,
        gcs_bind_base: base + 5,
        offboard_remote_base: base + 100,
        gcs_remote_port: base + 150,
    }
}

fn wait_for(child: &mut Child, limit: Duration) -> Option<ExitStatus> {
    let start = Instant::now();
    while start.elapsed() < limit {
        match child.try_wait() {
            Ok(Some(status)) => return Some(status),
            Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => panic!("cannot wait for the child: {e}"),
        }
    }
    None
}

/// One MAVLink message from a test ground station (system 254: not the commander's 255, so it
/// keeps no GCS failsafe away) to `to`.
fn send_as_test(socket: &UdpSocket, to: SocketAddr, message: &MavMessage) {
    let mut bytes = Vec::new();
    encode(mavlink::MavHeader { system_id: 254, component_id: 190, sequence: 0 }, message, &mut bytes);
    let _ = socket.send_to(&bytes, to);
}

fn message_interval(system: u8, id: u32, interval_us: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        target_system: system,
        target_component: 1,
        command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        param1: id as f32,
        param2: interval_us,
        ..Default::default()
    })
}

fn param_set(system: u8, name: &str, value: f32, kind: MavParamType) -> MavMessage {
    MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: value,
        target_system: system,
        target_component: 1,
        param_id: name.into(),
        param_type: kind,
    })
}

fn start_fly(stack: &str, plan: &PortPlan, dir: &Path, name: &str, extra: &[&str]) -> Guard {
    let stderr = std::fs::File::create(dir.join(format!("{name}.stderr")))
        .unwrap_or_else(|e| panic!("create {name}.stderr: {e}"));
    let child = Command::new(env!("CARGO_BIN_EXE_quadform"))
        .args(["fly", "--external", "--quiet", "--autopilot", stack, "--log"])
        .arg(dir.join(format!("{name}.tlog")))
        .args(extra)
        .arg(common::repo().join("mission/paper-udp.toml"))
        .args(port_args(plan))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(stderr)
        .spawn();
    match child {
        Ok(c) => Guard(c),
        Err(e) => panic!("cannot start quadform fly: {e}"),
    }
}

/// Per vehicle, its reports in a window, in the shared frame (its LOCAL_POSITION_NED is from
/// where it booted: its mission start position).
struct Timeline {
    reports: Vec<Report>,
    starts: Vec<[f64; 3]>,
}

impl Timeline {
    fn position(&self, r: &Report) -> Option<[f64; 3]> {
        let What::Position { p, .. } = r.what else { return None };
        let s = self.starts.get(usize::from(r.id).checked_sub(1)?)?;
        Some([p[0] + s[0], p[1] + s[1], p[2] + s[2]])
    }

    /// The closest two vehicles in `[from, to]`, m, and when: at each position report (50 Hz
    /// per vehicle), the others' latest carried to its time on their velocities (one simulator
    /// process: one boot clock), so the 20 ms between reports does not count as distance.
    fn min_distance(&self, from: f64, to: f64) -> (f64, f64) {
        let mut latest: BTreeMap<u8, (f64, [f64; 3], [f64; 3])> = BTreeMap::new();
        let mut best = (f64::INFINITY, f64::NAN);
        for r in self.reports.iter().filter(|r| r.t <= to) {
            let (Some(p), What::Position { boot_s, v, .. }) = (self.position(r), &r.what) else { continue };
            latest.insert(r.id, (*boot_s, p, *v));
            if r.t < from || latest.len() < VEHICLES {
                continue;
            }
            for (id, (b, o, ov)) in &latest {
                if *id != r.id {
                    let dt = boot_s - b;
                    let d = (0..3).map(|k| (p[k] - (o[k] + ov[k] * dt)).powi(2)).sum::<f64>().sqrt();
                    if d < best.0 {
                        best = (d, r.t);
                    }
                }
            }
        }
        best
    }

    fn heartbeats(&self, id: u8) -> impl Iterator<Item = (f64, MavModeFlag, u32, MavState)> + '_ {
        self.reports.iter().filter(move |r| r.id == id).filter_map(|r| match r.what {
            What::Heartbeat { base_mode, custom_mode, status } => Some((r.t, base_mode, custom_mode, status)),
            _ => None,
        })
    }

    fn last_heartbeat_before(&self, id: u8, t: f64) -> Option<(f64, MavModeFlag, u32, MavState)> {
        self.heartbeats(id).take_while(|h| h.0 <= t).last()
    }

    fn first_text_after(&self, id: u8, t: f64, words: &str) -> Option<f64> {
        self.reports
            .iter()
            .find(|r| r.id == id && r.t >= t && matches!(&r.what, What::Text(s) if s.contains(words)))
            .map(|r| r.t)
    }

    fn speed_at(&self, id: u8, t: f64) -> Option<f64> {
        self.reports.iter().filter(|r| r.id == id && r.t <= t).rev().find_map(|r| match r.what {
            What::Position { v, .. } => Some((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()),
            _ => None,
        })
    }

    fn altitude_at(&self, id: u8, t: f64) -> Option<f64> {
        self.reports.iter().filter(|r| r.id == id && r.t <= t).rev().find_map(|r| self.position(r).map(|p| -p[2]))
    }
}

/// Every COMMAND_LONG a commander's .tlog holds (its own frames, component 190): command, param1.
fn commands_sent(path: &Path) -> Vec<(MavCmd, f32)> {
    let mut out = Vec::new();
    for (_, f) in common::tlog_frames(path) {
        if let Inbound::Message { header, message, .. } = f {
            if let (190, MavMessage::COMMAND_LONG(c)) = (header.component_id, &*message) {
                out.push((c.command, c.param1));
            }
        }
    }
    out
}

fn armed(m: MavModeFlag) -> bool {
    m.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
}

/// Fly paper-udp on `stack`'s vehicles, SIGKILL the commander on the circle, check the
/// vehicles' fallback, take them back with `--resume` and land them.
fn kill_and_resume(stack: &str) {
    let wall = Instant::now();
    let dialect = if stack == "px4" { Dialect::Px4 } else { Dialect::ArduPilot };
    let mission = Mission::load(&common::repo().join("mission/paper-udp.toml")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(mission.vehicle_count(), VEHICLES);
    let starts: Vec<[f64; 3]> = mission
        .vehicles
        .iter()
        .map(|v| {
            let p = v.initial_state.position_m;
            [p.x, p.y, p.z]
        })
        .collect();
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("failsafes-{stack}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("create {}: {e}", dir.display()));
    let stack_of = if stack == "px4" { quadform_sim::FlightStack::Px4 } else { quadform_sim::FlightStack::ArduPilot };
    let listen_ports = |base: u16| {
        let plan = plan_in(base);
        let mut listen: Vec<u16> = (0..VEHICLES).map(|i| plan.vehicle_for(i, stack_of).gcs_remote.port()).collect();
        listen.dedup();
        listen
    };
    // The ground station's ports stay bound from the block's probe on: nothing can take them.
    let (block, sockets) = common::reserve_port_block_keeping(listen_ports);
    let plan = plan_in(block.base);
    let listener = Listener::start(sockets);

    let mission_path = common::repo().join("mission/paper-udp.toml");
    let sim = Command::new(env!("CARGO_BIN_EXE_quadform"))
        .args(["sim", "--quiet", "--duration-s", "170", "--autopilot", stack, "--mission"])
        .arg(&mission_path)
        .args(port_args(&plan))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn();
    let _sim = match sim {
        Ok(c) => Guard(c),
        Err(e) => panic!("cannot start quadform sim: {e}"),
    };
    std::thread::sleep(Duration::from_millis(700));
    let test_gcs = UdpSocket::bind(("127.0.0.1", 0)).unwrap_or_else(|e| panic!("bind: {e}"));
    for i in 0..VEHICLES {
        let id = (i + 1) as u8;
        let to = plan.vehicle_for(i, stack_of).gcs_bind;
        send_as_test(&test_gcs, to, &message_interval(id, 0, 50_000.0)); // HEARTBEAT 20 Hz
        send_as_test(&test_gcs, to, &message_interval(id, 30, 20_000.0)); // ATTITUDE 50 Hz
        send_as_test(&test_gcs, to, &message_interval(id, 32, 20_000.0)); // LOCAL_POSITION_NED 50 Hz
        send_as_test(&test_gcs, to, &message_interval(id, 245, 100_000.0)); // EXTENDED_SYS_STATE 10 Hz
        if stack == "ardupilot" {
            // ArduCopter's configured fallback: the GCS failsafe, Brake (FS_GCS_ENABLE 7).
            send_as_test(&test_gcs, to, &param_set(id, "FS_GCS_ENABLE", 7.0, MavParamType::MAV_PARAM_TYPE_INT8));
        }
    }

    // The first commander, flown to the circle.
    let mut first = start_fly(stack, &plan, &dir, "first", &[]);
    let leader = (mission.leader + 1) as u8;
    let on_circle = Instant::now();
    loop {
        assert!(on_circle.elapsed() < Duration::from_secs(60), "the leader never reached the circle");
        if let Some(status) = first.0.try_wait().ok().flatten() {
            let err = std::fs::read_to_string(dir.join("first.stderr")).unwrap_or_default();
            panic!("the first commander exited ({status}) before the circle: {err}");
        }
        std::thread::sleep(Duration::from_millis(100));
        let now = listener.now();
        let t = Timeline { reports: listener.snapshot(), starts: starts.clone() };
        // On the circle at full speed (π m/s) for a second.
        let fast = (0..10).all(|k| t.speed_at(leader, now - 0.1 * f64::from(k)).is_some_and(|s| s > 2.8));
        if fast {
            break;
        }
    }
    std::thread::sleep(Duration::from_secs(3));
    let status = Command::new("kill").args(["-KILL", &first.0.id().to_string()]).status();
    assert!(matches!(status, Ok(s) if s.success()), "kill -KILL failed: {status:?}");
    let t_kill = listener.now();
    assert!(wait_for(&mut first.0, Duration::from_secs(5)).is_some_and(|s| s.code().is_none()), "not killed");
    drop(first);

    std::thread::sleep(Duration::from_secs_f64(GAP_S));
    let t_resume = listener.now();
    let mut second =
        start_fly(stack, &plan, &dir, "second", &["--resume", "--out", &dir.join("out").display().to_string()]);
    let status = wait_for(&mut second.0, Duration::from_secs(90));
    let err = std::fs::read_to_string(dir.join("second.stderr")).unwrap_or_default();
    assert_eq!(status.and_then(|s| s.code()), Some(0), "the resumed flight failed: {err}");
    std::thread::sleep(Duration::from_millis(500));
    let t_end = listener.now();
    let t = Timeline { reports: listener.snapshot(), starts };
    drop(listener);

    // 1. Before the kill: every vehicle ours (OFFBOARD / GUIDED), armed, healthy.
    let ours = |custom: u32, base: MavModeFlag| dialect.mode(base, custom).class == ModeClass::Ours;
    let name = |custom: u32, base: MavModeFlag| dialect.mode(base, custom).name;
    let mut fallback_s = Vec::new();
    let mut level_s = Vec::new();
    let mut mode_seen = Vec::new();
    for id in 1..=VEHICLES as u8 {
        let Some((_, base, custom, status)) = t.last_heartbeat_before(id, t_kill) else {
            panic!("no heartbeat from vehicle {id} before the kill")
        };
        assert!(armed(base) && ours(custom, base), "vehicle {id} at the kill: {}", name(custom, base));
        assert_eq!(status, MavState::MAV_STATE_ACTIVE, "vehicle {id} at the kill");
        let speed = t.speed_at(id, t_kill);
        assert!(speed.is_some_and(|s| s > 2.5), "vehicle {id} not on the circle at the kill: speed {speed:?} m/s");

        // 2. The fallback.
        let (words, want) = if stack == "px4" { ("offboard lost", "POSCTL") } else { ("GCS Failsafe", "BRAKE") };
        let Some(fs) = t.first_text_after(id, t_kill, words) else {
            panic!("vehicle {id} never said {words:?} after the kill")
        };
        fallback_s.push(fs - t_kill);
        // The heartbeats from the fallback to the new commander: that mode, armed, CRITICAL.
        let during: Vec<_> = t.heartbeats(id).filter(|h| h.0 > fs + 0.1 && h.0 < t_resume).collect();
        assert!(during.len() > 20, "vehicle {id}: {} heartbeats in its fallback", during.len());
        for &(ht, base, custom, status) in &during {
            assert!(armed(base), "vehicle {id} disarmed at {:.2} s after the kill", ht - t_kill);
            assert_eq!(name(custom, base), want, "vehicle {id} {:.2} s after the kill", ht - t_kill);
            assert_eq!(status, MavState::MAV_STATE_CRITICAL, "vehicle {id}: the failsafe is on");
        }
        mode_seen.push(want);
        if stack == "ardupilot" {
            // GUID_TIMEOUT first: still GUIDED, levelled.
            let levelled = t
                .reports
                .iter()
                .find(|r| r.id == id && r.t > t_kill && matches!(r.what, What::Tilt(d) if d < 3.0))
                .map(|r| r.t - t_kill);
            let Some(l) = levelled else { panic!("vehicle {id} never levelled after the kill") };
            let hb = t.last_heartbeat_before(id, t_kill + l);
            assert!(hb.is_some_and(|(_, b, c, _)| name(c, b) == "GUIDED"), "vehicle {id} levelled in {hb:?}");
            level_s.push(l);
        }
        // Still flying, holding, when the new commander starts.
        let alt = t.altitude_at(id, t_resume).unwrap_or(f64::NAN);
        let speed = t.speed_at(id, t_resume).unwrap_or(f64::NAN);
        assert!(alt > 3.0, "vehicle {id} at {alt:.2} m when the new commander started");
        assert!(speed < 0.3, "vehicle {id} still moving at {speed:.2} m/s when the new commander started");
    }

    // 3. Taken back: every vehicle ours again, armed, then all down.
    let mut taken_s = Vec::new();
    for id in 1..=VEHICLES as u8 {
        let back = t.heartbeats(id).find(|&(ht, b, c, _)| ht > t_resume && armed(b) && ours(c, b));
        let Some((tb, _, custom, status)) = back else { panic!("vehicle {id} was never taken back") };
        taken_s.push(tb - t_resume);
        let _ = (custom, status);
        let Some((_, base, _, status)) = t.last_heartbeat_before(id, t_end) else { panic!("vehicle {id}") };
        assert!(!armed(base), "vehicle {id} still armed at the end");
        assert_eq!(status, MavState::MAV_STATE_STANDBY, "vehicle {id} at the end");
        let landed = t.reports.iter().filter(|r| r.id == id).rev().find_map(|r| match r.what {
            What::Landed(l) => Some(l),
            _ => None,
        });
        assert_eq!(landed, Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND), "vehicle {id} at the end");
        let alt = t.altitude_at(id, t_end).unwrap_or(f64::NAN);
        assert!(alt.abs() < 0.1, "vehicle {id} ends {alt:.2} m up");
    }
    // Taken over, not started again: the new commander neither armed nor took off.
    let again = commands_sent(&dir.join("second.tlog"));
    assert!(!again.is_empty(), "the resumed commander's log has no command");
    for (command, param1) in &again {
        assert_ne!(*command, MavCmd::MAV_CMD_NAV_TAKEOFF, "the take-off ran again in the air");
        assert!(!(*command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM && *param1 > 0.5), "the resumed commander armed");
    }
    // The formation flown after the take-over: the resumed commander's own figures.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/summary.json")).unwrap_or_default())
            .unwrap_or(serde_json::Value::Null);
    let end_error = summary["formation_error_m"]["end"].as_f64().unwrap_or(f64::NAN);
    // ArduPilot's softer attitude gains end the circle at 4.7–5.0 cm (docs/autopilots.md), PX4 at 2.8.
    let end_max = if stack == "px4" { 0.05 } else { 0.07 };
    assert!(end_error < end_max, "formation error at the end of the resumed flight {end_error} m");

    // 4. Apart throughout the gap (from the kill until every vehicle was ours again).
    let taken_last = taken_s.iter().copied().fold(0.0, f64::max);
    let (at_kill, _) = t.min_distance(t_kill - 0.5, t_kill);
    let (gap_min, gap_when) = t.min_distance(t_kill, t_resume + taken_last);
    let (flight_min, _) = t.min_distance(0.0, t_end);
    let drift = {
        let at =
            |when: f64| t.reports.iter().filter(|r| r.id == leader && r.t <= when).rev().find_map(|r| t.position(r));
        match (at(t_kill), at(t_resume)) {
            (Some(a), Some(b)) => ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt(),
            _ => f64::NAN,
        }
    };
    let fmt = |v: &[f64]| v.iter().map(|x| format!("{x:.3}")).collect::<Vec<_>>().join(", ");
    eprintln!("{stack}: SIGKILL on the circle; fallback {:?} after [{}] s", mode_seen.first(), fmt(&fallback_s));
    if !level_s.is_empty() {
        eprintln!("{stack}: GUID_TIMEOUT: levelled (tilt < 3°) in GUIDED [{}] s after the kill", fmt(&level_s));
    }
    eprintln!(
        "{stack}: closest pair {at_kill:.3} m at the kill, {gap_min:.3} m in the gap ({:.2} s after the kill), {flight_min:.3} m over the whole run; the leader carried {drift:.2} m",
        gap_when - t_kill
    );
    eprintln!(
        "{stack}: --resume {GAP_S} s after the kill: each vehicle {} again [{}] s after the new commander started; all landed and disarmed {:.1} s after it (formation error at the end {:.4} m); wall {:.1} s",
        dialect.offboard_name(),
        fmt(&taken_s),
        t_end - 0.5 - t_resume,
        end_error,
        wall.elapsed().as_secs_f64()
    );
    for f in &fallback_s {
        if stack == "px4" {
            // COM_OF_LOSS_T 0.3 s after the last setpoint.
            assert!((0.2..0.8).contains(f), "PX4 fallback {f} s after the kill");
        } else {
            // FS_GCS_TIMEOUT 3 s after the commander's last (1 Hz) heartbeat.
            assert!((1.9..3.6).contains(f), "GCS failsafe {f} s after the kill");
        }
    }
    for l in &level_s {
        // GUID_TIMEOUT 0.3 s, then the attitude loop levels the vehicle.
        assert!((0.25..1.5).contains(l), "levelled {l} s after the kill");
    }
    for b in &taken_s {
        assert!(*b < 15.0, "taken back {b} s after the new commander started");
    }
    assert!(gap_min > 0.2, "two vehicles came within {gap_min:.3} m of each other in the gap");
    drop(block);
}

#[test]
fn px4_vehicles_fall_back_to_position_and_a_resumed_commander_takes_them_back_and_lands_them() {
    kill_and_resume("px4");
}

#[test]
fn ardupilot_vehicles_level_then_brake_on_the_gcs_failsafe_and_a_resumed_commander_lands_them() {
    kill_and_resume("ardupilot");
}
