//! One simulated vehicle as a MAVLink system: the vehicle model, its autopilot, and the
//! protocol on its two links — without a socket.
//!
//! [`VehicleNode::on_datagram`] takes the bytes that arrived on a link and who sent them, and
//! pushes the answers; [`VehicleNode::telemetry`] pushes whatever is due on each link now;
//! [`VehicleNode::step`] advances the autopilot and the physics. The fleet shell owns the
//! sockets and the clock and only moves bytes. Keeping the protocol here, pure, is what lets
//! the tests drive a vehicle message by message and lets hostile input be fuzzed without UDP.
//!
//! Who is answered: a request is answered to its sender on the link it came in on; telemetry
//! goes to the link's default remote and, once someone else has talked to the link, to them
//! too ("both links also answer whoever talks to them"). Messages addressed to another system
//! id, or to a component other than the autopilot (1), are ignored — every message type that
//! has target fields, by the dialect's own `target_system_id`/`target_component_id`, so a type
//! handled later cannot forget the check.
//!
//! Signing ([`VehicleNode::with_signing`]): every frame that arrives is checked before it is
//! decoded (unsigned, wrongly signed, replayed and stale frames are refused, counted in
//! [`NodeStats::refused`], and do not even make their sender a peer of the link), and every
//! frame sent is signed, with link id 0 on the offboard link and 1 on the ground-station link.
//! The timestamp is simulated time plus an epoch the shell reads from the wall clock once, so
//! it stays monotonic at any speed factor. Without a key nothing changes, byte for byte.
//!
//! Enum values the dialect does not define (a newer ground station's MAV_TYPE, a command
//! number added after this dialect) do not make a frame unheard: the codec parses it leniently
//! after the signature check, and the node acts on the message with a neutral stand-in while
//! the number is kept ([`NodeStats::lenient_in`], [`VehicleNode::heard_heartbeat`]); an unknown
//! command is answered UNSUPPORTED carrying its own number.
//!
//! Failure injection (PX4's `failure mavlink_signal off`, MAVSDK's failure plugin): with
//! `SYS_FAILURE_EN = 1`, MAV_CMD_INJECT_FAILURE with unit FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL
//! and type OFF takes the **offboard link** dark both ways — nothing is sent on it, everything
//! that arrives on it is dropped and counted ([`NodeStats::dark_in`]) — as a radio link to the
//! companion or commander that fails; type OK brings it back. The ground-station link keeps
//! working, so a test (or a pilot) can end the blackout from there.

use std::net::SocketAddr;

use mavlink::dialects::common::*;
use mavlink::{MavHeader, Message};

use nalgebra::Vector3;

use super::codec::{decode_admitted, encode, encode_command_ack_raw, Inbound};
use super::ftp;
use super::lenient::{HeardHeartbeat, UnknownValue};
use super::signing::{RefusalLog, Refusals, SecretKey, Signing, Verdict, UNITS_PER_S};
use super::telemetry::{ids, IntervalError, LinkKind, Telemetry};
use crate::autopilot::{
    AttitudeTarget, Autopilot, CommandOutcome, LandedState, ParamError, ParamValue, Severity, SystemStatus,
};
use crate::stack::FlightStack;
use crate::vehicle::Vehicle;

/// What MAV_CMD_INJECT_FAILURE with `p` does, with failure injection `enabled`
/// (`SYS_FAILURE_EN`): its result, and the offboard link's darkness to set. Only the MAVLink
/// signal (FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, 105) off (1) or ok (0) is simulated; every other
/// unit or type is unsupported, as PX4 answers for what it cannot inject.
fn inject_failure(enabled: bool, p: [f32; 7]) -> (MavResult, Option<bool>) {
    if !enabled {
        return (MavResult::MAV_RESULT_DENIED, None);
    }
    let (unit, kind) = (p[0], p[1]);
    match (unit == FailureUnit::FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL as u32 as f32, kind) {
        (true, k) if k == FailureType::FAILURE_TYPE_OFF as u32 as f32 => (MavResult::MAV_RESULT_ACCEPTED, Some(true)),
        (true, k) if k == FailureType::FAILURE_TYPE_OK as u32 as f32 => (MavResult::MAV_RESULT_ACCEPTED, Some(false)),
        _ => (MavResult::MAV_RESULT_UNSUPPORTED, None),
    }
}

/// A point on the Earth: where the simulated vehicles' local origin is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeoPoint {
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// Altitude above mean sea level, m.
    pub alt_m: f64,
}

impl Default for GeoPoint {
    /// PX4 SITL's default home (Zurich).
    fn default() -> Self {
        Self { lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0 }
    }
}

/// Bytes to send on a link.
#[derive(Clone, Debug, PartialEq)]
pub struct Outgoing {
    /// Which link.
    pub link: LinkKind,
    /// To whom: one peer, or (None) everyone the link streams to.
    pub to: Option<SocketAddr>,
    /// One MAVLink frame.
    pub bytes: Vec<u8>,
}

/// Counters a test or a log can read.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NodeStats {
    /// Frames decoded.
    pub frames_in: u64,
    /// Frames or byte runs that did not decode.
    pub dropped_in: u64,
    /// Messages addressed to someone else.
    pub not_for_us: u64,
    /// Frames sent.
    pub frames_out: u64,
    /// Frames refused by the signature check, by kind (all zero without a key).
    pub refused: Refusals,
    /// Datagrams dropped on the offboard link while it was dark (failure injection).
    pub dark_in: u64,
    /// Frames heard only thanks to the lenient decode: an enum value the dialect does not
    /// define (counted in `frames_in` too; a command with an unknown number as well).
    pub lenient_in: u64,
    /// HEARTBEATs heard (from a ground station, a commander, another vehicle).
    pub heartbeats_in: u64,
}

/// The last HEARTBEAT a vehicle heard: from whom, when, and its numbers as sent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeerHeartbeat {
    /// The link it came in on.
    pub link: LinkKind,
    /// Its sender's system id.
    pub system_id: u32,
    /// Its sender's component id.
    pub component_id: u8,
    /// Simulated time it arrived, s.
    pub at_s: f64,
    /// Its numbers, the ones the dialect does not define too.
    pub heartbeat: HeardHeartbeat,
}

/// How often a vehicle warns about refused frames at most, s (simulated).
pub const REFUSAL_WARNING_PERIOD_S: f64 = 5.0;

#[derive(Clone)]
struct NodeSigning {
    signing: Signing,
    /// The signing timestamp at simulated time 0 (10 µs units since 2015).
    epoch: u64,
    log: RefusalLog,
}

#[derive(Clone)]
struct Link {
    kind: LinkKind,
    telemetry: Telemetry,
    peer: Option<SocketAddr>,
    sequence: u8,
}

/// One vehicle's MAVLink system. Clone: a fuzz target flies once and starts every input from a
/// copy.
#[derive(Clone)]
pub struct VehicleNode {
    /// MAVLink system id (on its network).
    pub system_id: u8,
    /// The MAVLink network it is on (0: the first; a fleet of more than 255 vehicles is several,
    /// each with its own ports: `port_plan.rs`).
    pub network: u16,
    /// The simulated vehicle.
    pub vehicle: Vehicle,
    /// Its autopilot.
    pub autopilot: Autopilot,
    /// Counters.
    pub stats: NodeStats,
    home: GeoPoint,
    links: [Link; 2],
    inbound: Vec<Inbound>,
    due: Vec<u32>,
    last_target: Option<AttitudeTarget>,
    last_heartbeat: Option<(u8, u32, SystemStatus)>,
    heard_heartbeat: Option<PeerHeartbeat>,
    signing: Option<NodeSigning>,
    /// Simulated time of the call being handled (what a frame sent now is signed with), s.
    clock_s: f64,
    /// The offboard link is dark (failure injection: MAVLink signal off).
    offboard_dark: bool,
    /// LOCAL_POSITION_NED is relative to where the vehicle stood at boot (its own origin, as
    /// each PX4 or ArduPilot SITL instance has), not to `home`.
    own_origin: bool,
    /// Where the vehicle stood at boot, in the shared frame, m.
    boot_position_m: Vector3<f64>,
}

/// Our component id (MAV_COMP_ID_AUTOPILOT1).
const COMPONENT: u8 = 1;
/// The message id of SET_MODE, which ArduPilot's COMMAND_ACK for it names as the command.
const SET_MODE_MESSAGE_ID: u16 = 11;
const EARTH_RADIUS_M: f64 = 6_371_000.0;

fn link_index(kind: LinkKind) -> usize {
    match kind {
        LinkKind::Offboard => 0,
        LinkKind::Gcs => 1,
    }
}

impl VehicleNode {
    /// A vehicle with system id `system_id` in the fleet frame whose origin is `home`, at time
    /// `now_s`, speaking the dialect of its autopilot's stack ([`Autopilot::for_stack`]).
    /// `quadform` vehicles report LOCAL_POSITION_NED in that shared frame; `px4` and
    /// `ardupilot` vehicles, as their SITL, relative to where they stand now (their own
    /// origin; [`VehicleNode::with_own_origin`] changes it).
    pub fn new(system_id: u8, vehicle: Vehicle, mut autopilot: Autopilot, home: GeoPoint, now_s: f64) -> Self {
        autopilot.set_system_id(system_id);
        let own_origin = autopilot.stack() != FlightStack::Quadform;
        let p = vehicle.state.position_m;
        let boot_position_m = if p.iter().all(|v| v.is_finite()) { p } else { Vector3::zeros() };
        // Each vehicle streams at its own phase (golden-ratio spread), so a fleet's telemetry is
        // spread over the milliseconds instead of bursting in one.
        let phase = (f64::from(system_id) * 0.618_033_988_75).fract();
        let link = |kind| Link { kind, telemetry: Telemetry::staggered(kind, now_s, phase), peer: None, sequence: 0 };
        Self {
            system_id,
            network: 0,
            vehicle,
            autopilot,
            stats: NodeStats::default(),
            home,
            links: [link(LinkKind::Offboard), link(LinkKind::Gcs)],
            inbound: Vec::new(),
            due: Vec::new(),
            last_target: None,
            last_heartbeat: None,
            heard_heartbeat: None,
            signing: None,
            clock_s: now_s,
            offboard_dark: false,
            own_origin,
            boot_position_m,
        }
    }

