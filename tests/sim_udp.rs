//! The simulated vehicles over real loopback UDP, driven with the real mavlink crate: what a
//! PX4 SITL client (QGroundControl, MAVSDK, a commander) sees.
//!
//! Every test runs its own fleet in-process on ports no other test uses (`common::free_plan`), and
//! times are read from the vehicles' own `time_boot_ms`, never from the wall clock.

mod common;
use common::free_plan;

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use quadform_sim::fleet::{self, FleetOptions, FleetReport};
use quadform_sim::link::codec::{decode_datagram, encode, Inbound};
use quadform_sim::link::impair::{ImpairConfig, LinkImpairment};
use quadform_sim::link::VehicleNode;

fn nodes(n: usize) -> Vec<VehicleNode> {
    let addresses: Vec<(u16, u8)> = (1..=n).map(|i| (0, i as u8)).collect();
    common::landed_nodes(&addresses)
}

struct Fleet {
    plan: common::PlanLease,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<Result<FleetReport, String>>>,
}

impl Fleet {
    fn start(n: usize, speed_factor: f64) -> Self {
        Self::start_with(n, speed_factor, LinkImpairment::default())
    }

    fn start_with(n: usize, speed_factor: f64, link: LinkImpairment) -> Self {
        let plan = free_plan(n);
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let options =
            FleetOptions { ports: *plan, speed_factor, duration_s: Some(600.0), link, ..FleetOptions::default() };
        let handle = std::thread::spawn(move || fleet::run(nodes(n), options, s));
        Self { plan, stop, handle: Some(handle) }
    }

    fn finish(mut self) -> FleetReport {
        self.stop.store(true, Ordering::Relaxed);
        match self.handle.take().map(|h| h.join()) {
            Some(Ok(Ok(r))) => r,
            other => panic!("fleet failed: {other:?}"),
        }
    }
}

impl Drop for Fleet {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// A MAVLink peer on one UDP port (a ground station or an offboard client).
struct Peer {
    socket: UdpSocket,
    sequence: u8,
}

impl Peer {
    fn listen(port: u16) -> Self {
        let socket = UdpSocket::bind(("127.0.0.1", port)).unwrap_or_else(|e| panic!("bind {port}: {e}"));
        let _ = socket.set_read_timeout(Some(Duration::from_millis(20)));
        Self { socket, sequence: 0 }
    }

    /// Wait for a HEARTBEAT from `system`, as every client does before it talks to a vehicle.
    fn connect(&self, system: u8) {
        let hb = self.wait(WAIT, |h, m| {
            (matches!(m, MavMessage::HEARTBEAT(_)) && h.system_id == u32::from(system)).then_some(())
        });
        assert!(hb.is_some(), "no heartbeat from system {system}");
    }

    fn send(&mut self, to: SocketAddr, message: &MavMessage) {
        let mut buf = Vec::new();
        encode(MavHeader { system_id: 255, component_id: 190, sequence: self.sequence }, message, &mut buf);
        self.sequence = self.sequence.wrapping_add(1);
        let _ = self.socket.send_to(&buf, to);
    }

    fn send_bytes(&self, to: SocketAddr, bytes: &[u8]) {
        let _ = self.socket.send_to(bytes, to);
    }

    /// Messages received within `timeout` (wall), with their sender address and header.
    fn collect(&self, timeout: Duration) -> Vec<(SocketAddr, MavHeader, MavMessage)> {
        let deadline = Instant::now() + timeout;
        let mut out = Vec::new();
        let mut buf = [0u8; 4096];
        let mut frames = Vec::new();
        while Instant::now() < deadline {
            if let Ok((n, from)) = self.socket.recv_from(&mut buf) {
                frames.clear();
                decode_datagram(&buf[..n], &mut frames);
                out.extend(frames.drain(..).filter_map(|f| match f {
                    Inbound::Message { header, message, .. } => Some((from, header, *message)),
                    Inbound::UnknownCommand { .. } => None,
                }));
            }
        }
        out
    }

