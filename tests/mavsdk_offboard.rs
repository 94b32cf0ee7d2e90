//! MAVSDK flies a `quadform sim --autopilot px4` vehicle through offboard attitude control:
//! MAVSDK-Python 3.17.4 and the mavsdk_server its wheel ships (pinned in
//! tests/python/requirements-mavsdk.txt, installed into `<target>/pyenv-mavsdk` by
//! `tests/python/setup_venv.sh mavsdk` when missing) run tests/python/mavsdk_offboard.py:
//! connect, health, arm, `offboard.start()`, a climb and an altitude hold on attitude + thrust
//! setpoints, `offboard.stop()`, `action.land()`, landed and disarmed. The script asserts the
//! figures (altitude held, OFFBOARD and in air throughout, HOLD after the stop, landed where it
//! took off) and prints them.
//!
//! Ports: a block of this test's own (`common::free_plan`); MAVSDK listens with
//! `udpin://127.0.0.1:<offboard remote>` where the vehicle's offboard link sends, and
//! mavsdk_server's gRPC API is on a port of the same block.

mod common;
use common::clients::{run, sim_args, ClientRun};
use common::{free_plan, setup_client_venv};

use std::time::Duration;

#[test]
fn mavsdk_flies_a_px4_vehicle_in_offboard_attitude_control() {
    let python = setup_client_venv("mavsdk");
    let plan = free_plan(1);
    // free_plan uses base .. base + 120 of its block; the gRPC port is the block's own too.
    let grpc_port = plan.offboard_bind_base + 190;
    let scratch = common::clients::scratch_dir("mavsdk-offboard");
    let server_log = scratch.join("mavsdk_server.log");
    let stdout = run(ClientRun {
        name: "mavsdk-offboard",
        sim_args: sim_args(&plan, 1, "px4", 100),
        python: &python,
        script: "tests/python/mavsdk_offboard.py",
        script_args: vec![
            "--port".into(),
            plan.offboard_remote_base.to_string(),
            "--grpc-port".into(),
            grpc_port.to_string(),
            "--timeout".into(),
            "80".into(),
        ],
        env: vec![("MAVSDK_SERVER_LOG".into(), server_log.display().to_string())],
        limit: Duration::from_secs(90),
    });
    assert!(stdout.contains("PASS: mavsdk 3.17.4"), "{stdout}");
    // Kept when the run fails (mavsdk_server's log); `run` panics before this.
    let _ = std::fs::remove_dir_all(&scratch);
}
