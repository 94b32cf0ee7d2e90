//! Scenario tests of the `px4` and `ardupilot` dialects: the autopilot in lockstep with a real
//! [`Vehicle`] on a ground plane at 1 kHz, as `tests.rs` does for the `quadform` stack.

use nalgebra::Vector3;

use super::*;
use crate::state::RigidBodyState;
use crate::vehicle::Ground;

const DT: f64 = 1e-3;

struct Sim {
    ap: Autopilot,
    v: Vehicle,
    t: f64,
    texts: Vec<(Severity, String)>,
}

impl Sim {
    fn new(stack: FlightStack) -> Self {
        let a = Airframe::paper();
        let p = Profile::realistic(&a, 2.5);
        let g = AttitudeGains::default();
        let v = Vehicle::new(a, p, g, RigidBodyState::at_rest(Vector3::new(3.0, -2.0, 0.0)), Some(Ground { z_m: 0.0 }));
        Self { ap: Autopilot::for_stack(stack, &a, &p, g), v, t: 0.0, texts: Vec::new() }
    }

    fn step(&mut self) {
        self.ap.update(self.t, &mut self.v);
        self.v.step(DT);
        self.t += DT;
        for (s, m) in self.ap.take_status_texts() {
            assert!(m.len() <= STATUS_TEXT_MAX_LEN, "{m:?}");
            self.texts.push((s, m));
        }
    }

    fn run(&mut self, seconds: f64, mut each: impl FnMut(&mut Sim)) {
        let end = self.t + seconds;
        while self.t < end - 1e-9 {
            each(self);
            self.step();
        }
    }

    fn run_until(&mut self, max_s: f64, mut done: impl FnMut(&Sim) -> bool) -> bool {
        let end = self.t + max_s;
        while self.t < end {
            if done(self) {
                return true;
            }
            self.step();
        }
        done(self)
    }

    fn said(&mut self, text: &str) -> bool {
        let new = self.ap.take_status_texts();
        self.texts.extend(new);
        self.texts.iter().any(|(_, m)| m.contains(text))
    }

    fn hover_target(&self) -> AttitudeTarget {
        AttitudeTarget::level(self.ap.hover_throttle() as f32)
    }

    fn stream(&mut self, seconds: f64) {
        let target = self.hover_target();
        self.run(seconds, |s| {
            if ((s.t * 1000.0).round() as u64).is_multiple_of(20) {
                let t = s.t;
                s.ap.offboard_setpoint(t, &target).unwrap_or_else(|e| panic!("{e}"));
            }
        });
    }

    fn z(&self) -> f64 {
        self.v.state.position_m.z
    }
}

// ----- PX4 -----

fn px4_in_offboard_at(height_m: f64) -> Sim {
    let mut s = Sim::new(FlightStack::Px4);
    let (t, v) = (s.t, s.v.clone());
    assert_eq!(s.ap.command_takeoff(t, Some(height_m), &v), CommandOutcome::Accepted);
    assert_eq!(s.ap.command_arm(t, true, false, &v), CommandOutcome::Accepted);
    assert!(s.run_until(15.0, |s| s.ap.mode() == FlightMode::Hold), "took off");
    s.stream(1.2);
    let (t, v) = (s.t, s.v.clone());
    assert_eq!(s.ap.command_set_mode(t, 1, 6, 0, &v), CommandOutcome::Accepted);
    s.stream(1.0);
    assert_eq!(s.ap.mode(), FlightMode::Offboard);
    s
}

#[test]
fn px4_heartbeat_and_parameters_are_px4s() {
    let s = Sim::new(FlightStack::Px4);
    assert_eq!(s.ap.heartbeat(), Heartbeat::of(FlightMode::Position, false, false));
    assert_eq!(s.ap.heartbeat().custom_mode, 0x0003_0000);
    assert_eq!(s.ap.param_by_name("COM_OBL_RC_ACT"), Some((2, ParamValue::Int32(0))));
    assert_eq!(s.ap.param_by_name("MPC_THR_HOVER").map(|(_, v)| v), Some(ParamValue::Real32(0.5)));
    for gone in ["QF_ATT_K3", "QF_ATT_K4", "QF_MASS_KG", "COM_OBL_ACT"] {
        assert!(s.ap.param_by_name(gone).is_none(), "{gone}");
    }
    assert_eq!(s.ap.param_count(), px4::TABLE.len());
    let g = s.ap.px4_gains().unwrap_or_else(|| panic!("px4 gains"));
    assert_eq!((g.mc_roll_p, g.mc_rate_k.z, g.mc_rate_int_lim.y), (6.5, 1.0, 0.3));
    assert!(s.ap.ardupilot_gains().is_none());
}

