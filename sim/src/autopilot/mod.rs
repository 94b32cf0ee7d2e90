//! # The vehicle's onboard autopilot: PX4-like modes, arming, failsafes and parameters
//!
//! A simulated vehicle has to answer a ground station or an offboard commander the way a PX4
//! SITL vehicle would: refuse to arm in the air, refuse OFFBOARD without a setpoint stream,
//! hold and then land when that stream stops, land gently and disarm by itself, report its
//! mode in PX4's encoding, and list and set parameters. This module is that behaviour, and
//! nothing else.
//!
//! It is **sans-IO**: no sockets, clocks, threads or MAVLink types. Time is the simulated
//! time `now_s` the caller passes to every call; the MAVLink shell maps messages onto the
//! methods of [`Autopilot`] (HEARTBEAT ← [`Autopilot::heartbeat`], COMMAND_LONG →
//! `command_*` and back as COMMAND_ACK with [`CommandOutcome::mav_result`],
//! SET_ATTITUDE_TARGET → [`Autopilot::offboard_setpoint`], PARAM_* → `param_*`, STATUSTEXT ←
//! [`Autopilot::take_status_texts`]). Because the autopilot is a plain value driven by explicit
//! time, every behaviour below is tested deterministically in lockstep with a real
//! [`Vehicle`], and the shell stays thin.
//!
//! Per physics step the caller runs `autopilot.update(now, &mut vehicle); vehicle.step(dt)`.
//! [`Autopilot::update`] supervises (offboard loss, failsafe progression, takeoff
//! completion, auto-disarm) and then commands the vehicle's attitude law once:
//! - disarmed: zero thrust (motors off; an airborne vehicle falls);
//! - Offboard: the latest valid offboard setpoint ([`offboard`]);
//! - every other mode: the onboard position controller ([`position_hold`]); on the ground
//!   in Position, Hold or Land the motors idle (zero thrust), as PX4's land detector does.
//!
//! Behaviour, and where it differs from PX4 (checked against PX4 v1.14–1.16 sources):
//! - **Boot mode** is Position, PX4's default user intention. Without stick input Position
//!   holds position like Hold (the sticks are taken as centred; PX4 would complain that
//!   manual control is lost). Manual needs sticks this vehicle never has: it can be selected
//!   only while disarmed and arming in it is denied.
//! - **Arming** is refused (TemporarilyRejected, PX4's answer, with an "Arming denied: …"
//!   STATUSTEXT) when not on the ground, in Offboard without a live stream, in Manual, and in
//!   Land (PX4's `mode_req_prevent_arming`). `force` (param2 = 21196) skips only the
//!   on-the-ground check. A failed preflight check ([`Autopilot::fail_preflight_check`], a
//!   fault injection) refuses arming the same way, forced or not (PX4 runs its health and
//!   arming checks on every arm request that comes over MAVLink), until it is cleared. Disarming in the air is refused unless forced. Arming or disarming
//!   into the state the vehicle is already in is Accepted, as in PX4.
//! - **Landed** means resting on the vehicle's ground plane (`Vehicle::on_ground`). A vehicle
//!   without a ground plane is always in the air: it arms only when forced, and never
//!   auto-disarms.
//! - **DO_SET_MODE**: Offboard needs a live stream (a valid setpoint younger than
//!   `COM_OF_LOSS_T`), armed or not (PX4 allows selecting it while disarmed; MAVSDK and the
//!   commander always stream first). Modes this vehicle does not implement — ALTCTL, ACRO,
//!   STABILIZED, AUTO.READY/MISSION/RTL/…, and numbers PX4 does not know — are answered
//!   Unsupported. (PX4 answers TemporarilyRejected for an unknown AUTO sub-mode and,
//!   quirkily, Accepted without a change for an unknown main mode.) Land is always accepted.
//!   A mode change by the user ends a failsafe.
//! - **Takeoff** (NAV_TAKEOFF) is accepted armed or disarmed, like PX4: disarmed, the vehicle
//!   waits in Takeoff and climbs when armed. It climbs at `MPC_TKO_SPEED` to `MIS_TAKEOFF_ALT`
//!   (or the commanded height) above where the climb starts, then switches to Hold at that
//!   point. The height is relative: the shell converts PX4's AMSL param7. A non-finite
//!   height means the default, as PX4 treats NaN.
//! - **Land** descends at `MPC_LAND_SPEED` over the point where it started, idles on
//!   touchdown, and disarms after `COM_DISARM_LAND` on the ground. An armed vehicle that never
//!   takes off disarms after `COM_DISARM_PRFLT`. The mode stays Land after disarming (PX4 too).
//! - **Offboard loss**: armed in Offboard with no valid setpoint for `COM_OF_LOSS_T`, the
//!   vehicle enters a failsafe (HEARTBEAT `system_status` Critical): with `COM_OBL_ACT` = 1
//!   (default) it holds for `COM_FAIL_ACT_T` (PX4's failsafe delay, default 5 s) and then
//!   lands; with 0 it lands at once. The failsafe latches, as PX4's does: a resumed stream
//!   does not return the vehicle to Offboard; the commander must ask for it again.
//!
//! **Stacks.** The behaviour above is the `quadform` stack's. [`Autopilot::for_stack`] builds
//! the autopilot of the `px4` or `ardupilot` stack instead: the same mode logic with that
//! stack's dialect — PX4's parameters and `COM_OBL_RC_ACT` fallbacks ([`px4`]), or ArduCopter's
//! mode numbers, GUIDED (takeoff, attitude targets accepted only there, level hover after
//! `GUID_TIMEOUT`), `FS_GCS_*` failsafe and parameters ([`ardupilot`]); both also fly Return
//! (climb to the return altitude, home, wait, land). Each stack's differences are in its own
//! file behind a few functions (mode numbers, HEARTBEAT flags, parameter table, failsafe
//! enums), so the shared logic here branches on the stack only where the autopilots behave
//! differently (docs/autopilots.md).
//!
//! Nothing here panics, whatever the inputs: times may be NaN or go backwards (the clock
//! only moves forward), setpoints and parameters are validated before use.

pub mod ardupilot;
pub mod modes;
pub mod offboard;
pub mod params;
pub mod position_hold;
pub mod px4;
pub mod table;

#[cfg(test)]
mod stack_tests;
#[cfg(test)]
mod tests;

use std::collections::VecDeque;

use nalgebra::{UnitQuaternion, Vector3};

pub use modes::{CommandOutcome, FlightMode, Heartbeat, LandedState, Severity, SystemStatus};
pub use offboard::{AttitudeTarget, SetpointError};
pub use params::{OffboardLossAction, ParamError, ParamValue, Params, PARAM_COUNT};
pub use position_hold::{PositionController, PositionTarget};

