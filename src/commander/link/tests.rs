//! The links over real sockets, a real TCP listener and a real pty: nothing is mocked.

use std::io::{Read, Write};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use mavlink::dialects::common::{MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA};
use mavlink::MavHeader;
use quadform_sim::link::codec::{decode_datagram, encode, Inbound};
use tokio::net::UdpSocket;
use tokio::sync::mpsc;

use super::*;

/// A heartbeat frame from system `system_id`.
fn frame(system_id: u32, sequence: u8) -> Vec<u8> {
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_STANDBY,
        mavlink_version: 3,
    });
    let mut bytes = Vec::new();
    encode(MavHeader { system_id, component_id: 1, sequence }, &hb, &mut bytes);
    bytes
}

/// The system ids of the heartbeats in `bytes`, decoded by the vehicle's own decoder.
fn heartbeats_from(bytes: &[u8]) -> Vec<u32> {
    let mut out = Vec::new();
    decode_datagram(bytes, &mut out);
    out.iter()
        .filter_map(|f| match f {
            Inbound::Message { header, message, .. } if matches!(**message, MavMessage::HEARTBEAT(_)) => {
                Some(header.system_id)
            }
            _ => None,
        })
        .collect()
}

const WAIT: Duration = Duration::from_secs(5);

async fn next(rx: &mut mpsc::UnboundedReceiver<Received>) -> Received {
    match tokio::time::timeout(WAIT, rx.recv()).await {
        Ok(Some(r)) => r,
        Ok(None) => panic!("the inbound channel closed"),
        Err(_) => panic!("nothing arrived within {WAIT:?}"),
    }
}

/// A loopback UDP port that was free a moment ago (the OS picked it).
fn free_udp_port() -> u16 {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap_or_else(|e| panic!("bind: {e}"));
    s.local_addr().unwrap_or_else(|e| panic!("local_addr: {e}")).port()
}

fn parse(s: &str) -> Result<Endpoint, String> {
    s.parse::<Endpoint>()
}

fn v4(s: &str) -> SocketAddr {
    s.parse().unwrap_or_else(|e| panic!("{s}: {e}"))
}

