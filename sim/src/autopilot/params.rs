//! The autopilot's parameters, as a ground station lists, reads and sets them.
//!
//! A fixed table, not a map: the MAVLink parameter protocol addresses parameters by index as
//! well as by name, so the index order must never change while the vehicle runs, and every
//! parameter has one type (the PARAM_VALUE `param_type`). Names are PX4's where PX4 has the
//! parameter, so that scripts written for PX4 SITL work unchanged; simulator-only parameters
//! start with `QF_`. Values are typed Rust fields inside the crate; on the wire they are
//! `f32` (see [`ParamValue`]). Every set is validated, so the rest of the autopilot can rely on
//! the values being in range.
//!
//! This table is the `quadform` stack's. The `px4` and `ardupilot` stacks list their own
//! parameters ([`super::px4::TABLE`], [`super::ardupilot::TABLE`], rows as data in
//! [`super::table`]); [`Params::for_stack`] builds them, [`Params::value`]/[`Params::assign`]
//! address whichever table the stack has, and the rows that drive shared behaviour are copied
//! into the typed fields below on every set.
//!
//! | index | name | default | unit | settable |
//! |---|---|---|---|---|
//! | 0 | `MPC_THR_HOVER` | weight / thrust max (ideal: 0.5) | norm | yes, [0.01, 1] |
//! | 1 | `COM_OF_LOSS_T` | 1.0 | s | yes, [0.1, 60] |
//! | 2 | `COM_OBL_ACT` | 1 (int) | – | yes, 0 = land at once, 1 = hold `COM_FAIL_ACT_T` then land |
//! | 3 | `COM_FAIL_ACT_T` | 5.0 | s | yes, [0, 25] |
//! | 4 | `MIS_TAKEOFF_ALT` | 2.5 | m | yes, [0.1, 80] |
//! | 5 | `MPC_TKO_SPEED` | 1.5 | m/s | yes, [0.1, 5] |
//! | 6 | `MPC_LAND_SPEED` | 0.7 | m/s | yes, [0.1, 1] |
//! | 7 | `COM_DISARM_LAND` | 2.0 | s | yes, [−1, 20], ≤ 0 disables |
//! | 8 | `COM_DISARM_PRFLT` | 10.0 | s | yes, [−1, 60], ≤ 0 disables |
//! | 9 | `QF_MASS_KG` | airframe | kg | read-only |
//! | 10–12 | `QF_IXX`, `QF_IYY`, `QF_IZZ` | airframe | kg·m² | read-only |
//! | 13 | `QF_T2W` | thrust max / weight (ideal: 0 = unlimited) | – | read-only |
//! | 14 | `QF_ATT_K3` | the gains given | 1/s | yes, [1, 500] |
//! | 15 | `QF_ATT_K4` | the gains given | N·m·s/rad | yes, [0.01, 1] × J_min · 1000 Hz |
//! | 16 | `SYS_FAILURE_EN` | 0 (int) | – | yes, 1 = MAV_CMD_INJECT_FAILURE accepted (as PX4) |

use std::fmt;

use super::ardupilot::{self, GcsFailsafe};
use super::px4::{self, OffboardFallback};
use super::table::{self, Bind, ParamKind, ParamSpec};
use crate::attitude::AttitudeGains;
use crate::profile::{Airframe, Profile};
use crate::stack::{ArduPilotGains, FlightStack, Px4Gains};
use crate::vehicle::ATTITUDE_LAW_RATE_HZ;

/// The longest parameter name MAVLink carries (`param_id` is `char[16]`).
pub const PARAM_NAME_MAX_LEN: usize = 16;

/// `MAV_PARAM_TYPE_INT8`.
pub const MAV_PARAM_TYPE_INT8: u8 = 2;
/// `MAV_PARAM_TYPE_INT16`.
pub const MAV_PARAM_TYPE_INT16: u8 = 4;
/// `MAV_PARAM_TYPE_INT32`.
pub const MAV_PARAM_TYPE_INT32: u8 = 6;
/// `MAV_PARAM_TYPE_REAL32`.
pub const MAV_PARAM_TYPE_REAL32: u8 = 9;

