//! ArduCopter's inner loop, as ArduPilot runs it: the attitude controller with input shaping
//! and the square-root controller, the rate PIDs, the angle boost, the thrust linearisation,
//! and what GUIDED does with `SET_ATTITUDE_TARGET`.
//!
//! Read from ArduPilot's sources (Copter 4.5; file names below are ArduPilot's):
//! - **Input** (`AC_AttitudeControl.cpp`, `input_quaternion`, `input_rate_bf_roll_pitch_yaw`):
//!   with `ATC_RATE_FF_ENAB` (default on) the *target* attitude is not the commanded one: it is
//!   moved towards it by `input_shaping_angle` — a square-root controller of gain
//!   `1/ATC_INPUT_TC` limited by `ATC_ACCEL_R/P/Y_MAX` — whose angular velocity is then fed
//!   forward. The commanded quaternion itself turns at the commanded body rates between
//!   messages (GUIDED's `attitude_quat` is integrated by `input_quaternion`).
//! - **Attitude** (`attitude_controller_run_quat`, `thrust_heading_rotation_angles`,
//!   `update_ang_vel_target_from_att_error`): the error is split into a thrust-vector
//!   correction (x, y) and a heading correction (z, limited to what the yaw rate loop can
//!   stop); each axis goes through `sqrt_controller` with `ATC_ANG_*_P` and half the
//!   acceleration limit (clamped to 40–720°/s² roll/pitch, 10–120°/s² yaw); the target's rate is
//!   fed forward, faded out on thrust errors between 30° and 60°.
//! - **Rates** (`AC_AttitudeControl_Multi::rate_controller_run`, `AC_PID::update_all`):
//!   per axis a PID on the error (target filtered at `FLTT`, error at `FLTE`, derivative at
//!   `FLTD`, all first-order), `u = P + I + D + FF·target`, the integrator clamped to `IMAX` and
//!   not grown while the motors report that axis limited. Gyro: `INS_GYRO_FILTER`
//!   (second-order, 20 Hz). Both loops run at `SCHED_LOOP_RATE` (400 Hz) on the simulated time.
//! - **Output**: normalised roll/pitch/yaw in [−1, 1] (the axis is "limited" when clipped;
//!   ArduPilot's mixer scales roll and pitch together and yaw first — simplified to a clip per
//!   axis), ±1 being the profile's torque limit or the stack default (`super::torque_max_nm`).
//! - **Thrust** (`AP_MotorsMulticopter`: `thr_lin.thrust_to_actuator`,
//!   `AC_AttitudeControl_Multi::get_throttle_boosted`): the throttle is boosted by `1/cos(tilt)`
//!   (`ATC_ANGLE_BOOST`), linearised through `MOT_THST_EXPO` into an actuator between
//!   `MOT_SPIN_MIN` and `MOT_SPIN_MAX`; the simulated motors give zero thrust at `MOT_SPIN_MIN`
//!   and follow their own curve ([`ArduPilotInnerLoop::motor_thrust_expo`], by default
//!   `MOT_THST_EXPO`, so the linearisation is exact and thrust is linear in throttle).
//! - **Climb rate**: without `GUID_OPTIONS` bit 3, GUIDED reads the thrust as a climb rate and
//!   its altitude controller (AC_PosControl) makes the throttle. Simplified to one P loop,
//!   `a_up = PSC_VELZ_P·(v_target − v_up)`, throttle = hover throttle × (1 + a_up/g), boosted.
//!
//! Nothing here panics, and a non-finite number never reaches the motors.

use std::f64::consts::PI;

use nalgebra::{UnitQuaternion, Vector3};

use super::filter::{alpha, LowPass2p};
use super::px4::{thrust_curve, thrust_curve_inverse};
use super::{Collective, Feedforward, InnerCommand, TargetEffect};
use crate::autopilot::offboard::{type_mask, AttitudeTarget};
use crate::profile::{Airframe, Profile};
use crate::state::RigidBodyState;

/// `AC_ATTITUDE_THRUST_ERROR_ANGLE`: above this thrust error the rate feed-forward fades, rad.
pub const THRUST_ERROR_ANGLE_RAD: f64 = 30.0 * PI / 180.0;

/// `AC_ATTITUDE_YAW_MAX_ERROR_ANGLE`, rad.
pub const YAW_MAX_ERROR_ANGLE_RAD: f64 = 45.0 * PI / 180.0;

/// `GUID_OPTIONS` bit 3: `SET_ATTITUDE_TARGET` thrust is thrust, not a climb rate.
pub const GUID_OPTIONS_THRUST_AS_THRUST: u32 = 1 << 3;