#[test]
fn px4_param_set_takes_effect_at_once_in_the_getter() {
    let mut s = Sim::new(FlightStack::Px4);
    let before = s.ap.params().revision();
    assert_eq!(s.ap.param_set("MC_ROLLRATE_P", 0.2).map(|(_, v)| v), Ok(ParamValue::Real32(0.2)));
    assert_eq!(s.ap.px4_gains().map(|g| g.mc_rate_p.x), Some(f64::from(0.2f32)));
    assert!(s.ap.params().revision() > before);
    // Integers need whole numbers; Stabilized needs sticks; the range is said in words.
    for (name, v) in [("COM_OBL_RC_ACT", 0.5), ("COM_OBL_RC_ACT", 2.0), ("COM_OBL_RC_ACT", 9.0), ("MC_ROLL_P", 99.0)] {
        match s.ap.param_set(name, v) {
            Err(ParamError::OutOfRange(m)) => assert!(m.len() <= 50 && m.starts_with(name), "{m}"),
            other => panic!("{name} {v}: {other:?}"),
        }
    }
    assert_eq!(s.ap.param_set("COM_OBL_RC_ACT", 4.0), Ok((2, ParamValue::Int32(4))));
    assert_eq!(s.ap.params().offboard_fallback, OffboardFallback::Land);
}

#[test]
fn px4_offboard_loss_falls_back_to_position_by_default() {
    let mut s = px4_in_offboard_at(3.0);
    let p0 = s.v.state.position_m;
    // The stream stops: COM_OF_LOSS_T (1 s) later, Position at once (no COM_FAIL_ACT_T delay).
    s.run(0.9, |_| {});
    assert_eq!(s.ap.mode(), FlightMode::Offboard);
    s.run(0.2, |_| {});
    assert_eq!(s.ap.mode(), FlightMode::Position);
    assert_eq!(s.ap.heartbeat().custom_mode, 0x0003_0000, "the heartbeat shows it");
    assert_eq!(s.ap.system_status(), SystemStatus::Critical);
    assert!(s.said("Failsafe: offboard lost, position mode"), "{:?}", s.texts);
    s.run(8.0, |_| {});
    assert_eq!(s.ap.mode(), FlightMode::Position, "it keeps holding");
    assert!((s.v.state.position_m - p0).norm() < 0.5, "held near where it was: {:?}", s.v.state.position_m);
    assert!(s.ap.armed());
}

#[test]
fn px4_offboard_loss_with_land_holds_com_fail_act_t_then_lands() {
    let mut s = px4_in_offboard_at(3.0);
    assert!(s.ap.param_set("COM_OBL_RC_ACT", 4.0).is_ok());
    s.run(1.1, |_| {});
    assert_eq!(s.ap.mode(), FlightMode::Hold, "COM_FAIL_ACT_T in Hold first");
    s.run(5.0, |_| {});
    assert_eq!(s.ap.mode(), FlightMode::Land);
    assert_eq!(s.ap.heartbeat().custom_mode, 0x0604_0000);
    assert!(s.run_until(20.0, |s| !s.ap.armed()), "landed and disarmed");
    assert!(s.v.on_ground);
}

#[test]
fn px4_offboard_loss_with_return_flies_home_and_lands() {
    let mut s = px4_in_offboard_at(3.0);
    assert!(s.ap.param_set("COM_OBL_RC_ACT", 3.0).is_ok());
    assert!(s.ap.param_set("RTL_RETURN_ALT", 5.0).is_ok());
    assert!(s.ap.param_set("COM_FAIL_ACT_T", 0.0).is_ok());
    s.run(1.1, |_| {});
    assert_eq!(s.ap.mode(), FlightMode::Return);
    assert_eq!(s.ap.heartbeat().custom_mode, 0x0504_0000);
    assert!(s.run_until(20.0, |s| s.z() < -4.85), "climbs to RTL_RETURN_ALT");
    assert!(s.run_until(60.0, |s| !s.ap.armed()), "lands at home and disarms");
    let p = s.v.state.position_m;
    assert!((p.x - 3.0).abs() < 0.6 && (p.y + 2.0).abs() < 0.6, "at home: {p:?}");
}