pub use ardupilot::GcsFailsafe;
pub use px4::OffboardFallback;

use crate::attitude::AttitudeGains;
use crate::frame::STANDARD_GRAVITY_MPS2;
use crate::profile::{Airframe, Profile};
use crate::setpoint::AttitudeSetpoint;
use crate::stack::{ArduPilotGains, FlightStack, InnerCommand, InnerLoop, Px4Gains, TargetEffect};
use crate::vehicle::Vehicle;

/// The longest STATUSTEXT this autopilot emits, in bytes (MAVLink 1 `text` is `char[50]`).
pub const STATUS_TEXT_MAX_LEN: usize = 50;

/// STATUSTEXTs kept until [`Autopilot::take_status_texts`] drains them; older ones are
/// dropped first, so a shell that never drains cannot make the queue grow without bound.
pub const STATUS_TEXT_QUEUE_MAX: usize = 64;

/// Takeoff is complete within this distance of its target height, m.
pub const TAKEOFF_ACCEPTANCE_M: f64 = 0.05;

/// The highest takeoff a command may ask for, m.
pub const TAKEOFF_HEIGHT_MAX_M: f64 = 1000.0;

/// Offboard feed-forward body rates are clamped to the profile's body-rate limit, or to this
/// on an unlimited profile, rad/s (720°/s, the realistic profile's roll/pitch limit): a finite
/// but absurd rate must not spin the simulated vehicle up to overflow.
pub const OFFBOARD_RATE_MAX_RADPS: f64 = 4.0 * std::f64::consts::PI;

/// `COMPONENT_ARM_DISARM` param2 value that forces arming or disarming.
pub const FORCE_ARM_MAGIC: f32 = 21196.0;

/// True when a `COMPONENT_ARM_DISARM` param2 asks for force (PX4: `lroundf(param2) == 21196`).
pub fn is_force_arm(param2: f32) -> bool {
    param2.round() == FORCE_ARM_MAGIC
}

/// Where a failsafe is.
#[derive(Clone, Copy, Debug, PartialEq)]
enum FailsafePhase {
    /// Holding, waiting `COM_FAIL_ACT_T` before entering this mode.
    Hold(FlightMode),
    /// Acting: the failsafe's mode is flown.
    Acting,
}

/// Where a return is.
#[derive(Clone, Copy, Debug, PartialEq)]
enum ReturnPhase {
    /// Climbing to the return altitude over where it started.
    Climb,
    /// Flying home at the return altitude.
    Cruise,
    /// Over home, since then (s), before the descent.
    Loiter(f64),
    /// Descending over home, landing.
    Descend,
}

/// A return is over home within this horizontal distance, m.
pub const RETURN_ACCEPTANCE_M: f64 = 0.5;

/// ArduCopter GUIDED's state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct GuidedState {
    /// Climbing after NAV_TAKEOFF.
    takeoff: bool,
    /// An attitude target was accepted since GUIDED was entered (after `GUID_TIMEOUT`
    /// without one the vehicle hovers level instead of holding position).
    attitude: bool,
}

/// An active failsafe.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Failsafe {
    /// When the current phase began, s.
    since_s: f64,
    phase: FailsafePhase,
}

/// The latest valid offboard setpoint, converted.
#[derive(Clone, Copy, Debug, PartialEq)]
struct OffboardState {
    /// When it arrived, s (`None`: never).
    received_s: Option<f64>,
    /// Desired attitude (`None`: none given yet; the vehicle's current setpoint is kept).
    attitude: Option<UnitQuaternion<f64>>,
    /// The attitude was ignored: turn the held attitude at the body rates.
    attitude_from_rates: bool,
    /// Feed-forward body rates, rad/s.
    body_rate_radps: Vector3<f64>,
    /// Thrust, N (`None`: none given yet; hover).
    thrust_n: Option<f64>,
    /// The latest valid setpoint as received, and whether the vehicle has not had it yet: a
    /// PX4 or ArduPilot stack applies it by its own rules (`Vehicle::command_from_target`).
    target: Option<(AttitudeTarget, bool)>,
    /// What such a stack made of it.
    inner: Option<InnerCommand>,
}

/// The onboard autopilot of one simulated vehicle. See the [module docs](self).
#[derive(Clone, Debug)]
pub struct Autopilot {
    stack: FlightStack,
    params: Params,
    controller: PositionController,
    weight_n: f64,
    thrust_max_n: f64,
    /// Offboard feed-forward rates are clamped to this, per axis, rad/s.
    body_rate_max_radps: Vector3<f64>,
    mode: FlightMode,
    armed: bool,
    failsafe: Option<Failsafe>,
    /// The latest time seen, s (never decreases; −∞ before the first finite time).
    now_s: f64,
    last_update_s: Option<f64>,
    offboard: OffboardState,
    rejected_setpoints: u64,
    /// Where the position-controlled modes hold (Takeoff: the takeoff goal; Land: its
    /// horizontal position), NED m.
    hold_point_m: Vector3<f64>,
    /// Heading held in the position-controlled modes, rad.
    hold_yaw_rad: f64,
    /// Height of the pending or current takeoff, m.
    takeoff_height_m: f64,
    armed_at_s: f64,
    /// Left the ground since arming.
    has_flown: bool,
    /// On the ground, armed, since then.
    landed_since_s: Option<f64>,
    /// Attitude gains changed: give them to the vehicle at the next update.
    gains_dirty: bool,
    /// The parameter revision whose stack gains the vehicle's inner loop flies (`None`: not
    /// handed over yet; the first update does).
    stack_gains_revision: Option<u64>,
    texts: VecDeque<(Severity, String)>,
    /// An injected preflight-check failure: why arming is denied, until cleared.
    preflight_failure: Option<String>,
    /// Home, NED m (where the vehicle was at its first update, then at each arming).
    home_m: Option<Vector3<f64>>,
    return_phase: ReturnPhase,
    guided: GuidedState,
    /// `ardupilot`: when the ground station (`SYSID_MYGCS`) was last heard, s.
    gcs_seen_s: Option<f64>,
    /// `ardupilot`: the GCS failsafe has fired and the GCS is still silent.
    gcs_lost: bool,
    /// Valid setpoints the stack ignored (ArduPilot outside GUIDED).
    ignored_setpoints: u64,
}

impl Autopilot {
    /// The autopilot of a vehicle with this airframe, profile and attitude gains: disarmed,
    /// in Position mode, parameters at their defaults (see [`params`]). It owns the vehicle's
    /// attitude gains: the first [`Autopilot::update`] gives these to the vehicle's law.
    pub fn new(airframe: &Airframe, profile: &Profile, gains: AttitudeGains) -> Self {
        Self::for_stack(FlightStack::Quadform, airframe, profile, gains)
    }

