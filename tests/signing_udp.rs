//! MAVLink 2 signing against the `quadform sim` binary over real loopback UDP, driven with the
//! real mavlink crate and the signing unit as the client: a vehicle started with
//! `--signing-key` ignores unsigned and wrongly signed commands and setpoints, answers a
//! correctly signed command with a signed COMMAND_ACK, and refuses a byte-for-byte replay of
//! an accepted frame; a bad key file is refused with exit 2, naming the file.
//!
//! Ports come from `common::free_plan` (a port block locked for the test, see `common::reserve_port_block`).

mod common;

use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use quadform_sim::link::codec::{for_each_frame, Inbound};
use quadform_sim::link::signing::{timestamp_10us, SecretKey, Signing, Verdict};

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("signing-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::create_dir_all(&dir);
    dir
}

fn wall() -> u64 {
    timestamp_10us(SystemTime::now().duration_since(UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64()))
}

/// Kills and reaps the simulator when dropped (a failed assertion leaves nothing running).
struct Sim(Child);

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The offboard client of vehicle 1: listens where the vehicle sends, signs (or not) what it
/// sends, and verifies what it receives with the right key.
struct Client {
    socket: UdpSocket,
    vehicle: SocketAddr,
    sequence: u8,
    /// The verifier with the vehicle's key (what a ground station with the key does).
    verifier: Signing,
}

impl Client {
    fn encode(&mut self, m: &MavMessage, signer: Option<&mut Signing>) -> Vec<u8> {
        let mut b = Vec::new();
        quadform_sim::link::codec::encode(
            MavHeader { system_id: 255, component_id: 190, sequence: self.sequence },
            m,
            &mut b,
        );
        self.sequence = self.sequence.wrapping_add(1);
        if let Some(s) = signer {
            assert!(s.sign(wall(), &mut b, 0));
        }
        b
    }

    fn send(&mut self, m: &MavMessage, signer: Option<&mut Signing>) -> Vec<u8> {
        let b = self.encode(m, signer);
        let _ = self.socket.send_to(&b, self.vehicle);
        b
    }

    /// Every frame received for `wait`: (verdict under the right key, message).
    fn collect(&mut self, wait: Duration) -> Vec<(Verdict, MavMessage)> {
        let deadline = Instant::now() + wait;
        let mut out = Vec::new();
        let mut buf = [0u8; 4096];
        while Instant::now() < deadline {
            let Ok((n, _)) = self.socket.recv_from(&mut buf) else { continue };
            let mut frames = Vec::new();
            for_each_frame(&buf[..n], |bytes, _| frames.push(bytes.to_vec()));
            for f in frames {
                let verdict = self.verifier.verify(wall(), &f);
                let mut decoded = Vec::new();
                quadform_sim::link::codec::decode_datagram(&f, &mut decoded);
                for d in decoded {
                    if let Inbound::Message { message, .. } = d {
                        out.push((verdict, *message));
                    }
                }
            }
        }
        out
    }

    /// The ACKs of `cmd` received for `wait`, with their verdicts.
    fn acks(&mut self, cmd: MavCmd, wait: Duration) -> Vec<(Verdict, MavResult)> {
        self.collect(wait)
            .into_iter()
            .filter_map(|(v, m)| match m {
                MavMessage::COMMAND_ACK(a) if a.command == cmd => Some((v, a.result)),
                _ => None,
            })
            .collect()
    }
}

fn command(command: MavCmd, p: [f32; 7]) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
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
        type_mask: AttitudeTargetTypemask::from_bits_truncate(7),
        ..SET_ATTITUDE_TARGET_DATA::default()
    })
}

const ARM: MavCmd = MavCmd::MAV_CMD_COMPONENT_ARM_DISARM;
const SET_MODE: MavCmd = MavCmd::MAV_CMD_DO_SET_MODE;
/// DO_SET_MODE OFFBOARD (custom mode enabled, PX4 main mode 6).
const OFFBOARD: [f32; 7] = [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0];
const QUIET: Duration = Duration::from_millis(700);

