//! The commander lost mid-flight, and a new one taking over: mission/paper-udp.toml (the paper's
//! five realistic vehicles on the 1 m circle) flown in-process by the real sans-IO commander and
//! the real simulated vehicles over encoded MAVLink, on simulated time.
//!
//! "Killed" is every link cut both ways at once: from the vehicles' side that is exactly a
//! commander that died (nothing more arrives), and it lets the test watch the vehicles' true
//! states — the failsafe's timing, the touchdown speeds, the distances between vehicles — which
//! no telemetry would show as exactly. tests/fly_failures.rs SIGKILLs a real commander process.

use mavlink::dialects::common::MavMessage;
use nalgebra::{UnitQuaternion, Vector3};
use quadform::commander::flight::{Commander, CommanderConfig, Stage};
use quadform::commander::inprocess::{nodes_for, InProcess};
use quadform::mission::Mission;

/// mission/paper-udp.toml; `QF_LOSS_T=S` in the environment flies it with another
/// `[limits] offboard_loss_timeout_s` (how docs/reliability.md's sweep was measured).
fn paper_udp() -> Mission {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("mission/paper-udp.toml");
    let mut m = Mission::load(&path).unwrap_or_else(|e| panic!("{e}"));
    if let Some(t) = std::env::var("QF_LOSS_T").ok().and_then(|t| t.parse().ok()) {
        m.limits.offboard_loss_timeout_s = Some(t);
    }
    m
}

fn swarm(m: &Mission) -> InProcess {
    InProcess::new(m, nodes_for(m, m.vehicle_count(), m.attitude_gains), CommanderConfig::for_mission(m))
}

fn mission_t(s: &InProcess) -> f64 {
    if s.commander.stage() == Stage::Formation {
        s.commander.status(s.now_s).mission_t_s.unwrap_or(0.0)
    } else {
        0.0
    }
}

/// Fly until mission time `t_s` on the circle, then cut every link. Returns the swarm at the cut.
fn fly_then_kill(m: &Mission, t_s: f64) -> InProcess {
    let mut s = swarm(m);
    while mission_t(&s) < t_s {
        assert!(s.now_s < 60.0, "never reached mission time {t_s}");
        s.advance(false);
    }
    s.silent.iter_mut().for_each(|x| *x = true);
    s
}

fn min_pairwise_m(s: &InProcess) -> f64 {
    let p: Vec<Vector3<f64>> = s.nodes.iter().map(|n| n.vehicle.state.position_m).collect();
    let mut best = f64::INFINITY;
    for i in 0..p.len() {
        for j in (i + 1)..p.len() {
            best = best.min((p[i] - p[j]).norm());
        }
    }
    best
}

