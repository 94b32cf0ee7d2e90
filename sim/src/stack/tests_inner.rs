//! Step responses and type_mask handling of the PX4 and ArduPilot inner loops on the paper's
//! airframe with the realistic profile (the figures docs/autopilots.md quotes).

use nalgebra::{UnitQuaternion, Vector3};

use super::*;
use crate::autopilot::offboard::AttitudeTarget;
use crate::vehicle::Vehicle;
use crate::{AttitudeGains, AttitudeSetpoint, RigidBodyState};

fn vehicle(stack: FlightStack) -> Vehicle {
    let a = Airframe::paper();
    let p = Profile::realistic(&a, 2.5);
    Vehicle::new(a, p, AttitudeGains::default(), RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -50.0)), None)
        .with_stack(stack)
}

/// Roll angle samples (rad) every ms for `seconds` after commanding `roll_rad` level-thrust.
/// PX4 is given the tilt-compensated collective; ArduPilot boosts it itself (ATC_ANGLE_BOOST).
fn roll_step(v: &mut Vehicle, roll_rad: f64, seconds: f64) -> Vec<f64> {
    let hover = v.hover_throttle().unwrap_or(0.4);
    let thrust = if v.stack() == FlightStack::ArduPilot { hover } else { hover / roll_rad.cos() };
    let q = UnitQuaternion::from_euler_angles(roll_rad, 0.0, 0.0);
    assert!(v.command_inner(InnerCommand::Attitude {
        attitude: q,
        feedforward: Feedforward::None,
        thrust: Collective::Normalised(thrust),
    }));
    (0..(seconds * 1000.0) as usize)
        .map(|_| {
            v.step(1e-3);
            v.state.attitude.euler_angles().0
        })
        .collect()
}

struct StepFigures {
    t63_s: f64,
    t90_s: f64,
    overshoot: f64,
    settle_2pct_s: f64,
    crossings: usize,
}

fn figures(samples: &[f64], target: f64) -> StepFigures {
    let first =
        |frac: f64| samples.iter().position(|&r| r >= frac * target).map_or(f64::INFINITY, |k| (k + 1) as f64 * 1e-3);
    let peak = samples.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let last_out =
        samples.iter().rposition(|&r| (r - target).abs() > 0.02 * target).map_or(0.0, |k| (k + 2) as f64 * 1e-3);
    let mut crossings = 0;
    for w in samples.windows(2) {
        if (w[0] - target).signum() != (w[1] - target).signum() {
            crossings += 1;
        }
    }
    StepFigures {
        t63_s: first(1.0 - (-1.0f64).exp()),
        t90_s: first(0.9),
        overshoot: (peak - target) / target,
        settle_2pct_s: last_out,
        crossings,
    }
}

fn px4(v: &Vehicle) -> &Px4InnerLoop {
    match &v.inner {
        InnerLoop::Px4(l) => l,
        _ => panic!("not a PX4 vehicle"),
    }
}

#[test]
fn px4_roll_step_settles_in_the_time_its_p_gain_predicts_without_oscillating() {
    let mut v = vehicle(FlightStack::Px4);
    let target = 10f64.to_radians();
    let z0 = v.state.position_m.z;
    let s = roll_step(&mut v, target, 2.0);
    let f = figures(&s, target);
    let tau = Px4Gains::default().attitude_time_constant_s();
    println!(
        "PX4 10° roll step: t63 {:.3} s (1/MC_ROLL_P = {tau:.3} s), t90 {:.3} s, overshoot {:.2} %, 2 % settling {:.3} s, crossings {}",
        f.t63_s,
        f.t90_s,
        100.0 * f.overshoot,
        f.settle_2pct_s,
        f.crossings
    );
    assert!(f.t63_s > 0.9 * tau && f.t63_s < 1.25 * tau, "t63 {} vs τ {tau}", f.t63_s);
    assert!(f.overshoot < 0.03, "overshoot {}", f.overshoot);
    assert!(f.crossings <= 2, "oscillates: {} crossings", f.crossings);
    assert!(f.settle_2pct_s < 2.5 * tau, "settles in {}", f.settle_2pct_s);
    assert!((v.state.position_m.z - z0).abs() < 0.1, "tilt-compensated hover holds height");
}