    /// The autopilot of `stack` ([`Autopilot::new`] is the `quadform` stack): its dialect
    /// (HEARTBEAT, modes, parameters, failsafes) is the stack's. Boots disarmed, in Position
    /// (PX4 dialects) or STABILIZE (ArduPilot).
    pub fn for_stack(stack: FlightStack, airframe: &Airframe, profile: &Profile, gains: AttitudeGains) -> Self {
        let params = Params::for_stack(stack, airframe, profile, gains);
        let thrust_max_n = if profile.thrust_max_n > 0.0 { profile.thrust_max_n } else { f64::INFINITY };
        let body_rate_max_radps =
            profile.body_rate_max_radps.map(|r| if r.is_finite() && r > 0.0 { r } else { OFFBOARD_RATE_MAX_RADPS });
        Self {
            stack,
            takeoff_height_m: params.takeoff_alt_m,
            params,
            controller: PositionController::new(airframe, profile),
            weight_n: airframe.weight_n(),
            thrust_max_n,
            body_rate_max_radps,
            mode: if stack == FlightStack::ArduPilot { FlightMode::Manual } else { FlightMode::Position },
            armed: false,
            failsafe: None,
            now_s: f64::NEG_INFINITY,
            last_update_s: None,
            offboard: OffboardState {
                received_s: None,
                attitude: None,
                attitude_from_rates: false,
                body_rate_radps: Vector3::zeros(),
                thrust_n: None,
                target: None,
                inner: None,
            },
            rejected_setpoints: 0,
            hold_point_m: Vector3::zeros(),
            hold_yaw_rad: 0.0,
            armed_at_s: f64::NEG_INFINITY,
            has_flown: false,
            landed_since_s: None,
            gains_dirty: true,
            stack_gains_revision: None,
            texts: VecDeque::new(),
            preflight_failure: None,
            home_m: None,
            return_phase: ReturnPhase::Climb,
            guided: GuidedState::default(),
            gcs_seen_s: None,
            gcs_lost: false,
            ignored_setpoints: 0,
        }
    }

    /// The flight stack whose dialect this autopilot speaks.
    pub fn stack(&self) -> FlightStack {
        self.stack
    }

    // ----- state -----

    /// HEARTBEAT `base_mode`, `custom_mode` and `system_status` now (PX4 encoding, see
    /// [`modes`]); a mode change shows at once.
    pub fn heartbeat(&self) -> Heartbeat {
        Heartbeat::of_stack(self.stack, self.mode, self.armed, self.failsafe.is_some())
    }

    /// The current flight mode.
    pub fn mode(&self) -> FlightMode {
        self.mode
    }

    /// True when armed (motors running).
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// True while a failsafe is active (HEARTBEAT `system_status` Critical).
    pub fn failsafe_active(&self) -> bool {
        self.failsafe.is_some()
    }

    /// HEARTBEAT `system_status` now.
    pub fn system_status(&self) -> SystemStatus {
        self.heartbeat().system_status
    }

    /// EXTENDED_SYS_STATE `landed_state` of `vehicle` as this autopilot sees it.
    pub fn landed_state(&self, vehicle: &Vehicle) -> LandedState {
        if vehicle.on_ground {
            LandedState::OnGround
        } else if self.armed && (self.mode == FlightMode::Takeoff || self.guided_takeoff()) {
            LandedState::Takeoff
        } else if self.armed
            && (self.mode == FlightMode::Land
                || (self.mode == FlightMode::Return && self.return_phase == ReturnPhase::Descend))
        {
            LandedState::Landing
        } else {
            LandedState::InAir
        }
    }

    /// True when a valid offboard setpoint arrived less than `COM_OF_LOSS_T` before `now_s`
    /// (the latest time seen, if `now_s` is earlier or not finite).
    pub fn offboard_signal_alive(&self, now_s: f64) -> bool {
        let now = if now_s.is_finite() { now_s.max(self.now_s) } else { self.now_s };
        self.stream_alive(now)
    }

    /// The attitude law gains the autopilot gives the vehicle (`QF_ATT_K3`, `QF_ATT_K4`).
    pub fn attitude_gains(&self) -> AttitudeGains {
        self.params.attitude_gains
    }

    /// `MPC_THR_HOVER`: the normalised thrust that holds the weight.
    pub fn hover_throttle(&self) -> f64 {
        self.params.hover_throttle
    }

    /// All parameter values, typed.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The injected preflight-check failure, if there is one (`None`: the checks pass, and
    /// SYS_STATUS reports `MAV_SYS_STATUS_PREARM_CHECK` healthy, which MAVSDK reads as armable).
    pub fn preflight_failure(&self) -> Option<&str> {
        self.preflight_failure.as_deref()
    }

    // ----- fault injection -----

    /// Make a preflight check fail, as a PX4 health and arming check does (an uncalibrated
    /// sensor, a missing GPS fix…): every arm request is answered TemporarilyRejected with a
    /// STATUSTEXT "Arming denied: `reason`" (Critical), forced or not; the HEARTBEAT stays
    /// STANDBY; SYS_STATUS reports the pre-arm check unhealthy. Nothing else changes: modes can
    /// still be selected, and an armed vehicle is not disarmed (PX4 checks at arming).
    pub fn fail_preflight_check(&mut self, reason: impl Into<String>) {
        self.preflight_failure = Some(reason.into());
    }

    /// Clear an injected preflight-check failure.
    pub fn clear_preflight_failure(&mut self) {
        self.preflight_failure = None;
    }

    // ----- commands -----

    /// MAV_CMD_COMPONENT_ARM_DISARM: arm (`arm`) or disarm; `force` is param2 = 21196.
    pub fn command_arm(&mut self, now_s: f64, arm: bool, force: bool, vehicle: &Vehicle) -> CommandOutcome {
        let now = self.clock(now_s);
        if arm {
            if self.armed {
                return CommandOutcome::Accepted;
            }
            let refusal = match self.preflight_failure.clone() {
                Some(reason) => Some(reason),
                None => self.arming_refusal(now, force, vehicle).map(str::to_string),
            };
            if let Some(reason) = refusal {
                return self.refuse_arming(&reason);
            }
            self.arm(now, vehicle);
            if self.stack != FlightStack::ArduPilot {
                self.text(Severity::Info, "Armed by external command");
            }
        } else {
            if !self.armed {
                return CommandOutcome::Accepted;
            }
            if !force && !vehicle.on_ground {
                return if self.stack == FlightStack::ArduPilot {
                    self.text(Severity::Critical, "Disarm: vehicle is flying");
                    CommandOutcome::Failed
                } else {
                    self.text(Severity::Critical, "Disarming denied: not landed");
                    CommandOutcome::TemporarilyRejected
                };
            }
            self.disarm("external command");
        }
        CommandOutcome::Accepted
    }