    /// The same vehicle running `stack`'s autopilot instead (its defaults, a preflight-check
    /// failure carried over), with that stack's default origin (own for `px4`/`ardupilot`).
    /// For the shell: `VehicleNode::new(id, vehicle, Autopilot::new(..), home, 0.0).with_stack(stack)`.
    pub fn with_stack(mut self, stack: FlightStack) -> Self {
        if stack == self.stack() {
            return self;
        }
        let v = &self.vehicle;
        let mut ap = Autopilot::for_stack(stack, &v.airframe, &v.profile, v.law.gains);
        if let Some(reason) = self.autopilot.preflight_failure() {
            ap.fail_preflight_check(reason.to_string());
        }
        ap.set_system_id(self.system_id);
        self.autopilot = ap;
        self.own_origin = stack != FlightStack::Quadform;
        self.last_heartbeat = None;
        self
    }

    /// The same vehicle on MAVLink network `network` (its ports are that network's plan).
    pub fn on_network(mut self, network: u16) -> Self {
        self.network = network;
        self
    }

    /// Report LOCAL_POSITION_NED relative to where the vehicle stood at boot, with that point
    /// in GPS_GLOBAL_ORIGIN and HOME_POSITION (`true`, multi-vehicle SITL), or in the fleet's
    /// shared frame whose origin is `home` (`false`). GLOBAL_POSITION_INT is the same either
    /// way: the vehicle's place on the Earth.
    pub fn with_own_origin(mut self, own: bool) -> Self {
        self.own_origin = own;
        self
    }

    /// Whether LOCAL_POSITION_NED is relative to the vehicle's own boot position.
    pub fn own_origin(&self) -> bool {
        self.own_origin
    }

    /// The flight stack whose dialect this vehicle speaks.
    pub fn stack(&self) -> FlightStack {
        self.autopilot.stack()
    }

    /// The local frame's origin on the Earth (GPS_GLOBAL_ORIGIN).
    pub fn origin(&self) -> GeoPoint {
        if self.own_origin {
            let b = self.boot_position_m;
            let (lat_deg, lon_deg) = self.geodetic(b.x, b.y);
            GeoPoint { lat_deg, lon_deg, alt_m: self.home.alt_m - b.z }
        } else {
            self.home
        }
    }

    /// The last HEARTBEAT this vehicle heard, on either link.
    pub fn heard_heartbeat(&self) -> Option<PeerHeartbeat> {
        self.heard_heartbeat
    }

    /// Whether the offboard link is dark (an injected MAVLink signal failure).
    pub fn offboard_dark(&self) -> bool {
        self.offboard_dark
    }

    /// Sign everything sent and accept only frames signed with `key`. `epoch` is the signing
    /// timestamp (10 µs units since 2015-01-01, [`super::signing::timestamp_10us`]) at simulated
    /// time 0: the shell reads the wall clock once, and simulated time counts on from it.
    pub fn with_signing(mut self, key: SecretKey, epoch: u64) -> Self {
        self.signing =
            Some(NodeSigning { signing: Signing::new(key, 0), epoch, log: RefusalLog::new(REFUSAL_WARNING_PERIOD_S) });
        self
    }

    /// Whether this vehicle signs (and requires signatures).
    pub fn signs(&self) -> bool {
        self.signing.is_some()
    }

    /// The last peer that talked to `link`, if any.
    pub fn peer(&self, link: LinkKind) -> Option<SocketAddr> {
        self.links[link_index(link)].peer
    }

    /// Advance the autopilot and the physics by `dt_s`, ending at `now_s + dt_s`.
    pub fn step(&mut self, now_s: f64, dt_s: f64) {
        self.autopilot.update(now_s, &mut self.vehicle);
        self.vehicle.step(dt_s);
    }

    /// Push the telemetry due at `now_s` on both links, and any status texts. A change of
    /// mode, arming or system status is announced at once with an extra HEARTBEAT (MAVSDK
    /// gives up on an offboard start that the heartbeat does not confirm within 3 s).
    pub fn telemetry(&mut self, now_s: f64, out: &mut Vec<Outgoing>) {
        self.clock_s = now_s;
        let hb = self.autopilot.heartbeat();
        let fields = (hb.base_mode, hb.custom_mode, hb.system_status);
        if self.last_heartbeat != Some(fields) {
            self.last_heartbeat = Some(fields);
            if let Some(m) = self.build(ids::HEARTBEAT, now_s) {
                self.send(LinkKind::Offboard, None, &m, out);
                self.send(LinkKind::Gcs, None, &m, out);
            }
        }
        for l in 0..2 {
            self.due.clear();
            self.links[l].telemetry.due(now_s, &mut self.due);
            for k in 0..self.due.len() {
                let id = self.due[k];
                if let Some(m) = self.build(id, now_s) {
                    let kind = self.links[l].kind;
                    self.send(kind, None, &m, out);
                }
            }
        }
        for (severity, text) in self.autopilot.take_status_texts() {
            let m =
                MavMessage::STATUSTEXT(STATUSTEXT_DATA { severity: severity_of(severity), text: text.as_str().into() });
            self.send(LinkKind::Offboard, None, &m, out);
            self.send(LinkKind::Gcs, None, &m, out);
        }
    }

    /// Handle the bytes `from` sent to `link` at `now_s`.
    pub fn on_datagram(&mut self, now_s: f64, link: LinkKind, from: SocketAddr, bytes: &[u8], out: &mut Vec<Outgoing>) {
        self.clock_s = now_s;
        if link == LinkKind::Offboard && self.offboard_dark {
            self.stats.dark_in += 1;
            return;
        }
        self.inbound.clear();
        let now = signing_time(self.signing.as_ref(), now_s);
        let (signing, refused) = (&mut self.signing, &mut self.stats.refused);
        let dropped = decode_admitted(bytes, &mut self.inbound, |frame| match signing {
            None => true,
            Some(s) => {
                let verdict = s.signing.verify(now, frame);
                refused.count(verdict);
                verdict == Verdict::Accepted
            }
        });
        self.stats.dropped_in += dropped;
        self.warn_refusals(now_s, from);
        if !self.inbound.is_empty() {
            self.links[link_index(link)].peer = Some(from);
        }
        let inbound = std::mem::take(&mut self.inbound);
        for frame in &inbound {
            self.stats.frames_in += 1;
            match frame {
                Inbound::Message { header, message, unknown } => {
                    if !unknown.is_empty() {
                        self.stats.lenient_in += 1;
                        self.note_unknown(header, message, unknown);
                    }
                    if let Some(heartbeat) = HeardHeartbeat::of(message, unknown) {
                        self.stats.heartbeats_in += 1;
                        self.heard_heartbeat = Some(PeerHeartbeat {
                            link,
                            system_id: header.system_id,
                            component_id: header.component_id,
                            at_s: now_s,
                            heartbeat,
                        });
                    }
                    self.on_message(now_s, link, from, header, message, out)
                }
                Inbound::UnknownCommand { header, command, target_system, target_component } => {
                    self.stats.lenient_in += 1;
                    if self.is_for_us(*target_system, *target_component) {
                        let h = self.header(link);
                        let mut bytes = Vec::with_capacity(32);
                        encode_command_ack_raw(h, *command, MavResult::MAV_RESULT_UNSUPPORTED as u8, &mut bytes);
                        self.sign(now_s, link, &mut bytes);
                        self.emit(Outgoing { link, to: Some(from), bytes }, out);
                        tracing::debug!(system = self.system_id, command, from = header.system_id, "unknown command");
                    } else {
                        self.stats.not_for_us += 1;
                    }
                }
            }
        }
        self.inbound = inbound;
    }

    /// Say (at debug level) what was heard with values the dialect does not define.
    fn note_unknown(&self, header: &MavHeader, message: &MavMessage, unknown: &[UnknownValue]) {
        for u in unknown {
            tracing::debug!(
                system = self.system_id,
                from = header.system_id,
                message = message.message_name(),
                enum_type = u.enum_type,
                raw = u.raw,
                "a value this dialect does not define, heard leniently"
            );
        }
    }

    /// Log the refusals since the last warning, at most every [`REFUSAL_WARNING_PERIOD_S`].
    fn warn_refusals(&mut self, now_s: f64, from: SocketAddr) {
        let Some(s) = &mut self.signing else { return };
        if let Some(since) = s.log.due(now_s, self.stats.refused) {
            tracing::warn!(system = self.system_id, %from, "signing is on: refused {since} frame(s)");
        }
    }

    /// Sign the frame in `bytes` if this vehicle signs.
    fn sign(&mut self, now_s: f64, link: LinkKind, bytes: &mut Vec<u8>) {
        let now = signing_time(self.signing.as_ref(), now_s);
        if let Some(s) = &mut self.signing {
            s.signing.sign_with_link(now, bytes, 0, link_index(link) as u8);
        }
    }

    fn is_for_us(&self, target_system: u8, target_component: u8) -> bool {
        (target_system == 0 || target_system == self.system_id)
            && (target_component == 0 || target_component == COMPONENT)
    }

    fn header(&mut self, link: LinkKind) -> MavHeader {
        let l = &mut self.links[link_index(link)];
        let h = MavHeader { system_id: u32::from(self.system_id), component_id: COMPONENT, sequence: l.sequence };
        l.sequence = l.sequence.wrapping_add(1);
        h
    }

    fn send(&mut self, link: LinkKind, to: Option<SocketAddr>, message: &MavMessage, out: &mut Vec<Outgoing>) {
        let header = self.header(link);
        let mut bytes = Vec::with_capacity(64);
        encode(header, message, &mut bytes);
        self.sign(self.clock_s, link, &mut bytes);
        self.emit(Outgoing { link, to, bytes }, out);
    }

