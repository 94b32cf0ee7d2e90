//! `quadform fly` over two MAVLink networks on the embedded simulator, over real loopback UDP:
//! six vehicles, three a network (system ids 1–3 on each), one consensus, each vehicle named
//! by its id and address in the outputs, one .tlog per network (docs/commander.md).

mod common;

use std::path::Path;
use std::process::Command;

#[test]
fn fly_flies_two_networks_with_colliding_system_ids_as_one_formation() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fly-networks-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::create_dir_all(&dir);
    let text = std::fs::read_to_string(common::repo().join("mission/swarm-20.toml")).unwrap_or_default();
    let text = text
        .replace("name = \"swarm-20\"", "name = \"two-networks\"")
        .replace("duration_s = 30.0", "duration_s = 6.0")
        .replace("count = 20", "count = 6\nper_network = 3");
    let mission = dir.join("two-networks.toml");
    let _ = std::fs::write(&mission, text);
    // Network 0 on the block's plan for 3 vehicles, network 1 three ports up (inside the block).
    let plan = common::free_plan(6);
    let out = Command::new(env!("CARGO_BIN_EXE_quadform"))
        .args(["fly", "--quiet", "--out"])
        .arg(dir.join("out"))
        .arg("--log")
        .arg(dir.join("flight.tlog"))
        .arg(&mission)
        .args(common::process::port_args(&plan))
        .args(["--network-port-offset", "3"])
        .output();
    let Ok(out) = out else { panic!("could not run quadform fly") };
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "quadform fly failed: {stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/summary.json")).unwrap_or_default())
            .unwrap_or(serde_json::Value::Null);
    let phases: Vec<&str> =
        summary["phases"].as_array().map_or(vec![], |p| p.iter().filter_map(|x| x["name"].as_str()).collect());
    assert_eq!(phases, ["preflight", "parameters", "stream", "offboard", "arm", "formation", "land"], "{summary}");
    let end = summary["formation_error_m"]["end"].as_f64().unwrap_or(f64::NAN);
    assert!(end < 0.2, "formation error at the end: {end} m");
    // Each vehicle by its id, with its address; every one got its setpoints at 50 Hz.
    assert_eq!(
        summary["addresses"],
        serde_json::json!({"1": [0, 1], "2": [0, 2], "3": [0, 3], "4": [1, 1], "5": [1, 2], "6": [1, 3]}),
        "{summary}"
    );
    for id in 1..=6 {
        let rate = summary["commander"]["setpoint_rate_hz"][id.to_string()].as_f64().unwrap_or(0.0);
        assert!((rate - 50.0).abs() < 2.5, "vehicle {id}: {rate} Hz of setpoints");
    }
    let csv = std::fs::read_to_string(dir.join("out/trajectory.csv")).unwrap_or_default();
    assert!(csv.starts_with("t,id,network,system_id,x,"), "{}", &csv[..csv.len().min(200)]);
    let addresses: std::collections::BTreeSet<(String, String, String)> = csv
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some((f.get(1)?.to_string(), f.get(2)?.to_string(), f.get(3)?.to_string()))
        })
        .collect();
    let expect: std::collections::BTreeSet<(String, String, String)> =
        [(1, 0, 1), (2, 0, 2), (3, 0, 3), (4, 1, 1), (5, 1, 2), (6, 1, 3)]
            .iter()
            .map(|(a, b, c)| (a.to_string(), b.to_string(), c.to_string()))
            .collect();
    assert_eq!(addresses, expect);
    // One ordinary .tlog per network, which pymavlink reads: setpoints to systems 1–3 on each.
    let python = common::setup_venv();
    for log in ["flight.tlog", "flight.net1.tlog"] {
        let inspect =
            Command::new(&python).arg(common::repo().join("tests/python/inspect_tlog.py")).arg(dir.join(log)).output();
        let Ok(inspect) = inspect else { panic!("could not run python") };
        assert!(inspect.status.success(), "{log}: {}", String::from_utf8_lossy(&inspect.stderr));
        let report: serde_json::Value = serde_json::from_slice(&inspect.stdout).unwrap_or(serde_json::Value::Null);
        assert_eq!(report["bad_count"], 0, "{log}: {report}");
        assert_eq!(report["targets"], serde_json::json!([1, 2, 3]), "{log}: {report}");
    }
}
