//! A long random-frame run against a live vehicle: a real `quadform sim` process on loopback
//! UDP, flown in OFFBOARD by a 50 Hz stream of level setpoints that hold it at 2 m, while
//! another socket blasts random frames at both of its links.
//!
//! The frames: CRC-valid MAVLink 2 and 1 frames of every message id of the common dialect with
//! random payloads (random lengths, hostile floats), some marked signed with a random signature;
//! CRC-valid frames of random 24-bit message ids; valid frames cut short; garbage (some starting
//! with a frame marker); copies of the setpoints really flown with 1–3 payload or CRC bits
//! flipped; and well-formed commands that would end the flight if obeyed (forced disarm, mode
//! changes, land, take-off, a 30° setpoint, PARAM_SET of the hover thrust or the failsafe);
//! one to four of them per datagram. Random bytes alone almost never make a command the
//! vehicle would act on, so without those a vehicle that obeyed everything would pass too (it
//! did, when tried). A frame that could command the vehicle is addressed to another system id
//! (2–255: never 0, the broadcast, nor 1, the vehicle) or to system 1's component other than the
//! autopilot, by rewriting the target of any message that has one after it is parsed as the
//! vehicle parses it (leniently: enum values the dialect lacks kept as drawn), so a vehicle that obeys
//! only what is addressed to it must ignore every one of them. (Flips go only into the payload and the CRC:
//! the CRC-16 catches every error of up to 3 bits in a frame of fixed length and id, so no
//! corrupted setpoint can pass as a real one; a flip in the length or the id would make a
//! 1-in-65,536 collision possible, which is what signing, not this test, is for.)
//!
//! Asserts: the process never dies and never panics; it heartbeats all through, armed in
//! OFFBOARD; it keeps flying the setpoints (altitude within 0.5 m of what the stream holds,
//! tilt within 5° of level); it answers a command and a TIMESYNC at the end; it exits cleanly
//! on Ctrl-C with its counters. `QF_RANDOM_FRAMES` (default 50,000, a few seconds in debug),
//! `QF_RANDOM_RATE` (frames/s, default 20,000) and `QF_RANDOM_SEED` (default from the clock,
//! printed) set the run. The long run (docs/reliability.md):
//! `QF_RANDOM_FRAMES=1000000 cargo test --release --test hostile_udp -- --nocapture`.

mod common;

use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mavlink::dialects::common::*;
use mavlink::{MavHeader, MavlinkVersion, Message};
use quadform_sim::link::codec::{decode_datagram, encode_raw, Inbound};
use quadform_sim::link::lenient::{layout, parse_lenient, Lenient};

/// The altitude the setpoint stream holds, m (NED z = −2).
const HOLD_Z_M: f32 = -2.0;
const OFFBOARD_MODE: u32 = 0x0006_0000;

/// splitmix64: small, seeded, good enough to make hostile bytes.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next() % n.max(1)
    }

    fn byte(&mut self) -> u8 {
        self.next() as u8
    }

    /// A payload of up to `max` bytes: random, or four-byte words of hostile floats.
    fn payload(&mut self, max: usize) -> Vec<u8> {
        let len = self.below(max as u64 + 1) as usize;
        if self.below(3) == 0 {
            const HOSTILE: [f32; 10] =
                [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 1e38, -1e38, -0.0, 1e-45, 0.0, 1.0, -1.0];
            (0..len.div_ceil(4))
                .flat_map(|_| HOSTILE[self.below(HOSTILE.len() as u64) as usize].to_le_bytes())
                .take(len)
                .collect()
        } else {
            (0..len).map(|_| self.byte()).collect()
        }
    }

    /// A system id that is not the vehicle's (1) nor the broadcast (0).
    fn elsewhere(&mut self) -> u8 {
        2 + self.below(254) as u8
    }

    /// A target that is not the vehicle's autopilot: another system, or system 1's component
    /// other than the autopilot (1) and the broadcast (0).
    fn not_the_autopilot(&mut self) -> (u8, u8) {
        if self.below(4) == 0 {
            (1, self.elsewhere())
        } else {
            (self.elsewhere(), self.byte())
        }
    }

    fn header(&mut self) -> MavHeader {
        MavHeader { system_id: u32::from(self.byte()), component_id: self.byte(), sequence: self.byte() }
    }
}