#[test]
fn a_killed_commanders_vehicles_fail_safe_in_time_and_land_gently_apart() {
    let m = paper_udp();
    let mut s = fly_then_kill(&m, 15.0);
    let killed_s = s.now_s;
    let loss_t = s.nodes[0].autopilot.params().offboard_loss_timeout_s;
    let n = s.nodes.len();
    let mut failsafe_at = vec![None; n];
    let mut touchdown_mps = vec![None; n];
    let mut last_vz = vec![0.0; n];
    let mut closest = f64::INFINITY;
    let at_kill = min_pairwise_m(&s);
    let kill_positions: Vec<Vector3<f64>> = s.nodes.iter().map(|x| x.vehicle.state.position_m).collect();
    let mut drift_m: f64 = 0.0;
    while s.nodes.iter().any(|x| x.autopilot.armed()) {
        assert!(s.now_s - killed_s < 60.0, "not all disarmed 60 s after the kill");
        s.advance(false);
        closest = closest.min(min_pairwise_m(&s));
        for (x, p0) in s.nodes.iter().zip(&kill_positions) {
            let d = x.vehicle.state.position_m - p0;
            drift_m = drift_m.max(Vector3::new(d.x, d.y, 0.0).norm());
        }
        for (i, node) in s.nodes.iter().enumerate() {
            if node.autopilot.failsafe_active() {
                failsafe_at[i].get_or_insert(s.now_s - killed_s);
            }
            if node.vehicle.on_ground {
                touchdown_mps[i].get_or_insert(last_vz[i]);
            } else {
                last_vz[i] = node.vehicle.state.velocity_mps.z;
            }
        }
    }
    let down_s = s.now_s - killed_s;
    for i in 0..n {
        let f = failsafe_at[i].unwrap_or_else(|| panic!("vehicle {} never failed safe", i + 1));
        let v = touchdown_mps[i].unwrap_or_else(|| panic!("vehicle {} never touched down", i + 1));
        println!("vehicle {}: failsafe {f:.3} s after the kill, touchdown at {v:.3} m/s", i + 1);
        assert!(f <= loss_t + 0.01, "vehicle {} failed safe {f} s after the kill (COM_OF_LOSS_T {loss_t} s)", i + 1);
        assert!(v > 0.0 && v < 1.0, "vehicle {} touched down at {v} m/s (must be < 1 m/s)", i + 1);
    }
    println!(
        "closest two vehicles: {closest:.3} m (at the kill {at_kill:.3} m); carried up to {drift_m:.1} m sideways \
         on the last setpoint and the braking; all disarmed {down_s:.1} s after"
    );
    // The paper's slots are 0.5 m from the leader, flown at 3.1 m/s on the circle. Each vehicle
    // flies its last setpoint for COM_OF_LOSS_T, then brakes and holds where it is. With PX4's
    // default 1 s, small differences in the last setpoints carried two to 0.17 m: the mission
    // sets 0.3 s ([limits] offboard_loss_timeout_s, written by the commander), and they stay
    // about as far apart as they flew. 0.3 m would be rotor to rotor for these 0.6 kg vehicles.
    assert!(closest > 0.3, "two vehicles came within {closest} m");
}

/// The angle between two attitudes, degrees.
fn angle_deg(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b).to_degrees()
}

