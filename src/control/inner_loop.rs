//! What the commander knows of the vehicle's own attitude loop, and the setpoint it sends so
//! that loop flies the attitude the position law wants.
//!
//! The paper's cascade assumes the attitude law is much faster than the position law
//! (quadform's own onboard law: poles near −50 and −150 rad/s against the position loop's −10).
//! A real autopilot is not: PX4's attitude loop is a P controller on the quaternion error
//! (`MC_ROLL_P` = 6.5 /s), ArduCopter's shapes its input with `ATC_INPUT_TC` (0.15 s). Both
//! are first-order lags of 0.15 s at the scale the position loop sees, and PX4 drops the roll
//! and pitch feed-forward rates of an attitude setpoint. With a lag `τ` between the commanded
//! and the achieved acceleration the position error obeys
//! `τ ξ̃⃛ + ξ̃̈ + (k1+k2) ξ̃̇ + (1+k1k2) ξ̃ = 0`, stable only while `k1 + k2 > τ (1 + k1 k2)`:
//! with the paper's k1 = k2 = 10 that is τ < 0.198 s, and PX4's loop with its rate loop, the
//! motors, the 50 Hz hold and the link is beyond it. That is the ~2.5 Hz roll oscillation a
//! PX4 vehicle showed (issue 12).
//!
//! Two remedies, both here and both pure:
//! - **Lead** ([`InnerLoopModel::lead`]): a first-order loop `θ̇ = (θ_sp − θ)/τ` tracks `θ_d`
//!   exactly when `θ_sp = θ_d + τ θ̇_d`. The desired attitude is therefore sent turned ahead
//!   along its own feed-forward rate, `q_sp = q_d ⊗ exp(τ ⊙ ω_d)` per body axis, which puts
//!   back the feed-forward the autopilot drops. Because `ω_d` comes from the derivative of the
//!   whole commanded acceleration (feedback included), this cancels the lag in the feedback
//!   path too, up to what the model leaves out.
//! - **Gains** ([`InnerLoopModel::position_gains`]): what the lead does not cancel (the rate
//!   loop, the motors, the hold and the link, [`InnerLoopModel::residual_lag_s`]) still has to
//!   leave the third-order loop a stability margin ([`STABILITY_MARGIN`]); the mission's gains
//!   are lowered, keeping their ratio, until it does. They are never raised. Over a MAVLink
//!   link the commander adds the link's own lag once it has measured it ([`link_latency_s`]):
//!   a late or lost setpoint is a delay the prediction does not remove, for quadform's own
//!   vehicle too.
//!
//! The third remedy is to close the attitude loop in the commander and send body rates
//! ([`SetpointMode::BodyRate`], [`body_rate_command`]): then only the vehicle's rate loop is
//! in the way, as PX4's aggressive-flight users do.
//!
//! quadform's own vehicle needs none of this with no link in the way: [`InnerLoopModel::quadform`]
//! has no lag to lead, uses every feed-forward rate, and leaves the setpoint bit for bit what
//! the tick computed.

use nalgebra::{UnitQuaternion, Vector3};
use quadform_sim::{AttitudeSetpoint, FlightStack};

use super::position::PositionGains;

/// The Routh margin kept on the position loop with its residual lag:
/// `k1 + k2 ≥ STABILITY_MARGIN · τ (1 + k1 k2)`. At 1 the loop is on the edge of oscillating;
/// at 3 the oscillatory pole pair is damped to ζ ≈ 0.5 for the lags that occur here.
pub const STABILITY_MARGIN: f64 = 3.0;

/// The link's part of the position loop's lag, s, as the commander measures it: a slow
/// one-way delay of the last round trips (`slow_one_way_s`, TIMESYNC's window's 90th
/// percentile: a command may take that long to arrive) and the extra ticks a lost setpoint is held for, on average
/// `p / (1 − p)` of a tick at a one-way loss `p`. The commander's prediction compensates the
/// median delay in its model of the vehicle; the gains must still leave the loop its margin
/// when a command is late or lost (docs/separation.md, "Gains for the link"). 0 on a clean
/// link of no delay; never negative or non-finite.
pub fn link_latency_s(slow_one_way_s: f64, loss_fraction: f64, control_dt_s: f64) -> f64 {
    let p = finite_or_zero(loss_fraction).clamp(0.0, 0.9);
    finite_or_zero(slow_one_way_s).max(0.0) + finite_or_zero(control_dt_s).max(0.0) * p / (1.0 - p)
}

