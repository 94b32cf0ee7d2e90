//! PX4's multicopter inner loop, as PX4 runs it: the attitude P controller, the rate PID, the
//! thrust model, and what `SET_ATTITUDE_TARGET` becomes on PX4.
//!
//! Read from PX4's sources (v1.14–1.16; file names below are PX4's):
//! - **Attitude** (`mc_att_control/AttitudeControl/AttitudeControl.cpp`, `update`): the tilt is
//!   corrected first — a *reduced* desired attitude turns the current body z onto the desired
//!   one — and the yaw part of the remaining rotation is scaled by `MC_YAW_WEIGHT` (the yaw P
//!   gain divided by the weight, so that small yaw errors still see `MC_YAW_P`). The rate
//!   setpoint is `2·vec(q⁻¹ q_d)` times `MC_ROLL_P/PITCH_P/YAW_P`, plus the yaw feed-forward
//!   about the *world* z axis, clamped to `MC_ROLLRATE_MAX/PITCHRATE_MAX/YAWRATE_MAX` (and to
//!   the profile's body-rate limit). The newest PX4 main adds a reference model in front of this
//!   controller; it is not in any release and is not modelled.
//! - **Rates** (`lib/rate_control/rate_control.cpp`, `mc_rate_control/MulticopterRateControl`):
//!   `u = P·e + I − D·ω̇ + FF·ω_sp` with P, I, D each multiplied by `MC_*RATE_K`; the D term acts
//!   on the measured angular acceleration (the gyro derivative filtered at `IMU_DGYRO_CUTOFF`),
//!   the P term on the gyro filtered at `IMU_GYRO_CUTOFF` (both second-order Butterworth); the
//!   integrator is frozen while landed, shrinks with large errors (`i_factor`, 400°/s), is
//!   clamped to `MC_*R_INT_LIM`, and does not grow into a saturated output (the allocator's
//!   saturation flags of the last cycle). The yaw torque is low-passed at `MC_YAW_TQ_CUTOFF`.
//! - **Output**: normalised torque in [−1, 1] per axis (saturation is where it is clipped);
//!   ±1 is the profile's torque limit, or on an unlimited profile
//!   [`super::DEFAULT_ROLL_PITCH_ACCEL_RADPS2`]/[`super::DEFAULT_YAW_ACCEL_RADPS2`] × J. PX4's
//!   allocator desaturates roll/pitch before yaw; here each axis is clipped on its own.
//! - **Thrust**: a fraction of the maximum collective. PX4's output driver turns it into a motor
//!   command `c` solving `THR_MDL_FAC·c² + (1 − THR_MDL_FAC)·c = u`; the simulated motors give
//!   `T = T_max·((1 − k)·c + k·c²)` with their own curve `k` ([`Px4InnerLoop::motor_curve_factor`],
//!   0 by default). So with the defaults thrust is linear (hover throttle = W/T_max), a matched
//!   `THR_MDL_FAC = k` is linear too, and `THR_MDL_FAC = 0` on motors with curve `k` gives
//!   `T = T_max·((1 − k)u + k u²)`.
//! - **Rate**: both loops run at `IMU_GYRO_RATEMAX` (400 Hz, PX4's default), on the simulated
//!   time the vehicle is stepped with (a 1 ms physics step runs them every 2 or 3 ms, 400 Hz on
//!   average, with the elapsed time as dt, as PX4 does).
//! - **`SET_ATTITUDE_TARGET`** (`mavlink/mavlink_receiver.cpp`,
//!   `handle_message_set_attitude_target`): see [`command_from_target`].
//!
//! Everything is synchronous and pure apart from the loop's own filter and integrator state;
//! nothing panics and a non-finite number never reaches the motors.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use super::filter::{alpha, LowPass2p};
use super::{Collective, Feedforward, InnerCommand, TargetEffect};
use crate::autopilot::offboard::{type_mask, AttitudeTarget};
use crate::profile::{Airframe, Profile};
use crate::state::RigidBodyState;