#[test]
fn a_restarted_commander_takes_over_the_vehicles_in_the_air_without_a_jump() {
    let m = paper_udp();
    let mut s = fly_then_kill(&m, 15.0);
    // 7 s later: each vehicle held for COM_FAIL_ACT_T and is now landing on its own.
    let restart_s = s.now_s + 7.0;
    while s.now_s < restart_s {
        s.advance(false);
    }
    assert!(s.nodes.iter().all(|x| x.autopilot.armed() && x.autopilot.failsafe_active() && !x.vehicle.on_ground));
    let sinking: Vec<f64> = s.nodes.iter().map(|x| x.vehicle.state.velocity_mps.z).collect();
    assert!(sinking.iter().all(|&vz| vz > 0.5), "landing on the failsafe at the restart: {sinking:?}");

    // Without --resume a new commander refuses them, saying how to take them over.
    let refusing: Commander<quadform::commander::inprocess::Indexed> =
        Commander::new(&m, CommanderConfig::for_mission(&m), Vec::new());
    let kept = std::mem::replace(&mut s.commander, refusing);
    s.silent.iter_mut().for_each(|x| *x = false);
    let t0 = s.now_s;
    while s.now_s < t0 + 1.0 && s.advance(false) != Some(quadform::commander::flight::Step::Finished) {}
    let (_, why) = s.commander.finish(s.now_s);
    let why = why.unwrap_or_else(|| panic!("a commander without --resume took over flying vehicles"));
    assert!(why.contains("already armed") && why.contains("--resume"), "{why}");
    drop(kept);

    // With --resume: taken over.
    let config = CommanderConfig { resume: true, ..CommanderConfig::for_mission(&m) };
    s.commander = Commander::new(&m, config, Vec::new());
    let n = s.nodes.len();
    let mut asked_offboard_s = None;
    let mut worst_tilt_jump_deg: f64 = 0.0;
    let mut worst_thrust = (1.0f64, 0.0f64);
    let mut worst_accel_mps2: f64 = 0.0;
    let mut accel_before_mps2: f64 = 0.0;
    let mut prev_v: Vec<Vector3<f64>> = s.nodes.iter().map(|x| x.vehicle.state.velocity_mps).collect();
    let mut prev_t = s.now_s;
    let mut formed_s: Option<f64> = None;
    let mut held_m: f64 = 0.0;
    let mut end_error_m = f64::NAN;
    loop {
        assert!(s.now_s < restart_s + 70.0, "the resumed flight did not end");
        let step = s.advance(false);
        if step.is_none() {
            continue;
        }
        if step == Some(quadform::commander::flight::Step::Finished) {
            break;
        }
        let stage = s.commander.stage();
        if asked_offboard_s.is_none() && stage == Stage::Offboard {
            asked_offboard_s = Some(s.now_s);
        }
        // The vehicles' own acceleration, tick to tick.
        let dt = s.now_s - prev_t;
        let mut a_max: f64 = 0.0;
        for (i, node) in s.nodes.iter().enumerate() {
            let v = node.vehicle.state.velocity_mps;
            a_max = a_max.max(((v - prev_v[i]) / dt).norm());
            prev_v[i] = v;
        }
        prev_t = s.now_s;
        let since = asked_offboard_s.map(|t| s.now_s - t);
        match since {
            None => accel_before_mps2 = accel_before_mps2.max(a_max),
            Some(x) if x <= 2.0 => {
                worst_accel_mps2 = worst_accel_mps2.max(a_max);
                // Every setpoint of the take-over: the attitude each vehicle already has, and
                // about hover thrust.
                for (i, msg) in &s.last_sent {
                    if let MavMessage::SET_ATTITUDE_TARGET(t) = msg {
                        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                            f64::from(t.q[0]),
                            f64::from(t.q[1]),
                            f64::from(t.q[2]),
                            f64::from(t.q[3]),
                        ));
                        worst_tilt_jump_deg =
                            worst_tilt_jump_deg.max(angle_deg(&q, &s.nodes[*i].vehicle.state.attitude));
                        let th = f64::from(t.thrust);
                        worst_thrust = (worst_thrust.0.min(th), worst_thrust.1.max(th));
                    }
                }
            }
            _ => {}
        }
        if stage == Stage::Formation {
            // Against the mission's own slots (the commander's figure is against the faded ones).
            let t = mission_t(&s);
            let e = mission_error_m(&m, &s, t);
            if e < 0.05 {
                formed_s.get_or_insert(t);
            }
            if t >= SETTLED_BY_S && t <= m.duration_s {
                held_m = held_m.max(e);
            }
            if t <= m.duration_s {
                end_error_m = e;
            }
        }
    }
    let (flight, failure) = s.commander.finish(s.now_s);
    assert_eq!(failure, None, "the resumed flight failed: {:?}", flight.events);
    let asked = asked_offboard_s.unwrap_or_else(|| panic!("never asked for OFFBOARD"));
    println!(
        "take-over: OFFBOARD asked {:.2} s after the restart; in the 2 s after it, setpoints within {worst_tilt_jump_deg:.2}° \
         of each vehicle's attitude, thrust {:.3}–{:.3}; vehicle acceleration ≤ {worst_accel_mps2:.2} m/s² \
         (≤ {accel_before_mps2:.2} m/s² on the failsafe before); every vehicle within 5 cm of its mission reference at mission time {:?} s, \
         within {:.2} cm from mission time {SETTLED_BY_S} s to the end; at the end {:.2} cm",
        asked - restart_s,
        worst_thrust.0,
        worst_thrust.1,
        formed_s,
        held_m * 100.0,
        end_error_m * 100.0
    );
    assert!(worst_tilt_jump_deg < 3.0, "a setpoint {worst_tilt_jump_deg}° from the vehicle's attitude");
    assert!(worst_thrust.0 > 0.3 && worst_thrust.1 < 0.5, "thrust {worst_thrust:?} (hover 0.4)");
    assert!(worst_accel_mps2 < 1.5, "a vehicle accelerated at {worst_accel_mps2} m/s² as it was taken over");
    assert!(formed_s.is_some_and(|t| t < SETTLED_BY_S), "formed at {formed_s:?}");
    assert!(held_m < 0.05, "{held_m}");
    assert!(end_error_m < 0.05, "{end_error_m}");
    assert!(phase_names(&flight).iter().all(|p| *p != "arm"), "no arming on a take-over");
    assert!(s.nodes.iter().all(|x| !x.autopilot.armed() && x.vehicle.on_ground), "all landed at the end");
    assert_eq!(flight.setpoints_sent.len(), n);
}

