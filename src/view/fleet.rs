//! The simulator's side of the live view (`quadform sim --view`): one [`Frame`] from the
//! simulated vehicles themselves — where each truly is, its attitude, the thrust its motors
//! make, its autopilot's mode and arming — and the [`Scene`] they fly in.
//!
//! The sim crate hands the vehicles out, borrowed, through its loop's observer
//! (`quadform_sim::fleet::Observer`) and knows nothing of the view; this module turns them into
//! the model `fly --view` and a replay fill (`view::model`), so the page is the same page. It
//! shows only what the simulator knows: no slots, no formation centre, no formation error
//! (whatever flies its vehicles keeps its mission and its clock to itself); a vehicle's link age
//! is that of the last HEARTBEAT it heard from a ground station or commander. With `--mission`,
//! the scene has that mission's links and limits.
//! Pure: vehicles in, a frame out; the shell (`commands::sim`) publishes it.

use quadform_sim::autopilot::FlightMode;
use quadform_sim::link::VehicleNode;

use super::model::{closest_so_far, latest_events, xyz, Closest, Frame, Scene, VehicleFrame, LIVE_EVENTS};
use crate::commander::flight::Event;

/// The scene of a simulated fleet: `mission`'s (links, limits, leader, name) when the vehicles
/// were made from one, else their ids and the first vehicle's limits.
pub fn scene(nodes: &[VehicleNode], mission: Option<&crate::mission::Mission>, source: String) -> Scene {
    if let Some(m) = mission {
        return Scene::for_mission(m, "live", source);
    }
    let finite = |x: f64| Some(x).filter(|x| x.is_finite());
    let profile = nodes.first().map(|n| n.vehicle.profile);
    Scene {
        mode: "live",
        name: format!("quadform sim: {} vehicles", nodes.len()),
        source,
        vehicle_ids: nodes.iter().map(|n| n.system_id).collect(),
        thrust_max_n: profile.and_then(|p| finite(p.thrust_max_n)),
        tilt_max_deg: profile.and_then(|p| finite(p.tilt_max_rad.to_degrees())),
        ..Scene::default()
    }
}

/// What the view remembers between frames: each vehicle's last mode and arming (to note their
/// changes as events), the events, the closest pair so far.
#[derive(Debug, Default)]
pub struct FleetView {
    last: Vec<Option<(FlightMode, bool)>>,
    events: Vec<Event>,
    closest: Option<Closest>,
}

