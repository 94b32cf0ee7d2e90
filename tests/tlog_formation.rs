//! tests/python/tlog_formation.py on a .tlog made here (quadform's own TlogWriter and codec),
//! whose answer is known: three vehicles moving together at 0.5 m/s north, follower 2 pushed
//! 0.3 m east for the first 1.5 s of form-up and follower 3 pushed 3 cm north for 0.1 s on the
//! circle. The formation error is then 0.2 m (2/3 of the push: the centroid moves by 1/3 of it),
//! 0 and 2 cm; the script must find the start of form-up from the arming, the end from NAV_LAND,
//! and say so. Then the failures: a mission vehicle missing from the log, and a log without
//! arming, exit 2 naming the problem.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use quadform::record::tlog::TlogWriter;
use quadform_sim::link::codec::encode;

const MISSION: &str = r#"
[mission]
name = "tlog-formation-test"
duration_s = 3.0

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
topology = "complete"

[leader_trajectory]
kind = "circle"
center_m = [0.0, 0.0, -2.0]
radius_m = 1.0
angular_rate_radps = 1.0
start_s = 1.0
ramp_s = 1.0

[[vehicle]]
id = 1

[[vehicle]]
id = 2
position_m = [1.0, 0.0, -2.0]
offset_m = [1.0, 0.0, 0.0]

[[vehicle]]
id = 3
position_m = [0.0, 1.0, -2.0]
offset_m = [0.0, 1.0, 0.0]
"#;

/// Vehicle time (ms) of the ARM ACKs: t = 0 of form-up. NAV_LAND at 4000: 3 s of formation.
const ARM_MS: u32 = 1000;
const LAND_MS: u32 = 4000;

fn heartbeat(armed: bool, gcs: bool) -> MavMessage {
    let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0x0006_0000,
        mavtype: if gcs { MavType::MAV_TYPE_GCS } else { MavType::MAV_TYPE_QUADROTOR },
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn command(target: u8, command: MavCmd) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 1.0,
        param2: 0.0,
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
        command,
        target_system: target,
        target_component: 1,
        confirmation: 0,
    })
}

fn setpoint(target: u8) -> MavMessage {
    MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        time_boot_ms: 0,
        q: [1.0, 0.0, 0.0, 0.0],
        body_roll_rate: 0.0,
        body_pitch_rate: 0.0,
        body_yaw_rate: 0.0,
        thrust: 0.5,
        target_system: target,
        target_component: 1,
        type_mask: AttitudeTargetTypemask::empty(),
    })
}

/// Where vehicle `id` (offset `slot`) is at vehicle time `ms`.
fn position(id: u8, slot: [f32; 3], ms: u32) -> [f32; 3] {
    let t = f64::from(ms) / 1000.0;
    let mut p = [(0.5 * t) as f32 + slot[0], slot[1], -2.0 + slot[2]];
    let formation_ms = ms as i64 - ARM_MS as i64;
    if id == 2 && (0..1500).contains(&formation_ms) {
        p[1] += 0.3;
    }
    if id == 3 && (2500..2600).contains(&formation_ms) {
        p[0] += 0.03;
    }
    p
}

/// The synthetic flight: 100 Hz LOCAL_POSITION_NED (vehicle 2's twice, as a vehicle answering
/// two ports would), a 50 Hz commander tick, arming at ARM_MS (if `arm`), NAV_LAND at LAND_MS.
fn write_log(path: &Path, arm: bool) {
    let slots: [(u8, [f32; 3]); 3] = [(1, [0.0, 0.0, 0.0]), (2, [1.0, 0.0, 0.0]), (3, [0.0, 1.0, 0.0])];
    let t0_us: u64 = 1_700_000_000_000_000;
    let mut w = TlogWriter::create(path).unwrap_or_else(|e| panic!("create {}: {e}", path.display()));
    let mut seq = 0u8;
    let mut put = |ms: u32, system_id: u8, component_id: u8, m: &MavMessage| {
        let mut frame = Vec::new();
        encode(MavHeader { system_id: system_id.into(), component_id, sequence: seq }, m, &mut frame);
        seq = seq.wrapping_add(1);
        // The commander's log time runs 3 ms behind the vehicles' clock (transport).
        let n = w.record_datagram(t0_us + u64::from(ms) * 1000 + 3000, &frame).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(n, 1);
    };
    for ms in (0..=LAND_MS + 500).step_by(10) {
        for &(id, slot) in &slots {
            let [x, y, z] = position(id, slot, ms);
            let m = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: ms,
                x,
                y,
                z,
                vx: 0.5,
                vy: 0.0,
                vz: 0.0,
            });
            put(ms, id, 1, &m);
            if id == 2 {
                put(ms, id, 1, &m);
            }
        }
        if ms % 1000 == 0 {
            for &(id, _) in &slots {
                put(ms, id, 1, &heartbeat(arm && ms >= ARM_MS, false));
            }
            put(ms, 255, 190, &heartbeat(false, true));
        }
        if arm && ms == ARM_MS - 20 {
            for &(id, _) in &slots {
                put(ms, 255, 190, &command(id, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM));
            }
        }
        if arm && ms == ARM_MS {
            for &(id, _) in &slots {
                let ack = COMMAND_ACK_DATA {
                    command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    result: MavResult::MAV_RESULT_ACCEPTED,
                };
                put(ms, id, 1, &MavMessage::COMMAND_ACK(ack));
            }
        }
        if ms == LAND_MS {
            for &(id, _) in &slots {
                put(ms, 255, 190, &command(id, MavCmd::MAV_CMD_NAV_LAND));
            }
        } else if ms % 20 == 0 && ms < LAND_MS {
            for &(id, _) in &slots {
                put(ms, 255, 190, &setpoint(id));
            }
        }
    }
    let _ = w.into_inner().unwrap_or_else(|e| panic!("flush {}: {e}", path.display()));
}