/// The take-over's fade is over and the vehicles are on the mission by then, mission time, s:
/// they drifted ~15 m on the last setpoint before their failsafe held them, and the fade of
/// 15 m at 1 m/s² takes 9.3 s.
const SETTLED_BY_S: f64 = 12.0;

fn phase_names(f: &quadform::commander::flight::Flight) -> Vec<&str> {
    f.phases.iter().map(|p| p.name.as_str()).collect()
}

/// The largest distance of a vehicle from where the mission puts it at mission time `t_s` (the
/// leader's trajectory plus its slot), m, from the vehicles' true states.
fn mission_error_m(m: &Mission, s: &InProcess, t_s: f64) -> f64 {
    let r = m.trajectory.sample(t_s).position_m;
    s.nodes
        .iter()
        .zip(&m.vehicles)
        .map(|(x, v)| (x.vehicle.state.position_m - r - v.offset_m).norm())
        .fold(0.0, f64::max)
}

/// Kill vehicle `victim` (mission index) on the circle at mission time 15 s: the commander must
/// notice within 1.5 s, say so, take it out of the consensus, and fly the rest of the mission
/// with the others in formation.
fn a_killed_vehicle_is_noticed_and_the_others_re_centre(victim: usize) -> (f64, f64, f64) {
    let m = paper_udp();
    let mut s = swarm(&m);
    let mut killed_s = None;
    let mut after: Vec<(f64, f64)> = Vec::new();
    let mut off_mission: Vec<(f64, f64)> = Vec::new();
    loop {
        assert!(s.now_s < 90.0, "the flight did not end");
        let step = s.advance(false);
        if step.is_none() {
            continue;
        }
        if step == Some(quadform::commander::flight::Step::Finished) {
            break;
        }
        let t = mission_t(&s);
        if killed_s.is_none() && t >= 15.0 {
            s.silent[victim] = true;
            // The vehicle is gone: its state no longer matters, and it never comes back.
            killed_s = Some(s.now_s);
        }
        if let Some(k) = killed_s.filter(|_| s.commander.stage() == Stage::Formation) {
            let r = m.trajectory.sample(mission_t(&s)).position_m;
            let on_mission = s
                .nodes
                .iter()
                .zip(&m.vehicles)
                .enumerate()
                .filter(|(i, _)| *i != victim)
                .map(|(_, (x, v))| (x.vehicle.state.position_m - r - v.offset_m).norm())
                .fold(0.0, f64::max);
            after.push((s.now_s - k, survivors_error_m(&m, &s, victim)));
            off_mission.push((s.now_s - k, on_mission));
        }
    }
    let (flight, failure) = s.commander.finish(s.now_s);
    assert_eq!(failure, None, "the others finish the mission: {:?}", flight.events);
    let killed_s = killed_s.unwrap_or_else(|| panic!("never killed"));
    let id = m.vehicles[victim].system_id;
    let event = flight
        .events
        .iter()
        .find(|e| e.vehicle == Some(id) && e.text.contains("left the formation"))
        .unwrap_or_else(|| panic!("vehicle {id}'s loss was not reported: {:?}", flight.events));
    let noticed_s = event.t_s - killed_s;
    let worst_after_3s = after.iter().filter(|(dt, _)| *dt >= 3.0).map(|(_, e)| *e).fold(0.0, f64::max);
    let worst_transient = after.iter().map(|(_, e)| *e).fold(0.0, f64::max);
    let back_within_5cm_s = after.iter().rev().find(|(_, e)| *e >= 0.05).map_or(0.0, |(dt, _)| *dt);
    let off_mission_after_3s = off_mission.iter().filter(|(dt, _)| *dt >= 3.0).map(|(_, e)| *e).fold(0.0, f64::max);
    println!(
        "vehicle {id} killed: noticed {noticed_s:.2} s later (\"{}\"); the others' formation error (true states) \
         ≤ {:.2} cm throughout, back within 5 cm {back_within_5cm_s:.2} s after the kill, ≤ {:.2} cm from 3 s after it; \
         every survivor within {:.2} cm of its mission reference (trajectory + slot) from 3 s after it",
        event.text,
        worst_transient * 100.0,
        worst_after_3s * 100.0,
        off_mission_after_3s * 100.0
    );
    assert!(off_mission_after_3s < 0.05, "the survivors are {off_mission_after_3s} m off the mission");
    assert!(noticed_s <= 1.5, "noticed {noticed_s} s after the kill");
    assert!(!flight.result.ticks.is_empty());
    assert!(
        back_within_5cm_s < 2.0,
        "the others were more than 5 cm out of formation {back_within_5cm_s} s after the kill"
    );
    (noticed_s, worst_transient, worst_after_3s)
}

