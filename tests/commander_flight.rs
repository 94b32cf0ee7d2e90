//! The whole flight sequence of `quadform fly` ([`Commander`]) against simulated vehicles,
//! in-process: every message is encoded to MAVLink bytes and decoded on the other side, as
//! over UDP, and time is simulated, so each test is exact, quick and can make a vehicle refuse,
//! fall silent or be stopped at a chosen instant.

use quadform::commander::flight::{CommanderConfig, Flight, Stage};
use quadform::commander::inprocess::{nodes_for, InProcess};
use quadform::mission::Mission;
use quadform_sim::AttitudeGains;

const MISSION: &str = r#"
[mission]
name = "flight-test"
duration_s = 6.0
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
k3 = K3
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

fn mission(k3: f64) -> Mission {
    let text = MISSION.replace("K3", &format!("{k3:.1}"));
    Mission::parse(&text, "flight-test.toml").unwrap_or_else(|e| panic!("{e}"))
}

fn swarm(m: &Mission, vehicles: usize, gains: AttitudeGains, config: CommanderConfig) -> InProcess {
    InProcess::new(m, nodes_for(m, vehicles, gains), config)
}

fn run(s: InProcess, max_s: f64, hook: impl FnMut(&mut InProcess) -> bool) -> (Flight, Option<String>, InProcess) {
    s.run(max_s, hook).unwrap_or_else(|| panic!("the sequence did not end within {max_s} s"))
}

fn phase_names(f: &Flight) -> Vec<&str> {
    f.phases.iter().map(|p| p.name.as_str()).collect()
}

#[test]
fn the_sequence_flies_a_mission_from_the_ground_and_back() {
    let m = mission(100.0);
    let swarm = swarm(&m, 3, m.attitude_gains, CommanderConfig::default());
    let (flight, failure, swarm) = run(swarm, 60.0, |_| false);
    assert_eq!(failure, None);
    assert_eq!(phase_names(&flight), ["preflight", "parameters", "stream", "offboard", "arm", "formation", "land"]);
    let last = flight.result.ticks.last().unwrap_or_else(|| panic!("no ticks"));
    assert!(last.formation_error_m < 0.05, "formation error at the end {} m", last.formation_error_m);
    assert!((flight.formation_s - 6.0).abs() < 0.05, "formation phase {} s", flight.formation_s);
    for (k, id) in flight.setpoints_sent.iter().zip(&flight.vehicle_ids) {
        let rate = *k as f64 / flight.formation_s;
        assert!((rate - 50.0).abs() < 1.0, "vehicle {id}: {rate} Hz");
    }
    assert!(swarm.nodes.iter().all(|n| !n.autopilot.armed() && n.vehicle.on_ground), "landed and disarmed");
    assert!(flight.events.is_empty(), "{:?}", flight.events);
}

#[test]
fn the_missions_attitude_gains_are_written_and_read_back() {
    let m = mission(80.0);
    let vehicle_gains = AttitudeGains { k3: 100.0, k4: 20.0 };
    let config = CommanderConfig::default();
    let swarm = swarm(&m, 3, vehicle_gains, config);
    // Stop once the stream starts: the gains are written in the parameters stage.
    let (_, failure, swarm) = run(swarm, 20.0, |s| s.commander.stage() == Stage::Stream);
    assert_eq!(failure.as_deref(), Some("stopped by Ctrl-C"));
    for n in &swarm.nodes {
        assert_eq!(n.autopilot.attitude_gains(), m.attitude_gains, "vehicle took the mission's gains");
    }
}