#[test]
fn connection_strings_parse_as_mavproxy_spells_them() {
    let serial = |path: &str, baud| Endpoint::Serial { path: PathBuf::from(path), baud };
    let good = [
        ("udpin:0.0.0.0:14540", Endpoint::UdpIn(v4("0.0.0.0:14540"))),
        ("udp:127.0.0.1:14541", Endpoint::UdpIn(v4("127.0.0.1:14541"))),
        ("UDPIN:0.0.0.0:14551", Endpoint::UdpIn(v4("0.0.0.0:14551"))),
        ("udpin:[::1]:14540", Endpoint::UdpIn(v4("[::1]:14540"))),
        ("udpout:127.0.0.1:14580", Endpoint::UdpOut(v4("127.0.0.1:14580"))),
        ("udpout:[::1]:14580", Endpoint::UdpOut(v4("[::1]:14580"))),
        ("tcpout:127.0.0.1:5760", Endpoint::TcpOut("127.0.0.1:5760".into())),
        ("tcp:localhost:5762", Endpoint::TcpOut("localhost:5762".into())),
        ("tcp:sitl-host.local:5760", Endpoint::TcpOut("sitl-host.local:5760".into())),
        ("tcp:[::1]:5760", Endpoint::TcpOut("[::1]:5760".into())),
        ("serial:/dev/ttyACM0:57600", serial("/dev/ttyACM0", 57_600)),
        ("serial:/dev/ttyUSB0", serial("/dev/ttyUSB0", 57_600)),
        ("serial:/dev/ttyUSB0:921600", serial("/dev/ttyUSB0", 921_600)),
        (
            "serial:/dev/serial/by-path/pci-0000:00:14.0-usb-0:2:1.0",
            serial("/dev/serial/by-path/pci-0000:00:14.0-usb-0:2:1.0", 57_600),
        ),
        ("/dev/ttyUSB0,921600", serial("/dev/ttyUSB0", 921_600)),
        ("/dev/ttyUSB0", serial("/dev/ttyUSB0", 57_600)),
        ("  udpin:0.0.0.0:14540 ", Endpoint::UdpIn(v4("0.0.0.0:14540"))),
    ];
    for (s, want) in good {
        assert_eq!(parse(s), Ok(want.clone()), "{s}");
        // The canonical form parses back to the same endpoint.
        assert_eq!(parse(&want.to_string()), Ok(want.clone()), "{want}");
    }
    // A name resolves for UDP too.
    match parse("udpout:localhost:14580") {
        Ok(Endpoint::UdpOut(a)) => assert!(a.ip().is_loopback() && a.port() == 14580, "{a}"),
        other => panic!("udpout:localhost:14580 → {other:?}"),
    }

    let bad = [
        ("udpin:14540", "\"udpin:14540\": expected udpin:HOST:PORT, e.g. udpin:0.0.0.0:14540"),
        ("udp:0.0.0.0", "\"udp:0.0.0.0\": expected udp:HOST:PORT, e.g. udp:0.0.0.0:14540"),
        (
            "udpin:0.0.0.0:0",
            "\"udpin:0.0.0.0:0\": port 0 is not allowed (a link needs a known port); expected udpin:HOST:PORT, \
             e.g. udpin:0.0.0.0:14540",
        ),
        (
            "udpout:127.0.0.1:70000",
            "\"udpout:127.0.0.1:70000\": port 70000 is out of range (1 to 65535); expected udpout:HOST:PORT, \
             e.g. udpout:127.0.0.1:14580",
        ),
        (
            "tcp:127.0.0.1:57x0",
            "\"tcp:127.0.0.1:57x0\": \"57x0\" is not a port number; expected tcp:HOST:PORT, e.g. tcp:127.0.0.1:5760",
        ),
        (
            "tcpout::5760",
            "\"tcpout::5760\": the host is missing; expected tcpout:HOST:PORT, e.g. tcpout:127.0.0.1:5760",
        ),
        (
            "udpin:::1:14540",
            "\"udpin:::1:14540\": an IPv6 host goes in brackets, as [::1]; expected udpin:HOST:PORT, \
             e.g. udpin:0.0.0.0:14540",
        ),
        (
            "udpin:[1.2.3.4]:14540",
            "\"udpin:[1.2.3.4]:14540\": \"1.2.3.4\" is not an IPv6 address; expected udpin:HOST:PORT, \
             e.g. udpin:0.0.0.0:14540",
        ),
        (
            "tcp:bad host:5760",
            "\"tcp:bad host:5760\": \"bad host\" is not a host name or address; expected tcp:HOST:PORT, \
             e.g. tcp:127.0.0.1:5760",
        ),
        ("serial:", "\"serial:\": the device is missing; expected serial:PATH[:BAUD], e.g. serial:/dev/ttyUSB0:57600"),
    ];
    for (s, want) in bad {
        assert_eq!(parse(s), Err(want.to_string()), "{s}");
    }
    // Non-standard rates are refused, naming the accepted ones.
    for s in ["serial:/dev/ttyUSB0:12345", "/dev/ttyUSB0,5760o", "/dev/ttyUSB0,99999999999"] {
        let e = parse(s).err().unwrap_or_else(|| panic!("{s} parsed"));
        assert!(e.starts_with(&format!("\"{s}\": baud ")), "{e}");
        assert!(e.contains("is not a standard rate (1200, 1800,") && e.contains("57600, 115200"), "{e}");
        assert!(e.contains("e.g. serial:/dev/ttyUSB0:57600") || e.contains("e.g. /dev/ttyUSB0,57600"), "{e}");
    }
    // Unknown schemes and empty strings list every accepted form.
    for s in ["", "14540", "udpbcast:0.0.0.0:14550", "com3"] {
        let e = parse(s).err().unwrap_or_else(|| panic!("{s:?} parsed"));
        assert!(e.starts_with(&format!("\"{s}\": not a connection string; expected one of udpin:HOST:PORT")), "{e}");
        assert!(e.contains("serial:PATH[:BAUD] or PATH[,BAUD]") && e.contains("e.g. udpin:0.0.0.0:14540"), "{e}");
    }
    // A name that does not resolve is named.
    let e = parse("udpin:no-such-host.invalid:14540").err().unwrap_or_else(|| panic!("resolved"));
    assert!(e.contains("cannot resolve \"no-such-host.invalid\""), "{e}");
}

