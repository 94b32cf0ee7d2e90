//! Scenario tests: the autopilot in lockstep with a real [`Vehicle`] on a ground plane,
//! stepped at 1 kHz exactly as a shell runs it (`update(now, &mut v); v.step(dt)`).

use nalgebra::Vector3;
use proptest::prelude::*;

use super::*;
use crate::frame::tilt_rad;
use crate::state::RigidBodyState;
use crate::vehicle::Ground;

const DT: f64 = 1e-3;

fn realistic() -> Profile {
    Profile::realistic(&Airframe::paper(), 2.5)
}

/// One vehicle and its autopilot, with a little flight recorder.
struct Sim {
    ap: Autopilot,
    v: Vehicle,
    t: f64,
    /// Vertical speed (NED, m/s) just before each touchdown, in order.
    touchdowns: Vec<f64>,
    texts: Vec<(Severity, String)>,
}

impl Sim {
    fn new(profile: Profile, z_m: f64) -> Self {
        let a = Airframe::paper();
        let gains = AttitudeGains::default();
        let v = Vehicle::new(
            a,
            profile,
            gains,
            RigidBodyState::at_rest(Vector3::new(0.0, 0.0, z_m)),
            Some(Ground { z_m: 0.0 }),
        );
        Self { ap: Autopilot::new(&a, &profile, gains), v, t: 0.0, touchdowns: Vec::new(), texts: Vec::new() }
    }

    fn on_ground() -> Self {
        Self::new(realistic(), 0.0)
    }

    fn step(&mut self) {
        self.ap.update(self.t, &mut self.v);
        let was_on_ground = self.v.on_ground;
        let vz = self.v.state.velocity_mps.z;
        self.v.step(DT);
        if !was_on_ground && self.v.on_ground {
            self.touchdowns.push(vz);
        }
        self.t += DT;
        self.drain();
    }

    fn drain(&mut self) {
        for (s, m) in self.ap.take_status_texts() {
            assert!(m.len() <= STATUS_TEXT_MAX_LEN, "too long: {m:?}");
            self.texts.push((s, m));
        }
    }

    /// Step for `seconds`, calling `each` before every step.
    fn run(&mut self, seconds: f64, mut each: impl FnMut(&mut Sim)) {
        let end = self.t + seconds;
        while self.t < end - 1e-9 {
            each(self);
            self.step();
        }
    }

    /// Step until `done` (checked before every step) or `max_s` pass; true if `done`.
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

    /// Is it time for a 50 Hz setpoint?
    fn tick_50hz(&self) -> bool {
        ((self.t / DT).round() as u64).is_multiple_of(20)
    }

    fn setpoint(&mut self, target: AttitudeTarget) -> Result<(), SetpointError> {
        self.ap.offboard_setpoint(self.t, &target)
    }

    fn arm(&mut self) -> CommandOutcome {
        let r = self.ap.command_arm(self.t, true, false, &self.v);
        self.drain();
        r
    }

    fn set_mode(&mut self, main: u8, sub: u8) -> CommandOutcome {
        let r = self.ap.command_set_mode(self.t, modes::mode_flag::CUSTOM_MODE_ENABLED, main, sub, &self.v);
        self.drain();
        r
    }

    fn said(&mut self, text: &str) -> bool {
        self.drain();
        self.texts.iter().any(|(_, m)| m == text)
    }
}

// ----- heartbeat -----

#[test]
fn heartbeat_shows_each_mode_at_once_in_px4_encoding() {
    let mut s = Sim::on_ground();
    let hb = s.ap.heartbeat();
    assert_eq!(s.ap.mode(), FlightMode::Position, "PX4 boots in Position");
    assert_eq!(hb.custom_mode, 0x0003_0000);
    assert_eq!(hb.base_mode & modes::mode_flag::SAFETY_ARMED, 0);
    assert_eq!(hb.base_mode & modes::mode_flag::CUSTOM_MODE_ENABLED, 1);
    assert_eq!(hb.system_status, SystemStatus::Standby);

    assert_eq!(s.set_mode(4, 3), CommandOutcome::Accepted);
    assert_eq!(s.ap.heartbeat().custom_mode, 0x0304_0000, "AUTO.LOITER");
    assert_eq!(s.ap.heartbeat().base_mode, 0x1D);
    assert_eq!(s.set_mode(1, 0), CommandOutcome::Accepted);
    assert_eq!(s.ap.heartbeat().custom_mode, 0x0001_0000, "MANUAL");
    assert_eq!(s.ap.command_land(s.t, &s.v), CommandOutcome::Accepted);
    assert_eq!(s.ap.heartbeat().custom_mode, 0x0604_0000, "AUTO.LAND");
    assert_eq!(s.ap.command_takeoff(s.t, None, &s.v), CommandOutcome::Accepted);
    assert_eq!(s.ap.heartbeat().custom_mode, 0x0204_0000, "AUTO.TAKEOFF");
    assert_eq!(s.set_mode(3, 0), CommandOutcome::Accepted);
    assert_eq!(s.ap.heartbeat().custom_mode, 0x0003_0000, "POSCTL");
    s.setpoint(AttitudeTarget::level(0.0)).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.set_mode(6, 0), CommandOutcome::Accepted);
    let hb = s.ap.heartbeat();
    assert_eq!(hb.custom_mode, 0x0006_0000, "OFFBOARD");
    assert_eq!(hb.base_mode & 0x1C, 0x1C, "old pymavlink needs AUTO|GUIDED|STABILIZE");

    assert_eq!(s.set_mode(4, 3), CommandOutcome::Accepted);
    assert_eq!(s.arm(), CommandOutcome::Accepted);
    let hb = s.ap.heartbeat();
    assert_eq!(hb.base_mode, 0x9D, "armed flag");
    assert_eq!(hb.system_status, SystemStatus::Active);
}

