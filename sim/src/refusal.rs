//! Links whose default remote refuses: nobody listens at the port a vehicle streams to (no
//! ground station on 14550, no offboard program on 14540), so the streams go quiet except for
//! the heartbeat, until someone is there.
//!
//! A simulator's vehicles stream to their default remotes whether or not anyone listens, as
//! PX4 and ArduPilot do. Over loopback every datagram to a closed port costs the kernel an ICMP
//! port-unreachable as well as the send (loopback ICMP is not rate-limited), and at 1,000
//! vehicles those streams were a third of the simulator's sends and most of its system time
//! (docs/performance.md). What it does, per link (vehicle and offboard or ground-station):
//! - **finding out:** each socket asks for the kernel's ICMP errors (`IP_RECVERR`). An error
//!   for the default remote (read from the socket's error queue, which names the destination)
//!   makes the link *quiet* for [`QUIET_HOLD`];
//! - **starting quiet:** every link starts so, until its first heartbeat (sent at once) is
//!   answered or its remote greets it; a listened link so streams from its first milliseconds;
//! - **quiet:** its streamed frames to the default remote are withheld, except a datagram that
//!   holds a HEARTBEAT: the 1 Hz heartbeat is the probe. Replies, and anything to another peer,
//!   always go out. A heartbeat that is not refused, or any datagram that arrives *from* the
//!   default remote (a ground station greets the vehicle), ends the quiet at once: a client
//!   that starts listening sees heartbeats straight away and the full streams within a second;
//! - the socket's error queue is emptied every [`SWEEP_EVERY`] (and on every refused send), so
//!   it never takes the receive buffer's room.
//!
//! This is the shell's business (sockets, clocks); the vehicles' MAVLink nodes know nothing of
//! it. On other systems than Linux nothing is ever quiet.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How long a refusal keeps a link quiet without another (a heartbeat refused once a second
/// keeps it so).
pub const QUIET_HOLD: Duration = Duration::from_millis(2500);
/// How often every socket's error queue is read.
pub const SWEEP_EVERY: Duration = Duration::from_millis(500);

/// Ask the kernel to report ICMP errors on `socket` (false: it cannot, and the link is never
/// quiet).
pub fn report_refusals(socket: &UdpSocket) -> bool {
    imp::report_refusals(socket)
}

/// Empty `socket`'s error queue; `refused` is called with the destination of each error.
pub fn drain(socket: &UdpSocket, refused: impl FnMut(SocketAddr)) {
    imp::drain(socket, refused)
}

/// Whether a datagram (frames packed back to back) holds a HEARTBEAT (message id 0).
pub fn has_heartbeat(bytes: &[u8]) -> bool {
    let mut at = 0;
    while at + 2 <= bytes.len() {
        let (len, id) = match bytes[at] {
            0xFD => {
                let signed = bytes.get(at + 2).is_some_and(|f| f & 1 == 1);
                let id = bytes.get(at + 7..at + 10).map(|b| u32::from_le_bytes([b[0], b[1], b[2], 0]));
                (12 + usize::from(bytes[at + 1]) + if signed { 13 } else { 0 }, id)
            }
            0xFE => (8 + usize::from(bytes[at + 1]), bytes.get(at + 5).map(|&b| u32::from(b))),
            _ => return false,
        };
        if id == Some(0) {
            return true;
        }
        at += len;
    }
    false
}

/// Every link's quiet state: link `k` is vehicle `k / 2`'s offboard (`k` even) or
/// ground-station link.
pub struct Quiet {
    until: Vec<Option<Instant>>,
    heard: Arc<Vec<AtomicBool>>,
    capable: Vec<bool>,
    last_sweep: Instant,
}

impl Quiet {
    /// `links` links, of which those `capable[k]` report refusals. A capable link starts quiet
    /// (for [`QUIET_HOLD`], unless its first heartbeat is answered or someone greets it first):
    /// a fleet's first second is its busiest, every stream at its default rate, and a thousand
    /// ground-station links' first datagrams to a closed port are not worth their cost.
    pub fn new(capable: Vec<bool>) -> Self {
        let heard = Arc::new((0..capable.len()).map(|_| AtomicBool::new(false)).collect());
        let now = Instant::now();
        let until = capable.iter().map(|&c| c.then_some(now + QUIET_HOLD)).collect();
        Self { until, heard, capable, last_sweep: now }
    }

    /// The flags a receiver sets when a datagram arrives from link `k`'s default remote.
    pub fn heard(&self) -> Arc<Vec<AtomicBool>> {
        self.heard.clone()
    }