/// A CRC-valid frame of `payload` as message `id`, whatever the payload says; a signature
/// sets the signed flag and is appended (MAVLink 2).
fn raw_frame(
    version: MavlinkVersion,
    id: u32,
    h: MavHeader,
    payload: &[u8],
    signature: Option<[u8; 13]>,
    out: &mut Vec<u8>,
) {
    encode_raw(version, h, id, payload, u8::from(signature.is_some()), out);
    if let (MavlinkVersion::V2, Some(s)) = (version, signature) {
        out.extend_from_slice(&s);
    }
}

/// What the blaster sent, by kind.
#[derive(Default, Debug)]
struct Sent {
    frames: u64,
    datagrams: u64,
    bytes: u64,
    dialect_v2: u64,
    dialect_v1: u64,
    parsed_retargeted: u64,
    signed: u64,
    any_id: u64,
    truncated: u64,
    garbage: u64,
    flipped: u64,
    dangerous: u64,
}

struct Blaster {
    rng: Rng,
    v1_ids: Vec<u32>,
    /// A setpoint frame as the pilot sends it, to flip bits in.
    real: Vec<u8>,
    sent: Sent,
}

impl Blaster {
    fn new(seed: u64, real: Vec<u8>) -> Self {
        let v1_ids = MavMessage::all_ids().iter().copied().filter(|&id| id < 256).collect();
        Self { rng: Rng(seed), v1_ids, real, sent: Sent::default() }
    }

    /// A frame of a dialect message with a random payload, addressed elsewhere.
    fn dialect(&mut self, version: MavlinkVersion, out: &mut Vec<u8>) {
        let id = match version {
            MavlinkVersion::V1 => self.v1_ids[self.rng.below(self.v1_ids.len() as u64) as usize],
            MavlinkVersion::V2 => {
                let ids = MavMessage::all_ids();
                ids[self.rng.below(ids.len() as u64) as usize]
            }
        };
        let h = self.rng.header();
        let max = if self.rng.below(4) == 0 { 255 } else { 64 };
        let payload = self.rng.payload(max);
        let signature = (version == MavlinkVersion::V2 && self.rng.below(8) == 0).then(|| {
            self.sent.signed += 1;
            let mut s = [0u8; 13];
            s.iter_mut().for_each(|b| *b = self.rng.byte());
            s
        });
        self.retargeted(version, id, h, &payload, signature, out);
    }

    /// The frame of message `id` with `payload`, parsed as the vehicle parses it (leniently: an
    /// enum value the dialect lacks is heard, an unknown command too), so that whatever the
    /// vehicle would act on is addressed elsewhere; a payload that does not parse as it is.
    fn retargeted(
        &mut self,
        version: MavlinkVersion,
        id: u32,
        h: MavHeader,
        payload: &[u8],
        signature: Option<[u8; 13]>,
        out: &mut Vec<u8>,
    ) {
        match parse_lenient(version, id, payload) {
            Ok(Lenient { mut message, unknown }) => {
                if let Some(t) = message.target_system_id_mut() {
                    *t = self.rng.elsewhere();
                    self.sent.parsed_retargeted += 1;
                }
                let mut buf = [0u8; 255];
                let mut n = message.ser(version, &mut buf);
                // The numbers the dialect does not define go out as they were drawn.
                for u in &unknown {
                    let at = usize::from(u.offset);
                    if let Some(f) = layout(id).and_then(|l| l.fields.iter().find(|f| f.offset == at)) {
                        buf[at..at + f.width].copy_from_slice(&u.raw.to_le_bytes()[..f.width]);
                        n = n.max(at + f.width);
                    }
                }
                raw_frame(version, id, h, &buf[..n], signature, out);
            }
            Err(_) => raw_frame(version, id, h, payload, signature, out),
        }
    }

