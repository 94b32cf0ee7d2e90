//! Hearing frames that carry enum values this dialect does not define.
//!
//! rust-mavlink 0.21 reads every enum field with `FromPrimitive` and fails the whole message with
//! `ParserError::InvalidEnum { enum_type, value }` at the first value its dialect lacks (bitmask
//! fields are read with `from_bits_retain` and never fail: unknown bits are kept). So a newer
//! autopilot's HEARTBEAT with a MAV_TYPE added after this dialect, or a COMMAND_ACK with a newer
//! MAV_RESULT, would be dropped whole although its CRC holds. [`parse_lenient`] parses such a
//! frame anyway: it rewrites each offending field, in a copy of the payload, to a known value
//! ([`substitute`]), parses again, and hands back the message with the numbers that really
//! arrived beside it ([`UnknownValue`]), so a handler can read them.
//!
//! Where each enum field lies is not written down here: it is read off the crate itself, once
//! ([`layout`]), by parsing each message's default payload with one byte at a time set to an
//! out-of-range marker and noting which enum the parser names and where the marker lands in
//! the value it reports. The table therefore always matches the generated code — its field
//! order, its widths, the extensions it reads or not — and covers every message of the dialect,
//! not only those quadform handles. The parser stops at the first bad field in wire order, so
//! the field to rewrite is the first one of the named enum type that holds the reported value.

use std::collections::{BTreeMap, HashMap};
use std::sync::OnceLock;

use mavlink::dialects::common::MavMissionResult;
use mavlink::dialects::common::{MavMessage, MavParamType, MavResult, MavSeverity};
use mavlink::error::ParserError;
use mavlink::{MavlinkVersion, Message};

/// A field whose number this dialect does not define, as it arrived.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UnknownValue {
    /// The enum type of the field, as rust-mavlink names it ("MavType", "MavCmd", …).
    pub enum_type: &'static str,
    /// Where the field starts in the payload, bytes.
    pub offset: u8,
    /// The number that arrived (the parsed message holds [`substitute`]'s value instead).
    pub raw: u32,
}

/// A message parsed leniently: what the handlers act on, and the numbers it stands in for.
#[derive(Clone, Debug, PartialEq)]
pub struct Lenient {
    /// The message, each unknown value replaced by a known one.
    pub message: MavMessage,
    /// The values replaced (empty: the frame parsed as it was).
    pub unknown: Vec<UnknownValue>,
}

/// The number that arrived in the field of enum `enum_type`, if it was unknown.
pub fn raw_of(unknown: &[UnknownValue], enum_type: &str) -> Option<u32> {
    unknown.iter().find(|u| u.enum_type == enum_type).map(|u| u.raw)
}

/// What stands in for an unknown value of `enum_type`: a value no handler takes for success or
/// acts on. None: the enum's first entry (rust-mavlink's `DEFAULT`), which for the enums quadform
/// reads is the neutral one (MAV_TYPE_GENERIC, MAV_AUTOPILOT_GENERIC, MAV_STATE_UNINIT,
/// MAV_LANDED_STATE_UNDEFINED, MAV_VTOL_STATE_UNDEFINED, MAV_FRAME_GLOBAL). The first entries of
/// these are not neutral, so they are replaced: MAV_RESULT_ACCEPTED (an unknown result would
/// read as success: FAILED), MAV_MISSION_ACCEPTED (MAV_MISSION_ERROR), MAV_SEVERITY_EMERGENCY
/// (INFO) and MAV_PARAM_TYPE_UINT8 (REAL32: the value as it is). An unknown MAV_CMD in a
/// COMMAND_LONG or COMMAND_INT is never handed on as a command at all (the codec makes it an
/// `Inbound::UnknownCommand`); in a COMMAND_ACK it reads as MAV_CMD_NAV_WAYPOINT (16), which is
/// no command anyone sends as a COMMAND_LONG, so it matches no pending command.
pub fn substitute(enum_type: &str) -> Option<u32> {
    Some(match enum_type {
        "MavResult" => MavResult::MAV_RESULT_FAILED as u32,
        "MavMissionResult" => MavMissionResult::MAV_MISSION_ERROR as u32,
        "MavSeverity" => MavSeverity::MAV_SEVERITY_INFO as u32,
        "MavParamType" => MavParamType::MAV_PARAM_TYPE_REAL32 as u32,
        _ => return None,
    })
}