    /// Push `o`, unless its link is dark.
    fn emit(&mut self, o: Outgoing, out: &mut Vec<Outgoing>) {
        if o.link == LinkKind::Offboard && self.offboard_dark {
            return;
        }
        self.stats.frames_out += 1;
        out.push(o);
    }

    fn on_message(
        &mut self,
        now_s: f64,
        link: LinkKind,
        from: SocketAddr,
        h: &MavHeader,
        m: &MavMessage,
        out: &mut Vec<Outgoing>,
    ) {
        use MavMessage as M;
        // Every message type with target fields (a type with a system but no component, like
        // SET_MODE, is for any component of the system).
        if let Some(s) = m.target_system_id() {
            if !self.is_for_us(s, m.target_component_id().unwrap_or(0)) {
                self.stats.not_for_us += 1;
                return;
            }
        }
        match m {
            M::COMMAND_LONG(c) => {
                let p = [c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7];
                self.on_command(now_s, link, from, c.command, p, out);
            }
            M::COMMAND_INT(c) => {
                let p = [c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z];
                self.on_command(now_s, link, from, c.command, p, out);
            }
            M::HEARTBEAT(_) => {
                if let Ok(sysid) = u8::try_from(h.system_id) {
                    self.autopilot.gcs_heartbeat(now_s, sysid);
                }
            }
            // SET_MODE (deprecated, still sent by MAVProxy and MAVROS): PX4 turns it into
            // DO_SET_MODE and acks that; ArduPilot acks it with the message's own id (11).
            #[allow(deprecated)]
            M::SET_MODE(m) if self.stack() != FlightStack::Quadform => {
                let outcome =
                    self.autopilot.command_set_custom_mode(now_s, m.base_mode.bits(), m.custom_mode, &self.vehicle);
                let result = map_outcome(outcome);
                if self.stack() == FlightStack::ArduPilot {
                    let hd = self.header(link);
                    let mut bytes = Vec::with_capacity(32);
                    encode_command_ack_raw(hd, SET_MODE_MESSAGE_ID, result as u8, &mut bytes);
                    self.sign(now_s, link, &mut bytes);
                    self.emit(Outgoing { link, to: Some(from), bytes }, out);
                } else {
                    self.ack(link, from, MavCmd::MAV_CMD_DO_SET_MODE, result, out);
                }
            }
            M::FILE_TRANSFER_PROTOCOL(f) => {
                let reply = MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
                    target_network: 0,
                    target_system: u8::try_from(h.system_id).unwrap_or(0),
                    target_component: h.component_id,
                    payload: ftp::answer(&f.payload),
                });
                self.send(link, Some(from), &reply, out);
            }
            M::SET_ATTITUDE_TARGET(s) => {
                let t = attitude_target_of(s);
                match self.autopilot.offboard_setpoint(now_s, &t) {
                    Ok(()) => self.last_target = Some(t),
                    Err(e) => tracing::debug!(system = self.system_id, ?e, "setpoint rejected"),
                }
            }
            M::PARAM_REQUEST_LIST(_) => {
                for i in 0..self.autopilot.param_count() {
                    if let Some(pv) = self.param_value(i) {
                        self.send(link, Some(from), &pv, out);
                    }
                }
            }
            M::PARAM_REQUEST_READ(r) => {
                let index = if r.param_index >= 0 {
                    Some(r.param_index as usize)
                } else {
                    r.param_id
                        .to_str()
                        .ok()
                        .and_then(|name| self.autopilot.param_by_name(name.trim_end_matches('\0')))
                        .map(|(i, _)| i)
                };
                match index.and_then(|i| self.param_value(i)) {
                    Some(pv) => self.send(link, Some(from), &pv, out),
                    None => tracing::debug!(system = self.system_id, "PARAM_REQUEST_READ for an unknown parameter"),
                }
            }
            M::PARAM_SET(p) => {
                let name = p.param_id.to_str().unwrap_or("").trim_end_matches('\0').to_string();
                match self.decode_param_set(&name, p.param_value, p.param_type as u8) {
                    Ok((i, _)) => {
                        if let Some(pv) = self.param_value(i) {
                            // PX4 broadcasts the new value on every link.
                            self.send(link, Some(from), &pv, out);
                            let other = if link == LinkKind::Gcs { LinkKind::Offboard } else { LinkKind::Gcs };
                            self.send(other, None, &pv, out);
                        }
                    }
                    Err(e) => {
                        let text = e.status_text(self.stack(), &name);
                        let st = MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                            severity: MavSeverity::MAV_SEVERITY_WARNING,
                            text: text.as_str().into(),
                        });
                        self.send(link, Some(from), &st, out);
                        // Answer with the value it still has, so a client does not wait forever.
                        if let Some((i, _)) = self.autopilot.param_by_name(&name) {
                            if let Some(pv) = self.param_value(i) {
                                self.send(link, Some(from), &pv, out);
                            }
                        }
                    }
                }
            }
            M::MISSION_REQUEST_LIST(_) => {
                let mc =
                    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA { count: 0, target_system: 0, target_component: 0 });
                self.send(link, Some(from), &mc, out);
            }
            // A request has tc1 = 0: answer with our time in tc1 and their ts1 echoed.
            M::TIMESYNC(t) if t.tc1 == 0 => {
                let reply = MavMessage::TIMESYNC(TIMESYNC_DATA { tc1: nanos(now_s), ts1: t.ts1 });
                self.send(link, Some(from), &reply, out);
            }
            // A request has target 0/0 (PX4's `handle_message_ping`): echo time_usec and seq,
            // addressed to the sender. Anything else is a response to a ping of someone's
            // (this vehicle sends none): never answered, so two pingers cannot loop. The dialect
            // marks PING superseded by TIMESYNC; PX4 still answers it.
            #[allow(deprecated)]
            M::PING(p) if p.target_system == 0 && p.target_component == 0 => {
                let Ok(target_system) = u8::try_from(h.system_id) else {
                    return; // no MAVLink frame carries a system id above 255
                };
                let reply = MavMessage::PING(PING_DATA {
                    time_usec: p.time_usec,
                    seq: p.seq,
                    target_system,
                    target_component: h.component_id,
                });
                self.send(link, Some(from), &reply, out);
            }
            _ => {}
        }
    }

    // MAVSDK and QGroundControl still send the legacy request commands (520 above all).
    #[allow(deprecated)]
    fn on_command(
        &mut self,
        now_s: f64,
        link: LinkKind,
        from: SocketAddr,
        command: MavCmd,
        p: [f32; 7],
        out: &mut Vec<Outgoing>,
    ) {
        use MavCmd as C;
        let result = match command {
            C::MAV_CMD_COMPONENT_ARM_DISARM => {
                let force = (p[1] - 21196.0).abs() < 0.5;
                map_outcome(self.autopilot.command_arm(now_s, p[0] > 0.5, force, &self.vehicle))
            }
            C::MAV_CMD_DO_SET_MODE if self.stack() == FlightStack::ArduPilot => {
                // param2 is ArduCopter's mode number (a float, as every COMMAND_LONG param).
                let base = p[0].clamp(0.0, 255.0) as u8;
                let number = if p[1].is_finite() && p[1] >= 0.0 { p[1].min(u32::MAX as f32) as u32 } else { u32::MAX };
                map_outcome(self.autopilot.command_set_custom_mode(now_s, base, number, &self.vehicle))
            }
            C::MAV_CMD_DO_SET_MODE => {
                let (base, main, sub) =
                    (p[0].clamp(0.0, 255.0) as u8, p[1].clamp(0.0, 255.0) as u8, p[2].clamp(0.0, 255.0) as u8);
                map_outcome(self.autopilot.command_set_mode(now_s, base, main, sub, &self.vehicle))
            }
            C::MAV_CMD_NAV_TAKEOFF => {
                // param7: PX4 the altitude above mean sea level of the local origin's datum,
                // ArduPilot the height above home (GCS_Mavlink.cpp); NaN: the default height.
                let alt = if !p[6].is_finite() {
                    None
                } else if self.stack() == FlightStack::ArduPilot {
                    Some(f64::from(p[6]))
                } else {
                    Some(f64::from(p[6]) - self.origin().alt_m)
                };
                map_outcome(self.autopilot.command_takeoff(now_s, alt, &self.vehicle))
            }
            C::MAV_CMD_NAV_LAND => map_outcome(self.autopilot.command_land(now_s, &self.vehicle)),
            C::MAV_CMD_NAV_RETURN_TO_LAUNCH => map_outcome(self.autopilot.command_return(now_s, &self.vehicle)),
            C::MAV_CMD_SET_MESSAGE_INTERVAL => {
                let id = p[0];
                if !(0.0..=1e6).contains(&id) {
                    MavResult::MAV_RESULT_DENIED
                } else {
                    match self.links[link_index(link)].telemetry.set_interval(id as u32, p[1], now_s) {
                        Ok(_) => MavResult::MAV_RESULT_ACCEPTED,
                        Err(IntervalError::NotStreamable) => MavResult::MAV_RESULT_UNSUPPORTED,
                        Err(IntervalError::BadInterval) => MavResult::MAV_RESULT_DENIED,
                    }
                }
            }
            C::MAV_CMD_REQUEST_MESSAGE => {
                let id = p[0];
                let msg = if (0.0..=1e6).contains(&id) { self.build(id as u32, now_s) } else { None };
                match msg {
                    Some(m) => {
                        self.ack(link, from, command, MavResult::MAV_RESULT_ACCEPTED, out);
                        self.send(link, Some(from), &m, out);
                        return;
                    }
                    None => MavResult::MAV_RESULT_DENIED,
                }
            }
            C::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
            | C::MAV_CMD_REQUEST_PROTOCOL_VERSION
            | C::MAV_CMD_GET_HOME_POSITION => {
                let id = match command {
                    C::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => ids::AUTOPILOT_VERSION,
                    C::MAV_CMD_REQUEST_PROTOCOL_VERSION => ids::PROTOCOL_VERSION,
                    _ => ids::HOME_POSITION,
                };
                self.ack(link, from, command, MavResult::MAV_RESULT_ACCEPTED, out);
                if let Some(m) = self.build(id, now_s) {
                    self.send(link, Some(from), &m, out);
                }
                return;
            }
            C::MAV_CMD_INJECT_FAILURE => {
                let (result, dark) = inject_failure(self.autopilot.params().failure_injection, p);
                self.ack(link, from, command, result, out);
                if let Some(dark) = dark.filter(|&d| d != self.offboard_dark) {
                    let text = if dark {
                        "Failure injected: MAVLink signal off (offboard link dark)"
                    } else {
                        "Failure cleared: MAVLink signal back (offboard link)"
                    };
                    self.offboard_dark = dark;
                    let m = MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                        severity: MavSeverity::MAV_SEVERITY_WARNING,
                        text: text.into(),
                    });
                    self.send(LinkKind::Gcs, None, &m, out);
                    self.send(LinkKind::Offboard, None, &m, out);
                    tracing::warn!(system = self.system_id, dark, "failure injection: offboard link");
                }
                return;
            }
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        };
        self.ack(link, from, command, result, out);
    }

    fn ack(&mut self, link: LinkKind, to: SocketAddr, command: MavCmd, result: MavResult, out: &mut Vec<Outgoing>) {
        let m = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA { command, result });
        self.send(link, Some(to), &m, out);
    }

    /// PARAM_SET's `param_value` as the stack reads it: `px4` byte-wise by the parameter's
    /// own type, refused when `param_type` is not that type (mavlink_parameters.cpp); `quadform`
    /// and `ardupilot` as the number it is (C cast; ArduPilot rounds integers).
    fn decode_param_set(&mut self, name: &str, raw: f32, param_type: u8) -> Result<(usize, ParamValue), ParamError> {
        if self.stack() == FlightStack::Px4 {
            let (_, current) = self.autopilot.param_by_name(name).ok_or(ParamError::Unknown)?;
            if current.mav_param_type() != param_type {
                return Err(ParamError::TypeMismatch);
            }
            let v = ParamValue::from_bytewise_f32(raw, param_type).ok_or(ParamError::TypeMismatch)?;
            let number = match v {
                ParamValue::Real32(f) => f,
                ParamValue::Int8(i) => f32::from(i),
                ParamValue::Int16(i) => f32::from(i),
                // Exact for every value a PX4 INT32 parameter here can take (|v| ≤ 2^24).
                ParamValue::Int32(i) => i as f32,
            };
            return self.autopilot.param_set(name, number);
        }
        self.autopilot.param_set(name, raw)
    }

    fn param_value(&self, index: usize) -> Option<MavMessage> {
        let (name, value) = self.autopilot.param_by_index(index)?;
        let param_type = match value {
            ParamValue::Int8(_) => MavParamType::MAV_PARAM_TYPE_INT8,
            ParamValue::Int16(_) => MavParamType::MAV_PARAM_TYPE_INT16,
            ParamValue::Int32(_) => MavParamType::MAV_PARAM_TYPE_INT32,
            ParamValue::Real32(_) => MavParamType::MAV_PARAM_TYPE_REAL32,
        };
        let param_value = if self.stack() == FlightStack::Px4 { value.to_bytewise_f32() } else { value.as_f32() };
        Some(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value,
            param_count: self.autopilot.param_count() as u16,
            param_index: index as u16,
            param_id: name.into(),
            param_type,
        }))
    }

    /// Build message `id` from the vehicle's current state as its sensors report it
    /// ([`Vehicle::reported_state`]: the true state unless they are noisy), None: not one we
    /// can send.
    // PROTOCOL_VERSION is deprecated but QGroundControl still asks for it.
    #[allow(deprecated)]
    pub fn build(&self, id: u32, now_s: f64) -> Option<MavMessage> {
        let s = &self.vehicle.reported_state();
        let t_ms = (now_s * 1000.0).max(0.0) as u32;
        let (roll, pitch, yaw) = s.attitude.euler_angles();
        let w = s.body_rate_radps;
        Some(match id {
            ids::HEARTBEAT => {
                let hb = self.autopilot.heartbeat();
                MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    custom_mode: hb.custom_mode,
                    mavtype: MavType::MAV_TYPE_QUADROTOR,
                    autopilot: if self.stack() == FlightStack::ArduPilot {
                        MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA
                    } else {
                        MavAutopilot::MAV_AUTOPILOT_PX4
                    },
                    base_mode: MavModeFlag::from_bits_truncate(hb.base_mode),
                    system_status: match hb.system_status {
                        SystemStatus::Standby => MavState::MAV_STATE_STANDBY,
                        SystemStatus::Active => MavState::MAV_STATE_ACTIVE,
                        SystemStatus::Critical => MavState::MAV_STATE_CRITICAL,
                    },
                    mavlink_version: 3,
                })
            }
            ids::SYS_STATUS => {
                use MavSysStatusSensor as S;
                let sensors = S::MAV_SYS_STATUS_SENSOR_3D_GYRO
                    | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL
                    | S::MAV_SYS_STATUS_SENSOR_3D_MAG
                    | S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                    | S::MAV_SYS_STATUS_SENSOR_GPS
                    | S::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                    | S::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                    | S::MAV_SYS_STATUS_SENSOR_YAW_POSITION
                    | S::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                    | S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
                    | S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                    | S::MAV_SYS_STATUS_PREARM_CHECK;
                // PX4 sets the pre-arm check's health bit only while the vehicle could arm.
                let mut health = if self.autopilot.preflight_failure().is_some() {
                    sensors - S::MAV_SYS_STATUS_PREARM_CHECK
                } else {
                    sensors
                };
                // ArduPilot sets GEOFENCE healthy whenever its fence has not failed, present or not
                // (GCS::update_sensor_status_flags); a clear bit is a breach to MAVProxy.
                if self.stack() == FlightStack::ArduPilot {
                    health |= S::MAV_SYS_STATUS_GEOFENCE;
                }
                MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                    onboard_control_sensors_present: sensors,
                    onboard_control_sensors_enabled: sensors,
                    onboard_control_sensors_health: health,
                    load: 100,
                    voltage_battery: 16_200,
                    current_battery: -1,
                    drop_rate_comm: 0,
                    errors_comm: 0,
                    errors_count1: 0,
                    errors_count2: 0,
                    errors_count3: 0,
                    errors_count4: 0,
                    battery_remaining: 100,
                })
            }
            ids::SYSTEM_TIME => MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA { time_unix_usec: 0, time_boot_ms: t_ms }),
            ids::EXTENDED_SYS_STATE => MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                landed_state: match self.autopilot.landed_state(&self.vehicle) {
                    LandedState::OnGround => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
                    LandedState::Takeoff => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
                    LandedState::InAir => MavLandedState::MAV_LANDED_STATE_IN_AIR,
                    LandedState::Landing => MavLandedState::MAV_LANDED_STATE_LANDING,
                },
            }),
            ids::ATTITUDE => MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: t_ms,
                roll: roll as f32,
                pitch: pitch as f32,
                yaw: yaw as f32,
                rollspeed: w.x as f32,
                pitchspeed: w.y as f32,
                yawspeed: w.z as f32,
            }),
            ids::ATTITUDE_QUATERNION => {
                let q = s.attitude;
                MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                    time_boot_ms: t_ms,
                    q1: q.w as f32,
                    q2: q.i as f32,
                    q3: q.j as f32,
                    q4: q.k as f32,
                    rollspeed: w.x as f32,
                    pitchspeed: w.y as f32,
                    yawspeed: w.z as f32,
                })
            }
            ids::LOCAL_POSITION_NED => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: t_ms,
                x: (s.position_m.x - self.local_offset().x) as f32,
                y: (s.position_m.y - self.local_offset().y) as f32,
                z: (s.position_m.z - self.local_offset().z) as f32,
                vx: s.velocity_mps.x as f32,
                vy: s.velocity_mps.y as f32,
                vz: s.velocity_mps.z as f32,
            }),
            ids::GLOBAL_POSITION_INT => {
                let (lat, lon) = self.geodetic(s.position_m.x, s.position_m.y);
                let v = s.velocity_mps;
                let hdg = (yaw.to_degrees().rem_euclid(360.0) * 100.0) as u16;
                MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: t_ms,
                    lat: (lat * 1e7) as i32,
                    lon: (lon * 1e7) as i32,
                    alt: ((self.home.alt_m - s.position_m.z) * 1000.0) as i32,
                    relative_alt: ((self.local_offset().z - s.position_m.z) * 1000.0) as i32,
                    vx: (v.x * 100.0).clamp(-32767.0, 32767.0) as i16,
                    vy: (v.y * 100.0).clamp(-32767.0, 32767.0) as i16,
                    vz: (v.z * 100.0).clamp(-32767.0, 32767.0) as i16,
                    hdg,
                })
            }
            ids::ATTITUDE_TARGET => {
                let sp = self.vehicle.setpoint;
                let q = sp.attitude;
                let hover = self.autopilot.hover_throttle();
                let thrust = (sp.thrust_n / self.vehicle.airframe.weight_n() * hover).clamp(0.0, 1.0);
                MavMessage::ATTITUDE_TARGET(ATTITUDE_TARGET_DATA {
                    time_boot_ms: t_ms,
                    q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
                    body_roll_rate: sp.body_rate_radps.x as f32,
                    body_pitch_rate: sp.body_rate_radps.y as f32,
                    body_yaw_rate: sp.body_rate_radps.z as f32,
                    thrust: thrust as f32,
                    type_mask: AttitudeTargetTypemask::empty(),
                })
            }
            ids::TIMESYNC => MavMessage::TIMESYNC(TIMESYNC_DATA { tc1: 0, ts1: nanos(now_s) }),
            // The local frame's origin: `home` shared by the fleet, or the vehicle's own.
            ids::GPS_GLOBAL_ORIGIN => {
                let o = self.origin();
                MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                    latitude: (o.lat_deg * 1e7) as i32,
                    longitude: (o.lon_deg * 1e7) as i32,
                    altitude: (o.alt_m * 1000.0) as i32,
                })
            }
            ids::HOME_POSITION => MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                latitude: (self.origin().lat_deg * 1e7) as i32,
                longitude: (self.origin().lon_deg * 1e7) as i32,
                altitude: (self.origin().alt_m * 1000.0) as i32,
                x: 0.0,
                y: 0.0,
                z: 0.0,
                q: [1.0, 0.0, 0.0, 0.0],
                approach_x: 0.0,
                approach_y: 0.0,
                approach_z: 0.0,
            }),
            ids::AUTOPILOT_VERSION => {
                use MavProtocolCapability as P;
                let common = P::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | P::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                    | P::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | P::MAV_PROTOCOL_CAPABILITY_MISSION_INT;
                // PX4 sends INT32 parameters byte-wise and says so; ArduPilot casts. Both
                // speak FTP (answered with PX4's NAKs, link/ftp.rs).
                let (capabilities, flight_sw_version) = match self.stack() {
                    FlightStack::Quadform => (common | P::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST, 0x0001_00FF),
                    // 1.15.0 release, PX4's encoding (major << 24 | minor << 16 | patch << 8 | type).
                    FlightStack::Px4 => (
                        common | P::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE | P::MAV_PROTOCOL_CAPABILITY_FTP,
                        0x010F_00FF,
                    ),
                    // 4.5.0 official, ArduPilot's encoding (the same layout).
                    FlightStack::ArduPilot => (
                        common | P::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST | P::MAV_PROTOCOL_CAPABILITY_FTP,
                        0x0405_00FF,
                    ),
                };
                MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
                    capabilities,
                    uid: 0x5146_0000_0000_0000 | u64::from(self.system_id),
                    flight_sw_version,
                    middleware_sw_version: 0,
                    os_sw_version: 0,
                    board_version: 0,
                    vendor_id: 0,
                    product_id: 0,
                    flight_custom_version: *b"quadform",
                    middleware_custom_version: [0; 8],
                    os_custom_version: [0; 8],
                })
            }
            ids::PROTOCOL_VERSION => MavMessage::PROTOCOL_VERSION(PROTOCOL_VERSION_DATA {
                version: 200,
                min_version: 100,
                max_version: 200,
                spec_version_hash: [0; 8],
                library_version_hash: [0; 8],
            }),
            _ => return None,
        })
    }

    /// What LOCAL_POSITION_NED subtracts from the shared-frame position, m.
    fn local_offset(&self) -> Vector3<f64> {
        if self.own_origin {
            self.boot_position_m
        } else {
            Vector3::zeros()
        }
    }

    /// Latitude and longitude (degrees) of the shared-frame NED point (x north, y east).
    fn geodetic(&self, north_m: f64, east_m: f64) -> (f64, f64) {
        let lat = self.home.lat_deg + (north_m / EARTH_RADIUS_M).to_degrees();
        let lon = self.home.lon_deg + (east_m / (EARTH_RADIUS_M * self.home.lat_deg.to_radians().cos())).to_degrees();
        (lat, lon)
    }
}