/// PX4's inner-loop parameters, named after them (angles and rates in PX4's own units: the
/// rate limits in deg/s as PX4 stores them, gains in PX4's normalised units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Px4Gains {
    /// `MC_ROLL_P`, 1/s: roll rate per rad of roll error.
    pub mc_roll_p: f64,
    /// `MC_PITCH_P`, 1/s.
    pub mc_pitch_p: f64,
    /// `MC_YAW_P`, 1/s.
    pub mc_yaw_p: f64,
    /// `MC_YAW_WEIGHT`, 0…1: how much of the yaw error the attitude loop corrects at once.
    pub mc_yaw_weight: f64,
    /// `MC_ROLLRATE_MAX`, deg/s.
    pub mc_rollrate_max_dps: f64,
    /// `MC_PITCHRATE_MAX`, deg/s.
    pub mc_pitchrate_max_dps: f64,
    /// `MC_YAWRATE_MAX`, deg/s.
    pub mc_yawrate_max_dps: f64,
    /// `MC_ROLLRATE_P`, `MC_PITCHRATE_P`, `MC_YAWRATE_P`: normalised torque per rad/s.
    pub mc_rate_p: Vector3<f64>,
    /// `MC_ROLLRATE_I`, `MC_PITCHRATE_I`, `MC_YAWRATE_I`: per rad.
    pub mc_rate_i: Vector3<f64>,
    /// `MC_ROLLRATE_D`, `MC_PITCHRATE_D`, `MC_YAWRATE_D`: per rad/s².
    pub mc_rate_d: Vector3<f64>,
    /// `MC_ROLLRATE_FF`, `MC_PITCHRATE_FF`, `MC_YAWRATE_FF`: per rad/s of setpoint.
    pub mc_rate_ff: Vector3<f64>,
    /// `MC_ROLLRATE_K`, `MC_PITCHRATE_K`, `MC_YAWRATE_K`: scale P, I and D.
    pub mc_rate_k: Vector3<f64>,
    /// `MC_RR_INT_LIM`, `MC_PR_INT_LIM`, `MC_YR_INT_LIM`: integrator limit, normalised torque.
    pub mc_rate_int_lim: Vector3<f64>,
    /// `MC_YAW_TQ_CUTOFF`, Hz: first-order low-pass on the yaw torque (0: off).
    pub mc_yaw_tq_cutoff_hz: f64,
    /// `IMU_GYRO_CUTOFF`, Hz: gyro low-pass (second-order).
    pub imu_gyro_cutoff_hz: f64,
    /// `IMU_DGYRO_CUTOFF`, Hz: low-pass on the gyro derivative the D term uses (second-order).
    pub imu_dgyro_cutoff_hz: f64,
    /// `IMU_GYRO_RATEMAX`, Hz: the rate both loops run at.
    pub imu_gyro_ratemax_hz: f64,
    /// `THR_MDL_FAC`, 0…1: PX4's model of the motors' thrust curve, inverted on output.
    pub thr_mdl_fac: f64,
}

impl Default for Px4Gains {
    /// PX4's defaults (`mc_att_control_params.c`, `mc_rate_control_params.c`,
    /// `sensors/vehicle_angular_velocity/imu_gyro_parameters.c`, `THR_MDL_FAC`).
    fn default() -> Self {
        Self {
            mc_roll_p: 6.5,
            mc_pitch_p: 6.5,
            mc_yaw_p: 2.8,
            mc_yaw_weight: 0.4,
            mc_rollrate_max_dps: 220.0,
            mc_pitchrate_max_dps: 220.0,
            mc_yawrate_max_dps: 200.0,
            mc_rate_p: Vector3::new(0.15, 0.15, 0.2),
            mc_rate_i: Vector3::new(0.2, 0.2, 0.1),
            mc_rate_d: Vector3::new(0.003, 0.003, 0.0),
            mc_rate_ff: Vector3::zeros(),
            mc_rate_k: Vector3::repeat(1.0),
            mc_rate_int_lim: Vector3::repeat(0.3),
            mc_yaw_tq_cutoff_hz: 2.0,
            imu_gyro_cutoff_hz: 40.0,
            imu_dgyro_cutoff_hz: 30.0,
            imu_gyro_ratemax_hz: 400.0,
            thr_mdl_fac: 0.0,
        }
    }
}