/// ArduCopter's inner-loop parameters, named after them (units in the names where ArduPilot
/// stores them in centidegrees; per-axis triples are roll, pitch, yaw).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArduPilotGains {
    /// `ATC_ANG_RLL_P`, `ATC_ANG_PIT_P`, `ATC_ANG_YAW_P`, 1/s.
    pub atc_ang_p: Vector3<f64>,
    /// `ATC_ACCEL_R_MAX`, `ATC_ACCEL_P_MAX`, `ATC_ACCEL_Y_MAX`, cdeg/s² (0: no limit, no shaping).
    pub atc_accel_max_cdss: Vector3<f64>,
    /// `ATC_RATE_R_MAX`, `ATC_RATE_P_MAX`, `ATC_RATE_Y_MAX`, deg/s (0: no limit).
    pub atc_rate_max_dps: Vector3<f64>,
    /// `ATC_RATE_FF_ENAB`: shape the input and feed the target rate forward.
    pub atc_rate_ff_enab: bool,
    /// `ATC_INPUT_TC`, s: time constant of the input shaping.
    pub atc_input_tc_s: f64,
    /// `ATC_ANGLE_BOOST`: raise the throttle by 1/cos(tilt).
    pub atc_angle_boost: bool,
    /// `ATC_RAT_RLL_P`, `ATC_RAT_PIT_P`, `ATC_RAT_YAW_P`.
    pub atc_rat_p: Vector3<f64>,
    /// `ATC_RAT_*_I`.
    pub atc_rat_i: Vector3<f64>,
    /// `ATC_RAT_*_D`.
    pub atc_rat_d: Vector3<f64>,
    /// `ATC_RAT_*_FF`.
    pub atc_rat_ff: Vector3<f64>,
    /// `ATC_RAT_*_IMAX`.
    pub atc_rat_imax: Vector3<f64>,
    /// `ATC_RAT_*_FLTT`, Hz: target filter.
    pub atc_rat_fltt_hz: Vector3<f64>,
    /// `ATC_RAT_*_FLTE`, Hz: error filter (0: off).
    pub atc_rat_flte_hz: Vector3<f64>,
    /// `ATC_RAT_*_FLTD`, Hz: derivative filter (0: off).
    pub atc_rat_fltd_hz: Vector3<f64>,
    /// `INS_GYRO_FILTER`, Hz.
    pub ins_gyro_filter_hz: f64,
    /// `SCHED_LOOP_RATE`, Hz: the rate the attitude and rate loops run at.
    pub sched_loop_rate_hz: f64,
    /// `MOT_THST_EXPO`: ArduPilot's model of the motors' thrust curve.
    pub mot_thst_expo: f64,
    /// `MOT_SPIN_MIN`: actuator at zero thrust.
    pub mot_spin_min: f64,
    /// `MOT_SPIN_MAX`: actuator at full thrust.
    pub mot_spin_max: f64,
    /// `MOT_THST_HOVER`: the position controller's hover throttle (learned in flight; here
    /// for reference, the climb-rate loop uses the true hover throttle, as a learned one is).
    pub mot_thst_hover: f64,
    /// `GUID_OPTIONS` (bit 3: thrust is thrust).
    pub guid_options: u32,
    /// `WPNAV_SPEED_UP`, m/s (ArduPilot stores cm/s).
    pub wpnav_speed_up_mps: f64,
    /// `WPNAV_SPEED_DN`, m/s.
    pub wpnav_speed_dn_mps: f64,
    /// `PSC_VELZ_P`, 1/s: the climb-rate loop.
    pub psc_velz_p: f64,
}

impl Default for ArduPilotGains {
    /// ArduCopter 4.5's defaults (`AC_AttitudeControl.h`, `AC_AttitudeControl_Multi.h`,
    /// `AP_MotorsMulticopter.cpp`, `mode_guided.cpp`, `AC_WPNav.cpp`, `AC_PosControl.cpp`).
    fn default() -> Self {
        Self {
            atc_ang_p: Vector3::repeat(4.5),
            atc_accel_max_cdss: Vector3::new(110_000.0, 110_000.0, 27_000.0),
            atc_rate_max_dps: Vector3::zeros(),
            atc_rate_ff_enab: true,
            atc_input_tc_s: 0.15,
            atc_angle_boost: true,
            atc_rat_p: Vector3::new(0.135, 0.135, 0.18),
            atc_rat_i: Vector3::new(0.135, 0.135, 0.018),
            atc_rat_d: Vector3::new(0.0036, 0.0036, 0.0),
            atc_rat_ff: Vector3::zeros(),
            atc_rat_imax: Vector3::repeat(0.5),
            atc_rat_fltt_hz: Vector3::repeat(20.0),
            atc_rat_flte_hz: Vector3::new(0.0, 0.0, 2.5),
            atc_rat_fltd_hz: Vector3::new(20.0, 20.0, 0.0),
            ins_gyro_filter_hz: 20.0,
            sched_loop_rate_hz: 400.0,
            mot_thst_expo: 0.65,
            mot_spin_min: 0.15,
            mot_spin_max: 0.95,
            mot_thst_hover: 0.35,
            guid_options: 0,
            wpnav_speed_up_mps: 2.5,
            wpnav_speed_dn_mps: 1.5,
            psc_velz_p: 5.0,
        }
    }
}