#[test]
fn a_killed_follower_is_noticed_within_1_5_s_and_the_others_keep_formation() {
    // Until the commander drops it (0.5 s of silence), the dead vehicle is in the consensus on a
    // prediction, and its neighbours are pulled a little towards the fiction.
    let (_, transient_m, settled_m) = a_killed_vehicle_is_noticed_and_the_others_re_centre(1);
    assert!(transient_m < 0.15 && settled_m < 0.05, "{transient_m} {settled_m}");
}

#[test]
fn a_killed_leader_is_noticed_and_the_followers_re_centre_on_a_virtual_leader() {
    let m = paper_udp();
    let (_, _, settled_m) = a_killed_vehicle_is_noticed_and_the_others_re_centre(m.leader);
    assert!(settled_m < 0.05, "{settled_m}");
}

/// The survivors' formation error from their true states: `max |pᵢ − c − δᵢ|` over every vehicle
/// but `victim`, `c` the mean of their `pⱼ − δⱼ`, m.
fn survivors_error_m(m: &Mission, s: &InProcess, victim: usize) -> f64 {
    let alive = || s.nodes.iter().zip(&m.vehicles).enumerate().filter(|(i, _)| *i != victim).map(|(_, x)| x);
    let n = alive().count() as f64;
    let c = alive().map(|(x, v)| x.vehicle.state.position_m - v.offset_m).sum::<Vector3<f64>>() / n;
    alive().map(|(x, v)| (x.vehicle.state.position_m - c - v.offset_m).norm()).fold(0.0, f64::max)
}

/// What a follower's link blackout did: the flight, and what the test measured.
struct Blackout {
    flight: quadform::commander::flight::Flight,
    failure: Option<String>,
    /// The others' formation error (true states), m: worst from the blackout on, and from when
    /// the commander took it back.
    others_m: f64,
    others_back_m: f64,
    /// After the commander took it back: the worst angle between a setpoint to it and its
    /// attitude in the 2 s after it flew OFFBOARD again, degrees; its worst acceleration in the
    /// first second of that, and to the end of its fade, m/s²; its distance to its mission
    /// reference (trajectory + slot) from the end of the fade to the end of the mission, m.
    jump_deg: f64,
    accel_start_mps2: f64,
    accel_mps2: f64,
    on_slot_m: f64,
    /// When it flew OFFBOARD again, mission time, s.
    back_t_s: Option<f64>,
}