    /// MAV_CMD_DO_SET_MODE with param1 `base_mode`, param2 `custom_main`, param3 `custom_sub`.
    pub fn command_set_mode(
        &mut self,
        now_s: f64,
        base_mode: u8,
        custom_main: u8,
        custom_sub: u8,
        vehicle: &Vehicle,
    ) -> CommandOutcome {
        let now = self.clock(now_s);
        if self.stack == FlightStack::ArduPilot {
            // ArduPilot reads param2 as its mode number; param3 is not used.
            return self.command_set_custom_mode(now, base_mode, u32::from(custom_main), vehicle);
        }
        let decoded = if self.stack == FlightStack::Px4 {
            px4::mode_from(base_mode, custom_main, custom_sub)
        } else {
            FlightMode::from_px4(base_mode, custom_main, custom_sub)
        };
        match decoded {
            None => {
                self.text(Severity::Critical, format!("Unsupported mode {custom_main}/{custom_sub}"));
                CommandOutcome::Unsupported
            }
            Some(FlightMode::Takeoff) => self.command_takeoff(now, None, vehicle),
            Some(mode) => self.request_mode(now, mode, vehicle),
        }
    }

    /// A mode change by `custom_mode` as the stack encodes it in its HEARTBEAT: the
    /// SET_MODE message (PX4 and ArduPilot), and DO_SET_MODE on ArduPilot (param2 is the
    /// mode number). ArduPilot (GCS_Common.cpp `_set_mode_common`): Unsupported without
    /// CUSTOM_MODE_ENABLED, Failed for a number it does not fly or a mode it cannot enter now.
    pub fn command_set_custom_mode(
        &mut self,
        now_s: f64,
        base_mode: u8,
        custom_mode: u32,
        vehicle: &Vehicle,
    ) -> CommandOutcome {
        let now = self.clock(now_s);
        if self.stack != FlightStack::ArduPilot {
            let (main, sub) = px4::split_custom_mode(custom_mode);
            return self.command_set_mode(now, base_mode, main, sub, vehicle);
        }
        if base_mode & modes::mode_flag::CUSTOM_MODE_ENABLED == 0 {
            return CommandOutcome::Unsupported;
        }
        let Some(mode) = ardupilot::mode_from_number(custom_mode) else {
            let text =
                if custom_mode <= 255 { format!("No such mode {custom_mode}") } else { "No such mode".to_string() };
            self.text(Severity::Warning, text);
            return CommandOutcome::Failed;
        };
        match self.request_mode(now, mode, vehicle) {
            CommandOutcome::Accepted => CommandOutcome::Accepted,
            _ => CommandOutcome::Failed,
        }
    }

    /// MAV_CMD_NAV_RETURN_TO_LAUNCH: Return (`px4` and `ardupilot`; the `quadform` stack
    /// answers Unsupported, as before).
    pub fn command_return(&mut self, now_s: f64, vehicle: &Vehicle) -> CommandOutcome {
        let now = self.clock(now_s);
        match self.stack {
            FlightStack::Quadform => CommandOutcome::Unsupported,
            FlightStack::Px4 => self.request_mode(now, FlightMode::Return, vehicle),
            FlightStack::ArduPilot => match self.request_mode(now, FlightMode::Return, vehicle) {
                CommandOutcome::Accepted => CommandOutcome::Accepted,
                _ => CommandOutcome::Failed,
            },
        }
    }

    /// A HEARTBEAT from system `sysid`: the ground station's (`SYSID_MYGCS`) keeps the
    /// `ardupilot` stack's GCS failsafe away, and ends it ("GCS Failsafe Cleared"; the mode
    /// the failsafe chose stays, as in ArduCopter). Other stacks ignore it.
    pub fn gcs_heartbeat(&mut self, now_s: f64, sysid: u8) {
        let now = self.clock(now_s);
        if self.stack != FlightStack::ArduPilot || sysid != self.params.gcs_sysid {
            return;
        }
        self.gcs_seen_s = Some(now);
        if self.gcs_lost {
            self.gcs_lost = false;
            self.failsafe = None;
            self.text(Severity::Critical, "GCS Failsafe Cleared");
        }
    }

    /// Valid setpoints the stack ignored (ArduPilot: SET_ATTITUDE_TARGET outside GUIDED).
    pub fn ignored_setpoints(&self) -> u64 {
        self.ignored_setpoints
    }

    /// MAV_CMD_NAV_TAKEOFF: climb `altitude_m` (default `MIS_TAKEOFF_ALT`) above where the
    /// climb starts, then Hold. Denied for a height ≤ 0 or above [`TAKEOFF_HEIGHT_MAX_M`].
    /// `ardupilot` (GCS_Mavlink.cpp, `Mode::do_user_takeoff`): only in GUIDED, armed and
    /// landed, to `altitude_m` above home (param7, relative); the mode stays GUIDED; Failed
    /// otherwise.
    pub fn command_takeoff(&mut self, now_s: f64, altitude_m: Option<f64>, vehicle: &Vehicle) -> CommandOutcome {
        let now = self.clock(now_s);
        if self.stack == FlightStack::ArduPilot {
            return self.guided_takeoff_command(altitude_m, vehicle);
        }
        let height = match altitude_m {
            Some(h) if h.is_finite() => h,
            _ => self.params.takeoff_alt_m,
        };
        if !(height > 0.0 && height <= TAKEOFF_HEIGHT_MAX_M) {
            self.text(Severity::Critical, "Takeoff denied: altitude out of range");
            return CommandOutcome::Denied;
        }
        self.takeoff_height_m = height;
        let outcome = self.request_mode(now, FlightMode::Takeoff, vehicle);
        if outcome == CommandOutcome::Accepted {
            self.text(Severity::Info, format!("Takeoff to {height:.1} m above start"));
        }
        outcome
    }

    /// MAV_CMD_NAV_LAND: land where the vehicle is. Always accepted.
    pub fn command_land(&mut self, now_s: f64, vehicle: &Vehicle) -> CommandOutcome {
        let now = self.clock(now_s);
        let outcome = self.request_mode(now, FlightMode::Land, vehicle);
        if outcome == CommandOutcome::Accepted && self.stack != FlightStack::ArduPilot {
            self.text(Severity::Info, "Landing at current position");
        }
        outcome
    }

