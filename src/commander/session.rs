//! One vehicle as the commander sees it over MAVLink: what it last said, and the command in
//! flight — without a socket or a clock.
//!
//! A [`VehicleSession`] takes every message from its system id ([`VehicleSession::on_message`])
//! and keeps the heartbeat (mode, arming, status), the landed state, the parameters and the
//! telemetry [`VehicleTrack`]. Commands go out one at a time with MAVSDK's discipline: wait
//! 0.5 s for the COMMAND_ACK, resend with `confirmation` counting up, give up after four tries
//! ([`VehicleSession::poll`] does the timing from the `now_s` it is given). The async shell
//! of `quadform fly` will own the sockets and call these; the tests drive a simulated vehicle
//! through it in-process.
//!
//! The session also recognises the vehicle's autopilot from its heartbeat (the `autopilot`
//! field, [`Dialect::recognise`]) and reads and writes parameters in that autopilot's encoding
//! ([`ParamEncoding`]: PX4's byte-wise integers, ArduPilot's cast ones), so that everything above
//! it deals in values, never in how they travel. It keeps the vehicle's hover throttle and where
//! it came from ([`HoverThrottle`]) for the thrust scale: the hook where the control side puts a
//! hover throttle measured in flight.

use std::collections::BTreeMap;

use mavlink::dialects::common::*;
use mavlink::MavHeader;

use super::dialect::{Dialect, Mode, ParamEncoding};
use super::track::VehicleTrack;

/// How long to wait for a COMMAND_ACK before resending, s (MAVSDK's default).
pub const COMMAND_TIMEOUT_S: f64 = 0.5;
/// How many times a command is sent before it counts as lost. MAVSDK sends four; over a link
/// that loses 20 % each way an attempt and its answer get through 64 % of the time, so four
/// would lose 1.7 % of commands (a flight of five vehicles fails one in six), eight 0.03 %.
pub const COMMAND_ATTEMPTS: u8 = 8;

/// What became of a command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CommandResult {
    /// MAV_RESULT_ACCEPTED.
    Accepted,
    /// Any other MAV_RESULT: the vehicle refused, and said how.
    Refused(MavResult),
    /// No COMMAND_ACK after every attempt.
    TimedOut,
}

impl CommandResult {
    /// How a command that was not accepted went, for an error or an event:
    /// `MAV_RESULT_DENIED`, or "no COMMAND_ACK after 8 attempts".
    pub fn describe(&self) -> String {
        match self {
            CommandResult::Accepted => "accepted".to_string(),
            CommandResult::Refused(res) => format!("{res:?}"),
            CommandResult::TimedOut => format!("no COMMAND_ACK after {COMMAND_ATTEMPTS} attempts"),
        }
    }
}

/// The vehicle's last heartbeat.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeartbeatInfo {
    /// Custom mode, in its autopilot's numbering (PX4: `main << 16 | sub << 24`; ArduCopter: the
    /// mode number).
    pub custom_mode: u32,
    /// MAV_MODE_FLAG bits.
    pub base_mode: MavModeFlag,
    /// MAV_STATE.
    pub system_status: MavState,
    /// MAV_AUTOPILOT: which autopilot says so.
    pub autopilot: MavAutopilot,
    /// Commander time it arrived, s.
    pub received_s: f64,
}

#[derive(Clone, Copy, Debug)]
struct Pending {
    command: MavCmd,
    params: [f32; 7],
    sent_s: f64,
    attempts: u8,
}

/// What became of a parameter write.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ParamWriteResult {
    /// The vehicle echoed the value written.
    Applied,
    /// The vehicle answered, but kept this value (PX4 echoes the old value on a refusal).
    Refused {
        /// The value it kept.
        value: f32,
    },
    /// No PARAM_VALUE for it after every attempt.
    TimedOut,
}

#[derive(Clone, Debug)]
struct ParamWrite {
    name: String,
    value: f32,
    sent_s: f64,
    attempts: u8,
    seen: Option<f32>,
    result: Option<ParamWriteResult>,
}

/// Equal as a parameter: the value went through a float32 on the wire and the vehicle may
/// store it rounded.
fn same_value(a: f32, b: f32) -> bool {
    (a - b).abs() <= 1e-5 * a.abs().max(b.abs()).max(1.0)
}