#[test]
fn a_signing_vehicle_obeys_only_correctly_signed_fresh_frames_and_signs_its_own() {
    let dir = scratch("udp");
    let key_path = dir.join("key");
    let key_bytes: [u8; 32] = core::array::from_fn(|i| (i as u8).wrapping_mul(37).wrapping_add(11));
    let _ = std::fs::write(&key_path, key_bytes);
    let key = SecretKey::new(key_bytes);
    let plan = common::free_plan(1);
    let v = plan.vehicle(0);
    let socket = UdpSocket::bind(v.offboard_remote).unwrap_or_else(|e| panic!("bind {}: {e}", v.offboard_remote));
    let _ = socket.set_read_timeout(Some(Duration::from_millis(20)));
    let child = Command::new(env!("CARGO_BIN_EXE_quadform"))
        .args(["sim", "--vehicles", "1", "--duration-s", "60", "--signing-key"])
        .arg(&key_path)
        .args(["--offboard-bind-base", &plan.offboard_bind_base.to_string()])
        .args(["--offboard-remote-base", &plan.offboard_remote_base.to_string()])
        .args(["--gcs-bind-base", &plan.gcs_bind_base.to_string()])
        .args(["--gcs-remote-port", &plan.gcs_remote_port.to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("spawn quadform sim: {e}"));
    let mut sim = Sim(child);
    let mut c = Client { socket, vehicle: v.offboard_bind, sequence: 0, verifier: Signing::new(key.clone(), 0) };
    let mut signer = Signing::new(key.clone(), 0);
    let mut wrong = Signing::new(SecretKey::new([0x5A; 32]), 0);

    // Everything the vehicle sends is signed with the key, and fresh.
    let first = c.collect(Duration::from_millis(1500));
    let heartbeats = first.iter().filter(|(_, m)| matches!(m, MavMessage::HEARTBEAT(_))).count();
    assert!(heartbeats >= 1, "no heartbeat in 1.5 s");
    let bad: Vec<_> = first.iter().filter(|(v, _)| *v != Verdict::Accepted).collect();
    assert!(bad.is_empty(), "{} of {} frames not correctly signed: {:?}", bad.len(), first.len(), bad.first());
    println!("telemetry: {} frames in 1.5 s, every one signed with the key and fresh", first.len());

    // Unsigned ARM: ignored.
    c.send(&command(ARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), None);
    assert_eq!(c.acks(ARM, QUIET), [], "an unsigned ARM was answered");
    // Wrong key ARM: ignored.
    c.send(&command(ARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), Some(&mut wrong));
    assert_eq!(c.acks(ARM, QUIET), [], "an ARM signed with another key was answered");

    // Unsigned (and wrongly signed) setpoints are not a setpoint stream: OFFBOARD, asked for
    // with a correct signature while they flow, is refused as with no stream at all.
    for k in 0..25 {
        c.send(&setpoint(0.3), None);
        c.send(&setpoint(0.3), if k % 2 == 0 { Some(&mut wrong) } else { None });
        std::thread::sleep(Duration::from_millis(20));
    }
    c.send(&command(SET_MODE, OFFBOARD), Some(&mut signer));
    let refused = c.acks(SET_MODE, QUIET);
    assert_eq!(refused.len(), 1, "{refused:?}");
    assert_eq!(refused[0].0, Verdict::Accepted, "the ACK is signed");
    assert_ne!(refused[0].1, MavResult::MAV_RESULT_ACCEPTED, "OFFBOARD with only unsigned setpoints");
    // Correctly signed setpoints are a stream: the same request is accepted.
    for _ in 0..25 {
        c.send(&setpoint(0.3), Some(&mut signer));
        std::thread::sleep(Duration::from_millis(20));
    }
    c.send(&command(SET_MODE, OFFBOARD), Some(&mut signer));
    let accepted = c.acks(SET_MODE, QUIET);
    assert_eq!(accepted, [(Verdict::Accepted, MavResult::MAV_RESULT_ACCEPTED)], "signed OFFBOARD");

    // A correctly signed REQUEST_MESSAGE is answered (a signed ACK)…
    let request = command(MavCmd::MAV_CMD_REQUEST_MESSAGE, [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let sent = c.send(&request, Some(&mut signer));
    let acks = c.acks(MavCmd::MAV_CMD_REQUEST_MESSAGE, QUIET);
    assert_eq!(acks, [(Verdict::Accepted, MavResult::MAV_RESULT_ACCEPTED)], "signed command");
    // …and the same bytes again, a replay, are not.
    let _ = c.socket.send_to(&sent, c.vehicle);
    assert_eq!(c.acks(MavCmd::MAV_CMD_REQUEST_MESSAGE, QUIET), [], "a replay was answered");
    // Nor a replay of an older accepted frame after newer ones.
    let old = c.encode(&request, Some(&mut signer));
    c.send(&command(MavCmd::MAV_CMD_REQUEST_MESSAGE, [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), Some(&mut signer));
    assert_eq!(c.acks(MavCmd::MAV_CMD_REQUEST_MESSAGE, QUIET).len(), 1, "the newer one is answered");
    let _ = c.socket.send_to(&old, c.vehicle);
    assert_eq!(c.acks(MavCmd::MAV_CMD_REQUEST_MESSAGE, QUIET), [], "an older frame after a newer one");

    // The vehicle counted every refusal: SIGINT makes it stop and report.
    let pid = sim.0.id().to_string();
    let _ = Command::new("kill").args(["-INT", &pid]).status();
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline && sim.0.try_wait().ok().flatten().is_none() {
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut stdout = String::new();
    if let Some(mut o) = sim.0.stdout.take() {
        let _ = std::io::Read::read_to_string(&mut o, &mut stdout);
    }
    let line = stdout.lines().find(|l| l.starts_with("signing: refused")).unwrap_or_else(|| panic!("{stdout}"));
    println!("quadform sim: {line}");
    let numbers: Vec<u64> = line.split_whitespace().filter_map(|w| w.parse().ok()).collect();
    assert_eq!(numbers.len(), 4, "{line}");
    let (unsigned, bad, replay) = (numbers[0], numbers[1], numbers[2]);
    // 1 ARM, 25 setpoints and 12 more; 1 ARM and 13 setpoints with another key.
    assert!(unsigned >= 38, "{line}");
    assert!(bad >= 14, "{line}");
    assert_eq!(replay, 2, "{line}");
}

#[test]
fn a_bad_key_file_is_refused_with_exit_2_naming_it() {
    let dir = scratch("keys");
    let mission = Path::new(env!("CARGO_MANIFEST_DIR")).join("mission/paper-udp.toml");
    let cases: [(&str, Vec<u8>, &str); 4] = [
        ("short", vec![1; 31], "holds 31 bytes"),
        ("long", vec![1; 33], "holds 33 bytes"),
        ("nothex", format!("{}xy\n", "ab".repeat(31)).into_bytes(), "not hex: byte 62 is 'x'"),
        ("empty", Vec::new(), "holds 0 bytes"),
    ];
    for (name, contents, says) in &cases {
        let path = dir.join(name);
        let _ = std::fs::write(&path, contents);
        for args in [vec!["sim", "--vehicles", "1", "--duration-s", "1"], vec!["fly", "--quiet"]] {
            let mut cmd = Command::new(env!("CARGO_BIN_EXE_quadform"));
            cmd.args(&args).arg("--signing-key").arg(&path);
            if args[0] == "fly" {
                cmd.arg(&mission);
            }
            let out = cmd.output().unwrap_or_else(|e| panic!("run quadform: {e}"));
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{} {name}: {stderr}", args[0]);
            assert!(stderr.contains(&format!("--signing-key {}", path.display())) && stderr.contains(says), "{stderr}");
            assert!(!stderr.contains("panicked"), "{stderr}");
        }
    }
    let missing = dir.join("no-such-key");
    let out = Command::new(env!("CARGO_BIN_EXE_quadform"))
        .args(["sim", "--vehicles", "1", "--signing-key"])
        .arg(&missing)
        .output()
        .unwrap_or_else(|e| panic!("run quadform: {e}"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("cannot read it"), "{stderr}");
}
