//! Take-off (ArduPilot): MAV_CMD_NAV_TAKEOFF to each vehicle's height, and the flight waits for
//! the climb. ArduCopter in GUIDED takes off only by that command (an attitude target would end
//! the take-off), so nothing is streamed here; the formation's setpoints start from the height
//! reached. PX4 flies off the ground on the formation's own setpoints and skips this stage.
//!
//! Each vehicle climbs to its own slot's height at mission time 0 above where it stands,
//! within [`TAKEOFF_MIN_M`]–[`TAKEOFF_MAX_M`]; it has climbed at [`CLIMBED`] of that.

use mavlink::dialects::common::MavCmd;

use super::{refusal, Next, Peer, Stage, StageTask};
use crate::commander::flight::Commander;
use crate::commander::session::CommandResult;
use crate::mission::Mission;

/// The lowest take-off height, m: clear of the ground effect.
pub const TAKEOFF_MIN_M: f64 = 1.0;
/// The highest take-off height, m.
pub const TAKEOFF_MAX_M: f64 = 20.0;
/// A vehicle has climbed once at this fraction of its take-off height.
pub const CLIMBED: f64 = 0.9;
/// The climb must be done within this long, s.
pub const TAKEOFF_TIMEOUT_S: f64 = 30.0;

/// How high vehicle `i` of `mission` takes off: to its own slot's height at mission time 0,
/// above where it stands, within [`TAKEOFF_MIN_M`]–[`TAKEOFF_MAX_M`], m. Lockstep's digital
/// twin of an ArduCopter flight takes off to the same height ([`crate::lockstep`]).
pub fn takeoff_height_m(mission: &Mission, i: usize) -> f64 {
    let centre = mission.trajectory.sample(0.0).position_m - mission.vehicles[mission.leader].offset_m;
    let v = &mission.vehicles[i];
    let slot_z = centre.z + v.offset_m.z;
    (v.initial_state.position_m.z - slot_z).clamp(TAKEOFF_MIN_M, TAKEOFF_MAX_M)
}

/// Whether a vehicle that started its climb at `from_z_m` (NED) and now reports `z_m` has
/// climbed enough of `height_m` for the formation to start.
pub fn climbed(from_z_m: f64, z_m: f64, height_m: f64) -> bool {
    from_z_m - z_m >= CLIMBED * height_m
}

/// The take-off stage.
pub struct TakeOff;

impl StageTask for TakeOff {
    const STAGE: Stage = Stage::Takeoff;

    fn activate<P: Peer>(c: &mut Commander<P>, now_s: f64) {
        for (i, (s, v)) in c.slots.iter_mut().zip(&c.mission.vehicles).enumerate().filter(|(_, (s, _))| s.ours) {
            let height_m = takeoff_height_m(&c.mission, i);
            let from_z = s.session.track.measured_position().map_or(v.initial_state.position_m.z, |p| p.z);
            s.climb = Some((from_z, height_m));
            let params = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, height_m as f32];
            if s.session.send_command(now_s, MavCmd::MAV_CMD_NAV_TAKEOFF, params).is_err() {
                s.session.queue_command(MavCmd::MAV_CMD_NAV_TAKEOFF, params);
            }
        }
    }

    fn update<P: Peer>(c: &mut Commander<P>, _now_s: f64, elapsed_s: f64) -> Next {
        let mut low = Vec::new();
        for s in c.slots.iter_mut().filter(|s| s.ours) {
            match s.session.take_result() {
                Some((_, CommandResult::Accepted)) | None => {}
                Some((_, r)) => return Next::Abort(refusal(&s.session, "the take-off", &r)),
            }
            let Some((from_z, height_m)) = s.climb else { continue };
            let climbed = s.session.track.measured_position().is_some_and(|p| climbed(from_z, p.z, height_m));
            if !climbed || s.session.busy() {
                low.push((s.session.system_id, height_m));
            }
        }
        if low.is_empty() {
            return Next::Done;
        }
        if elapsed_s > TAKEOFF_TIMEOUT_S {
            let who: Vec<String> = low.iter().map(|(id, h)| format!("{id} (to {h:.1} m)")).collect();
            return Next::Abort(format!("vehicle(s) {} did not climb within {TAKEOFF_TIMEOUT_S} s", who.join(", ")));
        }
        Next::Stay
    }
}