/// The signing timestamp at simulated time `now_s` (0 without signing).
fn signing_time(signing: Option<&NodeSigning>, now_s: f64) -> u64 {
    signing.map_or(0, |s| s.epoch.saturating_add((now_s.max(0.0) * UNITS_PER_S) as u64))
}

fn nanos(now_s: f64) -> i64 {
    (now_s * 1e9) as i64
}

fn map_outcome(o: CommandOutcome) -> MavResult {
    match o {
        CommandOutcome::Accepted => MavResult::MAV_RESULT_ACCEPTED,
        CommandOutcome::TemporarilyRejected => MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        CommandOutcome::Denied => MavResult::MAV_RESULT_DENIED,
        CommandOutcome::Unsupported => MavResult::MAV_RESULT_UNSUPPORTED,
        CommandOutcome::Failed => MavResult::MAV_RESULT_FAILED,
    }
}

fn severity_of(s: Severity) -> MavSeverity {
    match s {
        Severity::Emergency => MavSeverity::MAV_SEVERITY_EMERGENCY,
        Severity::Alert => MavSeverity::MAV_SEVERITY_ALERT,
        Severity::Critical => MavSeverity::MAV_SEVERITY_CRITICAL,
        Severity::Error => MavSeverity::MAV_SEVERITY_ERROR,
        Severity::Warning => MavSeverity::MAV_SEVERITY_WARNING,
        Severity::Notice => MavSeverity::MAV_SEVERITY_NOTICE,
        Severity::Info => MavSeverity::MAV_SEVERITY_INFO,
        Severity::Debug => MavSeverity::MAV_SEVERITY_DEBUG,
    }
}

