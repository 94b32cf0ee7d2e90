//! A `.tlog` writer: the raw MAVLink traffic of a flight, in the format QGroundControl,
//! MAVProxy and pymavlink (`mavutil.mavlink_connection("x.tlog")`, `mavlogdump.py`) read.
//!
//! A `.tlog` is nothing but records back to back: an 8-byte big-endian timestamp in
//! microseconds since the Unix epoch, then one MAVLink frame (v1 or v2, signed or not) exactly
//! as it was on the wire. There is no file header and no index, so a reader can only resync on
//! record boundaries it has parsed; one torn record in the middle would spoil everything after.
//!
//! The writer is shaped around that and around being killed without warning (a crashed
//! commander's log is the one you need most):
//!
//! - Every record reaches the buffered writer in a single `write_all` of timestamp and frame, so
//!   the file is always a prefix of the record stream: only the very last record can be torn,
//!   and pymavlink reads up to the last complete one. (pymavlink 2.4.50's `.tlog` reader raises
//!   instead if that torn record is the first of its message type in the file; cut such a log
//!   back to its last complete record before handing it over.)
//! - The buffer is flushed once more than [`FLUSH_INTERVAL_US`] of *caller* time has passed
//!   since the last flush. The writer reads no clock: the caller passes the time it stamps the
//!   record with, which keeps the writer deterministic and testable. While traffic flows a
//!   SIGKILL loses at most the last ~50 ms; on a link that goes quiet, call [`TlogWriter::flush`]
//!   from time to time, since nothing arrives to trigger it.
//! - [`TlogWriter::record_datagram`] takes a UDP payload as received: it may hold several
//!   frames, and anything that is not a complete, CRC-valid frame of the common dialect is left
//!   out, so every record in the file is one a reader can decode.

use std::io::{BufWriter, Write};
use std::path::Path;

use quadform_sim::link::codec::for_each_frame;

/// Flush the buffer when a record is stamped more than this after the last flush, µs.
pub const FLUSH_INTERVAL_US: u64 = 50_000;

/// Appends timestamped raw MAVLink frames to a `.tlog` stream.
#[derive(Debug)]
pub struct TlogWriter<W: Write> {
    inner: W,
    /// One record (timestamp + frame) is assembled here, then written at once.
    record: Vec<u8>,
    /// Caller time of the last flush, or of the first record before any flush.
    last_flush_us: Option<u64>,
}

impl TlogWriter<BufWriter<std::fs::File>> {
    /// Create (or truncate) the `.tlog` file at `path`.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        Ok(Self::new(BufWriter::new(std::fs::File::create(path)?)))
    }
}

impl<W: Write> TlogWriter<W> {
    /// Write records to `inner` (give it a `BufWriter` for a file: every record is one write).
    pub fn new(inner: W) -> Self {
        Self { inner, record: Vec::with_capacity(8 + MAX_FRAME_LEN), last_flush_us: None }
    }

    /// Append every complete MAVLink frame found in `datagram` (a UDP payload may hold several),
    /// each stamped `unix_us`. Bytes that are not a complete, CRC-valid frame are skipped.
    /// Returns the number of frames written.
    pub fn record_datagram(&mut self, unix_us: u64, datagram: &[u8]) -> std::io::Result<usize> {
        // The vehicle's own splitter: each candidate checked on its own, so a stray marker byte
        // whose length runs past the end of the datagram does not hide the frames after it.
        let mut frames = Vec::new();
        for_each_frame(datagram, |bytes, _| frames.push(bytes));
        for frame in &frames {
            self.record_frame(unix_us, frame)?;
        }
        Ok(frames.len())
    }

    /// Append one frame's raw bytes as they are.
    pub fn record_frame(&mut self, unix_us: u64, frame: &[u8]) -> std::io::Result<()> {
        self.record.clear();
        self.record.extend_from_slice(&unix_us.to_be_bytes());
        self.record.extend_from_slice(frame);
        self.inner.write_all(&self.record)?;
        match self.last_flush_us {
            None => self.last_flush_us = Some(unix_us),
            // abs_diff: a clock stepped back by more than the interval also flushes.
            Some(last) if unix_us.abs_diff(last) > FLUSH_INTERVAL_US => self.flush_at(unix_us)?,
            Some(_) => {}
        }
        Ok(())
    }

    /// Push everything recorded so far to the underlying writer.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }

    /// Flush, then hand back the underlying writer.
    pub fn into_inner(mut self) -> std::io::Result<W> {
        self.inner.flush()?;
        Ok(self.inner)
    }

