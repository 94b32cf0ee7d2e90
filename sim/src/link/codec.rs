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
use mavlink::{MavHeader, MavlinkVersion, Message};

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
pub fn for_each_frame<'a>(bytes: &'a [u8], mut f: impl FnMut(&'a [u8], Frame<'a>)) -> u64 {
    let mut skipped = 0;
    let mut in_garbage = false;
    let mut at = 0;
    while at < bytes.len() {
        let rest = &bytes[at..];
        let frame = frame_len(rest).and_then(|len| rest.get(..len)).and_then(Frame::checked);
        match frame {
            Some(frame) => {
                in_garbage = false;
                f(frame.bytes, frame);
                at += frame.bytes.len();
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

/// One CRC-valid frame, borrowed from the datagram it arrived in: the header's fields and the
/// payload read in place.
///
/// **Why not rust-mavlink's reader.** `MavlinkReader` copies each frame into a 280-byte
/// `MAVLinkMessageRaw` (moved by value twice more on the way out) after a buffer of its own,
/// and its CRC (crc-any's generic digest) costs several times a plain table's. Every frame of
/// every datagram passes here, on both sides: at 1,000 vehicles a commander checks about
/// 2,700 frames a tick, and the reader was three quarters of decoding them
/// (docs/performance.md). The checks are the reader's, in its order: a MAVLink 1 or 2 marker,
/// incompatibility flags we can read ([`frame_len`]), the length the header announces, and the
/// CRC with the message's extra byte (a message the dialect does not know has extra byte 0, as
/// rust-mavlink's `StaticDialect` gives it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Frame<'a> {
    bytes: &'a [u8],
}

impl<'a> Frame<'a> {
    /// `bytes` as one whole frame (nothing after it), if its CRC holds.
    pub fn checked(bytes: &'a [u8]) -> Option<Self> {
        let len = frame_len(bytes)?;
        if len != bytes.len() {
            return None;
        }
        let frame = Frame { bytes };
        let crc_at = frame.payload_at() + frame.payload_len();
        let sent = u16::from_le_bytes([*bytes.get(crc_at)?, *bytes.get(crc_at + 1)?]);
        let id = frame.message_id();
        (x25_crc(&bytes[1..crc_at], MavMessage::extra_crc(id)) == sent).then_some(frame)
    }

    fn is_v1(&self) -> bool {
        self.bytes[0] == mavlink::MAV_STX
    }

    fn payload_at(&self) -> usize {
        if self.is_v1() {
            6
        } else {
            10
        }
    }

    fn payload_len(&self) -> usize {
        usize::from(self.bytes[1])
    }

    /// MAVLink 1 or 2.
    pub fn version(&self) -> MavlinkVersion {
        if self.is_v1() {
            MavlinkVersion::V1
        } else {
            MavlinkVersion::V2
        }
    }

    /// The frame's bytes, all of them (signature included).
    pub fn bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// The sender's system id.
    pub fn system_id(&self) -> u8 {
        self.bytes[if self.is_v1() { 3 } else { 5 }]
    }

    /// The sender's component id.
    pub fn component_id(&self) -> u8 {
        self.bytes[if self.is_v1() { 4 } else { 6 }]
    }

    /// The sender's sequence number.
    pub fn sequence(&self) -> u8 {
        self.bytes[if self.is_v1() { 2 } else { 4 }]
    }

    /// The message id (24 bits in MAVLink 2, 8 in MAVLink 1).
    pub fn message_id(&self) -> u32 {
        let b = self.bytes;
        if self.is_v1() {
            u32::from(b[5])
        } else {
            u32::from_le_bytes([b[7], b[8], b[9], 0])
        }
    }

    /// The payload as it arrived (MAVLink 2 cuts its trailing zeros).
    pub fn payload(&self) -> &'a [u8] {
        let at = self.payload_at();
        &self.bytes[at..at + self.payload_len()]
    }
}

/// The MAVLink checksum (CRC-16/MCRF4XX, "X.25") of `data` followed by `extra`, the same
/// number as `mavlink::calculate_crc`. Eight bytes a step ("slicing by 8": eight tables, the
/// k-th the effect of a byte followed by k zero bytes), so that the step's dependency on the
/// previous one is paid once per eight bytes instead of once per byte; the rest a byte at a
/// time.
pub fn x25_crc(data: &[u8], extra: u8) -> u16 {
    let t = &X25_TABLES;
    let byte = |crc: u16, b: u8| (crc >> 8) ^ t[0][usize::from((crc as u8) ^ b)];
    let mut crc: u16 = 0xFFFF;
    let mut chunks = data.chunks_exact(8);
    for c in &mut chunks {
        let lo = (crc as u8) ^ c[0];
        let hi = ((crc >> 8) as u8) ^ c[1];
        crc = t[7][usize::from(lo)]
            ^ t[6][usize::from(hi)]
            ^ t[5][usize::from(c[2])]
            ^ t[4][usize::from(c[3])]
            ^ t[3][usize::from(c[4])]
            ^ t[2][usize::from(c[5])]
            ^ t[1][usize::from(c[6])]
            ^ t[0][usize::from(c[7])];
    }
    let crc = chunks.remainder().iter().fold(crc, |crc, &b| byte(crc, b));
    byte(crc, extra)
}

/// The CRC-16/MCRF4XX tables (reflected polynomial 0x8408): `[0]` the byte-at-a-time table,
/// `[k]` a byte followed by `k` zero bytes.
const X25_TABLES: [[u16; 256]; 8] = {
    let mut t = [[0u16; 256]; 8];
    let mut i = 0;
    while i < 256 {
        let mut crc = i as u16;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 1 != 0 { (crc >> 1) ^ 0x8408 } else { crc >> 1 };
            bit += 1;
        }
        t[0][i] = crc;
        i += 1;
    }
    let mut k = 1;
    while k < 8 {
        let mut i = 0;
        while i < 256 {
            let prev = t[k - 1][i];
            t[k][i] = (prev >> 8) ^ t[0][(prev & 0xFF) as usize];
            i += 1;
        }
        k += 1;
    }
    t
};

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
        let header = MavHeader {
            system_id: u32::from(raw.system_id()),
            component_id: raw.component_id(),
            sequence: raw.sequence(),
        };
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

/// Append the MAVLink 2 frame of `message` from `header` to `buf`: the bytes
/// `mavlink::write_v2_msg` writes (its payload serialiser, trailing zeros cut), framed here
/// with the table CRC ([`x25_crc`]) and no 280-byte frame copied on the way (the vehicle
/// encodes every frame it streams, a commander every setpoint).
pub fn encode(header: MavHeader, message: &MavMessage, buf: &mut Vec<u8>) {
    if header.system_id > u32::from(u8::MAX) {
        // A 32-bit system id (rust-mavlink's header extension), which none of ours is.
        let _ = mavlink::write_v2_msg(buf, header, message);
        return;
    }
    let mut payload = [0u8; 255];
    let len = message.ser(MavlinkVersion::V2, &mut payload);
    encode_raw(MavlinkVersion::V2, header, message.message_id(), &payload[..len], 0, buf);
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
    let crc = x25_crc(&buf[start + 1..], MavMessage::extra_crc(id));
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
    fn encode_writes_what_rust_mavlink_writes() {
        // Every message of the dialect (default fields: the payload cut to one byte), and
        // non-trivial ones.
        let mut messages: Vec<MavMessage> =
            (0..=u32::from(u16::MAX)).filter_map(MavMessage::default_message_from_id).collect();
        assert!(messages.len() > 200, "{}", messages.len());
        messages.push(heartbeat());
        messages.push(MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms: 123_456,
            q1: 0.9,
            q2: -0.1,
            q3: 0.2,
            q4: 0.0,
            rollspeed: 1.5,
            ..Default::default()
        }));
        for m in &messages {
            for sys in [0, 1, 255] {
                let (mut ours, mut theirs) = (vec![9], vec![9]);
                encode(MavHeader { system_id: sys, component_id: 1, sequence: 200 }, m, &mut ours);
                let _ =
                    mavlink::write_v2_msg(&mut theirs, MavHeader { system_id: sys, component_id: 1, sequence: 200 }, m);
                assert_eq!(ours, theirs, "{}", m.message_name());
            }
        }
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
        let skipped = for_each_frame(&buf, |bytes, raw| seen.push((u32::from(raw.system_id()), bytes.to_vec())));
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
        let mut reader = mavlink::MavlinkReader::new(&ack[..]);
        let raw = reader.read_any_raw_message::<MavMessage>();
        assert!(raw.is_ok_and(|r| r.message_id() == COMMAND_ACK_ID && r.payload()[2] == 3));
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { cases: 3000, ..Default::default() })]

        /// The table CRC is rust-mavlink's, and a frame is found exactly when rust-mavlink's
        /// own reader finds it whole, with the same header fields and payload: random ids,
        /// payloads, versions and signatures, intact or with one byte flipped.
        #[test]
        fn frames_are_checked_as_the_reader_checks_them(
            v2 in proptest::bool::ANY,
            signed in proptest::bool::ANY,
            id in 0u32..400,
            seq in proptest::prelude::any::<u8>(),
            payload in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..=255),
            flip in proptest::option::of((0usize..300, 1u8..=255)),
        ) {
            let crc_data = payload.clone();
            proptest::prop_assert_eq!(
                x25_crc(&crc_data, 7),
                mavlink::calculate_crc(&crc_data, 7)
            );
            let version = if v2 { MavlinkVersion::V2 } else { MavlinkVersion::V1 };
            let signed = v2 && signed;
            let mut buf = Vec::new();
            let h = MavHeader { system_id: 3, component_id: 1, sequence: seq };
            encode_raw(version, h, id, &payload, u8::from(signed), &mut buf);
            if signed {
                buf.extend_from_slice(&[0x5A; 13]);
            }
            if let Some((at, x)) = flip {
                let at = at % buf.len();
                buf[at] ^= x;
            }
            let ours = Frame::checked(&buf);
            let theirs = mavlink::MavlinkReader::new(&buf[..])
                .read_any_raw_message::<MavMessage>()
                .ok()
                .filter(|raw| match raw {
                    mavlink::MAVLinkMessageRaw::V1(m) => m.raw_bytes() == &buf[..],
                    mavlink::MAVLinkMessageRaw::V2(m) => m.raw_bytes() == &buf[..],
                });
            proptest::prop_assert_eq!(ours.is_some(), theirs.is_some());
            if let (Some(f), Some(r)) = (ours, theirs) {
                proptest::prop_assert_eq!(u32::from(f.system_id()), r.system_id());
                proptest::prop_assert_eq!(f.component_id(), r.component_id());
                proptest::prop_assert_eq!(f.sequence(), r.sequence());
                proptest::prop_assert_eq!(f.message_id(), r.message_id());
                proptest::prop_assert_eq!(f.payload(), r.payload());
                proptest::prop_assert_eq!(f.version(), r.version());
            }
        }
    }
}