#[test]
fn a_refused_gain_stops_the_flight_before_anything_arms() {
    // 700/s is a valid mission gain, but above the simulated autopilot's QF_ATT_K3 range.
    let m = mission(700.0);
    let swarm = swarm(&m, 3, AttitudeGains::default(), CommanderConfig::default());
    let (flight, failure, swarm) = run(swarm, 20.0, |_| false);
    let why = failure.unwrap_or_else(|| panic!("flew with a refused gain"));
    assert!(why.contains("refused QF_ATT_K3") && why.contains("vehicle 1"), "{why}");
    assert_eq!(phase_names(&flight), ["preflight", "parameters"]);
    assert!(swarm.ever_armed.iter().all(|a| !a), "nothing armed");
}

#[test]
fn a_vehicle_that_never_appears_is_named() {
    let m = mission(100.0);
    let config = CommanderConfig { preflight_timeout_s: 2.0, ..CommanderConfig::default() };
    let swarm = swarm(&m, 2, m.attitude_gains, config);
    let (_, failure, _) = run(swarm, 10.0, |_| false);
    let why = failure.unwrap_or_else(|| panic!("flew without vehicle 3"));
    assert!(why.starts_with("no heartbeat from vehicle(s) 3 after 2 s"), "{why}");
}

#[test]
fn a_silent_vehicle_leaves_the_formation_and_the_others_fly_on() {
    let m = mission(100.0);
    let swarm = swarm(&m, 3, m.attitude_gains, CommanderConfig::default());
    let mut cut_at = None;
    let (flight, failure, swarm) = run(swarm, 60.0, |s| {
        if s.commander.stage() == Stage::Formation && s.commander.status(s.now_s).mission_t_s.unwrap_or(0.0) >= 4.0 {
            s.silent[2] = true;
            cut_at.get_or_insert(s.now_s);
        }
        false
    });
    assert_eq!(failure, None, "the others finished the mission");
    let cut_at = cut_at.unwrap_or_else(|| panic!("never cut"));
    let lost = flight.events.iter().find(|e| e.vehicle == Some(3)).unwrap_or_else(|| panic!("{:?}", flight.events));
    assert!(lost.text.contains("left the formation"), "{}", lost.text);
    let noticed_s = lost.t_s - cut_at;
    assert!(noticed_s > 0.3 && noticed_s < 1.0, "noticed {noticed_s} s after the cut");
    let last = flight.result.ticks.last().unwrap_or_else(|| panic!("no ticks"));
    assert!(last.formation_error_m < 0.05, "the two left formed: {} m", last.formation_error_m);
    // Vehicle 3 fails safe on its own (offboard loss → Hold → Land) and is down by the end.
    assert!(swarm.nodes[0].vehicle.on_ground && swarm.nodes[1].vehicle.on_ground);
}

#[test]
fn a_stop_mid_flight_lands_every_vehicle() {
    let m = mission(100.0);
    let swarm = swarm(&m, 3, m.attitude_gains, CommanderConfig::default());
    let (flight, failure, swarm) =
        run(swarm, 60.0, |s| s.commander.status(s.now_s).mission_t_s.is_some_and(|t| t >= 3.0));
    assert_eq!(failure.as_deref(), Some("stopped by Ctrl-C"));
    assert_eq!(phase_names(&flight).last(), Some(&"land"));
    assert!(flight.formation_s < 3.2, "stopped at 3 s: {}", flight.formation_s);
    assert!(swarm.nodes.iter().all(|n| !n.autopilot.armed() && n.vehicle.on_ground), "landed and disarmed");
}

#[test]
fn a_formation_that_turns_with_the_leader_is_flown_and_judged_against_its_turning_slots() {
    // The wedge points where the leader goes on its circle (frame = "velocity"): the commander
    // flies the turning slots and measures the error against them, not against the slots at t = 0.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("mission/shape-wedge.toml");
    let m = Mission::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let n = m.vehicle_count();
    let swarm = swarm(&m, n, m.attitude_gains, CommanderConfig::default());
    let (flight, failure, _) = run(swarm, m.duration_s + 60.0, |_| false);
    assert_eq!(failure, None);
    let late: Vec<f64> =
        flight.result.ticks.iter().filter(|t| t.t_s > m.duration_s - 5.0).map(|t| t.formation_error_m).collect();
    let worst = late.iter().copied().fold(0.0, f64::max);
    assert!(!late.is_empty() && worst < 0.05, "formation error over the last 5 s up to {worst} m");
}

