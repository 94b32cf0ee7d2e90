//! PX4's dialect, in one place: what a `px4` vehicle calls its settings and how it answers.
//!
//! Everything here is PX4's (v1.14–1.16 sources; each row names its file): the parameter table
//! with PX4's names, types and defaults; the offboard-loss fallback `COM_OBL_RC_ACT`; which
//! DO_SET_MODE numbers a `px4` vehicle accepts (those of the `quadform` stack plus AUTO.RTL);
//! and the gains the PX4 inner loop reads ([`Px4Gains`], through `Params::px4_gains`). The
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

use super::modes::{mode_flag, px4 as n, FlightMode};
use super::table::{bound, plain, Bind, ParamKind::*, ParamSpec};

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
    // src/lib/mixer_module/params.c (THR_MDL_FAC)
    plain("THR_MDL_FAC", Real32, 0.0, 0.0, 1.0, ""),
];

/// PX4's attitude and rate controller gains, as the parameters say now (PARAM_SET takes effect
/// at once: read them again when [`super::Params::revision`] changes).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Px4Gains {
    /// `MC_ROLL_P`, `MC_PITCH_P`, `MC_YAW_P`, 1/s.
    pub attitude_p: [f64; 3],
    /// `MC_YAW_WEIGHT`.
    pub yaw_weight: f64,
    /// `MC_ROLLRATE_P`, `MC_PITCHRATE_P`, `MC_YAWRATE_P`.
    pub rate_p: [f64; 3],
    /// `MC_*RATE_I`.
    pub rate_i: [f64; 3],
    /// `MC_*RATE_D`.
    pub rate_d: [f64; 3],
    /// `MC_*RATE_K`.
    pub rate_k: [f64; 3],
    /// `MC_RR_INT_LIM`, `MC_PR_INT_LIM`, `MC_YR_INT_LIM`.
    pub rate_int_lim: [f64; 3],
    /// `MC_ROLLRATE_MAX`, `MC_PITCHRATE_MAX`, `MC_YAWRATE_MAX`, deg/s.
    pub rate_max_degps: [f64; 3],
    /// `THR_MDL_FAC`.
    pub thrust_model_factor: f64,
    /// `MPC_THR_HOVER`.
    pub hover_thrust: f64,
}

impl Px4Gains {
    /// Read from `values` (a row per [`TABLE`] entry).
    pub fn from_values(values: &[f64]) -> Self {
        let v = |name: &str, d: f64| super::table::value_of(TABLE, values, name, d);
        let axes = |names: [&str; 3], d: [f64; 3]| [v(names[0], d[0]), v(names[1], d[1]), v(names[2], d[2])];
        Self {
            attitude_p: axes(["MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P"], [6.5, 6.5, 2.8]),
            yaw_weight: v("MC_YAW_WEIGHT", 0.4),
            rate_p: axes(["MC_ROLLRATE_P", "MC_PITCHRATE_P", "MC_YAWRATE_P"], [0.15, 0.15, 0.2]),
            rate_i: axes(["MC_ROLLRATE_I", "MC_PITCHRATE_I", "MC_YAWRATE_I"], [0.2, 0.2, 0.1]),
            rate_d: axes(["MC_ROLLRATE_D", "MC_PITCHRATE_D", "MC_YAWRATE_D"], [0.003, 0.003, 0.0]),
            rate_k: axes(["MC_ROLLRATE_K", "MC_PITCHRATE_K", "MC_YAWRATE_K"], [1.0; 3]),
            rate_int_lim: axes(["MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM"], [0.3; 3]),
            rate_max_degps: axes(["MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX"], [220.0, 220.0, 200.0]),
            thrust_model_factor: v("THR_MDL_FAC", 0.0),
            hover_thrust: v("MPC_THR_HOVER", 0.5),
        }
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
        let g = Px4Gains::from_values(
            &TABLE
                .iter()
                .map(|s| match s.default {
                    super::super::table::Default::Value(v) | super::super::table::Default::HoverThrottle(v) => v,
                })
                .collect::<Vec<_>>(),
        );
        assert_eq!(g.attitude_p, [6.5, 6.5, 2.8]);
        assert_eq!(g.rate_p, [0.15, 0.15, 0.2]);
        assert_eq!(g.rate_i, [0.2, 0.2, 0.1]);
        assert_eq!(g.rate_d, [0.003, 0.003, 0.0]);
        assert_eq!(g.rate_max_degps, [220.0, 220.0, 200.0]);
        assert_eq!((g.yaw_weight, g.thrust_model_factor, g.hover_thrust), (0.4, 0.0, 0.5));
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