fn script(python: &Path, tlog: &Path, mission: &Path) -> std::process::Output {
    Command::new(python)
        .arg(common::repo().join("tests/python/tlog_formation.py"))
        .arg(tlog)
        .arg(mission)
        .arg("--json")
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("run {}: {e}", python.display()))
}

#[test]
fn tlog_formation_measures_a_known_flight_and_refuses_unusable_ones() {
    let dir: PathBuf = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("tlog-formation-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("create {}: {e}", dir.display()));
    let mission = dir.join("mission.toml");
    std::fs::write(&mission, MISSION).unwrap_or_else(|e| panic!("{e}"));
    // The mission is one quadform flies (so the script reads the same file format).
    quadform::mission::Mission::load(&mission).unwrap_or_else(|e| panic!("{e}"));
    let (good, unarmed) = (dir.join("good.tlog"), dir.join("unarmed.tlog"));
    write_log(&good, true);
    write_log(&unarmed, false);
    let python = common::setup_venv();

    let out = script(&python, &good, &mission);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "tlog_formation.py failed ({}): {stderr}", out.status);
    let r: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("not JSON ({e}): {}\n{stderr}", String::from_utf8_lossy(&out.stdout)));
    let num = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    eprintln!(
        "{}",
        serde_json::json!({"samples": r["samples"], "settling_time_s": r["settling_time_s"],
        "circle": r["circle"], "formup": r["formup_start_vehicle_time_ms"], "clock": r["clock"],
        "offset": r["commander_clock_offset_ms"]})
    );
    assert_eq!(r["clock"], "shared", "{r}");
    assert_eq!(r["formup_start_vehicle_time_ms"]["2"], ARM_MS, "{r}");
    // 3 s of formation on a 50 Hz grid: t = 0, 0.02, …, 2.98.
    assert_eq!(r["samples"], 150, "{r}");
    assert_eq!(r["skipped"], 0, "{r}");
    assert!((num(&r["formation_s"]) - 3.0).abs() < 1e-9, "{r}");
    let errors: Vec<f64> = r["error_m"].as_array().map_or(vec![], |a| a.iter().map(num).collect());
    let times: Vec<f64> = r["t_s"].as_array().map_or(vec![], |a| a.iter().map(num).collect());
    assert_eq!(errors.len(), 150);
    for (t, e) in times.iter().zip(&errors) {
        let want = if *t < 1.5 - 1e-9 {
            0.2
        } else if (2.5 - 1e-9..2.6 - 1e-9).contains(t) {
            0.02
        } else {
            0.0
        };
        assert!((e - want).abs() < 1e-5, "error {e} m at t = {t} s, want {want} m");
    }
    assert!((num(&r["settling_time_s"]) - 1.5).abs() < 1e-9, "{r}");
    // The circle from start_s + ramp_s = 2 s: 50 samples, 5 of them at 2 cm: p95 (rank 46.55 of
    // 0..49 sorted) and max are both 2 cm.
    assert_eq!(r["circle"]["samples"], 50, "{r}");
    assert!((num(&r["circle"]["from_s"]) - 2.0).abs() < 1e-12, "{r}");
    assert!((num(&r["circle"]["p95_m"]) - 0.02).abs() < 1e-5, "{r}");
    assert!((num(&r["circle"]["max_m"]) - 0.02).abs() < 1e-5, "{r}");
    // Vehicle time and commander time advance together here (the log is 3 ms behind, always).
    assert!(num(&r["commander_clock_offset_ms"]["max"]).abs() < 0.5, "{r}");
    assert!(num(&r["commander_clock_offset_ms"]["min"]).abs() < 0.5, "{r}");

    // A vehicle the mission has and the log does not.
    let four = dir.join("four.toml");
    let extra = "\n[[vehicle]]\nid = 4\nposition_m = [1.0, 1.0, -2.0]\noffset_m = [1.0, 1.0, 0.0]\n";
    std::fs::write(&four, format!("{MISSION}{extra}")).unwrap_or_else(|e| panic!("{e}"));
    let out = script(&python, &good, &four);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("vehicle(s) [4]"), "{stderr}");

    // Nobody armed.
    let out = script(&python, &unarmed, &mission);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("never reported armed"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}
