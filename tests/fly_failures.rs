//! The failure paths of `quadform fly`, end to end over real loopback UDP: a vehicle that
//! refuses to arm, a vehicle that never appears, and Ctrl-C mid-flight (once: land, write the
//! outputs, exit 130; twice: exit 130 at once). Each runs the binaries as a user would.

mod common;

use std::collections::BTreeMap;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use mavlink::dialects::common::{MavLandedState, MavMessage, MavModeFlag, MavState, MavSysStatusSensor};
use quadform_sim::link::codec::{decode_datagram, Inbound};
use quadform_sim::link::PortPlan;

use common::process::{mavlink_signal, param_set, port_args, send_as_gcs, sigint, stdout_lines, wait_for, Guard};

/// A fresh folder for one test, with the mission written into it.
fn setup(test: &str, duration_s: f64) -> (PathBuf, PathBuf) {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fly-failures-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::create_dir_all(&dir);
    let mission = dir.join("mission.toml");
    let _ = std::fs::write(&mission, common::three_vehicle_mission("fly-failures", duration_s));
    (dir, mission)
}

/// `quadform sim` with `extra` arguments on `plan`, for 60 s at most.
fn start_sim(plan: &PortPlan, extra: &[&str]) -> Guard {
    let child = Command::new(env!("CARGO_BIN_EXE_quadform"))
        .args(["sim", "--quiet", "--duration-s", "60"])
        .args(extra)
        .args(port_args(plan))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn();
    match child {
        Ok(c) => Guard(c),
        Err(e) => panic!("cannot start quadform sim: {e}"),
    }
}

/// What a .tlog says about each vehicle at its end: the last HEARTBEAT, the last landed state,
/// the last SYS_STATUS health, and every STATUSTEXT.
#[derive(Debug, Default)]
struct Last {
    heartbeat: Option<(MavModeFlag, MavState)>,
    landed: Option<MavLandedState>,
    health: Option<MavSysStatusSensor>,
    texts: Vec<String>,
}

fn read_tlog(path: &Path) -> BTreeMap<u32, Last> {
    let frames = common::tlog_frames(path).into_iter().map(|(_, f)| f);
    let mut last: BTreeMap<u32, Last> = BTreeMap::new();
    for f in frames {
        let Inbound::Message { header, message, .. } = f else { continue };
        if header.component_id != 1 {
            continue; // the commander's own frames (component 190)
        }
        let v = last.entry(header.system_id).or_default();
        match *message {
            MavMessage::HEARTBEAT(h) => v.heartbeat = Some((h.base_mode, h.system_status)),
            MavMessage::EXTENDED_SYS_STATE(e) => v.landed = Some(e.landed_state),
            MavMessage::SYS_STATUS(s) => v.health = Some(s.onboard_control_sensors_health),
            MavMessage::STATUSTEXT(s) => v.texts.push(s.text.to_str().unwrap_or("").trim_end_matches('\0').to_string()),
            _ => {}
        }
    }
    last
}

/// Every one of vehicles 1–3 ends the log disarmed (STANDBY) and on the ground.
fn assert_all_down(log: &BTreeMap<u32, Last>) {
    for id in 1..=3 {
        let Some(v) = log.get(&id) else { panic!("vehicle {id} is not in the log: {log:?}") };
        let Some((base_mode, status)) = v.heartbeat else { panic!("no heartbeat from vehicle {id}") };
        assert!(!base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED), "vehicle {id} still armed: {v:?}");
        assert_eq!(status, MavState::MAV_STATE_STANDBY, "vehicle {id}: {v:?}");
        assert_eq!(v.landed, Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND), "vehicle {id}: {v:?}");
    }
}