    /// Link `k` is quiet at `now`.
    pub fn is_quiet(&mut self, k: usize, now: Instant) -> bool {
        let Some(until) = self.until.get(k).copied().flatten() else { return false };
        if now >= until || self.heard.get(k).is_some_and(|h| h.swap(false, Ordering::Relaxed)) {
            self.until[k] = None;
            return false;
        }
        true
    }

    /// Link `k`'s default remote refused at `now`.
    pub fn refused(&mut self, k: usize, now: Instant) {
        if let Some(u) = self.until.get_mut(k) {
            *u = Some(now + QUIET_HOLD);
            // A greeting older than the refusal says nothing about now.
            if let Some(h) = self.heard.get(k) {
                h.store(false, Ordering::Relaxed);
            }
        }
    }

    /// Link `k`'s probe went out and was not refused: someone listens.
    pub fn answered(&mut self, k: usize) {
        if let Some(u) = self.until.get_mut(k) {
            *u = None;
        }
    }

    /// Link `k` reports refusals.
    pub fn capable(&self, k: usize) -> bool {
        self.capable.get(k).copied().unwrap_or(false)
    }

    /// Whether the every-[`SWEEP_EVERY`] read of the error queues is due at `now` (and, if so,
    /// counts it as done).
    pub fn sweep_due(&mut self, now: Instant) -> bool {
        if now.duration_since(self.last_sweep) < SWEEP_EVERY {
            return false;
        }
        self.last_sweep = now;
        true
    }

    /// How many links are quiet at `now`.
    pub fn quiet_links(&mut self, now: Instant) -> usize {
        (0..self.until.len()).filter(|&k| self.is_quiet(k, now)).count()
    }
}

/// Read link `socket`'s errors into `quiet` (link `k`, default remote `default`): whether one
/// was for the default remote.
pub fn read_errors(quiet: &mut Quiet, k: usize, socket: &UdpSocket, default: SocketAddr, now: Instant) -> bool {
    let mut hit = false;
    drain(socket, |to| hit |= to == default);
    if hit {
        quiet.refused(k, now);
    }
    hit
}

