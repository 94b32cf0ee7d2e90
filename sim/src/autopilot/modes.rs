//! The vocabulary the autopilot shares with the outside world: flight modes and their PX4
//! encoding, arming/landed/system states, STATUSTEXT severities and command outcomes.
//!
//! These are plain enums with the MAVLink numbers attached as methods, so that the MAVLink
//! shell can put them on the wire without this crate depending on a MAVLink crate, and so that
//! the PX4 encoding (which ground stations and MAVSDK decode) is written down exactly once.
//!
//! The encoding follows PX4's `get_mavlink_navigation_mode()` (src/modules/mavlink/streams/
//! HEARTBEAT.hpp, mavlink_messages.cpp in older trees):
//! - `custom_mode = main << 16 | sub << 24`;
//! - `base_mode` always has `CUSTOM_MODE_ENABLED`, plus `SAFETY_ARMED` when armed, plus the
//!   legacy flags PX4 sets per mode: Manual → `MANUAL_INPUT | STABILIZE` (rotary wing),
//!   Position → `MANUAL_INPUT | STABILIZE | GUIDED`, every AUTO sub-mode and Offboard →
//!   `AUTO | STABILIZE | GUIDED` (0x1C, which old pymavlink needs to decode OFFBOARD).

use std::fmt;

/// PX4's custom-mode numbers (`px4_custom_mode.h`).
pub mod px4 {
    /// Main mode MANUAL.
    pub const MAIN_MANUAL: u8 = 1;
    /// Main mode ALTCTL (Altitude).
    pub const MAIN_ALTCTL: u8 = 2;
    /// Main mode POSCTL (Position).
    pub const MAIN_POSCTL: u8 = 3;
    /// Main mode AUTO (its sub-mode says which).
    pub const MAIN_AUTO: u8 = 4;
    /// Main mode ACRO.
    pub const MAIN_ACRO: u8 = 5;
    /// Main mode OFFBOARD.
    pub const MAIN_OFFBOARD: u8 = 6;
    /// Main mode STABILIZED.
    pub const MAIN_STABILIZED: u8 = 7;
    /// AUTO sub-mode READY.
    pub const SUB_AUTO_READY: u8 = 1;
    /// AUTO sub-mode TAKEOFF.
    pub const SUB_AUTO_TAKEOFF: u8 = 2;
    /// AUTO sub-mode LOITER (Hold).
    pub const SUB_AUTO_LOITER: u8 = 3;
    /// AUTO sub-mode MISSION.
    pub const SUB_AUTO_MISSION: u8 = 4;
    /// AUTO sub-mode RTL (Return).
    pub const SUB_AUTO_RTL: u8 = 5;
    /// AUTO sub-mode LAND.
    pub const SUB_AUTO_LAND: u8 = 6;

    /// The HEARTBEAT `custom_mode` of a main and sub mode.
    pub const fn custom_mode(main: u8, sub: u8) -> u32 {
        ((main as u32) << 16) | ((sub as u32) << 24)
    }
}

/// MAVLink `MAV_MODE_FLAG` bits.
pub mod mode_flag {
    /// `MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`.
    pub const CUSTOM_MODE_ENABLED: u8 = 1;
    /// `MAV_MODE_FLAG_TEST_ENABLED`.
    pub const TEST_ENABLED: u8 = 2;
    /// `MAV_MODE_FLAG_AUTO_ENABLED`.
    pub const AUTO_ENABLED: u8 = 4;
    /// `MAV_MODE_FLAG_GUIDED_ENABLED`.
    pub const GUIDED_ENABLED: u8 = 8;
    /// `MAV_MODE_FLAG_STABILIZE_ENABLED`.
    pub const STABILIZE_ENABLED: u8 = 16;
    /// `MAV_MODE_FLAG_HIL_ENABLED`.
    pub const HIL_ENABLED: u8 = 32;
    /// `MAV_MODE_FLAG_MANUAL_INPUT_ENABLED`.
    pub const MANUAL_INPUT_ENABLED: u8 = 64;
    /// `MAV_MODE_FLAG_SAFETY_ARMED`.
    pub const SAFETY_ARMED: u8 = 128;
    /// The flags PX4 sets for every AUTO sub-mode and for OFFBOARD (0x1C).
    pub const AUTO_MODE_FLAGS: u8 = AUTO_ENABLED | STABILIZE_ENABLED | GUIDED_ENABLED;
}