#[test]
fn unsupported_and_refused_modes() {
    let mut s = Sim::on_ground();
    for (main, sub) in [(2, 0), (5, 0), (7, 0), (4, 0), (4, 4), (4, 5), (4, 77), (0, 0), (42, 0)] {
        assert_eq!(s.set_mode(main, sub), CommandOutcome::Unsupported, "{main}/{sub}");
    }
    assert_eq!(s.ap.mode(), FlightMode::Position, "unchanged");
    // Manual cannot be entered armed (no sticks), Offboard not without a stream.
    assert_eq!(s.arm(), CommandOutcome::Accepted);
    assert_eq!(s.set_mode(1, 0), CommandOutcome::TemporarilyRejected);
    assert_eq!(s.set_mode(6, 0), CommandOutcome::TemporarilyRejected);
    assert!(s.said("Switching to Offboard is currently not available"));
    assert_eq!(s.ap.mode(), FlightMode::Position);
}

// ----- arming -----

#[test]
fn arming_is_refused_in_the_air_and_accepted_on_the_ground() {
    let mut s = Sim::new(realistic(), -5.0);
    assert!(!s.v.on_ground);
    assert_eq!(s.arm(), CommandOutcome::TemporarilyRejected);
    assert!(s.said("Arming denied: not landed"));
    assert!(!s.ap.armed());
    // Forced, it arms in the air and holds where it is.
    assert_eq!(s.ap.command_arm(s.t, true, true, &s.v), CommandOutcome::Accepted);
    s.run(3.0, |_| {});
    assert!(s.ap.armed() && (s.v.state.position_m.z + 5.0).abs() < 0.1, "{}", s.v.state.position_m.z);
    // Disarming in the air is refused unless forced.
    assert_eq!(s.ap.command_arm(s.t, false, false, &s.v), CommandOutcome::TemporarilyRejected);
    assert!(s.ap.armed());
    assert_eq!(s.ap.command_arm(s.t, false, true, &s.v), CommandOutcome::Accepted);
    assert!(!s.ap.armed());
    // Motors off: it falls.
    s.run(0.5, |_| {});
    assert!(s.v.state.velocity_mps.z > 3.0, "falling at {}", s.v.state.velocity_mps.z);

    let mut s = Sim::on_ground();
    assert_eq!(s.arm(), CommandOutcome::Accepted);
    assert!(s.ap.armed() && s.said("Armed by external command"));
    assert_eq!(s.arm(), CommandOutcome::Accepted, "arming an armed vehicle is a no-op");
    assert_eq!(s.ap.command_arm(s.t, false, false, &s.v), CommandOutcome::Accepted);
    assert!(!s.ap.armed() && s.ap.heartbeat().system_status == SystemStatus::Standby);
}

#[test]
fn arming_in_offboard_needs_a_live_stream() {
    let mut s = Sim::on_ground();
    s.setpoint(AttitudeTarget::level(0.0)).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.set_mode(6, 0), CommandOutcome::Accepted);
    // The stream stops; disarmed, the vehicle stays in Offboard, but cannot arm.
    s.run(1.1, |_| {});
    assert_eq!(s.ap.mode(), FlightMode::Offboard);
    assert_eq!(s.arm(), CommandOutcome::TemporarilyRejected);
    assert!(s.said("Arming denied: no offboard signal"));
    assert_eq!(s.ap.command_arm(s.t, true, true, &s.v), CommandOutcome::TemporarilyRejected, "force does not help");
    // With the stream back it arms.
    s.setpoint(AttitudeTarget::level(0.0)).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.arm(), CommandOutcome::Accepted);
}

#[test]
fn arming_is_refused_in_manual_and_land() {
    let mut s = Sim::on_ground();
    assert_eq!(s.set_mode(1, 0), CommandOutcome::Accepted);
    assert_eq!(s.arm(), CommandOutcome::TemporarilyRejected);
    assert!(s.said("Arming denied: manual control lost"));
    assert_eq!(s.ap.command_land(s.t, &s.v), CommandOutcome::Accepted);
    assert_eq!(s.arm(), CommandOutcome::TemporarilyRejected);
    assert!(s.said("Arming denied: not possible in Land mode"));
}

#[test]
fn a_failed_preflight_check_refuses_arming_forced_or_not_until_cleared() {
    let mut s = Sim::on_ground();
    s.ap.fail_preflight_check("Accel #0 uncalibrated");
    assert_eq!(s.ap.preflight_failure(), Some("Accel #0 uncalibrated"));
    assert_eq!(s.arm(), CommandOutcome::TemporarilyRejected);
    assert!(s.said("Arming denied: Accel #0 uncalibrated"));
    assert!(s.texts.iter().any(|(sev, m)| *sev == Severity::Critical && m.starts_with("Arming denied")));
    assert_eq!(s.ap.command_arm(s.t, true, true, &s.v), CommandOutcome::TemporarilyRejected, "force does not help");
    assert!(!s.ap.armed());
    assert_eq!(s.ap.heartbeat().system_status, SystemStatus::Standby);
    // Modes can still be selected (OFFBOARD with a stream), but arming in them is refused too.
    s.setpoint(AttitudeTarget::level(0.0)).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.set_mode(6, 0), CommandOutcome::Accepted);
    assert_eq!(s.arm(), CommandOutcome::TemporarilyRejected);
    // A long reason is cut to a STATUSTEXT's 50 bytes.
    s.ap.fail_preflight_check("x".repeat(80));
    assert_eq!(s.arm(), CommandOutcome::TemporarilyRejected);
    assert!(s.texts.iter().all(|(_, m)| m.len() <= STATUS_TEXT_MAX_LEN));
    s.ap.clear_preflight_failure();
    assert_eq!(s.ap.preflight_failure(), None);
    assert_eq!(s.arm(), CommandOutcome::Accepted);
}