/// Which setpoint the commander sends.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SetpointMode {
    /// `SET_ATTITUDE_TARGET` with the attitude and thrust (the autopilot's attitude loop runs).
    #[default]
    Attitude,
    /// `SET_ATTITUDE_TARGET` with body rates and thrust, the attitude ignored: the commander
    /// closes the attitude loop ([`body_rate_command`]) and the autopilot's rate loop runs.
    BodyRate,
}

impl SetpointMode {
    /// The name missions and the command line use.
    pub fn name(self) -> &'static str {
        match self {
            SetpointMode::Attitude => "attitude",
            SetpointMode::BodyRate => "body_rate",
        }
    }
}

/// Which feed-forward body rates of an attitude setpoint the vehicle uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RateFeedforward {
    /// All three, in the desired body frame (quadform's own law).
    All,
    /// None with an attitude given, or only the yaw rate, which the autopilot reads as a
    /// world-frame heading rate (PX4): the commander sends none (ignore bits set), and leads
    /// the attitude instead.
    None,
    /// The three body rates as the feed-forward of its own input shaping (ArduCopter's
    /// `input_quaternion(q, ang_vel)`): the commander sends the reference's own rates, and no
    /// lead (the shaping tracks a target that moves at its feed-forward without lag).
    Reference,
}

/// The commander's model of one vehicle's attitude response.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InnerLoopModel {
    /// The stack it models.
    pub stack: FlightStack,
    /// First-order time constant of the attitude response to an attitude setpoint, per body
    /// axis (roll, pitch, yaw), s, as the lead uses it. Zero: not led (the vehicle's law is
    /// fast enough to ignore, or, for yaw, the heading is held rather than tracked).
    pub attitude_time_constant_s: Vector3<f64>,
    /// What the lead cannot cancel: the rate loop, the motors, the setpoint hold and the link,
    /// as one lag, s.
    pub residual_lag_s: f64,
    /// Which feed-forward rates it uses.
    pub rate_feedforward: RateFeedforward,
    /// Body-rate mode: the commander's attitude gain per body axis, 1/s (rate = gain × angle).
    pub attitude_gain_per_s: Vector3<f64>,
    /// The autopilot divides the thrust it is given by the cosine of its tilt (ArduCopter's
    /// angle boost in `set_throttle_out(.., true, ..)`): the commander sends the collective
    /// times its measured cosine, so that what is flown is the collective asked for.
    pub angle_boost: bool,
}

impl InnerLoopModel {
    /// quadform's own onboard backstepping law: fast, every feed-forward rate used.
    pub fn quadform() -> Self {
        Self {
            stack: FlightStack::Quadform,
            attitude_time_constant_s: Vector3::zeros(),
            residual_lag_s: 0.0,
            rate_feedforward: RateFeedforward::All,
            attitude_gain_per_s: Vector3::new(20.0, 20.0, 10.0),
            angle_boost: false,
        }
    }

    /// PX4's attitude P loop (`MC_ROLL_P`, `MC_PITCH_P`, `MC_YAW_P` × `MC_YAW_WEIGHT`, 1/s) over
    /// its rate loop, whose closed-loop lag with the motors is `rate_lag_s`. The lead takes the
    /// reference's feed-forward past the P loop's lag, but the feedback still sees all of it:
    /// the residual lag is the attitude time constant plus the rate loop's.
    pub fn px4(roll_p: f64, pitch_p: f64, yaw_p: f64, yaw_weight: f64, rate_lag_s: f64) -> Self {
        let tau = |p: f64| if p.is_finite() && p > 0.0 { 1.0 / p } else { 0.0 };
        Self {
            stack: FlightStack::Px4,
            // Yaw is not led: at a fixed heading the body yaw rate is a by-product of tilting,
            // and leading along it would turn the heading, not the thrust (whose direction only
            // roll and pitch move). PX4's yaw loop holds the heading the quaternion carries.
            attitude_time_constant_s: Vector3::new(tau(roll_p), tau(pitch_p), 0.0),
            residual_lag_s: tau(roll_p).max(tau(pitch_p)) + finite_or_zero(rate_lag_s).max(0.0),
            rate_feedforward: RateFeedforward::None,
            attitude_gain_per_s: Vector3::new(roll_p, pitch_p, yaw_p * yaw_weight).map(finite_or_zero),
            angle_boost: false,
        }
    }