#[test]
fn the_splitter_finds_every_frame_in_hostile_bytes_and_stays_bounded() {
    let frames: Vec<Vec<u8>> = (1..=40).map(|i| frame(i, i as u8)).collect();
    let mut stream = Vec::new();
    // A tiny LCG: the same "random" garbage each run.
    let mut x: u32 = 12345;
    let mut rand = || {
        x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
        (x >> 16) as u8
    };
    for f in &frames {
        for _ in 0..(rand() % 40) {
            // Garbage rich in start markers with short, long and bad headers.
            let b = match rand() % 4 {
                0 => mavlink::MAV_STX_V2,
                1 => mavlink::MAV_STX,
                _ => rand(),
            };
            stream.push(b);
        }
        stream.extend_from_slice(f);
    }
    // Padding so that a stray marker announcing a long frame near the end is resolved too.
    stream.extend(std::iter::repeat_n(0u8, MAX_FRAME_BYTES));
    // Fed in pieces of every size from 1 to 97 bytes.
    let mut splitter = FrameSplitter::default();
    let mut found = Vec::new();
    let mut at = 0;
    let mut piece = 1;
    while at < stream.len() {
        let end = (at + piece).min(stream.len());
        splitter.push(&stream[at..end], |f| found.push(f.to_vec()));
        assert!(splitter.pending_bytes() < MAX_FRAME_BYTES, "buffer bounded: {}", splitter.pending_bytes());
        at = end;
        piece = piece % 97 + 1;
    }
    // Every frame comes out whole and in order. (Random garbage could in principle hold a
    // valid frame; with this seed it does not, and a CRC makes that a 1 in 65536 event anyway.)
    assert_eq!(found, frames);
    assert!(splitter.skipped() > 0);
    // Pure noise never panics and never grows the buffer.
    let mut noise = FrameSplitter::default();
    for _ in 0..20_000 {
        let b = [rand(), mavlink::MAV_STX_V2, rand(), rand()];
        noise.push(&b, |f| panic!("a frame in noise: {f:?}"));
        assert!(noise.pending_bytes() < MAX_FRAME_BYTES);
    }
}

