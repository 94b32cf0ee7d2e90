//! The formation commander's pieces (issue "fly", in progress).
//!
//! What is here is pure and tested, ready for the async shell to stand on:
//! - [`wire`]: a control-core setpoint as MAVLink `SET_ATTITUDE_TARGET`, normalised with the
//!   vehicle's hover throttle, never carrying NaN/inf;
//! - [`track`]: one vehicle's state assembled from its telemetry, with the age of each part and a
//!   prediction to "now" over short gaps;
//! - [`session`]: one vehicle over MAVLink — heartbeat, landed state, parameters, telemetry, and
//!   commands with ACK, timeout and retry (MAVSDK's 0.5 s × 4);
//! - [`timesync`]: MAVLink TIMESYNC for one vehicle — the link's round trip (median) and the
//!   vehicle's clock offset (from the fastest exchange), answering the vehicle's own requests.
//!
//! The shell (links, discovery, flight sequence, `quadform fly`) is not written yet.

pub mod embedded;
pub mod session;
pub mod shell;
pub mod timesync;
pub mod track;
pub mod wire;
