//! Formation: the mission clock runs and the control core flies the vehicles (`control` in
//! flight.rs, beside this stage); the stage ends the formation when the mission's duration is
//! up, and aborts when a vehicle of ours disarms in flight.

use super::{Next, Peer, Stage, StageTask};
use crate::commander::flight::Commander;

/// The formation stage.
pub struct Formation;

impl StageTask for Formation {
    const STAGE: Stage = Stage::Formation;

    fn activate<P: Peer>(c: &mut Commander<P>, now_s: f64) {
        // A take-over's clock runs since OFFBOARD was asked for; an agent's is the agreed one:
        // every agent's formation starts together.
        if c.mission_t0_s.is_none() {
            c.mission_t0_s = Some(c.config.agent.map_or(now_s, |a| a.start_at_s));
        }
    }

    fn update<P: Peer>(c: &mut Commander<P>, now_s: f64, elapsed_s: f64) -> Next {
        if c.mission_t0_s.is_some_and(|t0| now_s - t0 >= c.mission.duration_s) {
            return Next::Done;
        }
        if elapsed_s > 2.0 {
            let stage_start_s = c.stage_start_s;
            if let Some(id) = c
                .slots
                .iter()
                // Disarmed by a heartbeat sent in this phase: over a lossy, jittery
                // link the last one heard may be from before the arming (a lost or
                // overtaken heartbeat), and that is no reason to land everyone.
                .find(|s| {
                    s.present
                        && s.ours
                        && !s.session.armed()
                        && s.session.heartbeat.is_some_and(|h| h.received_s >= stage_start_s + 0.5)
                })
                .map(|s| s.session.system_id)
            {
                return Next::Abort(format!("vehicle {id} disarmed in flight"));
            }
        }
        Next::Stay
    }
}