#[tokio::test]
async fn udpin_hears_two_peers_and_answers_each() {
    let port = free_udp_port();
    let endpoint = parse(&format!("udpin:127.0.0.1:{port}")).unwrap_or_else(|e| panic!("{e}"));
    let (tx, mut rx) = mpsc::unbounded_channel();
    let links = Links::open(&[endpoint], tx).await.unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(links.describe(0), format!("udpin:127.0.0.1:{port}"));
    assert_eq!(links.fixed_peer(0), None, "a udpin link has no peer until one is heard");
    let to = v4(&format!("127.0.0.1:{port}"));
    let a = UdpSocket::bind("127.0.0.1:0").await.unwrap_or_else(|e| panic!("{e}"));
    let b = UdpSocket::bind("127.0.0.1:0").await.unwrap_or_else(|e| panic!("{e}"));
    let (a_addr, b_addr) = (a.local_addr().ok(), b.local_addr().ok());
    a.send_to(&frame(1, 0), to).await.unwrap_or_else(|e| panic!("{e}"));
    b.send_to(&frame(2, 0), to).await.unwrap_or_else(|e| panic!("{e}"));
    let mut heard = Vec::new();
    for _ in 0..2 {
        let r = next(&mut rx).await;
        assert_eq!(r.peer.link, 0);
        heard.push((heartbeats_from(&r.bytes), r.peer));
    }
    heard.sort_by_key(|(ids, _)| ids.clone());
    assert_eq!(heard[0].0, vec![1]);
    assert_eq!(heard[0].1.addr, a_addr);
    assert_eq!(heard[1].0, vec![2]);
    assert_eq!(heard[1].1.addr, b_addr);
    // Each peer gets its own reply, and only its own.
    links.send(heard[0].1, &frame(101, 1));
    links.send(heard[1].1, &frame(102, 1));
    // Nothing to send to yet: not sent, not an error.
    links.send(Peer { link: 0, addr: None }, &frame(103, 1));
    let mut buf = [0u8; 512];
    for (socket, want) in [(&a, 101), (&b, 102)] {
        let (n, from) = tokio::time::timeout(WAIT, socket.recv_from(&mut buf))
            .await
            .unwrap_or_else(|_| panic!("no reply for {want}"))
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(from, to, "the reply comes from the port the commander listens on");
        assert_eq!(heartbeats_from(&buf[..n]), vec![want]);
    }
    assert!(tokio::time::timeout(Duration::from_millis(200), a.recv_from(&mut buf)).await.is_err(), "one reply each");
    assert_eq!(links.dropped(), 0);
    // A link that does not exist counts as a drop, not a panic.
    links.send(Peer { link: 7, addr: None }, &frame(104, 1));
    assert_eq!(links.dropped(), 1);
}

#[tokio::test]
async fn udpout_sends_to_its_address_and_hears_the_reply() {
    let vehicle = UdpSocket::bind("127.0.0.1:0").await.unwrap_or_else(|e| panic!("{e}"));
    let vehicle_addr = vehicle.local_addr().unwrap_or_else(|e| panic!("{e}"));
    let listen = parse(&format!("udpin:127.0.0.1:{}", free_udp_port())).unwrap_or_else(|e| panic!("{e}"));
    let out = parse(&format!("udpout:{vehicle_addr}")).unwrap_or_else(|e| panic!("{e}"));
    let (tx, mut rx) = mpsc::unbounded_channel();
    let links = Links::open(&[listen, out], tx).await.unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(links.describe(1), format!("udpout:{vehicle_addr}"));
    let peer = links.fixed_peer(1).unwrap_or_else(|| panic!("udpout has a fixed peer"));
    assert_eq!(peer, Peer { link: 1, addr: None });
    // The commander speaks first (a heartbeat before anything was heard).
    links.send(peer, &frame(255, 0));
    let mut buf = [0u8; 512];
    let (n, from) = tokio::time::timeout(WAIT, vehicle.recv_from(&mut buf))
        .await
        .unwrap_or_else(|_| panic!("nothing reached the vehicle"))
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(heartbeats_from(&buf[..n]), vec![255]);
    assert!(from.ip().is_loopback() && from.port() != 0, "{from}");
    // The vehicle answers whoever spoke: the ephemeral port of the udpout link.
    vehicle.send_to(&frame(1, 0), from).await.unwrap_or_else(|e| panic!("{e}"));
    let r = next(&mut rx).await;
    assert_eq!(r.peer, peer, "the reply comes in on link 1, as its fixed peer");
    assert_eq!(r.bytes, frame(1, 0), "a datagram link passes the datagram through");
    assert_eq!(links.dropped(), 0);
}

/// Read from `s` until the bytes hold a heartbeat; the system ids found.
fn read_heartbeats(s: &mut std::net::TcpStream) -> Vec<u32> {
    s.set_read_timeout(Some(WAIT)).unwrap_or_else(|e| panic!("{e}"));
    let mut got = Vec::new();
    let mut buf = [0u8; 512];
    loop {
        let n = s.read(&mut buf).unwrap_or_else(|e| panic!("the server read nothing: {e}"));
        assert!(n > 0, "the commander closed the connection");
        got.extend_from_slice(&buf[..n]);
        let ids = heartbeats_from(&got);
        if !ids.is_empty() {
            return ids;
        }
    }
}