impl ArduPilotGains {
    /// `ATC_ACCEL_*_MAX` in rad/s².
    pub fn accel_max_radss(&self) -> Vector3<f64> {
        self.atc_accel_max_cdss.map(|a| if a.is_finite() && a > 0.0 { (a * 0.01).to_radians() } else { 0.0 })
    }

    /// The attitude response's time constant for a small roll or pitch step, s: with input
    /// shaping on, the target follows the command with `ATC_INPUT_TC` and the vehicle the target
    /// with `1/ATC_ANG_RLL_P`; without it only the latter.
    pub fn attitude_time_constant_s(&self) -> f64 {
        let ang = 1.0 / self.atc_ang_p.x.max(f64::MIN_POSITIVE);
        if self.atc_rate_ff_enab {
            self.atc_input_tc_s.max(0.01)
        } else {
            ang
        }
    }

    /// True when `SET_ATTITUDE_TARGET.thrust` is thrust (`GUID_OPTIONS` bit 3).
    pub fn thrust_is_thrust(&self) -> bool {
        self.guid_options & GUID_OPTIONS_THRUST_AS_THRUST != 0
    }
}

/// What ArduCopter's GUIDED does with a valid `SET_ATTITUDE_TARGET`
/// (`GCS_Mavlink.cpp`, `handle_message_set_attitude_target`; `mode_guided.cpp`, `set_angle`):
/// - throttle ignored (bit 64): [`TargetEffect::Stop`] (GUIDED re-initialises);
/// - attitude given but `|‖q‖² − 1| ≥ 1e-3` (`Quaternion::is_unit_length`): Stop;
/// - body rates all three given or all three ignored (zero); any other mix: Stop;
/// - attitude ignored: the rates as a body-rate command; else the attitude with the rates as
///   body-frame feed-forward;
/// - thrust: with `GUID_OPTIONS` bit 3, the normalised thrust (ArduPilot clamps to [−1, 1];
///   motors take [0, 1]); else a climb rate: 0.5 is 0, above it up to `WPNAV_SPEED_UP`, below
///   it down to `WPNAV_SPEED_DN`.
///
/// Rates are clamped to `body_rate_max_radps` (the simulator's guard against absurd rates).
pub fn command_from_target(
    target: &AttitudeTarget,
    gains: &ArduPilotGains,
    body_rate_max_radps: &Vector3<f64>,
) -> TargetEffect {
    let tm = target.type_mask;
    if tm & type_mask::THROTTLE_IGNORE != 0 {
        return TargetEffect::Stop;
    }
    let attitude = if tm & type_mask::ATTITUDE_IGNORE != 0 {
        None
    } else {
        let n2 = target.q_wxyz.iter().map(|&c| f64::from(c) * f64::from(c)).sum::<f64>();
        if (n2 - 1.0).abs().partial_cmp(&1e-3) != Some(std::cmp::Ordering::Less) {
            return TargetEffect::Stop;
        }
        match target.attitude() {
            Some(q) => Some(q),
            None => return TargetEffect::Stop,
        }
    };
    let rate_bits =
        [type_mask::BODY_ROLL_RATE_IGNORE, type_mask::BODY_PITCH_RATE_IGNORE, type_mask::BODY_YAW_RATE_IGNORE];
    let ignored = rate_bits.iter().filter(|&&b| tm & b != 0).count();
    let rates = match ignored {
        0 => Vector3::from(target.body_rate_radps.map(f64::from)).zip_map(body_rate_max_radps, |r, m| {
            if r.is_finite() {
                r.max(-m).min(m)
            } else {
                0.0
            }
        }),
        3 => Vector3::zeros(),
        _ => return TargetEffect::Stop,
    };
    let t = f64::from(target.thrust_norm);
    let t = if t.is_finite() { t } else { 0.0 };
    let thrust = if gains.thrust_is_thrust() {
        Collective::Normalised(t.clamp(-1.0, 1.0).max(0.0))
    } else {
        let t = t.clamp(0.0, 1.0);
        Collective::ClimbRateUp(if (t - 0.5).abs() < f64::from(f32::EPSILON) {
            0.0
        } else if t > 0.5 {
            (t - 0.5) * 2.0 * gains.wpnav_speed_up_mps
        } else {
            (0.5 - t) * 2.0 * -gains.wpnav_speed_dn_mps
        })
    };
    TargetEffect::Track(match attitude {
        Some(attitude) => InnerCommand::Attitude { attitude, feedforward: Feedforward::BodyRates(rates), thrust },
        None => InnerCommand::BodyRate { body_rate_radps: [Some(rates.x), Some(rates.y), Some(rates.z)], thrust },
    })
}

