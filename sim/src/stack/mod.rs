//! # Flight stacks: which autopilot a simulated vehicle runs on board
//!
//! A real formation flies PX4 or ArduPilot vehicles, whose inner loops and MAVLink dialects are
//! not quadform's. A simulated vehicle therefore runs one of three stacks, chosen per mission
//! (`[vehicles] autopilot`) and by `quadform sim --autopilot`:
//!
//! - [`FlightStack::Quadform`]: quadform's own onboard backstepping attitude law (eq. 19–20)
//!   with PX4's MAVLink dialect: the paper's vehicle, the reproduction's;
//! - [`FlightStack::Px4`]: PX4's multicopter attitude and rate controllers, thrust model,
//!   SET_ATTITUDE_TARGET rules, parameters and failsafes (docs/autopilots.md);
//! - [`FlightStack::ArduPilot`]: ArduCopter's attitude and rate controllers, modes, GUIDED
//!   semantics, parameters and failsafes (docs/autopilots.md).
//!
//! This module only names the stacks; each stack's own parts live beside it, one file per
//! stack, so that what is PX4's and what is ArduPilot's is each in one place.

use std::fmt;
use std::str::FromStr;

/// The autopilot a simulated vehicle runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum FlightStack {
    /// quadform's own onboard backstepping law (eq. 19–20), PX4's dialect.
    #[default]
    Quadform,
    /// PX4's multicopter stack.
    Px4,
    /// ArduPilot's ArduCopter.
    ArduPilot,
}

impl FlightStack {
    /// Every stack, in the order help text lists them.
    pub const ALL: [FlightStack; 3] = [FlightStack::Quadform, FlightStack::Px4, FlightStack::ArduPilot];

    /// The name missions and the command line use.
    pub fn name(self) -> &'static str {
        match self {
            FlightStack::Quadform => "quadform",
            FlightStack::Px4 => "px4",
            FlightStack::ArduPilot => "ardupilot",
        }
    }
}

impl fmt::Display for FlightStack {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An unknown stack name.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UnknownStack(pub String);

impl fmt::Display for UnknownStack {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "unknown autopilot \"{}\" (expected one of: quadform, px4, ardupilot)", self.0)
    }
}

impl std::error::Error for UnknownStack {}

impl FromStr for FlightStack {
    type Err = UnknownStack;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        FlightStack::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| UnknownStack(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_names_are_refused() {
        for k in FlightStack::ALL {
            assert_eq!(k.name().parse::<FlightStack>(), Ok(k));
        }
        assert!("PX4 ".parse::<FlightStack>().is_err());
        assert_eq!(FlightStack::default(), FlightStack::Quadform);
    }
}