#[test]
fn px4_rate_step_and_the_rate_loop_figures() {
    let mut v = vehicle(FlightStack::Px4);
    let hover = v.hover_throttle().unwrap_or(0.4);
    assert!(v.command_inner(InnerCommand::BodyRate {
        body_rate_radps: [Some(1.0), Some(0.0), Some(0.0)],
        thrust: Collective::Normalised(hover),
    }));
    let rates: Vec<f64> = (0..2000)
        .map(|_| {
            v.step(1e-3);
            v.state.body_rate_radps.x
        })
        .collect();
    let f = figures(&rates, 1.0);
    println!(
        "PX4 1 rad/s roll-rate step: t63 {:.3} s, t90 {:.3} s, overshoot {:.2} % (the integrator), at 0.4 s {:.4}, at 2 s {:.4} rad/s",
        f.t63_s,
        f.t90_s,
        100.0 * f.overshoot,
        rates[399],
        rates[1999]
    );
    // P·τ_max/J = 0.15·30/0.2 = 22.5 /s nominal, slowed by D (0.003·150 = 45 % more inertia),
    // the filters and the motors.
    assert!(f.t63_s > 0.03 && f.t63_s < 0.09, "{}", f.t63_s);
    assert!(f.overshoot < 0.15, "{}", f.overshoot);
    assert!((rates[399] - 1.0).abs() < 0.1 && (rates[1999] - 1.0).abs() < 0.02);
    assert!((px4(&v).rate_setpoint_radps - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
}

#[test]
fn px4_integrator_is_limited_and_does_not_wind_up_into_saturation() {
    let a = Airframe::paper();
    let p = Profile::realistic(&a, 2.5);
    let still = RigidBodyState::at_rest(Vector3::zeros());
    let cmd = |w: f64| InnerCommand::BodyRate {
        body_rate_radps: [Some(w), Some(0.0), None],
        thrust: Collective::Normalised(0.4),
    };
    // A rate the vehicle never reaches (it is held still): the integrator stops at MC_RR_INT_LIM.
    let mut l = Px4InnerLoop::new(Px4Gains::default(), &a, &p);
    for _ in 0..20_000 {
        l.step(1e-3, &still, false, &cmd(1.0));
    }
    assert!((l.rate_integral.x - 0.3).abs() < 1e-12, "{}", l.rate_integral.x);
    assert!((l.torque_norm.x - (0.15 + 0.3)).abs() < 1e-9, "P·e + I = {}", l.torque_norm.x);
    // The yaw axis has no setpoint (PX4's NaN): no torque, no integral.
    assert_eq!((l.torque_norm.z, l.rate_integral.z), (0.0, 0.0));
    // Saturated output: the integrator does not grow into it (after the first cycle).
    let mut l = Px4InnerLoop::new(Px4Gains::default(), &a, &p);
    l.step(1e-3, &still, false, &cmd(7.0));
    let first = l.rate_integral.x;
    for _ in 0..5_000 {
        l.step(1e-3, &still, false, &cmd(7.0));
    }
    assert_eq!(l.torque_norm.x, 1.0);
    assert_eq!(l.rate_integral.x, first);
    // Landed: frozen; idling on the ground: reset.
    let mut l = Px4InnerLoop::new(Px4Gains::default(), &a, &p);
    for _ in 0..1000 {
        l.step(1e-3, &still, true, &cmd(1.0));
    }
    assert_eq!(l.rate_integral.x, 0.0);
}

#[test]
fn px4_thrust_model_and_hover_throttle() {
    let a = Airframe::paper();
    let p = Profile::realistic(&a, 2.5);
    let l = Px4InnerLoop::new(Px4Gains::default(), &a, &p);
    // THR_MDL_FAC = 0 on linear motors: thrust = u·T_max, hover = W/T_max = 0.4.
    assert!((l.hover_throttle(a.weight_n()) - 0.4).abs() < 1e-12);
    assert!((l.thrust_n(0.7) - 0.7 * p.thrust_max_n).abs() < 1e-9);
    // Motors with curve k and THR_MDL_FAC left at 0: T = T_max((1−k)u + k u²).
    let k = 0.3;
    let l = l.with_motor_curve(k);
    let u: f64 = 0.6;
    assert!((l.thrust_n(u) - p.thrust_max_n * ((1.0 - k) * u + k * u * u)).abs() < 1e-9);
    let hover = l.hover_throttle(a.weight_n());
    assert!((l.thrust_n(hover) - a.weight_n()).abs() < 1e-9 && hover > 0.4, "{hover}");
    // THR_MDL_FAC matched to the motors: linear again.
    let matched = Px4InnerLoop::new(Px4Gains { thr_mdl_fac: k, ..Px4Gains::default() }, &a, &p).with_motor_curve(k);
    assert!((matched.thrust_n(u) - u * p.thrust_max_n).abs() < 1e-9);
    // An unlimited profile: the stack's default thrust-to-weight of 2 (hover 0.5).
    let ideal = Px4InnerLoop::new(Px4Gains::default(), &a, &Profile::ideal());
    assert!((ideal.hover_throttle(a.weight_n()) - 0.5).abs() < 1e-12);
    assert_eq!(ideal.torque_max_nm, Vector3::new(30.0, 30.0, 0.8));
    assert!((Px4Gains::default().attitude_time_constant_s() - 1.0 / 6.5).abs() < 1e-15);
}

#[test]
fn px4_hovers_on_its_hover_throttle_and_on_a_setpoint_in_newtons() {
    let mut v = vehicle(FlightStack::Px4);
    let z0 = v.state.position_m.z;
    assert!(v.hover_throttle().is_some_and(|h| (h - 0.4).abs() < 1e-12));
    assert!(v.command_inner(InnerCommand::level(Collective::Normalised(0.4))));
    for _ in 0..3000 {
        v.step(1e-3);
    }
    assert!((v.state.position_m.z - z0).abs() < 1e-6 && v.state.attitude.angle() < 1e-9);
    // The autopilot's own controllers speak newtons: the stack inverts its thrust model.
    let w = v.airframe.weight_n();
    assert!(v.command(AttitudeSetpoint::level(w)));
    for _ in 0..3000 {
        v.step(1e-3);
    }
    assert!((v.state.position_m.z - z0).abs() < 1e-6);
    // And a commander's setpoint over the wire (thrust through its hover throttle).
    let TargetEffect::Track(c) = v.command_from_target(&target(UnitQuaternion::identity(), [0.0; 3], 0.4, 0), 0.4)
    else {
        panic!("a level target at the hover throttle was not tracked")
    };
    assert!(v.command_inner(c));
    assert_eq!(v.inner_command.thrust(), Collective::Normalised(0.4f32 as f64));
}

fn target(q: UnitQuaternion<f64>, rates: [f32; 3], thrust: f32, mask: u8) -> AttitudeTarget {
    AttitudeTarget {
        q_wxyz: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
        body_rate_radps: rates,
        thrust_norm: thrust,
        type_mask: mask,
    }
}

#[test]
fn px4_applies_type_mask_as_mavlink_receiver_does() {
    let max = Vector3::repeat(10.0);
    let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
    let attitude = |e: TargetEffect| match e {
        TargetEffect::Track(InnerCommand::Attitude { attitude, feedforward, thrust }) => {
            (attitude, feedforward, thrust)
        }
        other => panic!("{other:?}"),
    };
    // Attitude given: q and thrust; roll/pitch rates dropped; yaw rate a world-yaw feed-forward.
    let (a, ff, t) = attitude(px4::command_from_target(&target(q, [1.0, 2.0, 0.5], 0.6, 0), &max));
    assert!(a.angle_to(&q) < 1e-6);
    assert_eq!(ff, Feedforward::WorldYawRate(0.5));
    assert_eq!(t, Collective::Normalised(0.6f32 as f64));
    // Yaw-rate ignore bit: no feed-forward.
    let (_, ff, _) = attitude(px4::command_from_target(&target(q, [1.0, 2.0, 0.5], 0.6, 4), &max));
    assert_eq!(ff, Feedforward::None);
    // Throttle ignored, or thrust_body set (absent extension: zeros): PX4's fresh setpoint has zero thrust.
    for mask in [64, 32] {
        let (_, _, t) = attitude(px4::command_from_target(&target(q, [0.0; 3], 0.6, mask), &max));
        assert_eq!(t, Collective::Normalised(0.0), "mask {mask}");
    }
    // Attitude ignored, roll and pitch rates given: rate mode, yaw optional.
    let rates = |mask: u8| px4::command_from_target(&target(q, [1.0, -2.0, 0.5], 0.6, 128 | mask), &max);
    assert_eq!(
        rates(0),
        TargetEffect::Track(InnerCommand::BodyRate {
            body_rate_radps: [Some(1.0), Some(-2.0), Some(0.5)],
            thrust: Collective::Normalised(0.6f32 as f64)
        })
    );
    assert_eq!(
        rates(4 | 64),
        TargetEffect::Track(InnerCommand::BodyRate {
            body_rate_radps: [Some(1.0), Some(-2.0), None],
            thrust: Collective::Normalised(0.0)
        })
    );
    // Attitude ignored and a roll or pitch rate ignored: PX4 does nothing with it.
    assert_eq!(rates(1), TargetEffect::Ignore);
    assert_eq!(rates(2), TargetEffect::Ignore);
    // Absurd rates are clamped.
    let big = px4::command_from_target(&target(q, [1e9, 0.0, 0.0], 0.5, 128), &max);
    assert!(
        matches!(big, TargetEffect::Track(InnerCommand::BodyRate { body_rate_radps: [Some(r), ..], .. }) if r == 10.0)
    );
}

#[test]
fn ardupilot_applies_guided_rules() {
    let max = Vector3::repeat(10.0);
    let g = ArduPilotGains::default();
    let thrust_mode = ArduPilotGains { guid_options: ardupilot::GUID_OPTIONS_THRUST_AS_THRUST, ..g };
    let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
    let ap = |t: AttitudeTarget, g: &ArduPilotGains| ardupilot::command_from_target(&t, g, &max);
    // Throttle ignored, some but not all rates: GUIDED stops.
    assert_eq!(ap(target(q, [0.0; 3], 0.5, 64), &g), TargetEffect::Stop);
    assert_eq!(ap(target(q, [0.0; 3], 0.5, 1), &g), TargetEffect::Stop);
    assert_eq!(ap(target(q, [0.0; 3], 0.5, 1 | 4), &g), TargetEffect::Stop);
    // Quaternion: |‖q‖² − 1| < 1e-3 (ArduPilot's test is on the square).
    let mut t = target(UnitQuaternion::identity(), [0.0; 3], 0.5, 7);
    t.q_wxyz[0] = 1.0008; // passes the autopilot's 1e-3 on ‖q‖, not ArduPilot's
    assert!(t.validate().is_ok());
    assert_eq!(ap(t, &g), TargetEffect::Stop);
    // All rates: feed-forward; thrust as climb rate by default, as thrust with GUID_OPTIONS bit 3.
    match ap(target(q, [0.1, 0.2, 0.3], 1.0, 0), &g) {
        TargetEffect::Track(InnerCommand::Attitude { feedforward: Feedforward::BodyRates(w), thrust, .. }) => {
            assert!((w - Vector3::new(0.1, 0.2, 0.3)).norm() < 1e-6);
            assert_eq!(thrust, Collective::ClimbRateUp(2.5));
        }
        other => panic!("{other:?}"),
    }
    let climb = |thrust: f32| ap(target(q, [0.0; 3], thrust, 7), &g).thrust_of();
    assert_eq!(climb(0.5), Some(Collective::ClimbRateUp(0.0)));
    assert_eq!(climb(0.0), Some(Collective::ClimbRateUp(-1.5)));
    assert_eq!(ap(target(q, [0.0; 3], 0.3, 7), &thrust_mode).thrust_of(), Some(Collective::Normalised(0.3f32 as f64)));
    // Attitude ignored: body rates.
    assert!(matches!(ap(target(q, [0.1, 0.2, 0.3], 0.5, 128), &g), TargetEffect::Track(InnerCommand::BodyRate { .. })));
}

impl TargetEffect {
    fn thrust_of(&self) -> Option<Collective> {
        match self {
            TargetEffect::Track(c) => Some(c.thrust()),
            _ => None,
        }
    }
}

#[test]
fn ardupilot_tracks_a_roll_step_and_hovers() {
    let mut v = vehicle(FlightStack::ArduPilot);
    let target_rad = 10f64.to_radians();
    let z0 = v.state.position_m.z;
    let s = roll_step(&mut v, target_rad, 2.0);
    let f = figures(&s, target_rad);
    let tc = ArduPilotGains::default().attitude_time_constant_s();
    println!(
        "ArduPilot 10° roll step: t63 {:.3} s (ATC_INPUT_TC {tc:.2} s, 1/ATC_ANG_RLL_P {:.3} s), t90 {:.3} s, overshoot {:.2} %, 2 % settling {:.3} s, crossings {}, Δz {:.3} m",
        f.t63_s,
        1.0 / 4.5,
        f.t90_s,
        100.0 * f.overshoot,
        f.settle_2pct_s,
        f.crossings,
        v.state.position_m.z - z0
    );
    assert!(f.t63_s > tc && f.t63_s < tc + 1.0 / 4.5, "{}", f.t63_s);
    assert!(f.overshoot < 0.05 && f.crossings <= 2);
    assert!(f.settle_2pct_s < 0.6);
    // The angle boost holds the height at the plain hover throttle.
    assert!((v.state.position_m.z - z0).abs() < 0.1, "{}", v.state.position_m.z - z0);
    // Hover level.
    let mut v = vehicle(FlightStack::ArduPilot);
    let hover = v.hover_throttle().unwrap_or(f64::NAN);
    assert!((hover - 0.4).abs() < 1e-12, "linearised thrust: hover = W/T_max, {hover}");
    assert!(v.command_inner(InnerCommand::level(Collective::Normalised(hover))));
    for _ in 0..3000 {
        v.step(1e-3);
    }
    assert!((v.state.position_m.z - z0).abs() < 1e-6 && v.state.attitude.angle() < 1e-9);
}

#[test]
fn ardupilot_climb_rate_mode_climbs_and_holds() {
    let mut v = vehicle(FlightStack::ArduPilot);
    let z0 = v.state.position_m.z;
    assert!(v.command_inner(InnerCommand::level(Collective::ClimbRateUp(0.0))));
    for _ in 0..2000 {
        v.step(1e-3);
    }
    assert!((v.state.position_m.z - z0).abs() < 1e-6);
    assert!(v.command_inner(InnerCommand::level(Collective::ClimbRateUp(2.5))));
    for _ in 0..3000 {
        v.step(1e-3);
    }
    assert!((-v.state.velocity_mps.z - 2.5).abs() < 0.1, "climbs at {}", -v.state.velocity_mps.z);
}

#[test]
fn a_stack_never_sends_nan_to_the_motors_and_refuses_bad_commands() {
    for stack in [FlightStack::Px4, FlightStack::ArduPilot] {
        let mut v = vehicle(stack);
        let held = v.inner_command;
        assert!(!v.command_inner(InnerCommand::level(Collective::Normalised(f64::NAN))));
        assert!(!v.command_inner(InnerCommand::BodyRate {
            body_rate_radps: [Some(f64::INFINITY), None, None],
            thrust: Collective::Normalised(0.5)
        }));
        assert!(!v.command(AttitudeSetpoint::level(-1.0)));
        assert_eq!(v.inner_command, held);
        v.state.body_rate_radps.x = f64::NAN;
        v.step(1e-3);
        assert!(v.wrench.torque_nm.iter().all(|t| t.is_finite()) && v.wrench.thrust_n.is_finite(), "{stack}");
    }
}

#[test]
fn quadform_inner_commands_are_its_setpoints() {
    let mut a = vehicle(FlightStack::Quadform);
    let mut b = a.clone();
    let sp = AttitudeSetpoint {
        attitude: UnitQuaternion::from_euler_angles(0.2, 0.0, 0.1),
        body_rate_radps: Vector3::new(0.0, 0.1, 0.3),
        thrust_n: 6.0,
    };
    assert!(a.command(sp));
    assert!(b.command_inner(InnerCommand::Attitude {
        attitude: sp.attitude,
        feedforward: Feedforward::BodyRates(sp.body_rate_radps),
        thrust: Collective::Newtons(6.0)
    }));
    for _ in 0..500 {
        a.step(1e-3);
        b.step(1e-3);
    }
    assert_eq!(a.state, b.state);
    assert_eq!(a.hover_throttle(), None);
}

#[test]
fn the_autopilot_flies_each_stack_through_takeoff_hold_and_an_offboard_stream() {
    use crate::autopilot::{Autopilot, FlightMode};
    use crate::vehicle::Ground;
    for stack in [FlightStack::Px4, FlightStack::ArduPilot] {
        let a = Airframe::paper();
        let p = Profile::realistic(&a, 2.5);
        let gains = AttitudeGains::default();
        let mut v = Vehicle::new(a, p, gains, RigidBodyState::at_rest(Vector3::zeros()), Some(Ground { z_m: 0.0 }))
            .with_stack(stack);
        let mut ap = Autopilot::new(&a, &p, gains);
        let mut t = 0.0;
        let run = |ap: &mut Autopilot, v: &mut Vehicle, seconds: f64, t: &mut f64, sp: Option<AttitudeTarget>| {
            let end = *t + seconds;
            while *t < end - 1e-9 {
                if let Some(sp) = sp {
                    let _ = ap.offboard_setpoint(*t, &sp);
                }
                ap.update(*t, v);
                v.step(1e-3);
                *t += 1e-3;
            }
        };
        assert_eq!(ap.command_takeoff(t, Some(3.0), &v), crate::autopilot::CommandOutcome::Accepted);
        assert_eq!(ap.command_arm(t, true, false, &v), crate::autopilot::CommandOutcome::Accepted);
        run(&mut ap, &mut v, 8.0, &mut t, None);
        assert_eq!(ap.mode(), FlightMode::Hold, "{stack}");
        assert!((v.state.position_m.z + 3.0).abs() < 0.1, "{stack}: took off to {}", v.state.position_m.z);
        // Offboard: level at the stack's hover throttle (ArduPilot told thrust is thrust).
        let hover = v.hover_throttle().unwrap_or(0.5) as f32;
        let sp = AttitudeTarget::level(hover);
        if let InnerLoop::ArduPilot(l) = &mut v.inner {
            l.gains.guid_options = ardupilot::GUID_OPTIONS_THRUST_AS_THRUST;
        }
        run(&mut ap, &mut v, 1.5, &mut t, Some(sp));
        assert_eq!(ap.command_set_mode(t, 1, 6, 0, &v), crate::autopilot::CommandOutcome::Accepted, "{stack}");
        let z0 = v.state.position_m.z;
        run(&mut ap, &mut v, 3.0, &mut t, Some(sp));
        assert_eq!(ap.mode(), FlightMode::Offboard);
        assert_eq!(v.inner_command.thrust(), Collective::Normalised(f64::from(hover)), "{stack}");
        assert!((v.state.position_m.z - z0).abs() < 0.2, "{stack}: {} → {}", z0, v.state.position_m.z);
    }
}

#[test]
fn large_tilt_steps_do_not_overshoot() {
    // 0 → 55° → −55° → 0 of roll, 1.5 s each: the largest tilt stays within 2° of the command.
    for stack in [FlightStack::Px4, FlightStack::ArduPilot] {
        let mut v = vehicle(stack);
        let hover = v.hover_throttle().unwrap_or(0.4);
        for roll_deg in [55f64, -55.0, 0.0] {
            let attitude = UnitQuaternion::from_euler_angles(roll_deg.to_radians(), 0.0, 0.0);
            let thrust = Collective::Normalised(hover);
            assert!(v.command_inner(InnerCommand::Attitude { attitude, feedforward: Feedforward::None, thrust }));
            let mut beyond: f64 = 0.0;
            for _ in 0..1500 {
                v.step(1e-3);
                let r = v.state.attitude.euler_angles().0.to_degrees();
                beyond = beyond.max(if roll_deg == 0.0 { 0.0 } else { roll_deg.signum() * r - roll_deg.abs() });
            }
            let end = v.state.attitude.euler_angles().0.to_degrees();
            assert!(
                beyond < 2.0 && (end - roll_deg).abs() < 1.0,
                "{stack} to {roll_deg}°: {beyond:.2}° beyond, ends {end:.2}°"
            );
        }
    }
}

#[test]
fn commander_helpers() {
    let a = Airframe::paper();
    let p = Profile::realistic(&a, 2.5);
    assert_eq!(hover_throttle(FlightStack::Quadform, &a, &p), None);
    for stack in [FlightStack::Px4, FlightStack::ArduPilot] {
        assert!(hover_throttle(stack, &a, &p).is_some_and(|h| (h - 0.4).abs() < 1e-12), "{stack}");
    }
    let g = AttitudeGains::default();
    assert!((attitude_time_constant_s(FlightStack::Quadform, &g) - 0.02).abs() < 1e-15);
    assert!((attitude_time_constant_s(FlightStack::Px4, &g) - 1.0 / 6.5).abs() < 1e-15);
    assert!((attitude_time_constant_s(FlightStack::ArduPilot, &g) - 0.15).abs() < 1e-15);
}