/// ArduPilot's `sqrt_controller`: a P controller of gain `p` that becomes a square root of the
/// error beyond `second_ord_lim/p²`, so that the output can be stopped with deceleration
/// `second_ord_lim`; never more than the error can be corrected in one `dt`.
pub fn sqrt_controller(error: f64, p: f64, second_ord_lim: f64, dt: f64) -> f64 {
    let rate = if second_ord_lim <= 0.0 {
        error * p
    } else if p == 0.0 {
        error.signum() * (2.0 * second_ord_lim * error.abs()).max(0.0).sqrt()
    } else {
        let linear_dist = second_ord_lim / (p * p);
        if error > linear_dist {
            (2.0 * second_ord_lim * (error - linear_dist / 2.0)).max(0.0).sqrt()
        } else if error < -linear_dist {
            -(2.0 * second_ord_lim * (-error - linear_dist / 2.0)).max(0.0).sqrt()
        } else {
            error * p
        }
    };
    if dt > 0.0 {
        let lim = error.abs() / dt;
        rate.max(-lim).min(lim)
    } else {
        rate
    }
}

/// ArduPilot's `inv_sqrt_controller`: the error at which [`sqrt_controller`] outputs `output`.
pub fn inv_sqrt_controller(output: f64, p: f64, d_max: f64) -> f64 {
    if d_max > 0.0 && p == 0.0 {
        return output * output / (2.0 * d_max);
    }
    if d_max <= 0.0 {
        return if p != 0.0 { output / p } else { 0.0 };
    }
    let linear_velocity = d_max / p;
    if output.abs() < linear_velocity {
        return output / p;
    }
    let linear_dist = d_max / (p * p);
    let stopping = linear_dist * 0.5 + output * output / (2.0 * d_max);
    if output > 0.0 {
        stopping
    } else {
        -stopping
    }
}

/// `input_shaping_ang_vel` without a rate time constant: slew `target` towards `desired` at
/// no more than `accel_max` (0: no limit).
fn input_shaping_ang_vel(target: f64, desired: f64, accel_max: f64, dt: f64) -> f64 {
    if accel_max > 0.0 {
        let d = accel_max * dt;
        desired.max(target - d).min(target + d)
    } else {
        desired
    }
}

/// `input_shaping_angle`: the angular velocity that brings an angle error to zero with
/// acceleration `accel_max` and an exponential end of time constant `input_tc`.
fn input_shaping_angle(error: f64, input_tc: f64, accel_max: f64, target: f64, desired: f64, max: f64, dt: f64) -> f64 {
    let mut desired = desired + sqrt_controller(error, 1.0 / input_tc.max(0.01), accel_max, dt);
    if max > 0.0 {
        desired = desired.clamp(-max, max);
    }
    input_shaping_ang_vel(target, desired, accel_max, dt)
}

fn wrap_pi(a: f64) -> f64 {
    if !a.is_finite() {
        return 0.0;
    }
    let mut x = (a + PI).rem_euclid(2.0 * PI) - PI;
    if x <= -PI {
        x += 2.0 * PI;
    }
    x
}

/// `Quaternion::from_axis_angle(v)` for a rotation vector.
fn from_rotation_vector(v: &Vector3<f64>) -> UnitQuaternion<f64> {
    if v.iter().all(|c| c.is_finite()) {
        UnitQuaternion::from_scaled_axis(*v)
    } else {
        UnitQuaternion::identity()
    }
}

/// `ang_vel_limit`: roll and pitch limited together, yaw alone (a 0 limit is no limit).
fn ang_vel_limit(w: &mut Vector3<f64>, max: &Vector3<f64>) {
    if max.x == 0.0 || max.y == 0.0 {
        if max.x != 0.0 {
            w.x = w.x.clamp(-max.x, max.x);
        }
        if max.y != 0.0 {
            w.y = w.y.clamp(-max.y, max.y);
        }
    } else {
        let (x, y) = (w.x / max.x, w.y / max.y);
        let l = (x * x + y * y).sqrt();
        if l > 1.0 {
            w.x = x * max.x / l;
            w.y = y * max.y / l;
        }
    }
    if max.z != 0.0 {
        w.z = w.z.clamp(-max.z, max.z);
    }
}

/// One axis of `AC_PID`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct AcPid {
    target: f64,
    error: f64,
    derivative: f64,
    integrator: f64,
    reset_filter: bool,
}

impl AcPid {
    fn new() -> Self {
        Self { target: 0.0, error: 0.0, derivative: 0.0, integrator: 0.0, reset_filter: true }
    }

