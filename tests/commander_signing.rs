//! MAVLink 2 signing and anti-spoofing on the commander's side, in-process (the flight
//! sequence, the vehicles' protocol nodes and the signing unit, every frame encoded, signed
//! and checked as over UDP, on simulated time): a signed flight flies; a commander that needs
//! signatures refuses vehicles that do not sign, or sign with another key, and says so;
//! vehicles that need signatures ignore a commander that does not sign; replayed and forged
//! telemetry never reaches the formation.

mod common;

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use quadform::commander::flight::{CommanderConfig, Stage};
use quadform::commander::inprocess::{nodes_for, InProcess, SIGNING_EPOCH};
use quadform::mission::Mission;
use quadform_sim::link::codec::encode;
use quadform_sim::link::signing::{SecretKey, Signing};

/// The three-vehicle mission of tests/common (fly_udp, fly_failures), 6 s of formation, with
/// the leader's feed-forward as tests/commander_flight.rs flies it.
fn mission() -> Mission {
    let text = common::three_vehicle_mission("signing", 6.0)
        .replace("approach_accel_mps2 = 3.0", "approach_accel_mps2 = 3.0\ncentre_feedforward = \"leader\"");
    Mission::parse(&text, "signing.toml").unwrap_or_else(|e| panic!("{e}"))
}

fn key(b: u8) -> SecretKey {
    SecretKey::new([b; 32])
}

/// Three vehicles, each signing with `vehicle_key` (None: not signing), and a commander
/// signing with `commander_key`.
fn swarm(m: &Mission, vehicle_key: Option<&SecretKey>, commander_key: Option<&SecretKey>) -> InProcess {
    let config = CommanderConfig { preflight_timeout_s: 2.0, ..CommanderConfig::default() };
    let nodes = nodes_for(m, 3, m.attitude_gains)
        .into_iter()
        .map(|n| match vehicle_key {
            Some(k) => n.with_signing(k.clone(), SIGNING_EPOCH),
            None => n,
        })
        .collect();
    let s = InProcess::new(m, nodes, config);
    match commander_key {
        Some(k) => s.with_signing(k.clone()),
        None => s,
    }
}

#[test]
fn a_signed_flight_flies_the_mission_with_nothing_refused() {
    let m = mission();
    let k = key(7);
    let s = swarm(&m, Some(&k), Some(&k));
    let (flight, failure, s) = s.run(60.0, |_| false).unwrap_or_else(|| panic!("did not end"));
    assert_eq!(failure, None);
    let phases: Vec<&str> = flight.phases.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(phases, ["preflight", "parameters", "stream", "offboard", "arm", "formation", "land"]);
    let last = flight.result.ticks.last().unwrap_or_else(|| panic!("no ticks"));
    assert!(last.formation_error_m < 0.05, "formation error at the end {} m", last.formation_error_m);
    assert_eq!(s.refused.total(), 0, "the commander refused {}", s.refused);
    for n in &s.nodes {
        assert_eq!(n.stats.refused.total(), 0, "vehicle {} refused {}", n.system_id, n.stats.refused);
        assert!(n.stats.frames_in > 100, "vehicle {} took {} frames", n.system_id, n.stats.frames_in);
        assert!(!n.autopilot.armed() && n.vehicle.on_ground);
    }
    println!(
        "signed flight: formation error at the last tick {:.1e} m; vehicles took {} signed frames, refused 0",
        last.formation_error_m,
        s.nodes.iter().map(|n| n.stats.frames_in).sum::<u64>()
    );
}

#[test]
fn a_commander_that_needs_signatures_refuses_unsigned_vehicles_and_names_them() {
    let m = mission();
    let (flight, failure, s) =
        swarm(&m, None, Some(&key(7))).run(10.0, |_| false).unwrap_or_else(|| panic!("did not end"));
    let why = failure.unwrap_or_else(|| panic!("flew unsigned vehicles"));
    assert!(why.starts_with("no heartbeat from vehicle(s) 1, 2, 3 after 2 s"), "{why}");
    assert!(why.contains("refused frames from system id(s) 1, 2, 3 that were not signed"), "{why}");
    assert_eq!(flight.phases.len(), 1, "only preflight");
    assert!(s.refused.unsigned > 100 && s.refused.bad_signature == 0, "{}", s.refused);
    assert!(s.ever_armed.iter().all(|a| !a), "nothing armed");
    println!("unsigned vehicles: {why}\n  refused {}", s.refused);
}

