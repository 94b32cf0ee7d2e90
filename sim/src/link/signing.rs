//! MAVLink 2 message signing (<https://mavlink.io/en/guide/message_signing.html>), pure: the
//! key, signing a frame, and checking one — shared by the simulated vehicle and the commander.
//!
//! Sans-IO on purpose: every call takes the caller's timestamp (10 µs units since
//! 2015-01-01, [`timestamp_10us`]), so the vehicle signs on simulated time plus an epoch taken
//! once at start, the commander on the wall clock, and the tests on whatever they like. (The
//! mavlink crate's own `SigningData` reads `SystemTime` inside, which a simulation running at
//! ten times real time, or a replay test, cannot have.) It works on the bytes of one whole
//! frame, as [`super::codec::for_each_frame`] cuts them, so it sits between the splitter and the
//! decoder on the way in, and after the encoder on the way out, and the rest of the code does
//! not know it is there.
//!
//! The rules, as the spec gives them:
//! - outgoing: the `signed` incompatibility flag, the link id, a 48-bit timestamp that strictly
//!   increases on this signer (so in every stream), and the first 6 bytes of
//!   SHA-256(secret ‖ header ‖ payload ‖ CRC ‖ link id ‖ timestamp);
//! - incoming: an unsigned frame (MAVLink 1 included) or a wrong signature is refused; per
//!   stream (link id, system id, component id) the timestamp must strictly increase (a
//!   byte-for-byte replay is refused); a stream never seen whose timestamp is more than one
//!   minute behind this side's current timestamp is refused. This side's timestamp is the
//!   larger of its clock and the newest it accepted, and signing continues from it, as the spec
//!   asks of systems without a trustworthy clock.

use std::collections::HashMap;
use std::fmt;

use mavlink::dialects::common::MavMessage;
use mavlink::Message;
use sha2::{Digest, Sha256};

/// Bytes of a secret key.
pub const KEY_BYTES: usize = 32;
/// Bytes a signature block adds to a frame: link id (1), timestamp (6), signature (6).
pub const SIGNATURE_BLOCK_BYTES: usize = 13;
/// The `signed` bit of a MAVLink 2 frame's incompatibility flags.
pub const IFLAG_SIGNED: u8 = 0x01;
/// The MAVLink signing epoch, 2015-01-01T00:00:00Z, as Unix seconds.
pub const EPOCH_UNIX_S: u64 = 1_420_070_400;
/// Timestamp units per second (10 µs each).
pub const UNITS_PER_S: f64 = 100_000.0;
/// How far behind this side's timestamp a new stream may start: one minute, in 10 µs units.
pub const NEW_STREAM_WINDOW: u64 = 60 * 100_000;
/// The largest 48-bit timestamp.
pub const MAX_TIMESTAMP: u64 = (1 << 48) - 1;
/// How many streams a verifier remembers; a new one beyond that is refused (only holders of the
/// key can make streams, so this is a bound on memory, not a limit a real swarm meets).
pub const MAX_STREAMS: usize = 4096;

const HEADER_BYTES: usize = 10;
const CRC_BYTES: usize = 2;

/// The signing timestamp of `unix_s` seconds since 1970 (0 before 2015, capped at 48 bits).
pub fn timestamp_10us(unix_s: f64) -> u64 {
    let since = unix_s - EPOCH_UNIX_S as f64;
    if since.is_nan() || since <= 0.0 {
        0
    } else {
        ((since * UNITS_PER_S) as u64).min(MAX_TIMESTAMP)
    }
}

/// A 32-byte shared secret. Its `Debug` does not show it.
#[derive(Clone, PartialEq, Eq)]
pub struct SecretKey([u8; KEY_BYTES]);

impl fmt::Debug for SecretKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("SecretKey(…)")
    }
}

/// Why the contents of a key file are not a key.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum KeyError {
    /// Neither 32 raw bytes nor 64 hex digits.
    Length(usize),
    /// 64 characters, but not all hex digits: the first bad one and its position.
    NotHex {
        /// Zero-based position.
        at: usize,
        /// The byte found there.
        byte: u8,
    },
}