    /// PX4 with its default gains (MC_ROLL_P = MC_PITCH_P = 6.5, MC_YAW_P = 2.8,
    /// MC_YAW_WEIGHT = 0.4) and the rate loop of its default rate gains on the paper's airframe.
    pub fn px4_default() -> Self {
        Self::px4(6.5, 6.5, 2.8, 0.4, PX4_DEFAULT_RATE_LAG_S)
    }

    /// ArduCopter's attitude loop: its input shaping (`ATC_INPUT_TC`, s) takes the body rates
    /// given with the attitude as feed-forward, so the reference's own rates are sent and
    /// nothing is led; the feedback sees the shaping's lag and `rate_lag_s` behind it. Its
    /// thrust is angle-boosted on board.
    pub fn ardupilot(input_tc_s: f64, rate_lag_s: f64) -> Self {
        let tc = finite_or_zero(input_tc_s).max(0.0);
        let gain = if tc > 0.0 { 1.0 / tc } else { 20.0 };
        Self {
            stack: FlightStack::ArduPilot,
            attitude_time_constant_s: Vector3::zeros(),
            residual_lag_s: tc + finite_or_zero(rate_lag_s).max(0.0),
            rate_feedforward: RateFeedforward::Reference,
            attitude_gain_per_s: Vector3::new(gain, gain, gain),
            angle_boost: true,
        }
    }

    /// ArduCopter's defaults (ATC_INPUT_TC = 0.15 s).
    pub fn ardupilot_default() -> Self {
        Self::ardupilot(0.15, ARDUPILOT_DEFAULT_RATE_LAG_S)
    }

    /// The model a stack's default parameters give.
    pub fn for_stack(stack: FlightStack) -> Self {
        match stack {
            FlightStack::Quadform => Self::quadform(),
            FlightStack::Px4 => Self::px4_default(),
            FlightStack::ArduPilot => Self::ardupilot_default(),
        }
    }

    /// The lag left in the position loop after the lead, with the setpoint held for
    /// `control_dt_s` (half of it, on average) and a link of `latency_s`, s
    /// ([`link_latency_s`]). quadform's own law with no link between it and the control core
    /// (lockstep, `latency_s` 0) has none: the mission's gains are flown as they are, the
    /// paper's exactly. Over a link it counts the hold and the link like any other stack.
    pub fn loop_lag_s(&self, control_dt_s: f64, latency_s: f64) -> f64 {
        let link = finite_or_zero(latency_s).max(0.0);
        if self.stack == FlightStack::Quadform && link == 0.0 {
            return 0.0;
        }
        self.residual_lag_s + 0.5 * finite_or_zero(control_dt_s).max(0.0) + link
    }