    /// SET_ATTITUDE_TARGET. Every valid setpoint is proof of life for the offboard stream in
    /// any mode, and becomes the setpoint Offboard applies; an invalid one is rejected whole,
    /// counted, and never applied (it does not count as proof of life either).
    ///
    /// `ardupilot`: accepted only in GUIDED (ArduCopter ignores it elsewhere: counted in
    /// [`Autopilot::ignored_setpoints`], nothing changes); in GUIDED it ends a takeoff, and
    /// `GUID_TIMEOUT` runs from it.
    pub fn offboard_setpoint(&mut self, now_s: f64, target: &AttitudeTarget) -> Result<(), SetpointError> {
        let now = self.clock(now_s);
        if let Err(e) = target.validate() {
            self.rejected_setpoints = self.rejected_setpoints.saturating_add(1);
            return Err(e);
        }
        if self.stack == FlightStack::ArduPilot {
            if self.mode != FlightMode::Guided {
                self.ignored_setpoints = self.ignored_setpoints.saturating_add(1);
                return Ok(());
            }
            self.guided = GuidedState { takeoff: false, attitude: true };
        }
        let o = &mut self.offboard;
        o.received_s = Some(now);
        o.target = Some((*target, true));
        match target.attitude() {
            Some(q) => {
                o.attitude = Some(q);
                o.attitude_from_rates = false;
            }
            None => o.attitude_from_rates = true,
        }
        let max = self.body_rate_max_radps;
        o.body_rate_radps = target.body_rate().zip_map(&max, |r, m| r.max(-m).min(m));
        if let Some(t) = target.thrust_n(self.weight_n, self.params.hover_throttle, self.thrust_max_n) {
            o.thrust_n = Some(t);
        }
        Ok(())
    }

    /// How many offboard setpoints were rejected so far.
    pub fn rejected_setpoints(&self) -> u64 {
        self.rejected_setpoints
    }

    // ----- the tick -----

    /// Run the autopilot at `now_s` and command `vehicle`; call once per physics step,
    /// before `vehicle.step(dt)`.
    pub fn update(&mut self, now_s: f64, vehicle: &mut Vehicle) {
        let now = self.clock(now_s);
        let dt = self.last_update_s.map_or(0.0, |t| age(now, t).min(0.1));
        self.last_update_s = Some(now);
        if self.home_m.is_none() {
            self.home_m = Some(finite_or_zero(&vehicle.state.position_m));
        }
        if self.gains_dirty {
            vehicle.law.gains = self.params.attitude_gains;
            self.gains_dirty = false;
        }
        if self.stack_gains_revision != Some(self.params.revision()) {
            self.apply_stack_gains(vehicle);
            self.stack_gains_revision = Some(self.params.revision());
        }
        if self.armed {
            if !vehicle.on_ground {
                self.has_flown = true;
                self.landed_since_s = None;
            } else if self.landed_since_s.is_none() {
                self.landed_since_s = Some(now);
                if self.has_flown {
                    self.text(Severity::Info, "Landing detected");
                }
            }
            self.supervise(now, vehicle);
        }
        // A PX4 or ArduPilot vehicle applies an attitude target by its own stack's rules (PX4's
        // type_mask; ArduCopter GUIDED's, `GUID_OPTIONS` deciding whether the thrust is thrust
        // or a climb rate): in Offboard, and in GUIDED while the targets are fresh.
        let guided_target = self.mode == FlightMode::Guided
            && self.guided.attitude
            && self.stream_alive_for(now, self.params.guided_timeout_s);
        if self.armed
            && (self.mode == FlightMode::Offboard || guided_target)
            && vehicle.stack() != FlightStack::Quadform
        {
            return self.offboard_inner_command(vehicle);
        }
        let setpoint = if !self.armed {
            motors_off(vehicle)
        } else if self.mode == FlightMode::Offboard {
            self.offboard_command(dt, vehicle)
        } else if self.mode == FlightMode::Guided && self.guided.attitude {
            // GUIDED flies the attitude target, even from the ground (ArduCopter lifts off on
            // a target that climbs); timed out, it hovers level, or idles on the ground.
            if self.stream_alive_for(now, self.params.guided_timeout_s) {
                self.offboard_command(dt, vehicle)
            } else if vehicle.on_ground {
                self.position_command(vehicle)
            } else {
                self.level_hover(vehicle)
            }
        } else {
            self.position_command(vehicle)
        };
        vehicle.command(setpoint);
    }

    /// STATUSTEXTs since the last call, oldest first (each ≤ [`STATUS_TEXT_MAX_LEN`] bytes).
    pub fn take_status_texts(&mut self) -> Vec<(Severity, String)> {
        self.texts.drain(..).collect()
    }

    // ----- parameters -----

    /// PARAM_VALUE `param_count`.
    pub fn param_count(&self) -> usize {
        self.params.count()
    }

    /// Name and value of the parameter at `index` (stable order, see [`params`]).
    pub fn param_by_index(&self, index: usize) -> Option<(&str, ParamValue)> {
        self.params.value(index)
    }

    /// Index and value of the parameter called `name` (trailing NULs are ignored).
    pub fn param_by_name(&self, name: &str) -> Option<(usize, ParamValue)> {
        let i = self.params.find(name)?;
        self.params.value(i).map(|(_, v)| (i, v))
    }

    /// The PX4 inner loop's gains as the parameters say now (`px4` stack only); the vehicle
    /// flies them from the next [`Autopilot::update`] on.
    pub fn px4_gains(&self) -> Option<Px4Gains> {
        self.params.px4_gains()
    }

    /// The ArduCopter inner loop's gains as the parameters say now (`ardupilot` stack only);
    /// the vehicle flies them from the next [`Autopilot::update`] on.
    pub fn ardupilot_gains(&self) -> Option<ArduPilotGains> {
        self.params.ardupilot_gains()
    }

    /// Hand the parameters' gains to the vehicle's PX4 or ArduPilot inner loop (a PARAM_SET
    /// takes effect at once, as on PX4 and ArduPilot; the loop keeps its integrators and filter
    /// state). The loop rate (`IMU_GYRO_RATEMAX`, `SCHED_LOOP_RATE`) needs a reboot on both:
    /// the loop keeps the rate it was built with. A vehicle of another stack is left alone.
    fn apply_stack_gains(&self, vehicle: &mut Vehicle) {
        match &mut vehicle.inner {
            InnerLoop::Px4(l) => {
                if let Some(g) = self.params.px4_gains() {
                    l.set_gains(Px4Gains { imu_gyro_ratemax_hz: l.gains.imu_gyro_ratemax_hz, ..g });
                }
            }
            InnerLoop::ArduPilot(l) => {
                if let Some(g) = self.params.ardupilot_gains() {
                    l.set_gains(ArduPilotGains { sched_loop_rate_hz: l.gains.sched_loop_rate_hz, ..g });
                }
            }
            InnerLoop::Quadform => {}
        }
    }