#[test]
fn a_vehicle_that_refuses_to_arm_lands_everyone_and_exits_1_naming_it() {
    let (dir, mission) = setup("refuse", 3.0);
    let plan = common::free_plan(3);
    let _sim = start_sim(&plan, &["--vehicles", "3", "--fail-preflight", "2"]);
    let log = dir.join("flight.tlog");
    let started = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_quadform"))
        .args(["fly", "--external", "--quiet", "--preflight-timeout-s", "10", "--log"])
        .arg(&log)
        .arg(&mission)
        .args(port_args(&plan))
        .stdin(Stdio::null())
        .output();
    let Ok(out) = out else { panic!("could not run quadform fly") };
    let wall = started.elapsed();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "stderr: {stderr}");
    let error = stderr.lines().find(|l| l.starts_with("error: ")).unwrap_or_default();
    assert!(
        error.contains("vehicle 2 refused arming")
            && error.contains("MAV_RESULT_TEMPORARILY_REJECTED")
            && error.contains("Arming denied: accel 0 uncalibrated (injected)"),
        "{error:?}\n{stderr}"
    );
    // Vehicles 1 and 3 armed, were told to land and disarmed; vehicle 2 never armed, said why,
    // and reported its pre-arm check unhealthy while 1 and 3 reported theirs healthy.
    let log = read_tlog(&log);
    assert_all_down(&log);
    let prearm = MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
    for (id, healthy) in [(1, true), (2, false), (3, true)] {
        let health = log.get(&id).and_then(|v| v.health);
        assert_eq!(health.map(|h| h.contains(prearm)), Some(healthy), "vehicle {id}");
    }
    assert!(log.get(&2).is_some_and(|v| v.texts.iter().any(|t| t.starts_with("Arming denied: "))));
    assert!(log.get(&1).is_some_and(|v| v.texts.iter().any(|t| t == "Armed by external command")), "{log:?}");
    eprintln!("refusal: exit 1 after {:.1} s", wall.as_secs_f64());
}

/// `quadform fly --external` with a 2 s preflight timeout and `extra` arguments, run to its
/// end: the exit code, stderr and the wall time it took, s.
fn fly_external_2s(mission: &Path, plan: &PortPlan, extra: &[&OsStr]) -> (Option<i32>, String, f64) {
    let started = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_quadform"))
        .args(["fly", "--external", "--quiet", "--preflight-timeout-s", "2"])
        .args(extra)
        .arg(mission)
        .args(port_args(plan))
        .stdin(Stdio::null())
        .output();
    let Ok(out) = out else { panic!("could not run quadform fly") };
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned(), started.elapsed().as_secs_f64())
}

#[test]
fn a_vehicle_that_never_appears_fails_preflight_in_time_naming_it() {
    let (_dir, mission) = setup("missing", 3.0);
    let plan = common::free_plan(3);
    let _sim = start_sim(&plan, &["--vehicles", "2"]);
    let (code, stderr, wall) = fly_external_2s(&mission, &plan, &[]);
    assert_eq!(code, Some(1), "stderr: {stderr}");
    assert!(stderr.contains("no heartbeat from vehicle(s) 3 after 2 s"), "{stderr}");
    // The timeout is the one asked for, not the 15 s default (the process starts in well under 1 s).
    assert!((2.0..6.0).contains(&wall), "exited after {wall:.1} s");
    eprintln!("missing vehicle: exit 1 after {wall:.1} s");
}

/// The mission puts vehicle 2 where `quadform sim --vehicles 3` puts vehicle 3 and the other
/// way round: flown, their paths to their slots would cross. `fly` refuses before anything
/// arms, naming the swap (exit 1).
#[test]
fn swapped_vehicles_are_refused_before_anything_arms() {
    let (dir, mission) = setup("swapped", 3.0);
    let text = std::fs::read_to_string(&mission)
        .unwrap_or_default()
        .replace("position_m = [0.0, 2.0, 0.0]", "position_m = [9.0, 9.0, 9.0]")
        .replace("position_m = [2.0, 0.0, 0.0]", "position_m = [0.0, 2.0, 0.0]")
        .replace("position_m = [9.0, 9.0, 9.0]", "position_m = [2.0, 0.0, 0.0]");
    let _ = std::fs::write(&mission, text);
    let plan = common::free_plan(3);
    let _sim = start_sim(&plan, &["--vehicles", "3"]);
    let log = dir.join("swapped.tlog");
    let extra = [OsStr::new("--log"), log.as_os_str()];
    let (code, stderr, wall) = fly_external_2s(&mission, &plan, &extra);
    assert_eq!(code, Some(1), "stderr: {stderr}");
    assert!(
        stderr.contains("vehicle 2 stands at (0.00, 2.00) m") && stderr.contains("are 2 and 3 swapped?"),
        "{stderr}"
    );
    let armed = read_tlog(&log)
        .values()
        .any(|v| v.heartbeat.is_some_and(|(m, _)| m.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)));
    assert!(!armed, "a vehicle armed");
    eprintln!("swapped vehicles: exit 1 after {wall:.1} s: {}", stderr.trim());
}