/// One enum field of a message, as the generated parser reads it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EnumField {
    /// Its first byte in the payload.
    pub offset: usize,
    /// Its width, bytes (1, 2 or 4).
    pub width: usize,
    /// Its enum type, as the parser names it.
    pub enum_type: &'static str,
}

/// Where a message's enum fields are, and a payload in which every one of them is valid.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Layout {
    /// The default message's payload, untruncated (every enum at its first entry).
    pub default: Vec<u8>,
    /// Its enum fields, in wire order.
    pub fields: Vec<EnumField>,
}

/// The layout of message `id` (None: not a message of the dialect). Read off the crate once,
/// for every message, at the first call (a few milliseconds).
pub fn layout(id: u32) -> Option<&'static Layout> {
    static LAYOUTS: OnceLock<HashMap<u32, Layout>> = OnceLock::new();
    LAYOUTS.get_or_init(|| (0..=u32::from(u16::MAX)).filter_map(|id| probe(id).map(|l| (id, l))).collect()).get(&id)
}

/// Bytes that no enum of the dialect has (almost): one is tried after another.
const MARKERS: [u8; 4] = [0xFF, 0xFE, 0xA5, 0x81];

fn probe(id: u32) -> Option<Layout> {
    let message = MavMessage::default_message_from_id(id)?;
    let mut buf = [0u8; 255];
    // MAVLink 1 serialisation keeps trailing zeros: the whole payload the parser reads.
    let n = message.ser(MavlinkVersion::V1, &mut buf);
    let default = buf[..n].to_vec();
    let mut fields: Vec<EnumField> = Vec::new();
    let mut p = default.clone();
    for o in 0..n {
        for marker in MARKERS.into_iter().filter(|&m| m != default[o]) {
            p[o] = marker;
            let parsed = MavMessage::parse(MavlinkVersion::V2, id, &p);
            p[o] = default[o];
            let Err(ParserError::InvalidEnum { enum_type, value }) = parsed else { continue };
            // The marker is byte k of the value the parser read: the field starts k bytes back.
            let byte = |k: usize| ((value >> (8 * k)) & 0xFF) as u8;
            let Some(k) = (0..=o.min(3)).find(|&k| byte(k) == marker && (0..k).all(|j| byte(j) == default[o - k + j]))
            else {
                continue;
            };
            let offset = o - k;
            match fields.iter_mut().find(|f| f.offset == offset) {
                Some(f) => f.width = f.width.max(k + 1),
                None => fields.push(EnumField { offset, width: k + 1, enum_type }),
            }
            break;
        }
    }
    fields.sort_by_key(|f| f.offset);
    Some(Layout { default, fields })
}

/// The little-endian number of `width` bytes at `offset` of `p`.
fn read(p: &[u8], offset: usize, width: usize) -> u64 {
    p[offset..offset + width].iter().rev().fold(0, |v, &b| (v << 8) | u64::from(b))
}

