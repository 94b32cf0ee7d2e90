//! MAVProxy, as a ground station, against `quadform sim` vehicles: MAVProxy 1.8.75 (pinned with
//! every package it gets in tests/python/requirements-mavproxy.txt, installed into
//! `<target>/pyenv-mavproxy` by `tests/python/setup_venv.sh mavproxy` when missing) on a pty
//! driven by pexpect, run by tests/python/mavproxy_interop.py, which also listens on the
//! vehicle's offboard link with pymavlink to check MAVProxy's figures against the vehicle's.
//!
//! - `px4`: the parameter download in under 3 s (the simulator NAKs MAVLink FTP, so MAVProxy
//!   falls back to PARAM_REQUEST_LIST at once), PX4's byte-wise INT32 `COM_OBL_RC_ACT` shown as
//!   its integer and set, `SYS_FAILURE_EN` set to 1 and read back.
//! - `ardupilot`: ArduCopter's mode names (STABILIZE at boot), `mode guided`, `arm throttle`,
//!   `takeoff 3` to 3 m, `mode land`, disarmed on the ground — the session of ArduPilot SITL.
//!
//! Ports: a block of each test's own (`common::free_plan`). MAVProxy listens with
//! `--master=udpin:127.0.0.1:<gcs remote>`, where the vehicle's ground-station link sends (an
//! `ardupilot` vehicle's plan moves with the bases: instance 0 sends to the `--gcs-remote-port`).

mod common;
use common::clients::{run, scratch_dir, sim_args, ClientRun};
use common::{free_plan, setup_client_venv};

use std::time::Duration;

fn mavproxy(stack: &str) -> String {
    let python = setup_client_venv("mavproxy");
    let plan = free_plan(1);
    let name = format!("mavproxy-{stack}");
    let workdir = scratch_dir(&name);
    let stdout = run(ClientRun {
        name: &name,
        sim_args: sim_args(&plan, 1, stack, 100),
        python: &python,
        script: "tests/python/mavproxy_interop.py",
        script_args: vec![
            "--stack".into(),
            stack.into(),
            "--gcs-port".into(),
            plan.gcs_remote_port.to_string(),
            "--offboard-port".into(),
            plan.offboard_remote_base.to_string(),
            "--workdir".into(),
            workdir.display().to_string(),
            "--max-param-s".into(),
            "3".into(),
            "--timeout".into(),
            "80".into(),
        ],
        env: Vec::new(),
        limit: Duration::from_secs(90),
    });
    // Kept when the run fails (MAVProxy's transcript, mav.tlog); `run` panics before this.
    let _ = std::fs::remove_dir_all(&workdir);
    stdout
}

#[test]
fn mavproxy_downloads_and_sets_a_px4_vehicles_parameters() {
    let stdout = mavproxy("px4");
    assert!(stdout.contains("PASS: MAVProxy 1.8.75, px4: "), "{stdout}");
}

#[test]
fn mavproxy_flies_an_ardupilot_vehicle_through_takeoff_and_land() {
    let stdout = mavproxy("ardupilot");
    assert!(stdout.contains("PASS: MAVProxy 1.8.75, ardupilot: "), "{stdout}");
}