impl Px4Gains {
    /// The roll/pitch attitude loop's time constant, s: `1/MC_ROLL_P` (the rate loop being much
    /// faster, a tilt error decays as `e^(−t·MC_ROLL_P)`). 0.15 s with the defaults.
    pub fn attitude_time_constant_s(&self) -> f64 {
        1.0 / self.mc_roll_p.max(f64::MIN_POSITIVE)
    }

    /// The yaw attitude loop's time constant for a small yaw error, s: `1/MC_YAW_P`.
    pub fn yaw_time_constant_s(&self) -> f64 {
        1.0 / self.mc_yaw_p.max(f64::MIN_POSITIVE)
    }

    /// `MC_*RATE_MAX` in rad/s.
    pub fn rate_max_radps(&self) -> Vector3<f64> {
        Vector3::new(self.mc_rollrate_max_dps, self.mc_pitchrate_max_dps, self.mc_yawrate_max_dps).map(f64::to_radians)
    }

    /// The proportional gains of the attitude loop as PX4 applies them: the yaw gain divided by
    /// the yaw weight (`AttitudeControl::setProportionalGain`).
    pub fn attitude_p(&self) -> Vector3<f64> {
        let w = self.yaw_weight();
        let yaw = if w > 1e-4 { self.mc_yaw_p / w } else { self.mc_yaw_p };
        Vector3::new(self.mc_roll_p, self.mc_pitch_p, yaw)
    }

    fn yaw_weight(&self) -> f64 {
        if self.mc_yaw_weight.is_finite() {
            self.mc_yaw_weight.clamp(0.0, 1.0)
        } else {
            0.0
        }
    }
}

/// PX4's attitude controller (`AttitudeControl::update`): the body-rate setpoint, rad/s, that
/// turns attitude `q` towards `q_sp`, with the optional yaw-rate feed-forward about the world
/// z axis, clamped to `rate_limit_radps`.
pub fn attitude_rate_setpoint(
    gains: &Px4Gains,
    q: &UnitQuaternion<f64>,
    q_sp: &UnitQuaternion<f64>,
    yaw_rate_ff_radps: Option<f64>,
    rate_limit_radps: &Vector3<f64>,
) -> Vector3<f64> {
    let qc = *q.quaternion();
    let qd = *q_sp.quaternion();
    // Reduced desired attitude: the shortest rotation of the current thrust axis onto the
    // desired one, applied to the current attitude.
    let e_z = q * Vector3::z();
    let e_z_d = q_sp * Vector3::z();
    let mut qd_red = shortest_arc(&e_z, &e_z_d);
    if qd_red.i.abs() > 1.0 - 1e-5 || qd_red.j.abs() > 1.0 - 1e-5 {
        // Thrust axes (almost) opposite: full attitude control.
        qd_red = qd;
    } else {
        qd_red *= qc;
    }
    // Mix full and reduced attitude: keep a fraction MC_YAW_WEIGHT of the yaw rotation.
    let mut q_mix = qd_red.conjugate() * qd;
    if q_mix.w < 0.0 {
        q_mix = -q_mix;
    }
    let w = q_mix.w.clamp(-1.0, 1.0);
    let z = q_mix.k.clamp(-1.0, 1.0);
    let yw = gains.yaw_weight();
    let qd = qd_red * Quaternion::new((yw * w.acos()).cos(), 0.0, 0.0, (yw * z.asin()).sin());
    // The error rotation from q to the mixed q_d, as 2·sin(α/2)·axis, shortest way.
    let mut qe = qc.conjugate() * qd;
    if qe.w < 0.0 {
        qe = -qe;
    }
    let eq = 2.0 * qe.imag();
    let mut rate = eq.component_mul(&gains.attitude_p());
    if let Some(r) = yaw_rate_ff_radps.filter(|r| r.is_finite()) {
        // World z expressed in the body frame, times the world yaw rate.
        rate += q.inverse() * Vector3::z() * r;
    }
    for i in 0..3 {
        let lim = rate_limit_radps[i];
        rate[i] = if rate[i].is_finite() { rate[i].max(-lim).min(lim) } else { 0.0 };
    }
    rate
}

