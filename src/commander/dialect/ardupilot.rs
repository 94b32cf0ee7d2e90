//! ArduCopter's numbers: its flight modes (a heartbeat's `custom_mode` is the mode number
//! itself), the DO_SET_MODE parameters that ask for them, and the parameters the commander
//! reads and writes on an ArduPilot vehicle.
//!
//! Kept here, and only here, the way MAVSDK keeps `ardupilot_custom_mode.h` beside PX4's: the
//! sequence asks for "offboard" (GUIDED) or "hold" (BRAKE) through [`super::Dialect`]. Values from
//! ArduCopter's mode.h (`Mode::Number`) and its parameter docs (GUID_OPTIONS, GUID_TIMEOUT,
//! FS_GCS_ENABLE, FS_GCS_TIMEOUT, MOT_THST_HOVER).

use mavlink::dialects::common::MavModeFlag;

use super::{Mode, ModeClass};

/// STABILIZE.
pub const STABILIZE: u32 = 0;
/// ACRO.
pub const ACRO: u32 = 1;
/// ALT_HOLD.
pub const ALT_HOLD: u32 = 2;
/// AUTO.
pub const AUTO: u32 = 3;
/// GUIDED: the mode a companion or ground station flies the vehicle in.
pub const GUIDED: u32 = 4;
/// LOITER.
pub const LOITER: u32 = 5;
/// RTL.
pub const RTL: u32 = 6;
/// CIRCLE.
pub const CIRCLE: u32 = 7;
/// LAND.
pub const LAND: u32 = 9;
/// DRIFT.
pub const DRIFT: u32 = 11;
/// SPORT.
pub const SPORT: u32 = 13;
/// FLIP.
pub const FLIP: u32 = 14;
/// AUTOTUNE.
pub const AUTOTUNE: u32 = 15;
/// POSHOLD: a pilot's position hold (the sticks fly it).
pub const POSHOLD: u32 = 16;
/// BRAKE: stop and hold, no pilot input needed (what QGroundControl's "pause" asks of a copter).
pub const BRAKE: u32 = 17;
/// THROW.
pub const THROW: u32 = 18;
/// GUIDED_NOGPS.
pub const GUIDED_NOGPS: u32 = 20;
/// SMART_RTL.
pub const SMART_RTL: u32 = 21;
/// FOLLOW.
pub const FOLLOW: u32 = 23;
/// ZIGZAG.
pub const ZIGZAG: u32 = 24;
/// AUTO_RTL.
pub const AUTO_RTL: u32 = 27;

/// DO_SET_MODE parameters for custom mode `mode` (base mode CUSTOM_MODE_ENABLED).
pub const fn set_mode(mode: u32) -> [f32; 7] {
    [1.0, mode as f32, 0.0, 0.0, 0.0, 0.0, 0.0]
}

/// The hover throttle ArduCopter learns in flight (MOT_HOVER_LEARN): a measurement.
pub const HOVER_PARAM: &str = "MOT_THST_HOVER";
/// How long GUIDED flies the last attitude target before it levels and holds, s.
pub const GUIDED_TIMEOUT_PARAM: &str = "GUID_TIMEOUT";
/// GUIDED's options; bit 3 (value 8) makes SET_ATTITUDE_TARGET's thrust a thrust, not a climb rate.
pub const GUIDED_OPTIONS_PARAM: &str = "GUID_OPTIONS";
/// GUID_OPTIONS bit 3: "SetAttitudeTarget interprets Thrust As Thrust".
pub const THRUST_AS_THRUST: u32 = 8;
/// The ground-station failsafe: what ArduCopter does when the GCS heartbeat stops (read for the log).
pub const GCS_FAILSAFE_PARAM: &str = "FS_GCS_ENABLE";
/// After how long without the GCS heartbeat the failsafe acts, s (ArduCopter 4.3 and later).
pub const GCS_TIMEOUT_PARAM: &str = "FS_GCS_TIMEOUT";
/// The shortest FS_GCS_TIMEOUT the commander writes, s: its heartbeat goes at 1 Hz, so a
/// timeout shorter than a few periods would fire between heartbeats.
pub const GCS_TIMEOUT_MIN_S: f64 = 3.0;
/// The range ArduCopter allows GUID_TIMEOUT, s.
pub const GUIDED_TIMEOUT_RANGE_S: (f64, f64) = (0.1, 5.0);

/// What `FS_GCS_ENABLE` = `value` makes ArduCopter do when the GCS heartbeat stops.
pub fn gcs_failsafe_name(value: f32) -> &'static str {
    match value.round() as i64 {
        0 => "disabled",
        1 => "RTL",
        2 => "RTL (continue a mission)",
        3 => "SmartRTL or RTL",
        4 => "SmartRTL or Land",
        5 => "Land",
        6 => "DO_LAND_START or RTL",
        7 => "Brake or Land",
        _ => "unknown",
    }
}

/// A heartbeat's mode, named as ArduCopter names it, and what it means for the commander.
pub fn mode(base_mode: MavModeFlag, custom_mode: u32) -> Mode {
    use ModeClass::*;
    if !base_mode.contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) {
        return Mode { name: "-", class: Unknown };
    }
    let (name, class) = match custom_mode {
        STABILIZE => ("STABILIZE", Pilot),
        ACRO => ("ACRO", Pilot),
        ALT_HOLD => ("ALT_HOLD", Pilot),
        AUTO => ("AUTO", Auto),
        GUIDED => ("GUIDED", Ours),
        GUIDED_NOGPS => ("GUIDED_NOGPS", Ours),
        // LOITER and BRAKE: the vehicle holding where it is (BRAKE is FS_GCS_ENABLE 7's action).
        LOITER => ("LOITER", Holding),
        BRAKE => ("BRAKE", Holding),
        RTL => ("RTL", Landing),
        SMART_RTL => ("SMART_RTL", Landing),
        AUTO_RTL => ("AUTO_RTL", Landing),
        LAND => ("LAND", Landing),
        CIRCLE => ("CIRCLE", Auto),
        FOLLOW => ("FOLLOW", Auto),
        THROW => ("THROW", Auto),
        AUTOTUNE => ("AUTOTUNE", Auto),
        DRIFT => ("DRIFT", Pilot),
        SPORT => ("SPORT", Pilot),
        FLIP => ("FLIP", Pilot),
        POSHOLD => ("POSHOLD", Pilot),
        ZIGZAG => ("ZIGZAG", Pilot),
        _ => ("", Unknown),
    };
    Mode { name, class }
}

/// The name ArduCopter gives a heartbeat's mode; an unknown one as its number.
pub fn mode_name(base_mode: MavModeFlag, custom_mode: u32) -> String {
    let m = mode(base_mode, custom_mode);
    if m.name.is_empty() {
        format!("mode {custom_mode}")
    } else {
        m.name.to_string()
    }
}
