//! PX4's dialect, in one place: what a `px4` vehicle calls its settings and how it answers.
//!
//! Everything here is PX4's (v1.14–1.16 sources; each row names its file): the parameter table
//! with PX4's names, types and defaults; the offboard-loss fallback `COM_OBL_RC_ACT`; which
//! DO_SET_MODE numbers a `px4` vehicle accepts (those of the `quadform` stack plus AUTO.RTL);
//! and how those rows fill the PX4 inner loop's gains ([`gains_from_values`], the one struct
//! being [`crate::stack::Px4Gains`], read by `Params::px4_gains`). The
//! HEARTBEAT encoding is PX4's for both the `quadform` and the `px4` stacks and stays in
//! [`super::modes`]. The mode logic itself (hold, takeoff, land, return, failsafe delays) is
//! shared, in [`super`].
//!
//! On the wire an INT32 parameter travels byte-wise in the float field
//! (`MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE`, src/modules/mavlink/mavlink_parameters.cpp
//! copies the bytes): a `px4` vehicle advertises it in AUTOPILOT_VERSION, sends byte-wise and
//! decodes PARAM_SET byte-wise, by the parameter's own type. That is what MAVProxy, pymavlink's
//! tools, QGroundControl and MAVSDK expect from `MAV_AUTOPILOT_PX4`; the `quadform` stack's
//! C cast is why MAVProxy showed `COM_OBL_ACT` as 1065353216 (the bits of 1.0).

use nalgebra::Vector3;

use super::modes::{mode_flag, px4 as n, FlightMode};
use super::table::{bound, plain, Bind, ParamKind::*, ParamSpec};
use crate::stack::Px4Gains;

/// What PX4 does when the offboard stream is lost (`COM_OBL_RC_ACT`,
/// src/modules/commander/commander_params.yaml; default 0 = Position).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OffboardFallback {
    /// 0: Position mode (the sticks are centred here: it holds position).
    Position,
    /// 1: Altitude mode (held like Position: this vehicle has no sticks to drift with).
    Altitude,
    /// 3: Return mode.
    Return,
    /// 4: Land mode.
    Land,
    /// 5: Hold mode.
    Hold,
    /// 6: Terminate (motors off at once).
    Terminate,
    /// 7: Disarm.
    Disarm,
}

impl OffboardFallback {
    /// The action of a `COM_OBL_RC_ACT` value (2, Stabilized, needs sticks this vehicle has not).
    pub fn from_param(v: i64) -> Option<Self> {
        Some(match v {
            0 => Self::Position,
            1 => Self::Altitude,
            3 => Self::Return,
            4 => Self::Land,
            5 => Self::Hold,
            6 => Self::Terminate,
            7 => Self::Disarm,
            _ => return None,
        })
    }

    /// The mode it switches to (`None`: the motors stop).
    pub fn mode(self) -> Option<FlightMode> {
        match self {
            Self::Position | Self::Altitude => Some(FlightMode::Position),
            Self::Return => Some(FlightMode::Return),
            Self::Land => Some(FlightMode::Land),
            Self::Hold => Some(FlightMode::Hold),
            Self::Terminate | Self::Disarm => None,
        }
    }

    /// Whether PX4 holds `COM_FAIL_ACT_T` first: "Before entering failsafe (RTL, Land, Hold),
    /// wait COM_FAIL_ACT_T seconds in Hold mode" (commander_params.yaml). The fallbacks to a
    /// pilot mode hand over at once.
    pub fn delayed(self) -> bool {
        matches!(self, Self::Return | Self::Land | Self::Hold)
    }
}