/// The quaternion rotating `src` onto `dst` the shortest way (PX4's `Quaternion(src, dst)`).
fn shortest_arc(src: &Vector3<f64>, dst: &Vector3<f64>) -> Quaternion<f64> {
    let mut cr = src.cross(dst);
    let dt = src.dot(dst);
    let w;
    if cr.norm() < 1e-5 && dt < 0.0 {
        let a = src.abs();
        let axis = if a.x < a.y {
            if a.x < a.z {
                Vector3::x()
            } else {
                Vector3::z()
            }
        } else if a.y < a.z {
            Vector3::y()
        } else {
            Vector3::z()
        };
        w = 0.0;
        cr = src.cross(&axis);
    } else {
        w = dt + (src.norm_squared() * dst.norm_squared()).sqrt();
    }
    let q = Quaternion::new(w, cr.x, cr.y, cr.z);
    let n = q.norm();
    if n > 0.0 && n.is_finite() {
        q / n
    } else {
        Quaternion::identity()
    }
}

/// What PX4 does with a valid `SET_ATTITUDE_TARGET` (`handle_message_set_attitude_target`):
/// - attitude given (bit 128 clear): the quaternion (normalised) and the thrust are used; the
///   roll and pitch rates are dropped; `body_yaw_rate` becomes the world yaw-rate feed-forward
///   unless bit 4 is set. The thrust is the message's unless bit 64 (throttle ignore) or bit 32
///   (`thrust_body` set) is set: PX4 fills a fresh, zeroed setpoint, so "ignored" means **zero
///   thrust**, and `thrust_body` (a MAVLink 2 extension this vehicle does not receive, i.e. zeros)
///   gives zero too;
/// - attitude ignored, roll and pitch rates both given (bits 1 and 2 clear): a rate setpoint
///   of the three rates (the yaw axis without a setpoint if bit 4 is set) and the thrust
///   (zero if bit 64);
/// - attitude ignored and the roll or pitch rate ignored: PX4 does nothing with the message.
///
/// Body rates are clamped to `body_rate_max_radps` (PX4 does not clamp offboard rate setpoints;
/// the simulator does, so that a finite but absurd rate cannot spin the vehicle up to overflow).
pub fn command_from_target(target: &AttitudeTarget, body_rate_max_radps: &Vector3<f64>) -> TargetEffect {
    let tm = target.type_mask;
    let ignores = |bit: u8| tm & bit != 0;
    let thrust = |zero_if: u8| {
        let u = if ignores(zero_if) { 0.0 } else { f64::from(target.thrust_norm) };
        Collective::Normalised(if u.is_finite() { u.clamp(0.0, 1.0) } else { 0.0 })
    };
    let [p, q, r] = target.body_rate_radps.map(f64::from);
    let clamp = |v: f64, i: usize| {
        let m = body_rate_max_radps[i];
        if v.is_finite() {
            v.max(-m).min(m)
        } else {
            0.0
        }
    };
    if let Some(attitude) = target.attitude() {
        let yaw = (!ignores(type_mask::BODY_YAW_RATE_IGNORE)).then(|| clamp(r, 2));
        return TargetEffect::Track(InnerCommand::Attitude {
            attitude,
            feedforward: yaw.map_or(Feedforward::None, Feedforward::WorldYawRate),
            thrust: thrust(type_mask::THROTTLE_IGNORE | type_mask::THRUST_BODY_SET),
        });
    }
    if ignores(type_mask::ATTITUDE_IGNORE)
        && !ignores(type_mask::BODY_ROLL_RATE_IGNORE)
        && !ignores(type_mask::BODY_PITCH_RATE_IGNORE)
    {
        let yaw = (!ignores(type_mask::BODY_YAW_RATE_IGNORE)).then(|| clamp(r, 2));
        return TargetEffect::Track(InnerCommand::BodyRate {
            body_rate_radps: [Some(clamp(p, 0)), Some(clamp(q, 1)), yaw],
            thrust: thrust(type_mask::THROTTLE_IGNORE),
        });
    }
    TargetEffect::Ignore
}

/// `(1 − f)·x + f·x²`, the thrust curve PX4's `THR_MDL_FAC` describes.
pub fn thrust_curve(x: f64, f: f64) -> f64 {
    (1.0 - f) * x + f * x * x
}