/// The flight modes this vehicle implements.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FlightMode {
    /// PX4 MANUAL. Needs stick input, which this vehicle never has: it can be selected while
    /// disarmed, but arming in it is denied and it cannot be entered while armed.
    Manual,
    /// PX4 POSCTL with the (virtual) sticks centred: holds position and heading. The mode
    /// PX4 boots in, and so does this autopilot.
    Position,
    /// PX4 AUTO.LOITER: holds position and heading.
    Hold,
    /// PX4 OFFBOARD: tracks the latest `SET_ATTITUDE_TARGET`.
    Offboard,
    /// PX4 AUTO.TAKEOFF: climbs `MIS_TAKEOFF_ALT` (or the commanded height), then Hold.
    Takeoff,
    /// PX4 AUTO.LAND: descends at `MPC_LAND_SPEED` where it is, then auto-disarms.
    Land,
    /// PX4 AUTO.RTL, ArduCopter RTL: climbs to the return altitude, flies home, waits, lands.
    /// Not offered by the `quadform` stack (its DO_SET_MODE answers AUTO.RTL Unsupported).
    Return,
    /// ArduCopter GUIDED: holds position; takes off on NAV_TAKEOFF; flies SET_ATTITUDE_TARGET
    /// while targets come, level hover after `GUID_TIMEOUT`. Only the `ardupilot` stack has it.
    Guided,
    /// ArduCopter BRAKE: stops and holds. Only the `ardupilot` stack has it.
    Brake,
}

impl FlightMode {
    /// Every mode, in a fixed order.
    pub const ALL: [FlightMode; 6] = [
        FlightMode::Manual,
        FlightMode::Position,
        FlightMode::Hold,
        FlightMode::Offboard,
        FlightMode::Takeoff,
        FlightMode::Land,
    ];

    /// Every mode any stack flies, in a fixed order.
    pub const EVERY: [FlightMode; 9] = [
        FlightMode::Manual,
        FlightMode::Position,
        FlightMode::Hold,
        FlightMode::Offboard,
        FlightMode::Takeoff,
        FlightMode::Land,
        FlightMode::Return,
        FlightMode::Guided,
        FlightMode::Brake,
    ];

    /// PX4's `(main, sub)` custom mode numbers for this mode (Guided and Brake are not PX4's and
    /// never entered on a PX4-dialect stack; they encode as Hold).
    pub const fn px4_main_sub(self) -> (u8, u8) {
        match self {
            FlightMode::Manual => (px4::MAIN_MANUAL, 0),
            FlightMode::Position => (px4::MAIN_POSCTL, 0),
            FlightMode::Hold => (px4::MAIN_AUTO, px4::SUB_AUTO_LOITER),
            FlightMode::Offboard => (px4::MAIN_OFFBOARD, 0),
            FlightMode::Takeoff => (px4::MAIN_AUTO, px4::SUB_AUTO_TAKEOFF),
            FlightMode::Land => (px4::MAIN_AUTO, px4::SUB_AUTO_LAND),
            FlightMode::Return => (px4::MAIN_AUTO, px4::SUB_AUTO_RTL),
            FlightMode::Guided | FlightMode::Brake => (px4::MAIN_AUTO, px4::SUB_AUTO_LOITER),
        }
    }

    /// The HEARTBEAT `custom_mode` PX4 sends in this mode (e.g. Offboard = 0x0006_0000).
    pub const fn px4_custom_mode(self) -> u32 {
        let (main, sub) = self.px4_main_sub();
        px4::custom_mode(main, sub)
    }