/// A small deterministic generator (xorshift), so the hostile run is reproducible.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn f32(&mut self) -> f32 {
        match self.next() % 6 {
            0 => f32::NAN,
            1 => f32::INFINITY,
            2 => -1e30,
            _ => f32::from_bits(self.next() as u32),
        }
    }
}

#[test]
fn hostile_telemetry_never_panics_the_commander_nor_reaches_a_setpoint() {
    use mavlink::dialects::common::*;
    let m = mission(100.0);
    let mut s = swarm(&m, 3, m.attitude_gains, CommanderConfig::default());
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    // Fly to the formation phase, then keep flying while every tick also takes hostile frames.
    while s.commander.stage() != Stage::Formation && s.now_s < 30.0 {
        s.advance(false);
    }
    assert_eq!(s.commander.stage(), Stage::Formation);
    let mut setpoints = 0;
    while s.now_s < 40.0 {
        if s.advance(false).is_none() {
            continue;
        }
        // Well-formed frames with hostile contents, from the mission's ids and others.
        for _ in 0..5 {
            let header = mavlink::MavHeader {
                system_id: (rng.next() % 5) as u32,
                component_id: (rng.next() % 3) as u8,
                sequence: 0,
            };
            let message = match rng.next() % 7 {
                0 => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                    time_boot_ms: rng.next() as u32,
                    x: rng.f32(),
                    y: rng.f32(),
                    z: rng.f32(),
                    vx: rng.f32(),
                    vy: rng.f32(),
                    vz: rng.f32(),
                }),
                1 => MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                    time_boot_ms: rng.next() as u32,
                    q1: rng.f32(),
                    q2: rng.f32(),
                    q3: rng.f32(),
                    q4: rng.f32(),
                    rollspeed: rng.f32(),
                    pitchspeed: rng.f32(),
                    yawspeed: rng.f32(),
                }),
                2 => MavMessage::TIMESYNC(TIMESYNC_DATA { tc1: rng.next() as i64, ts1: rng.next() as i64 }),
                3 => MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
                    param_value: rng.f32(),
                    param_count: rng.next() as u16,
                    param_index: rng.next() as u16,
                    param_id: "MPC_THR_HOVER".into(),
                    param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
                }),
                4 => MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                    latitude: rng.next() as i32,
                    longitude: rng.next() as i32,
                    altitude: rng.next() as i32,
                }),
                5 => MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                    severity: MavSeverity::MAV_SEVERITY_CRITICAL,
                    text: "Arming denied: hostile".into(),
                }),
                _ => MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                    command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    result: MavResult::MAV_RESULT_ACCEPTED,
                }),
            };
            s.commander.on_message(
                s.now_s,
                quadform::commander::inprocess::Indexed::on_first_network((header.system_id % 3) as usize),
                &header,
                &message,
            );
        }
        for (_, m) in &s.last_sent {
            if let MavMessage::SET_ATTITUDE_TARGET(t) = m {
                setpoints += 1;
                let rest = [t.thrust, t.body_roll_rate, t.body_pitch_rate, t.body_yaw_rate];
                assert!(t.q.iter().chain(&rest).all(|v| v.is_finite()), "{t:?}");
                assert!((0.0..=1.0).contains(&t.thrust));
            }
        }
    }
    // The 6 s mission at 50 Hz to 3 vehicles is 900 setpoints: the hostile frames did not stop it.
    assert!(setpoints > 800, "the flight went on: {setpoints} setpoints");
    assert!(s.commander.sessions().all(|v| v.status_texts.len() <= 32), "STATUSTEXT kept bounded");
}