/// Fly paper-udp and cut follower `victim`'s link both ways from mission time `from_s` for
/// `for_s` (a radio blackout: it fails safe and holds, the commander drops it and sends it to
/// Hold), with `config`.
fn blackout(m: &Mission, victim: usize, from_s: f64, for_s: f64, config: CommanderConfig) -> Blackout {
    let m = m.clone();
    let mut s = InProcess::new(&m, nodes_for(&m, m.vehicle_count(), m.attitude_gains), config);
    let id = m.vehicles[victim].system_id;
    let (mut others_m, mut others_back_m, mut jump_deg) = (0.0f64, 0.0f64, 0.0f64);
    let (mut accel_start_mps2, mut accel_mps2, mut on_slot_m) = (0.0f64, 0.0f64, 0.0f64);
    let mut taken_back = false;
    let mut back_t_s: Option<f64> = None;
    let mut fade_end_t_s: Option<f64> = None;
    let mut prev_v = Vector3::zeros();
    let mut prev_t = 0.0;
    loop {
        assert!(s.now_s < 120.0, "the flight did not end");
        let step = s.advance(false);
        if step.is_none() {
            continue;
        }
        if step == Some(quadform::commander::flight::Step::Finished) {
            break;
        }
        let t = mission_t(&s);
        s.silent[victim] = t >= from_s && t < from_s + for_s;
        let x = &s.nodes[victim];
        let dt = s.now_s - prev_t;
        let a = ((x.vehicle.state.velocity_mps - prev_v) / dt).norm();
        prev_v = x.vehicle.state.velocity_mps;
        prev_t = s.now_s;
        if s.commander.stage() != Stage::Formation || t < from_s {
            continue;
        }
        let others = survivors_error_m(&m, &s, victim);
        others_m = others_m.max(others);
        let events = s.commander.events();
        taken_back |= events.iter().any(|e| e.vehicle == Some(id) && e.text.contains("taking it back"));
        if taken_back {
            others_back_m = others_back_m.max(others);
        }
        if back_t_s.is_none() && events.iter().any(|e| e.vehicle == Some(id) && e.text.contains("back in OFFBOARD")) {
            back_t_s = Some(t);
            // "its slot fades D m onto its own over T s"
            let text = events.iter().rev().find(|e| e.text.contains("back in OFFBOARD")).map(|e| e.text.clone());
            let fade_s = text
                .as_deref()
                .and_then(|t| t.rsplit("over ").next())
                .and_then(|t| t.trim_end_matches(" s").parse::<f64>().ok())
                .unwrap_or_else(|| panic!("no fade time in {text:?}"));
            fade_end_t_s = Some(t + fade_s);
        }
        let Some(back) = back_t_s else { continue };
        if t - back <= 2.0 {
            for (i, msg) in &s.last_sent {
                if let (true, MavMessage::SET_ATTITUDE_TARGET(sp)) = (*i == victim, msg) {
                    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                        f64::from(sp.q[0]),
                        f64::from(sp.q[1]),
                        f64::from(sp.q[2]),
                        f64::from(sp.q[3]),
                    ));
                    jump_deg = jump_deg.max(angle_deg(&q, &x.vehicle.state.attitude));
                }
            }
        }
        let fade_end = fade_end_t_s.unwrap_or(f64::INFINITY);
        if t - back <= 1.0 {
            accel_start_mps2 = accel_start_mps2.max(a);
        }
        if t <= fade_end {
            accel_mps2 = accel_mps2.max(a);
        } else if t <= m.duration_s {
            let r = m.trajectory.sample(t).position_m;
            on_slot_m = on_slot_m.max((x.vehicle.state.position_m - r - m.vehicles[victim].offset_m).norm());
        }
    }
    let (flight, failure) = s.commander.finish(s.now_s);
    assert!(s.nodes.iter().all(|x| !x.autopilot.armed() && x.vehicle.on_ground), "all landed at the end");
    Blackout { flight, failure, others_m, others_back_m, jump_deg, accel_start_mps2, accel_mps2, on_slot_m, back_t_s }
}