    /// The mission's gains, lowered (their ratio kept) until the position loop with the lag
    /// [`Self::loop_lag_s`] keeps [`STABILITY_MARGIN`]; unchanged when they already do, and
    /// always for quadform's own vehicle.
    pub fn position_gains(&self, gains: PositionGains, control_dt_s: f64, latency_s: f64) -> PositionGains {
        let tau = self.loop_lag_s(control_dt_s, latency_s);
        let margin_ok = |s: f64| {
            let (k1, k2) = (gains.k1 * s, gains.k2 * s);
            k1 + k2 >= STABILITY_MARGIN * tau * (1.0 + k1 * k2)
        };
        if tau <= 0.0 || margin_ok(1.0) {
            return gains;
        }
        // The margin holds at s → 0 (k1 + k2 ≫ τ k1 k2 once the gains are small, as long as
        // k1 + k2 ≥ 3 τ); bisect for the largest scale that keeps it.
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if margin_ok(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        PositionGains { k1: gains.k1 * lo, k2: gains.k2 * lo, ..gains }
    }

    /// The attitude setpoint this vehicle should be sent for the tick's `setpoint`: `q_d` turned
    /// ahead along the reference's own body rates `reference_rate_radps` by each axis's time
    /// constant, the body rates dropped where the vehicle ignores them; the thrust as it is.
    ///
    /// The lead is taken along the reference's rates, not the setpoint's `ω_d`: `ω_d` also
    /// carries the feedback's derivative along the *ideal* closed loop (the error decaying at
    /// the position law's own rate), and led by a slow loop's time constant that derivative
    /// cancels most of the feedback it belongs to (measured: a PX4 vehicle sat level under a
    /// 2° correction).
    pub fn lead(&self, setpoint: &AttitudeSetpoint, reference_rate_radps: &Vector3<f64>) -> AttitudeSetpoint {
        let lead = self.attitude_time_constant_s.component_mul(reference_rate_radps);
        let attitude = if lead.iter().all(|v| v.is_finite()) && lead.norm_squared() > 0.0 {
            setpoint.attitude * UnitQuaternion::from_scaled_axis(lead)
        } else {
            setpoint.attitude
        };
        let body_rate_radps = match self.rate_feedforward {
            RateFeedforward::All => setpoint.body_rate_radps,
            RateFeedforward::None => Vector3::zeros(),
            RateFeedforward::Reference => *reference_rate_radps,
        };
        AttitudeSetpoint { attitude, body_rate_radps, thrust_n: setpoint.thrust_n }
    }
}

/// The tick's setpoint shaped for one vehicle's attitude loop, and which of its fields the
/// vehicle must ignore (the wire's `SET_ATTITUDE_TARGET` type_mask; lockstep hands the same to
/// its simulated vehicles).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShapedSetpoint {
    /// Attitude, body rates and thrust (N); ignored fields are level or zero.
    pub setpoint: AttitudeSetpoint,
    /// The three body rates are to be ignored.
    pub ignore_body_rates: bool,
    /// The attitude is to be ignored (body-rate mode).
    pub ignore_attitude: bool,
}

/// Shape the tick's `setpoint` for `model` in `mode`; `attitude` is the vehicle's measured (or
/// predicted) attitude, which body-rate mode closes its loop on.
///
/// - Attitude mode, a vehicle using every feed-forward rate (quadform's): the setpoint as it is,
///   nothing ignored: bit for bit the message it always got.
/// - Attitude mode, PX4 or ArduPilot: `q_d` turned ahead by the lead, the body rates ignored
///   (PX4 would read the yaw rate as a world-frame heading rate and drops roll and pitch).
/// - Body-rate mode: the rates of [`body_rate_command`], the attitude ignored.
pub fn shape(
    model: &InnerLoopModel,
    mode: SetpointMode,
    setpoint: &AttitudeSetpoint,
    reference_rate_radps: &Vector3<f64>,
    attitude: &UnitQuaternion<f64>,
) -> ShapedSetpoint {
    match (mode, model.rate_feedforward) {
        (SetpointMode::Attitude, RateFeedforward::All) => {
            ShapedSetpoint { setpoint: *setpoint, ignore_body_rates: false, ignore_attitude: false }
        }
        (SetpointMode::Attitude, RateFeedforward::None) => ShapedSetpoint {
            setpoint: model.lead(setpoint, reference_rate_radps),
            ignore_body_rates: true,
            ignore_attitude: false,
        },
        (SetpointMode::Attitude, RateFeedforward::Reference) => ShapedSetpoint {
            setpoint: model.lead(setpoint, reference_rate_radps),
            ignore_body_rates: false,
            ignore_attitude: false,
        },
        (SetpointMode::BodyRate, _) => ShapedSetpoint {
            setpoint: AttitudeSetpoint {
                attitude: UnitQuaternion::identity(),
                body_rate_radps: body_rate_command(model, setpoint, reference_rate_radps, attitude),
                thrust_n: setpoint.thrust_n,
            },
            ignore_body_rates: false,
            ignore_attitude: true,
        },
    }
}