/// The `px4` stack's parameters, in index order.
pub const TABLE: &[ParamSpec] = &[
    // src/modules/mc_pos_control/multicopter_hover_thrust_params.c (MPC_THR_HOVER)
    bound("MPC_THR_HOVER", Real32, 0.5, 0.1, 0.8, Bind::HoverThrottle, "norm"),
    // src/modules/commander/commander_params.yaml
    bound("COM_OF_LOSS_T", Real32, 1.0, 0.0, 60.0, Bind::OffboardLossTimeout, "s"),
    bound("COM_OBL_RC_ACT", Int32, 0.0, 0.0, 7.0, Bind::OffboardFallback, ""),
    bound("COM_FAIL_ACT_T", Real32, 5.0, 0.0, 25.0, Bind::FailsafeDelay, "s"),
    bound("COM_DISARM_LAND", Real32, 2.0, -1.0, 20.0, Bind::DisarmLand, "s"),
    bound("COM_DISARM_PRFLT", Real32, 10.0, -1.0, 60.0, Bind::DisarmPreflight, "s"),
    // src/modules/navigator/mission_params.c, src/modules/mc_pos_control/*_params.c
    bound("MIS_TAKEOFF_ALT", Real32, 2.5, 0.1, 80.0, Bind::TakeoffAlt, "m"),
    bound("MPC_TKO_SPEED", Real32, 1.5, 1.0, 5.0, Bind::TakeoffSpeed, "m/s"),
    bound("MPC_LAND_SPEED", Real32, 0.7, 0.1, 1.0, Bind::LandSpeed, "m/s"),
    // src/modules/navigator/rtl_params.c
    bound("RTL_RETURN_ALT", Real32, 60.0, 0.0, 150.0, Bind::ReturnAlt, "m"),
    bound("RTL_LAND_DELAY", Real32, 0.0, 0.0, 300.0, Bind::ReturnLoiter, "s"),
    // src/modules/simulation/failure_injection (SYS_FAILURE_EN, src/lib/systemlib)
    bound("SYS_FAILURE_EN", Int32, 0.0, 0.0, 1.0, Bind::FailureInjection, ""),
    // src/modules/mc_att_control/mc_att_control_params.c
    plain("MC_ROLL_P", Real32, 6.5, 0.0, 12.0, "1/s"),
    plain("MC_PITCH_P", Real32, 6.5, 0.0, 12.0, "1/s"),
    plain("MC_YAW_P", Real32, 2.8, 0.0, 5.0, "1/s"),
    plain("MC_YAW_WEIGHT", Real32, 0.4, 0.0, 1.0, ""),
    plain("MC_ROLLRATE_MAX", Real32, 220.0, 0.0, 1800.0, "deg/s"),
    plain("MC_PITCHRATE_MAX", Real32, 220.0, 0.0, 1800.0, "deg/s"),
    plain("MC_YAWRATE_MAX", Real32, 200.0, 0.0, 1800.0, "deg/s"),
    // src/modules/mc_rate_control/mc_rate_control_params.c
    plain("MC_ROLLRATE_P", Real32, 0.15, 0.01, 0.5, ""),
    plain("MC_ROLLRATE_I", Real32, 0.2, 0.0, 10.0, ""),
    plain("MC_ROLLRATE_D", Real32, 0.003, 0.0, 0.01, ""),
    plain("MC_ROLLRATE_K", Real32, 1.0, 0.01, 5.0, ""),
    plain("MC_RR_INT_LIM", Real32, 0.3, 0.0, 1.0, ""),
    plain("MC_PITCHRATE_P", Real32, 0.15, 0.01, 0.6, ""),
    plain("MC_PITCHRATE_I", Real32, 0.2, 0.0, 10.0, ""),
    plain("MC_PITCHRATE_D", Real32, 0.003, 0.0, 0.01, ""),
    plain("MC_PITCHRATE_K", Real32, 1.0, 0.01, 5.0, ""),
    plain("MC_PR_INT_LIM", Real32, 0.3, 0.0, 1.0, ""),
    plain("MC_YAWRATE_P", Real32, 0.2, 0.0, 0.6, ""),
    plain("MC_YAWRATE_I", Real32, 0.1, 0.0, 10.0, ""),
    plain("MC_YAWRATE_D", Real32, 0.0, 0.0, 0.01, ""),
    plain("MC_YAWRATE_K", Real32, 1.0, 0.0, 5.0, ""),
    plain("MC_YR_INT_LIM", Real32, 0.3, 0.0, 1.0, ""),
    // mc_rate_control_params.c (the feed-forwards have no upper bound in PX4; 10 here)
    plain("MC_ROLLRATE_FF", Real32, 0.0, 0.0, 10.0, ""),
    plain("MC_PITCHRATE_FF", Real32, 0.0, 0.0, 10.0, ""),
    plain("MC_YAWRATE_FF", Real32, 0.0, 0.0, 10.0, ""),
    plain("MC_YAW_TQ_CUTOFF", Real32, 2.0, 0.0, 10.0, "Hz"),
    // src/modules/sensors/vehicle_angular_velocity/imu_gyro_parameters.{c,yaml}
    // (IMU_GYRO_RATEMAX needs a reboot: the loop keeps the rate it booted with)
    plain("IMU_GYRO_CUTOFF", Real32, 40.0, 0.0, 1000.0, "Hz"),
    plain("IMU_DGYRO_CUTOFF", Real32, 30.0, 0.0, 1000.0, "Hz"),
    plain("IMU_GYRO_RATEMAX", Int32, 400.0, 100.0, 2000.0, "Hz"),
    // src/lib/mixer_module/params.c (THR_MDL_FAC)
    plain("THR_MDL_FAC", Real32, 0.0, 0.0, 1.0, ""),
];