    /// A well-formed message that would take the vehicle out of its flight if it obeyed it,
    /// addressed to someone else: a forced disarm, a mode change, land, take off, a tilted
    /// setpoint, a parameter that changes the thrust or the failsafe.
    fn dangerous(&mut self) -> MavMessage {
        let (target_system, target_component) = self.rng.not_the_autopilot();
        let long = |command, p: [f32; 7]| {
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: p[0],
                param2: p[1],
                param3: p[2],
                param7: p[6],
                command,
                target_system,
                target_component,
                ..COMMAND_LONG_DATA::default()
            })
        };
        let z = [0.0; 7];
        match self.rng.below(9) {
            0 => long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            1 => long(
                MavCmd::MAV_CMD_DO_SET_MODE,
                [1.0, 4.0, [3.0, 6.0][self.rng.below(2) as usize], 0.0, 0.0, 0.0, 0.0],
            ),
            2 => long(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            3 => long(MavCmd::MAV_CMD_NAV_LAND, z),
            4 => long(MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 520.0]),
            5 => MavMessage::COMMAND_INT(COMMAND_INT_DATA {
                command: MavCmd::MAV_CMD_NAV_LAND,
                target_system,
                target_component,
                ..COMMAND_INT_DATA::default()
            }),
            6 | 7 => {
                // 30° of roll, any thrust.
                let (s, c) = (15f32.to_radians().sin(), 15f32.to_radians().cos());
                MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
                    q: [c, s, 0.0, 0.0],
                    thrust: (self.rng.below(101) as f32) / 100.0,
                    target_system,
                    target_component,
                    ..SET_ATTITUDE_TARGET_DATA::default()
                })
            }
            _ => MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: 0.9,
                target_system,
                target_component,
                param_id: ["MPC_THR_HOVER", "QF_ATT_K3", "COM_OF_LOSS_T"][self.rng.below(3) as usize].into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            }),
        }
    }

    /// One hostile frame (or stretch of bytes) appended to `out`.
    fn frame(&mut self, out: &mut Vec<u8>) {
        self.sent.frames += 1;
        match self.rng.below(10) {
            9 => {
                self.sent.dangerous += 1;
                let m = self.dangerous();
                let h = self.rng.header();
                let version = if self.rng.below(4) == 0 { MavlinkVersion::V1 } else { MavlinkVersion::V2 };
                let _ = mavlink::write_versioned_msg(out, version, h, &m);
            }
            0..=2 => {
                self.sent.dialect_v2 += 1;
                self.dialect(MavlinkVersion::V2, out);
            }
            3 => {
                self.sent.dialect_v1 += 1;
                self.dialect(MavlinkVersion::V1, out);
            }
            4 => {
                // Any 24-bit id (almost all unknown), CRC-valid.
                self.sent.any_id += 1;
                let id = (self.rng.next() as u32) & 0xff_ffff;
                let payload = self.rng.payload(255);
                let h = self.rng.header();
                self.retargeted(MavlinkVersion::V2, id, h, &payload, None, out);
            }
            5 => {
                // A valid frame cut short (by at least one byte).
                self.sent.truncated += 1;
                let mut f = Vec::new();
                self.dialect(MavlinkVersion::V2, &mut f);
                let keep = self.rng.below(f.len() as u64) as usize;
                out.extend_from_slice(&f[..keep]);
            }
            6 | 7 => {
                self.sent.garbage += 1;
                let len = 1 + self.rng.below(280) as usize;
                let start = out.len();
                out.extend((0..len).map(|_| self.rng.byte()));
                match self.rng.below(3) {
                    0 => out[start] = mavlink::MAV_STX_V2,
                    1 => out[start] = mavlink::MAV_STX,
                    _ => {}
                }
            }
            _ => {
                // A real setpoint with 1–3 bits flipped in its payload or CRC.
                self.sent.flipped += 1;
                let start = out.len();
                out.extend_from_slice(&self.real);
                let span = self.real.len() - 10;
                for _ in 0..1 + self.rng.below(3) {
                    let bit = self.rng.below(8 * span as u64) as usize;
                    out[start + 10 + bit / 8] ^= 1 << (bit % 8);
                }
            }
        }
    }

    /// A datagram of one to four hostile frames.
    fn datagram(&mut self, out: &mut Vec<u8>) {
        out.clear();
        for _ in 0..1 + self.rng.below(4) {
            self.frame(out);
        }
        self.sent.datagrams += 1;
        self.sent.bytes += out.len() as u64;
    }
}

