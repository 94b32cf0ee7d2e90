//! The commander's links: UDP, TCP and serial connections, named by the connection strings of
//! MAVProxy, pymavlink and rust-mavlink (`udpin:0.0.0.0:14540`, `tcp:127.0.0.1:5760`,
//! `serial:/dev/ttyUSB0:57600`, …; docs/connections.md lists them).
//!
//! The flight loop of `quadform fly` runs on a fixed-rate tick and must never wait on a link, so
//! the links are shaped around that:
//! - **receiving** is one tokio task per link (mini-redis style: a task owns its connection). It
//!   hands what arrives to one `mpsc` channel as [`Received`], tagged with the [`Peer`] it came
//!   from, and the loop drains that channel at the start of each tick. Datagram links pass each
//!   datagram through as it is; stream links (TCP, serial) have no datagram boundaries, so their
//!   bytes are cut into whole MAVLink frames here (the same [`frame_len`] and CRC check as the
//!   vehicle's decoder), skipping garbage, with a buffer that never holds more than one frame;
//! - **sending** is [`Links::send`], a plain function: a UDP datagram goes straight to the
//!   socket (a tick's datagrams in `sendmmsg` batches, [`Links::send_all_wait`]); a stream frame
//!   goes into a bounded queue that the link's task writes out. If the OS buffer or the queue
//!   is full, the frame is dropped and counted ([`Links::dropped`]): a late setpoint is worth
//!   less than the next one;
//! - **a UDP socket is registered with the reactor for reading only** ([`UdpLink`]). Linux
//!   signals "writable" each time a sent datagram's buffer is freed, and a socket registered
//!   for writing too (as tokio's `UdpSocket` is) woke the reactor's thread once per datagram
//!   sent: at 1,000 vehicles, 50,000 wake-ups a second, and half the commander's send time
//!   (docs/performance.md). A send that finds the buffer full waits in short sleeps instead;
//! - **losing a connection** is not an error: a TCP link that is refused, or dropped by the
//!   other end, and a serial device that goes away, are retried every second (with a warning),
//!   while the vehicles' own failsafes deal with the silence. What cannot work at all (an address
//!   that cannot be bound, a serial device that cannot be opened at the start, a malformed
//!   string) is refused by [`Links::open`] or by parsing, with a message naming the bad part.
//!
//! A [`Peer`] is a link index plus, for `udpin`, the address a frame came from: that is where
//! replies go (several PX4 SITL instances can share one port). `udpout`, TCP and serial links have
//! one peer, known before anything is heard ([`Links::fixed_peer`]).

use std::fmt;
use std::io;
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, ToSocketAddrs};
use std::path::PathBuf;
use std::str::FromStr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use quadform_sim::link::codec::{frame_len, Frame};
use tokio::io::unix::AsyncFd;
use tokio::io::Interest;
use tokio::net::TcpStream;
use tokio::sync::mpsc;
use tokio::task::JoinHandle;

/// How long a stream link waits before it connects (or opens) again, s.
pub const RECONNECT_BACKOFF_S: f64 = 1.0;
/// How long a TCP connection attempt may take before it counts as failed, s.
pub const CONNECT_TIMEOUT_S: f64 = 5.0;
/// How many frames may wait for a stream link's writer before [`Links::send`] drops them.
pub const STREAM_QUEUE_FRAMES: usize = 256;
/// The serial rate when a connection string names none (a SiK telemetry radio's default).
pub const DEFAULT_BAUD: u32 = 57_600;
/// The serial rates a connection string may name.
pub const STANDARD_BAUDS: [u32; 22] = [
    1_200, 1_800, 2_400, 4_800, 9_600, 19_200, 38_400, 57_600, 115_200, 230_400, 460_800, 500_000, 576_000, 921_600,
    1_000_000, 1_152_000, 1_500_000, 2_000_000, 2_500_000, 3_000_000, 3_500_000, 4_000_000,
];
/// The longest MAVLink frame: a signed MAVLink 2 frame with a 255-byte payload.
pub const MAX_FRAME_BYTES: usize = 10 + 255 + 2 + 13;

const FORMS: &str = "udpin:HOST:PORT, udp:HOST:PORT, udpout:HOST:PORT, tcpout:HOST:PORT, tcp:HOST:PORT, \
                     serial:PATH[:BAUD] or PATH[,BAUD]";
const EXAMPLES: &str = "udpin:0.0.0.0:14540, tcp:127.0.0.1:5760, serial:/dev/ttyUSB0:57600";

/// One connection, parsed from a connection string.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Endpoint {
    /// `udpin:HOST:PORT` or `udp:HOST:PORT`: listen here; replies go to whoever sent.
    UdpIn(SocketAddr),
    /// `udpout:HOST:PORT`: send to this address from an ephemeral port, and hear its replies.
    UdpOut(SocketAddr),
    /// `tcpout:HOST:PORT` or `tcp:HOST:PORT`: connect as a client (`host:port`, a name allowed).
    TcpOut(String),
    /// `serial:PATH[:BAUD]` or `PATH[,BAUD]`: a serial device, raw 8N1.
    Serial {
        /// The device, e.g. /dev/ttyUSB0.
        path: PathBuf,
        /// Bits per second, one of [`STANDARD_BAUDS`].
        baud: u32,
    },
}