    /// The HEARTBEAT `base_mode` flags of this mode, without `SAFETY_ARMED`.
    pub const fn base_mode_flags(self) -> u8 {
        use mode_flag::*;
        CUSTOM_MODE_ENABLED
            | match self {
                FlightMode::Manual => MANUAL_INPUT_ENABLED | STABILIZE_ENABLED,
                FlightMode::Position => MANUAL_INPUT_ENABLED | STABILIZE_ENABLED | GUIDED_ENABLED,
                FlightMode::Hold
                | FlightMode::Offboard
                | FlightMode::Takeoff
                | FlightMode::Land
                | FlightMode::Return
                | FlightMode::Guided
                | FlightMode::Brake => AUTO_MODE_FLAGS,
            }
    }

    /// The mode a `MAV_CMD_DO_SET_MODE` asks for, if this vehicle implements it.
    ///
    /// With `CUSTOM_MODE_ENABLED` in `base_mode` the PX4 main/sub numbers decide (OFFBOARD's
    /// sub mode is ignored, as PX4 ignores it; POSCTL needs sub 0, the ORBIT sub-mode is not
    /// implemented). Without it the legacy flags decide as in PX4's commander: `MANUAL_INPUT`
    /// with `GUIDED` → Position, `MANUAL_INPUT` alone → Manual. `None` for anything else:
    /// ALTCTL, ACRO, STABILIZED, AUTO.READY/MISSION/RTL/…, and numbers PX4 does not know.
    pub fn from_px4(base_mode: u8, main: u8, sub: u8) -> Option<FlightMode> {
        if base_mode & mode_flag::CUSTOM_MODE_ENABLED == 0 {
            return if base_mode & mode_flag::AUTO_ENABLED != 0 {
                None // PX4: AUTO.MISSION
            } else if base_mode & mode_flag::MANUAL_INPUT_ENABLED != 0 {
                if base_mode & mode_flag::GUIDED_ENABLED != 0 {
                    Some(FlightMode::Position)
                } else if base_mode & mode_flag::STABILIZE_ENABLED != 0 {
                    None // PX4: STABILIZED
                } else {
                    Some(FlightMode::Manual)
                }
            } else {
                None
            };
        }
        match (main, sub) {
            (px4::MAIN_MANUAL, _) => Some(FlightMode::Manual),
            (px4::MAIN_POSCTL, 0) => Some(FlightMode::Position),
            (px4::MAIN_OFFBOARD, _) => Some(FlightMode::Offboard),
            (px4::MAIN_AUTO, px4::SUB_AUTO_LOITER) => Some(FlightMode::Hold),
            (px4::MAIN_AUTO, px4::SUB_AUTO_TAKEOFF) => Some(FlightMode::Takeoff),
            (px4::MAIN_AUTO, px4::SUB_AUTO_LAND) => Some(FlightMode::Land),
            _ => None,
        }
    }

    /// The name PX4 and QGroundControl show for this mode.
    pub const fn name(self) -> &'static str {
        match self {
            FlightMode::Manual => "Manual",
            FlightMode::Position => "Position",
            FlightMode::Hold => "Hold",
            FlightMode::Offboard => "Offboard",
            FlightMode::Takeoff => "Takeoff",
            FlightMode::Land => "Land",
            FlightMode::Return => "Return",
            FlightMode::Guided => "Guided",
            FlightMode::Brake => "Brake",
        }
    }

    /// True for the modes flown by the onboard position controller.
    pub const fn is_position_controlled(self) -> bool {
        !matches!(self, FlightMode::Offboard)
    }
}

impl fmt::Display for FlightMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// HEARTBEAT `system_status`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SystemStatus {
    /// Disarmed (`MAV_STATE_STANDBY`).
    Standby,
    /// Armed (`MAV_STATE_ACTIVE`).
    Active,
    /// Armed and in a failsafe (`MAV_STATE_CRITICAL`).
    Critical,
}

impl SystemStatus {
    /// The `MAV_STATE` number.
    pub const fn mav_state(self) -> u8 {
        match self {
            SystemStatus::Standby => 3,
            SystemStatus::Active => 4,
            SystemStatus::Critical => 5,
        }
    }
}