    /// `ardupilot`: report `system_id` as `SYSID_THISMAV` (the node calls it at boot).
    pub fn set_system_id(&mut self, system_id: u8) {
        self.params.set_system_id(system_id);
    }

    /// PARAM_SET: set `name` to the number `value` (for an integer parameter, an integral
    /// value: decode PX4's byte-wise wire encoding first, see
    /// [`ParamValue::from_bytewise_f32`]). Returns the index and the new value for the
    /// PARAM_VALUE answer. Setting `QF_ATT_K3`/`QF_ATT_K4` retunes the vehicle's attitude law
    /// at the next [`Autopilot::update`]; on `px4` and `ardupilot` any gain of the inner loop
    /// (`MC_*`, `IMU_*`, `THR_MDL_FAC`; `ATC_*`, `MOT_*`, `INS_GYRO_FILTER`, `GUID_OPTIONS`, …)
    /// does the same ([`Params::px4_gains`], [`Params::ardupilot_gains`]).
    pub fn param_set(&mut self, name: &str, value: f32) -> Result<(usize, ParamValue), ParamError> {
        let i = self.params.find(name).ok_or(ParamError::Unknown)?;
        self.params.assign(i, value)?;
        if self.stack == FlightStack::Quadform && params::is_attitude_gain(i) {
            self.gains_dirty = true;
        }
        self.params.value(i).map(|(_, v)| (i, v)).ok_or(ParamError::Unknown)
    }

    // ----- internals -----

    /// Advance the clock to `now_s` if it is finite and later; return the clock.
    fn clock(&mut self, now_s: f64) -> f64 {
        if now_s.is_finite() && now_s > self.now_s {
            self.now_s = now_s;
        }
        self.now_s
    }

    fn stream_alive(&self, now: f64) -> bool {
        self.stream_alive_for(now, self.params.offboard_loss_timeout_s)
    }

    fn stream_alive_for(&self, now: f64, timeout_s: f64) -> bool {
        self.offboard.received_s.is_some_and(|t| age(now, t) < timeout_s)
    }

    /// GUIDED is climbing after NAV_TAKEOFF.
    fn guided_takeoff(&self) -> bool {
        self.mode == FlightMode::Guided && self.guided.takeoff
    }

    /// Refuse an arm request, in the stack's words.
    fn refuse_arming(&mut self, reason: &str) -> CommandOutcome {
        if self.stack == FlightStack::ArduPilot {
            self.text(Severity::Critical, format!("Arm: {reason}"));
            CommandOutcome::Failed
        } else {
            self.text(Severity::Critical, format!("Arming denied: {reason}"));
            CommandOutcome::TemporarilyRejected
        }
    }

    /// ArduCopter's NAV_TAKEOFF (`Mode::do_user_takeoff`).
    fn guided_takeoff_command(&mut self, altitude_m: Option<f64>, vehicle: &Vehicle) -> CommandOutcome {
        let Some(height) = altitude_m.filter(|h| h.is_finite() && *h > 0.0 && *h <= TAKEOFF_HEIGHT_MAX_M) else {
            self.text(Severity::Warning, "Takeoff: altitude out of range");
            return CommandOutcome::Failed;
        };
        if self.mode != FlightMode::Guided || !self.armed || !vehicle.on_ground {
            return CommandOutcome::Failed;
        }
        let p = finite_or_zero(&vehicle.state.position_m);
        let home_z = self.home_m.map_or(p.z, |h| h.z);
        self.takeoff_height_m = height;
        self.hold_point_m = Vector3::new(p.x, p.y, home_z - height);
        self.guided = GuidedState { takeoff: true, attitude: false };
        CommandOutcome::Accepted
    }