#[test]
fn fly_runs_the_missions_timeline_line_wedge_ring_then_lands() {
    // The same timeline runner as lockstep, on telemetry: each phase fires, is reported, and the
    // land phase ends the formation phase early.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("mission/reconfigure.toml");
    let m = Mission::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let swarm = swarm(&m, m.vehicle_count(), m.attitude_gains, CommanderConfig::default());
    let (flight, failure, swarm) = run(swarm, m.duration_s + 60.0, |_| false);
    assert_eq!(failure, None);
    let phases: Vec<&str> = flight.events.iter().map(|e| e.text.as_str()).collect();
    assert_eq!(phases.len(), 3, "{phases:?}");
    assert!(phases[0].starts_with("phase 1 at mission time") && phases[0].ends_with("change shape over 2.5 s"));
    assert!(phases[2].ends_with("land"), "{phases:?}");
    assert!(flight.formation_s < m.duration_s - 5.0, "landed on the phase, at {} s", flight.formation_s);
    // Judged against the slots being flown, the formation holds through both changes, except
    // while the separation filter (min_separation_m = 0.8 m) makes room in the ring move, after
    // which it is back within 5 cm in 3 s of the blend's end, as lockstep's (tests/reconfigure.rs).
    let changes: Vec<(f64, f64)> = phases
        .iter()
        .filter_map(|p| {
            let at: f64 = p.split("mission time ").nth(1)?.split(' ').next()?.trim_end_matches('s').parse().ok()?;
            let over: f64 = p.split("over ").nth(1)?.split(' ').next()?.parse().ok()?;
            Some((at, at + over + 3.0))
        })
        .collect();
    assert_eq!(changes.len(), 2, "{phases:?}");
    let outside = |t: f64| !changes.iter().any(|&(a, b)| t >= a && t <= b);
    let worst = flight
        .result
        .ticks
        .iter()
        .filter(|t| t.t_s > 5.0 && outside(t.t_s))
        .map(|t| t.formation_error_m)
        .fold(0.0, f64::max);
    assert!(worst < 0.05, "formation error up to {worst} m after forming, outside the changes {changes:?}");
    let during = flight.result.ticks.iter().filter(|t| t.t_s > 5.0).map(|t| t.formation_error_m).fold(0.0, f64::max);
    assert!(during < 0.25, "formation error up to {during} m during a change");
    assert!(swarm.nodes.iter().all(|n| !n.autopilot.armed() && n.vehicle.on_ground));
}

/// Whether the commander sent vehicle `i` anything that commands it.
fn commanded(sent: &[(usize, mavlink::dialects::common::MavMessage)], i: usize) -> Option<String> {
    use mavlink::dialects::common::MavMessage;
    sent.iter().find_map(|(to, m)| match m {
        MavMessage::SET_ATTITUDE_TARGET(_) | MavMessage::COMMAND_LONG(_) if *to == i => Some(format!("{m:?}")),
        _ => None,
    })
}