#[cfg(target_os = "linux")]
mod imp {
    use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, SocketAddrV4, SocketAddrV6, UdpSocket};
    use std::os::fd::AsRawFd;

    pub fn report_refusals(socket: &UdpSocket) -> bool {
        let (level, name) = match socket.local_addr() {
            Ok(SocketAddr::V4(_)) => (libc::IPPROTO_IP, libc::IP_RECVERR),
            Ok(SocketAddr::V6(_)) => (libc::IPPROTO_IPV6, libc::IPV6_RECVERR),
            Err(_) => return false,
        };
        let on: libc::c_int = 1;
        // SAFETY: a valid socket descriptor, and a c_int option of the size given.
        let rc = unsafe {
            libc::setsockopt(
                socket.as_raw_fd(),
                level,
                name,
                (&on as *const libc::c_int).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
        rc == 0
    }

    pub fn drain(socket: &UdpSocket, mut refused: impl FnMut(SocketAddr)) {
        let fd = socket.as_raw_fd();
        // At most this many a call: the queue is bounded by the receive buffer anyway.
        for _ in 0..1024 {
            // SAFETY: all-zero is a valid sockaddr_storage and msghdr.
            let mut name: libc::sockaddr_storage = unsafe { std::mem::zeroed() };
            let mut control = [0u8; 512];
            let mut payload = [0u8; 64];
            let mut iov = libc::iovec { iov_base: payload.as_mut_ptr().cast(), iov_len: payload.len() };
            let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
            msg.msg_name = (&mut name as *mut libc::sockaddr_storage).cast();
            msg.msg_namelen = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
            msg.msg_iov = &mut iov;
            msg.msg_iovlen = 1;
            msg.msg_control = control.as_mut_ptr().cast();
            msg.msg_controllen = control.len() as _;
            // SAFETY: every pointer in `msg` points at a live buffer of the length given.
            let rc = unsafe { libc::recvmsg(fd, &mut msg, libc::MSG_ERRQUEUE | libc::MSG_DONTWAIT) };
            if rc < 0 {
                return;
            }
            if let Some(to) = address(&name) {
                refused(to);
            }
        }
    }

    /// The destination of an error: the queued datagram's original destination.
    fn address(name: &libc::sockaddr_storage) -> Option<SocketAddr> {
        match libc::c_int::from(name.ss_family) {
            libc::AF_INET => {
                // SAFETY: the family says this storage holds a sockaddr_in.
                let a = unsafe { &*(name as *const libc::sockaddr_storage).cast::<libc::sockaddr_in>() };
                let ip = Ipv4Addr::from(u32::from_be(a.sin_addr.s_addr));
                Some(SocketAddr::V4(SocketAddrV4::new(ip, u16::from_be(a.sin_port))))
            }
            libc::AF_INET6 => {
                // SAFETY: the family says this storage holds a sockaddr_in6.
                let a = unsafe { &*(name as *const libc::sockaddr_storage).cast::<libc::sockaddr_in6>() };
                let ip = Ipv6Addr::from(a.sin6_addr.s6_addr);
                Some(SocketAddr::V6(SocketAddrV6::new(ip, u16::from_be(a.sin6_port), a.sin6_flowinfo, a.sin6_scope_id)))
            }
            _ => None,
        }
    }
}

#[cfg(not(target_os = "linux"))]
mod imp {
    use std::net::{SocketAddr, UdpSocket};

    pub fn report_refusals(_socket: &UdpSocket) -> bool {
        false
    }

    pub fn drain(_socket: &UdpSocket, _refused: impl FnMut(SocketAddr)) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::codec::encode;
    use mavlink::dialects::common::{MavMessage, HEARTBEAT_DATA, TIMESYNC_DATA};
    use mavlink::MavHeader;

    fn frame(m: &MavMessage) -> Vec<u8> {
        let mut out = Vec::new();
        encode(MavHeader { system_id: 1, component_id: 1, sequence: 0 }, m, &mut out);
        out
    }

    #[test]
    fn a_heartbeat_is_found_among_packed_frames_and_nowhere_else() {
        let hb = frame(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        let ping = frame(&MavMessage::TIMESYNC(TIMESYNC_DATA::default()));
        assert!(has_heartbeat(&hb));
        assert!(!has_heartbeat(&ping));
        assert!(has_heartbeat(&[ping.clone(), ping.clone(), hb.clone()].concat()));
        assert!(!has_heartbeat(&[ping.clone(), ping.clone()].concat()));
        assert!(!has_heartbeat(&[]));
        assert!(!has_heartbeat(&[0xFD]));
        assert!(!has_heartbeat(&ping[..5]));
    }

    #[test]
    fn a_link_is_quiet_from_a_refusal_until_it_is_answered_greeted_or_the_hold_ends() {
        let mut q = Quiet::new(vec![true, true, false]);
        let t0 = Instant::now();
        assert!(q.is_quiet(0, t0), "a capable link starts quiet");
        assert!(!q.is_quiet(2, t0), "one that cannot report refusals never is");
        q.answered(0);
        q.answered(1);
        assert!(!q.is_quiet(0, t0));
        q.refused(0, t0);
        assert!(q.is_quiet(0, t0 + Duration::from_millis(10)));
        assert!(!q.is_quiet(1, t0), "only the refused link");
        assert!(!q.is_quiet(0, t0 + QUIET_HOLD), "the hold ends");
        q.refused(0, t0);
        q.answered(0);
        assert!(!q.is_quiet(0, t0));
        q.refused(0, t0);
        q.heard()[0].store(true, Ordering::Relaxed);
        assert!(!q.is_quiet(0, t0), "a greeting from the remote ends it");
        assert!(!q.is_quiet(7, t0), "no such link: never quiet");
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_datagram_to_a_closed_loopback_port_is_reported_by_its_destination() -> Result<(), String> {
        let s = UdpSocket::bind("127.0.0.1:0").map_err(|e| e.to_string())?;
        assert!(report_refusals(&s));
        // A port just bound and released: nobody listens there now.
        let closed = UdpSocket::bind("127.0.0.1:0").and_then(|c| c.local_addr()).map_err(|e| e.to_string())?;
        let open = UdpSocket::bind("127.0.0.1:0").map_err(|e| e.to_string())?;
        let open_at = open.local_addr().map_err(|e| e.to_string())?;
        let _ = s.send_to(b"x", open_at);
        let mut seen = Vec::new();
        drain(&s, |to| seen.push(to));
        assert!(seen.is_empty(), "a listened port is not refused: {seen:?}");
        let _ = s.send_to(b"x", closed);
        // Loopback answers at once, but give the kernel a moment on a loaded machine.
        for _ in 0..100 {
            drain(&s, |to| seen.push(to));
            if !seen.is_empty() {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(seen, vec![closed]);
        // The error was read: a send now goes out.
        s.send_to(b"y", open_at).map_err(|e| e.to_string())?;
        Ok(())
    }
}
