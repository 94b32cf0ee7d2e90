//! # Flight stacks: which autopilot a simulated vehicle runs on board
//!
//! A real formation flies PX4 or ArduPilot vehicles, whose inner loops and MAVLink dialects are
//! not quadform's. A simulated vehicle therefore runs one of three stacks, chosen per mission
//! (`[vehicles] autopilot`) and by `quadform sim --autopilot`:
//!
//! - [`FlightStack::Quadform`]: quadform's own onboard backstepping attitude law (eq. 19–20)
//!   with PX4's MAVLink dialect: the paper's vehicle, the reproduction's;
//! - [`FlightStack::Px4`]: PX4's multicopter attitude and rate controllers, thrust model,
//!   SET_ATTITUDE_TARGET rules, parameters and failsafes (docs/autopilots.md);
//! - [`FlightStack::ArduPilot`]: ArduCopter's attitude and rate controllers, modes, GUIDED
//!   semantics, parameters and failsafes (docs/autopilots.md).
//!
//! This module names the stacks and holds what all of them share: the command an inner loop
//! tracks ([`InnerCommand`]), the inner loop a vehicle runs ([`InnerLoop`]), what a stack does
//! with a `SET_ATTITUDE_TARGET` ([`TargetEffect`]), and the physical limits a stack assumes when
//! the profile sets none. Each stack's own parts live beside it, one file per stack
//! ([`px4`], [`ardupilot`]), so that what is PX4's and what is ArduPilot's is each in one place.
//! The quadform stack's law stays in `crate::attitude`, untouched, so that the paper's vehicle
//! flies bit for bit as it always has.

pub mod ardupilot;
pub mod filter;
pub mod px4;

#[cfg(test)]
mod tests_inner;

use std::fmt;
use std::str::FromStr;

use nalgebra::{UnitQuaternion, Vector3};

use crate::autopilot::offboard::AttitudeTarget;
use crate::profile::{Airframe, Profile};
use crate::state::RigidBodyState;

pub use ardupilot::{ArduPilotGains, ArduPilotInnerLoop};
pub use px4::{Px4Gains, Px4InnerLoop};

/// The autopilot a simulated vehicle runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum FlightStack {
    /// quadform's own onboard backstepping law (eq. 19–20), PX4's dialect.
    #[default]
    Quadform,
    /// PX4's multicopter stack.
    Px4,
    /// ArduPilot's ArduCopter.
    ArduPilot,
}

impl FlightStack {
    /// Every stack, in the order help text lists them.
    pub const ALL: [FlightStack; 3] = [FlightStack::Quadform, FlightStack::Px4, FlightStack::ArduPilot];

    /// The name missions and the command line use.
    pub fn name(self) -> &'static str {
        match self {
            FlightStack::Quadform => "quadform",
            FlightStack::Px4 => "px4",
            FlightStack::ArduPilot => "ardupilot",
        }
    }
}

impl fmt::Display for FlightStack {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An unknown stack name.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UnknownStack(pub String);

impl fmt::Display for UnknownStack {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "unknown autopilot \"{}\" (expected one of: quadform, px4, ardupilot)", self.0)
    }
}

impl std::error::Error for UnknownStack {}

impl FromStr for FlightStack {
    type Err = UnknownStack;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        FlightStack::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| UnknownStack(s.to_string()))
    }
}

/// Roll/pitch angular acceleration a stack's torque limit gives when the profile sets no torque
/// limit, rad/s² (the realistic profile's, a PX4 x500-class vehicle's: docs/vehicle-model.md).
pub const DEFAULT_ROLL_PITCH_ACCEL_RADPS2: f64 = 150.0;

/// Yaw angular acceleration a stack's torque limit gives when the profile sets none, rad/s².
pub const DEFAULT_YAW_ACCEL_RADPS2: f64 = 20.0;