/// Body-rate mode: the rates that fly `setpoint` from the measured `attitude`: the reference's
/// own body rates (see [`InnerLoopModel::lead`] for why not `ω_d`), seen from the vehicle's
/// body, plus the attitude gain on the error's rotation vector (shortest way round). PX4's
/// attitude P law with its missing feed-forward put back.
pub fn body_rate_command(
    model: &InnerLoopModel,
    setpoint: &AttitudeSetpoint,
    reference_rate_radps: &Vector3<f64>,
    attitude: &UnitQuaternion<f64>,
) -> Vector3<f64> {
    // q_e = q* ⊗ q_d: the rotation from the body to the desired body, in body axes.
    let q_e = attitude.inverse() * setpoint.attitude;
    let q_e = if q_e.w < 0.0 { UnitQuaternion::new_unchecked(-q_e.into_inner()) } else { q_e };
    let feedback = model.attitude_gain_per_s.component_mul(&q_e.scaled_axis());
    // ω_d is expressed in the desired body frame; the vehicle needs it in its own.
    let feedforward = q_e * reference_rate_radps;
    let rate = feedforward + feedback;
    if rate.iter().all(|v| v.is_finite()) {
        rate
    } else {
        Vector3::zeros()
    }
}

/// What PX4's default rate loop adds to its attitude P loop's lag, s. Measured on the simulated
/// PX4 stack (paper airframe, realistic profile): the attitude response to a roll sine behaves
/// as a lag of 0.152–0.156 s from 2 to 12 rad/s, against 1/MC_ROLL_P = 0.154 s, so the rate
/// loop adds almost nothing; 5 ms covers the gyro filters.
pub const PX4_DEFAULT_RATE_LAG_S: f64 = 0.005;

/// What ArduCopter's angle P and rate loop add behind its input shaping, s (measured as for
/// PX4: 0.147–0.161 s against ATC_INPUT_TC = 0.15 s).
pub const ARDUPILOT_DEFAULT_RATE_LAG_S: f64 = 0.005;

