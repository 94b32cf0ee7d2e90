//! Hostile datagrams into one simulated vehicle's message handling
//! ([`VehicleNode::on_datagram`]), then its autopilot and physics ([`VehicleNode::step`]) and its
//! telemetry ([`VehicleNode::telemetry`]), landed or flying armed in OFFBOARD.
//!
//! The first byte chooses: bit 0, landed or flying; bit 1, the rest is one raw datagram (the
//! seed corpus: real frames, found by `examples/fuzz_seeds.rs`) or structured ([`Op`]s of
//! [`Chunk`]s: CRC-valid frames of every message type with hostile fields, raw bytes,
//! truncations, bit flips, from three senders on both links, with physics between).
//!
//! Asserts: nothing panics; the vehicle's state stays finite; every datagram it sends is whole
//! CRC-valid frames. The flying start is flown once (valid setpoints, OFFBOARD, arm, a 1 s
//! climb) and every input starts from a copy of it.
#![no_main]

use std::net::SocketAddr;

use arbitrary::{Arbitrary, Unstructured};
use libfuzzer_sys::fuzz_target;
use mavlink::dialects::common::*;
use mavlink::MavHeader;
use nalgebra::Vector3;
use quadform_fuzz::{assert_whole_frames, datagram, Chunk};
use quadform_sim::autopilot::modes::FlightMode;
use quadform_sim::autopilot::Autopilot;
use quadform_sim::link::codec::encode;
use quadform_sim::link::{GeoPoint, LinkKind, Outgoing, VehicleNode};
use quadform_sim::{Airframe, AttitudeGains, Ground, Profile, RigidBodyState, Vehicle};

#[derive(Arbitrary, Debug)]
struct Op {
    /// The ground-station link, else the offboard link.
    gcs: bool,
    /// Which of three senders.
    from: u8,
    /// Milliseconds of physics after the datagram (0–63).
    advance_ms: u8,
    chunks: Vec<Chunk>,
}

const DT_S: f64 = 0.001;

fn peers() -> [SocketAddr; 3] {
    [
        SocketAddr::from(([127, 0, 0, 1], 14540)),
        SocketAddr::from(([127, 0, 0, 1], 14550)),
        SocketAddr::from(([10, 0, 0, 7], 40000)),
    ]
}

fn landed() -> VehicleNode {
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
    VehicleNode::new(1, vehicle, autopilot, GeoPoint::default(), 0.0)
}

/// Landed, then 1 s of valid setpoints at 1.2× hover, OFFBOARD, armed: climbing at t = 1.5 s.
fn flying() -> (VehicleNode, f64) {
    let mut node = landed();
    let mut out = Vec::new();
    let mut bytes = Vec::new();
    let header = MavHeader { system_id: 255, component_id: 190, sequence: 0 };
    let mut send = |node: &mut VehicleNode, now_s: f64, m: &MavMessage, out: &mut Vec<Outgoing>| {
        bytes.clear();
        encode(header, m, &mut bytes);
        node.on_datagram(now_s, LinkKind::Offboard, peers()[0], &bytes, out);
    };
    let command = |command, p1: f32, p2: f32| {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p1,
            param2: p2,
            command,
            target_system: 1,
            target_component: 1,
            ..COMMAND_LONG_DATA::default()
        })
    };
    let setpoint = MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        q: [1.0, 0.0, 0.0, 0.0],
        thrust: 0.48,
        target_system: 1,
        target_component: 1,
        ..SET_ATTITUDE_TARGET_DATA::default()
    });
    let mut now_s = 0.0;
    for k in 0..1500 {
        if k % 20 == 0 {
            send(&mut node, now_s, &setpoint, &mut out);
        }
        if k == 200 {
            send(&mut node, now_s, &command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 6.0), &mut out);
        }
        if k == 220 {
            send(&mut node, now_s, &command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0), &mut out);
        }
        node.step(now_s, DT_S);
        now_s += DT_S;
        node.telemetry(now_s, &mut out);
        out.clear();
    }
    assert!(node.autopilot.armed() && node.autopilot.mode() == FlightMode::Offboard, "the prelude flies");
    assert!(node.vehicle.state.position_m.z < -0.2, "the prelude climbs: {:?}", node.vehicle.state.position_m);
    (node, now_s)
}

thread_local! {
    static FLYING: (VehicleNode, f64) = flying();
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else { return };
    let (mut node, mut now_s) = if mode & 1 == 1 { FLYING.with(|f| f.clone()) } else { (landed(), 0.0) };
    let peers = peers();
    let mut out = Vec::new();
    let mut run = |node: &mut VehicleNode, now_s: &mut f64, link, from, bytes: &[u8], ms: u8| {
        node.on_datagram(*now_s, link, from, bytes, &mut out);
        for _ in 0..ms {
            node.step(*now_s, DT_S);
            *now_s += DT_S;
            node.telemetry(*now_s, &mut out);
        }
        assert!(node.vehicle.state.is_finite(), "state {:?}", node.vehicle.state);
        for o in out.drain(..) {
            assert_whole_frames(&o.bytes);
        }
    };
    if mode & 2 == 0 {
        run(&mut node, &mut now_s, LinkKind::Offboard, peers[0], rest, 50);
        return;
    }
    let mut u = Unstructured::new(rest);
    let mut bytes = Vec::new();
    for _ in 0..64 {
        let Ok(op) = Op::arbitrary(&mut u) else { break };
        datagram(&op.chunks, &mut bytes);
        let link = if op.gcs { LinkKind::Gcs } else { LinkKind::Offboard };
        run(&mut node, &mut now_s, link, peers[usize::from(op.from) % peers.len()], &bytes, op.advance_ms % 64);
        if u.is_empty() {
            break;
        }
    }
});
