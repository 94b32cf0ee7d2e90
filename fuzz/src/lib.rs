//! What the fuzz targets share: structured hostile input that gets past the CRC.
//!
//! Pure random bytes almost never make a frame whose CRC holds, so a fuzzer fed only bytes
//! tests the frame splitter and little behind it. A [`Chunk`] is either raw bytes, or a
//! CRC-valid MAVLink 1 or 2 frame of any message id of the common dialect whose payload is the
//! fuzzer's bytes (every field a hostile value: NaN, ±∞, huge, negative, out-of-range enums),
//! or a hand-built message of a type the vehicle or the commander acts on, with chosen names,
//! commands and targets. [`datagram`] lays chunks end to end, as several frames share one UDP
//! datagram.

use arbitrary::Arbitrary;
use mavlink::dialects::common::*;
use mavlink::{MavHeader, MavlinkVersion, Message};

/// Who a frame says it is from.
#[derive(Arbitrary, Clone, Copy, Debug)]
pub struct From {
    /// Sender system id.
    pub system: u8,
    /// Sender component id.
    pub component: u8,
    /// Sequence number.
    pub sequence: u8,
}

impl From {
    fn header(self) -> MavHeader {
        MavHeader { system_id: u32::from(self.system), component_id: self.component, sequence: self.sequence }
    }
}

/// The commands the vehicle acts on, and a few it does not.
#[allow(deprecated)]
pub const COMMANDS: [MavCmd; 12] = [
    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
    MavCmd::MAV_CMD_DO_SET_MODE,
    MavCmd::MAV_CMD_NAV_TAKEOFF,
    MavCmd::MAV_CMD_NAV_LAND,
    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
    MavCmd::MAV_CMD_REQUEST_MESSAGE,
    MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    MavCmd::MAV_CMD_REQUEST_PROTOCOL_VERSION,
    MavCmd::MAV_CMD_GET_HOME_POSITION,
    MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MavCmd::MAV_CMD_DO_REPOSITION,
    MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
];

/// The `i`-th of the vehicle's parameter names, or one it does not know.
pub fn param_name(i: u8) -> &'static str {
    use quadform_sim::autopilot::params::PARAM_NAMES;
    PARAM_NAMES.get(usize::from(i) % (PARAM_NAMES.len() + 1)).copied().unwrap_or("NO_SUCH_PARAM")
}

/// A message with the fields that matter chosen by the fuzzer.
#[derive(Arbitrary, Debug)]
pub enum Known {
    /// COMMAND_LONG (or COMMAND_INT) of a command from [`COMMANDS`], or any number.
    Command { command: u8, raw: Option<u16>, params: [f32; 7], target: [u8; 2], int: bool, xy: [i32; 2] },
    /// SET_ATTITUDE_TARGET.
    Setpoint { q: [f32; 4], rates: [f32; 3], thrust: f32, mask: u8, target: [u8; 2] },
    /// PARAM_SET of a name from [`param_name`].
    ParamSet { name: u8, value: f32, int: bool, target: [u8; 2] },
    /// PARAM_REQUEST_READ by index or name, PARAM_REQUEST_LIST.
    ParamRequest { name: u8, index: i16, list: bool, target: [u8; 2] },
    /// PARAM_VALUE (what a vehicle answers).
    ParamValue { name: u8, value: f32, count: u16, index: u16, int: bool },
    /// HEARTBEAT with any mode, state and flags.
    Heartbeat { base_mode: u8, custom_mode: u32, state: u8, autopilot: bool },
    /// COMMAND_ACK for a command from [`COMMANDS`].
    Ack { command: u8, result: u8 },
    /// LOCAL_POSITION_NED.
    Local { time_ms: u32, v: [f32; 6] },
    /// ATTITUDE_QUATERNION.
    Quaternion { time_ms: u32, v: [f32; 7] },
    /// EXTENDED_SYS_STATE.
    Landed { landed: u8 },
    /// TIMESYNC.
    Timesync { tc1: i64, ts1: i64 },
    /// STATUSTEXT (any bytes, up to 50).
    Text { severity: u8, text: Vec<u8> },
    /// GPS_GLOBAL_ORIGIN, HOME_POSITION or GLOBAL_POSITION_INT.
    Geo { which: u8, lat: i32, lon: i32, alt: i32, v: [i16; 3] },
}

/// A stretch of bytes in a datagram.
#[derive(Arbitrary, Debug)]
pub enum Chunk {
    /// Whatever bytes.
    Raw(Vec<u8>),
    /// A CRC-valid frame of common-dialect message `id` (an index into its ids) whose payload is
    /// `payload` as the dialect parses it (zero-padded, as MAVLink 2 truncates); a payload that
    /// does not parse is framed as it is, CRC-valid and unparseable.
    Frame { id: u16, v1: bool, from: From, payload: Vec<u8> },
    /// A CRC-valid MAVLink 2 frame of any 24-bit message id and payload, possibly cut short.
    AnyId { id: u32, from: From, payload: Vec<u8>, cut: u8 },
    /// A message of a type the vehicle or the commander acts on.
    Known { message: Known, from: From, v1: bool },
    /// A valid frame with one bit flipped.
    Flipped { message: Known, from: From, bit: u16 },
}

