//! Arm: COMPONENT_ARM_DISARM to every vehicle of ours, and the flight waits for every ACK (a
//! refusal quotes the vehicle's STATUSTEXT: PX4 says why it will not arm). Skipped by a
//! take-over, whose vehicles fly already.

use mavlink::dialects::common::MavCmd;

use super::offboard::acknowledged;
use super::{Next, Peer, Stage, StageTask};
use crate::commander::flight::Commander;

/// The arm stage.
pub struct Arm;

impl StageTask for Arm {
    const STAGE: Stage = Stage::Arm;

    fn activate<P: Peer>(c: &mut Commander<P>, now_s: f64) {
        for s in c.slots.iter_mut().filter(|s| s.ours) {
            let _ = s.session.send_command(
                now_s,
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            );
        }
    }

    fn update<P: Peer>(c: &mut Commander<P>, _now_s: f64, _elapsed_s: f64) -> Next {
        let offboard = c.dialect.offboard_name();
        acknowledged(c, |cmd| match cmd {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => "arming",
            MavCmd::MAV_CMD_DO_SET_MODE => offboard,
            _ => "a command",
        })
    }
}
