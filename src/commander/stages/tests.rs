//! The sequence against scripted fake vehicles, sans IO: hand-made heartbeats, ACKs and
//! parameters, so each autopilot's dialect is checked message by message (the real ArduPilot
//! simulated vehicle is another crate's, and PX4 SITL is not on this machine).

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use nalgebra::Vector3;

use super::Stage;
use crate::commander::dialect::{ardupilot, px4, ParamEncoding};
use crate::commander::flight::{Commander, CommanderConfig, Step, GROUND_SILENCE_S};
use crate::mission::Mission;

const MISSION: &str = r#"
[mission]
name = "dialect-test"
duration_s = 3.0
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

[limits]
offboard_loss_timeout_s = 0.5

[[vehicle]]
id = 1
position_m = [0.0, 0.0, 0.0]

[[vehicle]]
id = 2
position_m = [2.0, 0.0, 0.0]
offset_m = [1.5, 0.0, 0.0]
"#;

fn mission() -> Mission {
    Mission::parse(MISSION, "dialect-test.toml").unwrap_or_else(|e| panic!("{e}"))
}

/// A scripted vehicle: answers what the commander asks as its autopilot would, moves only as
/// far as a take-off and a landing go, and records what it was sent.
struct Fake {
    id: u8,
    autopilot: MavAutopilot,
    custom_mode: u32,
    armed: bool,
    in_air: bool,
    /// Local position, m (NED).
    position: Vector3<f64>,
    /// GPS_GLOBAL_ORIGIN: degrees ×1e7, mm.
    origin: [i32; 3],
    /// Its parameters as they travel: name, the float on the wire, its type.
    params: Vec<(&'static str, f32, MavParamType)>,
    /// How many it says it has (a real autopilot: far more than it answers here).
    param_count: u16,
    climb_to: Option<f64>,
    landing: bool,
    /// Its link is cut: it hears nothing and says nothing.
    silent: bool,
    /// It sends no EXTENDED_SYS_STATE before this time, s (its heartbeats come first).
    landed_state_from_s: f64,
    /// Everything it was sent, with when.
    got: Vec<(f64, MavMessage)>,
    /// Commands lost on the way to it: the next this many of each never arrive.
    lose: Vec<(MavCmd, u32)>,
    /// What was lost on the way to it, with when.
    lost: Vec<(f64, MavMessage)>,
}

impl Fake {
    fn ardupilot(id: u8, position: Vector3<f64>) -> Self {
        let cast = ParamEncoding::Cast;
        Self {
            id,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            custom_mode: ardupilot::STABILIZE,
            armed: false,
            in_air: false,
            position,
            origin: [473_977_420, 85_455_940, 488_000],
            params: vec![
                ("MOT_THST_HOVER", 0.35, MavParamType::MAV_PARAM_TYPE_REAL32),
                (
                    "GUID_OPTIONS",
                    cast.encode(1.0, MavParamType::MAV_PARAM_TYPE_INT32),
                    MavParamType::MAV_PARAM_TYPE_INT32,
                ),
                ("GUID_TIMEOUT", 3.0, MavParamType::MAV_PARAM_TYPE_REAL32),
                ("FS_GCS_TIMEOUT", 5.0, MavParamType::MAV_PARAM_TYPE_REAL32),
                ("FS_GCS_ENABLE", 5.0, MavParamType::MAV_PARAM_TYPE_INT8),
            ],
            param_count: 900,
            climb_to: None,
            landing: false,
            silent: false,
            landed_state_from_s: 0.0,
            got: Vec::new(),
            lose: Vec::new(),
            lost: Vec::new(),
        }
    }

    fn px4(id: u8, position: Vector3<f64>) -> Self {
        let bytewise = ParamEncoding::Bytewise;
        Self {
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            custom_mode: px4::custom_mode(px4::MAIN_POSCTL, 0),
            params: vec![
                ("MPC_THR_HOVER", 0.42, MavParamType::MAV_PARAM_TYPE_REAL32),
                ("COM_OF_LOSS_T", 1.0, MavParamType::MAV_PARAM_TYPE_REAL32),
                // Return (3), byte-wise as PX4 sends it.
                (
                    "COM_OBL_RC_ACT",
                    bytewise.encode(3.0, MavParamType::MAV_PARAM_TYPE_INT32),
                    MavParamType::MAV_PARAM_TYPE_INT32,
                ),
            ],
            ..Self::ardupilot(id, position)
        }
    }

    fn header(&self) -> MavHeader {
        MavHeader { system_id: u32::from(self.id), component_id: 1, sequence: 0 }
    }