/// EXTENDED_SYS_STATE `landed_state`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LandedState {
    /// Resting on the ground (`MAV_LANDED_STATE_ON_GROUND`).
    OnGround,
    /// Climbing in Takeoff (`MAV_LANDED_STATE_TAKEOFF`).
    Takeoff,
    /// Flying (`MAV_LANDED_STATE_IN_AIR`).
    InAir,
    /// Descending in Land (`MAV_LANDED_STATE_LANDING`).
    Landing,
}

impl LandedState {
    /// The `MAV_LANDED_STATE` number.
    pub const fn mav_landed_state(self) -> u8 {
        match self {
            LandedState::OnGround => 1,
            LandedState::InAir => 2,
            LandedState::Takeoff => 3,
            LandedState::Landing => 4,
        }
    }
}

/// STATUSTEXT severity, in MAVLink order (`MAV_SEVERITY` 0 … 7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Severity {
    /// `MAV_SEVERITY_EMERGENCY` (0).
    Emergency,
    /// `MAV_SEVERITY_ALERT` (1).
    Alert,
    /// `MAV_SEVERITY_CRITICAL` (2): PX4's `mavlink_log_critical`.
    Critical,
    /// `MAV_SEVERITY_ERROR` (3).
    Error,
    /// `MAV_SEVERITY_WARNING` (4).
    Warning,
    /// `MAV_SEVERITY_NOTICE` (5).
    Notice,
    /// `MAV_SEVERITY_INFO` (6): PX4's `mavlink_log_info`.
    Info,
    /// `MAV_SEVERITY_DEBUG` (7).
    Debug,
}

impl Severity {
    /// The `MAV_SEVERITY` number.
    pub const fn mav_severity(self) -> u8 {
        self as u8
    }
}

/// The result of a command, as `COMMAND_ACK.result` reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CommandOutcome {
    /// `MAV_RESULT_ACCEPTED` (0).
    Accepted,
    /// `MAV_RESULT_TEMPORARILY_REJECTED` (1): valid, but not now (PX4's answer to a denied
    /// arming or mode change).
    TemporarilyRejected,
    /// `MAV_RESULT_DENIED` (2): invalid parameters.
    Denied,
    /// `MAV_RESULT_UNSUPPORTED` (3): this vehicle does not implement it.
    Unsupported,
    /// `MAV_RESULT_FAILED` (4).
    Failed,
}

impl CommandOutcome {
    /// The `MAV_RESULT` number.
    pub const fn mav_result(self) -> u8 {
        match self {
            CommandOutcome::Accepted => 0,
            CommandOutcome::TemporarilyRejected => 1,
            CommandOutcome::Denied => 2,
            CommandOutcome::Unsupported => 3,
            CommandOutcome::Failed => 4,
        }
    }
}

/// The three HEARTBEAT fields that carry the vehicle's state (the shell adds
/// `type = MAV_TYPE_QUADROTOR`, `autopilot = MAV_AUTOPILOT_PX4`, `mavlink_version = 3`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Heartbeat {
    /// `MAV_MODE_FLAG` bits.
    pub base_mode: u8,
    /// PX4 custom mode (`main << 16 | sub << 24`).
    pub custom_mode: u32,
    /// Standby / Active / Critical.
    pub system_status: SystemStatus,
}

impl Heartbeat {
    /// The heartbeat of a vehicle in `mode`, armed or not, in failsafe or not (PX4 encoding).
    pub const fn of(mode: FlightMode, armed: bool, failsafe: bool) -> Self {
        let base_mode = mode.base_mode_flags() | if armed { mode_flag::SAFETY_ARMED } else { 0 };
        Self { base_mode, custom_mode: mode.px4_custom_mode(), system_status: Self::status(armed, failsafe) }
    }