#[tokio::test]
async fn tcpout_reassembles_frames_skips_garbage_and_reconnects() {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap_or_else(|e| panic!("{e}"));
    let addr = listener.local_addr().unwrap_or_else(|e| panic!("{e}"));
    let (report, mut reports) = mpsc::unbounded_channel::<Vec<u32>>();
    let server = std::thread::spawn(move || {
        let (mut s, _) = listener.accept().unwrap_or_else(|e| panic!("accept: {e}"));
        s.set_nodelay(true).unwrap_or_else(|e| panic!("{e}"));
        // Frame 1 split across three writes.
        let f1 = frame(1, 0);
        for part in [&f1[..1], &f1[1..7], &f1[7..]] {
            s.write_all(part).unwrap_or_else(|e| panic!("{e}"));
            std::thread::sleep(Duration::from_millis(30));
        }
        // Garbage (including start markers with a bad CRC, bad flags and a short length), then
        // frames 2 and 3 glued together in one write.
        let mut glued = vec![0x00, 0x55, 0xFD, 0x02, 0x00, 0x00, 0x01, 0x02, 0x03, 0xFD, 0x09, 0x40, 0xFE, 0x01];
        glued.extend_from_slice(&frame(2, 1));
        glued.extend_from_slice(&frame(3, 2));
        s.write_all(&glued).unwrap_or_else(|e| panic!("{e}"));
        // What the commander sends arrives.
        let _ = report.send(read_heartbeats(&mut s));
        // The connection drops; the commander comes back.
        drop(s);
        let (mut s, _) = listener.accept().unwrap_or_else(|e| panic!("accept again: {e}"));
        s.write_all(&frame(4, 3)).unwrap_or_else(|e| panic!("{e}"));
        let _ = report.send(read_heartbeats(&mut s));
    });
    let endpoint = parse(&format!("tcp:{addr}")).unwrap_or_else(|e| panic!("{e}"));
    let (tx, mut rx) = mpsc::unbounded_channel();
    let links = Links::open(&[endpoint], tx).await.unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(links.describe(0), format!("tcpout:{addr}"));
    let peer = links.fixed_peer(0).unwrap_or_else(|| panic!("tcp has a fixed peer"));
    for id in 1..=3u32 {
        let r = next(&mut rx).await;
        assert_eq!(r.peer, peer);
        assert_eq!(r.bytes, frame(id, (id - 1) as u8), "frame {id} whole, alone and in order");
    }
    links.send(peer, &frame(255, 0));
    let got = tokio::time::timeout(WAIT, reports.recv()).await.ok().flatten();
    assert_eq!(got, Some(vec![255]), "the server got the commander's frame");
    // After the drop the link connects again (1 s later) and frames flow both ways.
    let r = next(&mut rx).await;
    assert_eq!((r.peer, r.bytes), (peer, frame(4, 3)));
    links.send(peer, &frame(254, 1));
    let got = tokio::time::timeout(WAIT, reports.recv()).await.ok().flatten();
    assert_eq!(got, Some(vec![254]), "the server got the commander's frame after the reconnection");
    server.join().unwrap_or_else(|_| panic!("the server thread panicked"));
}