#[test]
fn px4_offboard_loss_with_terminate_stops_the_motors() {
    let mut s = px4_in_offboard_at(2.0);
    assert!(s.ap.param_set("COM_OBL_RC_ACT", 6.0).is_ok());
    s.run(1.1, |_| {});
    assert!(!s.ap.armed());
    assert!(s.said("motors off"));
}

#[test]
fn px4_accepts_auto_rtl_and_the_quadform_stack_does_not() {
    let mut s = Sim::new(FlightStack::Px4);
    let (t, v) = (s.t, s.v.clone());
    assert_eq!(s.ap.command_set_mode(t, 1, 4, 5, &v), CommandOutcome::Accepted);
    assert_eq!(s.ap.mode(), FlightMode::Return);
    let mut q = Sim::new(FlightStack::Quadform);
    assert_eq!(q.ap.command_set_mode(t, 1, 4, 5, &v), CommandOutcome::Unsupported);
    assert_eq!(q.ap.command_return(t, &v), CommandOutcome::Unsupported);
    // SET_MODE's custom_mode decodes the same way.
    assert_eq!(s.ap.command_set_custom_mode(t, 1, 0x0304_0000, &v), CommandOutcome::Accepted);
    assert_eq!(s.ap.mode(), FlightMode::Hold);
}

#[test]
fn refused_param_sets_say_why_in_a_sentence() {
    for stack in FlightStack::ALL {
        let mut s = Sim::new(stack);
        for name in ["NO_SUCH_PARAM_AT_ALL", "MPC_THR_HOVER", "MOT_THST_HOVER", "QF_MASS_KG", "SYSID_THISMAV"] {
            if let Err(e) = s.ap.param_set(name, 1e9) {
                let text = e.status_text(stack, name);
                assert!(text.len() <= STATUS_TEXT_MAX_LEN && !text.contains("OutOfRange"), "{stack}: {text}");
                assert!(text.chars().all(|c| c.is_ascii() && !c.is_ascii_control()), "{text}");
            }
        }
    }
    let e = ParamError::Unknown.status_text(FlightStack::Px4, "ABCDEFGHIJKLMNOPQRSTUVWXYZ");
    assert_eq!(e, "[pm] unknown param: ABCDEFGHIJKLMNOP");
}

// ----- ArduPilot -----

fn ardupilot() -> Sim {
    Sim::new(FlightStack::ArduPilot)
}

fn set_mode(s: &mut Sim, number: u32) -> CommandOutcome {
    let (t, v) = (s.t, s.v.clone());
    s.ap.command_set_custom_mode(t, 1, number, &v)
}

fn arm(s: &mut Sim) -> CommandOutcome {
    let (t, v) = (s.t, s.v.clone());
    s.ap.command_arm(t, true, false, &v)
}

fn takeoff(s: &mut Sim, h: f64) -> CommandOutcome {
    let (t, v) = (s.t, s.v.clone());
    s.ap.command_takeoff(t, Some(h), &v)
}

fn ardupilot_hovering_in_guided(h: f64) -> Sim {
    let mut s = ardupilot();
    assert_eq!(set_mode(&mut s, 4), CommandOutcome::Accepted);
    assert_eq!(arm(&mut s), CommandOutcome::Accepted);
    assert_eq!(takeoff(&mut s, h), CommandOutcome::Accepted);
    assert!(s.run_until(15.0, |s| s.z() < -(h - 0.1) && s.v.state.velocity_mps.norm() < 0.1), "took off");
    s
}

