//! Offboard: every vehicle of ours asked into the mode our setpoints fly in — PX4 OFFBOARD,
//! ArduCopter GUIDED, by the dialect's numbers — and the flight waits for every ACK. A take-over
//! starts the mission clock here: its fade is fixed from the moment the vehicles are asked.

use mavlink::dialects::common::MavCmd;

use super::{refusal, Next, Peer, Stage, StageTask};
use crate::commander::dialect::ModeRequest;
use crate::commander::flight::Commander;
use crate::commander::session::CommandResult;

/// The offboard (mode) stage.
pub struct Offboard;

impl StageTask for Offboard {
    const STAGE: Stage = Stage::Offboard;

    fn activate<P: Peer>(c: &mut Commander<P>, now_s: f64) {
        let (command, params) = c.dialect.mode_command(ModeRequest::Offboard);
        for s in c.slots.iter_mut().filter(|s| s.ours) {
            let _ = s.session.send_command(now_s, command, params);
        }
        if c.config.resume {
            // The take-over's fade is fixed from here: the mission clock starts.
            c.mission_t0_s = Some(now_s);
        }
    }

    fn update<P: Peer>(c: &mut Commander<P>, _now_s: f64, _elapsed_s: f64) -> Next {
        let what = c.dialect.offboard_name();
        acknowledged(c, |cmd| if cmd == MavCmd::MAV_CMD_DO_SET_MODE { what } else { "a command" })
    }
}

/// Every vehicle's answer to the stage's command: a refusal aborts (quoting the vehicle's own
/// warning), all accepted and nothing pending is done. `what` names a command for the error.
pub fn acknowledged<P: Peer>(c: &mut Commander<P>, what: impl Fn(MavCmd) -> &'static str) -> Next {
    let mut all_done = true;
    let mut refused = None;
    for s in &mut c.slots {
        match s.session.take_result() {
            Some((_, CommandResult::Accepted)) | None => {}
            Some((cmd, r)) => {
                refused.get_or_insert(refusal(&s.session, what(cmd), &r));
            }
        }
        all_done &= !s.session.busy();
    }
    match refused {
        Some(why) => Next::Abort(why),
        None if all_done => Next::Done,
        None => Next::Stay,
    }
}
