//! Hostile telemetry into the sans-IO commander ([`Commander::on_message`]) from chosen peers
//! and arrival stamps, between its control ticks ([`Commander::step`]), while it flies three
//! simulated vehicles in-process ([`InProcess`]): from the start (preflight), or from the
//! formation phase (flown once; every input starts from a copy).
//!
//! The first byte chooses: bit 0, from the start or from the formation; bit 1, the rest is one
//! raw datagram from vehicle 1's link (the seed corpus: real telemetry frames, from
//! `examples/fuzz_seeds.rs`), or structured ([`Op`]s of [`Chunk`]s: CRC-valid frames of every
//! message type with hostile fields, raw bytes, truncations, bit flips, on any vehicle's link,
//! at any stamp within ±33 s of now).
//!
//! The bytes are decoded by the vehicle side's own codec (`decode_datagram`), as the shell
//! does. Asserts: nothing panics; every SET_ATTITUDE_TARGET the commander emits is finite, has
//! thrust in [0, 1] and a unit quaternion.
#![no_main]

use arbitrary::{Arbitrary, Unstructured};
use libfuzzer_sys::fuzz_target;
use mavlink::dialects::common::MavMessage;
use quadform::commander::flight::{CommanderConfig, Stage, Step};
use quadform::commander::inprocess::{nodes_for, InProcess, Indexed};
use quadform::mission::Mission;
use quadform_fuzz::{datagram, Chunk};
use quadform::commander::shell;
use quadform_sim::link::codec::decode_datagram;

const MISSION: &str = r#"
[mission]
name = "fuzz"
duration_s = 600.0
control_rate_hz = 50
physics_dt_s = 0.001
sample_rate_hz = 50

[airframe]
mass_kg = 0.6
inertia_kgm2 = [0.2, 0.2, 0.04]

[profile]
kind = "realistic"
thrust_to_weight = 2.5

[control]
k1 = 10.0
k2 = 10.0
k3 = 100.0
k4 = 30.0
approach_accel_mps2 = 3.0
centre_feedforward = "leader"

[formation]
leader = 1
topology = "complete"

[leader_trajectory]
kind = "fixed"
position_m = [0.0, 0.0, -2.0]

[ground]
z_m = 0.0

[[vehicle]]
id = 1
position_m = [0.0, 0.0, 0.0]

[[vehicle]]
id = 2
position_m = [2.0, 0.0, 0.0]
offset_m = [1.5, 0.0, 0.0]

[[vehicle]]
id = 3
position_m = [0.0, 2.0, 0.0]
offset_m = [0.0, 1.5, 0.0]
"#;

#[derive(Arbitrary, Debug)]
struct Op {
    /// Which vehicle's link the frames arrive on.
    peer: u8,
    /// Arrival stamp relative to now, ms (late, early, out of order).
    stamp_ms: i16,
    chunks: Vec<Chunk>,
    /// Control ticks to run after (0–2).
    ticks: u8,
}

fn start() -> InProcess {
    let m = Mission::parse(MISSION, "fuzz.toml").unwrap_or_else(|e| panic!("{e}"));
    InProcess::new(&m, nodes_for(&m, 3, m.attitude_gains), CommanderConfig::default())
}

fn in_formation() -> InProcess {
    let mut s = start();
    while s.commander.stage() != Stage::Formation && s.now_s < 30.0 {
        s.advance(false);
    }
    assert_eq!(s.commander.stage(), Stage::Formation, "the prelude reaches the formation");
    s
}

thread_local! {
    static FORMATION: InProcess = in_formation();
}

fn check(sent: &[(usize, MavMessage)]) {
    for (_, m) in sent {
        if let MavMessage::SET_ATTITUDE_TARGET(t) = m {
            let rest = [t.thrust, t.body_roll_rate, t.body_pitch_rate, t.body_yaw_rate];
            assert!(t.q.iter().chain(&rest).all(|v| v.is_finite()), "{t:?}");
            assert!((0.0..=1.0).contains(&t.thrust), "{t:?}");
            let norm = t.q.iter().map(|v| v * v).sum::<f32>().sqrt();
            assert!((norm - 1.0).abs() <= 1e-4, "|q| = {norm}: {t:?}");
        }
    }
}

/// Deliver `bytes` as if they arrived on `peer`'s link at `at_s` (decoded leniently, handed
/// over by the shell's own receive step).
fn deliver(s: &mut InProcess, at_s: f64, peer: usize, bytes: &[u8]) {
    let mut frames = Vec::new();
    decode_datagram(bytes, &mut frames);
    for f in &frames {
        shell::deliver(&mut s.commander, &mut s.unknown_values, at_s, Indexed::on_first_network(peer), f);
    }
}

/// Run `ticks` control ticks, checking each one's setpoints; false once the sequence ended.
fn ticks(s: &mut InProcess, ticks: u8) -> bool {
    for _ in 0..ticks {
        let step = loop {
            if let Some(step) = s.advance(false) {
                break step;
            }
        };
        check(&s.last_sent);
        if step == Step::Finished {
            return false;
        }
    }
    true
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else { return };
    let mut s = if mode & 1 == 1 { FORMATION.with(InProcess::clone) } else { start() };
    if mode & 2 == 0 {
        let now_s = s.now_s;
        deliver(&mut s, now_s, 0, rest);
        ticks(&mut s, 2);
        return;
    }
    let n = s.nodes.len();
    let mut u = Unstructured::new(rest);
    let mut bytes = Vec::new();
    for _ in 0..32 {
        let Ok(op) = Op::arbitrary(&mut u) else { break };
        datagram(&op.chunks, &mut bytes);
        let at_s = s.now_s + f64::from(op.stamp_ms) * 1e-3;
        deliver(&mut s, at_s, usize::from(op.peer) % n, &bytes);
        if !ticks(&mut s, op.ticks % 3) || u.is_empty() {
            break;
        }
    }
});
