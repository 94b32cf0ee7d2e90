//! The commander hears frames that carry enum values its MAVLink dialect does not define (a
//! newer autopilot's MAV_TYPE, MAV_AUTOPILOT or MAV_RESULT): real frames of the mavlink crate,
//! one field set to an undefined number, the CRC made good, decoded by the codec both sides
//! share and handed over by the shell's own receive step ([`shell::deliver`]).

mod common;

use mavlink::dialects::common::*;
use mavlink::{MavHeader, MavlinkVersion, Message};
use quadform::commander::flight::CommanderConfig;
use quadform::commander::inprocess::{nodes_for, InProcess};
use quadform::commander::session::{CommandResult, VehicleSession};
use quadform::mission::Mission;
use quadform_sim::link::codec::{decode_datagram, encode_raw, Inbound};

/// `m`'s MAVLink 2 frame from vehicle 1's autopilot, its payload whole, with `value` at byte
/// `at` of the payload and a valid CRC.
fn patched(m: &MavMessage, at: usize, value: &[u8]) -> Vec<u8> {
    let mut p = [0u8; 255];
    let n = m.ser(MavlinkVersion::V1, &mut p);
    p[at..at + value.len()].copy_from_slice(value);
    let mut b = Vec::new();
    encode_raw(
        MavlinkVersion::V2,
        MavHeader { system_id: 1, component_id: 1, sequence: 0 },
        m.message_id(),
        &p[..n],
        0,
        &mut b,
    );
    b
}

/// A PX4 heartbeat in OFFBOARD, `custom_mode` given, with MAV_TYPE 250 and MAV_AUTOPILOT 99.
fn newer_heartbeat(custom_mode: u32) -> Vec<u8> {
    let m = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: MavState::MAV_STATE_STANDBY,
        mavlink_version: 3,
    });
    patched(&m, 4, &[250, 99])
}

fn decode(frame: &[u8]) -> Vec<Inbound> {
    let mut out = Vec::new();
    assert_eq!(decode_datagram(frame, &mut out), 0, "nothing dropped");
    out
}

#[test]
fn five_hundred_heartbeats_with_mav_type_250_all_reach_the_session() {
    let mut session = VehicleSession::new(1);
    for k in 0..500u32 {
        let now_s = f64::from(k) * 0.02;
        for f in decode(&newer_heartbeat(0x0006_0000 + k)) {
            let Inbound::Message { header, message, unknown } = f else { panic!("{f:?}") };
            assert_eq!(unknown.len(), 2, "MAV_TYPE and MAV_AUTOPILOT kept: {unknown:?}");
            session.on_message(now_s, &header, &message);
        }
        let hb = session.heartbeat.as_ref().unwrap_or_else(|| panic!("heartbeat {k} not heard"));
        assert_eq!((hb.received_s, hb.custom_mode), (now_s, 0x0006_0000 + k), "heartbeat {k}");
    }
}

#[test]
fn the_commander_hears_a_newer_autopilots_heartbeats_and_keeps_their_numbers() {
    let text = common::three_vehicle_mission("unknown-values", 6.0);
    let m = Mission::parse(&text, "unknown-values.toml").unwrap_or_else(|e| panic!("{e}"));
    let mut s = InProcess::new(&m, nodes_for(&m, 3, m.attitude_gains), CommanderConfig::for_mission(&m));
    // Vehicle 1's own link (peer 0) carries them, one a tick.
    for k in 0..500 {
        s.inject(0, newer_heartbeat(0x0006_0000 + k));
        while s.advance(false).is_none() {}
    }
    let heard = |e: &str| s.unknown_values.get(1, "HEARTBEAT", e).map(|h| (h.raw, h.frames));
    assert_eq!(heard("MavType"), Some((250, 500)));
    assert_eq!(heard("MavAutopilot"), Some((99, 500)));
    let r = s.commander.rejected();
    assert_eq!((r.unknown_system, r.other_peer, r.other_component), (0, 0, 0), "none taken for someone else's");
    assert!(s.commander.sessions().any(|v| v.system_id == 1 && v.heartbeat.is_some()));
}

#[test]
fn an_unknown_result_in_a_command_ack_is_a_refusal_never_an_acceptance() {
    let mut session = VehicleSession::new(1);
    let arm = MavCmd::MAV_CMD_COMPONENT_ARM_DISARM;
    session.send_command(0.0, arm, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap_or_else(|_| panic!("busy"));
    // MAV_RESULT 200 (byte 2 of COMMAND_ACK): the crate alone would drop the ACK.
    let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA { command: arm, result: MavResult::MAV_RESULT_ACCEPTED });
    for f in decode(&patched(&ack, 2, &[200])) {
        let Inbound::Message { header, message, unknown } = f else { panic!("{f:?}") };
        assert_eq!(unknown.first().map(|u| (u.enum_type, u.raw)), Some(("MavResult", 200)));
        session.on_message(0.1, &header, &message);
    }
    assert_eq!(session.take_result(), Some((arm, CommandResult::Refused(MavResult::MAV_RESULT_FAILED))));
}