#[test]
fn ardupilot_heartbeat_is_arducopters() {
    let mut s = ardupilot();
    let hb = s.ap.heartbeat();
    assert_eq!((hb.custom_mode, hb.base_mode, hb.system_status), (0, 0x51, SystemStatus::Standby), "STABILIZE");
    for (n, mode) in
        [(4, FlightMode::Guided), (5, FlightMode::Hold), (16, FlightMode::Position), (0, FlightMode::Manual)]
    {
        assert_eq!(set_mode(&mut s, n), CommandOutcome::Accepted, "{n}");
        assert_eq!((s.ap.mode(), s.ap.heartbeat().custom_mode), (mode, n), "round trip {n}");
    }
    assert_eq!(set_mode(&mut s, 4), CommandOutcome::Accepted);
    assert_eq!(arm(&mut s), CommandOutcome::Accepted);
    let hb = s.ap.heartbeat();
    assert_eq!((hb.custom_mode, hb.base_mode, hb.system_status), (4, 0xD9, SystemStatus::Active));
    // Modes it does not fly, numbers ArduCopter does not know, no CUSTOM_MODE_ENABLED.
    assert_eq!(set_mode(&mut s, 3), CommandOutcome::Failed);
    assert_eq!(set_mode(&mut s, 99), CommandOutcome::Failed);
    assert!(s.said("No such mode 99"));
    let (t, v) = (s.t, s.v.clone());
    assert_eq!(s.ap.command_set_custom_mode(t, 0, 4, &v), CommandOutcome::Unsupported);
    // DO_SET_MODE's param2 is the mode number.
    assert_eq!(s.ap.command_set_mode(t, 1, 5, 0, &v), CommandOutcome::Accepted);
    assert_eq!(s.ap.mode(), FlightMode::Hold);
}

#[test]
fn ardupilot_guided_arm_takeoff_hover_land() {
    let mut s = ardupilot();
    // Takeoff needs GUIDED and arming.
    assert_eq!(takeoff(&mut s, 5.0), CommandOutcome::Failed);
    assert_eq!(set_mode(&mut s, 4), CommandOutcome::Accepted);
    assert_eq!(takeoff(&mut s, 5.0), CommandOutcome::Failed, "disarmed");
    assert_eq!(arm(&mut s), CommandOutcome::Accepted);
    assert_eq!(takeoff(&mut s, 5.0), CommandOutcome::Accepted);
    s.run(0.5, |_| {});
    assert_eq!(s.ap.landed_state(&s.v), LandedState::Takeoff);
    assert_eq!(s.ap.heartbeat().custom_mode, 4, "still GUIDED");
    assert!(s.run_until(15.0, |s| s.ap.landed_state(&s.v) == LandedState::InAir && s.z() < -4.9));
    // Hover: GUIDED holds where it took off to.
    s.run(3.0, |_| {});
    let p = s.v.state.position_m;
    assert!((p - Vector3::new(3.0, -2.0, -5.0)).norm() < 0.1, "{p:?}");
    // LAND: descends, disarms a second after touchdown.
    assert_eq!(set_mode(&mut s, 9), CommandOutcome::Accepted);
    assert_eq!(s.ap.landed_state(&s.v), LandedState::Landing);
    assert!(s.run_until(20.0, |s| s.v.on_ground), "touched down");
    assert!(s.ap.armed());
    assert!(s.run_until(1.2, |s| !s.ap.armed()), "disarmed after the land detector");
}

#[test]
fn ardupilot_arming_checks_and_disarm_delay() {
    let mut s = ardupilot();
    assert_eq!(set_mode(&mut s, 9), CommandOutcome::Accepted);
    assert_eq!(arm(&mut s), CommandOutcome::Failed);
    assert!(s.said("Arm: Mode not armable"));
    s.ap.fail_preflight_check("Gyros not healthy");
    assert_eq!(set_mode(&mut s, 4), CommandOutcome::Accepted);
    assert_eq!(arm(&mut s), CommandOutcome::Failed);
    assert!(s.said("Arm: Gyros not healthy"));
    s.ap.clear_preflight_failure();
    assert_eq!(arm(&mut s), CommandOutcome::Accepted);
    // Armed on the ground, never taking off: DISARM_DELAY (10 s).
    s.run(9.9, |_| {});
    assert!(s.ap.armed());
    s.run(0.2, |_| {});
    assert!(!s.ap.armed());
}