#[test]
fn a_signing_commander_refuses_unsigned_vehicles_and_fails_preflight_naming_them() {
    let (dir, mission) = setup("unsigned", 3.0);
    let key = dir.join("key");
    let _ = std::fs::write(&key, format!("{}\n", "5e".repeat(32)));
    let plan = common::free_plan(3);
    // Vehicles without a key: their telemetry is unsigned.
    let _sim = start_sim(&plan, &["--vehicles", "3"]);
    let out_dir = dir.join("out");
    let extra = [OsStr::new("--signing-key"), key.as_os_str(), OsStr::new("--out"), out_dir.as_os_str()];
    let (code, stderr, wall) = fly_external_2s(&mission, &plan, &extra);
    assert_eq!(code, Some(1), "stderr: {stderr}");
    assert!(stderr.contains("no heartbeat from vehicle(s) 1, 2, 3 after 2 s"), "{stderr}");
    assert!(stderr.contains("refused frames from system id(s) 1, 2, 3 that were not signed"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/summary.json")).unwrap_or_default())
            .unwrap_or(serde_json::Value::Null);
    let unsigned = summary["commander"]["frames_refused"]["unsigned"].as_u64().unwrap_or(0);
    assert!(unsigned > 100, "{summary}");
    eprintln!("unsigned vehicles: exit 1 after {wall:.1} s, {unsigned} unsigned frames refused");
}

/// `quadform fly` on the embedded simulator with stdout piped; returns the child and a channel
/// that receives each stdout line.
fn start_fly(dir: &Path, mission: &Path, plan: &PortPlan) -> (Guard, std::sync::mpsc::Receiver<String>) {
    let child = Command::new(env!("CARGO_BIN_EXE_quadform"))
        .args(["fly", "--out"])
        .arg(dir.join("out"))
        .arg("--log")
        .arg(dir.join("flight.tlog"))
        .arg(mission)
        .args(port_args(plan))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn();
    let mut child = match child {
        Ok(c) => c,
        Err(e) => panic!("cannot start quadform fly: {e}"),
    };
    let rx = stdout_lines(&mut child);
    (Guard(child), rx)
}

/// Wait (at most 30 s) for the status line that shows the formation phase with every vehicle
/// armed in offboard: the vehicles are flying.
fn wait_for_formation(lines: &std::sync::mpsc::Receiver<String>) -> Vec<String> {
    let start = Instant::now();
    let mut seen = Vec::new();
    while start.elapsed() < Duration::from_secs(30) {
        match lines.recv_timeout(Duration::from_millis(100)) {
            Ok(line) => {
                let flying = line.contains(" formation ") && line.contains("OFFBOARD×3, 3 armed");
                seen.push(line);
                if flying {
                    return seen;
                }
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
        }
    }
    panic!("no formation phase on stdout within 30 s:\n{}", seen.join("\n"));
}

fn stderr_of(child: &mut Child) -> String {
    let mut s = String::new();
    if let Some(mut e) = child.stderr.take() {
        let _ = std::io::Read::read_to_string(&mut e, &mut s);
    }
    s
}

#[test]
fn ctrl_c_mid_flight_lands_every_vehicle_writes_the_outputs_and_exits_130() {
    let (dir, mission) = setup("ctrl-c", 30.0);
    let plan = common::free_plan(3);
    let (mut fly, lines) = start_fly(&dir, &mission, &plan);
    wait_for_formation(&lines);
    // Let them climb off the ground, so that landing is a real landing.
    std::thread::sleep(Duration::from_secs(2));
    let sent = Instant::now();
    sigint(fly.0.id());
    let status = wait_for(&mut fly.0, Duration::from_secs(30));
    let wall = sent.elapsed().as_secs_f64();
    let stderr = stderr_of(&mut fly.0);
    let Some(status) = status else { panic!("still running 30 s after Ctrl-C:\n{stderr}") };
    // Killed by the signal (no handler) would be code None; a flight that ran on to its 30 s
    // would not exit within the bound.
    assert_eq!(status.code(), Some(130), "{status:?}\n{stderr}");
    assert!(stderr.contains("Ctrl-C: landing every vehicle"), "{stderr}");
    assert!(stderr.contains("error: stopped by Ctrl-C"), "{stderr}");
    // The record is written: the phases end with the landing, the trajectory has the flight.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/summary.json")).unwrap_or_default())
            .unwrap_or(serde_json::Value::Null);
    let phases: Vec<&str> =
        summary["phases"].as_array().map_or(vec![], |p| p.iter().filter_map(|x| x["name"].as_str()).collect());
    assert_eq!(phases, ["preflight", "parameters", "stream", "offboard", "arm", "formation", "land"], "{summary}");
    let formation = summary["phases"][5]["end_s"].as_f64().unwrap_or(f64::NAN)
        - summary["phases"][5]["start_s"].as_f64().unwrap_or(f64::NAN);
    assert!(formation > 1.0 && formation < 25.0, "formation phase {formation} s: stopped early, not at its end");
    let csv = std::fs::read_to_string(dir.join("out/trajectory.csv")).unwrap_or_default();
    assert!(csv.starts_with("t,id,x,y,z,"), "{csv:.200}");
    assert!(csv.lines().count() > 3 * 50, "{} rows", csv.lines().count());
    // And every vehicle came down and disarmed, by its own heartbeats in the .tlog.
    assert_all_down(&read_tlog(&dir.join("flight.tlog")));
    eprintln!("Ctrl-C: exit 130 {wall:.1} s after SIGINT (formation phase {formation:.1} s)");
}

#[test]
fn a_second_ctrl_c_exits_at_once_with_130() {
    let (dir, mission) = setup("ctrl-c-twice", 30.0);
    let plan = common::free_plan(3);
    let (mut fly, lines) = start_fly(&dir, &mission, &plan);
    wait_for_formation(&lines);
    std::thread::sleep(Duration::from_secs(1));
    sigint(fly.0.id());
    // The first one is seen (the handler says so) before the second goes.
    std::thread::sleep(Duration::from_millis(300));
    let sent = Instant::now();
    sigint(fly.0.id());
    let status = wait_for(&mut fly.0, Duration::from_secs(2));
    let wall = sent.elapsed().as_secs_f64();
    let stderr = stderr_of(&mut fly.0);
    let Some(status) = status else { panic!("still running 2 s after the second Ctrl-C:\n{stderr}") };
    assert_eq!(status.code(), Some(130), "{status:?}\n{stderr}");
    assert!(stderr.contains("second Ctrl-C: exiting now"), "{stderr}");
    // At once: no landing was waited for, so nothing was written.
    assert!(!dir.join("out/summary.json").exists());
    eprintln!("second Ctrl-C: exit 130 {wall:.2} s after it");
}

#[test]
fn another_sim_process_is_flown_over_connect_links_and_lands() {
    // Not a failure path: the same external vehicles, reached through three `--connect udpin:`
    // links (vehicle i sends to offboard_remote_base + i), as one would reach PX4 SITL instances.
    let (dir, mission) = setup("connect", 3.0);
    let plan = common::free_plan(3);
    let _sim = start_sim(&plan, &["--vehicles", "3"]);
    let log = dir.join("flight.tlog");
    let mut args: Vec<String> = vec!["fly".into(), "--quiet".into(), "--log".into(), log.display().to_string()];
    for i in 0..3 {
        args.push("--connect".into());
        args.push(format!("udpin:127.0.0.1:{}", plan.vehicle(i).offboard_remote.port()));
    }
    let out = Command::new(env!("CARGO_BIN_EXE_quadform")).args(&args).arg(&mission).stdin(Stdio::null()).output();
    let Ok(out) = out else { panic!("could not run quadform fly") };
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "stderr: {stderr}");
    assert_all_down(&read_tlog(&log));
}

#[test]
fn a_sigkilled_commanders_log_is_read_by_pymavlink_up_to_its_last_moments() {
    // The .tlog is written record by record and flushed every 50 ms of its own time, so a
    // commander killed outright (no handler runs) leaves a log pymavlink reads to the end.
    let (dir, mission) = setup("sigkill", 30.0);
    let plan = common::free_plan(3);
    let (mut fly, lines) = start_fly(&dir, &mission, &plan);
    wait_for_formation(&lines);
    std::thread::sleep(Duration::from_secs(2));
    let killed_unix_s =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
    let status = Command::new("kill").args(["-KILL", &fly.0.id().to_string()]).status();
    assert!(matches!(status, Ok(s) if s.success()), "kill -KILL failed: {status:?}");
    let status = wait_for(&mut fly.0, Duration::from_secs(5));
    assert!(status.is_some_and(|s| s.code().is_none()), "killed by the signal: {status:?}");
    let python = common::setup_venv();
    let out = Command::new(&python)
        .arg(common::repo().join("tests/python/read_tlog.py"))
        .arg(dir.join("flight.tlog"))
        .output();
    let Ok(out) = out else { panic!("could not run python") };
    assert!(out.status.success(), "pymavlink failed on the log: {}", String::from_utf8_lossy(&out.stderr));
    let records: Vec<serde_json::Value> =
        String::from_utf8_lossy(&out.stdout).lines().filter_map(|l| serde_json::from_str(l).ok()).collect();
    let setpoints = records.iter().filter(|r| r["type"] == "SET_ATTITUDE_TARGET").count();
    let last_s = records.last().and_then(|r| r["t"].as_f64()).unwrap_or(0.0);
    eprintln!(
        "SIGKILL: {} messages, {setpoints} setpoints; the last {:.3} s before the kill",
        records.len(),
        killed_unix_s - last_s
    );
    assert!(setpoints > 200, "the formation phase is in the log: {setpoints} setpoints");
    assert!(killed_unix_s - last_s < 0.5, "the log ends {:.3} s before the kill", killed_unix_s - last_s);
}

/// `quadform fly --external` (vehicles of another process on `plan`) with stdout piped.
fn start_fly_external(dir: &Path, mission: &Path, plan: &PortPlan, log: &str, extra: &[&str]) -> Guard {
    let child = Command::new(env!("CARGO_BIN_EXE_quadform"))
        .args(["fly", "--external", "--quiet", "--log"])
        .arg(dir.join(log))
        .args(extra)
        .arg(mission)
        .args(port_args(plan))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn();
    match child {
        Ok(c) => Guard(c),
        Err(e) => panic!("cannot start quadform fly: {e}"),
    }
}

#[test]
fn a_sigkilled_commanders_vehicles_fail_safe_and_a_restarted_one_takes_them_over_and_lands_them() {
    // Two processes as in the field: the vehicles (`quadform sim`) and the commander. The
    // commander is SIGKILLed in formation; the vehicles' own failsafe must catch them (each says
    // so on its link); a new commander with --resume takes them over in the air, flies the
    // mission and lands them.
    let (dir, mission) = setup_for_link_loss("resume", 8.0);
    let plan = common::free_plan(3);
    let _sim = start_sim(&plan, &["--mission", mission.to_str().unwrap_or_default()]);
    // Hold 25 s (PX4's longest COM_FAIL_ACT_T) before the failsafe lands them: the test starts
    // two commanders after the kill, and the vehicles must still be in the air for the second.
    std::thread::sleep(Duration::from_millis(500));
    let setter = std::net::UdpSocket::bind(("127.0.0.1", 0)).unwrap_or_else(|e| panic!("bind: {e}"));
    for i in 0..3u8 {
        send_as_gcs(&setter, plan.vehicle(usize::from(i)).offboard_bind, &param_set(i + 1, "COM_FAIL_ACT_T", 25.0));
    }
    let mut first = start_fly_external(&dir, &mission, &plan, "first.tlog", &[]);
    // In formation: the first commander's log shows every vehicle armed in offboard.
    wait_all_armed(&dir.join("first.tlog"));
    std::thread::sleep(Duration::from_secs(4));
    let status = Command::new("kill").args(["-KILL", &first.0.id().to_string()]).status();
    assert!(matches!(status, Ok(s) if s.success()), "kill -KILL failed: {status:?}");
    assert!(wait_for(&mut first.0, Duration::from_secs(5)).is_some(), "the first commander did not die");
    let killed = Instant::now();

    // The vehicles' offboard links now talk to nobody: listen where the commander was.
    let sockets: Vec<std::net::UdpSocket> = (0..3)
        .map(|i| {
            let port = plan.offboard_remote_base + i;
            let s = std::net::UdpSocket::bind(("127.0.0.1", port)).unwrap_or_else(|e| panic!("bind {port}: {e}"));
            let _ = s.set_nonblocking(true);
            s
        })
        .collect();
    let mut failsafe_s = [None; 3];
    let mut buf = [0u8; 2048];
    let mut frames = Vec::new();
    while killed.elapsed() < Duration::from_millis(2500) {
        std::thread::sleep(Duration::from_millis(5));
        for (i, s) in sockets.iter().enumerate() {
            while let Ok(n) = s.recv(&mut buf) {
                frames.clear();
                decode_datagram(&buf[..n], &mut frames);
                for f in &frames {
                    if let Inbound::Message { message, .. } = f {
                        if let MavMessage::STATUSTEXT(t) = &**message {
                            if t.text.to_str().unwrap_or("").contains("offboard lost") {
                                failsafe_s[i].get_or_insert(killed.elapsed().as_secs_f64());
                            }
                        }
                    }
                }
            }
        }
    }
    drop(sockets);
    eprintln!(
        "SIGKILL in formation: the vehicles said \"offboard lost\" {failsafe_s:?} s after the kill (COM_OF_LOSS_T 0.3 s)"
    );
    for (i, f) in failsafe_s.iter().enumerate() {
        let f = f.unwrap_or_else(|| panic!("vehicle {} never failed safe", i + 1));
        assert!(f <= 0.8, "vehicle {} failed safe {f} s after the kill", i + 1);
    }

    // A restarted commander without --resume refuses them, and says how to take them over.
    let mut refusing = start_fly_external(&dir, &mission, &plan, "refused.tlog", &[]);
    let code = wait_for(&mut refusing.0, Duration::from_secs(20)).and_then(|s| s.code());
    let err = stderr_of(&mut refusing.0);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("already armed") && err.contains("--resume"), "{err}");
    drop(refusing);

    // With --resume it takes them over, flies the mission and lands them.
    let mut second = start_fly_external(&dir, &mission, &plan, "second.tlog", &["--resume"]);
    let status = wait_for(&mut second.0, Duration::from_secs(60));
    let err = stderr_of(&mut second.0);
    assert_eq!(status.and_then(|s| s.code()), Some(0), "the resumed flight failed: {err}");
    let log = dir.join("second.tlog");
    assert_all_down(&read_tlog(&log));
    // No jump: each vehicle's first setpoints ask for about the attitude it has.
    let frames = common::tlog_frames(&log);
    let mut worst_deg: f64 = 0.0;
    for id in 1..=3u8 {
        let mut attitude = None;
        let mut checked = 0;
        for (_, f) in &frames {
            let Inbound::Message { header, message, .. } = f else { continue };
            match &**message {
                MavMessage::ATTITUDE_QUATERNION(a) if header.system_id == u32::from(id) => {
                    attitude = Some(nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                        f64::from(a.q1),
                        f64::from(a.q2),
                        f64::from(a.q3),
                        f64::from(a.q4),
                    )));
                }
                MavMessage::SET_ATTITUDE_TARGET(t) if t.target_system == id && checked < 100 => {
                    let Some(have) = attitude else { continue };
                    let want = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                        f64::from(t.q[0]),
                        f64::from(t.q[1]),
                        f64::from(t.q[2]),
                        f64::from(t.q[3]),
                    ));
                    worst_deg = worst_deg.max(have.angle_to(&want).to_degrees());
                    checked += 1;
                }
                _ => {}
            }
        }
        assert!(checked == 100, "vehicle {id}: {checked} setpoints");
    }
    eprintln!("--resume: the first 100 setpoints to each vehicle within {worst_deg:.2}° of its attitude; all landed");
    assert!(worst_deg < 5.0, "a setpoint {worst_deg}° from the vehicle's attitude");
}