/// A parameter value with its type, as PARAM_VALUE carries it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue {
    /// An 8-bit integer parameter (`MAV_PARAM_TYPE_INT8`, ArduPilot's `AP_Int8`).
    Int8(i8),
    /// A 16-bit integer parameter (`MAV_PARAM_TYPE_INT16`, ArduPilot's `AP_Int16`).
    Int16(i16),
    /// An integer parameter (`MAV_PARAM_TYPE_INT32`).
    Int32(i32),
    /// A float parameter (`MAV_PARAM_TYPE_REAL32`).
    Real32(f32),
}

impl ParamValue {
    /// The value as a number (an integer converted, as a C cast would).
    pub fn as_f32(self) -> f32 {
        match self {
            ParamValue::Int8(i) => f32::from(i),
            ParamValue::Int16(i) => f32::from(i),
            ParamValue::Int32(i) => i as f32,
            ParamValue::Real32(f) => f,
        }
    }

    /// The `MAV_PARAM_TYPE` of the value.
    pub fn mav_param_type(self) -> u8 {
        match self {
            ParamValue::Int8(_) => MAV_PARAM_TYPE_INT8,
            ParamValue::Int16(_) => MAV_PARAM_TYPE_INT16,
            ParamValue::Int32(_) => MAV_PARAM_TYPE_INT32,
            ParamValue::Real32(_) => MAV_PARAM_TYPE_REAL32,
        }
    }

    /// The `param_value` field as PX4 fills it: an integer's bytes copied into the float
    /// (`MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE`, what QGroundControl and MAVSDK expect
    /// from PX4); a float as itself.
    pub fn to_bytewise_f32(self) -> f32 {
        match self {
            // The MAVLink parameter protocol's byte-wise union: the integer in the low bytes,
            // sign-extended as the C union of an int8/int16 with an int32 would not be, so
            // zero-extended (what QGroundControl writes and reads).
            ParamValue::Int8(i) => f32::from_bits(u32::from(i as u8)),
            ParamValue::Int16(i) => f32::from_bits(u32::from(i as u16)),
            ParamValue::Int32(i) => f32::from_bits(i as u32),
            ParamValue::Real32(f) => f,
        }
    }

    /// Decode a byte-wise `param_value` of the given `MAV_PARAM_TYPE` (`None` for a type this
    /// vehicle has no parameters of).
    pub fn from_bytewise_f32(raw: f32, mav_param_type: u8) -> Option<ParamValue> {
        match mav_param_type {
            MAV_PARAM_TYPE_INT8 => Some(ParamValue::Int8(raw.to_bits() as u8 as i8)),
            MAV_PARAM_TYPE_INT16 => Some(ParamValue::Int16(raw.to_bits() as u16 as i16)),
            MAV_PARAM_TYPE_INT32 => Some(ParamValue::Int32(raw.to_bits() as i32)),
            MAV_PARAM_TYPE_REAL32 => Some(ParamValue::Real32(raw)),
            _ => None,
        }
    }
}

/// Why a parameter could not be set.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ParamError {
    /// No parameter has that name.
    Unknown,
    /// The parameter describes the simulated vehicle and cannot change while it runs.
    ReadOnly,
    /// The value is not acceptable; the message says why (≤ 50 characters, STATUSTEXT-ready).
    OutOfRange(String),
    /// PARAM_SET's `param_type` is not the parameter's (PX4: "param types mismatch").
    TypeMismatch,
}