#[test]
fn armed_but_never_taking_off_disarms_after_com_disarm_prflt() {
    let mut s = Sim::on_ground();
    assert_eq!(s.set_mode(4, 3), CommandOutcome::Accepted);
    assert_eq!(s.arm(), CommandOutcome::Accepted);
    s.run(9.9, |_| {});
    assert!(s.ap.armed() && s.v.on_ground, "idles on the ground");
    assert_eq!(s.v.setpoint.thrust_n, 0.0);
    s.run(0.2, |_| {});
    assert!(!s.ap.armed());
    assert!(s.said("Disarmed by auto preflight disarming"));
}

// ----- offboard setpoints -----

#[test]
fn offboard_entry_needs_a_stream() {
    let mut s = Sim::on_ground();
    assert_eq!(s.set_mode(6, 0), CommandOutcome::TemporarilyRejected);
    assert_eq!(s.ap.mode(), FlightMode::Position);
    // Invalid setpoints are no proof of life.
    assert!(s.setpoint(AttitudeTarget::level(2.0)).is_err());
    assert_eq!(s.set_mode(6, 0), CommandOutcome::TemporarilyRejected);
    s.setpoint(AttitudeTarget::level(0.3)).unwrap_or_else(|e| panic!("{e}"));
    assert!(s.ap.offboard_signal_alive(s.t));
    assert_eq!(s.set_mode(6, 0), CommandOutcome::Accepted);
    assert_eq!(s.ap.mode(), FlightMode::Offboard);
    // COM_OF_LOSS_T later the signal is gone.
    s.run(0.999, |_| {});
    assert!(s.ap.offboard_signal_alive(s.t));
    s.run(0.002, |_| {});
    assert!(!s.ap.offboard_signal_alive(s.t));
}

#[test]
fn invalid_setpoints_are_rejected_counted_and_never_applied() {
    let mut s = Sim::on_ground();
    let hover = s.ap.hover_throttle() as f32;
    let good = AttitudeTarget::level(hover);
    s.setpoint(good).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.set_mode(6, 0), CommandOutcome::Accepted);
    assert_eq!(s.arm(), CommandOutcome::Accepted);
    s.step();
    let applied = s.v.setpoint;
    assert!((applied.thrust_n - Airframe::paper().weight_n()).abs() < 1e-5, "hover thrust maps to the weight");

    let mut nan = good;
    nan.q_wxyz[1] = f32::NAN;
    let mut inf_rate = good;
    inf_rate.body_rate_radps[2] = f32::INFINITY;
    let mut not_unit = good;
    not_unit.q_wxyz[0] = 1.0 + 2e-3;
    let mut not_unit_small = good;
    not_unit_small.q_wxyz = [0.0, 0.0, 0.0, 1.0 - 2e-3];
    let bad = [
        (nan, SetpointError::NotFinite),
        (inf_rate, SetpointError::NotFinite),
        (not_unit, SetpointError::QuaternionNotUnit),
        (not_unit_small, SetpointError::QuaternionNotUnit),
        (AttitudeTarget::level(1.5), SetpointError::ThrustOutOfRange),
        (AttitudeTarget::level(-0.1), SetpointError::ThrustOutOfRange),
    ];
    for (i, (target, err)) in bad.iter().enumerate() {
        assert_eq!(s.setpoint(*target), Err(*err));
        assert_eq!(s.ap.rejected_setpoints(), i as u64 + 1);
        s.step();
        assert_eq!(s.v.setpoint, applied, "a rejected setpoint was applied");
    }
    // Only invalid setpoints for COM_OF_LOSS_T: the stream is lost.
    s.run(1.1, |s| {
        let _ = s.setpoint(AttitudeTarget::level(7.0));
    });
    assert!(s.ap.failsafe_active() && s.ap.mode() == FlightMode::Hold);
}

#[test]
fn offboard_setpoint_mapping_and_type_mask() {
    let mut s = Sim::on_ground();
    let hover = s.ap.hover_throttle();
    let w = Airframe::paper().weight_n();
    let q = nalgebra::UnitQuaternion::from_euler_angles(0.1, -0.05, 0.3);
    let target = AttitudeTarget {
        q_wxyz: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
        body_rate_radps: [0.1, 0.2, 0.3],
        thrust_norm: (0.5 * hover) as f32,
        type_mask: offboard::type_mask::BODY_ROLL_RATE_IGNORE | offboard::type_mask::BODY_YAW_RATE_IGNORE,
    };
    s.setpoint(target).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.set_mode(6, 0), CommandOutcome::Accepted);
    assert_eq!(s.arm(), CommandOutcome::Accepted);
    s.step();
    let sp = s.v.setpoint;
    assert!((sp.thrust_n - 0.5 * w).abs() < 1e-5, "linear through MPC_THR_HOVER");
    assert!(sp.attitude.angle_to(&q) < 1e-6);
    assert!((sp.body_rate_radps - Vector3::new(0.0, 0.2, 0.0)).norm() < 1e-6, "ignored rates are zero");
    // Full thrust is clamped to the profile's limit.
    s.setpoint(AttitudeTarget::level(1.0)).unwrap_or_else(|e| panic!("{e}"));
    s.step();
    assert!((s.v.setpoint.thrust_n - realistic().thrust_max_n).abs() < 1e-9);
    // Attitude ignored: the previous attitude is kept (turned at the given rates).
    let keep = AttitudeTarget { q_wxyz: [0.0; 4], body_rate_radps: [0.0; 3], thrust_norm: 0.0, type_mask: 128 };
    s.setpoint(keep).unwrap_or_else(|e| panic!("{e}"));
    s.step();
    assert!(s.v.setpoint.attitude.angle() < 1e-6, "kept the level attitude");
    let spin = AttitudeTarget { body_rate_radps: [0.0, 0.0, 1.0], ..keep };
    s.setpoint(spin).unwrap_or_else(|e| panic!("{e}"));
    s.run(1.0, |s| {
        if s.tick_50hz() {
            s.setpoint(spin).unwrap_or_else(|e| panic!("{e}"));
        }
    });
    let (_, _, yaw) = s.v.setpoint.attitude.euler_angles();
    assert!((yaw - 1.0).abs() < 2e-3, "the held attitude turns at the body rate: yaw {yaw}");
    // Thrust ignored: the previous thrust is kept.
    s.setpoint(AttitudeTarget { thrust_norm: 5.0, type_mask: 64, ..AttitudeTarget::level(0.0) })
        .unwrap_or_else(|e| panic!("{e}"));
    s.step();
    assert_eq!(s.v.setpoint.thrust_n, 0.0);
}