/// Where a vehicle's hover throttle came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HoverSource {
    /// A tuning value the vehicle reports (PX4's MPC_THR_HOVER): what its own position
    /// controller assumes, not a measurement; worth measuring in flight.
    Tuning,
    /// The vehicle's own measurement (ArduCopter learns MOT_THST_HOVER in flight).
    Measured,
    /// Measured by the commander in flight (the control side sets it).
    InFlight,
}

/// A vehicle's hover throttle (the normalised thrust that holds it in a hover) and where it
/// came from: what the thrust scale of its setpoints rests on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HoverThrottle {
    /// Normalised thrust, (0, 1].
    pub value: f64,
    /// Where it came from.
    pub source: HoverSource,
}

impl HoverThrottle {
    /// A measurement (the vehicle's or the commander's), not a tuning value.
    pub fn trusted(&self) -> bool {
        self.source != HoverSource::Tuning
    }
}

/// A parameter as it last arrived: the value on the wire, its type, and when, s.
#[derive(Clone, Copy, Debug)]
struct Param {
    raw: f32,
    param_type: MavParamType,
    received_s: f64,
}

/// How many STATUSTEXTs a session keeps (the newest).
pub const MAX_STATUS_TEXTS: usize = 32;

/// A telemetry stamp this far (ms) behind the newest means the vehicle rebooted.
const REBOOT_GAP_MS: u32 = 10_000;

/// A command is already waiting for its ACK.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Busy;

/// One vehicle's session.
#[derive(Clone, Debug)]
pub struct VehicleSession {
    /// The vehicle's MAVLink system id.
    pub system_id: u8,
    /// Its telemetry.
    pub track: VehicleTrack,
    /// Its last heartbeat.
    pub heartbeat: Option<HeartbeatInfo>,
    /// Its last landed state.
    pub landed_state: Option<MavLandedState>,
    /// Status texts it sent, oldest first (the newest [`MAX_STATUS_TEXTS`]).
    pub status_texts: Vec<(MavSeverity, String)>,
    /// The newest `time_boot_ms` it has reported (its clock).
    pub vehicle_time_ms: u32,
    /// Where its frames come from (filled in by the shell).
    pub address: Option<std::net::SocketAddr>,
    /// Commander time of the last message from it, s.
    pub last_message_s: Option<f64>,
    /// Its local frame's origin (GPS_GLOBAL_ORIGIN): latitude and longitude, degrees, altitude
    /// above mean sea level, m.
    pub origin: Option<[f64; 3]>,
    /// Its newest telemetry `time_boot_ms` and the commander time it arrived, s: the vehicle's
    /// clock as far as the commander can read it (see [`vehicle_now_ms`](Self::vehicle_now_ms)).
    clock: Option<(u32, f64)>,
    /// Its hover throttle, once known, and where it came from: [`HoverSource::Tuning`] from
    /// PX4's MPC_THR_HOVER ([`Dialect::hover_throttle_is_measured`] false), which the control
    /// side may replace with a value measured in flight ([`HoverSource::InFlight`]).
    pub hover: Option<HoverThrottle>,
    /// The autopilot its heartbeat names, once one did ([`Dialect::recognise`]).
    recognised: Option<Dialect>,
    params: BTreeMap<String, Param>,
    writes: Vec<ParamWrite>,
    param_count: Option<u16>,
    /// A PARAM_REQUEST_LIST is due at the next poll.
    list_due: bool,
    reads: Vec<String>,
    pending: Option<Pending>,
    queue: std::collections::VecDeque<(MavCmd, [f32; 7])>,
    /// No queued command starts before this time, s ([`VehicleSession::hold_commands_until`]).
    hold_until_s: f64,
    housekeeping: bool,
    result: Option<(MavCmd, CommandResult)>,
}

impl VehicleSession {
    /// A session with the vehicle `system_id`.
    pub fn new(system_id: u8) -> Self {
        Self {
            system_id,
            track: VehicleTrack::new(),
            heartbeat: None,
            landed_state: None,
            status_texts: Vec::new(),
            vehicle_time_ms: 0,
            address: None,
            last_message_s: None,
            origin: None,
            clock: None,
            hover: None,
            recognised: None,
            params: BTreeMap::new(),
            writes: Vec::new(),
            reads: Vec::new(),
            param_count: None,
            list_due: false,
            pending: None,
            queue: std::collections::VecDeque::new(),
            hold_until_s: f64::NEG_INFINITY,
            housekeeping: false,
            result: None,
        }
    }

