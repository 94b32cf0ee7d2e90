//! MAVLink FTP (FILE_TRANSFER_PROTOCOL) for a vehicle without files: every request is answered
//! at once, as PX4 answers it when the file is not there.
//!
//! Why: MAVProxy and QGroundControl first try to download the parameters as a file
//! (`@PARAM/param.pck`) and fall back to PARAM_REQUEST_LIST only when that fails. A vehicle
//! that ignores FTP makes them wait for their FTP timeout (11.7 s measured in MAVProxy); a NAK
//! makes them fall back at once. The answers are PX4's (src/modules/mavlink/mavlink_ftp.cpp,
//! `_process_request`): the request's payload with `seq_number + 1`, `opcode = NAK (129)`,
//! `req_opcode` the request's, `size = 1` and the error code in `data[0]`:
//! - OpenFileRO, CalcFileCRC32: FileNotFound (10) — PX4 turns `stat`'s ENOENT into it;
//! - ListDirectory(WithTime): EOF (6) — an empty directory;
//! - ReadFile, BurstReadFile, WriteFile, TerminateSession: InvalidSession (4) — none is open;
//! - CreateFile, OpenFileWO, RemoveFile, Rename, TruncateFile, Create/RemoveDirectory:
//!   FileProtected (9) — nothing may be written;
//! - an unknown opcode: UnknownCommand (7); a `size` above 239: InvalidDataSize (3).
//!
//! None and ResetSessions are ACKed (128) with `size = 0`. Pure, and total over any 251 bytes.

/// The FTP payload length (`FILE_TRANSFER_PROTOCOL.payload`).
pub const PAYLOAD_LEN: usize = 251;
/// Bytes of data after the 12-byte header.
pub const MAX_DATA_LEN: usize = PAYLOAD_LEN - 12;

/// FTP opcodes (mavlink.io/en/services/ftp.html, `Opcode`).
pub mod op {
    /// None.
    pub const NONE: u8 = 0;
    /// TerminateSession.
    pub const TERMINATE_SESSION: u8 = 1;
    /// ResetSessions.
    pub const RESET_SESSIONS: u8 = 2;
    /// ListDirectory.
    pub const LIST_DIRECTORY: u8 = 3;
    /// OpenFileRO.
    pub const OPEN_FILE_RO: u8 = 4;
    /// ReadFile.
    pub const READ_FILE: u8 = 5;
    /// CreateFile.
    pub const CREATE_FILE: u8 = 6;
    /// WriteFile.
    pub const WRITE_FILE: u8 = 7;
    /// RemoveFile.
    pub const REMOVE_FILE: u8 = 8;
    /// CreateDirectory.
    pub const CREATE_DIRECTORY: u8 = 9;
    /// RemoveDirectory.
    pub const REMOVE_DIRECTORY: u8 = 10;
    /// OpenFileWO.
    pub const OPEN_FILE_WO: u8 = 11;
    /// TruncateFile.
    pub const TRUNCATE_FILE: u8 = 12;
    /// Rename.
    pub const RENAME: u8 = 13;
    /// CalcFileCRC32.
    pub const CALC_FILE_CRC32: u8 = 14;
    /// BurstReadFile.
    pub const BURST_READ_FILE: u8 = 15;
    /// ListDirectoryWithTime (PX4).
    pub const LIST_DIRECTORY_WITH_TIME: u8 = 16;
    /// ACK.
    pub const ACK: u8 = 128;
    /// NAK.
    pub const NAK: u8 = 129;
}

/// FTP NAK error codes (`ErrorCode`).
pub mod err {
    /// InvalidDataSize.
    pub const INVALID_DATA_SIZE: u8 = 3;
    /// InvalidSession.
    pub const INVALID_SESSION: u8 = 4;
    /// EOF.
    pub const EOF: u8 = 6;
    /// UnknownCommand.
    pub const UNKNOWN_COMMAND: u8 = 7;
    /// FileProtected.
    pub const FILE_PROTECTED: u8 = 9;
    /// FileNotFound.
    pub const FILE_NOT_FOUND: u8 = 10;
}