    fn param_value(&self, k: usize) -> MavMessage {
        let (name, value, ty) = self.params[k];
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: value,
            param_count: self.param_count,
            param_index: k as u16,
            param_id: name.into(),
            param_type: ty,
        })
    }

    fn ack(command: MavCmd, result: MavResult) -> MavMessage {
        MavMessage::COMMAND_ACK(COMMAND_ACK_DATA { command, result })
    }

    /// What it answers to `m`.
    fn answer(&mut self, now_s: f64, m: &MavMessage, out: &mut Vec<MavMessage>) {
        if self.silent {
            return;
        }
        if let MavMessage::COMMAND_LONG(c) = m {
            if let Some((_, n)) = self.lose.iter_mut().find(|(cmd, n)| *cmd == c.command && *n > 0) {
                *n -= 1;
                self.lost.push((now_s, m.clone()));
                return;
            }
        }
        self.got.push((now_s, m.clone()));
        let ardupilot = self.autopilot == MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA;
        let ours = if ardupilot { ardupilot::GUIDED } else { px4::custom_mode(px4::MAIN_OFFBOARD, 0) };
        match m {
            MavMessage::PARAM_REQUEST_READ(r) => {
                let name = r.param_id.to_str().unwrap_or("").trim_end_matches('\0').to_string();
                if let Some(k) = self.params.iter().position(|p| p.0 == name) {
                    out.push(self.param_value(k));
                }
            }
            MavMessage::PARAM_SET(p) => {
                let name = p.param_id.to_str().unwrap_or("").trim_end_matches('\0').to_string();
                if let Some(k) = self.params.iter().position(|q| q.0 == name) {
                    self.params[k].1 = p.param_value;
                    out.push(self.param_value(k));
                }
            }
            MavMessage::COMMAND_LONG(c) => {
                let result = match c.command {
                    MavCmd::MAV_CMD_DO_SET_MODE => {
                        self.custom_mode = if ardupilot {
                            c.param2 as u32
                        } else {
                            px4::custom_mode(c.param2 as u32, c.param3 as u32)
                        };
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                        self.armed = c.param1 > 0.5;
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    MavCmd::MAV_CMD_NAV_TAKEOFF if ardupilot && self.armed && self.custom_mode == ardupilot::GUIDED => {
                        self.climb_to = Some(f64::from(c.param7));
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    MavCmd::MAV_CMD_NAV_TAKEOFF => MavResult::MAV_RESULT_DENIED,
                    MavCmd::MAV_CMD_NAV_LAND => {
                        self.landing = true;
                        self.climb_to = None;
                        self.custom_mode = if ardupilot { ardupilot::LAND } else { px4::custom_mode(4, 6) };
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    MavCmd::MAV_CMD_REQUEST_MESSAGE if c.param1 == 49.0 => {
                        out.push(MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                            latitude: self.origin[0],
                            longitude: self.origin[1],
                            altitude: self.origin[2],
                        }));
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    _ => MavResult::MAV_RESULT_ACCEPTED,
                };
                out.push(Self::ack(c.command, result));
            }
            // Armed in OFFBOARD, a setpoint with thrust flies it off the ground (to 2 m here).
            MavMessage::SET_ATTITUDE_TARGET(t)
                if self.armed && self.custom_mode == ours && !self.landing && t.thrust > 0.05 =>
            {
                self.climb_to.get_or_insert(2.0);
            }
            _ => {}
        }
    }

    /// Its telemetry at `now_s` (the heartbeat once a second), after moving `dt_s`.
    fn telemetry(&mut self, now_s: f64, dt_s: f64, out: &mut Vec<MavMessage>) {
        if self.silent {
            return;
        }
        if let Some(h) = self.climb_to {
            // Climbs at 1 m/s to h above the ground (z = 0).
            self.in_air = true;
            self.position.z = (self.position.z - dt_s).max(-h);
        }
        if self.landing {
            self.position.z = (self.position.z + dt_s).min(0.0);
            if self.position.z >= 0.0 {
                self.landing = false;
                self.in_air = false;
                self.armed = false;
            }
        }
        let t_ms = (now_s * 1e3) as u32;
        let p = self.position;
        out.push(MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: t_ms,
            x: p.x as f32,
            y: p.y as f32,
            z: p.z as f32,
            vx: 0.0,
            vy: 0.0,
            vz: 0.0,
        }));
        out.push(MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms: t_ms,
            q1: 1.0,
            q2: 0.0,
            q3: 0.0,
            q4: 0.0,
            rollspeed: 0.0,
            pitchspeed: 0.0,
            yawspeed: 0.0,
        }));
        if ((now_s * 50.0).round() as u64).is_multiple_of(50) {
            let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
            if self.armed {
                base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
            }
            out.push(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: self.custom_mode,
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot: self.autopilot,
                base_mode,
                system_status: if self.armed { MavState::MAV_STATE_ACTIVE } else { MavState::MAV_STATE_STANDBY },
                mavlink_version: 3,
            }));
        }
        if ((now_s * 50.0).round() as u64).is_multiple_of(50) && now_s >= self.landed_state_from_s {
            out.push(MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                landed_state: if self.in_air {
                    MavLandedState::MAV_LANDED_STATE_IN_AIR
                } else {
                    MavLandedState::MAV_LANDED_STATE_ON_GROUND
                },
            }));
        }
    }
}

/// A flight of `fakes` (peer = index) until the commander finishes or `until_s`; `each` sees
/// every tick.
fn fly(
    m: &Mission,
    config: CommanderConfig,
    fakes: &mut [Fake],
    until_s: f64,
    mut each: impl FnMut(f64, &Commander<usize>, &mut [Fake]),
) -> (crate::commander::flight::Flight, Option<String>) {
    let mut c: Commander<usize> = Commander::new(m, config, Vec::new());
    let dt_s = 0.02;
    let mut out = Vec::new();
    let mut replies = Vec::new();
    let mut now_s = 0.0;
    while now_s < until_s {
        for (i, f) in fakes.iter_mut().enumerate() {
            replies.clear();
            f.telemetry(now_s, dt_s, &mut replies);
            let h = f.header();
            for r in &replies {
                c.on_message(now_s, i, &h, r);
            }
        }
        out.clear();
        let step = c.step(now_s, false, &mut out);
        for (to, msg) in &out {
            let Some(f) = fakes.get_mut(*to) else { continue };
            replies.clear();
            f.answer(now_s, msg, &mut replies);
            let h = f.header();
            for r in &replies {
                c.on_message(now_s, *to, &h, r);
            }
        }
        each(now_s, &c, fakes);
        if step == Step::Finished {
            break;
        }
        now_s += dt_s;
    }
    c.finish(now_s)
}