    /// Why arming is refused now, if it is (≤ 35 characters, after "Arming denied: ").
    fn arming_refusal(&self, now: f64, force: bool, vehicle: &Vehicle) -> Option<&'static str> {
        if self.stack == FlightStack::ArduPilot {
            if !ardupilot::allows_arming(self.mode) {
                return Some("Mode not armable");
            }
            if !force && !vehicle.on_ground {
                return Some("Vehicle is not landed");
            }
            return None;
        }
        match self.mode {
            FlightMode::Manual => return Some("manual control lost"),
            FlightMode::Land => return Some("not possible in Land mode"),
            FlightMode::Offboard if !self.stream_alive(now) => return Some("no offboard signal"),
            _ => {}
        }
        if !force && !vehicle.on_ground {
            return Some("not landed");
        }
        None
    }

    fn arm(&mut self, now: f64, vehicle: &Vehicle) {
        // PX4 and ArduCopter set home where they arm.
        self.home_m = Some(finite_or_zero(&vehicle.state.position_m));
        self.armed = true;
        self.armed_at_s = now;
        self.failsafe = None;
        self.has_flown = !vehicle.on_ground;
        self.landed_since_s = vehicle.on_ground.then_some(now);
        // Capture the hold point (or the takeoff goal) where the vehicle is now.
        self.enter(self.mode, vehicle);
    }

    fn disarm(&mut self, reason: &str) {
        self.armed = false;
        self.failsafe = None;
        self.landed_since_s = None;
        self.guided = GuidedState::default();
        if self.stack != FlightStack::ArduPilot {
            self.text(Severity::Info, format!("Disarmed by {reason}"));
        }
    }

    /// A mode change asked for by the user (a command): checks, ends any failsafe, enters.
    fn request_mode(&mut self, now: f64, mode: FlightMode, vehicle: &Vehicle) -> CommandOutcome {
        let refused = match mode {
            FlightMode::Offboard => !self.stream_alive(now),
            FlightMode::Manual => self.armed,
            _ => false,
        };
        if refused {
            if self.stack == FlightStack::ArduPilot {
                let name = ardupilot::mode_name(ardupilot::mode_number(mode));
                self.text(Severity::Warning, format!("Mode change to {name} failed: needs sticks"));
            } else {
                self.text(Severity::Critical, format!("Switching to {mode} is currently not available"));
            }
            return CommandOutcome::TemporarilyRejected;
        }
        if mode == self.mode && self.failsafe.is_none() && mode != FlightMode::Takeoff {
            return CommandOutcome::Accepted; // already there: keep the hold point
        }
        self.failsafe = None;
        self.enter(mode, vehicle);
        CommandOutcome::Accepted
    }

    /// Switch to `mode` and capture what it holds from the vehicle's state now.
    fn enter(&mut self, mode: FlightMode, vehicle: &Vehicle) {
        self.mode = mode;
        let s = &vehicle.state;
        let (_, _, yaw) = s.attitude.euler_angles();
        self.hold_yaw_rad = if yaw.is_finite() { yaw } else { 0.0 };
        let p = if s.position_m.iter().all(|v| v.is_finite()) { s.position_m } else { Vector3::zeros() };
        self.hold_point_m = match mode {
            FlightMode::Offboard => p,
            // The goal is fixed when the climb starts: at once if armed, else at arming.
            FlightMode::Takeoff => p - Vector3::new(0.0, 0.0, self.takeoff_height_m),
            _ => self.controller.braking_point(&p, &s.velocity_mps),
        };
        match mode {
            FlightMode::Return => self.return_phase = ReturnPhase::Climb,
            FlightMode::Guided => {
                // Old attitude targets do not carry into a new GUIDED.
                self.guided = GuidedState::default();
                self.offboard.received_s = None;
                self.offboard.target = None;
                self.offboard.inner = None;
            }
            _ => {}
        }
    }

    /// The height a return flies at: the return altitude above home, or higher if the vehicle
    /// is higher already (NED z, m).
    fn return_z(&self) -> f64 {
        let home_z = self.home_m.map_or(0.0, |h| h.z);
        (home_z - self.params.return_alt_m).min(self.hold_point_m.z)
    }

    /// Climb, cruise, loiter, descend: a return's progress.
    fn supervise_return(&mut self, now: f64, vehicle: &Vehicle) {
        let home = self.home_m.unwrap_or_else(Vector3::zeros);
        let p = finite_or_zero(&vehicle.state.position_m);
        let v = vehicle.state.velocity_mps;
        match self.return_phase {
            ReturnPhase::Climb => {
                let z = self.return_z();
                if p.z <= z + 0.1 {
                    self.hold_point_m.z = z;
                    self.return_phase = ReturnPhase::Cruise;
                }
            }
            ReturnPhase::Cruise => {
                let off = Vector3::new(p.x - home.x, p.y - home.y, 0.0);
                if off.norm() < RETURN_ACCEPTANCE_M && v.xy().norm() < 0.5 {
                    self.return_phase = ReturnPhase::Loiter(now);
                }
            }
            ReturnPhase::Loiter(since) => {
                if age(now, since) >= self.params.return_loiter_s {
                    self.hold_point_m = Vector3::new(home.x, home.y, self.hold_point_m.z);
                    self.return_phase = ReturnPhase::Descend;
                }
            }
            ReturnPhase::Descend => {}
        }
    }

    /// GUID_TIMEOUT passed without a new attitude target: level at the attitude target's
    /// heading, climb rate 0 (ArduCopter's `ModeGuided::angle_control_run`).
    fn level_hover(&self, vehicle: &Vehicle) -> AttitudeSetpoint {
        let (_, _, yaw) = vehicle.setpoint.attitude.euler_angles();
        let yaw = if yaw.is_finite() { yaw } else { self.hold_yaw_rad };
        let c = &self.controller;
        let vz = vehicle.state.velocity_mps.z;
        let vz = if vz.is_finite() { vz } else { 0.0 };
        let thrust = c.mass_kg * (STANDARD_GRAVITY_MPS2 + c.gains.vel_z_p_per_s * vz);
        let mut sp = c.hover(yaw);
        sp.thrust_n = thrust.max(0.0).min(c.thrust_max_n);
        sp
    }

    /// Offboard loss, failsafe progression, takeoff completion, auto-disarm (armed only).
    fn supervise(&mut self, now: f64, vehicle: &Vehicle) {
        if self.mode == FlightMode::Offboard && !self.stream_alive(now) {
            match self.stack {
                FlightStack::Px4 => self.px4_offboard_loss(now, vehicle),
                _ => match self.params.offboard_loss_action {
                    OffboardLossAction::HoldThenLand => {
                        self.failsafe = Some(Failsafe { since_s: now, phase: FailsafePhase::Hold(FlightMode::Land) });
                        self.enter(FlightMode::Hold, vehicle);
                        self.text(Severity::Critical, "Failsafe: offboard lost, holding");
                    }
                    OffboardLossAction::Land => {
                        self.failsafe = Some(Failsafe { since_s: now, phase: FailsafePhase::Acting });
                        self.enter(FlightMode::Land, vehicle);
                        self.text(Severity::Critical, "Failsafe: offboard lost, landing");
                    }
                },
            }
            if !self.armed {
                return;
            }
        }
        if self.stack == FlightStack::ArduPilot {
            self.gcs_failsafe_check(now, vehicle);
            if !self.armed {
                return;
            }
        }
        if let Some(fs) = self.failsafe {
            if let FailsafePhase::Hold(next) = fs.phase {
                if age(now, fs.since_s) >= self.params.failsafe_hold_s {
                    self.failsafe = Some(Failsafe { since_s: now, phase: FailsafePhase::Acting });
                    self.enter(next, vehicle);
                    self.text(Severity::Critical, format!("Failsafe: {}", failsafe_words(next)));
                }
            }
        }
        if self.mode == FlightMode::Takeoff
            && self.has_flown
            && (vehicle.state.position_m.z - self.hold_point_m.z).abs() < TAKEOFF_ACCEPTANCE_M
        {
            // Hold at the takeoff goal itself, not where the vehicle happens to be.
            self.mode = FlightMode::Hold;
        }
        if self.guided_takeoff()
            && self.has_flown
            && (vehicle.state.position_m.z - self.hold_point_m.z).abs() < TAKEOFF_ACCEPTANCE_M
        {
            // GUIDED holds at the takeoff goal, still GUIDED.
            self.guided.takeoff = false;
        }
        if self.mode == FlightMode::Return {
            self.supervise_return(now, vehicle);
        }
        if let Some(since) = self.landed_since_s {
            let landing_mode = matches!(self.mode, FlightMode::Land | FlightMode::Return);
            let (delay, reason) = if self.has_flown {
                if self.stack == FlightStack::ArduPilot && landing_mode {
                    (ardupilot::LAND_MODE_DISARM_S, "landing")
                } else {
                    (self.params.disarm_land_s, "landing")
                }
            } else {
                (self.params.disarm_preflight_s, "auto preflight disarming")
            };
            if delay > 0.0 && age(now, since.max(self.armed_at_s)) >= delay {
                self.disarm(reason);
            }
        }
    }

    fn offboard_command(&mut self, dt: f64, vehicle: &Vehicle) -> AttitudeSetpoint {
        let o = &mut self.offboard;
        let mut attitude = o.attitude.unwrap_or(vehicle.setpoint.attitude);
        if o.attitude_from_rates {
            attitude = offboard::integrate_body_rate(&attitude, &o.body_rate_radps, dt);
            o.attitude = Some(attitude);
        }
        let thrust_n = o.thrust_n.unwrap_or(self.weight_n.min(self.thrust_max_n));
        AttitudeSetpoint { attitude, body_rate_radps: o.body_rate_radps, thrust_n }
    }

    /// Offboard on a PX4 or ArduPilot stack: the latest setpoint as that stack applies its
    /// type_mask; one the stack ignores or stops on leaves the vehicle tracking what it did.
    fn offboard_inner_command(&mut self, vehicle: &mut Vehicle) {
        let o = &mut self.offboard;
        let mut fresh = false;
        if let Some((target, true)) = o.target {
            o.target = Some((target, false));
            if let TargetEffect::Track(c) = vehicle.command_from_target(&target, self.params.hover_throttle) {
                o.inner = Some(c);
                fresh = true;
            }
        }
        if let Some(c) = o.inner {
            if fresh || vehicle.inner_command != c {
                vehicle.command_inner(c);
            }
        }
    }

    fn position_command(&self, vehicle: &Vehicle) -> AttitudeSetpoint {
        let climbing = self.mode == FlightMode::Takeoff || self.guided_takeoff();
        let idle_on_ground = vehicle.on_ground && !climbing;
        if idle_on_ground {
            return idle(self.hold_yaw_rad);
        }
        let home = self.home_m.unwrap_or_else(Vector3::zeros);
        let target = match self.mode {
            FlightMode::Land => {
                PositionTarget::descend(self.hold_point_m, self.params.land_speed_mps, self.hold_yaw_rad)
            }
            FlightMode::Takeoff | FlightMode::Guided if climbing => PositionTarget {
                climb_speed_max_mps: self.params.takeoff_speed_mps,
                ..PositionTarget::hold(self.hold_point_m, self.hold_yaw_rad)
            },
            FlightMode::Return => match self.return_phase {
                ReturnPhase::Climb => PositionTarget::hold(
                    Vector3::new(self.hold_point_m.x, self.hold_point_m.y, self.return_z()),
                    self.hold_yaw_rad,
                ),
                ReturnPhase::Cruise | ReturnPhase::Loiter(_) => {
                    PositionTarget::hold(Vector3::new(home.x, home.y, self.hold_point_m.z), self.hold_yaw_rad)
                }
                ReturnPhase::Descend => {
                    PositionTarget::descend(self.hold_point_m, self.params.land_speed_mps, self.hold_yaw_rad)
                }
            },
            _ => PositionTarget::hold(self.hold_point_m, self.hold_yaw_rad),
        };
        self.controller.setpoint(&vehicle.state, &target)
    }

    /// PX4's offboard loss (commander failsafe, `COM_OBL_RC_ACT`): the fallback, after
    /// `COM_FAIL_ACT_T` in Hold for Return, Land and Hold; at once for Position and Altitude;
    /// Terminate and Disarm stop the motors.
    fn px4_offboard_loss(&mut self, now: f64, vehicle: &Vehicle) {
        let action = self.params.offboard_fallback;
        match action.mode() {
            None => {
                self.text(Severity::Critical, "Failsafe: offboard lost, motors off");
                self.disarm(if action == OffboardFallback::Terminate { "flight termination" } else { "failsafe" });
            }
            Some(mode) if action.delayed() && self.params.failsafe_hold_s > 0.0 => {
                self.failsafe = Some(Failsafe { since_s: now, phase: FailsafePhase::Hold(mode) });
                self.enter(FlightMode::Hold, vehicle);
                self.text(Severity::Critical, "Failsafe: offboard lost, holding");
            }
            Some(mode) => {
                self.failsafe = Some(Failsafe { since_s: now, phase: FailsafePhase::Acting });
                self.enter(mode, vehicle);
                self.text(Severity::Critical, format!("Failsafe: offboard lost, {}", failsafe_words(mode)));
            }
        }
    }

    /// ArduCopter's GCS failsafe (`failsafe_gcs_check`): only once a GCS has been heard, only
    /// armed; on the ground it disarms, in the air it switches to `FS_GCS_ENABLE`'s mode.
    fn gcs_failsafe_check(&mut self, now: f64, vehicle: &Vehicle) {
        let Some(mode) = self.params.gcs_failsafe.mode() else { return };
        let Some(seen) = self.gcs_seen_s else { return };
        if self.gcs_lost || age(now, seen) < self.params.gcs_failsafe_timeout_s {
            return;
        }
        self.gcs_lost = true;
        self.text(Severity::Critical, "GCS Failsafe");
        if vehicle.on_ground {
            self.disarm("GCS failsafe");
            return;
        }
        self.failsafe = Some(Failsafe { since_s: now, phase: FailsafePhase::Acting });
        if self.mode != mode {
            self.enter(mode, vehicle);
        }
    }

    fn text(&mut self, severity: Severity, text: impl Into<String>) {
        let text = truncate_text(text.into());
        if self.texts.len() >= STATUS_TEXT_QUEUE_MAX {
            self.texts.pop_front();
        }
        self.texts.push_back((severity, text));
    }
}