/// The `x` in [0, 1] with `thrust_curve(x, f) = y` (PX4's output driver, `f` clamped to [0, 1]).
pub fn thrust_curve_inverse(y: f64, f: f64) -> f64 {
    let f = if f.is_finite() { f.clamp(0.0, 1.0) } else { 0.0 };
    let y = if y.is_finite() { y.clamp(0.0, 1.0) } else { 0.0 };
    if f < 1e-6 {
        return y;
    }
    let b = 1.0 - f;
    ((-b + (b * b + 4.0 * f * y).sqrt()) / (2.0 * f)).clamp(0.0, 1.0)
}

/// PX4's inner loop bound to one vehicle, with its filter and integrator state.
#[derive(Clone, Debug, PartialEq)]
pub struct Px4InnerLoop {
    /// The parameters.
    pub gains: Px4Gains,
    /// The simulated motors' own thrust curve `k` (0 = thrust linear in command). Not a PX4
    /// parameter: it is the airframe PX4's `THR_MDL_FAC` tries to describe.
    pub motor_curve_factor: f64,
    /// Torque of a normalised ±1, N·m.
    pub torque_max_nm: Vector3<f64>,
    /// How a torque past ±1 is cut (the profile's; `crate::mixer`).
    pub torque_saturation: crate::mixer::TorqueSaturation,
    /// Thrust of a normalised 1, N.
    pub thrust_max_n: f64,
    /// The rate limit of the attitude loop: `MC_*RATE_MAX`, and the profile's limit, rad/s.
    pub rate_limit_radps: Vector3<f64>,
    /// The last rate setpoint, rad/s (NaN-free; 0 on an axis without a setpoint).
    pub rate_setpoint_radps: Vector3<f64>,
    /// The integrator, normalised torque.
    pub rate_integral: Vector3<f64>,
    /// The last normalised torque output, in [−1, 1].
    pub torque_norm: Vector3<f64>,
    /// The last normalised thrust output, in [0, 1].
    pub thrust_norm: f64,
    gyro_lpf: [LowPass2p; 3],
    dgyro_lpf: [LowPass2p; 3],
    gyro_prev_radps: Option<Vector3<f64>>,
    saturated_positive: [bool; 3],
    saturated_negative: [bool; 3],
    yaw_torque_lpf: f64,
    /// The profile's body-rate limit, rad/s (the attitude loop's limit is the lower of it and
    /// `MC_*RATE_MAX`).
    profile_rate_max_radps: Vector3<f64>,
    /// Phase of the loop timer, s (the loop runs when it reaches the period).
    phase_s: f64,
    /// Time since the loop last ran, s.
    since_run_s: f64,
}

impl Px4InnerLoop {
    /// The loop for this airframe and profile.
    pub fn new(gains: Px4Gains, airframe: &Airframe, profile: &Profile) -> Self {
        let rate_hz = Self::rate_hz_of(&gains);
        let gyro = LowPass2p::new(rate_hz, gains.imu_gyro_cutoff_hz);
        let dgyro = LowPass2p::new(rate_hz, gains.imu_dgyro_cutoff_hz);
        let period = 1.0 / rate_hz;
        Self {
            gains,
            motor_curve_factor: 0.0,
            torque_max_nm: super::torque_max_nm(airframe, profile),
            torque_saturation: profile.torque_saturation,
            thrust_max_n: super::thrust_max_n(airframe, profile),
            rate_limit_radps: Self::rate_limit_of(&gains, &profile.body_rate_max_radps),
            profile_rate_max_radps: profile.body_rate_max_radps,
            rate_setpoint_radps: Vector3::zeros(),
            rate_integral: Vector3::zeros(),
            torque_norm: Vector3::zeros(),
            thrust_norm: 0.0,
            gyro_lpf: [gyro; 3],
            dgyro_lpf: [dgyro; 3],
            gyro_prev_radps: None,
            saturated_positive: [false; 3],
            saturated_negative: [false; 3],
            yaw_torque_lpf: 0.0,
            phase_s: period,
            since_run_s: 0.0,
        }
    }

    /// The same loop with motors of thrust curve `k`.
    pub fn with_motor_curve(mut self, k: f64) -> Self {
        self.motor_curve_factor = if k.is_finite() { k.clamp(0.0, 1.0) } else { 0.0 };
        self
    }