/// What the pilot saw.
#[derive(Default, Debug)]
struct Seen {
    /// Holding at `HOLD_Z_M` (the blast may start).
    holding: bool,
    z_m: f32,
    vz_mps: f32,
    /// During the blast:
    heartbeats: u64,
    heartbeats_not_offboard_armed: u64,
    max_heartbeat_gap_s: f64,
    max_altitude_error_m: f32,
    max_tilt_deg: f32,
    positions: u64,
    attitudes: u64,
    /// At the end:
    command_answered: bool,
    timesync_answered: bool,
}

struct Shared {
    seen: Mutex<Seen>,
    blasting: AtomicBool,
    finish: AtomicBool,
}

fn lock(s: &Shared) -> std::sync::MutexGuard<'_, Seen> {
    s.seen.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn command(command: MavCmd, p1: f32, p2: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        command,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::default()
    })
}

fn setpoint(thrust: f32) -> MavMessage {
    MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        q: [1.0, 0.0, 0.0, 0.0],
        thrust,
        target_system: 1,
        target_component: 1,
        ..SET_ATTITUDE_TARGET_DATA::default()
    })
}

fn encode(sequence: u8, m: &MavMessage) -> Vec<u8> {
    let mut buf = Vec::new();
    quadform_sim::link::codec::encode(MavHeader { system_id: 255, component_id: 190, sequence }, m, &mut buf);
    buf
}