impl ParamError {
    /// A sentence for the STATUSTEXT that answers a refused PARAM_SET of `name`, in the words
    /// of `stack`, at most [`super::STATUS_TEXT_MAX_LEN`] bytes (the name is cut, never the
    /// reason).
    pub fn status_text(&self, stack: FlightStack, name: &str) -> String {
        let name: String = name.chars().filter(|c| c.is_ascii_graphic()).take(PARAM_NAME_MAX_LEN).collect();
        let text = match (self, stack) {
            (ParamError::OutOfRange(why), _) => why.clone(),
            (ParamError::Unknown, FlightStack::ArduPilot) => format!("Unknown parameter {name}"),
            (ParamError::Unknown, _) => format!("[pm] unknown param: {name}"),
            (ParamError::ReadOnly, FlightStack::ArduPilot) => format!("Param write denied ({name})"),
            (ParamError::ReadOnly, _) => format!("[pm] {name} is read-only"),
            (ParamError::TypeMismatch, _) => format!("[pm] param types mismatch param: {name}"),
        };
        super::truncate_text(text)
    }
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamError::Unknown => f.write_str("unknown parameter"),
            ParamError::ReadOnly => f.write_str("parameter is read-only"),
            ParamError::OutOfRange(why) => write!(f, "value out of range: {why}"),
            ParamError::TypeMismatch => f.write_str("parameter type mismatch"),
        }
    }
}

impl std::error::Error for ParamError {}

/// The parameter names, in index order.
pub const PARAM_NAMES: [&str; PARAM_COUNT] = [
    "MPC_THR_HOVER",
    "COM_OF_LOSS_T",
    "COM_OBL_ACT",
    "COM_FAIL_ACT_T",
    "MIS_TAKEOFF_ALT",
    "MPC_TKO_SPEED",
    "MPC_LAND_SPEED",
    "COM_DISARM_LAND",
    "COM_DISARM_PRFLT",
    "QF_MASS_KG",
    "QF_IXX",
    "QF_IYY",
    "QF_IZZ",
    "QF_T2W",
    "QF_ATT_K3",
    "QF_ATT_K4",
    "SYS_FAILURE_EN",
];

/// How many parameters there are.
pub const PARAM_COUNT: usize = 17;

/// What to do when the offboard stream is lost (`COM_OBL_ACT`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OffboardLossAction {
    /// 0: land at once.
    Land,
    /// 1: hold for `COM_FAIL_ACT_T`, then land.
    HoldThenLand,
}

/// The parameter values, typed.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// `MPC_THR_HOVER`: the normalised thrust that holds the vehicle's weight.
    pub hover_throttle: f64,
    /// `COM_OF_LOSS_T`: offboard stream timeout, s.
    pub offboard_loss_timeout_s: f64,
    /// `COM_OBL_ACT`.
    pub offboard_loss_action: OffboardLossAction,
    /// `COM_FAIL_ACT_T`: time held in Hold before the failsafe lands, s.
    pub failsafe_hold_s: f64,
    /// `MIS_TAKEOFF_ALT`: default takeoff height, m.
    pub takeoff_alt_m: f64,
    /// `MPC_TKO_SPEED`: takeoff climb speed, m/s.
    pub takeoff_speed_mps: f64,
    /// `MPC_LAND_SPEED`: landing descent speed, m/s.
    pub land_speed_mps: f64,
    /// `COM_DISARM_LAND`: auto-disarm delay after landing, s (≤ 0: never).
    pub disarm_land_s: f64,
    /// `COM_DISARM_PRFLT`: auto-disarm delay when armed but never taken off, s (≤ 0: never).
    pub disarm_preflight_s: f64,
    /// `QF_ATT_K3`, `QF_ATT_K4`: the onboard attitude law's gains.
    pub attitude_gains: AttitudeGains,
    /// `SYS_FAILURE_EN`: failure injection (MAV_CMD_INJECT_FAILURE) allowed.
    pub failure_injection: bool,
    /// `px4`: `COM_OBL_RC_ACT`, the offboard-loss fallback.
    pub offboard_fallback: OffboardFallback,
    /// Return altitude above home (`RTL_RETURN_ALT`, `RTL_ALT`), m.
    pub return_alt_m: f64,
    /// Time over home before a return descends (`RTL_LAND_DELAY`, `RTL_LOIT_TIME`), s.
    pub return_loiter_s: f64,
    /// `ardupilot`: `GUID_TIMEOUT`, s.
    pub guided_timeout_s: f64,
    /// `ardupilot`: `GUID_OPTIONS`.
    pub guided_options: u32,
    /// `ardupilot`: `FS_GCS_ENABLE`.
    pub gcs_failsafe: GcsFailsafe,
    /// `ardupilot`: `FS_GCS_TIMEOUT`, s.
    pub gcs_failsafe_timeout_s: f64,
    /// `ardupilot`: `SYSID_MYGCS`, the ground station whose heartbeat counts.
    pub gcs_sysid: u8,
    stack: FlightStack,
    /// `px4`/`ardupilot`: the value of every row of the stack's table, in its wire unit.
    values: Vec<f64>,
    revision: u64,
    mass_kg: f64,
    inertia_kgm2: [f64; 3],
    thrust_to_weight: f64,
}