/// As [`setup`], for a flight that loses a link: the leader's feed-forward (the solved one rings
/// over UDP, and a vehicle left on a ringing setpoint drifts far) and a short offboard-loss
/// timeout, as a mission that expects to lose its commander should have (docs/reliability.md).
fn setup_for_link_loss(test: &str, duration_s: f64) -> (PathBuf, PathBuf) {
    let (dir, mission) = setup(test, duration_s);
    let text = std::fs::read_to_string(&mission)
        .unwrap_or_default()
        .replace("approach_accel_mps2 = 3.0", "approach_accel_mps2 = 3.0\ncentre_feedforward = \"leader\"")
        + "\n[limits]\noffboard_loss_timeout_s = 0.3\n";
    let _ = std::fs::write(&mission, text);
    (dir, mission)
}

/// Wait (30 s at most) until the commander's .tlog shows vehicles 1–3 armed: in formation.
fn wait_all_armed(log: &Path) {
    let start = Instant::now();
    loop {
        assert!(start.elapsed() < Duration::from_secs(30), "the flight never formed up");
        std::thread::sleep(Duration::from_millis(500));
        let last = read_tlog(log);
        let armed = (1..=3u32).filter(|id| {
            last.get(id)
                .and_then(|v| v.heartbeat)
                .is_some_and(|(m, _)| m.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED))
        });
        if armed.count() == 3 {
            return;
        }
    }
}

