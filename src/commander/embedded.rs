//! The embedded simulator: a mission's vehicles as MAVLink endpoints, the same code as
//! `quadform sim`, for `quadform fly` without `--connect`.

use quadform_sim::autopilot::Autopilot;
use quadform_sim::link::{GeoPoint, VehicleNode};

use crate::lockstep::vehicles_for;
use crate::mission::Mission;

/// One simulated vehicle per mission vehicle, where the mission places it, with its airframe,
/// profile, gains and ground, in the mission's wind and reporting through its sensor noise
/// (`[world]`, `[sensors]`: the same streams as `simulate`'s).
pub fn mission_nodes(m: &Mission, home: GeoPoint) -> Vec<VehicleNode> {
    vehicles_for(m)
        .into_iter()
        .zip(&m.vehicles)
        .map(|(vehicle, v)| {
            let autopilot = Autopilot::for_stack(vehicle.stack(), &m.airframe, &m.profile, m.attitude_gains);
            VehicleNode::new(v.system_id, vehicle, autopilot, home, 0.0).on_network(v.network)
        })
        .collect()
}