#[test]
fn an_external_leader_is_followed_and_never_commanded() {
    let text = MISSION
        .replace("K3", "100.0")
        .replace("kind = \"fixed\"\nposition_m = [0.0, 0.0, -2.0]", "kind = \"external\"")
        .replace("duration_s = 6.0", "duration_s = 10.0");
    let m = Mission::parse(&text, "external.toml").unwrap_or_else(|e| panic!("{e}"));
    assert!(m.trajectory.is_external());
    let swarm = swarm(&m, 3, m.attitude_gains, CommanderConfig::default());
    let offsets: Vec<_> = m.vehicles.iter().map(|v| v.offset_m).collect();
    let (mut piloted, mut last_error, mut leader_moved) = (false, f64::NAN, 0.0_f64);
    let mut stray = None;
    let (flight, failure, swarm) = run(swarm, 60.0, |s| {
        stray = stray.take().or_else(|| commanded(&s.last_sent, 0));
        if !piloted && s.now_s >= 0.5 {
            // The pilot: arm the leader and take it off (to MIS_TAKEOFF_ALT, then Hold).
            let now = s.now_s;
            let n = &mut s.nodes[0];
            let armed = n.autopilot.command_arm(now, true, false, &n.vehicle);
            let took_off = n.autopilot.command_takeoff(now, Some(3.0), &n.vehicle);
            assert_eq!(format!("{armed:?} {took_off:?}"), "Accepted Accepted");
            piloted = true;
        }
        if s.commander.stage() == Stage::Formation {
            let lead = s.nodes[0].vehicle.state.position_m;
            leader_moved = leader_moved.max(-lead.z);
            last_error =
                (1..3).map(|i| (s.nodes[i].vehicle.state.position_m - lead - offsets[i]).norm()).fold(0.0, f64::max);
        }
        false
    });
    assert_eq!(failure, None, "{:?}", flight.events);
    assert_eq!(stray, None, "the commander commanded the external leader");
    assert_eq!(commanded(&swarm.last_sent, 0), None);
    assert_eq!(phase_names(&flight), ["preflight", "parameters", "stream", "offboard", "arm", "formation", "land"]);
    assert!(leader_moved > 2.5, "the pilot's leader climbed to {leader_moved} m");
    assert!(last_error < 0.05, "the followers ended {last_error} m from their slots around the leader");
    assert_eq!(flight.setpoints_sent[0], 0);
    // The followers landed; the leader was left alone, in the air.
    assert!(swarm.nodes[1..].iter().all(|n| !n.autopilot.armed() && n.vehicle.on_ground), "followers landed");
    assert!(swarm.nodes[0].autopilot.armed() && !swarm.nodes[0].vehicle.on_ground, "the leader is left alone");
}

#[test]
fn a_silent_external_leader_holds_the_followers_and_fails_the_flight() {
    let text = MISSION
        .replace("K3", "100.0")
        .replace("kind = \"fixed\"\nposition_m = [0.0, 0.0, -2.0]", "kind = \"external\"")
        .replace("duration_s = 6.0", "duration_s = 20.0");
    let m = Mission::parse(&text, "external.toml").unwrap_or_else(|e| panic!("{e}"));
    let swarm = swarm(&m, 3, m.attitude_gains, CommanderConfig::default());
    let mut formation_since = None;
    let (flight, failure, swarm) = run(swarm, 60.0, |s| {
        if s.commander.stage() == Stage::Formation {
            let t0 = *formation_since.get_or_insert(s.now_s);
            if s.now_s - t0 > 4.0 {
                s.silent[0] = true;
            }
        }
        false
    });
    let why = failure.unwrap_or_else(|| panic!("flew on without its leader"));
    assert!(why.contains("external leader (vehicle 1)") && why.contains("Hold"), "{why}");
    assert!(!phase_names(&flight).contains(&"land"), "{:?}", phase_names(&flight));
    for n in &swarm.nodes[1..] {
        assert_eq!(n.autopilot.mode(), quadform_sim::autopilot::FlightMode::Hold, "followers hold");
    }
}