impl FleetView {
    /// The frame of `nodes` at simulated time `now_s`.
    pub fn frame(&mut self, now_s: f64, nodes: &[VehicleNode]) -> Frame {
        self.last.resize(nodes.len(), None);
        let vehicles: Vec<VehicleFrame> = nodes
            .iter()
            .zip(&mut self.last)
            .map(|(n, last)| {
                let (mode, armed) = (n.autopilot.mode(), n.autopilot.armed());
                if let Some((was_mode, was_armed)) = *last {
                    let mut event = |text: String| {
                        self.events.push(Event { t_s: now_s, vehicle: Some(n.system_id), text });
                    };
                    if was_mode != mode {
                        event(format!("mode {mode}"));
                    }
                    if was_armed != armed {
                        event(if armed { "armed" } else { "disarmed" }.to_string());
                    }
                }
                *last = Some((mode, armed));
                let s = &n.vehicle.state;
                VehicleFrame {
                    id: n.system_id,
                    position_m: Some(xyz(&s.position_m)).filter(|p| p.iter().all(|x| x.is_finite())),
                    telemetry_ms: Some((now_s * 1000.0).max(0.0) as u32),
                    slot_m: None,
                    mode: mode.name().to_string(),
                    armed,
                    link_age_s: n.heard_heartbeat().map(|h| (now_s - h.at_s).max(0.0)),
                    error_m: None,
                    present: true,
                    thrust_n: Some(n.vehicle.wrench.thrust_n),
                    tilt_deg: Some(quadform_sim::frame::tilt_rad(&s.attitude).to_degrees()),
                }
            })
            .collect();
        self.closest = closest_so_far(self.closest, now_s, &vehicles);
        Frame {
            t_s: now_s,
            mission_t_s: None,
            stage: "sim".to_string(),
            formation_error_m: None,
            centre_m: None,
            closest: self.closest,
            vehicles,
            phases: Vec::new(),
            events: latest_events(&self.events, LIVE_EVENTS),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use quadform_sim::autopilot::Autopilot;
    use quadform_sim::link::GeoPoint;
    use quadform_sim::{Airframe, AttitudeGains, Ground, Profile, RigidBodyState, Vehicle};

    fn nodes(n: usize) -> Vec<VehicleNode> {
        let airframe = Airframe::paper();
        let profile = Profile::realistic(&airframe, 2.5);
        (0..n)
            .map(|i| {
                let at = RigidBodyState::at_rest(Vector3::new(0.0, 2.0 * i as f64, 0.0));
                let v = Vehicle::new(airframe, profile, AttitudeGains::default(), at, Some(Ground { z_m: 0.0 }));
                let ap = Autopilot::new(&airframe, &profile, AttitudeGains::default());
                VehicleNode::new((i + 1) as u8, v, ap, GeoPoint::default(), 0.0)
            })
            .collect()
    }

    #[test]
    fn a_fleet_frame_shows_where_the_vehicles_truly_are_and_notes_their_autopilots_changes() {
        let mut fleet = nodes(3);
        let scene = scene(&fleet, None, "test".into());
        assert_eq!(scene.vehicle_ids, [1, 2, 3]);
        assert!(scene.links.is_empty() && scene.leader.is_none());
        let t = scene.thrust_max_n.unwrap_or(f64::NAN);
        assert!((t - 2.5 * Airframe::paper().weight_n()).abs() < 1e-9, "{t}");
        let mut view = FleetView::default();
        let f = view.frame(0.04, &fleet);
        assert_eq!(f.vehicles.len(), 3);
        assert_eq!(f.vehicles[2].position_m, Some([0.0, 4.0, 0.0]));
        assert_eq!(f.vehicles[2].telemetry_ms, Some(40));
        assert!(f.vehicles.iter().all(|v| v.slot_m.is_none() && v.link_age_s.is_none() && !v.armed));
        assert_eq!(f.vehicles[0].mode, "Position");
        assert!(f.centre_m.is_none() && f.events.is_empty());
        let c = f.closest.unwrap_or_else(|| panic!("no closest pair"));
        assert!((c.distance_m - 2.0).abs() < 1e-12, "{c:?}");
        // Vehicle 2 armed and moved: the next frame says so.
        let n = &mut fleet[1];
        let outcome = n.autopilot.command_arm(0.05, true, true, &n.vehicle);
        assert_eq!(outcome, quadform_sim::autopilot::CommandOutcome::Accepted);
        fleet[1].vehicle.state.position_m = Vector3::new(0.0, 0.5, -1.0);
        let f = view.frame(0.08, &fleet);
        assert!(f.vehicles[1].armed);
        assert_eq!(f.vehicles[1].position_m, Some([0.0, 0.5, -1.0]));
        assert_eq!(f.events.iter().map(|e| (e.vehicle, e.text.as_str())).collect::<Vec<_>>(), [(Some(2), "armed")]);
        let c = f.closest.unwrap_or_else(|| panic!("no closest pair"));
        assert_eq!(c.ids, [1, 2]);
    }

    #[test]
    fn a_frame_of_255_simulated_vehicles_is_cheap_to_build() {
        let fleet = nodes(255);
        let mut view = FleetView::default();
        let start = std::time::Instant::now();
        for k in 0..100 {
            assert_eq!(view.frame(f64::from(k) * 0.04, &fleet).vehicles.len(), 255);
        }
        let per_frame_us = start.elapsed().as_secs_f64() / 100.0 * 1e6;
        eprintln!("sim view frame of 255 vehicles: {per_frame_us:.0} µs");
        // Once every 40 physics ticks (25 Hz at 1 kHz): a 5 ms bound only catches a blunder.
        assert!(per_frame_us < 5000.0, "{per_frame_us} µs");
    }
}