impl Params {
    /// The defaults for this vehicle.
    pub fn new(airframe: &Airframe, profile: &Profile, gains: AttitudeGains) -> Self {
        let weight = airframe.weight_n();
        let limited = profile.thrust_max_n.is_finite() && profile.thrust_max_n > 0.0 && weight > 0.0;
        let (hover_throttle, thrust_to_weight) = if limited {
            ((weight / profile.thrust_max_n).clamp(0.01, 1.0), profile.thrust_max_n / weight)
        } else {
            (0.5, 0.0)
        };
        Self {
            hover_throttle,
            offboard_loss_timeout_s: 1.0,
            offboard_loss_action: OffboardLossAction::HoldThenLand,
            failsafe_hold_s: 5.0,
            takeoff_alt_m: 2.5,
            takeoff_speed_mps: 1.5,
            land_speed_mps: 0.7,
            disarm_land_s: 2.0,
            disarm_preflight_s: 10.0,
            attitude_gains: gains,
            failure_injection: false,
            offboard_fallback: OffboardFallback::Position,
            return_alt_m: 60.0,
            return_loiter_s: 0.0,
            guided_timeout_s: 3.0,
            guided_options: 0,
            gcs_failsafe: GcsFailsafe::Disabled,
            gcs_failsafe_timeout_s: 5.0,
            gcs_sysid: 255,
            stack: FlightStack::Quadform,
            values: Vec::new(),
            revision: 0,
            mass_kg: airframe.mass_kg,
            inertia_kgm2: [airframe.inertia_kgm2.x, airframe.inertia_kgm2.y, airframe.inertia_kgm2.z],
            thrust_to_weight,
        }
    }

    /// The defaults of `stack` for this vehicle (the `quadform` stack: [`Params::new`]).
    pub fn for_stack(stack: FlightStack, airframe: &Airframe, profile: &Profile, gains: AttitudeGains) -> Self {
        let mut p = Self::new(airframe, profile, gains);
        p.stack = stack;
        let learned = p.hover_throttle;
        let limited = p.thrust_to_weight > 0.0;
        // What ArduCopter learns: the collective that holds this vehicle's weight on its stack
        // (weight / maximum thrust; on a profile without a thrust limit the stack's thrust
        // scale, 2 × weight, makes it 0.5).
        let true_hover = crate::stack::hover_throttle(stack, airframe, profile).filter(|h| h.is_finite());
        let rows = stack_table(stack);
        p.values = rows
            .iter()
            .map(|r| match r.default {
                table::Default::Value(v) => v,
                table::Default::HoverThrottle(d) => match true_hover {
                    Some(h) => h.clamp(r.min, r.max),
                    None if limited => learned.clamp(r.min, r.max),
                    None => d,
                },
            })
            .collect();
        for i in 0..rows.len() {
            p.apply(i);
        }
        p.revision = 0;
        p
    }