#[tokio::test]
async fn tcpout_refused_at_start_keeps_trying_and_send_never_waits() {
    // A port with nobody on it (yet).
    let probe = std::net::TcpListener::bind("127.0.0.1:0").unwrap_or_else(|e| panic!("{e}"));
    let addr = probe.local_addr().unwrap_or_else(|e| panic!("{e}"));
    drop(probe);
    let (tx, mut rx) = mpsc::unbounded_channel();
    let links = Links::open(&[Endpoint::TcpOut(addr.to_string())], tx)
        .await
        .unwrap_or_else(|e| panic!("a refused TCP link must not fail the flight: {e}"));
    let peer = links.fixed_peer(0).unwrap_or_else(|| panic!("tcp has a fixed peer"));
    // The link's task has not run yet: the queue takes STREAM_QUEUE_FRAMES, the rest are
    // dropped and counted at once, without waiting.
    for i in 0..STREAM_QUEUE_FRAMES + 44 {
        links.send(peer, &frame(255, i as u8));
    }
    assert_eq!(links.dropped(), 44);
    // The vehicle comes up a little later: the link connects on its next attempt.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let listener = std::net::TcpListener::bind(addr).unwrap_or_else(|e| panic!("rebind {addr}: {e}"));
    let server = std::thread::spawn(move || {
        let (mut s, _) = listener.accept().unwrap_or_else(|e| panic!("accept: {e}"));
        s.write_all(&frame(9, 0)).unwrap_or_else(|e| panic!("{e}"));
        std::thread::sleep(Duration::from_millis(200));
    });
    let r = next(&mut rx).await;
    assert_eq!((r.peer, r.bytes), (peer, frame(9, 0)));
    // What was queued while the link was down was dropped (stale), and counted.
    assert_eq!(links.dropped(), (STREAM_QUEUE_FRAMES + 44) as u64);
    server.join().unwrap_or_else(|_| panic!("the server thread panicked"));
}

#[cfg(target_os = "linux")]
/// A pty pair: the master (the "radio" side, for the test) and the slave's path (the device the
/// commander opens). The slave's descriptor is returned too, to keep the pty alive.
fn pty() -> (std::fs::File, std::fs::File, PathBuf) {
    use std::os::fd::FromRawFd;
    let (mut master, mut slave) = (-1, -1);
    // SAFETY: both out-pointers are valid c_int places; null name/termios/winsize are allowed.
    let r = unsafe { libc::openpty(&mut master, &mut slave, std::ptr::null_mut(), std::ptr::null(), std::ptr::null()) };
    assert_eq!(r, 0, "openpty: {}", std::io::Error::last_os_error());
    // SAFETY: openpty returned two new descriptors that nothing else owns.
    let (master, slave) = unsafe { (std::fs::File::from_raw_fd(master), std::fs::File::from_raw_fd(slave)) };
    use std::os::fd::AsRawFd;
    let path = std::fs::read_link(format!("/proc/self/fd/{}", slave.as_raw_fd()))
        .unwrap_or_else(|e| panic!("the pty's name: {e}"));
    (master, slave, path)
}