/// `text` cut to [`STATUS_TEXT_MAX_LEN`] bytes, on a character boundary.
pub(crate) fn truncate_text(mut text: String) -> String {
    if text.len() > STATUS_TEXT_MAX_LEN {
        let mut end = STATUS_TEXT_MAX_LEN;
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        text.truncate(end);
    }
    text
}

/// What a failsafe does in `mode`, for its STATUSTEXT.
fn failsafe_words(mode: FlightMode) -> &'static str {
    match mode {
        FlightMode::Land => "landing",
        FlightMode::Return => "returning",
        FlightMode::Hold | FlightMode::Brake => "holding",
        _ => "position mode",
    }
}

/// `p` if every component is finite, else the origin.
fn finite_or_zero(p: &Vector3<f64>) -> Vector3<f64> {
    if p.iter().all(|v| v.is_finite()) {
        *p
    } else {
        Vector3::zeros()
    }
}

/// `now − then`, never negative, +∞ when undefined (both −∞ before the first finite time).
fn age(now: f64, then: f64) -> f64 {
    let a = now - then;
    if a.is_nan() {
        f64::INFINITY
    } else {
        a.max(0.0)
    }
}

/// Motors off: no thrust, and no attitude error for the law to correct.
fn motors_off(vehicle: &Vehicle) -> AttitudeSetpoint {
    let attitude = if vehicle.state.attitude.coords.iter().all(|v| v.is_finite()) {
        vehicle.state.attitude
    } else {
        UnitQuaternion::identity()
    };
    AttitudeSetpoint { attitude, body_rate_radps: Vector3::zeros(), thrust_n: 0.0 }
}

/// Motors idling on the ground: level at `yaw_rad`, no thrust.
fn idle(yaw_rad: f64) -> AttitudeSetpoint {
    AttitudeSetpoint {
        attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad),
        body_rate_radps: Vector3::zeros(),
        thrust_n: 0.0,
    }
}
