//! The formation commander, `quadform fly`: pure pieces, and the shell that moves their bytes.
//!
//! - [`flight`]: the flight sequence as a state machine without sockets or clocks — MAVLink
//!   messages in, MAVLink messages out (preflight → parameters → stream → OFFBOARD → arm →
//!   formation → land), on the control core (`FormationController`, as `simulate`);
//! - [`stages`]: that sequence's stages, one file each with an entry and a tick, and the one
//!   place that says which follows which;
//! - [`dialect`]: what differs between PX4 and ArduPilot (modes, take-off, parameters and their
//!   encoding, the hover throttle's source), behind one enum;
//! - [`session`]: one vehicle over MAVLink — heartbeat, landed state, parameters (read, write
//!   and check), telemetry, and commands with ACK, timeout and retry (MAVSDK's 0.5 s × 4);
//! - [`track`]: one vehicle's state assembled from its telemetry, with the age of each part and
//!   a prediction to "now" over short gaps;
//! - [`wire`]: a control-core setpoint as MAVLink `SET_ATTITUDE_TARGET`, normalised with the
//!   vehicle's hover throttle, never carrying NaN/inf;
//! - [`timesync`]: the link's delay and the vehicle's clock from MAVLink TIMESYNC;
//! - [`link`]: connection strings (udpin:, udpout:, tcpout:, serial:) and the async links;
//! - [`status`]: the live terminal status;
//! - [`viewtap`]: the live view's frame, read from the sequence (`fly --view`);
//! - [`shell`]: the tokio shell — links, the .tlog, Ctrl-C, the tick;
//! - [`embedded`]: the mission's vehicles in the embedded simulator;
//! - [`inprocess`]: the commander and simulated vehicles in one process, on simulated time
//!   (tests, `bench --commander`).

pub mod dialect;
pub mod embedded;
pub mod flight;
pub mod inprocess;
pub mod link;
pub mod networks;
pub mod session;
pub mod shell;
pub mod stages;
pub mod status;
pub mod timesync;
pub mod track;
pub mod viewtap;
pub mod wire;
