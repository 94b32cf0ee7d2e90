//! A flight stack's parameter table as data: one row per parameter, in index order.
//!
//! The PX4 and ArduPilot stacks each list their parameters (names, MAVLink types, defaults,
//! ranges, units) in one static table ([`super::px4::TABLE`], [`super::ardupilot::TABLE`]), so
//! that what a stack calls a setting and what it defaults to is written down once, next to the
//! source it was read from. The shared autopilot logic never reads a row: a row that drives
//! shared behaviour names it with a [`Bind`] and a scale from the wire unit to SI (ArduPilot's
//! `LAND_SPEED` is cm/s, `RTL_LOIT_TIME` ms), and [`super::Params`] copies the value into its
//! typed field on every set. Rows without a binding are plain values read through the stack's
//! pure getters (`Params::px4_gains`, `Params::ardupilot_gains`), for the inner loop.
//!
//! The `quadform` stack keeps its own hand-written table (`params.rs`), unchanged.

/// A parameter's MAVLink type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParamKind {
    /// `MAV_PARAM_TYPE_INT8`.
    Int8,
    /// `MAV_PARAM_TYPE_INT16`.
    Int16,
    /// `MAV_PARAM_TYPE_INT32`.
    Int32,
    /// `MAV_PARAM_TYPE_REAL32`.
    Real32,
}

impl ParamKind {
    /// The representable range of the type.
    pub fn range(self) -> (f64, f64) {
        match self {
            ParamKind::Int8 => (f64::from(i8::MIN), f64::from(i8::MAX)),
            ParamKind::Int16 => (f64::from(i16::MIN), f64::from(i16::MAX)),
            ParamKind::Int32 => (f64::from(i32::MIN), f64::from(i32::MAX)),
            ParamKind::Real32 => (f64::from(f32::MIN), f64::from(f32::MAX)),
        }
    }

    /// True for the integer types.
    pub fn is_int(self) -> bool {
        self != ParamKind::Real32
    }
}

/// The default of a row.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Default {
    /// This value.
    Value(f64),
    /// The vehicle's hover throttle, weight / maximum thrust (this value on a profile
    /// without a thrust limit): ArduPilot's learned `MOT_THST_HOVER`.
    HoverThrottle(f64),
}

/// The shared setting a row drives, if any.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Bind {
    /// A plain value (read through a getter).
    None,
    /// The hover throttle (`MPC_THR_HOVER`, `MOT_THST_HOVER`).
    HoverThrottle,
    /// The offboard stream timeout (`COM_OF_LOSS_T`), s.
    OffboardLossTimeout,
    /// PX4's offboard-loss fallback (`COM_OBL_RC_ACT`).
    OffboardFallback,
    /// Hold before a failsafe action (`COM_FAIL_ACT_T`), s.
    FailsafeDelay,
    /// Default takeoff height, m.
    TakeoffAlt,
    /// Takeoff climb speed, m/s.
    TakeoffSpeed,
    /// Landing descent speed, m/s.
    LandSpeed,
    /// Auto-disarm after landing, s.
    DisarmLand,
    /// Auto-disarm when never taken off, s.
    DisarmPreflight,
    /// Both auto-disarm delays at once (ArduCopter's `DISARM_DELAY`), s.
    DisarmDelay,
    /// `SYS_FAILURE_EN`.
    FailureInjection,
    /// Return altitude above home, m.
    ReturnAlt,
    /// Time over home before the descent of a return, s.
    ReturnLoiter,
    /// ArduCopter `GUID_TIMEOUT`, s.
    GuidedTimeout,
    /// ArduCopter `GUID_OPTIONS` bits.
    GuidedOptions,
    /// ArduCopter `FS_GCS_ENABLE`.
    GcsFailsafe,
    /// ArduCopter `FS_GCS_TIMEOUT`, s.
    GcsFailsafeTimeout,
    /// ArduCopter `SYSID_MYGCS`.
    GcsSysid,
}

/// One parameter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamSpec {
    /// The name on the wire (≤ 16 ASCII characters).
    pub name: &'static str,
    /// The MAVLink type.
    pub kind: ParamKind,
    /// The default.
    pub default: Default,
    /// The smallest value accepted, in the wire unit.
    pub min: f64,
    /// The largest value accepted, in the wire unit.
    pub max: f64,
    /// Settable over MAVLink (false: PARAM_SET is refused, the value answered).
    pub settable: bool,
    /// The shared setting it drives.
    pub bind: Bind,
    /// Wire unit → SI factor for the binding (cm/s → m/s: 0.01).
    pub scale: f64,
    /// The unit as the stack documents it (for docs and tests).
    pub unit: &'static str,
}

/// A settable row without a binding.
pub const fn plain(
    name: &'static str,
    kind: ParamKind,
    default: f64,
    min: f64,
    max: f64,
    unit: &'static str,
) -> ParamSpec {
    ParamSpec {
        name,
        kind,
        default: Default::Value(default),
        min,
        max,
        settable: true,
        bind: Bind::None,
        scale: 1.0,
        unit,
    }
}

/// A settable row bound to a shared setting, in SI units.
pub const fn bound(
    name: &'static str,
    kind: ParamKind,
    default: f64,
    min: f64,
    max: f64,
    bind: Bind,
    unit: &'static str,
) -> ParamSpec {
    ParamSpec { name, kind, default: Default::Value(default), min, max, settable: true, bind, scale: 1.0, unit }
}

/// A settable row bound to a shared setting through a unit scale.
#[allow(clippy::too_many_arguments)]
pub const fn scaled(
    name: &'static str,
    kind: ParamKind,
    default: f64,
    min: f64,
    max: f64,
    bind: Bind,
    scale: f64,
    unit: &'static str,
) -> ParamSpec {
    ParamSpec { name, kind, default: Default::Value(default), min, max, settable: true, bind, scale, unit }
}

/// Find `name` in `table` (trailing NULs from the wire are ignored).
pub fn index_in(table: &[ParamSpec], name: &str) -> Option<usize> {
    let name = name.trim_end_matches('\0');
    table.iter().position(|s| s.name == name)
}

/// The value of row `name` in `values` (a row of `table`), or `fallback` when absent.
pub fn value_of(table: &[ParamSpec], values: &[f64], name: &str, fallback: f64) -> f64 {
    index_in(table, name).and_then(|i| values.get(i).copied()).unwrap_or(fallback)
}