#[cfg(target_os = "linux")]
#[tokio::test]
async fn serial_over_a_pty_at_57600() {
    use std::os::fd::AsRawFd;
    let (mut master, slave, path) = pty();
    let endpoint = parse(&format!("serial:{}:57600", path.display())).unwrap_or_else(|e| panic!("{e}"));
    let (tx, mut rx) = mpsc::unbounded_channel();
    let links = Links::open(&[endpoint], tx).await.unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(links.describe(0), format!("serial:{}:57600", path.display()));
    // The device is raw at 57600 (the settings belong to the tty, so the test's own descriptor
    // of it shows them).
    // SAFETY: all-zero is a valid termios; tcgetattr overwrites it.
    let mut tio: libc::termios = unsafe { std::mem::zeroed() };
    // SAFETY: slave is an open descriptor; tio is a valid, writable termios.
    assert_eq!(unsafe { libc::tcgetattr(slave.as_raw_fd(), &mut tio) }, 0);
    // SAFETY: tio is a valid termios.
    let (ispeed, ospeed) = unsafe { (libc::cfgetispeed(&tio), libc::cfgetospeed(&tio)) };
    assert_eq!((ispeed, ospeed), (libc::B57600, libc::B57600));
    assert_eq!(tio.c_lflag & (libc::ICANON | libc::ECHO | libc::ISIG), 0, "raw: no line discipline");
    assert_eq!(tio.c_cflag & libc::CSIZE, libc::CS8);
    assert_eq!(tio.c_cflag & (libc::PARENB | libc::CSTOPB | libc::CRTSCTS), 0, "8N1, no flow control");
    assert_eq!(tio.c_oflag & libc::OPOST, 0);

    let (report, mut reports) = mpsc::unbounded_channel::<Vec<u32>>();
    let radio = std::thread::spawn(move || {
        // Noise, frame 1 in two pieces (with bytes a cooked tty would mangle: 0x0D, 0x03), frame 2.
        let f1 = frame(1, 0x0D);
        master.write_all(&[0x03, 0x0D, 0x0A, 0xFD]).unwrap_or_else(|e| panic!("{e}"));
        master.write_all(&f1[..4]).unwrap_or_else(|e| panic!("{e}"));
        std::thread::sleep(Duration::from_millis(30));
        let mut rest = f1[4..].to_vec();
        rest.extend_from_slice(&frame(2, 0x03));
        master.write_all(&rest).unwrap_or_else(|e| panic!("{e}"));
        // Read what the commander sends.
        let mut got = Vec::new();
        let mut buf = [0u8; 512];
        while heartbeats_from(&got).is_empty() {
            let n = master.read(&mut buf).unwrap_or_else(|e| panic!("the radio read nothing: {e}"));
            got.extend_from_slice(&buf[..n]);
        }
        let _ = report.send(heartbeats_from(&got));
        master
    });
    let peer = links.fixed_peer(0).unwrap_or_else(|| panic!("serial has a fixed peer"));
    let r = next(&mut rx).await;
    assert_eq!((r.peer, r.bytes), (peer, frame(1, 0x0D)));
    let r = next(&mut rx).await;
    assert_eq!((r.peer, r.bytes), (peer, frame(2, 0x03)));
    links.send(peer, &frame(255, 0x0A));
    let got = tokio::time::timeout(WAIT, reports.recv()).await.ok().flatten();
    assert_eq!(got, Some(vec![255]), "the radio got the commander's frame");
    assert_eq!(links.dropped(), 0);
    let _master = radio.join().unwrap_or_else(|_| panic!("the radio thread panicked"));
    drop(slave);
}

#[cfg(target_os = "linux")]
#[tokio::test]
async fn opening_what_cannot_be_opened_is_refused_with_the_link_named() {
    let (tx, _rx) = mpsc::unbounded_channel();
    let taken = std::net::UdpSocket::bind("127.0.0.1:0").unwrap_or_else(|e| panic!("{e}"));
    let addr = taken.local_addr().unwrap_or_else(|e| panic!("{e}"));
    let e = Links::open(&[Endpoint::UdpIn(addr)], tx.clone()).await.err().unwrap_or_else(|| panic!("bound twice"));
    assert!(e.starts_with(&format!("cannot listen on udpin:{addr}: ")), "{e}");
    let device = Endpoint::Serial { path: PathBuf::from("/dev/no-such-radio"), baud: 57_600 };
    let e = Links::open(&[device], tx.clone()).await.err().unwrap_or_else(|| panic!("opened"));
    assert!(e.starts_with("cannot open serial:/dev/no-such-radio:57600: "), "{e}");
    // A file that is not a tty.
    let not_a_tty = Endpoint::Serial { path: PathBuf::from("/dev/null"), baud: 57_600 };
    let e = Links::open(&[not_a_tty], tx.clone()).await.err().unwrap_or_else(|| panic!("opened"));
    assert!(e.contains("not a serial device"), "{e}");
    let e = Links::open(&[], tx).await.err().unwrap_or_else(|| panic!("opened nothing"));
    assert_eq!(e, "no connection to open");
}

/// The kernel's receive buffer of `socket`, bytes (what it reports: twice what was granted).
fn receive_buffer_bytes(socket: &std::net::UdpSocket) -> libc::c_int {
    use std::os::fd::AsRawFd;
    let mut bytes: libc::c_int = 0;
    let mut len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
    // SAFETY: getsockopt writes at most `len` bytes into a live local c_int.
    let rc = unsafe {
        libc::getsockopt(
            socket.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&mut bytes as *mut libc::c_int).cast(),
            &mut len,
        )
    };
    assert_eq!(rc, 0, "{}", std::io::Error::last_os_error());
    bytes
}