impl fmt::Display for KeyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            KeyError::Length(n) => write!(
                f,
                "holds {n} bytes; a signing key is exactly 32 raw bytes, or 64 hex digits (an optional newline after them); \
                 make one with: head -c 32 /dev/urandom > key"
            ),
            KeyError::NotHex { at, byte } => write!(
                f,
                "64 characters but not hex: byte {at} is {}; a signing key is exactly 32 raw bytes, or 64 hex digits",
                if byte.is_ascii_graphic() { format!("'{}'", *byte as char) } else { format!("0x{byte:02x}") }
            ),
        }
    }
}

impl SecretKey {
    /// The key itself.
    pub fn new(bytes: [u8; KEY_BYTES]) -> Self {
        Self(bytes)
    }

    /// A key file's contents: exactly 32 raw bytes, or 64 hex digits with an optional trailing
    /// newline (`\n` or `\r\n`). Anything else is refused.
    pub fn parse(contents: &[u8]) -> Result<Self, KeyError> {
        if let Ok(raw) = <[u8; KEY_BYTES]>::try_from(contents) {
            return Ok(Self(raw));
        }
        let text = contents
            .strip_suffix(b"\r\n")
            .or_else(|| contents.strip_suffix(b"\n"))
            .filter(|t| t.len() == 2 * KEY_BYTES)
            .unwrap_or(contents);
        if text.len() != 2 * KEY_BYTES {
            return Err(KeyError::Length(contents.len()));
        }
        let mut key = [0u8; KEY_BYTES];
        let digit = |at: usize| {
            let b = text[at];
            (b as char).to_digit(16).map(|d| d as u8).ok_or(KeyError::NotHex { at, byte: b })
        };
        for (i, k) in key.iter_mut().enumerate() {
            *k = digit(2 * i)? << 4 | digit(2 * i + 1)?;
        }
        Ok(Self(key))
    }

    /// The key's bytes (to hand to another library, e.g. pymavlink's `setup_signing`).
    pub fn bytes(&self) -> &[u8; KEY_BYTES] {
        &self.0
    }
}

/// The signature of a signed frame's `bytes` (header through timestamp), or None if `bytes` is
/// not long enough to be one.
pub fn signature(key: &SecretKey, frame: &[u8]) -> Option<[u8; 6]> {
    let payload_len = usize::from(*frame.get(1)?);
    let signed_end = HEADER_BYTES + payload_len + CRC_BYTES + 7;
    if frame.len() < signed_end + 6 {
        return None;
    }
    let mut h = Sha256::new();
    h.update(key.0);
    h.update(&frame[..signed_end]);
    let digest = h.finalize();
    let mut out = [0u8; 6];
    out.copy_from_slice(&digest[..6]);
    Some(out)
}

/// What a verifier made of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Signed with our key, and new in its stream.
    Accepted,
    /// Not signed (or MAVLink 1, which cannot be).
    Unsigned,
    /// Signed, but not with our key (or cut short, or altered).
    BadSignature,
    /// Its timestamp is not newer than the last one of its stream: a replay.
    Replay,
    /// A stream never seen, starting more than a minute in the past (or beyond what we keep).
    OldStream,
}

/// Counts of the frames a verifier refused, by kind.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Refusals {
    /// Unsigned frames.
    pub unsigned: u64,
    /// Wrong or damaged signatures.
    pub bad_signature: u64,
    /// Replays (a timestamp not newer than its stream's).
    pub replay: u64,
    /// New streams too far in the past.
    pub old_stream: u64,
}

impl Refusals {
    /// Count `verdict` (Accepted counts nowhere).
    pub fn count(&mut self, verdict: Verdict) {
        match verdict {
            Verdict::Accepted => {}
            Verdict::Unsigned => self.unsigned += 1,
            Verdict::BadSignature => self.bad_signature += 1,
            Verdict::Replay => self.replay += 1,
            Verdict::OldStream => self.old_stream += 1,
        }
    }