#[test]
fn ardupilot_attitude_targets_count_only_in_guided() {
    let mut s = ardupilot_hovering_in_guided(4.0);
    assert_eq!(set_mode(&mut s, 5), CommandOutcome::Accepted);
    let tilted = AttitudeTarget {
        q_wxyz: [0.9962, 0.0872, 0.0, 0.0],
        body_rate_radps: [0.0; 3],
        thrust_norm: s.ap.hover_throttle() as f32,
        type_mask: 0,
    };
    let t = s.t;
    assert!(s.ap.offboard_setpoint(t, &tilted).is_ok());
    assert_eq!(s.ap.ignored_setpoints(), 1, "ignored in LOITER");
    s.run(1.0, |_| {});
    assert!(s.v.state.velocity_mps.norm() < 0.1, "still loitering");
}

#[test]
fn ardupilot_guid_timeout_levels_the_vehicle_and_holds_the_climb_rate() {
    let mut s = ardupilot_hovering_in_guided(5.0);
    // 10° of roll for 2 s, streamed: the vehicle accelerates east.
    let q = UnitQuaternion::from_euler_angles(10f64.to_radians(), 0.0, 0.0);
    let tilted = AttitudeTarget {
        q_wxyz: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
        body_rate_radps: [0.0; 3],
        thrust_norm: (s.ap.hover_throttle() / 10f64.to_radians().cos()) as f32,
        type_mask: 0,
    };
    s.run(2.0, |s| {
        if ((s.t * 1000.0).round() as u64).is_multiple_of(20) {
            let t = s.t;
            s.ap.offboard_setpoint(t, &tilted).unwrap_or_else(|e| panic!("{e}"));
        }
    });
    assert!(s.v.state.velocity_mps.y > 0.5, "flew the target: {:?}", s.v.state.velocity_mps);
    // The stream stops: the last target for GUID_TIMEOUT (3 s), then level, climb rate 0.
    s.run(2.9, |_| {});
    assert!(crate::frame::tilt_rad(&s.v.state.attitude) > 5f64.to_radians(), "still the target");
    s.run(1.0, |_| {});
    assert!(crate::frame::tilt_rad(&s.v.state.attitude) < 1f64.to_radians(), "level");
    assert_eq!(s.ap.mode(), FlightMode::Guided);
    let vy = s.v.state.velocity_mps.y;
    s.run(2.0, |_| {});
    assert!(s.v.state.velocity_mps.z.abs() < 0.05, "climb rate 0: {:?}", s.v.state.velocity_mps);
    // No position hold: it drifts on, slowed by drag only (a hold would stop it in 2 s).
    assert!(s.v.state.velocity_mps.y > 0.6 * vy, "drifts on: {vy} → {:?}", s.v.state.velocity_mps);
}

#[test]
fn ardupilot_gcs_failsafe_rtl_when_the_gcs_heartbeat_stops() {
    let mut s = ardupilot();
    assert!(s.ap.param_set("FS_GCS_ENABLE", 1.0).is_ok());
    assert!(s.ap.param_set("RTL_ALT", 600.0).is_ok());
    assert_eq!(s.ap.params().return_alt_m, 6.0);
    let beat = |s: &mut Sim| {
        if ((s.t * 1000.0).round() as u64).is_multiple_of(1000) {
            let t = s.t;
            s.ap.gcs_heartbeat(t, 255);
            s.ap.gcs_heartbeat(t, 42); // another system: does not count
        }
    };
    assert_eq!(set_mode(&mut s, 4), CommandOutcome::Accepted);
    assert_eq!(arm(&mut s), CommandOutcome::Accepted);
    assert_eq!(takeoff(&mut s, 3.0), CommandOutcome::Accepted);
    s.run(8.0, beat);
    assert_eq!(s.ap.mode(), FlightMode::Guided, "{:?}", s.texts);
    // Silence since the last heartbeat (t = 7 s): FS_GCS_TIMEOUT (5 s) later, RTL.
    s.run(3.9, |_| {});
    assert_eq!(s.ap.mode(), FlightMode::Guided);
    s.run(0.2, |_| {});
    assert_eq!(s.ap.mode(), FlightMode::Return);
    assert_eq!(s.ap.heartbeat().custom_mode, 6);
    assert_eq!(s.ap.system_status(), SystemStatus::Critical);
    assert!(s.said("GCS Failsafe"));
    // The GCS comes back: cleared, still RTL.
    let t = s.t;
    s.ap.gcs_heartbeat(t, 255);
    assert!(s.said("GCS Failsafe Cleared"));
    assert_eq!((s.ap.mode(), s.ap.system_status()), (FlightMode::Return, SystemStatus::Active));
    assert!(s.run_until(60.0, |s| !s.ap.armed()), "returned, landed, disarmed");
}

