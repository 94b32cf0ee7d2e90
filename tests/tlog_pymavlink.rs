//! pymavlink reads what `quadform::record::tlog::TlogWriter` writes: a few HEARTBEATs and an
//! ATTITUDE with distinct timestamps, once complete and once cut in the middle of its last
//! record (a process killed mid-write; see the note on the torn record's type below). tests/python/read_tlog.py prints every message
//! pymavlink finds (its type and `_timestamp`), and the test checks them here. The venv is the
//! one of tests/pymavlink_interop.rs: tests/python/setup_venv.sh into `<target>/pyenv`.

mod common;
use common::{repo, setup_venv};

use std::path::Path;
use std::process::{Command, Stdio};

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use quadform::record::tlog::TlogWriter;
use quadform_sim::link::codec::encode;

fn heartbeat(status: MavState) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0x0006_0000,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: status,
        mavlink_version: 3,
    })
}

fn attitude() -> MavMessage {
    MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: 4321,
        roll: 0.1,
        pitch: -0.2,
        yaw: 1.5,
        rollspeed: 0.0,
        pitchspeed: 0.0,
        yawspeed: 0.0,
    })
}

#[test]
fn pymavlink_reads_complete_and_crashed_logs() {
    // (timestamp µs, message); the last record is the one the crashed copy tears. It is of a
    // type seen before: pymavlink 2.4.50's .tlog reader (mavmmaplog) raises AttributeError in
    // init_arrays when a torn last record is the first of its message type.
    let t0: u64 = 1_700_000_000_123_456;
    let messages: Vec<(u64, &str, MavMessage)> = vec![
        (t0, "HEARTBEAT", heartbeat(MavState::MAV_STATE_STANDBY)),
        (t0 + 250_001, "ATTITUDE", attitude()),
        (t0 + 1_000_017, "HEARTBEAT", heartbeat(MavState::MAV_STATE_ACTIVE)),
        (t0 + 1_700_333, "HEARTBEAT", heartbeat(MavState::MAV_STATE_ACTIVE)),
    ];
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"));
    let full = dir.join(format!("tlog-pymavlink-{}.tlog", std::process::id()));
    let torn = dir.join(format!("tlog-pymavlink-{}-crashed.tlog", std::process::id()));

    let mut writer = TlogWriter::create(&full).unwrap_or_else(|e| panic!("create {}: {e}", full.display()));
    let mut last_record = 0;
    for (seq, (t_us, _, message)) in messages.iter().enumerate() {
        let mut frame = Vec::new();
        encode(MavHeader { system_id: 1, component_id: 1, sequence: seq as u8 }, message, &mut frame);
        let n = writer.record_datagram(*t_us, &frame).unwrap_or_else(|e| panic!("record: {e}"));
        assert_eq!(n, 1);
        last_record = 8 + frame.len();
    }
    // into_inner flushes the BufWriter; dropping the File closes it.
    let _file = writer.into_inner().unwrap_or_else(|e| panic!("flush {}: {e}", full.display()));
    let bytes = std::fs::read(&full).unwrap_or_else(|e| panic!("read {}: {e}", full.display()));
    let cut = bytes.len() - last_record / 2;
    std::fs::write(&torn, &bytes[..cut]).unwrap_or_else(|e| panic!("write {}: {e}", torn.display()));

    let python = setup_venv();
    let out = Command::new(&python)
        .arg(repo().join("tests/python/read_tlog.py"))
        .arg(&full)
        .arg(&torn)
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("run {}: {e}", python.display()));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "read_tlog.py failed ({}):\n{stdout}\n{stderr}", out.status);

    let mut seen: Vec<(String, String, f64)> = Vec::new();
    for line in stdout.lines() {
        let v: serde_json::Value =
            serde_json::from_str(line).unwrap_or_else(|e| panic!("not JSON ({e}): {line}\n{stderr}"));
        seen.push((
            v["file"].as_str().unwrap_or_default().to_string(),
            v["type"].as_str().unwrap_or_default().to_string(),
            v["t"].as_f64().unwrap_or(f64::NAN),
        ));
    }
    for (path, expected) in [(&full, &messages[..]), (&torn, &messages[..messages.len() - 1])] {
        let path = path.display().to_string();
        let got: Vec<_> = seen.iter().filter(|(f, _, _)| *f == path).collect();
        assert_eq!(got.len(), expected.len(), "{path}: pymavlink read {got:?}\n{stderr}");
        for ((_, ty, t), (t_us, want_ty, _)) in got.iter().zip(expected) {
            assert_eq!(ty, want_ty, "{path}: {got:?}");
            let want_t = *t_us as f64 / 1e6;
            assert!((t - want_t).abs() < 1e-3, "{path}: {ty} at {t}, want {want_t}");
        }
    }
    let _ = std::fs::remove_file(&full);
    let _ = std::fs::remove_file(&torn);
}
