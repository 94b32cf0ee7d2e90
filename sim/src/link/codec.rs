//! MAVLink 2 bytes ⇄ messages, robust to whatever arrives on a UDP port.
//!
//! A datagram may hold several frames, garbage, truncated frames or frames of messages this
//! dialect does not know. [`decode_datagram`] returns every frame that passes its CRC and
//! parses, and counts the rest; it never panics. Both sides decode here: the vehicle
//! ([`super::node`]) and the commander (its shell and its in-process runs), so both hear the
//! same frames the same way.
//!
//! A frame whose CRC holds but which carries an enum value the dialect does not define (a newer
//! MAV_TYPE, MAV_RESULT, MAV_CMD, …) would fail rust-mavlink's parser whole; it is parsed
//! leniently ([`super::lenient`]): handed on with the value replaced by a known one and the
//! number that arrived in [`Inbound::Message::unknown`]. One case gets special care: a
//! `COMMAND_LONG` or `COMMAND_INT` whose command number is unknown is never handed on as a
//! command with a stand-in number, yet a vehicle must answer it with `MAV_RESULT_UNSUPPORTED`;
//! it comes out as [`Inbound::UnknownCommand`] and [`encode_command_ack_raw`] builds the answer
//! by hand.

use mavlink::dialects::common::MavMessage;
use mavlink::{MAVLinkMessageRaw, MavHeader, MavlinkReader, MavlinkVersion, Message};

use super::lenient::{parse_lenient, raw_of, UnknownValue};

/// One frame that arrived.
#[derive(Clone, Debug, PartialEq)]
pub enum Inbound {
    /// A message of the common dialect.
    Message {
        /// Who sent it.
        header: MavHeader,
        /// What it says (boxed: the largest common-dialect message is far larger than the rest).
        /// An enum value the dialect does not define is replaced here by a known one
        /// ([`super::lenient::substitute`]); `unknown` has the number that arrived.
        message: Box<MavMessage>,
        /// The enum values of the frame that the dialect does not define, as they arrived
        /// (empty for nearly every frame: no allocation then).
        unknown: Vec<UnknownValue>,
    },
    /// A command whose number the dialect does not know.
    UnknownCommand {
        /// Who sent it.
        header: MavHeader,
        /// The command number.
        command: u16,
        /// The system it is addressed to.
        target_system: u8,
        /// The component it is addressed to.
        target_component: u8,
    },
}

const COMMAND_ACK_ID: u32 = 77;

/// Call `f` with every CRC-valid frame of `bytes` (its exact bytes, and the frame) and return
/// how many stretches of bytes were skipped. Each candidate is cut out by the length its own
/// header announces and checked alone, so a stray start byte whose length runs past the end of
/// the datagram costs one byte, not every frame after it. The one splitter for the vehicle's
/// decoding and the commander's .tlog.
pub fn for_each_frame<'a>(bytes: &'a [u8], mut f: impl FnMut(&'a [u8], MAVLinkMessageRaw)) -> u64 {
    let mut skipped = 0;
    let mut in_garbage = false;
    let mut at = 0;
    while at < bytes.len() {
        let rest = &bytes[at..];
        let frame = frame_len(rest).filter(|&len| len <= rest.len()).and_then(|len| {
            let mut reader = frame_reader(&rest[..len]);
            // The reader scans past a bad start for the next one: only a frame that starts here
            // (the whole candidate) counts, or a stray start byte would swallow the frames its
            // announced length covers.
            reader.read_any_raw_message::<MavMessage>().ok().filter(|raw| raw_len(raw) == len).map(|raw| (len, raw))
        });
        match frame {
            Some((len, raw)) => {
                in_garbage = false;
                f(&rest[..len], raw);
                at += len;
            }
            None => {
                if !in_garbage {
                    skipped += 1;
                    in_garbage = true;
                }
                at += 1;
            }
        }
    }
    skipped
}