/// Parse message `id` from `payload` as `MavMessage::parse` does, but hear it even when enum
/// fields hold values the dialect does not define (see the module's comment). Any other
/// failure (an unknown message id, a payload too long) is the parser's error.
pub fn parse_lenient(version: MavlinkVersion, id: u32, payload: &[u8]) -> Result<Lenient, ParserError> {
    let first = match MavMessage::parse(version, id, payload) {
        Ok(message) => return Ok(Lenient { message, unknown: Vec::new() }),
        Err(e @ ParserError::InvalidEnum { .. }) => e,
        Err(e) => return Err(e),
    };
    let Some(layout) = layout(id) else { return Err(first) };
    // A copy, padded to the whole payload (MAVLink 2 cuts trailing zeros; they read as zero).
    let mut buf = [0u8; 255];
    let len = payload.len().max(layout.default.len()).min(255);
    buf[..payload.len().min(255)].copy_from_slice(&payload[..payload.len().min(255)]);
    let p = &mut buf[..len];
    let mut unknown = Vec::new();
    let mut error = first;
    // Each round rewrites one field to a valid value, so there are at most as many rounds.
    for _ in 0..layout.fields.len() {
        let ParserError::InvalidEnum { enum_type, value } = error else { return Err(error) };
        let Some(f) = layout.fields.iter().find(|f| f.enum_type == enum_type && read(p, f.offset, f.width) == value)
        else {
            return Err(error);
        };
        unknown.push(UnknownValue { enum_type, offset: f.offset as u8, raw: value as u32 });
        let field = &mut p[f.offset..f.offset + f.width];
        match substitute(enum_type) {
            Some(v) => field.copy_from_slice(&v.to_le_bytes()[..f.width]),
            None => field.copy_from_slice(&layout.default[f.offset..f.offset + f.width]),
        }
        match MavMessage::parse(version, id, p) {
            Ok(message) => return Ok(Lenient { message, unknown }),
            Err(e) => error = e,
        }
    }
    Err(error)
}

/// How many (sender, message, enum) keys an [`UnknownLedger`] keeps at most: forged senders
/// cannot make it grow without bound.
pub const LEDGER_KEYS: usize = 256;

/// The values a receiver heard that the dialect does not define: per sender system id,
/// message and enum type, the last number and how many frames carried one. What lets a log or
/// a test say "vehicle 3 sends MAV_TYPE 250" although the message handed on says GENERIC.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct UnknownLedger {
    entries: BTreeMap<(u32, &'static str, &'static str), HeardUnknown>,
}

/// One key of an [`UnknownLedger`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HeardUnknown {
    /// The last number heard.
    pub raw: u32,
    /// How many frames carried an unknown value in this field.
    pub frames: u64,
}

impl UnknownLedger {
    /// Note `unknown`, heard from `system_id` in `message`. True when something is new: a key
    /// not seen before, or another number in it (worth a log line; a flood is not).
    pub fn note(&mut self, system_id: u32, message: &MavMessage, unknown: &[UnknownValue]) -> bool {
        let mut new = false;
        for u in unknown {
            let key = (system_id, message.message_name(), u.enum_type);
            let room = self.entries.len() < LEDGER_KEYS;
            match self.entries.get_mut(&key) {
                Some(e) => {
                    new |= e.raw != u.raw;
                    (e.raw, e.frames) = (u.raw, e.frames + 1);
                }
                None if room => {
                    self.entries.insert(key, HeardUnknown { raw: u.raw, frames: 1 });
                    new = true;
                }
                None => {}
            }
        }
        new
    }

    /// The last unknown number `system_id` sent in field `enum_type` of message `message`
    /// ("HEARTBEAT", "MavType").
    pub fn get(&self, system_id: u32, message: &str, enum_type: &str) -> Option<HeardUnknown> {
        self.entries.iter().find(|((s, m, e), _)| *s == system_id && *m == message && *e == enum_type).map(|(_, h)| *h)
    }

    /// Every key: (system id, message, enum type) and what was heard.
    pub fn iter(&self) -> impl Iterator<Item = ((u32, &'static str, &'static str), HeardUnknown)> + '_ {
        self.entries.iter().map(|(k, v)| (*k, *v))
    }

    /// Whether nothing unknown was heard.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