#[test]
fn a_follower_whose_link_comes_back_is_taken_back_into_its_slot_without_a_jump() {
    // The rejoin's own fade, without the separation filter: paper-udp's filter (min_separation_m
    // 0.25 m) acts on the vehicle flying back 5.4 m into the circling formation and on the
    // others it passes (with it: up to 12.2 m/s² on the way back, the others 11.6 cm out of
    // formation; without: 9.87 m/s², 1.2 cm; docs/separation.md, "Over a lossy link"). What
    // the filter does to a rejoin is not what this test measures.
    let mut m = paper_udp();
    m.limits.min_separation_m = None;
    m.limits.separation_anchor_leader = false;
    let victim = 1;
    let id = m.vehicles[victim].system_id;
    // 2 s of radio silence on the circle: it fails safe (COM_OF_LOSS_T 0.3 s) and holds.
    let b = blackout(&m, victim, 10.0, 2.0, CommanderConfig::for_mission(&m));
    assert_eq!(b.failure, None, "{:?}", b.flight.events);
    let said: Vec<&str> = b.flight.events.iter().filter(|e| e.vehicle == Some(id)).map(|e| e.text.as_str()).collect();
    println!(
        "vehicle {id}: {said:?}; OFFBOARD again at mission time {:?} s; in the 2 s after, setpoints within {:.2}° of \
         its attitude; its acceleration ≤ {:.2} m/s² in the first second, ≤ {:.2} m/s² to the end of its fade (its \
         slot circles at {:.2} m/s²); from then on within {:.2} cm of its mission reference; the others' formation \
         error ≤ {:.2} cm from the blackout on, ≤ {:.2} cm from when it was taken back",
        b.back_t_s,
        b.jump_deg,
        b.accel_start_mps2,
        b.accel_mps2,
        circle_accel_mps2(&m),
        b.on_slot_m * 100.0,
        b.others_m * 100.0,
        b.others_back_m * 100.0
    );
    assert!(said.iter().any(|t| t.contains("left the formation, sent to Hold")), "{said:?}");
    assert!(said.iter().any(|t| t.contains("taking it back")), "{said:?}");
    let back = b.back_t_s.unwrap_or_else(|| panic!("never back in OFFBOARD: {said:?}"));
    assert!(back < 10.0 + 2.0 + 5.0, "back only at mission time {back} s");
    assert!(b.jump_deg < 3.0, "a setpoint {} ° from its attitude as it came back", b.jump_deg);
    assert!(b.accel_start_mps2 < 1.5, "it accelerated at {} m/s² as it came back", b.accel_start_mps2);
    let bound = circle_accel_mps2(&m) + 1.5;
    assert!(b.accel_mps2 < bound, "it accelerated at {} m/s² on its way back (bound {bound})", b.accel_mps2);
    assert!(b.on_slot_m < 0.05, "{} m off its slot after its fade", b.on_slot_m);
    assert!(b.others_m < 0.1, "the others were {} m out of formation", b.others_m);
    assert!(b.others_back_m < 0.01, "taking it back moved the others {} m", b.others_back_m);
    // Its setpoint rate counts it as flown to the end.
    assert!(b.flight.setpoints_sent[victim] > 0);
}

#[test]
fn with_no_rejoin_a_follower_whose_link_comes_back_is_left_in_hold() {
    let m = paper_udp();
    let victim = 1;
    let id = m.vehicles[victim].system_id;
    let config = CommanderConfig { rejoin_after_s: None, ..CommanderConfig::for_mission(&m) };
    let b = blackout(&m, victim, 10.0, 2.0, config);
    assert_eq!(b.failure, None, "{:?}", b.flight.events);
    let said: Vec<&str> = b.flight.events.iter().filter(|e| e.vehicle == Some(id)).map(|e| e.text.as_str()).collect();
    assert!(said.iter().any(|t| t.contains("left the formation, sent to Hold")), "{said:?}");
    assert!(!said.iter().any(|t| t.contains("taking it back")), "{said:?}");
    assert_eq!(b.back_t_s, None);
    assert!(b.others_m < 0.1, "the others were {} m out of formation", b.others_m);
}

/// The centripetal acceleration of the mission's circle, m/s².
fn circle_accel_mps2(m: &Mission) -> f64 {
    (0..200).map(|k| m.trajectory.sample(20.0 + f64::from(k) * 0.01).accel_mps2.norm()).fold(0.0, f64::max)
}