// ----- the full scripted offboard flight -----

fn scripted_offboard_flight(profile: Profile) {
    let mut s = Sim::new(profile, 0.0);
    let loss_t = s.ap.params().offboard_loss_timeout_s;
    let hold_t = s.ap.params().failsafe_hold_s;
    let climb = AttitudeTarget::level((1.2 * s.ap.hover_throttle()) as f32);
    // Stream first, then Offboard, then arm (as MAVSDK and the commander do).
    s.run(1.0, |s| {
        if s.tick_50hz() {
            s.setpoint(climb).unwrap_or_else(|e| panic!("{e}"));
        }
    });
    assert!(s.v.on_ground && !s.ap.armed());
    assert_eq!(s.set_mode(6, 0), CommandOutcome::Accepted);
    assert_eq!(s.ap.heartbeat().custom_mode, 0x0006_0000);
    assert_eq!(s.arm(), CommandOutcome::Accepted);
    assert_eq!(s.ap.landed_state(&s.v), LandedState::OnGround);

    // Climb for 2 s, level.
    let mut last_sent = s.t;
    let z0 = s.v.state.position_m.z;
    let mut max_tilt: f64 = 0.0;
    s.run(2.0, |s| {
        if s.tick_50hz() {
            s.setpoint(climb).unwrap_or_else(|e| panic!("{e}"));
            last_sent = s.t;
        }
        max_tilt = max_tilt.max(tilt_rad(&s.v.state.attitude));
    });
    assert!(s.v.state.position_m.z < z0 - 1.0, "climbed: z = {}", s.v.state.position_m.z);
    assert!(s.v.state.velocity_mps.z < 0.0);
    assert!(max_tilt.to_degrees() < 2.0, "tilt {}°", max_tilt.to_degrees());
    assert_eq!(s.ap.landed_state(&s.v), LandedState::InAir);
    assert_eq!(s.ap.heartbeat().system_status, SystemStatus::Active);

    // The stream stops: failsafe within COM_OF_LOSS_T + 0.1 s.
    assert!(s.run_until(loss_t + 0.1, |s| s.ap.failsafe_active()), "no failsafe");
    let engaged = s.t;
    assert!(engaged - last_sent >= loss_t - 2.0 * DT && engaged - last_sent <= loss_t + 0.1, "{}", engaged - last_sent);
    assert_eq!(s.ap.mode(), FlightMode::Hold);
    assert_eq!(s.ap.heartbeat().system_status, SystemStatus::Critical);
    assert_eq!(s.ap.heartbeat().custom_mode, 0x0304_0000);
    assert!(s.said("Failsafe: offboard lost, holding"));

    // COM_FAIL_ACT_T later: Land, still Critical.
    assert!(s.run_until(hold_t + 0.1, |s| s.ap.mode() == FlightMode::Land), "no land");
    assert!((s.t - engaged - hold_t).abs() < 0.01, "held {} s", s.t - engaged);
    assert_eq!(s.ap.heartbeat().system_status, SystemStatus::Critical);
    assert_eq!(s.ap.landed_state(&s.v), LandedState::Landing);

    // Gentle touchdown, auto-disarm COM_DISARM_LAND later, Standby.
    assert!(s.run_until(120.0, |s| s.v.on_ground), "never landed: z = {}", s.v.state.position_m.z);
    let touchdown = s.t;
    assert_eq!(s.touchdowns.len(), 1, "bounced: {:?}", s.touchdowns);
    assert!(s.touchdowns[0] < 1.0, "touchdown at {} m/s", s.touchdowns[0]);
    assert!(s.run_until(3.0, |s| !s.ap.armed()), "no auto-disarm");
    assert!((s.t - touchdown - 2.0).abs() < 0.01, "disarmed {} s after touchdown", s.t - touchdown);
    assert!(s.said("Landing detected") && s.said("Disarmed by landing"));
    assert_eq!(s.ap.heartbeat().system_status, SystemStatus::Standby);
    assert_eq!(s.ap.heartbeat().base_mode & modes::mode_flag::SAFETY_ARMED, 0);
    s.run(1.0, |_| {});
    assert!(s.v.on_ground && s.v.setpoint.thrust_n == 0.0);
}

#[test]
fn scripted_offboard_flight_with_loss_failsafe_realistic() {
    scripted_offboard_flight(realistic());
}

#[test]
fn scripted_offboard_flight_with_loss_failsafe_ideal() {
    scripted_offboard_flight(Profile::ideal());
}

#[test]
fn offboard_loss_with_com_obl_act_0_lands_at_once() {
    let mut s = Sim::on_ground();
    assert_eq!(s.ap.param_set("COM_OBL_ACT", 0.0), Ok((2, ParamValue::Int32(0))));
    let climb = AttitudeTarget::level((1.3 * s.ap.hover_throttle()) as f32);
    s.setpoint(climb).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.set_mode(6, 0), CommandOutcome::Accepted);
    assert_eq!(s.arm(), CommandOutcome::Accepted);
    s.run(1.5, |s| {
        if s.tick_50hz() {
            s.setpoint(climb).unwrap_or_else(|e| panic!("{e}"));
        }
    });
    assert!(s.run_until(1.1, |s| s.ap.failsafe_active()));
    assert_eq!(s.ap.mode(), FlightMode::Land);
    assert!(s.said("Failsafe: offboard lost, landing"));
    // A resumed stream does not bring Offboard back (the failsafe latches) ...
    s.run(1.0, |s| {
        if s.tick_50hz() {
            s.setpoint(climb).unwrap_or_else(|e| panic!("{e}"));
        }
    });
    assert_eq!(s.ap.mode(), FlightMode::Land);
    // ... but the commander may ask for it again, which ends the failsafe.
    assert_eq!(s.set_mode(6, 0), CommandOutcome::Accepted);
    assert!(!s.ap.failsafe_active() && s.ap.heartbeat().system_status == SystemStatus::Active);
}

