//! ArduCopter's dialect, in one place: mode numbers, HEARTBEAT, parameters, GCS failsafe.
//!
//! What an `ardupilot` vehicle says and accepts, read from ArduPilot's sources (master,
//! 4.5/4.6): the mode numbers of ArduCopter/mode.h, the HEARTBEAT `base_mode` of
//! ArduCopter/GCS_MAVLink_Copter.cpp, the parameter table of ArduCopter/Parameters.cpp and
//! the libraries it pulls in (each row names its file), the `FS_GCS_ENABLE` actions of
//! ArduCopter/events.cpp, and ArduCopter's words in the STATUSTEXTs clients match on. The
//! behaviour of the modes (hold, takeoff in GUIDED, land, RTL, brake) is shared with the other
//! stacks, in [`super`]; GUIDED's attitude-target rules are there too, driven by
//! `GUID_TIMEOUT` and `GUID_OPTIONS` from here.
//!
//! The ATC_/MOT_/INS_/WPNAV_/PSC_ rows and `GUID_OPTIONS` fill the inner loop's gains
//! ([`gains_from_values`]; the one struct is [`crate::stack::ArduPilotGains`]), which the
//! autopilot hands to the vehicle's inner loop whenever a PARAM_SET changes one.
//!
//! Parameters travel as their value cast to float (ArduPilot's `AP_Param::cast_to_float`,
//! libraries/GCS_MAVLink/GCS_Param.cpp), with each row's own type (`AP_Int8` → INT8, …).

use nalgebra::Vector3;

use super::modes::{mode_flag, FlightMode};
use super::table::{bound, plain, scaled, Bind, Default, ParamKind::*, ParamSpec};
use crate::stack::ArduPilotGains;

/// ArduCopter's mode numbers (ArduCopter/mode.h, `enum class Number`).
pub mod number {
    /// STABILIZE.
    pub const STABILIZE: u32 = 0;
    /// ACRO.
    pub const ACRO: u32 = 1;
    /// ALT_HOLD.
    pub const ALT_HOLD: u32 = 2;
    /// AUTO.
    pub const AUTO: u32 = 3;
    /// GUIDED.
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
    /// POSHOLD.
    pub const POSHOLD: u32 = 16;
    /// BRAKE.
    pub const BRAKE: u32 = 17;
    /// THROW.
    pub const THROW: u32 = 18;
    /// AVOID_ADSB.
    pub const AVOID_ADSB: u32 = 19;
    /// GUIDED_NOGPS.
    pub const GUIDED_NOGPS: u32 = 20;
    /// SMART_RTL.
    pub const SMART_RTL: u32 = 21;
    /// FLOWHOLD.
    pub const FLOWHOLD: u32 = 22;
    /// FOLLOW.
    pub const FOLLOW: u32 = 23;
    /// ZIGZAG.
    pub const ZIGZAG: u32 = 24;
    /// SYSTEMID.
    pub const SYSTEMID: u32 = 25;
    /// AUTOROTATE.
    pub const AUTOROTATE: u32 = 26;
    /// AUTO_RTL.
    pub const AUTO_RTL: u32 = 27;
    /// TURTLE.
    pub const TURTLE: u32 = 28;
}

/// ArduCopter's mode number of `mode` (the simulator's Manual is STABILIZE with the throttle
/// down, Position is POSHOLD with the sticks centred, Hold is LOITER, Takeoff is GUIDED's
/// takeoff and Offboard is GUIDED's attitude control, both shown as GUIDED).
pub const fn mode_number(mode: FlightMode) -> u32 {
    match mode {
        FlightMode::Manual => number::STABILIZE,
        FlightMode::Position => number::POSHOLD,
        FlightMode::Hold => number::LOITER,
        FlightMode::Guided | FlightMode::Offboard | FlightMode::Takeoff => number::GUIDED,
        FlightMode::Land => number::LAND,
        FlightMode::Return => number::RTL,
        FlightMode::Brake => number::BRAKE,
    }
}