/// A vehicle whose local frame starts 20 m north of the others' (as each PX4 SITL vehicle's
/// starts where it spawned), and the GPS_GLOBAL_ORIGIN that says so lost on the way, three
/// times: the commander asks again until it comes, and puts the vehicle in the one frame. (Asked
/// once, it went without, took the frame to be the first vehicle's, and flew the vehicle 20 m
/// off its slot.)
#[test]
fn a_lost_gps_global_origin_is_asked_for_again_and_every_frame_is_aligned() {
    use quadform_sim::link::{GeoPoint, VehicleNode};
    let m = mission(100.0);
    let north_m = 20.0;
    let mut nodes = nodes_for(&m, 3, m.attitude_gains);
    let home = GeoPoint::default();
    let shifted = GeoPoint { lat_deg: home.lat_deg + (north_m / 6_371_000.0f64).to_degrees(), ..home };
    let n = &nodes[2];
    let mut vehicle = n.vehicle.clone();
    vehicle.state.position_m.x -= north_m;
    nodes[2] = VehicleNode::new(n.system_id, vehicle, n.autopilot.clone(), shifted, 0.0);
    let mut swarm = InProcess::new(&m, nodes, CommanderConfig::default());
    // GPS_GLOBAL_ORIGIN is message 49.
    swarm.lose_next.push((2, 49, 3));
    let (flight, failure, swarm) = run(swarm, 60.0, |_| false);
    assert_eq!(failure, None, "{:?}", flight.events);
    assert!(flight.events.iter().all(|e| !e.text.contains("GPS_GLOBAL_ORIGIN")), "{:?}", flight.events);
    let last = flight.result.ticks.last().unwrap_or_else(|| panic!("no ticks"));
    assert!(last.formation_error_m < 0.05, "formation error at the end {} m", last.formation_error_m);
    // In the one true frame, from where each landed: vehicle 3 (its own frame + 20 m north) sits
    // at its slot from the leader's.
    let world = |i: usize| {
        let p = swarm.nodes[i].vehicle.state.position_m;
        if i == 2 {
            p + nalgebra::Vector3::new(north_m, 0.0, 0.0)
        } else {
            p
        }
    };
    let (l, v3) = (m.leader, 2);
    let slot = m.vehicles[v3].offset_m - m.vehicles[l].offset_m;
    let off = (world(v3) - world(l) - slot).norm();
    assert!(off < 0.1, "vehicle 3 landed {off} m from its slot from the leader");
    assert_eq!(swarm.lose_next, [(2, 49, 0)], "the three were lost");
}

/// Vehicles 2 and 3 stand on each other's start positions: flown from there to their slots
/// their paths would cross. `fly` refuses before anything arms, and says they look swapped. A
/// vehicle 0.6 m off its spot (within the default 1 m) flies.
#[test]
fn vehicles_not_where_the_mission_starts_them_are_refused_before_anything_arms() {
    let m = mission(100.0);
    let mut nodes = nodes_for(&m, 3, m.attitude_gains);
    let (p2, p3) = (nodes[1].vehicle.state.position_m, nodes[2].vehicle.state.position_m);
    nodes[1].vehicle.state.position_m = p3;
    nodes[2].vehicle.state.position_m = p2;
    let (flight, failure, swarm) = run(InProcess::new(&m, nodes, CommanderConfig::default()), 30.0, |_| false);
    let why = failure.unwrap_or_else(|| panic!("swapped vehicles flew: {:?}", flight.events));
    assert!(why.contains("vehicle 2 stands at (0.00, 2.00) m, 2.83 m from where the mission starts it"), "{why}");
    assert!(why.contains("are 2 and 3 swapped?") && why.contains("start_tolerance_m"), "{why}");
    assert!(swarm.ever_armed.iter().all(|a| !a), "nothing armed");
    assert!(!phase_names(&flight).contains(&"arm"), "{:?}", phase_names(&flight));

    let mut nodes = nodes_for(&m, 3, m.attitude_gains);
    nodes[2].vehicle.state.position_m.x += 0.6;
    let (flight, failure, _) = run(InProcess::new(&m, nodes, CommanderConfig::default()), 60.0, |_| false);
    assert_eq!(failure, None, "{:?}", flight.events);

    // A mission may allow more (plain GPS).
    let mut loose = mission(100.0);
    loose.limits.start_tolerance_m = Some(3.0);
    let mut nodes = nodes_for(&loose, 3, loose.attitude_gains);
    nodes[2].vehicle.state.position_m.x += 2.5;
    let (flight, failure, _) = run(InProcess::new(&loose, nodes, CommanderConfig::default()), 60.0, |_| false);
    assert_eq!(failure, None, "{:?}", flight.events);
}