fn target(t: [u8; 2]) -> (u8, u8) {
    (t[0], t[1])
}

fn text(bytes: &[u8]) -> mavlink::types::CharArray<50> {
    let mut data = [0u8; 50];
    let n = bytes.len().min(50);
    data[..n].copy_from_slice(&bytes[..n]);
    mavlink::types::CharArray::new(data)
}

impl Known {
    /// The message.
    pub fn message(&self) -> MavMessage {
        match *self {
            Known::Command { command, raw, params: p, target: t, int, xy } => {
                let (target_system, target_component) = target(t);
                let command = match raw.and_then(known_command) {
                    Some(c) => c,
                    None => COMMANDS[usize::from(command) % COMMANDS.len()],
                };
                if int {
                    MavMessage::COMMAND_INT(COMMAND_INT_DATA {
                        param1: p[0],
                        param2: p[1],
                        param3: p[2],
                        param4: p[3],
                        x: xy[0],
                        y: xy[1],
                        z: p[6],
                        command,
                        target_system,
                        target_component,
                        frame: MavFrame::MAV_FRAME_GLOBAL,
                        current: 0,
                        autocontinue: 0,
                    })
                } else {
                    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                        param1: p[0],
                        param2: p[1],
                        param3: p[2],
                        param4: p[3],
                        param5: p[4],
                        param6: p[5],
                        param7: p[6],
                        command,
                        target_system,
                        target_component,
                        confirmation: 0,
                    })
                }
            }
            Known::Setpoint { q, rates, thrust, mask, target: t } => {
                let (target_system, target_component) = target(t);
                MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
                    time_boot_ms: 0,
                    q,
                    body_roll_rate: rates[0],
                    body_pitch_rate: rates[1],
                    body_yaw_rate: rates[2],
                    thrust,
                    target_system,
                    target_component,
                    type_mask: AttitudeTargetTypemask::from_bits_truncate(mask),
                })
            }
            Known::ParamSet { name, value, int, target: t } => {
                let (target_system, target_component) = target(t);
                MavMessage::PARAM_SET(PARAM_SET_DATA {
                    param_value: value,
                    target_system,
                    target_component,
                    param_id: param_name(name).into(),
                    param_type: if int {
                        MavParamType::MAV_PARAM_TYPE_INT32
                    } else {
                        MavParamType::MAV_PARAM_TYPE_REAL32
                    },
                })
            }
            Known::ParamRequest { name, index, list, target: t } => {
                let (target_system, target_component) = target(t);
                if list {
                    MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA { target_system, target_component })
                } else {
                    MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                        param_index: index,
                        target_system,
                        target_component,
                        param_id: param_name(name).into(),
                    })
                }
            }
            Known::ParamValue { name, value, count, index, int } => MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
                param_value: value,
                param_count: count,
                param_index: index,
                param_id: param_name(name).into(),
                param_type: if int { MavParamType::MAV_PARAM_TYPE_INT32 } else { MavParamType::MAV_PARAM_TYPE_REAL32 },
            }),
            Known::Heartbeat { base_mode, custom_mode, state, autopilot } => MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode,
                mavtype: if autopilot { MavType::MAV_TYPE_QUADROTOR } else { MavType::MAV_TYPE_GCS },
                autopilot: if autopilot {
                    MavAutopilot::MAV_AUTOPILOT_PX4
                } else {
                    MavAutopilot::MAV_AUTOPILOT_INVALID
                },
                base_mode: MavModeFlag::from_bits_truncate(base_mode),
                system_status: match state % 6 {
                    0 => MavState::MAV_STATE_STANDBY,
                    1 => MavState::MAV_STATE_ACTIVE,
                    2 => MavState::MAV_STATE_CRITICAL,
                    3 => MavState::MAV_STATE_EMERGENCY,
                    4 => MavState::MAV_STATE_BOOT,
                    _ => MavState::MAV_STATE_POWEROFF,
                },
                mavlink_version: 3,
            }),
            Known::Ack { command, result } => MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command: COMMANDS[usize::from(command) % COMMANDS.len()],
                result: match result % 5 {
                    0 => MavResult::MAV_RESULT_ACCEPTED,
                    1 => MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                    2 => MavResult::MAV_RESULT_DENIED,
                    3 => MavResult::MAV_RESULT_UNSUPPORTED,
                    _ => MavResult::MAV_RESULT_IN_PROGRESS,
                },
            }),
            Known::Local { time_ms, v } => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: time_ms,
                x: v[0],
                y: v[1],
                z: v[2],
                vx: v[3],
                vy: v[4],
                vz: v[5],
            }),
            Known::Quaternion { time_ms, v } => MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                time_boot_ms: time_ms,
                q1: v[0],
                q2: v[1],
                q3: v[2],
                q4: v[3],
                rollspeed: v[4],
                pitchspeed: v[5],
                yawspeed: v[6],
            }),
            Known::Landed { landed } => MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                landed_state: match landed % 5 {
                    0 => MavLandedState::MAV_LANDED_STATE_UNDEFINED,
                    1 => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
                    2 => MavLandedState::MAV_LANDED_STATE_IN_AIR,
                    3 => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
                    _ => MavLandedState::MAV_LANDED_STATE_LANDING,
                },
            }),
            Known::Timesync { tc1, ts1 } => MavMessage::TIMESYNC(TIMESYNC_DATA { tc1, ts1 }),
            Known::Text { severity, text: ref t } => MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                severity: if severity % 2 == 0 {
                    MavSeverity::MAV_SEVERITY_CRITICAL
                } else {
                    MavSeverity::MAV_SEVERITY_INFO
                },
                text: text(t),
            }),
            Known::Geo { which, lat, lon, alt, v } => match which % 3 {
                0 => MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                    latitude: lat,
                    longitude: lon,
                    altitude: alt,
                }),
                1 => MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                    latitude: lat,
                    longitude: lon,
                    altitude: alt,
                    ..HOME_POSITION_DATA::default()
                }),
                _ => MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: 0,
                    lat,
                    lon,
                    alt,
                    relative_alt: alt,
                    vx: v[0],
                    vy: v[1],
                    vz: v[2],
                    hdg: 0,
                }),
            },
        }
    }
}