// ----- takeoff and land -----

fn takeoff_hold_land(profile: Profile) {
    let mut s = Sim::new(profile, 0.0);
    let alt = s.ap.params().takeoff_alt_m;
    assert_eq!(alt, 2.5);
    assert_eq!(s.arm(), CommandOutcome::Accepted);
    assert_eq!(s.ap.command_takeoff(s.t, None, &s.v), CommandOutcome::Accepted);
    assert_eq!(s.ap.mode(), FlightMode::Takeoff);
    assert!(s.run_until(10.0, |s| s.ap.mode() == FlightMode::Hold), "takeoff never completed");
    assert!(s.ap.landed_state(&s.v) == LandedState::InAir);
    // Hold within 0.1 m of the takeoff height (and of the start, horizontally).
    let mut worst: f64 = 0.0;
    s.run(10.0, |s| {
        let p = s.v.state.position_m;
        worst = worst.max((p.z + alt).abs()).max(p.xy().norm());
    });
    assert!(worst < 0.1, "hold error {worst} m");
    assert!((s.v.state.position_m.z + alt).abs() < 0.01, "settled at {}", s.v.state.position_m.z);
    assert_eq!(s.ap.heartbeat().custom_mode, 0x0304_0000);

    // Land from Hold.
    assert_eq!(s.ap.command_land(s.t, &s.v), CommandOutcome::Accepted);
    assert!(s.said("Landing at current position"));
    assert!(s.run_until(15.0, |s| s.v.on_ground), "never landed");
    assert!(s.touchdowns.len() == 1 && s.touchdowns[0] < 1.0 && s.touchdowns[0] > 0.3, "{:?}", s.touchdowns);
    assert!(s.v.state.position_m.xy().norm() < 0.05);
    assert!(s.run_until(2.1, |s| !s.ap.armed()), "no auto-disarm");
    assert_eq!(s.ap.heartbeat().system_status, SystemStatus::Standby);
    assert_eq!(s.ap.mode(), FlightMode::Land, "PX4 stays in Land after disarming");
}

#[test]
fn takeoff_hold_and_land_realistic() {
    takeoff_hold_land(realistic());
}

#[test]
fn takeoff_hold_and_land_ideal() {
    takeoff_hold_land(Profile::ideal());
}

#[test]
fn takeoff_commanded_disarmed_waits_for_arming_and_takes_the_height_given() {
    let mut s = Sim::on_ground();
    assert_eq!(s.ap.command_takeoff(s.t, Some(4.0), &s.v), CommandOutcome::Accepted);
    assert_eq!(s.ap.mode(), FlightMode::Takeoff);
    s.run(1.0, |_| {});
    assert!(s.v.on_ground, "disarmed: stays put");
    assert_eq!(s.arm(), CommandOutcome::Accepted);
    assert_eq!(s.ap.landed_state(&s.v), LandedState::OnGround);
    s.run(0.5, |_| {});
    assert_eq!(s.ap.landed_state(&s.v), LandedState::Takeoff);
    assert!(s.run_until(10.0, |s| s.ap.mode() == FlightMode::Hold));
    s.run(5.0, |_| {});
    assert!((s.v.state.position_m.z + 4.0).abs() < 0.02, "{}", s.v.state.position_m.z);
    for bad in [0.0, -1.0, 1e6] {
        assert_eq!(s.ap.command_takeoff(s.t, Some(bad), &s.v), CommandOutcome::Denied);
    }
    assert_eq!(s.ap.mode(), FlightMode::Hold);
    // A NaN height means the default, as in PX4.
    assert_eq!(s.ap.command_takeoff(s.t, Some(f64::NAN), &s.v), CommandOutcome::Accepted);
    assert!(s.run_until(10.0, |s| s.ap.mode() == FlightMode::Hold));
    s.run(5.0, |_| {});
    assert!((s.v.state.position_m.z + 6.5).abs() < 0.02, "2.5 m above where it was: {}", s.v.state.position_m.z);
}

// ----- parameters -----

#[test]
fn params_list_read_set_round_trip() {
    let mut s = Sim::on_ground();
    let n = s.ap.param_count();
    assert_eq!(n, 17);
    for i in 0..n {
        let (name, value) = s.ap.param_by_index(i).unwrap_or_else(|| panic!("no param {i}"));
        assert!(name.len() <= 16);
        assert_eq!(s.ap.param_by_name(name), Some((i, value)));
    }
    assert_eq!(s.ap.param_by_index(n), None);
    assert_eq!(s.ap.param_by_name("NOPE"), None);
    assert_eq!(s.ap.param_by_name("MPC_THR_HOVER"), Some((0, ParamValue::Real32(0.4))));
    assert_eq!(s.ap.param_by_name("COM_DISARM_LAND"), Some((7, ParamValue::Real32(2.0))));
    assert_eq!(s.ap.param_by_name("MIS_TAKEOFF_ALT"), Some((4, ParamValue::Real32(2.5))));

    assert_eq!(s.ap.param_set("MIS_TAKEOFF_ALT", 5.0), Ok((4, ParamValue::Real32(5.0))));
    assert_eq!(s.ap.param_by_name("MIS_TAKEOFF_ALT"), Some((4, ParamValue::Real32(5.0))));
    assert_eq!(s.ap.param_set("MPC_THR_HOVER", 0.5), Ok((0, ParamValue::Real32(0.5))));
    assert_eq!(s.ap.hover_throttle(), 0.5);
    assert_eq!(s.ap.param_set("COM_OF_LOSS_T", 2.0), Ok((1, ParamValue::Real32(2.0))));
    assert_eq!(s.ap.param_by_name("SYS_FAILURE_EN"), Some((16, ParamValue::Int32(0))));
    assert_eq!(s.ap.param_set("SYS_FAILURE_EN", 1.0), Ok((16, ParamValue::Int32(1))));
    assert!(s.ap.params().failure_injection);
    assert!(s.ap.param_set("SYS_FAILURE_EN", 0.5).is_err());

    for ro in ["QF_MASS_KG", "QF_IXX", "QF_IYY", "QF_IZZ", "QF_T2W"] {
        let before = s.ap.param_by_name(ro);
        assert_eq!(s.ap.param_set(ro, 1.0), Err(ParamError::ReadOnly), "{ro}");
        assert_eq!(s.ap.param_by_name(ro), before);
    }
    for (name, v) in [("COM_OF_LOSS_T", 0.05), ("COM_OF_LOSS_T", 61.0), ("QF_ATT_K3", 0.0), ("QF_ATT_K4", -1.0)] {
        assert!(matches!(s.ap.param_set(name, v), Err(ParamError::OutOfRange(_))), "{name} = {v}");
    }
    assert!(matches!(s.ap.param_set("COM_OF_LOSS_T", f32::NAN), Err(ParamError::OutOfRange(_))));
    assert_eq!(s.ap.param_by_name("COM_OF_LOSS_T"), Some((1, ParamValue::Real32(2.0))), "unchanged");
    assert_eq!(s.ap.param_set("NO_SUCH_PARAM", 1.0), Err(ParamError::Unknown));
    assert_eq!(s.ap.param_set("", 1.0), Err(ParamError::Unknown));
}

