//! PX4's numbers: its custom modes (main mode in bits 16–23 of a heartbeat's `custom_mode`, sub
//! mode in bits 24–31), the DO_SET_MODE parameters that ask for them, and the parameters the
//! commander reads and writes on a PX4 vehicle.
//!
//! Kept here, and only here, the way MAVSDK keeps `px4_custom_mode.h`: the sequence asks for
//! "offboard" or "hold" through [`super::Dialect`] and never sees a number. The values are PX4's
//! (src/modules/commander/px4_custom_mode.h, mavlink_parameters.cpp; QGroundControl's
//! PX4FirmwarePlugin names the modes the same way).

use mavlink::dialects::common::MavModeFlag;

use super::{Mode, ModeClass};

/// Main mode MANUAL.
pub const MAIN_MANUAL: u32 = 1;
/// Main mode ALTCTL (Altitude).
pub const MAIN_ALTCTL: u32 = 2;
/// Main mode POSCTL (Position): also PX4's default offboard-loss fallback (`COM_OBL_RC_ACT` 0).
pub const MAIN_POSCTL: u32 = 3;
/// Main mode AUTO (its sub mode says which).
pub const MAIN_AUTO: u32 = 4;
/// Main mode ACRO.
pub const MAIN_ACRO: u32 = 5;
/// Main mode OFFBOARD.
pub const MAIN_OFFBOARD: u32 = 6;
/// Main mode STABILIZED.
pub const MAIN_STABILIZED: u32 = 7;
/// Main mode RATTITUDE (older PX4).
pub const MAIN_RATTITUDE: u32 = 8;

/// AUTO sub mode TAKEOFF.
pub const AUTO_TAKEOFF: u32 = 2;
/// AUTO sub mode LOITER (Hold).
pub const AUTO_LOITER: u32 = 3;
/// AUTO sub mode MISSION.
pub const AUTO_MISSION: u32 = 4;
/// AUTO sub mode RTL.
pub const AUTO_RTL: u32 = 5;
/// AUTO sub mode LAND.
pub const AUTO_LAND: u32 = 6;

/// A heartbeat's `custom_mode` for main mode `main`, sub mode `sub`.
pub const fn custom_mode(main: u32, sub: u32) -> u32 {
    (main << 16) | (sub << 24)
}

/// DO_SET_MODE to OFFBOARD: base mode CUSTOM, main mode 6.
pub const OFFBOARD: [f32; 7] = [1.0, MAIN_OFFBOARD as f32, 0.0, 0.0, 0.0, 0.0, 0.0];
/// DO_SET_MODE to AUTO.LOITER (Hold): base mode CUSTOM, main mode 4, sub mode 3.
pub const HOLD: [f32; 7] = [1.0, MAIN_AUTO as f32, AUTO_LOITER as f32, 0.0, 0.0, 0.0, 0.0];
/// DO_SET_MODE to AUTO.LAND (NAV_LAND is what the sequence sends; this is the mode it ends in).
pub const LAND: [f32; 7] = [1.0, MAIN_AUTO as f32, AUTO_LAND as f32, 0.0, 0.0, 0.0, 0.0];

/// The hover throttle: a tuning value of PX4's own position controller (default 0.5), not a
/// measurement.
pub const HOVER_PARAM: &str = "MPC_THR_HOVER";
/// The offboard-loss timeout, s: the mission's `[limits] offboard_loss_timeout_s` is written here.
pub const LOSS_TIMEOUT_PARAM: &str = "COM_OF_LOSS_T";
/// What PX4 does after the offboard loss (read for the log: which fallback to expect).
pub const LOSS_ACTION_PARAM: &str = "COM_OBL_RC_ACT";

/// What `COM_OBL_RC_ACT` = `value` makes PX4 do when the offboard stream is lost.
pub fn loss_action_name(value: f32) -> &'static str {
    match value.round() as i64 {
        0 => "Position",
        1 => "Altitude",
        2 => "Stabilized",
        3 => "Return",
        4 => "Land",
        5 => "Hold",
        6 => "Terminate",
        7 => "Disarm",
        _ => "unknown",
    }
}

/// A heartbeat's mode, named as PX4 and QGroundControl name it, and what it means for the
/// commander. Without CUSTOM_MODE_ENABLED the custom mode means nothing.
pub fn mode(base_mode: MavModeFlag, custom_mode: u32) -> Mode {
    use ModeClass::*;
    if !base_mode.contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) {
        return Mode { name: "-", class: Unknown };
    }
    let main = (custom_mode >> 16) & 0xff;
    let sub = (custom_mode >> 24) & 0xff;
    let (name, class) = match (main, sub) {
        (MAIN_MANUAL, _) => ("MANUAL", Pilot),
        (MAIN_ALTCTL, _) => ("ALTCTL", Pilot),
        // Position: PX4's offboard-loss fallback by default (COM_OBL_RC_ACT 0), the vehicle
        // holding where it is with the sticks centred. Read as a hold, not as a pilot.
        (MAIN_POSCTL, 0) => ("POSCTL", Holding),
        (MAIN_POSCTL, 1) => ("ORBIT", Auto),
        (MAIN_AUTO, 1) => ("READY", Auto),
        (MAIN_AUTO, AUTO_TAKEOFF) => ("TAKEOFF", Auto),
        (MAIN_AUTO, AUTO_LOITER) => ("HOLD", Holding),
        (MAIN_AUTO, AUTO_MISSION) => ("MISSION", Auto),
        (MAIN_AUTO, AUTO_RTL) => ("RTL", Landing),
        (MAIN_AUTO, AUTO_LAND) => ("LAND", Landing),
        (MAIN_AUTO, 8) => ("FOLLOW", Auto),
        (MAIN_AUTO, 9) => ("PRECLAND", Landing),
        (MAIN_ACRO, _) => ("ACRO", Pilot),
        (MAIN_OFFBOARD, _) => ("OFFBOARD", Ours),
        (MAIN_STABILIZED, _) => ("STABILIZED", Pilot),
        (MAIN_RATTITUDE, _) => ("RATTITUDE", Pilot),
        _ => ("", Unknown),
    };
    Mode { name, class }
}

/// The name PX4 and QGroundControl give a heartbeat's mode; an unknown one as `main.sub`.
pub fn mode_name(base_mode: MavModeFlag, custom_mode: u32) -> String {
    let m = mode(base_mode, custom_mode);
    if m.name.is_empty() {
        format!("{}.{}", (custom_mode >> 16) & 0xff, (custom_mode >> 24) & 0xff)
    } else {
        m.name.to_string()
    }
}
