//! The vehicle's MAVLink side: port plan, frames, telemetry schedule, and the per-vehicle
//! protocol node — everything a PX4 SITL instance does on the wire, without a socket.
//! The sockets and the clock are in [`crate::fleet`].

pub mod codec;
pub mod ftp;
pub mod impair;
pub mod lenient;
pub mod node;
pub mod port_plan;
pub mod signing;
pub mod telemetry;

pub use node::{GeoPoint, Outgoing, VehicleNode};
pub use port_plan::{fleet_ports, PortPlan, NETWORK_PORT_OFFSET};
pub use telemetry::LinkKind;