    /// Wait (wall `timeout`) for the first message for which `pick` returns Some.
    fn wait<T>(&self, timeout: Duration, mut pick: impl FnMut(&MavHeader, &MavMessage) -> Option<T>) -> Option<T> {
        let deadline = Instant::now() + timeout;
        let mut buf = [0u8; 4096];
        let mut frames = Vec::new();
        while Instant::now() < deadline {
            if let Ok((n, _)) = self.socket.recv_from(&mut buf) {
                frames.clear();
                decode_datagram(&buf[..n], &mut frames);
                for f in &frames {
                    if let Inbound::Message { header, message, .. } = f {
                        if let Some(t) = pick(header, message) {
                            return Some(t);
                        }
                    }
                }
            }
        }
        None
    }
}

fn command(target: u8, command: MavCmd, p: [f32; 7]) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command,
        target_system: target,
        target_component: 1,
        confirmation: 0,
    })
}

fn ack_for(sys: u8, cmd: MavCmd) -> impl FnMut(&MavHeader, &MavMessage) -> Option<MavResult> {
    move |h, m| match m {
        MavMessage::COMMAND_ACK(a) if h.system_id == u32::from(sys) && a.command == cmd => Some(a.result),
        _ => None,
    }
}

const WAIT: Duration = Duration::from_secs(5);

#[test]
fn every_vehicle_heartbeats_to_the_ground_station_as_a_px4_quadrotor() {
    let fleet = Fleet::start(3, 1.0);
    let gcs = Peer::listen(fleet.plan.gcs_remote_port);
    let frames = gcs.collect(Duration::from_millis(2500));
    let mut seen = [false; 3];
    for (from, header, m) in &frames {
        if let MavMessage::HEARTBEAT(hb) = m {
            let i = header.system_id as usize - 1;
            assert!(i < 3 && header.component_id == 1);
            assert_eq!(hb.mavtype, MavType::MAV_TYPE_QUADROTOR);
            assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
            assert!(hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED));
            assert!(!hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
            assert_eq!(hb.system_status, MavState::MAV_STATE_STANDBY);
            assert_eq!(from.port(), fleet.plan.vehicle(i).gcs_bind.port(), "sent from its own GCS port");
            seen[i] = true;
        }
    }
    assert_eq!(seen, [true; 3], "heartbeats from every vehicle");
    // The ground-station link streams telemetry too.
    assert!(frames.iter().any(|(_, _, m)| matches!(m, MavMessage::GLOBAL_POSITION_INT(_))));
    let report = fleet.finish();
    assert!(report.ticks > 2000 && report.frames_out > 0);
}

/// Every datagram received within `timeout`, with when, decoded.
fn datagrams(peer: &Peer, timeout: Duration) -> Vec<(Instant, Vec<MavMessage>)> {
    let deadline = Instant::now() + timeout;
    let (mut out, mut buf, mut frames) = (Vec::new(), [0u8; 4096], Vec::new());
    while Instant::now() < deadline {
        if let Ok((n, _)) = peer.socket.recv_from(&mut buf) {
            frames.clear();
            decode_datagram(&buf[..n], &mut frames);
            let messages = frames
                .drain(..)
                .filter_map(|f| match f {
                    Inbound::Message { message, .. } => Some(*message),
                    Inbound::UnknownCommand { .. } => None,
                })
                .collect();
            out.push((Instant::now(), messages));
        }
    }
    out
}

#[test]
fn a_port_nobody_listens_on_gets_only_heartbeats_until_someone_listens() {
    let fleet = Fleet::start(1, 1.0);
    // Nobody on the ground-station port for a while: the kernel refuses what is streamed there.
    std::thread::sleep(Duration::from_millis(1500));
    let gcs = Peer::listen(fleet.plan.gcs_remote_port);
    let got = datagrams(&gcs, Duration::from_millis(3000));
    let first = got.first().unwrap_or_else(|| panic!("nothing at all on the ground-station port"));
    // The first datagram is the probe: the heartbeat alone.
    assert!(
        !first.1.is_empty() && first.1.iter().all(|m| matches!(m, MavMessage::HEARTBEAT(_))),
        "first datagram: {:?}",
        first.1
    );
    // Then, at once, the link's streams again: GLOBAL_POSITION_INT's next frame, due within
    // one period of its 5 Hz on a ground-station link (the probe can land just after one was
    // withheld: 0.200 s was measured), with 50 ms for the threads.
    let streaming = got.iter().find(|(_, ms)| ms.iter().any(|m| matches!(m, MavMessage::GLOBAL_POSITION_INT(_))));
    let after_s = streaming.map_or(f64::INFINITY, |(t, _)| t.duration_since(first.0).as_secs_f64());
    assert!(after_s < 0.25, "GLOBAL_POSITION_INT {after_s:.3} s after the probe");
    let report = fleet.finish();
    assert!(report.withheld_frames > 0, "nothing was withheld: {report:?}");
    assert_eq!(report.send_errors, 0);
}