/// A HEARTBEAT as it arrived: its numbers, the unknown ones too.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HeardHeartbeat {
    /// MAV_TYPE, as sent.
    pub mavtype: u8,
    /// MAV_AUTOPILOT, as sent.
    pub autopilot: u8,
    /// base_mode bits, as sent (unknown bits kept: the dialect's flags are read so).
    pub base_mode: u8,
    /// custom_mode.
    pub custom_mode: u32,
    /// MAV_STATE, as sent.
    pub system_status: u8,
}

impl HeardHeartbeat {
    /// The numbers of `message` if it is a HEARTBEAT, the raw ones of `unknown` where the
    /// dialect did not know them.
    pub fn of(message: &MavMessage, unknown: &[UnknownValue]) -> Option<Self> {
        let MavMessage::HEARTBEAT(h) = message else { return None };
        let raw = |t: &str, known: u8| raw_of(unknown, t).map_or(known, |r| r as u8);
        Some(Self {
            mavtype: raw("MavType", h.mavtype as u8),
            autopilot: raw("MavAutopilot", h.autopilot as u8),
            base_mode: h.base_mode.bits(),
            custom_mode: h.custom_mode,
            system_status: raw("MavState", h.system_status as u8),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;
    use mavlink::dialects::common::*;
    use proptest::prelude::*;

    /// The ids quadform's vehicle or commander acts on.
    pub(crate) const HANDLED: [u32; 22] = [
        0,   // HEARTBEAT
        1,   // SYS_STATUS
        4,   // PING
        11,  // SET_MODE
        20,  // PARAM_REQUEST_READ
        21,  // PARAM_REQUEST_LIST
        22,  // PARAM_VALUE
        23,  // PARAM_SET
        32,  // LOCAL_POSITION_NED
        43,  // MISSION_REQUEST_LIST
        44,  // MISSION_COUNT
        47,  // MISSION_ACK
        49,  // GPS_GLOBAL_ORIGIN
        31,  // ATTITUDE_QUATERNION
        75,  // COMMAND_INT
        76,  // COMMAND_LONG
        77,  // COMMAND_ACK
        82,  // SET_ATTITUDE_TARGET
        84,  // SET_POSITION_TARGET_LOCAL_NED
        111, // TIMESYNC
        245, // EXTENDED_SYS_STATE
        253, // STATUSTEXT
    ];

    fn ids() -> Vec<u32> {
        let mut ids: Vec<u32> = (0..=u32::from(u16::MAX)).filter(|&id| layout(id).is_some()).collect();
        ids.sort_unstable();
        ids
    }

    fn enum_error(r: Result<MavMessage, ParserError>) -> Option<(&'static str, u64)> {
        match r {
            Err(ParserError::InvalidEnum { enum_type, value }) => Some((enum_type, value)),
            _ => None,
        }
    }

    #[test]
    fn the_layouts_read_off_the_crate_are_the_wire_layouts() {
        let at = |id: u32| -> Vec<(usize, usize, &str)> {
            layout(id).map_or(Vec::new(), |l| l.fields.iter().map(|f| (f.offset, f.width, f.enum_type)).collect())
        };
        // HEARTBEAT: custom_mode u32, then type, autopilot, base_mode (flags: never fails), status.
        assert_eq!(at(0), [(4, 1, "MavType"), (5, 1, "MavAutopilot"), (7, 1, "MavState")]);
        // COMMAND_LONG: seven floats, then the command (u16).
        assert_eq!(at(76), [(28, 2, "MavCmd")]);
        // COMMAND_INT: four floats, x, y, z, command, targets, frame.
        assert_eq!(at(75), [(28, 2, "MavCmd"), (32, 1, "MavFrame")]);
        assert_eq!(at(77), [(0, 2, "MavCmd"), (2, 1, "MavResult")]);
        assert_eq!(at(245), [(0, 1, "MavVtolState"), (1, 1, "MavLandedState")]);
        assert!(ids().len() > 200, "every message of the dialect: {}", ids().len());
    }

    #[test]
    fn every_enum_field_of_every_message_is_heard_with_its_number() {
        let mut fields = 0;
        for id in ids() {
            let Some(l) = layout(id) else { continue };
            for f in &l.fields {
                // A value with every byte of the field at 0xFF is undefined for every enum of
                // the dialect that the probe found (the probe's first marker).
                for marker in MARKERS {
                    let mut p = l.default.clone();
                    p[f.offset..f.offset + f.width].fill(marker);
                    let Some((enum_type, value)) = enum_error(MavMessage::parse(MavlinkVersion::V2, id, &p)) else {
                        continue;
                    };
                    assert_eq!(enum_type, f.enum_type, "message {id} at {}", f.offset);
                    let heard = parse_lenient(MavlinkVersion::V2, id, &p);
                    let Ok(heard) = heard else { panic!("message {id}, field at {}: {heard:?}", f.offset) };
                    assert_eq!(heard.unknown.len(), 1);
                    assert_eq!(heard.unknown[0].offset as usize, f.offset);
                    assert_eq!(u64::from(heard.unknown[0].raw), value);
                    fields += 1;
                    break;
                }
            }
        }
        assert!(fields > 100, "{fields}");
    }

    fn heartbeat_payload(mavtype: u8, autopilot: u8, status: u8) -> Vec<u8> {
        let m = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0x0006_0000,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        let mut buf = [0u8; 255];
        let n = m.ser(MavlinkVersion::V1, &mut buf);
        let mut p = buf[..n].to_vec();
        (p[4], p[5], p[7]) = (mavtype, autopilot, status);
        p[6] |= 0x40; // a base_mode bit
        p
    }

    #[test]
    fn a_heartbeat_with_unknown_type_autopilot_and_state_keeps_its_numbers() {
        let p = heartbeat_payload(250, 99, 42);
        assert!(enum_error(MavMessage::parse(MavlinkVersion::V2, 0, &p)).is_some(), "the crate alone drops it");
        let Ok(heard) = parse_lenient(MavlinkVersion::V2, 0, &p) else { panic!() };
        let MavMessage::HEARTBEAT(h) = &heard.message else { panic!("{heard:?}") };
        assert_eq!(
            (h.mavtype, h.autopilot, h.system_status),
            (MavType::MAV_TYPE_GENERIC, MavAutopilot::MAV_AUTOPILOT_GENERIC, MavState::MAV_STATE_UNINIT)
        );
        assert_eq!(h.custom_mode, 0x0006_0000);
        assert_eq!(
            HeardHeartbeat::of(&heard.message, &heard.unknown),
            Some(HeardHeartbeat {
                mavtype: 250,
                autopilot: 99,
                base_mode: 0x41,
                custom_mode: 0x0006_0000,
                system_status: 42
            })
        );
        // Bitmask fields never fail: unknown bits are kept (from_bits_retain).
        let p = heartbeat_payload(6, 8, 4);
        let p = {
            let mut p = p;
            p[6] = 0xFF;
            p
        };
        let Ok(MavMessage::HEARTBEAT(h)) = MavMessage::parse(MavlinkVersion::V2, 0, &p) else { panic!() };
        assert_eq!(h.base_mode.bits(), 0xFF);
    }

    #[test]
    fn an_unknown_result_never_reads_as_accepted() {
        let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            result: MavResult::MAV_RESULT_ACCEPTED,
        });
        let mut buf = [0u8; 255];
        let n = ack.ser(MavlinkVersion::V2, &mut buf);
        let mut p = buf[..n.max(3)].to_vec();
        p[2] = 200;
        let Ok(heard) = parse_lenient(MavlinkVersion::V2, 77, &p) else { panic!() };
        assert!(matches!(heard.message, MavMessage::COMMAND_ACK(ref a)
            if a.result == MavResult::MAV_RESULT_FAILED && a.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM));
        assert_eq!(raw_of(&heard.unknown, "MavResult"), Some(200));
    }

    /// Random payloads (random length up to the whole payload, random bytes) of the messages
    /// `ids`: the fractions dropped by the crate's parser alone, by quadform's decoder before
    /// the lenient parse (the crate's parser, and any COMMAND_LONG/INT that failed taken for an
    /// unknown command), and by the lenient parse.
    fn drop_fractions(ids: &[u32], frames_per_id: usize, seed: u64) -> [f64; 3] {
        let mut rng = SplitMix64::new(seed);
        let (mut crate_alone, mut before, mut after, mut total) = (0usize, 0usize, 0usize, 0usize);
        for &id in ids {
            let Some(l) = layout(id) else { continue };
            for _ in 0..frames_per_id {
                let len = 1 + (rng.next_u64() as usize) % l.default.len().max(1);
                let p: Vec<u8> = (0..len).map(|_| rng.next_u64() as u8).collect();
                total += 1;
                let failed = MavMessage::parse(MavlinkVersion::V2, id, &p).is_err();
                crate_alone += usize::from(failed);
                before += usize::from(failed && id != 75 && id != 76);
                after += usize::from(parse_lenient(MavlinkVersion::V2, id, &p).is_err());
            }
        }
        [crate_alone, before, after].map(|n| n as f64 / total as f64 * 100.0)
    }

    /// The figures of docs/reliability.md:
    /// `cargo test -p quadform-sim --lib random_frames -- --nocapture`.
    #[test]
    fn random_frames_of_the_dialect_are_no_longer_dropped_for_their_enums() {
        let all = ids();
        let [c, b, a] = drop_fractions(&all, 1000, 7);
        println!(
            "all {} messages of the dialect, 1,000 random payloads each: dropped by the crate's parser {c:.2} %, \
             by quadform's decoder before {b:.2} %, now {a:.4} %",
            all.len()
        );
        let [hc, hb, ha] = drop_fractions(&HANDLED, 10_000, 8);
        println!(
            "the {} messages quadform handles, 10,000 each: dropped by the crate's parser {hc:.2} %, \
             by quadform's decoder before {hb:.2} %, now {ha:.4} %",
            HANDLED.len()
        );
        assert!(b > 5.0 && hb > 5.0, "many were dropped: {b} {hb}");
        assert_eq!((a, ha), (0.0, 0.0));
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

        /// Any payload of any message id never panics the lenient parse; what the crate parses
        /// is unchanged; every unknown number is the one in the payload.
        #[test]
        fn any_payload_is_parsed_leniently_without_panicking(
            pick in any::<prop::sample::Index>(),
            any_id in any::<u32>(),
            use_any_id in proptest::bool::weighted(0.1),
            v1 in any::<bool>(),
            payload in proptest::collection::vec(any::<u8>(), 0..=255),
        ) {
            let all = ids();
            let id = if use_any_id { any_id & 0xFF_FFFF } else { all[pick.index(all.len())] };
            let version = if v1 { MavlinkVersion::V1 } else { MavlinkVersion::V2 };
            let strict = MavMessage::parse(version, id, &payload);
            let lenient = parse_lenient(version, id, &payload);
            match (&strict, &lenient) {
                // Debug, not ==: a NaN field is not equal to itself.
                (Ok(m), Ok(l)) => {
                    let same = format!("{m:?}") == format!("{:?}", l.message);
                    prop_assert!(l.unknown.is_empty() && same);
                }
                (Ok(_), Err(e)) => prop_assert!(false, "parsed strictly, not leniently: {e:?}"),
                (Err(_), Ok(l)) => {
                    prop_assert!(!l.unknown.is_empty());
                    let mut padded = payload.clone();
                    padded.resize(255, 0);
                    for u in &l.unknown {
                        let f = layout(id).and_then(|l| l.fields.iter().find(|f| f.offset == usize::from(u.offset)));
                        prop_assert!(f.is_some_and(|f| read(&padded, f.offset, f.width) == u64::from(u.raw)));
                    }
                }
                (Err(_), Err(_)) => {}
            }
        }
    }
}
