//! The commander's per-vehicle session flying a simulated vehicle, in-process: every message
//! is encoded to MAVLink bytes and decoded on the other side, as over UDP, and time is
//! simulated, so the test is exact and quick.

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use nalgebra::Vector3;
use quadform::commander::session::{CommandResult, VehicleSession};
use quadform::commander::track::{Freshness, TrackLimits};
use quadform::commander::wire::{set_attitude_target, ThrustScale};
use quadform_sim::autopilot::Autopilot;
use quadform_sim::link::codec::{decode_datagram, encode, Inbound};
use quadform_sim::link::{GeoPoint, LinkKind, Outgoing, VehicleNode};
use quadform_sim::{Airframe, AttitudeGains, AttitudeSetpoint, Ground, Profile, RigidBodyState, Vehicle};

const GCS: &str = "127.0.0.1:14540";

struct Bench {
    node: VehicleNode,
    session: VehicleSession,
    now_s: f64,
    sequence: u8,
    /// Drop the commander's next N command frames (a lossy uplink).
    drop_commands: usize,
}

impl Bench {
    fn new() -> Self {
        let a = Airframe::paper();
        let p = Profile::realistic(&a, 2.5);
        let v = Vehicle::new(
            a,
            p,
            AttitudeGains::default(),
            RigidBodyState::at_rest(Vector3::zeros()),
            Some(Ground { z_m: 0.0 }),
        );
        let node = VehicleNode::new(1, v, Autopilot::new(&a, &p, AttitudeGains::default()), GeoPoint::default(), 0.0);
        Self { node, session: VehicleSession::new(1), now_s: 0.0, sequence: 0, drop_commands: 0 }
    }

    fn uplink(&mut self, m: &MavMessage) {
        if matches!(m, MavMessage::COMMAND_LONG(_)) && self.drop_commands > 0 {
            self.drop_commands -= 1;
            return;
        }
        let mut bytes = Vec::new();
        encode(MavHeader { system_id: 255, component_id: 190, sequence: self.sequence }, m, &mut bytes);
        self.sequence = self.sequence.wrapping_add(1);
        let mut out: Vec<Outgoing> = Vec::new();
        let from = GCS.parse().unwrap_or_else(|_| panic!("address"));
        self.node.on_datagram(self.now_s, LinkKind::Offboard, from, &bytes, &mut out);
        self.downlink(out);
    }

    fn downlink(&mut self, out: Vec<Outgoing>) {
        let mut frames = Vec::new();
        for o in out.into_iter().filter(|o| o.link == LinkKind::Offboard) {
            frames.clear();
            decode_datagram(&o.bytes, &mut frames);
            for f in &frames {
                if let Inbound::Message { header, message, .. } = f {
                    self.session.on_message(self.now_s, header, message);
                }
            }
        }
    }

    /// Run `seconds` of simulated time; `setpoint` (if any) streamed at 50 Hz.
    fn run(&mut self, seconds: f64, setpoint: Option<AttitudeSetpoint>) {
        let scale = ThrustScale { weight_n: Airframe::paper().weight_n(), hover_throttle: 0.4 };
        let steps = (seconds * 1000.0).round() as usize;
        for k in 0..steps {
            if k % 20 == 0 {
                if let Some(sp) = setpoint {
                    if let Some(m) = set_attitude_target(&sp, &scale, 1, (self.now_s * 1000.0) as u32) {
                        self.uplink(&MavMessage::SET_ATTITUDE_TARGET(m));
                    }
                }
            }
            let mut due = Vec::new();
            self.session.poll(self.now_s, &mut due);
            for m in &due {
                self.uplink(m);
            }
            self.node.step(self.now_s, 0.001);
            self.now_s += 0.001;
            let mut out = Vec::new();
            self.node.telemetry(self.now_s, &mut out);
            self.downlink(out);
        }
    }

    /// Send a command and run until it has a result (at most 5 s).
    fn command(&mut self, cmd: MavCmd, p: [f32; 7], setpoint: Option<AttitudeSetpoint>) -> CommandResult {
        assert!(self.session.send_command(self.now_s, cmd, p).is_ok());
        for _ in 0..250 {
            self.run(0.02, setpoint);
            if let Some((c, r)) = self.session.take_result() {
                assert_eq!(c, cmd);
                return r;
            }
        }
        panic!("no result for {cmd:?}");
    }
}

#[test]
fn a_session_flies_a_simulated_vehicle_through_offboard_and_its_failsafe() {
    let mut b = Bench::new();
    b.run(1.5, None);
    assert!(b.session.heartbeat.is_some(), "heard the vehicle");
    assert!(!b.session.armed());
    let request = b.session.request_parameters();
    b.uplink(&request);
    assert!(b.session.parameters_complete());
    assert_eq!(b.session.parameter("MPC_THR_HOVER"), Some(0.4));

    // Stream 30 % above hover, then OFFBOARD, then arm.
    let climb = AttitudeSetpoint::level(1.3 * Airframe::paper().weight_n());
    b.run(1.2, Some(climb));
    assert_eq!(
        b.command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0], Some(climb)),
        CommandResult::Accepted
    );
    assert_eq!(
        b.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], Some(climb)),
        CommandResult::Accepted
    );
    b.run(2.0, Some(climb));
    assert!(b.session.armed() && b.session.offboard());
    let now_ms = (b.now_s * 1000.0) as u32;
    let (state, freshness) =
        b.session.track.state_at(now_ms, &[], &TrackLimits::default()).unwrap_or_else(|| panic!("no state"));
    assert_eq!(freshness, Freshness::Fresh);
    assert!(state.position_m.z < -1.0, "climbed: z = {}", state.position_m.z);

    // Stop streaming: the vehicle fails safe and says so.
    b.run(1.6, None);
    let hb = b.session.heartbeat.unwrap_or_else(|| panic!("heartbeat"));
    assert_eq!(hb.system_status, MavState::MAV_STATE_CRITICAL);
    assert!(!b.session.offboard());
    assert!(
        b.session.status_texts.iter().any(|(_, t)| t.to_lowercase().contains("offboard")),
        "{:?}",
        b.session.status_texts
    );
}

#[test]
fn commands_are_retried_over_a_lossy_uplink_and_given_up_on() {
    let mut b = Bench::new();
    b.run(1.0, None);
    // Two lost sends: the third attempt gets through.
    b.drop_commands = 2;
    assert_eq!(b.command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7], None), CommandResult::Accepted);
    // Every attempt lost: timed out after eight.
    b.drop_commands = 10;
    assert_eq!(b.command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7], None), CommandResult::TimedOut);
    // A refusal is reported as such: OFFBOARD without a stream.
    b.drop_commands = 0;
    assert_eq!(
        b.command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0], None),
        CommandResult::Refused(MavResult::MAV_RESULT_TEMPORARILY_REJECTED)
    );
}
