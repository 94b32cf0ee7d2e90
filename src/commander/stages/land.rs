//! Land: NAV_LAND to every vehicle of ours (both autopilots take it; ArduCopter switches to
//! LAND), then the flight waits for every vehicle still heard to be down and disarmed. Vehicles
//! that went silent are their failsafe's to land.

use super::{Next, Peer, Stage, StageTask};
use crate::commander::flight::Commander;

/// The land stage.
pub struct Land;

impl StageTask for Land {
    const STAGE: Stage = Stage::Land;

    fn activate<P: Peer>(c: &mut Commander<P>, now_s: f64) {
        let (command, params) = c.dialect.land_command();
        for s in c.slots.iter_mut().filter(|s| s.ours) {
            if s.session.send_command(now_s, command, params).is_err() {
                s.session.queue_command(command, params);
            }
        }
    }

    fn update<P: Peer>(c: &mut Commander<P>, now_s: f64, elapsed_s: f64) -> Next {
        // Vehicles that went silent are theirs to land (their failsafe); wait for the rest.
        let waiting = c.slots.iter().filter(|s| s.ours).any(|s| {
            let heard = s.session.last_message_s.is_some_and(|t| now_s - t < 3.0);
            heard && (s.session.armed() || s.session.busy())
        });
        if !waiting {
            return Next::Finish(None);
        }
        if elapsed_s > c.config.land_timeout_s {
            let armed: Vec<String> = c
                .slots
                .iter()
                .filter(|s| s.session.armed() && s.ours)
                .map(|s| s.session.system_id.to_string())
                .collect();
            // This outranks a Ctrl-C: the user must know a vehicle did not land.
            return Next::Finish(Some(format!(
                "vehicle(s) {} did not land and disarm within {} s",
                armed.join(", "),
                c.config.land_timeout_s
            )));
        }
        Next::Stay
    }
}