impl fmt::Display for Endpoint {
    /// The canonical connection string (it parses back to the same endpoint).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Endpoint::UdpIn(a) => write!(f, "udpin:{a}"),
            Endpoint::UdpOut(a) => write!(f, "udpout:{a}"),
            Endpoint::TcpOut(h) => write!(f, "tcpout:{h}"),
            Endpoint::Serial { path, baud } => write!(f, "serial:{}:{baud}", path.display()),
        }
    }
}

/// A host as written: a bracketed IPv6 address, or an IPv4 address or a name.
enum Host<'a> {
    V6(Ipv6Addr),
    Other(&'a str),
}

/// Split `HOST:PORT`; the error is the problem (empty when the form itself is wrong).
fn split_host_port(rest: &str) -> Result<(Host<'_>, u16), String> {
    let (host, port) = if let Some(inner) = rest.strip_prefix('[') {
        let Some((ip, port)) = inner.split_once("]:") else { return Err(String::new()) };
        let ip: Ipv6Addr = ip.parse().map_err(|_| format!("\"{ip}\" is not an IPv6 address; "))?;
        (Host::V6(ip), port)
    } else {
        let Some((host, port)) = rest.rsplit_once(':') else { return Err(String::new()) };
        if host.contains(':') {
            return Err("an IPv6 host goes in brackets, as [::1]; ".to_string());
        }
        if host.is_empty() {
            return Err("the host is missing; ".to_string());
        }
        if !host.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_')) {
            return Err(format!("\"{host}\" is not a host name or address; "));
        }
        (Host::Other(host), port)
    };
    if port.is_empty() || !port.chars().all(|c| c.is_ascii_digit()) {
        return Err(format!("\"{port}\" is not a port number; "));
    }
    match port.parse::<u32>() {
        Ok(0) => Err("port 0 is not allowed (a link needs a known port); ".to_string()),
        Ok(p) if p <= u32::from(u16::MAX) => Ok((host, p as u16)),
        _ => Err(format!("port {port} is out of range (1 to 65535); ")),
    }
}

fn parse_baud(baud: &str) -> Result<u32, String> {
    baud.parse::<u32>().ok().filter(|b| STANDARD_BAUDS.contains(b)).ok_or_else(|| {
        let rates: Vec<String> = STANDARD_BAUDS.iter().map(u32::to_string).collect();
        format!("baud \"{baud}\" is not a standard rate ({}); ", rates.join(", "))
    })
}

impl FromStr for Endpoint {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let text = s.trim();
        let bad =
            |problem: &str, form: &str, example: &str| format!("\"{s}\": {problem}expected {form}, e.g. {example}");
        // pymavlink's bare device: /dev/ttyUSB0 or /dev/ttyUSB0,921600.
        if text.starts_with('/') {
            let (path, baud) = match text.split_once(',') {
                Some((path, baud)) => {
                    (path, parse_baud(baud).map_err(|p| bad(&p, "PATH[,BAUD]", "/dev/ttyUSB0,57600"))?)
                }
                None => (text, DEFAULT_BAUD),
            };
            return Ok(Endpoint::Serial { path: PathBuf::from(path), baud });
        }
        let unknown = || format!("\"{s}\": not a connection string; expected one of {FORMS} (e.g. {EXAMPLES})");
        let Some((scheme, rest)) = text.split_once(':') else { return Err(unknown()) };
        let scheme = scheme.to_ascii_lowercase();
        match scheme.as_str() {
            "udpin" | "udp" | "udpout" => {
                let form = format!("{scheme}:HOST:PORT");
                let example = if scheme == "udpout" { "udpout:127.0.0.1:14580" } else { "udpin:0.0.0.0:14540" };
                let example = example.replacen("udpin", &scheme, 1);
                let (host, port) = split_host_port(rest).map_err(|p| bad(&p, &form, &example))?;
                let addr = match host {
                    Host::V6(ip) => SocketAddr::new(IpAddr::V6(ip), port),
                    Host::Other(h) => match h.parse::<Ipv4Addr>() {
                        Ok(ip) => SocketAddr::new(IpAddr::V4(ip), port),
                        Err(_) => (h, port)
                            .to_socket_addrs()
                            .map_err(|e| bad(&format!("cannot resolve \"{h}\" ({e}); "), &form, &example))?
                            .next()
                            .ok_or_else(|| bad(&format!("\"{h}\" has no address; "), &form, &example))?,
                    },
                };
                Ok(if scheme == "udpout" { Endpoint::UdpOut(addr) } else { Endpoint::UdpIn(addr) })
            }
            "tcpout" | "tcp" => {
                let form = format!("{scheme}:HOST:PORT");
                let example = format!("{scheme}:127.0.0.1:5760");
                let (host, port) = split_host_port(rest).map_err(|p| bad(&p, &form, &example))?;
                Ok(Endpoint::TcpOut(match host {
                    Host::V6(ip) => format!("[{ip}]:{port}"),
                    Host::Other(h) => format!("{h}:{port}"),
                }))
            }
            "serial" => {
                let (form, example) = ("serial:PATH[:BAUD]", "serial:/dev/ttyUSB0:57600");
                // A path may hold colons (/dev/serial/by-path/pci-0000:00:14.0-usb-0:2:1.0): the
                // baud is the last part only if it is all digits.
                let (path, baud) = match rest.rsplit_once(':') {
                    Some((path, baud)) if !baud.is_empty() && baud.chars().all(|c| c.is_ascii_digit()) => {
                        (path, parse_baud(baud).map_err(|p| bad(&p, form, example))?)
                    }
                    _ => (rest, DEFAULT_BAUD),
                };
                if path.is_empty() {
                    return Err(bad("the device is missing; ", form, example));
                }
                Ok(Endpoint::Serial { path: PathBuf::from(path), baud })
            }
            _ => Err(unknown()),
        }
    }
}