#[test]
fn a_commander_refuses_vehicles_signing_with_another_key() {
    let m = mission();
    let (_, failure, s) =
        swarm(&m, Some(&key(1)), Some(&key(2))).run(10.0, |_| false).unwrap_or_else(|| panic!("did not end"));
    let why = failure.unwrap_or_else(|| panic!("flew vehicles with another key"));
    assert!(why.starts_with("no heartbeat from vehicle(s) 1, 2, 3"), "{why}");
    assert!(s.refused.bad_signature > 100 && s.refused.unsigned == 0, "{}", s.refused);
    assert!(s.ever_armed.iter().all(|a| !a), "nothing armed");
    println!("another key: commander refused {}", s.refused);
}

#[test]
fn vehicles_that_need_signatures_ignore_an_unsigned_commander() {
    let m = mission();
    // The commander hears the (signed) vehicles, but they act on nothing it says: no parameter
    // is answered, so the flight stops before anything arms.
    let (flight, failure, s) =
        swarm(&m, Some(&key(7)), None).run(30.0, |_| false).unwrap_or_else(|| panic!("did not end"));
    let why = failure.unwrap_or_else(|| panic!("flew signing vehicles unsigned"));
    assert!(flight.phases.iter().all(|p| p.name != "arm"), "{why}");
    assert!(s.ever_armed.iter().all(|a| !a), "nothing armed: {why}");
    for n in &s.nodes {
        assert!(n.stats.refused.unsigned > 10, "vehicle {}: {}", n.system_id, n.stats.refused);
        assert_eq!(n.stats.frames_in, 0, "vehicle {} decoded an unsigned frame", n.system_id);
    }
    println!("unsigned commander: {why}; vehicle 1 refused {}", s.nodes[0].stats.refused);
}

#[test]
fn replayed_and_forged_telemetry_never_reaches_the_formation() {
    let m = mission();
    let k = key(7);
    let mut s = swarm(&m, Some(&k), Some(&k));
    while s.commander.stage() != Stage::Formation && s.now_s < 30.0 {
        s.advance(false);
    }
    assert_eq!(s.commander.stage(), Stage::Formation);
    // A forger with the key (a second vehicle 3 elsewhere, or a stolen key) on another address:
    // validly signed, but from the wrong peer. A forger without it: signed with another key.
    let mut with_key = Signing::new(k.clone(), 0);
    let mut without = Signing::new(key(8), 0);
    let forged = |signing: &mut Signing, now_s: f64, sequence: u8| {
        let m = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: (now_s * 1000.0) as u32,
            x: 30.0,
            z: -20.0,
            ..LOCAL_POSITION_NED_DATA::default()
        });
        let mut b = Vec::new();
        encode(MavHeader { system_id: 3, component_id: 1, sequence }, &m, &mut b);
        signing.sign(SIGNING_EPOCH + (now_s * 1e5) as u64 + 1_000, &mut b, 0);
        b
    };
    let mut replays = 0;
    let mut forged_sent = 0;
    let end_s = s.now_s + 3.0;
    let mut n: u8 = 0;
    let mut replayed = std::collections::HashSet::new();
    while s.now_s < end_s {
        // Each tick: a replay of what vehicle 3 sent since the last one (on its own address),
        // and two forgeries claiming vehicle 3 from a stranger's address (peer 99).
        let copies: Vec<Vec<u8>> = s
            .pending()
            .iter()
            .filter(|(i, _, b)| *i == 2 && !replayed.contains(b))
            .map(|(_, _, b)| b.clone())
            .collect();
        if s.advance(false).is_none() {
            continue;
        }
        for c in copies {
            replayed.insert(c.clone());
            s.inject(2, c);
            replays += 1;
        }
        n = n.wrapping_add(1);
        let now = s.now_s;
        s.inject(99, forged(&mut with_key, now, n));
        s.inject(99, forged(&mut without, now, n));
        forged_sent += 2;
    }
    // One more tick takes what was injected last.
    while s.advance(false).is_none() {}
    let rejected = s.commander.rejected();
    println!(
        "replayed {replays} frames of vehicle 3 on its own address: {} refused as replays; {forged_sent} forged \
         frames claiming vehicle 3 from another address (half signed with the key): {} dropped for their address",
        s.refused.replay, rejected.other_peer
    );
    assert_eq!(s.refused.replay, replays, "every replayed frame refused, and no real one");
    assert_eq!(s.refused.bad_signature, 0, "a frame from the wrong address is never even checked");
    assert_eq!(rejected.other_peer, forged_sent, "every forgery dropped for its address");
    // Vehicle 3 flew its slot throughout: the forged 30 m north never reached the formation.
    let worst = s.commander.status(s.now_s).formation_error_m.unwrap_or(f64::NAN);
    assert!(worst < 0.05, "formation error {worst} m");
}