/// The mode an ArduCopter mode number asks for, if this vehicle flies it.
pub const fn mode_from_number(n: u32) -> Option<FlightMode> {
    Some(match n {
        number::STABILIZE => FlightMode::Manual,
        number::GUIDED => FlightMode::Guided,
        number::LOITER => FlightMode::Hold,
        number::RTL => FlightMode::Return,
        number::LAND => FlightMode::Land,
        number::POSHOLD => FlightMode::Position,
        number::BRAKE => FlightMode::Brake,
        _ => return None,
    })
}

/// ArduCopter's name of a mode number (what MAVProxy shows and `mode NAME` takes).
pub const fn mode_name(n: u32) -> &'static str {
    match n {
        number::STABILIZE => "STABILIZE",
        number::ACRO => "ACRO",
        number::ALT_HOLD => "ALT_HOLD",
        number::AUTO => "AUTO",
        number::GUIDED => "GUIDED",
        number::LOITER => "LOITER",
        number::RTL => "RTL",
        number::CIRCLE => "CIRCLE",
        number::LAND => "LAND",
        number::POSHOLD => "POSHOLD",
        number::BRAKE => "BRAKE",
        number::SMART_RTL => "SMART_RTL",
        _ => "UNKNOWN",
    }
}

/// HEARTBEAT `base_mode` without `SAFETY_ARMED` (GCS_MAVLINK_Copter::base_mode): STABILIZE and
/// MANUAL_INPUT always, GUIDED while the horizontal position controller runs (armed, in a
/// position-controlled mode), CUSTOM_MODE_ENABLED.
pub const fn base_mode_flags(mode: FlightMode, armed: bool) -> u8 {
    use mode_flag::*;
    let position = armed && !matches!(mode, FlightMode::Manual);
    STABILIZE_ENABLED | MANUAL_INPUT_ENABLED | CUSTOM_MODE_ENABLED | if position { GUIDED_ENABLED } else { 0 }
}

/// Modes ArduCopter refuses to arm in (`Mode::allows_arming`: RTL, LAND, BRAKE).
pub const fn allows_arming(mode: FlightMode) -> bool {
    !matches!(mode, FlightMode::Return | FlightMode::Land | FlightMode::Brake)
}

/// What `FS_GCS_ENABLE` does when the ground station's heartbeat stops (ArduCopter/events.cpp,
/// `failsafe_gcs_on_event`; SmartRTL, which this vehicle does not fly, falls back as
/// ArduCopter falls back without a SmartRTL path).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GcsFailsafe {
    /// 0: no GCS failsafe (ArduCopter's default).
    Disabled,
    /// 1 RTL, 2 (removed "continue in AUTO", RTL), 3 SmartRTL or RTL, 6 DO_LAND_START or RTL.
    Rtl,
    /// 4 SmartRTL or Land, 5 Land.
    Land,
    /// 7: Brake or Land.
    Brake,
}

impl GcsFailsafe {
    /// The action of an `FS_GCS_ENABLE` value.
    pub fn from_param(v: i64) -> Option<Self> {
        Some(match v {
            0 => Self::Disabled,
            1 | 2 | 3 | 6 => Self::Rtl,
            4 | 5 => Self::Land,
            7 => Self::Brake,
            _ => return None,
        })
    }

    /// The mode it switches to (`None`: disabled).
    pub fn mode(self) -> Option<FlightMode> {
        match self {
            Self::Disabled => None,
            Self::Rtl => Some(FlightMode::Return),
            Self::Land => Some(FlightMode::Land),
            Self::Brake => Some(FlightMode::Brake),
        }
    }
}

/// ArduCopter disarms this long after touchdown in LAND and RTL (the land detector's
/// `LAND_DETECTOR_TRIGGER_SEC`, then ModeLand disarms at once), s.
pub const LAND_MODE_DISARM_S: f64 = 1.0;