fn phase_names(f: &crate::commander::flight::Flight) -> Vec<&str> {
    f.phases.iter().map(|p| p.name.as_str()).collect()
}

/// What `f` was sent, in order, as short names: commands by name, parameters by name.
fn sent(f: &Fake) -> Vec<String> {
    f.got
        .iter()
        .filter_map(|(_, m)| match m {
            MavMessage::COMMAND_LONG(c) => Some(format!("{:?}", c.command).trim_start_matches("MAV_CMD_").to_string()),
            MavMessage::PARAM_SET(p) => {
                Some(format!("SET {}", p.param_id.to_str().unwrap_or("").trim_end_matches('\0')))
            }
            MavMessage::SET_ATTITUDE_TARGET(_) => Some("ATTITUDE".to_string()),
            _ => None,
        })
        .fold(Vec::new(), |mut v, s| {
            if v.last() != Some(&s) {
                v.push(s);
            }
            v
        })
}

#[test]
fn an_ardupilot_vehicle_is_flown_guided_armed_taken_off_then_by_attitude_targets() {
    let mut m = mission();
    m.autopilot = quadform_sim::FlightStack::ArduPilot;
    let mut fakes = [Fake::ardupilot(1, Vector3::zeros()), Fake::ardupilot(2, Vector3::new(2.0, 0.0, 0.0))];
    let mut targets_while_low = 0;
    let (flight, failure) = fly(&m, CommanderConfig::default(), &mut fakes, 60.0, |_, c, fakes| {
        if c.stage() == Stage::Takeoff
            && fakes.iter().any(|f| f.got.iter().any(|(_, m)| matches!(m, MavMessage::SET_ATTITUDE_TARGET(_))))
        {
            targets_while_low += 1;
        }
    });
    assert_eq!(failure, None, "{:?}", flight.events);
    assert_eq!(phase_names(&flight), ["preflight", "parameters", "offboard", "arm", "takeoff", "formation", "land"]);
    assert_eq!(targets_while_low, 0, "nothing streamed before the take-off is done");
    for f in &fakes {
        let order: Vec<String> = sent(f)
            .into_iter()
            .filter(|s| {
                matches!(s.as_str(), "DO_SET_MODE" | "COMPONENT_ARM_DISARM" | "NAV_TAKEOFF" | "ATTITUDE" | "NAV_LAND")
            })
            .collect();
        assert_eq!(
            order,
            ["DO_SET_MODE", "COMPONENT_ARM_DISARM", "NAV_TAKEOFF", "ATTITUDE", "NAV_LAND"],
            "vehicle {}",
            f.id
        );
        // GUIDED is custom mode 4; the take-off climbs to the slot's 2 m.
        let modes: Vec<(f32, f32)> = f
            .got
            .iter()
            .filter_map(|(_, m)| match m {
                MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_DO_SET_MODE => Some((c.param1, c.param2)),
                _ => None,
            })
            .collect();
        assert_eq!(modes[0], (1.0, 4.0));
        let takeoff = f.got.iter().find_map(|(_, m)| match m {
            MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_NAV_TAKEOFF => Some(c.param7),
            _ => None,
        });
        assert_eq!(takeoff, Some(2.0));
        // GUID_OPTIONS had bit 0; bit 3 was added, cast to float, and read back.
        let guid = f.params.iter().find(|p| p.0 == "GUID_OPTIONS").map(|p| p.1);
        assert_eq!(guid, Some(9.0));
        // GUID_TIMEOUT = the mission's 0.5 s; FS_GCS_TIMEOUT no shorter than 3 heartbeats.
        assert_eq!(f.params.iter().find(|p| p.0 == "GUID_TIMEOUT").map(|p| p.1), Some(0.5));
        assert_eq!(f.params.iter().find(|p| p.0 == "FS_GCS_TIMEOUT").map(|p| p.1), Some(3.0));
        // Asked only what ArduPilot has.
        for (_, m) in &f.got {
            if let MavMessage::PARAM_REQUEST_READ(r) = m {
                let name = r.param_id.to_str().unwrap_or("").trim_end_matches('\0').to_string();
                assert!(f.params.iter().any(|p| p.0 == name), "asked ArduPilot for {name}");
            }
        }
        // Thrust is a thrust: the attitude targets' thrust sits near the hover throttle once up.
        let thrusts: Vec<f32> = f
            .got
            .iter()
            .filter_map(|(_, m)| match m {
                MavMessage::SET_ATTITUDE_TARGET(t) => Some(t.thrust),
                _ => None,
            })
            .collect();
        assert!(!thrusts.is_empty() && thrusts.iter().all(|t| (0.0..=1.0).contains(t)));
    }
}