/// Where a frame came from / should go: the link, and for udpin the peer address.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Peer {
    /// The index of the link, in the order the endpoints were given to [`Links::open`].
    pub link: usize,
    /// For udpin, the address the frames came from (and replies go to); None otherwise.
    pub addr: Option<SocketAddr>,
}

/// A [`Peer`] and the MAVLink network its link belongs to (`fly --connect netK=URL`): what
/// the commander keys a vehicle by, with its system id.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct NetPeer {
    /// The network of the peer's link.
    pub network: u16,
    /// The link and address.
    pub peer: Peer,
}

/// What arrived on a link.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Received {
    /// Where it came from.
    pub peer: Peer,
    /// For datagram links one datagram; for stream links (tcp, serial) one whole MAVLink frame.
    pub bytes: Vec<u8>,
    /// When it arrived: the commander handles what arrived once per tick, and a message's age
    /// (and a TIMESYNC round trip) must not include that wait.
    pub at: std::time::Instant,
}

enum Link {
    UdpIn { socket: Arc<UdpLink> },
    UdpOut { socket: Arc<UdpLink>, to: SocketAddr },
    Stream { outbound: mpsc::Sender<Vec<u8>> },
}

/// Every link of a flight, open, each with its receive task.
pub struct Links {
    links: Vec<Link>,
    names: Vec<String>,
    dropped: Arc<AtomicU64>,
    tasks: Vec<JoinHandle<()>>,
}

impl Links {
    /// Open every endpoint (inside a tokio runtime, current_thread with io+time enabled); spawn
    /// one receive task per link that sends what arrives on `inbound`.
    ///
    /// Fails if a UDP address cannot be bound or a serial device cannot be opened; a TCP link
    /// that cannot connect yet is retried in the background.
    pub async fn open(endpoints: &[Endpoint], inbound: mpsc::UnboundedSender<Received>) -> Result<Links, String> {
        if endpoints.is_empty() {
            return Err("no connection to open".to_string());
        }
        let mut links =
            Links { links: Vec::new(), names: Vec::new(), dropped: Arc::new(AtomicU64::new(0)), tasks: Vec::new() };
        for (index, endpoint) in endpoints.iter().enumerate() {
            let (link, name, task) = match endpoint {
                Endpoint::UdpIn(addr) => {
                    let socket = UdpLink::bind(*addr).map_err(|e| {
                        format!("cannot listen on {endpoint}: {e} (is another commander or ground station on it?)")
                    })?;
                    let local = socket.local_addr().map_err(|e| format!("{endpoint}: {e}"))?;
                    let socket = Arc::new(socket);
                    let name = format!("udpin:{local}");
                    let task =
                        tokio::spawn(receive_datagrams(socket.clone(), index, true, name.clone(), inbound.clone()));
                    (Link::UdpIn { socket }, name, task)
                }
                Endpoint::UdpOut(to) => {
                    let any: SocketAddr = match to {
                        SocketAddr::V4(_) => (Ipv4Addr::UNSPECIFIED, 0).into(),
                        SocketAddr::V6(_) => (Ipv6Addr::UNSPECIFIED, 0).into(),
                    };
                    let socket =
                        UdpLink::bind(any).map_err(|e| format!("cannot open a UDP socket for {endpoint}: {e}"))?;
                    let socket = Arc::new(socket);
                    let name = endpoint.to_string();
                    let task =
                        tokio::spawn(receive_datagrams(socket.clone(), index, false, name.clone(), inbound.clone()));
                    (Link::UdpOut { socket, to: *to }, name, task)
                }
                Endpoint::TcpOut(host_port) => {
                    let (outbound, queue) = mpsc::channel(STREAM_QUEUE_FRAMES);
                    let name = endpoint.to_string();
                    let stream = StreamLink {
                        target: Target::Tcp(host_port.clone()),
                        name: name.clone(),
                        peer: Peer { link: index, addr: None },
                        inbound: inbound.clone(),
                        queue,
                        dropped: links.dropped.clone(),
                    };
                    (Link::Stream { outbound }, name, tokio::spawn(stream.run(None)))
                }
                Endpoint::Serial { path, baud } => {
                    let target = Target::Serial { path: path.clone(), baud: *baud };
                    let first = target.connect().await.map_err(|e| format!("cannot open {endpoint}: {e}"))?;
                    let (outbound, queue) = mpsc::channel(STREAM_QUEUE_FRAMES);
                    let name = endpoint.to_string();
                    let stream = StreamLink {
                        target,
                        name: name.clone(),
                        peer: Peer { link: index, addr: None },
                        inbound: inbound.clone(),
                        queue,
                        dropped: links.dropped.clone(),
                    };
                    (Link::Stream { outbound }, name, tokio::spawn(stream.run(Some(first))))
                }
            };
            links.links.push(link);
            links.names.push(name);
            links.tasks.push(task);
        }
        Ok(links)
    }