#[test]
fn ardupilot_gcs_failsafe_is_off_by_default_and_needs_a_gcs_first() {
    let mut s = ardupilot_hovering_in_guided(3.0);
    s.run(8.0, |_| {});
    assert_eq!(s.ap.mode(), FlightMode::Guided, "FS_GCS_ENABLE 0");
    assert!(s.ap.param_set("FS_GCS_ENABLE", 5.0).is_ok());
    s.run(8.0, |_| {});
    assert_eq!(s.ap.mode(), FlightMode::Guided, "no GCS heard yet: no failsafe");
    let t = s.t;
    s.ap.gcs_heartbeat(t, 255);
    s.run(5.1, |_| {});
    assert_eq!(s.ap.mode(), FlightMode::Land);
}

#[test]
fn ardupilot_params_are_typed_and_rounded() {
    let mut s = ardupilot();
    assert_eq!(s.ap.param_by_name("FS_GCS_ENABLE").map(|(_, v)| v), Some(ParamValue::Int8(0)));
    assert_eq!(s.ap.param_by_name("SYSID_MYGCS").map(|(_, v)| v), Some(ParamValue::Int16(255)));
    assert_eq!(s.ap.param_by_name("GUID_OPTIONS").map(|(_, v)| v), Some(ParamValue::Int32(0)));
    assert_eq!(s.ap.param_by_name("GUID_TIMEOUT").map(|(_, v)| v), Some(ParamValue::Real32(3.0)));
    assert_eq!(s.ap.param_by_name("FS_GCS_TIMEOUT").map(|(_, v)| v), Some(ParamValue::Real32(5.0)));
    assert_eq!(s.ap.param_by_name("MOT_THST_HOVER").map(|(_, v)| v), Some(ParamValue::Real32(0.4)), "learned");
    assert_eq!(s.ap.param_set("DISARM_DELAY", 4.6).map(|(_, v)| v), Ok(ParamValue::Int8(5)));
    assert_eq!(s.ap.params().disarm_preflight_s, 5.0);
    assert!(matches!(s.ap.param_set("SYSID_THISMAV", 3.0), Err(ParamError::ReadOnly)));
    assert!(s.ap.param_set("GUID_OPTIONS", 8.0).is_ok());
    let g = s.ap.ardupilot_gains().unwrap_or_else(|| panic!("gains"));
    assert!(g.thrust_is_thrust());
    assert_eq!((g.atc_ang_p.x, g.atc_rat_p.z, g.atc_rat_d.x), (4.5, 0.18, 0.0036));
    assert!(s.ap.param_by_name("MC_ROLL_P").is_none() && s.ap.param_by_name("QF_ATT_K3").is_none());
}

// ----- the parameters reach the inner loop -----

/// A `stack` vehicle (its own inner loop, not quadform's law) under `stack`'s autopilot.
fn flying_its_stack(stack: FlightStack) -> Sim {
    let mut s = Sim::new(stack);
    s.v = s.v.clone().with_stack(stack);
    s
}

/// Send `target` at 50 Hz for `seconds`, calling `each` every step.
fn stream_target(s: &mut Sim, target: &AttitudeTarget, seconds: f64, mut each: impl FnMut(&Sim)) {
    s.run(seconds, |s| {
        if ((s.t * 1000.0).round() as u64).is_multiple_of(20) {
            let t = s.t;
            s.ap.offboard_setpoint(t, target).unwrap_or_else(|e| panic!("{e}"));
        }
        each(s);
    });
}

/// A PX4 vehicle flying PX4's inner loop, hovering in Offboard at 3 m.
fn px4_stack_in_offboard() -> Sim {
    let mut s = flying_its_stack(FlightStack::Px4);
    let (t, v) = (s.t, s.v.clone());
    assert_eq!(s.ap.command_takeoff(t, Some(3.0), &v), CommandOutcome::Accepted);
    assert_eq!(s.ap.command_arm(t, true, false, &v), CommandOutcome::Accepted);
    assert!(s.run_until(15.0, |s| s.ap.mode() == FlightMode::Hold), "took off");
    let hover = AttitudeTarget::level(s.v.hover_throttle().unwrap_or(0.4) as f32);
    stream_target(&mut s, &hover, 1.2, |_| {});
    let (t, v) = (s.t, s.v.clone());
    assert_eq!(s.ap.command_set_mode(t, 1, 6, 0, &v), CommandOutcome::Accepted);
    stream_target(&mut s, &hover, 0.5, |_| {});
    assert_eq!(s.ap.mode(), FlightMode::Offboard);
    s
}