/// The PX4 inner loop's gains as `values` (a row per [`TABLE`] entry, in its wire unit) say:
/// every field of [`Px4Gains`] is a row of the table (a row that is missing keeps the default).
/// The rows are validated on every set, so every value is finite and in PX4's range.
pub fn gains_from_values(values: &[f64]) -> Px4Gains {
    let d = Px4Gains::default();
    let v = |name: &str, d: f64| super::table::value_of(TABLE, values, name, d);
    let axes = |names: [&str; 3], d: Vector3<f64>| Vector3::new(v(names[0], d.x), v(names[1], d.y), v(names[2], d.z));
    Px4Gains {
        mc_roll_p: v("MC_ROLL_P", d.mc_roll_p),
        mc_pitch_p: v("MC_PITCH_P", d.mc_pitch_p),
        mc_yaw_p: v("MC_YAW_P", d.mc_yaw_p),
        mc_yaw_weight: v("MC_YAW_WEIGHT", d.mc_yaw_weight),
        mc_rollrate_max_dps: v("MC_ROLLRATE_MAX", d.mc_rollrate_max_dps),
        mc_pitchrate_max_dps: v("MC_PITCHRATE_MAX", d.mc_pitchrate_max_dps),
        mc_yawrate_max_dps: v("MC_YAWRATE_MAX", d.mc_yawrate_max_dps),
        mc_rate_p: axes(["MC_ROLLRATE_P", "MC_PITCHRATE_P", "MC_YAWRATE_P"], d.mc_rate_p),
        mc_rate_i: axes(["MC_ROLLRATE_I", "MC_PITCHRATE_I", "MC_YAWRATE_I"], d.mc_rate_i),
        mc_rate_d: axes(["MC_ROLLRATE_D", "MC_PITCHRATE_D", "MC_YAWRATE_D"], d.mc_rate_d),
        mc_rate_ff: axes(["MC_ROLLRATE_FF", "MC_PITCHRATE_FF", "MC_YAWRATE_FF"], d.mc_rate_ff),
        mc_rate_k: axes(["MC_ROLLRATE_K", "MC_PITCHRATE_K", "MC_YAWRATE_K"], d.mc_rate_k),
        mc_rate_int_lim: axes(["MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM"], d.mc_rate_int_lim),
        mc_yaw_tq_cutoff_hz: v("MC_YAW_TQ_CUTOFF", d.mc_yaw_tq_cutoff_hz),
        imu_gyro_cutoff_hz: v("IMU_GYRO_CUTOFF", d.imu_gyro_cutoff_hz),
        imu_dgyro_cutoff_hz: v("IMU_DGYRO_CUTOFF", d.imu_dgyro_cutoff_hz),
        imu_gyro_ratemax_hz: v("IMU_GYRO_RATEMAX", d.imu_gyro_ratemax_hz),
        thr_mdl_fac: v("THR_MDL_FAC", d.thr_mdl_fac),
    }
}

/// The mode a DO_SET_MODE (or SET_MODE) asks a `px4` vehicle for: the `quadform` stack's
/// ([`FlightMode::from_px4`]) plus AUTO.RTL (Return), which the `px4` stack flies.
pub fn mode_from(base_mode: u8, main: u8, sub: u8) -> Option<FlightMode> {
    if base_mode & mode_flag::CUSTOM_MODE_ENABLED != 0 && (main, sub) == (n::MAIN_AUTO, n::SUB_AUTO_RTL) {
        return Some(FlightMode::Return);
    }
    FlightMode::from_px4(base_mode, main, sub)
}

/// PX4's main and sub mode of a HEARTBEAT/SET_MODE `custom_mode`.
pub fn split_custom_mode(custom_mode: u32) -> (u8, u8) {
    (((custom_mode >> 16) & 0xFF) as u8, ((custom_mode >> 24) & 0xFF) as u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_is_px4s() {
        let names: Vec<&str> = TABLE.iter().map(|s| s.name).collect();
        for n in ["COM_OBL_RC_ACT", "COM_OF_LOSS_T", "MC_ROLLRATE_K", "THR_MDL_FAC", "SYS_FAILURE_EN"] {
            assert!(names.contains(&n), "{n}");
        }
        assert!(!names.iter().any(|n| n.starts_with("QF_") || *n == "COM_OBL_ACT"));
        let defaults: Vec<f64> = TABLE
            .iter()
            .map(|s| match s.default {
                super::super::table::Default::Value(v) | super::super::table::Default::HoverThrottle(v) => v,
            })
            .collect();
        // The table's defaults are the inner loop's: one source of truth.
        assert_eq!(gains_from_values(&defaults), Px4Gains::default());
        // Every field has its row: change each row and the gains change.
        for (i, row) in TABLE.iter().enumerate().filter(|(_, r)| r.bind == Bind::None) {
            let mut values = defaults.clone();
            values[i] = if values[i] < row.max { row.max } else { row.min };
            assert_ne!(gains_from_values(&values), Px4Gains::default(), "{} reaches no gain", row.name);
        }
    }

    #[test]
    fn fallbacks_follow_commander_params() {
        assert_eq!(OffboardFallback::from_param(0), Some(OffboardFallback::Position));
        assert_eq!(OffboardFallback::from_param(2), None);
        assert_eq!(OffboardFallback::from_param(8), None);
        assert_eq!(OffboardFallback::from_param(4).and_then(OffboardFallback::mode), Some(FlightMode::Land));
        assert!(OffboardFallback::Land.delayed() && !OffboardFallback::Position.delayed());
        assert_eq!(mode_from(1, 4, 5), Some(FlightMode::Return));
        assert_eq!(FlightMode::from_px4(1, 4, 5), None, "the quadform stack keeps it unsupported");
        assert_eq!(split_custom_mode(0x0504_0000), (4, 5));
    }
}
