//! What differs between the autopilots the commander flies, in one place per autopilot.
//!
//! The flight sequence asks for "offboard", "hold" or "land", for the hover throttle and for the
//! offboard-loss timeout; a [`Dialect`] answers with PX4's numbers ([`px4`]) or ArduCopter's
//! ([`ardupilot`]). This is MAVSDK's shape (`px4_custom_mode.h` beside `ardupilot_custom_mode.h`,
//! plugins that never see a mode number), kept as a closed enum rather than a trait object: two
//! autopilots, every answer a constant or a small table, and a `Copy` value each vehicle session
//! carries without a box. What it covers:
//!
//! - recognising the autopilot from the HEARTBEAT's `autopilot` field ([`Dialect::recognise`]:
//!   MAV_AUTOPILOT_PX4 → PX4, MAV_AUTOPILOT_ARDUPILOTMEGA → ArduPilot; quadform's own simulated
//!   vehicles say PX4 and in addition list `QF_ATT_K3`/`QF_ATT_K4`);
//! - the DO_SET_MODE parameters for offboard control, hold and land ([`Dialect::mode_command`]);
//! - a heartbeat's mode, named and classified ([`Dialect::mode`], [`ModeClass`]): ours, holding
//!   (a failsafe's fallback or the autopilot holding — PX4 Position/Hold, ArduCopter
//!   LOITER/BRAKE — which may be taken back), landing/returning, a pilot's, the autopilot's own
//!   task;
//! - the take-off ([`Takeoff`]): PX4 flies off the ground in OFFBOARD on the commander's
//!   setpoints; ArduCopter takes off with MAV_CMD_NAV_TAKEOFF in GUIDED first;
//! - the parameters asked and written ([`Dialect::parameters`]) and how a parameter's value
//!   travels in PARAM_VALUE/PARAM_SET ([`ParamEncoding`]);
//! - whether the hover throttle the vehicle reports is a measurement
//!   ([`Dialect::hover_throttle_is_measured`]).

pub mod ardupilot;
pub mod px4;

use mavlink::dialects::common::{MavAutopilot, MavCmd, MavModeFlag, MavParamType};

/// The autopilot a vehicle runs, as far as the commander speaks to it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Dialect {
    /// PX4 (and quadform's simulated vehicles, which speak PX4).
    #[default]
    Px4,
    /// ArduPilot's ArduCopter.
    ArduPilot,
}

/// A mode the sequence asks for, by what it is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModeRequest {
    /// The commander's setpoints fly it: PX4 OFFBOARD, ArduCopter GUIDED.
    Offboard,
    /// Stop and hold where it is: PX4 AUTO.LOITER (Hold), ArduCopter BRAKE.
    Hold,
    /// Land where it is: PX4 AUTO.LAND, ArduCopter LAND.
    Land,
}

/// What a heartbeat's mode means for the commander.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModeClass {
    /// Flown by the commander's setpoints (OFFBOARD, GUIDED).
    Ours,
    /// Holding where it is, by a failsafe's fallback or the autopilot's own doing (PX4
    /// POSCTL, Hold; ArduCopter LOITER, BRAKE): not a pilot. It may be taken back.
    Holding,
    /// Landing or returning (LAND, RTL): a failsafe or a pilot's decision, left to run.
    Landing,
    /// A pilot's mode (MANUAL, STABILIZED, ALTCTL, ACRO; STABILIZE, ALT_HOLD, POSHOLD…):
    /// never taken from the pilot.
    Pilot,
    /// The autopilot's own task (a mission, a take-off, an orbit, follow).
    Auto,
    /// Not a mode this dialect knows (or no custom mode at all).
    Unknown,
}

impl ModeClass {
    /// Whether a vehicle in this mode may be taken (back) into the formation: it flies our
    /// setpoints already, or it holds where it is.
    pub fn may_take_over(self) -> bool {
        matches!(self, ModeClass::Ours | ModeClass::Holding)
    }
}