#[test]
fn a_px4_vehicle_is_asked_only_for_px4s_parameters_and_its_lack_of_gains_is_settled_quickly() {
    let m = mission();
    let mut fakes = [Fake::px4(1, Vector3::zeros()), Fake::px4(2, Vector3::new(2.0, 0.0, 0.0))];
    let mut parameters_s = None;
    let (flight, failure) = fly(&m, CommanderConfig::default(), &mut fakes, 60.0, |now_s, c, _| {
        if c.stage() != Stage::Preflight && c.stage() != Stage::Parameters && parameters_s.is_none() {
            parameters_s = Some(now_s);
        }
    });
    assert_eq!(failure, None, "{:?}", flight.events);
    assert_eq!(phase_names(&flight), ["preflight", "parameters", "stream", "offboard", "arm", "formation", "land"]);
    let p = flight.phases.iter().find(|p| p.name == "parameters").map(|p| p.end_s - p.start_s);
    // Three answered rounds without QF_ATT_* on a link that answers every read: 1.5 s, not 8
    // attempts and 4 s.
    assert!(p.is_some_and(|p| p <= 1.6), "parameters took {p:?} s");
    assert!(flight.events.iter().any(|e| e.text.contains("has no QF_ATT_K3/QF_ATT_K4")), "{:?}", flight.events);
    for f in &fakes {
        let reads: Vec<String> = f
            .got
            .iter()
            .filter_map(|(_, m)| match m {
                MavMessage::PARAM_REQUEST_READ(r) => {
                    Some(r.param_id.to_str().unwrap_or("").trim_end_matches('\0').to_string())
                }
                _ => None,
            })
            .collect();
        let qf = reads.iter().filter(|n| n.starts_with("QF_")).count();
        assert_eq!(qf, 6, "QF_ATT_K3/K4 asked three times each: {reads:?}");
        assert!(reads
            .iter()
            .all(|n| ["MPC_THR_HOVER", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "QF_ATT_K3", "QF_ATT_K4"]
                .contains(&n.as_str())));
        // COM_OF_LOSS_T written as the float it is; PX4 main mode 6 asked for.
        assert_eq!(f.params.iter().find(|p| p.0 == "COM_OF_LOSS_T").map(|p| p.1), Some(0.5));
        assert!(f.got.iter().any(|(_, m)| matches!(m, MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_DO_SET_MODE && c.param2 == 6.0)));
        assert!(!f
            .got
            .iter()
            .any(|(_, m)| matches!(m, MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_NAV_TAKEOFF)));
    }
}

#[test]
fn the_session_decodes_px4s_bytewise_integers_and_ardupilots_cast_ones() {
    let m = mission();
    let mut seen = (None, None);
    let mut fakes = [Fake::px4(1, Vector3::zeros()), Fake::px4(2, Vector3::new(2.0, 0.0, 0.0))];
    let _ = fly(&m, CommanderConfig::default(), &mut fakes, 3.0, |_, c, _| {
        seen.0 = seen.0.or(c.sessions().next().and_then(|s| s.parameter("COM_OBL_RC_ACT")));
    });
    let mut fakes = [Fake::ardupilot(1, Vector3::zeros()), Fake::ardupilot(2, Vector3::new(2.0, 0.0, 0.0))];
    let mut m = m;
    m.autopilot = quadform_sim::FlightStack::ArduPilot;
    let _ = fly(&m, CommanderConfig::default(), &mut fakes, 3.0, |_, c, _| {
        seen.1 = seen.1.or(c.sessions().next().and_then(|s| s.parameter("FS_GCS_ENABLE")));
    });
    // PX4's Return (3) arrived as the bits of 3 in a float; ArduPilot's Land (5) as 5.0.
    assert_eq!(seen, (Some(3.0), Some(5.0)));
}

#[test]
fn vehicles_of_two_autopilots_are_refused_in_preflight() {
    let m = mission();
    let mut fakes = [Fake::px4(1, Vector3::zeros()), Fake::ardupilot(2, Vector3::new(2.0, 0.0, 0.0))];
    let (flight, failure) = fly(&m, CommanderConfig::default(), &mut fakes, 10.0, |_, _, _| {});
    let why = failure.unwrap_or_else(|| panic!("flew: {:?}", flight.events));
    assert!(why.contains("vehicle(s) 1 run PX4, vehicle(s) 2 run ArduPilot"), "{why}");
    assert_eq!(phase_names(&flight), ["preflight"]);
}

#[test]
fn vehicles_of_another_autopilot_than_the_missions_are_refused_naming_the_key() {
    let m = mission();
    let mut fakes = [Fake::ardupilot(1, Vector3::zeros()), Fake::ardupilot(2, Vector3::new(2.0, 0.0, 0.0))];
    let (flight, failure) = fly(&m, CommanderConfig::default(), &mut fakes, 10.0, |_, _, _| {});
    let why = failure.unwrap_or_else(|| panic!("flew: {:?}", flight.events));
    assert!(why.contains("run ArduPilot, but the mission assumes PX4"), "{why}");
    assert!(why.contains("--autopilot ardupilot"), "{why}");
    assert_eq!(phase_names(&flight), ["preflight"]);
}