    fn flush_at(&mut self, unix_us: u64) -> std::io::Result<()> {
        self.inner.flush()?;
        self.last_flush_us = Some(unix_us);
        Ok(())
    }
}

/// A .tlog read back: its records, and where (if anywhere) it stops being one.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct TlogRecords<'a> {
    /// Each complete record: its timestamp (µs since the Unix epoch) and its frame's bytes.
    pub records: Vec<(u64, &'a [u8])>,
    /// The byte at which the records stop, if they stop before the end, and why.
    pub stop: Option<(usize, TlogStop)>,
}

/// Why a .tlog's records stop before its end.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TlogStop {
    /// The last record is cut short (a writer that was killed, a copy that was cut).
    Torn,
    /// What follows is not a record: no MAVLink frame marker after a timestamp.
    NotARecord,
}

/// Split a .tlog's bytes into records (see the module's format): every complete one up to the
/// first torn or foreign one. Pure; the frames are not decoded.
pub fn read_records(bytes: &[u8]) -> TlogRecords<'_> {
    let mut out = TlogRecords::default();
    let mut at = 0;
    while at < bytes.len() {
        let rest = &bytes[at..];
        if rest.len() < 8 + 3 {
            out.stop = Some((at, TlogStop::Torn));
            break;
        }
        let mut stamp = [0u8; 8];
        stamp.copy_from_slice(&rest[..8]);
        let frame = &rest[8..];
        let len = match frame[0] {
            0xFD => 12 + usize::from(frame[1]) + if frame[2] & 1 == 1 { 13 } else { 0 },
            0xFE => 8 + usize::from(frame[1]),
            _ => {
                out.stop = Some((at, TlogStop::NotARecord));
                break;
            }
        };
        if len > frame.len() {
            out.stop = Some((at, TlogStop::Torn));
            break;
        }
        out.records.push((u64::from_be_bytes(stamp), &frame[..len]));
        at += 8 + len;
    }
    out
}