/// The `ardupilot` stack's parameters, in index order.
pub const TABLE: &[ParamSpec] = &[
    // libraries/GCS_MAVLink/GCS.cpp (MAV_SYSID/SYSID_THISMAV; changes at reboot: read-only here)
    ParamSpec {
        name: "SYSID_THISMAV",
        kind: Int16,
        default: Default::Value(1.0),
        min: 1.0,
        max: 255.0,
        settable: false,
        bind: Bind::None,
        scale: 1.0,
        unit: "",
    },
    bound("SYSID_MYGCS", Int16, 255.0, 1.0, 255.0, Bind::GcsSysid, ""),
    // ArduCopter/Parameters.cpp
    bound("FS_GCS_ENABLE", Int8, 0.0, 0.0, 7.0, Bind::GcsFailsafe, ""),
    bound("FS_GCS_TIMEOUT", Real32, 5.0, 2.0, 120.0, Bind::GcsFailsafeTimeout, "s"),
    bound("GUID_TIMEOUT", Real32, 3.0, 0.1, 5.0, Bind::GuidedTimeout, "s"),
    bound("GUID_OPTIONS", Int32, 0.0, 0.0, 65535.0, Bind::GuidedOptions, ""),
    bound("DISARM_DELAY", Int8, 10.0, 0.0, 127.0, Bind::DisarmDelay, "s"),
    scaled("RTL_ALT", Int32, 1500.0, 200.0, 300000.0, Bind::ReturnAlt, 0.01, "cm"),
    scaled("RTL_LOIT_TIME", Int32, 5000.0, 0.0, 60000.0, Bind::ReturnLoiter, 0.001, "ms"),
    scaled("LAND_SPEED", Int16, 50.0, 30.0, 200.0, Bind::LandSpeed, 0.01, "cm/s"),
    plain("ANGLE_MAX", Int16, 3000.0, 1000.0, 8000.0, "cdeg"),
    // libraries/AC_WPNav/AC_WPNav.cpp (GUIDED's takeoff climbs at WPNAV_SPEED_UP; both are the
    // climb and descent rates of an attitude target's thrust read as a climb rate)
    scaled("WPNAV_SPEED_UP", Real32, 250.0, 10.0, 1000.0, Bind::TakeoffSpeed, 0.01, "cm/s"),
    plain("WPNAV_SPEED_DN", Real32, 150.0, 10.0, 500.0, "cm/s"),
    // libraries/AC_AttitudeControl/AC_PosControl.cpp (the climb-rate loop)
    plain("PSC_VELZ_P", Real32, 5.0, 1.0, 8.0, ""),
    // libraries/AP_Motors/AP_MotorsMulticopter.cpp (MOT_THST_HOVER learned: MOT_HOVER_LEARN 2)
    ParamSpec {
        name: "MOT_THST_HOVER",
        kind: Real32,
        default: Default::HoverThrottle(0.35),
        min: 0.125,
        max: 0.6875,
        settable: true,
        bind: Bind::HoverThrottle,
        scale: 1.0,
        unit: "",
    },
    plain("MOT_HOVER_LEARN", Int8, 2.0, 0.0, 2.0, ""),
    plain("MOT_THST_EXPO", Real32, 0.65, -1.0, 1.0, ""),
    plain("MOT_SPIN_ARM", Real32, 0.10, 0.0, 0.2, ""),
    plain("MOT_SPIN_MIN", Real32, 0.15, 0.0, 0.3, ""),
    plain("MOT_SPIN_MAX", Real32, 0.95, 0.9, 1.0, ""),
    // libraries/AC_AttitudeControl/AC_AttitudeControl.cpp, AC_AttitudeControl_Multi.{h,cpp}
    plain("ATC_ANG_RLL_P", Real32, 4.5, 3.0, 12.0, ""),
    plain("ATC_ANG_PIT_P", Real32, 4.5, 3.0, 12.0, ""),
    plain("ATC_ANG_YAW_P", Real32, 4.5, 3.0, 12.0, ""),
    plain("ATC_RAT_RLL_P", Real32, 0.135, 0.01, 0.5, ""),
    plain("ATC_RAT_RLL_I", Real32, 0.135, 0.01, 2.0, ""),
    plain("ATC_RAT_RLL_D", Real32, 0.0036, 0.0, 0.05, ""),
    plain("ATC_RAT_RLL_IMAX", Real32, 0.5, 0.0, 1.0, ""),
    plain("ATC_RAT_RLL_FF", Real32, 0.0, 0.0, 0.5, ""),
    plain("ATC_RAT_PIT_P", Real32, 0.135, 0.01, 0.5, ""),
    plain("ATC_RAT_PIT_I", Real32, 0.135, 0.01, 2.0, ""),
    plain("ATC_RAT_PIT_D", Real32, 0.0036, 0.0, 0.05, ""),
    plain("ATC_RAT_PIT_IMAX", Real32, 0.5, 0.0, 1.0, ""),
    plain("ATC_RAT_PIT_FF", Real32, 0.0, 0.0, 0.5, ""),
    plain("ATC_RAT_YAW_P", Real32, 0.18, 0.1, 2.5, ""),
    plain("ATC_RAT_YAW_I", Real32, 0.018, 0.01, 1.0, ""),
    plain("ATC_RAT_YAW_D", Real32, 0.0, 0.0, 0.02, ""),
    plain("ATC_RAT_YAW_IMAX", Real32, 0.5, 0.0, 1.0, ""),
    plain("ATC_RAT_YAW_FF", Real32, 0.0, 0.0, 0.5, ""),
    plain("ATC_ACCEL_R_MAX", Real32, 110000.0, 0.0, 180000.0, "cdeg/s/s"),
    plain("ATC_ACCEL_P_MAX", Real32, 110000.0, 0.0, 180000.0, "cdeg/s/s"),
    plain("ATC_ACCEL_Y_MAX", Real32, 27000.0, 0.0, 72000.0, "cdeg/s/s"),
    plain("ATC_RATE_R_MAX", Real32, 0.0, 0.0, 1080.0, "deg/s"),
    plain("ATC_RATE_P_MAX", Real32, 0.0, 0.0, 1080.0, "deg/s"),
    plain("ATC_RATE_Y_MAX", Real32, 0.0, 0.0, 1080.0, "deg/s"),
    plain("ATC_RATE_FF_ENAB", Int8, 1.0, 0.0, 1.0, ""),
    plain("ATC_INPUT_TC", Real32, 0.15, 0.0, 1.0, "s"),
    plain("ATC_ANGLE_BOOST", Int8, 1.0, 0.0, 1.0, ""),
    plain("ATC_THR_MIX_MIN", Real32, 0.1, 0.1, 0.25, ""),
    plain("ATC_THR_MIX_MAX", Real32, 0.5, 0.5, 0.9, ""),
    plain("ATC_THR_MIX_MAN", Real32, 0.1, 0.1, 0.9, ""),
    // libraries/AC_PID/AC_PID.cpp (defaults: AC_AttitudeControl_Multi.h)
    plain("ATC_RAT_RLL_FLTT", Real32, 20.0, 0.0, 100.0, "Hz"),
    plain("ATC_RAT_RLL_FLTE", Real32, 0.0, 0.0, 100.0, "Hz"),
    plain("ATC_RAT_RLL_FLTD", Real32, 20.0, 0.0, 100.0, "Hz"),
    plain("ATC_RAT_PIT_FLTT", Real32, 20.0, 0.0, 100.0, "Hz"),
    plain("ATC_RAT_PIT_FLTE", Real32, 0.0, 0.0, 100.0, "Hz"),
    plain("ATC_RAT_PIT_FLTD", Real32, 20.0, 0.0, 100.0, "Hz"),
    plain("ATC_RAT_YAW_FLTT", Real32, 20.0, 0.0, 100.0, "Hz"),
    plain("ATC_RAT_YAW_FLTE", Real32, 2.5, 0.0, 100.0, "Hz"),
    plain("ATC_RAT_YAW_FLTD", Real32, 0.0, 0.0, 100.0, "Hz"),
    // libraries/AP_InertialSensor/AP_InertialSensor.cpp
    plain("INS_GYRO_FILTER", Int16, 20.0, 0.0, 256.0, "Hz"),
    // libraries/AP_Scheduler/AP_Scheduler.cpp (reboot required: the loop keeps its boot rate)
    plain("SCHED_LOOP_RATE", Int16, 400.0, 50.0, 400.0, "Hz"),
];