    /// `update_all` (P + I + D) and the feed-forward `FF·target`.
    #[allow(clippy::too_many_arguments)]
    fn update_all(
        &mut self,
        g: &ArduPilotGains,
        axis: usize,
        target: f64,
        measurement: f64,
        dt: f64,
        limit: bool,
    ) -> (f64, f64) {
        if !target.is_finite() || !measurement.is_finite() {
            return (0.0, 0.0);
        }
        if self.reset_filter {
            self.reset_filter = false;
            self.target = target;
            self.error = target - measurement;
            self.derivative = 0.0;
        } else {
            let error_last = self.error;
            self.target += alpha(dt, g.atc_rat_fltt_hz[axis]) * (target - self.target);
            self.error += alpha(dt, g.atc_rat_flte_hz[axis]) * ((self.target - measurement) - self.error);
            if dt > 0.0 {
                let d = (self.error - error_last) / dt;
                self.derivative += alpha(dt, g.atc_rat_fltd_hz[axis]) * (d - self.derivative);
            }
        }
        // update_i: the integrator may only shrink while the output is limited.
        let ki = g.atc_rat_i[axis];
        if ki != 0.0 && dt > 0.0 {
            let shrinking = (self.integrator > 0.0 && self.error < 0.0) || (self.integrator < 0.0 && self.error > 0.0);
            if !limit || shrinking {
                let imax = g.atc_rat_imax[axis];
                self.integrator = (self.integrator + self.error * ki * dt).max(-imax).min(imax);
            }
        } else {
            self.integrator = 0.0;
        }
        let out = self.error * g.atc_rat_p[axis] + self.derivative * g.atc_rat_d[axis] + self.integrator;
        (out, self.target * g.atc_rat_ff[axis])
    }
}

/// ArduCopter's inner loop bound to one vehicle, with its targets, filters and integrators.
#[derive(Clone, Debug, PartialEq)]
pub struct ArduPilotInnerLoop {
    /// The parameters.
    pub gains: ArduPilotGains,
    /// The simulated motors' own thrust curve (the `MOT_THST_EXPO` that would describe them
    /// exactly); `gains.mot_thst_expo` by default.
    pub motor_thrust_expo: f64,
    /// Torque of a normalised ±1, N·m.
    pub torque_max_nm: Vector3<f64>,
    /// How a torque past ±1 is cut (the profile's; `crate::mixer`).
    pub torque_saturation: crate::mixer::TorqueSaturation,
    /// Thrust of a normalised 1, N.
    pub thrust_max_n: f64,
    /// Gravity, m/s² (the climb-rate loop).
    pub gravity_mps2: f64,
    /// Hover throttle the climb-rate loop uses (the true one, as a learned `MOT_THST_HOVER`).
    pub hover_throttle: f64,
    /// The target attitude the shaping moves (`_attitude_target`).
    pub attitude_target: UnitQuaternion<f64>,
    /// The target's angular velocity, its body frame (`_ang_vel_target`), rad/s.
    pub ang_vel_target_radps: Vector3<f64>,
    /// The rate loop's setpoint (`_ang_vel_body`), rad/s.
    pub rate_setpoint_radps: Vector3<f64>,
    /// The commanded attitude, turned at the commanded rates (GUIDED's `attitude_quat`).
    pub attitude_desired: UnitQuaternion<f64>,
    /// The last normalised torque output, in [−1, 1].
    pub torque_norm: Vector3<f64>,
    /// The last throttle sent to the motors (after the boost), in [0, 1].
    pub throttle: f64,
    pids: [AcPid; 3],
    limit: [bool; 3],
    gyro_lpf: [LowPass2p; 3],
    /// The weight the hover throttle holds, N.
    weight_n: f64,
    /// The last gyro sample, unfiltered, rad/s (a retuned filter starts from it).
    gyro_raw_radps: Vector3<f64>,
    initialised: bool,
    phase_s: f64,
    since_run_s: f64,
}

impl ArduPilotInnerLoop {
    /// The loop for this airframe and profile.
    pub fn new(gains: ArduPilotGains, airframe: &Airframe, profile: &Profile) -> Self {
        let rate = Self::rate_hz_of(&gains);
        let thrust_max_n = super::thrust_max_n(airframe, profile);
        let mut l = Self {
            gains,
            motor_thrust_expo: gains.mot_thst_expo,
            torque_max_nm: super::torque_max_nm(airframe, profile),
            torque_saturation: profile.torque_saturation,
            thrust_max_n,
            gravity_mps2: airframe.gravity_mps2,
            hover_throttle: 0.0,
            attitude_target: UnitQuaternion::identity(),
            ang_vel_target_radps: Vector3::zeros(),
            rate_setpoint_radps: Vector3::zeros(),
            attitude_desired: UnitQuaternion::identity(),
            torque_norm: Vector3::zeros(),
            throttle: 0.0,
            pids: [AcPid::new(); 3],
            limit: [false; 3],
            gyro_lpf: [LowPass2p::new(rate, gains.ins_gyro_filter_hz); 3],
            weight_n: airframe.weight_n(),
            gyro_raw_radps: Vector3::zeros(),
            initialised: false,
            phase_s: 1.0 / rate,
            since_run_s: 0.0,
        };
        l.hover_throttle = l.throttle_for(airframe.weight_n());
        l
    }