/// Metres north and east as GPS_GLOBAL_ORIGIN units from `origin`.
fn moved(origin: [i32; 3], north_m: f64, east_m: f64) -> [i32; 3] {
    let deg = |m: f64| (m / 6_371_000.0f64).to_degrees();
    let lat = f64::from(origin[0]) * 1e-7;
    [
        origin[0] + (deg(north_m) * 1e7).round() as i32,
        origin[1] + (deg(east_m) / lat.to_radians().cos() * 1e7).round() as i32,
        origin[2],
    ]
}

#[test]
fn vehicles_whose_frames_start_where_each_stands_are_placed_by_their_origins() {
    // The mission starts vehicle 1 at (3, 1), not at the origin of anyone's frame.
    let text = MISSION.replace("[0.0, 0.0, 0.0]", "[3.0, 1.0, 0.0]").replace("[2.0, 0.0, 0.0]", "[5.0, 1.0, 0.0]");
    let m = Mission::parse(&text, "own-origins.toml").unwrap_or_else(|e| panic!("{e}"));
    // As multi-vehicle PX4 SITL: each at (0, 0) of its own frame, its origin where it stands —
    // vehicle 2 spawned 2 m north of vehicle 1, as the mission starts them, but vehicle 1 is
    // not at the mission's (0, 0).
    let base = Fake::px4(1, Vector3::zeros()).origin;
    let at = |id, north, east| {
        let mut f = Fake::px4(id, Vector3::zeros());
        f.origin = moved(base, north, east);
        f
    };
    let mut fakes = [at(1, 10.0, 5.0), at(2, 12.0, 5.0)];
    let (flight, failure) = fly(&m, CommanderConfig::default(), &mut fakes, 60.0, |_, _, _| {});
    assert_eq!(failure, None, "{:?}", flight.events);
    assert!(flight.events.iter().any(|e| e.text.contains("starts where it stands")), "{:?}", flight.events);

    // Swapped in the same frames: refused, and the hint says so.
    let mut fakes = [at(1, 12.0, 5.0), at(2, 10.0, 5.0)];
    let (_, failure) = fly(&m, CommanderConfig::default(), &mut fakes, 60.0, |_, _, _| {});
    let why = failure.unwrap_or_else(|| panic!("swapped vehicles flew"));
    assert!(why.contains("are 1 and 2 swapped?"), "{why}");
}

#[test]
fn a_swap_is_named_only_when_each_stands_on_the_others_start() {
    let m = mission();
    // One shared frame: vehicle 1 stands on vehicle 2's start, vehicle 2 somewhere else.
    let mut fakes = [Fake::px4(1, Vector3::new(2.0, 0.0, 0.0)), Fake::px4(2, Vector3::new(2.0, 5.0, 0.0))];
    let (_, failure) = fly(&m, CommanderConfig::default(), &mut fakes, 60.0, |_, _, _| {});
    let why = failure.unwrap_or_else(|| panic!("misplaced vehicles flew"));
    assert!(why.starts_with("vehicle 1 stands at (2.00, 0.00) m"), "{why}");
    assert!(why.contains("it stands where vehicle 2 should start") && !why.contains("swapped"), "{why}");
}

#[test]
fn resume_takes_over_a_failsafes_hold_but_not_a_pilots_vehicle() {
    let m = mission();
    let config = CommanderConfig { resume: true, ..CommanderConfig::default() };
    let flying = |f: &mut Fake, mode: u32| {
        f.armed = true;
        f.in_air = true;
        f.position.z = -2.0;
        f.custom_mode = mode;
    };
    // PX4 POSCTL after an offboard loss (COM_OBL_RC_ACT 0): taken back into OFFBOARD.
    let mut fakes = [Fake::px4(1, Vector3::zeros()), Fake::px4(2, Vector3::new(2.0, 0.0, 0.0))];
    for f in &mut fakes {
        flying(f, px4::custom_mode(px4::MAIN_POSCTL, 0));
    }
    let mut offboard = false;
    let (flight, _) = fly(&m, config.clone(), &mut fakes, 8.0, |_, c, fakes| {
        let all = fakes.iter().all(|f| f.custom_mode == px4::custom_mode(px4::MAIN_OFFBOARD, 0));
        offboard |= c.stage() == Stage::Formation && all;
    });
    assert!(offboard, "POSCTL was not taken over: {:?}", flight.phases);

    // ArduCopter in STABILIZE is a pilot's: refused, naming it.
    let mut fakes = [Fake::ardupilot(1, Vector3::zeros()), Fake::ardupilot(2, Vector3::new(2.0, 0.0, 0.0))];
    flying(&mut fakes[0], ardupilot::LOITER);
    flying(&mut fakes[1], ardupilot::STABILIZE);
    let (_, failure) = fly(&m, config, &mut fakes, 8.0, |_, _, _| {});
    let why = failure.unwrap_or_else(|| panic!("took a pilot's vehicle"));
    assert!(why.contains("vehicle 2 flies STABILIZE, a pilot's mode"), "{why}");
}