/// The ArduCopter inner loop's gains as `values` (a row per [`TABLE`] entry, in its wire unit)
/// say: every field of [`ArduPilotGains`] is a row of the table (a row that is missing keeps
/// the default); cm/s rows become m/s. The rows are validated on every set, so every value is
/// finite and in ArduPilot's range.
pub fn gains_from_values(values: &[f64]) -> ArduPilotGains {
    let d: ArduPilotGains = std::default::Default::default();
    let v = |name: &str, d: f64| super::table::value_of(TABLE, values, name, d);
    let rat = |s: &str, d: Vector3<f64>| {
        Vector3::new(
            v(&format!("ATC_RAT_RLL_{s}"), d.x),
            v(&format!("ATC_RAT_PIT_{s}"), d.y),
            v(&format!("ATC_RAT_YAW_{s}"), d.z),
        )
    };
    let axes = |n: [&str; 3], d: Vector3<f64>| Vector3::new(v(n[0], d.x), v(n[1], d.y), v(n[2], d.z));
    let guid_options = v("GUID_OPTIONS", f64::from(d.guid_options));
    ArduPilotGains {
        atc_ang_p: axes(["ATC_ANG_RLL_P", "ATC_ANG_PIT_P", "ATC_ANG_YAW_P"], d.atc_ang_p),
        atc_accel_max_cdss: axes(["ATC_ACCEL_R_MAX", "ATC_ACCEL_P_MAX", "ATC_ACCEL_Y_MAX"], d.atc_accel_max_cdss),
        atc_rate_max_dps: axes(["ATC_RATE_R_MAX", "ATC_RATE_P_MAX", "ATC_RATE_Y_MAX"], d.atc_rate_max_dps),
        atc_rate_ff_enab: v("ATC_RATE_FF_ENAB", f64::from(u8::from(d.atc_rate_ff_enab))) != 0.0,
        atc_input_tc_s: v("ATC_INPUT_TC", d.atc_input_tc_s),
        atc_angle_boost: v("ATC_ANGLE_BOOST", f64::from(u8::from(d.atc_angle_boost))) != 0.0,
        atc_rat_p: rat("P", d.atc_rat_p),
        atc_rat_i: rat("I", d.atc_rat_i),
        atc_rat_d: rat("D", d.atc_rat_d),
        atc_rat_ff: rat("FF", d.atc_rat_ff),
        atc_rat_imax: rat("IMAX", d.atc_rat_imax),
        atc_rat_fltt_hz: rat("FLTT", d.atc_rat_fltt_hz),
        atc_rat_flte_hz: rat("FLTE", d.atc_rat_flte_hz),
        atc_rat_fltd_hz: rat("FLTD", d.atc_rat_fltd_hz),
        ins_gyro_filter_hz: v("INS_GYRO_FILTER", d.ins_gyro_filter_hz),
        sched_loop_rate_hz: v("SCHED_LOOP_RATE", d.sched_loop_rate_hz),
        mot_thst_expo: v("MOT_THST_EXPO", d.mot_thst_expo),
        mot_spin_min: v("MOT_SPIN_MIN", d.mot_spin_min),
        mot_spin_max: v("MOT_SPIN_MAX", d.mot_spin_max),
        mot_thst_hover: v("MOT_THST_HOVER", d.mot_thst_hover),
        // An Int32 row in [0, 65535]: the cast is exact.
        guid_options: if guid_options.is_finite() { guid_options.clamp(0.0, f64::from(u32::MAX)) as u32 } else { 0 },
        wpnav_speed_up_mps: v("WPNAV_SPEED_UP", d.wpnav_speed_up_mps * 100.0) * 0.01,
        wpnav_speed_dn_mps: v("WPNAV_SPEED_DN", d.wpnav_speed_dn_mps * 100.0) * 0.01,
        psc_velz_p: v("PSC_VELZ_P", d.psc_velz_p),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mode_numbers_round_trip() {
        for m in [
            FlightMode::Manual,
            FlightMode::Guided,
            FlightMode::Hold,
            FlightMode::Return,
            FlightMode::Land,
            FlightMode::Position,
            FlightMode::Brake,
        ] {
            assert_eq!(mode_from_number(mode_number(m)), Some(m), "{m}");
        }
        assert_eq!(mode_number(FlightMode::Offboard), 4);
        assert_eq!(mode_number(FlightMode::Takeoff), 4);
        for (n, name) in
            [(0, "STABILIZE"), (4, "GUIDED"), (5, "LOITER"), (6, "RTL"), (9, "LAND"), (16, "POSHOLD"), (17, "BRAKE")]
        {
            assert_eq!(mode_name(n), name);
        }
        for n in [1, 2, 3, 7, 8, 10, 21, 99] {
            assert_eq!(mode_from_number(n), None, "{n}");
        }
    }

    #[test]
    fn base_mode_is_arducopters() {
        assert_eq!(base_mode_flags(FlightMode::Manual, false), 0x51);
        assert_eq!(base_mode_flags(FlightMode::Guided, false), 0x51);
        assert_eq!(base_mode_flags(FlightMode::Guided, true), 0x59);
        assert!(!allows_arming(FlightMode::Land) && allows_arming(FlightMode::Guided));
    }

    #[test]
    fn the_tables_defaults_are_the_inner_loops() {
        let defaults: Vec<f64> = TABLE
            .iter()
            .map(|s| match s.default {
                Default::Value(v) => v,
                Default::HoverThrottle(v) => v,
            })
            .collect();
        assert_eq!(gains_from_values(&defaults), <ArduPilotGains as std::default::Default>::default());
        // Every field has its row: change the row and the gains change.
        let not_gains = ["SYSID_THISMAV", "MOT_HOVER_LEARN", "MOT_SPIN_ARM", "ANGLE_MAX", "ATC_THR_MIX_MIN"];
        let not_gains = [&not_gains[..], &["ATC_THR_MIX_MAX", "ATC_THR_MIX_MAN"]].concat();
        let gains_rows = ["MOT_THST_HOVER", "GUID_OPTIONS", "WPNAV_SPEED_UP"];
        for (i, row) in TABLE.iter().enumerate() {
            if not_gains.contains(&row.name) || (row.bind != Bind::None && !gains_rows.contains(&row.name)) {
                continue;
            }
            let mut values = defaults.clone();
            values[i] = if row.name == "GUID_OPTIONS" {
                8.0
            } else if values[i] < row.max {
                row.max
            } else {
                row.min
            };
            assert_ne!(
                gains_from_values(&values),
                <ArduPilotGains as std::default::Default>::default(),
                "{} reaches no gain",
                row.name
            );
        }
        let mut values = defaults;
        if let Some(i) = super::super::table::index_in(TABLE, "GUID_OPTIONS") {
            values[i] = 8.0;
        }
        assert!(gains_from_values(&values).thrust_is_thrust());
    }

    #[test]
    fn gcs_failsafe_actions() {
        assert_eq!(GcsFailsafe::from_param(0), Some(GcsFailsafe::Disabled));
        assert_eq!(GcsFailsafe::from_param(1).and_then(GcsFailsafe::mode), Some(FlightMode::Return));
        assert_eq!(GcsFailsafe::from_param(5).and_then(GcsFailsafe::mode), Some(FlightMode::Land));
        assert_eq!(GcsFailsafe::from_param(7).and_then(GcsFailsafe::mode), Some(FlightMode::Brake));
        assert_eq!(GcsFailsafe::from_param(8), None);
    }
}