/// A command number as the dialect's enum, if it knows it (found by parsing a COMMAND_ACK).
fn known_command(raw: u16) -> Option<MavCmd> {
    let payload = [raw.to_le_bytes()[0], raw.to_le_bytes()[1], 0];
    match MavMessage::parse(MavlinkVersion::V2, 77, &payload) {
        Ok(MavMessage::COMMAND_ACK(a)) => Some(a.command),
        _ => None,
    }
}

/// Frame `payload` as message `id` from `from`, with a valid CRC, whatever the payload says.
pub fn raw_frame(version: MavlinkVersion, id: u32, from: From, payload: &[u8], out: &mut Vec<u8>) {
    quadform_sim::link::codec::encode_raw(version, from.header(), id, payload, 0, out);
}

/// Append the frame of `message` from `from` to `out`.
pub fn encode(version: MavlinkVersion, from: From, message: &MavMessage, out: &mut Vec<u8>) {
    // Writing into a Vec cannot fail.
    let _ = mavlink::write_versioned_msg(out, version, from.header(), message);
}

impl Chunk {
    /// Append this chunk's bytes to `out`.
    pub fn write(&self, out: &mut Vec<u8>) {
        match self {
            Chunk::Raw(bytes) => out.extend_from_slice(bytes),
            Chunk::Frame { id, v1, from, payload } => {
                let ids = MavMessage::all_ids();
                let id = ids[usize::from(*id) % ids.len()];
                let version = if *v1 && id < 256 { MavlinkVersion::V1 } else { MavlinkVersion::V2 };
                match MavMessage::parse(version, id, payload) {
                    Ok(m) => encode(version, *from, &m, out),
                    Err(_) => raw_frame(version, id, *from, payload, out),
                }
            }
            Chunk::AnyId { id, from, payload, cut } => {
                let start = out.len();
                raw_frame(MavlinkVersion::V2, *id, *from, payload, out);
                let cut = usize::from(*cut).min(out.len() - start);
                if cut > 0 {
                    out.truncate(out.len() - cut);
                }
            }
            Chunk::Known { message, from, v1 } => {
                let m = message.message();
                let version = if *v1 && m.message_id() < 256 { MavlinkVersion::V1 } else { MavlinkVersion::V2 };
                encode(version, *from, &m, out);
            }
            Chunk::Flipped { message, from, bit } => {
                let start = out.len();
                encode(MavlinkVersion::V2, *from, &message.message(), out);
                let len = out.len() - start;
                if len > 0 {
                    let bit = usize::from(*bit) % (8 * len);
                    out[start + bit / 8] ^= 1 << (bit % 8);
                }
            }
        }
    }
}

/// The datagram made of `chunks`, end to end, in `out` (cleared first).
pub fn datagram(chunks: &[Chunk], out: &mut Vec<u8>) {
    out.clear();
    for c in chunks {
        c.write(out);
    }
}

/// A datagram the product sent is whole CRC-valid frames, end to end: nothing hostile made it
/// emit a malformed or truncated frame. (Not "every frame parses": a COMMAND_ACK for a command
/// number the dialect does not know is a valid frame the dialect cannot parse.)
pub fn assert_whole_frames(bytes: &[u8]) {
    let mut frames = 0;
    let skipped = quadform_sim::link::codec::for_each_frame(bytes, |_, _| frames += 1);
    assert_eq!(skipped, 0, "the product sent bytes that are not a frame: {bytes:02x?}");
    assert!(frames > 0, "the product sent a datagram without a frame: {bytes:02x?}");
}