    /// Add `other`'s counts to these.
    pub fn add(&mut self, other: Refusals) {
        self.unsigned += other.unsigned;
        self.bad_signature += other.bad_signature;
        self.replay += other.replay;
        self.old_stream += other.old_stream;
    }

    /// All refusals.
    pub fn total(&self) -> u64 {
        self.unsigned + self.bad_signature + self.replay + self.old_stream
    }
}

/// When to warn about refusals: at most once a period, and only when there are new ones.
#[derive(Clone, Copy, Debug)]
pub struct RefusalLog {
    period_s: f64,
    warned: Refusals,
    warned_at_s: f64,
}

impl RefusalLog {
    /// Warn at most every `period_s`.
    pub fn new(period_s: f64) -> Self {
        Self { period_s, warned: Refusals::default(), warned_at_s: f64::NEG_INFINITY }
    }

    /// At `now_s`, with `refused` counted so far: the refusals to warn about (those since the
    /// last warning), if a warning is due.
    pub fn due(&mut self, now_s: f64, refused: Refusals) -> Option<Refusals> {
        if refused == self.warned || now_s - self.warned_at_s < self.period_s {
            return None;
        }
        let w = self.warned;
        let since = Refusals {
            unsigned: refused.unsigned.saturating_sub(w.unsigned),
            bad_signature: refused.bad_signature.saturating_sub(w.bad_signature),
            replay: refused.replay.saturating_sub(w.replay),
            old_stream: refused.old_stream.saturating_sub(w.old_stream),
        };
        self.warned = refused;
        self.warned_at_s = now_s;
        Some(since)
    }
}

impl fmt::Display for Refusals {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} unsigned, {} wrongly signed, {} replayed, {} from a stale new stream",
            self.unsigned, self.bad_signature, self.replay, self.old_stream
        )
    }
}

/// One side's signing state: its key, the link id it signs with, its timestamp, and the streams
/// it has accepted.
#[derive(Clone, Debug)]
pub struct Signing {
    key: SecretKey,
    link_id: u8,
    /// The newest timestamp this side has used or accepted.
    timestamp: u64,
    streams: HashMap<(u8, u32, u8), u64>,
}

impl Signing {
    /// Signing with `key`, its frames marked with `link_id`.
    pub fn new(key: SecretKey, link_id: u8) -> Self {
        Self { key, link_id, timestamp: 0, streams: HashMap::new() }
    }

    /// The key.
    pub fn key(&self) -> &SecretKey {
        &self.key
    }

    /// This side's current timestamp given its clock reads `now` (10 µs units since 2015).
    pub fn current(&self, now: u64) -> u64 {
        self.timestamp.max(now)
    }

    /// Sign the unsigned MAVLink 2 frame at `frame[start..]` (exactly one frame) in place, at
    /// `now`: sets the flag, recomputes the CRC, appends the signature block. Returns false and
    /// leaves `frame` as it was if that is not an unsigned MAVLink 2 frame.
    pub fn sign(&mut self, now: u64, frame: &mut Vec<u8>, start: usize) -> bool {
        self.sign_with_link(now, frame, start, self.link_id)
    }

    /// [`Signing::sign`] with another link id (one signer for several links).
    pub fn sign_with_link(&mut self, now: u64, frame: &mut Vec<u8>, start: usize, link_id: u8) -> bool {
        let Some(f) = frame.get(start..) else { return false };
        let [mavlink::MAV_STX_V2, len, 0, ..] = *f else { return false };
        let body_end = HEADER_BYTES + usize::from(len);
        if f.len() != body_end + CRC_BYTES {
            return false;
        }
        let id = u32::from_le_bytes([f[7], f[8], f[9], 0]);
        let timestamp = (self.timestamp + 1).max(now).min(MAX_TIMESTAMP);
        self.timestamp = timestamp;
        frame[start + 2] |= IFLAG_SIGNED;
        let crc = mavlink::calculate_crc(&frame[start + 1..start + body_end], MavMessage::extra_crc(id));
        frame[start + body_end..start + body_end + CRC_BYTES].copy_from_slice(&crc.to_le_bytes());
        frame.push(link_id);
        frame.extend_from_slice(&timestamp.to_le_bytes()[..6]);
        frame.extend_from_slice(&[0; 6]);
        let sig = signature(&self.key, &frame[start..]).unwrap_or([0; 6]);
        let end = frame.len();
        frame[end - 6..].copy_from_slice(&sig);
        true
    }