/// Thrust-to-weight ratio a stack's thrust limit gives when the profile sets none (2: PX4's
/// default `MPC_THR_HOVER` of 0.5 is then the true hover throttle).
pub const DEFAULT_THRUST_TO_WEIGHT: f64 = 2.0;

/// The torque a stack's normalised torque of ±1 produces about each axis, N·m: the profile's
/// torque limit, or on an axis it leaves unlimited (or sets to nonsense) the default angular
/// acceleration times the inertia. PX4 and ArduPilot output torque as a fraction of what the
/// motors can give; a vehicle cannot have unlimited torque, so they need a finite scale.
pub fn torque_max_nm(airframe: &Airframe, profile: &Profile) -> Vector3<f64> {
    let default =
        Vector3::new(DEFAULT_ROLL_PITCH_ACCEL_RADPS2, DEFAULT_ROLL_PITCH_ACCEL_RADPS2, DEFAULT_YAW_ACCEL_RADPS2)
            .component_mul(&airframe.inertia_kgm2);
    profile.torque_max_nm.zip_map(&default, |p, d| if p.is_finite() && p > 0.0 { p } else { d })
}

/// The collective thrust of a normalised thrust of 1, N: the profile's limit, or
/// [`DEFAULT_THRUST_TO_WEIGHT`] × weight when it sets none.
pub fn thrust_max_n(airframe: &Airframe, profile: &Profile) -> f64 {
    let t = profile.thrust_max_n;
    if t.is_finite() && t > 0.0 {
        t
    } else {
        DEFAULT_THRUST_TO_WEIGHT * airframe.weight_n()
    }
}

/// The normalised collective that holds the weight level on `stack` with its default
/// parameters, for this airframe and profile (`None` for quadform, whose thrust is a force): what
/// a commander should use as PX4's `MPC_THR_HOVER` or ArduPilot's `MOT_THST_HOVER`.
pub fn hover_throttle(stack: FlightStack, airframe: &Airframe, profile: &Profile) -> Option<f64> {
    InnerLoop::new(stack, airframe, profile).hover_throttle(airframe.weight_n())
}

/// The time constant of `stack`'s tilt response to a small attitude step with its default
/// parameters, s: quadform `2/k3` (its rate reference is `k3·θ/2`), PX4 `1/MC_ROLL_P`, ArduPilot
/// `ATC_INPUT_TC` (the input shaping leads). Measured on the paper's airframe (realistic
/// profile), 63 % of a 10° roll step takes 0.168 s on PX4 (0.154 predicted) and 0.197 s on
/// ArduPilot (0.15 predicted; the angle loop adds its own lag): a commander's outer loop must be
/// several times slower than this.
pub fn attitude_time_constant_s(stack: FlightStack, quadform: &crate::attitude::AttitudeGains) -> f64 {
    match stack {
        FlightStack::Quadform => 2.0 / quadform.k3.max(f64::MIN_POSITIVE),
        FlightStack::Px4 => Px4Gains::default().attitude_time_constant_s(),
        FlightStack::ArduPilot => ArduPilotGains::default().attitude_time_constant_s(),
    }
}

/// The collective thrust an inner command asks for, in the unit its stack reads it in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Collective {
    /// A force, N (quadform's own law).
    Newtons(f64),
    /// A normalised collective in [0, 1] (PX4's thrust setpoint, ArduPilot's throttle).
    Normalised(f64),
    /// A climb rate, m/s, positive up (ArduPilot GUIDED's default reading of
    /// `SET_ATTITUDE_TARGET.thrust`, without `GUID_OPTIONS` bit 3).
    ClimbRateUp(f64),
}

impl Collective {
    fn is_finite(&self) -> bool {
        match *self {
            Collective::Newtons(v) | Collective::Normalised(v) | Collective::ClimbRateUp(v) => v.is_finite(),
        }
    }
}