/// The time a 10° roll target takes to reach 63 % of the roll, s.
fn roll_step_t63_s(s: &mut Sim) -> f64 {
    let roll = 10f64.to_radians();
    let q = UnitQuaternion::from_euler_angles(roll, 0.0, 0.0);
    let hover = s.v.hover_throttle().unwrap_or(0.4);
    let target = AttitudeTarget {
        q_wxyz: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
        body_rate_radps: [0.0; 3],
        thrust_norm: (hover / roll.cos()) as f32,
        type_mask: 0,
    };
    let t0 = s.t;
    let mut t63 = f64::INFINITY;
    stream_target(s, &target, 1.0, |s| {
        let (r, _, _) = s.v.state.attitude.euler_angles();
        if t63.is_infinite() && r >= 0.63 * roll {
            t63 = s.t - t0;
        }
    });
    t63
}

fn px4_loop(v: &Vehicle) -> &crate::stack::Px4InnerLoop {
    match &v.inner {
        InnerLoop::Px4(l) => l,
        _ => panic!("not a PX4 vehicle"),
    }
}

fn ardupilot_loop(v: &Vehicle) -> &crate::stack::ArduPilotInnerLoop {
    match &v.inner {
        InnerLoop::ArduPilot(l) => l,
        _ => panic!("not an ArduPilot vehicle"),
    }
}

#[test]
fn px4_param_set_of_mc_roll_p_retunes_the_attitude_loop_in_flight() {
    let mut slow = px4_stack_in_offboard();
    let mut fast = px4_stack_in_offboard();
    assert_eq!(px4_loop(&fast.v).gains, crate::stack::Px4Gains::default(), "the table's defaults");
    assert_eq!(slow.ap.param_set("MC_ROLL_P", 4.0).map(|(_, v)| v), Ok(ParamValue::Real32(4.0)));
    let integral = px4_loop(&fast.v).rate_integral;
    assert_eq!(fast.ap.param_set("MC_ROLL_P", 8.0).map(|(_, v)| v), Ok(ParamValue::Real32(8.0)));
    fast.step();
    slow.step();
    let l = px4_loop(&fast.v);
    assert_eq!((l.gains.mc_roll_p, px4_loop(&slow.v).gains.mc_roll_p), (8.0, 4.0), "at the next update");
    assert!((l.rate_integral - integral).norm() < 0.01, "the integrator is kept: {integral} → {}", l.rate_integral);
    let (t_slow, t_fast) = (roll_step_t63_s(&mut slow), roll_step_t63_s(&mut fast));
    println!("10° roll step t63: MC_ROLL_P 4 {t_slow:.3} s, 8 {t_fast:.3} s");
    assert!(t_slow > 0.2 && t_slow < 0.35, "{t_slow}");
    assert!(t_fast < 0.7 * t_slow, "P doubled: {t_fast} vs {t_slow}");
    // Every gain reaches the loop, as PX4 reads it; the loop rate needs a reboot.
    assert!(fast.ap.param_set("MC_ROLLRATE_P", 0.2).is_ok() && fast.ap.param_set("IMU_GYRO_CUTOFF", 60.0).is_ok());
    assert!(fast.ap.param_set("IMU_GYRO_RATEMAX", 800.0).is_ok());
    fast.step();
    let l = px4_loop(&fast.v);
    assert_eq!((l.gains.mc_rate_p.x, l.gains.imu_gyro_cutoff_hz), (f64::from(0.2f32), 60.0));
    assert_eq!(l.gains.imu_gyro_ratemax_hz, 400.0, "IMU_GYRO_RATEMAX takes effect at reboot");
    assert!(l.torque_norm.iter().chain([l.thrust_norm].iter()).all(|u| u.is_finite()));
}