/// A reader over one candidate frame, with a read-ahead buffer of one frame's size.
///
/// `MavlinkReader::new` gives every reader a zeroed 16 KiB buffer (mavlink-core's
/// `DEFAULT_READ_BUFFER_CAPACITY`, for a stream); a frame needs at most 280 bytes. Every frame
/// of every datagram is checked by a reader of its own, on both sides: a commander of 255
/// vehicles decodes about 1,400 frames a tick, and the default buffer made that about 23 MB
/// allocated and zeroed per tick (`FrameDecoder::new` was 9.5 % of `bench --commander`'s CPU;
/// docs/performance.md, issue 15).
pub fn frame_reader(frame: &[u8]) -> MavlinkReader<&[u8]> {
    MavlinkReader::with_capacity(frame.len(), frame)
}

/// The length of a parsed frame, bytes (header, payload, CRC, signature).
fn raw_len(raw: &MAVLinkMessageRaw) -> usize {
    match raw {
        MAVLinkMessageRaw::V1(r) => r.raw_bytes().len(),
        MAVLinkMessageRaw::V2(r) => r.raw_bytes().len(),
    }
}

/// Decode every valid frame of `bytes` into `out`; returns how many frames or stretches of
/// bytes were dropped (bad CRC, unknown message, malformed payload, garbage).
pub fn decode_datagram(bytes: &[u8], out: &mut Vec<Inbound>) -> u64 {
    decode_admitted(bytes, out, |_| true)
}

/// [`decode_datagram`], showing each CRC-valid frame's bytes to `admit` first (the signature
/// check): a frame it refuses is not decoded, nor counted as dropped (`admit` counts it).
pub fn decode_admitted(bytes: &[u8], out: &mut Vec<Inbound>, mut admit: impl FnMut(&[u8]) -> bool) -> u64 {
    let mut dropped = 0;
    dropped += for_each_frame(bytes, |frame, raw| {
        if !admit(frame) {
            return;
        }
        let header =
            MavHeader { system_id: raw.system_id(), component_id: raw.component_id(), sequence: raw.sequence() };
        let id = raw.message_id();
        match parse_lenient(raw.version(), id, raw.payload()) {
            Ok(l) => match (&l.message, raw_of(&l.unknown, "MavCmd")) {
                // A command number the dialect does not know: not a command to act on.
                (MavMessage::COMMAND_LONG(c), Some(command)) => out.push(Inbound::UnknownCommand {
                    header,
                    command: command as u16,
                    target_system: c.target_system,
                    target_component: c.target_component,
                }),
                (MavMessage::COMMAND_INT(c), Some(command)) => out.push(Inbound::UnknownCommand {
                    header,
                    command: command as u16,
                    target_system: c.target_system,
                    target_component: c.target_component,
                }),
                _ => out.push(Inbound::Message { header, message: Box::new(l.message), unknown: l.unknown }),
            },
            Err(_) => dropped += 1,
        }
    });
    dropped
}

/// The length of the frame that `bytes` starts with, from its header; None if `bytes` does not
/// start with a marker, is too short to hold a length, or carries incompatibility flags other
/// than "signed" (which no peer of ours can read).
pub fn frame_len(bytes: &[u8]) -> Option<usize> {
    match *bytes {
        [mavlink::MAV_STX, len, ..] => Some(6 + usize::from(len) + 2),
        [mavlink::MAV_STX_V2, len, flags, ..] => match flags {
            0 => Some(10 + usize::from(len) + 2),
            0x01 => Some(10 + usize::from(len) + 2 + 13),
            _ => None,
        },
        _ => None,
    }
}

/// The sender's system and component ids in the frame `frame` starts with (MAVLink 1 or 2),
/// if it is that long.
pub fn frame_source(frame: &[u8]) -> Option<(u8, u8)> {
    let at = if frame.first() == Some(&mavlink::MAV_STX) { 3 } else { 5 };
    Some((*frame.get(at)?, *frame.get(at + 1)?))
}

/// Append the MAVLink 2 frame of `message` from `header` to `buf`.
pub fn encode(header: MavHeader, message: &MavMessage, buf: &mut Vec<u8>) {
    // Writing into a Vec cannot fail.
    let _ = mavlink::write_v2_msg(buf, header, message);
}

/// A `COMMAND_ACK` for a command number the dialect does not know, built byte by byte.
pub fn encode_command_ack_raw(header: MavHeader, command: u16, result: u8, buf: &mut Vec<u8>) {
    let c = command.to_le_bytes();
    encode_raw(MavlinkVersion::V2, header, COMMAND_ACK_ID, &[c[0], c[1], result], 0, buf);
}