/// The rate feed-forward an attitude command carries.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Feedforward {
    /// None.
    None,
    /// A yaw rate about the world z axis, rad/s (PX4's `yaw_sp_move_rate`: what
    /// `SET_ATTITUDE_TARGET.body_yaw_rate` becomes on PX4 when the attitude is given).
    WorldYawRate(f64),
    /// Body rates of the desired attitude, rad/s (quadform's `ω_d`, ArduPilot's `ang_vel_body`).
    BodyRates(Vector3<f64>),
}

/// What an inner loop tracks: an attitude or body rates, and a collective thrust.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum InnerCommand {
    /// Track an attitude.
    Attitude {
        /// Desired attitude, body FRD → world NED.
        attitude: UnitQuaternion<f64>,
        /// Rate feed-forward.
        feedforward: Feedforward,
        /// Collective thrust.
        thrust: Collective,
    },
    /// Track body rates (attitude ignored). `None` on an axis: that axis has no setpoint (PX4
    /// publishes NaN there, and its rate controller then outputs no torque about that axis).
    BodyRate {
        /// Body roll, pitch, yaw rate setpoints, FRD, rad/s.
        body_rate_radps: [Option<f64>; 3],
        /// Collective thrust.
        thrust: Collective,
    },
}

impl InnerCommand {
    /// Level at zero yaw with no feed-forward and this thrust.
    pub fn level(thrust: Collective) -> Self {
        InnerCommand::Attitude { attitude: UnitQuaternion::identity(), feedforward: Feedforward::None, thrust }
    }

    /// True when every number is finite (a force, if it is one, not negative).
    pub fn is_valid(&self) -> bool {
        match self {
            InnerCommand::Attitude { attitude, feedforward, thrust } => {
                let ff = match feedforward {
                    Feedforward::None => true,
                    Feedforward::WorldYawRate(r) => r.is_finite(),
                    Feedforward::BodyRates(w) => w.iter().all(|v| v.is_finite()),
                };
                attitude.coords.iter().all(|v| v.is_finite()) && ff && thrust_ok(thrust)
            }
            InnerCommand::BodyRate { body_rate_radps, thrust } => {
                body_rate_radps.iter().flatten().all(|v| v.is_finite()) && thrust_ok(thrust)
            }
        }
    }

    /// The collective thrust asked for.
    pub fn thrust(&self) -> Collective {
        match *self {
            InnerCommand::Attitude { thrust, .. } | InnerCommand::BodyRate { thrust, .. } => thrust,
        }
    }
}

fn thrust_ok(thrust: &Collective) -> bool {
    thrust.is_finite() && !matches!(thrust, Collective::Newtons(t) if *t < 0.0)
}

/// What a stack does with one valid `SET_ATTITUDE_TARGET`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TargetEffect {
    /// It tracks this from now on.
    Track(InnerCommand),
    /// It drops the message and keeps tracking what it tracked (PX4: attitude ignored and a
    /// roll or pitch rate ignored).
    Ignore,
    /// It drops the message and stops: ArduPilot calls `mode_guided.init(true)`, GUIDED
    /// restarts holding its position (throttle ignored, a non-unit quaternion, some but not
    /// all body rates given). The autopilot decides what holding means.
    Stop,
}

/// The inner loop a vehicle runs on board, chosen by its [`FlightStack`].
#[derive(Clone, Debug, PartialEq)]
pub enum InnerLoop {
    /// quadform's backstepping law, `Vehicle::law` (kept there, unchanged).
    Quadform,
    /// PX4's attitude and rate controllers.
    Px4(Box<Px4InnerLoop>),
    /// ArduCopter's attitude and rate controllers.
    ArduPilot(Box<ArduPilotInnerLoop>),
}