/// A heartbeat's mode: its name (as the autopilot's own ground station shows it; empty when
/// unknown) and its class.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Mode {
    /// E.g. "OFFBOARD", "GUIDED", "POSCTL"; "" for a mode the dialect does not know.
    pub name: &'static str,
    /// What it means for the commander.
    pub class: ModeClass,
}

/// How the vehicle leaves the ground.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Takeoff {
    /// PX4: setpoints streamed first, then OFFBOARD, arm, and the formation's own setpoints fly
    /// it off the ground.
    InOffboard,
    /// ArduCopter: GUIDED, arm, MAV_CMD_NAV_TAKEOFF to a height, wait for the climb; only then
    /// SET_ATTITUDE_TARGET (an attitude target in GUIDED ends a take-off).
    Command,
}

/// How a parameter's value travels in the float `param_value` of PARAM_VALUE and PARAM_SET.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParamEncoding {
    /// PX4 (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE): an integer's bytes copied into the
    /// float; a float as itself.
    Bytewise,
    /// ArduPilot (PARAM_ENCODE_C_CAST): the value converted to float.
    Cast,
}

/// `MAV_PARAM_TYPE` is one of the integer types.
fn is_integer(ty: MavParamType) -> bool {
    !matches!(ty, MavParamType::MAV_PARAM_TYPE_REAL32 | MavParamType::MAV_PARAM_TYPE_REAL64)
}

impl ParamEncoding {
    /// The value a PARAM_VALUE carries as `raw` of type `ty`; None when it is no number (a
    /// float that is NaN or infinite).
    ///
    /// Byte-wise integers are read from the float's bits, the integer in its low bytes. A
    /// vehicle that says PX4 but casts (quadform's simulator does) sends integers as normal
    /// floats with an integral value ≥ 1, which no small byte-wise integer is (those are
    /// subnormal floats): such a value is read as cast. Only byte-wise integers above 2³⁰ could
    /// be misread so, and PX4 has none the commander asks for.
    pub fn decode(self, raw: f32, ty: MavParamType) -> Option<f64> {
        if !is_integer(ty) || self == ParamEncoding::Cast {
            return raw.is_finite().then_some(f64::from(raw));
        }
        if raw.is_normal() && raw.abs() >= 1.0 && raw.fract() == 0.0 {
            return Some(f64::from(raw));
        }
        let bits = raw.to_bits();
        Some(match ty {
            MavParamType::MAV_PARAM_TYPE_UINT8 => f64::from(bits as u8),
            MavParamType::MAV_PARAM_TYPE_INT8 => f64::from(bits as u8 as i8),
            MavParamType::MAV_PARAM_TYPE_UINT16 => f64::from(bits as u16),
            MavParamType::MAV_PARAM_TYPE_INT16 => f64::from(bits as u16 as i16),
            MavParamType::MAV_PARAM_TYPE_UINT32 | MavParamType::MAV_PARAM_TYPE_UINT64 => f64::from(bits),
            _ => f64::from(bits as i32),
        })
    }

    /// The `param_value` to send in a PARAM_SET of `value` as type `ty`. An integer is rounded
    /// and saturated to its type's range.
    pub fn encode(self, value: f64, ty: MavParamType) -> f32 {
        if !is_integer(ty) {
            return value as f32;
        }
        let v = if value.is_finite() { value.round() } else { 0.0 };
        let (lo, hi) = match ty {
            MavParamType::MAV_PARAM_TYPE_UINT8 => (0.0, 255.0),
            MavParamType::MAV_PARAM_TYPE_INT8 => (-128.0, 127.0),
            MavParamType::MAV_PARAM_TYPE_UINT16 => (0.0, 65_535.0),
            MavParamType::MAV_PARAM_TYPE_INT16 => (-32_768.0, 32_767.0),
            MavParamType::MAV_PARAM_TYPE_UINT32 | MavParamType::MAV_PARAM_TYPE_UINT64 => (0.0, f64::from(u32::MAX)),
            _ => (f64::from(i32::MIN), f64::from(i32::MAX)),
        };
        let v = v.clamp(lo, hi);
        // The integer's bytes, little end first (a negative one in two's complement).
        let bits = if v < 0.0 { v as i32 as u32 } else { v as u32 };
        let bits = match ty {
            MavParamType::MAV_PARAM_TYPE_UINT8 | MavParamType::MAV_PARAM_TYPE_INT8 => bits & 0xff,
            MavParamType::MAV_PARAM_TYPE_UINT16 | MavParamType::MAV_PARAM_TYPE_INT16 => bits & 0xffff,
            _ => bits,
        };
        match self {
            ParamEncoding::Bytewise => f32::from_bits(bits),
            ParamEncoding::Cast => v as f32,
        }
    }
}

