//! Running the real binary from a test: port options for a [`PortPlan`], a child killed when
//! the test ends, waiting with a limit, Ctrl-C, and a test ground station's datagram.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

use mavlink::dialects::common::MavMessage;
use quadform_sim::link::PortPlan;

/// The `--*-base` options that put quadform's vehicles (or its embedded simulator) on `plan`.
pub fn port_args(plan: &PortPlan) -> Vec<String> {
    vec![
        "--offboard-bind-base".into(),
        plan.offboard_bind_base.to_string(),
        "--offboard-remote-base".into(),
        plan.offboard_remote_base.to_string(),
        "--gcs-bind-base".into(),
        plan.gcs_bind_base.to_string(),
        "--gcs-remote-port".into(),
        plan.gcs_remote_port.to_string(),
    ]
}

/// A child process that is killed (by its handle) when the test ends, however it ends.
pub struct Guard(pub Child);

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Wait for `child` to exit, at most `limit`; None if it is still running then.
pub fn wait_for(child: &mut Child, limit: Duration) -> Option<ExitStatus> {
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

/// SIGINT to `pid`, as Ctrl-C in a terminal sends it.
pub fn sigint(pid: u32) {
    let status = Command::new("kill").args(["-INT", &pid.to_string()]).status();
    assert!(matches!(status, Ok(s) if s.success()), "kill -INT {pid} failed: {status:?}");
}

/// One MAVLink message from a test ground station (system 254) to `to`.
pub fn send_as_gcs(socket: &std::net::UdpSocket, to: std::net::SocketAddr, message: &MavMessage) {
    let mut bytes = Vec::new();
    quadform_sim::link::codec::encode(
        mavlink::MavHeader { system_id: 254, component_id: 190, sequence: 0 },
        message,
        &mut bytes,
    );
    let _ = socket.send_to(&bytes, to);
}

/// PARAM_SET of `name` = `value` (REAL32 on the wire, as PX4's C cast) for vehicle `system`.
pub fn param_set(system: u8, name: &str, value: f32) -> MavMessage {
    MavMessage::PARAM_SET(mavlink::dialects::common::PARAM_SET_DATA {
        param_value: value,
        target_system: system,
        target_component: 1,
        param_id: name.into(),
        param_type: mavlink::dialects::common::MavParamType::MAV_PARAM_TYPE_REAL32,
    })
}

/// MAV_CMD_INJECT_FAILURE of the MAVLink signal (FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, 105), `off`
/// (FAILURE_TYPE_OFF) or ok, for vehicle `system` (it needs SYS_FAILURE_EN = 1 first).
pub fn mavlink_signal(system: u8, off: bool) -> MavMessage {
    MavMessage::COMMAND_LONG(mavlink::dialects::common::COMMAND_LONG_DATA {
        target_system: system,
        target_component: 1,
        command: mavlink::dialects::common::MavCmd::MAV_CMD_INJECT_FAILURE,
        param1: 105.0,
        param2: if off { 1.0 } else { 0.0 },
        ..Default::default()
    })
}

/// Each line `child` prints on its (piped) stdout, as it prints it, from a thread of its own.
pub fn stdout_lines(child: &mut Child) -> std::sync::mpsc::Receiver<String> {
    let (tx, rx) = std::sync::mpsc::channel();
    if let Some(stdout) = child.stdout.take() {
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    return;
                }
            }
        });
    }
    rx
}