/// The offboard client: reads MPC_THR_HOVER, streams setpoints, switches to OFFBOARD, arms,
/// climbs to 2 m and holds there with a PD on the vehicle's LOCAL_POSITION_NED (thrust through
/// the hover throttle), recording what it sees; at `finish`, asks for a message and a TIMESYNC.
fn pilot(socket: UdpSocket, vehicle: SocketAddr, shared: Arc<Shared>, deadline: Instant) -> Result<(), String> {
    let _ = socket.set_read_timeout(Some(Duration::from_millis(2)));
    let mut seq = 0u8;
    let mut send = |m: &MavMessage| {
        seq = seq.wrapping_add(1);
        let _ = socket.send_to(&encode(seq, m), vehicle);
    };
    let mut buf = [0u8; 4096];
    let mut frames = Vec::new();
    let mut hover: Option<f32> = None;
    let (mut offboard, mut armed) = (false, false);
    let start = Instant::now();
    let mut next_setpoint = start;
    let mut next_request = start;
    let mut last_heartbeat: Option<Instant> = None;
    let mut finish_sent: Option<Instant> = None;
    loop {
        let now = Instant::now();
        if now > deadline {
            return Err(format!("pilot: out of time (hover {hover:?}, offboard {offboard}, armed {armed})"));
        }
        if now >= next_request {
            next_request = now + Duration::from_millis(300);
            if hover.is_none() {
                send(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                    param_index: -1,
                    target_system: 1,
                    target_component: 1,
                    param_id: "MPC_THR_HOVER".into(),
                }));
            } else if now - start > Duration::from_millis(800) && !offboard {
                send(&command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 6.0));
            } else if offboard && !armed {
                send(&command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0));
            }
        }
        if shared.finish.load(Ordering::Relaxed) && finish_sent.is_none_or(|t| now - t > Duration::from_millis(300)) {
            finish_sent = Some(now);
            send(&command(MavCmd::MAV_CMD_REQUEST_MESSAGE, 148.0, 0.0)); // AUTOPILOT_VERSION
            send(&MavMessage::TIMESYNC(TIMESYNC_DATA { tc1: 0, ts1: 42 }));
        }
        if let Some(h) = hover {
            if now >= next_setpoint {
                next_setpoint += Duration::from_millis(20);
                let (z, vz) = {
                    let s = lock(&shared);
                    (s.z_m, s.vz_mps)
                };
                // Level, and a PD on altitude: thrust/weight = 1 + (2 e + 2.5 vz) / g.
                let thrust = if armed { h * (1.0 + (2.0 * (z - HOLD_Z_M) + 2.5 * vz) / 9.81) } else { 0.5 * h };
                send(&setpoint(thrust.clamp(0.3 * h, (1.8 * h).min(1.0))));
            }
        }
        let Ok((n, _)) = socket.recv_from(&mut buf) else { continue };
        frames.clear();
        decode_datagram(&buf[..n], &mut frames);
        let blasting = shared.blasting.load(Ordering::Relaxed);
        let mut s = lock(&shared);
        for f in &frames {
            let Inbound::Message { header, message, .. } = f else { continue };
            if header.system_id != 1 {
                continue;
            }
            match &**message {
                MavMessage::PARAM_VALUE(p)
                    if p.param_id.to_str().is_ok_and(|n| n.trim_end_matches('\0') == "MPC_THR_HOVER") =>
                {
                    hover.get_or_insert(p.param_value);
                }
                MavMessage::COMMAND_ACK(a) if a.result == MavResult::MAV_RESULT_ACCEPTED => match a.command {
                    MavCmd::MAV_CMD_DO_SET_MODE => offboard = true,
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => armed = true,
                    MavCmd::MAV_CMD_REQUEST_MESSAGE if finish_sent.is_some() => s.command_answered = true,
                    _ => {}
                },
                MavMessage::TIMESYNC(t) if t.ts1 == 42 && t.tc1 != 0 && finish_sent.is_some() => {
                    s.timesync_answered = true;
                }
                MavMessage::HEARTBEAT(hb) => {
                    let now = Instant::now();
                    if blasting {
                        s.heartbeats += 1;
                        if let Some(last) = last_heartbeat {
                            s.max_heartbeat_gap_s = s.max_heartbeat_gap_s.max((now - last).as_secs_f64());
                        }
                        let ok = hb.custom_mode == OFFBOARD_MODE
                            && hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                        s.heartbeats_not_offboard_armed += u64::from(!ok);
                    }
                    last_heartbeat = Some(now);
                }
                MavMessage::LOCAL_POSITION_NED(l) => {
                    s.z_m = l.z;
                    s.vz_mps = l.vz;
                    if armed && (l.z - HOLD_Z_M).abs() < 0.15 && l.vz.abs() < 0.2 {
                        s.holding = true;
                    }
                    if blasting {
                        s.positions += 1;
                        s.max_altitude_error_m = s.max_altitude_error_m.max((l.z - HOLD_Z_M).abs());
                    }
                }
                MavMessage::ATTITUDE_QUATERNION(q) if blasting => {
                    // Tilt: the angle between body z and world z, cos = 1 − 2 (x² + y²).
                    let c = (1.0 - 2.0 * (q.q2 * q.q2 + q.q3 * q.q3)).clamp(-1.0, 1.0);
                    s.attitudes += 1;
                    s.max_tilt_deg = s.max_tilt_deg.max(c.acos().to_degrees());
                }
                _ => {}
            }
        }
        if s.command_answered && s.timesync_answered {
            return Ok(());
        }
        if let Some(t) = finish_sent {
            if Instant::now() - t > Duration::from_secs(3) {
                return Err("pilot: no answer to the final command and TIMESYNC".into());
            }
        }
    }
}