    /// Fly `gains` from now on, as ArduCopter does when a parameter changes: the targets, the
    /// PIDs' integrators and filters and the held outputs stay; what depends on the gains is
    /// rebuilt (the gyro filter's coefficients, retuned from its current level, and the hover
    /// throttle the climb-rate loop uses, through the new `MOT_THST_EXPO`). The PID filters and
    /// the rate and acceleration limits are read from the gains on every run. The loop rate is
    /// `gains.sched_loop_rate_hz` too; the autopilot keeps the rate the loop booted with
    /// (`SCHED_LOOP_RATE` needs a reboot).
    pub fn set_gains(&mut self, gains: ArduPilotGains) {
        if gains == self.gains {
            return;
        }
        self.gains = gains;
        let rate = self.rate_hz();
        for i in 0..3 {
            self.gyro_lpf[i].retune(rate, gains.ins_gyro_filter_hz, self.gyro_raw_radps[i]);
        }
        self.hover_throttle = self.throttle_for(self.weight_n);
        let period = 1.0 / rate;
        if !(self.phase_s.is_finite() && self.phase_s <= period) {
            self.phase_s = period;
        }
    }

    fn rate_hz_of(gains: &ArduPilotGains) -> f64 {
        let r = gains.sched_loop_rate_hz;
        if r.is_finite() && r >= 1.0 {
            r
        } else {
            400.0
        }
    }

    /// The rate the loops run at, Hz.
    pub fn rate_hz(&self) -> f64 {
        Self::rate_hz_of(&self.gains)
    }

    fn expo(e: f64) -> f64 {
        if e.is_finite() {
            e.clamp(-1.0, 1.0).max(0.0)
        } else {
            0.0
        }
    }

    /// Thrust for a motor throttle `u` (after any boost), N: ArduPilot's linearisation through
    /// `MOT_THST_EXPO` into the actuator range, then the motors' curve from `MOT_SPIN_MIN`.
    pub fn thrust_n(&self, u: f64) -> f64 {
        let r = thrust_curve_inverse(u, Self::expo(self.gains.mot_thst_expo));
        // actuator = spin_min + (spin_max − spin_min)·r; the motors see r of their range.
        self.thrust_max_n * thrust_curve(r, Self::expo(self.motor_thrust_expo))
    }

    /// The throttle that gives `thrust_n` level (inverse of [`Self::thrust_n`]), in [0, 1].
    pub fn throttle_for(&self, thrust_n: f64) -> f64 {
        let y = if self.thrust_max_n > 0.0 { thrust_n / self.thrust_max_n } else { 0.0 };
        let r = thrust_curve_inverse(y, Self::expo(self.motor_thrust_expo));
        thrust_curve(r, Self::expo(self.gains.mot_thst_expo)).clamp(0.0, 1.0)
    }

    /// The throttle that holds `weight_n` level: what `MOT_THST_HOVER` learns.
    pub fn hover_throttle(&self, weight_n: f64) -> f64 {
        self.throttle_for(weight_n)
    }

    /// A new command arrived: GUIDED's `attitude_quat` becomes its attitude.
    pub fn set_command(&mut self, command: &InnerCommand) {
        if let InnerCommand::Attitude { attitude, .. } = command {
            self.attitude_desired = *attitude;
        }
    }

    /// `relax_attitude_controllers`: targets to the current attitude and rate, integrators and
    /// filters reset.
    fn relax(&mut self, state: &RigidBodyState, gyro: &Vector3<f64>) {
        if state.attitude.coords.iter().all(|v| v.is_finite()) {
            self.attitude_target = state.attitude;
        }
        self.ang_vel_target_radps = *gyro;
        self.rate_setpoint_radps = *gyro;
        self.pids = [AcPid::new(); 3];
    }

    /// Advance by `dt_s`; runs the loops when their period has come. Returns the torque (N·m)
    /// and thrust (N) asked of the motors.
    pub fn step(
        &mut self,
        dt_s: f64,
        state: &RigidBodyState,
        landed: bool,
        command: &InnerCommand,
    ) -> (Vector3<f64>, f64) {
        let dt = if dt_s.is_finite() && dt_s > 0.0 { dt_s } else { 0.0 };
        let period = 1.0 / self.rate_hz();
        self.phase_s += dt;
        self.since_run_s += dt;
        if self.phase_s >= period - 1e-9 {
            let run_dt = if self.since_run_s > 0.0 { self.since_run_s } else { period };
            self.run(run_dt, state, landed, command);
            self.since_run_s = 0.0;
            self.phase_s -= period;
            if self.phase_s >= period {
                self.phase_s = 0.0;
            }
        }
        (self.torque_norm.component_mul(&self.torque_max_nm), self.thrust_n(self.throttle))
    }

