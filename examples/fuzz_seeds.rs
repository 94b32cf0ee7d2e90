//! Writes the seed corpora of the fuzz targets in `fuzz/` (scripts/fuzz.sh runs it when a
//! corpus is empty): real frames, one file per message, as a simulated vehicle and a
//! commander send them.
//!
//! `cargo run --example fuzz_seeds -- fuzz/corpus`. Each file is a mode byte (see the targets:
//! bit 0 landed/flying or preflight/formation, bit 1 clear: the rest is one raw datagram) and
//! frames. `vehicle_datagram/` gets what a ground station or commander sends a vehicle
//! (commands, setpoints, parameter traffic, TIMESYNC, MAVLink 1 too); `commander_telemetry/`
//! gets a simulated vehicle's own telemetry and answers. The mission parser's seeds are the
//! files in mission/ and tests/malformed/, passed to it as they are.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context;
use mavlink::dialects::common::*;
use mavlink::{MavHeader, MavlinkVersion, Message};
use nalgebra::Vector3;
use quadform_sim::autopilot::Autopilot;
use quadform_sim::link::codec::encode;
use quadform_sim::link::{GeoPoint, LinkKind, VehicleNode};
use quadform_sim::{Airframe, AttitudeGains, Ground, Profile, RigidBodyState, Vehicle};

fn command(command: MavCmd, p: [f32; 7]) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    })
}

fn setpoint(thrust: f32) -> MavMessage {
    MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        q: [1.0, 0.0, 0.0, 0.0],
        thrust,
        target_system: 1,
        target_component: 1,
        ..SET_ATTITUDE_TARGET_DATA::default()
    })
}

/// What a commander or a ground station sends a vehicle.
#[allow(deprecated)]
fn to_vehicle() -> Vec<(String, MavMessage)> {
    let z = [0.0; 7];
    let mut m = vec![
        ("setpoint".to_string(), setpoint(0.48)),
        ("arm".into(), command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])),
        ("force-disarm".into(), command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0])),
        ("offboard".into(), command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0])),
        ("hold".into(), command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0])),
        ("takeoff".into(), command(MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 490.0])),
        ("land".into(), command(MavCmd::MAV_CMD_NAV_LAND, z)),
        ("interval".into(), command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [32.0, 1e4, 0.0, 0.0, 0.0, 0.0, 0.0])),
        ("request".into(), command(MavCmd::MAV_CMD_REQUEST_MESSAGE, [242.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])),
        (
            "capabilities".into(),
            command(MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        ),
        ("protocol".into(), command(MavCmd::MAV_CMD_REQUEST_PROTOCOL_VERSION, z)),
        ("home".into(), command(MavCmd::MAV_CMD_GET_HOME_POSITION, z)),
        ("rtl".into(), command(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, z)),
        (
            "command-int".into(),
            MavMessage::COMMAND_INT(COMMAND_INT_DATA {
                command: MavCmd::MAV_CMD_NAV_TAKEOFF,
                target_system: 1,
                target_component: 1,
                z: 490.0,
                ..COMMAND_INT_DATA::default()
            }),
        ),
        (
            "param-list".into(),
            MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA { target_system: 1, target_component: 1 }),
        ),
        (
            "param-read".into(),
            MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: 1,
                target_component: 1,
                param_id: "MPC_THR_HOVER".into(),
            }),
        ),
        (
            "param-set".into(),
            MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: 80.0,
                target_system: 1,
                target_component: 1,
                param_id: "QF_ATT_K3".into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            }),
        ),
        (
            "mission-list".into(),
            MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA { target_system: 1, target_component: 1 }),
        ),
        ("timesync".into(), MavMessage::TIMESYNC(TIMESYNC_DATA { tc1: 0, ts1: 123_456_789 })),
        ("heartbeat".into(), quadform::commander::flight::gcs_heartbeat()),
    ];
    m.push((
        "ping".into(),
        MavMessage::PING(PING_DATA { time_usec: 1, seq: 1, target_system: 1, target_component: 1 }),
    ));
    m
}