    /// The heartbeat in the dialect of `stack`: PX4's for `quadform` and `px4`, ArduCopter's
    /// (mode number, [`super::ardupilot::base_mode_flags`]) for `ardupilot`.
    pub const fn of_stack(stack: crate::stack::FlightStack, mode: FlightMode, armed: bool, failsafe: bool) -> Self {
        match stack {
            crate::stack::FlightStack::ArduPilot => {
                let base_mode =
                    super::ardupilot::base_mode_flags(mode, armed) | if armed { mode_flag::SAFETY_ARMED } else { 0 };
                Self {
                    base_mode,
                    custom_mode: super::ardupilot::mode_number(mode),
                    system_status: Self::status(armed, failsafe),
                }
            }
            _ => Self::of(mode, armed, failsafe),
        }
    }

    const fn status(armed: bool, failsafe: bool) -> SystemStatus {
        match (armed, failsafe) {
            (false, _) => SystemStatus::Standby,
            (true, false) => SystemStatus::Active,
            (true, true) => SystemStatus::Critical,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn custom_modes_are_px4s() {
        assert_eq!(FlightMode::Manual.px4_custom_mode(), 0x0001_0000);
        assert_eq!(FlightMode::Position.px4_custom_mode(), 0x0003_0000);
        assert_eq!(FlightMode::Offboard.px4_custom_mode(), 0x0006_0000);
        assert_eq!(FlightMode::Takeoff.px4_custom_mode(), 0x0204_0000);
        assert_eq!(FlightMode::Hold.px4_custom_mode(), 0x0304_0000);
        assert_eq!(FlightMode::Land.px4_custom_mode(), 0x0604_0000);
    }

    #[test]
    fn base_mode_flags_are_px4s() {
        assert_eq!(FlightMode::Manual.base_mode_flags(), 1 | 64 | 16);
        assert_eq!(FlightMode::Position.base_mode_flags(), 1 | 64 | 16 | 8);
        for m in [FlightMode::Hold, FlightMode::Offboard, FlightMode::Takeoff, FlightMode::Land] {
            assert_eq!(m.base_mode_flags(), 0x1D, "{m}");
        }
        let hb = Heartbeat::of(FlightMode::Offboard, true, false);
        assert_eq!(hb.base_mode, 0x9D);
        assert_eq!(hb.system_status, SystemStatus::Active);
        assert_eq!(Heartbeat::of(FlightMode::Hold, false, true).system_status, SystemStatus::Standby);
        assert_eq!(Heartbeat::of(FlightMode::Hold, true, true).system_status, SystemStatus::Critical);
    }

    #[test]
    fn every_mode_decodes_from_its_own_encoding() {
        for m in FlightMode::ALL {
            let (main, sub) = m.px4_main_sub();
            assert_eq!(FlightMode::from_px4(m.base_mode_flags(), main, sub), Some(m));
        }
        // What MAVSDK sends to start offboard.
        assert_eq!(FlightMode::from_px4(1, 6, 0), Some(FlightMode::Offboard));
        // Known to PX4 but not implemented here, and unknown numbers.
        for (main, sub) in [(2, 0), (5, 0), (7, 0), (4, 0), (4, 1), (4, 4), (4, 5), (4, 9), (3, 1), (0, 0), (9, 0)] {
            assert_eq!(FlightMode::from_px4(1, main, sub), None, "{main}/{sub}");
        }
        // Legacy base-mode-only requests.
        assert_eq!(FlightMode::from_px4(64 | 8, 0, 0), Some(FlightMode::Position));
        assert_eq!(FlightMode::from_px4(64, 0, 0), Some(FlightMode::Manual));
        assert_eq!(FlightMode::from_px4(4, 0, 0), None);
        assert_eq!(FlightMode::from_px4(0, 6, 0), None);
    }

    #[test]
    fn mavlink_numbers() {
        assert_eq!(Severity::Emergency.mav_severity(), 0);
        assert_eq!(Severity::Critical.mav_severity(), 2);
        assert_eq!(Severity::Debug.mav_severity(), 7);
        assert_eq!(CommandOutcome::TemporarilyRejected.mav_result(), 1);
        assert_eq!(CommandOutcome::Unsupported.mav_result(), 3);
        assert_eq!(SystemStatus::Critical.mav_state(), 5);
        assert_eq!(LandedState::Takeoff.mav_landed_state(), 3);
    }
}