/// What the commander wants of one parameter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Want {
    /// Its value.
    Read,
    /// It set to this value (and read back).
    Set(f32),
    /// These bits set in it, the others kept (and read back).
    Bits(u32),
}

/// One parameter of the exchange.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamNeed {
    /// Its name.
    pub name: &'static str,
    /// What is wanted of it.
    pub want: Want,
    /// The flight stops when the vehicle has no such parameter (or refuses it); else it is
    /// noted and done without.
    pub required: bool,
    /// For a refusal: what to check.
    pub hint: &'static str,
}

impl Dialect {
    /// The dialect a vehicle running `stack` speaks: quadform's simulated autopilot and PX4
    /// speak PX4, ArduPilot its own.
    pub fn for_stack(stack: quadform_sim::FlightStack) -> Dialect {
        match stack {
            quadform_sim::FlightStack::Quadform | quadform_sim::FlightStack::Px4 => Dialect::Px4,
            quadform_sim::FlightStack::ArduPilot => Dialect::ArduPilot,
        }
    }

    /// The dialect of a vehicle whose heartbeat says `autopilot`; None for an autopilot the
    /// commander has no dialect for (a GCS, an onboard computer, MAV_AUTOPILOT_GENERIC…).
    pub fn recognise(autopilot: MavAutopilot) -> Option<Dialect> {
        match autopilot {
            MavAutopilot::MAV_AUTOPILOT_PX4 => Some(Dialect::Px4),
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => Some(Dialect::ArduPilot),
            _ => None,
        }
    }