fn finite_or_zero(v: f64) -> f64 {
    if v.is_finite() {
        v
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_gains() -> PositionGains {
        PositionGains { k1: 10.0, k2: 10.0, approach_accel_mps2: 3.0 }
    }

    #[test]
    fn quadforms_own_vehicle_is_left_exactly_as_it_was() {
        let m = InnerLoopModel::quadform();
        let sp = AttitudeSetpoint {
            attitude: UnitQuaternion::from_euler_angles(0.3, -0.2, 0.1),
            body_rate_radps: Vector3::new(1.0, -2.0, 0.5),
            thrust_n: 7.0,
        };
        assert_eq!(m.lead(&sp, &sp.body_rate_radps), sp);
        assert_eq!(m.position_gains(paper_gains(), 0.02, 0.0), paper_gains());
        // A short link leaves the paper's gains their margin too.
        assert_eq!(m.position_gains(paper_gains(), 0.02, 0.01), paper_gains());
    }

    /// Over the lossy link (20 % loss, 50 ± 20 ms: a slow one-way delay about 65 ms),
    /// quadform's own vehicle gets gains that keep the Routh margin with the link's lag, the
    /// paper's 10/10 lowered with their ratio; a clean link keeps them; garbage is no link.
    #[test]
    fn a_late_lossy_link_lowers_the_gains_to_keep_the_margin() {
        let m = InnerLoopModel::quadform();
        let latency = link_latency_s(0.065, 0.2, 0.02);
        assert!((latency - 0.070).abs() < 1e-12, "{latency}");
        let tau = m.loop_lag_s(0.02, latency);
        assert!((tau - 0.080).abs() < 1e-12, "{tau}");
        let g = m.position_gains(paper_gains(), 0.02, latency);
        assert!(g.k1 < 9.0 && g.k1 > 7.5 && (g.k1 - g.k2).abs() < 1e-12, "{g:?}");
        let margin = (g.k1 + g.k2) / (tau * (1.0 + g.k1 * g.k2));
        assert!((margin - STABILITY_MARGIN).abs() < 1e-6, "{margin}");
        assert_eq!(m.position_gains(paper_gains(), 0.02, link_latency_s(0.0002, 0.0, 0.02)), paper_gains());
        for bad in [f64::NAN, f64::INFINITY, -1.0] {
            assert_eq!(link_latency_s(bad, bad, 0.02), 0.0);
        }
        assert!(link_latency_s(0.0, 1.0, 0.02) <= 0.02 * 9.0 + 1e-12);
    }

    #[test]
    fn the_lead_turns_ahead_by_the_time_constant_and_drops_the_rates_px4_ignores() {
        let m = InnerLoopModel::px4_default();
        let sp = AttitudeSetpoint {
            attitude: UnitQuaternion::identity(),
            body_rate_radps: Vector3::new(0.65, 0.0, 0.0),
            thrust_n: 5.0,
        };
        let out = m.lead(&sp, &sp.body_rate_radps);
        let (roll, pitch, yaw) = out.attitude.euler_angles();
        // 0.65 rad/s × (1/6.5) s = 0.1 rad ahead in roll.
        assert!((roll - 0.1).abs() < 1e-12 && pitch.abs() < 1e-12 && yaw.abs() < 1e-12, "{roll} {pitch} {yaw}");
        assert_eq!(out.body_rate_radps, Vector3::zeros());
        assert_eq!(out.thrust_n, 5.0);
    }

    #[test]
    fn a_first_order_loop_fed_the_lead_tracks_a_ramp_without_lag() {
        // θ̇ = (θ_sp − θ)/τ with θ_sp = θ_d + τ θ̇_d and θ_d = r t: the error stays at zero.
        let m = InnerLoopModel::px4_default();
        let tau = m.attitude_time_constant_s.x;
        let rate = 1.5;
        let (mut theta, dt) = (0.0, 1e-4);
        for k in 0..10_000 {
            let t = k as f64 * dt;
            let sp = AttitudeSetpoint {
                attitude: UnitQuaternion::from_euler_angles(rate * t, 0.0, 0.0),
                body_rate_radps: Vector3::new(rate, 0.0, 0.0),
                thrust_n: 1.0,
            };
            let (theta_sp, _, _) = m.lead(&sp, &sp.body_rate_radps).attitude.euler_angles();
            theta += (theta_sp - theta) / tau * dt;
        }
        let t_end = 10_000.0 * dt;
        assert!((theta - rate * t_end).abs() < 1e-3, "lag {}", rate * t_end - theta);
    }

    #[test]
    fn gains_are_lowered_only_as_far_as_the_margin_needs() {
        let m = InnerLoopModel::px4_default();
        let g = m.position_gains(paper_gains(), 0.02, 0.005);
        let tau = m.loop_lag_s(0.02, 0.005);
        assert!(g.k1 < 10.0 && (g.k1 - g.k2).abs() < 1e-12);
        let lhs = g.k1 + g.k2;
        let rhs = STABILITY_MARGIN * tau * (1.0 + g.k1 * g.k2);
        assert!((lhs - rhs).abs() < 1e-6 * rhs, "on the margin: {lhs} vs {rhs}");
        // Gains that already keep the margin are left alone; the approach shaping is kept.
        let slow = PositionGains { k1: 1.0, k2: 1.0, approach_accel_mps2: 3.0 };
        assert_eq!(m.position_gains(slow, 0.02, 0.005), slow);
        assert_eq!(g.approach_accel_mps2, 3.0);
    }

    #[test]
    fn body_rate_mode_feeds_the_rate_forward_and_closes_on_the_error() {
        let m = InnerLoopModel::px4_default();
        let sp = AttitudeSetpoint {
            attitude: UnitQuaternion::from_euler_angles(0.1, 0.0, 0.0),
            body_rate_radps: Vector3::new(0.0, 0.5, 0.0),
            thrust_n: 5.0,
        };
        // On the setpoint: the feed-forward alone.
        let on = body_rate_command(&m, &sp, &sp.body_rate_radps, &sp.attitude);
        assert!((on - Vector3::new(0.0, 0.5, 0.0)).norm() < 1e-12);
        // Level, 0.1 rad short in roll: the P law's 6.5 × 0.1 on top, in the vehicle's body.
        let off = body_rate_command(&m, &sp, &sp.body_rate_radps, &UnitQuaternion::identity());
        assert!((off.x - 0.65).abs() < 1e-9, "{off}");
        // Nothing non-finite comes out.
        let bad = AttitudeSetpoint { body_rate_radps: Vector3::new(f64::NAN, 0.0, 0.0), ..sp };
        assert_eq!(body_rate_command(&m, &bad, &bad.body_rate_radps, &UnitQuaternion::identity()), Vector3::zeros());
    }
}