/// Over real UDP, two processes: vehicle 2's offboard link is blacked out for 2.5 s in
/// formation (MAV_CMD_INJECT_FAILURE of its MAVLink signal, from the ground-station port, as
/// MAVSDK's failure plugin sends it). It fails safe and holds; `quadform fly` drops it, sends it
/// to Hold, hears it again when the link comes back, takes it back into its slot, flies the
/// mission and lands all three.
#[test]
fn a_vehicle_whose_link_blacks_out_is_taken_back_into_the_formation_over_udp() {
    let (dir, mission) = setup_for_link_loss("rejoin", 16.0);
    let plan = common::free_plan(3);
    let _sim = start_sim(&plan, &["--vehicles", "3"]);
    std::thread::sleep(Duration::from_millis(500));
    let gcs = std::net::UdpSocket::bind(("127.0.0.1", 0)).unwrap_or_else(|e| panic!("bind: {e}"));
    let vehicle2 = plan.vehicle(1).gcs_bind;
    send_as_gcs(&gcs, vehicle2, &param_set(2, "SYS_FAILURE_EN", 1.0));
    let out_dir = dir.join("out");
    let out = out_dir.to_str().unwrap_or_default();
    let mut fly = start_fly_external(&dir, &mission, &plan, "flight.tlog", &["--out", out]);
    // In formation: every vehicle armed in the commander's log; then 2 s more.
    wait_all_armed(&dir.join("flight.tlog"));
    std::thread::sleep(Duration::from_secs(2));
    send_as_gcs(&gcs, vehicle2, &mavlink_signal(2, true));
    std::thread::sleep(Duration::from_millis(2500));
    send_as_gcs(&gcs, vehicle2, &mavlink_signal(2, false));
    let status = wait_for(&mut fly.0, Duration::from_secs(60));
    let err = stderr_of(&mut fly.0);
    assert_eq!(status.and_then(|s| s.code()), Some(0), "the flight failed: {err}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap_or_default())
            .unwrap_or(serde_json::Value::Null);
    let events: Vec<(f64, String)> = summary["commander"]["events"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter(|e| e["vehicle"].as_u64() == Some(2))
                .map(|e| (e["t_s"].as_f64().unwrap_or(f64::NAN), e["text"].as_str().unwrap_or("").to_string()))
                .collect()
        })
        .unwrap_or_default();
    eprintln!("vehicle 2 over UDP: {events:?}");
    let at = |what: &str| events.iter().find(|(_, t)| t.contains(what)).map(|(t, _)| *t);
    let (left, taken, back) = (at("left the formation"), at("taking it back"), at("back in OFFBOARD"));
    let (Some(left), Some(taken), Some(back)) = (left, taken, back) else {
        panic!("vehicle 2 was not dropped and taken back: {events:?}")
    };
    assert!(left < taken && taken < back, "{events:?}");
    // Heard again for 2 s after its link came back (2.5 s after the blackout, about 2 s after
    // the drop), then OFFBOARD after the stream of setpoints.
    assert!(taken - left > 2.0 && taken - left < 6.0, "taken back {:.2} s after the drop", taken - left);
    let end_error = summary["formation_error_m"]["end"].as_f64().unwrap_or(f64::NAN);
    assert!(end_error < 0.05, "formation error at the end {end_error} m: {summary}");
    assert_all_down(&read_tlog(&dir.join("flight.tlog")));
}