#[test]
fn setting_the_attitude_gains_retunes_the_vehicle_law() {
    let mut s = Sim::on_ground();
    assert_eq!(s.v.law.gains, AttitudeGains::default());
    assert_eq!(s.ap.param_set("QF_ATT_K3", 80.0), Ok((14, ParamValue::Real32(80.0))));
    assert_eq!(s.ap.param_set("QF_ATT_K4", 25.0), Ok((15, ParamValue::Real32(25.0))));
    assert_eq!(s.ap.attitude_gains(), AttitudeGains { k3: 80.0, k4: 25.0 });
    s.step();
    assert_eq!(s.v.law.gains, AttitudeGains { k3: 80.0, k4: 25.0 });
    // And the vehicle still flies with them.
    assert_eq!(s.arm(), CommandOutcome::Accepted);
    assert_eq!(s.ap.command_takeoff(s.t, None, &s.v), CommandOutcome::Accepted);
    assert!(s.run_until(10.0, |s| s.ap.mode() == FlightMode::Hold));
}

#[test]
fn takeoff_parameters_take_effect() {
    let mut s = Sim::on_ground();
    assert!(s.ap.param_set("MIS_TAKEOFF_ALT", 1.0).is_ok());
    assert!(s.ap.param_set("MPC_TKO_SPEED", 0.5).is_ok());
    assert_eq!(s.arm(), CommandOutcome::Accepted);
    assert_eq!(s.ap.command_takeoff(s.t, None, &s.v), CommandOutcome::Accepted);
    let mut max_climb: f64 = 0.0;
    s.run(6.0, |s| max_climb = max_climb.max(-s.v.state.velocity_mps.z));
    assert!(max_climb < 0.52, "climb {max_climb}");
    assert!((s.v.state.position_m.z + 1.0).abs() < 0.02);
}

// ----- robustness -----

#[test]
fn times_that_go_backwards_or_are_nan_do_not_break_it() {
    let mut s = Sim::on_ground();
    s.setpoint(AttitudeTarget::level(0.2)).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.set_mode(6, 0), CommandOutcome::Accepted);
    assert_eq!(s.ap.command_arm(f64::NAN, true, false, &s.v), CommandOutcome::Accepted);
    s.ap.update(f64::NAN, &mut s.v);
    s.ap.update(-100.0, &mut s.v);
    s.ap.update(f64::INFINITY, &mut s.v);
    assert!(s.ap.offboard_signal_alive(f64::NAN), "time did not move");
    assert!(s.ap.offboard_setpoint(f64::NEG_INFINITY, &AttitudeTarget::level(0.2)).is_ok());
    s.ap.update(5.0, &mut s.v);
    assert!(s.ap.failsafe_active(), "5 s without a setpoint");
    s.ap.update(1.0, &mut s.v); // earlier: the clock stays at 5 s
    assert!(s.ap.failsafe_active());
}

#[test]
fn force_magic() {
    assert!(is_force_arm(21196.0) && is_force_arm(21196.4));
    assert!(!is_force_arm(0.0) && !is_force_arm(f32::NAN) && !is_force_arm(21197.0));
}

#[test]
fn status_text_queue_is_bounded() {
    let mut s = Sim::new(realistic(), -3.0);
    for _ in 0..1000 {
        s.ap.command_arm(s.t, true, false, &s.v);
    }
    let texts = s.ap.take_status_texts();
    assert_eq!(texts.len(), STATUS_TEXT_QUEUE_MAX);
    assert!(s.ap.take_status_texts().is_empty());
}

#[derive(Clone, Debug)]
enum Op {
    Step(u16),
    Arm(bool, bool),
    Mode(u8, u8, u8),
    Takeoff(Option<f64>),
    Land,
    Setpoint([f32; 4], [f32; 3], f32, u8),
    Param(usize, f32),
    CustomMode(u8, u32),
    GcsHeartbeat(u8),
    Return,
}