#[test]
#[allow(deprecated)] // command 520, which MAVSDK still sends, and PING, which PX4 still answers
fn commands_are_acknowledged_and_other_targets_ignored() {
    let fleet = Fleet::start(2, 1.0);
    let mut peer = Peer::listen(fleet.plan.vehicle(0).offboard_remote.port());
    peer.connect(1);
    let v1 = fleet.plan.vehicle(0).offboard_bind;
    // AUTOPILOT_VERSION both ways MAVSDK asks for it.
    peer.send(v1, &command(1, MavCmd::MAV_CMD_REQUEST_MESSAGE, [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    assert_eq!(peer.wait(WAIT, ack_for(1, MavCmd::MAV_CMD_REQUEST_MESSAGE)), Some(MavResult::MAV_RESULT_ACCEPTED));
    peer.send(v1, &command(1, MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    let version = peer.wait(WAIT, |h, m| match m {
        MavMessage::AUTOPILOT_VERSION(v) if h.system_id == 1 => Some(v.capabilities),
        _ => None,
    });
    assert!(version.is_some_and(|c| c.contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2)));
    // A command for system 2 sent to vehicle 1's port is ignored: no ACK from anyone.
    peer.send(v1, &command(2, MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]));
    assert_eq!(peer.wait(Duration::from_millis(600), ack_for(1, MavCmd::MAV_CMD_NAV_LAND)), None);
    // An unsupported command is refused as such.
    peer.send(v1, &command(1, MavCmd::MAV_CMD_DO_SET_SERVO, [1.0, 1500.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    assert_eq!(peer.wait(WAIT, ack_for(1, MavCmd::MAV_CMD_DO_SET_SERVO)), Some(MavResult::MAV_RESULT_UNSUPPORTED));
    // Arming in the air is not the case here; arming in Offboard without a stream is refused.
    peer.send(v1, &command(1, MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    assert_eq!(
        peer.wait(WAIT, ack_for(1, MavCmd::MAV_CMD_DO_SET_MODE)),
        Some(MavResult::MAV_RESULT_TEMPORARILY_REJECTED),
        "OFFBOARD needs a live setpoint stream"
    );
    // An empty mission.
    peer.send(
        v1,
        &MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA { target_system: 1, target_component: 1 }),
    );
    let count = peer.wait(WAIT, |_, m| match m {
        MavMessage::MISSION_COUNT(c) => Some(c.count),
        _ => None,
    });
    assert_eq!(count, Some(0));
    // A PING request (target 0/0) comes back with its time and seq, addressed to us; a PING
    // response (a target) is not answered.
    let ping = |seq, target_system, target_component| {
        MavMessage::PING(PING_DATA { time_usec: 987_654_321, seq, target_system, target_component })
    };
    peer.send(v1, &ping(7, 0, 0));
    let pong = peer.wait(WAIT, |h, m| match m {
        MavMessage::PING(p) if h.system_id == 1 => Some(p.clone()),
        _ => None,
    });
    assert_eq!(pong.map(MavMessage::PING), Some(ping(7, 255, 190)));
    peer.send(v1, &ping(8, 1, 1));
    assert_eq!(peer.wait(Duration::from_millis(600), |_, m| matches!(m, MavMessage::PING(_)).then_some(())), None);
    drop(fleet);
}

#[test]
fn parameters_list_read_and_set() {
    let fleet = Fleet::start(1, 1.0);
    let mut peer = Peer::listen(fleet.plan.gcs_remote_port);
    peer.connect(1);
    let v = fleet.plan.vehicle(0).gcs_bind;
    peer.send(v, &MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA { target_system: 1, target_component: 1 }));
    let frames = peer.collect(Duration::from_millis(800));
    let mut params = std::collections::BTreeMap::new();
    let mut count = 0;
    for (_, _, m) in &frames {
        if let MavMessage::PARAM_VALUE(p) = m {
            count = p.param_count;
            let name = p.param_id.to_str().unwrap_or("").trim_end_matches('\0').to_string();
            params.insert(p.param_index, (name, p.param_value));
        }
    }
    assert!(count >= 10, "param_count {count}");
    assert_eq!(params.len(), count as usize, "every index once");
    assert!(params.keys().copied().eq(0..count));
    let names: Vec<&str> = params.values().map(|(n, _)| n.as_str()).collect();
    for want in ["MPC_THR_HOVER", "COM_OF_LOSS_T", "QF_ATT_K3", "QF_ATT_K4", "QF_MASS_KG"] {
        assert!(names.contains(&want), "{want} in {names:?}");
    }
    let hover = params.values().find(|(n, _)| n == "MPC_THR_HOVER").map_or(0.0, |(_, v)| *v);
    assert!((hover - 0.4).abs() < 1e-3, "hover throttle = 1 / thrust-to-weight 2.5: {hover}");
    // Set one, read it back by name.
    peer.send(
        v,
        &MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: 1.5,
            target_system: 1,
            target_component: 1,
            param_id: "COM_OF_LOSS_T".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        }),
    );
    let echoed = peer.wait(WAIT, |_, m| match m {
        MavMessage::PARAM_VALUE(p) if p.param_id.to_str().is_ok_and(|s| s.starts_with("COM_OF_LOSS_T")) => {
            Some(p.param_value)
        }
        _ => None,
    });
    assert_eq!(echoed, Some(1.5));
    drop(fleet);
}

#[test]
fn message_intervals_can_be_changed() {
    let fleet = Fleet::start(1, 1.0);
    let mut peer = Peer::listen(fleet.plan.vehicle(0).offboard_remote.port());
    peer.connect(1);
    let v = fleet.plan.vehicle(0).offboard_bind;
    // LOCAL_POSITION_NED at 100 Hz instead of 30.
    peer.send(v, &command(1, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [32.0, 10_000.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    assert_eq!(peer.wait(WAIT, ack_for(1, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL)), Some(MavResult::MAV_RESULT_ACCEPTED));
    let stamps: Vec<u32> = peer
        .collect(Duration::from_millis(1500))
        .iter()
        .filter_map(|(_, _, m)| match m {
            MavMessage::LOCAL_POSITION_NED(p) => Some(p.time_boot_ms),
            _ => None,
        })
        .collect();
    // Count by the vehicle's own clock over one simulated second in the middle of the capture.
    let t0 = stamps.get(10).copied().unwrap_or(0);
    let in_one_second = stamps.iter().filter(|&&t| t >= t0 && t < t0 + 1000).count();
    assert!((99..=101).contains(&in_one_second), "{in_one_second} LOCAL_POSITION_NED in 1 s");
    drop(fleet);
}

#[test]
fn offboard_flight_then_failsafe_landing() {
    // 8× real time: the vehicle's own clock drives everything.
    let fleet = Fleet::start(1, 8.0);
    let p = fleet.plan.vehicle(0);
    let mut peer = Peer::listen(p.offboard_remote.port());
    peer.connect(1);
    let hover = 0.4f32;
    let setpoint = |thrust: f32| {
        MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            time_boot_ms: 0,
            q: [1.0, 0.0, 0.0, 0.0],
            body_roll_rate: 0.0,
            body_pitch_rate: 0.0,
            body_yaw_rate: 0.0,
            thrust,
            target_system: 1,
            target_component: 1,
            type_mask: AttitudeTargetTypemask::empty(),
        })
    };
    // Invalid setpoints are not a stream.
    for bad in [f32::NAN, 1.5, -0.1] {
        peer.send(p.offboard_bind, &setpoint(bad));
    }
    peer.send(p.offboard_bind, &command(1, MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    assert_eq!(
        peer.wait(WAIT, ack_for(1, MavCmd::MAV_CMD_DO_SET_MODE)),
        Some(MavResult::MAV_RESULT_TEMPORARILY_REJECTED)
    );
    // Stream a setpoint every 5 ms of wall time (25 Hz of simulated time at 8×).
    let stream = |peer: &mut Peer, seconds_wall: f64, thrust: f32| {
        let end = Instant::now() + Duration::from_secs_f64(seconds_wall);
        let mut lowest_z = f32::INFINITY;
        let mut max_tilt: f32 = 0.0;
        let mut last_mode = None;
        while Instant::now() < end {
            peer.send(p.offboard_bind, &setpoint(thrust));
            for (_, _, m) in peer.collect(Duration::from_millis(5)) {
                match m {
                    MavMessage::LOCAL_POSITION_NED(l) => lowest_z = lowest_z.min(l.z),
                    MavMessage::ATTITUDE(a) => max_tilt = max_tilt.max(a.roll.abs()).max(a.pitch.abs()),
                    MavMessage::HEARTBEAT(h) => last_mode = Some((h.custom_mode, h.base_mode)),
                    _ => {}
                }
            }
        }
        (lowest_z, max_tilt, last_mode)
    };
    stream(&mut peer, 0.5, hover * 1.3);
    peer.send(p.offboard_bind, &command(1, MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    assert_eq!(peer.wait(WAIT, ack_for(1, MavCmd::MAV_CMD_DO_SET_MODE)), Some(MavResult::MAV_RESULT_ACCEPTED));
    peer.send(p.offboard_bind, &command(1, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    assert_eq!(peer.wait(WAIT, ack_for(1, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM)), Some(MavResult::MAV_RESULT_ACCEPTED));
    let (lowest_z, max_tilt, mode) = stream(&mut peer, 0.4, hover * 1.3);
    assert!(lowest_z < -1.0, "climbed: lowest z = {lowest_z} m (NED)");
    assert!(max_tilt < 2f32.to_radians(), "level: {max_tilt} rad");
    let (custom, base) = mode.unwrap_or((0, MavModeFlag::empty()));
    assert_eq!(custom, 0x0006_0000, "OFFBOARD in the heartbeat");
    assert!(base.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
    // Stop the stream: within COM_OF_LOSS_T (1 s) + 0.5 s of the vehicle's time, it fails safe.
    let last_setpoint_ms = peer
        .wait(WAIT, |_, m| match m {
            MavMessage::ATTITUDE(a) => Some(a.time_boot_ms),
            _ => None,
        })
        .unwrap_or(0);
    let failsafe_ms = peer.wait(Duration::from_secs(3), |_, m| match m {
        MavMessage::HEARTBEAT(h) if h.system_status == MavState::MAV_STATE_CRITICAL && h.custom_mode != 0x0006_0000 => {
            Some(())
        }
        _ => None,
    });
    assert!(failsafe_ms.is_some(), "failsafe heartbeat");
    let now_ms = peer
        .wait(WAIT, |_, m| match m {
            MavMessage::ATTITUDE(a) => Some(a.time_boot_ms),
            _ => None,
        })
        .unwrap_or(u32::MAX);
    assert!(now_ms.saturating_sub(last_setpoint_ms) <= 1500 + 300, "failsafe within 1.5 s of the stream stopping");
    // It holds for COM_FAIL_ACT_T (5 s), lands at 0.7 m/s and disarms (≤ 40 s simulated).
    let disarmed = peer.wait(Duration::from_secs(20), |_, m| match m {
        MavMessage::HEARTBEAT(h) if !h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED) => Some(()),
        _ => None,
    });
    assert!(disarmed.is_some(), "landed and disarmed");
    let report = fleet.finish();
    assert!(report.frames_in > 0);
}

#[test]
fn hostile_bytes_never_stop_a_vehicle() {
    let fleet = Fleet::start(1, 1.0);
    let p = fleet.plan.vehicle(0);
    let peer = Peer::listen(p.gcs_remote.port());
    peer.connect(1);
    let mut seed: u64 = 0x1234_5678_9abc_def0;
    let mut next = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    for _ in 0..5000 {
        let len = (next() % 300) as usize;
        let mut bytes: Vec<u8> = (0..len).map(|_| next() as u8).collect();
        if len > 0 && next() % 2 == 0 {
            bytes[0] = 0xFD; // looks like a MAVLink 2 frame
        }
        peer.send_bytes(p.gcs_bind, &bytes);
        peer.send_bytes(p.offboard_bind, &bytes);
    }
    let alive = peer.wait(Duration::from_secs(3), |h, m| matches!(m, MavMessage::HEARTBEAT(_)).then_some(h.system_id));
    assert_eq!(alive, Some(1), "still heartbeating after 10,000 hostile datagrams");
    let report = fleet.finish();
    assert!(report.dropped_in > 0);
}

#[test]
fn an_impaired_link_loses_and_delays_what_the_vehicle_sends_and_receives() {
    // 30 % loss and 100 ms each way: a TIMESYNC answer takes at least 200 ms and about half the
    // requests (0.7 × 0.7) are answered; the fleet counts what it did.
    let one = ImpairConfig { loss_probability: 0.3, delay_s: 0.1, ..ImpairConfig::default() };
    let fleet = Fleet::start_with(1, 1.0, LinkImpairment { uplink: one, downlink: one, seed: 3 });
    let mut client = Peer::listen(fleet.plan.vehicle(0).offboard_remote.port());
    client.connect(1);
    let to = fleet.plan.vehicle(0).offboard_bind;
    let requests = 60;
    let started = Instant::now();
    let mut sent_at = Vec::new();
    let mut answers = Vec::new();
    let mut buf = [0u8; 4096];
    let mut frames = Vec::new();
    while started.elapsed() < Duration::from_millis(3500) {
        if sent_at.len() < requests && started.elapsed() >= Duration::from_millis(50 * sent_at.len() as u64) {
            let ts1 = 1_000 + sent_at.len() as i64;
            client.send(to, &MavMessage::TIMESYNC(TIMESYNC_DATA { tc1: 0, ts1 }));
            sent_at.push(Instant::now());
        }
        if let Ok((n, _)) = client.socket.recv_from(&mut buf) {
            frames.clear();
            decode_datagram(&buf[..n], &mut frames);
            for f in &frames {
                let Inbound::Message { message, .. } = f else { continue };
                if let MavMessage::TIMESYNC(t) = message.as_ref() {
                    if t.tc1 != 0 && (1_000..1_000 + requests as i64).contains(&t.ts1) {
                        answers.push(sent_at[(t.ts1 - 1_000) as usize].elapsed());
                    }
                }
            }
        }
    }
    let report = fleet.finish();
    let link = report.link.unwrap_or_else(|| panic!("no link counters"));
    let fastest = answers.iter().min().copied().unwrap_or_default();
    println!("{} of {requests} answered, fastest {fastest:?}; {link}", answers.len());
    assert!((12..=48).contains(&answers.len()), "about half answered: {}", answers.len());
    assert!(fastest >= Duration::from_millis(195), "no answer beats the two delays: {fastest:?}");
    let down = link.downlink.lost as f64 / link.downlink.submitted as f64;
    assert!(link.downlink.submitted > 1000 && (0.27..0.33).contains(&down), "downlink loss {down}");
    assert!(link.uplink.submitted >= requests as u64, "every datagram the vehicle was sent went through the uplink");
}

/// The tests' port allocator: blocks held at once are distinct, even in one process (the two
/// pymavlink tests once probed the same block free and their simulators fought for it).
#[test]
fn port_blocks_held_at_once_are_distinct() {
    let held: Vec<common::PortBlock> = (0..6).map(|_| common::reserve_port_block()).collect();
    let mut bases: Vec<u16> = held.iter().map(|b| b.base).collect();
    bases.sort_unstable();
    bases.dedup();
    assert_eq!(bases.len(), held.len(), "{bases:?}");
    for b in &bases {
        // Every port of a held block is free for its holder to bind.
        for p in *b..*b + common::BLOCK_PORTS {
            assert!(UdpSocket::bind(("127.0.0.1", p)).is_ok(), "port {p} of held block {b} is busy");
        }
    }
}

#[test]
fn an_observer_is_shown_the_vehicles_every_n_ticks_on_simulated_time() {
    let plan = free_plan(2);
    // 0.5 s of simulated time at 4× real time, the observer every 40 ticks (25 Hz at 1 kHz).
    let options = FleetOptions { ports: *plan, speed_factor: 4.0, duration_s: Some(0.5), ..FleetOptions::default() };
    let mut seen: Vec<(f64, usize, f64)> = Vec::new();
    let mut observe = |now_s: f64, nodes: &[VehicleNode]| {
        seen.push((now_s, nodes.len(), nodes[1].vehicle.state.position_m.x));
    };
    let observer = fleet::Observer { every_ticks: 40, observe: &mut observe };
    let report = fleet::run_observed(nodes(2), options, Arc::new(AtomicBool::new(false)), Some(observer))
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(report.ticks, 500);
    // After ticks 1, 41, …, 481: 13 calls, 40 ms of simulated time apart, both vehicles each time.
    assert_eq!(seen.len(), 13, "{seen:?}");
    for (k, (t, n, x)) in seen.iter().enumerate() {
        assert!((t - (0.001 + 0.04 * k as f64)).abs() < 1e-9, "call {k} at {t} s");
        assert_eq!((*n, *x), (2, 2.0));
    }
}
