//! The commander's side of the live view (`fly --view`): one [`Frame`] from what the sequence
//! already keeps — the terminal's [`Status`], each vehicle's newest telemetry, the last tick's
//! commands (slots, thrust), the phases and events.
//!
//! It only reads: the view can never reach the sequence's state, let alone a vehicle. It is a
//! method here, not in `view`, because the sequence's fields are this module's to read; the
//! model it fills is `view::model`'s.

use super::flight::{Commander, Status};
use crate::view::model::{latest_events, xyz, Closest, Frame, PhaseSpan, VehicleFrame, LIVE_EVENTS};

impl<P: super::stages::Peer> Commander<P> {
    /// The view at commander time `now_s`, from the `status` the terminal shows.
    pub fn view_frame(&self, now_s: f64, status: Status) -> Frame {
        let formation = self.stage == super::flight::Stage::Formation || self.stage == super::flight::Stage::Land;
        let vehicles = self
            .slots
            .iter()
            .zip(status.vehicles)
            .enumerate()
            .map(|(i, (s, v))| {
                let command = self.commands.get(i).filter(|_| formation);
                VehicleFrame {
                    id: v.id,
                    position_m: s.session.track.measured_position().map(|p| xyz(&(p + s.frame_shift_m))),
                    telemetry_ms: s.session.track.measured_position_ms(),
                    slot_m: command.map(|c| xyz(&c.reference_position_m)),
                    mode: v.mode,
                    armed: v.armed,
                    link_age_s: v.link_age_s,
                    error_m: v.error_m,
                    present: v.present,
                    thrust_n: command.map(|c| c.setpoint.thrust_n),
                    tilt_deg: s
                        .session
                        .track
                        .measured_attitude()
                        .map(|(q, _)| quadform_sim::frame::tilt_rad(&q).to_degrees()),
                }
            })
            .collect();
        let mut phases: Vec<PhaseSpan> = self
            .phases
            .iter()
            .map(|p| PhaseSpan { name: p.name.clone(), start_s: p.start_s, end_s: Some(p.end_s) })
            .collect();
        phases.push(PhaseSpan { name: self.stage.name().to_string(), start_s: self.stage_start_s, end_s: None });
        Frame {
            t_s: now_s,
            mission_t_s: status.mission_t_s,
            stage: self.stage.name().to_string(),
            formation_error_m: status.formation_error_m,
            centre_m: Some(xyz(&self.last_leader_ref.position_m)).filter(|_| formation),
            closest: status.closest.map(|(ids, distance_m, t_s)| Closest { ids, distance_m, t_s }),
            vehicles,
            phases,
            events: latest_events(&self.events, LIVE_EVENTS),
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::commander::flight::{Commander, CommanderConfig};

    #[test]
    fn a_frame_of_255_vehicles_is_cheap_to_build() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("mission/swarm-255.toml");
        let mission = crate::mission::Mission::load(&path).unwrap_or_else(|e| panic!("{e}"));
        let c: Commander<usize> = Commander::new(&mission, CommanderConfig::for_mission(&mission), Vec::new());
        let start = std::time::Instant::now();
        let mut n = 0;
        for k in 0..200 {
            let f = c.view_frame(f64::from(k), c.status(f64::from(k)));
            n += f.vehicles.len();
        }
        let per_frame_us = start.elapsed().as_secs_f64() / 200.0 * 1e6;
        eprintln!("status + view frame of 255 vehicles: {per_frame_us:.0} µs");
        assert_eq!(n, 200 * 255);
        // 21 µs measured (debug build): against a 20 ms tick, a 1 ms bound only catches a blunder.
        assert!(per_frame_us < 1000.0, "{per_frame_us} µs");
    }
}