#[tokio::test]
async fn udp_links_ask_for_a_wide_receive_buffer() {
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap_or_else(|e| panic!("{e}"));
    let before = receive_buffer_bytes(&socket);
    widen_receive_buffer(&socket);
    let after = receive_buffer_bytes(&socket);
    // The kernel grants min(asked, rmem_max), and reports twice that.
    let max = std::fs::read_to_string("/proc/sys/net/core/rmem_max")
        .ok()
        .and_then(|s| s.trim().parse::<usize>().ok())
        .unwrap_or(RECEIVE_BUFFER_BYTES);
    let granted = RECEIVE_BUFFER_BYTES.min(max);
    assert_eq!(after as usize, 2 * granted, "before {before}");
}

#[tokio::test]
async fn a_ticks_frames_go_in_batches_to_each_peer_in_order_on_udpin_and_udpout() {
    // Three vehicles talk to one udpin link; a fourth is a udpout link's address.
    let port = free_udp_port();
    let vehicle4 = UdpSocket::bind("127.0.0.1:0").await.unwrap_or_else(|e| panic!("{e}"));
    let v4_addr = vehicle4.local_addr().unwrap_or_else(|e| panic!("{e}"));
    let endpoints = [
        parse(&format!("udpin:127.0.0.1:{port}")).unwrap_or_else(|e| panic!("{e}")),
        parse(&format!("udpout:{v4_addr}")).unwrap_or_else(|e| panic!("{e}")),
    ];
    let (tx, mut rx) = mpsc::unbounded_channel();
    let links = Links::open(&endpoints, tx).await.unwrap_or_else(|e| panic!("{e}"));
    let mut vehicles = Vec::new();
    let mut peers = Vec::new();
    for id in 1..=3u32 {
        let v = UdpSocket::bind("127.0.0.1:0").await.unwrap_or_else(|e| panic!("{e}"));
        v.send_to(&frame(id, 0), v4(&format!("127.0.0.1:{port}"))).await.unwrap_or_else(|e| panic!("{e}"));
        peers.push(next(&mut rx).await.peer);
        vehicles.push(v);
    }
    peers.push(links.fixed_peer(1).unwrap_or_else(|| panic!("udpout has a fixed peer")));
    vehicles.push(vehicle4);
    // 100 frames to each, interleaved as a tick's are (more than one sendmmsg batch per link,
    // and runs broken where the link changes), each frame naming its receiver and its order.
    let (mut wire, mut spans) = (Vec::new(), Vec::new());
    for k in 0..100u8 {
        for (i, peer) in peers.iter().enumerate() {
            let f = frame(10 + i as u32, k);
            spans.push((*peer, wire.len()..wire.len() + f.len()));
            wire.extend_from_slice(&f);
        }
    }
    assert!(spans.len() > 2 * SEND_BATCH);
    links.send_all_wait(&spans, &wire).await;
    assert_eq!(links.dropped(), 0);
    let mut buf = [0u8; 512];
    for (i, v) in vehicles.iter().enumerate() {
        for k in 0..100u8 {
            let (n, _) = tokio::time::timeout(WAIT, v.recv_from(&mut buf))
                .await
                .unwrap_or_else(|_| panic!("vehicle {i} got {k} of 100"))
                .unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(&buf[..n], frame(10 + i as u32, k).as_slice(), "vehicle {i}, frame {k}");
        }
    }
    // A frame to a link that does not exist is counted, and the rest still go.
    let f = frame(99, 0);
    let spans = [(Peer { link: 9, addr: None }, 0..f.len()), (peers[0], 0..f.len())];
    links.send_all_wait(&spans, &f).await;
    assert_eq!(links.dropped(), 1);
    let (n, _) = tokio::time::timeout(WAIT, vehicles[0].recv_from(&mut buf))
        .await
        .unwrap_or_else(|_| panic!("the frame after a bad one was lost"))
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(&buf[..n], f.as_slice());
}