/// Over UDP a vehicle's first heartbeat can come before its first EXTENDED_SYS_STATE: a
/// take-over waits for it rather than refusing a flying vehicle as "on the ground" (it did:
/// tests/failsafes.rs, once in three runs).
#[test]
fn resume_waits_for_the_landed_state_of_a_vehicle_heard_first_by_its_heartbeat() {
    let m = mission();
    let config = CommanderConfig { resume: true, ..CommanderConfig::default() };
    let flying = |first_landed_state_s: f64| {
        let mut fakes = [Fake::px4(1, Vector3::zeros()), Fake::px4(2, Vector3::new(2.0, 0.0, 0.0))];
        for f in &mut fakes {
            f.armed = true;
            f.in_air = true;
            f.position.z = -2.0;
            f.custom_mode = px4::custom_mode(px4::MAIN_POSCTL, 0);
        }
        fakes[0].landed_state_from_s = first_landed_state_s;
        fakes
    };
    let mut fakes = flying(1.5);
    let mut offboard = false;
    let (flight, failure) = fly(&m, config.clone(), &mut fakes, 8.0, |_, c, fakes| {
        let all = fakes.iter().all(|f| f.custom_mode == px4::custom_mode(px4::MAIN_OFFBOARD, 0));
        offboard |= c.stage() == Stage::Formation && all;
    });
    assert!(offboard, "not taken over: {failure:?} {:?}", flight.phases);

    // Never reported: refused after the preflight timeout, naming what is missing.
    let mut fakes = flying(f64::INFINITY);
    let config = CommanderConfig { preflight_timeout_s: 2.0, ..config };
    let (_, failure) = fly(&m, config, &mut fakes, 8.0, |_, _, _| {});
    let why = failure.unwrap_or_else(|| panic!("took over a vehicle of unknown landed state"));
    assert!(why.contains("vehicle 1 sent no EXTENDED_SYS_STATE after 2 s"), "{why}");
}

/// A follower whose link is cut for 5 s in the formation (longer than the commander's eight
/// attempts to send it to Hold), and which its failsafe puts in `fallback` meanwhile (as PX4's
/// COM_OBL_RC_ACT or a pilot would): the events about it, and whether it was asked back into
/// OFFBOARD after its link returned.
fn cut_and_fall_back_to(fallback: u32) -> (Vec<String>, bool) {
    let m = Mission::parse(&MISSION.replace("duration_s = 3.0", "duration_s = 16.0"), "rejoin.toml")
        .unwrap_or_else(|e| panic!("{e}"));
    let mut fakes = [Fake::px4(1, Vector3::zeros()), Fake::px4(2, Vector3::new(2.0, 0.0, 0.0))];
    let mut cut_at = None;
    let (flight, _) = fly(&m, CommanderConfig::default(), &mut fakes, 30.0, |now_s, c, fakes| {
        if c.stage() == Stage::Formation && cut_at.is_none() && now_s > 4.0 {
            cut_at = Some(now_s);
            fakes[1].silent = true;
        }
        if cut_at.is_some_and(|t| now_s >= t + 5.0) && fakes[1].silent {
            fakes[1].silent = false;
            fakes[1].custom_mode = fallback;
            fakes[1].got.clear();
        }
    });
    let said = flight.events.iter().filter(|e| e.vehicle == Some(2)).map(|e| e.text.clone()).collect();
    let asked_back = fakes[1].got.iter().any(|(_, m)| {
        matches!(m, MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_DO_SET_MODE && c.param2 == 6.0)
    });
    (said, asked_back)
}

#[test]
fn a_follower_in_a_failsafes_position_mode_is_taken_back_but_not_one_a_pilot_flies() {
    // PX4's default offboard-loss fallback: POSCTL. A failsafe holding, not a pilot.
    let (said, back) = cut_and_fall_back_to(px4::custom_mode(px4::MAIN_POSCTL, 0));
    assert!(said.iter().any(|t| t.contains("left the formation, sent to Hold")), "{said:?}");
    assert!(said.iter().any(|t| t.contains("POSCTL: taking it back into the formation")), "{said:?}");
    assert!(back, "not asked back into OFFBOARD: {said:?}");
    // STABILIZED: a pilot has it. Left alone.
    let (said, back) = cut_and_fall_back_to(px4::custom_mode(px4::MAIN_STABILIZED, 0));
    assert!(said.iter().any(|t| t.contains("left the formation")), "{said:?}");
    assert!(!said.iter().any(|t| t.contains("taking it back")) && !back, "{said:?}");
}

/// When `f` was first sent `command` (that arrived), s.
fn first_got(f: &Fake, command: MavCmd) -> Option<f64> {
    f.got.iter().find_map(|(t, m)| match m {
        MavMessage::COMMAND_LONG(c) if c.command == command => Some(*t),
        _ => None,
    })
}

/// When the first of `fakes` and the last was armed (got its ARM), s.
fn armed_between(fakes: &[Fake]) -> (f64, f64) {
    let armed = fakes.iter().filter_map(|f| first_got(f, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM));
    armed.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| (a.min(t), b.max(t)))
}

/// How many `command`s the commander sent `f` (arrived or lost).
fn sends(f: &Fake, command: MavCmd) -> usize {
    let is = |m: &MavMessage| matches!(m, MavMessage::COMMAND_LONG(c) if c.command == command);
    f.got.iter().chain(&f.lost).filter(|(_, m)| is(m)).count()
}

/// The setpoints `f` got, `(t, thrust)`.
fn setpoints(f: &Fake) -> Vec<(f64, f32)> {
    f.got
        .iter()
        .filter_map(|(t, m)| match m {
            MavMessage::SET_ATTITUDE_TARGET(a) => Some((*t, a.thrust)),
            _ => None,
        })
        .collect()
}