    /// Take a message that arrived at `now_s`. Messages from other systems or components are
    /// ignored (the shell routes by system id; this is the second check).
    pub fn on_message(&mut self, now_s: f64, header: &MavHeader, message: &MavMessage) {
        if header.system_id != u32::from(self.system_id) || header.component_id != 1 {
            return;
        }
        self.last_message_s = Some(now_s);
        let stamp = match message {
            MavMessage::LOCAL_POSITION_NED(l) => Some(l.time_boot_ms),
            MavMessage::ATTITUDE_QUATERNION(a) => Some(a.time_boot_ms),
            _ => None,
        };
        if let Some(t) = stamp {
            // A clock far behind the newest is a reboot: start again from it.
            let newer = self.clock.is_none_or(|(newest, _)| t >= newest || newest - t > REBOOT_GAP_MS);
            if newer {
                if self.clock.is_some_and(|(newest, _)| t < newest) {
                    self.track = VehicleTrack::new();
                }
                self.clock = Some((t, now_s));
                self.vehicle_time_ms = t;
            }
        }
        match message {
            MavMessage::HEARTBEAT(h) => {
                self.heartbeat = Some(HeartbeatInfo {
                    custom_mode: h.custom_mode,
                    base_mode: h.base_mode,
                    system_status: h.system_status,
                    autopilot: h.autopilot,
                    received_s: now_s,
                });
                if let Some(d) = Dialect::recognise(h.autopilot) {
                    self.recognised = Some(d);
                }
                // An arming (or disarming) whose every ACK was lost, but which the vehicle's
                // heartbeat shows done, is done: over a lossy link the command can arrive and
                // its answers not (a 20 %-lossy flight gave up on an armed vehicle after 8).
                if let Some(p) = self.pending.filter(|p| p.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM) {
                    let armed = h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                    if p.attempts > 0 && armed == (p.params[0] > 0.5) {
                        self.finish(p.command, CommandResult::Accepted);
                    }
                }
            }
            MavMessage::EXTENDED_SYS_STATE(e) => self.landed_state = Some(e.landed_state),
            MavMessage::GPS_GLOBAL_ORIGIN(o) => {
                let origin =
                    [f64::from(o.latitude) * 1e-7, f64::from(o.longitude) * 1e-7, f64::from(o.altitude) * 1e-3];
                if origin[0].abs() <= 90.0 && origin[1].abs() <= 180.0 {
                    self.origin = Some(origin);
                }
            }
            MavMessage::LOCAL_POSITION_NED(l) => {
                self.track.on_local_position(l.time_boot_ms, [l.x, l.y, l.z], [l.vx, l.vy, l.vz])
            }
            MavMessage::ATTITUDE_QUATERNION(a) => self.track.on_attitude(
                a.time_boot_ms,
                [a.q1, a.q2, a.q3, a.q4],
                [a.rollspeed, a.pitchspeed, a.yawspeed],
            ),
            MavMessage::PARAM_VALUE(p) => {
                let encoding = self.encoding();
                if let Ok(name) = p.param_id.to_str() {
                    let name = name.trim_end_matches('\0');
                    // A NaN float may be a byte-wise integer (PX4's −1): decoded before judged.
                    let value =
                        encoding.decode(p.param_value, p.param_type).map(|v| v as f32).filter(|v| v.is_finite());
                    if let (false, Some(value)) = (name.is_empty(), value) {
                        let param = Param { raw: p.param_value, param_type: p.param_type, received_s: now_s };
                        self.params.insert(name.to_string(), param);
                        if let Some(w) = self.writes.iter_mut().find(|w| w.name == name && w.result.is_none()) {
                            if w.attempts > 0 {
                                w.seen = Some(value);
                                if same_value(value, w.value) {
                                    w.result = Some(ParamWriteResult::Applied);
                                }
                            }
                        }
                    }
                }
                self.param_count = Some(p.param_count);
            }
            MavMessage::COMMAND_ACK(a) => {
                if let Some(p) = self.pending.filter(|p| p.command == a.command) {
                    match a.result {
                        MavResult::MAV_RESULT_IN_PROGRESS => {}
                        MavResult::MAV_RESULT_ACCEPTED => self.finish(p.command, CommandResult::Accepted),
                        other => self.finish(p.command, CommandResult::Refused(other)),
                    }
                }
            }
            MavMessage::STATUSTEXT(s) => {
                let text = s.text.to_str().unwrap_or("").trim_end_matches('\0').to_string();
                // The newest few only: a chatty (or hostile) vehicle must not grow the commander.
                if self.status_texts.len() >= MAX_STATUS_TEXTS {
                    self.status_texts.remove(0);
                }
                self.status_texts.push((s.severity, text));
            }
            _ => {}
        }
    }