    /// "PX4", "ArduPilot".
    pub fn name(self) -> &'static str {
        match self {
            Dialect::Px4 => "PX4",
            Dialect::ArduPilot => "ArduPilot",
        }
    }

    /// The command that asks for `want`: DO_SET_MODE with the autopilot's numbers.
    pub fn mode_command(self, want: ModeRequest) -> (MavCmd, [f32; 7]) {
        let params = match (self, want) {
            (Dialect::Px4, ModeRequest::Offboard) => px4::OFFBOARD,
            (Dialect::Px4, ModeRequest::Hold) => px4::HOLD,
            (Dialect::Px4, ModeRequest::Land) => px4::LAND,
            (Dialect::ArduPilot, ModeRequest::Offboard) => ardupilot::set_mode(ardupilot::GUIDED),
            (Dialect::ArduPilot, ModeRequest::Hold) => ardupilot::set_mode(ardupilot::BRAKE),
            (Dialect::ArduPilot, ModeRequest::Land) => ardupilot::set_mode(ardupilot::LAND),
        };
        (MavCmd::MAV_CMD_DO_SET_MODE, params)
    }

    /// The command that lands the vehicle where it is: MAV_CMD_NAV_LAND on both (ArduCopter
    /// answers it by switching to LAND).
    pub fn land_command(self) -> (MavCmd, [f32; 7]) {
        (MavCmd::MAV_CMD_NAV_LAND, [0.0; 7])
    }

    /// The name of the mode our setpoints fly in: "OFFBOARD", "GUIDED".
    pub fn offboard_name(self) -> &'static str {
        match self {
            Dialect::Px4 => "OFFBOARD",
            Dialect::ArduPilot => "GUIDED",
        }
    }

    /// A heartbeat's mode, named and classified.
    pub fn mode(self, base_mode: MavModeFlag, custom_mode: u32) -> Mode {
        match self {
            Dialect::Px4 => px4::mode(base_mode, custom_mode),
            Dialect::ArduPilot => ardupilot::mode(base_mode, custom_mode),
        }
    }

    /// A heartbeat's mode name for the status (an unknown mode by its numbers).
    pub fn mode_name(self, base_mode: MavModeFlag, custom_mode: u32) -> String {
        match self {
            Dialect::Px4 => px4::mode_name(base_mode, custom_mode),
            Dialect::ArduPilot => ardupilot::mode_name(base_mode, custom_mode),
        }
    }

    /// How the vehicle leaves the ground.
    pub fn takeoff(self) -> Takeoff {
        match self {
            Dialect::Px4 => Takeoff::InOffboard,
            Dialect::ArduPilot => Takeoff::Command,
        }
    }

    /// How parameter values travel.
    pub fn encoding(self) -> ParamEncoding {
        match self {
            Dialect::Px4 => ParamEncoding::Bytewise,
            Dialect::ArduPilot => ParamEncoding::Cast,
        }
    }

    /// The parameter that gives the thrust scale: PX4 MPC_THR_HOVER, ArduCopter MOT_THST_HOVER.
    pub fn hover_param(self) -> &'static str {
        match self {
            Dialect::Px4 => px4::HOVER_PARAM,
            Dialect::ArduPilot => ardupilot::HOVER_PARAM,
        }
    }

    /// Whether [`Dialect::hover_param`] is the vehicle's measured hover throttle (ArduCopter
    /// learns MOT_THST_HOVER in flight) or only a tuning value (PX4's MPC_THR_HOVER, which the
    /// control side should measure in flight before it trusts it).
    pub fn hover_throttle_is_measured(self) -> bool {
        matches!(self, Dialect::ArduPilot)
    }

    /// Whether a vehicle of this dialect may list quadform's attitude-gain parameters
    /// (`QF_ATT_K3`/`QF_ATT_K4`): quadform's simulated vehicles speak PX4.
    pub fn may_have_gain_params(self) -> bool {
        matches!(self, Dialect::Px4)
    }

    /// The parameters the commander asks of a vehicle, and what it wants of each, for a
    /// mission whose `[limits] offboard_loss_timeout_s` is `loss_timeout_s`. Only what this
    /// autopilot has; quadform's gain parameters are the sequence's own (asked of PX4-speaking
    /// vehicles, done without when absent).
    pub fn parameters(self, loss_timeout_s: Option<f64>) -> Vec<ParamNeed> {
        let need = |name, want, required, hint| ParamNeed { name, want, required, hint };
        let mut v = Vec::new();
        match self {
            Dialect::Px4 => {
                v.push(need(px4::HOVER_PARAM, Want::Read, true, "the thrust scale"));
                if let Some(t) = loss_timeout_s {
                    v.push(need(
                        px4::LOSS_TIMEOUT_PARAM,
                        Want::Set(t as f32),
                        true,
                        "check [limits] offboard_loss_timeout_s",
                    ));
                }
                v.push(need(px4::LOSS_ACTION_PARAM, Want::Read, false, "the offboard-loss fallback"));
            }
            Dialect::ArduPilot => {
                v.push(need(ardupilot::HOVER_PARAM, Want::Read, true, "the thrust scale"));
                v.push(need(
                    ardupilot::GUIDED_OPTIONS_PARAM,
                    Want::Bits(ardupilot::THRUST_AS_THRUST),
                    true,
                    "GUID_OPTIONS bit 3 makes SET_ATTITUDE_TARGET's thrust a thrust, not a climb rate",
                ));
                if let Some(t) = loss_timeout_s {
                    let (lo, hi) = ardupilot::GUIDED_TIMEOUT_RANGE_S;
                    v.push(need(
                        ardupilot::GUIDED_TIMEOUT_PARAM,
                        Want::Set(t.clamp(lo, hi) as f32),
                        true,
                        "check [limits] offboard_loss_timeout_s (GUID_TIMEOUT allows 0.1–5 s)",
                    ));
                    // Older ArduCopter (before 4.3) has no FS_GCS_TIMEOUT: done without.
                    v.push(need(
                        ardupilot::GCS_TIMEOUT_PARAM,
                        Want::Set(t.max(ardupilot::GCS_TIMEOUT_MIN_S) as f32),
                        false,
                        "check [limits] offboard_loss_timeout_s",
                    ));
                }
                v.push(need(ardupilot::GCS_FAILSAFE_PARAM, Want::Read, false, "the GCS failsafe"));
            }
        }
        v
    }

    /// What the vehicle will do when this commander's stream (or heartbeat) stops, from a
    /// parameter it reported, for the log: e.g. "Position" for PX4's `COM_OBL_RC_ACT` 0.
    pub fn fallback(self, name: &str, value: f32) -> Option<&'static str> {
        match (self, name) {
            (Dialect::Px4, px4::LOSS_ACTION_PARAM) => Some(px4::loss_action_name(value)),
            (Dialect::ArduPilot, ardupilot::GCS_FAILSAFE_PARAM) => Some(ardupilot::gcs_failsafe_name(value)),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CUSTOM: MavModeFlag = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;

    #[test]
    fn the_autopilot_field_names_the_dialect() {
        assert_eq!(Dialect::recognise(MavAutopilot::MAV_AUTOPILOT_PX4), Some(Dialect::Px4));
        assert_eq!(Dialect::recognise(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA), Some(Dialect::ArduPilot));
        assert_eq!(Dialect::recognise(MavAutopilot::MAV_AUTOPILOT_GENERIC), None);
        assert_eq!(Dialect::recognise(MavAutopilot::MAV_AUTOPILOT_INVALID), None);
        assert_eq!(MavAutopilot::MAV_AUTOPILOT_PX4 as u8, 12);
        assert_eq!(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA as u8, 3);
    }

    #[test]
    fn mode_commands_carry_each_autopilots_numbers() {
        use ModeRequest::*;
        let set = MavCmd::MAV_CMD_DO_SET_MODE;
        assert_eq!(Dialect::Px4.mode_command(Offboard), (set, [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
        assert_eq!(Dialect::Px4.mode_command(Hold), (set, [1.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0]));
        assert_eq!(Dialect::Px4.mode_command(Land), (set, [1.0, 4.0, 6.0, 0.0, 0.0, 0.0, 0.0]));
        assert_eq!(Dialect::ArduPilot.mode_command(Offboard), (set, [1.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
        assert_eq!(Dialect::ArduPilot.mode_command(Hold), (set, [1.0, 17.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
        assert_eq!(Dialect::ArduPilot.mode_command(Land), (set, [1.0, 9.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
        for d in [Dialect::Px4, Dialect::ArduPilot] {
            assert_eq!(d.land_command().0, MavCmd::MAV_CMD_NAV_LAND);
        }
    }

    #[test]
    fn a_mode_asked_for_decodes_to_its_own_class() {
        use ModeRequest::*;
        for d in [Dialect::Px4, Dialect::ArduPilot] {
            for (want, class) in [(Offboard, ModeClass::Ours), (Hold, ModeClass::Holding), (Land, ModeClass::Landing)] {
                let (_, p) = d.mode_command(want);
                let custom = match d {
                    Dialect::Px4 => px4::custom_mode(p[1] as u32, p[2] as u32),
                    Dialect::ArduPilot => p[1] as u32,
                };
                assert_eq!(d.mode(CUSTOM, custom).class, class, "{d:?} {want:?}");
            }
        }
    }

    #[test]
    fn px4_modes_are_named_and_classified() {
        let m = |main, sub| Dialect::Px4.mode(CUSTOM, px4::custom_mode(main, sub));
        assert_eq!(m(6, 0), Mode { name: "OFFBOARD", class: ModeClass::Ours });
        assert_eq!(m(4, 3), Mode { name: "HOLD", class: ModeClass::Holding });
        // POSCTL after an offboard loss (COM_OBL_RC_ACT 0) is the failsafe holding, not a pilot.
        assert_eq!(m(3, 0), Mode { name: "POSCTL", class: ModeClass::Holding });
        assert_eq!(m(4, 6).class, ModeClass::Landing);
        assert_eq!(m(4, 5).class, ModeClass::Landing);
        for main in [1, 2, 5, 7] {
            assert_eq!(m(main, 0).class, ModeClass::Pilot, "main mode {main}");
        }
        assert_eq!(m(4, 4).class, ModeClass::Auto);
        assert_eq!(m(42, 0).class, ModeClass::Unknown);
        assert_eq!(Dialect::Px4.mode_name(CUSTOM, 42 << 16), "42.0");
        assert_eq!(Dialect::Px4.mode(MavModeFlag::empty(), 6 << 16).class, ModeClass::Unknown);
        assert_eq!(Dialect::Px4.mode_name(MavModeFlag::empty(), 6 << 16), "-");
    }

    #[test]
    fn ardupilot_modes_are_named_and_classified() {
        let m = |n| Dialect::ArduPilot.mode(CUSTOM, n);
        assert_eq!(m(4), Mode { name: "GUIDED", class: ModeClass::Ours });
        assert_eq!(m(5), Mode { name: "LOITER", class: ModeClass::Holding });
        assert_eq!(m(17), Mode { name: "BRAKE", class: ModeClass::Holding });
        assert_eq!(m(9), Mode { name: "LAND", class: ModeClass::Landing });
        assert_eq!(m(6), Mode { name: "RTL", class: ModeClass::Landing });
        assert_eq!(m(21).class, ModeClass::Landing);
        for n in [0, 1, 2, 16] {
            assert_eq!(m(n).class, ModeClass::Pilot, "mode {n}");
        }
        assert_eq!(m(3).class, ModeClass::Auto);
        assert_eq!(m(999).class, ModeClass::Unknown);
        assert_eq!(Dialect::ArduPilot.mode_name(CUSTOM, 999), "mode 999");
        // The same number means something else to the other autopilot.
        assert_eq!(Dialect::Px4.mode(CUSTOM, 4).class, ModeClass::Unknown);
        assert!(ModeClass::Holding.may_take_over() && ModeClass::Ours.may_take_over());
        assert!(!ModeClass::Pilot.may_take_over() && !ModeClass::Landing.may_take_over());
    }

    #[test]
    fn integers_travel_bytewise_to_px4_and_cast_to_ardupilot() {
        use MavParamType::*;
        let (b, c) = (ParamEncoding::Bytewise, ParamEncoding::Cast);
        // PX4: the integer's bytes in the float.
        assert_eq!(b.encode(8.0, MAV_PARAM_TYPE_INT32).to_bits(), 8);
        assert_eq!(b.encode(-1.0, MAV_PARAM_TYPE_INT32).to_bits(), u32::MAX);
        assert_eq!(b.decode(f32::from_bits(8), MAV_PARAM_TYPE_INT32), Some(8.0));
        // −1 byte-wise is a NaN float: still a number.
        assert_eq!(b.decode(f32::from_bits(u32::MAX), MAV_PARAM_TYPE_INT32), Some(-1.0));
        assert_eq!(b.decode(f32::from_bits(0xff), MAV_PARAM_TYPE_INT8), Some(-1.0));
        assert_eq!(b.decode(f32::from_bits(200), MAV_PARAM_TYPE_UINT8), Some(200.0));
        // A PX4-speaking vehicle that casts (quadform's simulator) is read as it means.
        assert_eq!(b.decode(5.0, MAV_PARAM_TYPE_INT32), Some(5.0));
        // Floats are floats either way.
        assert_eq!(b.encode(0.45, MAV_PARAM_TYPE_REAL32), 0.45);
        assert_eq!(b.decode(0.45, MAV_PARAM_TYPE_REAL32), Some(f64::from(0.45f32)));
        assert_eq!(b.decode(f32::NAN, MAV_PARAM_TYPE_REAL32), None);
        // ArduPilot: the value as a float.
        assert_eq!(c.encode(8.0, MAV_PARAM_TYPE_INT32), 8.0);
        assert_eq!(c.encode(7.6, MAV_PARAM_TYPE_INT8), 8.0);
        assert_eq!(c.decode(8.0, MAV_PARAM_TYPE_INT32), Some(8.0));
        assert_eq!(c.decode(f32::NAN, MAV_PARAM_TYPE_INT32), None);
        // Saturated to the type, never wrapped, never NaN.
        assert_eq!(c.encode(1e12, MAV_PARAM_TYPE_INT16), 32_767.0);
        assert_eq!(b.encode(f64::NAN, MAV_PARAM_TYPE_INT32).to_bits(), 0);
        // Round trips.
        for v in [0.0, 1.0, 3.0, 8.0, 127.0, -5.0, 100_000.0] {
            for e in [b, c] {
                assert_eq!(e.decode(e.encode(v, MAV_PARAM_TYPE_INT32), MAV_PARAM_TYPE_INT32), Some(v), "{e:?} {v}");
            }
        }
    }

    #[test]
    fn each_autopilot_is_asked_only_for_what_it_has() {
        let names = |d: Dialect, t| d.parameters(t).into_iter().map(|n| n.name).collect::<Vec<_>>();
        assert_eq!(names(Dialect::Px4, Some(0.3)), ["MPC_THR_HOVER", "COM_OF_LOSS_T", "COM_OBL_RC_ACT"]);
        assert_eq!(names(Dialect::Px4, None), ["MPC_THR_HOVER", "COM_OBL_RC_ACT"]);
        assert_eq!(
            names(Dialect::ArduPilot, Some(0.3)),
            ["MOT_THST_HOVER", "GUID_OPTIONS", "GUID_TIMEOUT", "FS_GCS_TIMEOUT", "FS_GCS_ENABLE"]
        );
        let ap = Dialect::ArduPilot.parameters(Some(0.3));
        assert_eq!(ap[1].want, Want::Bits(8));
        assert_eq!(ap[2].want, Want::Set(0.3));
        // The GCS heartbeat goes at 1 Hz: its failsafe waits at least 3 s.
        assert_eq!(ap[3].want, Want::Set(3.0));
        assert!(!ap[3].required);
        assert!(!Dialect::ArduPilot.may_have_gain_params() && Dialect::Px4.may_have_gain_params());
        assert!(Dialect::ArduPilot.hover_throttle_is_measured() && !Dialect::Px4.hover_throttle_is_measured());
        assert_eq!(Dialect::Px4.fallback("COM_OBL_RC_ACT", 0.0), Some("Position"));
        assert_eq!(Dialect::ArduPilot.fallback("FS_GCS_ENABLE", 5.0), Some("Land"));
        assert_eq!(Dialect::Px4.takeoff(), Takeoff::InOffboard);
        assert_eq!(Dialect::ArduPilot.takeoff(), Takeoff::Command);
        assert_eq!(Dialect::for_stack(quadform_sim::FlightStack::Quadform), Dialect::Px4);
        assert_eq!(Dialect::for_stack(quadform_sim::FlightStack::Px4), Dialect::Px4);
        assert_eq!(Dialect::for_stack(quadform_sim::FlightStack::ArduPilot), Dialect::ArduPilot);
    }
}