/// The simulator process, killed when the test ends however it ends.
struct Sim {
    child: Child,
    stdout: PathBuf,
    stderr: PathBuf,
}

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn env_u64(name: &str) -> Option<u64> {
    let v = std::env::var(name).ok()?;
    let v = v.trim().replace('_', "");
    match v.strip_prefix("0x") {
        Some(hex) => u64::from_str_radix(hex, 16).ok(),
        None => v.parse().ok(),
    }
}

#[test]
fn a_live_vehicle_flies_its_setpoints_through_a_random_frame_blast() {
    let frames = env_u64("QF_RANDOM_FRAMES").unwrap_or(50_000);
    let rate = env_u64("QF_RANDOM_RATE").unwrap_or(20_000).max(1);
    let seed = env_u64("QF_RANDOM_SEED").unwrap_or_else(|| {
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(1, |d| d.as_nanos() as u64)
    });
    println!("hostile_udp: {frames} frames at up to {rate} frames/s, seed {seed:#x} (QF_RANDOM_SEED={seed:#x} repeats the frames)");

    let plan = common::free_plan(1);
    let ports = plan.vehicle(0);
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let stdout = dir.join(format!("hostile-udp-{}.out", std::process::id()));
    let stderr = dir.join(format!("hostile-udp-{}.err", std::process::id()));
    let file = |p: &PathBuf| std::fs::File::create(p).unwrap_or_else(|e| panic!("create {}: {e}", p.display()));
    let child = Command::new(env!("CARGO_BIN_EXE_quadform"))
        .args(["sim", "--vehicles", "1", "--duration-s", "3600"])
        .args(["--offboard-bind-base", &plan.offboard_bind_base.to_string()])
        .args(["--offboard-remote-base", &plan.offboard_remote_base.to_string()])
        .args(["--gcs-bind-base", &plan.gcs_bind_base.to_string()])
        .args(["--gcs-remote-port", &plan.gcs_remote_port.to_string()])
        .stdin(Stdio::null())
        .stdout(file(&stdout))
        .stderr(file(&stderr))
        .spawn()
        .unwrap_or_else(|e| panic!("spawn quadform sim: {e}"));
    let mut sim = Sim { child, stdout, stderr };

    // The offboard client listens where the vehicle streams (its offboard remote).
    let socket =
        UdpSocket::bind(ports.offboard_remote).unwrap_or_else(|e| panic!("bind {}: {e}", ports.offboard_remote));
    let shared =
        Arc::new(Shared { seen: Mutex::default(), blasting: AtomicBool::new(false), finish: AtomicBool::new(false) });
    let blast_s = frames as f64 / rate as f64;
    let deadline = Instant::now() + Duration::from_secs_f64(60.0 + 3.0 * blast_s);
    let pilot = {
        let shared = shared.clone();
        let to = ports.offboard_bind;
        std::thread::spawn(move || pilot(socket, to, shared, deadline))
    };
    let alive = |sim: &mut Sim| sim.child.try_wait().ok().flatten().is_none();

    // Wait until it holds at 2 m in OFFBOARD.
    let climb_deadline = Instant::now() + Duration::from_secs(40);
    while !lock(&shared).holding {
        assert!(Instant::now() < climb_deadline, "never held 2 m: {:?}", lock(&shared));
        assert!(alive(&mut sim) && !pilot.is_finished(), "the vehicle or the pilot stopped before the blast");
        std::thread::sleep(Duration::from_millis(50));
    }

    // Blast, paced at `rate`, from a socket of its own, at both links (one datagram in four at
    // the ground-station link).
    let blaster_socket = UdpSocket::bind("127.0.0.1:0").unwrap_or_else(|e| panic!("bind the blaster: {e}"));
    let mut blaster = Blaster::new(seed, encode(0, &setpoint(0.4)));
    let mut datagram = Vec::new();
    shared.blasting.store(true, Ordering::Relaxed);
    let t0 = Instant::now();
    while blaster.sent.frames < frames {
        blaster.datagram(&mut datagram);
        let to = if blaster.sent.datagrams.is_multiple_of(4) { ports.gcs_bind } else { ports.offboard_bind };
        let _ = blaster_socket.send_to(&datagram, to);
        let due = Duration::from_secs_f64(blaster.sent.frames as f64 / rate as f64);
        if let Some(ahead) = due.checked_sub(t0.elapsed()) {
            std::thread::sleep(ahead);
        }
        if blaster.sent.datagrams.is_multiple_of(4096) {
            assert!(alive(&mut sim), "the vehicle process died after {} frames", blaster.sent.frames);
        }
    }
    let blast = t0.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(500));
    shared.blasting.store(false, Ordering::Relaxed);
    shared.finish.store(true, Ordering::Relaxed);
    let flown = pilot.join().unwrap_or_else(|_| Err("the pilot panicked".into()));
    let seen = std::mem::take(&mut *lock(&shared));
    let sent = &blaster.sent;
    println!(
        "hostile_udp: sent {} frames in {} datagrams ({:.1} MB) in {blast:.1} s: {:.0} frames/s",
        sent.frames,
        sent.datagrams,
        sent.bytes as f64 / 1e6,
        sent.frames as f64 / blast
    );
    println!("hostile_udp: {sent:?}");
    println!("hostile_udp: the vehicle during the blast: {seen:?}");

    // Ctrl-C: the vehicle stops cleanly and prints its counters.
    assert!(alive(&mut sim), "the vehicle process died");
    // SAFETY: kill(2) with a pid this test spawned and still owns.
    let _ = unsafe { libc::kill(sim.child.id() as libc::pid_t, libc::SIGINT) };
    let stop_deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        if let Ok(Some(s)) = sim.child.try_wait() {
            break Some(s);
        }
        if Instant::now() > stop_deadline {
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let out = std::fs::read_to_string(&sim.stdout).unwrap_or_default();
    let err = std::fs::read_to_string(&sim.stderr).unwrap_or_default();
    let counters = out.lines().chain(err.lines()).find(|l| l.starts_with("frames:")).unwrap_or("(no counters)");
    println!("hostile_udp: the vehicle's report: {counters}");

    assert!(!err.contains("panicked") && !out.contains("panicked"), "the vehicle panicked:\n{err}");
    assert!(status.is_some_and(|s| s.success()), "the vehicle did not stop cleanly on Ctrl-C ({status:?}):\n{err}");
    assert_eq!(flown, Ok(()), "{seen:?}");
    assert!(seen.command_answered && seen.timesync_answered, "answers at the end: {seen:?}");
    let expected_heartbeats = (blast + 0.5).floor() as u64;
    assert!(seen.heartbeats + 1 >= expected_heartbeats, "heartbeats in {blast:.1} s: {seen:?}");
    assert!(seen.max_heartbeat_gap_s < 1.6, "a heartbeat gap of {:.2} s", seen.max_heartbeat_gap_s);
    assert_eq!(seen.heartbeats_not_offboard_armed, 0, "left OFFBOARD or disarmed: {seen:?}");
    assert!(seen.positions as f64 >= 20.0 * blast, "LOCAL_POSITION_NED kept coming: {seen:?}");
    assert!(seen.max_altitude_error_m < 0.5, "altitude off by {} m: {seen:?}", seen.max_altitude_error_m);
    assert!(seen.max_tilt_deg < 5.0, "tilted {}°: {seen:?}", seen.max_tilt_deg);
    // Its counters: it read the setpoints and dropped the garbage.
    let numbers: Vec<u64> = counters
        .split(|c: char| !c.is_ascii_digit())
        .filter(|s| !s.is_empty())
        .filter_map(|s| s.parse().ok())
        .collect();
    assert!(numbers.len() >= 2 && numbers[0] > 0 && numbers[1] > 0, "frames in and dropped: {counters}");
    let _ = std::fs::remove_file(&sim.stdout);
    let _ = std::fs::remove_file(&sim.stderr);
}
