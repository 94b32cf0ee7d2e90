//! One frame for every vehicle, and every vehicle where the mission starts it: the end of the
//! parameters stage, once every GPS_GLOBAL_ORIGIN is in.
//!
//! Each vehicle reports its position in its own local NED frame. quadform's simulator gives
//! them one shared origin; PX4 starts each vehicle's frame where its estimator started, so in
//! multi-vehicle SITL every vehicle stands at (0, 0) of its own frame. Two steps put them in the
//! commander's (the mission's) frame:
//!
//! 1. every frame is shifted into the first vehicle's by their GPS_GLOBAL_ORIGINs
//!    ([`origin_shift_m`]);
//! 2. if the vehicles are then not where the mission starts them, but every one stands at its
//!    own frame's origin — frames that start where each vehicle stands — the first vehicle's
//!    frame says nothing of the mission's, and the formation is placed by where they stand: the
//!    horizontal shift that best puts every vehicle on its start (their mean offset). Only then
//!    is the start-position check run ([`Commander::misplaced`]), so a misplaced or swapped
//!    vehicle is still refused.
//!
//! The refusal names a swap only when the positions say so: vehicle i stands on j's start and
//! j on i's.

use nalgebra::Vector3;

use super::Peer;
use crate::commander::flight::{origin_shift_m, Commander};

impl<P: Peer> Commander<P> {
    /// The start tolerance, m (`[limits] start_tolerance_m`).
    fn start_tolerance_m(&self) -> f64 {
        self.mission.limits.start_tolerance_m.unwrap_or(crate::mission::limits::DEFAULT_START_TOLERANCE_M)
    }

    /// Vehicle `i`'s measured position in the commander's frame.
    fn placed_at(&self, i: usize) -> Option<Vector3<f64>> {
        let s = &self.slots[i];
        s.session.track.measured_position().map(|p| p + s.frame_shift_m)
    }

    /// Put every vehicle's local frame into the first one's: PX4 vehicles each start their
    /// local NED frame where their estimator started, so two vehicles' `x = 0` are not the same
    /// place. Each frame's shift comes from its GPS_GLOBAL_ORIGIN (flat earth: fine over a
    /// formation's extent); a vehicle that did not send one is taken to share the first frame.
    /// Then, for frames that start where each vehicle stands, the formation is placed by where
    /// the vehicles stand (see the module's comment).
    pub(super) fn align_frames(&mut self, now_s: f64) {
        let Some(reference) = self.slots.iter().find_map(|s| s.session.origin) else { return };
        let mut missing = Vec::new();
        for s in &mut self.slots {
            match s.session.origin {
                Some(o) => s.frame_shift_m = origin_shift_m(&reference, &o),
                None => missing.push(s.session.system_id.to_string()),
            }
        }
        if !missing.is_empty() {
            let text = format!(
                "vehicle(s) {} sent no GPS_GLOBAL_ORIGIN: their local frames are taken to be the first vehicle's",
                missing.join(", ")
            );
            self.event(now_s, None, text);
        }
        if let Some(shift) = self.own_origins_shift() {
            for s in &mut self.slots {
                s.frame_shift_m += shift;
            }
            let text = format!(
                "every vehicle's local frame starts where it stands (as PX4 SITL's): the formation is placed by where they stand, frames shifted ({:.2}, {:.2}) m",
                shift.x, shift.y
            );
            self.event(now_s, None, text);
        }
        for s in &self.slots {
            if s.frame_shift_m.norm() > 1e-3 {
                tracing::info!(vehicle = s.session.system_id, shift_m = ?s.frame_shift_m, "local frame shifted");
            }
        }
    }

    /// The horizontal shift from the first vehicle's frame to the mission's when every vehicle
    /// of ours has a GPS_GLOBAL_ORIGIN and stands at its own frame's origin, and they are not
    /// all at their starts as they are: the mean of `start − position`. None otherwise (one
    /// shared frame, or a take-over, whose vehicles are anywhere).
    fn own_origins_shift(&self) -> Option<Vector3<f64>> {
        if self.config.resume {
            return None;
        }
        let tolerance_m = self.start_tolerance_m();
        let mut sum = Vector3::zeros();
        let mut n = 0usize;
        let mut all_placed = true;
        for (i, s) in self.slots.iter().enumerate().filter(|(_, s)| s.ours) {
            let (Some(local), Some(_)) = (s.session.track.measured_position(), s.session.origin) else {
                return None;
            };
            if local.xy().norm() > tolerance_m {
                return None;
            }
            let p = local + s.frame_shift_m;
            let start = self.mission.vehicles[i].initial_state.position_m;
            all_placed &= (p.xy() - start.xy()).norm() <= tolerance_m;
            sum += Vector3::new(start.x - p.x, start.y - p.y, 0.0);
            n += 1;
        }
        let shift = sum / n.max(1) as f64;
        (n > 0 && !all_placed && shift.iter().all(|v| v.is_finite())).then_some(shift)
    }

    /// Why a vehicle of ours is not where the mission starts it (farther than `[limits]
    /// start_tolerance_m` horizontally, in the one frame), if one is not: the mission's paths
    /// are planned from its `position_m`, and a vehicle that stands elsewhere — swapped with
    /// another, or on the wrong spot — would fly across the others to its slot. A take-over
    /// (`resume`) finds the vehicles wherever they are, and is not checked.
    pub(super) fn misplaced(&self) -> Option<String> {
        if self.config.resume {
            return None;
        }
        let tolerance_m = self.start_tolerance_m();
        let horizontal = |a: &Vector3<f64>, b: &Vector3<f64>| (a.xy() - b.xy()).norm();
        let starts: Vec<Vector3<f64>> = self.mission.vehicles.iter().map(|v| v.initial_state.position_m).collect();
        for (i, s) in self.slots.iter().enumerate().filter(|(_, s)| s.ours) {
            let Some(p) = self.placed_at(i) else { continue };
            let d = horizontal(&p, &starts[i]);
            if d <= tolerance_m {
                continue;
            }
            let id = s.session.system_id;
            let mut why = format!(
                "vehicle {id} stands at ({:.2}, {:.2}) m, {d:.2} m from where the mission starts it, ({:.2}, {:.2}) m \
                 (more than start_tolerance_m = {tolerance_m} m): flown from there to its slot it could cross the others",
                p.x, p.y, starts[i].x, starts[i].y
            );
            let other = starts.iter().enumerate().find(|(j, q)| *j != i && horizontal(&p, q) <= tolerance_m);
            if let Some((j, _)) = other {
                let other_id = self.mission.vehicles[j].id;
                // A swap only when the other stands on this one's start.
                let swapped = self.placed_at(j).is_some_and(|q| horizontal(&q, &starts[i]) <= tolerance_m);
                if swapped {
                    why += &format!(
                        "; it stands where vehicle {other_id} should, and {other_id} where {id} should: are {id} and {other_id} swapped?"
                    );
                } else {
                    why += &format!("; it stands where vehicle {other_id} should start");
                }
            }
            why +=
                "; place it there, correct its position_m, or raise [limits] start_tolerance_m (plain GPS needs 2–3 m)";
            return Some(why);
        }
        None
    }
}
