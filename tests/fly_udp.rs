//! `quadform fly` end to end: the binary flies the embedded simulator over real loopback UDP
//! through the whole sequence and writes what happened.

mod common;

use std::ffi::OsStr;
use std::path::Path;
use std::process::Command;

/// `quadform fly --quiet` of `mission` with `extra` arguments on the embedded simulator (free
/// ports), writing `dir`/out and `dir`/flight.tlog; it must succeed. Its summary.json.
fn fly(dir: &Path, mission: &Path, extra: &[&OsStr]) -> serde_json::Value {
    let plan = common::free_plan(3);
    let out = Command::new(env!("CARGO_BIN_EXE_quadform"))
        .args(["fly", "--quiet", "--out"])
        .arg(dir.join("out"))
        .arg("--log")
        .arg(dir.join("flight.tlog"))
        .args(extra)
        .arg(mission)
        .args(["--offboard-bind-base", &plan.offboard_bind_base.to_string()])
        .args(["--offboard-remote-base", &plan.offboard_remote_base.to_string()])
        .args(["--gcs-bind-base", &plan.gcs_bind_base.to_string()])
        .args(["--gcs-remote-port", &plan.gcs_remote_port.to_string()])
        .output();
    let Ok(out) = out else { panic!("could not run quadform fly") };
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "quadform fly {extra:?} failed: {stderr}");
    serde_json::from_str(&std::fs::read_to_string(dir.join("out/summary.json")).unwrap_or_default())
        .unwrap_or(serde_json::Value::Null)
}

/// What tests/python/inspect_tlog.py (pymavlink) reads in the .tlog at `path`.
fn inspect_tlog(path: &Path) -> serde_json::Value {
    let python = common::setup_venv();
    let inspect = Command::new(&python).arg(common::repo().join("tests/python/inspect_tlog.py")).arg(path).output();
    let Ok(inspect) = inspect else { panic!("could not run python") };
    assert!(inspect.status.success(), "{}", String::from_utf8_lossy(&inspect.stderr));
    serde_json::from_slice(&inspect.stdout).unwrap_or(serde_json::Value::Null)
}

#[test]
fn fly_takes_off_forms_up_lands_and_writes_its_outputs() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fly-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::create_dir_all(&dir);
    let mission = dir.join("fly-test.toml");
    let _ = std::fs::write(&mission, common::three_vehicle_mission("fly-test", 5.0));
    let summary = fly(&dir, &mission, &[]);
    let phases: Vec<&str> =
        summary["phases"].as_array().map_or(vec![], |p| p.iter().filter_map(|x| x["name"].as_str()).collect());
    assert_eq!(phases, ["preflight", "parameters", "stream", "offboard", "arm", "formation", "land"], "{summary}");
    // It formed up over UDP: the formation error at the end of the formation phase is small.
    let end = summary["formation_error_m"]["end"].as_f64().unwrap_or(f64::NAN);
    assert!(end < 0.2, "formation error at the end: {end} m");
    // The commander measured itself: every vehicle's link by TIMESYNC (loopback: well under
    // 50 ms), its setpoints at the mission's 50 Hz, nothing dropped.
    let commander = &summary["commander"];
    for id in ["1", "2", "3"] {
        let rtt_ms = commander["round_trip_ms"][id].as_f64().unwrap_or(f64::NAN);
        assert!((0.0..50.0).contains(&rtt_ms), "vehicle {id} round trip {rtt_ms} ms: {commander}");
        let rate = commander["setpoint_rate_hz"][id].as_f64().unwrap_or(0.0);
        assert!((rate - 50.0).abs() < 2.5, "vehicle {id} setpoints {rate} Hz: {commander}");
    }
    assert_eq!(commander["datagrams_dropped"], 0, "{commander}");
    assert!(commander["tick_us"]["count"].as_u64().unwrap_or(0) > 200, "{commander}");
    let csv = std::fs::read_to_string(dir.join("out/trajectory.csv")).unwrap_or_default();
    assert!(csv.starts_with("t,id,x,y,z,vx,vy,vz,qw,qx,qy,qz,wx,wy,wz,thrust,ref_x,ref_y,ref_z\n"));
    // pymavlink reads the .tlog: the GCS heartbeat, and setpoints that are all valid, for the
    // right targets, at the configured 50 Hz (within 10 %).
    let report = inspect_tlog(&dir.join("flight.tlog"));
    assert!(report["gcs_heartbeats"].as_u64().unwrap_or(0) >= 3, "{report}");
    assert_eq!(report["bad_count"], 0, "{report}");
    assert_eq!(report["targets"], serde_json::json!([1, 2, 3]), "{report}");
    for id in ["1", "2", "3"] {
        let rate = report["rates_hz"][id].as_f64().unwrap_or(0.0);
        assert!((rate - 50.0).abs() <= 5.0, "vehicle {id} setpoint rate {rate} Hz: {report}");
    }
    // Every vehicle climbed to the formation's height (NED z ≈ −2).
    let last_rows: Vec<Vec<f64>> =
        csv.lines().rev().take(3).map(|l| l.split(',').filter_map(|v| v.parse().ok()).collect()).collect();
    for r in &last_rows {
        assert!(r.len() == 19 && (r[4] + 2.0).abs() < 0.2, "{r:?}");
    }
}

/// `fly --signing-key` on the embedded simulator: the vehicles get the same key, the flight
/// flies with nothing refused, every frame on the wire is signed, and pymavlink still reads the
/// .tlog.
#[test]
fn a_signed_fly_over_udp_flies_with_every_frame_signed() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fly-signed-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::create_dir_all(&dir);
    let mission = dir.join("fly-signed.toml");
    // 5 s of formation: the end error is then the settled one (after 3 s a follower could
    // still be swinging in, 0.21 m once in CI), and this test is about the signing.
    let _ = std::fs::write(&mission, common::three_vehicle_mission("fly-signed", 5.0));
    let key = dir.join("key");
    let _ = std::fs::write(&key, [0xC3u8; 32]);
    let summary = fly(&dir, &mission, &[OsStr::new("--signing-key"), key.as_os_str()]);
    let refused = &summary["commander"]["frames_refused"];
    for kind in ["unsigned", "bad_signature", "replay", "old_stream", "other_peer"] {
        assert_eq!(refused[kind], 0, "{kind}: {refused}");
    }
    let end = summary["formation_error_m"]["end"].as_f64().unwrap_or(f64::NAN);
    assert!(end < 0.2, "formation error at the end: {end} m");
    // Every frame in the log, sent and received, carries the signed flag.
    let log = std::fs::read(dir.join("flight.tlog")).unwrap_or_default();
    let (mut signed, mut unsigned) = (0u64, 0u64);
    quadform_sim::link::codec::for_each_frame(&log, |frame, _| {
        if frame.get(2).is_some_and(|f| f & 1 == 1) {
            signed += 1;
        } else {
            unsigned += 1;
        }
    });
    println!("signed fly: {signed} frames in the .tlog, {unsigned} unsigned; formation error at the end {end:.4} m; refused {refused}");
    assert!(signed > 1000 && unsigned == 0, "{signed} signed, {unsigned} unsigned");
    let report = inspect_tlog(&dir.join("flight.tlog"));
    assert_eq!(report["bad_count"], 0, "{report}");
    assert_eq!(report["targets"], serde_json::json!([1, 2, 3]), "{report}");
}