/// The in-crate form of a `SET_ATTITUDE_TARGET`, its fields as they came (validated later,
/// by the autopilot). Lockstep hands its vehicles the same conversion of the message a
/// commander would have sent, so that it is the digital twin of a flight over MAVLink.
pub fn attitude_target_of(s: &SET_ATTITUDE_TARGET_DATA) -> AttitudeTarget {
    AttitudeTarget {
        q_wxyz: s.q,
        body_rate_radps: [s.body_roll_rate, s.body_pitch_rate, s.body_yaw_rate],
        thrust_norm: s.thrust,
        type_mask: s.type_mask.bits(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::codec::{decode_datagram, encode};
    use crate::link::signing::{SecretKey, Signing};
    use crate::{Airframe, AttitudeGains, Ground, Profile, RigidBodyState, Vehicle};
    use nalgebra::Vector3;

    fn node() -> VehicleNode {
        node_with_id(1)
    }

    fn node_with_id(system_id: u8) -> VehicleNode {
        let a = Airframe::paper();
        let p = Profile::realistic(&a, 2.5);
        let v = Vehicle::new(
            a,
            p,
            AttitudeGains::default(),
            RigidBodyState::at_rest(Vector3::zeros()),
            Some(Ground { z_m: 0.0 }),
        );
        VehicleNode::new(system_id, v, Autopilot::new(&a, &p, AttitudeGains::default()), GeoPoint::default(), 0.0)
    }

    fn gcs() -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], 14540))
    }

    fn frame(m: &MavMessage) -> Vec<u8> {
        let mut b = Vec::new();
        encode(MavHeader { system_id: 255, component_id: 190, sequence: 0 }, m, &mut b);
        b
    }

    fn answers(n: &mut VehicleNode, bytes: &[u8]) -> Vec<MavMessage> {
        let mut out = Vec::new();
        n.on_datagram(0.0, LinkKind::Offboard, gcs(), bytes, &mut out);
        let mut decoded = Vec::new();
        for o in &out {
            decode_datagram(&o.bytes, &mut decoded);
        }
        decoded
            .into_iter()
            .filter_map(|d| match d {
                Inbound::Message { message, .. } => Some(*message),
                Inbound::UnknownCommand { .. } => None,
            })
            .collect()
    }

    /// Every targeted message the vehicle acts on (and some it does not), addressed to
    /// `system`/`component`.
    fn targeted(system: u8, component: u8) -> Vec<MavMessage> {
        let command = COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
            param1: 148.0,
            target_system: system,
            target_component: component,
            ..COMMAND_LONG_DATA::default()
        };
        let command_int = COMMAND_INT_DATA {
            command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
            param1: 148.0,
            target_system: system,
            target_component: component,
            ..COMMAND_INT_DATA::default()
        };
        let mut param_id = [0u8; 16];
        param_id[..13].copy_from_slice(b"MPC_THR_HOVER");
        vec![
            MavMessage::COMMAND_LONG(command.clone()),
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                param1: 30.0,
                param2: 1000.0,
                ..command
            }),
            MavMessage::COMMAND_INT(command_int),
            MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
                target_system: system,
                target_component: component,
            }),
            MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: 0,
                target_system: system,
                target_component: component,
                param_id: param_id.into(),
            }),
            MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: 0.45,
                target_system: system,
                target_component: component,
                param_id: param_id.into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            }),
            MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
                target_system: system,
                target_component: component,
            }),
        ]
    }

    #[test]
    fn messages_for_another_system_or_component_are_ignored_and_counted() {
        for (system, component) in [(2, 1), (1, 2), (2, 0), (0, 190)] {
            let mut n = node();
            for m in targeted(system, component) {
                assert_eq!(answers(&mut n, &frame(&m)), [], "{system}/{component}: {m:?}");
            }
            // Setpoints and mode changes for someone else change nothing either.
            let sp = MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
                q: [1.0, 0.0, 0.0, 0.0],
                thrust: 0.9,
                target_system: system,
                target_component: component,
                ..SET_ATTITUDE_TARGET_DATA::default()
            });
            let pos = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
                target_system: system,
                target_component: component,
                ..SET_POSITION_TARGET_LOCAL_NED_DATA::default()
            });
            for m in [sp, pos] {
                assert_eq!(answers(&mut n, &frame(&m)), []);
            }
            assert_eq!(n.last_target, None, "{system}/{component}: a setpoint for someone else was taken");
            assert_eq!(n.stats.not_for_us, 9, "{system}/{component}");
            assert_eq!(
                n.autopilot.param_by_name("MPC_THR_HOVER").map(|(_, v)| v),
                node().autopilot.param_by_name("MPC_THR_HOVER").map(|(_, v)| v)
            );
        }
        // SET_MODE (deprecated, but a client may send it) names a system and no component.
        #[allow(deprecated)]
        let set_mode = MavMessage::SET_MODE(SET_MODE_DATA {
            target_system: 2,
            custom_mode: 0x0006_0000,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        });
        let mut n = node();
        answers(&mut n, &frame(&set_mode));
        assert_eq!(n.stats.not_for_us, 1);
    }

    #[test]
    fn messages_for_us_or_broadcast_are_answered() {
        for (system, component) in [(1, 1), (0, 0), (1, 0), (0, 1)] {
            let mut n = node();
            for m in targeted(system, component) {
                assert!(!answers(&mut n, &frame(&m)).is_empty(), "{system}/{component}: {m:?}");
            }
            assert_eq!(n.stats.not_for_us, 0);
        }
    }

    #[allow(deprecated)] // PING: superseded by TIMESYNC in the dialect, still answered by PX4
    fn ping(time_usec: u64, seq: u32, target_system: u8, target_component: u8) -> MavMessage {
        MavMessage::PING(PING_DATA { time_usec, seq, target_system, target_component })
    }

    fn command(command: MavCmd, p: [f32; 3]) -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: 1,
            target_component: 1,
            command,
            param1: p[0],
            param2: p[1],
            param3: p[2],
            ..COMMAND_LONG_DATA::default()
        })
    }

    /// What arrives on `link` from the GCS port at `now_s`, decoded, with the links it went out on.
    fn on_link(n: &mut VehicleNode, now_s: f64, link: LinkKind, m: &MavMessage) -> Vec<(LinkKind, MavMessage)> {
        let mut out = Vec::new();
        n.on_datagram(now_s, link, gcs(), &frame(m), &mut out);
        out.iter()
            .flat_map(|o| {
                let mut d = Vec::new();
                decode_datagram(&o.bytes, &mut d);
                d.into_iter().filter_map(move |x| match x {
                    Inbound::Message { message, .. } => Some((o.link, *message)),
                    Inbound::UnknownCommand { .. } => None,
                })
            })
            .collect()
    }

    fn acked(replies: &[(LinkKind, MavMessage)]) -> Option<MavResult> {
        replies.iter().find_map(|(_, m)| match m {
            MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_INJECT_FAILURE => Some(a.result),
            _ => None,
        })
    }

    #[test]
    fn an_injected_mavlink_signal_failure_darkens_the_offboard_link_until_cleared() {
        let mut n = node();
        let signal = FailureUnit::FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL as u32 as f32;
        let (off, ok) = (FailureType::FAILURE_TYPE_OFF as u32 as f32, FailureType::FAILURE_TYPE_OK as u32 as f32);
        let inject = MavCmd::MAV_CMD_INJECT_FAILURE;
        // Off by default, as PX4's SYS_FAILURE_EN.
        assert_eq!(
            acked(&on_link(&mut n, 0.0, LinkKind::Gcs, &command(inject, [signal, off, 0.0]))),
            Some(MavResult::MAV_RESULT_DENIED)
        );
        assert!(!n.offboard_dark());
        let enable = MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: 1.0,
            target_system: 1,
            target_component: 1,
            param_id: "SYS_FAILURE_EN".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_INT32,
        });
        on_link(&mut n, 0.1, LinkKind::Gcs, &enable);
        // Units and types it does not simulate are unsupported.
        for p in [
            [FailureUnit::FAILURE_UNIT_SENSOR_GPS as u32 as f32, off, 0.0],
            [signal, FailureType::FAILURE_TYPE_SLOW as u32 as f32, 0.0],
        ] {
            assert_eq!(
                acked(&on_link(&mut n, 0.2, LinkKind::Gcs, &command(inject, p))),
                Some(MavResult::MAV_RESULT_UNSUPPORTED)
            );
        }
        // MAVLink signal off, from the ground station: accepted, said on both links, then dark.
        let replies = on_link(&mut n, 1.0, LinkKind::Gcs, &command(inject, [signal, off, 0.0]));
        assert_eq!(acked(&replies), Some(MavResult::MAV_RESULT_ACCEPTED));
        assert!(n.offboard_dark());
        assert!(
            replies.iter().any(|(l, m)| *l == LinkKind::Gcs && matches!(m, MavMessage::STATUSTEXT(_))),
            "{replies:?}"
        );
        // Nothing goes out on the offboard link, nothing that arrives there is handled; the
        // ground-station link still streams and answers.
        let mut out = Vec::new();
        for k in 0..200 {
            n.telemetry(1.0 + f64::from(k) * 0.01, &mut out);
        }
        assert!(out.iter().all(|o| o.link == LinkKind::Gcs) && !out.is_empty(), "only the GCS link streams");
        let ping = ping(5, 5, 0, 0);
        assert!(on_link(&mut n, 3.0, LinkKind::Offboard, &ping).is_empty());
        assert_eq!(n.stats.dark_in, 1);
        assert!(!on_link(&mut n, 3.0, LinkKind::Gcs, &ping).is_empty());
        // Cleared: the offboard link answers and streams again.
        assert_eq!(
            acked(&on_link(&mut n, 4.0, LinkKind::Gcs, &command(inject, [signal, ok, 0.0]))),
            Some(MavResult::MAV_RESULT_ACCEPTED)
        );
        assert!(!n.offboard_dark());
        assert!(!on_link(&mut n, 4.1, LinkKind::Offboard, &ping).is_empty());
        out.clear();
        for k in 0..50 {
            n.telemetry(4.2 + f64::from(k) * 0.01, &mut out);
        }
        assert!(out.iter().any(|o| o.link == LinkKind::Offboard));
    }

    #[test]
    fn a_ping_request_is_answered_to_its_sender_with_its_time_and_seq() {
        let mut n = node();
        let mut out = Vec::new();
        n.on_datagram(3.0, LinkKind::Gcs, gcs(), &frame(&ping(123_456_789, 42, 0, 0)), &mut out);
        assert_eq!(out.len(), 1, "{out:?}");
        assert_eq!((out[0].link, out[0].to), (LinkKind::Gcs, Some(gcs())), "on the link it came in on, to the sender");
        let mut decoded = Vec::new();
        decode_datagram(&out[0].bytes, &mut decoded);
        match decoded.as_slice() {
            [Inbound::Message { header, message, .. }] => {
                assert_eq!((header.system_id, header.component_id), (1, COMPONENT));
                // frame() sends as system 255, component 190.
                assert_eq!(**message, ping(123_456_789, 42, 255, 190));
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(n.stats.not_for_us, 0);
    }

    #[test]
    fn ping_responses_and_pings_for_others_are_not_answered() {
        let mut n = node();
        // Not requests (a non-zero target): a response to us, to our system, to any system's 1.
        for (system, component) in [(1, 1), (1, 0), (0, 1)] {
            assert_eq!(answers(&mut n, &frame(&ping(7, 1, system, component))), [], "{system}/{component}");
        }
        // A request relayed to another system, or a response for one: ignored and counted.
        let mut n = node();
        for (system, component) in [(2, 0), (2, 1), (0, 190)] {
            assert_eq!(answers(&mut n, &frame(&ping(7, 1, system, component))), [], "{system}/{component}");
        }
        assert_eq!(n.stats.not_for_us, 3);
        // Vehicle 2 pings vehicle 1: vehicle 1's answer is addressed to 2/1, and vehicle 2 does
        // not answer it (no ping-pong between two simulated vehicles).
        let (mut one, mut two) = (node(), node_with_id(2));
        let mut request = Vec::new();
        encode(MavHeader { system_id: 2, component_id: COMPONENT, sequence: 0 }, &ping(9, 2, 0, 0), &mut request);
        let reply = answers(&mut one, &request);
        assert_eq!(reply, [ping(9, 2, 2, COMPONENT)]);
        let mut b = Vec::new();
        encode(MavHeader { system_id: 1, component_id: COMPONENT, sequence: 0 }, &reply[0], &mut b);
        assert_eq!(answers(&mut two, &b), []);
        assert_eq!(two.stats.not_for_us, 0, "it is for vehicle 2: a response, not answered");
    }

    fn stack_node(stack: FlightStack, at: Vector3<f64>) -> VehicleNode {
        let a = Airframe::paper();
        let p = Profile::realistic(&a, 2.5);
        let v = Vehicle::new(a, p, AttitudeGains::default(), RigidBodyState::at_rest(at), Some(Ground { z_m: 0.0 }));
        VehicleNode::new(3, v, Autopilot::for_stack(stack, &a, &p, AttitudeGains::default()), GeoPoint::default(), 0.0)
    }

    fn to_node(n: &mut VehicleNode, m: &MavMessage) -> Vec<MavMessage> {
        let mut out = Vec::new();
        let mut b = Vec::new();
        encode(MavHeader { system_id: 255, component_id: 190, sequence: 0 }, m, &mut b);
        n.on_datagram(0.5, LinkKind::Gcs, gcs(), &b, &mut out);
        let mut decoded = Vec::new();
        for o in &out {
            decode_datagram(&o.bytes, &mut decoded);
        }
        decoded
            .into_iter()
            .filter_map(|d| match d {
                Inbound::Message { message, .. } => Some(*message),
                Inbound::UnknownCommand { .. } => None,
            })
            .collect()
    }

    fn param_set(name: &str, value: f32, param_type: MavParamType) -> MavMessage {
        MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: value,
            target_system: 3,
            target_component: 1,
            param_id: name.into(),
            param_type,
        })
    }

    fn read(name: &str) -> MavMessage {
        MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: 3,
            target_component: 1,
            param_id: name.into(),
        })
    }

    fn values(replies: &[MavMessage]) -> Vec<(f32, MavParamType)> {
        replies
            .iter()
            .filter_map(|m| match m {
                MavMessage::PARAM_VALUE(p) => Some((p.param_value, p.param_type)),
                _ => None,
            })
            .collect()
    }

    fn texts(replies: &[MavMessage]) -> Vec<String> {
        replies
            .iter()
            .filter_map(|m| match m {
                MavMessage::STATUSTEXT(t) => t.text.to_str().ok().map(|s| s.trim_end_matches('\0').to_string()),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn px4_int32_params_travel_bytewise_both_ways() {
        let mut n = stack_node(FlightStack::Px4, Vector3::zeros());
        let int32 = MavParamType::MAV_PARAM_TYPE_INT32;
        // COM_OBL_RC_ACT 0 and SYS_FAILURE_EN 0 read back as the bits of 0; set 1 byte-wise.
        let bits_of = |i: i32| f32::from_bits(i as u32);
        let r = to_node(&mut n, &param_set("SYS_FAILURE_EN", bits_of(1), int32));
        assert!(values(&r).iter().all(|(v, t)| v.to_bits() == 1 && *t == int32), "{r:?}");
        assert!(n.autopilot.params().failure_injection);
        let r = to_node(&mut n, &param_set("COM_OBL_RC_ACT", bits_of(4), int32));
        assert_eq!(values(&r)[0].0.to_bits(), 4);
        // A C-cast 1.0 is 1065353216 byte-wise: refused, in a sentence, and the value answered.
        let r = to_node(&mut n, &param_set("SYS_FAILURE_EN", 0.0_f32 + 1.0, int32));
        assert_eq!(texts(&r), ["SYS_FAILURE_EN must be 0 to 1"]);
        assert_eq!(values(&r)[0].0.to_bits(), 1, "unchanged");
        // The wrong type is PX4's "param types mismatch".
        let r = to_node(&mut n, &param_set("SYS_FAILURE_EN", 0.0, MavParamType::MAV_PARAM_TYPE_REAL32));
        assert_eq!(texts(&r), ["[pm] param types mismatch param: SYS_FAILURE_EN"]);
        // Floats are floats.
        let r = to_node(&mut n, &param_set("MC_ROLL_P", 5.0, MavParamType::MAV_PARAM_TYPE_REAL32));
        assert_eq!(values(&r)[0], (5.0, MavParamType::MAV_PARAM_TYPE_REAL32));
        assert_eq!(n.autopilot.px4_gains().map(|g| g.mc_roll_p), Some(5.0));
        // AUTOPILOT_VERSION says so.
        let version = n.build(ids::AUTOPILOT_VERSION, 0.0);
        let Some(MavMessage::AUTOPILOT_VERSION(v)) = version else { panic!("{version:?}") };
        assert!(v.capabilities.contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE));
        assert!(!v.capabilities.contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST));
    }

    #[test]
    fn a_param_set_frame_retunes_the_vehicles_inner_loop_at_once() {
        let stack_vehicle_node = |stack: FlightStack| {
            let a = Airframe::paper();
            let p = Profile::realistic(&a, 2.5);
            let at = RigidBodyState::at_rest(Vector3::zeros());
            let v = Vehicle::new(a, p, AttitudeGains::default(), at, Some(Ground { z_m: 0.0 })).with_stack(stack);
            let ap = Autopilot::for_stack(stack, &a, &p, AttitudeGains::default());
            VehicleNode::new(3, v, ap, GeoPoint::default(), 0.0)
        };
        let real32 = MavParamType::MAV_PARAM_TYPE_REAL32;
        // PX4: MC_ROLL_P, a float.
        let mut n = stack_vehicle_node(FlightStack::Px4);
        n.step(0.0, 1e-3);
        let roll_p = |n: &VehicleNode| match &n.vehicle.inner {
            crate::stack::InnerLoop::Px4(l) => l.gains.mc_roll_p,
            _ => f64::NAN,
        };
        assert_eq!(roll_p(&n), 6.5);
        let r = to_node(&mut n, &param_set("MC_ROLL_P", 8.0, real32));
        assert!(!values(&r).is_empty() && values(&r).iter().all(|v| *v == (8.0, real32)), "{r:?}");
        n.step(0.5, 1e-3);
        assert_eq!(roll_p(&n), 8.0, "the loop flies the new gain");
        // A refused value never reaches it.
        let r = to_node(&mut n, &param_set("MC_ROLL_P", f32::INFINITY, real32));
        assert!(!values(&r).is_empty() && values(&r).iter().all(|v| *v == (8.0, real32)), "{r:?}");
        n.step(0.501, 1e-3);
        assert_eq!(roll_p(&n), 8.0);
        // ArduPilot: GUID_OPTIONS, an INT32 sent cast to float, as MAVProxy and the commander do.
        let mut n = stack_vehicle_node(FlightStack::ArduPilot);
        n.step(0.0, 1e-3);
        let thrust_is_thrust = |n: &VehicleNode| match &n.vehicle.inner {
            crate::stack::InnerLoop::ArduPilot(l) => Some(l.gains.thrust_is_thrust()),
            _ => None,
        };
        assert_eq!(thrust_is_thrust(&n), Some(false), "ArduCopter's default: a climb rate");
        let int32 = MavParamType::MAV_PARAM_TYPE_INT32;
        let r = to_node(&mut n, &param_set("GUID_OPTIONS", 8.0, int32));
        assert!(!values(&r).is_empty() && values(&r).iter().all(|v| *v == (8.0, int32)), "{r:?}");
        n.step(0.5, 1e-3);
        assert_eq!(thrust_is_thrust(&n), Some(true), "GUID_OPTIONS bit 3 reached the loop");
    }

    #[test]
    fn ardupilot_params_travel_as_cast_values_with_their_types() {
        let mut n = stack_node(FlightStack::ArduPilot, Vector3::zeros());
        let r = to_node(&mut n, &read("SYSID_THISMAV"));
        assert_eq!(values(&r), [(3.0, MavParamType::MAV_PARAM_TYPE_INT16)], "the node's system id");
        let r = to_node(&mut n, &param_set("FS_GCS_ENABLE", 1.0, MavParamType::MAV_PARAM_TYPE_INT8));
        assert_eq!(values(&r)[0], (1.0, MavParamType::MAV_PARAM_TYPE_INT8));
        let r = to_node(&mut n, &param_set("SYSID_THISMAV", 9.0, MavParamType::MAV_PARAM_TYPE_INT16));
        assert_eq!(texts(&r), ["Param write denied (SYSID_THISMAV)"]);
        let r = to_node(&mut n, &param_set("NO_SUCH", 1.0, MavParamType::MAV_PARAM_TYPE_REAL32));
        assert_eq!(texts(&r), ["Unknown parameter NO_SUCH"]);
    }

    #[test]
    fn the_quadform_stack_still_casts_and_now_refuses_in_words() {
        let mut n = node();
        let r = answers(
            &mut n,
            &frame(&MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: 7.0,
                target_system: 1,
                target_component: 1,
                param_id: "COM_OBL_ACT".into(),
                param_type: MavParamType::MAV_PARAM_TYPE_INT32,
            })),
        );
        assert_eq!(texts(&r), ["COM_OBL_ACT must be 0 or 1"]);
        assert_eq!(values(&r), [(1.0, MavParamType::MAV_PARAM_TYPE_INT32)]);
    }

    #[test]
    fn heartbeats_name_their_autopilot() {
        for (stack, autopilot, custom_mode, base_mode) in [
            (FlightStack::Quadform, MavAutopilot::MAV_AUTOPILOT_PX4, 0x0003_0000, 0x59),
            (FlightStack::Px4, MavAutopilot::MAV_AUTOPILOT_PX4, 0x0003_0000, 0x59),
            (FlightStack::ArduPilot, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0x51),
        ] {
            let n = stack_node(stack, Vector3::zeros());
            let Some(MavMessage::HEARTBEAT(h)) = n.build(ids::HEARTBEAT, 0.0) else { panic!() };
            assert_eq!(
                (h.autopilot, h.mavtype, h.custom_mode, h.base_mode.bits()),
                (autopilot, MavType::MAV_TYPE_QUADROTOR, custom_mode, base_mode),
                "{stack}"
            );
        }
    }

    #[test]
    #[allow(deprecated)]
    fn ardupilot_takes_set_mode_and_do_set_mode_then_arms_and_takes_off() {
        let mut n = stack_node(FlightStack::ArduPilot, Vector3::zeros());
        // MAVProxy's `mode guided`: SET_MODE, acked as command 11.
        let mut out = Vec::new();
        let set_mode = MavMessage::SET_MODE(SET_MODE_DATA {
            custom_mode: 4,
            target_system: 3,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        });
        n.on_datagram(0.1, LinkKind::Gcs, gcs(), &frame(&set_mode), &mut out);
        assert_eq!(out.len(), 1);
        let b = &out[0].bytes;
        assert_eq!((b[7], b[8], b[9]), (77, 0, 0), "COMMAND_ACK");
        assert_eq!((b[10], b[11], b[12]), (11, 0, 0), "for SET_MODE (11), ACCEPTED");
        assert_eq!(n.autopilot.mode(), crate::autopilot::FlightMode::Guided);
        let ack = |r: &[MavMessage], c: MavCmd| {
            r.iter().find_map(|m| match m {
                MavMessage::COMMAND_ACK(a) if a.command == c => Some(a.result),
                _ => None,
            })
        };
        let cmd = |command: MavCmd, p1: f32, p2: f32, p7: f32| {
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                target_system: 3,
                target_component: 1,
                command,
                param1: p1,
                param2: p2,
                param7: p7,
                ..COMMAND_LONG_DATA::default()
            })
        };
        let r = to_node(&mut n, &cmd(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 5.0, 0.0));
        assert_eq!(ack(&r, MavCmd::MAV_CMD_DO_SET_MODE), Some(MavResult::MAV_RESULT_ACCEPTED));
        assert_eq!(n.autopilot.heartbeat().custom_mode, 5, "LOITER");
        let r = to_node(&mut n, &cmd(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 4.0, 0.0));
        assert_eq!(ack(&r, MavCmd::MAV_CMD_DO_SET_MODE), Some(MavResult::MAV_RESULT_ACCEPTED));
        let r = to_node(&mut n, &cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 4.0));
        assert_eq!(ack(&r, MavCmd::MAV_CMD_NAV_TAKEOFF), Some(MavResult::MAV_RESULT_FAILED), "disarmed");
        let r = to_node(&mut n, &cmd(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 0.0));
        assert_eq!(ack(&r, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM), Some(MavResult::MAV_RESULT_ACCEPTED));
        let r = to_node(&mut n, &cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 4.0));
        assert_eq!(ack(&r, MavCmd::MAV_CMD_NAV_TAKEOFF), Some(MavResult::MAV_RESULT_ACCEPTED));
        for k in 0..8000 {
            n.step(0.5 + f64::from(k) * 1e-3, 1e-3);
        }
        assert!((n.vehicle.state.position_m.z + 4.0).abs() < 0.1, "4 m above home: {:?}", n.vehicle.state.position_m);
        // The ground station's heartbeat is heard (FS_GCS).
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        assert!(to_node(&mut n, &hb).is_empty());
    }

    #[test]
    fn ftp_requests_are_nakked_at_once() {
        for stack in FlightStack::ALL {
            let mut n = stack_node(stack, Vector3::zeros());
            let mut payload = [0u8; 251];
            payload[0] = 41;
            payload[3] = ftp::op::OPEN_FILE_RO;
            let path = b"@PARAM/param.pck";
            payload[4] = path.len() as u8;
            payload[12..12 + path.len()].copy_from_slice(path);
            let req = MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
                target_network: 0,
                target_system: 3,
                target_component: 1,
                payload,
            });
            let r = to_node(&mut n, &req);
            let [MavMessage::FILE_TRANSFER_PROTOCOL(f)] = r.as_slice() else { panic!("{stack}: {r:?}") };
            assert_eq!((f.target_system, f.target_component), (255, 190));
            assert_eq!((f.payload[0], f.payload[3], f.payload[5], f.payload[12]), (42, 129, 4, 10), "{stack}");
        }
    }

    #[test]
    fn own_origin_is_where_the_vehicle_booted() {
        let at = Vector3::new(10.0, -4.0, 0.0);
        for (stack, own) in [(FlightStack::Quadform, false), (FlightStack::Px4, true), (FlightStack::ArduPilot, true)] {
            let n = stack_node(stack, at);
            assert_eq!(stack_node(FlightStack::Quadform, at).with_stack(stack).own_origin(), own);
            assert_eq!(n.own_origin(), own, "{stack}");
            let Some(MavMessage::LOCAL_POSITION_NED(l)) = n.build(ids::LOCAL_POSITION_NED, 0.0) else { panic!() };
            let Some(MavMessage::GPS_GLOBAL_ORIGIN(o)) = n.build(ids::GPS_GLOBAL_ORIGIN, 0.0) else { panic!() };
            let Some(MavMessage::GLOBAL_POSITION_INT(g)) = n.build(ids::GLOBAL_POSITION_INT, 0.0) else { panic!() };
            let home = GeoPoint::default();
            if own {
                assert_eq!((l.x, l.y, l.z), (0.0, 0.0, 0.0), "{stack}");
                // The origin is where it stands: the same place GLOBAL_POSITION_INT reports.
                assert_eq!((o.latitude, o.longitude), (g.lat, g.lon), "{stack}");
                assert!(o.latitude > (home.lat_deg * 1e7) as i32, "10 m north of the fleet's home");
            } else {
                assert_eq!((l.x, l.y), (10.0, -4.0));
                assert_eq!(o.latitude, (home.lat_deg * 1e7) as i32);
            }
            assert_eq!(g.relative_alt, 0);
            // Off, the shared frame comes back.
            let shared = stack_node(stack, at).with_own_origin(false);
            let Some(MavMessage::LOCAL_POSITION_NED(l)) = shared.build(ids::LOCAL_POSITION_NED, 0.0) else { panic!() };
            assert_eq!((l.x, l.y), (10.0, -4.0));
        }
    }

    #[test]
    fn a_signing_vehicle_refuses_unsigned_frames_without_making_their_sender_a_peer() {
        let key = SecretKey::new([3; 32]);
        let mut n = node().with_signing(key.clone(), 1_000_000);
        let request = frame(&targeted(1, 1)[0]);
        assert_eq!(answers(&mut n, &request), []);
        assert_eq!(n.stats.refused.unsigned, 1);
        assert_eq!(n.peer(LinkKind::Offboard), None, "an unsigned sender does not get the telemetry");
        // Signed: answered, and every answer signed with link id 0 (offboard).
        let mut signer = Signing::new(key.clone(), 0);
        let mut signed = request.clone();
        assert!(signer.sign(1_000_000, &mut signed, 0));
        let mut out = Vec::new();
        n.on_datagram(0.5, LinkKind::Offboard, gcs(), &signed, &mut out);
        assert_eq!(n.peer(LinkKind::Offboard), Some(gcs()));
        assert_eq!(out.len(), 2, "ACK and AUTOPILOT_VERSION");
        let mut verifier = Signing::new(key, 9);
        for o in &out {
            assert_eq!(o.bytes[o.bytes.len() - 13], 0, "link id of the offboard link");
            assert_eq!(verifier.verify(1_050_000, &o.bytes), crate::link::signing::Verdict::Accepted);
        }
        // Without a key, frames go out unsigned, exactly as encoded.
        let mut plain = node();
        let mut out = Vec::new();
        plain.telemetry(1.0, &mut out);
        assert!(!out.is_empty() && out.iter().all(|o| o.bytes[2] == 0));
    }

    /// `m`'s frame from `from` (system, component), its payload whole and byte `at` set to
    /// `value`, the CRC made good: what a newer ground station or autopilot sends.
    fn patched(m: &MavMessage, from: (u32, u8), at: usize, value: &[u8]) -> Vec<u8> {
        let mut p = [0u8; 255];
        let n = m.ser(mavlink::MavlinkVersion::V1, &mut p);
        p[at..at + value.len()].copy_from_slice(value);
        let mut b = Vec::new();
        let h = MavHeader { system_id: from.0, component_id: from.1, sequence: 0 };
        crate::link::codec::encode_raw(mavlink::MavlinkVersion::V2, h, m.message_id(), &p[..n], 0, &mut b);
        b
    }

    fn gcs_heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    #[test]
    fn five_hundred_heartbeats_with_mav_type_250_all_reach_the_vehicle() {
        // MAV_TYPE 250: not in this dialect (HEARTBEAT byte 4). The crate alone drops it.
        let frame = patched(&gcs_heartbeat(), (255, 190), 4, &[250]);
        let mut reader = mavlink::MavlinkReader::new(&frame[..]);
        let raw = reader.read_any_raw_message::<MavMessage>().unwrap_or_else(|e| panic!("{e:?}"));
        assert!(MavMessage::parse(raw.version(), raw.message_id(), raw.payload()).is_err());
        let mut n = node();
        let mut out = Vec::new();
        for k in 0..500 {
            n.on_datagram(f64::from(k) * 0.01, LinkKind::Gcs, gcs(), &frame, &mut out);
            let heard = n.heard_heartbeat().unwrap_or_else(|| panic!("heartbeat {k} not heard"));
            assert_eq!((heard.at_s, heard.heartbeat.mavtype), (f64::from(k) * 0.01, 250));
        }
        assert_eq!(
            (n.stats.frames_in, n.stats.heartbeats_in, n.stats.lenient_in, n.stats.dropped_in),
            (500, 500, 500, 0)
        );
        let heard = n.heard_heartbeat().unwrap_or_else(|| panic!("none"));
        assert_eq!((heard.link, heard.system_id, heard.component_id), (LinkKind::Gcs, 255, 190));
        assert_eq!(heard.heartbeat.autopilot, MavAutopilot::MAV_AUTOPILOT_INVALID as u8);
        assert_eq!(n.peer(LinkKind::Gcs), Some(gcs()), "its sender is a peer of the link: it gets the telemetry");
    }

    #[test]
    fn a_command_with_an_unknown_number_is_answered_unsupported_with_that_number() {
        for (int, id) in [(false, 76u32), (true, 75)] {
            let command = if int {
                MavMessage::COMMAND_INT(COMMAND_INT_DATA {
                    command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    param1: 1.0,
                    target_system: 1,
                    target_component: 1,
                    ..COMMAND_INT_DATA::default()
                })
            } else {
                command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 21196.0, 0.0])
            };
            assert_eq!(command.message_id(), id);
            // The command number (u16 at 28 in both) set to 31999, which the dialect lacks.
            let frame = patched(&command, (255, 190), 28, &31999u16.to_le_bytes());
            let mut n = node();
            let mut out = Vec::new();
            n.on_datagram(0.0, LinkKind::Offboard, gcs(), &frame, &mut out);
            assert!(!n.autopilot.armed(), "not taken for the command it stands in for");
            let mut back = Vec::new();
            for o in &out {
                decode_datagram(&o.bytes, &mut back);
            }
            match back.as_slice() {
                [Inbound::Message { message, unknown, .. }] => {
                    assert!(
                        matches!(**message, MavMessage::COMMAND_ACK(ref a) if a.result == MavResult::MAV_RESULT_UNSUPPORTED),
                        "{message:?}"
                    );
                    assert_eq!(crate::link::lenient::raw_of(unknown, "MavCmd"), Some(31999), "the number it came with");
                }
                other => panic!("{other:?}"),
            }
            assert_eq!((n.stats.frames_in, n.stats.lenient_in), (1, 1));
        }
    }

    #[test]
    fn a_frame_with_an_unknown_value_is_still_refused_unsigned_by_a_signing_vehicle() {
        let key = SecretKey::new([5; 32]);
        let mut n = node().with_signing(key.clone(), 1_000_000);
        let frame = patched(&gcs_heartbeat(), (255, 190), 4, &[250]);
        let mut out = Vec::new();
        n.on_datagram(0.0, LinkKind::Gcs, gcs(), &frame, &mut out);
        assert_eq!((n.stats.refused.unsigned, n.stats.frames_in), (1, 0));
        assert_eq!(n.heard_heartbeat(), None);
        // Signed with the key: checked on its raw bytes, then heard leniently.
        let mut signed = frame.clone();
        assert!(Signing::new(key, 0).sign(1_000_000, &mut signed, 0));
        n.on_datagram(0.5, LinkKind::Gcs, gcs(), &signed, &mut out);
        assert_eq!(n.heard_heartbeat().map(|h| h.heartbeat.mavtype), Some(250));
    }
}