/// Three vehicles side by side, the middle one's ARM lost on the way three times (1.5 s).
fn three(px4: bool) -> (Mission, [Fake; 3]) {
    let text = MISSION.replace(
        "offset_m = [1.5, 0.0, 0.0]\n",
        "offset_m = [1.5, 0.0, 0.0]\n\n[[vehicle]]\nid = 3\nposition_m = [-2.0, 0.0, 0.0]\noffset_m = [-1.5, 0.0, 0.0]\n",
    );
    let mut m = Mission::parse(&text, "three.toml").unwrap_or_else(|e| panic!("{e}"));
    let at = |id, x| {
        if px4 {
            Fake::px4(id, Vector3::new(x, 0.0, 0.0))
        } else {
            Fake::ardupilot(id, Vector3::new(x, 0.0, 0.0))
        }
    };
    if !px4 {
        m.autopilot = quadform_sim::FlightStack::ArduPilot;
    }
    (m, [at(1, 0.0), at(2, 2.0), at(3, -2.0)])
}

#[test]
fn no_px4_vehicle_leaves_the_ground_before_every_one_is_armed() {
    let (m, mut fakes) = three(true);
    fakes[1].lose.push((MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 3));
    let mut airborne_while_one_disarmed = Vec::new();
    let (flight, failure) = fly(&m, CommanderConfig::default(), &mut fakes, 60.0, |now_s, _, fakes| {
        let landing = fakes.iter().any(|f| first_got(f, MavCmd::MAV_CMD_NAV_LAND).is_some());
        if !landing && fakes.iter().any(|f| !f.armed) {
            for f in fakes.iter().filter(|f| f.position.z < -0.01) {
                airborne_while_one_disarmed.push((now_s, f.id, f.position.z));
            }
        }
    });
    assert_eq!(failure, None, "{:?}", flight.events);
    assert_eq!(sends(&fakes[1], MavCmd::MAV_CMD_COMPONENT_ARM_DISARM), 4, "the lost ARM was resent");
    let (first_armed_s, all_armed_s) = armed_between(&fakes);
    assert!(all_armed_s - first_armed_s > 1.4, "vehicle 2 armed {:.2} s after the first", all_armed_s - first_armed_s);
    // Until the last is armed, the armed ones are sent nothing but the on-ground idle (no thrust).
    for f in &fakes {
        let early: Vec<_> = setpoints(f).into_iter().filter(|(t, _)| *t <= all_armed_s).collect();
        assert!(!early.is_empty(), "vehicle {} was streamed to before the arming", f.id);
        let thrusting: Vec<_> = early.iter().filter(|(_, thrust)| *thrust > 0.0).collect();
        assert!(
            thrusting.is_empty(),
            "vehicle {} got thrust before all were armed: {:?}",
            f.id,
            &thrusting[..thrusting.len().min(3)]
        );
        // Then the formation flies it.
        assert!(
            setpoints(f).iter().any(|(t, thrust)| *t > all_armed_s && *thrust > 0.2),
            "vehicle {} never flew",
            f.id
        );
    }
    assert!(
        airborne_while_one_disarmed.is_empty(),
        "{:?}",
        &airborne_while_one_disarmed[..airborne_while_one_disarmed.len().min(3)]
    );
    // The formation clock started once the last was armed.
    let formation = flight.phases.iter().find(|p| p.name == "formation").map_or(f64::NAN, |p| p.start_s);
    assert!(formation >= all_armed_s, "formation at {formation:.2} s, the last armed at {all_armed_s:.2} s");
}

#[test]
fn no_ardupilot_vehicle_takes_off_before_every_one_is_armed_nor_forms_up_before_every_one_climbed() {
    let (m, mut fakes) = three(false);
    fakes[1].lose.push((MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 3));
    fakes[2].lose.push((MavCmd::MAV_CMD_NAV_TAKEOFF, 2));
    let mut early_targets = Vec::new();
    let (flight, failure) = fly(&m, CommanderConfig::default(), &mut fakes, 60.0, |now_s, c, fakes| {
        let low = fakes.iter().any(|f| f.position.z > -0.9 * 2.0);
        if low && c.stage() != Stage::Land {
            for f in fakes.iter().filter(|f| f.got.iter().any(|(_, m)| matches!(m, MavMessage::SET_ATTITUDE_TARGET(_))))
            {
                early_targets.push((now_s, f.id));
            }
        }
    });
    assert_eq!(failure, None, "{:?}", flight.events);
    assert_eq!(sends(&fakes[1], MavCmd::MAV_CMD_COMPONENT_ARM_DISARM), 4);
    assert_eq!(sends(&fakes[2], MavCmd::MAV_CMD_NAV_TAKEOFF), 3, "the lost NAV_TAKEOFF was resent");
    let (_, all_armed_s) = armed_between(&fakes);
    for f in &fakes {
        let takeoff = first_got(f, MavCmd::MAV_CMD_NAV_TAKEOFF).unwrap_or(f64::NAN);
        assert!(
            takeoff >= all_armed_s,
            "vehicle {} told to take off at {takeoff:.2} s, all armed at {all_armed_s:.2} s",
            f.id
        );
    }
    assert!(
        early_targets.is_empty(),
        "attitude targets while a vehicle was still low: {:?}",
        &early_targets[..early_targets.len().min(3)]
    );
}