    /// The stack whose parameters these are.
    pub fn stack(&self) -> FlightStack {
        self.stack
    }

    /// Counts successful sets: a reader of the getters reads again when it changes.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    /// How many parameters the stack lists.
    pub fn count(&self) -> usize {
        match self.stack {
            FlightStack::Quadform => PARAM_COUNT,
            s => stack_table(s).len(),
        }
    }

    /// The stack's table (empty for `quadform`, whose table is [`PARAM_NAMES`]).
    pub fn table(&self) -> &'static [ParamSpec] {
        stack_table(self.stack)
    }

    /// The index of `name` in this stack's list.
    pub fn find(&self, name: &str) -> Option<usize> {
        match self.stack {
            FlightStack::Quadform => Self::index_of(name),
            s => table::index_in(stack_table(s), name),
        }
    }

    /// Name and value of parameter `i` in this stack's list.
    pub fn value(&self, i: usize) -> Option<(&'static str, ParamValue)> {
        if self.stack == FlightStack::Quadform {
            return self.get(i);
        }
        let row = self.table().get(i)?;
        let v = *self.values.get(i)?;
        Some((row.name, typed(row.kind, v)))
    }

    /// Set parameter `i` of this stack's list to the number `value`. `quadform`: as
    /// [`Params::set`]. `px4`: an integer parameter needs an integral value. `ardupilot`: an
    /// integer parameter is rounded, as `AP_Param::set_float` rounds. Refused outside the
    /// row's range, with a sentence that says the range.
    pub fn assign(&mut self, i: usize, value: f32) -> Result<(), ParamError> {
        if self.stack == FlightStack::Quadform {
            self.set(i, value)?;
            self.revision += 1;
            return Ok(());
        }
        let row = *self.table().get(i).ok_or(ParamError::Unknown)?;
        if !row.settable {
            return Err(ParamError::ReadOnly);
        }
        let name = row.name;
        if !value.is_finite() {
            return Err(ParamError::OutOfRange(format!("{name}: not a number")));
        }
        let mut v = f64::from(value);
        if row.kind.is_int() {
            if self.stack == FlightStack::ArduPilot {
                v = v.round();
            } else if v.fract() != 0.0 {
                return Err(ParamError::OutOfRange(format!("{name} takes whole numbers")));
            }
        }
        if !(row.min..=row.max).contains(&v) {
            return Err(ParamError::OutOfRange(format!("{name} must be {} to {}", num(row.min), num(row.max))));
        }
        if row.bind == Bind::OffboardFallback && OffboardFallback::from_param(v as i64).is_none() {
            return Err(ParamError::OutOfRange(format!("{name} 2 (Stabilized) needs sticks")));
        }
        if let Some(slot) = self.values.get_mut(i) {
            *slot = v;
        }
        self.apply(i);
        self.revision += 1;
        Ok(())
    }

    /// The PX4 inner loop's gains as the parameters say now (`None` unless this is the `px4`
    /// stack): every field from its row ([`px4::gains_from_values`]). The autopilot hands them
    /// to the vehicle's inner loop whenever [`Params::revision`] changes.
    pub fn px4_gains(&self) -> Option<Px4Gains> {
        (self.stack == FlightStack::Px4).then(|| px4::gains_from_values(&self.values))
    }

    /// The ArduCopter inner loop's gains as the parameters say now (`None` unless `ardupilot`):
    /// every field from its row ([`ardupilot::gains_from_values`]), `GUID_OPTIONS` included.
    pub fn ardupilot_gains(&self) -> Option<ArduPilotGains> {
        (self.stack == FlightStack::ArduPilot).then(|| ardupilot::gains_from_values(&self.values))
    }

    /// `ardupilot`: make `SYSID_THISMAV` say `system_id` (the node's, fixed at boot).
    pub fn set_system_id(&mut self, system_id: u8) {
        if let Some(i) = table::index_in(self.table(), "SYSID_THISMAV") {
            if let Some(slot) = self.values.get_mut(i) {
                *slot = f64::from(system_id);
            }
        }
    }

    /// Copy row `i`'s value into the shared setting it drives.
    fn apply(&mut self, i: usize) {
        let (Some(row), Some(&v)) = (self.table().get(i), self.values.get(i)) else { return };
        let si = v * row.scale;
        match row.bind {
            Bind::None => {}
            Bind::HoverThrottle => self.hover_throttle = si,
            Bind::OffboardLossTimeout => self.offboard_loss_timeout_s = si,
            Bind::OffboardFallback => {
                if let Some(a) = OffboardFallback::from_param(v as i64) {
                    self.offboard_fallback = a;
                }
            }
            Bind::FailsafeDelay => self.failsafe_hold_s = si,
            Bind::TakeoffAlt => self.takeoff_alt_m = si,
            Bind::TakeoffSpeed => self.takeoff_speed_mps = si,
            Bind::LandSpeed => self.land_speed_mps = si,
            Bind::DisarmLand => self.disarm_land_s = si,
            Bind::DisarmPreflight => self.disarm_preflight_s = si,
            Bind::DisarmDelay => {
                self.disarm_land_s = si;
                self.disarm_preflight_s = si;
            }
            Bind::FailureInjection => self.failure_injection = v != 0.0,
            Bind::ReturnAlt => self.return_alt_m = si,
            Bind::ReturnLoiter => self.return_loiter_s = si,
            Bind::GuidedTimeout => self.guided_timeout_s = si,
            Bind::GuidedOptions => self.guided_options = v as u32,
            Bind::GcsFailsafe => {
                if let Some(a) = GcsFailsafe::from_param(v as i64) {
                    self.gcs_failsafe = a;
                }
            }
            Bind::GcsFailsafeTimeout => self.gcs_failsafe_timeout_s = si,
            Bind::GcsSysid => self.gcs_sysid = v.clamp(0.0, 255.0) as u8,
        }
    }

    /// The index of the parameter called `name` (trailing NULs from the wire are ignored).
    pub fn index_of(name: &str) -> Option<usize> {
        let name = name.trim_end_matches('\0');
        PARAM_NAMES.iter().position(|n| *n == name)
    }

    /// Name and value of parameter `i`.
    pub fn get(&self, i: usize) -> Option<(&'static str, ParamValue)> {
        let real = |v: f64| ParamValue::Real32(v as f32);
        let value = match i {
            0 => real(self.hover_throttle),
            1 => real(self.offboard_loss_timeout_s),
            2 => ParamValue::Int32(match self.offboard_loss_action {
                OffboardLossAction::Land => 0,
                OffboardLossAction::HoldThenLand => 1,
            }),
            3 => real(self.failsafe_hold_s),
            4 => real(self.takeoff_alt_m),
            5 => real(self.takeoff_speed_mps),
            6 => real(self.land_speed_mps),
            7 => real(self.disarm_land_s),
            8 => real(self.disarm_preflight_s),
            9 => real(self.mass_kg),
            10..=12 => real(self.inertia_kgm2[i - 10]),
            13 => real(self.thrust_to_weight),
            14 => real(self.attitude_gains.k3),
            15 => real(self.attitude_gains.k4),
            16 => ParamValue::Int32(i32::from(self.failure_injection)),
            _ => return None,
        };
        Some((PARAM_NAMES[i], value))
    }

    /// Set parameter `i` to the number `value` (an integer parameter needs an integral value).
    pub fn set(&mut self, i: usize, value: f32) -> Result<(), ParamError> {
        if i >= PARAM_COUNT {
            return Err(ParamError::Unknown);
        }
        if (9..=13).contains(&i) {
            return Err(ParamError::ReadOnly);
        }
        let name = PARAM_NAMES[i];
        if !value.is_finite() {
            return Err(ParamError::OutOfRange(format!("{name} must be finite")));
        }
        let v = f64::from(value);
        let within = |lo: f64, hi: f64| -> Result<f64, ParamError> {
            if (lo..=hi).contains(&v) {
                Ok(v)
            } else {
                Err(ParamError::OutOfRange(format!("{name} not in [{lo}, {hi}]")))
            }
        };
        match i {
            0 => self.hover_throttle = within(0.01, 1.0)?,
            1 => self.offboard_loss_timeout_s = within(0.1, 60.0)?,
            2 => {
                self.offboard_loss_action = if value == 0.0 {
                    OffboardLossAction::Land
                } else if value == 1.0 {
                    OffboardLossAction::HoldThenLand
                } else {
                    return Err(ParamError::OutOfRange(format!("{name} must be 0 or 1")));
                }
            }
            3 => self.failsafe_hold_s = within(0.0, 25.0)?,
            4 => self.takeoff_alt_m = within(0.1, 80.0)?,
            5 => self.takeoff_speed_mps = within(0.1, 5.0)?,
            6 => self.land_speed_mps = within(0.1, 1.0)?,
            7 => self.disarm_land_s = within(-1.0, 20.0)?,
            8 => self.disarm_preflight_s = within(-1.0, 60.0)?,
            14 => self.attitude_gains.k3 = within(K3_MIN_PER_S, K3_MAX_PER_S)?,
            15 => {
                let max = self.k4_max();
                let min = K4_MIN_FRACTION * max;
                if !(v >= min && v <= max && max > 0.0) {
                    return Err(ParamError::OutOfRange(format!("{name} not in [{min:.3}, {max:.3}]")));
                }
                self.attitude_gains.k4 = v;
            }
            16 => {
                self.failure_injection = if value == 0.0 {
                    false
                } else if value == 1.0 {
                    true
                } else {
                    return Err(ParamError::OutOfRange(format!("{name} must be 0 or 1")));
                }
            }
            _ => return Err(ParamError::Unknown),
        }
        Ok(())
    }

    /// The largest `k4` accepted: `J_min · f_law`, so that one step of the 1 kHz attitude law
    /// never removes more than the whole rate error about the lightest axis (`k4 Δt / J ≤ 1`);
    /// above that the discrete rate loop oscillates.
    pub fn k4_max(&self) -> f64 {
        let j_min = self.inertia_kgm2.iter().copied().fold(f64::INFINITY, f64::min);
        if j_min.is_finite() && j_min > 0.0 {
            j_min * ATTITUDE_LAW_RATE_HZ
        } else {
            0.0
        }
    }
}