    /// Check one whole frame (as the splitter cut it) that arrived when this side's clock read
    /// `now`. An accepted frame advances its stream and this side's timestamp; a refused one
    /// changes nothing.
    pub fn verify(&mut self, now: u64, frame: &[u8]) -> Verdict {
        let [mavlink::MAV_STX_V2, len, flags, ..] = *frame else { return Verdict::Unsigned };
        if flags & IFLAG_SIGNED == 0 {
            return Verdict::Unsigned;
        }
        let at = HEADER_BYTES + usize::from(len) + CRC_BYTES;
        if frame.len() != at + SIGNATURE_BLOCK_BYTES {
            return Verdict::BadSignature;
        }
        let link_id = frame[at];
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&frame[at + 1..at + 7]);
        let timestamp = u64::from_le_bytes(ts);
        if signature(&self.key, frame).is_none_or(|s| s[..] != frame[at + 7..]) {
            return Verdict::BadSignature;
        }
        let stream = (link_id, u32::from(frame[5]), frame[6]);
        match self.streams.get(&stream) {
            Some(&last) if timestamp <= last => return Verdict::Replay,
            Some(_) => {}
            None => {
                if timestamp + NEW_STREAM_WINDOW < self.current(now) || self.streams.len() >= MAX_STREAMS {
                    return Verdict::OldStream;
                }
            }
        }
        self.streams.insert(stream, timestamp);
        self.timestamp = self.timestamp.max(timestamp);
        Verdict::Accepted
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::codec::encode;
    use mavlink::dialects::common::*;
    use mavlink::MavHeader;

    fn key(b: u8) -> SecretKey {
        SecretKey::new([b; KEY_BYTES])
    }