fn any_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        -2.0f32..2.0,
        Just(f32::NAN),
        Just(f32::INFINITY),
        Just(f32::NEG_INFINITY),
        Just(0.0f32),
        Just(1.0f32),
        proptest::num::f32::ANY,
    ]
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        (1u16..2000).prop_map(Op::Step),
        (any::<bool>(), any::<bool>()).prop_map(|(a, f)| Op::Arm(a, f)),
        (any::<u8>(), 0u8..10, 0u8..10).prop_map(|(b, m, s)| Op::Mode(b, m, s)),
        proptest::option::of(prop_oneof![-10.0f64..100.0, Just(f64::NAN), Just(f64::INFINITY)]).prop_map(Op::Takeoff),
        Just(Op::Land),
        ([any_f32(), any_f32(), any_f32(), any_f32()], [any_f32(), any_f32(), any_f32()], any_f32(), any::<u8>())
            .prop_map(|(q, r, t, m)| Op::Setpoint(q, r, t, m)),
        (0usize..60, any_f32()).prop_map(|(i, v)| Op::Param(i, v)),
        (any::<u8>(), prop_oneof![0u32..30, Just(0x0006_0000), Just(0x0504_0000), any::<u32>()])
            .prop_map(|(b, c)| Op::CustomMode(b, c)),
        prop_oneof![Just(255u8), any::<u8>()].prop_map(Op::GcsHeartbeat),
        Just(Op::Return),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Any sequence of commands, setpoints and parameter sets: no panic, the vehicle's
    /// setpoint stays valid, the state finite, the vehicle above the ground.
    #[test]
    fn no_input_sequence_panics_or_breaks_the_vehicle(
        ops in proptest::collection::vec(op(), 1..40),
        ideal in any::<bool>(),
        stack in 0usize..3,
    ) {
        let profile = if ideal { Profile::ideal() } else { realistic() };
        let mut s = Sim::new(profile, 0.0);
        s.ap = Autopilot::for_stack(FlightStack::ALL[stack], &Airframe::paper(), &profile, AttitudeGains::default());
        for op in ops {
            match op {
                Op::Step(n) => {
                    for _ in 0..n {
                        s.step();
                        prop_assert!(s.v.setpoint.is_valid());
                    }
                }
                Op::Arm(arm, force) => {
                    s.ap.command_arm(s.t, arm, force, &s.v);
                }
                Op::Mode(b, m, sub) => {
                    s.ap.command_set_mode(s.t, b, m, sub, &s.v);
                }
                Op::Takeoff(h) => {
                    s.ap.command_takeoff(s.t, h, &s.v);
                }
                Op::Land => {
                    s.ap.command_land(s.t, &s.v);
                }
                Op::Setpoint(q, r, t, m) => {
                    let _ = s.ap.offboard_setpoint(s.t, &AttitudeTarget { q_wxyz: q, body_rate_radps: r, thrust_norm: t, type_mask: m });
                }
                Op::Param(i, v) => {
                    let name = s.ap.param_by_index(i).map_or("BOGUS", |(n, _)| n).to_string();
                    let _ = s.ap.param_set(&name, v);
                }
                Op::CustomMode(b, c) => {
                    s.ap.command_set_custom_mode(s.t, b, c, &s.v);
                }
                Op::GcsHeartbeat(id) => s.ap.gcs_heartbeat(s.t, id),
                Op::Return => {
                    s.ap.command_return(s.t, &s.v);
                }
            }
            s.drain();
        }
        prop_assert!(s.v.state.is_finite());
        prop_assert!(s.v.state.position_m.z <= 1e-9);
    }
}

// ----- hold from a fast, tilted flight -----

/// What a hold did after it was entered: the figures the hold tests assert on.
#[derive(Debug)]
struct HoldFigures {
    /// Speed when the hold began, horizontal and vertical, m/s.
    entry_speed_mps: (f64, f64),
    /// Horizontal distance to the hold point when the hold began, m.
    braking_distance_m: f64,
    /// How far the vehicle went past the hold point on each axis, in the direction it was
    /// approaching it from, m.
    overshoot_m: Vector3<f64>,
    /// Sign changes of each velocity component (beyond ±0.1 m/s).
    velocity_flips: [u32; 3],
    /// From entry until the speed fell below 0.2 m/s for good, s (`None`: never).
    settle_s: Option<f64>,
    /// Distance from the hold point at the end, m.
    final_error_m: f64,
    /// Largest speed after the first velocity sign change on any axis, m/s.
    swing_speed_mps: f64,
}

/// Fly `seconds` in the mode the autopilot is in now, measuring against its hold point.
fn hold_figures(s: &mut Sim, seconds: f64) -> HoldFigures {
    let hold = s.ap.hold_point_m;
    let p0 = s.v.state.position_m;
    let v0 = s.v.state.velocity_mps;
    let approach = (hold - p0).map(|d| if d.abs() < 1e-3 { 0.0 } else { d.signum() });
    let t0 = s.t;
    let mut f = HoldFigures {
        entry_speed_mps: (v0.xy().norm(), v0.z),
        braking_distance_m: (hold - p0).xy().norm(),
        overshoot_m: Vector3::zeros(),
        velocity_flips: [0; 3],
        settle_s: None,
        final_error_m: 0.0,
        swing_speed_mps: 0.0,
    };
    let mut last_sign = [0.0f64; 3];
    s.run(seconds, |s| {
        let p = s.v.state.position_m;
        let v = s.v.state.velocity_mps;
        for k in 0..3 {
            f.overshoot_m[k] = f.overshoot_m[k].max((p[k] - hold[k]) * approach[k]);
            if v[k].abs() > 0.1 {
                if last_sign[k] != 0.0 && v[k].signum() != last_sign[k] {
                    f.velocity_flips[k] += 1;
                }
                last_sign[k] = v[k].signum();
            }
        }
        if f.velocity_flips.iter().any(|&n| n > 0) {
            f.swing_speed_mps = f.swing_speed_mps.max(v.norm());
        }
        if v.norm() >= 0.2 {
            f.settle_s = None;
        } else if f.settle_s.is_none() {
            f.settle_s = Some(s.t - t0);
        }
    });
    f.final_error_m = (s.v.state.position_m - hold).norm();
    f
}

/// The slowest braking the settling bound below allows for, m/s² (two thirds of
/// `MPC_ACC_HOR`; the hold plans with `MotionLimits::brake_xy_mps2`, 2.5).
const HOLD_BRAKE_MPS2: f64 = 2.0;