/// Append a frame of message `id` whose payload is `payload` as it is (at most 255 bytes; no
/// trailing zeros cut, nothing parsed), with a valid CRC: what the dialect cannot encode (a
/// command number it does not know), and, in the fuzz targets and the random-frame test,
/// frames of any id and payload that get past the CRC. `incompat_flags` is MAVLink 2's (1:
/// signed, the caller appends the 13-byte signature); a MAVLink 1 id is its low byte.
pub fn encode_raw(
    version: MavlinkVersion,
    header: MavHeader,
    id: u32,
    payload: &[u8],
    incompat_flags: u8,
    buf: &mut Vec<u8>,
) {
    let payload = &payload[..payload.len().min(255)];
    let start = buf.len();
    let (system, component, sequence) = (header.system_id as u8, header.component_id, header.sequence);
    let id = match version {
        MavlinkVersion::V1 => {
            buf.extend_from_slice(&[mavlink::MAV_STX, payload.len() as u8, sequence, system, component, id as u8]);
            id & 0xff
        }
        MavlinkVersion::V2 => {
            let i = id.to_le_bytes();
            buf.extend_from_slice(&[
                mavlink::MAV_STX_V2,
                payload.len() as u8,
                incompat_flags,
                0, // compatibility flags
                sequence,
                system,
                component,
                i[0],
                i[1],
                i[2],
            ]);
            id & 0xff_ffff
        }
    };
    buf.extend_from_slice(payload);
    let crc = mavlink::calculate_crc(&buf[start + 1..], MavMessage::extra_crc(id));
    buf.extend_from_slice(&crc.to_le_bytes());
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::*;

    const COMMAND_LONG_ID: u32 = 76;

    fn header(sys: u32) -> MavHeader {
        MavHeader { system_id: sys, component_id: 1, sequence: 7 }
    }

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0x0006_0000,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    #[test]
    fn raw_frames_are_the_frames_the_dialect_writes() {
        let m = heartbeat();
        for version in [MavlinkVersion::V1, MavlinkVersion::V2] {
            let mut payload = [0u8; 255];
            let n = m.ser(version, &mut payload);
            let (mut ours, mut theirs) = (Vec::new(), Vec::new());
            encode_raw(version, header(3), m.message_id(), &payload[..n], 0, &mut ours);
            let _ = mavlink::write_versioned_msg(&mut theirs, version, header(3), &m);
            assert_eq!(ours, theirs, "{version:?}");
        }
        // Any id and payload: a frame whose CRC holds, which the dialect cannot parse.
        let mut buf = Vec::new();
        encode_raw(MavlinkVersion::V2, header(3), 0xAB_CDEF, &[1, 2, 3], 0, &mut buf);
        assert_eq!(for_each_frame(&buf, |_, _| {}), 0);
        let mut out = Vec::new();
        assert_eq!(decode_datagram(&buf, &mut out), 1);
        assert!(out.is_empty());
    }

    #[test]
    fn frames_round_trip_and_several_fit_in_a_datagram() {
        let mut buf = Vec::new();
        encode(header(3), &heartbeat(), &mut buf);
        encode(header(4), &heartbeat(), &mut buf);
        let mut out = Vec::new();
        assert_eq!(decode_datagram(&buf, &mut out), 0);
        assert_eq!(out.len(), 2);
        match &out[1] {
            Inbound::Message { header, message, .. } => {
                assert_eq!(header.system_id, 4);
                assert_eq!(**message, heartbeat());
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn garbage_and_corruption_are_dropped_without_panicking() {
        let mut out = Vec::new();
        assert!(decode_datagram(&[0xFD, 9, 0, 0, 1, 2, 3], &mut out) > 0);
        assert!(out.is_empty());
        let mut buf = Vec::new();
        encode(header(1), &heartbeat(), &mut buf);
        let last = buf.len() - 1;
        buf[last] ^= 0xFF; // bad CRC
        decode_datagram(&buf, &mut out);
        assert!(out.is_empty());
        // Every truncation and every single-byte corruption of a frame is survivable.
        let mut good = Vec::new();
        encode(header(1), &heartbeat(), &mut good);
        for n in 0..good.len() {
            decode_datagram(&good[..n], &mut out);
            let mut bad = good.clone();
            bad[n] = bad[n].wrapping_add(1);
            decode_datagram(&bad, &mut out);
        }
    }

    #[test]
    fn a_stray_start_byte_does_not_hide_the_frames_after_it() {
        // 0xFD announcing a 200-byte payload that the datagram does not have, then a frame.
        let mut buf = vec![0xFD, 200, 0, 0, 9];
        encode(header(2), &heartbeat(), &mut buf);
        let mut out = Vec::new();
        let dropped = decode_datagram(&buf, &mut out);
        assert_eq!(out.len(), 1, "the heartbeat behind the garbage is read");
        assert_eq!(dropped, 1, "one stretch of garbage");
    }

    #[test]
    fn a_stray_start_byte_whose_length_covers_frames_swallows_none_of_them() {
        // 0xFD announcing a 13-byte payload (25 bytes in all), which covers the first heartbeat
        // behind it: every heartbeat is still found, each with exactly its own bytes.
        let mut frames = Vec::new();
        for sys in 1..=4 {
            let mut f = Vec::new();
            encode(header(sys), &heartbeat(), &mut f);
            frames.push(f);
        }
        let mut buf = vec![0xFD, 13, 0];
        for f in &frames {
            buf.extend_from_slice(f);
        }
        let mut seen = Vec::new();
        let skipped = for_each_frame(&buf, |bytes, raw| seen.push((raw.system_id(), bytes.to_vec())));
        let ids: Vec<u32> = seen.iter().map(|(id, _)| *id).collect();
        assert_eq!(ids, [1, 2, 3, 4], "every frame found");
        for ((_, bytes), f) in seen.iter().zip(&frames) {
            assert_eq!(bytes, f, "each with its own bytes, no junk prefix");
        }
        assert_eq!(skipped, 1);
    }

    #[test]
    fn unknown_commands_are_recognised_and_acknowledged_by_hand() {
        // A COMMAND_LONG with command 31999, which the common dialect does not define.
        let cmd = COMMAND_LONG_DATA {
            param1: 1.0,
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            target_system: 2,
            target_component: 1,
            ..COMMAND_LONG_DATA::default()
        };
        let mut buf = Vec::new();
        encode(header(255), &MavMessage::COMMAND_LONG(cmd), &mut buf);
        // Patch the command number in the payload (offset 10 + 28) and fix the CRC.
        let at = 10 + 28;
        buf[at..at + 2].copy_from_slice(&31999u16.to_le_bytes());
        let len = buf.len();
        let crc = mavlink::calculate_crc(&buf[1..len - 2], MavMessage::extra_crc(COMMAND_LONG_ID));
        buf[len - 2..].copy_from_slice(&crc.to_le_bytes());
        let mut out = Vec::new();
        decode_datagram(&buf, &mut out);
        assert_eq!(
            out,
            vec![Inbound::UnknownCommand {
                header: header(255),
                command: 31999,
                target_system: 2,
                target_component: 1
            }]
        );
        let mut ack = Vec::new();
        encode_command_ack_raw(header(2), 31999, MavResult::MAV_RESULT_UNSUPPORTED as u8, &mut ack);
        let mut back = Vec::new();
        assert_eq!(decode_datagram(&ack, &mut back), 0);
        // The common dialect cannot name command 31999 either: the ACK is heard leniently,
        // with the number beside it and a stand-in in the message.
        match back.as_slice() {
            [Inbound::Message { message, unknown, .. }] => {
                assert!(
                    matches!(**message, MavMessage::COMMAND_ACK(ref a) if a.result == MavResult::MAV_RESULT_UNSUPPORTED)
                );
                assert_eq!(raw_of(unknown, "MavCmd"), Some(31999));
            }
            other => panic!("{other:?}"),
        }
        let mut reader = MavlinkReader::new(&ack[..]);
        let raw = reader.read_any_raw_message::<MavMessage>();
        assert!(raw.is_ok_and(|r| r.message_id() == COMMAND_ACK_ID && r.payload()[2] == 3));
    }
}