/// The table of a stack (empty for `quadform`).
fn stack_table(stack: FlightStack) -> &'static [ParamSpec] {
    match stack {
        FlightStack::Quadform => &[],
        FlightStack::Px4 => px4::TABLE,
        FlightStack::ArduPilot => ardupilot::TABLE,
    }
}

/// A row's value with its type.
fn typed(kind: ParamKind, v: f64) -> ParamValue {
    match kind {
        ParamKind::Int8 => ParamValue::Int8(v as i8),
        ParamKind::Int16 => ParamValue::Int16(v as i16),
        ParamKind::Int32 => ParamValue::Int32(v as i32),
        ParamKind::Real32 => ParamValue::Real32(v as f32),
    }
}

/// A bound as a person writes it (no trailing zeros).
fn num(v: f64) -> String {
    let s = format!("{v:.4}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// True for the indices of `QF_ATT_K3` and `QF_ATT_K4`, the parameters that retune the
/// vehicle's attitude law.
pub fn is_attitude_gain(index: usize) -> bool {
    index == 14 || index == 15
}

/// The largest `k3` accepted, 1/s: half the attitude law's rate, so that the attitude error
/// loop stays well inside the discrete law's bandwidth.
pub const K3_MAX_PER_S: f64 = 0.5 * ATTITUDE_LAW_RATE_HZ;

/// The smallest `k3` accepted, 1/s: slower than this the vehicle barely holds its attitude.
pub const K3_MIN_PER_S: f64 = 1.0;

/// The smallest `k4` accepted, as a fraction of [`Params::k4_max`]: a rate loop with less
/// damping than this no longer follows the attitude loop.
pub const K4_MIN_FRACTION: f64 = 0.01;

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> Params {
        let a = Airframe::paper();
        Params::new(&a, &Profile::realistic(&a, 2.5), AttitudeGains::default())
    }

    #[test]
    fn names_fit_mavlink_and_are_unique() {
        for (i, n) in PARAM_NAMES.iter().enumerate() {
            assert!(n.len() <= PARAM_NAME_MAX_LEN && n.is_ascii(), "{n}");
            assert_eq!(Params::index_of(n), Some(i));
        }
        assert_eq!(Params::index_of("COM_OBL_ACT\0\0\0"), Some(2));
        assert_eq!(Params::index_of("com_obl_act"), None);
        let p = params();
        assert!(p.get(PARAM_COUNT).is_none());
        for (i, name) in PARAM_NAMES.iter().enumerate() {
            assert_eq!(p.get(i).map(|(n, _)| n), Some(*name));
        }
    }

    #[test]
    fn defaults_follow_the_vehicle() {
        let p = params();
        assert!((p.hover_throttle - 0.4).abs() < 1e-12);
        assert_eq!(p.get(13), Some(("QF_T2W", ParamValue::Real32(2.5))));
        assert_eq!(p.get(9), Some(("QF_MASS_KG", ParamValue::Real32(0.6))));
        let ideal = Params::new(&Airframe::paper(), &Profile::ideal(), AttitudeGains::default());
        assert_eq!(ideal.hover_throttle, 0.5);
        assert_eq!(ideal.get(13), Some(("QF_T2W", ParamValue::Real32(0.0))));
    }

    #[test]
    fn int_params_need_integral_values() {
        let mut p = params();
        assert!(matches!(p.set(2, 0.5), Err(ParamError::OutOfRange(_))));
        assert!(matches!(p.set(2, 2.0), Err(ParamError::OutOfRange(_))));
        assert_eq!(p.set(2, 0.0), Ok(()));
        assert_eq!(p.offboard_loss_action, OffboardLossAction::Land);
        assert_eq!(p.get(2), Some(("COM_OBL_ACT", ParamValue::Int32(0))));
    }

    #[test]
    fn gain_limits() {
        let mut p = params();
        assert!((p.k4_max() - 40.0).abs() < 1e-9, "{}", p.k4_max());
        assert!(p.set(15, 40.5).is_err());
        assert!(p.set(15, 0.0).is_err());
        assert!(p.set(15, 0.39).is_err());
        assert!(p.set(14, 0.5).is_err());
        assert!(p.set(14, -1.0).is_err());
        assert!(p.set(14, 501.0).is_err());
        assert!(p.set(14, f32::NAN).is_err());
        assert_eq!(p.set(15, 20.0), Ok(()));
        assert_eq!(p.attitude_gains.k4, 20.0);
    }

    #[test]
    fn bytewise_encoding_round_trips() {
        for v in [ParamValue::Int32(1), ParamValue::Int32(-7), ParamValue::Real32(0.7)] {
            let raw = v.to_bytewise_f32();
            assert_eq!(ParamValue::from_bytewise_f32(raw, v.mav_param_type()), Some(v));
        }
        assert_eq!(ParamValue::Int32(3).as_f32(), 3.0);
        assert_eq!(ParamValue::from_bytewise_f32(1.0, 1), None);
    }

    #[test]
    fn out_of_range_messages_fit_a_statustext() {
        let mut p = params();
        for i in 0..PARAM_COUNT {
            if let Err(ParamError::OutOfRange(m)) = p.set(i, 1e9) {
                assert!(m.len() <= 50, "{m}");
            }
        }
    }
}