    fn finish(&mut self, command: MavCmd, result: CommandResult) {
        self.pending = None;
        if std::mem::take(&mut self.housekeeping) {
            tracing::debug!(system = self.system_id, ?command, ?result, "housekeeping command");
        } else {
            self.result = Some((command, result));
        }
    }

    /// Send `command` with `params` (the first attempt goes out at the next [`poll`](Self::poll)).
    pub fn send_command(&mut self, now_s: f64, command: MavCmd, params: [f32; 7]) -> Result<(), Busy> {
        if self.pending.is_some() {
            return Err(Busy);
        }
        self.result = None;
        self.pending = Some(Pending { command, params, sent_s: now_s - COMMAND_TIMEOUT_S, attempts: 0 });
        Ok(())
    }

    /// Queue `command` to be sent once the one in flight (if any) has its result. Queued
    /// commands are for housekeeping (message intervals): their results are not kept.
    pub fn queue_command(&mut self, command: MavCmd, params: [f32; 7]) {
        self.queue.push_back((command, params));
    }

    /// Start no queued command before `t_s` (one in flight goes on). The commander delays
    /// half of a large swarm's stream requests by a tick, so that their streams come in on
    /// alternate ticks (stages/parameters.rs).
    pub fn hold_commands_until(&mut self, t_s: f64) {
        self.hold_until_s = t_s;
    }

    /// Write parameter `name` (which the vehicle must have announced) = `value`: PARAM_SET at
    /// the next [`poll`](Self::poll), resent every [`COMMAND_TIMEOUT_S`] until the vehicle echoes
    /// the value in a PARAM_VALUE, at most [`COMMAND_ATTEMPTS`] times. The outcome is in
    /// [`parameter_write`](Self::parameter_write).
    pub fn write_parameter(&mut self, now_s: f64, name: &str, value: f32) {
        self.writes.retain(|w| w.name != name);
        self.writes.push(ParamWrite {
            name: name.to_string(),
            value,
            sent_s: now_s - COMMAND_TIMEOUT_S,
            attempts: 0,
            seen: None,
            result: None,
        });
    }

    /// What became of the write of `name`: None while it is in flight (or was never asked for).
    pub fn parameter_write(&self, name: &str) -> Option<ParamWriteResult> {
        self.writes.iter().find(|w| w.name == name).and_then(|w| w.result)
    }

    /// Ask for parameter `name` by name (PARAM_REQUEST_READ) at the next [`poll`](Self::poll).
    pub fn queue_read(&mut self, name: &str) {
        self.reads.push(name.to_string());
    }

    /// True while a parameter write waits for its echo.
    pub fn writing_parameters(&self) -> bool {
        self.writes.iter().any(|w| w.result.is_none())
    }

    /// The vehicle's clock now, ms: its newest telemetry stamp, advanced by the commander time
    /// since it arrived and by `one_way_s`, the link's delay (the stamp was that old when it
    /// arrived). None before any telemetry.
    pub fn vehicle_now_ms(&self, now_s: f64, one_way_s: f64) -> Option<u32> {
        let (t_ms, at_s) = self.clock?;
        let ahead_s = (now_s - at_s + one_way_s).clamp(0.0, 3600.0);
        Some(t_ms.saturating_add((ahead_s * 1e3).round() as u32))
    }

    /// The vehicle's clock now, ms, from the TIMESYNC clock offset (`vehicle − commander`, s)
    /// rather than from the newest stamp's arrival: over a jittery link that arrival carries
    /// its own delay's jitter, the offset (from the window's fastest exchange) does not.
    /// Advanced by `ahead_s`; never before the newest stamp. None before any telemetry.
    pub fn vehicle_now_ms_by_offset(&self, now_s: f64, offset_s: f64, ahead_s: f64) -> Option<u32> {
        let (newest_ms, _) = self.clock?;
        let t_ms = ((now_s + offset_s + ahead_s) * 1e3).round();
        let t_ms = if t_ms.is_finite() { t_ms.clamp(0.0, f64::from(u32::MAX)) as u32 } else { newest_ms };
        Some(t_ms.max(newest_ms))
    }