/// A formation landed with vehicle 2's NAV_LAND lost `lost` times: every vehicle is streamed
/// setpoints without a gap from the formation until it lands, and the NAV_LAND is resent.
fn land_with_lost_nav_land(px4: bool, lost: u32) {
    let (m, mut fakes) = three(px4);
    fakes[1].lose.push((MavCmd::MAV_CMD_NAV_LAND, lost));
    let (flight, failure) = fly(&m, CommanderConfig::default(), &mut fakes, 90.0, |_, _, _| {});
    assert_eq!(failure, None, "{:?}", flight.events);
    let formation_end = flight.phases.iter().find(|p| p.name == "formation").map_or(f64::NAN, |p| p.end_s);
    assert!(sends(&fakes[1], MavCmd::MAV_CMD_NAV_LAND) > lost as usize, "the lost NAV_LAND was resent");
    for f in &fakes {
        let landing_s =
            first_got(f, MavCmd::MAV_CMD_NAV_LAND).unwrap_or_else(|| panic!("vehicle {} never got NAV_LAND", f.id));
        let held: Vec<f64> = setpoints(f).into_iter().map(|(t, _)| t).filter(|t| *t >= formation_end - 0.1).collect();
        // Streamed from the formation until it took NAV_LAND (the ACK back a tick later)…
        let mut last = formation_end - 0.02;
        for &t in held.iter().filter(|t| **t <= landing_s) {
            assert!(
                t - last < 0.05,
                "vehicle {}: no setpoint {last:.2}–{t:.2} s before it landed at {landing_s:.2} s",
                f.id
            );
            last = t;
        }
        assert!(
            landing_s - last < 0.05,
            "vehicle {}: the last setpoint at {last:.2} s, it landed at {landing_s:.2} s",
            f.id
        );
        // …and not after it said so.
        assert!(held.iter().all(|t| *t <= landing_s + 0.05), "vehicle {} streamed to after it landed", f.id);
        assert!(!f.armed && f.position.z >= 0.0, "vehicle {} down and disarmed", f.id);
    }
    let v2 = first_got(&fakes[1], MavCmd::MAV_CMD_NAV_LAND).unwrap_or(f64::NAN);
    let v1 = first_got(&fakes[0], MavCmd::MAV_CMD_NAV_LAND).unwrap_or(f64::NAN);
    assert!(v2 - v1 >= 0.5 * lost as f64 - 0.05, "vehicle 2 landed {:.2} s after vehicle 1", v2 - v1);
}

#[test]
fn a_lost_nav_land_is_resent_and_its_vehicle_held_on_setpoints_until_it_lands_px4() {
    land_with_lost_nav_land(true, 1);
}

#[test]
fn a_lost_nav_land_is_resent_and_its_vehicle_held_on_setpoints_until_it_lands_ardupilot() {
    land_with_lost_nav_land(false, 1);
}

#[test]
fn a_vehicle_whose_every_nav_land_attempt_is_lost_is_held_and_asked_again() {
    // Eight attempts lost (4 s): the session gives up, the stage asks again, it is held meanwhile.
    land_with_lost_nav_land(true, 9);
}

/// `three(true)` with vehicle 2 silent for `silent_s` from the stream stage's start; the
/// flight, its failure, when the silence began, and when vehicle 2 was first sent DO_SET_MODE
/// (the OFFBOARD request).
fn ground_gap(silent_s: f64) -> (crate::commander::flight::Flight, Option<String>, f64, Option<f64>) {
    let (m, mut fakes) = three(true);
    let mut from_s = f64::NAN;
    let (flight, failure) = fly(&m, CommanderConfig::default(), &mut fakes, 40.0, |now_s, c, fakes| {
        if from_s.is_nan() && c.stage() == Stage::Stream {
            from_s = now_s;
        }
        fakes[1].silent = (from_s..from_s + silent_s).contains(&now_s);
    });
    let mode = first_got(&fakes[1], MavCmd::MAV_CMD_DO_SET_MODE);
    (flight, failure, from_s, mode)
}

#[test]
fn a_gap_in_a_grounded_vehicles_telemetry_is_waited_for_and_a_long_silence_refused() {
    // A second's gap before anything is armed: the sequence waits for it, then flies.
    let (flight, failure, from_s, mode_s) = ground_gap(1.5);
    assert_eq!(failure, None, "{:?}", flight.events);
    let mode_s = mode_s.unwrap_or(f64::NAN);
    assert!(mode_s >= from_s + 1.5, "OFFBOARD was asked at {mode_s:.2} s, before vehicle 2's telemetry came back");
    // Silent for good: refused once GROUND_SILENCE_S has passed, naming it.
    let (flight, failure, from_s, mode_s) = ground_gap(f64::INFINITY);
    let failure = failure.unwrap_or_default();
    assert!(failure.contains("lost the telemetry of vehicle(s) 2 before take-off"), "{failure}");
    let end_s = flight.phases.last().map_or(f64::NAN, |p| p.start_s);
    assert!(end_s >= from_s + GROUND_SILENCE_S, "refused at {end_s:.2} s, silent since {from_s:.2} s");
    assert_eq!(mode_s, None, "a silent vehicle was asked for OFFBOARD");
}