/// The answer to the request `payload` (always one: FTP requests are never left unanswered).
pub fn answer(payload: &[u8; PAYLOAD_LEN]) -> [u8; PAYLOAD_LEN] {
    let opcode = payload[3];
    let size = payload[4] as usize;
    let error = if size > MAX_DATA_LEN {
        Some(err::INVALID_DATA_SIZE)
    } else {
        match opcode {
            op::NONE | op::RESET_SESSIONS => None,
            op::OPEN_FILE_RO | op::CALC_FILE_CRC32 => Some(err::FILE_NOT_FOUND),
            op::LIST_DIRECTORY | op::LIST_DIRECTORY_WITH_TIME => Some(err::EOF),
            op::READ_FILE | op::BURST_READ_FILE | op::WRITE_FILE | op::TERMINATE_SESSION => Some(err::INVALID_SESSION),
            op::CREATE_FILE
            | op::OPEN_FILE_WO
            | op::REMOVE_FILE
            | op::RENAME
            | op::TRUNCATE_FILE
            | op::CREATE_DIRECTORY
            | op::REMOVE_DIRECTORY => Some(err::FILE_PROTECTED),
            _ => Some(err::UNKNOWN_COMMAND),
        }
    };
    let mut out = *payload;
    let seq = u16::from_le_bytes([payload[0], payload[1]]).wrapping_add(1);
    out[0..2].copy_from_slice(&seq.to_le_bytes());
    out[5] = opcode;
    out[6] = 0;
    match error {
        None => {
            out[3] = op::ACK;
            out[4] = 0;
        }
        Some(e) => {
            out[3] = op::NAK;
            out[4] = 1;
            out[12] = e;
        }
    }
    // PX4 clears the data past `size` so the reply trims.
    let used = 12 + out[4] as usize;
    out[used..].fill(0);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(seq: u16, opcode: u8, path: &[u8]) -> [u8; PAYLOAD_LEN] {
        let mut p = [0u8; PAYLOAD_LEN];
        p[0..2].copy_from_slice(&seq.to_le_bytes());
        p[3] = opcode;
        p[4] = path.len() as u8;
        p[12..12 + path.len()].copy_from_slice(path);
        p
    }

    #[test]
    fn the_parameter_file_is_not_found() {
        let a = answer(&request(7, op::OPEN_FILE_RO, b"@PARAM/param.pck?withdefaults=1"));
        assert_eq!(u16::from_le_bytes([a[0], a[1]]), 8);
        assert_eq!((a[3], a[4], a[5], a[12]), (op::NAK, 1, op::OPEN_FILE_RO, err::FILE_NOT_FOUND));
        assert!(a[13..].iter().all(|&b| b == 0), "the path is not echoed");
    }

    #[test]
    fn every_request_gets_an_answer() {
        for opcode in 0..=255u8 {
            let a = answer(&request(u16::MAX, opcode, b"/"));
            assert_eq!(u16::from_le_bytes([a[0], a[1]]), 0, "sequence wraps");
            assert!(a[3] == op::ACK || a[3] == op::NAK);
            assert_eq!(a[5], opcode);
        }
        assert_eq!(answer(&request(0, op::RESET_SESSIONS, b""))[3], op::ACK);
        assert_eq!(answer(&request(0, op::TERMINATE_SESSION, b""))[12], err::INVALID_SESSION);
        assert_eq!(answer(&request(0, op::LIST_DIRECTORY, b"/"))[12], err::EOF);
        assert_eq!(answer(&request(0, 99, b""))[12], err::UNKNOWN_COMMAND);
        let mut big = request(0, op::OPEN_FILE_RO, b"x");
        big[4] = 240;
        assert_eq!(answer(&big)[12], err::INVALID_DATA_SIZE);
    }
}