    /// Push what is due at `now_s` (a command's first send or a resend, a parameter write) into `out`.
    pub fn poll(&mut self, now_s: f64, out: &mut Vec<MavMessage>) {
        let encoding = self.encoding();
        if std::mem::take(&mut self.list_due) {
            out.push(self.request_parameters());
        }
        for name in self.reads.drain(..) {
            out.push(MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: self.system_id,
                target_component: 1,
                param_id: name.as_str().into(),
            }));
        }
        for w in self.writes.iter_mut().filter(|w| w.result.is_none()) {
            if now_s - w.sent_s < COMMAND_TIMEOUT_S {
                continue;
            }
            if w.attempts >= COMMAND_ATTEMPTS {
                w.result = Some(match w.seen {
                    Some(value) => ParamWriteResult::Refused { value },
                    None => ParamWriteResult::TimedOut,
                });
                continue;
            }
            let param_type = self.params.get(&w.name).map_or(MavParamType::MAV_PARAM_TYPE_REAL32, |p| p.param_type);
            out.push(MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: encoding.encode(f64::from(w.value), param_type),
                target_system: self.system_id,
                target_component: 1,
                param_id: w.name.as_str().into(),
                param_type,
            }));
            w.attempts += 1;
            w.sent_s = now_s;
        }
        if self.pending.is_none() && self.result.is_none() && now_s >= self.hold_until_s {
            if let Some((command, params)) = self.queue.pop_front() {
                self.pending = Some(Pending { command, params, sent_s: now_s - COMMAND_TIMEOUT_S, attempts: 0 });
                self.housekeeping = true;
            }
        }
        let Some(mut p) = self.pending else { return };
        if now_s - p.sent_s < COMMAND_TIMEOUT_S {
            return;
        }
        if p.attempts >= COMMAND_ATTEMPTS {
            self.finish(p.command, CommandResult::TimedOut);
            return;
        }
        out.push(MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p.params[0],
            param2: p.params[1],
            param3: p.params[2],
            param4: p.params[3],
            param5: p.params[4],
            param6: p.params[5],
            param7: p.params[6],
            command: p.command,
            target_system: self.system_id,
            target_component: 1,
            confirmation: p.attempts,
        }));
        p.attempts += 1;
        p.sent_s = now_s;
        self.pending = Some(p);
    }

    /// The result of the last command, once it has one (taking it clears it).
    pub fn take_result(&mut self) -> Option<(MavCmd, CommandResult)> {
        self.result.take()
    }

    /// True while a command waits for its ACK or is queued.
    pub fn busy(&self) -> bool {
        self.pending.is_some() || !self.queue.is_empty()
    }

    /// What the session waits for, in words, for a timeout's message: the command in flight
    /// (with its attempts and what is queued behind it) and the parameter writes not echoed.
    pub fn waiting_for(&self) -> Option<String> {
        let mut parts = Vec::new();
        if let Some(p) = &self.pending {
            parts.push(format!("the result of {:?} (sent {} times)", p.command, p.attempts));
        }
        if !self.queue.is_empty() {
            parts.push(format!("{} queued command(s)", self.queue.len()));
        }
        let writes: Vec<&str> = self.writes.iter().filter(|w| w.result.is_none()).map(|w| w.name.as_str()).collect();
        if !writes.is_empty() {
            parts.push(format!("the echo of {}", writes.join(", ")));
        }
        (!parts.is_empty()).then(|| parts.join(", "))
    }

    /// `PARAM_REQUEST_LIST` for this vehicle.
    pub fn request_parameters(&self) -> MavMessage {
        MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA { target_system: self.system_id, target_component: 1 })
    }

    /// Ask for every parameter (PARAM_REQUEST_LIST) at the next [`poll`](Self::poll): for a
    /// vehicle with a small table, the one way to know a parameter is absent.
    pub fn queue_list(&mut self) {
        self.list_due = true;
    }

    /// How many parameters the vehicle says it has (any PARAM_VALUE's `param_count`).
    pub fn parameter_count(&self) -> Option<u16> {
        self.param_count
    }

    /// A parameter's value, once it has arrived (decoded: [`ParamEncoding`]).
    pub fn parameter(&self, name: &str) -> Option<f32> {
        let p = self.params.get(name)?;
        self.encoding().decode(p.raw, p.param_type).map(|v| v as f32)
    }

    /// When parameter `name` last arrived (commander time, s).
    pub fn parameter_received_s(&self, name: &str) -> Option<f64> {
        self.params.get(name).map(|p| p.received_s)
    }

    /// The autopilot its heartbeat named, once one did.
    pub fn recognised(&self) -> Option<Dialect> {
        self.recognised
    }

    /// The dialect to speak to it: the one its heartbeat named, PX4 until then (and for an
    /// autopilot the commander has no dialect for).
    pub fn dialect(&self) -> Dialect {
        self.recognised.unwrap_or_default()
    }

    /// How its parameter values travel.
    pub fn encoding(&self) -> ParamEncoding {
        self.dialect().encoding()
    }

    /// Its mode by the last heartbeat, named and classified by its dialect.
    pub fn mode(&self) -> Option<Mode> {
        self.heartbeat.map(|h| self.dialect().mode(h.base_mode, h.custom_mode))
    }

    /// Its mode's name by the last heartbeat, for the status ("-" before one).
    pub fn mode_name(&self) -> String {
        self.heartbeat.map_or("-".to_string(), |h| self.dialect().mode_name(h.base_mode, h.custom_mode))
    }

    /// True once every parameter the vehicle announced has arrived.
    pub fn parameters_complete(&self) -> bool {
        self.param_count.is_some_and(|n| self.params.len() >= usize::from(n))
    }

    /// Armed, by the last heartbeat.
    pub fn armed(&self) -> bool {
        self.heartbeat.is_some_and(|h| h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED))
    }

    /// Flying our setpoints (PX4 OFFBOARD, ArduCopter GUIDED), by the last heartbeat.
    pub fn offboard(&self) -> bool {
        self.mode().is_some_and(|m| m.class == super::dialect::ModeClass::Ours)
    }
}