    /// Fly `gains` from now on, as PX4 does when a parameter changes: the integrators, the
    /// filters' state and the held outputs stay; what depends on the gains is rebuilt (the gyro
    /// and D-term filters' coefficients, retuned from their current level as PX4 resets them,
    /// and the attitude loop's rate limit). The loop rate is `gains.imu_gyro_ratemax_hz` too;
    /// the autopilot keeps the rate the loop booted with (`IMU_GYRO_RATEMAX` needs a reboot).
    pub fn set_gains(&mut self, gains: Px4Gains) {
        if gains == self.gains {
            return;
        }
        self.gains = gains;
        let rate_hz = self.rate_hz();
        let gyro = self.gyro_prev_radps.unwrap_or_else(Vector3::zeros);
        for i in 0..3 {
            self.gyro_lpf[i].retune(rate_hz, gains.imu_gyro_cutoff_hz, gyro[i]);
            self.dgyro_lpf[i].retune(rate_hz, gains.imu_dgyro_cutoff_hz, 0.0);
        }
        self.rate_limit_radps = Self::rate_limit_of(&gains, &self.profile_rate_max_radps);
        for i in 0..3 {
            let lim = gains.mc_rate_int_lim[i];
            if lim.is_finite() && lim >= 0.0 {
                self.rate_integral[i] = self.rate_integral[i].max(-lim).min(lim);
            }
        }
        let period = 1.0 / rate_hz;
        if !(self.phase_s.is_finite() && self.phase_s <= period) {
            self.phase_s = period;
        }
    }

    /// The attitude loop's rate limit: `MC_*RATE_MAX` and the profile's, the lower (a limit that
    /// is not finite and positive is none).
    fn rate_limit_of(gains: &Px4Gains, profile_max: &Vector3<f64>) -> Vector3<f64> {
        gains.rate_max_radps().zip_map(profile_max, |a, b| {
            let b = if b.is_finite() && b > 0.0 { b } else { f64::INFINITY };
            if a.is_finite() && a > 0.0 {
                a.min(b)
            } else {
                b
            }
        })
    }

    fn rate_hz_of(gains: &Px4Gains) -> f64 {
        let r = gains.imu_gyro_ratemax_hz;
        if r.is_finite() && r >= 1.0 {
            r
        } else {
            400.0
        }
    }

    /// The rate both loops run at, Hz.
    pub fn rate_hz(&self) -> f64 {
        Self::rate_hz_of(&self.gains)
    }

    /// Thrust for a normalised collective `u`, N: PX4's output through `THR_MDL_FAC`, then the
    /// motors' curve.
    pub fn thrust_n(&self, u: f64) -> f64 {
        let c = thrust_curve_inverse(u, self.gains.thr_mdl_fac);
        self.thrust_max_n * thrust_curve(c, self.motor_curve_factor)
    }

    /// The normalised collective that gives `thrust_n` (the inverse of [`Self::thrust_n`]),
    /// in [0, 1].
    pub fn thrust_norm_for(&self, thrust_n: f64) -> f64 {
        let y = if self.thrust_max_n > 0.0 { thrust_n / self.thrust_max_n } else { 0.0 };
        let c = thrust_curve_inverse(y, self.motor_curve_factor);
        thrust_curve(c, self.gains.thr_mdl_fac.clamp(0.0, 1.0)).clamp(0.0, 1.0)
    }