impl InnerLoop {
    /// The default inner loop of `stack` (the stack's default parameters) for this vehicle.
    pub fn new(stack: FlightStack, airframe: &Airframe, profile: &Profile) -> Self {
        match stack {
            FlightStack::Quadform => InnerLoop::Quadform,
            FlightStack::Px4 => InnerLoop::Px4(Box::new(Px4InnerLoop::new(Px4Gains::default(), airframe, profile))),
            FlightStack::ArduPilot => {
                InnerLoop::ArduPilot(Box::new(ArduPilotInnerLoop::new(ArduPilotGains::default(), airframe, profile)))
            }
        }
    }

    /// The stack this loop belongs to.
    pub fn stack(&self) -> FlightStack {
        match self {
            InnerLoop::Quadform => FlightStack::Quadform,
            InnerLoop::Px4(_) => FlightStack::Px4,
            InnerLoop::ArduPilot(_) => FlightStack::ArduPilot,
        }
    }

    /// The normalised collective that holds the weight level (`None` for quadform, whose
    /// thrust is a force: its normalisation is the autopilot's `MPC_THR_HOVER`).
    pub fn hover_throttle(&self, weight_n: f64) -> Option<f64> {
        match self {
            InnerLoop::Quadform => None,
            InnerLoop::Px4(l) => Some(l.hover_throttle(weight_n)),
            InnerLoop::ArduPilot(l) => Some(l.hover_throttle(weight_n)),
        }
    }

    /// What this stack does with the valid `SET_ATTITUDE_TARGET` `target` (PX4:
    /// [`px4::command_from_target`], ArduPilot: [`ardupilot::command_from_target`]). For
    /// quadform, its own rules (offboard.rs): the attitude and all three feed-forward rates,
    /// thrust in newtons through `hover_throttle` (`MPC_THR_HOVER`), clamped to
    /// `[0, thrust_max_n]`; attitude ignored becomes a body-rate command.
    pub fn command_from_target(
        &self,
        target: &AttitudeTarget,
        weight_n: f64,
        hover_throttle: f64,
        thrust_max_n: f64,
        body_rate_max_radps: &Vector3<f64>,
    ) -> TargetEffect {
        match self {
            InnerLoop::Px4(_) => px4::command_from_target(target, body_rate_max_radps),
            InnerLoop::ArduPilot(l) => ardupilot::command_from_target(target, &l.gains, body_rate_max_radps),
            InnerLoop::Quadform => {
                let rates = target.body_rate().zip_map(body_rate_max_radps, |r, m| r.max(-m).min(m));
                let thrust =
                    target.thrust_n(weight_n, hover_throttle, thrust_max_n).unwrap_or(weight_n.min(thrust_max_n));
                let thrust = Collective::Newtons(thrust);
                TargetEffect::Track(match target.attitude() {
                    Some(attitude) => {
                        InnerCommand::Attitude { attitude, feedforward: Feedforward::BodyRates(rates), thrust }
                    }
                    None => InnerCommand::BodyRate {
                        body_rate_radps: [Some(rates.x), Some(rates.y), Some(rates.z)],
                        thrust,
                    },
                })
            }
        }
    }

    /// Advance the loop by `dt_s` on the vehicle's `state` towards `command`; returns the
    /// torque (N·m) and collective thrust (N) it asks the motors for (held between its runs).
    /// Not for [`InnerLoop::Quadform`], which the vehicle steps itself (returns zeros).
    pub fn step(
        &mut self,
        dt_s: f64,
        state: &RigidBodyState,
        landed: bool,
        command: &InnerCommand,
    ) -> (Vector3<f64>, f64) {
        match self {
            InnerLoop::Quadform => (Vector3::zeros(), 0.0),
            InnerLoop::Px4(l) => l.step(dt_s, state, landed, command),
            InnerLoop::ArduPilot(l) => l.step(dt_s, state, landed, command),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_names_are_refused() {
        for k in FlightStack::ALL {
            assert_eq!(k.name().parse::<FlightStack>(), Ok(k));
        }
        assert!("PX4 ".parse::<FlightStack>().is_err());
        assert_eq!(FlightStack::default(), FlightStack::Quadform);
    }
}