/// A hold comes to rest on its hold point: speed under 0.2 m/s within the time braking at
/// [`HOLD_BRAKE_MPS2`] takes plus 3 s (the linear tail from the 2 m/s knee of the cascade,
/// poles at −2/s, takes under 2 s to fall below 0.2 m/s, and the attitude needs ~0.2 s to
/// turn from the entry tilt), less than 0.5 m past the hold point on any axis, each velocity
/// component changing sign at most once, and within 5 cm of the point at the end.
fn assert_hold_settles(what: &str, f: &HoldFigures) {
    eprintln!("{what}: {f:.2?}");
    let bound_s = f.entry_speed_mps.0.max(f.entry_speed_mps.1.abs()) / HOLD_BRAKE_MPS2 + 3.0;
    assert!(f.settle_s.is_some_and(|t| t <= bound_s), "{what}: did not settle within {bound_s:.1} s: {f:.2?}");
    assert!(f.overshoot_m.iter().all(|&o| o < 0.5), "{what}: overshoot {:.2?}", f.overshoot_m);
    assert!(f.velocity_flips.iter().all(|&n| n <= 1), "{what}: velocity oscillates {:?}", f.velocity_flips);
    assert!(f.final_error_m < 0.05, "{what}: {:.3} m off the hold point", f.final_error_m);
    // The point is one the vehicle can reach: past the stop at the acceleration limit.
    let acc_max = position_hold::MotionLimits::default().acc_xy_max_mps2;
    assert!(f.braking_distance_m >= f.entry_speed_mps.0.powi(2) / (2.0 * acc_max), "{what}: hold point too close");
}

/// A vehicle at 40 m, flying at `velocity_mps` with its thrust tilted `tilt_deg` along its
/// horizontal motion (so it is still accelerating when the hold begins), motors at its weight.
fn fast_tilted(profile: Profile, velocity_mps: Vector3<f64>, tilt_deg: f64) -> Sim {
    let mut s = Sim::new(profile, -40.0);
    s.v.state.velocity_mps = velocity_mps;
    let h = velocity_mps.xy().normalize();
    // Thrust is −body z: leaning it along h is a rotation about (−h_y, h_x, 0) by −tilt.
    let axis = nalgebra::Unit::new_normalize(Vector3::new(-h.y, h.x, 0.0));
    let q = nalgebra::UnitQuaternion::from_axis_angle(&axis, -tilt_deg.to_radians());
    s.v.state.attitude = q;
    s.v.setpoint.attitude = q;
    s
}

#[test]
fn hold_entered_at_speed_and_tilt_comes_to_rest_on_its_braking_point() {
    let cases = [
        (Vector3::new(8.0, 0.5, 1.5), 45.0),
        (Vector3::new(-4.0, 5.0, -1.5), 30.0),
        (Vector3::new(5.0, -3.0, 2.0), 40.0),
        (Vector3::new(0.5, -6.0, 1.0), 35.0),
    ];
    for (name, profile) in [("realistic", realistic()), ("ideal", Profile::ideal())] {
        for (v, tilt) in cases {
            let mut s = fast_tilted(profile, v, tilt);
            assert!(tilt_rad(&s.v.state.attitude).to_degrees() > tilt - 0.1);
            assert_eq!(s.set_mode(4, 3), CommandOutcome::Accepted);
            // Forced arming in the air enters Hold, capturing the braking point.
            assert_eq!(s.ap.command_arm(s.t, true, true, &s.v), CommandOutcome::Accepted);
            assert_eq!(s.ap.mode(), FlightMode::Hold);
            let f = hold_figures(&mut s, 20.0);
            assert_hold_settles(&format!("hold {name} v {:?} tilt {tilt}°", v.as_slice()), &f);
        }
    }
}

#[test]
fn offboard_loss_on_a_tilted_setpoint_holds_without_swinging() {
    for (name, profile) in [("realistic", realistic()), ("ideal", Profile::ideal())] {
        // 30° and 40° tilt at hover thrust, the stream lost after 0.3 s: with COM_OF_LOSS_T
        // that is 1.3 s on the tilted attitude, 5–8 m/s across and 1–3 m/s down at the hold.
        for (tilt_deg, heading_deg) in [(30.0f64, 30.0f64), (40.0, -120.0)] {
            let mut s = Sim::new(profile, -40.0);
            assert!(s.ap.param_set("COM_FAIL_ACT_T", 25.0).is_ok());
            let h = heading_deg.to_radians();
            let axis = nalgebra::Unit::new_normalize(Vector3::new(-h.sin(), h.cos(), 0.0));
            let q = nalgebra::UnitQuaternion::from_axis_angle(&axis, -tilt_deg.to_radians());
            let tilted = AttitudeTarget {
                q_wxyz: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
                body_rate_radps: [0.0; 3],
                thrust_norm: s.ap.hover_throttle() as f32,
                type_mask: 0,
            };
            s.setpoint(tilted).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(s.set_mode(6, 0), CommandOutcome::Accepted);
            assert_eq!(s.ap.command_arm(s.t, true, true, &s.v), CommandOutcome::Accepted);
            s.run(0.3, |s| {
                if s.tick_50hz() {
                    s.setpoint(tilted).unwrap_or_else(|e| panic!("{e}"));
                }
            });
            assert!(s.run_until(1.1, |s| s.ap.mode() == FlightMode::Hold), "no failsafe");
            assert!(s.ap.failsafe_active());
            let f = hold_figures(&mut s, 20.0);
            let (across, down) = f.entry_speed_mps;
            assert!((5.0..=8.5).contains(&across) && (1.0..=3.0).contains(&down), "entry {across} {down}");
            assert_hold_settles(&format!("failsafe {name} tilt {tilt_deg}° heading {heading_deg}°"), &f);
            assert_eq!(s.ap.mode(), FlightMode::Hold);
        }
    }
}