    /// Send one encoded frame to `peer`, without blocking or awaiting (drop and count when the
    /// OS buffer or the link's queue is full — a control loop never waits on a link). udpin
    /// with addr None: nothing to send to yet, so nothing is sent (and nothing counted).
    pub fn send(&self, peer: Peer, bytes: &[u8]) {
        let sent = match self.links.get(peer.link) {
            Some(Link::UdpIn { socket }) => match peer.addr {
                Some(to) => socket.try_send_to(bytes, to).is_ok(),
                None => return,
            },
            Some(Link::UdpOut { socket, to }) => socket.try_send_to(bytes, *to).is_ok(),
            Some(Link::Stream { outbound }) => outbound.try_send(bytes.to_vec()).is_ok(),
            None => false,
        };
        if !sent {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Send a tick's frames: frame `i` is `wire[spans[i].1]`, to `spans[i].0`, in order. Each run
    /// of frames on one UDP link goes in `sendmmsg` calls of up to [`SEND_BATCH`] datagrams: at
    /// 1,000 vehicles a tick is 1,000 datagrams, and one system call per datagram was most of
    /// the commander's time (docs/performance.md). A frame a full socket buffer refuses is waited
    /// for rather than dropped: a burst to hundreds of vehicles (every parameter request of a
    /// 255-vehicle swarm in one tick) overflows the OS buffer, and on loopback or a LAN it drains
    /// within microseconds. Stream links go through [`send`](Self::send): a full queue drops (a
    /// slow radio must not stall the tick).
    pub async fn send_all_wait(&self, spans: &[(Peer, std::ops::Range<usize>)], wire: &[u8]) {
        let mut at = 0;
        while at < spans.len() {
            let (peer, range) = &spans[at];
            let Some(Link::UdpIn { socket } | Link::UdpOut { socket, .. }) = self.links.get(peer.link) else {
                self.send(*peer, wire.get(range.clone()).unwrap_or_default());
                at += 1;
                continue;
            };
            // The run of frames on this link, up to SEND_BATCH, each with where it goes.
            let mut run = Vec::with_capacity(SEND_BATCH);
            let mut end = at;
            while end < spans.len() && run.len() < SEND_BATCH && spans[end].0.link == peer.link {
                let (p, r) = &spans[end];
                let to = match self.links.get(p.link) {
                    Some(Link::UdpOut { to, .. }) => Some(*to),
                    _ => p.addr,
                };
                if let (Some(to), Some(bytes)) = (to, wire.get(r.clone())) {
                    run.push((to, bytes));
                }
                end += 1;
            }
            let mut sent = 0;
            while sent < run.len() {
                match send_many(socket.socket(), &run[sent..]) {
                    Ok(n) => sent += n.max(1),
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                        let (to, bytes) = run[sent];
                        if !udp_send_wait(socket, bytes, to).await {
                            self.dropped.fetch_add(1, Ordering::Relaxed);
                        }
                        sent += 1;
                    }
                    Err(_) => {
                        // The first datagram was refused (as sendto would have): drop it, go on.
                        self.dropped.fetch_add(1, Ordering::Relaxed);
                        sent += 1;
                    }
                }
            }
            at = end;
        }
    }

    /// For udpout/tcp/serial: the one peer of link `link` (so the shell can send heartbeats
    /// before anything was heard). None for udpin (its peers are whoever sends) and for an index
    /// past the last link.
    pub fn fixed_peer(&self, link: usize) -> Option<Peer> {
        match self.links.get(link)? {
            Link::UdpIn { .. } => None,
            Link::UdpOut { .. } | Link::Stream { .. } => Some(Peer { link, addr: None }),
        }
    }

    /// The link as a connection string, for status and errors: "udpin:127.0.0.1:14540" (for
    /// udpin the address actually bound).
    pub fn describe(&self, link: usize) -> String {
        self.names.get(link).cloned().unwrap_or_else(|| format!("link {link} (no such link)"))
    }

    /// How many frames [`Links::send`] could not hand over (OS buffer or queue full, link
    /// down, no such link) since the links were opened.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

impl Drop for Links {
    /// Stop every link's task (closing its socket, connection or device).
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

/// A UDP socket, non-blocking, registered with the tokio reactor for reading only (the module
/// documentation says why). Sends are plain non-blocking system calls.
pub struct UdpLink {
    fd: AsyncFd<std::net::UdpSocket>,
}

impl UdpLink {
    /// Bind `addr`, with the wide receive buffer ([`RECEIVE_BUFFER_BYTES`]). Inside a tokio
    /// runtime with IO enabled.
    pub fn bind(addr: SocketAddr) -> io::Result<UdpLink> {
        let socket = std::net::UdpSocket::bind(addr)?;
        socket.set_nonblocking(true)?;
        widen_receive_buffer(&socket);
        // SAFETY: a std UdpSocket owns its descriptor, keeps it open until it is dropped (with
        // the AsyncFd that now owns it) and always returns the same one from `as_raw_fd`.
        let fd = unsafe { AsyncFd::register_with_interest(socket, Interest::READABLE) }.map_err(io::Error::from)?;
        Ok(UdpLink { fd })
    }

    /// The socket, for sending and for its address.
    pub fn socket(&self) -> &std::net::UdpSocket {
        self.fd.get_ref()
    }

    /// The address bound.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket().local_addr()
    }

    /// Send one datagram now, or fail (`WouldBlock` when the buffer is full).
    pub fn try_send_to(&self, bytes: &[u8], to: SocketAddr) -> io::Result<usize> {
        self.socket().send_to(bytes, to)
    }

    /// The next datagram and where it came from.
    pub async fn recv_from(&self, buf: &mut [u8]) -> io::Result<(usize, SocketAddr)> {
        loop {
            let mut ready = self.fd.readable().await?;
            match ready.try_io(|s| s.get_ref().recv_from(buf)) {
                Ok(result) => return result,
                Err(_would_block) => continue,
            }
        }
    }
}

/// How many times, [`SEND_RETRY_S`] apart, a send to a full socket buffer is tried again.
const SEND_RETRIES: u32 = 50;
/// The pause between those tries, s.
const SEND_RETRY_S: f64 = 0.000_2;

/// Send one datagram, waiting for room in the socket's buffer if it is full (in short sleeps,
/// up to about 50 ms: on loopback or a LAN a full buffer drains within microseconds).
async fn udp_send_wait(socket: &UdpLink, bytes: &[u8], to: SocketAddr) -> bool {
    for _ in 0..SEND_RETRIES {
        match socket.try_send_to(bytes, to) {
            Ok(_) => return true,
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                tokio::time::sleep(Duration::from_secs_f64(SEND_RETRY_S)).await;
            }
            Err(_) => return false,
        }
    }
    false
}

/// The most datagrams one `sendmmsg` call sends ([`Links::send_all_wait`]).
pub const SEND_BATCH: usize = 64;

/// One `sendmmsg(2)` of `datagrams` (each to its own address) on `socket`: how many went (at
/// least one), or the error of the first.
fn send_many(socket: &std::net::UdpSocket, datagrams: &[(SocketAddr, &[u8])]) -> io::Result<usize> {
    use std::os::fd::AsRawFd;
    let n = datagrams.len().min(SEND_BATCH);
    let mut names: Vec<(libc::sockaddr_storage, libc::socklen_t)> =
        datagrams[..n].iter().map(|(to, _)| socket_address(to)).collect();
    let mut iovecs: Vec<libc::iovec> = datagrams[..n]
        .iter()
        .map(|(_, bytes)| libc::iovec { iov_base: bytes.as_ptr() as *mut libc::c_void, iov_len: bytes.len() })
        .collect();
    let mut headers: Vec<libc::mmsghdr> = names
        .iter_mut()
        .zip(iovecs.iter_mut())
        .map(|((name, len), iov)| {
            // SAFETY: an all-zero msghdr is a valid empty one (no control data, no flags).
            let mut h: libc::mmsghdr = unsafe { std::mem::zeroed() };
            h.msg_hdr.msg_name = (name as *mut libc::sockaddr_storage).cast();
            h.msg_hdr.msg_namelen = *len;
            h.msg_hdr.msg_iov = iov;
            h.msg_hdr.msg_iovlen = 1;
            h
        })
        .collect();
    // SAFETY: `headers` holds `n` initialised mmsghdr, each pointing at an address and an iovec
    // that live until this function returns, and each iovec at bytes borrowed for as long; the
    // descriptor is the socket's own.
    let rc = unsafe { libc::sendmmsg(socket.as_raw_fd(), headers.as_mut_ptr(), n as libc::c_uint, libc::MSG_DONTWAIT) };
    if rc < 0 {
        Err(io::Error::last_os_error())
    } else {
        Ok(rc as usize)
    }
}

/// `to` as a C socket address and its length.
fn socket_address(to: &SocketAddr) -> (libc::sockaddr_storage, libc::socklen_t) {
    // SAFETY: sockaddr_storage is plain data; all zeroes is a valid (unspecified) address.
    let mut storage: libc::sockaddr_storage = unsafe { std::mem::zeroed() };
    let len = match to {
        SocketAddr::V4(a) => {
            let sin = libc::sockaddr_in {
                sin_family: libc::AF_INET as libc::sa_family_t,
                sin_port: a.port().to_be(),
                sin_addr: libc::in_addr { s_addr: u32::from_ne_bytes(a.ip().octets()) },
                sin_zero: [0; 8],
            };
            // SAFETY: sockaddr_storage is larger than and aligned for sockaddr_in.
            unsafe { std::ptr::write((&mut storage as *mut libc::sockaddr_storage).cast(), sin) };
            std::mem::size_of::<libc::sockaddr_in>()
        }
        SocketAddr::V6(a) => {
            let sin6 = libc::sockaddr_in6 {
                sin6_family: libc::AF_INET6 as libc::sa_family_t,
                sin6_port: a.port().to_be(),
                sin6_flowinfo: a.flowinfo(),
                sin6_addr: libc::in6_addr { s6_addr: a.ip().octets() },
                sin6_scope_id: a.scope_id(),
            };
            // SAFETY: sockaddr_storage is larger than and aligned for sockaddr_in6.
            unsafe { std::ptr::write((&mut storage as *mut libc::sockaddr_storage).cast(), sin6) };
            std::mem::size_of::<libc::sockaddr_in6>()
        }
    };
    (storage, len as libc::socklen_t)
}

/// The receive buffer asked of every UDP link, bytes (the kernel caps it at
/// `net.core.rmem_max`, 4 MiB on this machine, and doubles it for its bookkeeping).
pub const RECEIVE_BUFFER_BYTES: usize = 4 << 20;

/// Ask for a receive buffer of [`RECEIVE_BUFFER_BYTES`] on `socket`. The default (about 208 KiB,
/// `rmem_default`) holds only a few hundred datagrams, and at 1,000 vehicles one socket of PX4's
/// port plan (vehicles 9–254 of a network all send to 14549) takes 12,000 telemetry datagrams a
/// second: a receive task held up 20 ms would overflow it. A precaution: the flights measured
/// (docs/performance.md, issue 14) counted no receive-buffer drops with either size.
/// Refused (no permission, another OS), the socket keeps its default: not an error.
fn widen_receive_buffer(socket: &std::net::UdpSocket) {
    use std::os::fd::AsRawFd;
    let bytes = libc::c_int::try_from(RECEIVE_BUFFER_BYTES).unwrap_or(libc::c_int::MAX);
    // SAFETY: setsockopt reads one c_int through a pointer to a live local, on a descriptor the
    // socket owns for the length of the call.
    let rc = unsafe {
        libc::setsockopt(
            socket.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&bytes as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if rc != 0 {
        tracing::debug!("SO_RCVBUF {bytes}: {}", std::io::Error::last_os_error());
    }
}

/// Receive datagrams until `inbound` is closed.
async fn receive_datagrams(
    socket: Arc<UdpLink>,
    link: usize,
    udpin: bool,
    name: String,
    inbound: mpsc::UnboundedSender<Received>,
) {
    let mut buf = vec![0u8; 65_536];
    loop {
        match socket.recv_from(&mut buf).await {
            Ok((len, from)) => {
                let peer = Peer { link, addr: udpin.then_some(from) };
                if inbound.send(Received { peer, bytes: buf[..len].to_vec(), at: std::time::Instant::now() }).is_err() {
                    return;
                }
            }
            Err(e) => {
                // E.g. an ICMP port unreachable reported on some systems: not fatal.
                tracing::warn!("{name}: receive failed: {e}");
                tokio::time::sleep(Duration::from_secs_f64(RECONNECT_BACKOFF_S)).await;
            }
        }
    }
}

/// Cuts a byte stream into whole, CRC-valid MAVLink frames.
///
/// Bytes that do not start a valid frame are skipped one at a time (so a frame right after
/// garbage is found at its exact start). An incomplete frame at the end is kept until the rest
/// arrives, so the buffer never holds more than [`MAX_FRAME_BYTES`] between calls.
#[derive(Debug, Default)]
pub struct FrameSplitter {
    buf: Vec<u8>,
    skipped: u64,
}

impl FrameSplitter {
    /// Add `bytes` and call `on_frame` with every frame they complete, in order.
    pub fn push(&mut self, bytes: &[u8], mut on_frame: impl FnMut(&[u8])) {
        self.buf.extend_from_slice(bytes);
        let mut at = 0;
        let mut in_garbage = false;
        while at < self.buf.len() {
            let rest = &self.buf[at..];
            let marker = rest.iter().position(|&b| b == mavlink::MAV_STX || b == mavlink::MAV_STX_V2);
            match marker {
                None => {
                    self.skipped += u64::from(!in_garbage);
                    at = self.buf.len();
                    break;
                }
                Some(p) if p > 0 => {
                    self.skipped += u64::from(!in_garbage);
                    in_garbage = true;
                    at += p;
                    continue;
                }
                Some(_) => {}
            }
            // The header bytes frame_len needs: STX and length (MAVLink 1), and the flags (2).
            let header_bytes = if rest[0] == mavlink::MAV_STX { 2 } else { 3 };
            if rest.len() < header_bytes {
                break;
            }
            let candidate = frame_len(rest).filter(|&len| len > rest.len() || Frame::checked(&rest[..len]).is_some());
            match candidate {
                Some(len) if len > rest.len() => break, // the rest of the frame has not arrived yet
                Some(len) => {
                    on_frame(&rest[..len]);
                    in_garbage = false;
                    at += len;
                }
                None => {
                    self.skipped += u64::from(!in_garbage);
                    in_garbage = true;
                    at += 1;
                }
            }
        }
        self.buf.drain(..at);
    }

    /// How many stretches of garbage were skipped so far.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// How many bytes wait for the rest of their frame.
    pub fn pending_bytes(&self) -> usize {
        self.buf.len()
    }
}

/// What a stream link connects to.
enum Target {
    Tcp(String),
    Serial { path: PathBuf, baud: u32 },
}

/// An open stream connection.
enum Conn {
    Tcp(TcpStream),
    #[cfg(target_os = "linux")]
    Serial(tokio::io::unix::AsyncFd<std::fs::File>),
}

impl Target {
    async fn connect(&self) -> io::Result<Conn> {
        match self {
            Target::Tcp(host_port) => {
                let timeout = Duration::from_secs_f64(CONNECT_TIMEOUT_S);
                let stream = tokio::time::timeout(timeout, TcpStream::connect(host_port.as_str()))
                    .await
                    .map_err(|_| io::Error::new(io::ErrorKind::TimedOut, "connection timed out"))??;
                // Setpoints are small and late ones are worthless: no Nagle delay.
                stream.set_nodelay(true)?;
                Ok(Conn::Tcp(stream))
            }
            #[cfg(target_os = "linux")]
            Target::Serial { path, baud } => {
                let file = serial::open(path, *baud)?;
                // SAFETY: the File owns its descriptor and keeps it open until it is dropped,
                // which is when the AsyncFd that owns it is dropped; as_raw_fd on a File always
                // returns that descriptor, and nothing here takes the File out or replaces it.
                let fd = unsafe { tokio::io::unix::AsyncFd::register(file) }?;
                Ok(Conn::Serial(fd))
            }
            #[cfg(not(target_os = "linux"))]
            Target::Serial { .. } => {
                Err(io::Error::new(io::ErrorKind::Unsupported, "serial links are supported on Linux only"))
            }
        }
    }
}

impl Conn {
    async fn read(&self, buf: &mut [u8]) -> io::Result<usize> {
        loop {
            let r = match self {
                Conn::Tcp(s) => {
                    s.readable().await?;
                    s.try_read(buf)
                }
                #[cfg(target_os = "linux")]
                Conn::Serial(fd) => {
                    use std::io::Read;
                    let mut guard = fd.readable().await?;
                    match guard.try_io(|f| (&mut f.get_ref()).read(buf)) {
                        Ok(r) => r,
                        Err(_would_block) => continue,
                    }
                }
            };
            match r {
                Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted) => continue,
                r => return r,
            }
        }
    }

    async fn write_all(&self, mut bytes: &[u8]) -> io::Result<()> {
        while !bytes.is_empty() {
            let r = match self {
                Conn::Tcp(s) => {
                    s.writable().await?;
                    s.try_write(bytes)
                }
                #[cfg(target_os = "linux")]
                Conn::Serial(fd) => {
                    use std::io::Write;
                    let mut guard = fd.writable().await?;
                    match guard.try_io(|f| (&mut f.get_ref()).write(bytes)) {
                        Ok(r) => r,
                        Err(_would_block) => continue,
                    }
                }
            };
            match r {
                Ok(0) => return Err(io::ErrorKind::WriteZero.into()),
                Ok(n) => bytes = &bytes[n..],
                Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted) => {}
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }
}

/// Why a connection's service ended.
enum End {
    /// The connection failed or closed: connect again.
    Lost(String),
    /// The commander no longer listens or sends: stop the link.
    Shutdown,
}

/// A stream link's task: connect, read frames and write the queue, and start again on loss.
struct StreamLink {
    target: Target,
    name: String,
    peer: Peer,
    inbound: mpsc::UnboundedSender<Received>,
    queue: mpsc::Receiver<Vec<u8>>,
    dropped: Arc<AtomicU64>,
}

impl StreamLink {
    async fn run(mut self, mut first: Option<Conn>) {
        loop {
            let conn = match first.take() {
                Some(c) => c,
                None => match self.target.connect().await {
                    Ok(c) => {
                        tracing::info!("{}: connected", self.name);
                        c
                    }
                    Err(e) => {
                        tracing::warn!("{}: cannot connect ({e}); trying again in {RECONNECT_BACKOFF_S} s", self.name);
                        if !self.back_off().await {
                            return;
                        }
                        continue;
                    }
                },
            };
            match self.serve(&conn).await {
                End::Shutdown => return,
                End::Lost(why) => {
                    tracing::warn!("{}: {why}; connecting again in {RECONNECT_BACKOFF_S} s", self.name);
                }
            }
            drop(conn);
            if !self.back_off().await {
                return;
            }
        }
    }

    /// Wait before connecting again, then drop (and count) what was queued while the link was
    /// down: stale setpoints must not reach a vehicle. False when the links were dropped.
    async fn back_off(&mut self) -> bool {
        tokio::time::sleep(Duration::from_secs_f64(RECONNECT_BACKOFF_S)).await;
        loop {
            match self.queue.try_recv() {
                Ok(_) => {
                    self.dropped.fetch_add(1, Ordering::Relaxed);
                }
                Err(mpsc::error::TryRecvError::Empty) => return !self.inbound.is_closed(),
                Err(mpsc::error::TryRecvError::Disconnected) => return false,
            }
        }
    }

    async fn serve(&mut self, conn: &Conn) -> End {
        let (peer, inbound, queue) = (self.peer, &self.inbound, &mut self.queue);
        let read = async {
            let mut splitter = FrameSplitter::default();
            let mut buf = vec![0u8; 4096];
            loop {
                match conn.read(&mut buf).await {
                    Ok(0) => return End::Lost("closed by the other end".to_string()),
                    Ok(n) => {
                        let mut closed = false;
                        splitter.push(&buf[..n], |frame| {
                            closed |= inbound
                                .send(Received { peer, bytes: frame.to_vec(), at: std::time::Instant::now() })
                                .is_err();
                        });
                        if closed {
                            return End::Shutdown;
                        }
                    }
                    Err(e) => return End::Lost(format!("read failed: {e}")),
                }
            }
        };
        let write = async {
            loop {
                let Some(frame) = queue.recv().await else { return End::Shutdown };
                if let Err(e) = conn.write_all(&frame).await {
                    return End::Lost(format!("write failed: {e}"));
                }
            }
        };
        tokio::select! {
            end = read => end,
            end = write => end,
        }
    }
}

/// Serial devices on Linux: raw 8N1 at a standard rate, non-blocking.
#[cfg(target_os = "linux")]
mod serial {
    use std::fs::File;
    use std::io;
    use std::os::fd::AsRawFd;
    use std::os::unix::fs::OpenOptionsExt;
    use std::path::Path;

    /// The termios constant for `baud` (one of [`super::STANDARD_BAUDS`]).
    fn speed(baud: u32) -> Option<libc::speed_t> {
        Some(match baud {
            1_200 => libc::B1200,
            1_800 => libc::B1800,
            2_400 => libc::B2400,
            4_800 => libc::B4800,
            9_600 => libc::B9600,
            19_200 => libc::B19200,
            38_400 => libc::B38400,
            57_600 => libc::B57600,
            115_200 => libc::B115200,
            230_400 => libc::B230400,
            460_800 => libc::B460800,
            500_000 => libc::B500000,
            576_000 => libc::B576000,
            921_600 => libc::B921600,
            1_000_000 => libc::B1000000,
            1_152_000 => libc::B1152000,
            1_500_000 => libc::B1500000,
            2_000_000 => libc::B2000000,
            2_500_000 => libc::B2500000,
            3_000_000 => libc::B3000000,
            3_500_000 => libc::B3500000,
            4_000_000 => libc::B4000000,
            _ => return None,
        })
    }

    fn check(r: libc::c_int, what: &str) -> io::Result<()> {
        if r == 0 {
            Ok(())
        } else {
            let e = io::Error::last_os_error();
            Err(io::Error::new(e.kind(), format!("{what}: {e}")))
        }
    }

    /// Open `path` read-write, not as the controlling terminal, non-blocking; raw mode, 8N1,
    /// no flow control, `baud` in both directions.
    pub(super) fn open(path: &Path, baud: u32) -> io::Result<File> {
        let speed = speed(baud).ok_or_else(|| {
            io::Error::new(io::ErrorKind::InvalidInput, format!("{baud} is not a standard baud rate"))
        })?;
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NOCTTY | libc::O_NONBLOCK)
            .open(path)?;
        let fd = file.as_raw_fd();
        // SAFETY: termios is a C struct of integers and integer arrays, for which all-zero bytes
        // are a valid value; tcgetattr overwrites it before it is used.
        let mut tio: libc::termios = unsafe { std::mem::zeroed() };
        // SAFETY: fd is open (file owns it and outlives the call); tio is a valid, writable termios.
        check(unsafe { libc::tcgetattr(fd, &mut tio) }, "not a serial device (tcgetattr)")?;
        // SAFETY: tio is a valid termios, filled in by tcgetattr.
        unsafe { libc::cfmakeraw(&mut tio) };
        // 8 data bits (cfmakeraw), no parity (cfmakeraw), one stop bit, no hardware flow control,
        // ignore the modem lines, enable the receiver.
        tio.c_cflag &= !(libc::CSTOPB | libc::CRTSCTS);
        tio.c_cflag |= libc::CLOCAL | libc::CREAD;
        tio.c_iflag &= !(libc::IXON | libc::IXOFF | libc::IXANY);
        // SAFETY: tio is a valid termios; speed is one of libc's B* constants.
        check(unsafe { libc::cfsetspeed(&mut tio, speed) }, "cannot set the baud rate (cfsetspeed)")?;
        // SAFETY: fd is open; tio is a valid termios.
        check(unsafe { libc::tcsetattr(fd, libc::TCSANOW, &tio) }, "cannot configure the device (tcsetattr)")?;
        // Whatever waited in the device's buffers is from before this flight.
        // SAFETY: fd is open; TCIOFLUSH is a valid queue selector.
        let _ = unsafe { libc::tcflush(fd, libc::TCIOFLUSH) };
        Ok(file)
    }
}

#[cfg(test)]
mod tests;