    /// The normalised collective that holds `weight_n` level: what `MPC_THR_HOVER` should be.
    /// With the defaults, `weight / T_max` (0.4 for thrust-to-weight 2.5).
    pub fn hover_throttle(&self, weight_n: f64) -> f64 {
        self.thrust_norm_for(weight_n)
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
                self.phase_s = 0.0; // a physics step longer than the period: run every step
            }
        }
        (self.torque_norm.component_mul(&self.torque_max_nm), self.thrust_n(self.thrust_norm))
    }

    /// One cycle of the attitude and rate controllers over `dt_s`.
    fn run(&mut self, dt_s: f64, state: &RigidBodyState, landed: bool, command: &InnerCommand) {
        let raw =
            if state.body_rate_radps.iter().all(|v| v.is_finite()) { state.body_rate_radps } else { Vector3::zeros() };
        let mut gyro = Vector3::zeros();
        let mut accel = Vector3::zeros();
        for i in 0..3 {
            gyro[i] = self.gyro_lpf[i].apply(raw[i]);
            let d = self.gyro_prev_radps.map_or(0.0, |p| (raw[i] - p[i]) / dt_s);
            accel[i] = self.dgyro_lpf[i].apply(d);
        }
        self.gyro_prev_radps = Some(raw);

        let attitude_ok = state.attitude.coords.iter().all(|v| v.is_finite());
        let (setpoint, thrust): ([Option<f64>; 3], Collective) = match *command {
            InnerCommand::Attitude { attitude, feedforward, thrust } => {
                let yaw_ff = match feedforward {
                    Feedforward::None => None,
                    Feedforward::WorldYawRate(r) => Some(r),
                    // A body-rate feed-forward (quadform's ω_d) as PX4's position controller
                    // would pass it: the world-z component of the desired angular velocity.
                    Feedforward::BodyRates(w) => Some((attitude * w).z),
                };
                let sp = if attitude_ok {
                    attitude_rate_setpoint(&self.gains, &state.attitude, &attitude, yaw_ff, &self.rate_limit_radps)
                } else {
                    Vector3::zeros()
                };
                ([Some(sp.x), Some(sp.y), Some(sp.z)], thrust)
            }
            InnerCommand::BodyRate { body_rate_radps, thrust } => (body_rate_radps, thrust),
        };
        self.thrust_norm = match thrust {
            Collective::Normalised(u) => u,
            Collective::Newtons(t) => self.thrust_norm_for(t),
            // Not a PX4 input; hold the weight's share as PX4's hover thrust would.
            Collective::ClimbRateUp(_) => self.thrust_norm,
        };
        self.thrust_norm = if self.thrust_norm.is_finite() { self.thrust_norm.clamp(0.0, 1.0) } else { 0.0 };
        if landed && self.thrust_norm <= 0.0 {
            // Motors idle on the ground (disarmed or landed): PX4 resets the integrator.
            self.rate_integral = Vector3::zeros();
        }

        let g = &self.gains;
        let p = g.mc_rate_k.component_mul(&g.mc_rate_p);
        let i_gain = g.mc_rate_k.component_mul(&g.mc_rate_i);
        let d = g.mc_rate_k.component_mul(&g.mc_rate_d);
        let mut raw_torque = Vector3::zeros();
        for axis in 0..3 {
            let Some(sp) = setpoint[axis].filter(|v| v.is_finite()) else {
                self.rate_setpoint_radps[axis] = 0.0;
                raw_torque[axis] = f64::NAN;
                continue;
            };
            self.rate_setpoint_radps[axis] = sp;
            let mut err = sp - gyro[axis];
            raw_torque[axis] =
                p[axis] * err + self.rate_integral[axis] - d[axis] * accel[axis] + g.mc_rate_ff[axis] * sp;
            if !landed {
                // RateControl::updateIntegral
                if self.saturated_positive[axis] {
                    err = err.min(0.0);
                }
                if self.saturated_negative[axis] {
                    err = err.max(0.0);
                }
                let f = err / 400f64.to_radians();
                let i_factor = (1.0 - f * f).max(0.0);
                let next = self.rate_integral[axis] + i_factor * i_gain[axis] * err * dt_s;
                if next.is_finite() {
                    let lim = g.mc_rate_int_lim[axis];
                    self.rate_integral[axis] = next.max(-lim).min(lim);
                }
            }
        }
        // Yaw torque low-pass (MC_YAW_TQ_CUTOFF); an axis without a setpoint outputs nothing.
        if raw_torque.z.is_finite() {
            let a = alpha(dt_s, g.mc_yaw_tq_cutoff_hz);
            self.yaw_torque_lpf += a * (raw_torque.z - self.yaw_torque_lpf);
            raw_torque.z = self.yaw_torque_lpf;
        }
        for axis in 0..3 {
            let u = raw_torque[axis];
            let u = if u.is_finite() { u } else { 0.0 };
            self.saturated_positive[axis] = u > 1.0;
            self.saturated_negative[axis] = u < -1.0;
            self.torque_norm[axis] = u;
        }
        // Per axis, or as the allocator desaturates roll and pitch together (crate::mixer).
        self.torque_norm = crate::mixer::saturate(&self.torque_norm, &Vector3::repeat(1.0), self.torque_saturation);
    }
}