/// An ArduPilot vehicle flying ArduCopter's inner loop, hovering in GUIDED at 5 m after a
/// takeoff, `GUID_OPTIONS` set to `options` first.
fn ardupilot_stack_hovering_in_guided(options: f32) -> Sim {
    let mut s = flying_its_stack(FlightStack::ArduPilot);
    assert_eq!(s.ap.param_set("GUID_OPTIONS", options).map(|(_, v)| v), Ok(ParamValue::Int32(options as i32)));
    assert_eq!(set_mode(&mut s, 4), CommandOutcome::Accepted);
    assert_eq!(arm(&mut s), CommandOutcome::Accepted);
    assert_eq!(takeoff(&mut s, 5.0), CommandOutcome::Accepted);
    assert!(s.run_until(20.0, |s| s.z() < -4.95 && s.v.state.velocity_mps.norm() < 0.01), "took off");
    assert_eq!(ardupilot_loop(&s.v).gains.guid_options, options as u32, "GUID_OPTIONS reached the loop");
    s
}

#[test]
fn guid_options_bit_3_makes_guided_read_the_attitude_targets_thrust_as_thrust() {
    // MOT_THST_HOVER is the vehicle's own hover throttle, as ArduCopter learns it.
    let s = ardupilot_stack_hovering_in_guided(8.0);
    assert_eq!(s.v.hover_throttle().map(|h| h as f32), Some(0.4));
    assert_eq!(s.ap.param_by_name("MOT_THST_HOVER").map(|(_, v)| v), Some(ParamValue::Real32(0.4)));
    // Thrust 0.4 with bit 3: thrust, the hover throttle: it hovers.
    let target = AttitudeTarget::level(0.4);
    let mut s = ardupilot_stack_hovering_in_guided(8.0);
    let z0 = s.z();
    stream_target(&mut s, &target, 3.0, |_| {});
    assert!(s.v.state.velocity_mps.z.abs() < 0.05 && (s.z() - z0).abs() < 0.15, "hovers: {:?}", s.v.state);
    // Without it (ArduCopter's default): a climb rate, 0.4 being 0.3 m/s down (WPNAV_SPEED_DN).
    let mut s = ardupilot_stack_hovering_in_guided(0.0);
    let z0 = s.z();
    stream_target(&mut s, &target, 3.0, |_| {});
    let vz = s.v.state.velocity_mps.z;
    assert!((vz - 0.3).abs() < 0.05, "descends at 0.3 m/s: {vz}");
    assert!(s.z() - z0 > 0.6, "descended: {} m", s.z() - z0);
    // A PARAM_SET in flight takes effect at once: 0.45 is now thrust above the weight, and it
    // climbs (as a climb rate it would be 0.15 m/s down).
    assert!(s.ap.param_set("GUID_OPTIONS", 8.0).is_ok());
    stream_target(&mut s, &AttitudeTarget::level(0.45), 2.0, |_| {});
    assert!(s.v.state.velocity_mps.z < -1.0, "thrust: climbs {:?}", s.v.state.velocity_mps);
}

#[test]
fn ardupilot_param_sets_of_the_attitude_controller_reach_the_loop() {
    let mut s = ardupilot_stack_hovering_in_guided(8.0);
    for (name, v) in
        [("ATC_ANG_RLL_P", 9.0), ("ATC_INPUT_TC", 0.3), ("INS_GYRO_FILTER", 40.0), ("SCHED_LOOP_RATE", 200.0)]
    {
        assert!(s.ap.param_set(name, v).is_ok(), "{name}");
    }
    assert!(s.ap.param_set("ATC_RAT_RLL_FLTT", f32::NAN).is_err(), "NaN never reaches the loop");
    s.step();
    let g = ardupilot_loop(&s.v).gains;
    assert_eq!((g.atc_ang_p.x, g.atc_input_tc_s, g.ins_gyro_filter_hz), (9.0, f64::from(0.3f32), 40.0));
    assert_eq!(g.sched_loop_rate_hz, 400.0, "SCHED_LOOP_RATE takes effect at reboot");
    assert_eq!(s.ap.ardupilot_gains().map(|g| g.sched_loop_rate_hz), Some(200.0), "the table says it");
    s.run(2.0, |_| {});
    assert!(s.v.state.velocity_mps.norm() < 0.1 && s.v.state.position_m.iter().all(|v| v.is_finite()), "still hovers");
}