    fn arm(sequence: u8) -> Vec<u8> {
        let m = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: 1.0,
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            target_system: 1,
            target_component: 1,
            ..COMMAND_LONG_DATA::default()
        });
        let mut buf = Vec::new();
        encode(MavHeader { system_id: 255, component_id: 190, sequence }, &m, &mut buf);
        buf
    }

    fn signed(s: &mut Signing, now: u64, sequence: u8) -> Vec<u8> {
        let mut f = arm(sequence);
        assert!(s.sign(now, &mut f, 0));
        f
    }

    #[test]
    fn key_files_are_32_raw_bytes_or_64_hex_digits() {
        assert_eq!(SecretKey::parse(&[7; 32]), Ok(key(7)));
        let hex = "0a".repeat(32);
        assert_eq!(SecretKey::parse(hex.as_bytes()), Ok(key(10)));
        assert_eq!(SecretKey::parse(format!("{hex}\n").as_bytes()), Ok(key(10)));
        assert_eq!(SecretKey::parse(format!("{}\r\n", hex.to_uppercase()).as_bytes()), Ok(key(10)));
        assert_eq!(SecretKey::parse(&[7; 31]), Err(KeyError::Length(31)));
        assert_eq!(SecretKey::parse(&[7; 33]), Err(KeyError::Length(33)));
        assert_eq!(SecretKey::parse(b""), Err(KeyError::Length(0)));
        assert_eq!(SecretKey::parse(format!("{hex}\n\n").as_bytes()), Err(KeyError::Length(66)));
        let bad = format!("{}zz", "0a".repeat(31));
        assert_eq!(SecretKey::parse(bad.as_bytes()), Err(KeyError::NotHex { at: 62, byte: b'z' }));
        // 33 bytes whose last is a newline is not 32 raw bytes: refused, not silently cut.
        let mut raw = vec![1u8; 32];
        raw.push(b'\n');
        assert!(SecretKey::parse(&raw).is_err());
        assert!(!format!("{:?}", key(9)).contains('9'), "Debug hides the key");
    }

    #[test]
    fn refusal_warnings_come_at_most_once_a_period_with_what_is_new() {
        let mut log = RefusalLog::new(5.0);
        let mut r = Refusals::default();
        assert_eq!(log.due(0.0, r), None, "nothing refused, nothing to say");
        r.count(Verdict::Unsigned);
        assert_eq!(log.due(0.0, r), Some(Refusals { unsigned: 1, ..Refusals::default() }));
        r.count(Verdict::Replay);
        assert_eq!(log.due(4.9, r), None, "within the period");
        assert_eq!(log.due(5.0, r), Some(Refusals { replay: 1, ..Refusals::default() }), "only the new one");
        assert_eq!(r.to_string(), "1 unsigned, 0 wrongly signed, 1 replayed, 0 from a stale new stream");
    }

    #[test]
    fn timestamps_count_10_us_since_2015() {
        assert_eq!(timestamp_10us(EPOCH_UNIX_S as f64), 0);
        assert_eq!(timestamp_10us(EPOCH_UNIX_S as f64 + 1.5), 150_000);
        assert_eq!(timestamp_10us(0.0), 0);
        assert_eq!(timestamp_10us(f64::NAN), 0);
        assert_eq!(timestamp_10us(1e30), MAX_TIMESTAMP);
    }

    /// A vector made with pymavlink 2.4.50 (`signing.secret_key = bytes(range(32))`,
    /// `link_id = 3`, `timestamp = 123456789`, MAVLINK20, common dialect): COMMAND_LONG ARM to
    /// 1/1 from 255/190, sequence 0, `command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)`.
    const PYMAVLINK_SIGNED_ARM: &str = "fd20010000ffbe4c00000000803f0000000000000000000000000000000000000000000000009001010149d00315cd5b0700004c8962cf42a2";

    #[test]
    fn the_signature_matches_pymavlinks_and_mavlink_cores() {
        let k = SecretKey::new(core::array::from_fn(|i| i as u8));
        let mut s = Signing::new(k.clone(), 3);
        let f = signed(&mut s, 123_456_789, 0);
        let hex: String = f.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(hex, PYMAVLINK_SIGNED_ARM, "byte for byte what pymavlink signs");
        let mut rx = Signing::new(k.clone(), 0);
        assert_eq!(rx.verify(123_456_789, &f), Verdict::Accepted);
        // mavlink-core's own implementation over the same frame.
        let mut reader = mavlink::MavlinkReader::new(&f[..]);
        let raw = reader.read_any_raw_message::<MavMessage>();
        let Ok(mavlink::MAVLinkMessageRaw::V2(raw)) = raw else { panic!("not a MAVLink 2 frame") };
        assert_eq!(raw.signature_timestamp(), 123_456_789);
        assert_eq!(raw.signature_link_id(), 3);
        let mut theirs = [0u8; 6];
        raw.calculate_signature(k.bytes(), &mut theirs);
        assert_eq!(raw.signature_value(), theirs);
        assert!(raw.has_valid_crc::<MavMessage>(), "the CRC covers the signed flag");
    }

    #[test]
    fn a_signed_frame_is_accepted_once_and_its_replay_refused() {
        let mut tx = Signing::new(key(1), 0);
        let mut rx = Signing::new(key(1), 0);
        let f = signed(&mut tx, 1_000_000, 0);
        assert_eq!(rx.verify(1_000_000, &f), Verdict::Accepted);
        assert_eq!(rx.verify(1_000_000, &f), Verdict::Replay);
        // Newer is accepted, even at the same clock (the signer's timestamp strictly increases).
        let g = signed(&mut tx, 1_000_000, 1);
        assert_eq!(rx.verify(1_000_000, &g), Verdict::Accepted);
        assert_eq!(rx.verify(1_000_000, &f), Verdict::Replay, "an older one after a newer one");
        // A replay stays refused; the stream key is (link id, system, component).
        let mut other_link = Signing::new(key(1), 9);
        let h = signed(&mut other_link, 1_000_000, 0);
        assert_eq!(rx.verify(1_000_000, &h), Verdict::Accepted, "another link is another stream");
    }

    #[test]
    fn unsigned_wrong_key_and_damaged_frames_are_refused() {
        let mut rx = Signing::new(key(1), 0);
        assert_eq!(rx.verify(0, &arm(0)), Verdict::Unsigned);
        let mut wrong = Signing::new(key(2), 0);
        assert_eq!(rx.verify(0, &signed(&mut wrong, 10, 0)), Verdict::BadSignature);
        let mut tx = Signing::new(key(1), 0);
        let good = signed(&mut tx, 10, 0);
        // Every single-byte change and every truncation is refused, never a panic.
        for i in 0..good.len() {
            let mut bad = good.clone();
            bad[i] ^= 0x40;
            assert_ne!(rx.verify(10, &bad), Verdict::Accepted, "byte {i} changed");
            assert_ne!(rx.verify(10, &good[..i]), Verdict::Accepted, "cut to {i}");
        }
        assert_eq!(rx.verify(10, &good), Verdict::Accepted, "the refusals left no state");
        // MAVLink 1 cannot be signed.
        let v1 = [0xFE, 0, 0, 1, 1, 0, 0, 0];
        assert_eq!(rx.verify(10, &v1), Verdict::Unsigned);
    }

    #[test]
    fn a_new_stream_more_than_a_minute_old_is_refused() {
        let now = 100 * NEW_STREAM_WINDOW;
        let mut rx = Signing::new(key(1), 0);
        let mut old = Signing::new(key(1), 0);
        assert_eq!(rx.verify(now, &signed(&mut old, now - NEW_STREAM_WINDOW - 1, 0)), Verdict::OldStream);
        let mut recent = Signing::new(key(1), 0);
        assert_eq!(rx.verify(now, &signed(&mut recent, now - NEW_STREAM_WINDOW + 1, 0)), Verdict::Accepted);
        // "Now" is also the newest accepted timestamp, whatever the local clock says.
        let mut rx = Signing::new(key(1), 0);
        let mut ahead = Signing::new(key(1), 1);
        assert_eq!(rx.verify(0, &signed(&mut ahead, now, 0)), Verdict::Accepted);
        let mut behind = Signing::new(key(1), 2);
        assert_eq!(rx.verify(0, &signed(&mut behind, now - 2 * NEW_STREAM_WINDOW, 0)), Verdict::OldStream);
    }

    #[test]
    fn the_signers_timestamp_strictly_increases_and_follows_what_it_accepts() {
        let mut s = Signing::new(key(1), 0);
        let stamp = |f: &[u8]| {
            let at = f.len() - 12;
            let mut b = [0u8; 8];
            b[..6].copy_from_slice(&f[at..at + 6]);
            u64::from_le_bytes(b)
        };
        let a = stamp(&signed(&mut s, 500, 0));
        let b = stamp(&signed(&mut s, 400, 1)); // the clock went back: still increasing
        let c = stamp(&signed(&mut s, 500, 2));
        assert!(a == 500 && b == 501 && c == 502, "{a} {b} {c}");
        let mut peer = Signing::new(key(1), 1);
        assert_eq!(s.verify(0, &signed(&mut peer, 9_000, 0)), Verdict::Accepted);
        assert_eq!(stamp(&signed(&mut s, 600, 3)), 9_001, "continues after the newest accepted");
        // Only an unsigned MAVLink 2 frame is signed.
        let mut f = signed(&mut s, 0, 0);
        let before = f.clone();
        assert!(!s.sign(0, &mut f, 0));
        assert_eq!(f, before);
        let mut short = arm(0);
        short.pop();
        assert!(!s.sign(0, &mut short, 0));
    }
}