    fn run(&mut self, dt: f64, state: &RigidBodyState, landed: bool, command: &InnerCommand) {
        let raw =
            if state.body_rate_radps.iter().all(|v| v.is_finite()) { state.body_rate_radps } else { Vector3::zeros() };
        self.gyro_raw_radps = raw;
        let gyro =
            Vector3::new(self.gyro_lpf[0].apply(raw.x), self.gyro_lpf[1].apply(raw.y), self.gyro_lpf[2].apply(raw.z));
        let body =
            if state.attitude.coords.iter().all(|v| v.is_finite()) { state.attitude } else { self.attitude_target };
        let idle = landed && matches!(command.thrust(), Collective::Newtons(t) | Collective::Normalised(t) if t <= 0.0);
        if !self.initialised || idle {
            // First run, or motors idling on the ground (`make_safe_ground_handling`).
            self.relax(state, &gyro);
            self.initialised = true;
        }
        let g = self.gains;
        let accel = g.accel_max_radss();
        let rate_max = g.atc_rate_max_dps.map(|r| if r.is_finite() && r > 0.0 { r.to_radians() } else { 0.0 });
        match *command {
            InnerCommand::Attitude { feedforward, .. } => {
                let mut ff = match feedforward {
                    Feedforward::None => Vector3::zeros(),
                    Feedforward::BodyRates(w) => w,
                    Feedforward::WorldYawRate(r) => self.attitude_desired.inverse() * Vector3::z() * r,
                };
                // input_quaternion
                let err = (self.attitude_target.inverse() * self.attitude_desired).scaled_axis();
                ang_vel_limit(&mut ff, &rate_max);
                if g.atc_rate_ff_enab {
                    for i in 0..3 {
                        self.ang_vel_target_radps[i] = input_shaping_angle(
                            wrap_pi(err[i]),
                            g.atc_input_tc_s,
                            accel[i],
                            self.ang_vel_target_radps[i],
                            ff[i],
                            rate_max[i],
                            dt,
                        );
                    }
                } else {
                    self.attitude_target = self.attitude_desired;
                    self.ang_vel_target_radps = ff;
                }
                self.attitude_desired *= from_rotation_vector(&(ff * dt));
            }
            InnerCommand::BodyRate { body_rate_radps, .. } => {
                // input_rate_bf_roll_pitch_yaw
                let w = Vector3::from(body_rate_radps.map(|r| r.filter(|v| v.is_finite()).unwrap_or(0.0)));
                if g.atc_rate_ff_enab {
                    for i in 0..3 {
                        self.ang_vel_target_radps[i] =
                            input_shaping_ang_vel(self.ang_vel_target_radps[i], w[i], accel[i], dt);
                    }
                } else {
                    self.attitude_target *= from_rotation_vector(&(w * dt));
                    self.ang_vel_target_radps = Vector3::zeros();
                }
            }
        }
        let thrust_angle = self.attitude_controller_run_quat(&body, &gyro, dt);

        // rate_controller_run
        for i in 0..3 {
            let (pid, ff) = self.pids[i].update_all(&g, i, self.rate_setpoint_radps[i], gyro[i], dt, self.limit[i]);
            let u = pid + ff;
            let u = if u.is_finite() { u } else { 0.0 };
            self.limit[i] = u.abs() >= 1.0;
            self.torque_norm[i] = u;
        }
        // Per axis, or as AP_MotorsMatrix scales roll and pitch together (crate::mixer).
        self.torque_norm = crate::mixer::saturate(&self.torque_norm, &Vector3::repeat(1.0), self.torque_saturation);

        let throttle = match command.thrust() {
            Collective::Newtons(t) => self.throttle_for(t),
            Collective::Normalised(u) => self.boost(u, thrust_angle, &body),
            Collective::ClimbRateUp(v) => {
                let v = v.max(-g.wpnav_speed_dn_mps).min(g.wpnav_speed_up_mps);
                let v_up = -state.velocity_mps.z;
                let a_up = g.psc_velz_p * (v - if v_up.is_finite() { v_up } else { 0.0 });
                let u = self.hover_throttle * (1.0 + a_up / self.gravity_mps2.max(1e-3));
                self.boost(u, thrust_angle, &body)
            }
        };
        self.throttle = if throttle.is_finite() { throttle.clamp(0.0, 1.0) } else { 0.0 };
    }

    /// `get_throttle_boosted`: the throttle over cos(tilt), faded out beyond ~84° of tilt.
    fn boost(&self, throttle: f64, thrust_angle: f64, body: &UnitQuaternion<f64>) -> f64 {
        if !self.gains.atc_angle_boost {
            return throttle;
        }
        let cos_tilt = (body * Vector3::z()).z;
        let inverted_factor = (10.0 * cos_tilt).clamp(0.0, 1.0);
        let boost_factor = 1.0 / thrust_angle.cos().clamp(0.1, 1.0);
        throttle * inverted_factor * boost_factor
    }