/// A landed vehicle's telemetry over 2 s, and its answers to every request: one of each message.
fn from_vehicle() -> BTreeMap<String, Vec<u8>> {
    let airframe = Airframe::paper();
    let profile = Profile::realistic(&airframe, 2.5);
    let vehicle = Vehicle::new(
        airframe,
        profile,
        AttitudeGains::default(),
        RigidBodyState::at_rest(Vector3::zeros()),
        Some(Ground { z_m: 0.0 }),
    );
    let autopilot = Autopilot::new(&airframe, &profile, AttitudeGains::default());
    let mut node = VehicleNode::new(1, vehicle, autopilot, GeoPoint::default(), 0.0);
    let peer = std::net::SocketAddr::from(([127, 0, 0, 1], 14540));
    let mut out = Vec::new();
    let mut now_s = 0.0;
    let mut bytes = Vec::new();
    for (_, m) in to_vehicle() {
        bytes.clear();
        encode(MavHeader { system_id: 255, component_id: 190, sequence: 0 }, &m, &mut bytes);
        node.on_datagram(now_s, LinkKind::Offboard, peer, &bytes, &mut out);
    }
    for _ in 0..2000 {
        node.step(now_s, 0.001);
        now_s += 0.001;
        node.telemetry(now_s, &mut out);
    }
    let mut seen = BTreeMap::new();
    let mut frames = Vec::new();
    for o in &out {
        frames.clear();
        quadform_sim::link::codec::decode_datagram(&o.bytes, &mut frames);
        if let Some(quadform_sim::link::codec::Inbound::Message { message, .. }) = frames.first() {
            seen.entry(message.message_name().to_lowercase()).or_insert_with(|| o.bytes.clone());
        }
    }
    seen
}

fn write(dir: &Path, name: &str, mode: u8, frames: &[u8]) -> anyhow::Result<()> {
    let mut file = vec![mode];
    file.extend_from_slice(frames);
    let path = dir.join(format!("seed-{name}"));
    std::fs::write(&path, file).with_context(|| format!("write {}", path.display()))
}

fn main() -> anyhow::Result<()> {
    let root = std::env::args().nth(1).unwrap_or_else(|| "fuzz/corpus".into());
    let root = Path::new(&root);
    let vehicle = root.join("vehicle_datagram");
    let commander = root.join("commander_telemetry");
    for d in [&vehicle, &commander] {
        std::fs::create_dir_all(d).with_context(|| format!("create {}", d.display()))?;
    }
    let header = MavHeader { system_id: 255, component_id: 190, sequence: 7 };
    let mut all = Vec::new();
    for (name, m) in to_vehicle() {
        let mut bytes = Vec::new();
        encode(header, &m, &mut bytes);
        all.extend_from_slice(&bytes);
        write(&vehicle, &name, 0, &bytes)?;
        write(&vehicle, &format!("{name}-flying"), 1, &bytes)?;
        if m.message_id() < 256 {
            let mut v1 = Vec::new();
            let _ = mavlink::write_versioned_msg(&mut v1, MavlinkVersion::V1, header, &m);
            write(&vehicle, &format!("{name}-v1"), 0, &v1)?;
        }
    }
    // The whole start of a flight in one datagram: stream, OFFBOARD, arm.
    write(&vehicle, "all", 0, &all)?;
    let telemetry = from_vehicle();
    let mut all = Vec::new();
    for (name, bytes) in &telemetry {
        all.extend_from_slice(bytes);
        write(&commander, name, 0, bytes)?;
        write(&commander, &format!("{name}-formation"), 1, bytes)?;
    }
    write(&commander, "all", 0, &all)?;
    write(&commander, "all-formation", 1, &all)?;
    println!(
        "{} vehicle_datagram seeds, {} commander_telemetry seeds ({} message types) in {}",
        std::fs::read_dir(&vehicle)?.count(),
        std::fs::read_dir(&commander)?.count(),
        telemetry.len(),
        root.display()
    );
    Ok(())
}