/// PX4's OFFBOARD custom mode.
pub const PX4_OFFBOARD: u32 = 6 << 16;

#[cfg(test)]
#[test]
fn what_a_session_waits_for_is_said_in_words() {
    let mut s = VehicleSession::new(7);
    assert_eq!(s.waiting_for(), None);
    s.queue_command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [32.0, 20_000.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    s.queue_command(MavCmd::MAV_CMD_REQUEST_MESSAGE, [49.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert_eq!(s.waiting_for().as_deref(), Some("2 queued command(s)"));
    let mut out = Vec::new();
    s.poll(0.0, &mut out);
    assert_eq!(out.len(), 1, "one command in flight at a time");
    assert_eq!(
        s.waiting_for().as_deref(),
        Some("the result of MAV_CMD_SET_MESSAGE_INTERVAL (sent 1 times), 1 queued command(s)")
    );
}

/// Over a lossy link an ARM can arrive and every ACK of it be lost: the vehicle's heartbeat,
/// showing it armed, finishes the command; one still disarmed, or an unrelated command, does
/// not.
#[cfg(test)]
#[test]
fn an_arming_the_heartbeat_shows_done_is_done_without_its_ack() {
    let heartbeat = |armed: bool| {
        let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if armed {
            base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: PX4_OFFBOARD,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode,
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    };
    let header = MavHeader { system_id: 7, component_id: 1, sequence: 0 };
    let arm = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let mut s = VehicleSession::new(7);
    assert!(s.send_command(0.0, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm).is_ok());
    // Not sent yet: a heartbeat from before says nothing about it.
    s.on_message(0.0, &header, &heartbeat(true));
    assert!(s.busy());
    let mut out = Vec::new();
    s.poll(0.0, &mut out);
    s.on_message(0.3, &header, &heartbeat(false));
    assert!(s.busy() && s.take_result().is_none());
    s.on_message(1.3, &header, &heartbeat(true));
    assert!(!s.busy());
    assert_eq!(s.take_result(), Some((MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, CommandResult::Accepted)));
    // Another command is not finished by a heartbeat.
    assert!(s.send_command(2.0, MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]).is_ok());
    s.poll(2.0, &mut out);
    s.on_message(2.5, &header, &heartbeat(true));
    assert!(s.busy());
}