    /// `attitude_controller_run_quat`: the rate setpoint from the target attitude and rate;
    /// returns the current tilt (`_thrust_angle`), rad.
    fn attitude_controller_run_quat(&mut self, body: &UnitQuaternion<f64>, gyro: &Vector3<f64>, dt: f64) -> f64 {
        let g = self.gains;
        let accel = g.accel_max_radss();
        let (mut err, thrust_angle, thrust_error_angle, correction) =
            thrust_vector_rotation_angles(&self.attitude_target, body);
        // thrust_heading_rotation_angles: limit the heading error to what the yaw loop can stop.
        let heading_accel_max = (accel.z / 2.0).clamp(10f64.to_radians(), 120f64.to_radians());
        if g.atc_rat_p.z != 0.0 {
            let max =
                inv_sqrt_controller(1.0 / g.atc_rat_p.z, g.atc_ang_p.z, heading_accel_max).min(YAW_MAX_ERROR_ANGLE_RAD);
            if g.atc_ang_p.z != 0.0 && err.z.abs() > max {
                err.z = wrap_pi(err.z).clamp(-max, max);
                self.attitude_target = body * correction * from_rotation_vector(&Vector3::new(0.0, 0.0, err.z));
            }
        }
        // update_ang_vel_target_from_att_error
        let lims = [
            (accel.x / 2.0).clamp(40f64.to_radians(), 720f64.to_radians()),
            (accel.y / 2.0).clamp(40f64.to_radians(), 720f64.to_radians()),
            heading_accel_max,
        ];
        let mut rate = Vector3::zeros();
        for i in 0..3 {
            rate[i] = if accel[i] != 0.0 {
                sqrt_controller(err[i], g.atc_ang_p[i], lims[i], dt)
            } else {
                g.atc_ang_p[i] * err[i]
            };
        }
        let rate_max = g.atc_rate_max_dps.map(|r| if r.is_finite() && r > 0.0 { r.to_radians() } else { 0.0 });
        ang_vel_limit(&mut rate, &rate_max);
        let ff = (body.inverse() * self.attitude_target) * self.ang_vel_target_radps;
        if thrust_error_angle > THRUST_ERROR_ANGLE_RAD * 2.0 {
            rate.z = gyro.z;
        } else if thrust_error_angle > THRUST_ERROR_ANGLE_RAD {
            let s = 1.0 - (thrust_error_angle - THRUST_ERROR_ANGLE_RAD) / THRUST_ERROR_ANGLE_RAD;
            rate.x += ff.x * s;
            rate.y += ff.y * s;
            rate.z += ff.z;
            rate.z = gyro.z * (1.0 - s) + rate.z * s;
        } else {
            rate += ff;
        }
        if g.atc_rate_ff_enab {
            self.attitude_target *= from_rotation_vector(&(self.ang_vel_target_radps * dt));
        }
        self.attitude_target = UnitQuaternion::new_normalize(self.attitude_target.into_inner());
        if !self.attitude_target.coords.iter().all(|v| v.is_finite()) {
            self.attitude_target = *body;
        }
        self.rate_setpoint_radps = rate.map(|v| if v.is_finite() { v } else { 0.0 });
        thrust_angle
    }
}

/// `thrust_vector_rotation_angles`: the error from `body` to `target` as a thrust-vector
/// correction (x, y) then a heading correction (z); also the current tilt, the angle between
/// the thrust vectors, and the thrust-vector correction itself (body frame).
fn thrust_vector_rotation_angles(
    target: &UnitQuaternion<f64>,
    body: &UnitQuaternion<f64>,
) -> (Vector3<f64>, f64, f64, UnitQuaternion<f64>) {
    let up = Vector3::new(0.0, 0.0, -1.0);
    let target_thrust = target * up;
    let body_thrust = body * up;
    let thrust_angle = up.dot(&body_thrust).clamp(-1.0, 1.0).acos();
    let mut cross = body_thrust.cross(&target_thrust);
    let thrust_error_angle = body_thrust.dot(&target_thrust).clamp(-1.0, 1.0).acos();
    let l = cross.norm();
    if l == 0.0 || thrust_error_angle == 0.0 || !l.is_finite() {
        cross = up;
    } else {
        cross /= l;
    }
    let cross_body = body.inverse() * cross;
    let correction = UnitQuaternion::from_scaled_axis(cross_body * thrust_error_angle);
    let rotation = correction.scaled_axis();
    let heading = correction.inverse() * body.inverse() * target;
    let z = heading.scaled_axis().z;
    (Vector3::new(rotation.x, rotation.y, z), thrust_angle, thrust_error_angle, correction)
}