/// The longest frame: MAVLink 2, 10 header bytes, 255 payload, 2 CRC, 13 signature.
const MAX_FRAME_LEN: usize = 10 + 255 + 2 + 13;

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::*;
    use mavlink::MavHeader;
    use quadform_sim::link::codec::encode;

    fn header(sys: u32) -> MavHeader {
        MavHeader { system_id: sys, component_id: 1, sequence: 9 }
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

    fn attitude() -> MavMessage {
        MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: 1234,
            roll: 0.1,
            pitch: -0.2,
            yaw: 1.5,
            rollspeed: 0.01,
            pitchspeed: 0.02,
            yawspeed: 0.03,
        })
    }

    fn frame(sys: u32, message: &MavMessage) -> Vec<u8> {
        let mut buf = Vec::new();
        encode(header(sys), message, &mut buf);
        buf
    }

    /// Split a .tlog into (timestamp, frame) records, reading each frame's length from its
    /// header; panics on a torn or malformed record.
    fn parse(mut log: &[u8]) -> Vec<(u64, Vec<u8>)> {
        let mut out = Vec::new();
        while !log.is_empty() {
            assert!(log.len() >= 8 + 3, "torn record: {log:?}");
            let mut ts = [0u8; 8];
            ts.copy_from_slice(&log[..8]);
            let f = &log[8..];
            let len = match f[0] {
                0xFE => 6 + usize::from(f[1]) + 2,
                0xFD => 10 + usize::from(f[1]) + 2 + if f[2] & 0x01 != 0 { 13 } else { 0 },
                other => panic!("record does not start with a MAVLink marker: {other:#x}"),
            };
            assert!(f.len() >= len, "torn frame");
            out.push((u64::from_be_bytes(ts), f[..len].to_vec()));
            log = &f[len..];
        }
        out
    }

    #[test]
    fn records_read_back_up_to_a_torn_or_foreign_one() {
        let mut w = TlogWriter::new(Vec::new());
        for k in 0..3u64 {
            w.record_frame(1_000 + k, &frame(1, &heartbeat())).unwrap_or_else(|e| panic!("{e}"));
        }
        let log = w.into_inner().unwrap_or_else(|e| panic!("{e}"));
        let whole = read_records(&log);
        assert_eq!(whole.records.len(), 3);
        assert_eq!(whole.stop, None);
        assert_eq!(whole.records[2].0, 1_002);
        let cut = read_records(&log[..log.len() - 4]);
        assert_eq!(cut.records.len(), 2);
        assert_eq!(cut.stop, Some((2 * log.len() / 3, TlogStop::Torn)));
        let mut foreign = log.clone();
        foreign.extend_from_slice(b"plain text, not a record");
        assert_eq!(read_records(&foreign).stop.map(|(_, why)| why), Some(TlogStop::NotARecord));
        assert!(read_records(b"hello, this is not a log at all").records.is_empty());
    }

    #[test]
    fn datagrams_with_garbage_round_trip() {
        let (a, b, c) = (frame(1, &heartbeat()), frame(2, &attitude()), frame(3, &heartbeat()));
        // Garbage first, including a v2 marker whose length runs past the datagram's end,
        // then two frames, garbage between them and a truncated frame at the end.
        let mut datagram = vec![0x00, 0xFD, 0xFF, 0x00, 0x13, 0x37];
        datagram.extend_from_slice(&a);
        datagram.extend_from_slice(&[0xFE, 0x03, 0xAA]);
        datagram.extend_from_slice(&b);
        datagram.extend_from_slice(&c[..c.len() - 1]);
        let mut w = TlogWriter::new(Vec::new());
        assert_eq!(w.record_datagram(1_700_000_000_000_001, &datagram).ok(), Some(2));
        assert_eq!(w.record_datagram(1_700_000_000_000_002, &c).ok(), Some(1));
        assert_eq!(w.record_datagram(1_700_000_000_000_003, &[0xFD, 0x09, 0, 0]).ok(), Some(0));
        w.record_frame(1_700_000_000_000_004, &a).ok();
        let log = w.into_inner().ok().unwrap_or_default();
        let records = parse(&log);
        assert_eq!(
            records,
            vec![
                (1_700_000_000_000_001, a.clone()),
                (1_700_000_000_000_001, b),
                (1_700_000_000_000_002, c),
                (1_700_000_000_000_004, a),
            ]
        );
    }

    #[test]
    fn v1_and_bad_crc_frames() {
        let mut v1 = Vec::new();
        assert!(mavlink::write_v1_msg(&mut v1, MavHeader { system_id: 5, component_id: 1, sequence: 0 }, &heartbeat())
            .is_ok());
        let mut bad = frame(1, &heartbeat());
        let last = bad.len() - 1;
        bad[last] ^= 0xFF;
        let mut datagram = bad.clone();
        datagram.extend_from_slice(&v1);
        let mut w = TlogWriter::new(Vec::new());
        assert_eq!(w.record_datagram(7, &datagram).ok(), Some(1));
        let log = w.into_inner().ok().unwrap_or_default();
        assert_eq!(parse(&log), vec![(7, v1)]);
    }

    /// Swallows what is written and counts flushes.
    #[derive(Default)]
    struct Probe {
        flushes: usize,
    }

    impl Write for Probe {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            self.flushes += 1;
            Ok(())
        }
    }

    #[test]
    fn flushes_when_caller_time_passes_the_interval() {
        let f = frame(1, &heartbeat());
        let mut w = TlogWriter::new(Probe::default());
        let t0 = 1_700_000_000_000_000;
        for dt in [0, 10_000, 50_000] {
            assert!(w.record_frame(t0 + dt, &f).is_ok());
        }
        assert_eq!(w.inner.flushes, 0);
        assert!(w.record_frame(t0 + 50_001, &f).is_ok());
        assert_eq!(w.inner.flushes, 1);
        assert!(w.record_frame(t0 + 90_000, &f).is_ok());
        assert_eq!(w.inner.flushes, 1);
        assert!(w.record_frame(t0 + 100_002, &f).is_ok());
        assert_eq!(w.inner.flushes, 2);
        // A clock stepped far back flushes too, and restarts the window there.
        assert!(w.record_frame(t0, &f).is_ok());
        assert_eq!(w.inner.flushes, 3);
    }

    #[test]
    fn every_record_is_one_write() {
        /// Fails the test if a write is not exactly one whole record.
        struct Strict(Vec<usize>);
        impl Write for Strict {
            fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
                self.0.push(buf.len());
                Ok(buf.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let (a, b) = (frame(1, &heartbeat()), frame(2, &attitude()));
        let mut datagram = a.clone();
        datagram.extend_from_slice(&b);
        let mut w = TlogWriter::new(Strict(Vec::new()));
        assert_eq!(w.record_datagram(1, &datagram).ok(), Some(2));
        assert_eq!(w.inner.0, vec![8 + a.len(), 8 + b.len()]);
    }
}
