//! Several MAVLink networks in one simulator, over real loopback UDP with the real mavlink
//! crate: each network's vehicles have their own system ids (from 1) and their own ports
//! (network k's plan is network 0's plus k · the network port offset, docs/simulator.md), and
//! a client on one network's ports hears that network's vehicles only, and is answered by them.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use quadform_sim::fleet::{self, FleetOptions};
use quadform_sim::link::codec::{decode_datagram, encode, Inbound};
use quadform_sim::link::{PortPlan, VehicleNode};

const OFFSET: u16 = 50;

/// Vehicles at `(network, system id)`, in this order.
fn nodes(addresses: &[(u16, u8)]) -> Vec<VehicleNode> {
    common::landed_nodes(addresses)
}

/// System id → the ports its HEARTBEATs came from.
type Heartbeats = BTreeMap<u32, BTreeSet<u16>>;

/// Every HEARTBEAT and every other frame received on `socket` for `for_s` seconds.
fn listen(socket: &UdpSocket, for_s: f64) -> (Heartbeats, Vec<(SocketAddr, MavHeader, MavMessage)>) {
    let _ = socket.set_read_timeout(Some(Duration::from_millis(20)));
    let deadline = Instant::now() + Duration::from_secs_f64(for_s);
    let mut heartbeats: BTreeMap<u32, BTreeSet<u16>> = BTreeMap::new();
    let mut others = Vec::new();
    let mut buf = [0u8; 4096];
    let mut frames = Vec::new();
    while Instant::now() < deadline {
        if let Ok((n, from)) = socket.recv_from(&mut buf) {
            frames.clear();
            decode_datagram(&buf[..n], &mut frames);
            for f in frames.drain(..) {
                if let Inbound::Message { header, message, .. } = f {
                    match *message {
                        MavMessage::HEARTBEAT(_) => {
                            heartbeats.entry(header.system_id).or_default().insert(from.port());
                        }
                        m => others.push((from, header, m)),
                    }
                }
            }
        }
    }
    (heartbeats, others)
}

#[test]
fn each_network_is_an_ordinary_mavlink_network_with_its_own_ids_and_ports() {
    // Network 0: systems 1, 2; network 1: systems 1, 2, 3.
    let addresses = [(0, 1), (0, 2), (1, 1), (1, 2), (1, 3)];
    let (block, kept) = common::reserve_port_block_keeping(|b| vec![b + 30, b + OFFSET + 30, b + OFFSET + 11]);
    let b = block.base;
    let plan = PortPlan {
        host: std::net::IpAddr::from([127, 0, 0, 1]),
        offboard_bind_base: b,
        offboard_remote_base: b + 10,
        gcs_bind_base: b + 20,
        gcs_remote_port: b + 30,
    };
    let [gcs0, gcs1, offboard_1_2]: [UdpSocket; 3] =
        kept.try_into().unwrap_or_else(|_| panic!("the block kept three sockets"));
    let stop = Arc::new(AtomicBool::new(false));
    let options = FleetOptions {
        ports: plan,
        network_port_offset: OFFSET,
        duration_s: Some(60.0),
        handle_ctrl_c: false,
        ..FleetOptions::default()
    };
    let s = stop.clone();
    let fleet = std::thread::spawn(move || fleet::run(nodes(&addresses), options, s));

    let (on_net1, _) = listen(&gcs1, 2.5);
    let (on_net0, _) = listen(&gcs0, 1.5);
    // Each system id from its own ground-station bind port on its network, and nothing else.
    let expect = |network: u16, ids: &[u32]| -> BTreeMap<u32, BTreeSet<u16>> {
        ids.iter().map(|&id| (id, BTreeSet::from([b + 20 + network * OFFSET + (id as u16 - 1)]))).collect()
    };
    assert_eq!(on_net1, expect(1, &[1, 2, 3]), "network 1's ground-station port");
    assert_eq!(on_net0, expect(0, &[1, 2]), "network 0's ground-station port");

    // An offboard client of network 1's system 2 (on its offboard remote port) asks it for a
    // parameter at its offboard bind port: system 2 of network 1 answers, there.
    let mut bytes = Vec::new();
    let request = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 2,
        target_component: 1,
        param_id: "COM_OF_LOSS_T".into(),
    });
    encode(MavHeader { system_id: 255, component_id: 190, sequence: 0 }, &request, &mut bytes);
    let to: SocketAddr = ([127, 0, 0, 1], b + OFFSET + 1).into();
    let mut answered = None;
    for _ in 0..10 {
        let _ = offboard_1_2.send_to(&bytes, to);
        let (hb, others) = listen(&offboard_1_2, 0.3);
        assert!(hb.keys().all(|&id| id == 2), "only system 2 sends to its offboard remote port: {hb:?}");
        answered = others.into_iter().find(|(_, _, m)| matches!(m, MavMessage::PARAM_VALUE(_)));
        if answered.is_some() {
            break;
        }
    }
    let (from, header, _) = answered.unwrap_or_else(|| panic!("network 1's system 2 did not answer"));
    assert_eq!((from.port(), header.system_id), (b + OFFSET + 1, 2));

    stop.store(true, Ordering::Relaxed);
    let report = fleet.join().unwrap_or_else(|_| panic!("the fleet panicked")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(report.vehicles, 5);
    drop(block);
}

/// A fleet whose networks would share ports is refused before anything binds, saying what to
/// change.
#[test]
fn networks_that_would_share_ports_are_refused() {
    let options = FleetOptions { network_port_offset: 0, duration_s: Some(1.0), ..FleetOptions::default() };
    let e = fleet::run(nodes(&[(0, 1), (1, 1)]), options, Arc::new(AtomicBool::new(false))).err().unwrap_or_default();
    assert!(e.contains("--network-port-offset"), "{e}");
}
